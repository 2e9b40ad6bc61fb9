//! Rows and the statements that read and write them. Every statement that
//! reads patient data is scoped by `clinic_id`: a clinic sees only its rows.

use super::{new_id, now_ms, Db, JobKind, ResultKind, StoreError};
use serde::Serialize;
use sha2::{Digest, Sha256};
use sqlx::Row;

/// A key's role (docs/conventions.md "Keys and privacy").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// Creates and revokes uploader keys, reads the audit log, erases patients.
    Admin,
    /// Uploads and reads.
    Uploader,
}

impl Role {
    /// The stored text.
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Admin => "admin",
            Role::Uploader => "uploader",
        }
    }
}

/// Who is calling: resolved from a bearer key.
#[derive(Debug, Clone)]
pub struct Caller {
    /// The caller's clinic.
    pub clinic_id: String,
    /// The key's id (for the audit log; never the key itself).
    pub key_id: String,
    /// The key's role.
    pub role: Role,
}

/// SHA-256 of an API key, hex. Keys are 244 random bits, so a fast hash is
/// enough: a slow password hash (argon2) protects guessable secrets, and no
/// one can guess these; it would only slow every request down.
pub fn hash_key(key: &str) -> String {
    hex(&Sha256::digest(key.as_bytes()))
}

/// Lower-case hex of bytes.
pub fn hex(bytes: &[u8]) -> String {
    const DIGITS: &[u8; 16] = b"0123456789abcdef";
    let mut s = String::with_capacity(bytes.len() * 2);
    for b in bytes {
        s.push(DIGITS[(b >> 4) as usize] as char);
        s.push(DIGITS[(b & 15) as usize] as char);
    }
    s
}

/// A fresh API key: `pdk_` + 61 hex digits of randomness (two UUID v4).
pub fn generate_key() -> String {
    format!("pdk_{}{}", uuid::Uuid::new_v4().simple(), uuid::Uuid::new_v4().simple())
}

/// A patient row (pseudonymous: no names, no dates of birth).
#[derive(Debug, Clone, Serialize, sqlx::FromRow)]
pub struct PatientRow {
    /// Patient id.
    pub id: String,
    /// The clinic's pseudonym.
    pub external_ref: String,
    /// Body mass, kg.
    pub body_mass_kg: f64,
    /// Height, m.
    pub height_m: Option<f64>,
    /// "female" | "male" | "other".
    pub sex: Option<String>,
    /// Birth year.
    pub birth_year: Option<i64>,
    /// Creation time, Unix ms.
    pub created_ms: i64,
}

/// A new patient's fields.
#[derive(Debug, Clone)]
pub struct NewPatient {
    /// The clinic's pseudonym.
    pub external_ref: String,
    /// Body mass, kg (> 0).
    pub body_mass_kg: f64,
    /// Height, m.
    pub height_m: Option<f64>,
    /// "female" | "male" | "other".
    pub sex: Option<String>,
    /// Birth year.
    pub birth_year: Option<i64>,
}

/// A trial row.
#[derive(Debug, Clone, Serialize, sqlx::FromRow)]
pub struct TrialRow {
    /// Trial id.
    pub id: String,
    /// Its patient.
    pub patient_id: String,
    /// "L" | "R".
    pub side: String,
    /// Condition label (barefoot, shoe, an insole name).
    pub condition: String,
    /// The upload metadata as validated, JSON text.
    pub metadata: String,
    /// Parse summary, JSON text.
    pub parse_summary: String,
    /// Creation time, Unix ms.
    pub created_ms: i64,
}

/// One stored upload part.
#[derive(Debug, Clone)]
pub struct NewFile {
    /// `pressure`, `markers` or `grf`.
    pub part: String,
    /// Detected format.
    pub format: String,
    /// SHA-256 of the bytes as received, hex.
    pub sha256_original: String,
    /// Size as received, bytes.
    pub size_original: i64,
    /// Names of identifying fields removed before storage.
    pub removed_fields: Vec<String>,
    /// The stored bytes (identifying fields removed).
    pub content: Vec<u8>,
}

/// A stored file, as read back.
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct FileRow {
    /// `pressure`, `markers` or `grf`.
    pub part: String,
    /// Detected format.
    pub format: String,
    /// SHA-256 of the original, hex.
    pub sha256_original: String,
    /// Original size, bytes.
    pub size_original: i64,
    /// JSON list of removed field names.
    pub removed_fields: String,
    /// Stored bytes.
    pub content: Vec<u8>,
}

/// A new trial with its files and first job, written in one transaction.
#[derive(Debug, Clone)]
pub struct NewTrial {
    /// Its patient (must belong to the caller's clinic).
    pub patient_id: String,
    /// "L" | "R".
    pub side: String,
    /// Condition label.
    pub condition: String,
    /// Validated metadata JSON.
    pub metadata: serde_json::Value,
    /// Parse summary JSON.
    pub parse_summary: serde_json::Value,
    /// The client's `Idempotency-Key`, if any.
    pub idempotency_key: Option<String>,
    /// The files.
    pub files: Vec<NewFile>,
}

/// An audit log entry.
#[derive(Debug, Clone, Serialize, sqlx::FromRow, utoipa::ToSchema)]
pub struct AuditRow {
    /// Sequence number.
    pub id: i64,
    /// Key that acted.
    pub key_id: Option<String>,
    /// What was done (`patient.read`, `trial.create`, ...).
    pub action: String,
    /// The patient concerned.
    pub patient_id: Option<String>,
    /// The object (trial, job, key) concerned.
    pub object_id: Option<String>,
    /// When, Unix ms.
    pub at_ms: i64,
}

/// A key as listed to admins (never the key or its hash).
#[derive(Debug, Clone, Serialize, sqlx::FromRow, utoipa::ToSchema)]
pub struct KeyRow {
    /// Key id.
    pub id: String,
    /// Role.
    pub role: String,
    /// Label given at creation.
    pub label: String,
    /// Created, Unix ms.
    pub created_ms: i64,
    /// Revoked, Unix ms.
    pub revoked_ms: Option<i64>,
}

impl Db {
    /// Create a clinic and its first admin key; returns (clinic id, key).
    pub async fn create_clinic(&self, name: &str) -> Result<(String, String), StoreError> {
        let clinic_id = new_id();
        let key = generate_key();
        let mut tx = self.pool.begin().await?;
        sqlx::query("INSERT INTO clinic (id, name, created_ms) VALUES ($1, $2, $3)")
            .bind(&clinic_id)
            .bind(name)
            .bind(now_ms())
            .execute(&mut *tx)
            .await?;
        insert_key(&mut tx, &clinic_id, Role::Admin, "first admin key", &key).await?;
        tx.commit().await?;
        Ok((clinic_id, key))
    }

    /// Resolve a bearer key to its caller; None if unknown or revoked.
    pub async fn caller_for_key(&self, key: &str) -> Result<Option<Caller>, StoreError> {
        let row = sqlx::query(
            "SELECT id, clinic_id, role FROM api_key WHERE key_hash = $1 AND revoked_ms IS NULL",
        )
        .bind(hash_key(key))
        .fetch_optional(&self.pool)
        .await?;
        Ok(row.map(|r| Caller {
            key_id: r.get::<String, _>(0),
            clinic_id: r.get::<String, _>(1),
            role: if r.get::<String, _>(2) == "admin" { Role::Admin } else { Role::Uploader },
        }))
    }

    /// Create a key for a clinic; returns (key id, key).
    pub async fn create_key(&self, clinic_id: &str, role: Role, label: &str) -> Result<(String, String), StoreError> {
        let key = generate_key();
        let mut tx = self.pool.begin().await?;
        let id = insert_key(&mut tx, clinic_id, role, label, &key).await?;
        tx.commit().await?;
        Ok((id, key))
    }

    /// Revoke a key of this clinic; false if no such key.
    pub async fn revoke_key(&self, clinic_id: &str, key_id: &str) -> Result<bool, StoreError> {
        let r = sqlx::query("UPDATE api_key SET revoked_ms = $1 WHERE id = $2 AND clinic_id = $3 AND revoked_ms IS NULL")
            .bind(now_ms())
            .bind(key_id)
            .bind(clinic_id)
            .execute(&self.pool)
            .await?;
        Ok(r.rows_affected() == 1)
    }

    /// The clinic's keys.
    pub async fn list_keys(&self, clinic_id: &str) -> Result<Vec<KeyRow>, StoreError> {
        Ok(sqlx::query_as("SELECT id, role, label, created_ms, revoked_ms FROM api_key WHERE clinic_id = $1 ORDER BY created_ms")
            .bind(clinic_id)
            .fetch_all(&self.pool)
            .await?)
    }

    /// Replace a clinic's admin keys by a new one (CLI `clinic rotate-key`).
    /// `clinic` is its id or name; returns the new key.
    pub async fn rotate_admin_key(&self, clinic: &str) -> Result<Option<String>, StoreError> {
        let row: Option<(String,)> = sqlx::query_as("SELECT id FROM clinic WHERE id = $1 OR name = $1 ORDER BY created_ms LIMIT 1")
            .bind(clinic)
            .fetch_optional(&self.pool)
            .await?;
        let Some((clinic_id,)) = row else { return Ok(None) };
        let key = generate_key();
        let mut tx = self.pool.begin().await?;
        sqlx::query("UPDATE api_key SET revoked_ms = $1 WHERE clinic_id = $2 AND role = 'admin' AND revoked_ms IS NULL")
            .bind(now_ms())
            .bind(&clinic_id)
            .execute(&mut *tx)
            .await?;
        insert_key(&mut tx, &clinic_id, Role::Admin, "rotated admin key", &key).await?;
        tx.commit().await?;
        Ok(Some(key))
    }

    /// Create a patient.
    pub async fn create_patient(&self, clinic_id: &str, p: &NewPatient) -> Result<PatientRow, StoreError> {
        let row = PatientRow {
            id: new_id(),
            external_ref: p.external_ref.clone(),
            body_mass_kg: p.body_mass_kg,
            height_m: p.height_m,
            sex: p.sex.clone(),
            birth_year: p.birth_year,
            created_ms: now_ms(),
        };
        sqlx::query(
            "INSERT INTO patient (id, clinic_id, external_ref, body_mass_kg, height_m, sex, birth_year, created_ms) \
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8)",
        )
        .bind(&row.id)
        .bind(clinic_id)
        .bind(&row.external_ref)
        .bind(row.body_mass_kg)
        .bind(row.height_m)
        .bind(&row.sex)
        .bind(row.birth_year)
        .bind(row.created_ms)
        .execute(&self.pool)
        .await?;
        Ok(row)
    }

    /// The clinic's patients, oldest first, `limit` after `offset`.
    pub async fn list_patients(&self, clinic_id: &str, limit: i64, offset: i64) -> Result<Vec<PatientRow>, StoreError> {
        Ok(sqlx::query_as(
            "SELECT id, external_ref, body_mass_kg, height_m, sex, birth_year, created_ms FROM patient \
             WHERE clinic_id = $1 ORDER BY created_ms, id LIMIT $2 OFFSET $3",
        )
        .bind(clinic_id)
        .bind(limit)
        .bind(offset)
        .fetch_all(&self.pool)
        .await?)
    }

    /// One patient of the clinic.
    pub async fn get_patient(&self, clinic_id: &str, id: &str) -> Result<Option<PatientRow>, StoreError> {
        Ok(sqlx::query_as(
            "SELECT id, external_ref, body_mass_kg, height_m, sex, birth_year, created_ms FROM patient WHERE clinic_id = $1 AND id = $2",
        )
        .bind(clinic_id)
        .bind(id)
        .fetch_optional(&self.pool)
        .await?)
    }

    /// Erase a patient with every trial, file, job and result (right to
    /// erasure). The audit log keeps the action, not the data.
    pub async fn delete_patient(&self, clinic_id: &str, id: &str) -> Result<bool, StoreError> {
        let mut tx = self.pool.begin().await?;
        // Explicit deletes, children first: the same on both backends whether
        // or not foreign-key cascades are enforced.
        for sql in [
            "DELETE FROM study_sweep WHERE clinic_id = $1 AND trial_id IN (SELECT id FROM trial WHERE patient_id = $2)",
            "DELETE FROM result WHERE clinic_id = $1 AND trial_id IN (SELECT id FROM trial WHERE patient_id = $2)",
            "DELETE FROM job WHERE clinic_id = $1 AND trial_id IN (SELECT id FROM trial WHERE patient_id = $2)",
            "DELETE FROM trial_file WHERE clinic_id = $1 AND trial_id IN (SELECT id FROM trial WHERE patient_id = $2)",
            "DELETE FROM trial WHERE clinic_id = $1 AND patient_id = $2",
            "DELETE FROM patient_model WHERE clinic_id = $1 AND patient_id = $2",
        ] {
            sqlx::query(sql).bind(clinic_id).bind(id).execute(&mut *tx).await?;
        }
        // Patient-scoped jobs (no trial: `recommend`) and their results;
        // insole studies whose result used the patient's trials (the result
        // lists `"patient_id":"<id>"` per trial), with their kept sweeps.
        let pattern = super::queue::patient_params_pattern(id);
        for sql in [
            "DELETE FROM study_sweep WHERE clinic_id = $1 AND job_id IN \
             (SELECT job_id FROM result WHERE clinic_id = $1 AND kind = 'insole_study' AND content LIKE $2 ESCAPE '\\')",
            "DELETE FROM job WHERE clinic_id = $1 AND kind = 'insole_study' AND id IN \
             (SELECT job_id FROM result WHERE clinic_id = $1 AND kind = 'insole_study' AND content LIKE $2 ESCAPE '\\')",
            "DELETE FROM result WHERE clinic_id = $1 AND kind = 'insole_study' AND content LIKE $2 ESCAPE '\\'",
            "DELETE FROM result WHERE clinic_id = $1 AND job_id IN \
             (SELECT id FROM job WHERE clinic_id = $1 AND trial_id IS NULL AND params LIKE $2 ESCAPE '\\')",
            "DELETE FROM job WHERE clinic_id = $1 AND trial_id IS NULL AND params LIKE $2 ESCAPE '\\'",
        ] {
            sqlx::query(sql).bind(clinic_id).bind(&pattern).execute(&mut *tx).await?;
        }
        let r = sqlx::query("DELETE FROM patient WHERE clinic_id = $1 AND id = $2")
            .bind(clinic_id)
            .bind(id)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok(r.rows_affected() == 1)
    }

    /// A trial by its idempotency key.
    pub async fn trial_by_idempotency_key(&self, clinic_id: &str, key: &str) -> Result<Option<TrialRow>, StoreError> {
        Ok(sqlx::query_as(
            "SELECT id, patient_id, side, condition, metadata, parse_summary, created_ms FROM trial WHERE clinic_id = $1 AND idempotency_key = $2",
        )
        .bind(clinic_id)
        .bind(key)
        .fetch_optional(&self.pool)
        .await?)
    }

    /// Insert a trial, its files and its `ingest` job atomically; returns
    /// (trial id, job id). Nothing is written if any statement fails.
    /// The audit entry (`trial.create` by `key_id`) is written in the same
    /// transaction, so a trial is never stored without it, nor reported as
    /// failed after it was stored. The clinic's quotas are checked first, in
    /// the same transaction (`StoreError::Quota`, nothing written; see
    /// [`super::quota`]).
    pub async fn create_trial(
        &self,
        clinic_id: &str,
        t: &NewTrial,
        ingest_max_attempts: i64,
        key_id: &str,
        quota: &super::quota::Quota,
    ) -> Result<(String, String), StoreError> {
        let trial_id = new_id();
        let mut tx = self.pool.begin().await?;
        let incoming: u64 = t.files.iter().map(|f| f.content.len() as u64).sum();
        super::quota::check(&mut tx, clinic_id, incoming, quota).await?;
        let now = now_ms();
        sqlx::query(
            "INSERT INTO trial (id, clinic_id, patient_id, side, condition, metadata, parse_summary, idempotency_key, created_ms, kind) \
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10)",
        )
        .bind(&trial_id)
        .bind(clinic_id)
        .bind(&t.patient_id)
        .bind(&t.side)
        .bind(&t.condition)
        .bind(t.metadata.to_string())
        .bind(t.parse_summary.to_string())
        .bind(&t.idempotency_key)
        .bind(now)
        .bind(t.metadata.get("kind").and_then(|k| k.as_str()).unwrap_or("walking"))
        .execute(&mut *tx)
        .await?;
        for f in &t.files {
            sqlx::query(
                "INSERT INTO trial_file (trial_id, clinic_id, part, format, sha256_original, size_original, removed_fields, content) \
                 VALUES ($1, $2, $3, $4, $5, $6, $7, $8)",
            )
            .bind(&trial_id)
            .bind(clinic_id)
            .bind(&f.part)
            .bind(&f.format)
            .bind(&f.sha256_original)
            .bind(f.size_original)
            .bind(serde_json::to_string(&f.removed_fields).unwrap_or_else(|_| "[]".into()))
            .bind(f.content.clone())
            .execute(&mut *tx)
            .await?;
        }
        let job_id = super::insert_job(&mut tx, clinic_id, Some(&trial_id), JobKind::Ingest, &serde_json::json!({}), ingest_max_attempts).await?;
        sqlx::query("INSERT INTO audit (clinic_id, key_id, action, patient_id, object_id, at_ms) VALUES ($1, $2, $3, $4, $5, $6)")
            .bind(clinic_id)
            .bind(key_id)
            .bind("trial.create")
            .bind(&t.patient_id)
            .bind(&trial_id)
            .bind(now)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok((trial_id, job_id))
    }

    /// The patient's latest calibration (result `calibration` of a static
    /// trial): (static trial id, content JSON text), or None.
    pub async fn latest_calibration(&self, clinic_id: &str, patient_id: &str) -> Result<Option<(String, String)>, StoreError> {
        Ok(sqlx::query_as(
            "SELECT r.trial_id, r.content FROM result r JOIN trial t ON t.id = r.trial_id \
             WHERE r.clinic_id = $1 AND t.clinic_id = $1 AND t.patient_id = $2 AND r.kind = 'calibration' \
             ORDER BY r.created_ms DESC, r.id DESC LIMIT 1",
        )
        .bind(clinic_id)
        .bind(patient_id)
        .fetch_optional(&self.pool)
        .await?)
    }

    /// One trial of the clinic.
    pub async fn get_trial(&self, clinic_id: &str, id: &str) -> Result<Option<TrialRow>, StoreError> {
        Ok(sqlx::query_as(
            "SELECT id, patient_id, side, condition, metadata, parse_summary, created_ms FROM trial WHERE clinic_id = $1 AND id = $2",
        )
        .bind(clinic_id)
        .bind(id)
        .fetch_optional(&self.pool)
        .await?)
    }

    /// A patient's trials.
    pub async fn list_trials(&self, clinic_id: &str, patient_id: &str) -> Result<Vec<TrialRow>, StoreError> {
        Ok(sqlx::query_as(
            "SELECT id, patient_id, side, condition, metadata, parse_summary, created_ms FROM trial \
             WHERE clinic_id = $1 AND patient_id = $2 ORDER BY created_ms, id",
        )
        .bind(clinic_id)
        .bind(patient_id)
        .fetch_all(&self.pool)
        .await?)
    }

    /// The stored files of a trial.
    pub async fn trial_files(&self, clinic_id: &str, trial_id: &str) -> Result<Vec<FileRow>, StoreError> {
        Ok(sqlx::query_as(
            "SELECT part, format, sha256_original, size_original, removed_fields, content FROM trial_file \
             WHERE clinic_id = $1 AND trial_id = $2 ORDER BY part",
        )
        .bind(clinic_id)
        .bind(trial_id)
        .fetch_all(&self.pool)
        .await?)
    }

    /// The latest result of a kind for a trial, JSON text.
    pub async fn trial_result(&self, clinic_id: &str, trial_id: &str, kind: ResultKind) -> Result<Option<String>, StoreError> {
        let row: Option<(String,)> = sqlx::query_as(
            "SELECT content FROM result WHERE clinic_id = $1 AND trial_id = $2 AND kind = $3 ORDER BY created_ms DESC LIMIT 1",
        )
        .bind(clinic_id)
        .bind(trial_id)
        .bind(kind.as_str())
        .fetch_optional(&self.pool)
        .await?;
        Ok(row.map(|r| r.0))
    }

    /// A job's result of `kind` (the one it completed with).
    pub async fn job_result(&self, clinic_id: &str, job_id: &str, kind: ResultKind) -> Result<Option<String>, StoreError> {
        let row: Option<(String,)> = sqlx::query_as("SELECT content FROM result WHERE clinic_id = $1 AND job_id = $2 AND kind = $3")
            .bind(clinic_id)
            .bind(job_id)
            .bind(kind.as_str())
            .fetch_optional(&self.pool)
            .await?;
        Ok(row.map(|r| r.0))
    }

    /// Append to the audit log.
    pub async fn audit(
        &self,
        caller: &Caller,
        action: &str,
        patient_id: Option<&str>,
        object_id: Option<&str>,
    ) -> Result<(), StoreError> {
        sqlx::query("INSERT INTO audit (clinic_id, key_id, action, patient_id, object_id, at_ms) VALUES ($1, $2, $3, $4, $5, $6)")
            .bind(&caller.clinic_id)
            .bind(&caller.key_id)
            .bind(action)
            .bind(patient_id)
            .bind(object_id)
            .bind(now_ms())
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// The clinic's audit log after entry `after`, oldest first.
    pub async fn list_audit(&self, clinic_id: &str, after: i64, limit: i64) -> Result<Vec<AuditRow>, StoreError> {
        Ok(sqlx::query_as(
            "SELECT id, key_id, action, patient_id, object_id, at_ms FROM audit WHERE clinic_id = $1 AND id > $2 ORDER BY id LIMIT $3",
        )
        .bind(clinic_id)
        .bind(after)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?)
    }
}

async fn insert_key(
    tx: &mut sqlx::Transaction<'_, sqlx::Any>,
    clinic_id: &str,
    role: Role,
    label: &str,
    key: &str,
) -> Result<String, StoreError> {
    let id = new_id();
    sqlx::query("INSERT INTO api_key (id, clinic_id, role, key_hash, label, created_ms) VALUES ($1, $2, $3, $4, $5, $6)")
        .bind(&id)
        .bind(clinic_id)
        .bind(role.as_str())
        .bind(hash_key(key))
        .bind(label)
        .bind(now_ms())
        .execute(&mut **tx)
        .await?;
    Ok(id)
}

/// One result with its trial's grouping fields, for cohort statistics.
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct CohortResultRow {
    /// Patient id.
    pub patient_id: String,
    /// Trial id.
    pub trial_id: String,
    /// Condition label.
    pub condition: String,
    /// "L" | "R".
    pub side: String,
    /// Result JSON text.
    pub content: String,
}

impl Db {
    /// The latest result of `kind` of every trial of the clinic.
    pub async fn cohort_results(&self, clinic_id: &str, kind: ResultKind) -> Result<Vec<CohortResultRow>, StoreError> {
        Ok(sqlx::query_as(
            "SELECT t.patient_id, t.id AS trial_id, t.condition, t.side, r.content FROM result r \
             JOIN trial t ON t.id = r.trial_id \
             WHERE r.clinic_id = $1 AND r.kind = $2 AND r.created_ms = \
               (SELECT MAX(r2.created_ms) FROM result r2 WHERE r2.trial_id = r.trial_id AND r2.kind = $2) \
             ORDER BY t.patient_id, t.created_ms",
        )
        .bind(clinic_id)
        .bind(kind.as_str())
        .fetch_all(&self.pool)
        .await?)
    }
}
