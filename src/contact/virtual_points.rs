//! Virtual points from a trial's summed pressure (thesis (5.1), docs/method.md
//! 4.1-4.2), and one ellipsoid fit per region (docs/method.md 4.4).

use std::ops::Range;

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use super::fit::{fit_ellipsoid, FitKind, FitOptions, FitRejection, FittedEllipsoid};
use super::plate::{PlatePose, LAB_UP};
use super::{ContactError, Region, RegionMasks};
use crate::recording::PressureRecording;

/// Options of the virtual point cloud.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VirtualPointOptions {
    /// Depth scale s, m: the most loaded sensor's point lies s below the
    /// plate. Default 0.02 (thesis 5.3.3 and appendix B: 2 cm gave the
    /// smallest mean cost of 2, 2.5 and 3 cm).
    pub depth_scale_m: f64,
    /// A sensor is kept if its force-time integral over stance,
    /// sum_k p_k A_s dt_k, exceeds this, N s. Default 0.01 (docs/method.md 4.2:
    /// the thesis' "summed force above 5 N" at 500 Hz, rate-free).
    pub min_impulse_n_s: f64,
    /// Depth normalised per region (each region's most loaded kept sensor
    /// lies s below the plate) instead of over the whole footprint
    /// (docs/method.md 4.2); default false. With the trial-wide maximum, a
    /// region that carries less summed load than the most loaded one (the
    /// arch always, the heel when the forefoot dominates) gets a cloud a
    /// few millimetres deep, and its quadric a 1-2 mm thick "pancake".
    #[serde(default)]
    pub per_region_depth: bool,
}

impl Default for VirtualPointOptions {
    fn default() -> Self {
        VirtualPointOptions {
            depth_scale_m: 0.02,
            min_impulse_n_s: 0.01,
            per_region_depth: false,
        }
    }
}

/// One virtual point: a kept sensor, placed `s * pp_norm` below the plate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VirtualPoint {
    /// Cell index, row-major.
    pub cell: usize,
    /// Its region.
    pub region: Region,
    /// Summed pressure normalised to the maximum over all sensors (5.1), 0..1.
    pub pp_norm: f64,
    /// Position in the lab, m (sensor centre, lowered along lab up by
    /// s * pp_norm / max(pp_norm)).
    pub lab_m: Vector3<f64>,
}

/// The virtual point cloud of a trial.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VirtualPointCloud {
    /// Kept points in a region, in cell order.
    pub points: Vec<VirtualPoint>,
    /// pp_norm per cell (5.1), row-major.
    pub pp_norm: Vec<f64>,
    /// Force-time integral per cell over stance, N s.
    pub impulse_n_s: Vec<f64>,
    /// Cells above the impulse cut but outside every region mask.
    pub unassigned_loaded_cells: usize,
}

impl VirtualPointCloud {
    /// The points of one region, lab positions.
    pub fn region_points(&self, region: Region) -> Vec<Vector3<f64>> {
        self.points
            .iter()
            .filter(|p| p.region == region)
            .map(|p| p.lab_m)
            .collect()
    }
}

/// Builds the virtual points of the stance frames `stance` of `recording`.
///
/// pp_norm = sum_k p_k / max_cells(sum_k p_k) (5.1) over the stance frames;
/// a kept sensor's point has height -s * pp_norm / max(pp_norm) on the
/// plate placed by `plate_pose`. dt_k is the interval to the next frame
/// (the last frame reuses the previous interval; a one-frame stance has no
/// rate and uses dt = 0, keeping no point).
pub fn build_virtual_points(
    recording: &PressureRecording,
    stance: Range<usize>,
    masks: &RegionMasks,
    plate_pose: &PlatePose,
    options: &VirtualPointOptions,
) -> Result<VirtualPointCloud, ContactError> {
    plate_pose.validate()?;
    let grid = &recording.grid;
    let n = grid.cell_count();
    let frames = recording.frame_count();
    if stance.start >= stance.end || stance.end > frames || recording.frames_pa.len() != frames * n
    {
        return Err(ContactError::InvalidStance {
            start: stance.start,
            end: stance.end,
            frames,
        });
    }
    if masks.region_of_cell.len() != n {
        return Err(ContactError::CellCountMismatch {
            what: "region masks",
            got: masks.region_of_cell.len(),
            expected: n,
        });
    }
    let mut summed = vec![0.0; n];
    let mut impulse = vec![0.0; n];
    let area = grid.cell_area_m2();
    let t = &recording.times_s;
    for k in stance.clone() {
        let dt = match (
            t.get(k),
            t.get(k + 1),
            k.checked_sub(1).and_then(|j| t.get(j)),
        ) {
            (Some(a), Some(b), _) => b - a,
            (Some(a), None, Some(p)) => a - p,
            _ => 0.0,
        };
        let dt = if dt.is_finite() && dt > 0.0 { dt } else { 0.0 };
        for (c, &p) in recording.frame(k).iter().enumerate() {
            let p = if p.is_finite() && p > 0.0 { p } else { 0.0 };
            summed[c] += p;
            impulse[c] += p * area * dt;
        }
    }
    let max = summed.iter().cloned().fold(0.0, f64::max);
    if !(max > 0.0) {
        return Err(ContactError::NoPressure);
    }
    let pp_norm: Vec<f64> = summed.iter().map(|s| s / max).collect();
    let pp_max = pp_norm.iter().cloned().fold(0.0, f64::max);
    let mut points = Vec::new();
    let mut unassigned = 0;
    // the depth's normaliser: the largest kept pp_norm, of the whole
    // footprint or of each region
    let kept = |c: usize| {
        impulse[c] > options.min_impulse_n_s && grid.active.get(c).copied().unwrap_or(false)
    };
    let mut region_max = [0.0f64; Region::ALL.len()];
    for c in 0..n {
        if let (true, Some(r)) = (kept(c), masks.region_of_cell[c]) {
            let i = Region::ALL.iter().position(|x| *x == r).unwrap_or(0);
            region_max[i] = region_max[i].max(pp_norm[c]);
        }
    }
    for row in 0..grid.rows {
        for col in 0..grid.cols {
            let c = grid.index(row, col);
            if impulse[c] <= options.min_impulse_n_s
                || !grid.active.get(c).copied().unwrap_or(false)
            {
                continue;
            }
            let Some(region) = masks.region_of_cell[c] else {
                unassigned += 1;
                continue;
            };
            let [r, cc] = grid.cell_centre_m(row, col);
            let norm = if options.per_region_depth {
                region_max[Region::ALL.iter().position(|x| *x == region).unwrap_or(0)]
            } else {
                pp_max
            };
            let depth = options.depth_scale_m * pp_norm[c] / norm;
            points.push(VirtualPoint {
                cell: c,
                region,
                pp_norm: pp_norm[c],
                lab_m: plate_pose.to_lab(r, cc, -depth),
            });
        }
    }
    Ok(VirtualPointCloud {
        points,
        pp_norm,
        impulse_n_s: impulse,
        unassigned_loaded_cells: unassigned,
    })
}

/// What the fit did for one region.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RegionFitReport {
    /// The region.
    pub region: Region,
    /// Virtual points in it.
    pub points: usize,
    /// The accepted fit, if any (its `kind` says which fit was used).
    pub fit: Option<FittedEllipsoid>,
    /// Fits tried and rejected before it, with the reason.
    pub rejected: Vec<(FitKind, FitRejection)>,
}

/// Fits one ellipsoid per region (points trimmed by
/// `options.min_region_pp_fraction`); the axis-aligned fallback uses the
/// plate's axes (row axis, lab up, column axis).
pub fn fit_regions(
    cloud: &VirtualPointCloud,
    plate_pose: &PlatePose,
    options: &FitOptions,
) -> Vec<RegionFitReport> {
    let frame = Matrix3::from_columns(&[
        Vector3::from(plate_pose.row_axis),
        LAB_UP,
        Vector3::from(plate_pose.col_axis),
    ]);
    Region::ALL
        .iter()
        .map(|&region| {
            let top = cloud
                .points
                .iter()
                .filter(|p| p.region == region)
                .map(|p| p.pp_norm)
                .fold(0.0, f64::max);
            let cut = options.min_region_pp_fraction * top;
            let pts: Vec<Vector3<f64>> = cloud
                .points
                .iter()
                .filter(|p| p.region == region && p.pp_norm >= cut)
                .map(|p| p.lab_m)
                .collect();
            match fit_ellipsoid(&pts, &frame, options) {
                Ok((fit, rejected)) => RegionFitReport {
                    region,
                    points: pts.len(),
                    fit: Some(fit),
                    rejected,
                },
                Err(rejected) => RegionFitReport {
                    region,
                    points: pts.len(),
                    fit: None,
                    rejected,
                },
            }
        })
        .collect()
}
