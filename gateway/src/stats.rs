//! Latency and jitter statistics without allocation per sample: a log-linear histogram
//! (128 sub-buckets per power of two, so a percentile is within 1 % of the true value) plus the
//! exact count, sum and maximum.
//!
//! Recording is O(1) and allocation-free (the buckets are allocated once in `new`), so the
//! control loop records every cycle; percentiles are computed when a summary is written.

use std::time::Duration;

const SUB_BITS: u32 = 7;
const SUB: usize = 1 << SUB_BITS;
/// Values up to 2^42 ns (about 73 minutes) are kept exactly in their bucket; larger ones clamp.
const MAX_EXP: usize = 42;

/// A histogram of durations, in nanoseconds.
#[derive(Debug, Clone)]
pub struct Histogram {
    buckets: Box<[u64]>,
    count: u64,
    sum_ns: u128,
    max_ns: u64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

fn bucket_of(ns: u64) -> usize {
    if ns < SUB as u64 {
        return ns as usize;
    }
    let exp = 63 - ns.leading_zeros() as usize; // ns >= 2^exp, exp >= SUB_BITS
    let exp = exp.min(MAX_EXP);
    let shift = exp - SUB_BITS as usize;
    let sub = ((ns >> shift) as usize).min(2 * SUB - 1) - SUB;
    SUB + (exp - SUB_BITS as usize) * SUB + sub
}

/// The upper edge of a bucket, ns (the value a percentile reports).
fn bucket_high(b: usize) -> u64 {
    if b < SUB {
        return b as u64;
    }
    let exp = (b - SUB) / SUB + SUB_BITS as usize;
    let sub = ((b - SUB) % SUB + SUB) as u64;
    let shift = exp - SUB_BITS as usize;
    ((sub + 1) << shift) - 1
}

impl Histogram {
    /// An empty histogram.
    pub fn new() -> Self {
        let n = SUB + (MAX_EXP + 1 - SUB_BITS as usize) * SUB;
        Histogram {
            buckets: vec![0; n].into_boxed_slice(),
            count: 0,
            sum_ns: 0,
            max_ns: 0,
        }
    }

    /// Records one value.
    pub fn record(&mut self, d: Duration) {
        let ns = u64::try_from(d.as_nanos()).unwrap_or(u64::MAX);
        self.record_ns(ns);
    }

    /// Records one value in nanoseconds.
    pub fn record_ns(&mut self, ns: u64) {
        let b = bucket_of(ns).min(self.buckets.len() - 1);
        self.buckets[b] += 1;
        self.count += 1;
        self.sum_ns += u128::from(ns);
        self.max_ns = self.max_ns.max(ns);
    }

    /// Number of values recorded.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Largest value, exact.
    pub fn max(&self) -> Duration {
        Duration::from_nanos(self.max_ns)
    }

    /// Mean value.
    pub fn mean(&self) -> Duration {
        if self.count == 0 {
            return Duration::ZERO;
        }
        Duration::from_nanos(
            u64::try_from(self.sum_ns / u128::from(self.count)).unwrap_or(u64::MAX),
        )
    }

    /// The `q`-quantile (0..=1): the smallest bucket edge with at least `q` of the values at or
    /// below it (never above the exact maximum). Zero when empty.
    pub fn quantile(&self, q: f64) -> Duration {
        if self.count == 0 {
            return Duration::ZERO;
        }
        let q = q.clamp(0.0, 1.0);
        let rank = ((q * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (b, &n) in self.buckets.iter().enumerate() {
            seen += n;
            if seen >= rank {
                return Duration::from_nanos(bucket_high(b).min(self.max_ns));
            }
        }
        self.max()
    }

    /// Quantile in microseconds, as summary.json reports it.
    pub fn quantile_us(&self, q: f64) -> f64 {
        self.quantile(q).as_secs_f64() * 1e6
    }

    /// Maximum in microseconds.
    pub fn max_us(&self) -> f64 {
        self.max().as_secs_f64() * 1e6
    }

    /// Forgets every value.
    pub fn clear(&mut self) {
        self.buckets.iter_mut().for_each(|b| *b = 0);
        self.count = 0;
        self.sum_ns = 0;
        self.max_ns = 0;
    }
}

/// Cycle timing: latency (IMU frame arrival to the cycle's last torque frame), period jitter
/// (|actual period - nominal|) and the measured rate.
#[derive(Debug, Clone)]
pub struct CycleTiming {
    nominal: Duration,
    /// Latency histogram.
    pub latency: Histogram,
    /// Jitter histogram.
    pub jitter: Histogram,
    /// Period jitter of the trigger frames' own arrival times (the IMU's jitter as the bus
    /// carried it): what the loop's jitter would be with an instant wake-up.
    pub trigger_jitter: Histogram,
    /// The latency's first part: trigger frame's arrival to the cycle's start (the wake-up).
    pub queued: Histogram,
    /// The latency's second part: the cycle's start to its last torque frame (the compute).
    pub compute: Histogram,
    last_trigger: Option<Duration>,
    last_start: Option<Duration>,
    first_start: Option<Duration>,
    cycles: u64,
    overruns: u64,
}

impl CycleTiming {
    /// Statistics for a loop of the given nominal period.
    pub fn new(nominal: Duration) -> Self {
        CycleTiming {
            nominal,
            latency: Histogram::new(),
            jitter: Histogram::new(),
            trigger_jitter: Histogram::new(),
            queued: Histogram::new(),
            compute: Histogram::new(),
            last_trigger: None,
            last_start: None,
            first_start: None,
            cycles: 0,
            overruns: 0,
        }
    }

    /// Records one cycle that started at `start`, `queued` after its trigger frame arrived
    /// (zero for a deadline cycle), and took `compute` to its last torque frame. The latency
    /// is their sum; one longer than the nominal period counts as an overrun. Returns whether
    /// it overran.
    pub fn record(&mut self, start: Duration, queued: Duration, compute: Duration) -> bool {
        let latency = queued + compute;
        self.queued.record(queued);
        self.compute.record(compute);
        if let Some(prev) = self.last_start {
            let period = start.saturating_sub(prev);
            let jitter = period.abs_diff(self.nominal);
            self.jitter.record(jitter);
        }
        self.first_start.get_or_insert(start);
        self.last_start = Some(start);
        self.latency.record(latency);
        self.cycles += 1;
        let overran = latency > self.nominal;
        if overran {
            self.overruns += 1;
        }
        overran
    }

    /// Records the arrival time of a cycle's trigger frame (call only for triggered cycles;
    /// a deadline cycle between two triggers breaks the chain).
    pub fn record_trigger(&mut self, at: Option<Duration>) {
        if let (Some(prev), Some(at)) = (self.last_trigger, at) {
            self.trigger_jitter
                .record(at.saturating_sub(prev).abs_diff(self.nominal));
        }
        self.last_trigger = at;
    }

    /// Counts an overrun found elsewhere (a deadline missed before the cycle started).
    pub fn count_overrun(&mut self) {
        self.overruns += 1;
    }

    /// Cycles recorded.
    pub fn cycles(&self) -> u64 {
        self.cycles
    }

    /// Overruns counted.
    pub fn overruns(&self) -> u64 {
        self.overruns
    }

    /// Cycles per second between the first and the last cycle start.
    pub fn rate_hz(&self) -> f64 {
        match (self.first_start, self.last_start) {
            (Some(a), Some(b)) if b > a && self.cycles > 1 => {
                (self.cycles - 1) as f64 / (b - a).as_secs_f64()
            }
            _ => 0.0,
        }
    }

    /// The nominal period.
    pub fn nominal(&self) -> Duration {
        self.nominal
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_are_monotonic_and_tight() {
        let mut prev = 0;
        for ns in (0u64..100_000).chain([1 << 20, (1 << 30) + 12345, u64::MAX / 2]) {
            let b = bucket_of(ns);
            assert!(b >= prev || ns > 100_000);
            prev = b;
            let high = bucket_high(b);
            assert!(high >= ns.min(bucket_high(bucket_of(1u64 << MAX_EXP))));
            if ns < (1 << MAX_EXP) {
                assert!(high as f64 <= ns as f64 * 1.01 + 1.0, "{ns} -> {high}");
            }
        }
    }

    #[test]
    fn quantiles_of_a_known_distribution() {
        let mut h = Histogram::new();
        assert_eq!(h.quantile(0.5), Duration::ZERO);
        for us in 1..=1000u64 {
            h.record(Duration::from_micros(us));
        }
        assert_eq!(h.count(), 1000);
        let p50 = h.quantile_us(0.5);
        let p99 = h.quantile_us(0.99);
        assert!((500.0..=505.0).contains(&p50), "{p50}");
        assert!((990.0..=1000.0).contains(&p99), "{p99}");
        assert_eq!(h.max(), Duration::from_micros(1000));
        assert_eq!(
            h.quantile(1.0),
            Duration::from_micros(1000),
            "capped at the exact max"
        );
        assert!((h.mean().as_secs_f64() * 1e6 - 500.5).abs() < 0.01);
        h.clear();
        assert_eq!(h.count(), 0);
        assert_eq!(h.max(), Duration::ZERO);
    }

    #[test]
    fn cycle_timing_counts_overruns_and_jitter() {
        let nominal = Duration::from_millis(2);
        let mut t = CycleTiming::new(nominal);
        let starts = [0u64, 2000, 4010, 6000, 8000];
        for (i, s) in starts.iter().enumerate() {
            let lat = if i == 3 { 2500 } else { 20 };
            t.record(
                Duration::from_micros(*s),
                Duration::from_micros(5),
                Duration::from_micros(lat - 5),
            );
        }
        assert_eq!(t.cycles(), 5);
        assert_eq!(t.latency.max(), Duration::from_micros(2500));
        assert_eq!(t.queued.max(), Duration::from_micros(5));
        assert_eq!(t.compute.max(), Duration::from_micros(2495));
        assert_eq!(t.overruns(), 1);
        assert_eq!(t.jitter.count(), 4);
        assert_eq!(t.jitter.max(), Duration::from_micros(10));
        assert!((t.rate_hz() - 500.0).abs() < 1e-9);
        t.count_overrun();
        assert_eq!(t.overruns(), 2);
    }
}
