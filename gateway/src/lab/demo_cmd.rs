//! `wipcar-gateway demo`: its options and the command, which picks the mode (`--fast`: virtual
//! time, else real time) and prints the summary.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail};
use wipcar_controller::ControllerKind;

use super::demo;
use super::fast_demo::{self, FastOptions};
use super::summary::print_summary;
use crate::core::{ControlCore, CycleReport};

/// The demo's options.
#[derive(Debug, clap::Args)]
pub struct DemoArgs {
    /// Scenario file (default: the paper's scenario, built in).
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// neural-adaptive, pd or computed-torque.
    #[arg(long, default_value = "neural-adaptive")]
    pub controller: String,
    /// Virtual time, as fast as the machine goes.
    #[arg(long)]
    pub fast: bool,
    /// inproc, a SocketCAN interface (vcan0), or tcp://HOST:PORT (the vehicle as a second
    /// process, wipcar-sim-ecu, serving socketcand there; port 0 = any free port).
    #[arg(long, default_value = "inproc")]
    pub bus: String,
    /// MAVLink endpoint(s) (udpout:HOST:PORT, udpin:, tcpin:, serial:).
    #[arg(long)]
    pub mavlink: Vec<String>,
    /// Output directory.
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
    /// Run length in seconds (default: the scenario's).
    #[arg(long)]
    pub duration: Option<f64>,
    /// The DBC (default: dbc/wipcar.dbc, built in).
    #[arg(long)]
    pub dbc: Option<PathBuf>,
    /// Gateway configuration laid over the demo's (only the keys it sets: timeouts, control,
    /// limits, arming, controller gains, ...); the scenario still comes from --scenario.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Pin the simulated vehicle's timing thread (in-process, or in the wipcar-sim-ecu this
    /// starts) to this CPU, best effort (default: the control thread's `[realtime] cpu`, when
    /// set). Real time only.
    #[arg(long)]
    pub sim_cpu: Option<usize>,
}

fn parse_controller(s: &str) -> Result<ControllerKind> {
    s.parse::<ControllerKind>()
        .map_err(|_| anyhow!("--controller {s}: expected neural-adaptive, pd or computed-torque"))
}

/// Runs the demo.
pub fn demo(a: &DemoArgs) -> Result<()> {
    let kind = parse_controller(&a.controller)?;
    let scenario = demo::load_scenario(a.scenario.as_deref())?;
    let db = demo::load_dbc(a.dbc.as_deref())?;
    if let Some(d) = a.duration
        && !(d.is_finite() && d > 0.0)
    {
        bail!("--duration {d}: must be a positive number of seconds");
    }
    let mut cfg = demo::demo_config(&scenario, &a.bus, kind);
    if let Some(path) = &a.config {
        // (The error's own text names the file and the reason; no repeated cause chain.)
        let set = demo::overlay_config(&mut cfg, path).map_err(|e| anyhow!("{e}"))?;
        println!(
            "wipcar-gateway demo: --config {} sets {}",
            path.display(),
            if set.is_empty() {
                "nothing".to_string()
            } else {
                set.join(", ")
            }
        );
    }
    cfg.telemetry.mavlink = if a.mavlink.is_empty() {
        vec!["udpout:127.0.0.1:14550".to_string()]
    } else {
        a.mavlink.clone()
    };
    cfg.validate(Path::new("demo"))?;
    let duration = a.duration.unwrap_or(scenario.duration_s);
    std::fs::create_dir_all(&a.out).with_context(|| format!("--out {}", a.out.display()))?;
    let started = std::time::Instant::now();
    let (summary, files) = if a.fast {
        let mut tel = crate::telemetry::VirtualTelemetry::new(&cfg)?;
        let mut hook = |core: &mut ControlCore, r: &CycleReport| tel.cycle(core, r);
        let r = fast_demo::run_fast(
            &scenario,
            &db,
            &cfg,
            &FastOptions {
                out: a.out.clone(),
                duration_s: Some(duration),
                figures: true,
                can_log: true,
                progress: None,
            },
            Some(&mut hook),
        )?;
        let tlog = a.out.join("telemetry.tlog");
        tel.write(&tlog)
            .with_context(|| format!("{}", tlog.display()))?;
        let mut files = r.files;
        files.insert(3, tlog);
        (r.summary, files)
    } else {
        super::live_demo::run(a, &scenario, &db, &cfg, duration)?
    };
    print_summary(&summary, &files, started.elapsed());
    Ok(())
}
