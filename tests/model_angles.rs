//! Joint angles and rotation identities (property tests) of the foot model.

use nalgebra::{Matrix3, Vector3};
use podokin::model::{
    self, cardan_zxy_from_rotation, joint_angles, rotation_from_cardan_zxy, Coords, FootCoord,
    FootJoint, KinematicsWorkspace, Model,
};
use proptest::prelude::*;

fn angles(model: &Model, q: &Coords) -> Vec<[f64; 3]> {
    let mut ws = KinematicsWorkspace::new(model);
    ws.update(model, q.as_slice()).unwrap();
    FootJoint::ALL
        .iter()
        .map(|j| {
            let a = joint_angles(model, &ws, *j).unwrap();
            [a.sagittal, a.coronal, a.transverse]
        })
        .collect()
}

fn foot_pose() -> impl Strategy<Value = Coords> {
    (
        prop::array::uniform6(-1.0f64..1.0),
        prop::array::uniform8(-0.3f64..0.3),
    )
        .prop_map(|(s, f)| {
            let mut q = Coords::neutral();
            q.0[..6].copy_from_slice(&s);
            q.0[6..].copy_from_slice(&f);
            q
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, .. ProptestConfig::default() })]

    #[test]
    fn cardan_round_trip(a in -3.1f64..3.1, b in -1.5f64..1.5, c in -3.1f64..3.1) {
        let r = rotation_from_cardan_zxy(a, b, c);
        let (a2, b2, c2) = cardan_zxy_from_rotation(&r);
        prop_assert!((a - a2).abs() < 1e-9 && (b - b2).abs() < 1e-9 && (c - c2).abs() < 1e-9);
        prop_assert!((rotation_from_cardan_zxy(a2, b2, c2) - r).norm() < 1e-12);
    }

    #[test]
    fn body_rotations_are_proper_and_rigid(q in foot_pose()) {
        let m = model::builtin();
        let mut ws = KinematicsWorkspace::new(&m);
        ws.update(&m, q.as_slice()).unwrap();
        for x in ws.body_poses() {
            let r: Matrix3<f64> = *x.rotation.to_rotation_matrix().matrix();
            prop_assert!((r.transpose() * r - Matrix3::identity()).norm() < 1e-12);
            prop_assert!((r.determinant() - 1.0).abs() < 1e-12);
        }
        // Distances between markers on one body do not change with q.
        let mut ws0 = KinematicsWorkspace::new(&m);
        ws0.update(&m, Coords::neutral().as_slice()).unwrap();
        for (i, a) in m.markers().iter().enumerate() {
            for (k, b) in m.markers().iter().enumerate().skip(i + 1) {
                if a.body == b.body {
                    let d = (ws.markers_in_world()[i] - ws.markers_in_world()[k]).norm();
                    let d0 = (ws0.markers_in_world()[i] - ws0.markers_in_world()[k]).norm();
                    prop_assert!((d - d0).abs() < 1e-12);
                }
            }
        }
    }

    #[test]
    fn left_and_right_feet_report_the_same_angles(q in foot_pose()) {
        let right = model::builtin();
        let left = right.mirrored();
        let (ar, al) = (angles(&right, &q), angles(&left, &q));
        for (r, l) in ar.iter().zip(al.iter()) {
            for p in 0..3 {
                prop_assert!((r[p] - l[p]).abs() < 1e-12, "{:?} vs {:?}", ar, al);
            }
        }
    }

    #[test]
    fn left_foot_markers_are_the_mirror_image(q in foot_pose()) {
        // With the shank's lab translation tz and its list/rotation mirrored
        // too, the left model's markers are the right one's with z -> -z.
        let right = model::builtin();
        let left = right.mirrored();
        let mut ql = q;
        ql[FootCoord::ShankTz] = -q[FootCoord::ShankTz];
        let (mut wr, mut wl) = (KinematicsWorkspace::new(&right), KinematicsWorkspace::new(&left));
        wr.update(&right, q.as_slice()).unwrap();
        wl.update(&left, ql.as_slice()).unwrap();
        for (a, b) in wr.markers_in_world().iter().zip(wl.markers_in_world()) {
            prop_assert!((a.x - b.x).abs() < 1e-12 && (a.y - b.y).abs() < 1e-12 && (a.z + b.z).abs() < 1e-12);
        }
    }

    #[test]
    fn angles_are_independent_of_the_shank_pose(q in foot_pose(), s in prop::array::uniform6(-1.0f64..1.0)) {
        let m = model::builtin();
        let mut q2 = q;
        q2.0[..6].copy_from_slice(&s);
        let (a, b) = (angles(&m, &q), angles(&m, &q2));
        for (x, y) in a.iter().zip(b.iter()) {
            for p in 0..3 {
                prop_assert!((x[p] - y[p]).abs() < 1e-12);
            }
        }
    }
}

#[test]
fn neutral_pose_has_zero_angles() {
    for m in [model::builtin(), model::builtin().mirrored()] {
        for a in angles(&m, &Coords::neutral()) {
            assert!(a.iter().all(|v| v.abs() < 1e-15));
        }
    }
}

#[test]
fn small_ankle_rotation_gives_the_axis_components_with_anatomical_signs() {
    // A rotation t about unit axis a is, to first order, Cardan angles
    // (t a_z, t a_x, t a_y) about z, x, y; the right foot's signs then are
    // sagittal = -t a_z (dorsiflexion negative), coronal = -t a_x, transverse = -t a_y.
    let ax = Vector3::new(-0.193935152102268, -0.207695362307688, 0.958776195602993);
    let t = 1e-5;
    let mut q = Coords::neutral();
    q[FootCoord::AnkleAngle] = t;
    for m in [model::builtin(), model::builtin().mirrored()] {
        let a = angles(&m, &q)[0];
        // The left foot is mirrored: its coronal and transverse components
        // come out anatomically identical to the right's.
        let expect = [-t * ax.z, -t * ax.x, -t * ax.y];
        for p in 0..3 {
            assert!((a[p] - expect[p]).abs() < 1e-9, "{a:?} vs {expect:?}");
        }
        assert!(
            a[0] < 0.0,
            "ankle_angle + is dorsiflexion: sagittal must be negative"
        );
    }
    // Subtalar + is eversion-abduction (KUL axis): coronal > 0, transverse > 0.
    let mut q = Coords::neutral();
    q[FootCoord::SubtalarAngle] = 0.1;
    let a = angles(&model::builtin(), &q)[0];
    assert!(a[1] > 0.0 && a[2] > 0.0, "{a:?}");
}
