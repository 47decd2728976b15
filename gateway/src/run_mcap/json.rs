//! A JSON object written by hand into a reused `String`: the recorder formats hundreds of
//! thousands of small messages per run, and building a `serde_json::Value` for each would
//! allocate several times per message. Non-finite numbers are written as `null` (JSON has no
//! NaN), which the schemas allow where a value can be missing.

use std::fmt::Write;

/// One JSON object being written into a borrowed buffer.
pub struct Obj<'a> {
    out: &'a mut String,
    first: bool,
}

/// Hex digits of the payload strings.
const HEX: &[u8; 16] = b"0123456789abcdef";

impl<'a> Obj<'a> {
    /// Clears `out` and opens an object in it.
    pub fn start(out: &'a mut String) -> Self {
        out.clear();
        out.push('{');
        Obj { out, first: true }
    }

    fn key(&mut self, k: &str) {
        if !self.first {
            self.out.push(',');
        }
        self.first = false;
        self.out.push('"');
        self.out.push_str(k);
        self.out.push_str("\":");
    }

    /// A number (`null` when not finite).
    pub fn num(&mut self, k: &str, v: f64) -> &mut Self {
        self.key(k);
        if v.is_finite() {
            // The shortest text that reads back as the same number (serde_json's formatter).
            self.out.push_str(zmij::Buffer::new().format_finite(v));
        } else {
            self.out.push_str("null");
        }
        self
    }

    /// An integer.
    pub fn int(&mut self, k: &str, v: i64) -> &mut Self {
        self.key(k);
        self.out.push_str(itoa::Buffer::new().format(v));
        self
    }

    /// A boolean.
    pub fn bool(&mut self, k: &str, v: bool) -> &mut Self {
        self.key(k);
        self.out.push_str(if v { "true" } else { "false" });
        self
    }

    /// A string, escaped.
    pub fn str(&mut self, k: &str, v: &str) -> &mut Self {
        self.key(k);
        push_json_string(self.out, v);
        self
    }

    /// An optional string (`null` when absent).
    pub fn opt_str(&mut self, k: &str, v: Option<&str>) -> &mut Self {
        match v {
            Some(s) => self.str(k, s),
            None => {
                self.key(k);
                self.out.push_str("null");
                self
            }
        }
    }

    /// Bytes as a string of lower-case hex digits, two per byte (as in can.log).
    pub fn hex(&mut self, k: &str, v: &[u8]) -> &mut Self {
        self.key(k);
        self.out.push('"');
        for b in v {
            self.out.push(char::from(HEX[usize::from(b >> 4)]));
            self.out.push(char::from(HEX[usize::from(b & 15)]));
        }
        self.out.push('"');
        self
    }

    /// A nested object `{"sec": s, "nsec": ns}` (Foxglove's time type).
    pub fn time(&mut self, k: &str, ns: u64) -> &mut Self {
        self.key(k);
        let _ = write!(
            self.out,
            "{{\"sec\":{},\"nsec\":{}}}",
            ns / 1_000_000_000,
            ns % 1_000_000_000
        );
        self
    }

    /// Closes the object.
    pub fn end(&mut self) {
        self.out.push('}');
    }
}

/// Appends `s` as a JSON string literal.
pub fn push_json_string(out: &mut String, s: &str) {
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\r' => out.push_str("\\r"),
            '\t' => out.push_str("\\t"),
            c if (c as u32) < 0x20 => {
                let _ = write!(out, "\\u{:04x}", c as u32);
            }
            c => out.push(c),
        }
    }
    out.push('"');
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn objects_parse_back_with_every_kind_of_value() {
        let mut s = String::new();
        Obj::start(&mut s)
            .num("a", 0.1)
            .num("nan", f64::NAN)
            .int("i", -3)
            .bool("b", true)
            .str("s", "q\"\\\n\u{1}")
            .opt_str("o", None)
            .hex("d", &[0, 255, 0x1a])
            .time("t", 1_500_000_001)
            .end();
        let v: serde_json::Value = serde_json::from_str(&s).unwrap();
        assert_eq!(v["a"], 0.1);
        assert!(v["nan"].is_null());
        assert_eq!(v["i"], -3);
        assert_eq!(v["b"], true);
        assert_eq!(v["s"], "q\"\\\n\u{1}");
        assert!(v["o"].is_null());
        assert_eq!(v["d"], "00ff1a");
        assert_eq!(v["t"]["sec"], 1);
        assert_eq!(v["t"]["nsec"], 500_000_001);
    }
}
