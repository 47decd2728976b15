//! The scenario parser: every shipped file loads, and every kind of bad input is refused with an
//! error that names the file, the key and the reason.
#![allow(clippy::unwrap_used)]

use std::path::PathBuf;

use wipcar_sim_ecu::scenario::{FaultKind, Node, Row, Scenario, ScenarioError};

fn scenarios_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../scenarios")
}

/// The paper scenario's text, for tests that change one line of it.
fn paper_text() -> String {
    std::fs::read_to_string(scenarios_dir().join("paper.toml")).unwrap()
}

fn err(text: &str) -> ScenarioError {
    match Scenario::from_toml(text, "scenarios/x.toml") {
        Ok(s) => panic!("expected an error, got {s:?}"),
        Err(e) => e,
    }
}

#[test]
fn the_paper_scenario_has_the_papers_values() {
    let s = Scenario::from_path(scenarios_dir().join("paper.toml")).unwrap();
    assert_eq!(s, Scenario::paper().unwrap());
    assert_eq!(s.name, "paper");
    assert_eq!(s.duration_s, 30.0);
    assert_eq!(s.seed, 1);
    assert_eq!(s.vehicle.payload_mass, 50.0);
    assert_eq!(s.vehicle.body_inertia, 2.5);
    assert_eq!(s.initial.heading, -0.2);
    assert_eq!(s.initial.tilt, std::f64::consts::PI / 18.0);
    assert_eq!(s.initial.speed, 0.1);
    assert_eq!(s.reference.heading_rate, 0.2);
    assert_eq!(s.noise.ratio, 0.05);
    assert_eq!(s.disturbance.len(), 2);
    // 1.0 sin(t) on the heading row, 1.0 cos(t) on the forward row.
    for t in [0.0, 0.4, 2.0, 17.0] {
        let d = s.disturbance_at(t);
        assert!((d[0] - t.sin()).abs() < 1e-12);
        assert!((d[1] - t.cos()).abs() < 1e-12);
        assert_eq!(d[2], 0.0);
    }
    let r = s.reference_at(10.0);
    assert!((r.heading - 2.0).abs() < 1e-12);
    assert_eq!(r.heading_dot, 0.2);
    assert_eq!(r.tilt, 0.0);
    assert!(s.fault.is_empty() && s.pedals.is_empty());
    // Extensions keep their documented defaults.
    assert_eq!(s.motors.rated_torque, 200.0);
    assert_eq!(s.sim.plant_rate_hz, 1000);
}

#[test]
fn every_shipped_scenario_loads_and_each_fault_kind_has_one() {
    let mut kinds = Vec::new();
    let mut count = 0;
    for entry in std::fs::read_dir(scenarios_dir()).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) != Some("toml") {
            continue;
        }
        let s = Scenario::from_path(&path).unwrap_or_else(|e| panic!("{e}"));
        count += 1;
        let stem = path.file_stem().unwrap().to_str().unwrap().to_string();
        assert_eq!(s.name, stem, "name matches the file name");
        for f in &s.fault {
            assert!(f.kind.allowed_nodes().contains(&f.node()));
            assert_eq!(stem, format!("faults-{}", f.kind.name().replace('_', "-")));
            kinds.push(f.kind);
        }
    }
    assert!(count >= 11, "{count} scenario files");
    for k in [
        FaultKind::ImuSilence,
        FaultKind::WheelSilence,
        FaultKind::BadCrc,
        FaultKind::CounterJump,
        FaultKind::StuckImu,
        FaultKind::MotorFault,
        FaultKind::FrameDelay,
    ] {
        assert!(kinds.contains(&k), "no scenario for {k}");
    }
}

#[test]
fn a_minimal_file_gets_the_documented_defaults() {
    let s = Scenario::from_toml("name = \"m\"\nduration_s = 10.0\n", "m.toml").unwrap();
    assert_eq!(s.seed, 1);
    assert_eq!(s.settle_s, 5.0);
    assert_eq!(
        s.vehicle,
        wipcar_sim_ecu::dynamics::VehicleParams::default()
    );
    assert_eq!(s.initial, wipcar_sim_ecu::dynamics::State::default());
    assert!(s.noise.is_zero());
}

#[test]
fn settle_after_the_end_is_refused() {
    let e = err("name = \"m\"\nduration_s = 2.0\nsettle_s = 3.0\n");
    assert_eq!(
        e.to_string(),
        "scenarios/x.toml: settle_s: must be less than duration_s (2), got 3"
    );
}

#[test]
fn out_of_range_values_name_the_key() {
    let text = paper_text().replace("payload_mass = 50.0", "payload_mass = -3.0");
    assert_eq!(
        err(&text).to_string(),
        "scenarios/x.toml: vehicle.payload_mass: must be > 0, got -3"
    );
    let text = paper_text().replace("ratio = 0.05", "ratio = 1.5");
    assert_eq!(
        err(&text).to_string(),
        "scenarios/x.toml: noise.ratio: must be within [0, 1], got 1.5"
    );
    let text = paper_text().replace("tilt = 0.17453292519943295", "tilt = 2.0");
    let e = err(&text);
    assert_eq!(e.key(), Some("initial.tilt"));
    assert!(e.to_string().contains("(-pi/2, pi/2)"), "{e}");
    let text = paper_text().replace(
        "amplitude = 1.0\nfrequency = 1.0\nphase = 1.57",
        "amplitude = -1.0\nfrequency = 1.0\nphase = 1.57",
    );
    assert_eq!(err(&text).key(), Some("disturbance[1].amplitude"));
    let text = paper_text().replace("wheel_radius = 0.5", "wheel_radius = nan");
    assert_eq!(
        err(&text).to_string(),
        "scenarios/x.toml: vehicle.wheel_radius: must be a finite number, got NaN"
    );
}

#[test]
fn unknown_keys_are_refused_at_every_level() {
    let e = err(&format!("colour = \"red\"\n{}", paper_text()));
    assert_eq!(e.key(), Some("colour"), "{e}");
    assert!(e.to_string().contains("unknown key"), "{e}");

    let text = paper_text().replace("gravity = 9.81", "gravity = 9.81\npayload = 3.0");
    let e = err(&text);
    assert_eq!(e.key(), Some("vehicle.payload"), "{e}");
    assert!(
        e.to_string()
            .starts_with("scenarios/x.toml: vehicle.payload: unknown key"),
        "{e}"
    );
    assert!(e.to_string().contains("(line "), "{e}");

    let text = paper_text().replace("speed = 0.1", "speed = 0.1\nsped = 0.2");
    assert_eq!(err(&text).key(), Some("initial.sped"));

    let text = paper_text().replace("phase = 0.0", "phase = 0.0\nphse = 1.0");
    assert_eq!(err(&text).key(), Some("disturbance[0].phse"));

    let text = format!(
        "{}\n[[fault]]\nt = 1.0\nkind = \"imu_silence\"\nduration = 1.0\nnodes = \"imu\"\n",
        paper_text()
    );
    assert_eq!(err(&text).key(), Some("fault[0].nodes"));
}

#[test]
fn missing_required_keys_are_refused() {
    let e = err("duration_s = 3.0\n");
    assert_eq!(e.key(), Some("name"), "{e}");
    assert!(e.to_string().contains("missing required key"), "{e}");
    let e = err(
        "name = \"x\"\nduration_s = 3.0\nsettle_s = 1.0\n[[disturbance]]\nrow = \"tilt\"\namplitude = 1.0\n",
    );
    assert_eq!(e.key(), Some("disturbance[0].frequency"), "{e}");
    let e = err(
        "name = \"x\"\nduration_s = 3.0\nsettle_s = 1.0\n[[fault]]\nt = 1.0\nkind = \"bad_crc\"\nduration = 0.1\n",
    );
    assert_eq!(e.key(), Some("fault[0].node"), "{e}");
    let e = err(
        "name = \"x\"\nduration_s = 3.0\nsettle_s = 1.0\n[[fault]]\nt = 1.0\nkind = \"frame_delay\"\nduration = 0.1\nnode = \"imu\"\n",
    );
    assert_eq!(
        e.to_string(),
        "scenarios/x.toml: fault[0].delay_s: missing required key for frame_delay"
    );
}

#[test]
fn wrong_types_and_unknown_names_are_refused() {
    let text = paper_text().replace("payload_mass = 50.0", "payload_mass = \"heavy\"");
    let e = err(&text);
    assert_eq!(e.key(), Some("vehicle.payload_mass"), "{e}");
    assert!(e.to_string().contains("invalid type"), "{e}");

    let text = paper_text().replace("row = \"heading\"", "row = \"sideways\"");
    let e = err(&text);
    assert_eq!(e.key(), Some("disturbance[0].row"), "{e}");
    assert!(e.to_string().contains("sideways"), "{e}");

    let base =
        "name = \"x\"\nduration_s = 3.0\nsettle_s = 1.0\n[[fault]]\nt = 1.0\nduration = 0.1\n";
    let e = err(&format!("{base}kind = \"gremlins\"\nnode = \"imu\"\n"));
    assert_eq!(e.key(), Some("fault[0].kind"), "{e}");
    assert!(
        e.to_string().contains("imu_silence"),
        "lists the kinds: {e}"
    );
    let e = err(&format!("{base}kind = \"bad_crc\"\nnode = \"gps\"\n"));
    assert_eq!(e.key(), Some("fault[0].node"), "{e}");
}

#[test]
fn syntax_errors_name_the_line() {
    let e = err("name = \"x\"\nduration_s = = 3\n");
    let s = e.to_string();
    assert!(s.starts_with("scenarios/x.toml: "), "{s}");
    assert!(s.contains("(line 2)"), "{s}");
    assert!(!s.contains('\n'), "one line: {s}");
}

#[test]
fn fault_rules_are_checked() {
    let base = "name = \"x\"\nduration_s = 3.0\nsettle_s = 1.0\n[[fault]]\n";
    let cases = [
        (
            "t = 1.0\nkind = \"motor_fault\"\nduration = 0.1\nnode = \"imu\"\n",
            "fault[0].node",
            "motor_fault cannot be injected on imu",
        ),
        (
            "t = 5.0\nkind = \"imu_silence\"\nduration = 0.1\n",
            "fault[0].t",
            "after the end of the run",
        ),
        (
            "t = 1.0\nkind = \"imu_silence\"\nduration = 0.0\n",
            "fault[0].duration",
            "must be > 0 for imu_silence",
        ),
        (
            "t = 1.0\nkind = \"bad_crc\"\nduration = 0.1\nnode = \"imu\"\ndelay_s = 0.1\n",
            "fault[0].delay_s",
            "only frame_delay",
        ),
        (
            "t = 1.0\nkind = \"counter_jump\"\nduration = 0.1\nnode = \"imu\"\njump = 15\n",
            "fault[0].jump",
            "[2, 14]",
        ),
        (
            "t = 1.0\nkind = \"frame_delay\"\nduration = 0.1\nnode = \"imu\"\ndelay_s = 0.0\n",
            "fault[0].delay_s",
            "must be > 0",
        ),
        (
            "t = 1.0\nkind = \"stuck_imu\"\nduration = 0.1\nbit = \"encoder\"\n",
            "fault[0].bit",
            "only motor_fault",
        ),
        (
            "t = -1.0\nkind = \"stuck_imu\"\nduration = 0.1\n",
            "fault[0].t",
            "must be >= 0",
        ),
    ];
    for (body, key, reason) in cases {
        let e = err(&format!("{base}{body}"));
        assert_eq!(e.key(), Some(key), "{body}: {e}");
        assert!(e.to_string().contains(reason), "{body}: {e}");
    }
    // A fault whose kind implies the node gets it filled in.
    let s = Scenario::from_toml(
        &format!("{base}t = 1.0\nkind = \"stuck_imu\"\nduration = 0.1\n"),
        "ok.toml",
    )
    .unwrap();
    assert_eq!(s.fault[0].node, Some(Node::Imu));
}

#[test]
fn pedal_and_extension_rules_are_checked() {
    let base = "name = \"x\"\nduration_s = 3.0\nsettle_s = 1.0\n";
    let cases = [
        ("[[pedals]]\nt = 1.0\naccel = 1.2\n", "pedals[0].accel"),
        ("[[pedals]]\nt = 1.0\n[[pedals]]\nt = 0.5\n", "pedals[1].t"),
        ("[[pedals]]\nt = 1.0\nseat = 0.3\n", "pedals[0].seat"),
        ("[motors]\nrated_torque = 400.0\n", "motors.rated_torque"),
        ("[motors]\nwatchdog_s = 0.0\n", "motors.watchdog_s"),
        ("[sim]\nplant_rate_hz = 3000\n", "sim.plant_rate_hz"),
        ("[sim]\nplant_rate_hz = 500\n", "sim.plant_rate_hz"),
        ("[reference]\ntilt = 1.0\n", "reference.tilt"),
        (
            "[reference]\nheading_frequency = -1.0\n",
            "reference.heading_frequency",
        ),
    ];
    for (body, key) in cases {
        let e = err(&format!("{base}{body}"));
        assert_eq!(e.key(), Some(key), "{body}: {e}");
    }
    let s = Scenario::from_toml(
        &format!("{base}[sim]\nplant_rate_hz = 4000\n[[pedals]]\nt = 1.0\naccel = 0.5\n"),
        "ok.toml",
    )
    .unwrap();
    assert_eq!(s.sim.plant_step_ns(), 250_000);
    assert_eq!(s.pedals_at(2.0).accel, 0.5);
    assert_eq!(s.pedals_at(0.5).accel, 0.0);
}

#[test]
fn unreadable_files_name_the_file() {
    let e = Scenario::from_path("/nonexistent/dir/s.toml").unwrap_err();
    assert!(
        e.to_string()
            .starts_with("/nonexistent/dir/s.toml: cannot read"),
        "{e}"
    );
}

#[test]
fn rows_index_the_dynamics() {
    assert_eq!(Row::Heading.index(), 0);
    assert_eq!(Row::Forward.index(), 1);
    assert_eq!(Row::Tilt.index(), 2);
}
