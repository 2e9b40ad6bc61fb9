//! The command line as other tools drive it: names, flags and outputs.
#![cfg(feature = "service")]

use std::process::Command;

fn podokin(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_podokin")).args(args).output().expect("run podokin")
}

fn temp_dir(tag: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("podokin-cli-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[path = "support/python.rs"]
mod support_python;

fn python() -> Option<String> {
    support_python::reference_python("OpenSim loading of the export")
}

#[test]
fn clinic_create_prints_key_last_and_rotate_replaces_it() {
    let dir = temp_dir("clinic");
    let url = format!("sqlite://{}/c.db", dir.display());
    let out = podokin(&["clinic", "create", "Gait Lab", "--database-url", &url]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8(out.stdout).unwrap();
    let key = stdout.lines().last().unwrap().trim().to_string();
    assert!(key.starts_with("pdk_") && key.len() > 40, "{stdout}");
    let out = podokin(&["clinic", "rotate-key", "Gait Lab", "--database-url", &url]);
    assert!(out.status.success());
    let new_key = String::from_utf8(out.stdout).unwrap().lines().last().unwrap().trim().to_string();
    assert_ne!(key, new_key);
    let out = podokin(&["clinic", "rotate-key", "No Such Clinic", "--database-url", &url]);
    assert!(!out.status.success());
    let out = podokin(&["migrate", "--database-url", &url]);
    assert!(out.status.success());
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn model_export_loads_in_opensim_with_14_coordinates_and_all_markers() {
    let dir = temp_dir("model");
    let osim = dir.join("foot.osim");
    let out = podokin(&["model", "export", "--out", osim.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let show = podokin(&["model", "show"]);
    assert!(show.status.success());
    let text = String::from_utf8(show.stdout).unwrap();
    for name in ["ankle_angle", "subtalar_angle", "midtarsal_ap", "midtarsal_oblique", "tmt_ray1", "tmt_ray5", "mtp_flexion", "mtp_abduction", "CMTII", "DFI", "EPILB"] {
        assert!(text.contains(name), "model show lacks {name}");
    }
    // Re-import our own export.
    let reexport = dir.join("again.osim");
    let out = podokin(&["model", "export", "--model", osim.to_str().unwrap(), "--out", reexport.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let Some(py) = python() else { return };
    let script = "import opensim, sys\nm = opensim.Model(sys.argv[1])\ns = m.initSystem()\nprint(m.getCoordinateSet().getSize(), m.getMarkerSet().getSize())\n";
    let out = Command::new(py).args(["-c", script, osim.to_str().unwrap()]).output().unwrap();
    assert!(out.status.success(), "OpenSim failed to load the export: {}", String::from_utf8_lossy(&out.stderr));
    let counts = String::from_utf8(out.stdout).unwrap();
    assert_eq!(counts.split_whitespace().last().map(str::to_string), Some("16".into()), "{counts}");
    assert_eq!(counts.split_whitespace().rev().nth(1).map(str::to_string), Some("14".into()), "{counts}");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn lmm_cli_writes_the_documented_json() {
    let dir = temp_dir("lmm");
    let out_path = dir.join("fit.json");
    let data = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/lmm/thesis_design.csv");
    let out = podokin(&["lmm", "--data", data, "--formula", "forefoot_adduction_p2p3_deg ~ 1 + Condition + Side + (1 | Subject)", "--method", "reml", "--out", out_path.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out_path).unwrap()).unwrap();
    let fixed = v["fixed"].as_array().unwrap();
    assert!(fixed.len() >= 3);
    for f in fixed {
        for k in ["term", "estimate", "se", "df", "t", "p"] {
            assert!(!f[k].is_null(), "fixed effect lacks {k}: {f}");
        }
    }
    assert!(v["random_intercept_variance"].as_f64().unwrap() >= 0.0);
    assert!(v["residual_variance"].as_f64().unwrap() > 0.0);
    assert!(v["log_likelihood"].as_f64().unwrap().is_finite());
    let out = podokin(&["lmm", "--data", data, "--formula", "forefoot_adduction_p2p3_deg ~ 1 + Nope + (1 | Subject)", "--out", out_path.to_str().unwrap()]);
    assert!(!out.status.success(), "unknown column is an error");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn synth_marker_rate_sets_the_trc_rate_and_refuses_nonsense() {
    let dir = temp_dir("rate");
    let out = podokin(&["synth", "--out", dir.join("c").to_str().unwrap(), "--seed", "2", "--trials", "2", "--marker-rate-hz", "100"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for t in ["trial_000", "trial_001"] {
        let m = podokin::formats::read_markers(&std::fs::read(dir.join("c").join(t).join("markers.trc")).unwrap(), None).unwrap();
        let dt = m.trajectories.times_s[1] - m.trajectories.times_s[0];
        assert!((dt - 0.01).abs() < 1e-9, "{t}: {dt}");
    }
    for bad in ["5", "nan", "0"] {
        let out = podokin(&["synth", "--out", dir.join("bad").to_str().unwrap(), &format!("--marker-rate-hz={bad}")]);
        assert!(!out.status.success(), "--marker-rate-hz {bad} accepted");
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn synth_then_estimate_moments_and_ligaments_write_their_files() {
    let dir = temp_dir("est");
    let trial = dir.join("trial");
    let out = podokin(&["synth", "--out", trial.to_str().unwrap(), "--seed", "4", "--side", "R"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for f in ["pressure.apd", "markers.trc", "grf.mot", "truth.mot", "metadata.json", "truth.json"] {
        assert!(trial.join(f).exists(), "synth wrote no {f}");
    }
    let est = dir.join("est");
    let p = |n: &str| trial.join(n).to_str().unwrap().to_string();
    let out = podokin(&["estimate", "--pressure", &p("pressure.apd"), "--markers", &p("markers.trc"), "--grf", &p("grf.mot"), "--marker-set", "pige", "--out", est.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let mot = podokin::formats::read_mot(&std::fs::read(est.join("kinematics.mot")).unwrap()).unwrap();
    assert_eq!(mot.column_names.len(), 14);
    assert!(mot.in_degrees);
    assert!(mot.column_names.iter().any(|c| c == "mtp_abduction"));
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(est.join("summary.json")).unwrap()).unwrap();
    assert!(summary.is_object());
    let moments = dir.join("moments.json");
    let out = podokin(&["moments", "--trial", trial.to_str().unwrap(), "--body-mass", "70", "--out", moments.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(std::fs::read_to_string(&moments).unwrap().contains("ankle"));
    // Ligament elongation of the truth (truth.mot) and of the estimate
    // (kinematics.mot): 36 ligaments, the truth's equal to the library's.
    let lig = dir.join("ligaments.json");
    for d in [&trial, &est] {
        let out = podokin(&["ligaments", "--trial", d.to_str().unwrap(), "--out", lig.to_str().unwrap()]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let l: podokin::ligaments::LigamentElongations = serde_json::from_slice(&std::fs::read(&lig).unwrap()).unwrap();
        assert_eq!(l.ligaments.len(), 36);
        assert!(String::from_utf8_lossy(&out.stdout).contains("36 ligaments"));
        if d == &trial {
            let model = podokin::model::builtin_for_side(podokin::recording::Side::R);
            let table = podokin::formats::read_mot(&std::fs::read(trial.join("truth.mot")).unwrap()).unwrap();
            let q = podokin::moments::coordinates_from_mot(&model, &table).unwrap();
            let mut ws = podokin::model::KinematicsWorkspace::new(&model);
            let expect = podokin::ligaments::elongation_over_stance(&model, q.iter().map(|x| x.as_slice()), &mut ws).unwrap();
            // (JSON's decimal round trip may move the last bit.)
            assert_eq!(l.flagged, expect.flagged);
            for (a, b) in l.ligaments.iter().zip(&expect.ligaments) {
                assert_eq!((&a.name, a.peak_frame, a.curve_pct.len()), (&b.name, b.peak_frame, b.curve_pct.len()));
                assert!((a.peak_pct - b.peak_pct).abs() < 1e-9 && (a.min_pct - b.min_pct).abs() < 1e-9, "{}", a.name);
            }
        }
    }
    let out = podokin(&["ligaments", "--trial", dir.join("nothing").to_str().unwrap(), "--out", lig.to_str().unwrap()]);
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("truth.mot"), "{}", String::from_utf8_lossy(&out.stderr));
    let bad = podokin(&["estimate", "--pressure", "/nonexistent", "--markers", &p("markers.trc"), "--out", est.to_str().unwrap()]);
    assert!(!bad.status.success());
    let _ = std::fs::remove_dir_all(dir);
}

/// `podokin model inertia` on a folder of two segments' meshes (one with
/// soft tissue), written in mm: the JSON holds both, the bone's mass the
/// box's closed form, and the floor's report when asked for.
#[test]
fn model_inertia_reads_a_mesh_folder() {
    use podokin::formats::vtk_mesh::{write_vtk_tet_mesh, TetMesh};
    let dir = temp_dir("inertia");
    std::fs::create_dir_all(&dir).unwrap();
    // A 20 x 10 x 10 mm box of five tetrahedra (the corner cut).
    let p = |x: f64, y: f64, z: f64| nalgebra::Point3::new(x, y, z);
    let points = vec![p(0.0, 0.0, 0.0), p(20.0, 0.0, 0.0), p(0.0, 10.0, 0.0), p(20.0, 10.0, 0.0), p(0.0, 0.0, 10.0), p(20.0, 0.0, 10.0), p(0.0, 10.0, 10.0), p(20.0, 10.0, 10.0)];
    let tets = vec![[0, 1, 2, 4], [1, 3, 2, 7], [1, 5, 4, 7], [2, 6, 4, 7], [1, 2, 4, 7]];
    let mesh = |hu: Option<Vec<f64>>| TetMesh { points: points.clone(), tets: tets.clone(), hu };
    std::fs::write(dir.join("calcaneus.vtk"), write_vtk_tet_mesh(&mesh(Some(vec![300.0; 5])), 1.0)).unwrap();
    std::fs::write(dir.join("calcaneus_soft.vtk"), write_vtk_tet_mesh(&mesh(None), 1.0)).unwrap();
    std::fs::write(dir.join("toes.vtk"), write_vtk_tet_mesh(&mesh(Some(vec![100.0, 200.0, 300.0, 400.0, 500.0])), 1.0)).unwrap();
    let out_path = dir.join("m.json");
    let out = podokin(&["model", "inertia", "--meshes", dir.to_str().unwrap(), "--floor", "0.001", "--out", out_path.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("uniform greyscale") && stdout.contains("raised 3"), "{stdout}");
    let m: serde_json::Value = serde_json::from_slice(&std::fs::read(&out_path).unwrap()).unwrap();
    let segs = m["segments"].as_array().unwrap();
    assert_eq!(segs.iter().map(|s| s["body"].as_str().unwrap()).collect::<Vec<_>>(), ["calcaneus", "toes"]);
    let volume = 2e-6;
    let bone = segs[0]["bone"]["mass_kg"].as_f64().unwrap();
    assert!((bone - 900.0 * volume).abs() < 1e-12, "{bone}");
    assert!(segs[0]["soft_tissue"]["mass_kg"].as_f64().is_some() && segs[1]["soft_tissue"].is_null());
    assert_eq!(segs[0]["floor"]["raised"], 3);
    let bad = podokin(&["model", "inertia", "--meshes", dir.join("none").to_str().unwrap(), "--out", out_path.to_str().unwrap()]);
    assert!(!bad.status.success());
    let _ = std::fs::remove_dir_all(dir);
}


/// `podokin model landmarks` then `podokin model build` (issue 20 item 1):
/// the built `.osim` imports with the built-in model's markers (1e-9 m);
/// `--meshes` replaces one body's mass properties and says so; `--dof 15`
/// gives the 15-DOF variant's coordinates; `--dof 9` and a landmark file
/// with a missing field are clear errors.
#[test]
fn model_landmarks_then_build_round_trips() {
    use podokin::formats::vtk_mesh::{write_vtk_tet_mesh, TetMesh};
    let dir = temp_dir("landmarks");
    let (l, x) = (dir.join("L.json"), dir.join("X.osim"));
    let out = podokin(&["model", "landmarks", "--out", l.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("30 landmarks on 6 bones"), "{}", String::from_utf8_lossy(&out.stdout));
    let meshes = dir.join("meshes");
    std::fs::create_dir_all(&meshes).unwrap();
    let p = |x: f64, y: f64, z: f64| nalgebra::Point3::new(x, y, z);
    let points = vec![p(-80.0, -20.0, -20.0), p(0.0, -20.0, -20.0), p(-80.0, 20.0, -20.0), p(0.0, 20.0, -20.0), p(-80.0, -20.0, 20.0), p(0.0, -20.0, 20.0), p(-80.0, 20.0, 20.0), p(0.0, 20.0, 20.0)];
    let mesh = TetMesh { points, tets: vec![[0, 1, 2, 4], [1, 3, 2, 7], [1, 5, 4, 7], [2, 6, 4, 7], [1, 2, 4, 7]], hu: Some(vec![200.0, 400.0, 600.0, 800.0, 1000.0]) };
    std::fs::write(meshes.join("calcaneus.vtk"), write_vtk_tet_mesh(&mesh, 1.0)).unwrap();
    let out = podokin(&["model", "build", "--landmarks", l.to_str().unwrap(), "--meshes", meshes.to_str().unwrap(), "--out", x.to_str().unwrap()]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("calcaneus: scale 1.0000") && stdout.contains("masses from the scan") && stdout.contains("talus: scale 1.0000 of the reference, landmark fit RMS 0.00 mm, masses from the reference"), "{stdout}");
    let (built, _) = podokin::model::import_osim(&std::fs::read_to_string(&x).unwrap()).unwrap();
    let builtin = podokin::model::builtin();
    for (a, b) in built.markers().iter().zip(builtin.markers()) {
        assert!((a.position_in_body - b.position_in_body).norm() < 1e-9, "{}", a.name);
    }
    let calc = built.body_id("calcaneus").unwrap();
    assert!((built.bodies()[calc.0].mass - builtin.bodies()[calc.0].mass).abs() > 1e-3, "the scan's mass replaced the reference's");
    let out = podokin(&["model", "build", "--landmarks", l.to_str().unwrap(), "--dof", "15", "--out", x.to_str().unwrap()]);
    assert!(out.status.success() && String::from_utf8_lossy(&out.stdout).contains("21 coordinates"), "{}", String::from_utf8_lossy(&out.stderr));
    let (built15, _) = podokin::model::import_osim(&std::fs::read_to_string(&x).unwrap()).unwrap();
    let summary = |m: &podokin::model::Model| m.coordinates().iter().map(|c| (c.name.clone(), c.range)).collect::<Vec<_>>();
    assert_eq!(summary(&built15), summary(&podokin::model::builtin_15dof()));
    let out = podokin(&["model", "build", "--landmarks", l.to_str().unwrap(), "--dof", "9", "--out", x.to_str().unwrap()]);
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("--dof 9"));
    std::fs::write(&l, r#"{"schema": "podokin.landmarks/1", "side": "R", "frame": "lab", "bodies": {}}"#).unwrap();
    let out = podokin(&["model", "build", "--landmarks", l.to_str().unwrap(), "--out", x.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.contains("units"), "{stderr}");
    let _ = std::fs::remove_dir_all(dir);
}
