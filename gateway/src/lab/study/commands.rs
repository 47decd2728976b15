//! `wipcar-gateway study`: the offline study (controllers against the dynamics model, no bus).
//!
//! ```text
//! wipcar-gateway study paper  [--scenario FILE] [--out DIR] [--rate HZ]   three controllers, figures, summaries
//! wipcar-gateway study grid   [--scenario FILE] [--out FILE.md] [--full]  robustness grid (markdown)
//! wipcar-gateway study sweep  --cases N --seed S --out DIR [--jobs J] [--shard I/K] [--controllers ...]
//!                                                                          Monte-Carlo sweep through the gateway
//! wipcar-gateway study merge  DIR... --out DIR                             shards into one sweep
//! wipcar-gateway study cost   [--repeat N]                                 a sweep case against demo --fast
//! wipcar-gateway study reproduce --out DIR [--rate HZ] [--duration S]     the paper's Figs. 3-6 with its gains
//! wipcar-gateway study time   [--rate HZ] [--repeat N]                    time a closed-loop run
//! ```
//!
//! `study sweep` without `--cases` runs the grid (and refuses the Monte-Carlo options).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, anyhow, bail};
use clap::Subcommand;
use wipcar_controller::ControllerKind;
use wipcar_sim_ecu::scenario::Scenario;

use super::grid::{SWEEP_CONTROLLERS, sweep, sweep_cases, sweep_table};
use super::outputs::{metrics_table, write_outputs};
use super::sweep::{SweepPlan, parse_shard, run_sweep};
use super::{LoopConfig, build_controller, run};
use crate::lab::plot::{RunSeries, paper_figures};

/// `wipcar-gateway study`'s subcommands.
#[derive(Debug, Subcommand)]
pub enum StudyCmd {
    /// The paper's scenario with all three controllers: `DIR/<controller>/{summary.json,run.csv,run.mcap}`,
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
    /// Robustness grid without retuning: payload 30..120 kg, com 0.6..1.4 m, disturbance x0..3,
    /// noise 0..10 %; one factor at a time around the paper's values, the corners, and a few
    /// cases beyond those ranges (`--full`: the whole 4 x 3 x 3 x 3 grid). Offline (no bus).
    Grid {
        /// Scenario file (default: the embedded scenarios/paper.toml).
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Where to write the markdown table (also printed).
        #[arg(long, default_value = "out/study/grid.md")]
        out: PathBuf,
        /// The full factorial grid instead of one factor at a time.
        #[arg(long)]
        full: bool,
    },
    /// Monte-Carlo sweep: N cases drawn reproducibly (vehicle, disturbances, noise, motor lag,
    /// bus delay, initial state, pedals, optional faults; see docs/controller.md), each with
    /// each controller through the lockstep gateway path of `demo --fast`. Writes
    /// DIR/cases.csv, DIR/summary.json (failure rates with 95 % Wilson intervals, metric
    /// percentiles) and DIR/failures_*.png. Without --cases: the grid (`study grid`).
    Sweep(SweepArgs),
    /// Merges the shards of one sweep (`study sweep --shard I/K` directories) into what one run
    /// writes.
    Merge {
        /// The shard directories (all K of them, any order).
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
    },
    /// Cost of a sweep case: times `demo --fast` of the paper scenario (in this process, its
    /// outputs and figures as the command writes them) against one sweep case of the same
    /// scenario (`study sweep`'s path: lockstep gateway loop, no outputs), each REPEAT times,
    /// and prints the medians and their ratio.
    Cost {
        /// Runs of each (the medians are printed; 1 to 1000).
        #[arg(long, default_value_t = 5, allow_hyphen_values = true)]
        repeat: usize,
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

/// `study sweep`'s options.
#[derive(Debug, clap::Args)]
pub struct SweepArgs {
    /// Cases to draw (1 to 10000000).
    #[arg(long, allow_hyphen_values = true)]
    pub cases: Option<u64>,
    /// Seed of the draws (default 1).
    #[arg(long, allow_hyphen_values = true)]
    pub seed: Option<u64>,
    /// Output directory (with --cases; without, the grid's markdown file).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Parallel jobs on this machine (default: every core).
    #[arg(long, allow_hyphen_values = true)]
    pub jobs: Option<usize>,
    /// Run only shard I of K (I from 0 to K-1: a Kubernetes JOB_COMPLETION_INDEX fits).
    #[arg(long)]
    pub shard: Option<String>,
    /// Controllers, comma separated (default: neural-adaptive,pd,computed-torque).
    #[arg(long, value_delimiter = ',')]
    pub controllers: Vec<String>,
    /// Probability that a case gets an injected fault (0 to 1; default 0).
    #[arg(long, allow_hyphen_values = true)]
    pub fault_rate: Option<f64>,
    /// Base scenario (default: the embedded scenarios/paper.toml): its duration, references
    /// and settling time; the drawn parameters replace its own.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Length of each run, s (default: the base scenario's; more than its settle_s, at most
    /// 3600).
    #[arg(long, allow_hyphen_values = true)]
    pub duration: Option<f64>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Check the options and exit (0 when the sweep would run; scripts check a plan before
    /// sending it to a cluster).
    #[arg(long)]
    pub check: bool,
    /// The grid's --full (only without --cases).
    #[arg(long, hide = true)]
    pub full: bool,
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
        StudyCmd::Grid {
            scenario,
            out,
            full,
        } => grid_cmd(&load(&scenario)?, &out, full),
        StudyCmd::Sweep(a) => sweep_cmd(a),
        StudyCmd::Merge { dirs, out } => {
            let (s, files) = super::sweep::merge::merge(&dirs, &out)?;
            println!(
                "merged {} shard(s): {} cases x {} controllers",
                dirs.len(),
                s.cases_run,
                s.controllers.len()
            );
            print_failures(&s);
            for f in files {
                println!("wrote {}", f.display());
            }
            Ok(())
        }
        StudyCmd::Time { rate, repeat } => time(rate, repeat),
        StudyCmd::Cost { repeat } => cost(repeat),
        StudyCmd::Reproduce(a) => super::reproduce::reproduce(&a),
    }
}

fn paper(s: &Scenario, out: &std::path::Path, rate: f64) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("{}: cannot create", out.display()))?;
    let lc = rate_flag(s, rate)?;
    // run.mcap's /can channels: the vehicle's database (the runs themselves have no bus).
    let db = crate::lab::demo::load_dbc(None)?;
    let mut runs = Vec::new();
    for kind in ControllerKind::ALL {
        let mut c = build_controller(kind, &s.vehicle, lc.rated_torque)?;
        let r = run(s, c.as_mut(), &lc)?;
        write_outputs(out, s, &r, &db)?;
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

fn grid_cmd(s: &Scenario, out: &std::path::Path, full: bool) -> Result<()> {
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

/// `study sweep`: the Monte-Carlo sweep with `--cases`, the grid without.
fn sweep_cmd(a: SweepArgs) -> Result<()> {
    let SweepArgs {
        cases,
        seed,
        out,
        jobs,
        shard,
        controllers,
        fault_rate,
        scenario,
        duration,
        quiet,
        check,
        full,
    } = a;
    let Some(cases) = cases else {
        // Without --cases the command is the grid, which takes none of the Monte-Carlo
        // options: one given is a forgotten --cases, not something to drop silently.
        let given = [
            ("--seed", seed.is_some()),
            ("--jobs", jobs.is_some()),
            ("--shard", shard.is_some()),
            ("--controllers", !controllers.is_empty()),
            ("--fault-rate", fault_rate.is_some()),
            ("--duration", duration.is_some()),
            ("--quiet", quiet),
            ("--check", check),
        ];
        if let Some((flag, _)) = given.iter().find(|(_, on)| *on) {
            bail!(
                "study sweep {flag} needs --cases N (without --cases, study sweep is the \
                 robustness grid: study grid)"
            );
        }
        eprintln!("wipcar-gateway study sweep without --cases: the robustness grid (`study grid`)");
        let out = out.unwrap_or_else(|| PathBuf::from("out/study/grid.md"));
        return grid_cmd(&load(&scenario)?, &out, full);
    };
    if full {
        bail!("--full is the grid's (study grid); a Monte-Carlo sweep takes --cases");
    }
    let controllers = if controllers.is_empty() {
        ControllerKind::ALL.to_vec()
    } else {
        controllers
            .iter()
            .map(|c| {
                c.trim().parse::<ControllerKind>().map_err(|_| {
                    anyhow!("--controllers {c}: expected neural-adaptive, pd or computed-torque")
                })
            })
            .collect::<Result<Vec<_>>>()?
    };
    let mut seen = Vec::new();
    for c in &controllers {
        if seen.contains(c) {
            bail!("--controllers: {} is named twice", c.name());
        }
        seen.push(*c);
    }
    let mut base = load(&scenario)?;
    if let Some(d) = duration {
        if !(d.is_finite() && d > base.settle_s && d <= 3600.0) {
            bail!(
                "--duration {d}: must be more than the scenario's settle_s ({} s) and at most 3600 s",
                base.settle_s
            );
        }
        base.duration_s = d;
    }
    let plan = SweepPlan {
        base,
        cases,
        seed: seed.unwrap_or(1),
        fault_rate: fault_rate.unwrap_or(0.0),
        controllers,
        shard: shard.as_deref().map(parse_shard).transpose()?,
    };
    let out = out.unwrap_or_else(|| PathBuf::from("out/sweep"));
    if check {
        plan.check()?;
        sweep_jobs(jobs)?;
        let r = plan.range();
        println!(
            "study sweep: ok, cases {}..{} of {}, {} controller(s)",
            r.start,
            r.end,
            plan.cases,
            plan.controllers.len()
        );
        return Ok(());
    }
    sweep_mc(&plan, jobs, &out, quiet)
}

/// `--jobs` checked (default: every core).
fn sweep_jobs(jobs: Option<usize>) -> Result<usize> {
    let cores = std::thread::available_parallelism().map_or(1, usize::from);
    let jobs = jobs.unwrap_or(cores);
    if jobs == 0 || jobs > 4096 {
        bail!("--jobs {jobs}: must be from 1 to 4096");
    }
    Ok(jobs)
}

/// The Monte-Carlo sweep: runs, prints the failure table and the throughput.
fn sweep_mc(
    plan: &SweepPlan,
    jobs: Option<usize>,
    out: &std::path::Path,
    quiet: bool,
) -> Result<()> {
    let cores = std::thread::available_parallelism().map_or(1, usize::from);
    let jobs = sweep_jobs(jobs)?;
    plan.check()?;
    let db = crate::lab::demo::load_dbc(None)?;
    let range = plan.range();
    let bar = if quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(range.end - range.start)
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} cases, {per_sec}, eta {eta}",
        )
        .map_err(|e| anyhow!("progress bar: {e}"))?
        .progress_chars("=> "),
    );
    let started = Instant::now();
    let r = run_sweep(plan, &db, jobs, out, &|_, _| bar.inc(1))?;
    bar.finish_and_clear();
    let wall = started.elapsed().as_secs_f64();
    let cases = range.end - range.start;
    let used = jobs.min(cores).min(cases as usize).max(1);
    println!(
        "sweep seed {} of {} cases{}: {} cases x {} controllers = {} runs in {:.2} s with {} job(s): {:.1} cases/s, {:.1} cases/s per core ({} of {} cores)",
        plan.seed,
        plan.cases,
        plan.shard
            .map(|s| format!(
                " (shard {}/{}: cases {}..{})",
                s.index, s.count, range.start, range.end
            ))
            .unwrap_or_default(),
        cases,
        plan.controllers.len(),
        r.runs,
        wall,
        jobs,
        cases as f64 / wall,
        cases as f64 / wall / used as f64,
        used,
        cores
    );
    print_failures(&r.summary);
    for f in r.files {
        println!("wrote {}", f.display());
    }
    Ok(())
}

/// `study cost`: `demo --fast` against a sweep case, same scenario, medians of `repeat` runs.
fn cost(repeat: usize) -> Result<()> {
    if !(1..=1000).contains(&repeat) {
        bail!("--repeat {repeat}: must be from 1 to 1000");
    }
    let scenario = crate::lab::demo::load_scenario(None)?;
    let db = crate::lab::demo::load_dbc(None)?;
    let kind = ControllerKind::NeuralAdaptive;
    let cfg = crate::lab::demo::demo_config(&scenario, "inproc", kind);
    let dir = std::env::temp_dir().join(format!("wipcar-study-cost-{}", std::process::id()));
    let median = |mut xs: Vec<f64>| {
        xs.sort_by(f64::total_cmp);
        xs[xs.len() / 2]
    };
    let (mut demo_walls, mut case_walls) = (Vec::new(), Vec::new());
    let (mut demo_cpu, mut case_cpu) = (Vec::new(), Vec::new());
    let mut cycles_up = (false, false);
    for _ in 0..repeat {
        let c0 = process_cpu_s();
        let t0 = Instant::now();
        let opts = crate::lab::lockstep_demo::LockstepOptions {
            figures: true,
            ..crate::lab::lockstep_demo::LockstepOptions::unpaced(dir.clone())
        };
        let r = crate::lab::demo_cmd::fast(&scenario, &db, &cfg, &opts);
        demo_walls.push(t0.elapsed().as_secs_f64());
        demo_cpu.push(process_cpu_s() - c0);
        let (summary, _) = r?;
        cycles_up.0 = !summary.fell;
        let c1 = process_cpu_s();
        let t1 = Instant::now();
        let o = super::sweep::case::run_case(&scenario, &db, &cfg)?;
        case_walls.push(t1.elapsed().as_secs_f64());
        case_cpu.push(process_cpu_s() - c1);
        cycles_up.1 = !o.fell;
    }
    let _ = std::fs::remove_dir_all(&dir);
    let (d, c) = (median(demo_walls), median(case_walls));
    let (dc, cc) = (median(demo_cpu), median(case_cpu));
    println!(
        "30 s paper scenario, neural-adaptive, medians of {repeat}: demo --fast {:.1} ms wall, {:.1} ms CPU (outputs and figures; up: {}); sweep case {:.1} ms wall, {:.1} ms CPU (up: {}): a case costs {:.2}x less wall, {:.2}x less CPU (target >= 3x); {:.2} us of wall per 2 ms cycle in the case",
        d * 1e3,
        dc * 1e3,
        cycles_up.0,
        c * 1e3,
        cc * 1e3,
        cycles_up.1,
        d / c,
        dc / cc,
        c * 1e6 / (scenario.duration_s * 500.0)
    );
    Ok(())
}

/// CPU time of this process (all its threads: the demo's writer threads count), s.
fn process_cpu_s() -> f64 {
    nix::time::clock_gettime(nix::time::ClockId::CLOCK_PROCESS_CPUTIME_ID).map_or(f64::NAN, |ts| {
        ts.tv_sec() as f64 + ts.tv_nsec() as f64 * 1e-9
    })
}

/// The failure table of a sweep summary (markdown).
fn print_failures(s: &super::sweep::stats::SweepSummary) {
    print!("{}", super::sweep::stats::failure_table(s));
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
