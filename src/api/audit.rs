//! The clinic's audit log (admin keys).

use super::extract::QueryIn;
use super::{require_admin, ApiError, Auth, St};
use axum::Json;
use serde::Deserialize;
use crate::store::AuditRow;
use axum::routing::get;
use axum::Router;

/// This resource's routes.
pub fn router() -> Router<super::AppState> {
    Router::new()
        .route("/v1/audit", get(list_audit))
}

/// Audit paging.
#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub struct AuditQuery {
    /// Entries after this sequence number.
    pub after: Option<i64>,
    /// At most this many (default 500).
    pub limit: Option<i64>,
}

/// Who read or changed which patient's data (admin keys).
#[utoipa::path(get, path = "/v1/audit", params(AuditQuery), tag = "keys",
    responses((status = 200, description = "Audit entries in sequence order", body = [AuditRow])), security(("bearer" = [])))]
pub async fn list_audit(state: St, Auth(caller): Auth, QueryIn(q): QueryIn<AuditQuery>) -> Result<Json<Vec<AuditRow>>, ApiError> {
    require_admin(&caller)?;
    Ok(Json(state.db.list_audit(&caller.clinic_id, q.after.unwrap_or(0), q.limit.unwrap_or(500).clamp(1, 5000)).await?))
}
