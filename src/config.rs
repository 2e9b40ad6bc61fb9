//! Service configuration: command-line flags with environment fallbacks.
//! Defaults suit one clinic machine; tests shorten the lease and heartbeat.

use std::time::Duration;

/// Settings shared by `serve` and `worker`, by concern: the database, the
/// job workers, uploads, the HTTP API, per-clinic quotas.
#[derive(Debug, Clone)]
pub struct Config {
    /// `sqlite://podokin.db` (default) or `postgres://...`.
    pub database_url: String,
    /// The job workers and the queue's timing.
    pub jobs: JobSettings,
    /// Upload size, concurrency and the Excel reader's process.
    pub uploads: UploadSettings,
    /// The JSON API's body limit and CORS.
    pub http: HttpSettings,
    /// Per-clinic request rate and storage quotas.
    pub quotas: QuotaSettings,
}

/// The job workers of this process and the queue's timing.
#[derive(Debug, Clone)]
pub struct JobSettings {
    /// Worker threads for compute (default: number of cores; 0 = API only).
    pub workers: usize,
    /// How long a claimed job is ours without a heartbeat (default 30 s).
    pub lease: Duration,
    /// How often a running job renews its lease and reports progress (5 s).
    pub heartbeat: Duration,
    /// How often an idle worker looks for jobs other processes queued (0.5 s).
    pub poll: Duration,
    /// Nice value of the workers' compute threads (Linux `setpriority`,
    /// 0-19; default 0, the API's priority). Above 0 the scheduler gives
    /// the API's threads the cores first when both want them. Measured with
    /// `cargo bench --bench load` (docs/reliability.md, 2026-12-24) it did
    /// not pay on this 2-core machine with the load generator in the same
    /// process: in two runs, reads' p99 at 64 clients was 41.5 and 36.7 ms
    /// at nice 10 against 33.6 and 45.2 ms at nice 0 (run-to-run noise),
    /// while the workers kept 23-30 % of their no-request rate under reads
    /// at nice 10 against 41-49 % at nice 0. So the default stays 0.
    pub compute_nice: i32,
    /// Attempts allowed for a job whose errors are retryable (default 3).
    pub max_attempts: i64,
    /// First retry delay; doubles per attempt (default 2 s).
    pub retry_backoff: Duration,
    /// A name for this process's workers in leases (host:pid by default).
    pub worker_name: String,
}

/// Uploads: how large, how many at once, and who parses Excel workbooks.
#[derive(Debug, Clone)]
pub struct UploadSettings {
    /// Largest accepted upload (whole multipart body), bytes. Default 50 MB.
    pub max_bytes: usize,
    /// Uploads read and parsed at once; one more is answered 503
    /// `upload.busy` with `Retry-After` instead of waiting in a queue
    /// (each holds up to `max_bytes` while it is read and checked).
    /// Default: 4 per core, at least 4 ([`default_max_concurrent_uploads`]).
    pub max_concurrent: usize,
    /// The podokin binary that parses uploaded Excel workbooks in a child
    /// process (`crate::isolate`); `None`: this process' own executable.
    /// Tests running the API inside a test binary point it at podokin.
    pub pressure_reader_exe: Option<std::path::PathBuf>,
}

/// The JSON API.
#[derive(Debug, Clone)]
pub struct HttpSettings {
    /// Largest accepted JSON body, bytes (default 1 MiB).
    pub max_json_bytes: usize,
    /// Origins allowed by CORS; empty = closed (the default).
    pub cors_origins: Vec<String>,
}

/// Per-clinic limits (0 = unlimited for each).
#[derive(Debug, Clone)]
pub struct QuotaSettings {
    /// Requests per window per clinic; see `api::ratelimit`.
    pub rate_limit_per_minute: u32,
    /// The rate limit's window: one minute (tests shorten it).
    pub rate_limit_window: Duration,
    /// Bytes of stored trial files.
    pub stored_bytes: u64,
    /// Trials accepted in any 24 h.
    pub uploads_per_day: u32,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            database_url: "sqlite://podokin.db".into(),
            jobs: JobSettings::default(),
            uploads: UploadSettings::default(),
            http: HttpSettings::default(),
            quotas: QuotaSettings::default(),
        }
    }
}

impl Default for JobSettings {
    fn default() -> Self {
        JobSettings {
            workers: std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2),
            lease: Duration::from_secs(30),
            heartbeat: Duration::from_secs(5),
            poll: Duration::from_millis(500),
            compute_nice: DEFAULT_COMPUTE_NICE,
            max_attempts: 3,
            retry_backoff: Duration::from_secs(2),
            worker_name: default_worker_name(),
        }
    }
}

impl Default for UploadSettings {
    fn default() -> Self {
        UploadSettings { max_bytes: 50 * 1024 * 1024, max_concurrent: default_max_concurrent_uploads(), pressure_reader_exe: None }
    }
}

impl Default for HttpSettings {
    fn default() -> Self {
        HttpSettings { max_json_bytes: 1024 * 1024, cors_origins: Vec::new() }
    }
}

impl Default for QuotaSettings {
    fn default() -> Self {
        QuotaSettings { rate_limit_per_minute: 0, rate_limit_window: Duration::from_secs(60), stored_bytes: 0, uploads_per_day: 0 }
    }
}

/// [`JobSettings::compute_nice`]'s default: 0, the API's own priority (see
/// there for the measurement that kept it).
pub const DEFAULT_COMPUTE_NICE: i32 = 0;

/// 4 uploads per core, at least 4: parsing is CPU-bound on the blocking
/// pool, so more at once only makes each slower, while a clinic's plate
/// software posts one trial at a time. On this project's 2-core machine: 8,
/// i.e. at most 8 x 50 MB of upload bodies held at once.
pub fn default_max_concurrent_uploads() -> usize {
    4 * std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1).max(1)
}

/// `host:pid`, for telling workers apart in leases and logs.
pub fn default_worker_name() -> String {
    let host = std::fs::read_to_string("/etc/hostname").map(|h| h.trim().to_string()).unwrap_or_else(|_| "host".into());
    format!("{host}:{}", std::process::id())
}
