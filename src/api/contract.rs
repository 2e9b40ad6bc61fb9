//! The error side of the API contract, written into the OpenAPI document
//! after utoipa generated it from the handlers' `#[utoipa::path]`
//! attributes, which declare only the success answers (`super::openapi::document`).
//!
//! Every operation gets the problem answers (`application/problem+json`,
//! schema `Problem`) its handler and extractors can give, each with a
//! description naming its stable `code`s:
//!
//! - an operation with a bearer key: 401 `auth.required` (`WWW-Authenticate`),
//!   429 `rate_limited` (`Retry-After`), 500 `internal`, 503
//!   `store.unavailable` (`Retry-After`), 507 `store.full`
//!   (`super::Auth`, `From<StoreError> for ApiError`);
//! - a path parameter: 404 `not_found` (`PathIn`, and every lookup scoped by
//!   the caller's clinic);
//! - a JSON body: 400 `body.unreadable`, 413 `body.too_large`, 415
//!   `body.content_type`, 422 `body.invalid` (`JsonIn`);
//! - query parameters: 422 `query.invalid` (`QueryIn` and the handlers'
//!   own checks);
//! - and each operation's own answers ([`OWN`]).
//!
//! It also lists the problem codes and the job error codes in the `Problem`
//! and `JobErrorOut` schemas, declares the non-JSON downloads, and bounds
//! the parameters the server bounds. 405 `method_not_allowed` (a method a
//! path does not have) and 404 `not_found` (a path that does not exist)
//! concern no documented operation; the document's description says so.

use serde_json::{json, Map, Value};

/// Every problem `code` an API answer can carry, with its meaning.
pub const PROBLEM_CODES: &[(&str, &str)] = &[
    ("auth.required", "401: no valid API key (`Authorization: Bearer <key>`)"),
    ("auth.admin_required", "403: the operation needs an admin key"),
    ("rate_limited", "429: the clinic's requests per minute are used; wait `Retry-After` seconds"),
    ("not_found", "404: no such resource in the caller's clinic, or no such path"),
    ("method_not_allowed", "405: the path does not have this method"),
    ("body.unreadable", "400: the request body could not be read"),
    ("body.too_large", "413: the JSON body is larger than the server accepts"),
    ("body.content_type", "415: send JSON with `Content-Type: application/json`"),
    ("body.invalid", "422: the JSON body does not match the operation's schema (`field` names where)"),
    ("query.invalid", "422: a query parameter is invalid (`field` names which)"),
    ("patient.invalid", "422: a patient field is out of range (`field`)"),
    ("patient.exists", "422: the clinic already has a patient with this `external_ref`"),
    ("upload.malformed", "400: not a multipart/form-data body, or a malformed one"),
    ("upload.too_large", "413: the upload is larger than the server accepts"),
    ("upload.unknown_part", "422: a part other than pressure, markers, grf, metadata"),
    ("upload.duplicate_part", "422: a part sent twice"),
    ("upload.missing_part", "422: the `pressure` or `metadata` part is missing"),
    ("upload.busy", "503: the server is reading as many uploads as it takes at once (`--max-concurrent-uploads`); nothing stored; wait `Retry-After` seconds"),
    ("upload.idempotency_key", "422: the `Idempotency-Key` header is not 1 to 200 visible ASCII characters"),
    ("metadata.invalid", "422: an upload metadata field is wrong (`field`)"),
    ("pressure.parse", "422: the pressure file could not be read (`line` or `location`)"),
    ("pressure.empty", "422: the pressure file holds no frames and no peak image"),
    ("markers.parse", "422: the marker file could not be read (`line` or `location`)"),
    ("markers.missing", "422: the marker set's markers are not all in the file (or `marker_map` names an absent one)"),
    ("markers.units", "422: implausible marker distances for the units (`frame`)"),
    ("markers.empty", "422: the marker file holds no samples"),
    ("grf.parse", "422: the force file could not be read (`line` or `location`)"),
    ("quota.storage", "403: the clinic's storage quota would be exceeded; nothing stored"),
    ("quota.uploads_per_day", "429: the clinic's uploads per 24 h are used; wait `Retry-After` seconds"),
    ("conflict", "409: the request conflicts with a stored record"),
    ("result.pending", "409: the result is not computed yet; poll the job"),
    ("result.failed", "409: the job that computes the result did not succeed; see the job's error"),
    ("result.not_requested", "409: nothing computes this result (no markers, no prediction or recommendation requested)"),
    ("kinematics.outdated", "409: the trial's kinematics predate the full contact model; upload it again"),
    ("prediction.invalid", "422: the prediction request is wrong (`field`)"),
    ("recommendation.invalid", "422: the recommendation request is wrong (`field`)"),
    ("recommendation.no_usable_trials", "409: none of the patient's trials has usable kinematics"),
    ("cohort.invalid", "422: the comparison or insole-study request is wrong (`field`)"),
    ("cohort.no_data", "409: no estimated kinematics among the selected trials"),
    ("key.invalid", "422: the key request is wrong (`field`)"),
    ("calibration.none", "404: the patient has no calibration yet (the detail says whether one is being computed)"),
    ("model.invalid", "422: the model to attach is wrong: a landmark missing or degenerate, an unreadable `.osim`, or one the estimator cannot use (`field`)"),
    ("model.none", "404: the patient has no model attached (estimates use the built-in model)"),
    ("estimate.no_markers", "409: the trial has no markers to estimate from, or its marker set is `none`"),
    ("internal", "500: an unexpected server error; it has been logged"),
    ("store.unavailable", "503: the database is unavailable; nothing stored; wait `Retry-After` seconds"),
    ("store.full", "507: the server's storage is full; nothing stored"),
];

/// Every job error `code` (a job's `error.code`).
pub const JOB_ERROR_CODES: &[&str] = &[
    "pressure.parse", "pressure.invalid", "pressure.missing", "pressure.analysis", "pressure.no_stance", "pressure.stance",
    "markers.parse", "markers.trc", "markers.missing", "markers.units", "markers.stance_not_covered", "grf.parse",
    "plate_pose.inconsistent", "plate_pose.col_axis", "model.invalid", "estimate.no_marker_set", "estimate.contact_model", "estimate.diverged",
    "estimate.in_shoe", "estimate.failed", "predict.invalid", "predict.no_kinematics", "predict.kinematics_unreadable",
    "predict.kinematics_incomplete", "predict.reference_failed", "predict.integration_failed", "predict.simulation_failed",
    "predict.failed", "recommend.invalid", "recommend.no_usable_trials", "patient.gone", "job.invalid", "job.unknown_kind",
    "job.cancelled", "job.lease_lost", "store.unavailable", "worker.lost", "internal.panic", "internal.serialize",
    "calibration.foot_off_plate", "calibration.no_load", "calibration.not_still", "calibration.mismatch", "calibration.not_static",
    "calibration.unreadable", "estimate.static_trial", "trial.gone", "trial.metadata", "insole_study.invalid",
    "insole_study.no_trials", "insole_study.sweep_unreadable", "insole_study.fit",
];

const ADMIN: (u16, &[&str]) = (403, &["auth.admin_required"]);
const RESULT: &[&str] = &["result.pending", "result.failed", "result.not_requested"];

/// Each operation's own problem answers, beyond those its extractors give.
/// Every operation of the document is listed (a test checks it).
pub const OWN: &[(&str, &[(u16, &[&str])])] = &[
    ("create_patient", &[(422, &["patient.invalid", "patient.exists"])]),
    ("list_patients", &[]),
    ("get_patient", &[]),
    ("delete_patient", &[ADMIN]),
    (
        "create_trial",
        &[
            (400, &["upload.malformed"]),
            (403, &["quota.storage"]),
            (409, &["conflict"]),
            (413, &["upload.too_large"]),
            (
                422,
                &[
                    "upload.idempotency_key", "upload.unknown_part", "upload.duplicate_part", "upload.missing_part", "metadata.invalid",
                    "pressure.parse", "pressure.empty", "markers.parse", "markers.missing", "markers.units", "markers.empty", "grf.parse",
                ],
            ),
            (429, &["quota.uploads_per_day"]),
            (503, &["upload.busy"]),
        ],
    ),
    ("list_trials", &[]),
    ("get_trial", &[]),
    ("get_pressure_analysis", &[(409, &["result.pending", "result.failed"])]),
    ("get_pressure", &[]),
    ("get_kinematics", &[(409, RESULT)]),
    ("get_job", &[]),
    ("cancel_job", &[]),
    ("create_key", &[ADMIN, (422, &["key.invalid"])]),
    ("list_keys", &[ADMIN]),
    ("revoke_key", &[ADMIN]),
    ("list_audit", &[ADMIN]),
    ("compare", &[(409, &["cohort.no_data"]), (422, &["cohort.invalid"])]),
    ("create_insole_study", &[(409, &["cohort.no_data"]), (422, &["cohort.invalid", "prediction.invalid"])]),
    ("get_insole_study", &[(409, &["result.pending", "result.failed"])]),
    ("create_prediction", &[(409, &["result.pending", "result.failed", "result.not_requested", "kinematics.outdated"]), (422, &["prediction.invalid"])]),
    ("get_trial_predictions", &[(409, RESULT)]),
    ("get_patient_predictions", &[(409, &["result.not_requested"])]),
    ("create_recommendation", &[(409, &["recommendation.no_usable_trials"]), (422, &["recommendation.invalid"])]),
    ("get_recommendation", &[(409, RESULT)]),
    ("healthz", &[]),
    ("readyz", &[(500, &["internal"]), (503, &["store.unavailable"])]),
    ("metrics", &[]),
    ("get_calibration", &[(404, &["calibration.none"])]),
    ("re_estimate", &[(409, &["estimate.no_markers"])]),
    ("get_trial_fhir", &[]),
    ("get_patient_fhir", &[]),
    ("get_report", &[]),
    ("attach_model", &[(422, &["model.invalid"])]),
    ("get_model", &[(404, &["model.none"])]),
    ("detach_model", &[(404, &["model.none"])]),
];

fn reason(status: u16) -> &'static str {
    match status {
        400 => "Bad Request",
        401 => "Unauthorized",
        403 => "Forbidden",
        404 => "Not Found",
        405 => "Method Not Allowed",
        409 => "Conflict",
        413 => "Payload Too Large",
        415 => "Unsupported Media Type",
        422 => "Unprocessable Entity",
        429 => "Too Many Requests",
        500 => "Internal Server Error",
        503 => "Service Unavailable",
        507 => "Insufficient Storage",
        _ => "Error",
    }
}

fn meaning(code: &str) -> &'static str {
    PROBLEM_CODES.iter().find(|(c, _)| *c == code).map(|(_, m)| *m).unwrap_or("")
}

/// The problem answers of one operation: status -> codes.
fn problem_statuses(op: &Value, own: &[(u16, &[&'static str])]) -> std::collections::BTreeMap<u16, Vec<&'static str>> {
    let mut out: std::collections::BTreeMap<u16, Vec<&'static str>> = Default::default();
    let mut add = |status: u16, code: &'static str| {
        let codes = out.entry(status).or_default();
        if !codes.contains(&code) {
            codes.push(code);
        }
    };
    let authenticated = op.get("security").and_then(Value::as_array).is_some_and(|s| !s.is_empty());
    let params = op.get("parameters").and_then(Value::as_array).cloned().unwrap_or_default();
    let in_ = |w: &str| params.iter().any(|p| p.get("in").and_then(Value::as_str) == Some(w));
    let json_body = op.pointer("/requestBody/content/application~1json").is_some();
    if authenticated {
        add(401, "auth.required");
        add(429, "rate_limited");
        add(500, "internal");
        add(503, "store.unavailable");
        add(507, "store.full");
    }
    if in_("path") {
        add(404, "not_found");
    }
    if json_body {
        add(400, "body.unreadable");
        add(413, "body.too_large");
        add(415, "body.content_type");
        add(422, "body.invalid");
    }
    if in_("query") {
        add(422, "query.invalid");
    }
    for (status, codes) in own {
        for c in *codes {
            add(*status, c);
        }
    }
    out
}

fn problem_response(status: u16, codes: &[&str]) -> Value {
    let list: Vec<String> = codes.iter().map(|c| format!("`{c}` ({})", meaning(c).split_once(": ").map_or("", |(_, m)| m))).collect();
    let mut r = json!({
        "description": format!("{}. Problem codes: {}.", reason(status), list.join("; ")),
        "content": {"application/problem+json": {"schema": {"$ref": "#/components/schemas/Problem"}}},
    });
    let mut headers = Map::new();
    if status == 401 {
        headers.insert(
            "WWW-Authenticate".into(),
            json!({"description": "`Bearer`", "required": true, "schema": {"type": "string"}}),
        );
    }
    if status == 429 || status == 503 {
        headers.insert(
            "Retry-After".into(),
            json!({"description": "Seconds to wait before retrying", "required": true, "schema": {"type": "integer", "minimum": 0}}),
        );
    }
    if !headers.is_empty() {
        r["headers"] = Value::Object(headers);
    }
    r
}

/// Amend the document (as JSON).
pub fn apply(doc: &mut Value) {
    let paths = doc.get_mut("paths").and_then(Value::as_object_mut).expect("paths");
    for (_path, item) in paths.iter_mut() {
        for (_method, op) in item.as_object_mut().expect("path item").iter_mut() {
            let Some(id) = op.get("operationId").and_then(Value::as_str).map(str::to_string) else { continue };
            let own = OWN.iter().find(|(o, _)| *o == id).map(|(_, s)| *s).unwrap_or(&[]);
            let statuses = problem_statuses(op, own);
            let responses = op.get_mut("responses").and_then(Value::as_object_mut).expect("responses");
            for (status, codes) in &statuses {
                responses.insert(status.to_string(), problem_response(*status, codes));
            }
            amend_operation(&id, op);
        }
    }
    // The problem codes, listed in the schema a client reads them from.
    let codes: Vec<String> = PROBLEM_CODES.iter().map(|(c, m)| format!("`{c}` ({m})")).collect();
    if let Some(code) = doc.pointer_mut("/components/schemas/Problem/properties/code") {
        code["description"] = json!(format!(
            "Stable machine code. One of: {}. A client should treat an unknown code by its HTTP status.",
            codes.join("; ")
        ));
        code["examples"] = json!(["not_found", "pressure.parse", "result.pending"]);
    }
    // The upload takes no part but these (`upload.unknown_part`).
    if let Some(upload) = doc.pointer_mut("/components/schemas/TrialUpload") {
        upload["additionalProperties"] = json!(false);
    }
    let job_codes: Vec<String> = JOB_ERROR_CODES.iter().map(|c| format!("`{c}`")).collect();
    if let Some(code) = doc.pointer_mut("/components/schemas/JobErrorOut/properties/code") {
        code["description"] = json!(format!("Stable machine code. One of: {}.", job_codes.join(", ")));
    }
}

fn param_mut<'a>(op: &'a mut Value, name: &str) -> Option<&'a mut Value> {
    op.get_mut("parameters")?.as_array_mut()?.iter_mut().find(|p| p.get("name").and_then(Value::as_str) == Some(name))
}

/// What the attributes cannot say: downloads' media types, bounds.
fn amend_operation(id: &str, op: &mut Value) {
    match id {
        "get_kinematics" => {
            if let Some(p) = param_mut(op, "format") {
                p["schema"] = json!({"type": "string", "enum": ["json", "mot", "csv"], "default": "json"});
            }
            let r = &mut op["responses"]["200"];
            r["content"]["text/plain"] = json!({"schema": {"type": "string", "description": "OpenSim motion (.mot, inDegrees=yes)"}});
            r["content"]["text/csv"] = json!({"schema": {"type": "string"}});
            r["headers"] = json!({"Content-Disposition": {"description": "`attachment` for the .mot and CSV downloads", "schema": {"type": "string"}}});
        }
        "get_insole_study" => {
            if let Some(p) = param_mut(op, "format") {
                p["schema"] = json!({"type": "string", "enum": ["json", "csv"], "default": "json"});
            }
            let r = &mut op["responses"]["200"];
            r["content"]["text/csv"] = json!({"schema": {"type": "string"}});
            r["headers"] = json!({"Content-Disposition": {"description": "`attachment` for the CSV download", "schema": {"type": "string"}}});
        }
        "get_pressure" => {
            if let Some(p) = param_mut(op, "format") {
                p["schema"] = json!({"type": "string", "enum": ["json", "binary"], "default": "json"});
            }
            let r = &mut op["responses"]["200"];
            r["content"]["application/octet-stream"] = json!({"schema": {"type": "string", "format": "binary"}});
        }
        "create_trial" => {
            if let Some(p) = param_mut(op, "Idempotency-Key") {
                // What the server takes: 1 to 200 visible ASCII characters
                // (spaces inside; HTTP strips them at the ends).
                p["schema"] = json!({"type": "string", "minLength": 1, "maxLength": 200, "pattern": "^[!-~]([ -~]*[!-~])?$"});
            }
            if let Some(c) = op.pointer_mut("/requestBody/content/multipart~1form-data") {
                c["encoding"] = json!({
                    "pressure": {"contentType": "application/octet-stream"},
                    "markers": {"contentType": "application/octet-stream"},
                    "grf": {"contentType": "application/octet-stream"},
                });
            }
        }
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_operation_is_classified_and_every_code_has_a_meaning() {
        let doc = super::super::openapi::document();
        let mut ids = Vec::new();
        for (_p, item) in doc["paths"].as_object().unwrap() {
            for (_m, op) in item.as_object().unwrap() {
                ids.push(op["operationId"].as_str().unwrap().to_string());
            }
        }
        for id in &ids {
            assert!(OWN.iter().any(|(o, _)| o == id), "{id} is not in contract::OWN");
        }
        for (_, own) in OWN {
            for (_, codes) in *own {
                for c in *codes {
                    assert!(!meaning(c).is_empty(), "{c} is not in PROBLEM_CODES");
                }
            }
        }
    }
}
