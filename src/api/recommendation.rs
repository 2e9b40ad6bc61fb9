//! Insole recommendation over HTTP (issue 7): `POST
//! /v1/patients/{id}/insole-recommendation` queues a `recommend` job
//! ([`crate::jobs`]; patient-scoped: no trial, `params.patient_id`) that
//! searches the stiffness plane over every trial of the patient with
//! simulatable kinematics ([`crate::recommend`]); `GET` on the same path
//! returns the outcome of the latest request: its recommendation, or a 409
//! saying it is pending, failed or was never requested.
//!
//! The target is [`crate::recommend::Target`]'s JSON (`{"constraints":
//! [...]}`, signs of docs/method.md section 7); the options are those of
//! [`crate::recommend::RecommendOptions`] except the thread count, which the
//! worker sets from its cores.

use crate::store::{JobKind, ResultKind};
use super::extract::{JsonIn, PathIn};
use super::jobs::{accept_job, JobOut};
use super::predictions::{InsoleIn, MAX_STIFFNESS_N_M_PER_RAD};
use super::{ApiError, Auth, St};
use crate::insoles::{ControllerMode, Insole};
use crate::recommend::{RecommendError, RecommendOptions, Target, MAX_GRID_POINTS, MAX_REFINEMENT_POINTS};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::Deserialize;
use serde_json::{json, Value};

/// This resource's routes.
pub fn router() -> axum::Router<super::AppState> {
    use axum::routing::post;
    axum::Router::new()
        .route("/v1/patients/{id}/insole-recommendation", post(create_recommendation).get(get_recommendation))
}

/// Request body.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RecommendationIn {
    /// `{"constraints": [{joint, plane, phases, kind, value_deg} | {joint, phases, direction, by_at_least_deg}]}`:
    /// constraints on the insole - barefoot difference averaged over the phases, degrees
    /// (joints tibia_calcaneus, calcaneus_midfoot, midfoot_forefoot; planes sagittal, coronal,
    /// transverse; phases P1..P4; kind at_least, at_most, within; `within` without a value is
    /// the joint's range).
    #[schema(value_type = Object)]
    pub target: Value,
    /// `passive` (default) or `adapting`.
    pub controller: Option<String>,
    /// Search options (all optional).
    pub options: Option<RecommendOptionsIn>,
}

/// Search options of a request.
#[derive(Debug, Default, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RecommendOptionsIn {
    /// Starting grid `[{bending, torsion}]`, N m/rad, 1 to 400 points (default: the thesis' 54
    /// combinations k_B 10..90 x k_T 1..6). Points outside the box are dropped.
    pub grid: Option<Vec<InsoleIn>>,
    /// k_B box `[lo, hi]`, N m/rad (default [10, 90]).
    pub bending_range: Option<[f64; 2]>,
    /// k_T box `[lo, hi]`, N m/rad (default [1, 6]).
    pub torsion_range: Option<[f64; 2]>,
    /// First compass steps `[s_B, s_T]`, N m/rad (default [5, 0.5]).
    pub initial_step: Option<[f64; 2]>,
    /// Smallest steps `[s_B, s_T]`, N m/rad (default [0.5, 0.05]).
    pub min_step: Option<[f64; 2]>,
    /// Most refinement points, 0 to 200 (default 24).
    pub max_refinement_points: Option<usize>,
    /// Score on the worst trial instead of the mean effect (default false).
    pub require_every_trial: Option<bool>,
}

const INVALID: &str = "recommendation.invalid";

/// The field a target error is about, from its message
/// ([`Target::from_value`] prefixes `constraint {i}: `).
fn target_field(msg: &str) -> String {
    let Some(rest) = msg.strip_prefix("constraint ") else {
        return if msg.contains("constraints") { "target.constraints".into() } else { "target".into() };
    };
    let Some((i, detail)) = rest.split_once(": ") else { return "target.constraints".into() };
    let base = format!("target.constraints[{i}]");
    let sub = [
        ("joint", "joint"),
        ("phase", "phases"),
        ("by_at_least_deg", "by_at_least_deg"),
        ("direction", "direction"),
        ("plane", "plane"),
        ("value_deg", "value_deg"),
        ("within", "value_deg"),
        ("kind", "kind"),
    ]
    .iter()
    .find(|(word, _)| detail.contains(word))
    .map(|(_, f)| *f);
    match sub {
        Some(f) => format!("{base}.{f}"),
        None => base,
    }
}

/// Validates a request into the job's target and options; errors name the field.
fn validate(body: RecommendationIn) -> Result<(Target, RecommendOptions), ApiError> {
    let target = Target::from_value(body.target, &crate::model::builtin()).map_err(|e| {
        let msg = match &e {
            RecommendError::Target(m) => m.clone(),
            other => other.to_string(),
        };
        ApiError::field(INVALID, &target_field(&msg), format!("Invalid target: {msg}."))
    })?;
    let mut o = RecommendOptions::default();
    o.controller = match body.controller.as_deref().unwrap_or("passive") {
        "passive" => ControllerMode::Passive,
        "adapting" => ControllerMode::Adapting,
        _ => return Err(ApiError::field(INVALID, "controller", "Expected `passive` or `adapting`.")),
    };
    let opts = body.options.unwrap_or_default();
    if let Some(grid) = &opts.grid {
        if grid.is_empty() || grid.len() > MAX_GRID_POINTS {
            return Err(ApiError::field(INVALID, "options.grid", format!("Expected 1 to {MAX_GRID_POINTS} grid points.")));
        }
        let mut points = Vec::with_capacity(grid.len());
        for (i, p) in grid.iter().enumerate() {
            for (name, v) in [("bending", p.bending), ("torsion", p.torsion)] {
                if !(v.is_finite() && (0.0..=MAX_STIFFNESS_N_M_PER_RAD).contains(&v)) {
                    return Err(ApiError::field(
                        INVALID,
                        &format!("options.grid[{i}].{name}"),
                        "Expected a stiffness in N m/rad from 0 to 1000.",
                    ));
                }
            }
            points.push(Insole { bending: p.bending, torsion: p.torsion });
        }
        o.grid = points;
    }
    for (name, value, slot) in [
        ("options.bending_range", opts.bending_range, &mut o.bending_range),
        ("options.torsion_range", opts.torsion_range, &mut o.torsion_range),
    ] {
        if let Some(r) = value {
            if !(r.iter().all(|v| v.is_finite() && (0.0..=MAX_STIFFNESS_N_M_PER_RAD).contains(v)) && r[0] <= r[1]) {
                return Err(ApiError::field(INVALID, name, "Expected [lo, hi] in N m/rad with 0 <= lo <= hi <= 1000."));
            }
            *slot = r;
        }
    }
    for (name, value, slot) in [
        ("options.initial_step", opts.initial_step, &mut o.initial_step),
        ("options.min_step", opts.min_step, &mut o.min_step),
    ] {
        if let Some(s) = value {
            if !s.iter().all(|v| v.is_finite() && *v > 0.0 && *v <= MAX_STIFFNESS_N_M_PER_RAD) {
                return Err(ApiError::field(INVALID, name, "Expected two steps in N m/rad, > 0 and <= 1000."));
            }
            *slot = s;
        }
    }
    if let Some(n) = opts.max_refinement_points {
        if n > MAX_REFINEMENT_POINTS {
            return Err(ApiError::field(
                INVALID,
                "options.max_refinement_points",
                format!("Expected 0 to {MAX_REFINEMENT_POINTS} refinement points."),
            ));
        }
        o.max_refinement_points = n;
    }
    if let Some(b) = opts.require_every_trial {
        o.require_every_trial = b;
    }
    let inside = |i: &Insole| {
        (o.bending_range[0]..=o.bending_range[1]).contains(&i.bending) && (o.torsion_range[0]..=o.torsion_range[1]).contains(&i.torsion)
    };
    if !o.grid.iter().any(inside) {
        return Err(ApiError::field(INVALID, "options.grid", "No grid point lies inside the stiffness box (bending_range x torsion_range)."));
    }
    Ok((target, o))
}

/// Queue an insole recommendation for the patient (202 with the job): the
/// (k_B, k_T) that meets the target with the largest margin over the
/// patient's trials, or, if none does, the closest one.
#[utoipa::path(post, path = "/v1/patients/{id}/insole-recommendation", params(("id" = String, Path)), request_body = RecommendationIn, tag = "insoles",
    responses((status = 202, description = "The queued `recommend` job", body = JobOut, headers(("Location" = String, description = "The job: `/v1/jobs/{id}`")))),
    security(("bearer" = [])))]
pub async fn create_recommendation(
    state: St,
    Auth(caller): Auth,
    PathIn(id): PathIn<String>,
    JsonIn(body): JsonIn<RecommendationIn>,
) -> Result<Response, ApiError> {
    state.db.get_patient(&caller.clinic_id, &id).await?.ok_or_else(|| ApiError::not_found("patient"))?;
    let (target, options) = validate(body)?;
    let trials = state.db.list_trials(&caller.clinic_id, &id).await?;
    let mut usable = 0;
    let mut outdated = 0;
    for t in &trials {
        if let Some(text) = state.db.trial_result(&caller.clinic_id, &t.id, ResultKind::Kinematics).await? {
            if crate::jobs::has_full_contact(&text) {
                usable += 1;
            } else {
                outdated += 1;
            }
        }
    }
    if usable == 0 {
        let detail = if trials.is_empty() {
            "The patient has no trials; upload trials with markers first.".to_string()
        } else if outdated > 0 {
            "The patient's kinematics were estimated by an older version without the full contact model; upload the trials again.".to_string()
        } else {
            "None of the patient's trials has estimated kinematics yet (upload trials with markers and wait for their estimate jobs).".to_string()
        };
        return Err(ApiError::new(StatusCode::CONFLICT, "recommendation.no_usable_trials", detail));
    }
    let params = json!({"patient_id": id, "target": target, "options": options});
    accept_job(&state, &caller, None, JobKind::Recommend, &params, "recommendation.create", Some(&id), None).await
}

/// The outcome of the patient's latest recommendation request: `verdict`
/// (`achieved` or `no_stiffness_achieves`), `message`, `stiffness`
/// {bending, torsion} N m/rad, per constraint its effect (mean, SD, range
/// over trials), margin and shortfall, the predicted effect per joint, plane
/// and phase, every simulated point, the target and the trials used.
#[utoipa::path(get, path = "/v1/patients/{id}/insole-recommendation", params(("id" = String, Path)), tag = "insoles",
    responses((status = 200, description = "The latest recommendation", body = Object)),
    security(("bearer" = [])))]
pub async fn get_recommendation(state: St, Auth(caller): Auth, PathIn(id): PathIn<String>) -> Result<Response, ApiError> {
    state.db.get_patient(&caller.clinic_id, &id).await?.ok_or_else(|| ApiError::not_found("patient"))?;
    let jobs = state.db.patient_jobs(&caller.clinic_id, &id, JobKind::Recommend).await?;
    let Some(job) = jobs.last() else {
        return Err(ApiError::new(StatusCode::CONFLICT, "result.not_requested", "No insole recommendation was requested for this patient."));
    };
    match job.state.as_str() {
        "succeeded" => {}
        "failed" | "cancelled" => {
            return Err(ApiError::new(StatusCode::CONFLICT, "result.failed", "The latest recommend job for this patient did not succeed; see its error."))
        }
        _ => return Err(ApiError::new(StatusCode::CONFLICT, "result.pending", "Not computed yet: poll the patient's recommend job.")),
    }
    let text = state.db.job_result(&caller.clinic_id, &job.id, ResultKind::InsoleRecommendation).await?.ok_or_else(|| ApiError::internal(&"succeeded recommend job without a result"))?;
    state.db.audit(&caller, "recommendation.read", Some(&id), Some(&job.id)).await?;
    let mut v: Value = serde_json::from_str(&text).map_err(|e| ApiError::internal(&e))?;
    if let Value::Object(m) = &mut v {
        m.insert("job_id".into(), json!(job.id));
    }
    Ok(Json(v).into_response())
}
