//! `wipcar-gateway study`: the offline study (controllers against the dynamics model, no bus).
//!
//! ```text
//! wipcar-gateway study paper  [--scenario FILE] [--out DIR] [--rate HZ]   three controllers, figures, summaries
//! wipcar-gateway study sweep  [--scenario FILE] [--out FILE.md] [--full]  robustness table (markdown)
//! wipcar-gateway study time   [--rate HZ] [--repeat N]                    time a closed-loop run
//! ```

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, anyhow, bail};
use clap::Subcommand;
use wipcar_controller::ControllerKind;
use wipcar_sim_ecu::scenario::Scenario;

use super::outputs::{metrics_table, write_outputs};
use super::sweep::{SWEEP_CONTROLLERS, sweep, sweep_cases, sweep_table};
use super::{LoopConfig, build_controller, run};
use crate::lab::plot::{RunSeries, paper_figures};

/// `wipcar-gateway study`'s subcommands.
#[derive(Debug, Subcommand)]
pub enum StudyCmd {
    /// The paper's scenario with all three controllers: `DIR/<controller>/{summary.json,run.csv}`,
    /// DIR/{heading,tilt,velocity,torques}.png, DIR/metrics.md.
    Paper {
        /// Scenario file (default: the embedded scenarios/paper.toml).
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Output directory.
        #[arg(long, default_value = "out/study")]
        out: PathBuf,
        /// Controller rate, Hz (it must divide the scenario's plant rate, `[sim] plant_rate_hz`).
        #[arg(long, default_value_t = 500.0, allow_hyphen_values = true)]
        rate: f64,
    },
    /// Robustness sweep without retuning: payload 30..120 kg, com 0.6..1.4 m, disturbance x0..3,
    /// noise 0..10 %; one factor at a time around the paper's values, the corners, and a few
    /// cases beyond those ranges (`--full`: the whole 4 x 3 x 3 x 3 grid).
    Sweep {
        /// Scenario file (default: the embedded scenarios/paper.toml).
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Where to write the markdown table (also printed).
        #[arg(long, default_value = "out/study/sweep.md")]
        out: PathBuf,
        /// The full factorial grid instead of one factor at a time.
        #[arg(long)]
        full: bool,
    },
    /// The paper's Figs. 3-6 with its own gains where they hold, beside the deployable defaults
    /// through the gateway loop: DIR/reproduce.md, DIR/{heading,tilt,velocity,torques}.png.
    Reproduce(super::reproduce::ReproduceArgs),
    /// Times a closed-loop run of the paper's scenario (controller and plant at RATE, no delay
    /// line change) and prints the wall time.
    Time {
        /// Controller rate (and plant rate), Hz (1 to 1000000).
        #[arg(long, default_value_t = 1000.0, allow_hyphen_values = true)]
        rate: f64,
        /// Runs to time (the best and the median are printed; 1 to 1000).
        #[arg(long, default_value_t = 5, allow_hyphen_values = true)]
        repeat: usize,
    },
}

fn load(path: &Option<PathBuf>) -> Result<Scenario> {
    Ok(match path {
        Some(p) => Scenario::from_path(p)?,
        None => Scenario::paper()?,
    })
}

/// Runs a study subcommand.
pub fn study(cmd: StudyCmd) -> Result<()> {
    match cmd {
        StudyCmd::Paper {
            scenario,
            out,
            rate,
        } => paper(&load(&scenario)?, &out, rate),
        StudyCmd::Sweep {
            scenario,
            out,
            full,
        } => sweep_cmd(&load(&scenario)?, &out, full),
        StudyCmd::Time { rate, repeat } => time(rate, repeat),
        StudyCmd::Reproduce(a) => super::reproduce::reproduce(&a),
    }
}

fn paper(s: &Scenario, out: &std::path::Path, rate: f64) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("{}: cannot create", out.display()))?;
    let lc = rate_flag(s, rate)?;
    let mut runs = Vec::new();
    for kind in ControllerKind::ALL {
        let mut c = build_controller(kind, &s.vehicle, lc.rated_torque)?;
        let r = run(s, c.as_mut(), &lc)?;
        write_outputs(out, s, &r)?;
        runs.push(r);
    }
    let series: Vec<RunSeries> = runs
        .iter()
        .map(|r| RunSeries::from_rows(r.controller, &r.rows))
        .collect();
    let files = paper_figures(out, &series)?;
    let table = metrics_table(&runs);
    std::fs::write(out.join("metrics.md"), &table)
        .with_context(|| format!("{}: cannot write metrics.md", out.display()))?;
    println!(
        "scenario {} ({} s, seed {}), controller at {} Hz, {} plant steps per period, {} period(s) of delay, motor lag {} s, saturation {} N m\n",
        s.name,
        s.duration_s,
        s.seed,
        lc.control_rate_hz,
        lc.plant_substeps,
        lc.delay_periods,
        lc.motor_lag_s,
        lc.rated_torque
    );
    print!("{table}");
    for f in files {
        println!("wrote {}", f.display());
    }
    Ok(())
}

fn sweep_cmd(s: &Scenario, out: &std::path::Path, full: bool) -> Result<()> {
    let lc = LoopConfig::for_scenario(s);
    let cases = sweep_cases(s, full);
    let started = Instant::now();
    let outcomes = sweep(s, &lc, &cases)?;
    let mut text = format!(
        "Robustness sweep on scenario `{}` ({} s, {} Hz, one period of delay, motor lag {} s, \
         saturation {} N m), no retuning. Cell: `ok` = up and within bounds (heading RMS error \
         < 0.05 rad and max |tilt| < 0.05 rad after {} s), `out` = up but outside, `FELL`; then \
         heading RMS error / max |tilt| after settling (mrad).\n\n",
        s.name, s.duration_s, lc.control_rate_hz, lc.motor_lag_s, lc.rated_torque, s.settle_s
    );
    text += &sweep_table(&outcomes);
    let per = SWEEP_CONTROLLERS
        .iter()
        .map(|c| {
            let ok = outcomes
                .iter()
                .filter(|o| o.controller == *c && o.within_bounds)
                .count();
            let up = outcomes
                .iter()
                .filter(|o| o.controller == *c && !o.fell)
                .count();
            format!("{c}: {ok}/{} within bounds, {up} up", cases.len())
        })
        .collect::<Vec<_>>()
        .join("; ");
    text += &format!("\nTotals: {per}.\n");
    if let Some(dir) = out.parent() {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("{}: cannot create", dir.display()))?;
    }
    std::fs::write(out, &text).with_context(|| format!("{}: cannot write", out.display()))?;
    print!("{text}");
    eprintln!(
        "{} runs in {:.1} s, wrote {}",
        outcomes.len(),
        started.elapsed().as_secs_f64(),
        out.display()
    );
    Ok(())
}

/// The loop at `--rate RATE` for `s`, or the reason it cannot run, naming the flag.
fn rate_flag(s: &Scenario, rate: f64) -> Result<LoopConfig> {
    // At least 1 Hz: a slower controller would not run one cycle in most scenarios, and the
    // plant steps per period (plant rate / rate) stay a small whole number.
    if !(rate.is_finite() && rate >= 1.0) {
        bail!("--rate {rate}: must be a rate of at least 1 Hz");
    }
    LoopConfig::with_rate(s, rate).map_err(|e| anyhow!("--rate {rate}: {e}"))
}

/// The fastest `study time --rate`, Hz: the plant runs at it too, and the scenario format's
/// fastest plant (`[sim] plant_rate_hz`) is 1 MHz.
const MAX_TIME_RATE_HZ: f64 = 1e6;

fn time(rate: f64, repeat: usize) -> Result<()> {
    if !(rate.is_finite() && (1.0..=MAX_TIME_RATE_HZ).contains(&rate) && rate.fract() == 0.0) {
        bail!("--rate {rate}: must be a whole number of Hz from 1 to {MAX_TIME_RATE_HZ:.0}");
    }
    if !(1..=1000).contains(&repeat) {
        bail!("--repeat {repeat}: must be from 1 to 1000");
    }
    let mut s = Scenario::paper()?;
    // A whole number within 1..=1e6 (checked above): exact as u32.
    s.sim.plant_rate_hz = rate as u32;
    let lc = LoopConfig {
        time_steps: false,
        ..rate_flag(&s, rate)?
    };
    let mut times = Vec::new();
    let mut fell = false;
    for _ in 0..repeat {
        let mut c = build_controller(ControllerKind::NeuralAdaptive, &s.vehicle, lc.rated_torque)?;
        let t0 = Instant::now();
        let r = run(&s, c.as_mut(), &lc)?;
        times.push(t0.elapsed().as_secs_f64());
        fell |= r.fell;
        std::hint::black_box(&r);
    }
    times.sort_by(f64::total_cmp);
    println!(
        "closed-loop {} s paper scenario, neural-adaptive, controller and plant at {} Hz: best {:.4} s, median {:.4} s over {} runs{}",
        s.duration_s,
        rate,
        times[0],
        times[times.len() / 2],
        times.len(),
        if fell { " (FELL)" } else { "" }
    );
    Ok(())
}
