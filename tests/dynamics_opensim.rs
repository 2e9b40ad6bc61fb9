//! Agreement with OpenSim 4.6 (issue 6): the built-in model exported by
//! `model::export_osim`, the 36 ligaments as Blankevoort1991Ligament and the
//! insole as a BushingForce, no contact. tests/python/opensim_dynamics.py
//! (venv python from `bash tests/python/ensure_venv.sh`, or
//! `$PODOKIN_PYTHON`; `PODOKIN_SKIP_PYTHON=1` skips, printed) gives
//! OpenSim's InverseDynamicsSolver torques for the same q, qdot, qddot and a
//! 0.5 s forward simulation.
//!
//! Tolerances (issue 6): torques within 1e-6 N m + 1e-6 relative (both sides
//! evaluate the same closed-form physics in double precision); trajectories
//! within 1e-4 rad (and 1e-4 m) over 0.5 s, both integrators run at 1e-10
//! relative accuracy so their own error is far below that.
//!
//! Four minutes unoptimised: a debug build ignores it and
//! scripts/test-all.sh runs it with `--release`.

use podokin::dynamics::integrate::{Integrator, IntegratorSettings};
use podokin::dynamics::{
    Bushing, BushingParameters, DynamicsWorkspace, LigamentParameters, Ligaments, TOE_STRAIN,
};
use podokin::model::{self, export_osim, Model};
use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::Command;

#[path = "support/python.rs"]
mod support_python;

fn python() -> Option<String> {
    support_python::reference_python("OpenSim dynamics agreement")
}

fn read_csv(path: &PathBuf) -> Vec<Vec<f64>> {
    let text = std::fs::read_to_string(path).expect("read csv");
    text.lines()
        .skip(1)
        .map(|l| {
            l.split(',')
                .map(|x| x.trim().parse::<f64>().expect("number"))
                .collect()
        })
        .collect()
}

/// Applied generalised forces of ligaments and bushing at the workspace state.
fn applied(
    ws: &DynamicsWorkspace,
    model: &Model,
    ligs: &Ligaments,
    bushing: &Bushing,
    out: &mut [f64],
) {
    out.iter_mut().for_each(|v| *v = 0.0);
    ligs.add_generalized_forces(ws, model, out);
    bushing.add_generalized_forces(ws, out);
}

#[test]
#[cfg_attr(debug_assertions, ignore = "simulations: cargo test --release --test dynamics_opensim")]
fn opensim_inverse_dynamics_and_forward_simulation_agree() {
    let Some(py) = python() else { return };
    let model = model::builtin();
    let n = model.coordinate_count();
    let dir = std::env::temp_dir().join(format!("podokin-dyn-osim-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("model.osim"), export_osim(&model)).unwrap();

    let mut ws = DynamicsWorkspace::new(&model);
    let q_hs = model.default_coordinates();
    ws.update(&model, &q_hs, &vec![0.0; n]).unwrap();
    let ligs = Ligaments::new(&model, &LigamentParameters::default()).unwrap();
    let params = BushingParameters {
        torsion_n_m_per_rad: 4.0,
        bending_n_m_per_rad: 60.0,
        damping_n_m_s_per_rad: [0.0; 3],
    };
    let bushing = Bushing::aligned_at(&model, &ws, &params).unwrap();
    // forces.json as the stance comparison writes it (one home).
    let spec = podokin::insoles::opensim::forces_spec(
        &model,
        &ligs,
        TOE_STRAIN,
        Some((&bushing, &params)),
    )
    .unwrap();
    std::fs::write(dir.join("forces.json"), spec.to_string()).unwrap();

    // Inverse dynamics states: deterministic spread inside the ranges.
    let mut states = Vec::new();
    for s in 0..8 {
        let mut q = q_hs.clone();
        let mut u = vec![0.0; n];
        let mut a = vec![0.0; n];
        for i in 0..n {
            let c = &model.coordinates()[i];
            let t = (1.3 * s as f64 + 0.7 * i as f64).sin();
            let (lo, hi) = (c.range[0].max(-0.5), c.range[1].min(0.5));
            q[i] = if i >= 6 {
                0.5 * (lo + hi) + 0.3 * (hi - lo) * t
            } else {
                0.1 * t
            };
            u[i] = 1.5 * (0.9 * s as f64 + 1.1 * i as f64).cos();
            a[i] = 20.0 * (0.4 * s as f64 - 0.6 * i as f64).sin();
        }
        states.push((q, u, a));
    }
    let mut csv = String::new();
    let names: Vec<String> = model.coordinates().iter().map(|c| c.name.clone()).collect();
    let header: Vec<String> = ["q", "u", "udot"]
        .iter()
        .flat_map(|p| names.iter().map(move |n| format!("{p}:{n}")))
        .collect();
    let _ = writeln!(csv, "{}", header.join(","));
    for (q, u, a) in &states {
        let row: Vec<String> = q
            .iter()
            .chain(u)
            .chain(a)
            .map(|v| format!("{v:.17e}"))
            .collect();
        let _ = writeln!(csv, "{}", row.join(","));
    }
    std::fs::write(dir.join("id_states.csv"), csv).unwrap();

    // Forward simulation: near the reference pose (ligaments near L0) with
    // some speed; a violent start (kN ligament forces) makes both runs
    // chaotic and OpenSim very slow.
    let q0: Vec<f64> = (0..n)
        .map(|i| {
            q_hs[i]
                + if i >= 6 {
                    0.04 * (0.7 * i as f64).sin()
                } else {
                    0.0
                }
        })
        .collect();
    let u0: Vec<f64> = (0..n).map(|i| 0.5 * (1.1 * i as f64).cos()).collect();
    let times: Vec<f64> = (0..=10).map(|k| 0.05 * k as f64).collect();
    std::fs::write(
        dir.join("forward.json"),
        serde_json::json!({"q0": q0, "u0": u0, "times": times, "accuracy": 1e-10}).to_string(),
    )
    .unwrap();

    let out = Command::new(&py)
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/python/opensim_dynamics.py"
        ))
        .arg(&dir)
        .output()
        .expect("run opensim_dynamics.py");
    assert!(
        out.status.success(),
        "opensim_dynamics.py failed: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    println!("{}", String::from_utf8_lossy(&out.stdout));

    // 1. Inverse dynamics: tau = M qddot + b - Q_applied.
    let osim_tau = read_csv(&dir.join("opensim_tau.csv"));
    assert_eq!(osim_tau.len(), states.len());
    let mut worst: f64 = 0.0;
    let mut q_app = vec![0.0; n];
    for ((q, u, a), ot) in states.iter().zip(&osim_tau) {
        ws.update(&model, q, u).unwrap();
        let mut tau = vec![0.0; n];
        ws.inverse_dynamics(&model, a, &mut tau).unwrap();
        applied(&ws, &model, &ligs, &bushing, &mut q_app);
        for i in 0..n {
            let mine = tau[i] - q_app[i];
            let err = (mine - ot[i]).abs();
            worst = worst.max(err);
            assert!(
                err <= 1e-6 + 1e-6 * ot[i].abs(),
                "coordinate {} ({}): podokin {mine} vs OpenSim {}",
                i,
                names[i],
                ot[i]
            );
        }
    }
    println!("inverse dynamics: max |podokin - OpenSim| = {worst:.3e} (N m or N)");

    // 2. Forward simulation.
    let osim_traj = read_csv(&dir.join("opensim_traj.csv"));
    let mut y: Vec<f64> = q0.iter().chain(u0.iter()).copied().collect();
    let settings = IntegratorSettings {
        rtol: 1e-10,
        atol: 1e-12,
        max_step_s: 1e-3,
        ..Default::default()
    };
    let mut integ = Integrator::new(2 * n, settings);
    let mut worst: f64 = 0.0;
    let mut t_prev = 0.0;
    for row in &osim_traj {
        let t = row[0];
        if t > t_prev {
            integ
                .integrate(
                    t_prev,
                    t,
                    &mut y,
                    |_, y, dy| {
                        ws.update(&model, &y[..n], &y[n..])?;
                        applied(&ws, &model, &ligs, &bushing, &mut q_app);
                        dy[..n].copy_from_slice(&y[n..]);
                        ws.forward_dynamics(&model, &q_app, &mut dy[n..])
                    },
                    |_, _| {},
                )
                .unwrap();
            t_prev = t;
        }
        for i in 0..n {
            let err = (y[i] - row[1 + i]).abs();
            worst = worst.max(err);
            assert!(
                err <= 1e-4,
                "t = {t} s, {}: podokin {} vs OpenSim {}",
                names[i],
                y[i],
                row[1 + i]
            );
        }
    }
    println!("forward simulation over 0.5 s: max |q podokin - q OpenSim| = {worst:.3e} (rad or m)");
    let _ = std::fs::remove_dir_all(&dir);
}
