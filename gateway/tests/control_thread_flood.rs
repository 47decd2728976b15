//! The live control thread keeps its fallback deadline whatever arrives on the bus: with the IMU
//! silent and a flood of an accepted id that starts no cycle (PEDALS, sent as fast as one thread
//! can), the deadline cycles keep coming, so a lost IMU is still seen (the control thread on the
//! real runtime, the in-process bus, the monotonic clock).
#![allow(clippy::unwrap_used)]

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, mpsc};
use std::time::{Duration, Instant};

use wipcar_dbc::{CanFrame, Database};
use wipcar_drivers::{CanBus, InprocBus, MonotonicClock};
use wipcar_gateway::config::RealtimeConfig;
use wipcar_gateway::control_thread::{
    ControlThreadCounters, ControlThreadOptions, spawn_control_thread,
};
use wipcar_gateway::lab::demo;

#[test]
fn a_flood_of_frames_does_not_starve_the_fallback_cycle() {
    let scenario = demo::load_scenario(None).unwrap();
    let db: Database = demo::load_dbc(None).unwrap();
    let cfg = demo::demo_config(
        &scenario,
        "inproc",
        wipcar_controller::ControllerKind::NeuralAdaptive,
    );
    let core = demo::build_core(&cfg, &db, demo::demo_core_options(&scenario, &cfg)).unwrap();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    let clock = MonotonicClock::shared();
    let bus = InprocBus::new(clock.clone());
    let (_ext_tx, ext) = mpsc::sync_channel(4);
    let cycles = Arc::new(AtomicU64::new(0));
    let counted = cycles.clone();
    let on_cycle = Box::new(move |_: &mut _, _: &_| {
        counted.fetch_add(1, Ordering::Relaxed);
    });
    let stop = Arc::new(AtomicBool::new(false));
    let thread = spawn_control_thread(
        core,
        Arc::new(bus.handle()),
        clock,
        ext,
        ControlThreadOptions {
            duration: None,
            stop: stop.clone(),
            realtime: RealtimeConfig::default(),
            handle: rt.handle().clone(),
        },
        Arc::new(ControlThreadCounters::default()),
        on_cycle,
    )
    .unwrap();
    // The flood: PEDALS frames (an id the gateway accepts; they start no cycle) back to back.
    let pedals = CanFrame::new(db.message("PEDALS").unwrap().id(), &[0; 8]).unwrap();
    let flooder = bus.handle();
    std::thread::sleep(Duration::from_millis(50));
    let before = cycles.load(Ordering::Relaxed);
    let t0 = Instant::now();
    let mut sent = 0u64;
    while t0.elapsed() < Duration::from_millis(500) {
        for _ in 0..64 {
            let _ = flooder.try_send(pedals);
            sent += 1;
        }
    }
    let during = cycles.load(Ordering::Relaxed) - before;
    stop.store(true, Ordering::Relaxed);
    thread.join().unwrap();
    // 500 ms at 500 Hz is 250 deadline cycles (measured: 245-250); a loop that checks its
    // deadline only when the bus is quiet ran 34 under this flood.
    assert!(sent > 100_000, "the flood sent only {sent} frames");
    assert!(
        during >= 150,
        "{during} deadline cycles during a flood of {sent} frames in 500 ms"
    );
    drop(rt);
}
