//! Optional real-time set-up, behind `[realtime]` in the configuration: locked memory
//! (`mlockall`), a PM QoS CPU latency request (`/dev/cpu_dma_latency`), and the control
//! thread's SCHED_FIFO priority and CPU pinning.
//!
//! Each step fails with an error that says which permission it needs; the service refuses to
//! start rather than run with less than the configuration asked for.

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

/// Applies priority and pinning to the calling thread (the control thread) when configured,
/// and always a 1 us timer slack, so a deadline wake-up is not up to 50 us late.
pub fn setup_control_thread(cfg: &RealtimeConfig) -> Result<(), RealtimeError> {
    if let Err(e) = wipcar_drivers::rt::set_timer_slack(1_000) {
        tracing::debug!(error = %e, "control thread keeps the default timer slack");
    }
    if let Some(cpu) = cfg.cpu {
        wipcar_drivers::rt::pin_to_cpu(cpu).map_err(|err| RealtimeError::Pin { cpu, err })?;
        tracing::info!(cpu, "control thread pinned");
    }
    if let Some(prio) = cfg.fifo_priority {
        wipcar_drivers::rt::set_fifo(prio).map_err(|err| RealtimeError::Fifo { prio, err })?;
        tracing::info!(prio, "control thread SCHED_FIFO");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nothing_configured_is_a_no_op() {
        let cfg = RealtimeConfig::default();
        assert!(lock_memory(&cfg).is_ok());
        assert!(setup_control_thread(&cfg).is_ok());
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
    fn pinning_to_a_missing_cpu_names_the_key() {
        let cfg = RealtimeConfig {
            cpu: Some(100_000),
            ..RealtimeConfig::default()
        };
        let err = setup_control_thread(&cfg).expect_err("no such CPU");
        assert!(err.to_string().contains("realtime.cpu"), "{err}");
    }

    #[test]
    fn pinning_to_cpu_0_works() {
        // Run in its own thread so the test harness thread keeps its affinity.
        let h = std::thread::spawn(|| {
            setup_control_thread(&RealtimeConfig {
                cpu: Some(0),
                ..RealtimeConfig::default()
            })
            .is_ok()
        });
        assert!(h.join().unwrap_or(false));
    }
}
