//! The offline study: a controller against the dynamics model, no bus, but with what the bus loop
//! has, so the figures predict it: the controller runs at the gateway's rate (its configured
//! default) on noisy measurements, its command reaches the motors one control period later, and
//! the motors saturate at their rating and follow with a first-order lag.
//!
//! ```text
//! cycle k at t_k = k T:  measure x(t_k) + noise -> controller.step -> command c_k
//!                        motors use c_{k - delay} over [t_k, t_k+1): saturate, first-order lag
//!                        plant: RK4 at the scenario's plant rate, disturbance D1(t) held per step
//! ```
//!
//! [`run`] returns the per-cycle [`Row`]s and the [`Metrics`] of `summary.json`;
//! [`outputs`] writes them (run.csv through the one writer, [`crate::record::RunCsv`]);
//! [`grid`] runs the robustness grid and [`sweep`] the Monte-Carlo sweep through the gateway; [`commands`] are `wipcar-gateway study ...`. The
//! controllers come from the gateway's one factory, [`crate::controllers::build`], with their
//! defaults.

pub mod commands;
pub mod grid;
pub mod outputs;
pub mod reproduce;
pub mod sweep;

use std::time::Instant;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::Serialize;
use wipcar_controller::{
    Controller, ControllerKind, Internals, Measurement, Reference, SpeedLoop, SpeedLoopConfig,
};
use wipcar_sim_ecu::dynamics::{State, VehicleParams, WheelTorques, rk4_step};
use wipcar_sim_ecu::scenario::Scenario;

use super::metrics::{MetricSample, Metrics, MetricsAccumulator};

/// Errors of the study.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    /// The loop settings are inconsistent.
    #[error("study setting `{name}`: {reason}")]
    Setting {
        /// The setting.
        name: &'static str,
        /// Why.
        reason: String,
    },
    /// A controller could not be built.
    #[error("controller: {0}")]
    Controller(#[from] wipcar_controller::ConfigError),
    /// A controller's gains do not fit it.
    #[error("{0}")]
    Gains(#[from] crate::controllers::GainsError),
    /// Writing an output failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// JSON serialisation failed.
    #[error("summary.json: {0}")]
    Json(#[from] serde_json::Error),
}

/// The loop around the plant.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LoopConfig {
    /// Controller rate, Hz (the gateway's, 500 by default).
    pub control_rate_hz: f64,
    /// Plant RK4 steps per control period (the scenario's plant rate / control rate).
    pub plant_substeps: usize,
    /// Control periods between computing a command and the motors applying it (1: the bus).
    pub delay_periods: usize,
    /// Motor first-order lag, s (0 = none).
    pub motor_lag_s: f64,
    /// Motor saturation, N m per wheel.
    pub rated_torque: f64,
    /// |tilt| past which the vehicle has fallen (the run stops there), rad.
    pub fall_tilt_rad: f64,
    /// Measure each controller step's compute time (for `cycle_latency_us`); off = 0.
    pub time_steps: bool,
}

impl LoopConfig {
    /// The gateway's loop for a scenario: the gateway's default control rate (500 Hz) and fall
    /// limit (0.6 rad), one period of delay, the scenario's motors and plant rate (rounded to
    /// whole substeps).
    pub fn for_scenario(s: &Scenario) -> Self {
        let control = crate::config::ControlConfig::default().rate_hz;
        LoopConfig {
            control_rate_hz: control,
            plant_substeps: ((f64::from(s.sim.plant_rate_hz) / control).round() as usize).max(1),
            delay_periods: 1,
            motor_lag_s: s.motors.lag_s,
            rated_torque: s.motors.rated_torque,
            fall_tilt_rad: crate::config::LimitsConfig::default().fall_tilt_rad,
            time_steps: true,
        }
    }

    /// [`LoopConfig::for_scenario`] with the controller at `rate_hz`; the scenario's plant rate
    /// must be a whole multiple of it (the plant steps between two control cycles).
    pub fn with_rate(s: &Scenario, rate_hz: f64) -> Result<Self, StudyError> {
        let plant = f64::from(s.sim.plant_rate_hz);
        let ratio = plant / rate_hz;
        if !(rate_hz.is_finite() && rate_hz > 0.0)
            || ratio < 1.0 - 1e-9
            || (ratio - ratio.round()).abs() > 1e-9
        {
            return Err(StudyError::Setting {
                name: "control_rate_hz",
                reason: format!(
                    "{rate_hz} Hz does not divide the plant rate {plant} Hz (sim.plant_rate_hz)"
                ),
            });
        }
        Ok(LoopConfig {
            control_rate_hz: rate_hz,
            plant_substeps: ratio.round() as usize,
            ..LoopConfig::for_scenario(s)
        })
    }

    pub(crate) fn validate(&self) -> Result<(), StudyError> {
        let bad = |name, reason: &str| {
            Err(StudyError::Setting {
                name,
                reason: reason.to_string(),
            })
        };
        if !(self.control_rate_hz.is_finite() && self.control_rate_hz > 0.0) {
            return bad("control_rate_hz", "must be finite and > 0");
        }
        if self.plant_substeps == 0 {
            return bad("plant_substeps", "must be >= 1");
        }
        if self.delay_periods > 8 {
            return bad("delay_periods", "must be <= 8");
        }
        if !(self.motor_lag_s.is_finite() && self.motor_lag_s >= 0.0) {
            return bad("motor_lag_s", "must be finite and >= 0");
        }
        if !(self.rated_torque.is_finite() && self.rated_torque > 0.0) {
            return bad("rated_torque", "must be finite and > 0");
        }
        if !(self.fall_tilt_rad.is_finite() && self.fall_tilt_rad > 0.0) {
            return bad("fall_tilt_rad", "must be finite and > 0");
        }
        Ok(())
    }
}

/// One control cycle of a run: the `run.csv` columns that apply offline.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Row {
    /// Time, s.
    pub t: f64,
    /// Whether the vehicle had fallen by this cycle.
    pub fell: bool,
    /// theta_d, rad.
    pub ref_heading: f64,
    /// alpha_d, rad.
    pub ref_tilt: f64,
    /// Speed reference, m/s (NaN when the scenario has none).
    pub ref_speed: f64,
    /// What the controller measured.
    pub meas: Measurement,
    /// The plant's true state.
    pub truth: State,
    /// Commanded torques (the controller's output this cycle).
    pub cmd: WheelTorques,
    /// Torques the motors apply at t.
    pub applied: WheelTorques,
    /// D1(t).
    pub disturbance: [f64; 3],
    /// Compute time of the controller step, us (0 unless timed).
    pub cycle_latency_us: f64,
    /// The controller's internals after the step: the weight norms ||W1||, ||W3|| (run.csv,
    /// the metrics) and the rest (run.mcap's `/controller`).
    pub internals: Internals,
}

/// The result of one run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunResult {
    /// Controller name.
    pub controller: &'static str,
    /// Per-cycle rows (until the end, or until the fall).
    pub rows: Vec<Row>,
    /// Whether |tilt| exceeded the fall limit.
    pub fell: bool,
    /// When, if it fell.
    pub fell_at: Option<f64>,
    /// The metrics over t >= settle_s.
    pub metrics: Metrics,
    /// The loop used.
    pub loop_config: LoopConfig,
}

impl RunResult {
    /// Whether this run meets the acceptance bounds: not fallen, heading RMS error < 0.05 rad,
    /// max |tilt| < 0.05 rad after settling, and the run lasted to the end.
    pub fn within_bounds(&self, duration_s: f64) -> bool {
        !self.fell
            && self.rows.last().is_some_and(|r| r.t >= duration_s - 0.01)
            && self.metrics.outside_bounds().is_none()
    }
}

/// Measurement noise as the emulated ECUs draw it (the scenario's `[noise]`): heading, yaw rate,
/// tilt, tilt rate, and each wheel speed (the speed is their mean times r).
fn measure(s: &Scenario, x: &State, rng: &mut ChaCha8Rng) -> Measurement {
    let z = s.noise;
    let mut noisy = |v: f64, floor: f64| -> f64 {
        if z.is_zero() {
            v
        } else {
            let n: f64 = rng.sample(StandardNormal);
            v + z.std_dev(v, floor) * n
        }
    };
    let (wl, wr) = s.vehicle.wheel_speeds(x);
    let heading = noisy(x.heading, z.heading_std);
    let heading_rate = noisy(x.heading_rate, z.yaw_rate_std);
    let tilt = noisy(x.tilt, z.tilt_std);
    let tilt_rate = noisy(x.tilt_rate, z.tilt_rate_std);
    let wl = noisy(wl, z.wheel_speed_std);
    let wr = noisy(wr, z.wheel_speed_std);
    Measurement {
        heading,
        heading_rate,
        tilt,
        tilt_rate,
        speed: s.vehicle.wheel_radius * 0.5 * (wl + wr),
    }
}

/// Runs `controller` on `scenario` with the loop `lc`. Deterministic for the scenario's seed
/// (except the optional compute-time column).
pub fn run(
    scenario: &Scenario,
    controller: &mut dyn Controller,
    lc: &LoopConfig,
) -> Result<RunResult, StudyError> {
    lc.validate()?;
    let p = scenario.vehicle;
    let period = 1.0 / lc.control_rate_hz;
    let h = period / lc.plant_substeps as f64;
    let cycles = (scenario.duration_s * lc.control_rate_hz).round() as usize;
    let lag_keep = if lc.motor_lag_s > 0.0 {
        (-h / lc.motor_lag_s).exp()
    } else {
        0.0
    };
    let mut rng = ChaCha8Rng::seed_from_u64(scenario.seed);
    let mut speed_loop = SpeedLoop::new(SpeedLoopConfig::default())?;
    let speed_ref = scenario.reference.speed;
    controller.reset();

    let mut x = scenario.initial;
    let mut applied = WheelTorques::default();
    let mut delay_line = [WheelTorques::default(); 9];
    let mut rows = Vec::with_capacity(cycles + 1);
    let mut fell_at = None;

    for k in 0..=cycles {
        let t = k as f64 * period;
        let meas = measure(scenario, &x, &mut rng);
        let rs = scenario.reference_at(t);
        let mut reference = Reference {
            heading: rs.heading,
            heading_rate: rs.heading_dot,
            heading_accel: rs.heading_ddot,
            tilt: rs.tilt,
            tilt_rate: rs.tilt_dot,
            tilt_accel: rs.tilt_ddot,
        };
        if let Some(v) = speed_ref {
            reference = speed_loop.step(v, meas.speed, reference, period);
        }
        let started = lc.time_steps.then(Instant::now);
        let c = controller.step(&meas, &reference, period);
        let latency = started.map_or(0.0, |s| s.elapsed().as_secs_f64() * 1e6);
        let internals = controller.internals();
        let cmd = WheelTorques {
            left: c.left,
            right: c.right,
        };
        let disturbance = scenario.disturbance_at(t);
        let fell = !x.is_finite() || x.tilt.abs() > lc.fall_tilt_rad;
        rows.push(Row {
            t,
            fell,
            ref_heading: reference.heading,
            ref_tilt: reference.tilt,
            ref_speed: speed_ref.unwrap_or(f64::NAN),
            meas,
            truth: x,
            cmd,
            applied,
            disturbance,
            cycle_latency_us: latency,
            internals,
        });
        if fell {
            fell_at = Some(t);
            break;
        }
        if k == cycles {
            break;
        }
        // The command computed now reaches the motors `delay_periods` cycles later.
        delay_line.copy_within(0..8, 1);
        delay_line[0] = cmd;
        let active = delay_line[lc.delay_periods];
        let target = WheelTorques {
            left: active.left.clamp(-lc.rated_torque, lc.rated_torque),
            right: active.right.clamp(-lc.rated_torque, lc.rated_torque),
        };
        for j in 0..lc.plant_substeps {
            let ts = t + j as f64 * h;
            let d = scenario.disturbance_at(ts);
            applied.left = target.left + (applied.left - target.left) * lag_keep;
            applied.right = target.right + (applied.right - target.right) * lag_keep;
            x = rk4_step(&p, &x, applied, d, h);
        }
    }
    let metrics = metrics(scenario, &rows);
    Ok(RunResult {
        controller: controller.name(),
        fell: fell_at.is_some(),
        fell_at,
        rows,
        metrics,
        loop_config: *lc,
    })
}

/// The summary metrics over `t >= settle_s`.
pub fn metrics(scenario: &Scenario, rows: &[Row]) -> Metrics {
    let v_ref = scenario.reference.speed.unwrap_or(scenario.initial.speed);
    let mut acc = MetricsAccumulator::new(scenario.settle_s);
    for r in rows {
        acc.add(&MetricSample {
            t: r.t,
            heading_error: r.truth.heading - r.ref_heading,
            tilt_error: r.truth.tilt - r.ref_tilt,
            speed: r.truth.speed,
            speed_error: r.truth.speed - v_ref,
            torques: [r.applied.left, r.applied.right],
            weight_norms: [
                r.internals.weight_norm_heading,
                r.internals.weight_norm_tilt,
            ],
        });
    }
    acc.metrics()
}

/// Builds `kind` with its default gains for the vehicle `model` (the geometry of the
/// neural-adaptive and PD controllers, computed torque's model), clamped at `torque_limit`.
pub fn build_controller(
    kind: ControllerKind,
    model: &VehicleParams,
    torque_limit: f64,
) -> Result<Box<dyn Controller + Send>, StudyError> {
    Ok(crate::controllers::build(
        kind,
        crate::controllers::Preset::Default,
        &toml::Table::new(),
        super::model_params(model),
        torque_limit,
    )?)
}
