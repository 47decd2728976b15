//! `wipcar-dbc decode --dbc FILE [LOG]`: candump log in, one JSON object per frame out.
//!
//! The frames decode with [`MessageCodec::decode_bytes_active`] (cantools' semantics: only the
//! active signals of a multiplexed message, value-table signals as raw numbers, a frame that
//! does not decode gets an `"error"`); data longer than the message is cut to its length, as
//! cantools' `decode_message` does by default. Buffered input and output, one reused line
//! buffer, and per message the JSON keys built once: nothing is allocated per frame.

use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Read, Write};
use std::path::Path;

use anyhow::{Context, bail};
use wipcar_dbc::{Database, MessageCodec};

use crate::candump::{self, Payload};

/// Buffer sizes of the input and the output.
const IO_BUFFER: usize = 1 << 20;

/// A message's codec and the JSON text that does not change from frame to frame.
struct Plan<'a> {
    codec: &'a MessageCodec,
    /// `"message":"NAME","signals":{`
    head: Vec<u8>,
    /// `"SIGNAL":` of each signal, DBC order.
    keys: Vec<Vec<u8>>,
}

/// Writes `s` as a JSON string.
fn json_str(out: &mut Vec<u8>, s: &str) {
    out.push(b'"');
    for c in s.chars() {
        match c {
            '"' => out.extend_from_slice(b"\\\""),
            '\\' => out.extend_from_slice(b"\\\\"),
            c if u32::from(c) < 0x20 => {
                let _ = write!(out, "\\u{:04x}", u32::from(c));
            }
            c => {
                let mut b = [0u8; 4];
                out.extend_from_slice(c.encode_utf8(&mut b).as_bytes());
            }
        }
    }
    out.push(b'"');
}

/// Writes a physical value as a JSON number: integers below 2^53 without a fraction, others
/// in the shortest form that reads back to the same double; NaN and infinities (float
/// signals) as `null`, which JSON has no number for.
fn json_f64(out: &mut Vec<u8>, v: f64) {
    if !v.is_finite() {
        out.extend_from_slice(b"null");
    } else if v.fract() == 0.0 && v.abs() < 9_007_199_254_740_992.0 {
        let mut b = itoa::Buffer::new();
        out.extend_from_slice(b.format(v as i64).as_bytes());
    } else {
        // The shortest form that reads back to the same double, with an exponent for large
        // and small magnitudes (`1e300`, `1.5e-7`): valid JSON numbers.
        let mut b = zmij::Buffer::new();
        out.extend_from_slice(b.format_finite(v).as_bytes());
    }
}

fn plans(db: &Database) -> Vec<Plan<'_>> {
    db.messages()
        .iter()
        .map(|codec| {
            let mut head = b"\"message\":".to_vec();
            json_str(&mut head, codec.name());
            head.extend_from_slice(b",\"signals\":{");
            let keys = codec
                .signals()
                .iter()
                .map(|s| {
                    let mut k = Vec::new();
                    json_str(&mut k, s.name());
                    k.push(b':');
                    k
                })
                .collect();
            Plan { codec, head, keys }
        })
        .collect()
}

/// Decodes the log at `log` (standard input for `None` or `-`) with the DBC at `dbc`.
pub(crate) fn run(dbc: &Path, log: Option<&Path>) -> anyhow::Result<()> {
    let db = Database::from_path(dbc)?;
    let (input, name): (Box<dyn Read>, String) = match log {
        None => (Box::new(std::io::stdin().lock()), "<stdin>".to_owned()),
        Some(p) if p.as_os_str() == "-" => {
            (Box::new(std::io::stdin().lock()), "<stdin>".to_owned())
        }
        Some(p) => (
            Box::new(File::open(p).with_context(|| format!("cannot read {}", p.display()))?),
            p.display().to_string(),
        ),
    };
    let mut input = BufReader::with_capacity(IO_BUFFER, input);
    let stdout = std::io::stdout();
    let mut output = BufWriter::with_capacity(IO_BUFFER, stdout.lock());
    let result = decode_stream(&db, &mut input, &mut output, &name);
    let flushed = output.flush().context("writing standard output");
    result.and(flushed)
}

fn decode_stream(
    db: &Database,
    input: &mut impl BufRead,
    output: &mut impl Write,
    name: &str,
) -> anyhow::Result<()> {
    let plans = plans(db);
    let width = db.max_signal_count();
    let mut values = vec![0.0f64; width];
    let mut active = vec![false; width];
    let mut raw = Vec::with_capacity(256);
    let mut out = Vec::with_capacity(4096);
    let mut data = [0u8; 64];
    let mut line_no = 0usize;
    loop {
        raw.clear();
        if input
            .read_until(b'\n', &mut raw)
            .with_context(|| format!("reading {name}"))?
            == 0
        {
            break;
        }
        line_no += 1;
        let text = match std::str::from_utf8(&raw) {
            Ok(t) => t.trim_end_matches(['\n', '\r']),
            Err(_) => bail!("{name}:{line_no}: malformed candump line: not UTF-8 text"),
        };
        if text.trim().is_empty() {
            continue;
        }
        let line = match candump::parse(text, &mut data) {
            Ok(l) => l,
            Err(why) => bail!("{name}:{line_no}: malformed candump line: {why}"),
        };
        out.clear();
        out.extend_from_slice(b"{\"t\":");
        out.extend_from_slice(line.t.as_bytes());
        out.extend_from_slice(b",\"bus\":");
        json_str(&mut out, line.bus);
        out.extend_from_slice(b",\"id\":");
        let mut b = itoa::Buffer::new();
        out.extend_from_slice(b.format(line.id.raw()).as_bytes());
        out.push(b',');
        match db.index_of_id(line.id).map(|i| &plans[i]) {
            None => out.extend_from_slice(b"\"message\":null,\"signals\":{}"),
            Some(plan) => {
                out.extend_from_slice(&plan.head);
                let decoded = match line.payload {
                    Payload::Remote => Err("remote frame: no data to decode".to_owned()),
                    Payload::Data { len, .. } => {
                        let n = plan.codec.signal_count();
                        active[..n].fill(false);
                        let bytes = &data[..len.min(plan.codec.len())];
                        plan.codec
                            .decode_bytes_active(bytes, &mut values, &mut active)
                            .map_err(|e| e.to_string())
                    }
                };
                match decoded {
                    Ok(()) => {
                        let mut first = true;
                        for (i, key) in plan.keys.iter().enumerate() {
                            if !active[i] {
                                continue;
                            }
                            if !first {
                                out.push(b',');
                            }
                            first = false;
                            out.extend_from_slice(key);
                            json_f64(&mut out, values[i]);
                        }
                        out.push(b'}');
                    }
                    Err(e) => {
                        out.extend_from_slice(b"},\"error\":");
                        json_str(&mut out, &e);
                    }
                }
            }
        }
        out.extend_from_slice(b"}\n");
        output.write_all(&out).context("writing standard output")?;
    }
    Ok(())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    const DBC: &str = "VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: TX\n\nBO_ 291 A: 2 TX\n SG_ X : 0|8@1+ (0.5,0) [0|0] \"\" TX\n SG_ Y : 8|8@1- (1,0) [0|0] \"\" TX\n\nBO_ 768 MUX: 3 TX\n SG_ SEL M : 0|8@1+ (1,0) [0|0] \"\" TX\n SG_ P m0 : 8|8@1+ (1,0) [0|0] \"\" TX\n SG_ Q m1 : 8|16@1+ (1,0) [0|0] \"\" TX\n\nBO_ 2147483905 BIG: 64 TX\n SG_ Z : 504|8@1+ (1,0) [0|0] \"\" TX\n";

    fn decode(log: &str) -> anyhow::Result<String> {
        let db = Database::from_str(DBC)?;
        let mut out = Vec::new();
        decode_stream(&db, &mut log.as_bytes(), &mut out, "t.log")?;
        Ok(String::from_utf8(out)?)
    }

    #[test]
    fn frames_become_json_lines_in_order() {
        let fd = format!("(3.25) can1 00000101##0{}FE", "00".repeat(63));
        let log = format!(
            "(1.000001) can0 123#05FF\n(1.5) can0 300#000700\n(2) can0 300#010201\n(2.5) can0 300#05\n(2.75) can0 300#050000\n(3) can0 7FF#00\n{fd}\n(4) can0 123#R\n"
        );
        let got = decode(&log).unwrap();
        let lines: Vec<&str> = got.lines().collect();
        assert_eq!(
            lines,
            [
                r#"{"t":1.000001,"bus":"can0","id":291,"message":"A","signals":{"X":2.5,"Y":-1}}"#,
                r#"{"t":1.5,"bus":"can0","id":768,"message":"MUX","signals":{"SEL":0,"P":7}}"#,
                r#"{"t":2,"bus":"can0","id":768,"message":"MUX","signals":{"SEL":1,"Q":258}}"#,
                r#"{"t":2.5,"bus":"can0","id":768,"message":"MUX","signals":{},"error":"message MUX: frame has 1 data bytes, the DBC says 3"}"#,
                r#"{"t":2.75,"bus":"can0","id":768,"message":"MUX","signals":{},"error":"message MUX: multiplexor SEL = 5 selects no signals in the DBC"}"#,
                r#"{"t":3,"bus":"can0","id":2047,"message":null,"signals":{}}"#,
                r#"{"t":3.25,"bus":"can1","id":257,"message":"BIG","signals":{"Z":254}}"#,
                r#"{"t":4,"bus":"can0","id":291,"message":"A","signals":{},"error":"remote frame: no data to decode"}"#,
            ]
        );
        for l in lines {
            serde_json::from_str::<serde_json::Value>(l).unwrap();
        }
    }

    #[test]
    fn longer_data_is_cut_as_cantools_does_and_bad_lines_name_their_number() {
        let got = decode("(1.0) can0 123#0102030405\n").unwrap();
        assert!(got.contains(r#""signals":{"X":0.5,"Y":2}"#), "{got}");
        let e = decode("(1.0) can0 123#0102\n\ngarbage\n").unwrap_err();
        assert_eq!(
            e.to_string(),
            "t.log:3: malformed candump line: expected `(timestamp) interface ID#DATA`"
        );
    }

    #[test]
    fn numbers_are_json() {
        let mut out = Vec::new();
        for v in [
            0.0,
            -3.0,
            0.1,
            1e300,
            -1.5e-7,
            f64::NAN,
            f64::INFINITY,
            9.5e15,
        ] {
            json_f64(&mut out, v);
            out.push(b' ');
        }
        assert_eq!(
            String::from_utf8(out).unwrap(),
            "0 -3 0.1 1e+300 -1.5e-7 null null 9500000000000000.0 "
        );
    }
}
