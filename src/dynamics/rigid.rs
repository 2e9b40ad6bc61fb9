//! Rigid-body dynamics of a [`Model`] in world-origin spatial coordinates.
//!
//! Every joint is unrolled into a chain of one-axis steps: its translation
//! axes (fixed in the joint's parent frame F) then its rotation axes
//! (body-fixed sequence), exactly the order of [`crate::model`]'s joint
//! semantics. Each step i has a motion subspace `S_i` (6-vector, angular
//! part first, all in the lab frame about the lab origin):
//! `S = s (w, o x w)` for a rotation about unit `w` through point `o`,
//! `S = s (0, t)` for a translation along `t`, with `s` the axis scale.
//!
//! Equations (Featherstone 2008, *Rigid Body Dynamics Algorithms*, ch. 5-6,
//! written in one fixed frame so no spatial transforms are needed):
//! - velocity: `V_i = V_pred + S_i qdot_c`;
//! - acceleration: `A_i = A_pred + S_i qddot_c + V_i x_m S_i qdot_c`
//!   (the axis is fixed in its predecessor frame, so `dS/dt = V_pred x_m S`);
//! - gravity enters as a base acceleration `A_0 = (0, -g)`;
//! - body force `f_b = I_b A_b + V_b x_f I_b V_b`; subtree force
//!   `f^c_b = f_b + sum_children f^c`; generalised force `tau_c += S_i . f^c_b`.
//! - mass matrix (composite rigid body): `I^c_b = I_b + sum_children I^c`,
//!   `M_ab = sum over axis pairs (i drives a, j drives b, j at or above i) S_i^T I^c_body(i) S_j`.
//! - forward dynamics: `M qddot = tau + Q - b(q, qdot)` solved by an in-place
//!   Cholesky factorisation.
//!
//! Sign convention: `tau` (and applied generalised forces `Q`) are the
//! generalised forces doing positive work on positive `qdot`, so
//! `M(q) qddot + b(q, qdot) = tau`, `b` = Coriolis, centrifugal and gravity.

use super::DynamicsError;
use crate::linalg::{Cholesky, FactorError};
use crate::model::{AxisKind, BodyId, Model};
use nalgebra::{
    Isometry3, Matrix3, Matrix6, Point3, Translation3, UnitQuaternion, Vector3, Vector6,
};

/// Standard gravity, m/s^2, along lab -y (docs/conventions.md: lab y up).
/// Value: CGPM 1901 standard acceleration of gravity, also OpenSim's default.
pub const STANDARD_GRAVITY: f64 = 9.80665;

/// Lab-frame gravity vector, m/s^2 (lab y up).
pub fn gravity_in_world() -> Vector3<f64> {
    Vector3::new(0.0, -STANDARD_GRAVITY, 0.0)
}

#[inline]
fn ang(v: &Vector6<f64>) -> Vector3<f64> {
    Vector3::new(v[0], v[1], v[2])
}
#[inline]
fn lin(v: &Vector6<f64>) -> Vector3<f64> {
    Vector3::new(v[3], v[4], v[5])
}
#[inline]
fn join(a: Vector3<f64>, l: Vector3<f64>) -> Vector6<f64> {
    Vector6::new(a.x, a.y, a.z, l.x, l.y, l.z)
}
/// Spatial motion cross product `(w, v) x_m (w2, v2) = (w x w2, w x v2 + v x w2)`.
#[inline]
fn cross_motion(a: &Vector6<f64>, b: &Vector6<f64>) -> Vector6<f64> {
    let (w, v, w2, v2) = (ang(a), lin(a), ang(b), lin(b));
    join(w.cross(&w2), w.cross(&v2) + v.cross(&w2))
}
/// Spatial force cross product `(w, v) x_f (n, f) = (w x n + v x f, w x f)`.
#[inline]
fn cross_force(a: &Vector6<f64>, b: &Vector6<f64>) -> Vector6<f64> {
    let (w, v, n, f) = (ang(a), lin(a), ang(b), lin(b));
    join(w.cross(&n) + v.cross(&f), w.cross(&f))
}
#[inline]
fn skew(c: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -c.z, c.y, c.z, 0.0, -c.x, -c.y, c.x, 0.0)
}

/// One unrolled joint axis (see the module docs).
#[derive(Debug, Clone, Copy)]
struct Step {
    /// Driving coordinate, or usize::MAX for a constant axis.
    coord: usize,
    /// Motion subspace in world-origin spatial coordinates (already scaled).
    s: Vector6<f64>,
    /// `V_i x_m S_i qdot_c`: the velocity-product acceleration of the step.
    c: Vector6<f64>,
}

/// Preallocated scratch of the dynamics algorithms for one model. Build once
/// per model and thread; every call after that is allocation-free.
#[derive(Debug, Clone)]
pub struct DynamicsWorkspace {
    n: usize,
    steps: Vec<Step>,
    /// Range of `steps` of body b: `step_start[b]..step_start[b + 1]`.
    step_start: Vec<usize>,
    parent: Vec<Option<usize>>,
    body_to_world: Vec<Isometry3<f64>>,
    /// Spatial inertia of each body about the lab origin, lab axes.
    inertia: Vec<Matrix6<f64>>,
    composite: Vec<Matrix6<f64>>,
    velocity: Vec<Vector6<f64>>,
    acceleration: Vec<Vector6<f64>>,
    force: Vec<Vector6<f64>>,
    mass_matrix: Vec<f64>,
    /// The mass matrix' (or its free block's) factorisation (crate::linalg).
    cholesky: Cholesky,
    rhs: Vec<f64>,
    bias: Vec<f64>,
    gravity: Vector3<f64>,
    /// Coordinates used by the last `update` (for the kinematic state checks).
    q: Vec<f64>,
    qdot: Vec<f64>,
}

impl DynamicsWorkspace {
    /// Workspace for `model` with standard gravity along lab -y.
    pub fn new(model: &Model) -> DynamicsWorkspace {
        let nb = model.bodies().len();
        let n = model.coordinate_count();
        let mut steps = Vec::new();
        let mut step_start = Vec::with_capacity(nb + 1);
        for j in model.joints() {
            step_start.push(steps.len());
            for ax in j.translations.iter().chain(j.rotations.iter()) {
                steps.push(Step {
                    coord: ax.coord.map(|c| c.0).unwrap_or(usize::MAX),
                    s: Vector6::zeros(),
                    c: Vector6::zeros(),
                });
            }
        }
        step_start.push(steps.len());
        DynamicsWorkspace {
            n,
            steps,
            step_start,
            parent: model
                .joints()
                .iter()
                .map(|j| j.parent.map(|p| p.0))
                .collect(),
            body_to_world: vec![Isometry3::identity(); nb],
            inertia: vec![Matrix6::zeros(); nb],
            composite: vec![Matrix6::zeros(); nb],
            velocity: vec![Vector6::zeros(); nb],
            acceleration: vec![Vector6::zeros(); nb],
            force: vec![Vector6::zeros(); nb],
            mass_matrix: vec![0.0; n * n],
            cholesky: Cholesky::new(n),
            rhs: vec![0.0; n],
            bias: vec![0.0; n],
            gravity: gravity_in_world(),
            q: vec![0.0; n],
            qdot: vec![0.0; n],
        }
    }

    /// Replaces the lab gravity vector (m/s^2); zero gravity for energy tests of
    /// the kinetic part alone.
    pub fn set_gravity(&mut self, gravity_in_world: Vector3<f64>) {
        self.gravity = gravity_in_world;
    }

    /// Lab gravity vector in use, m/s^2.
    pub fn gravity(&self) -> Vector3<f64> {
        self.gravity
    }

    /// Number of coordinates.
    pub fn coordinate_count(&self) -> usize {
        self.n
    }

    fn check(&self, model: &Model, v: &[f64], what: &'static str) -> Result<(), DynamicsError> {
        if v.len() != self.n || model.coordinate_count() != self.n {
            return Err(DynamicsError::Length {
                what,
                expected: self.n,
                got: v.len(),
            });
        }
        if let Some(index) = v.iter().position(|x| !x.is_finite()) {
            return Err(DynamicsError::NonFinite { what, index });
        }
        Ok(())
    }

    /// Position and velocity kinematics at `(q, qdot)` (rad, m; rad/s, m/s):
    /// body poses, motion subspaces, body spatial velocities and inertias.
    /// All other calls use the state of the last `update`.
    pub fn update(&mut self, model: &Model, q: &[f64], qdot: &[f64]) -> Result<(), DynamicsError> {
        self.check(model, q, "q")?;
        self.check(model, qdot, "qdot")?;
        let joints = model.joints();
        let bodies = model.bodies();
        if joints.len() != self.body_to_world.len() || bodies.len() != joints.len() {
            return Err(DynamicsError::ModelMismatch);
        }
        self.q.copy_from_slice(q);
        self.qdot.copy_from_slice(qdot);
        for (b, j) in joints.iter().enumerate() {
            let (parent_pose, mut v) = match self.parent[b] {
                Some(p) if p < b => (self.body_to_world[p], self.velocity[p]),
                Some(_) => return Err(DynamicsError::ModelMismatch),
                None => (Isometry3::identity(), Vector6::zeros()),
            };
            let frame_f = parent_pose * j.frame_in_parent;
            let mut p_in_f = Vector3::zeros();
            let mut k = self.step_start[b];
            for ax in &j.translations {
                p_in_f += ax.value(q) * ax.axis.into_inner();
                let t = frame_f.rotation * ax.axis.into_inner();
                k = self.set_step(k, join(Vector3::zeros(), ax.scale * t), &mut v);
            }
            let origin = frame_f * Point3::from(p_in_f);
            let mut rot = frame_f.rotation;
            for ax in &j.rotations {
                debug_assert_eq!(ax.kind, AxisKind::Rotation);
                let w = ax.scale * (rot * ax.axis.into_inner());
                k = self.set_step(k, join(w, origin.coords.cross(&w)), &mut v);
                rot *= UnitQuaternion::from_axis_angle(&ax.axis, ax.value(q));
            }
            let frame_m = Isometry3::from_parts(Translation3::from(origin.coords), rot);
            let pose = frame_m * j.frame_in_child.inverse();
            self.body_to_world[b] = pose;
            self.velocity[b] = v;
            let body = &bodies[b];
            let c = pose * Point3::from(body.com_in_body);
            let r = pose.rotation.to_rotation_matrix();
            let i_w = r.matrix() * body.inertia_about_com * r.matrix().transpose();
            let cx = skew(&c.coords);
            let m = body.mass;
            let mut inertia = Matrix6::zeros();
            inertia
                .fixed_view_mut::<3, 3>(0, 0)
                .copy_from(&(i_w + m * cx * cx.transpose()));
            inertia.fixed_view_mut::<3, 3>(0, 3).copy_from(&(m * cx));
            inertia
                .fixed_view_mut::<3, 3>(3, 0)
                .copy_from(&(m * cx.transpose()));
            inertia
                .fixed_view_mut::<3, 3>(3, 3)
                .copy_from(&(m * Matrix3::identity()));
            self.inertia[b] = inertia;
        }
        Ok(())
    }

    /// Stores step k's subspace and advances the running velocity `v`.
    #[inline]
    fn set_step(&mut self, k: usize, s: Vector6<f64>, v: &mut Vector6<f64>) -> usize {
        if let Some(step) = self.steps.get_mut(k) {
            step.s = s;
            let qd = self.qdot.get(step.coord).copied().unwrap_or(0.0);
            *v += s * qd;
            step.c = cross_motion(v, &(s * qd));
        }
        k + 1
    }

    /// Body poses (body frame to lab) of the last `update`.
    pub fn body_to_world(&self, b: BodyId) -> Option<&Isometry3<f64>> {
        self.body_to_world.get(b.0)
    }

    /// Spatial velocity `(omega, v_O)` of body b in the lab frame about the
    /// lab origin (rad/s, m/s) of the last `update`.
    pub fn body_velocity(&self, b: BodyId) -> Option<Vector6<f64>> {
        self.velocity.get(b.0).copied()
    }

    /// Lab velocity (m/s) of the lab point `x` moving with body b.
    pub fn point_velocity(&self, b: BodyId, x: &Point3<f64>) -> Option<Vector3<f64>> {
        self.velocity
            .get(b.0)
            .map(|v| lin(v) + ang(v).cross(&x.coords))
    }

    /// Angular velocity of body b in the lab frame, rad/s.
    pub fn angular_velocity(&self, b: BodyId) -> Option<Vector3<f64>> {
        self.velocity.get(b.0).map(ang)
    }

    /// Recursive Newton-Euler (module docs): writes into `tau` the generalised
    /// forces `M qddot + b` at the state of the last `update`; with
    /// `with_gravity` false the gravity term is left out.
    fn rnea(&mut self, qddot: Option<&[f64]>, with_gravity: bool, tau: &mut [f64]) {
        let a0 = if with_gravity {
            join(Vector3::zeros(), -self.gravity)
        } else {
            Vector6::zeros()
        };
        let nb = self.body_to_world.len();
        for b in 0..nb {
            let mut a = match self.parent[b] {
                Some(p) => self.acceleration[p],
                None => a0,
            };
            for st in &self.steps[self.step_start[b]..self.step_start[b + 1]] {
                let qdd = qddot.and_then(|x| x.get(st.coord)).copied().unwrap_or(0.0);
                a += st.s * qdd + st.c;
            }
            self.acceleration[b] = a;
            let v = self.velocity[b];
            let h = self.inertia[b] * v;
            self.force[b] = self.inertia[b] * a + cross_force(&v, &h);
        }
        tau.iter_mut().for_each(|t| *t = 0.0);
        for b in (0..nb).rev() {
            let f = self.force[b];
            for st in &self.steps[self.step_start[b]..self.step_start[b + 1]] {
                if let Some(t) = tau.get_mut(st.coord) {
                    *t += st.s.dot(&f);
                }
            }
            if let Some(p) = self.parent[b] {
                self.force[p] += f;
            }
        }
    }

    /// Inverse dynamics `tau = M(q) qddot + b(q, qdot)` at the state of the
    /// last `update` (N m for rotations, N for translations).
    pub fn inverse_dynamics(
        &mut self,
        model: &Model,
        qddot: &[f64],
        tau: &mut [f64],
    ) -> Result<(), DynamicsError> {
        self.check(model, qddot, "qddot")?;
        self.check_out(tau.len())?;
        self.rnea(Some(qddot), true, tau);
        Ok(())
    }

    /// Bias forces `b(q, qdot)` (Coriolis, centrifugal, gravity) at the state
    /// of the last `update`; also kept for [`Self::forward_dynamics`].
    pub fn bias_forces(&mut self) -> &[f64] {
        let mut bias = std::mem::take(&mut self.bias);
        self.rnea(None, true, &mut bias);
        self.bias = bias;
        &self.bias
    }

    /// Mass matrix by the composite-rigid-body algorithm at the last `update`;
    /// row-major n x n (symmetric), kg m^2 / kg m / kg.
    pub fn mass_matrix(&mut self) -> &[f64] {
        let n = self.n;
        let nb = self.body_to_world.len();
        self.composite.copy_from_slice(&self.inertia);
        for b in (0..nb).rev() {
            if let Some(p) = self.parent[b] {
                let c = self.composite[b];
                self.composite[p] += c;
            }
        }
        self.mass_matrix.iter_mut().for_each(|m| *m = 0.0);
        for b in 0..nb {
            let ic = self.composite[b];
            for i in self.step_start[b]..self.step_start[b + 1] {
                let si = self.steps[i];
                if si.coord >= n {
                    continue;
                }
                let f = ic * si.s;
                // Same joint: all ordered pairs.
                for sj in &self.steps[self.step_start[b]..self.step_start[b + 1]] {
                    if sj.coord < n {
                        self.mass_matrix[si.coord * n + sj.coord] += sj.s.dot(&f);
                    }
                }
                // Ancestors: both orders.
                let mut cur = self.parent[b];
                while let Some(a) = cur {
                    for sj in &self.steps[self.step_start[a]..self.step_start[a + 1]] {
                        if sj.coord < n {
                            let v = sj.s.dot(&f);
                            self.mass_matrix[si.coord * n + sj.coord] += v;
                            self.mass_matrix[sj.coord * n + si.coord] += v;
                        }
                    }
                    cur = self.parent[a];
                }
            }
        }
        &self.mass_matrix
    }

    fn check_out(&self, len: usize) -> Result<(), DynamicsError> {
        if len != self.n {
            return Err(DynamicsError::Length {
                what: "output",
                expected: self.n,
                got: len,
            });
        }
        Ok(())
    }

    /// Forward dynamics: solves `M qddot = tau - b` at the state of the last
    /// `update` (mass matrix by CRBA, in-place Cholesky). `tau` holds all
    /// generalised forces (actuation plus applied forces).
    pub fn forward_dynamics(
        &mut self,
        model: &Model,
        tau: &[f64],
        qddot: &mut [f64],
    ) -> Result<(), DynamicsError> {
        self.check(model, tau, "tau")?;
        self.check_out(qddot.len())?;
        self.bias_forces();
        self.mass_matrix();
        let n = self.n;
        for i in 0..n {
            self.rhs[i] = tau[i] - self.bias[i];
        }
        // M is symmetric: its row-major array is the column-major one.
        self.cholesky.matrix_mut(n).copy_from_slice(&self.mass_matrix);
        self.cholesky.factor().map_err(mass_matrix_error)?;
        self.cholesky.solve_in_place(&mut self.rhs);
        qddot.copy_from_slice(&self.rhs);
        Ok(())
    }

    /// Forward dynamics with prescribed coordinates: for `prescribed[i]`
    /// true, `qddot[i]` is an input (the prescribed acceleration); the free
    /// coordinates solve `M_ff qddot_f = tau_f - b_f - M_fp qddot_p` (the
    /// prescribed coordinates' generalised forces are whatever the motion
    /// needs). Allocation-free.
    pub fn forward_dynamics_prescribed(
        &mut self,
        model: &Model,
        tau: &[f64],
        prescribed: &[bool],
        qddot: &mut [f64],
    ) -> Result<(), DynamicsError> {
        self.check(model, tau, "tau")?;
        self.check_out(qddot.len())?;
        self.check_out(prescribed.len())?;
        self.bias_forces();
        self.mass_matrix();
        let n = self.n;
        // The free block M_ff (symmetric, so row- and column-major alike)
        // and its right-hand side, packed into the front of `rhs`.
        let nf = prescribed.iter().filter(|p| !**p).count();
        let m_ff = self.cholesky.matrix_mut(nf);
        let mut rf = 0;
        for i in 0..n {
            if prescribed[i] {
                continue;
            }
            let mut r = tau[i] - self.bias[i];
            let mut cf = 0;
            for j in 0..n {
                if prescribed[j] {
                    r -= self.mass_matrix[i * n + j] * qddot[j];
                } else {
                    m_ff[rf * nf + cf] = self.mass_matrix[i * n + j];
                    cf += 1;
                }
            }
            self.rhs[rf] = r;
            rf += 1;
        }
        self.cholesky.factor().map_err(mass_matrix_error)?;
        self.cholesky.solve_in_place(&mut self.rhs[..nf]);
        let mut k = 0;
        for i in 0..n {
            if !prescribed[i] {
                qddot[i] = self.rhs[k];
                k += 1;
            }
        }
        Ok(())
    }

    /// Kinetic energy `1/2 sum V^T I V` at the last `update`, J.
    pub fn kinetic_energy(&self) -> f64 {
        self.velocity
            .iter()
            .zip(&self.inertia)
            .map(|(v, i)| 0.5 * v.dot(&(i * v)))
            .sum()
    }

    /// Gravitational potential energy `-sum m g . c` at the last `update`, J
    /// (zero at the lab origin height).
    pub fn potential_energy(&self, model: &Model) -> f64 {
        model
            .bodies()
            .iter()
            .zip(&self.body_to_world)
            .map(|(b, x)| -b.mass * self.gravity.dot(&(x * Point3::from(b.com_in_body)).coords))
            .sum()
    }

    /// Adds to `tau` the generalised force of a force `force_in_world` (N)
    /// applied at the lab point `point_in_world` (m) moving with body b:
    /// `tau_c += S_i . (x x f, f)` over the axes of b's chain (= J^T f).
    pub fn add_point_force(
        &self,
        b: BodyId,
        point_in_world: &Point3<f64>,
        force_in_world: &Vector3<f64>,
        tau: &mut [f64],
    ) {
        let f = join(point_in_world.coords.cross(force_in_world), *force_in_world);
        self.add_spatial_force(b, &f, tau);
    }

    /// Adds to `tau` the generalised force of a pure moment (N m, lab frame)
    /// on body b (= J_omega^T moment).
    pub fn add_body_moment(&self, b: BodyId, moment_in_world: &Vector3<f64>, tau: &mut [f64]) {
        self.add_spatial_force(b, &join(*moment_in_world, Vector3::zeros()), tau);
    }

    /// Adds to `tau` the generalised forces of one spatial force per body,
    /// `wrenches[b] = (moment about the lab origin, force)` in the lab
    /// (N m, N): `tau_c += S_c . (sum of the wrenches of the subtree of c's
    /// body)`. One leaf-to-root pass (bodies come parents first, so each
    /// subtree sum is complete when its root is reached) instead of one
    /// chain walk per applied point. `wrenches` is consumed: on return each
    /// entry holds its subtree's sum.
    pub fn add_body_wrenches(&self, wrenches: &mut [Vector6<f64>], tau: &mut [f64]) {
        for b in (0..wrenches.len().min(self.parent.len())).rev() {
            let w = wrenches[b];
            if w == Vector6::zeros() {
                continue;
            }
            if let (Some(s), Some(e)) = (self.step_start.get(b), self.step_start.get(b + 1)) {
                for st in &self.steps[*s..*e] {
                    if let Some(t) = tau.get_mut(st.coord) {
                        *t += st.s.dot(&w);
                    }
                }
            }
            if let Some(p) = self.parent[b] {
                if p < b {
                    wrenches[p] += w;
                }
            }
        }
    }

    fn add_spatial_force(&self, b: BodyId, f: &Vector6<f64>, tau: &mut [f64]) {
        let mut cur = Some(b.0);
        while let Some(body) = cur {
            let (Some(s), Some(e)) = (self.step_start.get(body), self.step_start.get(body + 1))
            else {
                break;
            };
            for st in &self.steps[*s..*e] {
                if let Some(t) = tau.get_mut(st.coord) {
                    *t += st.s.dot(f);
                }
            }
            cur = self.parent.get(body).copied().flatten();
        }
    }
}

/// The dynamics' error for a mass matrix (or free block) the Cholesky
/// factorisation refuses; `coordinate` is the pivot's index in the matrix
/// factorised.
fn mass_matrix_error(e: FactorError) -> DynamicsError {
    match e {
        FactorError::NotPositiveDefinite { pivot } | FactorError::Singular { pivot } => {
            DynamicsError::MassMatrixNotPositive { coordinate: pivot }
        }
    }
}
