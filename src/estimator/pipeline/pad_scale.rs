//! The one thing a static trial cannot tell about a pad, fitted on each
//! walking trial: its self-similar scale
//! ([`crate::contact::ContactEllipsoid::scaled_self_similar`]).
//!
//! A pad standing still on the plate shows its paraboloid near the lowest
//! point, p = k (d - x^2 / 2 R_x - z^2 / 2 R_z); (k, R, d) and (s k, s R,
//! d / s) give the same pressure at that pose and any load, so the static
//! fit (docs/method.md 4, "Calibration from a static trial") leaves s to
//! its prior, the quadric of the virtual point cloud, whose depth scale is
//! a normalisation (method.md 4.2), not the tissue's. Walking rolls each
//! pad: the contact moves over it by R times the angle turned, which does
//! tell s. This stage picks, pad by pad, the s in [[`MIN_PAD_SCALE`],
//! [`MAX_PAD_SCALE`]] whose sole best reproduces the walking trial's
//! pressure at the marker-only poses of its stiffness frames, with one
//! common stiffness factor per candidate (the walking load is not the
//! standing one). The pads' shapes, orientations and standing contact stay
//! as calibrated.
//!
//! Known limits: at marker-only poses the bodies the markers barely see
//! (midfoot, forefoot roll with PiGe) sit at the prior's pose, and the scale
//! of their pads absorbs some of that error; a pad the walking trial hardly
//! loads keeps the calibrated scale within rounding.

use nalgebra::Isometry3;

use super::{contact_err, kin_err, EstimateTrialError, TrialContext};
use crate::contact::{evaluate, ContactModel, ContactWorkspace, StandingAnchor};
use crate::model::KinematicsWorkspace;

/// Smallest scale searched (our choice: half the calibrated size; the
/// virtual cloud's normalisation errs by tens of per cent, not by 2x).
pub const MIN_PAD_SCALE: f64 = 0.5;
/// Largest scale searched (our choice, likewise: three times).
pub const MAX_PAD_SCALE: f64 = 3.0;
/// Log-spaced candidates of the coarse search, before golden-section
/// refinement around the best.
const COARSE_STEPS: usize = 9;
/// Golden-section iterations after the coarse search (bracket shrinks
/// 0.618^n; 12 gives ~0.3 % of the coarse step).
const GOLDEN_ITERATIONS: usize = 12;
/// Coordinate-descent sweeps over the pads (pads on one body interact).
const SWEEPS: usize = 2;

/// The frames the scales are fitted on: body poses and measured pressure.
struct ScaleFrames<'a> {
    poses: Vec<Vec<Isometry3<f64>>>,
    measured: Vec<&'a [f64]>,
}

/// Fits one scale per anchored pad (the first `anchors.len()` ellipsoids
/// of `contact`) on the loaded stiffness frames at the marker-only poses
/// `marker_q`, applies them and returns them (module docs).
pub(crate) fn fit_pad_scales(
    ctx: &TrialContext,
    contact: &mut ContactModel,
    anchors: &[StandingAnchor],
    ground_m: f64,
    kin: &mut KinematicsWorkspace,
    marker_q: &[Vec<f64>],
) -> Result<Vec<f64>, EstimateTrialError> {
    let n = anchors.len().min(contact.ellipsoids.len());
    let mut frames = ScaleFrames { poses: Vec::new(), measured: Vec::new() };
    for (q, &i) in marker_q.iter().zip(&ctx.picks) {
        if ctx.obs.loaded(i) {
            kin.update(&ctx.model, q).map_err(kin_err)?;
            frames.poses.push(kin.body_poses().to_vec());
            frames.measured.push(&ctx.obs.pressure_pa[i]);
        }
    }
    let mut ln_scale = vec![0.0; n];
    if frames.poses.is_empty() || n == 0 {
        return Ok(vec![1.0; n]);
    }
    let base = contact.clone();
    let bodies = frames.poses[0].len();
    let mut ws = ContactWorkspace::new(&base, &ctx.plate, bodies);
    let mut trial = base.clone();
    let (lo, hi) = (MIN_PAD_SCALE.ln(), MAX_PAD_SCALE.ln());
    for _ in 0..SWEEPS {
        for e in 0..n {
            let mut cost = |x: f64| -> Result<f64, EstimateTrialError> {
                trial.ellipsoids[e] = base.ellipsoids[e].scaled_self_similar(&anchors[e], x.exp());
                residual(&trial, ctx, &frames, ground_m, &mut ws)
            };
            ln_scale[e] = minimise_1d(&mut cost, lo, hi)?;
            trial.ellipsoids[e] = base.ellipsoids[e].scaled_self_similar(&anchors[e], ln_scale[e].exp());
        }
    }
    *contact = trial;
    Ok(ln_scale.iter().map(|x| x.exp()).collect())
}

/// Sum of squared pressure residuals over the frames, Pa^2, after the best
/// common stiffness factor c >= 0 (closed form: pressure is linear in the
/// stiffnesses, so SSE(c) = mm - 2 c pm + c^2 pp is least at c = pm / pp).
fn residual(
    model: &ContactModel,
    ctx: &TrialContext,
    frames: &ScaleFrames,
    ground_m: f64,
    ws: &mut ContactWorkspace,
) -> Result<f64, EstimateTrialError> {
    let (mut mm, mut pm, mut pp) = (0.0, 0.0, 0.0);
    for (poses, measured) in frames.poses.iter().zip(&frames.measured) {
        evaluate(model, &ctx.plate, poses, ground_m, None, ws).map_err(contact_err)?;
        for (p, m) in ws.pressure_pa().iter().zip(measured.iter()) {
            mm += m * m;
            pm += p * m;
            pp += p * p;
        }
    }
    Ok(if pp > 0.0 && pm > 0.0 { mm - pm * pm / pp } else { mm })
}

/// The minimiser of `f` on [lo, hi]: the best of [`COARSE_STEPS`] evenly
/// spaced points, then golden-section search in the bracket around it.
fn minimise_1d(
    f: &mut dyn FnMut(f64) -> Result<f64, EstimateTrialError>,
    lo: f64,
    hi: f64,
) -> Result<f64, EstimateTrialError> {
    let step = (hi - lo) / (COARSE_STEPS - 1) as f64;
    let mut best = (0.0, f64::INFINITY);
    for k in 0..COARSE_STEPS {
        let x = lo + step * k as f64;
        let v = f(x)?;
        if v < best.1 {
            best = (x, v);
        }
    }
    let (mut a, mut b) = ((best.0 - step).max(lo), (best.0 + step).min(hi));
    let g = (5f64.sqrt() - 1.0) / 2.0;
    let (mut c, mut d) = (b - g * (b - a), a + g * (b - a));
    let (mut fc, mut fd) = (f(c)?, f(d)?);
    for _ in 0..GOLDEN_ITERATIONS {
        if fc < fd {
            b = d;
            d = c;
            fd = fc;
            c = b - g * (b - a);
            fc = f(c)?;
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + g * (b - a);
            fd = f(d)?;
        }
    }
    let x = if fc < fd { (c, fc) } else { (d, fd) };
    Ok(if x.1 < best.1 { x.0 } else { best.0 })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_one_dimensional_search_finds_a_parabola_minimum() {
        let mut f = |x: f64| -> Result<f64, EstimateTrialError> { Ok((x - 0.37).powi(2) + 2.0) };
        let x = minimise_1d(&mut f, -0.7, 1.1).unwrap();
        assert!((x - 0.37).abs() < 1e-3, "{x}");
        // at the bracket's edge
        let mut g = |x: f64| -> Result<f64, EstimateTrialError> { Ok(x) };
        assert_eq!(minimise_1d(&mut g, -0.7, 1.1).unwrap(), -0.7);
    }
}
