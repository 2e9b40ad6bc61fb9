//! API over HTTP, on SQLite and Postgres: auth, clinic isolation, patients,
//! keys, audit, health, OpenAPI.
#![cfg(feature = "service")]

mod common;
use common::{problem, Backend, TestApp};
use serde_json::json;

async fn auth_required(b: Backend) {
    let app = TestApp::spawn(b).await;
    let r = app.client.get(app.url("/v1/patients")).send().await.unwrap();
    let v = problem(r, 401, "auth.required").await;
    assert!(v["detail"].as_str().unwrap().contains("Bearer"));
    let r = app.client.get(app.url("/v1/patients")).bearer_auth("pdk_not_a_key").send().await.unwrap();
    problem(r, 401, "auth.required").await;
    let r = app.client.get(app.url("/v1/patients")).bearer_auth(&app.admin_key).send().await.unwrap();
    assert_eq!(r.status(), 200);
    app.stop().await;
}

async fn clinics_are_isolated(b: Backend) {
    let app = TestApp::spawn(b).await;
    let (_other_clinic, other_key) = app.db.create_clinic("Other clinic").await.unwrap();
    let pid = app.patient(&app.admin_key, "P-001").await;
    // The other clinic sees nothing of it: 404, not 403.
    let r = app.client.get(app.url(&format!("/v1/patients/{pid}"))).bearer_auth(&other_key).send().await.unwrap();
    problem(r, 404, "not_found").await;
    let r = app.client.get(app.url("/v1/patients")).bearer_auth(&other_key).send().await.unwrap();
    assert_eq!(r.json::<serde_json::Value>().await.unwrap(), json!([]));
    let r = app.client.get(app.url(&format!("/v1/patients/{pid}/trials"))).bearer_auth(&other_key).send().await.unwrap();
    problem(r, 404, "not_found").await;
    let r = app.client.delete(app.url(&format!("/v1/patients/{pid}"))).bearer_auth(&other_key).send().await.unwrap();
    problem(r, 404, "not_found").await;
    // Its own clinic does.
    let r = app.client.get(app.url(&format!("/v1/patients/{pid}"))).bearer_auth(&app.admin_key).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let v: serde_json::Value = r.json().await.unwrap();
    assert_eq!(v["external_ref"], "P-001");
    assert_eq!(v["trials"], json!([]));
    app.stop().await;
}

async fn patient_validation(b: Backend) {
    let app = TestApp::spawn(b).await;
    let post = |body: serde_json::Value| app.client.post(app.url("/v1/patients")).bearer_auth(&app.admin_key).json(&body).send();
    let v = problem(post(json!({"body_mass_kg": 70})).await.unwrap(), 422, "body.invalid").await;
    assert_eq!(v["field"], "external_ref");
    let v = problem(post(json!({"external_ref": "A", "body_mass_kg": -3})).await.unwrap(), 422, "patient.invalid").await;
    assert_eq!(v["field"], "body_mass_kg");
    let v = problem(post(json!({"external_ref": "A", "body_mass_kg": 70, "name": "Jane Doe"})).await.unwrap(), 422, "body.invalid").await;
    assert_eq!(v["field"], "name");
    assert!(!v.to_string().contains("Jane"), "a problem body must not echo values: {v}");
    let v = problem(post(json!({"external_ref": "A", "body_mass_kg": "heavy"})).await.unwrap(), 422, "body.invalid").await;
    assert!(!v.to_string().contains("heavy"));
    let v = problem(post(json!({"external_ref": "A", "body_mass_kg": 70, "sex": "x"})).await.unwrap(), 422, "patient.invalid").await;
    assert_eq!(v["field"], "sex");
    let r = app.client.post(app.url("/v1/patients")).bearer_auth(&app.admin_key).body("{").header("content-type", "application/json").send().await.unwrap();
    problem(r, 422, "body.invalid").await;
    let r = app.client.post(app.url("/v1/patients")).bearer_auth(&app.admin_key).body("{}").send().await.unwrap();
    problem(r, 415, "body.content_type").await;
    assert_eq!(app.count("patient").await, 0, "nothing stored by rejected requests");
    app.patient(&app.admin_key, "A").await;
    let v = problem(post(json!({"external_ref": "A", "body_mass_kg": 70})).await.unwrap(), 422, "patient.exists").await;
    assert_eq!(v["field"], "external_ref");
    assert_eq!(app.count("patient").await, 1);
    app.stop().await;
}

async fn keys_roles_and_audit(b: Backend) {
    let app = TestApp::spawn(b).await;
    let r = app.client.post(app.url("/v1/keys")).bearer_auth(&app.admin_key).json(&json!({"role": "uploader", "label": "plate PC"})).send().await.unwrap();
    assert_eq!(r.status(), 201);
    let k: serde_json::Value = r.json().await.unwrap();
    let uploader = k["key"].as_str().unwrap().to_string();
    let pid = app.patient(&uploader, "U-1").await;
    // Uploaders cannot manage keys, read the audit log or erase patients.
    let r = app.client.get(app.url("/v1/audit")).bearer_auth(&uploader).send().await.unwrap();
    problem(r, 403, "auth.admin_required").await;
    let r = app.client.post(app.url("/v1/keys")).bearer_auth(&uploader).json(&json!({"role": "uploader", "label": "x"})).send().await.unwrap();
    problem(r, 403, "auth.admin_required").await;
    let r = app.client.delete(app.url(&format!("/v1/patients/{pid}"))).bearer_auth(&uploader).send().await.unwrap();
    problem(r, 403, "auth.admin_required").await;
    // The audit log names the key and the patient, never patient fields.
    let r = app.client.get(app.url("/v1/audit")).bearer_auth(&app.admin_key).send().await.unwrap();
    let audit: serde_json::Value = r.json().await.unwrap();
    let create = audit.as_array().unwrap().iter().find(|e| e["action"] == "patient.create").expect("audit entry");
    assert_eq!(create["patient_id"], pid.as_str());
    assert_eq!(create["key_id"], k["id"]);
    assert!(!audit.to_string().contains("U-1"));
    // Revoked keys stop working.
    let id = k["id"].as_str().unwrap();
    let r = app.client.delete(app.url(&format!("/v1/keys/{id}"))).bearer_auth(&app.admin_key).send().await.unwrap();
    assert_eq!(r.status(), 204);
    let r = app.client.get(app.url("/v1/patients")).bearer_auth(&uploader).send().await.unwrap();
    problem(r, 401, "auth.required").await;
    // Erasure removes the patient with its trials, files, jobs and results.
    let form = reqwest::multipart::Form::new()
        .part("pressure", reqwest::multipart::Part::bytes(common::footscan_walk()))
        .text("metadata", json!({"side": "R"}).to_string());
    let r = app.client.post(app.url(&format!("/v1/patients/{pid}/trials"))).bearer_auth(&app.admin_key).multipart(form).send().await.unwrap();
    assert_eq!(r.status(), 202);
    app.drain().await;
    assert_eq!(app.count("result").await, 1);
    let r = app.client.delete(app.url(&format!("/v1/patients/{pid}"))).bearer_auth(&app.admin_key).send().await.unwrap();
    assert_eq!(r.status(), 204);
    for table in ["patient", "trial", "trial_file", "job", "result"] {
        assert_eq!(app.count(table).await, 0, "{table} erased");
    }
    app.stop().await;
}

async fn health_metrics_openapi(b: Backend) {
    let app = TestApp::spawn(b).await;
    assert_eq!(app.client.get(app.url("/healthz")).send().await.unwrap().status(), 200);
    let r = app.client.get(app.url("/readyz")).send().await.unwrap();
    assert_eq!(r.status(), 200);
    assert!(r.headers().get("x-request-id").is_some());
    assert_eq!(r.headers().get("x-content-type-options").unwrap(), "nosniff");
    let m = app.client.get(app.url("/metrics")).send().await.unwrap().text().await.unwrap();
    assert!(m.contains("podokin_http_request_duration_seconds_count{method=\"GET\",route=\"/readyz\",status=\"200\"}"), "{m}");
    assert!(m.contains("podokin_queue_depth{state=\"queued\"} 0"));
    let doc: serde_json::Value = app.client.get(app.url("/openapi.json")).send().await.unwrap().json().await.unwrap();
    assert!(doc["paths"]["/v1/patients/{id}/trials"]["post"].is_object());
    assert_eq!(doc, podokin::api::openapi_document(), "the served /openapi.json is the committed document's source");
    let docs = app.client.get(app.url("/docs/")).send().await.unwrap();
    assert_eq!(docs.status(), 200);
    assert!(docs.text().await.unwrap().contains("swagger"));
    let r = app.client.get(app.url("/no/such/page")).send().await.unwrap();
    problem(r, 404, "not_found").await;
    app.stop().await;
}

both_backends!(auth_required, clinics_are_isolated, patient_validation, keys_roles_and_audit, health_metrics_openapi);

/// The committed OpenAPI document equals the served one
/// (regenerate: `cargo run -- openapi > openapi/openapi.json`).
#[test]
fn committed_openapi_is_current() {
    let current = podokin::api::openapi_document_pretty();
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/openapi/openapi.json");
    if std::env::var("PODOKIN_UPDATE_OPENAPI").is_ok_and(|v| v == "1") {
        std::fs::write(path, format!("{current}\n")).unwrap();
    }
    let committed = std::fs::read_to_string(path).unwrap_or_default();
    assert_eq!(committed.trim_end(), current.trim_end(), "openapi/openapi.json is stale: run `cargo run -- openapi > openapi/openapi.json`");
}
