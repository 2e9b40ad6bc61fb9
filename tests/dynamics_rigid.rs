//! Rigid-body dynamics tests: closed-form pendulum, identities (property
//! tests), energy conservation, force Jacobians against finite differences.

use nalgebra::{Isometry3, Matrix3, Matrix3xX, Point3, UnitVector3, Vector3};
use podokin::dynamics::integrate::{Integrator, IntegratorSettings};
use podokin::dynamics::{
    blankevoort_force, Bushing, BushingParameters, DynamicsWorkspace, LigamentParameters,
    Ligaments, STANDARD_GRAVITY,
};
use podokin::model::{
    self, AxisKind, Body, CoordId, Coordinate, Joint, JointAxis, KinematicsWorkspace, Model,
    ModelParts,
};
use proptest::prelude::*;

/// A one-body pendulum: hinge about lab z through the origin, centre of mass
/// `l` below it, inertia `i_c` about its centre of mass (about z).
fn pendulum(mass: f64, l: f64, i_c: f64) -> Model {
    let parts = ModelParts {
        name: "pendulum".into(),
        side: None,
        bodies: vec![Body {
            name: "bob".into(),
            mass,
            com_in_body: Vector3::new(0.0, -l, 0.0),
            inertia_about_com: Matrix3::from_diagonal(&Vector3::new(i_c, i_c, i_c)),
        }],
        joints: vec![Joint {
            name: "hinge".into(),
            parent: None,
            child: model::BodyId(0),
            frame_in_parent: Isometry3::identity(),
            frame_in_child: Isometry3::identity(),
            rotations: vec![JointAxis {
                kind: AxisKind::Rotation,
                axis: UnitVector3::new_normalize(Vector3::z()),
                coord: Some(CoordId(0)),
                scale: 1.0,
                offset: 0.0,
            }],
            translations: vec![],
        }],
        coordinates: vec![Coordinate {
            name: "angle".into(),
            kind: AxisKind::Rotation,
            range: [-4.0, 4.0],
            default: 0.0,
            source: "test".into(),
            gait_range: None,
        }],
        markers: vec![],
        ligaments: vec![],
        contact_slots: vec![],
    };
    Model::new(parts).expect("pendulum model")
}

/// Complete elliptic integral of the first kind K(k) by the arithmetic-geometric mean.
fn elliptic_k(k: f64) -> f64 {
    let (mut a, mut b) = (1.0f64, (1.0 - k * k).sqrt());
    for _ in 0..30 {
        let (a1, b1) = (0.5 * (a + b), (a * b).sqrt());
        a = a1;
        b = b1;
    }
    std::f64::consts::PI / (2.0 * a)
}

#[test]
fn pendulum_inverse_and_forward_dynamics_match_closed_form() {
    let (m, l, i_c) = (1.3, 0.4, 0.02);
    let model = pendulum(m, l, i_c);
    let mut ws = DynamicsWorkspace::new(&model);
    let j = i_c + m * l * l;
    for &(q, qd, qdd) in &[(0.3, 1.0, -2.0), (-1.2, -0.5, 4.0), (2.5, 3.0, 0.0)] {
        ws.update(&model, &[q], &[qd]).unwrap();
        let mut tau = [0.0];
        ws.inverse_dynamics(&model, &[qdd], &mut tau).unwrap();
        // J qdd + m g l sin q (Coriolis vanishes for one hinge).
        let expect = j * qdd + m * STANDARD_GRAVITY * l * f64::sin(q);
        assert!((tau[0] - expect).abs() < 1e-12, "{} vs {expect}", tau[0]);
        let mut acc = [0.0];
        ws.forward_dynamics(&model, &[0.0], &mut acc).unwrap();
        let expect = -m * STANDARD_GRAVITY * l * f64::sin(q) / j;
        assert!((acc[0] - expect).abs() < 1e-12);
        assert!((ws.mass_matrix()[0] - j).abs() < 1e-14);
    }
}

#[test]
fn pendulum_period_matches_elliptic_integral() {
    // Large amplitude: T = 4 sqrt(J / (m g l)) K(sin(theta0 / 2)).
    let (m, l, i_c) = (0.8, 0.5, 0.01);
    let model = pendulum(m, l, i_c);
    let mut ws = DynamicsWorkspace::new(&model);
    let j = i_c + m * l * l;
    let theta0 = 2.0f64;
    let period = 4.0 * (j / (m * STANDARD_GRAVITY * l)).sqrt() * elliptic_k((theta0 / 2.0).sin());
    let settings = IntegratorSettings {
        rtol: 1e-11,
        atol: 1e-12,
        max_step_s: 1e-2,
        ..Default::default()
    };
    let mut integ = Integrator::new(2, settings);
    let mut y = [theta0, 0.0];
    // Integrate half a period: the pendulum is then at -theta0 with zero speed.
    integ
        .integrate(
            0.0,
            period / 2.0,
            &mut y,
            |_, y, dy| {
                ws.update(&model, &y[..1], &y[1..])?;
                let mut a = [0.0];
                ws.forward_dynamics(&model, &[0.0], &mut a)?;
                dy[0] = y[1];
                dy[1] = a[0];
                Ok(())
            },
            |_, _| {},
        )
        .unwrap();
    assert!(
        (y[0] + theta0).abs() < 1e-7,
        "angle {} after half a period",
        y[0]
    );
    assert!(y[1].abs() < 1e-6, "speed {}", y[1]);
}

fn builtin_state(seed: &[f64]) -> (Model, Vec<f64>, Vec<f64>) {
    let model = model::builtin();
    let n = model.coordinate_count();
    let mut q = model.default_coordinates();
    let mut qd = vec![0.0; n];
    for i in 0..n {
        let c = &model.coordinates()[i];
        let u = seed[i % seed.len()];
        let (lo, hi) = (c.range[0].max(-1.0), c.range[1].min(1.0));
        q[i] = lo + (hi - lo) * (0.5 + 0.5 * u.sin());
        qd[i] = 2.0 * (u * 1.7 + i as f64).cos();
    }
    (model, q, qd)
}

#[test]
fn body_poses_match_kinematics_workspace() {
    let (model, q, qd) = builtin_state(&[0.3, -0.7, 1.1, 0.2]);
    let mut ws = DynamicsWorkspace::new(&model);
    ws.update(&model, &q, &qd).unwrap();
    let mut kin = KinematicsWorkspace::new(&model);
    kin.update(&model, &q).unwrap();
    for b in 0..model.bodies().len() {
        let a = ws.body_to_world(model::BodyId(b)).unwrap();
        let k = kin.body_to_world(model::BodyId(b)).unwrap();
        assert!((a.translation.vector - k.translation.vector).norm() < 1e-12);
        assert!(a.rotation.angle_to(&k.rotation) < 1e-12);
    }
}

#[test]
fn point_force_is_jacobian_transpose() {
    let (model, q, qd) = builtin_state(&[0.9, 0.1, -0.4]);
    let mut ws = DynamicsWorkspace::new(&model);
    ws.update(&model, &q, &qd).unwrap();
    let mut kin = KinematicsWorkspace::new(&model);
    kin.update(&model, &q).unwrap();
    let n = model.coordinate_count();
    let f = Vector3::new(3.0, -7.0, 2.0);
    for b in 0..model.bodies().len() {
        let body = model::BodyId(b);
        let p = Point3::new(0.02, -0.01, 0.015);
        let x = ws.body_to_world(body).unwrap() * p;
        let mut tau = vec![0.0; n];
        ws.add_point_force(body, &x, &f, &mut tau);
        let mut jac = Matrix3xX::zeros(n);
        kin.point_jacobian(&model, body, &p, &mut jac).unwrap();
        let expect = jac.transpose() * f;
        for c in 0..n {
            assert!((tau[c] - expect[c]).abs() < 1e-12, "body {b} coord {c}");
        }
        // Point velocity is J qdot.
        let v = ws.point_velocity(body, &x).unwrap();
        let expect = &jac * nalgebra::DVector::from_column_slice(&qd);
        assert!((v - expect).norm() < 1e-12);
    }
}

/// One wrench per body through one leaf-to-root pass equals each force
/// applied on its own (J^T f per point), for ligaments as for loose forces.
#[test]
fn body_wrenches_equal_forces_applied_one_by_one() {
    let (model, q, qd) = builtin_state(&[0.4, -0.2, 0.8, 1.3]);
    let mut ws = DynamicsWorkspace::new(&model);
    ws.update(&model, &q, &qd).unwrap();
    let n = model.coordinate_count();
    let nb = model.bodies().len();
    let mut one_by_one = vec![0.0; n];
    let mut wrenches = vec![nalgebra::Vector6::zeros(); nb];
    for b in 0..nb {
        let body = model::BodyId(b);
        let x = ws.body_to_world(body).unwrap() * Point3::new(0.01 * b as f64, -0.02, 0.03);
        let f = Vector3::new(1.0 + b as f64, -3.0, 0.5 * b as f64);
        let m = Vector3::new(-0.2, 0.1 * b as f64, 0.7);
        ws.add_point_force(body, &x, &f, &mut one_by_one);
        ws.add_body_moment(body, &m, &mut one_by_one);
        let about_origin = x.coords.cross(&f) + m;
        wrenches[b] += nalgebra::Vector6::new(
            about_origin.x,
            about_origin.y,
            about_origin.z,
            f.x,
            f.y,
            f.z,
        );
    }
    let mut together = vec![0.0; n];
    ws.add_body_wrenches(&mut wrenches, &mut together);
    for c in 0..n {
        assert!(
            (together[c] - one_by_one[c]).abs() < 1e-12 * (1.0 + one_by_one[c].abs()),
            "coord {c}"
        );
    }
    // The ligaments' per-body wrenches give their generalised forces.
    let ligs = Ligaments::new(&model, &LigamentParameters::default()).unwrap();
    let mut direct = vec![0.0; n];
    ligs.add_generalized_forces(&ws, &model, &mut direct);
    assert!(
        direct.iter().any(|v| v.abs() > 1e-3),
        "no ligament is loaded in this state"
    );
    let mut wrenches = vec![nalgebra::Vector6::zeros(); nb];
    ligs.add_body_wrenches(&ws, &mut wrenches);
    let mut via = vec![0.0; n];
    ws.add_body_wrenches(&mut wrenches, &mut via);
    for c in 0..n {
        assert!(
            (via[c] - direct[c]).abs() < 1e-9 * (1.0 + direct[c].abs()),
            "coord {c}: {} vs {}",
            via[c],
            direct[c]
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn mass_matrix_symmetric_positive_definite_and_consistent(
        seed in proptest::collection::vec(-3.0f64..3.0, 14),
        qdd_seed in proptest::collection::vec(-20.0f64..20.0, 14),
    ) {
        let (model, q, qd) = builtin_state(&seed);
        let n = model.coordinate_count();
        let mut ws = DynamicsWorkspace::new(&model);
        ws.update(&model, &q, &qd).unwrap();
        let m = ws.mass_matrix().to_vec();
        for i in 0..n {
            for j in 0..n {
                let (a, b) = (m[i * n + j], m[j * n + i]);
                prop_assert!((a - b).abs() <= 1e-13 * (1.0 + a.abs()));
            }
        }
        let mut chol = podokin::linalg::Cholesky::new(n);
        chol.matrix_mut(n).copy_from_slice(&m);
        prop_assert!(chol.factor().is_ok());
        // Kinetic energy from body velocities equals 1/2 qdot^T M qdot.
        let mut ke = 0.0;
        for i in 0..n { for j in 0..n { ke += 0.5 * qd[i] * m[i * n + j] * qd[j]; } }
        prop_assert!((ke - ws.kinetic_energy()).abs() <= 1e-12 * (1.0 + ke));
        // RNEA(q, qd, qdd) = M qdd + b.
        let b = ws.bias_forces().to_vec();
        let mut tau = vec![0.0; n];
        ws.inverse_dynamics(&model, &qdd_seed, &mut tau).unwrap();
        for i in 0..n {
            let mut mq = b[i];
            for j in 0..n { mq += m[i * n + j] * qdd_seed[j]; }
            prop_assert!((tau[i] - mq).abs() <= 1e-10 * (1.0 + mq.abs()), "{i}: {} vs {mq}", tau[i]);
        }
    }

    #[test]
    fn inverse_of_forward_dynamics_is_identity(
        seed in proptest::collection::vec(-3.0f64..3.0, 14),
        tau_seed in proptest::collection::vec(-5.0f64..5.0, 14),
    ) {
        let (model, q, qd) = builtin_state(&seed);
        let n = model.coordinate_count();
        let mut ws = DynamicsWorkspace::new(&model);
        ws.update(&model, &q, &qd).unwrap();
        let mut qdd = vec![0.0; n];
        ws.forward_dynamics(&model, &tau_seed, &mut qdd).unwrap();
        let mut back = vec![0.0; n];
        ws.inverse_dynamics(&model, &qdd, &mut back).unwrap();
        for i in 0..n {
            prop_assert!((back[i] - tau_seed[i]).abs() <= 1e-8 * (1.0 + tau_seed[i].abs()),
                "{i}: {} vs {}", back[i], tau_seed[i]);
        }
    }
}

#[test]
fn bias_forces_match_lagrangian_finite_differences() {
    // b = dM/dt qdot - dT/dq + dV/dq: check against central differences of
    // the energies, independent of the RNEA recursion.
    let (model, q, qd) = builtin_state(&[0.5, -1.3, 0.8, 2.1, -0.2]);
    let n = model.coordinate_count();
    let mut ws = DynamicsWorkspace::new(&model);
    let h = 1e-6;
    let energy = |ws: &mut DynamicsWorkspace, q: &[f64], qd: &[f64]| {
        ws.update(&model, q, qd).unwrap();
        (ws.kinetic_energy(), ws.potential_energy(&model))
    };
    // Generalised momentum p = M qdot; dp/dt along qdot (qddot = 0) by differences in q.
    let momentum = |ws: &mut DynamicsWorkspace, q: &[f64]| {
        ws.update(&model, q, &qd).unwrap();
        let m = ws.mass_matrix().to_vec();
        (0..n)
            .map(|i| (0..n).map(|j| m[i * n + j] * qd[j]).sum::<f64>())
            .collect::<Vec<f64>>()
    };
    let qp: Vec<f64> = q.iter().zip(&qd).map(|(a, b)| a + h * b).collect();
    let qm: Vec<f64> = q.iter().zip(&qd).map(|(a, b)| a - h * b).collect();
    let pp = momentum(&mut ws, &qp);
    let pm = momentum(&mut ws, &qm);
    ws.update(&model, &q, &qd).unwrap();
    let b = ws.bias_forces().to_vec();
    for i in 0..n {
        let mut qa = q.clone();
        qa[i] += h;
        let (tp, vp) = energy(&mut ws, &qa, &qd);
        qa[i] -= 2.0 * h;
        let (tm, vm) = energy(&mut ws, &qa, &qd);
        let expect = (pp[i] - pm[i]) / (2.0 * h) - (tp - tm) / (2.0 * h) + (vp - vm) / (2.0 * h);
        assert!(
            (b[i] - expect).abs() < 1e-6 * (1.0 + expect.abs()),
            "{i}: {} vs {expect}",
            b[i]
        );
    }
}

#[test]
fn energy_is_conserved_without_damping_or_contact() {
    // The builtin model, free shank, gravity, no forces: total energy drift
    // over 0.5 s at rtol 1e-10 must stay below 1e-7 of the kinetic energy scale.
    let (model, q, qd) = builtin_state(&[0.2, 1.4, -0.6]);
    let n = model.coordinate_count();
    let mut ws = DynamicsWorkspace::new(&model);
    ws.update(&model, &q, &qd).unwrap();
    let e0 = ws.kinetic_energy() + ws.potential_energy(&model);
    let scale = ws.kinetic_energy().max(1e-3);
    let mut y: Vec<f64> = q.iter().chain(qd.iter()).copied().collect();
    let settings = IntegratorSettings {
        rtol: 1e-10,
        atol: 1e-12,
        ..Default::default()
    };
    let mut integ = Integrator::new(2 * n, settings);
    let zero = vec![0.0; n];
    let mut worst: f64 = 0.0;
    let mut ws2 = DynamicsWorkspace::new(&model);
    integ
        .integrate(
            0.0,
            0.5,
            &mut y,
            |_, y, dy| {
                ws.update(&model, &y[..n], &y[n..])?;
                dy[..n].copy_from_slice(&y[n..]);
                ws.forward_dynamics(&model, &zero, &mut dy[n..])
            },
            |_, y| {
                ws2.update(&model, &y[..n], &y[n..]).unwrap();
                let e = ws2.kinetic_energy() + ws2.potential_energy(&model);
                worst = worst.max((e - e0).abs());
            },
        )
        .unwrap();
    assert!(
        worst < 1e-7 * scale,
        "energy drift {worst} J (scale {scale} J)"
    );
}

#[test]
fn blankevoort_curve_pieces() {
    let (k, el) = (1000.0, 0.03);
    assert_eq!(blankevoort_force(-0.01, k, el, None), 0.0);
    assert!((blankevoort_force(0.03, k, el, None) - k * 0.0009 / 0.12).abs() < 1e-12);
    // Continuous value and slope at 2 e_l.
    let a = blankevoort_force(0.06 - 1e-9, k, el, None);
    let b = blankevoort_force(0.06 + 1e-9, k, el, None);
    assert!((a - b).abs() < 1e-5);
    assert!((blankevoort_force(0.1, k, el, None) - k * 0.07).abs() < 1e-12);
    assert!((blankevoort_force(0.3, k, el, Some(0.16)) - k * 0.13).abs() < 1e-12);
}

#[test]
fn ligament_and_bushing_forces_are_minus_energy_gradients() {
    let (model, q0, _) = builtin_state(&[0.1, -0.2, 0.15]);
    let n = model.coordinate_count();
    let zero = vec![0.0; n];
    let mut ws = DynamicsWorkspace::new(&model);
    ws.update(&model, &model.default_coordinates(), &zero)
        .unwrap();
    let ligs = Ligaments::new(&model, &LigamentParameters::default()).unwrap();
    assert_eq!(ligs.len(), 36);
    let bushing = Bushing::aligned_at(
        &model,
        &ws,
        &BushingParameters {
            torsion_n_m_per_rad: 4.0,
            bending_n_m_per_rad: 60.0,
            damping_n_m_s_per_rad: [0.0; 3],
        },
    )
    .unwrap();
    let energy = |ws: &mut DynamicsWorkspace, q: &[f64]| {
        ws.update(&model, q, &zero).unwrap();
        let l: f64 = (0..ligs.len())
            .map(|i| ligs.potential_energy(ws, i).unwrap())
            .sum();
        (l, bushing.potential_energy(ws).unwrap())
    };
    // A pose with taut ligaments and a bent bushing.
    let mut q = q0.clone();
    for (i, v) in q.iter_mut().enumerate().skip(6) {
        *v *= 1.5 + 0.1 * i as f64;
    }
    ws.update(&model, &q, &zero).unwrap();
    let mut tl = vec![0.0; n];
    ligs.add_generalized_forces(&ws, &model, &mut tl);
    let mut tb = vec![0.0; n];
    bushing.add_generalized_forces(&ws, &mut tb);
    assert!(tl.iter().any(|t| t.abs() > 1e-3), "no ligament is taut");
    assert!(tb.iter().any(|t| t.abs() > 1e-3), "bushing not deflected");
    let h = 1e-7;
    for i in 0..n {
        let mut qa = q.clone();
        qa[i] += h;
        let (lp, bp) = energy(&mut ws, &qa);
        qa[i] -= 2.0 * h;
        let (lm, bm) = energy(&mut ws, &qa);
        let gl = -(lp - lm) / (2.0 * h);
        let gb = -(bp - bm) / (2.0 * h);
        assert!(
            (tl[i] - gl).abs() < 1e-5 * (1.0 + gl.abs()),
            "ligaments {i}: {} vs {gl}",
            tl[i]
        );
        assert!(
            (tb[i] - gb).abs() < 1e-6 * (1.0 + gb.abs()),
            "bushing {i}: {} vs {gb}",
            tb[i]
        );
    }
}

#[test]
fn coordinate_limit_force_is_continuous_and_restoring() {
    let model = model::builtin();
    let n = model.coordinate_count();
    let limits = podokin::dynamics::CoordinateLimits::from_model(&model, &[6]);
    let [lo, hi] = model.coordinates()[6].range;
    let at = |q6: f64, qd6: f64| {
        let mut q = model.default_coordinates();
        let mut qd = vec![0.0; n];
        q[6] = q6;
        qd[6] = qd6;
        let mut tau = vec![0.0; n];
        limits.add_generalized_forces(&q, &qd, &mut tau);
        assert!(tau.iter().enumerate().all(|(i, t)| i == 6 || *t == 0.0));
        tau[6]
    };
    // Zero inside, continuous at both bounds even while moving.
    assert_eq!(at(0.5 * (lo + hi), 3.0), 0.0);
    for b in [lo, hi] {
        assert!((at(b + 1e-9, 3.0) - at(b - 1e-9, 3.0)).abs() < 1e-5);
    }
    // Restoring beyond the bounds.
    assert!(at(lo - 0.05, 0.0) > 0.0);
    assert!(at(hi + 0.05, 0.0) < 0.0);
}
