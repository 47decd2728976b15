//! Optional real-time set-up of the control thread, behind `[realtime]` in the configuration:
//! locked memory (`mlockall`), SCHED_FIFO priority and CPU pinning.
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
    /// sched_setaffinity failed.
    #[error("realtime.cpu: cannot pin to CPU {cpu}: {err}")]
    Pin {
        /// The CPU asked for.
        cpu: usize,
        /// The OS error.
        err: nix::Error,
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

/// Applies priority and pinning to the calling thread (the control thread) when configured.
pub fn setup_control_thread(cfg: &RealtimeConfig) -> Result<(), RealtimeError> {
    if let Some(cpu) = cfg.cpu {
        use nix::sched::{CpuSet, sched_setaffinity};
        use nix::unistd::Pid;
        let mut set = CpuSet::new();
        set.set(cpu)
            .map_err(|err| RealtimeError::Pin { cpu, err })?;
        sched_setaffinity(Pid::from_raw(0), &set).map_err(|err| RealtimeError::Pin { cpu, err })?;
        tracing::info!(cpu, "control thread pinned");
    }
    if let Some(prio) = cfg.fifo_priority {
        set_fifo(prio).map_err(|err| RealtimeError::Fifo { prio, err })?;
        tracing::info!(prio, "control thread SCHED_FIFO");
    }
    Ok(())
}

/// SCHED_FIFO at `prio` for the calling thread (the bus I/O threads use it too, one below the
/// control thread, so a frame is handed on without waiting behind normal-priority work).
pub fn fifo_for_this_thread(prio: u8) -> std::io::Result<()> {
    set_fifo(prio)
}

/// SCHED_FIFO for the calling thread. nix has no wrapper for sched_setscheduler, so this is the
/// one place of the crate that calls libc directly.
#[allow(unsafe_code)]
fn set_fifo(prio: u8) -> std::io::Result<()> {
    let param = libc::sched_param {
        sched_priority: libc::c_int::from(prio),
    };
    // SAFETY: `param` is a valid, initialised sched_param that outlives the call; pid 0 means
    // the calling thread; the call reads the struct and does not keep the pointer.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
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
