//! The simulated vehicle as a second process (`wipcar-sim-ecu`, beside the gateway's binary),
//! for the two-process demo on SocketCAN or socketcand: started, its standard output copied to
//! sim/stdout.txt, and stopped (SIGTERM, then SIGKILL) when dropped while it still runs.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, Result, anyhow};
use wipcar_drivers::BusAddr;

/// What the vehicle process is started with.
pub struct SimArgs<'a> {
    /// The bus, as the gateway was given it (for messages).
    pub bus_arg: &'a str,
    /// The bus, parsed (not in-process).
    pub addr: &'a BusAddr,
    /// Its run length, s.
    pub duration_s: f64,
    /// Its output directory (truth.csv, can.log, stdout.txt).
    pub dir: &'a Path,
    /// The scenario file (None: its built-in paper scenario).
    pub scenario: Option<&'a Path>,
    /// The DBC file (None: the built-in one, written to `dir`).
    pub dbc: Option<&'a Path>,
    /// The CPU to pin its timing thread to.
    pub cpu: Option<usize>,
    /// SCHED_FIFO priority it inherits (best effort).
    pub fifo_priority: Option<u8>,
    /// More arguments (the clock: `--clock lockstep --fast`).
    pub extra: &'a [String],
    /// The configuration's `[dbc.e2e]`, passed on as `--e2e`, so that the vehicle protects
    /// and checks its messages as the gateway does.
    pub e2e: &'a std::collections::BTreeMap<String, crate::config::E2eSetting>,
}

/// The simulated vehicle's process and the thread that copies its standard output to
/// sim/stdout.txt. Dropped while it still runs (an error on the way), it is stopped: SIGTERM,
/// then SIGKILL after a second.
pub struct SimProcess {
    child: std::process::Child,
    stdout_copy: Option<std::thread::JoinHandle<()>>,
}

impl SimProcess {
    /// Starts it; returns it and the address the gateway opens (the socketcand server it
    /// reports listening on, or the SocketCAN interface).
    pub fn start(a: &SimArgs<'_>) -> Result<(SimProcess, String)> {
        let sim_bus = match a.addr {
            BusAddr::Socketcand { host, port, .. } => format!("tcp://{host}:{port}"),
            BusAddr::SocketCan { iface } => iface.clone(),
            BusAddr::Inproc => return Err(anyhow!("the in-process bus needs no second process")),
        };
        let mut cmd = std::process::Command::new(sim_binary());
        cmd.arg("--bus")
            .arg(&sim_bus)
            .arg("--duration")
            .arg(format!("{}", a.duration_s))
            .arg("--out")
            .arg(a.dir)
            .args(a.extra)
            .stdout(std::process::Stdio::piped());
        if let Some(s) = a.scenario {
            cmd.arg("--scenario").arg(s);
        }
        if let Some(c) = a.cpu {
            cmd.arg("--cpu").arg(c.to_string());
        }
        for (message, e) in a.e2e {
            let id = e.data_id.map(|d| format!(":{d}")).unwrap_or_default();
            cmd.arg("--e2e").arg(format!("{message}={}{id}", e.profile));
        }
        if let Some(d) = a.dbc {
            cmd.arg("--dbc").arg(d);
        } else {
            let dbc = a.dir.join("wipcar.dbc");
            std::fs::write(&dbc, super::demo::WIPCAR_DBC)?;
            cmd.arg("--dbc").arg(&dbc);
        }
        // Spawned from a thread at SCHED_FIFO (when configured, best effort): the simulated
        // vehicle inherits it, so its frames keep their slots on a busy machine.
        let prio = a.fifo_priority.map(|p| p.saturating_sub(1).max(1));
        let spawned = std::thread::spawn(move || {
            if let Some(p) = prio {
                let _ = wipcar_drivers::rt::set_fifo(p);
            }
            cmd.spawn()
        })
        .join()
        .map_err(|_| anyhow!("spawning wipcar-sim-ecu panicked"))?
        .with_context(|| {
            format!(
                "--bus {}: cannot start {}",
                a.bus_arg,
                sim_binary().display()
            )
        })?;
        // From here on an early return (an error below) stops the vehicle too.
        let mut sim = SimProcess {
            child: spawned,
            stdout_copy: None,
        };
        let first = sim.copy_stdout(a)?;
        let gw_addr = match a.addr {
            BusAddr::Socketcand { .. } => first
                .trim()
                .strip_prefix("listening ")
                .ok_or_else(|| {
                    anyhow!(
                        "--bus {}: wipcar-sim-ecu did not start its server ({})",
                        a.bus_arg,
                        first.trim()
                    )
                })?
                .to_string(),
            _ => sim_bus,
        };
        Ok((sim, gw_addr))
    }

    /// Its standard output goes to sim/stdout.txt (its `listening` line over TCP, and its
    /// closing `done` line: frames, lateness, SCHED_FIFO, CPU), drained by a thread so it never
    /// writes into a full pipe. Returns the first line over TCP (empty otherwise).
    fn copy_stdout(&mut self, a: &SimArgs<'_>) -> Result<String> {
        let out = self
            .child
            .stdout
            .take()
            .ok_or_else(|| anyhow!("sim stdout"))?;
        let mut reader = std::io::BufReader::new(out);
        let mut first = String::new();
        // Over TCP its `listening` line; in lockstep on SocketCAN its `ready IFACE` line (its
        // socket is open: the gateway's first SIM_SYNC cannot be missed).
        if matches!(a.addr, BusAddr::Socketcand { .. }) || !a.extra.is_empty() {
            std::io::BufRead::read_line(&mut reader, &mut first)?;
        }
        let stdout_path = a.dir.join("stdout.txt");
        let mut sim_stdout = std::fs::File::create(&stdout_path)
            .with_context(|| format!("cannot create {}", stdout_path.display()))?;
        sim_stdout.write_all(first.as_bytes())?;
        self.stdout_copy = Some(std::thread::spawn(move || {
            let _ = std::io::copy(&mut reader, &mut sim_stdout);
        }));
        Ok(first)
    }

    /// Waits up to `within` for it to end by itself.
    pub fn wait_for(
        &mut self,
        within: Duration,
    ) -> std::io::Result<Option<std::process::ExitStatus>> {
        let t0 = std::time::Instant::now();
        loop {
            if let Some(st) = self.child.try_wait()? {
                return Ok(Some(st));
            }
            if t0.elapsed() >= within {
                return Ok(None);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Once it has ended: waits for the copy of its standard output to reach the end of the
    /// pipe, so sim/stdout.txt is complete.
    pub fn stdout_complete(&mut self) {
        if let Some(copy) = self.stdout_copy.take() {
            let _ = copy.join();
        }
    }

    /// SIGTERM (it stops within one slot, flushes its logs, prints its `done` line), and SIGKILL
    /// if it has not ended after `grace`. The exit status, if it ended.
    pub fn stop(&mut self, grace: Duration) -> Option<std::process::ExitStatus> {
        use nix::sys::signal::{Signal, kill};
        if let Ok(pid) = i32::try_from(self.child.id()) {
            let _ = kill(nix::unistd::Pid::from_raw(pid), Signal::SIGTERM);
        }
        match self.wait_for(grace) {
            Ok(Some(st)) => Some(st),
            _ => {
                let _ = self.child.kill();
                self.child.wait().ok()
            }
        }
    }

    /// The end of a run: it ends by itself shortly after the gateway (its duration is longer);
    /// one still held on its stand (never armed) is stopped, with SIGTERM first so it flushes
    /// its logs and prints its closing line.
    pub fn finish(mut self) -> Result<()> {
        let status = match self.wait_for(Duration::from_secs(5))? {
            Some(st) => Some(st),
            None => {
                tracing::warn!("wipcar-sim-ecu did not end by itself: stopped");
                self.stop(Duration::from_secs(2))
            }
        };
        if status.is_some_and(|s| !s.success()) {
            tracing::warn!(?status, "wipcar-sim-ecu exited with an error");
        }
        self.stdout_complete();
        Ok(())
    }
}

impl SimProcess {
    /// The end of a lockstep run: it ends by itself once the gateway acknowledged the last step;
    /// an exit with an error (its one-line reason is on its standard error) is an error here.
    pub fn finish_lockstep(mut self) -> Result<()> {
        let status = match self.wait_for(Duration::from_secs(10))? {
            Some(st) => st,
            None => {
                self.stop(Duration::from_secs(1));
                return Err(anyhow!(
                    "wipcar-sim-ecu did not end after the last step: stopped"
                ));
            }
        };
        self.stdout_complete();
        if !status.success() {
            return Err(anyhow!("wipcar-sim-ecu exited with {status}"));
        }
        Ok(())
    }
}

impl Drop for SimProcess {
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            self.stop(Duration::from_secs(1));
        }
    }
}

/// The wipcar-sim-ecu binary beside this one, else the one on PATH.
fn sim_binary() -> PathBuf {
    let exe = std::env::current_exe().ok();
    if let Some(dir) = exe.as_ref().and_then(|e| e.parent()) {
        let p = dir.join("wipcar-sim-ecu");
        if p.exists() {
            return p;
        }
    }
    PathBuf::from("wipcar-sim-ecu")
}
