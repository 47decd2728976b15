//! The ground truth of a real-time demo joined to the gateway's rows: the simulated vehicle
//! writes truth.csv (on its own clock, the scenario's time), the gateway keeps its rows; each row
//! gets the truth at or just before its time.

use std::path::Path;

use super::demo::DemoError;
use crate::record::{CycleRow, Truth};

/// Reads the simulator's truth.csv: (scenario t, truth) rows in time order.
pub fn read_truth(path: &Path) -> Result<Vec<(f64, Truth)>, DemoError> {
    let text = std::fs::read_to_string(path).map_err(|e| DemoError::Output {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let v: Vec<f64> = line
            .split(',')
            .map(|x| x.trim().parse::<f64>().unwrap_or(f64::NAN))
            .collect();
        if v.len() < 14 {
            return Err(DemoError::Output {
                path: path.to_path_buf(),
                reason: format!("line {}: {} columns, expected 23", i + 1, v.len()),
            });
        }
        out.push((
            v[0],
            Truth {
                zeta: [v[1], v[2], v[3]],
                zeta_dot: [v[4], v[5], v[6]],
                applied_torque: [v[9], v[10]],
                disturbance: [v[11], v[12], v[13]],
            },
        ));
    }
    Ok(out)
}

/// Adds the truth nearest at or before each row's scenario time (rows before the release
/// from the stand get the first truth row).
pub fn merge_truth(rows: &mut [CycleRow], truth: &[(f64, Truth)]) {
    let mut k = 0;
    for r in rows.iter_mut() {
        while k + 1 < truth.len() && truth[k + 1].0 <= r.t + 1e-9 {
            k += 1;
        }
        r.truth = truth.get(k).map(|t| t.1);
    }
}
