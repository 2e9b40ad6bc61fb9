//! API keys: create (the secret shown once), list, revoke (admin keys).

use super::extract::{JsonIn, PathIn};
use super::{require_admin, ApiError, Auth, St};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::{Deserialize, Serialize};
use crate::store::{KeyRow, Role};
use axum::routing::post;
use axum::Router;

/// This resource's routes.
pub fn router() -> Router<super::AppState> {
    Router::new()
        .route("/v1/keys", post(create_key).get(list_keys))
        .route("/v1/keys/{id}", axum::routing::delete(revoke_key))
}

/// `POST /v1/keys` body.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct KeyIn {
    /// Only `uploader` keys are created here (admin keys via the CLI).
    pub role: String,
    /// A label to tell keys apart (e.g. the plate's PC).
    pub label: String,
}

/// A new key: shown once.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct KeyCreated {
    /// Key id.
    pub id: String,
    /// The secret key; store it now, it is not shown again.
    pub key: String,
    /// Role.
    pub role: String,
}

/// Create an uploader key (admin keys).
#[utoipa::path(post, path = "/v1/keys", request_body = KeyIn, tag = "keys",
    responses((status = 201, description = "The key, shown once", body = KeyCreated)), security(("bearer" = [])))]
pub async fn create_key(state: St, Auth(caller): Auth, JsonIn(body): JsonIn<KeyIn>) -> Result<Response, ApiError> {
    require_admin(&caller)?;
    if body.role != "uploader" {
        return Err(ApiError::field("key.invalid", "role", "Only `uploader` keys are created over the API."));
    }
    if body.label.trim().is_empty() || body.label.len() > 100 {
        return Err(ApiError::field("key.invalid", "label", "Expected a label of 1 to 100 characters."));
    }
    let (id, key) = state.db.create_key(&caller.clinic_id, Role::Uploader, body.label.trim()).await?;
    state.db.audit(&caller, "key.create", None, Some(&id)).await?;
    Ok((StatusCode::CREATED, Json(KeyCreated { id, key, role: "uploader".into() })).into_response())
}

/// The clinic's keys (admin keys).
#[utoipa::path(get, path = "/v1/keys", tag = "keys", responses((status = 200, description = "The clinic's keys (never the secrets)", body = [KeyRow])), security(("bearer" = [])))]
pub async fn list_keys(state: St, Auth(caller): Auth) -> Result<Json<Vec<KeyRow>>, ApiError> {
    require_admin(&caller)?;
    Ok(Json(state.db.list_keys(&caller.clinic_id).await?))
}

/// Revoke a key (admin keys).
#[utoipa::path(delete, path = "/v1/keys/{id}", params(("id" = String, Path)), tag = "keys",
    responses((status = 204, description = "Revoked")), security(("bearer" = [])))]
pub async fn revoke_key(state: St, Auth(caller): Auth, PathIn(id): PathIn<String>) -> Result<StatusCode, ApiError> {
    require_admin(&caller)?;
    if !state.db.revoke_key(&caller.clinic_id, &id).await? {
        return Err(ApiError::not_found("key"));
    }
    state.db.audit(&caller, "key.revoke", None, Some(&id)).await?;
    Ok(StatusCode::NO_CONTENT)
}
