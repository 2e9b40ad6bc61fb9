//! Scaling, ligament lengths and the `.mot` -> TRC marker export.

use podokin::model::{
    self, markers_for_motion, model_footprint, scale_to_foot, scale_to_static_trial, Coords,
    FootCoord, FootDimensions, KinematicsWorkspace, MotionError, ScaleError,
};
use podokin::recording::MarkerTrajectories;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

#[test]
fn scaling_to_the_models_own_footprint_changes_nothing() {
    let m = model::builtin();
    let [l, w] = model_footprint(&m).unwrap();
    // Footprint of the built-in foot: ~25 cm long, ~10 cm wide (an adult foot).
    assert!(
        (0.22..0.28).contains(&l) && (0.08..0.12).contains(&w),
        "{l} {w}"
    );
    let s = scale_to_foot(
        &m,
        &FootDimensions {
            length_m: l,
            width_m: w,
            body_mass_kg: None,
        },
    )
    .unwrap();
    for (a, b) in m.bodies().iter().zip(s.bodies()) {
        assert!((a.mass - b.mass).abs() < 1e-15);
        assert!((a.inertia_about_com - b.inertia_about_com).norm() < 1e-15);
    }
    for (a, b) in m.ligaments().iter().zip(s.ligaments()) {
        assert!((a.rest_length - b.rest_length).abs() < 1e-15);
    }
}

#[test]
fn scaled_model_has_the_requested_footprint_mass_and_inertia() {
    let m = model::builtin();
    let [l, w] = model_footprint(&m).unwrap();
    let dims = FootDimensions {
        length_m: 1.1 * l,
        width_m: 0.9 * w,
        body_mass_kg: Some(80.0),
    };
    let s = scale_to_foot(&m, &dims).unwrap();
    let [l2, w2] = model_footprint(&s).unwrap();
    assert!(
        (l2 - dims.length_m).abs() < 1e-12 && (w2 - dims.width_m).abs() < 1e-12,
        "{l2} {w2}"
    );
    let fb = s.foot_bodies().unwrap();
    let foot: f64 = [fb.talus, fb.calcaneus, fb.midfoot, fb.forefoot, fb.toes]
        .iter()
        .map(|b| s.bodies()[b.0].mass)
        .sum();
    // Winter (2009): foot 1.45 %, shank 4.65 % of body mass.
    assert!((foot - 0.0145 * 80.0).abs() < 1e-12);
    assert!((s.bodies()[fb.shank.0].mass - 0.0465 * 80.0).abs() < 1e-12);
    // Uniform scale s and mass ratio r give I' = r s^2 I (closed form).
    let k = 1.05;
    let u = scale_to_foot(
        &m,
        &FootDimensions {
            length_m: 0.0125 + k * (l - 0.0125),
            width_m: k * w,
            body_mass_kg: None,
        },
    )
    .unwrap();
    for (a, b) in m.bodies().iter().zip(u.bodies()) {
        let r = b.mass / a.mass;
        assert!((r - k * k * k).abs() < 1e-12);
        assert!((b.inertia_about_com - a.inertia_about_com * (r * k * k)).norm() < 1e-14);
    }
    for (a, b) in m.ligaments().iter().zip(u.ligaments()) {
        assert!((b.rest_length - k * a.rest_length).abs() < 1e-12);
    }
}

#[test]
fn implausible_or_invalid_measurements_are_errors() {
    let m = model::builtin();
    let bad = |l: f64, w: f64| {
        scale_to_foot(
            &m,
            &FootDimensions {
                length_m: l,
                width_m: w,
                body_mass_kg: None,
            },
        )
    };
    assert!(matches!(
        bad(250.0, 0.1),
        Err(ScaleError::Implausible { .. })
    )); // millimetres
    assert!(matches!(
        bad(-0.25, 0.1),
        Err(ScaleError::BadMeasurement { .. })
    ));
    assert!(matches!(
        bad(f64::NAN, 0.1),
        Err(ScaleError::BadMeasurement { .. })
    ));
}

#[test]
fn static_trial_recovers_a_known_uniform_scale() {
    let m = model::builtin();
    let [l, w] = model_footprint(&m).unwrap();
    let k = 1.07;
    let truth = scale_to_foot(
        &m,
        &FootDimensions {
            length_m: 0.0125 + k * (l - 0.0125),
            width_m: k * w,
            body_mass_kg: None,
        },
    )
    .unwrap();
    // The subject stands somewhere in the lab, shank tilted: distances do not care.
    let mut q = Coords::neutral();
    q[FootCoord::ShankTx] = 1.3;
    q[FootCoord::ShankRotation] = 0.4;
    q[FootCoord::ShankTilt] = 0.1;
    let mut ws = KinematicsWorkspace::new(&truth);
    ws.update(&truth, q.as_slice()).unwrap();
    let frames = 5;
    let names: Vec<String> = truth.markers().iter().map(|x| x.name.clone()).collect();
    let mut positions = Vec::new();
    for f in 0..frames {
        for (i, p) in ws.markers_in_world().iter().enumerate() {
            // A gap in one frame must not matter.
            positions.push(if f == 2 && i == 0 {
                None
            } else {
                Some([p.x, p.y, p.z])
            });
        }
    }
    let trial = MarkerTrajectories {
        names,
        rate_hz: 100.0,
        times_s: (0..frames).map(|f| f as f64 / 100.0).collect(),
        positions_m: positions,
    };
    let (scaled, report) = scale_to_static_trial(&m, &trial, None).unwrap();
    assert!(
        (report.foot_length - k).abs() < 1e-12
            && (report.foot_width - k).abs() < 1e-12
            && (report.shank - k).abs() < 1e-12,
        "{report:?}"
    );
    let mut a = KinematicsWorkspace::new(&scaled);
    a.update(&scaled, q.as_slice()).unwrap();
    for (x, y) in a.markers_in_world().iter().zip(ws.markers_in_world()) {
        assert!((x - y).norm() < 1e-12);
    }
    // A trial without DFI cannot give the foot length.
    let mut t2 = trial.clone();
    t2.names[m.marker_id("DFI").unwrap().0] = "other".into();
    assert!(matches!(
        scale_to_static_trial(&m, &t2, None),
        Err(ScaleError::MarkerMissing(_))
    ));
}

#[test]
fn ligament_length_gradient_matches_central_differences() {
    // h = 1e-6: truncation ~h^2 |L'''| < 1e-12, rounding ~eps * 0.2 m / h ~ 4e-11; tolerance 1e-8 m/rad.
    let m = model::builtin();
    let n = m.coordinate_count();
    let mut rng = StdRng::seed_from_u64(9);
    let mut ws = KinematicsWorkspace::new(&m);
    let mut grad = vec![0.0; n];
    let h = 1e-6;
    for _ in 0..100 {
        let q: Vec<f64> = m
            .coordinates()
            .iter()
            .map(|c| rng.random_range(c.range[0].max(-1.0)..=c.range[1].min(1.0)))
            .collect();
        let li = rng.random_range(0..m.ligaments().len());
        ws.update(&m, &q).unwrap();
        ws.ligament_length_gradient(&m, li, &mut grad).unwrap();
        for c in 0..n {
            let mut qp = q.clone();
            qp[c] += h;
            ws.update(&m, &qp).unwrap();
            let lp = ws.ligament_length(&m, li).unwrap();
            qp[c] -= 2.0 * h;
            ws.update(&m, &qp).unwrap();
            let lm = ws.ligament_length(&m, li).unwrap();
            assert!(
                (grad[c] - (lp - lm) / (2.0 * h)).abs() < 1e-8,
                "ligament {li} coord {c}"
            );
        }
    }
    // Geometric lengths at neutral lie within a factor 2 of table 3.2's rest lengths.
    ws.update(&m, &vec![0.0; n]).unwrap();
    for (k, l) in m.ligaments().iter().enumerate() {
        let g = ws.ligament_length(&m, k).unwrap();
        assert!(
            g > 0.5 * l.rest_length && g < 2.0 * l.rest_length,
            "{}: {g} vs {}",
            l.name,
            l.rest_length
        );
    }
}

#[test]
fn markers_for_motion_writes_the_forward_kinematics_of_each_row() {
    let m = model::builtin();
    let mot = "Coordinates\nversion=1\nnRows=3\nnColumns=4\ninDegrees=yes\nendheader\n\
               time\tankle_angle\tshank_tx\tunknown_column\n\
               0.000\t10\t0.5\t99\n0.005\t-20\t0.6\t99\n0.010\t5\t0.7\t99\n";
    let trc = markers_for_motion(&m, mot).unwrap();
    let lines: Vec<&str> = trc.lines().collect();
    assert!(lines[0].starts_with("PathFileType\t4"));
    assert!(lines[2].starts_with("200\t200\t3\t16\tm"), "{}", lines[2]);
    assert!(lines[3].starts_with("Frame#\tTime\tLM\t\t\tCCrD"));
    let rows: Vec<Vec<f64>> = lines[6..]
        .iter()
        .map(|l| l.split('\t').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 3);
    let mut ws = KinematicsWorkspace::new(&m);
    for (row, (deg, tx)) in rows.iter().zip([(10.0f64, 0.5), (-20.0, 0.6), (5.0, 0.7)]) {
        let mut q = Coords::neutral();
        q[FootCoord::AnkleAngle] = deg.to_radians();
        q[FootCoord::ShankTx] = tx;
        ws.update(&m, q.as_slice()).unwrap();
        for (k, p) in ws.markers_in_world().iter().enumerate() {
            for a in 0..3 {
                assert!((row[2 + 3 * k + a] - p[a]).abs() < 1e-15);
            }
        }
    }
    // Malformed files are errors that say where.
    assert!(matches!(
        markers_for_motion(&m, "time\tankle_angle\n0\t1\n"),
        Err(MotionError::Parse(_))
    ));
    let bad = "inDegrees=no\nendheader\ntime\tankle_angle\n0\t0.1\n0.01\tx\n";
    match markers_for_motion(&m, bad) {
        Err(MotionError::Parse(e)) => {
            assert_eq!(e.to_string(), "line 5: column 2 is not a finite number")
        }
        other => panic!("{other:?}"),
    }
    assert!(matches!(
        markers_for_motion(&m, "endheader\ntime\tfoo\n0\t1\n"),
        Err(MotionError::NoCoordinates)
    ));
}
