//! The OpenAPI document (utoipa), served at `/openapi.json` and by the
//! offline Swagger UI at `/docs`; committed as `openapi/openapi.json`
//! (a test fails when the committed copy is stale).

use super::calibration;
use super::cohort;
use super::fhir;
use super::{audit, health, jobs, keys, patients, trials};
use super::patient_model;
use super::predictions;
use super::recommendation;
use super::report;
use super::upload;
use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
use utoipa::{Modify, OpenApi};

/// The API description.
#[derive(OpenApi)]
#[openapi(
    info(title = "podokin", description = "Plantar pressure + four markers to multi-segment foot kinematics and insole predictions. \
Authenticate with `Authorization: Bearer <key>`. Every error is an RFC 9457 problem body (`application/problem+json`, schema \
`Problem`) with a stable `code`; each operation lists the statuses and codes it can answer, and the `Problem` schema lists \
every code. A failed job carries `error.code` (schema `JobErrorOut`). 429 and 503 answers carry `Retry-After` (seconds). \
Outside the operations: a path that does not exist is a 404 `not_found` problem, a method a path does not have a 405 \
`method_not_allowed` problem."),
    paths(
        patients::create_patient, patients::list_patients, patients::get_patient, patients::delete_patient,
        upload::create_trial, trials::list_trials, trials::get_trial, trials::get_pressure_analysis,
        trials::get_pressure, trials::get_kinematics, jobs::get_job, jobs::cancel_job, keys::create_key, keys::list_keys,
        keys::revoke_key, audit::list_audit, cohort::compare, cohort::create_insole_study, cohort::get_insole_study,
        predictions::create_prediction, predictions::get_trial_predictions, predictions::get_patient_predictions,
        recommendation::create_recommendation, recommendation::get_recommendation, health::healthz, health::readyz, health::metrics,
        calibration::get_calibration, calibration::re_estimate, fhir::get_trial_fhir, fhir::get_patient_fhir,
        report::get_report, patient_model::attach_model, patient_model::get_model, patient_model::detach_model,
    ),
    components(schemas(super::Problem, crate::store::KeyRow, crate::store::AuditRow, predictions::PredictionIn, predictions::InsoleIn,
        recommendation::RecommendationIn, recommendation::RecommendOptionsIn, cohort::InsoleStudyIn)),
    modifiers(&BearerAuth),
)]
pub struct ApiDoc;

/// The document as served at `/openapi.json`, printed by `podokin openapi`
/// and committed as `openapi/openapi.json`: [`ApiDoc`] (the handlers'
/// attributes: operations, parameters, success answers, schemas) amended by
/// [`super::contract::apply`] (every problem answer, the codes, headers,
/// media types and bounds the attributes cannot express).
pub fn document() -> serde_json::Value {
    let mut doc = serde_json::to_value(ApiDoc::openapi()).expect("the OpenAPI document serialises");
    super::contract::apply(&mut doc);
    doc
}

/// [`document`], pretty-printed.
pub fn document_pretty() -> String {
    serde_json::to_string_pretty(&document()).expect("the OpenAPI document serialises")
}

struct BearerAuth;

impl Modify for BearerAuth {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        let components = openapi.components.get_or_insert_with(Default::default);
        components.add_security_scheme("bearer", SecurityScheme::Http(HttpBuilder::new().scheme(HttpAuthScheme::Bearer).build()));
    }
}
