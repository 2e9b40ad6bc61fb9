//! The trial-level pipeline (docs/method.md 4 and 5, docs/conventions.md "Time"):
//! one uploaded trial (pressure, markers, optional GRF, metadata) in, all
//! 14 coordinates and the joint angles of every marker frame of stance out.
//!
//! One stage a file, a [`TrialContext`] handed from stage to stage, the
//! result types in [`crate::estimator::result`]:
//! 1. [`stance`]: in-shoe recordings refused (the contact model needs a
//!    floor plate), the marker set and its markers checked, the pressure
//!    analysis ([`crate::pressure::analyse`]) with its chosen stance and the
//!    marker frames inside it;
//! 2. [`observe`]: markers, pressure and GRF on those marker frames
//!    (pressure frame k at `pressure_start_s + t_k` on the marker clock,
//!    linear interpolation: [`resample_pressure`],
//!    [`resample_vertical_force`]); then the model (the built-in model,
//!    mirrored for a left foot, or the caller's) and the plate pose checked
//!    against the markers (the footprint must lie under the foot markers);
//! 3. [`contact_build`]: the contact model from the trial's own pressure:
//!    virtual points, one ellipsoid per pad the summed pressure shows (by
//!    default; [`crate::contact::pads`], our addition where docs/method.md 4.4
//!    fits one per region), attached at the 50 % stance pose and placed
//!    against that frame's pressure; the pose and the placement are solved
//!    together by alternation (pose from the tracked markers with the strong
//!    first-frame prior -> placement -> pose from markers + pressure ->
//!    placement again; docs/method.md 4.5);
//! 4. [`stiffness`]: on ten evenly spaced stance frames: by default the
//!    ellipsoids are refined against those frames' pressure in Pa
//!    ([`crate::contact::refine_contact_on_plane`]: centres, semi-axes,
//!    stiffnesses, with the standing-sole prior that the pads' lowest
//!    points share one plane at the model's neutral pose; our addition,
//!    [`ContactBuildOptions`]) in two rounds, the first at poses from the
//!    markers alone, the second at poses from markers + pressure with the
//!    refined sole; then the marker scale s_M is balanced ([`MarkerScale`])
//!    and the stiffnesses scaled by one common factor to the GRF, else to
//!    the pressure-derived force (sum of p times cell area); without
//!    refinement (`refine_rounds` 0, the thesis' pipeline) each stiffness is
//!    fitted to that force;
//! 5. [`track`]: [`crate::estimator::estimate_stance_with_progress`] over
//!    the stance, every frame checked for divergence;
//! 6. [`outcomes`]: joint angles per frame, the stance outcomes
//!    ([`crate::outcomes`]) and the result.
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

pub mod calibrate;
pub mod contact_build;
pub mod observe;
mod options;
pub mod outcomes;
pub mod pad_scale;
pub mod stance;
pub mod stiffness;
pub mod track;

use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

pub use calibrate::{
    calibrate_sole, AppliedCalibration, CalibrateOptions, Calibration, CalibrationPrior,
    CalibrationSummary,
    CALIBRATION_SCHEMA_VERSION, STATIC_MAX_MARKER_EXCURSION_M,
};
pub use contact_build::fit_diagnosis;
pub use observe::{resample_pressure, resample_vertical_force};
pub use options::{
    ContactBuildOptions, EstimateOptions, MarkerScale, RecordingSetup, TrialInput,
    DEFAULT_SOLE_PLANE_SD_M,
};

use super::result::{EstimateTrialError, TrialKinematics};
use super::{
    first_frame_start, reweight_prior, Estimator, EstimatorError, EstimatorWorkspace,
    FrameObservation, MarkerSet, Weights, DEFAULT_MARKER_SCALE_PER_M2, DEFAULT_PRIOR_WEIGHT,
    FIRST_FRAME_PRIOR_WEIGHT,
};
use crate::contact::stiffness::evenly_spaced_frames;
use crate::contact::{ContactModel, ContactPlate, StiffnessFrame};
use crate::model::{builtin_for_side, scale_to_foot, FootDimensions, KinematicsWorkspace, Model};
use crate::recording::Side;
use observe::Observations;
use stance::TrialStance;

/// Stance frames the stiffness fit uses (thesis appendix A.2: ten).
pub const STIFFNESS_FRAMES: usize = 10;
/// A fitted stiffness at the bound 0 is replaced by this fraction of
/// [`crate::contact::DEFAULT_STIFFNESS_PA_PER_M`] (our choice: an ellipsoid
/// must stay a valid spring; 5 % keeps it nearly unloaded).
pub const STIFFNESS_FLOOR_FRACTION: f64 = 0.05;
/// RMS tracked-marker distance, m, above which a frame is called diverged
/// (our choice: ten times the largest skin-marker artefact of docs/method.md 8).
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

/// A stopwatch whose laps fill [`StageTimes`]' slots.
pub(crate) struct Lap(std::time::Instant);

impl Lap {
    fn start() -> Lap {
        Lap(std::time::Instant::now())
    }

    /// Writes the time since the last lap into `slot`.
    pub(crate) fn lap(&mut self, slot: &mut f64) {
        let now = std::time::Instant::now();
        *slot = (now - self.0).as_secs_f64();
        self.0 = now;
    }
}

/// What the stages share: the trial, its stance on the marker frames, the
/// model, the plate and the weights. Built by stages 1-2; read by the
/// others, which add only warnings.
pub(crate) struct TrialContext<'a> {
    /// The trial.
    pub input: &'a TrialInput<'a>,
    /// Its marker set.
    pub set: MarkerSet,
    /// The model (never changed after stage 2).
    pub model: Model,
    /// Stage 1.
    pub stance: TrialStance,
    /// Stage 2.
    pub obs: Observations,
    /// The plate in the lab.
    pub plate: ContactPlate,
    /// The stiffness frames (indices into the stance's frames).
    pub picks: Vec<usize>,
    /// Weights from the second frame on.
    pub weights: Weights,
    /// Weights of the first frame (stronger prior).
    pub first_weights: Weights,
    /// Weights of the contact-building solves: no force term before the
    /// stiffnesses are known, the first frame's prior.
    pub shape_weights: Weights,
    /// Things the user should know.
    pub warnings: Vec<String>,
    /// The prior's centre (a calibrated patient's standing pose,
    /// [`calibrate::CalibrationPrior::standing_prior`]); None: the model's
    /// neutral.
    pub prior_centre: Option<Vec<f64>>,
}

/// The weights of the marker-only poses: markers and the strong prior.
pub(crate) const MARKER_ONLY_WEIGHTS: Weights = Weights {
    pressure: 0.0,
    markers: 1.0 - FIRST_FRAME_PRIOR_WEIGHT,
    force: 0.0,
    prior: FIRST_FRAME_PRIOR_WEIGHT,
};

/// The poses of the stiffness frames solved with one contact model.
pub(crate) struct PickSolves {
    /// Body poses and measured force per frame.
    pub frames: Vec<StiffnessFrame>,
    /// f_pp / (unit-scale f_M) per frame where both are positive.
    pub ratios: Vec<f64>,
    /// The coordinates per frame.
    pub q: Vec<Vec<f64>>,
}

impl<'a> TrialContext<'a> {
    /// Stages 1-2 (module docs).
    fn open(
        input: &'a TrialInput<'a>,
        opts: &EstimateOptions,
        progress: &mut dyn FnMut(f64) -> bool,
        lap: &mut Lap,
        times: &mut StageTimes,
    ) -> Result<TrialContext<'a>, EstimateTrialError> {
        let set = stance::marker_set(input, opts)?;
        let mut warnings = Vec::new();
        let names = stance::marker_names(input, set)?;
        let stance = stance::find_stance(input)?;
        warnings.extend(stance.analysis.warnings.iter().cloned());
        lap.lap(&mut times.analysis_s);
        // the model (see [`EstimateOptions::model`] for why not scaled by default)
        let model = match &opts.model {
            Some(m) => m.clone(),
            None => builtin_for_side(input.setup.side),
        };
        if !progress(0.02) {
            return Err(EstimateTrialError::Cancelled);
        }
        let obs = observe::observe(input, &names, &model, set, &stance, &mut warnings)?;
        lap.lap(&mut times.observations_s);
        let plate = ContactPlate::new(&input.pressure.grid, input.setup.plate_pose).map_err(|e| {
            EstimateTrialError::PlatePoseInconsistent {
                reason: e.to_string(),
                distance_m: f64::NAN,
            }
        })?;
        let n = stance.marker_frames.len();
        contact_build::check_plate_pose(
            &model,
            set,
            &input.setup.plate_pose,
            &stance.analysis.footprint.centroid_m,
            &obs.markers_m[n / 2],
        )?;
        let weights = Weights::for_set(set, obs.has_grf, DEFAULT_PRIOR_WEIGHT);
        Ok(TrialContext {
            input,
            set,
            picks: evenly_spaced_frames(0..n, STIFFNESS_FRAMES),
            first_weights: reweight_prior(&weights, FIRST_FRAME_PRIOR_WEIGHT),
            shape_weights: reweight_prior(
                &Weights::for_set(set, false, DEFAULT_PRIOR_WEIGHT),
                FIRST_FRAME_PRIOR_WEIGHT,
            ),
            weights,
            model,
            stance,
            obs,
            plate,
            warnings,
            prior_centre: None,
        })
    }

    /// An estimator of this trial with `contact`, its prior centred as the
    /// context says.
    pub fn estimator<'e>(
        &'e self,
        contact: &'e ContactModel,
        ground_m: f64,
        weights: Weights,
        marker_scale: f64,
    ) -> Result<Estimator<'e>, EstimateTrialError> {
        let est = Estimator::new(
            &self.model,
            contact,
            &self.plate,
            ground_m,
            self.set,
            weights,
            marker_scale,
            self.obs.force_scale_n,
        )
        .map_err(EstimateTrialError::Estimator)?;
        match &self.prior_centre {
            None => Ok(est),
            Some(c) => est.with_prior_centre(c).map_err(EstimateTrialError::Estimator),
        }
    }

    /// Number of marker frames of stance.
    pub fn frame_count(&self) -> usize {
        self.stance.marker_frames.len()
    }

    /// The estimator of the marker-only poses (no contact, no pressure).
    pub fn marker_only_estimator<'e>(
        &'e self,
        no_contact: &'e ContactModel,
    ) -> Result<Estimator<'e>, EstimateTrialError> {
        self.estimator(no_contact, 0.0, MARKER_ONLY_WEIGHTS, DEFAULT_MARKER_SCALE_PER_M2)
    }

    /// Frame `i`'s pose from the tracked markers alone, solved from the
    /// neutral pose placed on them, with the strong prior.
    pub fn marker_pose(
        &self,
        est: &Estimator,
        i: usize,
        ws: &mut EstimatorWorkspace,
    ) -> Result<Vec<f64>, EstimateTrialError> {
        let obs = FrameObservation {
            pressure_pa: None,
            markers_m: &self.obs.markers_m[i],
            vertical_force_n: None,
        };
        let q_start = first_frame_start(est, &obs, ws).map_err(map_est)?;
        Ok(est
            .solve_frame(&obs, &q_start, &MARKER_ONLY_WEIGHTS, &[], ws)
            .map_err(map_est)?
            .q)
    }

    /// The body poses of each coordinate vector.
    pub fn poses_of(
        &self,
        qs: &[Vec<f64>],
        kin: &mut KinematicsWorkspace,
    ) -> Result<Vec<Vec<Isometry3<f64>>>, EstimateTrialError> {
        qs.iter()
            .map(|q| {
                kin.update(&self.model, q).map_err(kin_err)?;
                Ok(kin.body_poses().to_vec())
            })
            .collect()
    }

    /// The stiffness frames' poses (markers + pressure, `shape_weights`)
    /// with `contact` and s_M `marker_scale`, from `starts` (one start per
    /// frame) besides the neutral one: with `neutral` true both are solved
    /// and the solution of lower cost kept, so that which of two nearby
    /// minima a frame lands in does not hang on rounding (the same trial
    /// read from files or from memory could settle 6 deg apart in
    /// midtarsal AP); false: that start only, a warm start.
    pub fn solve_picks(
        &self,
        contact: &ContactModel,
        ground_m: f64,
        kin: &mut KinematicsWorkspace,
        marker_scale: f64,
        starts: Option<&[Vec<f64>]>,
        neutral: bool,
    ) -> Result<PickSolves, EstimateTrialError> {
        let est = self.estimator(contact, ground_m, self.shape_weights, marker_scale)?;
        let mut ws = est.workspace();
        let n = self.picks.len();
        let mut out = PickSolves {
            frames: Vec::with_capacity(n),
            ratios: Vec::with_capacity(n),
            q: Vec::with_capacity(n),
        };
        for (k, &i) in self.picks.iter().enumerate() {
            let obs = FrameObservation {
                pressure_pa: Some(&self.obs.pressure_pa[i]),
                markers_m: &self.obs.markers_m[i],
                vertical_force_n: None,
            };
            let given = starts.and_then(|s| s.get(k));
            let w = &self.shape_weights;
            let mut r = match given {
                Some(q0) if !neutral => est.solve_frame(&obs, q0, w, &[], &mut ws).map_err(map_est)?,
                _ => {
                    let start = first_frame_start(&est, &obs, &mut ws).map_err(map_est)?;
                    est.solve_frame(&obs, &start, w, &[], &mut ws)
                        .map_err(map_est)?
                }
            };
            if let (Some(q0), true) = (given, neutral) {
                let other = est.solve_frame(&obs, q0, w, &[], &mut ws).map_err(map_est)?;
                if other.cost < r.cost {
                    r = other;
                }
            }
            if r.f_pp > 0.0 && r.f_m > 0.0 {
                out.ratios.push(r.f_pp / (r.f_m / marker_scale));
            }
            kin.update(&self.model, &r.q).map_err(kin_err)?;
            out.frames.push(StiffnessFrame {
                body_to_world: kin.body_poses().to_vec(),
                measured_force_n: self.obs.force_n[i],
            });
            out.q.push(r.q);
        }
        Ok(out)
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
pub fn estimate_trial_timed(
    input: &TrialInput,
    opts: &EstimateOptions,
    progress: &mut dyn FnMut(f64) -> bool,
    times: &mut StageTimes,
) -> Result<TrialKinematics, EstimateTrialError> {
    let mut lap = Lap::start();
    let mut ctx = TrialContext::open(input, opts, progress, &mut lap, times)?;
    let mut kin = KinematicsWorkspace::new(&ctx.model);
    let (sole, applied) = match &opts.calibration {
        None => {
            let placed =
                contact_build::place_sole(&mut ctx, &opts.contact, &mut kin, &mut lap, times)?;
            if !progress(0.06) {
                return Err(EstimateTrialError::Cancelled);
            }
            lap.lap(&mut times.placement_s);
            (stiffness::stiffen(&mut ctx, opts, placed, &mut kin)?, None)
        }
        Some(cal) => {
            if opts.calibration_prior.standing_prior {
                ctx.prior_centre = Some(calibrate::standing_prior_centre(&ctx, cal));
            }
            let (sole, applied) = calibrate::calibrated_sole(&mut ctx, opts, cal, &mut kin)?;
            (sole, Some(applied))
        }
    };
    if !progress(0.1) {
        return Err(EstimateTrialError::Cancelled);
    }
    lap.lap(&mut times.stiffness_s);
    let out = track::track_stance(&ctx, &sole, progress)?;
    lap.lap(&mut times.stance_s);
    let k = outcomes::assemble(ctx, sole, applied, &out, &mut kin)?;
    lap.lap(&mut times.outcomes_s);
    Ok(k)
}

pub(crate) fn contact_err(e: impl std::fmt::Display) -> EstimateTrialError {
    EstimateTrialError::ContactModel {
        message: e.to_string(),
    }
}

pub(crate) fn kin_err(e: crate::model::KinematicsError) -> EstimateTrialError {
    EstimateTrialError::Estimator(EstimatorError::Kinematics {
        message: e.to_string(),
    })
}

pub(crate) fn map_est(e: EstimatorError) -> EstimateTrialError {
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
    builtin_for_side(input.setup.side)
}

/// The built-in model scaled to the trial's footprint (length and width of
/// the chosen stance's footprint; [`crate::model::scale_to_foot`]); pass it
/// as [`EstimateOptions::model`] to use it.
pub fn scaled_model(input: &TrialInput) -> Result<Model, EstimateTrialError> {
    let analysis = crate::pressure::analyse(input.pressure, &input.setup.analysis)
    .map_err(|e| EstimateTrialError::Pressure {
        message: e.to_string(),
    })?;
    Ok(scaled_builtin(input.setup.side, &analysis.footprint).0)
}
