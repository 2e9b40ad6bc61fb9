//! Faults: the database away (a proxy that drops connections), the server
//! killed during uploads, the upload storage full. Nothing accepted is lost,
//! nothing half stored, clear 5xx problem bodies meanwhile. Bounded: each
//! test runs a few seconds.
#![cfg(feature = "service")]

mod common;
use common::{footscan_walk, fresh_database, problem, Backend, TempDir, TestApp};
use podokin::store::Db;
use reqwest::multipart::{Form, Part};
use serde_json::json;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::net::{TcpListener, TcpStream};

/// A TCP proxy to Postgres that can be switched off: when off it closes
/// every connection and refuses new ones.
struct Proxy {
    port: u16,
    up: Arc<AtomicBool>,
    generation: tokio::sync::watch::Sender<u64>,
}

impl Proxy {
    async fn start(target: &str) -> Proxy {
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let port = listener.local_addr().unwrap().port();
        let up = Arc::new(AtomicBool::new(true));
        let (generation, gen_rx) = tokio::sync::watch::channel(0u64);
        let target = target.to_string();
        let up2 = up.clone();
        tokio::spawn(async move {
            loop {
                let Ok((inbound, _)) = listener.accept().await else { break };
                if !up2.load(Ordering::SeqCst) {
                    drop(inbound);
                    continue;
                }
                let target = target.clone();
                let mut gen = gen_rx.clone();
                gen.borrow_and_update();
                tokio::spawn(async move {
                    let Ok(outbound) = TcpStream::connect(&target).await else { return };
                    let (mut ri, mut wi) = inbound.into_split();
                    let (mut ro, mut wo) = outbound.into_split();
                    tokio::select! {
                        _ = tokio::io::copy(&mut ri, &mut wo) => {}
                        _ = tokio::io::copy(&mut ro, &mut wi) => {}
                        _ = gen.changed() => {}
                    }
                });
            }
        });
        Proxy { port, up, generation }
    }

    fn set_up(&self, up: bool) {
        self.up.store(up, Ordering::SeqCst);
        if !up {
            self.generation.send_modify(|g| *g += 1);
        }
    }
}

fn upload_form(tag: &str) -> Form {
    Form::new()
        .part("pressure", Part::bytes(footscan_walk()).file_name(format!("{tag}.apd")))
        .text("metadata", json!({"side": "R", "condition": tag}).to_string())
}

/// Postgres goes away behind a proxy: reads and uploads answer 503 problem
/// bodies with nothing stored, /readyz says not ready, and all recovers.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn database_outage_gives_503_and_recovers() {
    let (url, _dir, pg) = fresh_database(Backend::Postgres).await;
    let proxy = Proxy::start("127.0.0.1:5432").await;
    let proxied = url.replacen("127.0.0.1:5432", &format!("127.0.0.1:{}", proxy.port), 1);
    assert_ne!(proxied, url, "the test Postgres URL must point at 127.0.0.1:5432");
    let direct = Db::connect(&url, 2).await.unwrap();
    direct.migrate().await.unwrap();
    let (_clinic, key) = direct.create_clinic("c").await.unwrap();
    let db = podokin::store::Db { pool: sqlx::any::AnyPoolOptions::new().max_connections(4).acquire_timeout(Duration::from_secs(2)).connect(&proxied).await.unwrap(), backend: podokin::store::Backend::Postgres };
    let cfg = common::test_config(&proxied);
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let base = format!("http://{}", listener.local_addr().unwrap());
    let state = podokin::api::AppState::new(db.clone(), cfg.clone(), podokin::jobs::Wakeup::default());
    tokio::spawn(podokin::api::serve(listener, state, std::future::pending()));
    let client = reqwest::Client::new();
    let r = client.post(format!("{base}/v1/patients")).bearer_auth(&key).json(&json!({"external_ref": "A", "body_mass_kg": 70})).send().await.unwrap();
    assert_eq!(r.status(), 201);
    let pid = r.json::<serde_json::Value>().await.unwrap()["id"].as_str().unwrap().to_string();

    proxy.set_up(false);
    let start = Instant::now();
    let r = client.get(format!("{base}/readyz")).send().await.unwrap();
    problem(r, 503, "store.unavailable").await;
    let r = client.get(format!("{base}/v1/patients")).bearer_auth(&key).send().await.unwrap();
    problem(r, 503, "store.unavailable").await;
    let r = client.post(format!("{base}/v1/patients/{pid}/trials")).bearer_auth(&key).multipart(upload_form("outage")).send().await.unwrap();
    let v = problem(r, 503, "store.unavailable").await;
    assert!(v["detail"].as_str().unwrap().contains("Nothing was stored"));
    assert!(start.elapsed() < Duration::from_secs(20), "503s come within the pool's acquire timeout");
    let (n,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM trial").fetch_one(&direct.pool).await.unwrap();
    assert_eq!(n, 0);

    proxy.set_up(true);
    let start = Instant::now();
    loop {
        let r = client.get(format!("{base}/readyz")).send().await.unwrap();
        if r.status() == 200 {
            break;
        }
        assert!(start.elapsed() < Duration::from_secs(30), "did not recover");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let r = client.post(format!("{base}/v1/patients/{pid}/trials")).bearer_auth(&key).multipart(upload_form("after")).send().await.unwrap();
    assert_eq!(r.status(), 202);
    podokin::jobs::drain(&db, &cfg).await.unwrap();
    let (n,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM job WHERE state = 'succeeded'").fetch_one(&direct.pool).await.unwrap();
    assert_eq!(n, 1);
    db.pool.close().await;
    direct.pool.close().await;
    if let Some(name) = pg {
        common::drop_pg(&name).await;
    }
}

/// A child process killed when dropped, so a failing test leaks no server.
struct KillOnDrop(Child);

impl KillOnDrop {
    fn kill(&mut self) -> std::io::Result<()> {
        self.0.kill()?;
        let _ = self.0.wait();
        Ok(())
    }
}

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn spawn_server(url: &str, port: u16) -> KillOnDrop {
    KillOnDrop(Command::new(env!("CARGO_BIN_EXE_podokin"))
        .args(["serve", "--database-url", url, "--bind", &format!("127.0.0.1:{port}"), "--workers", "1", "--lease-seconds", "1", "--heartbeat-seconds", "0.2", "--poll-ms", "50"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn podokin serve"))
}

async fn wait_ready(client: &reqwest::Client, base: &str) {
    let start = Instant::now();
    while client.get(format!("{base}/readyz")).send().await.map(|r| r.status() != 200).unwrap_or(true) {
        assert!(start.elapsed() < Duration::from_secs(30), "server did not start");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// The server is killed (SIGKILL) while uploads stream in, then restarted:
/// every upload that got a 202 is there with its files and its job, which
/// finishes; no trial is half stored.
async fn server_killed_during_uploads(b: Backend) {
    let (url, _dir, pg) = fresh_database(b).await;
    let db = Db::connect(&url, 4).await.unwrap();
    db.migrate().await.unwrap();
    let (_clinic, key) = db.create_clinic("c").await.unwrap();
    let port = TcpListener::bind("127.0.0.1:0").await.unwrap().local_addr().unwrap().port();
    let base = format!("http://127.0.0.1:{port}");
    let client = reqwest::Client::builder().timeout(Duration::from_secs(10)).build().unwrap();
    let mut server = spawn_server(&url, port);
    wait_ready(&client, &base).await;
    let r = client.post(format!("{base}/v1/patients")).bearer_auth(&key).json(&json!({"external_ref": "A", "body_mass_kg": 70})).send().await.unwrap();
    let pid = r.json::<serde_json::Value>().await.unwrap()["id"].as_str().unwrap().to_string();
    let accepted = Arc::new(tokio::sync::Mutex::new(Vec::<String>::new()));
    let mut tasks = Vec::new();
    for c in 0..4 {
        let (client, base, key, pid, accepted) = (client.clone(), base.clone(), key.clone(), pid.clone(), accepted.clone());
        tasks.push(tokio::spawn(async move {
            for i in 0..15 {
                let r = client.post(format!("{base}/v1/patients/{pid}/trials")).bearer_auth(&key).multipart(upload_form(&format!("c{c}-{i}"))).send().await;
                match r {
                    Ok(r) if r.status() == 202 => {
                        let v: serde_json::Value = match r.json().await { Ok(v) => v, Err(_) => continue };
                        accepted.lock().await.push(v["trial"]["id"].as_str().unwrap_or_default().to_string());
                    }
                    _ => tokio::time::sleep(Duration::from_millis(20)).await,
                }
            }
        }));
    }
    // Kill once a few uploads were accepted, while the others stream.
    let start = Instant::now();
    while accepted.lock().await.len() < 5 && start.elapsed() < Duration::from_secs(60) {
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    server.kill().unwrap();
    let killed_after = accepted.lock().await.len();
    tokio::time::sleep(Duration::from_millis(200)).await;
    let mut server = spawn_server(&url, port);
    for t in tasks {
        let _ = t.await;
    }
    wait_ready(&client, &base).await;
    let accepted = accepted.lock().await.clone();
    assert!(killed_after > 0, "some uploads were accepted before the kill");
    // Every accepted trial is complete: files and an ingest job.
    for id in &accepted {
        let (files,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM trial_file WHERE trial_id = $1").bind(id).fetch_one(&db.pool).await.unwrap();
        assert_eq!(files, 1, "trial {id} lost its file");
    }
    let (orphans,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM trial t WHERE NOT EXISTS (SELECT 1 FROM job j WHERE j.trial_id = t.id) OR NOT EXISTS (SELECT 1 FROM trial_file f WHERE f.trial_id = t.id)").fetch_one(&db.pool).await.unwrap();
    assert_eq!(orphans, 0, "no half-stored trial");
    // The restarted server's worker finishes every job, each once.
    let start = Instant::now();
    while db.unfinished_jobs().await.unwrap() > 0 {
        assert!(start.elapsed() < Duration::from_secs(60), "jobs not finished after restart");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let (trials,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM trial").fetch_one(&db.pool).await.unwrap();
    let (ok,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM job WHERE state = 'succeeded'").fetch_one(&db.pool).await.unwrap();
    let (results,): (i64,) = sqlx::query_as("SELECT COUNT(DISTINCT job_id) FROM result").fetch_one(&db.pool).await.unwrap();
    assert!(trials as usize >= accepted.len());
    assert_eq!(ok, trials);
    assert_eq!(results, trials);
    server.kill().unwrap();
    db.pool.close().await;
    if let Some(name) = pg {
        common::drop_pg(&name).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn server_killed_during_uploads_sqlite() {
    server_killed_during_uploads(Backend::Sqlite).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn server_killed_during_uploads_postgres() {
    server_killed_during_uploads(Backend::Postgres).await
}

/// The database sits on a 3 MB tmpfs (never the machine's disk); uploads
/// fill it: each answer is a 202 or a 507 problem body, accepted uploads stay
/// whole, and nothing is half stored. Skipped (printed) where tmpfs cannot be
/// mounted (not root).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn full_storage_is_507_and_stores_nothing_partial() {
    let dir = TempDir::new("tmpfs");
    let mounted = Command::new("mount").args(["-t", "tmpfs", "-o", "size=3m", "tmpfs", dir.0.to_str().unwrap()]).status().map(|s| s.success()).unwrap_or(false);
    if !mounted {
        println!("SKIPPED: cannot mount a tmpfs here (needs root)");
        return;
    }
    struct Unmount(std::path::PathBuf);
    impl Drop for Unmount {
        fn drop(&mut self) {
            let _ = Command::new("umount").arg(&self.0).status();
        }
    }
    let _guard = Unmount(dir.0.clone());
    let url = format!("sqlite://{}/podokin.db", dir.0.display());
    let app = TestApp::spawn_with(Backend::Sqlite, |_| {}).await;
    // A second app on the tmpfs database, sharing the test harness' client.
    let db = Db::connect(&url, 4).await.unwrap();
    db.migrate().await.unwrap();
    let (_c, key) = db.create_clinic("c").await.unwrap();
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let base = format!("http://{}", listener.local_addr().unwrap());
    let state = podokin::api::AppState::new(db.clone(), common::test_config(&url), podokin::jobs::Wakeup::default());
    tokio::spawn(podokin::api::serve(listener, state, std::future::pending()));
    let r = app.client.post(format!("{base}/v1/patients")).bearer_auth(&key).json(&json!({"external_ref": "A", "body_mass_kg": 70})).send().await.unwrap();
    let pid = r.json::<serde_json::Value>().await.unwrap()["id"].as_str().unwrap().to_string();
    let (mut accepted, mut full) = (0, 0);
    for i in 0..200 {
        let r = app.client.post(format!("{base}/v1/patients/{pid}/trials")).bearer_auth(&key).multipart(upload_form(&format!("f{i}"))).send().await.unwrap();
        match r.status().as_u16() {
            202 => accepted += 1,
            _ => {
                problem(r, 507, "store.full").await;
                full += 1;
                if full >= 3 {
                    break;
                }
            }
        }
    }
    assert!(accepted > 0 && full > 0, "accepted {accepted}, full {full}");
    let (trials,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM trial").fetch_one(&db.pool).await.unwrap();
    let (files,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM trial_file").fetch_one(&db.pool).await.unwrap();
    let (jobs,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM job").fetch_one(&db.pool).await.unwrap();
    assert_eq!((trials, files, jobs), (accepted, accepted, accepted));
    db.pool.close().await;
    app.stop().await;
}

fn spawn_worker(url: &str) -> KillOnDrop {
    KillOnDrop(Command::new(env!("CARGO_BIN_EXE_podokin"))
        .args(["worker", "--database-url", url, "--workers", "1", "--lease-seconds", "2", "--heartbeat-seconds", "0.2", "--poll-ms", "50"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn podokin worker"))
}

/// The short synthetic trial of seed 11, right foot (common::short_synthetic_trial).
fn short_synthetic_trial(dir: &std::path::Path) -> Form {
    common::short_synthetic_trial(dir, 11, podokin::recording::Side::R)
}

/// A real `podokin worker` (pool of 1) is killed (SIGKILL) in the middle of
/// an `estimate` job (running, past the contact fit, into the per-frame
/// estimation); a second worker process re-claims it after the lease
/// expires and finishes it: succeeded on attempt 2, exactly one
/// `kinematics` result for the trial, no job with two results, the ingest
/// job not re-run and no second estimate job queued.
async fn worker_killed_mid_estimate(b: Backend) {
    let app = TestApp::spawn(b).await;
    let pid = app.patient(&app.admin_key, "KILL-EST").await;
    let dir = TempDir::new("kill-est");
    let r = app.client.post(app.url(&format!("/v1/patients/{pid}/trials"))).bearer_auth(&app.admin_key).multipart(short_synthetic_trial(&dir.0)).send().await.unwrap();
    assert_eq!(r.status(), 202, "{}", r.text().await.unwrap_or_default());
    let tid = r.json::<serde_json::Value>().await.unwrap()["trial"]["id"].as_str().unwrap().to_string();
    let t0 = Instant::now();
    let mut first = spawn_worker(&app.database_url);
    // The worker ingests the trial, which queues the estimate.
    let job_id = loop {
        let row: Option<(String,)> = sqlx::query_as("SELECT id FROM job WHERE trial_id = $1 AND kind = 'estimate'").bind(&tid).fetch_optional(&app.db.pool).await.unwrap();
        if let Some((id,)) = row {
            break id;
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "the worker never queued the estimate");
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    // Poll it over HTTP until it runs with progress past the contact fit
    // (0.02 + 0.96 * 0.1: the per-frame estimation has started).
    let progress_at_kill = loop {
        let j: serde_json::Value = app.client.get(app.url(&format!("/v1/jobs/{job_id}"))).bearer_auth(&app.admin_key).send().await.unwrap().json().await.unwrap();
        assert_ne!(j["state"], "succeeded", "the estimate finished before it could be killed; make the trial longer");
        let p = j["progress"].as_f64().unwrap_or(0.0);
        if j["state"] == "running" && p > 0.12 {
            break p;
        }
        assert!(t0.elapsed() < Duration::from_secs(90), "the estimate never got under way: {j}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    first.kill().expect("kill -9");
    let killed_at = t0.elapsed();
    let (state, attempts, results): (String, i64, i64) = {
        let (s, a): (String, i64) = sqlx::query_as("SELECT state, attempts FROM job WHERE id = $1").bind(&job_id).fetch_one(&app.db.pool).await.unwrap();
        let (n,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM result WHERE job_id = $1").bind(&job_id).fetch_one(&app.db.pool).await.unwrap();
        (s, a, n)
    };
    assert_eq!((state.as_str(), attempts, results), ("running", 1, 0), "killed mid-estimate, nothing stored yet");
    let mut second = spawn_worker(&app.database_url);
    loop {
        let j: serde_json::Value = app.client.get(app.url(&format!("/v1/jobs/{job_id}"))).bearer_auth(&app.admin_key).send().await.unwrap().json().await.unwrap();
        if j["state"] != "running" && j["state"] != "queued" {
            assert_eq!(j["state"], "succeeded", "{j}");
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(180), "the estimate was not finished by the second worker: {j}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    println!(
        "{b:?}: killed at progress {progress_at_kill:.2} after {:.1} s; finished by the second worker after {:.1} s",
        killed_at.as_secs_f64(),
        t0.elapsed().as_secs_f64()
    );
    // Let the second worker finish anything else it might (wrongly) start.
    tokio::time::sleep(Duration::from_millis(300)).await;
    second.kill().expect("kill the second worker");
    let jobs: Vec<(String, String, i64)> = sqlx::query_as("SELECT kind, state, attempts FROM job WHERE trial_id = $1 ORDER BY created_ms").bind(&tid).fetch_all(&app.db.pool).await.unwrap();
    assert_eq!(jobs, [("ingest".to_string(), "succeeded".to_string(), 1), ("estimate".to_string(), "succeeded".to_string(), 2)], "{jobs:?}");
    let (kinematics,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM result WHERE trial_id = $1 AND kind = 'kinematics'").bind(&tid).fetch_one(&app.db.pool).await.unwrap();
    assert_eq!(kinematics, 1, "exactly one kinematics result");
    let (dups,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM (SELECT job_id FROM result GROUP BY job_id HAVING COUNT(*) > 1) d").fetch_one(&app.db.pool).await.unwrap();
    assert_eq!(dups, 0, "no job has two results");
    assert_eq!(app.count("result").await, 2, "pressure analysis + kinematics");
    let r = app.client.get(app.url(&format!("/v1/trials/{tid}/kinematics"))).bearer_auth(&app.admin_key).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let k: serde_json::Value = r.json().await.unwrap();
    assert!(k["frames"].as_array().is_some_and(|f| !f.is_empty()), "kinematics frames");
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn worker_killed_mid_estimate_sqlite() {
    worker_killed_mid_estimate(Backend::Sqlite).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn worker_killed_mid_estimate_postgres() {
    worker_killed_mid_estimate(Backend::Postgres).await
}

/// A real `podokin worker` (pool of 1) is killed (SIGKILL) in the middle of
/// a `predict` sweep (barefoot + 7 insoles over the estimated stance,
/// running, past the reference torques and into the simulations); a second worker process
/// re-claims it after the lease expires and runs the sweep again from the
/// start: succeeded on attempt 2, exactly one `insole_predictions` result,
/// no job with two results, nothing else queued or re-run.
async fn worker_killed_mid_sweep(b: Backend) {
    let app = TestApp::spawn(b).await;
    let pid = app.patient(&app.admin_key, "KILL-SWEEP").await;
    let dir = TempDir::new("kill-sweep");
    let r = app.client.post(app.url(&format!("/v1/patients/{pid}/trials"))).bearer_auth(&app.admin_key).multipart(short_synthetic_trial(&dir.0)).send().await.unwrap();
    assert_eq!(r.status(), 202, "{}", r.text().await.unwrap_or_default());
    let tid = r.json::<serde_json::Value>().await.unwrap()["trial"]["id"].as_str().unwrap().to_string();
    // Ingest and estimate in-process: the kill is about the sweep.
    assert_eq!(app.drain().await, 2, "ingest, then estimate");
    // Enough insoles that the sweep outlasts the poll (on the estimated
    // sole with pads 3 simulations once finished within the second the
    // test used to wait).
    let insoles = json!({"insoles": [{"bending": 10, "torsion": 1}, {"bending": 90, "torsion": 6}, {"bending": 30, "torsion": 2}, {"bending": 50, "torsion": 3}, {"bending": 70, "torsion": 4}, {"bending": 20, "torsion": 5}, {"bending": 60, "torsion": 1}]});
    let r = app.client.post(app.url(&format!("/v1/trials/{tid}/insole-predictions"))).bearer_auth(&app.admin_key).json(&insoles).send().await.unwrap();
    assert_eq!(r.status(), 202, "{}", r.text().await.unwrap_or_default());
    let job_id = r.json::<serde_json::Value>().await.unwrap()["id"].as_str().unwrap().to_string();
    let t0 = Instant::now();
    let mut first = spawn_worker(&app.database_url);
    // Poll over HTTP until the sweep runs with progress (0.05 once the
    // reference torques are done and the simulations start; + 0.95 / 8 per
    // finished simulation), then let the simulations run a moment.
    let progress_at_kill = loop {
        let j: serde_json::Value = app.client.get(app.url(&format!("/v1/jobs/{job_id}"))).bearer_auth(&app.admin_key).send().await.unwrap().json().await.unwrap();
        assert_ne!(j["state"], "succeeded", "the sweep finished before it could be killed; add insoles");
        let p = j["progress"].as_f64().unwrap_or(0.0);
        if j["state"] == "running" && p > 0.0 {
            tokio::time::sleep(Duration::from_millis(200)).await;
            break p;
        }
        assert!(t0.elapsed() < Duration::from_secs(120), "the sweep never got under way: {j}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    first.kill().expect("kill -9");
    let killed_at = t0.elapsed();
    let (state, attempts): (String, i64) = sqlx::query_as("SELECT state, attempts FROM job WHERE id = $1").bind(&job_id).fetch_one(&app.db.pool).await.unwrap();
    let (stored,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM result WHERE job_id = $1").bind(&job_id).fetch_one(&app.db.pool).await.unwrap();
    assert_eq!((state.as_str(), attempts, stored), ("running", 1, 0), "killed mid-sweep, nothing stored yet");
    let mut second = spawn_worker(&app.database_url);
    let j = loop {
        let j: serde_json::Value = app.client.get(app.url(&format!("/v1/jobs/{job_id}"))).bearer_auth(&app.admin_key).send().await.unwrap().json().await.unwrap();
        if j["state"] != "running" && j["state"] != "queued" {
            break j;
        }
        assert!(t0.elapsed() < Duration::from_secs(300), "the sweep was not finished by the second worker: {j}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    assert_eq!((j["state"].as_str(), j["attempts"].as_i64()), (Some("succeeded"), Some(2)), "{j}");
    println!(
        "{b:?}: sweep killed at progress {progress_at_kill:.2} after {:.1} s; finished by the second worker after {:.1} s",
        killed_at.as_secs_f64(),
        t0.elapsed().as_secs_f64()
    );
    tokio::time::sleep(Duration::from_millis(300)).await;
    second.kill().expect("kill the second worker");
    let jobs: Vec<(String, String, i64)> = sqlx::query_as("SELECT kind, state, attempts FROM job WHERE trial_id = $1 ORDER BY created_ms").bind(&tid).fetch_all(&app.db.pool).await.unwrap();
    assert_eq!(
        jobs,
        [("ingest".to_string(), "succeeded".to_string(), 1), ("estimate".to_string(), "succeeded".to_string(), 1), ("predict".to_string(), "succeeded".to_string(), 2)],
        "{jobs:?}"
    );
    let (predictions,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM result WHERE trial_id = $1 AND kind = 'insole_predictions'").bind(&tid).fetch_one(&app.db.pool).await.unwrap();
    assert_eq!(predictions, 1, "exactly one insole_predictions result");
    let (dups,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM (SELECT job_id FROM result GROUP BY job_id HAVING COUNT(*) > 1) d").fetch_one(&app.db.pool).await.unwrap();
    assert_eq!(dups, 0, "no job has two results");
    let r = app.client.get(app.url(&format!("/v1/trials/{tid}/insole-predictions"))).bearer_auth(&app.admin_key).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let v: serde_json::Value = r.json().await.unwrap();
    assert_eq!(v["insoles"].as_array().map(Vec::len), Some(7), "every insole predicted");
    app.stop().await;
}

/// How many trials' sweeps the insole study `job_id` has stored.
async fn study_sweeps_stored(db: &Db, job_id: &str) -> i64 {
    let (n,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM study_sweep WHERE job_id = $1")
        .bind(job_id)
        .fetch_one(&db.pool)
        .await
        .unwrap();
    n
}

/// A real `podokin worker` is killed (SIGKILL) in the middle of an
/// `insole_study` job over three trials (two patients), once at least one
/// trial's sweep is stored and before the last; a second worker re-claims
/// the job after the lease expires and simulates only the trials not yet
/// stored: succeeded on attempt 2, one stored sweep per trial (none done
/// twice), the result says which trials were resumed, and its simulation
/// count is that of the others.
async fn worker_killed_mid_study(b: Backend) {
    let app = TestApp::spawn(b).await;
    let a = app.patient(&app.admin_key, "KILL-STUDY-A").await;
    let bp = app.patient(&app.admin_key, "KILL-STUDY-B").await;
    let mut trials = Vec::new();
    for (pid, seed) in [(&a, 11), (&a, 13), (&bp, 12)] {
        let dir = TempDir::new(&format!("kill-study-{seed}"));
        let form = common::short_synthetic_trial(&dir.0, seed, podokin::recording::Side::R);
        let r = app.client.post(app.url(&format!("/v1/patients/{pid}/trials"))).bearer_auth(&app.admin_key).multipart(form).send().await.unwrap();
        assert_eq!(r.status(), 202, "{}", r.text().await.unwrap_or_default());
        trials.push(r.json::<serde_json::Value>().await.unwrap()["trial"]["id"].as_str().unwrap().to_string());
    }
    assert_eq!(app.drain().await, 6, "three ingests, three estimates");
    let insoles: Vec<serde_json::Value> = (1..=5).map(|k| json!({"bending": 15 * k, "torsion": k})).collect();
    let r = app.client.post(app.url("/v1/cohort/insole-study")).bearer_auth(&app.admin_key).json(&json!({"insoles": insoles})).send().await.unwrap();
    assert_eq!(r.status(), 202, "{}", r.text().await.unwrap_or_default());
    let job_id = r.json::<serde_json::Value>().await.unwrap()["id"].as_str().unwrap().to_string();
    let t0 = Instant::now();
    let mut first = spawn_worker(&app.database_url);
    while study_sweeps_stored(&app.db, &job_id).await == 0 {
        assert!(t0.elapsed() < Duration::from_secs(120), "no trial of the study finished");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    first.kill().expect("kill -9");
    let kept = study_sweeps_stored(&app.db, &job_id).await;
    let (state, attempts): (String, i64) = sqlx::query_as("SELECT state, attempts FROM job WHERE id = $1").bind(&job_id).fetch_one(&app.db.pool).await.unwrap();
    assert_eq!((state.as_str(), attempts), ("running", 1), "killed mid-study");
    assert!((1..3).contains(&kept), "killed after {kept} of 3 trials: add insoles");
    let mut second = spawn_worker(&app.database_url);
    let j = loop {
        let j: serde_json::Value = app.client.get(app.url(&format!("/v1/jobs/{job_id}"))).bearer_auth(&app.admin_key).send().await.unwrap().json().await.unwrap();
        if j["state"] != "running" && j["state"] != "queued" {
            break j;
        }
        assert!(t0.elapsed() < Duration::from_secs(300), "the study was not finished by the second worker: {j}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    second.kill().expect("kill the second worker");
    assert_eq!((j["state"].as_str(), j["attempts"].as_i64()), (Some("succeeded"), Some(2)), "{j}");
    let per_trial: Vec<(String, i64)> = sqlx::query_as(
        "SELECT trial_id, COUNT(*) FROM study_sweep WHERE job_id = $1 GROUP BY trial_id ORDER BY trial_id",
    )
    .bind(&job_id)
    .fetch_all(&app.db.pool)
    .await
    .unwrap();
    let mut want: Vec<(String, i64)> = trials.iter().map(|t| (t.clone(), 1)).collect();
    want.sort();
    assert_eq!(per_trial, want, "every trial's sweep kept");
    let r = app.client.get(app.url(&format!("/v1/cohort/insole-study/{job_id}"))).bearer_auth(&app.admin_key).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let v: serde_json::Value = r.json().await.unwrap();
    let resumed = v["trials"].as_array().unwrap().iter().filter(|t| t["resumed"] == true).count() as i64;
    assert_eq!(resumed, kept, "the second attempt read back what the first stored: {}", v["trials"]);
    assert_eq!(v["simulations"].as_i64(), Some((3 - kept) * 6), "only the other trials simulated");
    assert_eq!((v["study"]["n_subjects"].as_i64(), v["study"]["n_trials"].as_i64()), (Some(2), Some(3)));
    println!("{b:?}: study killed after {kept} of 3 trials; finished by the second worker after {:.1} s", t0.elapsed().as_secs_f64());
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[cfg_attr(debug_assertions, ignore = "18 stance simulations: minutes each in a debug build; run with --release")]
async fn worker_killed_mid_study_sqlite() {
    worker_killed_mid_study(Backend::Sqlite).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[cfg_attr(debug_assertions, ignore = "18 stance simulations: minutes each in a debug build; run with --release")]
async fn worker_killed_mid_study_postgres() {
    worker_killed_mid_study(Backend::Postgres).await
}

// A debug-build stance simulation takes minutes of CPU (measured: over 3
// min each on this machine), so the sweep kill runs in optimised builds:
// `cargo test --release --test faults worker_killed_mid_sweep`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[cfg_attr(debug_assertions, ignore = "8 stance simulations after the kill: minutes each in a debug build; run with --release")]
async fn worker_killed_mid_sweep_sqlite() {
    worker_killed_mid_sweep(Backend::Sqlite).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[cfg_attr(debug_assertions, ignore = "8 stance simulations after the kill: minutes each in a debug build; run with --release")]
async fn worker_killed_mid_sweep_postgres() {
    worker_killed_mid_sweep(Backend::Postgres).await
}
