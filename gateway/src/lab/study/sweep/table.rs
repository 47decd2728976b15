//! `cases.csv`: one row per case and controller, cases in index order and each case's
//! controllers in the sweep's order. Numbers are written in Rust's shortest round-trip form, so
//! a row read back ([`parse_row`]) holds exactly the values that were written, and a merge can
//! copy rows verbatim and still compute the same summary.

use super::case::CaseOutcome;
use super::draw::{CaseDraw, DISTRIBUTIONS};
use crate::lab::metrics::{METRIC_KEYS, Metrics};

/// The columns before the drawn parameters.
const LEAD: [&str; 3] = ["case", "controller", "noise_seed"];
/// The columns after the drawn parameters: the optional parts, then the outcome and metrics.
const TAIL: [&str; 10] = [
    "pedals",
    "fault_kind",
    "fault_node",
    "fault_duration",
    "fault_delay_s",
    "fell",
    "fell_at_s",
    "within_bounds",
    "faults_detected",
    "final_state",
];

/// The header line (without its newline).
pub fn header() -> String {
    LEAD.iter()
        .copied()
        .chain(DISTRIBUTIONS.iter().map(|d| d.name))
        .chain(TAIL)
        .chain(METRIC_KEYS)
        .collect::<Vec<_>>()
        .join(",")
}

/// The number of columns of a row.
pub fn columns() -> usize {
    LEAD.len() + DISTRIBUTIONS.len() + TAIL.len() + METRIC_KEYS.len()
}

/// One row of cases.csv as read back: what the summary is computed from.
#[derive(Debug, Clone, PartialEq)]
pub struct CaseRow {
    /// The case index.
    pub case: u64,
    /// The controller's name.
    pub controller: String,
    /// The drawn parameters, in [`DISTRIBUTIONS`]' order.
    pub values: Vec<f64>,
    /// Fell.
    pub fell: bool,
    /// Within the acceptance bounds.
    pub within_bounds: bool,
    /// The metrics.
    pub metrics: Metrics,
}

fn bool01(b: bool) -> &'static str {
    if b { "1" } else { "0" }
}

fn opt(x: Option<f64>) -> String {
    x.map(|v| v.to_string()).unwrap_or_default()
}

/// The columns of a row that come from the draw alone (case, controller, the drawn values,
/// pedals and fault), joined: what a merge redraws and compares.
pub fn draw_columns(case: &CaseDraw, controller: &str) -> String {
    draw_fields(case, controller).join(",")
}

fn draw_fields(case: &CaseDraw, controller: &str) -> Vec<String> {
    let mut f: Vec<String> = vec![
        case.index.to_string(),
        controller.to_string(),
        case.noise_seed.to_string(),
    ];
    f.extend(case.values.iter().map(f64::to_string));
    let fault = case.fault;
    f.push(bool01(case.pedals).to_string());
    f.push(fault.map(|x| x.kind.name().to_string()).unwrap_or_default());
    f.push(fault.map(|x| x.node.name().to_string()).unwrap_or_default());
    f.push(opt(fault.map(|x| x.duration)));
    f.push(opt(fault.and_then(|x| x.delay_s)));
    f
}

/// The row (without its newline) of `case` run with `controller`.
pub fn format_row(case: &CaseDraw, controller: &str, o: &CaseOutcome) -> String {
    let mut f = draw_fields(case, controller);
    f.push(bool01(o.fell).to_string());
    f.push(if o.fell_at_s.is_nan() {
        String::new()
    } else {
        o.fell_at_s.to_string()
    });
    f.push(bool01(o.within_bounds).to_string());
    f.push(o.faults_detected.to_string());
    f.push(o.final_state.to_string());
    f.extend(o.metrics.to_array().iter().map(f64::to_string));
    f.join(",")
}

/// Reads a row written by [`format_row`]; the error says which column is wrong.
pub fn parse_row(line: &str) -> Result<CaseRow, String> {
    let f: Vec<&str> = line.split(',').collect();
    if f.len() != columns() {
        return Err(format!("{} columns, expected {}", f.len(), columns()));
    }
    let num = |i: usize, name: &str| -> Result<f64, String> {
        f[i].parse::<f64>()
            .map_err(|_| format!("column {name}: not a number: {:?}", f[i]))
    };
    let flag = |i: usize, name: &str| -> Result<bool, String> {
        match f[i] {
            "0" => Ok(false),
            "1" => Ok(true),
            other => Err(format!("column {name}: expected 0 or 1, got {other:?}")),
        }
    };
    let case = f[0]
        .parse::<u64>()
        .map_err(|_| format!("column case: not an index: {:?}", f[0]))?;
    f[2].parse::<u64>()
        .map_err(|_| format!("column noise_seed: not a seed: {:?}", f[2]))?;
    let p = LEAD.len();
    let values = (0..DISTRIBUTIONS.len())
        .map(|k| num(p + k, DISTRIBUTIONS[k].name))
        .collect::<Result<Vec<_>, _>>()?;
    let t = p + DISTRIBUTIONS.len();
    let fell = flag(t + 5, "fell")?;
    let within_bounds = flag(t + 7, "within_bounds")?;
    let m0 = t + TAIL.len();
    let mut mv = [0.0; METRIC_KEYS.len()];
    for (k, v) in mv.iter_mut().enumerate() {
        *v = num(m0 + k, METRIC_KEYS[k])?;
    }
    Ok(CaseRow {
        case,
        controller: f[1].to_string(),
        values,
        fell,
        within_bounds,
        metrics: Metrics::from_array(mv),
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn a_row_reads_back_exactly() {
        let c = CaseDraw::draw(3, 17, 1.0);
        let o = CaseOutcome {
            fell: true,
            fell_at_s: 12.345678901234567,
            within_bounds: false,
            faults_detected: 2,
            final_state: "fault",
            metrics: Metrics {
                settle_s: 5.0,
                heading_rms_error_rad: 0.1 + 0.2,
                heading_max_abs_error_rad: f64::INFINITY,
                tilt_rms_rad: 1e-300,
                tilt_max_abs_rad: 0.61,
                ..Metrics::default()
            },
        };
        let line = format_row(&c, "pd", &o);
        assert_eq!(line.split(',').count(), columns());
        assert_eq!(header().split(',').count(), columns());
        let r = parse_row(&line).unwrap();
        assert_eq!(r.case, 17);
        assert_eq!(r.controller, "pd");
        assert_eq!(r.values, c.values.to_vec());
        assert_eq!(r.metrics, o.metrics);
        assert!(r.fell && !r.within_bounds);
        let bad = line.replacen(",pd,", ",pd,x", 1);
        assert!(parse_row(&bad).unwrap_err().contains("noise_seed"));
        let bad = line.replacen(",pd,", ",pd,1,", 1);
        assert!(parse_row(&bad).unwrap_err().contains("columns"));
        assert!(parse_row("1,2").unwrap_err().contains("columns"));
    }
}
