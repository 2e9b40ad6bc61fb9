//! Synthetic trials (issue 4): reproducibility, every file accepted by the
//! readers and the upload/ingest checks, markers = forward kinematics of the
//! truth within the noise, plausible force, artefact and jitter sizes,
//! flat vs normal arch index, left = mirror of right.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use podokin::formats::{read_forces, read_markers, read_mot, read_pressure};
use podokin::model::{self, KinematicsWorkspace};
use podokin::pressure::{analyse, AnalysisOptions, FootType as ArchType};
use podokin::recording::Side;
use podokin::synth::{generate, FootType, SynthError, SynthOptions, FILES};
use podokin::trial_folder::{run_cli, write_trial};

fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("podokin-synth-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// One right, normal-foot trial written once and shared by the file tests.
fn shared_trial() -> &'static (PathBuf, serde_json::Value) {
    static T: OnceLock<(PathBuf, serde_json::Value)> = OnceLock::new();
    T.get_or_init(|| {
        let dir = tmp_dir("shared");
        write_trial(
            &dir,
            &SynthOptions::from_seed(5, Some(Side::R), Some(FootType::Normal)),
        )
        .unwrap();
        let truth: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.join("truth.json")).unwrap()).unwrap();
        (dir, truth)
    })
}

fn read(dir: &Path, name: &str) -> Vec<u8> {
    std::fs::read(dir.join(name)).unwrap()
}

fn f(v: &serde_json::Value, path: &[&str]) -> f64 {
    let mut x = v;
    for p in path {
        x = &x[*p];
    }
    x.as_f64()
        .unwrap_or_else(|| panic!("no number at {path:?}"))
}

#[test]
fn same_seed_gives_identical_bytes_and_other_seeds_differ() {
    let (a, b, c) = (tmp_dir("rep-a"), tmp_dir("rep-b"), tmp_dir("rep-c"));
    write_trial(&a, &SynthOptions::from_seed(11, None, None)).unwrap();
    write_trial(&b, &SynthOptions::from_seed(11, None, None)).unwrap();
    write_trial(&c, &SynthOptions::from_seed(12, None, None)).unwrap();
    for name in FILES {
        assert_eq!(
            read(&a, name),
            read(&b, name),
            "{name} differs for the same seed"
        );
    }
    for name in [
        "pressure.apd",
        "markers.trc",
        "truth.mot",
        "grf.mot",
        "truth.json",
    ] {
        assert_ne!(
            read(&a, name),
            read(&c, name),
            "{name} equal for different seeds"
        );
    }
}

#[test]
fn every_file_parses_and_the_upload_and_ingest_checks_accept_it() {
    let (dir, truth) = shared_trial();
    // Upload: metadata, pressure, markers (PiGe + tibia present, plausible units), grf.
    let meta = podokin::upload_metadata::parse_metadata(&read(dir, "metadata.json")).unwrap();
    assert_eq!(meta.side, Side::R);
    assert_eq!(meta.condition, "barefoot");
    assert_eq!(meta.plate_pose, podokin::upload_metadata::PlatePose::default());
    let p = read_pressure(&read(dir, "pressure.apd"), None).unwrap();
    assert!(p.recording.frame_count() > 100);
    assert_eq!((p.recording.grid.rows, p.recording.grid.cols), (64, 64));
    let m = read_markers(&read(dir, "markers.trc"), None).unwrap();
    assert!(m.warnings.is_empty(), "{:?}", m.warnings);
    assert_eq!(m.trajectories.names.len(), 16);
    assert_eq!(m.trajectories.rate_hz, 200.0);
    podokin::analysis::check_markers(&m.trajectories, &meta).unwrap();
    let g = read_forces(&read(dir, "grf.mot"), None).unwrap();
    assert_eq!(g.forces.plates.len(), 1);
    assert_eq!(g.forces.rate_hz, 1000.0);
    let q = read_mot(&read(dir, "truth.mot")).unwrap();
    assert!(q.in_degrees);
    let names: Vec<&str> = model::FootCoord::ALL.iter().map(|c| c.name()).collect();
    assert_eq!(q.column_names, names);
    assert_eq!(q.times_s, m.trajectories.times_s);
    // Ingest: re-read the stored bytes, run the trial's pressure analysis.
    let stored = read_pressure(&p.stored_bytes, None).unwrap();
    podokin::analysis::pressure_analysis(&stored.recording, &meta).unwrap();
    // Exactly one complete stance, its duration that of the generated one within 2 frames.
    let a = analyse(&p.recording, &AnalysisOptions::for_side(Side::R)).unwrap();
    assert_eq!(a.stances.len(), 1, "{:?}", a.stances);
    let st = &a.stances[0];
    assert!(st.complete);
    let dt = 1.0 / p.recording.rate_hz().unwrap();
    let truth_dur = f(truth, &["stance_end_s"]) - f(truth, &["stance_start_s"]);
    let start = f(truth, &["stance_start_s"]) - f(truth, &["options", "pressure_start_s"]);
    assert!(
        (st.duration_s() - truth_dur).abs() <= 2.0 * dt + 1e-9,
        "stance {} s vs {} s",
        st.duration_s(),
        truth_dur
    );
    assert!(
        (st.start_s - start).abs() <= 2.0 * dt + 1e-9,
        "start {} vs {}",
        st.start_s,
        start
    );
    assert!(a.warnings.is_empty(), "{:?}", a.warnings);
}

/// Per marker: residual TRC - FK(truth q) over the frames, m.
fn residuals(dir: &Path, side: Side) -> Vec<Vec<[f64; 3]>> {
    let m = read_markers(&read(dir, "markers.trc"), None)
        .unwrap()
        .trajectories;
    let q = read_mot(&read(dir, "truth.mot")).unwrap();
    let model = model::builtin_for_side(side);
    let mut ws = KinematicsWorkspace::new(&model);
    let n = q.column_names.len();
    let mut out = vec![Vec::new(); m.names.len()];
    for k in 0..q.times_s.len() {
        let mut qk = [0.0; 14];
        for (i, c) in model::FootCoord::ALL.iter().enumerate() {
            let v = q.rows[k * n + i];
            qk[i] = match c.kind() {
                model::AxisKind::Rotation => v.to_radians(),
                model::AxisKind::Translation => v,
            };
        }
        ws.update(&model, &qk).unwrap();
        for (j, name) in m.names.iter().enumerate() {
            let fk = ws.marker_in_world(model.marker_id(name).unwrap()).unwrap();
            let p = m.position(k, j).unwrap();
            out[j].push([p[0] - fk.x, p[1] - fk.y, p[2] - fk.z]);
        }
    }
    out
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

#[test]
fn markers_equal_forward_kinematics_of_the_truth_within_the_noise_bound() {
    let (dir, truth) = shared_trial();
    let res = residuals(dir, Side::R);
    let arts = truth["artefacts"].as_array().unwrap();
    for (j, r) in res.iter().enumerate() {
        let amp = f(&arts[j], &["amplitude_m"]);
        // Bound: artefact amplitude + 5 SD of the 3-D jitter (0.3 mm per axis).
        let bound = amp + 5.0 * 0.3e-3 * 3f64.sqrt();
        let worst = r.iter().map(|&v| norm(v)).fold(0.0, f64::max);
        assert!(worst <= bound, "marker {j}: {worst} m > {bound} m");
        assert!(worst > 0.5 * amp, "marker {j}: no artefact ({worst} m)");
    }
}

#[test]
fn artefact_amplitudes_lie_in_2_to_5_mm_and_jitter_is_about_0_3_mm() {
    let (dir, truth) = shared_trial();
    for a in truth["artefacts"].as_array().unwrap() {
        let amp = f(a, &["amplitude_m"]);
        assert!((2e-3..=5e-3).contains(&amp), "{amp}");
    }
    let res = residuals(dir, Side::R);
    let half = 4; // 9-frame centred mean: jitter SD / 3, a 3 Hz artefact kept to 97 %.
    let mut hf = Vec::new();
    let mut amps = Vec::new();
    for r in &res {
        let mut peak: f64 = 0.0;
        for k in half..r.len() - half {
            let mut s = [0.0; 3];
            for v in &r[k - half..=k + half] {
                for i in 0..3 {
                    s[i] += v[i] / (2 * half + 1) as f64;
                }
            }
            peak = peak.max(norm(s));
            for i in 0..3 {
                hf.push(r[k][i] - s[i]);
            }
        }
        amps.push(peak);
    }
    for (j, a) in amps.iter().enumerate() {
        assert!(
            (1.7e-3..=5.3e-3).contains(a),
            "marker {j}: smoothed artefact peak {a} m"
        );
    }
    // Spread: not all the same size.
    let (lo, hi) = amps
        .iter()
        .fold((1.0f64, 0.0f64), |(l, h), &a| (l.min(a), h.max(a)));
    assert!(hi - lo > 1e-3, "artefact amplitudes {lo}..{hi}");
    let sd = (hf.iter().map(|v| v * v).sum::<f64>() / hf.len() as f64).sqrt();
    // Residual of white noise after a 9-point mean: 0.3 mm * sqrt(8/9) = 0.283 mm.
    assert!((0.22e-3..=0.34e-3).contains(&sd), "jitter SD {sd} m");
}

#[test]
fn vertical_force_peaks_between_1_0_and_1_3_body_weights() {
    let (dir, truth) = shared_trial();
    let bw = f(truth, &["body_weight_n"]);
    let p = read_pressure(&read(dir, "pressure.apd"), None).unwrap();
    let a = analyse(&p.recording, &AnalysisOptions::for_side(Side::R)).unwrap();
    let plate = a.stances[0].peak_force_n / bw;
    assert!((1.0..=1.3).contains(&plate), "pressure peak {plate} BW");
    let g = read_forces(&read(dir, "grf.mot"), None).unwrap();
    let grf = g.forces.plates[0]
        .force_n
        .iter()
        .map(|v| v[1])
        .fold(0.0, f64::max)
        / bw;
    assert!((1.0..=1.3).contains(&grf), "GRF peak {grf} BW");
    // Pressure sum and GRF of the same sole agree within the cell
    // discretisation and noise (a few percent).
    assert!((plate - grf).abs() < 0.05, "{plate} vs {grf}");
    // Double hump: mid-stance force below both peaks.
    let norm = &a.normalised.as_ref().unwrap().force_n;
    let first = norm[10..40].iter().cloned().fold(0.0, f64::max);
    let second = norm[60..90].iter().cloned().fold(0.0, f64::max);
    assert!(
        norm[50] < 0.9 * first && norm[50] < 0.9 * second,
        "{} {} {}",
        first,
        norm[50],
        second
    );
    // The centre of pressure progresses from heel to toe.
    let cop = &a.series.as_ref().unwrap().cop_foot_m;
    let along: Vec<f64> = cop.iter().flatten().map(|c| c[0]).collect();
    assert!(
        along.last().unwrap() - along.first().unwrap() > 0.12,
        "COP travel {:?}",
        (along.first(), along.last())
    );
}

#[test]
fn flat_foot_has_a_higher_arch_index_than_a_normal_one() {
    let ai = |foot| {
        let d = generate(&SynthOptions::from_seed(21, Some(Side::R), Some(foot))).unwrap();
        analyse(&d.pressure, &AnalysisOptions::for_side(Side::R))
            .unwrap()
            .arch
    };
    let (normal, flat) = (ai(FootType::Normal), ai(FootType::Flat));
    let (an, af) = (normal.arch_index.unwrap(), flat.arch_index.unwrap());
    assert!(af > an + 0.05, "flat {af} vs normal {an}");
    assert_eq!(flat.foot_type, Some(ArchType::Flat), "flat AI {af}");
    // The normal foot's arch index scatters around C&R's normal band
    // (0.21-0.26) with the trial's midfoot coordinates; a flat foot is
    // always classed flat.
    assert!((0.19..=0.28).contains(&an), "normal AI {an}");
}

#[test]
fn left_trial_is_the_mirror_of_the_right_and_matches_the_mirrored_model() {
    let r = generate(&SynthOptions::from_seed(
        8,
        Some(Side::R),
        Some(FootType::Normal),
    ))
    .unwrap();
    let l = generate(&SynthOptions::from_seed(
        8,
        Some(Side::L),
        Some(FootType::Normal),
    ))
    .unwrap();
    let zc = r.truth.gait.foot_z_m;
    for (a, b) in r.markers.positions_m.iter().zip(&l.markers.positions_m) {
        let (a, b) = (a.unwrap(), b.unwrap());
        assert!(
            (a[0] - b[0]).abs() < 1e-9 && (a[1] - b[1]).abs() < 1e-9,
            "{a:?} {b:?}"
        );
        assert!((a[2] + b[2] - 2.0 * zc).abs() < 1e-9, "{a:?} {b:?}");
    }
    // Anatomical coordinates equal; the lab z translation mirrors.
    for (qa, qb) in r.truth_q.iter().zip(&l.truth_q) {
        for i in 0..14 {
            if i != 5 {
                assert!(
                    (qa[i] - qb[i]).abs() < 1e-9,
                    "coordinate {i}: {} vs {}",
                    qa[i],
                    qb[i]
                );
            }
        }
    }
    // The left trial's clean markers are the mirrored model's FK at its truth.
    let model = model::builtin_for_side(Side::L);
    let mut ws = KinematicsWorkspace::new(&model);
    for (k, q) in l.truth_q.iter().enumerate() {
        ws.update(&model, q).unwrap();
        for (j, p) in ws.markers_in_world().iter().enumerate() {
            let c = l.clean_markers.position(k, j).unwrap();
            assert!((p.x - c[0]).abs() + (p.y - c[1]).abs() + (p.z - c[2]).abs() < 1e-12);
        }
    }
    let a = analyse(&l.pressure, &AnalysisOptions::for_side(Side::L)).unwrap();
    assert_eq!(a.stances.len(), 1);
    assert!(a.warnings.is_empty(), "{:?}", a.warnings);
}

#[test]
fn cli_writes_a_cohort_of_one_subject() {
    let dir = tmp_dir("cohort");
    let summary = run_cli(&dir, 3, 2, Some(Side::L), Some(FootType::Flat)).unwrap();
    assert_eq!(summary.lines().count(), 2, "{summary}");
    let t0: serde_json::Value =
        serde_json::from_slice(&read(&dir.join("trial_000"), "truth.json")).unwrap();
    let t1: serde_json::Value =
        serde_json::from_slice(&read(&dir.join("trial_001"), "truth.json")).unwrap();
    assert_eq!(t0["options"]["subject"], t1["options"]["subject"]);
    assert_ne!(t0["gait"], t1["gait"]);
    assert_eq!(t0["options"]["subject"]["side"], "L");
    for name in FILES {
        assert!(dir.join("trial_001").join(name).is_file(), "{name}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn invalid_options_are_errors_not_panics() {
    let mut o = SynthOptions::from_seed(1, None, None);
    o.grid = [10, 10];
    assert!(matches!(
        generate(&o),
        Err(SynthError::InvalidOption { .. })
    ));
    let mut o = SynthOptions::from_seed(1, None, None);
    o.marker_rate_hz = f64::NAN;
    assert!(matches!(
        generate(&o),
        Err(SynthError::InvalidOption { .. })
    ));
    let mut o = SynthOptions::from_seed(1, None, None);
    o.noise.artefact_mm = [5.0, 2.0];
    assert!(matches!(
        generate(&o),
        Err(SynthError::InvalidOption { .. })
    ));
    assert!(matches!(
        podokin::trial_folder::write_cohort(&tmp_dir("none"), 1, 0, None, None),
        Err(SynthError::InvalidOption { .. })
    ));
}

#[test]
fn model_markers_from_truth_mot_reproduce_the_noise_free_markers() {
    // `podokin model markers --motion truth.mot` (model::markers_for_motion)
    // reads our .mot as written: columns, degrees, metres.
    let opts = SynthOptions::from_seed(5, Some(Side::R), Some(FootType::Normal));
    let d = generate(&opts).unwrap();
    let dir = tmp_dir("fk");
    write_trial(&dir, &opts).unwrap();
    let mot = String::from_utf8(read(&dir, "truth.mot")).unwrap();
    let trc = model::markers_for_motion(&model::builtin(), &mot).unwrap();
    let m = read_markers(trc.as_bytes(), None).unwrap().trajectories;
    assert_eq!(m.frame_count(), d.clean_markers.frame_count());
    for k in 0..m.frame_count() {
        for (j, name) in m.names.iter().enumerate() {
            let jc = d.clean_markers.marker_index(name).unwrap();
            let (a, b) = (
                m.position(k, j).unwrap(),
                d.clean_markers.position(k, jc).unwrap(),
            );
            let e = norm([a[0] - b[0], a[1] - b[1], a[2] - b[2]]);
            // .mot text round trip of degrees: ~1e-15 relative.
            assert!(e < 1e-9, "frame {k} {name}: {e} m");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn pressure_start_on_the_marker_clock_is_honoured() {
    let mut opts = SynthOptions::from_seed(6, Some(Side::R), Some(FootType::Normal));
    opts.pressure_start_s = 0.05;
    opts.grf_rate_hz = 100.0;
    let d = generate(&opts).unwrap();
    let meta = podokin::upload_metadata::parse_metadata(
        serde_json::to_string(&podokin::synth::metadata_json(&opts))
            .unwrap()
            .as_bytes(),
    )
    .unwrap();
    assert_eq!(meta.pressure_start_s, 0.05);
    let a = analyse(&d.pressure, &AnalysisOptions::for_side(Side::R)).unwrap();
    let dt = 1.0 / opts.pressure_rate_hz;
    // Pressure frame k is at pressure_start_s + k dt on the marker clock.
    let start_marker_clock = a.stances[0].start_s + opts.pressure_start_s;
    assert!(
        (start_marker_clock - d.truth.stance_start_s).abs() <= 2.0 * dt,
        "{start_marker_clock} vs {}",
        d.truth.stance_start_s
    );
    assert!(
        d.pressure.times_s.last().unwrap() + opts.pressure_start_s
            <= *d.markers.times_s.last().unwrap() + 1e-9
    );
}
