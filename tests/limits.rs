//! Per-clinic limits over HTTP, on SQLite and Postgres: the request rate
//! limit (429 `rate_limited` with a truthful Retry-After, per clinic, health
//! endpoints exempt) and the upload quotas (403 `quota.storage`, 429
//! `quota.uploads_per_day`), which store nothing when they refuse and which
//! concurrent uploads cannot slip past together; and the server-wide cap on
//! uploads read at once (503 `upload.busy` with Retry-After, nothing stored).
#![cfg(feature = "service")]

mod common;
use common::{footscan_walk, problem, Backend, TestApp};
use podokin::store::{NewPatient, Role};
use reqwest::multipart::{Form, Part};
use serde_json::json;
use std::time::{Duration, Instant};

fn retry_after(r: &reqwest::Response) -> u64 {
    r.headers().get("retry-after").and_then(|v| v.to_str().ok()).and_then(|v| v.parse().ok()).expect("a Retry-After header in seconds")
}

async fn get_patients(app: &TestApp, key: &str) -> reqwest::Response {
    app.client.get(app.url("/v1/patients")).bearer_auth(key).send().await.unwrap()
}

async fn new_patient(app: &TestApp, clinic_id: &str, external_ref: &str) -> String {
    let p = NewPatient { external_ref: external_ref.into(), body_mass_kg: 70.0, height_m: None, sex: None, birth_year: None };
    app.db.create_patient(clinic_id, &p).await.unwrap().id
}

fn upload_form(tag: &str) -> Form {
    Form::new()
        .part("pressure", Part::bytes(footscan_walk()).file_name("walk.apd"))
        .text("metadata", json!({"side": "R", "condition": tag}).to_string())
}

async fn post_trial(client: &reqwest::Client, base: &str, key: &str, pid: &str, f: Form) -> reqwest::Response {
    client.post(format!("{base}/v1/patients/{pid}/trials")).bearer_auth(key).multipart(f).send().await.unwrap()
}

/// `n` uploads at once; returns their responses.
async fn concurrent_uploads(app: &TestApp, key: &str, pid: &str, n: usize) -> Vec<reqwest::Response> {
    let tasks: Vec<_> = (0..n)
        .map(|i| {
            let (client, base, key, pid) = (app.client.clone(), app.base.clone(), key.to_string(), pid.to_string());
            tokio::spawn(async move { post_trial(&client, &base, &key, &pid, upload_form(&format!("race-{i}"))).await })
        })
        .collect();
    let mut out = Vec::new();
    for t in tasks {
        out.push(t.await.unwrap());
    }
    out
}

async fn stored(app: &TestApp) -> (i64, i64, i64) {
    (app.count("trial").await, app.count("trial_file").await, app.count("job").await)
}

const WINDOW: Duration = Duration::from_secs(2);

/// Limit 3 per 2 s window: the 4th request of a clinic is a 429 problem with
/// Retry-After (whichever of its keys sends it), another clinic is not
/// affected, health endpoints are never limited, and after Retry-After
/// seconds the clinic is admitted again. 10 requests at once: exactly 3 pass.
async fn rate_limit_per_clinic(b: Backend) {
    let app = TestApp::spawn_with(b, |c| {
        c.quotas.rate_limit_per_minute = 3;
        c.quotas.rate_limit_window = WINDOW;
    })
    .await;
    let (_, uploader) = app.db.create_key(&app.clinic_id, Role::Uploader, "plate pc").await.unwrap();
    let (other_clinic, other_key) = app.db.create_clinic("Other clinic").await.unwrap();
    let pid = new_patient(&app, &app.clinic_id, "RL-1").await;
    let t0 = Instant::now();
    for _ in 0..3 {
        assert_eq!(get_patients(&app, &app.admin_key).await.status(), 200);
    }
    // The 4th in the window, from another key of the same clinic.
    let r = get_patients(&app, &uploader).await;
    assert!(t0.elapsed() < WINDOW, "the first 4 requests took longer than the window ({:?}); the test needs them inside it", t0.elapsed());
    let wait = retry_after(&r);
    assert!((1..=WINDOW.as_secs()).contains(&wait), "Retry-After {wait} s within the {WINDOW:?} window");
    let p = problem(r, 429, "rate_limited").await;
    assert!(p["detail"].as_str().unwrap().contains("Retry-After"), "{p}");
    // An upload while limited: refused before it is read, nothing stored.
    let r = post_trial(&app.client, &app.base, &app.admin_key, &pid, upload_form("limited")).await;
    assert!(retry_after(&r) >= 1);
    problem(r, 429, "rate_limited").await;
    assert_eq!(stored(&app).await, (0, 0, 0));
    // Another clinic has its own budget.
    for _ in 0..3 {
        assert_eq!(get_patients(&app, &other_key).await.status(), 200);
    }
    // Health, readiness and metrics carry no key and are never limited.
    for _ in 0..5 {
        for path in ["/healthz", "/readyz", "/metrics"] {
            let r = app.client.get(app.url(path)).send().await.unwrap();
            assert_eq!(r.status(), 200, "{path}");
        }
    }
    // Unauthenticated calls are a 401, not counted against the clinic.
    let r = app.client.get(app.url("/v1/patients")).send().await.unwrap();
    problem(r, 401, "auth.required").await;
    // Still limited (refusals do not extend the window) ...
    let r = get_patients(&app, &app.admin_key).await;
    let wait = retry_after(&r);
    problem(r, 429, "rate_limited").await;
    // ... and admitted once Retry-After has passed: the header is truthful.
    tokio::time::sleep(Duration::from_secs(wait)).await;
    assert_eq!(get_patients(&app, &app.admin_key).await.status(), 200, "admitted after Retry-After ({wait} s)");
    // A burst: exactly the limit passes, the counter is not racy.
    let (_third_clinic, third_key) = app.db.create_clinic("Third clinic").await.unwrap();
    let t1 = Instant::now();
    let tasks: Vec<_> = (0..10)
        .map(|_| {
            let (client, url, key) = (app.client.clone(), app.url("/v1/patients"), third_key.clone());
            tokio::spawn(async move { client.get(url).bearer_auth(key).send().await.unwrap().status().as_u16() })
        })
        .collect();
    let mut statuses = Vec::new();
    for t in tasks {
        statuses.push(t.await.unwrap());
    }
    assert!(t1.elapsed() < WINDOW, "the burst took longer than the window");
    statuses.sort();
    assert_eq!(statuses, [200, 200, 200, 429, 429, 429, 429, 429, 429, 429]);
    let _ = other_clinic;
    app.stop().await;
}

/// Bytes one footscan walk upload stores (what the storage quota counts).
fn stored_size() -> u64 {
    podokin::formats::read_pressure(&footscan_walk(), None).unwrap().stored_bytes.len() as u64
}

/// Storage quota of 2.5 uploads: two pass, the third is a 403 problem naming
/// the quota with nothing stored; another clinic is not affected; erasing the
/// patient frees the bytes; then 4 uploads at once: exactly 2 pass.
async fn storage_quota(b: Backend) {
    let size = stored_size();
    let app = TestApp::spawn_with(b, |c| c.quotas.stored_bytes = size * 2 + size / 2).await;
    let key = app.admin_key.clone();
    let pid = new_patient(&app, &app.clinic_id, "Q-1").await;
    for i in 0..2 {
        let r = post_trial(&app.client, &app.base, &key, &pid, upload_form(&format!("fits-{i}"))).await;
        assert_eq!(r.status(), 202, "{}", r.text().await.unwrap());
    }
    let (used,): (i64,) = sqlx::query_as("SELECT CAST(SUM(length(content)) AS BIGINT) FROM trial_file").fetch_one(&app.db.pool).await.unwrap();
    assert_eq!(used as u64, 2 * size, "the quota counts the stored bytes");
    let audit_before = app.count("audit").await;
    let r = post_trial(&app.client, &app.base, &key, &pid, upload_form("over")).await;
    let p = problem(r, 403, "quota.storage").await;
    let detail = p["detail"].as_str().unwrap();
    assert!(detail.contains("storage quota") && detail.contains("Nothing was stored"), "{detail}");
    assert!(detail.contains(&(2 * size).to_string()) && detail.contains(&(size * 2 + size / 2).to_string()), "figures in the detail: {detail}");
    assert_eq!(stored(&app).await, (2, 2, 2), "nothing stored by the refused upload");
    assert_eq!(app.count("audit").await, audit_before, "no audit entry for a trial that was not stored");
    // Another clinic has its own quota.
    let (other_clinic, other_key) = app.db.create_clinic("Other clinic").await.unwrap();
    let other_pid = new_patient(&app, &other_clinic, "Q-2").await;
    let r = post_trial(&app.client, &app.base, &other_key, &other_pid, upload_form("other")).await;
    assert_eq!(r.status(), 202);
    // Erasure frees the clinic's bytes.
    let r = app.client.delete(app.url(&format!("/v1/patients/{pid}"))).bearer_auth(&key).send().await.unwrap();
    assert_eq!(r.status(), 204);
    let pid = new_patient(&app, &app.clinic_id, "Q-3").await;
    // Two slots, four contenders at once: the check is atomic.
    let rs = concurrent_uploads(&app, &key, &pid, 4).await;
    let mut statuses: Vec<u16> = rs.iter().map(|r| r.status().as_u16()).collect();
    statuses.sort();
    for r in rs {
        if r.status() != 202 {
            problem(r, 403, "quota.storage").await;
        }
    }
    assert_eq!(statuses, [202, 202, 403, 403]);
    let (n,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM trial_file WHERE clinic_id = $1").bind(&app.clinic_id).fetch_one(&app.db.pool).await.unwrap();
    assert_eq!(n, 2);
    assert_eq!(stored(&app).await, (3, 3, 3), "2 of this clinic + 1 of the other");
    app.stop().await;
}

/// 2 uploads per 24 h: after one, of 5 uploads at once exactly 1 passes; the others are
/// 429 problems with a Retry-After of about 24 h and nothing stored; an
/// idempotent replay of an accepted upload is not a new upload; another
/// clinic is not affected.
async fn uploads_per_day_quota(b: Backend) {
    let app = TestApp::spawn_with(b, |c| c.quotas.uploads_per_day = 2).await;
    let key = app.admin_key.clone();
    let pid = new_patient(&app, &app.clinic_id, "D-1").await;
    let r = app.client.post(app.url(&format!("/v1/patients/{pid}/trials"))).bearer_auth(&key).header("Idempotency-Key", "first").multipart(upload_form("first")).send().await.unwrap();
    assert_eq!(r.status(), 202);
    let first: serde_json::Value = r.json().await.unwrap();
    let rs = concurrent_uploads(&app, &key, &pid, 5).await;
    let mut accepted = 0;
    for r in rs {
        if r.status() == 202 {
            accepted += 1;
            continue;
        }
        let wait = retry_after(&r);
        assert!((86_000..=86_400).contains(&wait), "Retry-After {wait} s: when the first upload leaves the 24 h window");
        let p = problem(r, 429, "quota.uploads_per_day").await;
        assert!(p["detail"].as_str().unwrap().contains("2 trials per 24 h"), "{p}");
    }
    assert_eq!(accepted, 1, "one slot left, five contenders");
    assert_eq!(stored(&app).await, (2, 2, 2));
    // The replay answers with the first trial and stores nothing.
    let r = app.client.post(app.url(&format!("/v1/patients/{pid}/trials"))).bearer_auth(&key).header("Idempotency-Key", "first").multipart(upload_form("first")).send().await.unwrap();
    assert_eq!(r.status(), 202);
    assert_eq!(r.headers().get("idempotent-replayed").map(|v| v.as_bytes()), Some(&b"true"[..]));
    let v: serde_json::Value = r.json().await.unwrap();
    assert_eq!(v["trial"]["id"], first["trial"]["id"]);
    let r = post_trial(&app.client, &app.base, &key, &pid, upload_form("over")).await;
    problem(r, 429, "quota.uploads_per_day").await;
    assert_eq!(stored(&app).await, (2, 2, 2));
    let (other_clinic, other_key) = app.db.create_clinic("Other clinic").await.unwrap();
    let other_pid = new_patient(&app, &other_clinic, "D-2").await;
    let r = post_trial(&app.client, &app.base, &other_key, &other_pid, upload_form("other")).await;
    assert_eq!(r.status(), 202);
    app.stop().await;
}

/// `podokin_uploads_in_progress` from /metrics.
async fn uploads_in_progress(app: &TestApp) -> usize {
    let text = app.client.get(app.url("/metrics")).send().await.unwrap().text().await.unwrap();
    let line = text.lines().find(|l| l.starts_with("podokin_uploads_in_progress ")).expect("podokin_uploads_in_progress in /metrics");
    line.rsplit(' ').next().and_then(|v| v.parse().ok()).expect("a count")
}

/// Polls /metrics (no sleeps, a bounded number of requests) until `n`
/// uploads are in progress.
async fn wait_for_uploads_in_progress(app: &TestApp, n: usize) {
    for _ in 0..20_000 {
        if uploads_in_progress(app).await == n {
            return;
        }
        tokio::task::yield_now().await;
    }
    panic!("never {n} uploads in progress");
}

/// With one upload slot (`max_concurrent_uploads = 1`) held by an upload
/// whose body is still arriving, another upload is answered 503
/// `upload.busy` with Retry-After and stores nothing; when the first
/// upload's client goes away its slot is free again, and an upload is
/// accepted.
async fn upload_over_the_concurrency_cap(b: Backend) {
    use std::io::Write;
    let app = TestApp::spawn_with(b, |c| c.uploads.max_concurrent = 1).await;
    let key = app.admin_key.clone();
    let pid = new_patient(&app, &app.clinic_id, "C-1").await;
    assert_eq!(uploads_in_progress(&app).await, 0);
    // A raw HTTP upload that sends its head and its first part, then waits.
    let addr = app.base.trim_start_matches("http://").to_string();
    // (a blocking std socket: two small writes into an empty send buffer)
    let mut slow = std::net::TcpStream::connect(&addr).unwrap();
    let boundary = "podokin-slow-upload";
    let first_part =
        format!("--{boundary}\r\nContent-Disposition: form-data; name=\"metadata\"\r\n\r\n{{\"side\":\"R\",\"condition\":\"slow\"}}\r\n");
    let head = format!(
        "POST /v1/patients/{pid}/trials HTTP/1.1\r\nHost: {addr}\r\nAuthorization: Bearer {key}\r\nContent-Type: multipart/form-data; boundary={boundary}\r\nContent-Length: {}\r\n\r\n",
        first_part.len() + 100_000
    );
    slow.write_all(head.as_bytes()).unwrap();
    slow.write_all(first_part.as_bytes()).unwrap();
    slow.flush().unwrap();
    wait_for_uploads_in_progress(&app, 1).await;
    let r = post_trial(&app.client, &app.base, &key, &pid, upload_form("second")).await;
    assert_eq!(retry_after(&r), 1);
    let v = problem(r, 503, "upload.busy").await;
    assert!(v["detail"].as_str().unwrap_or("").contains("nothing was stored"), "{v}");
    assert_eq!(stored(&app).await, (0, 0, 0));
    drop(slow);
    wait_for_uploads_in_progress(&app, 0).await;
    let r = post_trial(&app.client, &app.base, &key, &pid, upload_form("third")).await;
    assert_eq!(r.status(), 202, "{}", r.text().await.unwrap_or_default());
    assert_eq!(stored(&app).await, (1, 1, 1));
    app.stop().await;
}

both_backends!(rate_limit_per_clinic, storage_quota, uploads_per_day_quota, upload_over_the_concurrency_cap);
