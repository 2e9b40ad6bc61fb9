//! The stance-phase motion q(t) of a synthetic trial.
//!
//! # How the motion is built
//!
//! Time is normalised to stance, `s = (t - t_contact) / T_stance` (0 at
//! heel strike, 1 at toe off).
//!
//! 1. **Foot coordinates** (the 8 of the model): smooth curves through knots
//!    (monotone cubic Hermite, Fritsch & Carlson 1980, SIAM J Numer Anal
//!    17(2):238-246, so no overshoot between knots), shapes and ranges from
//!    published multi-segment foot kinematics of barefoot walking:
//!    Leardini A et al. (2007) Rizzoli foot model, Gait Posture 25:453-462
//!    (tibia-calcaneus, calcaneus-midfoot, midfoot-metatarsus, 1st MTP
//!    curves over stance); the ankle after Perry J, Burnfield JM (2010) Gait
//!    Analysis, 2nd ed., ch. 4 (plantarflexion to ~5 deg in loading response,
//!    dorsiflexion to ~10 deg in terminal stance, ~15 deg plantarflexion at
//!    toe off). They are mapped onto this model's axes by sign and size
//!    (docs/method.md 3 signs), not fitted: the model's joints are not the RFM's
//!    segments. Flat feet (pes planus) get more rearfoot eversion and
//!    midfoot pronation and a later resupination (Hösl M et al. (2014)
//!    Gait Posture 39:23-28, flexible flatfoot kinematics, shape only).
//! 2. **Foot on the ground** (the three rockers, Perry & Burnfield 2010):
//!    the calcaneus' pitch to the floor goes from the foot-floor angle at
//!    heel strike (~18 deg toes up) to 0 at foot flat, stays near 0 in mid
//!    stance, and falls to ~ -45 deg (heel up) at toe off. Until foot flat
//!    the foot turns about the heel pad's centre (heel rocker), after it
//!    about the MTP joint centre (ankle and forefoot rockers), both points
//!    fixed in the lab, so the foot rolls over the plate without sliding;
//!    the toes are kept flat by the MTP flexion. The heading is the foot
//!    progression angle (toe out ~7 deg).
//! 3. **Shank**: its pose follows from the calcaneus pose through the ankle
//!    and subtalar joints (the closed chain), which gives the tibia's
//!    forward progression over the foot through stance (its tilt goes from
//!    ~ +15 deg, ankle ahead of the knee, to ~ -30 deg at toe off).
//! 4. **Vertical placement**: the whole foot is lowered into the
//!    generator's own sole ([`super::sole`]) until the sole carries the
//!    target vertical force of the instant, a walking double hump (peaks
//!    ~1.1-1.2 body weight at ~25 % and ~75 % stance, trough ~0.8 in mid
//!    stance; Perry & Burnfield 2010 ch. 4, Winter DA (2009) Biomechanics and
//!    Motor Control of Human Movement, 4th ed.). So force, pressure and
//!    kinematics are consistent by construction.
//! 5. **Shear** (horizontal GRF, [`GaitParams::shear_ap_bw`],
//!    [`GaitParams::shear_medial_bw`]): the sole's pads are frictionless, so
//!    the pressure is normal only, but a foot that does not slide is held by
//!    floor friction, and a force plate measures that shear. The generator
//!    adds it to the GRF (`grf.mot`), with the published shape of level
//!    walking at a comfortable speed: anterior-posterior braking (lab -x)
//!    in the first half of stance, peak ~0.18 BW at ~16 %, zero near 52 %,
//!    propulsion (lab +x) peak ~0.21 BW at ~84 % (Winter DA (2009)
//!    Biomechanics and Motor Control of Human Movement, 4th ed., ch. 5,
//!    ensemble GRF of natural cadence, horizontal peaks ~0.2 BW; Nilsson J,
//!    Thorstensson A (1989) Acta Physiol Scand 136:217-227, braking and
//!    propulsive peaks ~0.15-0.25 BW at 1.2-1.6 m/s); medio-lateral: a brief
//!    lateral force at loading, then medial (towards the body's midline)
//!    ~0.05 BW through stance with two low humps (Chao EY et al. (1983)
//!    J Biomech 16:219-233, medial shear ~5 % BW; Perry & Burnfield 2010
//!    ch. 4, coronal shear below 10 % BW). Knot places and values are our
//!    reading of those shapes, the same for every trial (no random draw, so
//!    adding the shear changed no other part of a seed's trial), with the
//!    braking and propulsive impulses equal within a few percent (steady
//!    speed). Medial is lab -z on a right foot and +z on a left one. The
//!    ratio shear / vertical force stays below ~0.25 (the utilised friction
//!    of level walking, ~0.17-0.26: Redfern MS et al. (2001) Ergonomics
//!    44:1138-1166), so the no-sliding motion stays possible.
//! 6. **Before contact and after toe off** the pose at contact (toe off) is
//!    held and the shank translated in swing (down-and-forward onto the
//!    plate, up-and-forward off it), so the recording starts and ends
//!    unloaded and the stance is complete.
//!
//! Known limits: no sliding; the shear is a population shape added to the
//! GRF, not the outcome of a friction model (the pressure is normal only,
//! as a pressure plate measures it); the swing segments are translations
//! only; per-trial variation is independent noise on knot values and
//! timing, not a model of motor control.

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use rand_distr::StandardNormal;
use serde::Serialize;

use super::sole::{lift_for_force, total_force, PlacedPad, SolePad};
use super::{FootType, SynthError};
use crate::model::{cardan_zxy_from_rotation, FootCoord, KinematicsWorkspace, Model};
use crate::recording::Side;

/// Standard gravity, m/s^2 (CGPM 1901, 3rd General Conference on Weights and Measures).
pub const STANDARD_GRAVITY: f64 = 9.80665;

/// A standard normal draw.
fn normal(rng: &mut impl Rng) -> f64 {
    rng.sample(StandardNormal)
}

/// A monotone cubic Hermite curve (Fritsch-Carlson) through knots; constant
/// outside the knot range.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Curve {
    /// Knot abscissae (stance fraction), strictly increasing.
    s: Vec<f64>,
    /// Knot values (degrees for angles, body weights for forces).
    v: Vec<f64>,
    #[serde(skip)]
    d: Vec<f64>,
}

impl Curve {
    /// Builds the curve; knots must be strictly increasing and as many as values (>= 2).
    pub fn new(s: Vec<f64>, v: Vec<f64>) -> Result<Curve, SynthError> {
        let n = s.len();
        if n < 2
            || v.len() != n
            || s.windows(2).any(|w| !(w[1] > w[0]))
            || v.iter().any(|x| !x.is_finite())
        {
            return Err(SynthError::InvalidOption {
                what: "curve knots".into(),
                value: format!("s {s:?} v {v:?}"),
            });
        }
        let h: Vec<f64> = s.windows(2).map(|w| w[1] - w[0]).collect();
        let delta: Vec<f64> = (0..n - 1).map(|i| (v[i + 1] - v[i]) / h[i]).collect();
        let mut d = vec![0.0; n];
        for k in 1..n - 1 {
            if delta[k - 1] * delta[k] > 0.0 {
                let w1 = 2.0 * h[k] + h[k - 1];
                let w2 = h[k] + 2.0 * h[k - 1];
                d[k] = (w1 + w2) / (w1 / delta[k - 1] + w2 / delta[k]);
            }
        }
        let end = |h0: f64, h1: f64, d0: f64, d1: f64| {
            let m = ((2.0 * h0 + h1) * d0 - h0 * d1) / (h0 + h1);
            if m.signum() != d0.signum() || d0 == 0.0 {
                0.0
            } else if d0.signum() != d1.signum() && m.abs() > 3.0 * d0.abs() {
                3.0 * d0
            } else {
                m
            }
        };
        if n == 2 {
            d[0] = delta[0];
            d[1] = delta[0];
        } else {
            d[0] = end(h[0], h[1], delta[0], delta[1]);
            d[n - 1] = end(h[n - 2], h[n - 3], delta[n - 2], delta[n - 3]);
        }
        Ok(Curve { s, v, d })
    }

    /// Knot abscissae (stance fraction).
    pub fn knots(&self) -> &[f64] {
        &self.s
    }

    /// Knot values.
    pub fn values(&self) -> &[f64] {
        &self.v
    }

    /// Value at `x` (clamped to the knot range).
    pub fn at(&self, x: f64) -> f64 {
        let n = self.s.len();
        let (Some(&first), Some(&last)) = (self.s.first(), self.s.last()) else {
            return 0.0;
        };
        if x <= first {
            return self.v.first().copied().unwrap_or(0.0);
        }
        if x >= last {
            return self.v.last().copied().unwrap_or(0.0);
        }
        let i = self
            .s
            .partition_point(|&k| k <= x)
            .saturating_sub(1)
            .min(n - 2);
        let g = |a: &[f64], j: usize| a.get(j).copied().unwrap_or(0.0);
        let (x0, x1) = (g(&self.s, i), g(&self.s, i + 1));
        let h = x1 - x0;
        if !(h > 0.0) {
            return g(&self.v, i);
        }
        let t = (x - x0) / h;
        let (t2, t3) = (t * t, t * t * t);
        let h00 = 2.0 * t3 - 3.0 * t2 + 1.0;
        let h10 = t3 - 2.0 * t2 + t;
        let h01 = -2.0 * t3 + 3.0 * t2;
        let h11 = t3 - t2;
        h00 * g(&self.v, i)
            + h10 * h * g(&self.d, i)
            + h01 * g(&self.v, i + 1)
            + h11 * h * g(&self.d, i + 1)
    }
}

/// Subject-level parameters (shared by every trial of a cohort).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SubjectParams {
    /// Which foot.
    pub side: Side,
    /// Normal or flat foot.
    pub foot: FootType,
    /// Body mass, kg.
    pub body_mass_kg: f64,
    /// Subject's own offset of each foot coordinate from the population
    /// curve, deg, in [`FootCoord::FOOT`] order.
    pub coordinate_offsets_deg: [f64; 8],
    /// Foot progression angle (toe out +), deg.
    pub foot_progression_deg: f64,
}

impl SubjectParams {
    /// Draws a subject: body mass N(72, 10) kg clipped to 50-100 kg (adult
    /// range), offsets N(0, 2) deg per coordinate (between-subject spread of
    /// multi-segment foot angles is a few degrees, Leardini 2007 table 2 SDs),
    /// foot progression N(7, 3) deg (Seber S et al. (2000) Acta Orthop
    /// Scand, normal foot progression angle ~5-10 deg out-toeing).
    pub fn draw(rng: &mut impl Rng, side: Side, foot: FootType) -> SubjectParams {
        let body_mass_kg = (72.0 + 10.0 * normal(rng)).clamp(50.0, 100.0);
        let mut coordinate_offsets_deg = [0.0; 8];
        for o in &mut coordinate_offsets_deg {
            *o = 2.0 * normal(rng);
        }
        let foot_progression_deg = 7.0 + 3.0 * normal(rng);
        SubjectParams {
            side,
            foot,
            body_mass_kg,
            coordinate_offsets_deg,
            foot_progression_deg,
        }
    }
}

/// Trial-level parameters of the motion (all drawn from the trial's seed).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GaitParams {
    /// Heel strike on the marker clock, s.
    pub contact_s: f64,
    /// Stance duration, s (0.60-0.70 s: walking at a comfortable speed,
    /// Perry & Burnfield 2010: stance ~62 % of a ~1.05 s cycle).
    pub stance_s: f64,
    /// Recording after toe off, s.
    pub after_s: f64,
    /// Stance fraction of foot flat (end of the heel rocker).
    pub foot_flat: f64,
    /// Stance fraction of heel off.
    pub heel_off: f64,
    /// Heel pad centre on the plate at foot flat, lab x, m.
    pub heel_x_m: f64,
    /// Foot centre line on the plate, lab z, m.
    pub foot_z_m: f64,
    /// Calcaneus pitch to the floor (toes up +), deg, per `pitch` knots.
    pub pitch: Curve,
    /// Target vertical force, body weights, over stance.
    pub force_bw: Curve,
    /// Anterior-posterior GRF on the foot, body weights, over stance
    /// (+ forward, lab +x: propulsion; - braking). Module docs, step 5.
    pub shear_ap_bw: Curve,
    /// Medio-lateral GRF on the foot, body weights, over stance (+ medial,
    /// towards the body's midline). Module docs, step 5.
    pub shear_medial_bw: Curve,
    /// The 8 foot coordinates, deg, in [`FootCoord::FOOT`] order.
    pub foot_coords: Vec<Curve>,
    /// Body weight, N.
    pub body_weight_n: f64,
    /// Foot progression (toe out +), deg.
    pub foot_progression_deg: f64,
    /// Calcaneus roll to the floor per unit subtalar angle (eversion of the
    /// heel follows ~40 % of the subtalar eversion; our choice).
    pub heel_roll_per_subtalar: f64,
    /// Swing speed before contact, lab (x, y), m/s: forward and down onto
    /// the plate (our choice, of the order of the heel's speed just before
    /// contact, Winter 2009; it only keeps the frames before stance unloaded).
    pub approach_velocity_mps: [f64; 2],
    /// Swing speed after toe off, lab (x, y), m/s (our choice, as above).
    pub departure_velocity_mps: [f64; 2],
}

/// Population knots (stance fraction, deg) of the foot coordinates, normal
/// and flat foot (module docs for the sources and mapping).
fn foot_knots(c: FootCoord, foot: FootType) -> (&'static [f64], &'static [f64]) {
    use FootCoord as F;
    match (c, foot) {
        // + dorsiflexion.
        (F::AnkleAngle, _) => (
            &[0.0, 0.08, 0.16, 0.32, 0.50, 0.66, 0.78, 0.90, 1.0],
            &[0.0, -4.5, -2.0, 3.0, 6.5, 9.0, 10.0, 2.0, -14.0],
        ),
        // + eversion-abduction-dorsiflexion.
        (F::SubtalarAngle, FootType::Normal) => (
            &[0.0, 0.12, 0.25, 0.40, 0.55, 0.70, 0.85, 1.0],
            &[-3.0, 2.0, 4.0, 3.5, 2.0, -1.0, -4.5, -6.5],
        ),
        (F::SubtalarAngle, FootType::Flat) => (
            &[0.0, 0.12, 0.25, 0.40, 0.55, 0.70, 0.85, 1.0],
            &[-1.0, 4.5, 7.0, 7.0, 6.0, 3.5, 0.0, -3.0],
        ),
        // + supination.
        (F::MidtarsalAp, FootType::Normal) => (
            &[0.0, 0.15, 0.40, 0.60, 0.80, 1.0],
            &[1.0, -2.0, -3.0, -2.0, 1.0, 4.0],
        ),
        (F::MidtarsalAp, FootType::Flat) => (
            &[0.0, 0.15, 0.40, 0.60, 0.80, 1.0],
            &[0.0, -4.0, -6.0, -5.5, -2.5, 1.0],
        ),
        (F::MidtarsalOblique, FootType::Normal) => (
            &[0.0, 0.15, 0.40, 0.60, 0.80, 1.0],
            &[1.0, -2.0, -3.5, -3.0, 0.0, 4.0],
        ),
        (F::MidtarsalOblique, FootType::Flat) => (
            &[0.0, 0.15, 0.40, 0.60, 0.80, 1.0],
            &[0.0, -4.0, -6.5, -6.0, -3.0, 1.0],
        ),
        // + plantarflexion-eversion.
        (F::TmtRay1, FootType::Normal) => (
            &[0.0, 0.15, 0.40, 0.60, 0.80, 1.0],
            &[0.0, -2.0, -3.0, -3.0, 0.0, 5.0],
        ),
        (F::TmtRay1, FootType::Flat) => (
            &[0.0, 0.15, 0.40, 0.60, 0.80, 1.0],
            &[0.0, -3.0, -5.0, -5.0, -2.0, 2.0],
        ),
        // + dorsiflexion-eversion-abduction.
        (F::TmtRay5, _) => (&[0.0, 0.20, 0.50, 0.80, 1.0], &[0.0, 1.0, 2.0, 1.0, -1.0]),
        // Base MTP dorsiflexion on top of what keeps the toes flat (see `motion_at`).
        (F::MtpFlexion, _) => (&[0.0, 0.13, 0.50, 1.0], &[12.0, 1.0, 0.0, 3.0]),
        (F::MtpAbduction, _) => (&[0.0, 0.30, 0.70, 1.0], &[0.0, 1.0, 1.0, 0.0]),
        // Shank coordinates are not drawn from curves.
        _ => (&[0.0, 1.0], &[0.0, 0.0]),
    }
}

impl GaitParams {
    /// Draws a trial: stance U(0.60, 0.70) s; contact 0.10-0.16 s into the
    /// recording, 0.15-0.20 s after toe off; foot flat N(0.13, 0.015), heel
    /// off N(0.50, 0.03) of stance (Perry & Burnfield 2010: foot flat ~12 %,
    /// heel rise ~50 % of stance); foot-floor angle at contact N(18, 2.5)
    /// deg and at toe off N(-45, 3) deg; force peaks N(1.15, 0.03) and
    /// N(1.12, 0.03) BW, trough N(0.78, 0.03) BW; every knot value of the foot
    /// curves N(0, 1) deg plus a trial offset N(0, 1.5) deg per coordinate
    /// (trial-to-trial SDs of a few degrees, Leardini 2007); placement on the
    /// plate: heel pad at x U(0.09, 0.13) m, centre line at z U(0.14, 0.18) m
    /// (the 0.488 x 0.325 m plate of docs/method.md 2).
    pub fn draw(rng: &mut impl Rng, subject: &SubjectParams) -> Result<GaitParams, SynthError> {
        let mut draws = [0.0; 12];
        for d in &mut draws {
            *d = normal(rng);
        }
        let contact_s = 0.10 + 0.06 * rng.random::<f64>();
        let stance_s = 0.60 + 0.10 * rng.random::<f64>();
        let after_s = 0.15 + 0.05 * rng.random::<f64>();
        let heel_x_m = 0.09 + 0.04 * rng.random::<f64>();
        let foot_z_m = 0.14 + 0.04 * rng.random::<f64>();
        let foot_flat = (0.13 + 0.015 * draws[0]).clamp(0.09, 0.17);
        let heel_off = (0.50 + 0.03 * draws[1]).clamp(0.42, 0.58);
        let pitch_contact = 18.0 + 2.5 * draws[2];
        let pitch_toe_off = -45.0 + 3.0 * draws[3];
        let p1 = 1.15 + 0.03 * draws[4];
        let valley = 0.78 + 0.03 * draws[5];
        let p2 = 1.12 + 0.03 * draws[6];
        let pitch_late = -18.0 + 2.0 * draws[7];
        let mid = 0.5 * (foot_flat + heel_off);
        let pitch = Curve::new(
            vec![0.0, foot_flat, mid, heel_off, 0.80, 1.0],
            vec![pitch_contact, 0.0, 0.0, -1.5, pitch_late, pitch_toe_off],
        )?;
        let force_bw = Curve::new(
            vec![0.0, 0.03, 0.10, 0.24, 0.50, 0.77, 0.91, 0.97, 1.0],
            vec![0.0, 0.35, 0.85, p1, valley, p2, 0.80, 0.30, 0.0],
        )?;
        // Shear: fixed population shapes, no draw (module docs, step 5).
        let shear_ap_bw = Curve::new(
            vec![0.0, 0.04, 0.16, 0.30, 0.52, 0.70, 0.84, 0.95, 1.0],
            vec![0.0, -0.06, -0.18, -0.11, 0.0, 0.10, 0.21, 0.08, 0.0],
        )?;
        let shear_medial_bw = Curve::new(
            vec![0.0, 0.04, 0.10, 0.25, 0.50, 0.75, 0.90, 1.0],
            vec![0.0, -0.02, 0.03, 0.055, 0.04, 0.055, 0.03, 0.0],
        )?;
        let mut foot_coords = Vec::with_capacity(8);
        for (i, c) in FootCoord::FOOT.iter().enumerate() {
            let (s, v) = foot_knots(*c, subject.foot);
            let offset = subject
                .coordinate_offsets_deg
                .get(i)
                .copied()
                .unwrap_or(0.0)
                + 1.5 * normal(rng);
            let v: Vec<f64> = v.iter().map(|x| x + offset + normal(rng)).collect();
            foot_coords.push(Curve::new(s.to_vec(), v)?);
        }
        Ok(GaitParams {
            contact_s,
            stance_s,
            after_s,
            foot_flat,
            heel_off,
            heel_x_m,
            foot_z_m,
            pitch,
            force_bw,
            shear_ap_bw,
            shear_medial_bw,
            foot_coords,
            body_weight_n: subject.body_mass_kg * STANDARD_GRAVITY,
            foot_progression_deg: subject.foot_progression_deg + 1.5 * draws[8],
            heel_roll_per_subtalar: 0.4,
            approach_velocity_mps: [0.4, -0.25],
            departure_velocity_mps: [0.8, 0.3],
        })
    }

    /// Toe off on the marker clock, s.
    pub fn toe_off_s(&self) -> f64 {
        self.contact_s + self.stance_s
    }

    /// Recording length, s.
    pub fn duration_s(&self) -> f64 {
        self.toe_off_s() + self.after_s
    }
}

/// A pad attached to a body of the side's model (centre in the body frame).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct AttachedPad {
    body: crate::model::BodyId,
    centre_in_body: Point3<f64>,
    semi_axes: [f64; 3],
    stiffness: f64,
}

/// Everything needed to evaluate the motion at any time.
pub(crate) struct Motion<'a> {
    right: Model,
    side_model: &'a Model,
    params: &'a GaitParams,
    mirror: bool,
    ws_right: KinematicsWorkspace,
    ws_side: KinematicsWorkspace,
    calcaneus: crate::model::BodyId,
    toes: crate::model::BodyId,
    shank: crate::model::BodyId,
    pads: Vec<AttachedPad>,
    placed: Vec<PlacedPad>,
    heel_pivot_in_calc: Point3<f64>,
    forefoot: crate::model::BodyId,
    /// Centre of the metatarsal-heads pad in the forefoot frame.
    mt_pad_in_forefoot: Point3<f64>,
    /// Elevation of heel pad centre -> metatarsal pad centre in the
    /// calcaneus frame at neutral foot coordinates, rad.
    neutral_tripod_elevation: f64,
    /// Centre of the hallux pad in the toes frame.
    hallux_pad_in_toes: Point3<f64>,
    /// Lab elevation of metatarsal pad -> hallux pad at the neutral pose, rad.
    neutral_toe_elevation: f64,
    heel_pivot_world: Point3<f64>,
    mtp_pivot_world: Point3<f64>,
}

/// The instantaneous state the writers need.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct State {
    /// The 14 coordinates of the side's model, rad / m.
    pub q: [f64; 14],
    /// Vertical force carried by the sole, N.
    pub force_n: f64,
    /// Its centre of pressure on the ground, lab (x, z), m; None unloaded.
    pub cop_xz: Option<[f64; 2]>,
    /// Shear on the foot, lab (x, z), N (module docs, step 5); zero unloaded.
    pub shear_n: [f64; 2],
}

/// Lab z component of the built-in MTP flexion axis (builtin_foot.json):
/// dorsiflexion per unit MTP angle about lab z, near neutral.
const MTP_AXIS_Z: f64 = 0.958;

/// Elevation of a lab vector above the horizontal, rad.
fn elevation(v: &Vector3<f64>) -> f64 {
    v.y.atan2((v.x * v.x + v.z * v.z).sqrt())
}

fn mirror_point(p: Point3<f64>) -> Point3<f64> {
    Point3::new(p.x, p.y, -p.z)
}

impl<'a> Motion<'a> {
    /// Prepares the motion for `side_model` (the built-in model of the
    /// trial's side) and `pads` (right-foot definitions).
    pub(crate) fn new(
        side_model: &'a Model,
        side: Side,
        params: &'a GaitParams,
        pads: &[SolePad],
    ) -> Result<Motion<'a>, SynthError> {
        let right = crate::model::try_builtin().map_err(|e| SynthError::Model(e.to_string()))?;
        let mirror = side == Side::L;
        let find = |m: &Model, name: &str| {
            m.body_id(name)
                .ok_or_else(|| SynthError::Model(format!("no body {name}")))
        };
        let calcaneus = find(&right, "calcaneus")?;
        let toes = find(&right, "toes")?;
        let shank = find(&right, "shank")?;
        check_ground_joint(&right)?;
        let mut ws_right = KinematicsWorkspace::new(&right);
        let mut ws_side = KinematicsWorkspace::new(side_model);
        ws_right.update(&right, &[0.0; 14])?;
        ws_side.update(side_model, &[0.0; 14])?;
        // Pads in their bodies' frames of the side's model.
        let mut attached = Vec::with_capacity(pads.len());
        for p in pads {
            let b = find(side_model, p.body)?;
            let c = Point3::from(p.centre_at_neutral_m);
            let c = if mirror { mirror_point(c) } else { c };
            let centre_in_body = ws_side.body_to_world(b)?.inverse_transform_point(&c);
            attached.push(AttachedPad {
                body: b,
                centre_in_body,
                semi_axes: p.semi_axes_m,
                stiffness: p.stiffness_pa_per_m,
            });
        }
        let heel = pads
            .iter()
            .find(|p| p.name == "heel")
            .ok_or_else(|| SynthError::Model("sole without heel pad".into()))?;
        let calc0 = *ws_right.body_to_world(calcaneus)?;
        let heel_pivot_in_calc =
            calc0.inverse_transform_point(&Point3::from(heel.centre_at_neutral_m));
        let calc_height = calc0.translation.vector.y;
        let forefoot = find(&right, "forefoot")?;
        let mt = pads
            .iter()
            .find(|p| p.name == "metatarsal_heads_2_3")
            .ok_or_else(|| SynthError::Model("sole without metatarsal pad".into()))?;
        let mt_pad_in_forefoot = ws_right
            .body_to_world(forefoot)?
            .inverse_transform_point(&Point3::from(mt.centre_at_neutral_m));
        let v0 = calc0.inverse_transform_point(&Point3::from(mt.centre_at_neutral_m))
            - heel_pivot_in_calc;
        let neutral_tripod_elevation = v0.y.atan2(v0.x);
        let hallux = pads
            .iter()
            .find(|p| p.name == "hallux")
            .ok_or_else(|| SynthError::Model("sole without hallux pad".into()))?;
        let hallux_pad_in_toes = ws_right
            .body_to_world(toes)?
            .inverse_transform_point(&Point3::from(hallux.centre_at_neutral_m));
        let neutral_toe_elevation = elevation(
            &(Vector3::from(hallux.centre_at_neutral_m) - Vector3::from(mt.centre_at_neutral_m)),
        );
        let mut m = Motion {
            right,
            side_model,
            params,
            mirror,
            ws_right,
            ws_side,
            calcaneus,
            toes,
            shank,
            pads: attached,
            placed: Vec::with_capacity(pads.len()),
            heel_pivot_in_calc,
            forefoot,
            mt_pad_in_forefoot,
            neutral_tripod_elevation,
            hallux_pad_in_toes,
            neutral_toe_elevation,
            heel_pivot_world: Point3::origin(),
            mtp_pivot_world: Point3::origin(),
        };
        // Fixed pivots: the heel pad centre where the foot lands; the MTP
        // centre where it is at foot flat (so both rockers meet continuously).
        let ff = params.foot_flat;
        let z_canon = if mirror {
            -params.foot_z_m
        } else {
            params.foot_z_m
        };
        let heading = m.heading();
        let f_ff = m.foot_q(ff);
        let r_ff = m.calc_rotation(ff, &f_ff)?;
        let calc_ref_origin = Point3::new(0.0, calc_height, 0.0);
        // Heel pivot at the chosen plate place and at its neutral height.
        let hp =
            Rotation3::from_axis_angle(&Vector3::y_axis(), heading) * m.heel_pivot_in_calc.coords;
        m.heel_pivot_world = Point3::new(params.heel_x_m, calc_ref_origin.y + hp.y, z_canon);
        let mtp_in_calc = m.mtp_in_calc(&m.foot_q(ff))?;
        m.mtp_pivot_world = m.heel_pivot_world + r_ff * (mtp_in_calc - m.heel_pivot_in_calc);
        Ok(m)
    }

    /// Heading of the canonical right foot: toe out turns the forefoot
    /// laterally (+z), a negative rotation about lab y.
    fn heading(&self) -> f64 {
        -self.params.foot_progression_deg.to_radians()
    }

    /// The 8 foot coordinates at stance fraction `s`, rad (MTP including the
    /// toes-flat part).
    fn foot_q(&self, s: f64) -> [f64; 8] {
        let mut f = [0.0; 8];
        for (i, c) in self.params.foot_coords.iter().enumerate().take(8) {
            f[i] = c.at(s).to_radians();
        }
        f
    }

    /// Calcaneus rotation in the canonical (right) lab: heading about y,
    /// pitch about the turned z, roll (eversion from the subtalar angle) about x.
    /// The pitch is the curve's plus the tripod correction: the rotation
    /// that brings the heel and metatarsal pads back to their neutral
    /// relative height when the midfoot and forefoot coordinates move, so
    /// that "foot flat" puts heel and forefoot on the ground together.
    fn calc_rotation(&mut self, s: f64, f: &[f64; 8]) -> Result<Matrix3<f64>, SynthError> {
        let mut q = [0.0; 14];
        q[6..].copy_from_slice(f);
        self.ws_right.update(&self.right, &q)?;
        let calc = *self.ws_right.body_to_world(self.calcaneus)?;
        let mt = self.ws_right.body_to_world(self.forefoot)? * self.mt_pad_in_forefoot;
        let v = calc.inverse_transform_point(&mt) - self.heel_pivot_in_calc;
        let tripod = self.neutral_tripod_elevation - v.y.atan2(v.x);
        let pitch = self.params.pitch.at(s).to_radians() + tripod;
        // Right heel eversion (sole turning lateral) is a negative rotation about +x.
        let roll = -self.params.heel_roll_per_subtalar * f[1];
        Ok(
            (Rotation3::from_axis_angle(&Vector3::y_axis(), self.heading())
                * Rotation3::from_axis_angle(&Vector3::z_axis(), pitch)
                * Rotation3::from_axis_angle(&Vector3::x_axis(), roll))
            .into_inner(),
        )
    }

    /// MTP centre in the calcaneus frame at foot coordinates `f`.
    fn mtp_in_calc(&mut self, f: &[f64; 8]) -> Result<Point3<f64>, SynthError> {
        let mut q = [0.0; 14];
        q[6..].copy_from_slice(f);
        self.ws_right.update(&self.right, &q)?;
        let calc = *self.ws_right.body_to_world(self.calcaneus)?;
        let toes = self.ws_right.body_to_world(self.toes)?;
        Ok(calc.inverse_transform_point(&Point3::from(toes.translation.vector)))
    }

    /// Canonical (right-foot) coordinates at stance fraction `s` in [0, 1],
    /// before the vertical placement.
    fn canonical_q(&mut self, s: f64) -> Result<[f64; 14], SynthError> {
        let mut f = self.foot_q(s);
        let r = self.calc_rotation(s, &f)?;
        let mut q = [0.0; 14];
        // Toes kept on the floor: dorsiflex the MTP as far as needed to keep
        // the hallux pad no lower (relative to the metatarsal pad) than at
        // the neutral pose; two fixed-point passes (the MTP axis is oblique).
        for _ in 0..2 {
            q[6..].copy_from_slice(&f);
            self.ws_right.update(&self.right, &q)?;
            let calc0 = *self.ws_right.body_to_world(self.calcaneus)?;
            let mt = self.ws_right.body_to_world(self.forefoot)? * self.mt_pad_in_forefoot;
            let hx = self.ws_right.body_to_world(self.toes)? * self.hallux_pad_in_toes;
            let v = r * (calc0.rotation.inverse() * (hx - mt));
            let dip = self.neutral_toe_elevation - elevation(&v);
            if dip > 0.0 {
                f[6] += dip / MTP_AXIS_Z;
            }
        }
        q[6..].copy_from_slice(&f);
        self.ws_right.update(&self.right, &q)?;
        let calc0 = *self.ws_right.body_to_world(self.calcaneus)?;
        let shank0 = *self.ws_right.body_to_world(self.shank)?;
        let toes0 = *self.ws_right.body_to_world(self.toes)?;
        let origin = if s < self.params.foot_flat {
            self.heel_pivot_world - r * self.heel_pivot_in_calc.coords
        } else {
            let mtp = calc0.inverse_transform_point(&Point3::from(toes0.translation.vector));
            self.mtp_pivot_world - r * mtp.coords
        };
        let rot = UnitQuaternion::from_matrix(&r);
        let calc = Isometry3::from_parts(Translation3::from(origin.coords), rot);
        let shank = calc * calc0.inverse() * shank0;
        // Ground joint: frame_in_parent * [R | p] * frame_in_child^-1 (checked axes).
        let j = self
            .right
            .joints()
            .first()
            .ok_or_else(|| SynthError::Model("no ground joint".into()))?;
        let x = j.frame_in_parent.inverse() * shank * j.frame_in_child;
        let (a, b, c) = cardan_zxy_from_rotation(x.rotation.to_rotation_matrix().matrix());
        q[0] = a;
        q[1] = b;
        q[2] = c;
        q[3] = x.translation.vector.x;
        q[4] = x.translation.vector.y;
        q[5] = x.translation.vector.z;
        Ok(q)
    }

    /// Places the pads of the side's model at `q` (lab).
    fn place_pads(&mut self, q: &[f64; 14]) -> Result<(), SynthError> {
        self.ws_side.update(self.side_model, q)?;
        self.placed.clear();
        for p in &self.pads {
            let pose = self.ws_side.body_to_world(p.body)?;
            let c = pose * p.centre_in_body;
            let rot = pose.rotation.to_rotation_matrix().into_inner();
            self.placed
                .push(PlacedPad::new(c, &rot, p.semi_axes, p.stiffness));
        }
        Ok(())
    }

    /// The state at marker-clock time `t` (s); pads left placed for
    /// [`Motion::placed`].
    pub(crate) fn state_at(&mut self, t: f64) -> Result<State, SynthError> {
        let p = self.params;
        let s_raw = (t - p.contact_s) / p.stance_s;
        let s = s_raw.clamp(0.0, 1.0);
        let mut q = self.canonical_q(s)?;
        if self.mirror {
            q[5] = -q[5];
        }
        self.place_pads(&q)?;
        let target = if s_raw > 0.0 && s_raw < 1.0 {
            p.force_bw.at(s) * p.body_weight_n
        } else {
            0.0
        };
        let lift = lift_for_force(&self.placed, target).ok_or(SynthError::ForceNotReached {
            t_s: t,
            target_n: target,
        })?;
        q[4] += lift;
        // Swing before contact / after toe off: translate the held pose.
        if s_raw < 0.0 {
            let tau = p.contact_s - t;
            q[3] -= p.approach_velocity_mps[0] * tau;
            q[4] -= p.approach_velocity_mps[1] * tau;
        } else if s_raw > 1.0 {
            let tau = t - p.toe_off_s();
            q[3] += p.departure_velocity_mps[0] * tau;
            q[4] += p.departure_velocity_mps[1] * tau;
        }
        self.place_pads(&q)?;
        let force_n = total_force(&self.placed, 0.0);
        let cop_xz = (force_n > 0.0).then(|| {
            let mut acc = [0.0; 2];
            for pad in &self.placed {
                let f = pad.force(0.0);
                let c = pad.cap_centroid_xz(0.0);
                acc[0] += f * c[0];
                acc[1] += f * c[1];
            }
            [acc[0] / force_n, acc[1] / force_n]
        });
        let shear_n = if s_raw > 0.0 && s_raw < 1.0 && force_n > 0.0 {
            let medial = p.shear_medial_bw.at(s) * p.body_weight_n;
            // Medial: lab -z on a right foot, +z on the mirrored left one.
            [p.shear_ap_bw.at(s) * p.body_weight_n, if self.mirror { medial } else { -medial }]
        } else {
            [0.0, 0.0]
        };
        Ok(State { q, force_n, cop_xz, shear_n })
    }

    /// The pads as placed by the last [`Motion::state_at`].
    pub(crate) fn placed(&self) -> &[PlacedPad] {
        &self.placed
    }

    /// The side model's workspace after the last [`Motion::state_at`].
    pub(crate) fn side_workspace(&self) -> &KinematicsWorkspace {
        &self.ws_side
    }
}

/// The ground joint must be the built-in one: rotations about z, x, y
/// (body-fixed), translations along lab x, y, z, one coordinate each in q
/// order 0..6 with unit scale.
fn check_ground_joint(m: &Model) -> Result<(), SynthError> {
    let j = m
        .joints()
        .first()
        .ok_or_else(|| SynthError::Model("no ground joint".into()))?;
    let want_rot = [Vector3::z(), Vector3::x(), Vector3::y()];
    let want_tr = [Vector3::x(), Vector3::y(), Vector3::z()];
    let ok = j.parent.is_none()
        && j.rotations.len() == 3
        && j.translations.len() == 3
        && j.rotations
            .iter()
            .zip(want_rot)
            .enumerate()
            .all(|(i, (a, w))| {
                (a.axis.into_inner() - w).norm() < 1e-12
                    && a.coord.map(|c| c.0) == Some(i)
                    && a.scale == 1.0
                    && a.offset == 0.0
            })
        && j.translations
            .iter()
            .zip(want_tr)
            .enumerate()
            .all(|(i, (a, w))| {
                (a.axis.into_inner() - w).norm() < 1e-12
                    && a.coord.map(|c| c.0) == Some(i + 3)
                    && a.scale == 1.0
                    && a.offset == 0.0
            });
    if ok {
        Ok(())
    } else {
        Err(SynthError::Model(
            "the ground joint is not the built-in z-x-y / x-y-z CustomJoint".into(),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pchip_interpolates_knots_and_stays_monotone() {
        let c = Curve::new(vec![0.0, 0.2, 0.5, 1.0], vec![10.0, 0.0, 0.0, -40.0]).unwrap();
        assert_eq!(c.at(0.0), 10.0);
        assert_eq!(c.at(0.2), 0.0);
        assert_eq!(c.at(1.0), -40.0);
        let mut prev = f64::INFINITY;
        for i in 0..=1000 {
            let v = c.at(i as f64 / 1000.0);
            assert!(v <= prev + 1e-12, "not monotone at {i}");
            prev = v;
        }
        // Flat between equal knots (no overshoot).
        assert!(c.at(0.35).abs() < 1e-12);
    }

    #[test]
    fn shear_has_the_published_shape_and_stays_within_walking_friction() {
        use rand::SeedableRng;
        let subject = SubjectParams::draw(&mut rand::rngs::StdRng::seed_from_u64(3), Side::R, FootType::Normal);
        let p = GaitParams::draw(&mut rand::rngs::StdRng::seed_from_u64(5), &subject).unwrap();
        let n = 10_000;
        let (mut braking, mut propulsion, mut min_ap, mut max_ap, mut max_ml) = (0.0, 0.0, 0.0f64, 0.0f64, 0.0f64);
        let mut zero_cross = None;
        for i in 0..=n {
            let s = i as f64 / n as f64;
            let (ap, ml, fy) = (p.shear_ap_bw.at(s), p.shear_medial_bw.at(s), p.force_bw.at(s));
            if ap < 0.0 { braking -= ap / n as f64 } else { propulsion += ap / n as f64 }
            if zero_cross.is_none() && s > 0.2 && ap >= 0.0 { zero_cross = Some(s) }
            min_ap = min_ap.min(ap);
            max_ap = max_ap.max(ap);
            max_ml = max_ml.max(ml);
            if (0.01..=0.99).contains(&s) {
                let ratio = ap.hypot(ml) / fy;
                assert!(ratio < 0.25, "utilised friction {ratio} at {s}");
            }
        }
        // Peaks ~0.15-0.25 BW, braking first, zero crossing near mid stance.
        assert!((-0.25..=-0.15).contains(&min_ap) && (0.15..=0.25).contains(&max_ap), "{min_ap} {max_ap}");
        assert!((0.45..=0.6).contains(&zero_cross.unwrap()), "{zero_cross:?}");
        // Steady speed: net AP impulse about zero.
        assert!((braking - propulsion).abs() < 0.05 * braking, "{braking} {propulsion}");
        assert!((0.04..=0.07).contains(&max_ml), "{max_ml}");
        assert_eq!(p.shear_ap_bw.at(-0.1), 0.0);
        assert_eq!(p.shear_ap_bw.at(1.1), 0.0);
    }

    #[test]
    fn bad_knots_are_an_error() {
        assert!(Curve::new(vec![0.0, 0.0], vec![1.0, 2.0]).is_err());
        assert!(Curve::new(vec![0.0], vec![1.0]).is_err());
        assert!(Curve::new(vec![0.0, 1.0], vec![1.0, f64::NAN]).is_err());
    }
}
