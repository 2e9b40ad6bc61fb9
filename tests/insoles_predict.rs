//! Insole prediction tests: smoothing closed form, insole grids, replay of
//! the barefoot case, contact reuse, and the mechanism a sweep reports.

use podokin::dynamics::LigamentParameters;
use podokin::insoles::{
    parse_insoles, smooth_reference, synthetic_trial, thesis_69, ControllerMode, Prediction,
    SyntheticTrialOptions,
};
use podokin::model;

#[test]
fn smoothing_is_exact_on_quadratics() {
    let dt = 0.01;
    let q: Vec<Vec<f64>> = (0..20)
        .map(|i| {
            let t = i as f64 * dt;
            vec![1.0 + 2.0 * t - 3.0 * t * t, -0.5 * t * t]
        })
        .collect();
    let r = smooth_reference(&q, dt, 2).unwrap();
    for i in 0..20 {
        let t = i as f64 * dt;
        assert!((r.q[i][0] - q[i][0]).abs() < 1e-12);
        assert!((r.qdot[i][0] - (2.0 - 6.0 * t)).abs() < 1e-9);
        assert!((r.qddot[i][0] + 6.0).abs() < 1e-6);
        assert!((r.qddot[i][1] + 1.0).abs() < 1e-6);
    }
    assert!(smooth_reference(&q[..3], dt, 2).is_err());
}

#[test]
fn insole_grids() {
    let g = thesis_69();
    assert_eq!(g.len(), 69);
    for i in 0..g.len() {
        for j in 0..i {
            assert!(g[i] != g[j]);
        }
    }
    assert_eq!(g.iter().filter(|i| i.bending == 0.0).count(), 6);
    assert_eq!(g.iter().filter(|i| i.torsion == 0.0).count(), 9);
    let l = parse_insoles("30:2, 90:6").unwrap();
    assert_eq!((l[1].bending, l[1].torsion), (90.0, 6.0));
    assert!(parse_insoles("30").is_err());
    assert!(parse_insoles("30:-1").is_err());
    assert!(parse_insoles("nan:1").is_err());
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "needs an optimised build (minutes in debug, ~4 s optimised): scripts/test-all.sh runs cargo test --release --test insoles_predict"
)]
fn barefoot_replay_reproduces_the_reference() {
    let model = model::builtin();
    let trial = synthetic_trial(&model, &SyntheticTrialOptions::default()).unwrap();
    let pred = Prediction::new(&trial, LigamentParameters::default()).unwrap();
    println!(
        "shank residual RMS (N m, N): {:?}",
        pred.reference().residual_rms
    );
    let t0 = std::time::Instant::now();
    let res = pred.simulate(None, ControllerMode::Passive).unwrap();
    println!("one stance: {:?}, {:?}", t0.elapsed(), res.stats);
    let r = &pred.reference().reference;
    let mut worst: f64 = 0.0;
    for c in 6..model.coordinate_count() {
        let rms = (res
            .q
            .iter()
            .zip(&r.q)
            .map(|(a, b)| (a[c] - b[c]).powi(2))
            .sum::<f64>()
            / r.q.len() as f64)
            .sqrt();
        println!(
            "replay RMS {}: {:.4} deg",
            model.coordinates()[c].name,
            rms.to_degrees()
        );
        worst = worst.max(rms);
    }
    assert!(
        worst.to_degrees() < 2.0,
        "replay RMS {} deg",
        worst.to_degrees()
    );
}

/// The contact's per-ellipsoid reuse (a body whose pose and twist did not
/// change keeps its wrench) gives exactly what a fresh evaluation gives,
/// when a distal joint moves and when everything moves.
#[test]
fn reused_contact_wrenches_equal_fresh_ones() {
    use podokin::dynamics::DynamicsWorkspace;
    use podokin::insoles::ContactForces;
    let model = model::builtin();
    let trial = synthetic_trial(&model, &SyntheticTrialOptions::default()).unwrap();
    let n = model.coordinate_count();
    let mut ws = DynamicsWorkspace::new(&model);
    let mut reused = ContactForces::new(&trial);
    let frame = trial.q.len() / 2;
    let qd: Vec<f64> = (0..n).map(|i| 0.3 * (i as f64).sin()).collect();
    let mtp = model::FootCoord::MtpFlexion.index();
    let ankle = model::FootCoord::AnkleAngle.index();
    let mut states = vec![trial.q[frame].clone()];
    let mut s = trial.q[frame].clone();
    s[mtp] += 0.01;
    states.push(s.clone());
    s[ankle] -= 0.02;
    states.push(s);
    states.push(trial.q[frame].clone());
    for (k, q) in states.iter().enumerate() {
        ws.update(&model, q, &qd).unwrap();
        let mut a = vec![0.0; n];
        reused.add_generalized_forces(&ws, &mut a).unwrap();
        let mut fresh = ContactForces::new(&trial);
        let mut b = vec![0.0; n];
        fresh.add_generalized_forces(&ws, &mut b).unwrap();
        assert!(
            b.iter().any(|v| v.abs() > 1.0),
            "state {k}: no contact force"
        );
        assert_eq!(a, b, "state {k}");
        assert_eq!(reused.last_force_n, fresh.last_force_n);
    }
}

/// The mechanism in a sweep (issue 17 item 2): a stiffness-free "insole"
/// changes nothing and has no moment; every insole reports the same
/// barefoot deflection; a stiff insole's moment follows `-K theta` of its
/// own run to first order, so it is not zero.
#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "needs an optimised build: cargo test --release --test insoles_predict"
)]
fn sweep_reports_the_mechanism() {
    use podokin::insoles::{run_sweep, Insole};
    let model = model::builtin();
    let trial = synthetic_trial(&model, &SyntheticTrialOptions::default()).unwrap();
    let pred = Prediction::new(&trial, LigamentParameters::default()).unwrap();
    let insoles = [
        Insole {
            bending: 0.0,
            torsion: 0.0,
        },
        Insole {
            bending: 90.0,
            torsion: 0.0,
        },
        Insole {
            bending: 0.0,
            torsion: 6.0,
        },
    ];
    let sweep = run_sweep(&pred, &insoles, ControllerMode::Passive, 2).unwrap();
    let [none, bend, twist] = [&sweep.insoles[0], &sweep.insoles[1], &sweep.insoles[2]];
    for o in [bend, twist] {
        assert_eq!(
            o.forefoot_to_calcaneus_deflection_deg,
            none.forefoot_to_calcaneus_deflection_deg
        );
    }
    let all = |p: &podokin::insoles::BendingTorsionPhases| {
        let mut v = p.bending.as_array().to_vec();
        v.extend(p.torsion.as_array());
        v
    };
    assert!(
        all(&none.bushing_moment_nm).iter().all(|m| *m == 0.0),
        "{:?}",
        none.bushing_moment_nm
    );
    for (jn, planes) in none.differences.as_object().unwrap() {
        for (pn, phases) in planes.as_object().unwrap() {
            for (ph, d) in phases.as_object().unwrap() {
                assert!(
                    d.as_f64().unwrap().abs() < 1e-9,
                    "k = 0 moved {jn} {pn} {ph}: {d}"
                );
            }
        }
    }
    println!(
        "barefoot deflection, deg: {:?}",
        none.forefoot_to_calcaneus_deflection_deg
    );
    println!("B 90 moment, N m: {:?}", bend.bushing_moment_nm);
    println!("T 6 moment, N m: {:?}", twist.bushing_moment_nm);
    // A pure-bending bushing has no torsion moment on the calcaneus-fixed
    // axes (mechanism module docs).
    assert!(bend
        .bushing_moment_nm
        .torsion
        .as_array()
        .iter()
        .all(|m| m.abs() < 1e-9));
    let largest = |v: [f64; 4]| v.iter().map(|x| x.abs()).fold(0.0, f64::max);
    assert!(
        largest(bend.bushing_moment_nm.bending.as_array()) > 0.5,
        "{:?}",
        bend.bushing_moment_nm
    );
    assert!(
        largest(twist.bushing_moment_nm.torsion.as_array()) > 0.01,
        "{:?}",
        twist.bushing_moment_nm
    );
}
