//! The database: SQLite (embedded default) or Postgres (many workers on many
//! machines), through sqlx's `Any` driver so one code path serves both.
//!
//! Conventions (sqlx's `query!` macros check one database at build time,
//! so plain `sqlx::query` over `Any`): `$1` placeholders, ids as UUID text, JSON
//! as text, times as Unix milliseconds, integers as BIGINT, blobs as
//! BLOB/BYTEA. Each backend has its own migrations folder
//! (`migrations/sqlite`, `migrations/postgres`), embedded in the binary and
//! applied in order by [`Db::migrate`].

mod kinds;
mod models;
mod queries;
mod queue;
pub mod quota;

pub use kinds::{JobKind, ResultKind};
pub use models::*;
pub use queries::*;
pub use queue::*;

use sqlx::any::{AnyConnectOptions, AnyPoolOptions};
use sqlx::{AnyPool, Executor};
use std::str::FromStr;
use std::time::Duration;

/// Which database server is behind the pool: a few statements differ.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    /// SQLite file (single machine).
    Sqlite,
    /// PostgreSQL server (shared by many workers).
    Postgres,
}

/// A connection pool and its backend.
#[derive(Clone, Debug)]
pub struct Db {
    /// The pool.
    pub pool: AnyPool,
    /// Which server it talks to.
    pub backend: Backend,
}

/// Store failures: the database is away (retryable, 503) or said no.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// Connection refused, pool timed out, I/O: worth retrying.
    #[error("database unavailable: {0}")]
    Unavailable(String),
    /// The database's disk is full: nothing more can be stored.
    #[error("storage full: {0}")]
    Full(String),
    /// Unique constraint violated (duplicate external_ref, idempotency key).
    #[error("conflict: {0}")]
    Conflict(String),
    /// A per-clinic quota would be exceeded; nothing was written.
    #[error("{0}")]
    Quota(quota::QuotaExceeded),
    /// Any other database error (a bug or a schema mismatch).
    #[error("database error: {0}")]
    Other(String),
    /// A URL that is neither sqlite: nor postgres:.
    #[error("unsupported database URL scheme (expected sqlite:// or postgres://)")]
    UnsupportedUrl,
}

impl From<sqlx::Error> for StoreError {
    fn from(e: sqlx::Error) -> Self {
        match &e {
            sqlx::Error::PoolTimedOut
            | sqlx::Error::PoolClosed
            | sqlx::Error::Io(_)
            | sqlx::Error::Tls(_)
            | sqlx::Error::WorkerCrashed => StoreError::Unavailable(e.to_string()),
            sqlx::Error::Database(db) => {
                let code = db.code();
                if db.is_unique_violation() {
                    StoreError::Conflict(db.message().to_string())
                } else if code.as_deref() == Some("13") || code.as_deref() == Some("53100") || db.message().contains("disk is full") {
                    // SQLITE_FULL, Postgres disk_full.
                    StoreError::Full(db.message().to_string())
                } else if db.message().contains("database is locked")
                    || code.as_deref().is_some_and(|c| c.starts_with("08") || c == "57P01" || c == "57P03")
                {
                    StoreError::Unavailable(db.message().to_string())
                } else {
                    StoreError::Other(db.message().to_string())
                }
            }
            _ => StoreError::Other(e.to_string()),
        }
    }
}

/// Embedded migrations: (version, sqlite SQL, postgres SQL).
const MIGRATIONS: &[(i64, &str, &str)] = &[
    (1, include_str!("../../migrations/sqlite/0001_init.sql"), include_str!("../../migrations/postgres/0001_init.sql")),
    (
        2,
        include_str!("../../migrations/sqlite/0002_trial_kind.sql"),
        include_str!("../../migrations/postgres/0002_trial_kind.sql"),
    ),
    (
        3,
        include_str!("../../migrations/sqlite/0003_study_sweep.sql"),
        include_str!("../../migrations/postgres/0003_study_sweep.sql"),
    ),
    (
        4,
        include_str!("../../migrations/sqlite/0004_patient_model.sql"),
        include_str!("../../migrations/postgres/0004_patient_model.sql"),
    ),
];

impl Db {
    /// Connect to `url` (`sqlite://file.db`, created if missing, or
    /// `postgres://...`). `max_connections` bounds the pool.
    pub async fn connect(url: &str, max_connections: u32) -> Result<Db, StoreError> {
        sqlx::any::install_default_drivers();
        let backend = if url.starts_with("sqlite:") {
            Backend::Sqlite
        } else if url.starts_with("postgres:") || url.starts_with("postgresql:") {
            Backend::Postgres
        } else {
            return Err(StoreError::UnsupportedUrl);
        };
        let url = if backend == Backend::Sqlite && !url.contains("mode=") {
            // Create the file on first use: `serve` with no set-up makes ./podokin.db.
            if url.contains('?') { format!("{url}&mode=rwc") } else { format!("{url}?mode=rwc") }
        } else {
            url.to_string()
        };
        let opts = AnyConnectOptions::from_str(&url)?;
        let pool = AnyPoolOptions::new()
            .max_connections(if backend == Backend::Sqlite { max_connections.min(8) } else { max_connections })
            .acquire_timeout(Duration::from_secs(5))
            .after_connect(move |conn, _| {
                Box::pin(async move {
                    if backend == Backend::Sqlite {
                        // WAL lets readers run beside the single writer; the busy
                        // timeout makes concurrent writers wait instead of failing.
                        conn.execute("PRAGMA journal_mode=WAL").await?;
                        conn.execute("PRAGMA busy_timeout=10000").await?;
                        conn.execute("PRAGMA foreign_keys=ON").await?;
                        conn.execute("PRAGMA synchronous=NORMAL").await?;
                    }
                    Ok(())
                })
            })
            .connect_with(opts)
            .await?;
        Ok(Db { pool, backend })
    }

    /// Apply the embedded migrations not yet applied. Safe to run from many
    /// processes at once on Postgres (an advisory lock serialises them).
    pub async fn migrate(&self) -> Result<(), StoreError> {
        let mut conn = self.pool.acquire().await?;
        if self.backend == Backend::Postgres {
            conn.execute("SELECT pg_advisory_lock(727274)").await?;
        }
        let result = async {
            conn.execute(
                "CREATE TABLE IF NOT EXISTS podokin_schema_version (version BIGINT PRIMARY KEY, applied_ms BIGINT NOT NULL)",
            )
            .await?;
            for (version, sqlite_sql, pg_sql) in MIGRATIONS {
                let applied: Option<(i64,)> =
                    sqlx::query_as("SELECT version FROM podokin_schema_version WHERE version = $1")
                        .bind(*version)
                        .fetch_optional(&mut *conn)
                        .await?;
                if applied.is_some() {
                    continue;
                }
                let sql = if self.backend == Backend::Sqlite { sqlite_sql } else { pg_sql };
                let mut tx = sqlx::Connection::begin(&mut *conn).await?;
                tx.execute(*sql).await?;
                sqlx::query("INSERT INTO podokin_schema_version (version, applied_ms) VALUES ($1, $2)")
                    .bind(*version)
                    .bind(now_ms())
                    .execute(&mut *tx)
                    .await?;
                tx.commit().await?;
            }
            Ok::<(), sqlx::Error>(())
        }
        .await;
        if self.backend == Backend::Postgres {
            let _ = conn.execute("SELECT pg_advisory_unlock(727274)").await;
        }
        result.map_err(StoreError::from)
    }

    /// `SELECT 1`: is the database answering?
    pub async fn ping(&self) -> Result<(), StoreError> {
        sqlx::query("SELECT 1").execute(&self.pool).await?;
        Ok(())
    }
}

/// Unix time in milliseconds.
pub fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as i64)
        .unwrap_or(0)
}

/// A new random id (UUID v4 text).
pub fn new_id() -> String {
    uuid::Uuid::new_v4().to_string()
}
