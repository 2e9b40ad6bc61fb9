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

/// An API error: a status and its problem.
#[derive(Debug)]
pub struct ApiError(pub StatusCode, pub Problem);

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
        )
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
            other => ApiError::internal(&other),
        }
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
            resp.headers_mut().insert(header::RETRY_AFTER, HeaderValue::from_static("2"));
        }
        resp
    }
}
