//! The 15-DOF variant (issue 20 item 3): its geometry is the 8-DOF model's,
//! each joint's coordinates are its Cardan angles (identity, property
//! test), the talus' unseen turn moves no marker (the statement the
//! estimator's prior answers, checked), and MO and AMP estimates from
//! noise-free markers recover the marked segments' poses and the joint
//! angles of docs/method.md 7 within 1 deg. FK against OpenSim 4.6 on the
//! exported file is in `model_opensim.rs`.

use nalgebra::{Isometry3, Rotation3, Unit, UnitQuaternion, Vector3};
use podokin::contact::{evaluate, ContactEllipsoid, ContactModel, ContactPlate, ContactWorkspace, PlatePose};
use podokin::estimator::{Estimator, FrameObservation, MarkerSet, Weights, DEFAULT_PRIOR_WEIGHT};
use podokin::model::{self, cardan_zxy_from_rotation, joint_angles, FootJoint, KinematicsWorkspace, Model};
use podokin::recording::PressureGrid;
use proptest::prelude::*;
use rand::{Rng, SeedableRng};

fn pose_at(model: &Model, q: &[f64]) -> KinematicsWorkspace {
    let mut ws = KinematicsWorkspace::new(model);
    ws.update(model, q).unwrap();
    ws
}

/// A standing shank placement (as estimator_recovery's) and random foot
/// angles of up to `amplitude` rad, within the bounds.
fn random_pose(model: &Model, rng: &mut rand::rngs::StdRng, amplitude: f64) -> Vec<f64> {
    let mut q = model.default_coordinates();
    q[3] = 0.12;
    q[5] = 0.16;
    let (lo, hi) = (model.lower_bounds(), model.upper_bounds());
    for j in 6..q.len() {
        let v = if amplitude > 0.0 { rng.random_range(-amplitude..amplitude) } else { 0.0 };
        q[j] = v.clamp(lo[j] + 1e-3, hi[j] - 1e-3);
    }
    for j in 0..3 {
        q[j] = rng.random_range(-0.05..0.05);
    }
    q
}

#[test]
fn the_variant_has_the_8dof_geometry_and_21_coordinates() {
    let (m15, m8) = (model::builtin_15dof(), model::builtin());
    assert_eq!(m15.coordinate_count(), 21);
    let names: Vec<&str> = m15.coordinates().iter().skip(6).map(|c| c.name.as_str()).collect();
    assert_eq!(&names[..3], ["ankle_dorsiflexion", "ankle_inversion", "ankle_adduction"]);
    assert_eq!(&names[12..], ["mtp_dorsiflexion", "mtp_inversion", "mtp_adduction"]);
    let (a, b) = (pose_at(&m15, &m15.default_coordinates()), pose_at(&m8, &m8.default_coordinates()));
    for (p, q) in a.markers_in_world().iter().zip(b.markers_in_world()) {
        assert!((p - q).norm() < 1e-15);
    }
    assert_eq!(m15.markers(), m8.markers());
    assert_eq!(m15.ligaments(), m8.ligaments());
    // Left: the mirror of the right, anatomical signs kept (dorsiflexion
    // lifts the toes on both feet).
    let left = model::builtin_15dof_for_side(podokin::recording::Side::L);
    let mut q = left.default_coordinates();
    let flex = left.coordinates().iter().position(|c| c.name == "ankle_dorsiflexion").unwrap();
    q[flex] = 0.2;
    let toes = left.body_id("toes").unwrap();
    let (up, flat) = (pose_at(&left, &q), pose_at(&left, &left.default_coordinates()));
    assert!(up.body_to_world(toes).unwrap().translation.y > flat.body_to_world(toes).unwrap().translation.y + 0.01);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, .. ProptestConfig::default() })]
    /// Each joint's coordinates are the z-x-y Cardan angles of its child
    /// relative to its parent (both lab-aligned at zero coordinates).
    #[test]
    fn joint_coordinates_are_the_cardan_angles(seed in 0u64..u64::MAX) {
        let m = model::builtin_15dof();
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let q = random_pose(&m, &mut rng, 0.3);
        let ws = pose_at(&m, &q);
        let fb = m.foot_bodies().unwrap();
        let chain = [fb.shank, fb.talus, fb.calcaneus, fb.midfoot, fb.forefoot, fb.toes];
        for (k, pair) in chain.windows(2).enumerate() {
            let rel = ws.body_to_world(pair[0]).unwrap().rotation.inverse() * ws.body_to_world(pair[1]).unwrap().rotation;
            let (a, b, c) = cardan_zxy_from_rotation(rel.to_rotation_matrix().matrix());
            let want = &q[6 + 3 * k..9 + 3 * k];
            prop_assert!((a - want[0]).abs() < 1e-12 && (b - want[1]).abs() < 1e-12 && (c - want[2]).abs() < 1e-12, "joint {k}: {:?} vs {want:?}", (a, b, c));
        }
    }
}

/// The talus turned by `delta` about the line through the ankle and
/// subtalar centres, the subtalar joint turned back: new coordinates.
fn turn_talus(m: &Model, q: &[f64], delta: f64) -> Vec<f64> {
    let ws = pose_at(m, q);
    let fb = m.foot_bodies().unwrap();
    let (shank, talus, calc) = (ws.body_to_world(fb.shank).unwrap(), ws.body_to_world(fb.talus).unwrap(), ws.body_to_world(fb.calcaneus).unwrap());
    let line = Unit::new_normalize(calc.translation.vector - talus.translation.vector);
    let turned = UnitQuaternion::from_axis_angle(&line, delta) * talus.rotation;
    let cardan = |r: UnitQuaternion<f64>| cardan_zxy_from_rotation(r.to_rotation_matrix().matrix());
    let (a, b, c) = cardan(shank.rotation.inverse() * turned);
    let (d, e, f) = cardan(turned.inverse() * calc.rotation);
    let mut out = q.to_vec();
    out[6..12].copy_from_slice(&[a, b, c, d, e, f]);
    out
}

#[test]
fn turning_the_talus_about_the_ankle_subtalar_line_moves_no_marker() {
    let m = model::builtin_15dof();
    let mut rng = rand::rngs::StdRng::seed_from_u64(15);
    for _ in 0..20 {
        let q = random_pose(&m, &mut rng, 0.2);
        let turned = turn_talus(&m, &q, rng.random_range(-0.2..0.2));
        let moved: f64 = turned[6..12].iter().zip(&q[6..12]).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(moved > 1e-3, "the coordinates changed ({moved} rad)");
        let (a, b) = (pose_at(&m, &q), pose_at(&m, &turned));
        for (p, r) in a.markers_in_world().iter().zip(b.markers_in_world()) {
            assert!((p - r).norm() < 1e-12, "a marker moved {:e} m", (p - r).norm());
        }
    }
}

/// Worst position (m) and rotation (rad) difference of the marked bodies
/// (all but the talus), and of the three joint angles (rad), between two poses.
fn marked_errors(m: &Model, a: &KinematicsWorkspace, b: &KinematicsWorkspace) -> (f64, f64, f64) {
    let fb = m.foot_bodies().unwrap();
    let (mut pos, mut rot) = (0.0f64, 0.0f64);
    for body in [fb.shank, fb.calcaneus, fb.midfoot, fb.forefoot, fb.toes] {
        let (x, y): (&Isometry3<f64>, &Isometry3<f64>) = (a.body_to_world(body).unwrap(), b.body_to_world(body).unwrap());
        pos = pos.max((x.translation.vector - y.translation.vector).norm());
        rot = rot.max(x.rotation.angle_to(&y.rotation));
    }
    let mut angle = 0.0f64;
    for joint in FootJoint::ALL {
        let (p, q) = (joint_angles(m, a, joint).unwrap(), joint_angles(m, b, joint).unwrap());
        angle = angle.max((p.sagittal - q.sagittal).abs()).max((p.coronal - q.coronal).abs()).max((p.transverse - q.transverse).abs());
    }
    (pos, rot, angle)
}

/// Four ellipsoids on the contact bodies, sunk 4-7 mm into a plate at `q`
/// (the solver test's inverse crime: the pressure comes from the same model).
fn contact_at(m: &Model, q: &[f64]) -> (ContactModel, ContactPlate) {
    let ws = pose_at(m, q);
    let ellipsoids = m
        .contact_slots()
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let pose = ws.body_to_world(s.body).unwrap();
            ContactEllipsoid {
                region: s.region.into(),
                body: s.body.into(),
                centre_in_body_m: s.initial_centre_in_body.coords,
                axes_in_body: Rotation3::identity(),
                semi_axes_m: Vector3::new(0.03, 0.015, 0.025),
                stiffness_pa_per_m: 3e7,
            }
            .sunk_below(pose, 0.0, 0.004 + 0.001 * i as f64)
        })
        .collect();
    let grid = PressureGrid { rows: 64, cols: 64, row_pitch_m: 0.00762, col_pitch_m: 0.00508, first_cell: (0, 0), active: vec![true; 4096] };
    (ContactModel { ellipsoids, damping_s_per_m: 0.0 }, ContactPlate::new(&grid, PlatePose::default()).unwrap())
}

/// MO (all 16 markers) and AMP (the same plus pressure) with the default
/// prior weight, from noise-free markers of random 15-DOF poses, started
/// at the neutral foot: the marked segments' poses and the joint angles
/// come back within 1 deg under MO (the goal); the raw talocrural and
/// subtalar coordinates need not (the talus' turn is the prior's choice:
/// measured 3.6-6.4 deg off).
#[test]
fn mo_and_amp_recover_the_marked_segments_and_joint_angles() {
    let m = model::builtin_15dof();
    let mut rng = rand::rngs::StdRng::seed_from_u64(2015);
    let reference = random_pose(&m, &mut rng, 0.0);
    let (contact, plate) = contact_at(&m, &reference);
    for (set, weights) in [
        (MarkerSet::Mo, Weights { pressure: 0.0, markers: 1.0, force: 0.0, prior: DEFAULT_PRIOR_WEIGHT }),
        (MarkerSet::Amp, Weights { pressure: 0.6, markers: 0.4, force: 0.0, prior: DEFAULT_PRIOR_WEIGHT }),
    ] {
        let est = Estimator::new(&m, &contact, &plate, 0.0, set, weights, 1e4, 800.0).unwrap();
        let mut ws = est.workspace();
        let (mut worst, mut talus_raw) = ((0.0f64, 0.0f64, 0.0f64), 0.0f64);
        for _ in 0..6 {
            let truth = random_pose(&m, &mut rng, 0.12);
            let at_truth = pose_at(&m, &truth);
            let markers: Vec<_> = at_truth.markers_in_world().iter().map(|p| Some(p.coords)).collect();
            let mut cws = ContactWorkspace::new(&contact, &plate, m.bodies().len());
            evaluate(&contact, &plate, at_truth.body_poses(), 0.0, None, &mut cws).unwrap();
            let pressure = cws.pressure_pa().to_vec();
            let obs = FrameObservation { pressure_pa: (set == MarkerSet::Amp).then_some(&pressure[..]), markers_m: &markers, vertical_force_n: None };
            let mut start = truth.clone();
            start[6..].iter_mut().for_each(|v| *v = 0.0);
            let r = est.solve_frame(&obs, &start, &weights, &[], &mut ws).unwrap();
            let (pos, rot, angle) = marked_errors(&m, &pose_at(&m, &r.q), &at_truth);
            worst = (worst.0.max(pos), worst.1.max(rot), worst.2.max(angle));
            talus_raw = talus_raw.max(r.q[6..12].iter().zip(&truth[6..12]).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max));
        }
        println!(
            "{set:?} 15-DOF: marked segments within {:.2} mm / {:.3} deg, joint angles within {:.3} deg; raw ankle/subtalar coordinates off by up to {:.2} deg",
            worst.0 * 1e3,
            worst.1.to_degrees(),
            worst.2.to_degrees(),
            talus_raw.to_degrees()
        );
        // The prior (weight 0.01) biases towards neutral, more under AMP,
        // where the markers weigh 0.4 instead of 1. Measured on seeds 1, 7,
        // 99 and 2015: MO joint angles within 0.40-0.48 deg, AMP within
        // 0.79-0.96 deg. The goal (1 deg) is asserted for MO; AMP, which the
        // issue asks only to run, gets 1.5 deg.
        let bound = if set == MarkerSet::Mo { 1.0 } else { 1.5 };
        assert!(worst.1.to_degrees() < bound && worst.2.to_degrees() < bound && worst.0 < 2e-3, "{set:?}: {worst:?}");
    }
}

/// A synthetic 15-DOF stance (40 frames, every foot coordinate a smooth
/// swing of up to 0.12 rad, the shank rolling forward), noise-free markers,
/// tracked with MO the way trials are (`estimate_stance`: the first frame
/// from the neutral foot placed on the shank markers, then warm starts):
/// every frame converges; from the second frame on the marked segments and
/// the joint angles stay within the goal's 1 deg of the truth (measured
/// 0.29 deg); the first, solved with the stronger first-frame prior, within
/// 2.5 deg (measured 1.76).
#[test]
fn mo_tracks_a_synthetic_15dof_stance() {
    use podokin::estimator::{estimate_stance, TrackingOptions};
    let m = model::builtin_15dof();
    let mut rng = rand::rngs::StdRng::seed_from_u64(1515);
    let (amp, phase): (Vec<f64>, Vec<f64>) = (0..15).map(|_| (rng.random_range(0.02..0.12), rng.random_range(0.0..6.28))).unzip();
    let frames: Vec<Vec<f64>> = (0..40)
        .map(|i| {
            let t = i as f64 / 39.0;
            let mut q = random_pose(&m, &mut rand::rngs::StdRng::seed_from_u64(0), 0.0);
            q[0] = -0.3 + 0.6 * t; // the shank rolls over the foot
            q[3] += 0.2 * t;
            for k in 0..15 {
                q[6 + k] = amp[k] * (std::f64::consts::PI * t + phase[k]).sin();
            }
            q
        })
        .collect();
    let markers: Vec<Vec<_>> = frames.iter().map(|q| pose_at(&m, q).markers_in_world().iter().map(|p| Some(p.coords)).collect()).collect();
    let obs: Vec<FrameObservation> = markers.iter().map(|mk| FrameObservation { pressure_pa: None, markers_m: mk, vertical_force_n: None }).collect();
    let (contact, plate) = contact_at(&m, &frames[0]);
    let w = Weights::for_set(MarkerSet::Mo, false, DEFAULT_PRIOR_WEIGHT);
    let est = Estimator::new(&m, &contact, &plate, 0.0, MarkerSet::Mo, w, 1e4, 800.0).unwrap();
    let out = estimate_stance(&est, &obs, &w, &TrackingOptions::default()).unwrap();
    let mut worst = (0.0f64, 0.0f64, 0.0f64);
    for (r, truth) in out.iter().zip(&frames) {
        assert!(r.converged);
        let (pos, rot, angle) = marked_errors(&m, &pose_at(&m, &r.q), &pose_at(&m, truth));
        if std::ptr::eq(r, &out[0]) {
            // The first frame is solved with the ten times stronger
            // first-frame prior (FIRST_FRAME_PRIOR_WEIGHT), which places
            // the foot from neutral: measured 1.76 deg.
            println!("MO 15-DOF stance, first frame: marked segments within {:.3} deg, joint angles within {:.3} deg", rot.to_degrees(), angle.to_degrees());
            assert!(rot.to_degrees() < 2.5 && angle.to_degrees() < 2.5 && pos < 2e-3);
            continue;
        }
        worst = (worst.0.max(pos), worst.1.max(rot), worst.2.max(angle));
    }
    println!("MO over frames 2-40 of a 15-DOF stance: marked segments within {:.2} mm / {:.3} deg, joint angles within {:.3} deg", worst.0 * 1e3, worst.1.to_degrees(), worst.2.to_degrees());
    assert!(worst.1.to_degrees() < 1.0 && worst.2.to_degrees() < 1.0 && worst.0 < 2e-3, "{worst:?}");
}
