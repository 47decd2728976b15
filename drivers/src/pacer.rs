//! Pacing a lockstep run to the wall clock.
//!
//! In lockstep the simulated vehicle and the gateway advance together on simulated time; nothing
//! in either reads the wall clock, so how fast the world runs is this module's choice alone:
//! simulated time `t` is due at wall time `epoch + t / pace`. [`Pacer::wait_for`] sleeps until the
//! next step is due; when the host was late by [`STALL`] or more (a stopped process, a hypervisor
//! that did not schedule the VM, a swap storm), the lateness is counted as a stall and the epoch
//! moves by it: the world paused for the stall, it does not rush to catch up afterwards. Lateness
//! below [`STALL`] is caught up by not sleeping, so ordinary sleep overshoot does not stretch the
//! run.
//!
//! Unpaced (`--fast`) runs use [`Pacer::unpaced`], which never sleeps and reports only the
//! real-time factor achieved.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// The lateness that counts as a host stall (and shifts the epoch).
pub const STALL: Duration = Duration::from_millis(10);

/// The wall clock the pacer reads and sleeps on (the monotonic clock in production; tests
/// advance a fake by hand).
pub trait WallClock {
    /// Time since an arbitrary origin fixed when the clock was made.
    fn now(&self) -> Duration;
    /// Sleeps until [`WallClock::now`] reaches `t` (returns at once when it has).
    fn sleep_until(&self, t: Duration);
}

/// [`WallClock`] on the monotonic clock ([`Instant`]).
#[derive(Debug, Clone, Copy)]
pub struct MonotonicWall {
    origin: Instant,
}

impl MonotonicWall {
    /// A clock whose origin is now.
    pub fn new() -> Self {
        MonotonicWall {
            origin: Instant::now(),
        }
    }
}

impl Default for MonotonicWall {
    fn default() -> Self {
        Self::new()
    }
}

impl WallClock for MonotonicWall {
    fn now(&self) -> Duration {
        self.origin.elapsed()
    }

    fn sleep_until(&self, t: Duration) {
        let now = self.now();
        if t > now {
            std::thread::sleep(t - now);
        }
    }
}

/// How time ran, for summary.json's `clock` block.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaceReport {
    /// The requested pace (simulated seconds per wall second), `None` when unpaced.
    pub pace: Option<f64>,
    /// Simulated time over wall time, as achieved.
    pub real_time_factor: f64,
    /// Host stalls of [`STALL`] or more that were absorbed.
    pub stalls: u64,
    /// The longest of them.
    pub longest_stall: Duration,
}

/// Paces simulated time to a [`WallClock`]. See the module documentation.
#[derive(Debug)]
pub struct Pacer<C: WallClock> {
    clock: C,
    pace: Option<f64>,
    /// Wall time at which simulated time 0 was (or would have been) due.
    epoch: Duration,
    started: Duration,
    last_sim: Duration,
    stalls: u64,
    longest_stall: Duration,
}

impl<C: WallClock> Pacer<C> {
    /// A pacer at `pace` times real time (`pace` finite and > 0, checked by the caller's option
    /// parsing), with simulated time 0 due now.
    pub fn paced(clock: C, pace: f64) -> Self {
        let now = clock.now();
        Pacer {
            clock,
            pace: Some(pace),
            epoch: now,
            started: now,
            last_sim: Duration::ZERO,
            stalls: 0,
            longest_stall: Duration::ZERO,
        }
    }

    /// A pacer that never sleeps (it still measures the real-time factor).
    pub fn unpaced(clock: C) -> Self {
        let now = clock.now();
        Pacer {
            clock,
            pace: None,
            epoch: now,
            started: now,
            last_sim: Duration::ZERO,
            stalls: 0,
            longest_stall: Duration::ZERO,
        }
    }

    /// Waits until simulated time `sim` is due on the wall clock (at once when unpaced, or when
    /// the host is already late); a lateness of [`STALL`] or more is a stall: counted, and the
    /// epoch moves by it so that the world paused rather than skipped.
    pub fn wait_for(&mut self, sim: Duration) {
        self.last_sim = self.last_sim.max(sim);
        let Some(pace) = self.pace else {
            return;
        };
        let due = self.epoch + sim.div_f64(pace);
        let now = self.clock.now();
        if now >= due {
            let late = now - due;
            if late >= STALL {
                self.stalls += 1;
                self.longest_stall = self.longest_stall.max(late);
                self.epoch += late;
            }
            return;
        }
        self.clock.sleep_until(due);
    }

    /// How time ran so far.
    pub fn report(&self) -> PaceReport {
        let wall = self.clock.now().saturating_sub(self.started);
        let real_time_factor = if wall.is_zero() {
            0.0
        } else {
            self.last_sim.as_secs_f64() / wall.as_secs_f64()
        };
        PaceReport {
            pace: self.pace,
            real_time_factor,
            stalls: self.stalls,
            longest_stall: self.longest_stall,
        }
    }
}

/// A thread that watches for host stalls beside a wall-clock run: it sleeps 1 ms at a time, and
/// a wake-up [`STALL`] or more later than asked is a stall (the figures a wall-clock run reports
/// next to its latencies; nothing is paused).
#[derive(Debug)]
pub struct StallDetector {
    stop: Arc<AtomicBool>,
    thread: std::thread::JoinHandle<(u64, Duration)>,
    started: Instant,
}

impl StallDetector {
    /// Starts the watching thread.
    pub fn start() -> std::io::Result<Self> {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::Builder::new()
            .name("stall-detector".into())
            .spawn(move || {
                let tick = Duration::from_millis(1);
                let (mut stalls, mut longest) = (0u64, Duration::ZERO);
                while !flag.load(Ordering::Relaxed) {
                    let before = Instant::now();
                    std::thread::sleep(tick);
                    let late = before.elapsed().saturating_sub(tick);
                    if late >= STALL {
                        stalls += 1;
                        longest = longest.max(late);
                    }
                }
                (stalls, longest)
            })?;
        Ok(StallDetector {
            stop,
            thread,
            started: Instant::now(),
        })
    }

    /// Stops the thread; `sim` is the simulated time the run covered (for the real-time factor).
    pub fn finish(self, sim: Duration) -> PaceReport {
        self.stop.store(true, Ordering::Relaxed);
        let wall = self.started.elapsed();
        let (stalls, longest_stall) = self.thread.join().unwrap_or_default();
        PaceReport {
            pace: None,
            real_time_factor: if wall.is_zero() {
                0.0
            } else {
                sim.as_secs_f64() / wall.as_secs_f64()
            },
            stalls,
            longest_stall,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::Cell;

    /// A wall clock that moves only when slept on or pushed by the test.
    #[derive(Default)]
    struct FakeWall {
        now: Cell<Duration>,
        sleeps: Cell<u32>,
    }

    impl WallClock for &FakeWall {
        fn now(&self) -> Duration {
            self.now.get()
        }
        fn sleep_until(&self, t: Duration) {
            self.sleeps.set(self.sleeps.get() + 1);
            if t > self.now.get() {
                self.now.set(t);
            }
        }
    }

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    #[test]
    fn paced_at_one_sleeps_to_each_step_and_counts_no_stall() {
        let wall = FakeWall::default();
        let mut p = Pacer::paced(&wall, 1.0);
        for k in 1..=1000 {
            p.wait_for(ms(2 * k));
        }
        assert_eq!(wall.now.get(), ms(2000));
        assert_eq!(wall.sleeps.get(), 1000);
        let r = p.report();
        assert_eq!(r.stalls, 0);
        assert!((r.real_time_factor - 1.0).abs() < 1e-12, "{r:?}");
    }

    #[test]
    fn speed_scales_the_wall_time() {
        let wall = FakeWall::default();
        let mut p = Pacer::paced(&wall, 4.0);
        p.wait_for(ms(2000));
        assert_eq!(wall.now.get(), ms(500));
        assert!((p.report().real_time_factor - 4.0).abs() < 1e-12);
    }

    #[test]
    fn a_stall_pauses_the_world_and_is_counted() {
        let wall = FakeWall::default();
        let mut p = Pacer::paced(&wall, 1.0);
        p.wait_for(ms(100));
        assert_eq!(wall.now.get(), ms(100));
        // The host stops for 500 ms between two steps.
        wall.now.set(ms(600));
        p.wait_for(ms(102));
        // Not slept (late), counted, and the next step is due 2 ms after the stall ended.
        let r = p.report();
        assert_eq!(r.stalls, 1);
        assert_eq!(r.longest_stall, ms(498));
        p.wait_for(ms(104));
        assert_eq!(wall.now.get(), ms(602));
    }

    #[test]
    fn lateness_below_the_stall_threshold_is_caught_up() {
        let wall = FakeWall::default();
        let mut p = Pacer::paced(&wall, 1.0);
        p.wait_for(ms(10));
        wall.now.set(ms(19)); // a sleep that overshot by 7 ms
        let sleeps = wall.sleeps.get();
        p.wait_for(ms(12));
        assert_eq!(wall.sleeps.get(), sleeps, "late: no sleep");
        p.wait_for(ms(20));
        assert_eq!(wall.now.get(), ms(20), "back on the original schedule");
        assert_eq!(p.report().stalls, 0);
    }

    #[test]
    fn unpaced_never_sleeps() {
        let wall = FakeWall::default();
        let mut p = Pacer::unpaced(&wall);
        for k in 1..=100 {
            p.wait_for(ms(2 * k));
        }
        assert_eq!(wall.sleeps.get(), 0);
        wall.now.set(ms(1));
        let r = p.report();
        assert_eq!(r.pace, None);
        assert!((r.real_time_factor - 200.0).abs() < 1e-9, "{r:?}");
    }
}
