//! Optional real-time set-up, behind `[realtime]` in the configuration: locked memory
//! (`mlockall`), a PM QoS CPU latency request (`/dev/cpu_dma_latency`), and the control
//! thread's SCHED_FIFO priority and CPU pinning.
//!
//! Each step fails with an error that says which permission it needs. Locked memory and the
//! CPU latency request are taken at start, and the service refuses to start without them; the
//! control thread's pinning and priority are applied on that thread once it runs, and each
//! refusal is logged as a warning (the loop then runs without it).

use crate::config::RealtimeConfig;

/// A real-time set-up step that failed.
#[derive(Debug, thiserror::Error)]
pub enum RealtimeError {
    /// mlockall failed.
    #[error(
        "realtime.lock_memory: mlockall failed: {0} (needs CAP_IPC_LOCK or LimitMEMLOCK=infinity)"
    )]
    LockMemory(nix::Error),
    /// sched_setscheduler failed.
    #[error(
        "realtime.fifo_priority: SCHED_FIFO priority {prio} refused: {err} (needs CAP_SYS_NICE or LimitRTPRIO)"
    )]
    Fifo {
        /// The priority asked for.
        prio: u8,
        /// The OS error.
        err: std::io::Error,
    },
    /// /dev/cpu_dma_latency could not be held.
    #[error("realtime.cpu_dma_latency_us: cannot hold /dev/cpu_dma_latency: {0} (needs root)")]
    CpuDmaLatency(std::io::Error),
    /// sched_setaffinity failed.
    #[error("realtime.cpu: cannot pin to CPU {cpu}: {err}")]
    Pin {
        /// The CPU asked for.
        cpu: usize,
        /// The OS error.
        err: std::io::Error,
    },
}

/// Locks the process's memory (call once, early) when configured.
pub fn lock_memory(cfg: &RealtimeConfig) -> Result<(), RealtimeError> {
    if cfg.lock_memory {
        use nix::sys::mman::{MlockAllFlags, mlockall};
        mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE)
            .map_err(RealtimeError::LockMemory)?;
        tracing::info!("memory locked (mlockall)");
    }
    Ok(())
}

/// A held PM QoS CPU latency request: the kernel keeps it while this lives (the file stays
/// open), and drops it when it is dropped or the process ends.
#[derive(Debug)]
pub struct CpuLatencyGuard {
    _file: std::fs::File,
    us: u32,
}

impl CpuLatencyGuard {
    /// The latency held, microseconds.
    pub fn us(&self) -> u32 {
        self.us
    }
}

/// Holds `/dev/cpu_dma_latency` at `realtime.cpu_dma_latency_us` when configured (None when it
/// is not). The kernel reads one native-endian i32 and keeps the request while the file is open.
pub fn hold_cpu_latency(cfg: &RealtimeConfig) -> Result<Option<CpuLatencyGuard>, RealtimeError> {
    let Some(us) = cfg.cpu_dma_latency_us else {
        return Ok(None);
    };
    use std::io::Write;
    let value = i32::try_from(us).map_err(|_| {
        RealtimeError::CpuDmaLatency(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("{us} us is out of range"),
        ))
    })?;
    let mut file = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/cpu_dma_latency")
        .map_err(RealtimeError::CpuDmaLatency)?;
    file.write_all(&value.to_ne_bytes())
        .map_err(RealtimeError::CpuDmaLatency)?;
    tracing::info!(us, "CPU latency held (/dev/cpu_dma_latency)");
    Ok(Some(CpuLatencyGuard { _file: file, us }))
}

/// Applies pinning and priority to the calling thread (the control thread) when configured,
/// each on its own (a refused pin still leaves SCHED_FIFO, and the other way round), and always
/// a 1 us timer slack, so a deadline wake-up is not up to 50 us late
/// ([`wipcar_drivers::rt::setup_realtime_thread`]). Returns what was refused.
pub fn setup_control_thread(cfg: &RealtimeConfig) -> Vec<RealtimeError> {
    let setup = wipcar_drivers::rt::setup_realtime_thread(cfg.cpu, cfg.fifo_priority);
    if let Err(e) = setup.slack {
        tracing::debug!(error = %e, "control thread keeps the default timer slack");
    }
    let mut refused = Vec::new();
    match setup.pin {
        Some((cpu, Ok(()))) => tracing::info!(cpu, "control thread pinned"),
        Some((cpu, Err(err))) => refused.push(RealtimeError::Pin { cpu, err }),
        None => {}
    }
    match setup.fifo {
        Some((prio, Ok(()))) => tracing::info!(prio, "control thread SCHED_FIFO"),
        Some((prio, Err(err))) => refused.push(RealtimeError::Fifo { prio, err }),
        None => {}
    }
    refused
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nothing_configured_is_a_no_op() {
        let cfg = RealtimeConfig::default();
        assert!(lock_memory(&cfg).is_ok());
        assert!(setup_control_thread(&cfg).is_empty());
    }

    #[test]
    fn cpu_latency_is_held_only_when_configured_and_a_refusal_names_the_key() {
        assert!(
            hold_cpu_latency(&RealtimeConfig::default())
                .expect("nothing asked")
                .is_none()
        );
        let cfg = RealtimeConfig {
            cpu_dma_latency_us: Some(0),
            ..RealtimeConfig::default()
        };
        // Root (this machine, CI) holds it; anyone else gets an error naming the key.
        match hold_cpu_latency(&cfg) {
            Ok(Some(g)) => assert_eq!(g.us(), 0),
            Ok(None) => panic!("configured but not held"),
            Err(e) => assert!(e.to_string().contains("realtime.cpu_dma_latency_us"), "{e}"),
        }
    }

    #[test]
    fn pinning_to_a_missing_cpu_names_the_key_and_still_sets_the_priority() {
        // In its own thread, so the harness thread keeps its scheduling.
        let h = std::thread::spawn(|| {
            let refused = setup_control_thread(&RealtimeConfig {
                cpu: Some(100_000),
                fifo_priority: Some(1),
                ..RealtimeConfig::default()
            });
            (refused, thread_policy())
        });
        let (refused, policy) = h.join().expect("thread");
        assert!(
            refused
                .iter()
                .any(|e| e.to_string().contains("realtime.cpu")),
            "{refused:?}"
        );
        if refused
            .iter()
            .any(|e| matches!(e, RealtimeError::Fifo { .. }))
        {
            // Without CAP_SYS_NICE the priority is refused too, and says so.
            assert_ne!(policy, SCHED_FIFO);
        } else {
            assert_eq!(policy, SCHED_FIFO, "a refused pin left SCHED_FIFO unset");
        }
    }

    const SCHED_FIFO: u32 = 1;

    /// The calling thread's scheduling policy, field 41 of /proc/thread-self/stat.
    fn thread_policy() -> u32 {
        let stat = std::fs::read_to_string("/proc/thread-self/stat").expect("stat");
        let (_, rest) = stat.rsplit_once(')').expect("comm");
        // Fields from the 3rd (state) on; policy is the 41st.
        rest.split_whitespace()
            .nth(41 - 3)
            .and_then(|f| f.parse().ok())
            .expect("policy field")
    }

    #[test]
    fn pinning_to_an_allowed_cpu_works() {
        // Run in its own thread so the test harness thread keeps its affinity.
        let h = std::thread::spawn(|| {
            let cpu = wipcar_drivers::rt::allowed_cpus().expect("affinity")[0];
            setup_control_thread(&RealtimeConfig {
                cpu: Some(cpu),
                ..RealtimeConfig::default()
            })
            .is_empty()
        });
        assert!(h.join().unwrap_or(false));
    }
}
