//! One line of a `candump -l` log, parsed without allocating:
//! `(1436509052.249713) can0 123#DEADBEEF`, `... 1ABCDEF0##1<data>` (CAN FD, one hex digit of
//! flags), `... 123#R` (remote frame), optionally followed by a direction token (`R`/`T`).

use wipcar_dbc::CanId;

/// What a line carries.
#[derive(Debug, PartialEq, Eq)]
pub(crate) enum Payload {
    /// A data frame (classic or FD) of `len` bytes in the line's buffer.
    Data { len: usize, fd: bool },
    /// A remote frame (no data).
    Remote,
}

/// A parsed line; `t` and `bus` borrow the line's text.
#[derive(Debug, PartialEq, Eq)]
pub(crate) struct Line<'a> {
    /// The timestamp as written (seconds, a decimal number).
    pub(crate) t: &'a str,
    /// The interface name.
    pub(crate) bus: &'a str,
    /// The frame id.
    pub(crate) id: CanId,
    /// The payload kind; data bytes are in the `data` buffer passed to [`parse`].
    pub(crate) payload: Payload,
}

fn hex(c: u8) -> Option<u8> {
    match c {
        b'0'..=b'9' => Some(c - b'0'),
        b'a'..=b'f' => Some(c - b'a' + 10),
        b'A'..=b'F' => Some(c - b'A' + 10),
        _ => None,
    }
}

fn hex_u32(s: &[u8]) -> Option<u32> {
    s.iter()
        .try_fold(0u32, |acc, &c| Some(acc << 4 | u32::from(hex(c)?)))
}

/// Decodes hex pairs into `data`; returns the byte count.
fn hex_bytes(s: &[u8], data: &mut [u8; 64]) -> Result<usize, &'static str> {
    if !s.len().is_multiple_of(2) {
        return Err("odd number of hex digits in the data");
    }
    let n = s.len() / 2;
    if n > 64 {
        return Err("more than 64 data bytes");
    }
    for (k, pair) in s.chunks_exact(2).enumerate() {
        match (hex(pair[0]), hex(pair[1])) {
            (Some(a), Some(b)) => data[k] = a << 4 | b,
            _ => return Err("a data byte is not hex"),
        }
    }
    Ok(n)
}

/// True for a decimal number as candump writes timestamps (digits, one dot, digits).
fn is_timestamp(s: &str) -> bool {
    let mut parts = s.splitn(2, '.');
    let int = parts.next().unwrap_or("");
    let frac = parts.next();
    !int.is_empty()
        && int.bytes().all(|c| c.is_ascii_digit())
        && frac.is_none_or(|f| !f.is_empty() && f.bytes().all(|c| c.is_ascii_digit()))
}

/// Parses one line (without its newline); the data bytes go to `data`.
pub(crate) fn parse<'a>(line: &'a str, data: &mut [u8; 64]) -> Result<Line<'a>, &'static str> {
    let rest = line
        .strip_prefix('(')
        .ok_or("expected `(timestamp) interface ID#DATA`")?;
    let (t, rest) = rest.split_once(')').ok_or("no `)` after the timestamp")?;
    if !is_timestamp(t) {
        return Err("the timestamp is not a decimal number of seconds");
    }
    let mut tok = rest.split_ascii_whitespace();
    let bus = tok.next().ok_or("no interface name")?;
    let frame = tok.next().ok_or("no frame after the interface name")?;
    match tok.next() {
        None | Some("R") | Some("T") => {}
        Some(_) => return Err("unexpected text after the frame"),
    }
    if tok.next().is_some() {
        return Err("unexpected text after the frame");
    }
    let (id_text, body) = frame.split_once('#').ok_or("no `#` in the frame")?;
    let id_raw = hex_u32(id_text.as_bytes()).ok_or("the id is not hex")?;
    let id = match id_text.len() {
        3 if id_raw <= 0x7FF => CanId::Standard(id_raw as u16),
        8 if id_raw <= 0x1FFF_FFFF => CanId::Extended(id_raw),
        8 => return Err("error frames (id with CAN_ERR_FLAG) carry no message"),
        _ => return Err("the id must be 3 (standard) or 8 (extended) hex digits"),
    };
    let body = body.as_bytes();
    let payload = if let Some(fd) = body.strip_prefix(b"#") {
        let (&flags, hexdata) = fd.split_first().ok_or("no flags digit after `##`")?;
        hex(flags).ok_or("the FD flags digit is not hex")?;
        Payload::Data {
            len: hex_bytes(hexdata, data)?,
            fd: true,
        }
    } else if let Some(dlc) = body.strip_prefix(b"R") {
        if dlc.len() > 1 || dlc.first().is_some_and(|&c| hex(c).is_none()) {
            return Err("a remote frame's DLC must be one hex digit");
        }
        Payload::Remote
    } else {
        // Classic data, optionally with candump's `_<dlc>` suffix for DLCs 9..15.
        let (hexdata, _) = match body.iter().position(|&c| c == b'_') {
            Some(p) if body.len() == p + 2 && hex(body[p + 1]).is_some() => body.split_at(p),
            Some(_) => return Err("bad `_<dlc>` suffix"),
            None => (body, &b""[..]),
        };
        let len = hex_bytes(hexdata, data)?;
        if len > 8 {
            return Err(
                "more than 8 data bytes in a classic frame (FD frames are written ID##<flags><data>)",
            );
        }
        Payload::Data { len, fd: false }
    };
    Ok(Line {
        t,
        bus,
        id,
        payload,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn classic_fd_and_remote_lines() {
        let mut d = [0u8; 64];
        let l = parse("(1436509052.249713) can0 123#DEADBEEF", &mut d).unwrap();
        assert_eq!(
            (l.t, l.bus, l.id, &l.payload),
            (
                "1436509052.249713",
                "can0",
                CanId::Standard(0x123),
                &Payload::Data { len: 4, fd: false }
            )
        );
        assert_eq!(&d[..4], &[0xDE, 0xAD, 0xBE, 0xEF]);
        let fd = format!("(1.5) vcan1 1ABCDEF0##1{}", "A5".repeat(64));
        let l = parse(&fd, &mut d).unwrap();
        assert_eq!(l.id, CanId::Extended(0x1ABC_DEF0));
        assert_eq!(l.payload, Payload::Data { len: 64, fd: true });
        assert!(d.iter().all(|&b| b == 0xA5));
        let l = parse("(2.0) can0 7FF#R", &mut d).unwrap();
        assert_eq!(l.payload, Payload::Remote);
        let l = parse("(2.0) can0 001# T", &mut d).unwrap();
        assert_eq!(l.payload, Payload::Data { len: 0, fd: false });
        let l = parse("(2.0) can0 001#1122334455667788_C", &mut d).unwrap();
        assert_eq!(l.payload, Payload::Data { len: 8, fd: false });
    }

    #[test]
    fn malformed_lines_say_why() {
        let mut d = [0u8; 64];
        for (line, why) in [
            ("can0 123#00", "expected"),
            ("(1.0 can0 123#00", "no `)`"),
            ("(x) can0 123#00", "timestamp"),
            ("(1.0) can0", "no frame"),
            ("(1.0) can0 123", "no `#`"),
            ("(1.0) can0 12G#00", "not hex"),
            ("(1.0) can0 1234#00", "3 (standard) or 8"),
            ("(1.0) can0 800#00", "3 (standard) or 8"),
            ("(1.0) can0 20000001#00", "CAN_ERR_FLAG"),
            ("(1.0) can0 123#0", "odd number"),
            ("(1.0) can0 123#001122334455667788", "more than 8"),
            ("(1.0) can0 123##", "flags"),
            ("(1.0) can0 123##X00", "flags digit"),
            ("(1.0) can0 123#0Z", "not hex"),
            ("(1.0) can0 123#00 extra", "unexpected"),
        ] {
            let e = parse(line, &mut d).unwrap_err();
            assert!(e.contains(why), "{line}: {e}");
        }
    }
}
