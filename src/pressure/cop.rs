//! Centre of pressure and contact area of one frame, in the plate's 2-D
//! frame (first axis along rows, second along columns; origin at the outer
//! corner of plate cell (0, 0), see `PressureGrid::cell_centre_m`).

use crate::recording::PressureRecording;

use super::stance::{cell_area_m2, centre_m, clean_pa, frame_slice, is_active};

/// Centre of pressure of frame `frame`, m, in the plate's 2-D frame:
/// `COP = sum(p_i x_i) / sum(p_i)` over active cells, `x_i` the cell centre
/// (`PressureGrid::cell_centre_m`), `p_i` its pressure (negative and
/// non-finite values as 0). The common cell area cancels.
///
/// `None` when the frame carries no load (COP undefined) or does not exist.
pub fn cop_m(rec: &PressureRecording, frame: usize) -> Option<[f64; 2]> {
    let pressures = frame_slice(rec, frame)?;
    let cols = rec.grid.cols;
    if cols == 0 {
        return None;
    }
    let (mut sum_p, mut sum_pr, mut sum_pc) = (0.0, 0.0, 0.0);
    for (i, &p) in pressures.iter().enumerate() {
        let p = clean_pa(p);
        if p == 0.0 || !is_active(rec, i) {
            continue;
        }
        let [x, y] = centre_m(rec, i / cols, i % cols);
        sum_p += p;
        sum_pr += p * x;
        sum_pc += p * y;
    }
    let cop = [sum_pr / sum_p, sum_pc / sum_p];
    (sum_p > 0.0 && cop[0].is_finite() && cop[1].is_finite()).then_some(cop)
}

/// Contact area of frame `frame`, m^2: the number of active cells with a
/// pressure above 0 times the cell area. (The readers already drop values
/// below the plate's own noise threshold; no second threshold is applied.)
/// A missing frame gives 0.
pub fn contact_area_m2(rec: &PressureRecording, frame: usize) -> f64 {
    let Some(pressures) = frame_slice(rec, frame) else {
        return 0.0;
    };
    let loaded = pressures
        .iter()
        .enumerate()
        .filter(|&(i, &p)| clean_pa(p) > 0.0 && is_active(rec, i))
        .count();
    loaded as f64 * cell_area_m2(rec)
}
