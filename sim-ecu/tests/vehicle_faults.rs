//! Fault injection, one row per kind: each fault produces exactly the frames it should,
//! compared frame by frame with the same run without the fault.
#![allow(clippy::unwrap_used)]

use std::time::Duration;

use wipcar_dbc::{CanFrame, Database, E2eCheck, E2eConfig, E2eReceiver, E2eSender};
use wipcar_sim_ecu::scenario::Scenario;
use wipcar_sim_ecu::vehicle::{EmittedFrame, Vehicle};

fn db() -> Database {
    Database::from_path(concat!(env!("CARGO_MANIFEST_DIR"), "/../dbc/wipcar.dbc")).unwrap()
}

/// Upright, still, no disturbance: the plant stays put, so only the fault changes the frames.
/// Noise is on (absolute floors) so that frozen values are visible.
const BASE: &str = r#"
name = "fault-table"
duration_s = 2.0
seed = 3
settle_s = 0.5
[noise]
tilt_std = 0.001
tilt_rate_std = 0.01
heading_std = 0.001
yaw_rate_std = 0.01
wheel_speed_std = 0.01
"#;

const T0: Duration = Duration::from_millis(1000);
const T1: Duration = Duration::from_millis(1100);
const END: Duration = Duration::from_millis(1300);

/// Runs to END, sending an enabling 5 N m command to both motors every 2 ms when `drive`.
fn run(db: &Database, fault: &str, drive: bool) -> Vec<EmittedFrame> {
    let s = Scenario::from_toml(&format!("{BASE}{fault}"), "table.toml").unwrap();
    let mut v = Vehicle::new(db, &s).unwrap();
    let mut cmds: Vec<_> = ["WHEEL_L_CMD", "WHEEL_R_CMD"]
        .iter()
        .map(|n| {
            let c = db.message(n).unwrap().clone();
            (E2eSender::new(&c).unwrap(), c)
        })
        .collect();
    let mut out = Vec::new();
    let mut t = Duration::ZERO;
    while t <= END {
        if drive {
            for (tx, c) in &mut cmds {
                let mode = c.signal_index("MODE").unwrap();
                let mut vals = c.initial_values();
                vals[mode] = c.signal(mode).unwrap().value_of("TORQUE").unwrap();
                vals[c.signal_index("TORQUE_REQ").unwrap()] = 5.0;
                let mut f = c.encode(&vals).unwrap();
                tx.protect(&mut f).unwrap();
                v.receive(&f, t);
            }
        }
        v.advance_to(t, &mut out).unwrap();
        t += Duration::from_millis(1);
    }
    out
}

fn name(db: &Database, f: &EmittedFrame) -> String {
    db.message_by_id(f.frame.id()).unwrap().name().to_string()
}

fn of<'a>(db: &Database, frames: &'a [EmittedFrame], names: &[&str]) -> Vec<&'a EmittedFrame> {
    frames
        .iter()
        .filter(|f| names.contains(&name(db, f).as_str()))
        .collect()
}

/// The frames of message `n` in the run without and with the fault; the fault lost none.
fn same_count<'a>(
    db: &Database,
    base: &'a [EmittedFrame],
    got: &'a [EmittedFrame],
    n: &str,
) -> (Vec<&'a EmittedFrame>, Vec<&'a EmittedFrame>) {
    let b = of(db, base, &[n]);
    let g = of(db, got, &[n]);
    assert_eq!(b.len(), g.len(), "{n}: nothing lost");
    (b, g)
}

/// The IMU's messages.
const IMU: [&str; 2] = ["IMU_TILT", "IMU_YAW"];

fn in_window(f: &EmittedFrame) -> bool {
    f.at >= T0 && f.at < T1
}

/// Frames of the other nodes are untouched.
fn others_identical(db: &Database, base: &[EmittedFrame], got: &[EmittedFrame], hit: &[&str]) {
    let all = [
        "IMU_TILT",
        "IMU_YAW",
        "WHEEL_L_STATUS",
        "WHEEL_R_STATUS",
        "PEDALS",
    ];
    let rest: Vec<&str> = all.iter().copied().filter(|n| !hit.contains(n)).collect();
    assert_eq!(
        of(db, base, &rest),
        of(db, got, &rest),
        "other nodes unchanged"
    );
}

fn e2e_results(db: &Database, frames: &[&EmittedFrame]) -> Vec<(Duration, E2eCheck)> {
    let codec = db.message_by_id(frames[0].frame.id()).unwrap();
    let mut rx = E2eReceiver::new(codec, E2eConfig::default()).unwrap();
    frames
        .iter()
        .map(|f| (f.at, rx.check(&f.frame, f.at)))
        .collect()
}

/// Payload bits other than CHECKSUM (byte 0) and COUNTER (bits 8..11).
fn values_bits(f: &CanFrame) -> Vec<u8> {
    let mut d = f.data().to_vec();
    d[0] = 0;
    d[1] &= 0xF0;
    d
}

fn counter(f: &CanFrame) -> u8 {
    f.data()[1] & 0x0F
}

type Check = fn(&Database, &[EmittedFrame], &[EmittedFrame]);

fn check_imu_silence(db: &Database, base: &[EmittedFrame], got: &[EmittedFrame]) {
    others_identical(db, base, got, &IMU);
    let b = of(db, base, &IMU);
    let g = of(db, got, &IMU);
    assert!(
        g.iter().all(|f| !in_window(f)),
        "no IMU frame in [1.0, 1.1)"
    );
    assert_eq!(b.len() - g.len(), 2 * 50, "50 slots x 2 messages missing");
    let outside: Vec<&EmittedFrame> = b.iter().copied().filter(|f| f.at < T0).collect();
    assert_eq!(outside.as_slice(), &g[..outside.len()]);
    // The first frames after the silence carry the next counter of their message.
    let tilt = of(db, got, &["IMU_TILT"]);
    let k = tilt.iter().position(|f| f.at == T1).unwrap();
    assert_eq!(
        counter(&tilt[k].frame),
        (counter(&tilt[k - 1].frame) + 1) % 15
    );
    assert_eq!(
        values_bits(&tilt[k].frame),
        values_bits(&of(db, base, &["IMU_TILT"])[k + 50].frame)
    );
}

fn check_wheel_silence(db: &Database, base: &[EmittedFrame], got: &[EmittedFrame]) {
    others_identical(db, base, got, &["WHEEL_L_STATUS"]);
    let g = of(db, got, &["WHEEL_L_STATUS"]);
    let b = of(db, base, &["WHEEL_L_STATUS"]);
    assert!(g.iter().all(|f| !in_window(f)));
    assert_eq!(b.len() - g.len(), 50);
}

fn check_bad_crc(db: &Database, base: &[EmittedFrame], got: &[EmittedFrame]) {
    others_identical(db, base, got, &IMU);
    for n in IMU {
        let (b, g) = same_count(db, base, got, n);
        for ((bf, gf), (_, check)) in b.iter().zip(&g).zip(e2e_results(db, &g)) {
            assert_eq!(bf.at, gf.at);
            assert_eq!(
                bf.frame.data()[1..],
                gf.frame.data()[1..],
                "only the CHECKSUM differs"
            );
            if in_window(gf) {
                assert_ne!(bf.frame.data()[0], gf.frame.data()[0]);
                assert_eq!(check, E2eCheck::WrongCrc, "{n} at {:?}", gf.at);
            } else {
                assert_eq!(bf.frame, gf.frame);
            }
        }
    }
}

fn check_counter_jump(db: &Database, base: &[EmittedFrame], got: &[EmittedFrame]) {
    others_identical(db, base, got, &["WHEEL_R_STATUS"]);
    let (b, g) = same_count(db, base, got, "WHEEL_R_STATUS");
    let checks = e2e_results(db, &g);
    for (k, (gf, (_, check))) in g.iter().zip(&checks).enumerate() {
        assert_eq!(
            values_bits(&b[k].frame),
            values_bits(&gf.frame),
            "values unchanged"
        );
        if k == 0 {
            continue;
        }
        let delta = (counter(&gf.frame) + 15 - counter(&g[k - 1].frame)) % 15;
        if in_window(gf) {
            assert_eq!(delta, 4, "jump = 4 at {:?}", gf.at);
            if gf.at == T0 {
                assert_eq!(*check, E2eCheck::WrongSequence);
            }
        } else {
            assert_eq!(delta, 1);
            assert_eq!(*check, E2eCheck::Ok);
        }
    }
    // The receiver drops its counter reference after its timeout (5 cycles without an Ok
    // frame) and then takes one frame as Ok: most, not all, of the window is refused.
    let refused = checks
        .iter()
        .filter(|(at, c)| *at >= T0 && *at < T1 && *c == E2eCheck::WrongSequence)
        .count();
    assert!(refused >= 40, "{refused} of 50 frames refused");
}

fn check_stuck_imu(db: &Database, base: &[EmittedFrame], got: &[EmittedFrame]) {
    others_identical(db, base, got, &IMU);
    for n in IMU {
        let (b, g) = same_count(db, base, got, n);
        assert!(
            e2e_results(db, &g).iter().all(|(_, c)| *c == E2eCheck::Ok),
            "{n}: E2E valid"
        );
        let first = g.iter().position(|f| f.at == T0).unwrap();
        let frozen = values_bits(&g[first].frame);
        assert_eq!(
            frozen,
            values_bits(&b[first].frame),
            "frozen at the value at t"
        );
        let mut changed_in_base = false;
        for (bf, gf) in b.iter().zip(&g) {
            if in_window(gf) {
                assert_eq!(values_bits(&gf.frame), frozen, "{n} stuck at {:?}", gf.at);
                changed_in_base |= values_bits(&bf.frame) != frozen;
                assert_eq!(counter(&gf.frame), counter(&bf.frame), "counter running");
            } else {
                assert_eq!(bf.frame, gf.frame);
            }
        }
        assert!(
            changed_in_base,
            "{n}: the noise would have moved the values"
        );
    }
}

fn check_motor_fault(db: &Database, base: &[EmittedFrame], got: &[EmittedFrame]) {
    let status = db.message("WHEEL_L_STATUS").unwrap();
    let st = status.signal_index("MOTOR_STATE").unwrap();
    let oc = status.signal_index("FAULT_OVERCURRENT").unwrap();
    let tq = status.signal_index("MEAS_TORQUE").unwrap();
    let val = |n: &str| status.signal(st).unwrap().value_of(n).unwrap();
    let (b, g) = same_count(db, base, got, "WHEEL_L_STATUS");
    let mut buf = vec![0.0; 16];
    for (bf, gf) in b.iter().zip(&g) {
        status.decode(&gf.frame, &mut buf).unwrap();
        if gf.at < T0 {
            assert_eq!(bf.frame, gf.frame);
            // (The t = 0 frame is built before the first command acts.)
            let expect = if gf.at.is_zero() { "READY" } else { "ENABLED" };
            assert_eq!(buf[st], val(expect), "at {:?}", gf.at);
        } else if in_window(gf) {
            assert_eq!(buf[st], val("FAULT"), "at {:?}", gf.at);
            assert_eq!(buf[oc], 1.0);
            assert_eq!(buf[tq], 0.0, "torque off");
        } else {
            // After the window the bit clears; the state stays latched (TORQUE commands only).
            assert_eq!(buf[oc], 0.0);
            assert_eq!(buf[st], val("FAULT"));
        }
    }
    let e2e = e2e_results(db, &g);
    assert!(e2e.iter().all(|(_, c)| *c == E2eCheck::Ok));
}

fn check_frame_delay(db: &Database, base: &[EmittedFrame], got: &[EmittedFrame]) {
    others_identical(db, base, got, &IMU);
    for n in IMU {
        let (b, g) = same_count(db, base, got, n);
        let delay = Duration::from_millis(20);
        for (bf, gf) in b.iter().zip(&g) {
            assert_eq!(bf.frame, gf.frame, "same bytes, only later");
            if in_window(bf) {
                assert_eq!(gf.at, bf.at + delay, "{n} due {:?}", bf.at);
            } else if bf.at >= T1 && bf.at < T1 + delay {
                // Queued behind the last delayed frame (a FIFO transmit queue).
                assert_eq!(gf.at, T1 - Duration::from_millis(2) + delay);
            } else {
                assert_eq!(gf.at, bf.at);
            }
        }
    }
    assert!(
        got.windows(2).all(|w| w[0].at <= w[1].at),
        "emitted in time order"
    );
}

fn check_single_bad_crc(db: &Database, base: &[EmittedFrame], got: &[EmittedFrame]) {
    let differing: Vec<_> = base.iter().zip(got).filter(|(b, g)| b != g).collect();
    assert_eq!(differing.len(), 1, "exactly one frame");
    let (b, g) = differing[0];
    assert_eq!(name(db, g), "PEDALS");
    assert_eq!(
        g.at,
        Duration::from_millis(1000),
        "the first PEDALS frame at or after 0.995 s"
    );
    assert_ne!(b.frame.data()[0], g.frame.data()[0]);
}

#[test]
fn each_fault_kind_produces_exactly_its_frames() {
    let db = db();
    let fault = |kind: &str, node: &str, extra: &str| {
        format!("[[fault]]\nt = 1.0\nduration = 0.1\nkind = \"{kind}\"\nnode = \"{node}\"\n{extra}")
    };
    // (label, fault table, drive the motors, check); the label of a kind's row is the kind.
    let row = |kind: &'static str, node: &str, extra: &str, drive: bool, check: Check| {
        (kind, fault(kind, node, extra), drive, check)
    };
    let table: Vec<(&str, String, bool, Check)> = vec![
        row("imu_silence", "imu", "", false, check_imu_silence),
        row(
            "wheel_silence",
            "wheel_left",
            "",
            false,
            check_wheel_silence,
        ),
        row("bad_crc", "imu", "", false, check_bad_crc),
        row(
            "counter_jump",
            "wheel_right",
            "jump = 4\n",
            false,
            check_counter_jump,
        ),
        row("stuck_imu", "imu", "", false, check_stuck_imu),
        row("motor_fault", "wheel_left", "", true, check_motor_fault),
        row(
            "frame_delay",
            "imu",
            "delay_s = 0.02\n",
            false,
            check_frame_delay,
        ),
        (
            "bad_crc, one frame",
            "[[fault]]\nt = 0.995\nduration = 0.0\nkind = \"bad_crc\"\nnode = \"pedals\"\n".into(),
            false,
            check_single_bad_crc,
        ),
    ];
    let kinds: std::collections::HashSet<&str> = table
        .iter()
        .map(|r| r.0.split(',').next().unwrap())
        .collect();
    assert_eq!(
        kinds.len(),
        7,
        "every kind of the interfaces note has a row"
    );
    for (label, toml, drive, check) in &table {
        let base = run(&db, "", *drive);
        let got = run(&db, toml, *drive);
        assert!(!base.is_empty());
        check(&db, &base, &got);
        eprintln!("{label}: ok");
    }
}

/// A `Scenario` built in code skips the file validation (`jump` 2..=14, `delay_s` <= 1 s): the
/// vehicle must still not panic on an overflowing step or hold-back, and must do what was asked
/// (counter step modulo 15, frames released at the saturated time, i.e. not within the run).
#[test]
fn faults_built_in_code_with_extreme_values_do_not_panic() {
    let db = db();
    let toml = "[[fault]]\nt = 1.0\nduration = 0.1\nkind = \"counter_jump\"\nnode = \"wheel_right\"\njump = 4\n\
                [[fault]]\nt = 1.0\nduration = 0.1\nkind = \"frame_delay\"\nnode = \"imu\"\ndelay_s = 0.02\n";
    let mut s = Scenario::from_toml(&format!("{BASE}{toml}"), "extreme.toml").unwrap();
    s.fault[0].jump = Some(u8::MAX); // 255 = 17 * 15: the counter repeats
    s.fault[1].delay_s = Some(1e12); // far beyond u64 nanoseconds
    let mut v = Vehicle::new(&db, &s).unwrap();
    let mut out = Vec::new();
    let mut t = Duration::ZERO;
    while t <= END {
        v.advance_to(t, &mut out).unwrap();
        t += Duration::from_millis(1);
    }
    let right = of(&db, &out, &["WHEEL_R_STATUS"]);
    let steps: Vec<u8> = right
        .windows(2)
        .filter(|w| in_window(w[1]))
        .map(|w| (counter(&w[1].frame) + 15 - counter(&w[0].frame)) % 15)
        .collect();
    assert!(!steps.is_empty());
    assert!(steps.iter().all(|&d| d == 0), "255 mod 15 = 0: {steps:?}");
    let imu = of(&db, &out, &["IMU_TILT"]);
    assert!(
        imu.iter().all(|f| f.at < T0),
        "IMU frames from the delay window on are held back past the end"
    );
    assert!(
        imu.len() >= 400,
        "{} IMU_TILT frames before the window",
        imu.len()
    );
}

/// A bad CRC and a counter jump need the E2E fields: on messages without E2E (`none`) they
/// leave the frames exactly as the run without the fault sends them.
#[test]
fn e2e_faults_leave_a_message_without_e2e_as_it_is() {
    let mut db = db();
    for m in ["IMU_TILT", "IMU_YAW", "WHEEL_R_STATUS"] {
        db.set_e2e(m, wipcar_dbc::NO_E2E, None).unwrap();
    }
    let fault = |kind: &str, node: &str, extra: &str| {
        format!(
            "[[fault]]\nt = {}\nduration = {}\nkind = \"{kind}\"\nnode = \"{node}\"\n{extra}",
            T0.as_secs_f64(),
            (T1 - T0).as_secs_f64()
        )
    };
    let base = run(&db, "", false);
    assert!(base.len() > 1000);
    for f in [
        fault("bad_crc", "imu", ""),
        fault("counter_jump", "wheel_right", "jump = 4\n"),
    ] {
        let got = run(&db, &f, false);
        assert_eq!(got.len(), base.len(), "{f}");
        for (b, g) in base.iter().zip(&got) {
            assert_eq!((b.at, b.frame), (g.at, g.frame), "{f}");
        }
    }
    // The same faults on the protected messages do change frames (the comparison can fail).
    let protected = self::db();
    let base = run(&protected, "", false);
    let got = run(&protected, &fault("bad_crc", "imu", ""), false);
    assert!(base.iter().zip(&got).any(|(b, g)| b.frame != g.frame));
}
