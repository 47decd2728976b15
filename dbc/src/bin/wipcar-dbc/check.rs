//! `wipcar-dbc check FILE`.

use std::io::Write;
use std::path::Path;

use anyhow::Context;
use wipcar_dbc::{ByteOrder, Database, Multiplex, ValueKind};

/// Loads `file` and prints what it holds; the load error otherwise.
pub(crate) fn run(file: &Path) -> anyhow::Result<()> {
    let db = Database::from_path(file)?;
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let signals: usize = db.messages().iter().map(|m| m.signal_count()).sum();
    let warnings = db.warnings().count();
    writeln!(
        out,
        "{}: loads: {} messages, {signals} signals, {warnings} warnings",
        file.display(),
        db.messages().len()
    )?;
    for m in db.messages() {
        let id = m.id();
        let fd = if m.is_fd() { ", CAN FD" } else { "" };
        let ext = if id.is_extended() { " extended" } else { "" };
        writeln!(
            out,
            "message {} id 0x{:X}{ext} ({}): {} bytes{fd}, {} signals",
            m.name(),
            id.raw(),
            id.raw(),
            m.len(),
            m.signal_count()
        )?;
        for s in m.signals() {
            let order = match s.byte_order() {
                ByteOrder::Intel => 1,
                ByteOrder::Motorola => 0,
            };
            let kind = match s.kind() {
                ValueKind::Unsigned => "+",
                ValueKind::Signed => "-",
                ValueKind::Float32 => "+ float",
                ValueKind::Float64 => "+ double",
            };
            let mux = match s.multiplex() {
                Multiplex::Plain => String::new(),
                Multiplex::Multiplexor => " M".to_owned(),
                Multiplex::Multiplexed(v) => format!(" m{v}"),
                Multiplex::MultiplexedMultiplexor(v) => format!(" m{v}M"),
            };
            writeln!(
                out,
                "  signal {}{mux} : {}|{}@{order}{kind} ({},{}) [{}|{}] \"{}\"",
                s.name(),
                s.start_bit(),
                s.bit_len(),
                s.factor(),
                s.offset(),
                s.minimum().unwrap_or(0.0),
                s.maximum().unwrap_or(0.0),
                s.unit()
            )?;
        }
    }
    for w in db.warnings() {
        let line = w.line.map(|l| format!(":{l}")).unwrap_or_default();
        write!(
            out,
            "{}{line}: warning: message {}",
            file.display(),
            w.message
        )?;
        if let Some(s) = &w.signal {
            write!(out, ", signal {s}")?;
        }
        writeln!(out, ": {} ({})", w.reason, w.kind.as_str())?;
    }
    out.flush().context("writing standard output")
}
