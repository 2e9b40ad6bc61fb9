//! The standing motion of a static trial ([`super::generate_static`]): the
//! patient stands still on the plate, one foot on it, for the patient
//! calibration (docs/method.md 4, "Calibration from a static trial").
//!
//! # How the standing motion is built
//!
//! It is written in the walking motion's own form ([`GaitParams`]), so that
//! [`super::gait`]'s machinery places it: the closed-chain shank, the
//! toes kept on the floor, and the vertical placement of the foot into the
//! generator's sole under the target force (step 4 there). What differs:
//!
//! 1. **One "stance" over the whole recording**: contact
//!    [`LEAD_S`] before the first frame, toe off [`LEAD_S`] after the last,
//!    so every frame is loaded; no swing.
//! 2. **Foot flat, still**: the calcaneus pitch to the floor is 0 (plus the
//!    tripod correction of [`super::gait`]: heel and metatarsal pads at
//!    their neutral relative height) with a small sway (below
//!    [`StaticOptions::pitch_sway_deg`]), about the MTP centre, which stays
//!    fixed in the lab: the foot rocks a fraction of a degree and never
//!    slides. The foot coordinates are the subject's standing pose, its
//!    [`super::SubjectParams::coordinate_offsets_deg`] (no trial spread),
//!    and the heading is the subject's foot progression angle.
//! 3. **Postural sway of the shank**: the ankle and subtalar angles sway
//!    about the subject's offsets (below [`StaticOptions::ankle_sway_deg`]
//!    and [`StaticOptions::subtalar_sway_deg`]); these are proximal to the
//!    calcaneus, so the shank tilts (with the pitch sway, under 1 deg) while
//!    the foot stays put.
//! 4. **Load**: about half the body weight, its mean drawn in
//!    [`StaticOptions::load_bw`] per trial, varying by at most
//!    [`StaticOptions::force_sway`] (relative) about it.
//! 5. **Place**: the footprint's centre (heel pad centre + 0.09 m along the
//!    foot, the middle of heel-to-hallux) at the plate's centre within
//!    +-15 mm along and +-10 mm across.
//!
//! Every sway is a monotone cubic curve through knots
//! [`StaticOptions::sway_knot_spacing_s`] apart (a slow sway, ~1-2 Hz at
//! most; quiet standing sways mostly below 1 Hz, Winter DA (1995) Gait
//! Posture 3:193-214), knot values `amplitude * clamp(N(0, 1) / 2, -1, 1)`,
//! so no value leaves its bound (the curve does not overshoot its knots).
//!
//! Known limits: one foot on the plate carries its share of the weight, the
//! other is not modelled; the sway is independent noise per coordinate, not
//! an inverted-pendulum model of balance, so the centre of pressure moves by
//! what the small pitch sway shifts between heel and forefoot (a few mm),
//! not by a balance strategy; no shear (the GRF's horizontal force is 0).

use rand::Rng;
use rand_distr::StandardNormal;
use serde::Serialize;

use super::gait::{Curve, GaitParams, SubjectParams, STANDARD_GRAVITY};
use super::SynthError;

/// Contact before the first frame and toe off after the last, s (module docs, step 1).
pub const LEAD_S: f64 = 0.05;

/// Footprint centre from the heel pad's centre along the foot, m (the
/// generator's sole spans ~ -0.04 to +0.22 m from it, heel to hallux).
const FOOTPRINT_CENTRE_FROM_HEEL_M: f64 = 0.09;

/// Options of a static standing trial (module docs).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StaticOptions {
    /// Recording length, s; default 1.5.
    pub duration_s: f64,
    /// Range of the mean vertical force, body weights (drawn uniformly per
    /// trial); default 0.45-0.55 (standing on both feet, one on the plate).
    pub load_bw: [f64; 2],
    /// Largest relative deviation of the force from its mean; default 0.04.
    pub force_sway: f64,
    /// Largest ankle sway about the subject's offset, deg; default 0.5.
    pub ankle_sway_deg: f64,
    /// Largest subtalar sway, deg; default 0.25.
    pub subtalar_sway_deg: f64,
    /// Largest pitch sway of the foot (rocking about the MTP centre), deg; default 0.2.
    pub pitch_sway_deg: f64,
    /// Spacing of the sway knots, s; default 0.25.
    pub sway_knot_spacing_s: f64,
    /// Skin-artefact amplitude range, mm (replaces the trial's
    /// `noise.artefact_mm`: standing still moves the skin less); default 1-2 mm.
    pub artefact_mm: [f64; 2],
}

impl Default for StaticOptions {
    fn default() -> Self {
        StaticOptions {
            duration_s: 1.5,
            load_bw: [0.45, 0.55],
            force_sway: 0.04,
            ankle_sway_deg: 0.5,
            subtalar_sway_deg: 0.25,
            pitch_sway_deg: 0.2,
            sway_knot_spacing_s: 0.25,
            artefact_mm: [1.0, 2.0],
        }
    }
}

impl StaticOptions {
    pub(crate) fn validate(&self) -> Result<(), SynthError> {
        let bad = |what: &str, value: String| {
            Err(SynthError::InvalidOption {
                what: format!("static.{what}"),
                value,
            })
        };
        for (what, v, lo, hi) in [
            ("duration_s", self.duration_s, 0.1, 60.0),
            ("force_sway", self.force_sway, 0.0, 0.5),
            ("ankle_sway_deg", self.ankle_sway_deg, 0.0, 10.0),
            ("subtalar_sway_deg", self.subtalar_sway_deg, 0.0, 10.0),
            ("pitch_sway_deg", self.pitch_sway_deg, 0.0, 5.0),
            ("sway_knot_spacing_s", self.sway_knot_spacing_s, 0.02, 60.0),
        ] {
            if !(v >= lo && v <= hi) {
                return bad(what, v.to_string());
            }
        }
        let [l0, l1] = self.load_bw;
        if !(l0 > 0.0 && l1 >= l0 && l1 <= 1.5) {
            return bad("load_bw", format!("{:?}", self.load_bw));
        }
        let [a0, a1] = self.artefact_mm;
        if !(a0 >= 0.0 && a1 >= a0 && a1 <= 50.0) {
            return bad("artefact_mm", format!("{:?}", self.artefact_mm));
        }
        Ok(())
    }
}

/// The standing truth of a static trial (`truth.json` key `standing`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StandingParams {
    /// The static options.
    pub options: StaticOptions,
    /// Mean vertical force, body weights (drawn in `options.load_bw`).
    pub load_bw: f64,
    /// The standing foot coordinates about which the ankle and subtalar
    /// sway, deg, [`crate::model::FootCoord::FOOT`] order: the subject's
    /// offsets (the MTP flexion is raised where needed to keep the toes on
    /// the floor, [`super::gait`] step 2).
    pub foot_deg: [f64; 8],
    /// Foot progression (toe out +), deg: the subject's.
    pub foot_progression_deg: f64,
    /// Where the footprint's centre was put on the plate, lab (x, z), m.
    pub footprint_centre_m: [f64; 2],
}

/// `n` knot values `base + amp * clamp(N(0, 1) / 2, -1, 1)`.
fn knot_values(rng: &mut impl Rng, n: usize, base: f64, amp: f64) -> Vec<f64> {
    (0..n)
        .map(|_| {
            let z: f64 = rng.sample(StandardNormal);
            base + amp * (0.5 * z).clamp(-1.0, 1.0)
        })
        .collect()
}

/// Draws the standing motion of a subject on a plate of `extent_m` (lab x, z), m.
pub(crate) fn draw(
    rng: &mut impl Rng,
    subject: &SubjectParams,
    st: &StaticOptions,
    extent_m: [f64; 2],
) -> Result<(GaitParams, StandingParams), SynthError> {
    let load_bw = st.load_bw[0] + (st.load_bw[1] - st.load_bw[0]) * rng.random::<f64>();
    let cx = 0.5 * extent_m[0] + 0.015 * (2.0 * rng.random::<f64>() - 1.0);
    let cz = 0.5 * extent_m[1] + 0.010 * (2.0 * rng.random::<f64>() - 1.0);
    let stance_s = st.duration_s + 2.0 * LEAD_S;
    let n = ((stance_s / st.sway_knot_spacing_s).ceil() as usize + 1).max(2);
    let knots: Vec<f64> = (0..n).map(|i| i as f64 / (n - 1) as f64).collect();
    let force = knot_values(rng, n, load_bw, load_bw * st.force_sway);
    let off = subject.coordinate_offsets_deg;
    let ankle = knot_values(rng, n, off[0], st.ankle_sway_deg);
    let subtalar = knot_values(rng, n, off[1], st.subtalar_sway_deg);
    let pitch = knot_values(rng, n, 0.0, st.pitch_sway_deg);
    let mut foot_coords = Vec::with_capacity(8);
    foot_coords.push(Curve::new(knots.clone(), ankle)?);
    foot_coords.push(Curve::new(knots.clone(), subtalar)?);
    for &o in off.iter().skip(2) {
        foot_coords.push(Curve::new(vec![0.0, 1.0], vec![o, o])?);
    }
    let zero = || Curve::new(vec![0.0, 1.0], vec![0.0, 0.0]);
    // The heel pad centre from the footprint's centre: back along the
    // heading (toe out turns the forefoot laterally: +z on a right foot,
    // -z on a left one, in the lab).
    let prog = subject.foot_progression_deg.to_radians();
    let lateral = match subject.side {
        crate::recording::Side::R => 1.0,
        crate::recording::Side::L => -1.0,
    };
    let heel_x_m = cx - FOOTPRINT_CENTRE_FROM_HEEL_M * prog.cos();
    let foot_z_m = cz - lateral * FOOTPRINT_CENTRE_FROM_HEEL_M * prog.sin();
    let params = GaitParams {
        contact_s: -LEAD_S,
        stance_s,
        after_s: 0.0,
        foot_flat: 0.0,
        heel_off: 1.0,
        heel_x_m,
        foot_z_m,
        pitch: Curve::new(knots.clone(), pitch)?,
        force_bw: Curve::new(knots, force)?,
        shear_ap_bw: zero()?,
        shear_medial_bw: zero()?,
        foot_coords,
        body_weight_n: subject.body_mass_kg * STANDARD_GRAVITY,
        foot_progression_deg: subject.foot_progression_deg,
        heel_roll_per_subtalar: 0.4,
        approach_velocity_mps: [0.0, 0.0],
        departure_velocity_mps: [0.0, 0.0],
    };
    let standing = StandingParams {
        options: st.clone(),
        load_bw,
        foot_deg: off,
        foot_progression_deg: subject.foot_progression_deg,
        footprint_centre_m: [cx, cz],
    };
    Ok((params, standing))
}
