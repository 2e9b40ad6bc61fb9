//! JSON handlers: patients, trials, results, jobs, keys, audit, health.

use crate::store::{JobKind, ResultKind};
use super::{require_admin, ApiError, Auth, St};
use crate::store::{AuditRow, JobRow, KeyRow, NewPatient, PatientRow, Role, TrialRow};
use axum::extract::{Path, Query};
use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};

/// `POST /v1/patients` body (docs/conventions.md "Patients"). No names, no dates of birth.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PatientIn {
    /// The clinic's pseudonym for the patient (1-100 characters).
    pub external_ref: String,
    /// Body mass, kg (> 0).
    #[schema(exclusive_minimum = 0.0, exclusive_maximum = 500.0)]
    pub body_mass_kg: f64,
    /// Height, m.
    #[schema(exclusive_minimum = 0.3, exclusive_maximum = 2.8)]
    pub height_m: Option<f64>,
    /// "female" | "male" | "other".
    pub sex: Option<String>,
    /// Birth year (a year, not a date).
    #[schema(minimum = 1900, maximum = 2100)]
    pub birth_year: Option<i64>,
}

/// A patient.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct PatientOut {
    /// Patient id.
    pub id: String,
    /// The clinic's pseudonym.
    pub external_ref: String,
    /// Body mass, kg.
    pub body_mass_kg: f64,
    /// Height, m.
    pub height_m: Option<f64>,
    /// Sex.
    pub sex: Option<String>,
    /// Birth year.
    pub birth_year: Option<i64>,
    /// Created, Unix ms.
    pub created_ms: i64,
}

impl From<PatientRow> for PatientOut {
    fn from(p: PatientRow) -> Self {
        PatientOut {
            id: p.id,
            external_ref: p.external_ref,
            body_mass_kg: p.body_mass_kg,
            height_m: p.height_m,
            sex: p.sex,
            birth_year: p.birth_year,
            created_ms: p.created_ms,
        }
    }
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
    let job_id = state.db.enqueue(&caller.clinic_id, trial_id, kind, params, state.cfg.max_attempts).await?;
    state.db.audit(caller, action, patient_id, Some(object_id.unwrap_or(&job_id))).await?;
    state.wakeup.notify();
    let job = state.db.get_job(&caller.clinic_id, &job_id).await?.ok_or_else(|| ApiError::not_found("job"))?;
    let mut resp = (StatusCode::ACCEPTED, Json(job_out(state, job).await?)).into_response();
    if let Ok(v) = HeaderValue::from_str(&format!("/v1/jobs/{job_id}")) {
        resp.headers_mut().insert(header::LOCATION, v);
    }
    Ok(resp)
}

fn validate_patient(p: &PatientIn) -> Result<NewPatient, ApiError> {
    let r = p.external_ref.trim();
    if r.is_empty() || r.len() > 100 {
        return Err(ApiError::field("patient.invalid", "external_ref", "Expected a pseudonym of 1 to 100 characters."));
    }
    if !(p.body_mass_kg.is_finite() && p.body_mass_kg > 0.0 && p.body_mass_kg < 500.0) {
        return Err(ApiError::field("patient.invalid", "body_mass_kg", "Expected a body mass in kg, > 0 and < 500."));
    }
    if let Some(h) = p.height_m {
        if !(h.is_finite() && h > 0.3 && h < 2.8) {
            return Err(ApiError::field("patient.invalid", "height_m", "Expected a height in metres (0.3 to 2.8)."));
        }
    }
    if let Some(s) = &p.sex {
        if !["female", "male", "other"].contains(&s.as_str()) {
            return Err(ApiError::field("patient.invalid", "sex", "Expected \"female\", \"male\" or \"other\"."));
        }
    }
    if let Some(y) = p.birth_year {
        if !(1900..=2100).contains(&y) {
            return Err(ApiError::field("patient.invalid", "birth_year", "Expected a year between 1900 and 2100."));
        }
    }
    Ok(NewPatient {
        external_ref: r.to_string(),
        body_mass_kg: p.body_mass_kg,
        height_m: p.height_m,
        sex: p.sex.clone(),
        birth_year: p.birth_year,
    })
}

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

/// Create a patient.
#[utoipa::path(post, path = "/v1/patients", request_body = PatientIn, tag = "patients",
    responses((status = 201, description = "The patient, created", body = PatientOut)),
    security(("bearer" = [])))]
pub async fn create_patient(state: St, Auth(caller): Auth, JsonIn(body): JsonIn<PatientIn>) -> Result<Response, ApiError> {
    let p = validate_patient(&body)?;
    let row = match state.db.create_patient(&caller.clinic_id, &p).await {
        Err(crate::store::StoreError::Conflict(_)) => {
            return Err(ApiError::field("patient.exists", "external_ref", "A patient with this external_ref already exists."))
        }
        r => r?,
    };
    state.db.audit(&caller, "patient.create", Some(&row.id), None).await?;
    Ok((StatusCode::CREATED, Json(PatientOut::from(row))).into_response())
}

/// List the clinic's patients.
#[utoipa::path(get, path = "/v1/patients", params(Page), tag = "patients",
    responses((status = 200, description = "The clinic's patients, oldest first", body = [PatientOut])), security(("bearer" = [])))]
pub async fn list_patients(state: St, Auth(caller): Auth, QueryIn(page): QueryIn<Page>) -> Result<Json<Vec<PatientOut>>, ApiError> {
    let limit = page.limit.unwrap_or(100).clamp(1, 1000);
    let offset = page.offset.unwrap_or(0).max(0);
    let rows = state.db.list_patients(&caller.clinic_id, limit, offset).await?;
    state.db.audit(&caller, "patient.list", None, None).await?;
    Ok(Json(rows.into_iter().map(PatientOut::from).collect()))
}

/// A patient with its trials.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct PatientDetail {
    /// The patient.
    #[serde(flatten)]
    pub patient: PatientOut,
    /// Its trials.
    pub trials: Vec<TrialOut>,
}

/// One patient.
#[utoipa::path(get, path = "/v1/patients/{id}", params(("id" = String, Path)), tag = "patients",
    responses((status = 200, description = "The patient and its trials", body = PatientDetail)), security(("bearer" = [])))]
pub async fn get_patient(state: St, Auth(caller): Auth, PathIn(id): PathIn<String>) -> Result<Json<PatientDetail>, ApiError> {
    let p = state.db.get_patient(&caller.clinic_id, &id).await?.ok_or_else(|| ApiError::not_found("patient"))?;
    let trials = state.db.list_trials(&caller.clinic_id, &id).await?;
    state.db.audit(&caller, "patient.read", Some(&id), None).await?;
    Ok(Json(PatientDetail { patient: p.into(), trials: trials.into_iter().map(TrialOut::from).collect() }))
}

/// Erase a patient, its trials, files, jobs and results (admin keys).
#[utoipa::path(delete, path = "/v1/patients/{id}", params(("id" = String, Path)), tag = "patients",
    responses((status = 204, description = "Erased")), security(("bearer" = [])))]
pub async fn delete_patient(state: St, Auth(caller): Auth, PathIn(id): PathIn<String>) -> Result<StatusCode, ApiError> {
    require_admin(&caller)?;
    if !state.db.delete_patient(&caller.clinic_id, &id).await? {
        return Err(ApiError::not_found("patient"));
    }
    state.db.audit(&caller, "patient.erase", Some(&id), None).await?;
    Ok(StatusCode::NO_CONTENT)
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
    let meta: crate::trial::TrialMetadata = serde_json::from_str(&trial.metadata).map_err(|e| ApiError::internal(&e))?;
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
