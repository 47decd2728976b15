//! Acceptance of the controllers on the paper's scenario in the offline study (500 Hz, one period
//! of delay, 5 ms motor lag, 200 N m saturation, 5 % noise), and the study's outputs.
#![allow(clippy::unwrap_used)]

use wipcar_controller::{ControllerKind, NeuralAdaptive, NeuralAdaptiveConfig};
use wipcar_gateway::lab::metrics::METRIC_KEYS;
use wipcar_gateway::lab::plot::{RunSeries, paper_figures};
use wipcar_gateway::lab::study::outputs::{summary_json, write_outputs};
use wipcar_gateway::lab::study::{LoopConfig, RunResult, build_controller, run};
use wipcar_gateway::record::RUN_CSV_COLUMNS;
use wipcar_sim_ecu::scenario::Scenario;

fn run_kind(s: &Scenario, kind: ControllerKind) -> RunResult {
    let lc = LoopConfig {
        time_steps: false,
        ..LoopConfig::for_scenario(s)
    };
    let mut c = build_controller(kind, &s.vehicle, lc.rated_torque).unwrap();
    run(s, c.as_mut(), &lc).unwrap()
}

#[test]
fn neural_adaptive_meets_the_acceptance_bounds_and_beats_pd() {
    let s = Scenario::paper().unwrap();
    let na = run_kind(&s, ControllerKind::NeuralAdaptive);
    let m = na.metrics;
    assert!(!na.fell, "neural-adaptive fell at {:?}", na.fell_at);
    assert_eq!(na.rows.len(), 15_001, "ran the whole 30 s at 500 Hz");
    assert_eq!(m.outside_bounds(), None);
    // Bounded: weights inside their projection balls, torques within the rating, speed sane.
    // The speed peaks while the initial 10 degrees are recovered: 2.01 m/s at 0.032 s measured
    // here. The balance-first allocation raised it (in `study paper`'s run from 1.78 to 2.10
    // m/s): the heading's 0.2 rad initial error used to take up to 200 N m of differential
    // torque and with it common mode; now the balance gets the whole 200 N m on both wheels,
    // and the tilt is back sooner (max |tilt| after 0.5 s 1.6e-3 -> 1.3e-3 rad).
    let cfg = NeuralAdaptiveConfig::default();
    for r in &na.rows {
        assert!(r.internals.weight_norm_heading <= cfg.heading.w_max + 1e-9);
        assert!(r.internals.weight_norm_tilt <= cfg.tilt.w_max + 1e-9);
        assert!(r.applied.left.abs() <= 200.0 + 1e-9 && r.applied.right.abs() <= 200.0 + 1e-9);
        assert!(
            r.truth.speed.abs() < 2.5,
            "speed {} at {}",
            r.truth.speed,
            r.t
        );
    }
    assert!(m.weight_norm_max > 0.0 && m.weight_norm_max.is_finite());

    let pd = run_kind(&s, ControllerKind::Pd);
    assert!(!pd.fell);
    assert!(
        m.tilt_rms_rad < 0.6 * pd.metrics.tilt_rms_rad,
        "tilt RMS: neural-adaptive {} vs pd {}",
        m.tilt_rms_rad,
        pd.metrics.tilt_rms_rad
    );
    assert!(
        m.heading_rms_error_rad <= pd.metrics.heading_rms_error_rad,
        "heading RMS: neural-adaptive {} vs pd {}",
        m.heading_rms_error_rad,
        pd.metrics.heading_rms_error_rad
    );
    let ct = run_kind(&s, ControllerKind::ComputedTorque);
    assert!(!ct.fell);
    assert_eq!(ct.metrics.outside_bounds(), None);
}

fn saturated_fraction(r: &RunResult, settle: f64) -> f64 {
    let after: Vec<_> = r.rows.iter().filter(|x| x.t >= settle).collect();
    let sat = after
        .iter()
        .filter(|x| x.cmd.left.abs() >= 199.99 || x.cmd.right.abs() >= 199.99)
        .count();
    sat as f64 / after.len().max(1) as f64
}

#[test]
fn the_papers_tilt_gain_is_unstable_in_the_sampled_delayed_loop() {
    use wipcar_controller::{Pd, PdConfig};
    let s = Scenario::paper().unwrap();
    let lc = LoopConfig {
        time_steps: false,
        ..LoopConfig::for_scenario(&s)
    };
    // With the motors' saturation the paper's gains end in a bang-bang limit cycle: bounded, but
    // the command sits at the 200 N m limit most of the time, against almost never for the
    // defaults.
    let mut paper = NeuralAdaptive::new(NeuralAdaptiveConfig::paper()).unwrap();
    let r = run(&s, &mut paper, &lc).unwrap();
    let chatter = saturated_fraction(&r, s.settle_s);
    assert!(chatter > 0.5, "paper gains: saturated {chatter}");
    let default = run_kind(&s, ControllerKind::NeuralAdaptive);
    let calm = saturated_fraction(&default, s.settle_s);
    assert!(calm < 0.001, "defaults: saturated {calm}");
    // Without saturation the same loop diverges: k2P = 6000 puts the tilt pole near -840 rad/s,
    // beyond what 500 Hz with one period of delay supports.
    let unsaturated = LoopConfig {
        rated_torque: 1e9,
        motor_lag_s: 0.0,
        ..lc
    };
    let mut pd = Pd::new(PdConfig {
        torque_limit: 1e9,
        ..PdConfig::paper()
    })
    .unwrap();
    let r = run(&s, &mut pd, &unsaturated).unwrap();
    assert!(
        r.fell && r.fell_at.unwrap() < 1.0,
        "fell at {:?}",
        r.fell_at
    );
    // At 1 kHz without delay the paper's gains hold (the notes' independent simulation).
    let fast = LoopConfig {
        control_rate_hz: 1000.0,
        plant_substeps: 10,
        delay_periods: 0,
        ..unsaturated
    };
    let r = run(&s, &mut pd, &fast).unwrap();
    assert!(
        !r.fell && r.metrics.tilt_max_abs_rad < 0.05,
        "{:?}",
        r.metrics
    );
}

#[test]
fn runs_are_deterministic_for_a_seed_and_the_seed_matters() {
    let mut s = Scenario::paper().unwrap();
    s.duration_s = 3.0;
    s.settle_s = 1.0;
    let a = run_kind(&s, ControllerKind::NeuralAdaptive);
    let b = run_kind(&s, ControllerKind::NeuralAdaptive);
    // Debug text compares NaN cells (no speed reference) as equal, unlike ==.
    assert_eq!(format!("{:?}", a.rows), format!("{:?}", b.rows));
    s.seed = 2;
    let c = run_kind(&s, ControllerKind::NeuralAdaptive);
    assert_ne!(a.rows[100].meas, c.rows[100].meas);
}

#[test]
fn outputs_follow_the_interfaces_note() {
    let mut s = Scenario::paper().unwrap();
    s.duration_s = 2.0;
    s.settle_s = 1.0;
    let dir = std::env::temp_dir().join(format!("wipcar-study-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut series = Vec::new();
    let db = wipcar_gateway::lab::demo::load_dbc(None).unwrap();
    for kind in ControllerKind::ALL {
        let r = run_kind(&s, kind);
        write_outputs(&dir, &s, &r, &db).unwrap();
        assert!(dir.join(kind.name()).join("run.mcap").is_file());
        let sum = summary_json(&s, &r);
        assert_eq!(sum["controller"], kind.name());
        assert_eq!(sum["scenario"], "paper");
        for key in METRIC_KEYS {
            assert!(sum["metrics"][key].is_number(), "metrics.{key}");
        }
        assert_eq!(sum["clock"]["mode"], "lockstep");
        assert!(sum["clock"]["pace"].is_null());
        assert_eq!(sum["bus"]["transport"], "none");
        assert_eq!(sum["fell"], false);
        let csv = std::fs::read_to_string(dir.join(kind.name()).join("run.csv")).unwrap();
        let mut lines = csv.lines();
        assert_eq!(lines.next().unwrap(), RUN_CSV_COLUMNS.join(","));
        assert_eq!(lines.count(), 1001);
        // The figures read the CSV back the way the gateway's demo will.
        let back =
            RunSeries::from_csv(kind.name(), &dir.join(kind.name()).join("run.csv")).unwrap();
        let direct = RunSeries::from_rows(kind.name(), &r.rows);
        assert_eq!(back.t.len(), direct.t.len());
        assert!((back.tilt[500] - direct.tilt[500]).abs() < 1e-12);
        series.push(back);
    }
    let files = paper_figures(&dir, &series).unwrap();
    for f in files {
        let bytes = std::fs::read(&f).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{}", f.display());
        assert!(
            bytes.len() > 10_000,
            "{} is {} bytes",
            f.display(),
            bytes.len()
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_csv_without_a_column_is_an_error_naming_it() {
    let e = RunSeries::from_csv_text("x", "t,state\n0,armed\n", "run.csv").unwrap_err();
    assert!(
        e.to_string().contains("missing column `ref_heading`"),
        "{e}"
    );
    let text = format!(
        "{}\n{}\n",
        RUN_CSV_COLUMNS.join(","),
        vec!["zz"; 26].join(",")
    );
    let e = RunSeries::from_csv_text("x", &text, "run.csv").unwrap_err();
    assert!(e.to_string().contains("line 2"), "{e}");
}

#[test]
fn a_bad_loop_setting_is_named() {
    let s = Scenario::paper().unwrap();
    let lc = LoopConfig {
        plant_substeps: 0,
        ..LoopConfig::for_scenario(&s)
    };
    let mut c = build_controller(ControllerKind::Pd, &s.vehicle, 200.0).unwrap();
    let e = run(&s, c.as_mut(), &lc).unwrap_err();
    assert!(e.to_string().contains("plant_substeps"), "{e}");
    let e = LoopConfig::with_rate(&s, 300.0).unwrap_err();
    assert!(
        e.to_string().contains("does not divide the plant rate"),
        "{e}"
    );
    assert_eq!(LoopConfig::with_rate(&s, 250.0).unwrap().plant_substeps, 4);
}
