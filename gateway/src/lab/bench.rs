//! `wipcar-gateway bench`: the loop measured on the in-process bus in real time (latency,
//! jitter, CPU from /proc), with and without a flood of unrelated frames, the simulated vehicle
//! as the test rig; and the `--fast` demo's wall time.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context, Result, bail};
use wipcar_controller::ControllerKind;
use wipcar_drivers::{Bus, MonotonicClock, SharedClock};

use super::demo;
use super::live_demo::{live_core, rig_vehicle};
use super::lockstep_demo::LockstepOptions;
use crate::live_run::{LiveRun, io_runtime, run_live};

/// The bench's options.
#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Seconds of each real-time run (1 to 86400).
    #[arg(long, default_value = "10", allow_hyphen_values = true)]
    pub seconds: f64,
    /// Unrelated frames per second in the flood run (at most 1000000).
    #[arg(long, default_value = "10000", allow_hyphen_values = true)]
    pub flood: u32,
    /// The CPU the control thread and the simulated vehicle's timing thread share in the
    /// pinned runs (as a CAN interrupt and the thread reading it share a core on a
    /// vehicle).
    #[arg(long, default_value = "0", allow_hyphen_values = true)]
    pub cpu: usize,
    /// How long before each send slot the simulated vehicle stops sleeping and spins, us
    /// (so the test rig's frames leave on time and the figures are the gateway's; at most
    /// 10000).
    #[arg(long, default_value = "300", allow_hyphen_values = true)]
    pub sim_spin_us: u64,
    /// PM QoS request held during the runs (/dev/cpu_dma_latency, as cyclictest does):
    /// CPUs do not sleep in idle states slower to leave than this, us (at most 2000000000).
    #[arg(long, default_value = "0", allow_hyphen_values = true)]
    pub cpu_dma_latency_us: u32,
    /// Leave the CPUs' idle states to the OS (no PM QoS request).
    #[arg(long)]
    pub os_idle: bool,
    /// Pairs of pinned runs (quiet, flood); the figures are their medians (1 to 100).
    #[arg(long, default_value = "3", allow_hyphen_values = true)]
    pub repeat: usize,
}

impl From<&BenchArgs> for BenchOpts {
    fn from(a: &BenchArgs) -> Self {
        BenchOpts {
            repeat: a.repeat,
            seconds: a.seconds,
            flood: a.flood,
            cpu: a.cpu,
            sim_spin: Duration::from_micros(a.sim_spin_us),
            cpu_dma_latency_us: (!a.os_idle).then_some(a.cpu_dma_latency_us),
        }
    }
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

/// What a bench run writes beside the loop.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Recording {
    /// Nothing (the loop alone).
    Nothing,
    /// can.log, as every demo and `run` with a log directory writes it.
    CanLog,
    /// can.log and run.mcap (its frames from can.log's recorder, its cycles from the control
    /// thread's hook), as the real-time demo writes them.
    CanLogMcap,
}

/// Where a bench run records (`rec`): a temporary directory (removed when dropped), can.log's
/// path in it and run.mcap being written there.
fn recording(
    rec: Recording,
    db: &wipcar_dbc::Database,
) -> Result<(
    TempDir,
    Option<std::path::PathBuf>,
    Option<crate::run_mcap::RunMcap>,
)> {
    let dir = TempDir(
        std::env::temp_dir().join(format!("wipcar-bench-rec-{}-{rec:?}", std::process::id())),
    );
    if rec == Recording::Nothing {
        return Ok((dir, None, None));
    }
    std::fs::create_dir_all(&dir.0).with_context(|| format!("bench: {}", dir.0.display()))?;
    let can_log = Some(dir.0.join("can.log"));
    let mcap = if rec == Recording::CanLogMcap {
        let path = dir.0.join(crate::run_mcap::FILE_NAME);
        let m = crate::run_mcap::RunMcap::create(&path, db)
            .with_context(|| format!("bench: {}", path.display()))?;
        Some(m)
    } else {
        None
    };
    Ok((dir, can_log, mcap))
}

/// One real-time run of the paper's vehicle and the gateway on the in-process bus, with
/// `flood` frames/s of unrelated ids; `cpu`: the control thread and the vehicle's timing thread
/// pinned to it (None: where the scheduler puts them); `rec`: what it records.
fn bench_once(
    o: &BenchOpts,
    flood: u32,
    cpu: Option<usize>,
    rec: Recording,
) -> Result<BenchFigures> {
    let seconds = o.seconds;
    let scenario = demo::load_scenario(None)?;
    let db = demo::load_dbc(None)?;
    let mut cfg = demo::demo_config(&scenario, "inproc", ControllerKind::NeuralAdaptive);
    cfg.telemetry.mavlink.clear();
    cfg.realtime.cpu = cpu;
    let core = live_core(&scenario, &db, &cfg)?;
    // The gateway's runtime and the vehicle's in separate runtimes, so their threads can be
    // told apart in /proc (the gateway: "gw-io" tokio threads and "wipcar-control").
    let rt = io_runtime(&cfg.realtime, "gw-io")?;
    // The simulated vehicle is the test rig: it gets SCHED_FIFO too (best effort), so its
    // frames leave on time and the figures are the gateway's, not the machine's load.
    let sim_rt = io_runtime(&cfg.realtime, "sim")?;
    let clock: SharedClock = Arc::new(MonotonicClock::new());
    let inproc = wipcar_drivers::InprocBus::with_capacity(clock.clone(), 1 << 15);
    let vehicle = rig_vehicle(&db, &scenario, &cfg.dbc.mapping)?;
    let stop = Arc::new(AtomicBool::new(false));
    let vbus = Arc::new(inproc.handle());
    let sopts = wipcar_sim_ecu::wall_clock::RealtimeOptions {
        duration: Some(Duration::from_secs_f64(seconds + 1.0)),
        stop: stop.clone(),
        spin: o.sim_spin,
        cpu,
        ..Default::default()
    };
    let c2 = clock.clone();
    let sim = sim_rt.spawn(async move {
        wipcar_sim_ecu::wall_clock::run(vehicle, vbus, c2, None, sopts).await
    });
    let flood_thread = (flood > 0).then(|| spawn_flood(inproc.handle(), flood, stop.clone()));
    let bus = Arc::new(Bus::Inproc(inproc.handle()));
    crate::control_thread::set_filters(&*bus, &core)?;
    let (_dir, can_log, mcap) = recording(rec, &db)?;
    let cpu0 = thread_cpu_seconds(&["gw-io", "wipcar-control"]);
    let wall0 = std::time::Instant::now();
    let outcome = run_live(
        &rt,
        core,
        bus,
        clock,
        stop.clone(),
        LiveRun {
            duration_ref_s: Some(seconds),
            max_wall: Some(Duration::from_secs_f64(seconds + 15.0)),
            realtime: cfg.realtime,
            watchdog: Duration::from_secs_f64(cfg.control.watchdog_ms / 1e3),
            control_rate_hz: cfg.control.rate_hz,
            status_period: 0.0,
            progress_total: None,
            notifier: None,
            can_log,
            keep_rows: false,
            rec_addr: None,
            csv: None,
            mavlink: None,
            mcap,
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
    if let Some(Ok(h)) = flood_thread {
        let rate = h.join().unwrap_or(0.0);
        eprintln!("  flood: {rate:.0} frames/s of unrelated ids");
    }
    if let Some(e) = outcome.output_error {
        bail!("bench: {e}");
    }
    if let Some((counts, dropped)) = &outcome.mcap {
        eprintln!(
            "  run.mcap: {} frames, {} cycles, {dropped} items dropped (its queue was full)",
            counts.can_raw, counts.controller
        );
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

/// The flood: `flood` frames/s of unrelated ids, paced in 1 ms bursts, from its own thread,
/// until `stop`; the thread returns the rate it reached.
fn spawn_flood(
    h: wipcar_drivers::InprocHandle,
    flood: u32,
    stop: Arc<AtomicBool>,
) -> std::io::Result<std::thread::JoinHandle<f64>> {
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
}

/// The longest `--seconds`: a day per run (the time spans built from it stay far from any
/// limit).
const MAX_SECONDS: f64 = 86_400.0;

/// The largest `--flood`, frames/s: 100 times what a saturated 1 Mbit/s bus carries.
const MAX_FLOOD: u32 = 1_000_000;

/// The longest `--sim-spin-us`: 10 ms, longer than any send slot already (the rig then never
/// sleeps and spins a CPU all the time); a larger value only means the same.
const MAX_SIM_SPIN_US: u64 = 10_000;

/// The largest `--cpu-dma-latency-us`: the kernel takes an s32, the configuration's bound.
const MAX_CPU_DMA_LATENCY_US: u32 = 2_000_000_000;

/// Runs the bench and prints its figures.
pub fn bench(a: &BenchArgs) -> Result<()> {
    let o = &BenchOpts::from(a);
    let (seconds, flood) = (o.seconds, o.flood);
    if !(seconds.is_finite() && (1.0..=MAX_SECONDS).contains(&seconds)) {
        bail!("--seconds {seconds}: must be from 1 to {MAX_SECONDS:.0}");
    }
    if !(1..=100).contains(&o.repeat) {
        bail!("--repeat {}: must be from 1 to 100", o.repeat);
    }
    if flood > MAX_FLOOD {
        bail!("--flood {flood}: at most {MAX_FLOOD} frames/s");
    }
    if a.sim_spin_us > MAX_SIM_SPIN_US {
        bail!("--sim-spin-us {}: at most {MAX_SIM_SPIN_US}", a.sim_spin_us);
    }
    if a.cpu_dma_latency_us > MAX_CPU_DMA_LATENCY_US {
        bail!(
            "--cpu-dma-latency-us {}: at most {MAX_CPU_DMA_LATENCY_US} (as [realtime] cpu_dma_latency_us)",
            a.cpu_dma_latency_us
        );
    }
    if o.cpu >= std::thread::available_parallelism().map_or(1, |n| n.get()) {
        bail!("--cpu {}: this machine has no such CPU", o.cpu);
    }
    let qos = crate::os_tuning::hold_cpu_latency(&crate::config::RealtimeConfig {
        cpu_dma_latency_us: o.cpu_dma_latency_us,
        ..Default::default()
    });
    let qos_text = match &qos {
        Ok(Some(g)) => format!("CPU latency held at {} us", g.us()),
        Ok(None) => "idle states left to the OS".to_string(),
        Err(e) => format!("idle states left to the OS ({e})"),
    };
    println!(
        "wipcar-gateway bench (in-process bus, real time, {:.0} Hz, {seconds} s per run; pinned: control thread and simulated vehicle on CPU {}; {qos_text})",
        crate::config::ControlConfig::default().rate_hz,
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
        let q = bench_once(o, 0, Some(o.cpu), Recording::Nothing)?;
        row(&format!("quiet bus, pinned #{i}"), &q);
        let l = bench_once(o, flood, Some(o.cpu), Recording::Nothing)?;
        row(&format!("flood {flood}/s, pinned #{i}"), &l);
        quiets.push(q);
        louds.push(l);
    }
    let free = bench_once(o, 0, None, Recording::Nothing)?;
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
    record_runs(o, &row, change)?;
    time_fast_demo()?;
    time_paced_demo()?;
    println!(
        "targets: latency p99 < 50 us, jitter p99 < 100 us, CPU < 10 %, flood change < 20 %, --fast --no-mcap >= 200x, --fast over TCP >= 10x"
    );
    Ok(())
}

/// What recording costs the loop: quiet pinned runs that write can.log, and the same with
/// run.mcap too (alternating, so each pair shares the machine's state), their medians and the
/// change run.mcap makes to the latency and the CPU.
fn record_runs(
    o: &BenchOpts,
    row: &dyn Fn(&str, &BenchFigures),
    change: impl Fn(f64, f64) -> f64,
) -> Result<()> {
    let mut logs = Vec::new();
    let mut mcaps = Vec::new();
    for i in 1..=o.repeat {
        let l = bench_once(o, 0, Some(o.cpu), Recording::CanLog)?;
        row(&format!("can.log, pinned #{i}"), &l);
        let m = bench_once(o, 0, Some(o.cpu), Recording::CanLogMcap)?;
        row(&format!("+ run.mcap, pinned #{i}"), &m);
        logs.push(l);
        mcaps.push(m);
    }
    let log = BenchFigures::median(&logs);
    let mcap = BenchFigures::median(&mcaps);
    println!("  median of {} runs:", o.repeat);
    row("can.log, pinned", &log);
    row("+ run.mcap, pinned", &mcap);
    println!(
        "  run.mcap changes (pinned): latency p50 {:+.1} %, p99 {:+.1} %, compute p99 {:+.1} %, CPU {:+.1} points, overruns {} -> {} (target: no worse than the run's own spread)",
        change(log.latency_p50, mcap.latency_p50),
        change(log.latency_p99, mcap.latency_p99),
        change(log.compute_p99, mcap.compute_p99),
        mcap.cpu_percent - log.cpu_percent,
        log.overruns,
        mcap.overruns
    );
    Ok(())
}

/// Times the `--fast` demo of the 30 s paper scenario without run.mcap (its run, run.csv,
/// can.log, telemetry.tlog and summary.json), then its figures apart (their drawing is not the
/// loop), then the same with run.mcap (what `demo --fast` writes by default); then the whole
/// `demo --fast --bus tcp://127.0.0.1:0` command (the vehicle as a second process, lockstep
/// over socketcand), and prints the four.
fn time_fast_demo() -> Result<()> {
    let scenario = demo::load_scenario(None)?;
    let db = demo::load_dbc(None)?;
    let cfg = demo::demo_config(&scenario, "inproc", ControllerKind::NeuralAdaptive);
    let dir = TempDir(std::env::temp_dir().join(format!("wipcar-bench-{}", std::process::id())));
    let out = &dir.0;
    // The loop and the logs of the lockstep issue (can.log, run.csv): `demo --fast --no-mcap`.
    let t0 = std::time::Instant::now();
    let no_mcap = LockstepOptions {
        mcap: false,
        ..LockstepOptions::unpaced(out.clone())
    };
    let (summary, _) = super::demo_cmd::fast(&scenario, &db, &cfg, &no_mcap)?;
    let no_mcap_wall = t0.elapsed().as_secs_f64();
    let t1 = std::time::Instant::now();
    let _ = demo::figures(out, "bench");
    let fig_wall = t1.elapsed().as_secs_f64();
    println!(
        "  demo --fast --no-mcap, 30 s paper scenario (the loop, can.log, run.csv): {no_mcap_wall:.3} s wall, {:.0}x real time ({} cycles, fell {}), figures {fig_wall:.3} s more (target: >= 200x)",
        summary.duration_s / no_mcap_wall,
        summary.timing.cycles,
        summary.fell
    );
    // The same run with run.mcap, as `demo --fast` runs by default: what the recorder costs
    // when nothing paces the loop (its thread's JSON and LZ4 beside the loop's).
    let t2 = std::time::Instant::now();
    let (s2, _) =
        super::demo_cmd::fast(&scenario, &db, &cfg, &LockstepOptions::unpaced(out.clone()))?;
    let fast_wall = t2.elapsed().as_secs_f64();
    println!(
        "  demo --fast (with run.mcap), the same: {fast_wall:.3} s wall, {:.0}x real time (run.mcap costs {:+.3} s: {} bytes)",
        s2.duration_s / fast_wall,
        fast_wall - no_mcap_wall,
        std::fs::metadata(out.join(crate::run_mcap::FILE_NAME)).map_or(0, |m| m.len())
    );
    let exe = std::env::current_exe().context("bench: this binary's path")?;
    let t2 = std::time::Instant::now();
    let status = std::process::Command::new(&exe)
        .args(["demo", "--fast", "--bus", "tcp://127.0.0.1:0"])
        .args([
            "--log-level",
            "error",
            "--mavlink",
            "udpout:127.0.0.1:9",
            "--out",
        ])
        .arg(out.join("tcp"))
        .stdout(std::process::Stdio::null())
        .status()
        .with_context(|| {
            format!(
                "bench: {} demo --fast --bus tcp://127.0.0.1:0",
                exe.display()
            )
        })?;
    let tcp_wall = t2.elapsed().as_secs_f64();
    if !status.success() {
        bail!("bench: demo --fast --bus tcp://127.0.0.1:0: {status}");
    }
    println!(
        "  demo --fast --bus tcp://127.0.0.1:0 (two processes, lockstep over socketcand), the whole command with its figures: {tcp_wall:.3} s wall, {:.1}x real time (target: >= 10x)",
        summary.duration_s / tcp_wall
    );
    Ok(())
}

/// Seconds of the paper scenario in the paced demo's timing.
const PACED_SECONDS: &str = "5";

/// The paced demo (`demo`, the README's first command, paced at 1x) on the first
/// [`PACED_SECONDS`] s of the paper scenario, the whole command with its figures, without and
/// with run.mcap, timed through this binary: pacing hides the recorder's work, so the two walls
/// should be the same.
fn time_paced_demo() -> Result<()> {
    let exe = std::env::current_exe().context("bench: this binary's path")?;
    let dir =
        TempDir(std::env::temp_dir().join(format!("wipcar-bench-paced-{}", std::process::id())));
    let mut walls = [0.0; 2];
    for (wall, extra) in walls.iter_mut().zip([&["--no-mcap"][..], &[][..]]) {
        let t = std::time::Instant::now();
        // Its output (the status line) is kept for the error, not printed.
        let out = std::process::Command::new(&exe)
            .args(["demo", "--duration", PACED_SECONDS, "--log-level", "error"])
            .args(["--mavlink", "udpout:127.0.0.1:9", "--out"])
            .arg(&dir.0)
            .args(extra)
            .output()
            .with_context(|| format!("bench: {} demo --duration {PACED_SECONDS}", exe.display()))?;
        *wall = t.elapsed().as_secs_f64();
        if !out.status.success() {
            let err = String::from_utf8_lossy(&out.stderr);
            bail!(
                "bench: demo --duration {PACED_SECONDS} {}: {}: {}",
                extra.join(" "),
                out.status,
                err.lines().last().unwrap_or("")
            );
        }
    }
    println!(
        "  demo (paced at 1x), {PACED_SECONDS} s of the paper scenario, the whole command: {:.3} s wall with --no-mcap, {:.3} s with run.mcap ({:+.3} s; target: the same)",
        walls[0],
        walls[1],
        walls[1] - walls[0]
    );
    Ok(())
}

/// A directory removed when dropped (the bench's outputs, however it ends).
struct TempDir(std::path::PathBuf);

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}
