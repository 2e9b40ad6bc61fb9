//! `POST /v1/cohort/comparisons`: conditions (barefoot / shoe / insole
//! labels) against a reference, per joint, plane and phase, with the linear
//! mixed model ([`crate::stats::cohort`]), plus each patient's arch type
//! from the pressure analysis.

use crate::store::{JobKind, ResultKind};
use super::extract::{JsonIn, PathIn, QueryIn};
use super::{ApiError, Auth, St};
use crate::stats::cohort::{compare_conditions, CohortComparison, CohortRow};
use axum::Json;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};

/// This resource's routes.
pub fn router() -> axum::Router<super::AppState> {
    use axum::routing::{get, post};
    axum::Router::new()
        .route("/v1/cohort/comparisons", post(compare))
        .route("/v1/cohort/insole-study", post(create_insole_study))
        .route("/v1/cohort/insole-study/{id}", get(get_insole_study))
}

/// Request body.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CohortIn {
    /// Reference condition (default `barefoot`).
    pub reference: Option<String>,
    /// Only these patients (default: all of the clinic's).
    pub patient_ids: Option<Vec<String>>,
    /// Only these conditions besides the reference (default: all).
    pub conditions: Option<Vec<String>>,
    /// `reml` (default) or `ml`.
    pub method: Option<String>,
}

/// A patient's group label.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct PatientGroup {
    /// Patient id.
    pub patient_id: String,
    /// Arch types of its trials' pressure analyses (high / normal / flat).
    pub arch_types: Vec<String>,
}

/// Response.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct CohortOut {
    /// The comparison (cells per joint, plane and phase).
    #[schema(value_type = Object)]
    pub comparison: CohortComparison,
    /// Trials used.
    pub trials: usize,
    /// Arch-type group labels per patient.
    pub groups: Vec<PatientGroup>,
}

/// The phase means of a stored kinematics result: JOINT -> PLANE -> PHASE -> deg.
fn phase_means(content: &Value) -> Vec<(String, String, String, f64)> {
    let mut out = Vec::new();
    if let Some(joints) = content.pointer("/outcomes/phase_means_deg").and_then(Value::as_object) {
        for (joint, planes) in joints {
            for (plane, phases) in planes.as_object().into_iter().flatten() {
                for (phase, v) in phases.as_object().into_iter().flatten() {
                    if let Some(x) = v.as_f64() {
                        out.push((joint.clone(), plane.clone(), phase.clone(), x));
                    }
                }
            }
        }
    }
    out
}

/// Compare conditions across the clinic's patients.
#[utoipa::path(post, path = "/v1/cohort/comparisons", request_body = CohortIn, tag = "analysis",
    responses((status = 200, description = "The comparison per joint, plane and phase", body = CohortOut)),
    security(("bearer" = [])))]
pub async fn compare(state: St, Auth(caller): Auth, JsonIn(body): JsonIn<CohortIn>) -> Result<Json<CohortOut>, ApiError> {
    let reference = body.reference.unwrap_or_else(|| "barefoot".into());
    if reference.trim().is_empty() || reference.len() > 100 {
        return Err(ApiError::field("cohort.invalid", "reference", "Expected a condition label of 1 to 100 characters."));
    }
    let method = match body.method.as_deref().unwrap_or("reml") {
        "reml" => crate::stats::Method::Reml,
        "ml" => crate::stats::Method::Ml,
        _ => return Err(ApiError::field("cohort.invalid", "method", "Expected `reml` or `ml`.")),
    };
    let only_patients: Option<BTreeSet<String>> = body.patient_ids.map(|v| v.into_iter().collect());
    let only_conditions: Option<BTreeSet<String>> = body.conditions.map(|v| v.into_iter().collect());
    let results = state.db.cohort_results(&caller.clinic_id, ResultKind::Kinematics).await?;
    let mut rows = Vec::new();
    let mut trials = BTreeSet::new();
    let mut patients = BTreeSet::new();
    for r in &results {
        if only_patients.as_ref().is_some_and(|p| !p.contains(&r.patient_id)) {
            continue;
        }
        if r.condition != reference && only_conditions.as_ref().is_some_and(|c| !c.contains(&r.condition)) {
            continue;
        }
        let Ok(content) = serde_json::from_str::<Value>(&r.content) else { continue };
        for (joint, plane, phase, value_deg) in phase_means(&content) {
            rows.push(CohortRow { subject: r.patient_id.clone(), condition: r.condition.clone(), side: r.side.clone(), joint, plane, phase, value_deg });
        }
        trials.insert(r.trial_id.clone());
        patients.insert(r.patient_id.clone());
    }
    if rows.is_empty() {
        return Err(ApiError::new(
            axum::http::StatusCode::CONFLICT,
            "cohort.no_data",
            "No estimated kinematics among the selected trials yet: upload trials with markers and wait for their estimate jobs.",
        ));
    }
    let comparison = tokio::task::spawn_blocking(move || compare_conditions(&rows, &reference, method, 0.05))
        .await
        .map_err(|e| ApiError::internal(&e))?;
    let mut arch: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for r in state.db.cohort_results(&caller.clinic_id, ResultKind::PressureAnalysis).await? {
        if !patients.contains(&r.patient_id) {
            continue;
        }
        if let Ok(v) = serde_json::from_str::<Value>(&r.content) {
            if let Some(t) = v.pointer("/arch/foot_type").and_then(Value::as_str) {
                arch.entry(r.patient_id.clone()).or_default().insert(t.to_string());
            }
        }
    }
    state.db.audit(&caller, "cohort.compare", None, None).await?;
    let groups = arch.into_iter().map(|(patient_id, t)| PatientGroup { patient_id, arch_types: t.into_iter().collect() }).collect();
    Ok(Json(CohortOut { comparison, trials: trials.len(), groups }))
}

/// Request body of the insole study: a named grid or a list of insoles,
/// the controller, and optionally which patients.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct InsoleStudyIn {
    /// Only these patients (default: all of the clinic's); 1 to 1000 ids.
    pub patient_ids: Option<Vec<String>>,
    /// `thesis-69`: T = 1..6 (B = 0), B = 10..90 step 10 (T = 0) and all 54 combinations.
    pub grid: Option<String>,
    /// Insoles `[{bending, torsion}]`, N m/rad, 0..1000, at most 200.
    pub insoles: Option<Vec<super::predictions::InsoleIn>>,
    /// `passive` (default; k_p 0.01, k_v 0.2) or `adapting` (k_p 100, k_v 20).
    pub controller: Option<String>,
}

/// Most patients one study may list.
pub const MAX_STUDY_PATIENTS: usize = 1000;

/// Queue the insole study over the clinic's patients (thesis chapter 6;
/// docs/method.md 7): every barefoot walking trial with estimated kinematics
/// (as stored: PiGe or the trial's marker set, calibrated where the patient
/// has a calibration) is simulated barefoot and with each insole, and per
/// joint x plane x phase P1-P3 the linear mixed model `y ~ 1 +
/// C(Condition, Treatment('barefoot')) [+ Side] + (1 | Subject)` (REML,
/// each patient a subject) gives each insole's difference from barefoot
/// with its 95 % CI and a p-value Bonferroni-corrected over the insoles.
/// The job reports progress; each trial's sweep is stored as it finishes,
/// so a worker that dies mid-study loses at most the trial it was
/// simulating. The trials are those with kinematics when the job runs.
#[utoipa::path(post, path = "/v1/cohort/insole-study", request_body = InsoleStudyIn, tag = "analysis",
    responses((status = 202, description = "The queued `insole_study` job", body = super::jobs::JobOut, headers(("Location" = String, description = "The job: `/v1/jobs/{id}`")))),
    security(("bearer" = [])))]
pub async fn create_insole_study(state: St, Auth(caller): Auth, JsonIn(body): JsonIn<InsoleStudyIn>) -> Result<axum::response::Response, ApiError> {
    let (insoles, grid) = super::predictions::requested_insoles(&body.grid, &body.insoles)?;
    let controller = super::predictions::requested_controller(body.controller.as_deref())?;
    if let Some(ids) = &body.patient_ids {
        if ids.is_empty() || ids.len() > MAX_STUDY_PATIENTS {
            return Err(ApiError::field("cohort.invalid", "patient_ids", "Expected 1 to 1000 patient ids."));
        }
        for (i, id) in ids.iter().enumerate() {
            if state.db.get_patient(&caller.clinic_id, id).await?.is_none() {
                return Err(ApiError::field("cohort.invalid", &format!("patient_ids[{i}]"), "No patient of this clinic has this id."));
            }
        }
    }
    let only: Option<BTreeSet<&String>> = body.patient_ids.as_ref().map(|v| v.iter().collect());
    let usable = state.db.cohort_results(&caller.clinic_id, ResultKind::Kinematics).await?.into_iter().any(|r| {
        only.as_ref().is_none_or(|p| p.contains(&r.patient_id))
            && crate::jobs::is_study_trial(&r.condition, &r.content)
    });
    if !usable {
        return Err(ApiError::new(
            axum::http::StatusCode::CONFLICT,
            "cohort.no_data",
            "None of the selected patients has a barefoot walking trial with estimated kinematics that can be simulated yet.",
        ));
    }
    let params = serde_json::json!({"patient_ids": body.patient_ids, "insoles": insoles, "controller": controller, "grid": grid});
    super::jobs::accept_job(&state, &caller, None, JobKind::InsoleStudy, &params, "cohort.insole_study", None, None).await
}

/// Study download format.
#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub struct StudyQuery {
    /// `json` (default) or `csv` (one row per insole x joint x plane x
    /// phase: bending, torsion, joint, plane, phase, estimate, ci_low,
    /// ci_high, se, df, p, p_corrected).
    pub format: Option<String>,
}

/// The result of an insole study job: `study` (formula, subjects, trials,
/// insoles, `rows`: per insole x joint x plane x phase P1-P3 `estimate`,
/// `ci_low`, `ci_high` (deg, insole - barefoot), `se`, `df`, `p`,
/// `p_corrected`; `mechanism`: per insole x phase the barefoot deflection
/// and the bushing moment, mean and SD), the trials used (and which were
/// resumed from an earlier attempt), run time and method; or the rows as
/// CSV.
#[utoipa::path(get, path = "/v1/cohort/insole-study/{id}", params(("id" = String, Path), StudyQuery), tag = "analysis",
    responses((status = 200, description = "The study (JSON) or its table (`format=csv`)", body = Object)),
    security(("bearer" = [])))]
pub async fn get_insole_study(
    state: St,
    Auth(caller): Auth,
    PathIn(id): PathIn<String>,
    QueryIn(q): QueryIn<StudyQuery>,
) -> Result<axum::response::Response, ApiError> {
    use axum::http::{header, HeaderValue, StatusCode};
    use axum::response::IntoResponse;
    let format = q.format.unwrap_or_else(|| "json".into());
    if !["json", "csv"].contains(&format.as_str()) {
        return Err(ApiError::field("query.invalid", "format", "Expected `json` or `csv`."));
    }
    let job = state.db.get_job(&caller.clinic_id, &id).await?.filter(|j| j.is(JobKind::InsoleStudy)).ok_or_else(|| ApiError::not_found("insole study"))?;
    match job.state.as_str() {
        "succeeded" => {}
        "failed" | "cancelled" => return Err(ApiError::new(StatusCode::CONFLICT, "result.failed", "The insole study job did not succeed; see its error.")),
        _ => return Err(ApiError::new(StatusCode::CONFLICT, "result.pending", "Not computed yet: poll the study's job.")),
    }
    let text = state.db.job_result(&caller.clinic_id, &job.id, ResultKind::InsoleStudy).await?.ok_or_else(|| ApiError::internal(&"succeeded insole_study job without a result"))?;
    state.db.audit(&caller, "cohort.insole_study.read", None, Some(&job.id)).await?;
    let mut v: Value = serde_json::from_str(&text).map_err(|e| ApiError::internal(&e))?;
    if format == "csv" {
        let study: crate::insoles::study::InsoleStudy = serde_json::from_value(v["study"].take()).map_err(|e| ApiError::internal(&e))?;
        let mut resp = crate::insoles::study::study_csv(&study).into_response();
        resp.headers_mut().insert(header::CONTENT_TYPE, HeaderValue::from_static("text/csv; charset=utf-8"));
        resp.headers_mut().insert(header::CONTENT_DISPOSITION, HeaderValue::from_static("attachment; filename=\"study.csv\""));
        return Ok(resp);
    }
    if let Value::Object(m) = &mut v {
        m.insert("job_id".into(), serde_json::json!(job.id));
    }
    Ok(Json(v).into_response())
}
