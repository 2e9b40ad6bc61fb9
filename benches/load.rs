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
//! reached is printed, and beside it its share of the rate the same
//! workers reach with no requests at all (measured first, per
//! configuration). Two configurations run one after the other in the same
//! run, each on a fresh database: compute threads at nice 0 (the API's
//! priority; the default, and the only way before 2026-12-24) and at nice
//! 10 (`--compute-nice 10`).
//! Uploads over `--max-concurrent-uploads` (default 4 per core) are
//! answered 503 `upload.busy`; they show among the failures by code.
//!
//! Memory: the process's VmRSS / VmHWM (/proc/self/status; the process holds
//! the API and the pool) at start and after the load, then, with the API
//! idle, sampled every 5 ms while one worker ingests a heavy upload (a
//! 64 x 32 cell, 20 s, 100 Hz footscan walk of ten steps).
//!
//! Database: a fresh temp SQLite file per configuration, or
//! `PODOKIN_BENCH_DATABASE=postgres://...` (an empty database; the bench
//! adds one clinic per configuration, and both configurations share it). Bounded:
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

/// One configuration's server: a fresh database with one clinic, 32
/// patients and the trial the background jobs re-ingest, the API on a
/// loopback port, and the topper that keeps >= 4 ingest jobs per worker
/// queued. Its workers are started by the caller.
struct Server {
    db: Db,
    cfg: Config,
    wakeup: podokin::jobs::Wakeup,
    target: Arc<Target>,
    busy: Arc<AtomicBool>,
    /// Ends when `busy` is cleared.
    _topper: tokio::task::JoinHandle<()>,
    dir: std::path::PathBuf,
}

async fn start_server(client: &reqwest::Client, workers: usize, tag: &str) -> Server {
    let dir = std::env::temp_dir().join(format!("podokin-load-{}-{tag}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let url = match std::env::var("PODOKIN_BENCH_DATABASE") {
        Ok(u) => u,
        Err(_) => format!("sqlite://{}/load.db", dir.display()),
    };
    let db = Db::connect(&url, 64).await.expect("database");
    db.migrate().await.expect("migrate");
    let (clinic, key) = db.create_clinic(&format!("load bench {tag}")).await.expect("clinic");
    let mut cfg = Config { database_url: url.clone(), ..Config::default() };
    cfg.jobs.workers = workers;
    cfg.jobs.poll = Duration::from_millis(20);
    cfg.jobs.heartbeat = Duration::from_secs(1);
    cfg.jobs.lease = Duration::from_secs(30);
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.expect("bind");
    let addr = listener.local_addr().expect("addr");
    let wakeup = podokin::jobs::Wakeup::default();
    let state = podokin::api::AppState::new(db.clone(), cfg.clone(), wakeup.clone());
    tokio::spawn(podokin::api::serve(listener, state, std::future::pending()));
    let base = format!("http://{addr}");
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
    let target = Arc::new(Target { base: base.clone(), key: key.clone(), patients, apd: Arc::new(footscan_walk(40, 20, 1)) });
    // One trial whose stored pressure the background ingest jobs re-analyse:
    // a 4-step 64 x 32 cell walk, so each job is mostly compute.
    let background = Target { base, key, patients: target.patients.clone(), apd: Arc::new(footscan_walk(64, 32, 4)) };
    let first = one_request(client, &background, Op::Upload, 0, 0).await.expect("first upload");
    assert_eq!(first, 202, "first upload refused");
    let (trial_id,): (String,) = sqlx::query_as("SELECT id FROM trial LIMIT 1").fetch_one(&db.pool).await.expect("trial");
    let busy = Arc::new(AtomicBool::new(true));
    let topper = {
        let (db, busy, wakeup) = (db.clone(), busy.clone(), wakeup.clone());
        tokio::spawn(async move {
            while busy.load(Ordering::Relaxed) {
                if let Ok((queued, _)) = db.queue_depth().await {
                    for _ in queued..(4 * workers as i64) {
                        let _ = db.enqueue(&clinic, Some(&trial_id), podokin::store::JobKind::Ingest, &serde_json::json!({}), 3).await;
                    }
                    wakeup.notify();
                }
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        })
    };
    Server { db, cfg, wakeup, target, busy, _topper: topper, dir }
}

/// Runs the read and upload levels against `server` with its workers at
/// `nice`; prints one table; returns (ok, failed) requests.
async fn run_configuration(client: &reqwest::Client, server: &Server, nice: i32, seconds: f64) -> (usize, usize) {
    let (stop, rx) = tokio::sync::watch::channel(false);
    let mut cfg = server.cfg.clone();
    cfg.jobs.compute_nice = nice;
    let handles = podokin::jobs::spawn_pool(server.db.clone(), cfg, server.wakeup.clone(), rx);
    // The workers' rate with no requests at all: what reads must not starve.
    tokio::time::sleep(Duration::from_millis(500)).await;
    let jobs0 = succeeded_jobs(&server.db).await;
    let t0 = Instant::now();
    tokio::time::sleep(Duration::from_secs_f64(seconds)).await;
    let idle_rate = (succeeded_jobs(&server.db).await - jobs0) as f64 / t0.elapsed().as_secs_f64();
    println!("compute threads at nice {nice} (fresh database): {idle_rate:.1} background jobs/s with no requests");
    println!(
        "{:>7} {:>8} {:>8} {:>9} {:>9} {:>9} {:>8} {:>10} {:>8}  failures",
        "op", "clients", "req/s", "p50 ms", "p99 ms", "p999 ms", "ok", "bg jobs/s", "vs idle"
    );
    let (mut total_ok, mut total_fail) = (0, 0);
    for op in [Op::Read, Op::Upload] {
        for clients in [16usize, 64, 256] {
            let jobs0 = succeeded_jobs(&server.db).await;
            let r = run_level(client, server.target.clone(), op, clients, seconds).await;
            let jobs1 = succeeded_jobs(&server.db).await;
            total_ok += r.ok.len();
            total_fail += r.failures.values().sum::<usize>();
            let failures = if r.failures.is_empty() {
                "none".to_string()
            } else {
                r.failures.iter().map(|(k, v)| format!("{k}: {v}")).collect::<Vec<_>>().join(", ")
            };
            let rate = (jobs1 - jobs0) as f64 / r.elapsed;
            println!(
                "{:>7} {:>8} {:>8.1} {:>9.2} {:>9.2} {:>9.2} {:>8} {:>10.1} {:>7.0}%  {}",
                if op == Op::Read { "read" } else { "upload" },
                clients,
                r.ok.len() as f64 / r.elapsed,
                percentile(&r.ok, 0.5),
                percentile(&r.ok, 0.99),
                percentile(&r.ok, 0.999),
                r.ok.len(),
                rate,
                100.0 * rate / idle_rate,
                failures
            );
        }
    }
    let _ = stop.send(true);
    for h in handles {
        let _ = h.await;
    }
    (total_ok, total_fail)
}

#[tokio::main(flavor = "multi_thread")]
async fn main() {
    let seconds: f64 = std::env::var("PODOKIN_BENCH_SECONDS").ok().and_then(|s| s.parse().ok()).unwrap_or(3.0);
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2);
    let workers: usize = std::env::var("PODOKIN_LOAD_WORKERS").ok().and_then(|s| s.parse().ok()).unwrap_or(cores);
    let client = reqwest::Client::builder().pool_max_idle_per_host(512).timeout(Duration::from_secs(60)).build().expect("client");
    let (rss0, _) = rss_mib("self");
    let backend = if std::env::var("PODOKIN_BENCH_DATABASE").is_ok() { "Postgres" } else { "SQLite" };
    println!(
        "podokin bench load ({backend}; {seconds} s per level; {workers} in-process workers busy on ingest jobs; upload = {} KiB footscan APD; loopback)",
        footscan_walk(40, 20, 1).len() / 1024
    );
    let (mut total_ok, mut total_fail) = (0, 0);
    let mut last = None;
    // Compute at nice 0 (the default, and the only way before 2026-12-24)
    // and at nice 10 (`--compute-nice 10`), each on a fresh database, in
    // the same run.
    for nice in [0, 10] {
        let server = start_server(&client, workers, &format!("nice{nice}")).await;
        let (ok, fail) = run_configuration(&client, &server, nice, seconds).await;
        total_ok += ok;
        total_fail += fail;
        server.busy.store(false, Ordering::Relaxed);
        if let Some(previous) = last.replace(server) {
            let previous: Server = previous;
            previous.db.pool.close().await;
            let _ = std::fs::remove_dir_all(&previous.dir);
        }
    }
    let server = last.expect("a configuration ran");
    let db = server.db.clone();
    let target = server.target.clone();
    let (rss1, hwm1) = rss_mib("self");
    println!("requests: {total_ok} ok, {total_fail} failed (503 upload.busy is the upload cap at work)");
    println!("process memory (API + {workers} workers, both configurations): VmRSS {rss0:.1} MiB at start, {rss1:.1} MiB after the load, VmHWM {hwm1:.1} MiB");
    let (base, key, cfg, wakeup, dir) = (target.base.clone(), target.key.clone(), server.cfg.clone(), server.wakeup.clone(), server.dir.clone());
    // Let the queue drain (bounded), then one heavy ingest with the API idle.
    let (stop_pool, pool_rx) = tokio::sync::watch::channel(false);
    let pool = podokin::jobs::spawn_pool(db.clone(), cfg.clone(), wakeup.clone(), pool_rx);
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
