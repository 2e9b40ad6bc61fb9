//! Results into the hospital record over HTTP (issue 19 item 2), on SQLite
//! and Postgres: `GET /v1/trials/{id}/fhir` and `GET
//! /v1/patients/{id}/fhir` answer `application/fhir+json` Bundles whose
//! values are the stored results' own, and every bundle the test fetches
//! is validated by an independent FHIR R4 validator (fhir.resources 6.1.0
//! in its own venv, `tests/python/ensure_fhir_venv.sh`, run by
//! `tests/python/validate_fhir.py`; `$PODOKIN_FHIR_PYTHON` names its
//! python; `PODOKIN_SKIP_PYTHON=1` skips the validation and says so). An
//! unknown trial and another clinic's trial and patient are 404s.
//!
//! The trial's printable report (`GET /v1/trials/{id}/report`, HTML) is
//! checked here for its sections and values; its printing is tested in the
//! e2e suite (tests/e2e/pages.test.mjs).
//!
//! With insoles (optimised builds only: the stance simulations take minutes
//! in a debug build): a prediction of two insoles and a one-point
//! recommendation join the bundles.
#![cfg(feature = "service")]

mod common;
use common::{footscan_walk, problem, short_synthetic_trial, Backend, TempDir, TestApp};
use reqwest::multipart::{Form, Part};
use serde_json::{json, Value};

async fn upload(app: &TestApp, pid: &str, f: Form) -> String {
    let r = app.client.post(app.url(&format!("/v1/patients/{pid}/trials"))).bearer_auth(&app.admin_key).multipart(f).send().await.unwrap();
    assert_eq!(r.status(), 202, "{}", r.text().await.unwrap());
    r.json::<Value>().await.unwrap()["trial"]["id"].as_str().unwrap().to_string()
}

async fn get_json(app: &TestApp, path: &str) -> Value {
    let r = app.client.get(app.url(path)).bearer_auth(&app.admin_key).send().await.unwrap();
    assert_eq!(r.status(), 200, "{path}");
    r.json().await.unwrap()
}

/// A bundle, checked for its media type.
async fn bundle(app: &TestApp, key: &str, path: &str) -> Value {
    let r = app.client.get(app.url(path)).bearer_auth(key).send().await.unwrap();
    assert_eq!(r.status(), 200, "{path}");
    assert_eq!(r.headers()["content-type"], "application/fhir+json", "{path}");
    r.json().await.unwrap()
}

fn resources<'a>(b: &'a Value, kind: &str) -> Vec<&'a Value> {
    b["entry"].as_array().unwrap().iter().map(|e| &e["resource"]).filter(|r| r["resourceType"] == kind).collect()
}

/// The Observations whose podokin code is `code`.
fn observations<'a>(b: &'a Value, code: &str) -> Vec<&'a Value> {
    resources(b, "Observation").into_iter().filter(|o| o["code"]["coding"][0]["code"] == code).collect()
}

fn component(o: &Value, code: &str) -> f64 {
    let c = o["component"].as_array().unwrap().iter().find(|c| c["code"]["coding"][0]["code"] == code);
    c.unwrap_or_else(|| panic!("no component {code} in {o}"))["valueQuantity"]["value"].as_f64().unwrap()
}

/// Every bundle through the independent validator.
fn validate(bundles: &[Value]) {
    if std::env::var("PODOKIN_SKIP_PYTHON").is_ok_and(|v| v == "1") {
        eprintln!("PODOKIN_SKIP_PYTHON=1: the FHIR bundles were NOT validated");
        return;
    }
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let python = std::env::var("PODOKIN_FHIR_PYTHON").unwrap_or_else(|_| {
        let out = std::process::Command::new("bash").arg(root.join("tests/python/ensure_fhir_venv.sh")).output().expect("bash");
        assert!(out.status.success(), "ensure_fhir_venv.sh failed: {}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8(out.stdout).unwrap().trim().to_string()
    });
    let dir = TempDir::new("fhir");
    let mut args = vec![root.join("tests/python/validate_fhir.py").display().to_string()];
    for (i, b) in bundles.iter().enumerate() {
        let p = dir.0.join(format!("bundle{i}.json"));
        std::fs::write(&p, serde_json::to_vec(b).unwrap()).unwrap();
        // PODOKIN_FHIR_OUT=DIR keeps a copy to read (docs/fhir.md's example)
        if let Ok(out) = std::env::var("PODOKIN_FHIR_OUT") {
            std::fs::write(std::path::Path::new(&out).join(format!("bundle{i}.json")), serde_json::to_vec_pretty(b).unwrap()).unwrap();
        }
        args.push(p.display().to_string());
    }
    let out = std::process::Command::new(&python).args(&args).output().expect("the FHIR validator's python");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "FHIR validation failed:\n{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(stdout.lines().filter(|l| l.contains("\"valid\": true")).count(), bundles.len(), "{stdout}");
}

async fn fhir_bundles(b: Backend, with_insoles: bool) {
    let app = TestApp::spawn(b).await;
    let pid = app.patient(&app.admin_key, "FHIR-REF-1").await;
    let dir = TempDir::new("fhir-trial");
    let tid = upload(&app, &pid, short_synthetic_trial(&dir.0, 5, podokin::recording::Side::R)).await;
    let bare = upload(&app, &pid, Form::new().part("pressure", Part::bytes(footscan_walk())).text("metadata", json!({"side": "L", "condition": "shoe"}).to_string())).await;
    let mut fetched = Vec::new();

    // Before the ingest ran: the trial is registered, nothing observed yet.
    let early = bundle(&app, &app.admin_key, &format!("/v1/trials/{tid}/fhir")).await;
    assert_eq!(resources(&early, "DiagnosticReport")[0]["status"], "registered");
    assert!(observations(&early, "peak-vertical-force").is_empty());
    fetched.push(early);
    assert_eq!(app.drain().await, 3, "two ingests, one estimate");

    let tb = bundle(&app, &app.admin_key, &format!("/v1/trials/{tid}/fhir")).await;
    assert_eq!(tb["resourceType"], "Bundle");
    assert_eq!(tb["type"], "collection");
    let patient = resources(&tb, "Patient");
    assert_eq!(patient.len(), 1);
    assert_eq!(patient[0]["identifier"][0]["value"], "FHIR-REF-1");
    let weight = resources(&tb, "Observation").into_iter().find(|o| o["code"]["coding"][0]["system"] == "http://loinc.org").expect("body weight");
    assert_eq!(weight["code"]["coding"][0]["code"], "29463-7");
    assert_eq!(weight["valueQuantity"]["code"], "kg");
    let report = resources(&tb, "DiagnosticReport");
    assert_eq!(report.len(), 1);
    assert_eq!(report[0]["status"], "final");

    // The values are the stored results' own.
    let analysis = get_json(&app, &format!("/v1/trials/{tid}/pressure-analysis")).await;
    let peak = observations(&tb, "peak-vertical-force")[0]["valueQuantity"]["value"].as_f64().unwrap();
    assert!((peak - analysis["chosen_stance"]["peak_force_n"].as_f64().unwrap()).abs() <= 0.05 + 1e-9, "{peak}");
    let zones = observations(&tb, "regional-peak-pressure")[0]["component"].as_array().unwrap().len();
    assert_eq!(zones, analysis["zones"].as_array().unwrap().len());
    let kin = get_json(&app, &format!("/v1/trials/{tid}/kinematics")).await;
    // The ligament elongation travels with the kinematics on both stores
    // (its values are checked against the served pose in tests/api_estimate.rs).
    let ligs = kin["ligaments"]["ligaments"].as_array().expect("ligaments in the kinematics");
    assert_eq!(ligs.len(), 36);
    assert!(ligs.iter().all(|l| l["curve_pct"].as_array().map(Vec::len) == Some(101) && l["peak_pct"].as_f64().is_some_and(f64::is_finite)));
    for joint in ["tibia_calcaneus", "calcaneus_midfoot", "midfoot_forefoot"] {
        let o = observations(&tb, &format!("joint-kinematics-{joint}"));
        assert_eq!(o.len(), 1, "{joint}");
        assert_eq!(o[0]["component"].as_array().unwrap().len(), 15, "3 planes x (range of motion + P1..P4)");
        assert!(o[0]["method"]["text"].as_str().unwrap().contains("uncalibrated"));
        let stored = kin["outcomes"]["phase_means_deg"][joint]["sagittal"]["P2"].as_f64().unwrap();
        assert!((component(o[0], "sagittal-mean-P2") - stored).abs() <= 0.005 + 1e-9, "{joint}");
        let curve: Vec<f64> = serde_json::from_value(kin["outcomes"]["joint_angles_deg"][joint]["coronal"].clone()).unwrap();
        let rom = curve.iter().cloned().fold(f64::MIN, f64::max) - curve.iter().cloned().fold(f64::MAX, f64::min);
        assert!((component(o[0], "coronal-range-of-motion") - rom).abs() <= 0.005 + 1e-9, "{joint}");
    }
    fetched.push(tb);
    // The pressure-only trial: pressure Observations, no kinematics.
    let bb = bundle(&app, &app.admin_key, &format!("/v1/trials/{bare}/fhir")).await;
    assert_eq!(observations(&bb, "peak-vertical-force").len(), 1);
    assert!(observations(&bb, "joint-kinematics-midfoot_forefoot").is_empty());
    fetched.push(bb);

    if with_insoles {
        let r = app.client.post(app.url(&format!("/v1/trials/{tid}/insole-predictions"))).bearer_auth(&app.admin_key)
            .json(&json!({"insoles": [{"bending": 30, "torsion": 3}, {"bending": 60, "torsion": 1}]})).send().await.unwrap();
        assert_eq!(r.status(), 202, "{}", r.text().await.unwrap());
        let target = json!({"constraints": [{"joint": "midfoot_forefoot", "plane": "transverse", "phases": ["P2", "P3"], "kind": "at_least", "value_deg": 0}]});
        let r = app.client.post(app.url(&format!("/v1/patients/{pid}/insole-recommendation"))).bearer_auth(&app.admin_key)
            .json(&json!({"target": target, "options": {"grid": [{"bending": 30, "torsion": 3}], "max_refinement_points": 0}})).send().await.unwrap();
        assert_eq!(r.status(), 202, "{}", r.text().await.unwrap());
        assert_eq!(app.drain().await, 2, "predict, recommend");
        let tb = bundle(&app, &app.admin_key, &format!("/v1/trials/{tid}/fhir")).await;
        let predicted = observations(&tb, "insole-prediction");
        assert_eq!(predicted.len(), 2);
        assert_eq!(component(predicted[1], "insole-bending-stiffness"), 60.0);
        assert_eq!(predicted[0]["component"].as_array().unwrap().len(), 2 + 3 * 3 * 4, "stiffnesses + joint x plane x phase");
        let stored = get_json(&app, &format!("/v1/trials/{tid}/insole-predictions")).await;
        let d = stored["insoles"][0]["differences"]["midfoot_forefoot"]["sagittal"]["P2"].as_f64().unwrap();
        assert!((component(predicted[0], "difference-midfoot_forefoot-sagittal-P2") - d).abs() <= 0.005 + 1e-9);
        fetched.push(tb);
    }

    // The printable report of the same trial: every section, the stored values.
    let r = app.client.get(app.url(&format!("/v1/trials/{tid}/report"))).bearer_auth(&app.admin_key).send().await.unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(r.headers()["content-type"], "text/html; charset=utf-8");
    let html = r.text().await.unwrap();
    if let Ok(out) = std::env::var("PODOKIN_FHIR_OUT") {
        std::fs::write(std::path::Path::new(&out).join("report.html"), &html).unwrap();
    }
    for id in ["patient", "pressure", "force", "arch", "kinematics", "insoles", "calibration"] {
        assert!(html.contains(&format!("<section id=\"{id}\">")), "report section {id}");
    }
    assert!(html.contains("FHIR-REF-1") && html.contains(concat!("podokin ", env!("CARGO_PKG_VERSION"))));
    assert!(html.contains("Uncalibrated") && html.contains("One estimated trial"));
    assert_eq!(html.matches("<div class=\"chart\">").count(), 9, "3 joints x 3 planes");
    assert!(html.contains(&format!("Peak {:.0} N", analysis["chosen_stance"]["peak_force_n"].as_f64().unwrap())), "force caption");
    assert_eq!(html.contains("No insole prediction for this trial."), !with_insoles);
    let (_, foreign) = app.db.create_clinic("Report clinic").await.unwrap();
    problem(app.client.get(app.url(&format!("/v1/trials/{tid}/report"))).bearer_auth(&foreign).send().await.unwrap(), 404, "not_found").await;

    let pb = bundle(&app, &app.admin_key, &format!("/v1/patients/{pid}/fhir")).await;
    assert_eq!(resources(&pb, "DiagnosticReport").len(), 2);
    assert_eq!(resources(&pb, "Patient").len(), 1);
    assert_eq!(observations(&pb, "insole-recommendation").len(), usize::from(with_insoles));
    fetched.push(pb);

    // Unknown and foreign trials and patients: 404, as every lookup.
    problem(app.client.get(app.url("/v1/trials/00000000-0000-0000-0000-000000000000/fhir")).bearer_auth(&app.admin_key).send().await.unwrap(), 404, "not_found").await;
    let (_other, other_key) = app.db.create_clinic("Other clinic").await.unwrap();
    for path in [format!("/v1/trials/{tid}/fhir"), format!("/v1/patients/{pid}/fhir")] {
        problem(app.client.get(app.url(&path)).bearer_auth(&other_key).send().await.unwrap(), 404, "not_found").await;
    }
    validate(&fetched);
    app.stop().await;
}

async fn fhir_without_insoles(b: Backend) {
    fhir_bundles(b, false).await;
}

async fn fhir_with_insoles(b: Backend) {
    fhir_bundles(b, true).await;
}

mod sqlite {
    use super::*;
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn bundles_validate() {
        fhir_without_insoles(Backend::Sqlite).await;
    }
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    #[cfg_attr(debug_assertions, ignore = "needs an optimised build: cargo test --release --test api_fhir")]
    async fn bundles_with_insoles_validate() {
        fhir_with_insoles(Backend::Sqlite).await;
    }
}

mod postgres {
    use super::*;
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn bundles_validate() {
        fhir_without_insoles(Backend::Postgres).await;
    }
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    #[cfg_attr(debug_assertions, ignore = "needs an optimised build: cargo test --release --test api_fhir")]
    async fn bundles_with_insoles_validate() {
        fhir_with_insoles(Backend::Postgres).await;
    }
}
