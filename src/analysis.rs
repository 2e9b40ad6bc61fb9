//! Per-trial glue between the upload metadata and the science modules:
//! summaries of what was parsed, the marker checks that need no model, and
//! the pressure analysis run with the trial's options. Pure (no service
//! crates), shared by the `ingest` job and the CLI.

use crate::recording::{ForceRecording, MarkerTrajectories, PressureRecording};
use crate::upload_metadata::TrialMetadata;
use serde_json::{json, Value};

/// What the pressure file holds (stored as the trial's parse summary).
pub fn pressure_summary(rec: &PressureRecording) -> Value {
    let g = &rec.grid;
    let duration = match (rec.times_s.first(), rec.times_s.last()) {
        (Some(a), Some(b)) => b - a,
        _ => 0.0,
    };
    json!({
        "format": rec.format,
        "placement": rec.placement,
        "rows": g.rows,
        "cols": g.cols,
        "row_pitch_m": g.row_pitch_m,
        "col_pitch_m": g.col_pitch_m,
        "first_cell": [g.first_cell.0, g.first_cell.1],
        "active_cells": g.active.iter().filter(|a| **a).count(),
        "frames": rec.frame_count(),
        "rate_hz": rec.rate_hz(),
        "duration_s": duration,
        "has_peak_image": rec.peak_pa.is_some(),
        "side_in_file": rec.side,
    })
}

/// What the force file holds.
pub fn force_summary(f: &ForceRecording) -> Value {
    json!({
        "format": "forces",
        "plates": f.plates.len(),
        "samples": f.times_s.len(),
        "rate_hz": f.rate_hz,
    })
}

/// Marker problems a parser-level check can tell (422 at upload).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MarkerCheckError {
    /// Markers the chosen set needs are absent (after `marker_map`).
    #[error("markers missing for marker set {set}: {missing:?} (map file names with metadata.marker_map)")]
    Missing {
        /// Marker set name.
        set: String,
        /// Thesis names not found.
        missing: Vec<String>,
    },
    /// A `marker_map` entry names a marker the file does not have.
    #[error("marker_map names `{file_name}`, which is not in the marker file")]
    MapUnknown {
        /// The file-side name.
        file_name: String,
    },
    /// Distances that no foot has: the file's units are wrong.
    #[error("frame {frame}: markers {a} and {b} are {distance_m:.1} m apart, more than any foot and shank (or body) spans, so the file's units are probably wrong")]
    ImplausibleUnits {
        /// 0-based frame.
        frame: usize,
        /// One marker.
        a: String,
        /// The other.
        b: String,
        /// Their distance as read, m.
        distance_m: f64,
    },
    /// All markers of a frame within 1 cm: the file's units are wrong.
    #[error("frame {frame}: all tracked markers lie within {spread_m:.4} m of each other; markers of a foot lie centimetres apart, so the file's units are probably wrong")]
    TooClose {
        /// 0-based frame.
        frame: usize,
        /// Largest distance between two of them, m.
        spread_m: f64,
    },
    /// Every tracked marker is missing in every frame.
    #[error("the tracked markers have no samples")]
    NoSamples,
}

impl MarkerCheckError {
    /// Stable code for the problem body.
    pub fn code(&self) -> &'static str {
        match self {
            Self::Missing { .. } | Self::MapUnknown { .. } => "markers.missing",
            Self::ImplausibleUnits { .. } | Self::TooClose { .. } => "markers.units",
            Self::NoSamples => "markers.empty",
        }
    }
}

/// Thesis name of each file marker: `marker_map` first, else the file's name.
pub fn thesis_names(m: &MarkerTrajectories, meta: &TrialMetadata) -> Result<Vec<String>, MarkerCheckError> {
    crate::estimator::thesis_names(&m.names, &meta.marker_map)
        .map_err(|e| MarkerCheckError::MapUnknown { file_name: e.file_name })
}

/// What the estimator needs of the upload metadata: side, plate pose,
/// clocks, marker set and names, the pressure analysis' options.
pub fn recording_setup(meta: &TrialMetadata) -> crate::estimator::RecordingSetup {
    crate::estimator::RecordingSetup {
        side: meta.side,
        plate_pose: meta.plate_pose,
        pressure_start_s: meta.pressure_start_s,
        marker_set: meta.marker_set.estimator_set(),
        marker_map: meta.marker_map.clone(),
        analysis: analysis_options(meta),
    }
}

/// Check the marker file against the metadata's marker set: present names,
/// samples, plausible units. Returns the marker summary.
pub fn check_markers(m: &MarkerTrajectories, meta: &TrialMetadata) -> Result<Value, MarkerCheckError> {
    let names = thesis_names(m, meta)?;
    let required = meta.marker_set.required_markers();
    let missing: Vec<String> =
        required.iter().filter(|r| !names.iter().any(|n| n == *r)).map(|r| r.to_string()).collect();
    if !missing.is_empty() {
        return Err(MarkerCheckError::Missing { set: meta.marker_set.name().to_string(), missing });
    }
    let tracked: Vec<usize> = if required.is_empty() {
        (0..m.names.len()).collect()
    } else {
        required.iter().filter_map(|r| names.iter().position(|n| n == r)).collect()
    };
    // Longest plausible distance between two tracked markers: 1.5 m for a
    // shank-and-foot set (knee epicondyle to hallux is ~0.6 m); 3 m for
    // `none`, where any full-body marker set may come (a person spans < 2.5 m).
    let max_span_m = if required.is_empty() { 3.0 } else { 1.5 };
    // Shortest plausible spread of a frame's markers: the tracked markers of
    // any set lie > 1 cm apart, so a frame whose markers all lie within 1 cm
    // was read in the wrong units (metres declared, millimetres written... or
    // the reverse).
    let min_spread_m = 0.01;
    let mut any_sample = false;
    for k in 0..m.frame_count() {
        let frame = m.frame(k);
        let mut spread: f64 = 0.0;
        let mut present = 0;
        for (i, &a) in tracked.iter().enumerate() {
            let Some(pa) = frame.get(a).copied().flatten() else { continue };
            any_sample = true;
            present += 1;
            for &b in &tracked[i + 1..] {
                let Some(pb) = frame.get(b).copied().flatten() else { continue };
                let d = ((pa[0] - pb[0]).powi(2) + (pa[1] - pb[1]).powi(2) + (pa[2] - pb[2]).powi(2)).sqrt();
                spread = spread.max(d);
                if !(d <= max_span_m) {
                    return Err(MarkerCheckError::ImplausibleUnits { frame: k, a: names[a].clone(), b: names[b].clone(), distance_m: d });
                }
            }
        }
        if present >= 3 && spread < min_spread_m {
            return Err(MarkerCheckError::TooClose { frame: k, spread_m: spread });
        }
    }
    if !any_sample && !tracked.is_empty() {
        return Err(MarkerCheckError::NoSamples);
    }
    let gaps = m.positions_m.iter().filter(|p| p.is_none()).count();
    Ok(json!({
        "format": "markers",
        "markers": m.names.len(),
        "frames": m.frame_count(),
        "rate_hz": m.rate_hz,
        "gaps": gaps,
        "tracked": tracked.iter().map(|&i| names[i].clone()).collect::<Vec<_>>(),
    }))
}

/// Why the pressure analysis could not run (a job error with a stable code).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PressureAnalysisError {
    /// The analysis module refused the recording.
    #[error("pressure analysis: {0}")]
    Analysis(#[from] crate::pressure::AnalysisError),
}

impl PressureAnalysisError {
    /// Stable job error code.
    pub fn code(&self) -> &'static str {
        use crate::pressure::AnalysisError as E;
        match self {
            Self::Analysis(E::NoStance { .. }) => "pressure.no_stance",
            Self::Analysis(E::StanceIndexOutOfRange { .. } | E::StanceWindowEmpty { .. }) => "pressure.stance",
            Self::Analysis(_) => "pressure.analysis",
        }
    }
}

/// The analysis options a trial's metadata gives: its side, and its stance
/// choice moved from the marker clock to the pressure file's clock
/// (docs/conventions.md "Time": pressure frame time + `pressure_start_s`).
pub fn analysis_options(meta: &TrialMetadata) -> crate::pressure::AnalysisOptions {
    use crate::pressure::StanceChoice;
    use crate::upload_metadata::StanceSelector;
    let mut opts = crate::pressure::AnalysisOptions::for_side(meta.side);
    opts.stance = match &meta.stance {
        None => StanceChoice::First,
        Some(StanceSelector::Index(k)) => StanceChoice::Index(*k),
        Some(StanceSelector::Window([t0, t1])) => {
            StanceChoice::Window { t0_s: t0 - meta.pressure_start_s, t1_s: t1 - meta.pressure_start_s }
        }
    };
    opts
}

/// The trial's pressure analysis, with the options its metadata gives.
pub fn pressure_analysis(rec: &PressureRecording, meta: &TrialMetadata) -> Result<Value, PressureAnalysisError> {
    let analysis = crate::pressure::analyse(rec, &analysis_options(meta))?;
    Ok(serde_json::to_value(&analysis).unwrap_or(Value::Null))
}
