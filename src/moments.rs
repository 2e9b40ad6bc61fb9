//! Joint moments from measured kinematics, ground reaction and plantar
//! pressure (docs/method.md section 7 "Joint moments"; thesis chapter 4.3).
//!
//! # Method
//!
//! 1. **Kinematics.** `q(t)` at the marker frames (uniform sampling, SI) is
//!    smoothed and differentiated by a Savitzky-Golay filter (Savitzky &
//!    Golay 1964, *Anal. Chem.* 36:1627): at every frame a cubic polynomial
//!    is fitted by least squares to the `2m + 1` frames around it and its
//!    value, first and second derivative are taken at that frame. Near the
//!    ends the window is shifted inwards (same cubic, evaluated off-centre),
//!    so no frame is dropped. `m = round(half_window_s / dt)`, at least 2
//!    (a cubic needs 5 points to be smoothed), default half window 25 ms
//!    (11 frames at 200 Hz: passes gait content up to ~25 Hz, the -3 dB point
//!    of a cubic 11-point filter, Schafer 2011 *IEEE Signal Process. Mag.*
//!    28:111). The weights are computed once; the per-frame loop only
//!    reads them.
//! 2. **Ground reaction.** The force plate with the largest vertical impulse
//!    over the frames is used (the foot of this stance); its force, free
//!    moment and COP are linearly interpolated at the marker times (zero
//!    outside its record).
//! 3. **Split over the foot (thesis 4.3).** At each marker frame the
//!    pressure field is linearly interpolated between the two bracketing
//!    pressure frames (frame time = `pressure_start_s` + file time,
//!    docs/conventions.md "Time"). For each region r of the mask (calcaneus,
//!    midfoot, forefoot, toes) the pressure force `P_r = sum p_i A` and the
//!    region's centre of pressure `c_r = sum p_i A x_i / P_r` (cell centres,
//!    plate frame) give the share `s_r = P_r / sum P`; the part
//!    `F_r = s_r F` (all three components, as in the thesis: "the ratio of
//!    the three components of each resultant GRF vector applied to each
//!    segment was the same as for the initial GRF vector") acts on body r at
//!    `c_r` registered to the lab through the plate pose
//!    ([`PlatePose::to_lab`], the plate surface). The free moment (about lab
//!    up) is split with the same shares, each part a pure moment on its
//!    body. So the total force is the measured one; its line of action is
//!    the pressure plate's, not the force plate's COP.
//!    Frames with force but no pressure (clock offsets, plate edges) fall
//!    back to the whole GRF at the force plate's COP on the body of the
//!    labelled cell nearest to it (counted in `warnings`).
//! 4. **Inverse dynamics.** `tau = M(q) qddot + b(q, qdot) - J^T F_ext`
//!    ([`DynamicsWorkspace::inverse_dynamics`], then
//!    [`DynamicsWorkspace::add_point_force`] and
//!    [`DynamicsWorkspace::add_body_moment`] with the sign flipped).
//!    The shank's six coordinates are prescribed: their generalised forces
//!    are the loads the rest of the body (knee) must supply to move the
//!    shank as measured; they are reported (not normalised) as
//!    `shank_generalized_forces`, with their peak magnitudes over stance.
//! 5. **Normalisation.** Foot moments divided by body mass (N m/kg); the
//!    stance (longest run of frames whose vertical GRF is at least the
//!    threshold, default 20 N, docs/method.md 2) is resampled to 101 points and
//!    averaged per phase P1-P4 ([`crate::outcomes`]).
//!
//! # Sign convention
//!
//! Every moment is the *internal* net joint moment: the moment the
//! proximal segment (muscles, ligaments, contact) exerts on the distal one,
//! about the joint coordinate's axis. It is reported in the positive sense
//! of the coordinate ([`crate::model`] coordinate table), except the ankle,
//! whose coordinate is + dorsiflexion and which is reported as a
//! **plantarflexion moment, positive** (Winter 1991's convention):
//!
//! | key | coordinate | positive moment |
//! |---|---|---|
//! | `ankle_plantarflexion` | `ankle_angle` (sign flipped) | plantarflexor |
//! | `subtalar` | `subtalar_angle` | eversion-abduction-dorsiflexion |
//! | `midtarsal_ap` | `midtarsal_ap` | supination (inversion-adduction-plantarflexion) |
//! | `midtarsal_oblique` | `midtarsal_oblique` | supination |
//! | `tmt_ray1` | `tmt_ray1` | plantarflexion-eversion of the first ray |
//! | `tmt_ray5` | `tmt_ray5` | dorsiflexion-eversion-abduction of the fifth ray |
//! | `mtp_flexion` | `mtp_flexion` | toe dorsiflexion |
//! | `mtp_abduction` | `mtp_abduction` | toe adduction |
//!
//! Left feet use the mirrored model, whose coordinates are anatomical, so
//! the signs above hold for both feet.
//!
//! # Known limits
//!
//! - The pressure plate gives only normal pressure: the shear of the GRF
//!   is split with the normal shares (the thesis' assumption).
//! - A body's part acts at one point (its region's COP); the moment of the
//!   pressure distribution within a region about that point is zero by
//!   construction, so it is exact for the normal force.
//! - Savitzky-Golay differentiation amplifies marker noise by roughly
//!   `1/(m^2 dt^2)` in `qddot`; the foot bodies are light (about 1 kg in
//!   total), so inertial terms are a few percent of the GRF terms.

//!
//! # Validation (tests/moments_*.rs)
//!
//! - Static, by hand: body weight (686.5 N for 70 kg) under the forefoot
//!   at COP (0.09, 0, 0.01) m, foot flat: ankle plantarflexion moment
//!   `W (0.193935 * 0.01 + 0.958776 * 0.09) / m = 0.865237 N m/kg`
//!   (lever arm about the malleolar axis); every foot axis for a 2:1
//!   heel/forefoot split; the foot's own weight; a plate turned by 180 deg.
//! - A cubic motion reproduces `M qddot + b` at its exact derivatives.
//! - Synthetic walking (crate::synth, right normal feet, true q, the
//!   generator's GRF with its published walking shear): peak ankle
//!   plantarflexion moment over seeds 1-10 1.20-1.32 N m/kg, mean 1.25, in
//!   the published 1.2-1.7 N m/kg (Winter 1991; Kadaba et al. 1989); seed 7
//!   1.197 N m/kg at 77 % stance, of which the push-off shear carries
//!   ~0.09 (1.11 without it). Values sit at the low end of the range
//!   because the unscaled built-in foot is short (its lever arm).
//! - A left foot gives its mirrored right foot's moments (within 0.5 %).

use std::collections::BTreeMap;

use nalgebra::{DMatrix, Point3, Vector3};
use serde::Serialize;

use crate::contact::PlatePose;
use crate::dynamics::{gravity_in_world, DynamicsError, DynamicsWorkspace};
use crate::model::{AxisKind, BodyId, FootCoord, Model};
use crate::outcomes::{normalise, phase_means, phases_map, STANCE_POINTS};
use crate::pressure::{Region, RegionMasks, DEFAULT_FORCE_THRESHOLD_N};
use crate::recording::{ForceRecording, PressureRecording};

/// Default Savitzky-Golay half window, s (module docs, step 1).
pub const DEFAULT_HALF_WINDOW_S: f64 = 0.025;

/// Relative tolerance on uniform frame spacing (1 %: a 200 Hz clock written
/// with microsecond time stamps passes; dropped frames do not).
const UNIFORM_TOLERANCE: f64 = 0.01;

/// What a positive value of each moment key means (module docs table),
/// repeated in every result's `positive_means`.
pub const POSITIVE_MEANS: [(&str, &str); 8] = [
    ("ankle_plantarflexion", "plantarflexor"),
    ("subtalar", "eversion-abduction-dorsiflexion"),
    (
        "midtarsal_ap",
        "supination (inversion-adduction-plantarflexion)",
    ),
    (
        "midtarsal_oblique",
        "supination (inversion-adduction-plantarflexion)",
    ),
    ("tmt_ray1", "first ray plantarflexion-eversion"),
    ("tmt_ray5", "fifth ray dorsiflexion-eversion-abduction"),
    ("mtp_flexion", "toe dorsiflexion"),
    ("mtp_abduction", "toe adduction"),
];

/// The foot moments reported, with the coordinate each is about and the
/// sign applied to the coordinate's generalised force (module docs table).
pub const FOOT_MOMENTS: [(&str, FootCoord, f64); 8] = [
    ("ankle_plantarflexion", FootCoord::AnkleAngle, -1.0),
    ("subtalar", FootCoord::SubtalarAngle, 1.0),
    ("midtarsal_ap", FootCoord::MidtarsalAp, 1.0),
    ("midtarsal_oblique", FootCoord::MidtarsalOblique, 1.0),
    ("tmt_ray1", FootCoord::TmtRay1, 1.0),
    ("tmt_ray5", FootCoord::TmtRay5, 1.0),
    ("mtp_flexion", FootCoord::MtpFlexion, 1.0),
    ("mtp_abduction", FootCoord::MtpAbduction, 1.0),
];

/// The shank's six prescribed coordinates.
const SHANK: [FootCoord; 6] = [
    FootCoord::ShankTilt,
    FootCoord::ShankList,
    FootCoord::ShankRotation,
    FootCoord::ShankTx,
    FootCoord::ShankTy,
    FootCoord::ShankTz,
];

/// Why joint moments could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MomentsError {
    /// Two inputs disagree in length.
    #[error("{what}: expected {expected} values, got {got}")]
    Length {
        /// Which input.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Length given.
        got: usize,
    },
    /// Too few frames to smooth and differentiate.
    #[error("{got} frames: at least {needed} are needed")]
    TooFewFrames {
        /// Frames given.
        got: usize,
        /// Frames needed.
        needed: usize,
    },
    /// The frames are not uniformly spaced (or not increasing).
    #[error("frame times are not uniform at frame {frame}")]
    NonUniformTimes {
        /// First frame whose spacing differs.
        frame: usize,
    },
    /// A value is NaN or infinite.
    #[error("{what} is not finite at frame {frame}")]
    NotFinite {
        /// Which input.
        what: &'static str,
        /// Frame (or sample) index.
        frame: usize,
    },
    /// The model lacks the standard coordinates or foot bodies.
    #[error("unsupported model: {0}")]
    UnsupportedModel(String),
    /// Body mass not positive and finite.
    #[error("body mass must be positive, got {0} kg")]
    InvalidBodyMass(f64),
    /// The plate pose is invalid.
    #[error("plate pose: {0}")]
    InvalidPlatePose(String),
    /// The force recording has no plate.
    #[error("the force recording has no plate")]
    NoForcePlate,
    /// Inverse dynamics refused the state.
    #[error("dynamics at frame {frame}: {source}")]
    Dynamics {
        /// Frame.
        frame: usize,
        /// The error.
        source: DynamicsError,
    },
    /// An input does not fit the model (e.g. a motion table without a coordinate).
    #[error("{file}: {message}")]
    Input {
        /// Which file.
        file: String,
        /// What is wrong.
        message: String,
    },
}

/// The pressure side of the input: the recording, its region masks (from
/// [`crate::pressure::analyse`] or uploaded), the plate pose and the time of
/// the first pressure frame on the marker clock, s.
#[derive(Debug, Clone, Copy)]
pub struct PressureInput<'a> {
    /// The pressure frames, Pa.
    pub recording: &'a PressureRecording,
    /// Per-cell regions (`rows * cols`).
    pub masks: &'a RegionMasks,
    /// Plate in the lab (docs/conventions.md "Plate pose").
    pub plate_pose: PlatePose,
    /// Marker-clock time of pressure file time 0, s (metadata, default 0).
    pub pressure_start_s: f64,
}

/// Options of [`joint_moments`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MomentOptions {
    /// Savitzky-Golay half window, s; default [`DEFAULT_HALF_WINDOW_S`].
    pub half_window_s: f64,
    /// Stance threshold on the vertical GRF, N; default 20 N
    /// ([`DEFAULT_FORCE_THRESHOLD_N`], docs/method.md 2).
    pub force_threshold_n: f64,
    /// Gravity in the lab, m/s^2; default [`gravity_in_world`] (9.80665 along -y).
    pub gravity_in_world: [f64; 3],
}

impl Default for MomentOptions {
    fn default() -> Self {
        let g = gravity_in_world();
        MomentOptions {
            half_window_s: DEFAULT_HALF_WINDOW_S,
            force_threshold_n: DEFAULT_FORCE_THRESHOLD_N,
            gravity_in_world: [g.x, g.y, g.z],
        }
    }
}

/// The stance used for the curves: marker frames, inclusive.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MomentStance {
    /// First frame with vertical GRF at or above the threshold.
    pub start_frame: usize,
    /// Last such frame (inclusive).
    pub end_frame: usize,
    /// Its time, s (marker clock).
    pub start_s: f64,
    /// Its time, s.
    pub end_s: f64,
}

/// Result of [`joint_moments`] (module docs for the method and signs).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct JointMoments {
    /// Body mass used for normalisation, kg.
    pub body_mass_kg: f64,
    /// Moment key -> what a positive value means (internal net joint
    /// moment of the proximal on the distal segment; module docs).
    pub positive_means: BTreeMap<String, String>,
    /// Marker-frame times, s.
    pub times_s: Vec<f64>,
    /// Per frame: moment key -> N m/kg.
    pub moments_nm_per_kg: BTreeMap<String, Vec<f64>>,
    /// Stance found from the vertical GRF; None when never loaded.
    pub stance: Option<MomentStance>,
    /// Moment key -> 101 points over stance, N m/kg.
    pub stance_curves_nm_per_kg: BTreeMap<String, Vec<f64>>,
    /// Moment key -> P1..P4 -> mean, N m/kg.
    pub phase_means_nm_per_kg: BTreeMap<String, BTreeMap<String, f64>>,
    /// Phase bounds, % stance.
    pub phases: BTreeMap<String, [usize; 2]>,
    /// Moment key -> [most negative, most positive] over stance, N m/kg.
    pub stance_extremes_nm_per_kg: BTreeMap<String, [f64; 2]>,
    /// Per frame: shank coordinate -> generalised force (N m about the
    /// rotations, N along the translations), not normalised.
    pub shank_generalized_forces: BTreeMap<String, Vec<f64>>,
    /// Shank coordinate -> largest magnitude over stance (N m or N).
    pub shank_peak_magnitude: BTreeMap<String, f64>,
    /// Per frame: region -> share of the GRF applied to its body (0..1).
    pub region_share: BTreeMap<String, Vec<f64>>,
    /// Per frame: the interpolated GRF, N, lab frame.
    pub grf_n: Vec<[f64; 3]>,
    /// Savitzky-Golay half window used, frames.
    pub half_window_frames: usize,
    /// Things the caller should know (fallbacks, dropped forces).
    pub warnings: Vec<String>,
}

fn region_name(r: Region) -> &'static str {
    match r {
        Region::Calcaneus => "calcaneus",
        Region::Midfoot => "midfoot",
        Region::Forefoot => "forefoot",
        Region::Toes => "toes",
    }
}

fn region_index(r: Region) -> usize {
    r.index()
}

/// Savitzky-Golay weights of a cubic over `w = 2m + 1` frames: for each
/// evaluation position `s` in the window (0..w) and derivative order
/// `d` in 0..3, `w` weights; layout `[(s * 3 + d) * w + i]`, in units of
/// frames (divide order d by `dt^d`).
///
/// Equation: `c = (V^T V)^-1 V^T y` with `V_ik = x_i^k`, `x_i = (i - m) / m`;
/// `y^(d)(x_s) = sum_k c_k d^d/dx^d x^k` and `dx/dframe = 1/m`.
fn savitzky_golay_weights(m: usize) -> Option<Vec<f64>> {
    let w = 2 * m + 1;
    let scale = m as f64;
    let v = DMatrix::from_fn(w, 4, |i, k| ((i as f64 - scale) / scale).powi(k as i32));
    let vtv = v.transpose() * &v;
    let inv = vtv.try_inverse()?;
    let p = inv * v.transpose(); // 4 x w
    let mut out = vec![0.0; w * 3 * w];
    for s in 0..w {
        let x = (s as f64 - scale) / scale;
        // d^d/dx^d of x^k at x, times (1/m)^d.
        let basis = [
            [1.0, x, x * x, x * x * x],
            [0.0, 1.0, 2.0 * x, 3.0 * x * x],
            [0.0, 0.0, 2.0, 6.0 * x],
        ];
        for (d, b) in basis.iter().enumerate() {
            let f = scale.powi(-(d as i32));
            for i in 0..w {
                let mut acc = 0.0;
                for (k, bk) in b.iter().enumerate() {
                    acc += bk * p[(k, i)];
                }
                out[(s * 3 + d) * w + i] = acc * f;
            }
        }
    }
    Some(out)
}

/// Per pressure frame and region: `[P, P x_row, P x_col]` (N, N m, N m).
fn region_sums(p: &PressureInput) -> Result<Vec<[[f64; 3]; 4]>, MomentsError> {
    let rec = p.recording;
    let g = &rec.grid;
    let cells = g.cell_count();
    if p.masks.regions.len() != cells {
        return Err(MomentsError::Length {
            what: "masks.regions",
            expected: cells,
            got: p.masks.regions.len(),
        });
    }
    let frames = rec.frame_count();
    if rec.frames_pa.len() != frames * cells {
        return Err(MomentsError::Length {
            what: "pressure frames",
            expected: frames * cells,
            got: rec.frames_pa.len(),
        });
    }
    let area = g.cell_area_m2();
    let mut out = vec![[[0.0; 3]; 4]; frames];
    for (k, sums) in out.iter_mut().enumerate() {
        let frame = &rec.frames_pa[k * cells..(k + 1) * cells];
        for (i, (&pa, region)) in frame.iter().zip(&p.masks.regions).enumerate() {
            let Some(r) = region else { continue };
            if !(pa.is_finite() && pa > 0.0) {
                continue;
            }
            let [x, z] = g.cell_centre_m(i / g.cols.max(1), i % g.cols.max(1));
            let f = pa * area;
            let s = &mut sums[region_index(*r)];
            s[0] += f;
            s[1] += f * x;
            s[2] += f * z;
        }
    }
    Ok(out)
}

/// The foot body of each region (calcaneus, midfoot, forefoot, toes).
fn region_bodies(model: &Model) -> Result<[BodyId; 4], MomentsError> {
    let fb = model
        .foot_bodies()
        .ok_or_else(|| MomentsError::UnsupportedModel("no foot bodies".into()))?;
    Ok([fb.calcaneus, fb.midfoot, fb.forefoot, fb.toes])
}

/// Joint moments of one trial (module docs: method, signs, limits).
///
/// - `q`: per marker frame, the model's coordinates (rad, m);
/// - `times_s`: the marker frames' times, s (uniform);
/// - `grf`: the force plates (marker clock), resampled here;
/// - `pressure`: recording, region masks, plate pose, pressure start;
/// - `body_mass_kg`: for the normalisation, kg.
pub fn joint_moments(
    model: &Model,
    q: &[Vec<f64>],
    times_s: &[f64],
    grf: &ForceRecording,
    pressure: &PressureInput,
    body_mass_kg: f64,
    opts: &MomentOptions,
) -> Result<JointMoments, MomentsError> {
    let (bodies, dt) = check_inputs(model, q, times_s, pressure, body_mass_kg, opts)?;
    let nc = model.coordinate_count();
    let n = times_s.len();
    let plate = choose_plate(grf, times_s)?;
    let p_sums = region_sums(pressure)?;
    let p_times = &pressure.recording.times_s;
    if p_times.iter().any(|t| !t.is_finite()) {
        return Err(MomentsError::NotFinite {
            what: "pressure times",
            frame: p_times.iter().position(|t| !t.is_finite()).unwrap_or(0),
        });
    }

    // ---- smoothing weights
    let m = ((opts.half_window_s / dt).round() as usize).clamp(2, (n - 1) / 2);
    let weights =
        savitzky_golay_weights(m).ok_or(MomentsError::TooFewFrames { got: n, needed: 5 })?;

    // ---- outputs, preallocated
    let mut per_coord = vec![vec![0.0; n]; nc];
    let mut share = vec![vec![0.0; n]; 4];
    let mut grf_n = vec![[0.0; 3]; n];
    let mut fallback_frames = 0usize;
    let mut dropped_frames = 0usize;

    let mut ws = DynamicsWorkspace::new(model);
    ws.set_gravity(Vector3::from(opts.gravity_in_world));
    let (mut qs, mut qd, mut qdd) = (vec![0.0; nc], vec![0.0; nc], vec![0.0; nc]);
    let (mut tau, mut ext) = (vec![0.0; nc], vec![0.0; nc]);
    let pose = pressure.plate_pose;

    for k in 0..n {
        smooth_at(q, &weights, m, k, dt, [&mut qs, &mut qd, &mut qdd]);
        ws.update(model, &qs, &qd)
            .map_err(|source| MomentsError::Dynamics { frame: k, source })?;
        ws.inverse_dynamics(model, &qdd, &mut tau)
            .map_err(|source| MomentsError::Dynamics { frame: k, source })?;

        // Ground reaction at this frame.
        let t = times_s[k];
        let (force, free_moment, cop) = grf_at(grf, plate, t);
        grf_n[k] = [force.x, force.y, force.z];
        ext.iter_mut().for_each(|e| *e = 0.0);
        if force.norm() > 0.0 {
            let parts = pressure_at(&p_sums, p_times, t - pressure.pressure_start_s);
            let total: f64 = parts.iter().map(|r| r[0]).sum();
            if total > 0.0 {
                for (r, part) in parts.iter().enumerate() {
                    if part[0] <= 0.0 {
                        continue;
                    }
                    let sr = part[0] / total;
                    share[r][k] = sr;
                    let at = pose.to_lab(part[1] / part[0], part[2] / part[0], 0.0);
                    ws.add_point_force(bodies[r], &Point3::from(at), &(force * sr), &mut ext);
                    ws.add_body_moment(
                        bodies[r],
                        &Vector3::new(0.0, free_moment * sr, 0.0),
                        &mut ext,
                    );
                }
            } else if let Some(cop) = cop {
                match nearest_region(pressure, &cop) {
                    Some(r) => {
                        fallback_frames += 1;
                        share[r][k] = 1.0;
                        ws.add_point_force(bodies[r], &Point3::from(cop), &force, &mut ext);
                        ws.add_body_moment(
                            bodies[r],
                            &Vector3::new(0.0, free_moment, 0.0),
                            &mut ext,
                        );
                    }
                    None => dropped_frames += 1,
                }
            } else {
                dropped_frames += 1;
            }
        }
        for c in 0..nc {
            per_coord[c][k] = tau[c] - ext[c];
        }
    }

    // Extreme inputs (e.g. coordinates of 1e200) overflow the dynamics.
    if let Some(frame) = (0..n).find(|&k| per_coord.iter().any(|c| !c[k].is_finite())) {
        return Err(MomentsError::NotFinite {
            what: "joint moments",
            frame,
        });
    }

    // ---- stance and outcomes
    let stance = find_stance(&grf_n, times_s, opts.force_threshold_n);
    let foot = foot_moment_curves(&per_coord, stance, body_mass_kg);
    let (shank_generalized_forces, shank_peak_magnitude) = shank_forces(&per_coord, stance);
    let region_share = Region::ALL
        .iter()
        .map(|r| (region_name(*r).to_string(), share[region_index(*r)].clone()))
        .collect();
    let mut warnings = Vec::new();
    if fallback_frames > 0 {
        warnings.push(format!(
            "{fallback_frames} frames had force but no pressure under the masks: the whole GRF was applied at the force plate's COP"
        ));
    }
    if dropped_frames > 0 {
        warnings.push(format!(
            "{dropped_frames} frames had force but neither pressure nor a force-plate COP: their GRF was left out"
        ));
    }
    if stance.is_none() {
        warnings.push("the vertical GRF never reaches the threshold: no stance curves".into());
    }
    Ok(JointMoments {
        body_mass_kg,
        positive_means: POSITIVE_MEANS
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect(),
        times_s: times_s.to_vec(),
        moments_nm_per_kg: foot.series,
        stance,
        stance_curves_nm_per_kg: foot.stance_curves,
        phase_means_nm_per_kg: foot.phase_means,
        phases: phases_map(),
        stance_extremes_nm_per_kg: foot.extremes,
        shank_generalized_forces,
        shank_peak_magnitude,
        region_share,
        grf_n,
        half_window_frames: m,
        warnings,
    })
}

/// The Savitzky-Golay smoothed coordinates, speeds and accelerations at
/// frame `k` (half window `m` frames, `weights` of
/// [`savitzky_golay_weights`], frame interval `dt` s) into `out`
/// (q, qdot, qddot): the window starts at `a = clamp(k - m, 0, n - 2m - 1)`
/// and `k` is its evaluation position `k - a`.
fn smooth_at(q: &[Vec<f64>], weights: &[f64], m: usize, k: usize, dt: f64, out: [&mut Vec<f64>; 3]) {
    let [qs, qd, qdd] = out;
    let (n, w) = (q.len(), 2 * m + 1);
    let a = k.saturating_sub(m).min(n - w);
    let s = k - a;
    for c in 0..qs.len() {
        let (mut v0, mut v1, mut v2) = (0.0, 0.0, 0.0);
        for i in 0..w {
            let y = q[a + i][c];
            v0 += weights[(s * 3) * w + i] * y;
            v1 += weights[(s * 3 + 1) * w + i] * y;
            v2 += weights[(s * 3 + 2) * w + i] * y;
        }
        qs[c] = v0;
        qd[c] = v1 / dt;
        qdd[c] = v2 / (dt * dt);
    }
}

/// [`joint_moments`]' inputs checked: body mass, the standard model,
/// plate pose, one finite q per uniformly spaced frame (at least 5), finite
/// options. Answers the regions' bodies and the frame interval, s.
fn check_inputs(
    model: &Model,
    q: &[Vec<f64>],
    times_s: &[f64],
    pressure: &PressureInput,
    body_mass_kg: f64,
    opts: &MomentOptions,
) -> Result<([BodyId; 4], f64), MomentsError> {
    if !(body_mass_kg.is_finite() && body_mass_kg > 0.0) {
        return Err(MomentsError::InvalidBodyMass(body_mass_kg));
    }
    if !model.has_standard_coordinates() {
        return Err(MomentsError::UnsupportedModel(
            "the 14 standard coordinates are required".into(),
        ));
    }
    let bodies = region_bodies(model)?;
    pressure
        .plate_pose
        .validate()
        .map_err(|e| MomentsError::InvalidPlatePose(e.to_string()))?;
    let nc = model.coordinate_count();
    let n = times_s.len();
    if q.len() != n {
        return Err(MomentsError::Length {
            what: "q frames",
            expected: n,
            got: q.len(),
        });
    }
    if n < 5 {
        return Err(MomentsError::TooFewFrames { got: n, needed: 5 });
    }
    for (k, qk) in q.iter().enumerate() {
        if qk.len() != nc {
            return Err(MomentsError::Length {
                what: "q",
                expected: nc,
                got: qk.len(),
            });
        }
        if qk.iter().any(|v| !v.is_finite()) {
            return Err(MomentsError::NotFinite {
                what: "q",
                frame: k,
            });
        }
        if !times_s[k].is_finite() {
            return Err(MomentsError::NotFinite {
                what: "times_s",
                frame: k,
            });
        }
    }
    let dt = (times_s[n - 1] - times_s[0]) / (n - 1) as f64;
    if dt.is_nan() || dt <= 0.0 {
        return Err(MomentsError::NonUniformTimes { frame: 0 });
    }
    for k in 1..n {
        if ((times_s[k] - times_s[k - 1]) - dt).abs() > UNIFORM_TOLERANCE * dt {
            return Err(MomentsError::NonUniformTimes { frame: k });
        }
    }
    let window_ok = opts.half_window_s.is_finite() && opts.half_window_s >= 0.0;
    if !window_ok
        || !opts.force_threshold_n.is_finite()
        || opts.gravity_in_world.iter().any(|v| !v.is_finite())
    {
        return Err(MomentsError::Input {
            file: "options".into(),
            message: "half window, threshold and gravity must be finite".into(),
        });
    }
    Ok((bodies, dt))
}

/// The foot moments of [`joint_moments`], Nm/kg with their signs
/// ([`FOOT_MOMENTS`]): the whole series, and over the stance its 101-point
/// curve, phase means and extremes.
struct FootMomentCurves {
    series: BTreeMap<String, Vec<f64>>,
    stance_curves: BTreeMap<String, Vec<f64>>,
    phase_means: BTreeMap<String, BTreeMap<String, f64>>,
    extremes: BTreeMap<String, [f64; 2]>,
}

fn foot_moment_curves(per_coord: &[Vec<f64>], stance: Option<MomentStance>, body_mass_kg: f64) -> FootMomentCurves {
    let mut moments_nm_per_kg = BTreeMap::new();
    let mut stance_curves = BTreeMap::new();
    let mut means = BTreeMap::new();
    let mut extremes = BTreeMap::new();
    for (key, coord, sign) in FOOT_MOMENTS {
        let series: Vec<f64> = per_coord
            .get(coord.index())
            .map(|v| v.iter().map(|x| sign * x / body_mass_kg).collect())
            .unwrap_or_default();
        if let Some(st) = stance {
            let window = &series[st.start_frame..=st.end_frame];
            let curve = normalise(window);
            if let Some(pm) = phase_means(&curve) {
                means.insert(key.to_string(), pm);
            }
            let lo = window.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = window.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            extremes.insert(key.to_string(), [lo, hi]);
            debug_assert_eq!(curve.len(), STANCE_POINTS);
            stance_curves.insert(key.to_string(), curve);
        }
        moments_nm_per_kg.insert(key.to_string(), series);
    }
    FootMomentCurves {
        series: moments_nm_per_kg,
        stance_curves,
        phase_means: means,
        extremes,
    }
}

/// The shank's generalised forces of [`joint_moments`] (N, N m; not
/// normalised) and their largest magnitude over the stance.
fn shank_forces(
    per_coord: &[Vec<f64>],
    stance: Option<MomentStance>,
) -> (BTreeMap<String, Vec<f64>>, BTreeMap<String, f64>) {
    let mut shank_generalized_forces = BTreeMap::new();
    let mut shank_peak_magnitude = BTreeMap::new();
    for c in SHANK {
        let series = per_coord.get(c.index()).cloned().unwrap_or_default();
        if let Some(st) = stance {
            let peak = series[st.start_frame..=st.end_frame]
                .iter()
                .fold(0.0f64, |acc, x| acc.max(x.abs()));
            shank_peak_magnitude.insert(c.name().to_string(), peak);
        }
        shank_generalized_forces.insert(c.name().to_string(), series);
    }
    (shank_generalized_forces, shank_peak_magnitude)
}

/// The plate with the largest vertical impulse within the frames' span.
fn choose_plate(grf: &ForceRecording, times_s: &[f64]) -> Result<usize, MomentsError> {
    if grf.plates.is_empty() {
        return Err(MomentsError::NoForcePlate);
    }
    let ns = grf.times_s.len();
    for plate in &grf.plates {
        if plate.force_n.len() != ns || plate.cop_m.len() != ns || plate.free_moment_nm.len() != ns
        {
            return Err(MomentsError::Length {
                what: "force plate samples",
                expected: ns,
                got: plate.force_n.len().min(plate.cop_m.len()),
            });
        }
        if let Some(i) = plate
            .force_n
            .iter()
            .position(|f| f.iter().any(|v| !v.is_finite()))
        {
            return Err(MomentsError::NotFinite {
                what: "force",
                frame: i,
            });
        }
    }
    if let Some(i) = grf.times_s.iter().position(|t| !t.is_finite()) {
        return Err(MomentsError::NotFinite {
            what: "force times",
            frame: i,
        });
    }
    let (t0, t1) = (
        times_s.first().copied().unwrap_or(0.0),
        times_s.last().copied().unwrap_or(0.0),
    );
    let mut best = (0usize, f64::NEG_INFINITY);
    for (p, plate) in grf.plates.iter().enumerate() {
        let impulse: f64 = grf
            .times_s
            .iter()
            .zip(&plate.force_n)
            .filter(|(t, _)| **t >= t0 && **t <= t1)
            .map(|(_, f)| f[1].abs())
            .sum();
        if impulse > best.1 {
            best = (p, impulse);
        }
    }
    Ok(best.0)
}

/// Force (N), free moment (N m) and COP (m, lab) of `plate` at time `t`,
/// linearly interpolated; zero force outside the record. The COP is the
/// nearer sample's defined one when only one side is defined.
fn grf_at(grf: &ForceRecording, plate: usize, t: f64) -> (Vector3<f64>, f64, Option<[f64; 3]>) {
    let Some(series) = grf.plates.get(plate) else {
        return (Vector3::zeros(), 0.0, None);
    };
    let Some(crate::recording::Bracket { before: i, after: j, weight: a }) =
        crate::recording::Bracket::within(&grf.times_s, t)
    else {
        return (Vector3::zeros(), 0.0, None);
    };
    let (Some(f0), Some(f1)) = (series.force_n.get(i), series.force_n.get(j)) else {
        return (Vector3::zeros(), 0.0, None);
    };
    let force = Vector3::from(*f0) * (1.0 - a) + Vector3::from(*f1) * a;
    let m0 = series.free_moment_nm.get(i).copied().unwrap_or(0.0);
    let m1 = series.free_moment_nm.get(j).copied().unwrap_or(0.0);
    let free = m0 * (1.0 - a) + m1 * a;
    let c0 = series.cop_m.get(i).copied().flatten();
    let c1 = series.cop_m.get(j).copied().flatten();
    let finite = |c: &[f64; 3]| c.iter().all(|v| v.is_finite());
    let (c0, c1) = (c0.filter(finite), c1.filter(finite));
    let cop = match (c0, c1) {
        (Some(x), Some(y)) => Some([
            x[0] * (1.0 - a) + y[0] * a,
            x[1] * (1.0 - a) + y[1] * a,
            x[2] * (1.0 - a) + y[2] * a,
        ]),
        (Some(x), None) | (None, Some(x)) => Some(x),
        (None, None) => None,
    };
    let free = if free.is_finite() { free } else { 0.0 };
    (force, free, cop)
}

/// Region sums at pressure-clock time `t`, interpolated (zero outside).
fn pressure_at(sums: &[[[f64; 3]; 4]], times: &[f64], t: f64) -> [[f64; 3]; 4] {
    let mut out = [[0.0; 3]; 4];
    let Some(crate::recording::Bracket { before: i, after: j, weight: a }) =
        crate::recording::Bracket::within(times, t)
    else {
        return out;
    };
    let (Some(s0), Some(s1)) = (sums.get(i), sums.get(j)) else {
        return out;
    };
    for r in 0..4 {
        for c in 0..3 {
            out[r][c] = s0[r][c] * (1.0 - a) + s1[r][c] * a;
        }
    }
    out
}

/// Region of the labelled cell nearest to a lab point (plate frame distance).
fn nearest_region(p: &PressureInput, lab: &[f64; 3]) -> Option<usize> {
    let pose = &p.plate_pose;
    let d = Vector3::from(*lab) - Vector3::from(pose.origin);
    let (x, z) = (
        d.dot(&Vector3::from(pose.row_axis)),
        d.dot(&Vector3::from(pose.col_axis)),
    );
    let g = &p.recording.grid;
    let mut best: Option<(usize, f64)> = None;
    for (i, region) in p.masks.regions.iter().enumerate() {
        let Some(r) = region else { continue };
        let [cx, cz] = g.cell_centre_m(i / g.cols.max(1), i % g.cols.max(1));
        let dist = (cx - x).powi(2) + (cz - z).powi(2);
        if best.is_none_or(|(_, b)| dist < b) {
            best = Some((region_index(*r), dist));
        }
    }
    best.map(|(r, _)| r)
}

/// Longest run of frames with vertical GRF at or above the threshold.
fn find_stance(grf_n: &[[f64; 3]], times_s: &[f64], threshold: f64) -> Option<MomentStance> {
    let mut best: Option<(usize, usize)> = None;
    let mut start = None;
    for k in 0..=grf_n.len() {
        let loaded = grf_n
            .get(k)
            .is_some_and(|f| f[1] >= threshold.max(0.0) && f[1] > 0.0);
        match (loaded, start) {
            (true, None) => start = Some(k),
            (false, Some(s)) => {
                if best.is_none_or(|(a, b)| k - 1 - s > b - a) {
                    best = Some((s, k - 1));
                }
                start = None;
            }
            _ => {}
        }
    }
    let (a, b) = best?;
    Some(MomentStance {
        start_frame: a,
        end_frame: b,
        start_s: times_s.get(a).copied()?,
        end_s: times_s.get(b).copied()?,
    })
}

/// Coordinates per frame (rad, m) from a `.mot` table whose columns carry
/// the model's coordinate names (`inDegrees` honoured for rotations).
/// Missing coordinates are an error.
pub fn coordinates_from_mot(
    model: &Model,
    table: &crate::formats::MotTable,
) -> Result<Vec<Vec<f64>>, MomentsError> {
    let ncols = table.column_names.len();
    let frames = table.times_s.len();
    if table.rows.len() != frames * ncols {
        return Err(MomentsError::Length {
            what: "motion rows",
            expected: frames * ncols,
            got: table.rows.len(),
        });
    }
    let mut columns = Vec::with_capacity(model.coordinate_count());
    for c in model.coordinates() {
        let col = table
            .column_names
            .iter()
            .position(|n| n == &c.name)
            .ok_or_else(|| MomentsError::Input {
                file: "motion".into(),
                message: format!("no column {}", c.name),
            })?;
        let to_si = match (c.kind, table.in_degrees) {
            (AxisKind::Rotation, true) => std::f64::consts::PI / 180.0,
            _ => 1.0,
        };
        columns.push((col, to_si));
    }
    Ok((0..frames)
        .map(|k| {
            columns
                .iter()
                .map(|(col, s)| table.rows[k * ncols + col] * s)
                .collect()
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn savitzky_golay_is_exact_on_cubics() {
        // A cubic is reproduced exactly (value, slope, curvature) at every
        // window position: the least-squares fit of a cubic to a cubic.
        for m in [2usize, 3, 5, 8] {
            let w = 2 * m + 1;
            let wts = savitzky_golay_weights(m).unwrap();
            let f = |x: f64| 0.3 - 1.2 * x + 0.7 * x * x + 0.05 * x * x * x;
            let df = |x: f64| -1.2 + 1.4 * x + 0.15 * x * x;
            let ddf = |x: f64| 1.4 + 0.3 * x;
            for s in 0..w {
                let (mut v0, mut v1, mut v2) = (0.0, 0.0, 0.0);
                for i in 0..w {
                    let y = f(i as f64);
                    v0 += wts[(s * 3) * w + i] * y;
                    v1 += wts[(s * 3 + 1) * w + i] * y;
                    v2 += wts[(s * 3 + 2) * w + i] * y;
                }
                let x = s as f64;
                assert!((v0 - f(x)).abs() < 1e-10, "m {m} s {s}");
                assert!((v1 - df(x)).abs() < 1e-10, "m {m} s {s}");
                assert!((v2 - ddf(x)).abs() < 1e-10, "m {m} s {s}");
            }
        }
    }
}
