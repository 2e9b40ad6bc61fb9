//! `diagnostic`: exercises the queue machinery for benchmarks and fault
//! tests (busy work for `duration_ms` with progress; optionally fails the
//! first `fail_attempts` attempts with a retryable or fatal error). Only the
//! CLI and tests enqueue it; the HTTP API cannot.

use super::outcome::{JobError, JobOutput, Progress};
use crate::store::ResultKind;
use serde_json::Value;

/// A diagnostic job's parameters; absent or mistyped ones take their
/// defaults (the job is a test tool, not a clinic's input).
pub struct DiagnosticParams {
    /// How long to keep busy, ms (default 0, at most 600 000).
    duration_ms: u64,
    /// Fail attempts 1..=this (default 0: none fails).
    fail_attempts: i64,
    /// Those failures are fatal rather than retryable (default false).
    fatal: bool,
}

impl DiagnosticParams {
    /// Read from a job's params.
    pub(super) fn of(params: &Value) -> DiagnosticParams {
        DiagnosticParams {
            duration_ms: params.get("duration_ms").and_then(Value::as_u64).unwrap_or(0).min(600_000),
            fail_attempts: params.get("fail_attempts").and_then(Value::as_i64).unwrap_or(0),
            fatal: params.get("fatal").and_then(Value::as_bool).unwrap_or(false),
        }
    }
}

/// The stored `diagnostic` result.
#[derive(serde::Serialize)]
struct DiagnosticResult {
    attempt: i64,
    /// 5 ms sleeps taken.
    ticks: u64,
}

/// Keep busy, then fail or succeed as asked.
pub(super) fn compute(params: &DiagnosticParams, attempt: i64, progress: &Progress) -> Result<JobOutput, JobError> {
    let start = std::time::Instant::now();
    let mut ticks: u64 = 0;
    while start.elapsed().as_millis() < params.duration_ms as u128 {
        if progress.is_cancelled() {
            return Err(JobError::Cancelled);
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
        ticks += 1;
        progress.set(start.elapsed().as_millis() as f64 / params.duration_ms.max(1) as f64);
    }
    if attempt <= params.fail_attempts {
        return Err(if params.fatal {
            JobError::fatal("diagnostic.requested_failure", "A diagnostic job failed on request.", "fatal")
        } else {
            JobError::Retryable {
                code: "diagnostic.requested_failure".into(),
                message: "A diagnostic job failed on request.".into(),
                detail: format!("attempt {attempt} of the first {} set to fail", params.fail_attempts),
            }
        });
    }
    JobOutput::stored(ResultKind::Diagnostic, &DiagnosticResult { attempt, ticks })
}
