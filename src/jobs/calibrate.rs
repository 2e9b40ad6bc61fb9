//! `calibrate`: the patient's sole from a static trial
//! ([`crate::estimator::calibrate_sole`], body mass from the patient, the
//! patient's attached model), stored as result `calibration` of that trial
//! with the model's id; queued by `ingest` for trials whose metadata says
//! `"kind": "static"`, and by `POST /v1/trials/{id}/estimate` on a static
//! trial.

use super::estimate::{estimate_error, StoredRecordings};
use super::input::{model_for, ModelText};
use super::outcome::{JobError, JobOutput, Progress};
use crate::estimator::{calibrate_sole, CalibrateOptions, Calibration};
use crate::store::{FileRow, ResultKind};
use crate::upload_metadata::{TrialKind, TrialMetadata};
use serde::Serialize;

/// The stored `calibration` result: the sole and the model it lives in.
#[derive(Serialize)]
struct CalibrationResult<'a> {
    #[serde(flatten)]
    calibration: &'a Calibration,
    /// The patient's model; None: the built-in model.
    model_id: Option<String>,
}

/// The calibration of a stored static trial.
pub(super) fn compute(
    metadata: &TrialMetadata,
    files: &[FileRow],
    trial_id: &str,
    body_mass_kg: f64,
    model: Option<&ModelText>,
    progress: &Progress,
) -> Result<JobOutput, JobError> {
    if metadata.kind != TrialKind::Static {
        return Err(JobError::fatal(
            "calibration.not_static",
            "Only a static trial (metadata \"kind\": \"static\") calibrates the patient's sole.",
            "calibrate job on a walking trial",
        ));
    }
    let rec = StoredRecordings::parse(metadata, files)?;
    progress.set(0.1);
    let (model, model_id) = model_for(model, metadata.side)?;
    let mut opts = CalibrateOptions { body_mass_kg: Some(body_mass_kg), ..CalibrateOptions::default() };
    opts.estimate.model = Some(model);
    let setup = crate::analysis::recording_setup(metadata);
    let mut calibration = calibrate_sole(&rec.input(&setup), &opts).map_err(estimate_error)?;
    calibration.source = Some(trial_id.to_string());
    progress.set(0.95);
    JobOutput::stored(ResultKind::Calibration, &CalibrationResult { calibration: &calibration, model_id })
}
