//! The demo in lockstep across processes (`--bus tcp://...`, `--bus vcan0`): the simulated
//! vehicle as a second process (`wipcar-sim-ecu --clock lockstep`, the step master), the
//! gateway on the bus clock ([`crate::bus_clock`]), through dbc/sim.dbc's SIM_CLOCK/SIM_SYNC on
//! the bus itself. Paced by the vehicle's pacer (`--speed X`, default 1) or unpaced (`--fast`).
//!
//! can.log is written here, from the gateway's side: it sees the vehicle's frames of each step in
//! bus order with the step's simulated time, then its own, exactly as the in-process recorder
//! does, so the file is byte-identical to in-process `demo --fast` for one scenario and seed.
//! The SIM_ frames are not in it. run.csv's ground truth is joined from the vehicle's
//! truth.csv; summary.json's `clock` block is the vehicle's pacer's (stalls of either process
//! show there: the world waited for them).

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64};
use std::time::Duration;

use anyhow::{Context, Result, anyhow};
use wipcar_dbc::Database;
use wipcar_drivers::pacer::PaceReport;
use wipcar_drivers::sim_link::SimLink;
use wipcar_drivers::{BusAddr, MonotonicClock};
use wipcar_sim_ecu::scenario::Scenario;

use super::demo::{build_core, demo_core_options};
use super::demo_cmd::DemoArgs;
use super::live_demo::transport_name;
use super::sim_process::{SimArgs, SimProcess};
use super::summary::{ClockBlock, RunIdentity, Summary};
use super::truth_merge::{GatewaySide, finish_two_process};
use crate::bus_clock::{BusClockOptions, run_bus_clock};
use crate::config::GatewayConfig;
use crate::control_cycle::{ControlCore, CycleReport};
use crate::record::{CycleRow, SimTimeCanLog, WriterThread};
use crate::run_mcap::{self, McapItem, log_tap};

/// wipcar-sim-ecu's clock options: lockstep, unpaced or at `pace` times real time.
fn sim_clock_args(pace: Option<f64>) -> Vec<String> {
    let mut args = vec!["--clock".to_string(), "lockstep".to_string()];
    match pace {
        None => args.push("--fast".into()),
        Some(p) => args.extend(["--speed".to_string(), format!("{p}")]),
    }
    args
}

/// Runs the demo in lockstep with the vehicle as a second process; `pace` simulated seconds per
/// wall second (`None`: unpaced). Returns its summary and the files it wrote.
pub fn run(
    a: &DemoArgs,
    scenario: &Scenario,
    db: &Database,
    cfg: &GatewayConfig,
    duration: f64,
    pace: Option<f64>,
) -> Result<(Summary, Vec<PathBuf>)> {
    let link = SimLink::new()?;
    let mut core = build_core(cfg, db, demo_core_options(scenario, cfg))?;
    let addr: BusAddr = a.bus.parse().map_err(|e| anyhow!("--bus: {e}"))?;
    let sim_dir = a.out.join("sim");
    std::fs::create_dir_all(&sim_dir)?;
    let _ = std::fs::remove_file(sim_dir.join("stdout.txt"));
    let clock_args = sim_clock_args(pace);
    let (process, gw_addr) = SimProcess::start(&SimArgs {
        bus_arg: &a.bus,
        addr: &addr,
        duration_s: duration,
        dir: &sim_dir,
        scenario: a.scenario.as_deref(),
        dbc: a.dbc.as_deref(),
        cpu: a.sim_cpu,
        fifo_priority: None,
        extra: &clock_args,
        e2e: &cfg.dbc.e2e,
    })?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .context("tokio runtime")?;
    let bus = crate::live_run::open_bus(&rt, &gw_addr, MonotonicClock::shared())?;
    // Ctrl-C ends the run at the next step with the torque-off frames.
    let stop = Arc::new(AtomicBool::new(false));
    crate::live_run::stop_on_signal(&rt, stop.clone());
    // This thread sends every frame of the gateway (see `wipcar-sim-ecu --cpu`): on the control
    // thread's CPU when `[realtime] cpu` is set.
    if let Some(c) = cfg.realtime.cpu
        && let Err(e) = wipcar_drivers::rt::pin_to_cpu(c)
    {
        tracing::warn!(cpu = c, error = %e, "lockstep thread not pinned");
    }
    let can_path = a.out.join("can.log");
    let rec = std::cell::RefCell::new(Recorders::open(a, db, &can_path)?);
    let mut log = |t: Duration, f: &wipcar_dbc::CanFrame| rec.borrow_mut().frame(t, f);
    let mut tel = crate::telemetry_tap::VirtualTelemetry::new(cfg)?;
    if let Some(tap) = rec.borrow_mut().tap.take() {
        tel.set_tap(tap);
    }
    let mut rows: Vec<CycleRow> = Vec::new();
    let mut on_cycle = |core: &mut ControlCore, r: &CycleReport| {
        rows.push(r.row);
        tel.cycle(core, r);
        rec.borrow_mut().cycle(r);
    };
    let outcome = run_bus_clock(
        &mut core,
        &bus,
        &link,
        BusClockOptions {
            stop: Some(stop),
            bus_name: a.bus.clone(),
            ..BusClockOptions::default()
        },
        &mut log,
        &mut on_cycle,
    );
    // The last frames (torque off, the last SIM_SYNC) out before the connection goes; then the
    // run's own error first, the logs' after it.
    let flushed = match &bus {
        wipcar_drivers::Bus::Socketcand(client) => rt.block_on(client.flush()),
        _ => Ok(()),
    };
    let (can_written, mcap_written) = rec.into_inner().finish();
    let report = match outcome {
        Ok(r) => r,
        Err(e) => {
            drop(bus);
            drop(process);
            return Err(anyhow!("{e}"));
        }
    };
    flushed.map_err(|e| anyhow!("the last frames (torque off) were not sent: {e}"))?;
    can_written.with_context(|| format!("{}", can_path.display()))?;
    mcap_written.with_context(|| format!("{}", a.out.join(run_mcap::FILE_NAME).display()))?;
    if report.stopped {
        drop(bus);
        drop(process);
        return Err(anyhow!(
            "stopped by signal at t = {:.3} s of simulated time: torque off sent, the vehicle process ended; can.log written, no summary",
            report.end.as_secs_f64()
        ));
    }
    let final_state = report.final_state.unwrap_or_else(|| core.state());
    drop(bus);
    process.finish_lockstep()?;
    let tlog = a.out.join("telemetry.tlog");
    tel.write(&tlog)
        .with_context(|| format!("{}", tlog.display()))?;
    let pace_report = read_sim_pace(&sim_dir.join("stdout.txt"), pace)?;
    let transport = transport_name(&addr);
    let clock = ClockBlock::lockstep(&pace_report);
    finish(
        a,
        scenario,
        cfg,
        (duration, clock, transport),
        (&core, final_state),
        rows,
    )
}

/// can.log and run.mcap (unless `--no-mcap`) of the gateway's side, fed by one thread.
struct Recorders {
    can: SimTimeCanLog,
    mcap: Option<WriterThread<McapItem>>,
    log_clock: Arc<AtomicU64>,
    /// telemetry.tlog's packets to run.mcap (taken by the MAVLink core's recorder).
    tap: Option<crate::mavlink::packet_tap::PacketTap>,
}

impl Recorders {
    fn open(a: &DemoArgs, db: &Database, can_path: &std::path::Path) -> Result<Self> {
        let can =
            SimTimeCanLog::create(can_path).with_context(|| format!("{}", can_path.display()))?;
        if a.no_mcap {
            return Ok(Recorders {
                can,
                mcap: None,
                log_clock: Arc::default(),
                tap: None,
            });
        }
        let path = a.out.join(run_mcap::FILE_NAME);
        let mut m =
            run_mcap::RunMcap::create(&path, db).with_context(|| format!("{}", path.display()))?;
        let (tap, feed) = crate::mavlink::packet_tap::lockstep();
        m.set_mavlink(feed);
        let (w, log_clock) =
            run_mcap::lockstep_writer(m, Arc::default()).context("run.mcap writer thread")?;
        Ok(Recorders {
            can,
            mcap: Some(w),
            log_clock,
            tap: Some(tap),
        })
    }

    fn frame(&mut self, t: Duration, f: &wipcar_dbc::CanFrame) {
        self.can.frame(t, f);
        if let Some(m) = &mut self.mcap {
            m.push(McapItem::Frame(t, *f));
        }
    }

    /// A cycle (the vehicle's truth is joined into run.csv after the run, not into run.mcap).
    fn cycle(&mut self, r: &CycleReport) {
        if let Some(m) = &mut self.mcap {
            m.push(McapItem::Cycle(*r, None));
            log_tap::publish_time(&self.log_clock, r.now);
        }
    }

    fn finish(self) -> (std::io::Result<()>, std::io::Result<()>) {
        (
            self.can.finish(),
            self.mcap.map_or(Ok(()), WriterThread::finish),
        )
    }
}

/// The vehicle's pacer, from its closing `done` line.
fn read_sim_pace(path: &std::path::Path, pace: Option<f64>) -> Result<PaceReport> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}", path.display()))?;
    let done = text
        .lines()
        .rev()
        .find(|l| l.starts_with("done "))
        .ok_or_else(|| anyhow!("{}: no closing line of wipcar-sim-ecu", path.display()))?;
    let field = |key: &str| -> Result<f64> {
        done.split_whitespace()
            .find_map(|w| w.strip_prefix(key))
            .and_then(|v| v.parse::<f64>().ok())
            .ok_or_else(|| anyhow!("{}: no {key} in {done:?}", path.display()))
    };
    let stalls = field("stalls=")?;
    Ok(PaceReport {
        pace,
        real_time_factor: field("rtf=")?,
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        stalls: stalls as u64,
        longest_stall: Duration::from_secs_f64(field("longest_stall_ms=")?.max(0.0) / 1e3),
    })
}

/// After the run: run.csv, summary.json and the figures (the faults are on the scenario's clock
/// already: simulated time is the scenario's).
fn finish(
    a: &DemoArgs,
    scenario: &Scenario,
    cfg: &GatewayConfig,
    (duration, clock, transport): (f64, ClockBlock, &'static str),
    (core, final_state): (&ControlCore, crate::supervisor::SupState),
    rows: Vec<CycleRow>,
) -> Result<(Summary, Vec<PathBuf>)> {
    let id = RunIdentity {
        scenario,
        duration_s: duration,
        clock,
        transport,
    };
    finish_two_process(
        &a.out,
        &a.out.join("sim"),
        cfg,
        &id,
        GatewaySide {
            core,
            faults: core.faults(),
            final_state,
            rows,
        },
    )
}
