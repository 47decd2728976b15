//! The end of a demo with the vehicle as a second process (real time or lockstep): the
//! simulated vehicle writes truth.csv (on its own clock, the scenario's time), the gateway keeps
//! its rows; each row gets the truth at or just before its time; then run.csv, summary.json and
//! the figures.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use super::demo::{self, DemoError};
use super::metrics::RowMetrics;
use super::summary::{self, RunIdentity, Summary};
use crate::config::GatewayConfig;
use crate::control_cycle::ControlCore;
use crate::record::{CycleRow, RunCsv, Truth};
use crate::supervisor::{FaultRecord, SupState};

/// What the gateway side of a two-process run ends with.
pub struct GatewaySide<'a> {
    /// The run's core (counters, faults, controller name).
    pub core: &'a ControlCore,
    /// The supervisor's fault records on the scenario's clock.
    pub faults: &'a [FaultRecord],
    /// The supervisor's state at the end.
    pub final_state: SupState,
    /// One row per control cycle, without truth yet.
    pub rows: Vec<CycleRow>,
}

/// Joins `sim_dir`/truth.csv to the rows and writes run.csv, summary.json and the figures in
/// `out`. Returns the summary and every file of the run (can.log and telemetry.tlog, written
/// before, included), in the order the terminal summary lists them.
pub fn finish_two_process(
    out: &Path,
    sim_dir: &Path,
    cfg: &GatewayConfig,
    id: &RunIdentity<'_>,
    gw: GatewaySide<'_>,
) -> anyhow::Result<(Summary, Vec<PathBuf>)> {
    let truth_path = sim_dir.join("truth.csv");
    let mut rows = gw.rows;
    merge_truth(&mut rows, &read_truth(&truth_path)?);
    let csv_path = out.join("run.csv");
    let named = |e: std::io::Error| DemoError::Output {
        path: csv_path.clone(),
        reason: e.to_string(),
    };
    let mut csv =
        RunCsv::new(BufWriter::new(File::create(&csv_path).map_err(named)?)).map_err(named)?;
    let mut metrics = RowMetrics::for_scenario(id.scenario, cfg.limits.fall_tilt_rad);
    for r in &rows {
        metrics.add(r);
        csv.write(r).map_err(named)?;
    }
    csv.finish().map_err(named)?;
    let s = summary::summary(id, gw.core, &metrics, gw.faults, gw.final_state);
    summary::write_summary(&out.join("summary.json"), &s)?;
    let mut files = vec![
        out.join("summary.json"),
        csv_path,
        out.join("can.log"),
        out.join("telemetry.tlog"),
    ];
    let mcap = out.join(crate::run_mcap::FILE_NAME);
    if mcap.exists() {
        files.insert(3, mcap);
    }
    files.extend(demo::figures(
        out,
        &format!("gateway {}", gw.core.controller_name()),
    )?);
    files.push(truth_path);
    let sim_stdout = sim_dir.join("stdout.txt");
    if sim_stdout.exists() {
        files.push(sim_stdout);
    }
    Ok((s, files))
}

/// Reads the simulator's truth.csv: (scenario t, truth) rows in time order.
pub fn read_truth(path: &Path) -> Result<Vec<(f64, Truth)>, DemoError> {
    let text = std::fs::read_to_string(path).map_err(|e| DemoError::Output {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    let columns = text.lines().next().map_or(0, |h| h.split(',').count());
    if columns < 14 {
        return Err(DemoError::Output {
            path: path.to_path_buf(),
            reason: format!("header: {columns} columns, expected at least 14"),
        });
    }
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let bad = |reason: String| DemoError::Output {
            path: path.to_path_buf(),
            reason: format!("line {}: {reason}", i + 1),
        };
        // The first 14 columns are the numbers used here (the rest: the vehicle's state, ...).
        let v = line
            .split(',')
            .take(14)
            .enumerate()
            .map(|(c, x)| {
                x.trim()
                    .parse::<f64>()
                    .map_err(|_| bad(format!("column {}: {x:?} is not a number", c + 1)))
            })
            .collect::<Result<Vec<f64>, DemoError>>()?;
        let n = line.split(',').count();
        if n != columns {
            return Err(bad(format!("{n} columns, the header has {columns}")));
        }
        out.push((
            v[0],
            Truth {
                zeta: [v[1], v[2], v[3]],
                zeta_dot: [v[4], v[5], v[6]],
                applied_torque: [v[9], v[10]],
                disturbance: [v[11], v[12], v[13]],
            },
        ));
    }
    Ok(out)
}

/// Adds the truth nearest at or before each row's scenario time (rows before the release
/// from the stand get the first truth row).
pub fn merge_truth(rows: &mut [CycleRow], truth: &[(f64, Truth)]) {
    let mut k = 0;
    for r in rows.iter_mut() {
        while k + 1 < truth.len() && truth[k + 1].0 <= r.t + 1e-9 {
            k += 1;
        }
        r.truth = truth.get(k).map(|t| t.1);
    }
}
