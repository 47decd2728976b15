//! `wipcar-gateway demo`: its options and the command, which picks the clock and prints the
//! summary. The clocks:
//! - lockstep, paced (the default; `--speed X` for X times real time): the simulated vehicle and
//!   the gateway step together on simulated time, released to the wall clock by the pacer;
//! - lockstep, unpaced (`--fast`): the same frames, as fast as the machine goes;
//! - wall (`--clock wall`): free-running threads on the monotonic clock, the vehicle's code path
//!   and timing (latency and jitter figures; a stalled host is a real timeout there).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail};
use wipcar_controller::ControllerKind;

use super::demo;
use super::lockstep_demo::{self, LockstepOptions};
use super::summary::Summary;
use super::summary::print_summary;
use crate::control_cycle::{ControlCore, CycleReport};

/// The demo's options.
#[derive(Debug, clap::Args)]
pub struct DemoArgs {
    /// Scenario file (default: the paper's scenario, built in).
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// neural-adaptive, pd or computed-torque.
    #[arg(long, default_value = "neural-adaptive")]
    pub controller: String,
    /// The gains: default (tuned for the loop over the bus) or paper (what the paper prints:
    /// continuous-time gains, unstable at 500 Hz with a bus delay; see docs/controller.md).
    /// Default: `[controller] preset` of --config, else default.
    #[arg(long)]
    pub preset: Option<String>,
    /// Lockstep, unpaced: as fast as the machine goes (the same frames as a paced run).
    #[arg(long, conflicts_with = "speed")]
    pub fast: bool,
    /// Lockstep paced at this many times real time (default 1; 0.001 to 1000000).
    #[arg(long, allow_hyphen_values = true)]
    pub speed: Option<f64>,
    /// lockstep (simulated time, the default) or wall (free-running threads on the monotonic
    /// clock, the vehicle's timing).
    #[arg(long, default_value = "lockstep")]
    pub clock: String,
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
    /// Run length in seconds (default: the scenario's; at most a year).
    #[arg(long, allow_hyphen_values = true)]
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
    /// set). Real time, or lockstep with the vehicle as a second process (on vcan a sender kept
    /// on one CPU keeps its frames in order).
    #[arg(long, allow_hyphen_values = true)]
    pub sim_cpu: Option<usize>,
    /// Do not write run.mcap (it is written by default).
    #[arg(long)]
    pub no_mcap: bool,
    /// Serve run.mcap's channels live over the Foxglove WebSocket protocol at HOST:PORT
    /// (port 0: any free port; the address is printed).
    #[arg(long)]
    pub foxglove: Option<String>,
}

fn parse_controller(s: &str) -> Result<ControllerKind> {
    s.parse::<ControllerKind>()
        .map_err(|_| anyhow!("--controller {s}: expected neural-adaptive, pd or computed-torque"))
}

/// Runs the demo.
pub fn demo(a: &DemoArgs) -> Result<()> {
    let kind = parse_controller(&a.controller)?;
    let scenario = demo::load_scenario(a.scenario.as_deref())?;
    let mut db = demo::load_dbc(a.dbc.as_deref())?;
    if let Some(d) = a.duration
        && !(d.is_finite() && d > 0.0 && d <= MAX_DURATION_S)
    {
        bail!("--duration {d}: must be a positive number of seconds, at most {MAX_DURATION_S:.0}");
    }
    let mode = Mode::of(a)?;
    if let Some(f) = &a.foxglove {
        crate::run_mcap::live::parse_addr(f).map_err(|e| anyhow!(e))?;
        if a.bus != "inproc" && !matches!(mode, Mode::Wall) {
            bail!(
                "--foxglove {f}: served by the in-process demo and by --clock wall, not by the \
                 lockstep with the vehicle as a second process (--bus {}; its run.mcap is \
                 written)",
                a.bus
            );
        }
    }
    let mut cfg = demo::demo_config(&scenario, &a.bus, kind);
    if let Some(path) = &a.config {
        // (The error's own text names the file and the reason; no repeated cause chain.)
        let set = demo::overlay_config(&mut cfg, path).map_err(|e| anyhow!("{e}"))?;
        // `[dbc.e2e]` changes the database that both the simulated vehicle and the gateway
        // build their senders and receivers from.
        crate::inputs::apply_e2e(&mut db, &cfg.dbc.e2e)
            .map_err(|e| anyhow!("{}: {e}", path.display()))?;
        // `[dbc.mapping]` against the DBC now, so that an error names the file.
        crate::inputs::check_mapping(&db, &cfg.dbc.mapping)
            .map_err(|e| anyhow!("{}: {e}", path.display()))?;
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
    second_process_takes_the_layout(a, &cfg)?;
    if let Some(p) = &a.preset {
        cfg.controller.preset = p
            .parse::<crate::controllers::Preset>()
            .map_err(|e| anyhow!("--preset {e}"))?;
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
    let lockstep = |pace| LockstepOptions {
        out: a.out.clone(),
        duration_s: Some(duration),
        figures: true,
        can_log: true,
        mcap: !a.no_mcap,
        foxglove: a.foxglove.clone(),
        progress: None,
        pace,
        stop: None,
        mavlink: None,
    };
    let (summary, files) = match mode {
        Mode::Lockstep { pace } if a.bus != "inproc" => {
            super::xproc_demo::run(a, &scenario, &db, &cfg, duration, pace)?
        }
        Mode::Lockstep { pace: None } => fast(&scenario, &db, &cfg, &lockstep(None))?,
        Mode::Lockstep { pace } => super::paced_demo::run(&scenario, &db, &cfg, lockstep(pace))?,
        Mode::Wall => super::live_demo::run(a, &scenario, &db, &cfg, duration)?,
    };
    print_summary(&summary, &files, started.elapsed());
    Ok(())
}

/// The longest `--duration` accepted, s (a year: beyond any test rig's run, far below where a
/// time span stops being representable).
const MAX_DURATION_S: f64 = 365.0 * 86_400.0;

/// The slowest `--speed`: a control period then takes 2 s of wall time.
const MIN_SPEED: f64 = 1e-3;

/// The fastest `--speed` (beyond what any machine reaches; `--fast` is unpaced).
const MAX_SPEED: f64 = 1e6;

/// How the demo's time runs.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Mode {
    /// Simulated time; `pace` simulated seconds per wall second, `None` unpaced.
    Lockstep { pace: Option<f64> },
    /// Free-running threads on the monotonic clock.
    Wall,
}

impl Mode {
    /// The mode the options ask for, or the reason they cannot run together.
    fn of(a: &DemoArgs) -> Result<Mode> {
        let inproc = a.bus == "inproc";
        match a.clock.as_str() {
            "wall" => {
                if a.fast || a.speed.is_some() {
                    bail!(
                        "--clock wall runs on the monotonic clock at real time: --fast and --speed need --clock lockstep"
                    );
                }
                Ok(Mode::Wall)
            }
            "lockstep" => {
                if !inproc && a.bus.parse::<wipcar_drivers::BusAddr>().is_err() {
                    bail!(
                        "--bus {}: expected inproc, a SocketCAN interface (vcan0) or tcp://HOST:PORT",
                        a.bus
                    );
                }
                if let Some(x) = a.speed
                    && !(x.is_finite() && (MIN_SPEED..=MAX_SPEED).contains(&x))
                {
                    bail!(
                        "--speed {x}: must be a factor of real time from {MIN_SPEED} to {MAX_SPEED:.0}"
                    );
                }
                if a.sim_cpu.is_some() && inproc {
                    bail!(
                        "--sim-cpu pins the vehicle process's sending thread: it needs --bus vcan0 or tcp://, or --clock wall"
                    );
                }
                Ok(Mode::Lockstep {
                    pace: if a.fast {
                        None
                    } else {
                        Some(a.speed.unwrap_or(1.0))
                    },
                })
            }
            other => bail!("--clock {other}: expected lockstep or wall"),
        }
    }
}

/// The unpaced lockstep demo: telemetry.tlog written by the MAVLink core on simulated time.
pub fn fast(
    scenario: &wipcar_sim_ecu::scenario::Scenario,
    db: &wipcar_dbc::Database,
    cfg: &crate::config::GatewayConfig,
    opts: &LockstepOptions,
) -> Result<(Summary, Vec<PathBuf>)> {
    let mut tel = crate::telemetry_tap::VirtualTelemetry::new(cfg)?;
    let mut opts = opts.clone();
    if opts.mcap || opts.foxglove.is_some() {
        // telemetry.tlog's packets to run.mcap's /mavlink channels, at their simulated times.
        let (tap, feed) = crate::mavlink::packet_tap::lockstep();
        tel.set_tap(tap);
        opts.mavlink = Some(feed);
    }
    let opts = &opts;
    let mut hook = |core: &mut ControlCore, r: &CycleReport| tel.cycle(core, r);
    let r = lockstep_demo::run_lockstep(scenario, db, cfg, opts, Some(&mut hook))?;
    let tlog = opts.out.join("telemetry.tlog");
    tel.write(&tlog)
        .with_context(|| format!("{}", tlog.display()))?;
    let mut files = r.files;
    files.insert(3.min(files.len()), tlog);
    Ok((r.summary, files))
}

/// The vehicle as a second process (`wipcar-sim-ecu`, any bus but `inproc`) sends wipcar.dbc's
/// names and takes only profile and Data ID per message (`--e2e`): a configuration that
/// changes more is refused, in one line, rather than run against a vehicle that ignores it.
fn second_process_takes_the_layout(a: &DemoArgs, cfg: &crate::config::GatewayConfig) -> Result<()> {
    if a.bus == "inproc" {
        return Ok(());
    }
    if cfg.dbc.mapping != wipcar_drivers::nodes::SignalMap::default() {
        bail!(
            "--config {}: [dbc.mapping] is followed by the in-process simulated vehicle only; the \
             vehicle as a second process (--bus {}) sends wipcar.dbc's names (run with --bus inproc)",
            a.config.as_deref().unwrap_or(Path::new("?")).display(),
            a.bus
        );
    }
    if let Some((m, _)) = cfg.dbc.e2e.iter().find(|(_, s)| s.fields().is_some()) {
        bail!(
            "--config {}: dbc.e2e.{m} names its E2E signals, which the vehicle as a second \
             process (--bus {}) does not take (its --e2e has profile and Data ID only; run with \
             --bus inproc)",
            a.config.as_deref().unwrap_or(Path::new("?")).display(),
            a.bus
        );
    }
    Ok(())
}
