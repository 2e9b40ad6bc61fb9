//! The three figures issue 18 item 2 compares before and after a change to
//! the dense linear algebra (harness = false):
//! - the estimator on one synthetic stance (120 PiGe frames + pressure,
//!   64 x 64 plate: [`podokin::estimator::bench`]), whose LM step is a
//!   Cholesky solve per iteration;
//! - one barefoot stance simulation of the synthetic stance (passive),
//!   whose mass matrix is factorised at every derivative evaluation and
//!   whose ROS2 integrator factorises `I - gamma h J` at every step;
//! - one REML fit of `y ~ 1 + Condition + Side + (1 | Subject)` on the
//!   thesis design with 400 subjects, a Cholesky per profile evaluation.
//!
//! Each line reads `figure <name> <seconds> <fingerprint>`: the fingerprint
//! is printed to every digit so two builds can be checked for the same
//! results as well as compared for speed. `scripts/interleave-bench.sh`
//! runs two builds of this benchmark alternately and prints the medians.
//! With `PODOKIN_BENCH_RESULTS=FILE` it also writes the simulated stance,
//! a three-insole sweep's curves and differences and the LMM fit to FILE
//! (JSON), for comparing two builds' results number by number.
//! `cargo bench --no-default-features --bench linalg`.

use podokin::dynamics::LigamentParameters;
use podokin::insoles::{synthetic_trial, ControllerMode, Prediction, SyntheticTrialOptions};
use std::time::Instant;

fn main() {
    let results = std::env::var("PODOKIN_BENCH_RESULTS").ok();
    estimator_stance();
    let stance = stance_simulation(results.is_some());
    let fit = lmm_fit();
    if let Some(path) = results {
        let json = serde_json::json!({"stance": stance, "lmm": fit});
        std::fs::write(&path, json.to_string()).expect("PODOKIN_BENCH_RESULTS");
    }
}

/// The estimator on one synthetic stance; fingerprint: its largest
/// foot-coordinate error and mean LM iterations.
fn estimator_stance() {
    let b = podokin::estimator::bench::synthetic_stance_benchmark(120).expect("estimator bench");
    println!(
        "figure estimator_stance {:.6} max_foot_error_rad={:e} mean_iterations={}",
        b.seconds, b.max_foot_error_rad, b.mean_iterations
    );
}

/// One barefoot passive stance; fingerprint: the sum of the simulated
/// coordinates over all frames and the accepted steps. With `sweep`, also
/// a sweep of three insoles (for the results file).
fn stance_simulation(sweep: bool) -> serde_json::Value {
    let model = podokin::model::builtin();
    let trial = synthetic_trial(&model, &SyntheticTrialOptions::default()).expect("synthetic trial");
    let pred = Prediction::new(&trial, LigamentParameters::default()).expect("reference torques");
    let t = Instant::now();
    let res = pred.simulate(None, ControllerMode::Passive).expect("stance simulation");
    let seconds = t.elapsed().as_secs_f64();
    let sum: f64 = res.q.iter().flatten().sum();
    println!(
        "figure stance_simulation {seconds:.6} q_sum={sum:e} stats={:?}",
        res.stats
    );
    let mut out = serde_json::json!({"q": res.q});
    if sweep {
        let insoles = podokin::insoles::parse_insoles("20:2,90:2,20:14").expect("insole list");
        let sweep = podokin::insoles::run_sweep(&pred, &insoles, ControllerMode::Passive, 1).expect("sweep");
        out["barefoot"] = sweep.barefoot.clone();
        out["differences"] = serde_json::json!(sweep.insoles.iter().map(|o| o.differences.clone()).collect::<Vec<_>>());
    }
    out
}

const FORMULA: &str = "y ~ 1 + Condition + Side + (1 | Subject)";

/// One REML fit (median of 31); fingerprint: the log-likelihood and the fixed effects.
fn lmm_fit() -> serde_json::Value {
    let data = podokin::stats::bench::thesis_design_data(400, 7_400).expect("design data");
    // One fit takes milliseconds: the median of 31 is the figure.
    let mut times = Vec::with_capacity(31);
    let mut last = None;
    for _ in 0..31 {
        let t = Instant::now();
        let fit = podokin::stats::fit_formula(&data, FORMULA, podokin::stats::Method::Reml)
            .expect("lmm fit");
        times.push(t.elapsed().as_secs_f64());
        last = Some(fit);
    }
    let fit = last.expect("31 fits");
    let seconds = podokin::stats::median(&mut times).unwrap_or(f64::NAN);
    let beta: Vec<String> = fit.fixed.iter().map(|f| format!("{:e}/{:e}", f.estimate, f.se)).collect();
    println!(
        "figure lmm_fit {seconds:.6} log_likelihood={:e} beta={}",
        fit.log_likelihood,
        beta.join(",")
    );
    serde_json::json!({
        "log_likelihood": fit.log_likelihood,
        "estimates": fit.fixed.iter().map(|f| f.estimate).collect::<Vec<_>>(),
        "se": fit.fixed.iter().map(|f| f.se).collect::<Vec<_>>(),
    })
}
