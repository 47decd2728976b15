//! The offline study: a controller against the dynamics model, no bus, but with what the bus loop
//! has, so the figures predict it: the controller runs at the gateway's rate (500 Hz default) on
//! noisy measurements, its command reaches the motors one control period later, and the motors
//! saturate at their rating and follow with a first-order lag.
//!
//! ```text
//! cycle k at t_k = k T:  measure x(t_k) + noise -> controller.step -> command c_k
//!                        motors use c_{k - delay} over [t_k, t_k+1): saturate, first-order lag
//!                        plant: RK4 at the scenario's plant rate, disturbance D1(t) held per step
//! ```
//!
//! [`run`] returns the per-cycle [`Row`]s (the `run.csv` columns of the interfaces note that apply
//! offline) and the [`Metrics`] of `summary.json`; [`write_run_csv`] and [`summary_json`] write
//! them. [`sweep`] runs the robustness grid.

use std::io::Write;
use std::path::Path;
use std::time::Instant;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::Serialize;
use wipcar_controller::{
    ComputedTorque, ComputedTorqueConfig, Controller, ControllerKind, Measurement, ModelParams,
    NeuralAdaptive, NeuralAdaptiveConfig, Pd, PdConfig, Reference, SpeedLoop, SpeedLoopConfig,
};

use crate::dynamics::{State, VehicleParams, WheelTorques, rk4_step};
use crate::scenario::Scenario;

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
    /// The gateway's loop for a scenario: 500 Hz, one period of delay, the scenario's motors and
    /// plant rate (rounded to whole substeps), fall limit 0.6 rad (the gateway's default).
    pub fn for_scenario(s: &Scenario) -> Self {
        let control = 500.0;
        LoopConfig {
            control_rate_hz: control,
            plant_substeps: ((f64::from(s.sim.plant_rate_hz) / control).round() as usize).max(1),
            delay_periods: 1,
            motor_lag_s: s.motors.lag_s,
            rated_torque: s.motors.rated_torque,
            fall_tilt_rad: 0.6,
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

    fn validate(&self) -> Result<(), StudyError> {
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
    /// ||W1||.
    pub weight_norm_heading: f64,
    /// ||W3||.
    pub weight_norm_tilt: f64,
    /// Compute time of the controller step, us (0 unless timed).
    pub cycle_latency_us: f64,
}

/// The `metrics` block of `summary.json` (interfaces note; errors and maxima over t >= settle_s).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Metrics {
    /// Start of the evaluation window, s.
    pub settle_s: f64,
    /// RMS of heading - theta_d (the true state when simulated), rad.
    pub heading_rms_error_rad: f64,
    /// max |heading - theta_d|, rad.
    pub heading_max_abs_error_rad: f64,
    /// RMS of tilt - alpha_d, rad.
    pub tilt_rms_rad: f64,
    /// max |tilt - alpha_d|, rad.
    pub tilt_max_abs_rad: f64,
    /// max |v|, m/s.
    pub speed_max_abs_mps: f64,
    /// RMS of v - v_ref (v_ref = the scenario's speed reference, else the initial speed), m/s.
    pub speed_rms_error_mps: f64,
    /// max |wheel torque| (applied when simulated, else commanded), N m.
    pub torque_max_abs_nm: f64,
    /// max of ||W1||, ||W3||.
    pub weight_norm_max: f64,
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
            && self.metrics.heading_rms_error_rad < 0.05
            && self.metrics.tilt_max_abs_rad < 0.05
    }
}

/// Builds `kind` with its default configuration for a vehicle: the neural-adaptive and PD
/// controllers get only the geometry; computed torque gets `model` (the exact model in the paper
/// scenario; the sweep also runs it on the nominal model).
pub fn build_controller(
    kind: ControllerKind,
    geometry_from: &VehicleParams,
    model: &VehicleParams,
    torque_limit: f64,
) -> Result<Box<dyn Controller + Send>, StudyError> {
    let model = model_params(model);
    let geometry = model_params(geometry_from).geometry();
    Ok(match kind {
        ControllerKind::NeuralAdaptive => Box::new(NeuralAdaptive::new(NeuralAdaptiveConfig {
            geometry,
            torque_limit,
            ..NeuralAdaptiveConfig::default()
        })?),
        ControllerKind::Pd => Box::new(Pd::new(PdConfig {
            geometry,
            torque_limit,
            ..PdConfig::default()
        })?),
        ControllerKind::ComputedTorque => Box::new(ComputedTorque::new(ComputedTorqueConfig {
            model,
            torque_limit,
            ..ComputedTorqueConfig::default()
        })?),
    })
}

/// The controller crate's copy of the vehicle parameters.
pub fn model_params(p: &VehicleParams) -> ModelParams {
    ModelParams {
        wheel_inertia: p.wheel_inertia,
        wheel_mass: p.wheel_mass,
        body_inertia: p.body_inertia,
        payload_mass: p.payload_mass,
        pendulum_mass: p.pendulum_mass,
        com_length: p.com_length,
        track_width: p.track_width,
        wheel_radius: p.wheel_radius,
        gravity: p.gravity,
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
            weight_norm_heading: internals.weight_norm_heading,
            weight_norm_tilt: internals.weight_norm_tilt,
            cycle_latency_us: latency,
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
            weight_norms: [r.weight_norm_heading, r.weight_norm_tilt],
        });
    }
    acc.metrics()
}

/// One sample of what summary.json's `metrics` are computed from.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct MetricSample {
    /// Time of the sample, s.
    pub t: f64,
    /// heading - theta_d, rad.
    pub heading_error: f64,
    /// tilt - alpha_d, rad.
    pub tilt_error: f64,
    /// v, m/s.
    pub speed: f64,
    /// v - v_ref, m/s.
    pub speed_error: f64,
    /// Wheel torques (left, right), N m.
    pub torques: [f64; 2],
    /// Weight norms of the two networks.
    pub weight_norms: [f64; 2],
}

/// Accumulates the summary metrics sample by sample, keeping no rows: the one definition of
/// summary.json's `metrics`, used by the offline study and by the gateway (errors and maxima over
/// t >= settle_s; infinite errors when nothing was left after settle_s, e.g. a fall).
#[derive(Debug, Clone, Default)]
pub struct MetricsAccumulator {
    settle_s: f64,
    n: u64,
    heading_sq: f64,
    tilt_sq: f64,
    speed_sq: f64,
    m: Metrics,
}

impl MetricsAccumulator {
    /// Errors and maxima over t >= `settle_s`.
    pub fn new(settle_s: f64) -> Self {
        MetricsAccumulator {
            settle_s,
            m: Metrics {
                settle_s,
                ..Metrics::default()
            },
            ..Self::default()
        }
    }

    /// Adds one sample (ignored before settle_s).
    pub fn add(&mut self, s: &MetricSample) {
        if s.t + 1e-9 < self.settle_s {
            return;
        }
        let m = &mut self.m;
        self.n += 1;
        self.heading_sq += s.heading_error * s.heading_error;
        self.tilt_sq += s.tilt_error * s.tilt_error;
        self.speed_sq += s.speed_error * s.speed_error;
        m.heading_max_abs_error_rad = m.heading_max_abs_error_rad.max(s.heading_error.abs());
        m.tilt_max_abs_rad = m.tilt_max_abs_rad.max(s.tilt_error.abs());
        m.speed_max_abs_mps = m.speed_max_abs_mps.max(s.speed.abs());
        m.torque_max_abs_nm = m
            .torque_max_abs_nm
            .max(s.torques[0].abs())
            .max(s.torques[1].abs());
        m.weight_norm_max = m
            .weight_norm_max
            .max(s.weight_norms[0])
            .max(s.weight_norms[1]);
    }

    /// The metrics so far.
    pub fn metrics(&self) -> Metrics {
        let mut m = self.m;
        if self.n == 0 {
            // Fell before settling: nothing to average over; report the failure as infinite error.
            m.heading_rms_error_rad = f64::INFINITY;
            m.heading_max_abs_error_rad = f64::INFINITY;
            m.tilt_rms_rad = f64::INFINITY;
            m.tilt_max_abs_rad = f64::INFINITY;
            m.speed_rms_error_mps = f64::INFINITY;
            return m;
        }
        let n = self.n as f64;
        m.heading_rms_error_rad = (self.heading_sq / n).sqrt();
        m.tilt_rms_rad = (self.tilt_sq / n).sqrt();
        m.speed_rms_error_mps = (self.speed_sq / n).sqrt();
        m
    }
}

/// The `run.csv` header (the interfaces note's columns, in order).
pub const RUN_CSV_HEADER: &str = "t,state,ref_heading,ref_tilt,ref_speed,meas_heading,meas_tilt,\
meas_heading_rate,meas_tilt_rate,meas_speed,true_heading,true_distance,true_tilt,\
true_heading_rate,true_speed,true_tilt_rate,cmd_torque_left,cmd_torque_right,\
applied_torque_left,applied_torque_right,disturbance_heading,disturbance_forward,\
disturbance_tilt,weight_norm_heading,weight_norm_tilt,cycle_latency_us";

fn opt(x: f64) -> String {
    if x.is_finite() {
        format!("{x}")
    } else {
        String::new()
    }
}

/// Writes `rows` as `run.csv` (state `armed`, or `fault` once fallen; an absent speed reference
/// is an empty cell).
pub fn write_run_csv(path: &Path, rows: &[Row]) -> Result<(), StudyError> {
    let io = |source| StudyError::Io {
        path: path.display().to_string(),
        source,
    };
    let f = std::fs::File::create(path).map_err(io)?;
    let mut w = std::io::BufWriter::new(f);
    writeln!(w, "{RUN_CSV_HEADER}").map_err(io)?;
    for r in rows {
        let m = &r.meas;
        let x = &r.truth;
        writeln!(
            w,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{:.3}",
            r.t,
            if r.fell { "fault" } else { "armed" },
            r.ref_heading,
            r.ref_tilt,
            opt(r.ref_speed),
            m.heading,
            m.tilt,
            m.heading_rate,
            m.tilt_rate,
            m.speed,
            x.heading,
            x.distance,
            x.tilt,
            x.heading_rate,
            x.speed,
            x.tilt_rate,
            r.cmd.left,
            r.cmd.right,
            r.applied.left,
            r.applied.right,
            r.disturbance[0],
            r.disturbance[1],
            r.disturbance[2],
            r.weight_norm_heading,
            r.weight_norm_tilt,
            r.cycle_latency_us
        )
        .map_err(io)?;
    }
    w.flush().map_err(io)
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i]
}

/// `summary.json` for a run, in the interfaces note's format (no bus: the bus block is zero; the
/// timing block measures the controller's compute time, `"clock": "virtual"`).
pub fn summary_json(scenario: &Scenario, r: &RunResult) -> serde_json::Value {
    let mut lat: Vec<f64> = r.rows.iter().map(|x| x.cycle_latency_us).collect();
    lat.sort_by(f64::total_cmp);
    let finite = |x: f64| if x.is_finite() { x } else { f64::MAX };
    let m = &r.metrics;
    serde_json::json!({
        "scenario": scenario.name,
        "controller": r.controller,
        "seed": scenario.seed,
        "duration_s": scenario.duration_s,
        "fell": r.fell,
        "metrics": {
            "settle_s": m.settle_s,
            "heading_rms_error_rad": finite(m.heading_rms_error_rad),
            "heading_max_abs_error_rad": finite(m.heading_max_abs_error_rad),
            "tilt_rms_rad": finite(m.tilt_rms_rad),
            "tilt_max_abs_rad": finite(m.tilt_max_abs_rad),
            "speed_max_abs_mps": m.speed_max_abs_mps,
            "speed_rms_error_mps": finite(m.speed_rms_error_mps),
            "torque_max_abs_nm": m.torque_max_abs_nm,
            "weight_norm_max": m.weight_norm_max,
        },
        "bus": {"frames_rx": 0, "frames_tx": 0, "decode_errors": 0, "e2e_errors": 0, "timeouts": 0},
        "timing": {
            "clock": "virtual",
            "control_rate_hz": r.loop_config.control_rate_hz,
            "cycles": r.rows.len(),
            "overruns": 0,
            "latency_us_p50": percentile(&lat, 0.5),
            "latency_us_p99": percentile(&lat, 0.99),
            "latency_us_max": lat.last().copied().unwrap_or(0.0),
            "jitter_us_p99": 0.0,
        },
        "offline": {
            "delay_periods": r.loop_config.delay_periods,
            "plant_substeps": r.loop_config.plant_substeps,
            "motor_lag_s": r.loop_config.motor_lag_s,
            "rated_torque": r.loop_config.rated_torque,
            "fall_tilt_rad": r.loop_config.fall_tilt_rad,
            "fell_at_s": r.fell_at,
        },
        "faults": [],
        "final_state": if r.fell { "fault" } else { "armed" },
    })
}

/// Writes `DIR/<controller>/summary.json` and `DIR/<controller>/run.csv`.
pub fn write_outputs(dir: &Path, scenario: &Scenario, r: &RunResult) -> Result<(), StudyError> {
    let sub = dir.join(r.controller);
    std::fs::create_dir_all(&sub).map_err(|source| StudyError::Io {
        path: sub.display().to_string(),
        source,
    })?;
    write_run_csv(&sub.join("run.csv"), &r.rows)?;
    let path = sub.join("summary.json");
    let text = serde_json::to_string_pretty(&summary_json(scenario, r))?;
    std::fs::write(&path, text + "\n").map_err(|source| StudyError::Io {
        path: path.display().to_string(),
        source,
    })
}

/// A markdown table of the metrics of several runs (one row per controller).
pub fn metrics_table(runs: &[RunResult]) -> String {
    let mut s = String::from(
        "| controller | fell | heading RMS err (rad) | heading max err (rad) | tilt RMS (rad) | \
         tilt max (rad) | speed max (m/s) | speed RMS err (m/s) | torque max (N m) | weight norm max |\n\
         | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n",
    );
    for r in runs {
        let m = &r.metrics;
        s += &format!(
            "| {} | {} | {:.4} | {:.4} | {:.5} | {:.5} | {:.3} | {:.3} | {:.1} | {:.2} |\n",
            r.controller,
            if r.fell { "yes" } else { "no" },
            m.heading_rms_error_rad,
            m.heading_max_abs_error_rad,
            m.tilt_rms_rad,
            m.tilt_max_abs_rad,
            m.speed_max_abs_mps,
            m.speed_rms_error_mps,
            m.torque_max_abs_nm,
            m.weight_norm_max
        );
    }
    s
}

/// One point of the robustness sweep.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SweepCase {
    /// M, kg.
    pub payload_mass: f64,
    /// l, m.
    pub com_length: f64,
    /// Factor on the scenario's disturbance amplitudes (1 = the paper's 1.0).
    pub disturbance: f64,
    /// Noise-to-signal ratio.
    pub noise: f64,
}

/// The outcome of one controller on one sweep case.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SweepOutcome {
    /// The case.
    pub case: SweepCase,
    /// Controller label.
    pub controller: &'static str,
    /// Fell.
    pub fell: bool,
    /// Within the acceptance bounds.
    pub within_bounds: bool,
    /// Heading RMS error after settling, rad.
    pub heading_rms_error_rad: f64,
    /// Max |tilt| after settling, rad.
    pub tilt_max_abs_rad: f64,
}

/// The sweep's controllers: the three, plus computed torque on the nominal (paper) model.
pub const SWEEP_CONTROLLERS: [&str; 4] = [
    "neural-adaptive",
    "pd",
    "computed-torque",
    "computed-torque (nominal model)",
];

/// The scenario for one sweep case (vehicle, disturbance amplitudes and noise changed).
pub fn sweep_scenario(base: &Scenario, case: &SweepCase) -> Scenario {
    let mut s = base.clone();
    s.vehicle.payload_mass = case.payload_mass;
    s.vehicle.com_length = case.com_length;
    for d in &mut s.disturbance {
        d.amplitude *= case.disturbance;
    }
    s.noise.ratio = case.noise;
    s
}

/// Runs every controller of [`SWEEP_CONTROLLERS`] on every case, without retuning (the
/// controllers keep their defaults; computed torque knows the true parameters, its nominal
/// variant the base scenario's).
pub fn sweep(
    base: &Scenario,
    lc: &LoopConfig,
    cases: &[SweepCase],
) -> Result<Vec<SweepOutcome>, StudyError> {
    let lc = LoopConfig {
        time_steps: false,
        ..*lc
    };
    let mut out = Vec::new();
    for case in cases {
        let s = sweep_scenario(base, case);
        for (i, label) in SWEEP_CONTROLLERS.iter().enumerate() {
            let (kind, model) = match i {
                0 => (ControllerKind::NeuralAdaptive, s.vehicle),
                1 => (ControllerKind::Pd, s.vehicle),
                2 => (ControllerKind::ComputedTorque, s.vehicle),
                _ => (ControllerKind::ComputedTorque, base.vehicle),
            };
            let mut c = build_controller(kind, &s.vehicle, &model, lc.rated_torque)?;
            let r = run(&s, c.as_mut(), &lc)?;
            out.push(SweepOutcome {
                case: *case,
                controller: label,
                fell: r.fell,
                within_bounds: r.within_bounds(s.duration_s),
                heading_rms_error_rad: r.metrics.heading_rms_error_rad,
                tilt_max_abs_rad: r.metrics.tilt_max_abs_rad,
            });
        }
    }
    Ok(out)
}

/// The sweep as a markdown table: one row per case, one column per controller, each cell `ok`
/// (up and within bounds), `out` (up, outside the bounds) or `FELL`, with the heading RMS error
/// and max |tilt| after settling in mrad.
pub fn sweep_table(outcomes: &[SweepOutcome]) -> String {
    let mut s = String::from("| payload kg | com m | dist x | noise % |");
    for c in SWEEP_CONTROLLERS {
        s += &format!(" {c} |");
    }
    s += "\n| --- | --- | --- | --- |";
    for _ in SWEEP_CONTROLLERS {
        s += " --- |";
    }
    s += "\n";
    for chunk in outcomes.chunks(SWEEP_CONTROLLERS.len()) {
        let c = chunk[0].case;
        s += &format!(
            "| {} | {} | {} | {} |",
            c.payload_mass,
            c.com_length,
            c.disturbance,
            c.noise * 100.0
        );
        for o in chunk {
            let verdict = if o.fell {
                "FELL"
            } else if o.within_bounds {
                "ok"
            } else {
                "out"
            };
            if o.fell {
                s += " FELL |";
            } else {
                s += &format!(
                    " {verdict} {:.1}/{:.2} |",
                    o.heading_rms_error_rad * 1e3,
                    o.tilt_max_abs_rad * 1e3
                );
            }
        }
        s += "\n";
    }
    s
}
