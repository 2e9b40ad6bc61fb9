//! Operations: liveness, readiness (the database answers), Prometheus metrics.

use super::{ApiError, St};
use axum::http::{header, HeaderValue};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde_json::{json, Value};
use axum::routing::get;
use axum::Router;

/// This resource's routes.
pub fn router() -> Router<super::AppState> {
    Router::new()
        .route("/healthz", get(healthz))
        .route("/readyz", get(readyz))
        .route("/metrics", get(metrics))
}

/// Liveness: the process answers.
#[utoipa::path(get, path = "/healthz", tag = "operations", responses((status = 200, description = "The process answers: `{\"status\": \"ok\"}`", body = Object)))]
pub async fn healthz() -> Json<Value> {
    Json(json!({"status": "ok"}))
}

/// Readiness: the database answers.
#[utoipa::path(get, path = "/readyz", tag = "operations", responses((status = 200, description = "The database answers: `{\"status\": \"ready\"}`", body = Object)))]
pub async fn readyz(state: St) -> Result<Json<Value>, ApiError> {
    state.db.ping().await?;
    Ok(Json(json!({"status": "ready"})))
}

/// Prometheus metrics.
#[utoipa::path(get, path = "/metrics", tag = "operations", responses((status = 200, description = "Prometheus text exposition format", body = String, content_type = "text/plain")))]
pub async fn metrics(state: St) -> Response {
    let (queued, running) = state.db.queue_depth().await.unwrap_or((-1, -1));
    let mut text = crate::telemetry::render(queued, running);
    text.push_str("# HELP podokin_uploads_in_progress Uploads being read, checked or stored (at most --max-concurrent-uploads).\n# TYPE podokin_uploads_in_progress gauge\n");
    text.push_str(&format!("podokin_uploads_in_progress {}\n", state.uploads_in_progress()));
    let mut resp = text.into_response();
    resp.headers_mut().insert(header::CONTENT_TYPE, HeaderValue::from_static("text/plain; version=0.0.4"));
    resp
}
