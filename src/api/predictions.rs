//! Insole predictions over HTTP (issue 6): `POST /v1/trials/{id}/insole-predictions`
//! queues a `predict` job ([`crate::jobs`]) over the trial's estimated
//! stance; `GET` on the same path returns its latest result; `GET
//! /v1/patients/{id}/insole-predictions` gathers the patient's trials.
//!
//! Per patient, each insole's difference from barefoot per joint, plane and
//! phase is the mean +- SD over the patient's predicted trials (both legs
//! pooled: a leg is a trial), with a one-sample two-sided t-test of "no
//! difference" over those trials (df = n - 1, alpha 0.05, no correction:
//! it marks cells, it does not claim a finding; `significant` is null when
//! n < 2). For cohorts use the mixed model of `POST /v1/cohort/comparisons`.
//!
//! The mechanism beside each effect ([`crate::insoles::mechanism`]): each
//! insole of a trial's prediction carries `forefoot_to_calcaneus_deflection_deg`
//! (the barefoot rotation of the forefoot relative to the calcaneus from
//! heel strike, degrees) and `bushing_moment_nm` (the insole bushing's moment
//! on the forefoot in that insole's simulation, N m), each `{bending: {P1..P4},
//! torsion: {P1..P4}}`, bending plantarflexion +, torsion eversion +. The
//! patient view gives their mean, SD and n over the trials that have them
//! ([`MechanismCell`]; no test: they are not differences from zero).

use crate::store::{JobKind, ResultKind};
use super::extract::{JsonIn, PathIn};
use super::jobs::{accept_job, JobOut};
use super::{ApiError, Auth, St};
use crate::insoles::{thesis_69, ControllerMode, Insole};
use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use std::collections::BTreeMap;

/// This resource's routes.
pub fn router() -> axum::Router<super::AppState> {
    use axum::routing::{get, post};
    axum::Router::new()
        .route("/v1/trials/{id}/insole-predictions", post(create_prediction).get(get_trial_predictions))
        .route("/v1/patients/{id}/insole-predictions", get(get_patient_predictions))
}

/// Largest stiffness accepted, N m/rad: ten times the thesis' largest
/// bending stiffness (90 N m/rad, docs/method.md section 6); beyond it the
/// insole is rigid for the model.
pub const MAX_STIFFNESS_N_M_PER_RAD: f64 = 1000.0;
/// Most insoles in one request (the thesis grid has 69).
pub const MAX_INSOLES: usize = 200;

/// Request body: a named grid or a list of insoles.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PredictionIn {
    /// `thesis-69`: T = 1..6 (B = 0), B = 10..90 step 10 (T = 0) and all 54 combinations.
    pub grid: Option<String>,
    /// Insoles `[{bending, torsion}]`, N m/rad, 0..1000, at most 200.
    pub insoles: Option<Vec<InsoleIn>>,
    /// `passive` (default; k_p 0.01, k_v 0.2) or `adapting` (k_p 100, k_v 20).
    pub controller: Option<String>,
}

/// One insole of a request.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct InsoleIn {
    /// k_B about the medio-lateral axis, N m/rad.
    pub bending: f64,
    /// k_T about the antero-posterior axis, N m/rad.
    pub torsion: f64,
}

/// The insoles of a request (`grid` or `insoles`), validated; errors
/// name the field (problem code `prediction.invalid`).
pub(super) fn requested_insoles(grid: &Option<String>, insoles: &Option<Vec<InsoleIn>>) -> Result<(Vec<Insole>, Value), ApiError> {
    match (grid, insoles) {
        (Some(_), Some(_)) | (None, None) => Err(ApiError::field(
            "prediction.invalid",
            "grid",
            "Give either `grid` (\"thesis-69\") or `insoles` ([{bending, torsion}]), not both.",
        )),
        (Some(g), None) => {
            if g == "thesis-69" {
                Ok((thesis_69(), json!(g)))
            } else {
                Err(ApiError::field("prediction.invalid", "grid", "The only named grid is \"thesis-69\"."))
            }
        }
        (None, Some(list)) => {
            if list.is_empty() || list.len() > MAX_INSOLES {
                return Err(ApiError::field("prediction.invalid", "insoles", "Expected 1 to 200 insoles."));
            }
            let mut out = Vec::with_capacity(list.len());
            for (i, ins) in list.iter().enumerate() {
                for (name, v) in [("bending", ins.bending), ("torsion", ins.torsion)] {
                    if !(v.is_finite() && (0.0..=MAX_STIFFNESS_N_M_PER_RAD).contains(&v)) {
                        return Err(ApiError::field(
                            "prediction.invalid",
                            &format!("insoles[{i}].{name}"),
                            "Expected a stiffness in N m/rad from 0 to 1000.",
                        ));
                    }
                }
                out.push(Insole { bending: ins.bending, torsion: ins.torsion });
            }
            Ok((out, Value::Null))
        }
    }
}

/// The controller of a request (default `passive`).
pub(super) fn requested_controller(controller: Option<&str>) -> Result<ControllerMode, ApiError> {
    match controller.unwrap_or("passive") {
        "passive" => Ok(ControllerMode::Passive),
        "adapting" => Ok(ControllerMode::Adapting),
        _ => Err(ApiError::field("prediction.invalid", "controller", "Expected `passive` or `adapting`.")),
    }
}

/// Why a trial has no result of `result_kind` yet, from its `job_kind` jobs.
async fn missing_result(state: &St, clinic_id: &str, trial_id: &str, job_kind: JobKind, what: &str) -> Result<ApiError, ApiError> {
    let jobs = state.db.trial_jobs(clinic_id, trial_id).await?;
    let upstream_pending = jobs.iter().any(|j| j.state == "queued" || j.state == "running");
    let (code, detail) = match jobs.iter().rev().find(|j| j.is(job_kind)) {
        Some(j) if j.state == "failed" || j.state == "cancelled" => {
            ("result.failed", format!("The {job_kind} job for this trial did not succeed; see its error."))
        }
        Some(_) => ("result.pending", format!("Not computed yet: poll the trial's {job_kind} job.")),
        None if upstream_pending => ("result.pending", "Not computed yet: poll the trial's jobs.".to_string()),
        None => ("result.not_requested", format!("No {what} for this trial yet.")),
    };
    Ok(ApiError::new(StatusCode::CONFLICT, code, &detail))
}

/// Queue a prediction of insoles' effects on the trial (202 with the job).
#[utoipa::path(post, path = "/v1/trials/{id}/insole-predictions", params(("id" = String, Path)), request_body = PredictionIn, tag = "insoles",
    responses((status = 202, description = "The queued `predict` job", body = JobOut, headers(("Location" = String, description = "The job: `/v1/jobs/{id}`")))),
    security(("bearer" = [])))]
pub async fn create_prediction(state: St, Auth(caller): Auth, PathIn(id): PathIn<String>, JsonIn(body): JsonIn<PredictionIn>) -> Result<Response, ApiError> {
    let trial = state.db.get_trial(&caller.clinic_id, &id).await?.ok_or_else(|| ApiError::not_found("trial"))?;
    let (insoles, grid) = requested_insoles(&body.grid, &body.insoles)?;
    let controller = requested_controller(body.controller.as_deref())?;
    let Some(text) = state.db.trial_result(&caller.clinic_id, &trial.id, ResultKind::Kinematics).await? else {
        return Err(missing_result(&state, &caller.clinic_id, &trial.id, JobKind::Estimate, "estimated kinematics").await?);
    };
    // Results stored before the full contact model was kept cannot be simulated.
    let has_contact = serde_json::from_str::<Value>(&text)
        .map(|v| v.get("contact_full").is_some_and(|c| !c.is_null()))
        .unwrap_or(false);
    if !has_contact {
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            "kinematics.outdated",
            "This trial's kinematics were estimated by an older version without the full contact model; upload the trial again.",
        ));
    }
    let params = json!({"insoles": insoles, "controller": controller, "grid": grid});
    accept_job(&state, &caller, Some(&trial.id), JobKind::Predict, &params, "prediction.create", Some(&trial.patient_id), Some(&trial.id)).await
}

/// The trial's latest insole prediction: per insole the difference from
/// barefoot per joint, plane and phase (degrees, insole - barefoot, signs of
/// docs/conventions.md) and the 101-point joint-angle curves; barefoot curves.
/// Beside the differences, per insole and phase, the mechanism:
/// `forefoot_to_calcaneus_deflection_deg` (the barefoot rotation of the
/// forefoot relative to the calcaneus from heel strike: what the insole
/// resists; degrees) and `bushing_moment_nm` (the insole's moment on the
/// forefoot in its simulation; N m), each `{bending: {P1..P4}, torsion:
/// {P1..P4}}` on the calcaneus-fixed insole axes, bending plantarflexion +,
/// torsion eversion + (docs/insoles.md, "The mechanism").
#[utoipa::path(get, path = "/v1/trials/{id}/insole-predictions", params(("id" = String, Path)), tag = "insoles",
    responses((status = 200, description = "The trial's latest insole prediction", body = Object)),
    security(("bearer" = [])))]
pub async fn get_trial_predictions(state: St, Auth(caller): Auth, PathIn(id): PathIn<String>) -> Result<Response, ApiError> {
    let trial = state.db.get_trial(&caller.clinic_id, &id).await?.ok_or_else(|| ApiError::not_found("trial"))?;
    let Some(text) = state.db.trial_result(&caller.clinic_id, &trial.id, ResultKind::InsolePredictions).await? else {
        return Err(missing_result(&state, &caller.clinic_id, &trial.id, JobKind::Predict, "insole prediction").await?);
    };
    state.db.audit(&caller, "prediction.read", Some(&trial.patient_id), Some(&trial.id)).await?;
    let mut resp = text.into_response();
    resp.headers_mut().insert(header::CONTENT_TYPE, HeaderValue::from_static("application/json"));
    Ok(resp)
}

/// One cell of the patient summary.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct PatientCell {
    /// Mean over the trials, degrees.
    pub mean_deg: f64,
    /// Sample SD over the trials, degrees (null for one trial).
    pub sd_deg: Option<f64>,
    /// Trials.
    pub n: usize,
    /// Two-sided one-sample t-test p-value (null for one trial or zero SD).
    pub p: Option<f64>,
    /// p < 0.05 (null when p is).
    pub significant: Option<bool>,
}

/// Mean, SD and t-test of one cell's values (module docs).
pub fn summarise_cell(values: &[f64]) -> PatientCell {
    let n = values.len();
    let [mean, sd] = crate::stats::mean_sd(values);
    if n < 2 {
        return PatientCell { mean_deg: mean, sd_deg: None, n, p: None, significant: None };
    }
    let p = if sd > 0.0 {
        let t = mean / (sd / (n as f64).sqrt());
        Some(crate::stats::special::student_t_two_sided_p(t, (n - 1) as f64))
    } else {
        None
    };
    PatientCell { mean_deg: mean, sd_deg: Some(sd), n, p, significant: p.map(|p| p < 0.05) }
}

/// One cell of the patient's mechanism summary (unit: the field's, deg or N m).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct MechanismCell {
    /// Mean over the trials.
    pub mean: f64,
    /// Sample SD over the trials (null for one trial).
    pub sd: Option<f64>,
    /// Trials.
    pub n: usize,
}

/// Mean, SD and n of one mechanism cell.
pub fn summarise_mechanism_cell(values: &[f64]) -> MechanismCell {
    let [mean, sd] = crate::stats::mean_sd(values);
    MechanismCell { mean, sd: (values.len() >= 2).then_some(sd), n: values.len() }
}

/// The mechanism fields of an insole outcome (crate::insoles::InsoleOutcome).
pub const MECHANISM_FIELDS: [&str; 2] = ["forefoot_to_calcaneus_deflection_deg", "bushing_moment_nm"];

/// Gathers stored sweep results: per (k_B, k_T), JOINT -> PLANE -> PHASE -> values
/// (or, for the mechanism, FIELD -> COMPONENT -> PHASE -> values).
type Gathered = BTreeMap<(u64, u64), BTreeMap<String, BTreeMap<String, BTreeMap<String, Vec<f64>>>>>;

/// Adds `tree`'s numbers (`{A: {B: {C: number}}}`) into `cell`, under `prefix` -> A -> B -> C
/// when `prefix` is given, else A -> B -> C.
fn gather_tree(cell: &mut BTreeMap<String, BTreeMap<String, BTreeMap<String, Vec<f64>>>>, prefix: Option<&str>, tree: Option<&Value>) {
    match prefix {
        Some(p) => {
            for (b, cs) in tree.and_then(Value::as_object).into_iter().flatten() {
                for (c, v) in cs.as_object().into_iter().flatten() {
                    if let Some(x) = v.as_f64().filter(|x| x.is_finite()) {
                        cell.entry(p.to_string()).or_default().entry(b.clone()).or_default().entry(c.clone()).or_default().push(x);
                    }
                }
            }
        }
        None => {
            for (a, bs) in tree.and_then(Value::as_object).into_iter().flatten() {
                for (b, cs) in bs.as_object().into_iter().flatten() {
                    for (c, v) in cs.as_object().into_iter().flatten() {
                        if let Some(x) = v.as_f64().filter(|x| x.is_finite()) {
                            cell.entry(a.clone()).or_default().entry(b.clone()).or_default().entry(c.clone()).or_default().push(x);
                        }
                    }
                }
            }
        }
    }
}

/// The patient's summary from stored sweeps (each a trial's result JSON).
pub fn patient_summary(sweeps: &[Value]) -> Vec<Value> {
    let mut gathered: Gathered = BTreeMap::new();
    let mut mechanism: Gathered = BTreeMap::new();
    for sweep in sweeps {
        for ins in sweep.get("insoles").and_then(Value::as_array).into_iter().flatten() {
            let (Some(b), Some(t)) = (ins.get("bending").and_then(Value::as_f64), ins.get("torsion").and_then(Value::as_f64)) else {
                continue;
            };
            let key = (b.to_bits(), t.to_bits());
            gather_tree(gathered.entry(key).or_default(), None, ins.get("differences"));
            // Results stored before the mechanism was reported have none.
            let mech = mechanism.entry(key).or_default();
            for field in MECHANISM_FIELDS {
                gather_tree(mech, Some(field), ins.get(field));
            }
        }
    }
    let mut out: Vec<(f64, f64, Value)> = gathered
        .into_iter()
        .map(|((b, t), joints)| {
            let (b, t) = (f64::from_bits(b), f64::from_bits(t));
            let mut n = 0;
            let differences: serde_json::Map<String, Value> = joints
                .into_iter()
                .map(|(joint, planes)| {
                    let planes: serde_json::Map<String, Value> = planes
                        .into_iter()
                        .map(|(plane, phases)| {
                            let phases: serde_json::Map<String, Value> = phases
                                .into_iter()
                                .map(|(phase, values)| {
                                    n = n.max(values.len());
                                    (phase, json!(summarise_cell(&values)))
                                })
                                .collect();
                            (plane, Value::Object(phases))
                        })
                        .collect();
                    (joint, Value::Object(planes))
                })
                .collect();
            let mut out = json!({"bending": b, "torsion": t, "trials": n, "differences": differences});
            for (field, components) in mechanism.remove(&(b.to_bits(), t.to_bits())).unwrap_or_default() {
                let components: serde_json::Map<String, Value> = components
                    .into_iter()
                    .map(|(component, phases)| {
                        let phases: serde_json::Map<String, Value> =
                            phases.into_iter().map(|(phase, values)| (phase, json!(summarise_mechanism_cell(&values)))).collect();
                        (component, Value::Object(phases))
                    })
                    .collect();
                out[field] = Value::Object(components);
            }
            (b, t, out)
        })
        .collect();
    out.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    out.into_iter().map(|(_, _, v)| v).collect()
}

/// A patient's insole predictions over all predicted trials (both legs):
/// per insole, joint, plane and phase the mean +- SD of the difference from
/// barefoot and a one-sample t-test (module docs); per insole the mechanism
/// (`forefoot_to_calcaneus_deflection_deg`, `bushing_moment_nm`: component
/// -> phase -> `{mean, sd, n}`, degrees and N m) over the trials that have it.
#[utoipa::path(get, path = "/v1/patients/{id}/insole-predictions", params(("id" = String, Path)), tag = "insoles",
    responses((status = 200, description = "The patient's predictions pooled over trials and legs", body = Object)),
    security(("bearer" = [])))]
pub async fn get_patient_predictions(state: St, Auth(caller): Auth, PathIn(id): PathIn<String>) -> Result<Json<Value>, ApiError> {
    state.db.get_patient(&caller.clinic_id, &id).await?.ok_or_else(|| ApiError::not_found("patient"))?;
    let mut sweeps = Vec::new();
    let mut trials = Vec::new();
    for t in state.db.list_trials(&caller.clinic_id, &id).await? {
        if let Some(text) = state.db.trial_result(&caller.clinic_id, &t.id, ResultKind::InsolePredictions).await? {
            let v: Value = serde_json::from_str(&text).map_err(|e| ApiError::internal(&e))?;
            trials.push(json!({"trial_id": t.id, "side": t.side, "condition": t.condition, "controller": v.get("controller")}));
            sweeps.push(v);
        }
    }
    if sweeps.is_empty() {
        return Err(ApiError::new(StatusCode::CONFLICT, "result.not_requested", "No trial of this patient has an insole prediction yet."));
    }
    state.db.audit(&caller, "prediction.read", Some(&id), None).await?;
    let phases = sweeps[0].get("phases").cloned().unwrap_or(Value::Null);
    Ok(Json(json!({
        "patient_id": id,
        "trials": trials,
        "phases": phases,
        "test": "one-sample two-sided t-test over the patient's trials (legs pooled), df = n - 1, alpha = 0.05, uncorrected",
        "insoles": patient_summary(&sweeps),
    })))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cell_with_known_values_has_the_textbook_test() {
        // values 1, 2, 3: mean 2, sd 1, t = 2 / (1 / sqrt 3) = 3.4641, df 2 -> p = 0.0742.
        let c = summarise_cell(&[1.0, 2.0, 3.0]);
        assert!((c.mean_deg - 2.0).abs() < 1e-12);
        assert!((c.sd_deg.unwrap() - 1.0).abs() < 1e-12);
        assert!((c.p.unwrap() - 0.07418).abs() < 1e-4, "{c:?}");
        assert_eq!(c.significant, Some(false));
        let one = summarise_cell(&[0.7]);
        assert_eq!((one.sd_deg, one.p, one.significant), (None, None, None));
    }

    #[test]
    fn summaries_pool_trials_per_insole() {
        let sweep = |d: f64| {
            json!({"insoles": [{"bending": 10.0, "torsion": 1.0,
                "differences": {"midfoot_forefoot": {"sagittal": {"P1": d, "P2": 2.0 * d}}}}]})
        };
        let out = patient_summary(&[sweep(1.0), sweep(3.0)]);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0]["trials"], 2);
        assert_eq!(out[0]["differences"]["midfoot_forefoot"]["sagittal"]["P2"]["mean_deg"], 4.0);
        // Sweeps stored before the mechanism was reported have none.
        assert!(out[0].get("bushing_moment_nm").is_none(), "{}", out[0]);
    }

    #[test]
    fn summaries_pool_the_mechanism() {
        let sweep = |d: f64, m: Option<f64>| {
            let mut ins = json!({"bending": 90.0, "torsion": 0.0,
                "differences": {"midfoot_forefoot": {"sagittal": {"P3": d}}},
                "forefoot_to_calcaneus_deflection_deg": {"bending": {"P3": -d}, "torsion": {"P3": 0.5}}});
            if let Some(m) = m {
                ins["bushing_moment_nm"] = json!({"bending": {"P3": m}, "torsion": {"P3": 0.0}});
            }
            json!({"insoles": [ins]})
        };
        let out = patient_summary(&[sweep(1.0, Some(2.0)), sweep(3.0, Some(4.0)), sweep(5.0, None)]);
        let d = &out[0]["forefoot_to_calcaneus_deflection_deg"]["bending"]["P3"];
        assert_eq!((d["mean"].as_f64(), d["n"].as_u64()), (Some(-3.0), Some(3)), "{d}");
        assert!((d["sd"].as_f64().unwrap() - 2.0).abs() < 1e-12);
        let m = &out[0]["bushing_moment_nm"]["bending"]["P3"];
        assert_eq!((m["mean"].as_f64(), m["n"].as_u64()), (Some(3.0), Some(2)), "{m}");
        let t = &out[0]["bushing_moment_nm"]["torsion"]["P3"];
        assert_eq!((t["mean"].as_f64(), t["sd"].as_f64()), (Some(0.0), Some(0.0)));
        let one = summarise_mechanism_cell(&[1.5]);
        assert_eq!((one.mean, one.sd, one.n), (1.5, None, 1));
    }
}
