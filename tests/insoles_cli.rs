//! `run_predict_cli` end to end on the synthetic stance: the input file
//! round-trips, sweep.json has the schema of issue 6 (insoles with bending,
//! torsion and differences JOINT -> PLANE -> P1..P4, finite degrees) and
//! the mechanism of issue 17 (`forefoot_to_calcaneus_deflection_deg`,
//! `bushing_moment_nm`: bending / torsion -> P1..P4, finite).
//! Optimised builds only (scripts/test-all.sh runs it with `--release`): a
//! stance simulation takes seconds optimised, minutes in debug. (A stance
//! squeezed into 0.12 s, which debug builds could afford, moves the sole
//! faster than walking does and failed to integrate at 0.09 s.)
#![cfg(feature = "service")]

use podokin::cli::predict::run_predict_cli;
use podokin::insoles::{synthetic_trial, ControllerMode, SyntheticTrialOptions};
use podokin::recording::PressureGrid;

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "needs an optimised build: cargo test --release --test insoles_cli"
)]
fn predict_cli_writes_the_sweep_schema() {
    let model = podokin::model::builtin();
    let opts = SyntheticTrialOptions::default();
    let trial = synthetic_trial(&model, &opts).unwrap();
    let grid = PressureGrid {
        rows: 64,
        cols: 64,
        row_pitch_m: 7.62e-3,
        col_pitch_m: 5.08e-3,
        first_cell: (0, 0),
        active: vec![true; 64 * 64],
    };
    let dir = std::env::temp_dir().join(format!("podokin-predict-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(
        dir.join("predict_input.json"),
        serde_json::to_string(&trial.to_input(grid)).unwrap(),
    )
    .unwrap();
    let out = dir.join("sweep.json");
    let res = run_predict_cli(&dir, "90:6", ControllerMode::Passive, &out).unwrap();
    assert_eq!(res.insoles.len(), 1);
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let ins = &v["insoles"][0];
    assert_eq!(ins["bending"], 90.0);
    assert_eq!(ins["torsion"], 6.0);
    for j in ["tibia_calcaneus", "calcaneus_midfoot", "midfoot_forefoot"] {
        for p in ["sagittal", "coronal", "transverse"] {
            for ph in ["P1", "P2", "P3", "P4"] {
                let x = ins["differences"][j][p][ph].as_f64().unwrap();
                assert!(x.is_finite(), "{j} {p} {ph}");
            }
            println!("{j} {p}: {}", ins["differences"][j][p]);
        }
    }
    // The mechanism beside the differences: per phase, bending and torsion
    // of the barefoot deflection (deg) and of the bushing's moment (N m).
    let mut largest: f64 = 0.0;
    for field in ["forefoot_to_calcaneus_deflection_deg", "bushing_moment_nm"] {
        for c in ["bending", "torsion"] {
            for ph in ["P1", "P2", "P3", "P4"] {
                let x = ins[field][c][ph].as_f64().unwrap_or(f64::NAN);
                assert!(x.is_finite(), "{field} {c} {ph}: {}", ins[field]);
                if field == "bushing_moment_nm" {
                    largest = largest.max(x.abs());
                }
            }
        }
        println!("{field}: {}", ins[field]);
    }
    assert!(
        largest > 0.01,
        "a 90:6 insole puts no moment on the forefoot: {}",
        ins["bushing_moment_nm"]
    );
    // The file is the result (to the last bit or so: serde_json's default
    // float parser is not exactly round-trip, `float_roundtrip` is off).
    let computed = res.insoles[0].bushing_moment_nm;
    for (c, phases) in [("bending", computed.bending), ("torsion", computed.torsion)] {
        for (ph, want) in ["P1", "P2", "P3", "P4"].iter().zip(phases.as_array()) {
            let got = ins["bushing_moment_nm"][c][ph].as_f64().unwrap();
            assert!((got - want).abs() <= 1e-14 * want.abs().max(1.0), "the file is the result: {c} {ph} {got} vs {want}");
        }
    }
    // A bad spec is an error, not a panic.
    assert!(run_predict_cli(&dir, "oops", ControllerMode::Passive, &out).is_err());
    assert!(run_predict_cli(&dir.join("missing"), "10:1", ControllerMode::Passive, &out).is_err());
    let _ = std::fs::remove_dir_all(&dir);
}
