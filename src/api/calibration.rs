//! Patient calibration over HTTP (issue 16): a trial uploaded with
//! metadata `"kind": "static"` queues a `calibrate` job after its ingest;
//! the patient's latest successful calibration applies to every later
//! estimate of that patient (`calibration_trial_id` in the kinematics
//! result). `GET /v1/patients/{id}/calibration` shows it; `POST
//! /v1/trials/{id}/estimate` estimates a walking trial again with the
//! patient's current calibration (or calibrates again from a static trial).

use crate::store::JobKind;
use super::extract::PathIn;
use super::jobs::accept_job;
use super::{ApiError, Auth, St};
use axum::http::StatusCode;
use axum::response::Response;
use axum::routing::{get, post};
use axum::{Json, Router};
use serde::Serialize;
use serde_json::{json, Value};

/// The patient's calibration.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct CalibrationOut {
    /// The static trial it was fitted to.
    pub trial_id: String,
    /// The calibration: the sole in body frames (`contact`), its ground
    /// height, and `summary` (pose, fit residuals, warnings).
    #[schema(value_type = Object)]
    pub calibration: Value,
}

/// The routes of this resource.
pub fn router() -> Router<super::AppState> {
    Router::new()
        .route("/v1/patients/{id}/calibration", get(get_calibration))
        .route("/v1/trials/{id}/estimate", post(re_estimate))
}

/// The patient's latest successful calibration. 404 `calibration.none`
/// (its detail says whether one is being computed) when there is none.
#[utoipa::path(get, path = "/v1/patients/{id}/calibration", params(("id" = String, Path)), tag = "patients",
    responses((status = 200, description = "The patient's latest calibration.", body = CalibrationOut)),
    security(("bearer" = [])))]
pub async fn get_calibration(state: St, Auth(caller): Auth, PathIn(id): PathIn<String>) -> Result<Json<CalibrationOut>, ApiError> {
    state.db.get_patient(&caller.clinic_id, &id).await?.ok_or_else(|| ApiError::not_found("patient"))?;
    let Some((trial_id, text)) = state.db.latest_calibration(&caller.clinic_id, &id).await? else {
        let mut pending = false;
        for t in state.db.list_trials(&caller.clinic_id, &id).await? {
            let jobs = state.db.trial_jobs(&caller.clinic_id, &t.id).await?;
            pending |= jobs.iter().any(|j| j.is(JobKind::Calibrate) && (j.state == "queued" || j.state == "running"));
        }
        let mut e = ApiError::new(
            StatusCode::NOT_FOUND,
            "calibration.none",
            if pending {
                "The patient's calibration is being computed: poll the static trial's job."
            } else {
                "The patient has no calibration: upload a static trial (metadata \"kind\": \"static\", every marker of the full set)."
            },
        );
        e.1.field = Some("calibration".into());
        return Err(e);
    };
    state.db.audit(&caller, "result.read", Some(&id), Some(&trial_id)).await?;
    Ok(Json(CalibrationOut { trial_id, calibration: serde_json::from_str(&text).map_err(|e| ApiError::internal(&e))? }))
}

/// Estimate a walking trial again with the patient's current calibration
/// (a `estimate` job), or calibrate again from a static trial (a
/// `calibrate` job). 202 with the job and its `Location`.
#[utoipa::path(post, path = "/v1/trials/{id}/estimate", params(("id" = String, Path)), tag = "trials",
    responses((status = 202, description = "The job was queued.", body = super::jobs::JobOut)),
    security(("bearer" = [])))]
pub async fn re_estimate(state: St, Auth(caller): Auth, PathIn(id): PathIn<String>) -> Result<Response, ApiError> {
    let trial = state.db.get_trial(&caller.clinic_id, &id).await?.ok_or_else(|| ApiError::not_found("trial"))?;
    let meta: crate::upload_metadata::TrialMetadata = serde_json::from_str(&trial.metadata).map_err(|e| ApiError::internal(&e))?;
    let has_markers = state.db.trial_files(&caller.clinic_id, &id).await?.iter().any(|f| f.part == "markers");
    if !has_markers || meta.marker_set.estimator_set().is_none() {
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            "estimate.no_markers",
            "The trial has no markers to estimate from, or its marker set is `none`.",
        ));
    }
    let kind = match meta.kind {
        crate::upload_metadata::TrialKind::Static => JobKind::Calibrate,
        crate::upload_metadata::TrialKind::Walking => JobKind::Estimate,
    };
    accept_job(&state, &caller, Some(&id), kind, &json!({}), &format!("{kind}.request"), Some(&trial.patient_id), None).await
}
