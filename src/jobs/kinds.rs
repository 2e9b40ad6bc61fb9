//! What each job kind does. Loading reads the database (async); compute is
//! pure and runs on a blocking thread, calling the science modules.
//!
//! Kinds:
//! - `ingest`: re-reads the stored pressure (and markers, forces), runs the
//!   pressure analysis, stores it as result `pressure_analysis`.
//! - `estimate`: the PiGe (or chosen marker set) kinematics estimator over
//!   the trial's stance ([`crate::estimator::estimate_trial`]),
//!   stored as result `kinematics`; queued by `ingest` when markers are
//!   present and the marker set is not `none`. It uses the patient's latest
//!   calibration (result `calibration`) when there is one, and says which
//!   (`calibration_trial_id` in the result; null: uncalibrated). While a
//!   static trial of the same patient is still being ingested or
//!   calibrated, the queue holds the estimate back
//!   ([`crate::store`]'s claim), so uploads seconds apart on many workers
//!   still use the calibration that is coming.
//! - `calibrate`: the patient's sole from a static trial
//!   ([`crate::estimator::calibrate_sole`], body mass from the patient),
//!   stored as result `calibration` of that trial; queued by `ingest` for
//!   trials whose metadata says `"kind": "static"`, and by `POST
//!   /v1/trials/{id}/estimate` on a static trial.
//! - `predict`: the insole prediction ([`crate::insoles`]): barefoot plus
//!   the requested insoles simulated over the trial's estimated stance on
//!   the worker's cores, stored as result `insole_predictions`; queued by
//!   `POST /v1/trials/{id}/insole-predictions` (params: `insoles`
//!   `[{bending, torsion}]`, `controller`, `grid`).
//! - `recommend`: the insole recommendation ([`crate::recommend`]) for a
//!   patient (the job has no trial; params: `patient_id`, `target`,
//!   `options`): every trial of the patient whose `kinematics` result keeps
//!   the full contact model, at the time the job runs, is simulated over the
//!   stiffness search; stored as result `insole_recommendation` (trial_id
//!   null, found by its job); queued by `POST
//!   /v1/patients/{id}/insole-recommendation`.
//! - `insole_study`: the insole study over a cohort ([`crate::insoles::study`],
//!   thesis chapter 6; the job has no trial; params: `patient_ids` (null:
//!   every patient of the clinic), `insoles`, `controller`, `grid`): every
//!   barefoot walking trial of those patients whose `kinematics` result
//!   keeps the full contact model, at the time the job runs, is simulated
//!   barefoot and with each insole, then the mixed model per joint x plane
//!   x phase P1-P3 is fitted with each patient a subject; stored as result
//!   `insole_study` (trial_id null, found by its job). Each trial's sweep
//!   is stored as it finishes (table `study_sweep`, [`Progress::keep`]), so a worker killed mid-study loses at
//!   most the trial it was simulating: the re-claimed job reads the stored
//!   sweeps back and simulates only the others. Queued by `POST
//!   /v1/cohort/insole-study`.
//! - `diagnostic`: exercises the queue machinery for benchmarks and fault
//!   tests (busy work for `duration_ms` with progress; optionally fails the
//!   first `fail_attempts` attempts with a retryable or fatal error). Only the
//!   CLI and tests enqueue it; the HTTP API cannot.
//!
//! The model: `calibrate` and `estimate` use the patient's attached model
//! (`PUT /v1/patients/{id}/model`, table `patient_model`; mirrored for the
//! other foot) and name it (`model_id` in the result; null: the built-in
//! model). An estimate skips, with a warning, a calibration fitted with
//! another model than the attached one (its sole lives in that model's body
//! frames). `predict`, `recommend` and `insole_study` simulate each trial
//! with the model its kinematics name, attached or since detached.

use crate::store::{ClaimedJob, Db, FileRow, StoreError};
use crate::trial::TrialMetadata;
use serde_json::{json, Value};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

/// Why a job attempt did not succeed.
#[derive(Debug, Clone, thiserror::Error)]
pub enum JobError {
    /// Worth another attempt (database away, resource exhausted).
    #[error("{code}: {message}")]
    Retryable {
        /// Stable machine code.
        code: String,
        /// For the clinic's user.
        message: String,
        /// For the clinic's developers (no patient data).
        detail: String,
    },
    /// Will fail again (bad input that needs the model, a diverged solve).
    #[error("{code}: {message}")]
    Fatal {
        /// Stable machine code.
        code: String,
        /// For the clinic's user.
        message: String,
        /// For the clinic's developers.
        detail: String,
    },
    /// Cancellation was requested and the compute stopped.
    #[error("cancelled")]
    Cancelled,
    /// Another claim superseded ours.
    #[error("lease lost")]
    LeaseLost,
}

impl JobError {
    /// A fatal error.
    pub fn fatal(code: &str, message: impl Into<String>, detail: impl Into<String>) -> Self {
        JobError::Fatal { code: code.into(), message: message.into(), detail: detail.into() }
    }

    /// The stored `{code, message, detail}`.
    pub fn to_json(&self) -> Value {
        match self {
            JobError::Retryable { code, message, detail } | JobError::Fatal { code, message, detail } => {
                json!({"code": code, "message": message, "detail": detail})
            }
            JobError::Cancelled => json!({"code": "job.cancelled", "message": "The job was cancelled.", "detail": ""}),
            JobError::LeaseLost => json!({"code": "job.lease_lost", "message": "The job's worker lost its lease.", "detail": ""}),
        }
    }
}

impl From<StoreError> for JobError {
    fn from(e: StoreError) -> Self {
        JobError::Retryable {
            code: "store.unavailable".into(),
            message: "The database was unavailable; the job will be retried.".into(),
            detail: match e {
                StoreError::Unavailable(_) => "database unavailable".into(),
                _ => "database error".into(),
            },
        }
    }
}

/// A trial's sweep a running insole study keeps before it completes
/// ([`Progress::keep`]); the worker stores it at once (table
/// `study_sweep`), fenced by the lease.
#[derive(Debug, Clone)]
pub struct PartialResult {
    /// The trial the sweep belongs to.
    pub trial_id: String,
    /// The sweep (crate::insoles::SweepResult as JSON).
    pub content: Value,
}

/// Progress and cancellation shared between the compute and the heartbeat,
/// and the channel of the compute's partial results.
#[derive(Clone, Default)]
pub struct Progress {
    fraction_bits: Arc<AtomicU64>,
    cancelled: Arc<AtomicBool>,
    partials: Option<tokio::sync::mpsc::UnboundedSender<PartialResult>>,
}

impl Progress {
    /// Report progress, 0..1.
    pub fn set(&self, fraction: f64) {
        self.fraction_bits.store(fraction.clamp(0.0, 1.0).to_bits(), Ordering::Relaxed);
    }

    /// The last reported progress.
    pub fn get(&self) -> f64 {
        f64::from_bits(self.fraction_bits.load(Ordering::Relaxed))
    }

    /// Ask the compute to stop.
    pub fn cancel(&self) {
        self.cancelled.store(true, Ordering::Relaxed);
    }

    /// Should the compute stop?
    pub fn is_cancelled(&self) -> bool {
        self.cancelled.load(Ordering::Relaxed)
    }

    /// Progress whose [`Progress::keep`] sends to `tx`.
    pub fn with_partials(tx: tokio::sync::mpsc::UnboundedSender<PartialResult>) -> Progress {
        Progress { partials: Some(tx), ..Progress::default() }
    }

    /// Hand a finished part of the job's work to the worker to store now
    /// (dropped when nothing listens: the compute's own result is complete
    /// without it).
    pub fn keep(&self, trial_id: &str, content: Value) {
        if let Some(tx) = &self.partials {
            let _ = tx.send(PartialResult { trial_id: trial_id.into(), content });
        }
    }
}

/// What a successful job leaves: a result to store and jobs to queue next.
#[derive(Debug, Default)]
pub struct JobOutput {
    /// (result kind, content).
    pub result: Option<(String, Value)>,
    /// (job kind, params).
    pub follow_ups: Vec<(String, Value)>,
}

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
    Recommend { trials: Vec<KinematicsInput>, params: Value },
    /// The study's trials and parameters.
    InsoleStudy { trials: Vec<StudyTrialInput>, params: Value },
    /// Queue exercise.
    Diagnostic { params: Value, attempt: i64 },
}

/// One trial of an insole study, as loaded.
pub struct StudyTrialInput {
    /// Trial id.
    pub id: String,
    /// Its patient (the study's subject).
    pub patient_id: String,
    /// Trial metadata (side).
    pub metadata: TrialMetadata,
    /// The stored kinematics (JSON text).
    pub kinematics: String,
    /// This job's stored sweep of the trial from an earlier attempt (JSON text).
    pub done: Option<String>,
    /// The patient's model the kinematics name (`model_id`); None: built-in.
    pub model: Option<ModelText>,
}

/// The model a stored kinematics result names (`model_id`), if any.
async fn model_of_kinematics(db: &Db, clinic_id: &str, kinematics: &str) -> Result<Option<ModelText>, JobError> {
    let id = serde_json::from_str::<Value>(kinematics).ok().and_then(|v| v.get("model_id").and_then(Value::as_str).map(str::to_string));
    let Some(id) = id else { return Ok(None) };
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

/// Load what a job needs.
pub async fn load(db: &Db, job: &ClaimedJob) -> Result<JobInput, JobError> {
    match job.kind.as_str() {
        "ingest" | "estimate" | "calibrate" => {
            let trial_id = job
                .trial_id
                .as_deref()
                .ok_or_else(|| JobError::fatal("job.invalid", "The job has no trial.", "ingest without trial_id"))?;
            let trial = db
                .get_trial(&job.clinic_id, trial_id)
                .await?
                .ok_or_else(|| JobError::fatal("trial.gone", "The trial was deleted.", "trial not found"))?;
            let metadata = stored_metadata(&trial.metadata)?;
            let files = db.trial_files(&job.clinic_id, trial_id).await?;
            Ok(match job.kind.as_str() {
                "ingest" => JobInput::Ingest { metadata, files },
                "calibrate" => {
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
        "predict" => {
            let trial_id = job
                .trial_id
                .as_deref()
                .ok_or_else(|| JobError::fatal("job.invalid", "The job has no trial.", "predict without trial_id"))?;
            let trial = db
                .get_trial(&job.clinic_id, trial_id)
                .await?
                .ok_or_else(|| JobError::fatal("trial.gone", "The trial was deleted.", "trial not found"))?;
            let metadata = stored_metadata(&trial.metadata)?;
            let kinematics = db.trial_result(&job.clinic_id, trial_id, "kinematics").await?.ok_or_else(|| {
                JobError::fatal("predict.no_kinematics", "The trial has no estimated kinematics to predict from.", "no kinematics result")
            })?;
            let model = model_of_kinematics(db, &job.clinic_id, &kinematics).await?;
            let trial = KinematicsInput { id: trial_id.to_string(), metadata, kinematics, model };
            Ok(JobInput::Predict { trial, params: job.params.clone() })
        }
        "recommend" => {
            let patient_id = job
                .params
                .get("patient_id")
                .and_then(Value::as_str)
                .ok_or_else(|| JobError::fatal("job.invalid", "The job has no patient.", "recommend without patient_id"))?;
            // Scoped by the job's clinic: a job only ever sees its own clinic's patient.
            db.get_patient(&job.clinic_id, patient_id)
                .await?
                .ok_or_else(|| JobError::fatal("patient.gone", "The patient was deleted.", "patient not found"))?;
            let mut trials = Vec::new();
            for t in db.list_trials(&job.clinic_id, patient_id).await? {
                let Some(text) = db.trial_result(&job.clinic_id, &t.id, "kinematics").await? else { continue };
                if !has_full_contact(&text) {
                    continue;
                }
                let metadata = stored_metadata(&t.metadata)?;
                let model = model_of_kinematics(db, &job.clinic_id, &text).await?;
                trials.push(KinematicsInput { id: t.id, metadata, kinematics: text, model });
            }
            if trials.is_empty() {
                return Err(JobError::fatal(
                    "recommend.no_usable_trials",
                    "The patient has no trial with estimated kinematics that can be simulated.",
                    "no kinematics result with contact_full",
                ));
            }
            Ok(JobInput::Recommend { trials, params: job.params.clone() })
        }
        "insole_study" => load_study(db, job).await,
        "diagnostic" => Ok(JobInput::Diagnostic { params: job.params.clone(), attempt: job.attempt }),
        other => Err(JobError::fatal("job.unknown_kind", "This job kind is not known to this worker.", format!("kind {other}"))),
    }
}

/// A trial's metadata as the upload stored it (validated then, so a
/// failure here is a damaged row: fatal, not retried).
fn stored_metadata(text: &str) -> Result<TrialMetadata, JobError> {
    serde_json::from_str(text)
        .map_err(|_| JobError::fatal("trial.metadata", "A trial's stored metadata is unreadable.", "metadata json"))
}

/// The trials of an insole study (module docs): the clinic's (or the
/// listed patients') barefoot walking trials with simulatable kinematics,
/// with this job's sweeps stored by earlier attempts.
async fn load_study(db: &Db, job: &ClaimedJob) -> Result<JobInput, JobError> {
    let only: Option<std::collections::BTreeSet<String>> = match job.params.get("patient_ids") {
        None | Some(Value::Null) => None,
        Some(v) => Some(
            serde_json::from_value(v.clone())
                .map_err(|e| JobError::fatal("insole_study.invalid", "The study's patient list is invalid.", e.to_string()))?,
        ),
    };
    let done: std::collections::BTreeMap<String, String> =
        db.study_sweeps(&job.clinic_id, &job.id).await?.into_iter().collect();
    let mut trials = Vec::new();
    for r in db.cohort_results(&job.clinic_id, "kinematics").await? {
        if only.as_ref().is_some_and(|p| !p.contains(&r.patient_id)) || !is_study_trial(&r.condition, &r.content) {
            continue;
        }
        let Some(trial) = db.get_trial(&job.clinic_id, &r.trial_id).await? else { continue };
        let metadata = stored_metadata(&trial.metadata)?;
        let done = done.get(&r.trial_id).cloned();
        let model = model_of_kinematics(db, &job.clinic_id, &r.content).await?;
        trials.push(StudyTrialInput { id: r.trial_id, patient_id: r.patient_id, metadata, kinematics: r.content, done, model });
    }
    if trials.is_empty() {
        return Err(JobError::fatal(
            "insole_study.no_trials",
            "None of the selected patients has a barefoot walking trial with estimated kinematics that can be simulated.",
            "no usable kinematics result",
        ));
    }
    Ok(JobInput::InsoleStudy { trials, params: job.params.clone() })
}

/// Whether a trial (its condition label and stored `kinematics` result)
/// enters an insole study: the study simulates barefoot trials, the insole
/// added to the barefoot foot (docs/method.md 6), so shod trials are not its
/// input; and only kinematics that keep the full contact model can be
/// simulated.
pub fn is_study_trial(condition: &str, kinematics: &str) -> bool {
    condition.eq_ignore_ascii_case("barefoot") && has_full_contact(kinematics)
}

/// Run a job's compute (blocking thread).
pub fn compute(input: JobInput, progress: &Progress) -> Result<JobOutput, JobError> {
    match input {
        JobInput::Ingest { metadata, files } => ingest(&metadata, &files, progress),
        JobInput::Estimate { metadata, files, calibration, model } => estimate(&metadata, &files, calibration.as_ref(), model.as_ref(), progress),
        JobInput::Calibrate { metadata, files, trial_id, body_mass_kg, model } => calibrate(&metadata, &files, &trial_id, body_mass_kg, model.as_ref(), progress),
        JobInput::Predict { trial, params } => predict(&trial, &params, progress),
        JobInput::Recommend { trials, params } => recommend(&trials, &params, progress),
        JobInput::InsoleStudy { trials, params } => insole_study(&trials, &params, progress),
        JobInput::Diagnostic { params, attempt } => diagnostic(&params, attempt, progress),
    }
}

/// Does a stored `kinematics` result keep the full contact model (needed to
/// simulate the trial; results of older versions do not)?
pub fn has_full_contact(kinematics: &str) -> bool {
    serde_json::from_str::<Value>(kinematics).map(|v| v.get("contact_full").is_some_and(|c| !c.is_null())).unwrap_or(false)
}

fn part<'a>(files: &'a [FileRow], name: &str) -> Option<&'a FileRow> {
    files.iter().find(|f| f.part == name)
}

fn ingest(metadata: &TrialMetadata, files: &[FileRow], progress: &Progress) -> Result<JobOutput, JobError> {
    let pressure = part(files, "pressure")
        .ok_or_else(|| JobError::fatal("pressure.missing", "The trial has no pressure file.", "no pressure part stored"))?;
    let upload = crate::formats::read_pressure(&pressure.content, metadata.units.get("pressure").map(String::as_str))
        .map_err(|e| JobError::fatal("pressure.parse", "The stored pressure file no longer parses.", e.to_string()))?;
    progress.set(0.3);
    let analysis = crate::analysis::pressure_analysis(&upload.recording, metadata)
        .map_err(|e| JobError::fatal(e.code(), e.to_string(), format!("{e:?}")))?;
    progress.set(0.9);
    let mut follow_ups = Vec::new();
    if part(files, "markers").is_some() && metadata.marker_set.estimator_set().is_some() {
        let next = match metadata.kind {
            crate::trial::TrialKind::Static => "calibrate",
            crate::trial::TrialKind::Walking => "estimate",
        };
        follow_ups.push((next.to_string(), json!({})));
    }
    Ok(JobOutput { result: Some(("pressure_analysis".into(), analysis)), follow_ups })
}

/// A trial's stored recordings, parsed again.
struct StoredRecordings {
    pressure: crate::recording::PressureRecording,
    markers: crate::recording::MarkerTrajectories,
    forces: Option<crate::recording::ForceRecording>,
}

fn stored_recordings(metadata: &TrialMetadata, files: &[FileRow]) -> Result<StoredRecordings, JobError> {
    let stored = |name: &str| {
        part(files, name).ok_or_else(|| JobError::fatal(&format!("{name}.missing"), format!("The trial has no {name} file."), "part not stored"))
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

impl StoredRecordings {
    fn input<'a>(&'a self, setup: &'a crate::estimator::RecordingSetup) -> crate::estimator::TrialInput<'a> {
        crate::estimator::TrialInput { pressure: &self.pressure, markers: &self.markers, forces: self.forces.as_ref(), setup }
    }
}

fn estimate_error(e: crate::estimator::EstimateTrialError) -> JobError {
    match e {
        crate::estimator::EstimateTrialError::Cancelled => JobError::Cancelled,
        e => JobError::fatal(e.code(), e.user_message(), format!("{e:?}")),
    }
}

/// The model for a foot: the patient's (`.osim` text, mirrored when it was
/// built for the other foot) or the built-in one; with the patient model's id.
fn model_for(model: Option<&ModelText>, side: crate::recording::Side) -> Result<(crate::model::Model, Option<String>), JobError> {
    let Some(m) = model else { return Ok((crate::model::builtin_for_side(side), None)) };
    let (parsed, _warnings) = crate::model::import_osim(&m.osim)
        .map_err(|e| JobError::fatal("model.invalid", "The patient's stored model is unreadable; attach it again.", format!("model {}: {e}", m.id)))?;
    let parsed = if parsed.side == side { parsed } else { parsed.mirrored() };
    // The .osim text lost the walking ranges: the prior is the built-in model's.
    Ok((parsed.with_walking_ranges_of(&crate::model::builtin_for_side(side)), Some(m.id.clone())))
}

/// The `model_id` a stored result names (None: the built-in model).
fn named_model_id(text: &str) -> Option<String> {
    serde_json::from_str::<Value>(text).ok()?.get("model_id")?.as_str().map(str::to_string)
}

fn estimate(metadata: &TrialMetadata, files: &[FileRow], calibration: Option<&(String, String)>, model: Option<&ModelText>, progress: &Progress) -> Result<JobOutput, JobError> {
    use crate::estimator::{estimate_trial, Calibration, EstimateOptions};
    if metadata.kind == crate::trial::TrialKind::Static {
        return Err(JobError::fatal(
            "estimate.static_trial",
            "This is a static trial: it calibrates the patient's sole and has no stance to estimate.",
            "estimate job on a static trial",
        ));
    }
    let rec = stored_recordings(metadata, files)?;
    let (model, model_id) = model_for(model, metadata.side)?;
    // A sole fitted in another model's body frames does not fit this one.
    let stale = calibration.filter(|(_, text)| named_model_id(text) != model_id);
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
    let mut kinematics = estimate_trial(&rec.input(&crate::analysis::recording_setup(metadata)), &opts, &mut report).map_err(estimate_error)?;
    if let Some((trial_id, _)) = stale {
        kinematics.warnings.push(format!(
            "the patient's calibration (static trial {trial_id}) was fitted with another model than the one attached now: not used; calibrate again"
        ));
    }
    let mut value = serde_json::to_value(&kinematics)
        .map_err(|e| JobError::fatal("internal.serialize", "The result could not be stored.", e.to_string()))?;
    value["calibration_trial_id"] = json!(calibration_trial_id);
    value["model_id"] = json!(model_id);
    Ok(JobOutput { result: Some(("kinematics".into(), value)), follow_ups: Vec::new() })
}

fn calibrate(metadata: &TrialMetadata, files: &[FileRow], trial_id: &str, body_mass_kg: f64, model: Option<&ModelText>, progress: &Progress) -> Result<JobOutput, JobError> {
    use crate::estimator::{calibrate_sole, CalibrateOptions};
    if metadata.kind != crate::trial::TrialKind::Static {
        return Err(JobError::fatal(
            "calibration.not_static",
            "Only a static trial (metadata \"kind\": \"static\") calibrates the patient's sole.",
            "calibrate job on a walking trial",
        ));
    }
    let rec = stored_recordings(metadata, files)?;
    progress.set(0.1);
    let (model, model_id) = model_for(model, metadata.side)?;
    let mut opts = CalibrateOptions { body_mass_kg: Some(body_mass_kg), ..CalibrateOptions::default() };
    opts.estimate.model = Some(model);
    let mut cal = calibrate_sole(&rec.input(&crate::analysis::recording_setup(metadata)), &opts).map_err(estimate_error)?;
    cal.source = Some(trial_id.to_string());
    progress.set(0.95);
    let mut value = serde_json::to_value(&cal)
        .map_err(|e| JobError::fatal("internal.serialize", "The result could not be stored.", e.to_string()))?;
    value["model_id"] = json!(model_id);
    Ok(JobOutput { result: Some(("calibration".into(), value)), follow_ups: Vec::new() })
}

/// The insoles and controller of a `predict` or `insole_study` job.
fn sweep_params(params: &Value) -> Result<(Vec<crate::insoles::Insole>, crate::insoles::ControllerMode), JobError> {
    let insoles = serde_json::from_value(params.get("insoles").cloned().unwrap_or(Value::Null))
        .map_err(|e| JobError::fatal("predict.invalid", "The prediction's insole list is invalid.", e.to_string()))?;
    let controller = serde_json::from_value(params.get("controller").cloned().unwrap_or(json!("passive")))
        .map_err(|e| JobError::fatal("predict.invalid", "The prediction's controller mode is invalid.", e.to_string()))?;
    Ok((insoles, controller))
}

/// The stance to simulate from a trial's stored kinematics (`trial`
/// prefixes the details: "" or "trial ID: ").
fn stance_of(metadata: &TrialMetadata, kinematics: &str, model: Option<&ModelText>, trial: &str) -> Result<crate::insoles::StanceTrial, JobError> {
    let k: crate::estimator::TrialKinematics = serde_json::from_str(kinematics).map_err(|e| {
        JobError::fatal("predict.kinematics_unreadable", "The trial's stored kinematics are unreadable.", format!("{trial}{e}"))
    })?;
    let (model, _) = model_for(model, metadata.side)?;
    crate::insoles::StanceTrial::from_kinematics(&k, model).map_err(|e| {
        JobError::fatal(
            "predict.kinematics_incomplete",
            "The trial's kinematics cannot be simulated (estimate the trial again).",
            format!("{trial}{e}"),
        )
    })
}

/// The prediction (reference torques) over a stance.
fn prediction_of<'a>(stance: &'a crate::insoles::StanceTrial, trial: &str) -> Result<crate::insoles::Prediction<'a>, JobError> {
    crate::insoles::Prediction::new(stance, crate::dynamics::LigamentParameters::default()).map_err(|e| {
        JobError::fatal("predict.reference_failed", "The reference torques of the trial could not be computed.", format!("{trial}{e}"))
    })
}

/// A failed sweep as a job error (which simulation, and when).
fn sweep_error(e: crate::insoles::PredictError) -> JobError {
    use crate::insoles::PredictError;
    match e {
        PredictError::Cancelled => JobError::Cancelled,
        PredictError::Run { bending, torsion, source } => {
            let what = match (bending, torsion) {
                (Some(b), Some(t)) => format!("the insole k_B {b} N m/rad, k_T {t} N m/rad"),
                _ => "barefoot".to_string(),
            };
            let (code, when) = match source.as_ref() {
                PredictError::Dynamics(crate::dynamics::DynamicsError::StepFailed { time_s, .. }) => {
                    ("predict.integration_failed", format!(" at t = {time_s:.4} s of stance"))
                }
                _ => ("predict.simulation_failed", String::new()),
            };
            JobError::fatal(code, format!("The simulation of {what} failed{when}."), source.to_string())
        }
        e => JobError::fatal("predict.failed", "The insole prediction failed.", e.to_string()),
    }
}

fn to_json_value<T: serde::Serialize>(v: &T) -> Result<Value, JobError> {
    serde_json::to_value(v).map_err(|e| JobError::fatal("internal.serialize", "The result could not be stored.", e.to_string()))
}

/// What a result says of its model: `builtin`, or `patient` and the id.
fn model_fields(model: Option<&ModelText>) -> (Value, Value) {
    match model {
        None => (json!("builtin"), Value::Null),
        Some(m) => (json!("patient"), json!(m.id)),
    }
}

fn predict(trial: &KinematicsInput, params: &Value, progress: &Progress) -> Result<JobOutput, JobError> {
    use crate::insoles::{default_threads, run_sweep_with_progress};
    let (insoles, controller) = sweep_params(params)?;
    let stance = stance_of(&trial.metadata, &trial.kinematics, trial.model.as_ref(), "")?;
    let prediction = prediction_of(&stance, "")?;
    progress.set(0.05);
    let threads = default_threads();
    let started = std::time::Instant::now();
    let report = |done: usize, total: usize| {
        progress.set(0.05 + 0.95 * done as f64 / total.max(1) as f64);
        !progress.is_cancelled()
    };
    let sweep = run_sweep_with_progress(&prediction, &insoles, controller, threads, &report).map_err(sweep_error)?;
    let phases: serde_json::Map<String, Value> =
        crate::outcomes::PHASES.iter().map(|(name, a, b)| (name.to_string(), json!([a, b]))).collect();
    let mut value = to_json_value(&sweep)?;
    if let Value::Object(m) = &mut value {
        m.insert("phases".into(), Value::Object(phases));
        m.insert("simulations".into(), json!(insoles.len() + 1));
        m.insert("threads".into(), json!(threads));
        m.insert("elapsed_s".into(), json!(started.elapsed().as_secs_f64()));
        m.insert("grid".into(), params.get("grid").cloned().unwrap_or(Value::Null));
        let (model, model_id) = model_fields(trial.model.as_ref());
        m.insert("model".into(), model);
        m.insert("model_id".into(), model_id);
    }
    Ok(JobOutput { result: Some(("insole_predictions".into(), value)), follow_ups: Vec::new() })
}

/// The insole study (module docs): each trial's sweep (read back when an
/// earlier attempt stored it, else simulated and kept at once), then the
/// mixed model over all of them.
fn insole_study(trials: &[StudyTrialInput], params: &Value, progress: &Progress) -> Result<JobOutput, JobError> {
    use crate::insoles::study::{fit_insole_study, StudyTrial, STUDY_MODEL_METHOD};
    use crate::insoles::{default_threads, run_sweep_with_progress, SweepResult};
    let (insoles, controller) = sweep_params(params)?;
    let threads = default_threads();
    let started = std::time::Instant::now();
    let total = trials.len() as f64;
    let mut study_trials = Vec::with_capacity(trials.len());
    let mut records = Vec::with_capacity(trials.len());
    for (i, t) in trials.iter().enumerate() {
        let unreadable = |e: serde_json::Error| {
            JobError::fatal("insole_study.sweep_unreadable", "A stored sweep of the study is unreadable.", format!("trial {}: {e}", t.id))
        };
        let t0 = std::time::Instant::now();
        // The study fits each sweep as stored (parsed from its JSON text), so
        // a resumed attempt fits exactly what a fresh one would.
        let text = match &t.done {
            Some(text) => text.clone(),
            None => {
                let label = format!("trial {}: ", t.id);
                let stance = stance_of(&t.metadata, &t.kinematics, t.model.as_ref(), &label)?;
                let prediction = prediction_of(&stance, &label)?;
                let report = |done: usize, n: usize| {
                    progress.set((i as f64 + done as f64 / n.max(1) as f64) / total * 0.99);
                    !progress.is_cancelled()
                };
                let sweep = run_sweep_with_progress(&prediction, &insoles, controller, threads, &report).map_err(sweep_error)?;
                let value = to_json_value(&sweep)?;
                progress.keep(&t.id, value.clone());
                value.to_string()
            }
        };
        let sweep: SweepResult = serde_json::from_str(&text).map_err(unreadable)?;
        let (model, model_id) = model_fields(t.model.as_ref());
        records.push(json!({"trial_id": t.id, "patient_id": t.patient_id, "side": t.metadata.side,
            "resumed": t.done.is_some(), "sweep_s": t0.elapsed().as_secs_f64(), "model": model, "model_id": model_id}));
        study_trials.push(StudyTrial { subject: t.patient_id.clone(), side: t.metadata.side, trial: t.id.clone(), sweep });
        progress.set((i + 1) as f64 / total * 0.99);
    }
    let study = fit_insole_study(&study_trials)
        .map_err(|e| JobError::fatal("insole_study.fit", "The study's mixed model could not be fitted.", e.to_string()))?;
    let value = json!({
        "study": to_json_value(&study)?,
        "trials": records,
        "controller": controller,
        "grid": params.get("grid").cloned().unwrap_or(Value::Null),
        "simulations": trials.iter().filter(|t| t.done.is_none()).count() * (insoles.len() + 1),
        "threads": threads,
        "elapsed_s": started.elapsed().as_secs_f64(),
        "model": if trials.iter().any(|t| t.model.is_some()) { "per trial (see trials[].model)" } else { "builtin" },
        "method": format!("Each patient a subject; every barefoot walking trial with estimated kinematics (as stored: PiGe or \
the trial's marker set, calibrated where the patient has a calibration) {STUDY_MODEL_METHOD} Simulations are deterministic: \
read the estimates and their intervals first."),
    });
    Ok(JobOutput { result: Some(("insole_study".into(), value)), follow_ups: Vec::new() })
}

fn recommend(trials: &[KinematicsInput], params: &Value, progress: &Progress) -> Result<JobOutput, JobError> {
    use crate::insoles::default_threads;
    use crate::recommend::{recommend_with_progress, RecommendError, RecommendOptions, Target};
    let target = Target::from_value(params.get("target").cloned().unwrap_or(Value::Null), &crate::model::builtin())
        .map_err(|e| JobError::fatal("recommend.invalid", "The recommendation's target is invalid.", e.to_string()))?;
    let mut options: RecommendOptions = serde_json::from_value(params.get("options").cloned().unwrap_or(json!({})))
        .map_err(|e| JobError::fatal("recommend.invalid", "The recommendation's options are invalid.", e.to_string()))?;
    options.threads = default_threads();
    let mut stances = Vec::with_capacity(trials.len());
    for t in trials {
        stances.push(stance_of(&t.metadata, &t.kinematics, t.model.as_ref(), &format!("trial {}: ", t.id))?);
    }
    let started = std::time::Instant::now();
    let report = |done: usize, total: usize| {
        progress.set(0.02 + 0.97 * done as f64 / total.max(1) as f64);
        !progress.is_cancelled()
    };
    let rec = match recommend_with_progress(&stances, &target, &options, &report) {
        Ok(r) => r,
        Err(RecommendError::Cancelled) => return Err(JobError::Cancelled),
        Err(e @ (RecommendError::Target(_) | RecommendError::Options(_))) => {
            return Err(JobError::fatal("recommend.invalid", "The recommendation's target or options are invalid.", e.to_string()))
        }
        Err(e @ RecommendError::NoTrials) => {
            return Err(JobError::fatal("recommend.no_usable_trials", "The patient has no trial that can be simulated.", e.to_string()))
        }
        Err(e @ RecommendError::Simulation { .. }) => {
            return Err(JobError::fatal("predict.simulation_failed", "A simulation of the recommendation failed.", e.to_string()))
        }
    };
    let mut value = serde_json::to_value(&rec)
        .map_err(|e| JobError::fatal("internal.serialize", "The result could not be stored.", e.to_string()))?;
    if let Value::Object(m) = &mut value {
        m.insert("patient_id".into(), params.get("patient_id").cloned().unwrap_or(Value::Null));
        m.insert("trial_ids".into(), json!(trials.iter().map(|t| &t.id).collect::<Vec<_>>()));
        m.insert("model_ids".into(), json!(trials.iter().map(|t| t.model.as_ref().map(|m| &m.id)).collect::<Vec<_>>()));
        m.insert("target".into(), json!(target));
        m.insert("controller".into(), json!(options.controller));
        m.insert("threads".into(), json!(options.threads));
        m.insert("elapsed_s".into(), json!(started.elapsed().as_secs_f64()));
        m.insert("model".into(), json!(if trials.iter().any(|t| t.model.is_some()) { "patient" } else { "builtin" }));
    }
    Ok(JobOutput { result: Some(("insole_recommendation".into(), value)), follow_ups: Vec::new() })
}

fn diagnostic(params: &Value, attempt: i64, progress: &Progress) -> Result<JobOutput, JobError> {
    let duration_ms = params.get("duration_ms").and_then(Value::as_u64).unwrap_or(0).min(600_000);
    let fail_attempts = params.get("fail_attempts").and_then(Value::as_i64).unwrap_or(0);
    let fatal = params.get("fatal").and_then(Value::as_bool).unwrap_or(false);
    let start = std::time::Instant::now();
    let mut spins: u64 = 0;
    while start.elapsed().as_millis() < duration_ms as u128 {
        if progress.is_cancelled() {
            return Err(JobError::Cancelled);
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
        spins += 1;
        progress.set(start.elapsed().as_millis() as f64 / duration_ms.max(1) as f64);
    }
    if attempt <= fail_attempts {
        let err = JobError::Retryable {
            code: "diagnostic.requested_failure".into(),
            message: "A diagnostic job failed on request.".into(),
            detail: format!("attempt {attempt} of the first {fail_attempts} set to fail"),
        };
        return Err(if fatal { JobError::fatal("diagnostic.requested_failure", "A diagnostic job failed on request.", "fatal") } else { err });
    }
    Ok(JobOutput { result: Some(("diagnostic".into(), json!({"attempt": attempt, "ticks": spins}))), follow_ups: Vec::new() })
}
