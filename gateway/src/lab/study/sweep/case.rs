//! One sweep case with one controller, through the gateway path of `demo --fast`: the gateway
//! core and the simulated vehicle in lockstep on the in-process bus ([`LockstepRun`]), the
//! same frames, supervisor, limits and controller as the demo; no can.log, run.csv, telemetry
//! or figures, and the run stops at a fall (its outcome is then known).

use std::time::Duration;

use wipcar_controller::ControllerKind;
use wipcar_dbc::Database;
use wipcar_sim_ecu::scenario::Scenario;
use wipcar_sim_ecu::vehicle::Vehicle;

use crate::commands::one_line;
use crate::config::GatewayConfig;
use crate::lab::demo::{DemoError, build_core, demo_config, demo_core_options};
use crate::lab::lockstep_demo::row_with_truth;
use crate::lab::lockstep_run::LockstepRun;
use crate::lab::metrics::{Metrics, RowMetrics};

/// How one controller did on one case.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CaseOutcome {
    /// |tilt| exceeded the gateway's fall limit.
    pub fell: bool,
    /// When, s (NaN when it did not fall).
    pub fell_at_s: f64,
    /// Up to the end and within the acceptance bounds (heading RMS error and max |tilt| under
    /// 0.05 rad after settling).
    pub within_bounds: bool,
    /// Faults the gateway's supervisor detected.
    pub faults_detected: u32,
    /// The supervisor's state at the end.
    pub final_state: &'static str,
    /// summary.json's metrics over the run; a fallen run's up to the check that found the fall
    /// (at most 100 ms after it).
    pub metrics: Metrics,
}

/// The gateway configuration of a sweep's controller: the demo's, for the base scenario's
/// vehicle (the controllers are not retuned to the drawn one).
pub fn sweep_config(base: &Scenario, kind: ControllerKind) -> GatewayConfig {
    demo_config(base, "inproc", kind)
}

/// Simulated time between two checks for a fall (the run stops at the first check after it;
/// slicing a lockstep run does not change its frames).
const FALL_CHECK: Duration = Duration::from_millis(100);

/// Runs `scenario` against the gateway configured by `cfg`.
pub fn run_case(
    scenario: &Scenario,
    db: &Database,
    cfg: &GatewayConfig,
) -> Result<CaseOutcome, DemoError> {
    let mut core = build_core(cfg, db, demo_core_options(scenario, cfg))?;
    let vehicle = Vehicle::with_mapping(db, scenario, Default::default(), &cfg.dbc.mapping)
        .map_err(|e| DemoError::Dbc(one_line(&e.to_string())))?;
    let mut run = LockstepRun::new(vehicle, None).map_err(|e| DemoError::Run(e.to_string()))?;
    let mut metrics = RowMetrics::for_scenario(scenario, cfg.limits.fall_tilt_rad);
    let mut fell_at_s = f64::NAN;
    let end = Duration::try_from_secs_f64(scenario.duration_s)
        .map_err(|_| DemoError::Run(format!("run length {} s", scenario.duration_s)))?;
    let mut t = run.now();
    while t < end && !metrics.fell() {
        t = (t + FALL_CHECK).min(end);
        run.run_until(&mut core, t, &mut |_, report, truth| {
            let row = row_with_truth(report, truth);
            metrics.add(&row);
            if metrics.fell() && fell_at_s.is_nan() {
                fell_at_s = row.t;
            }
        })
        .map_err(|e| DemoError::Run(e.to_string()))?;
    }
    let m = metrics.metrics();
    let fell = metrics.fell();
    Ok(CaseOutcome {
        fell,
        fell_at_s,
        within_bounds: !fell && m.outside_bounds().is_none(),
        faults_detected: u32::try_from(core.faults().len()).unwrap_or(u32::MAX),
        final_state: core.state().name(),
        metrics: m,
    })
}
