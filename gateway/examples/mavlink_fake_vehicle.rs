//! A fake vehicle for the MAVLink service: a control-loop-like thread at a fixed rate with a
//! synthetic snapshot and a toy supervisor, so ground-station tests (pymavlink, MAVProxy) run
//! without the real gateway. It is also the timing probe of bench/mavlink.sh.
//!
//! ```text
//! cargo run -p wipcar-gateway --example mavlink_fake_vehicle -- \
//!     --mavlink udpin:127.0.0.1:0 --mavlink tcpin:127.0.0.1:0 --params /tmp/p.txt
//! ```
//! Prints one JSON line `{"event":"ready","links":[...]}` with the bound addresses, runs until
//! SIGINT/SIGTERM or `--duration`, then prints `{"event":"done",...}` with the loop's timing.
//!
//! Toy supervisor: Init for 0.2 s, then Standby. Arm is accepted in Standby, denied with the
//! reason in Fault / EStop. Parameter `SIM_FAULT` (a fault code, 0 = none) injects a fault so the
//! tests can see a denial; setting it back to 0 returns to Standby.

use std::borrow::Cow;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Parser;
use tokio::sync::mpsc;
use wipcar_gateway::mavlink::*;

#[derive(Parser, Debug, Clone)]
#[command(about = "Fake vehicle driving the wipcar MAVLink service")]
struct Args {
    /// MAVLink endpoint (repeatable); none = the default udpout:127.0.0.1:14550.
    #[arg(long = "mavlink")]
    mavlink: Vec<String>,
    /// Parameter file (loaded at start, written on every change).
    #[arg(long)]
    params: Option<PathBuf>,
    /// Signing key file (64 hex digits).
    #[arg(long)]
    key_file: Option<PathBuf>,
    /// telemetry.tlog path.
    #[arg(long)]
    tlog: Option<PathBuf>,
    /// Stop after this many seconds (0 = run until a signal).
    #[arg(long, default_value_t = 0.0)]
    duration: f64,
    /// Loop rate, Hz.
    #[arg(long, default_value_t = 500.0)]
    rate: f64,
    /// Synthetic work per cycle, µs of arithmetic (a stand-in for the controller step).
    #[arg(long, default_value_t = 20)]
    work_us: u64,
    /// Run the loop without the MAVLink service (the bench's baseline).
    #[arg(long)]
    no_telemetry: bool,
    /// Accept remote setpoints.
    #[arg(long)]
    allow_remote_driving: bool,
    /// GCS heartbeat timeout, s.
    #[arg(long, default_value_t = 3.0)]
    gcs_timeout: f64,
    /// Instead of running: time N ATTITUDE encodes and parses (unsigned and signed), print JSON.
    #[arg(long)]
    encode_bench: Option<u32>,
}

/// ns per message to encode and to parse ATTITUDE frames, unsigned and signed.
fn encode_bench(n: u32) -> serde_json::Value {
    use mavlink::dialects::common::{ATTITUDE_DATA, MavMessage};
    let msg = MavMessage::ATTITUDE(ATTITUDE_DATA {
        time_boot_ms: 1234,
        roll: 0.01,
        pitch: -0.02,
        yaw: 1.5,
        rollspeed: 0.0,
        pitchspeed: 0.1,
        yawspeed: -0.2,
    });
    let mut out = serde_json::Map::new();
    for (label, key) in [
        ("unsigned", None),
        ("signed", Some(SigningKey::from_bytes([5; 32]))),
    ] {
        let mut codec = FrameCodec::new(1, key.as_ref());
        let t0 = Instant::now();
        let mut bytes = Vec::with_capacity(n as usize * 60);
        for _ in 0..n {
            bytes.extend_from_slice(&codec.encode(&msg));
        }
        let enc = t0.elapsed().as_secs_f64() * 1e9 / f64::from(n);
        let t0 = Instant::now();
        let mut parser = FrameParser::default();
        let mut parsed = 0u32;
        for chunk in bytes.chunks(4096) {
            parser.push(chunk);
            while let Some(f) = parser.next_frame() {
                if frame::decode(&f).is_ok() {
                    parsed += 1;
                }
            }
        }
        let dec = t0.elapsed().as_secs_f64() * 1e9 / f64::from(n);
        out.insert(
            label.into(),
            serde_json::json!({"encode_ns": enc, "parse_decode_ns": dec, "parsed": parsed}),
        );
    }
    serde_json::Value::Object(out)
}

/// The toy supervisor and vehicle state, owned by the loop thread.
struct Toy {
    state: SupState,
    fault: FaultCode,
    speed_ref: f64,
    remote: Option<RemoteSetpoint>,
    gcs_lost: bool,
    started: bool,
}

impl Toy {
    fn handle(&mut self, cmd: GroundCommand, speed: f64) {
        match cmd {
            GroundCommand::Request { request, reply } => {
                let v = self.decide(request, speed);
                let _ = reply.send(v);
            }
            GroundCommand::Setpoint(s) => self.remote = Some(s),
            GroundCommand::SetpointReleased => self.remote = None,
            GroundCommand::GcsLinkLost { action } => {
                self.gcs_lost = true;
                match action {
                    LinkLossAction::Report => {}
                    LinkLossAction::ZeroSpeed => self.speed_ref = 0.0,
                    LinkLossAction::Disarm => {
                        if self.state == SupState::Armed {
                            self.state = SupState::Standby;
                        }
                    }
                }
            }
            GroundCommand::GcsLinkRegained => self.gcs_lost = false,
        }
    }

    fn decide(&mut self, request: Request, speed: f64) -> Verdict {
        use SupState::*;
        match request {
            Request::Arm => match self.state {
                Standby => {
                    self.state = Armed;
                    Verdict::accepted()
                }
                Armed => Verdict {
                    outcome: Outcome::Accepted,
                    reason: Cow::Borrowed("already armed"),
                },
                Init => Verdict::temporarily_rejected("starting: nodes not fresh yet"),
                Fault => Verdict::denied(format!(
                    "fault {} active: clear it, then arm from STANDBY",
                    self.fault.label()
                )),
                EStop => Verdict::denied("estop latched: reset it first (flight termination 0)"),
            },
            Request::Disarm { force } => {
                if self.state != Armed {
                    return Verdict::accepted();
                }
                if speed.abs() > 0.3 && !force {
                    return Verdict::denied(format!(
                        "moving at {speed:.1} m/s: stop first or force"
                    ));
                }
                self.state = Standby;
                Verdict::accepted()
            }
            Request::EmergencyStop => {
                self.state = EStop;
                self.fault = FaultCode::EstopRequest;
                Verdict::accepted()
            }
            Request::ResetEstop => {
                if self.state != EStop {
                    return Verdict::denied("no e-stop to reset");
                }
                self.state = Standby;
                self.fault = FaultCode::None;
                Verdict::accepted()
            }
            Request::SetParam { name, value, .. } => {
                if name == "SIM_FAULT" {
                    match FaultCode::from_raw(value as u8) {
                        Some(FaultCode::None) => {
                            self.fault = FaultCode::None;
                            if self.state == Fault {
                                self.state = Standby;
                            }
                        }
                        Some(f) => {
                            self.fault = f;
                            if self.state != EStop {
                                self.state = Fault;
                            }
                        }
                        None => return Verdict::denied("not a fault code"),
                    }
                }
                Verdict::accepted()
            }
        }
    }
}

fn params() -> Vec<ParamSpec> {
    use ArmedRule::*;
    vec![
        ParamSpec::new("CTL_K_TILT", 900.0, 0.0, 10_000.0, DisarmedOnly).describe("tilt gain"),
        ParamSpec::new("CTL_K_HEAD", 50.0, 0.0, 1000.0, DisarmedOnly).describe("heading gain"),
        ParamSpec::new("CTL_LAMBDA", 10.0, 0.1, 100.0, DisarmedOnly).describe("sliding slope"),
        ParamSpec::new("CTL_RATE_HZ", 500.0, 50.0, 1000.0, DisarmedOnly)
            .integer()
            .describe("control rate"),
        ParamSpec::new("LIM_TORQUE", 200.0, 0.0, 300.0, Anytime).describe("torque limit, N m"),
        ParamSpec::new("LIM_SPEED", 3.0, 0.0, 5.0, Anytime).describe("speed limit, m/s"),
        ParamSpec::new("LIM_FALL_TILT", 0.6, 0.1, 1.2, DisarmedOnly).describe("fall limit, rad"),
        ParamSpec::new("TMO_IMU_MS", 10.0, 1.0, 100.0, DisarmedOnly).describe("IMU timeout"),
        ParamSpec::new("TMO_WHEEL_MS", 10.0, 1.0, 100.0, DisarmedOnly).describe("wheel timeout"),
        ParamSpec::new("SIM_FAULT", 0.0, 0.0, 15.0, Anytime)
            .integer()
            .describe("fake vehicle: inject this fault code (0 = clear)"),
    ]
}

/// Percentile of sorted values.
fn pct(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

/// Arithmetic that the optimiser cannot remove, for about `us` microseconds.
fn work(us: u64, seed: f64) -> f64 {
    let t0 = Instant::now();
    let mut x = seed;
    while t0.elapsed() < Duration::from_micros(us) {
        for _ in 0..64 {
            x = (x * 1.000_001 + 0.5).sin();
        }
    }
    std::hint::black_box(x)
}

struct LoopReport {
    cycles: u64,
    overruns: u64,
    wake_us: Vec<f64>,
    cycle_us: Vec<f64>,
}

/// The toy vehicle's motion: odometry, heading and speed, stepped each cycle.
#[derive(Default)]
struct Motion {
    x: f64,
    y: f64,
    heading: f64,
    speed: f64,
}

impl Motion {
    /// One cycle of `dt` at time `t`: follows the remote setpoint (or a slow circle) while
    /// armed; returns the snapshot of it (time, load and loop counters left to the caller).
    fn step(&mut self, toy: &mut Toy, t: f64, dt: f64) -> TelemetrySnapshot {
        let armed = toy.state == SupState::Armed;
        let (target_speed, yaw_rate) = match toy.remote {
            Some(RemoteSetpoint {
                speed,
                heading: HeadingSetpoint::Rate(r),
            }) => (speed, r),
            Some(RemoteSetpoint {
                speed,
                heading: HeadingSetpoint::Absolute(h),
            }) => (speed, (h - self.heading).clamp(-0.5, 0.5)),
            None => (if toy.gcs_lost { 0.0 } else { 0.5 }, 0.2),
        };
        toy.speed_ref = if armed { target_speed } else { 0.0 };
        self.speed += (toy.speed_ref - self.speed).clamp(-dt, 0.5 * dt);
        let yaw_rate = if armed { yaw_rate } else { 0.0 };
        self.heading += yaw_rate * dt;
        self.x += self.speed * self.heading.cos() * dt;
        self.y += self.speed * self.heading.sin() * dt;
        let tilt = if armed {
            0.01 * (std::f64::consts::TAU * 0.5 * t).sin()
        } else {
            0.0
        };
        let torque = |offset: f64| {
            if armed {
                10.0 * tilt * 100.0 + offset
            } else {
                0.0
            }
        };
        let healthy = NodeHealth {
            seen: true,
            fresh: true,
            e2e_ok: true,
        };
        TelemetrySnapshot {
            state: toy.state,
            fault: toy.fault,
            arming_checks_ok: toy.state == SupState::Standby,
            tilt,
            tilt_rate: if armed {
                0.01 * std::f64::consts::PI * (std::f64::consts::PI * t).cos()
            } else {
                0.0
            },
            heading: self.heading,
            yaw_rate,
            speed: self.speed,
            odom_x: self.x,
            odom_y: self.y,
            torque_left: torque(-2.0),
            torque_right: torque(2.0),
            accel_pedal: 0.0,
            decel_pedal: 0.0,
            speed_ref: toy.speed_ref,
            heading_ref: self.heading,
            nodes: NodeSet {
                imu: NodeHealth {
                    fresh: toy.fault != FaultCode::ImuTimeout,
                    e2e_ok: toy.fault != FaultCode::ImuE2e,
                    ..healthy
                },
                wheel_left: healthy,
                wheel_right: healthy,
                pedals: healthy,
            },
            controller: ControllerInternals {
                heading_error: 0.0,
                tilt_error: tilt,
                speed_error: toy.speed_ref - self.speed,
                weight_norm_heading: 1.5,
                weight_norm_tilt: 2.5,
            },
            ..TelemetrySnapshot::default()
        }
    }
}

fn control_loop(
    args: &Args,
    mut tap: Option<TelemetryTap>,
    mut commands: Option<mpsc::Receiver<GroundCommand>>,
    stop: Arc<AtomicBool>,
) -> LoopReport {
    let period = Duration::from_secs_f64(1.0 / args.rate);
    let cap = ((args.duration.max(1.0) + 1.0) * args.rate) as usize;
    let mut rep = LoopReport {
        cycles: 0,
        overruns: 0,
        wake_us: Vec::with_capacity(cap.min(1 << 22)),
        cycle_us: Vec::with_capacity(cap.min(1 << 22)),
    };
    let mut toy = Toy {
        state: SupState::Init,
        fault: FaultCode::None,
        speed_ref: 0.0,
        remote: None,
        gcs_lost: false,
        started: false,
    };
    let start = Instant::now();
    let mut next = start + period;
    let mut motion = Motion::default();
    let dt = period.as_secs_f64();
    while !stop.load(Ordering::Relaxed) {
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        }
        let woke = Instant::now();
        let late = woke.saturating_duration_since(next);
        let t = woke.duration_since(start).as_secs_f64();
        // --- one cycle: commands, "controller", snapshot ---
        if let Some(rx) = commands.as_mut() {
            while let Ok(cmd) = rx.try_recv() {
                toy.handle(cmd, motion.speed);
            }
        }
        if !toy.started && t > 0.2 {
            toy.started = true;
            if toy.state == SupState::Init {
                toy.state = SupState::Standby;
            }
        }
        let w = work(args.work_us, t);
        let mut snap = motion.step(&mut toy, t, dt);
        snap.time = woke.duration_since(start);
        snap.controller.heading_error = 0.001 * w.signum();
        snap.loop_stats = LoopStats {
            load: 0.0,
            rate_hz: args.rate,
            cycles: rep.cycles,
            overruns: rep.overruns,
        };
        let done = Instant::now();
        snap.loop_stats.load = (done - woke).as_secs_f64() / dt;
        if let Some(tap) = tap.as_mut() {
            tap.publish(&snap);
        }
        let end = Instant::now();
        // --- timing ---
        rep.cycles += 1;
        if rep.wake_us.len() < rep.wake_us.capacity() {
            rep.wake_us.push(late.as_secs_f64() * 1e6);
            rep.cycle_us.push((end - woke).as_secs_f64() * 1e6);
        }
        next += period;
        if end > next {
            rep.overruns += 1;
            while next < end {
                next += period;
            }
        }
    }
    rep
}

#[tokio::main(flavor = "multi_thread", worker_threads = 1)]
async fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .init();
    let args = Args::parse();
    if let Some(n) = args.encode_bench {
        println!("{}", encode_bench(n.max(1)));
        return Ok(());
    }
    let stop = Arc::new(AtomicBool::new(false));
    let (tap, feed) = telemetry_channel();
    let (cmd_tx, cmd_rx) = ground_channel();
    let (service, links) = if args.no_telemetry {
        (None, Vec::new())
    } else {
        let (s, links) = start_service(&args, feed, cmd_tx).await?;
        (Some(s), links)
    };
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        .context("SIGTERM handler")?;
    println!("{}", serde_json::json!({"event": "ready", "links": links}));
    let loop_args = args.clone();
    let stop2 = stop.clone();
    let telemetry = !args.no_telemetry;
    let handle = std::thread::Builder::new()
        .name("control".into())
        .spawn(move || {
            control_loop(
                &loop_args,
                telemetry.then_some(tap),
                telemetry.then_some(cmd_rx),
                stop2,
            )
        })
        .context("control thread")?;
    let duration = args.duration;
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = term.recv() => {}
        _ = async {
            if duration > 0.0 {
                tokio::time::sleep(Duration::from_secs_f64(duration)).await
            } else {
                std::future::pending::<()>().await
            }
        } => {}
    }
    stop.store(true, Ordering::Relaxed);
    let rep = tokio::task::spawn_blocking(move || handle.join())
        .await
        .context("join")?
        .map_err(|_| anyhow::anyhow!("control thread panicked"))?;
    let stats = match service {
        Some(s) => {
            let st = s.stats();
            s.shutdown().await;
            Some(st)
        }
        None => None,
    };
    print_done(rep, stats.unwrap_or_default(), telemetry);
    Ok(())
}

/// Starts the MAVLink service on the example's parameters; returns it and its links (endpoint,
/// local address) for the ready line.
async fn start_service(
    args: &Args,
    feed: TelemetryFeed,
    cmd_tx: mpsc::Sender<GroundCommand>,
) -> anyhow::Result<(MavlinkService, Vec<serde_json::Value>)> {
    let mut table = ParamTable::new(params()).context("parameter table")?;
    if let Some(p) = &args.params {
        table.load_file(p).context("parameter file")?;
    }
    let mut cfg = MavlinkConfig {
        key_file: args.key_file.clone(),
        tlog: args.tlog.clone(),
        allow_remote_driving: args.allow_remote_driving,
        gcs_timeout_s: args.gcs_timeout,
        ..MavlinkConfig::default()
    };
    if !args.mavlink.is_empty() {
        cfg.endpoints = args.mavlink.clone();
    }
    let s = MavlinkService::start(&cfg, table, feed, cmd_tx)
        .await
        .context("MAVLink service")?;
    for w in s.warnings() {
        eprintln!("warning: {w}");
    }
    let links = s
        .local_addrs()
        .iter()
        .map(|(ep, local)| {
            serde_json::json!({
                "endpoint": ep.to_string(),
                "local": local.map(|a| a.to_string()),
            })
        })
        .collect();
    Ok((s, links))
}

/// The closing line: loop timing and the service's counters.
fn print_done(mut rep: LoopReport, st: MavlinkStats, telemetry: bool) {
    rep.wake_us.sort_by(f64::total_cmp);
    rep.cycle_us.sort_by(f64::total_cmp);
    println!(
        "{}",
        serde_json::json!({
            "event": "done",
            "telemetry": telemetry,
            "cycles": rep.cycles,
            "overruns": rep.overruns,
            "wake_late_us": {"p50": pct(&rep.wake_us, 0.5), "p99": pct(&rep.wake_us, 0.99), "max": pct(&rep.wake_us, 1.0)},
            "cycle_us": {"p50": pct(&rep.cycle_us, 0.5), "p99": pct(&rep.cycle_us, 0.99), "max": pct(&rep.cycle_us, 1.0)},
            "mavlink": {
                "tx_frames": st.core.tx_frames, "rx_frames": st.core.rx_frames,
                "tx_dropped": st.tx_dropped, "tx_errors": st.tx_errors,
                "rx_undecodable": st.core.rx_undecodable,
                "rx_unsigned_refused": st.core.rx_unsigned_refused,
                "rx_bad_signature": st.core.rx_bad_signature,
                "params_set": st.core.params_set, "params_refused": st.core.params_refused,
                "tap_published": st.tap.published, "tap_skipped": st.tap.skipped,
                "tlog_dropped": st.tlog_dropped,
                "tcp_evicted": st.tcp_evicted, "tcp_stalled": st.tcp_stalled,
            },
        })
    );
}
