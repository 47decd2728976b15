//! The live control thread (the vehicle's code path, on the monotonic clock and the real tokio
//! runtime) ends with the torque-off frames on the bus however it stops: here a panic injected
//! through its per-cycle hook. The panic is passed on to the thread's join.
#![allow(clippy::unwrap_used)]

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, mpsc};
use std::time::Duration;

use wipcar_dbc::Database;
use wipcar_drivers::{CanBus, InprocBus, MonotonicClock};
use wipcar_gateway::config::RealtimeConfig;
use wipcar_gateway::control_thread::{
    ControlThreadCounters, ControlThreadOptions, spawn_control_thread,
};
use wipcar_gateway::lab::demo;

#[test]
fn a_panic_in_the_loop_still_puts_torque_off_on_the_bus() {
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
    let watch = bus.handle();
    let (_ext_tx, ext) = mpsc::sync_channel(4);
    let cycles = Arc::new(AtomicU64::new(0));
    let seen = cycles.clone();
    // The bus stays silent: the loop runs its fallback cycles; the 20th panics.
    let on_cycle = Box::new(move |_: &mut _, _: &_| {
        if seen.fetch_add(1, Ordering::Relaxed) == 19 {
            panic!("injected panic in the control loop");
        }
    });
    let thread = spawn_control_thread(
        core,
        Arc::new(bus.handle()),
        clock,
        ext,
        ControlThreadOptions {
            duration: Some(Duration::from_secs(10)),
            stop: Arc::new(AtomicBool::new(false)),
            realtime: RealtimeConfig::default(),
            handle: rt.handle().clone(),
        },
        Arc::new(ControlThreadCounters::default()),
        on_cycle,
    )
    .unwrap();
    let joined = thread.join();
    assert!(joined.is_err(), "the panic reaches the join");
    assert_eq!(cycles.load(Ordering::Relaxed), 20);
    // What the loop put on the bus: its cycles' frames, then the torque-off frames.
    let mut frames = Vec::new();
    while let Some(rx) = watch.try_recv().unwrap() {
        frames.push(rx.frame);
    }
    let cmd = |name: &str| db.message(name).unwrap();
    let (left, right, state) = (cmd("WHEEL_L_CMD"), cmd("WHEEL_R_CMD"), cmd("GW_STATE"));
    let n = frames.len();
    assert!(n > 3, "{n} frames: the loop's own before the shutdown's");
    let last3: Vec<_> = frames[n - 3..].iter().map(|f| f.id()).collect();
    assert_eq!(
        last3,
        [left.id(), right.id(), state.id()],
        "the shutdown frames come last"
    );
    for (m, f) in [(left, &frames[n - 3]), (right, &frames[n - 2])] {
        let torque = m
            .decode_signal(f, m.signal_index("TORQUE_REQ").unwrap())
            .unwrap();
        let mode = m.decode_signal(f, m.signal_index("MODE").unwrap()).unwrap();
        assert_eq!(
            (torque, mode),
            (0.0, 0.0),
            "{}: zero torque, disabled",
            m.name()
        );
    }
    drop(rt);
}
