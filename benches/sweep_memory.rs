//! Memory per worker while it runs a sweep: `cargo bench --bench sweep_memory`.
//!
//! A temp SQLite database and the in-process API on loopback; a synthetic
//! trial (crate::synth, seed 11, right foot, normal arch; pressure, PiGe
//! markers, GRF) is uploaded, ingested and estimated in-process; then one
//! `podokin worker --workers 1` process (the built binary) is started, its
//! idle memory read, and the thesis-69 sweep (`POST
//! /v1/trials/{id}/insole-predictions` with `grid: thesis-69`: barefoot + 69
//! insoles, simulated on the worker's cores) queued. While the job runs the
//! worker's VmRSS is sampled from /proc/<pid>/status every 20 ms; at the
//! end its VmHWM (the kernel's peak resident set) is read. Figures in MiB.
//!
//! The binary: `PODOKIN_BIN`, else `podokin` next to this bench's `deps/`
//! folder (`$CARGO_TARGET_DIR/release/podokin` under `cargo bench`).
//! `PODOKIN_SWEEP_GRID` (default `thesis-69`) or `PODOKIN_SWEEP_INSOLES=N`
//! (the first N insoles of the thesis grid) for a shorter run;
//! `PODOKIN_SWEEP_TIMEOUT_S` (default 3600).

use podokin::config::Config;
use podokin::store::Db;
use serde_json::{json, Value};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn podokin_bin() -> std::path::PathBuf {
    if let Ok(p) = std::env::var("PODOKIN_BIN") {
        return p.into();
    }
    let exe = std::env::current_exe().expect("current exe");
    exe.parent().and_then(|d| d.parent()).map(|d| d.join("podokin")).expect("target dir")
}

/// A field of /proc/<pid>/status in MiB (VmRSS, VmHWM).
fn status_mib(pid: u32, field: &str) -> f64 {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    text.lines()
        .find(|l| l.starts_with(field))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|v| v.parse::<f64>().ok())
        .map(|kb| kb / 1024.0)
        .unwrap_or(f64::NAN)
}

/// The worker process, killed (by its handle) when dropped.
struct Worker(Child);

impl Drop for Worker {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let bin = podokin_bin();
    assert!(bin.exists(), "podokin binary not found at {} (set PODOKIN_BIN)", bin.display());
    let dir = std::env::temp_dir().join(format!("podokin-sweep-memory-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let url = format!("sqlite://{}/podokin.db", dir.display());
    let db = Db::connect(&url, 4).await.expect("connect");
    db.migrate().await.expect("migrate");
    let (clinic_id, admin_key) = db.create_clinic("Bench clinic").await.expect("clinic");
    let mut cfg = Config { database_url: url.clone(), ..Config::default() };
    cfg.jobs.workers = 0;
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.expect("bind");
    let base = format!("http://{}", listener.local_addr().expect("addr"));
    let state = podokin::api::AppState::new(db.clone(), cfg.clone(), podokin::jobs::Wakeup::default());
    tokio::spawn(async move {
        let _ = podokin::api::serve(listener, state, std::future::pending()).await;
    });
    let client = reqwest::Client::new();

    // The synthetic trial, ingested and estimated here (not in the measured worker).
    let r = client
        .post(format!("{base}/v1/patients"))
        .bearer_auth(&admin_key)
        .json(&json!({"external_ref": "SWEEP-MEM", "body_mass_kg": 72.5}))
        .send()
        .await
        .expect("patient");
    assert_eq!(r.status(), 201);
    let pid = r.json::<Value>().await.expect("json")["id"].as_str().expect("id").to_string();
    let trial_dir = dir.join("trial");
    let opts = podokin::synth::SynthOptions::from_seed(11, Some(podokin::recording::Side::R), Some(podokin::synth::FootType::Normal));
    podokin::trial_folder::write_trial(&trial_dir, &opts).expect("synthetic trial");
    let read = |n: &str| std::fs::read(trial_dir.join(n)).expect("synthetic file");
    let form = reqwest::multipart::Form::new()
        .part("pressure", reqwest::multipart::Part::bytes(read("pressure.apd")))
        .part("markers", reqwest::multipart::Part::bytes(read("markers.trc")))
        .part("grf", reqwest::multipart::Part::bytes(read("grf.mot")))
        .text("metadata", String::from_utf8(read("metadata.json")).expect("utf-8"));
    let r = client.post(format!("{base}/v1/patients/{pid}/trials")).bearer_auth(&admin_key).multipart(form).send().await.expect("upload");
    assert_eq!(r.status(), 202, "{}", r.text().await.unwrap_or_default());
    let tid = r.json::<Value>().await.expect("json")["trial"]["id"].as_str().expect("trial id").to_string();
    let t_est = Instant::now();
    podokin::jobs::drain(&db, &cfg).await.expect("ingest + estimate");
    let est_s = t_est.elapsed().as_secs_f64();
    let k: Value = client.get(format!("{base}/v1/trials/{tid}/kinematics")).bearer_auth(&admin_key).send().await.expect("kinematics").json().await.expect("json");
    let frames = k["frames"].as_array().map(Vec::len).unwrap_or(0);
    assert!(frames > 0, "the estimate produced no kinematics: {k}");

    // The measured worker: idle first.
    let mut worker = Worker(
        Command::new(&bin)
            .args(["worker", "--database-url", &url, "--workers", "1", "--poll-ms", "50", "--heartbeat-seconds", "1", "--lease-seconds", "60"])
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {}: {e}", bin.display())),
    );
    let wpid = worker.0.id();
    tokio::time::sleep(Duration::from_secs(2)).await;
    let idle_rss = status_mib(wpid, "VmRSS:");
    let body = match std::env::var("PODOKIN_SWEEP_INSOLES").ok().and_then(|v| v.parse::<usize>().ok()) {
        Some(n) => json!({"insoles": podokin::insoles::thesis_69().into_iter().take(n).collect::<Vec<_>>()}),
        None => json!({"grid": std::env::var("PODOKIN_SWEEP_GRID").unwrap_or_else(|_| "thesis-69".into())}),
    };
    let r = client.post(format!("{base}/v1/trials/{tid}/insole-predictions")).bearer_auth(&admin_key).json(&body).send().await.expect("predict");
    assert_eq!(r.status(), 202, "{}", r.text().await.unwrap_or_default());
    let job_id = r.json::<Value>().await.expect("json")["id"].as_str().expect("job id").to_string();
    let timeout = Duration::from_secs(std::env::var("PODOKIN_SWEEP_TIMEOUT_S").ok().and_then(|v| v.parse().ok()).unwrap_or(3600));
    let t0 = Instant::now();
    let mut peak_rss = idle_rss;
    let mut samples = 0usize;
    let mut last_poll = Instant::now() - Duration::from_secs(1);
    let mut error = None;
    let state = loop {
        let rss = status_mib(wpid, "VmRSS:");
        if rss.is_finite() {
            peak_rss = peak_rss.max(rss);
            samples += 1;
        }
        if last_poll.elapsed() >= Duration::from_millis(500) {
            last_poll = Instant::now();
            let job = db.get_job(&clinic_id, &job_id).await.expect("job").expect("job row");
            if job.state != "queued" && job.state != "running" {
                error = job.error;
                break job.state;
            }
        }
        if t0.elapsed() > timeout {
            break "timed out".to_string();
        }
        if let Ok(Some(status)) = worker.0.try_wait() {
            break format!("worker exited ({status})");
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    let elapsed = t0.elapsed().as_secs_f64();
    let hwm = status_mib(wpid, "VmHWM:");
    let end_rss = status_mib(wpid, "VmRSS:");
    let result: Value = client.get(format!("{base}/v1/trials/{tid}/insole-predictions")).bearer_auth(&admin_key).send().await.expect("result").json().await.unwrap_or(Value::Null);
    drop(worker);
    println!("podokin bench sweep_memory");
    println!("trial: synthetic (seed 11, right, normal arch), {frames} estimated stance frames (estimate in-process: {est_s:.1} s)");
    println!(
        "sweep: {} simulations (barefoot + insoles) on {} threads of one `podokin worker --workers 1`: {state} in {elapsed:.1} s",
        result["simulations"].as_u64().map_or("?".into(), |n| n.to_string()),
        result["threads"].as_u64().map_or("?".into(), |n| n.to_string()),
    );
    println!("worker memory: VmRSS {idle_rss:.1} MiB idle before the job; peak VmRSS {peak_rss:.1} MiB while sweeping ({samples} samples, every 20 ms); VmRSS {end_rss:.1} MiB after; VmHWM {hwm:.1} MiB");
    if let Some(e) = error.filter(|_| state != "succeeded") {
        println!("job error: {e}");
    }
    let _ = std::fs::remove_dir_all(&dir);
    if state != "succeeded" {
        std::process::exit(1);
    }
}
