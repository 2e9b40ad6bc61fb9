//! Test support: the app on port 0 with a fresh database per test, on
//! SQLite (a temp file) or Postgres (a fresh database on the server at
//! `PODOKIN_TEST_POSTGRES`, default `postgres://postgres@127.0.0.1:5432/test`).
#![allow(dead_code)]

use podokin::config::Config;
use podokin::store::Db;
use std::time::Duration;

/// Which database a test runs against.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    Sqlite,
    Postgres,
}

/// A running app.
pub struct TestApp {
    pub base: String,
    pub db: Db,
    pub cfg: Config,
    pub admin_key: String,
    pub clinic_id: String,
    pub client: reqwest::Client,
    pub database_url: String,
    _dir: Option<TempDir>,
    pg_name: Option<String>,
    shutdown: Option<tokio::sync::oneshot::Sender<()>>,
}

/// A temp directory removed on drop.
pub struct TempDir(pub std::path::PathBuf);

impl TempDir {
    pub fn new(tag: &str) -> TempDir {
        let p = std::env::temp_dir().join(format!("podokin-{tag}-{}", uuid::Uuid::new_v4().simple()));
        std::fs::create_dir_all(&p).expect("temp dir");
        TempDir(p)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

pub fn postgres_admin_url() -> String {
    std::env::var("PODOKIN_TEST_POSTGRES").unwrap_or_else(|_| "postgres://postgres@127.0.0.1:5432/test".into())
}

/// Config with short leases for tests; no in-process workers (tests drain).
pub fn test_config(url: &str) -> Config {
    let defaults = Config::default();
    Config {
        database_url: url.to_string(),
        jobs: podokin::config::JobSettings {
            workers: 0,
            lease: Duration::from_millis(1500),
            heartbeat: Duration::from_millis(200),
            poll: Duration::from_millis(50),
            max_attempts: 3,
            retry_backoff: Duration::from_millis(0),
            ..defaults.jobs
        },
        uploads: podokin::config::UploadSettings { pressure_reader_exe: Some(env!("CARGO_BIN_EXE_podokin").into()), ..defaults.uploads },
        ..defaults
    }
}

/// A fresh, migrated database; returns (url, tempdir or pg db name).
pub async fn fresh_database(backend: Backend) -> (String, Option<TempDir>, Option<String>) {
    match backend {
        Backend::Sqlite => {
            let dir = TempDir::new("sqlite");
            let url = format!("sqlite://{}/podokin.db", dir.0.display());
            (url, Some(dir), None)
        }
        Backend::Postgres => {
            let admin = Db::connect(&postgres_admin_url(), 2).await.expect("postgres at PODOKIN_TEST_POSTGRES");
            let name = format!("podokin_t_{}", uuid::Uuid::new_v4().simple());
            sqlx::query(sqlx::AssertSqlSafe(format!("CREATE DATABASE {name}"))).execute(&admin.pool).await.expect("create db");
            admin.pool.close().await;
            let base = postgres_admin_url();
            let url = match base.rsplit_once('/') {
                Some((prefix, _)) => format!("{prefix}/{name}"),
                None => panic!("bad postgres url"),
            };
            (url, None, Some(name))
        }
    }
}

pub async fn drop_pg(name: &str) {
    if let Ok(admin) = Db::connect(&postgres_admin_url(), 1).await {
        let _ = sqlx::query(sqlx::AssertSqlSafe(format!("DROP DATABASE IF EXISTS {name} WITH (FORCE)"))).execute(&admin.pool).await;
        admin.pool.close().await;
    }
}

impl TestApp {
    pub async fn spawn(backend: Backend) -> TestApp {
        Self::spawn_with(backend, |_| {}).await
    }

    pub async fn spawn_with(backend: Backend, tweak: impl FnOnce(&mut Config)) -> TestApp {
        let (url, dir, pg_name) = fresh_database(backend).await;
        let mut cfg = test_config(&url);
        tweak(&mut cfg);
        let db = Db::connect(&url, 10).await.expect("connect");
        db.migrate().await.expect("migrate");
        let (clinic_id, admin_key) = db.create_clinic("Test clinic").await.expect("clinic");
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.expect("bind");
        let addr = listener.local_addr().expect("addr");
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let state = podokin::api::AppState::new(db.clone(), cfg.clone(), podokin::jobs::Wakeup::default());
        tokio::spawn(async move {
            let _ = podokin::api::serve(listener, state, async move {
                let _ = rx.await;
            })
            .await;
        });
        TestApp {
            base: format!("http://{addr}"),
            db,
            cfg,
            admin_key,
            clinic_id,
            client: reqwest::Client::new(),
            database_url: url,
            _dir: dir,
            pg_name,
            shutdown: Some(tx),
        }
    }

    pub fn url(&self, path: &str) -> String {
        format!("{}{}", self.base, path)
    }

    /// Run queued jobs until none is runnable.
    pub async fn drain(&self) -> usize {
        podokin::jobs::drain(&self.db, &self.cfg).await.expect("drain")
    }

    /// Create a patient with the admin key; returns its id.
    pub async fn patient(&self, key: &str, external_ref: &str) -> String {
        let r = self
            .client
            .post(self.url("/v1/patients"))
            .bearer_auth(key)
            .json(&serde_json::json!({"external_ref": external_ref, "body_mass_kg": 72.5, "height_m": 1.78, "sex": "female", "birth_year": 1980}))
            .send()
            .await
            .expect("post patient");
        assert_eq!(r.status(), 201, "{}", r.text().await.unwrap_or_default());
        let v: serde_json::Value = r.json().await.expect("json");
        v["id"].as_str().expect("id").to_string()
    }

    /// Rows in a table (for "nothing stored" checks).
    pub async fn count(&self, table: &str) -> i64 {
        let (n,): (i64,) = sqlx::query_as(sqlx::AssertSqlSafe(format!("SELECT COUNT(*) FROM {table}")))
            .fetch_one(&self.db.pool)
            .await
            .expect("count");
        n
    }

    pub async fn stop(mut self) {
        if let Some(tx) = self.shutdown.take() {
            let _ = tx.send(());
        }
        self.db.pool.close().await;
        if let Some(name) = self.pg_name.take() {
            drop_pg(&name).await;
        }
    }
}

/// Assert a problem body: status, content type, code; returns the body.
pub async fn problem(resp: reqwest::Response, status: u16, code: &str) -> serde_json::Value {
    let got = resp.status().as_u16();
    let ct = resp.headers().get("content-type").and_then(|v| v.to_str().ok()).unwrap_or("").to_string();
    let text = resp.text().await.unwrap_or_default();
    assert_eq!(got, status, "unexpected status; body: {text}");
    assert_eq!(ct, "application/problem+json", "body: {text}");
    let v: serde_json::Value = serde_json::from_str(&text).expect("problem json");
    assert_eq!(v["code"], code, "problem: {v}");
    assert_eq!(v["status"], status);
    v
}

/// Generate `#[tokio::test]`s for both backends from one async fn taking a Backend.
#[macro_export]
macro_rules! both_backends {
    ($($name:ident),* $(,)?) => {
        mod sqlite {
            $(#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
            async fn $name() { super::$name(super::common::Backend::Sqlite).await })*
        }
        mod postgres {
            $(#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
            async fn $name() { super::$name(super::common::Backend::Postgres).await })*
        }
    };
}

/// A small footscan APD walk: 40 x 20 cells, 100 frames at 100 Hz, one
/// stance (frames 10..70) with unloaded frames around it
/// (podokin::synth::blob_walk_apd).
/// A short synthetic trial with PiGe markers and GRF (crate::synth) of
/// `seed`, a normal arch on `side`: 50 Hz markers (about 35 stance
/// frames), so a debug-build estimate takes seconds and an optimised
/// stance simulation well under one.
pub fn short_synthetic_trial(dir: &std::path::Path, seed: u64, side: podokin::recording::Side) -> reqwest::multipart::Form {
    use reqwest::multipart::{Form, Part};
    let mut opts = podokin::synth::SynthOptions::from_seed(seed, Some(side), Some(podokin::synth::FootType::Normal));
    opts.marker_rate_hz = 50.0;
    podokin::trial_folder::write_trial(dir, &opts).expect("synthetic trial");
    let read = |n: &str| std::fs::read(dir.join(n)).expect("synthetic file");
    Form::new()
        .part("pressure", Part::bytes(read("pressure.apd")))
        .part("markers", Part::bytes(read("markers.trc")))
        .part("grf", Part::bytes(read("grf.mot")))
        .text("metadata", String::from_utf8(read("metadata.json")).expect("utf-8 metadata"))
}

pub fn footscan_walk() -> Vec<u8> {
    podokin::synth::blob_walk_apd(40, 20, 1).expect("write apd")
}

/// Path of a file in tests/data (real recordings of other labs, with their
/// licences: tests/data/README.md).
pub fn test_data(rel: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data").join(rel)
}
