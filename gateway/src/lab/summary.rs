//! summary.json: its types (the keys of `shared/notes/interfaces.md`), the faults list (each
//! injected fault with its detection), the summary of a finished run, its file and the lines the
//! demo prints.

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::Serialize;
use wipcar_sim_ecu::scenario::Scenario;

use super::demo::DemoError;
use super::metrics::{Metrics, RowMetrics};
use super::pacer::PaceReport;
use crate::control_cycle::ControlCore;
use crate::supervisor::{FaultRecord, SupState};

/// summary.json.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// Scenario name (or "vehicle").
    pub scenario: String,
    /// Controller name.
    pub controller: String,
    /// The gains preset: "default" or "paper".
    pub preset: &'static str,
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
    /// How time ran.
    pub clock: ClockBlock,
    /// Faults: injected (when simulated) and detected.
    pub faults: Vec<FaultEntry>,
    /// Supervisor state at the end.
    pub final_state: String,
}

/// summary.json `bus`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct BusCounters {
    /// The bus between the gateway and the vehicle: "inproc", "tcp" (socketcand) or
    /// "socketcan".
    pub transport: &'static str,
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
}

/// summary.json `clock`: how time ran.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct ClockBlock {
    /// "lockstep" (simulated time, the vehicle model and the gateway stepping together; the
    /// timing block's latencies are compute times then) or "wall" (free-running threads on the
    /// monotonic clock).
    pub mode: &'static str,
    /// Requested simulated seconds per wall second; `null` when unpaced (`--fast`) or on the
    /// wall clock.
    pub pace: Option<f64>,
    /// Simulated time over wall time, as achieved.
    pub real_time_factor: f64,
    /// Host stalls of 10 ms or more: absorbed by lockstep (the world paused), or seen by the
    /// stall detector beside a wall-clock run.
    pub stalls: u64,
    /// The longest of them, ms.
    pub longest_stall_ms: f64,
}

impl ClockBlock {
    /// The block of a lockstep run, from its pacer.
    pub fn lockstep(r: &PaceReport) -> Self {
        ClockBlock {
            mode: "lockstep",
            pace: r.pace,
            real_time_factor: r.real_time_factor,
            stalls: r.stalls,
            longest_stall_ms: r.longest_stall.as_secs_f64() * 1e3,
        }
    }

    /// The block of a wall-clock run: its stall detector's figures.
    pub fn wall(stalls: &PaceReport) -> Self {
        ClockBlock {
            mode: "wall",
            pace: None,
            ..ClockBlock::lockstep(stalls)
        }
    }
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

/// summary.json's faults list: each injected fault with the first detection at or after its
/// start (kind = the injected kind), then every detection no injected fault explains (kind =
/// the gateway's cause, t = its detection time).
pub fn fault_entries(scenario: Option<&Scenario>, detected: &[FaultRecord]) -> Vec<FaultEntry> {
    let mut used = vec![false; detected.len()];
    let mut out = Vec::new();
    if let Some(s) = scenario {
        for f in &s.fault {
            let hit = detected.iter().enumerate().find(|(i, d)| {
                !used[*i] && d.t.as_secs_f64() + 1e-9 >= f.t && d.cause.name() != "estop_request"
            });
            match hit {
                Some((i, d)) => {
                    used[i] = true;
                    out.push(FaultEntry {
                        t: f.t,
                        kind: f.kind.name().to_string(),
                        detected_t: Some(d.t.as_secs_f64()),
                        action: d.action.name().to_string(),
                        detected_as: Some(d.cause.name().to_string()),
                        fault_code: Some(d.cause.code().label().to_string()),
                    });
                }
                None => out.push(FaultEntry {
                    t: f.t,
                    kind: f.kind.name().to_string(),
                    detected_t: None,
                    action: "none".to_string(),
                    detected_as: None,
                    fault_code: None,
                }),
            }
        }
    }
    for (i, d) in detected.iter().enumerate() {
        if !used[i] {
            out.push(FaultEntry {
                t: d.t.as_secs_f64(),
                kind: d.cause.name().to_string(),
                detected_t: Some(d.t.as_secs_f64()),
                action: d.action.name().to_string(),
                detected_as: Some(d.cause.name().to_string()),
                fault_code: Some(d.cause.code().label().to_string()),
            });
        }
    }
    out
}

/// What a run was: its scenario, length and clock.
#[derive(Debug, Clone, Copy)]
pub struct RunIdentity<'a> {
    /// The scenario run.
    pub scenario: &'a Scenario,
    /// Its length, s.
    pub duration_s: f64,
    /// How time ran.
    pub clock: ClockBlock,
    /// `bus.transport`.
    pub transport: &'static str,
}

/// The summary of a finished run: `detected` are the supervisor's fault records on the
/// scenario's clock, matched to the scenario's injected faults.
pub fn summary(
    id: &RunIdentity<'_>,
    core: &ControlCore,
    metrics: &RowMetrics,
    detected: &[FaultRecord],
    final_state: SupState,
) -> Summary {
    let ic = core.input_counters();
    let (tx, _) = core.tx_counters();
    let tm = core.timing();
    Summary {
        scenario: id.scenario.name.clone(),
        controller: core.controller_name().to_string(),
        preset: core.preset().label(),
        seed: id.scenario.seed,
        duration_s: id.duration_s,
        fell: metrics.fell(),
        metrics: metrics.metrics(),
        bus: BusCounters {
            transport: id.transport,
            frames_rx: ic.frames_rx,
            frames_tx: tx,
            decode_errors: ic.decode_errors,
            e2e_errors: ic.e2e_errors,
            timeouts: ic.timeouts,
        },
        timing: Timing {
            control_rate_hz: tm.rate_hz(),
            cycles: tm.cycles(),
            overruns: tm.overruns(),
            latency_us_p50: tm.latency.quantile_us(0.5),
            latency_us_p99: tm.latency.quantile_us(0.99),
            latency_us_max: tm.latency.max_us(),
            jitter_us_p99: tm.jitter.quantile_us(0.99),
        },
        clock: id.clock,
        faults: fault_entries(Some(id.scenario), detected),
        final_state: final_state.name().to_string(),
    }
}

/// Writes summary.json.
pub fn write_summary(path: &Path, s: &Summary) -> Result<(), DemoError> {
    let text = serde_json::to_string_pretty(s).map_err(|e| DemoError::Output {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    std::fs::write(path, text + "\n").map_err(|e| DemoError::Output {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })
}

/// Prints the demo's summary lines and the files it wrote.
pub fn print_summary(s: &Summary, files: &[PathBuf], wall: Duration) {
    let m = &s.metrics;
    println!();
    println!(
        "wipcar-gateway demo: scenario {} ({} s, seed {}), controller {}, bus {}, wall {:.2} s",
        s.scenario,
        s.duration_s,
        s.seed,
        s.controller,
        s.bus.transport,
        wall.as_secs_f64()
    );
    let c = &s.clock;
    println!(
        "  clock                     {}{}, {:.1}x real time, {} host stalls {} (longest {:.0} ms)",
        c.mode,
        c.pace.map_or(
            if c.mode == "lockstep" {
                ", unpaced".to_string()
            } else {
                String::new()
            },
            |p| format!(", paced at {p}x")
        ),
        c.real_time_factor,
        c.stalls,
        if c.mode == "lockstep" {
            "absorbed"
        } else {
            "seen"
        },
        c.longest_stall_ms
    );
    println!("  fell                      {}", s.fell);
    println!("  final state               {}", s.final_state);
    println!(
        "  heading RMS error (t>={:.0}s) {:.4} rad",
        m.settle_s, m.heading_rms_error_rad
    );
    println!(
        "  heading max |error|       {:.4} rad",
        m.heading_max_abs_error_rad
    );
    println!(
        "  tilt RMS / max |tilt|     {:.5} / {:.5} rad",
        m.tilt_rms_rad, m.tilt_max_abs_rad
    );
    println!("  speed max |v|             {:.3} m/s", m.speed_max_abs_mps);
    println!("  torque max |tau|          {:.1} N m", m.torque_max_abs_nm);
    println!("  weight norm max           {:.3}", m.weight_norm_max);
    println!(
        "  cycles {} at {:.1} Hz, overruns {}, latency p50/p99/max {:.1}/{:.1}/{:.1} us, jitter p99 {:.1} us",
        s.timing.cycles,
        s.timing.control_rate_hz,
        s.timing.overruns,
        s.timing.latency_us_p50,
        s.timing.latency_us_p99,
        s.timing.latency_us_max,
        s.timing.jitter_us_p99
    );
    println!(
        "  bus rx {} tx {} decode errors {} e2e errors {} timeouts {}",
        s.bus.frames_rx, s.bus.frames_tx, s.bus.decode_errors, s.bus.e2e_errors, s.bus.timeouts
    );
    for f in &s.faults {
        println!(
            "  fault {} at {:.3} s: detected {} -> {}",
            f.kind,
            f.t,
            f.detected_t
                .map_or("never".to_string(), |t| format!("at {t:.3} s")),
            f.action
        );
    }
    println!("files:");
    for f in files {
        println!("  {}", f.display());
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::lab::metrics::METRIC_KEYS;

    #[test]
    fn summary_keys_are_exactly_the_interface() {
        let s = Summary {
            scenario: "paper".into(),
            controller: "neural-adaptive".into(),
            preset: "default",
            seed: 1,
            duration_s: 30.0,
            fell: false,
            metrics: Metrics::default(),
            bus: BusCounters::default(),
            timing: Timing::default(),
            clock: ClockBlock {
                mode: "lockstep",
                pace: None,
                ..ClockBlock::default()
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
            "preset",
            "seed",
            "duration_s",
            "fell",
            "metrics",
            "bus",
            "timing",
            "clock",
            "faults",
            "final_state",
        ];
        top.sort();
        assert_eq!(keys(&v), top);
        let mut m = METRIC_KEYS.to_vec();
        m.sort_unstable();
        assert_eq!(keys(&v["metrics"]), m);
        let mut b = vec![
            "transport",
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
        ];
        t.sort();
        assert_eq!(keys(&v["timing"]), t);
        let f = &v["faults"][0];
        for k in ["t", "kind", "detected_t", "action"] {
            assert!(f.get(k).is_some(), "{k}");
        }
        let mut c = vec![
            "mode",
            "pace",
            "real_time_factor",
            "stalls",
            "longest_stall_ms",
        ];
        c.sort();
        assert_eq!(keys(&v["clock"]), c);
        assert_eq!(v["clock"]["mode"], "lockstep");
        assert!(v["clock"]["pace"].is_null());
    }
}
