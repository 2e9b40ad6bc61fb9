//! Total vertical force, stance detection and time normalisation
//! (docs/method.md 2: "stance is where the total plantar force exceeds a
//! threshold (default 20 N); normalise stance to 0-100 %").
//!
//! These helpers are the one home of each transform: the estimator and the
//! outcome code call them too. They never panic: a frame index past the end,
//! a grid whose sizes disagree with its data, or a non-finite pressure give
//! zero force (and so no stance) instead.

use serde::{Deserialize, Serialize};

use crate::recording::PressureRecording;

/// Default stance threshold on the total plantar force, N (docs/method.md 2).
pub const DEFAULT_FORCE_THRESHOLD_N: f64 = 20.0;

/// Largest pressure accepted, Pa: 1 GPa, three orders of magnitude above
/// plantar peaks (a few MPa at most; Tekscan F-Scan saturates at 1.5 MPa),
/// so a value above it is a unit or file error, and sums of accepted values
/// stay finite.
pub const MAX_PRESSURE_PA: f64 = 1e9;

/// A pressure value as the helpers use it, Pa: negative values count as 0
/// (a sensor cannot pull; zero drift writes small negatives); non-finite
/// values and values above [`MAX_PRESSURE_PA`] also count as 0 here, while
/// `analyse` rejects them (NaN-free input is the readers' promise, this is
/// the guard).
#[inline]
pub(crate) fn clean_pa(p: f64) -> f64 {
    if p.is_finite() && p > 0.0 && p <= MAX_PRESSURE_PA {
        p
    } else {
        0.0
    }
}

/// Number of cells of the grid, `None` if `rows * cols` overflows.
#[inline]
pub(crate) fn cell_count(rec: &PressureRecording) -> Option<usize> {
    rec.grid.rows.checked_mul(rec.grid.cols)
}

/// Pressures of frame `k`, Pa, or `None` when the frame is not fully present.
#[inline]
pub(crate) fn frame_slice(rec: &PressureRecording, k: usize) -> Option<&[f64]> {
    let n = cell_count(rec)?;
    let start = k.checked_mul(n)?;
    let end = start.checked_add(n)?;
    rec.frames_pa.get(start..end)
}

/// Number of frames that are usable: time stamps and pressure data both present.
pub(crate) fn usable_frames(rec: &PressureRecording) -> usize {
    match cell_count(rec) {
        Some(0) | None => 0,
        Some(n) => rec.times_s.len().min(rec.frames_pa.len() / n),
    }
}

/// Cell area, m^2, or 0 when a pitch is not a finite positive number.
#[inline]
pub(crate) fn cell_area_m2(rec: &PressureRecording) -> f64 {
    let (r, c) = (rec.grid.row_pitch_m, rec.grid.col_pitch_m);
    if r.is_finite() && c.is_finite() && r > 0.0 && c > 0.0 {
        r * c
    } else {
        0.0
    }
}

/// Centre of cell `(row, col)` in the plate's 2-D frame, m: the same value
/// as `PressureGrid::cell_centre_m`, computed in floating point so that a
/// huge window offset cannot overflow.
#[inline]
pub(crate) fn centre_m(rec: &PressureRecording, row: usize, col: usize) -> [f64; 2] {
    let g = &rec.grid;
    [
        (g.first_cell.0 as f64 + row as f64 + 0.5) * g.row_pitch_m,
        (g.first_cell.1 as f64 + col as f64 + 0.5) * g.col_pitch_m,
    ]
}

/// Whether cell `i` (flat index) is an active sensor.
#[inline]
pub(crate) fn is_active(rec: &PressureRecording, i: usize) -> bool {
    rec.grid.active.get(i).copied().unwrap_or(false)
}

/// Total vertical force of frame `frame`, N:
/// `F = sum over active cells of p_i * A`, with `p_i` the cell pressure (Pa,
/// negatives and non-finite values counted as 0) and `A = row_pitch_m *
/// col_pitch_m` the cell area (m^2). docs/method.md 2: "the vertical GRF is the
/// pressure summed over the sensors times the sensor area".
///
/// A frame index past the end gives 0 N.
pub fn total_force_n(rec: &PressureRecording, frame: usize) -> f64 {
    let Some(pressures) = frame_slice(rec, frame) else {
        return 0.0;
    };
    let area = cell_area_m2(rec);
    let mut sum_pa = 0.0;
    for (i, &p) in pressures.iter().enumerate() {
        if is_active(rec, i) {
            sum_pa += clean_pa(p);
        }
    }
    sum_pa * area
}

/// One stance: a maximal run of frames whose total force exceeds the threshold.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StanceWindow {
    /// First frame above the threshold (index into the recording's frames).
    pub start_frame: usize,
    /// Last frame above the threshold, inclusive.
    pub end_frame: usize,
    /// Time of `start_frame`, s, on the pressure file's clock.
    pub start_s: f64,
    /// Time of `end_frame`, s.
    pub end_s: f64,
    /// Largest total force in the stance, N.
    pub peak_force_n: f64,
    /// The recording starts inside this stance (its first frame is loaded),
    /// so the real initial contact was not recorded.
    pub cut_at_start: bool,
    /// The recording ends inside this stance (toe-off not recorded).
    pub cut_at_end: bool,
    /// Neither cut: initial contact and toe-off both inside the recording.
    pub complete: bool,
}

impl StanceWindow {
    /// Number of frames, `end_frame - start_frame + 1`.
    pub fn frame_count(&self) -> usize {
        self.end_frame.saturating_sub(self.start_frame) + 1
    }

    /// Duration `end_s - start_s`, s (frame time stamps; 0 for one frame).
    pub fn duration_s(&self) -> f64 {
        (self.end_s - self.start_s).max(0.0)
    }
}

#[inline]
fn time_at(rec: &PressureRecording, k: usize) -> f64 {
    rec.times_s
        .get(k)
        .copied()
        .filter(|t| t.is_finite())
        .unwrap_or(0.0)
}

pub(crate) fn window(
    rec: &PressureRecording,
    start: usize,
    end: usize,
    peak: f64,
    n_frames: usize,
) -> StanceWindow {
    let cut_at_start = start == 0;
    let cut_at_end = end + 1 >= n_frames;
    StanceWindow {
        start_frame: start,
        end_frame: end,
        start_s: time_at(rec, start),
        end_s: time_at(rec, end),
        peak_force_n: peak,
        cut_at_start,
        cut_at_end,
        complete: !cut_at_start && !cut_at_end,
    }
}

/// Every stance of the recording: maximal runs of consecutive frames whose
/// total force ([`total_force_n`]) is strictly above `threshold_n` (N), in
/// time order. A run touching the first or last frame is flagged as cut.
///
/// Stance start and end are frame time stamps (no sub-frame interpolation of
/// the threshold crossing: at 250-500 Hz that is 2-4 ms). A non-finite
/// threshold finds nothing.
pub fn stance_frames(rec: &PressureRecording, threshold_n: f64) -> Vec<StanceWindow> {
    let n_frames = usable_frames(rec);
    let mut stances = Vec::new();
    let mut run: Option<(usize, f64)> = None;
    for k in 0..n_frames {
        let f = total_force_n(rec, k);
        if f > threshold_n {
            run = match run {
                Some((start, peak)) => Some((start, peak.max(f))),
                None => Some((k, f)),
            };
        } else if let Some((start, peak)) = run.take() {
            stances.push(window(rec, start, k - 1, peak, n_frames));
        }
    }
    if let Some((start, peak)) = run {
        stances.push(window(rec, start, n_frames - 1, peak, n_frames));
    }
    stances
}

/// Resample a stance's per-frame values onto `n_points` evenly spaced
/// points of 0-100 % stance (101 points gives every whole percent) by
/// linear interpolation.
///
/// Point `i` sits at fractional frame index `x_i = i (m - 1) / (n_points - 1)`
/// of the `m` input values, `v(x) = v_j + (x - j)(v_{j+1} - v_j)` with
/// `j = floor(x)`. This assumes the frames are evenly spaced in time (a
/// plate's fixed rate). The first and last points are the first and last
/// values exactly; a constant input gives exactly that constant.
///
/// Edge cases: empty `values` or `n_points == 0` give an empty vector;
/// `n_points == 1` gives the first value; a single value is repeated.
pub fn normalise_to_stance(values: &[f64], n_points: usize) -> Vec<f64> {
    let m = values.len();
    if m == 0 || n_points == 0 {
        return Vec::new();
    }
    if n_points == 1 || m == 1 {
        return vec![values[0]; n_points];
    }
    let span = (m - 1) as f64;
    let steps = (n_points - 1) as f64;
    let mut out = Vec::with_capacity(n_points);
    for i in 0..n_points {
        if i + 1 == n_points {
            out.push(values[m - 1]);
            continue;
        }
        let x = i as f64 * span / steps;
        let j = (x.floor() as usize).min(m - 2);
        let frac = x - j as f64;
        let (a, b) = (values[j], values[j + 1]);
        out.push(if frac == 0.0 { a } else { a + frac * (b - a) });
    }
    out
}
