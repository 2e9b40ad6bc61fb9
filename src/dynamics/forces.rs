//! Passive and control forces of the insole prediction (docs/method.md section 6):
//! ligaments, the insole bushing, correction controllers, coordinate limits.
//! Each adds generalised forces (N m / N, positive = doing positive work on
//! positive qdot) into a `tau` slice at the state of the last
//! [`DynamicsWorkspace::update`]; none allocates.

use super::{DynamicsError, DynamicsWorkspace};
use crate::model::{BodyId, Model};
use nalgebra::{Matrix3, Point3, UnitQuaternion, Vector3, Vector6};

/// p1 of thesis eq. (6.2)-(6.3), read as a modulus, Pa: `k_L = p1 a / L0 + p2`.
/// Source: thesis chapter 6, eq. (6.3), fitted to Mkandawire et al. (2005).
pub const P1_MODULUS_PA: f64 = 4.06e7;
/// p2 of thesis eq. (6.3), read as an axial stiffness, N/m.
pub const P2_STIFFNESS_N_PER_M: f64 = 9.187e4;
/// Toe-region strain e_l (thesis 6.3.4, after Blankevoort 1991 and Siegler 1988).
pub const TOE_STRAIN: f64 = 0.03;
/// Yield strain e_p, mean of Siegler et al. (1988) in-vivo data (thesis 6.3.4).
pub const YIELD_STRAIN: f64 = 0.16;
/// Default ligament cross-section, m^2 (10 mm^2). The thesis took areas from
/// in-vivo data (its refs. 143, 165) that are not available to podokin; this
/// is docs/method.md section 6's worked value (a = 10 mm^2 with L0 = 10 mm gives
/// 130 N/mm), used for every ligament unless [`LigamentParameters::cross_sections`]
/// gives per-ligament values. An assumption, not thesis data.
pub const DEFAULT_CROSS_SECTION_M2: f64 = 10e-6;

/// Blankevoort (1991) ligament force-strain curve (thesis eq. 6.1 in its
/// standard form, as OpenSim's `Blankevoort1991Ligament` with
/// `transition_strain = 2 e_l`):
/// `F = 0` for `e < 0`; `F = k e^2 / (4 e_l)` for `0 <= e <= 2 e_l`;
/// `F = k (e - e_l)` beyond; with `yield_strain = Some(e_p)` the force is
/// held at its value at `e_p` for `e > e_p` (the thesis' optional plateau).
/// `k` in N per unit strain, result in N.
pub fn blankevoort_force(strain: f64, k: f64, toe_strain: f64, yield_strain: Option<f64>) -> f64 {
    let e = match yield_strain {
        Some(ep) if strain > ep => ep,
        _ => strain,
    };
    if e <= 0.0 {
        0.0
    } else if e <= 2.0 * toe_strain {
        k * e * e / (4.0 * toe_strain)
    } else {
        k * (e - toe_strain)
    }
}

/// Parameters of the ligament set.
#[derive(Debug, Clone, PartialEq)]
pub struct LigamentParameters {
    /// Cross-section per ligament (model order), m^2; empty = [`DEFAULT_CROSS_SECTION_M2`] for all.
    pub cross_sections: Vec<f64>,
    /// Toe-region strain e_l (default [`TOE_STRAIN`]).
    pub toe_strain: f64,
    /// Optional plateau strain (default None, as OpenSim's Blankevoort1991Ligament; thesis: 0.16).
    pub yield_strain: Option<f64>,
    /// Damping coefficient c, s: damping force `c k de/dt` while taut (default
    /// 0; note OpenSim's Blankevoort1991Ligament uses `c' de/dt` with c' in N s,
    /// only while lengthening).
    pub damping_s: f64,
    /// Where L0 comes from (default [`RestLength::ReferencePose`]).
    pub rest_length: RestLength,
}

/// Source of the zero-load length L0.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RestLength {
    /// The path length at the model's default coordinates: thesis 6.3.4, "L0
    /// was computed based on the geometry of the musculoskeletal foot model in
    /// the reference position". The default.
    ReferencePose,
    /// The model's `rest_length` (thesis table 3.2, generic model). On the
    /// built-in model these are up to 48 % shorter than the paths at the
    /// reference pose (kN of pretension), hence not the default.
    ModelTable,
}

impl Default for LigamentParameters {
    fn default() -> Self {
        LigamentParameters {
            cross_sections: Vec::new(),
            toe_strain: TOE_STRAIN,
            yield_strain: None,
            damping_s: 0.0,
            rest_length: RestLength::ReferencePose,
        }
    }
}

/// One ligament ready for force evaluation.
#[derive(Debug, Clone)]
struct LigamentData {
    path: Vec<(BodyId, Point3<f64>)>,
    rest_length: f64,
    /// k = k_L L0 = p1 a + p2 L0, N per unit strain.
    strain_stiffness: f64,
}

/// The model's ligaments as Blankevoort springs along their polyline paths.
///
/// Stiffness reading (docs/method.md section 6, stated here as required): thesis
/// eq. (6.2) `k_L = p1 a / L0 + p2` is an axial stiffness in N/m (a in m^2,
/// L0 in m, p1 in Pa, p2 in N/m); the strain-based curve uses
/// `k = k_L L0 = p1 a + p2 L0` in N per unit strain. State units: lengths m,
/// strain unitless, force N. Forces act at every path point along the
/// adjacent segments (tension `F`, pulls points towards each other), i.e.
/// generalised force `-F dL/dq`. Limits: straight segments between fixed via
/// points (no wrapping).
#[derive(Debug, Clone)]
pub struct Ligaments {
    ligaments: Vec<LigamentData>,
    toe_strain: f64,
    yield_strain: Option<f64>,
    damping_s: f64,
}

impl Ligaments {
    /// Ligaments of `model` with `params`.
    pub fn new(model: &Model, params: &LigamentParameters) -> Result<Ligaments, DynamicsError> {
        let ls = model.ligaments();
        if !params.cross_sections.is_empty() && params.cross_sections.len() != ls.len() {
            return Err(DynamicsError::BadParameter {
                what: format!(
                    "{} cross-sections for {} ligaments",
                    params.cross_sections.len(),
                    ls.len()
                ),
            });
        }
        if !(params.toe_strain > 0.0 && params.toe_strain.is_finite())
            || !(params.damping_s >= 0.0 && params.damping_s.is_finite())
        {
            return Err(DynamicsError::BadParameter {
                what: "toe strain must be > 0 and damping >= 0".into(),
            });
        }
        let mut kin = crate::model::KinematicsWorkspace::new(model);
        kin.update(model, &model.default_coordinates())
            .map_err(|e| DynamicsError::BadParameter {
                what: e.to_string(),
            })?;
        let mut ligaments = Vec::with_capacity(ls.len());
        for (i, l) in ls.iter().enumerate() {
            let rest_length = match params.rest_length {
                RestLength::ModelTable => l.rest_length,
                RestLength::ReferencePose => {
                    let mut len = 0.0;
                    for w in l.path.windows(2) {
                        let a = kin.point_in_world(w[0].body, &w[0].position_in_body);
                        let b = kin.point_in_world(w[1].body, &w[1].position_in_body);
                        match (a, b) {
                            (Ok(a), Ok(b)) => len += (b - a).norm(),
                            _ => return Err(DynamicsError::ModelMismatch),
                        }
                    }
                    len
                }
            };
            let a = params
                .cross_sections
                .get(i)
                .copied()
                .unwrap_or(DEFAULT_CROSS_SECTION_M2);
            if !(a > 0.0 && a.is_finite() && rest_length > 0.0 && rest_length.is_finite()) {
                return Err(DynamicsError::BadParameter {
                    what: format!(
                        "ligament {}: area {a} m^2, rest length {rest_length} m",
                        l.name
                    ),
                });
            }
            ligaments.push(LigamentData {
                path: l
                    .path
                    .iter()
                    .map(|p| (p.body, p.position_in_body))
                    .collect(),
                rest_length,
                strain_stiffness: P1_MODULUS_PA * a + P2_STIFFNESS_N_PER_M * rest_length,
            });
        }
        Ok(Ligaments {
            ligaments,
            toe_strain: params.toe_strain,
            yield_strain: params.yield_strain,
            damping_s: params.damping_s,
        })
    }

    /// Number of ligaments.
    pub fn len(&self) -> usize {
        self.ligaments.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.ligaments.is_empty()
    }

    /// Strain stiffness k of ligament i, N per unit strain.
    pub fn strain_stiffness(&self, i: usize) -> Option<f64> {
        self.ligaments.get(i).map(|l| l.strain_stiffness)
    }

    /// Rest length of ligament i, m.
    pub fn rest_length(&self, i: usize) -> Option<f64> {
        self.ligaments.get(i).map(|l| l.rest_length)
    }

    /// Path length of ligament i at the workspace state, m.
    pub fn length(&self, ws: &DynamicsWorkspace, i: usize) -> Option<f64> {
        let l = self.ligaments.get(i)?;
        let mut length = 0.0;
        for w in l.path.windows(2) {
            let x0 = ws.body_to_world(w[0].0)? * w[0].1;
            let x1 = ws.body_to_world(w[1].0)? * w[1].1;
            length += (x1 - x0).norm();
        }
        Some(length)
    }

    /// Path length (m) and lengthening rate (m/s) of ligament i at the workspace state.
    pub fn length_and_rate(&self, ws: &DynamicsWorkspace, i: usize) -> Option<(f64, f64)> {
        let l = self.ligaments.get(i)?;
        let mut length = 0.0;
        let mut rate = 0.0;
        for w in l.path.windows(2) {
            let (b0, p0) = w[0];
            let (b1, p1) = w[1];
            let x0 = ws.body_to_world(b0)? * p0;
            let x1 = ws.body_to_world(b1)? * p1;
            let d = x1 - x0;
            let len = d.norm();
            length += len;
            if len > 0.0 {
                let v = ws.point_velocity(b1, &x1)? - ws.point_velocity(b0, &x0)?;
                rate += d.dot(&v) / len;
            }
        }
        Some((length, rate))
    }

    /// Tension of ligament i at the workspace state, N (spring plus damping, >= 0).
    pub fn tension(&self, ws: &DynamicsWorkspace, i: usize) -> Option<f64> {
        let l = self.ligaments.get(i)?;
        // Undamped (the default): the rate, which needs the point
        // velocities, is not used.
        let (length, rate) = if self.damping_s == 0.0 {
            (self.length(ws, i)?, 0.0)
        } else {
            self.length_and_rate(ws, i)?
        };
        Some(self.tension_at(l, length, rate))
    }

    /// Tension of `l` at path length `length` (m) and rate `rate` (m/s), N.
    fn tension_at(&self, l: &LigamentData, length: f64, rate: f64) -> f64 {
        let strain = (length - l.rest_length) / l.rest_length;
        let spring = blankevoort_force(
            strain,
            l.strain_stiffness,
            self.toe_strain,
            self.yield_strain,
        );
        let damping = if strain > 0.0 {
            self.damping_s * l.strain_stiffness * rate / l.rest_length
        } else {
            0.0
        };
        (spring + damping).max(0.0)
    }

    /// Elastic energy stored in ligament i, J (integral of the spring curve; no yield plateau).
    pub fn potential_energy(&self, ws: &DynamicsWorkspace, i: usize) -> Option<f64> {
        let l = self.ligaments.get(i)?;
        let (length, _) = self.length_and_rate(ws, i)?;
        let e = (length - l.rest_length) / l.rest_length;
        let (k, el) = (l.strain_stiffness, self.toe_strain);
        let per_strain = if e <= 0.0 {
            0.0
        } else if e <= 2.0 * el {
            k * e * e * e / (12.0 * el)
        } else {
            k * 8.0 * el * el / 12.0 + k * ((e * e - 4.0 * el * el) / 2.0 - el * (e - 2.0 * el))
        };
        Some(per_strain * l.rest_length)
    }

    /// Adds each ligament's forces on the bodies into `wrenches` (per body:
    /// moment about the lab origin, then force; lab, N m and N), for
    /// [`DynamicsWorkspace::add_body_wrenches`]. Same forces as
    /// [`Ligaments::add_generalized_forces`], one tree pass for all of them.
    pub fn add_body_wrenches(&self, ws: &DynamicsWorkspace, wrenches: &mut [Vector6<f64>]) {
        // Path points in the lab, computed once per ligament (paths longer
        // than the buffer, or damped ligaments, take the general route).
        const MAX_POINTS: usize = 8;
        let mut points = [Point3::origin(); MAX_POINTS];
        for (i, l) in self.ligaments.iter().enumerate() {
            let n = l.path.len();
            let f = if n <= MAX_POINTS && self.damping_s == 0.0 {
                let mut ok = true;
                for (k, (b, p)) in l.path.iter().enumerate() {
                    match ws.body_to_world(*b) {
                        Some(x) => points[k] = x * p,
                        None => ok = false,
                    }
                }
                if !ok {
                    continue;
                }
                let length: f64 = points[..n].windows(2).map(|w| (w[1] - w[0]).norm()).sum();
                self.tension_at(l, length, 0.0)
            } else {
                let Some(f) = self.tension(ws, i) else {
                    continue;
                };
                for (k, (b, p)) in l.path.iter().enumerate().take(MAX_POINTS) {
                    if let Some(x) = ws.body_to_world(*b) {
                        points[k] = x * p;
                    }
                }
                f
            };
            if f == 0.0 {
                continue;
            }
            for (k, w) in l.path.windows(2).enumerate() {
                let (b0, p0) = w[0];
                let (b1, p1) = w[1];
                let (x0, x1) = if k + 1 < MAX_POINTS {
                    (points[k], points[k + 1])
                } else {
                    let (Some(x0), Some(x1)) = (ws.body_to_world(b0), ws.body_to_world(b1)) else {
                        continue;
                    };
                    (x0 * p0, x1 * p1)
                };
                let d = x1 - x0;
                let len = d.norm();
                if len <= 0.0 {
                    continue;
                }
                let fu = d * (f / len);
                for (b, x, force) in [(b0, x0, fu), (b1, x1, -fu)] {
                    if let Some(wr) = wrenches.get_mut(b.0) {
                        let m = x.coords.cross(&force);
                        *wr += Vector6::new(m.x, m.y, m.z, force.x, force.y, force.z);
                    }
                }
            }
        }
    }

    /// Adds all ligaments' generalised forces into `tau`.
    pub fn add_generalized_forces(&self, ws: &DynamicsWorkspace, _model: &Model, tau: &mut [f64]) {
        for (i, l) in self.ligaments.iter().enumerate() {
            let Some(f) = self.tension(ws, i) else {
                continue;
            };
            if f == 0.0 {
                continue;
            }
            for w in l.path.windows(2) {
                let (b0, p0) = w[0];
                let (b1, p1) = w[1];
                let (Some(x0), Some(x1)) = (ws.body_to_world(b0), ws.body_to_world(b1)) else {
                    continue;
                };
                let (x0, x1) = (x0 * p0, x1 * p1);
                let d = x1 - x0;
                let len = d.norm();
                if len <= 0.0 {
                    continue;
                }
                let u = d / len;
                ws.add_point_force(b0, &x0, &(f * u), tau);
                ws.add_point_force(b1, &x1, &(-f * u), tau);
            }
        }
    }
}

/// Parameters of the insole bushing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BushingParameters {
    /// Torsional stiffness k_T about the antero-posterior axis (bushing X), N m/rad (insoles: 1-6).
    pub torsion_n_m_per_rad: f64,
    /// Bending stiffness k_B about the medio-lateral axis (bushing Z), N m/rad (insoles: 10-90).
    pub bending_n_m_per_rad: f64,
    /// Rotational damping about X, Y, Z, N m s/rad (default 0).
    pub damping_n_m_s_per_rad: [f64; 3],
}

/// The insole as a rotational bushing between calcaneus and forefoot.
///
/// Frames: frame 1 is fixed on the calcaneus with the orientation of its
/// anatomical frame (lab axes at default coordinates: X antero-posterior,
/// Y vertical, Z medio-lateral); frame 2 is fixed on the forefoot so that it
/// coincides in orientation with frame 1 at heel strike (the state given to
/// [`Bushing::aligned_at`]). Deflection: X-Y-Z body-fixed Euler angles
/// `theta` of frame 2 relative to frame 1 (OpenSim's `BushingForce`);
/// generalised deflection force `f = -K theta - D theta_dot`, `K = diag(k_T, 0, k_B)`,
/// treated as uncoupled per angle (as OpenSim does); the moment on the
/// forefoot is `m_2 = N(theta)^T f` in frame 2, with `theta_dot = N omega_rel`
/// (Simbody's `calcNForBodyXYZInBodyFrame`), and `-m` on the calcaneus. No
/// translational stiffness (the insole model of thesis 6.3.7 resists
/// rotations only). Limit: the Euler map is singular at `theta_Y = +-90 deg`.
#[derive(Debug, Clone)]
pub struct Bushing {
    calcaneus: BodyId,
    forefoot: BodyId,
    frame1_in_calcaneus: UnitQuaternion<f64>,
    frame2_in_forefoot: UnitQuaternion<f64>,
    stiffness: [f64; 3],
    damping: [f64; 3],
}

/// `H` with `omega_in_frame2 = H(theta) theta_dot` for body-fixed X-Y-Z angles.
fn xyz_rate_matrix(theta: &Vector3<f64>) -> Matrix3<f64> {
    let (s1, c1) = theta.y.sin_cos();
    let (s2, c2) = theta.z.sin_cos();
    Matrix3::new(c1 * c2, s2, 0.0, -c1 * s2, c2, 0.0, s1, 0.0, 1.0)
}

/// Body-fixed X-Y-Z angles of a rotation `R = Rx(a) Ry(b) Rz(c)`, rad.
pub(crate) fn xyz_angles(r: &UnitQuaternion<f64>) -> Vector3<f64> {
    let m = r.to_rotation_matrix();
    let m = m.matrix();
    // R[0][2] = sin b; R[1][2] = -sin a cos b; R[2][2] = cos a cos b;
    // R[0][0] = cos b cos c; R[0][1] = -cos b sin c.
    let b = m[(0, 2)].clamp(-1.0, 1.0).asin();
    let a = (-m[(1, 2)]).atan2(m[(2, 2)]);
    let c = (-m[(0, 1)]).atan2(m[(0, 0)]);
    Vector3::new(a, b, c)
}

impl Bushing {
    /// The bushing with its frames aligned at the workspace's current state
    /// (heel strike), on the model's calcaneus and forefoot.
    pub fn aligned_at(
        model: &Model,
        ws: &DynamicsWorkspace,
        params: &BushingParameters,
    ) -> Result<Bushing, DynamicsError> {
        let fb = model
            .foot_bodies()
            .ok_or_else(|| DynamicsError::BadParameter {
                what: "model has no calcaneus/forefoot".into(),
            })?;
        let ok = |v: f64| v.is_finite() && v >= 0.0;
        if !ok(params.torsion_n_m_per_rad)
            || !ok(params.bending_n_m_per_rad)
            || !params.damping_n_m_s_per_rad.iter().all(|d| ok(*d))
        {
            return Err(DynamicsError::BadParameter {
                what: "bushing stiffness and damping must be finite and >= 0".into(),
            });
        }
        let anat = model
            .reference_rotation(fb.calcaneus)
            .copied()
            .unwrap_or_else(UnitQuaternion::identity);
        let frame1_in_calcaneus = anat.inverse();
        let (Some(xc), Some(xf)) = (
            ws.body_to_world(fb.calcaneus),
            ws.body_to_world(fb.forefoot),
        ) else {
            return Err(DynamicsError::ModelMismatch);
        };
        let frame1_in_world = xc.rotation * frame1_in_calcaneus;
        let frame2_in_forefoot = xf.rotation.inverse() * frame1_in_world;
        Ok(Bushing {
            calcaneus: fb.calcaneus,
            forefoot: fb.forefoot,
            frame1_in_calcaneus,
            frame2_in_forefoot,
            stiffness: [params.torsion_n_m_per_rad, 0.0, params.bending_n_m_per_rad],
            damping: params.damping_n_m_s_per_rad,
        })
    }

    /// Frame 1's orientation in the calcaneus body frame.
    pub fn frame1_in_calcaneus(&self) -> UnitQuaternion<f64> {
        self.frame1_in_calcaneus
    }

    /// Frame 2's orientation in the forefoot body frame.
    pub fn frame2_in_forefoot(&self) -> UnitQuaternion<f64> {
        self.frame2_in_forefoot
    }

    /// Orientation of frame 2 relative to frame 1 at the workspace state
    /// (`R_1^T R_2`; it maps frame-2 components to frame-1 components).
    pub fn relative_rotation(&self, ws: &DynamicsWorkspace) -> Option<UnitQuaternion<f64>> {
        let r1 = ws.body_to_world(self.calcaneus)?.rotation * self.frame1_in_calcaneus;
        let r2 = ws.body_to_world(self.forefoot)?.rotation * self.frame2_in_forefoot;
        Some(r1.inverse() * r2)
    }

    /// Deflection angles (X, Y, Z body-fixed, rad) of a relative orientation
    /// `rel` of frame 2 in frame 1: the one deflection function of the
    /// bushing (OpenSim's `BushingForce::computeDeflection`, rotations).
    pub fn deflection_of(rel: &UnitQuaternion<f64>) -> Vector3<f64> {
        xyz_angles(rel)
    }

    /// Deflection angles (X, Y, Z body-fixed, rad) of frame 2 relative to frame 1.
    pub fn deflection(&self, ws: &DynamicsWorkspace) -> Option<Vector3<f64>> {
        Some(Self::deflection_of(&self.relative_rotation(ws)?))
    }

    /// Elastic energy `1/2 sum k_i theta_i^2`, J.
    pub fn potential_energy(&self, ws: &DynamicsWorkspace) -> Option<f64> {
        let t = self.deflection(ws)?;
        Some(0.5 * (0..3).map(|i| self.stiffness[i] * t[i] * t[i]).sum::<f64>())
    }

    /// Moment on the forefoot in frame 2's axes, N m, for the relative
    /// orientation `rel` of frame 2 in frame 1 and the relative angular
    /// velocity `w_rel_2` (forefoot minus calcaneus, frame-2 axes, rad/s):
    /// `m_2 = N(theta)^T (-K theta - D theta_dot)` (type docs). None at the
    /// Euler map's singularity (`theta_Y = +-90 deg`).
    pub fn moment_in_frame2(
        &self,
        rel: &UnitQuaternion<f64>,
        w_rel_2: &Vector3<f64>,
    ) -> Option<Vector3<f64>> {
        let theta = Self::deflection_of(rel);
        let h = xyz_rate_matrix(&theta);
        let n = h.try_inverse()?;
        let theta_dot = n * w_rel_2;
        let f =
            Vector3::from_fn(|i, _| -self.stiffness[i] * theta[i] - self.damping[i] * theta_dot[i]);
        Some(n.transpose() * f)
    }

    /// Relative orientation, frame 2 in the lab, and moment on the forefoot
    /// in frame 2's axes at the workspace state.
    fn moment_parts(
        &self,
        ws: &DynamicsWorkspace,
    ) -> Option<(UnitQuaternion<f64>, UnitQuaternion<f64>, Vector3<f64>)> {
        let r1 = ws.body_to_world(self.calcaneus)?.rotation * self.frame1_in_calcaneus;
        let r2 = ws.body_to_world(self.forefoot)?.rotation * self.frame2_in_forefoot;
        let rel = r1.inverse() * r2;
        let w_rel_world =
            ws.angular_velocity(self.forefoot)? - ws.angular_velocity(self.calcaneus)?;
        let w_rel_2 = r2.inverse() * w_rel_world;
        let m2 = self.moment_in_frame2(&rel, &w_rel_2)?;
        Some((rel, r2, m2))
    }

    /// Moment on the forefoot in the lab frame, N m (the calcaneus gets its negative).
    pub fn moment_on_forefoot(&self, ws: &DynamicsWorkspace) -> Option<Vector3<f64>> {
        let (_, r2, m2) = self.moment_parts(ws)?;
        Some(r2 * m2)
    }

    /// Moment on the forefoot in frame 1's axes (the calcaneus-fixed
    /// bushing frame: X antero-posterior, Y vertical, Z medio-lateral at
    /// heel strike), N m. Same vector as [`Bushing::moment_on_forefoot`].
    pub fn moment_on_forefoot_in_frame1(&self, ws: &DynamicsWorkspace) -> Option<Vector3<f64>> {
        let (rel, _, m2) = self.moment_parts(ws)?;
        Some(rel * m2)
    }

    /// Stiffness `[k_T, 0, k_B]` about frame X, Y, Z, N m/rad.
    pub fn stiffness(&self) -> [f64; 3] {
        self.stiffness
    }

    /// Adds the bushing's generalised forces into `tau`.
    pub fn add_generalized_forces(&self, ws: &DynamicsWorkspace, tau: &mut [f64]) {
        if let Some(m) = self.moment_on_forefoot(ws) {
            ws.add_body_moment(self.forefoot, &m, tau);
            ws.add_body_moment(self.calcaneus, &(-m), tau);
        }
    }
}

/// Correction controllers on chosen coordinates:
/// `tau_c = k_p (q_ref - q) + k_v (qdot_ref - qdot)` (thesis 6.3.8; passive
/// subject k_p = 0.01 N m/rad, k_v = 0.2 N m s/rad; adapting subject
/// k_p = 100, k_v = 20, thesis 6.5 after OpenSim's CMC defaults).
#[derive(Debug, Clone, PartialEq)]
pub struct Controllers {
    /// Position gain, N m/rad.
    pub kp: f64,
    /// Velocity gain, N m s/rad.
    pub kv: f64,
    /// Coordinates (indices) under control.
    pub coordinates: Vec<usize>,
}

impl Controllers {
    /// Passive subject gains on `coordinates`.
    pub fn passive(coordinates: Vec<usize>) -> Controllers {
        Controllers {
            kp: 0.01,
            kv: 0.2,
            coordinates,
        }
    }
    /// Adapting subject gains on `coordinates`.
    pub fn adapting(coordinates: Vec<usize>) -> Controllers {
        Controllers {
            kp: 100.0,
            kv: 20.0,
            coordinates,
        }
    }
    /// Adds the controller torques into `tau`.
    pub fn add_generalized_forces(
        &self,
        q: &[f64],
        qdot: &[f64],
        q_ref: &[f64],
        qdot_ref: &[f64],
        tau: &mut [f64],
    ) {
        for &c in &self.coordinates {
            if let (Some(q), Some(qd), Some(qr), Some(qdr)) =
                (q.get(c), qdot.get(c), q_ref.get(c), qdot_ref.get(c))
            {
                if let Some(t) = tau.get_mut(c) {
                    *t += self.kp * (qr - q) + self.kv * (qdr - qd);
                }
            }
        }
    }
}

/// Coordinate-limit forces: outside a coordinate's range `[lo, hi]` a linear
/// spring pushes back, `tau = k e - d r(e) qdot` with `e = lo - q` below
/// (`hi - q` above) and the damping ramp `r(e) = min(1, |e| / 0.01 rad)`
/// (so the force is continuous at the bound: a jump there drives an
/// error-controlled integrator to its step floor); zero inside. Defaults k = 20 N m/rad, d = 0.5 N m s/rad are ours (not
/// from the thesis, which used OpenSim's CoordinateLimitForce with unstated
/// values); they only keep coordinates inside their anatomical ranges.
/// Limit: kinked at the bounds (C0), which the error-controlled integrator handles.
#[derive(Debug, Clone, PartialEq)]
pub struct CoordinateLimits {
    /// Per-coordinate bounds, rad or m; `None` = unlimited (the shank's free coordinates).
    pub bounds: Vec<Option<[f64; 2]>>,
    /// Stiffness, N m/rad.
    pub stiffness: f64,
    /// Damping outside the range, N m s/rad.
    pub damping: f64,
}

impl CoordinateLimits {
    /// Limits from the model's coordinate ranges on `coordinates`.
    pub fn from_model(model: &Model, coordinates: &[usize]) -> CoordinateLimits {
        let bounds = (0..model.coordinate_count())
            .map(|i| {
                if coordinates.contains(&i) {
                    model.coordinates().get(i).map(|c| c.range)
                } else {
                    None
                }
            })
            .collect();
        CoordinateLimits {
            bounds,
            stiffness: 20.0,
            damping: 0.5,
        }
    }
    /// Adds the limit torques into `tau`.
    pub fn add_generalized_forces(&self, q: &[f64], qdot: &[f64], tau: &mut [f64]) {
        for (i, b) in self.bounds.iter().enumerate() {
            let (Some([lo, hi]), Some(q), Some(qd), Some(t)) =
                (b, q.get(i), qdot.get(i), tau.get_mut(i))
            else {
                continue;
            };
            let e = if q < lo {
                lo - q
            } else if q > hi {
                hi - q
            } else {
                continue;
            };
            let ramp = (e.abs() / 0.01).min(1.0);
            *t += self.stiffness * e - self.damping * ramp * qd;
        }
    }
}
