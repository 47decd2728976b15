//! summary.json's `metrics`: one definition ([`MetricsAccumulator`], sample by sample, no rows
//! kept) for the offline study and for the gateway's runs ([`RowMetrics`], from run.csv's rows,
//! with the fall detection).

use serde::Serialize;

use crate::record::CycleRow;

/// The `metrics` block of `summary.json` (interfaces note; errors and maxima over t >= settle_s).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Metrics {
    /// Start of the evaluation window, s.
    pub settle_s: f64,
    /// RMS of heading - theta_d (the true state when simulated), rad.
    pub heading_rms_error_rad: f64,
    /// max |heading - theta_d|, rad.
    pub heading_max_abs_error_rad: f64,
    /// RMS of tilt - alpha_d, rad.
    pub tilt_rms_rad: f64,
    /// max |tilt - alpha_d|, rad.
    pub tilt_max_abs_rad: f64,
    /// max |v|, m/s.
    pub speed_max_abs_mps: f64,
    /// RMS of v - v_ref (v_ref = the scenario's speed reference, else the initial speed), m/s.
    pub speed_rms_error_mps: f64,
    /// max |wheel torque| (applied when simulated, else commanded), N m.
    pub torque_max_abs_nm: f64,
    /// max of ||W1||, ||W3||.
    pub weight_norm_max: f64,
}

impl Metrics {
    /// The metrics in [`METRIC_KEYS`]' order (the one place that pairs fields and keys).
    pub fn to_array(&self) -> [f64; METRIC_KEYS.len()] {
        [
            self.settle_s,
            self.heading_rms_error_rad,
            self.heading_max_abs_error_rad,
            self.tilt_rms_rad,
            self.tilt_max_abs_rad,
            self.speed_max_abs_mps,
            self.speed_rms_error_mps,
            self.torque_max_abs_nm,
            self.weight_norm_max,
        ]
    }

    /// The metrics from values in [`METRIC_KEYS`]' order ([`Metrics::to_array`]'s inverse).
    pub fn from_array(v: [f64; METRIC_KEYS.len()]) -> Metrics {
        let [
            settle_s,
            heading_rms_error_rad,
            heading_max_abs_error_rad,
            tilt_rms_rad,
            tilt_max_abs_rad,
            speed_max_abs_mps,
            speed_rms_error_mps,
            torque_max_abs_nm,
            weight_norm_max,
        ] = v;
        Metrics {
            settle_s,
            heading_rms_error_rad,
            heading_max_abs_error_rad,
            tilt_rms_rad,
            tilt_max_abs_rad,
            speed_max_abs_mps,
            speed_rms_error_mps,
            torque_max_abs_nm,
            weight_norm_max,
        }
    }

    /// Why these metrics miss the acceptance bounds after settling (heading RMS error and
    /// max |tilt| each under 0.05 rad), or None when they meet them.
    pub fn outside_bounds(&self) -> Option<String> {
        const BOUND_RAD: f64 = 0.05;
        let outside = |x: f64| x.is_nan() || x >= BOUND_RAD;
        let mut why = Vec::new();
        if outside(self.heading_rms_error_rad) {
            why.push(format!("heading RMS {}", self.heading_rms_error_rad));
        }
        if outside(self.tilt_max_abs_rad) {
            why.push(format!("max |tilt| {}", self.tilt_max_abs_rad));
        }
        (!why.is_empty()).then(|| why.join(", "))
    }
}

/// The keys of summary.json's `metrics`, in [`Metrics`]' order.
pub const METRIC_KEYS: [&str; 9] = [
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

/// An angle in (-pi, pi], the same angle less whole turns (a non-finite one as it is).
fn shortest_way_round(x: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    if !x.is_finite() {
        return x;
    }
    let e = x.rem_euclid(TAU);
    if e > PI { e - TAU } else { e }
}

/// One sample of what summary.json's `metrics` are computed from.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct MetricSample {
    /// Time of the sample, s.
    pub t: f64,
    /// heading - theta_d, rad (counted the shortest way round, in (-pi, pi], as the
    /// controllers count it: a car that turned to the reference plus a whole turn is on it).
    pub heading_error: f64,
    /// tilt - alpha_d, rad.
    pub tilt_error: f64,
    /// v, m/s.
    pub speed: f64,
    /// v - v_ref, m/s.
    pub speed_error: f64,
    /// Wheel torques (left, right), N m.
    pub torques: [f64; 2],
    /// Weight norms of the two networks.
    pub weight_norms: [f64; 2],
}

/// Accumulates the summary metrics sample by sample, keeping no rows: the one definition of
/// summary.json's `metrics`, used by the offline study and by the gateway (errors and maxima over
/// t >= settle_s; infinite errors when nothing was left after settle_s, e.g. a fall).
#[derive(Debug, Clone, Default)]
pub struct MetricsAccumulator {
    settle_s: f64,
    n: u64,
    heading_sq: f64,
    tilt_sq: f64,
    speed_sq: f64,
    m: Metrics,
}

impl MetricsAccumulator {
    /// Errors and maxima over t >= `settle_s`.
    pub fn new(settle_s: f64) -> Self {
        MetricsAccumulator {
            settle_s,
            m: Metrics {
                settle_s,
                ..Metrics::default()
            },
            ..Self::default()
        }
    }

    /// Adds one sample (ignored before settle_s).
    pub fn add(&mut self, s: &MetricSample) {
        if s.t + 1e-9 < self.settle_s {
            return;
        }
        let m = &mut self.m;
        self.n += 1;
        let heading_error = shortest_way_round(s.heading_error);
        self.heading_sq += heading_error * heading_error;
        self.tilt_sq += s.tilt_error * s.tilt_error;
        self.speed_sq += s.speed_error * s.speed_error;
        m.heading_max_abs_error_rad = m.heading_max_abs_error_rad.max(heading_error.abs());
        m.tilt_max_abs_rad = m.tilt_max_abs_rad.max(s.tilt_error.abs());
        m.speed_max_abs_mps = m.speed_max_abs_mps.max(s.speed.abs());
        m.torque_max_abs_nm = m
            .torque_max_abs_nm
            .max(s.torques[0].abs())
            .max(s.torques[1].abs());
        m.weight_norm_max = m
            .weight_norm_max
            .max(s.weight_norms[0])
            .max(s.weight_norms[1]);
    }

    /// The metrics so far.
    pub fn metrics(&self) -> Metrics {
        let mut m = self.m;
        if self.n == 0 {
            // Fell before settling: nothing to average over; report the failure as infinite error.
            m.heading_rms_error_rad = f64::INFINITY;
            m.heading_max_abs_error_rad = f64::INFINITY;
            m.tilt_rms_rad = f64::INFINITY;
            m.tilt_max_abs_rad = f64::INFINITY;
            m.speed_rms_error_mps = f64::INFINITY;
            return m;
        }
        let n = self.n as f64;
        m.heading_rms_error_rad = (self.heading_sq / n).sqrt();
        m.tilt_rms_rad = (self.tilt_sq / n).sqrt();
        m.speed_rms_error_mps = (self.speed_sq / n).sqrt();
        m
    }
}

/// Accumulates the summary metrics cycle by cycle (no rows kept), with the one definition of the
/// metrics ([`MetricsAccumulator`], shared with the offline study), plus
/// the fall detection.
#[derive(Debug, Clone, Default)]
pub struct RowMetrics {
    fall_tilt: f64,
    v_ref_default: f64,
    fell: bool,
    inner: MetricsAccumulator,
}

impl RowMetrics {
    /// Errors and maxima over t >= `settle_s`; `fell` once |tilt| > `fall_tilt`. The speed
    /// error is against each row's `ref_speed`, or `v_ref_default` where that is NaN (no speed
    /// reference: the offline study's convention, the initial speed).
    pub fn new(settle_s: f64, fall_tilt: f64, v_ref_default: f64) -> Self {
        RowMetrics {
            fall_tilt,
            v_ref_default,
            fell: false,
            inner: MetricsAccumulator::new(settle_s),
        }
    }

    /// For a scenario's run: its settling time, and its speed reference (else its initial
    /// speed) where a row has none.
    pub fn for_scenario(s: &wipcar_sim_ecu::scenario::Scenario, fall_tilt: f64) -> Self {
        RowMetrics::new(
            s.settle_s,
            fall_tilt,
            s.reference.speed.unwrap_or(s.initial.speed),
        )
    }

    /// Adds one cycle. Uses the ground truth when there is one (the demo: true state, applied
    /// torques), else the measurements and commands (a vehicle). Same definitions as the offline
    /// study: heading error = heading - theta_d, tilt error = tilt - alpha_d.
    pub fn add(&mut self, r: &CycleRow) {
        let (heading, tilt, speed, torque) = match &r.truth {
            Some(tr) => (tr.zeta[0], tr.zeta[2], tr.zeta_dot[1], tr.applied_torque),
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
        self.inner.add(&MetricSample {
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
    fn metrics_only_after_settle_and_fell_any_time() {
        let mut acc = RowMetrics::new(5.0, 0.6, 0.0);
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
        let empty = RowMetrics::new(5.0, 0.6, 0.0).metrics();
        assert!(empty.heading_rms_error_rad.is_infinite());
    }

    /// A car on its reference plus whole turns has no heading error; 4 rad off is 2.28 the
    /// other way.
    #[test]
    fn heading_errors_count_the_shortest_way_round() {
        let mut acc = MetricsAccumulator::new(0.0);
        let at = |t: f64, heading_error: f64| MetricSample {
            t,
            heading_error,
            ..MetricSample::default()
        };
        acc.add(&at(0.0, 2.0 * std::f64::consts::TAU + 0.01));
        acc.add(&at(1.0, -std::f64::consts::TAU - 0.02));
        assert!((acc.m.heading_max_abs_error_rad - 0.02).abs() < 1e-12);
        acc.add(&at(2.0, 4.0));
        let m = acc.m.heading_max_abs_error_rad;
        assert!((m - (std::f64::consts::TAU - 4.0)).abs() < 1e-12, "{m}");
    }
}
