//! Stage 5: every marker frame of stance estimated with the trial's sole
//! ([`crate::estimator::estimate_stance_with_progress`]: each frame from
//! the one before, the first from the neutral pose placed on the markers
//! with the stronger prior), then each frame checked for divergence.

use super::stiffness::FittedSole;
use super::{map_est, EstimateTrialError, TrialContext, DIVERGED_MARKER_RMS_M};
use crate::estimator::{
    estimate_stance_with_progress, Estimator, FrameEstimate, FrameObservation, TrackingOptions,
};

/// Stage 5 (module docs). `progress` gets 0.1-1.0 over the frames.
pub(crate) fn track_stance(
    ctx: &TrialContext,
    sole: &FittedSole,
    progress: &mut dyn FnMut(f64) -> bool,
) -> Result<Vec<FrameEstimate>, EstimateTrialError> {
    let est = ctx.estimator(&sole.contact, sole.ground_m, ctx.weights, sole.marker_scale)?;
    let obs: Vec<FrameObservation> = (0..ctx.frame_count())
        .map(|i| FrameObservation {
            pressure_pa: Some(&ctx.obs.pressure_pa[i]),
            markers_m: &ctx.obs.markers_m[i],
            vertical_force_n: if ctx.obs.has_grf {
                Some(ctx.obs.force_n[i])
            } else {
                None
            },
        })
        .collect();
    let total = obs.len() as f64;
    let mut cancelled = false;
    let out = estimate_stance_with_progress(
        &est,
        &obs,
        &ctx.weights,
        &TrackingOptions::default(),
        &mut |done| {
            let go = progress(0.1 + 0.9 * done as f64 / total);
            cancelled |= !go;
            go
        },
    )
    .map_err(map_est)?;
    if cancelled || out.len() < obs.len() {
        return Err(EstimateTrialError::Cancelled);
    }
    check_divergence(&est, &out)?;
    Ok(out)
}

/// A frame whose cost or coordinates are not finite, or whose tracked
/// markers end up more than [`DIVERGED_MARKER_RMS_M`] (RMS) from the
/// model's, has diverged.
fn check_divergence(est: &Estimator, out: &[FrameEstimate]) -> Result<(), EstimateTrialError> {
    let tracked = est.tracked_markers();
    for (i, r) in out.iter().enumerate() {
        let finite = r.cost.is_finite() && r.q.iter().all(|v| v.is_finite());
        let (mut s, mut c) = (0.0, 0usize);
        for m in tracked {
            if let Some(Some(d)) = r.marker_distance_m.get(m.0) {
                s += d * d;
                c += 1;
            }
        }
        let rms = if c > 0 { (s / c as f64).sqrt() } else { 0.0 };
        if !finite || !(rms <= DIVERGED_MARKER_RMS_M) {
            return Err(EstimateTrialError::Diverged {
                frame: i,
                cost: r.cost,
            });
        }
    }
    Ok(())
}
