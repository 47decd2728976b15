//! The demo: a scenario's simulated vehicle and the gateway on one bus, the same gateway code
//! path as on a vehicle, and the outputs of `shared/notes/interfaces.md` (summary.json, run.csv,
//! can.log, telemetry.tlog, the four figures).
//!
//! This module holds what every demo mode shares: the gateway configuration a scenario implies,
//! the per-cycle recorder (run.csv + metrics), the faults list of the summary, the figures. The
//! virtual-time run is [`run_fast`]; the real-time runs are in the binary (they need tokio).

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::Duration;

use wipcar_controller::ControllerKind;
use wipcar_dbc::Database;
use wipcar_sim_ecu::scenario::Scenario;
use wipcar_sim_ecu::vehicle::{GroundTruth, Vehicle};

use crate::config::{ConfigError, GatewayConfig};
use crate::control_cycle::{ControlCore, CoreOptions, CycleReport, HeadingRef, SpeedSource};
use crate::lockstep::{LockstepRun, truth_of};
use crate::record::{
    BusCounters, CycleRow, FaultEntry, MetricsAccumulator, RunCsv, Summary, Timing,
};
use crate::supervisor::FaultRecord;

/// The paper's scenario, built in (so `demo` runs from any directory).
pub const PAPER_SCENARIO: &str = include_str!("../../scenarios/paper.toml");
/// The team's DBC, built in (the demo's default; `--dbc` would override it).
pub const WIPCAR_DBC: &str = include_str!("../../dbc/wipcar.dbc");

/// A demo could not run: bad input or an I/O failure, with a one-line reason.
#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    /// The scenario file is missing or malformed.
    #[error("{0}")]
    Scenario(String),
    /// The DBC is missing, malformed or lacks what the gateway needs.
    #[error("{0}")]
    Dbc(String),
    /// The gateway could not be configured.
    #[error("{0}")]
    Config(String),
    /// Writing an output failed.
    #[error("{path}: {reason}")]
    Output {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The simulated vehicle or the bus failed.
    #[error("run: {0}")]
    Run(String),
}

/// Loads a scenario file, or the built-in paper scenario.
pub fn load_scenario(path: Option<&Path>) -> Result<Scenario, DemoError> {
    match path {
        Some(p) => {
            Scenario::from_path(p).map_err(|e| DemoError::Scenario(one_line(&e.to_string())))
        }
        None => Scenario::from_toml(PAPER_SCENARIO, "scenarios/paper.toml (built in)")
            .map_err(|e| DemoError::Scenario(one_line(&e.to_string()))),
    }
}

/// Loads a DBC file, or the built-in wipcar.dbc.
pub fn load_dbc(path: Option<&Path>) -> Result<Database, DemoError> {
    match path {
        Some(p) => Database::from_path(p).map_err(|e| DemoError::Dbc(one_line(&e.to_string()))),
        None => Database::from_str_with_origin(WIPCAR_DBC, "dbc/wipcar.dbc (built in)")
            .map_err(|e| DemoError::Dbc(one_line(&e.to_string()))),
    }
}

/// Collapses a multi-line message to one line.
pub fn one_line(s: &str) -> String {
    s.split('\n')
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join("; ")
}

/// The gateway configuration for a scenario: defaults, auto-arm (nobody presses the arm
/// switch in a simulation), the scenario's vehicle as the model, the motors' rating as the
/// torque limit.
pub fn demo_config(scenario: &Scenario, bus: &str, controller: ControllerKind) -> GatewayConfig {
    let mut cfg = GatewayConfig::new(bus, "dbc/wipcar.dbc");
    cfg.arming.auto_arm = true;
    cfg.controller.kind = controller;
    cfg.vehicle = wipcar_sim_ecu::study::model_params(&scenario.vehicle);
    cfg.limits.torque_nm = cfg.limits.torque_nm.min(scenario.motors.rated_torque);
    cfg.telemetry.mavlink.clear();
    // Real-time demos ask for SCHED_FIFO for the control thread (best effort: without the
    // permission the thread runs at normal priority, with a warning).
    cfg.realtime.fifo_priority = Some(10);
    cfg
}

/// Keys of the gateway configuration that a demo's `--config` file may not set, because the
/// command line or the scenario sets them (or the demo does not use them), with the reason.
const OVERLAY_REFUSED: &[(&str, &str)] = &[
    ("bus", "the demo's bus is set by --bus"),
    ("dbc", "the demo's DBC is set by --dbc"),
    ("vehicle", "the demo's vehicle model comes from --scenario"),
    ("log", "the demo writes its files to --out"),
    (
        "controller.kind",
        "the demo's controller is set by --controller",
    ),
    (
        "telemetry.mavlink",
        "the demo's MAVLink endpoints are set by --mavlink",
    ),
    (
        "control.heading_ref_rad",
        "the demo's references come from --scenario",
    ),
    (
        "control.heading_ref_rate",
        "the demo's references come from --scenario",
    ),
    (
        "control.status_period_s",
        "the demo prints its status once a second",
    ),
];

/// Overlays a gateway configuration file on a demo's configuration (`demo --config FILE`):
/// the file holds only the keys it changes, in the sections of the gateway's config file
/// (`[timeouts]`, `[control]`, `[limits]`, `[arming]`, `[controller]` gains and speed loop,
/// `[telemetry]`, `[realtime]`); every other value stays the demo's. Keys the command line or
/// the scenario sets (see `OVERLAY_REFUSED`) are refused. Errors name the file, the key and,
/// where known, the line. Returns `key = value` for every value the file set, sorted by key.
pub fn overlay_config(cfg: &mut GatewayConfig, path: &Path) -> Result<Vec<String>, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let parse_err = |key: &str, e: &toml::de::Error, text: &str| ConfigError::Parse {
        path: path.to_path_buf(),
        key: key.to_string(),
        reason: one_line(e.message()),
        line: e
            .span()
            .map(|s| text[..s.start.min(text.len())].matches('\n').count() + 1),
    };
    let over: toml::Table = text.parse().map_err(|e| parse_err(".", &e, &text))?;
    let mut keys = Vec::new();
    leaf_keys(&over, "", &mut keys);
    for (key, _) in &keys {
        if let Some((refused, why)) = OVERLAY_REFUSED
            .iter()
            .find(|(r, _)| key == r || key.starts_with(&format!("{r}.")))
        {
            return Err(ConfigError::Invalid {
                path: path.to_path_buf(),
                key: key.clone(),
                reason: format!("`{refused}` cannot be set by the demo's --config: {why}"),
            });
        }
    }
    // The file against the schema, alone (unknown keys, wrong types, ranges: with the file's own
    // line numbers), with a placeholder bus and DBC appended after its last line ...
    let alone = format!("{text}\n[bus]\ninterface = \"inproc\"\n[dbc]\npath = \"demo.dbc\"\n");
    GatewayConfig::parse(&alone, path)?;
    // ... then laid over the demo's values, table by table, and the result validated as a whole.
    let mut base = toml::Table::try_from(&*cfg).map_err(|e| ConfigError::Invalid {
        path: path.to_path_buf(),
        key: ".".to_string(),
        reason: format!("the demo's configuration does not serialise: {e}"),
    })?;
    merge_tables(&mut base, &over);
    let merged: GatewayConfig = serde_path_to_error::deserialize(toml::Value::Table(base))
        .map_err(|e| ConfigError::Parse {
            path: path.to_path_buf(),
            key: e.path().to_string(),
            reason: one_line(&e.inner().to_string()),
            line: None,
        })?;
    merged.validate(path)?;
    *cfg = merged;
    Ok(keys
        .into_iter()
        .map(|(k, v)| format!("{k} = {v}"))
        .collect())
}

/// The dotted path and value of every non-table value of `t` (arrays count as values).
fn leaf_keys(t: &toml::Table, prefix: &str, out: &mut Vec<(String, String)>) {
    for (k, v) in t {
        let key = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            toml::Value::Table(sub) => leaf_keys(sub, &key, out),
            _ => out.push((key, v.to_string())),
        }
    }
}

/// Lays `over` onto `base`: tables merge key by key, any other value replaces.
fn merge_tables(base: &mut toml::Table, over: &toml::Table) {
    for (k, v) in over {
        match (base.get_mut(k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge_tables(b, o),
            _ => {
                base.insert(k.clone(), v.clone());
            }
        }
    }
}

/// The core's references for a scenario: its heading reference; its speed reference if it
/// has one, the pedals if it has a pedal profile, else no outer loop (the paper's setting).
pub fn demo_core_options(scenario: &Scenario, cfg: &GatewayConfig) -> CoreOptions {
    let r = &scenario.reference;
    let speed_source = if let Some(v) = r.speed {
        SpeedSource::Fixed(v)
    } else if !scenario.pedals.is_empty() {
        SpeedSource::Pedals
    } else {
        SpeedSource::Off { tilt_ref: r.tilt }
    };
    CoreOptions {
        speed_source,
        heading_ref: HeadingRef {
            offset: r.heading_offset,
            rate: r.heading_rate,
            amplitude: r.heading_amplitude,
            frequency: r.heading_frequency,
        },
        wheel_radius: cfg.vehicle.wheel_radius,
        speed_loop: cfg.controller.speed_loop,
        ref_time_from_arming: false,
    }
}

/// The core for a configuration.
pub fn build_core(
    cfg: &GatewayConfig,
    db: &Database,
    opts: CoreOptions,
) -> Result<ControlCore, DemoError> {
    let ctrl = crate::controllers::build(
        cfg.controller.kind,
        &cfg.controller.gains,
        cfg.vehicle,
        cfg.limits.torque_nm,
    )
    .map_err(|e| DemoError::Config(e.to_string()))?;
    ControlCore::new(cfg, db, ctrl, opts).map_err(|e| DemoError::Dbc(e.to_string()))
}

/// Per-cycle recording: run.csv and the summary metrics.
pub struct RunRecorder {
    csv: Option<RunCsv<BufWriter<File>>>,
    csv_path: Option<PathBuf>,
    metrics: MetricsAccumulator,
    rows: u64,
}

impl RunRecorder {
    /// Writes run.csv to `path` (None: metrics only).
    pub fn new(
        path: Option<&Path>,
        settle_s: f64,
        fall_tilt: f64,
        v_ref_default: f64,
    ) -> Result<Self, DemoError> {
        let csv = match path {
            Some(p) => Some(
                File::create(p)
                    .map(BufWriter::new)
                    .and_then(RunCsv::new)
                    .map_err(|e| DemoError::Output {
                        path: p.to_path_buf(),
                        reason: e.to_string(),
                    })?,
            ),
            None => None,
        };
        Ok(RunRecorder {
            csv,
            csv_path: path.map(Path::to_path_buf),
            metrics: MetricsAccumulator::new(settle_s, fall_tilt, v_ref_default),
            rows: 0,
        })
    }

    /// Adds a cycle (with the ground truth, when simulated).
    pub fn add(&mut self, row: &CycleRow) -> Result<(), DemoError> {
        self.metrics.add(row);
        self.rows += 1;
        if let Some(w) = &mut self.csv {
            w.write(row).map_err(|e| DemoError::Output {
                path: self.csv_path.clone().unwrap_or_default(),
                reason: e.to_string(),
            })?;
        }
        Ok(())
    }

    /// The metrics accumulated.
    pub fn metrics(&self) -> &MetricsAccumulator {
        &self.metrics
    }

    /// Rows written.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Flushes run.csv.
    pub fn finish(self) -> Result<MetricsAccumulator, DemoError> {
        if let Some(w) = self.csv {
            w.finish().map_err(|e| DemoError::Output {
                path: self.csv_path.clone().unwrap_or_default(),
                reason: e.to_string(),
            })?;
        }
        Ok(self.metrics)
    }
}

/// summary.json's faults list: each injected fault with the first detection at or after its
/// start (kind = the injected kind), then every detection no injected fault explains (kind =
/// the gateway's cause, t = its detection time).
pub fn fault_entries(scenario: Option<&Scenario>, detected: &[FaultRecord]) -> Vec<FaultEntry> {
    let mut used = vec![false; detected.len()];
    let mut out = Vec::new();
    if let Some(s) = scenario {
        for f in &s.fault {
            let hit = detected.iter().enumerate().find(|(i, d)| {
                !used[*i] && d.t.as_secs_f64() + 1e-9 >= f.t && d.cause.name() != "estop_request"
            });
            match hit {
                Some((i, d)) => {
                    used[i] = true;
                    out.push(FaultEntry {
                        t: f.t,
                        kind: f.kind.name().to_string(),
                        detected_t: Some(d.t.as_secs_f64()),
                        action: d.action.name().to_string(),
                        detected_as: Some(d.cause.name().to_string()),
                        fault_code: Some(d.cause.code().label().to_string()),
                    });
                }
                None => out.push(FaultEntry {
                    t: f.t,
                    kind: f.kind.name().to_string(),
                    detected_t: None,
                    action: "none".to_string(),
                    detected_as: None,
                    fault_code: None,
                }),
            }
        }
    }
    for (i, d) in detected.iter().enumerate() {
        if !used[i] {
            out.push(FaultEntry {
                t: d.t.as_secs_f64(),
                kind: d.cause.name().to_string(),
                detected_t: Some(d.t.as_secs_f64()),
                action: d.action.name().to_string(),
                detected_as: Some(d.cause.name().to_string()),
                fault_code: Some(d.cause.code().label().to_string()),
            });
        }
    }
    out
}

/// The summary of a finished run.
#[allow(clippy::too_many_arguments)]
pub fn summary(
    scenario_name: &str,
    seed: u64,
    duration_s: f64,
    core: &ControlCore,
    metrics: &MetricsAccumulator,
    faults: Vec<FaultEntry>,
    virtual_clock: bool,
    final_state: crate::supervisor::SupState,
) -> Summary {
    let ic = core.input_counters();
    let (tx, _) = core.tx_counters();
    let tm = core.timing();
    Summary {
        scenario: scenario_name.to_string(),
        controller: core.controller_name().to_string(),
        seed,
        duration_s,
        fell: metrics.fell(),
        metrics: metrics.metrics(),
        bus: BusCounters {
            frames_rx: ic.frames_rx,
            frames_tx: tx,
            decode_errors: ic.decode_errors,
            e2e_errors: ic.e2e_errors,
            timeouts: ic.timeouts,
        },
        timing: Timing {
            control_rate_hz: tm.rate_hz(),
            cycles: tm.cycles(),
            overruns: tm.overruns(),
            latency_us_p50: tm.latency.quantile_us(0.5),
            latency_us_p99: tm.latency.quantile_us(0.99),
            latency_us_max: tm.latency.max_us(),
            jitter_us_p99: tm.jitter.quantile_us(0.99),
            clock: if virtual_clock { "virtual" } else { "real" },
        },
        faults,
        final_state: final_state.name().to_string(),
    }
}

/// Writes summary.json.
pub fn write_summary(path: &Path, s: &Summary) -> Result<(), DemoError> {
    let text = serde_json::to_string_pretty(s).map_err(|e| DemoError::Output {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    std::fs::write(path, text + "\n").map_err(|e| DemoError::Output {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })
}

/// Draws the four figures from run.csv with the simulator's plot functions.
pub fn figures(dir: &Path, label: &str) -> Result<Vec<PathBuf>, DemoError> {
    use wipcar_sim_ecu::plot;
    let csv = dir.join("run.csv");
    let series = plot::RunSeries::from_csv(label, &csv).map_err(|e| DemoError::Output {
        path: csv.clone(),
        reason: e.to_string(),
    })?;
    plot::paper_figures(dir, &[series]).map_err(|e| DemoError::Output {
        path: dir.to_path_buf(),
        reason: e.to_string(),
    })
}

/// A row with the ground truth filled in.
pub fn row_with_truth(report: &CycleReport, truth: &GroundTruth) -> CycleRow {
    let mut row = report.row;
    row.truth = Some(truth_of(truth));
    row
}

/// What a fast demo run produced.
#[derive(Debug)]
pub struct FastResult {
    /// The summary (also written to summary.json).
    pub summary: Summary,
    /// Files written.
    pub files: Vec<PathBuf>,
}

/// Options of a virtual-time run.
#[derive(Debug, Clone)]
pub struct FastOptions {
    /// Output directory (created).
    pub out: PathBuf,
    /// Run length, s (default: the scenario's).
    pub duration_s: Option<f64>,
    /// Draw the figures.
    pub figures: bool,
    /// Write can.log.
    pub can_log: bool,
    /// Called with the virtual time every simulated second (progress).
    pub progress: Option<fn(f64, f64)>,
}

/// The demo in virtual time: vehicle and gateway in lock step (`--fast`). `hook` runs after
/// every cycle (the MAVLink core in virtual time, requests).
pub fn run_fast(
    scenario: &Scenario,
    db: &Database,
    cfg: &GatewayConfig,
    opts: &FastOptions,
    mut hook: Option<&mut crate::control_cycle::CycleHook<'_>>,
) -> Result<FastResult, DemoError> {
    std::fs::create_dir_all(&opts.out).map_err(|e| DemoError::Output {
        path: opts.out.clone(),
        reason: e.to_string(),
    })?;
    let core_opts = demo_core_options(scenario, cfg);
    let mut core = build_core(cfg, db, core_opts)?;
    let vehicle =
        Vehicle::new(db, scenario).map_err(|e| DemoError::Dbc(one_line(&e.to_string())))?;
    let can_path = opts.out.join("can.log");
    let can = if opts.can_log {
        Some(BufWriter::new(File::create(&can_path).map_err(|e| {
            DemoError::Output {
                path: can_path.clone(),
                reason: e.to_string(),
            }
        })?))
    } else {
        None
    };
    let mut run = LockstepRun::new(vehicle, can);
    let csv_path = opts.out.join("run.csv");
    let mut rec = RunRecorder::new(
        Some(&csv_path),
        scenario.settle_s,
        cfg.limits.fall_tilt_rad,
        scenario.reference.speed.unwrap_or(scenario.initial.speed),
    )?;
    let duration = opts.duration_s.unwrap_or(scenario.duration_s);
    let end = Duration::from_secs_f64(duration);
    let mut err: Option<DemoError> = None;
    let mut next_progress = 1.0;
    run.run_until(&mut core, end, &mut |core, report, truth| {
        let row = row_with_truth(report, truth);
        if err.is_none()
            && let Err(e) = rec.add(&row)
        {
            err = Some(e);
        }
        if let Some(h) = hook.as_deref_mut() {
            h(core, report);
        }
        if let Some(p) = opts.progress
            && row.t >= next_progress
        {
            p(row.t, duration);
            next_progress += 1.0;
        }
    })
    .map_err(|e| DemoError::Run(e.to_string()))?;
    if let Some(e) = err {
        return Err(e);
    }
    let final_state = core.state();
    run.shutdown(&mut core)
        .map_err(|e| DemoError::Run(e.to_string()))?;
    if let Some(mut w) = run.finish() {
        use std::io::Write;
        w.flush().map_err(|e| DemoError::Output {
            path: can_path.clone(),
            reason: e.to_string(),
        })?;
    }
    let metrics = rec.finish()?;
    let faults = fault_entries(Some(scenario), core.faults());
    let s = summary(
        &scenario.name,
        scenario.seed,
        duration,
        &core,
        &metrics,
        faults,
        true,
        final_state,
    );
    let mut files = vec![opts.out.join("summary.json"), csv_path];
    if opts.can_log {
        files.push(can_path);
    }
    write_summary(&opts.out.join("summary.json"), &s)?;
    if opts.figures {
        files.extend(figures(
            &opts.out,
            &format!("gateway {}", core.controller_name()),
        )?);
    }
    Ok(FastResult { summary: s, files })
}
