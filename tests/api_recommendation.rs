//! Insole recommendation over HTTP, on SQLite and Postgres (issue 7).
//!
//! `recommendation_requests` (both backends, no simulation: runs in a
//! debug build): bad targets and options are 422s naming the field, a
//! patient without usable trials is a 409, a valid request queues a
//! patient-scoped `recommend` job whose outcome GET reports (pending,
//! failed after a cancel), other clinics get 404s, and erasing the patient
//! removes its recommend jobs and results.
//!
//! `recommendation_meets_target_*` (real simulations; ignored in debug
//! builds, run with `cargo test --release --test api_recommendation`): a
//! synthetic patient (one synthetic trial uploaded with PiGe markers and
//! GRF, ingested and estimated by the queue); an impossible target (50 deg)
//! gets "no stiffness in range achieves this" with the closest stiffness; a
//! target it can meet (half of the larger forefoot transverse P2-P3 effect
//! the first search found) gets a stiffness that meets it in a fresh
//! `predict` simulation at that stiffness. The search is kept small (2 grid
//! points, no refinement: 3 simulations of the trial per recommendation, 8
//! in all with the fresh prediction); the default search (54 grid points +
//! up to 24 refinement points) is what the endpoint runs without options;
//! the search itself is tested in tests/recommend_target.rs.
#![cfg(feature = "service")]

mod common;
use common::{problem, Backend, TempDir, TestApp};
use serde_json::{json, Value};
use std::time::Instant;

/// The short synthetic trial of seed 11, right foot (common::short_synthetic_trial).
fn short_synthetic_trial(dir: &std::path::Path) -> reqwest::multipart::Form {
    common::short_synthetic_trial(dir, 11, podokin::recording::Side::R)
}

async fn post(app: &TestApp, path: &str, body: Value) -> reqwest::Response {
    app.client.post(app.url(path)).bearer_auth(&app.admin_key).json(&body).send().await.unwrap()
}

async fn get(app: &TestApp, path: &str) -> reqwest::Response {
    app.client.get(app.url(path)).bearer_auth(&app.admin_key).send().await.unwrap()
}

/// Drains the queue and returns the job, which must have succeeded.
async fn run_job(app: &TestApp, job: &Value) -> Value {
    app.drain().await;
    let id = job["id"].as_str().unwrap();
    let j: Value = get(app, &format!("/v1/jobs/{id}")).await.json().await.unwrap();
    assert_eq!(j["state"], "succeeded", "{j}");
    j
}

/// Forefoot (midfoot_forefoot) transverse P2-P3 effect of the trial's
/// latest insole prediction for its only insole, degrees.
async fn predicted_forefoot_transverse(app: &TestApp, tid: &str, bending: f64, torsion: f64) -> f64 {
    let r = post(app, &format!("/v1/trials/{tid}/insole-predictions"), json!({"insoles": [{"bending": bending, "torsion": torsion}]})).await;
    assert_eq!(r.status(), 202, "{}", r.text().await.unwrap_or_default());
    run_job(app, &r.json().await.unwrap()).await;
    let v: Value = get(app, &format!("/v1/trials/{tid}/insole-predictions")).await.json().await.unwrap();
    let ins = &v["insoles"][0];
    assert_eq!((ins["bending"].as_f64(), ins["torsion"].as_f64()), (Some(bending), Some(torsion)), "{ins}");
    let d = &ins["differences"]["midfoot_forefoot"]["transverse"];
    (d["P2"].as_f64().unwrap() + d["P3"].as_f64().unwrap()) / 2.0
}

/// The small search of this test (debug-build simulations take minutes): two grid points,
/// the softest and the stiffest insole of the thesis box, no refinement.
fn small_options() -> Value {
    json!({"grid": [{"bending": 10, "torsion": 1}, {"bending": 90, "torsion": 6}], "max_refinement_points": 0})
}

/// Validation, 409s, the job's lifecycle without simulating, clinic
/// isolation and erasure (no simulation runs: fast in a debug build).
async fn recommendation_requests(b: Backend) {
    let t0 = Instant::now();
    let app = TestApp::spawn(b).await;
    let pid = app.patient(&app.admin_key, "REC-HTTP").await;
    let path = format!("/v1/patients/{pid}/insole-recommendation");
    let target_ok = json!({"constraints": [{"joint": "midfoot_forefoot", "plane": "transverse", "phases": ["P2", "P3"], "kind": "at_least", "value_deg": 0}]});

    // Nothing yet: no trials to simulate, nothing requested.
    problem(get(&app, &path).await, 409, "result.not_requested").await;
    problem(post(&app, &path, json!({"target": target_ok})).await, 409, "recommendation.no_usable_trials").await;
    problem(post(&app, "/v1/patients/00000000-0000-0000-0000-000000000000/insole-recommendation", json!({"target": target_ok})).await, 404, "not_found").await;

    // Bad input names the field (checked before the trials are looked at).
    let bad = |c: Value| json!({"target": {"constraints": [c]}});
    let p = problem(post(&app, &path, bad(json!({"joint": "knee", "plane": "sagittal", "phases": ["P2"], "kind": "at_least", "value_deg": 1}))).await, 422, "recommendation.invalid").await;
    assert_eq!(p["field"], "target.constraints[0].joint", "{p}");
    let p = problem(post(&app, &path, bad(json!({"joint": "midfoot_forefoot", "plane": "sagittal", "phases": ["P7"], "kind": "at_least", "value_deg": 1}))).await, 422, "recommendation.invalid").await;
    assert_eq!(p["field"], "target.constraints[0].phases", "{p}");
    let p = problem(post(&app, &path, bad(json!({"joint": "midfoot_forefoot", "plane": "sagittal", "phases": ["P2"], "kind": "within", "value_deg": 3}))).await, 422, "recommendation.invalid").await;
    assert_eq!(p["field"], "target.constraints[0].value_deg", "{p}");
    let p = problem(post(&app, &path, json!({"target": {"constraints": []}})).await, 422, "recommendation.invalid").await;
    assert_eq!(p["field"], "target.constraints", "{p}");
    let p = problem(post(&app, &path, json!({"target": target_ok, "options": {"bending_range": [90, 10]}})).await, 422, "recommendation.invalid").await;
    assert_eq!(p["field"], "options.bending_range", "{p}");
    let p = problem(post(&app, &path, json!({"target": target_ok, "options": {"grid": [{"bending": 200, "torsion": 1}]}})).await, 422, "recommendation.invalid").await;
    assert_eq!(p["field"], "options.grid", "no grid point inside the box: {p}");
    let p = problem(post(&app, &path, json!({"target": target_ok, "options": {"max_refinement_points": 10_000}})).await, 422, "recommendation.invalid").await;
    assert_eq!(p["field"], "options.max_refinement_points", "{p}");
    let p = problem(post(&app, &path, json!({"target": target_ok, "controller": "hopping"})).await, 422, "recommendation.invalid").await;
    assert_eq!(p["field"], "controller", "{p}");
    problem(post(&app, &path, json!({"target": target_ok, "options": {"threads": 64}})).await, 422, "body.invalid").await;
    assert_eq!(app.count("job").await, 0, "no job queued for bad requests");

    // The synthetic patient's trial: ingest, then estimate.
    let dir = TempDir::new("rec-http");
    let r = app.client.post(app.url(&format!("/v1/patients/{pid}/trials"))).bearer_auth(&app.admin_key).multipart(short_synthetic_trial(&dir.0)).send().await.unwrap();
    assert_eq!(r.status(), 202, "{}", r.text().await.unwrap_or_default());
    let tid = r.json::<Value>().await.unwrap()["trial"]["id"].as_str().unwrap().to_string();
    assert_eq!(app.drain().await, 2, "ingest, then estimate");
    let estimated = t0.elapsed();

    assert_eq!(get(&app, &format!("/v1/trials/{tid}/kinematics")).await.status(), 200, "the trial has kinematics");
    // A valid request queues a patient-scoped recommend job.
    let r = post(&app, &path, json!({"target": target_ok, "options": small_options()})).await;
    assert_eq!(r.status(), 202, "{}", r.text().await.unwrap_or_default());
    assert!(r.headers().get("location").is_some());
    let job: Value = r.json().await.unwrap();
    assert_eq!((job["kind"].as_str(), job["trial_id"].as_str(), job["state"].as_str()), (Some("recommend"), None, Some("queued")), "{job}");
    let (params,): (String,) = sqlx::query_as("SELECT params FROM job WHERE id = $1").bind(job["id"].as_str().unwrap()).fetch_one(&app.db.pool).await.unwrap();
    let params: Value = serde_json::from_str(&params).unwrap();
    assert_eq!(params["patient_id"], json!(pid));
    assert_eq!(params["options"]["max_refinement_points"], 0);
    assert_eq!(params["target"]["constraints"][0]["kind"], "at_least");
    problem(get(&app, &path).await, 409, "result.pending").await;
    let r = app.client.post(app.url(&format!("/v1/jobs/{}/cancel", job["id"].as_str().unwrap()))).bearer_auth(&app.admin_key).send().await.unwrap();
    assert_eq!(r.json::<Value>().await.unwrap()["state"], "cancelled");
    problem(get(&app, &path).await, 409, "result.failed").await;
    assert_eq!(app.drain().await, 0, "nothing left to run");

    // Another clinic cannot see it; erasure removes the recommend jobs and results.
    let (_, other_key) = app.db.create_clinic("Other clinic").await.unwrap();
    let r = app.client.get(app.url(&path)).bearer_auth(&other_key).send().await.unwrap();
    problem(r, 404, "not_found").await;
    let (jobs,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM job WHERE kind = 'recommend'").fetch_one(&app.db.pool).await.unwrap();
    assert_eq!(jobs, 1);
    let r = app.client.delete(app.url(&format!("/v1/patients/{pid}"))).bearer_auth(&app.admin_key).send().await.unwrap();
    assert!(r.status().is_success(), "{}", r.status());
    assert_eq!(app.count("job").await, 0, "every job of the patient erased");
    assert_eq!(app.count("result").await, 0, "every result of the patient erased");
    println!("{b:?}: estimate {:.1} s, whole test {:.1} s", estimated.as_secs_f64(), t0.elapsed().as_secs_f64());
    app.stop().await;
}


/// The recommendation's answers, with real simulations (8 in all).
async fn recommendation_meets_target(b: Backend) {
    let t0 = Instant::now();
    let app = TestApp::spawn(b).await;
    let pid = app.patient(&app.admin_key, "REC-SIM").await;
    let path = format!("/v1/patients/{pid}/insole-recommendation");
    // The synthetic patient's trial: ingest, then estimate.
    let dir = TempDir::new("rec-sim");
    let r = app.client.post(app.url(&format!("/v1/patients/{pid}/trials"))).bearer_auth(&app.admin_key).multipart(short_synthetic_trial(&dir.0)).send().await.unwrap();
    assert_eq!(r.status(), 202, "{}", r.text().await.unwrap_or_default());
    let tid = r.json::<Value>().await.unwrap()["trial"]["id"].as_str().unwrap().to_string();
    assert_eq!(app.drain().await, 2, "ingest, then estimate");
    let estimated = t0.elapsed();

    // An impossible target first (50 deg more forefoot abduction in P2-P3): "no stiffness in
    // range achieves this" with the closest stiffness; its search scores (effect - 50) give each
    // grid point's effect.
    let impossible = json!({"constraints": [{"joint": "midfoot_forefoot", "plane": "transverse", "phases": ["P2", "P3"], "kind": "at_least", "value_deg": 50.0}]});
    let r = post(&app, &path, json!({"target": impossible, "options": small_options()})).await;
    assert_eq!(r.status(), 202, "{}", r.text().await.unwrap_or_default());
    let job: Value = r.json().await.unwrap();
    assert_eq!((job["kind"].as_str(), job["trial_id"].as_str()), (Some("recommend"), None), "{job}");
    problem(get(&app, &path).await, 409, "result.pending").await;
    let t_rec = Instant::now();
    run_job(&app, &job).await;
    let rec_s = t_rec.elapsed().as_secs_f64();
    let rec: Value = get(&app, &path).await.json().await.unwrap();
    println!("{b:?}: {} ({rec_s:.1} s)", rec["message"]);
    assert_eq!(rec["verdict"], "no_stiffness_achieves", "{rec}");
    assert!(rec["message"].as_str().unwrap().contains("no stiffness in range achieves this"), "{rec}");
    assert_eq!(rec["job_id"], job["id"]);
    assert_eq!(rec["trial_ids"], json!([tid]));
    assert_eq!(rec["trials"], 1);
    let search = rec["search"].as_array().unwrap();
    assert_eq!(search.len(), 2, "the 2-point grid, no refinement: {search:?}");
    let effects: Vec<(f64, f64, f64)> = search
        .iter()
        .map(|p| (p["bending"].as_f64().unwrap(), p["torsion"].as_f64().unwrap(), p["score_deg"].as_f64().expect("simulated") + 50.0))
        .collect();
    let c = &rec["constraints"][0];
    let closest = c["effect_deg"]["mean"].as_f64().unwrap();
    assert_eq!(c["met"], false);
    assert!((c["shortfall_deg"].as_f64().unwrap() - (50.0 - closest)).abs() < 1e-9, "{c}");
    let best = effects.iter().map(|e| e.2).fold(f64::NEG_INFINITY, f64::max);
    assert!((closest - best).abs() < 1e-9, "the closest is the grid point with the largest effect: {closest} vs {effects:?}");
    let best_point = effects.iter().find(|e| e.2 == best).unwrap();
    assert_eq!((rec["stiffness"]["bending"].as_f64(), rec["stiffness"]["torsion"].as_f64()), (Some(best_point.0), Some(best_point.1)));

    // A target it can meet: half of the larger effect of the two grid points, in its direction,
    // and the sagittal change within the joint's range.
    let largest = effects.iter().map(|e| e.2).fold(0.0_f64, |a, e| if e.abs() > a.abs() { e } else { a });
    println!("{b:?}: forefoot transverse P2-P3 effects: {effects:?}");
    assert!(largest.is_finite() && largest.abs() > 0.01, "no measurable effect: {effects:?}");
    let (kind, sign) = if largest < 0.0 { ("at_most", -1.0) } else { ("at_least", 1.0) };
    let half = largest / 2.0;
    let target = json!({"constraints": [
        {"joint": "midfoot_forefoot", "plane": "transverse", "phases": ["P2", "P3"], "kind": kind, "value_deg": half},
        {"joint": "midfoot_forefoot", "plane": "sagittal", "phases": ["P2", "P3"], "kind": "within"}]});
    let r = post(&app, &path, json!({"target": target, "options": small_options()})).await;
    assert_eq!(r.status(), 202, "{}", r.text().await.unwrap_or_default());
    assert!(r.headers().get("location").is_some());
    run_job(&app, &r.json().await.unwrap()).await;
    let rec: Value = get(&app, &path).await.json().await.unwrap();
    println!("{b:?}: {}", rec["message"]);
    assert_eq!(rec["verdict"], "achieved", "{rec}");
    let (kb, kt) = (rec["stiffness"]["bending"].as_f64().unwrap(), rec["stiffness"]["torsion"].as_f64().unwrap());
    assert!((10.0..=90.0).contains(&kb) && (1.0..=6.0).contains(&kt), "inside the box: {kb}, {kt}");
    let c0 = &rec["constraints"][0];
    assert_eq!(c0["met"], true, "{c0}");
    // The same simulations as the first request's (deterministic).
    let searched = c0["per_trial_deg"][0].as_f64().unwrap();
    let same = effects.iter().find(|e| e.0 == kb && e.1 == kt).expect("a grid point");
    assert!((same.2 - searched).abs() < 1e-9, "{same:?} vs {searched}");
    // A fresh simulation at the returned stiffness (a new predict job) meets the target,
    // with the same number as the search's.
    let fresh = predicted_forefoot_transverse(&app, &tid, kb, kt).await;
    println!("{b:?}: fresh forefoot transverse P2-P3 at ({kb}, {kt}): {fresh:.4} deg; target {kind} {half:.4}");
    assert!(sign * (fresh - half) >= 0.0, "the fresh simulation misses the target: {fresh} vs {kind} {half}");
    assert!((fresh - searched).abs() < 1e-9, "fresh {fresh} vs search {searched}");

    println!("{b:?}: estimate {:.1} s, whole test {:.1} s", estimated.as_secs_f64(), t0.elapsed().as_secs_f64());
    app.stop().await;
}

both_backends!(recommendation_requests);

// Debug-build simulations take minutes each (measured: over 2 min of CPU per
// stance simulation on this machine), so the real-simulation test runs in
// optimised builds: `cargo test --release --test api_recommendation`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[cfg_attr(debug_assertions, ignore = "8 stance simulations: minutes each in a debug build; run with --release")]
async fn recommendation_meets_target_sqlite() {
    recommendation_meets_target(Backend::Sqlite).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[cfg_attr(debug_assertions, ignore = "8 stance simulations: minutes each in a debug build; run with --release")]
async fn recommendation_meets_target_postgres() {
    recommendation_meets_target(Backend::Postgres).await
}
