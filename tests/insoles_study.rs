//! `podokin study insoles` on a small cohort (issue 17 item 3): generated
//! subjects with their static trials, estimated (PiGe, calibrated) and
//! simulated with two insoles; study.json / study.csv / study.html written;
//! a second run resumes every trial from its sweep.json and gives the same
//! table; one cell's mixed model equals statsmodels MixedLM's on the same
//! observations (tests/python/lmm_reference.py).
#![cfg(feature = "service")]

#[path = "support/python.rs"]
mod python;

use podokin::cli::study::{run_study, StudyInsolesArgs};
use podokin::insoles::study::{cell_csv, study_observations, StudyTrial};
use podokin::insoles::SweepResult;

fn args(out: &std::path::Path) -> StudyInsolesArgs {
    StudyInsolesArgs {
        subjects: 3,
        trials: 2,
        seed: 7,
        insoles: "30:2,90:6".into(),
        controller: "passive".into(),
        threads: Some(2),
        out: out.to_path_buf(),
    }
}

/// The study's trials read back from the run's files.
fn trials_of(out: &std::path::Path) -> Vec<StudyTrial> {
    let mut v = Vec::new();
    for s in 0..3 {
        for t in 0..2 {
            let dir = out.join(format!("subjects/subject_{s:02}/trial_{t:03}"));
            let sweep: SweepResult = serde_json::from_slice(&std::fs::read(dir.join("sweep.json")).unwrap()).unwrap();
            let meta = podokin::upload_metadata::parse_metadata(&std::fs::read(dir.join("metadata.json")).unwrap()).unwrap();
            v.push(StudyTrial { subject: format!("subject_{s:02}"), side: meta.side, trial: format!("{s}/{t}"), sweep });
        }
    }
    v
}

#[test]
#[cfg_attr(debug_assertions, ignore = "6 estimates and 18 stance simulations: cargo test --release --test insoles_study")]
fn a_small_study_runs_resumes_and_matches_statsmodels() {
    let out = std::env::temp_dir().join(format!("podokin-study-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    std::fs::create_dir_all(&out).unwrap();
    let first = run_study(&args(&out), &mut |l| println!("{l}")).unwrap();
    let s = &first.study;
    assert_eq!((s.n_subjects, s.n_trials, s.insoles.len()), (3, 6, 2));
    assert!(first.trials.iter().all(|t| t.calibrated && !t.resumed), "{:?}", first.trials);
    assert!(s.failed_cells.is_empty(), "{:?}", s.failed_cells);
    assert_eq!(s.rows.len(), 2 * 3 * 3 * 3, "insoles x joints x planes x P1-P3");
    for r in &s.rows {
        assert!(r.ci_low <= r.estimate && r.estimate <= r.ci_high, "{r:?}");
        assert!((0.0..=1.0).contains(&r.p_corrected) && r.p_corrected >= r.p);
    }
    // The mechanism per insole x phase; the barefoot deflection is the same for both insoles.
    assert_eq!(s.mechanism.len(), 2 * 3);
    for (a, b) in s.mechanism[..3].iter().zip(&s.mechanism[3..]) {
        assert_eq!((a.deflection_bending_deg, a.deflection_torsion_deg), (b.deflection_bending_deg, b.deflection_torsion_deg));
    }
    assert!(s.mechanism.iter().all(|m| m.moment_bending_nm[0].is_finite() && m.moment_torsion_nm[0].is_finite()));
    assert!(s.mechanism.iter().any(|m| m.moment_bending_nm[0].abs() > 1e-3), "{:?}", s.mechanism);
    for f in ["study.json", "study.csv", "study.html", "mechanism.csv"] {
        assert!(out.join(f).exists(), "{f}");
    }
    let csv = std::fs::read_to_string(out.join("study.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + s.rows.len());
    assert!(csv.starts_with("bending,torsion,joint,plane,phase,estimate,ci_low,ci_high"));

    // Resumed: nothing simulated again, the same table.
    let second = run_study(&args(&out), &mut |_| {}).unwrap();
    assert!(second.trials.iter().all(|t| t.resumed));
    assert_eq!(second.study.rows, first.study.rows);
    assert_eq!(second.study.mechanism, first.study.mechanism);

    // One cell against statsmodels.
    let Some(py) = python::reference_python("the study's mixed model against statsmodels") else { return };
    let obs = study_observations(&trials_of(&out)).unwrap();
    let (joint, plane, phase) = ("midfoot_forefoot", "sagittal", "P2");
    let path = out.join("cell.csv");
    std::fs::write(&path, cell_csv(&obs, joint, plane, phase)).unwrap();
    let formula = if s.sides.len() > 1 {
        "y ~ 1 + C(Condition, Treatment('barefoot')) + Side + (1 | Subject)"
    } else {
        "y ~ 1 + C(Condition, Treatment('barefoot')) + (1 | Subject)"
    };
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/python/lmm_reference.py");
    let o = std::process::Command::new(&py).args([script, "fit"]).arg(&path).args([formula, "reml"]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let reference: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let terms: Vec<&str> = reference["terms"].as_array().unwrap().iter().map(|t| t.as_str().unwrap()).collect();
    for label in ["B30_T2", "B90_T6"] {
        let k = terms.iter().position(|t| t.ends_with(&format!("[T.{label}]"))).unwrap_or_else(|| panic!("{terms:?}"));
        let est = reference["fe_params"][k].as_f64().unwrap();
        let se = reference["se_fitlme"][k].as_f64().unwrap();
        let (b, t) = if label == "B30_T2" { (30.0, 2.0) } else { (90.0, 6.0) };
        let row = s.rows.iter().find(|r| r.bending == b && r.torsion == t && r.joint == joint && r.plane == plane && r.phase == phase).unwrap();
        // The estimate is a difference of means in this balanced design
        // (statsmodels' optimiser tolerance does not enter it); the SE
        // depends on the fitted variances, which statsmodels finds to
        // ~1e-6 relative with gtol 1e-12 (tests/stats_lmm.rs).
        assert!((row.estimate - est).abs() <= 1e-8 + 1e-8 * est.abs(), "{label}: {} vs statsmodels {est}", row.estimate);
        assert!((row.se - se).abs() <= 1e-4 * se.abs() + 1e-10, "{label}: se {} vs statsmodels {se}", row.se);
    }
    let _ = std::fs::remove_dir_all(&out);
}
