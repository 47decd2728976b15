//! `wipcar-sim-ecu --clock lockstep [--speed X | --fast]`: the vehicle as the step master of a
//! lockstep across processes on its bus ([`wipcar_sim_ecu::bus_lockstep`]), paced at X times
//! real time (default 1) or unpaced with `--fast`. Its output directory gets truth.csv; the
//! vehicle's can.log is the gateway's to write (it sees every frame in order, without the
//! SIM_ frames).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use wipcar_drivers::sim_link::{PEER_SILENCE, SimLink};
use wipcar_drivers::{Bus, InprocBus, MonotonicClock, OpenOptions, SocketcandServer};
use wipcar_sim_ecu::bus_lockstep::{self, BusLockstepOptions};
use wipcar_sim_ecu::vehicle::Vehicle;

use crate::{Transport, say};

/// The pace asked for: `--fast` unpaced, else `--speed` (default 1).
pub fn pace(fast: bool, speed: Option<f64>) -> Result<Option<f64>> {
    match (fast, speed) {
        (true, Some(_)) => bail!("--fast and --speed: pick one"),
        (true, None) => Ok(None),
        (false, Some(x)) if !(x.is_finite() && (1e-3..=1e6).contains(&x)) => {
            bail!("--speed {x}: must be a factor of real time from 0.001 to 1000000")
        }
        (false, x) => Ok(Some(x.unwrap_or(1.0))),
    }
}

/// How a lockstep run goes.
pub struct LockstepArgs<'a> {
    /// The socketcand bus name served or joined.
    pub bus_name: &'a str,
    /// The run's end, simulated time.
    pub end: Duration,
    /// How long to wait for the gateway's first SIM_SYNC, wall clock.
    pub wait_gateway: Duration,
    /// Simulated seconds per wall second; `None`: unpaced.
    pub pace: Option<f64>,
    /// Where truth.csv goes.
    pub out: Option<&'a Path>,
    /// The CPU of the thread that sends every frame.
    pub cpu: Option<usize>,
}

/// Runs the vehicle in lockstep on `transport` as `a` says.
pub fn run(vehicle: Vehicle, transport: &Transport, a: &LockstepArgs<'_>) -> Result<()> {
    let LockstepArgs {
        bus_name,
        end,
        wait_gateway,
        pace,
        out,
        cpu,
    } = *a;
    let link = SimLink::new()?;
    let truth: Option<Box<dyn Write + Send>> = match out {
        Some(dir) => {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("--out {}: cannot create", dir.display()))?;
            let p = dir.join("truth.csv");
            let f = File::create(&p).with_context(|| format!("{}: cannot create", p.display()))?;
            Some(Box::new(BufWriter::new(f)))
        }
        None => None,
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .context("tokio runtime")?;
    let clock = MonotonicClock::shared();
    let open = OpenOptions {
        clock: clock.clone(),
        ..Default::default()
    };
    let opts = BusLockstepOptions {
        end,
        pace,
        silence: PEER_SILENCE,
        wait_gateway,
    };
    // The server (its tasks on the runtime) lives until the run is over.
    let (bus, _server) = match transport {
        Transport::Listen(addr) => {
            let inproc = InprocBus::new(clock);
            let server = rt.block_on(SocketcandServer::bind(addr, inproc.clone(), bus_name))?;
            say(&format!("listening tcp://{}", server.local_addr()));
            (Bus::Inproc(inproc.handle()), Some(server))
        }
        Transport::SocketCan(iface) | Transport::Connect(iface) => {
            let b = rt
                .block_on(Bus::open(iface, &open))
                .with_context(|| format!("--bus {iface}"))?;
            say(&format!("ready {iface}"));
            (b, None)
        }
    };
    // Every frame goes out from this thread. On vcan the kernel queues a frame on the CPU that
    // sent it, so a sender that moves between CPUs can have a step's frames overtaken by its
    // SIM_CLOCK: pinned, it cannot (best effort: a refusal is a warning, and `done` says
    // `cpu=-`). Pinned after the runtime is built, so its I/O worker stays free to run anywhere.
    let pinned = cpu.and_then(|c| match wipcar_drivers::rt::pin_to_cpu(c) {
        Ok(()) => Some(c),
        Err(e) => {
            say(&format!("warning: --cpu {c}: not pinned ({e})"));
            None
        }
    });
    let _rt = rt.enter();
    let (sim, report) = bus_lockstep::run(vehicle, bus, &link, truth, opts)?;
    let truth = sim.truth();
    say(&format!(
        "done t={:.3}s steps={} frames_tx={} frames_rx={} rtf={:.2} stalls={} longest_stall_ms={:.1} cpu={} fell={}",
        truth.t,
        report.steps,
        report.frames_tx,
        report.frames_rx,
        report.pace.real_time_factor,
        report.pace.stalls,
        report.pace.longest_stall.as_secs_f64() * 1e3,
        pinned.map_or("-".to_string(), |c| c.to_string()),
        truth.fallen
    ));
    Ok(())
}
