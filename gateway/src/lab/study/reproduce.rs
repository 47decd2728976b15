//! `wipcar-gateway study reproduce`: the paper's Figs. 3-6 with the paper's own gains, in the
//! conditions where continuous-time gains hold, beside the deployable defaults through the
//! gateway's loop.
//!
//! Four runs of one scenario (default: the paper's), one table, one set of figures:
//! - **paper gains, paper conditions** (offline, `super::run`): the `paper` preset
//!   ([`NeuralAdaptiveConfig::paper_for`](wipcar_controller::NeuralAdaptiveConfig::paper_for)
//!   the vehicle: printed gains, eq. (15)'s feed-forward, the nominal inversion) with controller
//!   and plant at a fine step (`--rate`, default 10 kHz), no delay, no motor lag and no
//!   saturation (the paper prints no motor limit); and PD at the printed gains in the same loop
//!   (the paper's figures compare "three control approaches" without naming the other two);
//! - **paper gains, gateway loop** and **defaults, gateway loop**: `demo --fast`'s path (the
//!   gateway's control cycle against the emulated ECUs on the in-process bus, 500 Hz, one period
//!   of bus delay, 5 ms motor lag, 200 N m), `preset` paper and default.
//!
//! Writes `DIR/reproduce.md` (the table, printed too), the figures
//! `DIR/{heading,tilt,velocity,torques}.png` of all four, and per run `summary.json` (naming
//! the preset) and `run.csv` (the offline runs' rows thinned to the gateway's 500 Hz, so the
//! files stay small): `DIR/paper-conditions/{neural-adaptive,pd}/`, `DIR/gateway-paper/`,
//! `DIR/gateway-default/`.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, anyhow, bail};
use wipcar_controller::ControllerKind;
use wipcar_dbc::Database;
use wipcar_sim_ecu::scenario::Scenario;

use super::outputs::write_run_dir;
use super::{LoopConfig, RunResult, run};
use crate::controllers::Preset;
use crate::lab::lockstep_demo::{LockstepOptions, run_lockstep};
use crate::lab::metrics::Metrics;
use crate::lab::plot::{RunSeries, paper_figures};

/// `study reproduce`'s options.
#[derive(Debug, Clone, clap::Args)]
pub struct ReproduceArgs {
    /// Output directory.
    #[arg(long, default_value = "out/reproduce")]
    pub out: PathBuf,
    /// Scenario file (default: the embedded scenarios/paper.toml).
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Controller and plant rate of the paper-conditions runs, Hz (2000 to 100000; the
    /// printed tilt gain puts a pole at -6000 1/s, which a step of 1/rate must resolve).
    #[arg(long, default_value_t = 10_000.0, allow_hyphen_values = true)]
    pub rate: f64,
    /// Run length, s (default: the scenario's; at least its settling time plus 1 s).
    #[arg(long, allow_hyphen_values = true)]
    pub duration: Option<f64>,
}

/// A motor limit no run reaches: the paper prints none.
const UNLIMITED_NM: f64 = 1e6;

/// One row of the table.
struct Line {
    label: String,
    conditions: String,
    fell: bool,
    metrics: Metrics,
    /// max |torque| over the whole run (the metrics start at settle_s), N m.
    peak_torque: f64,
}

/// max |applied torque| of a series.
fn peak(s: &RunSeries) -> f64 {
    s.torque_left
        .iter()
        .chain(&s.torque_right)
        .fold(0.0, |m: f64, x| m.max(x.abs()))
}

/// Runs `study reproduce`.
pub fn reproduce(a: &ReproduceArgs) -> Result<()> {
    let mut s = match &a.scenario {
        Some(p) => Scenario::from_path(p)?,
        None => Scenario::paper()?,
    };
    if !(a.rate.is_finite() && (2000.0..=100_000.0).contains(&a.rate) && a.rate.fract() == 0.0) {
        bail!(
            "--rate {}: must be a whole number of Hz from 2000 to 100000",
            a.rate
        );
    }
    if let Some(d) = a.duration {
        if !(d.is_finite() && d >= s.settle_s + 1.0 && d <= 3600.0) {
            bail!(
                "--duration {d}: must be from the scenario's settling time + 1 s ({} s) to 3600 s",
                s.settle_s + 1.0
            );
        }
        s.duration_s = d;
    }
    let out = &a.out;
    std::fs::create_dir_all(out)
        .with_context(|| format!("--out {}: cannot create", out.display()))?;
    let started = Instant::now();
    let mut lines = Vec::new();
    let mut series = Vec::new();

    paper_conditions(&s, a.rate, out, &mut lines, &mut series)?;
    gateway_loop(&s, out, &mut lines, &mut series)?;

    let files = paper_figures(out, &series)?;
    let table = table(&s, &lines);
    std::fs::write(out.join("reproduce.md"), &table)
        .with_context(|| format!("{}: cannot write reproduce.md", out.display()))?;
    print!("{table}");
    for f in files {
        println!("wrote {}", f.display());
    }
    println!(
        "wrote {} in {:.1} s",
        out.join("reproduce.md").display(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

/// The paper's gains (neural-adaptive and PD) offline at `rate`, no delay, no lag, no
/// saturation.
fn paper_conditions(
    s: &Scenario,
    rate: f64,
    out: &std::path::Path,
    lines: &mut Vec<Line>,
    series: &mut Vec<RunSeries>,
) -> Result<()> {
    // The paper's conditions: a fine step, no delay, no lag, no saturation.
    let mut fine = s.clone();
    fine.sim.plant_rate_hz = rate as u32;
    let lc = LoopConfig {
        delay_periods: 0,
        motor_lag_s: 0.0,
        rated_torque: UNLIMITED_NM,
        time_steps: false,
        ..LoopConfig::with_rate(&fine, rate).map_err(|e| anyhow!("--rate {}: {e}", rate))?
    };
    let conditions = format!(
        "offline, {} kHz, no delay, no motor lag, no saturation",
        rate / 1000.0
    );
    let dir = out.join("paper-conditions");
    // run.mcap's /can channels: the vehicle's database (these runs have no bus).
    let db = crate::lab::demo::load_dbc(None)?;
    for kind in [ControllerKind::NeuralAdaptive, ControllerKind::Pd] {
        let mut c = crate::controllers::build(
            kind,
            Preset::Paper,
            &toml::Table::new(),
            crate::lab::model_params(&fine.vehicle),
            UNLIMITED_NM,
        )?;
        let r = run(&fine, c.as_mut(), &lc)?;
        let label = format!("{} paper gains, paper conditions", r.controller);
        let peak_torque = peak(&RunSeries::from_rows(&label, &r.rows));
        let r = thinned(r, rate / 500.0);
        write_run(&dir.join(r.controller), &fine, &r, &db)?;
        series.push(RunSeries::from_rows(&label, &r.rows));
        lines.push(Line {
            label,
            conditions: conditions.clone(),
            fell: r.fell,
            metrics: r.metrics,
            peak_torque,
        });
    }

    Ok(())
}

/// The gateway's loop (`demo --fast`'s path) with the paper preset and the defaults.
fn gateway_loop(
    s: &Scenario,
    out: &std::path::Path,
    lines: &mut Vec<Line>,
    series: &mut Vec<RunSeries>,
) -> Result<()> {
    // The gateway's loop (demo --fast), the paper's gains and the defaults.
    let db = crate::lab::demo::load_dbc(None)?;
    for (preset, name) in [
        (Preset::Paper, "gateway-paper"),
        (Preset::Default, "gateway-default"),
    ] {
        let mut cfg = crate::lab::demo::demo_config(s, "inproc", ControllerKind::NeuralAdaptive);
        cfg.controller.preset = preset;
        cfg.telemetry.mavlink.clear();
        let dir = out.join(name);
        // can.log beside run.mcap: its /can/raw is every line of it, as in a demo's directory.
        let opts = LockstepOptions::unpaced(dir.clone());
        let res = run_lockstep(s, &db, &cfg, &opts, None).map_err(|e| anyhow!("{name}: {e}"))?;
        let label = format!("neural-adaptive {} gains, gateway loop", preset.label());
        let sr = RunSeries::from_csv(&label, &dir.join("run.csv"))?;
        let peak_torque = peak(&sr);
        series.push(sr);
        lines.push(Line {
            peak_torque,
            label,
            conditions: format!(
                "demo --fast: bus, {} Hz, one period of delay, motor lag {} s, {} N m",
                cfg.control.rate_hz, s.motors.lag_s, cfg.limits.torque_nm
            ),
            fell: res.summary.fell,
            metrics: res.summary.metrics,
        });
    }
    Ok(())
}

/// `DIR/run.csv`, `DIR/run.mcap` and `DIR/summary.json` (the study's, naming the preset:
/// "paper").
fn write_run(dir: &std::path::Path, s: &Scenario, r: &RunResult, db: &Database) -> Result<()> {
    write_run_dir(dir, s, r, db, |summary| {
        summary["preset"] = Preset::Paper.label().into();
    })?;
    Ok(())
}

/// Every `every`-th row of `r` (and the last), for files and figures at the gateway's rate;
/// the metrics stay those of every row.
fn thinned(mut r: RunResult, every: f64) -> RunResult {
    let every = (every.round() as usize).max(1);
    let last = r.rows.len().saturating_sub(1);
    let mut i = 0;
    r.rows.retain(|_| {
        let keep = i % every == 0 || i == last;
        i += 1;
        keep
    });
    r
}

fn table(s: &Scenario, lines: &[Line]) -> String {
    let mut t = format!(
        "Scenario `{}` ({} s, seed {}); metrics over t >= {} s on the true state.\n\n\
         | run | loop | fell | heading RMS err (rad) | heading max err (rad) | tilt RMS (rad) | \
         tilt max (rad) | speed max (m/s) | torque max (N m) | weight norm max | \
         torque peak, whole run (N m) |\n\
         | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n",
        s.name, s.duration_s, s.seed, s.settle_s
    );
    for l in lines {
        let m = &l.metrics;
        t += &format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            l.label,
            l.conditions,
            if l.fell { "yes" } else { "no" },
            num(m.heading_rms_error_rad, 4),
            num(m.heading_max_abs_error_rad, 4),
            sci(m.tilt_rms_rad),
            sci(m.tilt_max_abs_rad),
            num(m.speed_max_abs_mps, 3),
            num(m.torque_max_abs_nm, 1),
            num(m.weight_norm_max, 2),
            num(l.peak_torque, 1),
        );
    }
    t
}

fn num(x: f64, digits: usize) -> String {
    if x.is_finite() {
        format!("{x:.digits$}")
    } else {
        "-".into()
    }
}

fn sci(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.1e}")
    } else {
        "-".into()
    }
}
