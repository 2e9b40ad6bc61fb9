//! Patients: create, list, show (with their trials), erase.

use super::extract::{JsonIn, PathIn, QueryIn};
use super::{require_admin, ApiError, Auth, St};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::{Deserialize, Serialize};
use super::extract::Page;
use super::trials::TrialOut;
use crate::store::{NewPatient, PatientRow};
use axum::routing::{get, post};
use axum::Router;

/// This resource's routes.
pub fn router() -> Router<super::AppState> {
    Router::new()
        .route("/v1/patients", post(create_patient).get(list_patients))
        .route("/v1/patients/{id}", get(get_patient).delete(delete_patient))
}

/// `POST /v1/patients` body (docs/conventions.md "Patients"). No names, no dates of birth.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PatientIn {
    /// The clinic's pseudonym for the patient (1-100 characters).
    pub external_ref: String,
    /// Body mass, kg (> 0).
    #[schema(exclusive_minimum = 0.0, exclusive_maximum = 500.0)]
    pub body_mass_kg: f64,
    /// Height, m.
    #[schema(exclusive_minimum = 0.3, exclusive_maximum = 2.8)]
    pub height_m: Option<f64>,
    /// "female" | "male" | "other".
    pub sex: Option<String>,
    /// Birth year (a year, not a date).
    #[schema(minimum = 1900, maximum = 2100)]
    pub birth_year: Option<i64>,
}

/// A patient.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct PatientOut {
    /// Patient id.
    pub id: String,
    /// The clinic's pseudonym.
    pub external_ref: String,
    /// Body mass, kg.
    pub body_mass_kg: f64,
    /// Height, m.
    pub height_m: Option<f64>,
    /// Sex.
    pub sex: Option<String>,
    /// Birth year.
    pub birth_year: Option<i64>,
    /// Created, Unix ms.
    pub created_ms: i64,
}

impl From<PatientRow> for PatientOut {
    fn from(p: PatientRow) -> Self {
        PatientOut {
            id: p.id,
            external_ref: p.external_ref,
            body_mass_kg: p.body_mass_kg,
            height_m: p.height_m,
            sex: p.sex,
            birth_year: p.birth_year,
            created_ms: p.created_ms,
        }
    }
}

fn validate_patient(p: &PatientIn) -> Result<NewPatient, ApiError> {
    let r = p.external_ref.trim();
    if r.is_empty() || r.len() > 100 {
        return Err(ApiError::field("patient.invalid", "external_ref", "Expected a pseudonym of 1 to 100 characters."));
    }
    if !(p.body_mass_kg.is_finite() && p.body_mass_kg > 0.0 && p.body_mass_kg < 500.0) {
        return Err(ApiError::field("patient.invalid", "body_mass_kg", "Expected a body mass in kg, > 0 and < 500."));
    }
    if let Some(h) = p.height_m {
        if !(h.is_finite() && h > 0.3 && h < 2.8) {
            return Err(ApiError::field("patient.invalid", "height_m", "Expected a height in metres (0.3 to 2.8)."));
        }
    }
    if let Some(s) = &p.sex {
        if !["female", "male", "other"].contains(&s.as_str()) {
            return Err(ApiError::field("patient.invalid", "sex", "Expected \"female\", \"male\" or \"other\"."));
        }
    }
    if let Some(y) = p.birth_year {
        if !(1900..=2100).contains(&y) {
            return Err(ApiError::field("patient.invalid", "birth_year", "Expected a year between 1900 and 2100."));
        }
    }
    Ok(NewPatient {
        external_ref: r.to_string(),
        body_mass_kg: p.body_mass_kg,
        height_m: p.height_m,
        sex: p.sex.clone(),
        birth_year: p.birth_year,
    })
}

/// Create a patient.
#[utoipa::path(post, path = "/v1/patients", request_body = PatientIn, tag = "patients",
    responses((status = 201, description = "The patient, created", body = PatientOut)),
    security(("bearer" = [])))]
pub async fn create_patient(state: St, Auth(caller): Auth, JsonIn(body): JsonIn<PatientIn>) -> Result<Response, ApiError> {
    let p = validate_patient(&body)?;
    let row = match state.db.create_patient(&caller.clinic_id, &p).await {
        Err(crate::store::StoreError::Conflict(_)) => {
            return Err(ApiError::field("patient.exists", "external_ref", "A patient with this external_ref already exists."))
        }
        r => r?,
    };
    state.db.audit(&caller, "patient.create", Some(&row.id), None).await?;
    Ok((StatusCode::CREATED, Json(PatientOut::from(row))).into_response())
}

/// List the clinic's patients.
#[utoipa::path(get, path = "/v1/patients", params(Page), tag = "patients",
    responses((status = 200, description = "The clinic's patients, oldest first", body = [PatientOut])), security(("bearer" = [])))]
pub async fn list_patients(state: St, Auth(caller): Auth, QueryIn(page): QueryIn<Page>) -> Result<Json<Vec<PatientOut>>, ApiError> {
    let limit = page.limit.unwrap_or(100).clamp(1, 1000);
    let offset = page.offset.unwrap_or(0).max(0);
    let rows = state.db.list_patients(&caller.clinic_id, limit, offset).await?;
    state.db.audit(&caller, "patient.list", None, None).await?;
    Ok(Json(rows.into_iter().map(PatientOut::from).collect()))
}

/// A patient with its trials.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct PatientDetail {
    /// The patient.
    #[serde(flatten)]
    pub patient: PatientOut,
    /// Its trials.
    pub trials: Vec<TrialOut>,
}

/// One patient.
#[utoipa::path(get, path = "/v1/patients/{id}", params(("id" = String, Path)), tag = "patients",
    responses((status = 200, description = "The patient and its trials", body = PatientDetail)), security(("bearer" = [])))]
pub async fn get_patient(state: St, Auth(caller): Auth, PathIn(id): PathIn<String>) -> Result<Json<PatientDetail>, ApiError> {
    let p = state.db.get_patient(&caller.clinic_id, &id).await?.ok_or_else(|| ApiError::not_found("patient"))?;
    let trials = state.db.list_trials(&caller.clinic_id, &id).await?;
    state.db.audit(&caller, "patient.read", Some(&id), None).await?;
    Ok(Json(PatientDetail { patient: p.into(), trials: trials.into_iter().map(TrialOut::from).collect() }))
}

/// Erase a patient, its trials, files, jobs and results (admin keys).
#[utoipa::path(delete, path = "/v1/patients/{id}", params(("id" = String, Path)), tag = "patients",
    responses((status = 204, description = "Erased")), security(("bearer" = [])))]
pub async fn delete_patient(state: St, Auth(caller): Auth, PathIn(id): PathIn<String>) -> Result<StatusCode, ApiError> {
    require_admin(&caller)?;
    if !state.db.delete_patient(&caller.clinic_id, &id).await? {
        return Err(ApiError::not_found("patient"));
    }
    state.db.audit(&caller, "patient.erase", Some(&id), None).await?;
    Ok(StatusCode::NO_CONTENT)
}
