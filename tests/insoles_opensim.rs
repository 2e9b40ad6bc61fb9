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
//!
//! The mechanism (issue 17, item 2; `podokin::insoles::mechanism`): the
//! deflection and bushing moment each insole outcome reports equal OpenSim
//! 4.6's `BushingForce` (`computeDeflection`; record values
//! `<frame2>.torque.X/Y/Z` re-expressed in frame 1) on the same states,
//! within 1e-9 deg and 1e-9 N m + 1e-9 relative (the same closed-form
//! rotations in double precision on both sides). States: every frame of
//! the barefoot and of the insole simulation of the synthetic stance (right
//! foot) and 8 random states of a right and of a left foot; the sweep's
//! phase means are those of the per-frame readouts (1e-12). The anatomical
//! signs are applied to OpenSim's components here by the documented rule,
//! written out again (bending = -Z; torsion = -X right, +X left), not by
//! podokin's function.

use podokin::dynamics::{
    Bushing, BushingParameters, DynamicsWorkspace, LigamentParameters, Ligaments, TOE_STRAIN,
};
use podokin::insoles::opensim::{forces_spec, SUBSAMPLES_PER_FRAME};
use podokin::insoles::{
    heel_strike_bushing, run_sweep, synthetic_trial, BendingTorsion, BendingTorsionPhases,
    BushingReadout, ControllerMode, Insole, Prediction, SyntheticTrialOptions,
};
use podokin::model::{self, Model, Side};
use std::fmt::Write as _;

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
    let case = opensim_stance::write_case(&pred, None, ControllerMode::Passive, None, &dir).unwrap();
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
    opensim_stance::write_case(&pred, None, ControllerMode::Passive, Some(0.05), &dir).unwrap();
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

/// Deterministic pseudo-random numbers in [-1, 1) (xorshift64*).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let x = self.0.wrapping_mul(0x2545_f491_4f6c_dd1d);
        (x >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}

/// `count` random states of `model`: foot coordinates uniform inside their
/// ranges (clipped to +-0.5 rad), shank angles +-0.3 rad, translations
/// +-0.1 m, speeds +-2 rad/s (m/s).
fn random_states(model: &Model, count: usize, seed: u64) -> Vec<(Vec<f64>, Vec<f64>)> {
    let mut rng = Rng(seed);
    let n = model.coordinate_count();
    (0..count)
        .map(|_| {
            let q = (0..n)
                .map(|i| {
                    let c = &model.coordinates()[i];
                    let u = rng.next();
                    match i {
                        0..=2 => 0.3 * u,
                        3..=5 => 0.1 * u,
                        _ => {
                            let (lo, hi) = (c.range[0].max(-0.5), c.range[1].min(0.5));
                            0.5 * (lo + hi) + 0.5 * (hi - lo) * u
                        }
                    }
                })
                .collect();
            let u = (0..n).map(|_| 2.0 * rng.next()).collect();
            (q, u)
        })
        .collect()
}

/// OpenSim's deflection (deg) and moment on the forefoot (N m) per state,
/// both as anatomical bending / torsion by the documented rule.
fn opensim_bushing(
    py: &str,
    tag: &str,
    model: &Model,
    bushing: &Bushing,
    insole: Insole,
    states: &[(Vec<f64>, Vec<f64>)],
) -> Vec<(BendingTorsion, BendingTorsion)> {
    let dir = case_dir(tag);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("model.osim"), model::export_osim(model)).unwrap();
    let ligs = Ligaments::new(model, &LigamentParameters::default()).unwrap();
    let params = BushingParameters {
        torsion_n_m_per_rad: insole.torsion,
        bending_n_m_per_rad: insole.bending,
        damping_n_m_s_per_rad: [0.0; 3],
    };
    let spec = forces_spec(model, &ligs, TOE_STRAIN, Some((bushing, &params))).unwrap();
    std::fs::write(dir.join("forces.json"), spec.to_string()).unwrap();
    let names: Vec<&str> = model
        .coordinates()
        .iter()
        .map(|c| c.name.as_str())
        .collect();
    let mut csv = String::new();
    let header: Vec<String> = ["q", "u"]
        .iter()
        .flat_map(|p| names.iter().map(move |n| format!("{p}:{n}")))
        .collect();
    let _ = writeln!(csv, "{}", header.join(","));
    for (q, u) in states {
        let row: Vec<String> = q.iter().chain(u).map(|v| format!("{v:.17e}")).collect();
        let _ = writeln!(csv, "{}", row.join(","));
    }
    std::fs::write(dir.join("bushing_states.csv"), csv).unwrap();
    let out = std::process::Command::new(py)
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/python/opensim_dynamics.py"
        ))
        .arg("--bushing")
        .arg(&dir)
        .output()
        .expect("run opensim_dynamics.py --bushing");
    assert!(
        out.status.success(),
        "opensim_dynamics.py --bushing failed: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(dir.join("opensim_bushing.csv")).unwrap();
    let rows: Vec<Vec<f64>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|x| x.trim().parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), states.len());
    let _ = std::fs::remove_dir_all(&dir);
    // The documented signs: bending = -Z (plantarflexion +), torsion = -X
    // on a right foot, +X on a left one (eversion +).
    let tors = match model.side {
        Side::R => -1.0,
        Side::L => 1.0,
    };
    rows.iter()
        .map(|r| {
            (
                BendingTorsion {
                    bending: -r[2].to_degrees(),
                    torsion: tors * r[0].to_degrees(),
                },
                BendingTorsion {
                    bending: -r[5],
                    torsion: tors * r[3],
                },
            )
        })
        .collect()
}

/// Compares podokin's readouts with OpenSim's; returns the largest
/// differences (deflection deg, moment N m) and the largest moment.
fn compare(
    what: &str,
    mine: &[BushingReadout],
    osim: &[(BendingTorsion, BendingTorsion)],
) -> (f64, f64, f64) {
    let (mut wd, mut wm, mut peak) = (0.0f64, 0.0f64, 0.0f64);
    for (k, (m, (d, t))) in mine.iter().zip(osim).enumerate() {
        for (a, b) in [
            (m.deflection_deg.bending, d.bending),
            (m.deflection_deg.torsion, d.torsion),
        ] {
            wd = wd.max((a - b).abs());
            assert!(
                (a - b).abs() <= 1e-9,
                "{what} state {k}: deflection podokin {a} deg, OpenSim {b} deg"
            );
        }
        for (a, b) in [
            (m.moment_nm.bending, t.bending),
            (m.moment_nm.torsion, t.torsion),
        ] {
            wm = wm.max((a - b).abs());
            peak = peak.max(b.abs());
            assert!(
                (a - b).abs() <= 1e-9 + 1e-9 * b.abs(),
                "{what} state {k}: moment podokin {a} N m, OpenSim {b} N m"
            );
        }
    }
    println!("{what}: {} states, max |podokin - OpenSim| deflection {wd:.2e} deg, moment {wm:.2e} N m (largest moment {peak:.2} N m)", mine.len());
    (wd, wm, peak)
}

fn readouts(
    model: &Model,
    bushing: &Bushing,
    states: &[(Vec<f64>, Vec<f64>)],
) -> Vec<BushingReadout> {
    let mut ws = DynamicsWorkspace::new(model);
    states
        .iter()
        .map(|(q, u)| {
            ws.update(model, q, u).unwrap();
            BushingReadout::at(model, bushing, &ws).unwrap()
        })
        .collect()
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "needs an optimised build (stance simulations): cargo test --release --test insoles_opensim"
)]
fn reported_mechanism_equals_opensim_bushing_force() {
    let Some(py) = support_python::reference_python("OpenSim BushingForce mechanism") else {
        return;
    };
    let insole = Insole {
        bending: 60.0,
        torsion: 4.0,
    };

    // Right foot, the synthetic stance: what the sweep reports.
    let model = model::builtin();
    let trial = synthetic_trial(&model, &SyntheticTrialOptions::default()).unwrap();
    let pred = Prediction::new(&trial, LigamentParameters::default()).unwrap();
    let sweep = run_sweep(&pred, &[insole], ControllerMode::Passive, 2).unwrap();
    let reported = &sweep.insoles[0];
    let bare = pred.simulate(None, ControllerMode::Passive).unwrap();
    let with = pred
        .simulate(Some(insole), ControllerMode::Passive)
        .unwrap();
    let bare_mech = pred.mechanism_frames(insole, &bare).unwrap();
    let with_mech = pred.mechanism_frames(insole, &with).unwrap();
    // The reported phase means are those of the per-frame readouts: the
    // deflection of the barefoot run, the moment of the insole run.
    let phases_close = |a: &BendingTorsionPhases, b: &BendingTorsionPhases| {
        a.bending
            .as_array()
            .iter()
            .chain(&a.torsion.as_array())
            .zip(b.bending.as_array().iter().chain(&b.torsion.as_array()))
            .all(|(x, y)| (x - y).abs() <= 1e-12)
    };
    let d = BendingTorsionPhases::of_frames(
        &bare_mech
            .iter()
            .map(|m| m.deflection_deg)
            .collect::<Vec<_>>(),
    )
    .unwrap();
    let m =
        BendingTorsionPhases::of_frames(&with_mech.iter().map(|m| m.moment_nm).collect::<Vec<_>>())
            .unwrap();
    assert!(
        phases_close(&reported.forefoot_to_calcaneus_deflection_deg, &d),
        "{:?} vs {d:?}",
        reported.forefoot_to_calcaneus_deflection_deg
    );
    assert!(
        phases_close(&reported.bushing_moment_nm, &m),
        "{:?} vs {m:?}",
        reported.bushing_moment_nm
    );
    println!(
        "reported deflection (deg): {:?}",
        reported.forefoot_to_calcaneus_deflection_deg
    );
    println!(
        "reported bushing moment (N m): {:?}",
        reported.bushing_moment_nm
    );
    // Not a vacuous comparison: the barefoot foot deflects, the insole pushes back.
    let big = |p: &BendingTorsionPhases| {
        p.bending
            .as_array()
            .iter()
            .map(|v| v.abs())
            .fold(0.0, f64::max)
    };
    assert!(
        big(&d) > 0.5,
        "barefoot bending deflection below 0.5 deg in every phase: {d:?}"
    );
    assert!(
        big(&m) > 0.1,
        "bushing bending moment below 0.1 N m in every phase: {m:?}"
    );

    // The same states in OpenSim: every frame of both runs, and random ones.
    let bushing = pred.bushing(insole).unwrap();
    let mut states: Vec<(Vec<f64>, Vec<f64>)> = bare
        .q
        .iter()
        .cloned()
        .zip(bare.qdot.iter().cloned())
        .collect();
    states.extend(with.q.iter().cloned().zip(with.qdot.iter().cloned()));
    let n_frames = states.len();
    states.extend(random_states(&model, 8, 0x5eed_0017));
    let mine = readouts(&model, &bushing, &states);
    for (k, r) in bare_mech.iter().chain(&with_mech).enumerate() {
        assert_eq!(*r, mine[k], "frame readout {k}");
    }
    let osim = opensim_bushing(&py, "mech-r", &model, &bushing, insole, &states);
    compare(
        "right foot, stance frames",
        &mine[..n_frames],
        &osim[..n_frames],
    );
    let (_, _, peak) = compare(
        "right foot, random states",
        &mine[n_frames..],
        &osim[n_frames..],
    );
    assert!(
        peak > 1.0,
        "random states deflect the bushing (largest moment {peak} N m)"
    );

    // Left foot (the mirrored model), aligned at a random heel strike.
    let left = model::builtin_for_side(Side::L);
    let hs = random_states(&left, 1, 0x1eef_0017).remove(0).0;
    let bushing = heel_strike_bushing(&left, &hs, insole).unwrap();
    let states = random_states(&left, 8, 0x2eef_0017);
    let mine = readouts(&left, &bushing, &states);
    let osim = opensim_bushing(&py, "mech-l", &left, &bushing, insole, &states);
    let (_, _, peak) = compare("left foot, random states", &mine, &osim);
    assert!(
        peak > 1.0,
        "random states deflect the bushing (largest moment {peak} N m)"
    );
}
