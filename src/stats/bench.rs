//! Speed figures of the mixed-model fit, for the CLI's `bench` command.
//!
//! Data: the thesis design (docs/method.md 7) scaled up, `n_subjects` x 3
//! conditions x 2 sides x 5 trials, `y = -4 + b_subject + condition + side + e`
//! in degrees (σ_b = 3, σ = 1.5), from a fixed seed. Each fit is timed
//! with `std::time::Instant` over `repeats` runs; the figure is the median.

use std::time::Instant;

use rand::rngs::StdRng;
use rand::Rng;
use rand::SeedableRng;
use rand_distr::StandardNormal;

use super::csv::DataFrame;
use super::error::LmmError;
use super::lmm::Method;

/// One benchmark line.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct LmmBenchFigure {
    /// REML or ML.
    pub method: Method,
    /// Observations n.
    pub n_obs: usize,
    /// Groups (subjects).
    pub n_groups: usize,
    /// Fixed effects p.
    pub n_fixed: usize,
    /// Median wall time of design building + fit, s.
    pub seconds_per_fit: f64,
    /// Profile evaluations per fit.
    pub evaluations: usize,
}

impl std::fmt::Display for LmmBenchFigure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "lmm {:4} n_obs {:7} subjects {:5} p {}: {:10.3} ms per fit ({} profile evaluations)",
            self.method.as_str(),
            self.n_obs,
            self.n_groups,
            self.n_fixed,
            self.seconds_per_fit * 1e3,
            self.evaluations
        )
    }
}

/// The synthetic thesis-design data set with `n_subjects` subjects.
pub fn thesis_design_data(n_subjects: usize, seed: u64) -> Result<DataFrame, LmmError> {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut subject = Vec::new();
    let mut condition = Vec::new();
    let mut side = Vec::new();
    let mut y = Vec::new();
    for s in 0..n_subjects {
        let b = 3.0 * rng.sample::<f64, _>(StandardNormal);
        for (c, effect) in [("barefoot", 0.0), ("shoe", 1.2), ("insole", -2.1)] {
            for (l, side_effect) in [("L", 0.0), ("R", 0.6)] {
                for _trial in 0..5 {
                    let e = 1.5 * rng.sample::<f64, _>(StandardNormal);
                    subject.push(format!("P{s:05}"));
                    condition.push(c.to_string());
                    side.push(l.to_string());
                    y.push(format!("{}", -4.0 + b + effect + side_effect + e));
                }
            }
        }
    }
    DataFrame::from_columns(vec![
        ("Subject".into(), subject),
        ("Condition".into(), condition),
        ("Side".into(), side),
        ("y".into(), y),
    ])
}

/// Times REML and ML fits of `y ~ 1 + Condition + Side + (1 | Subject)` on
/// the synthetic thesis design for each subject count.
pub fn bench_lmm(
    subject_counts: &[usize],
    repeats: usize,
) -> Result<Vec<LmmBenchFigure>, LmmError> {
    let formula = "y ~ 1 + Condition + Side + (1 | Subject)";
    let mut figures = Vec::new();
    for &n_subjects in subject_counts {
        let data = thesis_design_data(n_subjects, 7_000 + n_subjects as u64)?;
        for method in [Method::Reml, Method::Ml] {
            let mut times = Vec::with_capacity(repeats.max(1));
            let mut last = None;
            for _ in 0..repeats.max(1) {
                let start = Instant::now();
                let fit = super::fit_formula(&data, formula, method)?;
                times.push(start.elapsed().as_secs_f64());
                last = Some(fit);
            }
            times.sort_by(f64::total_cmp);
            let median = times.get(times.len() / 2).copied().unwrap_or(f64::NAN);
            if let Some(fit) = last {
                figures.push(LmmBenchFigure {
                    method,
                    n_obs: fit.n_obs,
                    n_groups: fit.n_groups,
                    n_fixed: fit.fixed.len(),
                    seconds_per_fit: median,
                    evaluations: fit.evaluations,
                });
            }
        }
    }
    Ok(figures)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bench_runs_and_recovers_the_simulated_effects() {
        let figures = bench_lmm(&[40], 1).unwrap();
        for f in &figures {
            println!("{f} (debug build)");
        }
        assert_eq!(figures.len(), 2);
        assert_eq!(figures[0].n_obs, 40 * 30);
        assert!(figures[0].to_string().contains("ms per fit"));
        let fit = super::super::fit_formula(
            &thesis_design_data(40, 1).unwrap(),
            "y ~ 1 + Condition + Side + (1 | Subject)",
            Method::Reml,
        )
        .unwrap();
        // Simulated: insole -2.1, shoe +1.2, side R +0.6 (vs barefoot, L);
        // SE of contrasts ~ 1.5 sqrt(2/400) ≈ 0.1, so 5 SE is 0.5.
        let names: Vec<&str> = fit.fixed.iter().map(|f| f.term.as_str()).collect();
        assert_eq!(
            names,
            [
                "Intercept",
                "Condition[T.insole]",
                "Condition[T.shoe]",
                "Side[T.R]"
            ]
        );
        for (fe, truth) in fit.fixed.iter().skip(1).zip([-2.1, 1.2, 0.6]) {
            assert!(
                (fe.estimate - truth).abs() < 5.0 * fe.se,
                "{}: {} vs {truth}",
                fe.term,
                fe.estimate
            );
        }
        assert!((fit.residual_variance - 2.25).abs() < 0.25);
    }

    #[test]
    #[ignore = "prints speed figures; run with --ignored --nocapture"]
    fn print_bench_figures() {
        for f in bench_lmm(&[12, 100, 1000], 1).unwrap() {
            println!("{f}");
        }
    }
}
