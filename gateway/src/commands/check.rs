//! `wipcar-gateway check --config FILE`: the configuration, the DBC and the mapping, the
//! controller, that the bus exists and is up, and that every MAVLink endpoint can be opened,
//! without sending a frame.

use std::path::Path;
use std::time::Duration;

use anyhow::{Result, anyhow, bail};
use wipcar_drivers::BusAddr;

use crate::config::ClockSource;

/// Checks the configuration at `path` and prints what it found.
pub fn check(path: &Path) -> Result<()> {
    let (cfg, db) = super::load_config(path)?;
    let ctrl = super::build_controller(&cfg)?;
    let bus = check_bus(&cfg.bus.interface)?;
    let links = check_mavlink(&cfg.telemetry.mavlink)?;
    println!("config {}: ok", path.display());
    println!(
        "dbc {}: ok ({} messages, mapping complete)",
        cfg.dbc.path.display(),
        db.messages().len()
    );
    // How each mapped message is protected, after `[dbc.e2e]` (load_config checked that
    // every one has a usable layout or none).
    let mut seen = Vec::new();
    for m in crate::config::mapping::messages(&cfg.dbc.mapping) {
        if seen.contains(&m.message) {
            continue;
        }
        let codec = db.message(&m.message)?;
        match wipcar_dbc::E2eLayout::protection(codec)? {
            Some(l) => println!(
                "e2e {}: {} (Data ID 0x{:04X})",
                m.message,
                l.profile(),
                l.data_id()
            ),
            None => println!("e2e {}: none (no CRC or counter)", m.message),
        }
        seen.push(m.message);
    }
    println!("controller {}: ok", ctrl.name());
    println!(
        "clock {}{}",
        cfg.clock.source,
        match cfg.clock.source {
            ClockSource::Monotonic => " (the vehicle's)",
            ClockSource::Bus =>
                " (simulated time from SIM_CLOCK on the bus: arms only in lockstep with wipcar-sim-ecu --clock lockstep)",
        }
    );
    println!("bus {bus}");
    for l in links {
        println!("mavlink {l}: can be opened");
    }
    Ok(())
}

/// Whether every MAVLink endpoint can be opened as `run` opens it (a listening address on this
/// machine and free, a serial device that exists), without sending anything; the error is the
/// one `run` would stop with.
fn check_mavlink(endpoints: &[String]) -> Result<Vec<String>> {
    endpoints
        .iter()
        .map(|text| {
            let ep = crate::mavlink::Endpoint::parse(text)
                .map_err(|e| anyhow!("telemetry.mavlink: {e}"))?;
            crate::mavlink::link::probe(&ep).map_err(|e| anyhow!("telemetry.mavlink: {e}"))?;
            Ok(ep.to_string())
        })
        .collect()
}

/// Whether the bus exists and is up, without sending a frame.
fn check_bus(addr: &str) -> Result<String> {
    let parsed: BusAddr = addr.parse().map_err(|e| anyhow!("bus.interface: {e}"))?;
    match parsed {
        BusAddr::Inproc => Ok("inproc (in-process bus: nothing to check)".into()),
        BusAddr::SocketCan { iface } => {
            let dir = Path::new("/sys/class/net").join(&iface);
            if !dir.exists() {
                bail!(
                    "bus.interface: no network interface {iface} (bring it up: ip link set {iface} type can bitrate 500000 && ip link set {iface} up)"
                );
            }
            let flags = std::fs::read_to_string(dir.join("flags")).unwrap_or_default();
            let flags = u32::from_str_radix(flags.trim().trim_start_matches("0x"), 16).unwrap_or(0);
            if flags & 1 == 0 {
                bail!("bus.interface: {iface} exists but is down (ip link set {iface} up)");
            }
            Ok(format!("{iface} is up"))
        }
        BusAddr::Socketcand { host, port, .. } => {
            let addr = format!("{host}:{port}");
            std::net::TcpStream::connect_timeout(
                &addr
                    .parse()
                    .or_else(|_| {
                        use std::net::ToSocketAddrs;
                        addr.to_socket_addrs()
                            .ok()
                            .and_then(|mut a| a.next())
                            .ok_or(())
                    })
                    .map_err(|()| anyhow!("bus.interface: cannot resolve {addr}"))?,
                Duration::from_secs(2),
            )
            .map_err(|e| anyhow!("bus.interface: socketcand server {addr} unreachable: {e}"))?;
            Ok(format!("socketcand server {addr} reachable"))
        }
    }
}
