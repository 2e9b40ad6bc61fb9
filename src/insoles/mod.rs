//! Insole prediction (docs/method.md section 6, thesis chapter 6): reference
//! torques from estimated kinematics, forward simulation of stance with an
//! insole bushing, the `thesis-69` sweep and its outcomes.
//!
//! # Method
//! 1. **Smoothing** ([`smooth_reference`]): each coordinate is fitted by a
//!    local quadratic (Savitzky-Golay, least squares over `2 k + 1` frames,
//!    clipped at the ends); the fit's value, slope and twice its curvature
//!    are q, qdot, qddot.
//! 2. **Reference torques** ([`reference_torques`]): at every frame,
//!    `tau_ref = M qddot + b - Q_contact - Q_ligaments` (contact of the trial's
//!    ellipsoids with damping, the 36 ligaments); the foot coordinates keep
//!    their torque; the shank's 6 coordinates follow the reference by
//!    **prescribed motion** (their generalised forces are the residuals the
//!    prescribed motion needs; RMS reported in [`ReferenceTorques::residual_rms`]).
//!    This replaces OpenSim's RRA.
//! 3. **Forward simulation** ([`Prediction::simulate`]): shank prescribed, the 8
//!    foot coordinates integrated with the linearly implicit, error-controlled
//!    ROS2 integrator of [`crate::dynamics::rosenbrock`] (the stiff contact
//!    would hold an explicit method to ~1e-5 s steps) under
//!    `tau_ref(t) + tau_controller + Q_ligaments + Q_contact + Q_insole + Q_limits`.
//!    Between frames the reference is the cubic Hermite curve through the
//!    frames' smoothed q and qdot; the reference torques are evaluated on it at
//!    every integrator stage (inverse dynamics minus the ligament and contact
//!    forces met at the reference), and the shank follows it exactly.
//! 4. **Outcomes**: the joint angles of docs/method.md section 7
//!    ([`crate::model::joint_angles`]) at every frame, normalised to 101
//!    points over stance, phase means P1 0-16 %, P2 17-42 %, P3 43-66 %,
//!    P4 67-100 % (inclusive point ranges of the 101-point curve), and
//!    insole - barefoot differences in degrees.
//!
//! Known limits: the contact is the vertical elastic foundation of
//! [`crate::contact`] plus a regularised Coulomb friction per cell
//! ([`ContactForces`]; coefficient not fitted to the patient); the
//! reference torques are evaluated on the cubic Hermite reference between
//! frames.

pub mod mechanism;
pub mod opensim;
pub mod study;
mod synthetic;

pub use mechanism::{
    heel_strike_bushing, BendingTorsion, BendingTorsionPhases, BushingReadout, PhaseMeans,
};
pub use synthetic::{synthetic_trial, SyntheticTrialOptions};

use crate::contact::{visit_contact, ContactModel, ContactPlate};
use crate::dynamics::integrate::IntegratorStats;
use crate::dynamics::rosenbrock::{Rosenbrock, RosenbrockSettings};
use crate::dynamics::{
    Controllers, CoordinateLimits, DynamicsError, DynamicsWorkspace, LigamentParameters, Ligaments,
};
use crate::model::{joint_angles, BodyId, FootJoint, KinematicsWorkspace, Model, Plane};
use nalgebra::{Isometry3, Vector3, Vector6};
use serde::{Deserialize, Serialize};

/// Coordinates 0..6 are the shank's pose (prescribed); 6..14 the foot's.
pub const SHANK_COORDINATES: usize = 6;

/// Errors of the insole prediction.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PredictError {
    /// Dynamics failed (including [`DynamicsError::StepFailed`] with its time).
    #[error("dynamics: {0}")]
    Dynamics(#[from] DynamicsError),
    /// The contact model failed.
    #[error("contact: {0}")]
    Contact(String),
    /// The trial is unusable (too few frames, wrong widths, uneven times).
    #[error("trial: {0}")]
    Trial(String),
    /// The model lacks the foot bodies or standard coordinates.
    #[error("model: {0}")]
    Model(String),
    /// An insole specification that does not parse.
    #[error("insoles: {0}")]
    Insoles(String),
    /// Reading or writing files (CLI).
    #[error("io: {0}")]
    Io(String),
    /// The caller asked the sweep to stop.
    #[error("cancelled")]
    Cancelled,
    /// One simulation of a sweep failed (barefoot when both stiffnesses are None).
    #[error(
        "simulation with bending {bending:?} N m/rad, torsion {torsion:?} N m/rad failed: {source}"
    )]
    Run {
        /// k_B of the failed run, N m/rad (None = barefoot).
        bending: Option<f64>,
        /// k_T of the failed run, N m/rad (None = barefoot).
        torsion: Option<f64>,
        /// What failed (a [`DynamicsError::StepFailed`] carries the time).
        source: Box<PredictError>,
    },
}

/// An estimated stance: the model, its kinematics and its contact.
#[derive(Debug, Clone)]
pub struct StanceTrial {
    /// The subject's model (standard 14 coordinates).
    pub model: Model,
    /// Frame interval, s.
    pub dt_s: f64,
    /// Estimated coordinates per frame (rad, m), heel strike to toe off.
    pub q: Vec<Vec<f64>>,
    /// Contact ellipsoids and damping.
    pub contact: ContactModel,
    /// The pressure plate's cells.
    pub plate: ContactPlate,
    /// Ground height above the plate surface, m.
    pub ground_height_m: f64,
}

/// Smoothed reference motion.
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    /// Frame interval, s.
    pub dt_s: f64,
    /// q per frame.
    pub q: Vec<Vec<f64>>,
    /// qdot per frame.
    pub qdot: Vec<Vec<f64>>,
    /// qddot per frame.
    pub qddot: Vec<Vec<f64>>,
}

/// Local-quadratic (Savitzky-Golay) smoothing and differentiation of frames
/// `q` at interval `dt_s` over `2 half_width + 1` frames (see module docs).
pub fn smooth_reference(
    q: &[Vec<f64>],
    dt_s: f64,
    half_width: usize,
) -> Result<Reference, PredictError> {
    let nf = q.len();
    if nf < 5 || !(dt_s > 0.0 && dt_s.is_finite()) {
        return Err(PredictError::Trial(format!(
            "{nf} frames at dt {dt_s} s: need >= 5 frames, dt > 0"
        )));
    }
    let n = q[0].len();
    if q.iter()
        .any(|f| f.len() != n || f.iter().any(|v| !v.is_finite()))
    {
        return Err(PredictError::Trial(
            "frames of unequal width or non-finite values".into(),
        ));
    }
    let hw = half_width.max(1) as isize;
    let mut out = Reference {
        dt_s,
        q: vec![vec![0.0; n]; nf],
        qdot: vec![vec![0.0; n]; nf],
        qddot: vec![vec![0.0; n]; nf],
    };
    for i in 0..nf as isize {
        let lo = (i - hw).max(0);
        let hi = (i + hw).min(nf as isize - 1);
        // Normal equations of y = a + b s + c s^2, s = (j - i) dt.
        let mut m = nalgebra::Matrix3::<f64>::zeros();
        let mut rhs = vec![nalgebra::Vector3::<f64>::zeros(); n];
        for j in lo..=hi {
            let s = (j - i) as f64 * dt_s;
            let phi = nalgebra::Vector3::new(1.0, s, s * s);
            m += phi * phi.transpose();
            for (c, r) in rhs.iter_mut().enumerate() {
                *r += phi * q[j as usize][c];
            }
        }
        let Some(minv) = m.try_inverse() else {
            return Err(PredictError::Trial("smoothing window too short".into()));
        };
        for (c, r) in rhs.iter().enumerate() {
            let abc = minv * r;
            out.q[i as usize][c] = abc[0];
            out.qdot[i as usize][c] = abc[1];
            out.qddot[i as usize][c] = 2.0 * abc[2];
        }
    }
    Ok(out)
}

/// Dynamic friction coefficient of the sole on the floor, used for the
/// simulations' contact friction. 0.8 is the dynamic coefficient used for
/// foot-floor contact in OpenSim gait models' contact forces (their
/// HuntCrossleyForce / ElasticFoundationForce friction parameters, static
/// 0.8-0.9, dynamic 0.8); ours, not fitted.
pub const FRICTION_COEFFICIENT: f64 = 0.8;
/// Slip speed, m/s, below which the regularised Coulomb friction acts as a
/// viscous damper (OpenSim's `transition_velocity`); 0.05 m/s is ours: a
/// smaller value is stiffer, not more accurate for stance.
pub const FRICTION_TRANSITION_M_PER_S: f64 = 0.05;

/// Contact forces of the trial's ellipsoids as generalised forces, at the
/// dynamics workspace's state: per cell in contact, the normal force
/// `N = p A` (Hunt-Crossley damping of the contact model) at the cell point
/// and a regularised Coulomb friction in the floor plane
/// `f_t = -mu N v_t / sqrt(|v_t|^2 + v_0^2)` (`v_t` the sole point's slip
/// velocity, [`FRICTION_COEFFICIENT`], [`FRICTION_TRANSITION_M_PER_S`]), as
/// OpenSim's elastic foundation has. Without friction the foot's horizontal
/// modes are held only by the prescribed shank, and the passive replay
/// diverged exponentially (e-folding ~30 ms) until the toes flipped.
pub struct ContactForces {
    plate: ContactPlate,
    ground_height_m: f64,
    /// One part per ellipsoid (own single-ellipsoid model and workspace).
    parts: Vec<EllipsoidPart>,
    poses: Vec<Isometry3<f64>>,
    twists: Vec<[f64; 6]>,
    /// Per body: moment about the lab origin (N m) and force (N) of its cells.
    wrenches: Vec<Vector6<f64>>,
    /// Friction coefficient (default [`FRICTION_COEFFICIENT`]; 0 = frictionless).
    pub friction: f64,
    /// Regularisation speed, m/s (default [`FRICTION_TRANSITION_M_PER_S`]).
    pub transition_m_per_s: f64,
    /// Vertical force of the last evaluation, N.
    pub last_force_n: f64,
}

/// One ellipsoid of [`ContactForces`] with its last result. The springs of
/// the foundation are independent and the friction is linear in each
/// cell's normal force, so the ellipsoids' wrenches add; an ellipsoid whose
/// body's pose and twist are bit-for-bit those of its last evaluation gives
/// the same wrench, which is reused (a finite-difference Jacobian column
/// that perturbs a distal joint leaves the proximal bodies' contact as it
/// was).
struct EllipsoidPart {
    model: ContactModel,
    body: usize,
    /// Bits of the body pose (translation, quaternion), twist, friction and
    /// transition speed of the cached result.
    key: Option<[u64; 15]>,
    wrench: Vector6<f64>,
    force_n: f64,
}

impl ContactForces {
    /// Forces for `trial`'s contact model and plate.
    pub fn new(trial: &StanceTrial) -> ContactForces {
        let nb = trial.model.bodies().len();
        let parts = trial
            .contact
            .ellipsoids
            .iter()
            .map(|e| {
                let model = ContactModel {
                    ellipsoids: vec![e.clone()],
                    damping_s_per_m: trial.contact.damping_s_per_m,
                };
                EllipsoidPart {
                    model,
                    body: e.body.0,
                    key: None,
                    wrench: Vector6::zeros(),
                    force_n: 0.0,
                }
            })
            .collect();
        ContactForces {
            plate: trial.plate.clone(),
            ground_height_m: trial.ground_height_m,
            parts,
            poses: vec![Isometry3::identity(); nb],
            twists: vec![[0.0; 6]; nb],
            wrenches: vec![Vector6::zeros(); nb],
            friction: FRICTION_COEFFICIENT,
            transition_m_per_s: FRICTION_TRANSITION_M_PER_S,
            last_force_n: 0.0,
        }
    }

    /// Adds the contact's generalised forces at `dyn_ws`'s state into `tau`.
    pub fn add_generalized_forces(
        &mut self,
        dyn_ws: &DynamicsWorkspace,
        tau: &mut [f64],
    ) -> Result<(), PredictError> {
        let mut wrenches = std::mem::take(&mut self.wrenches);
        wrenches.iter_mut().for_each(|w| *w = Vector6::zeros());
        let out = self.add_body_wrenches(dyn_ws, &mut wrenches);
        if out.is_ok() {
            dyn_ws.add_body_wrenches(&mut wrenches, tau);
        }
        self.wrenches = wrenches;
        out
    }

    /// Adds the contact's forces at `dyn_ws`'s state to the per-body
    /// `wrenches` (moment about the lab origin, force; lab, N m and N), for
    /// [`DynamicsWorkspace::add_body_wrenches`].
    pub fn add_body_wrenches(
        &mut self,
        dyn_ws: &DynamicsWorkspace,
        wrenches: &mut [Vector6<f64>],
    ) -> Result<(), PredictError> {
        for b in 0..self.poses.len() {
            let id = BodyId(b);
            let (Some(x), Some(v)) = (dyn_ws.body_to_world(id), dyn_ws.body_velocity(id)) else {
                return Err(PredictError::Dynamics(DynamicsError::ModelMismatch));
            };
            self.poses[b] = *x;
            let w = Vector3::new(v[0], v[1], v[2]);
            let vo = Vector3::new(v[3], v[4], v[5]) + w.cross(&x.translation.vector);
            self.twists[b] = [w.x, w.y, w.z, vo.x, vo.y, vo.z];
        }
        let area = self.plate.cell_area_m2();
        let mut total = 0.0;
        for part in self.parts.iter_mut() {
            let b = part.body;
            let (Some(x), Some(t), Some(out)) =
                (self.poses.get(b), self.twists.get(b), wrenches.get_mut(b))
            else {
                return Err(PredictError::Dynamics(DynamicsError::ModelMismatch));
            };
            let (tr, rq) = (&x.translation.vector, &x.rotation.coords);
            let key = [
                tr.x,
                tr.y,
                tr.z,
                rq.x,
                rq.y,
                rq.z,
                rq.w,
                t[0],
                t[1],
                t[2],
                t[3],
                t[4],
                t[5],
                self.friction,
                self.transition_m_per_s,
            ]
            .map(f64::to_bits);
            if part.key != Some(key) {
                part.key = None;
                // The cells' forces as one spatial force about the lab
                // origin (sum of x_i x f_i and of f_i): one J^T per body.
                let mut wrench = Vector6::zeros();
                let omega = Vector3::new(t[0], t[1], t[2]);
                let v_origin = Vector3::new(t[3], t[4], t[5]);
                let (mu, v0) = (self.friction, self.transition_m_per_s);
                let force_n = visit_contact(
                    &part.model,
                    &self.plate,
                    &self.poses,
                    self.ground_height_m,
                    &self.twists,
                    |c| {
                        let point = c.point_lab_m;
                        let normal = c.pressure_pa * area;
                        // Slip velocity of the sole point in the floor plane
                        // (lab y up); the twist's linear part is the body
                        // origin's velocity.
                        let v = v_origin + omega.cross(&(point - tr));
                        let (vx, vz) = (v.x, v.z);
                        let scale = mu * normal / (vx * vx + vz * vz + v0 * v0).sqrt();
                        let f = Vector3::new(-scale * vx, normal, -scale * vz);
                        let m = point.cross(&f);
                        wrench += Vector6::new(m.x, m.y, m.z, f.x, f.y, f.z);
                    },
                )
                .map_err(|e| PredictError::Contact(e.to_string()))?;
                part.wrench = wrench;
                part.force_n = force_n;
                part.key = Some(key);
            }
            *out += part.wrench;
            total += part.force_n;
        }
        self.last_force_n = total;
        Ok(())
    }
}

/// The reference between frames and its torques (module docs, step 3):
/// on piece `k`, the cubic Hermite curve through the frames' smoothed q and
/// qdot, and `tau_ref = M qddot + b - Q_ligaments - Q_contact` at that
/// state. Own workspaces, so evaluations do not allocate; one home for
/// `Prediction::simulate` and the OpenSim case (`opensim`).
pub(crate) struct ReferenceAt<'r> {
    reference: &'r Reference,
    model: &'r Model,
    ligaments: &'r Ligaments,
    ws: DynamicsWorkspace,
    contact: ContactForces,
    wrenches: Vec<Vector6<f64>>,
    passive: Vec<f64>,
    /// Reference q, qdot, qddot at the last evaluation.
    pub q: Vec<f64>,
    pub qdot: Vec<f64>,
    pub qddot: Vec<f64>,
    /// Reference generalised forces at the last evaluation, N m / N.
    pub tau: Vec<f64>,
}

impl<'r> ReferenceAt<'r> {
    /// Evaluator of `reference` on `trial` with `ligaments`.
    pub(crate) fn new(
        trial: &'r StanceTrial,
        reference: &'r Reference,
        ligaments: &'r Ligaments,
    ) -> ReferenceAt<'r> {
        let model = &trial.model;
        let n = model.coordinate_count();
        ReferenceAt {
            reference,
            model,
            ligaments,
            ws: DynamicsWorkspace::new(model),
            contact: ContactForces::new(trial),
            wrenches: vec![Vector6::zeros(); model.bodies().len()],
            passive: vec![0.0; n],
            q: vec![0.0; n],
            qdot: vec![0.0; n],
            qddot: vec![0.0; n],
            tau: vec![0.0; n],
        }
    }

    /// State and torques at time `t` on piece `k` (frames k, k+1; the
    /// piece's parameter clamped to [0, 1]).
    pub(crate) fn evaluate(&mut self, k: usize, t: f64) -> Result<(), PredictError> {
        let r = self.reference;
        let dt = r.dt_s;
        let sx = ((t / dt) - k as f64).clamp(0.0, 1.0);
        let (s2, s3) = (sx * sx, sx * sx * sx);
        let h = [2.0 * s3 - 3.0 * s2 + 1.0, s3 - 2.0 * s2 + sx, -2.0 * s3 + 3.0 * s2, s3 - s2];
        let hd = [
            6.0 * s2 - 6.0 * sx,
            3.0 * s2 - 4.0 * sx + 1.0,
            -6.0 * s2 + 6.0 * sx,
            3.0 * s2 - 2.0 * sx,
        ];
        let hdd = [12.0 * sx - 6.0, 6.0 * sx - 4.0, -12.0 * sx + 6.0, 6.0 * sx - 2.0];
        for i in 0..self.q.len() {
            let (a, va, b, vb) =
                (r.q[k][i], r.qdot[k][i] * dt, r.q[k + 1][i], r.qdot[k + 1][i] * dt);
            self.q[i] = h[0] * a + h[1] * va + h[2] * b + h[3] * vb;
            self.qdot[i] = (hd[0] * a + hd[1] * va + hd[2] * b + hd[3] * vb) / dt;
            self.qddot[i] = (hdd[0] * a + hdd[1] * va + hdd[2] * b + hdd[3] * vb) / (dt * dt);
        }
        // Inverse dynamics of the reference minus the passive forces it meets there.
        self.ws.update(self.model, &self.q, &self.qdot)?;
        self.ws.inverse_dynamics(self.model, &self.qddot, &mut self.tau)?;
        self.passive.iter_mut().for_each(|v| *v = 0.0);
        self.wrenches.iter_mut().for_each(|w| *w = Vector6::zeros());
        self.ligaments.add_body_wrenches(&self.ws, &mut self.wrenches);
        self.contact.add_body_wrenches(&self.ws, &mut self.wrenches)?;
        self.ws.add_body_wrenches(&mut self.wrenches, &mut self.passive);
        for (t, p) in self.tau.iter_mut().zip(&self.passive) {
            *t -= p;
        }
        Ok(())
    }
}

/// Reference torques of a trial.
#[derive(Debug, Clone, PartialEq)]
pub struct ReferenceTorques {
    /// Smoothed reference.
    pub reference: Reference,
    /// Generalised forces per frame (foot coordinates: the torques to
    /// replay; shank coordinates: the prescribed motion's residuals), N m / N.
    pub tau: Vec<Vec<f64>>,
    /// RMS over frames of the 6 shank residuals: 3 moments (N m) then 3 forces (N).
    pub residual_rms: [f64; 6],
    /// Vertical contact force per frame, N.
    pub contact_force_n: Vec<f64>,
}

/// Inverse dynamics of the smoothed trial (module docs, step 2).
pub fn reference_torques(
    trial: &StanceTrial,
    ligament_params: &LigamentParameters,
    smoothing_half_width: usize,
) -> Result<ReferenceTorques, PredictError> {
    let model = &trial.model;
    if !model.has_standard_coordinates() || model.foot_bodies().is_none() {
        return Err(PredictError::Model(
            "insole prediction needs the standard 14-coordinate foot model".into(),
        ));
    }
    let reference = smooth_reference(&trial.q, trial.dt_s, smoothing_half_width)?;
    if reference.q[0].len() != model.coordinate_count() {
        return Err(PredictError::Trial(
            "frame width differs from the model's coordinates".into(),
        ));
    }
    let n = model.coordinate_count();
    let mut ws = DynamicsWorkspace::new(model);
    let ligaments = Ligaments::new(model, ligament_params)?;
    let mut contact = ContactForces::new(trial);
    let mut tau = Vec::with_capacity(reference.q.len());
    let mut applied = vec![0.0; n];
    let mut sq = [0.0; 6];
    let mut force = Vec::with_capacity(reference.q.len());
    for i in 0..reference.q.len() {
        ws.update(model, &reference.q[i], &reference.qdot[i])?;
        let mut t = vec![0.0; n];
        ws.inverse_dynamics(model, &reference.qddot[i], &mut t)?;
        applied.iter_mut().for_each(|v| *v = 0.0);
        ligaments.add_generalized_forces(&ws, model, &mut applied);
        contact.add_generalized_forces(&ws, &mut applied)?;
        for c in 0..n {
            t[c] -= applied[c];
        }
        for c in 0..SHANK_COORDINATES {
            sq[c] += t[c] * t[c];
        }
        force.push(contact.last_force_n);
        tau.push(t);
    }
    let nf = tau.len().max(1) as f64;
    Ok(ReferenceTorques {
        reference,
        tau,
        residual_rms: sq.map(|s| (s / nf).sqrt()),
        contact_force_n: force,
    })
}

/// Which correction controller gains (thesis 6.3.8 and 6.5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControllerMode {
    /// k_p = 0.01 N m/rad, k_v = 0.2 N m s/rad.
    Passive,
    /// k_p = 100 N m/rad, k_v = 20 N m s/rad.
    Adapting,
}

/// One insole: bending and torsional stiffness, N m/rad.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Insole {
    /// k_B, about the medio-lateral axis, N m/rad.
    pub bending: f64,
    /// k_T, about the antero-posterior axis, N m/rad.
    pub torsion: f64,
}

impl Insole {
    /// The insole as bushing parameters: its two stiffnesses, no damping
    /// (the insole model of thesis 6.3.7 is purely elastic).
    pub fn bushing_parameters(self) -> crate::dynamics::BushingParameters {
        crate::dynamics::BushingParameters {
            torsion_n_m_per_rad: self.torsion,
            bending_n_m_per_rad: self.bending,
            damping_n_m_s_per_rad: [0.0; 3],
        }
    }
}

/// The thesis' 69 insoles: pure torsion T = 1..6 (B = 0), pure bending
/// B = 10..90 step 10 (T = 0), and all 54 combinations (thesis 6.3.2, 6.3.7).
pub fn thesis_69() -> Vec<Insole> {
    let mut out = Vec::with_capacity(69);
    for t in 1..=6 {
        out.push(Insole {
            bending: 0.0,
            torsion: t as f64,
        });
    }
    for b in 1..=9 {
        out.push(Insole {
            bending: 10.0 * b as f64,
            torsion: 0.0,
        });
    }
    for b in 1..=9 {
        for t in 1..=6 {
            out.push(Insole {
                bending: 10.0 * b as f64,
                torsion: t as f64,
            });
        }
    }
    out
}

/// Parses `thesis-69` or `B:T[,B:T...]` (N m/rad).
pub fn parse_insoles(spec: &str) -> Result<Vec<Insole>, PredictError> {
    if spec.trim() == "thesis-69" {
        return Ok(thesis_69());
    }
    spec.split(',')
        .map(|item| {
            let (b, t) = item
                .trim()
                .split_once(':')
                .ok_or_else(|| PredictError::Insoles(format!("'{item}': expected B:T")))?;
            let parse = |s: &str| {
                s.trim()
                    .parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite() && *v >= 0.0 && *v <= 1e4)
                    .ok_or_else(|| {
                        PredictError::Insoles(format!(
                            "'{item}': stiffness must be in [0, 1e4] N m/rad"
                        ))
                    })
            };
            Ok(Insole {
                bending: parse(b)?,
                torsion: parse(t)?,
            })
        })
        .collect()
}

/// Joint-angle curves of one simulation, degrees, 101 points per joint and plane.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AngleCurves {
    /// `[joint][plane][point]`: joints tibia_calcaneus, calcaneus_midfoot,
    /// midfoot_forefoot; planes sagittal, coronal, transverse; degrees.
    pub curves: Vec<Vec<Vec<f64>>>,
}

/// The three joints and planes in output order.
pub const JOINTS: [(FootJoint, &str); 3] = [
    (FootJoint::TibiaCalcaneus, "tibia_calcaneus"),
    (FootJoint::CalcaneusMidfoot, "calcaneus_midfoot"),
    (FootJoint::MidfootForefoot, "midfoot_forefoot"),
];
/// Planes in output order.
pub const PLANES: [(Plane, &str); 3] = [
    (Plane::Sagittal, "sagittal"),
    (Plane::Coronal, "coronal"),
    (Plane::Transverse, "transverse"),
];
/// Phase bounds on the 101-point curve, inclusive (docs/method.md section 7).
pub const PHASES: [(usize, usize); 4] = {
    // One home for the phase boundaries: crate::outcomes::PHASES.
    let p = crate::outcomes::PHASES;
    [
        (p[0].1, p[0].2),
        (p[1].1, p[1].2),
        (p[2].1, p[2].2),
        (p[3].1, p[3].2),
    ]
};

impl AngleCurves {
    /// Curves from frames of q (normalised to 101 points by linear interpolation).
    pub fn from_frames(model: &Model, q: &[Vec<f64>]) -> Result<AngleCurves, PredictError> {
        let nf = q.len();
        if nf < 2 {
            return Err(PredictError::Trial("need >= 2 frames".into()));
        }
        let mut kin = KinematicsWorkspace::new(model);
        let mut raw = vec![vec![vec![0.0; nf]; 3]; 3];
        for (i, qi) in q.iter().enumerate() {
            kin.update(model, qi)
                .map_err(|e| PredictError::Model(e.to_string()))?;
            for (j, (joint, _)) in JOINTS.iter().enumerate() {
                let a = joint_angles(model, &kin, *joint)
                    .ok_or_else(|| PredictError::Model("joint angles unavailable".into()))?;
                for (p, (plane, _)) in PLANES.iter().enumerate() {
                    raw[j][p][i] = a.get(*plane).to_degrees();
                }
            }
        }
        let curves = raw
            .iter()
            .map(|planes| {
                planes
                    .iter()
                    .map(|c| {
                        (0..101)
                            .map(|k| {
                                let x = k as f64 / 100.0 * (nf - 1) as f64;
                                let i0 = (x.floor() as usize).min(nf - 2);
                                let f = x - i0 as f64;
                                c[i0] * (1.0 - f) + c[i0 + 1] * f
                            })
                            .collect()
                    })
                    .collect()
            })
            .collect();
        Ok(AngleCurves { curves })
    }

    /// Phase means `[joint][plane][phase]`, degrees.
    pub fn phase_means(&self) -> [[[f64; 4]; 3]; 3] {
        let mut out = [[[0.0; 4]; 3]; 3];
        for j in 0..3 {
            for p in 0..3 {
                for (k, (a, b)) in PHASES.iter().enumerate() {
                    let c = &self.curves[j][p];
                    out[j][p][k] = c[*a..=*b].iter().sum::<f64>() / (b - a + 1) as f64;
                }
            }
        }
        out
    }
}

/// The integrator settings of the stance simulations: ROS2 with rtol 1e-4,
/// atol 1e-5 rad on the angles and 3e-5 rad/s on the speeds, one Jacobian
/// over up to 32 accepted steps (a rejection still refreshes it), step
/// growth at most 2x.
///
/// Chosen by a convergence study on the synthetic stance (`cargo bench
/// --bench dynamics` with `PODOKIN_ROS`, figures in docs/insoles.md): the
/// insole - barefoot phase means of a pure-bending (90) and a pure-torsion
/// (6) insole agree with a run at 30x tighter tolerances (rtol 3e-5, atol
/// 3e-6) within 0.03 deg, at half the derivative evaluations of the
/// previous settings (speeds 1e-5, Jacobian every 4 steps, growth 4).
/// Looser speed tolerances do not pay: at 1e-4 rad/s the differences move
/// by up to 0.2 deg, at 1e-3 by degrees (the passive foot is sensitive to
/// small perturbations, docs/insoles.md).
pub fn stance_integrator_settings() -> RosenbrockSettings {
    RosenbrockSettings {
        rtol: 1e-4,
        atol: 1e-5,
        atol_speeds: Some(3e-5),
        jacobian_reuse: 32,
        max_growth: 2.0,
        ..RosenbrockSettings::default()
    }
}

/// A prepared prediction: reference torques and the force elements shared by every insole.
pub struct Prediction<'a> {
    trial: &'a StanceTrial,
    reference: ReferenceTorques,
    ligament_params: LigamentParameters,
    /// Integrator settings for every run (ROS2, [`crate::dynamics::rosenbrock`]).
    pub settings: RosenbrockSettings,
}

/// One stance simulation's result.
#[derive(Debug, Clone, PartialEq)]
pub struct StanceResult {
    /// Simulated q at the reference frames.
    pub q: Vec<Vec<f64>>,
    /// Simulated qdot at the reference frames (the shank's: the reference's).
    pub qdot: Vec<Vec<f64>>,
    /// Integrator statistics.
    pub stats: IntegratorStats,
}

impl<'a> Prediction<'a> {
    /// Prepares `trial`: smoothing and reference torques (smoothing over 5 frames).
    pub fn new(
        trial: &'a StanceTrial,
        ligament_params: LigamentParameters,
    ) -> Result<Prediction<'a>, PredictError> {
        let reference = reference_torques(trial, &ligament_params, 2)?;
        Ok(Prediction {
            trial,
            reference,
            ligament_params,
            settings: stance_integrator_settings(),
        })
    }

    /// The reference torques.
    pub fn reference(&self) -> &ReferenceTorques {
        &self.reference
    }

    /// Forward simulation of stance with an optional insole (module docs, step 3).
    pub fn simulate(
        &self,
        insole: Option<Insole>,
        mode: ControllerMode,
    ) -> Result<StanceResult, PredictError> {
        let model = &self.trial.model;
        let n = model.coordinate_count();
        let r = &self.reference.reference;
        let nf = r.q.len();
        let foot: Vec<usize> = (SHANK_COORDINATES..n).collect();
        let controllers = match mode {
            ControllerMode::Passive => Controllers::passive(foot.clone()),
            ControllerMode::Adapting => Controllers::adapting(foot.clone()),
        };
        let limits = CoordinateLimits::from_model(model, &foot);
        let ligaments = Ligaments::new(model, &self.ligament_params)?;
        let mut ws = DynamicsWorkspace::new(model);
        let bushing = match insole {
            Some(i) => Some(self.bushing(i)?),
            None => None,
        };
        let mut contact = ContactForces::new(self.trial);
        let mut wrenches = vec![Vector6::zeros(); model.bodies().len()];
        let prescribed: Vec<bool> = (0..n).map(|i| i < SHANK_COORDINATES).collect();
        let nfoot = n - SHANK_COORDINATES;
        let mut y = vec![0.0; 2 * nfoot];
        y[..nfoot].copy_from_slice(&r.q[0][SHANK_COORDINATES..]);
        y[nfoot..].copy_from_slice(&r.qdot[0][SHANK_COORDINATES..]);
        let (mut q, mut qd, mut qdd, mut tau) =
            (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        let dt = r.dt_s;
        let mut reference = ReferenceAt::new(self.trial, r, &ligaments);
        let mut integ = Rosenbrock::new(2 * nfoot, self.settings);
        let mut out = Vec::with_capacity(nf);
        out.push(r.q[0].clone());
        let mut out_qdot = Vec::with_capacity(nf);
        out_qdot.push(r.qdot[0].clone());
        let mut stats = IntegratorStats::default();
        let mut contact_err: Option<PredictError> = None;
        // The reference part of the forces depends on t only; the Jacobian's
        // columns all ask for the same t, so it is computed once per t.
        let mut reference_at: f64;
        for k in 0..nf - 1 {
            let t0 = k as f64 * dt;
            let t1 = (k + 1) as f64 * dt;
            // The Hermite pieces meet with equal q and qdot but not qddot.
            reference_at = f64::NAN;
            let s = integ.integrate(
                t0,
                t1,
                &mut y,
                |t, y, dy| {
                    if t.to_bits() != reference_at.to_bits() {
                        match reference.evaluate(k, t) {
                            Ok(()) => {}
                            Err(PredictError::Dynamics(e)) => return Err(e),
                            Err(e) => {
                                contact_err = Some(e);
                                return Err(DynamicsError::BadParameter {
                                    what: "contact".into(),
                                });
                            }
                        }
                        reference_at = t;
                    }
                    let (qref, qdref, qddref, tau_ref) =
                        (&reference.q, &reference.qdot, &reference.qddot, &reference.tau);
                    for i in 0..n {
                        tau[i] = tau_ref[i];
                        if i < SHANK_COORDINATES {
                            q[i] = qref[i];
                            qd[i] = qdref[i];
                            qdd[i] = qddref[i];
                        } else {
                            q[i] = y[i - SHANK_COORDINATES];
                            qd[i] = y[nfoot + i - SHANK_COORDINATES];
                        }
                    }
                    ws.update(model, &q, &qd)?;
                    // Ligament and contact forces as one wrench per body: one
                    // tree pass for all of them.
                    wrenches.iter_mut().for_each(|w| *w = Vector6::zeros());
                    ligaments.add_body_wrenches(&ws, &mut wrenches);
                    if let Err(e) = contact.add_body_wrenches(&ws, &mut wrenches) {
                        contact_err = Some(e);
                        return Err(DynamicsError::BadParameter {
                            what: "contact".into(),
                        });
                    }
                    ws.add_body_wrenches(&mut wrenches, &mut tau);
                    if let Some(b) = &bushing {
                        b.add_generalized_forces(&ws, &mut tau);
                    }
                    controllers.add_generalized_forces(&q, &qd, qref, qdref, &mut tau);
                    limits.add_generalized_forces(&q, &qd, &mut tau);
                    ws.forward_dynamics_prescribed(model, &tau, &prescribed, &mut qdd)?;
                    dy[..nfoot].copy_from_slice(&y[nfoot..]);
                    dy[nfoot..].copy_from_slice(&qdd[SHANK_COORDINATES..]);
                    Ok(())
                },
                |_, _| {},
            );
            let s = match s {
                Ok(s) => s,
                Err(e) => return Err(contact_err.take().unwrap_or(PredictError::Dynamics(e))),
            };
            stats.accepted += s.accepted;
            stats.rejected += s.rejected;
            stats.evaluations += s.evaluations;
            stats.min_step_s = if k == 0 {
                s.min_step_s
            } else {
                stats.min_step_s.min(s.min_step_s)
            };
            let mut frame = r.q[k + 1].clone();
            frame[SHANK_COORDINATES..].copy_from_slice(&y[..nfoot]);
            out.push(frame);
            let mut frame_qdot = r.qdot[k + 1].clone();
            frame_qdot[SHANK_COORDINATES..].copy_from_slice(&y[nfoot..]);
            out_qdot.push(frame_qdot);
        }
        Ok(StanceResult {
            q: out,
            qdot: out_qdot,
            stats,
        })
    }
}

/// One insole's outcome in `sweep.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InsoleOutcome {
    /// k_B, N m/rad.
    pub bending: f64,
    /// k_T, N m/rad.
    pub torsion: f64,
    /// `{JOINT: {PLANE: {P1, P2, P3, P4}}}`, insole - barefoot phase means, degrees.
    pub differences: serde_json::Value,
    /// Simulated joint angles (101 points over stance, degrees), `{JOINT: {PLANE: [..]}}`.
    pub joint_angles_deg: serde_json::Value,
    /// The mechanism, part 1: the **barefoot** rotation of the forefoot
    /// relative to the calcaneus from their heel-strike alignment, per phase
    /// (`{bending: {P1..P4}, torsion: {P1..P4}}`), degrees: exactly the
    /// deflection this insole's bushing would resist (the bushing's own
    /// deflection, [`crate::dynamics::Bushing::deflection_of`], on the
    /// barefoot simulation's frames; the same for every insole of a sweep).
    /// Bending about the calcaneus' medio-lateral axis, forefoot
    /// plantarflexion +; torsion about its antero-posterior axis, forefoot
    /// eversion +; both sides alike ([`mechanism`] module docs).
    pub forefoot_to_calcaneus_deflection_deg: BendingTorsionPhases,
    /// The mechanism, part 2: the moment of this insole's bushing on the
    /// forefoot in this insole's simulation, per phase, N m
    /// ([`crate::dynamics::Bushing::moment_on_forefoot_in_frame1`], components
    /// on the calcaneus-fixed bushing axes): bending + plantarflexes the
    /// forefoot, torsion + everts it (the calcaneus gets the opposite
    /// moment). Roughly `-k_B` times the insole run's own bending
    /// deflection (and `-k_T` times its torsion), which the insole makes
    /// smaller than the barefoot one.
    pub bushing_moment_nm: BendingTorsionPhases,
}

/// The sweep's result (`sweep.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepResult {
    /// Controller mode used.
    pub controller: ControllerMode,
    /// Barefoot curves `{JOINT: {PLANE: [..]}}`, degrees.
    pub barefoot: serde_json::Value,
    /// Per insole.
    pub insoles: Vec<InsoleOutcome>,
    /// Shank residual RMS of the reference (3 N m then 3 N).
    pub residual_rms: [f64; 6],
}

fn curves_json(c: &AngleCurves) -> serde_json::Value {
    let mut m = serde_json::Map::new();
    for (j, (_, jn)) in JOINTS.iter().enumerate() {
        let mut pm = serde_json::Map::new();
        for (p, (_, pn)) in PLANES.iter().enumerate() {
            pm.insert(pn.to_string(), serde_json::json!(c.curves[j][p]));
        }
        m.insert(jn.to_string(), serde_json::Value::Object(pm));
    }
    serde_json::Value::Object(m)
}

/// Runs barefoot plus every insole, in parallel over `threads` (>= 1) with
/// `std::thread::scope`, and forms the outcomes.
pub fn run_sweep(
    prediction: &Prediction<'_>,
    insoles: &[Insole],
    mode: ControllerMode,
    threads: usize,
) -> Result<SweepResult, PredictError> {
    run_sweep_with_progress(prediction, insoles, mode, threads, &|_, _| true)
}

/// [`run_sweep`] calling `progress(done, total)` after each simulation (from
/// any of the threads); when it returns false the remaining simulations are
/// skipped and the sweep ends with [`PredictError::Cancelled`].
pub fn run_sweep_with_progress(
    prediction: &Prediction<'_>,
    insoles: &[Insole],
    mode: ControllerMode,
    threads: usize,
    progress: &(dyn Fn(usize, usize) -> bool + Sync),
) -> Result<SweepResult, PredictError> {
    let model = &prediction.trial.model;
    let mut jobs: Vec<Option<Insole>> = vec![None];
    jobs.extend(insoles.iter().copied().map(Some));
    let threads = threads.max(1).min(jobs.len());
    let next = std::sync::atomic::AtomicUsize::new(0);
    let done = std::sync::atomic::AtomicUsize::new(0);
    let stop = std::sync::atomic::AtomicBool::new(false);
    type RunOutcome = (AngleCurves, Vec<BendingTorsion>, Vec<BendingTorsion>);
    let mut results: Vec<Option<Result<RunOutcome, PredictError>>> =
        (0..jobs.len()).map(|_| None).collect();
    std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads)
            .map(|_| {
                s.spawn(|| {
                    let mut mine = Vec::new();
                    loop {
                        if stop.load(std::sync::atomic::Ordering::Relaxed) {
                            break;
                        }
                        let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        let Some(job) = jobs.get(i) else { break };
                        let r = prediction
                            .simulate(*job, mode)
                            .and_then(|res| {
                                let curves = AngleCurves::from_frames(model, &res.q)?;
                                // Barefoot: the deflection (a stiffness-free
                                // bushing has the same frames and no moment).
                                let bushing = job.unwrap_or(Insole {
                                    bending: 0.0,
                                    torsion: 0.0,
                                });
                                let mech = prediction.mechanism_frames(bushing, &res)?;
                                Ok((
                                    curves,
                                    mech.iter().map(|m| m.deflection_deg).collect(),
                                    mech.iter().map(|m| m.moment_nm).collect(),
                                ))
                            })
                            .map_err(|e| PredictError::Run {
                                bending: job.map(|i| i.bending),
                                torsion: job.map(|i| i.torsion),
                                source: Box::new(e),
                            });
                        let failed = r.is_err();
                        mine.push((i, r));
                        let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                        // One failure fails the sweep: stop the others early.
                        if failed || !progress(d, jobs.len()) {
                            stop.store(true, std::sync::atomic::Ordering::Relaxed);
                        }
                    }
                    mine
                })
            })
            .collect();
        for h in handles {
            if let Ok(list) = h.join() {
                for (i, r) in list {
                    results[i] = Some(r);
                }
            }
        }
    });
    // A failed run is the sweep's error (the first in job order).
    if let Some(e) = results.iter().flatten().find_map(|r| r.as_ref().err()) {
        return Err(e.clone());
    }
    if stop.load(std::sync::atomic::Ordering::Relaxed) && results.iter().any(Option::is_none) {
        return Err(PredictError::Cancelled);
    }
    let mut curves = Vec::with_capacity(jobs.len());
    for r in results {
        curves.push(
            r.unwrap_or_else(|| Err(PredictError::Trial("a simulation thread panicked".into())))?,
        );
    }
    let bare = curves[0].0.phase_means();
    let deflection = BendingTorsionPhases::of_frames(&curves[0].1)?;
    let mut outcomes = Vec::with_capacity(insoles.len());
    for (k, ins) in insoles.iter().enumerate() {
        let (c, _, moment) = &curves[k + 1];
        let pm = c.phase_means();
        let mut jm = serde_json::Map::new();
        for (j, (_, jn)) in JOINTS.iter().enumerate() {
            let mut plm = serde_json::Map::new();
            for (p, (_, pn)) in PLANES.iter().enumerate() {
                let d = |ph: usize| pm[j][p][ph] - bare[j][p][ph];
                plm.insert(
                    pn.to_string(),
                    serde_json::json!({"P1": d(0), "P2": d(1), "P3": d(2), "P4": d(3)}),
                );
            }
            jm.insert(jn.to_string(), serde_json::Value::Object(plm));
        }
        outcomes.push(InsoleOutcome {
            bending: ins.bending,
            torsion: ins.torsion,
            differences: serde_json::Value::Object(jm),
            joint_angles_deg: curves_json(c),
            forefoot_to_calcaneus_deflection_deg: deflection,
            bushing_moment_nm: BendingTorsionPhases::of_frames(moment)?,
        });
    }
    Ok(SweepResult {
        controller: mode,
        barefoot: curves_json(&curves[0].0),
        insoles: outcomes,
        residual_rms: prediction.reference.residual_rms,
    })
}

/// Number of worker threads: the machine's available parallelism.
pub fn default_threads() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

/// The input file of `podokin predict` (`crate::cli`): `TRIAL_DIR/predict_input.json`,
/// what `podokin estimate` (or a test) writes for the prediction. When
/// `TRIAL_DIR/model.osim` exists it is the model; otherwise the built-in
/// model of `side`.
///
/// ```json
/// {"side": "R", "dt_s": 0.01,
///  "coordinates": ["shank_tilt", ...],          // the model's names, any order
///  "q": [[...], ...],                            // per frame, rad / m
///  "contact": {"ellipsoids": [...], "damping_s_per_m": 1.0},
///  "grid": {"rows": 64, "cols": 64, "row_pitch_m": 0.00762, "col_pitch_m": 0.00508,
///           "first_cell": [0, 0], "active": [true, ...]},
///  "plate_pose": {"origin": [..], "row_axis": [..], "col_axis": [..]},
///  "ground_height_m": 0.0}
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PredictInput {
    /// Foot side.
    pub side: crate::recording::Side,
    /// Frame interval, s.
    pub dt_s: f64,
    /// Coordinate names of the columns of `q`.
    pub coordinates: Vec<String>,
    /// Estimated coordinates per frame.
    pub q: Vec<Vec<f64>>,
    /// Contact model of the trial.
    pub contact: ContactModel,
    /// Pressure plate grid.
    pub grid: crate::recording::PressureGrid,
    /// Plate pose in the lab.
    pub plate_pose: crate::contact::PlatePose,
    /// Ground height above the plate, m.
    pub ground_height_m: f64,
}

impl PredictInput {
    /// The trial it describes, on `model`.
    pub fn to_trial(&self, model: Model) -> Result<StanceTrial, PredictError> {
        let mut columns = Vec::with_capacity(model.coordinate_count());
        for c in model.coordinates() {
            let k = self
                .coordinates
                .iter()
                .position(|n| n == &c.name)
                .ok_or_else(|| {
                    PredictError::Trial(format!("coordinate {} missing from the input", c.name))
                })?;
            columns.push(k);
        }
        let mut q = Vec::with_capacity(self.q.len());
        for (i, row) in self.q.iter().enumerate() {
            let mut frame = Vec::with_capacity(columns.len());
            for &k in &columns {
                frame.push(
                    *row.get(k)
                        .ok_or_else(|| PredictError::Trial(format!("frame {i} is too short")))?,
                );
            }
            q.push(frame);
        }
        self.contact
            .validate()
            .map_err(|e| PredictError::Contact(e.to_string()))?;
        let plate = ContactPlate::new(&self.grid, self.plate_pose)
            .map_err(|e| PredictError::Contact(e.to_string()))?;
        if !self.ground_height_m.is_finite() {
            return Err(PredictError::Trial("ground height not finite".into()));
        }
        Ok(StanceTrial {
            model,
            dt_s: self.dt_s,
            q,
            contact: self.contact.clone(),
            plate,
            ground_height_m: self.ground_height_m,
        })
    }
}


impl StanceTrial {
    /// The [`PredictInput`] of this trial (for writing a trial directory).
    pub fn to_input(&self, grid: crate::recording::PressureGrid) -> PredictInput {
        PredictInput {
            side: self.model.side,
            dt_s: self.dt_s,
            coordinates: self
                .model
                .coordinates()
                .iter()
                .map(|c| c.name.clone())
                .collect(),
            q: self.q.clone(),
            contact: self.contact.clone(),
            grid,
            plate_pose: *self.plate.pose(),
            ground_height_m: self.ground_height_m,
        }
    }
}

/// Hunt-Crossley damping given to an estimated contact model for the
/// forward simulations, s/m: the estimator's contact is quasi-static (no
/// damping). 1 s/m is within the dissipation used by OpenSim foot-ground
/// contact models (HuntCrossleyForce / SmoothSphereHalfSpaceForce
/// `dissipation` 1-2 s/m, e.g. the OpenSim gait models' contact spheres);
/// ours, not fitted.
pub const PREDICTION_CONTACT_DAMPING_S_PER_M: f64 = 1.0;

impl StanceTrial {
    /// The stance of an estimated trial (the `kinematics` result or
    /// `podokin estimate`'s `summary.json`) on `model` (the one it was
    /// estimated with), with the contact damping
    /// [`PREDICTION_CONTACT_DAMPING_S_PER_M`].
    ///
    /// Errors: no full contact model stored (results made before it was
    /// kept), coordinates that do not match the model, fewer than 5 frames,
    /// or frame times that are missing or not evenly spaced (within 1 %).
    pub fn from_kinematics(
        k: &crate::estimator::TrialKinematics,
        model: Model,
    ) -> Result<StanceTrial, PredictError> {
        let full = k.contact_full.as_ref().ok_or_else(|| {
            PredictError::Trial(
                "the kinematics result holds no full contact model; estimate the trial again"
                    .into(),
            )
        })?;
        let names: Vec<&str> = model
            .coordinates()
            .iter()
            .map(|c| c.name.as_str())
            .collect();
        if names.len() != k.coordinate_names.len()
            || names.iter().zip(&k.coordinate_names).any(|(a, b)| a != b)
        {
            return Err(PredictError::Model(
                "the kinematics' coordinates differ from the model's".into(),
            ));
        }
        let nf = k.frames.len();
        if nf < 5 {
            return Err(PredictError::Trial(format!(
                "{nf} estimated frames: need >= 5"
            )));
        }
        let t0 = k.frames[0].time_s;
        let t1 = k.frames[nf - 1].time_s;
        let dt = (t1 - t0) / (nf - 1) as f64;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(PredictError::Trial(
                "frame times missing or not increasing".into(),
            ));
        }
        for (i, w) in k.frames.windows(2).enumerate() {
            let step = w[1].time_s - w[0].time_s;
            if !((step - dt).abs() <= 0.01 * dt) {
                return Err(PredictError::Trial(format!(
                    "frame {} is {step} s after frame {i}; the simulation needs evenly spaced frames ({dt} s)",
                    i + 1
                )));
            }
        }
        let mut contact = full.model.clone();
        contact.damping_s_per_m = PREDICTION_CONTACT_DAMPING_S_PER_M;
        contact
            .validate()
            .map_err(|e| PredictError::Contact(e.to_string()))?;
        let plate = ContactPlate::new(&full.grid, full.plate_pose)
            .map_err(|e| PredictError::Contact(e.to_string()))?;
        if !full.ground_height_m.is_finite() {
            return Err(PredictError::Trial("ground height not finite".into()));
        }
        Ok(StanceTrial {
            model,
            dt_s: dt,
            q: k.frames.iter().map(|f| f.q.clone()).collect(),
            contact,
            plate,
            ground_height_m: full.ground_height_m,
        })
    }
}
