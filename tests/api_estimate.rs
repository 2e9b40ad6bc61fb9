//! Kinematics over HTTP, on SQLite and Postgres: a synthetic trial uploaded
//! as files (pressure, PiGe markers, GRF) comes back as kinematics close to
//! its truth; recordings the estimator cannot use are job errors with stable
//! codes, never angles.
#![cfg(feature = "service")]

mod common;
use common::{problem, test_data, Backend, TempDir, TestApp};
use reqwest::multipart::{Form, Part};
use serde_json::{json, Value};

const FOOT: [&str; 8] = ["ankle_angle", "subtalar_angle", "midtarsal_ap", "midtarsal_oblique", "tmt_ray1", "tmt_ray5", "mtp_flexion", "mtp_abduction"];

fn synth_form(dir: &std::path::Path, metadata: Option<Value>) -> Form {
    let read = |n: &str| std::fs::read(dir.join(n)).unwrap();
    let meta = metadata.map(|m| m.to_string()).unwrap_or_else(|| String::from_utf8(read("metadata.json")).unwrap());
    Form::new()
        .part("pressure", Part::bytes(read("pressure.apd")))
        .part("markers", Part::bytes(read("markers.trc")))
        .part("grf", Part::bytes(read("grf.mot")))
        .text("metadata", meta)
}

async fn upload(app: &TestApp, pid: &str, f: Form) -> Value {
    let r = app.client.post(app.url(&format!("/v1/patients/{pid}/trials"))).bearer_auth(&app.admin_key).multipart(f).send().await.unwrap();
    assert_eq!(r.status(), 202, "{}", r.text().await.unwrap());
    r.json().await.unwrap()
}

/// Truth q (deg) of the foot coordinates at each marker time, from truth.mot.
fn truth(dir: &std::path::Path) -> (Vec<f64>, Vec<Vec<f64>>) {
    let t = podokin::formats::read_mot(&std::fs::read(dir.join("truth.mot")).unwrap()).unwrap();
    let cols: Vec<usize> = FOOT.iter().map(|n| t.column_names.iter().position(|c| c == n).expect("truth column")).collect();
    let w = t.column_names.len();
    let rows = (0..t.times_s.len()).map(|k| cols.iter().map(|&c| t.rows[k * w + c]).collect()).collect();
    (t.times_s.clone(), rows)
}

/// Per foot coordinate, the estimate (the kinematics JSON `k`) and the
/// truth (truth.mot in `dir`) over the estimated frames that have a truth
/// row, deg.
fn estimate_and_truth(k: &Value, dir: &std::path::Path) -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
    let names: Vec<String> = serde_json::from_value(k["coordinate_names"].clone()).unwrap();
    let cols: Vec<usize> = FOOT.iter().map(|n| names.iter().position(|c| c == n).expect("a foot coordinate")).collect();
    let (t_true, q_true) = truth(dir);
    let mut est = vec![Vec::new(); FOOT.len()];
    let mut tru = vec![Vec::new(); FOOT.len()];
    for f in k["frames"].as_array().unwrap() {
        let t = f["time_s"].as_f64().unwrap();
        let Some(i) = t_true.iter().position(|x| (x - t).abs() < 1e-6) else { continue };
        for (c, &j) in cols.iter().enumerate() {
            est[c].push(f["q"][j].as_f64().unwrap().to_degrees());
            tru[c].push(q_true[i][c]);
        }
    }
    (est, tru)
}

async fn synthetic_trial_round_trip(b: Backend) {
    let app = TestApp::spawn(b).await;
    let pid = app.patient(&app.admin_key, "SYN-EST").await;
    let dir = TempDir::new("est");
    podokin::trial_folder::run_cli(&dir.0, 11, 1, Some(podokin::recording::Side::R), Some(podokin::synth::FootType::Normal)).unwrap();
    let v = upload(&app, &pid, synth_form(&dir.0, None)).await;
    let tid = v["trial"]["id"].as_str().unwrap().to_string();
    let r = app.client.get(app.url(&format!("/v1/trials/{tid}/kinematics"))).bearer_auth(&app.admin_key).send().await.unwrap();
    problem(r, 409, "result.pending").await.to_string();
    assert_eq!(app.drain().await, 2, "ingest, then estimate");
    let jobs: Vec<(String, String, Option<String>)> = sqlx::query_as("SELECT kind, state, error FROM job WHERE trial_id = $1 ORDER BY created_ms").bind(&tid).fetch_all(&app.db.pool).await.unwrap();
    assert_eq!(jobs.iter().map(|j| (j.0.as_str(), j.1.as_str())).collect::<Vec<_>>(), [("ingest", "succeeded"), ("estimate", "succeeded")], "{jobs:?}");
    let k: Value = app.client.get(app.url(&format!("/v1/trials/{tid}/kinematics"))).bearer_auth(&app.admin_key).send().await.unwrap().json().await.unwrap();
    let frames = k["frames"].as_array().unwrap();
    assert!(frames.len() > 50, "one row per marker frame of stance");
    let (est, tru) = estimate_and_truth(&k, &dir.0);
    let abs_err: Vec<Vec<f64>> = est.iter().zip(&tru).map(|(e, t)| e.iter().zip(t).map(|(a, b)| (a - b).abs()).collect()).collect();
    let mut report = Vec::new();
    let mut means = Vec::new();
    for (c, name) in FOOT.iter().enumerate() {
        let e = &abs_err[c];
        assert!(!e.is_empty());
        let mean = e.iter().sum::<f64>() / e.len() as f64;
        report.push(format!("{name}: mean |err| {mean:.2} deg"));
        means.push(mean);
    }
    println!("estimate over HTTP vs truth: {}", report.join(", "));
    // The docs/method.md 5 goal is defined on mean curves over trials
    // (`pige_goal_over_http` checks it on 20); one trial's own error also
    // carries its offsets, which the markers cannot see. This trial (seed
    // 11): 0.8-4.6 deg per coordinate, mean |err| per frame, over this
    // session's builds. The 8 deg bound fails a broken path (wrong
    // frames, units, swapped coordinates) and a clear loss of accuracy.
    for (name, mean) in FOOT.iter().zip(&means) {
        assert!(mean.is_finite() && *mean <= 8.0, "{name}: mean abs error {mean:.2} deg; all: {report:?}");
    }
    ligaments_over_http(&k, &dir.0);
    // Downloads.
    let mot = app.client.get(app.url(&format!("/v1/trials/{tid}/kinematics?format=mot"))).bearer_auth(&app.admin_key).send().await.unwrap().text().await.unwrap();
    let table = podokin::formats::read_mot(mot.as_bytes()).unwrap();
    assert!(table.in_degrees);
    assert_eq!(table.column_names.len(), 14);
    assert_eq!(table.times_s.len(), frames.len());
    let csv = app.client.get(app.url(&format!("/v1/trials/{tid}/kinematics?format=csv"))).bearer_auth(&app.admin_key).send().await.unwrap().text().await.unwrap();
    assert_eq!(csv.lines().count(), frames.len() + 1);
    app.stop().await;
}

/// The served ligament elongation (issue 20 item 4): all 36 ligaments,
/// equal to what `podokin::ligaments` computes from the served frames' pose
/// (the field is the product's, not a copy of something else), and its
/// peaks near the truth's (truth.mot through the same function): the
/// estimate's joint errors (above) move the peaks by a few % at most.
fn ligaments_over_http(k: &Value, dir: &std::path::Path) {
    use podokin::ligaments::{elongation_over_stance, LigamentElongations};
    let served: LigamentElongations = serde_json::from_value(k["ligaments"].clone()).expect("a ligaments field");
    let model = podokin::model::builtin_for_side(podokin::recording::Side::R);
    let mut ws = podokin::model::KinematicsWorkspace::new(&model);
    let q: Vec<Vec<f64>> = k["frames"].as_array().unwrap().iter().map(|f| serde_json::from_value(f["q"].clone()).unwrap()).collect();
    let again = elongation_over_stance(&model, q.iter().map(|x| x.as_slice()), &mut ws).unwrap();
    assert_eq!(served.ligaments.len(), 36);
    assert_eq!(served.frames, q.len());
    for (a, b) in served.ligaments.iter().zip(&again.ligaments) {
        assert_eq!(a.name, b.name);
        assert!((a.peak_pct - b.peak_pct).abs() < 1e-9 && (a.min_pct - b.min_pct).abs() < 1e-9, "{}: served {} / {}, recomputed {} / {}", a.name, a.peak_pct, a.min_pct, b.peak_pct, b.min_pct);
    }
    let table = podokin::formats::read_mot(&std::fs::read(dir.join("truth.mot")).unwrap()).unwrap();
    let q_true = podokin::moments::coordinates_from_mot(&model, &table).unwrap();
    let (t0, t1) = (served_time(k, 0), served_time(k, q.len() - 1));
    let in_stance: Vec<&[f64]> = table.times_s.iter().zip(&q_true).filter(|(t, _)| **t >= t0 - 1e-9 && **t <= t1 + 1e-9).map(|(_, q)| q.as_slice()).collect();
    let truth = elongation_over_stance(&model, in_stance.into_iter(), &mut ws).unwrap();
    let worst = served
        .ligaments
        .iter()
        .zip(&truth.ligaments)
        .map(|(a, b)| ((a.peak_pct - b.peak_pct).abs(), a.name.as_str()))
        .fold((0.0, ""), |w, x| if x.0 > w.0 { x } else { w });
    let mut diffs: Vec<(f64, &str, f64, f64)> = served.ligaments.iter().zip(&truth.ligaments).map(|(a, b)| ((a.peak_pct - b.peak_pct).abs(), a.name.as_str(), a.peak_pct, b.peak_pct)).collect();
    diffs.sort_by(|a, b| b.0.total_cmp(&a.0));
    let median = diffs[diffs.len() / 2].0;
    println!("ligament peaks over HTTP vs truth: largest difference {:.2} % ({}), median {median:.2} %; worst five (|diff|, name, estimate, truth): {:?}", worst.0, worst.1, &diffs[..5]);
    assert!(median <= LIGAMENT_MEDIAN_TOLERANCE_PCT, "median peak difference {median:.2} %");
    assert!(worst.0 <= LIGAMENT_PEAK_TOLERANCE_PCT, "{} differs from the truth's peak by {:.2} %", worst.1, worst.0);
}

/// The largest |peak elongation - truth's| over the 36 ligaments, % of the
/// neutral length, allowed on seed 11. Measured: 16.8 % (tarsometatarsal
/// plantar 1: 15.6 % estimated where the truth peaks at -1.2 %; short
/// ligaments across the TMT and midtarsal joints turn a 2-5 deg joint error
/// into tens of % of their 7-15 mm), median 1.4 %. docs/method.md says so.
const LIGAMENT_PEAK_TOLERANCE_PCT: f64 = 25.0;
/// The median of the same, allowed: 3 % (measured 1.4 %).
const LIGAMENT_MEDIAN_TOLERANCE_PCT: f64 = 3.0;

fn served_time(k: &Value, i: usize) -> f64 {
    k["frames"][i]["time_s"].as_f64().unwrap()
}

/// In-shoe recordings and plates posed away from the markers are job errors
/// with stable codes.
async fn unusable_recordings_are_job_errors(b: Backend) {
    let app = TestApp::spawn(b).await;
    let pid = app.patient(&app.admin_key, "SYN-ERR").await;
    let dir = TempDir::new("est-err");
    podokin::trial_folder::run_cli(&dir.0, 5, 1, Some(podokin::recording::Side::R), None).unwrap();
    // The plate 1 m away from where the markers walk.
    let shifted = json!({"side": "R", "condition": "barefoot", "marker_set": "pige",
        "plate_pose": {"origin": [0.0, 0.0, 1.0], "row_axis": [1, 0, 0], "col_axis": [0, 0, 1]}});
    let v = upload(&app, &pid, synth_form(&dir.0, Some(shifted))).await;
    let shifted_trial = v["trial"]["id"].as_str().unwrap().to_string();
    // An in-shoe recording with markers.
    let f = Form::new()
        .part("pressure", Part::bytes(std::fs::read(test_data("tekscan-asf/FrasP01L.asf")).unwrap()))
        .part("markers", Part::bytes(std::fs::read(dir.0.join("markers.trc")).unwrap()))
        .text("metadata", json!({"side": "L", "marker_set": "pige"}).to_string());
    let v = upload(&app, &pid, f).await;
    let in_shoe_trial = v["trial"]["id"].as_str().unwrap().to_string();
    app.drain().await;
    for (trial, code) in [(shifted_trial, "plate_pose.inconsistent"), (in_shoe_trial, "estimate.in_shoe")] {
        let (state, error): (String, Option<String>) = sqlx::query_as("SELECT state, error FROM job WHERE trial_id = $1 AND kind = 'estimate'").bind(&trial).fetch_one(&app.db.pool).await.unwrap();
        assert_eq!(state, "failed");
        let e: Value = serde_json::from_str(error.as_deref().unwrap()).unwrap();
        assert_eq!(e["code"], code, "{e}");
        assert!(!e["message"].as_str().unwrap().is_empty());
        let r = app.client.get(app.url(&format!("/v1/trials/{trial}/kinematics"))).bearer_auth(&app.admin_key).send().await.unwrap();
        problem(r, 409, "result.failed").await;
    }
    app.stop().await;
}

both_backends!(unusable_recordings_are_job_errors);

/// The long estimate runs once (SQLite); the Postgres path of the same jobs
/// is covered by `unusable_recordings_are_job_errors` and tests/queue.rs.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn synthetic_trial_round_trip_sqlite() {
    synthetic_trial_round_trip(Backend::Sqlite).await
}

/// The goal over HTTP: 20 synthetic trials (seeds 1000-1019, the
/// accuracy table's, each its own subject) uploaded as files (APD, TRC,
/// GRF .mot, metadata with the PiGe set) come back as kinematics whose
/// mean curves are compared with their truth (truth.mot) per foot
/// coordinate (docs/method.md 5, `accuracy::metrics`; the goal is
/// defined over trials, so one trial alone cannot show it). Asserted: the
/// whole goal on all 8, mean |diff| <= 3 deg, |max a - max b| <= 5 deg and
/// withinstd >= 75 %. (Before the standing-sole prior of the contact
/// refinement, midtarsal AP's withinstd was 58 % here: its mean curve sat
/// ~3 deg nearer neutral than the truth's; docs/accuracy.md.)
async fn pige_goal_over_http(b: Backend) {
    use podokin::accuracy::metrics;
    use podokin::outcomes::normalise;
    let app = TestApp::spawn(b).await;
    let pid = app.patient(&app.admin_key, "SYN-GOAL").await;
    let mut trials = Vec::new();
    for seed in 1000..1020 {
        let dir = TempDir::new(&format!("goal-{seed}"));
        podokin::trial_folder::run_cli(&dir.0, seed, 1, None, None).unwrap();
        let v = upload(&app, &pid, synth_form(&dir.0, None)).await;
        trials.push((v["trial"]["id"].as_str().unwrap().to_string(), dir));
    }
    assert_eq!(app.drain().await, 40, "ingest and estimate per trial");
    // est[c][trial], truth[c][trial]: 101-point curves, deg
    let mut est = vec![Vec::new(); FOOT.len()];
    let mut tru = vec![Vec::new(); FOOT.len()];
    for (tid, dir) in &trials {
        let k: Value = app
            .client
            .get(app.url(&format!("/v1/trials/{tid}/kinematics")))
            .bearer_auth(&app.admin_key)
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        let (e, t) = estimate_and_truth(&k, &dir.0);
        let frames = k["frames"].as_array().map_or(0, Vec::len);
        assert_eq!(e[0].len(), frames, "{tid}: a truth row at every estimated frame");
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
        .map(|(n, m)| {
            format!(
                "{n}: {:.0} % / {:.1} / {:.1} deg",
                m.withinstd_pct, m.mean_deg, m.peak_deg
            )
        })
        .collect();
    println!(
        "PiGe over HTTP, 20 trials, withinstd / mean / peak: {}",
        report.join(", ")
    );
    for (name, m) in FOOT.iter().zip(&per) {
        assert!(
            m.mean_deg <= podokin::accuracy::GOAL_MEAN_DEG
                && m.peak_deg <= podokin::accuracy::GOAL_PEAK_DEG,
            "{name} misses the PiGe error goal: {m:?}; all: {report:?}"
        );
        assert!(
            m.withinstd_pct >= podokin::accuracy::GOAL_WITHINSTD_PCT,
            "{name}: withinstd {:.0} %; all: {report:?}",
            m.withinstd_pct
        );
    }
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[cfg_attr(
    debug_assertions,
    ignore = "20 estimates: cargo test --release --test api_estimate"
)]
async fn pige_error_goal_over_http_sqlite() {
    pige_goal_over_http(Backend::Sqlite).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[cfg_attr(
    debug_assertions,
    ignore = "20 estimates: cargo test --release --test api_estimate"
)]
async fn pige_error_goal_over_http_postgres() {
    pige_goal_over_http(Backend::Postgres).await
}
