//! Per-zone clinical measures over the chosen stance.
//!
//! For each of the ten zones, over its active cells:
//! - peak pressure, Pa: the largest cell pressure over the stance (the peak
//!   image for peak-only recordings);
//! - contact area, m^2: cells loaded at any time in the stance (the zone's
//!   part of the footprint) times the cell area;
//! - contact time, s: number of stance frames in which any zone cell is
//!   loaded, times the recording's mean frame interval;
//! - pressure-time integral, Pa s: the time integral (trapezoid rule on the
//!   frame time stamps) of the zone's peak pressure per frame, the usual
//!   "peak PTI" of plantar-pressure reports;
//! - maximum force, N: the largest per-frame sum of cell pressure times
//!   cell area.
//!
//! Peak-only recordings have no time: contact time, PTI and maximum force
//! are `None` for them.

use serde::{Deserialize, Serialize};

use crate::recording::PressureRecording;

use super::masks::Zone;
use super::stance::{cell_area_m2, clean_pa, frame_slice, is_active};

/// The clinical measures of one zone (module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ZoneMetrics {
    /// Which zone.
    pub zone: Zone,
    /// Number of grid cells labelled with this zone (loaded or not).
    pub cells: usize,
    /// Peak pressure, Pa.
    pub peak_pressure_pa: f64,
    /// Contact area, m^2.
    pub contact_area_m2: f64,
    /// Contact time, s (None without frames).
    pub contact_time_s: Option<f64>,
    /// Pressure-time integral of the zone's peak pressure, Pa s (None without frames).
    pub pressure_time_integral_pa_s: Option<f64>,
    /// Maximum force, N (None without frames).
    pub max_force_n: Option<f64>,
}

/// Zone measures. `frames` is the chosen stance's inclusive frame range
/// (None for peak-only), `peak_pa` the stance's cleaned peak image, `dt_s`
/// the recording's mean frame interval.
pub(crate) fn zone_metrics(
    rec: &PressureRecording,
    zones: &[Option<Zone>],
    peak_pa: &[f64],
    frames: Option<(usize, usize)>,
    dt_s: f64,
) -> Vec<ZoneMetrics> {
    const NZ: usize = Zone::ALL.len();
    let area = cell_area_m2(rec);
    let zone_of = |i: usize| {
        zones
            .get(i)
            .copied()
            .flatten()
            .filter(|_| is_active(rec, i))
    };
    let mut cells = [0usize; NZ];
    let mut loaded_cells = [0usize; NZ];
    let mut peak = [0.0f64; NZ];
    for i in 0..zones.len() {
        if let Some(z) = zone_of(i) {
            let k = z.index();
            cells[k] += 1;
            let p = peak_pa.get(i).copied().map(clean_pa).unwrap_or(0.0);
            if p > 0.0 {
                loaded_cells[k] += 1;
                peak[k] = peak[k].max(p);
            }
        }
    }
    let timed = frames.map(|(start, end)| {
        let mut contact_frames = [0usize; NZ];
        let mut pti = [0.0f64; NZ];
        let mut max_force = [0.0f64; NZ];
        let mut previous: Option<(f64, [f64; NZ])> = None;
        for k in start..=end {
            let Some(pressures) = frame_slice(rec, k) else {
                break;
            };
            let t = rec.times_s.get(k).copied().unwrap_or(0.0);
            let mut zmax = [0.0f64; NZ];
            let mut zforce = [0.0f64; NZ];
            for (i, &p) in pressures.iter().enumerate() {
                let p = clean_pa(p);
                if p > 0.0 {
                    if let Some(z) = zone_of(i) {
                        zmax[z.index()] = zmax[z.index()].max(p);
                        zforce[z.index()] += p * area;
                    }
                }
            }
            for z in 0..NZ {
                if zmax[z] > 0.0 {
                    contact_frames[z] += 1;
                }
                max_force[z] = max_force[z].max(zforce[z]);
            }
            if let Some((t_prev, zmax_prev)) = previous {
                let dt = (t - t_prev).max(0.0);
                for z in 0..NZ {
                    pti[z] += 0.5 * (zmax_prev[z] + zmax[z]) * dt;
                }
            }
            previous = Some((t, zmax));
        }
        (contact_frames, pti, max_force)
    });
    Zone::ALL
        .iter()
        .map(|&zone| {
            let k = zone.index();
            ZoneMetrics {
                zone,
                cells: cells[k],
                peak_pressure_pa: peak[k],
                contact_area_m2: loaded_cells[k] as f64 * area,
                contact_time_s: timed.map(|(cf, _, _)| cf[k] as f64 * dt_s),
                pressure_time_integral_pa_s: timed.map(|(_, pti, _)| pti[k]),
                max_force_n: timed.map(|(_, _, mf)| mf[k]),
            }
        })
        .collect()
}
