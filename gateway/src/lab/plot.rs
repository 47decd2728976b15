//! The paper's Figs. 3-6 as PNG (plotters, bitmap backend): heading vs reference, tilt, velocity,
//! wheel torques, one line per run (controller) in each figure.
//!
//! The functions take [`RunSeries`], the `run.csv` columns the figures need, so the gateway's demo
//! can plot its own `run.csv` ([`RunSeries::from_csv`]) as the offline study plots its rows
//! ([`RunSeries::from_rows`]). Text is drawn with DejaVu Sans (assets/, embedded at build time).

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::prelude::*;
use plotters::style::FontStyle;

use super::study::Row;

/// Errors while reading series or drawing.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// A `run.csv` could not be read.
    #[error("{path}: cannot read: {source}")]
    Read {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A `run.csv` lacks a column or has a bad value.
    #[error("{path}: line {line}: {reason}")]
    Csv {
        /// The file.
        path: String,
        /// 1-based line.
        line: usize,
        /// What is wrong (names the column).
        reason: String,
    },
    /// Drawing failed.
    #[error("{path}: drawing failed: {reason}")]
    Draw {
        /// The figure file.
        path: String,
        /// The backend's message.
        reason: String,
    },
    /// Nothing to draw.
    #[error("no series to plot")]
    Empty,
}

/// The columns of one run the figures use.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunSeries {
    /// Legend label (the controller's name).
    pub label: String,
    /// t, s.
    pub t: Vec<f64>,
    /// theta_d, rad.
    pub ref_heading: Vec<f64>,
    /// theta, rad.
    pub heading: Vec<f64>,
    /// alpha_d, rad.
    pub ref_tilt: Vec<f64>,
    /// alpha, rad.
    pub tilt: Vec<f64>,
    /// v, m/s.
    pub speed: Vec<f64>,
    /// Left wheel torque, N m.
    pub torque_left: Vec<f64>,
    /// Right wheel torque, N m.
    pub torque_right: Vec<f64>,
}

/// The `run.csv` columns read by [`RunSeries::from_csv`]: true values where present (a simulated
/// vehicle), else the measured ones (a real vehicle), and the applied torque, else the command.
const CSV_COLUMNS: [(&str, &str); 8] = [
    ("ref_heading", "ref_heading"),
    ("true_heading", "meas_heading"),
    ("ref_tilt", "ref_tilt"),
    ("true_tilt", "meas_tilt"),
    ("true_speed", "meas_speed"),
    ("applied_torque_left", "cmd_torque_left"),
    ("applied_torque_right", "cmd_torque_right"),
    ("t", "t"),
];

impl RunSeries {
    /// From the offline study's rows (true values, applied torques).
    pub fn from_rows(label: &str, rows: &[Row]) -> Self {
        RunSeries {
            label: label.to_string(),
            t: rows.iter().map(|r| r.t).collect(),
            ref_heading: rows.iter().map(|r| r.ref_heading).collect(),
            heading: rows.iter().map(|r| r.truth.heading).collect(),
            ref_tilt: rows.iter().map(|r| r.ref_tilt).collect(),
            tilt: rows.iter().map(|r| r.truth.tilt).collect(),
            speed: rows.iter().map(|r| r.truth.speed).collect(),
            torque_left: rows.iter().map(|r| r.applied.left).collect(),
            torque_right: rows.iter().map(|r| r.applied.right).collect(),
        }
    }

    /// From a `run.csv` (interfaces note): the `true_*` / `applied_*` columns, falling back per
    /// row to `meas_*` / `cmd_*` where those cells are empty.
    pub fn from_csv(label: &str, path: &Path) -> Result<Self, PlotError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| PlotError::Read {
            path: name.clone(),
            source,
        })?;
        Self::from_csv_text(label, &text, &name)
    }

    /// [`RunSeries::from_csv`] on text; `name` is used in errors.
    pub fn from_csv_text(label: &str, text: &str, name: &str) -> Result<Self, PlotError> {
        let mut lines = text.lines();
        let header: Vec<&str> = lines
            .next()
            .ok_or_else(|| PlotError::Csv {
                path: name.to_string(),
                line: 1,
                reason: "empty file, no header".into(),
            })?
            .split(',')
            .map(str::trim)
            .collect();
        let col = |c: &str| -> Result<usize, PlotError> {
            header
                .iter()
                .position(|h| *h == c)
                .ok_or_else(|| PlotError::Csv {
                    path: name.to_string(),
                    line: 1,
                    reason: format!("missing column `{c}`"),
                })
        };
        let mut idx = Vec::new();
        for (primary, fallback) in CSV_COLUMNS {
            idx.push((col(primary)?, col(fallback)?, primary));
        }
        let mut cols: Vec<Vec<f64>> = vec![Vec::new(); CSV_COLUMNS.len()];
        for (n, line) in lines.enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            let cells: Vec<&str> = line.split(',').collect();
            for (k, (i, j, cname)) in idx.iter().enumerate() {
                let cell = cells.get(*i).map(|s| s.trim()).unwrap_or("");
                let cell = if cell.is_empty() {
                    cells.get(*j).map(|s| s.trim()).unwrap_or("")
                } else {
                    cell
                };
                let v = if cell.is_empty() {
                    f64::NAN
                } else {
                    cell.parse::<f64>().map_err(|_| PlotError::Csv {
                        path: name.to_string(),
                        line: n + 2,
                        reason: format!("column `{cname}`: not a number: `{cell}`"),
                    })?
                };
                cols[k].push(v);
            }
        }
        let mut it = cols.into_iter();
        let mut next = || it.next().unwrap_or_default();
        let (rh, h, rt, ti, sp, tl, tr, t) = (
            next(),
            next(),
            next(),
            next(),
            next(),
            next(),
            next(),
            next(),
        );
        Ok(RunSeries {
            label: label.to_string(),
            t,
            ref_heading: rh,
            heading: h,
            ref_tilt: rt,
            tilt: ti,
            speed: sp,
            torque_left: tl,
            torque_right: tr,
        })
    }
}

static FONT: Once = Once::new();

pub(crate) fn register_font() {
    FONT.call_once(|| {
        // The embedded font is valid; if registering failed, text would be missing, not wrong.
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            include_bytes!("../../../assets/DejaVuSans.ttf"),
        );
    });
}

const COLOURS: [RGBColor; 5] = [
    RGBColor(0, 90, 200),
    RGBColor(220, 50, 32),
    RGBColor(0, 150, 60),
    RGBColor(150, 80, 200),
    RGBColor(230, 150, 0),
];

/// One line of a panel.
struct Line<'a> {
    label: String,
    t: &'a [f64],
    y: &'a [f64],
    colour: RGBColor,
    thin: bool,
}

fn range_of(lines: &[Line<'_>], t_from: f64) -> (f64, f64, f64, f64) {
    let (mut t0, mut t1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for l in lines {
        for (t, y) in l.t.iter().zip(l.y) {
            if *t < t_from || !y.is_finite() {
                continue;
            }
            t0 = t0.min(*t);
            t1 = t1.max(*t);
            y0 = y0.min(*y);
            y1 = y1.max(*y);
        }
    }
    if t0 > t1 {
        return (0.0, 1.0, -1.0, 1.0);
    }
    if y1 - y0 < 1e-9 {
        y0 -= 1e-3;
        y1 += 1e-3;
    }
    let pad = 0.05 * (y1 - y0);
    (t0, t1.max(t0 + 1e-6), y0 - pad, y1 + pad)
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    y_label: &str,
    lines: &[Line<'_>],
    t_from: f64,
) -> Result<(), String> {
    let (t0, t1, y0, y1) = range_of(lines, t_from);
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(t0..t1, y0..y1)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .y_desc(y_label)
        .label_style(("sans-serif", 15))
        .axis_desc_style(("sans-serif", 16))
        .draw()
        .map_err(|e| e.to_string())?;
    for l in lines {
        let colour = l.colour;
        let width = if l.thin { 1 } else { 2 };
        let pts =
            l.t.iter()
                .zip(l.y)
                .filter(|(t, y)| **t >= t_from && y.is_finite())
                .map(|(t, y)| (*t, *y));
        chart
            .draw_series(LineSeries::new(pts, colour.stroke_width(width)))
            .map_err(|e| e.to_string())?
            .label(l.label.clone())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(3))
            });
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 15))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(|e| e.to_string())?;
    Ok(())
}

type PanelSpec<'a> = (String, &'static str, Vec<Line<'a>>, f64);

fn figure(path: &Path, height: u32, panels: Vec<PanelSpec<'_>>) -> Result<(), PlotError> {
    register_font();
    let err = |reason: String| PlotError::Draw {
        path: path.display().to_string(),
        reason,
    };
    let root = BitMapBackend::new(path, (1200, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let areas = root.split_evenly((panels.len(), 1));
    for (area, (title, y_label, lines, t_from)) in areas.iter().zip(panels.iter()) {
        draw_panel(area, title, y_label, lines, *t_from).map_err(err)?;
    }
    root.present().map_err(|e| err(e.to_string()))
}

fn check(runs: &[RunSeries]) -> Result<(), PlotError> {
    if runs.is_empty() {
        Err(PlotError::Empty)
    } else {
        Ok(())
    }
}

fn error_series(a: &[f64], b: &[f64]) -> Vec<f64> {
    a.iter().zip(b).map(|(x, y)| x - y).collect()
}

/// Fig. 3: heading and its reference (top), heading error (bottom).
pub fn heading_figure(path: &Path, runs: &[RunSeries]) -> Result<(), PlotError> {
    check(runs)?;
    let errors: Vec<Vec<f64>> = runs
        .iter()
        .map(|r| error_series(&r.heading, &r.ref_heading))
        .collect();
    let mut top = vec![Line {
        label: "reference 0.2 t".into(),
        t: &runs[0].t,
        y: &runs[0].ref_heading,
        colour: BLACK,
        thin: true,
    }];
    let mut bottom = Vec::new();
    for (i, r) in runs.iter().enumerate() {
        let colour = COLOURS[i % COLOURS.len()];
        top.push(Line {
            label: r.label.clone(),
            t: &r.t,
            y: &r.heading,
            colour,
            thin: false,
        });
        bottom.push(Line {
            label: r.label.clone(),
            t: &r.t,
            y: &errors[i],
            colour,
            thin: true,
        });
    }
    figure(
        path,
        900,
        vec![
            (
                "Heading theta vs reference (Fig. 3)".into(),
                "theta (rad)",
                top,
                0.0,
            ),
            (
                "Heading error theta - theta_d".into(),
                "error (rad)",
                bottom,
                0.0,
            ),
        ],
    )
}

/// Fig. 4: tilt over the whole run (top) and after 5 s (bottom, zoomed).
pub fn tilt_figure(path: &Path, runs: &[RunSeries]) -> Result<(), PlotError> {
    check(runs)?;
    let lines = |thin| -> Vec<Line<'_>> {
        runs.iter()
            .enumerate()
            .map(|(i, r)| Line {
                label: r.label.clone(),
                t: &r.t,
                y: &r.tilt,
                colour: COLOURS[i % COLOURS.len()],
                thin,
            })
            .collect()
    };
    figure(
        path,
        900,
        vec![
            (
                "Tilt alpha, reference 0 (Fig. 4)".into(),
                "alpha (rad)",
                lines(false),
                0.0,
            ),
            (
                "Tilt alpha after 5 s (zoomed)".into(),
                "alpha (rad)",
                lines(true),
                5.0,
            ),
        ],
    )
}

/// Fig. 5: forward velocity.
pub fn velocity_figure(path: &Path, runs: &[RunSeries]) -> Result<(), PlotError> {
    check(runs)?;
    let lines = runs
        .iter()
        .enumerate()
        .map(|(i, r)| Line {
            label: r.label.clone(),
            t: &r.t,
            y: &r.speed,
            colour: COLOURS[i % COLOURS.len()],
            thin: false,
        })
        .collect();
    figure(
        path,
        550,
        vec![("Forward velocity v (Fig. 5)".into(), "v (m/s)", lines, 0.0)],
    )
}

/// Fig. 6: wheel torques, left (top) and right (bottom).
pub fn torques_figure(path: &Path, runs: &[RunSeries]) -> Result<(), PlotError> {
    check(runs)?;
    let lines = |left: bool| -> Vec<Line<'_>> {
        runs.iter()
            .enumerate()
            .map(|(i, r)| Line {
                label: r.label.clone(),
                t: &r.t,
                y: if left {
                    &r.torque_left
                } else {
                    &r.torque_right
                },
                colour: COLOURS[i % COLOURS.len()],
                thin: true,
            })
            .collect()
    };
    figure(
        path,
        900,
        vec![
            (
                "Left wheel torque (Fig. 6)".into(),
                "tau_l (N m)",
                lines(true),
                0.0,
            ),
            (
                "Right wheel torque".into(),
                "tau_r (N m)",
                lines(false),
                0.0,
            ),
        ],
    )
}

/// Writes the four figures `heading.png`, `tilt.png`, `velocity.png`, `torques.png` into `dir`.
pub fn paper_figures(dir: &Path, runs: &[RunSeries]) -> Result<Vec<PathBuf>, PlotError> {
    let files = ["heading.png", "tilt.png", "velocity.png", "torques.png"].map(|f| dir.join(f));
    heading_figure(&files[0], runs)?;
    tilt_figure(&files[1], runs)?;
    velocity_figure(&files[2], runs)?;
    torques_figure(&files[3], runs)?;
    Ok(files.to_vec())
}
