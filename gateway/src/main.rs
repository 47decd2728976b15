//! `wipcar-gateway`: the WIP-car's CAN gateway service (`run`), its pre-flight check (`check`)
//! and the demo (`demo`). See docs/gateway.md.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::sync_channel;
use std::time::Duration;

use anyhow::{Context, Result, anyhow, bail};
use clap::{Parser, Subcommand};
use wipcar_controller::ControllerKind;
use wipcar_drivers::{Bus, BusAddr, MonotonicClock, OpenOptions, SharedClock};
use wipcar_gateway::config::GatewayConfig;
use wipcar_gateway::control_cycle::{
    ControlCore, CoreOptions, CycleReport, HeadingRef, SpeedSource,
};
use wipcar_gateway::control_thread::{
    self, ControlEvent, ControlThreadCounters, ControlThreadOptions,
};
use wipcar_gateway::demo::{self, DemoError, FastOptions};
use wipcar_gateway::record::{CycleRow, RunCsv, Truth};
use wipcar_gateway::supervisor::SupState;
use wipcar_gateway::watchdog::Notifier;

/// The WIP-car's CAN gateway: control loop and safety supervisor over CAN.
#[derive(Debug, Parser)]
#[command(name = "wipcar-gateway", version)]
struct Cli {
    /// Log level (error, warn, info, debug, trace); RUST_LOG overrides it.
    #[arg(long, global = true, default_value = "warn")]
    log_level: String,
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Run the gateway service on a vehicle.
    Run {
        /// The configuration file (TOML).
        #[arg(long)]
        config: PathBuf,
    },
    /// Validate the configuration, the DBC and the mapping, and that the bus exists and is up,
    /// without sending a frame.
    Check {
        /// The configuration file (TOML).
        #[arg(long)]
        config: PathBuf,
    },
    /// The demo: a scenario's simulated vehicle and the gateway on one bus.
    Demo(DemoArgs),
    /// Measure the loop: in-process bus, real time, 500 Hz (latency, jitter, CPU), with and
    /// without a flood of unrelated frames, and the --fast demo's wall time.
    Bench {
        /// Seconds of each real-time run.
        #[arg(long, default_value = "10")]
        seconds: f64,
        /// Unrelated frames per second in the flood run.
        #[arg(long, default_value = "10000")]
        flood: u32,
        /// The CPU the control thread and the simulated vehicle's timing thread share in the
        /// pinned runs (as a CAN interrupt and the thread reading it share a core on a
        /// vehicle).
        #[arg(long, default_value = "0")]
        cpu: usize,
        /// How long before each send slot the simulated vehicle stops sleeping and spins, us
        /// (so the test rig's frames leave on time and the figures are the gateway's).
        #[arg(long, default_value = "300")]
        sim_spin_us: u64,
        /// PM QoS request held during the runs (/dev/cpu_dma_latency, as cyclictest does):
        /// CPUs do not sleep in idle states slower to leave than this, us.
        #[arg(long, default_value = "0")]
        cpu_dma_latency_us: u32,
        /// Leave the CPUs' idle states to the OS (no PM QoS request).
        #[arg(long)]
        os_idle: bool,
        /// Pairs of pinned runs (quiet, flood); the figures are their medians.
        #[arg(long, default_value = "3")]
        repeat: usize,
    },
}

#[derive(Debug, clap::Args)]
struct DemoArgs {
    /// Scenario file (default: the paper's scenario, built in).
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// neural-adaptive, pd or computed-torque.
    #[arg(long, default_value = "neural-adaptive")]
    controller: String,
    /// Virtual time, as fast as the machine goes.
    #[arg(long)]
    fast: bool,
    /// inproc, a SocketCAN interface (vcan0), or tcp://HOST:PORT (the vehicle as a second
    /// process, wipcar-sim-ecu, serving socketcand there; port 0 = any free port).
    #[arg(long, default_value = "inproc")]
    bus: String,
    /// MAVLink endpoint(s) (udpout:HOST:PORT, udpin:, tcpin:, serial:).
    #[arg(long)]
    mavlink: Vec<String>,
    /// Output directory.
    #[arg(long, default_value = "out")]
    out: PathBuf,
    /// Run length in seconds (default: the scenario's).
    #[arg(long)]
    duration: Option<f64>,
    /// The DBC (default: dbc/wipcar.dbc, built in).
    #[arg(long)]
    dbc: Option<PathBuf>,
    /// Gateway configuration laid over the demo's (only the keys it sets: timeouts, control,
    /// limits, arming, controller gains, ...); the scenario still comes from --scenario.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Pin the simulated vehicle's timing thread (in-process, or in the wipcar-sim-ecu this
    /// starts) to this CPU, best effort (default: the control thread's `[realtime] cpu`, when
    /// set). Real time only.
    #[arg(long)]
    sim_cpu: Option<usize>,
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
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
                "wipcar-gateway: error: {} (see --help)",
                first.trim_start_matches("error: ")
            );
            return ExitCode::from(2);
        }
    };
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(&cli.log_level));
    // Log lines are written to stderr by their own thread: a stalled stderr (a full journald
    // pipe, a slow console) must never stall the control thread that logged. If that thread
    // falls 128k lines behind, lines are dropped, and the count is printed at exit.
    let (log_writer, log_guard) = tracing_appender::non_blocking::NonBlockingBuilder::default()
        .lossy(true)
        .thread_name("wipcar-log")
        .finish(std::io::stderr());
    let log_dropped = log_writer.error_counter();
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(log_writer)
        .init();
    let res = match cli.cmd {
        Cmd::Run { config } => cmd_run(&config),
        Cmd::Check { config } => cmd_check(&config),
        Cmd::Demo(a) => cmd_demo(a),
        Cmd::Bench {
            seconds,
            flood,
            cpu,
            sim_spin_us,
            cpu_dma_latency_us,
            os_idle,
            repeat,
        } => cmd_bench(&BenchOpts {
            repeat,
            seconds,
            flood,
            cpu,
            sim_spin: Duration::from_micros(sim_spin_us),
            cpu_dma_latency_us: (!os_idle).then_some(cpu_dma_latency_us),
        }),
    };
    // Flush the log lines before the last words on stderr.
    drop(log_guard);
    if log_dropped.dropped_lines() > 0 {
        eprintln!(
            "wipcar-gateway: {} log lines dropped (stderr did not keep up)",
            log_dropped.dropped_lines()
        );
    }
    match res {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let msg = demo::one_line(&format!("{e:#}"));
            eprintln!("wipcar-gateway: error: {msg}");
            ExitCode::from(2)
        }
    }
}

fn load_config(path: &Path) -> Result<(GatewayConfig, wipcar_dbc::Database)> {
    let cfg = GatewayConfig::load(path)?;
    let db = wipcar_dbc::Database::from_path(&cfg.dbc.path)
        .map_err(|e| anyhow!("dbc.path {}: {}", cfg.dbc.path.display(), e))?;
    wipcar_gateway::inputs::check_mapping(&db, &cfg.dbc.mapping)?;
    wipcar_gateway::telemetry_tap::check_key_file(&cfg)
        .map_err(|e| anyhow!("telemetry.key_file: {e}"))?;
    Ok((cfg, db))
}

/// Whether the bus exists and is up, without sending a frame.
fn check_bus(addr: &str) -> Result<String> {
    let parsed: BusAddr = addr.parse().map_err(|e| anyhow!("bus.interface: {e}"))?;
    match parsed {
        BusAddr::Inproc => Ok("inproc (in-process bus: nothing to check)".into()),
        BusAddr::SocketCan { iface } => {
            let dir = Path::new("/sys/class/net").join(&iface);
            if !dir.exists() {
                bail!(
                    "bus.interface: no network interface {iface} (bring it up: ip link set {iface} type can bitrate 500000 && ip link set {iface} up)"
                );
            }
            let flags = std::fs::read_to_string(dir.join("flags")).unwrap_or_default();
            let flags = u32::from_str_radix(flags.trim().trim_start_matches("0x"), 16).unwrap_or(0);
            if flags & 1 == 0 {
                bail!("bus.interface: {iface} exists but is down (ip link set {iface} up)");
            }
            Ok(format!("{iface} is up"))
        }
        BusAddr::Socketcand { host, port, .. } => {
            let addr = format!("{host}:{port}");
            std::net::TcpStream::connect_timeout(
                &addr
                    .parse()
                    .or_else(|_| {
                        use std::net::ToSocketAddrs;
                        addr.to_socket_addrs()
                            .ok()
                            .and_then(|mut a| a.next())
                            .ok_or(())
                    })
                    .map_err(|()| anyhow!("bus.interface: cannot resolve {addr}"))?,
                Duration::from_secs(2),
            )
            .map_err(|e| anyhow!("bus.interface: socketcand server {addr} unreachable: {e}"))?;
            Ok(format!("socketcand server {addr} reachable"))
        }
    }
}

fn cmd_check(path: &Path) -> Result<()> {
    let (cfg, db) = load_config(path)?;
    let ctrl = wipcar_gateway::controllers::build(
        cfg.controller.kind,
        &cfg.controller.gains,
        cfg.vehicle,
        cfg.limits.torque_nm,
    )?;
    let bus = check_bus(&cfg.bus.interface)?;
    println!("config {}: ok", path.display());
    println!(
        "dbc {}: ok ({} messages, mapping complete)",
        cfg.dbc.path.display(),
        db.messages().len()
    );
    println!("controller {}: ok", ctrl.name());
    println!("bus {bus}");
    Ok(())
}

/// Rows from the control thread to the writer thread (bounded: a full queue drops the row,
/// counted, never a cycle).
struct RowTap {
    tx: std::sync::mpsc::SyncSender<(CycleRow, f64)>,
    dropped: Arc<AtomicU64>,
}

/// The numbers of the terminal's status line, copied by the control thread each cycle (no
/// formatting, no allocation there) and formatted by the status thread.
#[derive(Debug, Clone, Copy)]
struct StatusSnapshot {
    state: SupState,
    tilt: f64,
    speed: f64,
    heading: f64,
    rate: f64,
    errors: u64,
}

impl StatusSnapshot {
    const INIT: StatusSnapshot = StatusSnapshot {
        state: SupState::Init,
        tilt: 0.0,
        speed: 0.0,
        heading: 0.0,
        rate: 0.0,
        errors: 0,
    };

    fn of(r: &CycleReport, rate: f64, errors: u64) -> Self {
        StatusSnapshot {
            state: r.decision.state,
            tilt: r.row.meas_tilt,
            speed: r.row.meas_speed,
            heading: r.row.meas_heading,
            rate,
            errors,
        }
    }
}

impl std::fmt::Display for StatusSnapshot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "state {:<7} tilt {:+.4} rad  speed {:+.2} m/s  heading {:+.3} rad  loop {:.0} Hz  bus errors {}",
            self.state.name(),
            self.tilt,
            self.speed,
            self.heading,
            self.rate,
            self.errors
        )
    }
}

fn open_bus_blocking(rt: &tokio::runtime::Runtime, addr: &str, clock: SharedClock) -> Result<Bus> {
    let opts = OpenOptions {
        clock,
        ..OpenOptions::default()
    };
    rt.block_on(Bus::open(addr, &opts))
        .map_err(|e| anyhow!("bus.interface {addr}: {e}"))
}

fn signal_stop(rt: &tokio::runtime::Runtime, stop: Arc<AtomicBool>) {
    rt.spawn(async move {
        use tokio::signal::unix::{SignalKind, signal};
        let (Ok(mut int), Ok(mut term)) = (
            signal(SignalKind::interrupt()),
            signal(SignalKind::terminate()),
        ) else {
            return;
        };
        tokio::select! {
            _ = int.recv() => tracing::warn!("SIGINT: stopping (torque off)"),
            _ = term.recv() => tracing::warn!("SIGTERM: stopping (torque off)"),
        }
        stop.store(true, Ordering::Relaxed);
    });
}

/// The gateway's tokio runtime: one I/O worker, at SCHED_FIFO one below the control thread
/// when `[realtime] fifo_priority` is set (best effort).
fn io_runtime(
    rt: &wipcar_gateway::config::RealtimeConfig,
    name: &str,
) -> Result<tokio::runtime::Runtime> {
    let prio = rt.fifo_priority.map(|p| p.saturating_sub(1).max(1));
    Ok(tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .thread_name(name)
        .on_thread_start(move || {
            if let Some(p) = prio
                && let Err(e) = wipcar_drivers::rt::set_fifo(p)
            {
                tracing::debug!(error = %e, "I/O thread stays at normal priority");
            }
        })
        .enable_all()
        .build()?)
}

fn cmd_run(path: &Path) -> Result<()> {
    let (mut cfg, db) = load_config(path)?;
    // Parameters a ground station saved win over the file's values (then checked again).
    let tlog = cfg.log.dir.as_ref().map(|d| d.join("telemetry.tlog"));
    let mavlink = mavlink_for(&mut cfg, tlog)?;
    cfg.validate(path)?;
    wipcar_gateway::os_tuning::lock_memory(&cfg.realtime)?;
    let _cpu_latency = wipcar_gateway::os_tuning::hold_cpu_latency(&cfg.realtime)?;
    let ctrl = wipcar_gateway::controllers::build(
        cfg.controller.kind,
        &cfg.controller.gains,
        cfg.vehicle,
        cfg.limits.torque_nm,
    )?;
    let opts = CoreOptions {
        speed_source: SpeedSource::Pedals,
        heading_ref: HeadingRef {
            offset: cfg.control.heading_ref_rad,
            rate: cfg.control.heading_ref_rate,
            ..HeadingRef::default()
        },
        wheel_radius: cfg.vehicle.wheel_radius,
        speed_loop: cfg.controller.speed_loop,
        ref_time_from_arming: true,
    };
    let core = ControlCore::new(&cfg, &db, ctrl, opts)?;
    let rt = io_runtime(&cfg.realtime, "gw-io")?;
    let clock: SharedClock = Arc::new(MonotonicClock::new());
    let bus = Arc::new(open_bus_blocking(&rt, &cfg.bus.interface, clock.clone())?);
    control_thread::set_filters(&*bus, &core)?;
    let stop = Arc::new(AtomicBool::new(false));
    signal_stop(&rt, stop.clone());
    let notifier = Notifier::from_env()?;
    let log_dir = cfg.log.dir.clone();
    let outcome = run_realtime(
        &rt,
        core,
        bus,
        clock,
        stop,
        RealtimeRun {
            duration_ref_s: None,
            max_wall: None,
            realtime: cfg.realtime,
            status_period: cfg.control.status_period_s,
            progress_total: None,
            notifier: Some(notifier),
            can_log: log_dir.as_ref().map(|d| d.join("can.log")),
            keep_rows: false,
            rec_addr: Some(cfg.bus.interface.clone()),
            csv: log_dir.as_ref().map(|d| d.join("run.csv")),
            mavlink,
        },
    )?;
    eprintln!(
        "stopped after {} cycles, final state {}",
        outcome.core.timing().cycles(),
        outcome.final_state
    );
    Ok(())
}

struct RealtimeRun {
    /// Stop when the references' time reaches this (demo).
    duration_ref_s: Option<f64>,
    /// Stop after this long in any case (a demo whose vehicle never arms must end too).
    max_wall: Option<Duration>,
    realtime: wipcar_gateway::config::RealtimeConfig,
    status_period: f64,
    progress_total: Option<f64>,
    notifier: Option<Notifier>,
    can_log: Option<PathBuf>,
    keep_rows: bool,
    csv: Option<PathBuf>,
    /// Where to open a second handle for can.log (SocketCAN, socketcand; inproc needs none).
    rec_addr: Option<String>,
    /// The MAVLink service's configuration and parameter table.
    mavlink: Option<MavlinkParts>,
}

/// The MAVLink service's configuration, parameter table, and whether sets are persisted.
type MavlinkParts = (
    wipcar_gateway::mavlink::MavlinkConfig,
    wipcar_gateway::mavlink::ParamTable,
    bool,
);

struct RealtimeOutcome {
    /// CPU seconds the control thread used.
    control_cpu_s: f64,
    core: ControlCore,
    rows: Vec<CycleRow>,
    final_state: SupState,
    counters: Arc<ControlThreadCounters>,
    rows_dropped: u64,
}

#[allow(clippy::too_many_lines)]
fn run_realtime(
    rt: &tokio::runtime::Runtime,
    core: ControlCore,
    bus: Arc<Bus>,
    clock: SharedClock,
    stop: Arc<AtomicBool>,
    o: RealtimeRun,
) -> Result<RealtimeOutcome> {
    let counters = Arc::new(ControlThreadCounters::default());
    let (etx, erx) = sync_channel::<ControlEvent>(64);
    let _guard = rt.enter();
    let state_task = control_thread::spawn_state_task(bus.clone(), etx.clone(), stop.clone());
    // can.log from a second handle on the same bus, when the transport allows one.
    let recorder = match &o.can_log {
        Some(p) => {
            if let Some(parent) = p.parent() {
                std::fs::create_dir_all(parent)
                    .with_context(|| format!("log.dir {}", parent.display()))?;
            }
            let file = std::io::BufWriter::new(
                std::fs::File::create(p).with_context(|| format!("{}", p.display()))?,
            );
            let rec_bus = match (&*bus, &o.rec_addr) {
                (Bus::Inproc(h), _) => Some(Bus::Inproc(h.bus().handle_with(false))),
                // A second socket / client on the same bus sees both directions.
                (_, Some(addr)) => Some(open_bus_blocking(rt, addr, clock.clone())?),
                (_, None) => None,
            };
            rec_bus.map(|b| {
                let stop = stop.clone();
                let offset = wipcar_drivers::candump::Recorder::<
                    Bus,
                    std::io::BufWriter<std::fs::File>,
                >::wall_clock_offset(&*clock);
                std::thread::spawn(move || {
                    let mut r =
                        wipcar_drivers::candump::Recorder::new(b, file, "can0").with_offset(offset);
                    while !stop.load(Ordering::Relaxed) {
                        if r.record_available().is_err() {
                            break;
                        }
                        std::thread::sleep(Duration::from_millis(20));
                    }
                    std::thread::sleep(Duration::from_millis(30));
                    let _ = r.record_available();
                })
            })
        }
        None => None,
    };

    // Rows: the control thread try_sends, the writer thread writes run.csv / keeps them,
    // prints the status line and feeds the watchdog while cycles keep coming.
    let (rtx, rrx) = sync_channel::<(CycleRow, f64)>(8192);
    let dropped = Arc::new(AtomicU64::new(0));
    let tap = RowTap {
        tx: rtx,
        dropped: dropped.clone(),
    };
    // MAVLink: the service in this runtime, its commands into the control thread's queue,
    // snapshots from the control thread through the non-blocking tap.
    let mut publisher = None;
    let mut service = None;
    if let Some((mcfg, table, params_persist)) = o.mavlink {
        use wipcar_gateway::mavlink::{self as mav, bridge};
        let (tap, feed) = mav::telemetry_channel();
        let (cmd_tx, cmd_rx) = mav::ground_channel();
        let svc = rt
            .block_on(mav::MavlinkService::start(&mcfg, table, feed, cmd_tx))
            .map_err(|e| anyhow!("telemetry.mavlink: {e}"))?;
        for w in svc.warnings() {
            tracing::warn!("{w}");
        }
        let etx2 = etx.clone();
        bridge::spawn(
            cmd_rx,
            move |m| {
                etx2.try_send(match m {
                    bridge::ToGateway::Request(r, reply) => ControlEvent::Request(r, Some(reply)),
                    bridge::ToGateway::Remote(sp) => ControlEvent::Remote(sp),
                    bridge::ToGateway::LinkLost(l) => ControlEvent::LinkLost(l),
                })
                .is_ok()
            },
            if params_persist {
                bridge::params_at_next_start()
            } else {
                Box::new(|name: &str, _| {
                    mav::Verdict::denied(format!(
                        "{name}: no parameter file (telemetry.params_file): not changed"
                    ))
                })
            },
        );
        publisher = Some(wipcar_gateway::telemetry_tap::Publisher::new(tap));
        service = Some(svc);
    }
    let cycles = Arc::new(AtomicU64::new(0));
    let last_state = Arc::new(std::sync::Mutex::new(StatusSnapshot::INIT));
    let cycles_c = cycles.clone();
    let last_state_c = last_state.clone();
    let stop_c = stop.clone();
    let duration_ref = o.duration_ref_s;
    let on_cycle = Box::new(move |core: &mut ControlCore, r: &CycleReport| {
        cycles_c.fetch_add(1, Ordering::Relaxed);
        if let Some(p) = publisher.as_mut() {
            p.cycle(core, r);
        }
        if let Err(TrySendErr) = tap.tx.try_send((r.row, r.ref_t)).map_err(|_| TrySendErr) {
            tap.dropped.fetch_add(1, Ordering::Relaxed);
        }
        if let Ok(mut g) = last_state_c.try_lock() {
            let ic = core.input_counters();
            *g = StatusSnapshot::of(r, core.timing().rate_hz(), ic.e2e_errors + ic.decode_errors);
        }
        if duration_ref.is_some_and(|d| r.ref_t >= d) {
            stop_c.store(true, Ordering::Relaxed);
        }
    });
    let csv_path = o.csv.clone();
    let keep = o.keep_rows;
    let rows_hint = o
        .duration_ref_s
        .map_or(0, |d| ((d + 2.0) * 500.0).ceil() as usize);
    let writer = std::thread::spawn(move || -> Result<Vec<CycleRow>> {
        let mut csv = match &csv_path {
            Some(p) => {
                if let Some(parent) = p.parent() {
                    std::fs::create_dir_all(parent)?;
                }
                Some(RunCsv::new(std::io::BufWriter::new(
                    std::fs::File::create(p)?,
                ))?)
            }
            None => None,
        };
        // Room for every row of the run up front: no reallocation (a copy, and page faults on
        // fresh memory) in the middle of a real-time run.
        let mut rows = Vec::with_capacity(if keep { rows_hint } else { 0 });
        // Polled every 20 ms rather than woken for every row: a wake-up per cycle would cost
        // the control thread a system call each cycle (the queue holds 16 s of rows).
        loop {
            let (mut row, ref_t) = match rrx.try_recv() {
                Ok(x) => x,
                Err(std::sync::mpsc::TryRecvError::Empty) => {
                    std::thread::sleep(Duration::from_millis(20));
                    continue;
                }
                Err(std::sync::mpsc::TryRecvError::Disconnected) => break,
            };
            row.t = ref_t_or(row.t, ref_t, keep);
            if let Some(w) = &mut csv {
                w.write(&row)?;
            }
            if keep {
                rows.push(row);
            }
        }
        if let Some(w) = csv {
            w.finish()?;
        }
        Ok(rows)
    });
    let control = control_thread::spawn_control_thread(
        core,
        bus.clone(),
        clock.clone(),
        erx,
        ControlThreadOptions {
            duration: o.max_wall,
            stop: stop.clone(),
            realtime: o.realtime,
            handle: rt.handle().clone(),
        },
        counters.clone(),
        on_cycle,
    )?;
    if let Some(n) = &o.notifier {
        let _ = n.notify("READY=1\nSTATUS=control loop running");
    }
    // Status, progress and watchdog on this thread.
    let tty = std::io::stderr().is_terminal();
    let mut last_cycles = 0;
    let mut last_status = std::time::Instant::now();
    let mut last_wd = std::time::Instant::now();
    let wd_period = o.notifier.as_ref().and_then(|n| n.watchdog_period());
    while !control.is_finished() {
        std::thread::sleep(Duration::from_millis(100));
        let c = cycles.load(Ordering::Relaxed);
        if let (Some(n), Some(p)) = (&o.notifier, wd_period)
            && last_wd.elapsed() >= p
            && c > last_cycles
        {
            let _ = n.notify("WATCHDOG=1");
            last_wd = std::time::Instant::now();
            last_cycles = c;
        }
        let line = last_state.lock().map(|g| g.to_string()).unwrap_or_default();
        if let Some(total) = o.progress_total {
            if tty {
                let done = (c as f64 / 500.0).min(total);
                let w = 30usize;
                let k = ((done / total) * w as f64) as usize;
                eprint!(
                    "\r[{}{}] {:5.1}/{:.0} s  {}",
                    "=".repeat(k.min(w)),
                    " ".repeat(w - k.min(w)),
                    done,
                    total,
                    line
                );
            } else if last_status.elapsed() >= Duration::from_secs(5) {
                eprintln!("{line}");
                last_status = std::time::Instant::now();
            }
        } else if o.status_period > 0.0
            && last_status.elapsed() >= Duration::from_secs_f64(o.status_period)
        {
            eprintln!("{line}");
            last_status = std::time::Instant::now();
        }
    }
    if tty && o.progress_total.is_some() {
        eprintln!();
    }
    if let Some(n) = &o.notifier {
        let _ = n.notify("STOPPING=1");
    }
    let (core, control_cpu_s) = control
        .join()
        .map_err(|_| anyhow!("control thread panicked"))?;
    stop.store(true, Ordering::Relaxed);
    let final_state = last_state.lock().map(|g| g.state).unwrap_or(SupState::Init);
    let rows = writer
        .join()
        .map_err(|_| anyhow!("writer thread panicked"))??;
    if let Some(r) = recorder {
        let _ = r.join();
    }
    rt.block_on(async {
        let _ = state_task.await;
        if let Some(svc) = service {
            svc.shutdown().await;
        }
    });
    Ok(RealtimeOutcome {
        control_cpu_s,
        core,
        rows,
        final_state,
        counters,
        rows_dropped: dropped.load(Ordering::Relaxed),
    })
}

struct TrySendErr;

/// The MAVLink service for a configuration (none without endpoints and without a tlog).
/// The parameter file, if configured, is loaded first and its values applied to `cfg`.
fn mavlink_for(cfg: &mut GatewayConfig, tlog: Option<PathBuf>) -> Result<Option<MavlinkParts>> {
    let mut table = wipcar_gateway::telemetry_tap::param_table(cfg)?;
    let persist = wipcar_gateway::telemetry_tap::load_params(cfg, &mut table)?;
    if cfg.telemetry.mavlink.is_empty() && tlog.is_none() {
        return Ok(None);
    }
    Ok(Some((
        wipcar_gateway::telemetry_tap::mavlink_config(cfg, tlog),
        table,
        persist,
    )))
}

/// Demo rows carry the scenario time (since arming); `run` keeps the clock's.
fn ref_t_or(t: f64, ref_t: f64, scenario_time: bool) -> f64 {
    if scenario_time { ref_t } else { t }
}

fn parse_controller(s: &str) -> Result<ControllerKind> {
    s.parse::<ControllerKind>()
        .map_err(|_| anyhow!("--controller {s}: expected neural-adaptive, pd or computed-torque"))
}

fn cmd_demo(a: DemoArgs) -> Result<()> {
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
        let mut tel = wipcar_gateway::telemetry_tap::VirtualTelemetry::new(&cfg)?;
        let mut hook = |core: &mut ControlCore, r: &CycleReport| tel.cycle(core, r);
        let r = demo::run_fast(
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
        demo_realtime(&a, &scenario, &db, &cfg, duration)?
    };
    print_summary(&summary, &files, started.elapsed());
    Ok(())
}

fn print_summary(s: &wipcar_gateway::record::Summary, files: &[PathBuf], wall: Duration) {
    let m = &s.metrics;
    println!();
    println!(
        "wipcar-gateway demo: scenario {} ({} s, seed {}), controller {}, clock {}, wall {:.2} s",
        s.scenario,
        s.duration_s,
        s.seed,
        s.controller,
        s.timing.clock,
        wall.as_secs_f64()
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

/// Reads the simulator's truth.csv: (scenario t, truth) rows in time order.
fn read_truth(path: &Path) -> Result<Vec<(f64, Truth)>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}", path.display()))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let v: Vec<f64> = line
            .split(',')
            .map(|x| x.trim().parse::<f64>().unwrap_or(f64::NAN))
            .collect();
        if v.len() < 14 {
            bail!(
                "{}: line {}: {} columns, expected 23",
                path.display(),
                i + 1,
                v.len()
            );
        }
        out.push((
            v[0],
            Truth {
                heading: v[1],
                distance: v[2],
                tilt: v[3],
                heading_rate: v[4],
                speed: v[5],
                tilt_rate: v[6],
                applied_torque: [v[9], v[10]],
                disturbance: [v[11], v[12], v[13]],
            },
        ));
    }
    Ok(out)
}

/// Adds the truth nearest at or before each row's scenario time (rows before the release
/// from the stand get the first truth row).
fn merge_truth(rows: &mut [CycleRow], truth: &[(f64, Truth)]) {
    let mut k = 0;
    for r in rows.iter_mut() {
        while k + 1 < truth.len() && truth[k + 1].0 <= r.t + 1e-9 {
            k += 1;
        }
        r.truth = truth.get(k).map(|t| t.1);
    }
}

/// The simulated vehicle's process, started by a two-process demo, and the thread that copies
/// its standard output to sim/stdout.txt. Dropped while it still runs (an error on the way), it
/// is stopped: SIGTERM, then SIGKILL after a second.
struct SimProcess {
    child: std::process::Child,
    stdout_copy: Option<std::thread::JoinHandle<()>>,
}

impl SimProcess {
    /// Waits up to `within` for it to end by itself.
    fn wait_for(&mut self, within: Duration) -> std::io::Result<Option<std::process::ExitStatus>> {
        let t0 = std::time::Instant::now();
        loop {
            if let Some(st) = self.child.try_wait()? {
                return Ok(Some(st));
            }
            if t0.elapsed() >= within {
                return Ok(None);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Once it has ended: waits for the copy of its standard output to reach the end of the
    /// pipe, so sim/stdout.txt is complete.
    fn stdout_complete(&mut self) {
        if let Some(copy) = self.stdout_copy.take() {
            let _ = copy.join();
        }
    }

    /// SIGTERM (it stops within one slot, flushes its logs, prints its `done` line), and SIGKILL
    /// if it has not ended after `grace`. The exit status, if it ended.
    fn stop(&mut self, grace: Duration) -> Option<std::process::ExitStatus> {
        use nix::sys::signal::{Signal, kill};
        if let Ok(pid) = i32::try_from(self.child.id()) {
            let _ = kill(nix::unistd::Pid::from_raw(pid), Signal::SIGTERM);
        }
        match self.wait_for(grace) {
            Ok(Some(st)) => Some(st),
            _ => {
                let _ = self.child.kill();
                self.child.wait().ok()
            }
        }
    }
}

impl Drop for SimProcess {
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            self.stop(Duration::from_secs(1));
        }
    }
}

fn sim_binary() -> PathBuf {
    let exe = std::env::current_exe().ok();
    if let Some(dir) = exe.as_ref().and_then(|e| e.parent()) {
        let p = dir.join("wipcar-sim-ecu");
        if p.exists() {
            return p;
        }
    }
    PathBuf::from("wipcar-sim-ecu")
}

#[allow(clippy::too_many_lines)]
fn demo_realtime(
    a: &DemoArgs,
    scenario: &wipcar_sim_ecu::scenario::Scenario,
    db: &wipcar_dbc::Database,
    cfg: &GatewayConfig,
    duration: f64,
) -> Result<(wipcar_gateway::record::Summary, Vec<PathBuf>)> {
    let rt = io_runtime(&cfg.realtime, "gw-io")?;
    let mut opts = demo::demo_core_options(scenario, cfg);
    opts.ref_time_from_arming = true;
    let core = demo::build_core(cfg, db, opts)?;
    let clock: SharedClock = Arc::new(MonotonicClock::new());
    let stop = Arc::new(AtomicBool::new(false));
    signal_stop(&rt, stop.clone());
    let sim_dir = a.out.join("sim");
    std::fs::create_dir_all(&sim_dir)?;
    let truth_path = sim_dir.join("truth.csv");
    // Written by a two-process run only: none left from an earlier run into the same --out.
    let _ = std::fs::remove_file(sim_dir.join("stdout.txt"));
    let addr: BusAddr = a.bus.parse().map_err(|e| anyhow!("--bus: {e}"))?;
    let mut child: Option<SimProcess> = None;
    let mut sim_task = None;
    // The vehicle's timing thread pinned: --sim-cpu, else the control thread's CPU when that is
    // pinned (as in the bench). On vcan each sender's frames then stay in order (the kernel
    // queues a frame on the CPU that sent it, and a sender that moves between CPUs can be
    // overtaken by itself).
    let sim_cpu = a.sim_cpu.or(cfg.realtime.cpu);
    let bus = match &addr {
        BusAddr::Inproc => {
            let inproc = wipcar_drivers::InprocBus::new(clock.clone());
            let vehicle = wipcar_sim_ecu::vehicle::Vehicle::with_options(
                db,
                scenario,
                wipcar_sim_ecu::vehicle::VehicleOptions {
                    hold_until_enabled: true,
                    ..Default::default()
                },
            )
            .map_err(|e| DemoError::Dbc(e.to_string()))?;
            let truth_file: Box<dyn Write + Send> =
                Box::new(std::io::BufWriter::new(std::fs::File::create(&truth_path)?));
            let truth = wipcar_sim_ecu::truth::TruthWriter::new(truth_file)?;
            let vbus = Arc::new(inproc.handle());
            let sopts = wipcar_sim_ecu::realtime::RealtimeOptions {
                duration: Some(Duration::from_secs_f64(duration + 0.5)),
                stop: stop.clone(),
                cpu: sim_cpu,
                ..Default::default()
            };
            let c2 = clock.clone();
            sim_task = Some(rt.spawn(async move {
                wipcar_sim_ecu::realtime::run(vehicle, vbus, c2, Some(truth), sopts).await
            }));
            Arc::new(Bus::Inproc(inproc.handle()))
        }
        other => {
            let sim_bus = match other {
                BusAddr::Socketcand { host, port, .. } => format!("tcp://{host}:{port}"),
                BusAddr::SocketCan { iface } => iface.clone(),
                BusAddr::Inproc => unreachable!("handled above"),
            };
            let mut cmd = std::process::Command::new(sim_binary());
            cmd.arg("--bus")
                .arg(&sim_bus)
                .arg("--duration")
                .arg(format!("{}", duration + 0.5))
                .arg("--out")
                .arg(&sim_dir)
                .stdout(std::process::Stdio::piped());
            if let Some(s) = &a.scenario {
                cmd.arg("--scenario").arg(s);
            }
            if let Some(c) = sim_cpu {
                cmd.arg("--cpu").arg(c.to_string());
            }
            if let Some(d) = &a.dbc {
                cmd.arg("--dbc").arg(d);
            } else {
                let dbc = sim_dir.join("wipcar.dbc");
                std::fs::write(&dbc, demo::WIPCAR_DBC)?;
                cmd.arg("--dbc").arg(&dbc);
            }
            // Spawned from a thread at SCHED_FIFO (when configured, best effort): the simulated
            // vehicle inherits it, so its frames keep their slots on a busy machine.
            let prio = cfg
                .realtime
                .fifo_priority
                .map(|p| p.saturating_sub(1).max(1));
            let spawned = std::thread::spawn(move || {
                if let Some(p) = prio {
                    let _ = wipcar_drivers::rt::set_fifo(p);
                }
                cmd.spawn()
            })
            .join()
            .map_err(|_| anyhow!("spawning wipcar-sim-ecu panicked"))?
            .with_context(|| format!("--bus {}: cannot start {}", a.bus, sim_binary().display()))?;
            // From here on an early return (an error below) stops the vehicle too.
            let sim = child.insert(SimProcess {
                child: spawned,
                stdout_copy: None,
            });
            // The simulator's standard output goes to sim/stdout.txt (its `listening` line over
            // TCP, and its closing `done` line: frames, lateness, SCHED_FIFO, CPU), drained by a
            // thread so it never writes into a full pipe.
            let out = sim
                .child
                .stdout
                .take()
                .ok_or_else(|| anyhow!("sim stdout"))?;
            let mut reader = std::io::BufReader::new(out);
            let mut first = String::new();
            if matches!(other, BusAddr::Socketcand { .. }) {
                std::io::BufRead::read_line(&mut reader, &mut first)?;
            }
            let stdout_path = sim_dir.join("stdout.txt");
            let mut sim_stdout = std::fs::File::create(&stdout_path)
                .with_context(|| format!("cannot create {}", stdout_path.display()))?;
            sim_stdout.write_all(first.as_bytes())?;
            sim.stdout_copy = Some(std::thread::spawn(move || {
                let _ = std::io::copy(&mut reader, &mut sim_stdout);
            }));
            let gw_addr = match other {
                BusAddr::Socketcand { .. } => first
                    .trim()
                    .strip_prefix("listening ")
                    .ok_or_else(|| {
                        anyhow!(
                            "--bus {}: wipcar-sim-ecu did not start its server ({})",
                            a.bus,
                            first.trim()
                        )
                    })?
                    .to_string(),
                _ => sim_bus.clone(),
            };
            let b = open_bus_blocking(&rt, &gw_addr, clock.clone())?;
            Arc::new(b)
        }
    };
    control_thread::set_filters(&*bus, &core).ok();
    let outcome = run_realtime(
        &rt,
        core,
        bus,
        clock,
        stop.clone(),
        RealtimeRun {
            duration_ref_s: Some(duration),
            max_wall: Some(Duration::from_secs_f64(duration + 15.0)),
            realtime: cfg.realtime,
            status_period: 1.0,
            progress_total: Some(duration),
            notifier: None,
            can_log: Some(a.out.join("can.log")),
            keep_rows: true,
            rec_addr: None,
            csv: None,
            mavlink: mavlink_for(&mut cfg.clone(), Some(a.out.join("telemetry.tlog")))?,
        },
    )?;
    stop.store(true, Ordering::Relaxed);
    if let Some(t) = sim_task {
        rt.block_on(t)
            .map_err(|e| anyhow!("simulated vehicle: {e}"))?
            .map_err(|e| anyhow!("simulated vehicle: {e}"))?;
    }
    if let Some(mut sim) = child.take() {
        // The simulator ends by itself shortly after the gateway (its duration is 0.5 s
        // longer); one still held on its stand (never armed) is stopped, with SIGTERM first so
        // it flushes its logs and prints its closing line.
        let status = match sim.wait_for(Duration::from_secs(5))? {
            Some(st) => Some(st),
            None => {
                tracing::warn!("wipcar-sim-ecu did not end by itself: stopped");
                sim.stop(Duration::from_secs(2))
            }
        };
        if status.is_some_and(|s| !s.success()) {
            tracing::warn!(?status, "wipcar-sim-ecu exited with an error");
        }
        sim.stdout_complete();
        let sim_can = sim_dir.join("can.log");
        if sim_can.exists() {
            std::fs::copy(&sim_can, a.out.join("can.log"))?;
        }
    }
    let mut rows = outcome.rows;
    let truth = read_truth(&truth_path)?;
    merge_truth(&mut rows, &truth);
    let csv_path = a.out.join("run.csv");
    let mut rec = demo::RunRecorder::new(
        Some(&csv_path),
        scenario.settle_s,
        cfg.limits.fall_tilt_rad,
        scenario.reference.speed.unwrap_or(scenario.initial.speed),
    )?;
    for r in &rows {
        rec.add(r)?;
    }
    let metrics = rec.finish()?;
    let core = outcome.core;
    // The faults' times on the scenario's clock (the rows' t): time since the first arming.
    let origin = core.ref_origin().unwrap_or_default();
    let detected: Vec<_> = core
        .faults()
        .iter()
        .filter(|d| d.cause.name() != "estop_request")
        .map(|d| wipcar_gateway::supervisor::FaultRecord {
            t: d.t.saturating_sub(origin),
            ..*d
        })
        .collect();
    let faults = demo::fault_entries(Some(scenario), &detected);
    let s = demo::summary(
        &scenario.name,
        scenario.seed,
        duration,
        &core,
        &metrics,
        faults,
        false,
        outcome.final_state,
    );
    let dropped = outcome.counters.rx_overflows.load(Ordering::Relaxed);
    if dropped > 0 || outcome.rows_dropped > 0 {
        tracing::warn!(
            dropped,
            rows = outcome.rows_dropped,
            "frames or rows dropped"
        );
    }
    demo::write_summary(&a.out.join("summary.json"), &s)?;
    let mut files = vec![
        a.out.join("summary.json"),
        csv_path,
        a.out.join("can.log"),
        a.out.join("telemetry.tlog"),
    ];
    files.extend(demo::figures(
        &a.out,
        &format!("gateway {}", core.controller_name()),
    )?);
    files.push(truth_path);
    let sim_stdout = sim_dir.join("stdout.txt");
    if sim_stdout.exists() {
        files.push(sim_stdout);
    }
    Ok((s, files))
}

/// CPU seconds (user + system) of this process's threads whose name starts with one of
/// `prefixes`, from /proc/self/task/*/stat.
fn thread_cpu_seconds(prefixes: &[&str]) -> f64 {
    let tick = 100.0; // USER_HZ on Linux
    let mut total = 0.0;
    let Ok(dir) = std::fs::read_dir("/proc/self/task") else {
        return f64::NAN;
    };
    for e in dir.flatten() {
        let comm = std::fs::read_to_string(e.path().join("comm")).unwrap_or_default();
        if !prefixes.iter().any(|p| comm.trim().starts_with(p)) {
            continue;
        }
        let stat = std::fs::read_to_string(e.path().join("stat")).unwrap_or_default();
        // Fields after the ")" of the command name: state is field 3; utime 14, stime 15.
        if let Some(rest) = stat.rsplit_once(')').map(|x| x.1) {
            let f: Vec<&str> = rest.split_whitespace().collect();
            if f.len() > 13 {
                let u: f64 = f[11].parse().unwrap_or(0.0);
                let s: f64 = f[12].parse().unwrap_or(0.0);
                total += (u + s) / tick;
            }
        }
    }
    total
}

struct BenchFigures {
    latency_p50: f64,
    latency_p99: f64,
    queued_p99: f64,
    compute_p99: f64,
    jitter_p99: f64,
    trigger_jitter_p99: f64,
    rate: f64,
    cpu_percent: f64,
    cycles: u64,
    overruns: u64,
    /// The simulated vehicle's frames sent more than 100 us after their slot, and all it sent.
    rig_late: u64,
    rig_frames: u64,
    /// The simulated vehicle's latest frame behind its slot, us.
    rig_max_late_us: f64,
}

impl BenchFigures {
    /// Figure by figure, the median over runs (the upper one of an even count).
    fn median(runs: &[BenchFigures]) -> BenchFigures {
        let med = |f: &dyn Fn(&BenchFigures) -> f64| {
            let mut v: Vec<f64> = runs.iter().map(f).collect();
            v.sort_by(f64::total_cmp);
            v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
        };
        // Counts are far below 2^53: exact through f64.
        let medu = |f: fn(&BenchFigures) -> u64| {
            let m = med(&|x| f(x) as f64);
            if m.is_finite() { m as u64 } else { 0 }
        };
        BenchFigures {
            latency_p50: med(&|f| f.latency_p50),
            latency_p99: med(&|f| f.latency_p99),
            queued_p99: med(&|f| f.queued_p99),
            compute_p99: med(&|f| f.compute_p99),
            jitter_p99: med(&|f| f.jitter_p99),
            trigger_jitter_p99: med(&|f| f.trigger_jitter_p99),
            rate: med(&|f| f.rate),
            cpu_percent: med(&|f| f.cpu_percent),
            cycles: medu(|f| f.cycles),
            overruns: medu(|f| f.overruns),
            rig_late: medu(|f| f.rig_late),
            rig_frames: medu(|f| f.rig_frames),
            rig_max_late_us: med(&|f| f.rig_max_late_us),
        }
    }
}

/// The bench's options (see `Cmd::Bench`).
struct BenchOpts {
    seconds: f64,
    flood: u32,
    cpu: usize,
    sim_spin: Duration,
    cpu_dma_latency_us: Option<u32>,
    repeat: usize,
}

/// One real-time run of the paper's vehicle and the gateway on the in-process bus, with
/// `flood` frames/s of unrelated ids; `cpu`: the control thread and the vehicle's timing thread
/// pinned to it (None: where the scheduler puts them).
fn bench_once(o: &BenchOpts, flood: u32, cpu: Option<usize>) -> Result<BenchFigures> {
    let seconds = o.seconds;
    let scenario = demo::load_scenario(None)?;
    let db = demo::load_dbc(None)?;
    let mut cfg = demo::demo_config(&scenario, "inproc", ControllerKind::NeuralAdaptive);
    cfg.telemetry.mavlink.clear();
    cfg.realtime.cpu = cpu;
    let mut opts = demo::demo_core_options(&scenario, &cfg);
    opts.ref_time_from_arming = true;
    let core = demo::build_core(&cfg, &db, opts)?;
    // The gateway's runtime and the vehicle's in separate runtimes, so their threads can be
    // told apart in /proc (the gateway: "gw-io" tokio threads and "wipcar-control").
    let rt = io_runtime(&cfg.realtime, "gw-io")?;
    // The simulated vehicle is the test rig: it gets SCHED_FIFO too (best effort), so its
    // frames leave on time and the figures are the gateway's, not the machine's load.
    let sim_rt = io_runtime(&cfg.realtime, "sim")?;
    let clock: SharedClock = Arc::new(MonotonicClock::new());
    let inproc = wipcar_drivers::InprocBus::with_capacity(clock.clone(), 1 << 15);
    let vehicle = wipcar_sim_ecu::vehicle::Vehicle::with_options(
        &db,
        &scenario,
        wipcar_sim_ecu::vehicle::VehicleOptions {
            hold_until_enabled: true,
            ..Default::default()
        },
    )
    .map_err(|e| anyhow!("{e}"))?;
    let stop = Arc::new(AtomicBool::new(false));
    let vbus = Arc::new(inproc.handle());
    let sopts = wipcar_sim_ecu::realtime::RealtimeOptions {
        duration: Some(Duration::from_secs_f64(seconds + 1.0)),
        stop: stop.clone(),
        spin: o.sim_spin,
        cpu,
        ..Default::default()
    };
    let c2 = clock.clone();
    let sim = sim_rt
        .spawn(async move { wipcar_sim_ecu::realtime::run(vehicle, vbus, c2, None, sopts).await });
    // The flood: unrelated ids, paced in 1 ms bursts, from its own thread.
    let flood_thread = (flood > 0).then(|| {
        let h = inproc.handle();
        let stop = stop.clone();
        std::thread::Builder::new()
            .name("flood".into())
            .spawn(move || {
                let per_ms = (flood as f64 / 1000.0).max(1.0) as u32;
                let mut n: u32 = 0;
                let start = std::time::Instant::now();
                let mut sent: u64 = 0;
                while !stop.load(Ordering::Relaxed) {
                    for _ in 0..per_ms {
                        let id = wipcar_dbc::CanId::Standard(0x600 + (n % 0x100) as u16);
                        if let Ok(f) = wipcar_dbc::CanFrame::new(id, &n.to_le_bytes()) {
                            let _ = wipcar_drivers::CanBus::try_send(&h, f);
                            sent += 1;
                        }
                        n = n.wrapping_add(1);
                    }
                    let due = Duration::from_micros(sent * 1_000_000 / u64::from(flood));
                    if let Some(w) = due.checked_sub(start.elapsed()) {
                        std::thread::sleep(w);
                    }
                }
                sent as f64 / start.elapsed().as_secs_f64()
            })
    });
    let bus = Arc::new(Bus::Inproc(inproc.handle()));
    control_thread::set_filters(&*bus, &core)?;
    let cpu0 = thread_cpu_seconds(&["gw-io", "wipcar-control"]);
    let wall0 = std::time::Instant::now();
    let outcome = run_realtime(
        &rt,
        core,
        bus,
        clock,
        stop.clone(),
        RealtimeRun {
            duration_ref_s: Some(seconds),
            max_wall: Some(Duration::from_secs_f64(seconds + 15.0)),
            realtime: cfg.realtime,
            status_period: 0.0,
            progress_total: None,
            notifier: None,
            can_log: None,
            keep_rows: false,
            rec_addr: None,
            csv: None,
            mavlink: None,
        },
    )?;
    let wall = wall0.elapsed().as_secs_f64();
    // The control thread has ended: its CPU is no longer in /proc; it reported its own.
    let cpu = outcome.control_cpu_s + (thread_cpu_seconds(&["gw-io"]) - cpu0).max(0.0);
    stop.store(true, Ordering::Relaxed);
    let rig = match sim_rt.block_on(sim) {
        Ok(Ok((_, report))) => report,
        Ok(Err(e)) => bail!("the simulated vehicle stopped: {e}"),
        Err(e) => bail!("the simulated vehicle's task failed: {e}"),
    };
    if let Some(t) = flood_thread
        && let Ok(h) = t
    {
        let rate = h.join().unwrap_or(0.0);
        eprintln!("  flood: {rate:.0} frames/s of unrelated ids");
    }
    let tm = outcome.core.timing();
    Ok(BenchFigures {
        latency_p50: tm.latency.quantile_us(0.5),
        latency_p99: tm.latency.quantile_us(0.99),
        queued_p99: tm.queued.quantile_us(0.99),
        compute_p99: tm.compute.quantile_us(0.99),
        jitter_p99: tm.jitter.quantile_us(0.99),
        trigger_jitter_p99: tm.trigger_jitter.quantile_us(0.99),
        rate: tm.rate_hz(),
        cpu_percent: 100.0 * cpu / wall,
        cycles: tm.cycles(),
        overruns: tm.overruns(),
        rig_late: rig.late_frames,
        rig_frames: rig.frames_tx,
        rig_max_late_us: rig.max_late_us,
    })
}

fn cmd_bench(o: &BenchOpts) -> Result<()> {
    let (seconds, flood) = (o.seconds, o.flood);
    if !(seconds.is_finite() && seconds >= 1.0) {
        bail!("--seconds {seconds}: at least 1");
    }
    if !(1..=100).contains(&o.repeat) {
        bail!("--repeat {}: 1..=100", o.repeat);
    }
    if o.cpu >= std::thread::available_parallelism().map_or(1, |n| n.get()) {
        bail!("--cpu {}: this machine has no such CPU", o.cpu);
    }
    let qos =
        wipcar_gateway::os_tuning::hold_cpu_latency(&wipcar_gateway::config::RealtimeConfig {
            cpu_dma_latency_us: o.cpu_dma_latency_us,
            ..Default::default()
        });
    let qos_text = match &qos {
        Ok(Some(g)) => format!("CPU latency held at {} us", g.us()),
        Ok(None) => "idle states left to the OS".to_string(),
        Err(e) => format!("idle states left to the OS ({e})"),
    };
    println!(
        "wipcar-gateway bench (in-process bus, real time, 500 Hz, {seconds} s per run; pinned: control thread and simulated vehicle on CPU {}; {qos_text})",
        o.cpu
    );
    let row = |name: &str, f: &BenchFigures| {
        println!(
            "  {name:<24} latency p50 {:6.1} us  p99 {:6.1} us (wake-up p99 {:6.1}, compute p99 {:5.1})  jitter p99 {:6.1} us (IMU frames' own {:6.1})  rate {:6.1} Hz  CPU {:4.1} %  cycles {} overruns {}  (rig: {} of {} frames >100 us late, max {:.0} us)",
            f.latency_p50,
            f.latency_p99,
            f.queued_p99,
            f.compute_p99,
            f.jitter_p99,
            f.trigger_jitter_p99,
            f.rate,
            f.cpu_percent,
            f.cycles,
            f.overruns,
            f.rig_late,
            f.rig_frames,
            f.rig_max_late_us
        );
    };
    // Quiet and flood runs alternate, so each pair shares the machine's state of the moment;
    // the medians over the runs are the figures (a 10 s window can catch the host's stalls).
    let mut quiets = Vec::new();
    let mut louds = Vec::new();
    for i in 1..=o.repeat {
        let q = bench_once(o, 0, Some(o.cpu))?;
        row(&format!("quiet bus, pinned #{i}"), &q);
        let l = bench_once(o, flood, Some(o.cpu))?;
        row(&format!("flood {flood}/s, pinned #{i}"), &l);
        quiets.push(q);
        louds.push(l);
    }
    let free = bench_once(o, 0, None)?;
    row("quiet bus, not pinned", &free);
    let quiet = BenchFigures::median(&quiets);
    let loud = BenchFigures::median(&louds);
    println!("  median of {} runs:", o.repeat);
    row("quiet bus, pinned", &quiet);
    row(&format!("flood {flood}/s, pinned"), &loud);
    let change = |a: f64, b: f64| if a > 0.0 { 100.0 * (b - a) / a } else { 0.0 };
    println!(
        "  flood changes (pinned): period {:+.2} %, latency p99 {:+.1} %",
        change(1.0 / quiet.rate, 1.0 / loud.rate),
        change(quiet.latency_p99, loud.latency_p99)
    );
    // The --fast demo of the 30 s paper scenario (no figures: their drawing is not the loop).
    let scenario = demo::load_scenario(None)?;
    let db = demo::load_dbc(None)?;
    let cfg = demo::demo_config(&scenario, "inproc", ControllerKind::NeuralAdaptive);
    let out = std::env::temp_dir().join(format!("wipcar-bench-{}", std::process::id()));
    let t0 = std::time::Instant::now();
    let r = demo::run_fast(
        &scenario,
        &db,
        &cfg,
        &FastOptions {
            out: out.clone(),
            duration_s: None,
            figures: false,
            can_log: true,
            progress: None,
        },
        None,
    )?;
    let fast_wall = t0.elapsed().as_secs_f64();
    let t1 = std::time::Instant::now();
    let _ = demo::figures(&out, "bench");
    let fig_wall = t1.elapsed().as_secs_f64();
    let _ = std::fs::remove_dir_all(&out);
    println!(
        "  demo --fast, 30 s paper scenario: {fast_wall:.3} s wall ({} cycles, fell {}), figures {fig_wall:.3} s more",
        r.summary.timing.cycles, r.summary.fell
    );
    println!(
        "targets: latency p99 < 50 us, jitter p99 < 100 us, CPU < 10 %, --fast < 1 s, flood change < 20 %"
    );
    Ok(())
}
