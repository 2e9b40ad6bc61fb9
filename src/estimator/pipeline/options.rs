//! The pipeline's inputs and options.

use serde::{Deserialize, Serialize};

use std::collections::BTreeMap;

use crate::contact::{ContactModel, FitOptions, PlatePose, RefineOptions, VirtualPointOptions};
use crate::model::Model;
use crate::pressure::AnalysisOptions;
use crate::recording::{ForceRecording, MarkerTrajectories, PressureRecording, Side};

use super::super::MarkerSet;

/// How a trial was recorded, beyond its recordings: what the pipeline needs
/// to know and the files do not say. The service builds it from the upload
/// metadata (`crate::analysis::recording_setup`, docs/conventions.md); the
/// science takes only this.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordingSetup {
    /// The foot on the plate.
    pub side: Side,
    /// The plate's pose in the lab frame (docs/conventions.md).
    pub plate_pose: PlatePose,
    /// Time of the pressure file's first frame on the marker clock, s.
    pub pressure_start_s: f64,
    /// The marker set recorded; None = none the estimator can use (then
    /// [`EstimateOptions::marker_set`] must say one).
    pub marker_set: Option<MarkerSet>,
    /// The marker file's names mapped to the thesis' names (names not in it
    /// are the thesis' already).
    pub marker_map: BTreeMap<String, String>,
    /// The pressure analysis' options (stance threshold and choice, side).
    pub analysis: AnalysisOptions,
}

/// One trial's inputs (marker names are the file's; `setup.marker_map`
/// maps them to the thesis' names).
#[derive(Debug, Clone, Copy)]
pub struct TrialInput<'a> {
    /// Pressure, pressure clock.
    pub pressure: &'a PressureRecording,
    /// Markers, marker clock (the trial's clock), m.
    pub markers: &'a MarkerTrajectories,
    /// GRF, marker clock, if recorded.
    pub forces: Option<&'a ForceRecording>,
    /// How it was recorded.
    pub setup: &'a RecordingSetup,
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
    /// The patient's calibrated sole ([`super::calibrate`]): used instead
    /// of a sole fitted to this trial (stages 3-4 then only scale its
    /// stiffnesses to the trial's force); None = uncalibrated.
    pub calibration: Option<super::calibrate::Calibration>,
    /// How a calibrated sole is adapted to the trial.
    pub calibration_prior: super::calibrate::CalibrationPrior,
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
    /// The virtual points (docs/method.md 4.1-4.2).
    pub virtual_points: VirtualPointOptions,
    /// The quadric fits (docs/method.md 4.4).
    pub fit: FitOptions,
    /// Stance fractions (0 = first, 1 = last estimated frame) of the frames
    /// the placement matches at once (docs/method.md 4.5 and appendix A.1:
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
    /// force (docs/method.md 4.6 as is). When false, the refined stiffnesses'
    /// split between regions (from the pressure in Pa, which sees each
    /// region) is kept and only their common scale is fitted to the force
    /// (least squares, one factor): the force alone cannot split itself
    /// between regions that load together.
    pub stiffness_from_force_after_refine: bool,
    /// Several ellipsoids per region where the summed pressure shows
    /// several pads ([`crate::contact::pads`]); None = one per region
    /// (docs/method.md 4.4). Default: the pads of [`crate::contact::PadOptions`]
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
