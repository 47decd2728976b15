//! Where each controller fails: scatter maps of the drawn cases, one panel per controller,
//! each case a dot coloured by its outcome (up and within bounds, up but outside, fell).
//! `failures_payload_disturbance.png`: payload against the tilt-row disturbance amplitude;
//! `failures_com_tilt.png`: centre-of-mass height against the initial tilt;
//! `failures_delay_lag.png`: the bus delay against the motor lag (what separates the adaptive
//! controller from PD in the sweep of docs/controller.md).

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use super::SweepError;
use super::draw::DISTRIBUTIONS;
use super::table::CaseRow;
use crate::lab::plot::register_font;

const OK: RGBColor = RGBColor(0, 150, 60);
const OUT: RGBColor = RGBColor(230, 150, 0);
const FELL: RGBColor = RGBColor(220, 50, 32);

/// Draws the maps into `dir`; returns their paths.
pub fn failure_maps(
    dir: &Path,
    controllers: &[String],
    rows: &[CaseRow],
) -> Result<Vec<PathBuf>, SweepError> {
    let mut files = Vec::new();
    for (file, x, y) in [
        (
            "failures_payload_disturbance.png",
            "payload_mass",
            "dist_tilt_amplitude",
        ),
        ("failures_com_tilt.png", "com_length", "initial_tilt"),
        ("failures_delay_lag.png", "bus_delay_s", "motor_lag_s"),
    ] {
        let path = dir.join(file);
        map(&path, controllers, rows, x, y).map_err(|reason| SweepError::File {
            path: path.clone(),
            reason: format!("drawing failed: {reason}"),
        })?;
        files.push(path);
    }
    Ok(files)
}

fn map(
    path: &Path,
    controllers: &[String],
    rows: &[CaseRow],
    x: &str,
    y: &str,
) -> Result<(), String> {
    register_font();
    let col = |name: &str| DISTRIBUTIONS.iter().position(|d| d.name == name);
    let (Some(xi), Some(yi)) = (col(x), col(y)) else {
        return Err(format!("no sweep parameter {x} or {y}"));
    };
    let (xd, yd) = (DISTRIBUTIONS[xi], DISTRIBUTIONS[yi]);
    let width = 420 * controllers.len().max(1) as u32;
    let root = BitMapBackend::new(path, (width, 460)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let panels = root.split_evenly((1, controllers.len().max(1)));
    for (area, c) in panels.iter().zip(controllers) {
        let mine: Vec<&CaseRow> = rows.iter().filter(|r| &r.controller == c).collect();
        let fell = mine.iter().filter(|r| r.fell).count();
        let out = mine.iter().filter(|r| !r.fell && !r.within_bounds).count();
        let mut chart = ChartBuilder::on(area)
            .caption(
                format!(
                    "{c}: {fell} fell (red), {out} outside (orange) of {}",
                    mine.len()
                ),
                ("sans-serif", 14),
            )
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(xd.low..xd.high, yd.low..yd.high)
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc(x)
            .y_desc(y)
            .label_style(("sans-serif", 13))
            .axis_desc_style(("sans-serif", 14))
            .draw()
            .map_err(|e| e.to_string())?;
        // Fallen cases last, so they show on top of the others.
        for (colour, pick) in [
            (OK, (|r: &CaseRow| r.within_bounds) as fn(&CaseRow) -> bool),
            (OUT, |r: &CaseRow| !r.fell && !r.within_bounds),
            (FELL, |r: &CaseRow| r.fell),
        ] {
            chart
                .draw_series(
                    mine.iter()
                        .filter(|r| pick(r))
                        .map(|r| Circle::new((r.values[xi], r.values[yi]), 3, colour.filled())),
                )
                .map_err(|e| e.to_string())?;
        }
    }
    root.present().map_err(|e| e.to_string())
}
