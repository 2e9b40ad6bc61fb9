//! Patients' own foot models (issue 20 item 5; table `patient_model`).

use super::{new_id, now_ms, Db, StoreError};
use serde::Serialize;

/// A model attached to a patient (or once attached: `detached_ms`).
#[derive(Debug, Clone, Serialize, sqlx::FromRow)]
pub struct PatientModelRow {
    /// Model id (kinematics results name it as `model_id`).
    pub id: String,
    /// The patient.
    pub patient_id: String,
    /// `R` or `L`: the foot the model was built for (mirrored for the other).
    pub side: String,
    /// The model's name.
    pub name: String,
    /// `landmarks` (built by podokin) or `osim` (uploaded).
    pub source: String,
    /// The model as OpenSim 4 `.osim` text (podokin's export).
    pub osim: String,
    /// The builder's report (JSON text; `{}` for uploaded files).
    pub report: String,
    /// When it was attached, Unix ms.
    pub created_ms: i64,
    /// When it was detached, Unix ms; None while attached.
    pub detached_ms: Option<i64>,
}

/// What [`Db::attach_patient_model`] stores.
#[derive(Debug, Clone)]
pub struct NewPatientModel<'a> {
    /// `R` or `L`.
    pub side: &'a str,
    /// The model's name.
    pub name: &'a str,
    /// `landmarks` or `osim`.
    pub source: &'a str,
    /// `.osim` text.
    pub osim: &'a str,
    /// Builder report, JSON text.
    pub report: &'a str,
}

impl Db {
    /// Attach a model to the patient, detaching the one attached before
    /// (one transaction). Returns the stored row.
    pub async fn attach_patient_model(&self, clinic_id: &str, patient_id: &str, m: NewPatientModel<'_>) -> Result<PatientModelRow, StoreError> {
        let (id, now) = (new_id(), now_ms());
        let mut tx = self.pool.begin().await?;
        sqlx::query("UPDATE patient_model SET detached_ms = $1 WHERE clinic_id = $2 AND patient_id = $3 AND detached_ms IS NULL")
            .bind(now)
            .bind(clinic_id)
            .bind(patient_id)
            .execute(&mut *tx)
            .await?;
        sqlx::query(
            "INSERT INTO patient_model (id, clinic_id, patient_id, side, name, source, osim, report, created_ms) \
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9)",
        )
        .bind(&id)
        .bind(clinic_id)
        .bind(patient_id)
        .bind(m.side)
        .bind(m.name)
        .bind(m.source)
        .bind(m.osim)
        .bind(m.report)
        .bind(now)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(PatientModelRow {
            id,
            patient_id: patient_id.into(),
            side: m.side.into(),
            name: m.name.into(),
            source: m.source.into(),
            osim: m.osim.into(),
            report: m.report.into(),
            created_ms: now,
            detached_ms: None,
        })
    }

    /// The model attached to the patient now, if any.
    pub async fn current_patient_model(&self, clinic_id: &str, patient_id: &str) -> Result<Option<PatientModelRow>, StoreError> {
        Ok(sqlx::query_as(
            "SELECT id, patient_id, side, name, source, osim, report, created_ms, detached_ms FROM patient_model \
             WHERE clinic_id = $1 AND patient_id = $2 AND detached_ms IS NULL ORDER BY created_ms DESC, id DESC LIMIT 1",
        )
        .bind(clinic_id)
        .bind(patient_id)
        .fetch_optional(&self.pool)
        .await?)
    }

    /// A model by id (attached or detached), scoped by the clinic.
    pub async fn patient_model(&self, clinic_id: &str, id: &str) -> Result<Option<PatientModelRow>, StoreError> {
        Ok(sqlx::query_as(
            "SELECT id, patient_id, side, name, source, osim, report, created_ms, detached_ms FROM patient_model WHERE clinic_id = $1 AND id = $2",
        )
            .bind(clinic_id)
            .bind(id)
            .fetch_optional(&self.pool)
            .await?)
    }

    /// Detach the patient's current model; false when none was attached.
    pub async fn detach_patient_model(&self, clinic_id: &str, patient_id: &str) -> Result<bool, StoreError> {
        let r = sqlx::query("UPDATE patient_model SET detached_ms = $1 WHERE clinic_id = $2 AND patient_id = $3 AND detached_ms IS NULL")
            .bind(now_ms())
            .bind(clinic_id)
            .bind(patient_id)
            .execute(&self.pool)
            .await?;
        Ok(r.rows_affected() > 0)
    }
}
