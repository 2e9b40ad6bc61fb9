//! Patient calibration over HTTP, on SQLite and Postgres (issue 16): a
//! patient with one static trial (every marker, metadata `"kind":
//! "static"`) and then walking trials uploaded as files with the PiGe
//! markers only: the static trial's `calibrate` job stores the sole, every
//! estimate says it used it (`calibration_trial_id`), the estimates come
//! back near the truth (NOT yet within the goal: see
//! [`calibrated_patient_over_http`]), `GET /v1/patients/{id}/calibration` shows it, and
//! one POST estimates a trial again with the current calibration. Static
//! trials that cannot calibrate are 422s or job errors with stable codes.
#![cfg(feature = "service")]

mod common;
use common::{problem, Backend, TempDir, TestApp};
use reqwest::multipart::{Form, Part};
use serde_json::{json, Value};

const FOOT: [&str; 8] = ["ankle_angle", "subtalar_angle", "midtarsal_ap", "midtarsal_oblique", "tmt_ray1", "tmt_ray5", "mtp_flexion", "mtp_abduction"];
const PIGE: [&str; 8] = ["LM", "CCrD", "CMTII", "DFI", "EPILB", "CrDOB", "CaVOB", "CaDOB"];

fn read(dir: &std::path::Path, name: &str) -> Vec<u8> {
    std::fs::read(dir.join(name)).unwrap()
}

/// The trial's TRC with only the PiGe markers (what a clinic records).
fn pige_only_trc(dir: &std::path::Path) -> Vec<u8> {
    let m = podokin::formats::read_markers(&read(dir, "markers.trc"), None).unwrap().trajectories;
    let keep: Vec<usize> = m.names.iter().enumerate().filter(|(_, n)| PIGE.contains(&n.as_str())).map(|(i, _)| i).collect();
    let n = m.names.len();
    let frames = m.times_s.len();
    let kept = podokin::recording::MarkerTrajectories {
        names: keep.iter().map(|&i| m.names[i].clone()).collect(),
        rate_hz: m.rate_hz,
        times_s: m.times_s.clone(),
        positions_m: (0..frames).flat_map(|k| keep.iter().map(move |&i| (k, i))).map(|(k, i)| m.positions_m[k * n + i]).collect(),
    };
    let mut out = Vec::new();
    podokin::formats::write_trc(&kept, podokin::formats::TrcUnits::Mm, &mut out);
    out
}

fn form(pressure: Vec<u8>, markers: Option<Vec<u8>>, metadata: Value) -> Form {
    let mut f = Form::new().part("pressure", Part::bytes(pressure)).text("metadata", metadata.to_string());
    if let Some(m) = markers {
        f = f.part("markers", Part::bytes(m));
    }
    f
}

async fn upload(app: &TestApp, pid: &str, f: Form) -> Value {
    let r = app.client.post(app.url(&format!("/v1/patients/{pid}/trials"))).bearer_auth(&app.admin_key).multipart(f).send().await.unwrap();
    assert_eq!(r.status(), 202, "{}", r.text().await.unwrap());
    r.json().await.unwrap()
}

async fn get(app: &TestApp, path: &str) -> reqwest::Response {
    app.client.get(app.url(path)).bearer_auth(&app.admin_key).send().await.unwrap()
}

/// Per foot coordinate, the estimate and the truth (truth.mot in `dir`) at
/// the estimated frames, deg.
fn estimate_and_truth(k: &Value, dir: &std::path::Path) -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
    let t = podokin::formats::read_mot(&read(dir, "truth.mot")).unwrap();
    let names: Vec<String> = serde_json::from_value(k["coordinate_names"].clone()).unwrap();
    let w = t.column_names.len();
    let mut est = vec![Vec::new(); FOOT.len()];
    let mut tru = vec![Vec::new(); FOOT.len()];
    for f in k["frames"].as_array().unwrap() {
        let time = f["time_s"].as_f64().unwrap();
        let Some(i) = t.times_s.iter().position(|x| (x - time).abs() < 1e-6) else { continue };
        for (c, name) in FOOT.iter().enumerate() {
            let j = names.iter().position(|n| n == name).unwrap();
            let jt = t.column_names.iter().position(|n| n == name).unwrap();
            est[c].push(f["q"][j].as_f64().unwrap().to_degrees());
            tru[c].push(t.rows[i * w + jt]);
        }
    }
    (est, tru)
}

/// Seed of the synthetic patient (`podokin synth --seed 2024 --trials 10
/// --static`): no table or choice in docs/accuracy.md used it.
const SEED: u64 = 2024;

async fn calibrated_patient_over_http(b: Backend) {
    use podokin::accuracy::{metrics, GOAL_MEAN_DEG, GOAL_PEAK_DEG, GOAL_WITHINSTD_PCT};
    // The goal over HTTP (mean <= 3, peak <= 5, withinstd >= 75 on
    // all 8 foot coordinates) does NOT hold yet on this patient (6 of 8):
    // the printed figures are for the record (docs/accuracy.md, first
    // section); the asserted bounds below are what holds.
    use podokin::outcomes::normalise;
    let app = TestApp::spawn(b).await;
    let pid = app.patient(&app.admin_key, "CAL-1").await;
    let dir = TempDir::new("calibrated-patient");
    podokin::trial_folder::write_cohort_with(&dir.0, SEED, 10, None, None, None, true).unwrap();
    let st = dir.0.join("static");
    let meta: Value = serde_json::from_slice(&read(&st, "metadata.json")).unwrap();
    assert_eq!(meta["kind"], "static");
    let s = upload(&app, &pid, form(read(&st, "pressure.apd"), Some(read(&st, "markers.trc")), meta)).await;
    let static_id = s["trial"]["id"].as_str().unwrap().to_string();
    // before the static trial is processed: no calibration yet
    problem(get(&app, &format!("/v1/patients/{pid}/calibration")).await, 404, "calibration.none").await;
    let mut walks = Vec::new();
    for k in 0..10 {
        let w = dir.0.join(format!("trial_{k:03}"));
        let mut meta: Value = serde_json::from_slice(&read(&w, "metadata.json")).unwrap();
        meta["marker_set"] = json!("pige");
        let v = upload(&app, &pid, form(read(&w, "pressure.apd"), Some(pige_only_trc(&w)), meta)).await;
        walks.push((v["trial"]["id"].as_str().unwrap().to_string(), w));
    }
    // 11 ingests, 1 calibrate, 10 estimates: the estimates wait for the calibration
    assert_eq!(app.drain().await, 22);
    let c: Value = get(&app, &format!("/v1/patients/{pid}/calibration")).await.json().await.unwrap();
    assert_eq!(c["trial_id"], static_id.as_str());
    assert!(c["calibration"]["contact"]["ellipsoids"].as_array().is_some_and(|e| !e.is_empty()), "{c}");
    let mut est = vec![Vec::new(); FOOT.len()];
    let mut tru = vec![Vec::new(); FOOT.len()];
    for (tid, w) in &walks {
        let k: Value = get(&app, &format!("/v1/trials/{tid}/kinematics")).await.json().await.unwrap();
        assert_eq!(k["calibration_trial_id"], static_id.as_str(), "{tid} used the calibration");
        let (e, t) = estimate_and_truth(&k, w);
        for c in 0..FOOT.len() {
            assert!(e[c].len() > 50, "{tid}: {} frames", e[c].len());
            est[c].push(normalise(&e[c]));
            tru[c].push(normalise(&t[c]));
        }
    }
    let per: Vec<_> = (0..FOOT.len()).map(|c| metrics(&est[c], &tru[c])).collect();
    let report: Vec<String> = FOOT
        .iter()
        .zip(&per)
        .map(|(n, m)| format!("{n}: {:.0} % / {:.1} / {:.1} / RMS {:.1} deg", m.withinstd_pct, m.mean_deg, m.peak_deg, m.rms_deg))
        .collect();
    println!("PiGe calibrated over HTTP, 10 trials, withinstd / mean / peak / per-trial RMS: {}", report.join(", "));
    let goal = per.iter().filter(|m| m.mean_deg <= GOAL_MEAN_DEG && m.peak_deg <= GOAL_PEAK_DEG && m.withinstd_pct >= GOAL_WITHINSTD_PCT).count();
    println!("goal met on {goal} of 8 coordinates");
    // Measured with the per-trial pad scale (2026-12-24): mean 0.3-2.1
    // deg, per-trial RMS 0.9-3.7 deg, the goal met on 6 of 8 (midtarsal
    // AP withinstd 59 %, tmt_ray5 31 %); before it (4fcdd4d) mean 0.8-4.3,
    // RMS up to ~7, 1 of 8. The bounds keep a margin over today's figures
    // and catch the calibration being lost, mis-attached or its pads
    // mis-scaled.
    assert!(goal >= 5, "goal met on {goal} of 8: {report:?}");
    for (name, m) in FOOT.iter().zip(&per) {
        assert!(m.mean_deg <= 3.0 && m.rms_deg <= 5.0, "{name}: {m:?}; all: {report:?}");
    }
    // one POST estimates a trial again with the current calibration
    let (tid, _) = &walks[0];
    let r = app.client.post(app.url(&format!("/v1/trials/{tid}/estimate"))).bearer_auth(&app.admin_key).send().await.unwrap();
    assert_eq!(r.status(), 202);
    let job: Value = r.json().await.unwrap();
    assert_eq!(job["kind"], "estimate");
    assert_eq!(app.drain().await, 1);
    let k: Value = get(&app, &format!("/v1/trials/{tid}/kinematics")).await.json().await.unwrap();
    assert_eq!(k["calibration_trial_id"], static_id.as_str());
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[cfg_attr(debug_assertions, ignore = "11 estimates: cargo test --release --test api_calibration")]
async fn calibrated_patient_over_http_sqlite() {
    calibrated_patient_over_http(Backend::Sqlite).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[cfg_attr(debug_assertions, ignore = "11 estimates: cargo test --release --test api_calibration")]
async fn calibrated_patient_over_http_postgres() {
    calibrated_patient_over_http(Backend::Postgres).await
}

/// A static trial without markers is a 422 naming the part; nothing stored.
/// A static trial whose person walks (a walking trial sent as static) is a
/// job error `calibration.not_still`; the patient then has no calibration,
/// and a walking trial estimated after it runs uncalibrated.
async fn static_trials_that_cannot_calibrate(b: Backend) {
    let app = TestApp::spawn(b).await;
    let pid = app.patient(&app.admin_key, "CAL-BAD").await;
    let dir = TempDir::new("bad-static");
    podokin::trial_folder::write_cohort_with(&dir.0, SEED + 1, 1, None, None, None, true).unwrap();
    let st = dir.0.join("static");
    let meta: Value = serde_json::from_slice(&read(&st, "metadata.json")).unwrap();
    let before = app.count("trial").await;
    let r = app
        .client
        .post(app.url(&format!("/v1/patients/{pid}/trials")))
        .bearer_auth(&app.admin_key)
        .multipart(form(read(&st, "pressure.apd"), None, meta.clone()))
        .send()
        .await
        .unwrap();
    let p = problem(r, 422, "upload.missing_part").await;
    assert_eq!(p["part"], "markers", "{p}");
    assert_eq!(app.count("trial").await, before, "nothing stored");
    // a walking trial sent as static
    let w = dir.0.join("trial_000");
    let mut wmeta: Value = serde_json::from_slice(&read(&w, "metadata.json")).unwrap();
    wmeta["kind"] = json!("static");
    wmeta["marker_set"] = json!("mo");
    let v = upload(&app, &pid, form(read(&w, "pressure.apd"), Some(read(&w, "markers.trc")), wmeta)).await;
    let tid = v["trial"]["id"].as_str().unwrap().to_string();
    assert_eq!(app.drain().await, 2, "ingest and calibrate");
    let t: Value = get(&app, &format!("/v1/trials/{tid}")).await.json().await.unwrap();
    let cal_job = t["jobs"].as_array().unwrap().iter().find(|j| j["kind"] == "calibrate").expect("a calibrate job").clone();
    assert_eq!(cal_job["state"], "failed", "{cal_job}");
    assert_eq!(cal_job["error"]["code"], "calibration.not_still", "{cal_job}");
    assert!(cal_job["error"]["message"].as_str().unwrap().contains("stand"), "{cal_job}");
    problem(get(&app, &format!("/v1/patients/{pid}/calibration")).await, 404, "calibration.none").await;
    // unknown kind
    let mut bad = meta.clone();
    bad["kind"] = json!("running");
    let r = app
        .client
        .post(app.url(&format!("/v1/patients/{pid}/trials")))
        .bearer_auth(&app.admin_key)
        .multipart(form(read(&st, "pressure.apd"), Some(read(&st, "markers.trc")), bad))
        .send()
        .await
        .unwrap();
    let p = problem(r, 422, "metadata.invalid").await;
    assert_eq!(p["field"], "kind", "{p}");
    app.stop().await;
}

both_backends!(static_trials_that_cannot_calibrate);
