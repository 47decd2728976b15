//! wipcar-study: the offline study (controllers against the dynamics model, no bus).
//!
//! ```text
//! wipcar-study paper  [--scenario FILE] [--out DIR] [--rate HZ]   three controllers, figures, summaries
//! wipcar-study sweep  [--scenario FILE] [--out FILE.md] [--full]  robustness table (markdown)
//! wipcar-study time   [--rate HZ] [--repeat N]                    time a closed-loop run
//! ```

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use wipcar_controller::ControllerKind;
use wipcar_sim_ecu::plot::{RunSeries, paper_figures};
use wipcar_sim_ecu::scenario::Scenario;
use wipcar_sim_ecu::study::{
    LoopConfig, SweepCase, build_controller, metrics_table, run, sweep, sweep_table, write_outputs,
};

#[derive(Parser)]
#[command(
    name = "wipcar-study",
    about = "Offline study of the WIP-car controllers (no bus)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The paper's scenario with all three controllers: `DIR/<controller>/{summary.json,run.csv}`,
    /// DIR/{heading,tilt,velocity,torques}.png, DIR/metrics.md.
    Paper {
        /// Scenario file (default: the embedded scenarios/paper.toml).
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Output directory.
        #[arg(long, default_value = "out/study")]
        out: PathBuf,
        /// Controller rate, Hz.
        #[arg(long, default_value_t = 500.0)]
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
    /// Times a closed-loop run of the paper's scenario (controller and plant at RATE, no delay
    /// line change) and prints the wall time.
    Time {
        /// Controller rate (and plant rate), Hz.
        #[arg(long, default_value_t = 1000.0)]
        rate: f64,
        /// Runs to time (the best and the median are printed).
        #[arg(long, default_value_t = 5)]
        repeat: usize,
    },
}

fn load(path: &Option<PathBuf>) -> Result<Scenario> {
    Ok(match path {
        Some(p) => Scenario::from_path(p)?,
        None => Scenario::paper()?,
    })
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Paper {
            scenario,
            out,
            rate,
        } => paper(&load(&scenario)?, &out, rate),
        Command::Sweep {
            scenario,
            out,
            full,
        } => sweep_cmd(&load(&scenario)?, &out, full),
        Command::Time { rate, repeat } => time(rate, repeat),
    }
}

fn paper(s: &Scenario, out: &std::path::Path, rate: f64) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("{}: cannot create", out.display()))?;
    let lc = LoopConfig::with_rate(s, rate)?;
    let mut runs = Vec::new();
    for kind in ControllerKind::ALL {
        let mut c = build_controller(kind, &s.vehicle, &s.vehicle, lc.rated_torque)?;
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

fn sweep_cases(base: &Scenario, full: bool) -> Vec<SweepCase> {
    let payloads = [30.0, 60.0, 90.0, 120.0];
    let coms = [0.6, 1.0, 1.4];
    let dists = [0.0, 1.0, 3.0];
    let noises = [0.0, 0.05, 0.10];
    let nominal = SweepCase {
        payload_mass: base.vehicle.payload_mass,
        com_length: base.vehicle.com_length,
        disturbance: 1.0,
        noise: base.noise.ratio,
    };
    let mut cases = Vec::new();
    if full {
        for &payload_mass in &payloads {
            for &com_length in &coms {
                for &disturbance in &dists {
                    for &noise in &noises {
                        cases.push(SweepCase {
                            payload_mass,
                            com_length,
                            disturbance,
                            noise,
                        });
                    }
                }
            }
        }
        return cases;
    }
    cases.push(nominal);
    for &payload_mass in &payloads {
        cases.push(SweepCase {
            payload_mass,
            ..nominal
        });
    }
    for &com_length in &coms {
        cases.push(SweepCase {
            com_length,
            ..nominal
        });
    }
    for &disturbance in &dists {
        cases.push(SweepCase {
            disturbance,
            ..nominal
        });
    }
    for &noise in &noises {
        cases.push(SweepCase { noise, ..nominal });
    }
    // The corners of the payload x com square at the worst disturbance and noise, and the
    // paper's disturbance/noise.
    for &payload_mass in &[30.0, 120.0] {
        for &com_length in &[0.6, 1.4] {
            for (disturbance, noise) in [(1.0, 0.05), (3.0, 0.10)] {
                cases.push(SweepCase {
                    payload_mass,
                    com_length,
                    disturbance,
                    noise,
                });
            }
        }
    }
    // Beyond the brief's ranges, to show where each controller's margin ends.
    for disturbance in [10.0, 30.0, 100.0, 300.0] {
        cases.push(SweepCase {
            disturbance,
            ..nominal
        });
    }
    for noise in [0.2, 0.3, 0.5] {
        cases.push(SweepCase { noise, ..nominal });
    }
    for payload_mass in [200.0, 300.0] {
        cases.push(SweepCase {
            payload_mass,
            ..nominal
        });
    }
    for com_length in [0.3, 2.0, 3.0] {
        cases.push(SweepCase {
            com_length,
            ..nominal
        });
    }
    let mut unique: Vec<SweepCase> = Vec::new();
    for c in cases {
        if !unique.contains(&c) {
            unique.push(c);
        }
    }
    unique
}

fn sweep_cmd(s: &Scenario, out: &std::path::Path, full: bool) -> Result<()> {
    let lc = LoopConfig::for_scenario(s);
    let cases = sweep_cases(s, full);
    let started = Instant::now();
    let outcomes = sweep(s, &lc, &cases)?;
    let mut text = format!(
        "Robustness sweep on scenario `{}` ({} s, 500 Hz, one period of delay, motor lag {} s, \
         saturation {} N m), no retuning. Cell: `ok` = up and within bounds (heading RMS error \
         < 0.05 rad and max |tilt| < 0.05 rad after {} s), `out` = up but outside, `FELL`; then \
         heading RMS error / max |tilt| after settling (mrad).\n\n",
        s.name, s.duration_s, lc.motor_lag_s, lc.rated_torque, s.settle_s
    );
    text += &sweep_table(&outcomes);
    let per = wipcar_sim_ecu::study::SWEEP_CONTROLLERS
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

fn time(rate: f64, repeat: usize) -> Result<()> {
    let mut s = Scenario::paper()?;
    s.sim.plant_rate_hz = rate.round() as u32;
    let lc = LoopConfig {
        time_steps: false,
        ..LoopConfig::with_rate(&s, rate)?
    };
    let mut times = Vec::new();
    let mut fell = false;
    for _ in 0..repeat.max(1) {
        let mut c = build_controller(
            ControllerKind::NeuralAdaptive,
            &s.vehicle,
            &s.vehicle,
            lc.rated_torque,
        )?;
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
