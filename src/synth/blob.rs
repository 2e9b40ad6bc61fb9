//! A minimal pressure recording for service tests and benchmarks: a
//! pressure blob moving heel to toe, nothing like a foot's sole (use
//! [`super::write_trial`] for synthetic trials with known truth). Each step
//! lasts 1 s at 100 Hz; the blob loads frames 10..70 of each step (0.6 s of
//! stance) with a 250 kPa paraboloid 1/4 of the rows long and 2/5 of the
//! columns wide, so stance detection has unloaded edges to find.

use crate::formats::{write_footscan_apd, ApdWriteError};
use crate::recording::{PressureFormat, PressureGrid, PressureRecording, SensorPlacement, Side};

/// A footscan APD of `steps` such steps on a `rows` x `cols` grid of
/// 7.62 x 5.08 mm cells (the RSscan pitch, docs/method.md 2).
pub fn blob_walk_apd(rows: usize, cols: usize, steps: usize) -> Result<Vec<u8>, ApdWriteError> {
    let frames = steps * 100;
    let mut frames_pa = vec![0.0; rows * cols * frames];
    for k in 0..frames {
        let phase = k % 100;
        if !(10..70).contains(&phase) {
            continue;
        }
        let s = (phase - 10) as f64 / 60.0;
        let centre_row = rows as f64 * (0.15 + 0.65 * s);
        for r in 0..rows {
            for c in 0..cols {
                let dr = (r as f64 - centre_row) / (rows as f64 / 8.0);
                let dc = (c as f64 - (cols as f64 - 1.0) / 2.0) / (cols as f64 / 5.0);
                let d2 = dr * dr + dc * dc;
                if d2 < 1.0 {
                    frames_pa[(k * rows + r) * cols + c] = 250_000.0 * (1.0 - d2);
                }
            }
        }
    }
    let rec = PressureRecording {
        grid: PressureGrid { rows, cols, row_pitch_m: 0.00762, col_pitch_m: 0.00508, first_cell: (0, 0), active: vec![true; rows * cols] },
        times_s: (0..frames).map(|k| k as f64 * 0.01).collect(),
        frames_pa,
        peak_pa: None,
        placement: SensorPlacement::FloorPlate,
        side: Some(Side::R),
        format: PressureFormat::FootscanApd,
    };
    let mut out = Vec::new();
    write_footscan_apd(&rec, &mut out)?;
    Ok(out)
}
