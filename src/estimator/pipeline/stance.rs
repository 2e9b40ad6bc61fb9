//! Stage 1: which trial this is and which of its frames are estimated:
//! in-shoe recordings refused (the contact model needs a floor plate), the
//! marker set and its markers checked, the pressure analysis
//! ([`crate::pressure::analyse`] with [`RecordingSetup::analysis`]) with
//! its chosen stance, and the
//! marker frames inside that stance on the marker clock.

use super::{EstimateOptions, EstimateTrialError, RecordingSetup, TrialInput};
use crate::estimator::MarkerSet;
use crate::pressure::{PressureAnalysis, StanceWindow};
use crate::recording::{PressureRecording, SensorPlacement};

/// The stance of a trial on both clocks.
#[derive(Debug, Clone)]
pub(crate) struct TrialStance {
    /// The pressure analysis (footprint, masks, warnings).
    pub analysis: PressureAnalysis,
    /// Its chosen stance, pressure clock.
    pub window: StanceWindow,
    /// Stance start, marker clock, s.
    pub t0_s: f64,
    /// Stance end, marker clock, s.
    pub t1_s: f64,
    /// Marker frames inside the stance (indices into the marker file).
    pub marker_frames: Vec<usize>,
}

/// The marker set: the options', else the metadata's; in-shoe recordings
/// refused first.
pub(crate) fn marker_set(
    input: &TrialInput,
    opts: &EstimateOptions,
) -> Result<MarkerSet, EstimateTrialError> {
    if input.pressure.placement == SensorPlacement::InShoe {
        return Err(EstimateTrialError::InShoe);
    }
    match opts.marker_set {
        Some(s) => Ok(s),
        None => input.setup.marker_set.ok_or(EstimateTrialError::NoMarkerSet),
    }
}

/// The markers' thesis names (file order), every tracked marker of `set`
/// among them.
pub(crate) fn marker_names(
    input: &TrialInput,
    set: MarkerSet,
) -> Result<Vec<String>, EstimateTrialError> {
    let names = crate::estimator::thesis_names(&input.markers.names, &input.setup.marker_map).map_err(|e| {
        EstimateTrialError::MarkersMissing {
            set: set.name().into(),
            missing: vec![e.to_string()],
        }
    })?;
    let missing: Vec<String> = set
        .tracked_markers()
        .filter(|m| !names.iter().any(|n| n == m))
        .map(String::from)
        .collect();
    if !missing.is_empty() {
        return Err(EstimateTrialError::MarkersMissing {
            set: set.name().into(),
            missing,
        });
    }
    Ok(names)
}

/// The pressure analysis of a trial and its chosen stance, with the stance
/// errors told apart from other pressure errors.
pub(crate) fn stance_analysis(
    rec: &PressureRecording,
    setup: &RecordingSetup,
) -> Result<(PressureAnalysis, StanceWindow), EstimateTrialError> {
    let analysis = crate::pressure::analyse(rec, &setup.analysis)
        .map_err(|e| match e {
            crate::pressure::AnalysisError::NoStance { .. }
            | crate::pressure::AnalysisError::StanceWindowEmpty { .. }
            | crate::pressure::AnalysisError::StanceIndexOutOfRange { .. } => {
                EstimateTrialError::NoStance {
                    message: e.to_string(),
                }
            }
            _ => EstimateTrialError::Pressure {
                message: e.to_string(),
            },
        })?;
    let stance = analysis
        .chosen_stance
        .clone()
        .ok_or_else(|| EstimateTrialError::NoStance {
            message: "the recording has no frames (peak image only)".into(),
        })?;
    Ok((analysis, stance))
}

/// Stage 1's stance (module docs): at least 3 marker frames inside it.
pub(crate) fn find_stance(input: &TrialInput) -> Result<TrialStance, EstimateTrialError> {
    let setup = input.setup;
    let (analysis, window) = stance_analysis(input.pressure, setup)?;
    let t0_s = setup.pressure_start_s + window.start_s;
    let t1_s = setup.pressure_start_s + window.end_s;
    let marker_frames: Vec<usize> = input
        .markers
        .times_s
        .iter()
        .enumerate()
        .filter(|(_, &t)| t >= t0_s && t <= t1_s)
        .map(|(k, _)| k)
        .collect();
    if marker_frames.len() < 3 {
        return Err(EstimateTrialError::StanceNotCovered {
            t0_s,
            t1_s,
            frames: marker_frames.len(),
            markers_t0_s: input.markers.times_s.first().copied().unwrap_or(f64::NAN),
            markers_t1_s: input.markers.times_s.last().copied().unwrap_or(f64::NAN),
        });
    }
    Ok(TrialStance {
        analysis,
        window,
        t0_s,
        t1_s,
        marker_frames,
    })
}
