//! Several ellipsoids per region, one per pad the summed pressure shows
//! (our addition where docs/method.md 4.4 fits one ellipsoid per region).
//!
//! Why: a sole is not four smooth bumps. The forefoot carries the first
//! metatarsal head apart from the lesser heads, the toes carry the hallux
//! apart from the lesser toes, and a flat foot's midfoot touches medially
//! and laterally. One ellipsoid per region cannot make those patterns, and
//! the estimator then turns the joints to make up for it (on synthetic
//! trials, with the contact model fitted at the true poses, PiGe still
//! missed midtarsal AP by ~10 deg RMS: docs/accuracy.md).
//!
//! Method: per region, the summed pressure pp_norm of the kept virtual
//! points is smoothed (mean over the points within
//! [`PadOptions::smoothing_radius_m`] in the plate plane); a point is a pad
//! peak when its smoothed value is the largest within
//! [`PadOptions::separation_m`] and at least
//! [`PadOptions::min_peak_fraction`] of the region's largest. The highest
//! peaks (at most [`PadOptions::max_pads`] for the region) keep the
//! region's points nearest them (plate plane), and each such group is
//! fitted as docs/method.md 4.4 fits a region ([`fit_ellipsoid`], with its
//! fallbacks). A group whose fit fails is merged into the region's single
//! fit; a region with one peak is fitted as before.
//!
//! Known limits: nearest-peak groups split overlapping pads along a
//! straight line; the grouping uses the summed pressure of the whole
//! stance, so pads that are loaded at different times but overlap on the
//! footprint count as one.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use super::fit::{fit_ellipsoid, FitOptions};
use super::plate::{PlatePose, LAB_UP};
use super::virtual_points::{RegionFitReport, VirtualPointCloud};
use super::Region;

/// Options of the pad split.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PadOptions {
    /// Most pads per region, in [`Region::ALL`] order (calcaneus, midfoot,
    /// forefoot, toes); default 1, 2, 3, 2: one heel pad; lateral and
    /// (flat foot) medial midfoot; first, central and lateral metatarsal
    /// heads; hallux and lesser toes (the pads of a barefoot footprint,
    /// Cavanagh PR, Rodgers MM (1987) J Biomech 20(5):547-551).
    pub max_pads: [usize; 4],
    /// Smallest distance between two pad peaks, m; default 0.02 (the
    /// spacing of neighbouring metatarsal heads, ~2 cm).
    pub separation_m: f64,
    /// A peak's smoothed pp_norm must be at least this fraction of the
    /// region's largest; default 0.3 (lower bumps are the tails of a pad).
    pub min_peak_fraction: f64,
    /// Radius of the smoothing of pp_norm before the peak search, m;
    /// default 0.005 (about one sensor pitch on each side, so that sensor
    /// noise makes no peaks).
    pub smoothing_radius_m: f64,
    /// A pad needs at least this many points; default 6 (the sphere
    /// fallback's minimum, [`FitOptions::min_points_sphere`]).
    pub min_points: usize,
}

impl Default for PadOptions {
    fn default() -> Self {
        PadOptions {
            max_pads: [1, 2, 3, 2],
            separation_m: 0.02,
            min_peak_fraction: 0.3,
            smoothing_radius_m: 0.005,
            min_points: 6,
        }
    }
}

/// The pads of each region as fits (several reports per region where the
/// pressure shows several pads; see the module docs). `single` are the
/// one-per-region fits of [`super::fit_regions`], used for regions with
/// one pad and where a pad's fit fails.
pub fn fit_region_pads(
    cloud: &VirtualPointCloud,
    plate_pose: &PlatePose,
    fit_options: &FitOptions,
    options: &PadOptions,
    single: &[RegionFitReport],
) -> Vec<RegionFitReport> {
    let frame = Matrix3::from_columns(&[
        Vector3::from(plate_pose.row_axis),
        LAB_UP,
        Vector3::from(plate_pose.col_axis),
    ]);
    let plane = |v: &Vector3<f64>| v - LAB_UP * LAB_UP.dot(v);
    let mut out = Vec::new();
    for (ri, &region) in Region::ALL.iter().enumerate() {
        let single_fit = single.iter().filter(|r| r.region == region);
        let pts: Vec<(Vector3<f64>, f64)> = cloud
            .points
            .iter()
            .filter(|p| p.region == region)
            .map(|p| (plane(&p.lab_m), p.pp_norm))
            .collect();
        let peaks = pad_peaks(
            &pts,
            options,
            options.max_pads.get(ri).copied().unwrap_or(1),
        );
        if peaks.len() < 2 {
            out.extend(single_fit.cloned());
            continue;
        }
        // nearest peak in the plate plane
        let mut groups: Vec<Vec<Vector3<f64>>> = vec![Vec::new(); peaks.len()];
        for (p, full) in pts
            .iter()
            .zip(cloud.points.iter().filter(|p| p.region == region))
        {
            let g = (0..peaks.len())
                .min_by(|&a, &b| {
                    (p.0 - pts[peaks[a]].0)
                        .norm_squared()
                        .total_cmp(&(p.0 - pts[peaks[b]].0).norm_squared())
                })
                .unwrap_or(0);
            groups[g].push(full.lab_m);
        }
        let mut reports = Vec::with_capacity(groups.len());
        for g in &groups {
            if g.len() < options.min_points {
                reports.clear();
                break;
            }
            match fit_ellipsoid(g, &frame, fit_options) {
                Ok((fit, rejected)) => reports.push(RegionFitReport {
                    region,
                    points: g.len(),
                    fit: Some(fit),
                    rejected,
                }),
                Err(_) => {
                    reports.clear();
                    break;
                }
            }
        }
        if reports.is_empty() {
            out.extend(single_fit.cloned());
        } else {
            out.extend(reports);
        }
    }
    out
}

/// Indices into `pts` (plate-plane position, pp_norm) of the pad peaks,
/// highest first, at most `max`.
fn pad_peaks(pts: &[(Vector3<f64>, f64)], options: &PadOptions, max: usize) -> Vec<usize> {
    if pts.is_empty() || max == 0 {
        return Vec::new();
    }
    let r2 = options.smoothing_radius_m.powi(2);
    let smooth: Vec<f64> = pts
        .iter()
        .map(|(x, _)| {
            let (mut s, mut n) = (0.0, 0usize);
            for (y, v) in pts {
                if (x - y).norm_squared() <= r2 {
                    s += v;
                    n += 1;
                }
            }
            s / n.max(1) as f64
        })
        .collect();
    let top = smooth.iter().cloned().fold(0.0, f64::max);
    let sep2 = options.separation_m.powi(2);
    let mut candidates: Vec<usize> = (0..pts.len())
        .filter(|&i| smooth[i] >= options.min_peak_fraction * top)
        .filter(|&i| {
            pts.iter()
                .zip(&smooth)
                .all(|((y, _), &s)| (pts[i].0 - y).norm_squared() > sep2 || s <= smooth[i])
        })
        .collect();
    candidates.sort_by(|&a, &b| smooth[b].total_cmp(&smooth[a]).then(a.cmp(&b)));
    let mut peaks: Vec<usize> = Vec::new();
    for i in candidates {
        if peaks.len() >= max {
            break;
        }
        if peaks
            .iter()
            .all(|&j| (pts[i].0 - pts[j].0).norm_squared() > sep2)
        {
            peaks.push(i);
        }
    }
    peaks
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::contact::virtual_points::{fit_regions, VirtualPoint};

    /// A forefoot cloud on a 5 mm grid: the sum of Gaussian bumps
    /// (centre x, z in m, width m), depth 2 cm x pp_norm as docs/method.md 4.2.
    fn cloud(bumps: &[(f64, f64, f64)]) -> VirtualPointCloud {
        let mut points = Vec::new();
        let mut pp = Vec::new();
        for i in 0..30 {
            for j in 0..30 {
                let (x, z) = (i as f64 * 0.005, j as f64 * 0.005 - 0.075);
                let v: f64 = bumps
                    .iter()
                    .map(|(cx, cz, w)| {
                        (-((x - cx).powi(2) + (z - cz).powi(2)) / (2.0 * w * w)).exp()
                    })
                    .sum();
                pp.push(v);
                points.push((points.len(), x, z, v));
            }
        }
        let max = pp.iter().cloned().fold(0.0, f64::max);
        VirtualPointCloud {
            points: points
                .into_iter()
                .filter(|p| p.3 / max > 0.05)
                .map(|(cell, x, z, v)| VirtualPoint {
                    cell,
                    region: Region::Forefoot,
                    pp_norm: v / max,
                    lab_m: Vector3::new(x, -0.02 * v / max, z),
                })
                .collect(),
            pp_norm: pp.iter().map(|v| v / max).collect(),
            impulse_n_s: vec![1.0; pp.len()],
            unassigned_loaded_cells: 0,
        }
    }

    fn forefoot_fits(c: &VirtualPointCloud, options: &PadOptions) -> Vec<RegionFitReport> {
        let pose = PlatePose::default();
        let fit = FitOptions::default();
        let single = fit_regions(c, &pose, &fit);
        fit_region_pads(c, &pose, &fit, options, &single)
            .into_iter()
            .filter(|r| r.region == Region::Forefoot)
            .collect()
    }

    #[test]
    fn two_separate_bumps_give_two_pads_each_over_its_bump() {
        let c = cloud(&[(0.07, -0.03, 0.008), (0.07, 0.03, 0.008)]);
        let fits = forefoot_fits(&c, &PadOptions::default());
        assert_eq!(fits.len(), 2, "{fits:?}");
        let mut z: Vec<f64> = fits
            .iter()
            .map(|r| r.fit.as_ref().unwrap().centre_m.z)
            .collect();
        z.sort_by(f64::total_cmp);
        // each pad's centre lies over its own bump (within a grid pitch)
        assert!(
            (z[0] + 0.03).abs() < 0.005 && (z[1] - 0.03).abs() < 0.005,
            "{z:?}"
        );
        let points: usize = fits.iter().map(|r| r.points).sum();
        assert_eq!(points, c.points.len(), "every point in one pad");
    }

    #[test]
    fn one_bump_or_one_allowed_pad_keeps_the_region_fit() {
        let one = cloud(&[(0.07, 0.0, 0.01)]);
        assert_eq!(forefoot_fits(&one, &PadOptions::default()).len(), 1);
        let two = cloud(&[(0.07, -0.03, 0.008), (0.07, 0.03, 0.008)]);
        let single_only = PadOptions {
            max_pads: [1, 1, 1, 1],
            ..PadOptions::default()
        };
        let fits = forefoot_fits(&two, &single_only);
        assert_eq!(fits.len(), 1);
        assert_eq!(fits[0].points, two.points.len());
    }

    #[test]
    fn bumps_closer_than_the_separation_or_too_low_are_one_pad() {
        // 1.5 cm apart, below the 2 cm separation
        let close = cloud(&[(0.07, -0.0075, 0.006), (0.07, 0.0075, 0.006)]);
        assert_eq!(forefoot_fits(&close, &PadOptions::default()).len(), 1);
        // a second bump at 20 % of the first, below min_peak_fraction 0.3
        let c = cloud(&[(0.07, -0.03, 0.008)]);
        let mut low = c.clone();
        for p in &mut low.points {
            let w = 0.2
                * (-((p.lab_m.x - 0.07).powi(2) + (p.lab_m.z - 0.03).powi(2))
                    / (2.0 * 0.008f64.powi(2)))
                .exp();
            p.pp_norm += w;
        }
        assert_eq!(forefoot_fits(&low, &PadOptions::default()).len(), 1);
    }

    #[test]
    fn no_points_give_no_pads() {
        let mut c = cloud(&[(0.07, 0.0, 0.01)]);
        c.points.clear();
        let fits = forefoot_fits(&c, &PadOptions::default());
        assert!(fits.iter().all(|r| r.fit.is_none()), "{fits:?}");
    }
}
