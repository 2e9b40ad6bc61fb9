//! Joint moments on a synthetic walking trial (crate::synth, seed 7, right
//! normal foot): the true q of `truth.mot`, the GRF of `grf.mot` (the
//! sole's vertical force plus the generator's published walking shear,
//! crate::synth::gait step 5), the pressure of `pressure.apd`, through
//! `podokin moments` (`podokin::cli::moments::run_moments_cli`).
//!
//! Published reference (docs/method.md 7): peak internal ankle plantarflexion
//! moment in walking about 1.2-1.7 N m/kg (Winter DA 1991, *The
//! Biomechanics and Motor Control of Human Gait: Normal, Elderly and
//! Pathological*, 2nd ed., Waterloo Biomechanics: ensemble ankle moment of
//! natural cadence peaking ~1.3-1.6 N m/kg in push-off; Kadaba MP et al.
//! 1989, *J Orthop Res* 7:849-860, ~1.3-1.5 N m/kg).

use std::path::PathBuf;

#[cfg(feature = "service")]
use podokin::cli::moments::run_moments_cli;
use podokin::moments::{coordinates_from_mot, joint_moments, MomentOptions, PressureInput};
use podokin::recording::Side;
use podokin::synth::{FootType, SynthOptions};
use podokin::trial_folder::write_trial;

fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("podokin_moments_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[cfg(feature = "service")]
fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap()
}

#[test]
#[cfg(feature = "service")]
fn synthetic_walking_trial_moments() {
    let dir = tmp_dir("seed7");
    let opts = SynthOptions::from_seed(7, Some(Side::R), Some(FootType::Normal));
    let trial = write_trial(&dir, &opts).unwrap();
    let mass = trial.truth.options.subject.body_mass_kg;
    let out = dir.join("moments.json");
    let summary = run_moments_cli(&dir, mass, &out).unwrap();
    println!("{summary}");
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    let st = &v["stance"];
    let (a, b) = (
        st["start_frame"].as_u64().unwrap() as usize,
        st["end_frame"].as_u64().unwrap() as usize,
    );
    // The GRF stance is the generator's stance within two marker frames.
    assert!((f(&st["start_s"]) - trial.truth.stance_start_s).abs() <= 2.0 / opts.marker_rate_hz);
    assert!((f(&st["end_s"]) - trial.truth.stance_end_s).abs() <= 2.0 / opts.marker_rate_hz);

    let ankle = &v["moments_nm_per_kg"]["ankle_plantarflexion"];
    let (k_peak, peak) = (a..=b)
        .map(|k| (k, f(&ankle[k])))
        .fold((a, f64::MIN), |x, y| if y.1 > x.1 { y } else { x });
    let share = (k_peak - a) as f64 / (b - a) as f64;
    println!(
        "peak ankle plantarflexion moment {peak:.3} N m/kg at {:.0} % stance",
        100.0 * share
    );
    for (k, e) in v["stance_extremes_nm_per_kg"].as_object().unwrap() {
        println!("{k}: {e}");
    }
    println!(
        "phase means ankle {}",
        v["phase_means_nm_per_kg"]["ankle_plantarflexion"]
    );
    println!(
        "shank peak generalised forces {}",
        v["shank_peak_magnitude"]
    );
    // Push-off: the peak lies in late stance (P3-P4), the heel unloaded.
    assert!(share > 0.5, "{share}");
    assert!(f(&v["region_share"]["calcaneus"][k_peak]) < 0.05);
    // Early stance (heel rocker): a small dorsiflexor moment.
    assert!(f(&v["stance_extremes_nm_per_kg"]["ankle_plantarflexion"][0]) < 0.0);
    // This one trial: 1.197 N m/kg, the lowest of the ten trials of the
    // cohort test below (1.20-1.32, mean 1.25), which checks the published
    // range. Before the generator's GRF had shear it gave 1.11: the
    // propulsive shear of push-off (~0.2 BW) acts ~7 cm below the ankle axis
    // (test `the_push_off_shear_carries_part_of_the_peak`). What keeps the
    // values at the low end of the range is the lever arm: the unscaled
    // built-in foot is short (ankle axis to MTP axis 0.115 m along x).
    assert!((1.1..=1.7).contains(&peak), "{peak}");
    // docs/method.md 7: the midfoot joints' moments are a fraction of the ankle's.
    for key in ["midtarsal_ap", "midtarsal_oblique", "tmt_ray1", "tmt_ray5"] {
        let e = &v["stance_extremes_nm_per_kg"][key];
        let big = f(&e[0]).abs().max(f(&e[1]).abs());
        assert!(big < 0.6 * peak, "{key}: {big}");
    }
    // The loaded frames' shares sum to one.
    for k in a..=b {
        let s: f64 = ["calcaneus", "midfoot", "forefoot", "toes"]
            .iter()
            .map(|r| f(&v["region_share"][r][k]))
            .sum();
        assert!((s - 1.0).abs() < 1e-9, "frame {k}: {s}");
    }
    assert!(
        v["warnings"].as_array().unwrap().is_empty(),
        "{}",
        v["warnings"]
    );
    assert_eq!(v["positive_means"]["ankle_plantarflexion"], "plantarflexor");
    assert_eq!(
        v["stance_curves_nm_per_kg"]["tmt_ray1"]
            .as_array()
            .unwrap()
            .len(),
        101
    );
    assert_eq!(
        v["phase_means_nm_per_kg"]["ankle_plantarflexion"]
            .as_object()
            .unwrap()
            .len(),
        4
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
#[cfg(feature = "service")]
fn cohort_mean_peak_ankle_moment_is_in_the_published_range() {
    // The published 1.2-1.7 N m/kg (module docs) are group means of healthy
    // adults, so the comparison is a group mean too: ten synthetic trials
    // (seeds 1-10, one per subject, right normal feet, every generator
    // default). Each trial's peak is printed; the mean must lie in the
    // published range, and no trial may be far outside it (a trial-level
    // sanity bound of ours: 1.0-1.9).
    let mut peaks = Vec::new();
    for seed in 1..=10u64 {
        let dir = tmp_dir(&format!("cohort{seed}"));
        let opts = SynthOptions::from_seed(seed, Some(Side::R), Some(FootType::Normal));
        let trial = write_trial(&dir, &opts).unwrap();
        let out = dir.join("m.json");
        run_moments_cli(&dir, trial.truth.options.subject.body_mass_kg, &out).unwrap();
        let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
        let peak = f(&v["stance_extremes_nm_per_kg"]["ankle_plantarflexion"][1]);
        println!("seed {seed}: peak ankle plantarflexion moment {peak:.3} N m/kg");
        assert!((1.0..=1.9).contains(&peak), "seed {seed}: {peak}");
        peaks.push(peak);
        let _ = std::fs::remove_dir_all(&dir);
    }
    let mean = peaks.iter().sum::<f64>() / peaks.len() as f64;
    println!("mean over {} trials: {mean:.3} N m/kg", peaks.len());
    assert!((1.2..=1.7).contains(&mean), "{mean}");
}

#[test]
fn the_push_off_shear_carries_part_of_the_peak() {
    // The same trial with the shear of grf.mot removed (vertical force and
    // COP kept): the propulsive shear acts below the ankle axis and adds to
    // the plantarflexor moment, so without it the peak is lower, by about
    // F_x h / m = 0.2 BW * ~0.07 m / m ~ 0.1 N m/kg.
    let dir = tmp_dir("noshear");
    let opts = SynthOptions::from_seed(7, Some(Side::R), Some(FootType::Normal));
    let trial = write_trial(&dir, &opts).unwrap();
    let mass = trial.truth.options.subject.body_mass_kg;
    let read = |n: &str| std::fs::read(dir.join(n)).unwrap();
    let rec = podokin::formats::read_pressure(&read("pressure.apd"), None)
        .unwrap()
        .recording;
    let analysis =
        podokin::pressure::analyse(&rec, &podokin::pressure::AnalysisOptions::for_side(Side::R))
            .unwrap();
    let grf = podokin::formats::read_forces(&read("grf.mot"), None)
        .unwrap()
        .forces;
    let bw = trial.truth.body_weight_n;
    let fx: Vec<f64> = grf.plates[0].force_n.iter().map(|f| f[0]).collect();
    let fz: Vec<f64> = grf.plates[0].force_n.iter().map(|f| f[2]).collect();
    // grf.mot carries the shear: braking then propulsion, medial (-z on a right foot).
    let (min_x, max_x) = fx.iter().fold((0.0f64, 0.0f64), |(a, b), v| (a.min(*v), b.max(*v)));
    assert!(min_x < -0.15 * bw && max_x > 0.15 * bw, "{min_x} {max_x}");
    assert!(fz.iter().cloned().fold(0.0, f64::min) < -0.04 * bw);
    let mut flat = grf.clone();
    for f in flat.plates[0].force_n.iter_mut() {
        f[0] = 0.0;
        f[2] = 0.0;
    }
    let model = podokin::model::builtin();
    let table = podokin::formats::read_mot(&read("truth.mot")).unwrap();
    let q = coordinates_from_mot(&model, &table).unwrap();
    let p = PressureInput {
        recording: &rec,
        masks: &analysis.masks,
        plate_pose: Default::default(),
        pressure_start_s: 0.0,
    };
    let peak = |g: &podokin::recording::ForceRecording| {
        joint_moments(&model, &q, &table.times_s, g, &p, mass, &MomentOptions::default())
            .unwrap()
            .stance_extremes_nm_per_kg["ankle_plantarflexion"][1]
    };
    let (with, without) = (peak(&grf), peak(&flat));
    println!("peak ankle plantarflexion moment: with shear {with:.3}, without {without:.3} N m/kg");
    assert!((0.05..0.25).contains(&(with - without)), "{with} vs {without}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
#[cfg(feature = "service")]
fn cli_reports_missing_files() {
    let dir = tmp_dir("empty");
    std::fs::create_dir_all(&dir).unwrap();
    let err = run_moments_cli(&dir, 70.0, &dir.join("m.json")).unwrap_err();
    assert!(err.contains("pressure.apd"), "the error names the missing file: {err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
#[cfg(feature = "service")]
fn a_left_foot_reports_the_moments_of_its_mirrored_right_foot() {
    // The left trial is the mirror image (lab z -> -z) of the right one
    // (synth module docs); moments are anatomical (mirrored model), so
    // every key agrees up to the pressure noise, drawn afresh (seed 7:
    // within 0.2 % on the ankle, 0.4 % on the subtalar).
    let mut peaks = Vec::new();
    for side in [Side::R, Side::L] {
        let dir = tmp_dir(&format!("mirror_{side:?}"));
        let mut opts = SynthOptions::from_seed(7, Some(Side::R), Some(FootType::Normal));
        opts.subject.side = side;
        let trial = write_trial(&dir, &opts).unwrap();
        let out = dir.join("m.json");
        run_moments_cli(&dir, trial.truth.options.subject.body_mass_kg, &out).unwrap();
        let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
        peaks.push(v["stance_extremes_nm_per_kg"].clone());
        let _ = std::fs::remove_dir_all(&dir);
    }
    for (key, r) in peaks[0].as_object().unwrap() {
        let l = &peaks[1][key];
        println!("{key}: R {r} L {l}");
        for i in 0..2 {
            let (a, b) = (f(&r[i]), f(&l[i]));
            assert!(
                (a - b).abs() < 0.005 + 0.01 * a.abs(),
                "{key}[{i}]: R {a} vs L {b}"
            );
        }
    }
}
