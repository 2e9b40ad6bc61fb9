//! What each job kind does. Loading reads the database (async); compute is
//! pure and runs on a blocking thread, calling the science modules.
//!
//! Kinds:
//! - `ingest`: re-reads the stored pressure (and markers, forces), runs the
//!   pressure analysis, stores it as result `pressure_analysis`.
//! - `diagnostic`: exercises the queue machinery for benchmarks and fault
//!   tests (busy work for `duration_ms` with progress; optionally fails the
//!   first `fail_attempts` attempts with a retryable or fatal error). Only the
//!   CLI and tests enqueue it; the HTTP API cannot.

use crate::store::{ClaimedJob, Db, FileRow, StoreError};
use crate::trial::TrialMetadata;
use serde_json::{json, Value};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

/// Why a job attempt did not succeed.
#[derive(Debug, Clone, thiserror::Error)]
pub enum JobError {
    /// Worth another attempt (database away, resource exhausted).
    #[error("{code}: {message}")]
    Retryable {
        /// Stable machine code.
        code: String,
        /// For the clinic's user.
        message: String,
        /// For the clinic's developers (no patient data).
        detail: String,
    },
    /// Will fail again (bad input that needs the model, a diverged solve).
    #[error("{code}: {message}")]
    Fatal {
        /// Stable machine code.
        code: String,
        /// For the clinic's user.
        message: String,
        /// For the clinic's developers.
        detail: String,
    },
    /// Cancellation was requested and the compute stopped.
    #[error("cancelled")]
    Cancelled,
    /// Another claim superseded ours.
    #[error("lease lost")]
    LeaseLost,
}

impl JobError {
    /// A fatal error.
    pub fn fatal(code: &str, message: impl Into<String>, detail: impl Into<String>) -> Self {
        JobError::Fatal { code: code.into(), message: message.into(), detail: detail.into() }
    }

    /// The stored `{code, message, detail}`.
    pub fn to_json(&self) -> Value {
        match self {
            JobError::Retryable { code, message, detail } | JobError::Fatal { code, message, detail } => {
                json!({"code": code, "message": message, "detail": detail})
            }
            JobError::Cancelled => json!({"code": "job.cancelled", "message": "The job was cancelled.", "detail": ""}),
            JobError::LeaseLost => json!({"code": "job.lease_lost", "message": "The job's worker lost its lease.", "detail": ""}),
        }
    }
}

impl From<StoreError> for JobError {
    fn from(e: StoreError) -> Self {
        JobError::Retryable {
            code: "store.unavailable".into(),
            message: "The database was unavailable; the job will be retried.".into(),
            detail: match e {
                StoreError::Unavailable(_) => "database unavailable".into(),
                _ => "database error".into(),
            },
        }
    }
}

/// Progress and cancellation shared between the compute and the heartbeat.
#[derive(Clone, Default)]
pub struct Progress {
    fraction_bits: Arc<AtomicU64>,
    cancelled: Arc<AtomicBool>,
}

impl Progress {
    /// Report progress, 0..1.
    pub fn set(&self, fraction: f64) {
        self.fraction_bits.store(fraction.clamp(0.0, 1.0).to_bits(), Ordering::Relaxed);
    }

    /// The last reported progress.
    pub fn get(&self) -> f64 {
        f64::from_bits(self.fraction_bits.load(Ordering::Relaxed))
    }

    /// Ask the compute to stop.
    pub fn cancel(&self) {
        self.cancelled.store(true, Ordering::Relaxed);
    }

    /// Should the compute stop?
    pub fn is_cancelled(&self) -> bool {
        self.cancelled.load(Ordering::Relaxed)
    }
}

/// What a successful job leaves: a result to store and jobs to queue next.
#[derive(Debug, Default)]
pub struct JobOutput {
    /// (result kind, content).
    pub result: Option<(String, Value)>,
    /// (job kind, params).
    pub follow_ups: Vec<(String, Value)>,
}

/// A job's inputs, loaded from the database.
pub enum JobInput {
    /// Trial files and metadata.
    Ingest { metadata: TrialMetadata, files: Vec<FileRow> },
    /// Queue exercise.
    Diagnostic { params: Value, attempt: i64 },
}

/// Load what a job needs.
pub async fn load(db: &Db, job: &ClaimedJob) -> Result<JobInput, JobError> {
    match job.kind.as_str() {
        "ingest" => {
            let trial_id = job
                .trial_id
                .as_deref()
                .ok_or_else(|| JobError::fatal("job.invalid", "The job has no trial.", "ingest without trial_id"))?;
            let trial = db
                .get_trial(&job.clinic_id, trial_id)
                .await?
                .ok_or_else(|| JobError::fatal("trial.gone", "The trial was deleted.", "trial not found"))?;
            let metadata: TrialMetadata = serde_json::from_str(&trial.metadata)
                .map_err(|_| JobError::fatal("trial.metadata", "The trial's stored metadata is unreadable.", "metadata json"))?;
            let files = db.trial_files(&job.clinic_id, trial_id).await?;
            Ok(JobInput::Ingest { metadata, files })
        }
        "diagnostic" => Ok(JobInput::Diagnostic { params: job.params.clone(), attempt: job.attempt }),
        other => Err(JobError::fatal("job.unknown_kind", "This job kind is not known to this worker.", format!("kind {other}"))),
    }
}

/// Run a job's compute (blocking thread).
pub fn compute(input: JobInput, progress: &Progress) -> Result<JobOutput, JobError> {
    match input {
        JobInput::Ingest { metadata, files } => ingest(&metadata, &files, progress),
        JobInput::Diagnostic { params, attempt } => diagnostic(&params, attempt, progress),
    }
}

fn part<'a>(files: &'a [FileRow], name: &str) -> Option<&'a FileRow> {
    files.iter().find(|f| f.part == name)
}

fn ingest(metadata: &TrialMetadata, files: &[FileRow], progress: &Progress) -> Result<JobOutput, JobError> {
    let pressure = part(files, "pressure")
        .ok_or_else(|| JobError::fatal("pressure.missing", "The trial has no pressure file.", "no pressure part stored"))?;
    let upload = crate::formats::read_pressure(&pressure.content, metadata.units.get("pressure").map(String::as_str))
        .map_err(|e| JobError::fatal("pressure.parse", "The stored pressure file no longer parses.", e.to_string()))?;
    progress.set(0.3);
    let analysis = crate::analysis::pressure_analysis(&upload.recording, metadata)
        .map_err(|e| JobError::fatal(e.code(), e.to_string(), format!("{e:?}")))?;
    progress.set(0.9);
    let follow_ups = Vec::new();
    Ok(JobOutput { result: Some(("pressure_analysis".into(), analysis)), follow_ups })
}

fn diagnostic(params: &Value, attempt: i64, progress: &Progress) -> Result<JobOutput, JobError> {
    let duration_ms = params.get("duration_ms").and_then(Value::as_u64).unwrap_or(0).min(600_000);
    let fail_attempts = params.get("fail_attempts").and_then(Value::as_i64).unwrap_or(0);
    let fatal = params.get("fatal").and_then(Value::as_bool).unwrap_or(false);
    let start = std::time::Instant::now();
    let mut spins: u64 = 0;
    while start.elapsed().as_millis() < duration_ms as u128 {
        if progress.is_cancelled() {
            return Err(JobError::Cancelled);
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
        spins += 1;
        progress.set(start.elapsed().as_millis() as f64 / duration_ms.max(1) as f64);
    }
    if attempt <= fail_attempts {
        let err = JobError::Retryable {
            code: "diagnostic.requested_failure".into(),
            message: "A diagnostic job failed on request.".into(),
            detail: format!("attempt {attempt} of the first {fail_attempts} set to fail"),
        };
        return Err(if fatal { JobError::fatal("diagnostic.requested_failure", "A diagnostic job failed on request.", "fatal") } else { err });
    }
    Ok(JobOutput { result: Some(("diagnostic".into(), json!({"attempt": attempt, "ticks": spins}))), follow_ups: Vec::new() })
}
