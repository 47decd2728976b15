//! `wipcar-dbc`: check a DBC file, decode a candump log with it.
//!
//! - `wipcar-dbc check FILE`: loads the file as the gateway does; prints its messages, signals
//!   and every load warning with its line; exit 0 when it loads, non-zero with a one-line reason
//!   otherwise.
//! - `wipcar-dbc decode --dbc FILE [LOG]`: reads a `candump -l` log (classic `ID#DATA` and FD
//!   `ID##<flags><DATA>` lines) from LOG or standard input and writes one JSON object per frame
//!   per line (docs/dbc-tool.md).

mod candump;
mod check;
mod decode;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Check DBC files and decode candump logs with them.
#[derive(Parser)]
#[command(name = "wipcar-dbc", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Load a DBC file; print its messages, signals and load warnings (with line numbers).
    Check {
        /// The DBC file.
        file: PathBuf,
    },
    /// Decode a candump -l log into JSON lines, one object per frame.
    Decode {
        /// The DBC file.
        #[arg(long)]
        dbc: PathBuf,
        /// The log (standard input when absent or `-`).
        log: Option<PathBuf>,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Check { file } => check::run(&file),
        Command::Decode { dbc, log } => decode::run(&dbc, log.as_deref()),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let line = format!("{e:#}").replace('\n', " ");
            eprintln!("wipcar-dbc: {line}");
            ExitCode::FAILURE
        }
    }
}
