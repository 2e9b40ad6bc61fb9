//! Extractors with problem-body rejections that name the field: JSON
//! bodies, query strings, path parameters; and pagination.

use super::ApiError;
use axum::extract::{Path, Query};
use axum::http::{header, StatusCode};
use serde::Deserialize;

/// JSON body with a problem-body rejection naming the field.
pub struct JsonIn<T>(pub T);

impl<T: serde::de::DeserializeOwned, S: Send + Sync> axum::extract::FromRequest<S> for JsonIn<T> {
    type Rejection = ApiError;

    async fn from_request(req: axum::extract::Request, state: &S) -> Result<Self, Self::Rejection> {
        let ct_ok = req
            .headers()
            .get(header::CONTENT_TYPE)
            .and_then(|v| v.to_str().ok())
            .is_some_and(|v| v.starts_with("application/json"));
        if !ct_ok {
            return Err(ApiError::new(StatusCode::UNSUPPORTED_MEDIA_TYPE, "body.content_type", "Send JSON with `Content-Type: application/json`."));
        }
        let bytes = axum::body::Bytes::from_request(req, state).await.map_err(|e| {
            if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
                ApiError::new(StatusCode::PAYLOAD_TOO_LARGE, "body.too_large", "The request body is too large.")
            } else {
                ApiError::new(StatusCode::BAD_REQUEST, "body.unreadable", "The request body could not be read.")
            }
        })?;
        let de = &mut serde_json::Deserializer::from_slice(&bytes);
        serde_path_to_error::deserialize(de).map(JsonIn).map_err(|e| {
            let path = e.path().to_string();
            let inner = e.into_inner();
            let field = if path == "." || path.is_empty() {
                // Missing or unknown fields are named in serde's message.
                let msg = inner.to_string();
                msg.split('`').nth(1).map(str::to_string).unwrap_or_else(|| "body".into())
            } else {
                path
            };
            // Say what was expected, never echo the value sent (it may be a patient field).
            let msg = inner.to_string();
            let msg = msg.split(" at line").next().unwrap_or("");
            let expected = msg.split_once(", expected ").map(|(_, e)| format!("expected {e}"));
            let detail = match expected {
                Some(e) => format!("Invalid JSON body at `{field}`: {e}."),
                None if msg.contains("missing field") || msg.contains("unknown field") => format!("Invalid JSON body: {msg}."),
                None => format!("Invalid JSON body at `{field}`."),
            };
            ApiError::field("body.invalid", &field, detail)
        })
    }
}

/// Pagination.
#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub struct Page {
    /// At most this many (default 100, max 1000).
    pub limit: Option<i64>,
    /// Skip this many.
    pub offset: Option<i64>,
}

/// Query string with a problem-body rejection.
pub struct QueryIn<T>(pub T);

impl<T: serde::de::DeserializeOwned + Send, S: Send + Sync> axum::extract::FromRequestParts<S> for QueryIn<T> {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut axum::http::request::Parts, state: &S) -> Result<Self, Self::Rejection> {
        <Query<T> as axum::extract::FromRequestParts<S>>::from_request_parts(parts, state)
            .await
            .map(|Query(v)| QueryIn(v))
            .map_err(|e| ApiError::field("query.invalid", "query", format!("Invalid query string: {}.", e.body_text().trim_start_matches("Failed to deserialize query string: "))))
    }
}

/// Path parameters with a problem-body rejection.
pub struct PathIn<T>(pub T);

impl<T: serde::de::DeserializeOwned + Send, S: Send + Sync> axum::extract::FromRequestParts<S> for PathIn<T> {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut axum::http::request::Parts, state: &S) -> Result<Self, Self::Rejection> {
        <Path<T> as axum::extract::FromRequestParts<S>>::from_request_parts(parts, state)
            .await
            .map(|Path(v)| PathIn(v))
            .map_err(|_| ApiError::new(StatusCode::NOT_FOUND, "not_found", "No such resource."))
    }
}
