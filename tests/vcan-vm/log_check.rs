//! `vcan_log_check`: replays a `candump -l` log through the project's own reader and decoder, in
//! the vcan VM guest, as the independent check of the bus traffic beside cantools on the host.
//!
//! ```text
//! vcan_log_check --dbc dbc/wipcar.dbc LOG [--ignore-id HEX]... [--allow-sequence-gaps | --sequence-figures]
//! ```
//! Every line is parsed by `wipcar_drivers::candump` (the reader the replayer uses), every data
//! frame is decoded by `wipcar_dbc::Database::decode`, and every E2E-protected message goes
//! through its own `E2eReceiver`. It prints the frame count per message and the E2E statistics and
//! exits non-zero (naming the first offending line) on an unparsable line, an error or remote
//! frame, an id not in the DBC (unless ignored), a decode error, a wrong CRC, a repeated counter,
//! or, unless `--allow-sequence-gaps` (a fault scenario that silences a node), a counter jump.
//! With `--sequence-figures` (the recorder's log of a wall-clock run in the emulated guest,
//! where a stalled vCPU makes the kernel deliver frames late and out of order) repeated
//! counters and jumps are counted and printed, not problems; a wrong CRC, a decode error or an
//! unparsable line still is.
//! A counter jump names the two counters, and the log's own order is checked too: candump
//! writes each frame's kernel receive timestamp, so a line stamped earlier than a line above it
//! is a frame the kernel delivered out of order (on vcan each frame is queued on the CPU that
//! sent it, so a sender that moves between CPUs can overtake itself); those lines are counted
//! and named, and a jump on such a line says so.

use std::collections::BTreeMap;
use std::error::Error;
use std::process::ExitCode;

use wipcar_dbc::{CanId, Database, E2eCheck, E2eConfig, E2eLayout, E2eReceiver};
use wipcar_drivers::candump::{LogFrame, read_log_file};

struct Options {
    dbc: String,
    log: String,
    ignore: Vec<u16>,
    allow_sequence_gaps: bool,
    sequence_figures: bool,
}

fn parse_args(mut args: impl Iterator<Item = String>) -> Result<Options, String> {
    let (mut dbc, mut log, mut ignore, mut allow) = (None, None, Vec::new(), false);
    let mut figures = false;
    while let Some(arg) = args.next() {
        match arg.as_str() {
            "--dbc" => dbc = Some(args.next().ok_or("--dbc needs a path")?),
            "--ignore-id" => {
                let v = args.next().ok_or("--ignore-id needs a hexadecimal id")?;
                let id = u16::from_str_radix(v.trim_start_matches("0x"), 16)
                    .map_err(|e| format!("--ignore-id {v}: {e}"))?;
                ignore.push(id);
            }
            "--allow-sequence-gaps" => allow = true,
            "--sequence-figures" => figures = true,
            other if other.starts_with('-') => return Err(format!("unknown option {other}")),
            other if log.is_none() => log = Some(other.to_owned()),
            other => return Err(format!("unexpected argument {other}")),
        }
    }
    Ok(Options {
        dbc: dbc.ok_or("--dbc PATH is required")?,
        log: log.ok_or("the candump log path is required")?,
        ignore,
        allow_sequence_gaps: allow || figures,
        sequence_figures: figures,
    })
}

#[derive(Default)]
struct Counts {
    frames: u64,
    ok: u64,
    repeated: u64,
    wrong_sequence: u64,
    wrong_crc: u64,
}

fn run(o: &Options) -> Result<Vec<String>, Box<dyn Error>> {
    let db = Database::from_path(&o.dbc)?;
    let entries = read_log_file(&o.log)?;
    let mut receivers: Vec<Option<E2eReceiver>> = db
        .messages()
        .iter()
        .map(|m| E2eReceiver::new(m, E2eConfig::default()).ok())
        .collect();
    let layouts: Vec<Option<E2eLayout>> = db
        .messages()
        .iter()
        .map(|m| E2eLayout::from_codec(m).ok())
        .collect();
    let mut last_counter: Vec<Option<u8>> = vec![None; db.messages().len()];
    // Lines stamped earlier than the line before them: (line, how much earlier).
    let mut backwards: Vec<(usize, std::time::Duration)> = Vec::new();
    let mut prev_ts: Option<std::time::Duration> = None;
    let mut counts: BTreeMap<usize, Counts> = BTreeMap::new();
    let mut buf = vec![0.0; db.max_signal_count()];
    let mut problems = Vec::new();
    let mut ignored = 0_u64;
    for (n, entry) in entries.iter().enumerate() {
        let line = n + 1;
        let earlier = prev_ts
            .filter(|p| entry.timestamp < *p)
            .map(|p| p - entry.timestamp);
        if let Some(by) = earlier {
            backwards.push((line, by));
        }
        prev_ts = Some(prev_ts.map_or(entry.timestamp, |p| p.max(entry.timestamp)));
        let frame = match entry.frame {
            LogFrame::Data(f) => f,
            other => {
                problems.push(format!("{}:{line}: not a data frame: {other:?}", o.log));
                continue;
            }
        };
        if let CanId::Standard(id) = frame.id()
            && o.ignore.contains(&id)
        {
            ignored += 1;
            continue;
        }
        let index = match db.decode(&frame, &mut buf) {
            Ok(i) => i,
            Err(e) => {
                problems.push(format!("{}:{line}: {e}", o.log));
                continue;
            }
        };
        let c = counts.entry(index).or_default();
        c.frames += 1;
        if let Some(rx) = receivers[index].as_mut() {
            let check = rx.check(&frame, entry.timestamp);
            let name = db.messages()[index].name();
            let counter = layouts[index].as_ref().map(|l| l.counter(&frame));
            let before = std::mem::replace(&mut last_counter[index], counter);
            match check {
                E2eCheck::Ok => c.ok += 1,
                E2eCheck::Repeated => {
                    c.repeated += 1;
                    if !o.sequence_figures {
                        problems.push(format!("{}:{line}: {name}: E2E counter repeated", o.log));
                    }
                }
                E2eCheck::WrongSequence => {
                    c.wrong_sequence += 1;
                    if !o.allow_sequence_gaps {
                        problems.push(sequence_problem(
                            &o.log,
                            line,
                            name,
                            (before, counter),
                            earlier,
                        ));
                    }
                }
                E2eCheck::WrongCrc => {
                    c.wrong_crc += 1;
                    problems.push(format!("{}:{line}: {name}: E2E CRC wrong", o.log));
                }
            }
        }
    }
    let has_e2e: Vec<bool> = receivers.iter().map(Option::is_some).collect();
    print_report(
        o,
        &db,
        &Report {
            lines: entries.len(),
            ignored,
            counts: &counts,
            has_e2e: &has_e2e,
            backwards: &backwards,
        },
    );
    if counts.is_empty() {
        problems.push(format!("{}: no frame of the DBC in the log", o.log));
    }
    Ok(problems)
}

/// The problem line of an E2E counter jump; `earlier`: how much earlier than the latest line
/// above it this line is stamped (the kernel delivered it out of order, not lost).
fn sequence_problem(
    log: &str,
    line: usize,
    name: &str,
    (before, counter): (Option<u8>, Option<u8>),
    earlier: Option<std::time::Duration>,
) -> String {
    let order = match earlier {
        Some(by) => format!(
            "; this line is stamped {:.0} us before the latest line above it: \
             delivered out of order by the kernel, not lost",
            by.as_secs_f64() * 1e6
        ),
        None => String::new(),
    };
    format!(
        "{log}:{line}: {name}: E2E counter jump {} -> {}{order}",
        before.map_or("-".into(), |c| c.to_string()),
        counter.map_or("-".into(), |c| c.to_string()),
    )
}

/// What [`run`] found, for the printed report.
struct Report<'a> {
    lines: usize,
    ignored: u64,
    counts: &'a BTreeMap<usize, Counts>,
    has_e2e: &'a [bool],
    backwards: &'a [(usize, std::time::Duration)],
}

/// Prints the per-message counts and the log's order.
fn print_report(o: &Options, db: &Database, r: &Report<'_>) {
    println!(
        "vcan_log_check: {} lines of {} read by wipcar_drivers::candump, decoded with {} ({} ignored ids)",
        r.lines, o.log, o.dbc, r.ignored
    );
    for (index, c) in r.counts {
        let m = &db.messages()[*index];
        if r.has_e2e[*index] {
            println!(
                "  {:<15} {:>7} frames  E2E ok {} repeated {} jump {} crc {}",
                m.name(),
                c.frames,
                c.ok,
                c.repeated,
                c.wrong_sequence,
                c.wrong_crc
            );
        } else {
            println!("  {:<15} {:>7} frames  (no E2E)", m.name(), c.frames);
        }
    }
    if o.sequence_figures {
        println!(
            "  (--sequence-figures: repeated counters and jumps are the recorder's view of a \
             wall-clock run, counted as figures, not problems)"
        );
    }
    match r.backwards.first() {
        None => {
            println!("  log order: every line's kernel timestamp is at or after the one above it")
        }
        Some((line, by)) => println!(
            "  log order: {} line(s) stamped earlier than the line above them (the kernel \
             delivered frames out of order), first at line {line}, {:.0} us earlier",
            r.backwards.len(),
            by.as_secs_f64() * 1e6
        ),
    }
}

fn main() -> ExitCode {
    let o = match parse_args(std::env::args().skip(1)) {
        Ok(o) => o,
        Err(e) => {
            eprintln!("vcan_log_check: {e}");
            return ExitCode::from(2);
        }
    };
    match run(&o) {
        Ok(problems) if problems.is_empty() => {
            println!("vcan_log_check: ok");
            ExitCode::SUCCESS
        }
        Ok(problems) => {
            for p in problems.iter().take(10) {
                eprintln!("vcan_log_check: {p}");
            }
            eprintln!("vcan_log_check: FAILED: {} problem(s)", problems.len());
            ExitCode::FAILURE
        }
        Err(e) => {
            eprintln!("vcan_log_check: {e}");
            ExitCode::FAILURE
        }
    }
}
