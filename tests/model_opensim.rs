//! OpenSim interchange: podokin vs OpenSim 4.6 marker positions.
//!
//! `opensim_agrees_with_podokin` writes each case (model, 200 random poses,
//! podokin's marker positions) to a temp dir and runs
//! tests/python/opensim_kinematics.py with the venv python from
//! `bash tests/python/ensure_venv.sh` (or `$PODOKIN_PYTHON`); the script
//! fails when OpenSim's positions differ by more than 1e-9 m, and writes
//! OpenSim's own serialisation and positions, which podokin's import must
//! reproduce to 1e-9 m too. `PODOKIN_SKIP_PYTHON=1` skips it (printed).
//! Tolerance 1e-9 m: both sides compute in double precision with the same
//! composition of rotations; 1e-9 m leaves ~1e6 ulps of room for the
//! different operation order and is 1e6 times below marker noise.

use podokin::model::{
    self, export_osim, import_osim, AxisKind, KinematicsWorkspace, Model, OsimError,
};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use std::path::{Path, PathBuf};
use std::process::Command;

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/osim");

fn random_poses(model: &Model, n: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = StdRng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            model
                .coordinates()
                .iter()
                .map(|c| {
                    let (lo, hi) = match c.kind {
                        AxisKind::Translation => (c.range[0].max(-1.0), c.range[1].min(1.0)),
                        AxisKind::Rotation => (c.range[0], c.range[1]),
                    };
                    if hi > lo {
                        rng.random_range(lo..=hi)
                    } else {
                        lo
                    }
                })
                .collect()
        })
        .collect()
}

fn markers_at(model: &Model, poses: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let mut ws = KinematicsWorkspace::new(model);
    poses
        .iter()
        .map(|q| {
            ws.update(model, q).unwrap();
            ws.markers_in_world()
                .iter()
                .flat_map(|p| [p.x, p.y, p.z])
                .collect()
        })
        .collect()
}

fn write_csv(path: &Path, header: &[String], rows: &[Vec<f64>]) {
    let mut s = header.join(",");
    s.push('\n');
    for r in rows {
        s.push_str(
            &r.iter()
                .map(|v| format!("{v:e}"))
                .collect::<Vec<_>>()
                .join(","),
        );
        s.push('\n');
    }
    std::fs::write(path, s).unwrap();
}

fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().split(',').map(String::from).collect();
    let rows = lines
        .filter(|l| !l.is_empty())
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    (header, rows)
}

/// Writes one case: `osim_text` is what OpenSim loads, `model` what podokin computes with.
fn write_case(
    dir: &Path,
    name: &str,
    osim_text: &str,
    model: &Model,
    expect_coords: Option<usize>,
) -> PathBuf {
    let case = dir.join(name);
    std::fs::create_dir_all(&case).unwrap();
    std::fs::write(case.join("model.osim"), osim_text).unwrap();
    // The neutral pose first: the ligaments' elongation reference.
    let mut poses = vec![vec![0.0; model.coordinate_count()]];
    poses.extend(random_poses(model, 200, 7));
    let coord_names: Vec<String> = model.coordinates().iter().map(|c| c.name.clone()).collect();
    write_csv(&case.join("poses.csv"), &coord_names, &poses);
    let marker_header: Vec<String> = model
        .markers()
        .iter()
        .flat_map(|m| ["x", "y", "z"].map(|a| format!("{}_{a}", m.name)))
        .collect();
    write_csv(
        &case.join("markers.csv"),
        &marker_header,
        &markers_at(model, &poses),
    );
    if !model.ligaments().is_empty() {
        let names: Vec<String> = model.ligaments().iter().map(|l| l.name.clone()).collect();
        let mut ws = KinematicsWorkspace::new(model);
        let lengths: Vec<Vec<f64>> = poses
            .iter()
            .map(|q| {
                ws.update(model, q).unwrap();
                (0..names.len()).map(|i| ws.ligament_length(model, i).unwrap()).collect()
            })
            .collect();
        write_csv(&case.join("ligaments.csv"), &names, &lengths);
    }
    let expect = serde_json::json!({
        "coordinates": expect_coords,
        "markers": model.markers().iter().map(|m| m.name.clone()).collect::<Vec<_>>(),
    });
    std::fs::write(case.join("expect.json"), expect.to_string()).unwrap();
    case
}

#[path = "support/python.rs"]
mod support_python;

/// The built-in model's landmarks scaled by `factor` about the lab origin,
/// the knee's moved `knee_forward_mm` forward, built.
fn built_from_scaled_landmarks(factor: f64, knee_forward_mm: f64) -> Model {
    use podokin::model::landmarks::{build_from_landmarks, landmarks_of, BuildOptions};
    let builtin = model::builtin();
    let mut set = landmarks_of(&builtin).unwrap();
    for p in set.bodies.values_mut().flat_map(|b| b.values_mut()) {
        *p = p.map(|v| v * factor);
    }
    for (name, p) in set.bodies.get_mut("shank").unwrap().iter_mut() {
        if name.starts_with("knee_") {
            p[0] += knee_forward_mm;
        }
    }
    build_from_landmarks(&set, BuildOptions { reference: &builtin, masses: None }).unwrap().0
}

fn python() -> Option<String> {
    support_python::reference_python("OpenSim kinematics agreement")
}

#[test]
fn opensim_agrees_with_podokin() {
    let Some(py) = python() else { return };
    let dir = std::env::temp_dir().join(format!("podokin-model-opensim-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let right = model::builtin();
    let left = right.mirrored();
    let mut cases = vec![
        write_case(
            &dir,
            "builtin_right",
            &export_osim(&right),
            &right,
            Some(14),
        ),
        write_case(&dir, "builtin_left", &export_osim(&left), &left, Some(14)),
    ];
    // A model built from the built-in model's landmarks scaled x1.1 (issue
    // 20 item 1): OpenSim loads it and its FK agrees.
    let scaled = built_from_scaled_landmarks(1.1, 0.0);
    cases.push(write_case(&dir, "built_from_landmarks_x1.1", &export_osim(&scaled), &scaled, Some(14)));
    // And with the knee 30 mm forward, so the shank frame is turned against
    // the foot's and the ankle joint's frame carries a rotation.
    let leaning = built_from_scaled_landmarks(1.1, 30.0);
    cases.push(write_case(&dir, "built_from_landmarks_knee_forward", &export_osim(&leaning), &leaning, Some(14)));
    // The 15-DOF variant (issue 20 item 3), both feet.
    for side in [podokin::recording::Side::R, podokin::recording::Side::L] {
        let m15 = model::builtin_15dof_for_side(side);
        cases.push(write_case(&dir, &format!("builtin15_{side:?}"), &export_osim(&m15), &m15, Some(21)));
    }
    for fixture in ["unusual_axes", "unusual_offsets"] {
        let text = std::fs::read_to_string(format!("{FIXTURES}/{fixture}.osim")).unwrap();
        let (imported, _warnings) = import_osim(&text).unwrap();
        let n = imported.coordinate_count();
        // OpenSim loads the hand-written file; podokin computes with its import.
        cases.push(write_case(&dir, fixture, &text, &imported, Some(n)));
        // And podokin's export of that import must load and agree too.
        cases.push(write_case(
            &dir,
            &format!("{fixture}_reexported"),
            &export_osim(&imported),
            &imported,
            Some(n),
        ));
    }
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/python/opensim_kinematics.py"
    );
    let out = Command::new(&py)
        .arg(script)
        .args(&cases)
        .output()
        .expect("run the python script");
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}");
    assert!(
        out.status.success(),
        "OpenSim disagrees:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // The product's elongation (podokin::ligaments, issue 20 item 4) equals
    // the one computed from OpenSim's Ligament lengths at the same states.
    for (case, m) in [(&cases[0], &right), (&cases[1], &left)] {
        let (_, poses) = read_csv(&case.join("poses.csv"));
        let (names, os_len) = read_csv(&case.join("opensim_ligaments.csv"));
        let mut ws = KinematicsWorkspace::new(m);
        let (neutral, per_frame) = podokin::ligaments::elongation_per_frame(m, poses.iter().map(|q| q.as_slice()), &mut ws).unwrap();
        assert_eq!(per_frame.len(), 36);
        let mut max_pct: f64 = 0.0;
        for (i, (lig, pct)) in m.ligaments().iter().zip(&per_frame).enumerate() {
            assert_eq!(lig.name, names[i]);
            let l0 = os_len[0][i]; // the neutral pose is the first row
            assert!((neutral[i] - l0).abs() <= 1e-9, "{}: neutral {} vs OpenSim {l0}", lig.name, neutral[i]);
            for (v, row) in pct.iter().zip(&os_len) {
                max_pct = max_pct.max((v - 100.0 * (row[i] - l0) / l0).abs());
            }
        }
        println!("{}: elongation vs OpenSim's lengths, max difference {max_pct:.3e} %", case.display());
        // 1e-9 m on ligaments of 5 mm or more: at most 2e-5 %.
        assert!(max_pct <= 2e-5, "{}: {max_pct} %", case.display());
    }
    // podokin's import of what OpenSim wrote reproduces OpenSim's positions.
    for case in &cases {
        let text = std::fs::read_to_string(case.join("opensim_written.osim")).unwrap();
        let (m, warnings) =
            import_osim(&text).unwrap_or_else(|e| panic!("{}: {e}", case.display()));
        if case.ends_with("builtin_right") || case.ends_with("builtin_left") {
            // OpenSim's serialisation keeps all 36 ligament paths and the 14 coordinates.
            assert_eq!(m.ligaments().len(), 36, "{warnings:?}");
            assert!(m.has_standard_coordinates());
        }
        let (names, poses) = read_csv(&case.join("opensim_poses.csv"));
        let (mheader, expect) = read_csv(&case.join("opensim_markers.csv"));
        assert_eq!(poses.len(), 200);
        // Map OpenSim's coordinate and marker order onto podokin's.
        let qidx: Vec<usize> = m
            .coordinates()
            .iter()
            .map(|c| names.iter().position(|n| *n == c.name).unwrap())
            .collect();
        let midx: Vec<usize> = m
            .markers()
            .iter()
            .map(|mk| {
                mheader
                    .iter()
                    .position(|h| *h == format!("{}_x", mk.name))
                    .unwrap()
            })
            .collect();
        assert_eq!(
            midx.len() * 3,
            mheader.len(),
            "{}: markers lost on import ({warnings:?})",
            case.display()
        );
        let mut ws = KinematicsWorkspace::new(&m);
        let mut max_err: f64 = 0.0;
        for (q_os, x_os) in poses.iter().zip(expect.iter()) {
            let q: Vec<f64> = qidx.iter().map(|&i| q_os[i]).collect();
            ws.update(&m, &q).unwrap();
            for (k, p) in ws.markers_in_world().iter().enumerate() {
                for a in 0..3 {
                    max_err = max_err.max((p[a] - x_os[midx[k] + a]).abs());
                }
            }
        }
        println!(
            "{}: podokin import of OpenSim's file, max error {max_err:.3e} m",
            case.display()
        );
        assert!(
            max_err <= 1e-9,
            "{}: import max error {max_err:e}",
            case.display()
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn export_then_import_reproduces_the_model() {
    for m in [model::builtin(), model::builtin().mirrored()] {
        let (back, warnings) = import_osim(&export_osim(&m)).unwrap();
        assert!(warnings.is_empty(), "{warnings:?}");
        assert_eq!(back.coordinate_count(), 14);
        assert!(back.has_standard_coordinates());
        assert_eq!(back.markers().len(), 16);
        assert_eq!(back.ligaments().len(), 36);
        assert_eq!(back.contact_slots().len(), 4);
        assert_eq!(back.side, m.side);
        for (a, b) in m.bodies().iter().zip(back.bodies()) {
            assert_eq!(a.name, b.name);
            assert!((a.mass - b.mass).abs() < 1e-15);
            assert!((a.inertia_about_com - b.inertia_about_com).norm() < 1e-15);
        }
        let poses = random_poses(&m, 100, 3);
        let (x, y) = (markers_at(&m, &poses), markers_at(&back, &poses));
        for (a, b) in x.iter().zip(y.iter()) {
            for (u, v) in a.iter().zip(b.iter()) {
                assert!((u - v).abs() < 1e-12);
            }
        }
    }
}

/// The prior's ROM (thesis 6.8): the built-in model gives the walking
/// range of the midtarsal and TMT coordinates (12 deg, with a source) and
/// the bounds' range elsewhere, for both sides; a model from .osim, which
/// has no walking range, uses its bounds.
#[test]
fn the_prior_uses_walking_ranges_where_the_model_has_them() {
    use podokin::model::FootCoord;
    for m in [model::builtin(), model::builtin().mirrored()] {
        let rom = m.prior_ranges();
        let (lo, hi) = (m.lower_bounds(), m.upper_bounds());
        for c in FootCoord::FOOT {
            let j = c.index();
            let walking = matches!(
                c,
                FootCoord::MidtarsalAp | FootCoord::MidtarsalOblique | FootCoord::TmtRay1 | FootCoord::TmtRay5
            );
            let want = if walking { 12f64.to_radians() } else { hi[j] - lo[j] };
            assert!((rom[j] - want).abs() < 1e-12, "{}: {} rad, want {want}", c.name(), rom[j]);
            assert!(rom[j] <= hi[j] - lo[j] + 1e-12, "{}: the walking range is within the bounds", c.name());
        }
        let (back, _) = import_osim(&export_osim(&m)).unwrap();
        let bounds: Vec<f64> = back.upper_bounds().iter().zip(back.lower_bounds()).map(|(h, l)| h - l).collect();
        assert_eq!(back.prior_ranges(), bounds);
        // A patient's stored model gets the walking ranges back by name.
        assert_eq!(back.with_walking_ranges_of(&m).prior_ranges(), m.prior_ranges());
    }
}

#[test]
fn unsupported_content_is_an_error_or_a_listed_warning() {
    let base = std::fs::read_to_string(format!("{FIXTURES}/unusual_axes.osim")).unwrap();
    // A spline-driven axis cannot be reproduced: error.
    let spline = base.replace(
        r#"<LinearFunction name="function"><coefficients>0.5 0.01</coefficients></LinearFunction>"#,
        r#"<SimmSpline name="function"><x>0 1</x><y>0 1</y></SimmSpline>"#,
    );
    assert!(matches!(
        import_osim(&spline),
        Err(OsimError::UnsupportedFunction { .. })
    ));
    // An unknown joint type: error.
    let ellipsoid = base
        .replace("<PinJoint name=\"pin\">", "<EllipsoidJoint name=\"pin\">")
        .replace("</PinJoint>", "</EllipsoidJoint>");
    assert!(matches!(
        import_osim(&ellipsoid),
        Err(OsimError::UnsupportedJoint { .. })
    ));
    // A constraint and a muscle: warnings, kinematics unchanged.
    let extra = base.replace(
        "</MarkerSet>",
        r#"</MarkerSet><ConstraintSet name="constraintset"><objects><CoordinateCouplerConstraint name="cc"/></objects></ConstraintSet><ForceSet name="forceset"><objects><Thelen2003Muscle name="mus"/></objects></ForceSet>"#,
    );
    let (_, warnings) = import_osim(&extra).unwrap();
    assert_eq!(warnings.len(), 2, "{warnings:?}");
    // OpenSim 3 documents, garbage and non-OpenSim XML: errors, no panic.
    assert!(matches!(
        import_osim(&base.replace("Version=\"40000\"", "Version=\"30000\"")),
        Err(OsimError::UnsupportedVersion(30000))
    ));
    assert!(matches!(import_osim("<a><b></a>"), Err(OsimError::Xml(_))));
    assert!(matches!(import_osim("<html/>"), Err(OsimError::NotOpenSim)));
    let bad_number = base.replace(
        "<location>0.1 0 0</location>",
        "<location>0.1 zero 0</location>",
    );
    assert!(matches!(
        import_osim(&bad_number),
        Err(OsimError::BadNumber { .. })
    ));
    let missing_frame = base.replace("/jointset/pin/link2_offset", "/jointset/pin/nowhere");
    assert!(matches!(
        import_osim(&missing_frame),
        Err(OsimError::UnknownFrame { .. })
    ));
}

mod no_panic {
    use super::FIXTURES;
    use podokin::model::{import_osim, markers_for_motion};
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig { cases: 300, .. ProptestConfig::default() })]

        /// Truncated or corrupted files give an error (or a model), never a panic.
        #[test]
        fn import_never_panics(cut in 0usize..20_000, at in 0usize..20_000, byte in prop::sample::select(vec!['<', '>', '"', '/', '0', '-', 'x', ' ', 'e'])) {
            for name in ["unusual_axes", "unusual_offsets"] {
                let text = std::fs::read_to_string(format!("{FIXTURES}/{name}.osim")).unwrap();
                let cut = cut.min(text.len());
                let truncated: String = text.chars().take(cut).collect();
                let _ = import_osim(&truncated);
                let mut chars: Vec<char> = text.chars().collect();
                if !chars.is_empty() {
                    let i = at % chars.len();
                    chars[i] = byte;
                }
                let _ = import_osim(&chars.into_iter().collect::<String>());
            }
        }

        #[test]
        fn motion_reader_never_panics(text in "[a-z_=\\t\\n0-9.eE+-]{0,200}") {
            let m = podokin::model::builtin();
            let _ = markers_for_motion(&m, &text);
            let _ = markers_for_motion(&m, &format!("endheader\ntime\tankle_angle\n{text}"));
        }
    }
}
