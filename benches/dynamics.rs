//! Dynamics benchmarks (harness = false): one stance simulation, the
//! 70-run thesis-69 sweep on this machine's cores, replay RMS, and the
//! directions of effect found. `cargo bench --no-default-features --bench dynamics`.
//! `PODOKIN_BENCH_SWEEP=0` stops after the one stance simulation (and
//! OpenSim's replay of it: `PODOKIN_SKIP_PYTHON=1` skips that,
//! `PODOKIN_OSIM_CASE_DIR=DIR` keeps its case in DIR);
//! `PODOKIN_BENCH_TRIAL=DIR` sweeps an estimated trial
//! (`podokin estimate --out DIR`) instead.
//! `PODOKIN_BENCH_SUBJECTS=N` is issue 17 item 4's benchmark instead
//! ([`estimated_sweeps`]): the sweep of an estimated trial on N generated
//! subjects, its median, the tolerance check and OpenSim's stance time.

use podokin::dynamics::LigamentParameters;
use podokin::insoles::{
    default_threads, run_sweep, synthetic_trial, thesis_69, ControllerMode, Prediction,
    SyntheticTrialOptions, JOINTS, PLANES,
};
use std::time::Instant;

#[path = "../tests/support/opensim_stance.rs"]
mod opensim_stance;

fn main() {
    if let Ok(n) = std::env::var("PODOKIN_BENCH_SUBJECTS") {
        estimated_sweeps(n.parse().expect("PODOKIN_BENCH_SUBJECTS=N"));
        return;
    }
    // PODOKIN_BENCH_TRIAL=DIR: the thesis-69 sweep of an estimated trial
    // (`podokin estimate --out DIR`) instead of the synthetic stance.
    if let Ok(dir) = std::env::var("PODOKIN_BENCH_TRIAL") {
        // One barefoot stance first, with its integrator statistics.
        let summary = std::fs::read_to_string(std::path::Path::new(&dir).join("summary.json"))
            .expect("DIR/summary.json");
        let k: podokin::estimator::TrialKinematics =
            serde_json::from_str(&summary).expect("summary.json");
        let model = podokin::model::builtin_for_side(k.side);
        let trial = podokin::insoles::StanceTrial::from_kinematics(&k, model).expect("stance");
        let pred = Prediction::new(&trial, LigamentParameters::default()).expect("reference torques");
        let t = Instant::now();
        match pred.simulate(None, ControllerMode::Passive) {
            Ok(res) => println!(
                "one stance simulation of {dir} ({} frames, barefoot, passive): {:?}  {:?}",
                trial.q.len(),
                t.elapsed(),
                res.stats
            ),
            Err(e) => println!("one stance simulation of {dir} failed after {:?}: {e}", t.elapsed()),
        }
        let t = Instant::now();
        match podokin::insoles::run_sweep(
            &pred,
            &podokin::insoles::thesis_69(),
            ControllerMode::Passive,
            default_threads(),
        ) {
            Ok(sweep) => println!(
                "thesis-69 sweep of {dir}: {} runs on {} threads in {:?}",
                sweep.insoles.len() + 1,
                default_threads(),
                t.elapsed()
            ),
            Err(e) => println!("thesis-69 sweep of {dir} failed after {:?}: {e}", t.elapsed()),
        }
        return;
    }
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
    let mut podokin_stance: Option<(f64, Vec<Vec<f64>>)> = None;
    match pred.simulate(None, ControllerMode::Passive) {
        Ok(res) => {
            let elapsed = t.elapsed();
            podokin_stance = Some((elapsed.as_secs_f64(), res.q.clone()));
            println!(
                "one stance simulation (barefoot, passive): {:?}  {:?}",
                elapsed, res.stats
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
    opensim_comparison(&model, &pred, podokin_stance.as_ref());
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

/// OpenSim 4.6's time for the same stance (podokin::insoles::opensim,
/// tests/python/opensim_stance.py), the ratio OpenSim / podokin, and both
/// replays' RMS against the reference (and against each other).
fn opensim_comparison(
    model: &podokin::model::Model,
    pred: &Prediction<'_>,
    podokin_stance: Option<&(f64, Vec<Vec<f64>>)>,
) {
    // PODOKIN_OSIM_CASE_DIR keeps the case (and OpenSim's trajectory) there.
    let keep = std::env::var_os("PODOKIN_OSIM_CASE_DIR").map(std::path::PathBuf::from);
    let dir = keep.clone().unwrap_or_else(|| {
        std::env::temp_dir().join(format!("podokin-bench-osim-{}", std::process::id()))
    });
    let case = match opensim_stance::write_case(
        pred,
        None,
        ControllerMode::Passive,
        None,
        &dir,
    ) {
        Ok(c) => c,
        Err(e) => {
            println!("OpenSim stance timing skipped: writing the case failed: {e}");
            return;
        }
    };
    let fit = &case.fit;
    let peak = fit.podokin_force_n.iter().cloned().fold(0.0, f64::max);
    println!(
        "OpenSim contact: {} smooth spheres fitted to the sole; vertical force RMS {:.1} N, max {:.1} N (podokin peak {:.1} N) over {} reference frames",
        case.contact.spheres.len(),
        fit.rms_n,
        fit.max_abs_n,
        peak,
        fit.podokin_force_n.len()
    );
    for e in &fit.ellipsoids {
        println!(
            "  {:?}: {} spheres, E {} Pa ({} at the fitted mean, {} at 0), RMS {:.1} N of peak {:.1} N",
            e.region,
            e.spheres,
            e.stiffness_pa
                .iter()
                .map(|v| format!("{v:.3e}"))
                .collect::<Vec<_>>()
                .join(" "),
            e.fallback_spheres,
            e.zero_spheres,
            e.rms_n,
            e.peak_n
        );
    }
    let python = match opensim_stance::find_python() {
        Ok(p) => p,
        Err(why) => {
            println!("OpenSim stance timing skipped: {why}");
            if keep.is_none() {
                let _ = std::fs::remove_dir_all(&dir);
            }
            return;
        }
    };
    match opensim_stance::check(&python, &dir) {
        Ok(chk) => {
            println!("OpenSim model check at the reference states (generalised forces, OpenSim - podokin, RMS over frames):");
            for c in 6..model.coordinate_count() {
                let n = &model.coordinates()[c].name;
                println!(
                    "  {:<18} contact {:.3} N m (podokin peak {:.1} N m), all else {:.2e} N m",
                    n,
                    chk["contact_rms_n_m"][n].as_f64().unwrap_or(f64::NAN),
                    chk["podokin_contact_peak_n_m"][n]
                        .as_f64()
                        .unwrap_or(f64::NAN),
                    chk["other_rms_n_m"][n].as_f64().unwrap_or(f64::NAN)
                );
            }
        }
        Err(e) => println!("OpenSim model check failed: {e}"),
    }
    match opensim_stance::run(&python, &dir, None) {
        Ok(os) => {
            let r = &os.report;
            let os_s = r["opensim_stance_s"].as_f64().unwrap_or(f64::NAN);
            println!(
                "OpenSim stance simulation ({} at accuracy {}, {} steps): {:.3} s integration, {:.3} s model initialisation",
                r["integrator"].as_str().unwrap_or("?"),
                r["accuracy"],
                r["steps"],
                os_s,
                r["init_s"].as_f64().unwrap_or(f64::NAN)
            );
            if let Some((pod_s, pod_q)) = podokin_stance {
                println!(
                    "podokin stance simulation: {pod_s:.3} s; ratio OpenSim / podokin: {:.2}",
                    os_s / pod_s
                );
                let rf = &pred.reference().reference;
                for c in 6..model.coordinate_count() {
                    let rms = |a: &[Vec<f64>], b: &[Vec<f64>]| {
                        let n = a.len().min(b.len()).max(1);
                        (a.iter()
                            .zip(b)
                            .map(|(x, y)| (x[c] - y[c]).powi(2))
                            .sum::<f64>()
                            / n as f64)
                            .sqrt()
                            .to_degrees()
                    };
                    println!(
                        "  replay RMS {:<18} OpenSim {:.4} deg, podokin {:.4} deg, OpenSim vs podokin {:.4} deg",
                        model.coordinates()[c].name,
                        rms(&os.q, &rf.q),
                        rms(pod_q, &rf.q),
                        rms(&os.q, pod_q)
                    );
                }
            } else {
                println!("podokin's stance failed: no ratio");
            }
        }
        Err(e) => println!("OpenSim stance simulation failed: {e}"),
    }
    if keep.is_none() {
        let _ = std::fs::remove_dir_all(&dir);
    }
}

/// Issue 17 item 4's benchmark. For `subjects` generated subjects (`podokin
/// synth` seeds 7001, 7002, ...: seeds no doc or default used), one walking
/// trial each is written to files and read back as a clinic's upload would
/// be, estimated with PiGe (8 markers + pressure + GRF, uncalibrated), and
/// its thesis-69 sweep (70 simulations, passive) timed on this machine's
/// cores. Each sweep is run again at 30x tighter integrator tolerances
/// (rtol, atol and the speeds' atol all / 30): the largest change of any
/// insole's difference from barefoot (joint x plane x phase) must stay
/// within 0.05 deg for the default tolerances to count. The first subject's
/// trial also gets one barefoot stance simulation timed beside OpenSim
/// 4.6's ([`opensim_comparison`]). Goal: median sweep <= 10 s on 2 cores.
fn estimated_sweeps(subjects: usize) {
    use podokin::estimator::{estimate_trial, EstimateOptions, MarkerSet, TrialInput};
    let threads = default_threads();
    let insoles = thesis_69();
    let mut sweep_times = Vec::new();
    for k in 0..subjects {
        let seed = 7001 + k as u64;
        let dir = std::env::temp_dir().join(format!("podokin-bench-subject-{}-{seed}", std::process::id()));
        let opts = podokin::synth::SynthOptions::from_seed(seed, None, None);
        podokin::trial_folder::write_trial(&dir, &opts).expect("synth trial");
        let read = |f: &str| std::fs::read(dir.join(f)).expect(f);
        let meta = podokin::upload_metadata::parse_metadata(&read("metadata.json")).expect("metadata.json");
        let pressure = podokin::formats::read_pressure(&read("pressure.apd"), None).expect("pressure.apd").recording;
        let markers = podokin::formats::read_markers(&read("markers.trc"), None).expect("markers.trc").trajectories;
        let forces = podokin::formats::read_forces(&read("grf.mot"), None).expect("grf.mot").forces;
        let _ = std::fs::remove_dir_all(&dir);
        let setup = podokin::analysis::recording_setup(&meta);
        let input = TrialInput { pressure: &pressure, markers: &markers, forces: Some(&forces), setup: &setup };
        let estimate = EstimateOptions { marker_set: Some(MarkerSet::Pige), ..EstimateOptions::default() };
        let t = Instant::now();
        let kin = match estimate_trial(&input, &estimate, &mut |_| true) {
            Ok(kin) => kin,
            Err(e) => {
                println!("seed {seed}: estimate failed: {e}");
                continue;
            }
        };
        let estimate_s = t.elapsed().as_secs_f64();
        let model = podokin::model::builtin_for_side(kin.side);
        let trial = podokin::insoles::StanceTrial::from_kinematics(&kin, model.clone()).expect("stance");
        let mut pred = Prediction::new(&trial, LigamentParameters::default()).expect("reference torques");
        if k == 0 {
            let t = Instant::now();
            let stance = pred.simulate(None, ControllerMode::Passive).ok().map(|r| (t.elapsed().as_secs_f64(), r.q));
            opensim_comparison(&model, &pred, stance.as_ref());
        }
        let t = Instant::now();
        let sweep = match run_sweep(&pred, &insoles, ControllerMode::Passive, threads) {
            Ok(s) => s,
            Err(e) => {
                println!("seed {seed}: sweep failed after {:?}: {e}", t.elapsed());
                continue;
            }
        };
        let sweep_s = t.elapsed().as_secs_f64();
        let settings = pred.settings.clone();
        pred.settings.rtol = settings.rtol / 30.0;
        pred.settings.atol = settings.atol / 30.0;
        pred.settings.atol_speeds = Some(settings.atol_speeds.unwrap_or(settings.atol) / 30.0);
        let t = Instant::now();
        let worst = match run_sweep(&pred, &insoles, ControllerMode::Passive, threads) {
            Ok(tight) => format!(
                "{:.1e} deg (barefoot curves themselves: {:.1e} deg)",
                largest_difference_change(&sweep, &tight),
                largest_curve_change(&sweep.barefoot, &tight.barefoot)
            ),
            Err(e) => format!("not measured (tight sweep failed: {e})"),
        };
        println!(
            "seed {seed} ({:?}, {:?} foot, {} frames): estimate {estimate_s:.2} s, sweep of {} simulations {sweep_s:.1} s on {threads} threads; \
             at 30x tighter tolerances {:.1} s, largest change of a difference {worst} (goal <= 0.05 deg)",
            kin.side,
            opts.subject.foot,
            trial.q.len(),
            insoles.len() + 1,
            t.elapsed().as_secs_f64()
        );
        sweep_times.push(sweep_s);
    }
    match podokin::stats::median(&mut sweep_times) {
        None => println!("no sweep finished"),
        Some(median) => println!(
            "sweep of an estimated trial over {} of {subjects} subjects: median {median:.1} s (min {:.1}, max {:.1}); goal <= 10 s on 2 cores",
            sweep_times.len(),
            sweep_times[0],
            sweep_times[sweep_times.len() - 1]
        ),
    }
}

/// Largest |a - b| over every insole x joint x plane x phase difference of
/// two sweeps of the same insoles, deg.
fn largest_difference_change(a: &podokin::insoles::SweepResult, b: &podokin::insoles::SweepResult) -> f64 {
    let mut worst = 0.0f64;
    for (oa, ob) in a.insoles.iter().zip(&b.insoles) {
        for (_, jn) in JOINTS {
            for (_, pn) in PLANES {
                for (p, _, _) in podokin::outcomes::PHASES {
                    worst = worse(worst, &oa.differences[jn][pn][p], &ob.differences[jn][pn][p]);
                }
            }
        }
    }
    worst
}

/// Largest |a - b| over two sets of curves `{JOINT: {PLANE: [..]}}`, deg.
fn largest_curve_change(a: &serde_json::Value, b: &serde_json::Value) -> f64 {
    let mut worst = 0.0f64;
    for (_, jn) in JOINTS {
        for (_, pn) in PLANES {
            let (Some(x), Some(y)) = (a[jn][pn].as_array(), b[jn][pn].as_array()) else {
                return f64::INFINITY;
            };
            for (u, v) in x.iter().zip(y) {
                worst = worse(worst, u, v);
            }
        }
    }
    worst
}

/// `worst` or |u - v| if larger; a missing or non-numeric value is no
/// agreement (infinite).
fn worse(worst: f64, u: &serde_json::Value, v: &serde_json::Value) -> f64 {
    match (u.as_f64(), v.as_f64()) {
        (Some(x), Some(y)) if (x - y).is_finite() => worst.max((x - y).abs()),
        _ => f64::INFINITY,
    }
}
