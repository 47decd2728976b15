//! The study's files: `DIR/<controller>/{run.csv,summary.json,run.mcap}` and the metrics table.
//!
//! A study run has no bus: its run.mcap holds `/controller` (one per run.csv row, the
//! controller's internals included), `/truth` (the plant, one per row) and `/supervisor` (armed
//! from the first row, then the fall as a `tilt_limit` fault), on the run's own time axis;
//! `/can/*`, `/mavlink/*` and `/log` are there, empty (the same channels as a demo's, so the
//! Foxglove and PlotJuggler layouts open it).

use std::path::Path;

use super::{Row, RunResult, StudyError};
use crate::control_cycle::CycleReport;
use crate::inputs::InputSnapshot;
use crate::lab::lockstep_run::truth_of_state;
use crate::record::{CycleRow, RunCsv};
use crate::run_mcap::{McapItem, RunMcap};
use crate::supervisor::{Decision, FaultAction, FaultCause, FaultCode, FaultRecord, SupState};
use std::time::Duration;
use wipcar_dbc::Database;
use wipcar_sim_ecu::scenario::Scenario;

/// A study row as run.csv's row: state `armed`, or `fault` once fallen; the plant's state as
/// the truth.
pub fn cycle_row(r: &Row) -> CycleRow {
    let (m, x) = (&r.meas, &r.truth);
    CycleRow {
        t: r.t,
        state: if r.fell { "fault" } else { "armed" },
        ref_heading: r.ref_heading,
        ref_tilt: r.ref_tilt,
        ref_speed: r.ref_speed,
        meas_heading: m.heading,
        meas_tilt: m.tilt,
        meas_heading_rate: m.heading_rate,
        meas_tilt_rate: m.tilt_rate,
        meas_speed: m.speed,
        truth: Some(truth_of_state(
            x,
            [r.applied.left, r.applied.right],
            r.disturbance,
        )),
        cmd_torque: [r.cmd.left, r.cmd.right],
        weight_norm_heading: r.internals.weight_norm_heading,
        weight_norm_tilt: r.internals.weight_norm_tilt,
        cycle_latency_us: r.cycle_latency_us,
    }
}

/// A study row as the gateway's cycle report: the supervisor armed until the fall, then in
/// FAULT by `tilt_limit` (the study's own fall test); every cycle runs on its sample (no bus,
/// so "triggered" and never overrun); the controller's torques before the plant's clamp.
fn cycle_report(r: &Row, prev_fell: bool) -> CycleReport {
    let state = if r.fell {
        SupState::Fault
    } else {
        SupState::Armed
    };
    let falls_now = r.fell && !prev_fell;
    let now = Duration::try_from_secs_f64(r.t).unwrap_or_default();
    CycleReport {
        row: cycle_row(r),
        decision: Decision {
            state,
            fault_code: if r.fell {
                FaultCode::TiltLimit
            } else {
                FaultCode::None
            },
            motors_enabled: !r.fell,
            speed_to_zero: false,
            new_fault: falls_now.then_some(FaultRecord {
                t: now,
                cause: FaultCause::TiltLimit,
                action: FaultAction::TorqueOff,
                from: SupState::Armed,
            }),
            transition: falls_now.then_some((SupState::Armed, SupState::Fault)),
        },
        inputs: InputSnapshot::default(),
        internals: r.internals,
        controller_torque: [r.cmd.left, r.cmd.right],
        triggered: true,
        overran: false,
        tx_failed: 0,
        ref_t: r.t,
        now,
    }
}

/// Writes `rows` as `run.mcap` (see the module's notes), with the channels of `db`.
pub fn write_run_mcap(path: &Path, rows: &[Row], db: &Database) -> Result<(), StudyError> {
    let io = |source| StudyError::Io {
        path: path.display().to_string(),
        source,
    };
    let mut m = RunMcap::create_offline(path, db).map_err(io)?;
    let mut prev_fell = false;
    for r in rows {
        let report = cycle_report(r, prev_fell);
        prev_fell = r.fell;
        m.put(&McapItem::Cycle(report, report.row.truth));
    }
    m.finish().map_err(io)?;
    Ok(())
}

/// Writes `rows` as `run.csv`.
pub fn write_run_csv(path: &Path, rows: &[Row]) -> Result<(), StudyError> {
    let io = |source| StudyError::Io {
        path: path.display().to_string(),
        source,
    };
    let f = std::fs::File::create(path).map_err(io)?;
    let mut w = RunCsv::new(std::io::BufWriter::new(f)).map_err(io)?;
    for r in rows {
        w.write(&cycle_row(r)).map_err(io)?;
    }
    w.finish().map_err(io)?;
    Ok(())
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i]
}

/// `summary.json` for a run, in the interfaces note's format (no bus: the bus block is zero and
/// its transport "none"; the timing block measures the controller's compute time; the clock
/// block says lockstep, unpaced, its real-time factor null: the offline study does not time the
/// whole step).
pub fn summary_json(scenario: &Scenario, r: &RunResult) -> serde_json::Value {
    let mut lat: Vec<f64> = r.rows.iter().map(|x| x.cycle_latency_us).collect();
    lat.sort_by(f64::total_cmp);
    let finite = |x: f64| if x.is_finite() { x } else { f64::MAX };
    let m = &r.metrics;
    serde_json::json!({
        "scenario": scenario.name,
        "controller": r.controller,
        "seed": scenario.seed,
        "duration_s": scenario.duration_s,
        "fell": r.fell,
        "metrics": {
            "settle_s": m.settle_s,
            "heading_rms_error_rad": finite(m.heading_rms_error_rad),
            "heading_max_abs_error_rad": finite(m.heading_max_abs_error_rad),
            "tilt_rms_rad": finite(m.tilt_rms_rad),
            "tilt_max_abs_rad": finite(m.tilt_max_abs_rad),
            "speed_max_abs_mps": m.speed_max_abs_mps,
            "speed_rms_error_mps": finite(m.speed_rms_error_mps),
            "torque_max_abs_nm": m.torque_max_abs_nm,
            "weight_norm_max": m.weight_norm_max,
        },
        "bus": {"transport": "none", "frames_rx": 0, "frames_tx": 0, "decode_errors": 0, "e2e_errors": 0, "timeouts": 0},
        "clock": {"mode": "lockstep", "pace": null, "real_time_factor": null, "stalls": 0, "longest_stall_ms": 0.0},
        "timing": {
            "control_rate_hz": r.loop_config.control_rate_hz,
            "cycles": r.rows.len(),
            "overruns": 0,
            "latency_us_p50": percentile(&lat, 0.5),
            "latency_us_p99": percentile(&lat, 0.99),
            "latency_us_max": lat.last().copied().unwrap_or(0.0),
            "jitter_us_p99": 0.0,
        },
        "offline": {
            "delay_periods": r.loop_config.delay_periods,
            "plant_substeps": r.loop_config.plant_substeps,
            "motor_lag_s": r.loop_config.motor_lag_s,
            "rated_torque": r.loop_config.rated_torque,
            "fall_tilt_rad": r.loop_config.fall_tilt_rad,
            "fell_at_s": r.fell_at,
        },
        "faults": [],
        "final_state": if r.fell { "fault" } else { "armed" },
    })
}

/// Writes `DIR/<controller>/summary.json`, `DIR/<controller>/run.csv` and
/// `DIR/<controller>/run.mcap` (its channels those of `db`).
pub fn write_outputs(
    dir: &Path,
    scenario: &Scenario,
    r: &RunResult,
    db: &Database,
) -> Result<(), StudyError> {
    write_run_dir(&dir.join(r.controller), scenario, r, db, |_| {})
}

/// Writes a run's directory `dir`: run.csv, run.mcap (its channels those of `db`) and
/// summary.json, the latter as [`summary_json`] gives it with `amend`'s changes.
pub fn write_run_dir(
    dir: &Path,
    scenario: &Scenario,
    r: &RunResult,
    db: &Database,
    amend: impl FnOnce(&mut serde_json::Value),
) -> Result<(), StudyError> {
    let io = |path: &Path| {
        let path = path.display().to_string();
        move |source| StudyError::Io { path, source }
    };
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    write_run_csv(&dir.join("run.csv"), &r.rows)?;
    write_run_mcap(&dir.join(crate::run_mcap::FILE_NAME), &r.rows, db)?;
    let path = dir.join("summary.json");
    let mut summary = summary_json(scenario, r);
    amend(&mut summary);
    let text = serde_json::to_string_pretty(&summary)?;
    std::fs::write(&path, text + "\n").map_err(io(&path))
}

/// A markdown table of the metrics of several runs (one row per controller).
pub fn metrics_table(runs: &[RunResult]) -> String {
    let mut s = String::from(
        "| controller | fell | heading RMS err (rad) | heading max err (rad) | tilt RMS (rad) | \
         tilt max (rad) | speed max (m/s) | speed RMS err (m/s) | torque max (N m) | weight norm max |\n\
         | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n",
    );
    for r in runs {
        let m = &r.metrics;
        s += &format!(
            "| {} | {} | {:.4} | {:.4} | {:.5} | {:.5} | {:.3} | {:.3} | {:.1} | {:.2} |\n",
            r.controller,
            if r.fell { "yes" } else { "no" },
            m.heading_rms_error_rad,
            m.heading_max_abs_error_rad,
            m.tilt_rms_rad,
            m.tilt_max_abs_rad,
            m.speed_max_abs_mps,
            m.speed_rms_error_mps,
            m.torque_max_abs_nm,
            m.weight_norm_max
        );
    }
    s
}
