//! The in-memory trial: what the format readers produce and every later
//! stage consumes (docs/method.md section 2, docs/conventions.md "Frames and units").
//!
//! Everything here is SI: metres, seconds, newtons, pascals. Readers convert
//! from the file's declared units; writers convert back at the edge.
//!
//! Layout choices, and why:
//! - Pressure frames are one flat `Vec<f64>` (`frame`, `row`, `col`, row-major)
//!   so a frame is a contiguous slice and no per-frame allocation is needed.
//! - Marker gaps are `None`, never zeros (a zero is a valid position).

use serde::{Deserialize, Serialize};

/// Which foot a recording or a trial belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Side {
    /// Left foot: the model is mirrored (z -> -z), angles stay anatomical.
    L,
    /// Right foot: the built-in model's own side.
    R,
}

/// Where the pressure sensor sits: decides whether the ground-plane contact
/// model applies (docs/conventions.md "Recordings that do not fit the contact model").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SensorPlacement {
    /// A floor plate (footscan, Zebris): the plate is the ground.
    FloorPlate,
    /// An in-shoe insole sensor (Tekscan F-Scan, Novel pedar): moves with the foot.
    InShoe,
}

/// The file format a pressure recording was read from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PressureFormat {
    /// RSscan / Materialise footscan "CadCam" APD export with frames.
    FootscanApd,
    /// pedcad / Zebris APD import file (peak image only).
    PedcadApd,
    /// Tekscan ASCII movie (`.asf`).
    TekscanAsf,
    /// Novel emed ASCII list export (`.lst`, one page per picture).
    NovelEmed,
    /// footscan's "Dynamic Roll off" Excel export (`.xls`, newtons per
    /// sensor); stored as a footscan APD written from the recording.
    FootscanXls,
    /// podokin's own CSV layout.
    PodokinCsv,
    /// podokin's own JSON layout.
    PodokinJson,
}

/// The sensor grid of a pressure recording.
///
/// Cell `(row, col)` has its centre at
/// `((row + 0.5) * row_pitch_m, (col + 0.5) * col_pitch_m)` in the plate's
/// own 2-D frame (first axis along `row_axis`, second along `col_axis` of the
/// plate pose), measured from the outer corner of plate cell (0, 0), after
/// the window offset `first_cell` is applied.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PressureGrid {
    /// Number of rows (the `[Data]` block's lines), >= 1.
    pub rows: usize,
    /// Number of columns (values per line), >= 1.
    pub cols: usize,
    /// Distance between consecutive rows, m (APD `LDistX`).
    pub row_pitch_m: f64,
    /// Distance between consecutive columns, m (APD `LDistY`).
    pub col_pitch_m: f64,
    /// Plate cell of this grid's cell (0, 0): `(row, col)`; a Zebris/pedcad
    /// window (`StartSensX`, `StartSensY`) shifts it, otherwise (0, 0).
    pub first_cell: (usize, usize),
    /// `rows * cols`, row-major: `false` for cells that never load or lie
    /// outside the sensor (APD `-1`, Tekscan `B`).
    pub active: Vec<bool>,
}

impl PressureGrid {
    /// Number of cells, `rows * cols`.
    pub fn cell_count(&self) -> usize {
        self.rows * self.cols
    }

    /// Area of one cell, m^2.
    pub fn cell_area_m2(&self) -> f64 {
        self.row_pitch_m * self.col_pitch_m
    }

    /// Flat index of `(row, col)`, row-major.
    pub fn index(&self, row: usize, col: usize) -> usize {
        row * self.cols + col
    }

    /// Centre of cell `(row, col)` in the plate's 2-D frame, m, including
    /// the window offset `first_cell`.
    pub fn cell_centre_m(&self, row: usize, col: usize) -> [f64; 2] {
        [
            (self.first_cell.0 + row) as f64 * self.row_pitch_m + 0.5 * self.row_pitch_m,
            (self.first_cell.1 + col) as f64 * self.col_pitch_m + 0.5 * self.col_pitch_m,
        ]
    }
}

/// A pressure recording: a grid and zero or more frames.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PressureRecording {
    /// The sensor grid.
    pub grid: PressureGrid,
    /// Time of each frame, s, on the pressure file's own clock (first frame
    /// at 0 unless the file says otherwise). Empty for peak-only files.
    pub times_s: Vec<f64>,
    /// `times_s.len() * rows * cols` pressures, Pa, frame-major then
    /// row-major. Inactive cells hold 0.
    pub frames_pa: Vec<f64>,
    /// The peak image as the file gives it (max over frames), Pa, if the
    /// file has one; peak-only files have only this.
    pub peak_pa: Option<Vec<f64>>,
    /// Floor plate or in-shoe sensor.
    pub placement: SensorPlacement,
    /// The foot, where the file states it.
    pub side: Option<Side>,
    /// The format it was read from.
    pub format: PressureFormat,
}

impl PressureRecording {
    /// Number of time frames (0 for peak-only files).
    pub fn frame_count(&self) -> usize {
        self.times_s.len()
    }

    /// Pressures of frame `k`, Pa, row-major.
    pub fn frame(&self, k: usize) -> &[f64] {
        let n = self.grid.cell_count();
        &self.frames_pa[k * n..(k + 1) * n]
    }

    /// Frame rate, Hz, from the first two time stamps (None with < 2 frames).
    pub fn rate_hz(&self) -> Option<f64> {
        match self.times_s.as_slice() {
            [t0, t1, ..] if t1 > t0 => Some(1.0 / (t1 - t0)),
            _ => None,
        }
    }

    /// The peak image: the file's, else the maximum over frames.
    pub fn peak_image_pa(&self) -> Vec<f64> {
        if let Some(p) = &self.peak_pa {
            return p.clone();
        }
        let n = self.grid.cell_count();
        let mut peak = vec![0.0; n];
        for k in 0..self.frame_count() {
            for (p, &v) in peak.iter_mut().zip(self.frame(k)) {
                if v > *p {
                    *p = v;
                }
            }
        }
        peak
    }
}

/// Marker trajectories: positions per frame, with gaps kept as gaps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MarkerTrajectories {
    /// Marker names as in the file (before any `marker_map`), unique.
    pub names: Vec<String>,
    /// Sampling rate, Hz.
    pub rate_hz: f64,
    /// Time of each frame, s, on the marker (lab) clock.
    pub times_s: Vec<f64>,
    /// `times_s.len() * names.len()` positions in the lab frame, m,
    /// frame-major; `None` where the marker is missing in that frame.
    pub positions_m: Vec<Option<[f64; 3]>>,
}

impl MarkerTrajectories {
    /// Number of frames.
    pub fn frame_count(&self) -> usize {
        self.times_s.len()
    }

    /// Column index of a marker by name.
    pub fn marker_index(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    /// Position of marker `m` in frame `k`, m; None in a gap.
    pub fn position(&self, k: usize, m: usize) -> Option<[f64; 3]> {
        self.positions_m[k * self.names.len() + m]
    }

    /// Positions of all markers in frame `k`.
    pub fn frame(&self, k: usize) -> &[Option<[f64; 3]>] {
        let n = self.names.len();
        &self.positions_m[k * n..(k + 1) * n]
    }
}

/// One force plate's ground reaction over time, in the lab frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ForcePlateSeries {
    /// Force the ground applies to the foot, N, per sample.
    pub force_n: Vec<[f64; 3]>,
    /// Centre of pressure on the plate surface, m; None where undefined
    /// (vertical force too small to place it).
    pub cop_m: Vec<Option<[f64; 3]>>,
    /// Free moment about the vertical (lab y) axis, N m, per sample.
    pub free_moment_nm: Vec<f64>,
}

/// Ground reaction forces: one or more plates on a common time base.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ForceRecording {
    /// Sampling rate, Hz.
    pub rate_hz: f64,
    /// Time of each sample, s, on the marker (lab) clock.
    pub times_s: Vec<f64>,
    /// The plates, each with `times_s.len()` samples.
    pub plates: Vec<ForcePlateSeries>,
}

/// Where a time falls among sorted sample times, for linear resampling
/// (the one home for it): the samples `before <= after` around it and the
/// weight of `after`, so that the value there is
/// `(1 - weight) v_before + weight v_after`. Two policies outside the
/// samples, each for its callers: [`Bracket::within`] refuses (the joint
/// moments take zero force outside the force record) and
/// [`Bracket::clamped`] holds the end sample (the estimator puts pressure
/// and force on marker frames a little outside the pressure recording).
/// Inside the samples both give the same value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bracket {
    /// The sample at or before the time.
    pub before: usize,
    /// The sample after it (`before` at the ends and for one sample).
    pub after: usize,
    /// Weight of `after`, 0-1.
    pub weight: f64,
}

impl Bracket {
    /// The bracket of `t` in `[first, last]` of `times`; None outside, for a
    /// NaN `t` or without samples.
    pub fn within(times: &[f64], t: f64) -> Option<Bracket> {
        let n = times.len();
        let (first, last) = (*times.first()?, *times.last()?);
        if !(t >= first && t <= last) {
            return None;
        }
        if n == 1 {
            return Some(Bracket { before: 0, after: 0, weight: 0.0 });
        }
        let i = times.partition_point(|&x| x <= t).saturating_sub(1).min(n - 2);
        let (a, b) = (times[i], times[i + 1]);
        let weight = if b > a { ((t - a) / (b - a)).clamp(0.0, 1.0) } else { 0.0 };
        Some(Bracket { before: i, after: i + 1, weight })
    }

    /// The bracket of `t`, the first sample before `times` starts and the
    /// last after it ends (and sample 0, weight 0, without samples).
    pub fn clamped(times: &[f64], t: f64) -> Bracket {
        let last = times.len().saturating_sub(1);
        let k1 = times.partition_point(|&x| x < t).min(last);
        if k1 == 0 {
            return Bracket { before: 0, after: 0, weight: 0.0 };
        }
        let k0 = k1 - 1;
        let (t0, t1) = (times[k0], times[k1]);
        if !(t1 > t0) || t >= t1 {
            return Bracket { before: k1, after: k1, weight: 0.0 };
        }
        Bracket { before: k0, after: k1, weight: ((t - t0) / (t1 - t0)).clamp(0.0, 1.0) }
    }
}

#[cfg(test)]
mod bracket_tests {
    use super::Bracket;

    fn b(before: usize, after: usize, weight: f64) -> Bracket {
        Bracket { before, after, weight }
    }

    #[test]
    fn within_interpolates_and_refuses_outside() {
        let t = [0.0, 1.0, 2.0];
        assert_eq!(Bracket::within(&t, 0.5), Some(b(0, 1, 0.5)));
        assert_eq!(Bracket::within(&t, 2.0), Some(b(1, 2, 1.0)));
        assert_eq!(Bracket::within(&t, -0.1), None);
        assert_eq!(Bracket::within(&t, f64::NAN), None);
        assert_eq!(Bracket::within(&[3.0], 3.0), Some(b(0, 0, 0.0)));
        assert_eq!(Bracket::within(&[], 0.0), None);
    }

    #[test]
    fn clamped_interpolates_and_holds_the_ends() {
        let t = [0.0, 1.0, 2.0];
        assert_eq!(Bracket::clamped(&t, 0.5), b(0, 1, 0.5));
        assert_eq!(Bracket::clamped(&t, 1.0), b(1, 1, 0.0));
        assert_eq!(Bracket::clamped(&t, -0.1), b(0, 0, 0.0));
        assert_eq!(Bracket::clamped(&t, 2.5), b(2, 2, 0.0));
        assert_eq!(Bracket::clamped(&[], 1.0), b(0, 0, 0.0));
    }

    #[test]
    fn both_policies_give_the_same_value_inside() {
        let t = [0.0, 0.4, 1.0, 1.5, 3.0];
        let v = [2.0, -1.0, 4.0, 0.5, 7.0];
        let value = |x: Bracket| (1.0 - x.weight) * v[x.before] + x.weight * v[x.after];
        for k in 0..=30 {
            let s = k as f64 * 0.1;
            let (a, c) = (value(Bracket::within(&t, s).unwrap()), value(Bracket::clamped(&t, s)));
            assert!((a - c).abs() < 1e-12, "t {s}: {a} vs {c}");
        }
    }
}

