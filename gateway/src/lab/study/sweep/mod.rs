//! The Monte-Carlo sweep (`wipcar-gateway study sweep` and `study merge`): N randomised cases
//! ([`draw`]), each with each controller through the lockstep gateway path of `demo --fast`
//! ([`case`]), on every core, in shards that merge ([`merge`]) into exactly what one run
//! writes: `cases.csv` ([`table`]), `summary.json` ([`stats`]) and the failure maps ([`plot`]).

pub mod case;
pub mod draw;
pub mod merge;
pub mod plot;
pub mod stats;
pub mod table;

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use wipcar_controller::ControllerKind;
use wipcar_dbc::Database;
use wipcar_sim_ecu::scenario::Scenario;

use self::case::{CaseOutcome, run_case, sweep_config};
use self::draw::CaseDraw;
use self::stats::{
    FORMAT, Shard, SweepIdentity, SweepSummary, build_identity, distributions, fnv1a64, summarise,
};
use crate::config::GatewayConfig;

/// A sweep could not run or its outputs could not be written; one line, naming the problem.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// A bad option.
    #[error("{0}")]
    Input(String),
    /// A case failed to run (not: the vehicle fell, which is an outcome).
    #[error("case {case} with {controller}: {reason}")]
    Case {
        /// The case index.
        case: u64,
        /// The controller.
        controller: String,
        /// Why.
        reason: String,
    },
    /// A file could not be read or written.
    #[error("{path}: {reason}")]
    File {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// Shards that do not make one sweep.
    #[error("merge: {0}")]
    Merge(String),
}

/// The most cases a sweep takes (ten million cases x three controllers of 30 s would run for
/// months on one machine; past that a count is a typing error).
pub const MAX_CASES: u64 = 10_000_000;

/// What to sweep.
#[derive(Debug, Clone)]
pub struct SweepPlan {
    /// The base scenario (its duration, references, settling time; the drawn parameters
    /// replace its own).
    pub base: Scenario,
    /// Cases in the whole sweep.
    pub cases: u64,
    /// The seed.
    pub seed: u64,
    /// The probability of an injected fault per case.
    pub fault_rate: f64,
    /// The controllers, in cases.csv's order.
    pub controllers: Vec<ControllerKind>,
    /// The part to run (`None`: all of it).
    pub shard: Option<Shard>,
}

impl SweepPlan {
    /// Checks the plan; the error names the option.
    pub fn check(&self) -> Result<(), SweepError> {
        let bad = |s: String| Err(SweepError::Input(s));
        if self.cases == 0 || self.cases > MAX_CASES {
            return bad(format!(
                "--cases {}: must be from 1 to {MAX_CASES}",
                self.cases
            ));
        }
        if !(0.0..=1.0).contains(&self.fault_rate) {
            return bad(format!(
                "--fault-rate {}: must be a probability from 0 to 1",
                self.fault_rate
            ));
        }
        if self.controllers.is_empty() {
            return bad("--controllers: name at least one controller".into());
        }
        if let Some(s) = self.shard
            && s.count > self.cases
        {
            return bad(format!(
                "--shard {}/{}: more shards than the {} cases (a shard would be empty)",
                s.index, s.count, self.cases
            ));
        }
        Ok(())
    }

    /// The sweep's identity.
    pub fn identity(&self) -> SweepIdentity {
        let base_json = serde_json::to_vec(&self.base).unwrap_or_default();
        SweepIdentity {
            format: FORMAT,
            cases: self.cases,
            seed: self.seed,
            fault_rate: self.fault_rate,
            controllers: self
                .controllers
                .iter()
                .map(|c| c.name().to_string())
                .collect(),
            scenario: self.base.name.clone(),
            scenario_digest: fnv1a64(&base_json),
            duration_s: self.base.duration_s,
            build: build_identity(),
            distributions: distributions(),
        }
    }

    /// The case indices this plan runs.
    pub fn range(&self) -> std::ops::Range<u64> {
        match self.shard {
            Some(s) => s.range(self.cases),
            None => 0..self.cases,
        }
    }
}

/// Parses `--shard I/K` (0 <= I < K); the error names the flag.
pub fn parse_shard(s: &str) -> Result<Shard, SweepError> {
    let bad = |why: &str| SweepError::Input(format!("--shard {s}: {why}"));
    let (i, k) = s
        .split_once('/')
        .ok_or_else(|| bad("expected I/K, shard I (from 0) of K"))?;
    let index: u64 = i
        .trim()
        .parse()
        .map_err(|_| bad("I is not a whole number"))?;
    let count: u64 = k
        .trim()
        .parse()
        .map_err(|_| bad("K is not a whole number"))?;
    if count == 0 {
        return Err(bad("K must be at least 1"));
    }
    if index >= count {
        return Err(bad(&format!(
            "shard {index} is out of range: shards are numbered 0 to {}",
            count - 1
        )));
    }
    Ok(Shard { index, count })
}

/// One case's results: its draw and each controller's outcome.
struct CaseResult {
    draw: CaseDraw,
    outcomes: Vec<CaseOutcome>,
}

/// What a finished sweep reports.
#[derive(Debug)]
pub struct SweepRun {
    /// summary.json's content.
    pub summary: SweepSummary,
    /// The files written.
    pub files: Vec<PathBuf>,
    /// Runs (case x controller) done.
    pub runs: u64,
}

/// Runs the plan on `jobs` threads (each takes the next case), with `progress` called after
/// each case with (done, total); writes DIR/cases.csv, DIR/summary.json and the plots.
pub fn run_sweep(
    plan: &SweepPlan,
    db: &Database,
    jobs: usize,
    out: &Path,
    progress: &(dyn Fn(u64, u64) + Sync),
) -> Result<SweepRun, SweepError> {
    plan.check()?;
    if jobs == 0 {
        return Err(SweepError::Input("--jobs 0: must be at least 1".into()));
    }
    std::fs::create_dir_all(out).map_err(|e| SweepError::File {
        path: out.to_path_buf(),
        reason: e.to_string(),
    })?;
    let configs: Vec<(ControllerKind, GatewayConfig)> = plan
        .controllers
        .iter()
        .map(|k| (*k, sweep_config(&plan.base, *k)))
        .collect();
    let range = plan.range();
    let total = range.end - range.start;
    let slots: Vec<Mutex<Option<CaseResult>>> = (0..total).map(|_| Mutex::new(None)).collect();
    let next = AtomicU64::new(0);
    let done = AtomicU64::new(0);
    let failed: Mutex<Option<SweepError>> = Mutex::new(None);
    let stop = AtomicBool::new(false);
    let worker = || {
        loop {
            if stop.load(Ordering::Relaxed) {
                return;
            }
            let k = next.fetch_add(1, Ordering::Relaxed);
            if k >= total {
                return;
            }
            match run_one(plan, db, &configs, range.start + k) {
                Ok(r) => {
                    if let Ok(mut slot) = slots[k as usize].lock() {
                        *slot = Some(r);
                    }
                    progress(done.fetch_add(1, Ordering::Relaxed) + 1, total);
                }
                Err(e) => {
                    stop.store(true, Ordering::Relaxed);
                    if let Ok(mut f) = failed.lock()
                        && f.is_none()
                    {
                        *f = Some(e);
                    }
                    return;
                }
            }
        }
    };
    std::thread::scope(|s| {
        for _ in 0..jobs.min(total as usize).max(1) {
            s.spawn(worker);
        }
    });
    if let Some(e) = failed.into_inner().ok().flatten() {
        return Err(e);
    }
    let mut lines = Vec::with_capacity(total as usize * plan.controllers.len());
    for (k, slot) in slots.into_iter().enumerate() {
        let r = slot
            .into_inner()
            .ok()
            .flatten()
            .ok_or_else(|| SweepError::Case {
                case: range.start + k as u64,
                controller: "-".into(),
                reason: "no result (a worker stopped)".into(),
            })?;
        let applied = r.draw.applied(plan.base.duration_s);
        for ((kind, _), o) in configs.iter().zip(&r.outcomes) {
            lines.push(table::format_row(&applied, kind.name(), o));
        }
    }
    let runs = lines.len() as u64;
    let (summary, files) = write_outputs(out, &plan.identity(), plan.shard, &lines)?;
    Ok(SweepRun {
        summary,
        files,
        runs,
    })
}

/// Case `index` with every controller.
fn run_one(
    plan: &SweepPlan,
    db: &Database,
    configs: &[(ControllerKind, GatewayConfig)],
    index: u64,
) -> Result<CaseResult, SweepError> {
    let draw = CaseDraw::draw(plan.seed, index, plan.fault_rate);
    let scenario = draw.scenario(&plan.base).map_err(|e| SweepError::Case {
        case: index,
        controller: "-".into(),
        reason: crate::commands::one_line(&e.to_string()),
    })?;
    let mut outcomes = Vec::with_capacity(configs.len());
    for (kind, cfg) in configs {
        let case_err = |reason: String| SweepError::Case {
            case: index,
            controller: kind.name().into(),
            reason,
        };
        let ran = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            run_case(&scenario, db, cfg)
        }))
        .map_err(|p| {
            let msg = p
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| p.downcast_ref::<String>().cloned())
                .unwrap_or_default();
            case_err(format!("panicked: {msg}"))
        })?;
        outcomes.push(ran.map_err(|e| case_err(e.to_string()))?);
    }
    Ok(CaseResult { draw, outcomes })
}

/// Writes cases.csv (the header and `lines`), summary.json (from `lines` read back) and the
/// failure maps.
pub(crate) fn write_outputs(
    out: &Path,
    identity: &SweepIdentity,
    shard: Option<Shard>,
    lines: &[String],
) -> Result<(SweepSummary, Vec<PathBuf>), SweepError> {
    let file_err = |path: &Path| {
        let path = path.to_path_buf();
        move |e: std::io::Error| SweepError::File {
            path,
            reason: e.to_string(),
        }
    };
    let rows = lines
        .iter()
        .map(|l| table::parse_row(l))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| SweepError::File {
            path: out.join("cases.csv"),
            reason: format!("a row does not read back: {e}"),
        })?;
    let csv_path = out.join("cases.csv");
    let mut text = table::header();
    text.push('\n');
    for l in lines {
        text.push_str(l);
        text.push('\n');
    }
    std::fs::write(&csv_path, text).map_err(file_err(&csv_path))?;
    let summary = summarise(identity, shard, &rows);
    let json_path = out.join("summary.json");
    let mut json = serde_json::to_string_pretty(&summary).map_err(|e| SweepError::File {
        path: json_path.clone(),
        reason: e.to_string(),
    })?;
    json.push('\n');
    std::fs::write(&json_path, json).map_err(file_err(&json_path))?;
    let mut files = vec![csv_path, json_path];
    files.extend(plot::failure_maps(out, &identity.controllers, &rows)?);
    Ok((summary, files))
}
