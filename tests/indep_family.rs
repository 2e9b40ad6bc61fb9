//! The independent trial family's CI test (issue 16 item 2): subjects
//! 201-203 of `tests/python/indep/generate.py` (the CI seeds; 1-6 were used
//! for choosing, 101-110 are the docs' held-out tables, docs/accuracy.md),
//! three walking trials each plus their static trial, written at test time
//! by OpenSim 4.6 posing the exported model with the generator's own soles,
//! tissue laws and walking patterns (no podokin code), then read back
//! through `podokin bench family`'s report: MO, AMP and PiGe, calibrated
//! and not, with OpenSim IK on all 16 markers.
//!
//! What it asserts is what holds (measured at 4fcdd4d, printed by the
//! test): every static trial calibrates; every estimate covers all loaded
//! frames (>= 97 % asked); podokin's MO equals OpenSim IK on the same
//! markers (pooled RMS within 0.3 deg); PiGe calibrated stays within
//! 12 deg pooled RMS per foot coordinate (measured 4.1-10.2 at 4fcdd4d,
//! 3.0-8.9 with the per-trial pad scale of 2026-12-24). The issue's
//! accuracy goal (PiGe calibrated within 1.5x OpenSim IK's RMS, mean <= 3,
//! peak <= 5, withinstd >= 75) does NOT hold on this family yet; the test
//! prints the table so that CI logs keep the figures.
#![cfg(feature = "service")]

#[path = "support/python.rs"]
mod python;

use podokin::cli::family::{family_markdown, family_report, FamilyArgs};

#[test]
#[cfg_attr(debug_assertions, ignore = "3 subjects x 3 walks, 6 methods: cargo test --release --test indep_family")]
fn independent_family_ci_subjects() {
    let Some(py) = python::reference_python("the independent trial family") else { return };
    let dir = std::env::temp_dir().join(format!("podokin-indep-ci-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let osim = dir.join("foot.osim");
    std::fs::write(&osim, podokin::model::export_osim(&podokin::model::builtin_for_side(podokin::recording::Side::R))).unwrap();
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/python/indep/generate.py");
    let out = std::process::Command::new(&py)
        .args([script, "--model"])
        .arg(&osim)
        .arg("--out")
        .arg(dir.join("family"))
        .args(["--subjects", "201,202,203", "--trials", "3"])
        .output()
        .expect("run generate.py");
    assert!(out.status.success(), "generate.py failed: {}", String::from_utf8_lossy(&out.stderr));
    let args = FamilyArgs { sets: "pige,amp,mo".into(), ..FamilyArgs::defaults_for(&dir.join("family")) };
    let r = family_report(&args, &mut |_| {}).unwrap();
    println!("{}", family_markdown(&r));
    assert_eq!(r.subjects.len(), 3);
    assert!(r.failures.is_empty(), "{:?}", r.failures);
    for (m, c) in &r.min_coverage {
        assert!(*c >= 0.97, "{m} covers {:.1} % of the loaded frames", c * 100.0);
    }
    let row = |m: &str| r.rows.iter().find(|x| x.method == m).unwrap_or_else(|| panic!("no row {m}"));
    let (ik, mo, pige_cal) = (row("opensim_ik_all"), row("mo"), row("pige+cal"));
    assert_eq!(pige_cal.trials, 9);
    for (name, ik_rms) in &ik.pooled_rms_deg {
        let mo_rms = mo.pooled_rms_deg[name];
        assert!((mo_rms - ik_rms).abs() <= 0.3, "{name}: MO {mo_rms:.2} vs OpenSim IK {ik_rms:.2} deg");
        let p = pige_cal.pooled_rms_deg[name];
        assert!(p <= 12.0, "{name}: PiGe calibrated {p:.1} deg pooled RMS");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
