//! `POST /v1/cohort/comparisons`: conditions (barefoot / shoe / insole
//! labels) against a reference, per joint, plane and phase, with the linear
//! mixed model ([`crate::stats::cohort`]), plus each patient's arch type
//! from the pressure analysis.

use super::handlers::JsonIn;
use super::{ApiError, Auth, St};
use crate::stats::cohort::{compare_conditions, CohortComparison, CohortRow};
use axum::Json;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};

/// Request body.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CohortIn {
    /// Reference condition (default `barefoot`).
    pub reference: Option<String>,
    /// Only these patients (default: all of the clinic's).
    pub patient_ids: Option<Vec<String>>,
    /// Only these conditions besides the reference (default: all).
    pub conditions: Option<Vec<String>>,
    /// `reml` (default) or `ml`.
    pub method: Option<String>,
}

/// A patient's group label.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct PatientGroup {
    /// Patient id.
    pub patient_id: String,
    /// Arch types of its trials' pressure analyses (high / normal / flat).
    pub arch_types: Vec<String>,
}

/// Response.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct CohortOut {
    /// The comparison (cells per joint, plane and phase).
    #[schema(value_type = Object)]
    pub comparison: CohortComparison,
    /// Trials used.
    pub trials: usize,
    /// Arch-type group labels per patient.
    pub groups: Vec<PatientGroup>,
}

/// The phase means of a stored kinematics result: JOINT -> PLANE -> PHASE -> deg.
fn phase_means(content: &Value) -> Vec<(String, String, String, f64)> {
    let mut out = Vec::new();
    if let Some(joints) = content.pointer("/outcomes/phase_means_deg").and_then(Value::as_object) {
        for (joint, planes) in joints {
            for (plane, phases) in planes.as_object().into_iter().flatten() {
                for (phase, v) in phases.as_object().into_iter().flatten() {
                    if let Some(x) = v.as_f64() {
                        out.push((joint.clone(), plane.clone(), phase.clone(), x));
                    }
                }
            }
        }
    }
    out
}

/// Compare conditions across the clinic's patients.
#[utoipa::path(post, path = "/v1/cohort/comparisons", request_body = CohortIn, tag = "analysis",
    responses((status = 200, description = "The comparison per joint, plane and phase", body = CohortOut)),
    security(("bearer" = [])))]
pub async fn compare(state: St, Auth(caller): Auth, JsonIn(body): JsonIn<CohortIn>) -> Result<Json<CohortOut>, ApiError> {
    let reference = body.reference.unwrap_or_else(|| "barefoot".into());
    if reference.trim().is_empty() || reference.len() > 100 {
        return Err(ApiError::field("cohort.invalid", "reference", "Expected a condition label of 1 to 100 characters."));
    }
    let method = match body.method.as_deref().unwrap_or("reml") {
        "reml" => crate::stats::Method::Reml,
        "ml" => crate::stats::Method::Ml,
        _ => return Err(ApiError::field("cohort.invalid", "method", "Expected `reml` or `ml`.")),
    };
    let only_patients: Option<BTreeSet<String>> = body.patient_ids.map(|v| v.into_iter().collect());
    let only_conditions: Option<BTreeSet<String>> = body.conditions.map(|v| v.into_iter().collect());
    let results = state.db.cohort_results(&caller.clinic_id, "kinematics").await?;
    let mut rows = Vec::new();
    let mut trials = BTreeSet::new();
    let mut patients = BTreeSet::new();
    for r in &results {
        if only_patients.as_ref().is_some_and(|p| !p.contains(&r.patient_id)) {
            continue;
        }
        if r.condition != reference && only_conditions.as_ref().is_some_and(|c| !c.contains(&r.condition)) {
            continue;
        }
        let Ok(content) = serde_json::from_str::<Value>(&r.content) else { continue };
        for (joint, plane, phase, value_deg) in phase_means(&content) {
            rows.push(CohortRow { subject: r.patient_id.clone(), condition: r.condition.clone(), side: r.side.clone(), joint, plane, phase, value_deg });
        }
        trials.insert(r.trial_id.clone());
        patients.insert(r.patient_id.clone());
    }
    if rows.is_empty() {
        return Err(ApiError::new(
            axum::http::StatusCode::CONFLICT,
            "cohort.no_data",
            "No estimated kinematics among the selected trials yet: upload trials with markers and wait for their estimate jobs.",
        ));
    }
    let comparison = tokio::task::spawn_blocking(move || compare_conditions(&rows, &reference, method, 0.05))
        .await
        .map_err(|e| ApiError::internal(&e))?;
    let mut arch: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for r in state.db.cohort_results(&caller.clinic_id, "pressure_analysis").await? {
        if !patients.contains(&r.patient_id) {
            continue;
        }
        if let Ok(v) = serde_json::from_str::<Value>(&r.content) {
            if let Some(t) = v.pointer("/arch/foot_type").and_then(Value::as_str) {
                arch.entry(r.patient_id.clone()).or_default().insert(t.to_string());
            }
        }
    }
    state.db.audit(&caller, "cohort.compare", None, None).await?;
    let groups = arch.into_iter().map(|(patient_id, t)| PatientGroup { patient_id, arch_types: t.into_iter().collect() }).collect();
    Ok(Json(CohortOut { comparison, trials: trials.len(), groups }))
}
