//! What the trial pipeline ([`super::pipeline`]) returns: the kinematics of
//! every marker frame of stance with the contact model and outcomes, and
//! why a trial could not be estimated.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::{EstimatorError, MarkerSet, Weights};
use crate::contact::{ContactModel, FitKind, PlacementReport, RefineReport, Region};
use crate::formats::MotTable;
use crate::outcomes::{PerJointPlane, StanceOutcomes};
use crate::recording::Side;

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
    /// JOINT -> PLANE -> one angle per frame, degrees (docs/conventions.md signs).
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
    /// The patient calibration the sole came from
    /// ([`crate::estimator::pipeline::calibrate`]); `None`: the sole was
    /// fitted to this trial alone (uncalibrated).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibration: Option<crate::estimator::pipeline::calibrate::AppliedCalibration>,
    /// Every ligament's elongation over stance from its neutral length
    /// ([`crate::ligaments`]); `None` in results stored before it was kept.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ligaments: Option<crate::ligaments::LigamentElongations>,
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
    /// A static trial's foot is partly off the plate.
    #[error("the foot is partly off the plate: {loaded_edge_cells} loaded readings lie on the plate's outer rows or columns; stand with the whole foot inside the plate")]
    FootOffPlate {
        /// Loaded edge cells, summed over the frames.
        loaded_edge_cells: usize,
    },
    /// A static trial carries too little load.
    #[error("the plate carried {mean_force_n:.0} N on average{}; stand with about half the body weight on the plate foot", fraction_of_body_weight.map(|f| format!(" ({:.0} % of body weight)", f * 100.0)).unwrap_or_default())]
    NoLoad {
        /// Mean plate force, N.
        mean_force_n: f64,
        /// That over body weight, when known.
        fraction_of_body_weight: Option<f64>,
    },
    /// A static trial's person moved.
    #[error("the person did not stand still: marker {marker} moved {:.0} mm from its mean position (at most {:.0} mm); record the static trial again, standing still", excursion_m * 1e3, crate::estimator::pipeline::STATIC_MAX_MARKER_EXCURSION_M * 1e3)]
    NotStill {
        /// The marker that moved most.
        marker: String,
        /// Its largest excursion, m.
        excursion_m: f64,
    },
    /// A calibration does not fit the trial (other foot, other model).
    #[error("the calibration does not fit this trial: {reason}")]
    CalibrationMismatch {
        /// Why.
        reason: String,
    },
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
            Self::FootOffPlate { .. } => "calibration.foot_off_plate",
            Self::NoLoad { .. } => "calibration.no_load",
            Self::NotStill { .. } => "calibration.not_still",
            Self::CalibrationMismatch { .. } => "calibration.mismatch",
            Self::Estimator(_) => "estimate.failed",
        }
    }

    /// The message shown to the user.
    pub fn user_message(&self) -> String {
        self.to_string()
    }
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
