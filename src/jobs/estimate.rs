//! `estimate`: the PiGe (or chosen marker set) kinematics estimator over
//! the trial's stance ([`crate::estimator::estimate_trial`]), stored as
//! result `kinematics`; queued by `ingest` when markers are present and the
//! marker set is not `none`, and by `POST /v1/trials/{id}/estimate`.
//!
//! It uses the patient's latest calibration (result `calibration`) when
//! there is one, and says which (`calibration_trial_id` in the result;
//! null: uncalibrated). While a static trial of the same patient is still
//! being ingested or calibrated, the queue holds the estimate back
//! ([`crate::store`]'s claim), so uploads seconds apart on many workers
//! still use the calibration that is coming. An estimate skips, with a
//! warning, a calibration fitted with another model than the attached one
//! (its sole lives in that model's body frames).

use super::input::{model_for, part, ModelText, ResultHeader};
use super::outcome::{JobError, JobOutput, Progress};
use crate::estimator::{estimate_trial, Calibration, EstimateOptions, EstimateTrialError, TrialKinematics};
use crate::store::{FileRow, ResultKind};
use crate::upload_metadata::{TrialKind, TrialMetadata};
use serde::Serialize;

/// The stored `kinematics` result: the estimate and what it used.
#[derive(Serialize)]
struct KinematicsResult<'a> {
    #[serde(flatten)]
    kinematics: &'a TrialKinematics,
    /// The static trial whose calibration was used; None: uncalibrated.
    calibration_trial_id: Option<String>,
    /// The patient's model; None: the built-in model.
    model_id: Option<String>,
}

/// The estimate of a stored walking trial.
pub(super) fn compute(
    metadata: &TrialMetadata,
    files: &[FileRow],
    calibration: Option<&(String, String)>,
    model: Option<&ModelText>,
    progress: &Progress,
) -> Result<JobOutput, JobError> {
    if metadata.kind == TrialKind::Static {
        return Err(JobError::fatal(
            "estimate.static_trial",
            "This is a static trial: it calibrates the patient's sole and has no stance to estimate.",
            "estimate job on a static trial",
        ));
    }
    let rec = StoredRecordings::parse(metadata, files)?;
    let (model, model_id) = model_for(model, metadata.side)?;
    // A sole fitted in another model's body frames does not fit this one.
    let stale = calibration.filter(|(_, text)| ResultHeader::of(text).model_id != model_id);
    let calibration = match calibration.filter(|_| stale.is_none()) {
        None => None,
        Some((trial_id, text)) => {
            let mut c = Calibration::from_json(text.as_bytes()).map_err(|e| {
                JobError::fatal("calibration.unreadable", "The patient's stored calibration is unreadable; calibrate again.", e)
            })?;
            c.source = Some(trial_id.clone());
            Some(c)
        }
    };
    progress.set(0.02);
    let mut report = |f: f64| {
        progress.set(0.02 + 0.96 * f);
        !progress.is_cancelled()
    };
    let calibration_trial_id = calibration.as_ref().and_then(|c| c.source.clone());
    let opts = EstimateOptions { calibration, model: Some(model), ..EstimateOptions::default() };
    let setup = crate::analysis::recording_setup(metadata);
    let mut kinematics = estimate_trial(&rec.input(&setup), &opts, &mut report).map_err(estimate_error)?;
    if let Some((trial_id, _)) = stale {
        kinematics.warnings.push(format!(
            "the patient's calibration (static trial {trial_id}) was fitted with another model than the one attached now: not used; calibrate again"
        ));
    }
    JobOutput::stored(ResultKind::Kinematics, &KinematicsResult { kinematics: &kinematics, calibration_trial_id, model_id })
}

/// A trial's stored recordings, parsed again (`estimate` and `calibrate`).
pub(super) struct StoredRecordings {
    pressure: crate::recording::PressureRecording,
    markers: crate::recording::MarkerTrajectories,
    forces: Option<crate::recording::ForceRecording>,
}

impl StoredRecordings {
    /// The trial's pressure and markers (both needed) and forces (optional).
    pub(super) fn parse(metadata: &TrialMetadata, files: &[FileRow]) -> Result<StoredRecordings, JobError> {
        let stored = |name: &str| {
            part(files, name)
                .ok_or_else(|| JobError::fatal(&format!("{name}.missing"), format!("The trial has no {name} file."), "part not stored"))
        };
        let pressure = crate::formats::read_pressure(&stored("pressure")?.content, metadata.units.get("pressure").map(String::as_str))
            .map_err(|e| JobError::fatal("pressure.parse", "The stored pressure file no longer parses.", e.to_string()))?
            .recording;
        let markers = crate::formats::read_markers(&stored("markers")?.content, metadata.units.get("markers").map(String::as_str))
            .map_err(|e| JobError::fatal("markers.parse", "The stored marker file no longer parses.", e.to_string()))?
            .trajectories;
        let forces = match part(files, "grf") {
            None => None,
            Some(f) => Some(
                crate::formats::read_forces(&f.content, None)
                    .map_err(|e| JobError::fatal("grf.parse", "The stored force file no longer parses.", e.to_string()))?
                    .forces,
            ),
        };
        Ok(StoredRecordings { pressure, markers, forces })
    }

    /// The estimator's view of them.
    pub(super) fn input<'a>(&'a self, setup: &'a crate::estimator::RecordingSetup) -> crate::estimator::TrialInput<'a> {
        crate::estimator::TrialInput { pressure: &self.pressure, markers: &self.markers, forces: self.forces.as_ref(), setup }
    }
}

/// An estimator failure as a job error (cancelled, else fatal with the
/// estimator's stable code and message).
pub(super) fn estimate_error(e: EstimateTrialError) -> JobError {
    match e {
        EstimateTrialError::Cancelled => JobError::Cancelled,
        e => JobError::fatal(e.code(), e.user_message(), format!("{e:?}")),
    }
}
