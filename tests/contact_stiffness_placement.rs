//! Stiffness fit (appendix A.2) and ellipsoid placement (appendix A.1) on
//! a synthetic four-ellipsoid sole: known truths are recovered.

use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};
use podokin::contact::stiffness::evenly_spaced_frames;
use podokin::contact::{
    evaluate, fit_stiffnesses, place_ellipsoids, BodyIndex, ContactEllipsoid, ContactModel,
    ContactPlate, ContactWorkspace, PlacementOptions, PlatePose, Region, StiffnessFrame,
    DEFAULT_STIFFNESS_PA_PER_M,
};
use podokin::recording::PressureGrid;

/// RSscan footscan grid: 64 x 64 sensors of 7.62 mm x 5.08 mm (docs/method.md 2).
fn plate() -> ContactPlate {
    let grid = PressureGrid {
        rows: 64,
        cols: 64,
        row_pitch_m: 0.00762,
        col_pitch_m: 0.00508,
        first_cell: (0, 0),
        active: vec![true; 4096],
    };
    ContactPlate::new(&grid, PlatePose::default()).unwrap()
}

/// Heel, midfoot, forefoot and toe ellipsoids, one per body, the bodies
/// lined up along the plate's rows (lab x).
fn sole(k: [f64; 4]) -> ContactModel {
    let spec = [
        (
            Region::Calcaneus,
            Vector3::new(0.035, 0.03, 0.025),
            Rotation3::from_euler_angles(0.0, 0.1, 0.0),
        ),
        (
            Region::Midfoot,
            Vector3::new(0.04, 0.025, 0.02),
            Rotation3::from_euler_angles(0.05, -0.2, 0.0),
        ),
        (
            Region::Forefoot,
            Vector3::new(0.03, 0.025, 0.045),
            Rotation3::from_euler_angles(0.0, 0.3, 0.05),
        ),
        (
            Region::Toes,
            Vector3::new(0.02, 0.015, 0.03),
            Rotation3::identity(),
        ),
    ];
    ContactModel {
        ellipsoids: spec
            .iter()
            .enumerate()
            .map(|(i, (region, semi, axes))| ContactEllipsoid {
                region: *region,
                body: BodyIndex(i),
                centre_in_body_m: Vector3::new(0.01, -0.03, 0.005 * i as f64),
                axes_in_body: *axes,
                semi_axes_m: *semi,
                stiffness_pa_per_m: k[i],
            })
            .collect(),
        damping_s_per_m: 0.0,
    }
}

/// Body poses of a rolling stance: phase 0..1 moves the load from heel to
/// toes (each body's height dips in its own window).
fn poses(phase: f64) -> Vec<Isometry3<f64>> {
    let x = [0.06, 0.13, 0.2, 0.26];
    let centre = [0.15, 0.45, 0.65, 0.85];
    (0..4)
        .map(|i| {
            let dip = (-((phase - centre[i]) / 0.25).powi(2)).exp();
            let y = 0.055 - 0.02 * dip;
            Isometry3::from_parts(
                Translation3::new(x[i], y, 0.16),
                UnitQuaternion::from_euler_angles(0.02 * i as f64, 0.05, -0.03 * phase),
            )
        })
        .collect()
}

fn force(model: &ContactModel, plate: &ContactPlate, p: &[Isometry3<f64>], ground: f64) -> f64 {
    let mut ws = ContactWorkspace::new(model, plate, p.len());
    evaluate(model, plate, p, ground, None, &mut ws)
        .unwrap()
        .force_n
}

/// Ten evenly spaced frames, force simulated with known stiffnesses: the
/// fit gives them back (relative 1e-9: the problem is linear and exact).
#[test]
fn stiffnesses_are_recovered_from_the_force() {
    let plate = plate();
    let truth = [4e7, 1.5e7, 6e7, 2.5e7];
    let model_true = sole(truth);
    let frames: Vec<StiffnessFrame> = evenly_spaced_frames(0..101, 10)
        .into_iter()
        .map(|f| {
            let p = poses(f as f64 / 100.0);
            StiffnessFrame {
                measured_force_n: force(&model_true, &plate, &p, 0.0),
                body_to_world: p,
            }
        })
        .collect();
    assert!(frames.iter().all(|f| f.measured_force_n > 0.0));
    let start = sole([DEFAULT_STIFFNESS_PA_PER_M; 4]);
    let fit = fit_stiffnesses(&start, &plate, &frames, 0.0).unwrap();
    for i in 0..4 {
        assert!(fit.identified[i]);
        assert!(
            (fit.stiffness_pa_per_m[i] - truth[i]).abs() < 1e-9 * truth[i],
            "{i}: {} vs {}",
            fit.stiffness_pa_per_m[i],
            truth[i]
        );
    }
    assert!(fit.rms_force_error_n < 1e-6);
}

/// Forces that no non-negative stiffness set can match (built with a
/// negative midfoot stiffness): the result is the constrained optimum (KKT:
/// zero gradient on the free stiffnesses, non-negative on those at the
/// bound), and a region that never touches keeps the default and is
/// flagged unidentified.
#[test]
fn stiffness_fit_respects_k_nonnegative_and_flags_unidentified() {
    let plate = plate();
    let model = sole([1.0; 4]);
    let mut ws = ContactWorkspace::new(&model, &plate, 4);
    let frames: Vec<StiffnessFrame> = (0..10)
        .map(|i| {
            let mut p = poses(i as f64 / 9.0);
            // lift the toes out of reach in every frame
            p[3].translation.vector.y += 0.1;
            evaluate(&model, &plate, &p, 0.0, None, &mut ws).unwrap();
            let v = ws.penetration_volume_m3();
            StiffnessFrame {
                measured_force_n: 3e7 * v[0] - 2e7 * v[1] + 4e7 * v[2],
                body_to_world: p,
            }
        })
        .collect();
    let fit = fit_stiffnesses(&model, &plate, &frames, 0.0).unwrap();
    assert!(!fit.identified[3]);
    assert_eq!(fit.stiffness_pa_per_m[3], DEFAULT_STIFFNESS_PA_PER_M);
    assert!(fit.stiffness_pa_per_m.iter().all(|k| *k >= 0.0));
    assert!(fit.at_zero_bound[1], "the midfoot needs the bound: {fit:?}");
    // KKT of min sum_t (F_t - sum_e k_e V_te)^2 over k >= 0
    let mut grad = [0.0; 3];
    let mut scale: f64 = 0.0;
    for (t, f) in frames.iter().enumerate() {
        evaluate(&model, &plate, &f.body_to_world, 0.0, None, &mut ws).unwrap();
        let r = f.measured_force_n - fit.simulated_force_n[t];
        for e in 0..3 {
            grad[e] += -2.0 * ws.penetration_volume_m3()[e] * r;
            scale = scale.max(ws.penetration_volume_m3()[e] * f.measured_force_n.abs());
        }
    }
    for e in 0..3 {
        if fit.at_zero_bound[e] {
            assert!(grad[e] > -1e-9 * scale, "bound {e}: gradient {}", grad[e]);
        } else {
            assert!(
                grad[e].abs() < 1e-9 * scale,
                "free {e}: gradient {} (scale {scale})",
                grad[e]
            );
        }
    }
}

/// Placement: pressure simulated with known centres and ground height at
/// mid-stance; from centres moved by up to 3 mm, the solve returns to the
/// truth (cost to ~0, centres within 10 um) with the ground held; with the
/// ground also free (started 1 mm off), the solution is the truth up to
/// the gauge (all centres and the ground shifted by the same vertical
/// amount), which is checked on the gauge-free quantities.
#[test]
fn placement_recovers_centres_and_ground_height() {
    let plate = plate();
    let k = [3e7, 2e7, 4e7, 3e7];
    let truth = sole(k);
    // a pose where all four regions touch
    let mut p = poses(0.5);
    for (i, pose) in p.iter_mut().enumerate() {
        pose.translation.vector.y = [0.052, 0.05, 0.047, 0.041][i];
    }
    let ground_true = 0.0015;
    let mut ws = ContactWorkspace::new(&truth, &plate, 4);
    evaluate(&truth, &plate, &p, ground_true, None, &mut ws).unwrap();
    let measured = ws.pressure_pa().to_vec();
    for e in 0..4 {
        assert!(
            ws.penetration_volume_m3()[e] > 0.0,
            "ellipsoid {e} must touch at the truth"
        );
    }
    let mut model = truth.clone();
    let offsets = [
        Vector3::new(0.003, 0.001, -0.002),
        Vector3::new(-0.002, -0.001, 0.002),
        Vector3::new(0.002, 0.0015, 0.003),
        Vector3::new(-0.003, 0.001, -0.001),
    ];
    for (e, o) in model.ellipsoids.iter_mut().zip(offsets) {
        e.centre_in_body_m += o;
    }
    let start = model.clone();
    let mut ground = ground_true;
    let report = place_ellipsoids(
        &mut model,
        &plate,
        &p,
        &measured,
        &mut ground,
        &PlacementOptions::default(),
    )
    .unwrap();
    eprintln!("placement, ground held: {report:?}");
    assert!(report.converged, "{report:?}");
    assert!(
        report.final_cost < 1e-12 * report.initial_cost.max(1.0),
        "{report:?}"
    );
    assert_eq!(ground, ground_true);
    for (e, t) in model.ellipsoids.iter().zip(&truth.ellipsoids) {
        let err = (e.centre_in_body_m - t.centre_in_body_m).norm();
        assert!(err < 1e-5, "{:?}: centre error {err:e}", e.region);
    }
    // ground free: truth up to the gauge
    let mut model = start;
    let mut ground = ground_true - 0.001;
    let options = PlacementOptions {
        fit_ground_height: true,
        ..PlacementOptions::default()
    };
    let report =
        place_ellipsoids(&mut model, &plate, &p, &measured, &mut ground, &options).unwrap();
    eprintln!("placement, ground free: {report:?}");
    assert!(
        report.final_cost < 1e-12 * report.initial_cost.max(1.0),
        "{report:?}"
    );
    let shift = ground - ground_true;
    for (i, (e, t)) in model.ellipsoids.iter().zip(&truth.ellipsoids).enumerate() {
        let cw = p[i].transform_point(&e.centre_in_body_m.into()).coords;
        let tw = p[i].transform_point(&t.centre_in_body_m.into()).coords;
        let err = cw - tw - Vector3::y() * shift;
        assert!(
            err.norm() < 1e-5,
            "{:?}: gauge-free centre error {:e}",
            e.region,
            err.norm()
        );
    }
}

/// An ellipsoid placed out of reach of the ground is pulled into contact
/// by the gap residual and its region's pressure is then matched.
#[test]
fn placement_pulls_a_lifted_ellipsoid_into_contact() {
    let plate = plate();
    let truth = sole([3e7; 4]);
    let mut p = poses(0.5);
    for (i, pose) in p.iter_mut().enumerate() {
        pose.translation.vector.y = [0.052, 0.05, 0.047, 0.041][i];
    }
    let mut ws = ContactWorkspace::new(&truth, &plate, 4);
    evaluate(&truth, &plate, &p, 0.0, None, &mut ws).unwrap();
    let measured = ws.pressure_pa().to_vec();
    let mut model = truth.clone();
    model.ellipsoids[3].centre_in_body_m.y += 0.008; // toes 8 mm up: no contact
    let mut ground = 0.0;
    evaluate(&model, &plate, &p, 0.0, None, &mut ws).unwrap();
    assert_eq!(ws.penetration_volume_m3()[3], 0.0);
    let report = place_ellipsoids(
        &mut model,
        &plate,
        &p,
        &measured,
        &mut ground,
        &PlacementOptions::default(),
    )
    .unwrap();
    assert!(report.final_cost < 1e-10, "{report:?}");
    assert!(
        (model.ellipsoids[3].centre_in_body_m - truth.ellipsoids[3].centre_in_body_m).norm() < 1e-5
    );
}

/// The ridge: 0 gives the plain fit; a tiny ridge barely moves the exact
/// solution; a huge one returns the prior; in between the distance to the
/// prior shrinks as the ridge grows.
#[test]
fn stiffness_ridge_moves_from_the_data_to_the_prior() {
    use podokin::contact::fit_stiffnesses_ridge;
    let plate = plate();
    let truth = [4e7, 1.5e7, 6e7, 2.5e7];
    let model_true = sole(truth);
    let frames: Vec<StiffnessFrame> = evenly_spaced_frames(0..101, 10)
        .into_iter()
        .map(|f| {
            let p = poses(f as f64 / 100.0);
            StiffnessFrame {
                measured_force_n: force(&model_true, &plate, &p, 0.0),
                body_to_world: p,
            }
        })
        .collect();
    let start = sole([DEFAULT_STIFFNESS_PA_PER_M; 4]);
    let plain = fit_stiffnesses(&start, &plate, &frames, 0.0).unwrap();
    let zero = fit_stiffnesses_ridge(
        &start,
        &plate,
        &frames,
        0.0,
        0.0,
        DEFAULT_STIFFNESS_PA_PER_M,
    )
    .unwrap();
    assert_eq!(plain, zero);
    let tiny = fit_stiffnesses_ridge(
        &start,
        &plate,
        &frames,
        0.0,
        1e-10,
        DEFAULT_STIFFNESS_PA_PER_M,
    )
    .unwrap();
    for i in 0..4 {
        assert!((tiny.stiffness_pa_per_m[i] - truth[i]).abs() < 1e-3 * truth[i]);
    }
    let huge = fit_stiffnesses_ridge(
        &start,
        &plate,
        &frames,
        0.0,
        1e10,
        DEFAULT_STIFFNESS_PA_PER_M,
    )
    .unwrap();
    for k in &huge.stiffness_pa_per_m {
        assert!((k - DEFAULT_STIFFNESS_PA_PER_M).abs() < 1e-6 * DEFAULT_STIFFNESS_PA_PER_M);
    }
    let dist = |f: &podokin::contact::StiffnessFit| {
        f.stiffness_pa_per_m
            .iter()
            .map(|k| (k - DEFAULT_STIFFNESS_PA_PER_M).powi(2))
            .sum::<f64>()
    };
    let mut last = f64::INFINITY;
    for ridge in [1e-4, 1e-2, 1.0, 1e2] {
        let f = fit_stiffnesses_ridge(
            &start,
            &plate,
            &frames,
            0.0,
            ridge,
            DEFAULT_STIFFNESS_PA_PER_M,
        )
        .unwrap();
        assert!(dist(&f) <= last * (1.0 + 1e-12), "ridge {ridge}");
        last = dist(&f);
    }
}

/// Placement on several frames (`place_ellipsoids_on_frames`): three
/// frames of the rolling stance, in each of which only some regions touch
/// (heel early, toes late). Centres offset by 2-3 mm are recovered to 1e-5
/// m; on one frame it is `place_ellipsoids` itself.
#[test]
fn placement_on_several_frames_recovers_centres() {
    use podokin::contact::{place_ellipsoids_on_frames, PlacementFrame};
    let plate = plate();
    let truth = sole([3e7, 2e7, 4e7, 3e7]);
    let phases = [0.2, 0.5, 0.8];
    let poses_of: Vec<Vec<Isometry3<f64>>> = phases.iter().map(|&f| poses(f)).collect();
    let mut ws = ContactWorkspace::new(&truth, &plate, 4);
    let mut measured = Vec::new();
    let mut touched = [false; 4];
    for p in &poses_of {
        evaluate(&truth, &plate, p, 0.0, None, &mut ws).unwrap();
        measured.push(ws.pressure_pa().to_vec());
        for (e, t) in touched.iter_mut().enumerate() {
            *t |= ws.penetration_volume_m3()[e] > 0.0;
        }
    }
    assert!(touched.iter().all(|t| *t), "every region must touch in some frame");
    let frames: Vec<PlacementFrame> = poses_of
        .iter()
        .zip(&measured)
        .map(|(p, m)| PlacementFrame {
            body_to_world: p,
            measured_pa: m,
        })
        .collect();
    let mut model = truth.clone();
    let offsets = [
        Vector3::new(0.002, 0.001, -0.002),
        Vector3::new(-0.002, -0.001, 0.002),
        Vector3::new(0.002, 0.001, 0.003),
        Vector3::new(-0.003, 0.001, -0.001),
    ];
    for (e, o) in model.ellipsoids.iter_mut().zip(offsets) {
        e.centre_in_body_m += o;
    }
    let mut ground = 0.0;
    let report = place_ellipsoids_on_frames(
        &mut model,
        &plate,
        &frames,
        &mut ground,
        &PlacementOptions::default(),
    )
    .unwrap();
    eprintln!("placement on three frames: {report:?}");
    assert!(report.final_cost < 1e-10 * report.initial_cost, "{report:?}");
    for (e, t) in model.ellipsoids.iter().zip(&truth.ellipsoids) {
        let err = (e.centre_in_body_m - t.centre_in_body_m).norm();
        assert!(err < 1e-5, "{:?}: centre error {err:e}", e.region);
    }
    // one frame: the same as place_ellipsoids
    let mut a = truth.clone();
    let mut b = truth.clone();
    for (e, o) in a.ellipsoids.iter_mut().zip(offsets) {
        e.centre_in_body_m += o;
    }
    for (e, o) in b.ellipsoids.iter_mut().zip(offsets) {
        e.centre_in_body_m += o;
    }
    let (mut ga, mut gb) = (0.0, 0.0);
    let ra = place_ellipsoids(
        &mut a,
        &plate,
        &poses_of[1],
        &measured[1],
        &mut ga,
        &PlacementOptions::default(),
    )
    .unwrap();
    let rb = place_ellipsoids_on_frames(
        &mut b,
        &plate,
        &frames[1..2],
        &mut gb,
        &PlacementOptions::default(),
    )
    .unwrap();
    assert_eq!(ra, rb);
    assert_eq!(a, b);
}

/// Refinement (`refine_contact`) against the pressure in Pa of ten stance
/// frames: from centres 2 mm off, semi-axes 25 % off and all stiffnesses at
/// the default, the true semi-axes and stiffnesses come back to 1 % and
/// the centres to 0.2 mm (a forward-difference Jacobian: not to rounding).
#[test]
fn refinement_recovers_shape_and_stiffness() {
    use podokin::contact::{refine_contact, RefineFrame, RefineOptions};
    let plate = plate();
    let k = [4e7, 1.5e7, 6e7, 2.5e7];
    let truth = sole(k);
    let poses_of: Vec<Vec<Isometry3<f64>>> = evenly_spaced_frames(0..101, 10)
        .into_iter()
        .map(|f| poses(f as f64 / 100.0))
        .collect();
    let mut ws = ContactWorkspace::new(&truth, &plate, 4);
    let measured: Vec<Vec<f64>> = poses_of
        .iter()
        .map(|p| {
            evaluate(&truth, &plate, p, 0.0, None, &mut ws).unwrap();
            ws.pressure_pa().to_vec()
        })
        .collect();
    let frames: Vec<RefineFrame> = poses_of
        .iter()
        .zip(&measured)
        .map(|(p, m)| RefineFrame {
            body_to_world: p,
            measured_pa: m,
        })
        .collect();
    let mut model = truth.clone();
    let scale = [
        Vector3::new(1.25, 0.8, 1.1),
        Vector3::new(0.8, 1.2, 1.25),
        Vector3::new(1.2, 0.85, 0.8),
        Vector3::new(0.8, 1.25, 1.2),
    ];
    for (e, s) in model.ellipsoids.iter_mut().zip(scale) {
        e.centre_in_body_m += Vector3::new(0.002, -0.001, 0.0015);
        e.semi_axes_m.component_mul_assign(&s);
        e.stiffness_pa_per_m = DEFAULT_STIFFNESS_PA_PER_M;
    }
    let options = RefineOptions {
        max_iterations: 200,
        cost_tolerance: 1e-14,
        ..RefineOptions::default()
    };
    let report = refine_contact(&mut model, &plate, &frames, 0.0, &options).unwrap();
    eprintln!("refinement: {report:?}");
    assert!(report.final_cost < 1e-6 * report.initial_cost, "{report:?}");
    for (e, t) in model.ellipsoids.iter().zip(&truth.ellipsoids) {
        let dc = (e.centre_in_body_m - t.centre_in_body_m).norm();
        assert!(dc < 2e-4, "{:?}: centre error {dc:e}", e.region);
        for i in 0..3 {
            let r = e.semi_axes_m[i] / t.semi_axes_m[i] - 1.0;
            assert!(r.abs() < 0.01, "{:?}: semi-axis {i} off by {r:e}", e.region);
        }
        let rk = e.stiffness_pa_per_m / t.stiffness_pa_per_m - 1.0;
        assert!(rk.abs() < 0.01, "{:?}: stiffness off by {rk:e}", e.region);
    }
}
