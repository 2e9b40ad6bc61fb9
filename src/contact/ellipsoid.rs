//! A contact ellipsoid on a body, and its penetration of the ground along
//! a vertical line (docs/method.md 8).

use nalgebra::{Isometry3, Matrix3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use super::plate::LAB_UP;
use super::{BodyIndex, ContactError, Region};

/// One contact ellipsoid, rigidly attached to a body.
///
/// Surface: `(x - c)^T A (x - c) = 1` with `A = R diag(1/a^2) R^T`, where
/// in the body frame `c` = `centre_in_body_m`, `R` = `axes_in_body` (its
/// columns are the directions of the semi-axes) and `a` = `semi_axes_m`.
/// Elastic foundation stiffness `k` = `stiffness_pa_per_m`: pressure per
/// metre of penetration, Pa/m (docs/method.md 4.6: of the order 1e7-1e8 for
/// plantar soft tissue).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ContactEllipsoid {
    /// The sole region it models.
    pub region: Region,
    /// The body it is attached to.
    pub body: BodyIndex,
    /// Centre in the body frame, m.
    pub centre_in_body_m: Vector3<f64>,
    /// Orientation of the semi-axes in the body frame.
    pub axes_in_body: Rotation3<f64>,
    /// Semi-axis lengths along the columns of `axes_in_body`, m, > 0.
    pub semi_axes_m: Vector3<f64>,
    /// Foundation stiffness, Pa/m, >= 0.
    pub stiffness_pa_per_m: f64,
}

impl ContactEllipsoid {
    /// Checks semi-axes (> 0, finite), stiffness (>= 0, finite), centre (finite).
    pub fn validate(&self, index: usize) -> Result<(), ContactError> {
        let bad = |reason: &str| {
            Err(ContactError::InvalidEllipsoid {
                ellipsoid: index,
                reason: reason.to_string(),
            })
        };
        if self
            .semi_axes_m
            .iter()
            .any(|a| !(a.is_finite() && *a > 0.0))
        {
            return bad("semi-axes must be positive and finite");
        }
        if !(self.stiffness_pa_per_m.is_finite() && self.stiffness_pa_per_m >= 0.0) {
            return bad("stiffness must be non-negative and finite");
        }
        if self.centre_in_body_m.iter().any(|v| !v.is_finite())
            || self.axes_in_body.matrix().iter().any(|v| !v.is_finite())
        {
            return bad("centre and axes must be finite");
        }
        Ok(())
    }

    /// The same pad moved along lab up so that at `body_to_world` its
    /// lowest point is `depth_m` (m) below the ground at `ground_level_m`
    /// (lab up, m): how synthetic soles of tests and benchmarks are set on
    /// a pose, each pad sunk by a chosen depth.
    pub fn sunk_below(&self, body_to_world: &Isometry3<f64>, ground_level_m: f64, depth_m: f64) -> ContactEllipsoid {
        let w = self.in_world(body_to_world);
        let target = w.centre_m + LAB_UP * (ground_level_m - depth_m - w.lowest_height_m());
        ContactEllipsoid { centre_in_body_m: body_to_world.inverse_transform_point(&target.into()).coords, ..self.clone() }
    }

    /// Where this pad stood on the ground at `body_to_world`, with the
    /// ground at `ground_level_m` (lab up): lab up in the body frame and the
    /// depth of its lowest point below the ground, m (negative: clear of
    /// it). The anchor of [`Self::scaled_self_similar`].
    pub fn standing_anchor(&self, body_to_world: &Isometry3<f64>, ground_level_m: f64) -> StandingAnchor {
        let w = self.in_world(body_to_world);
        StandingAnchor {
            up_in_body: body_to_world.rotation.inverse_transform_vector(&LAB_UP).into(),
            depth_m: ground_level_m - w.lowest_height_m(),
        }
    }

    /// The same pad scaled self-similarly by `s` (> 0) about its lowest
    /// point at its standing anchor: semi-axes times s, stiffness times s,
    /// the lowest point moved along the anchor's up so that its depth d
    /// becomes d / s (a pad clear of the ground keeps its lowest point).
    ///
    /// Why: near its lowest point a pad is a paraboloid with radii of
    /// curvature R = a^2 / b; under a linear foundation its pressure is
    /// p = k (d - x^2 / 2 R_x - z^2 / 2 R_z), so (k, R, d) and (s k, s R,
    /// d / s) give the same pressure at that pose and every load. One
    /// still pose (a static trial) therefore fixes a pad up to this one
    /// scale; only rolling (the contact moving over the pad as the body
    /// turns, by R times the angle) tells it (docs/method.md 4,
    /// "Calibration from a static trial").
    pub fn scaled_self_similar(&self, anchor: &StandingAnchor, s: f64) -> ContactEllipsoid {
        let u = Vector3::from(anchor.up_in_body);
        let r = self.axes_in_body.matrix();
        let a2 = self.semi_axes_m.component_mul(&self.semi_axes_m);
        let extent = r * Matrix3::from_diagonal(&a2) * r.transpose();
        let m = u.dot(&(extent * u)).max(f64::MIN_POSITIVE);
        let lowest = self.centre_in_body_m - extent * u / m.sqrt();
        let d = anchor.depth_m;
        let lift = if d > 0.0 { d * (1.0 - 1.0 / s) } else { 0.0 };
        ContactEllipsoid {
            centre_in_body_m: lowest + u * lift + (self.centre_in_body_m - lowest) * s,
            semi_axes_m: self.semi_axes_m * s,
            stiffness_pa_per_m: self.stiffness_pa_per_m * s,
            ..self.clone()
        }
    }

    /// The ellipsoid in the lab for a body pose.
    pub fn in_world(&self, body_to_world: &Isometry3<f64>) -> WorldEllipsoid {
        let r = body_to_world.rotation.to_rotation_matrix() * self.axes_in_body;
        let rm = r.matrix();
        let inv_a2 = Vector3::new(
            1.0 / (self.semi_axes_m.x * self.semi_axes_m.x),
            1.0 / (self.semi_axes_m.y * self.semi_axes_m.y),
            1.0 / (self.semi_axes_m.z * self.semi_axes_m.z),
        );
        let a2 = self.semi_axes_m.component_mul(&self.semi_axes_m);
        let shape = rm * Matrix3::from_diagonal(&inv_a2) * rm.transpose();
        let extent = rm * Matrix3::from_diagonal(&a2) * rm.transpose();
        WorldEllipsoid {
            centre_m: body_to_world
                .transform_point(&nalgebra::Point3::from(self.centre_in_body_m))
                .coords,
            shape,
            extent,
            body_origin_m: body_to_world.translation.vector,
        }
    }
}

/// A pad's standing pose against the ground ([`ContactEllipsoid::standing_anchor`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StandingAnchor {
    /// Lab up in the pad's body frame at the standing pose (unit).
    pub up_in_body: [f64; 3],
    /// Depth of the pad's lowest point below the ground standing, m
    /// (negative: clear of the ground).
    pub depth_m: f64,
}

/// An ellipsoid in the lab frame, ready for evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldEllipsoid {
    /// Centre, lab, m.
    pub centre_m: Vector3<f64>,
    /// Shape matrix A = R diag(1/a^2) R^T (lab), 1/m^2.
    pub shape: Matrix3<f64>,
    /// Its inverse R diag(a^2) R^T, m^2: the half extent along a unit
    /// direction e is sqrt(e^T M e) (the ellipsoid's support function).
    pub extent: Matrix3<f64>,
    /// Origin of the body frame it is attached to, lab, m (the reference
    /// point of the body twist).
    pub body_origin_m: Vector3<f64>,
}

impl WorldEllipsoid {
    /// Half extent along a unit direction, m.
    pub fn half_extent_along(&self, dir: &Vector3<f64>) -> f64 {
        dir.dot(&(self.extent * dir)).max(0.0).sqrt()
    }

    /// Lowest point's height along lab up, m.
    /// The range of `dir . (x - centre)` over the part of the ellipsoid
    /// below the horizontal plane at height `level_m` (lab up), `dir` unit
    /// and horizontal: (min, max), m; None when no part lies below. The
    /// plate cells whose vertical line can penetrate the ground at
    /// `level_m` lie inside it (the cap's shadow), a tighter window than
    /// [`Self::half_extent_along`]'s when the ellipsoid sinks only a few
    /// millimetres.
    ///
    /// By convexity, the maximum of `dir . w` over the cap is the
    /// ellipsoid's support point `E dir / sqrt(dir' E dir)` (E = `extent`)
    /// when that lies below the plane, else the maximum over the section
    /// ellipse in the plane, `t k / m + sqrt((1 - t^2 / m) (dir' E dir -
    /// k^2 / m))` with `t` the plane's height above the centre, `k = dir' E
    /// u`, `m = u' E u`; the minimum likewise with `-dir`.
    pub fn cap_range_along(&self, dir: &Vector3<f64>, level_m: f64) -> Option<(f64, f64)> {
        let u = LAB_UP;
        let m = u.dot(&(self.extent * u));
        let s2 = dir.dot(&(self.extent * dir));
        if !(m > 0.0 && s2 > 0.0) {
            return None;
        }
        let t = level_m - self.centre_m.dot(&u);
        let sm = m.sqrt();
        if !(t > -sm) {
            return None;
        }
        let s = s2.sqrt();
        let k = dir.dot(&(self.extent * u));
        let mid = t * k / m;
        let root = ((1.0 - t * t / m).max(0.0) * (s2 - k * k / m).max(0.0)).sqrt();
        let hi = if k / s <= t { s } else { mid + root };
        let lo = if -k / s <= t { -s } else { mid - root };
        Some((lo, hi))
    }

    pub fn lowest_height_m(&self) -> f64 {
        self.centre_m.dot(&LAB_UP) - self.half_extent_along(&LAB_UP)
    }

    /// Height of the ellipsoid's lower surface above the ground point
    /// `cell_m` (lab, m) along lab up, and its derivative with respect to
    /// the body twist `[omega; v]` (see [`Self::penetration`]; the linear
    /// part is also dy/d(centre), lab); `None` where the vertical line
    /// misses it.
    pub fn lower_surface_height(&self, cell_m: &Vector3<f64>) -> Option<(f64, [f64; 6])> {
        let u = LAB_UP;
        let a_u = self.shape * u;
        let a2 = u.dot(&a_u);
        let w = cell_m - self.centre_m;
        let a_w = self.shape * w;
        let b = 2.0 * u.dot(&a_w);
        let c0 = w.dot(&a_w) - 1.0;
        let disc = b * b - 4.0 * a2 * c0;
        if !(a2 > 0.0 && disc > 0.0) {
            return None;
        }
        let y = (-b - disc.sqrt()) / (2.0 * a2);
        let g = a_w + a_u * y;
        let ug = u.dot(&g);
        let p = cell_m + u * y - self.body_origin_m;
        let dw = p.cross(&g) / ug;
        let dv = g / ug;
        Some((y, [dw.x, dw.y, dw.z, dv.x, dv.y, dv.z]))
    }

    /// Penetration of the ground along the vertical line through the
    /// ground point `cell_m` (lab, m), with its derivatives; `None` where
    /// the line misses the ellipsoid or the ellipsoid lies above the ground
    /// on that line.
    ///
    /// Equation (docs/method.md 8): with u = lab up and w = x - c, the line
    /// x + y u meets the surface where a2 y^2 + b y + c0 = 0, a2 = u^T A u,
    /// b = 2 u^T A w, c0 = w^T A w - 1. Roots y_low <= y_high (heights of
    /// the sole's lower and upper surface above the cell). Penetration
    /// d = max(0, min(0, y_high) - y_low): the thickness of the part of the
    /// ellipsoid below the ground on that line, continuous even when an
    /// ellipsoid sinks past its widest level.
    ///
    /// Derivatives by implicit differentiation of the quadric f(y) = 0: at a
    /// root, with surface point s = x + y u, g = A (s - c) and P = s - o
    /// (o the body origin), a body twist (omega, v) changes f by
    /// -2 g . (v + omega x P), and df/dy = 2 u . g, so
    /// dy/dv = g / (u . g) and dy/domega = (P x g) / (u . g). Raising the
    /// ground by h moves x by h u: dy/dh = -1.
    pub fn penetration(&self, cell_m: &Vector3<f64>) -> Option<LinePenetration> {
        self.penetration_with(&self.vertical_terms(), cell_m)
    }

    /// The terms of [`Self::penetration`] that do not depend on the cell
    /// (A u and u . A u, u = lab up): computed once per ellipsoid and pose
    /// by [`super::foundation::evaluate`] instead of once per cell.
    pub fn vertical_terms(&self) -> VerticalTerms {
        let a_u = self.shape * LAB_UP;
        VerticalTerms {
            a_u,
            a2: LAB_UP.dot(&a_u),
        }
    }

    /// Penetration depth (m, as [`Self::penetration_with`]) and the sole
    /// surface's sinking rate `-dy_low/dt` (m/s) for the body twist
    /// `[omega; v]` (lab, about the body origin), without the gradients:
    /// the lower root's gradient dotted with the twist is
    /// `g . v_p / (u . g)`, `g = A (x + y_low u - c)` the surface normal
    /// there and `v_p` the velocity of that surface point. `None` where the
    /// line misses the part below the ground.
    #[inline]
    pub fn depth_and_sinking_rate(
        &self,
        t: &VerticalTerms,
        cell_m: &Vector3<f64>,
        twist: &[f64; 6],
    ) -> Option<(f64, f64)> {
        let a_u = t.a_u;
        let (a_w, y_low, y_high) = self.vertical_line_roots(t, cell_m)?;
        let depth = if y_high >= 0.0 {
            -y_low
        } else {
            y_high - y_low
        };
        let g = a_w + a_u * y_low;
        let p = cell_m + LAB_UP * y_low - self.body_origin_m;
        let omega = Vector3::new(twist[0], twist[1], twist[2]);
        let v_p = Vector3::new(twist[3], twist[4], twist[5]) + omega.cross(&p);
        Some((depth, -g.dot(&v_p) / g.y))
    }

    /// Where the vertical line through `cell_m` meets the surface:
    /// (A w, y_low, y_high) with w = cell - centre, the roots of
    /// a2 y^2 + b y + c0 = 0 with b = 2 u^T A w, c0 = w^T A w - 1 (module
    /// docs); None when the line misses the ellipsoid or its lower
    /// crossing is not below the ground (no penetration).
    #[inline]
    fn vertical_line_roots(
        &self,
        t: &VerticalTerms,
        cell_m: &Vector3<f64>,
    ) -> Option<(Vector3<f64>, f64, f64)> {
        let a2 = t.a2;
        if !(a2 > 0.0) {
            return None;
        }
        let w = cell_m - self.centre_m;
        let a_w = self.shape * w;
        // u = lab up, so u^T A w is the y component
        let b = 2.0 * a_w.y;
        let c0 = w.dot(&a_w) - 1.0;
        let disc = b * b - 4.0 * a2 * c0;
        if !(disc > 0.0) {
            return None;
        }
        let sq = disc.sqrt();
        let y_low = (-b - sq) / (2.0 * a2);
        if y_low >= 0.0 {
            return None;
        }
        Some((a_w, y_low, (-b + sq) / (2.0 * a2)))
    }

    /// [`Self::penetration`] with its cell-independent terms `t` (from
    /// [`Self::vertical_terms`] of this ellipsoid); same result.
    pub fn penetration_with(
        &self,
        t: &VerticalTerms,
        cell_m: &Vector3<f64>,
    ) -> Option<LinePenetration> {
        let u = LAB_UP;
        let a_u = t.a_u;
        let (a_w, y_low, y_high) = self.vertical_line_roots(t, cell_m)?;
        // derivative of a root y: returns (dy/dtwist, dy/dh)
        let root_grad = |y: f64| -> [f64; 6] {
            let g = a_w + a_u * y;
            let ug = u.dot(&g);
            let p = cell_m + u * y - self.body_origin_m;
            let dw = p.cross(&g) / ug;
            let dv = g / ug;
            [dw.x, dw.y, dw.z, dv.x, dv.y, dv.z]
        };
        let gl = root_grad(y_low);
        if y_high >= 0.0 {
            Some(LinePenetration {
                depth_m: -y_low,
                d_depth_d_twist: gl.map(|v| -v),
                d_sole_depth_d_twist: gl.map(|v| -v),
                d_depth_d_ground: 1.0,
                y_low_m: y_low,
                y_high_m: y_high,
            })
        } else {
            let gh = root_grad(y_high);
            let mut d = [0.0; 6];
            for i in 0..6 {
                d[i] = gh[i] - gl[i];
            }
            Some(LinePenetration {
                depth_m: y_high - y_low,
                d_depth_d_twist: d,
                d_sole_depth_d_twist: gl.map(|v| -v),
                d_depth_d_ground: 0.0,
                y_low_m: y_low,
                y_high_m: y_high,
            })
        }
    }
}

/// Penetration of one ellipsoid on one vertical line, with derivatives.
/// Cell-independent terms of the vertical-line penetration
/// ([`WorldEllipsoid::vertical_terms`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VerticalTerms {
    /// A u (A the world shape matrix, u lab up).
    pub a_u: Vector3<f64>,
    /// u . A u.
    pub a2: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinePenetration {
    /// Penetration thickness d, m, > 0.
    pub depth_m: f64,
    /// dd / d(body twist) `[omega; v]` (lab frame, twist about the body
    /// origin): m/rad for the first three, m/m for the last three.
    pub d_depth_d_twist: [f64; 6],
    /// d(-y_low) / d(body twist): how fast the sole surface (the lower
    /// root) sinks below the ground. Equal to `d_depth_d_twist` while the
    /// upper surface is above the ground; where the line lies wholly below
    /// it (an ellipsoid sunk past its widest level) the depth is the chord
    /// and its rate also carries the upper root's, which jumps in when the
    /// upper surface crosses the ground. The damping uses this rate, so the
    /// damped pressure stays continuous there.
    pub d_sole_depth_d_twist: [f64; 6],
    /// dd / d(ground height), m/m.
    pub d_depth_d_ground: f64,
    /// Height of the lower surface above the ground point, m (< 0).
    pub y_low_m: f64,
    /// Height of the upper surface above the ground point, m.
    pub y_high_m: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sphere_on_its_axis_penetrates_by_the_overlap() {
        let e = ContactEllipsoid {
            region: Region::Calcaneus,
            body: BodyIndex(0),
            centre_in_body_m: Vector3::new(0.0, 0.02, 0.0),
            axes_in_body: Rotation3::identity(),
            semi_axes_m: Vector3::new(0.03, 0.03, 0.03),
            stiffness_pa_per_m: 1e7,
        };
        let w = e.in_world(&Isometry3::identity());
        let p = w.penetration(&Vector3::zeros()).unwrap();
        assert!((p.depth_m - 0.01).abs() < 1e-15);
        // moving the body up by v reduces the depth at rate 1
        assert!((p.d_depth_d_twist[4] + 1.0).abs() < 1e-12);
        assert!((w.lowest_height_m() + 0.01).abs() < 1e-15);
        // a line outside the footprint misses
        assert!(w.penetration(&Vector3::new(0.05, 0.0, 0.0)).is_none());
    }

    /// Self-similar scaling (closed form): the lowest point stays over the
    /// same ground point, its depth becomes d / s, and the pressure k d of
    /// every penetrating line stays within 3 % of the peak (the
    /// paraboloid's approximation: 0.5 mm deep on 30-40 mm semi-axes, a
    /// patch of ~7 mm radius); a
    /// pad clear of the ground keeps its lowest point.
    #[test]
    fn self_similar_scaling_keeps_the_standing_pressure() {
        let e = ContactEllipsoid {
            region: Region::Forefoot,
            body: BodyIndex(0),
            centre_in_body_m: Vector3::new(0.01, -0.004, 0.003),
            axes_in_body: Rotation3::from_euler_angles(0.3, -0.2, 0.5),
            semi_axes_m: Vector3::new(0.04, 0.03, 0.035),
            stiffness_pa_per_m: 2e7,
        };
        let rot = nalgebra::UnitQuaternion::from_euler_angles(0.1, 0.4, -0.2);
        let probe = Isometry3::from_parts(nalgebra::Translation3::new(0.0, 0.0, 0.0), rot);
        let low0 = e.in_world(&probe).lowest_height_m();
        let pose = Isometry3::from_parts(
            nalgebra::Translation3::new(0.02, -low0 - 0.0005, -0.01),
            rot,
        );
        let anchor = e.standing_anchor(&pose, 0.0);
        assert!((anchor.depth_m - 0.0005).abs() < 1e-12);
        let lowest_point = |e: &ContactEllipsoid| {
            let w = e.in_world(&pose);
            w.centre_m - w.extent * LAB_UP / LAB_UP.dot(&(w.extent * LAB_UP)).sqrt()
        };
        let before = e.in_world(&pose);
        let peak = e.stiffness_pa_per_m * 0.0005;
        for s in [0.8, 1.25, 1.5] {
            let scaled = e.scaled_self_similar(&anchor, s);
            let after = scaled.in_world(&pose);
            assert!((after.lowest_height_m() + 0.0005 / s).abs() < 1e-12, "s {s}");
            let (p0, p1) = (lowest_point(&e), lowest_point(&scaled));
            assert!((p0.x - p1.x).abs() < 1e-12 && (p0.z - p1.z).abs() < 1e-12, "s {s}");
            let mut worst = 0.0f64;
            for i in -40..=40 {
                for j in -40..=40 {
                    let cell = Vector3::new(p0.x + i as f64 * 2.5e-4, 0.0, p0.z + j as f64 * 2.5e-4);
                    let d = |w: &WorldEllipsoid| w.penetration(&cell).map_or(0.0, |p| p.depth_m);
                    let diff = scaled.stiffness_pa_per_m * d(&after) - e.stiffness_pa_per_m * d(&before);
                    worst = worst.max(diff.abs());
                }
            }
            assert!(worst < 0.03 * peak, "s {s}: {worst} Pa of {peak}");
        }
        let clear = e.standing_anchor(&pose, -0.005);
        let scaled = e.scaled_self_similar(&clear, 1.5);
        let (p0, p1) = (lowest_point(&e), lowest_point(&scaled));
        assert!((p0 - p1).norm() < 1e-12);
    }

    /// A sunk pad's lowest point is the asked depth below the ground, and
    /// it moved straight down or up in the lab (a tilted pad on a turned body).
    #[test]
    fn sunk_below_sets_the_lowest_point_and_moves_only_vertically() {
        let e = ContactEllipsoid {
            region: Region::Calcaneus,
            body: BodyIndex(0),
            centre_in_body_m: Vector3::new(0.01, -0.02, 0.03),
            axes_in_body: Rotation3::from_euler_angles(0.3, -0.2, 0.5),
            semi_axes_m: Vector3::new(0.04, 0.015, 0.025),
            stiffness_pa_per_m: 2e7,
        };
        let pose = Isometry3::new(Vector3::new(0.1, 0.05, -0.2), Vector3::new(0.2, 0.7, -0.1));
        for (ground, depth) in [(0.0, 0.004), (0.012, -0.003), (-0.01, 0.02)] {
            let sunk = e.sunk_below(&pose, ground, depth);
            let (w0, w1) = (e.in_world(&pose), sunk.in_world(&pose));
            assert!((w1.lowest_height_m() - (ground - depth)).abs() < 1e-15);
            let moved = w1.centre_m - w0.centre_m;
            assert!(moved.x.abs() < 1e-15 && moved.z.abs() < 1e-15, "{moved:?}");
            assert_eq!((sunk.semi_axes_m, sunk.axes_in_body), (e.semi_axes_m, e.axes_in_body));
        }
    }

    /// The cap window holds every vertical line that penetrates, and is
    /// tight: lines within 0.3 mm of its edges penetrate (a tilted,
    /// elongated ellipsoid, shallow and deep, both plate axes).
    #[test]
    fn cap_window_holds_exactly_the_penetrating_lines() {
        let e = ContactEllipsoid {
            region: Region::Forefoot,
            body: BodyIndex(0),
            centre_in_body_m: Vector3::zeros(),
            axes_in_body: Rotation3::from_euler_angles(0.4, -0.3, 0.7),
            semi_axes_m: Vector3::new(0.05, 0.012, 0.025),
            stiffness_pa_per_m: 1e7,
        };
        for sink in [0.001, 0.006, 0.02, 0.06] {
            let mut w = e.in_world(&Isometry3::identity());
            // the ground plane y = 0; lowest point `sink` below it
            w.centre_m.y += -sink - w.lowest_height_m();
            for dir in [Vector3::x(), Vector3::z()] {
                let (lo, hi) = w.cap_range_along(&dir, 0.0).unwrap();
                let other = Vector3::y().cross(&dir);
                let (mut seen_lo, mut seen_hi) = (f64::INFINITY, f64::NEG_INFINITY);
                let step = 2.5e-4;
                for i in -320..=320 {
                    for j in -320..=320 {
                        let off = dir * (i as f64 * step) + other * (j as f64 * step);
                        let x = Vector3::new(w.centre_m.x, 0.0, w.centre_m.z) + off;
                        if w.penetration(&x).is_some() {
                            let a = i as f64 * step;
                            assert!(a >= lo - 1e-12 && a <= hi + 1e-12, "{sink} {a} {lo} {hi}");
                            seen_lo = seen_lo.min(a);
                            seen_hi = seen_hi.max(a);
                        }
                    }
                }
                assert!(
                    seen_lo - lo < 3e-4 && hi - seen_hi < 3e-4,
                    "{sink}: {lo} {hi} seen {seen_lo} {seen_hi}"
                );
            }
            // above the ground: nothing below
            w.centre_m.y += 1.0;
            assert!(w.cap_range_along(&Vector3::x(), 0.0).is_none());
        }
    }
}
