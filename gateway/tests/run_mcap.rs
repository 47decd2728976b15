//! run.mcap of a lockstep demo, read back with the `mcap` crate: one `/can/raw` message per
//! can.log line (the same frames in order, at the lines' times), one `/controller` and one
//! `/truth` per run.csv row at the row's time, every message JSON with a JSON Schema, the
//! decoded channels named after the DBC's messages with its units in their schemas, and the
//! supervisor's transitions and a fault with its cause. (tests/python/mcap_check.py validates
//! every message against its schema with jsonschema.)
#![allow(clippy::unwrap_used)]

mod common;

use std::collections::BTreeMap;

use wipcar_controller::ControllerKind;
use wipcar_gateway::lab::demo;
use wipcar_gateway::lab::lockstep_demo::{LockstepOptions, run_lockstep};
use wipcar_sim_ecu::scenario::Scenario;

struct Msg {
    topic: String,
    schema_title: String,
    log_time: u64,
    json: serde_json::Value,
}

fn read(path: &std::path::Path) -> Vec<Msg> {
    let bytes = std::fs::read(path).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            assert_eq!(m.channel.message_encoding, "json", "{}", m.channel.topic);
            let schema = m.channel.schema.as_ref().unwrap();
            assert_eq!(schema.encoding, "jsonschema", "{}", m.channel.topic);
            let s: serde_json::Value = serde_json::from_slice(&schema.data).unwrap();
            Msg {
                topic: m.channel.topic.clone(),
                schema_title: s["title"].as_str().unwrap().to_string(),
                log_time: m.log_time,
                json: serde_json::from_slice(&m.data)
                    .unwrap_or_else(|e| panic!("{}: not JSON: {e}", m.channel.topic)),
            }
        })
        .collect()
}

fn run(scenario: &str, name: &str, seconds: f64) -> (std::path::PathBuf, Vec<Msg>) {
    let s = Scenario::from_path(common::root().join(scenario)).unwrap();
    let db = demo::load_dbc(Some(&common::root().join("dbc/wipcar.dbc"))).unwrap();
    let cfg = demo::demo_config(&s, "inproc", ControllerKind::NeuralAdaptive);
    let out = common::dir("run-mcap", name);
    let opts = LockstepOptions {
        duration_s: Some(seconds),
        ..LockstepOptions::unpaced(out.clone())
    };
    let r = run_lockstep(&s, &db, &cfg, &opts, None).unwrap();
    assert!(r.files.contains(&out.join("run.mcap")), "{:?}", r.files);
    let msgs = read(&out.join("run.mcap"));
    (out, msgs)
}

#[test]
fn run_mcap_holds_every_frame_and_cycle_on_the_run_clock() {
    let (out, msgs) = run("scenarios/paper.toml", "paper", 2.0);
    let can_log = std::fs::read_to_string(out.join("can.log")).unwrap();
    let lines: Vec<&str> = can_log.lines().collect();
    let raw: Vec<&Msg> = msgs.iter().filter(|m| m.topic == "/can/raw").collect();
    assert_eq!(raw.len(), lines.len());
    for (m, line) in raw.iter().zip(&lines) {
        // "(0000000001.234567) can0 080#0A1B..."
        let mut parts = line.split_whitespace();
        let t: f64 = parts
            .next()
            .unwrap()
            .trim_matches(['(', ')'])
            .parse()
            .unwrap();
        let (id, data) = parts.nth(1).unwrap().split_once('#').unwrap();
        assert_eq!(m.json["id"], u32::from_str_radix(id, 16).unwrap(), "{line}");
        assert_eq!(m.json["data"], data.to_lowercase(), "{line}");
        assert!(
            (m.log_time as f64 / 1e9 - t).abs() < 1e-6,
            "{line}: {}",
            m.log_time
        );
    }
    let csv = std::fs::read_to_string(out.join("run.csv")).unwrap();
    let rows: Vec<Vec<&str>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    let mut controller: Vec<&Msg> = msgs.iter().filter(|m| m.topic == "/controller").collect();
    let mut truth: Vec<&Msg> = msgs.iter().filter(|m| m.topic == "/truth").collect();
    controller.sort_by_key(|m| m.log_time);
    truth.sort_by_key(|m| m.log_time);
    assert_eq!(controller.len(), rows.len());
    assert_eq!(truth.len(), rows.len());
    assert!(rows.len() > 900, "2 s at 500 Hz: {}", rows.len());
    for ((c, tr), row) in controller.iter().zip(&truth).zip(&rows) {
        let t: f64 = row[0].parse().unwrap();
        assert!(
            (c.log_time as f64 / 1e9 - t).abs() < 1e-4,
            "{t} {}",
            c.log_time
        );
        assert_eq!(c.log_time, tr.log_time);
        assert_eq!(c.json["state"], row[1]);
        // (serde_json's default float parsing can be one ulp off the shortest text.)
        let close = |a: f64, b: f64| (a - b).abs() <= 4.0 * f64::EPSILON * a.abs().max(b.abs());
        let true_tilt: f64 = row[12].parse().unwrap();
        assert!(
            close(tr.json["tilt"].as_f64().unwrap(), true_tilt),
            "{row:?}"
        );
        let cmd_left: f64 = row[16].parse().unwrap();
        let sent = c.json["torque_limited_left"].as_f64().unwrap();
        assert!(close(sent, cmd_left), "{row:?}");
    }
    // Armed cycles carry the controller's internals and its torques before the limits.
    let armed = controller
        .iter()
        .find(|m| m.json["state"] == "armed" && m.json["weight_norm_tilt"].as_f64().unwrap() > 0.0)
        .expect("an armed cycle with adapted weights");
    assert!(
        armed.json["torque_commanded_left"]
            .as_f64()
            .unwrap()
            .is_finite()
    );
    // One decoded channel per DBC message on the bus, its schema from the DBC.
    let mut per_topic: BTreeMap<&str, (usize, &str)> = BTreeMap::new();
    for m in &msgs {
        per_topic.entry(&m.topic).or_insert((0, &m.schema_title)).0 += 1;
    }
    for name in [
        "IMU_TILT",
        "IMU_YAW",
        "WHEEL_L_CMD",
        "WHEEL_R_STATUS",
        "GW_STATE",
        "PEDALS",
    ] {
        let (n, title) = per_topic[format!("/can/{name}").as_str()];
        assert!(n > 0, "{name}");
        assert_eq!(title, format!("wipcar.dbc.{name}"));
    }
    let decoded: usize = per_topic
        .iter()
        .filter(|(t, _)| t.starts_with("/can/") && **t != "/can/raw")
        .map(|(_, (n, _))| n)
        .sum();
    assert_eq!(decoded, raw.len(), "every frame of wipcar.dbc decoded once");
    let tilt = msgs.iter().find(|m| m.topic == "/can/IMU_TILT").unwrap();
    assert!(tilt.json["TILT"].is_number(), "{}", tilt.json);
    // The supervisor's first state and its arming.
    let sup: Vec<&Msg> = msgs.iter().filter(|m| m.topic == "/supervisor").collect();
    assert!(
        sup.iter().any(|m| m.json["transition_to"] == "armed"),
        "{:?}",
        sup.iter().map(|m| &m.json).collect::<Vec<_>>()
    );
}

#[test]
fn a_fault_is_on_supervisor_with_its_cause() {
    let (_, msgs) = run("scenarios/faults-imu-silence.toml", "imu-silence", 14.0);
    let faults: Vec<&serde_json::Value> = msgs
        .iter()
        .filter(|m| m.topic == "/supervisor" && !m.json["fault_cause"].is_null())
        .map(|m| &m.json)
        .collect();
    assert!(
        faults
            .iter()
            .any(|f| f["fault_cause"] == "imu_timeout" && f["state"] == "fault"),
        "{faults:?}"
    );
}

#[test]
fn a_bad_foxglove_address_or_a_port_in_use_is_one_line() {
    let out = common::dir("run-mcap", "bad-addr");
    let o = out.to_str().unwrap();
    for bad in ["127.0.0.1", "127.0.0.1:70000", ":8765"] {
        let (code, _, err) =
            common::gateway(None, &["demo", "--fast", "--foxglove", bad, "--out", o]);
        assert_eq!(code, 2, "{bad}: {err}");
        let line = err.trim_end();
        assert!(!line.contains('\n'), "{line}");
        assert!(line.contains(&format!("--foxglove {bad}: ")), "{line}");
    }
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap().to_string();
    let (code, _, err) = common::gateway(
        None,
        &[
            "demo",
            "--fast",
            "--duration",
            "0.1",
            "--foxglove",
            &addr,
            "--out",
            o,
        ],
    );
    assert_eq!(code, 2, "{err}");
    let line = err.trim_end();
    assert!(line.starts_with("wipcar-gateway: error: "), "{line}");
    assert!(!line.contains('\n'), "{line}");
    assert!(
        line.contains(&format!("--foxglove {addr}: ")) && line.contains("in use"),
        "{line}"
    );
}

/// telemetry.tlog's frames: (timestamp µs, message id, system id, sequence) per record.
fn tlog_frames(path: &std::path::Path) -> Vec<(u64, u32, u64, u64)> {
    let b = std::fs::read(path).unwrap();
    let mut out = Vec::new();
    let mut pos = 0;
    while pos < b.len() {
        let t = u64::from_be_bytes(b[pos..pos + 8].try_into().unwrap());
        let f = &b[pos + 8..];
        let (len, id, sys, seq) = match f[0] {
            0xFD => {
                let signed = if f[2] & 1 != 0 { 13 } else { 0 };
                let id = u32::from(f[7]) | u32::from(f[8]) << 8 | u32::from(f[9]) << 16;
                (12 + usize::from(f[1]) + signed, id, f[5], f[4])
            }
            0xFE => (8 + usize::from(f[1]), u32::from(f[5]), f[3], f[2]),
            x => panic!("tlog record at {pos}: magic {x:#x}"),
        };
        out.push((t, id, u64::from(sys), u64::from(seq)));
        pos += 8 + len;
    }
    out
}

#[test]
fn the_demos_mavlink_is_on_mavlink_channels_packet_for_packet() {
    let s = Scenario::from_path(common::root().join("scenarios/paper.toml")).unwrap();
    let db = demo::load_dbc(Some(&common::root().join("dbc/wipcar.dbc"))).unwrap();
    let cfg = demo::demo_config(&s, "inproc", ControllerKind::NeuralAdaptive);
    let out = common::dir("run-mcap", "mavlink");
    let opts = LockstepOptions {
        duration_s: Some(3.0),
        ..LockstepOptions::unpaced(out.clone())
    };
    wipcar_gateway::lab::demo_cmd::fast(&s, &db, &cfg, &opts).unwrap();
    let tlog = tlog_frames(&out.join("telemetry.tlog"));
    let msgs = read(&out.join("run.mcap"));
    let mav: Vec<&Msg> = msgs
        .iter()
        .filter(|m| m.topic.starts_with("/mavlink/"))
        .collect();
    assert!(tlog.len() > 30, "3 s of telemetry: {}", tlog.len());
    assert_eq!(mav.len(), tlog.len());
    let offset = tlog[0].0 as i128 * 1000 - i128::from(mav[0].log_time);
    for (m, (t_us, id, sys, seq)) in mav.iter().zip(&tlog) {
        assert_eq!(m.json["msg_id"], *id, "{}", m.topic);
        assert_eq!(m.json["system_id"], *sys);
        assert_eq!(m.json["sequence"], *seq);
        assert_eq!(m.json["direction"], "to_gcs");
        assert_eq!(m.schema_title, format!("mavlink.common.{}", &m.topic[9..]));
        // One time axis: the tlog's stamps are the run's clock plus the run's Unix start.
        let d = *t_us as i128 * 1000 - i128::from(m.log_time) - offset;
        assert!(d.abs() < 1000, "{}: {d} ns off", m.topic);
    }
    let hb: Vec<&&Msg> = mav
        .iter()
        .filter(|m| m.topic == "/mavlink/HEARTBEAT")
        .collect();
    assert_eq!(hb.len(), tlog.iter().filter(|f| f.1 == 0).count());
    assert!(hb.len() >= 3, "HEARTBEAT at 1 Hz over 3 s: {}", hb.len());
    assert!(
        hb[0].json["message"]["mavtype"]["type"].is_string(),
        "{}",
        hb[0].json
    );
    assert!(
        mav.iter()
            .any(|m| m.topic == "/mavlink/ATTITUDE" && m.json["message"]["pitch"].is_number()),
        "ATTITUDE with its fields"
    );
}

/// A run.mcap that cannot be written (here /dev/full: every write fails with ENOSPC) ends the
/// file, not the run: the run goes to its end with its other outputs whole, the failure is
/// reported once, not once per message, and the command fails with one line naming the file
/// and the error. (Before, the library's warning per failed message fed the recorder's own
/// /log, and the run never ended.)
#[test]
fn a_run_mcap_that_cannot_be_written_fails_the_command_once_by_name() {
    let out = common::dir("run-mcap", "dev-full");
    std::os::unix::fs::symlink("/dev/full", out.join("run.mcap")).unwrap();
    let o = out.to_str().unwrap();
    let (code, _, err) = common::gateway(None, &["demo", "--fast", "--duration", "5", "--out", o]);
    assert_ne!(code, 0, "{err}");
    let last = err.trim_end().lines().last().unwrap_or("");
    assert!(
        last.starts_with("wipcar-gateway: error: ")
            && last.contains("run.mcap")
            && last.contains("No space left on device"),
        "{err}"
    );
    let warnings = err.matches("the rest of the run is not in it").count();
    assert_eq!(warnings, 1, "reported once: {err}");
    assert!(err.lines().count() < 20, "not a line per message: {err}");
    let s = common::summary(&out);
    assert_eq!(s["timing"]["cycles"], 2501, "the run went to its end: {s}");
    let can_log = std::fs::read_to_string(out.join("can.log")).unwrap();
    let frames = s["bus"]["frames_rx"].as_u64().unwrap() + s["bus"]["frames_tx"].as_u64().unwrap();
    assert_eq!(can_log.lines().count() as u64, frames, "can.log whole");
}

/// A study's run (no bus) as run.mcap: one `/controller` and one `/truth` per row at the row's
/// time, the controller's internals in `/controller`, the supervisor armed from the first row
/// and in FAULT by `tilt_limit` from the row where the vehicle fell; no bus messages.
#[test]
fn a_study_run_with_a_fall_in_run_mcap() {
    use wipcar_gateway::lab::study::{Row, outputs::write_run_mcap};
    let rows: Vec<Row> = (0..10)
        .map(|k| {
            let mut r = Row {
                t: f64::from(k) * 0.002,
                fell: k >= 7,
                ..Row::default()
            };
            r.internals.weight_norm_heading = f64::from(k);
            r.internals.filtered_error_tilt = -0.5 * f64::from(k);
            r.truth.tilt = 0.01 * f64::from(k);
            r
        })
        .collect();
    let path = common::dir("run-mcap", "study").join("run.mcap");
    let db = demo::load_dbc(None).unwrap();
    write_run_mcap(&path, &rows, &db).unwrap();
    let msgs = read(&path);
    let on = |topic: &str| msgs.iter().filter(|m| m.topic == topic).collect::<Vec<_>>();
    let ctl = on("/controller");
    assert_eq!(ctl.len(), rows.len());
    for (m, r) in ctl.iter().zip(&rows) {
        assert_eq!(m.log_time, (r.t * 1e9).round() as u64);
        assert_eq!(
            m.json["weight_norm_heading"],
            r.internals.weight_norm_heading
        );
        assert_eq!(
            m.json["filtered_error_tilt"],
            r.internals.filtered_error_tilt
        );
        assert_eq!(m.json["state"], if r.fell { "fault" } else { "armed" });
    }
    let truth = on("/truth");
    assert_eq!(truth.len(), rows.len());
    assert_eq!(truth[9].json["tilt"], 0.09);
    let sup = on("/supervisor");
    assert_eq!(sup.len(), 2, "the first state, then the fall");
    assert_eq!(sup[0].json["state"], "armed");
    assert_eq!(sup[1].json["fault_cause"], "tilt_limit");
    assert_eq!(sup[1].json["transition_from"], "armed");
    assert_eq!(sup[1].json["transition_to"], "fault");
    assert_eq!(sup[1].log_time, 14_000_000);
    assert!(
        msgs.iter().all(|m| !m.topic.starts_with("/can/")),
        "an offline run has no frames"
    );
}
