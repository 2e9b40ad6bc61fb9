//! Per-clinic upload quotas, checked inside the trial's insert transaction.
//!
//! Two limits, each the same for every clinic of a server and each off (0)
//! by default:
//! - **storage**: bytes of stored trial files (the files as stored, i.e.
//!   after identifying fields are removed; about the size of the uploaded
//!   files). Erasing a patient frees its files' bytes.
//! - **uploads per day**: trials accepted in any 24 h (a rolling window, so
//!   there is no burst at midnight). Idempotent replays are not uploads.
//!
//! Atomicity: the check's first statement is a write to the clinic's row
//! (`UPDATE clinic SET name = name`). On Postgres that takes the row's lock
//! until the transaction ends, so a second upload of the same clinic waits
//! and then (READ COMMITTED: every statement sees what was committed before
//! it) counts the first one's files; on SQLite it takes the database's write
//! lock before anything is read. Two concurrent uploads can therefore never
//! both slip past a quota, and uploads of other clinics are not serialised
//! on Postgres.

use super::{now_ms, StoreError};

/// The quotas (0 = unlimited).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Quota {
    /// Bytes of stored trial files per clinic.
    pub stored_bytes: u64,
    /// Trials accepted per clinic in any 24 h.
    pub uploads_per_day: u32,
}

/// The rolling window of `uploads_per_day`.
pub const DAY_MS: i64 = 24 * 3600 * 1000;

/// Which quota an upload would exceed, with the figures for the problem body.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum QuotaExceeded {
    /// The files would take the clinic's stored bytes above the quota.
    #[error("storage quota: {used} bytes stored + {incoming} bytes > {limit} bytes")]
    Storage {
        /// Bytes the clinic stores now.
        used: u64,
        /// Bytes this upload would add.
        incoming: u64,
        /// The quota.
        limit: u64,
    },
    /// The clinic has had `limit` uploads accepted in the last 24 h.
    #[error("upload quota: {count} uploads in 24 h >= {limit}")]
    UploadsPerDay {
        /// Uploads accepted in the last 24 h.
        count: u64,
        /// The quota.
        limit: u32,
        /// Seconds until one of them leaves the 24 h window.
        retry_after_s: u64,
    },
}

impl Quota {
    /// True when neither quota is set.
    pub fn is_unlimited(&self) -> bool {
        self.stored_bytes == 0 && self.uploads_per_day == 0
    }
}

/// Check that `clinic_id` may store `incoming` more bytes as one more trial;
/// must be the first statement of the trial's insert transaction (it takes
/// the clinic's lock, see the module doc). `Err(StoreError::Quota(..))` when
/// a quota would be exceeded; the caller then rolls back (stores nothing).
pub async fn check(
    tx: &mut sqlx::Transaction<'_, sqlx::Any>,
    clinic_id: &str,
    incoming: u64,
    quota: &Quota,
) -> Result<(), StoreError> {
    if quota.is_unlimited() {
        return Ok(());
    }
    sqlx::query("UPDATE clinic SET name = name WHERE id = $1").bind(clinic_id).execute(&mut **tx).await?;
    if quota.uploads_per_day > 0 {
        let now = now_ms();
        let since = now - DAY_MS;
        let (count,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM trial WHERE clinic_id = $1 AND created_ms > $2")
            .bind(clinic_id)
            .bind(since)
            .fetch_one(&mut **tx)
            .await?;
        let limit = i64::from(quota.uploads_per_day);
        if count >= limit {
            // The next slot frees when the (count - limit + 1)-th oldest upload
            // of the window is 24 h old.
            let (freed_at,): (i64,) = sqlx::query_as(
                "SELECT created_ms FROM trial WHERE clinic_id = $1 AND created_ms > $2 ORDER BY created_ms LIMIT 1 OFFSET $3",
            )
            .bind(clinic_id)
            .bind(since)
            .bind(count - limit)
            .fetch_one(&mut **tx)
            .await?;
            let wait_ms = (freed_at + DAY_MS - now).max(1);
            return Err(StoreError::Quota(QuotaExceeded::UploadsPerDay {
                count: count as u64,
                limit: quota.uploads_per_day,
                retry_after_s: (wait_ms as u64).div_ceil(1000),
            }));
        }
    }
    if quota.stored_bytes > 0 {
        let (used,): (i64,) =
            sqlx::query_as("SELECT CAST(COALESCE(SUM(length(content)), 0) AS BIGINT) FROM trial_file WHERE clinic_id = $1")
                .bind(clinic_id)
                .fetch_one(&mut **tx)
                .await?;
        let used = used.max(0) as u64;
        if used.saturating_add(incoming) > quota.stored_bytes {
            return Err(StoreError::Quota(QuotaExceeded::Storage { used, incoming, limit: quota.stored_bytes }));
        }
    }
    Ok(())
}
