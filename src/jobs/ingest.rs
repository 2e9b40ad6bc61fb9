//! `ingest`: re-reads the stored pressure (and markers, forces), runs the
//! pressure analysis, stores it as result `pressure_analysis`, and queues
//! the trial's next job: `estimate` for a walking trial, `calibrate` for a
//! static one (metadata `"kind": "static"`), when markers are present and
//! the marker set is not `none`. Queued by every upload.

use super::input::part;
use super::outcome::{JobError, JobOutput, Progress};
use crate::store::{FileRow, JobKind, ResultKind};
use crate::upload_metadata::{TrialKind, TrialMetadata};

/// The pressure analysis of a stored trial, and its follow-up job.
pub(super) fn compute(metadata: &TrialMetadata, files: &[FileRow], progress: &Progress) -> Result<JobOutput, JobError> {
    let pressure = part(files, "pressure")
        .ok_or_else(|| JobError::fatal("pressure.missing", "The trial has no pressure file.", "no pressure part stored"))?;
    let upload = crate::formats::read_pressure(&pressure.content, metadata.units.get("pressure").map(String::as_str))
        .map_err(|e| JobError::fatal("pressure.parse", "The stored pressure file no longer parses.", e.to_string()))?;
    progress.set(0.3);
    let analysis = crate::analysis::pressure_analysis(&upload.recording, metadata)
        .map_err(|e| JobError::fatal(e.code(), e.to_string(), format!("{e:?}")))?;
    progress.set(0.9);
    let mut follow_ups = Vec::new();
    if part(files, "markers").is_some() && metadata.marker_set.estimator_set().is_some() {
        let next = match metadata.kind {
            TrialKind::Static => JobKind::Calibrate,
            TrialKind::Walking => JobKind::Estimate,
        };
        follow_ups.push((next, serde_json::json!({})));
    }
    Ok(JobOutput { result: Some((ResultKind::PressureAnalysis, analysis)), follow_ups })
}
