//! The trial report (issue 19 item 3): `GET /v1/trials/{id}/report`
//! answers one printable HTML document (`text/html`), rendered by
//! [`crate::report`] from the stored results: the pressure analysis and the
//! peak image of the stored pressure file, the kinematics with the band over
//! the patient's estimated trials of the same side and condition (at most
//! [`MAX_BAND_TRIALS`], as the kinematics page), the trial's latest insole
//! prediction, the patient's latest recommendation and the calibration the
//! estimate used. A trial whose results are still being computed gets a
//! report saying so per section.

use crate::store::ResultKind;
use super::fhir::{latest_recommendation, stored};
use super::extract::PathIn;
use super::{ApiError, Auth, St};
use crate::fhir::KinematicsFacts;
use crate::outcomes::StanceOutcomes;
use crate::report::{KinematicsPart, ReportInput};
use crate::store::Caller;
use axum::http::{header, HeaderValue};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::Router;

/// Most trials (this one included) behind the kinematics band; the page
/// draws the same (static/js/kinematics.js: this trial and up to 20 others).
pub const MAX_BAND_TRIALS: usize = 21;

/// The routes of this resource.
pub fn router() -> Router<super::AppState> {
    Router::new().route("/v1/trials/{id}/report", get(get_report))
}

/// The trial's report: one printable HTML document (A4), for the clinician
/// to sign and the clinic's software to archive (docs/report.md).
#[utoipa::path(get, path = "/v1/trials/{id}/report", params(("id" = String, Path)), tag = "trials",
    responses((status = 200, description = "The report, one HTML document printable on A4", body = String, content_type = "text/html")),
    security(("bearer" = [])))]
pub async fn get_report(state: St, Auth(caller): Auth, PathIn(id): PathIn<String>) -> Result<Response, ApiError> {
    let (trial, patient) = super::fhir::trial_and_patient(&state, &caller, &id).await?;
    let analysis: Option<crate::pressure::PressureAnalysis> = stored(&state, &caller, &trial, ResultKind::PressureAnalysis).await?;
    let kinematics: Option<KinematicsFacts> = stored(&state, &caller, &trial, ResultKind::Kinematics).await?;
    let predictions: Option<crate::insoles::SweepResult> = stored(&state, &caller, &trial, ResultKind::InsolePredictions).await?;
    let recommendation = latest_recommendation(&state, &caller, &patient.id).await?;
    let peers = if kinematics.is_some() { band_trials(&state, &caller, &trial).await? } else { Vec::new() };
    let calibration_ms = match kinematics.as_ref().and_then(|k| k.calibration_trial_id.as_deref()) {
        Some(cid) => state.db.get_trial(&caller.clinic_id, cid).await?.map(|t| t.created_ms),
        None => None,
    };
    let peak = peak_image(&state, &caller, &trial).await;
    state.db.audit(&caller, "report.read", Some(&patient.id), Some(&trial.id)).await?;
    let input = ReportInput {
        patient_ref: &patient.external_ref,
        body_mass_kg: patient.body_mass_kg,
        trial_id: &trial.id,
        side: &trial.side,
        condition: &trial.condition,
        uploaded_ms: trial.created_ms,
        rendered_ms: crate::store::now_ms(),
        analysis: analysis.as_ref(),
        peak: peak.as_ref().map(|(g, p)| (g, p.as_slice())),
        kinematics: kinematics.as_ref().map(|k| KinematicsPart {
            outcomes: &k.outcomes,
            marker_set: k.marker_set.as_str().unwrap_or("unknown"),
            calibration: k.calibration_trial_id.as_deref().map(|id| (id, calibration_ms)),
            peers: std::iter::once(&k.outcomes).chain(peers.iter()).collect(),
        }),
        predictions: predictions.as_ref(),
        recommendation: recommendation.as_ref(),
    };
    let html = crate::report::render(&input);
    let mut resp = html.into_response();
    resp.headers_mut().insert(header::CONTENT_TYPE, HeaderValue::from_static("text/html; charset=utf-8"));
    Ok(resp)
}

/// The other estimated trials of the patient with this side and condition
/// (newest first, at most [`MAX_BAND_TRIALS`] - 1), their stance outcomes.
async fn band_trials(state: &St, caller: &Caller, trial: &crate::store::TrialRow) -> Result<Vec<StanceOutcomes>, ApiError> {
    let mut others = state.db.list_trials(&caller.clinic_id, &trial.patient_id).await?;
    others.retain(|t| t.id != trial.id && t.side == trial.side && t.condition == trial.condition);
    others.sort_by_key(|t| std::cmp::Reverse(t.created_ms));
    let mut out = Vec::new();
    for t in others {
        if out.len() + 1 >= MAX_BAND_TRIALS {
            break;
        }
        if let Some(k) = stored::<KinematicsFacts>(state, caller, &t, ResultKind::Kinematics).await? {
            out.push(k.outcomes);
        }
    }
    Ok(out)
}

/// The stored pressure file's grid and peak image; None (logged) when it
/// cannot be read: the report then says so instead of failing.
async fn peak_image(state: &St, caller: &Caller, trial: &crate::store::TrialRow) -> Option<(crate::recording::PressureGrid, Vec<f64>)> {
    let files = state.db.trial_files(&caller.clinic_id, &trial.id).await.ok()?;
    let file = files.into_iter().find(|f| f.part == "pressure")?;
    let units = serde_json::from_str::<crate::upload_metadata::TrialMetadata>(&trial.metadata).ok().and_then(|m| m.units.get("pressure").cloned());
    let read = tokio::task::spawn_blocking(move || crate::formats::read_pressure(&file.content, units.as_deref())).await;
    match read {
        Ok(Ok(parsed)) => {
            let peak = parsed.recording.peak_image_pa();
            Some((parsed.recording.grid, peak))
        }
        Ok(Err(e)) => {
            tracing::warn!(error = %e, "report: the stored pressure file did not read");
            None
        }
        Err(e) => {
            tracing::warn!(error = %e, "report: the pressure reader's thread failed");
            None
        }
    }
}
