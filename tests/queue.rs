//! The durable job queue: exactly-once completion across worker pools and
//! processes, fencing, retries, attempt limits, cancellation.
#![cfg(feature = "service")]

mod common;
use common::{fresh_database, test_config, Backend, TestApp};
use podokin::store::{Db, LeaseCheck};
use serde_json::json;
use std::time::{Duration, Instant};

async fn wait_until_finished(db: &Db, timeout: Duration) {
    let start = Instant::now();
    while db.unfinished_jobs().await.unwrap() > 0 {
        assert!(start.elapsed() < timeout, "jobs did not finish within {timeout:?}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Two worker pools (two workers each) on one database run 200 jobs; every
/// job succeeds once and leaves exactly one result.
async fn two_pools_run_each_job_once(b: Backend) {
    let app = TestApp::spawn(b).await;
    let mut ids = Vec::new();
    for i in 0..200 {
        ids.push(app.db.enqueue(&app.clinic_id, None, podokin::store::JobKind::Diagnostic, &json!({"duration_ms": i % 3}), 3).await.unwrap());
    }
    let (tx, rx) = tokio::sync::watch::channel(false);
    let mut handles = Vec::new();
    for pool in ["pool-a", "pool-b"] {
        let mut cfg = app.cfg.clone();
        cfg.jobs.workers = 2;
        cfg.jobs.worker_name = pool.into();
        let db = Db::connect(&app.database_url, 6).await.unwrap();
        handles.extend(podokin::jobs::spawn_pool(db, cfg, podokin::jobs::Wakeup::default(), rx.clone()));
    }
    wait_until_finished(&app.db, Duration::from_secs(120)).await;
    let _ = tx.send(true);
    for h in handles {
        h.await.unwrap();
    }
    let (succeeded,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM job WHERE state = 'succeeded' AND attempts = 1").fetch_one(&app.db.pool).await.unwrap();
    assert_eq!(succeeded, 200);
    let (results, distinct): (i64, i64) = sqlx::query_as("SELECT COUNT(*), COUNT(DISTINCT job_id) FROM result").fetch_one(&app.db.pool).await.unwrap();
    assert_eq!((results, distinct), (200, 200));
    app.stop().await;
}

/// A completion with a stale fencing token is refused.
async fn stale_token_cannot_complete(b: Backend) {
    let app = TestApp::spawn(b).await;
    let id = app.db.enqueue(&app.clinic_id, None, podokin::store::JobKind::Diagnostic, &json!({}), 3).await.unwrap();
    let first = app.db.claim("worker-a", 1).await.unwrap().expect("claim");
    assert_eq!(first.id, id);
    tokio::time::sleep(Duration::from_millis(20)).await; // lease of 1 ms has expired
    let second = app.db.claim("worker-b", 60_000).await.unwrap().expect("re-claim after expiry");
    assert_eq!(second.id, id);
    assert!(second.token > first.token);
    assert_eq!(app.db.heartbeat(&first, 60_000, 0.5).await.unwrap(), LeaseCheck::Lost);
    assert!(!app.db.complete(&first, Some((podokin::store::ResultKind::Diagnostic, &json!({"by": "a"}))), &[]).await.unwrap());
    assert!(app.db.complete(&second, Some((podokin::store::ResultKind::Diagnostic, &json!({"by": "b"}))), &[]).await.unwrap());
    assert!(!app.db.complete(&second, Some((podokin::store::ResultKind::Diagnostic, &json!({"by": "b"}))), &[]).await.unwrap(), "no second completion");
    let job = app.db.get_job(&app.clinic_id, &id).await.unwrap().unwrap();
    assert_eq!((job.state.as_str(), job.attempts), ("succeeded", 2));
    assert_eq!(app.count("result").await, 1);
    app.stop().await;
}

/// Retryable failures retry up to the limit, then the job fails with its error kept.
async fn failing_job_ends_failed(b: Backend) {
    let app = TestApp::spawn(b).await;
    let id = app.db.enqueue(&app.clinic_id, None, podokin::store::JobKind::Diagnostic, &json!({"fail_attempts": 99}), 3).await.unwrap();
    let ran = app.drain().await;
    assert_eq!(ran, 3, "three attempts");
    let job = app.db.get_job(&app.clinic_id, &id).await.unwrap().unwrap();
    assert_eq!(job.state, "failed");
    assert_eq!(job.attempts, 3);
    let err: serde_json::Value = serde_json::from_str(job.error.as_deref().unwrap()).unwrap();
    assert_eq!(err["code"], "diagnostic.requested_failure");
    // One failure then success: retried once.
    let id = app.db.enqueue(&app.clinic_id, None, podokin::store::JobKind::Diagnostic, &json!({"fail_attempts": 1}), 3).await.unwrap();
    app.drain().await;
    let job = app.db.get_job(&app.clinic_id, &id).await.unwrap().unwrap();
    assert_eq!((job.state.as_str(), job.attempts), ("succeeded", 2));
    // Fatal errors fail at once.
    let id = app.db.enqueue(&app.clinic_id, None, podokin::store::JobKind::Diagnostic, &json!({"fail_attempts": 5, "fatal": true}), 3).await.unwrap();
    app.drain().await;
    let job = app.db.get_job(&app.clinic_id, &id).await.unwrap().unwrap();
    assert_eq!((job.state.as_str(), job.attempts), ("failed", 1));
    app.stop().await;
}

/// Cancelling: queued at once; running at the next heartbeat.
async fn cancel_queued_and_running(b: Backend) {
    let app = TestApp::spawn(b).await;
    let queued = app.db.enqueue(&app.clinic_id, None, podokin::store::JobKind::Diagnostic, &json!({}), 3).await.unwrap();
    let r = app.client.post(app.url(&format!("/v1/jobs/{queued}/cancel"))).bearer_auth(&app.admin_key).send().await.unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(r.json::<serde_json::Value>().await.unwrap()["state"], "cancelled");
    let running = app.db.enqueue(&app.clinic_id, None, podokin::store::JobKind::Diagnostic, &json!({"duration_ms": 20_000}), 3).await.unwrap();
    let db = app.db.clone();
    let cfg = app.cfg.clone();
    let worker = tokio::spawn(async move { podokin::jobs::run_one(&db, &cfg, "w").await });
    loop {
        let j = app.db.get_job(&app.clinic_id, &running).await.unwrap().unwrap();
        if j.state == "running" && j.progress > 0.0 {
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let r = app.client.post(app.url(&format!("/v1/jobs/{running}/cancel"))).bearer_auth(&app.admin_key).send().await.unwrap();
    assert_eq!(r.status(), 200);
    assert!(worker.await.unwrap().unwrap());
    let j = app.db.get_job(&app.clinic_id, &running).await.unwrap().unwrap();
    assert_eq!(j.state, "cancelled");
    app.stop().await;
}

both_backends!(two_pools_run_each_job_once, stale_token_cannot_complete, failing_job_ends_failed, cancel_queued_and_running);

/// A real `podokin worker` process is killed (SIGKILL) mid-job; after its
/// lease expires another worker finishes the job, once.
async fn killed_worker_job_is_finished_by_another(b: Backend) {
    let (url, _dir, pg) = fresh_database(b).await;
    let db = Db::connect(&url, 4).await.unwrap();
    db.migrate().await.unwrap();
    let (clinic, _) = db.create_clinic("c").await.unwrap();
    let id = db.enqueue(&clinic, None, podokin::store::JobKind::Diagnostic, &json!({"duration_ms": 4000}), 3).await.unwrap();
    struct KillOnDrop(std::process::Child);
    impl Drop for KillOnDrop {
        fn drop(&mut self) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
    let mut child = KillOnDrop(std::process::Command::new(env!("CARGO_BIN_EXE_podokin"))
        .args(["worker", "--database-url", &url, "--workers", "1", "--lease-seconds", "1", "--heartbeat-seconds", "0.2", "--poll-ms", "50"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("spawn podokin worker"));
    let start = Instant::now();
    loop {
        let j = db.get_job(&clinic, &id).await.unwrap().unwrap();
        if j.state == "running" && j.progress > 0.05 {
            break;
        }
        assert!(start.elapsed() < Duration::from_secs(30), "worker never started the job");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    child.0.kill().expect("kill -9");
    let _ = child.0.wait();
    let cfg = test_config(&url);
    let start = Instant::now();
    loop {
        podokin::jobs::drain(&db, &cfg).await.unwrap();
        let j = db.get_job(&clinic, &id).await.unwrap().unwrap();
        if j.state != "running" {
            assert_eq!(j.state, "succeeded");
            assert_eq!(j.attempts, 2, "the second claim finished it");
            break;
        }
        assert!(start.elapsed() < Duration::from_secs(30), "job not re-claimed");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let (n,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM result").fetch_one(&db.pool).await.unwrap();
    assert_eq!(n, 1);
    db.pool.close().await;
    if let Some(name) = pg {
        common::drop_pg(&name).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn killed_worker_sqlite() {
    killed_worker_job_is_finished_by_another(Backend::Sqlite).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn killed_worker_postgres() {
    killed_worker_job_is_finished_by_another(Backend::Postgres).await
}
