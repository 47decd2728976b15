//! `study merge DIR... --out DIR`: shards of one sweep joined into what one process writes. A
//! merge refuses, with one line naming the directory, anything that would make a wrong result:
//! shards of different sweeps, a shard twice or missing, a directory that is not a shard (or is
//! already a whole sweep), a cases.csv whose rows are not exactly its shard's cases.

use std::path::{Path, PathBuf};

use super::draw::CaseDraw;
use super::stats::{FORMAT, Shard, SweepIdentity, SweepSummary};
use super::table;
use super::{SweepError, write_outputs};

/// One shard directory, read and checked against itself.
struct ShardDir {
    dir: PathBuf,
    identity: SweepIdentity,
    shard: Shard,
    lines: Vec<String>,
}

fn read(dir: &Path) -> Result<ShardDir, SweepError> {
    let err = |why: String| SweepError::Merge(format!("{}: {why}", dir.display()));
    let summary_path = dir.join("summary.json");
    let text =
        std::fs::read_to_string(&summary_path).map_err(|e| err(format!("summary.json: {e}")))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| err(format!("summary.json: {e}")))?;
    let identity: SweepIdentity = serde_json::from_value(v["sweep"].clone())
        .map_err(|e| err(format!("summary.json is not a sweep's ({e})")))?;
    let shard: Option<Shard> = serde_json::from_value(v["shard"].clone())
        .map_err(|e| err(format!("summary.json: shard: {e}")))?;
    let shard = shard.ok_or_else(|| err("holds a whole sweep, not a shard".into()))?;
    if identity.format != FORMAT {
        return Err(err(format!(
            "summary.json is format {}, this build reads format {FORMAT} (another version of wipcar)",
            identity.format
        )));
    }
    if identity.cases == 0 || identity.cases > super::MAX_CASES || shard.count > identity.cases {
        return Err(err(format!(
            "summary.json: {} cases in {} shards is not a sweep this build writes",
            identity.cases, shard.count
        )));
    }
    if shard.count == 0 || shard.index >= shard.count {
        return Err(err(format!(
            "shard {}/{} is out of range",
            shard.index, shard.count
        )));
    }
    let csv_path = dir.join("cases.csv");
    let csv = std::fs::read_to_string(&csv_path).map_err(|e| err(format!("cases.csv: {e}")))?;
    if !csv.ends_with('\n') {
        return Err(err(
            "cases.csv does not end with a newline: cut short (a copy that did not finish?)".into(),
        ));
    }
    let mut it = csv.lines();
    if it.next() != Some(table::header().as_str()) {
        return Err(err(
            "cases.csv: the header is not this build's (another version of wipcar?)".into(),
        ));
    }
    let lines: Vec<String> = it.map(str::to_string).collect();
    let expect = shard.range(identity.cases);
    let per = identity.controllers.len() as u64;
    if lines.len() as u64 != (expect.end - expect.start) * per {
        return Err(err(format!(
            "cases.csv has {} rows, shard {}/{} of {} cases x {} controllers needs {} (an unfinished shard?)",
            lines.len(),
            shard.index,
            shard.count,
            identity.cases,
            per,
            (expect.end - expect.start) * per
        )));
    }
    for (n, line) in lines.iter().enumerate() {
        let row =
            table::parse_row(line).map_err(|e| err(format!("cases.csv line {}: {e}", n + 2)))?;
        let case = expect.start + n as u64 / per;
        let controller = &identity.controllers[n % per as usize];
        if row.case != case || &row.controller != controller {
            return Err(err(format!(
                "cases.csv line {}: case {} {}, expected case {case} {controller}",
                n + 2,
                row.case,
                row.controller
            )));
        }
        // The drawn columns must be what the sweep's seed draws for the case (an edited or
        // foreign row is refused, not merged).
        let drawn =
            CaseDraw::draw(identity.seed, case, identity.fault_rate).applied(identity.duration_s);
        let prefix = table::draw_columns(&drawn, controller);
        if !(line.starts_with(&prefix) && line.as_bytes().get(prefix.len()) == Some(&b',')) {
            return Err(err(format!(
                "cases.csv line {}: the drawn parameters of case {case} are not what seed {} draws",
                n + 2,
                identity.seed
            )));
        }
    }
    Ok(ShardDir {
        dir: dir.to_path_buf(),
        identity,
        shard,
        lines,
    })
}

/// Merges the shard directories `dirs` into `out`.
pub fn merge(dirs: &[PathBuf], out: &Path) -> Result<(SweepSummary, Vec<PathBuf>), SweepError> {
    if dirs.is_empty() {
        return Err(SweepError::Merge(
            "name the shard directories to merge".into(),
        ));
    }
    let mut shards = dirs
        .iter()
        .map(|d| read(d))
        .collect::<Result<Vec<_>, _>>()?;
    let first = &shards[0];
    for s in &shards[1..] {
        if s.identity != first.identity {
            return Err(SweepError::Merge(format!(
                "{} and {} are shards of different sweeps ({})",
                first.dir.display(),
                s.dir.display(),
                difference(&first.identity, &s.identity)
            )));
        }
        if s.shard.count != first.shard.count {
            return Err(SweepError::Merge(format!(
                "{} is shard {}/{} but {} is shard {}/{}: one sweep cut two ways",
                first.dir.display(),
                first.shard.index,
                first.shard.count,
                s.dir.display(),
                s.shard.index,
                s.shard.count
            )));
        }
    }
    shards.sort_by_key(|s| s.shard.index);
    for w in shards.windows(2) {
        if w[0].shard.index == w[1].shard.index {
            return Err(SweepError::Merge(format!(
                "{} and {} are both shard {}/{}",
                w[0].dir.display(),
                w[1].dir.display(),
                w[0].shard.index,
                w[0].shard.count
            )));
        }
    }
    let count = shards[0].shard.count;
    if let Some(missing) = (0..count).find(|i| !shards.iter().any(|s| s.shard.index == *i)) {
        return Err(SweepError::Merge(format!(
            "shard {missing}/{count} is missing ({} of {count} given)",
            shards.len()
        )));
    }
    std::fs::create_dir_all(out).map_err(|e| SweepError::File {
        path: out.to_path_buf(),
        reason: e.to_string(),
    })?;
    let identity = shards[0].identity.clone();
    let lines: Vec<String> = shards.into_iter().flat_map(|s| s.lines).collect();
    write_outputs(out, &identity, None, &lines)
}

/// What differs between two identities, for the error.
fn difference(a: &SweepIdentity, b: &SweepIdentity) -> String {
    let mut d = Vec::new();
    if a.cases != b.cases {
        d.push(format!("cases {} vs {}", a.cases, b.cases));
    }
    if a.seed != b.seed {
        d.push(format!("seed {} vs {}", a.seed, b.seed));
    }
    if a.fault_rate != b.fault_rate {
        d.push(format!("fault rate {} vs {}", a.fault_rate, b.fault_rate));
    }
    if a.controllers != b.controllers {
        d.push(format!(
            "controllers {} vs {}",
            a.controllers.join(","),
            b.controllers.join(",")
        ));
    }
    if a.scenario != b.scenario || a.scenario_digest != b.scenario_digest {
        d.push(format!(
            "base scenario {} ({}) vs {} ({})",
            a.scenario, a.scenario_digest, b.scenario, b.scenario_digest
        ));
    }
    if a.duration_s != b.duration_s {
        d.push(format!("duration {} s vs {} s", a.duration_s, b.duration_s));
    }
    if a.build != b.build {
        d.push(format!("build {} vs {}", a.build, b.build));
    }
    if a.format != b.format || a.distributions != b.distributions {
        d.push("format or distributions (another version of wipcar)".into());
    }
    d.join(", ")
}
