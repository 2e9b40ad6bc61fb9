//! Footprint, foot axis, foot length and width, from a peak image.
//!
//! The footprint is every active cell whose peak pressure over the chosen
//! stance is above 0 (all blobs kept: toes often print apart from the
//! forefoot). The foot axis is the principal (long) axis of those cells'
//! area: the eigenvector of the largest eigenvalue of their second-moment
//! matrix, each cell counted as a uniform rectangle (centre term plus its
//! own `pitch^2 / 12`). Pressure does not weight it, so a high heel peak
//! does not tilt it.
//!
//! Heel-to-toe direction, in order of preference (which plate direction is
//! "forward" is not known a priori):
//! 1. early stance: the force-weighted mean centre of pressure over the
//!    first 20 % of stance lies on the heel side of the centroid (heel
//!    strike) -- used when it lies more than 5 % of the foot's length from
//!    the centroid. Wrong for forefoot strikers; peak-only files lack it.
//! 2. shape: the forefoot is wider than the heel's rounded outline (heel
//!    width is about two thirds of ball width): the end whose outer 35 % of
//!    length spans more than 1.05 times the other end's width is the toes'.
//! 3. otherwise undetermined: the axis is oriented so that its larger
//!    component is positive, and this is reported.
//!
//! Medial side, in order of preference:
//! 1. midfoot contact: the loaded cells under the midfoot (35-55 % of the
//!    footprint's length from the heel end) lie on the lateral side of the
//!    line joining the heel (0-25 %) and forefoot (60-80 %) centroids (the
//!    medial longitudinal arch is off the ground; even flat feet load the
//!    lateral border first). Used when the midfoot centroid is off that
//!    line by more than 10 % of the foot's width. Extremely flat or
//!    high-arched prints (no midfoot contact) leave it to rule 2.
//! 2. grid convention and the trial's side: seen from above, a floor
//!    plate's second axis (columns) points 90 degrees clockwise from its
//!    first (rows), as in the default plate pose of docs/conventions.md (rows
//!    forward, columns to the right); an in-shoe grid is printed as seen
//!    from above with columns 90 degrees counter-clockwise from rows
//!    (Tekscan's layout: in FrasP01L/R.asf the midfoot contact lies at
//!    low columns for the left foot and at high ones for the right). A
//!    right foot's medial side is left of the heel-to-toe direction, a left
//!    foot's right of it.
//!
//! When rule 1 decides and disagrees with rule 2, the grid is mirrored
//! relative to the convention or the trial's side is wrong: the analysis
//! keeps rule 1's answer and reports the disagreement.

use serde::{Deserialize, Serialize};

use crate::recording::{PressureRecording, SensorPlacement, Side};

use super::stance::{cell_area_m2, centre_m, is_active};

/// How the heel-to-toe direction of the foot axis was decided.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AxisDirectionSource {
    /// Early-stance centre of pressure on the heel side.
    EarlyStanceCop,
    /// The wider end of the footprint taken as the forefoot.
    ForefootWiderThanHeel,
    /// Neither criterion decided; the axis' larger component points forward.
    Undetermined,
}

/// How the medial side was decided (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MedialSource {
    /// The midfoot contact lies laterally.
    MidfootContact,
    /// The grid's orientation convention and the trial's side.
    GridConvention,
}

/// The foot's long axis in the plate's 2-D frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FootAxis {
    /// Unit vector from heel to toes, plate 2-D frame.
    pub heel_to_toe: [f64; 2],
    /// Unit vector from the lateral to the medial border (perpendicular to
    /// `heel_to_toe`; which side depends on the foot, see the module docs).
    pub lateral_to_medial: [f64; 2],
    /// The posterior end of the footprint on the axis line, m, plate frame:
    /// the origin of the foot coordinates.
    pub heel_end_m: [f64; 2],
    /// The anterior end of the footprint on the axis line, m, plate frame.
    pub toe_end_m: [f64; 2],
    /// How the heel-to-toe sense was decided.
    pub direction_source: AxisDirectionSource,
    /// How the medial side was decided.
    pub medial_source: MedialSource,
    /// Whether the medial side the data shows agrees with the grid
    /// convention and the trial's side; None when the data did not decide.
    pub medial_agrees_with_side: Option<bool>,
}

/// The footprint of the chosen stance, from its peak image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Footprint {
    /// Loaded cells, `[row, col]` of the grid (not the plate: add
    /// `first_cell` for plate cells), row-major order.
    pub cells: Vec<[usize; 2]>,
    /// Their area, m^2 (cell count times cell area).
    pub area_m2: f64,
    /// Centroid of the loaded cells' area, m, plate frame.
    pub centroid_m: [f64; 2],
    /// The foot's long axis.
    pub axis: FootAxis,
    /// Foot length, m: extent of the footprint along the axis.
    pub length_m: f64,
    /// Foot width, m: extent across the axis.
    pub width_m: f64,
    /// Convex hull of the loaded cells' centres, m, plate frame,
    /// counter-clockwise in (row, col) coordinates; fewer than 3 points when
    /// the cells are collinear.
    pub hull_m: Vec<[f64; 2]>,
}

impl Footprint {
    /// Foot coordinates of a plate point, m: `[along, across]`, `along`
    /// measured from the heel end towards the toes, `across` from the axis
    /// line, positive towards the medial border.
    pub fn foot_coords(&self, point_m: [f64; 2]) -> [f64; 2] {
        let d = [
            point_m[0] - self.axis.heel_end_m[0],
            point_m[1] - self.axis.heel_end_m[1],
        ];
        [
            dot(d, self.axis.heel_to_toe),
            dot(d, self.axis.lateral_to_medial),
        ]
    }

    /// Whether a plate point lies inside (or on) the convex hull of the
    /// loaded cells' centres. Always false for a hull of < 3 points.
    pub fn hull_contains(&self, point_m: [f64; 2]) -> bool {
        let h = &self.hull_m;
        if h.len() < 3 {
            return false;
        }
        // Tolerance: a tiny fraction of the hull's size, so that cell
        // centres on an edge count as inside despite rounding.
        let scale = self.length_m.max(self.width_m).max(f64::MIN_POSITIVE);
        let tol = 1e-9 * scale * scale;
        (0..h.len()).all(|i| {
            let a = h[i];
            let b = h[(i + 1) % h.len()];
            cross(
                [b[0] - a[0], b[1] - a[1]],
                [point_m[0] - a[0], point_m[1] - a[1]],
            ) >= -tol
        })
    }
}

#[inline]
pub(crate) fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

#[inline]
fn cross(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

/// Half the extent of one cell along unit direction `dir`, m:
/// `0.5 (row_pitch dir_0^2 + col_pitch dir_1^2)`. Exact for a foot aligned
/// with the grid; for square cells it is half the pitch at any angle (the
/// side of a square of the same area), so a rotated footprint is not
/// lengthened by its cells' corners.
pub(crate) fn half_extent_m(rec: &PressureRecording, dir: [f64; 2]) -> f64 {
    0.5 * (rec.grid.row_pitch_m * dir[0] * dir[0] + rec.grid.col_pitch_m * dir[1] * dir[1])
}

/// Andrew's monotone chain; returns the hull counter-clockwise without
/// collinear points.
fn convex_hull(mut points: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    points.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    points.dedup();
    if points.len() < 3 {
        return points;
    }
    let turn = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        cross([a[0] - o[0], a[1] - o[1]], [b[0] - o[0], b[1] - o[1]])
    };
    let mut hull: Vec<[f64; 2]> = Vec::with_capacity(2 * points.len());
    for &p in points.iter().chain(points.iter().rev().skip(1)) {
        // Lower hull on the way up, upper hull on the way back.
        while hull.len() >= 2 && turn(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0 {
            hull.pop();
        }
        hull.push(p);
    }
    hull.pop();
    hull
}

/// Build the footprint from a peak image (Pa, one value per grid cell,
/// already cleaned), an optional early-stance centre of pressure (m, plate
/// frame) and the foot's side. `None` when no active cell is loaded.
pub(crate) fn footprint(
    rec: &PressureRecording,
    peak_pa: &[f64],
    early_cop_m: Option<[f64; 2]>,
    side: Side,
) -> Option<Footprint> {
    let cols = rec.grid.cols;
    if cols == 0 {
        return None;
    }
    let mut cells = Vec::new();
    let mut centres = Vec::new();
    for (i, &p) in peak_pa.iter().enumerate() {
        if p > 0.0 && is_active(rec, i) {
            let (r, c) = (i / cols, i % cols);
            cells.push([r, c]);
            centres.push(centre_m(rec, r, c));
        }
    }
    if centres.is_empty() {
        return None;
    }
    let n = centres.len() as f64;
    let centroid = [
        centres.iter().map(|x| x[0]).sum::<f64>() / n,
        centres.iter().map(|x| x[1]).sum::<f64>() / n,
    ];
    // Second moments of the cells' area about the centroid; each cell adds
    // its own pitch^2/12 so a single row of cells still has a width.
    let (pr, pc) = (rec.grid.row_pitch_m, rec.grid.col_pitch_m);
    let (mut sxx, mut sxy, mut syy) = (pr * pr / 12.0, 0.0, pc * pc / 12.0);
    for x in &centres {
        let (dx, dy) = (x[0] - centroid[0], x[1] - centroid[1]);
        sxx += dx * dx / n;
        sxy += dx * dy / n;
        syy += dy * dy / n;
    }
    let theta = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let long_axis = if theta.is_finite() {
        [theta.cos(), theta.sin()]
    } else {
        [1.0, 0.0]
    };

    let (sign, direction_source) = heel_to_toe_sense(&centres, centroid, long_axis, early_cop_m);
    let heel_to_toe = [sign * long_axis[0], sign * long_axis[1]];
    // Right of heel_to_toe seen from above by the grid convention (module
    // docs): (-d1, d0) on a floor plate, (d1, -d0) in-shoe.
    let right = match rec.placement {
        SensorPlacement::FloorPlate => [-heel_to_toe[1], heel_to_toe[0]],
        SensorPlacement::InShoe => [heel_to_toe[1], -heel_to_toe[0]],
    };
    let by_convention = match side {
        Side::R => [-right[0], -right[1]],
        Side::L => right,
    };
    let (lateral_to_medial, medial_source, medial_agrees_with_side) =
        match medial_from_midfoot(&centres, centroid, heel_to_toe, by_convention) {
            Some(agrees) => {
                let m = if agrees {
                    by_convention
                } else {
                    [-by_convention[0], -by_convention[1]]
                };
                (m, MedialSource::MidfootContact, Some(agrees))
            }
            None => (by_convention, MedialSource::GridConvention, None),
        };

    let (mut u_min, mut u_max, mut v_min, mut v_max) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for x in &centres {
        let d = [x[0] - centroid[0], x[1] - centroid[1]];
        let (u, v) = (dot(d, heel_to_toe), dot(d, lateral_to_medial));
        u_min = u_min.min(u);
        u_max = u_max.max(u);
        v_min = v_min.min(v);
        v_max = v_max.max(v);
    }
    let h_along = half_extent_m(rec, heel_to_toe);
    let h_across = half_extent_m(rec, lateral_to_medial);
    let (u_heel, u_toe) = (u_min - h_along, u_max + h_along);
    let at = |u: f64| {
        [
            centroid[0] + u * heel_to_toe[0],
            centroid[1] + u * heel_to_toe[1],
        ]
    };
    let area_m2 = cells.len() as f64 * cell_area_m2(rec);
    Some(Footprint {
        cells,
        area_m2,
        centroid_m: centroid,
        axis: FootAxis {
            heel_to_toe,
            lateral_to_medial,
            heel_end_m: at(u_heel),
            toe_end_m: at(u_toe),
            direction_source,
            medial_source,
            medial_agrees_with_side,
        },
        length_m: u_toe - u_heel,
        width_m: v_max - v_min + 2.0 * h_across,
        hull_m: convex_hull(centres),
    })
}

/// Whether the midfoot contact lies on the lateral side of `medial` (i.e.
/// `medial` is right), or None when it does not decide (module docs).
fn medial_from_midfoot(
    centres: &[[f64; 2]],
    centroid: [f64; 2],
    heel_to_toe: [f64; 2],
    medial: [f64; 2],
) -> Option<bool> {
    let coords = |x: [f64; 2]| {
        let d = [x[0] - centroid[0], x[1] - centroid[1]];
        (dot(d, heel_to_toe), dot(d, medial))
    };
    let (mut u_min, mut u_max, mut v_min, mut v_max) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for &x in centres {
        let (u, v) = coords(x);
        (u_min, u_max, v_min, v_max) = (u_min.min(u), u_max.max(u), v_min.min(v), v_max.max(v));
    }
    let (span, width) = (u_max - u_min, v_max - v_min);
    if !(span > 0.0 && width > 0.0) {
        return None;
    }
    // Mean `medial` coordinate of the cells between two length fractions.
    let band = |from: f64, to: f64| {
        let (mut sum, mut n) = (0.0, 0usize);
        for &x in centres {
            let (u, v) = coords(x);
            let s = (u - u_min) / span;
            if s >= from && s < to {
                sum += v;
                n += 1;
            }
        }
        (n >= 3).then(|| sum / n as f64)
    };
    let (heel, midfoot, forefoot) = (band(0.0, 0.25)?, band(0.35, 0.55)?, band(0.60, 0.80)?);
    let offset = midfoot - 0.5 * (heel + forefoot);
    // Midfoot contact towards -medial means `medial` is right.
    (offset.abs() > 0.10 * width).then_some(offset < 0.0)
}

/// +1 if `long_axis` already points heel to toe, -1 if reversed (module docs).
fn heel_to_toe_sense(
    centres: &[[f64; 2]],
    centroid: [f64; 2],
    long_axis: [f64; 2],
    early_cop_m: Option<[f64; 2]>,
) -> (f64, AxisDirectionSource) {
    let along = |x: [f64; 2]| dot([x[0] - centroid[0], x[1] - centroid[1]], long_axis);
    let across = |x: [f64; 2]| cross(long_axis, [x[0] - centroid[0], x[1] - centroid[1]]);
    let (mut u_min, mut u_max) = (f64::INFINITY, f64::NEG_INFINITY);
    for &x in centres {
        u_min = u_min.min(along(x));
        u_max = u_max.max(along(x));
    }
    let span = u_max - u_min;
    if let Some(cop) = early_cop_m {
        let u0 = along(cop);
        if span > 0.0 && u0.abs() > 0.05 * span {
            return (
                if u0 < 0.0 { 1.0 } else { -1.0 },
                AxisDirectionSource::EarlyStanceCop,
            );
        }
    }
    if span > 0.0 {
        let width_where = |keep: &dyn Fn(f64) -> bool| {
            let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
            for &x in centres {
                if keep(along(x)) {
                    lo = lo.min(across(x));
                    hi = hi.max(across(x));
                }
            }
            if hi >= lo {
                hi - lo
            } else {
                0.0
            }
        };
        let low_end = width_where(&|u| u < u_min + 0.35 * span);
        let high_end = width_where(&|u| u > u_max - 0.35 * span);
        if high_end > 1.05 * low_end && high_end > 0.0 {
            return (1.0, AxisDirectionSource::ForefootWiderThanHeel);
        }
        if low_end > 1.05 * high_end && low_end > 0.0 {
            return (-1.0, AxisDirectionSource::ForefootWiderThanHeel);
        }
    }
    let larger_positive = if long_axis[0].abs() >= long_axis[1].abs() {
        long_axis[0]
    } else {
        long_axis[1]
    };
    (
        if larger_positive < 0.0 { -1.0 } else { 1.0 },
        AxisDirectionSource::Undetermined,
    )
}
