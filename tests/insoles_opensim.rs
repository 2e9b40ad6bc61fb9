//! The OpenSim stance case of `podokin::insoles::opensim` (issue 6): the
//! exported case is self-consistent, the fitted smooth spheres carry
//! podokin's contact force, and (with the reference python) OpenSim's replay
//! of a short window stays near the reference.
//!
//! Tolerances:
//! - per-ellipsoid podokin forces of the fit add up to the reference's
//!   `contact_force_n` within 1e-9 relative (same evaluation);
//! - the spheres' vertical force at the frame nearest 50 % stance within
//!   10 % of podokin's: Hertz (delta^1.5 per sphere) against the
//!   foundation's d^2 per ellipsoid fits on average only, but mid-stance is
//!   where the spheres were placed (foot flat) and the force is large
//!   (measured 740 N against 770 N);
//! - over the stance, RMS of the force difference within 8 % of the peak
//!   force (measured 2.8 %: 21 N of 770 N; heel strike and toe off, where
//!   the ellipsoids are rotated away from the fit pose, carry most of it);
//! - generalised forces at the 61 reference states (the script's `check`
//!   mode, OpenSim's accelerations through its mass matrix): everything but
//!   the contact within 0.05 N m RMS of podokin per foot coordinate (the
//!   same ligaments, controllers and prescribed shank agree to ~1e-13 N m;
//!   what is left is CoordinateLimitForce's softer first 0.01 rad beyond a
//!   bound, 0.01 N m on the ankle); the spheres' generalised force within
//!   15 % of podokin's contact peak on every foot coordinate (measured
//!   3.8-9.8 %: the spheres' contact points are not the cells');
//! - OpenSim's replay over the first 0.05 s (5 frames): every foot
//!   coordinate within 2 deg RMS of the reference (measured: ankle 1.2 deg,
//!   the others <= 0.41 deg; the ankle's comes from the heel spheres' moment
//!   at heel strike, 1-2 N m above podokin's 2-5 N m). It fails on a sign
//!   or unit error of a torque, gain, limit or the ground height, which
//!   diverge by many degrees within 50 ms.

use podokin::dynamics::LigamentParameters;
use podokin::insoles::opensim::{write_case, SUBSAMPLES_PER_FRAME};
use podokin::insoles::{synthetic_trial, ControllerMode, Prediction, SyntheticTrialOptions};
use podokin::model;

#[path = "support/opensim_stance.rs"]
mod opensim_stance;
#[path = "support/python.rs"]
mod support_python;

fn case_dir(tag: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("podokin-osim-stance-{tag}-{}", std::process::id()))
}

#[test]
fn case_is_self_consistent_and_spheres_carry_the_contact_force() {
    let model = model::builtin();
    let trial = synthetic_trial(&model, &SyntheticTrialOptions::default()).unwrap();
    let pred = Prediction::new(&trial, LigamentParameters::default()).unwrap();
    let dir = case_dir("fit");
    let case = write_case(&pred, None, ControllerMode::Passive, None, &dir).unwrap();
    let fit = &case.fit;
    let reference = pred.reference();
    let nf = reference.reference.q.len();
    assert_eq!(fit.podokin_force_n.len(), nf);

    // Per-ellipsoid forces add up to the reference's.
    for i in 0..nf {
        let sum: f64 = fit.podokin_ellipsoid_force_n.iter().map(|f| f[i]).sum();
        let want = reference.contact_force_n[i];
        assert!(
            (sum - want).abs() <= 1e-9 * want.abs().max(1.0),
            "frame {i}: ellipsoids {sum} N, reference {want} N"
        );
    }
    // Mid-stance force.
    let mid = nf / 2;
    let (f_s, f_p) = (fit.sphere_force_n[mid], fit.podokin_force_n[mid]);
    println!("50 % stance: spheres {f_s:.1} N, podokin {f_p:.1} N");
    assert!(f_p > 100.0, "the synthetic stance loads the foot at 50 %");
    assert!(
        (f_s - f_p).abs() <= 0.10 * f_p,
        "spheres {f_s} N vs podokin {f_p} N at 50 % stance"
    );
    let peak = fit.podokin_force_n.iter().cloned().fold(0.0, f64::max);
    println!(
        "stance: RMS {:.1} N, max {:.1} N, peak {peak:.1} N; {:?}",
        fit.rms_n, fit.max_abs_n, fit.ellipsoids
    );
    assert!(
        fit.rms_n <= 0.08 * peak,
        "RMS {} N of peak {peak} N",
        fit.rms_n
    );
    for s in &case.contact.spheres {
        assert!(
            s.radius_m > 0.0 && s.radius_m < 1.0 && s.stiffness_pa >= 0.0,
            "{s:?}"
        );
    }
    for (ei, e) in fit.ellipsoids.iter().enumerate() {
        if e.peak_n > 0.0 {
            assert!(
                e.stiffness_pa.iter().any(|k| *k > 0.0),
                "ellipsoid {ei} carries {} N but no sphere has stiffness",
                e.peak_n
            );
        }
    }

    // The files: the script's inputs, with the dense grid and the frames aligned.
    let st: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("stance.json")).unwrap()).unwrap();
    let dense_t = st["dense"]["t"].as_array().unwrap();
    assert_eq!(dense_t.len(), (nf - 1) * SUBSAMPLES_PER_FRAME + 1);
    for k in [0, nf / 3, nf - 1] {
        let dq = &st["dense"]["q_ref"][k * SUBSAMPLES_PER_FRAME];
        for c in 0..model.coordinate_count() {
            let a = dq[c].as_f64().unwrap();
            let b = reference.reference.q[k][c];
            assert!(
                (a - b).abs() < 1e-12,
                "frame {k} coordinate {c}: dense {a}, frame {b}"
            );
        }
    }
    assert_eq!(st["limits"].as_array().unwrap().len(), 8);
    assert!(dir.join("model.osim").exists() && dir.join("forces.json").exists());
    let forces: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("forces.json")).unwrap()).unwrap();
    assert_eq!(
        forces["ligaments"].as_array().unwrap().len(),
        model.ligaments().len()
    );
    assert!(forces.get("bushing").is_none(), "barefoot has no bushing");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn opensim_replays_the_first_50_ms_near_the_reference() {
    let Some(py) = support_python::reference_python("OpenSim stance replay") else {
        return;
    };
    let model = model::builtin();
    let trial = synthetic_trial(&model, &SyntheticTrialOptions::default()).unwrap();
    let pred = Prediction::new(&trial, LigamentParameters::default()).unwrap();
    let dir = case_dir("replay");
    write_case(&pred, None, ControllerMode::Passive, Some(0.05), &dir).unwrap();
    let os = opensim_stance::run(&py, &dir, None).unwrap_or_else(|e| panic!("{e}"));
    println!("{}", os.report);
    let r = &pred.reference().reference;
    assert_eq!(os.q.len(), 6, "frames 0..=5 at 10 ms");
    for c in 6..model.coordinate_count() {
        let rms = (os
            .q
            .iter()
            .zip(&r.q)
            .map(|(a, b)| (a[c] - b[c]).powi(2))
            .sum::<f64>()
            / os.q.len() as f64)
            .sqrt()
            .to_degrees();
        let name = &model.coordinates()[c].name;
        let printed = os.report["rms_vs_reference_deg"][name].as_f64().unwrap();
        assert!(
            (printed - rms).abs() < 1e-9,
            "{name}: printed {printed}, csv {rms}"
        );
        assert!(
            rms <= 2.0,
            "{name}: OpenSim replay RMS {rms} deg over 50 ms"
        );
    }

    // Generalised forces at the reference states.
    let chk = opensim_stance::check(&py, &dir).unwrap_or_else(|e| panic!("{e}"));
    println!("{chk}");
    for c in 6..model.coordinate_count() {
        let name = &model.coordinates()[c].name;
        let other = chk["other_rms_n_m"][name].as_f64().unwrap();
        let contact = chk["contact_rms_n_m"][name].as_f64().unwrap();
        let peak = chk["podokin_contact_peak_n_m"][name].as_f64().unwrap();
        assert!(
            other <= 0.05,
            "{name}: non-contact generalised force mismatch {other} N m RMS"
        );
        assert!(
            contact <= 0.15 * peak,
            "{name}: spheres vs podokin contact {contact} N m RMS, podokin peak {peak} N m"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
