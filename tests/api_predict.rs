//! Insole predictions over HTTP, on SQLite and Postgres: a synthetic trial
//! uploaded with markers is estimated, then `POST
//! /v1/trials/{id}/insole-predictions` queues a `predict` job whose result
//! (per insole, joint, plane and phase: insole - barefoot; beside it the
//! mechanism, barefoot deflection and bushing moment per phase) comes back
//! on the trial and, pooled, on the patient. Bad requests are 422s naming the
//! field; a trial without kinematics is a 409.
#![cfg(feature = "service")]

mod common;
use common::{footscan_walk, problem, Backend, TempDir, TestApp};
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
    podokin::synth::run_cli(&dir.0, 11, 1, Some(podokin::recording::Side::R), Some(podokin::synth::FootType::Normal)).unwrap();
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
