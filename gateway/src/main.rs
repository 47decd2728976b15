//! `wipcar-gateway`: parses the command line and calls one function per command: the service's
//! `run` (on a vehicle) and `check` (pre-flight) in [`wipcar_gateway::commands`]; with the
//! `lab` feature, `demo`, `bench` and `study ...` in [`wipcar_gateway::lab`]. See
//! docs/gateway.md.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// The WIP-car's CAN gateway: control loop and safety supervisor over CAN.
#[derive(Debug, Parser)]
#[command(name = "wipcar-gateway", version)]
struct Cli {
    /// Log level (error, warn, info, debug, trace; default warn, and error for `study sweep`,
    /// whose cases' faults are outcomes recorded in cases.csv); RUST_LOG overrides it.
    #[arg(long, global = true)]
    log_level: Option<String>,
    #[command(subcommand)]
    cmd: Cmd,
}

// Parsed once per process: the size of its largest variant (the demo's options) does not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Subcommand)]
enum Cmd {
    /// Run the gateway service on a vehicle.
    Run {
        /// The configuration file (TOML).
        #[arg(long)]
        config: PathBuf,
        /// Serve run.mcap's channels live over the Foxglove WebSocket protocol at HOST:PORT
        /// (port 0: any free port; the address is printed).
        #[arg(long)]
        foxglove: Option<String>,
    },
    /// Validate the configuration, the DBC and the mapping, and that the bus exists and is up,
    /// without sending a frame.
    Check {
        /// The configuration file (TOML).
        #[arg(long)]
        config: PathBuf,
    },
    /// The demo: a scenario's simulated vehicle and the gateway on one bus.
    #[cfg(feature = "lab")]
    Demo(wipcar_gateway::lab::demo_cmd::DemoArgs),
    /// Measure the loop: in-process bus, real time, at the configured control rate (latency,
    /// jitter, CPU), with and without a flood of unrelated frames, and the --fast demo's wall
    /// time.
    #[cfg(feature = "lab")]
    Bench(wipcar_gateway::lab::bench::BenchArgs),
    /// The offline study of the controllers (against the dynamics model, no bus).
    #[cfg(feature = "lab")]
    Study {
        #[command(subcommand)]
        cmd: wipcar_gateway::lab::study::commands::StudyCmd,
    },
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => return bad_arguments(&e),
    };
    let level = cli
        .log_level
        .clone()
        .unwrap_or_else(|| default_log_level(&cli.cmd).into());
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(&level));
    // Log lines are written to stderr by their own thread: a stalled stderr (a full journald
    // pipe, a slow console) must never stall the control thread that logged. If that thread
    // falls 128k lines behind, lines are dropped, and the count is printed at exit.
    let (log_writer, log_guard) = tracing_appender::non_blocking::NonBlockingBuilder::default()
        .lossy(true)
        .thread_name("wipcar-log")
        .finish(std::io::stderr());
    let log_dropped = log_writer.error_counter();
    // The same events, past the same filter, also go to a run's run.mcap (`/log`).
    {
        use tracing_subscriber::layer::SubscriberExt;
        use tracing_subscriber::util::SubscriberInitExt;
        tracing_subscriber::registry()
            .with(filter)
            .with(tracing_subscriber::fmt::layer().with_writer(log_writer))
            .with(wipcar_gateway::run_mcap::log_tap::McapLogLayer)
            .init();
    }
    let res = match cli.cmd {
        Cmd::Run { config, foxglove } => {
            wipcar_gateway::commands::run(&config, foxglove.as_deref())
        }
        Cmd::Check { config } => wipcar_gateway::commands::check(&config),
        #[cfg(feature = "lab")]
        Cmd::Demo(a) => wipcar_gateway::lab::demo_cmd::demo(&a),
        #[cfg(feature = "lab")]
        Cmd::Bench(a) => wipcar_gateway::lab::bench::bench(&a),
        #[cfg(feature = "lab")]
        Cmd::Study { cmd } => wipcar_gateway::lab::study::commands::study(cmd),
    };
    // Flush the log lines before the last words on stderr.
    drop(log_guard);
    if log_dropped.dropped_lines() > 0 {
        eprintln!(
            "wipcar-gateway: {} log lines dropped (stderr did not keep up)",
            log_dropped.dropped_lines()
        );
    }
    match res {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let msg = wipcar_gateway::commands::one_line(&format!("{e:#}"));
            eprintln!("wipcar-gateway: error: {msg}");
            ExitCode::from(2)
        }
    }
}

/// The log level without `--log-level`: warn, except in a Monte-Carlo sweep, where thousands of
/// cases' supervisor faults (falls, detected injections) are outcomes, in cases.csv.
fn default_log_level(cmd: &Cmd) -> &'static str {
    match cmd {
        #[cfg(feature = "lab")]
        Cmd::Study {
            cmd: wipcar_gateway::lab::study::commands::StudyCmd::Sweep { .. },
        } => "error",
        _ => "warn",
    }
}

/// Help and version to stdout (success); a bad command line as one line on stderr (status 2).
fn bad_arguments(e: &clap::Error) -> ExitCode {
    use clap::error::ErrorKind;
    if matches!(
        e.kind(),
        ErrorKind::DisplayHelp
            | ErrorKind::DisplayVersion
            | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
    ) {
        let _ = e.print();
        return ExitCode::SUCCESS;
    }
    // One line: clap's first line, without its own "error: " prefix.
    let text = e.to_string();
    let first = text.lines().next().unwrap_or("bad arguments");
    eprintln!(
        "wipcar-gateway: error: {} (see --help)",
        first.trim_start_matches("error: ")
    );
    ExitCode::from(2)
}
