//! `POST /v1/patients/{id}/trials`: the multipart trial upload.
//!
//! Everything is parsed and checked before anything is stored: a file that
//! does not parse or a wrong metadata field is a 422 naming the part and line
//! or the field, and the trial, its files and its `ingest` job are then
//! written in one transaction (all or nothing), after the clinic's quotas
//! are checked in it (`crate::store::quota`: 403 `quota.storage`, 429
//! `quota.uploads_per_day`).

use super::jobs::{job_out, JobOut};
use super::trials::TrialOut;
use super::{ApiError, Auth, St};
use crate::store::{NewFile, NewTrial, StoreError};
use crate::upload_metadata::TrialMetadata;
use axum::extract::multipart::{Multipart, MultipartRejection};
use super::extract::PathIn;
use axum::http::{HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::Serialize;

/// The upload route, with a patient's trial list on the same path (the caller layers the upload body limit on it).
pub fn router() -> axum::Router<super::AppState> {
    use axum::routing::post;
    axum::Router::new()
        .route("/v1/patients/{id}/trials", post(create_trial).get(super::trials::list_trials))
}
use serde_json::{json, Value};
use sha2::{Digest, Sha256};

/// The upload's answer: the trial and its first job.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct TrialCreated {
    /// The trial.
    pub trial: TrialOut,
    /// Its `ingest` job.
    pub job: JobOut,
}

/// The upload form (`multipart/form-data`): the parts `pressure` and
/// `metadata` (required), `markers` and `grf` (optional); no other part.
#[derive(utoipa::ToSchema)]
#[allow(dead_code)]
pub struct TrialUpload {
    /// The pressure file (footscan APD or Excel export, pedcad/Zebris APD, Tekscan ASF, Novel emed list, podokin CSV/JSON).
    #[schema(value_type = String, format = Binary)]
    pressure: Vec<u8>,
    /// Marker trajectories (TRC or C3D), optional.
    #[schema(value_type = Option<String>, format = Binary)]
    markers: Option<Vec<u8>>,
    /// Ground reaction force (OpenSim .mot/.sto or C3D), optional.
    #[schema(value_type = Option<String>, format = Binary)]
    grf: Option<Vec<u8>>,
    /// Upload metadata, a JSON object as text: `side` ("L" | "R", required),
    /// `condition` (label, e.g. "barefoot"), `marker_set` ("pige" (default),
    /// "mo", "none"), `marker_map` (file name -> thesis name), `plate_pose`
    /// (`{"origin": [x, y, z], "row_axis": [..], "col_axis": [..]}`, lab
    /// metres), `pressure_start_s`, `units` (per part), `stance` (index or
    /// [t0, t1]), `kind` ("walking" (default) or "static"). Unknown fields are a 422.
    metadata: String,
}

const PARTS: [&str; 4] = ["pressure", "markers", "grf", "metadata"];

fn multipart_error(e: &axum::extract::multipart::MultipartError) -> ApiError {
    if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
        ApiError::new(StatusCode::PAYLOAD_TOO_LARGE, "upload.too_large", "The upload is larger than this server accepts. Nothing was stored.")
    } else {
        ApiError::new(StatusCode::BAD_REQUEST, "upload.malformed", "The multipart body is malformed. Nothing was stored.")
    }
}

/// Seconds a client is asked to wait when every upload slot is taken: a
/// typical upload is read and checked in well under a second.
const UPLOAD_BUSY_RETRY_S: u64 = 1;

/// Upload a trial.
#[utoipa::path(post, path = "/v1/patients/{id}/trials", params(("id" = String, Path),
        ("Idempotency-Key" = Option<String>, Header, description = "Posting the same key again returns the first trial")),
    request_body(content = TrialUpload, content_type = "multipart/form-data"), tag = "trials",
    responses((status = 202, description = "The trial, accepted, and its `ingest` job (also the answer to a replayed `Idempotency-Key`)", body = TrialCreated,
        headers(("Idempotent-Replayed" = String, description = "`true` when this answer replays an earlier post with the same `Idempotency-Key`")))),
    security(("bearer" = [])))]
pub async fn create_trial(
    state: St,
    Auth(caller): Auth,
    PathIn(patient_id): PathIn<String>,
    headers: HeaderMap,
    multipart: Result<Multipart, MultipartRejection>,
) -> Result<Response, ApiError> {
    // Over the cap the answer is immediate: a queue of uploads would hold
    // their bodies in memory while they wait.
    let Ok(_slot) = state.uploads.clone().try_acquire_owned() else {
        drain(multipart).await;
        let detail = format!(
            "The server is reading {} uploads, as many as it takes at once; nothing was stored. Retry after {UPLOAD_BUSY_RETRY_S} s (Retry-After).",
            state.upload_slots
        );
        return Err(ApiError::new(StatusCode::SERVICE_UNAVAILABLE, "upload.busy", detail).retry_after(UPLOAD_BUSY_RETRY_S));
    };
    let idempotency_key = match headers.get("idempotency-key") {
        None => None,
        Some(v) => match v.to_str() {
            Ok(s) if !s.is_empty() && s.len() <= 200 => Some(s.to_string()),
            _ => {
                drain(multipart).await;
                return Err(ApiError::field("upload.idempotency_key", "Idempotency-Key", "Expected 1 to 200 visible ASCII characters."));
            }
        },
    };
    if state.db.get_patient(&caller.clinic_id, &patient_id).await?.is_none() {
        drain(multipart).await;
        return Err(ApiError::not_found("patient"));
    }
    if let Some(key) = &idempotency_key {
        if let Some(existing) = state.db.trial_by_idempotency_key(&caller.clinic_id, key).await? {
            drain(multipart).await;
            return replay(&state, &caller, existing).await;
        }
    }
    let mut multipart = multipart.map_err(|_| {
        ApiError::new(StatusCode::BAD_REQUEST, "upload.malformed", "Expected a multipart/form-data body with a boundary.")
    })?;
    let mut parts: Vec<(String, axum::body::Bytes)> = Vec::new();
    while let Some(field) = multipart.next_field().await.map_err(|e| multipart_error(&e))? {
        let name = field.name().unwrap_or("").to_string();
        if !PARTS.contains(&name.as_str()) {
            return Err(ApiError::part("upload.unknown_part", &name, format!("Unknown part `{name}`; expected pressure, markers, grf, metadata.")));
        }
        if parts.iter().any(|(n, _)| n == &name) {
            return Err(ApiError::part("upload.duplicate_part", &name, format!("The part `{name}` was sent twice.")));
        }
        let bytes = field.bytes().await.map_err(|e| multipart_error(&e))?;
        parts.push((name, bytes));
    }
    // Moves each part out: the body is held once while it is parsed.
    let mut take = |name: &str| parts.iter().position(|(n, _)| n == name).map(|i| parts.swap_remove(i).1);
    let metadata_bytes = take("metadata").ok_or_else(|| ApiError::part("upload.missing_part", "metadata", "The `metadata` part is required."))?;
    let metadata = crate::upload_metadata::parse_metadata(&metadata_bytes).map_err(|e| {
        let mut err = ApiError::field("metadata.invalid", &e.field, format!("metadata.{}: {}", e.field, e.message));
        err.1.part = Some("metadata".into());
        err
    })?;
    let pressure = take("pressure").ok_or_else(|| ApiError::part("upload.missing_part", "pressure", "The `pressure` part is required."))?;
    let markers = take("markers");
    if metadata.kind == crate::upload_metadata::TrialKind::Static && markers.is_none() {
        return Err(ApiError::part(
            "upload.missing_part",
            "markers",
            "A static trial calibrates the patient's sole from its markers: the `markers` part (every marker of the set) is required.",
        ));
    }
    let grf = take("grf");
    let meta = metadata.clone();
    let exe = state.cfg.uploads.pressure_reader_exe.clone();
    let checked = tokio::task::spawn_blocking(move || check_files(&meta, pressure, markers, grf, exe.as_deref()))
        .await
        .map_err(|e| ApiError::internal(&e))??;
    let new_trial = NewTrial {
        patient_id: patient_id.clone(),
        side: match metadata.side {
            crate::recording::Side::L => "L".into(),
            crate::recording::Side::R => "R".into(),
        },
        condition: metadata.condition.clone(),
        metadata: serde_json::to_value(&metadata).map_err(|e| ApiError::internal(&e))?,
        parse_summary: checked.summary,
        idempotency_key: idempotency_key.clone(),
        files: checked.files,
    };
    let quota = crate::store::quota::Quota { stored_bytes: state.cfg.quotas.stored_bytes, uploads_per_day: state.cfg.quotas.uploads_per_day };
    let (trial_id, job_id) = match state.db.create_trial(&caller.clinic_id, &new_trial, state.cfg.jobs.max_attempts, &caller.key_id, &quota).await {
        Err(StoreError::Conflict(_) | StoreError::Quota(_))
            if idempotency_key.is_some()
                && state.db.trial_by_idempotency_key(&caller.clinic_id, idempotency_key.as_deref().unwrap_or_default()).await?.is_some() =>
        {
            // A concurrent post with the same key won the race (and may have
            // used the last of the quota): answer with its trial.
            let key = idempotency_key.as_deref().unwrap_or_default();
            let existing = state.db.trial_by_idempotency_key(&caller.clinic_id, key).await?.ok_or_else(|| ApiError::not_found("trial"))?;
            return replay(&state, &caller, existing).await;
        }
        r => r?,
    };
    state.wakeup.notify();
    tracing::info!(trial_id = %trial_id, job_id = %job_id, "trial accepted");
    let trial = state.db.get_trial(&caller.clinic_id, &trial_id).await?.ok_or_else(|| ApiError::not_found("trial"))?;
    let job = state.db.get_job(&caller.clinic_id, &job_id).await?.ok_or_else(|| ApiError::not_found("job"))?;
    let body = TrialCreated { trial: trial.into(), job: job_out(&state, job).await? };
    Ok((StatusCode::ACCEPTED, Json(body)).into_response())
}

/// Reads the rest of an upload that is answered without it (a replay, an
/// unknown patient, an invalid `Idempotency-Key`) and drops it. An answer sent while the request body is
/// still unread makes the HTTP layer close the connection after it, without
/// saying so in the answer: a client that re-posts with its
/// `Idempotency-Key` then found its next request on that kept-alive
/// connection cut off ("server disconnected", seen with the generated
/// Python client). Bounded by the upload limit like any upload.
async fn drain(multipart: Result<Multipart, MultipartRejection>) {
    if let Ok(mut m) = multipart {
        while let Ok(Some(mut field)) = m.next_field().await {
            while let Ok(Some(_)) = field.chunk().await {}
        }
    }
}

async fn replay(state: &St, caller: &crate::store::Caller, trial: crate::store::TrialRow) -> Result<Response, ApiError> {
    let jobs = state.db.trial_jobs(&caller.clinic_id, &trial.id).await?;
    let first = jobs.into_iter().next().ok_or_else(|| ApiError::not_found("job"))?;
    let body = TrialCreated { trial: trial.into(), job: job_out(state, first).await? };
    let mut resp = (StatusCode::ACCEPTED, Json(body)).into_response();
    resp.headers_mut().insert("idempotent-replayed", axum::http::HeaderValue::from_static("true"));
    Ok(resp)
}

struct Checked {
    files: Vec<NewFile>,
    summary: Value,
}

fn sha256_hex(bytes: &[u8]) -> String {
    crate::store::hex(&Sha256::digest(bytes))
}

/// Parse every part and check them against the metadata (blocking thread).
fn check_files(
    meta: &TrialMetadata,
    pressure: axum::body::Bytes,
    markers: Option<axum::body::Bytes>,
    grf: Option<axum::body::Bytes>,
    reader_exe: Option<&std::path::Path>,
) -> Result<Checked, ApiError> {
    let mut files = Vec::new();
    let p = if crate::formats::footscan_xls::looks_like_xls(&pressure) {
        // a workbook is parsed in a child process (crate::isolate)
        let own = std::env::current_exe().map_err(|e| ApiError::internal(&e))?;
        crate::isolate::read_xls_isolated(&pressure, reader_exe.unwrap_or(&own))
    } else {
        crate::formats::read_pressure(&pressure, meta.units.get("pressure").map(String::as_str))
    }
    .map_err(|e| ApiError::parse("pressure", &e))?;
    let pressure_summary = crate::analysis::pressure_summary(&p.recording);
    if p.recording.frame_count() == 0 && p.recording.peak_pa.is_none() {
        return Err(ApiError::part("pressure.empty", "pressure", "The pressure file holds no frames and no peak image."));
    }
    files.push(NewFile {
        part: "pressure".into(),
        format: pressure_summary["format"].as_str().unwrap_or("unknown").to_string(),
        sha256_original: sha256_hex(&pressure),
        size_original: pressure.len() as i64,
        removed_fields: p.removed_fields.clone(),
        content: p.stored_bytes,
    });
    let mut summary = json!({"pressure": pressure_summary});
    if let Some(bytes) = markers {
        let m = crate::formats::read_markers(&bytes, meta.units.get("markers").map(String::as_str))
            .map_err(|e| ApiError::parse("markers", &e))?;
        let marker_summary = crate::analysis::check_markers(&m.trajectories, meta).map_err(|e| {
            let mut err = ApiError::part(e.code(), "markers", e.to_string());
            if let crate::analysis::MarkerCheckError::ImplausibleUnits { frame, .. } | crate::analysis::MarkerCheckError::TooClose { frame, .. } = e {
                err.1.frame = Some(frame);
            }
            err
        })?;
        files.push(NewFile {
            part: "markers".into(),
            format: marker_summary["format"].as_str().unwrap_or("unknown").to_string(),
            sha256_original: sha256_hex(&bytes),
            size_original: bytes.len() as i64,
            removed_fields: Vec::new(),
            content: m.stored_bytes,
        });
        summary["markers"] = marker_summary;
    }
    if let Some(bytes) = grf {
        let f = crate::formats::read_forces(&bytes, None).map_err(|e| ApiError::parse("grf", &e))?;
        let force_summary = crate::analysis::force_summary(&f.forces);
        files.push(NewFile {
            part: "grf".into(),
            format: force_summary["format"].as_str().unwrap_or("unknown").to_string(),
            sha256_original: sha256_hex(&bytes),
            size_original: bytes.len() as i64,
            removed_fields: Vec::new(),
            content: f.stored_bytes,
        });
        summary["grf"] = force_summary;
    }
    Ok(Checked { files, summary })
}
