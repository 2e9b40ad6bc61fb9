//! The one API error type: an RFC 9457 problem body
//! (`application/problem+json`) naming the part, field, line or frame at
//! fault. Server errors are logged with their cause and shown to clients
//! only as a code and a generic message.

use crate::formats::{Location, ParseError};
use crate::store::StoreError;
use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use serde::Serialize;

/// A problem body.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct Problem {
    /// `urn:podokin:problem:<code>`.
    #[serde(rename = "type")]
    pub type_uri: String,
    /// Short summary.
    pub title: String,
    /// HTTP status.
    pub status: u16,
    /// What is wrong, for a person.
    pub detail: String,
    /// Stable machine code (`pressure.parse`, `metadata.invalid`, ...).
    pub code: String,
    /// Upload part at fault: `pressure`, `markers`, `grf`, `metadata`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub part: Option<String>,
    /// Field at fault (JSON path).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
    /// 1-based line at fault.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub line: Option<usize>,
    /// C3D parameter or block at fault.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub location: Option<String>,
    /// Frame at fault.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frame: Option<usize>,
}

/// An API error: a status, its problem and, for 429 and 503, the seconds
/// a client should wait (`Retry-After`; 2 s when not given).
#[derive(Debug)]
pub struct ApiError(pub StatusCode, pub Problem, pub Option<u64>);

impl ApiError {
    /// A problem with code and detail.
    pub fn new(status: StatusCode, code: &str, detail: impl Into<String>) -> Self {
        ApiError(
            status,
            Problem {
                type_uri: format!("urn:podokin:problem:{code}"),
                title: status.canonical_reason().unwrap_or("Error").to_string(),
                status: status.as_u16(),
                detail: detail.into(),
                code: code.to_string(),
                part: None,
                field: None,
                line: None,
                location: None,
                frame: None,
            },
            None,
        )
    }

    /// The same error with a `Retry-After` of `seconds`.
    pub fn retry_after(mut self, seconds: u64) -> Self {
        self.2 = Some(seconds);
        self
    }

    /// 404 for anything the caller may not see (other clinics' rows too).
    pub fn not_found(what: &str) -> Self {
        Self::new(StatusCode::NOT_FOUND, "not_found", format!("No such {what}."))
    }

    /// 422 about a field.
    pub fn field(code: &str, field: &str, detail: impl Into<String>) -> Self {
        let mut e = Self::new(StatusCode::UNPROCESSABLE_ENTITY, code, detail);
        e.1.field = Some(field.to_string());
        e
    }

    /// 422 about an upload part.
    pub fn part(code: &str, part: &str, detail: impl Into<String>) -> Self {
        let mut e = Self::new(StatusCode::UNPROCESSABLE_ENTITY, code, detail);
        e.1.part = Some(part.to_string());
        e
    }

    /// 422 for a file that does not parse, naming part and location.
    pub fn parse(part: &str, err: &ParseError) -> Self {
        let mut e = Self::part(&format!("{part}.parse"), part, format!("The {part} file could not be read: {err}."));
        match &err.location {
            Location::Line(n) => e.1.line = Some(*n),
            Location::File => {}
            other => e.1.location = Some(other.to_string()),
        }
        e
    }

    /// 500, logged with its cause; the client sees only the code.
    pub fn internal(cause: &dyn std::fmt::Display) -> Self {
        tracing::error!(cause = %cause, "internal error");
        Self::new(StatusCode::INTERNAL_SERVER_ERROR, "internal", "An internal error occurred; it has been logged.")
    }
}

impl From<StoreError> for ApiError {
    fn from(e: StoreError) -> Self {
        match e {
            StoreError::Unavailable(cause) => {
                tracing::warn!(cause = %cause, "database unavailable");
                let mut err = ApiError::new(
                    StatusCode::SERVICE_UNAVAILABLE,
                    "store.unavailable",
                    "The database is unavailable; retry shortly. Nothing was stored.",
                );
                err.1.title = "Service Unavailable".into();
                err
            }
            StoreError::Full(cause) => {
                tracing::error!(cause = %cause, "storage full");
                ApiError::new(StatusCode::INSUFFICIENT_STORAGE, "store.full", "The server's storage is full; nothing was stored. Retry later.")
            }
            StoreError::Conflict(_) => ApiError::new(StatusCode::CONFLICT, "conflict", "That conflicts with an existing record."),
            StoreError::Quota(q) => quota_problem(&q),
            other => ApiError::internal(&other),
        }
    }
}

/// The problem body of an exceeded per-clinic quota (`crate::store::quota`).
///
/// - Storage quota: **403** `quota.storage`. The request is valid and the
///   caller authorised, but this clinic may not store more: repeating it
///   will not succeed until the clinic erases data or the operator raises the
///   quota. Not 413 (the body is not too large for the server: the same
///   upload passes for a clinic with room, and clients answer 413 by
///   shrinking or splitting the body), not 507 (a server-side failure: the
///   server's own disk full is `store.full`, and 5xx would count as our
///   outage).
/// - Uploads per day: **429** `quota.uploads_per_day` with `Retry-After`:
///   a limit on how many requests in a time window, which waiting lifts,
///   the case RFC 6585 defines 429 for.
///
/// Both say "Nothing was stored" and give the figures (bytes or uploads),
/// which are the clinic's own totals, no patient data.
fn quota_problem(q: &crate::store::quota::QuotaExceeded) -> ApiError {
    use crate::store::quota::QuotaExceeded;
    match *q {
        QuotaExceeded::Storage { used, incoming, limit } => ApiError::new(
            StatusCode::FORBIDDEN,
            "quota.storage",
            format!(
                "This upload ({incoming} bytes as stored) would exceed the clinic's storage quota: {used} of {limit} bytes of trial files \
                 are used. Nothing was stored. Erase patients no longer needed or ask the operator to raise the quota (--quota-stored-bytes)."
            ),
        ),
        QuotaExceeded::UploadsPerDay { count, limit, retry_after_s } => ApiError::new(
            StatusCode::TOO_MANY_REQUESTS,
            "quota.uploads_per_day",
            format!(
                "The clinic's upload quota of {limit} trials per 24 h is used ({count} in the last 24 h). Nothing was stored. \
                 Retry after {retry_after_s} s (Retry-After) or ask the operator to raise the quota (--quota-uploads-per-day)."
            ),
        )
        .retry_after(retry_after_s),
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let body = serde_json::to_vec(&self.1).unwrap_or_default();
        let mut resp = (self.0, body).into_response();
        resp.headers_mut().insert(header::CONTENT_TYPE, HeaderValue::from_static("application/problem+json"));
        if self.0 == StatusCode::UNAUTHORIZED {
            resp.headers_mut().insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
        }
        if self.0 == StatusCode::SERVICE_UNAVAILABLE || self.0 == StatusCode::TOO_MANY_REQUESTS {
            resp.headers_mut().insert(header::RETRY_AFTER, HeaderValue::from(self.2.unwrap_or(2)));
        }
        resp
    }
}
