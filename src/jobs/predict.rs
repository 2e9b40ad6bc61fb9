//! `predict`: the insole prediction ([`crate::insoles`]): barefoot plus the
//! requested insoles simulated over the trial's estimated stance on the
//! worker's cores, stored as result `insole_predictions`; queued by `POST
//! /v1/trials/{id}/insole-predictions` (params: `insoles` `[{bending,
//! torsion}]`, `controller`, `grid`). Also the sweep's pieces that
//! `recommend` and `insole_study` share: its parameters, the stance of a
//! stored trial, its reference torques, its errors.

use super::input::{job_trial, model_fields, model_for, patient_model, stored_metadata, JobInput, KinematicsInput, ModelText, ResultHeader};
use super::outcome::{JobError, JobOutput, Progress};
use crate::insoles::{default_threads, run_sweep_with_progress, ControllerMode, Insole, PredictError, Prediction, StanceTrial, SweepResult};
use crate::store::{ClaimedJob, Db, JobKind, ResultKind};
use crate::upload_metadata::TrialMetadata;
use serde::Serialize;
use serde_json::{json, Value};

/// The stored `insole_predictions` result: the sweep and how it ran.
#[derive(Serialize)]
struct PredictionResult<'a> {
    #[serde(flatten)]
    sweep: &'a SweepResult,
    /// Phase name -> [start, end] fraction of stance.
    phases: serde_json::Map<String, Value>,
    /// Barefoot plus the insoles.
    simulations: usize,
    threads: usize,
    elapsed_s: f64,
    /// The named grid the insoles came from (`thesis-69`), if any.
    grid: &'a Value,
    /// `builtin` or `patient`.
    model: &'static str,
    model_id: Option<String>,
}

/// The trial and its stored kinematics.
pub(super) async fn load(db: &Db, job: &ClaimedJob) -> Result<JobInput, JobError> {
    let (trial_id, trial) = job_trial(db, job, JobKind::Predict).await?;
    let metadata = stored_metadata(&trial.metadata)?;
    let kinematics = db.trial_result(&job.clinic_id, trial_id, ResultKind::Kinematics).await?.ok_or_else(|| {
        JobError::fatal("predict.no_kinematics", "The trial has no estimated kinematics to predict from.", "no kinematics result")
    })?;
    let model = patient_model(db, &job.clinic_id, ResultHeader::of(&kinematics).model_id).await?;
    let trial = KinematicsInput { id: trial_id.to_string(), metadata, kinematics, model };
    Ok(JobInput::Predict { trial, params: job.params.clone() })
}

/// The sweep over one trial.
pub(super) fn compute(trial: &KinematicsInput, params: &Value, progress: &Progress) -> Result<JobOutput, JobError> {
    let sweep_params = SweepParams::of(params)?;
    let stance = stance_of(&trial.metadata, &trial.kinematics, trial.model.as_ref(), "")?;
    let prediction = prediction_of(&stance, "")?;
    progress.set(0.05);
    let threads = default_threads();
    let started = std::time::Instant::now();
    let report = |done: usize, total: usize| {
        progress.set(0.05 + 0.95 * done as f64 / total.max(1) as f64);
        !progress.is_cancelled()
    };
    let sweep = run_sweep_with_progress(&prediction, &sweep_params.insoles, sweep_params.controller, threads, &report).map_err(sweep_error)?;
    let phases = crate::outcomes::PHASES.iter().map(|(name, a, b)| (name.to_string(), json!([a, b]))).collect();
    let (model, model_id) = model_fields(trial.model.as_ref());
    let result = PredictionResult {
        sweep: &sweep,
        phases,
        simulations: sweep_params.insoles.len() + 1,
        threads,
        elapsed_s: started.elapsed().as_secs_f64(),
        grid: &sweep_params.grid,
        model,
        model_id,
    };
    JobOutput::stored(ResultKind::InsolePredictions, &result)
}

/// The parameters of a sweep (`predict` and `insole_study` jobs), as the
/// API queued them.
pub(super) struct SweepParams {
    /// The insoles to simulate besides barefoot.
    pub insoles: Vec<Insole>,
    /// Passive, or adapting (default passive).
    pub controller: ControllerMode,
    /// The named grid they came from, or null.
    pub grid: Value,
}

impl SweepParams {
    /// Read from a job's params; invalid ones are fatal (`predict.invalid`).
    pub(super) fn of(params: &Value) -> Result<SweepParams, JobError> {
        let insoles = serde_json::from_value(params.get("insoles").cloned().unwrap_or(Value::Null))
            .map_err(|e| JobError::fatal("predict.invalid", "The prediction's insole list is invalid.", e.to_string()))?;
        let controller = serde_json::from_value(params.get("controller").cloned().unwrap_or(json!("passive")))
            .map_err(|e| JobError::fatal("predict.invalid", "The prediction's controller mode is invalid.", e.to_string()))?;
        Ok(SweepParams { insoles, controller, grid: params.get("grid").cloned().unwrap_or(Value::Null) })
    }
}

/// The stance to simulate from a trial's stored kinematics (`trial`
/// prefixes the details: "" or "trial ID: ").
pub(super) fn stance_of(metadata: &TrialMetadata, kinematics: &str, model: Option<&ModelText>, trial: &str) -> Result<StanceTrial, JobError> {
    let k: crate::estimator::TrialKinematics = serde_json::from_str(kinematics).map_err(|e| {
        JobError::fatal("predict.kinematics_unreadable", "The trial's stored kinematics are unreadable.", format!("{trial}{e}"))
    })?;
    let (model, _) = model_for(model, metadata.side)?;
    StanceTrial::from_kinematics(&k, model).map_err(|e| {
        JobError::fatal(
            "predict.kinematics_incomplete",
            "The trial's kinematics cannot be simulated (estimate the trial again).",
            format!("{trial}{e}"),
        )
    })
}

/// The prediction (reference torques) over a stance.
pub(super) fn prediction_of<'a>(stance: &'a StanceTrial, trial: &str) -> Result<Prediction<'a>, JobError> {
    Prediction::new(stance, crate::dynamics::LigamentParameters::default()).map_err(|e| {
        JobError::fatal("predict.reference_failed", "The reference torques of the trial could not be computed.", format!("{trial}{e}"))
    })
}

/// A failed sweep as a job error (which simulation, and when).
pub(super) fn sweep_error(e: PredictError) -> JobError {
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
