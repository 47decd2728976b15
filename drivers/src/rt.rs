//! Real-time set-up of the calling thread, shared by the gateway's control thread and the
//! simulated vehicle's timing thread: SCHED_FIFO priority, CPU pinning and timer slack.
//!
//! Every call acts on the calling thread only and returns the OS error on refusal; both users
//! go on without what was refused and say so (the gateway logs a warning per refusal, the
//! simulated vehicle also reports it in its closing line).

use std::io;

/// SCHED_FIFO at `prio` (1..=99) for the calling thread. Needs CAP_SYS_NICE or an
/// `RLIMIT_RTPRIO` of at least `prio`.
pub fn set_fifo(prio: u8) -> io::Result<()> {
    if !(1..=99).contains(&prio) {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("SCHED_FIFO priority {prio}: must be 1..=99"),
        ));
    }
    sched_fifo(prio)
}

/// nix has no wrapper for sched_setscheduler, so this is the one direct libc call.
#[allow(unsafe_code)]
fn sched_fifo(prio: u8) -> io::Result<()> {
    let param = libc::sched_param {
        sched_priority: libc::c_int::from(prio),
    };
    // SAFETY: `param` is a valid, initialised sched_param that outlives the call; pid 0 means
    // the calling thread; the call only reads the struct and does not keep the pointer.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

/// What [`setup_realtime_thread`] asked for and how each request went (None: not asked).
#[derive(Debug)]
pub struct ThreadSetup {
    /// Setting the 1 us timer slack.
    pub slack: io::Result<()>,
    /// The CPU asked for, and the pinning's result.
    pub pin: Option<(usize, io::Result<()>)>,
    /// The SCHED_FIFO priority asked for, and its result.
    pub fifo: Option<(u8, io::Result<()>)>,
}

/// The set-up of a thread that must wake on time (a control loop, a simulated ECU's send
/// slots): a 1 us timer slack (a deadline wake-up is then not up to Linux's default 50 us
/// late), pinning to `cpu` and SCHED_FIFO at `fifo`, each applied on its own (a refused
/// pin still leaves the priority, and the other way round).
pub fn setup_realtime_thread(cpu: Option<usize>, fifo: Option<u8>) -> ThreadSetup {
    ThreadSetup {
        slack: set_timer_slack(1_000),
        pin: cpu.map(|c| (c, pin_to_cpu(c))),
        fifo: fifo.map(|p| (p, set_fifo(p))),
    }
}

/// Pins the calling thread to CPU `cpu`.
pub fn pin_to_cpu(cpu: usize) -> io::Result<()> {
    use nix::sched::{CpuSet, sched_setaffinity};
    use nix::unistd::Pid;
    let mut set = CpuSet::new();
    set.set(cpu).map_err(io::Error::from)?;
    sched_setaffinity(Pid::from_raw(0), &set).map_err(io::Error::from)
}

/// The CPUs the calling thread may run on (its affinity mask), in order.
pub fn allowed_cpus() -> io::Result<Vec<usize>> {
    use nix::sched::{CpuSet, sched_getaffinity};
    use nix::unistd::Pid;
    let set = sched_getaffinity(Pid::from_raw(0)).map_err(io::Error::from)?;
    Ok((0..CpuSet::count())
        .filter(|&c| set.is_set(c).unwrap_or(false))
        .collect())
}

/// While it lives, the calling thread (and so every thread it spawns, which inherits its
/// affinity mask) stays off one CPU: the control thread's, so that the recorders and other
/// helper threads started for a run do not take that CPU from the loop. Dropped, it restores
/// the calling thread's mask. See [`keep_off_cpu`].
#[derive(Debug)]
pub struct OffCpu {
    previous: Option<nix::sched::CpuSet>,
}

impl OffCpu {
    /// Whether the mask was changed (false: the CPU was not in it, or it was the only one).
    pub fn active(&self) -> bool {
        self.previous.is_some()
    }
}

impl Drop for OffCpu {
    fn drop(&mut self) {
        if let Some(set) = self.previous.take() {
            let _ = nix::sched::sched_setaffinity(nix::unistd::Pid::from_raw(0), &set);
        }
    }
}

/// Takes `cpu` out of the calling thread's affinity mask until the guard is dropped, so the
/// threads it spawns meanwhile start on the other CPUs. Nothing changes when `cpu` is not in
/// the mask, or is the only CPU in it (a thread needs one).
pub fn keep_off_cpu(cpu: usize) -> io::Result<OffCpu> {
    use nix::sched::{sched_getaffinity, sched_setaffinity};
    use nix::unistd::Pid;
    let previous = sched_getaffinity(Pid::from_raw(0)).map_err(io::Error::from)?;
    let allowed = allowed_cpus()?;
    if !allowed.contains(&cpu) || allowed.len() < 2 {
        return Ok(OffCpu { previous: None });
    }
    let mut without = previous;
    without.unset(cpu).map_err(io::Error::from)?;
    sched_setaffinity(Pid::from_raw(0), &without).map_err(io::Error::from)?;
    Ok(OffCpu {
        previous: Some(previous),
    })
}

/// Timer slack of the calling thread, in nanoseconds. Linux's default of 50 us lets a sleep
/// end up to that much late, so timers can be grouped; a thread that must wake on time (a
/// control loop's deadline, a simulated ECU's send slot) sets it to 1 us.
pub fn set_timer_slack(ns: u64) -> io::Result<()> {
    let ns = libc::c_ulong::try_from(ns).unwrap_or(libc::c_ulong::MAX);
    nix::sys::prctl::set_timerslack(ns).map_err(io::Error::from)
}

/// The calling thread's timer slack, in nanoseconds.
pub fn timer_slack() -> io::Result<u64> {
    let ns = nix::sys::prctl::get_timerslack().map_err(io::Error::from)?;
    Ok(u64::try_from(ns).unwrap_or(0))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn threads_spawned_while_off_a_cpu_start_without_it_and_the_mask_comes_back() {
        std::thread::spawn(|| {
            let before = allowed_cpus().unwrap();
            let cpu = before[0];
            let guard = keep_off_cpu(cpu).unwrap();
            let child = std::thread::spawn(allowed_cpus).join().unwrap().unwrap();
            if before.len() >= 2 {
                assert!(guard.active());
                let mut expect = before.clone();
                expect.retain(|&c| c != cpu);
                assert_eq!(
                    child, expect,
                    "a spawned thread inherits the mask without {cpu}"
                );
                assert_eq!(allowed_cpus().unwrap(), expect);
            } else {
                // One CPU: a thread needs it, so nothing changes.
                assert!(!guard.active());
                assert_eq!(child, before);
            }
            drop(guard);
            assert_eq!(allowed_cpus().unwrap(), before, "the mask is restored");
            // A CPU outside the mask changes nothing.
            assert!(!keep_off_cpu(100_000).unwrap().active());
        })
        .join()
        .unwrap();
    }

    #[test]
    fn timer_slack_is_set_and_read_back() {
        // In a thread of its own, so the test harness's thread keeps its slack.
        std::thread::spawn(|| {
            set_timer_slack(1_000).unwrap();
            assert_eq!(timer_slack().unwrap(), 1_000);
            set_timer_slack(50_000).unwrap();
            assert_eq!(timer_slack().unwrap(), 50_000);
        })
        .join()
        .unwrap();
    }

    #[test]
    fn pinning_to_an_allowed_cpu_works_and_a_missing_cpu_is_refused() {
        std::thread::spawn(|| {
            let cpus = allowed_cpus().unwrap();
            assert!(!cpus.is_empty(), "a running thread has a CPU");
            let last = *cpus.last().unwrap();
            pin_to_cpu(last).unwrap();
            assert_eq!(
                allowed_cpus().unwrap(),
                vec![last],
                "the mask is that one CPU"
            );
            let e = pin_to_cpu(100_000).expect_err("no such CPU");
            assert_eq!(e.kind(), io::ErrorKind::InvalidInput, "{e}");
        })
        .join()
        .unwrap();
    }

    #[test]
    fn fifo_priority_out_of_range_is_refused_before_the_os() {
        for p in [0u8, 100, 255] {
            let e = set_fifo(p).expect_err("out of range");
            assert!(e.to_string().contains("1..=99"), "{e}");
        }
    }
}
