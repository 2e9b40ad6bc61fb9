//! Workers: claim jobs from the database queue, run their compute on
//! blocking threads, keep the lease alive with heartbeats, and record the
//! outcome (docs/conventions.md "Jobs": `ingest` -> `estimate` -> `predict`).
//!
//! A worker that dies mid-job loses nothing: its lease expires and another
//! worker re-claims the job; the dead worker's fencing token is stale, so
//! it could not complete the job even if it came back.
//!
//! One file per job kind ([`JobKind`]), each with what it loads and
//! computes and the result it stores: `ingest`, `estimate`, `calibrate`,
//! `predict` (and the sweep pieces `recommend` and `insole_study` share),
//! `recommend`, `insole_study`, `diagnostic`. `input` loads any job and
//! dispatches its compute; `outcome` holds what a compute reports (progress,
//! partial results) and returns (output or [`JobError`]). Loading reads the
//! database (async); compute is pure and runs on a thread of its own,
//! calling the science modules.

mod calibrate;
mod diagnostic;
mod estimate;
mod ingest;
mod input;
mod insole_study;
mod outcome;
mod predict;
mod recommend;

pub use crate::store::{JobKind, ResultKind};
pub use input::has_full_contact;
pub use insole_study::is_study_trial;
pub use outcome::{JobError, JobOutput, PartialResult, Progress};

use crate::config::Config;
use crate::store::{ClaimedJob, Db, LeaseCheck, StoreError};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::{watch, Notify};

/// Wakes idle in-process workers when the API queues a job.
#[derive(Clone, Default)]
pub struct Wakeup(Arc<Notify>);

impl Wakeup {
    /// Tell one idle worker there is work.
    pub fn notify(&self) {
        self.0.notify_waiters();
    }
}

/// Start `cfg.jobs.workers` worker loops; they stop when `shutdown` turns true.
pub fn spawn_pool(db: Db, cfg: Config, wakeup: Wakeup, shutdown: watch::Receiver<bool>) -> Vec<tokio::task::JoinHandle<()>> {
    (0..cfg.jobs.workers)
        .map(|i| {
            let db = db.clone();
            let cfg = cfg.clone();
            let wakeup = wakeup.clone();
            let mut shutdown = shutdown.clone();
            tokio::spawn(async move {
                let name = format!("{}#{i}", cfg.jobs.worker_name);
                loop {
                    if *shutdown.borrow() {
                        break;
                    }
                    match run_one(&db, &cfg, &name).await {
                        Ok(true) => continue,
                        Ok(false) => {}
                        Err(e) => tracing::warn!(worker = %name, error = %e, "claim failed; database unavailable?"),
                    }
                    tokio::select! {
                        _ = wakeup.0.notified() => {}
                        _ = tokio::time::sleep(cfg.jobs.poll) => {}
                        _ = shutdown.changed() => {}
                    }
                }
            })
        })
        .collect()
}

/// Run queued jobs in this task until none is runnable; returns how many
/// ran. Tests use it to drain the queue without sleeps.
pub async fn drain(db: &Db, cfg: &Config) -> Result<usize, StoreError> {
    let mut n = 0;
    while run_one(db, cfg, &format!("{}#drain", cfg.jobs.worker_name)).await? {
        n += 1;
    }
    Ok(n)
}

/// Claim and run one job. Ok(false) when there was nothing to claim.
pub async fn run_one(db: &Db, cfg: &Config, worker: &str) -> Result<bool, StoreError> {
    let lease_ms = cfg.jobs.lease.as_millis() as i64;
    let Some(job) = db.claim(worker, lease_ms).await? else { return Ok(false) };
    let span = tracing::info_span!("job", job_id = %job.id, kind = %job.kind, attempt = job.attempt);
    let _enter = span.enter();
    drop(_enter);
    let started = Instant::now();
    tracing::info!(parent: &span, "job started");
    let outcome = execute(db, cfg, &job).await;
    let elapsed = started.elapsed();
    let label = match &outcome {
        Ok(_) => "succeeded",
        Err(JobError::Retryable { .. }) => "retried",
        Err(JobError::Fatal { .. }) => "failed",
        Err(JobError::Cancelled) => "cancelled",
        Err(JobError::LeaseLost) => "lease_lost",
    };
    crate::telemetry::observe_job(&job.kind, label, elapsed);
    match outcome {
        Ok(out) => {
            let follow: Vec<(JobKind, serde_json::Value, i64)> =
                out.follow_ups.iter().map(|(k, p)| (*k, p.clone(), cfg.jobs.max_attempts)).collect();
            let result = out.result.as_ref().map(|(k, v)| (*k, v));
            let done = with_retry(|| db.complete(&job, result, &follow)).await?;
            if done {
                tracing::info!(parent: &span, ms = elapsed.as_millis() as u64, "job succeeded");
            } else {
                tracing::warn!(parent: &span, "completion refused: lease superseded (stale fencing token)");
            }
        }
        Err(JobError::Cancelled) => {
            with_retry(|| db.mark_cancelled(&job)).await?;
            tracing::info!(parent: &span, "job cancelled");
        }
        Err(JobError::LeaseLost) => {
            tracing::warn!(parent: &span, "lease lost while running; result discarded");
        }
        Err(e) => {
            let retryable = matches!(e, JobError::Retryable { .. });
            let backoff = cfg.jobs.retry_backoff.as_millis() as i64 * (1_i64 << (job.attempt - 1).clamp(0, 10));
            let body = e.to_json();
            if let JobError::Retryable { detail, code, .. } | JobError::Fatal { detail, code, .. } = &e {
                tracing::warn!(parent: &span, code = %code, detail = %detail, retryable, "job attempt failed");
            }
            with_retry(|| db.fail(&job, &body, retryable, backoff)).await?;
        }
    }
    // The job's inputs, workspaces and result are dropped by now: hand their
    // pages back so the process' memory does not keep each job's peak.
    let _ = tokio::task::spawn_blocking(crate::memory::release_freed_memory).await;
    Ok(true)
}

/// Retry a store call a few times while the database is briefly away.
async fn with_retry<T, F, Fut>(mut f: F) -> Result<T, StoreError>
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = Result<T, StoreError>>,
{
    let mut delay = Duration::from_millis(100);
    for _ in 0..8 {
        match f().await {
            Err(StoreError::Unavailable(_)) => {
                tokio::time::sleep(delay).await;
                delay = (delay * 2).min(Duration::from_secs(5));
            }
            other => return other,
        }
    }
    f().await
}

/// Keep a trial's sweep of the study `job` (fenced); false when the lease is lost.
async fn keep_partial(db: &Db, job: &ClaimedJob, p: &PartialResult) -> bool {
    match with_retry(|| db.store_study_sweep(job, &p.trial_id, &p.content)).await {
        Ok(held) => held,
        Err(e) => {
            // The work is not lost for good: a later attempt redoes it.
            tracing::warn!(job_id = %job.id, error = %e, "partial result not stored");
            true
        }
    }
}

/// Load inputs, run the compute on a blocking thread while heartbeating
/// and storing the partial results it hands over ([`Progress::keep`]).
async fn execute(db: &Db, cfg: &Config, job: &ClaimedJob) -> Result<JobOutput, JobError> {
    let loaded = input::load(db, job).await?;
    let (partial_tx, mut partials) = tokio::sync::mpsc::unbounded_channel();
    let progress = Progress::with_partials(partial_tx);
    let compute_progress = progress.clone();
    let mut compute = compute_thread(cfg.jobs.compute_nice, move || input::compute(loaded, &compute_progress));
    let mut ticker = tokio::time::interval(cfg.jobs.heartbeat);
    ticker.tick().await;
    let lease_ms = cfg.jobs.lease.as_millis() as i64;
    let mut lost = false;
    let result = loop {
        tokio::select! {
            r = &mut compute => break r,
            Some(p) = partials.recv() => {
                if !keep_partial(db, job, &p).await {
                    lost = true;
                    progress.cancel();
                }
            }
            _ = ticker.tick() => {
                match db.heartbeat(job, lease_ms, progress.get()).await {
                    Ok(LeaseCheck::Held) => {}
                    Ok(LeaseCheck::CancelRequested) => progress.cancel(),
                    Ok(LeaseCheck::Lost) => { lost = true; progress.cancel(); }
                    Err(e) => tracing::warn!(job_id = %job.id, error = %e, "heartbeat failed"),
                }
            }
        }
    };
    // What the compute kept just before it returned.
    while let Ok(p) = partials.try_recv() {
        if !lost && !keep_partial(db, job, &p).await {
            lost = true;
        }
    }
    if lost {
        return Err(JobError::LeaseLost);
    }
    match result {
        Ok(Ok(r)) => r,
        Ok(Err(_panic)) => Err(JobError::Fatal {
            code: "internal.panic".into(),
            message: "The computation stopped unexpectedly; the team has been notified.".into(),
            detail: "worker compute thread panicked".into(),
        }),
        Err(_gone) => Err(JobError::Fatal {
            code: "internal.panic".into(),
            message: "The computation stopped unexpectedly; the team has been notified.".into(),
            detail: "worker compute thread could not start or went away".into(),
        }),
    }
}

/// What a compute thread hands back: its value, or the panic that ended it.
type ComputeOutcome<T> = Result<T, Box<dyn std::any::Any + Send>>;

/// Runs `f` on a thread of its own at nice `nice` (JobSettings::compute_nice)
/// and answers with its value, or its panic, when it ends. A thread per job
/// rather than tokio's blocking pool: a thread cannot take back a priority
/// it gave up without CAP_SYS_NICE, and the pool's threads also parse the
/// API's uploads. Starting a thread costs tens of microseconds; a job runs
/// for milliseconds to minutes.
fn compute_thread<T: Send + 'static>(
    nice: i32,
    f: impl FnOnce() -> T + Send + 'static,
) -> tokio::sync::oneshot::Receiver<ComputeOutcome<T>> {
    let (tx, rx) = tokio::sync::oneshot::channel();
    let spawned = std::thread::Builder::new().name("podokin-compute".into()).spawn(move || {
        lower_this_threads_priority(nice);
        let _ = tx.send(std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)));
    });
    if let Err(e) = spawned {
        // The receiver then reports the thread as gone.
        tracing::error!(error = %e, "cannot start a compute thread");
    }
    rx
}

/// Sets the calling thread's nice value (Linux: `setpriority(PRIO_PROCESS,
/// tid, nice)` acts on one thread). Raising nice needs no privilege; a
/// failure is logged and the thread computes at its old priority.
fn lower_this_threads_priority(nice: i32) {
    if nice <= 0 {
        return;
    }
    #[cfg(target_os = "linux")]
    {
        // SAFETY: gettid and setpriority take and return plain integers.
        let rc = unsafe {
            let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
            libc::setpriority(libc::PRIO_PROCESS, tid, nice)
        };
        if rc != 0 {
            tracing::warn!(nice, error = %std::io::Error::last_os_error(), "cannot lower the compute thread's priority");
        }
    }
}

#[cfg(test)]
mod compute_thread_tests {
    use super::compute_thread;

    /// The calling thread's nice value: field 19 of /proc/thread-self/stat
    /// (the 17th after the parenthesised command name).
    #[cfg(target_os = "linux")]
    fn this_threads_nice() -> i64 {
        let stat = std::fs::read_to_string("/proc/thread-self/stat").expect("/proc/thread-self/stat");
        let after_name = stat.rsplit_once(')').map(|(_, rest)| rest).unwrap_or("");
        after_name.split_whitespace().nth(16).and_then(|v| v.parse().ok()).expect("nice field")
    }

    #[tokio::test]
    async fn compute_threads_return_values_catch_panics_and_run_niced() {
        assert_eq!(compute_thread(10, || 6 * 7).await.unwrap().unwrap(), 42);
        let panicked = compute_thread(0, || -> i32 { panic!("a compute panic on purpose") }).await.unwrap();
        assert!(panicked.is_err());
        #[cfg(target_os = "linux")]
        {
            let base = this_threads_nice();
            let niced = compute_thread(7, this_threads_nice).await.unwrap().unwrap();
            // (a test runner already above nice 7 may not come down to it)
            if base <= 7 {
                assert_eq!(niced, 7, "the compute thread runs at the nice it was given");
            }
            assert_eq!(this_threads_nice(), base, "the caller's thread keeps its priority");
        }
    }
}
