//! The sweep's `summary.json`: what the sweep was (its identity, which a merge checks), and per
//! controller the failures with their 95 % Wilson interval and the p50/p90/p99 of each metric.
//! Computed from cases.csv's rows only ([`summarise`]), so a merge of shards gives the same file
//! as one process.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::draw::{DISTRIBUTIONS, Uniform};
use super::table::CaseRow;
use crate::lab::metrics::METRIC_KEYS;

/// What a sweep is: two shards belong to one sweep when their identities are equal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepIdentity {
    /// The format of cases.csv and of the draws (bumped when either changes).
    pub format: u32,
    /// Cases in the whole sweep.
    pub cases: u64,
    /// The seed.
    pub seed: u64,
    /// The probability of an injected fault per case.
    pub fault_rate: f64,
    /// The controllers, in cases.csv's order.
    pub controllers: Vec<String>,
    /// The base scenario's name.
    pub scenario: String,
    /// FNV-1a 64 of the base scenario's JSON form, hex (a changed base file is another sweep).
    pub scenario_digest: String,
    /// The length of each run, s (the base scenario's, or `--duration`).
    pub duration_s: f64,
    /// The build that ran it: package version, target and a digest of the binary
    /// ([`build_identity`]); shards of two builds are two sweeps, since a changed controller,
    /// model or maths library changes the outcomes without changing anything else here.
    pub build: String,
    /// The distributions the cases were drawn from.
    pub distributions: Vec<Distribution>,
}

/// A distribution as summary.json lists it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Distribution {
    /// The parameter.
    pub name: String,
    /// Uniform from.
    pub low: f64,
    /// Uniform to.
    pub high: f64,
}

impl From<&Uniform> for Distribution {
    fn from(u: &Uniform) -> Self {
        Distribution {
            name: u.name.to_string(),
            low: u.low,
            high: u.high,
        }
    }
}

/// The format number of [`SweepIdentity`].
pub const FORMAT: u32 = 2;

/// The distributions of this build.
pub fn distributions() -> Vec<Distribution> {
    DISTRIBUTIONS.iter().map(Distribution::from).collect()
}

/// This build: `wipcar-gateway <version> <arch>-<os>, binary <digest>`, the digest a 64-bit
/// FNV-1a over the running executable's 8-byte words (read once per process, about 20 ms for
/// a 70 MB binary; `unknown` when the executable cannot be read).
pub fn build_identity() -> String {
    static BUILD: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    BUILD
        .get_or_init(|| {
            let digest = std::env::current_exe()
                .and_then(std::fs::read)
                .map(|bytes| {
                    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
                    let mut words = bytes.chunks_exact(8);
                    for w in &mut words {
                        let mut b = [0u8; 8];
                        b.copy_from_slice(w);
                        h ^= u64::from_le_bytes(b);
                        h = h.wrapping_mul(0x0100_0000_01b3);
                    }
                    for b in words.remainder() {
                        h ^= u64::from(*b);
                        h = h.wrapping_mul(0x0100_0000_01b3);
                    }
                    format!("{h:016x} ({} bytes)", bytes.len())
                })
                .unwrap_or_else(|_| "unknown".into());
            format!(
                "wipcar-gateway {} {}-{}, binary {digest}",
                env!("CARGO_PKG_VERSION"),
                std::env::consts::ARCH,
                std::env::consts::OS
            )
        })
        .clone()
}

/// FNV-1a, 64 bit: a stable digest for telling two base scenarios apart (not a security hash;
/// std's `DefaultHasher` is not stable across Rust releases).
pub fn fnv1a64(bytes: &[u8]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// Which part of the sweep a directory holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// 0-based.
    pub index: u64,
    /// Shards in all.
    pub count: u64,
}

impl Shard {
    /// The cases of this shard: a contiguous block, the first `cases % count` shards one case
    /// longer.
    pub fn range(&self, cases: u64) -> std::ops::Range<u64> {
        let per = cases / self.count;
        let extra = cases % self.count;
        let start = self.index * per + self.index.min(extra);
        let len = per + u64::from(self.index < extra);
        start..start + len
    }
}

/// A proportion with its 95 % Wilson score interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Rate {
    /// How many.
    pub count: u64,
    /// count / runs.
    pub rate: f64,
    /// The 95 % interval's low end.
    pub ci95_low: f64,
    /// Its high end.
    pub ci95_high: f64,
}

/// `count` of `n` with its 95 % Wilson score interval (z = 1.959964). n = 0 gives NaN rate and
/// the interval [0, 1].
pub fn wilson(count: u64, n: u64) -> Rate {
    const Z: f64 = 1.959_963_984_540_054;
    if n == 0 {
        return Rate {
            count,
            rate: f64::NAN,
            ci95_low: 0.0,
            ci95_high: 1.0,
        };
    }
    let nf = n as f64;
    let p = count as f64 / nf;
    let z2 = Z * Z;
    let centre = (p + z2 / (2.0 * nf)) / (1.0 + z2 / nf);
    let half = Z / (1.0 + z2 / nf) * (p * (1.0 - p) / nf + z2 / (4.0 * nf * nf)).sqrt();
    Rate {
        count,
        rate: p,
        ci95_low: (centre - half).max(0.0),
        ci95_high: (centre + half).min(1.0),
    }
}

/// The p50, p90 and p99 of a metric.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Percentiles {
    /// Median.
    pub p50: f64,
    /// 90th percentile.
    pub p90: f64,
    /// 99th percentile.
    pub p99: f64,
}

/// The nearest-rank percentile `q` (0..1] of sorted `xs` (NaN when empty).
fn nearest_rank(xs: &[f64], q: f64) -> f64 {
    if xs.is_empty() {
        return f64::NAN;
    }
    let rank = (q * xs.len() as f64).ceil() as usize;
    xs[rank.clamp(1, xs.len()) - 1]
}

/// One controller's results.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ControllerStats {
    /// The controller.
    pub controller: String,
    /// Cases run.
    pub runs: u64,
    /// Cases where it fell.
    pub fell: Rate,
    /// Cases that did not meet the acceptance bounds (fallen ones included).
    pub outside_bounds: Rate,
    /// Each metric's percentiles over the cases that did not fall (summary.json's metric keys;
    /// `settle_s` left out).
    pub metrics_up: BTreeMap<String, Percentiles>,
}

/// summary.json of a sweep or of one shard.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SweepSummary {
    /// What the sweep is.
    pub sweep: SweepIdentity,
    /// The shard this directory holds; `null` for the whole sweep.
    pub shard: Option<Shard>,
    /// Cases in this directory.
    pub cases_run: u64,
    /// Per controller, in the sweep's order.
    pub controllers: Vec<ControllerStats>,
}

/// The summary of `rows` (cases.csv's rows of this directory).
pub fn summarise(identity: &SweepIdentity, shard: Option<Shard>, rows: &[CaseRow]) -> SweepSummary {
    let mut cases: Vec<u64> = rows.iter().map(|r| r.case).collect();
    cases.dedup();
    let controllers = identity
        .controllers
        .iter()
        .map(|c| {
            let mine: Vec<&CaseRow> = rows.iter().filter(|r| &r.controller == c).collect();
            let n = mine.len() as u64;
            let fell = mine.iter().filter(|r| r.fell).count() as u64;
            let out = mine.iter().filter(|r| !r.within_bounds).count() as u64;
            let up: Vec<&&CaseRow> = mine.iter().filter(|r| !r.fell).collect();
            let mut metrics_up = BTreeMap::new();
            for (k, key) in METRIC_KEYS.iter().enumerate().skip(1) {
                let mut xs: Vec<f64> = up.iter().map(|r| metric(r, k)).collect();
                xs.sort_by(f64::total_cmp);
                metrics_up.insert(
                    key.to_string(),
                    Percentiles {
                        p50: nearest_rank(&xs, 0.50),
                        p90: nearest_rank(&xs, 0.90),
                        p99: nearest_rank(&xs, 0.99),
                    },
                );
            }
            ControllerStats {
                controller: c.clone(),
                runs: n,
                fell: wilson(fell, n),
                outside_bounds: wilson(out, n),
                metrics_up,
            }
        })
        .collect();
    SweepSummary {
        sweep: identity.clone(),
        shard,
        cases_run: cases.len() as u64,
        controllers,
    }
}

/// The failure table (markdown): per controller, the fallen and the outside-bounds cases with
/// their rates and 95 % intervals, and the p50/p99 of heading RMS error and max |tilt| of the
/// cases that stayed up.
pub fn failure_table(s: &SweepSummary) -> String {
    let pct = |r: &Rate| {
        format!(
            "{} ({:.2} %, {:.2}..{:.2} %)",
            r.count,
            r.rate * 100.0,
            r.ci95_low * 100.0,
            r.ci95_high * 100.0
        )
    };
    let mut t = String::from(
        "| controller | runs | fell (rate, 95 % CI) | outside bounds (rate, 95 % CI) | heading RMS p50 / p99 (rad) | max abs tilt p50 / p99 (rad) |\n| --- | --- | --- | --- | --- | --- |\n",
    );
    for c in &s.controllers {
        let p = |k: &str| c.metrics_up.get(k).copied();
        let cell = |x: Option<Percentiles>| {
            x.map_or_else(String::new, |x| format!("{:.4} / {:.4}", x.p50, x.p99))
        };
        t += &format!(
            "| {} | {} | {} | {} | {} | {} |\n",
            c.controller,
            c.runs,
            pct(&c.fell),
            pct(&c.outside_bounds),
            cell(p("heading_rms_error_rad")),
            cell(p("tilt_max_abs_rad"))
        );
    }
    t
}

/// Metric `k` of [`METRIC_KEYS`] of a row.
fn metric(r: &CaseRow, k: usize) -> f64 {
    r.metrics.to_array()[k]
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// Values from Wilson (1927) / the usual tables: 0 of 10 -> [0, 0.2775]; 5 of 10 ->
    /// [0.2366, 0.7634]; 1 of 1000 -> [0.000177, 0.005643].
    #[test]
    fn wilson_intervals_match_the_tables() {
        let close = |a: f64, b: f64| (a - b).abs() < 5e-5;
        let r = wilson(0, 10);
        assert!(
            close(r.ci95_low, 0.0) && close(r.ci95_high, 0.2775),
            "{r:?}"
        );
        let r = wilson(5, 10);
        assert!(
            close(r.ci95_low, 0.2366) && close(r.ci95_high, 0.7634),
            "{r:?}"
        );
        let r = wilson(1, 1000);
        assert!(
            close(r.ci95_low, 0.000177) && close(r.ci95_high, 0.005643),
            "{r:?}"
        );
        assert_eq!(wilson(1, 1000).rate, 0.001);
    }

    #[test]
    fn shards_partition_the_cases_in_order() {
        for (cases, count) in [(10u64, 3u64), (1, 1), (1000, 7), (5, 5)] {
            let mut next = 0;
            for index in 0..count {
                let r = Shard { index, count }.range(cases);
                assert_eq!(r.start, next);
                assert!(r.end - r.start >= cases / count);
                next = r.end;
            }
            assert_eq!(next, cases);
        }
    }

    #[test]
    fn nearest_rank_percentiles() {
        let xs: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(nearest_rank(&xs, 0.5), 50.0);
        assert_eq!(nearest_rank(&xs, 0.9), 90.0);
        assert_eq!(nearest_rank(&xs, 0.99), 99.0);
        assert_eq!(nearest_rank(&[7.0], 0.99), 7.0);
        assert!(nearest_rank(&[], 0.5).is_nan());
    }

    #[test]
    fn fnv_digest_is_the_published_one() {
        // FNV-1a 64 test vectors (Fowler, Noll, Vo): "" and "a".
        assert_eq!(fnv1a64(b""), "cbf29ce484222325");
        assert_eq!(fnv1a64(b"a"), "af63dc4c8601ec8c");
    }
}
