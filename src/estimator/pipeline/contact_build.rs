//! Stage 3: the contact model from the trial's own pressure (docs/method.md
//! 4.1-4.5): virtual points from the stance's summed pressure, one
//! ellipsoid per region or per pad, attached to their bodies at the 50 %
//! stance pose (from the markers) and placed against the placement frames'
//! pressure; the pose and the placement solved together by alternation.
//! Also the plate-pose check and the fit diagnosis of verbose accuracy runs.

use nalgebra::Vector3;

use super::stance::{stance_analysis, TrialStance};
use super::{contact_err, kin_err, map_est, Lap, StageTimes, TrialContext, TrialInput};
use super::{ContactBuildOptions, EstimateTrialError};
use crate::contact::{
    attach_fits, build_virtual_points, fit_regions, place_ellipsoids_on_frames, ContactModel,
    FitOptions, InitialCentre, PlacementFrame, PlacementOptions, PlacementReport, PlatePose,
    Region, RegionFitReport, RegionMasks, VirtualPointCloud, VirtualPointOptions,
    DEFAULT_STIFFNESS_PA_PER_M,
};
use crate::estimator::{Estimator, FrameObservation, MarkerSet, DEFAULT_MARKER_SCALE_PER_M2};
use crate::model::{KinematicsWorkspace, Model};
use crate::recording::PressureRecording;

use super::{PLATE_MARKER_MAX_HEIGHT_M, PLATE_MARKER_TOLERANCE_M};

/// The placed sole of stage 3.
#[derive(Debug, Clone)]
pub(crate) struct PlacedSole {
    /// The quadric fits per region (or pad).
    pub reports: Vec<RegionFitReport>,
    /// The ellipsoids on their bodies, default stiffness.
    pub contact: ContactModel,
    /// Regions without an ellipsoid.
    pub missing_regions: Vec<Region>,
    /// Ground height above the plate surface, m.
    pub ground_m: f64,
    /// The last placement solve.
    pub placement: PlacementReport,
}

/// The pressure analysis' masks in the contact model's form (same regions).
fn contact_masks(m: &crate::pressure::masks::RegionMasks) -> RegionMasks {
    RegionMasks {
        region_of_cell: m.regions.clone(),
    }
}

/// The virtual points of the stance's summed pressure in the analysis'
/// region masks (docs/method.md 4.1-4.3).
pub(crate) fn stance_cloud(
    rec: &PressureRecording,
    stance: &TrialStance,
    plate_pose: &PlatePose,
    vp: &VirtualPointOptions,
) -> Result<VirtualPointCloud, EstimateTrialError> {
    build_virtual_points(
        rec,
        stance.window.start_frame..stance.window.end_frame + 1,
        &contact_masks(&stance.analysis.masks),
        plate_pose,
        vp,
    )
    .map_err(contact_err)
}

/// The quadric fits of the stance's virtual points: one per region, or one
/// per pad where `opts.pads` asks for them.
pub(crate) fn quadric_fits(
    cloud: &VirtualPointCloud,
    plate_pose: &PlatePose,
    opts: &ContactBuildOptions,
) -> Vec<RegionFitReport> {
    let reports = fit_regions(cloud, plate_pose, &opts.fit);
    match &opts.pads {
        Some(pads) => {
            crate::contact::fit_region_pads(cloud, plate_pose, &opts.fit, pads, &reports)
        }
        None => reports,
    }
}

/// Stage 3 (module docs).
pub(crate) fn place_sole(
    ctx: &mut TrialContext,
    opts: &ContactBuildOptions,
    kin: &mut KinematicsWorkspace,
    lap: &mut Lap,
    times: &mut StageTimes,
) -> Result<PlacedSole, EstimateTrialError> {
    let plate_pose = ctx.input.setup.plate_pose;
    let cloud = stance_cloud(ctx.input.pressure, &ctx.stance, &plate_pose, &opts.virtual_points)?;
    lap.lap(&mut times.virtual_points_s);
    let reports = quadric_fits(&cloud, &plate_pose, opts);
    lap.lap(&mut times.quadric_fits_s);
    let no_contact = ContactModel {
        ellipsoids: Vec::new(),
        damping_s_per_m: 0.0,
    };
    let marker_est = ctx.marker_only_estimator(&no_contact)?;
    let mut ws = marker_est.workspace();
    // the placement frames (ContactBuildOptions::placement_fractions), those
    // with pressure; the 50 % frame if none
    let mid = ctx.frame_count() / 2;
    let last = ctx.frame_count() - 1;
    let mut pidx: Vec<usize> = opts
        .placement_fractions
        .iter()
        .filter(|f| f.is_finite())
        .map(|f| (f.clamp(0.0, 1.0) * last as f64).round() as usize)
        .filter(|&i| ctx.obs.loaded(i))
        .collect();
    pidx.sort_unstable();
    pidx.dedup();
    if pidx.is_empty() {
        pidx.push(mid);
    }
    let q_mid = ctx.marker_pose(&marker_est, mid, &mut ws)?;
    let mut q_place: Vec<Vec<f64>> = Vec::with_capacity(pidx.len());
    for &i in &pidx {
        q_place.push(if i == mid {
            q_mid.clone()
        } else {
            ctx.marker_pose(&marker_est, i, &mut ws)?
        });
    }
    kin.update(&ctx.model, &q_mid).map_err(kin_err)?;
    let (mut contact, missing_regions) = attach_fits(
        &reports,
        &ctx.model,
        kin.body_poses(),
        &ctx.plate,
        DEFAULT_STIFFNESS_PA_PER_M,
        InitialCentre::FittedFootprint,
    );
    if contact.ellipsoids.is_empty() {
        return Err(EstimateTrialError::ContactModel {
            message: "no region of the footprint gave an ellipsoid".into(),
        });
    }
    if !missing_regions.is_empty() {
        ctx.warnings.push(format!(
            "regions without a contact ellipsoid: {missing_regions:?}"
        ));
    }
    let place = |contact: &mut ContactModel,
                 poses: &[Vec<nalgebra::Isometry3<f64>>],
                 ground: &mut f64| {
        let frames: Vec<PlacementFrame> = poses
            .iter()
            .zip(&pidx)
            .map(|(p, &i)| PlacementFrame {
                body_to_world: p,
                measured_pa: &ctx.obs.pressure_pa[i],
            })
            .collect();
        place_ellipsoids_on_frames(contact, &ctx.plate, &frames, ground, &PlacementOptions::default())
    };
    let mut ground_m = 0.0;
    let poses = ctx.poses_of(&q_place, kin)?;
    let mut placement = place(&mut contact, &poses, &mut ground_m).map_err(contact_err)?;
    {
        let est = Estimator::new(
            &ctx.model,
            &contact,
            &ctx.plate,
            ground_m,
            ctx.set,
            ctx.shape_weights,
            DEFAULT_MARKER_SCALE_PER_M2,
            ctx.obs.force_scale_n,
        )
        .map_err(EstimateTrialError::Estimator)?;
        let mut ws = est.workspace();
        for (q, &i) in q_place.iter_mut().zip(&pidx) {
            let obs = FrameObservation {
                pressure_pa: Some(&ctx.obs.pressure_pa[i]),
                markers_m: &ctx.obs.markers_m[i],
                vertical_force_n: None,
            };
            *q = est
                .solve_frame(&obs, q, &ctx.shape_weights, &[], &mut ws)
                .map_err(map_est)?
                .q;
        }
    }
    let poses = ctx.poses_of(&q_place, kin)?;
    if let Ok(p) = place(&mut contact, &poses, &mut ground_m) {
        placement = p;
    }
    Ok(PlacedSole {
        reports,
        contact,
        missing_regions,
        ground_m,
        placement,
    })
}

/// The plate pose must put the footprint under the foot markers at 50 %
/// stance: horizontally within [`PLATE_MARKER_TOLERANCE_M`] of the tracked
/// foot markers' centroid, and the lowest of them at most
/// [`PLATE_MARKER_MAX_HEIGHT_M`] above (or 5 cm below) the plate surface.
pub(crate) fn check_plate_pose(
    model: &Model,
    set: MarkerSet,
    pose: &PlatePose,
    centroid_plate_m: &[f64; 2],
    markers: &[Option<Vector3<f64>>],
) -> Result<(), EstimateTrialError> {
    let origin = Vector3::from(pose.origin);
    let up = Vector3::y();
    let fp = origin
        + Vector3::from(pose.row_axis) * centroid_plate_m[0]
        + Vector3::from(pose.col_axis) * centroid_plate_m[1];
    let mut sum = Vector3::zeros();
    let mut lowest = f64::INFINITY;
    let mut count = 0usize;
    for name in set.foot_markers() {
        let Some(p) = model
            .marker_id(name)
            .and_then(|id| markers.get(id.0).copied().flatten())
        else {
            continue;
        };
        sum += p;
        count += 1;
        lowest = lowest.min((p - origin).dot(&up));
    }
    if count == 0 {
        return Ok(());
    }
    let c = sum / count as f64;
    let d = c - fp;
    let horizontal = (d - up * d.dot(&up)).norm();
    if !(horizontal <= PLATE_MARKER_TOLERANCE_M) {
        return Err(EstimateTrialError::PlatePoseInconsistent {
            reason: format!(
                "at 50 % stance the footprint's centre is {horizontal:.2} m (horizontally) from the foot markers; a foot over the plate puts them within {PLATE_MARKER_TOLERANCE_M} m"
            ),
            distance_m: horizontal,
        });
    }
    if !(-0.05..=PLATE_MARKER_MAX_HEIGHT_M).contains(&lowest) {
        return Err(EstimateTrialError::PlatePoseInconsistent {
            reason: format!(
                "at 50 % stance the lowest foot marker is {lowest:.2} m above the plate surface; it should be a few centimetres"
            ),
            distance_m: lowest,
        });
    }
    Ok(())
}

/// Diagnosis of the quadric fits of a trial (verbose accuracy runs): per
/// region, the virtual point cloud's extent along the plate's row and
/// column axes and its depth range, and the fit with each cap fraction of
/// `fractions` ([`FitOptions::min_region_pp_fraction`]).
pub fn fit_diagnosis(
    input: &TrialInput,
    vp: &VirtualPointOptions,
    fractions: &[f64],
) -> Result<String, EstimateTrialError> {
    use std::fmt::Write;
    let meta = input.setup;
    let (analysis, window) = stance_analysis(input.pressure, meta)?;
    let stance = TrialStance {
        analysis,
        window,
        t0_s: f64::NAN,
        t1_s: f64::NAN,
        marker_frames: Vec::new(),
    };
    let cloud = stance_cloud(input.pressure, &stance, &meta.plate_pose, vp)?;
    let row = Vector3::from(meta.plate_pose.row_axis);
    let col = Vector3::from(meta.plate_pose.col_axis);
    let mut s = String::new();
    for region in Region::ALL {
        let pts: Vec<_> = cloud.points.iter().filter(|p| p.region == region).collect();
        if pts.is_empty() {
            let _ = writeln!(s, "  {region:?}: no points");
            continue;
        }
        let span = |f: &dyn Fn(&Vector3<f64>) -> f64| {
            let v: Vec<f64> = pts.iter().map(|p| f(&p.lab_m)).collect();
            (
                v.iter().cloned().fold(f64::INFINITY, f64::min),
                v.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
            )
        };
        let (r0, r1) = span(&|p| p.dot(&row));
        let (c0, c1) = span(&|p| p.dot(&col));
        let (y0, y1) = span(&|p| p.dot(&crate::contact::plate::LAB_UP));
        let _ = writeln!(
            s,
            "  {region:?}: {} points, row {:.0}..{:.0} mm, col {:.0}..{:.0} mm, depth {:.1}..{:.1} mm",
            pts.len(),
            r0 * 1e3,
            r1 * 1e3,
            c0 * 1e3,
            c1 * 1e3,
            -y1 * 1e3,
            -y0 * 1e3
        );
        for &f in fractions {
            let opts = FitOptions {
                min_region_pp_fraction: f,
                ..FitOptions::default()
            };
            let rep = fit_regions(&cloud, &meta.plate_pose, &opts);
            let Some(r) = rep.iter().find(|r| r.region == region) else {
                continue;
            };
            match &r.fit {
                Some(e) => {
                    let _ = writeln!(
                        s,
                        "    cut {f:.2}: {:?} on {} points, semi-axes {:.1} {:.1} {:.1} mm, lowest {:.1} mm, radial rms {:.2} mm, {} rejected",
                        e.kind,
                        r.points,
                        e.semi_axes_m[0] * 1e3,
                        e.semi_axes_m[1] * 1e3,
                        e.semi_axes_m[2] * 1e3,
                        -(e.centre_m.dot(&crate::contact::plate::LAB_UP)
                            - ((e.axes.matrix()
                                * nalgebra::Matrix3::from_diagonal(&e.semi_axes_m.map(|a| a * a))
                                * e.axes.matrix().transpose())
                                * crate::contact::plate::LAB_UP)
                                .dot(&crate::contact::plate::LAB_UP)
                                .sqrt())
                            * 1e3,
                        e.rms_radial_error_m * 1e3,
                        r.rejected.len()
                    );
                }
                None => {
                    let _ = writeln!(s, "    cut {f:.2}: no fit ({} points)", r.points);
                }
            }
        }
    }
    Ok(s)
}
