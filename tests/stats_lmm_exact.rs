//! Pure-Rust checks of the linear mixed model, best first:
//! - closed forms: balanced one-way random-effects ANOVA (REML and ML);
//!   the boundary case where all group means are equal (OLS);
//! - identities: block-diagonal formulas against a dense n x n V (β, SE,
//!   REML and ML log-likelihoods), analytic score against finite
//!   differences, affine invariance in y (proptest);
//! - degenerate data refused with named errors; the CLI JSON's keys.

use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

use podokin::stats::lmm::ProfileModel;
use podokin::stats::{fit, fit_formula, read_csv, run_cli, Design, Formula, LmmError, Method};

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

/// Balanced one-way data: `groups` x `per_group`, y = 3 + b_g + e.
fn one_way_csv(seed: u64, groups: usize, per_group: usize, sd_b: f64, sd_e: f64) -> String {
    let mut rng = StdRng::seed_from_u64(seed);
    let nb = Normal::new(0.0, sd_b).unwrap();
    let ne = Normal::new(0.0, sd_e).unwrap();
    let mut csv = String::from("Subject,y\n");
    for g in 0..groups {
        let b = nb.sample(&mut rng);
        for _ in 0..per_group {
            csv += &format!("S{g:03},{}\n", 3.0 + b + ne.sample(&mut rng));
        }
    }
    csv
}

/// Unbalanced two-factor data with a covariate.
fn unbalanced_csv(seed: u64) -> String {
    let mut rng = StdRng::seed_from_u64(seed);
    let noise = Normal::new(0.0, 1.0).unwrap();
    let mut csv = String::from("Subject,Condition,Side,x,y\n");
    for g in 0..9 {
        let b = 1.5 * noise.sample(&mut rng);
        let n_g = rng.random_range(1..7);
        for _ in 0..n_g {
            let c = ["barefoot", "insole", "shoe"][rng.random_range(0..3)];
            let s = ["L", "R"][rng.random_range(0..2)];
            let x: f64 = rng.random_range(-1.0..1.0);
            let y =
                2.0 + b + if c == "insole" { 0.8 } else { 0.0 } + 0.5 * x + noise.sample(&mut rng);
            csv += &format!("S{g},{c},{s},{x},{y}\n");
        }
    }
    csv
}

const UNBALANCED_FORMULA: &str = "y ~ 1 + Condition + Side + x + (1 | Subject)";

fn design_of(csv: &str, formula: &str) -> Design {
    Design::build(&read_csv(csv).unwrap(), &Formula::parse(formula).unwrap()).unwrap()
}

#[test]
fn balanced_one_way_matches_anova_closed_forms() {
    for (seed, a, n) in [(1, 8, 5), (2, 20, 3), (3, 5, 12)] {
        let csv = one_way_csv(seed, a, n, 2.0, 1.0);
        let d = design_of(&csv, "y ~ 1 + (1 | Subject)");
        // Sums of squares by group.
        let (af, nf) = (a as f64, n as f64);
        let grand = d.response.iter().sum::<f64>() / (af * nf);
        let mut ssb = 0.0;
        let mut ssw = 0.0;
        for g in 0..a {
            let ys: Vec<f64> = d
                .group_of_row
                .iter()
                .zip(&d.response)
                .filter(|(gi, _)| **gi == g)
                .map(|(_, y)| *y)
                .collect();
            let m = ys.iter().sum::<f64>() / nf;
            ssb += nf * (m - grand).powi(2);
            ssw += ys.iter().map(|y| (y - m).powi(2)).sum::<f64>();
        }
        let msb = ssb / (af - 1.0);
        let msw = ssw / (af * (nf - 1.0));
        assert!(msb > msw, "seed {seed}: the closed form needs MSB > MSW");

        // REML (Searle, Casella & McCulloch 1992, sec. 3.8): σ² = MSW,
        // σ_b² = (MSB - MSW)/n; Var(ȳ) = MSB/(a n).
        let reml = fit(&d, Method::Reml).unwrap();
        assert!(rel(reml.residual_variance, msw) < 1e-10);
        assert!(rel(reml.random_intercept_variance, (msb - msw) / nf) < 1e-9);
        assert!(rel(reml.fixed[0].estimate, grand) < 1e-13);
        assert!(rel(reml.fixed[0].se, (msb / (af * nf)).sqrt()) < 1e-9);
        assert!(!reml.boundary);

        // ML (ibid., sec. 3.7): σ² = MSW, σ_b² = ((1 - 1/a) MSB - MSW)/n.
        let ml = fit(&d, Method::Ml).unwrap();
        assert!(rel(ml.residual_variance, msw) < 1e-10);
        assert!(
            rel(
                ml.random_intercept_variance,
                ((1.0 - 1.0 / af) * msb - msw) / nf
            ) < 1e-9
        );
        assert!(rel(ml.fixed[0].se, ((1.0 - 1.0 / af) * msb / (af * nf)).sqrt()) < 1e-9);

        // Residual df = n - p and the p-value from t(df).
        assert_eq!(reml.fixed[0].df, af * nf - 1.0);
        let t = reml.fixed[0].estimate / reml.fixed[0].se;
        assert!(rel(reml.fixed[0].t, t) < 1e-15);
        assert!(
            rel(
                reml.fixed[0].p,
                podokin::stats::student_t_two_sided_p(t, af * nf - 1.0)
            ) < 1e-15
        );
    }
}

/// Dense evaluation of everything at given variances: V = σ² I + σ_b² Z Z'.
struct Dense {
    beta: DVector<f64>,
    se: Vec<f64>,
    ll_ml: f64,
    ll_reml: f64,
}

fn dense(d: &Design, sigma_b2: f64, sigma2: f64) -> Dense {
    let n = d.n_obs();
    let p = d.n_fixed();
    let v = DMatrix::from_fn(n, n, |i, j| {
        let same = d.group_of_row[i] == d.group_of_row[j];
        (if i == j { sigma2 } else { 0.0 }) + if same { sigma_b2 } else { 0.0 }
    });
    let chol = v.clone().cholesky().unwrap();
    let vinv_x = chol.solve(&d.fixed);
    let y = DVector::from_column_slice(&d.response);
    let xtvx = d.fixed.tr_mul(&vinv_x);
    let xtvy = vinv_x.tr_mul(&y);
    let xtvx_chol = xtvx.clone().cholesky().unwrap();
    let beta = xtvx_chol.solve(&xtvy);
    let cov = xtvx_chol.inverse();
    let r = &y - &d.fixed * &beta;
    let quad = r.dot(&chol.solve(&r));
    let ln_det_v = 2.0 * chol.l().diagonal().iter().map(|x| x.ln()).sum::<f64>();
    let ln_det_xtvx = 2.0 * xtvx_chol.l().diagonal().iter().map(|x| x.ln()).sum::<f64>();
    let ln2pi = (2.0 * std::f64::consts::PI).ln();
    Dense {
        beta,
        se: (0..p).map(|j| cov[(j, j)].sqrt()).collect(),
        ll_ml: -0.5 * (n as f64 * ln2pi + ln_det_v + quad),
        ll_reml: -0.5 * ((n - p) as f64 * ln2pi + ln_det_v + ln_det_xtvx + quad),
    }
}

#[test]
fn block_formulas_match_dense_covariance() {
    for seed in [11, 12, 13] {
        let csv = unbalanced_csv(seed);
        let d = design_of(&csv, UNBALANCED_FORMULA);
        for method in [Method::Reml, Method::Ml] {
            let f = fit(&d, method).unwrap();
            let dn = dense(&d, f.random_intercept_variance, f.residual_variance);
            for (j, fe) in f.fixed.iter().enumerate() {
                assert!(
                    (fe.estimate - dn.beta[j]).abs() < 1e-10 * (1.0 + dn.beta[j].abs()),
                    "{method:?} β{j}"
                );
                assert!(rel(fe.se, dn.se[j]) < 1e-10, "{method:?} se{j}");
            }
            let ll = if method == Method::Reml {
                dn.ll_reml
            } else {
                dn.ll_ml
            };
            assert!(
                (f.log_likelihood - ll).abs() < 1e-9,
                "{method:?}: {} vs {ll}",
                f.log_likelihood
            );
        }
    }
}

#[test]
fn score_matches_finite_differences_and_vanishes_at_the_fit() {
    let csv = unbalanced_csv(21);
    let d = design_of(&csv, UNBALANCED_FORMULA);
    for method in [Method::Reml, Method::Ml] {
        let model = ProfileModel::new(&d, method).unwrap();
        let mut ws = model.workspace();
        for gamma in [0.0_f64, 0.01, 0.3, 1.0, 4.0, 50.0] {
            let h = 1e-6 * gamma.max(1e-3);
            let at = model.evaluate(gamma, &mut ws).unwrap();
            let up = model.evaluate(gamma + h, &mut ws).unwrap().log_likelihood;
            // One-sided at the boundary, central elsewhere.
            let fd = if gamma == 0.0 {
                let up2 = model
                    .evaluate(gamma + 2.0 * h, &mut ws)
                    .unwrap()
                    .log_likelihood;
                (-3.0 * at.log_likelihood + 4.0 * up - up2) / (2.0 * h)
            } else {
                let down = model.evaluate(gamma - h, &mut ws).unwrap().log_likelihood;
                (up - down) / (2.0 * h)
            };
            assert!(
                (at.score - fd).abs() < 1e-5 * (1.0 + fd.abs()),
                "{method:?} γ {gamma}: {} vs {fd}",
                at.score
            );
        }
        let f = fit(&d, method).unwrap();
        assert!(!f.boundary);
        let at = model.evaluate(f.variance_ratio, &mut ws).unwrap();
        assert!(
            at.score.abs() < 1e-8,
            "{method:?}: score at the fit {}",
            at.score
        );
        for factor in [0.999, 1.001, 0.5, 2.0] {
            let other = model.evaluate(f.variance_ratio * factor, &mut ws).unwrap();
            assert!(other.log_likelihood < f.log_likelihood);
        }
    }
}

#[test]
fn equal_group_means_give_the_boundary_and_ols() {
    // Every subject's values are 5 ± its own spread: group means all 5, so
    // the between-group variance estimate is 0 (score at 0 is negative).
    let mut csv = String::from("Subject,y\n");
    for (g, spread) in [0.5, 1.0, 1.5, 2.0, 0.7].iter().enumerate() {
        for s in [-1.0, 1.0, -0.5, 0.5] {
            csv += &format!("S{g},{}\n", 5.0 + s * spread);
        }
    }
    let data = read_csv(&csv).unwrap();
    for method in [Method::Reml, Method::Ml] {
        let f = fit_formula(&data, "y ~ 1 + (1 | Subject)", method).unwrap();
        assert!(f.boundary, "{method:?}");
        assert_eq!(f.random_intercept_variance, 0.0);
        let n = 20.0;
        let rss: f64 = [0.5_f64, 1.0, 1.5, 2.0, 0.7]
            .iter()
            .map(|s| s * s * 2.5)
            .sum();
        let sigma2 = if method == Method::Reml {
            rss / (n - 1.0)
        } else {
            rss / n
        };
        assert!(rel(f.residual_variance, sigma2) < 1e-12);
        assert!(rel(f.fixed[0].estimate, 5.0) < 1e-14);
        assert!(rel(f.fixed[0].se, (sigma2 / n).sqrt()) < 1e-12);
        assert!(f.log_likelihood.is_finite() && f.fixed[0].p.is_finite());
    }
}

#[test]
fn degenerate_data_gives_named_errors() {
    let f = "y ~ 1 + C + (1 | G)";
    type Case = (&'static str, &'static str, fn(&LmmError) -> bool);
    let cases: Vec<Case> = vec![
        ("y,C,G\n1,a,s\n2,b,s\n3,a,s\n", f, |e| {
            matches!(e, LmmError::TooFewGroups { n_groups: 1, .. })
        }),
        ("y,C,G\n1,a,s\n2,a,t\n3,a,s\n", f, |e| {
            matches!(e, LmmError::SingleLevel { .. })
        }),
        ("y,C,G\n4,a,s\n4,b,t\n4,a,s\n", f, |e| {
            matches!(e, LmmError::ZeroVariance { .. })
        }),
        (
            "y,C,D,G\n1,a,u,s\n2,b,v,t\n3,a,u,s\n4,b,v,t\n",
            "y ~ C + D + (1|G)",
            |e| matches!(e, LmmError::Collinear { .. }),
        ),
        ("y,C,G\n1,a,s\n,b,t\n3,a,s\n", f, |e| {
            matches!(e, LmmError::MissingValue { row: 2, .. })
        }),
        ("y,C,G\n1,a,s\ninf,b,t\n3,a,s\n", f, |e| {
            matches!(e, LmmError::NonFinite { row: 2, .. })
        }),
        ("y,C,G\n1,a,s\n2,b,t\n3,a,s\n", "y ~ Cond + (1|G)", |e| {
            matches!(e, LmmError::UnknownColumn { .. })
        }),
        ("y,C,G\n1,a,s\n2,b,t\n3,a,s\n", "y ~ C", |e| {
            matches!(e, LmmError::Formula { .. })
        }),
        ("y,C,G\n1,a\n", f, |e| {
            matches!(e, LmmError::Csv { line: 2, .. })
        }),
        // y constant within each subject, different between: σ² -> 0.
        ("y,G\n1,s\n1,s\n2,t\n2,t\n5,u\n5,u\n", "y ~ (1|G)", |e| {
            matches!(e, LmmError::ZeroResidualVariance { .. })
        }),
        // y an exact linear function of the fixed effects.
        ("y,C,G\n1,a,s\n2,b,s\n1,a,t\n2,b,t\n", f, |e| {
            matches!(e, LmmError::ZeroResidualVariance { .. })
        }),
    ];
    for (csv, formula, check) in cases {
        for method in [Method::Reml, Method::Ml] {
            match run_cli(csv, formula, method) {
                Err(e) => {
                    assert!(check(&e), "{csv:?} {formula}: unexpected {e:?}");
                    assert!(!e.to_string().is_empty());
                }
                Ok(v) => panic!("{csv:?} {formula}: accepted, gave {v}"),
            }
        }
    }
}

#[test]
fn cli_json_has_exactly_the_documented_keys() {
    let csv = unbalanced_csv(31);
    let v = run_cli(&csv, UNBALANCED_FORMULA, Method::Reml).unwrap();
    let mut keys: Vec<&str> = v.as_object().unwrap().keys().map(String::as_str).collect();
    keys.sort();
    assert_eq!(
        keys,
        [
            "df_method",
            "fixed",
            "log_likelihood",
            "method",
            "n_groups",
            "n_obs",
            "random_intercept_variance",
            "residual_variance"
        ]
    );
    assert_eq!(v["method"], "REML");
    assert_eq!(v["df_method"], "residual");
    let fixed = v["fixed"].as_array().unwrap();
    assert_eq!(fixed.len(), 5);
    for term in fixed {
        let mut k: Vec<&str> = term
            .as_object()
            .unwrap()
            .keys()
            .map(String::as_str)
            .collect();
        k.sort();
        assert_eq!(k, ["df", "estimate", "p", "se", "t", "term"]);
        assert!(term["p"].as_f64().unwrap() >= 0.0 && term["p"].as_f64().unwrap() <= 1.0);
    }
    assert_eq!(fixed[0]["term"], "Intercept");
    assert_eq!(
        run_cli(&csv, UNBALANCED_FORMULA, Method::Ml).unwrap()["method"],
        "ML"
    );
    assert_eq!("ml".parse::<Method>(), Ok(Method::Ml));
    assert_eq!("REML".parse::<Method>(), Ok(Method::Reml));
    assert!("mle".parse::<Method>().is_err());
}

#[test]
fn bonferroni_over_the_fit() {
    let csv = unbalanced_csv(41);
    let f = fit_formula(&read_csv(&csv).unwrap(), UNBALANCED_FORMULA, Method::Reml).unwrap();
    let m = 7;
    let flags = f.bonferroni_significant(0.05, m);
    for (fe, flag) in f.fixed.iter().zip(flags) {
        assert_eq!(flag, fe.p < 0.05 / m as f64);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    /// y -> a y + c: β_0 -> a β_0 + c, other β -> a β, variances -> a² ·,
    /// t and p unchanged (up to the sign of t).
    #[test]
    fn affine_invariance(seed in 0u64..1000, a in prop_oneof![-50.0f64..-0.01, 0.01f64..50.0], c in -1e3..1e3f64) {
        let csv = unbalanced_csv(seed);
        let d = design_of(&csv, UNBALANCED_FORMULA);
        let mut d2 = d.clone();
        d2.response.iter_mut().for_each(|y| *y = a * *y + c);
        for method in [Method::Reml, Method::Ml] {
            let (f1, f2) = match (fit(&d, method), fit(&d2, method)) {
                (Ok(f1), Ok(f2)) => (f1, f2),
                (Err(e1), Err(e2)) => { prop_assert_eq!(std::mem::discriminant(&e1), std::mem::discriminant(&e2)); continue; }
                (r1, r2) => { prop_assert!(false, "{:?} vs {:?}", r1.err(), r2.err()); unreachable!() }
            };
            prop_assert_eq!(f1.boundary, f2.boundary);
            let scale = f1.residual_variance * a * a;
            prop_assert!(rel(f2.residual_variance, scale) < 1e-7);
            let re = f1.random_intercept_variance * a * a;
            prop_assert!((f2.random_intercept_variance - re).abs() < 1e-7 * (re + scale));
            for (j, (e1, e2)) in f1.fixed.iter().zip(&f2.fixed).enumerate() {
                let expected = a * e1.estimate + if j == 0 { c } else { 0.0 };
                prop_assert!((e2.estimate - expected).abs() < 1e-7 * (1.0 + expected.abs() + c.abs()));
                if j > 0 {
                    prop_assert!((e2.t.abs() - e1.t.abs()).abs() < 1e-6 * (1.0 + e1.t.abs()));
                }
            }
            let k = if method == Method::Reml { d.n_obs() - d.n_fixed() } else { d.n_obs() } as f64;
            let ll_shift = f2.log_likelihood - f1.log_likelihood;
            prop_assert!((ll_shift + k * a.abs().ln()).abs() < 1e-6 * (1.0 + f1.log_likelihood.abs()));
        }
    }
}

#[test]
fn covariate_offset_changes_only_the_intercept() {
    // x -> x + 1e4 (e.g. a covariate in the wrong unit): the slope, the
    // variances and the likelihood are unchanged, the intercept moves by
    // -slope * 1e4. Checks the internal centring/scaling.
    let csv = unbalanced_csv(51);
    let d = design_of(&csv, UNBALANCED_FORMULA);
    let mut shifted = d.clone();
    let x_col = d.n_fixed() - 1;
    assert_eq!(d.term_names[x_col], "x");
    shifted.fixed.column_mut(x_col).add_scalar_mut(1e4);
    for method in [Method::Reml, Method::Ml] {
        let f = fit(&d, method).unwrap();
        let g = fit(&shifted, method).unwrap();
        let slope = f.fixed[x_col].estimate;
        assert!(rel(g.fixed[x_col].estimate, slope) < 1e-9);
        assert!(rel(g.fixed[x_col].se, f.fixed[x_col].se) < 1e-9);
        assert!(rel(g.fixed[0].estimate, f.fixed[0].estimate - slope * 1e4) < 1e-9);
        assert!(rel(g.random_intercept_variance, f.random_intercept_variance) < 1e-9);
        assert!(rel(g.residual_variance, f.residual_variance) < 1e-9);
        assert!((g.log_likelihood - f.log_likelihood).abs() < 1e-8);
    }
}

#[test]
fn inconsistent_hand_built_design_is_refused() {
    let d = design_of(&unbalanced_csv(61), UNBALANCED_FORMULA);
    let mut bad = d.clone();
    bad.group_of_row[0] = 99;
    assert!(matches!(
        fit(&bad, Method::Reml),
        Err(LmmError::InvalidDesign { .. })
    ));
    let mut bad = d.clone();
    bad.response.pop();
    assert!(matches!(
        fit(&bad, Method::Ml),
        Err(LmmError::InvalidDesign { .. })
    ));
    let mut bad = d;
    bad.response[3] = f64::NAN;
    assert!(matches!(
        fit(&bad, Method::Ml),
        Err(LmmError::InvalidDesign { .. })
    ));
    assert!(matches!(
        run_cli("y,G\n", "y ~ (1|G)", Method::Reml),
        Err(LmmError::TooFewObservations { n_obs: 0, .. })
    ));
}

#[test]
fn nearly_exact_fits_stay_accurate() {
    // Residual SD 1e-4 of the subject SD (γ ~ 1e8) and a near-exact fit by
    // the fixed effects: the profile switches to explicit residuals; check
    // against the dense formulas.
    let mut rng = StdRng::seed_from_u64(71);
    let noise = Normal::new(0.0, 1.0).unwrap();
    let mut csv = String::from("Subject,Condition,y\n");
    for g in 0..10 {
        let b = noise.sample(&mut rng);
        for k in 0..6 {
            let c = ["a", "b", "c"][k % 3];
            let effect = [0.0, 2.0, -1.0][k % 3];
            csv += &format!(
                "S{g},{c},{}\n",
                50.0 + b + effect + 1e-4 * noise.sample(&mut rng)
            );
        }
    }
    let d = design_of(&csv, "y ~ 1 + Condition + (1 | Subject)");
    for method in [Method::Reml, Method::Ml] {
        let f = fit(&d, method).unwrap();
        assert!(f.variance_ratio > 1e6, "{method:?}: γ {}", f.variance_ratio);
        let dn = dense(&d, f.random_intercept_variance, f.residual_variance);
        for (j, fe) in f.fixed.iter().enumerate() {
            assert!((fe.estimate - dn.beta[j]).abs() < 1e-9 * (1.0 + dn.beta[j].abs()));
            assert!(
                rel(fe.se, dn.se[j]) < 1e-6,
                "{method:?} se{j}: {} vs {}",
                fe.se,
                dn.se[j]
            );
        }
        let ll = if method == Method::Reml {
            dn.ll_reml
        } else {
            dn.ll_ml
        };
        assert!(
            (f.log_likelihood - ll).abs() < 1e-6 * ll.abs(),
            "{method:?}: {} vs {ll}",
            f.log_likelihood
        );
        let model = ProfileModel::new(&d, method).unwrap();
        let mut ws = model.workspace();
        let at = model.evaluate(f.variance_ratio, &mut ws).unwrap();
        let h = 1e-5 * f.variance_ratio;
        let up = model
            .evaluate(f.variance_ratio + h, &mut ws)
            .unwrap()
            .log_likelihood;
        let down = model
            .evaluate(f.variance_ratio - h, &mut ws)
            .unwrap()
            .log_likelihood;
        assert!(up < at.log_likelihood && down < at.log_likelihood);
    }
}

#[test]
fn between_subject_factor_with_strong_subject_effect() {
    // Arch type is constant within each subject (a between-subject factor,
    // as in cohort comparisons), subject SD 10 x the residual SD.
    let mut rng = StdRng::seed_from_u64(81);
    let noise = Normal::new(0.0, 1.0).unwrap();
    let mut csv = String::from("Subject,Arch,Condition,y\n");
    for g in 0..14 {
        let arch = ["flat", "normal"][g % 2];
        let b = 10.0 * noise.sample(&mut rng);
        for k in 0..rng.random_range(2..8) {
            let c = ["barefoot", "insole"][k % 2];
            let y = 20.0
                + b
                + if arch == "flat" { 3.0 } else { 0.0 }
                + if c == "insole" { -1.0 } else { 0.0 }
                + noise.sample(&mut rng);
            csv += &format!("S{g},{arch},{c},{y}\n");
        }
    }
    let d = design_of(&csv, "y ~ 1 + Arch + Condition + (1 | Subject)");
    for method in [Method::Reml, Method::Ml] {
        let f = fit(&d, method).unwrap();
        assert!(f.variance_ratio > 10.0);
        let dn = dense(&d, f.random_intercept_variance, f.residual_variance);
        for (j, fe) in f.fixed.iter().enumerate() {
            assert!((fe.estimate - dn.beta[j]).abs() < 1e-9 * (1.0 + dn.beta[j].abs()));
            assert!(rel(fe.se, dn.se[j]) < 1e-9);
        }
        let ll = if method == Method::Reml {
            dn.ll_reml
        } else {
            dn.ll_ml
        };
        assert!((f.log_likelihood - ll).abs() < 1e-9 * ll.abs());
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]
    /// No input panics: arbitrary small CSVs (numbers, labels, empty and
    /// non-finite fields, ragged rows) with formulas of the family give a
    /// fit with finite numbers or an error.
    #[test]
    fn no_input_panics(
        rows in proptest::collection::vec(
            (
                prop_oneof![Just("1".to_string()), Just("2.5".to_string()), Just("-3".to_string()),
                    Just("".to_string()), Just("NaN".to_string()), Just("x".to_string()),
                    (-100.0..100.0f64).prop_map(|v| v.to_string())],
                prop_oneof![Just("a"), Just("b"), Just("c"), Just("")],
                prop_oneof![Just("s1"), Just("s2"), Just("s3"), Just("NA")],
                0..3usize,
            ),
            0..14,
        ),
        formula in prop_oneof![
            Just("y ~ 1 + C + (1 | G)"),
            Just("y ~ (1|G)"),
            Just("y ~ C(C, Treatment('b')) + (1|G)"),
            Just("y ~ y2 + (1|G)"),
            Just("y ~ C + (1|C)"),
            Just("y ~ 1 + C +"),
        ],
        method in prop_oneof![Just(Method::Reml), Just(Method::Ml)],
    ) {
        let mut csv = String::from("y,C,G,y2\n");
        for (y, c, g, extra) in &rows {
            csv += &format!("{y},{c},{g},{}", y.len());
            for _ in 0..*extra / 2 {
                csv += ",9";
            }
            csv += "\n";
        }
        match run_cli(&csv, formula, method) {
            Ok(v) => {
                for key in ["random_intercept_variance", "residual_variance", "log_likelihood"] {
                    prop_assert!(v[key].as_f64().map(f64::is_finite).unwrap_or(false), "{key}: {v}");
                }
                for term in v["fixed"].as_array().unwrap() {
                    for key in ["estimate", "se", "t", "p", "df"] {
                        prop_assert!(term[key].as_f64().map(f64::is_finite).unwrap_or(false), "{key}: {v}");
                    }
                }
            }
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }
}
