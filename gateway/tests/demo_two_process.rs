//! `wipcar-gateway demo --bus tcp://127.0.0.1:0`: the simulated vehicle as a second process
//! (the wipcar-sim-ecu binary beside the gateway's, built with the workspace). Its standard
//! output is kept in `sim/stdout.txt` (the `listening` line and the closing `done` line) and
//! listed with the files; `--sim-cpu` reaches it as `--cpu`. Nothing here asserts timing (the
//! 20 s real-time acceptance runs alone in CI stage 60).
#![allow(clippy::unwrap_used)]

use std::process::Command;

mod common;
use common::{dir, exe};

#[test]
fn the_vehicle_process_keeps_its_output_and_gets_the_sim_cpu() {
    let sim = std::path::Path::new(exe()).with_file_name("wipcar-sim-ecu");
    assert!(
        sim.exists(),
        "{} is missing: build the workspace (cargo build --workspace) before this test",
        sim.display()
    );
    let cpu = wipcar_drivers::rt::allowed_cpus().unwrap()[0].to_string();
    let d = dir("twoproc", "sim-cpu");
    let out = d.join("out");
    let res = Command::new(exe())
        .args([
            "demo",
            "--clock",
            "wall",
            "--bus",
            "tcp://127.0.0.1:0",
            "--duration",
            "1.5",
        ])
        .args([
            "--mavlink",
            "udpout:127.0.0.1:9",
            "--sim-cpu",
            &cpu,
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&res.stdout);
    assert!(
        res.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&res.stderr)
    );
    let sim_out = std::fs::read_to_string(out.join("sim/stdout.txt")).unwrap();
    assert!(
        sim_out.starts_with("listening tcp://127.0.0.1:"),
        "{sim_out}"
    );
    let done = sim_out
        .lines()
        .find(|l| l.starts_with("done t="))
        .unwrap_or_else(|| panic!("no done line: {sim_out}"));
    assert!(done.contains(&format!(" cpu={cpu} ")), "{done}");
    assert!(stdout.contains("sim/stdout.txt"), "listed: {stdout}");
    std::fs::remove_dir_all(&d).unwrap();
}
