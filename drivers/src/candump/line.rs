//! One log line: its parts, and parsing and writing it (the format is in the module above).

use std::time::Duration;

use wipcar_dbc::{CanFrame, CanId, FdFlags, MAX_FD_LEN};

/// `CAN_ERR_FLAG` in a logged id: the line is an error frame.
pub const ERR_FLAG: u32 = 0x2000_0000;

/// What a log line carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogFrame {
    /// A data frame (what replay sends).
    Data(CanFrame),
    /// A remote frame (id, requested length): kept for completeness, not replayed.
    Remote {
        /// The identifier.
        id: CanId,
        /// The requested length.
        dlc: u8,
    },
    /// An error frame (class bits without `CAN_ERR_FLAG`, data): not replayed.
    Error {
        /// Error class (`linux/can/error.h`).
        class: u32,
        /// The error frame's data bytes.
        data: [u8; 8],
    },
}

/// One line of a log.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogEntry {
    /// The logged time (wall clock seconds for candump, any epoch for logs written here).
    pub timestamp: Duration,
    /// The interface name.
    pub iface: String,
    /// The frame.
    pub frame: LogFrame,
    /// The direction flag if the line had one (`'R'` received, `'T'` transmitted).
    pub direction: Option<char>,
}

fn hex_val(b: u8) -> Option<u8> {
    match b {
        b'0'..=b'9' => Some(b - b'0'),
        b'a'..=b'f' => Some(b - b'a' + 10),
        b'A'..=b'F' => Some(b - b'A' + 10),
        _ => None,
    }
}

fn parse_timestamp(tok: &str) -> Result<Duration, String> {
    let inner = tok
        .strip_prefix('(')
        .and_then(|t| t.strip_suffix(')'))
        .ok_or_else(|| format!("timestamp {tok:?} is not (SECS.USECS)"))?;
    let (secs, frac) = inner
        .split_once('.')
        .ok_or_else(|| format!("timestamp {tok:?} has no fractional part"))?;
    let bad = || format!("timestamp {tok:?} is not (SECS.USECS)");
    if secs.is_empty() || frac.is_empty() || frac.len() > 9 {
        return Err(bad());
    }
    if !secs.bytes().all(|b| b.is_ascii_digit()) || !frac.bytes().all(|b| b.is_ascii_digit()) {
        return Err(bad());
    }
    let secs: u64 = secs.parse().map_err(|_| bad())?;
    let mut nanos = 0u32;
    for (i, d) in frac.bytes().enumerate() {
        nanos += u32::from(d - b'0') * 10u32.pow(8 - i as u32);
    }
    Ok(Duration::new(secs, nanos))
}

fn parse_frame(tok: &str) -> Result<LogFrame, String> {
    let (id_s, rest) = tok
        .split_once('#')
        .ok_or_else(|| format!("frame {tok:?} has no '#'"))?;
    if id_s.is_empty() || !id_s.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(format!("CAN id {id_s:?} is not hex"));
    }
    let raw = u32::from_str_radix(id_s, 16).map_err(|_| format!("CAN id {id_s:?} is not hex"))?;
    let mut error_class = None;
    let id = match id_s.len() {
        3 => CanId::standard(raw as u16)
            .map_err(|_| format!("standard CAN id {id_s} is above 7FF"))?,
        8 if raw & ERR_FLAG != 0 => {
            error_class = Some(raw & !ERR_FLAG & 0x1FFF_FFFF);
            CanId::Extended(0)
        }
        8 => {
            CanId::extended(raw).map_err(|_| format!("extended CAN id {id_s} is above 1FFFFFFF"))?
        }
        n => {
            return Err(format!(
                "CAN id {id_s:?} has {n} digits: 3 (standard) or 8 (extended) expected"
            ));
        }
    };
    if let Some(fd) = rest.strip_prefix('#') {
        return parse_fd(tok, id, error_class, fd);
    }
    // Remote frame: `R` with an optional length digit.
    if let Some(r) = rest.strip_prefix('R').or_else(|| rest.strip_prefix('r')) {
        let dlc = match r.as_bytes() {
            [] => 0,
            [d] if d.is_ascii_digit() && *d <= b'8' => d - b'0',
            _ => {
                return Err(format!(
                    "remote frame {tok:?}: length must be one digit 0..8"
                ));
            }
        };
        return Ok(LogFrame::Remote { id, dlc });
    }
    // Optional `_L` raw DLC suffix (len8_dlc): ignored for classic 8-byte frames.
    let data_s = match rest.split_once('_') {
        Some((d, dlc)) if dlc.len() == 1 && dlc.as_bytes()[0].is_ascii_hexdigit() => d,
        Some(_) => return Err(format!("frame {tok:?}: bad '_' DLC suffix")),
        None => rest,
    };
    let mut data = [0u8; MAX_FD_LEN];
    let len = parse_data(tok, data_s, &mut data[..8])?;
    if let Some(class) = error_class {
        let mut bytes = [0u8; 8];
        bytes.copy_from_slice(&data[..8]);
        return Ok(LogFrame::Error { class, data: bytes });
    }
    CanFrame::new(id, &data[..len])
        .map(LogFrame::Data)
        .map_err(|e| e.to_string())
}

/// The rest of a CAN FD frame after `ID##`: the flags digit and the data.
fn parse_fd(
    tok: &str,
    id: CanId,
    error_class: Option<u32>,
    rest: &str,
) -> Result<LogFrame, String> {
    if error_class.is_some() {
        return Err(format!("frame {tok:?}: an error frame cannot be CAN FD"));
    }
    let (flags, data_s) = match rest.as_bytes().first() {
        Some(&f) => (
            hex_val(f).ok_or_else(|| format!("frame {tok:?}: the FD flags digit is not hex"))?,
            &rest[1..],
        ),
        None => return Err(format!("frame {tok:?}: no FD flags digit after '##'")),
    };
    let mut data = [0u8; MAX_FD_LEN];
    let len = parse_data(tok, data_s, &mut data)?;
    CanFrame::new_fd(id, &data[..len], FdFlags::from_bits(flags))
        .map(LogFrame::Data)
        .map_err(|e| format!("frame {tok:?}: {e}"))
}

/// Hex byte pairs (with optional `.` between bytes) into `out`; returns their count, refusing
/// more than `out` holds.
fn parse_data(tok: &str, data_s: &str, out: &mut [u8]) -> Result<usize, String> {
    let mut len = 0usize;
    let mut hi: Option<u8> = None;
    for b in data_s.bytes() {
        if b == b'.' {
            if hi.is_some() {
                return Err(format!("frame {tok:?}: '.' inside a byte"));
            }
            continue;
        }
        let v = hex_val(b).ok_or_else(|| format!("frame {tok:?}: data is not hex"))?;
        match hi.take() {
            None => hi = Some(v),
            Some(h) => {
                let Some(slot) = out.get_mut(len) else {
                    return Err(format!("frame {tok:?}: more than {} data bytes", out.len()));
                };
                *slot = (h << 4) | v;
                len += 1;
            }
        }
    }
    if hi.is_some() {
        return Err(format!(
            "frame {tok:?}: odd number of hex digits in the data"
        ));
    }
    Ok(len)
}

/// Parse one line. `Ok(None)` for a blank line.
pub fn parse_line(line: &str) -> Result<Option<LogEntry>, String> {
    let mut toks = line.split_ascii_whitespace();
    let Some(ts) = toks.next() else {
        return Ok(None);
    };
    let timestamp = parse_timestamp(ts)?;
    let iface = toks.next().ok_or("missing interface name")?;
    let frame = parse_frame(toks.next().ok_or("missing ID#DATA")?)?;
    let direction = match toks.next() {
        None => None,
        Some("R") => Some('R'),
        Some("T") => Some('T'),
        Some(other) => {
            return Err(format!(
                "unexpected {other:?} after the frame (only R or T)"
            ));
        }
    };
    if let Some(extra) = toks.next() {
        return Err(format!("unexpected {extra:?} at the end of the line"));
    }
    Ok(Some(LogEntry {
        timestamp,
        iface: iface.to_string(),
        frame,
        direction,
    }))
}

/// Upper-case hex digits of candump's ids and payloads.
const HEX_UPPER: &[u8; 16] = b"0123456789ABCDEF";

/// Appends `v` in upper-case hex, zero-padded to at least `min_digits` (candump's ids), as
/// `{v:0min_digitsX}` writes it.
fn push_hex(out: &mut String, v: u32, min_digits: u32) {
    let digits = (u32::BITS - v.leading_zeros()).div_ceil(4).max(min_digits);
    for k in (0..digits).rev() {
        out.push(char::from(HEX_UPPER[((v >> (4 * k)) & 15) as usize]));
    }
}

/// Append one log line (with `\n`) for a data frame: `(SECONDS.MICROS) IFACE ID#DATA` for a
/// classic frame, `ID##FDATA` for a CAN FD frame (`F` its flags digit), the id as three hex
/// digits (standard) or eight (extended), as [`CanId`]'s `Display` writes it.
///
/// Written digit by digit rather than through `write!`: a recorder writes one line per frame
/// on the bus (about 3,000 a second live, 100,000 in a 30 s `--fast` demo), and the
/// formatting machinery was most of its thread's time.
pub fn format_line(out: &mut String, timestamp: Duration, iface: &str, frame: &CanFrame) {
    out.push('(');
    out.push_str(itoa::Buffer::new().format(timestamp.as_secs()));
    out.push('.');
    let micros = timestamp.subsec_micros();
    let mut div = 100_000;
    while div > 0 {
        out.push(char::from(b'0' + ((micros / div) % 10) as u8));
        div /= 10;
    }
    out.push_str(") ");
    out.push_str(iface);
    out.push(' ');
    match frame.id() {
        CanId::Standard(id) => push_hex(out, u32::from(id), 3),
        CanId::Extended(id) => push_hex(out, id, 8),
    }
    out.push('#');
    if let Some(flags) = frame.fd_flags() {
        out.push('#');
        out.push(char::from(HEX_UPPER[usize::from(flags.bits())]));
    }
    for &b in frame.data() {
        out.push(char::from(HEX_UPPER[usize::from(b >> 4)]));
        out.push(char::from(HEX_UPPER[usize::from(b & 15)]));
    }
    out.push('\n');
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::candump::read_log;

    #[test]
    fn ids_are_written_as_their_display_writes_them_even_out_of_range() {
        // A standard id is a public u16: one past 11 bits keeps all its digits, as
        // `{:03X}` does, rather than being cut to three.
        for id in [
            CanId::Standard(0x7),
            CanId::Standard(0x7FF),
            CanId::Standard(0x1ABC),
            CanId::Extended(0x1),
            CanId::Extended(0x1FFF_FFFF),
        ] {
            let f = CanFrame::new(id, &[0xAB]).unwrap();
            let mut s = String::new();
            format_line(&mut s, Duration::new(3, 4_000), "can0", &f);
            assert_eq!(s, format!("(3.000004) can0 {id}#AB\n"));
        }
    }

    #[test]
    fn lines_from_can_utils_parse() {
        let e = parse_line("(1700000000.123456) can0 080#0011223344556677")
            .unwrap()
            .unwrap();
        assert_eq!(e.timestamp, Duration::new(1_700_000_000, 123_456_000));
        assert_eq!(e.iface, "can0");
        assert_eq!(
            e.frame,
            LogFrame::Data(
                CanFrame::new(
                    CanId::Standard(0x80),
                    &[0, 0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x77]
                )
                .unwrap()
            )
        );
        assert_eq!(e.direction, None);
        let e = parse_line("(0.000001) vcan0 1ABCDEF0# T").unwrap().unwrap();
        assert_eq!(
            e.frame,
            LogFrame::Data(CanFrame::new(CanId::Extended(0x1ABC_DEF0), &[]).unwrap())
        );
        assert_eq!(e.direction, Some('T'));
        let e = parse_line("(1.5) vcan0 123#11.22.33 R").unwrap().unwrap();
        assert_eq!(
            e.frame,
            LogFrame::Data(CanFrame::new(CanId::Standard(0x123), &[0x11, 0x22, 0x33]).unwrap())
        );
        assert_eq!(e.direction, Some('R'));
        assert_eq!(
            parse_line("(1.000000) can0 123#R4").unwrap().unwrap().frame,
            LogFrame::Remote {
                id: CanId::Standard(0x123),
                dlc: 4
            }
        );
        assert_eq!(
            parse_line("(1.000000) can0 20000040#0000000000000000")
                .unwrap()
                .unwrap()
                .frame,
            LogFrame::Error {
                class: 0x40,
                data: [0; 8]
            }
        );
        assert_eq!(
            parse_line("(1.000000) can0 123#1122334455667788_9")
                .unwrap()
                .unwrap()
                .frame,
            LogFrame::Data(
                CanFrame::new(
                    CanId::Standard(0x123),
                    &[0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x77, 0x88]
                )
                .unwrap()
            )
        );
        assert_eq!(parse_line("   ").unwrap(), None);
    }

    #[test]
    fn bad_lines_say_what_is_wrong() {
        for (line, why) in [
            ("1.0 can0 123#00", "(SECS.USECS)"),
            ("(1) can0 123#00", "fractional"),
            ("(1.0)", "interface"),
            ("(1.0) can0", "ID#DATA"),
            ("(1.0) can0 123", "no '#'"),
            ("(1.0) can0 123##011223", "odd number"),
            ("(1.0) can0 123##", "no FD flags digit"),
            ("(1.0) can0 123##G00", "flags digit is not hex"),
            ("(1.0) can0 123##1001122334455667788", "not a CAN FD length"),
            ("(1.0) can0 20000040##100", "error frame cannot be CAN FD"),
            ("(1.0) can0 12#00", "2 digits"),
            ("(1.0) can0 800#00", "above 7FF"),
            ("(1.0) can0 123#001", "odd number"),
            ("(1.0) can0 123#0011223344556677AA", "more than 8"),
            ("(1.0) can0 123#zz", "not hex"),
            ("(1.0) can0 123#00 X", "only R or T"),
            ("(1.0) can0 123#00 R extra", "end of the line"),
        ] {
            let e = parse_line(line).expect_err(line);
            assert!(e.contains(why), "{line}: {e}");
        }
        let e = read_log(
            &b"(1.0) can0 123#00\r\n(1.0) can0 1\xff3#00\n"[..],
            "bin.log",
        )
        .expect_err("not text");
        assert_eq!(e.to_string(), "bin.log:2: line is not UTF-8 text");
        let text = "(1.0) can0 123#00\n\n(1.1) can0 123#0\n";
        let e = read_log(text.as_bytes(), "demo.log").expect_err("line 3 is bad");
        assert_eq!(
            e.to_string(),
            "demo.log:3: frame \"123#0\": odd number of hex digits in the data"
        );
    }

    #[test]
    fn written_lines_read_back() {
        let frames = [
            CanFrame::new(
                CanId::Standard(0x80),
                &[0, 0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x77],
            )
            .unwrap(),
            CanFrame::new(CanId::Extended(0x1FFF_FFFF), &[]).unwrap(),
            CanFrame::new(CanId::Standard(0), &[0xFF]).unwrap(),
            CanFrame::new_fd(
                CanId::Standard(0x7A1),
                &[0xA5; 64],
                FdFlags {
                    brs: true,
                    esi: false,
                },
            )
            .unwrap(),
            CanFrame::new_fd(
                CanId::Extended(0x18DA_F110),
                &[1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12],
                FdFlags {
                    brs: false,
                    esi: true,
                },
            )
            .unwrap(),
            CanFrame::new_fd(CanId::Standard(1), &[7; 8], FdFlags::default()).unwrap(),
        ];
        let mut s = String::new();
        for (i, f) in frames.iter().enumerate() {
            format_line(
                &mut s,
                Duration::new(1_700_000_000, 123_456_789) + Duration::from_millis(i as u64),
                "can0",
                f,
            );
        }
        assert!(
            s.starts_with("(1700000000.123456) can0 080#0011223344556677\n"),
            "{s}"
        );
        assert!(
            s.contains(&format!(") can0 7A1##1{}\n", "A5".repeat(64))),
            "{s}"
        );
        assert!(
            s.contains(") can0 18DAF110##20102030405060708090A0B0C\n"),
            "{s}"
        );
        assert!(s.contains(") can0 001##00707070707070707\n"), "{s}");
        let back = read_log(s.as_bytes(), "<mem>").unwrap();
        assert_eq!(back.len(), frames.len());
        for (e, f) in back.iter().zip(frames) {
            assert_eq!(e.frame, LogFrame::Data(f));
        }
        assert_eq!(back[2].timestamp, Duration::new(1_700_000_000, 125_456_000));
    }
}
