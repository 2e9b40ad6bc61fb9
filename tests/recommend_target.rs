//! Insole recommendation: target parsing and validation, and the search on
//! closed-form effect models (known optimum, known shortfall, known spread).

use podokin::insoles::Insole;
use podokin::recommend::{
    recommend_with, ConstraintKind, EffectModel, PhaseEffects, RecommendError, RecommendOptions,
    Target, Verdict,
};

/// Joint indices (JOINTS order) and plane indices (PLANES order).
const MIDFOOT_FOREFOOT: usize = 2;
const SAGITTAL: usize = 0;
const TRANSVERSE: usize = 2;

/// Closed-form patient: per trial `scale`, forefoot transverse (all phases)
/// = -scale (0.05 k_B + 0.2 k_T) (adduction), sagittal = -0.2 scale k_B.
struct Linear {
    scales: Vec<f64>,
}

impl EffectModel for Linear {
    fn trial_count(&self) -> usize {
        self.scales.len()
    }
    fn effects(&self, i: Insole) -> Result<Vec<PhaseEffects>, RecommendError> {
        Ok(self
            .scales
            .iter()
            .map(|s| {
                let mut e = [[[0.0; 4]; 3]; 3];
                e[MIDFOOT_FOREFOOT][TRANSVERSE] = [-s * (0.05 * i.bending + 0.2 * i.torsion); 4];
                e[MIDFOOT_FOREFOOT][SAGITTAL] = [-0.2 * s * i.bending; 4];
                e
            })
            .collect())
    }
}

const ADDUCTION_2: &str = r#"{"constraints": [
  {"joint": "midfoot_forefoot", "phases": ["P3", "P2"], "direction": "increase_adduction", "by_at_least_deg": 2},
  {"joint": "midfoot_forefoot", "plane": "sagittal", "phases": ["P2", "P3"], "kind": "within"}
]}"#;

#[test]
fn convenience_form_maps_to_at_most_negative() {
    let t = Target::from_json(ADDUCTION_2).unwrap();
    let c = &t.constraints[0];
    assert_eq!(c.plane, "transverse");
    assert_eq!(c.kind, ConstraintKind::AtMost);
    assert_eq!(c.bounds_deg, [None, Some(-2.0)]);
    assert_eq!(c.phases, vec!["P2", "P3"]);
    // The explicit form is the same constraint.
    let explicit = Target::from_json(
        r#"{"constraints": [{"joint": "midfoot_forefoot", "plane": "transverse",
            "phases": ["P2","P3"], "kind": "at_most", "value_deg": -2}]}"#,
    )
    .unwrap();
    assert_eq!(&explicit.constraints[0], c);
    // Within without a value: +- half the TMT rays' range (built-in +-15 deg).
    let [lo, hi] = t.constraints[1].bounds_deg;
    assert!((lo.unwrap() + 15.0).abs() < 1e-9 && (hi.unwrap() - 15.0).abs() < 1e-9);
    // serde path (what the HTTP handler uses) validates the same way.
    let via_serde: Target = serde_json::from_str(ADDUCTION_2).unwrap();
    assert_eq!(via_serde, t);
    // Mean over the listed phases.
    let mut e = [[[0.0; 4]; 3]; 3];
    e[2][2] = [10.0, -1.0, -3.0, 10.0];
    assert_eq!(c.effect_deg(&e), -2.0);
    assert_eq!(c.margin_deg(-2.5), 0.5);
    assert_eq!(c.margin_deg(-1.0), -1.0);
}

#[test]
fn bad_targets_are_clear_errors() {
    let bad = [
        (r#"{"constraints": []}"#, "no constraints"),
        (
            r#"{"constraints": [{"joint": "knee", "plane": "sagittal", "phases": ["P1"], "kind": "at_least", "value_deg": 1}]}"#,
            "unknown joint",
        ),
        (
            r#"{"constraints": [{"joint": "midfoot_forefoot", "plane": "frontal", "phases": ["P1"], "kind": "at_least", "value_deg": 1}]}"#,
            "unknown plane",
        ),
        (
            r#"{"constraints": [{"joint": "midfoot_forefoot", "plane": "sagittal", "phases": ["P5"], "kind": "at_least", "value_deg": 1}]}"#,
            "unknown phase",
        ),
        (
            r#"{"constraints": [{"joint": "midfoot_forefoot", "plane": "sagittal", "phases": [], "kind": "at_least", "value_deg": 1}]}"#,
            "no phases",
        ),
        (
            r#"{"constraints": [{"joint": "midfoot_forefoot", "plane": "sagittal", "phases": ["P1","P1"], "kind": "at_least", "value_deg": 1}]}"#,
            "twice",
        ),
        (
            r#"{"constraints": [{"joint": "midfoot_forefoot", "plane": "sagittal", "phases": ["P1"], "kind": "at_least"}]}"#,
            "needs value_deg",
        ),
        (
            r#"{"constraints": [{"joint": "midfoot_forefoot", "plane": "sagittal", "phases": ["P1"], "kind": "within", "value_deg": [3, 1]}]}"#,
            "lo <= hi",
        ),
        (
            r#"{"constraints": [{"joint": "midfoot_forefoot", "plane": "sagittal", "phases": ["P1"], "kind": "at_most", "value_deg": [1, 3]}]}"#,
            "one number",
        ),
        (
            r#"{"constraints": [{"joint": "midfoot_forefoot", "plane": "sagittal", "phases": ["P1"], "kind": "sideways", "value_deg": 1}]}"#,
            "sideways",
        ),
        (
            r#"{"constraints": [{"joint": "midfoot_forefoot", "phases": ["P1"], "direction": "increase_adduction"}]}"#,
            "by_at_least_deg",
        ),
        (
            r#"{"constraints": [{"joint": "midfoot_forefoot", "plane": "sagittal", "phases": ["P1"], "direction": "increase_adduction", "by_at_least_deg": 2}]}"#,
            "not in plane",
        ),
        (
            r#"{"constraints": [{"joint": "midfoot_forefoot", "phases": ["P1"], "direction": "twist", "by_at_least_deg": 2}]}"#,
            "unknown direction",
        ),
        (
            r#"{"constraints": [{"joint": "midfoot_forefoot", "phases": ["P1"], "direction": "increase_adduction", "by_at_least_deg": -2}]}"#,
            ">= 0",
        ),
        (
            r#"{"constraints": [{"joint": "midfoot_forefoot", "plane": "sagittal", "phases": ["P1"], "kind": "at_least", "direction": "increase_plantarflexion", "value_deg": 1}]}"#,
            "not both",
        ),
        (
            r#"{"constraints": [{"joint": "midfoot_forefoot", "plane": "sagittal", "phases": ["P1"], "kind": "at_least", "value_deg": 1, "colour": 3}]}"#,
            "colour",
        ),
        (r#"[1, 2]"#, "expected"),
        (r#"{"constraints": "#, "EOF"),
    ];
    for (text, needle) in bad {
        match Target::from_json(text) {
            Err(RecommendError::Target(msg)) => {
                assert!(msg.contains(needle), "{text}: '{msg}' lacks '{needle}'")
            }
            other => panic!("{text}: expected a target error, got {other:?}"),
        }
        assert!(serde_json::from_str::<Target>(text).is_err());
    }
}

#[test]
fn refinement_finds_the_interior_max_margin_point() {
    // Margins: adduction 0.05 k_B + 0.2 k_T - 2, sagittal within +-15:
    // 15 - 0.2 k_B. At k_T = 6 they are equal at k_B = 63.2 (score 2.36),
    // between the grid's 60 (2.2) and 70 (1.0).
    let t = Target::from_json(ADDUCTION_2).unwrap();
    let patient = Linear { scales: vec![1.0] };
    let r = recommend_with(&patient, &t, &RecommendOptions::default()).unwrap();
    assert_eq!(r.verdict, Verdict::Achieved);
    assert!(
        (r.stiffness.torsion - 6.0).abs() < 1e-12,
        "{:?}",
        r.stiffness
    );
    assert!(
        (r.stiffness.bending - 63.2).abs() < 0.5,
        "{:?}",
        r.stiffness
    );
    assert!(
        r.score_deg > 2.2 && r.score_deg <= 2.36 + 1e-12,
        "{}",
        r.score_deg
    );
    assert!(r.every_trial_meets);
    assert!(r.search.iter().filter(|p| p.stage == "refinement").count() > 0);
    assert_eq!(r.search.iter().filter(|p| p.stage == "grid").count(), 54);
    // Reported effect is the model's at that stiffness.
    let e = patient.effects(r.stiffness).unwrap();
    assert_eq!(r.constraints[0].effect_deg.mean, e[0][2][2][1]);
    let json = serde_json::to_value(&r).unwrap();
    assert_eq!(json["verdict"], "achieved");
    assert!(json["effect"]["midfoot_forefoot"]["transverse"]["P2"]["sd"].is_number());
}

#[test]
fn spread_over_trials_and_every_trial_criterion() {
    // Two trials, scales 0.8 and 1.2: at (90, 6) the adduction P2-P3 is
    // -5.7 s, mean -5.7, SD 5.7 * 0.4 / sqrt(2).
    let t = Target::from_json(
        r#"{"constraints": [{"joint": "midfoot_forefoot", "phases": ["P2", "P3"],
            "direction": "increase_adduction", "by_at_least_deg": 5}]}"#,
    )
    .unwrap();
    let patient = Linear {
        scales: vec![0.8, 1.2],
    };
    let r = recommend_with(&patient, &t, &RecommendOptions::default()).unwrap();
    assert_eq!((r.stiffness.bending, r.stiffness.torsion), (90.0, 6.0));
    let s = &r.constraints[0].effect_deg;
    assert!((s.mean + 5.7).abs() < 1e-12);
    assert!((s.sd - 5.7 * 0.4 / 2f64.sqrt()).abs() < 1e-12);
    assert!((s.min + 5.7 * 1.2).abs() < 1e-12 && (s.max + 5.7 * 0.8).abs() < 1e-12);
    // Mean meets (-5.7 <= -5) but the softer trial (-4.56) does not.
    assert_eq!(r.verdict, Verdict::Achieved);
    assert!(r.constraints[0].met && !r.constraints[0].met_by_every_trial);
    assert!(!r.every_trial_meets);
    let strict = RecommendOptions {
        require_every_trial: true,
        ..RecommendOptions::default()
    };
    let r = recommend_with(&patient, &t, &strict).unwrap();
    assert_eq!(r.verdict, Verdict::NoStiffnessAchieves);
    assert!((r.score_deg - (5.7 * 0.8 - 5.0)).abs() < 1e-12);
}

#[test]
fn impossible_target_gives_the_closest_stiffness_and_shortfall() {
    let t = Target::from_json(
        r#"{"constraints": [{"joint": "midfoot_forefoot", "plane": "transverse",
            "phases": ["P2", "P3"], "kind": "at_most", "value_deg": -50}]}"#,
    )
    .unwrap();
    let r = recommend_with(
        &Linear { scales: vec![1.0] },
        &t,
        &RecommendOptions::default(),
    )
    .unwrap();
    assert_eq!(r.verdict, Verdict::NoStiffnessAchieves);
    assert_eq!((r.stiffness.bending, r.stiffness.torsion), (90.0, 6.0));
    assert!((r.constraints[0].shortfall_deg - (50.0 - 5.7)).abs() < 1e-12);
    assert!(r.message.contains("no stiffness in range achieves this"));
    let json = serde_json::to_value(&r).unwrap();
    assert_eq!(json["verdict"], "no_stiffness_achieves");
}

#[test]
fn bad_options_and_no_trials() {
    let t = Target::from_json(ADDUCTION_2).unwrap();
    let none = Linear { scales: vec![] };
    assert_eq!(
        recommend_with(&none, &t, &RecommendOptions::default()),
        Err(RecommendError::NoTrials)
    );
    let one = Linear { scales: vec![1.0] };
    let outside = RecommendOptions {
        grid: vec![Insole {
            bending: 200.0,
            torsion: 1.0,
        }],
        ..RecommendOptions::default()
    };
    assert!(matches!(
        recommend_with(&one, &t, &outside),
        Err(RecommendError::Options(_))
    ));
    let bad_box = RecommendOptions {
        bending_range: [90.0, 10.0],
        ..RecommendOptions::default()
    };
    assert!(matches!(
        recommend_with(&one, &t, &bad_box),
        Err(RecommendError::Options(_))
    ));
    let bad_step = RecommendOptions {
        min_step: [0.0, f64::NAN],
        ..RecommendOptions::default()
    };
    assert!(matches!(
        recommend_with(&one, &t, &bad_step),
        Err(RecommendError::Options(_))
    ));
    assert!(podokin::recommend::recommend(&[], &t, &RecommendOptions::default()).is_err());
}

/// [`Linear`] whose simulation fails at k_B = 60 (as the integrator can).
struct FailsAt60(Linear);

impl EffectModel for FailsAt60 {
    fn trial_count(&self) -> usize {
        self.0.trial_count()
    }
    fn effects(&self, i: Insole) -> Result<Vec<PhaseEffects>, RecommendError> {
        if i.bending == 60.0 {
            Err(RecommendError::Options("step failed".into()))
        } else {
            self.0.effects(i)
        }
    }
}

#[test]
fn failed_simulations_are_recorded_and_skipped() {
    let t = Target::from_json(ADDUCTION_2).unwrap();
    let m = FailsAt60(Linear { scales: vec![1.0] });
    let r = recommend_with(&m, &t, &RecommendOptions::default()).unwrap();
    let failed: Vec<_> = r.search.iter().filter(|p| p.error.is_some()).collect();
    assert_eq!(failed.len(), 6, "the six k_B = 60 grid points");
    assert!(failed.iter().all(|p| p.score_deg.is_none()));
    // Refinement from the best surviving grid point (50, 6; score 1.7)
    // climbs towards the optimum (63.2, 6) but cannot pass the failing k_B = 60.
    assert_eq!(r.verdict, Verdict::Achieved);
    assert!(r.score_deg > 1.7 + 0.2, "{}", r.score_deg);
    assert!(
        r.stiffness.bending < 60.0 && r.stiffness.bending > 55.0,
        "{:?}",
        r.stiffness
    );
    // Everything failing is an error, not an answer.
    struct Never;
    impl EffectModel for Never {
        fn trial_count(&self) -> usize {
            1
        }
        fn effects(&self, _: Insole) -> Result<Vec<PhaseEffects>, RecommendError> {
            Err(RecommendError::Options("step failed".into()))
        }
    }
    assert!(recommend_with(&Never, &t, &RecommendOptions::default()).is_err());
}

#[test]
fn target_and_request_round_trip() {
    let t = Target::from_json(ADDUCTION_2).unwrap();
    let text = serde_json::to_string(&t).unwrap();
    assert_eq!(Target::from_json(&text).unwrap(), t);
    let req: podokin::recommend::RecommendationRequest = serde_json::from_str(&format!(
        r#"{{"target": {ADDUCTION_2}, "options": {{"max_refinement_points": 4}}}}"#
    ))
    .unwrap();
    assert_eq!(req.target, t);
    assert_eq!(req.options.max_refinement_points, 4);
    assert_eq!(req.options.grid.len(), 54);
    let too_much = RecommendOptions {
        max_refinement_points: 100_000,
        ..RecommendOptions::default()
    };
    assert!(matches!(
        recommend_with(&Linear { scales: vec![1.0] }, &t, &too_much),
        Err(RecommendError::Options(_))
    ));
}

#[test]
fn progress_is_reported_and_cancel_stops_the_search() {
    use podokin::recommend::recommend_with_progress_on;
    use std::sync::Mutex;
    let patient = Linear { scales: vec![1.0, 1.2] };
    let t = Target::from_json(ADDUCTION_2).unwrap();
    let opts = RecommendOptions::default();
    let total_expected = 1 + opts.grid.len() + opts.max_refinement_points;
    // Every point reported, in order of completion, against the stated bound.
    let seen = Mutex::new(Vec::new());
    let report = |done: usize, total: usize| {
        seen.lock().unwrap().push((done, total));
        true
    };
    let plain = recommend_with(&patient, &t, &opts).unwrap();
    let r = recommend_with_progress_on(&patient, 1, &t, &opts, &report).unwrap();
    assert_eq!(r, plain, "progress does not change the answer");
    let seen = seen.into_inner().unwrap();
    assert!(seen.iter().all(|&(_, total)| total == total_expected));
    assert_eq!(seen.last(), Some(&(total_expected, total_expected)), "ends at 1");
    // One report before each simulated point (threads 1: in order), from 1 (barefoot done).
    let before: Vec<usize> = seen[..seen.len() - 1].iter().map(|s| s.0).collect();
    assert_eq!(before, (1..1 + r.search.len()).collect::<Vec<_>>());
    // Cancelled after 10 points: the search stops with Cancelled, not a partial answer.
    let stop = |done: usize, _: usize| done < 10;
    assert_eq!(
        recommend_with_progress_on(&patient, 1, &t, &opts, &stop),
        Err(RecommendError::Cancelled)
    );
    // Cancelled in the refinement (after the 54 grid points) too.
    let stop = |done: usize, _: usize| done < 1 + opts.grid.len() + 2;
    assert_eq!(
        recommend_with_progress_on(&patient, 1, &t, &opts, &stop),
        Err(RecommendError::Cancelled)
    );
}
