//! `vcan_echo`: the minimal SocketCAN echo that the vcan VM harness measures the gateway against.
//!
//! It reads each frame with the request id on a SocketCAN interface and writes one frame back at
//! once, with the reply id and the same payload: one blocking read and one blocking write on a raw
//! CAN socket, nothing else. Under QEMU's software emulation absolute latencies mean little; the
//! ratio of the gateway's IMU-frame-to-torque-frame latency to this program's request-to-reply
//! latency, both taken from the same independent `candump` log, does (see docs/vcan-vm.md).
//!
//! ```text
//! vcan_echo [IFACE] [--rx-id HEX] [--tx-id HEX] [--count N]
//! ```
//! Defaults: `vcan0`, request id `0x7F0`, reply id `0x7F1`, run until killed. It prints
//! `vcan_echo: ready on IFACE` on stdout once the socket is bound and filtered, and at exit the
//! number of frames echoed.

use std::error::Error;
use std::io::Write;
use std::process::ExitCode;

use socketcan::{CanFilter, CanFrame, CanSocket, EmbeddedFrame, Socket, SocketOptions, StandardId};

/// Command-line options.
#[derive(Debug)]
struct Options {
    iface: String,
    rx_id: u16,
    tx_id: u16,
    count: Option<u64>,
}

fn parse_id(flag: &str, value: Option<String>) -> Result<u16, String> {
    let value = value.ok_or_else(|| format!("{flag} needs a value"))?;
    let digits = value.trim_start_matches("0x").trim_start_matches("0X");
    let id = u16::from_str_radix(digits, 16)
        .map_err(|e| format!("{flag} {value}: not a hexadecimal CAN id ({e})"))?;
    if id > 0x7FF {
        return Err(format!("{flag} {value}: not a standard (11-bit) CAN id"));
    }
    Ok(id)
}

fn parse_args(mut args: impl Iterator<Item = String>) -> Result<Options, String> {
    let mut options = Options {
        iface: "vcan0".to_owned(),
        rx_id: 0x7F0,
        tx_id: 0x7F1,
        count: None,
    };
    let mut iface_given = false;
    while let Some(arg) = args.next() {
        match arg.as_str() {
            "--rx-id" => options.rx_id = parse_id("--rx-id", args.next())?,
            "--tx-id" => options.tx_id = parse_id("--tx-id", args.next())?,
            "--count" => {
                let value = args.next().ok_or("--count needs a value")?;
                options.count = Some(
                    value
                        .parse()
                        .map_err(|e| format!("--count {value}: not a frame count ({e})"))?,
                );
            }
            "-h" | "--help" => {
                return Err(
                    "usage: vcan_echo [IFACE] [--rx-id HEX] [--tx-id HEX] [--count N]".into(),
                );
            }
            other if other.starts_with('-') => return Err(format!("unknown option {other}")),
            other if !iface_given => {
                options.iface = other.to_owned();
                iface_given = true;
            }
            other => return Err(format!("unexpected argument {other}")),
        }
    }
    if options.rx_id == options.tx_id {
        return Err(format!(
            "--rx-id and --tx-id are both {:#05X}: the echo would answer itself",
            options.rx_id
        ));
    }
    Ok(options)
}

fn run(options: &Options) -> Result<u64, Box<dyn Error>> {
    let socket = CanSocket::open(&options.iface)
        .map_err(|e| format!("cannot open SocketCAN interface {}: {e}", options.iface))?;
    socket
        .set_filters(&[CanFilter::new(u32::from(options.rx_id), 0x7FF)])
        .map_err(|e| format!("cannot set the kernel filter on {}: {e}", options.iface))?;
    let tx_id = StandardId::new(options.tx_id).ok_or("reply id out of range")?;
    {
        let mut stdout = std::io::stdout().lock();
        writeln!(stdout, "vcan_echo: ready on {}", options.iface)?;
        stdout.flush()?;
    }
    let mut echoed = 0_u64;
    while options.count.is_none_or(|n| echoed < n) {
        let request = socket
            .read_frame()
            .map_err(|e| format!("read on {}: {e}", options.iface))?;
        let CanFrame::Data(request) = request else {
            continue;
        };
        let reply = CanFrame::new(tx_id, request.data()).ok_or("reply frame construction")?;
        socket
            .write_frame(&reply)
            .map_err(|e| format!("write on {}: {e}", options.iface))?;
        echoed += 1;
    }
    Ok(echoed)
}

fn main() -> ExitCode {
    let options = match parse_args(std::env::args().skip(1)) {
        Ok(options) => options,
        Err(message) => {
            eprintln!("vcan_echo: {message}");
            return ExitCode::from(2);
        }
    };
    match run(&options) {
        Ok(echoed) => {
            println!("vcan_echo: echoed {echoed} frames");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("vcan_echo: {e}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(list: &[&str]) -> impl Iterator<Item = String> {
        list.iter()
            .map(|s| (*s).to_owned())
            .collect::<Vec<_>>()
            .into_iter()
    }

    #[test]
    fn defaults_and_overrides() {
        let o = parse_args(args(&[])).expect("defaults");
        assert_eq!(
            (o.iface.as_str(), o.rx_id, o.tx_id, o.count),
            ("vcan0", 0x7F0, 0x7F1, None)
        );
        let o = parse_args(args(&[
            "vcan1", "--rx-id", "0x100", "--tx-id", "101", "--count", "5",
        ]))
        .expect("overrides");
        assert_eq!(
            (o.iface.as_str(), o.rx_id, o.tx_id, o.count),
            ("vcan1", 0x100, 0x101, Some(5))
        );
    }

    #[test]
    fn bad_input_is_named() {
        let e = parse_args(args(&["--rx-id", "0x800"])).expect_err("11-bit only");
        assert!(e.contains("--rx-id 0x800"), "{e}");
        let e = parse_args(args(&["--tx-id", "zz"])).expect_err("not hex");
        assert!(e.contains("--tx-id zz"), "{e}");
        let e = parse_args(args(&["--rx-id", "7f1"])).expect_err("same ids");
        assert!(e.contains("answer itself"), "{e}");
        let e = parse_args(args(&["vcan0", "vcan1"])).expect_err("two interfaces");
        assert!(e.contains("vcan1"), "{e}");
    }
}
