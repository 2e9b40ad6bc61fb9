//! Dynamics benchmarks (harness = false): one stance simulation, the
//! 70-run thesis-69 sweep on this machine's cores, replay RMS, and the
//! directions of effect found. `cargo bench --no-default-features --bench dynamics`.
//! `PODOKIN_BENCH_SWEEP=0` stops after the one stance simulation.

use podokin::dynamics::LigamentParameters;
use podokin::insoles::{
    default_threads, run_sweep, synthetic_trial, thesis_69, ControllerMode, Prediction,
    SyntheticTrialOptions, JOINTS, PLANES,
};
use std::time::Instant;

fn main() {
    let model = podokin::model::builtin();
    let t = Instant::now();
    let trial =
        synthetic_trial(&model, &SyntheticTrialOptions::default()).expect("synthetic trial");
    println!(
        "synthetic trial: {} frames, built in {:?}",
        trial.q.len(),
        t.elapsed()
    );
    let t = Instant::now();
    let mut pred =
        Prediction::new(&trial, LigamentParameters::default()).expect("reference torques");
    // Integrator settings can be overridden to study the speed/accuracy trade:
    // PODOKIN_ROS=rtol,atol,atol_speeds,jacobian_reuse[,max_growth].
    if let Ok(spec) = std::env::var("PODOKIN_ROS") {
        let v: Vec<f64> = spec.split(',').filter_map(|x| x.parse().ok()).collect();
        if let [rtol, atol, atol_speeds, reuse, ..] = v[..] {
            pred.settings.rtol = rtol;
            pred.settings.atol = atol;
            pred.settings.atol_speeds = Some(atol_speeds);
            pred.settings.jacobian_reuse = reuse as usize;
        }
        if let [_, _, _, _, growth] = v[..] {
            pred.settings.max_growth = growth;
        }
        println!("integrator settings: {:?}", pred.settings);
    }
    println!(
        "reference torques: {:?}; shank residual RMS (N m x3, N x3): {:?}",
        t.elapsed(),
        pred.reference().residual_rms
    );
    let t = Instant::now();
    match pred.simulate(None, ControllerMode::Passive) {
        Ok(res) => {
            println!(
                "one stance simulation (barefoot, passive): {:?}  {:?}",
                t.elapsed(),
                res.stats
            );
            let r = &pred.reference().reference;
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
                    "  replay RMS {:<18} {:.4} deg",
                    model.coordinates()[c].name,
                    rms.to_degrees()
                );
            }
        }
        Err(e) => println!("one stance simulation failed after {:?}: {e}", t.elapsed()),
    }
    if std::env::var("PODOKIN_BENCH_SWEEP").as_deref() == Ok("0") {
        return;
    }
    let threads = default_threads();
    // PODOKIN_BENCH_INSOLES=B:T,... runs that list instead of thesis-69 and
    // prints each insole's differences (mean over P1-P4 per joint and plane).
    let custom = std::env::var("PODOKIN_BENCH_INSOLES").ok();
    let insoles = match &custom {
        Some(spec) => podokin::insoles::parse_insoles(spec).expect("PODOKIN_BENCH_INSOLES"),
        None => thesis_69(),
    };
    let t = Instant::now();
    match run_sweep(&pred, &insoles, ControllerMode::Passive, threads) {
        Ok(sweep) => {
            println!(
                "{} sweep: {} runs on {threads} threads in {:?}",
                if custom.is_some() {
                    "custom"
                } else {
                    "thesis-69"
                },
                insoles.len() + 1,
                t.elapsed()
            );
            if custom.is_some() {
                for o in &sweep.insoles {
                    let cells: Vec<String> = JOINTS
                        .iter()
                        .flat_map(|(_, jn)| PLANES.iter().map(move |(_, pn)| (jn, pn)))
                        .map(|(jn, pn)| {
                            let m = ["P1", "P2", "P3", "P4"]
                                .iter()
                                .map(|p| o.differences[jn][pn][p].as_f64().unwrap_or(f64::NAN))
                                .sum::<f64>()
                                / 4.0;
                            format!("{m:+.3}")
                        })
                        .collect();
                    println!("  B{} T{}: {}", o.bending, o.torsion, cells.join(" "));
                }
                return;
            }
            // Directions: pure bending B=90 minus B=10, pure torsion T=6 minus T=1, mean over P1-P4.
            let find = |b: f64, tq: f64| {
                sweep
                    .insoles
                    .iter()
                    .find(|o| o.bending == b && o.torsion == tq)
            };
            for (_, jn) in JOINTS {
                for (_, pn) in PLANES {
                    let mean = |o: &podokin::insoles::InsoleOutcome| {
                        ["P1", "P2", "P3", "P4"]
                            .iter()
                            .map(|p| o.differences[jn][pn][p].as_f64().unwrap_or(f64::NAN))
                            .sum::<f64>()
                            / 4.0
                    };
                    let (Some(b90), Some(b10), Some(t6), Some(t1)) = (
                        find(90.0, 0.0),
                        find(10.0, 0.0),
                        find(0.0, 6.0),
                        find(0.0, 1.0),
                    ) else {
                        continue;
                    };
                    let db = mean(b90) - mean(b10);
                    let dt = mean(t6) - mean(t1);
                    println!("  {jn:<18} {pn:<10} bending 10->90: {db:+.4} deg ({}), torsion 1->6: {dt:+.4} deg ({})",
                        if db > 0.0 { "+" } else { "-" }, if dt > 0.0 { "+" } else { "-" });
                }
            }
        }
        Err(e) => println!("sweep failed after {:?}: {e}", t.elapsed()),
    }
}
