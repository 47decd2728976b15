#![allow(clippy::unwrap_used)]
use super::*;
use std::f64::consts::TAU;
use wipcar_dbc::{E2eSender, MessageCodec};

fn db() -> Database {
    Database::from_path(concat!(env!("CARGO_MANIFEST_DIR"), "/../dbc/wipcar.dbc")).unwrap()
}

/// Frames of one message with E2E, values set by signal name.
struct Tx {
    codec: MessageCodec,
    e2e: E2eSender,
    values: Vec<f64>,
}

impl Tx {
    fn new(db: &Database, message: &str) -> Tx {
        let codec = db.message(message).unwrap().clone();
        Tx {
            e2e: E2eSender::new(&codec).unwrap(),
            values: codec.initial_values(),
            codec,
        }
    }
    fn frame(&mut self, set: &[(&str, f64)]) -> CanFrame {
        for (name, v) in set {
            self.values[self.codec.signal_index(name).unwrap()] = *v;
        }
        let mut f = self.codec.encode(&self.values).unwrap();
        self.e2e.protect(&mut f).unwrap();
        f
    }
}

fn inputs(db: &Database) -> Inputs {
    Inputs::new(db, &SignalMap::default(), TimeoutsConfig::default(), 0.2).unwrap()
}

#[test]
fn heading_and_wheel_encoders_unwrap_across_the_turn() {
    let db = db();
    let mut inp = inputs(&db);
    let mut yaw = Tx::new(&db, "IMU_YAW");
    let mut wheel = Tx::new(&db, "WHEEL_L_STATUS");
    let mut wheel_r = Tx::new(&db, "WHEEL_R_STATUS");
    // From 0.1 rad down across 0: the heading goes negative, not to 6.2 rad.
    let mut t = Duration::ZERO;
    for h in [0.1, 0.02, 6.25, 6.2] {
        t += Duration::from_millis(2);
        let kind = inp.on_frame(&yaw.frame(&[("HEADING", h)]), t, 0.0);
        assert_eq!(kind, FrameKind::Node);
    }
    let s = inp.snapshot(t);
    assert!(
        (s.meas.heading - (6.2 - TAU)).abs() < 1e-3,
        "{}",
        s.meas.heading
    );
    // The first heading is taken on the turn nearest the reference (here 2 turns up).
    let mut other = inputs(&db);
    let mut yaw2 = Tx::new(&db, "IMU_YAW");
    other.on_frame(&yaw2.frame(&[("HEADING", 6.2)]), t, 2.0 * TAU);
    let h = other.snapshot(t).meas.heading;
    assert!((h - (6.2 + TAU)).abs() < 1e-3, "{h}");
    // Encoders from 6.0 rad forward by 0.5 rad per frame: 2 turns later the distance is
    // r * 4 pi, not what the wrapped angle says.
    let mut pos: f64 = 6.0;
    for _ in 0..=(2.0 * TAU / 0.5) as usize {
        t += Duration::from_millis(2);
        // Encoder counts 0..4095 (the DBC's resolution).
        let p = f64::from((pos % TAU * 4096.0 / TAU).round() as u32 % 4096) * TAU / 4096.0;
        inp.on_frame(&wheel.frame(&[("WHEEL_POS", p)]), t, 0.0);
        inp.on_frame(&wheel_r.frame(&[("WHEEL_POS", p)]), t, 0.0);
        pos += 0.5;
    }
    let s = inp.snapshot(t);
    let turns = (2.0 * TAU / 0.5) as usize as f64 * 0.5;
    assert!(
        (s.distance - 0.2 * turns).abs() < 0.2 * 0.01,
        "{} vs {}",
        s.distance,
        0.2 * turns
    );
}

#[test]
fn only_a_good_tilt_frame_triggers_and_bad_crcs_make_the_imu_invalid() {
    let db = db();
    let mut inp = inputs(&db);
    let mut tilt = Tx::new(&db, "IMU_TILT");
    let mut yaw = Tx::new(&db, "IMU_YAW");
    let mut t = Duration::ZERO;
    for i in 0..5 {
        t += Duration::from_millis(2);
        inp.on_frame(&yaw.frame(&[("HEADING", 0.0)]), t, 0.0);
        let f = tilt.frame(&[("TILT", 0.001 * f64::from(i))]);
        assert_eq!(inp.on_frame(&f, t, 0.0), FrameKind::Trigger);
        assert_eq!(
            inp.on_frame(&f, t, 0.0),
            FrameKind::Node,
            "a repeat is no trigger"
        );
    }
    let s = inp.snapshot(t);
    assert_eq!(s.health.imu, Freshness::Fresh);
    assert!((s.meas.tilt - 0.004).abs() < 1e-9);
    assert_eq!(s.imu_age, Some(Duration::ZERO));
    for _ in 0..5 {
        t += Duration::from_millis(2);
        let mut f = tilt.frame(&[("TILT", 0.1)]);
        f.data_mut()[0] ^= 0xFF; // CHECKSUM
        assert_eq!(inp.on_frame(&f, t, 0.0), FrameKind::Node);
    }
    let s = inp.snapshot(t);
    assert_eq!(s.health.imu, Freshness::E2eInvalid);
    assert!(
        (s.meas.tilt - 0.004).abs() < 1e-9,
        "bad frames change nothing"
    );
    let c = inp.counters();
    assert_eq!(c.e2e_errors, 5);
    assert_eq!(c.timeouts, 1, "one transition to invalid");
    // Unrelated ids are counted as foreign.
    let other = CanFrame::new(CanId::standard(0x600).unwrap(), &[0; 8]).unwrap();
    assert_eq!(inp.on_frame(&other, t, 0.0), FrameKind::Foreign);
    assert_eq!(inp.counters().foreign, 1);
}

#[test]
fn silent_nodes_go_stale_after_their_timeout() {
    let db = db();
    let mut inp = inputs(&db);
    let mut ped = Tx::new(&db, "PEDALS");
    let t0 = Duration::from_millis(20);
    for i in 1..=5 {
        inp.on_frame(
            &ped.frame(&[("ACCEL_PEDAL", 0.5), ("SW_ESTOP", 1.0)]),
            t0 * i,
            0.0,
        );
    }
    let s = inp.snapshot(t0 * 5);
    assert_eq!(s.health.pedals, Freshness::Fresh);
    assert_eq!(s.pedals.accel, 0.5);
    assert_eq!(s.health.imu, Freshness::Missing);
    let late = t0 * 5
        + Duration::from_secs_f64(TimeoutsConfig::default().pedals_ms / 1000.0)
        + Duration::from_millis(1);
    let s = inp.snapshot(late);
    assert_eq!(s.health.pedals, Freshness::Stale);
    assert_eq!(s.pedals.accel, 0.0, "stale pedals drive nothing");
    assert!(s.pedals.estop, "a pressed e-stop is kept (fail safe)");
}

#[test]
fn an_imu_that_is_not_ok_is_unusable() {
    let db = db();
    for (status, label) in [(1.0, "INITIALISING"), (2.0, "DEGRADED"), (3.0, "FAULT")] {
        let mut inp = inputs(&db);
        let mut tilt = Tx::new(&db, "IMU_TILT");
        let mut yaw = Tx::new(&db, "IMU_YAW");
        let t = Duration::from_millis(2);
        inp.on_frame(&yaw.frame(&[("HEADING", 0.0)]), t, 0.0);
        inp.on_frame(&tilt.frame(&[("TILT", 0.001)]), t, 0.0);
        assert!(!inp.snapshot(t).health.imu_status_fault, "OK is usable");
        let t = t + Duration::from_millis(2);
        inp.on_frame(
            &tilt.frame(&[("TILT", 0.001), ("IMU_STATUS", status)]),
            t,
            0.0,
        );
        assert!(
            inp.snapshot(t).health.imu_status_fault,
            "{label} is not usable"
        );
        // Back to OK: usable again (the supervisor's recovery hold decides when to re-arm).
        let t = t + Duration::from_millis(2);
        inp.on_frame(&tilt.frame(&[("TILT", 0.001), ("IMU_STATUS", 0.0)]), t, 0.0);
        assert!(
            !inp.snapshot(t).health.imu_status_fault,
            "after {label}, OK again"
        );
        let t = t + Duration::from_millis(2);
        inp.on_frame(&yaw.frame(&[("IMU_STATUS", status)]), t, 0.0);
        assert!(
            inp.snapshot(t).health.imu_status_fault,
            "IMU_YAW {label} is not usable"
        );
    }
}

#[test]
fn a_non_finite_imu_value_is_unusable() {
    // wipcar.dbc's IMU signals are integers; another vehicle's DBC may carry floats, NaN
    // among them. Judged on the decoded values themselves.
    let db = db();
    let inp = inputs(&db);
    let latest = |tilt: f64| Latest {
        value: ImuTilt {
            status: ImuStatus::Ok,
            tilt,
            tilt_rate: 0.0,
            long_accel: 0.0,
        },
        received_at: Duration::ZERO,
        age: Duration::ZERO,
        valid: true,
    };
    let fresh = NodeFreshness {
        imu: Freshness::Fresh,
        wheels: [Freshness::Fresh; 2],
        pedals: Freshness::Fresh,
    };
    for (tilt, usable) in [(0.01, true), (f64::NAN, false), (f64::INFINITY, false)] {
        let v = NodeValues {
            tilt: Some(latest(tilt)),
            yaw: None,
            wheels: [None, None],
            pedals: None,
        };
        let h = inp.health(&v, fresh, &PedalValues::default());
        assert_eq!(h.imu_status_fault, !usable, "tilt {tilt}");
    }
}

#[test]
fn load_warnings_are_errors_only_in_mapped_messages() {
    let text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../dbc/wipcar.dbc")).unwrap();
    // An unmapped message with overlapping signals: the DBC loads and the mapping checks.
    let extra = "BO_ 1000 UNMAPPED: 8 IMU\n SG_ A : 0|8@1+ (1,0) [0|0] \"\" GATEWAY\n SG_ B : 4|8@1+ (1,0) [0|0] \"\" GATEWAY\n\n";
    let unmapped = text.replacen("BO_ 128 IMU_TILT:", &format!("{extra}BO_ 128 IMU_TILT:"), 1);
    let db = Database::from_str_with_origin(&unmapped, "x.dbc").unwrap();
    assert_eq!(db.warnings().count(), 1);
    check_mapping(&db, &SignalMap::default()).unwrap();
    // The same overlap in a mapped message: an error naming the line, message and signal.
    let sig = " SG_ TILT_SHADOW : 20|8@1+ (1,0) [0|0] \"\" GATEWAY\n";
    let (n, _) = text
        .lines()
        .enumerate()
        .find(|(_, l)| l.starts_with(" SG_ TILT :"))
        .unwrap();
    let mut lines: Vec<&str> = text.lines().collect();
    lines.insert(n + 1, sig.trim_end());
    let mapped = lines.join("\n");
    let db = Database::from_str_with_origin(&mapped, "y.dbc").unwrap();
    let e = check_mapping(&db, &SignalMap::default()).unwrap_err();
    let s = e.to_string();
    assert!(
        matches!(&e, MappingError::Warned { warning, .. }
            if warning.line == Some(n + 2) && warning.message == "IMU_TILT"
                && warning.signal.as_deref() == Some("TILT_SHADOW")),
        "{s}"
    );
    assert!(
        s.starts_with(&format!(
            "DBC y.dbc:{}: mapped message IMU_TILT, signal TILT_SHADOW",
            n + 2
        )),
        "{s}"
    );
    assert!(s.contains("overlaps signal TILT"), "{s}");
}
