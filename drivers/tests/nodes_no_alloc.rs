//! The node drivers' per-frame paths allocate nothing: a counting global allocator (this test
//! binary holds only this one test, so no other thread allocates meanwhile).
#![allow(clippy::unwrap_used)]
// The allocator wrapper needs `unsafe impl GlobalAlloc`; it only forwards to `System`.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use wipcar_dbc::{Database, E2eConfig, E2eSender};
use wipcar_drivers::nodes::{
    FaultCode, GatewayState, GatewayStateTx, ImuNode, PedalNode, SignalMap, SupState, WheelMode,
    WheelNode,
};
use wipcar_drivers::{CanBus, Clock, InprocBus, RxFrame, VirtualClock};

struct Counting;
static ALLOCS: AtomicU64 = AtomicU64::new(0);

// SAFETY: every call is forwarded unchanged to the system allocator; only a counter is added.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System.alloc` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn per_frame_paths_do_not_allocate() {
    let db =
        Database::from_str_with_origin(include_str!("../../dbc/wipcar.dbc"), "wipcar.dbc").unwrap();
    let map = SignalMap::default();
    let mut imu = ImuNode::new(&db, &map.imu, E2eConfig::default()).unwrap();
    let mut left = WheelNode::new(&db, &map.wheel_left, E2eConfig::default()).unwrap();
    let mut pedals = PedalNode::new(&db, &map.pedals, E2eConfig::default()).unwrap();
    let mut gws = GatewayStateTx::new(&db, &map.gateway_state).unwrap();
    let clock = VirtualClock::new();
    let bus = InprocBus::new(clock.shared());
    let ecu = bus.handle();
    let gw = bus.handle();
    // pre-built, protected ECU frames (encoding them is the ECU's business)
    let mut frames = Vec::new();
    for name in ["IMU_TILT", "IMU_YAW", "WHEEL_L_STATUS", "PEDALS"] {
        let codec = db.message(name).unwrap();
        let mut tx = E2eSender::new(codec).unwrap();
        let values = codec.initial_values();
        for _ in 0..30 {
            let mut f = codec.encode(&values).unwrap();
            tx.protect(&mut f).unwrap();
            frames.push(f);
        }
    }
    let state = GatewayState {
        sup_state: SupState::Armed,
        fault_code: FaultCode::None,
        estop: false,
        speed_ref: 0.5,
        heading_ref: 1.0,
    };
    // warm up once (first use may size queues)
    ecu.try_send(frames[0]).unwrap();
    let _ = gw.try_recv().unwrap();

    let before = ALLOCS.load(Ordering::Relaxed);
    let mut checked = 0;
    for (k, f) in frames.iter().enumerate() {
        clock.advance(Duration::from_millis(2));
        ecu.try_send(*f).unwrap();
        let rx: RxFrame = gw.try_recv().unwrap().unwrap();
        for handled in [imu.handle(&rx), left.handle(&rx), pedals.handle(&rx)] {
            if handled != wipcar_drivers::nodes::FrameCheck::NotMine {
                checked += 1;
            }
        }
        let now = clock.now();
        imu.poll(now);
        let _ = imu.tilt(now);
        let _ = left.status(now);
        let _ = pedals.pedals(now);
        let cmd = left.command(WheelMode::Torque, (k as f64) * 0.1).unwrap();
        let st = gws.frame(&state).unwrap();
        assert_ne!(cmd, st);
    }
    let after = ALLOCS.load(Ordering::Relaxed);
    assert_eq!(checked, frames.len(), "every frame reached its node");
    assert_eq!(after - before, 0, "allocations on the per-frame paths");
    assert!(imu.tilt(clock.now()).is_some());
    // the counter is live: an allocation is seen
    let v: Vec<u64> = Vec::with_capacity(std::hint::black_box(8));
    assert!(
        ALLOCS.load(Ordering::Relaxed) > after,
        "counting allocator not in use"
    );
    drop(v);
}
