//! What a job attempt ends with: its output (a result to store, jobs to
//! queue next) or why it did not succeed, and the progress and partial
//! results a running compute reports.

use crate::store::{JobKind, ResultKind, StoreError};
use serde_json::{json, Value};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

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

/// A trial's sweep a running insole study keeps before it completes
/// ([`Progress::keep`]); the worker stores it at once (table
/// `study_sweep`), fenced by the lease.
#[derive(Debug, Clone)]
pub struct PartialResult {
    /// The trial the sweep belongs to.
    pub trial_id: String,
    /// The sweep (crate::insoles::SweepResult as JSON).
    pub content: Value,
}

/// Progress and cancellation shared between the compute and the heartbeat,
/// and the channel of the compute's partial results.
#[derive(Clone, Default)]
pub struct Progress {
    fraction_bits: Arc<AtomicU64>,
    cancelled: Arc<AtomicBool>,
    partials: Option<tokio::sync::mpsc::UnboundedSender<PartialResult>>,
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

    /// Progress whose [`Progress::keep`] sends to `tx`.
    pub fn with_partials(tx: tokio::sync::mpsc::UnboundedSender<PartialResult>) -> Progress {
        Progress { partials: Some(tx), ..Progress::default() }
    }

    /// Hand a finished part of the job's work to the worker to store now
    /// (dropped when nothing listens: the compute's own result is complete
    /// without it).
    pub fn keep(&self, trial_id: &str, content: Value) {
        if let Some(tx) = &self.partials {
            let _ = tx.send(PartialResult { trial_id: trial_id.into(), content });
        }
    }
}

/// What a successful job leaves: a result to store and jobs to queue next.
#[derive(Debug, Default)]
pub struct JobOutput {
    /// (result kind, content).
    pub result: Option<(ResultKind, Value)>,
    /// (job kind, params).
    pub follow_ups: Vec<(JobKind, Value)>,
}

impl JobOutput {
    /// A result of `kind` (anything serialisable as a JSON object), no follow-ups.
    pub fn stored<T: serde::Serialize>(kind: ResultKind, content: &T) -> Result<JobOutput, JobError> {
        Ok(JobOutput { result: Some((kind, to_json_value(content)?)), follow_ups: Vec::new() })
    }
}

/// `v` as JSON; a failure is fatal (a result that cannot be stored).
pub fn to_json_value<T: serde::Serialize>(v: &T) -> Result<Value, JobError> {
    serde_json::to_value(v).map_err(|e| JobError::fatal("internal.serialize", "The result could not be stored.", e.to_string()))
}
