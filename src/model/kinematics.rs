//! Forward kinematics and exact Jacobians.
//!
//! Equations (see the module docs of [`crate::model`] for the joint semantics):
//! - pose: `X_C = X_P * X_PF * X_FM(q) * X_CM^-1`, `X_FM = [R_1 R_2 R_3 | sum v_i t_i]`;
//! - Jacobian of a world point `x` fixed on body `b`, column of coordinate `c`:
//!   `dx/dq_c = sum over axes driven by c on b's chain of s * w x (x - o)` for a
//!   rotation axis (world direction `w` after the previous rotations of its
//!   joint, through the joint's M-frame origin `o`, `s` its scale) and `s * t`
//!   (world direction) for a translation axis. The angular-velocity Jacobian
//!   is `s * w` for rotations and zero for translations.
//!
//! These are exact (no linearisation); tests check them against central
//! finite differences.

use super::{AxisKind, BodyId, KinematicsError, MarkerId, Model};
use nalgebra::{DMatrix, Isometry3, Matrix3xX, Point3, Translation3, UnitQuaternion, Vector3};

/// One joint axis after forward kinematics, in the lab frame.
#[derive(Debug, Clone, Copy)]
struct AxisInWorld {
    /// Unit direction in the lab frame.
    direction: Vector3<f64>,
    /// A point on a rotation axis (the joint's M origin), m.
    origin: Point3<f64>,
    kind: AxisKind,
    /// Driving coordinate index, or usize::MAX for a constant axis.
    coord: usize,
    scale: f64,
}

/// Preallocated scratch and results of forward kinematics for one model.
/// Build once per model (and thread); [`KinematicsWorkspace::update`] and the
/// Jacobian calls then never allocate.
#[derive(Debug, Clone)]
pub struct KinematicsWorkspace {
    body_to_world: Vec<Isometry3<f64>>,
    axes: Vec<AxisInWorld>,
    /// Range of `axes` of joint k: `axis_start[k]..axis_start[k + 1]`.
    axis_start: Vec<usize>,
    markers_in_world: Vec<Point3<f64>>,
    marker_jacobian: DMatrix<f64>,
    coordinate_count: usize,
}

impl KinematicsWorkspace {
    /// Workspace sized for `model`, at the identity pose until the first `update`.
    pub fn new(model: &Model) -> KinematicsWorkspace {
        let mut axis_start = Vec::with_capacity(model.joints().len() + 1);
        let mut axes = Vec::new();
        for j in model.joints() {
            axis_start.push(axes.len());
            for ax in j.rotations.iter().chain(j.translations.iter()) {
                axes.push(AxisInWorld {
                    direction: ax.axis.into_inner(),
                    origin: Point3::origin(),
                    kind: ax.kind,
                    coord: ax.coord.map(|c| c.0).unwrap_or(usize::MAX),
                    scale: ax.scale,
                });
            }
        }
        axis_start.push(axes.len());
        let nm = model.markers().len();
        let nc = model.coordinate_count();
        KinematicsWorkspace {
            body_to_world: vec![Isometry3::identity(); model.bodies().len()],
            axes,
            axis_start,
            markers_in_world: vec![Point3::origin(); nm],
            marker_jacobian: DMatrix::zeros(3 * nm, nc),
            coordinate_count: nc,
        }
    }

    /// Forward kinematics at coordinates `q` (rad / m, length
    /// `model.coordinate_count()`): body poses, joint axes and marker positions.
    /// `model` must be the model the workspace was built for.
    pub fn update(&mut self, model: &Model, q: &[f64]) -> Result<(), KinematicsError> {
        if q.len() != model.coordinate_count() || self.coordinate_count != q.len() {
            return Err(KinematicsError::CoordinateCount {
                expected: self.coordinate_count,
                got: q.len(),
            });
        }
        if let Some(index) = q.iter().position(|v| !v.is_finite()) {
            return Err(KinematicsError::NonFinite { index });
        }
        let joints = model.joints();
        if joints.len() != self.body_to_world.len() || self.axis_start.len() != joints.len() + 1 {
            return Err(KinematicsError::NoBody(joints.len()));
        }
        for (k, j) in joints.iter().enumerate() {
            let parent = match j.parent {
                Some(p) => *self
                    .body_to_world
                    .get(p.0)
                    .ok_or(KinematicsError::NoBody(p.0))?,
                None => Isometry3::identity(),
            };
            let frame_f = parent * j.frame_in_parent;
            // Translation of M in F: sum of v_i t_i (translation axes live in F).
            let mut p_in_f = Vector3::zeros();
            for ax in &j.translations {
                p_in_f += ax.value(q) * ax.axis.into_inner();
            }
            let origin = frame_f * Point3::from(p_in_f);
            let mut rot = frame_f.rotation;
            let mut slot = self.axis_start[k];
            for ax in &j.rotations {
                let w = rot * ax.axis;
                if let Some(a) = self.axes.get_mut(slot) {
                    a.direction = w.into_inner();
                    a.origin = origin;
                }
                rot *= UnitQuaternion::from_axis_angle(&ax.axis, ax.value(q));
                slot += 1;
            }
            for ax in &j.translations {
                if let Some(a) = self.axes.get_mut(slot) {
                    a.direction = frame_f.rotation * ax.axis.into_inner();
                    a.origin = origin;
                }
                slot += 1;
            }
            let frame_m = Isometry3::from_parts(Translation3::from(origin.coords), rot);
            self.body_to_world[k] = frame_m * j.frame_in_child.inverse();
        }
        for (m, out) in model.markers().iter().zip(self.markers_in_world.iter_mut()) {
            let x = self
                .body_to_world
                .get(m.body.0)
                .ok_or(KinematicsError::NoBody(m.body.0))?;
            *out = x * m.position_in_body;
        }
        Ok(())
    }

    /// Pose of body `b` (body frame to lab frame) after the last `update`.
    pub fn body_to_world(&self, b: BodyId) -> Result<&Isometry3<f64>, KinematicsError> {
        self.body_to_world
            .get(b.0)
            .ok_or(KinematicsError::NoBody(b.0))
    }

    /// All body poses, in body order.
    pub fn body_poses(&self) -> &[Isometry3<f64>] {
        &self.body_to_world
    }

    /// Lab position of marker `m`, m.
    pub fn marker_in_world(&self, m: MarkerId) -> Result<Point3<f64>, KinematicsError> {
        self.markers_in_world
            .get(m.0)
            .copied()
            .ok_or(KinematicsError::NoMarker(m.0))
    }

    /// Lab positions of all markers, in marker order, m.
    pub fn markers_in_world(&self) -> &[Point3<f64>] {
        &self.markers_in_world
    }

    /// Lab position of a point given in body `b`'s frame, m.
    pub fn point_in_world(
        &self,
        b: BodyId,
        point_in_body: &Point3<f64>,
    ) -> Result<Point3<f64>, KinematicsError> {
        Ok(self.body_to_world(b)? * point_in_body)
    }

    /// Adds `d(point)/dq` of the lab point `x` fixed on body `b` into `out`
    /// (3 x n, column-major); optionally the angular-velocity Jacobian into `ang`.
    #[inline]
    fn accumulate(
        &self,
        model: &Model,
        b: BodyId,
        x: &Point3<f64>,
        mut put: impl FnMut(usize, Vector3<f64>, Vector3<f64>),
    ) {
        let joints = model.joints();
        let mut cur = Some(b);
        while let Some(body) = cur {
            let Some(j) = joints.get(body.0) else { break };
            let (s, e) = match (self.axis_start.get(body.0), self.axis_start.get(body.0 + 1)) {
                (Some(s), Some(e)) => (*s, *e),
                _ => break,
            };
            for a in self.axes.get(s..e).unwrap_or(&[]) {
                if a.coord == usize::MAX {
                    continue;
                }
                match a.kind {
                    AxisKind::Rotation => {
                        let w = a.scale * a.direction;
                        put(a.coord, w.cross(&(x - a.origin)), w)
                    }
                    AxisKind::Translation => put(a.coord, a.scale * a.direction, Vector3::zeros()),
                }
            }
            cur = j.parent;
        }
    }

    /// Jacobian of a point fixed on body `b` (given in the body frame) with
    /// respect to all coordinates: `out` (3 x n) gets `d x_world / d q`
    /// (m/rad for rotations, m/m for translations). Resized only if its
    /// shape is wrong.
    pub fn point_jacobian(
        &self,
        model: &Model,
        b: BodyId,
        point_in_body: &Point3<f64>,
        out: &mut Matrix3xX<f64>,
    ) -> Result<(), KinematicsError> {
        let x = self.point_in_world(b, point_in_body)?;
        if out.ncols() != self.coordinate_count {
            *out = Matrix3xX::zeros(self.coordinate_count);
        } else {
            out.fill(0.0);
        }
        self.accumulate(model, b, &x, |c, lin, _| {
            if c < out.ncols() {
                let mut col = out.column_mut(c);
                col += lin;
            }
        });
        Ok(())
    }

    /// Spatial Jacobian of body `b` at a point fixed on it: column c of
    /// `angular` is the lab-frame angular velocity of the body per unit
    /// `qdot_c` (rad/s per unit), of `linear` the lab-frame velocity of the
    /// point (m/s per unit). Both 3 x n, resized only if wrong.
    pub fn body_jacobian(
        &self,
        model: &Model,
        b: BodyId,
        point_in_body: &Point3<f64>,
        angular: &mut Matrix3xX<f64>,
        linear: &mut Matrix3xX<f64>,
    ) -> Result<(), KinematicsError> {
        let x = self.point_in_world(b, point_in_body)?;
        for m in [&mut *angular, &mut *linear] {
            if m.ncols() != self.coordinate_count {
                *m = Matrix3xX::zeros(self.coordinate_count);
            } else {
                m.fill(0.0);
            }
        }
        self.accumulate(model, b, &x, |c, lin, ang| {
            if c < linear.ncols() {
                let mut col = linear.column_mut(c);
                col += lin;
                let mut col = angular.column_mut(c);
                col += ang;
            }
        });
        Ok(())
    }

    /// Jacobian of all marker positions, `(3 * markers) x n`: rows
    /// `3m..3m+3` are marker m's x, y, z. Valid until the next `update`.
    pub fn update_marker_jacobian(&mut self, model: &Model) -> &DMatrix<f64> {
        let mut jac = std::mem::take(&mut self.marker_jacobian);
        let nm = model.markers().len().min(self.markers_in_world.len());
        if jac.nrows() != 3 * self.markers_in_world.len() || jac.ncols() != self.coordinate_count {
            jac = DMatrix::zeros(3 * self.markers_in_world.len(), self.coordinate_count);
        } else {
            jac.fill(0.0);
        }
        for (m, marker) in model.markers().iter().enumerate().take(nm) {
            let x = self.markers_in_world[m];
            self.accumulate(model, marker.body, &x, |c, lin, _| {
                if c < jac.ncols() {
                    for r in 0..3 {
                        jac[(3 * m + r, c)] += lin[r];
                    }
                }
            });
        }
        self.marker_jacobian = jac;
        &self.marker_jacobian
    }

    /// The marker Jacobian as last computed by [`Self::update_marker_jacobian`].
    pub fn marker_jacobian(&self) -> &DMatrix<f64> {
        &self.marker_jacobian
    }

    /// Length of ligament `index`'s path (sum of straight segments), m.
    pub fn ligament_length(&self, model: &Model, index: usize) -> Option<f64> {
        let l = model.ligaments().get(index)?;
        let mut total = 0.0;
        for w in l.path.windows(2) {
            let a = self
                .point_in_world(w[0].body, &w[0].position_in_body)
                .ok()?;
            let b = self
                .point_in_world(w[1].body, &w[1].position_in_body)
                .ok()?;
            total += (b - a).norm();
        }
        Some(total)
    }

    /// Length of ligament `index` and its gradient `dL/dq` into `grad`
    /// (length n): `dL/dq = sum over segments u_k . (dp_{k+1}/dq - dp_k/dq)`,
    /// `u_k` the unit segment direction (a zero-length segment contributes 0).
    pub fn ligament_length_gradient(
        &self,
        model: &Model,
        index: usize,
        grad: &mut [f64],
    ) -> Option<f64> {
        let l = model.ligaments().get(index)?;
        if grad.len() != self.coordinate_count {
            return None;
        }
        grad.iter_mut().for_each(|g| *g = 0.0);
        let mut total = 0.0;
        for w in l.path.windows(2) {
            let a = self
                .point_in_world(w[0].body, &w[0].position_in_body)
                .ok()?;
            let b = self
                .point_in_world(w[1].body, &w[1].position_in_body)
                .ok()?;
            let d = b - a;
            let len = d.norm();
            total += len;
            if len <= 0.0 {
                continue;
            }
            let u = d / len;
            self.accumulate(model, w[1].body, &b, |c, lin, _| {
                if let Some(g) = grad.get_mut(c) {
                    *g += u.dot(&lin);
                }
            });
            self.accumulate(model, w[0].body, &a, |c, lin, _| {
                if let Some(g) = grad.get_mut(c) {
                    *g -= u.dot(&lin);
                }
            });
        }
        Some(total)
    }
}
