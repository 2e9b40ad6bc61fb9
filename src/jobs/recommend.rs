//! `recommend`: the insole recommendation ([`crate::recommend`]) for a
//! patient (the job has no trial; params: `patient_id`, `target`,
//! `options`): every trial of the patient whose `kinematics` result keeps
//! the full contact model, at the time the job runs, is simulated over the
//! stiffness search; stored as result `insole_recommendation` (trial_id
//! null, found by its job); queued by `POST
//! /v1/patients/{id}/insole-recommendation`.

use super::input::{simulatable_kinematics, JobInput, KinematicsInput};
use super::outcome::{JobError, JobOutput, Progress};
use super::predict::stance_of;
use crate::insoles::{default_threads, ControllerMode};
use crate::recommend::{recommend_with_progress, Recommendation, RecommendError, RecommendOptions, Target};
use crate::store::{ClaimedJob, Db, ResultKind};
use serde::Serialize;
use serde_json::{json, Value};

/// A `recommend` job's parameters, as the API queued them. The target and
/// options are read when the job computes (their errors come after the
/// patient's and the trials').
pub struct RecommendJob {
    /// The patient (of the job's clinic).
    pub patient_id: String,
    /// `crate::recommend::Target` as JSON.
    target: Value,
    /// `RecommendOptions` as JSON (default: all defaults).
    options: Value,
}

impl RecommendJob {
    /// Read from a job's params; no patient is fatal (`job.invalid`).
    fn of(params: &Value) -> Result<RecommendJob, JobError> {
        let patient_id = params
            .get("patient_id")
            .and_then(Value::as_str)
            .ok_or_else(|| JobError::fatal("job.invalid", "The job has no patient.", "recommend without patient_id"))?;
        Ok(RecommendJob {
            patient_id: patient_id.to_string(),
            target: params.get("target").cloned().unwrap_or(Value::Null),
            options: params.get("options").cloned().unwrap_or(json!({})),
        })
    }
}

/// The stored `insole_recommendation` result: the recommendation and what
/// it was computed over.
#[derive(Serialize)]
struct RecommendationResult<'a> {
    #[serde(flatten)]
    recommendation: &'a Recommendation,
    patient_id: &'a str,
    trial_ids: Vec<&'a str>,
    /// Per trial, its patient model (null: built-in).
    model_ids: Vec<Option<&'a str>>,
    target: &'a Target,
    controller: ControllerMode,
    threads: usize,
    elapsed_s: f64,
    /// `patient` when any trial used a patient's model, else `builtin`.
    model: &'static str,
}

/// The patient's trials that can be simulated.
pub(super) async fn load(db: &Db, job: &ClaimedJob) -> Result<JobInput, JobError> {
    let params = RecommendJob::of(&job.params)?;
    // Scoped by the job's clinic: a job only ever sees its own clinic's patient.
    db.get_patient(&job.clinic_id, &params.patient_id)
        .await?
        .ok_or_else(|| JobError::fatal("patient.gone", "The patient was deleted.", "patient not found"))?;
    let mut trials = Vec::new();
    for t in db.list_trials(&job.clinic_id, &params.patient_id).await? {
        if let Some(k) = simulatable_kinematics(db, &job.clinic_id, &t.id, &t.metadata).await? {
            trials.push(k);
        }
    }
    if trials.is_empty() {
        return Err(JobError::fatal(
            "recommend.no_usable_trials",
            "The patient has no trial with estimated kinematics that can be simulated.",
            "no kinematics result with contact_full",
        ));
    }
    Ok(JobInput::Recommend { trials, params })
}

/// The stiffness search over the patient's trials.
pub(super) fn compute(trials: &[KinematicsInput], params: &RecommendJob, progress: &Progress) -> Result<JobOutput, JobError> {
    let target = Target::from_value(params.target.clone(), &crate::model::builtin())
        .map_err(|e| JobError::fatal("recommend.invalid", "The recommendation's target is invalid.", e.to_string()))?;
    let mut options: RecommendOptions = serde_json::from_value(params.options.clone())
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
    let recommendation = recommend_with_progress(&stances, &target, &options, &report).map_err(recommend_error)?;
    let result = RecommendationResult {
        recommendation: &recommendation,
        patient_id: &params.patient_id,
        trial_ids: trials.iter().map(|t| t.id.as_str()).collect(),
        model_ids: trials.iter().map(|t| t.model.as_ref().map(|m| m.id.as_str())).collect(),
        target: &target,
        controller: options.controller,
        threads: options.threads,
        elapsed_s: started.elapsed().as_secs_f64(),
        model: if trials.iter().any(|t| t.model.is_some()) { "patient" } else { "builtin" },
    };
    JobOutput::stored(ResultKind::InsoleRecommendation, &result)
}

/// A failed recommendation as a job error.
fn recommend_error(e: RecommendError) -> JobError {
    match e {
        RecommendError::Cancelled => JobError::Cancelled,
        e @ (RecommendError::Target(_) | RecommendError::Options(_)) => {
            JobError::fatal("recommend.invalid", "The recommendation's target or options are invalid.", e.to_string())
        }
        e @ RecommendError::NoTrials => {
            JobError::fatal("recommend.no_usable_trials", "The patient has no trial that can be simulated.", e.to_string())
        }
        e @ RecommendError::Simulation { .. } => {
            JobError::fatal("predict.simulation_failed", "A simulation of the recommendation failed.", e.to_string())
        }
    }
}
