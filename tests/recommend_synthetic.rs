//! Insole recommendation on a synthetic patient (two synthetic stances of
//! src/insoles/synthetic.rs), with real simulations: a feasible target taken
//! from what the simulations show is achievable is met in a fresh
//! simulation at the returned stiffness; an impossible one gets the
//! "no stiffness in range achieves this" verdict with the closest stiffness.

use podokin::dynamics::LigamentParameters;
use podokin::insoles::{
    synthetic_trial, AngleCurves, ControllerMode, Insole, Prediction, StanceTrial,
    SyntheticTrialOptions,
};
use podokin::model;
use podokin::recommend::{
    recommend_with, EffectModel, RecommendOptions, SimulatedPatient, Target, Verdict,
};

fn patient() -> Vec<StanceTrial> {
    let m = model::builtin();
    let a = synthetic_trial(&m, &SyntheticTrialOptions::default()).unwrap();
    let b = synthetic_trial(
        &m,
        &SyntheticTrialOptions {
            body_weight_n: 600.0,
            stance_s: 0.64,
            frames: 65,
            ..SyntheticTrialOptions::default()
        },
    )
    .unwrap();
    vec![a, b]
}

/// 3 x 3 grid over the box and a short refinement: keeps the test at ~40 simulations.
fn coarse(max_refinement_points: usize) -> RecommendOptions {
    let mut grid = Vec::new();
    for b in [10.0, 50.0, 90.0] {
        for t in [1.0, 3.5, 6.0] {
            grid.push(Insole {
                bending: b,
                torsion: t,
            });
        }
    }
    RecommendOptions {
        grid,
        max_refinement_points,
        threads: 2,
        ..RecommendOptions::default()
    }
}

/// Forefoot transverse P2-P3 effect of each trial in a fresh simulation
/// (new reference torques, barefoot and insole runs), degrees.
fn fresh_effects(trials: &[StanceTrial], insole: Insole, joint: usize, plane: usize) -> Vec<f64> {
    trials
        .iter()
        .map(|t| {
            let p = Prediction::new(t, LigamentParameters::default()).unwrap();
            let run = |i: Option<Insole>| {
                let r = p.simulate(i, ControllerMode::Passive).unwrap();
                AngleCurves::from_frames(&t.model, &r.q)
                    .unwrap()
                    .phase_means()
            };
            let (bare, ins) = (run(None), run(Some(insole)));
            (1..=2)
                .map(|k| ins[joint][plane][k] - bare[joint][plane][k])
                .sum::<f64>()
                / 2.0
        })
        .collect()
}

#[test]
#[ignore = "~80 stance simulations: minutes with optimisation, hours without; run with --ignored and --config profile.dev.package.podokin.opt-level=3"]
fn synthetic_patient_recommendation_meets_target_in_fresh_simulation() {
    let trials = patient();
    let patient = SimulatedPatient::new(&trials, ControllerMode::Passive).unwrap();
    // What is achievable: the stiffest insole's forefoot transverse P2-P3 effect.
    let stiff = Insole {
        bending: 90.0,
        torsion: 6.0,
    };
    let e = patient.effects(stiff).unwrap();
    let largest: f64 = e
        .iter()
        .map(|t| (t[2][2][1] + t[2][2][2]) / 2.0)
        .sum::<f64>()
        / e.len() as f64;
    println!("forefoot transverse P2-P3 at (90, 6), mean over trials: {largest:.3} deg");
    assert!(largest.abs() > 0.05, "no measurable effect: {largest}");
    // Half of it, in its own direction, plus the sagittal within-range constraint.
    let (kind, half) = if largest < 0.0 {
        ("at_most", largest / 2.0)
    } else {
        ("at_least", largest / 2.0)
    };
    let target = Target::from_json(&format!(
        r#"{{"constraints": [
          {{"joint": "midfoot_forefoot", "plane": "transverse", "phases": ["P2", "P3"], "kind": "{kind}", "value_deg": {half}}},
          {{"joint": "midfoot_forefoot", "plane": "sagittal", "phases": ["P2", "P3"], "kind": "within"}}]}}"#
    ))
    .unwrap();
    let r = recommend_with(&patient, &target, &coarse(8)).unwrap();
    println!("{}", serde_json::to_string_pretty(&r.constraints).unwrap());
    println!("{}", r.message);
    assert_eq!(r.verdict, Verdict::Achieved);
    let k = r.stiffness;
    assert!((10.0..=90.0).contains(&k.bending) && (1.0..=6.0).contains(&k.torsion));
    // Fresh simulation at the returned stiffness.
    let fresh = fresh_effects(&trials, k, 2, 2);
    let mean = fresh.iter().sum::<f64>() / fresh.len() as f64;
    println!("fresh forefoot transverse P2-P3 at {k:?}: {fresh:?} (mean {mean:.3})");
    let c = &target.constraints[0];
    assert!(c.margin_deg(mean) >= 0.0, "fresh mean {mean} misses {half}");
    // Same numbers as the search's (the simulation is deterministic).
    for (a, b) in fresh.iter().zip(&r.constraints[0].per_trial_deg) {
        assert!((a - b).abs() < 1e-9, "{a} vs {b}");
    }
    let sag = fresh_effects(&trials, k, 2, 0);
    for s in sag {
        assert!(target.constraints[1].margin_deg(s) >= 0.0, "sagittal {s}");
    }

    // Impossible: 50 deg more in the same direction.
    let sign = if largest < 0.0 { -1.0 } else { 1.0 };
    let impossible = Target::from_json(&format!(
        r#"{{"constraints": [{{"joint": "midfoot_forefoot", "plane": "transverse", "phases": ["P2", "P3"], "kind": "{kind}", "value_deg": {}}}]}}"#,
        50.0 * sign
    ))
    .unwrap();
    let r = recommend_with(&patient, &impossible, &coarse(4)).unwrap();
    println!("{}", r.message);
    assert_eq!(r.verdict, Verdict::NoStiffnessAchieves);
    assert!(r.message.contains("no stiffness in range achieves this"));
    let c = &r.constraints[0];
    assert!((c.shortfall_deg - (50.0 - c.effect_deg.mean * sign)).abs() < 1e-9);
    // The closest is at least as close as the stiffest grid point.
    assert!(c.effect_deg.mean * sign >= largest * sign - 1e-9);
}
