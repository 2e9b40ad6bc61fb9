//! Scale-out on Postgres: `cargo bench --bench scale_out`.
//!
//! Starts 1, 2 and 4 `podokin worker --workers 1` processes (the built
//! binary) on one Postgres database and times a batch of jobs queued in one
//! transaction, from the commit until the last job finished: jobs/s, and
//! each worker process's peak memory (VmHWM from /proc/<pid>/status).
//!
//! Two batches, because no estimate job exists yet:
//! - `ingest` jobs (re-parse a stored footscan walk of `PODOKIN_SCALE_STEPS`
//!   steps, default 4: 64 x 32 cells, 100 frames per step; pressure analysis):
//!   real science compute, CPU bound, the stand-in for estimates. On a
//!   machine with C cores its jobs/s should grow up to C workers and then
//!   flatten.
//! - `diagnostic` jobs with `duration_ms` 200: the job kind *sleeps* in
//!   5 ms steps (src/jobs/diagnostic.rs), so it is NOT CPU bound; it measures the
//!   queue's concurrency (claims, heartbeats, completion) and should grow
//!   with the worker count whatever the cores.
//!
//! The binary: `PODOKIN_BIN`, else `podokin` next to this bench's `deps/`
//! folder (`$CARGO_TARGET_DIR/release/podokin` under `cargo bench`,
//! `.../debug/podokin` under `cargo bench --profile dev`); cargo builds the
//! binary with the bench.
//! Database: `PODOKIN_BENCH_DATABASE=postgres://...` (an empty database),
//! else a fresh database on `PODOKIN_TEST_POSTGRES` (default
//! `postgres://postgres@127.0.0.1:5432/test`), dropped at the end.
//! Batch sizes: `PODOKIN_SCALE_INGEST_JOBS` (default 60) and
//! `PODOKIN_SCALE_DIAGNOSTIC_JOBS` (default 40).

use podokin::config::Config;
use podokin::store::Db;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn podokin_bin() -> std::path::PathBuf {
    if let Ok(p) = std::env::var("PODOKIN_BIN") {
        return p.into();
    }
    let exe = std::env::current_exe().expect("current exe");
    // target/<profile>/deps/scale_out-<hash> -> target/<profile>/podokin
    exe.parent()
        .and_then(|d| d.parent())
        .map(|d| d.join("podokin"))
        .expect("target dir")
}

/// Peak resident memory (VmHWM) of a process, MiB.
fn hwm_mib(pid: u32) -> f64 {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    text.lines()
        .find(|l| l.starts_with("VmHWM:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|v| v.parse::<f64>().ok())
        .map(|kb| kb / 1024.0)
        .unwrap_or(f64::NAN)
}

/// The service-test pressure walk (one home: podokin::synth::blob_walk_apd).
fn footscan_walk(rows: usize, cols: usize, steps: usize) -> Vec<u8> {
    podokin::synth::blob_walk_apd(rows, cols, steps).expect("write apd")
}

struct Workers(Vec<Child>);

impl Workers {
    fn start(bin: &std::path::Path, url: &str, n: usize) -> Workers {
        let children = (0..n)
            .map(|_| {
                Command::new(bin)
                    .args([
                        "worker",
                        "--database-url",
                        url,
                        "--workers",
                        "1",
                        "--poll-ms",
                        "20",
                        "--heartbeat-seconds",
                        "1",
                        "--lease-seconds",
                        "30",
                    ])
                    .env("RUST_LOG", "warn")
                    .stdout(Stdio::null())
                    .stderr(Stdio::null())
                    .spawn()
                    .unwrap_or_else(|e| panic!("cannot start {}: {e}", bin.display()))
            })
            .collect();
        Workers(children)
    }

    fn peak_mib(&self) -> Vec<f64> {
        self.0.iter().map(|c| hwm_mib(c.id())).collect()
    }
}

impl Drop for Workers {
    fn drop(&mut self) {
        // Only the processes this bench started, by their handles.
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

async fn finished(db: &Db) -> i64 {
    sqlx::query_as::<_, (i64,)>(
        "SELECT COUNT(*) FROM job WHERE state IN ('succeeded', 'failed', 'cancelled')",
    )
    .fetch_one(&db.pool)
    .await
    .map(|r| r.0)
    .unwrap_or(-1)
}

/// Queue `n` jobs in one transaction; returns when they are committed.
async fn queue_batch(
    db: &Db,
    clinic: &str,
    trial: Option<&str>,
    kind: podokin::store::JobKind,
    params: &serde_json::Value,
    n: usize,
) {
    let mut tx = db.pool.begin().await.expect("begin");
    for _ in 0..n {
        podokin::store::insert_job(&mut tx, clinic, trial, kind, params, 3)
            .await
            .expect("insert job");
    }
    tx.commit().await.expect("commit");
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let bin = podokin_bin();
    assert!(
        bin.exists(),
        "podokin binary not found at {} (set PODOKIN_BIN)",
        bin.display()
    );
    let n_ingest: usize = std::env::var("PODOKIN_SCALE_INGEST_JOBS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(60);
    let steps: usize = std::env::var("PODOKIN_SCALE_STEPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(4);
    let n_diag: usize = std::env::var("PODOKIN_SCALE_DIAGNOSTIC_JOBS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(40);
    let admin = std::env::var("PODOKIN_TEST_POSTGRES")
        .unwrap_or_else(|_| "postgres://postgres@127.0.0.1:5432/test".into());
    let (url, fresh) = match std::env::var("PODOKIN_BENCH_DATABASE") {
        Ok(u) => (u, None),
        Err(_) => {
            let name = format!("podokin_scale_{}", uuid::Uuid::new_v4().simple());
            let a = Db::connect(&admin, 1)
                .await
                .expect("postgres at PODOKIN_TEST_POSTGRES");
            sqlx::query(sqlx::AssertSqlSafe(format!("CREATE DATABASE {name}")))
                .execute(&a.pool)
                .await
                .expect("create database");
            a.pool.close().await;
            let prefix = admin
                .rsplit_once('/')
                .map(|(p, _)| p.to_string())
                .expect("postgres url with a database");
            (format!("{prefix}/{name}"), Some(name))
        }
    };
    let db = Db::connect(&url, 8).await.expect("connect");
    db.migrate().await.expect("migrate");
    let (clinic, key) = db.create_clinic("scale bench").await.expect("clinic");

    // One stored trial (through the API, workers off) for the ingest jobs.
    let mut cfg = Config { database_url: url.clone(), ..Config::default() };
    cfg.jobs.workers = 0;
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("bind");
    let addr = listener.local_addr().expect("addr");
    let state = podokin::api::AppState::new(db.clone(), cfg, podokin::jobs::Wakeup::default());
    tokio::spawn(podokin::api::serve(listener, state, std::future::pending()));
    let client = reqwest::Client::new();
    let p: serde_json::Value = client
        .post(format!("http://{addr}/v1/patients"))
        .bearer_auth(&key)
        .json(&serde_json::json!({"external_ref": "S1", "body_mass_kg": 70.0}))
        .send()
        .await
        .expect("patient")
        .json()
        .await
        .expect("patient json");
    let pid = p["id"].as_str().expect("patient id").to_string();
    let apd = footscan_walk(64, 32, steps);
    let apd_kib = apd.len() / 1024;
    let form = reqwest::multipart::Form::new()
        .text(
            "metadata",
            serde_json::json!({"side": "R", "condition": "scale"}).to_string(),
        )
        .part(
            "pressure",
            reqwest::multipart::Part::bytes(apd).file_name("walk.apd"),
        );
    let r = client
        .post(format!("http://{addr}/v1/patients/{pid}/trials"))
        .bearer_auth(&key)
        .multipart(form)
        .send()
        .await
        .expect("upload");
    assert_eq!(
        r.status().as_u16(),
        202,
        "upload refused: {}",
        r.text().await.unwrap_or_default()
    );
    let (trial_id,): (String,) = sqlx::query_as("SELECT id FROM trial LIMIT 1")
        .fetch_one(&db.pool)
        .await
        .expect("trial");

    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(0);
    println!(
        "podokin bench scale_out (Postgres; binary {}; {cores} cores; ingest of a {steps}-step 64 x 32 cell footscan walk, {apd_kib} KiB)",
        bin.display()
    );
    println!(
        "{:>11} {:>8} {:>6} {:>9} {:>8} {:>9}  worker peak RSS MiB",
        "batch", "workers", "jobs", "seconds", "jobs/s", "speed-up"
    );
    let batches: [(podokin::store::JobKind, Option<&str>, serde_json::Value, usize); 2] = [
        (
            podokin::store::JobKind::Ingest,
            Some(trial_id.as_str()),
            serde_json::json!({}),
            n_ingest,
        ),
        (
            podokin::store::JobKind::Diagnostic,
            None,
            serde_json::json!({"duration_ms": 200}),
            n_diag,
        ),
    ];
    for (kind, trial, params, n) in batches {
        let mut base_rate = f64::NAN;
        for workers in [1usize, 2, 4] {
            // Drain anything left (e.g. the upload's own ingest job) first.
            let w = Workers::start(&bin, &url, workers);
            let settle = Instant::now() + Duration::from_secs(60);
            while db.unfinished_jobs().await.unwrap_or(0) > 0 && Instant::now() < settle {
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
            // Give every process time to connect and start polling.
            tokio::time::sleep(Duration::from_millis(1500)).await;
            let done0 = finished(&db).await;
            queue_batch(&db, &clinic, trial, kind, &params, n).await;
            let t0 = Instant::now();
            let deadline = t0 + Duration::from_secs(600);
            while finished(&db).await < done0 + n as i64 && Instant::now() < deadline {
                tokio::time::sleep(Duration::from_millis(5)).await;
            }
            let secs = t0.elapsed().as_secs_f64();
            let got = finished(&db).await - done0;
            let rate = got as f64 / secs;
            if workers == 1 {
                base_rate = rate;
            }
            let peaks = w
                .peak_mib()
                .iter()
                .map(|m| format!("{m:.1}"))
                .collect::<Vec<_>>()
                .join(" ");
            println!(
                "{:>11} {:>8} {:>6} {:>9.2} {:>8.2} {:>8.2}x  {}",
                kind.as_str(),
                workers,
                got,
                secs,
                rate,
                rate / base_rate,
                peaks
            );
            drop(w);
        }
    }
    let (failed,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM job WHERE state <> 'succeeded'")
        .fetch_one(&db.pool)
        .await
        .expect("count");
    let (attempts,): (i64,) =
        sqlx::query_as("SELECT CAST(COALESCE(SUM(attempts), 0) AS BIGINT) FROM job")
            .fetch_one(&db.pool)
            .await
            .expect("sum");
    let (total,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM job")
        .fetch_one(&db.pool)
        .await
        .expect("count");
    println!("jobs: {total} total, {failed} not succeeded, {attempts} attempts (a job run twice would show attempts > jobs)");
    db.pool.close().await;
    if let Some(name) = fresh {
        if let Ok(a) = Db::connect(&admin, 1).await {
            let _ = sqlx::query(sqlx::AssertSqlSafe(format!(
                "DROP DATABASE IF EXISTS {name} WITH (FORCE)"
            )))
            .execute(&a.pool)
            .await;
            a.pool.close().await;
        }
    }
}
