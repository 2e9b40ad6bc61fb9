//! The durable job queue, in the database (docs/conventions.md "Jobs").
//!
//! A job is claimed with a lease: Postgres picks it with
//! `FOR UPDATE SKIP LOCKED` (concurrent workers never block on each other's
//! rows), SQLite with one atomic `UPDATE ... WHERE id = (SELECT ...) RETURNING`
//! (SQLite serialises writers). Each claim increments the job's fencing
//! token; heartbeats, progress and completion all carry the token, and a
//! statement whose token is stale changes nothing, so a worker that lost its
//! lease (paused, partitioned, presumed dead) can never complete the job a
//! second time after another worker re-claimed it.

use super::{new_id, now_ms, Backend, Db, JobKind, ResultKind, StoreError};
use serde::Serialize;
use sqlx::Row;

/// A job as the API shows it.
#[derive(Debug, Clone, Serialize, sqlx::FromRow)]
pub struct JobRow {
    /// Job id.
    pub id: String,
    /// Its trial, if any.
    pub trial_id: Option<String>,
    /// A [`JobKind`]'s stored name (a string: rows written by another
    /// build may name a kind this one does not know).
    pub kind: String,
    /// queued / running / succeeded / failed / cancelled.
    pub state: String,
    /// Parameters, JSON text.
    pub params: String,
    /// 0..1.
    pub progress: f64,
    /// Claims so far.
    pub attempts: i64,
    /// Claims allowed.
    pub max_attempts: i64,
    /// Error JSON text `{code, message, detail}`.
    pub error: Option<String>,
    /// Created, Unix ms.
    pub created_ms: i64,
    /// First claimed, Unix ms.
    pub started_ms: Option<i64>,
    /// Finished, Unix ms.
    pub finished_ms: Option<i64>,
    /// Not before, Unix ms (retry backoff).
    pub run_after_ms: i64,
}

impl JobRow {
    /// Is this a job of `kind`?
    pub fn is(&self, kind: JobKind) -> bool {
        self.kind == kind.as_str()
    }
}

/// A claimed job: what a worker needs to run it and to prove its lease.
#[derive(Debug, Clone)]
pub struct ClaimedJob {
    /// Job id.
    pub id: String,
    /// Its clinic.
    pub clinic_id: String,
    /// Its trial.
    pub trial_id: Option<String>,
    /// Kind.
    pub kind: String,
    /// Parameters JSON.
    pub params: serde_json::Value,
    /// This claim's number (1 = first).
    pub attempt: i64,
    /// Claims allowed.
    pub max_attempts: i64,
    /// The lease's fencing token.
    pub token: i64,
}

/// What a lease-guarded statement found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LeaseCheck {
    /// The lease is ours and the statement took effect.
    Held,
    /// The lease is ours but cancellation was requested.
    CancelRequested,
    /// The token is stale: another claim superseded ours. Stop working.
    Lost,
}

/// The claim's condition that holds an `estimate` job back while a static
/// trial of the same patient is still being ingested or calibrated (queued,
/// or running), so that the estimate uses the calibration that is coming
/// (issue 16: many workers, uploads seconds apart). Not a deadlock: the
/// jobs it waits for are never held back themselves.
const WAITS_FOR_CALIBRATION: &str = "job.kind = 'estimate' AND EXISTS (\
     SELECT 1 FROM job c JOIN trial tc ON tc.id = c.trial_id JOIN trial te ON te.id = job.trial_id \
     WHERE tc.patient_id = te.patient_id AND tc.kind = 'static' AND c.id <> job.id \
     AND c.kind IN ('ingest', 'calibrate') AND c.state IN ('queued', 'running'))";

/// A LIKE pattern (escape character `\`) matching job params that hold
/// `"patient_id":"<id>"` as serde_json writes it.
pub fn patient_params_pattern(patient_id: &str) -> String {
    let json = serde_json::to_string(patient_id).unwrap_or_default();
    let mut escaped = String::with_capacity(json.len() + 8);
    for c in json.chars() {
        if matches!(c, '\\' | '%' | '_') {
            escaped.push('\\');
        }
        escaped.push(c);
    }
    format!("%\"patient_id\":{escaped}%")
}

const JOB_COLUMNS: &str = "id, trial_id, kind, state, params, progress, attempts, max_attempts, error, created_ms, started_ms, finished_ms, run_after_ms";

/// Insert a queued job inside a transaction; returns its id.
pub async fn insert_job(
    tx: &mut sqlx::Transaction<'_, sqlx::Any>,
    clinic_id: &str,
    trial_id: Option<&str>,
    kind: JobKind,
    params: &serde_json::Value,
    max_attempts: i64,
) -> Result<String, StoreError> {
    let id = new_id();
    let now = now_ms();
    sqlx::query(
        "INSERT INTO job (id, clinic_id, trial_id, kind, state, params, max_attempts, run_after_ms, created_ms) \
         VALUES ($1, $2, $3, $4, 'queued', $5, $6, $7, $8)",
    )
    .bind(&id)
    .bind(clinic_id)
    .bind(trial_id)
    .bind(kind.as_str())
    .bind(params.to_string())
    .bind(max_attempts)
    .bind(now)
    .bind(now)
    .execute(&mut **tx)
    .await?;
    Ok(id)
}

impl Db {
    /// Enqueue a job outside any other transaction.
    pub async fn enqueue(
        &self,
        clinic_id: &str,
        trial_id: Option<&str>,
        kind: JobKind,
        params: &serde_json::Value,
        max_attempts: i64,
    ) -> Result<String, StoreError> {
        let mut tx = self.pool.begin().await?;
        let id = insert_job(&mut tx, clinic_id, trial_id, kind, params, max_attempts).await?;
        tx.commit().await?;
        Ok(id)
    }

    /// One job of the clinic.
    pub async fn get_job(&self, clinic_id: &str, id: &str) -> Result<Option<JobRow>, StoreError> {
        Ok(sqlx::query_as(sqlx::AssertSqlSafe(format!(
            "SELECT {JOB_COLUMNS} FROM job WHERE clinic_id = $1 AND id = $2"
        )))
        .bind(clinic_id)
        .bind(id)
        .fetch_optional(&self.pool)
        .await?)
    }

    /// Jobs of a trial, oldest first.
    pub async fn trial_jobs(&self, clinic_id: &str, trial_id: &str) -> Result<Vec<JobRow>, StoreError> {
        Ok(sqlx::query_as(sqlx::AssertSqlSafe(format!(
            "SELECT {JOB_COLUMNS} FROM job WHERE clinic_id = $1 AND trial_id = $2 ORDER BY created_ms, id"
        )))
        .bind(clinic_id)
        .bind(trial_id)
        .fetch_all(&self.pool)
        .await?)
    }

    /// Patient-scoped jobs (no trial; `params.patient_id` names the
    /// patient) of a kind, oldest first.
    pub async fn patient_jobs(&self, clinic_id: &str, patient_id: &str, kind: JobKind) -> Result<Vec<JobRow>, StoreError> {
        let rows: Vec<JobRow> = sqlx::query_as(sqlx::AssertSqlSafe(format!(
            "SELECT {JOB_COLUMNS} FROM job WHERE clinic_id = $1 AND kind = $2 AND trial_id IS NULL \
             AND params LIKE $3 ESCAPE '\\' ORDER BY created_ms, id"
        )))
        .bind(clinic_id)
        .bind(kind.as_str())
        .bind(patient_params_pattern(patient_id))
        .fetch_all(&self.pool)
        .await?;
        // The pattern narrows; the parsed params decide.
        Ok(rows
            .into_iter()
            .filter(|j| {
                serde_json::from_str::<serde_json::Value>(&j.params)
                    .is_ok_and(|p| p.get("patient_id").and_then(|v| v.as_str()) == Some(patient_id))
            })
            .collect())
    }

    /// Number of queued jobs ahead of this one (0 = next), over all clinics:
    /// a count, so no other clinic's data is revealed.
    pub async fn queue_position(&self, job: &JobRow) -> Result<i64, StoreError> {
        let (n,): (i64,) = sqlx::query_as(
            "SELECT COUNT(*) FROM job WHERE state = 'queued' AND (created_ms < $1 OR (created_ms = $1 AND id < $2))",
        )
        .bind(job.created_ms)
        .bind(&job.id)
        .fetch_one(&self.pool)
        .await?;
        Ok(n)
    }

    /// Queued and running job counts (for /metrics).
    pub async fn queue_depth(&self) -> Result<(i64, i64), StoreError> {
        let rows = sqlx::query("SELECT state, COUNT(*) FROM job WHERE state IN ('queued', 'running') GROUP BY state")
            .fetch_all(&self.pool)
            .await?;
        let mut queued = 0;
        let mut running = 0;
        for r in rows {
            let state: String = r.get(0);
            let n: i64 = r.get(1);
            if state == "queued" { queued = n } else { running = n }
        }
        Ok((queued, running))
    }

    /// Claim the oldest runnable job, or re-claim one whose lease expired.
    /// Jobs whose lease expired on their last allowed attempt are failed
    /// first (`worker.lost`), so a job that kills its workers cannot loop.
    pub async fn claim(&self, worker: &str, lease_ms: i64) -> Result<Option<ClaimedJob>, StoreError> {
        let now = now_ms();
        let lost = serde_json::json!({
            "code": "worker.lost",
            "message": "The job's worker stopped responding on every allowed attempt.",
            "detail": "lease expired on the last attempt"
        })
        .to_string();
        sqlx::query(
            "UPDATE job SET state = 'failed', error = $1, finished_ms = $2, lease_owner = NULL \
             WHERE state = 'running' AND lease_expires_ms < $2 AND attempts >= max_attempts",
        )
        .bind(&lost)
        .bind(now)
        .execute(&self.pool)
        .await?;
        let pick = match self.backend {
            Backend::Postgres => {
                "SELECT id FROM job WHERE ((state = 'queued' AND run_after_ms <= $3) \
                 OR (state = 'running' AND lease_expires_ms < $3)) AND NOT (WAITS_FOR_CALIBRATION) \
                 ORDER BY created_ms, id LIMIT 1 FOR UPDATE SKIP LOCKED"
            }
            Backend::Sqlite => {
                "SELECT id FROM job WHERE ((state = 'queued' AND run_after_ms <= $3) \
                 OR (state = 'running' AND lease_expires_ms < $3)) AND NOT (WAITS_FOR_CALIBRATION) \
                 ORDER BY created_ms, id LIMIT 1"
            }
        };
        let pick = pick.replace("WAITS_FOR_CALIBRATION", WAITS_FOR_CALIBRATION);
        let sql = format!(
            "UPDATE job SET state = 'running', attempts = attempts + 1, lease_owner = $1, \
             lease_expires_ms = $2, fencing_token = fencing_token + 1, \
             started_ms = COALESCE(started_ms, $3) WHERE id = ({pick}) \
             RETURNING id, clinic_id, trial_id, kind, params, attempts, max_attempts, fencing_token"
        );
        let row = sqlx::query(sqlx::AssertSqlSafe(sql))
            .bind(worker)
            .bind(now + lease_ms)
            .bind(now)
            .fetch_optional(&self.pool)
            .await?;
        Ok(row.map(|r| ClaimedJob {
            id: r.get(0),
            clinic_id: r.get(1),
            trial_id: r.get(2),
            kind: r.get(3),
            params: serde_json::from_str(&r.get::<String, _>(4)).unwrap_or(serde_json::Value::Null),
            attempt: r.get(5),
            max_attempts: r.get(6),
            token: r.get(7),
        }))
    }

    /// Extend the lease and record progress; tells whether the lease is still ours.
    pub async fn heartbeat(&self, job: &ClaimedJob, lease_ms: i64, progress: f64) -> Result<LeaseCheck, StoreError> {
        let row: Option<(i64,)> = sqlx::query_as(
            "UPDATE job SET lease_expires_ms = $1, progress = $2 \
             WHERE id = $3 AND fencing_token = $4 AND state = 'running' RETURNING cancel_requested",
        )
        .bind(now_ms() + lease_ms)
        .bind(progress.clamp(0.0, 1.0))
        .bind(&job.id)
        .bind(job.token)
        .fetch_optional(&self.pool)
        .await?;
        Ok(match row {
            None => LeaseCheck::Lost,
            Some((0,)) => LeaseCheck::Held,
            Some(_) => LeaseCheck::CancelRequested,
        })
    }

    /// Complete a job: store its result and enqueue follow-up jobs in one
    /// transaction, only if the fencing token is current. Returns false (and
    /// writes nothing) when the lease was lost.
    pub async fn complete(
        &self,
        job: &ClaimedJob,
        result: Option<(ResultKind, &serde_json::Value)>,
        follow_ups: &[(JobKind, serde_json::Value, i64)],
    ) -> Result<bool, StoreError> {
        let now = now_ms();
        let mut tx = self.pool.begin().await?;
        let r = sqlx::query(
            "UPDATE job SET state = 'succeeded', progress = 1, finished_ms = $1, lease_owner = NULL, error = NULL \
             WHERE id = $2 AND fencing_token = $3 AND state = 'running'",
        )
        .bind(now)
        .bind(&job.id)
        .bind(job.token)
        .execute(&mut *tx)
        .await?;
        if r.rows_affected() != 1 {
            tx.rollback().await?;
            return Ok(false);
        }
        if let Some((kind, content)) = result {
            sqlx::query(
                "INSERT INTO result (id, clinic_id, trial_id, job_id, kind, content, created_ms) VALUES ($1, $2, $3, $4, $5, $6, $7)",
            )
            .bind(new_id())
            .bind(&job.clinic_id)
            .bind(&job.trial_id)
            .bind(&job.id)
            .bind(kind.as_str())
            .bind(content.to_string())
            .bind(now)
            .execute(&mut *tx)
            .await?;
        }
        for (kind, params, max_attempts) in follow_ups {
            insert_job(&mut tx, &job.clinic_id, job.trial_id.as_deref(), *kind, params, *max_attempts).await?;
        }
        tx.commit().await?;
        Ok(true)
    }

    /// Keep one trial's sweep of a running insole study (table
    /// `study_sweep`) before the job completes, so a re-claimed job resumes
    /// without redoing it; only if the fencing token is current (the row
    /// lock of the job's UPDATE orders it against a re-claim). A sweep
    /// already kept for the trial stays. Returns false (and writes nothing)
    /// when the lease was lost.
    pub async fn store_study_sweep(&self, job: &ClaimedJob, trial_id: &str, content: &serde_json::Value) -> Result<bool, StoreError> {
        let mut tx = self.pool.begin().await?;
        let r = sqlx::query("UPDATE job SET progress = progress WHERE id = $1 AND fencing_token = $2 AND state = 'running'")
            .bind(&job.id)
            .bind(job.token)
            .execute(&mut *tx)
            .await?;
        if r.rows_affected() != 1 {
            tx.rollback().await?;
            return Ok(false);
        }
        sqlx::query(
            "INSERT INTO study_sweep (job_id, trial_id, clinic_id, content, created_ms) VALUES ($1, $2, $3, $4, $5) \
             ON CONFLICT (job_id, trial_id) DO NOTHING",
        )
        .bind(&job.id)
        .bind(trial_id)
        .bind(&job.clinic_id)
        .bind(content.to_string())
        .bind(now_ms())
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(true)
    }

    /// The sweeps an insole study job has kept: (trial_id, content).
    pub async fn study_sweeps(&self, clinic_id: &str, job_id: &str) -> Result<Vec<(String, String)>, StoreError> {
        Ok(sqlx::query_as("SELECT trial_id, content FROM study_sweep WHERE clinic_id = $1 AND job_id = $2 ORDER BY created_ms, trial_id")
            .bind(clinic_id)
            .bind(job_id)
            .fetch_all(&self.pool)
            .await?)
    }

    /// Record a failed attempt. Retryable errors go back to the queue after
    /// `backoff_ms` while attempts remain; fatal ones (and the last attempt)
    /// fail the job with its error kept. Returns the new state, or None if
    /// the lease was lost.
    pub async fn fail(
        &self,
        job: &ClaimedJob,
        error: &serde_json::Value,
        retryable: bool,
        backoff_ms: i64,
    ) -> Result<Option<&'static str>, StoreError> {
        let now = now_ms();
        let (state, sql) = if retryable && job.attempt < job.max_attempts {
            (
                "queued",
                "UPDATE job SET state = 'queued', run_after_ms = $1, error = $2, lease_owner = NULL, lease_expires_ms = NULL \
                 WHERE id = $3 AND fencing_token = $4 AND state = 'running'",
            )
        } else {
            (
                "failed",
                "UPDATE job SET state = 'failed', finished_ms = $1, error = $2, lease_owner = NULL \
                 WHERE id = $3 AND fencing_token = $4 AND state = 'running'",
            )
        };
        let at = if state == "queued" { now + backoff_ms } else { now };
        let r = sqlx::query(sql)
            .bind(at)
            .bind(error.to_string())
            .bind(&job.id)
            .bind(job.token)
            .execute(&self.pool)
            .await?;
        Ok((r.rows_affected() == 1).then_some(state))
    }

    /// Mark a running job cancelled (the worker saw the request).
    pub async fn mark_cancelled(&self, job: &ClaimedJob) -> Result<bool, StoreError> {
        let r = sqlx::query(
            "UPDATE job SET state = 'cancelled', finished_ms = $1, lease_owner = NULL \
             WHERE id = $2 AND fencing_token = $3 AND state = 'running'",
        )
        .bind(now_ms())
        .bind(&job.id)
        .bind(job.token)
        .execute(&self.pool)
        .await?;
        Ok(r.rows_affected() == 1)
    }

    /// Cancel a job of the clinic: a queued job at once, a running one when
    /// its worker next heartbeats. Returns the job afterwards.
    pub async fn request_cancel(&self, clinic_id: &str, id: &str) -> Result<Option<JobRow>, StoreError> {
        sqlx::query("UPDATE job SET state = 'cancelled', finished_ms = $1 WHERE clinic_id = $2 AND id = $3 AND state = 'queued'")
            .bind(now_ms())
            .bind(clinic_id)
            .bind(id)
            .execute(&self.pool)
            .await?;
        sqlx::query("UPDATE job SET cancel_requested = 1 WHERE clinic_id = $1 AND id = $2 AND state = 'running'")
            .bind(clinic_id)
            .bind(id)
            .execute(&self.pool)
            .await?;
        self.get_job(clinic_id, id).await
    }

    /// Count of jobs not yet finished (tests drain the queue until 0).
    pub async fn unfinished_jobs(&self) -> Result<i64, StoreError> {
        let (n,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM job WHERE state IN ('queued', 'running')")
            .fetch_one(&self.pool)
            .await?;
        Ok(n)
    }
}
