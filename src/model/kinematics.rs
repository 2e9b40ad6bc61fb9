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

use super::{BodyId, KinematicsError, MarkerId, Model};
use nalgebra::{
    DMatrix, Isometry3, Matrix3, Matrix3xX, Point3, Translation3, UnitQuaternion, Vector3,
};

/// One driven joint axis after forward kinematics, in the lab frame, in the
/// form `dx/dq = angular x x - moment` for any lab point `x` it moves:
/// rotation: `angular = s w`, `moment = s w x o` (o on the axis);
/// translation: `angular = 0`, `moment = -s t`.
#[derive(Debug, Clone, Copy)]
struct AxisInWorld {
    angular: Vector3<f64>,
    moment: Vector3<f64>,
    /// Driving coordinate index, or usize::MAX for a constant axis.
    coord: usize,
}

/// Preallocated scratch and results of forward kinematics for one model.
/// Build once per model (and thread); [`KinematicsWorkspace::update`] and the
/// Jacobian calls then never allocate.
#[derive(Debug, Clone)]
pub struct KinematicsWorkspace {
    body_to_world: Vec<Isometry3<f64>>,
    /// Rotation matrices of `body_to_world` (faster to apply to many points).
    body_rotation: Vec<Matrix3<f64>>,
    axes: Vec<AxisInWorld>,
    /// Range of `axes` of joint k: `axis_start[k]..axis_start[k + 1]`.
    axis_start: Vec<usize>,
    /// Per body, the driven axes on its chain to the ground.
    body_axes: Vec<Vec<usize>>,
    /// `frame_in_child^-1` per joint.
    child_inverse: Vec<Isometry3<f64>>,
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
                    angular: Vector3::zeros(),
                    moment: Vector3::zeros(),
                    coord: ax.coord.map(|c| c.0).unwrap_or(usize::MAX),
                });
            }
        }
        axis_start.push(axes.len());
        let nb = model.bodies().len();
        let mut body_axes = vec![Vec::new(); nb];
        for (b, list) in body_axes.iter_mut().enumerate() {
            let mut cur = Some(BodyId(b));
            while let Some(body) = cur {
                let (Some(&s), Some(&e)) = (axis_start.get(body.0), axis_start.get(body.0 + 1))
                else {
                    break;
                };
                list.extend((s..e).filter(|&k| axes[k].coord != usize::MAX));
                cur = model.joints().get(body.0).and_then(|j| j.parent);
            }
        }
        let nm = model.markers().len();
        let nc = model.coordinate_count();
        KinematicsWorkspace {
            body_to_world: vec![Isometry3::identity(); nb],
            body_rotation: vec![Matrix3::identity(); nb],
            axes,
            axis_start,
            body_axes,
            child_inverse: model
                .joints()
                .iter()
                .map(|j| j.frame_in_child.inverse())
                .collect(),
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
                let v = ax.value(q);
                if let Some(a) = self.axes.get_mut(slot) {
                    let w = ax.scale * (rot * ax.axis.into_inner());
                    a.angular = w;
                    a.moment = w.cross(&origin.coords);
                }
                rot *= UnitQuaternion::from_axis_angle(&ax.axis, v);
                slot += 1;
            }
            for ax in &j.translations {
                if let Some(a) = self.axes.get_mut(slot) {
                    a.angular = Vector3::zeros();
                    a.moment = -ax.scale * (frame_f.rotation * ax.axis.into_inner());
                }
                slot += 1;
            }
            let frame_m = Isometry3::from_parts(Translation3::from(origin.coords), rot);
            let pose = match self.child_inverse.get(k) {
                Some(inv) => frame_m * inv,
                None => frame_m,
            };
            self.body_to_world[k] = pose;
            if let Some(r) = self.body_rotation.get_mut(k) {
                *r = pose.rotation.to_rotation_matrix().into_inner();
            }
        }
        for (m, out) in model.markers().iter().zip(self.markers_in_world.iter_mut()) {
            let b = m.body.0;
            let (Some(r), Some(x)) = (self.body_rotation.get(b), self.body_to_world.get(b)) else {
                return Err(KinematicsError::NoBody(b));
            };
            *out = Point3::from(r * m.position_in_body.coords + x.translation.vector);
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

    /// Calls `put(coord, dx/dq_coord, angular velocity per unit qdot)` for
    /// every driven axis on the chain of body `b`, at the lab point `x`.
    #[inline]
    fn accumulate(
        &self,
        _model: &Model,
        b: BodyId,
        x: &Point3<f64>,
        mut put: impl FnMut(usize, Vector3<f64>, Vector3<f64>),
    ) {
        let Some(list) = self.body_axes.get(b.0) else {
            return;
        };
        for &k in list {
            if let Some(a) = self.axes.get(k) {
                put(a.coord, a.angular.cross(&x.coords) - a.moment, a.angular);
            }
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
            out.as_mut_slice().fill(0.0);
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
                m.as_mut_slice().fill(0.0);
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
            // A slice fill is a memset; nalgebra's element iterator is ~10x slower here.
            jac.as_mut_slice().fill(0.0);
        }
        let rows = jac.nrows();
        let cols = jac.ncols();
        let data = jac.as_mut_slice(); // column-major: (r, c) at c * rows + r
        let axes = &self.axes;
        for (m, (marker, x)) in model
            .markers()
            .iter()
            .zip(self.markers_in_world.iter())
            .enumerate()
            .take(nm)
        {
            let Some(list) = self.body_axes.get(marker.body.0) else {
                continue;
            };
            let (x0, x1, x2) = (x.x, x.y, x.z);
            for &k in list {
                let Some(a) = axes.get(k) else { continue };
                if a.coord >= cols {
                    continue;
                }
                let (w, mo) = (&a.angular, &a.moment);
                // w x x - moment, written out (hot loop).
                let v0 = w.y * x2 - w.z * x1 - mo.x;
                let v1 = w.z * x0 - w.x * x2 - mo.y;
                let v2 = w.x * x1 - w.y * x0 - mo.z;
                let base = a.coord * rows + 3 * m;
                if let Some(dst) = data.get_mut(base..base + 3) {
                    dst[0] += v0;
                    dst[1] += v1;
                    dst[2] += v2;
                }
            }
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
