//! Linear mixed model with one random intercept, fitted by REML or ML.
//!
//! Model: y = X β + Z b + e, b ~ N(0, σ_b² I_G), e ~ N(0, σ² I_n), Z the
//! 0/1 group indicators. With γ = σ_b²/σ² the covariance is V = σ² H,
//! H = I + γ Z Z', block diagonal: per group g of size n_g,
//! H_g = I + γ 11', H_g⁻¹ = I - w_g 11' with w_g = γ/(1 + n_g γ) and
//! |H_g| = 1 + n_g γ. So every quantity is a sum over groups of
//! precomputed sufficient statistics (s_g = X_g'1, t_g = y_g'1, n_g) and
//! an evaluation costs O(G p²) (O(n p) more for nearly exact fits, where
//! explicit residuals avoid cancellation), never an n x n matrix.
//!
//! β and σ² are profiled out (Pinheiro & Bates 2000, section 2.2;
//! statsmodels MixedLM uses the same profiled forms):
//! - A(γ) = X'H⁻¹X, β(γ) = A⁻¹ X'H⁻¹y, r = y - Xβ, q(γ) = r'H⁻¹r;
//! - ML: σ² = q/n, ℓ = -n/2 (ln 2π + 1 + ln(q/n)) - ½ ln|H|;
//! - REML: m = n - p, σ² = q/m,
//!   ℓ = -m/2 (ln 2π + 1 + ln(q/m)) - ½ ln|H| - ½ ln|A|
//!   (|A| with H, not V: the constant convention of statsmodels' `llf`,
//!   equal to the usual -½[m ln 2π + ln|V| + ln|X'V⁻¹X| + r'V⁻¹r]).
//!
//! The 1-D profile is maximised over γ >= 0: a log-spaced grid
//! (γ = 0 and 10^-8 ... 10^12) locates the best bracket, then Brent's root
//! finder solves the analytic score dℓ/dγ = 0 to ~1e-14 relative in γ.
//! At γ = 0 the score decides the boundary: dℓ/dγ(0) <= 0 means the
//! random-intercept variance estimate is 0 (`boundary = true`), a valid
//! answer. An optimum above 10^12 means the residual variance vanishes
//! ([`LmmError::ZeroResidualVariance`]).
//!
//! Inference as MATLAB's `fitlme` reports it: Cov(β) = σ² A⁻¹ =
//! (X'V⁻¹X)⁻¹ at the fitted variances, SE = sqrt(diag), t = β/SE, degrees
//! of freedom by the 'residual' method df = n - p (fitlme's default), and
//! two-sided p from Student's t with df. Known limit: residual df ignore
//! the grouping, so they are liberal for between-subject effects;
//! Satterthwaite / Kenward-Roger are not implemented.

use nalgebra::{DMatrix, DVector};

use super::design::Design;
use crate::linalg::Cholesky;
use super::error::LmmError;
use super::special::{bonferroni_significant, student_t_two_sided_p};

/// Fitting criterion.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Method {
    /// Restricted maximum likelihood (default; unbiased variances in
    /// balanced designs).
    #[default]
    #[serde(rename = "REML")]
    Reml,
    /// Maximum likelihood (for likelihood-ratio tests of fixed effects).
    #[serde(rename = "ML")]
    Ml,
}

impl Method {
    /// `"REML"` or `"ML"`.
    pub fn as_str(self) -> &'static str {
        match self {
            Method::Reml => "REML",
            Method::Ml => "ML",
        }
    }
}

impl std::str::FromStr for Method {
    type Err = String;
    /// `reml` or `ml`, any case.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "reml" => Ok(Method::Reml),
            "ml" => Ok(Method::Ml),
            other => Err(format!("unknown method {other:?}: expected reml or ml")),
        }
    }
}

/// The degrees-of-freedom method used for t tests.
pub const DF_METHOD: &str = "residual";

/// One fixed effect's estimate and test.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FixedEffect {
    /// Design column name (`Intercept`, `Condition[T.insole]`, ...).
    pub term: String,
    /// Estimate β_j, in the response's unit (per covariate unit).
    pub estimate: f64,
    /// Standard error sqrt((X'V⁻¹X)⁻¹_jj) at the fitted variances.
    pub se: f64,
    /// Degrees of freedom n - p.
    pub df: f64,
    /// t = estimate / se.
    pub t: f64,
    /// Two-sided p-value from Student's t with `df`.
    pub p: f64,
}

/// A fitted model.
#[derive(Debug, Clone)]
pub struct LmmFit {
    /// REML or ML.
    pub method: Method,
    /// Fixed effects in design-column order.
    pub fixed: Vec<FixedEffect>,
    /// Covariance of the fixed-effect estimates, (X'V⁻¹X)⁻¹, p x p.
    pub fixed_covariance: DMatrix<f64>,
    /// σ_b², response unit squared.
    pub random_intercept_variance: f64,
    /// σ², response unit squared.
    pub residual_variance: f64,
    /// γ = σ_b²/σ².
    pub variance_ratio: f64,
    /// Maximised REML or ML log-likelihood (statsmodels' constants).
    pub log_likelihood: f64,
    /// True when σ_b² = 0 is the constrained optimum.
    pub boundary: bool,
    /// Number of observations n.
    pub n_obs: usize,
    /// Number of groups G.
    pub n_groups: usize,
    /// Profile evaluations spent.
    pub evaluations: usize,
}

impl LmmFit {
    /// Bonferroni: for each fixed effect, p < alpha / n_comparisons.
    pub fn bonferroni_significant(&self, alpha: f64, n_comparisons: usize) -> Vec<bool> {
        self.fixed
            .iter()
            .map(|f| bonferroni_significant(f.p, alpha, n_comparisons))
            .collect()
    }

    /// The JSON the CLI writes: `{fixed: [{term, estimate, se, df, t, p}],
    /// random_intercept_variance, residual_variance, log_likelihood,
    /// method, n_obs, n_groups, df_method}`.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "fixed": self.fixed,
            "random_intercept_variance": self.random_intercept_variance,
            "residual_variance": self.residual_variance,
            "log_likelihood": self.log_likelihood,
            "method": self.method.as_str(),
            "n_obs": self.n_obs,
            "n_groups": self.n_groups,
            "df_method": DF_METHOD,
        })
    }
}

/// The model's fixed data: design plus per-group sufficient statistics.
/// Built once per fit, never changed.
///
/// Internally the non-intercept columns are centred and scaled to unit
/// root-mean-square, X_s = X M D (M subtracts column means m_j, D = diag(d_j),
/// d_j = 1/rms_j), so that A = X_s'H⁻¹X_s is well conditioned even for a
/// covariate like 1000 ± 1; β = M D β_s, Cov(β) = (MD) Cov(β_s) (MD)', and
/// ln|X'H⁻¹X| = ln|A_s| - 2 Σ ln d_j. The likelihood is unchanged.
#[derive(Debug, Clone)]
pub struct ProfileModel<'a> {
    design: &'a Design,
    /// X M D, n x p.
    x_scaled: DMatrix<f64>,
    /// m_j (0 for the intercept).
    column_means: Vec<f64>,
    /// d_j (1 for the intercept).
    column_scales: Vec<f64>,
    /// 2 Σ ln d_j.
    log_det_scaling: f64,
    /// ȳ; the profile works with y - ȳ (absorbed by the intercept).
    response_mean: f64,
    /// y - ȳ.
    response_centred: Vec<f64>,
    /// X_s'X_s, p x p.
    xtx: DMatrix<f64>,
    /// X_s'(y - ȳ).
    xty: DVector<f64>,
    /// Column sums of X_s per group, p x G.
    group_x_sums: DMatrix<f64>,
    /// Sums of y - ȳ per group.
    group_y_sums: Vec<f64>,
    /// Group sizes n_g.
    group_sizes: Vec<f64>,
    /// Σ (y - ȳ)², the scale against which q counts as zero.
    response_scatter: f64,
    method: Method,
}

/// Preallocated buffers of one profile evaluation.
#[derive(Debug, Clone)]
pub struct ProfileWorkspace {
    /// A = X'H⁻¹X (lower triangle, column-major), then its Cholesky
    /// factor L (crate::linalg).
    a: Cholesky,
    /// X'H⁻¹y, then β.
    beta: DVector<f64>,
    /// Solve buffer for s_g' A⁻¹ s_g.
    u: DVector<f64>,
    /// Residual sums per group.
    residual_sums: Vec<f64>,
    /// Residuals, for the nearly exact fits.
    residuals: Vec<f64>,
}

/// Values of the profile at one γ.
#[derive(Debug, Clone, Copy)]
pub struct ProfilePoint {
    /// γ.
    pub variance_ratio: f64,
    /// Profiled log-likelihood ℓ(γ).
    pub log_likelihood: f64,
    /// dℓ/dγ.
    pub score: f64,
    /// q = r'H⁻¹r.
    pub quadratic_form: f64,
}

impl<'a> ProfileModel<'a> {
    /// Precomputes the sufficient statistics of `design` (after
    /// [`Design::check_consistent`]).
    pub fn new(design: &'a Design, method: Method) -> Result<Self, LmmError> {
        design.check_consistent()?;
        let mut x = design.fixed.clone();
        let n_rows = x.nrows().max(1) as f64;
        let p = x.ncols();
        let mut column_means = vec![0.0; p];
        let mut column_scales = vec![1.0; p];
        for j in 1..p {
            let mut column = x.column_mut(j);
            let mean = column.sum() / n_rows;
            column.add_scalar_mut(-mean);
            let rms = (column.norm_squared() / n_rows).sqrt();
            let d = if rms > 0.0 && rms.is_finite() {
                1.0 / rms
            } else {
                1.0
            };
            column *= d;
            column_means[j] = mean;
            column_scales[j] = d;
        }
        let log_det_scaling = column_scales.iter().map(|d| 2.0 * d.ln()).sum();
        let g = design.n_groups();
        let n = design.n_obs().max(1) as f64;
        let response_mean = design.response.iter().sum::<f64>() / n;
        let response_centred: Vec<f64> =
            design.response.iter().map(|v| v - response_mean).collect();
        let y = DVector::from_column_slice(&response_centred);
        let xtx = x.tr_mul(&x);
        let xty = x.tr_mul(&y);
        let mut group_x_sums = DMatrix::zeros(p, g);
        let mut group_y_sums = vec![0.0; g];
        let mut group_sizes = vec![0.0; g];
        for (i, &gi) in design.group_of_row.iter().enumerate() {
            for j in 0..p {
                group_x_sums[(j, gi)] += x[(i, j)];
            }
            group_y_sums[gi] += response_centred[i];
            group_sizes[gi] += 1.0;
        }
        let response_scatter = y.norm_squared();
        Ok(ProfileModel {
            design,
            response_mean,
            response_centred,
            x_scaled: x,
            column_means,
            column_scales,
            log_det_scaling,
            xtx,
            xty,
            group_x_sums,
            group_y_sums,
            group_sizes,
            response_scatter,
            method,
        })
    }

    /// Buffers for [`ProfileModel::evaluate`].
    pub fn workspace(&self) -> ProfileWorkspace {
        let p = self.xtx.nrows();
        ProfileWorkspace {
            a: Cholesky::new(p),
            beta: DVector::zeros(p),
            u: DVector::zeros(p),
            residual_sums: vec![0.0; self.group_sizes.len()],
            residuals: vec![0.0; self.response_centred.len()],
        }
    }

    fn n_obs(&self) -> f64 {
        self.design.n_obs() as f64
    }

    /// Residual degrees of freedom of the criterion: n (ML) or n - p (REML).
    fn criterion_dof(&self) -> f64 {
        match self.method {
            Method::Ml => self.n_obs(),
            Method::Reml => (self.design.n_obs() - self.design.n_fixed()) as f64,
        }
    }

    /// ℓ(γ) and dℓ/dγ at γ >= 0; leaves A's Cholesky factor and β in `ws`.
    /// Equations in the module doc; the score is
    /// dℓ/dγ = (k/2q) Σ R_g²/(1+n_gγ)² - ½ Σ n_g/(1+n_gγ)
    ///         [+ ½ Σ s_g'A⁻¹s_g/(1+n_gγ)² for REML],
    /// k = n (ML) or n - p (REML), R_g the residual sum of group g.
    pub fn evaluate(
        &self,
        gamma: f64,
        ws: &mut ProfileWorkspace,
    ) -> Result<ProfilePoint, LmmError> {
        let p = self.xtx.nrows();
        let x = &self.x_scaled;
        if ws.a.capacity() != p
            || ws.residual_sums.len() != self.group_sizes.len()
            || ws.residuals.len() != self.response_centred.len()
        {
            return Err(LmmError::InvalidDesign {
                reason: "workspace made for another model".into(),
            });
        }
        let a = ws.a.matrix_mut(p);
        a.copy_from_slice(self.xtx.as_slice());
        ws.beta.copy_from(&self.xty);
        let mut log_det_h = 0.0;
        for (g, &n_g) in self.group_sizes.iter().enumerate() {
            let w = gamma / (1.0 + n_g * gamma);
            log_det_h += (n_g * gamma).ln_1p();
            let t_g = self.group_y_sums[g];
            for j in 0..p {
                let s_j = self.group_x_sums[(j, g)];
                ws.beta[j] -= w * s_j * t_g;
                for i in j..p {
                    a[i + p * j] -= w * self.group_x_sums[(i, g)] * s_j;
                }
            }
        }
        let not_finite = LmmError::NonFiniteLikelihood {
            variance_ratio: gamma,
        };
        if ws.a.factor().is_err() {
            return Err(not_finite);
        }
        ws.a.solve_in_place(ws.beta.as_mut_slice());
        // Residual sums R_g = t_g - s_g'β and r'r = y'y - 2β'X'y + β'X'Xβ
        // from the sufficient statistics: O(G p + p²), independent of n.
        let mut explained = 0.0;
        for j in 0..p {
            let mut xtx_beta = 0.0;
            for i in 0..p {
                let (r, c) = if i >= j { (i, j) } else { (j, i) };
                xtx_beta += self.xtx[(r, c)] * ws.beta[i];
            }
            explained += ws.beta[j] * (2.0 * self.xty[j] - xtx_beta);
        }
        let residual_squares = self.response_scatter - explained;
        for (g, r_g) in ws.residual_sums.iter_mut().enumerate() {
            *r_g = self.group_y_sums[g]
                - (0..p)
                    .map(|j| self.group_x_sums[(j, g)] * ws.beta[j])
                    .sum::<f64>();
        }
        let mut q = residual_squares;
        for (g, &n_g) in self.group_sizes.iter().enumerate() {
            let r_g = ws.residual_sums[g];
            q -= gamma / (1.0 + n_g * gamma) * r_g * r_g;
        }
        // Both differences cancel when the fit is nearly exact (r'r << y'y)
        // or σ² << σ_b² (q << r'r). Then use explicit residuals (O(n p)) and
        // the form without cancellation
        // q = Σ_i (r_i - r̄_g)² + Σ_g R_g² / (n_g (1 + n_g γ)).
        if !(residual_squares > 1e-6 * self.response_scatter && q > 1e-6 * residual_squares) {
            ws.residual_sums.iter_mut().for_each(|r| *r = 0.0);
            for (i, &g) in self.design.group_of_row.iter().enumerate() {
                let mut r = self.response_centred[i];
                for j in 0..p {
                    r -= x[(i, j)] * ws.beta[j];
                }
                ws.residuals[i] = r;
                ws.residual_sums[g] += r;
            }
            q = 0.0;
            for (i, &g) in self.design.group_of_row.iter().enumerate() {
                let deviation = ws.residuals[i] - ws.residual_sums[g] / self.group_sizes[g];
                q += deviation * deviation;
            }
            for (g, &n_g) in self.group_sizes.iter().enumerate() {
                let r_g = ws.residual_sums[g];
                q += r_g * r_g / (n_g * (1.0 + n_g * gamma));
            }
        }
        let mut score_r = 0.0;
        let mut score_h = 0.0;
        let mut score_a = 0.0;
        for (g, &n_g) in self.group_sizes.iter().enumerate() {
            let d = 1.0 + n_g * gamma;
            let r_g = ws.residual_sums[g];
            score_r += r_g * r_g / (d * d);
            score_h += n_g / d;
            if self.method == Method::Reml {
                for j in 0..p {
                    ws.u[j] = self.group_x_sums[(j, g)];
                }
                ws.a.solve_in_place(ws.u.as_mut_slice());
                let quad: f64 = (0..p).map(|j| self.group_x_sums[(j, g)] * ws.u[j]).sum();
                score_a += quad / (d * d);
            }
        }
        // Rounding leaves q ~ n ε² y² for an exact fit; 1e-20 of the scatter
        // is far above that and far below any real residual variance.
        if q.is_nan() || q <= 1e-20 * self.response_scatter {
            return Err(LmmError::ZeroResidualVariance {
                grouping: self.design.grouping_name.clone(),
                variance_ratio: gamma,
            });
        }
        let k = self.criterion_dof();
        let two_pi = 2.0 * std::f64::consts::PI;
        let mut ll = -0.5 * k * (two_pi.ln() + 1.0 + (q / k).ln()) - 0.5 * log_det_h;
        let mut score = 0.5 * k / q * score_r - 0.5 * score_h;
        if self.method == Method::Reml {
            let log_det_a: f64 =
                (0..p).map(|j| 2.0 * ws.a.factor_diagonal(j).ln()).sum::<f64>() - self.log_det_scaling;
            ll -= 0.5 * log_det_a;
            score += 0.5 * score_a;
        }
        if !(ll.is_finite() && score.is_finite() && q > 0.0) {
            return Err(not_finite);
        }
        Ok(ProfilePoint {
            variance_ratio: gamma,
            log_likelihood: ll,
            score,
            quadratic_form: q,
        })
    }
}

impl ProfileModel<'_> {
    /// β and (X'H⁻¹X)⁻¹ in the original parametrisation, from the state
    /// [`ProfileModel::evaluate`] left in `ws`.
    fn fixed_effects(&self, ws: &mut ProfileWorkspace) -> (DVector<f64>, DMatrix<f64>) {
        let p = ws.beta.len();
        // T = M D: column j >= 1 is d_j (e_j - m_j e_0).
        let mut t = DMatrix::<f64>::identity(p, p);
        for j in 1..p {
            t[(j, j)] = self.column_scales[j];
            t[(0, j)] = -self.column_means[j] * self.column_scales[j];
        }
        let mut a_inv = DMatrix::zeros(p, p);
        let mut unit = DVector::zeros(p);
        for j in 0..p {
            unit.fill(0.0);
            unit[j] = 1.0;
            ws.a.solve_in_place(unit.as_mut_slice());
            a_inv.set_column(j, &unit);
        }
        let mut beta_scaled = ws.beta.clone();
        beta_scaled[0] += self.response_mean;
        let beta = &t * beta_scaled;
        let cov = &t * a_inv * t.transpose();
        (beta, cov)
    }
}

/// Largest variance ratio searched; above it σ² is taken as zero.
const MAX_VARIANCE_RATIO: f64 = 1e12;
/// Smallest positive grid point.
const MIN_VARIANCE_RATIO: f64 = 1e-8;
/// Grid points per decade of γ.
const GRID_PER_DECADE: usize = 2;

/// Brent's root finder (Brent 1973, ch. 4 "zero"; as in netlib zeroin) on
/// the score over [lo, hi] with score(lo) > 0 > score(hi).
fn find_score_root(
    model: &ProfileModel<'_>,
    ws: &mut ProfileWorkspace,
    lo: ProfilePoint,
    hi: ProfilePoint,
    evaluations: &mut usize,
) -> Result<ProfilePoint, LmmError> {
    let (mut a, mut fa) = (lo.variance_ratio, lo.score);
    let (mut b, mut fb) = (hi.variance_ratio, hi.score);
    let mut best = hi;
    let (mut c, mut fc) = (a, fa);
    let mut d = b - a;
    let mut e = d;
    for _ in 0..200 {
        if (fb > 0.0) == (fc > 0.0) {
            c = a;
            fc = fa;
            d = b - a;
            e = d;
        }
        if fc.abs() < fb.abs() {
            a = b;
            b = c;
            c = a;
            fa = fb;
            fb = fc;
            fc = fa;
        }
        let tol = 2.0 * f64::EPSILON * b.abs() + 1e-300;
        let m = 0.5 * (c - b);
        if m.abs() <= tol || fb == 0.0 {
            break;
        }
        if e.abs() >= tol && fa.abs() > fb.abs() {
            let s = fb / fa;
            let (mut pp, mut qq);
            if a == c {
                pp = 2.0 * m * s;
                qq = 1.0 - s;
            } else {
                let qa = fa / fc;
                let r = fb / fc;
                pp = s * (2.0 * m * qa * (qa - r) - (b - a) * (r - 1.0));
                qq = (qa - 1.0) * (r - 1.0) * (s - 1.0);
            }
            if pp > 0.0 {
                qq = -qq;
            } else {
                pp = -pp;
            }
            if 2.0 * pp < (3.0 * m * qq - (tol * qq).abs()).min((e * qq).abs()) {
                e = d;
                d = pp / qq;
            } else {
                d = m;
                e = m;
            }
        } else {
            d = m;
            e = m;
        }
        a = b;
        fa = fb;
        b += if d.abs() > tol { d } else { tol.copysign(m) };
        let point = model.evaluate(b, ws)?;
        *evaluations += 1;
        fb = point.score;
        best = point;
    }
    if best.variance_ratio != b {
        best = model.evaluate(b, ws)?;
        *evaluations += 1;
    }
    Ok(best)
}

/// Maximises the profiled criterion over γ >= 0.
fn maximise_profile(
    model: &ProfileModel<'_>,
    ws: &mut ProfileWorkspace,
    evaluations: &mut usize,
) -> Result<(ProfilePoint, bool), LmmError> {
    let decades = (MAX_VARIANCE_RATIO / MIN_VARIANCE_RATIO).log10().round() as usize;
    let n_grid = decades * GRID_PER_DECADE + 2;
    let gamma_at = |k: usize| -> f64 {
        if k == 0 {
            0.0
        } else {
            MIN_VARIANCE_RATIO * 10f64.powf((k - 1) as f64 / GRID_PER_DECADE as f64)
        }
    };
    let mut best_k = 0;
    let mut best = model.evaluate(0.0, ws)?;
    *evaluations += 1;
    let at_zero = best;
    // X'H⁻¹X loses conditioning as γ grows (between-group columns such as
    // the intercept scale like 1/γ), so the scan stops at the first γ where
    // the evaluation fails; an optimum that far up is an error.
    let mut n_valid = n_grid;
    let mut failure = None;
    for k in 1..n_grid {
        *evaluations += 1;
        match model.evaluate(gamma_at(k), ws) {
            Ok(point) => {
                if point.log_likelihood > best.log_likelihood {
                    best = point;
                    best_k = k;
                }
            }
            Err(e) => {
                n_valid = k;
                failure = Some(e);
                break;
            }
        }
    }
    if best_k == 0 && at_zero.score <= 0.0 {
        return Ok((at_zero, true));
    }
    if best_k + 1 >= n_valid {
        let grouping = model.design.grouping_name.clone();
        return Err(match failure {
            Some(LmmError::ZeroResidualVariance { variance_ratio, .. })
            | Some(LmmError::NonFiniteLikelihood { variance_ratio }) => {
                LmmError::ZeroResidualVariance {
                    grouping,
                    variance_ratio,
                }
            }
            Some(other) => other,
            None => LmmError::ZeroResidualVariance {
                grouping,
                variance_ratio: MAX_VARIANCE_RATIO,
            },
        });
    }
    let lo = model.evaluate(gamma_at(best_k.saturating_sub(1)), ws)?;
    let hi = model.evaluate(gamma_at(best_k + 1), ws)?;
    *evaluations += 2;
    // Choose the sub-bracket around the best point whose ends change sign.
    let (lo, hi) = if best.score > 0.0 {
        (best, hi)
    } else {
        (lo, best)
    };
    if !(lo.score > 0.0 && hi.score < 0.0) {
        // Score of the best point is exactly 0, or the bracket holds no
        // sign change because the maximum is at γ = 0 (lo is γ = 0 with a
        // non-positive score).
        if lo.variance_ratio == 0.0 && lo.score <= 0.0 && lo.log_likelihood >= best.log_likelihood {
            return Ok((at_zero, true));
        }
        return Ok((best, false));
    }
    let root = find_score_root(model, ws, lo, hi, evaluations)?;
    if root.log_likelihood + 1e-12 * root.log_likelihood.abs() < best.log_likelihood {
        return Ok((best, false));
    }
    Ok((root, false))
}

/// Fits the model of `design` by `method`.
pub fn fit(design: &Design, method: Method) -> Result<LmmFit, LmmError> {
    let model = ProfileModel::new(design, method)?;
    let mut ws = model.workspace();
    let mut evaluations = 0;
    let (optimum, boundary) = maximise_profile(&model, &mut ws, &mut evaluations)?;
    // Leave A's factor and β at the optimum in the workspace.
    let gamma = if boundary {
        0.0
    } else {
        optimum.variance_ratio
    };
    let point = model.evaluate(gamma, &mut ws)?;
    evaluations += 1;
    let n = design.n_obs();
    let p = design.n_fixed();
    let residual_variance = point.quadratic_form / model.criterion_dof();
    let random_intercept_variance = gamma * residual_variance;
    let (beta, a_inv) = model.fixed_effects(&mut ws);
    let covariance = a_inv * residual_variance;
    let df = (n - p) as f64;
    let fixed = (0..p)
        .map(|j| {
            let estimate = beta[j];
            let se = covariance[(j, j)].sqrt();
            let t = estimate / se;
            FixedEffect {
                term: design.term_names.get(j).cloned().unwrap_or_default(),
                estimate,
                se,
                df,
                t,
                p: student_t_two_sided_p(t, df),
            }
        })
        .collect();
    Ok(LmmFit {
        method,
        fixed,
        fixed_covariance: covariance,
        random_intercept_variance,
        residual_variance,
        variance_ratio: gamma,
        log_likelihood: point.log_likelihood,
        boundary,
        n_obs: n,
        n_groups: design.n_groups(),
        evaluations,
    })
}
