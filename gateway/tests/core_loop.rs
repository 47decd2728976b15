//! The control-loop core on its own: the absolute-deadline fallback, IMU triggering, and no heap
//! allocation per cycle (counted by a global allocator).
#![allow(clippy::unwrap_used)]
#![allow(unsafe_code)] // the counting allocator below

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::time::Duration;

use wipcar_dbc::CanFrame;
use wipcar_gateway::demo;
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

fn setup() -> (wipcar_gateway::core::ControlCore, Vehicle) {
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
