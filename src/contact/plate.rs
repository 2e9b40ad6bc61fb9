//! The plate in the lab: its pose (docs/conventions.md "Plate pose") and its
//! cells as points on the ground plane.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::ContactError;
use crate::recording::PressureGrid;

/// Lab up (docs/conventions.md: lab frame = OpenSim's, y up).
pub const LAB_UP: Vector3<f64> = Vector3::new(0.0, 1.0, 0.0);

/// Tolerance on unit length, orthogonality and horizontality of the plate
/// axes: 1e-6 (a pose written with six decimals passes; anything looser is
/// a wrong pose, not rounding).
pub const PLATE_AXIS_TOLERANCE: f64 = 1e-6;

/// The plate's pose in the lab (docs/conventions.md): `origin` is the outer
/// corner of plate cell (0, 0), lab metres; rows grow along `row_axis`,
/// columns along `col_axis`, both unit and horizontal; the surface normal is
/// lab up. JSON: `{"origin": [x, y, z], "row_axis": [..], "col_axis": [..]}`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlatePose {
    /// Outer corner of plate cell (0, 0), lab frame, m.
    pub origin: [f64; 3],
    /// Unit direction in which the row index grows, lab frame.
    pub row_axis: [f64; 3],
    /// Unit direction in which the column index grows, lab frame.
    pub col_axis: [f64; 3],
}

impl Default for PlatePose {
    /// docs/conventions.md default: origin (0, 0, 0), rows along lab x (walking
    /// direction), columns along lab z, surface at lab y = 0.
    fn default() -> Self {
        PlatePose {
            origin: [0.0; 3],
            row_axis: [1.0, 0.0, 0.0],
            col_axis: [0.0, 0.0, 1.0],
        }
    }
}

impl PlatePose {
    /// Checks that the axes are finite, unit, orthogonal and horizontal
    /// (normal = lab up), within [`PLATE_AXIS_TOLERANCE`].
    pub fn validate(&self) -> Result<(), ContactError> {
        let bad = |reason: &str| {
            Err(ContactError::InvalidPlatePose {
                reason: reason.to_string(),
            })
        };
        let all = self
            .origin
            .iter()
            .chain(&self.row_axis)
            .chain(&self.col_axis);
        if all.into_iter().any(|v| !v.is_finite()) {
            return bad("non-finite value");
        }
        let r = Vector3::from(self.row_axis);
        let c = Vector3::from(self.col_axis);
        if (r.norm() - 1.0).abs() > PLATE_AXIS_TOLERANCE {
            return bad("row_axis is not a unit vector");
        }
        if (c.norm() - 1.0).abs() > PLATE_AXIS_TOLERANCE {
            return bad("col_axis is not a unit vector");
        }
        if r.dot(&c).abs() > PLATE_AXIS_TOLERANCE {
            return bad("row_axis and col_axis are not orthogonal");
        }
        if r.dot(&LAB_UP).abs() > PLATE_AXIS_TOLERANCE
            || c.dot(&LAB_UP).abs() > PLATE_AXIS_TOLERANCE
        {
            return bad("row_axis and col_axis must be horizontal (the plate's normal is lab up)");
        }
        Ok(())
    }

    /// Lab position of a point given in plate coordinates: `row_m` along
    /// `row_axis`, `col_m` along `col_axis`, `height_m` along lab up.
    pub fn to_lab(&self, row_m: f64, col_m: f64, height_m: f64) -> Vector3<f64> {
        Vector3::from(self.origin)
            + Vector3::from(self.row_axis) * row_m
            + Vector3::from(self.col_axis) * col_m
            + LAB_UP * height_m
    }
}

/// The plate's cells as points on the ground plane, built once per trial
/// (fields private so they stay consistent with each other).
///
/// A cell is represented by its centre (midpoint rule: the pressure at the
/// centre stands for the cell; the discretisation error this gives is
/// quantified in the force tests). Inactive cells (`PressureGrid::active`
/// false: no sensor there) are never evaluated.
#[derive(Debug, Clone, PartialEq)]
pub struct ContactPlate {
    /// Rows of the grid.
    pub(crate) rows: usize,
    /// Columns of the grid.
    pub(crate) cols: usize,
    /// Row pitch, m.
    pub(crate) row_pitch_m: f64,
    /// Column pitch, m.
    pub(crate) col_pitch_m: f64,
    /// Plate cell of grid cell (0, 0).
    pub(crate) first_cell: (usize, usize),
    /// Cell area, m^2.
    pub(crate) cell_area_m2: f64,
    /// Sensor present, row-major.
    pub(crate) active: Vec<bool>,
    /// The plate pose, validated.
    pub(crate) pose: PlatePose,
    /// Lab position of each cell centre at ground height 0, row-major, m.
    pub(crate) cell_lab_m: Vec<Vector3<f64>>,
}

impl ContactPlate {
    /// Builds the cell points of `grid` placed by `pose`.
    pub fn new(grid: &PressureGrid, pose: PlatePose) -> Result<Self, ContactError> {
        pose.validate()?;
        let n = grid.cell_count();
        if grid.active.len() != n {
            return Err(ContactError::CellCountMismatch {
                what: "grid.active",
                got: grid.active.len(),
                expected: n,
            });
        }
        if !(grid.row_pitch_m > 0.0
            && grid.col_pitch_m > 0.0
            && grid.row_pitch_m.is_finite()
            && grid.col_pitch_m.is_finite())
        {
            return Err(ContactError::InvalidPlatePose {
                reason: "grid pitches must be positive and finite".into(),
            });
        }
        let mut cell_lab_m = Vec::with_capacity(n);
        for row in 0..grid.rows {
            for col in 0..grid.cols {
                let [r, c] = grid.cell_centre_m(row, col);
                cell_lab_m.push(pose.to_lab(r, c, 0.0));
            }
        }
        Ok(ContactPlate {
            rows: grid.rows,
            cols: grid.cols,
            row_pitch_m: grid.row_pitch_m,
            col_pitch_m: grid.col_pitch_m,
            first_cell: grid.first_cell,
            cell_area_m2: grid.cell_area_m2(),
            active: grid.active.clone(),
            pose,
            cell_lab_m,
        })
    }

    /// Number of cells (`rows * cols`).
    pub fn cell_count(&self) -> usize {
        self.rows * self.cols
    }

    /// Sensor present, per cell, row-major.
    pub fn active(&self) -> &[bool] {
        &self.active
    }

    /// Cell area, m^2.
    pub fn cell_area_m2(&self) -> f64 {
        self.cell_area_m2
    }

    /// The plate pose.
    pub fn pose(&self) -> &PlatePose {
        &self.pose
    }

    /// Lab position of cell `cell`'s centre at ground height 0, m.
    pub fn cell_lab_m(&self, cell: usize) -> Option<&Vector3<f64>> {
        self.cell_lab_m.get(cell)
    }

    /// Height of the plate surface along lab up, m (ground height 0).
    pub fn surface_height_m(&self) -> f64 {
        Vector3::from(self.pose.origin).dot(&LAB_UP)
    }

    /// Range of rows (or columns) whose cell centres lie within
    /// `[lo_m, hi_m]` of plate coordinate along that axis; empty if none.
    pub(crate) fn index_range(
        lo_m: f64,
        hi_m: f64,
        pitch_m: f64,
        first: usize,
        count: usize,
    ) -> std::ops::Range<usize> {
        // centre of index i: (first + i + 0.5) * pitch
        let lo = (lo_m / pitch_m - 0.5 - first as f64).ceil();
        let hi = (hi_m / pitch_m - 0.5 - first as f64).floor();
        if !(lo.is_finite() && hi.is_finite()) || hi < 0.0 || lo > (count as f64 - 1.0) || hi < lo {
            return 0..0;
        }
        let lo = lo.max(0.0) as usize;
        let hi = (hi.min(count as f64 - 1.0)) as usize;
        lo..hi + 1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_pose_is_valid_and_maps_cells() {
        let grid = PressureGrid {
            rows: 2,
            cols: 3,
            row_pitch_m: 0.01,
            col_pitch_m: 0.02,
            first_cell: (0, 0),
            active: vec![true; 6],
        };
        let plate = ContactPlate::new(&grid, PlatePose::default()).unwrap();
        let p = plate.cell_lab_m[grid.index(1, 2)];
        assert!((p - Vector3::new(0.015, 0.0, 0.05)).norm() < 1e-15);
    }

    #[test]
    fn tilted_pose_is_rejected() {
        let pose = PlatePose {
            origin: [0.0; 3],
            row_axis: [0.0, 1.0, 0.0],
            col_axis: [0.0, 0.0, 1.0],
        };
        assert!(matches!(
            pose.validate(),
            Err(ContactError::InvalidPlatePose { .. })
        ));
        let pose = PlatePose {
            origin: [f64::NAN, 0.0, 0.0],
            ..PlatePose::default()
        };
        assert!(pose.validate().is_err());
    }

    #[test]
    fn index_range_covers_exactly_the_centres_inside() {
        // centres at 0.5, 1.5, ..., 9.5 (pitch 1, first 0)
        assert_eq!(ContactPlate::index_range(1.2, 3.6, 1.0, 0, 10), 1..4);
        assert_eq!(ContactPlate::index_range(-5.0, 0.4, 1.0, 0, 10), 0..0);
        assert_eq!(ContactPlate::index_range(-5.0, 50.0, 1.0, 0, 10), 0..10);
        assert_eq!(ContactPlate::index_range(12.0, 50.0, 1.0, 0, 10), 0..0);
        // window offset: first 2 -> centres at 2.5, 3.5, ...
        assert_eq!(ContactPlate::index_range(2.0, 3.0, 1.0, 2, 10), 0..1);
    }
}
