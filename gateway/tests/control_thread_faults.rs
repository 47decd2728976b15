//! The live control thread (the vehicle's code path: the monotonic clock, the real tokio
//! runtime, the torque-off gate and the loop watchdog) ends with torque off on the bus however
//! it stops, and sees the faults it must see under hostile input:
//! - a panic injected through its per-cycle hook (the test's hook; release builds have none);
//! - a stall of the loop (the hook blocks): the watchdog thread sends the torque-off frames,
//!   with E2E counters the motors accept, and the loop sends nothing after them;
//! - bus-off injected through the transport (the in-process bus's controller error report):
//!   a fault in the first cycle that starts after it;
//! - a silent IMU during a 10 kHz flood of an accepted id: IMU_TIMEOUT on time, torque off.
#![allow(clippy::unwrap_used)]

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use wipcar_dbc::{CanFrame, Database, E2eCheck, E2eConfig, E2eReceiver, E2eSender, MessageCodec};
use wipcar_drivers::{CanBus, InprocBus, InprocHandle, MonotonicClock, SharedClock};
use wipcar_gateway::config::{GatewayConfig, RealtimeConfig};
use wipcar_gateway::control_cycle::{ControlCore, CycleReport, SendCycleHook};
use wipcar_gateway::control_thread::{
    ControlThreadCounters, ControlThreadEnd, ControlThreadOptions, spawn_control_thread,
};
use wipcar_gateway::lab::{demo, live_demo};
use wipcar_gateway::supervisor::{FaultCause, FaultCode, SupState};
use wipcar_sim_ecu::scenario::Scenario;

/// What one cycle reported.
#[derive(Debug, Clone, Copy)]
struct Seen {
    now: Duration,
    state: SupState,
    bus_off: bool,
    motors_enabled: bool,
}

struct Rig {
    db: Database,
    cfg: GatewayConfig,
    clock: SharedClock,
    bus: InprocBus,
    /// Everything on the bus, in order (a handle that receives every frame).
    watch: InprocHandle,
    /// The loop watchdog's limit (the configuration's unless a test sets it).
    watchdog: Duration,
}

impl Rig {
    fn new(scenario: &Scenario) -> Rig {
        let db = demo::load_dbc(None).unwrap();
        let cfg = demo::demo_config(
            scenario,
            "inproc",
            wipcar_controller::ControllerKind::NeuralAdaptive,
        );
        let clock = MonotonicClock::shared();
        // Queues big enough for every frame of a run, the flood's too (the watching handle
        // reads them only at the end).
        let bus = InprocBus::with_capacity(clock.clone(), 1 << 20);
        let watch = bus.handle();
        let watchdog = Duration::from_secs_f64(cfg.control.watchdog_ms / 1e3);
        Rig {
            db,
            cfg,
            clock,
            bus,
            watch,
            watchdog,
        }
    }

    fn core(&self, scenario: &Scenario) -> ControlCore {
        live_demo::live_core(scenario, &self.db, &self.cfg).unwrap()
    }

    /// Starts the control thread on a handle of its own; `hook` runs after every cycle, with
    /// the cycle's index. The loop watchdog has the configuration's limit (`watchdog`).
    fn start(
        &self,
        core: ControlCore,
        stop: Arc<AtomicBool>,
        seen: Arc<Mutex<Vec<Seen>>>,
        hook: impl FnMut(u64) + Send + 'static,
    ) -> JoinHandle<ControlThreadEnd> {
        let handle = self.bus.handle();
        wipcar_gateway::control_thread::set_filters(&handle, &core).unwrap();
        self.start_on(core, Arc::new(handle), stop, seen, hook)
    }

    /// [`Rig::start`] on `handle`.
    fn start_on(
        &self,
        core: ControlCore,
        handle: Arc<InprocHandle>,
        stop: Arc<AtomicBool>,
        seen: Arc<Mutex<Vec<Seen>>>,
        mut hook: impl FnMut(u64) + Send + 'static,
    ) -> JoinHandle<ControlThreadEnd> {
        let (_out, ext) = wipcar_gateway::inbox::inbox(4);
        let n = AtomicU64::new(0);
        let on_cycle: Box<SendCycleHook> = Box::new(move |_: &mut ControlCore, r: &CycleReport| {
            seen.lock().unwrap().push(Seen {
                now: r.now,
                state: r.decision.state,
                bus_off: r.inputs.health.bus_off,
                motors_enabled: r.decision.motors_enabled,
            });
            hook(n.fetch_add(1, Ordering::Relaxed));
        });
        spawn_control_thread(
            core,
            handle,
            self.clock.clone(),
            ext,
            ControlThreadOptions {
                duration: Some(Duration::from_secs(20)),
                stop,
                realtime: RealtimeConfig::default(),
                watchdog: self.watchdog,
            },
            Arc::new(ControlThreadCounters::default()),
            on_cycle,
        )
        .unwrap()
    }

    /// Every frame the gateway sent (GW_STATE and the wheel commands), with their bus time.
    fn gateway_frames(&self) -> Vec<(Duration, CanFrame)> {
        let ids = [
            self.msg("WHEEL_L_CMD").id(),
            self.msg("WHEEL_R_CMD").id(),
            self.msg("GW_STATE").id(),
        ];
        let mut out = Vec::new();
        while let Ok(Some(rx)) = self.watch.try_recv() {
            if ids.contains(&rx.frame.id()) {
                out.push((rx.timestamp, rx.frame));
            }
        }
        out
    }

    fn msg(&self, name: &str) -> &MessageCodec {
        self.db.message(name).unwrap()
    }

    fn signal(&self, f: &CanFrame, name: &str) -> f64 {
        let m = self
            .db
            .messages()
            .iter()
            .find(|m| m.id() == f.id())
            .unwrap();
        m.decode_signal(f, m.signal_index(name).unwrap()).unwrap()
    }

    /// Checks the last three frames are the torque-off frames with GW_STATE `state`/`fault`,
    /// and that every frame of each message passes a receiver's E2E check in sequence (what
    /// the motors run): the torque-off frames continue the loop's counters.
    fn assert_ends_with_torque_off(
        &self,
        frames: &[(Duration, CanFrame)],
        state: SupState,
        fault: FaultCode,
    ) {
        let n = frames.len();
        assert!(n > 3, "{n} frames: the loop's own before the torque-off");
        let ids: Vec<_> = frames[n - 3..].iter().map(|(_, f)| f.id()).collect();
        let (l, r, g) = (
            self.msg("WHEEL_L_CMD"),
            self.msg("WHEEL_R_CMD"),
            self.msg("GW_STATE"),
        );
        assert_eq!(
            ids,
            [l.id(), r.id(), g.id()],
            "the torque-off frames come last"
        );
        for (_, f) in &frames[n - 3..n - 1] {
            assert_eq!(
                (self.signal(f, "TORQUE_REQ"), self.signal(f, "MODE")),
                (0.0, 0.0),
                "zero torque, DISABLED"
            );
        }
        let gw = &frames[n - 1].1;
        assert_eq!(self.signal(gw, "SUP_STATE"), f64::from(state.raw()));
        assert_eq!(self.signal(gw, "FAULT_CODE"), f64::from(fault.raw()));
        for m in [l, r, g] {
            let mut rx = E2eReceiver::new(m, E2eConfig::default()).unwrap();
            for (t, f) in frames.iter().filter(|(_, f)| f.id() == m.id()) {
                let c = rx.check(f, *t);
                assert_eq!(c, E2eCheck::Ok, "{}: E2E sequence at {t:?}", m.name());
            }
        }
    }
}

fn paper_scenario() -> Scenario {
    demo::load_scenario(None).unwrap()
}

#[test]
fn a_panic_in_the_loop_puts_torque_off_on_the_bus() {
    let s = paper_scenario();
    let mut rig = Rig::new(&s);
    // The panic's path alone: a watchdog limit no host delay reaches in this 40 ms run (a
    // loaded host delaying the loop 20 ms would otherwise end it by the watchdog first).
    rig.watchdog = Duration::from_secs(10);
    let seen = Arc::new(Mutex::new(Vec::new()));
    // The bus stays silent: the loop runs its fallback cycles; the 20th's hook (after the
    // cycle's frames are out) panics.
    let began = Arc::new(Mutex::new(None));
    let (began_c, clock) = (began.clone(), rig.clock.clone());
    let thread = rig.start(
        rig.core(&s),
        Arc::new(AtomicBool::new(false)),
        seen.clone(),
        move |n| {
            if n == 19 {
                *began_c.lock().unwrap() = Some(clock.now());
                panic!("injected panic in the control loop");
            }
        },
    );
    assert!(thread.join().is_err(), "the panic reaches the join");
    assert_eq!(seen.lock().unwrap().len(), 20);
    let frames = rig.gateway_frames();
    rig.assert_ends_with_torque_off(&frames, SupState::Fault, FaultCode::Internal);
    // After the panic, only torque-off frames: the panic hook's (before it prints), the
    // watchdog's when printing the backtrace outlasts its limit, then the end of the thread's.
    let panicked_at = began.lock().unwrap().unwrap();
    let after: Vec<_> = frames.iter().filter(|(t, _)| *t > panicked_at).collect();
    let gw = rig.msg("GW_STATE").id();
    assert!(after.len() >= 6 && after.len() % 3 == 0, "{after:?}");
    for (_, f) in &after {
        if f.id() == gw {
            assert_eq!(
                rig.signal(f, "FAULT_CODE"),
                f64::from(FaultCode::Internal.raw())
            );
        } else {
            assert_eq!(rig.signal(f, "MODE"), 0.0, "DISABLED");
        }
    }
    println!(
        "panic: torque off {:.3} ms after the panic",
        (after[0].0 - panicked_at).as_secs_f64() * 1e3
    );
}

#[test]
fn a_stalled_loop_gets_torque_off_from_the_watchdog() {
    let s = paper_scenario();
    let rig = Rig::new(&s);
    let seen = Arc::new(Mutex::new(Vec::new()));
    let stop = Arc::new(AtomicBool::new(false));
    let limit = Duration::from_secs_f64(rig.cfg.control.watchdog_ms / 1e3);
    // The 5th cycle's hook (after that cycle's frames are out) blocks for 20 watchdog limits:
    // a loop stuck in a call.
    let began = Arc::new(Mutex::new(None));
    let (began_c, clock) = (began.clone(), rig.clock.clone());
    let thread = rig.start(rig.core(&s), stop.clone(), seen.clone(), move |n| {
        if n == 4 {
            *began_c.lock().unwrap() = Some(clock.now());
            std::thread::sleep(limit * 20);
        }
    });
    let end = thread.join().unwrap();
    assert!(end.watchdog_tripped, "the watchdog fired");
    assert!(stop.load(Ordering::Relaxed), "and stopped the run");
    let seen = seen.lock().unwrap();
    assert_eq!(seen.len(), 5, "no cycle after the stall: the run ends");
    let frames = rig.gateway_frames();
    let stalled_at = began.lock().unwrap().unwrap();
    // The watchdog's frames: the first after the stalled cycle's, FAULT/INTERNAL.
    let after: Vec<_> = frames.iter().filter(|(t, _)| *t > stalled_at).collect();
    assert!(after.len() >= 3, "{after:?}");
    // The watchdog counts from the last cycle that completed (the 4th, which began before
    // it completed): no trip before `limit` after that.
    let first = after[0].0;
    let waited = first - seen[3].now;
    println!(
        "watchdog: torque off {:.1} ms after the last completed cycle began (limit {:.0} ms)",
        waited.as_secs_f64() * 1e3,
        limit.as_secs_f64() * 1e3
    );
    assert!(
        waited >= limit,
        "the watchdog fired after {waited:?}, before its limit"
    );
    for (_, f) in &after[..2] {
        assert_eq!(rig.signal(f, "MODE"), 0.0, "DISABLED");
    }
    assert_eq!(
        rig.signal(&after[2].1, "FAULT_CODE"),
        f64::from(FaultCode::Internal.raw())
    );
    // The loop, when it woke, sent no torque: only torque-off frames after the stall (the
    // end of the loop repeats them, with the next counters).
    for (_, f) in &after {
        if f.id() != rig.msg("GW_STATE").id() {
            assert_eq!(rig.signal(f, "MODE"), 0.0, "no torque after the watchdog");
        }
    }
    rig.assert_ends_with_torque_off(&frames, SupState::Fault, FaultCode::Internal);
}

/// The control thread on a virtual clock the test moves, with the nodes the test plays.
struct VirtualRig {
    rig: Rig,
    vclock: wipcar_drivers::VirtualClock,
    nodes: Nodes,
    seen: Arc<Mutex<Vec<Seen>>>,
    stop: Arc<AtomicBool>,
    /// The gateway's handle (its `pending` says whether it took every frame).
    gw: Arc<InprocHandle>,
    thread: JoinHandle<ControlThreadEnd>,
}

impl VirtualRig {
    fn start() -> VirtualRig {
        Self::start_after(|_, _| {})
    }

    /// [`VirtualRig::start`], with `before` run on the nodes and the clock once the gateway's
    /// handle is on the bus and before its control thread starts.
    fn start_after(before: impl FnOnce(&mut Nodes, &wipcar_drivers::VirtualClock)) -> VirtualRig {
        let s = paper_scenario();
        let mut rig = Rig::new(&s);
        let vclock = wipcar_drivers::VirtualClock::new();
        rig.clock = vclock.shared();
        rig.bus = InprocBus::with_capacity(rig.clock.clone(), 1 << 20);
        rig.watch = rig.bus.handle();
        let mut nodes = Nodes::new(&rig, vclock.clone());
        let seen = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let core = rig.core(&s);
        let gw = rig.bus.handle();
        wipcar_gateway::control_thread::set_filters(&gw, &core).unwrap();
        let gw = Arc::new(gw);
        before(&mut nodes, &vclock);
        let thread = rig.start_on(core, gw.clone(), stop.clone(), seen.clone(), |_| {});
        VirtualRig {
            rig,
            vclock,
            nodes,
            seen,
            stop,
            gw,
            thread,
        }
    }
}

#[test]
fn bus_off_reported_by_the_transport_is_a_fault_in_the_next_cycle() {
    // The car armed on the virtual clock (the nodes played every 2 ms); at 0.5 s the CAN
    // controller reports bus-off through the transport; the nodes go on talking.
    let VirtualRig {
        rig,
        vclock,
        mut nodes,
        seen,
        stop,
        gw,
        thread,
    } = VirtualRig::start();
    let inject_at = Duration::from_millis(500) + Duration::from_micros(700);
    let mut t = Duration::ZERO;
    while t < Duration::from_millis(600) {
        t += Duration::from_millis(2);
        if t > inject_at && t - Duration::from_millis(2) <= inject_at {
            vclock.set(inject_at).unwrap();
            rig.bus
                .report_error(wipcar_drivers::state::err::BUSOFF, &[0; 8]);
        }
        for i in [1, 2, 3, 4, 0] {
            if i != 4 || t.as_millis().is_multiple_of(20) {
                let cycles = seen.lock().unwrap().len();
                nodes.send(i, t);
                while gw.pending() > 0 {
                    std::thread::yield_now();
                }
                // IMU_TILT triggers a cycle: the clock moves on only once it has run.
                while i == 0 && seen.lock().unwrap().len() == cycles {
                    std::thread::yield_now();
                }
            }
        }
    }
    stop.store(true, Ordering::Relaxed);
    let end = thread.join().unwrap();
    let seen = seen.lock().unwrap();
    let before: Vec<_> = seen.iter().filter(|c| c.now < inject_at).collect();
    assert_eq!(
        before.last().unwrap().state,
        SupState::Armed,
        "armed before"
    );
    assert!(before.iter().all(|c| !c.bus_off));
    let next = seen.iter().find(|c| c.now > inject_at).unwrap();
    assert!(
        next.bus_off,
        "the first cycle after the report sees bus-off"
    );
    assert_eq!(next.state, SupState::Fault);
    assert!(
        next.now - inject_at <= Duration::from_millis(2),
        "within one period: {:?}",
        next.now - inject_at
    );
    assert!(
        seen.iter()
            .filter(|c| c.now > inject_at)
            .all(|c| c.bus_off && !c.motors_enabled),
        "every later cycle: bus-off, motors off"
    );
    let fault = end.core.faults()[0];
    assert_eq!(
        (fault.cause, fault.from, fault.t),
        (FaultCause::BusOff, SupState::Armed, next.now),
        "the first fault, recorded in that cycle, from Armed"
    );
    // On the bus, in that cycle: both wheels DISABLED, GW_STATE(FAULT, BUS_OFF).
    let frames = rig.gateway_frames();
    let of_cycle: Vec<_> = frames.iter().filter(|(t, _)| *t == next.now).collect();
    assert_eq!(of_cycle.len(), 3, "{of_cycle:?}");
    for (_, f) in &of_cycle[..2] {
        assert_eq!(rig.signal(f, "MODE"), 0.0);
    }
    assert_eq!(
        rig.signal(&of_cycle[2].1, "FAULT_CODE"),
        f64::from(FaultCode::BusOff.raw())
    );
}

/// The vehicle's nodes played by the test, frame by frame, on a virtual clock: every frame E2E
/// protected in sequence, values at rest (IMU OK, level; motors ENABLED; pedals OK, released).
struct Nodes {
    clock: wipcar_drivers::VirtualClock,
    tx: InprocHandle,
    msgs: Vec<(MessageCodec, E2eSender, Vec<f64>)>,
}

impl Nodes {
    fn new(rig: &Rig, clock: wipcar_drivers::VirtualClock) -> Nodes {
        let msgs = [
            "IMU_TILT",
            "IMU_YAW",
            "WHEEL_L_STATUS",
            "WHEEL_R_STATUS",
            "PEDALS",
        ]
        .iter()
        .map(|n| {
            let m = rig.msg(n).clone();
            let mut v = m.initial_values();
            if let Ok(i) = m.signal_index("MOTOR_STATE") {
                v[i] = 2.0; // ENABLED
            }
            let e2e = E2eSender::new(&m).unwrap();
            (m, e2e, v)
        })
        .collect();
        Nodes {
            clock,
            tx: rig.bus.handle(),
            msgs,
        }
    }

    /// Sends message `i` (the order of [`Nodes::new`]) at virtual time `t`.
    fn send(&mut self, i: usize, t: Duration) -> CanFrame {
        self.clock.set(t).unwrap();
        let f = self.frame(i, t);
        self.tx.try_send(f).unwrap();
        f
    }

    /// Message `i`'s next frame, for time `t`.
    fn frame(&mut self, i: usize, t: Duration) -> CanFrame {
        let (m, e2e, v) = &mut self.msgs[i];
        // A real IMU's values are never bit-identical frame after frame (that is a stuck IMU):
        // a few 1e-4 rad of sensor noise.
        let wiggle = ((t.as_millis() % 7) as f64 - 3.0) * 1e-4;
        for name in ["TILT", "YAW_RATE"] {
            if let Ok(k) = m.signal_index(name) {
                v[k] = wiggle;
            }
        }
        let mut f = m.encode(v).unwrap();
        e2e.protect(&mut f).unwrap();
        f
    }
}

#[test]
fn a_silent_imu_during_a_flood_faults_on_time() {
    // On a virtual clock the test sets: the nodes at their cycle times (IMU, wheels every 2 ms,
    // pedals every 20 ms), the car armed; from 1.0 s a 10 kHz flood of an accepted id (copies of
    // the last PEDALS frame: a repeated counter is stale data, not an error); from 1.5 s the IMU
    // silent. The test waits for the control thread to take each frame before it moves the
    // clock on, so the loop sees every instant at most one flood step (0.1 ms) late, however
    // slow the host: the result is exact, not a wall-clock race.
    let VirtualRig {
        rig,
        vclock,
        mut nodes,
        seen,
        stop,
        gw,
        thread,
    } = VirtualRig::start();
    let (step, flood_step) = (Duration::from_millis(2), Duration::from_micros(100));
    let (flood_from, silent_from, end) = (
        Duration::from_millis(1000),
        Duration::from_millis(1500),
        Duration::from_millis(2500),
    );
    let (flood_frames, last_imu) =
        play_flood(&mut nodes, &vclock, &gw, [flood_from, silent_from, end]);
    stop.store(true, Ordering::Relaxed);
    let end_state = thread.join().unwrap();
    let fault = end_state
        .core
        .faults()
        .iter()
        .find(|f| f.cause == FaultCause::ImuTimeout)
        .copied()
        .unwrap_or_else(|| panic!("no IMU timeout: faults {:?}", end_state.core.faults()));
    assert_eq!(
        fault.from,
        SupState::Armed,
        "armed when the IMU went silent"
    );
    // The first fault that turned torque off (copies of a PEDALS frame make the pedal data
    // stale: a pedal loss, speed to zero, before it).
    let first_off = end_state
        .core
        .faults()
        .iter()
        .find(|f| f.action == wipcar_gateway::supervisor::FaultAction::TorqueOff);
    assert_eq!(first_off, Some(&fault), "the first torque-off fault");
    let timeout = Duration::from_secs_f64(rig.cfg.timeouts.imu_ms / 1e3);
    let period = Duration::from_secs_f64(1.0 / rig.cfg.control.rate_hz);
    let due = last_imu + timeout;
    let late = fault.t.saturating_sub(due);
    let seen = seen.lock().unwrap();
    let cycles = seen
        .iter()
        .filter(|c| c.now > fault.t && c.now <= fault.t + Duration::from_millis(500))
        .count();
    println!(
        "flood of {flood_frames} frames: IMU timeout detected {:.3} ms after it was due; \
         {cycles} cycles in the 0.5 s after it",
        late.as_secs_f64() * 1e3
    );
    assert!(
        fault.t > due,
        "not before the timeout: {fault:?}, due {due:?}"
    );
    let flood_s = (end + step - flood_from).as_secs_f64();
    assert_eq!(flood_frames, (flood_s * 1e4).round() as u64, "10 kHz");
    assert!(
        late <= 3 * flood_step,
        "detected {late:?} after the timeout was due (one flood step is {flood_step:?})"
    );
    // Only the fallback deadline makes cycles while the IMU is silent: under the flood, one per
    // period (a starved deadline made none).
    let periods = (0.5 / period.as_secs_f64()) as usize;
    assert!(
        cycles.abs_diff(periods) <= 2,
        "{cycles} deadline cycles in 0.5 s under the flood, {periods} periods"
    );
    // Torque off in the detecting cycle: its wheel command says DISABLED, the cycle before's
    // ENABLED. Each cycle sends one WHEEL_L_CMD (and the shutdown one more), so the k-th
    // command frame on the bus is the k-th cycle's: exact, whatever the host's timing. (A frame's
    // bus timestamp is not: the test moves the virtual clock once a frame is taken, which may be
    // while the loop is still inside that cycle.)
    let frames: Vec<_> = std::iter::from_fn(|| rig.watch.try_recv().unwrap()).collect();
    let cmd = rig.msg("WHEEL_L_CMD").id();
    let cmds: Vec<_> = frames.iter().filter(|rx| rx.frame.id() == cmd).collect();
    assert_eq!(
        cmds.len(),
        seen.len() + 1,
        "one command per cycle, and the shutdown's"
    );
    let k = seen
        .iter()
        .position(|c| c.now == fault.t)
        .expect("the detecting cycle");
    assert_eq!(
        rig.signal(&cmds[k].frame, "MODE"),
        0.0,
        "disabled when detected"
    );
    assert_eq!(
        rig.signal(&cmds[k - 1].frame, "MODE"),
        1.0,
        "enabled the cycle before"
    );
}

#[test]
fn a_lost_ground_link_reaches_the_loop_even_when_the_request_queue_is_full() {
    // The core alone, fed the nodes' frames directly every 2 ms until it armed (auto-arm).
    let s = paper_scenario();
    let rig = Rig::new(&s);
    let mut nodes = Nodes::new(&rig, wipcar_drivers::VirtualClock::new());
    let mut core = rig.core(&s);
    let mut sink = |_: CanFrame| true;
    let mut t = Duration::ZERO;
    core.start(t);
    while core.state() != SupState::Armed {
        t += Duration::from_millis(2);
        assert!(
            t < Duration::from_secs(1),
            "never armed: {:?}",
            core.faults()
        );
        for i in [1, 2, 3, 4, 0] {
            let f = nodes.frame(i, t);
            if core.on_frame(&f, t) {
                core.cycle(t, Some(t), &mut sink);
            }
        }
    }
    let (out, mut inbox) = wipcar_gateway::inbox::inbox(1);
    let ask = || {
        wipcar_gateway::control_thread::ControlEvent::Request(
            wipcar_gateway::supervisor::Request::Arm,
            None,
        )
    };
    assert!(out.request(ask()), "the first request is queued");
    assert!(!out.request(ask()), "a full queue refuses, and says so");
    // The link lost (action: disarm), then many setpoint changes: the loss is not lost.
    out.set_link_lost(true, true);
    for _ in 0..100 {
        out.set_remote(None);
    }
    inbox.drain(&mut core, t);
    assert_eq!(
        core.state(),
        SupState::Standby,
        "the link-loss disarm (forced) applied"
    );
    t += Duration::from_millis(2);
    let r = core.cycle(t, None, &mut sink);
    assert!(
        r.inputs.health.gcs_link_lost,
        "the loss is in the loop's health"
    );
    out.set_link_lost(false, false);
    inbox.drain(&mut core, t);
    t += Duration::from_millis(2);
    assert!(!core.cycle(t, None, &mut sink).inputs.health.gcs_link_lost);
}

/// A controller that gives zero torque until `fail` is set, then forces that are not numbers
/// (a law whose weights went NaN).
struct FailingLaw {
    fail: Arc<AtomicBool>,
}

impl wipcar_controller::Controller for FailingLaw {
    fn step(
        &mut self,
        _: &wipcar_controller::Measurement,
        _: &wipcar_controller::Reference,
        _: f64,
    ) -> wipcar_controller::WheelTorques {
        // What the Regulator's clamp gives for a NaN request: zero torque.
        wipcar_controller::WheelTorques::default()
    }
    fn reset(&mut self) {}
    fn internals(&self) -> wipcar_controller::Internals {
        let bad = if self.fail.load(Ordering::Relaxed) {
            f64::NAN
        } else {
            0.0
        };
        wipcar_controller::Internals {
            tau_heading: bad,
            tau_forward: bad,
            ..Default::default()
        }
    }
    fn name(&self) -> &'static str {
        "failing"
    }
}

#[test]
fn a_controller_whose_forces_are_not_numbers_is_an_internal_fault_in_that_cycle() {
    let s = paper_scenario();
    let rig = Rig::new(&s);
    let fail = Arc::new(AtomicBool::new(false));
    let mut opts = demo::demo_core_options(&s, &rig.cfg);
    opts.ref_time_from_arming = true;
    let mut core = ControlCore::new(
        &rig.cfg,
        &rig.db,
        Box::new(FailingLaw { fail: fail.clone() }),
        opts,
    )
    .unwrap();
    let mut nodes = Nodes::new(&rig, wipcar_drivers::VirtualClock::new());
    let mut sent = Vec::new();
    let mut t = Duration::ZERO;
    core.start(t);
    let mut step = |core: &mut ControlCore, t: Duration, sent: &mut Vec<CanFrame>| {
        let mut report = None;
        for i in [1, 2, 3, 4, 0] {
            let f = nodes.frame(i, t);
            if core.on_frame(&f, t) {
                report = Some(core.cycle(t, Some(t), &mut |f| {
                    sent.push(f);
                    true
                }));
            }
        }
        report.unwrap()
    };
    while core.state() != SupState::Armed {
        t += Duration::from_millis(2);
        assert!(
            t < Duration::from_secs(1),
            "never armed: {:?}",
            core.faults()
        );
        step(&mut core, t, &mut sent);
    }
    t += Duration::from_millis(2);
    assert!(step(&mut core, t, &mut sent).decision.motors_enabled);
    fail.store(true, Ordering::Relaxed);
    t += Duration::from_millis(2);
    sent.clear();
    let r = step(&mut core, t, &mut sent);
    assert_eq!(
        r.decision.state,
        SupState::Fault,
        "in the cycle of the failure"
    );
    assert!(!r.decision.motors_enabled);
    let rec = r.decision.new_fault.unwrap();
    assert_eq!(
        (rec.cause, rec.from),
        (FaultCause::Internal, SupState::Armed)
    );
    assert_eq!(core.fault_code(), FaultCode::Internal);
    // That cycle's frames: both wheels DISABLED, GW_STATE(FAULT, INTERNAL).
    assert_eq!(sent.len(), 3, "{sent:?}");
    for f in &sent[..2] {
        assert_eq!(rig.signal(f, "MODE"), 0.0);
    }
    assert_eq!(
        rig.signal(&sent[2], "FAULT_CODE"),
        f64::from(FaultCode::Internal.raw())
    );
}

#[test]
fn a_pedal_node_that_comes_back_with_the_arm_switch_on_does_not_arm() {
    let s = paper_scenario();
    let mut rig = Rig::new(&s);
    rig.cfg.arming.auto_arm = false;
    let mut core = rig.core(&s);
    let mut nodes = Nodes::new(&rig, wipcar_drivers::VirtualClock::new());
    let arm_idx = rig.msg("PEDALS").signal_index("SW_ARM").unwrap();
    let mut sink = |_: CanFrame| true;
    let mut t = Duration::ZERO;
    core.start(t);
    // `pedals`: whether the pedal node talks this step.
    let mut run = |core: &mut ControlCore, nodes: &mut Nodes, ms: u64, pedals: bool| {
        let mut last = None;
        for _ in 0..ms / 2 {
            t += Duration::from_millis(2);
            for i in [1, 2, 3, 4, 0] {
                if i == 4 && !(pedals && t.as_millis().is_multiple_of(20)) {
                    continue;
                }
                let f = nodes.frame(i, t);
                if core.on_frame(&f, t) {
                    last = Some(core.cycle(t, Some(t), &mut sink));
                }
            }
        }
        last.unwrap().decision.state
    };
    assert_eq!(run(&mut core, &mut nodes, 300, true), SupState::Standby);
    // The pedal node goes away for 0.5 s and comes back with the arm switch on.
    assert_eq!(run(&mut core, &mut nodes, 500, false), SupState::Standby);
    nodes.msgs[4].2[arm_idx] = 1.0;
    assert_eq!(
        run(&mut core, &mut nodes, 300, true),
        SupState::Standby,
        "a switch held while the node was away is no rising edge"
    );
    // Off, then on again, from the node that talks: that arms.
    nodes.msgs[4].2[arm_idx] = 0.0;
    run(&mut core, &mut nodes, 100, true);
    nodes.msgs[4].2[arm_idx] = 1.0;
    assert_eq!(run(&mut core, &mut nodes, 100, true), SupState::Armed);
}

/// Plays the nodes every 2 ms up to `end`, the IMU silent from `silent_from`, the 10 kHz flood
/// from `flood_from`, each frame taken by the gateway (`gw`) before the clock moves on.
/// Returns the flood's frame count and the last IMU_TILT's time.
fn play_flood(
    nodes: &mut Nodes,
    vclock: &wipcar_drivers::VirtualClock,
    gw: &InprocHandle,
    [flood_from, silent_from, end]: [Duration; 3],
) -> (u64, Duration) {
    let (step, flood_step) = (Duration::from_millis(2), Duration::from_micros(100));
    let wait_taken = || {
        while gw.pending() > 0 {
            std::thread::yield_now();
        }
    };
    let mut flood_frames = 0u64;
    let mut last_pedals = None;
    let mut last_imu = Duration::ZERO;
    let mut t = step;
    while t <= end {
        // IMU_YAW while the IMU speaks, the wheels always.
        for i in [1, 2, 3] {
            if i > 1 || t < silent_from {
                nodes.send(i, t);
                wait_taken();
            }
        }
        if t.as_millis().is_multiple_of(20) {
            last_pedals = Some(nodes.send(4, t));
            wait_taken();
        }
        if t < silent_from {
            nodes.send(0, t); // IMU_TILT last: the trigger
            last_imu = t;
            wait_taken();
        }
        // The flood fills the step, one frame per 0.1 ms.
        let mut ft = t;
        while t >= flood_from && ft < t + step {
            vclock.set(ft).unwrap();
            nodes.tx.try_send(last_pedals.unwrap()).unwrap();
            flood_frames += 1;
            wait_taken();
            ft += flood_step;
        }
        t += step;
    }
    (flood_frames, last_imu)
}

/// Frames queued before the loop starts (the bus open while the service starts its other
/// threads) are read as the nodes' latest values, not run one cycle each: no cycle is stamped
/// before the start, the first is the first IMU frame after it, and none overran (a cycle per
/// stale IMU frame ran them back to back, each "late" by the set-up's time).
#[test]
fn frames_queued_before_the_loop_starts_are_inputs_not_a_backlog_of_cycles() {
    // 20 ms of every node's frames (ten IMU_TILT) before the loop starts at 21 ms.
    let start = Duration::from_millis(21);
    let VirtualRig {
        mut nodes,
        seen,
        stop,
        gw,
        thread,
        ..
    } = VirtualRig::start_after(|nodes, vclock| {
        let mut t = Duration::ZERO;
        for _ in 0..10 {
            t += Duration::from_millis(2);
            for i in [1, 2, 3, 4, 0] {
                nodes.send(i, t);
            }
        }
        vclock.set(start).unwrap();
    });
    while gw.pending() > 0 {
        std::thread::yield_now();
    }
    let first = Duration::from_millis(22);
    for i in [1, 2, 3, 4, 0] {
        nodes.send(i, first);
    }
    while seen.lock().unwrap().is_empty() {
        std::thread::yield_now();
    }
    stop.store(true, Ordering::Relaxed);
    let end = thread.join().unwrap();
    let seen = seen.lock().unwrap();
    assert_eq!(seen.len(), 1, "one cycle, the fresh IMU frame's: {seen:?}");
    assert_eq!(seen[0].now, first);
    assert_eq!(end.core.timing().overruns(), 0);
    assert_eq!(
        end.core.input_counters().frames_rx,
        55,
        "the 50 frames from before the start are inputs, with the 5 after"
    );
}
