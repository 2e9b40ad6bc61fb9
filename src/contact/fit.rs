//! Ellipsoid fit by linear least squares on the quadric (thesis 5.2 / A.2,
//! as corrected in docs/method.md 4.4).
//!
//! The printed form A x^2 + B y^2 + C z^2 + 2D xy + 2E xz + 2F yz + 2G x +
//! 2H y + 2I z + J = 1 has the trivial solution J = 1. We fit on
//! coordinates centred on the points' mean and scaled by their RMS radius,
//! then solve the nine parameters A..I with right-hand side 1 (J = 0): the
//! quadric x^T M x + 2 b^T x = 1. This normalisation is valid whenever the
//! centroid lies strictly inside the ellipsoid, which holds for any point set
//! on an ellipsoid's surface (the centroid is in the points' convex hull,
//! which is inside the convex ellipsoid) and so for the sole caps fitted
//! here. Noise-free points on an ellipsoid therefore give it back exactly.
//!
//! The quadric is an ellipsoid iff M's eigenvalues lambda_i all have the
//! sign of the level k = 1 + b^T M^-1 b; then the centre is -M^-1 b and the
//! semi-axes are sqrt(k / lambda_i). Fits that are not ellipsoids, are
//! rank deficient, or have implausible semi-axes are rejected with the
//! reason, and the next, more constrained fit is tried: axis-aligned
//! (6 parameters, axes along a given frame, here the plate's) and then a
//! sphere (4 parameters).

use nalgebra::{DMatrix, DVector, Matrix3, Rotation3, SymmetricEigen, Vector3};
use serde::{Deserialize, Serialize};

/// Which quadric was fitted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FitKind {
    /// Nine parameters: any orientation.
    General,
    /// Six parameters: axes along the given frame.
    AxisAligned,
    /// Four parameters: a sphere.
    Sphere,
    /// Geometric fallback for very sparse regions (our choice, not the
    /// thesis'): the sphere through the cloud's lowest point whose cap has
    /// the cloud's depth h and half-width rho, R = (rho^2 + h^2) / (2 h),
    /// centred over the depth-weighted centroid.
    CapSphere,
}

/// Why a fit was not accepted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "reason")]
pub enum FitRejection {
    /// Fewer points than the fit needs (options' minimum counts).
    TooFewPoints {
        /// Points needed.
        needed: usize,
        /// Points given.
        got: usize,
    },
    /// The design matrix is (numerically) rank deficient: points on a
    /// plane or a line, or duplicates.
    RankDeficient {
        /// Smallest / largest singular value.
        condition_ratio: f64,
    },
    /// The quadric is not an ellipsoid (hyperboloid, paraboloid, empty...).
    NotAnEllipsoid {
        /// Eigenvalues of the quadratic part (scaled coordinates).
        eigenvalues: [f64; 3],
        /// Level k of (x - x0)^T M (x - x0) = k.
        level: f64,
    },
    /// The points have no depth or no horizontal spread (cap sphere).
    Flat,
    /// An ellipsoid, but with a semi-axis outside the plausible range.
    Implausible {
        /// Its semi-axes, m.
        semi_axes_m: [f64; 3],
    },
}

/// Options of the fit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FitOptions {
    /// Minimum points for the general fit (9 parameters); default 15
    /// (two thirds more points than parameters, so a few outliers cannot
    /// make the system square).
    pub min_points_general: usize,
    /// Minimum points for the axis-aligned fit (6 parameters); default 10.
    pub min_points_axis_aligned: usize,
    /// Minimum points for the sphere fit (4 parameters); default 6.
    pub min_points_sphere: usize,
    /// Minimum points for the cap-sphere fallback; default 3.
    pub min_points_cap_sphere: usize,
    /// [`super::fit_regions`] fits only the points whose pp_norm is at least
    /// this fraction of the region's largest; default 0 (all points, as the
    /// thesis). The summed pressure is bell-shaped: its low tails bend the
    /// cloud outwards (an inflection), which can turn the quadric into a
    /// hyperboloid; trimming them keeps the cap.
    pub min_region_pp_fraction: f64,
    /// Largest accepted semi-axis, m; default 0.5 (twice a foot's length:
    /// anything longer is a nearly flat fit, not a sole region).
    pub max_semi_axis_m: f64,
    /// Smallest accepted semi-axis, m; default 1e-3 (below a sensor pitch).
    pub min_semi_axis_m: f64,
    /// Rank test: smallest / largest singular value below this is rank
    /// deficient; default 1e-10.
    pub rank_tolerance: f64,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            min_points_general: 15,
            min_points_axis_aligned: 10,
            min_points_sphere: 6,
            min_points_cap_sphere: 3,
            min_region_pp_fraction: 0.0,
            max_semi_axis_m: 0.5,
            min_semi_axis_m: 1e-3,
            rank_tolerance: 1e-10,
        }
    }
}

/// A fitted ellipsoid in the frame of the points (the lab).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FittedEllipsoid {
    /// Which fit it is.
    pub kind: FitKind,
    /// Centre, m.
    pub centre_m: Vector3<f64>,
    /// Semi-axis directions (columns), a proper rotation.
    pub axes: Rotation3<f64>,
    /// Semi-axis lengths, m.
    pub semi_axes_m: Vector3<f64>,
    /// Points used.
    pub point_count: usize,
    /// RMS of the algebraic residual (scaled coordinates, dimensionless);
    /// None for the geometric cap sphere.
    pub rms_algebraic_residual: Option<f64>,
    /// RMS of the radial distance error |(x-c)^T A (x-c)|^(1/2) - 1 times
    /// the mean semi-axis, m: a rough geometric misfit.
    pub rms_radial_error_m: f64,
}

/// Fits an ellipsoid to `points`, trying the general, axis-aligned and
/// sphere fits in that order; `frame` gives the axes of the axis-aligned
/// fit (columns; here the plate's row axis, lab up and column axis).
/// Fits tried and rejected, each with the reason.
pub type Rejections = Vec<(FitKind, FitRejection)>;

/// Returns the accepted fit and the rejections before it, or all
/// rejections.
pub fn fit_ellipsoid(
    points: &[Vector3<f64>],
    frame: &Matrix3<f64>,
    options: &FitOptions,
) -> Result<(FittedEllipsoid, Rejections), Rejections> {
    let mut rejected = Vec::new();
    for kind in [
        FitKind::General,
        FitKind::AxisAligned,
        FitKind::Sphere,
        FitKind::CapSphere,
    ] {
        match fit_kind(points, frame, kind, options) {
            Ok(f) => return Ok((f, rejected)),
            Err(r) => rejected.push((kind, r)),
        }
    }
    Err(rejected)
}

/// One fit of a given kind (no fallback). For the cap sphere, the
/// frame's second column is the vertical (lab up).
pub fn fit_kind(
    points: &[Vector3<f64>],
    frame: &Matrix3<f64>,
    kind: FitKind,
    options: &FitOptions,
) -> Result<FittedEllipsoid, FitRejection> {
    let n = points.len();
    if kind == FitKind::CapSphere {
        return cap_sphere(points, &frame.column(1).into_owned(), options);
    }
    let needed = match kind {
        FitKind::CapSphere => options.min_points_cap_sphere,
        FitKind::General => options.min_points_general.max(9),
        FitKind::AxisAligned => options.min_points_axis_aligned.max(6),
        FitKind::Sphere => options.min_points_sphere.max(4),
    };
    if n < needed || points.iter().flatten().any(|v| !v.is_finite()) {
        return Err(FitRejection::TooFewPoints { needed, got: n });
    }
    // centre and scale: O(1) coordinates keep the design matrix conditioned
    let mean = points.iter().fold(Vector3::zeros(), |s, p| s + p) / n as f64;
    let scale = (points
        .iter()
        .map(|p| (p - mean).norm_squared())
        .sum::<f64>()
        / n as f64)
        .sqrt();
    if !(scale > 0.0) {
        return Err(FitRejection::RankDeficient {
            condition_ratio: 0.0,
        });
    }
    // axis-aligned fits work in the given frame's coordinates
    let basis = match kind {
        FitKind::AxisAligned => *frame,
        _ => Matrix3::identity(),
    };
    let q: Vec<Vector3<f64>> = points
        .iter()
        .map(|p| basis.transpose() * (p - mean) / scale)
        .collect();
    let design = quadric_design(&q, kind);
    let rhs = DVector::<f64>::from_element(n, 1.0);
    let svd = design.clone().svd(true, true);
    let smax = svd.singular_values.max();
    let smin = svd.singular_values.min();
    let ratio = if smax > 0.0 { smin / smax } else { 0.0 };
    if !(ratio > options.rank_tolerance) {
        return Err(FitRejection::RankDeficient {
            condition_ratio: ratio,
        });
    }
    let sol = svd
        .solve(&rhs, 0.0)
        .map_err(|_| FitRejection::RankDeficient {
            condition_ratio: ratio,
        })?;
    let rms_alg = ((&design * &sol - &rhs).norm_squared() / n as f64).sqrt();
    let (m, b) = quadric_matrices(&sol, kind);
    let eig = SymmetricEigen::new(m);
    let lam = eig.eigenvalues;
    let not_ellipsoid = |level: f64| FitRejection::NotAnEllipsoid {
        eigenvalues: [lam[0], lam[1], lam[2]],
        level,
    };
    let Some(m_inv) = m.try_inverse() else {
        return Err(not_ellipsoid(f64::NAN));
    };
    let centre_q = -(m_inv * b);
    let level = 1.0 + b.dot(&(m_inv * b));
    let same_sign = (lam.iter().all(|l| *l > 0.0) && level > 0.0)
        || (lam.iter().all(|l| *l < 0.0) && level < 0.0);
    if !same_sign {
        return Err(not_ellipsoid(level));
    }
    let semi = Vector3::new(
        (level / lam[0]).sqrt(),
        (level / lam[1]).sqrt(),
        (level / lam[2]).sqrt(),
    ) * scale;
    if semi
        .iter()
        .any(|a| !(a.is_finite() && *a <= options.max_semi_axis_m && *a >= options.min_semi_axis_m))
    {
        return Err(FitRejection::Implausible {
            semi_axes_m: [semi.x, semi.y, semi.z],
        });
    }
    let mut axes = basis * eig.eigenvectors;
    if axes.determinant() < 0.0 {
        // an ellipsoid is symmetric: flipping one axis keeps its shape
        axes.column_mut(2).neg_mut();
    }
    let axes = Rotation3::from_matrix_unchecked(axes);
    let centre_m = mean + basis * centre_q * scale;
    // geometric misfit
    let a_shape = axes.matrix()
        * Matrix3::from_diagonal(&semi.map(|a| 1.0 / (a * a)))
        * axes.matrix().transpose();
    let mean_axis = semi.mean();
    let rms_radial = (points
        .iter()
        .map(|p| {
            let d = p - centre_m;
            let r = d.dot(&(a_shape * d)).max(0.0).sqrt() - 1.0;
            r * r
        })
        .sum::<f64>()
        / n as f64)
        .sqrt()
        * mean_axis;
    Ok(FittedEllipsoid {
        kind,
        centre_m,
        axes,
        semi_axes_m: semi,
        point_count: n,
        rms_algebraic_residual: Some(rms_alg),
        rms_radial_error_m: rms_radial,
    })
}

/// The design matrix of the algebraic quadric fit `row(p) . x = 1` over
/// the normalised points `q`: general
/// `(x^2, y^2, z^2, 2xy, 2xz, 2yz, 2x, 2y, 2z)`, axis-aligned
/// `(x^2, y^2, z^2, 2x, 2y, 2z)`, sphere `(x^2 + y^2 + z^2, 2x, 2y, 2z)`.
fn quadric_design(q: &[Vector3<f64>], kind: FitKind) -> DMatrix<f64> {
    let cols = match kind {
        FitKind::General => 9,
        FitKind::AxisAligned => 6,
        FitKind::Sphere | FitKind::CapSphere => 4,
    };
    let mut design = DMatrix::<f64>::zeros(q.len(), cols);
    for (i, p) in q.iter().enumerate() {
        let (x, y, z) = (p.x, p.y, p.z);
        let row: &[f64] = match kind {
            FitKind::General => &[
                x * x,
                y * y,
                z * z,
                2.0 * x * y,
                2.0 * x * z,
                2.0 * y * z,
                2.0 * x,
                2.0 * y,
                2.0 * z,
            ],
            FitKind::AxisAligned => &[x * x, y * y, z * z, 2.0 * x, 2.0 * y, 2.0 * z],
            FitKind::Sphere | FitKind::CapSphere => {
                &[x * x + y * y + z * z, 2.0 * x, 2.0 * y, 2.0 * z]
            }
        };
        for (j, v) in row.iter().enumerate() {
            design[(i, j)] = *v;
        }
    }
    design
}

/// The quadric `p^T M p + 2 b . p = 1` of a solution of [`quadric_design`]'s
/// system: `(M, b)`.
fn quadric_matrices(sol: &DVector<f64>, kind: FitKind) -> (Matrix3<f64>, Vector3<f64>) {
    match kind {
        FitKind::General => (
            Matrix3::new(
                sol[0], sol[3], sol[4], sol[3], sol[1], sol[5], sol[4], sol[5], sol[2],
            ),
            Vector3::new(sol[6], sol[7], sol[8]),
        ),
        FitKind::AxisAligned => (
            Matrix3::from_diagonal(&Vector3::new(sol[0], sol[1], sol[2])),
            Vector3::new(sol[3], sol[4], sol[5]),
        ),
        FitKind::Sphere | FitKind::CapSphere => (
            Matrix3::from_diagonal_element(sol[0]),
            Vector3::new(sol[1], sol[2], sol[3]),
        ),
    }
}

/// The cap-sphere fallback (see [`FitKind::CapSphere`]); `up` is the
/// vertical unit vector.
fn cap_sphere(
    points: &[Vector3<f64>],
    up: &Vector3<f64>,
    options: &FitOptions,
) -> Result<FittedEllipsoid, FitRejection> {
    let n = points.len();
    let needed = options.min_points_cap_sphere.max(2);
    if n < needed || points.iter().flatten().any(|v| !v.is_finite()) || !(up.norm() > 0.0) {
        return Err(FitRejection::TooFewPoints { needed, got: n });
    }
    let up = up.normalize();
    let heights: Vec<f64> = points.iter().map(|p| p.dot(&up)).collect();
    let lowest = heights.iter().cloned().fold(f64::INFINITY, f64::min);
    let highest = heights.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let depth = highest - lowest;
    // depth-weighted horizontal centroid (deeper points weigh more)
    let mut c = Vector3::zeros();
    let mut wsum = 0.0;
    for (p, h) in points.iter().zip(&heights) {
        let w = highest - h;
        c += (p - up * p.dot(&up)) * w;
        wsum += w;
    }
    if !(depth > 0.0 && wsum > 0.0) {
        return Err(FitRejection::Flat);
    }
    c /= wsum;
    let rho = points
        .iter()
        .map(|p| ((p - up * p.dot(&up)) - c).norm())
        .fold(0.0, f64::max);
    if !(rho > 0.0) {
        return Err(FitRejection::Flat);
    }
    let r = (rho * rho + depth * depth) / (2.0 * depth);
    if !(r.is_finite() && r <= options.max_semi_axis_m && r >= options.min_semi_axis_m) {
        return Err(FitRejection::Implausible {
            semi_axes_m: [r, r, r],
        });
    }
    let centre_m = c + up * (lowest + r);
    let rms = (points
        .iter()
        .map(|p| ((p - centre_m).norm() - r).powi(2))
        .sum::<f64>()
        / n as f64)
        .sqrt();
    Ok(FittedEllipsoid {
        kind: FitKind::CapSphere,
        centre_m,
        axes: Rotation3::identity(),
        semi_axes_m: Vector3::repeat(r),
        point_count: n,
        rms_algebraic_residual: None,
        rms_radial_error_m: rms,
    })
}
