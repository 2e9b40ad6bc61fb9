//! Results into the hospital record (issue 19 item 2): `GET
//! /v1/trials/{id}/fhir` and `GET /v1/patients/{id}/fhir` answer
//! `application/fhir+json`, an HL7 FHIR R4 Bundle of type `collection`
//! ([`crate::fhir`] formats it; docs/fhir.md lists the codes). A trial or
//! patient of another clinic is a 404 like every lookup. A trial whose
//! results are still being computed gives the bundle of what exists.

use crate::store::{JobKind, ResultKind};
use super::extract::PathIn;
use super::{ApiError, Auth, St};
use crate::fhir::{KinematicsFacts, PatientFacts, TrialFacts};
use crate::store::{Caller, PatientRow, TrialRow};
use axum::http::{header, HeaderValue};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::Router;
use serde_json::Value;

/// The media type of FHIR's JSON format.
pub const FHIR_JSON: &str = "application/fhir+json";

/// The routes of this resource.
pub fn router() -> Router<super::AppState> {
    Router::new()
        .route("/v1/trials/{id}/fhir", get(get_trial_fhir))
        .route("/v1/patients/{id}/fhir", get(get_patient_fhir))
}

/// The trial's results as an HL7 FHIR R4 Bundle (`collection`): the
/// pseudonymous Patient, the body weight, a DiagnosticReport and the
/// Observations of the pressure analysis, kinematics and insole predictions
/// that exist (docs/fhir.md).
#[utoipa::path(get, path = "/v1/trials/{id}/fhir", params(("id" = String, Path)), tag = "trials",
    responses((status = 200, description = "An HL7 FHIR R4 Bundle of type collection", body = Object, content_type = "application/fhir+json")),
    security(("bearer" = [])))]
pub async fn get_trial_fhir(state: St, Auth(caller): Auth, PathIn(id): PathIn<String>) -> Result<Response, ApiError> {
    let (trial, patient) = trial_and_patient(&state, &caller, &id).await?;
    let facts = trial_facts(&state, &caller, &trial).await?;
    state.db.audit(&caller, "fhir.read", Some(&patient.id), Some(&trial.id)).await?;
    let bundle = crate::fhir::trial_bundle(&patient_facts(&patient), &facts.borrowed(&trial), crate::store::now_ms());
    Ok(fhir_response(&bundle))
}

/// The patient's trials as one HL7 FHIR R4 Bundle (`collection`): a
/// DiagnosticReport per trial with its Observations, and the latest insole
/// recommendation where one succeeded (docs/fhir.md).
#[utoipa::path(get, path = "/v1/patients/{id}/fhir", params(("id" = String, Path)), tag = "patients",
    responses((status = 200, description = "An HL7 FHIR R4 Bundle of type collection", body = Object, content_type = "application/fhir+json")),
    security(("bearer" = [])))]
pub async fn get_patient_fhir(state: St, Auth(caller): Auth, PathIn(id): PathIn<String>) -> Result<Response, ApiError> {
    let patient = state.db.get_patient(&caller.clinic_id, &id).await?.ok_or_else(|| ApiError::not_found("patient"))?;
    let trials = state.db.list_trials(&caller.clinic_id, &id).await?;
    let mut stored = Vec::with_capacity(trials.len());
    for t in &trials {
        stored.push(trial_facts(&state, &caller, t).await?);
    }
    let recommendation = latest_recommendation(&state, &caller, &id).await?;
    state.db.audit(&caller, "fhir.read", Some(&id), None).await?;
    let facts: Vec<TrialFacts<'_>> = stored.iter().zip(&trials).map(|(s, t)| s.borrowed(t)).collect();
    let bundle = crate::fhir::patient_bundle(&patient_facts(&patient), &facts, recommendation.as_ref(), crate::store::now_ms());
    Ok(fhir_response(&bundle))
}

fn patient_facts(p: &PatientRow) -> PatientFacts<'_> {
    PatientFacts { id: &p.id, external_ref: &p.external_ref, body_mass_kg: p.body_mass_kg }
}

/// A trial's stored results, parsed.
struct StoredResults {
    pressure: Option<crate::pressure::PressureAnalysis>,
    kinematics: Option<KinematicsFacts>,
    predictions: Option<crate::insoles::SweepResult>,
}

impl StoredResults {
    fn borrowed<'a>(&self, t: &'a TrialRow) -> TrialFacts<'a> {
        TrialFacts {
            id: &t.id,
            side: &t.side,
            condition: &t.condition,
            uploaded_ms: t.created_ms,
            pressure: self.pressure.clone(),
            kinematics: self.kinematics.clone(),
            predictions: self.predictions.clone(),
        }
    }
}

async fn trial_facts(state: &St, caller: &Caller, t: &TrialRow) -> Result<StoredResults, ApiError> {
    Ok(StoredResults {
        pressure: stored(state, caller, t, ResultKind::PressureAnalysis).await?,
        kinematics: stored(state, caller, t, ResultKind::Kinematics).await?,
        predictions: stored(state, caller, t, ResultKind::InsolePredictions).await?,
    })
}

/// A stored result of the trial parsed as `T`; None when absent. A stored
/// result that does not parse is a server fault (logged, 500).
/// The caller's clinic's trial `id` and its patient; 404 (`trial`) when
/// either is not the caller's.
pub(super) async fn trial_and_patient(state: &St, caller: &Caller, id: &str) -> Result<(TrialRow, PatientRow), ApiError> {
    let trial = state.db.get_trial(&caller.clinic_id, id).await?.ok_or_else(|| ApiError::not_found("trial"))?;
    let patient = state.db.get_patient(&caller.clinic_id, &trial.patient_id).await?.ok_or_else(|| ApiError::not_found("trial"))?;
    Ok((trial, patient))
}

pub(super) async fn stored<T: serde::de::DeserializeOwned>(state: &St, caller: &Caller, t: &TrialRow, kind: ResultKind) -> Result<Option<T>, ApiError> {
    match state.db.trial_result(&caller.clinic_id, &t.id, kind).await? {
        Some(text) => serde_json::from_str(&text).map(Some).map_err(|e| ApiError::internal(&e)),
        None => Ok(None),
    }
}

/// The latest recommend job's result, when that job succeeded.
pub(super) async fn latest_recommendation(state: &St, caller: &Caller, patient_id: &str) -> Result<Option<Value>, ApiError> {
    let jobs = state.db.patient_jobs(&caller.clinic_id, patient_id, JobKind::Recommend).await?;
    let Some(job) = jobs.last().filter(|j| j.state == "succeeded") else { return Ok(None) };
    let Some(text) = state.db.job_result(&caller.clinic_id, &job.id, ResultKind::InsoleRecommendation).await? else { return Ok(None) };
    let mut v: Value = serde_json::from_str(&text).map_err(|e| ApiError::internal(&e))?;
    if let Value::Object(m) = &mut v {
        m.insert("job_id".into(), Value::String(job.id.clone()));
    }
    Ok(Some(v))
}

fn fhir_response(bundle: &Value) -> Response {
    let mut resp = bundle.to_string().into_response();
    resp.headers_mut().insert(header::CONTENT_TYPE, HeaderValue::from_static(FHIR_JSON));
    resp
}
