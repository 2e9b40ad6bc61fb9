//! `insole_study`: the insole study over a cohort ([`crate::insoles::study`],
//! thesis chapter 6; the job has no trial; params: `patient_ids` (null:
//! every patient of the clinic), `insoles`, `controller`, `grid`): every
//! barefoot walking trial of those patients whose `kinematics` result keeps
//! the full contact model, at the time the job runs, is simulated barefoot
//! and with each insole, then the mixed model per joint x plane x phase
//! P1-P3 is fitted with each patient a subject; stored as result
//! `insole_study` (trial_id null, found by its job). Each trial's sweep is
//! stored as it finishes (table `study_sweep`, [`Progress::keep`]), so a
//! worker killed mid-study loses at most the trial it was simulating: the
//! re-claimed job reads the stored sweeps back and simulates only the
//! others. Queued by `POST /v1/cohort/insole-study`.

use super::input::{model_fields, patient_model, stored_metadata, JobInput, ModelText, ResultHeader};
use super::outcome::{to_json_value, JobError, JobOutput, Progress};
use super::predict::{prediction_of, stance_of, sweep_error, SweepParams};
use crate::insoles::study::{fit_insole_study, InsoleStudy, StudyTrial, STUDY_MODEL_METHOD};
use crate::insoles::{default_threads, run_sweep_with_progress, ControllerMode, SweepResult};
use crate::recording::Side;
use crate::store::{ClaimedJob, Db, ResultKind};
use crate::upload_metadata::TrialMetadata;
use serde::Serialize;
use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};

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

/// Whether a trial (its condition label and stored `kinematics` result)
/// enters an insole study: the study simulates barefoot trials, the insole
/// added to the barefoot foot (docs/method.md 6), so shod trials are not its
/// input; and only kinematics that keep the full contact model can be
/// simulated.
pub fn is_study_trial(condition: &str, kinematics: &str) -> bool {
    enters_study(condition, &ResultHeader::of(kinematics))
}

/// [`is_study_trial`] on a result header already read.
fn enters_study(condition: &str, kinematics: &ResultHeader) -> bool {
    condition.eq_ignore_ascii_case("barefoot") && kinematics.contact_full.is_some()
}

/// The stored `insole_study` result.
#[derive(Serialize)]
struct StudyResult<'a> {
    study: &'a InsoleStudy,
    trials: Vec<StudyTrialRecord<'a>>,
    controller: ControllerMode,
    grid: &'a Value,
    /// Simulations this attempt ran (resumed trials' sweeps were read back).
    simulations: usize,
    threads: usize,
    elapsed_s: f64,
    model: &'static str,
    method: String,
}

/// How one trial entered the study.
#[derive(Serialize)]
struct StudyTrialRecord<'a> {
    trial_id: &'a str,
    patient_id: &'a str,
    side: Side,
    /// Its sweep was read back from an earlier attempt.
    resumed: bool,
    sweep_s: f64,
    model: &'static str,
    model_id: Option<String>,
}

/// The trials of the study (module docs): the clinic's (or the listed
/// patients') barefoot walking trials with simulatable kinematics, with
/// this job's sweeps stored by earlier attempts.
pub(super) async fn load(db: &Db, job: &ClaimedJob) -> Result<JobInput, JobError> {
    let only: Option<BTreeSet<String>> = match job.params.get("patient_ids") {
        None | Some(Value::Null) => None,
        Some(v) => Some(
            serde_json::from_value(v.clone())
                .map_err(|e| JobError::fatal("insole_study.invalid", "The study's patient list is invalid.", e.to_string()))?,
        ),
    };
    let done: BTreeMap<String, String> = db.study_sweeps(&job.clinic_id, &job.id).await?.into_iter().collect();
    let mut trials = Vec::new();
    for r in db.cohort_results(&job.clinic_id, ResultKind::Kinematics).await? {
        let header = ResultHeader::of(&r.content);
        if only.as_ref().is_some_and(|p| !p.contains(&r.patient_id)) || !enters_study(&r.condition, &header) {
            continue;
        }
        let Some(trial) = db.get_trial(&job.clinic_id, &r.trial_id).await? else { continue };
        let metadata = stored_metadata(&trial.metadata)?;
        let done = done.get(&r.trial_id).cloned();
        let model = patient_model(db, &job.clinic_id, header.model_id).await?;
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

/// Each trial's sweep (read back when an earlier attempt stored it, else
/// simulated and kept at once), then the mixed model over all of them.
pub(super) fn compute(trials: &[StudyTrialInput], params: &Value, progress: &Progress) -> Result<JobOutput, JobError> {
    let sweep_params = SweepParams::of(params)?;
    let threads = default_threads();
    let started = std::time::Instant::now();
    let total = trials.len() as f64;
    let mut study_trials = Vec::with_capacity(trials.len());
    let mut records = Vec::with_capacity(trials.len());
    for (i, t) in trials.iter().enumerate() {
        let t0 = std::time::Instant::now();
        // The study fits each sweep as stored (parsed from its JSON text), so
        // a resumed attempt fits exactly what a fresh one would.
        let text = match &t.done {
            Some(text) => text.clone(),
            None => {
                let report = |done: usize, n: usize| {
                    progress.set((i as f64 + done as f64 / n.max(1) as f64) / total * 0.99);
                    !progress.is_cancelled()
                };
                let value = simulate_trial(t, &sweep_params, threads, &report)?;
                progress.keep(&t.id, value.clone());
                value.to_string()
            }
        };
        let sweep: SweepResult = serde_json::from_str(&text).map_err(|e| {
            JobError::fatal("insole_study.sweep_unreadable", "A stored sweep of the study is unreadable.", format!("trial {}: {e}", t.id))
        })?;
        let (model, model_id) = model_fields(t.model.as_ref());
        records.push(StudyTrialRecord {
            trial_id: &t.id,
            patient_id: &t.patient_id,
            side: t.metadata.side,
            resumed: t.done.is_some(),
            sweep_s: t0.elapsed().as_secs_f64(),
            model,
            model_id,
        });
        study_trials.push(StudyTrial { subject: t.patient_id.clone(), side: t.metadata.side, trial: t.id.clone(), sweep });
        progress.set((i + 1) as f64 / total * 0.99);
    }
    let study = fit_insole_study(&study_trials)
        .map_err(|e| JobError::fatal("insole_study.fit", "The study's mixed model could not be fitted.", e.to_string()))?;
    let result = StudyResult {
        study: &study,
        trials: records,
        controller: sweep_params.controller,
        grid: &sweep_params.grid,
        simulations: trials.iter().filter(|t| t.done.is_none()).count() * (sweep_params.insoles.len() + 1),
        threads,
        elapsed_s: started.elapsed().as_secs_f64(),
        model: if trials.iter().any(|t| t.model.is_some()) { "per trial (see trials[].model)" } else { "builtin" },
        method: format!(
            "Each patient a subject; every barefoot walking trial with estimated kinematics (as stored: PiGe or \
the trial's marker set, calibrated where the patient has a calibration) {STUDY_MODEL_METHOD} Simulations are deterministic: \
read the estimates and their intervals first."
        ),
    };
    JobOutput::stored(ResultKind::InsoleStudy, &result)
}

/// One trial's sweep, as JSON.
fn simulate_trial(
    t: &StudyTrialInput,
    sweep_params: &SweepParams,
    threads: usize,
    report: &(dyn Fn(usize, usize) -> bool + Sync),
) -> Result<Value, JobError> {
    let label = format!("trial {}: ", t.id);
    let stance = stance_of(&t.metadata, &t.kinematics, t.model.as_ref(), &label)?;
    let prediction = prediction_of(&stance, &label)?;
    let sweep = run_sweep_with_progress(&prediction, &sweep_params.insoles, sweep_params.controller, threads, report).map_err(sweep_error)?;
    to_json_value(&sweep)
}
