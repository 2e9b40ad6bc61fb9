//! The contact stiffnesses from the vertical force (thesis appendix A.2,
//! (A.3)-(A.6); docs/method.md 4.6).
//!
//! For fixed poses the vertical force is linear in the stiffnesses:
//! F_t = sum_e k_e V_te, V_te the penetration volume of ellipsoid e at
//! frame t (sum over cells of d A_cell). So f_F = sum_t (F^_t - F_t)^2 is a
//! linear least-squares problem in k, solved exactly under k >= 0 by
//! enumerating the active sets (at most 2^m for m ellipsoids; m = 4 here).
//! The thesis solved poses and stiffnesses together (A.4 with the marker
//! term); with the poses given (from the estimator), this is the stiffness
//! half of that solve, and the estimator alternates the two.

use std::ops::Range;

use nalgebra::{DMatrix, DVector, Isometry3};

use super::foundation::{evaluate, ContactModel, ContactWorkspace};
use super::plate::ContactPlate;
use super::ContactError;

/// Starting stiffness, Pa/m: elastic-foundation modulus of plantar soft
/// tissue, E ~ 0.1-1 MPa over a ~10 mm layer gives 1e7-1e8 Pa/m
/// (docs/method.md 4.6); this is the geometric mean of that range, used for
/// regions the force cannot identify and before the fit.
pub const DEFAULT_STIFFNESS_PA_PER_M: f64 = 3.162_277_660_168_379e7;

/// Largest number of ellipsoids the exact active-set enumeration accepts.
pub const MAX_STIFFNESS_UNKNOWNS: usize = 12;

/// One frame of the stiffness fit.
#[derive(Debug, Clone, PartialEq)]
pub struct StiffnessFrame {
    /// Body poses in the lab, one per body.
    pub body_to_world: Vec<Isometry3<f64>>,
    /// Measured vertical force, N (GRF, else pressure sum times cell area).
    pub measured_force_n: f64,
}

/// Result of the stiffness fit.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StiffnessFit {
    /// Stiffness per ellipsoid, Pa/m, >= 0.
    pub stiffness_pa_per_m: Vec<f64>,
    /// False where the ellipsoid never penetrated in the frames: its
    /// stiffness is then the default, not fitted.
    pub identified: Vec<bool>,
    /// True where the fit hit the bound k = 0.
    pub at_zero_bound: Vec<bool>,
    /// RMS of measured minus simulated force over the frames, N.
    pub rms_force_error_n: f64,
    /// Simulated force per frame with the fitted stiffnesses, N.
    pub simulated_force_n: Vec<f64>,
}

/// `count` frame indices evenly spaced over `stance` (first and last
/// included; fewer if the stance is shorter). The thesis used ten (A.2).
pub fn evenly_spaced_frames(stance: Range<usize>, count: usize) -> Vec<usize> {
    let len = stance.end.saturating_sub(stance.start);
    if len == 0 || count == 0 {
        return Vec::new();
    }
    if count == 1 || len == 1 {
        return vec![stance.start];
    }
    let count = count.min(len);
    let mut out: Vec<usize> = (0..count)
        .map(|i| {
            stance.start + ((i as f64) * (len - 1) as f64 / (count - 1) as f64).round() as usize
        })
        .collect();
    out.dedup();
    out
}

/// Fits the stiffness of every ellipsoid of `model` to the measured
/// vertical forces of `frames` (poses given), ground at `ground_height_m`.
pub fn fit_stiffnesses(
    model: &ContactModel,
    plate: &ContactPlate,
    frames: &[StiffnessFrame],
    ground_height_m: f64,
) -> Result<StiffnessFit, ContactError> {
    fit_stiffnesses_ridge(
        model,
        plate,
        frames,
        ground_height_m,
        0.0,
        DEFAULT_STIFFNESS_PA_PER_M,
    )
}

/// [`fit_stiffnesses`] with a ridge towards `prior_pa_per_m`: minimises
/// sum_t (F^_t - sum_e k_e V_te)^2 + ridge sum_e |V_e|^2 (k_e - k_prior)^2
/// over k >= 0, |V_e| the norm of ellipsoid e's volume column (so `ridge`
/// is relative to each region's own data: 0.01 lets the data move a
/// stiffness ten times as freely as the prior holds it). When the regions
/// load together over the frames (collinear volumes), the force alone
/// cannot split itself between regions; the ridge keeps the split near the
/// prior while the total still follows the force. ridge = 0 is the plain fit.
pub fn fit_stiffnesses_ridge(
    model: &ContactModel,
    plate: &ContactPlate,
    frames: &[StiffnessFrame],
    ground_height_m: f64,
    ridge: f64,
    prior_pa_per_m: f64,
) -> Result<StiffnessFit, ContactError> {
    if !(ridge.is_finite() && ridge >= 0.0 && prior_pa_per_m.is_finite() && prior_pa_per_m >= 0.0) {
        return Err(ContactError::NonFinite {
            what: "stiffness ridge or prior",
        });
    }
    let sr = ridge.sqrt();
    let m = model.ellipsoids.len();
    if m > MAX_STIFFNESS_UNKNOWNS {
        return Err(ContactError::LengthMismatch {
            what: "ellipsoids in the stiffness fit (at most)",
            expected: MAX_STIFFNESS_UNKNOWNS,
            got: m,
        });
    }
    let Some(first) = frames.first() else {
        return Err(ContactError::LengthMismatch {
            what: "stiffness frames",
            expected: 1,
            got: 0,
        });
    };
    let (vol, force) = volumes_and_forces(model, plate, frames, first, ground_height_m)?;
    let t = frames.len();
    let identified: Vec<bool> = (0..m)
        .map(|e| vol.column(e).iter().any(|v| *v > 0.0))
        .collect();
    let free: Vec<usize> = (0..m).filter(|e| identified[*e]).collect();
    // column scaling: volumes are ~1e-6 m^3, stiffnesses ~1e7 Pa/m
    let scales: Vec<f64> = free.iter().map(|&e| vol.column(e).norm()).collect();
    let best = best_nonnegative_subset(&vol, &force, &free, &scales, sr, prior_pa_per_m);
    let mut k = vec![DEFAULT_STIFFNESS_PA_PER_M; m];
    let mut at_zero = vec![false; m];
    if let Some((_, ks)) = best {
        for (j, &e) in free.iter().enumerate() {
            k[e] = ks[j] / scales[j];
            at_zero[e] = ks[j] == 0.0;
        }
    }
    let simulated: Vec<f64> = (0..t)
        .map(|r| {
            (0..m)
                .map(|e| {
                    if identified[e] {
                        vol[(r, e)] * k[e]
                    } else {
                        0.0
                    }
                })
                .sum()
        })
        .collect();
    let rms = ((0..t)
        .map(|r| (force[r] - simulated[r]).powi(2))
        .sum::<f64>()
        / t as f64)
        .sqrt();
    Ok(StiffnessFit {
        stiffness_pa_per_m: k,
        identified,
        at_zero_bound: at_zero,
        rms_force_error_n: rms,
        simulated_force_n: simulated,
    })
}

/// Each ellipsoid's penetration volume (m^3) on each frame (rows) and the
/// frames' measured forces (N), the poses checked.
fn volumes_and_forces(
    model: &ContactModel,
    plate: &ContactPlate,
    frames: &[StiffnessFrame],
    first: &StiffnessFrame,
    ground_height_m: f64,
) -> Result<(DMatrix<f64>, DVector<f64>), ContactError> {
    let bodies = first.body_to_world.len();
    let mut ws = ContactWorkspace::new(model, plate, bodies);
    let t = frames.len();
    let m = model.ellipsoids.len();
    let mut vol = DMatrix::<f64>::zeros(t, m);
    let mut force = DVector::<f64>::zeros(t);
    for (i, f) in frames.iter().enumerate() {
        if f.body_to_world.len() != bodies {
            return Err(ContactError::LengthMismatch {
                what: "body poses per stiffness frame",
                expected: bodies,
                got: f.body_to_world.len(),
            });
        }
        if !f.measured_force_n.is_finite() {
            return Err(ContactError::NonFinite {
                what: "measured force",
            });
        }
        evaluate(
            model,
            plate,
            &f.body_to_world,
            ground_height_m,
            None,
            &mut ws,
        )?;
        for (e, v) in ws.penetration_volume_m3().iter().enumerate() {
            vol[(i, e)] = *v;
        }
        force[i] = f.measured_force_n;
    }
    Ok((vol, force))
}

/// The least-squares ridge fit over every subset of the `free` columns
/// held at zero (the non-negative optimum is one of them): per subset the
/// scaled stiffnesses by SVD, kept when all are >= 0; answers the best
/// cost and its scaled stiffnesses (zero outside the subset), None when no
/// subset gives a non-negative solution.
fn best_nonnegative_subset(
    vol: &DMatrix<f64>,
    force: &DVector<f64>,
    free: &[usize],
    scales: &[f64],
    sr: f64,
    prior_pa_per_m: f64,
) -> Option<(f64, Vec<f64>)> {
    let t = force.len();
    let mut best: Option<(f64, Vec<f64>)> = None;
    for mask in 0u32..(1u32 << free.len()) {
        let chosen: Vec<usize> = (0..free.len()).filter(|j| mask & (1 << j) != 0).collect();
        let mut k_scaled = vec![0.0; free.len()];
        if !chosen.is_empty() {
            // data rows, then one ridge row per chosen stiffness (scaled
            // unknown k~ = k |V_e|: ridge row sr (k~ - k_prior |V_e|))
            let nc = chosen.len();
            let a = DMatrix::from_fn(t + nc, nc, |r, c| {
                if r < t {
                    vol[(r, free[chosen[c]])] / scales[chosen[c]]
                } else if r - t == c {
                    sr
                } else {
                    0.0
                }
            });
            let rhs = DVector::from_fn(t + nc, |r, _| {
                if r < t {
                    force[r]
                } else {
                    sr * prior_pa_per_m * scales[chosen[r - t]]
                }
            });
            let svd = a.svd(true, true);
            let Ok(x) = svd.solve(&rhs, 1e-12) else {
                continue;
            };
            if x.iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
                continue;
            }
            for (c, &j) in chosen.iter().enumerate() {
                k_scaled[j] = x[c];
            }
        }
        let sim: f64 = (0..t)
            .map(|r| {
                let s: f64 = free
                    .iter()
                    .enumerate()
                    .map(|(j, &e)| vol[(r, e)] / scales[j] * k_scaled[j])
                    .sum();
                (force[r] - s).powi(2)
            })
            .sum::<f64>()
            + (0..free.len())
                .map(|j| (sr * (k_scaled[j] - prior_pa_per_m * scales[j])).powi(2))
                .sum::<f64>();
        if best.as_ref().is_none_or(|(c, _)| sim < *c) {
            best = Some((sim, k_scaled));
        }
    }
    best
}

/// The factor s minimising sum_t (F^_t - s F_t)^2, F_t the simulated
/// vertical force with `model`'s own stiffnesses (their split between
/// ellipsoids kept): s = sum F^ F / sum F^2. NaN if nothing penetrates.
pub fn common_force_scale(
    model: &ContactModel,
    plate: &ContactPlate,
    frames: &[StiffnessFrame],
    ground_height_m: f64,
) -> Result<f64, ContactError> {
    let (mut num, mut den) = (0.0, 0.0);
    for_each_simulated_force(model, plate, frames, ground_height_m, |f, sim| {
        num += f.measured_force_n * sim;
        den += sim * sim;
    })?;
    Ok(if den > 0.0 { num / den } else { f64::NAN })
}

/// RMS over `frames` of the measured minus the simulated vertical force
/// with `model`'s own stiffnesses, N.
pub fn force_rms(
    model: &ContactModel,
    plate: &ContactPlate,
    frames: &[StiffnessFrame],
    ground_height_m: f64,
) -> Result<f64, ContactError> {
    let mut ss = 0.0;
    for_each_simulated_force(model, plate, frames, ground_height_m, |f, sim| {
        ss += (f.measured_force_n - sim).powi(2);
    })?;
    Ok((ss / frames.len() as f64).sqrt())
}

/// Calls `visit(frame, F)` with each frame's simulated vertical force F
/// (sum over ellipsoids of k times the penetration volume), N.
fn for_each_simulated_force<F>(
    model: &ContactModel,
    plate: &ContactPlate,
    frames: &[StiffnessFrame],
    ground_height_m: f64,
    mut visit: F,
) -> Result<(), ContactError>
where
    F: FnMut(&StiffnessFrame, f64),
{
    let Some(first) = frames.first() else {
        return Err(ContactError::LengthMismatch {
            what: "stiffness frames",
            expected: 1,
            got: 0,
        });
    };
    let mut ws = ContactWorkspace::new(model, plate, first.body_to_world.len());
    for f in frames {
        evaluate(model, plate, &f.body_to_world, ground_height_m, None, &mut ws)?;
        let sim: f64 = ws
            .penetration_volume_m3()
            .iter()
            .zip(&model.ellipsoids)
            .map(|(v, e)| v * e.stiffness_pa_per_m)
            .sum();
        visit(f, sim);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The common scale of a model whose stiffnesses are all half the
    /// truth is 2, and the force RMS with the truth is 0.
    #[test]
    fn common_scale_recovers_a_uniform_factor() {
        use crate::contact::{BodyIndex, ContactEllipsoid, PlatePose, Region};
        use crate::recording::PressureGrid;
        use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};
        let grid = PressureGrid {
            rows: 40,
            cols: 30,
            row_pitch_m: 0.005,
            col_pitch_m: 0.005,
            first_cell: (0, 0),
            active: vec![true; 1200],
        };
        let plate = ContactPlate::new(&grid, PlatePose::default()).unwrap();
        let model = |k: [f64; 2]| ContactModel {
            ellipsoids: (0..2)
                .map(|i| ContactEllipsoid {
                    region: [Region::Calcaneus, Region::Forefoot][i],
                    body: BodyIndex(0),
                    centre_in_body_m: Vector3::new(0.05 + 0.08 * i as f64, 0.0, 0.07),
                    axes_in_body: Rotation3::identity(),
                    semi_axes_m: Vector3::new(0.03, 0.02, 0.025),
                    stiffness_pa_per_m: k[i],
                })
                .collect(),
            damping_s_per_m: 0.0,
        };
        let truth = model([4e7, 2e7]);
        let frames: Vec<StiffnessFrame> = [0.018, 0.016, 0.015]
            .iter()
            .enumerate()
            .map(|(i, &y)| {
                let pose = Isometry3::from_parts(
                    Translation3::new(0.0, y, 0.0),
                    UnitQuaternion::from_euler_angles(0.0, 0.0, 0.05 * i as f64),
                );
                let mut ws = ContactWorkspace::new(&truth, &plate, 1);
                let f = evaluate(&truth, &plate, &[pose], 0.0, None, &mut ws)
                    .unwrap()
                    .force_n;
                assert!(f > 0.0);
                StiffnessFrame {
                    body_to_world: vec![pose],
                    measured_force_n: f,
                }
            })
            .collect();
        let s = common_force_scale(&model([2e7, 1e7]), &plate, &frames, 0.0).unwrap();
        assert!((s - 2.0).abs() < 1e-12, "{s}");
        assert!(force_rms(&truth, &plate, &frames, 0.0).unwrap() < 1e-9);
    }

    #[test]
    fn ten_frames_span_the_stance() {
        let f = evenly_spaced_frames(100..220, 10);
        assert_eq!(f.len(), 10);
        assert_eq!(f[0], 100);
        assert_eq!(f[9], 219);
        assert_eq!(evenly_spaced_frames(5..8, 10), vec![5, 6, 7]);
        assert!(evenly_spaced_frames(5..5, 10).is_empty());
    }
}
