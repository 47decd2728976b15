//! `step` allocates nothing: a counting global allocator around every controller's step.
#![allow(unsafe_code, clippy::unwrap_used)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use wipcar_controller::{
    ComputedTorque, ComputedTorqueConfig, Controller, Measurement, NeuralAdaptive,
    NeuralAdaptiveConfig, Pd, PdConfig, Reference, SpeedLoop, SpeedLoopConfig,
};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    // Only allocations of the measuring thread count (the test harness has threads of its own).
    static ARMED: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

fn count() {
    if ARMED.with(|a| a.get()) {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
    }
}

// SAFETY: forwards to the system allocator unchanged; only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations_during(f: impl FnOnce()) -> usize {
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    ARMED.with(|a| a.set(true));
    f();
    ARMED.with(|a| a.set(false));
    ALLOCATIONS.load(Ordering::SeqCst) - before
}

fn drive(c: &mut dyn Controller, speed: &mut SpeedLoop) {
    for k in 0..2000 {
        let t = k as f64 * 0.002;
        let meas = Measurement {
            heading: 0.2 * t - 0.1 * (3.0 * t).cos(),
            heading_rate: 0.2 + 0.3 * (3.0 * t).sin(),
            tilt: 0.05 * (7.0 * t).sin(),
            tilt_rate: 0.35 * (7.0 * t).cos(),
            speed: 0.5 * t.sin(),
        };
        let reference = Reference {
            heading: 0.2 * t,
            heading_rate: 0.2,
            ..Reference::default()
        };
        let reference = speed.step(1.0, meas.speed, reference, 0.002);
        let out = c.step(&meas, &reference, 0.002);
        assert!(out.left.is_finite() && out.right.is_finite());
        let _ = c.internals();
    }
}

#[test]
fn no_controller_allocates_in_step() {
    let mut na = NeuralAdaptive::new(NeuralAdaptiveConfig::default()).unwrap();
    // The paper preset: feed-forward, nominal inversion, both adaptation gains.
    let mut na_paper = NeuralAdaptive::new(NeuralAdaptiveConfig::paper()).unwrap();
    let mut pd = Pd::new(PdConfig::default()).unwrap();
    let mut ct = ComputedTorque::new(ComputedTorqueConfig::default()).unwrap();
    let mut speed = SpeedLoop::new(SpeedLoopConfig::default()).unwrap();
    let controllers: [&mut dyn Controller; 4] = [&mut na, &mut na_paper, &mut pd, &mut ct];
    for c in controllers {
        let n = allocations_during(|| drive(c, &mut speed));
        assert_eq!(n, 0, "{} allocated {n} times in 2000 steps", c.name());
        let n = allocations_during(|| c.reset());
        assert_eq!(n, 0, "{} allocated in reset", c.name());
    }
    // The counter does count: building a controller allocates its networks.
    let n = allocations_during(|| {
        let c = NeuralAdaptive::new(NeuralAdaptiveConfig::default()).unwrap();
        std::hint::black_box(&c);
    });
    assert!(
        n > 0,
        "the counting allocator must see the networks being built"
    );
}
