//! Stage 2: the markers, pressure and GRF put on the marker frames of
//! stance (docs/method.md 2 "Time", docs/conventions.md "Time"): pressure frame k is
//! at `pressure_start_s + t_k` on the marker clock; pressure and GRF are
//! interpolated linearly onto the marker frames.

use nalgebra::Vector3;

use super::stance::TrialStance;
use super::{EstimateTrialError, TrialInput};
use crate::estimator::MarkerSet;
use crate::model::Model;
use crate::recording::{ForceRecording, PressureRecording};

/// The observations of every marker frame of stance, stance order.
#[derive(Debug, Clone)]
pub(crate) struct Observations {
    /// Per frame, per model marker (model order): its position, lab m, if
    /// the file has a finite sample.
    pub markers_m: Vec<Vec<Option<Vector3<f64>>>>,
    /// Per frame, the pressure per plate cell, Pa.
    pub pressure_pa: Vec<Vec<f64>>,
    /// Per frame, the vertical force the stiffnesses are fitted to, N: the
    /// GRF when it covers the stance, else the pressure-derived force.
    pub force_n: Vec<f64>,
    /// The GRF covers the stance (and is `force_n`).
    pub has_grf: bool,
    /// F_scale of f_F (6.7): the largest `force_n`, at least 1 N.
    pub force_scale_n: f64,
}

/// Stage 2 (module docs). `names`: the markers' thesis names, file order.
pub(crate) fn observe(
    input: &TrialInput,
    names: &[String],
    model: &Model,
    set: MarkerSet,
    stance: &TrialStance,
    warnings: &mut Vec<String>,
) -> Result<Observations, EstimateTrialError> {
    let meta = input.setup;
    let rec = input.pressure;
    let mframes = &stance.marker_frames;
    let cells = rec.grid.cell_count();
    let model_to_file: Vec<Option<usize>> = model
        .markers()
        .iter()
        .map(|mk| names.iter().position(|n| *n == mk.name))
        .collect();
    let nm = input.markers.names.len();
    let mut markers_m: Vec<Vec<Option<Vector3<f64>>>> = Vec::with_capacity(mframes.len());
    let mut pressure_pa: Vec<Vec<f64>> = Vec::with_capacity(mframes.len());
    let mut grf_n: Vec<Option<f64>> = Vec::with_capacity(mframes.len());
    for &k in mframes {
        let frame = input.markers.positions_m.get(k * nm..(k + 1) * nm);
        markers_m.push(
            model_to_file
                .iter()
                .map(|f| {
                    let p = (*f).and_then(|f| frame.and_then(|fr| fr.get(f).copied().flatten()))?;
                    p.iter().all(|v| v.is_finite()).then(|| Vector3::from(p))
                })
                .collect(),
        );
        let t = input.markers.times_s.get(k).copied().unwrap_or(f64::NAN);
        let mut p = vec![0.0; cells];
        resample_pressure(rec, t - meta.pressure_start_s, &mut p);
        pressure_pa.push(p);
        grf_n.push(input.forces.and_then(|f| resample_vertical_force(f, t)));
    }
    // tracked markers without a sample in stance count as missing
    let missing: Vec<String> = set
        .tracked_markers()
        .filter(|name| {
            let id = model.marker_id(name);
            !markers_m
                .iter()
                .any(|fr| id.and_then(|i| fr.get(i.0).copied().flatten()).is_some())
        })
        .map(String::from)
        .collect();
    if !missing.is_empty() {
        return Err(EstimateTrialError::MarkersMissing {
            set: set.name().into(),
            missing,
        });
    }
    let has_grf = grf_n.iter().all(|f| f.is_some());
    if input.forces.is_some() && !has_grf {
        warnings.push("the GRF does not cover the stance: not used".into());
    }
    let cell_area = rec.grid.cell_area_m2();
    let force_n: Vec<f64> = if has_grf {
        grf_n.iter().map(|f| f.unwrap_or(0.0)).collect()
    } else {
        pressure_pa
            .iter()
            .map(|p| p.iter().sum::<f64>() * cell_area)
            .collect()
    };
    let force_scale_n = force_n.iter().cloned().fold(0.0, f64::max).max(1.0);
    Ok(Observations {
        markers_m,
        pressure_pa,
        force_n,
        has_grf,
        force_scale_n,
    })
}

impl Observations {
    /// The frame has some measured pressure.
    pub fn loaded(&self, i: usize) -> bool {
        self.pressure_pa[i].iter().any(|p| *p > 0.0)
    }
}

/// Pressure of `rec` at time `t_s` (pressure clock), linear between the
/// two frames around it, Pa per cell, into `out` (length: the grid's
/// cells). Times before the first or after the last frame take that frame.
/// Returns false (and leaves `out` untouched) for an empty recording or a
/// wrong `out` length. One home for putting pressure on the marker frames.
pub fn resample_pressure(rec: &PressureRecording, t_s: f64, out: &mut [f64]) -> bool {
    let n = rec.grid.cell_count();
    let frames = rec.frame_count();
    if frames == 0 || out.len() != n || rec.frames_pa.len() < frames * n {
        return false;
    }
    let crate::recording::Bracket { before: k0, after: k1, weight: w } =
        crate::recording::Bracket::clamped(&rec.times_s, t_s);
    let (a, b) = (
        &rec.frames_pa[k0 * n..(k0 + 1) * n],
        &rec.frames_pa[k1 * n..(k1 + 1) * n],
    );
    for ((o, &x), &y) in out.iter_mut().zip(a).zip(b) {
        let (x, y) = (clean(x), clean(y));
        *o = x + w * (y - x);
    }
    true
}

/// Inactive or non-finite cells (negative readings) count as zero.
fn clean(v: f64) -> f64 {
    if v.is_finite() && v > 0.0 {
        v
    } else {
        0.0
    }
}

/// Vertical GRF (lab y, summed over plates), N, at `t_s` (marker clock),
/// linear between samples; None without samples.
pub fn resample_vertical_force(f: &ForceRecording, t_s: f64) -> Option<f64> {
    if f.times_s.is_empty() || f.plates.is_empty() {
        return None;
    }
    let crate::recording::Bracket { before: k0, after: k1, weight: w } =
        crate::recording::Bracket::clamped(&f.times_s, t_s);
    let mut sum = 0.0;
    for p in &f.plates {
        let a = p.force_n.get(k0)?[1];
        let b = p.force_n.get(k1)?[1];
        sum += a + w * (b - a);
    }
    sum.is_finite().then_some(sum)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recording::{PressureFormat, PressureGrid, SensorPlacement};

    #[test]
    fn resampling_is_linear_between_frames_and_clamped_outside() {
        let rec = PressureRecording {
            grid: PressureGrid {
                rows: 1,
                cols: 2,
                row_pitch_m: 0.01,
                col_pitch_m: 0.01,
                first_cell: (0, 0),
                active: vec![true; 2],
            },
            times_s: vec![0.0, 0.004, 0.008],
            frames_pa: vec![0.0, 10.0, 100.0, 30.0, 200.0, -1.0],
            peak_pa: None,
            placement: SensorPlacement::FloorPlate,
            side: None,
            format: PressureFormat::PodokinJson,
        };
        let mut out = [0.0; 2];
        assert!(resample_pressure(&rec, 0.001, &mut out));
        assert!((out[0] - 25.0).abs() < 1e-9 && (out[1] - 15.0).abs() < 1e-9);
        assert!(resample_pressure(&rec, 0.006, &mut out));
        // the inactive reading -1 counts as 0
        assert!((out[0] - 150.0).abs() < 1e-9 && (out[1] - 15.0).abs() < 1e-9);
        assert!(resample_pressure(&rec, -1.0, &mut out));
        assert_eq!(out, [0.0, 10.0]);
        assert!(resample_pressure(&rec, 9.0, &mut out));
        assert_eq!(out, [200.0, 0.0]);
        assert!(!resample_pressure(&rec, 0.0, &mut [0.0; 3]));
    }
}
