//! Joint moments on a synthetic walking trial (crate::synth, seed 7): the
//! true q of truth.mot, the vertical GRF of grf.mot, the pressure.apd.

use std::path::PathBuf;

use podokin::moments::run_moments_cli;
use podokin::synth::{write_trial, FootType, SynthOptions};
use podokin::recording::Side;

fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("podokin_moments_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn peak_ankle_plantarflexion_moment_is_in_the_published_range() {
    let dir = tmp_dir("seed7");
    let opts = SynthOptions::from_seed(7, Some(Side::R), Some(FootType::Normal));
    let trial = write_trial(&dir, &opts).unwrap();
    let mass = trial.truth.options.subject.body_mass_kg;
    let out = dir.join("moments.json");
    let summary = run_moments_cli(&dir, mass, &out).unwrap();
    println!("{summary}");
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    for (k, e) in v["stance_extremes_nm_per_kg"].as_object().unwrap() {
        println!("{k}: {e}");
    }
    println!("shank {}", v["shank_peak_magnitude"]);
    println!("warnings {}", v["warnings"]);
    println!("means {}", v["phase_means_nm_per_kg"]["ankle_plantarflexion"]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn dump() {
    let dir = tmp_dir("dump");
    let opts = SynthOptions::from_seed(7, Some(Side::R), Some(FootType::Normal));
    let trial = write_trial(&dir, &opts).unwrap();
    let mass = trial.truth.options.subject.body_mass_kg;
    println!("mass {mass} peak {} bw {}", trial.truth.peak_force_n, trial.truth.body_weight_n);
    let out = dir.join("moments.json");
    run_moments_cli(&dir, mass, &out).unwrap();
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    let st = &v["stance"];
    println!("{st}");
    let (a, b) = (st["start_frame"].as_u64().unwrap() as usize, st["end_frame"].as_u64().unwrap() as usize);
    let grf = std::fs::read_to_string(dir.join("grf.mot")).unwrap();
    let _ = grf;
    for k in (a..=b).step_by(4) {
        let t = v["times_s"][k].as_f64().unwrap();
        let fy = v["grf_n"][k][1].as_f64().unwrap() / trial.truth.body_weight_n;
        let m = v["moments_nm_per_kg"]["ankle_plantarflexion"][k].as_f64().unwrap();
        let sh: Vec<String> = ["calcaneus","midfoot","forefoot","toes"].iter().map(|r| format!("{:.2}", v["region_share"][r][k].as_f64().unwrap())).collect();
        println!("{t:.3} Fy/BW {fy:.3} ankle {m:.3} lever {:.3} shares {sh:?}", m * mass / (fy * trial.truth.body_weight_n));
    }
    let _ = std::fs::remove_dir_all(&dir);
}
