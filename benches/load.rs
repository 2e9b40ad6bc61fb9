//! Load under busy workers: `cargo bench --bench load`.
//!
//! A bounded load generator of our own (loopback only) drives the real API
//! (in-process, same router as `podokin serve`) with 16, 64 and 256
//! concurrent clients, first reading (`GET /v1/patients/{id}`), then
//! uploading (multipart footscan APD walks, `POST /v1/patients/{id}/trials`,
//! each parsed, stored and queued as an `ingest` job). It prints
//! throughput and p50/p99/p999 latency per level, with the failed requests
//! by status.
//!
//! Workers busy: all the time, an in-process pool of `PODOKIN_LOAD_WORKERS`
//! (default: cores) workers runs `ingest` jobs of one stored 4-step 64 x 32
//! cell walk (re-parse the stored pressure file, then the pressure
//! analysis: real science compute, CPU bound), topped up so the queue never
//! empties. Estimate / predict jobs do
//! not exist yet; ingest is the heaviest compute a worker runs today.
//! The `diagnostic` job kind only sleeps in 5 ms steps, so it would not
//! load the CPU and is not used here. The background jobs/s each level
//! reached is printed.
//!
//! Memory: the process's VmRSS / VmHWM (/proc/self/status; the process holds
//! the API and the pool) at start and after the load, then, with the API
//! idle, sampled every 5 ms while one worker ingests a heavy upload (a
//! 64 x 32 cell, 20 s, 100 Hz footscan walk of ten steps).
//!
//! Database: a temp SQLite file, or `PODOKIN_BENCH_DATABASE=postgres://...`
//! (an empty database; the bench adds one clinic). Bounded:
//! `PODOKIN_BENCH_SECONDS` per level and operation (default 3).

use podokin::config::Config;
use podokin::store::Db;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

/// The service-test pressure walk (one home: podokin::synth::blob_walk_apd).
fn footscan_walk(rows: usize, cols: usize, steps: usize) -> Vec<u8> {
    podokin::synth::blob_walk_apd(rows, cols, steps).expect("write apd")
}

/// (VmRSS, VmHWM) in MiB from /proc/<pid>/status.
fn rss_mib(pid: &str) -> (f64, f64) {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    let field = |name: &str| {
        text.lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse::<f64>().ok())
            .map(|kb| kb / 1024.0)
            .unwrap_or(f64::NAN)
    };
    (field("VmRSS:"), field("VmHWM:"))
}

#[derive(Clone, Copy, PartialEq)]
enum Op {
    Read,
    Upload,
}

struct Target {
    base: String,
    key: String,
    patients: Vec<String>,
    /// The upload body, shared between clients.
    apd: Arc<Vec<u8>>,
}

/// One request; Ok(status) for 2xx, else Err("status code" or the transport error).
async fn one_request(
    client: &reqwest::Client,
    t: &Target,
    op: Op,
    c: usize,
    n: usize,
) -> Result<u16, String> {
    let pid = &t.patients[c % t.patients.len()];
    let req = match op {
        Op::Read => client.get(format!("{}/v1/patients/{pid}", t.base)),
        Op::Upload => {
            let form = reqwest::multipart::Form::new()
                .text(
                    "metadata",
                    serde_json::json!({"side": "R", "condition": format!("load{}", n % 4)})
                        .to_string(),
                )
                .part(
                    "pressure",
                    reqwest::multipart::Part::bytes(t.apd.as_ref().clone()).file_name("walk.apd"),
                );
            client
                .post(format!("{}/v1/patients/{pid}/trials", t.base))
                .multipart(form)
        }
    };
    let r = req
        .bearer_auth(&t.key)
        .send()
        .await
        .map_err(|e| format!("transport: {}", e.without_url()))?;
    let status = r.status().as_u16();
    let body = r.bytes().await.unwrap_or_default();
    if (200..300).contains(&status) {
        return Ok(status);
    }
    // Failures are keyed by status and the problem body's code.
    let code = serde_json::from_slice::<serde_json::Value>(&body)
        .ok()
        .and_then(|v| v.get("code").and_then(|c| c.as_str()).map(str::to_string))
        .unwrap_or_else(|| "no problem body".into());
    Err(format!("{status} {code}"))
}

struct LevelResult {
    ok: Vec<f64>,
    failures: BTreeMap<String, usize>,
    elapsed: f64,
}

async fn run_level(
    client: &reqwest::Client,
    t: Arc<Target>,
    op: Op,
    clients: usize,
    seconds: f64,
) -> LevelResult {
    let deadline = Instant::now() + Duration::from_secs_f64(seconds);
    let start = Instant::now();
    let mut tasks = Vec::new();
    for c in 0..clients {
        let client = client.clone();
        let t = t.clone();
        tasks.push(tokio::spawn(async move {
            let mut lat = Vec::new();
            let mut failures: BTreeMap<String, usize> = BTreeMap::new();
            let mut n = 0usize;
            while Instant::now() < deadline {
                let t0 = Instant::now();
                match one_request(&client, &t, op, c, n).await {
                    Ok(_) => lat.push(t0.elapsed().as_secs_f64() * 1e3),
                    Err(e) => *failures.entry(e).or_default() += 1,
                }
                n += 1;
            }
            (lat, failures)
        }));
    }
    let mut ok = Vec::new();
    let mut failures: BTreeMap<String, usize> = BTreeMap::new();
    for task in tasks {
        if let Ok((l, f)) = task.await {
            ok.extend(l);
            for (k, v) in f {
                *failures.entry(k).or_default() += v;
            }
        }
    }
    let elapsed = start.elapsed().as_secs_f64();
    ok.sort_by(|a, b| a.total_cmp(b));
    LevelResult {
        ok,
        failures,
        elapsed,
    }
}

async fn succeeded_jobs(db: &Db) -> i64 {
    sqlx::query_as::<_, (i64,)>("SELECT COUNT(*) FROM job WHERE state = 'succeeded'")
        .fetch_one(&db.pool)
        .await
        .map(|r| r.0)
        .unwrap_or(-1)
}

#[tokio::main(flavor = "multi_thread")]
async fn main() {
    let seconds: f64 = std::env::var("PODOKIN_BENCH_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3.0);
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(2);
    let workers: usize = std::env::var("PODOKIN_LOAD_WORKERS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(cores);
    let dir = std::env::temp_dir().join(format!("podokin-load-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let url = std::env::var("PODOKIN_BENCH_DATABASE")
        .unwrap_or_else(|_| format!("sqlite://{}/load.db", dir.display()));
    let db = Db::connect(&url, 64).await.expect("database");
    db.migrate().await.expect("migrate");
    let (clinic, key) = db.create_clinic("load bench").await.expect("clinic");
    let cfg = Config {
        database_url: url.clone(),
        workers,
        poll: Duration::from_millis(20),
        heartbeat: Duration::from_secs(1),
        lease: Duration::from_secs(30),
        ..Config::default()
    };
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("bind");
    let addr = listener.local_addr().expect("addr");
    let wakeup = podokin::jobs::Wakeup::default();
    let state = podokin::api::AppState::new(db.clone(), cfg.clone(), wakeup.clone());
    tokio::spawn(podokin::api::serve(listener, state, std::future::pending()));
    let (stop_pool, pool_rx) = tokio::sync::watch::channel(false);
    let pool = podokin::jobs::spawn_pool(db.clone(), cfg.clone(), wakeup.clone(), pool_rx);
    let client = reqwest::Client::builder()
        .pool_max_idle_per_host(512)
        .timeout(Duration::from_secs(60))
        .build()
        .expect("client");
    let base = format!("http://{addr}");
    let (rss0, _) = rss_mib("self");

    let mut patients = Vec::new();
    for i in 0..32 {
        let v: serde_json::Value = client
            .post(format!("{base}/v1/patients"))
            .bearer_auth(&key)
            .json(&serde_json::json!({"external_ref": format!("L{i}"), "body_mass_kg": 70.0}))
            .send()
            .await
            .expect("post patient")
            .json()
            .await
            .expect("patient json");
        patients.push(v["id"].as_str().expect("patient id").to_string());
    }
    let apd = Arc::new(footscan_walk(40, 20, 1));
    let target = Arc::new(Target {
        base: base.clone(),
        key: key.clone(),
        patients,
        apd: apd.clone(),
    });
    // One trial whose stored pressure the background ingest jobs re-analyse:
    // a 4-step 64 x 32 cell walk, so each job is mostly compute.
    let background = Target {
        base: base.clone(),
        key: key.clone(),
        patients: target.patients.clone(),
        apd: Arc::new(footscan_walk(64, 32, 4)),
    };
    let first = one_request(&client, &background, Op::Upload, 0, 0)
        .await
        .expect("first upload");
    assert_eq!(first, 202, "first upload refused");
    let (trial_id,): (String,) = sqlx::query_as("SELECT id FROM trial LIMIT 1")
        .fetch_one(&db.pool)
        .await
        .expect("trial");

    // Background compute: keep >= 4 ingest jobs per worker queued.
    let busy = Arc::new(AtomicBool::new(true));
    let topper = {
        let db = db.clone();
        let busy = busy.clone();
        let clinic = clinic.clone();
        let wakeup = wakeup.clone();
        tokio::spawn(async move {
            while busy.load(Ordering::Relaxed) {
                if let Ok((queued, _)) = db.queue_depth().await {
                    for _ in queued..(4 * workers as i64) {
                        let _ = db
                            .enqueue(
                                &clinic,
                                Some(&trial_id),
                                "ingest",
                                &serde_json::json!({}),
                                3,
                            )
                            .await;
                    }
                    wakeup.notify();
                }
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        })
    };

    let backend = if url.starts_with("sqlite") {
        "SQLite"
    } else {
        "Postgres"
    };
    println!(
        "podokin bench load ({backend}; {seconds} s per level; {workers} in-process workers busy on ingest jobs; upload = {} KiB footscan APD; loopback)",
        apd.len() / 1024
    );
    println!(
        "{:>7} {:>8} {:>8} {:>9} {:>9} {:>9} {:>8} {:>10}  failures",
        "op", "clients", "req/s", "p50 ms", "p99 ms", "p999 ms", "ok", "bg jobs/s"
    );
    let mut total_ok = 0usize;
    let mut total_fail = 0usize;
    for op in [Op::Read, Op::Upload] {
        for clients in [16usize, 64, 256] {
            let jobs0 = succeeded_jobs(&db).await;
            let r = run_level(&client, target.clone(), op, clients, seconds).await;
            let jobs1 = succeeded_jobs(&db).await;
            let n_fail: usize = r.failures.values().sum();
            total_ok += r.ok.len();
            total_fail += n_fail;
            let failures = if r.failures.is_empty() {
                "none".to_string()
            } else {
                r.failures
                    .iter()
                    .map(|(k, v)| format!("{k}: {v}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            };
            println!(
                "{:>7} {:>8} {:>8.1} {:>9.2} {:>9.2} {:>9.2} {:>8} {:>10.1}  {}",
                if op == Op::Read { "read" } else { "upload" },
                clients,
                r.ok.len() as f64 / r.elapsed,
                percentile(&r.ok, 0.5),
                percentile(&r.ok, 0.99),
                percentile(&r.ok, 0.999),
                r.ok.len(),
                (jobs1 - jobs0) as f64 / r.elapsed,
                failures
            );
        }
    }
    busy.store(false, Ordering::Relaxed);
    let _ = topper.await;
    let (rss1, hwm1) = rss_mib("self");
    println!("requests: {total_ok} ok, {total_fail} failed");
    println!("process memory (API + {workers} workers): VmRSS {rss0:.1} MiB at start, {rss1:.1} MiB after the load, VmHWM {hwm1:.1} MiB");

    // Let the queue drain (bounded), then one heavy ingest with the API idle.
    let drain_deadline = Instant::now() + Duration::from_secs(120);
    while db.unfinished_jobs().await.unwrap_or(0) > 0 && Instant::now() < drain_deadline {
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let left = db.unfinished_jobs().await.unwrap_or(-1);
    let heavy = Arc::new(footscan_walk(64, 32, 10));
    let sampling = Arc::new(AtomicBool::new(true));
    let sampler = {
        let sampling = sampling.clone();
        std::thread::spawn(move || {
            let mut peak: f64 = 0.0;
            while sampling.load(Ordering::Relaxed) {
                peak = peak.max(rss_mib("self").0);
                std::thread::sleep(Duration::from_millis(5));
            }
            peak
        })
    };
    let (before, _) = rss_mib("self");
    let heavy_target = Target {
        base: base.clone(),
        key: key.clone(),
        patients: target.patients.clone(),
        apd: heavy.clone(),
    };
    let t0 = Instant::now();
    let status = one_request(&client, &heavy_target, Op::Upload, 0, 0).await;
    let upload_s = t0.elapsed().as_secs_f64();
    let (after_upload, _) = rss_mib("self");
    let t1 = Instant::now();
    let job_deadline = Instant::now() + Duration::from_secs(300);
    while db.unfinished_jobs().await.unwrap_or(0) > 0 && Instant::now() < job_deadline {
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    let job_s = t1.elapsed().as_secs_f64();
    sampling.store(false, Ordering::Relaxed);
    let peak = sampler.join().unwrap_or(f64::NAN);
    let (after, hwm) = rss_mib("self");
    println!(
        "heavy job: upload of {:.1} MiB (64 x 32 cells, 2000 frames) -> {:?} in {upload_s:.2} s; its ingest job {job_s:.2} s ({left} jobs were still queued before it)",
        heavy.len() as f64 / 1048576.0,
        status
    );
    println!(
        "heavy job memory: VmRSS {before:.1} MiB before, {after_upload:.1} MiB after the upload, peak {peak:.1} MiB while sampled (every 5 ms), {after:.1} MiB after; VmHWM {hwm:.1} MiB"
    );

    let _ = stop_pool.send(true);
    for h in pool {
        let _ = h.await;
    }
    db.pool.close().await;
    let _ = std::fs::remove_dir_all(&dir);
}
