//! Injected time: every timestamp in this crate comes from a [`Clock`], never from
//! `Instant::now()` directly, so the same code runs in real time and in virtual time.

use std::fmt;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use crate::Error;

/// A monotonic time source.
///
/// Contract:
/// - `now()` MUST be monotonic: a later call MUST NOT return a smaller value than an earlier one.
/// - `now()` MUST be cheap and MUST NOT block (it is called once per frame).
/// - The value is the time since the clock's own epoch (its creation for [`MonotonicClock`],
///   zero for [`VirtualClock`]); it has no relation to wall-clock time.
pub trait Clock: Send + Sync + fmt::Debug {
    /// The time elapsed since the clock's epoch.
    fn now(&self) -> Duration;
}

/// A clock shared between the bus, the nodes and the loops that use it.
pub type SharedClock = Arc<dyn Clock>;

impl<C: Clock + ?Sized> Clock for Arc<C> {
    fn now(&self) -> Duration {
        (**self).now()
    }
}

impl<C: Clock + ?Sized> Clock for &C {
    fn now(&self) -> Duration {
        (**self).now()
    }
}

/// Real time: `std::time::Instant` measured from the moment the clock was created.
#[derive(Debug, Clone, Copy)]
pub struct MonotonicClock {
    epoch: Instant,
}

impl MonotonicClock {
    /// A clock whose epoch is now.
    pub fn new() -> Self {
        MonotonicClock {
            epoch: Instant::now(),
        }
    }

    /// A clock with a given epoch (several clocks with the same epoch agree).
    pub fn with_epoch(epoch: Instant) -> Self {
        MonotonicClock { epoch }
    }

    /// The instant this clock counts from.
    pub fn epoch(&self) -> Instant {
        self.epoch
    }

    /// This clock, shared.
    pub fn shared() -> SharedClock {
        Arc::new(MonotonicClock::new())
    }
}

impl Default for MonotonicClock {
    fn default() -> Self {
        MonotonicClock::new()
    }
}

impl Clock for MonotonicClock {
    fn now(&self) -> Duration {
        self.epoch.elapsed()
    }
}

/// Virtual time, set or advanced by hand (tests, lock-step simulation).
///
/// Clones share one time value: advancing one clone advances all of them. Time only moves when
/// [`VirtualClock::advance`] or [`VirtualClock::set`] is called, so a run driven by it is
/// deterministic. Resolution is one nanosecond; the range is about 584 years.
#[derive(Debug, Clone, Default)]
pub struct VirtualClock {
    nanos: Arc<AtomicU64>,
}

fn to_nanos(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

impl VirtualClock {
    /// A virtual clock at time zero.
    pub fn new() -> Self {
        VirtualClock::default()
    }

    /// A virtual clock starting at `t`.
    pub fn starting_at(t: Duration) -> Self {
        VirtualClock {
            nanos: Arc::new(AtomicU64::new(to_nanos(t))),
        }
    }

    /// Move time forward by `dt` (saturating at the end of the range). Returns the new time.
    pub fn advance(&self, dt: Duration) -> Duration {
        let dt = to_nanos(dt);
        let prev = self
            .nanos
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| {
                Some(n.saturating_add(dt))
            })
            .unwrap_or_else(|n| n);
        Duration::from_nanos(prev.saturating_add(dt))
    }

    /// Set the time to `t`. Fails (and leaves the clock unchanged) if `t` is earlier than the
    /// current time: a clock never goes backwards.
    pub fn set(&self, t: Duration) -> Result<(), Error> {
        let target = to_nanos(t);
        self.nanos
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| {
                (target >= n).then_some(target)
            })
            .map(|_| ())
            .map_err(|n| Error::ClockBackwards {
                now: Duration::from_nanos(n),
                requested: t,
            })
    }

    /// This clock as a [`SharedClock`] (the clone shares the time value).
    pub fn shared(&self) -> SharedClock {
        Arc::new(self.clone())
    }
}

impl Clock for VirtualClock {
    fn now(&self) -> Duration {
        Duration::from_nanos(self.nanos.load(Ordering::Acquire))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn virtual_clock_is_shared_and_never_goes_back() {
        let a = VirtualClock::new();
        let b = a.clone();
        assert_eq!(b.now(), Duration::ZERO);
        assert_eq!(
            a.advance(Duration::from_millis(2)),
            Duration::from_millis(2)
        );
        assert_eq!(b.now(), Duration::from_millis(2));
        b.set(Duration::from_millis(10)).expect("forward is fine");
        assert_eq!(a.now(), Duration::from_millis(10));
        let err = a
            .set(Duration::from_millis(5))
            .expect_err("backwards refused");
        assert!(matches!(err, Error::ClockBackwards { .. }), "{err}");
        assert_eq!(a.now(), Duration::from_millis(10));
        let shared: SharedClock = a.shared();
        a.advance(Duration::from_micros(1));
        assert_eq!(shared.now(), Duration::from_micros(10_001));
    }

    #[test]
    fn monotonic_clock_moves_forward() {
        let c = MonotonicClock::new();
        let t0 = c.now();
        let t1 = c.now();
        assert!(t1 >= t0);
        let same = MonotonicClock::with_epoch(c.epoch());
        assert!(same.now() >= t1);
    }
}
