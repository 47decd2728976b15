//! The ground-truth log: one CSV row per [`GroundTruth`] sample, written beside the bus
//! traffic so a run's truth can be plotted against what the gateway saw.
//!
//! Columns (names as in the gateway's `run.csv` where they mean the same thing):
//! `t, true_heading, true_distance, true_tilt, true_heading_rate, true_speed, true_tilt_rate,
//! cmd_torque_left, cmd_torque_right, applied_torque_left, applied_torque_right,
//! disturbance_heading, disturbance_forward, disturbance_tilt, motor_state_left,
//! motor_state_right, temperature_left, temperature_right, accel_pedal, decel_pedal, fallen,
//! bus_t, held`. `t` is the scenario's time, `bus_t` the frames' (they differ only when the
//! vehicle was held on its stand, see [`crate::vehicle::VehicleOptions::hold_until_enabled`]).
//! Floats are written in Rust's shortest round-trip form, so equal runs give equal files.

use std::io::Write;

use crate::vehicle::GroundTruth;

/// The header row of the truth CSV.
pub const HEADER: &str = "t,true_heading,true_distance,true_tilt,true_heading_rate,true_speed,\
true_tilt_rate,cmd_torque_left,cmd_torque_right,applied_torque_left,applied_torque_right,\
disturbance_heading,disturbance_forward,disturbance_tilt,motor_state_left,motor_state_right,\
temperature_left,temperature_right,accel_pedal,decel_pedal,fallen,bus_t,held";

/// Writes ground-truth rows as CSV.
#[derive(Debug)]
pub struct TruthWriter<W: Write> {
    out: W,
    rows: u64,
    line: String,
}

impl<W: Write> TruthWriter<W> {
    /// A writer that starts with the header row.
    pub fn new(mut out: W) -> std::io::Result<Self> {
        out.write_all(HEADER.as_bytes())?;
        out.write_all(b"\n")?;
        Ok(TruthWriter {
            out,
            rows: 0,
            line: String::with_capacity(256),
        })
    }

    /// Appends one row.
    pub fn write(&mut self, g: &GroundTruth) -> std::io::Result<()> {
        use std::fmt::Write as _;
        self.line.clear();
        let s = &g.state;
        // Writing to a String cannot fail.
        let _ = writeln!(
            self.line,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            g.t,
            s.heading,
            s.distance,
            s.tilt,
            s.heading_rate,
            s.speed,
            s.tilt_rate,
            g.commanded.left,
            g.commanded.right,
            g.applied.left,
            g.applied.right,
            g.disturbance[0],
            g.disturbance[1],
            g.disturbance[2],
            g.motor_state[0].name(),
            g.motor_state[1].name(),
            g.temperature_c[0],
            g.temperature_c[1],
            g.pedals.accel,
            g.pedals.decel,
            u8::from(g.fallen),
            g.bus_t,
            u8::from(g.held),
        );
        self.out.write_all(self.line.as_bytes())?;
        self.rows += 1;
        Ok(())
    }

    /// Rows written (header excluded).
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Flushes the writer.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }

    /// The writer back.
    pub fn into_inner(self) -> W {
        self.out
    }
}
