//! What every job kind loads from the database before its compute: the
//! inputs of each kind ([`JobInput`]), the dispatch of [`load`] and
//! [`compute`] to the kinds' files, and what several kinds share (a trial's
//! stored metadata and files, the patient's model).
//!
//! The model: `calibrate` and `estimate` use the patient's attached model
//! (`PUT /v1/patients/{id}/model`, table `patient_model`; mirrored for the
//! other foot) and name it (`model_id` in the result; null: the built-in
//! model). `predict`, `recommend` and `insole_study` simulate each trial
//! with the model its kinematics name, attached or since detached.

use super::outcome::{JobError, JobOutput, Progress};
use super::{calibrate, diagnostic, estimate, ingest, insole_study, predict, recommend};
use crate::store::{ClaimedJob, Db, FileRow, JobKind, ResultKind, TrialRow};
use crate::upload_metadata::TrialMetadata;
use serde_json::Value;

/// A patient's own model as stored (`patient_model`): id and `.osim` text.
#[derive(Debug, Clone)]
pub struct ModelText {
    /// Model id (`model_id` in results).
    pub id: String,
    /// `.osim` text.
    pub osim: String,
}

/// A stored trial's kinematics with the model they were estimated with.
pub struct KinematicsInput {
    /// Trial id.
    pub id: String,
    /// Trial metadata (side).
    pub metadata: TrialMetadata,
    /// The stored kinematics (JSON text).
    pub kinematics: String,
    /// The patient's model they name (`model_id`); None: the built-in model.
    pub model: Option<ModelText>,
}

/// A job's inputs, loaded from the database.
pub enum JobInput {
    /// Trial files and metadata.
    Ingest { metadata: TrialMetadata, files: Vec<FileRow> },
    /// Trial files and metadata for the estimator, and the patient's latest
    /// calibration (static trial id, `calibration` result JSON text) and
    /// the patient's attached model.
    Estimate { metadata: TrialMetadata, files: Vec<FileRow>, calibration: Option<(String, String)>, model: Option<ModelText> },
    /// A static trial's files and metadata, its id, the patient's body mass
    /// and attached model.
    Calibrate { metadata: TrialMetadata, files: Vec<FileRow>, trial_id: String, body_mass_kg: f64, model: Option<ModelText> },
    /// The trial's stored kinematics and the sweep's parameters.
    Predict { trial: KinematicsInput, params: Value },
    /// A patient's usable trials and the recommendation's parameters.
    Recommend { trials: Vec<KinematicsInput>, params: recommend::RecommendJob },
    /// The study's trials and parameters.
    InsoleStudy { trials: Vec<insole_study::StudyTrialInput>, params: Value },
    /// Queue exercise.
    Diagnostic { params: diagnostic::DiagnosticParams, attempt: i64 },
}

/// Load what a job needs.
pub async fn load(db: &Db, job: &ClaimedJob) -> Result<JobInput, JobError> {
    let kind = JobKind::parse(&job.kind)
        .ok_or_else(|| JobError::fatal("job.unknown_kind", "This job kind is not known to this worker.", format!("kind {}", job.kind)))?;
    match kind {
        JobKind::Ingest | JobKind::Estimate | JobKind::Calibrate => load_trial_job(db, job, kind).await,
        JobKind::Predict => predict::load(db, job).await,
        JobKind::Recommend => recommend::load(db, job).await,
        JobKind::InsoleStudy => insole_study::load(db, job).await,
        JobKind::Diagnostic => Ok(JobInput::Diagnostic { params: diagnostic::DiagnosticParams::of(&job.params), attempt: job.attempt }),
    }
}

/// Run a job's compute (blocking thread).
pub fn compute(input: JobInput, progress: &Progress) -> Result<JobOutput, JobError> {
    match input {
        JobInput::Ingest { metadata, files } => ingest::compute(&metadata, &files, progress),
        JobInput::Estimate { metadata, files, calibration, model } => {
            estimate::compute(&metadata, &files, calibration.as_ref(), model.as_ref(), progress)
        }
        JobInput::Calibrate { metadata, files, trial_id, body_mass_kg, model } => {
            calibrate::compute(&metadata, &files, &trial_id, body_mass_kg, model.as_ref(), progress)
        }
        JobInput::Predict { trial, params } => predict::compute(&trial, &params, progress),
        JobInput::Recommend { trials, params } => recommend::compute(&trials, &params, progress),
        JobInput::InsoleStudy { trials, params } => insole_study::compute(&trials, &params, progress),
        JobInput::Diagnostic { params, attempt } => diagnostic::compute(&params, attempt, progress),
    }
}

/// The inputs of `ingest`, `estimate` and `calibrate`: the job's trial, its
/// metadata and files, and what the kind needs of the patient.
async fn load_trial_job(db: &Db, job: &ClaimedJob, kind: JobKind) -> Result<JobInput, JobError> {
    let (trial_id, trial) = job_trial(db, job, kind).await?;
    let metadata = stored_metadata(&trial.metadata)?;
    let files = db.trial_files(&job.clinic_id, trial_id).await?;
    Ok(match kind {
        JobKind::Ingest => JobInput::Ingest { metadata, files },
        JobKind::Calibrate => {
            let patient = db
                .get_patient(&job.clinic_id, &trial.patient_id)
                .await?
                .ok_or_else(|| JobError::fatal("patient.gone", "The patient was deleted.", "patient not found"))?;
            let model = attached_model(db, &job.clinic_id, &trial.patient_id).await?;
            JobInput::Calibrate { metadata, files, trial_id: trial_id.to_string(), body_mass_kg: patient.body_mass_kg, model }
        }
        _ => {
            let calibration = db.latest_calibration(&job.clinic_id, &trial.patient_id).await?;
            let model = attached_model(db, &job.clinic_id, &trial.patient_id).await?;
            JobInput::Estimate { metadata, files, calibration, model }
        }
    })
}

/// The trial a trial-scoped job (`kind`) names, and its id.
pub(super) async fn job_trial<'j>(db: &Db, job: &'j ClaimedJob, kind: JobKind) -> Result<(&'j str, TrialRow), JobError> {
    let trial_id = job
        .trial_id
        .as_deref()
        .ok_or_else(|| JobError::fatal("job.invalid", "The job has no trial.", format!("{kind} without trial_id")))?;
    let trial = db
        .get_trial(&job.clinic_id, trial_id)
        .await?
        .ok_or_else(|| JobError::fatal("trial.gone", "The trial was deleted.", "trial not found"))?;
    Ok((trial_id, trial))
}

/// A trial's metadata as the upload stored it (validated then, so a
/// failure here is a damaged row: fatal, not retried).
pub(super) fn stored_metadata(text: &str) -> Result<TrialMetadata, JobError> {
    serde_json::from_str(text)
        .map_err(|_| JobError::fatal("trial.metadata", "A trial's stored metadata is unreadable.", "metadata json"))
}

/// A stored trial's `kinematics` result, its metadata and the model the
/// kinematics name, if it keeps the full contact model; None otherwise
/// (or when the trial has none).
pub(super) async fn simulatable_kinematics(
    db: &Db,
    clinic_id: &str,
    trial_id: &str,
    metadata: &str,
) -> Result<Option<KinematicsInput>, JobError> {
    let Some(text) = db.trial_result(clinic_id, trial_id, ResultKind::Kinematics).await? else { return Ok(None) };
    let header = ResultHeader::of(&text);
    if header.contact_full.is_none() {
        return Ok(None);
    }
    let metadata = stored_metadata(metadata)?;
    let model = patient_model(db, clinic_id, header.model_id).await?;
    Ok(Some(KinematicsInput { id: trial_id.to_string(), metadata, kinematics: text, model }))
}

/// A stored result's patient model (its `model_id`, None: the built-in
/// model), read back; gone is fatal.
pub(super) async fn patient_model(db: &Db, clinic_id: &str, model_id: Option<String>) -> Result<Option<ModelText>, JobError> {
    let Some(id) = model_id else { return Ok(None) };
    let row = db
        .patient_model(clinic_id, &id)
        .await?
        .ok_or_else(|| JobError::fatal("model.invalid", "The model these kinematics were estimated with is gone.", format!("model {id}")))?;
    Ok(Some(ModelText { id: row.id, osim: row.osim }))
}

/// The patient's attached model, if any.
async fn attached_model(db: &Db, clinic_id: &str, patient_id: &str) -> Result<Option<ModelText>, JobError> {
    Ok(db.current_patient_model(clinic_id, patient_id).await?.map(|r| ModelText { id: r.id, osim: r.osim }))
}

/// Does a stored `kinematics` result keep the full contact model (needed to
/// simulate the trial; results of older versions do not)?
pub fn has_full_contact(kinematics: &str) -> bool {
    ResultHeader::of(kinematics).contact_full.is_some()
}

/// The two fields the jobs read of a stored `kinematics` or `calibration`
/// result before using it, parsed in one pass that skips the rest (a
/// trial's kinematics hold every frame).
#[derive(serde::Deserialize, Default)]
pub(super) struct ResultHeader {
    /// The patient model it was computed with; None: the built-in model.
    #[serde(default)]
    pub model_id: Option<String>,
    /// The full contact model (kinematics only); None when absent or null.
    #[serde(default)]
    pub contact_full: Option<serde::de::IgnoredAny>,
}

impl ResultHeader {
    /// Read from a stored result; an unreadable one has neither field.
    pub fn of(text: &str) -> ResultHeader {
        serde_json::from_str(text).unwrap_or_default()
    }
}

/// The stored file of an upload part (`pressure`, `markers`, `grf`).
pub(super) fn part<'a>(files: &'a [FileRow], name: &str) -> Option<&'a FileRow> {
    files.iter().find(|f| f.part == name)
}

/// The model for a foot: the patient's (`.osim` text, mirrored when it was
/// built for the other foot) or the built-in one; with the patient model's id.
pub(super) fn model_for(model: Option<&ModelText>, side: crate::recording::Side) -> Result<(crate::model::Model, Option<String>), JobError> {
    let Some(m) = model else { return Ok((crate::model::builtin_for_side(side), None)) };
    let (parsed, _warnings) = crate::model::import_osim(&m.osim)
        .map_err(|e| JobError::fatal("model.invalid", "The patient's stored model is unreadable; attach it again.", format!("model {}: {e}", m.id)))?;
    let parsed = if parsed.side == side { parsed } else { parsed.mirrored() };
    // The .osim text lost the walking ranges: the prior is the built-in model's.
    Ok((parsed.with_walking_ranges_of(&crate::model::builtin_for_side(side)), Some(m.id.clone())))
}

/// What a result says of its model: `builtin`, or `patient` and the id.
pub(super) fn model_fields(model: Option<&ModelText>) -> (&'static str, Option<String>) {
    match model {
        None => ("builtin", None),
        Some(m) => ("patient", Some(m.id.clone())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn result_header_reads_model_and_contact_and_skips_the_rest() {
        let h = ResultHeader::of(r#"{"frames": [[1, 2], [3]], "contact_full": {"ellipsoids": []}, "model_id": "m1"}"#);
        assert!(h.contact_full.is_some() && h.model_id.as_deref() == Some("m1"));
        let h = ResultHeader::of(r#"{"contact_full": null, "model_id": null}"#);
        assert!(h.contact_full.is_none() && h.model_id.is_none());
        assert!(ResultHeader::of("{}").contact_full.is_none());
        assert!(ResultHeader::of("not json").model_id.is_none());
        assert!(has_full_contact(r#"{"contact_full": {}}"#) && !has_full_contact(r#"{"contact_full": null}"#));
    }
}
