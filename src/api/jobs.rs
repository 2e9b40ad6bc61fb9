//! Jobs: one job, its cancellation; how a queued job is answered (202
//! with `Location`), which the resources that queue jobs share.

use super::extract::PathIn;
use super::{ApiError, Auth, St};
use crate::store::JobKind;
use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use crate::store::JobRow;
use axum::routing::{get, post};
use axum::Router;

/// This resource's routes.
pub fn router() -> Router<super::AppState> {
    Router::new()
        .route("/v1/jobs/{id}", get(get_job))
        .route("/v1/jobs/{id}/cancel", post(cancel_job))
}

/// A job's error.
#[derive(Debug, Serialize, Deserialize, utoipa::ToSchema)]
pub struct JobErrorOut {
    /// Stable machine code (`pressure.parse`, `estimate.diverged`, ...).
    pub code: String,
    /// For the clinic's user.
    pub message: String,
    /// For the clinic's developers.
    pub detail: String,
}

/// A job.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct JobOut {
    /// Job id.
    pub id: String,
    /// Its trial (null for patient-scoped jobs: `recommend`).
    pub trial_id: Option<String>,
    /// `ingest`, `estimate`, `predict`, `recommend`.
    pub kind: String,
    /// queued / running / succeeded / failed / cancelled.
    pub state: String,
    /// 0..1.
    pub progress: f64,
    /// Jobs queued ahead of this one (queued jobs only).
    pub queue_position: Option<i64>,
    /// Attempts so far.
    pub attempts: i64,
    /// Attempts allowed.
    pub max_attempts: i64,
    /// The last error.
    pub error: Option<JobErrorOut>,
    /// Created, Unix ms.
    pub created_ms: i64,
    /// First started, Unix ms.
    pub started_ms: Option<i64>,
    /// Finished, Unix ms.
    pub finished_ms: Option<i64>,
}

/// Build a job's API view.
pub async fn job_out(state: &St, job: JobRow) -> Result<JobOut, ApiError> {
    let queue_position = if job.state == "queued" { Some(state.db.queue_position(&job).await?) } else { None };
    Ok(JobOut {
        error: job.error.as_deref().and_then(|e| serde_json::from_str(e).ok()),
        id: job.id,
        trial_id: job.trial_id,
        kind: job.kind,
        state: job.state,
        progress: job.progress,
        queue_position,
        attempts: job.attempts,
        max_attempts: job.max_attempts,
        created_ms: job.created_ms,
        started_ms: job.started_ms,
        finished_ms: job.finished_ms,
    })
}

/// Queue a job requested over HTTP and answer 202 with it and a `Location`
/// header: enqueue, audit `action` (object: `object_id`, else the job),
/// wake the in-process workers.
#[allow(clippy::too_many_arguments)]
pub async fn accept_job(
    state: &St,
    caller: &crate::store::Caller,
    trial_id: Option<&str>,
    kind: JobKind,
    params: &Value,
    action: &str,
    patient_id: Option<&str>,
    object_id: Option<&str>,
) -> Result<Response, ApiError> {
    let job_id = state.db.enqueue(&caller.clinic_id, trial_id, kind, params, state.cfg.jobs.max_attempts).await?;
    state.db.audit(caller, action, patient_id, Some(object_id.unwrap_or(&job_id))).await?;
    state.wakeup.notify();
    let job = state.db.get_job(&caller.clinic_id, &job_id).await?.ok_or_else(|| ApiError::not_found("job"))?;
    let mut resp = (StatusCode::ACCEPTED, Json(job_out(state, job).await?)).into_response();
    if let Ok(v) = HeaderValue::from_str(&format!("/v1/jobs/{job_id}")) {
        resp.headers_mut().insert(header::LOCATION, v);
    }
    Ok(resp)
}

/// One job.
#[utoipa::path(get, path = "/v1/jobs/{id}", params(("id" = String, Path)), tag = "jobs",
    responses((status = 200, description = "The job", body = JobOut)), security(("bearer" = [])))]
pub async fn get_job(state: St, Auth(caller): Auth, PathIn(id): PathIn<String>) -> Result<Json<JobOut>, ApiError> {
    let job = state.db.get_job(&caller.clinic_id, &id).await?.ok_or_else(|| ApiError::not_found("job"))?;
    Ok(Json(job_out(&state, job).await?))
}

/// Cancel a job: queued jobs at once, running ones at their next heartbeat.
#[utoipa::path(post, path = "/v1/jobs/{id}/cancel", params(("id" = String, Path)), tag = "jobs",
    responses((status = 200, description = "The job, cancelled or marked for cancelling (a finished job is returned unchanged)", body = JobOut)), security(("bearer" = [])))]
pub async fn cancel_job(state: St, Auth(caller): Auth, PathIn(id): PathIn<String>) -> Result<Json<JobOut>, ApiError> {
    let job = state.db.request_cancel(&caller.clinic_id, &id).await?.ok_or_else(|| ApiError::not_found("job"))?;
    state.db.audit(&caller, "job.cancel", None, Some(&id)).await?;
    Ok(Json(job_out(&state, job).await?))
}
