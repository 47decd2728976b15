//! `wipcar-sim-ecu`: the WIP-car emulated on a CAN bus (wheel-motor ECUs, IMU, pedals), driven
//! by a scenario file, in real time on SocketCAN or socketcand TCP, or in virtual time alone.
//!
//! ```text
//! wipcar-sim-ecu [--scenario FILE] [--bus vcan0 | tcp://HOST:PORT | tcp-connect://HOST:PORT[/BUS]]
//!                [--dbc dbc/wipcar.dbc] [--seed N] [--duration S] [--out DIR] [--fast] [--no-wait]
//!                [--no-hold] [--e2e MESSAGE=PROFILE[:DATA_ID]]...
//! ```
//! `--bus tcp://HOST:PORT` (or `tcp-listen://`) SERVES the socketcand protocol on that address
//! (port 0 = any free port) and prints `listening tcp://HOST:PORT` on stdout once bound; the run
//! starts when the first client connects (unless `--no-wait`). `tcp-connect://` joins an existing
//! socketcand server as a client. In real time the vehicle waits on its stand (plant and
//! scenario clock frozen, frames flowing) until the first valid TORQUE command, unless
//! `--no-hold`. See docs/sim-ecu.md.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::Parser;
use wipcar_dbc::Database;
use wipcar_drivers::candump::Recorder;
use wipcar_drivers::{
    Bus, CanBus, InprocBus, MonotonicClock, OpenOptions, SharedClock, SocketcandServer,
    VirtualClock,
};
use wipcar_sim_ecu::lockstep::LockstepSim;
use wipcar_sim_ecu::scenario::Scenario;
use wipcar_sim_ecu::truth::TruthWriter;
use wipcar_sim_ecu::vehicle::{Vehicle, VehicleOptions};
use wipcar_sim_ecu::wall_clock::{self, RealtimeOptions};

mod lockstep_cmd;

/// The WIP-car's ECUs (two wheel motors, IMU, pedals) emulated on a CAN bus.
#[derive(Debug, Parser)]
#[command(name = "wipcar-sim-ecu", version)]
struct Args {
    /// Scenario file (TOML); default: the paper's scenario (scenarios/paper.toml, built in).
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// vcan0 / can0 (SocketCAN), tcp://HOST:PORT or tcp-listen://HOST:PORT (serve socketcand
    /// there), tcp-connect://HOST:PORT[/BUS] (join a socketcand server).
    #[arg(long, default_value = "tcp://127.0.0.1:0")]
    bus: String,
    /// The CAN database.
    #[arg(long, default_value = "dbc/wipcar.dbc")]
    dbc: PathBuf,
    /// Seed of the measurement noise (default: the scenario's).
    #[arg(long, allow_hyphen_values = true)]
    seed: Option<u64>,
    /// Run length in seconds of scenario time, i.e. after the release from the stand (default:
    /// the scenario's duration_s; 0 = until SIGINT/SIGTERM; at most a year).
    #[arg(long, allow_hyphen_values = true)]
    duration: Option<f64>,
    /// Write truth.csv (ground truth) and can.log (candump -l of the bus) into DIR.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Virtual time, the vehicle alone on an in-process bus, as fast as possible (no peer:
    /// nobody commands the motors). For recordings and checks.
    #[arg(long)]
    fast: bool,
    /// socketcand bus name served or joined.
    #[arg(long, default_value = "can0")]
    bus_name: String,
    /// When serving, start at once instead of waiting for the first client.
    #[arg(long)]
    no_wait: bool,
    /// In real time, start the plant and the scenario clock at once instead of holding the
    /// vehicle on its stand until the gateway enables a motor (see docs/sim-ecu.md).
    #[arg(long)]
    no_hold: bool,
    /// SCHED_FIFO priority of the real-time timing thread, best effort (refused without
    /// CAP_SYS_NICE: the run goes on with normal scheduling); 0 = normal scheduling.
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u8).range(0..=99), allow_hyphen_values = true)]
    rt_priority: u8,
    /// Pin the thread that sends every frame (the real-time timing thread, or the lockstep
    /// thread with --clock lockstep) to this CPU, best effort (a refusal is a warning). On vcan a sender that moves between CPUs can have its
    /// frames delivered out of order: the kernel queues each on the sending CPU.
    #[arg(long, allow_hyphen_values = true)]
    cpu: Option<usize>,
    /// wall (real time, the default) or lockstep (the vehicle as the step master of a lockstep
    /// with the gateway across processes, through dbc/sim.dbc's messages on --bus; paced by
    /// --speed, unpaced with --fast).
    #[arg(long, default_value = "wall")]
    clock: String,
    /// With --clock lockstep: simulated seconds per wall second (default 1; 0.001 to 1000000).
    #[arg(long, allow_hyphen_values = true)]
    speed: Option<f64>,
    /// With --clock lockstep: how long to wait (wall clock, s) for the gateway's first
    /// SIM_SYNC, e.g. for a `wipcar-gateway run` started after this; once it has spoken, 5 s of
    /// silence end the run.
    #[arg(long, default_value_t = 60.0, allow_hyphen_values = true)]
    wait_gateway: f64,
    /// A message's E2E protection over the DBC's attributes, as the gateway's `[dbc.e2e]`:
    /// MESSAGE=PROFILE[:DATA_ID] (wipcar, p01a, p01b, p01c, p05 or none; the Data ID decimal
    /// or 0x hex). Repeatable; `wipcar-gateway demo --config` passes its file's settings.
    #[arg(long = "e2e", value_name = "MESSAGE=PROFILE[:DATA_ID]")]
    e2e: Vec<String>,
}

/// Lays each `--e2e MESSAGE=PROFILE[:DATA_ID]` over the database (Database::set_e2e).
fn apply_e2e(db: &mut Database, settings: &[String]) -> Result<()> {
    for arg in settings {
        let bad = |why: &str| anyhow::anyhow!("--e2e {arg}: {why}");
        let (message, rest) = arg
            .split_once('=')
            .ok_or_else(|| bad("expected MESSAGE=PROFILE[:DATA_ID]"))?;
        let (profile, data_id) = match rest.split_once(':') {
            None => (rest, None),
            Some((p, id)) => {
                let id = match id.strip_prefix("0x").or_else(|| id.strip_prefix("0X")) {
                    Some(hex) => u16::from_str_radix(hex, 16),
                    None => id.parse(),
                }
                .map_err(|_| bad("the Data ID must be 0..=65535 (decimal or 0x hex)"))?;
                (p, Some(id))
            }
        };
        db.set_e2e(message, profile, data_id)
            .map_err(|e| bad(&e.to_string()))?;
    }
    Ok(())
}

#[derive(Debug, PartialEq)]
enum Transport {
    SocketCan(String),
    Listen(String),
    Connect(String),
}

fn transport(bus: &str, bus_name: &str) -> Result<Transport> {
    if let Some(addr) = bus
        .strip_prefix("tcp-listen://")
        .or_else(|| bus.strip_prefix("tcp://"))
    {
        if addr.rsplit_once(':').is_none() {
            bail!("--bus {bus}: expected tcp://HOST:PORT (port 0 = any free port)");
        }
        return Ok(Transport::Listen(addr.to_string()));
    }
    if let Some(rest) = bus.strip_prefix("tcp-connect://") {
        let addr = if rest.contains('/') {
            format!("tcp://{rest}")
        } else {
            format!("tcp://{rest}/{bus_name}")
        };
        return Ok(Transport::Connect(addr));
    }
    if bus == "inproc" {
        bail!(
            "--bus inproc: an in-process bus needs its peer in this process (use --fast, or the library's LockstepSim)"
        );
    }
    if bus.contains("://") {
        bail!("--bus {bus}: unknown scheme (vcan0, tcp://HOST:PORT, tcp-connect://HOST:PORT)");
    }
    Ok(Transport::SocketCan(bus.to_string()))
}

fn create_out(dir: &Path) -> Result<(BufWriter<File>, Box<dyn Write + Send>)> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("--out {}: cannot create", dir.display()))?;
    let open = |name: &str| {
        let p = dir.join(name);
        File::create(&p).with_context(|| format!("{}: cannot create", p.display()))
    };
    let can = BufWriter::new(open("can.log")?);
    let truth: Box<dyn Write + Send> = Box::new(BufWriter::new(open("truth.csv")?));
    Ok((can, truth))
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    let args = match Args::try_parse() {
        Ok(a) => a,
        Err(e) => return bad_arguments(&e),
    };
    match run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("wipcar-sim-ecu: error: {e:#}");
            ExitCode::from(2)
        }
    }
}

/// Help and version to stdout (success); a bad command line as one line on stderr (status 2,
/// as every other error of this binary).
fn bad_arguments(e: &clap::Error) -> ExitCode {
    use clap::error::ErrorKind;
    if matches!(
        e.kind(),
        ErrorKind::DisplayHelp
            | ErrorKind::DisplayVersion
            | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
    ) {
        let _ = e.print();
        return ExitCode::SUCCESS;
    }
    // One line: clap's first line, without its own "error: " prefix.
    let text = e.to_string();
    let first = text.lines().next().unwrap_or("bad arguments");
    eprintln!(
        "wipcar-sim-ecu: error: {} (see --help)",
        first.trim_start_matches("error: ")
    );
    ExitCode::from(2)
}

/// The longest `--duration`, s (a year, as `wipcar-gateway demo --duration`: beyond any run,
/// far below where a time span or the vehicle's nanosecond clock stops being representable).
const MAX_DURATION_S: f64 = 365.0 * 86_400.0;

fn run(args: Args) -> Result<()> {
    let scenario = match &args.scenario {
        Some(p) => Scenario::from_path(p)?,
        None => Scenario::paper()?,
    };
    let mut db =
        Database::from_path(&args.dbc).with_context(|| format!("--dbc {}", args.dbc.display()))?;
    apply_e2e(&mut db, &args.e2e)?;
    let lockstep = match args.clock.as_str() {
        "wall" if args.speed.is_some() => bail!("--speed needs --clock lockstep"),
        "wall" => false,
        "lockstep" => true,
        other => bail!("--clock {other}: expected wall or lockstep"),
    };
    let options = VehicleOptions {
        seed: args.seed,
        hold_until_enabled: !lockstep && !args.fast && !args.no_hold,
        ..Default::default()
    };
    let vehicle = Vehicle::with_options(&db, &scenario, options)?;
    let duration = match args.duration {
        Some(d) if !(d.is_finite() && (0.0..=MAX_DURATION_S).contains(&d)) => bail!(
            "--duration {d}: must be a number of seconds from 0 (until a signal) to {MAX_DURATION_S:.0}"
        ),
        Some(0.0) => None,
        Some(d) => Some(
            Duration::try_from_secs_f64(d)
                .map_err(|_| anyhow::anyhow!("--duration {d}: not a time span"))?,
        ),
        None => Some(
            Duration::try_from_secs_f64(scenario.duration_s).map_err(|_| {
                anyhow::anyhow!("duration_s {}: not a duration", scenario.duration_s)
            })?,
        ),
    };
    let transport = transport(&args.bus, &args.bus_name)?;
    if !(args.wait_gateway.is_finite() && args.wait_gateway > 0.0 && args.wait_gateway <= 86_400.0)
    {
        bail!(
            "--wait-gateway {}: must be a positive number of seconds, at most 86400",
            args.wait_gateway
        );
    }
    let wait_gateway = Duration::from_secs_f64(args.wait_gateway);
    if lockstep {
        let Some(end) = duration else {
            bail!("--clock lockstep needs a finite --duration");
        };
        let pace = lockstep_cmd::pace(args.fast, args.speed)?;
        return lockstep_cmd::run(
            vehicle,
            &transport,
            &lockstep_cmd::LockstepArgs {
                bus_name: &args.bus_name,
                end,
                wait_gateway,
                pace,
                out: args.out.as_deref(),
                cpu: args.cpu,
            },
        );
    }
    let out = match &args.out {
        Some(dir) => Some(create_out(dir)?),
        None => None,
    };
    if args.fast {
        let Some(end) = duration else {
            bail!("--fast needs a finite --duration");
        };
        return run_fast(vehicle, end, out);
    }
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("tokio runtime")?;
    rt.block_on(run_realtime(vehicle, transport, &args, duration, out))
}

fn run_fast(
    vehicle: Vehicle,
    end: Duration,
    out: Option<(BufWriter<File>, Box<dyn Write + Send>)>,
) -> Result<()> {
    let clock = VirtualClock::new();
    let bus = InprocBus::new(clock.shared());
    let mut sim = LockstepSim::new(vehicle, bus.handle(), clock);
    let mut recorder = None;
    if let Some((can, truth)) = out {
        sim = sim.with_truth_log(truth)?;
        recorder = Some(Recorder::new(bus.handle(), can, "vcan0"));
    }
    loop {
        let t = sim.next_due();
        if t > end {
            break;
        }
        sim.step_to(t)?;
        if let Some(r) = &mut recorder {
            r.record_available()?;
        }
    }
    sim.step_to(end)?;
    sim.flush()?;
    if let Some(r) = &mut recorder {
        r.record_available()?;
    }
    let truth = sim.truth();
    say(&format!(
        "done t={:.3}s frames_tx={} fell={}",
        truth.t,
        sim.stats().frames_tx,
        truth.fallen
    ));
    Ok(())
}

async fn run_realtime(
    vehicle: Vehicle,
    transport: Transport,
    args: &Args,
    duration: Option<Duration>,
    out: Option<(BufWriter<File>, Box<dyn Write + Send>)>,
) -> Result<()> {
    let stop = Arc::new(AtomicBool::new(false));
    spawn_signal_handler(stop.clone())?;
    let clock: SharedClock = MonotonicClock::shared();
    let (can, truth) = match out {
        Some((c, t)) => (Some(c), Some(TruthWriter::new(t)?)),
        None => (None, None),
    };
    let opts = RealtimeOptions {
        duration,
        stop: stop.clone(),
        fifo_priority: (args.rt_priority > 0).then_some(args.rt_priority),
        cpu: args.cpu,
        ..Default::default()
    };
    let (vehicle_bus, recorder_bus, server) =
        open_buses(&transport, args, &clock, can.is_some()).await?;
    if let Some(server) = &server
        && !args.no_wait
    {
        while server.connected_clients() == 0 {
            if stop.load(Ordering::Relaxed) {
                return Ok(());
            }
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
        tracing::info!("first client connected: starting");
        // The run is over when the last client leaves.
        let stop2 = stop.clone();
        let server2 = server.clone();
        tokio::spawn(async move {
            while server2.connected_clients() > 0 && !stop2.load(Ordering::Relaxed) {
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
            tracing::info!("the last client left: stopping");
            stop2.store(true, Ordering::Relaxed);
        });
    }
    let recorder = match (recorder_bus, can) {
        (Some(b), Some(c)) => Some(spawn_recorder(Recorder::new(b, c, "vcan0"), stop.clone())),
        _ => None,
    };
    let result = wall_clock::run(vehicle, Arc::new(vehicle_bus), clock, truth, opts).await;
    stop.store(true, Ordering::Relaxed);
    if let Some(task) = recorder {
        task.await.context("recorder task")??;
    }
    let (vehicle, report) = result?;
    drop(server);
    let truth = vehicle.truth();
    say(&format!(
        "done t={:.3}s frames_tx={} frames_rx={} lost={} max_late_us={:.0} late_frames={} fifo={} cpu={} fell={}",
        truth.t,
        report.frames_tx,
        report.frames_rx,
        report.frames_lost,
        report.max_late_us,
        report.late_frames,
        report.fifo,
        report.cpu.map_or("-".to_string(), |c| c.to_string()),
        truth.fallen
    ));
    Ok(())
}

/// The vehicle's bus, a second handle for the candump recorder when `record`, and the
/// socketcand server when the vehicle listens on TCP.
async fn open_buses(
    transport: &Transport,
    args: &Args,
    clock: &SharedClock,
    record: bool,
) -> Result<(Bus, Option<Bus>, Option<Arc<SocketcandServer>>)> {
    let open = OpenOptions {
        clock: clock.clone(),
        ..Default::default()
    };
    Ok(match transport {
        Transport::Listen(addr) => {
            let inproc = InprocBus::new(clock.clone());
            let server = SocketcandServer::bind(addr, inproc.clone(), &args.bus_name).await?;
            say(&format!("listening tcp://{}", server.local_addr()));
            let rec = record.then(|| Bus::Inproc(inproc.handle()));
            (Bus::Inproc(inproc.handle()), rec, Some(Arc::new(server)))
        }
        Transport::SocketCan(addr) | Transport::Connect(addr) => {
            let b = Bus::open(addr, &open)
                .await
                .with_context(|| format!("--bus {addr}"))?;
            let rec = if record {
                Some(Bus::open(addr, &open).await?)
            } else {
                None
            };
            (b, rec, None)
        }
    })
}

/// One line on stdout, flushed. A reader that has gone (a parent that read only the
/// `listening` line) is not an error of the vehicle: the line is dropped.
fn say(line: &str) {
    let mut out = std::io::stdout().lock();
    if let Err(e) = writeln!(out, "{line}").and_then(|()| out.flush()) {
        tracing::debug!(%e, "stdout: line dropped");
    }
}

fn spawn_recorder<B: CanBus + 'static, W: Write + Send + 'static>(
    mut rec: Recorder<B, W>,
    stop: Arc<AtomicBool>,
) -> tokio::task::JoinHandle<Result<()>> {
    tokio::spawn(async move {
        let mut tick = tokio::time::interval(Duration::from_millis(10));
        while !stop.load(Ordering::Relaxed) {
            tick.tick().await;
            rec.record_available()?;
        }
        // Let the last frames arrive, then write them.
        tokio::time::sleep(Duration::from_millis(20)).await;
        rec.record_available()?;
        Ok(())
    })
}

fn spawn_signal_handler(stop: Arc<AtomicBool>) -> Result<()> {
    use tokio::signal::unix::{SignalKind, signal};
    let mut term = signal(SignalKind::terminate()).context("SIGTERM handler")?;
    let mut int = signal(SignalKind::interrupt()).context("SIGINT handler")?;
    tokio::spawn(async move {
        tokio::select! {
            _ = term.recv() => {}
            _ = int.recv() => {}
        }
        tracing::info!("signal: stopping");
        stop.store(true, Ordering::Relaxed);
    });
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn bus_addresses() {
        let t = |s: &str| transport(s, "can0").map_err(|e| e.to_string());
        assert_eq!(t("vcan0"), Ok(Transport::SocketCan("vcan0".into())));
        assert_eq!(
            t("tcp://127.0.0.1:0"),
            Ok(Transport::Listen("127.0.0.1:0".into()))
        );
        assert_eq!(
            t("tcp-listen://[::1]:5"),
            Ok(Transport::Listen("[::1]:5".into()))
        );
        assert_eq!(
            t("tcp-connect://127.0.0.1:29536"),
            Ok(Transport::Connect("tcp://127.0.0.1:29536/can0".into()))
        );
        assert!(t("inproc").unwrap_err().contains("--fast"));
        assert!(t("udp://x:1").unwrap_err().contains("unknown scheme"));
        assert!(t("tcp://nohost").unwrap_err().contains("HOST:PORT"));
    }
}
