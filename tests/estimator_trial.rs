//! The trial-level pipeline (issue 5): a synthetic trial end to end, and
//! the errors a trial can end in (in-shoe, missing markers, a plate pose
//! far from the markers, cancellation).
//!
//! `accuracy_table_prints` and `speed_prints` are the benchmarks (ignored:
//! run them in release with `--ignored --nocapture`, see docs/accuracy.md).
//! The other tests take minutes unoptimised, so a debug build ignores them
//! and scripts/test-all.sh runs them with `--release`.

use podokin::accuracy::{
    accuracy_table_with_progress, foot_curves, speed_benchmark, synth_input,
};
use podokin::estimator::{estimate_trial, EstimateOptions, EstimateTrialError, MarkerSet};
use podokin::model::FootCoord;
use podokin::recording::SensorPlacement;

fn python() -> Option<std::path::PathBuf> {
    if let Ok(p) = std::env::var("PODOKIN_PYTHON") {
        return Some(p.into());
    }
    let out = std::process::Command::new("bash")
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/python/ensure_venv.sh"
        ))
        .output()
        .ok()?;
    out.status.success().then(|| {
        String::from_utf8_lossy(&out.stdout)
            .trim()
            .to_string()
            .into()
    })
}

/// The balanced marker scale (thesis 5.5: pressure and marker errors of
/// the same order of magnitude): over the stance frames with pressure, the
/// median of f_pp / f_M (both at the solution, f_M with the trial's s_M) is
/// within a factor 3 of 1; a fixed s_M is used and reported as given, a
/// negative one is refused.
#[test]
#[cfg_attr(debug_assertions, ignore = "trial estimates: cargo test --release --test estimator_trial")]
fn the_marker_scale_balances_pressure_and_marker_errors() {
    use podokin::estimator::MarkerScale;
    let trial = synth_input(3).unwrap();
    let k = estimate_trial(&trial.input(), &EstimateOptions::default(), &mut |_| true).unwrap();
    assert!(k.marker_scale.is_finite() && k.marker_scale > 0.0);
    let mut ratios: Vec<f64> = k
        .frames
        .iter()
        .filter(|f| f.f_pp > 0.0 && f.f_m > 0.0)
        .map(|f| f.f_pp / f.f_m)
        .collect();
    assert!(
        ratios.len() > k.frames.len() / 2,
        "{} of {}",
        ratios.len(),
        k.frames.len()
    );
    ratios.sort_by(f64::total_cmp);
    let median = ratios[ratios.len() / 2];
    assert!(
        (1.0 / 3.0..3.0).contains(&median),
        "median f_pp / f_M {median:.3} with s_M {:.3e}",
        k.marker_scale
    );
    let fixed = EstimateOptions {
        marker_scale: MarkerScale::Fixed(2.5e4),
        ..EstimateOptions::default()
    };
    let k = estimate_trial(&trial.input(), &fixed, &mut |_| true).unwrap();
    assert_eq!(k.marker_scale, 2.5e4);
    let bad = EstimateOptions {
        marker_scale: MarkerScale::Fixed(-1.0),
        ..EstimateOptions::default()
    };
    assert!(estimate_trial(&trial.input(), &bad, &mut |_| true).is_err());
}

/// One synthetic trial (seed 3) with PiGe + GRF: every stance frame is
/// estimated, the outcomes have 101 points, the .mot has 14 columns and one
/// row per frame, progress rises to 1, and the foot coordinates' RMS error
/// against the truth is printed and bounded. The goal (mean <= 3
/// deg on mean curves over 20 trials) is not a per-trial bound: measured
/// (defaults with the standing-sole prior; release build) RMS 0.6
/// (ankle), 0.6 (subtalar), 2.4 (MTP abduction), 5.2 (MTP flexion) and
/// 3.1-4.2 deg on the midtarsal and TMT coordinates (docs/accuracy.md; the
/// goal is met on mean curves over 20 trials, not per trial). The bound,
/// 15 deg, catches a broken pipeline (the scaled model gave 21 deg), not
/// the goal. The standing-sole prior's plane is reported and within its
/// spread, without a warning.
#[test]
#[cfg_attr(debug_assertions, ignore = "trial estimates: cargo test --release --test estimator_trial")]
fn a_synthetic_trial_end_to_end() {
    let trial = synth_input(3).unwrap();
    let mut last = 0.0;
    let mut calls = 0;
    let opts = EstimateOptions::default();
    let k = estimate_trial(&trial.input(), &opts, &mut |f| {
        assert!(f >= last - 1e-12, "progress went back: {last} -> {f}");
        last = f;
        calls += 1;
        true
    })
    .unwrap();
    assert!((last - 1.0).abs() < 1e-9 && calls > k.frames.len());
    assert_eq!(k.marker_set, MarkerSet::Pige);
    assert!(k.frames.len() > 50, "{} frames", k.frames.len());
    assert_eq!(k.frames.len(), k.stance.frames.len());
    let truth_t0 = trial.data.truth.stance_start_s;
    let truth_t1 = trial.data.truth.stance_end_s;
    eprintln!(
        "stance {:.3}-{:.3} s (truth {truth_t0:.3}-{truth_t1:.3}), {} frames, {} not converged, warnings {:?}",
        k.stance.t0_s,
        k.stance.t1_s,
        k.frames.len(),
        k.non_converged_frames.len(),
        k.warnings
    );
    eprintln!("contact model: {:?}", k.contact_model);
    assert!((k.stance.t0_s - truth_t0).abs() < 0.05 && (k.stance.t1_s - truth_t1).abs() < 0.05);
    for curves in k.outcomes.joint_angles_deg.values() {
        for c in curves.values() {
            assert_eq!(c.len(), 101);
            assert!(c.iter().all(|v| v.is_finite()));
        }
    }
    assert_eq!(k.outcomes.phase_means_deg.len(), 3);
    let mot = k.to_mot();
    assert_eq!(mot.column_names.len(), 14);
    assert_eq!(mot.times_s.len(), k.frames.len());
    assert!(mot.in_degrees);
    let csv = k.to_csv();
    assert_eq!(csv.lines().count(), k.frames.len() + 1);
    // the standing-sole prior holds: the pads' lowest points at neutral
    // within its spread of one plane, and no warning that it is strained
    let plane_rms = k
        .contact_model
        .refinement
        .as_ref()
        .and_then(|r| r.sole_plane_rms_m)
        .expect("the default refinement reports the sole plane");
    assert!(plane_rms < 0.003, "sole plane RMS {plane_rms} m");
    assert!(
        !k.warnings.iter().any(|w| w.contains("standing-sole prior")),
        "{:?}",
        k.warnings
    );
    let json = serde_json::to_string(&k).unwrap();
    let back: podokin::estimator::TrialKinematics = serde_json::from_str(&json).unwrap();
    assert_eq!(back.frames.len(), k.frames.len());
    let (est, truth) = foot_curves(&k, &trial.data);
    let mut worst = 0.0f64;
    for (c, coord) in FootCoord::FOOT.iter().enumerate() {
        let n = est[c].len() as f64;
        let rms = (est[c]
            .iter()
            .zip(&truth[c])
            .map(|(a, b)| (a - b).powi(2))
            .sum::<f64>()
            / n)
            .sqrt();
        let max = est[c]
            .iter()
            .zip(&truth[c])
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        eprintln!("{:>18}: rms {rms:.2} deg, max {max:.2} deg", coord.name());
        worst = worst.max(rms);
    }
    // measured on seed 3: worst 5.2 deg (mtp_flexion; 11.1 deg, midtarsal
    // AP, before the standing-sole prior)
    assert!(worst < 15.0, "worst rms {worst} deg");
}

/// Without the standing-sole prior the refinement reports no plane (and
/// the default reports one: `a_synthetic_trial_end_to_end`).
#[test]
#[cfg_attr(debug_assertions, ignore = "trial estimates: cargo test --release --test estimator_trial")]
fn without_the_standing_sole_prior_no_plane_is_reported() {
    let trial = synth_input(3).unwrap();
    let mut opts = EstimateOptions::default();
    opts.contact.sole_plane_sd_m = None;
    let k = estimate_trial(&trial.input(), &opts, &mut |_| true).unwrap();
    assert_eq!(
        k.contact_model.refinement.as_ref().map(|r| r.sole_plane_rms_m),
        Some(None)
    );
}

#[test]
#[cfg_attr(debug_assertions, ignore = "trial estimates: cargo test --release --test estimator_trial")]
fn an_in_shoe_recording_is_refused() {
    let mut trial = synth_input(4).unwrap();
    trial.data.pressure.placement = SensorPlacement::InShoe;
    let e = estimate_trial(&trial.input(), &EstimateOptions::default(), &mut |_| true).unwrap_err();
    assert_eq!(e, EstimateTrialError::InShoe);
    assert_eq!(e.code(), "estimate.in_shoe");
}

#[test]
#[cfg_attr(debug_assertions, ignore = "trial estimates: cargo test --release --test estimator_trial")]
fn missing_markers_are_named() {
    let mut trial = synth_input(4).unwrap();
    let dfi = trial.data.markers.marker_index("DFI").unwrap();
    trial.data.markers.names[dfi] = "TOE".into();
    let e = estimate_trial(&trial.input(), &EstimateOptions::default(), &mut |_| true).unwrap_err();
    assert_eq!(e.code(), "markers.missing");
    match e {
        EstimateTrialError::MarkersMissing { missing, .. } => assert_eq!(missing, vec!["DFI"]),
        e => panic!("{e:?}"),
    }
    // the same file with the name mapped back estimates (only checked up to the set-up)
    trial.setup.marker_map.insert("TOE".into(), "DFI".into());
    let mut stop_early = |f: f64| f < 0.05;
    let e =
        estimate_trial(&trial.input(), &EstimateOptions::default(), &mut stop_early).unwrap_err();
    assert_eq!(e, EstimateTrialError::Cancelled);
    // a marker present by name but without samples in stance is missing too
    let mut trial = synth_input(4).unwrap();
    let n = trial.data.markers.names.len();
    let ccrd = trial.data.markers.marker_index("CCrD").unwrap();
    for k in 0..trial.data.markers.frame_count() {
        trial.data.markers.positions_m[k * n + ccrd] = None;
    }
    let e = estimate_trial(&trial.input(), &EstimateOptions::default(), &mut |_| true).unwrap_err();
    assert_eq!(e.code(), "markers.missing", "{e}");
}

#[test]
#[cfg_attr(debug_assertions, ignore = "trial estimates: cargo test --release --test estimator_trial")]
fn a_plate_pose_one_metre_off_is_inconsistent() {
    for shift in [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]] {
        let mut trial = synth_input(4).unwrap();
        let o = &mut trial.setup.plate_pose.origin;
        for i in 0..3 {
            o[i] += shift[i];
        }
        let e =
            estimate_trial(&trial.input(), &EstimateOptions::default(), &mut |_| true).unwrap_err();
        assert_eq!(e.code(), "plate_pose.inconsistent", "shift {shift:?}: {e}");
    }
}

#[test]
#[cfg_attr(debug_assertions, ignore = "trial estimates: cargo test --release --test estimator_trial")]
fn cancellation_stops_the_run() {
    let trial = synth_input(5).unwrap();
    let mut calls = 0;
    let e = estimate_trial(&trial.input(), &EstimateOptions::default(), &mut |f| {
        calls += 1;
        f < 0.3
    })
    .unwrap_err();
    assert_eq!(e, EstimateTrialError::Cancelled);
    assert_eq!(e.code(), "job.cancelled");
    assert!(calls >= 4);
}

/// The accuracy table (issue 5 "Done means"): 20 trials, every marker
/// set, OpenSim IK beside them. Prints the markdown committed as
/// docs/accuracy.md.
#[test]
#[ignore]
fn accuracy_table_prints() {
    let n = std::env::var("PODOKIN_ACCURACY_TRIALS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20);
    let py = python();
    let report = accuracy_table_with_progress(n, 1000, py.as_deref(), &Default::default(), &mut |l| eprintln!("{l}"));
    println!("{report}");
    let speed = speed_benchmark(120, py.as_deref()).unwrap();
    println!("{speed}");
    if let Ok(p) = std::env::var("PODOKIN_ACCURACY_JSON") {
        std::fs::write(p, serde_json::to_vec_pretty(&report).unwrap()).unwrap();
    }
}

/// The speed benchmark alone.
#[test]
#[ignore]
fn speed_prints() {
    let speed = speed_benchmark(120, python().as_deref()).unwrap();
    println!("{speed}");
}
