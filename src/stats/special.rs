//! Special functions for the p-values: log-gamma, the regularized incomplete
//! beta function and Student's t tail probabilities.
//!
//! Written here rather than pulled from a crate so that the accuracy is
//! known and tested (tests below: closed forms for t with 1 and 2 degrees of
//! freedom, identities of the incomplete beta, and t table values).

/// Lanczos coefficients for g = 7, n = 9 (Godfrey's set, as used by Boost
/// and Numerical Recipes 3rd ed. section 6.1); relative error about 1e-15
/// for positive arguments.
const LANCZOS_G: f64 = 7.0;
const LANCZOS_COEFFICIENTS: [f64; 9] = [
    0.999_999_999_999_809_9,
    676.520_368_121_885_1,
    -1_259.139_216_722_402_8,
    771.323_428_777_653_1,
    -176.615_029_162_140_6,
    12.507_343_278_686_905,
    -0.138_571_095_265_720_12,
    9.984_369_578_019_572e-6,
    1.505_632_735_149_311_6e-7,
];

/// Natural logarithm of the gamma function, ln Γ(x), for x > 0.
///
/// Lanczos approximation Γ(x) = √(2π) t^(x-1/2) e^(-t) A(x) with
/// t = x + g - 1/2; arguments below 0.5 go through the reflection formula.
/// Returns NaN for x <= 0 or non-finite x (never reached from this module,
/// whose arguments are half degrees of freedom >= 0.5).
pub fn ln_gamma(x: f64) -> f64 {
    if !(x.is_finite() && x > 0.0) {
        return f64::NAN;
    }
    if x < 0.5 {
        // Γ(x) Γ(1-x) = π / sin(πx)
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let z = x - 1.0;
    let mut series = LANCZOS_COEFFICIENTS[0];
    for (i, c) in LANCZOS_COEFFICIENTS.iter().enumerate().skip(1) {
        series += c / (z + i as f64);
    }
    let t = z + LANCZOS_G + 0.5;
    0.5 * (2.0 * std::f64::consts::PI).ln() + (z + 0.5) * t.ln() - t + series.ln()
}

/// ln B(a, b) = ln Γ(a) + ln Γ(b) - ln Γ(a+b).
fn ln_beta(a: f64, b: f64) -> f64 {
    ln_gamma(a) + ln_gamma(b) - ln_gamma(a + b)
}

/// Continued fraction for the incomplete beta function (modified Lentz,
/// Numerical Recipes 3rd ed. eq. 6.4.5); converges fast for
/// x < (a+1)/(a+b+2).
fn beta_continued_fraction(a: f64, b: f64, x: f64) -> f64 {
    const TINY: f64 = 1e-300;
    const EPS: f64 = 1e-16;
    const MAX_ITER: usize = 10_000;
    let qab = a + b;
    let qap = a + 1.0;
    let qam = a - 1.0;
    let mut c = 1.0;
    let mut d = 1.0 - qab * x / qap;
    if d.abs() < TINY {
        d = TINY;
    }
    d = 1.0 / d;
    let mut h = d;
    for m in 1..=MAX_ITER {
        let m = m as f64;
        let m2 = 2.0 * m;
        let aa = m * (b - m) * x / ((qam + m2) * (a + m2));
        d = 1.0 + aa * d;
        if d.abs() < TINY {
            d = TINY;
        }
        c = 1.0 + aa / c;
        if c.abs() < TINY {
            c = TINY;
        }
        d = 1.0 / d;
        h *= d * c;
        let aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2));
        d = 1.0 + aa * d;
        if d.abs() < TINY {
            d = TINY;
        }
        c = 1.0 + aa / c;
        if c.abs() < TINY {
            c = TINY;
        }
        d = 1.0 / d;
        let delta = d * c;
        h *= delta;
        if (delta - 1.0).abs() < EPS {
            break;
        }
    }
    h
}

/// Regularized incomplete beta function I_x(a, b) = B(x; a, b) / B(a, b)
/// for a, b > 0 and 0 <= x <= 1 (NaN outside that domain).
///
/// Uses the continued fraction on whichever of I_x(a,b) and
/// 1 - I_(1-x)(b,a) converges fast, so both tails keep their relative
/// accuracy.
pub fn regularized_incomplete_beta(x: f64, a: f64, b: f64) -> f64 {
    if !(a > 0.0 && b > 0.0 && a.is_finite() && b.is_finite() && (0.0..=1.0).contains(&x)) {
        return f64::NAN;
    }
    if x == 0.0 {
        return 0.0;
    }
    if x == 1.0 {
        return 1.0;
    }
    let ln_front = a * x.ln() + b * (-x).ln_1p() - ln_beta(a, b);
    if x < (a + 1.0) / (a + b + 2.0) {
        ln_front.exp() * beta_continued_fraction(a, b, x) / a
    } else {
        1.0 - ln_front.exp() * beta_continued_fraction(b, a, 1.0 - x) / b
    }
}

/// Two-sided p-value of Student's t: P(|T| >= |t|) for T ~ t(df), df > 0.
///
/// P = I_(df/(df+t²))(df/2, 1/2), computed directly in the tail so that
/// small p-values keep their relative accuracy. Returns NaN for df <= 0 or
/// non-finite t; 0 for infinite t.
pub fn student_t_two_sided_p(t: f64, df: f64) -> f64 {
    if t.is_nan() || df.is_nan() || df <= 0.0 {
        return f64::NAN;
    }
    if t.is_infinite() {
        return 0.0;
    }
    let t2 = t * t;
    // df/(df+t²) written to avoid 1 - (tiny) cancellation for large |t|.
    let x = df / (df + t2);
    regularized_incomplete_beta(x, 0.5 * df, 0.5).clamp(0.0, 1.0)
}

/// Bonferroni correction: is `p` significant at family-wise level `alpha`
/// over `n_comparisons` tests, i.e. p < alpha / n_comparisons?
/// `n_comparisons` = 0 is treated as 1.
pub fn bonferroni_significant(p: f64, alpha: f64, n_comparisons: usize) -> bool {
    p < alpha / n_comparisons.max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rel(a: f64, b: f64) -> f64 {
        (a - b).abs() / b.abs().max(1e-300)
    }

    #[test]
    fn ln_gamma_known_values() {
        // Γ(n) = (n-1)!, Γ(1/2) = √π.
        let mut factorial = 1.0_f64;
        for n in 1..30 {
            if n > 1 {
                factorial *= (n - 1) as f64;
            }
            assert!((ln_gamma(n as f64) - factorial.ln()).abs() < 1e-13 * factorial.ln().max(1.0));
        }
        let sqrt_pi_ln = 0.5 * std::f64::consts::PI.ln();
        assert!((ln_gamma(0.5) - sqrt_pi_ln).abs() < 1e-14);
        // Γ(x+1) = x Γ(x) across the reflection boundary.
        for &x in &[0.1, 0.3, 0.7, 2.5, 17.25, 123.5] {
            let lhs = ln_gamma(x + 1.0);
            let rhs = x.ln() + ln_gamma(x);
            assert!((lhs - rhs).abs() < 1e-12 * lhs.abs().max(1.0), "x = {x}");
        }
    }

    #[test]
    fn incomplete_beta_closed_forms_and_identities() {
        for &x in &[1e-6, 0.01, 0.2, 0.5, 0.77, 0.999] {
            for &a in &[0.5, 1.0, 2.5, 7.0, 40.0] {
                // I_x(a, 1) = x^a, I_x(1, b) = 1 - (1-x)^b.
                assert!(rel(regularized_incomplete_beta(x, a, 1.0), x.powf(a)) < 1e-12);
                let one_b = -(a * (-x).ln_1p()).exp_m1();
                assert!(rel(regularized_incomplete_beta(x, 1.0, a), one_b) < 1e-12);
                for &b in &[0.5, 3.0, 12.5] {
                    // I_x(a, b) + I_(1-x)(b, a) = 1.
                    let s = regularized_incomplete_beta(x, a, b)
                        + regularized_incomplete_beta(1.0 - x, b, a);
                    assert!((s - 1.0).abs() < 1e-13, "x {x} a {a} b {b}: {s}");
                }
            }
        }
        for &a in &[0.5, 1.0, 3.0, 50.0, 500.0] {
            assert!((regularized_incomplete_beta(0.5, a, a) - 0.5).abs() < 1e-12);
        }
        assert!(regularized_incomplete_beta(1.5, 1.0, 1.0).is_nan());
        assert!(regularized_incomplete_beta(0.5, 0.0, 1.0).is_nan());
    }

    #[test]
    fn student_t_closed_forms() {
        // df = 1 (Cauchy): P = 1 - 2 atan(|t|)/π; df = 2: P = 1 - |t|/√(2+t²).
        for &t in &[0.0, 0.1, 0.5, 1.0, 2.0, 5.0, 30.0, 1e3] {
            let p1 = 1.0 - 2.0 * f64::atan(t) / std::f64::consts::PI;
            assert!(rel(student_t_two_sided_p(t, 1.0), p1) < 1e-10, "t {t}");
            let p2 = 1.0 - t / (2.0 + t * t).sqrt();
            assert!(rel(student_t_two_sided_p(-t, 2.0), p2) < 1e-9, "t {t}");
        }
        // Far tail of df = 2 where 1 - |t|/√(2+t²) cancels: use the series
        // P = 1/t² - 3/(2 t⁴) + ... for t = 1e4.
        let t: f64 = 1e4;
        let p_series = 1.0 / (t * t) - 1.5 / t.powi(4);
        assert!(rel(student_t_two_sided_p(t, 2.0), p_series) < 1e-10);
    }

    #[test]
    fn student_t_table_values() {
        // Quantiles t_(1-α/2, df) from scipy.stats.t.ppf (scipy 1.x, Boost
        // backend; also the classic t tables to their printed 3 decimals):
        // at those t the two-sided p is α exactly.
        let table = [
            (2.228_138_851_986_274, 10.0, 0.05),
            (3.169_272_672_616_95, 10.0, 0.01),
            (2.085_963_447_265_864, 20.0, 0.05),
            (2.042_272_456_301_237_8, 30.0, 0.05),
            (4.032_142_983_555_228, 5.0, 0.01),
            (12.706_204_736_174_694, 1.0, 0.05),
            (1.983_971_518_523_551_8, 100.0, 0.05),
            (3.400_192_428_088_918_6, 1000.0, 0.000_7),
        ];
        for (t, df, alpha) in table {
            let p = student_t_two_sided_p(t, df);
            assert!(rel(p, alpha) < 1e-9, "t {t} df {df}: p {p} vs {alpha}");
        }
        // Large df tends to the normal: two-sided p at z = 1.959963984540054
        // is 0.05.
        let p = student_t_two_sided_p(1.959_963_984_540_054, 1e7);
        assert!(rel(p, 0.05) < 1e-5, "{p}");
    }

    #[test]
    fn bonferroni() {
        assert!(bonferroni_significant(0.004, 0.05, 12));
        assert!(!bonferroni_significant(0.0042, 0.05, 12));
        assert!(bonferroni_significant(0.04, 0.05, 0));
    }
}
