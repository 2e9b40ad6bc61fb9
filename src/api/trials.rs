//! Trials and their results: a trial with its files and jobs, its
//! pressure analysis, its pressure frames, its kinematics (JSON or `.mot`);
//! a patient's trials (served beside the upload, `upload::router`).

use super::extract::{PathIn, QueryIn};
use super::{ApiError, Auth, St};
use crate::store::{JobKind, ResultKind};
use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use crate::store::TrialRow;
use super::jobs::{job_out, JobOut};
use axum::routing::get;
use axum::Router;

/// This resource's routes.
pub fn router() -> Router<super::AppState> {
    Router::new()
        .route("/v1/trials/{id}", get(get_trial))
        .route("/v1/trials/{id}/pressure-analysis", get(get_pressure_analysis))
        .route("/v1/trials/{id}/pressure", get(get_pressure))
        .route("/v1/trials/{id}/kinematics", get(get_kinematics))
}

/// A trial with its parse summary.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct TrialOut {
    /// Trial id.
    pub id: String,
    /// Its patient.
    pub patient_id: String,
    /// "L" | "R".
    pub side: String,
    /// Condition label.
    pub condition: String,
    /// The validated upload metadata.
    #[schema(value_type = Object)]
    pub metadata: Value,
    /// What the parsers found (formats, grid, frames, markers).
    #[schema(value_type = Object)]
    pub parse_summary: Value,
    /// Created, Unix ms.
    pub created_ms: i64,
}

impl From<TrialRow> for TrialOut {
    fn from(t: TrialRow) -> Self {
        TrialOut {
            id: t.id,
            patient_id: t.patient_id,
            side: t.side,
            condition: t.condition,
            metadata: serde_json::from_str(&t.metadata).unwrap_or(Value::Null),
            parse_summary: serde_json::from_str(&t.parse_summary).unwrap_or(Value::Null),
            created_ms: t.created_ms,
        }
    }
}

/// A patient's trials.
#[utoipa::path(get, path = "/v1/patients/{id}/trials", params(("id" = String, Path)), tag = "trials",
    responses((status = 200, description = "The patient's trials", body = [TrialOut])), security(("bearer" = [])))]
pub async fn list_trials(state: St, Auth(caller): Auth, PathIn(id): PathIn<String>) -> Result<Json<Vec<TrialOut>>, ApiError> {
    state.db.get_patient(&caller.clinic_id, &id).await?.ok_or_else(|| ApiError::not_found("patient"))?;
    let trials = state.db.list_trials(&caller.clinic_id, &id).await?;
    state.db.audit(&caller, "trial.list", Some(&id), None).await?;
    Ok(Json(trials.into_iter().map(TrialOut::from).collect()))
}

/// A stored file's description (never its contents or the client's file name).
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct FileOut {
    /// `pressure`, `markers`, `grf`.
    pub part: String,
    /// Detected format.
    pub format: String,
    /// SHA-256 of the file as received.
    pub sha256_original: String,
    /// Size as received, bytes.
    pub size_original: i64,
    /// Identifying fields removed before storage.
    pub removed_fields: Vec<String>,
}

/// A trial with files and jobs.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct TrialDetail {
    /// The trial.
    #[serde(flatten)]
    pub trial: TrialOut,
    /// Stored files.
    pub files: Vec<FileOut>,
    /// Its jobs, oldest first.
    pub jobs: Vec<JobOut>,
}

async fn load_trial(state: &St, clinic_id: &str, id: &str) -> Result<TrialRow, ApiError> {
    state.db.get_trial(clinic_id, id).await?.ok_or_else(|| ApiError::not_found("trial"))
}

/// One trial.
#[utoipa::path(get, path = "/v1/trials/{id}", params(("id" = String, Path)), tag = "trials",
    responses((status = 200, description = "The trial with its files and jobs", body = TrialDetail)), security(("bearer" = [])))]
pub async fn get_trial(state: St, Auth(caller): Auth, PathIn(id): PathIn<String>) -> Result<Json<TrialDetail>, ApiError> {
    let trial = load_trial(&state, &caller.clinic_id, &id).await?;
    let files = state.db.trial_files(&caller.clinic_id, &id).await?;
    let mut jobs = Vec::new();
    for j in state.db.trial_jobs(&caller.clinic_id, &id).await? {
        jobs.push(job_out(&state, j).await?);
    }
    state.db.audit(&caller, "trial.read", Some(&trial.patient_id), Some(&id)).await?;
    Ok(Json(TrialDetail {
        trial: trial.into(),
        files: files
            .into_iter()
            .map(|f| FileOut {
                part: f.part,
                format: f.format,
                sha256_original: f.sha256_original,
                size_original: f.size_original,
                removed_fields: serde_json::from_str(&f.removed_fields).unwrap_or_default(),
            })
            .collect(),
        jobs,
    }))
}

async fn result_or_pending(state: &St, caller: &crate::store::Caller, trial: &TrialRow, kind: ResultKind) -> Result<Value, ApiError> {
    match state.db.trial_result(&caller.clinic_id, &trial.id, kind).await? {
        Some(text) => serde_json::from_str(&text).map_err(|e| ApiError::internal(&e)),
        None => {
            let jobs = state.db.trial_jobs(&caller.clinic_id, &trial.id).await?;
            let failed = jobs.iter().rev().find(|j| j.is(JobKind::Ingest) && j.state == "failed");
            if let Some(j) = failed {
                let mut e = ApiError::new(StatusCode::CONFLICT, "result.failed", "The job that computes this result failed; see the job.");
                e.1.field = Some(format!("job:{}", j.id));
                return Err(e);
            }
            Err(ApiError::new(StatusCode::CONFLICT, "result.pending", "Not computed yet: poll the trial's job."))
        }
    }
}

/// The trial's pressure analysis (stance, force, COP, zones, arch index).
#[utoipa::path(get, path = "/v1/trials/{id}/pressure-analysis", params(("id" = String, Path)), tag = "trials",
    responses((status = 200, description = "The pressure analysis: stance, force, centre of pressure, zones, arch index", body = Object)), security(("bearer" = [])))]
pub async fn get_pressure_analysis(state: St, Auth(caller): Auth, PathIn(id): PathIn<String>) -> Result<Json<Value>, ApiError> {
    let trial = load_trial(&state, &caller.clinic_id, &id).await?;
    let v = result_or_pending(&state, &caller, &trial, ResultKind::PressureAnalysis).await?;
    state.db.audit(&caller, "result.read", Some(&trial.patient_id), Some(&id)).await?;
    Ok(Json(v))
}

/// Which pressure frames.
#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub struct PressureQuery {
    /// Frame index (0-based); omitted = the peak image.
    pub frame: Option<usize>,
    /// `json` (default) or `binary`: little-endian header (u32 rows, u32
    /// cols, u32 frames, f32 row pitch m, f32 col pitch m) then f32 times s,
    /// then f32 pressures Pa frame-major, row-major.
    pub format: Option<String>,
}

/// Pressure frames of a trial.
#[utoipa::path(get, path = "/v1/trials/{id}/pressure", params(("id" = String, Path), PressureQuery), tag = "trials",
    responses((status = 200, description = "The peak image or one frame (JSON), or every frame (`format=binary`)", body = Object)), security(("bearer" = [])))]
pub async fn get_pressure(state: St, Auth(caller): Auth, PathIn(id): PathIn<String>, QueryIn(q): QueryIn<PressureQuery>) -> Result<Response, ApiError> {
    let trial = load_trial(&state, &caller.clinic_id, &id).await?;
    let files = state.db.trial_files(&caller.clinic_id, &id).await?;
    let file = files.into_iter().find(|f| f.part == "pressure").ok_or_else(|| ApiError::not_found("pressure file"))?;
    let meta: crate::upload_metadata::TrialMetadata = serde_json::from_str(&trial.metadata).map_err(|e| ApiError::internal(&e))?;
    let units = meta.units.get("pressure").cloned();
    let rec = tokio::task::spawn_blocking(move || crate::formats::read_pressure(&file.content, units.as_deref()))
        .await
        .map_err(|e| ApiError::internal(&e))?
        .map_err(|e| ApiError::internal(&e))?
        .recording;
    state.db.audit(&caller, "pressure.read", Some(&trial.patient_id), Some(&id)).await?;
    let g = &rec.grid;
    if q.format.as_deref() == Some("binary") {
        let n = rec.frame_count();
        let mut out = Vec::with_capacity(20 + 4 * n + 4 * rec.frames_pa.len());
        for v in [g.rows as u32, g.cols as u32, n as u32] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        for v in [g.row_pitch_m as f32, g.col_pitch_m as f32] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        for t in &rec.times_s {
            out.extend_from_slice(&(*t as f32).to_le_bytes());
        }
        for p in &rec.frames_pa {
            out.extend_from_slice(&(*p as f32).to_le_bytes());
        }
        let mut resp = out.into_response();
        resp.headers_mut().insert(header::CONTENT_TYPE, HeaderValue::from_static("application/octet-stream"));
        return Ok(resp);
    }
    if let Some(f) = q.format.as_deref() {
        if f != "json" {
            return Err(ApiError::field("query.invalid", "format", "Expected `json` or `binary`."));
        }
    }
    let (time_s, values) = match q.frame {
        None => (None, rec.peak_image_pa()),
        Some(k) if k < rec.frame_count() => (Some(rec.times_s[k]), rec.frame(k).to_vec()),
        Some(k) => {
            let mut e = ApiError::field(
                "query.invalid",
                "frame",
                format!("Frame {k} is out of range: the recording has {} frames.", rec.frame_count()),
            );
            e.1.frame = Some(k);
            return Err(e);
        }
    };
    let rows: Vec<&[f64]> = values.chunks(g.cols.max(1)).collect();
    Ok(Json(json!({
        "rows": g.rows, "cols": g.cols, "row_pitch_m": g.row_pitch_m, "col_pitch_m": g.col_pitch_m,
        "first_cell": [g.first_cell.0, g.first_cell.1], "frame_count": rec.frame_count(),
        "frame": q.frame, "time_s": time_s, "pressure_pa": rows,
    }))
    .into_response())
}

/// Kinematics download format.
#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub struct KinematicsQuery {
    /// `json` (default), `mot` (OpenSim motion: all 14 coordinates, rotations
    /// in degrees, one row per marker frame of stance) or `csv`.
    pub format: Option<String>,
}

/// The trial's estimated kinematics: all 14 coordinates per frame with
/// convergence and residuals, joint angles per frame and on 101 points,
/// phase means P1-P4.
#[utoipa::path(get, path = "/v1/trials/{id}/kinematics", params(("id" = String, Path), KinematicsQuery), tag = "trials",
    responses((status = 200, description = "The kinematics (JSON), or an OpenSim motion (`format=mot`) or CSV (`format=csv`) download", body = Object)),
    security(("bearer" = [])))]
pub async fn get_kinematics(state: St, Auth(caller): Auth, PathIn(id): PathIn<String>, QueryIn(q): QueryIn<KinematicsQuery>) -> Result<Response, ApiError> {
    let trial = load_trial(&state, &caller.clinic_id, &id).await?;
    let format = q.format.unwrap_or_else(|| "json".into());
    if !["json", "mot", "csv"].contains(&format.as_str()) {
        return Err(ApiError::field("query.invalid", "format", "Expected `json`, `mot` or `csv`."));
    }
    let text = match state.db.trial_result(&caller.clinic_id, &trial.id, ResultKind::Kinematics).await? {
        Some(t) => t,
        None => {
            let jobs = state.db.trial_jobs(&caller.clinic_id, &trial.id).await?;
            let ingest_pending = jobs.iter().any(|j| j.is(JobKind::Ingest) && (j.state == "queued" || j.state == "running"));
            let code = match jobs.iter().rev().find(|j| j.is(JobKind::Estimate)) {
                None if ingest_pending => "result.pending",
                None => "result.not_requested",
                Some(j) if j.state == "failed" || j.state == "cancelled" => "result.failed",
                Some(_) => "result.pending",
            };
            let detail = match code {
                "result.not_requested" => "No estimate for this trial: upload markers (and a marker set other than `none`) to get kinematics.",
                "result.failed" => "The estimate job for this trial did not succeed; see its error.",
                _ => "Not computed yet: poll the trial's estimate job.",
            };
            return Err(ApiError::new(StatusCode::CONFLICT, code, detail));
        }
    };
    state.db.audit(&caller, "kinematics.read", Some(&trial.patient_id), Some(&id)).await?;
    if format == "json" {
        let mut resp = text.into_response();
        resp.headers_mut().insert(header::CONTENT_TYPE, HeaderValue::from_static("application/json"));
        return Ok(resp);
    }
    let k: crate::estimator::TrialKinematics = serde_json::from_str(&text).map_err(|e| ApiError::internal(&e))?;
    let (body, ct) = if format == "mot" {
        let mut out = Vec::new();
        crate::formats::write_mot(&k.to_mot(), &mut out);
        (out, "text/plain; charset=utf-8")
    } else {
        (k.to_csv().into_bytes(), "text/csv; charset=utf-8")
    };
    let mut resp = body.into_response();
    resp.headers_mut().insert(header::CONTENT_TYPE, HeaderValue::from_static(ct));
    resp.headers_mut().insert(header::CONTENT_DISPOSITION, HeaderValue::from_static("attachment; filename=\"kinematics\""));
    Ok(resp)
}
