//! Linear mixed model for the outcome statistics (docs/method.md section 7;
//! thesis 4.1 and 6.9): `X_phase ~ 1 + Condition + Side + (1 | Subject)` and
//! any formula of that family (categorical or numeric fixed effects, one
//! random intercept), fitted by REML (default) or ML.
//!
//! Pipeline: [`read_csv`] -> [`Formula::parse`] -> [`Design::build`] ->
//! [`fit`] -> [`LmmFit`] ([`LmmFit::to_json`] for the CLI, via [`run_cli`]).
//! - [`formula`]: the grammar, treatment coding, reference levels;
//! - [`design`]: the degenerate-data checks (named [`LmmError`]s);
//! - [`lmm`]: the equations, the optimiser (grid + Brent on the analytic
//!   score of the profiled criterion), SEs as MATLAB fitlme reports them,
//!   degrees of freedom by the residual method (n - p, fitlme's default),
//!   the boundary σ_b² = 0 reported as a value with `boundary = true`;
//! - [`special`]: Student's t p-values (own regularized incomplete beta),
//!   Bonferroni ([`LmmFit::bonferroni_significant`]);
//! - [`mod@bench`]: speed figures for the CLI's `bench` command.
//!
//! Checked against statsmodels MixedLM on 8 fixtures x {REML, ML}
//! (tests/stats_lmm.rs with tests/python/lmm_reference.py), closed forms
//! (balanced one-way ANOVA, the boundary), and dense n x n formulas
//! (tests/stats_lmm_exact.rs).

pub mod bench;
pub mod cohort;
pub mod csv;
pub mod design;
pub mod error;
pub mod formula;
pub mod lmm;
pub mod special;

pub use bench::{bench_lmm, LmmBenchFigure};
pub use csv::{read_csv, DataFrame};
pub use design::Design;
pub use error::LmmError;
pub use formula::Formula;
pub use lmm::{fit, FixedEffect, LmmFit, Method, DF_METHOD};
pub use special::{bonferroni_significant, regularized_incomplete_beta, student_t_two_sided_p};

/// Parses `formula`, builds its design on `data` and fits it.
pub fn fit_formula(data: &DataFrame, formula: &str, method: Method) -> Result<LmmFit, LmmError> {
    let formula = Formula::parse(formula)?;
    let design = Design::build(data, &formula)?;
    fit(&design, method)
}

/// The `podokin lmm` command's work: CSV text and formula in, the result
/// JSON out (`{fixed: [{term, estimate, se, df, t, p}],
/// random_intercept_variance, residual_variance, log_likelihood, method,
/// n_obs, n_groups, df_method}`).
pub fn run_cli(
    data_csv_text: &str,
    formula: &str,
    method: Method,
) -> Result<serde_json::Value, LmmError> {
    let data = read_csv(data_csv_text)?;
    Ok(fit_formula(&data, formula, method)?.to_json())
}

/// The median of `v` (sorted in place; the mean of the two middle values
/// for an even count), None when `v` is empty.
pub fn median(v: &mut [f64]) -> Option<f64> {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    match n {
        0 => None,
        _ if n % 2 == 1 => Some(v[n / 2]),
        _ => Some(0.5 * (v[n / 2 - 1] + v[n / 2])),
    }
}

/// Mean and sample standard deviation (n - 1 denominator; 0 for fewer
/// than two values, mean 0 for none): `[mean, sd]`.
pub fn mean_sd(v: &[f64]) -> [f64; 2] {
    let n = v.len().max(1) as f64;
    let mean = v.iter().sum::<f64>() / n;
    let sd = if v.len() < 2 { 0.0 } else { (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt() };
    [mean, sd]
}

#[cfg(test)]
mod tests {
    use super::{mean_sd, median};

    #[test]
    fn median_of_odd_even_and_empty_lists() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), Some(2.5));
        assert_eq!(median(&mut []), None);
    }

    #[test]
    fn mean_and_sample_sd_by_hand() {
        // 2, 4, 4, 4, 5, 5, 7, 9: mean 5, sum of squares 32, sd sqrt(32 / 7)
        let [m, s] = mean_sd(&[2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0]);
        assert_eq!(m, 5.0);
        assert!((s - (32.0f64 / 7.0).sqrt()).abs() < 1e-15);
    }
}
