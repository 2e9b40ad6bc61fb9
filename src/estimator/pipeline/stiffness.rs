//! Stage 4: the sole's shape refined and its stiffnesses fitted on ten
//! evenly spaced stance frames (docs/method.md 4.6, appendix A.2-A.6; the
//! refinement against the pressure in Pa and the standing-sole prior are
//! ours, [`super::ContactBuildOptions`]), and the marker scale s_M of the
//! stance chosen ([`super::MarkerScale`]).

use nalgebra::Vector3;

use super::contact_build::PlacedSole;
use super::{
    kin_err, EstimateOptions, EstimateTrialError, MarkerScale, TrialContext,
    STIFFNESS_FLOOR_FRACTION,
};
use crate::contact::{
    fit_stiffnesses, refine_contact_on_plane, ContactModel, PlacementReport, RefineFrame,
    RefineReport, Region, RegionFitReport, StiffnessFrame, DEFAULT_STIFFNESS_PA_PER_M,
};
use crate::estimator::{EstimatorError, DEFAULT_MARKER_SCALE_PER_M2};
use crate::model::KinematicsWorkspace;

/// The sole the stance is tracked with, and how it was made.
#[derive(Debug, Clone)]
pub(crate) struct FittedSole {
    /// The quadric fits per region (or pad); empty for a given sole.
    pub reports: Vec<RegionFitReport>,
    /// The ellipsoids with their stiffnesses.
    pub contact: ContactModel,
    /// Regions without an ellipsoid.
    pub missing_regions: Vec<Region>,
    /// Ground height above the plate surface, m.
    pub ground_m: f64,
    /// The last placement solve.
    pub placement: PlacementReport,
    /// The last refinement, if any.
    pub refinement: Option<RefineReport>,
    /// Per ellipsoid: its stiffness was fitted (else the default or floor).
    pub fitted: Vec<bool>,
    /// RMS force error of the stiffness fit, N.
    pub stiffness_rms_n: f64,
    /// s_M, 1/m^2.
    pub marker_scale: f64,
}

/// The median of the finite positive values, None if there are none.
fn median(mut v: Vec<f64>) -> Option<f64> {
    v.retain(|x| x.is_finite() && *x > 0.0);
    crate::stats::median(&mut v)
}

/// Turns each ellipsoid's axes onto its body's axes (forward, up, lateral
/// in the built-in model), its semi-axes re-ordered to the nearest of
/// them ([`super::ContactBuildOptions::refine_body_axes`]).
pub(crate) fn align_with_body_axes(contact: &mut ContactModel) {
    for e in contact.ellipsoids.iter_mut() {
        // the semi-axis whose direction is nearest each body axis
        let m = e.axes_in_body.matrix();
        let mut semi = [0.0; 3];
        let mut used = [false; 3];
        for (b, s) in semi.iter_mut().enumerate() {
            let (mut best, mut bv) = (0, -1.0);
            for j in 0..3 {
                if !used[j] && m[(b, j)].abs() > bv {
                    bv = m[(b, j)].abs();
                    best = j;
                }
            }
            used[best] = true;
            *s = e.semi_axes_m[best];
        }
        e.axes_in_body = nalgebra::Rotation3::identity();
        e.semi_axes_m = Vector3::from(semi);
    }
}

/// The stiffness frames' poses from the markers alone, as stiffness frames,
/// and their coordinates.
fn marker_only_picks(
    ctx: &TrialContext,
    kin: &mut KinematicsWorkspace,
) -> Result<(Vec<StiffnessFrame>, Vec<Vec<f64>>), EstimateTrialError> {
    let no_contact = ContactModel {
        ellipsoids: Vec::new(),
        damping_s_per_m: 0.0,
    };
    let marker_est = ctx.marker_only_estimator(&no_contact)?;
    let mut ws = marker_est.workspace();
    let mut v = Vec::with_capacity(ctx.picks.len());
    let mut qs = Vec::with_capacity(ctx.picks.len());
    for &i in &ctx.picks {
        let q = ctx.marker_pose(&marker_est, i, &mut ws)?;
        kin.update(&ctx.model, &q).map_err(kin_err)?;
        v.push(StiffnessFrame {
            body_to_world: kin.body_poses().to_vec(),
            measured_force_n: ctx.obs.force_n[i],
        });
        qs.push(q);
    }
    Ok((v, qs))
}

/// The sole refined against the stiffness frames' pressure in Pa
/// (`refine_rounds` rounds). Returns the last refinement and the frames
/// and coordinates of the last poses solved.
fn refine_sole(
    ctx: &mut TrialContext,
    opts: &EstimateOptions,
    contact: &mut ContactModel,
    ground_m: f64,
    kin: &mut KinematicsWorkspace,
    marker_picks: Option<&(Vec<StiffnessFrame>, Vec<Vec<f64>>)>,
    sframes: &mut Vec<StiffnessFrame>,
    pick_q: &mut Vec<Vec<f64>>,
) -> Result<Option<RefineReport>, EstimateTrialError> {
    let copts = &opts.contact;
    // body poses at the model's neutral (all coordinates zero), for the
    // standing-sole prior
    kin.update(&ctx.model, &vec![0.0; ctx.model.coordinate_count()])
        .map_err(kin_err)?;
    let neutral_poses = kin.body_poses().to_vec();
    let mut refinement = None;
    for round in 0..copts.refine_rounds {
        if round > 0 {
            let s = ctx.solve_picks(
                contact,
                ground_m,
                kin,
                DEFAULT_MARKER_SCALE_PER_M2,
                marker_picks.map(|m| m.1.as_slice()),
                true,
            )?;
            *sframes = s.frames;
            *pick_q = s.q;
        } else if let Some(m) = marker_picks {
            *sframes = m.0.clone();
        }
        let frames: Vec<RefineFrame> = sframes
            .iter()
            .zip(&ctx.picks)
            .filter(|(_, &i)| ctx.obs.loaded(i))
            .map(|(f, &i)| RefineFrame {
                body_to_world: &f.body_to_world,
                measured_pa: &ctx.obs.pressure_pa[i],
            })
            .collect();
        let mut trial_model = contact.clone();
        let plane = copts.sole_plane_sd_m.map(|sd_m| crate::contact::SolePlane {
            body_to_world_at_neutral: &neutral_poses,
            sd_m,
        });
        match refine_contact_on_plane(
            &mut trial_model,
            &ctx.plate,
            &frames,
            ground_m,
            &copts.refine,
            plane.as_ref(),
        ) {
            Ok(r) => {
                *contact = trial_model;
                refinement = Some(r);
            }
            Err(e) => {
                ctx.warnings.push(format!(
                    "contact refinement failed ({e}); the placed model is kept"
                ));
                break;
            }
        }
    }
    Ok(refinement)
}

/// s_M of the options; for [`MarkerScale::Balanced`] the default, to be
/// balanced by [`balance_marker_scale`].
pub(crate) fn initial_marker_scale(scale: MarkerScale) -> Result<f64, EstimateTrialError> {
    match scale {
        MarkerScale::Fixed(s) if s.is_finite() && s > 0.0 => Ok(s),
        MarkerScale::Fixed(s) => Err(EstimateTrialError::Estimator(EstimatorError::NonFinite {
            what: if s.is_finite() {
                "marker scale (not positive)"
            } else {
                "marker scale"
            },
        })),
        MarkerScale::Balanced => Ok(DEFAULT_MARKER_SCALE_PER_M2),
    }
}

/// The stiffness frames solved again with the final sole (both starts:
/// `starts` and neutral), then, for [`MarkerScale::Balanced`], two passes
/// of the balanced s_M (each warm-started). Returns s_M and the frames.
#[allow(clippy::too_many_arguments)]
pub(crate) fn balance_marker_scale(
    ctx: &mut TrialContext,
    scale: MarkerScale,
    contact: &ContactModel,
    ground_m: f64,
    kin: &mut KinematicsWorkspace,
    starts: &[Vec<f64>],
    mut marker_scale: f64,
) -> Result<(f64, Vec<StiffnessFrame>), EstimateTrialError> {
    let s = ctx.solve_picks(contact, ground_m, kin, marker_scale, Some(starts), true)?;
    let mut sframes = s.frames;
    if scale == MarkerScale::Balanced {
        if let Some(m) = median(s.ratios) {
            marker_scale = m;
            let s2 = ctx.solve_picks(contact, ground_m, kin, marker_scale, Some(&s.q), false)?;
            sframes = s2.frames;
            if let Some(m) = median(s2.ratios) {
                marker_scale = m;
            }
        } else {
            ctx.warnings
                .push("no frame balances the marker scale; the default s_M is used".into());
        }
    }
    Ok((marker_scale, sframes))
}

/// The refined split of the stiffnesses kept, one common factor fitted to
/// the force. Returns the RMS force error, N.
pub(crate) fn scale_stiffnesses_to_force(
    ctx: &mut TrialContext,
    contact: &mut ContactModel,
    sframes: &[StiffnessFrame],
    ground_m: f64,
) -> f64 {
    match crate::contact::stiffness::common_force_scale(contact, &ctx.plate, sframes, ground_m) {
        Ok(f) if f.is_finite() && f > 0.0 => {
            for e in contact.ellipsoids.iter_mut() {
                e.stiffness_pa_per_m *= f;
            }
        }
        Ok(_) => ctx
            .warnings
            .push("the force does not scale the refined stiffnesses".into()),
        Err(e) => ctx.warnings.push(format!("stiffness scale failed ({e})")),
    }
    crate::contact::stiffness::force_rms(contact, &ctx.plate, sframes, ground_m).unwrap_or(f64::NAN)
}

/// Each region's stiffness fitted to the force (docs/method.md 4.6). Returns
/// which were fitted and the RMS force error, N.
fn fit_each_stiffness(
    ctx: &mut TrialContext,
    contact: &mut ContactModel,
    sframes: &[StiffnessFrame],
    ground_m: f64,
) -> (Vec<bool>, f64) {
    let mut fitted = vec![false; contact.ellipsoids.len()];
    match fit_stiffnesses(contact, &ctx.plate, sframes, ground_m) {
        Ok(fit) => {
            for (i, e) in contact.ellipsoids.iter_mut().enumerate() {
                let k = fit.stiffness_pa_per_m.get(i).copied().unwrap_or(0.0);
                let ident = fit.identified.get(i).copied().unwrap_or(false);
                if ident && k.is_finite() && k > 0.0 {
                    e.stiffness_pa_per_m = k;
                    fitted[i] = true;
                } else if ident {
                    e.stiffness_pa_per_m = STIFFNESS_FLOOR_FRACTION * DEFAULT_STIFFNESS_PA_PER_M;
                }
            }
            (fitted, fit.rms_force_error_n)
        }
        Err(e) => {
            ctx.warnings.push(format!(
                "stiffness fit failed ({e}); the default stiffness is used"
            ));
            (fitted, f64::NAN)
        }
    }
}

/// Stage 4 (module docs).
pub(crate) fn stiffen(
    ctx: &mut TrialContext,
    opts: &EstimateOptions,
    placed: PlacedSole,
    kin: &mut KinematicsWorkspace,
) -> Result<FittedSole, EstimateTrialError> {
    let PlacedSole {
        reports,
        mut contact,
        missing_regions,
        mut ground_m,
        placement,
    } = placed;
    let copts = &opts.contact;
    let s = ctx.solve_picks(&contact, ground_m, kin, DEFAULT_MARKER_SCALE_PER_M2, None, true)?;
    let (mut sframes, mut pick_q) = (s.frames, s.q);
    if copts.refine_rounds > 0 && copts.refine_body_axes {
        align_with_body_axes(&mut contact);
    }
    let marker_picks = if copts.refine_rounds > 0 && copts.refine_marker_poses {
        Some(marker_only_picks(ctx, kin)?)
    } else {
        None
    };
    let refinement = refine_sole(
        ctx,
        opts,
        &mut contact,
        ground_m,
        kin,
        marker_picks.as_ref(),
        &mut sframes,
        &mut pick_q,
    )?;
    if let Some(w) = sole_plane_warning(
        copts.sole_plane_sd_m,
        refinement.as_ref().and_then(|r| r.sole_plane_rms_m),
    ) {
        ctx.warnings.push(w);
    }
    let mut marker_scale = initial_marker_scale(opts.marker_scale)?;
    if refinement.is_some() || opts.marker_scale == MarkerScale::Balanced {
        // after the refinement: both starts again (the sole changed); the
        // balanced passes then warm-start from these poses
        let starts = marker_picks.as_ref().map(|m| m.1.clone()).unwrap_or(pick_q);
        let (s_m, f) =
            balance_marker_scale(ctx, opts.marker_scale, &contact, ground_m, kin, &starts, marker_scale)?;
        marker_scale = s_m;
        sframes = f;
    }
    let (mut fitted, stiffness_rms_n) =
        if refinement.is_some() && !copts.stiffness_from_force_after_refine {
            let rms = scale_stiffnesses_to_force(ctx, &mut contact, &sframes, ground_m);
            (vec![true; contact.ellipsoids.len()], rms)
        } else {
            fit_each_stiffness(ctx, &mut contact, &sframes, ground_m)
        };
    if let Some((given, h)) = &opts.contact_model {
        contact = given.clone();
        ground_m = *h;
        fitted = vec![false; contact.ellipsoids.len()];
        ctx.warnings
            .push("a given contact model is used, not the one fitted to the trial".into());
    }
    Ok(FittedSole {
        reports,
        contact,
        missing_regions,
        ground_m,
        placement,
        refinement,
        fitted,
        stiffness_rms_n,
        marker_scale,
    })
}

/// The warning when the standing-sole prior is strained: the refined
/// pads' lowest points at the model's neutral spread (RMS `rms_m`) more
/// than the prior's `sd_m` about one plane, so the pressure asks for a sole
/// a standing foot would not rest on one floor with at the model's neutral
/// (on the synthetic trials 0.1-0.4 mm against 3 mm).
pub(crate) fn sole_plane_warning(sd_m: Option<f64>, rms_m: Option<f64>) -> Option<String> {
    let (sd, rms) = (sd_m?, rms_m?);
    (rms > sd).then(|| {
        format!(
            "the contact pads' lowest points at the model's neutral pose spread {:.1} mm (RMS) \
             about one plane, more than the {:.1} mm the standing-sole prior allows: the \
             foot's standing pose may differ from the model's neutral, and the midtarsal and \
             TMT angles are less certain",
            rms * 1e3,
            sd * 1e3
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_strained_standing_sole_prior_is_a_warning() {
        assert_eq!(sole_plane_warning(Some(0.003), Some(0.0004)), None);
        assert_eq!(sole_plane_warning(None, Some(0.01)), None);
        assert_eq!(sole_plane_warning(Some(0.003), None), None);
        let w = sole_plane_warning(Some(0.003), Some(0.0052)).unwrap();
        assert!(
            w.contains("5.2 mm") && w.contains("3.0 mm") && w.contains("standing-sole prior"),
            "{w}"
        );
    }
}
