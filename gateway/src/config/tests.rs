#![allow(clippy::unwrap_used)]
use std::path::{Path, PathBuf};

use super::*;

const MINIMAL: &str = "[bus]\ninterface = \"inproc\"\n[dbc]\npath = \"wipcar.dbc\"\n";

fn parse(text: &str) -> Result<GatewayConfig, ConfigError> {
    GatewayConfig::parse(text, Path::new("test.toml"))
}

#[test]
fn minimal_file_gets_the_defaults() {
    let cfg = parse(MINIMAL).unwrap();
    assert_eq!(cfg, GatewayConfig::new("inproc", "wipcar.dbc"));
    assert_eq!(cfg.control.rate_hz, 500.0);
    assert_eq!(cfg.period(), std::time::Duration::from_millis(2));
    assert_eq!(cfg.dbc.mapping.imu.tilt_message, "IMU_TILT");
    assert_eq!(cfg.dbc.mapping.imu.tilt, "TILT");
}

#[test]
fn example_file_parses_and_equals_the_defaults() {
    let text = include_str!("../../../config/gateway.example.toml");
    let cfg = parse(text).unwrap();
    let mut expected = GatewayConfig::new("can0", "../dbc/wipcar.dbc");
    expected.log.dir = Some(PathBuf::from("/var/log/wipcar-gateway"));
    assert_eq!(cfg, expected, "the example documents the defaults");
}

#[test]
fn unknown_key_is_named_with_its_table() {
    let err = parse(&format!("{MINIMAL}[limits]\ntorque_nmm = 3.0\n"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("limits.torque_nmm"), "{err}");
    assert!(err.contains("unknown field"), "{err}");
    assert!(err.contains("line 6"), "{err}");
    assert!(!err.contains('\n'), "one line: {err}");
}

#[test]
fn wrong_type_names_the_key() {
    let err = parse(&format!("{MINIMAL}[control]\nrate_hz = \"fast\"\n"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("control.rate_hz"), "{err}");
    assert!(!err.contains('\n'), "{err}");
}

#[test]
fn missing_required_key_is_named() {
    let err = parse("[bus]\ninterface = \"inproc\"\n")
        .unwrap_err()
        .to_string();
    assert!(err.contains("dbc"), "{err}");
    assert!(err.contains("missing"), "{err}");
}

#[test]
fn syntax_error_has_a_line() {
    let err = parse("[bus\ninterface = 1").unwrap_err().to_string();
    assert!(err.contains("line 1"), "{err}");
    assert!(!err.contains('\n'), "{err}");
}

#[test]
fn mapping_override_and_unknown_signal_key() {
    let cfg = parse(&format!(
        "{MINIMAL}[dbc.mapping.imu_tilt]\nmessage = \"IMU1\"\nsignals = {{ tilt = \"PITCH\" }}\n"
    ))
    .unwrap();
    assert_eq!(cfg.dbc.mapping.imu.tilt_message, "IMU1");
    assert_eq!(cfg.dbc.mapping.imu.tilt, "PITCH");
    assert_eq!(cfg.dbc.mapping.imu.tilt_rate, "TILT_RATE");
    let err = parse(&format!(
        "{MINIMAL}[dbc.mapping.imu_tilt]\nmessage = \"IMU1\"\nsignals = {{ tlt = \"PITCH\" }}\n"
    ))
    .unwrap_err()
    .to_string();
    assert!(err.contains("dbc.mapping.imu_tilt.signals"), "{err}");
    assert!(err.contains("tlt"), "{err}");
}

#[test]
fn range_checks_name_the_key_and_reason() {
    let cases = [
        (
            "[limits]\ntorque_nm = -1.0\n",
            "limits.torque_nm",
            "positive",
        ),
        (
            "[limits]\nfall_tilt_rad = 2.0\n",
            "limits.fall_tilt_rad",
            "pi/2",
        ),
        ("[control]\nrate_hz = 0.0\n", "control.rate_hz", "positive"),
        ("[control]\nrate_hz = 50000.0\n", "control.rate_hz", "10000"),
        (
            "[control]\ndeadline_slack = 1.5\n",
            "control.deadline_slack",
            "(0, 1]",
        ),
        (
            "[timeouts]\nimu_ms = 1.0\n",
            "timeouts.imu_ms",
            "shorter than one control period",
        ),
        (
            "[arming]\ntilt_window_rad = 0.7\n",
            "arming.tilt_window_rad",
            "inside",
        ),
        (
            "[realtime]\nfifo_priority = 0\n",
            "realtime.fifo_priority",
            "1..=99",
        ),
        (
            "[realtime]\ncpu_dma_latency_us = 3000000000\n",
            "realtime.cpu_dma_latency_us",
            "0..=2000000000",
        ),
        (
            "[realtime]\ncpu_dma_latency_us = -1\n",
            "realtime.cpu_dma_latency_us",
            "",
        ),
        (
            "[telemetry]\nmavlink = [\"udp:1.2.3.4\"]\n",
            "telemetry.mavlink[0]",
            "endpoint",
        ),
        (
            "[controller]\nkind = \"lqr\"\n",
            "controller.kind",
            "unknown variant",
        ),
        (
            "[telemetry]\ngcs_timeout_s = 0.1\n",
            "telemetry.gcs_timeout_s",
            "0.5..=60",
        ),
        (
            "[telemetry]\nlink_loss_action = \"land\"\n",
            "telemetry.link_loss_action",
            "unknown variant",
        ),
        (
            "[telemetry]\nkey = \"00\"\n",
            "telemetry.key",
            "unknown field",
        ),
    ];
    for (extra, key, reason) in cases {
        let err = parse(&format!("{MINIMAL}{extra}")).unwrap_err().to_string();
        assert!(err.contains(key), "{extra}: {err}");
        assert!(err.contains(reason), "{extra}: {err}");
        assert!(!err.contains('\n'), "{err}");
    }
}

#[test]
fn mapping_becomes_the_node_drivers_signal_map() {
    let d = parse(MINIMAL).unwrap().dbc.mapping;
    assert_eq!(
        d,
        wipcar_drivers::nodes::SignalMap::default(),
        "same defaults"
    );
    let cfg = parse(&format!(
        "{MINIMAL}[dbc.mapping.imu_yaw]\nmessage = \"IMU2\"\nsignals = {{ heading = \"YAW\" }}\n[dbc.mapping.wheel_right_cmd]\nmessage = \"WR_CMD\"\nsignals = {{ torque = \"TQ\" }}\n"
    ))
    .unwrap();
    let m = cfg.dbc.mapping;
    assert_eq!(m.imu.yaw_message, "IMU2");
    assert_eq!(m.imu.heading, "YAW");
    assert_eq!(m.wheel_right.command_message, "WR_CMD");
    assert_eq!(m.wheel_right.torque_req, "TQ");
    assert_eq!(m.wheel_right.status_message, "WHEEL_R_STATUS");
    let err = parse(&format!(
        "{MINIMAL}[dbc.mapping.imu_yaw]\nmessage = \"IMU_YAW\"\nsignals = {{ status = \"YAW_STATUS\" }}\n"
    ))
    .unwrap_err()
    .to_string();
    assert!(err.contains("dbc.mapping.imu_yaw.signals.status"), "{err}");
    assert!(err.contains("same signal"), "{err}");
}

#[test]
fn controller_preset_default_or_paper() {
    use crate::controllers::Preset;
    assert_eq!(parse(MINIMAL).unwrap().controller.preset, Preset::Default);
    let c = parse(&format!("{MINIMAL}[controller]\npreset = \"paper\"\n")).unwrap();
    assert_eq!(c.controller.preset, Preset::Paper);
    let err = parse(&format!("{MINIMAL}[controller]\npreset = \"papr\"\n")).unwrap_err();
    assert!(err.to_string().contains("controller.preset"), "{err}");
}

#[test]
fn telemetry_system_id_and_uid() {
    let d = parse(MINIMAL).unwrap().telemetry;
    assert_eq!((d.system_id, d.uid), (1, None));
    let c = parse(&format!(
        "{MINIMAL}[telemetry]\nsystem_id = 7\nuid = 1234567\n"
    ))
    .unwrap();
    assert_eq!((c.telemetry.system_id, c.telemetry.uid), (7, Some(1234567)));
    for (text, key) in [
        ("system_id = 0", "telemetry.system_id"),
        ("system_id = 256", "telemetry.system_id"),
        ("uid = 0", "telemetry.uid"),
        ("uid = -3", "telemetry.uid"),
    ] {
        let err = parse(&format!("{MINIMAL}[telemetry]\n{text}\n")).unwrap_err();
        assert!(err.to_string().contains(key), "{text}: {err}");
    }
}

#[test]
fn telemetry_signing_and_link_loss_keys() {
    let cfg = parse(&format!(
        "{MINIMAL}[telemetry]\nkey_file = \"/etc/wipcar/mavlink.key\"\ngcs_timeout_s = 5.5\nlink_loss_action = \"disarm\"\n"
    ))
    .unwrap();
    assert_eq!(
        cfg.telemetry.key_file,
        Some(PathBuf::from("/etc/wipcar/mavlink.key"))
    );
    assert_eq!(cfg.telemetry.gcs_timeout_s, 5.5);
    assert_eq!(cfg.telemetry.link_loss_action, LinkLossAction::Disarm);
    let d = parse(MINIMAL).unwrap().telemetry;
    assert_eq!(
        (d.key_file, d.gcs_timeout_s, d.link_loss_action),
        (None, 3.0, LinkLossAction::ZeroSpeed)
    );
    for (text, want) in [
        ("report", LinkLossAction::Report),
        ("zero-speed", LinkLossAction::ZeroSpeed),
    ] {
        let c = parse(&format!(
            "{MINIMAL}[telemetry]\nlink_loss_action = \"{text}\"\n"
        ))
        .unwrap();
        assert_eq!(c.telemetry.link_loss_action, want);
    }
}

#[test]
fn load_resolves_paths_relative_to_the_file() {
    let dir = std::env::temp_dir().join(format!("wipcar-gw-cfg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("gw.toml");
    std::fs::write(
        &file,
        format!(
            "{MINIMAL}[log]\ndir = \"logs\"\n[telemetry]\nkey_file = \"keys/mav.key\"\nparams_file = \"params.txt\"\n"
        ),
    )
    .unwrap();
    let cfg = GatewayConfig::load(&file).unwrap();
    assert_eq!(cfg.dbc.path, dir.join("wipcar.dbc"));
    assert_eq!(cfg.log.dir, Some(dir.join("logs")));
    assert_eq!(cfg.telemetry.key_file, Some(dir.join("keys/mav.key")));
    assert_eq!(cfg.telemetry.params_file, Some(dir.join("params.txt")));
    let missing = GatewayConfig::load(&dir.join("nope.toml"))
        .unwrap_err()
        .to_string();
    assert!(
        missing.contains("nope.toml") && missing.contains("cannot read"),
        "{missing}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
#[test]
fn mapping_serialises_under_its_keys_and_reads_back() {
    let mut cfg = parse(MINIMAL).unwrap();
    cfg.dbc.mapping.wheel_left.torque_req = "TQ_L".into();
    let table = toml::Table::try_from(&cfg).unwrap();
    let tq = &table["dbc"]["mapping"]["wheel_left_cmd"]["signals"]["torque"];
    assert_eq!(tq.as_str(), Some("TQ_L"));
    let back: GatewayConfig = table.try_into().unwrap();
    assert_eq!(back, cfg);
    let err = parse(&format!(
        "{MINIMAL}[dbc.mapping.imu_tlt]\nmessage = \"X\"\n"
    ))
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("imu_tlt") && err.contains("dbc.mapping"),
        "{err}"
    );
}

#[test]
fn clock_source_is_monotonic_unless_set_and_bus_needs_a_shared_bus() {
    assert_eq!(parse(MINIMAL).unwrap().clock.source, ClockSource::Monotonic);
    let tcp = "[bus]\ninterface = \"tcp://127.0.0.1:29536\"\n[dbc]\npath = \"wipcar.dbc\"\n";
    let cfg = parse(&format!("{tcp}[clock]\nsource = \"bus\"\n")).unwrap();
    assert_eq!(cfg.clock.source, ClockSource::Bus);
    let err = parse(&format!("{MINIMAL}[clock]\nsource = \"bus\"\n"))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("clock.source") && err.contains("inproc"),
        "{err}"
    );
    let err = parse(&format!("{MINIMAL}[clock]\nsource = \"gps\"\n"))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("clock.source") && err.contains("monotonic"),
        "{err}"
    );
}
