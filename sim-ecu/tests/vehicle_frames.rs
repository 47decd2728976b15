//! The emulated vehicle's frames: decode with wipcar.dbc, pass E2E, follow the DBC cycle times
//! and the slot order, carry the plant's values; the motors obey (and E2E-check) commands.
#![allow(clippy::unwrap_used)]

mod common;

use std::time::Duration;

use wipcar_dbc::{CanFrame, CanId, Database, E2eSender};
use wipcar_sim_ecu::scenario::Scenario;
use wipcar_sim_ecu::vehicle::{EmittedFrame, Vehicle};

fn db() -> Database {
    Database::from_path(concat!(env!("CARGO_MANIFEST_DIR"), "/../dbc/wipcar.dbc")).unwrap()
}

fn quiet_paper() -> Scenario {
    let mut s = Scenario::paper().unwrap();
    s.noise.ratio = 0.0;
    s
}

fn run(v: &mut Vehicle, until: Duration) -> Vec<EmittedFrame> {
    let mut out = Vec::new();
    v.advance_to(until, &mut out).unwrap();
    out
}

#[test]
fn every_frame_decodes_and_passes_e2e_at_the_dbc_cycle_time() {
    let db = db();
    let mut v = Vehicle::new(&db, &Scenario::paper().unwrap()).unwrap();
    let frames = run(&mut v, Duration::from_millis(1000));
    let mut streams = common::Streams::new(&db);
    for f in &frames {
        streams.accept(&db, &f.frame, f.at);
    }
    let rx = &streams.rx;
    let expect = [
        ("IMU_TILT", 2),
        ("IMU_YAW", 2),
        ("WHEEL_L_STATUS", 2),
        ("WHEEL_R_STATUS", 2),
        ("PEDALS", 20),
    ];
    assert_eq!(
        rx.len(),
        expect.len(),
        "exactly the vehicle's five messages"
    );
    for (name, cycle_ms) in expect {
        let codec = db.message(name).unwrap();
        assert_eq!(codec.cycle_time(), Some(Duration::from_millis(cycle_ms)));
        let times = &rx[&codec.id()].1;
        assert_eq!(
            times.len() as u64,
            1000 / cycle_ms + 1,
            "{name}: t = 0 ..= 1 s"
        );
        for (k, t) in times.iter().enumerate() {
            assert_eq!(
                *t,
                Duration::from_millis(cycle_ms * k as u64),
                "{name} #{k}"
            );
        }
    }
    assert_eq!(v.stats().frames_tx, frames.len() as u64);
}

#[test]
fn slot_order_ends_with_imu_yaw_then_imu_tilt() {
    let db = db();
    let mut v = Vehicle::new(&db, &Scenario::paper().unwrap()).unwrap();
    let frames = run(&mut v, Duration::from_millis(40));
    let name = |f: &EmittedFrame| db.message_by_id(f.frame.id()).unwrap().name().to_string();
    let slot0: Vec<String> = frames.iter().filter(|f| f.at.is_zero()).map(name).collect();
    assert_eq!(
        slot0,
        [
            "WHEEL_L_STATUS",
            "WHEEL_R_STATUS",
            "PEDALS",
            "IMU_YAW",
            "IMU_TILT"
        ]
    );
    let slot2: Vec<String> = frames
        .iter()
        .filter(|f| f.at == Duration::from_millis(2))
        .map(name)
        .collect();
    assert_eq!(
        slot2,
        ["WHEEL_L_STATUS", "WHEEL_R_STATUS", "IMU_YAW", "IMU_TILT"]
    );
    // Due times never go backwards.
    assert!(frames.windows(2).all(|w| w[0].at <= w[1].at));
    assert_eq!(v.next_due(), Duration::from_millis(42));
}

#[test]
fn frames_carry_the_plant_values_within_the_dbc_resolution() {
    let db = db();
    let s = quiet_paper();
    let mut v = Vehicle::new(&db, &s).unwrap();
    let tilt_c = db.message("IMU_TILT").unwrap();
    let yaw_c = db.message("IMU_YAW").unwrap();
    let wl_c = db.message("WHEEL_L_STATUS").unwrap();
    let (tilt, tilt_rate) = (
        tilt_c.signal_index("TILT").unwrap(),
        tilt_c.signal_index("TILT_RATE").unwrap(),
    );
    let heading = yaw_c.signal_index("HEADING").unwrap();
    let yaw_rate = yaw_c.signal_index("YAW_RATE").unwrap();
    let speed = wl_c.signal_index("WHEEL_SPEED").unwrap();
    let pos = wl_c.signal_index("WHEEL_POS").unwrap();
    let state = wl_c.signal_index("MOTOR_STATE").unwrap();
    let ready = wl_c.signal(state).unwrap().value_of("READY").unwrap();
    let mut buf = vec![0.0; 16];
    let mut checked = 0;
    for k in 0..150u64 {
        let t = Duration::from_millis(2 * k);
        let frames = run(&mut v, t);
        let truth = v.truth();
        assert_eq!(truth.t, t.as_secs_f64());
        let p = &s.vehicle;
        let (wl, _) = p.wheel_speeds(&truth.state);
        for f in frames.iter().filter(|f| f.at == t) {
            let id = f.frame.id();
            if id == tilt_c.id() {
                tilt_c.decode(&f.frame, &mut buf).unwrap();
                assert!((buf[tilt] - truth.state.tilt).abs() <= 0.5e-4 + 1e-12);
                assert!((buf[tilt_rate] - truth.state.tilt_rate).abs() <= 0.25e-3 + 1e-12);
                checked += 1;
            } else if id == yaw_c.id() {
                yaw_c.decode(&f.frame, &mut buf).unwrap();
                let h = truth.state.heading.rem_euclid(std::f64::consts::TAU);
                assert!(
                    (buf[heading] - h).abs() <= 0.5e-4 + 1e-12,
                    "{} {h}",
                    buf[heading]
                );
                assert!(buf[heading] >= 0.0 && buf[heading] <= std::f64::consts::TAU + 1e-4);
                assert!((buf[yaw_rate] - truth.state.heading_rate).abs() <= 0.25e-3 + 1e-12);
                checked += 1;
            } else if id == wl_c.id() {
                wl_c.decode(&f.frame, &mut buf).unwrap();
                assert!((buf[speed] - wl).abs() <= 0.0025 + 1e-12);
                assert_eq!(buf[state], ready, "no command yet: READY");
                // Encoder: angle since t = 0, wrapped, floored to 1/4096 rev.
                let d = p.track_width;
                let s0 = &s.initial;
                let angle = ((truth.state.distance - 0.5 * d * truth.state.heading)
                    - (s0.distance - 0.5 * d * s0.heading))
                    / p.wheel_radius;
                let step = std::f64::consts::TAU / 4096.0;
                let expect = (angle.rem_euclid(std::f64::consts::TAU) / step).floor() * step;
                assert!((buf[pos] - expect).abs() < 1e-9, "{} vs {expect}", buf[pos]);
                checked += 1;
            }
        }
    }
    assert_eq!(checked, 3 * 150);
}

/// Sends one wheel command frame for the left motor.
struct Commander {
    codec: wipcar_dbc::MessageCodec,
    tx: E2eSender,
    mode: usize,
    torque: usize,
    torque_mode: f64,
}

impl Commander {
    fn new(db: &Database, name: &str) -> Self {
        let codec = db.message(name).unwrap().clone();
        let mode = codec.signal_index("MODE").unwrap();
        let torque_mode = codec.signal(mode).unwrap().value_of("TORQUE").unwrap();
        Commander {
            tx: E2eSender::new(&codec).unwrap(),
            torque: codec.signal_index("TORQUE_REQ").unwrap(),
            mode,
            torque_mode,
            codec,
        }
    }
    fn frame(&mut self, enable: bool, torque: f64) -> CanFrame {
        let mut v = self.codec.initial_values();
        v[self.mode] = if enable { self.torque_mode } else { 0.0 };
        v[self.torque] = torque;
        let mut f = self.codec.encode(&v).unwrap();
        self.tx.protect(&mut f).unwrap();
        f
    }
}

#[test]
fn motors_follow_commands_saturate_and_trip_their_watchdog() {
    let db = db();
    let mut s = quiet_paper();
    s.disturbance.clear();
    let mut v = Vehicle::new(&db, &s).unwrap();
    let mut cmd = Commander::new(&db, "WHEEL_L_CMD");
    let status = db.message("WHEEL_L_STATUS").unwrap();
    let (st, meas) = (
        status.signal_index("MOTOR_STATE").unwrap(),
        status.signal_index("MEAS_TORQUE").unwrap(),
    );
    let wd = status.signal_index("FAULT_WATCHDOG").unwrap();
    let value = |n: &str| status.signal(st).unwrap().value_of(n).unwrap();
    let mut buf = vec![0.0; 16];
    let last_status = |frames: &[EmittedFrame], buf: &mut Vec<f64>| {
        let f = frames
            .iter()
            .rev()
            .find(|f| f.frame.id() == status.id())
            .unwrap();
        status.decode(&f.frame, buf).unwrap();
    };
    // 250 N m asked, 200 N m rated: 30 ms of commands (6 lag time constants).
    for k in 0..=15u64 {
        let t = Duration::from_millis(2 * k);
        v.receive(&cmd.frame(true, 250.0), t);
        let frames = run(&mut v, t + Duration::from_millis(1));
        if k == 15 {
            last_status(&frames, &mut buf);
        }
    }
    assert_eq!(buf[st], value("ENABLED"));
    assert!(
        (buf[meas] - 200.0).abs() <= 1.0,
        "saturated and settled: {}",
        buf[meas]
    );
    assert_eq!(v.truth().commanded.left, 250.0);
    assert!((v.truth().applied.left - 200.0).abs() < 1.0);
    assert_eq!(v.truth().applied.right, 0.0, "the right motor got nothing");
    // Commands stop at 30 ms: the 20 ms watchdog trips after 50 ms.
    let frames = run(&mut v, Duration::from_millis(50));
    last_status(&frames, &mut buf);
    assert_eq!(
        buf[st],
        value("ENABLED"),
        "still within the watchdog at 50 ms"
    );
    let frames = run(&mut v, Duration::from_millis(54));
    last_status(&frames, &mut buf);
    assert_eq!(buf[st], value("WATCHDOG"));
    assert_eq!(buf[wd], 1.0);
    assert_eq!(buf[meas], 0.0, "torque off");
    // A bad-CRC command is refused; a repeated one too.
    let mut bad = cmd.frame(false, 0.0);
    bad.data_mut()[0] ^= 0x01;
    let before = v.stats();
    v.receive(&bad, Duration::from_millis(54));
    let good = cmd.frame(false, 0.0);
    v.receive(&good, Duration::from_millis(56));
    v.receive(&good, Duration::from_millis(56));
    assert_eq!(v.stats().commands_refused, before.commands_refused + 2);
    // The good DISABLED command re-arms the watchdog'd motor to READY.
    let frames = run(&mut v, Duration::from_millis(58));
    last_status(&frames, &mut buf);
    assert_eq!(buf[st], value("READY"));
    assert_eq!(buf[wd], 0.0);
    // Frames of other ids are ignored.
    v.receive(
        &CanFrame::new(CanId::Standard(0x7FF), &[0; 8]).unwrap(),
        Duration::ZERO,
    );
    assert_eq!(v.stats().frames_ignored, 1);
}

#[test]
fn forward_torque_drives_the_car_forward_and_the_body_back() {
    // Sign convention of the brief: positive wheel torque drives the car forward.
    let db = db();
    let mut s = quiet_paper();
    s.disturbance.clear();
    s.initial = Default::default();
    let mut v = Vehicle::new(&db, &s).unwrap();
    let mut l = Commander::new(&db, "WHEEL_L_CMD");
    let mut r = Commander::new(&db, "WHEEL_R_CMD");
    for k in 0..50u64 {
        let t = Duration::from_millis(2 * k);
        v.receive(&l.frame(true, 20.0), t);
        v.receive(&r.frame(true, 20.0), t);
        run(&mut v, t + Duration::from_millis(1));
    }
    let truth = v.truth();
    assert!(truth.state.speed > 0.0, "{:?}", truth.state);
    assert!(
        truth.state.tilt < 0.0,
        "reaction tilts the body back: {:?}",
        truth.state
    );
    assert!(
        truth.state.heading_rate.abs() < 1e-9,
        "equal torques: no turn"
    );
}

#[test]
fn the_same_seed_gives_the_same_frames_and_another_seed_does_not() {
    let db = db();
    let s = Scenario::paper().unwrap();
    let collect = |seed: Option<u64>| {
        let opts = wipcar_sim_ecu::vehicle::VehicleOptions {
            seed,
            ..Default::default()
        };
        let mut v = Vehicle::with_options(&db, &s, opts).unwrap();
        run(&mut v, Duration::from_millis(500))
    };
    let a = collect(None);
    assert_eq!(a, collect(None));
    assert_eq!(a, collect(Some(1)), "the paper's seed is 1");
    assert_ne!(a, collect(Some(2)));
}

#[test]
fn an_uncontrolled_vehicle_falls_and_stays_down() {
    let db = db();
    let mut v = Vehicle::new(&db, &quiet_paper()).unwrap();
    run(&mut v, Duration::from_secs(5));
    let t = v.truth();
    assert!(t.fallen);
    assert_eq!(t.state.tilt, std::f64::consts::FRAC_PI_2);
    assert!(t.state.is_finite());
}

#[test]
fn a_held_vehicle_waits_on_its_stand_until_a_motor_is_enabled() {
    let db = db();
    let s = Scenario::paper().unwrap();
    let opts = wipcar_sim_ecu::vehicle::VehicleOptions {
        hold_until_enabled: true,
        ..Default::default()
    };
    let mut v = Vehicle::with_options(&db, &s, opts).unwrap();
    let frames = run(&mut v, Duration::from_millis(100));
    assert_eq!(frames.len(), 51 * 4 + 6, "frames go out while held");
    let t = v.truth();
    assert!(t.held);
    assert_eq!(t.t, 0.0, "the scenario clock stands");
    assert_eq!(t.bus_t, 0.1);
    assert_eq!(t.state, s.initial, "the plant stands");
    let mut l = Commander::new(&db, "WHEEL_L_CMD");
    v.receive(&l.frame(true, 0.0), Duration::from_millis(100));
    run(&mut v, Duration::from_millis(200));
    let t = v.truth();
    assert!(!t.held);
    assert!((t.t - 0.1).abs() < 1e-12, "{}", t.t);
    assert_ne!(t.state, s.initial, "the plant moves once released");
}

/// The pedal node sends the scenario's pedal profile: each PEDALS frame carries the point in
/// force at its time (pedals, seat position, switches), within the DBC resolution.
#[test]
fn pedal_frames_follow_the_scenarios_pedal_profile() {
    let db = db();
    let text = "name = \"pedals\"\nduration_s = 2.0\nsettle_s = 0.5\n\
                [[pedals]]\nt = 0.2\naccel = 0.4\nseat = 0.05\n\
                [[pedals]]\nt = 0.5\ndecel = 0.7\nseat = -0.1234\nestop = true\nseat_occupied = false\narm = false\n\
                [[pedals]]\nt = 0.8\n";
    let s = Scenario::from_toml(text, "pedals.toml").unwrap();
    let mut v = Vehicle::new(&db, &s).unwrap();
    let c = db.message("PEDALS").unwrap();
    let i = |n: &str| c.signal_index(n).unwrap();
    let (accel, decel, seat) = (i("ACCEL_PEDAL"), i("DECEL_PEDAL"), i("SEAT_POS"));
    let (occupied, estop, arm) = (i("SW_SEAT_OCCUPIED"), i("SW_ESTOP"), i("SW_ARM"));
    let frames = run(&mut v, Duration::from_millis(1000));
    let mut buf = vec![0.0; c.signal_count()];
    let mut seen = [0usize; 4];
    for f in frames.iter().filter(|f| f.frame.id() == c.id()) {
        c.decode(&f.frame, &mut buf).unwrap();
        let t = f.at.as_secs_f64();
        let want = wipcar_sim_ecu::scenario::pedals_at(&s.pedals, t);
        let ctx = format!("t = {t}");
        assert!((buf[accel] - want.accel).abs() <= 0.0005 + 1e-12, "{ctx}");
        assert!((buf[decel] - want.decel).abs() <= 0.0005 + 1e-12, "{ctx}");
        assert!((buf[seat] - want.seat).abs() <= 0.00005 + 1e-12, "{ctx}");
        assert_eq!(buf[occupied] != 0.0, want.seat_occupied, "{ctx}");
        assert_eq!(buf[estop] != 0.0, want.estop, "{ctx}");
        assert_eq!(buf[arm] != 0.0, want.arm, "{ctx}");
        seen[s.pedals.partition_point(|p| p.t <= t)] += 1;
    }
    // 0 .. 0.18 s idle, then 15 frames per point (20 ms cycle), the last from 0.8 s to 1.0 s.
    assert_eq!(seen, [10, 15, 15, 11], "frames per pedal point");
}

/// The IMU and wheel nodes add the scenario's noise: residuals against the ground truth have
/// zero mean and the configured standard deviation (fixed seed, so the figures are exact
/// from run to run; the bounds are 5 standard errors wide).
#[test]
fn measurements_carry_the_scenarios_noise() {
    let db = db();
    let text = "name = \"noisy\"\nduration_s = 2.0\nsettle_s = 0.5\nseed = 7\n\
                [noise]\ntilt_std = 0.01\nyaw_rate_std = 0.05\nwheel_speed_std = 0.1\n";
    let s = Scenario::from_toml(text, "noisy.toml").unwrap();
    let mut v = Vehicle::new(&db, &s).unwrap();
    let tilt_c = db.message("IMU_TILT").unwrap();
    let yaw_c = db.message("IMU_YAW").unwrap();
    let wl_c = db.message("WHEEL_L_STATUS").unwrap();
    let tilt = tilt_c.signal_index("TILT").unwrap();
    let yaw_rate = yaw_c.signal_index("YAW_RATE").unwrap();
    let speed = wl_c.signal_index("WHEEL_SPEED").unwrap();
    let mut res: [Vec<f64>; 3] = Default::default();
    let mut buf = vec![0.0; 16];
    for k in 0..1000u64 {
        let t = Duration::from_millis(2 * k);
        let frames = run(&mut v, t);
        let truth = v.truth();
        let (wl, _) = s.vehicle.wheel_speeds(&truth.state);
        for f in frames.iter().filter(|f| f.at == t) {
            let id = f.frame.id();
            if id == tilt_c.id() {
                tilt_c.decode(&f.frame, &mut buf).unwrap();
                res[0].push(buf[tilt] - truth.state.tilt);
            } else if id == yaw_c.id() {
                yaw_c.decode(&f.frame, &mut buf).unwrap();
                res[1].push(buf[yaw_rate] - truth.state.heading_rate);
            } else if id == wl_c.id() {
                wl_c.decode(&f.frame, &mut buf).unwrap();
                res[2].push(buf[speed] - wl);
            }
        }
    }
    for (r, (name, std)) in
        res.iter()
            .zip([("TILT", 0.01), ("YAW_RATE", 0.05), ("WHEEL_SPEED", 0.1)])
    {
        let n = r.len() as f64;
        assert_eq!(r.len(), 1000, "{name}");
        let mean = r.iter().sum::<f64>() / n;
        let sd = (r.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        assert!(mean.abs() < 5.0 * std / n.sqrt(), "{name}: mean {mean}");
        assert!(
            (sd / std - 1.0).abs() < 5.0 / (2.0 * n).sqrt(),
            "{name}: sd {sd}, configured {std}"
        );
    }
}

/// The plant integrates at its own fixed rate: at 1 kHz and at 4 kHz the bus carries the same
/// frames at the same times (the DBC cycle times), and the values agree to well within the
/// signal resolution over 1 s of the paper's (noise-free, uncontrolled) motion.
#[test]
fn the_plant_rate_does_not_change_the_bus_timing() {
    let db = db();
    let frames_at = |hz: u32| {
        let mut s = quiet_paper();
        s.sim.plant_rate_hz = hz;
        let mut v = Vehicle::new(&db, &s).unwrap();
        // The truth at 0.3 s, before the uncontrolled vehicle falls (then its state is held).
        let mut frames = run(&mut v, Duration::from_millis(300));
        let tilt = v.truth().state.tilt;
        frames.extend(run(&mut v, Duration::from_millis(1000)));
        (frames, tilt)
    };
    let ((slow, tilt_1k), (fast, tilt_4k)) = (frames_at(1000), frames_at(4000));
    // The rate is really used (RK4 at another step gives another rounding) and converged.
    assert_ne!(tilt_1k, tilt_4k, "plant_rate_hz has an effect");
    assert!((tilt_1k - tilt_4k).abs() < 1e-6, "{tilt_1k} vs {tilt_4k}");
    assert_eq!(slow.len(), fast.len());
    let tilt_c = db.message("IMU_TILT").unwrap();
    let tilt = tilt_c.signal_index("TILT").unwrap();
    let (mut a, mut b) = (vec![0.0; 16], vec![0.0; 16]);
    let mut differ = 0;
    for (x, y) in slow.iter().zip(&fast) {
        assert_eq!(
            (x.at, x.frame.id()),
            (y.at, y.frame.id()),
            "same slots, same order"
        );
        if x.frame.id() == tilt_c.id() {
            tilt_c.decode(&x.frame, &mut a).unwrap();
            tilt_c.decode(&y.frame, &mut b).unwrap();
            assert!(
                (a[tilt] - b[tilt]).abs() <= 2e-4,
                "{:?}: {} vs {}",
                x.at,
                a[tilt],
                b[tilt]
            );
            differ += usize::from(a[tilt] != b[tilt]);
        }
    }
    assert!(slow.len() > 2000);
    eprintln!("TILT differs in {differ} of 501 frames by at most 2 LSB");
}

/// A `Scenario` built in code skips file validation: a plant rate above 1 GHz must not make a
/// zero plant step (a division by zero in `advance_to`).
#[test]
fn a_plant_rate_above_a_gigahertz_built_in_code_does_not_panic() {
    let db = db();
    let mut s = quiet_paper();
    s.sim.plant_rate_hz = u32::MAX;
    assert_eq!(s.sim.plant_step_ns(), 1);
    let mut v = Vehicle::new(&db, &s).unwrap();
    assert_eq!(v.plant_step(), Duration::from_nanos(1));
    let frames = run(&mut v, Duration::from_micros(20));
    assert_eq!(frames.len(), 5, "the t = 0 slot");
    assert_eq!(v.truth().t, 20e-6);
}
