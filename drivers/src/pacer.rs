//! Pacing a lockstep run to the wall clock.
//!
//! In lockstep the simulated vehicle and the gateway advance together on simulated time; nothing
//! in either reads the wall clock, so how fast the world runs is this module's choice alone:
//! simulated time `t` is due at wall time `epoch + t / pace`. [`Pacer::wait_for`] sleeps until the
//! next step is due. A host that stalls (a stopped process, a hypervisor that did not schedule
//! the VM, a swap storm) cannot fire a timeout, because simulated time does not move meanwhile.
//! A stall is [`STALL`] or more of wall time between the return of one wait and the next call
//! (a slice's own work takes microseconds), or a wake-up that much late; it is counted with its
//! length. The world then catches up (the next steps run unpaced until it is back on schedule),
//! so ordinary stalls of tens of milliseconds do not stretch a 30 s run; when the world is
//! [`PAUSE`] or more behind, the epoch moves by that instead: the world paused for the stall and
//! resumes where it stopped, rather than rushing through seconds of simulated time.
//!
//! Unpaced (`--fast`) runs use [`Pacer::unpaced`], which never sleeps; it still counts stalls
//! and measures the real-time factor achieved.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// The wall time away (or the wake-up lateness) that counts as a host stall.
pub const STALL: Duration = Duration::from_millis(10);

/// The longest single sleep of a wait (the stop flag is looked at in between).
pub const SLEEP_STEP: Duration = Duration::from_millis(10);

/// The lateness past which the world pauses (the schedule moves by the stall) instead of
/// catching up.
pub const PAUSE: Duration = Duration::from_millis(250);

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
    /// Wall time at which the previous wait returned.
    returned: Duration,
    /// Set: waits return at once.
    stop: Option<Arc<AtomicBool>>,
}

impl<C: WallClock> Pacer<C> {
    /// A pacer at `pace` times real time (`pace` finite and > 0, checked by the caller's option
    /// parsing), with simulated time 0 due now.
    pub fn paced(clock: C, pace: f64) -> Self {
        Self::new(clock, Some(pace))
    }

    /// A pacer that never sleeps (it still measures the real-time factor).
    pub fn unpaced(clock: C) -> Self {
        Self::new(clock, None)
    }

    fn new(clock: C, pace: Option<f64>) -> Self {
        let now = clock.now();
        Pacer {
            clock,
            pace,
            epoch: now,
            started: now,
            last_sim: Duration::ZERO,
            stalls: 0,
            longest_stall: Duration::ZERO,
            returned: now,
            stop: None,
        }
    }

    /// Waits until simulated time `sim` is due on the wall clock (at once when unpaced, or when
    /// the host is already late: then the world catches up, or from [`PAUSE`] of lateness on,
    /// the epoch moves by it, so that the world paused rather than rushed). Counts a stall when
    /// [`STALL`] or more passed since the previous wait returned.
    pub fn wait_for(&mut self, sim: Duration) {
        self.last_sim = self.last_sim.max(sim);
        let now = self.clock.now();
        self.count_stall(now.saturating_sub(self.returned));
        if let Some(pace) = self.pace {
            // Saturating: a pace the caller did not bound must not panic here.
            let lag =
                Duration::try_from_secs_f64(sim.as_secs_f64() / pace).unwrap_or(Duration::MAX);
            let due = self.epoch.saturating_add(lag);
            if now < due {
                self.sleep_until(due);
                // A wake-up that late is the host stalling too.
                self.count_stall(self.clock.now().saturating_sub(due));
            } else if now - due >= PAUSE {
                self.epoch += now - due;
            }
        }
        self.returned = self.clock.now();
    }

    /// Sleeps until `due` in steps of at most [`SLEEP_STEP`], returning early once the stop
    /// flag is set (a slow pace must not hold up Ctrl-C).
    fn sleep_until(&self, due: Duration) {
        loop {
            let now = self.clock.now();
            if now >= due
                || self
                    .stop
                    .as_ref()
                    .is_some_and(|s| s.load(Ordering::Relaxed))
            {
                return;
            }
            self.clock.sleep_until(due.min(now + SLEEP_STEP));
        }
    }

    /// Ends every wait early once `stop` is set.
    pub fn with_stop(mut self, stop: Arc<AtomicBool>) -> Self {
        self.stop = Some(stop);
        self
    }

    fn count_stall(&mut self, away: Duration) {
        if away >= STALL {
            self.stalls += 1;
            self.longest_stall = self.longest_stall.max(away);
        }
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
    fn a_long_stall_pauses_the_world_and_is_counted() {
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
        assert_eq!(r.longest_stall, ms(500));
        p.wait_for(ms(104));
        assert_eq!(wall.now.get(), ms(602));
    }

    #[test]
    fn a_short_stall_is_counted_once_and_caught_up() {
        let wall = FakeWall::default();
        let mut p = Pacer::paced(&wall, 1.0);
        p.wait_for(ms(100));
        // 40 ms lost: the next steps run at once until the schedule is met again.
        wall.now.set(ms(140));
        let sleeps = wall.sleeps.get();
        for k in 51..=60 {
            p.wait_for(ms(2 * k));
            wall.now.set(wall.now.get() + ms(1)); // each step takes 1 ms
        }
        assert_eq!(wall.sleeps.get(), sleeps, "caught up without sleeping");
        let r = p.report();
        assert_eq!(r.stalls, 1, "one stall, not one per late step");
        assert_eq!(r.longest_stall, ms(40));
        // Back on the original schedule: 200 ms of simulated time due at 200 ms.
        for k in 61..=100 {
            p.wait_for(ms(2 * k));
        }
        assert_eq!(wall.now.get(), ms(200));
        assert_eq!(p.report().stalls, 1);
    }

    #[test]
    fn lateness_below_the_stall_threshold_is_caught_up_and_not_counted() {
        let wall = FakeWall::default();
        let mut p = Pacer::paced(&wall, 1.0);
        p.wait_for(ms(10));
        wall.now.set(ms(17)); // a slice that took 7 ms
        let sleeps = wall.sleeps.get();
        p.wait_for(ms(12));
        assert_eq!(wall.sleeps.get(), sleeps, "late: no sleep");
        p.wait_for(ms(20));
        assert_eq!(wall.now.get(), ms(20), "back on the original schedule");
        assert_eq!(p.report().stalls, 0);
    }

    #[test]
    fn unpaced_runs_count_stalls_too() {
        let wall = FakeWall::default();
        let mut p = Pacer::unpaced(&wall);
        p.wait_for(ms(2));
        wall.now.set(ms(30));
        p.wait_for(ms(4));
        let r = p.report();
        assert_eq!((r.stalls, r.longest_stall), (1, ms(30)));
    }

    #[test]
    fn a_set_stop_flag_ends_a_long_wait() {
        let wall = FakeWall::default();
        let stop = Arc::new(AtomicBool::new(false));
        let mut p = Pacer::paced(&wall, 0.001).with_stop(stop.clone());
        p.wait_for(ms(2));
        assert_eq!(
            wall.now.get(),
            ms(2000),
            "2 ms at 0.001x: 2 s, in 10 ms sleeps"
        );
        assert_eq!(wall.sleeps.get(), 200);
        stop.store(true, Ordering::Relaxed);
        p.wait_for(ms(4));
        assert_eq!(wall.now.get(), ms(2000), "stopped: no sleep");
    }

    #[test]
    fn an_absurd_pace_does_not_panic() {
        let wall = FakeWall::default();
        let stop = Arc::new(AtomicBool::new(true));
        let mut p = Pacer::paced(&wall, 1e-300).with_stop(stop);
        p.wait_for(ms(2));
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
