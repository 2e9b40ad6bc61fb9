//! A patient's own model over HTTP, on SQLite and Postgres (issue 20 item
//! 5): attached from CT landmarks or as `.osim`, shown, replaced, detached;
//! bad models are 422s naming the field and store nothing; erasing the
//! patient erases its models. Optimised only: the attached model is used by
//! the patient's calibration, estimates and insole predictions (each result
//! names it, and the estimate differs from the built-in model's on the same
//! trial), and a calibration fitted with another model is not used.
#![cfg(feature = "service")]

mod common;
use common::{problem, Backend, TempDir, TestApp};
use podokin::model::landmarks::{build_from_landmarks, landmarks_of, BuildOptions};
use reqwest::multipart::{Form, Part};
use serde_json::{json, Value};

/// The built-in model's landmarks scaled by `factor` (a bigger foot).
fn scaled_landmarks(factor: f64) -> Value {
    let mut set = landmarks_of(&podokin::model::builtin()).unwrap();
    for p in set.bodies.values_mut().flat_map(|b| b.values_mut()) {
        *p = p.map(|v| v * factor);
    }
    serde_json::to_value(set).unwrap()
}

async fn put_model(app: &TestApp, pid: &str, body: &Value) -> reqwest::Response {
    app.client.put(app.url(&format!("/v1/patients/{pid}/model"))).bearer_auth(&app.admin_key).json(body).send().await.unwrap()
}

async fn get(app: &TestApp, path: &str) -> reqwest::Response {
    app.client.get(app.url(path)).bearer_auth(&app.admin_key).send().await.unwrap()
}

async fn attach_show_replace_detach(b: Backend) {
    let app = TestApp::spawn(b).await;
    let pid = app.patient(&app.admin_key, "MODEL-1").await;
    problem(get(&app, &format!("/v1/patients/{pid}/model")).await, 404, "model.none").await;
    let landmarks = scaled_landmarks(1.05);
    let r = put_model(&app, &pid, &json!({"landmarks": landmarks})).await;
    assert_eq!(r.status(), 201, "{}", r.text().await.unwrap());
    let attached: Value = r.json().await.unwrap();
    assert_eq!((attached["side"].as_str(), attached["source"].as_str()), (Some("R"), Some("landmarks")));
    for body in attached["report"]["bodies"].as_array().unwrap() {
        assert!((body["scale"].as_f64().unwrap() - 1.05).abs() < 1e-9, "{body}");
    }
    // What GET gives back is the model the builder makes of the same set.
    let shown: Value = get(&app, &format!("/v1/patients/{pid}/model")).await.json().await.unwrap();
    assert_eq!(shown["id"], attached["id"]);
    let (served, _) = podokin::model::import_osim(shown["osim"].as_str().unwrap()).unwrap();
    let builtin = podokin::model::builtin();
    let set = serde_json::from_value(landmarks).unwrap();
    let (local, _) = build_from_landmarks(&set, BuildOptions { reference: &builtin, masses: None }).unwrap();
    for (a, b) in served.markers().iter().zip(local.markers()) {
        assert!((a.position_in_body - b.position_in_body).norm() < 1e-9, "{}", a.name);
    }
    // An .osim upload replaces it; the first stays stored, detached.
    let r = put_model(&app, &pid, &json!({"osim": podokin::model::export_osim(&builtin)})).await;
    assert_eq!(r.status(), 201, "{}", r.text().await.unwrap());
    let second: Value = r.json().await.unwrap();
    assert_ne!(second["id"], attached["id"]);
    let shown: Value = get(&app, &format!("/v1/patients/{pid}/model")).await.json().await.unwrap();
    assert_eq!((shown["id"].clone(), shown["source"].clone()), (second["id"].clone(), json!("osim")));
    assert_eq!(app.count("patient_model").await, 2);
    // Another clinic sees nothing.
    let (_, other_key) = app.db.create_clinic("Other clinic").await.unwrap();
    let r = app.client.get(app.url(&format!("/v1/patients/{pid}/model"))).bearer_auth(&other_key).send().await.unwrap();
    problem(r, 404, "not_found").await;
    // Detach: 204, then none; a second detach is a 404.
    let del = || app.client.delete(app.url(&format!("/v1/patients/{pid}/model"))).bearer_auth(&app.admin_key).send();
    assert_eq!(del().await.unwrap().status(), 204);
    problem(get(&app, &format!("/v1/patients/{pid}/model")).await, 404, "model.none").await;
    problem(del().await.unwrap(), 404, "model.none").await;
    // Erasing the patient erases its models.
    let r = app.client.delete(app.url(&format!("/v1/patients/{pid}"))).bearer_auth(&app.admin_key).send().await.unwrap();
    assert_eq!(r.status(), 204);
    assert_eq!(app.count("patient_model").await, 0);
    app.stop().await;
}

#[tokio::test]
async fn attach_show_replace_detach_sqlite() {
    attach_show_replace_detach(Backend::Sqlite).await
}

#[tokio::test]
async fn attach_show_replace_detach_postgres() {
    attach_show_replace_detach(Backend::Postgres).await
}

async fn bad_models_store_nothing(b: Backend) {
    let app = TestApp::spawn(b).await;
    let pid = app.patient(&app.admin_key, "MODEL-BAD").await;
    let mut missing = scaled_landmarks(1.0);
    missing["bodies"]["toes"].as_object_mut().unwrap().remove("hallux_tip");
    let mut left_as_right = scaled_landmarks(1.0);
    for body in left_as_right["bodies"].as_object_mut().unwrap().values_mut() {
        for p in body.as_object_mut().unwrap().values_mut() {
            p[2] = json!(-p[2].as_f64().unwrap());
        }
    }
    let fixture = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/osim/unusual_axes.osim")).unwrap();
    let cases = [
        (json!({"landmarks": missing}), 422, "model.invalid", "landmarks.bodies.toes.hallux_tip"),
        (json!({"landmarks": left_as_right}), 422, "model.invalid", "landmarks"),
        (json!({"landmarks": scaled_landmarks(1.0), "osim": "<x/>"}), 422, "model.invalid", "landmarks"),
        (json!({}), 422, "model.invalid", "landmarks"),
        (json!({"osim": "<OpenSimDocument><Model"}), 422, "model.invalid", "osim"),
        (json!({"osim": fixture}), 422, "model.invalid", "osim"),
        (json!({"osim": podokin::model::export_osim(&podokin::model::builtin()), "masses": []}), 422, "model.invalid", "masses"),
        (json!({"landmarks": 5}), 422, "body.invalid", "landmarks"),
        (json!({"landmarks": scaled_landmarks(1.0), "unknown": 1}), 422, "body.invalid", "unknown"),
    ];
    for (body, status, code, field) in cases {
        let p = problem(put_model(&app, &pid, &body).await, status, code).await;
        assert_eq!(p["field"], field, "{p}");
    }
    let r = put_model(&app, "no-such-patient", &json!({"landmarks": scaled_landmarks(1.0)})).await;
    problem(r, 404, "not_found").await;
    assert_eq!(app.count("patient_model").await, 0, "nothing stored");
    app.stop().await;
}

#[tokio::test]
async fn bad_models_store_nothing_sqlite() {
    bad_models_store_nothing(Backend::Sqlite).await
}

#[tokio::test]
async fn bad_models_store_nothing_postgres() {
    bad_models_store_nothing(Backend::Postgres).await
}

fn read(dir: &std::path::Path, name: &str) -> Vec<u8> {
    std::fs::read(dir.join(name)).unwrap()
}

async fn upload(app: &TestApp, pid: &str, dir: &std::path::Path) -> String {
    let meta: Value = serde_json::from_slice(&read(dir, "metadata.json")).unwrap();
    let form = Form::new().part("pressure", Part::bytes(read(dir, "pressure.apd"))).part("markers", Part::bytes(read(dir, "markers.trc"))).text("metadata", meta.to_string());
    let r = app.client.post(app.url(&format!("/v1/patients/{pid}/trials"))).bearer_auth(&app.admin_key).multipart(form).send().await.unwrap();
    assert_eq!(r.status(), 202, "{}", r.text().await.unwrap());
    let v: Value = r.json().await.unwrap();
    v["trial"]["id"].as_str().unwrap().to_string()
}

async fn kinematics(app: &TestApp, tid: &str) -> Value {
    let r = get(app, &format!("/v1/trials/{tid}/kinematics")).await;
    assert_eq!(r.status(), 200);
    r.json().await.unwrap()
}

/// Mean |difference| of the foot coordinates (8 of 14) over the frames, deg.
fn mean_foot_difference(a: &Value, b: &Value) -> f64 {
    let (fa, fb) = (a["frames"].as_array().unwrap(), b["frames"].as_array().unwrap());
    assert_eq!(fa.len(), fb.len());
    let mut sum = 0.0;
    for (x, y) in fa.iter().zip(fb) {
        for c in 6..14 {
            sum += (x["q"][c].as_f64().unwrap() - y["q"][c].as_f64().unwrap()).abs().to_degrees();
        }
    }
    sum / (8 * fa.len()) as f64
}

/// Seed of the synthetic patient; no choice in the docs used it.
const SEED: u64 = 4242;

async fn the_model_is_used(b: Backend) {
    let app = TestApp::spawn(b).await;
    let dir = TempDir::new("patient-model");
    podokin::trial_folder::write_cohort_with(&dir.0, SEED, 1, None, None, None, true).unwrap();
    let (with, without) = (app.patient(&app.admin_key, "MODEL-A").await, app.patient(&app.admin_key, "MODEL-B").await);
    let r = put_model(&app, &with, &json!({"landmarks": scaled_landmarks(1.08)})).await;
    assert_eq!(r.status(), 201);
    let model_id = r.json::<Value>().await.unwrap()["id"].as_str().unwrap().to_string();
    let static_id = upload(&app, &with, &dir.0.join("static")).await;
    let walk = upload(&app, &with, &dir.0.join("trial_000")).await;
    let plain = upload(&app, &without, &dir.0.join("trial_000")).await;
    // 3 ingests, 1 calibrate, 2 estimates
    assert_eq!(app.drain().await, 6);
    let cal: Value = get(&app, &format!("/v1/patients/{with}/calibration")).await.json().await.unwrap();
    assert_eq!(cal["calibration"]["model_id"], model_id.as_str(), "the calibration was fitted with the patient's model");
    let k = kinematics(&app, &walk).await;
    assert_eq!((k["model_id"].as_str(), k["calibration_trial_id"].as_str()), (Some(model_id.as_str()), Some(static_id.as_str())));
    let k_plain = kinematics(&app, &plain).await;
    assert!(k_plain["model_id"].is_null());
    let d = mean_foot_difference(&k, &k_plain);
    println!("patient model x1.08 vs built-in on the same trial: mean |foot coordinate difference| {d:.2} deg");
    assert!(d > 0.05, "the estimate did not change with the model ({d} deg)");
    // Predictions use the model the kinematics were estimated with.
    let r = app
        .client
        .post(app.url(&format!("/v1/trials/{walk}/insole-predictions")))
        .bearer_auth(&app.admin_key)
        .json(&json!({"insoles": [{"bending": 10, "torsion": 1}]}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202, "{}", r.text().await.unwrap());
    assert_eq!(app.drain().await, 1);
    let p: Value = get(&app, &format!("/v1/trials/{walk}/insole-predictions")).await.json().await.unwrap();
    let text = p.to_string();
    assert!(text.contains(&format!("\"model_id\":\"{model_id}\"")) && text.contains("\"model\":\"patient\""), "{}", &text[..text.len().min(400)]);
    // A new model: the old calibration no longer fits, and says so.
    let r = put_model(&app, &with, &json!({"osim": podokin::model::export_osim(&podokin::model::builtin())})).await;
    let second = r.json::<Value>().await.unwrap()["id"].as_str().unwrap().to_string();
    let r = app.client.post(app.url(&format!("/v1/trials/{walk}/estimate"))).bearer_auth(&app.admin_key).send().await.unwrap();
    assert_eq!(r.status(), 202);
    assert_eq!(app.drain().await, 1);
    let k = kinematics(&app, &walk).await;
    assert_eq!(k["model_id"], second.as_str());
    assert!(k["calibration_trial_id"].is_null());
    assert!(k["warnings"].to_string().contains("fitted with another model"), "{}", k["warnings"]);
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[cfg_attr(debug_assertions, ignore = "3 estimates and a prediction: cargo test --release --test api_patient_model")]
async fn the_model_is_used_sqlite() {
    the_model_is_used(Backend::Sqlite).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[cfg_attr(debug_assertions, ignore = "3 estimates and a prediction: cargo test --release --test api_patient_model")]
async fn the_model_is_used_postgres() {
    the_model_is_used(Backend::Postgres).await
}
