//! The control-loop core on its own: the absolute-deadline fallback, IMU triggering, and no heap
//! allocation per cycle (counted by a global allocator).
#![allow(clippy::unwrap_used)]
#![allow(unsafe_code)] // the counting allocator below

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::time::Duration;

use wipcar_dbc::CanFrame;
use wipcar_gateway::lab::demo;
use wipcar_sim_ecu::vehicle::Vehicle;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<u64> = const { Cell::new(0) };
}

struct Counting;

// SAFETY: forwards every call to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            COUNT.with(|c| c.set(c.get() + 1));
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new: usize) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            COUNT.with(|c| c.set(c.get() + 1));
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new) }
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

fn ms(v: u64) -> Duration {
    Duration::from_millis(v)
}

fn setup() -> (wipcar_gateway::control_cycle::ControlCore, Vehicle) {
    let scenario = demo::load_scenario(None).unwrap();
    let db = demo::load_dbc(None).unwrap();
    let cfg = demo::demo_config(
        &scenario,
        "inproc",
        wipcar_controller::ControllerKind::NeuralAdaptive,
    );
    let core = demo::build_core(&cfg, &db, demo::demo_core_options(&scenario, &cfg)).unwrap();
    (core, Vehicle::new(&db, &scenario).unwrap())
}

#[test]
fn silent_bus_runs_cycles_on_absolute_deadlines() {
    let (mut core, _) = setup();
    let mut sent = Vec::new();
    core.start(ms(0));
    assert_eq!(
        core.deadline(),
        Some(ms(3)),
        "period + half a period of slack"
    );
    let r = core.cycle(ms(3), None, &mut |f| {
        sent.push(f);
        true
    });
    assert!(!r.triggered);
    assert_eq!(core.deadline(), Some(ms(5)), "then every period");
    // Late by 0.4 ms: the next deadline still counts from the missed one, not from now.
    core.cycle(Duration::from_micros(5400), None, &mut |_| true);
    assert_eq!(core.deadline(), Some(ms(7)));
    assert_eq!(r.decision.state.name(), "init");
    // Disabled wheel commands and a GW_STATE went out even with nothing heard.
    assert_eq!(sent.len(), 3);
}

#[test]
fn imu_frames_trigger_and_no_cycle_allocates() {
    let (mut core, mut vehicle) = setup();
    let mut out = Vec::with_capacity(64);
    let mut cmds: Vec<(CanFrame, Duration)> = Vec::with_capacity(64);
    let mut triggered = 0u64;
    let mut allocations = 0u64;
    core.start(ms(0));
    for step in 1..=2000u64 {
        let t = Duration::from_millis(step);
        out.clear();
        for (f, at) in cmds.drain(..) {
            vehicle.receive(&f, at);
        }
        vehicle.advance_to(t, &mut out).unwrap();
        let mut sink_buf = [None; 4];
        let mut n = 0;
        COUNT.with(|c| c.set(0));
        COUNTING.with(|c| c.set(true));
        for e in &out {
            if core.on_frame(&e.frame, e.at) {
                let mut sink = |f: CanFrame| {
                    if n < sink_buf.len() {
                        sink_buf[n] = Some((f, e.at));
                        n += 1;
                    }
                    true
                };
                let r = core.cycle(e.at, Some(e.at), &mut sink);
                assert!(r.triggered);
                triggered += 1;
            }
        }
        COUNTING.with(|c| c.set(false));
        // Skip the first second: start-up (arming) may allocate the fault log's first entries
        // or lazily initialised tracing state.
        if step > 1000 {
            allocations += COUNT.with(Cell::get);
        }
        cmds.extend(sink_buf.iter().take(n).flatten().copied());
    }
    assert_eq!(
        triggered, 1001,
        "one cycle per IMU_TILT frame (every 2 ms, t = 0 included)"
    );
    assert_eq!(core.state().name(), "armed");
    assert_eq!(allocations, 0, "heap allocations in 500 cycles");
}

#[test]
fn an_imu_silence_is_seen_when_its_timeout_expires_and_the_deadline_chain_keeps_its_phase() {
    // Virtual time: the vehicle and the core stepped to the earlier of the vehicle's next frame
    // and the core's deadline. From 1 s on the IMU is silent (its frames are dropped).
    use wipcar_sim_ecu::scenario::Node;
    let (mut core, mut vehicle) = setup();
    let period = ms(2);
    let timeout = ms(10); // the demo's IMU timeout
    let cut = ms(1000);
    let mut out = Vec::with_capacity(64);
    let mut cmds: Vec<(CanFrame, Duration)> = Vec::with_capacity(64);
    let mut last_imu = Duration::ZERO;
    let mut timer_cycles: Vec<(Duration, &'static str)> = Vec::new();
    core.start(ms(0));
    let mut t = Duration::ZERO;
    while t < ms(1030) {
        t = vehicle.next_due().min(core.deadline().unwrap());
        for (f, at) in cmds.drain(..) {
            vehicle.receive(&f, at);
        }
        out.clear();
        vehicle.advance_to(t, &mut out).unwrap();
        let mut ran = false;
        for e in &out {
            if e.node == Node::Imu && e.at >= cut {
                continue;
            }
            if e.node == Node::Imu {
                last_imu = last_imu.max(e.at);
            }
            if core.on_frame(&e.frame, e.at) {
                core.cycle(e.at, Some(e.at), &mut |f| {
                    cmds.push((f, e.at));
                    true
                });
                ran = true;
            }
        }
        if !ran && core.deadline().is_some_and(|d| d <= t) {
            let r = core.cycle(t, None, &mut |f| {
                cmds.push((f, t));
                true
            });
            timer_cycles.push((t, r.decision.state.name()));
        }
    }
    assert!(last_imu < cut && last_imu >= cut - period, "{last_imu:?}");
    // Before the silence every cycle was an IMU frame's: the timeouts' deadlines lie beyond
    // the periodic fallback, which each IMU frame pushes on.
    assert!(
        timer_cycles.iter().all(|(at, _)| *at > last_imu),
        "{timer_cycles:?}"
    );
    let after: Vec<Duration> = timer_cycles.iter().map(|(at, _)| *at - last_imu).collect();
    let detect = timer_cycles
        .iter()
        .position(|(_, state)| *state == "fault")
        .unwrap_or_else(|| panic!("no fault: {timer_cycles:?}"));
    // The cycle that sees the timeout runs at the timeout itself (+1 us: stale is strictly
    // later than the timeout), not at the next periodic deadline up to a period later.
    assert_eq!(
        after[detect],
        timeout + Duration::from_micros(1),
        "{after:?}"
    );
    // The periodic fallback ran before it, every period from period + slack, and goes on with
    // the same phase after it (the timeout's cycle did not shift the chain).
    let periodic: Vec<Duration> = after
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != detect)
        .map(|(_, d)| *d)
        .take(8)
        .collect();
    let expect: Vec<Duration> = (0..8u32).map(|k| ms(3) + period * k).collect();
    assert_eq!(periodic, expect, "{after:?}");
    assert!(
        timer_cycles[..detect].iter().all(|(_, s)| *s == "armed"),
        "{timer_cycles:?}"
    );
}
