//! API and queue throughput: `cargo bench --bench api`.
//!
//! Prints requests/s and p50/p99/p999 latency for reads (GET a patient)
//! under 16, 64 and 256 concurrent clients on loopback, and jobs/s through
//! the database queue (no-op diagnostic jobs, so the figure is the queue's
//! own overhead: claim, heartbeat-free completion, result insert).
//! Database: a temp SQLite file, or `PODOKIN_BENCH_DATABASE=postgres://...`.
//! Bounded: `PODOKIN_BENCH_SECONDS` per level (default 3), loopback only.

use podokin::config::Config;
use podokin::store::Db;
use std::time::{Duration, Instant};

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

#[tokio::main(flavor = "multi_thread")]
async fn main() {
    let seconds: f64 = std::env::var("PODOKIN_BENCH_SECONDS").ok().and_then(|s| s.parse().ok()).unwrap_or(3.0);
    let dir = std::env::temp_dir().join(format!("podokin-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let url = std::env::var("PODOKIN_BENCH_DATABASE").unwrap_or_else(|_| format!("sqlite://{}/bench.db", dir.display()));
    let db = Db::connect(&url, 32).await.expect("database");
    db.migrate().await.expect("migrate");
    let (clinic, key) = db.create_clinic("bench").await.unwrap();
    let mut cfg = Config { database_url: url.clone(), ..Config::default() };
    cfg.jobs.workers = 0;
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let state = podokin::api::AppState::new(db.clone(), cfg.clone(), podokin::jobs::Wakeup::default());
    tokio::spawn(podokin::api::serve(listener, state, std::future::pending()));
    let client = reqwest::Client::builder().pool_max_idle_per_host(512).build().unwrap();
    let mut ids = Vec::new();
    for i in 0..20 {
        let v: serde_json::Value = client
            .post(format!("http://{addr}/v1/patients"))
            .bearer_auth(&key)
            .json(&serde_json::json!({"external_ref": format!("B{i}"), "body_mass_kg": 70.0}))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        ids.push(v["id"].as_str().unwrap().to_string());
    }
    println!("podokin bench api ({}; {} s per level, loopback)", if url.starts_with("sqlite") { "SQLite" } else { "Postgres" }, seconds);
    println!("{:>8} {:>10} {:>9} {:>9} {:>9} {:>7}", "clients", "req/s", "p50 ms", "p99 ms", "p999 ms", "errors");
    for clients in [16usize, 64, 256] {
        let deadline = Instant::now() + Duration::from_secs_f64(seconds);
        let mut tasks = Vec::new();
        for c in 0..clients {
            let client = client.clone();
            let key = key.clone();
            let target = format!("http://{addr}/v1/patients/{}", ids[c % ids.len()]);
            tasks.push(tokio::spawn(async move {
                let mut lat = Vec::new();
                let mut errors = 0usize;
                while Instant::now() < deadline {
                    let t = Instant::now();
                    match client.get(&target).bearer_auth(&key).send().await {
                        Ok(r) if r.status().is_success() => {
                            let _ = r.bytes().await;
                            lat.push(t.elapsed().as_secs_f64() * 1e3);
                        }
                        _ => errors += 1,
                    }
                }
                (lat, errors)
            }));
        }
        let start = Instant::now();
        let mut all = Vec::new();
        let mut errors = 0;
        for t in tasks {
            let (l, e) = t.await.unwrap();
            all.extend(l);
            errors += e;
        }
        let elapsed = start.elapsed().as_secs_f64();
        all.sort_by(|a, b| a.total_cmp(b));
        println!(
            "{:>8} {:>10.0} {:>9.2} {:>9.2} {:>9.2} {:>7}",
            clients,
            all.len() as f64 / elapsed,
            percentile(&all, 0.5),
            percentile(&all, 0.99),
            percentile(&all, 0.999),
            errors
        );
    }
    // Queue throughput.
    let n_jobs = 1000;
    for _ in 0..n_jobs {
        db.enqueue(&clinic, None, podokin::store::JobKind::Diagnostic, &serde_json::json!({}), 3).await.unwrap();
    }
    cfg.jobs.workers = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2);
    cfg.jobs.poll = Duration::from_millis(10);
    let (tx, rx) = tokio::sync::watch::channel(false);
    let start = Instant::now();
    let handles = podokin::jobs::spawn_pool(db.clone(), cfg.clone(), podokin::jobs::Wakeup::default(), rx);
    while db.unfinished_jobs().await.unwrap() > 0 {
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    let elapsed = start.elapsed().as_secs_f64();
    let _ = tx.send(true);
    for h in handles {
        let _ = h.await;
    }
    println!("queue: {n_jobs} no-op jobs with {} workers in {:.2} s = {:.0} jobs/s", cfg.jobs.workers, elapsed, n_jobs as f64 / elapsed);
    let _ = std::fs::remove_dir_all(&dir);
}
