//! The trial-level pipeline (SCIENCE.md 4 and 5, CONVENTIONS.md "Time"):
//! one uploaded trial (pressure, markers, optional GRF, metadata) in, all
//! 14 coordinates and the joint angles of every marker frame of stance out.
//!
//! Stages of [`estimate_trial`], in order:
//! 1. refuse in-shoe recordings (the contact model needs a floor plate);
//! 2. the pressure analysis ([`crate::pressure::analyse`], options from the
//!    metadata through [`crate::analysis::analysis_options`]): the chosen
//!    stance, the footprint and the automatic region masks;
//! 3. time: pressure frame k is at `pressure_start_s + t_k` on the marker
//!    clock; the marker frames inside the stance window are the frames
//!    estimated; pressure (and GRF) are resampled onto them by linear
//!    interpolation ([`resample_pressure`], [`resample_vertical_force`]);
//! 4. the model: the built-in model (mirrored for a left foot) scaled to
//!    the footprint's length and width, or the caller's;
//! 5. the plate pose checked against the markers (the footprint must lie
//!    under the foot markers);
//! 6. contact model: virtual points, one ellipsoid per pad the summed
//!    pressure shows (by default; [`crate::contact::pads`], our addition
//!    where SCIENCE.md 4.4 fits one per region), attached
//!    at the 50 % stance pose and placed against that frame's pressure;
//!    the pose and the placement are solved together by alternation
//!    (pose from the tracked markers with the strong first-frame prior ->
//!    placement -> pose from markers + pressure -> placement again;
//!    SCIENCE.md 4.5);
//! 7. on ten evenly spaced stance frames: by default the ellipsoids are
//!    refined against those frames' pressure in Pa
//!    ([`crate::contact::refine_contact_on_plane`]: centres, semi-axes,
//!    stiffnesses, with the standing-sole prior that the pads' lowest
//!    points share one plane at the model's neutral pose; our addition,
//!    [`ContactBuildOptions`]) in two rounds, the first at
//!    poses from the markers alone, the second at poses from markers +
//!    pressure with the refined sole; then the marker scale s_M is
//!    balanced ([`MarkerScale`]) and the stiffnesses scaled
//!    by one common factor to the GRF, else to the pressure-derived force
//!    (sum of p times cell area); without refinement (`refine_rounds` 0,
//!    the thesis' pipeline) each stiffness is fitted to that force;
//! 8. [`super::estimate_stance_with_progress`] over the stance, then joint
//!    angles per frame and the stance outcomes ([`crate::outcomes`]).
//!
//! Frames that do not converge are listed in `non_converged_frames` and
//! kept; a frame whose cost or coordinates are not finite, or whose tracked
//! markers end up more than [`DIVERGED_MARKER_RMS_M`] from the model's, is
//! an [`EstimateTrialError::Diverged`]: no nonsense angles are returned.
//!
//! Known limits: stiffnesses whose fit hits the bound k = 0 are set to
//! [`STIFFNESS_FLOOR_FRACTION`] of the default (an ellipsoid of zero
//! stiffness is invalid); the stance must lie inside the marker recording.

// `!(x <= bound)` is deliberate: it is also true for NaN, which must fail
// the check like a value out of bounds.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::{
    estimate_stance_with_progress, first_frame_start, reweight_prior, Estimator, EstimatorError,
    FrameEstimate, FrameObservation, MarkerSet, TrackingOptions, Weights,
    DEFAULT_MARKER_SCALE_PER_M2, DEFAULT_PRIOR_WEIGHT, FIRST_FRAME_PRIOR_WEIGHT,
};
use crate::contact::stiffness::evenly_spaced_frames;
use crate::contact::{
    attach_fits, build_virtual_points, fit_regions, fit_stiffnesses, place_ellipsoids_on_frames,
    refine_contact_on_plane, ContactModel, ContactPlate, FitKind, FitOptions, InitialCentre,
    PlacementFrame, PlacementOptions, PlacementReport, RefineFrame, RefineOptions, RefineReport,
    Region, RegionMasks, StiffnessFrame, VirtualPointOptions, DEFAULT_STIFFNESS_PA_PER_M,
};
use crate::formats::MotTable;
use crate::model::{
    builtin_for_side, joint_angles, scale_to_foot, AxisKind, FootDimensions, FootJoint,
    KinematicsWorkspace, Model, Plane,
};
use crate::outcomes::{joint_name, plane_name, PerJointPlane, StanceOutcomes};
use crate::recording::{
    ForceRecording, MarkerTrajectories, PressureRecording, SensorPlacement, Side,
};
use crate::trial::TrialMetadata;

/// Stance frames the stiffness fit uses (thesis appendix A.2: ten).
pub const STIFFNESS_FRAMES: usize = 10;
/// A fitted stiffness at the bound 0 is replaced by this fraction of
/// [`DEFAULT_STIFFNESS_PA_PER_M`] (our choice: an ellipsoid must stay a
/// valid spring; 5 % keeps it nearly unloaded).
pub const STIFFNESS_FLOOR_FRACTION: f64 = 0.05;
/// RMS tracked-marker distance, m, above which a frame is called diverged
/// (our choice: ten times the largest skin-marker artefact of SCIENCE.md 8).
pub const DIVERGED_MARKER_RMS_M: f64 = 0.05;
/// Largest horizontal distance, m, between the footprint's centroid (lab,
/// through the plate pose) and the centroid of the tracked foot markers at
/// 50 % stance before the plate pose is called inconsistent (our choice:
/// the foot markers lie within ~10 cm of the footprint centre along a foot
/// of ~25 cm; twice that).
pub const PLATE_MARKER_TOLERANCE_M: f64 = 0.2;
/// Largest height, m, of the lowest tracked foot marker above the plate
/// surface at 50 % stance (our choice: foot markers sit 1-8 cm above the
/// sole; 0.25 m means the plate is not under the foot).
pub const PLATE_MARKER_MAX_HEIGHT_M: f64 = 0.25;

/// One trial's inputs (marker names are the file's; `meta.marker_map`
/// maps them to the thesis' names).
#[derive(Debug, Clone, Copy)]
pub struct TrialInput<'a> {
    /// Pressure, pressure clock.
    pub pressure: &'a PressureRecording,
    /// Markers, marker clock (the trial's clock), m.
    pub markers: &'a MarkerTrajectories,
    /// GRF, marker clock, if recorded.
    pub forces: Option<&'a ForceRecording>,
    /// Upload metadata.
    pub meta: &'a TrialMetadata,
}

/// Options of [`estimate_trial`].
#[derive(Debug, Clone, Default)]
pub struct EstimateOptions {
    /// The model; default: built-in, mirrored for a left foot, NOT scaled.
    /// Scaling to the footprint ([`scaled_model`]) was measured worse on
    /// the synthetic trials (worst per-trial RMS 21 deg vs 11 deg on seed
    /// 3): the loaded footprint is shorter than the foot, so the scaled
    /// model's markers sit wrong. A given model is used as is.
    pub model: Option<Model>,
    /// The marker set; default: the metadata's.
    pub marker_set: Option<MarkerSet>,
    /// How the contact model is built from the trial (stages 6-7).
    pub contact: ContactBuildOptions,
    /// A given contact model (body-attached ellipsoids with their
    /// stiffnesses) and ground height, m, used as is instead of the one
    /// built from the trial; e.g. a sole known from elsewhere, or the
    /// accuracy benchmark's diagnosis with the generator's own sole.
    pub contact_model: Option<(ContactModel, f64)>,
    /// The marker scale s_M of the stance (5.5); default
    /// [`MarkerScale::Balanced`].
    pub marker_scale: MarkerScale,
}

/// How s_M (5.5) is chosen for a trial's stance.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MarkerScale {
    /// A fixed s_M, 1/m^2 (e.g. [`DEFAULT_MARKER_SCALE_PER_M2`]).
    Fixed(f64),
    /// Thesis 5.5: "the marker error was scaled (s_M) such that the
    /// pressure and marker errors had the same order of magnitude". s_M is
    /// the median, over the stiffness frames solved with the final contact
    /// model, of f_pp / (sum of squared tracked-marker distances) at their
    /// solutions; two passes (each re-solves those frames with the s_M of
    /// the pass before, starting from [`DEFAULT_MARKER_SCALE_PER_M2`]).
    /// So a trial whose pressure the contact model explains less well
    /// leans more on its markers. Measured on 40 synthetic trials:
    /// docs/accuracy.md.
    #[default]
    Balanced,
}

/// Default spread of the standing-sole prior, m
/// ([`ContactBuildOptions::sole_plane_sd_m`]).
pub const DEFAULT_SOLE_PLANE_SD_M: f64 = 0.003;

/// Options of the contact model built from a trial's pressure.
#[derive(Debug, Clone, PartialEq)]
pub struct ContactBuildOptions {
    /// The virtual points (SCIENCE.md 4.1-4.2).
    pub virtual_points: VirtualPointOptions,
    /// The quadric fits (SCIENCE.md 4.4).
    pub fit: FitOptions,
    /// Stance fractions (0 = first, 1 = last estimated frame) of the frames
    /// the placement matches at once (SCIENCE.md 4.5 and appendix A.1:
    /// one frame, 50 %).
    pub placement_fractions: Vec<f64>,
    /// Rounds of [`crate::contact::refine_contact`] (centres, semi-axes and
    /// stiffnesses against the pressure in Pa of the stiffness frames,
    /// each round re-solving those frames' poses first); 0 = none (the
    /// thesis' pipeline). Default 2. With one ellipsoid per region and a
    /// fixed s_M one round was best (6 trials, seeds 1000-1005, PiGe: mean
    /// |diff| over the 8 foot coordinates 3.1 -> 2.5 deg; a second round
    /// 3.3). With pads, the balanced s_M, marker-only poses for the first
    /// round and the refinement converged, on 40 trials (seeds 1000-1039,
    /// PiGe): two rounds (the second at poses from markers + pressure with
    /// the refined sole) met the goal on 8 and 7 of 8 coordinates, mean
    /// per-trial RMS 4.0 / 4.0 deg; one round 7 and 7 (midtarsal AP's peak
    /// 6.0 / 6.4 deg), 3.8 / 4.1 deg (docs/accuracy.md).
    pub refine_rounds: usize,
    /// Its options.
    pub refine: RefineOptions,
    /// Start the refinement with each ellipsoid's axes along its body's
    /// axes (forward, up, lateral in the built-in model), its semi-axes
    /// re-ordered to the nearest of them: a flat or noisy quadric's
    /// orientation is arbitrary. Default true (mean RMS over the 8 foot
    /// coordinates 7.1 vs 7.9 deg without, same 6 trials).
    pub refine_body_axes: bool,
    /// The first refinement round takes the poses from the markers alone
    /// (strong prior), not from markers + pressure with the placed model:
    /// poses solved with the placed (unrefined) sole carry its errors into
    /// the refinement. Default true: with the balanced s_M, on 40 trials
    /// (seeds 1000-1039, PiGe, one round) mean per-trial RMS 5.2 vs 6.2
    /// deg. (With the fixed s_M it was worse: mean |diff| 4.0 vs 3.4 deg.)
    pub refine_marker_poses: bool,
    /// After a refinement, fit each region's stiffness to the vertical
    /// force (SCIENCE.md 4.6 as is). When false, the refined stiffnesses'
    /// split between regions (from the pressure in Pa, which sees each
    /// region) is kept and only their common scale is fitted to the force
    /// (least squares, one factor): the force alone cannot split itself
    /// between regions that load together.
    pub stiffness_from_force_after_refine: bool,
    /// Several ellipsoids per region where the summed pressure shows
    /// several pads ([`crate::contact::pads`]); None = one per region
    /// (SCIENCE.md 4.4). Default: the pads of [`crate::contact::PadOptions`]
    /// (measured before the walking-range prior and the two starts, on 40
    /// trials, PiGe: goal met on 8 and 7 of 8 coordinates, mean per-trial
    /// RMS 4.0 / 4.0 deg; with one ellipsoid per region 3 and 5 of 8,
    /// 5.6 / 6.1 deg; docs/accuracy.md).
    pub pads: Option<crate::contact::PadOptions>,
    /// The standing-sole prior of the refinement
    /// ([`crate::contact::SolePlane`]): the spread, m, allowed to the
    /// ellipsoids' lowest points about one plane at the model's neutral
    /// pose; None = no such prior. Default 3 mm (a few millimetres: the
    /// plantar soft tissue under heel, midfoot and metatarsal heads differs
    /// in thickness by that order, Cavanagh PR (1999) Foot Ankle Int
    /// 20(9):582-588). Without it the PiGe markers leave the midfoot's roll
    /// about the foot's long axis to the prior, and the fitted sole absorbs
    /// it: midtarsal AP's mean curve sat ~3 deg nearer neutral than the
    /// truth's (withinstd 61 % on seeds 1000-1019). Chosen from 1, 2 and
    /// 3 mm on seeds 1000-1099 (the only one of the three meeting the goal
    /// on all five sets of 20), then checked on 1100-1139
    /// (docs/accuracy.md).
    pub sole_plane_sd_m: Option<f64>,
}

impl Default for ContactBuildOptions {
    fn default() -> Self {
        ContactBuildOptions {
            virtual_points: VirtualPointOptions::default(),
            fit: FitOptions::default(),
            placement_fractions: vec![0.5],
            refine_rounds: 2,
            refine: RefineOptions::default(),
            stiffness_from_force_after_refine: false,
            refine_body_axes: true,
            refine_marker_poses: true,
            pads: Some(crate::contact::PadOptions::default()),
            sole_plane_sd_m: Some(DEFAULT_SOLE_PLANE_SD_M),
        }
    }
}

/// One marker frame of stance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameKinematics {
    /// Marker-clock time, s.
    pub time_s: f64,
    /// All coordinates, rad / m, model order.
    pub q: Vec<f64>,
    /// A solver tolerance was met.
    pub converged: bool,
    /// Solver iterations.
    pub iterations: usize,
    /// f_pp at the solution.
    pub f_pp: f64,
    /// f_M.
    pub f_m: f64,
    /// f_F.
    pub f_f: f64,
    /// f_K.
    pub f_k: f64,
    /// Distance of every measured marker from the model's, m, thesis names.
    pub marker_residuals_m: BTreeMap<String, f64>,
}

/// The stance estimated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StanceInfo {
    /// Stance start, marker clock, s.
    pub t0_s: f64,
    /// Stance end, marker clock, s.
    pub t1_s: f64,
    /// Marker frames estimated (indices into the marker file).
    pub frames: Vec<usize>,
    /// Pressure frames of the stance, inclusive.
    pub pressure_frames: [usize; 2],
}

/// One contact ellipsoid of the trial's contact model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EllipsoidSummary {
    /// Region.
    pub region: Region,
    /// Which fit carried it (general, axis-aligned, sphere...).
    pub fit_kind: Option<FitKind>,
    /// Fits tried and rejected, with the reason.
    pub rejected: Vec<String>,
    /// Virtual points of the region.
    pub points: usize,
    /// Centre in its body's frame, m.
    pub centre_in_body_m: [f64; 3],
    /// Semi-axes, m.
    pub semi_axes_m: [f64; 3],
    /// Stiffness, Pa/m.
    pub stiffness_pa_per_m: f64,
    /// The stiffness was fitted (else the default or the floor).
    pub stiffness_fitted: bool,
}

/// The contact model built for the trial.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ContactModelSummary {
    /// One per region that got an ellipsoid.
    pub ellipsoids: Vec<EllipsoidSummary>,
    /// Regions without an ellipsoid.
    pub missing_regions: Vec<Region>,
    /// Ground height above the plate surface, m.
    pub ground_height_m: f64,
    /// The last placement solve.
    pub placement: PlacementReport,
    /// The last refinement against the pressure, if any
    /// ([`ContactBuildOptions::refine_rounds`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub refinement: Option<RefineReport>,
    /// "grf" or "pressure": what the stiffnesses were fitted to.
    pub force_source: String,
    /// RMS force error of the stiffness fit, N.
    pub stiffness_rms_force_error_n: f64,
}

/// The estimate of one trial.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialKinematics {
    /// Foot.
    pub side: Side,
    /// Marker set used.
    pub marker_set: MarkerSet,
    /// The model's coordinate names, `q` order.
    pub coordinate_names: Vec<String>,
    /// Per coordinate: true for rotations (rad in `q`), false for
    /// translations (m).
    pub coordinate_is_rotation: Vec<bool>,
    /// One per marker frame of stance.
    pub frames: Vec<FrameKinematics>,
    /// JOINT -> PLANE -> one angle per frame, degrees (CONVENTIONS.md signs).
    pub joint_angles_deg: PerJointPlane<Vec<f64>>,
    /// 101-point curves and phase means P1-P4.
    pub outcomes: StanceOutcomes,
    /// Weights from the second frame on.
    pub weights: Weights,
    /// Weights of the first frame (stronger prior).
    pub first_frame_weights: Weights,
    /// s_M, 1/m^2.
    pub marker_scale: f64,
    /// F_scale, N.
    pub force_scale_n: f64,
    /// The stance.
    pub stance: StanceInfo,
    /// The contact model.
    pub contact_model: ContactModelSummary,
    /// Indices into `frames` of frames that did not converge.
    pub non_converged_frames: Vec<usize>,
    /// Things the user should know.
    pub warnings: Vec<String>,
    /// What the insole prediction needs to rebuild this stance
    /// ([`crate::insoles::StanceTrial::from_kinematics`]): the full contact
    /// model, the plate's grid and pose. `None` in results stored before it
    /// was kept.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contact_full: Option<FullContact>,
}

/// The estimated contact in full (ellipsoid axes and bodies included), in
/// the plate's own grid and the lab frame of its pose.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FullContact {
    /// The contact ellipsoids as fitted, placed and stiffened (no damping:
    /// the estimator is quasi-static).
    pub model: ContactModel,
    /// The pressure plate's grid.
    pub grid: crate::recording::PressureGrid,
    /// The plate's pose in the lab.
    pub plate_pose: crate::contact::PlatePose,
    /// Ground height above the plate surface, m.
    pub ground_height_m: f64,
}

/// Why a trial could not be estimated. [`EstimateTrialError::code`] gives
/// the stable code; `Display` the user message.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EstimateTrialError {
    /// In-shoe recording: no floor, no contact model.
    #[error("the pressure was recorded in the shoe; the kinematics estimator needs a floor plate (the contact model presses the foot into a flat, known ground)")]
    InShoe,
    /// The metadata's marker set is `none`.
    #[error("the trial's marker set is `none`: nothing to estimate")]
    NoMarkerSet,
    /// The pressure analysis refused the recording.
    #[error("pressure analysis: {message}")]
    Pressure {
        /// Its message.
        message: String,
    },
    /// No stance in the pressure recording.
    #[error("no stance found in the pressure recording: {message}")]
    NoStance {
        /// The analysis' message.
        message: String,
    },
    /// Markers the set needs are absent, or have no samples in stance.
    #[error("markers missing for marker set {set}: {missing:?} (map file names with metadata.marker_map)")]
    MarkersMissing {
        /// The set.
        set: String,
        /// Thesis names missing.
        missing: Vec<String>,
    },
    /// The stance is not covered by the marker recording.
    #[error("the stance ({t0_s:.3}-{t1_s:.3} s on the marker clock) holds {frames} marker frames; check pressure_start_s (markers cover {markers_t0_s:.3}-{markers_t1_s:.3} s)")]
    StanceNotCovered {
        /// Stance start, marker clock, s.
        t0_s: f64,
        /// Stance end, s.
        t1_s: f64,
        /// Marker frames inside.
        frames: usize,
        /// First marker time, s.
        markers_t0_s: f64,
        /// Last marker time, s.
        markers_t1_s: f64,
    },
    /// The plate pose puts the footprint away from the foot markers.
    #[error("the plate pose is inconsistent with the markers: {reason}")]
    PlatePoseInconsistent {
        /// What was found.
        reason: String,
        /// The distance that failed the check, m.
        distance_m: f64,
    },
    /// The model could not be built or scaled.
    #[error("model: {message}")]
    Model {
        /// Its message.
        message: String,
    },
    /// The contact model could not be built.
    #[error("contact model: {message}")]
    ContactModel {
        /// Its message.
        message: String,
    },
    /// A frame's solve diverged.
    #[error("the solve diverged at stance frame {frame} (cost {cost})")]
    Diverged {
        /// Index into the stance frames.
        frame: usize,
        /// Its cost.
        cost: f64,
    },
    /// The progress callback asked to stop.
    #[error("cancelled")]
    Cancelled,
    /// The estimator refused its inputs.
    #[error("estimator: {0}")]
    Estimator(EstimatorError),
}

impl EstimateTrialError {
    /// Stable code for the problem body / job error.
    pub fn code(&self) -> &'static str {
        match self {
            Self::InShoe => "estimate.in_shoe",
            Self::NoMarkerSet => "estimate.no_marker_set",
            Self::Pressure { .. } => "pressure.invalid",
            Self::NoStance { .. } => "pressure.no_stance",
            Self::MarkersMissing { .. } => "markers.missing",
            Self::StanceNotCovered { .. } => "markers.stance_not_covered",
            Self::PlatePoseInconsistent { .. } => "plate_pose.inconsistent",
            Self::Model { .. } => "model.invalid",
            Self::ContactModel { .. } => "estimate.contact_model",
            Self::Diverged { .. } => "estimate.diverged",
            Self::Cancelled => "job.cancelled",
            Self::Estimator(_) => "estimate.failed",
        }
    }

    /// The message shown to the user.
    pub fn user_message(&self) -> String {
        self.to_string()
    }
}

fn contact_err(e: impl std::fmt::Display) -> EstimateTrialError {
    EstimateTrialError::ContactModel {
        message: e.to_string(),
    }
}

fn kin_err(e: crate::model::KinematicsError) -> EstimateTrialError {
    EstimateTrialError::Estimator(EstimatorError::Kinematics {
        message: e.to_string(),
    })
}

/// Pressure of `rec` at time `t_s` (pressure clock), linear between the
/// two frames around it, Pa per cell, into `out` (length: the grid's
/// cells). Times before the first or after the last frame take that frame.
/// Returns false (and leaves `out` untouched) for an empty recording or a
/// wrong `out` length. One home for putting pressure on the marker frames.
pub fn resample_pressure(rec: &PressureRecording, t_s: f64, out: &mut [f64]) -> bool {
    let n = rec.grid.cell_count();
    let frames = rec.frame_count();
    if frames == 0 || out.len() != n || rec.frames_pa.len() < frames * n {
        return false;
    }
    let (k0, k1, w) = bracket(&rec.times_s, t_s);
    let (a, b) = (
        &rec.frames_pa[k0 * n..(k0 + 1) * n],
        &rec.frames_pa[k1 * n..(k1 + 1) * n],
    );
    for ((o, &x), &y) in out.iter_mut().zip(a).zip(b) {
        let (x, y) = (clean(x), clean(y));
        *o = x + w * (y - x);
    }
    true
}

/// Inactive or non-finite cells (negative readings) count as zero.
fn clean(v: f64) -> f64 {
    if v.is_finite() && v > 0.0 {
        v
    } else {
        0.0
    }
}

/// Frames `k0 <= k1` around `t` in sorted `times`, and the weight of `k1`.
fn bracket(times: &[f64], t: f64) -> (usize, usize, f64) {
    let last = times.len().saturating_sub(1);
    let k1 = times.partition_point(|&x| x < t).min(last);
    if k1 == 0 {
        return (0, 0, 0.0);
    }
    let k0 = k1 - 1;
    let (t0, t1) = (times[k0], times[k1]);
    if !(t1 > t0) || t >= t1 {
        return (k1, k1, 0.0);
    }
    (k0, k1, ((t - t0) / (t1 - t0)).clamp(0.0, 1.0))
}

/// Vertical GRF (lab y, summed over plates), N, at `t_s` (marker clock),
/// linear between samples; None without samples.
pub fn resample_vertical_force(f: &ForceRecording, t_s: f64) -> Option<f64> {
    if f.times_s.is_empty() || f.plates.is_empty() {
        return None;
    }
    let (k0, k1, w) = bracket(&f.times_s, t_s);
    let mut sum = 0.0;
    for p in &f.plates {
        let a = p.force_n.get(k0)?[1];
        let b = p.force_n.get(k1)?[1];
        sum += a + w * (b - a);
    }
    sum.is_finite().then_some(sum)
}

/// The pressure analysis' masks in the contact model's form (same regions).
fn contact_masks(m: &crate::pressure::masks::RegionMasks) -> RegionMasks {
    RegionMasks {
        region_of_cell: m.regions.clone(),
    }
}

/// The pressure analysis of a trial and its chosen stance (stage 1), with
/// the stance errors told apart from other pressure errors.
fn stance_analysis(
    rec: &PressureRecording,
    meta: &TrialMetadata,
) -> Result<
    (
        crate::pressure::PressureAnalysis,
        crate::pressure::StanceWindow,
    ),
    EstimateTrialError,
> {
    let analysis = crate::pressure::analyse(rec, &crate::analysis::analysis_options(meta))
        .map_err(|e| match e {
            crate::pressure::AnalysisError::NoStance { .. }
            | crate::pressure::AnalysisError::StanceWindowEmpty { .. }
            | crate::pressure::AnalysisError::StanceIndexOutOfRange { .. } => {
                EstimateTrialError::NoStance {
                    message: e.to_string(),
                }
            }
            _ => EstimateTrialError::Pressure {
                message: e.to_string(),
            },
        })?;
    let stance = analysis
        .chosen_stance
        .clone()
        .ok_or_else(|| EstimateTrialError::NoStance {
            message: "the recording has no frames (peak image only)".into(),
        })?;
    Ok((analysis, stance))
}

/// The virtual points of the stance's summed pressure in the analysis'
/// region masks (SCIENCE.md 4.1-4.3).
fn stance_cloud(
    rec: &PressureRecording,
    analysis: &crate::pressure::PressureAnalysis,
    stance: &crate::pressure::StanceWindow,
    meta: &TrialMetadata,
    vp: &VirtualPointOptions,
) -> Result<crate::contact::VirtualPointCloud, EstimateTrialError> {
    build_virtual_points(
        rec,
        stance.start_frame..stance.end_frame + 1,
        &contact_masks(&analysis.masks),
        &meta.plate_pose,
        vp,
    )
    .map_err(contact_err)
}

/// Diagnosis of the quadric fits of a trial (verbose accuracy runs): per
/// region, the virtual point cloud's extent along the plate's row and
/// column axes and its depth range, and the fit with each cap fraction of
/// `fractions` ([`FitOptions::min_region_pp_fraction`]).
pub fn fit_diagnosis(
    input: &TrialInput,
    vp: &VirtualPointOptions,
    fractions: &[f64],
) -> Result<String, EstimateTrialError> {
    use std::fmt::Write;
    let meta = input.meta;
    let (analysis, stance) = stance_analysis(input.pressure, meta)?;
    let cloud = stance_cloud(input.pressure, &analysis, &stance, meta, vp)?;
    let row = Vector3::from(meta.plate_pose.row_axis);
    let col = Vector3::from(meta.plate_pose.col_axis);
    let mut s = String::new();
    for region in Region::ALL {
        let pts: Vec<_> = cloud.points.iter().filter(|p| p.region == region).collect();
        if pts.is_empty() {
            let _ = writeln!(s, "  {region:?}: no points");
            continue;
        }
        let span = |f: &dyn Fn(&Vector3<f64>) -> f64| {
            let v: Vec<f64> = pts.iter().map(|p| f(&p.lab_m)).collect();
            (
                v.iter().cloned().fold(f64::INFINITY, f64::min),
                v.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
            )
        };
        let (r0, r1) = span(&|p| p.dot(&row));
        let (c0, c1) = span(&|p| p.dot(&col));
        let (y0, y1) = span(&|p| p.dot(&crate::contact::plate::LAB_UP));
        let _ = writeln!(
            s,
            "  {region:?}: {} points, row {:.0}..{:.0} mm, col {:.0}..{:.0} mm, depth {:.1}..{:.1} mm",
            pts.len(),
            r0 * 1e3,
            r1 * 1e3,
            c0 * 1e3,
            c1 * 1e3,
            -y1 * 1e3,
            -y0 * 1e3
        );
        for &f in fractions {
            let opts = FitOptions {
                min_region_pp_fraction: f,
                ..FitOptions::default()
            };
            let rep = fit_regions(&cloud, &meta.plate_pose, &opts);
            let Some(r) = rep.iter().find(|r| r.region == region) else {
                continue;
            };
            match &r.fit {
                Some(e) => {
                    let _ = writeln!(
                        s,
                        "    cut {f:.2}: {:?} on {} points, semi-axes {:.1} {:.1} {:.1} mm, lowest {:.1} mm, radial rms {:.2} mm, {} rejected",
                        e.kind,
                        r.points,
                        e.semi_axes_m[0] * 1e3,
                        e.semi_axes_m[1] * 1e3,
                        e.semi_axes_m[2] * 1e3,
                        -(e.centre_m.dot(&crate::contact::plate::LAB_UP)
                            - ((e.axes.matrix()
                                * nalgebra::Matrix3::from_diagonal(&e.semi_axes_m.map(|a| a * a))
                                * e.axes.matrix().transpose())
                                * crate::contact::plate::LAB_UP)
                                .dot(&crate::contact::plate::LAB_UP)
                                .sqrt())
                            * 1e3,
                        e.rms_radial_error_m * 1e3,
                        r.rejected.len()
                    );
                }
                None => {
                    let _ = writeln!(s, "    cut {f:.2}: no fit ({} points)", r.points);
                }
            }
        }
    }
    Ok(s)
}

/// Wall time of each stage of [`estimate_trial`], s (the speed
/// benchmark's per-stage figures; [`estimate_trial_timed`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct StageTimes {
    /// Marker names, pressure analysis (stance, footprint, masks).
    pub analysis_s: f64,
    /// Markers and pressure (and GRF) put on the marker frames of stance.
    pub observations_s: f64,
    /// Virtual points from the summed pressure.
    pub virtual_points_s: f64,
    /// Quadric fits of the four regions.
    pub quadric_fits_s: f64,
    /// The 50 % stance pose and the placement of the ellipsoids (twice).
    pub placement_s: f64,
    /// Poses on the stiffness frames, the contact refinement (if any) and
    /// the stiffness fit.
    pub stiffness_s: f64,
    /// The per-frame estimation over the stance.
    pub stance_s: f64,
    /// Joint angles, outcomes and the result.
    pub outcomes_s: f64,
}

impl StageTimes {
    /// Sum of the stages, s.
    pub fn total_s(&self) -> f64 {
        self.analysis_s
            + self.observations_s
            + self.virtual_points_s
            + self.quadric_fits_s
            + self.placement_s
            + self.stiffness_s
            + self.stance_s
            + self.outcomes_s
    }
}

/// Estimates all coordinates over the trial's stance (module docs).
/// `progress` gets the fraction done in [0, 1]; returning false cancels.
pub fn estimate_trial(
    input: &TrialInput,
    opts: &EstimateOptions,
    progress: &mut dyn FnMut(f64) -> bool,
) -> Result<TrialKinematics, EstimateTrialError> {
    estimate_trial_timed(input, opts, progress, &mut StageTimes::default())
}

/// [`estimate_trial`], also recording the wall time of each stage into
/// `times` (stages not reached keep their value).
/// The median of the finite positive values, None if there are none.
fn median(mut v: Vec<f64>) -> Option<f64> {
    v.retain(|x| x.is_finite() && *x > 0.0);
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

pub fn estimate_trial_timed(
    input: &TrialInput,
    opts: &EstimateOptions,
    progress: &mut dyn FnMut(f64) -> bool,
    times: &mut StageTimes,
) -> Result<TrialKinematics, EstimateTrialError> {
    let mut clock = std::time::Instant::now();
    let mut lap = |slot: &mut f64| {
        let now = std::time::Instant::now();
        *slot = (now - clock).as_secs_f64();
        clock = now;
    };
    let meta = input.meta;
    let rec = input.pressure;
    if rec.placement == SensorPlacement::InShoe {
        return Err(EstimateTrialError::InShoe);
    }
    let set = match opts.marker_set {
        Some(s) => s,
        None => meta
            .marker_set
            .estimator_set()
            .ok_or(EstimateTrialError::NoMarkerSet)?,
    };
    let mut warnings = Vec::new();

    // markers: thesis names, required set present
    let names = crate::analysis::thesis_names(input.markers, meta).map_err(|e| {
        EstimateTrialError::MarkersMissing {
            set: set.name().into(),
            missing: vec![e.to_string()],
        }
    })?;
    let missing: Vec<String> = set
        .tracked_markers()
        .filter(|m| !names.iter().any(|n| n == m))
        .map(String::from)
        .collect();
    if !missing.is_empty() {
        return Err(EstimateTrialError::MarkersMissing {
            set: set.name().into(),
            missing,
        });
    }

    // pressure analysis: stance, footprint, masks
    let (analysis, stance) = stance_analysis(rec, meta)?;
    warnings.extend(analysis.warnings.iter().cloned());
    lap(&mut times.analysis_s);
    let t0 = meta.pressure_start_s + stance.start_s;
    let t1 = meta.pressure_start_s + stance.end_s;
    let mframes: Vec<usize> = input
        .markers
        .times_s
        .iter()
        .enumerate()
        .filter(|(_, &t)| t >= t0 && t <= t1)
        .map(|(k, _)| k)
        .collect();
    if mframes.len() < 3 {
        return Err(EstimateTrialError::StanceNotCovered {
            t0_s: t0,
            t1_s: t1,
            frames: mframes.len(),
            markers_t0_s: input.markers.times_s.first().copied().unwrap_or(f64::NAN),
            markers_t1_s: input.markers.times_s.last().copied().unwrap_or(f64::NAN),
        });
    }

    // model (see [`EstimateOptions::model`] for why not scaled by default)
    let model = match &opts.model {
        Some(m) => m.clone(),
        None => builtin_for_side(meta.side),
    };
    if !progress(0.02) {
        return Err(EstimateTrialError::Cancelled);
    }

    // observations on the marker frames
    let cells = rec.grid.cell_count();
    let model_to_file: Vec<Option<usize>> = model
        .markers()
        .iter()
        .map(|mk| names.iter().position(|n| *n == mk.name))
        .collect();
    let nm = input.markers.names.len();
    let mut markers_m: Vec<Vec<Option<Vector3<f64>>>> = Vec::with_capacity(mframes.len());
    let mut pressure_pa: Vec<Vec<f64>> = Vec::with_capacity(mframes.len());
    let mut grf_n: Vec<Option<f64>> = Vec::with_capacity(mframes.len());
    for &k in &mframes {
        let frame = input.markers.positions_m.get(k * nm..(k + 1) * nm);
        markers_m.push(
            model_to_file
                .iter()
                .map(|f| {
                    let p = (*f).and_then(|f| frame.and_then(|fr| fr.get(f).copied().flatten()))?;
                    p.iter().all(|v| v.is_finite()).then(|| Vector3::from(p))
                })
                .collect(),
        );
        let t = input.markers.times_s.get(k).copied().unwrap_or(f64::NAN);
        let mut p = vec![0.0; cells];
        resample_pressure(rec, t - meta.pressure_start_s, &mut p);
        pressure_pa.push(p);
        grf_n.push(input.forces.and_then(|f| resample_vertical_force(f, t)));
    }
    // tracked markers without a sample in stance count as missing
    let missing: Vec<String> = set
        .tracked_markers()
        .filter(|name| {
            let id = model.marker_id(name);
            !markers_m
                .iter()
                .any(|fr| id.and_then(|i| fr.get(i.0).copied().flatten()).is_some())
        })
        .map(String::from)
        .collect();
    if !missing.is_empty() {
        return Err(EstimateTrialError::MarkersMissing {
            set: set.name().into(),
            missing,
        });
    }
    let has_grf = grf_n.iter().all(|f| f.is_some());
    if input.forces.is_some() && !has_grf {
        warnings.push("the GRF does not cover the stance: not used".into());
    }
    let cell_area = rec.grid.cell_area_m2();
    let force_n: Vec<f64> = if has_grf {
        grf_n.iter().map(|f| f.unwrap_or(0.0)).collect()
    } else {
        pressure_pa
            .iter()
            .map(|p| p.iter().sum::<f64>() * cell_area)
            .collect()
    };
    let force_scale = force_n.iter().cloned().fold(0.0, f64::max).max(1.0);

    lap(&mut times.observations_s);

    // plate pose against the markers
    let plate = ContactPlate::new(&rec.grid, meta.plate_pose).map_err(|e| {
        EstimateTrialError::PlatePoseInconsistent {
            reason: e.to_string(),
            distance_m: f64::NAN,
        }
    })?;
    let mid = mframes.len() / 2;
    check_plate_pose(
        &model,
        set,
        meta,
        &analysis.footprint.centroid_m,
        &markers_m[mid],
    )?;

    // contact model, jointly with the 50 % stance pose
    let cloud = stance_cloud(rec, &analysis, &stance, meta, &opts.contact.virtual_points)?;
    lap(&mut times.virtual_points_s);
    let mut reports = fit_regions(&cloud, &meta.plate_pose, &opts.contact.fit);
    if let Some(pads) = &opts.contact.pads {
        reports = crate::contact::fit_region_pads(
            &cloud,
            &meta.plate_pose,
            &opts.contact.fit,
            pads,
            &reports,
        );
    }
    lap(&mut times.quadric_fits_s);
    let empty = ContactModel {
        ellipsoids: Vec::new(),
        damping_s_per_m: 0.0,
    };
    let prior_weights = Weights {
        pressure: 0.0,
        markers: 1.0 - FIRST_FRAME_PRIOR_WEIGHT,
        force: 0.0,
        prior: FIRST_FRAME_PRIOR_WEIGHT,
    };
    let marker_est = Estimator::new(
        &model,
        &empty,
        &plate,
        0.0,
        set,
        prior_weights,
        DEFAULT_MARKER_SCALE_PER_M2,
        force_scale,
    )
    .map_err(EstimateTrialError::Estimator)?;
    let mut ws = marker_est.workspace();
    // the placement frames (ContactBuildOptions::placement_fractions), those
    // with pressure; the 50 % frame if none
    let last = mframes.len() - 1;
    let mut pidx: Vec<usize> = opts
        .contact
        .placement_fractions
        .iter()
        .filter(|f| f.is_finite())
        .map(|f| (f.clamp(0.0, 1.0) * last as f64).round() as usize)
        .filter(|&i| pressure_pa[i].iter().any(|p| *p > 0.0))
        .collect();
    pidx.sort_unstable();
    pidx.dedup();
    if pidx.is_empty() {
        pidx.push(mid);
    }
    let marker_pose =
        |i: usize, ws: &mut super::EstimatorWorkspace| -> Result<Vec<f64>, EstimateTrialError> {
            let obs = FrameObservation {
                pressure_pa: None,
                markers_m: &markers_m[i],
                vertical_force_n: None,
            };
            let q_start = first_frame_start(&marker_est, &obs, ws).map_err(map_est)?;
            Ok(marker_est
                .solve_frame(&obs, &q_start, &prior_weights, &[], ws)
                .map_err(map_est)?
                .q)
        };
    let q_mid = marker_pose(mid, &mut ws)?;
    let mut q_place: Vec<Vec<f64>> = Vec::with_capacity(pidx.len());
    for &i in &pidx {
        q_place.push(if i == mid {
            q_mid.clone()
        } else {
            marker_pose(i, &mut ws)?
        });
    }
    let mut kin = KinematicsWorkspace::new(&model);
    kin.update(&model, &q_mid).map_err(kin_err)?;
    let (mut contact, missing_regions) = attach_fits(
        &reports,
        &model,
        kin.body_poses(),
        &plate,
        DEFAULT_STIFFNESS_PA_PER_M,
        InitialCentre::FittedFootprint,
    );
    if contact.ellipsoids.is_empty() {
        return Err(EstimateTrialError::ContactModel {
            message: "no region of the footprint gave an ellipsoid".into(),
        });
    }
    if !missing_regions.is_empty() {
        warnings.push(format!(
            "regions without a contact ellipsoid: {missing_regions:?}"
        ));
    }
    let poses_of = |qs: &[Vec<f64>], kin: &mut KinematicsWorkspace| {
        qs.iter()
            .map(|q| {
                kin.update(&model, q).map_err(kin_err)?;
                Ok(kin.body_poses().to_vec())
            })
            .collect::<Result<Vec<_>, EstimateTrialError>>()
    };
    let place =
        |contact: &mut ContactModel, poses: &[Vec<nalgebra::Isometry3<f64>>], ground: &mut f64| {
            let frames: Vec<PlacementFrame> = poses
                .iter()
                .zip(&pidx)
                .map(|(p, &i)| PlacementFrame {
                    body_to_world: p,
                    measured_pa: &pressure_pa[i],
                })
                .collect();
            place_ellipsoids_on_frames(
                contact,
                &plate,
                &frames,
                ground,
                &PlacementOptions::default(),
            )
        };
    let mut ground = 0.0;
    let poses = poses_of(&q_place, &mut kin)?;
    let mut placement = place(&mut contact, &poses, &mut ground).map_err(contact_err)?;
    let weights = Weights::for_set(set, has_grf, DEFAULT_PRIOR_WEIGHT);
    let first_weights = reweight_prior(&weights, FIRST_FRAME_PRIOR_WEIGHT);
    // no force term before the stiffnesses are known
    let shape_weights = reweight_prior(
        &Weights::for_set(set, false, DEFAULT_PRIOR_WEIGHT),
        FIRST_FRAME_PRIOR_WEIGHT,
    );
    {
        let est = Estimator::new(
            &model,
            &contact,
            &plate,
            ground,
            set,
            shape_weights,
            DEFAULT_MARKER_SCALE_PER_M2,
            force_scale,
        )
        .map_err(EstimateTrialError::Estimator)?;
        let mut ws = est.workspace();
        for (q, &i) in q_place.iter_mut().zip(&pidx) {
            let obs = FrameObservation {
                pressure_pa: Some(&pressure_pa[i]),
                markers_m: &markers_m[i],
                vertical_force_n: None,
            };
            *q = est
                .solve_frame(&obs, q, &shape_weights, &[], &mut ws)
                .map_err(map_est)?
                .q;
        }
    }
    let poses = poses_of(&q_place, &mut kin)?;
    if let Ok(p) = place(&mut contact, &poses, &mut ground) {
        placement = p;
    }
    if !progress(0.06) {
        return Err(EstimateTrialError::Cancelled);
    }

    lap(&mut times.placement_s);

    // stiffnesses on ten frames, poses from markers + pressure
    let picks = evenly_spaced_frames(0..mframes.len(), STIFFNESS_FRAMES);
    // the stiffness frames' poses, and f_pp / (unit-scale f_M) at each
    // `starts`: a start per frame besides the neutral one (`neutral`
    // true: both are solved and the solution of lower cost kept, so that
    // which of two nearby minima a frame lands in does not hang on
    // rounding: the same trial read from files or from memory could settle
    // 6 deg apart in midtarsal AP; false: that start only, a warm start).
    // Returns the poses, f_pp / (unit-scale f_M) per frame and the q's.
    let solve_picks =
        |contact: &ContactModel,
         ground: f64,
         kin: &mut KinematicsWorkspace,
         marker_scale: f64,
         starts: Option<&[Vec<f64>]>,
         neutral: bool|
         -> Result<(Vec<StiffnessFrame>, Vec<f64>, Vec<Vec<f64>>), EstimateTrialError> {
            let est = Estimator::new(
                &model,
                contact,
                &plate,
                ground,
                set,
                shape_weights,
                marker_scale,
                force_scale,
            )
            .map_err(EstimateTrialError::Estimator)?;
            let mut ws = est.workspace();
            let mut sframes = Vec::with_capacity(picks.len());
            let mut ratios = Vec::with_capacity(picks.len());
            let mut qs = Vec::with_capacity(picks.len());
            for (k, &i) in picks.iter().enumerate() {
                let obs = FrameObservation {
                    pressure_pa: Some(&pressure_pa[i]),
                    markers_m: &markers_m[i],
                    vertical_force_n: None,
                };
                let given = starts.and_then(|s| s.get(k));
                let mut r = match given {
                    Some(q0) if !neutral => est
                        .solve_frame(&obs, q0, &shape_weights, &[], &mut ws)
                        .map_err(map_est)?,
                    _ => {
                        let start = first_frame_start(&est, &obs, &mut ws).map_err(map_est)?;
                        est.solve_frame(&obs, &start, &shape_weights, &[], &mut ws)
                            .map_err(map_est)?
                    }
                };
                if let (Some(q0), true) = (given, neutral) {
                    let other = est
                        .solve_frame(&obs, q0, &shape_weights, &[], &mut ws)
                        .map_err(map_est)?;
                    if other.cost < r.cost {
                        r = other;
                    }
                }
                if r.f_pp > 0.0 && r.f_m > 0.0 {
                    ratios.push(r.f_pp / (r.f_m / marker_scale));
                }
                kin.update(&model, &r.q).map_err(kin_err)?;
                sframes.push(StiffnessFrame {
                    body_to_world: kin.body_poses().to_vec(),
                    measured_force_n: force_n[i],
                });
                qs.push(r.q);
            }
            Ok((sframes, ratios, qs))
        };
    let (mut sframes, _, mut pick_q) = solve_picks(
        &contact,
        ground,
        &mut kin,
        DEFAULT_MARKER_SCALE_PER_M2,
        None,
        true,
    )?;
    let mut refinement = None;
    if opts.contact.refine_rounds > 0 && opts.contact.refine_body_axes {
        for e in contact.ellipsoids.iter_mut() {
            // the semi-axis whose direction is nearest each body axis
            let m = e.axes_in_body.matrix();
            let mut semi = [0.0; 3];
            let mut used = [false; 3];
            for (b, s) in semi.iter_mut().enumerate() {
                let (mut best, mut bv) = (0, -1.0);
                for j in 0..3 {
                    if !used[j] && m[(b, j)].abs() > bv {
                        bv = m[(b, j)].abs();
                        best = j;
                    }
                }
                used[best] = true;
                *s = e.semi_axes_m[best];
            }
            e.axes_in_body = nalgebra::Rotation3::identity();
            e.semi_axes_m = Vector3::from(semi);
        }
    }
    let mut marker_q: Option<Vec<Vec<f64>>> = None;
    let marker_sframes = if opts.contact.refine_rounds > 0 && opts.contact.refine_marker_poses {
        let mut ws = marker_est.workspace();
        let mut v = Vec::with_capacity(picks.len());
        let mut qs = Vec::with_capacity(picks.len());
        for &i in &picks {
            let q = marker_pose(i, &mut ws)?;
            kin.update(&model, &q).map_err(kin_err)?;
            v.push(StiffnessFrame {
                body_to_world: kin.body_poses().to_vec(),
                measured_force_n: force_n[i],
            });
            qs.push(q);
        }
        marker_q = Some(qs);
        Some(v)
    } else {
        None
    };
    // body poses at the model's neutral (all coordinates zero), for the
    // standing-sole prior
    kin.update(&model, &vec![0.0; model.coordinate_count()])
        .map_err(kin_err)?;
    let neutral_poses = kin.body_poses().to_vec();
    for round in 0..opts.contact.refine_rounds {
        if round > 0 {
            let (f, _, q) = solve_picks(
                &contact,
                ground,
                &mut kin,
                DEFAULT_MARKER_SCALE_PER_M2,
                marker_q.as_deref(),
                true,
            )?;
            sframes = f;
            pick_q = q;
        } else if let Some(m) = &marker_sframes {
            sframes = m.clone();
        }
        let frames: Vec<RefineFrame> = sframes
            .iter()
            .zip(&picks)
            .filter(|(_, &i)| pressure_pa[i].iter().any(|p| *p > 0.0))
            .map(|(f, &i)| RefineFrame {
                body_to_world: &f.body_to_world,
                measured_pa: &pressure_pa[i],
            })
            .collect();
        let mut trial_model = contact.clone();
        let plane = opts
            .contact
            .sole_plane_sd_m
            .map(|sd_m| crate::contact::SolePlane {
                body_to_world_at_neutral: &neutral_poses,
                sd_m,
            });
        match refine_contact_on_plane(
            &mut trial_model,
            &plate,
            &frames,
            ground,
            &opts.contact.refine,
            plane.as_ref(),
        ) {
            Ok(r) => {
                contact = trial_model;
                refinement = Some(r);
            }
            Err(e) => {
                warnings.push(format!(
                    "contact refinement failed ({e}); the placed model is kept"
                ));
                break;
            }
        }
    }
    if let Some(w) = sole_plane_warning(
        opts.contact.sole_plane_sd_m,
        refinement.as_ref().and_then(|r| r.sole_plane_rms_m),
    ) {
        warnings.push(w);
    }
    let mut marker_scale = DEFAULT_MARKER_SCALE_PER_M2;
    match opts.marker_scale {
        MarkerScale::Fixed(s) if s.is_finite() && s > 0.0 => marker_scale = s,
        MarkerScale::Fixed(s) => {
            return Err(EstimateTrialError::Estimator(EstimatorError::NonFinite {
                what: if s.is_finite() {
                    "marker scale (not positive)"
                } else {
                    "marker scale"
                },
            }))
        }
        MarkerScale::Balanced => {}
    }
    if refinement.is_some() || opts.marker_scale == MarkerScale::Balanced {
        // after the refinement: both starts again (the sole changed); the
        // balanced passes then warm-start from these poses
        let (f, ratios, q) = solve_picks(
            &contact,
            ground,
            &mut kin,
            marker_scale,
            Some(marker_q.as_deref().unwrap_or(&pick_q)),
            true,
        )?;
        sframes = f;
        pick_q = q;
        if opts.marker_scale == MarkerScale::Balanced {
            if let Some(m) = median(ratios) {
                marker_scale = m;
                let (f, ratios, _) = solve_picks(
                    &contact,
                    ground,
                    &mut kin,
                    marker_scale,
                    Some(&pick_q),
                    false,
                )?;
                sframes = f;
                if let Some(m) = median(ratios) {
                    marker_scale = m;
                }
            } else {
                warnings.push("no frame balances the marker scale; the default s_M is used".into());
            }
        }
    }
    let refined = refinement.is_some();
    let mut fitted = vec![false; contact.ellipsoids.len()];
    let mut stiff_rms = f64::NAN;
    if refined && !opts.contact.stiffness_from_force_after_refine {
        // the refined split, scaled to the force
        match crate::contact::stiffness::common_force_scale(&contact, &plate, &sframes, ground) {
            Ok(f) if f.is_finite() && f > 0.0 => {
                for e in contact.ellipsoids.iter_mut() {
                    e.stiffness_pa_per_m *= f;
                }
            }
            Ok(_) => warnings.push("the force does not scale the refined stiffnesses".into()),
            Err(e) => warnings.push(format!("stiffness scale failed ({e})")),
        }
        fitted = vec![true; contact.ellipsoids.len()];
        stiff_rms = crate::contact::stiffness::force_rms(&contact, &plate, &sframes, ground)
            .unwrap_or(f64::NAN);
    } else {
        match fit_stiffnesses(&contact, &plate, &sframes, ground) {
            Ok(fit) => {
                stiff_rms = fit.rms_force_error_n;
                for (i, e) in contact.ellipsoids.iter_mut().enumerate() {
                    let k = fit.stiffness_pa_per_m.get(i).copied().unwrap_or(0.0);
                    let ident = fit.identified.get(i).copied().unwrap_or(false);
                    if ident && k.is_finite() && k > 0.0 {
                        e.stiffness_pa_per_m = k;
                        fitted[i] = true;
                    } else if ident {
                        e.stiffness_pa_per_m =
                            STIFFNESS_FLOOR_FRACTION * DEFAULT_STIFFNESS_PA_PER_M;
                    }
                }
            }
            Err(e) => warnings.push(format!(
                "stiffness fit failed ({e}); the default stiffness is used"
            )),
        }
    }
    if !progress(0.1) {
        return Err(EstimateTrialError::Cancelled);
    }

    if let Some((given, h)) = &opts.contact_model {
        contact = given.clone();
        ground = *h;
        fitted = vec![false; contact.ellipsoids.len()];
        warnings.push("a given contact model is used, not the one fitted to the trial".into());
    }
    lap(&mut times.stiffness_s);

    // the stance
    let est = Estimator::new(
        &model,
        &contact,
        &plate,
        ground,
        set,
        weights,
        marker_scale,
        force_scale,
    )
    .map_err(EstimateTrialError::Estimator)?;
    let obs: Vec<FrameObservation> = (0..mframes.len())
        .map(|i| FrameObservation {
            pressure_pa: Some(&pressure_pa[i]),
            markers_m: &markers_m[i],
            vertical_force_n: if has_grf { Some(force_n[i]) } else { None },
        })
        .collect();
    let total = obs.len() as f64;
    let mut cancelled = false;
    let out = estimate_stance_with_progress(
        &est,
        &obs,
        &weights,
        &TrackingOptions::default(),
        &mut |done| {
            let go = progress(0.1 + 0.9 * done as f64 / total);
            cancelled |= !go;
            go
        },
    )
    .map_err(map_est)?;
    if cancelled || out.len() < obs.len() {
        return Err(EstimateTrialError::Cancelled);
    }
    lap(&mut times.stance_s);
    let tracked = est.tracked_markers().to_vec();
    for (i, r) in out.iter().enumerate() {
        let finite = r.cost.is_finite() && r.q.iter().all(|v| v.is_finite());
        let (mut s, mut c) = (0.0, 0usize);
        for m in &tracked {
            if let Some(Some(d)) = r.marker_distance_m.get(m.0) {
                s += d * d;
                c += 1;
            }
        }
        let rms = if c > 0 { (s / c as f64).sqrt() } else { 0.0 };
        if !finite || !(rms <= DIVERGED_MARKER_RMS_M) {
            return Err(EstimateTrialError::Diverged {
                frame: i,
                cost: r.cost,
            });
        }
    }

    // joint angles and outcomes
    let mut angles: PerJointPlane<Vec<f64>> = PerJointPlane::new();
    for r in &out {
        kin.update(&model, &r.q).map_err(kin_err)?;
        for j in FootJoint::ALL {
            let a = joint_angles(&model, &kin, j).ok_or_else(|| EstimateTrialError::Model {
                message: "the model has no standard foot bodies for joint angles".into(),
            })?;
            for p in [Plane::Sagittal, Plane::Coronal, Plane::Transverse] {
                angles
                    .entry(joint_name(j).to_string())
                    .or_default()
                    .entry(plane_name(p).to_string())
                    .or_default()
                    .push(a.get(p).to_degrees());
            }
        }
    }
    let outcomes = StanceOutcomes::from_frames(&angles);
    let frames: Vec<FrameKinematics> = out
        .iter()
        .zip(&mframes)
        .map(|(r, &k)| frame_kinematics(&model, r, input.markers.times_s.get(k).copied()))
        .collect();
    let non_converged_frames: Vec<usize> = out
        .iter()
        .enumerate()
        .filter(|(_, r)| !r.converged)
        .map(|(i, _)| i)
        .collect();
    if !non_converged_frames.is_empty() {
        warnings.push(format!(
            "{} of {} frames did not converge (listed in non_converged_frames)",
            non_converged_frames.len(),
            out.len()
        ));
    }
    let ellipsoids = contact
        .ellipsoids
        .iter()
        .zip(&fitted)
        .map(|(e, &fit)| {
            let rep = reports.iter().find(|r| r.region == e.region);
            EllipsoidSummary {
                region: e.region,
                fit_kind: rep.and_then(|r| r.fit.as_ref().map(|f| f.kind)),
                rejected: rep
                    .map(|r| r.rejected.iter().map(|x| format!("{x:?}")).collect())
                    .unwrap_or_default(),
                points: rep.map_or(0, |r| r.points),
                centre_in_body_m: e.centre_in_body_m.into(),
                semi_axes_m: e.semi_axes_m.into(),
                stiffness_pa_per_m: e.stiffness_pa_per_m,
                stiffness_fitted: fit,
            }
        })
        .collect();
    lap(&mut times.outcomes_s);
    Ok(TrialKinematics {
        side: meta.side,
        marker_set: set,
        coordinate_names: model.coordinates().iter().map(|c| c.name.clone()).collect(),
        coordinate_is_rotation: model
            .coordinates()
            .iter()
            .map(|c| c.kind == AxisKind::Rotation)
            .collect(),
        frames,
        joint_angles_deg: angles,
        outcomes,
        weights,
        first_frame_weights: first_weights,
        marker_scale,
        force_scale_n: force_scale,
        stance: StanceInfo {
            t0_s: t0,
            t1_s: t1,
            frames: mframes,
            pressure_frames: [stance.start_frame, stance.end_frame],
        },
        contact_model: ContactModelSummary {
            ellipsoids,
            missing_regions,
            ground_height_m: ground,
            placement,
            refinement,
            force_source: if has_grf { "grf" } else { "pressure" }.into(),
            stiffness_rms_force_error_n: stiff_rms,
        },
        non_converged_frames,
        warnings,
        contact_full: Some(FullContact {
            model: contact.clone(),
            grid: rec.grid.clone(),
            plate_pose: meta.plate_pose,
            ground_height_m: ground,
        }),
    })
}

/// The warning when the standing-sole prior is strained: the refined
/// pads' lowest points at the model's neutral spread (RMS `rms_m`) more
/// than the prior's `sd_m` about one plane, so the pressure asks for a sole
/// a standing foot would not rest on one floor with at the model's neutral
/// (on the synthetic trials 0.1-0.4 mm against 3 mm).
fn sole_plane_warning(sd_m: Option<f64>, rms_m: Option<f64>) -> Option<String> {
    let (sd, rms) = (sd_m?, rms_m?);
    (rms > sd).then(|| {
        format!(
            "the contact pads' lowest points at the model's neutral pose spread {:.1} mm (RMS) \
             about one plane, more than the {:.1} mm the standing-sole prior allows: the \
             foot's standing pose may differ from the model's neutral, and the midtarsal and \
             TMT angles are less certain",
            rms * 1e3,
            sd * 1e3
        )
    })
}

/// The built-in model for `side` scaled to the footprint's length and
/// width; when scaling refuses the footprint, the unscaled model and a
/// warning.
fn scaled_builtin(
    side: Side,
    fp: &crate::pressure::footprint::Footprint,
) -> (Model, Option<String>) {
    let base = builtin_for_side(side);
    let dims = FootDimensions {
        length_m: fp.length_m,
        width_m: fp.width_m,
        body_mass_kg: None,
    };
    match scale_to_foot(&base, &dims) {
        Ok(m) => (m, None),
        Err(e) => (
            base,
            Some(format!(
                "model not scaled to the footprint ({e}); the built-in size is used"
            )),
        ),
    }
}

/// The model [`estimate_trial`] uses by default (built-in, mirrored for a
/// left foot).
pub fn default_model(input: &TrialInput) -> Model {
    builtin_for_side(input.meta.side)
}

/// The built-in model scaled to the trial's footprint (length and width of
/// the chosen stance's footprint; [`crate::model::scale_to_foot`]); pass it
/// as [`EstimateOptions::model`] to use it.
pub fn scaled_model(input: &TrialInput) -> Result<Model, EstimateTrialError> {
    let analysis = crate::pressure::analyse(
        input.pressure,
        &crate::analysis::analysis_options(input.meta),
    )
    .map_err(|e| EstimateTrialError::Pressure {
        message: e.to_string(),
    })?;
    Ok(scaled_builtin(input.meta.side, &analysis.footprint).0)
}

fn map_est(e: EstimatorError) -> EstimateTrialError {
    match e {
        EstimatorError::TooFewMarkers { got } => EstimateTrialError::MarkersMissing {
            set: String::new(),
            missing: vec![format!(
                "a frame has {got} tracked shank markers, at least 3 are needed"
            )],
        },
        e => EstimateTrialError::Estimator(e),
    }
}

fn frame_kinematics(model: &Model, r: &FrameEstimate, time_s: Option<f64>) -> FrameKinematics {
    FrameKinematics {
        time_s: time_s.unwrap_or(f64::NAN),
        q: r.q.clone(),
        converged: r.converged,
        iterations: r.iterations,
        f_pp: r.f_pp,
        f_m: r.f_m,
        f_f: r.f_f,
        f_k: r.f_k,
        marker_residuals_m: model
            .markers()
            .iter()
            .zip(&r.marker_distance_m)
            .filter_map(|(m, d)| d.map(|d| (m.name.clone(), d)))
            .collect(),
    }
}

/// The plate pose must put the footprint under the foot markers at 50 %
/// stance: horizontally within [`PLATE_MARKER_TOLERANCE_M`] of the tracked
/// foot markers' centroid, and the lowest of them at most
/// [`PLATE_MARKER_MAX_HEIGHT_M`] above (or 5 cm below) the plate surface.
fn check_plate_pose(
    model: &Model,
    set: MarkerSet,
    meta: &TrialMetadata,
    centroid_plate_m: &[f64; 2],
    markers: &[Option<Vector3<f64>>],
) -> Result<(), EstimateTrialError> {
    let pose = &meta.plate_pose;
    let origin = Vector3::from(pose.origin);
    let up = Vector3::y();
    let fp = origin
        + Vector3::from(pose.row_axis) * centroid_plate_m[0]
        + Vector3::from(pose.col_axis) * centroid_plate_m[1];
    let mut sum = Vector3::zeros();
    let mut lowest = f64::INFINITY;
    let mut count = 0usize;
    for name in set.foot_markers() {
        let Some(p) = model
            .marker_id(name)
            .and_then(|id| markers.get(id.0).copied().flatten())
        else {
            continue;
        };
        sum += p;
        count += 1;
        lowest = lowest.min((p - origin).dot(&up));
    }
    if count == 0 {
        return Ok(());
    }
    let c = sum / count as f64;
    let d = c - fp;
    let horizontal = (d - up * d.dot(&up)).norm();
    if !(horizontal <= PLATE_MARKER_TOLERANCE_M) {
        return Err(EstimateTrialError::PlatePoseInconsistent {
            reason: format!(
                "at 50 % stance the footprint's centre is {horizontal:.2} m (horizontally) from the foot markers; a foot over the plate puts them within {PLATE_MARKER_TOLERANCE_M} m"
            ),
            distance_m: horizontal,
        });
    }
    if !(-0.05..=PLATE_MARKER_MAX_HEIGHT_M).contains(&lowest) {
        return Err(EstimateTrialError::PlatePoseInconsistent {
            reason: format!(
                "at 50 % stance the lowest foot marker is {lowest:.2} m above the plate surface; it should be a few centimetres"
            ),
            distance_m: lowest,
        });
    }
    Ok(())
}

impl TrialKinematics {
    /// All coordinates as an OpenSim motion table: rotations in degrees,
    /// translations in metres, `inDegrees=yes`, one row per marker frame of
    /// stance, the model's coordinate names.
    pub fn to_mot(&self) -> MotTable {
        let mut rows = Vec::with_capacity(self.frames.len() * self.coordinate_names.len());
        for f in &self.frames {
            for (j, v) in f.q.iter().enumerate() {
                let rot = self.coordinate_is_rotation.get(j).copied().unwrap_or(false);
                rows.push(if rot { v.to_degrees() } else { *v });
            }
        }
        MotTable {
            name: "podokin_kinematics".into(),
            column_names: self.coordinate_names.clone(),
            times_s: self.frames.iter().map(|f| f.time_s).collect(),
            rows,
            in_degrees: true,
        }
    }

    /// CSV: `time_s`, every coordinate (`_deg` or `_m`), then the joint
    /// angles (`JOINT_PLANE_deg`), `converged`, `iterations`, `f_pp`, `f_m`,
    /// `f_f`, `f_k`; one row per marker frame of stance.
    pub fn to_csv(&self) -> String {
        use std::fmt::Write;
        let mut s = String::from("time_s");
        for (j, n) in self.coordinate_names.iter().enumerate() {
            let rot = self.coordinate_is_rotation.get(j).copied().unwrap_or(false);
            let _ = write!(s, ",{n}_{}", if rot { "deg" } else { "m" });
        }
        let curves: Vec<(String, &Vec<f64>)> = self
            .joint_angles_deg
            .iter()
            .flat_map(|(j, planes)| planes.iter().map(move |(p, v)| (format!("{j}_{p}_deg"), v)))
            .collect();
        for (n, _) in &curves {
            let _ = write!(s, ",{n}");
        }
        s.push_str(",converged,iterations,f_pp,f_m,f_f,f_k\n");
        for (i, f) in self.frames.iter().enumerate() {
            let _ = write!(s, "{}", f.time_s);
            for (j, v) in f.q.iter().enumerate() {
                let rot = self.coordinate_is_rotation.get(j).copied().unwrap_or(false);
                let _ = write!(s, ",{}", if rot { v.to_degrees() } else { *v });
            }
            for (_, v) in &curves {
                let _ = write!(s, ",{}", v.get(i).copied().unwrap_or(f64::NAN));
            }
            let _ = writeln!(
                s,
                ",{},{},{},{},{},{}",
                f.converged, f.iterations, f.f_pp, f.f_m, f.f_f, f.f_k
            );
        }
        s
    }
}

/// Why the CLI's `estimate` failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CliError {
    /// A file could not be read or written.
    #[error("{path}: {message}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The OS error.
        message: String,
    },
    /// A file could not be parsed.
    #[error("{path}: {message}")]
    Parse {
        /// The path.
        path: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// A bad argument.
    #[error("{0}")]
    Usage(String),
    /// The estimate failed.
    #[error("{} ({})", .0, .0.code())]
    Estimate(EstimateTrialError),
}

fn read(path: &Path) -> Result<Vec<u8>, CliError> {
    std::fs::read(path).map_err(|e| CliError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

fn parse_err(path: &Path, e: impl std::fmt::Display) -> CliError {
    CliError::Parse {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// `podokin estimate`: reads the files, runs [`estimate_trial`] and writes
/// `out_dir/kinematics.mot` (all coordinates, rotations in degrees, one row
/// per marker frame of stance), `out_dir/summary.json` (the whole
/// [`TrialKinematics`], with the full contact model `podokin predict`
/// needs) and, for an `.osim` model, a copy as `out_dir/model.osim`. `model`: `None` or `"builtin"` for the built-in
/// model (mirrored for a left foot, scaled to the footprint), else an
/// `.osim` file used as is. `side`: else the pressure file's. Without
/// `plate_pose` the default pose applies (CONVENTIONS.md: origin 0, rows
/// along lab x, columns along lab z). Returns a one-paragraph summary.
#[allow(clippy::too_many_arguments)]
pub fn run_estimate_cli(
    pressure: &Path,
    markers: &Path,
    grf: Option<&Path>,
    marker_set: Option<&str>,
    model: Option<&str>,
    plate_pose: Option<&Path>,
    side: Option<Side>,
    out_dir: &Path,
) -> Result<String, CliError> {
    let prec = crate::formats::read_pressure(&read(pressure)?, None)
        .map_err(|e| parse_err(pressure, e))?
        .recording;
    let mrec = crate::formats::read_markers(&read(markers)?, None)
        .map_err(|e| parse_err(markers, e))?
        .trajectories;
    let frec = match grf {
        Some(p) => Some(
            crate::formats::read_forces(&read(p)?, None)
                .map_err(|e| parse_err(p, e))?
                .forces,
        ),
        None => None,
    };
    let set = match marker_set {
        None => MarkerSet::Pige,
        Some(s) => MarkerSet::parse(s).ok_or_else(|| {
            CliError::Usage(format!(
                "--marker-set {s}: expected mo, amp, pig, pige, 2m or 1m"
            ))
        })?,
    };
    let mut model_xml = None;
    let model = match model {
        None | Some("builtin") => None,
        Some(path) => {
            let p = Path::new(path);
            let xml = String::from_utf8(read(p)?).map_err(|e| parse_err(p, e))?;
            let m = crate::model::import_osim(&xml)
                .map_err(|e| parse_err(p, e))?
                .0;
            model_xml = Some(xml);
            Some(m)
        }
    };
    let pose = match plate_pose {
        None => crate::trial::PlatePose::default(),
        Some(p) => crate::trial::parse_plate_pose(&read(p)?).map_err(|e| parse_err(p, e))?,
    };
    let side = side.or(prec.side).ok_or_else(|| {
        CliError::Usage("--side L|R is needed: the pressure file does not state the foot".into())
    })?;
    let meta = TrialMetadata {
        side,
        condition: String::new(),
        marker_set: crate::trial::MarkerSetName::Pige,
        marker_map: BTreeMap::new(),
        plate_pose: pose,
        pressure_start_s: 0.0,
        units: BTreeMap::new(),
        stance: None,
    };
    let input = TrialInput {
        pressure: &prec,
        markers: &mrec,
        forces: frec.as_ref(),
        meta: &meta,
    };
    let opts = EstimateOptions {
        model,
        marker_set: Some(set),
        ..EstimateOptions::default()
    };
    let k = estimate_trial(&input, &opts, &mut |_| true).map_err(CliError::Estimate)?;
    std::fs::create_dir_all(out_dir).map_err(|e| CliError::Io {
        path: out_dir.to_path_buf(),
        message: e.to_string(),
    })?;
    let mut mot = Vec::new();
    crate::formats::write_mot(&k.to_mot(), &mut mot);
    let write = |name: &str, bytes: &[u8]| {
        let p = out_dir.join(name);
        std::fs::write(&p, bytes).map_err(|e| CliError::Io {
            path: p,
            message: e.to_string(),
        })
    };
    write("kinematics.mot", &mot)?;
    let json = serde_json::to_vec_pretty(&k).map_err(|e| CliError::Usage(e.to_string()))?;
    write("summary.json", &json)?;
    // `podokin predict --trial out_dir` simulates on the same model.
    if let Some(xml) = &model_xml {
        write("model.osim", xml.as_bytes())?;
    }
    Ok(format!(
        "estimated {} frames of stance ({:.3}-{:.3} s) with marker set {}; {} did not converge; wrote {} and {}",
        k.frames.len(),
        k.stance.t0_s,
        k.stance.t1_s,
        k.marker_set.name(),
        k.non_converged_frames.len(),
        out_dir.join("kinematics.mot").display(),
        out_dir.join("summary.json").display()
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recording::{PressureFormat, PressureGrid};

    #[test]
    fn a_strained_standing_sole_prior_is_a_warning() {
        assert_eq!(sole_plane_warning(Some(0.003), Some(0.0004)), None);
        assert_eq!(sole_plane_warning(None, Some(0.01)), None);
        assert_eq!(sole_plane_warning(Some(0.003), None), None);
        let w = sole_plane_warning(Some(0.003), Some(0.0052)).unwrap();
        assert!(
            w.contains("5.2 mm") && w.contains("3.0 mm") && w.contains("standing-sole prior"),
            "{w}"
        );
    }

    #[test]
    fn resampling_is_linear_between_frames_and_clamped_outside() {
        let rec = PressureRecording {
            grid: PressureGrid {
                rows: 1,
                cols: 2,
                row_pitch_m: 0.01,
                col_pitch_m: 0.01,
                first_cell: (0, 0),
                active: vec![true; 2],
            },
            times_s: vec![0.0, 0.004, 0.008],
            frames_pa: vec![0.0, 10.0, 100.0, 30.0, 200.0, -1.0],
            peak_pa: None,
            placement: SensorPlacement::FloorPlate,
            side: None,
            format: PressureFormat::PodokinJson,
        };
        let mut out = [0.0; 2];
        assert!(resample_pressure(&rec, 0.001, &mut out));
        assert!((out[0] - 25.0).abs() < 1e-9 && (out[1] - 15.0).abs() < 1e-9);
        assert!(resample_pressure(&rec, 0.006, &mut out));
        // the inactive reading -1 counts as 0
        assert!((out[0] - 150.0).abs() < 1e-9 && (out[1] - 15.0).abs() < 1e-9);
        assert!(resample_pressure(&rec, -1.0, &mut out));
        assert_eq!(out, [0.0, 10.0]);
        assert!(resample_pressure(&rec, 9.0, &mut out));
        assert_eq!(out, [200.0, 0.0]);
        assert!(!resample_pressure(&rec, 0.0, &mut [0.0; 3]));
    }
}
