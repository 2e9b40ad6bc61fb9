//! OpenSim 4.6 as a timing and accuracy referee for one stance simulation
//! (issue 6): writes a case directory from which
//! `tests/python/opensim_stance.py CASE_DIR` builds and runs the same
//! stance in OpenSim.
//!
//! # What the case holds ([`case`])
//! - `model.osim`: [`crate::model::export_osim`] of the trial's model.
//! - `forces.json`: the 36 ligaments as `Blankevoort1991Ligament` (slack
//!   length = podokin's rest length, linear stiffness = podokin's strain
//!   stiffness k = k_L L0 in N per unit strain, transition strain 2 e_l,
//!   damping 0) and the insole (if any) as a `BushingForce` between frames
//!   on the calcaneus and forefoot aligned at the first frame (body-fixed
//!   X-Y-Z orientations, rotational stiffness `[k_T, 0, k_B]` N m/rad), in the
//!   format `tests/python/opensim_dynamics.py` reads ([`forces_spec`]).
//! - `stance.json`: the reference (time grid, q_ref, qd_ref of all 14
//!   coordinates at the frames and on a dense grid of
//!   [`SUBSAMPLES_PER_FRAME`] points per frame interval, and the foot
//!   coordinates' reference torques tau_ref(t) on that grid), the
//!   controllers' gains, the coordinate limits, the ground and the fitted
//!   smooth-sphere contact. Fields: `coordinates` (podokin order), `shank`,
//!   `foot`, `dt_s`, `end_time_s`; `frames` {`t`, `q_ref`, `qd_ref`,
//!   `tau_ref_foot` (the reference's per-frame torques, from the smoothed
//!   qddot: informative, the script drives with the dense ones),
//!   `contact_generalized_force_foot` and `limit_generalized_force_foot`
//!   (podokin's contact and limit generalised forces at the frames'
//!   reference states, N m, for the script's `check` mode)}; `dense` {`t`,
//!   `q_ref`, `qd_ref`, `qdd_ref`, `tau_ref_foot`}; `controllers` {`kp`,
//!   `kv`}; `limits` ([`LimitSpec`]); `contact` ([`SphereContact`]);
//!   `integrator` {`method` (a `Manager::IntegratorMethod`), `accuracy`}.
//!
//! # Reference between frames
//! `Prediction::simulate` evaluates the cubic Hermite reference through the
//! frames' q and qdot at every integrator stage, and tau_ref(t) as the
//! inverse dynamics of that curve minus the ligament and contact forces met
//! on it. OpenSim has no such function: the case samples the same
//! quantities at [`SUBSAMPLES_PER_FRAME`] points per frame interval
//! (frame times included, from the piece that starts there), the script
//! prescribes the shank with interpolating cubic splines (`SimmSpline`)
//! of the dense q and drives the foot coordinates with piecewise-linear
//! functions of the dense torques. Mismatch: podokin's Hermite qddot (hence
//! tau_ref) jumps at frame times; the piecewise-linear torque smooths each
//! jump over one sub-interval (1/8 of a frame).
//!
//! # Controllers
//! podokin: `tau_c = k_p (q_ref - q) + k_v (qd_ref - qd)` per foot
//! coordinate. OpenSim: a `CoordinateActuator` (optimal force 1) under a
//! `PrescribedController` with control `tau_ref(t) + k_p q_ref(t) + k_v qd_ref(t)`,
//! plus an `ExpressionBasedCoordinateForce` `-k_p*q - k_v*qdot`: together
//! exactly the same generalised force.
//!
//! # Coordinate limits ([`LimitSpec`])
//! podokin's [`CoordinateLimits`]: outside `[lo, hi]` a spring `k e` at full
//! stiffness from the bound and a damping `-d r(e) qdot` with the linear
//! ramp `r = min(1, |e| / 0.01 rad)`. OpenSim's `CoordinateLimitForce`
//! (CoordinateLimitForce.cpp, 4.x): stiffness `K S(|e| / tr)` and damping
//! `-d S(|e| / tr) qdot` with the quintic step `S` (Simbody `Function::Step`)
//! over a transition `tr`; its parameters are in degrees (limits, N m/deg,
//! N m s/deg, transition deg). Mapping: same bounds, `K = k pi/180`,
//! `d' = d pi/180`, `tr = 0.01 rad` ([`LIMIT_TRANSITION_RAD`]) so the
//! damping ramps over the same width. Mismatch left: inside the first
//! 0.01 rad beyond a bound OpenSim's spring is softer (S < 1) and its
//! damping ramp quintic instead of linear; beyond 0.01 rad both are equal.
//!
//! # Contact ([`fit_spheres`])
//! podokin's contact is an elastic foundation (p = k d (1 + c d') per
//! plate cell) of four ellipsoids; OpenSim's nearest force is the
//! `SmoothSphereHalfSpaceForce` (Simbody SmoothSphereHalfSpaceForceImpl.cpp):
//! per sphere of radius r and plain-strain modulus E, indentation delta and
//! indentation rate v (of the contact point, into the half-space),
//! `F_H = (4/3) k sqrt(r k) (delta^2 + c_f)^(3/4) (1/2 + tanh(b_d delta)/2)`,
//! `k = E^(2/3) / 2`, `F = F_H (1 + 3/2 c v) (1/2 + tanh(b_v (v + 2/(3 c)))/2)`,
//! friction `F (min(v_s/v_t, 1) (mu_d + 2 (mu_s - mu_d)/(1 + (v_s/v_t)^2)) + mu_v v_s)`
//! along the slip, `v_s = sqrt(|v_t|^2 + c_f)`.
//! The fit:
//! 1. **Stations**: per ellipsoid, its longest semi-axis among those within
//!    45 deg of horizontal at the fit pose (the frame nearest 50 % stance,
//!    foot flat, as the contact placement of docs/method.md 4.5); [`SPHERES_PER_ELLIPSOID`]
//!    stations evenly on it over `s = -f a .. +f a` ([`STATION_FRACTION`] f) (one at
//!    the centre when the ellipsoid is nearly round, longest / shortest
//!    semi-axis < [`ROUND_RATIO`]).
//! 2. **Spheres**: the vertical line (lab up at the fit pose, in the body
//!    frame) through each station meets the ellipsoid's lower surface at S;
//!    the sphere's radius is the ellipsoid's Gaussian radius of curvature
//!    `1/sqrt(K)` at S (`K = 1 / (a b c |D^-2 x'|^2)^2`, x' = S in the
//!    ellipsoid's axes, D = diag(a, b, c)), its centre `S + r up`, so its
//!    lowest point at the fit pose is S, the ellipsoid's surface point.
//! 3. **Stiffness**: one E per sphere, per ellipsoid the non-negative
//!    linear least-squares fit of its spheres' vertical force (the OpenSim
//!    formula above, with the Hunt-Crossley factor at the reference
//!    velocities; F is linear in E) to podokin's vertical force of that
//!    ellipsoid (its cells' `p A`, same damping) and to that force's two
//!    horizontal moments about the ellipsoid centre's vertical line
//!    (divided by the longest semi-axis, so all rows are in N), over every
//!    reference frame: the spheres carry the same load at the same centre
//!    of pressure as far as they can. A sphere that the non-negativity
//!    drops gets E = 0 (no force); one that never touches in the
//!    reference gets the mean of the positive fitted E (it only acts if the
//!    simulation leaves the reference). The
//!    sum over ellipsoids is compared with the reference's
//!    `contact_force_n` in [`SphereFitReport`].
//! 4. **Dissipation**: `c_OpenSim = 2/3 c_podokin` (OpenSim's factor is
//!    `1 + 3/2 c v`, podokin's `1 + c d'`): the same factor for a given
//!    indentation rate. podokin clamps d' to +-1 m/s; OpenSim cuts the force
//!    off smoothly where `1 + 3/2 c v < 0` (width 1/b_v = 0.02 m/s).
//! 5. **Friction**: `mu_s = mu_d = ` [`super::FRICTION_COEFFICIENT`], no
//!    viscous friction, transition velocity = podokin's
//!    [`super::FRICTION_TRANSITION_M_PER_S`]: the same slope `mu N / v_0` at
//!    small slip and the same limit `mu N`; between, OpenSim's ramp is
//!    linear to `mu N` at `v_0`, podokin's `v / sqrt(v^2 + v_0^2)` (0.71 mu N
//!    at v_0).
//! 6. **Smoothing**: `hertz_smoothing` b_d = [`HERTZ_SMOOTHING_PER_M`] and
//!    `constant_contact_force` c_f = [`CONSTANT_CONTACT_FORCE`] (OpenSim's
//!    defaults 300 1/m and 1e-5, made for gradient-based optimisation, put
//!    (c_f)^(3/4) ~ 1.8e-4 m^1.5 of force at zero indentation, the force of a
//!    3 mm indentation, and a 3 mm wide tanh); ours keep the smooth force
//!    within 1 % of Hertz above 0.5 mm. `hunt_crossley_smoothing` b_v = 50
//!    s/m (OpenSim's default).
//!
//! Mismatches the spheres cannot remove: Hertz force grows like
//! delta^1.5 per sphere, the foundation's like d^2 per ellipsoid (a
//! paraboloid cap of volume pi sqrt(R1 R2) d^2), so the fit is exact only on
//! average over stance; the spheres sit where the ellipsoid's lowest points
//! are at 50 % stance, so elsewhere (ellipsoid rotated, as at heel strike
//! and toe off) their contact points differ from the ellipsoid's rolling
//! contact; the half-space is
//! unbounded, the foundation acts on the plate's cells only.
//!
//! Units: SI throughout (m, s, N, Pa, rad), except the CoordinateLimitForce
//! parameters, which OpenSim takes in degrees (named `*_deg`).

use super::{
    ControllerMode, Insole, PredictError, Prediction, FRICTION_COEFFICIENT,
    FRICTION_TRANSITION_M_PER_S, SHANK_COORDINATES,
};
use crate::contact::{evaluate, ContactWorkspace, Region};
use crate::dynamics::{
    Bushing, BushingParameters, Controllers, CoordinateLimits, DynamicsWorkspace, Ligaments,
};
use crate::model::{export_osim, BodyId, Model};
use nalgebra::{Isometry3, Matrix3, Point3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Dense samples of the reference per frame interval (see module docs).
pub const SUBSAMPLES_PER_FRAME: usize = 8;
/// Spheres per elongated ellipsoid (module docs, fit step 1). Ours, from
/// the synthetic stance (benches/dynamics.rs, the script's `check` mode):
/// RMS over stance of the spheres' minus podokin's contact generalised
/// force, as a share of podokin's peak, per foot coordinate: 3 spheres at
/// +-0.5 a: 4.7-9.5 %; 5 at +-0.7 a: 3.8-9.8 %; 7 at +-0.8 a: 4.0-9.2 %.
pub const SPHERES_PER_ELLIPSOID: usize = 5;
/// Stations spread evenly over `+-STATION_FRACTION` times the long
/// semi-axis (ours, see [`SPHERES_PER_ELLIPSOID`]).
pub const STATION_FRACTION: f64 = 0.7;
/// Longest / shortest semi-axis below which an ellipsoid gets one sphere.
pub const ROUND_RATIO: f64 = 1.2;
/// SmoothSphereHalfSpaceForce `hertz_smoothing` b_d, 1/m (module docs, step 6; ours).
pub const HERTZ_SMOOTHING_PER_M: f64 = 5000.0;
/// SmoothSphereHalfSpaceForce `constant_contact_force` c_f (m^2 in the Hertz
/// term, (m/s)^2 in the slip speed; module docs, step 6; ours).
pub const CONSTANT_CONTACT_FORCE: f64 = 1e-10;
/// SmoothSphereHalfSpaceForce `hunt_crossley_smoothing` b_v, s/m (OpenSim's default).
pub const HUNT_CROSSLEY_SMOOTHING_S_PER_M: f64 = 50.0;
/// CoordinateLimitForce transition, rad: podokin's damping ramp width
/// (src/dynamics/forces.rs, `CoordinateLimits`).
pub const LIMIT_TRANSITION_RAD: f64 = 0.01;
/// Integrator accuracy asked of OpenSim: podokin's ROS2 relative tolerance
/// (`RosenbrockSettings::default().rtol`, 1e-4).
pub const OPENSIM_ACCURACY: f64 = 1e-4;

/// One contact sphere on a body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SphereSpec {
    /// Component name.
    pub name: String,
    /// Body name (the model's).
    pub body: String,
    /// Index of the podokin ellipsoid it stands for.
    pub ellipsoid: usize,
    /// Centre in the body frame, m.
    pub location_m: [f64; 3],
    /// Radius, m.
    pub radius_m: f64,
    /// Plain-strain modulus E, Pa (`stiffness`).
    pub stiffness_pa: f64,
}

/// The smooth-sphere contact of a case (module docs, Contact).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SphereContact {
    /// Ground (half-space) height along lab y, m: plate surface + ground height.
    pub ground_level_m: f64,
    /// The spheres.
    pub spheres: Vec<SphereSpec>,
    /// `dissipation`, s/m (2/3 of podokin's Hunt-Crossley damping).
    pub dissipation_s_per_m: f64,
    /// `static_friction`.
    pub static_friction: f64,
    /// `dynamic_friction`.
    pub dynamic_friction: f64,
    /// `viscous_friction`, s/m.
    pub viscous_friction: f64,
    /// `transition_velocity`, m/s.
    pub transition_velocity_m_per_s: f64,
    /// `constant_contact_force`.
    pub constant_contact_force: f64,
    /// `hertz_smoothing`, 1/m.
    pub hertz_smoothing: f64,
    /// `hunt_crossley_smoothing`, s/m.
    pub hunt_crossley_smoothing: f64,
}

/// Figures of the sphere fit over the reference frames.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SphereFitReport {
    /// Frame used for each ellipsoid's sphere placement (nearest 50 % stance).
    pub fit_frames: Vec<usize>,
    /// podokin's vertical contact force per frame (the reference's `contact_force_n`), N.
    pub podokin_force_n: Vec<f64>,
    /// The spheres' vertical force per frame at the same states, N.
    pub sphere_force_n: Vec<f64>,
    /// podokin's vertical force per ellipsoid (trial order) and frame, N.
    pub podokin_ellipsoid_force_n: Vec<Vec<f64>>,
    /// RMS over frames of the difference, N.
    pub rms_n: f64,
    /// Largest absolute difference, N.
    pub max_abs_n: f64,
    /// Per ellipsoid: region, spheres, E per sphere (Pa), RMS of its own force difference (N).
    pub ellipsoids: Vec<EllipsoidFit>,
}

/// One ellipsoid's part of the fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EllipsoidFit {
    /// The sole region.
    pub region: Region,
    /// Spheres placed.
    pub spheres: usize,
    /// Fitted E per sphere, Pa.
    pub stiffness_pa: Vec<f64>,
    /// Spheres whose E fell back to the mean of the fitted ones (never
    /// touching in the reference).
    pub fallback_spheres: usize,
    /// Spheres the non-negativity set to E = 0 (no force).
    pub zero_spheres: usize,
    /// RMS over frames of (spheres - podokin) for this ellipsoid, N.
    pub rms_n: f64,
    /// Peak of podokin's force of this ellipsoid, N.
    pub peak_n: f64,
}

/// OpenSim's smooth normal force of one sphere (module docs, Contact;
/// Simbody SmoothSphereHalfSpaceForceImpl::calcForce), N: modulus `e_pa`,
/// radius `r_m`, indentation `delta_m` (> 0 in contact), indentation rate
/// `v_m_per_s` (> 0 sinking), dissipation `c_s_per_m`.
pub fn smooth_sphere_normal_force(
    e_pa: f64,
    r_m: f64,
    delta_m: f64,
    v_m_per_s: f64,
    c_s_per_m: f64,
) -> f64 {
    let k = 0.5 * e_pa.powf(2.0 / 3.0);
    let fh_pos = (4.0 / 3.0)
        * k
        * (r_m * k).sqrt()
        * (delta_m * delta_m + CONSTANT_CONTACT_FORCE)
            .sqrt()
            .powf(1.5);
    let fh = fh_pos * (0.5 + 0.5 * (HERTZ_SMOOTHING_PER_M * delta_m).tanh());
    if c_s_per_m > 0.0 {
        fh * (1.0 + 1.5 * c_s_per_m * v_m_per_s)
            * (0.5
                + 0.5
                    * (HUNT_CROSSLEY_SMOOTHING_S_PER_M * (v_m_per_s + 2.0 / (3.0 * c_s_per_m)))
                        .tanh())
    } else {
        fh
    }
}

impl SphereContact {
    /// Vertical force of sphere `i` (N) at `ws`'s state, with `e_pa` in place of its stiffness.
    fn sphere_vertical(
        &self,
        model: &Model,
        ws: &DynamicsWorkspace,
        i: usize,
        e_pa: f64,
    ) -> Option<f64> {
        let s = &self.spheres[i];
        let b = body_id(model, &s.body)?;
        let x = ws.body_to_world(b)?;
        let c = x.transform_point(&Point3::from(Vector3::from(s.location_m)));
        let delta = s.radius_m - (c.y - self.ground_level_m);
        // Contact point as Simbody places it: centre + (r - delta/2) down.
        let p = Point3::new(c.x, c.y - (s.radius_m - 0.5 * delta), c.z);
        let v = ws.point_velocity(b, &p)?;
        Some(smooth_sphere_normal_force(
            e_pa,
            s.radius_m,
            delta,
            -v.y,
            self.dissipation_s_per_m,
        ))
    }

    /// Total vertical force of the spheres at `ws`'s state, N.
    pub fn vertical_force(&self, model: &Model, ws: &DynamicsWorkspace) -> Option<f64> {
        let mut f = 0.0;
        for i in 0..self.spheres.len() {
            f += self.sphere_vertical(model, ws, i, self.spheres[i].stiffness_pa)?;
        }
        Some(f)
    }
}

fn body_id(model: &Model, name: &str) -> Option<BodyId> {
    model
        .bodies()
        .iter()
        .position(|b| b.name == name)
        .map(BodyId)
}

/// Body-fixed X-Y-Z angles `(a, b, c)`, `R = Rx(a) Ry(b) Rz(c)` (OpenSim's
/// frame `orientation`).
fn xyz(r: &UnitQuaternion<f64>) -> [f64; 3] {
    let m = r.to_rotation_matrix();
    let m = m.matrix();
    let b = m[(0, 2)].clamp(-1.0, 1.0).asin();
    [
        (-m[(1, 2)]).atan2(m[(2, 2)]),
        b,
        (-m[(0, 1)]).atan2(m[(0, 0)]),
    ]
}

/// `forces.json` of `tests/python/opensim_dynamics.py`: coordinates (podokin
/// order), ligaments (Blankevoort1991Ligament: slack length, linear
/// stiffness, transition strain `2 toe_strain`) and the optional bushing
/// (its frames and rotational stiffness `[k_T, 0, k_B]`, N m/rad).
pub fn forces_spec(
    model: &Model,
    ligaments: &Ligaments,
    toe_strain: f64,
    bushing: Option<(&Bushing, &BushingParameters)>,
) -> Result<serde_json::Value, PredictError> {
    let name = |b: BodyId| {
        model
            .bodies()
            .get(b.0)
            .map(|b| b.name.clone())
            .unwrap_or_default()
    };
    let mut ligs = Vec::with_capacity(model.ligaments().len());
    for (i, l) in model.ligaments().iter().enumerate() {
        let points: Vec<serde_json::Value> = l
            .path
            .iter()
            .map(|p| {
                let v = p.position_in_body;
                serde_json::json!([name(p.body), v.x, v.y, v.z])
            })
            .collect();
        let (Some(l0), Some(k)) = (ligaments.rest_length(i), ligaments.strain_stiffness(i)) else {
            return Err(PredictError::Model(format!("ligament {i} missing")));
        };
        ligs.push(serde_json::json!({
            "name": format!("lig{i}"),
            "points": points,
            "slack_length": l0,
            "linear_stiffness": k,
            "transition_strain": 2.0 * toe_strain,
        }));
    }
    let mut spec = serde_json::json!({
        "coordinates": model.coordinates().iter().map(|c| c.name.clone()).collect::<Vec<_>>(),
        "ligaments": ligs,
    });
    if let Some((b, p)) = bushing {
        let fb = model
            .foot_bodies()
            .ok_or_else(|| PredictError::Model("no foot bodies".into()))?;
        spec["bushing"] = serde_json::json!({
            "frame1": {"body": name(fb.calcaneus), "orientation": xyz(&b.frame1_in_calcaneus())},
            "frame2": {"body": name(fb.forefoot), "orientation": xyz(&b.frame2_in_forefoot())},
            "rotational_stiffness": [p.torsion_n_m_per_rad, 0.0, p.bending_n_m_per_rad],
        });
    }
    Ok(spec)
}

/// Frames-of-reference ellipsoid geometry: Gaussian radius of curvature at
/// the surface point `x` (ellipsoid axes, relative to the centre), m.
fn gaussian_radius(semi: &Vector3<f64>, x: &Vector3<f64>) -> f64 {
    let g = Vector3::new(
        x.x / (semi.x * semi.x),
        x.y / (semi.y * semi.y),
        x.z / (semi.z * semi.z),
    );
    semi.x * semi.y * semi.z * g.norm_squared()
}

/// podokin's contact loads over the reference, per ellipsoid and frame.
struct EllipsoidLoads {
    /// Vertical force, N.
    force_n: Vec<Vec<f64>>,
    /// Moment of its vertical cell forces about the ellipsoid centre's
    /// vertical line, (x, z) components, N m.
    moment_n_m: Vec<Vec<[f64; 2]>>,
    /// Ellipsoid centres in the lab, per frame then ellipsoid, m.
    centres: Vec<Vec<Vector3<f64>>>,
}

fn mismatch() -> PredictError {
    PredictError::Dynamics(crate::dynamics::DynamicsError::ModelMismatch)
}

/// The body poses and twists (lab, about the lab origin) at the workspace's state.
fn poses_and_twists(model: &Model, ws: &DynamicsWorkspace, poses: &mut [Isometry3<f64>], twists: &mut [[f64; 6]]) -> Result<(), PredictError> {
    for b in 0..model.bodies().len() {
        let id = BodyId(b);
        let (Some(x), Some(v)) = (ws.body_to_world(id), ws.body_velocity(id)) else { return Err(mismatch()) };
        poses[b] = *x;
        let w = Vector3::new(v[0], v[1], v[2]);
        let vo = Vector3::new(v[3], v[4], v[5]) + w.cross(&x.translation.vector);
        twists[b] = [w.x, w.y, w.z, vo.x, vo.y, vo.z];
    }
    Ok(())
}

/// podokin's per-ellipsoid vertical force and its moments, per frame of the reference.
fn ellipsoid_loads(pred: &Prediction<'_>, ws: &mut DynamicsWorkspace) -> Result<EllipsoidLoads, PredictError> {
    let trial = pred.trial;
    let model = &trial.model;
    let r = &pred.reference.reference;
    let (nf, ne, nb) = (r.q.len(), trial.contact.ellipsoids.len(), model.bodies().len());
    let mut cws = ContactWorkspace::new(&trial.contact, &trial.plate, nb);
    let mut poses = vec![Isometry3::identity(); nb];
    let mut twists = vec![[0.0; 6]; nb];
    let area = trial.plate.cell_area_m2();
    let mut loads = EllipsoidLoads { force_n: vec![vec![0.0; nf]; ne], moment_n_m: vec![vec![[0.0; 2]; nf]; ne], centres: vec![vec![Vector3::zeros(); ne]; nf] };
    for i in 0..nf {
        ws.update(model, &r.q[i], &r.qdot[i])?;
        poses_and_twists(model, ws, &mut poses, &mut twists)?;
        evaluate(&trial.contact, &trial.plate, &poses, trial.ground_height_m, Some(&twists), &mut cws)
            .map_err(|e| PredictError::Contact(e.to_string()))?;
        for (ei, e) in trial.contact.ellipsoids.iter().enumerate() {
            loads.centres[i][ei] = poses[e.body.0].transform_point(&Point3::from(e.centre_in_body_m)).coords;
        }
        for smp in cws.samples().iter().filter(|s| s.pressure_pa > 0.0) {
            let f = smp.pressure_pa * area;
            loads.force_n[smp.ellipsoid][i] += f;
            if let Some(cell) = trial.plate.cell_lab_m(smp.cell) {
                let c = loads.centres[i][smp.ellipsoid];
                loads.moment_n_m[smp.ellipsoid][i][0] += f * (cell.x - c.x);
                loads.moment_n_m[smp.ellipsoid][i][1] += f * (cell.z - c.z);
            }
        }
    }
    Ok(loads)
}

/// Positions along the ellipsoid's long axis for its spheres, relative to
/// the centre: one for a round ellipsoid, else SPHERES_PER_ELLIPSOID over
/// STATION_FRACTION of the long semi-axis.
fn stations(semi: &Vector3<f64>, long: usize) -> Vec<f64> {
    let n = SPHERES_PER_ELLIPSOID.max(1);
    if semi.max() / semi.min() < ROUND_RATIO || n == 1 {
        return vec![0.0];
    }
    (0..n).map(|j| STATION_FRACTION * semi[long] * (2.0 * j as f64 / (n - 1) as f64 - 1.0)).collect()
}

/// One ellipsoid's spheres (stiffness still 0): below each station on the
/// long near-horizontal axis, tangent to the ellipsoid's lowest point there
/// with its Gaussian radius of curvature; `up` is the lab's up in the body.
fn ellipsoid_spheres(ei: usize, e: &crate::contact::ContactEllipsoid, up: &Vector3<f64>, body_name: &str) -> Result<Vec<SphereSpec>, PredictError> {
    let rm: Matrix3<f64> = *e.axes_in_body.matrix();
    let semi = e.semi_axes_m;
    // Longest near-horizontal semi-axis (|cos| to up < cos 45 deg).
    let long = (0..3)
        .filter(|&i| rm.column(i).dot(up).abs() < std::f64::consts::FRAC_1_SQRT_2)
        .fold(None::<usize>, |l, i| if l.is_none_or(|l| semi[i] > semi[l]) { Some(i) } else { l })
        .unwrap_or_else(|| semi.imax());
    let a = rm * Matrix3::from_diagonal(&semi.map(|s| 1.0 / (s * s))) * rm.transpose();
    let mut spheres = Vec::new();
    for (j, s) in stations(&semi, long).iter().enumerate() {
        // Station on the long axis, relative to the ellipsoid centre (body frame).
        let d: Vector3<f64> = rm.column(long) * *s;
        let a2 = up.dot(&(a * up));
        let bq = 2.0 * up.dot(&(a * d));
        let c0 = d.dot(&(a * d)) - 1.0;
        let disc = bq * bq - 4.0 * a2 * c0;
        if disc.is_nan() || disc <= 0.0 {
            return Err(PredictError::Contact(format!("ellipsoid {ei}: station {j} outside the ellipsoid")));
        }
        let y_low = (-bq - disc.sqrt()) / (2.0 * a2);
        let surf = d + up * y_low;
        let radius = gaussian_radius(&semi, &(rm.transpose() * surf));
        let centre = e.centre_in_body_m + surf + up * radius;
        spheres.push(SphereSpec {
            name: format!("sphere_{}_{j}", region_name(e.region)),
            body: body_name.to_string(),
            ellipsoid: ei,
            location_m: [centre.x, centre.y, centre.z],
            radius_m: radius,
            stiffness_pa: 0.0,
        });
    }
    Ok(spheres)
}

/// Every ellipsoid's spheres at the placement frame, and each ellipsoid's
/// range of them.
fn place_spheres(pred: &Prediction<'_>, ws: &mut DynamicsWorkspace, fit_frames: &[usize]) -> Result<(Vec<SphereSpec>, Vec<(Region, std::ops::Range<usize>)>), PredictError> {
    let trial = pred.trial;
    let model = &trial.model;
    let r = &pred.reference.reference;
    let mut spheres = Vec::new();
    let mut per_ellipsoid = Vec::new();
    for (ei, e) in trial.contact.ellipsoids.iter().enumerate() {
        ws.update(model, &r.q[fit_frames[ei]], &r.qdot[fit_frames[ei]])?;
        let b = BodyId(e.body.0);
        let x = ws.body_to_world(b).ok_or_else(mismatch)?;
        let up = x.rotation.inverse() * Vector3::y();
        let first = spheres.len();
        spheres.extend(ellipsoid_spheres(ei, e, &up, &model.bodies()[b.0].name)?);
        per_ellipsoid.push((e.region, first..spheres.len()));
    }
    Ok((spheres, per_ellipsoid))
}

/// Per sphere and frame: its vertical force per unit E, and its lever arm
/// (x, z) from its ellipsoid centre's vertical line, m.
type SphereUnits = (Vec<Vec<f64>>, Vec<Vec<[f64; 2]>>);

fn sphere_units(pred: &Prediction<'_>, contact: &SphereContact, ws: &mut DynamicsWorkspace, centres: &[Vec<Vector3<f64>>]) -> Result<SphereUnits, PredictError> {
    let model = &pred.trial.model;
    let r = &pred.reference.reference;
    let (nf, ns) = (r.q.len(), contact.spheres.len());
    let mut unit = vec![vec![0.0; nf]; ns];
    let mut arm = vec![vec![[0.0; 2]; nf]; ns];
    for i in 0..nf {
        ws.update(model, &r.q[i], &r.qdot[i])?;
        for si in 0..ns {
            unit[si][i] = contact.sphere_vertical(model, ws, si, 1.0).ok_or_else(|| PredictError::Model("sphere body".into()))?;
            let sp = &contact.spheres[si];
            let b = body_id(model, &sp.body).ok_or_else(|| PredictError::Model("sphere body".into()))?;
            let x = ws.body_to_world(b).ok_or_else(mismatch)?;
            let p = x.transform_point(&Point3::from(Vector3::from(sp.location_m)));
            let c = centres[i][sp.ellipsoid];
            arm[si][i] = [p.x - c.x, p.z - c.z];
        }
    }
    Ok((unit, arm))
}

/// One ellipsoid's sphere stiffnesses: non-negative least squares on the
/// rows F(t), M_x(t)/L, M_z(t)/L (L its longest semi-axis, so every row is
/// in N), active set: solve on the active columns, drop the most negative,
/// repeat. Writes `es[si]` for the spheres it decides.
fn fit_ellipsoid_stiffness(columns: std::ops::Range<usize>, units: &SphereUnits, loads: &EllipsoidLoads, ei: usize, l: f64, es: &mut [Option<f64>]) {
    let (unit, arm) = units;
    let nf = loads.force_n[ei].len();
    let row = |si: usize, i: usize| -> [f64; 3] {
        let g = unit[si][i];
        [g, g * arm[si][i][0] / l, g * arm[si][i][1] / l]
    };
    let rhs = |i: usize| -> [f64; 3] { [loads.force_n[ei][i], loads.moment_n_m[ei][i][0] / l, loads.moment_n_m[ei][i][1] / l] };
    let mut active: Vec<usize> = columns.filter(|&si| unit[si].iter().any(|g| *g > 0.0)).collect();
    while !active.is_empty() {
        let na = active.len();
        let mut ata = nalgebra::DMatrix::<f64>::zeros(na, na);
        let mut atb = nalgebra::DVector::<f64>::zeros(na);
        for i in 0..nf {
            let b = rhs(i);
            let rows: Vec<[f64; 3]> = active.iter().map(|&si| row(si, i)).collect();
            for a in 0..na {
                for c in 0..na {
                    ata[(a, c)] += (0..3).map(|k| rows[a][k] * rows[c][k]).sum::<f64>();
                }
                atb[a] += (0..3).map(|k| rows[a][k] * b[k]).sum::<f64>();
            }
        }
        let Some(x) = ata.lu().solve(&atb) else {
            active.pop();
            continue;
        };
        let (worst, min) = x.iter().enumerate().fold((0, f64::INFINITY), |acc, (k, v)| if *v < acc.1 { (k, *v) } else { acc });
        if min > 0.0 {
            for (k, &si) in active.iter().enumerate() {
                es[si] = Some(x[k]);
            }
            return;
        }
        // The best non-negative fit gives this sphere no force.
        es[active[worst]] = Some(0.0);
        active.remove(worst);
    }
}

/// Places the spheres and fits their stiffness (module docs, Contact).
pub fn fit_spheres(pred: &Prediction<'_>) -> Result<(SphereContact, SphereFitReport), PredictError> {
    let trial = pred.trial;
    let nf = pred.reference.reference.q.len();
    let ne = trial.contact.ellipsoids.len();
    let mut ws = DynamicsWorkspace::new(&trial.model);
    let loads = ellipsoid_loads(pred, &mut ws)?;
    // Placement frame: 50 % stance, foot flat (the contact placement's frame,
    // docs/method.md 4.5). Placing each ellipsoid's spheres at its own peak-load
    // frame was tried: the toes' fit got worse (75 N RMS against 25 N).
    let fit_frames: Vec<usize> = vec![nf / 2; ne];
    let (spheres, per_ellipsoid) = place_spheres(pred, &mut ws, &fit_frames)?;
    let mut contact = SphereContact {
        ground_level_m: trial.plate.surface_height_m() + trial.ground_height_m,
        spheres,
        dissipation_s_per_m: 2.0 / 3.0 * trial.contact.damping_s_per_m,
        static_friction: FRICTION_COEFFICIENT,
        dynamic_friction: FRICTION_COEFFICIENT,
        viscous_friction: 0.0,
        transition_velocity_m_per_s: FRICTION_TRANSITION_M_PER_S,
        constant_contact_force: CONSTANT_CONTACT_FORCE,
        hertz_smoothing: HERTZ_SMOOTHING_PER_M,
        hunt_crossley_smoothing: HUNT_CROSSLEY_SMOOTHING_S_PER_M,
    };
    let units = sphere_units(pred, &contact, &mut ws, &loads.centres)?;
    let mut es: Vec<Option<f64>> = vec![None; contact.spheres.len()];
    for (ei, (_, range)) in per_ellipsoid.iter().enumerate() {
        fit_ellipsoid_stiffness(range.clone(), &units, &loads, ei, trial.contact.ellipsoids[ei].semi_axes_m.max(), &mut es);
    }
    let known: Vec<f64> = es.iter().flatten().copied().filter(|e| *e > 0.0).collect();
    if known.is_empty() {
        return Err(PredictError::Contact("no sphere touches the ground over the reference".into()));
    }
    let mean_e = known.iter().sum::<f64>() / known.len() as f64;
    let (fits, sphere_force) = set_stiffnesses(&mut contact, &per_ellipsoid, &es, mean_e, &units.0, &loads.force_n);
    let podokin_force_n = pred.reference.contact_force_n.clone();
    let diffs: Vec<f64> = sphere_force.iter().zip(&podokin_force_n).map(|(a, b)| a - b).collect();
    let report = SphereFitReport {
        fit_frames,
        rms_n: (diffs.iter().map(|d| d * d).sum::<f64>() / nf as f64).sqrt(),
        max_abs_n: diffs.iter().map(|d| d.abs()).fold(0.0, f64::max),
        podokin_force_n,
        sphere_force_n: sphere_force,
        podokin_ellipsoid_force_n: loads.force_n,
        ellipsoids: fits,
    };
    Ok((contact, report))
}

/// Writes the fitted stiffnesses into the spheres (the mean where the fit
/// decided none), and reports each ellipsoid's fit and the spheres' total
/// vertical force per frame.
fn set_stiffnesses(
    contact: &mut SphereContact,
    per_ellipsoid: &[(Region, std::ops::Range<usize>)],
    es: &[Option<f64>],
    mean_e: f64,
    unit: &[Vec<f64>],
    podokin_force: &[Vec<f64>],
) -> (Vec<EllipsoidFit>, Vec<f64>) {
    let nf = podokin_force.first().map_or(0, Vec::len);
    let mut fits = Vec::with_capacity(per_ellipsoid.len());
    let mut sphere_force = vec![0.0; nf];
    for (ei, (region, range)) in per_ellipsoid.iter().enumerate() {
        let (mut fallback, mut zero) = (0, 0);
        let mut stiff = Vec::with_capacity(range.len());
        for si in range.clone() {
            let e = es[si].unwrap_or_else(|| {
                fallback += 1;
                mean_e
            });
            zero += usize::from(e == 0.0);
            contact.spheres[si].stiffness_pa = e;
            stiff.push(e);
        }
        let mut sq = 0.0;
        for i in 0..nf {
            let f: f64 = range.clone().map(|si| contact.spheres[si].stiffness_pa * unit[si][i]).sum();
            sphere_force[i] += f;
            sq += (f - podokin_force[ei][i]).powi(2);
        }
        fits.push(EllipsoidFit {
            region: *region,
            spheres: range.len(),
            stiffness_pa: stiff,
            fallback_spheres: fallback,
            zero_spheres: zero,
            rms_n: (sq / nf as f64).sqrt(),
            peak_n: podokin_force[ei].iter().cloned().fold(0.0, f64::max),
        });
    }
    (fits, sphere_force)
}

fn region_name(r: Region) -> &'static str {
    match r {
        Region::Calcaneus => "calcaneus",
        Region::Midfoot => "midfoot",
        Region::Forefoot => "forefoot",
        Region::Toes => "toes",
    }
}

/// One coordinate's CoordinateLimitForce (module docs, Coordinate limits).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LimitSpec {
    /// Coordinate name.
    pub coordinate: String,
    /// `lower_limit`, deg.
    pub lower_limit_deg: f64,
    /// `upper_limit`, deg.
    pub upper_limit_deg: f64,
    /// `lower_stiffness` = `upper_stiffness`, N m/deg.
    pub stiffness_n_m_per_deg: f64,
    /// `damping`, N m s/deg.
    pub damping_n_m_s_per_deg: f64,
    /// `transition`, deg.
    pub transition_deg: f64,
}

/// The OpenSim case of a stance ([`case`]): its files and what they hold.
#[derive(Debug, Clone, PartialEq)]
pub struct OpensimCase {
    /// File name and text of each file the script reads, to be written
    /// into one folder: `model.osim`, `forces.json`, `stance.json`.
    pub files: Vec<(&'static str, String)>,
    /// What they hold.
    pub summary: CaseSummary,
}

/// What an [`OpensimCase`] holds.
#[derive(Debug, Clone, PartialEq)]
pub struct CaseSummary {
    /// The sphere fit.
    pub fit: SphereFitReport,
    /// The contact written.
    pub contact: SphereContact,
    /// Simulated window, s (from 0).
    pub end_time_s: f64,
}

/// The OpenSim case of `pred`'s stance (module docs): the stance with
/// `insole` (None = barefoot) under `mode`'s controllers, simulated by the
/// script up to `end_time_s` (None = the whole stance; clipped to it). The
/// caller writes its files into one folder for the script.
pub fn case(
    pred: &Prediction<'_>,
    insole: Option<Insole>,
    mode: ControllerMode,
    end_time_s: Option<f64>,
) -> Result<OpensimCase, PredictError> {
    let trial = pred.trial;
    let model = &trial.model;
    let n = model.coordinate_count();
    let r = &pred.reference.reference;
    let nf = r.q.len();
    let dt = r.dt_s;
    let stance_end = (nf - 1) as f64 * dt;
    let end = end_time_s.unwrap_or(stance_end).clamp(0.0, stance_end);
    let model_osim = export_osim(model);

    let ligaments = Ligaments::new(model, &pred.ligament_params)?;
    let bushing = match insole {
        Some(i) => Some((pred.bushing(i)?, i.bushing_parameters())),
        None => None,
    };
    let forces = forces_spec(
        model,
        &ligaments,
        pred.ligament_params.toe_strain,
        bushing.as_ref().map(|(b, p)| (b, p)),
    )?;

    let foot: Vec<usize> = (SHANK_COORDINATES..n).collect();
    let controllers = match mode {
        ControllerMode::Passive => Controllers::passive(foot.clone()),
        ControllerMode::Adapting => Controllers::adapting(foot.clone()),
    };
    let limits = CoordinateLimits::from_model(model, &foot);
    let deg = std::f64::consts::PI / 180.0;
    let limit_specs: Vec<LimitSpec> = limits
        .bounds
        .iter()
        .enumerate()
        .filter_map(|(i, b)| {
            b.map(|[lo, hi]| LimitSpec {
                coordinate: model.coordinates()[i].name.clone(),
                lower_limit_deg: lo.to_degrees(),
                upper_limit_deg: hi.to_degrees(),
                stiffness_n_m_per_deg: limits.stiffness * deg,
                damping_n_m_s_per_deg: limits.damping * deg,
                transition_deg: LIMIT_TRANSITION_RAD.to_degrees(),
            })
        })
        .collect();

    // Dense reference and tau_ref(t) as Prediction::simulate evaluates them.
    let mut reference = super::ReferenceAt::new(trial, r, &ligaments);
    let m = SUBSAMPLES_PER_FRAME.max(1);
    let (mut td, mut qdn, mut qddn, mut taud) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut qdddn = Vec::new();
    // Every piece's samples, then the last frame at the end of the last piece.
    let samples = (0..nf - 1)
        .flat_map(|k| (0..m).map(move |j| (k, (k as f64 + j as f64 / m as f64) * dt)))
        .chain(std::iter::once((nf - 2, stance_end)));
    for (k, t) in samples {
        reference.evaluate(k, t)?;
        td.push(t);
        qdn.push(reference.q.clone());
        qddn.push(reference.qdot.clone());
        qdddn.push(reference.qddot.clone());
        taud.push(reference.tau[SHANK_COORDINATES..].to_vec());
    }
    let mut contact_ref = super::ContactForces::new(trial);
    let mut ws_ref = DynamicsWorkspace::new(model);
    let mut passive = vec![0.0; n];
    // podokin's contact generalised forces on the foot coordinates at the
    // frames' reference states (for the script's `check` mode).
    let mut q_contact = Vec::with_capacity(nf);
    let mut q_limits = Vec::with_capacity(nf);
    for i in 0..nf {
        ws_ref.update(model, &r.q[i], &r.qdot[i])?;
        passive.iter_mut().for_each(|v| *v = 0.0);
        contact_ref.add_generalized_forces(&ws_ref, &mut passive)?;
        q_contact.push(passive[SHANK_COORDINATES..].to_vec());
        passive.iter_mut().for_each(|v| *v = 0.0);
        limits.add_generalized_forces(&r.q[i], &r.qdot[i], &mut passive);
        q_limits.push(passive[SHANK_COORDINATES..].to_vec());
    }

    let (contact, fit) = fit_spheres(pred)?;
    let names: Vec<String> = model.coordinates().iter().map(|c| c.name.clone()).collect();
    let stance = serde_json::json!({
        "coordinates": names,
        "shank": names[..SHANK_COORDINATES],
        "foot": names[SHANK_COORDINATES..],
        "dt_s": dt,
        "end_time_s": end,
        "frames": {
            "t": (0..nf).map(|i| i as f64 * dt).collect::<Vec<_>>(),
            "q_ref": r.q,
            "qd_ref": r.qdot,
            "tau_ref_foot": pred.reference.tau.iter().map(|t| t[SHANK_COORDINATES..].to_vec()).collect::<Vec<_>>(),
            "contact_generalized_force_foot": q_contact,
            "limit_generalized_force_foot": q_limits,
        },
        "dense": {"t": td, "q_ref": qdn, "qd_ref": qddn, "qdd_ref": qdddn, "tau_ref_foot": taud},
        "controllers": {"kp": controllers.kp, "kv": controllers.kv},
        "limits": limit_specs,
        "contact": contact,
        "integrator": {"method": "RungeKuttaMerson", "accuracy": OPENSIM_ACCURACY},
        "gravity": [0.0, -9.80665, 0.0],
    });
    Ok(OpensimCase {
        files: vec![
            ("model.osim", model_osim),
            ("forces.json", forces.to_string()),
            ("stance.json", stance.to_string()),
        ],
        summary: CaseSummary {
            fit,
            contact,
            end_time_s: end,
        },
    })
}
