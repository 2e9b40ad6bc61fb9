//! estimator: full foot kinematics from pressure and a few markers
//! (docs/method.md 5 and 8; thesis 5.3.4, (5.3)-(5.5), (6.7)-(6.8)).
//!
//! Per frame i, q_i minimises f_i = w_P f_pp + w_M f_M + w_F f_F + w_K f_K
//! within the coordinate ranges ([`solver`]); the marker sets and their
//! weights are in [`marker_sets`]; [`estimate_stance`] runs the frames:
//! frame i starts from frame i-1 (plus its velocity), the first frame from
//! the neutral pose placed on the tracked markers (shank pose first with the
//! foot coordinates held at zero, then all coordinates with a stronger
//! prior), never from a full marker set.
//!
//! Known limits: the prior (w_K) biases the optimum towards neutral by a
//! fraction of a degree on noise-free data (tests measure 0.03-0.8 deg;
//! more on the midtarsal and TMT coordinates, whose prior uses their 12 deg
//! walking range); with PiGe, a frame
//! missing DFI leaves the MTP coordinates to the pressure alone (3 deg off
//! in the tracking test); the 0/0 deficit pulls every ellipsoid with a
//! footprint over the plate, whether or not its region is loaded. The
//! trial pipeline is [`pipeline`]; its accuracy on synthetic trials with their
//! own soles and marker artefacts ([`crate::accuracy`], docs/accuracy.md) meets
//! the PiGe goal on all 8 foot coordinates on each of seven sets of 20
//! trials. The absolute midtarsal AP angle is barely seen by the PiGe
//! markers: the pressure tells it only through a sole held to the model's
//! anatomy by the standing-sole prior ([`crate::contact::SolePlane`]),
//! whose assumption the synthetic trials share, so that coordinate is the
//! one to check first on real recordings.

pub mod bench;
pub mod marker_sets;
pub mod pipeline;
pub mod result;
pub mod solver;

pub use marker_sets::{
    thesis_names, UnknownMappedMarker, MarkerSet, Weights, DEFAULT_PRIOR_WEIGHT, FIRST_FRAME_PRIOR_WEIGHT, FORCE_WEIGHT, TIBIA_MARKERS,
};
pub use solver::{
    auto_marker_scale, Estimator, EstimatorWorkspace, FrameEstimate, FrameObservation,
    SolverOptions, DEFAULT_MARKER_SCALE_PER_M2,
};
pub use pipeline::{
    calibrate_sole, AppliedCalibration, CalibrateOptions, Calibration, CalibrationPrior,
    CalibrationSummary,
    default_model, estimate_trial, estimate_trial_timed, resample_pressure,
    resample_vertical_force, scaled_model, fit_diagnosis, ContactBuildOptions, EstimateOptions, MarkerScale,
    StageTimes, TrialInput, RecordingSetup,
};
pub use result::{
    ContactModelSummary, EllipsoidSummary, EstimateTrialError, FrameKinematics, FullContact,
    StanceInfo, TrialKinematics,
};

use crate::contact::ContactError;
use crate::model::{BodyId, CoordId};
use nalgebra::Vector3;

/// What can go wrong in the estimator.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EstimatorError {
    /// A marker of the set is not in the model.
    #[error("marker {name} of the marker set is not in the model")]
    MarkerNotInModel {
        /// The thesis name.
        name: String,
    },
    /// Inputs of inconsistent lengths.
    #[error("{what}: expected {expected}, got {got}")]
    LengthMismatch {
        /// Which input.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Given length.
        got: usize,
    },
    /// A NaN or infinite input.
    #[error("non-finite {what}")]
    NonFinite {
        /// Which input.
        what: &'static str,
    },
    /// A setting out of range.
    #[error("invalid setting: {what}")]
    InvalidSetting {
        /// Which setting.
        what: &'static str,
    },
    /// The first frame has too few tracked markers to place the shank.
    #[error(
        "first frame has {got} tracked shank markers, at least 3 are needed to place the shank"
    )]
    TooFewMarkers {
        /// Tracked markers on the shank present in the first frame.
        got: usize,
    },
    /// The model's kinematics refused the coordinates.
    #[error("kinematics: {message}")]
    Kinematics {
        /// The model's message.
        message: String,
    },
    /// The contact model refused its inputs.
    #[error(transparent)]
    Contact(#[from] ContactError),
}

/// Per-frame options of [`estimate_stance`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrackingOptions {
    /// Warm start from q_{i-1} + (q_{i-1} - q_{i-2}) (constant velocity)
    /// instead of q_{i-1}; default true.
    pub extrapolate: bool,
    /// w_K of the first frame (docs/method.md 5: stronger); default
    /// [`FIRST_FRAME_PRIOR_WEIGHT`].
    pub first_frame_prior: f64,
}

impl Default for TrackingOptions {
    fn default() -> Self {
        TrackingOptions {
            extrapolate: true,
            first_frame_prior: FIRST_FRAME_PRIOR_WEIGHT,
        }
    }
}

/// Estimates every frame of a stance. `weights` apply from the second
/// frame on; the first uses them with w_K = `first_frame_prior`.
pub fn estimate_stance(
    estimator: &Estimator<'_>,
    frames: &[FrameObservation<'_>],
    weights: &Weights,
    options: &TrackingOptions,
) -> Result<Vec<FrameEstimate>, EstimatorError> {
    estimate_stance_with_progress(estimator, frames, weights, options, &mut |_| true)
}

/// [`estimate_stance`], calling `progress(frames done)` after every frame;
/// when it returns false the run stops and the frames done so far are
/// returned (fewer than `frames.len()`: the caller's sign of cancellation).
pub fn estimate_stance_with_progress(
    estimator: &Estimator<'_>,
    frames: &[FrameObservation<'_>],
    weights: &Weights,
    options: &TrackingOptions,
    progress: &mut dyn FnMut(usize) -> bool,
) -> Result<Vec<FrameEstimate>, EstimatorError> {
    let mut ws = estimator.workspace();
    let mut out: Vec<FrameEstimate> = Vec::with_capacity(frames.len());
    let n = estimator.model.coordinate_count();
    let mut start = vec![0.0; n];
    for (i, obs) in frames.iter().enumerate() {
        let est = if i == 0 {
            let q0 = first_frame_start(estimator, obs, &mut ws)?;
            let first = reweight_prior(weights, options.first_frame_prior);
            estimator.solve_frame(obs, &q0, &first, &[], &mut ws)?
        } else {
            let prev = &out[i - 1].q;
            for j in 0..n {
                let v = if options.extrapolate && i >= 2 {
                    prev[j] - out[i - 2].q[j]
                } else {
                    0.0
                };
                start[j] = prev[j] + v;
            }
            estimator.solve_frame(obs, &start, weights, &[], &mut ws)?
        };
        out.push(est);
        if !progress(out.len()) {
            break;
        }
    }
    Ok(out)
}

/// Weights with w_K replaced by `prior` and the other terms rescaled so
/// they still sum to 1 - prior in the same ratios.
pub fn reweight_prior(w: &Weights, prior: f64) -> Weights {
    let rest = w.pressure + w.markers + w.force;
    let prior = prior.clamp(0.0, 1.0);
    let f = if rest > 0.0 {
        (1.0 - prior) / rest
    } else {
        0.0
    };
    Weights {
        pressure: w.pressure * f,
        markers: w.markers * f,
        force: w.force * f,
        prior,
    }
}

/// The first frame's start (docs/method.md 8): the neutral pose (model
/// defaults), translated so the tracked shank markers' centroid matches
/// the measured one, then the six shank coordinates solved on the tracked
/// markers alone with the foot coordinates held at zero.
pub fn first_frame_start(
    estimator: &Estimator<'_>,
    obs: &FrameObservation<'_>,
    ws: &mut EstimatorWorkspace,
) -> Result<Vec<f64>, EstimatorError> {
    let model = estimator.model;
    let n = model.coordinate_count();
    let mut q = model.default_coordinates();
    let root = BodyId(0);
    let shank_coords: Vec<bool> = (0..n)
        .map(|j| model.coordinate_moves_body(CoordId(j), root))
        .collect();
    // the foot at the prior's centre (a calibrated patient's standing pose)
    if let Some(c) = estimator.prior_centre() {
        for j in (0..n).filter(|&j| !shank_coords[j]) {
            q[j] = c[j];
        }
    }
    // tracked markers on the shank present in this frame
    let on_shank: Vec<_> = estimator
        .tracked_markers()
        .iter()
        .filter(|m| {
            model.markers().get(m.0).is_some_and(|mk| mk.body == root)
                && obs.markers_m.get(m.0).is_some_and(|p| p.is_some())
        })
        .copied()
        .collect();
    if on_shank.len() < 3 {
        return Err(EstimatorError::TooFewMarkers {
            got: on_shank.len(),
        });
    }
    // translate: the root joint's translation coordinates move the shank
    // along lab axes (the model's ground joint); find them by their effect
    let mut kin = crate::model::KinematicsWorkspace::new(model);
    kin.update(model, &q)
        .map_err(|e| EstimatorError::Kinematics {
            message: e.to_string(),
        })?;
    let centroid = |kin: &crate::model::KinematicsWorkspace| {
        let mut s = Vector3::zeros();
        for m in &on_shank {
            if let Some(p) = kin.markers_in_world().get(m.0) {
                s += p.coords;
            }
        }
        s / on_shank.len() as f64
    };
    let mut meas = Vector3::zeros();
    for m in &on_shank {
        if let Some(Some(p)) = obs.markers_m.get(m.0) {
            meas += p;
        }
    }
    meas /= on_shank.len() as f64;
    let delta = meas - centroid(&kin);
    let mut jac = nalgebra::Matrix3xX::zeros(n);
    if let Some(m) = on_shank.first() {
        if let Some(mk) = model.markers().get(m.0) {
            kin.point_jacobian(model, mk.body, &mk.position_in_body, &mut jac)
                .map_err(|e| EstimatorError::Kinematics {
                    message: e.to_string(),
                })?;
        }
    }
    for j in 0..n {
        if !shank_coords[j] || model.coordinates()[j].kind != crate::model::AxisKind::Translation {
            continue;
        }
        let dir = jac.column(j).into_owned();
        let len2 = dir.norm_squared();
        if len2 > 0.0 {
            q[j] += dir.dot(&delta) / len2;
        }
    }
    // shank pose on the markers alone, foot held
    let fixed: Vec<bool> = shank_coords.iter().map(|s| !s).collect();
    let markers_only = Weights {
        pressure: 0.0,
        markers: 1.0,
        force: 0.0,
        prior: 0.0,
    };
    let marker_obs = FrameObservation {
        pressure_pa: None,
        markers_m: obs.markers_m,
        vertical_force_n: None,
    };
    let r = estimator.solve_frame(&marker_obs, &q, &markers_only, &fixed, ws)?;
    Ok(r.q)
}
