//! The generator's own sole: soft-tissue pads and an elastic-foundation
//! pressure written for the synthetic trials only.
//!
//! **Not the estimator's contact model** (docs/method.md 8, "inverse crime"):
//! nothing here is shared with `crate::contact`. The estimator fits four
//! ellipsoids to the measured pressure and four stiffnesses to the force;
//! this sole has its own seven pads (heel, lateral midfoot, three
//! metatarsal-head pads, hallux, lesser toes; a flat foot adds a medial
//! midfoot pad), each with its own
//! size, place and stiffness, on the model's bodies, and pads act in
//! parallel (their pressures add where they overlap).
//!
//! # Equations
//!
//! A pad is an ellipsoid with centre `c` (lab, m), body rotation `R` and
//! semi-axes `a = (a_x, a_y, a_z)` along its body's axes (m), shape matrix
//! `A = R diag(1/a^2) R^T`. Under a ground point `x` (lab y = 0) the
//! vertical line `x + y u` (u = lab up) meets the surface where
//! `(d + y u)^T A (d + y u) = 1`, `d = x - c`:
//! `a2 y^2 + b y + c0 = 0`, `a2 = u^T A u`, `b = 2 u^T A d`, `c0 = d^T A d - 1`.
//! The penetration is the thickness of the pad below the ground,
//! `pen = max(0, min(0, y_high) - y_low)` (docs/method.md 8), and the pad's
//! pressure is the elastic foundation `p = k pen` (Pa, k in Pa/m).
//!
//! The total force of a pad over the whole (continuous) ground is `k V`, V
//! the volume of the pad below the ground. With `h = sqrt(u^T A^-1 u)` the
//! pad's half-height along u and `s = depth / h` (0..2, depth = how far its
//! lowest point is below the ground), an affine map of the unit sphere
//! gives `V = pi a_x a_y a_z s^2 (1 - s / 3)` and the centroid of that cap
//! on the line from `c` to the lowest point `c - A^-1 u / h`, at
//! `3 (2 - s)^2 / (4 (3 - s))` of the way (the spherical-cap centroid).
//! Those give the force-plate GRF and its centre of pressure exactly, and
//! the vertical placement of the foot (see `super::gait`).
//!
//! Known limits: vertical pressure only (no shear, no free moment: the
//! GRF's shear is added by `super::gait`, step 5, not made by the pads); no
//! damping; the pad shapes are smooth ellipsoids, so footprints are
//! rounder than real ones.

use nalgebra::{Matrix3, Point3, Vector3};
use serde::Serialize;

use super::FootType;

/// One soft-tissue pad of the generator's sole (right foot; the left foot
/// mirrors `centre_at_neutral_m` in z).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SolePad {
    /// Name, for `truth.json`.
    pub name: &'static str,
    /// The model body it moves with.
    pub body: &'static str,
    /// Centre in the lab frame with all 14 coordinates at zero (right foot,
    /// foot centred on z = 0), m. Converted to the body frame at run time.
    pub centre_at_neutral_m: [f64; 3],
    /// Semi-axes along the body's x (forward), y (up), z (right), m.
    pub semi_axes_m: [f64; 3],
    /// Elastic-foundation modulus, Pa/m.
    pub stiffness_pa_per_m: f64,
}

/// The generator's sole for a foot type.
///
/// Positions: read off the built-in model's landmarks at its neutral pose
/// (heel pad under the calcaneal tuberosity, CCaD at lab x = -0.062 m; the
/// metatarsal heads along CMTI (x = 0.121, z = -0.046) to CMTV (x = 0.093,
/// z = 0.057); hallux under DFI (x = 0.173)), lowest points within about 1 mm
/// of the ground, so the foot sinks into them under load. Sizes:
/// heel imprint ~ 60-70 mm long and ~ 55 mm wide, forefoot pads ~ 35 mm,
/// typical barefoot footprints (Cavanagh PR, Rodgers MM (1987) J Biomech
/// 20(5):547-551, figure 1). Stiffness: within docs/method.md 4's range for
/// plantar soft tissue (E ~ 0.1-1 MPa over ~10 mm: 1e7-1e8 Pa/m), heel
/// and metatarsal heads stiffer than the arch; chosen here, not fitted.
///
/// Flat foot (pes planus): the midfoot pads are larger and reach lower
/// (the medial arch touches the ground), which is what raises the arch
/// index of a flat foot (Cavanagh & Rodgers 1987).
pub fn sole_pads(foot: FootType) -> Vec<SolePad> {
    let mut pads = vec![
        SolePad {
            name: "heel",
            body: "calcaneus",
            centre_at_neutral_m: [-0.034, 0.0205, 0.002],
            semi_axes_m: [0.040, 0.022, 0.029],
            stiffness_pa_per_m: 2.6e7,
        },
        SolePad {
            name: "metatarsal_head_1",
            body: "forefoot",
            centre_at_neutral_m: [0.119, 0.016, -0.036],
            semi_axes_m: [0.022, 0.015, 0.016],
            stiffness_pa_per_m: 3.2e7,
        },
        SolePad {
            name: "metatarsal_heads_2_3",
            body: "forefoot",
            centre_at_neutral_m: [0.116, 0.016, -0.006],
            semi_axes_m: [0.022, 0.015, 0.017],
            stiffness_pa_per_m: 3.4e7,
        },
        SolePad {
            name: "metatarsal_heads_4_5",
            body: "forefoot",
            centre_at_neutral_m: [0.098, 0.016, 0.030],
            semi_axes_m: [0.022, 0.015, 0.018],
            stiffness_pa_per_m: 2.8e7,
        },
        SolePad {
            name: "hallux",
            body: "toes",
            centre_at_neutral_m: [0.170, 0.011, -0.024],
            semi_axes_m: [0.017, 0.010, 0.013],
            stiffness_pa_per_m: 2.4e7,
        },
        SolePad {
            name: "lesser_toes",
            body: "toes",
            centre_at_neutral_m: [0.152, 0.010, 0.014],
            semi_axes_m: [0.013, 0.009, 0.022],
            stiffness_pa_per_m: 1.6e7,
        },
    ];
    match foot {
        FootType::Normal => {
            // Lateral longitudinal band (cuboid, 5th metatarsal base): a
            // narrow strip that just touches; the medial arch stays off the ground.
            pads.push(SolePad {
                name: "midfoot_lateral",
                body: "midfoot",
                centre_at_neutral_m: [0.040, 0.012, 0.031],
                semi_axes_m: [0.050, 0.0128, 0.015],
                stiffness_pa_per_m: 1.2e7,
            });
        }
        FootType::Flat => {
            // Broad, low midfoot: lateral band wider and lower, plus the
            // fallen medial arch (navicular region).
            pads.push(SolePad {
                name: "midfoot_lateral",
                body: "midfoot",
                centre_at_neutral_m: [0.040, 0.012, 0.030],
                semi_axes_m: [0.050, 0.0130, 0.018],
                stiffness_pa_per_m: 1.0e7,
            });
            pads.push(SolePad {
                name: "midfoot_medial",
                body: "midfoot",
                centre_at_neutral_m: [0.035, 0.0135, -0.012],
                semi_axes_m: [0.045, 0.0130, 0.022],
                stiffness_pa_per_m: 0.8e7,
            });
        }
    }
    pads
}

/// A pad placed in the lab at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct PlacedPad {
    /// Centre, lab, m.
    pub centre: Vector3<f64>,
    /// Shape matrix A = R diag(1/a^2) R^T, 1/m^2.
    pub shape: Matrix3<f64>,
    /// A^-1 = R diag(a^2) R^T, m^2.
    pub shape_inv: Matrix3<f64>,
    /// a_x a_y a_z, m^3.
    pub axes_product: f64,
    /// Half-height along lab up, sqrt((A^-1)_yy), m.
    pub half_height: f64,
    /// Pa/m.
    pub stiffness: f64,
}

impl PlacedPad {
    pub(crate) fn new(
        centre: Point3<f64>,
        rotation: &Matrix3<f64>,
        semi_axes: [f64; 3],
        stiffness: f64,
    ) -> PlacedPad {
        let [ax, ay, az] = semi_axes;
        let d = Matrix3::from_diagonal(&Vector3::new(
            1.0 / (ax * ax),
            1.0 / (ay * ay),
            1.0 / (az * az),
        ));
        let di = Matrix3::from_diagonal(&Vector3::new(ax * ax, ay * ay, az * az));
        let shape = rotation * d * rotation.transpose();
        let shape_inv = rotation * di * rotation.transpose();
        PlacedPad {
            centre: centre.coords,
            shape,
            shape_inv,
            axes_product: ax * ay * az,
            half_height: shape_inv[(1, 1)].max(0.0).sqrt(),
            stiffness,
        }
    }

    /// Height of the lowest point above the ground when the foot is shifted
    /// up by `lift` (m).
    #[inline]
    pub(crate) fn bottom(&self, lift: f64) -> f64 {
        self.centre.y + lift - self.half_height
    }

    /// Relative cap depth s = depth / h in [0, 2] at `lift`.
    #[inline]
    fn relative_depth(&self, lift: f64) -> f64 {
        if self.half_height <= 0.0 {
            return 0.0;
        }
        (-self.bottom(lift) / self.half_height).clamp(0.0, 2.0)
    }

    /// Force on the continuous ground, N: `k pi a_x a_y a_z s^2 (1 - s/3)`.
    #[inline]
    pub(crate) fn force(&self, lift: f64) -> f64 {
        let s = self.relative_depth(lift);
        self.stiffness * std::f64::consts::PI * self.axes_product * s * s * (1.0 - s / 3.0)
    }

    /// Horizontal centroid `[x, z]` of the cap below the ground, m (the
    /// pad's centre of pressure), at `lift`.
    pub(crate) fn cap_centroid_xz(&self, lift: f64) -> [f64; 2] {
        let s = self.relative_depth(lift);
        let frac = 3.0 * (2.0 - s).powi(2) / (4.0 * (3.0 - s));
        let h = self.half_height.max(f64::MIN_POSITIVE);
        // Lowest point minus centre: -A^-1 u / h.
        let down = -self.shape_inv.column(1) / h;
        [self.centre.x + frac * down.x, self.centre.z + frac * down.z]
    }

    /// Horizontal half-extents of the pad (x, z), m: sqrt((A^-1)_xx), sqrt((A^-1)_zz).
    pub(crate) fn half_extent_xz(&self) -> [f64; 2] {
        [
            self.shape_inv[(0, 0)].max(0.0).sqrt(),
            self.shape_inv[(2, 2)].max(0.0).sqrt(),
        ]
    }

    /// Penetration under the ground point (x, 0, z) at `lift` (module docs), m.
    #[inline]
    pub(crate) fn penetration(&self, x: f64, z: f64, lift: f64) -> f64 {
        let d = Vector3::new(
            x - self.centre.x,
            -(self.centre.y + lift),
            z - self.centre.z,
        );
        let a2 = self.shape[(1, 1)];
        if a2 <= 0.0 {
            return 0.0;
        }
        let ad = self.shape * d;
        let b = 2.0 * ad.y;
        let c0 = d.dot(&ad) - 1.0;
        let disc = b * b - 4.0 * a2 * c0;
        if disc <= 0.0 {
            return 0.0;
        }
        let r = disc.sqrt();
        let y_low = (-b - r) / (2.0 * a2);
        let y_high = (-b + r) / (2.0 * a2);
        (y_high.min(0.0) - y_low).max(0.0)
    }
}

/// Total continuous-ground force of the pads at `lift`, N.
pub(crate) fn total_force(pads: &[PlacedPad], lift: f64) -> f64 {
    pads.iter().map(|p| p.force(lift)).sum()
}

/// The lift (m, added to every pad's height) at which the pads carry
/// `target_n` (N), by bisection on the monotone `total_force`; and 0 N
/// gives the lift at which the lowest pad just touches. None when even a
/// 0.08 m sink cannot carry the target (cannot happen with these pads and
/// a body weight under 2 kN).
pub(crate) fn lift_for_force(pads: &[PlacedPad], target_n: f64) -> Option<f64> {
    // Lift at which every pad is just clear of the ground.
    let touch = pads
        .iter()
        .map(|p| p.half_height - p.centre.y)
        .fold(f64::NEG_INFINITY, f64::max);
    if !touch.is_finite() {
        return None;
    }
    if target_n <= 0.0 {
        return Some(touch);
    }
    let mut hi = touch; // force 0 here
    let mut lo = touch - 0.08;
    if total_force(pads, lo) < target_n {
        return None;
    }
    // 60 halvings of 0.08 m: below 1e-19 m, far under any tolerance.
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if total_force(pads, mid) >= target_n {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Some(0.5 * (lo + hi))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sphere(r: f64, centre_y: f64) -> PlacedPad {
        PlacedPad::new(
            Point3::new(0.0, centre_y, 0.0),
            &Matrix3::identity(),
            [r, r, r],
            1e7,
        )
    }

    #[test]
    fn sphere_cap_force_matches_closed_form() {
        // Sphere radius 0.03 sunk 0.01: V = pi d^2 (r - d/3).
        let p = sphere(0.03, 0.02);
        let v = std::f64::consts::PI * 0.01f64.powi(2) * (0.03 - 0.01 / 3.0);
        assert!((p.force(0.0) - 1e7 * v).abs() < 1e-9 * 1e7 * v);
        assert_eq!(p.force(0.011), 0.0);
    }

    #[test]
    fn penetration_integrates_to_the_cap_force() {
        // Riemann sum of k * pen over a fine grid equals k V (rotated ellipsoid).
        let rot = nalgebra::Rotation3::from_euler_angles(0.3, -0.2, 0.5).into_inner();
        let p = PlacedPad::new(
            Point3::new(0.01, 0.012, -0.02),
            &rot,
            [0.04, 0.02, 0.03],
            2e7,
        );
        let h = 0.0004;
        let mut f = 0.0;
        let mut cx = 0.0;
        for i in -150..150 {
            for j in -150..150 {
                let (x, z) = (0.01 + i as f64 * h, -0.02 + j as f64 * h);
                let q = p.stiffness * p.penetration(x, z, 0.0) * h * h;
                f += q;
                cx += q * x;
            }
        }
        let exact = p.force(0.0);
        assert!(exact > 10.0);
        assert!((f - exact).abs() < 2e-3 * exact, "{f} vs {exact}");
        let c = p.cap_centroid_xz(0.0);
        assert!((cx / f - c[0]).abs() < 2e-4, "{} vs {}", cx / f, c[0]);
    }

    #[test]
    fn lift_for_force_hits_the_target() {
        let pads = [sphere(0.03, 0.02), sphere(0.02, 0.015)];
        let lift = lift_for_force(&pads, 500.0).unwrap();
        assert!((total_force(&pads, lift) - 500.0).abs() < 1e-6);
        let touch = lift_for_force(&pads, 0.0).unwrap();
        assert!((touch - 0.01).abs() < 1e-12);
    }
}
