//! Insole predictions over HTTP, on SQLite and Postgres: a synthetic trial
//! uploaded with markers is estimated, then `POST
//! /v1/trials/{id}/insole-predictions` queues a `predict` job whose result
//! (per insole, joint, plane and phase: insole - barefoot; beside it the
//! mechanism, barefoot deflection and bushing moment per phase) comes back
//! on the trial and, pooled, on the patient. Bad requests are 422s naming the
//! field; a trial without kinematics is a 409.
#![cfg(feature = "service")]

mod common;
use common::{footscan_walk, problem, short_synthetic_trial, Backend, TempDir, TestApp};
use reqwest::multipart::{Form, Part};
use serde_json::{json, Value};

const JOINTS: [&str; 3] = ["tibia_calcaneus", "calcaneus_midfoot", "midfoot_forefoot"];
const PLANES: [&str; 3] = ["sagittal", "coronal", "transverse"];

async fn upload(app: &TestApp, pid: &str, f: Form) -> String {
    let r = app.client.post(app.url(&format!("/v1/patients/{pid}/trials"))).bearer_auth(&app.admin_key).multipart(f).send().await.unwrap();
    assert_eq!(r.status(), 202, "{}", r.text().await.unwrap());
    let v: Value = r.json().await.unwrap();
    v["trial"]["id"].as_str().unwrap().to_string()
}

async fn post_prediction(app: &TestApp, tid: &str, body: Value) -> reqwest::Response {
    app.client.post(app.url(&format!("/v1/trials/{tid}/insole-predictions"))).bearer_auth(&app.admin_key).json(&body).send().await.unwrap()
}

async fn predictions_round_trip(b: Backend) {
    let app = TestApp::spawn(b).await;
    let pid = app.patient(&app.admin_key, "SYN-PRED").await;
    let dir = TempDir::new("pred");
    podokin::trial_folder::run_cli(&dir.0, 11, 1, Some(podokin::recording::Side::R), Some(podokin::synth::FootType::Normal)).unwrap();
    let read = |n: &str| std::fs::read(dir.0.join(n)).unwrap();
    let form = Form::new()
        .part("pressure", Part::bytes(read("pressure.apd")))
        .part("markers", Part::bytes(read("markers.trc")))
        .part("grf", Part::bytes(read("grf.mot")))
        .text("metadata", String::from_utf8(read("metadata.json")).unwrap());
    let tid = upload(&app, &pid, form).await;
    // A pressure-only trial: no kinematics to predict from.
    let bare = upload(&app, &pid, Form::new().part("pressure", Part::bytes(footscan_walk())).text("metadata", json!({"side": "R"}).to_string())).await;

    // Before the estimate ran: pending.
    problem(post_prediction(&app, &tid, json!({"grid": "thesis-69"})).await, 409, "result.pending").await;
    assert_eq!(app.drain().await, 3, "two ingests and one estimate");
    problem(post_prediction(&app, &bare, json!({"grid": "thesis-69"})).await, 409, "result.not_requested").await;

    // Bad requests name the field and queue nothing.
    let jobs_before = app.count("job").await;
    for (body, field) in [
        (json!({"grid": "thesis-69", "insoles": [{"bending": 10, "torsion": 1}]}), "grid"),
        (json!({}), "grid"),
        (json!({"grid": "thesis-70"}), "grid"),
        (json!({"insoles": []}), "insoles"),
        (json!({"insoles": [{"bending": 10, "torsion": 1}, {"bending": -5, "torsion": 1}]}), "insoles[1].bending"),
        (json!({"insoles": [{"bending": 10, "torsion": 1e9}]}), "insoles[0].torsion"),
        (json!({"insoles": [{"bending": 10, "torsion": 1}], "controller": "lazy"}), "controller"),
    ] {
        let p = problem(post_prediction(&app, &tid, body.clone()).await, 422, "prediction.invalid").await;
        assert_eq!(p["field"], field, "{body}: {p}");
    }
    let p = problem(post_prediction(&app, &tid, json!({"insoles": [{"bending": 10, "torsion": 1, "colour": "red"}]})).await, 422, "body.invalid").await;
    assert!(p.to_string().contains("colour"), "{p}");
    assert_eq!(app.count("job").await, jobs_before);
    // Another clinic's key sees no such trial.
    let (_, other_key) = app.db.create_clinic("Other clinic").await.unwrap();
    let r = app.client.post(app.url(&format!("/v1/trials/{tid}/insole-predictions"))).bearer_auth(&other_key).json(&json!({"grid": "thesis-69"})).send().await.unwrap();
    problem(r, 404, "not_found").await;

    // Two insoles, passive subject.
    let r = post_prediction(&app, &tid, json!({"insoles": [{"bending": 90, "torsion": 0}, {"bending": 10, "torsion": 6}]})).await;
    assert_eq!(r.status(), 202);
    let location = r.headers().get("location").unwrap().to_str().unwrap().to_string();
    let job: Value = r.json().await.unwrap();
    assert_eq!(job["kind"], "predict");
    assert_eq!(location, format!("/v1/jobs/{}", job["id"].as_str().unwrap()));
    let r = app.client.get(app.url(&format!("/v1/trials/{tid}/insole-predictions"))).bearer_auth(&app.admin_key).send().await.unwrap();
    problem(r, 409, "result.pending").await;
    assert_eq!(app.drain().await, 1);
    let job: Value = app.client.get(app.url(&location)).bearer_auth(&app.admin_key).send().await.unwrap().json().await.unwrap();
    assert_eq!(job["state"], "succeeded", "{job}");
    assert_eq!(job["progress"], 1.0);

    let r = app.client.get(app.url(&format!("/v1/trials/{tid}/insole-predictions"))).bearer_auth(&app.admin_key).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let v: Value = r.json().await.unwrap();
    assert_eq!(v["simulations"], 3);
    assert_eq!(v["controller"], "passive");
    assert_eq!(v["phases"]["P2"], json!([17, 42]));
    let insoles = v["insoles"].as_array().unwrap();
    assert_eq!(insoles.len(), 2);
    assert_eq!((insoles[0]["bending"].as_f64(), insoles[0]["torsion"].as_f64()), (Some(90.0), Some(0.0)));
    for ins in insoles {
        for j in JOINTS {
            for p in PLANES {
                for ph in ["P1", "P2", "P3", "P4"] {
                    let d = ins["differences"][j][p][ph].as_f64().unwrap_or(f64::NAN);
                    assert!(d.is_finite() && d.abs() < 30.0, "{j} {p} {ph}: {d}");
                }
                let curve = ins["joint_angles_deg"][j][p].as_array().unwrap();
                let bare = v["barefoot"][j][p].as_array().unwrap();
                assert_eq!((curve.len(), bare.len()), (101, 101));
                // The phase difference is the difference of the curves' phase means.
                let mean = |c: &[Value], a: usize, b: usize| c[a..=b].iter().map(|x| x.as_f64().unwrap()).sum::<f64>() / (b - a + 1) as f64;
                let d2 = mean(curve, 17, 42) - mean(bare, 17, 42);
                assert!((d2 - ins["differences"][j][p]["P2"].as_f64().unwrap()).abs() < 1e-9, "{j} {p}");
            }
        }
    }
    // The mechanism beside the differences (issue 17): the barefoot
    // deflection is the same for both insoles; the pure-bending insole has
    // no torsion moment and some bending moment.
    for ins in insoles {
        for field in ["forefoot_to_calcaneus_deflection_deg", "bushing_moment_nm"] {
            for c in ["bending", "torsion"] {
                for ph in ["P1", "P2", "P3", "P4"] {
                    let x = ins[field][c][ph].as_f64().unwrap_or(f64::NAN);
                    assert!(x.is_finite() && x.abs() < 1e3, "{field} {c} {ph}: {}", ins[field]);
                }
            }
        }
    }
    assert_eq!(insoles[0]["forefoot_to_calcaneus_deflection_deg"], insoles[1]["forefoot_to_calcaneus_deflection_deg"]);
    let moment = |i: usize, c: &str| -> Vec<f64> { ["P1", "P2", "P3", "P4"].iter().map(|ph| insoles[i]["bushing_moment_nm"][c][ph].as_f64().unwrap()).collect() };
    assert!(moment(0, "torsion").iter().all(|m| m.abs() < 1e-9), "k_T = 0: {}", insoles[0]["bushing_moment_nm"]);
    assert!(moment(0, "bending").iter().any(|m| m.abs() > 1e-3), "k_B = 90: {}", insoles[0]["bushing_moment_nm"]);

    // A stiff insole changes the foot: not every difference is zero.
    let any_effect = JOINTS.iter().any(|j| PLANES.iter().any(|p| insoles[0]["differences"][j][p]["P3"].as_f64().unwrap().abs() > 1e-3));
    assert!(any_effect, "a 90 N m/rad insole moved nothing: {}", insoles[0]["differences"]);

    // The patient's view pools its trials (one here: no SD, no test).
    let r = app.client.get(app.url(&format!("/v1/patients/{pid}/insole-predictions"))).bearer_auth(&app.admin_key).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let pv: Value = r.json().await.unwrap();
    assert_eq!(pv["trials"].as_array().unwrap().len(), 1);
    // Sorted by (bending, torsion): (10, 6) comes before (90, 0).
    assert_eq!((pv["insoles"][0]["bending"].as_f64(), pv["insoles"][0]["torsion"].as_f64()), (Some(10.0), Some(6.0)));
    let cell = &pv["insoles"][0]["differences"]["midfoot_forefoot"]["sagittal"]["P3"];
    assert_eq!(cell["n"], 1);
    assert!(cell["sd_deg"].is_null() && cell["significant"].is_null(), "{cell}");
    let from_trial = insoles[1]["differences"]["midfoot_forefoot"]["sagittal"]["P3"].as_f64().unwrap();
    assert!((cell["mean_deg"].as_f64().unwrap() - from_trial).abs() < 1e-12);
    // And the mechanism: mean, SD (none for one trial) and n per cell.
    let m = &pv["insoles"][0]["bushing_moment_nm"]["bending"]["P3"];
    assert_eq!(m["n"], 1, "{m}");
    assert!(m["sd"].is_null(), "{m}");
    assert_eq!(m["mean"], insoles[1]["bushing_moment_nm"]["bending"]["P3"]);
    let d = &pv["insoles"][0]["forefoot_to_calcaneus_deflection_deg"]["torsion"]["P2"];
    assert_eq!(d["mean"], insoles[1]["forefoot_to_calcaneus_deflection_deg"]["torsion"]["P2"]);
    // A patient without predictions.
    let empty = app.patient(&app.admin_key, "SYN-NONE").await;
    let r = app.client.get(app.url(&format!("/v1/patients/{empty}/insole-predictions"))).bearer_auth(&app.admin_key).send().await.unwrap();
    problem(r, 409, "result.not_requested").await;
    app.stop().await;
}

// One stance simulation takes seconds optimised and ~10 minutes in a debug
// build, so these run in an optimised build: scripts/test-all.sh runs
// `cargo test --release --test api_predict`.
#[cfg_attr(debug_assertions, ignore = "needs an optimised build: cargo test --release --test api_predict")]
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sqlite_predictions_round_trip() {
    predictions_round_trip(Backend::Sqlite).await
}

#[cfg_attr(debug_assertions, ignore = "needs an optimised build: cargo test --release --test api_predict")]
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn postgres_predictions_round_trip() {
    predictions_round_trip(Backend::Postgres).await
}

async fn post_study(app: &TestApp, body: Value) -> reqwest::Response {
    app.client.post(app.url("/v1/cohort/insole-study")).bearer_auth(&app.admin_key).json(&body).send().await.unwrap()
}

/// The insole study over HTTP (issue 17 item 3): two patients, three
/// barefoot trials, two insoles. Before any estimate and for bad requests
/// nothing is queued; then one `insole_study` job gives, per insole x joint
/// x plane x phase P1-P3, the estimate with its CI and corrected p, the
/// same as fitting the job's stored per-trial sweeps here; the CSV has one
/// line per row; the mechanism per insole x phase is there.
async fn insole_study_round_trip(b: Backend) {
    use podokin::recording::Side;
    let app = TestApp::spawn(b).await;
    let a = app.patient(&app.admin_key, "STUDY-A").await;
    let bp = app.patient(&app.admin_key, "STUDY-B").await;
    let mut trials = Vec::new();
    for (pid, seed) in [(&a, 11), (&a, 13), (&bp, 12)] {
        let dir = TempDir::new(&format!("study-{seed}"));
        trials.push(upload(&app, pid, short_synthetic_trial(&dir.0, seed, Side::R)).await);
    }
    let body = json!({"patient_ids": [a, bp], "insoles": [{"bending": 30, "torsion": 2}, {"bending": 90, "torsion": 6}]});
    problem(post_study(&app, body.clone()).await, 409, "cohort.no_data").await;
    assert_eq!(app.drain().await, 6, "three ingests, three estimates");
    let jobs_before = app.count("job").await;
    for (bad, code, field) in [
        (json!({"patient_ids": [], "grid": "thesis-69"}), "cohort.invalid", "patient_ids"),
        (json!({"patient_ids": [a, "nobody"], "grid": "thesis-69"}), "cohort.invalid", "patient_ids[1]"),
        (json!({"insoles": []}), "prediction.invalid", "insoles"),
        (json!({"insoles": [{"bending": 10, "torsion": -1}]}), "prediction.invalid", "insoles[0].torsion"),
        (json!({"grid": "thesis-69", "controller": "lazy"}), "prediction.invalid", "controller"),
    ] {
        let p = problem(post_study(&app, bad.clone()).await, 422, code).await;
        assert_eq!(p["field"], field, "{bad}: {p}");
    }
    assert_eq!(app.count("job").await, jobs_before, "bad requests queue nothing");

    let r = post_study(&app, body).await;
    assert_eq!(r.status(), 202);
    let job_id = r.json::<Value>().await.unwrap()["id"].as_str().unwrap().to_string();
    let url = app.url(&format!("/v1/cohort/insole-study/{job_id}"));
    problem(app.client.get(&url).bearer_auth(&app.admin_key).send().await.unwrap(), 409, "result.pending").await;
    assert_eq!(app.drain().await, 1, "one study job");
    let v: Value = app.client.get(&url).bearer_auth(&app.admin_key).send().await.unwrap().json().await.unwrap();
    let study: podokin::insoles::study::InsoleStudy = serde_json::from_value(v["study"].clone()).unwrap();
    assert_eq!((study.n_subjects, study.n_trials, study.insoles.len()), (2, 3, 2), "{}", v["trials"]);
    assert!(study.failed_cells.is_empty(), "{:?}", study.failed_cells);
    assert_eq!(study.rows.len(), 2 * 3 * 3 * 3);
    assert_eq!(study.mechanism.len(), 2 * 3);
    assert_eq!(v["simulations"], 3 * 3);
    assert!(v["trials"].as_array().unwrap().iter().all(|t| t["resumed"] == false));

    // The same as fitting the job's stored sweeps here.
    let stored: Vec<(String, String)> = sqlx::query_as("SELECT trial_id, content FROM study_sweep WHERE job_id = $1")
        .bind(&job_id)
        .fetch_all(&app.db.pool)
        .await
        .unwrap();
    assert_eq!(stored.len(), 3);
    let mut local = Vec::new();
    for tid in &trials {
        let (_, text) = stored.iter().find(|(t, _)| t == tid).expect("every trial's sweep stored");
        let subject = if tid == &trials[2] { bp.clone() } else { a.clone() };
        local.push(podokin::insoles::study::StudyTrial { subject, side: Side::R, trial: tid.clone(), sweep: serde_json::from_str(text).unwrap() });
    }
    let here = podokin::insoles::study::fit_insole_study(&local).unwrap();
    assert_eq!(here.rows.len(), study.rows.len());
    for (h, s) in here.rows.iter().zip(&study.rows) {
        assert_eq!((h.bending, h.torsion, &h.joint, &h.plane, &h.phase), (s.bending, s.torsion, &s.joint, &s.plane, &s.phase));
        for (x, y) in [(h.estimate, s.estimate), (h.ci_low, s.ci_low), (h.ci_high, s.ci_high), (h.p_corrected, s.p_corrected)] {
            assert!((x - y).abs() <= 1e-9 * x.abs().max(1.0), "{h:?} vs {s:?}");
        }
    }

    let r = app.client.get(format!("{url}?format=csv")).bearer_auth(&app.admin_key).send().await.unwrap();
    assert_eq!(r.status(), 200);
    assert!(r.headers()["content-type"].to_str().unwrap().starts_with("text/csv"));
    let csv = r.text().await.unwrap();
    assert!(csv.starts_with("bending,torsion,joint,plane,phase,estimate,ci_low,ci_high,se,df,p,p_corrected\n"), "{csv}");
    assert_eq!(csv.lines().count(), 1 + study.rows.len());
    let p = problem(app.client.get(format!("{url}?format=xml")).bearer_auth(&app.admin_key).send().await.unwrap(), 422, "query.invalid").await;
    assert_eq!(p["field"], "format");
    // Another job's id is not a study.
    let other: (String,) = sqlx::query_as("SELECT id FROM job WHERE kind = 'estimate' LIMIT 1").fetch_one(&app.db.pool).await.unwrap();
    problem(app.client.get(app.url(&format!("/v1/cohort/insole-study/{}", other.0))).bearer_auth(&app.admin_key).send().await.unwrap(), 404, "not_found").await;
    // Erasing a patient erases the studies that used their trials.
    let r = app.client.delete(app.url(&format!("/v1/patients/{bp}"))).bearer_auth(&app.admin_key).send().await.unwrap();
    assert!(r.status().is_success(), "{}", r.status());
    problem(app.client.get(&url).bearer_auth(&app.admin_key).send().await.unwrap(), 404, "not_found").await;
    let (left,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM study_sweep").fetch_one(&app.db.pool).await.unwrap();
    let (results,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM result WHERE kind = 'insole_study'").fetch_one(&app.db.pool).await.unwrap();
    assert_eq!((left, results), (0, 0), "the study and its kept sweeps are gone");
    app.stop().await;
}

#[cfg_attr(debug_assertions, ignore = "needs an optimised build: cargo test --release --test api_predict")]
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sqlite_insole_study_round_trip() {
    insole_study_round_trip(Backend::Sqlite).await
}

#[cfg_attr(debug_assertions, ignore = "needs an optimised build: cargo test --release --test api_predict")]
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn postgres_insole_study_round_trip() {
    insole_study_round_trip(Backend::Postgres).await
}
