//! Cohort comparisons over HTTP, on SQLite and Postgres: several patients
//! and conditions whose kinematics results carry known condition effects.
#![cfg(feature = "service")]

mod common;
use common::{footscan_walk, problem, Backend, TestApp};
use reqwest::multipart::{Form, Part};
use serde_json::{json, Value};

/// Upload a trial (ingest runs) and store a kinematics result for it whose
/// phase means are `base + effect` (what an `estimate` job stores).
async fn trial_with_kinematics(app: &TestApp, pid: &str, side: &str, condition: &str, value: f64) {
    let f = Form::new().part("pressure", Part::bytes(footscan_walk())).text("metadata", json!({"side": side, "condition": condition}).to_string());
    let r = app.client.post(app.url(&format!("/v1/patients/{pid}/trials"))).bearer_auth(&app.admin_key).multipart(f).send().await.unwrap();
    assert_eq!(r.status(), 202);
    let v: Value = r.json().await.unwrap();
    let tid = v["trial"]["id"].as_str().unwrap();
    // A job of the trial stores the result, as an `estimate` job would.
    let job = app.db.enqueue(&app.clinic_id, Some(tid), podokin::store::JobKind::Diagnostic, &json!({}), 1).await.unwrap();
    app.drain().await;
    let mut phases = serde_json::Map::new();
    for (k, ph) in ["P1", "P2", "P3", "P4"].iter().enumerate() {
        phases.insert(ph.to_string(), json!(value + k as f64 * 0.1));
    }
    let content = json!({"outcomes": {"phase_means_deg": {"midfoot_forefoot": {"transverse": phases, "sagittal": {"P1": value * 0.5, "P2": 1.0, "P3": 1.0, "P4": 1.0}}}}});
    sqlx::query("UPDATE result SET kind = 'kinematics', content = $1 WHERE job_id = $2")
        .bind(content.to_string())
        .bind(&job)
        .execute(&app.db.pool)
        .await
        .unwrap();
}

async fn cohort_compares_conditions(b: Backend) {
    let app = TestApp::spawn(b).await;
    let r = app.client.post(app.url("/v1/cohort/comparisons")).bearer_auth(&app.admin_key).json(&json!({})).send().await.unwrap();
    problem(r, 409, "cohort.no_data").await;
    let mut jitter_sum = 0.0;
    let mut pairs = 0.0;
    for s in 0..5 {
        let pid = app.patient(&app.admin_key, &format!("C-{s}")).await;
        let subject = (s as f64 * 1.3).sin() * 2.0;
        for (side, so) in [("L", 0.0), ("R", 0.3)] {
            for (t, noise) in [0.1, -0.2].iter().enumerate() {
                let jitter = noise * (1.0 + t as f64 + s as f64 * 0.1);
                jitter_sum += jitter;
                pairs += 1.0;
                trial_with_kinematics(&app, &pid, side, "barefoot", -3.0 + subject + so + jitter).await;
                trial_with_kinematics(&app, &pid, side, "insole_b50_t3", -5.0 + subject + so - jitter).await;
            }
        }
    }
    app.drain().await;
    let r = app.client.post(app.url("/v1/cohort/comparisons")).bearer_auth(&app.admin_key).json(&json!({"reference": "barefoot"})).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let v: Value = r.json().await.unwrap();
    assert_eq!(v["trials"], 40);
    let cells = v["comparison"]["cells"].as_array().unwrap();
    assert_eq!(cells.len(), 8, "4 transverse + 4 sagittal phases");
    let p2 = cells.iter().find(|c| c["plane"] == "transverse" && c["phase"] == "P2").unwrap();
    let e = &p2["effects"][0];
    assert_eq!(e["condition"], "insole_b50_t3");
    // Balanced design: the fixed effect is the mean paired difference, -2 - 2 mean(jitter).
    let expected = -2.0 - 2.0 * jitter_sum / pairs;
    assert!((e["estimate_deg"].as_f64().unwrap() - expected).abs() < 1e-6, "{e} vs {expected}");
    assert!(e["ci95_deg"][0].as_f64().unwrap() < e["estimate_deg"].as_f64().unwrap());
    assert_eq!(e["significant"], true);
    // The sagittal P2-P4 values are the same in both conditions: zero variance, reported, not NaN.
    let flat = cells.iter().find(|c| c["plane"] == "sagittal" && c["phase"] == "P3").unwrap();
    assert!(flat["error"].is_string(), "{flat}");
    assert!(!v.to_string().contains("NaN"));
    assert_eq!(v["groups"].as_array().unwrap().len(), 5);
    assert!(v["groups"][0]["arch_types"].as_array().unwrap().len() >= 1);
    // Another clinic sees none of it.
    let (_c, other) = app.db.create_clinic("other").await.unwrap();
    let r = app.client.post(app.url("/v1/cohort/comparisons")).bearer_auth(&other).json(&json!({})).send().await.unwrap();
    problem(r, 409, "cohort.no_data").await;
    let r = app.client.post(app.url("/v1/cohort/comparisons")).bearer_auth(&app.admin_key).json(&json!({"method": "bayes"})).send().await.unwrap();
    let p = problem(r, 422, "cohort.invalid").await;
    assert_eq!(p["field"], "method");
    app.stop().await;
}

both_backends!(cohort_compares_conditions);
