//! A patient's own foot model over HTTP (issue 20 item 5):
//! `PUT /v1/patients/{id}/model` attaches one, built from CT landmarks
//! (docs/model-building.md) or uploaded as `.osim`; `GET` shows it (with
//! its `.osim`); `DELETE` detaches it. From then on the patient's
//! calibrations and estimates use it (mirrored for the other foot), and
//! predictions use the model their kinematics were estimated with
//! (`model_id` in the kinematics result). A detached model stays stored for
//! the results that name it; erasing the patient erases it.

use super::extract::{JsonIn, PathIn};
use super::{ApiError, Auth, St};
use crate::model::landmarks::{build_from_landmarks, BuildOptions, LandmarkError, LandmarkSet};
use crate::model::segments::SegmentProperties;
use crate::model::Model;
use crate::store::{NewPatientModel, PatientModelRow};
use axum::http::StatusCode;
use axum::routing::put;
use axum::{Json, Router};
use serde::{Deserialize, Serialize};
use serde_json::Value;

const INVALID: &str = "model.invalid";

/// What to attach: exactly one of `landmarks` and `osim`.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ModelIn {
    /// A landmark set in the builder's schema (`podokin model landmarks`
    /// writes one; docs/model-building.md lists the 30 landmarks).
    #[schema(value_type = Option<Object>)]
    pub landmarks: Option<LandmarkSet>,
    /// With `landmarks`: CT segment mass properties (`podokin model
    /// inertia`'s `segments`, scan frame = the landmarks' frame, m).
    #[schema(value_type = Option<Vec<Object>>)]
    pub masses: Option<Vec<SegmentProperties>>,
    /// Or an OpenSim 4 `.osim` model with the built-in model's coordinates
    /// (same names, same order) and markers.
    pub osim: Option<String>,
}

/// A patient's model.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct ModelOut {
    /// Model id (`model_id` of the results estimated with it).
    pub id: String,
    /// The patient.
    pub patient_id: String,
    /// `R` or `L`: the foot it was built for (mirrored for the other).
    pub side: String,
    /// Its name.
    pub name: String,
    /// `landmarks` or `osim`.
    pub source: String,
    /// When it was attached, Unix ms.
    pub created_ms: i64,
    /// The builder's report: per body the scale of the reference, the
    /// landmark fit RMS (mm) and where the masses came from.
    #[schema(value_type = Object)]
    pub report: Value,
    /// The model as OpenSim 4 `.osim` text.
    pub osim: String,
}

impl TryFrom<PatientModelRow> for ModelOut {
    type Error = ApiError;
    fn try_from(r: PatientModelRow) -> Result<Self, ApiError> {
        let report = serde_json::from_str(&r.report).map_err(|e| ApiError::internal(&e))?;
        Ok(ModelOut { id: r.id, patient_id: r.patient_id, side: r.side, name: r.name, source: r.source, created_ms: r.created_ms, report, osim: r.osim })
    }
}

/// The routes of this resource.
pub fn router() -> Router<super::AppState> {
    Router::new().route("/v1/patients/{id}/model", put(attach_model).get(get_model).delete(detach_model))
}

/// The field a landmark error is about.
fn landmark_field(e: &LandmarkError) -> String {
    match e {
        LandmarkError::Missing { body, point } | LandmarkError::NotFinite { body, point } | LandmarkError::TooFar { body, point, .. } => {
            format!("landmarks.bodies.{body}.{point}")
        }
        LandmarkError::Field { field, .. } => format!("landmarks.{field}"),
        LandmarkError::Masses(_) => "masses".into(),
        _ => "landmarks".into(),
    }
}

/// The model of a request, built or read, checked against the estimator's
/// needs (blocking: call from a blocking thread).
fn model_of(body: ModelIn) -> Result<(Model, &'static str, Value), ApiError> {
    let reference = crate::model::builtin();
    let (model, source, report) = match (body.landmarks, body.osim) {
        (Some(set), None) => {
            let opts = BuildOptions { reference: &reference, masses: body.masses.as_deref() };
            let (m, report) = build_from_landmarks(&set, opts).map_err(|e| ApiError::field(INVALID, &landmark_field(&e), format!("The landmarks do not give a model: {e}.")))?;
            (m, "landmarks", serde_json::to_value(report).map_err(|e| ApiError::internal(&e))?)
        }
        (None, Some(text)) => {
            if body.masses.is_some() {
                return Err(ApiError::field(INVALID, "masses", "`masses` goes with `landmarks`, not with `osim`."));
            }
            let (m, _warnings) = crate::model::import_osim(&text).map_err(|e| ApiError::field(INVALID, "osim", format!("The .osim file could not be read: {e}.")))?;
            (m, "osim", serde_json::json!({}))
        }
        _ => return Err(ApiError::field(INVALID, "landmarks", "Send exactly one of `landmarks` and `osim`.")),
    };
    model.check_same_coordinates_and_markers(&reference).map_err(|m| ApiError::field(INVALID, if source == "osim" { "osim" } else { "landmarks" }, format!("The model cannot be used by the estimator: {m}.")))?;
    Ok((model, source, report))
}

/// Attach a model to the patient (built from CT landmarks, or an `.osim`
/// file); the model attached before is detached. 201 with the model.
#[utoipa::path(put, path = "/v1/patients/{id}/model", params(("id" = String, Path)), request_body = ModelIn, tag = "patients",
    responses((status = 201, description = "The attached model", body = ModelOut)), security(("bearer" = [])))]
pub async fn attach_model(state: St, Auth(caller): Auth, PathIn(id): PathIn<String>, JsonIn(body): JsonIn<ModelIn>) -> Result<(StatusCode, Json<ModelOut>), ApiError> {
    state.db.get_patient(&caller.clinic_id, &id).await?.ok_or_else(|| ApiError::not_found("patient"))?;
    let (model, source, report) = tokio::task::spawn_blocking(move || model_of(body)).await.map_err(|e| ApiError::internal(&e))??;
    let osim = crate::model::export_osim(&model);
    let side = match model.side {
        crate::recording::Side::R => "R",
        crate::recording::Side::L => "L",
    };
    let report = report.to_string();
    let row = state.db.attach_patient_model(&caller.clinic_id, &id, NewPatientModel { side, name: &model.name, source, osim: &osim, report: &report }).await?;
    state.db.audit(&caller, "model.attach", Some(&id), None).await?;
    Ok((StatusCode::CREATED, Json(row.try_into()?)))
}

fn no_model() -> ApiError {
    ApiError::new(StatusCode::NOT_FOUND, "model.none", "The patient has no model attached: estimates use the built-in model.")
}

/// The patient's attached model. 404 `model.none` when none is attached.
#[utoipa::path(get, path = "/v1/patients/{id}/model", params(("id" = String, Path)), tag = "patients",
    responses((status = 200, description = "The attached model", body = ModelOut)), security(("bearer" = [])))]
pub async fn get_model(state: St, Auth(caller): Auth, PathIn(id): PathIn<String>) -> Result<Json<ModelOut>, ApiError> {
    state.db.get_patient(&caller.clinic_id, &id).await?.ok_or_else(|| ApiError::not_found("patient"))?;
    let row = state.db.current_patient_model(&caller.clinic_id, &id).await?.ok_or_else(no_model)?;
    state.db.audit(&caller, "model.read", Some(&id), None).await?;
    Ok(Json(row.try_into()?))
}

/// Detach the patient's model: later calibrations and estimates use the
/// built-in model. Results estimated with it keep it. 204.
#[utoipa::path(delete, path = "/v1/patients/{id}/model", params(("id" = String, Path)), tag = "patients",
    responses((status = 204, description = "Detached")), security(("bearer" = [])))]
pub async fn detach_model(state: St, Auth(caller): Auth, PathIn(id): PathIn<String>) -> Result<StatusCode, ApiError> {
    state.db.get_patient(&caller.clinic_id, &id).await?.ok_or_else(|| ApiError::not_found("patient"))?;
    if !state.db.detach_patient_model(&caller.clinic_id, &id).await? {
        return Err(no_model());
    }
    state.db.audit(&caller, "model.detach", Some(&id), None).await?;
    Ok(StatusCode::NO_CONTENT)
}
