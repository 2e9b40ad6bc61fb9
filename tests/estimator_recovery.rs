//! The estimator recovers known poses from noise-free markers + pressure
//! (issue 5 "Done means": exact recovery of a random pose).
//!
//! Setup: the built-in model; four ellipsoids fixed on calcaneus, midfoot,
//! forefoot and toes so that they press 4-7 mm into the plate at a
//! reference stance pose; truths are random poses around it. The pressure
//! comes from the same contact model (an inverse crime, acceptable for this
//! unit test of the solver; the accuracy benchmark must use other soles).

use nalgebra::{Rotation3, Vector3};
use podokin::contact::{
    evaluate, ContactEllipsoid, ContactModel, ContactPlate, ContactWorkspace, PlatePose,
};
use podokin::estimator::{
    estimate_stance, Estimator, FrameObservation, MarkerSet, TrackingOptions, Weights,
};
use podokin::model::{builtin, KinematicsWorkspace, Model};
use podokin::recording::PressureGrid;
use rand::{Rng, SeedableRng};

fn reference_q(model: &Model) -> Vec<f64> {
    let mut q = model.default_coordinates();
    q[3] = 0.12;
    q[5] = 0.16;
    q
}

fn setup() -> (Model, ContactModel, ContactPlate) {
    let model = builtin();
    let q0 = reference_q(&model);
    let mut kin = KinematicsWorkspace::new(&model);
    kin.update(&model, &q0).unwrap();
    let semi = [
        Vector3::new(0.03, 0.02, 0.025),
        Vector3::new(0.035, 0.015, 0.02),
        Vector3::new(0.025, 0.015, 0.04),
        Vector3::new(0.015, 0.01, 0.02),
    ];
    let sink = [0.006, 0.004, 0.007, 0.005];
    let ellipsoids = model
        .contact_slots()
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let pose = kin.body_to_world(s.body).unwrap();
            ContactEllipsoid {
                region: s.region.into(),
                body: s.body.into(),
                centre_in_body_m: s.initial_centre_in_body.coords,
                axes_in_body: Rotation3::from_euler_angles(0.05, 0.1 * i as f64, 0.0),
                semi_axes_m: semi[i],
                stiffness_pa_per_m: 3e7,
            }
            .sunk_below(pose, 0.0, sink[i])
        })
        .collect();
    let grid = PressureGrid {
        rows: 64,
        cols: 64,
        row_pitch_m: 0.00762,
        col_pitch_m: 0.00508,
        first_cell: (0, 0),
        active: vec![true; 4096],
    };
    (
        model,
        ContactModel {
            ellipsoids,
            damping_s_per_m: 0.0,
        },
        ContactPlate::new(&grid, PlatePose::default()).unwrap(),
    )
}

/// Markers, pressure and force of the model at q.
fn observe(
    model: &Model,
    contact: &ContactModel,
    plate: &ContactPlate,
    q: &[f64],
) -> (Vec<Option<Vector3<f64>>>, Vec<f64>, f64) {
    let mut kin = KinematicsWorkspace::new(model);
    kin.update(model, q).unwrap();
    let markers = kin
        .markers_in_world()
        .iter()
        .map(|p| Some(p.coords))
        .collect();
    let mut ws = ContactWorkspace::new(contact, plate, model.bodies().len());
    let f = evaluate(contact, plate, kin.body_poses(), 0.0, None, &mut ws)
        .unwrap()
        .force_n;
    (markers, ws.pressure_pa().to_vec(), f)
}

fn random_pose(model: &Model, rng: &mut rand::rngs::StdRng) -> Vec<f64> {
    let mut q = reference_q(model);
    for (j, v) in q.iter_mut().enumerate() {
        *v += if j < 3 {
            rng.random_range(-0.03..0.03)
        } else if j < 6 {
            rng.random_range(-0.003..0.003)
        } else {
            rng.random_range(-0.06..0.06)
        };
    }
    q
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// PiGe with pressure and force, no prior (w_K = 0, so the truth is the
/// exact minimum): from a start 2-3 degrees / 2 mm off (a warm start), every
/// random truth is recovered to 1e-6 (rad or m) and the cost to ~0.
#[test]
fn pige_recovers_random_poses_exactly() {
    let (model, contact, plate) = setup();
    let mut rng = rand::rngs::StdRng::seed_from_u64(5);
    let w = Weights {
        pressure: 0.75,
        markers: 0.2,
        force: 0.05,
        prior: 0.0,
    };
    let est = Estimator::new(
        &model,
        &contact,
        &plate,
        0.0,
        MarkerSet::Pige,
        w,
        1e4,
        800.0,
    )
    .unwrap();
    let mut ws = est.workspace();
    for trial in 0..5 {
        let q_true = random_pose(&model, &mut rng);
        let (markers, pressure, force) = observe(&model, &contact, &plate, &q_true);
        let obs = FrameObservation {
            pressure_pa: Some(&pressure),
            markers_m: &markers,
            vertical_force_n: Some(force),
        };
        let start: Vec<f64> = q_true
            .iter()
            .enumerate()
            .map(|(j, v)| {
                v + if j < 6 && j >= 3 { 0.002 } else { 0.04 } * if j % 2 == 0 { 1.0 } else { -1.0 }
            })
            .collect();
        let r = est.solve_frame(&obs, &start, &w, &[], &mut ws).unwrap();
        let err = max_abs_diff(&r.q, &q_true);
        eprintln!(
            "trial {trial}: iterations {}, cost {:e}, max |q - q_true| {err:e}",
            r.iterations, r.cost
        );
        assert!(r.converged, "trial {trial}: {r:?}");
        assert!(
            err < 1e-6,
            "trial {trial}: error {err:e}, q {:?} truth {q_true:?}",
            r.q
        );
    }
}

/// MO (all 16 markers, no pressure) recovers the pose from far away
/// (the neutral pose, 6 cm and up to 0.1 rad off).
#[test]
fn markers_only_recovers_a_pose_from_neutral() {
    let (model, contact, plate) = setup();
    let mut rng = rand::rngs::StdRng::seed_from_u64(9);
    let w = Weights {
        pressure: 0.0,
        markers: 1.0,
        force: 0.0,
        prior: 0.0,
    };
    let est = Estimator::new(&model, &contact, &plate, 0.0, MarkerSet::Mo, w, 1e4, 800.0).unwrap();
    let mut ws = est.workspace();
    let q_true = random_pose(&model, &mut rng);
    let (markers, _, _) = observe(&model, &contact, &plate, &q_true);
    let obs = FrameObservation {
        pressure_pa: None,
        markers_m: &markers,
        vertical_force_n: None,
    };
    let r = est
        .solve_frame(&obs, &model.default_coordinates(), &w, &[], &mut ws)
        .unwrap();
    let err = max_abs_diff(&r.q, &q_true);
    assert!(r.converged && err < 1e-6, "error {err:e}: {r:?}");
    assert!(r.marker_distance_m.iter().all(|d| d.unwrap() < 1e-6));
}

/// Tracking a short synthetic stance with PiGe and the default weights:
/// the first frame from the neutral pose (shank placed on the markers,
/// then all coordinates with the stronger prior), the rest warm-started.
/// With the prior on, the optimum is biased towards neutral: the error
/// bound is 1 degree on the foot coordinates (measured: 0.03-0.8, growing
/// with |q| as the prior's pull does; 0.02-0.4 before the midtarsal and TMT
/// coordinates' prior used their 12 deg walking range instead of their
/// 30-40 deg bounds, a 6-11x stronger pull), every frame must converge, and its
/// cost must not exceed the cost at the truth (so the error is the prior's
/// bias, not a solver that stopped early). Markers missing in a frame drop out of its
/// cost: in frame 4 DFI (the only toe marker) is missing, so only the
/// pressure informs the MTP coordinates there, weakly; bound 5 degrees
/// (measured 3.0: a real limit of PiGe when DFI drops out).
#[test]
fn tracking_a_stance_converges_and_stays_close() {
    let (model, contact, plate) = setup();
    let q_ref = reference_q(&model);
    let frames_q: Vec<Vec<f64>> = (0..8)
        .map(|i| {
            let t = i as f64 / 7.0;
            let mut q = q_ref.clone();
            q[6] += 0.04 + 0.05 * t; // ankle
            q[7] += 0.02 + 0.03 * (t * 3.0).sin(); // subtalar
            q[8] += 0.02 * t;
            q[12] -= 0.03 + 0.04 * t; // mtp flexion
            q[3] += 0.002 * t;
            q
        })
        .collect();
    let data: Vec<_> = frames_q
        .iter()
        .map(|q| observe(&model, &contact, &plate, q))
        .collect();
    let mut markers: Vec<Vec<Option<Vector3<f64>>>> = data.iter().map(|d| d.0.clone()).collect();
    let dfi = model.marker_id("DFI").unwrap();
    markers[4][dfi.0] = None; // a gap
    let obs: Vec<FrameObservation> = (0..8)
        .map(|i| FrameObservation {
            pressure_pa: Some(&data[i].1),
            markers_m: &markers[i],
            vertical_force_n: None,
        })
        .collect();
    let w = Weights::for_set(
        MarkerSet::Pige,
        false,
        podokin::estimator::DEFAULT_PRIOR_WEIGHT,
    );
    let est = Estimator::new(
        &model,
        &contact,
        &plate,
        0.0,
        MarkerSet::Pige,
        w,
        1e4,
        800.0,
    )
    .unwrap();
    let out = estimate_stance(&est, &obs, &w, &TrackingOptions::default()).unwrap();
    let mut at_truth = est.clone();
    at_truth.options.max_iterations = 0;
    let mut ws = est.workspace();
    for (i, r) in out.iter().enumerate() {
        let foot_err = max_abs_diff(&r.q[6..], &frames_q[i][6..]);
        eprintln!(
            "frame {i}: converged {} iterations {} foot error {:.3} deg, f_pp {:.2e}, f_M {:.2e}",
            r.converged,
            r.iterations,
            foot_err.to_degrees(),
            r.f_pp,
            r.f_m
        );
        assert!(r.converged, "frame {i}: {r:?}");
        let wi = if i == 0 {
            podokin::estimator::reweight_prior(&w, podokin::estimator::FIRST_FRAME_PRIOR_WEIGHT)
        } else {
            w
        };
        let truth_cost = at_truth
            .solve_frame(&obs[i], &frames_q[i], &wi, &[], &mut ws)
            .unwrap()
            .cost;
        assert!(
            r.cost <= truth_cost * (1.0 + 1e-9),
            "frame {i}: cost {} above the truth's {truth_cost}",
            r.cost
        );
        let bound = if i == 4 { 5.0 } else { 1.0 };
        assert!(
            foot_err < f64::to_radians(bound),
            "frame {i}: foot error {} deg",
            foot_err.to_degrees()
        );
        let (lo, hi) = est.bounds();
        assert!(r
            .q
            .iter()
            .zip(lo.iter().zip(hi))
            .all(|(q, (l, h))| q >= l && q <= h));
    }
    assert!(out[4].marker_distance_m[dfi.0].is_none());
}

/// Box constraints: markers generated with the subtalar angle 0.1 rad past
/// its upper bound (model kinematics do not enforce bounds). MO, no prior:
/// the solve stays in the box, ends on the bound (not clamped afterwards:
/// every iterate is projected), and the other coordinates settle where the
/// bound leaves them with a zero projected gradient, which is checked by
/// the cost not decreasing when any free coordinate moves by 1e-5 either way.
#[test]
fn bounds_hold_and_the_solution_sits_on_the_active_bound() {
    let (model, contact, plate) = setup();
    let mut q_true = reference_q(&model);
    let sub = model.coord_id("subtalar_angle").unwrap().0;
    let hi = model.upper_bounds()[sub];
    q_true[sub] = hi + 0.1;
    let (markers, _, _) = observe(&model, &contact, &plate, &q_true);
    let w = Weights {
        pressure: 0.0,
        markers: 1.0,
        force: 0.0,
        prior: 0.0,
    };
    let est = Estimator::new(&model, &contact, &plate, 0.0, MarkerSet::Mo, w, 1e4, 800.0).unwrap();
    let mut ws = est.workspace();
    let obs = FrameObservation {
        pressure_pa: None,
        markers_m: &markers,
        vertical_force_n: None,
    };
    let r = est
        .solve_frame(&obs, &reference_q(&model), &w, &[], &mut ws)
        .unwrap();
    assert!(r.converged, "{r:?}");
    assert_eq!(r.q[sub], hi);
    let (lo, up) = est.bounds();
    assert!(r
        .q
        .iter()
        .zip(lo.iter().zip(up))
        .all(|(q, (l, h))| q >= l && q <= h));
    let mut probe = est.clone();
    probe.options.max_iterations = 0;
    for j in 0..r.q.len() {
        if j == sub {
            continue;
        }
        for d in [-1e-5, 1e-5] {
            let mut q = r.q.clone();
            q[j] += d;
            let c = probe.solve_frame(&obs, &q, &w, &[], &mut ws).unwrap().cost;
            assert!(
                c >= r.cost * (1.0 - 1e-9),
                "coordinate {j} {d:+e}: cost {c} below the solution's {}",
                r.cost
            );
        }
    }
    // moving the subtalar angle into the box costs more
    let mut q = r.q.clone();
    q[sub] -= 1e-4;
    assert!(probe.solve_frame(&obs, &q, &w, &[], &mut ws).unwrap().cost > r.cost);
}

/// The speed benchmark's run does real work: every frame converges and the
/// foot coordinates track the generating stance (time is printed, never
/// asserted: debug builds here, release in the benchmark).
#[test]
fn speed_benchmark_runs_a_converging_stance() {
    let b = podokin::estimator::bench::synthetic_stance_benchmark(12).unwrap();
    eprintln!("benchmark (debug build): {b:?}");
    assert_eq!(b.frames, 12);
    assert_eq!(b.converged_frames, 12, "{b:?}");
    assert!(b.max_foot_error_rad < 1f64.to_radians(), "{b:?}");
}

/// Pressure alone, the foot started 8 mm above the plate (no cell pressed,
/// so the normalised residual is 0/0): the unnormalised penetration deficit
/// pulls it into contact and the pressure term then finds the height
/// (only shank_ty free, the rest held by the `fixed` mask).
#[test]
fn deficit_pulls_a_lifted_foot_into_contact() {
    let (model, contact, plate) = setup();
    let q_true = reference_q(&model);
    let (markers, pressure, _) = observe(&model, &contact, &plate, &q_true);
    let ty = model.coord_id("shank_ty").unwrap().0;
    let w = Weights {
        pressure: 1.0,
        markers: 0.0,
        force: 0.0,
        prior: 0.0,
    };
    let est = Estimator::new(
        &model,
        &contact,
        &plate,
        0.0,
        MarkerSet::Pige,
        w,
        1e4,
        800.0,
    )
    .unwrap();
    let mut ws = est.workspace();
    let obs = FrameObservation {
        pressure_pa: Some(&pressure),
        markers_m: &markers,
        vertical_force_n: None,
    };
    let mut start = q_true.clone();
    start[ty] += 0.008;
    let fixed: Vec<bool> = (0..start.len()).map(|j| j != ty).collect();
    let r = est.solve_frame(&obs, &start, &w, &fixed, &mut ws).unwrap();
    assert!(r.converged, "{r:?}");
    assert!(
        (r.q[ty] - q_true[ty]).abs() < 1e-7,
        "shank_ty {} vs {}",
        r.q[ty],
        q_true[ty]
    );
    for j in 0..start.len() {
        if j != ty {
            assert_eq!(r.q[j], start[j], "coordinate {j} must stay fixed");
        }
    }
}

/// s_M from the first frame (docs/method.md 8): the ratio that makes the two
/// terms equal at the start pose; the default where the markers fit exactly.
#[test]
fn auto_marker_scale_balances_the_terms() {
    use podokin::estimator::{auto_marker_scale, DEFAULT_MARKER_SCALE_PER_M2};
    let (model, contact, plate) = setup();
    let q_true = reference_q(&model);
    let (markers, pressure, _) = observe(&model, &contact, &plate, &q_true);
    let w = Weights::for_set(MarkerSet::Pige, false, 0.01);
    let est = Estimator::new(
        &model,
        &contact,
        &plate,
        0.0,
        MarkerSet::Pige,
        w,
        1e4,
        800.0,
    )
    .unwrap();
    let mut ws = est.workspace();
    let obs = FrameObservation {
        pressure_pa: Some(&pressure),
        markers_m: &markers,
        vertical_force_n: None,
    };
    assert_eq!(
        auto_marker_scale(&est, &obs, &q_true, &mut ws).unwrap(),
        DEFAULT_MARKER_SCALE_PER_M2
    );
    let mut q = q_true.clone();
    q[6] += 0.05;
    let s = auto_marker_scale(&est, &obs, &q, &mut ws).unwrap();
    let mut balanced = est.clone();
    balanced.marker_scale_per_m2 = s;
    balanced.options.max_iterations = 0;
    let r = balanced.solve_frame(&obs, &q, &w, &[], &mut ws).unwrap();
    assert!(
        (r.f_pp - r.f_m).abs() < 1e-9 * r.f_pp,
        "f_pp {} f_M {}",
        r.f_pp,
        r.f_m
    );
}
