//! Forward kinematics and Jacobians of the foot model.
//!
//! Finite-difference tolerance: central differences with step h = 1e-5
//! (rad or m) have truncation error ~ h^2/6 |x'''| <= 2e-11 m (lever arms and
//! their derivatives are < 1 m here) and rounding error ~ eps |x| / h
//! ~ 2e-16 * 2 m / 1e-5 = 4e-11 m; 1e-8 (m per rad or m per m) is well
//! above both and far below any real Jacobian error (a wrong axis or lever
//! gives errors of order 1e-3 and more).

use nalgebra::{
    Isometry3, Matrix3, Matrix3xX, Point3, Translation3, UnitQuaternion, UnitVector3, Vector3,
};
use podokin::model::{
    self, AxisKind, Body, BodyId, CoordId, Coordinate, Coords, FootCoord, Joint, JointAxis,
    KinematicsWorkspace, Marker, Model, ModelParts,
};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

const H: f64 = 1e-5;
const TOL: f64 = 1e-8;

/// A random pose within the coordinate ranges (translations within +-1 m so
/// rounding stays small).
fn random_q(model: &Model, rng: &mut StdRng) -> Vec<f64> {
    model
        .coordinates()
        .iter()
        .map(|c| {
            let (lo, hi) = match c.kind {
                AxisKind::Translation => (c.range[0].max(-1.0), c.range[1].min(1.0)),
                AxisKind::Rotation => (c.range[0], c.range[1]),
            };
            rng.random_range(lo..=hi)
        })
        .collect()
}

fn fd_marker_jacobian(model: &Model, q: &[f64]) -> Vec<Vec<Vector3<f64>>> {
    let mut ws = KinematicsWorkspace::new(model);
    let mut cols = Vec::new();
    for c in 0..q.len() {
        let mut qp = q.to_vec();
        qp[c] += H;
        ws.update(model, &qp).unwrap();
        let plus: Vec<_> = ws.markers_in_world().to_vec();
        qp[c] -= 2.0 * H;
        ws.update(model, &qp).unwrap();
        let minus: Vec<_> = ws.markers_in_world().to_vec();
        cols.push(
            plus.iter()
                .zip(minus.iter())
                .map(|(p, m)| (p - m) / (2.0 * H))
                .collect(),
        );
    }
    cols
}

#[test]
fn builtin_model_has_the_documented_layout() {
    let m = model::builtin();
    assert_eq!(m.bodies().len(), 6);
    let names: Vec<_> = m.bodies().iter().map(|b| b.name.as_str()).collect();
    assert_eq!(
        names,
        ["shank", "talus", "calcaneus", "midfoot", "forefoot", "toes"]
    );
    assert!(m.has_standard_coordinates());
    let markers: Vec<_> = m.markers().iter().map(|x| x.name.as_str()).collect();
    for n in [
        "LM", "CCrD", "CCaD", "Cu", "Na", "CM", "BMTII", "CMTII", "CMTI", "CMTV", "LDFI", "DFI",
        "EPILB", "CrDOB", "CaVOB", "CaDOB",
    ] {
        assert!(markers.contains(&n), "missing marker {n}");
    }
    assert_eq!(markers.len(), 16);
    let lm = m.marker_id("LM").unwrap();
    assert_eq!(m.markers()[lm.0].body, m.body_id("shank").unwrap());
    assert_eq!(m.ligaments().len(), 36);
    assert_eq!(m.contact_slots().len(), 4);
    assert!(m.foot_bodies().is_some());
    // Every range contains the neutral pose, so zero is feasible for the estimator.
    for c in m.coordinates() {
        assert!(c.range[0] < 0.0 && c.range[1] > 0.0, "{}", c.name);
    }
    // Inertias positive definite and obey the triangle inequality (physical).
    for b in m.bodies() {
        let d = b.inertia_about_com.diagonal();
        assert!(d.min() > 0.0);
        assert!(d[0] + d[1] >= d[2] && d[1] + d[2] >= d[0] && d[0] + d[2] >= d[1]);
    }
    // Neutral pose: standing, sole near the floor (lowest marker a few cm up).
    let mut ws = KinematicsWorkspace::new(&m);
    ws.update(&m, Coords::neutral().as_slice()).unwrap();
    let lowest = ws
        .markers_in_world()
        .iter()
        .map(|p| p.y)
        .fold(f64::INFINITY, f64::min);
    assert!(lowest > 0.0 && lowest < 0.04, "lowest marker at {lowest}");
}

#[test]
fn marker_jacobian_matches_central_differences_at_100_poses() {
    for model in [model::builtin(), model::builtin().mirrored()] {
        let mut rng = StdRng::seed_from_u64(4);
        let mut ws = KinematicsWorkspace::new(&model);
        for _ in 0..100 {
            let q = random_q(&model, &mut rng);
            ws.update(&model, &q).unwrap();
            let jac = ws.update_marker_jacobian(&model).clone();
            let fd = fd_marker_jacobian(&model, &q);
            for (c, col) in fd.iter().enumerate() {
                for (m, v) in col.iter().enumerate() {
                    for r in 0..3 {
                        let e = (jac[(3 * m + r, c)] - v[r]).abs();
                        assert!(
                            e < TOL,
                            "marker {m} coord {c} row {r}: {} vs {}",
                            jac[(3 * m + r, c)],
                            v[r]
                        );
                    }
                }
            }
        }
    }
}

fn rotation_vector(r: &UnitQuaternion<f64>) -> Vector3<f64> {
    r.scaled_axis()
}

#[test]
fn point_and_body_jacobians_match_central_differences_at_100_poses() {
    let model = model::builtin();
    let mut rng = StdRng::seed_from_u64(41);
    let mut ws = KinematicsWorkspace::new(&model);
    let mut fd_ws = KinematicsWorkspace::new(&model);
    let n = model.coordinate_count();
    let (mut jp, mut ja, mut jl) = (
        Matrix3xX::zeros(n),
        Matrix3xX::zeros(n),
        Matrix3xX::zeros(n),
    );
    for _ in 0..100 {
        let q = random_q(&model, &mut rng);
        let b = BodyId(rng.random_range(0..model.bodies().len()));
        let pt = Point3::new(
            rng.random_range(-0.1..0.1),
            rng.random_range(-0.1..0.1),
            rng.random_range(-0.1..0.1),
        );
        ws.update(&model, &q).unwrap();
        ws.point_jacobian(&model, b, &pt, &mut jp).unwrap();
        ws.body_jacobian(&model, b, &pt, &mut ja, &mut jl).unwrap();
        for c in 0..n {
            let mut qp = q.clone();
            qp[c] += H;
            fd_ws.update(&model, &qp).unwrap();
            let (xp, rp) = (
                fd_ws.point_in_world(b, &pt).unwrap(),
                fd_ws.body_to_world(b).unwrap().rotation,
            );
            qp[c] -= 2.0 * H;
            fd_ws.update(&model, &qp).unwrap();
            let (xm, rm) = (
                fd_ws.point_in_world(b, &pt).unwrap(),
                fd_ws.body_to_world(b).unwrap().rotation,
            );
            let v = (xp - xm) / (2.0 * H);
            // World angular velocity: R' R^T ~ log(R(q+h) R(q-h)^T) / 2h.
            let w = rotation_vector(&(rp * rm.inverse())) / (2.0 * H);
            assert!(
                (jp.column(c) - v).norm() < TOL,
                "point jac body {b:?} coord {c}"
            );
            assert!(
                (jl.column(c) - v).norm() < TOL,
                "linear jac body {b:?} coord {c}"
            );
            assert!(
                (ja.column(c) - w).norm() < TOL,
                "angular jac body {b:?} coord {c}: {} vs {}",
                ja.column(c),
                w
            );
            assert_eq!(
                model.coordinate_moves_body(CoordId(c), b),
                ja.column(c).norm() + jl.column(c).norm() > 0.0
            );
        }
    }
}

fn one_body_model(joint: Joint, coords: Vec<Coordinate>, marker: Point3<f64>) -> Model {
    Model::new(ModelParts {
        name: "test".into(),
        side: None,
        bodies: vec![Body {
            name: "b".into(),
            mass: 1.0,
            com_in_body: Vector3::zeros(),
            inertia_about_com: Matrix3::identity(),
        }],
        joints: vec![joint],
        coordinates: coords,
        markers: vec![Marker {
            name: "m".into(),
            body: BodyId(0),
            position_in_body: marker,
        }],
        ligaments: vec![],
        contact_slots: vec![],
    })
    .unwrap()
}

fn rot_coord(name: &str) -> Coordinate {
    Coordinate {
        name: name.into(),
        kind: AxisKind::Rotation,
        range: [-3.0, 3.0],
        default: 0.0,
        source: "test".into(),
        gait_range: None,
    }
}

fn axis(kind: AxisKind, v: [f64; 3], c: usize) -> JointAxis {
    JointAxis {
        kind,
        axis: UnitVector3::new_normalize(Vector3::from(v)),
        coord: Some(CoordId(c)),
        scale: 1.0,
        offset: 0.0,
    }
}

#[test]
fn pure_rotation_pin_joint_by_hand() {
    // Pin about z, joint frame 1 m along x in the ground, marker 0.5 m along
    // the body's x: at q = 90 deg the marker is at (1, 0.5, 0) and its
    // velocity per unit q is z x (0, 0.5, 0) = (-0.5, 0, 0).
    let joint = Joint {
        name: "pin".into(),
        parent: None,
        child: BodyId(0),
        frame_in_parent: Isometry3::translation(1.0, 0.0, 0.0),
        frame_in_child: Isometry3::identity(),
        rotations: vec![axis(AxisKind::Rotation, [0.0, 0.0, 1.0], 0)],
        translations: vec![],
    };
    let m = one_body_model(joint, vec![rot_coord("q")], Point3::new(0.5, 0.0, 0.0));
    let mut ws = KinematicsWorkspace::new(&m);
    ws.update(&m, &[std::f64::consts::FRAC_PI_2]).unwrap();
    let p = ws.markers_in_world()[0];
    assert!((p - Point3::new(1.0, 0.5, 0.0)).norm() < 1e-15);
    let j = ws.update_marker_jacobian(&m);
    assert!((j[(0, 0)] + 0.5).abs() < 1e-15 && j[(1, 0)].abs() < 1e-15 && j[(2, 0)].abs() < 1e-15);
}

#[test]
fn body_fixed_rotations_and_parent_frame_translation_by_hand() {
    // Rotations x then (new) y, translation along the parent's x; child frame
    // offset (0, 0.1, 0): q = (90 deg, 90 deg, 2 m).
    // Rx(90) Ry(90) maps body x -> (0, 1, 0), body y -> (0, 0, 1), body z -> (1, 0, 0).
    let joint = Joint {
        name: "custom".into(),
        parent: None,
        child: BodyId(0),
        frame_in_parent: Isometry3::identity(),
        frame_in_child: Isometry3::translation(0.0, 0.1, 0.0),
        rotations: vec![
            axis(AxisKind::Rotation, [1.0, 0.0, 0.0], 0),
            axis(AxisKind::Rotation, [0.0, 1.0, 0.0], 1),
        ],
        translations: vec![axis(AxisKind::Translation, [1.0, 0.0, 0.0], 2)],
    };
    let coords = vec![
        rot_coord("a"),
        rot_coord("b"),
        Coordinate {
            name: "t".into(),
            kind: AxisKind::Translation,
            range: [-3.0, 3.0],
            default: 0.0,
            source: "test".into(),
            gait_range: None,
        },
    ];
    // Marker at body point (0.2, 0.1, 0.3): relative to the joint's M frame it is (0.2, 0, 0.3).
    let m = one_body_model(joint, coords, Point3::new(0.2, 0.1, 0.3));
    let mut ws = KinematicsWorkspace::new(&m);
    let h = std::f64::consts::FRAC_PI_2;
    ws.update(&m, &[h, h, 2.0]).unwrap();
    // world = (2, 0, 0) + 0.2 * (0, 1, 0) + 0.3 * (1, 0, 0) = (2.3, 0.2, 0)
    let p = ws.markers_in_world()[0];
    assert!((p - Point3::new(2.3, 0.2, 0.0)).norm() < 1e-14, "{p}");
}

/// Rodrigues' formula, written independently of nalgebra's quaternions.
fn rodrigues(axis: Vector3<f64>, angle: f64) -> Matrix3<f64> {
    let a = axis.normalize();
    let k = Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0);
    Matrix3::identity() + angle.sin() * k + (1.0 - angle.cos()) * k * k
}

#[test]
fn known_pose_of_the_builtin_model_by_hand() {
    let m = model::builtin();
    let mut ws = KinematicsWorkspace::new(&m);
    let mut q = Coords::neutral();
    q[FootCoord::AnkleAngle] = 0.3;
    q[FootCoord::ShankTx] = 0.5;
    ws.update(&m, q.as_slice()).unwrap();
    // Data from builtin_foot.json: knee 0.479 m up, ankle 0.415 below the
    // knee, subtalar offset and CCrD in the calcaneus frame.
    let ankle = Vector3::new(0.5, 0.479 - 0.415, 0.0);
    let subtalar = Vector3::new(0.010347, -0.0316303, 0.00134647);
    let ccrd = Vector3::new(-0.0742745, 0.0105866, 0.00416444);
    let ax = Vector3::new(-0.193935152102268, -0.207695362307688, 0.958776195602993);
    let expect = ankle + rodrigues(ax, 0.3) * (subtalar + ccrd);
    let got = ws.marker_in_world(m.marker_id("CCrD").unwrap()).unwrap();
    assert!((got.coords - expect).norm() < 1e-12, "{got} vs {expect}");
    // LM rides on the shank: unaffected by the ankle.
    let lm = ws.marker_in_world(m.marker_id("LM").unwrap()).unwrap();
    let lm_expect = Vector3::new(0.5, 0.479, 0.0) + Vector3::new(-0.00743164, -0.412487, 0.05851);
    assert!((lm.coords - lm_expect).norm() < 1e-12);
}

#[test]
fn wrong_inputs_are_errors_not_panics() {
    let m = model::builtin();
    let mut ws = KinematicsWorkspace::new(&m);
    assert!(ws.update(&m, &[0.0; 3]).is_err());
    let mut q = [0.0; 14];
    q[3] = f64::NAN;
    assert!(ws.update(&m, &q).is_err());
    assert!(ws.body_to_world(BodyId(99)).is_err());
    let mut j = Matrix3xX::zeros(2); // wrong shape: resized, not a panic
    ws.update(&m, &[0.0; 14]).unwrap();
    ws.point_jacobian(&m, BodyId(2), &Point3::origin(), &mut j)
        .unwrap();
    assert_eq!(j.ncols(), 14);
    assert!(ws
        .point_jacobian(&m, BodyId(42), &Point3::origin(), &mut j)
        .is_err());
    let _ = Translation3::new(0.0, 0.0, 0.0);
}
