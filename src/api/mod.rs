//! The HTTP API v1 (JSON; `Authorization: Bearer <key>`), the operational
//! endpoints (`/healthz`, `/readyz`, `/metrics`), the OpenAPI document
//! (`/openapi.json`, `/docs`) and the clinician pages (`static/`).
//!
//! A clinic sees only its own rows: every lookup is scoped by the caller's
//! clinic, and anything else is a 404 (not 403, which would confirm it exists).
//!
//! One file per resource, each with its `router()`: `patients`, `trials`
//! (a trial and its results), `upload` (new trials), `predictions`,
//! `recommendation`, `calibration`, `patient_model`, `cohort`, `jobs`,
//! `keys`, `audit`, `fhir`, `report`, `health` (operations). Shared:
//! `extract` (extractors whose rejections name the field), `problem` (the
//! error type and problem body), `openapi` and `contract` (the document),
//! `ratelimit`.

mod audit;
mod calibration;
mod cohort;
mod contract;
mod extract;
mod fhir;
mod health;
mod jobs;
mod keys;
mod openapi;
mod patient_model;
mod patients;
mod predictions;
mod problem;
mod ratelimit;
mod recommendation;
mod report;
mod trials;
mod upload;

pub use openapi::{document as openapi_document, document_pretty as openapi_document_pretty, ApiDoc};
pub use problem::{ApiError, Problem};

use crate::config::Config;
use crate::jobs::Wakeup;
use crate::store::{Caller, Db, Role};
use axum::extract::{DefaultBodyLimit, FromRequestParts, MatchedPath, Request, State};
use axum::http::{header, request::Parts, HeaderName, HeaderValue, StatusCode};
use axum::middleware::{self, Next};
use axum::response::Response;
use axum::Router;
use std::sync::Arc;
use std::time::Instant;
use tracing::Instrument;

/// Shared by every handler.
#[derive(Clone)]
pub struct AppState {
    /// The database.
    pub db: Db,
    /// Settings.
    pub cfg: Arc<Config>,
    /// Wakes in-process workers when a job is queued.
    pub wakeup: Wakeup,
    limiter: Arc<ratelimit::RateLimiter>,
    /// Upload slots (`UploadSettings::max_concurrent`, at least 1): an
    /// upload holds one while it is read, checked and stored.
    uploads: Arc<tokio::sync::Semaphore>,
    /// How many slots `uploads` has.
    upload_slots: usize,
}

impl AppState {
    /// Uploads being read, checked or stored now.
    pub fn uploads_in_progress(&self) -> usize {
        self.upload_slots - self.uploads.available_permits()
    }

    /// State for a router.
    pub fn new(db: Db, cfg: Config, wakeup: Wakeup) -> Self {
        let limiter = Arc::new(ratelimit::RateLimiter::new(cfg.quotas.rate_limit_per_minute, cfg.quotas.rate_limit_window));
        let upload_slots = cfg.uploads.max_concurrent.max(1);
        let uploads = Arc::new(tokio::sync::Semaphore::new(upload_slots));
        AppState { db, cfg: Arc::new(cfg), wakeup, limiter, uploads, upload_slots }
    }
}

/// The caller, from the bearer key (401 without a valid one).
pub struct Auth(pub Caller);

impl FromRequestParts<AppState> for Auth {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &AppState) -> Result<Self, Self::Rejection> {
        let unauthorized =
            || ApiError::new(StatusCode::UNAUTHORIZED, "auth.required", "Send a valid API key as `Authorization: Bearer <key>`.");
        let value = parts.headers.get(header::AUTHORIZATION).ok_or_else(unauthorized)?;
        let key = value.to_str().ok().and_then(|v| v.strip_prefix("Bearer ")).map(str::trim).ok_or_else(unauthorized)?;
        if key.is_empty() || key.len() > 200 {
            return Err(unauthorized());
        }
        let caller = state.db.caller_for_key(key).await?.ok_or_else(unauthorized)?;
        if let Err(wait_s) = state.limiter.admit(&caller.clinic_id) {
            let detail = format!("Too many requests for this clinic (rate limit per clinic); retry after {wait_s} s (Retry-After).");
            return Err(ApiError::new(StatusCode::TOO_MANY_REQUESTS, "rate_limited", detail).retry_after(wait_s));
        }
        Ok(Auth(caller))
    }
}

/// Admin keys only (403 for uploader keys: the caller's own clinic, so no leak).
pub fn require_admin(caller: &Caller) -> Result<(), ApiError> {
    if caller.role == Role::Admin {
        Ok(())
    } else {
        Err(ApiError::new(StatusCode::FORBIDDEN, "auth.admin_required", "This needs an admin key."))
    }
}

/// The whole application router.
pub fn router(state: AppState) -> Router {
    let upload_limit = state.cfg.uploads.max_bytes;
    let json_limit = state.cfg.http.max_json_bytes;
    let static_dir = std::env::var("PODOKIN_STATIC_DIR").unwrap_or_else(|_| "static".into());
    let upload = upload::router().layer(DefaultBodyLimit::max(upload_limit));
    let api = Router::new()
        .merge(patients::router())
        .merge(trials::router())
        .merge(predictions::router())
        .merge(recommendation::router())
        .merge(jobs::router())
        .merge(keys::router())
        .merge(audit::router())
        .merge(cohort::router())
        .merge(health::router())
        .merge(calibration::router())
        .merge(patient_model::router())
        .merge(fhir::router())
        .merge(report::router())
        .layer(DefaultBodyLimit::max(json_limit));
    let mut app = Router::new()
        .merge(upload)
        .merge(api)
        .merge(utoipa_swagger_ui::SwaggerUi::new("/docs").external_url_unchecked("/openapi.json", openapi::document()))
        .method_not_allowed_fallback(method_not_allowed)
        .fallback_service(tower_http::services::ServeDir::new(static_dir).not_found_service(axum::routing::any(not_found)))
        .with_state(state.clone())
        .layer(middleware::from_fn(observe));
    if !state.cfg.http.cors_origins.is_empty() {
        let origins: Vec<HeaderValue> = state.cfg.http.cors_origins.iter().filter_map(|o| o.parse().ok()).collect();
        app = app.layer(
            tower_http::cors::CorsLayer::new()
                .allow_origin(origins)
                .allow_headers([header::AUTHORIZATION, header::CONTENT_TYPE, HeaderName::from_static("idempotency-key")])
                .allow_methods([axum::http::Method::GET, axum::http::Method::POST, axum::http::Method::DELETE]),
        );
    }
    app
}

async fn method_not_allowed() -> ApiError {
    ApiError::new(StatusCode::METHOD_NOT_ALLOWED, "method_not_allowed", "This method is not allowed on this resource.")
}

async fn not_found() -> ApiError {
    ApiError::new(StatusCode::NOT_FOUND, "not_found", "No such resource.")
}

/// Request id, tracing span, metrics and security headers for every request.
async fn observe(req: Request, next: Next) -> Response {
    let request_id = req
        .headers()
        .get("x-request-id")
        .and_then(|v| v.to_str().ok())
        .filter(|v| v.len() <= 64 && v.chars().all(|c| c.is_ascii_alphanumeric() || c == '-'))
        .map(str::to_string)
        .unwrap_or_else(crate::store::new_id);
    let route = req.extensions().get::<MatchedPath>().map(|p| p.as_str().to_string()).unwrap_or_else(|| "unmatched".into());
    let method = req.method().to_string();
    let span = tracing::info_span!("request", request_id = %request_id, method = %method, route = %route);
    let start = Instant::now();
    let mut resp = next.run(req).instrument(span.clone()).await;
    let elapsed = start.elapsed();
    let status = resp.status().as_u16();
    crate::telemetry::observe_request(&method, &route, status, elapsed);
    span.in_scope(|| tracing::info!(status, ms = elapsed.as_secs_f64() * 1e3, "request"));
    let h = resp.headers_mut();
    if let Ok(v) = HeaderValue::from_str(&request_id) {
        h.insert("x-request-id", v);
    }
    h.insert("x-content-type-options", HeaderValue::from_static("nosniff"));
    h.insert("x-frame-options", HeaderValue::from_static("DENY"));
    h.insert("referrer-policy", HeaderValue::from_static("no-referrer"));
    h.insert(
        "content-security-policy",
        HeaderValue::from_static("default-src 'self'; img-src 'self' data:; style-src 'self' 'unsafe-inline'; frame-ancestors 'none'"),
    );
    if route.starts_with("/v1/") {
        h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    }
    resp
}

/// Serve until `shutdown` resolves.
pub async fn serve(
    listener: tokio::net::TcpListener,
    state: AppState,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    axum::serve(listener, router(state)).with_graceful_shutdown(shutdown).await
}

/// Route-level state extractor alias.
pub type St = State<AppState>;

