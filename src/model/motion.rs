//! `podokin model markers`: the model's marker positions for every row of an
//! OpenSim motion (`.mot`) file, written as a TRC.
//!
//! The `.mot` reader here is deliberately minimal and private (the shared
//! reader lives in `formats`, on another branch at the time of writing): a
//! header ending in `endheader`, an optional `inDegrees=yes|no` (default
//! yes, OpenSim's own default for motion files), then a tab- or
//! space-separated column line starting with `time` and numeric rows.
//! Columns named after model coordinates set them (rotations in degrees when
//! `inDegrees=yes`, translations always in metres); coordinates without a
//! column stay at their default; other columns are ignored.

use super::{AxisKind, KinematicsWorkspace, Model};
use crate::formats::ParseError;
use std::fmt::Write as _;

/// Why a motion could not be turned into marker positions.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MotionError {
    /// The `.mot` text is malformed.
    #[error("motion file: {0}")]
    Parse(#[from] ParseError),
    /// No column names a coordinate of the model.
    #[error("motion file: no column names a coordinate of the model")]
    NoCoordinates,
    /// The model has no markers.
    #[error("the model has no markers")]
    NoMarkers,
}

struct Motion {
    times: Vec<f64>,
    /// Per row, the model's coordinates (rad / m).
    poses: Vec<Vec<f64>>,
}

fn read_mot(model: &Model, text: &str) -> Result<Motion, MotionError> {
    let mut lines = text.lines().enumerate();
    let mut in_degrees = true;
    let mut saw_end = false;
    for (_, line) in lines.by_ref() {
        let t = line.trim();
        if t.eq_ignore_ascii_case("endheader") {
            saw_end = true;
            break;
        }
        if let Some(v) = t.strip_prefix("inDegrees=") {
            in_degrees = v.trim().eq_ignore_ascii_case("yes");
        }
    }
    if !saw_end {
        return Err(ParseError::file("no 'endheader' line").into());
    }
    let (hline, header) = loop {
        match lines.next() {
            Some((_, l)) if l.trim().is_empty() => continue,
            Some((n, l)) => break (n + 1, l),
            None => return Err(ParseError::file("no column header after 'endheader'").into()),
        }
    };
    let cols: Vec<&str> = header
        .split(['\t', ' '])
        .filter(|s| !s.is_empty())
        .collect();
    if cols.first().map(|c| c.eq_ignore_ascii_case("time")) != Some(true) {
        return Err(ParseError::at_line(hline, "first column must be 'time'").into());
    }
    // (column index, coordinate index, factor to SI)
    let mut map = Vec::new();
    for (ci, name) in cols.iter().enumerate().skip(1) {
        if let Some(c) = model.coord_id(name) {
            let factor = match model.coordinates()[c.0].kind {
                AxisKind::Rotation if in_degrees => std::f64::consts::PI / 180.0,
                _ => 1.0,
            };
            map.push((ci, c.0, factor));
        }
    }
    if map.is_empty() {
        return Err(MotionError::NoCoordinates);
    }
    let defaults = model.default_coordinates();
    let mut times = Vec::new();
    let mut poses = Vec::new();
    for (n, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let values: Vec<&str> = line.split(['\t', ' ']).filter(|s| !s.is_empty()).collect();
        if values.len() != cols.len() {
            return Err(ParseError::at_line(
                n + 1,
                format!("{} values, expected {}", values.len(), cols.len()),
            )
            .into());
        }
        let num = |k: usize| -> Result<f64, MotionError> {
            values
                .get(k)
                .and_then(|v| v.parse::<f64>().ok())
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    ParseError::at_line(n + 1, format!("column {} is not a finite number", k + 1))
                        .into()
                })
        };
        times.push(num(0)?);
        let mut q = defaults.clone();
        for &(ci, qi, factor) in &map {
            q[qi] = num(ci)? * factor;
        }
        poses.push(q);
    }
    Ok(Motion { times, poses })
}

/// TRC text (metres) of the model's markers for every row of the `.mot`.
/// The data rate is 1 / (median time step), or 0 for a single row.
pub fn markers_for_motion(model: &Model, mot_text: &str) -> Result<String, MotionError> {
    if model.markers().is_empty() {
        return Err(MotionError::NoMarkers);
    }
    let motion = read_mot(model, mot_text)?;
    let mut steps: Vec<f64> = motion
        .times
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|d| *d > 0.0)
        .collect();
    steps.sort_by(|a, b| a.total_cmp(b));
    let rate = steps.get(steps.len() / 2).map(|d| 1.0 / d).unwrap_or(0.0);
    let nf = motion.times.len();
    let nm = model.markers().len();
    let mut s = String::new();
    let _ = writeln!(s, "PathFileType\t4\t(X/Y/Z)\tmarkers.trc");
    let _ = writeln!(s, "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames");
    let _ = writeln!(s, "{rate}\t{rate}\t{nf}\t{nm}\tm\t{rate}\t1\t{nf}");
    s.push_str("Frame#\tTime");
    for m in model.markers() {
        let _ = write!(s, "\t{}\t\t", m.name);
    }
    s.push_str("\n\t");
    for k in 1..=nm {
        let _ = write!(s, "\tX{k}\tY{k}\tZ{k}");
    }
    s.push_str("\n\n");
    let mut ws = KinematicsWorkspace::new(model);
    for (f, (t, q)) in motion.times.iter().zip(motion.poses.iter()).enumerate() {
        // Coordinates come from finite numbers of the right count, so this succeeds.
        if let Err(e) = ws.update(model, q) {
            return Err(ParseError::at_line(f + 1, e.to_string()).into());
        }
        let _ = write!(s, "{}\t{}", f + 1, t);
        for p in ws.markers_in_world() {
            let _ = write!(s, "\t{}\t{}\t{}", p.x, p.y, p.z);
        }
        s.push('\n');
    }
    Ok(s)
}
