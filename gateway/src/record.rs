//! The run's records: `run.csv` (one row per control cycle) and `summary.json`, with exactly
//! the column and key names of `shared/notes/interfaces.md`, plus the metrics accumulator that
//! fills the summary without keeping the rows.

use std::io::{self, Write};

use serde::Serialize;

/// run.csv's columns, in order (the interface users script against).
pub const RUN_CSV_COLUMNS: [&str; 26] = [
    "t",
    "state",
    "ref_heading",
    "ref_tilt",
    "ref_speed",
    "meas_heading",
    "meas_tilt",
    "meas_heading_rate",
    "meas_tilt_rate",
    "meas_speed",
    "true_heading",
    "true_distance",
    "true_tilt",
    "true_heading_rate",
    "true_speed",
    "true_tilt_rate",
    "cmd_torque_left",
    "cmd_torque_right",
    "applied_torque_left",
    "applied_torque_right",
    "disturbance_heading",
    "disturbance_forward",
    "disturbance_tilt",
    "weight_norm_heading",
    "weight_norm_tilt",
    "cycle_latency_us",
];

/// The simulated vehicle's ground truth at a cycle (absent on a real vehicle).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Truth {
    /// True heading, rad.
    pub heading: f64,
    /// True distance, m.
    pub distance: f64,
    /// True tilt, rad.
    pub tilt: f64,
    /// True heading rate, rad/s.
    pub heading_rate: f64,
    /// True speed, m/s.
    pub speed: f64,
    /// True tilt rate, rad/s.
    pub tilt_rate: f64,
    /// Torques the motors apply [left, right], N m.
    pub applied_torque: [f64; 2],
    /// Disturbances on the [heading, forward, tilt] rows (N m, N, N m).
    pub disturbance: [f64; 3],
}

/// One control cycle, as logged.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CycleRow {
    /// Cycle time, s.
    pub t: f64,
    /// Supervisor state name.
    pub state: &'static str,
    /// Heading reference, rad.
    pub ref_heading: f64,
    /// Tilt reference (from the outer speed loop), rad.
    pub ref_tilt: f64,
    /// Speed reference (pedals), m/s.
    pub ref_speed: f64,
    /// Measured (unwrapped) heading, rad.
    pub meas_heading: f64,
    /// Measured tilt, rad.
    pub meas_tilt: f64,
    /// Measured heading rate, rad/s.
    pub meas_heading_rate: f64,
    /// Measured tilt rate, rad/s.
    pub meas_tilt_rate: f64,
    /// Speed from the wheel speeds, m/s.
    pub meas_speed: f64,
    /// Ground truth, when simulated.
    pub truth: Option<Truth>,
    /// Commanded torques after the limits [left, right], N m.
    pub cmd_torque: [f64; 2],
    /// Heading network weight norm.
    pub weight_norm_heading: f64,
    /// Tilt network weight norm.
    pub weight_norm_tilt: f64,
    /// IMU frame to last torque frame, us (compute time in virtual time).
    pub cycle_latency_us: f64,
}

/// Writes run.csv rows (a header first). Allocation-free per row after the first.
pub struct RunCsv<W: Write> {
    out: W,
}

impl<W: Write> RunCsv<W> {
    /// Writes the header.
    pub fn new(mut out: W) -> io::Result<Self> {
        writeln!(out, "{}", RUN_CSV_COLUMNS.join(","))?;
        Ok(RunCsv { out })
    }

    /// Writes one row.
    pub fn write(&mut self, r: &CycleRow) -> io::Result<()> {
        let o = &mut self.out;
        write!(
            o,
            "{:.4},{},{},{},{},{},{},{},{},{},",
            r.t,
            r.state,
            r.ref_heading,
            r.ref_tilt,
            r.ref_speed,
            r.meas_heading,
            r.meas_tilt,
            r.meas_heading_rate,
            r.meas_tilt_rate,
            r.meas_speed
        )?;
        match &r.truth {
            Some(tr) => write!(
                o,
                "{},{},{},{},{},{},",
                tr.heading, tr.distance, tr.tilt, tr.heading_rate, tr.speed, tr.tilt_rate
            )?,
            None => o.write_all(b",,,,,,")?,
        }
        write!(o, "{},{},", r.cmd_torque[0], r.cmd_torque[1])?;
        match &r.truth {
            Some(tr) => write!(
                o,
                "{},{},{},{},{},",
                tr.applied_torque[0],
                tr.applied_torque[1],
                tr.disturbance[0],
                tr.disturbance[1],
                tr.disturbance[2]
            )?,
            None => o.write_all(b",,,,,")?,
        }
        writeln!(
            o,
            "{},{},{:.3}",
            r.weight_norm_heading, r.weight_norm_tilt, r.cycle_latency_us
        )
    }

    /// Flushes and returns the writer.
    pub fn finish(mut self) -> io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}

/// summary.json.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// Scenario name (or "vehicle").
    pub scenario: String,
    /// Controller name.
    pub controller: String,
    /// Scenario seed.
    pub seed: u64,
    /// Run length, s.
    pub duration_s: f64,
    /// |tilt| passed the fall limit at some time.
    pub fell: bool,
    /// Tracking metrics over t >= settle_s.
    pub metrics: Metrics,
    /// Bus counters.
    pub bus: BusCounters,
    /// Loop timing.
    pub timing: Timing,
    /// Faults: injected (when simulated) and detected.
    pub faults: Vec<FaultEntry>,
    /// Supervisor state at the end.
    pub final_state: String,
}

pub use wipcar_sim_ecu::study::Metrics;

/// summary.json `bus`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct BusCounters {
    /// Frames received by the gateway.
    pub frames_rx: u64,
    /// Frames sent by the gateway.
    pub frames_tx: u64,
    /// Frames that did not decode (wrong length, ...).
    pub decode_errors: u64,
    /// Frames that failed the E2E check.
    pub e2e_errors: u64,
    /// Freshness timeouts seen (node went stale).
    pub timeouts: u64,
}

/// summary.json `timing`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct Timing {
    /// Measured cycle rate, Hz.
    pub control_rate_hz: f64,
    /// Cycles run.
    pub cycles: u64,
    /// Cycles that overran their period.
    pub overruns: u64,
    /// Latency p50, us.
    pub latency_us_p50: f64,
    /// Latency p99, us.
    pub latency_us_p99: f64,
    /// Latency max, us.
    pub latency_us_max: f64,
    /// Period jitter p99, us.
    pub jitter_us_p99: f64,
    /// "virtual" in --fast runs (latency is compute time then), "real" otherwise.
    pub clock: &'static str,
}

/// One summary.json `faults` entry.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FaultEntry {
    /// When it was injected (simulated) or detected (vehicle), s.
    pub t: f64,
    /// The injected kind (imu_silence, ...) or, on a vehicle, the detected cause.
    pub kind: String,
    /// When the gateway detected it, s (null: not detected).
    pub detected_t: Option<f64>,
    /// What the gateway did (torque_off, estop, speed_to_zero, none).
    pub action: String,
    /// The supervisor's cause (imu_timeout, ...), when detected.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub detected_as: Option<String>,
    /// The fault code sent on the bus.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fault_code: Option<String>,
}

/// Accumulates the summary metrics cycle by cycle (no rows kept), with the one definition of the
/// metrics ([`wipcar_sim_ecu::study::MetricsAccumulator`], shared with the offline study), plus
/// the fall detection.
#[derive(Debug, Clone, Default)]
pub struct MetricsAccumulator {
    fall_tilt: f64,
    v_ref_default: f64,
    fell: bool,
    inner: wipcar_sim_ecu::study::MetricsAccumulator,
}

impl MetricsAccumulator {
    /// Errors and maxima over t >= `settle_s`; `fell` once |tilt| > `fall_tilt`. The speed
    /// error is against each row's `ref_speed`, or `v_ref_default` where that is NaN (no speed
    /// reference: the offline study's convention, the initial speed).
    pub fn new(settle_s: f64, fall_tilt: f64, v_ref_default: f64) -> Self {
        MetricsAccumulator {
            fall_tilt,
            v_ref_default,
            fell: false,
            inner: wipcar_sim_ecu::study::MetricsAccumulator::new(settle_s),
        }
    }

    /// Adds one cycle. Uses the ground truth when there is one (the demo: true state, applied
    /// torques), else the measurements and commands (a vehicle). Same definitions as the offline
    /// study: heading error = heading - theta_d, tilt error = tilt - alpha_d.
    pub fn add(&mut self, r: &CycleRow) {
        let (heading, tilt, speed, torque) = match &r.truth {
            Some(tr) => (tr.heading, tr.tilt, tr.speed, tr.applied_torque),
            None => (r.meas_heading, r.meas_tilt, r.meas_speed, r.cmd_torque),
        };
        if tilt.abs() > self.fall_tilt || !tilt.is_finite() {
            self.fell = true;
        }
        let v_ref = if r.ref_speed.is_nan() {
            self.v_ref_default
        } else {
            r.ref_speed
        };
        self.inner.add(&wipcar_sim_ecu::study::MetricSample {
            t: r.t,
            heading_error: heading - r.ref_heading,
            tilt_error: tilt - r.ref_tilt,
            speed,
            speed_error: speed - v_ref,
            torques: torque,
            weight_norms: [r.weight_norm_heading, r.weight_norm_tilt],
        });
    }

    /// Whether the vehicle fell.
    pub fn fell(&self) -> bool {
        self.fell
    }

    /// The metrics so far.
    pub fn metrics(&self) -> Metrics {
        self.inner.metrics()
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn header_is_exactly_the_interface() {
        let csv = RunCsv::new(Vec::new()).unwrap().finish().unwrap();
        let text = String::from_utf8(csv).unwrap();
        assert_eq!(
            text.trim_end(),
            "t,state,ref_heading,ref_tilt,ref_speed,meas_heading,meas_tilt,meas_heading_rate,\
             meas_tilt_rate,meas_speed,true_heading,true_distance,true_tilt,true_heading_rate,\
             true_speed,true_tilt_rate,cmd_torque_left,cmd_torque_right,applied_torque_left,\
             applied_torque_right,disturbance_heading,disturbance_forward,disturbance_tilt,\
             weight_norm_heading,weight_norm_tilt,cycle_latency_us"
        );
    }

    #[test]
    fn rows_have_every_column_with_and_without_truth() {
        let mut w = RunCsv::new(Vec::new()).unwrap();
        let mut row = CycleRow {
            t: 0.002,
            state: "armed",
            ref_heading: 0.1,
            cmd_torque: [1.5, -2.5],
            cycle_latency_us: 12.3456,
            ..CycleRow::default()
        };
        w.write(&row).unwrap();
        row.truth = Some(Truth {
            heading: 0.25,
            applied_torque: [1.0, 2.0],
            disturbance: [0.5, 0.6, 0.7],
            ..Truth::default()
        });
        w.write(&row).unwrap();
        let text = String::from_utf8(w.finish().unwrap()).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 3);
        for l in &lines {
            assert_eq!(l.split(',').count(), RUN_CSV_COLUMNS.len(), "{l}");
        }
        let vehicle: Vec<&str> = lines[1].split(',').collect();
        assert_eq!(vehicle[0], "0.0020");
        assert_eq!(vehicle[1], "armed");
        assert_eq!(vehicle[10], "", "true_heading empty on a vehicle");
        assert_eq!(vehicle[16], "1.5");
        assert_eq!(vehicle[18], "", "applied empty on a vehicle");
        assert_eq!(vehicle[25], "12.346");
        let sim: Vec<&str> = lines[2].split(',').collect();
        assert_eq!(sim[10], "0.25");
        assert_eq!(sim[18], "1");
        assert_eq!(sim[22], "0.7");
    }

    #[test]
    fn summary_keys_are_exactly_the_interface() {
        let s = Summary {
            scenario: "paper".into(),
            controller: "neural-adaptive".into(),
            seed: 1,
            duration_s: 30.0,
            fell: false,
            metrics: Metrics::default(),
            bus: BusCounters::default(),
            timing: Timing {
                clock: "virtual",
                ..Timing::default()
            },
            faults: vec![FaultEntry {
                t: 12.0,
                kind: "imu_silence".into(),
                detected_t: Some(12.012),
                action: "torque_off".into(),
                detected_as: Some("imu_timeout".into()),
                fault_code: Some("IMU_TIMEOUT".into()),
            }],
            final_state: "standby".into(),
        };
        let v = serde_json::to_value(&s).unwrap();
        let keys = |v: &serde_json::Value| {
            let mut k: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
            k.sort();
            k
        };
        let mut top = vec![
            "scenario",
            "controller",
            "seed",
            "duration_s",
            "fell",
            "metrics",
            "bus",
            "timing",
            "faults",
            "final_state",
        ];
        top.sort();
        assert_eq!(keys(&v), top);
        let mut m = vec![
            "settle_s",
            "heading_rms_error_rad",
            "heading_max_abs_error_rad",
            "tilt_rms_rad",
            "tilt_max_abs_rad",
            "speed_max_abs_mps",
            "speed_rms_error_mps",
            "torque_max_abs_nm",
            "weight_norm_max",
        ];
        m.sort();
        assert_eq!(keys(&v["metrics"]), m);
        let mut b = vec![
            "frames_rx",
            "frames_tx",
            "decode_errors",
            "e2e_errors",
            "timeouts",
        ];
        b.sort();
        assert_eq!(keys(&v["bus"]), b);
        let mut t = vec![
            "control_rate_hz",
            "cycles",
            "overruns",
            "latency_us_p50",
            "latency_us_p99",
            "latency_us_max",
            "jitter_us_p99",
            "clock",
        ];
        t.sort();
        assert_eq!(keys(&v["timing"]), t);
        let f = &v["faults"][0];
        for k in ["t", "kind", "detected_t", "action"] {
            assert!(f.get(k).is_some(), "{k}");
        }
        assert_eq!(v["timing"]["clock"], "virtual");
    }

    #[test]
    fn metrics_only_after_settle_and_fell_any_time() {
        let mut acc = MetricsAccumulator::new(5.0, 0.6, 0.0);
        let row = |t: f64, heading_err: f64, tilt: f64| CycleRow {
            t,
            ref_heading: 1.0,
            meas_heading: 1.0 - heading_err,
            meas_tilt: tilt,
            cmd_torque: [t, -2.0 * t],
            ..CycleRow::default()
        };
        acc.add(&row(1.0, 10.0, 0.7)); // before settle: only "fell"
        acc.add(&row(5.0, 0.1, 0.01));
        acc.add(&row(6.0, -0.3, -0.02));
        let m = acc.metrics();
        assert!(acc.fell());
        assert!((m.heading_rms_error_rad - (0.05f64).sqrt()).abs() < 1e-12);
        assert!((m.heading_max_abs_error_rad - 0.3).abs() < 1e-12);
        assert!((m.tilt_max_abs_rad - 0.02).abs() < 1e-12);
        assert!((m.torque_max_abs_nm - 12.0).abs() < 1e-12);
        assert_eq!(m.settle_s, 5.0);
        let empty = MetricsAccumulator::new(5.0, 0.6, 0.0).metrics();
        assert!(empty.heading_rms_error_rad.is_infinite());
    }
}
