//! Stage 6: the joint angles of docs/method.md 7 per frame, the stance
//! outcomes ([`crate::outcomes`]), the ligaments' elongation
//! ([`crate::ligaments`]) and the result of the trial.

use super::stiffness::FittedSole;
use super::{kin_err, EstimateTrialError, TrialContext};
use crate::estimator::result::{
    ContactModelSummary, EllipsoidSummary, FrameKinematics, FullContact, StanceInfo,
    TrialKinematics,
};
use crate::estimator::FrameEstimate;
use crate::model::{joint_angles, AxisKind, FootJoint, KinematicsWorkspace, Model, Plane};
use crate::outcomes::{joint_name, plane_name, PerJointPlane, StanceOutcomes};

/// JOINT -> PLANE -> one angle per frame, degrees.
fn joint_angle_curves(
    model: &Model,
    out: &[FrameEstimate],
    kin: &mut KinematicsWorkspace,
) -> Result<PerJointPlane<Vec<f64>>, EstimateTrialError> {
    let mut angles: PerJointPlane<Vec<f64>> = PerJointPlane::new();
    for r in out {
        kin.update(model, &r.q).map_err(kin_err)?;
        for j in FootJoint::ALL {
            let a = joint_angles(model, kin, j).ok_or_else(|| EstimateTrialError::Model {
                message: "the model has no standard foot bodies for joint angles".into(),
            })?;
            for p in [Plane::Sagittal, Plane::Coronal, Plane::Transverse] {
                angles
                    .entry(joint_name(j).to_string())
                    .or_default()
                    .entry(plane_name(p).to_string())
                    .or_default()
                    .push(a.get(p).to_degrees());
            }
        }
    }
    Ok(angles)
}

fn frame_kinematics(model: &Model, r: &FrameEstimate, time_s: Option<f64>) -> FrameKinematics {
    FrameKinematics {
        time_s: time_s.unwrap_or(f64::NAN),
        q: r.q.clone(),
        converged: r.converged,
        iterations: r.iterations,
        f_pp: r.f_pp,
        f_m: r.f_m,
        f_f: r.f_f,
        f_k: r.f_k,
        marker_residuals_m: model
            .markers()
            .iter()
            .zip(&r.marker_distance_m)
            .filter_map(|(m, d)| d.map(|d| (m.name.clone(), d)))
            .collect(),
    }
}

/// The summary of each ellipsoid, with its quadric fit where it had one.
fn ellipsoid_summaries(sole: &FittedSole) -> Vec<EllipsoidSummary> {
    sole.contact
        .ellipsoids
        .iter()
        .zip(&sole.fitted)
        .map(|(e, &fit)| {
            let rep = sole.reports.iter().find(|r| r.region == e.region);
            EllipsoidSummary {
                region: e.region,
                fit_kind: rep.and_then(|r| r.fit.as_ref().map(|f| f.kind)),
                rejected: rep
                    .map(|r| r.rejected.iter().map(|x| format!("{x:?}")).collect())
                    .unwrap_or_default(),
                points: rep.map_or(0, |r| r.points),
                centre_in_body_m: e.centre_in_body_m.into(),
                semi_axes_m: e.semi_axes_m.into(),
                stiffness_pa_per_m: e.stiffness_pa_per_m,
                stiffness_fitted: fit,
            }
        })
        .collect()
}

/// Stage 6 (module docs).
pub(crate) fn assemble(
    ctx: TrialContext,
    sole: FittedSole,
    calibration: Option<super::calibrate::AppliedCalibration>,
    out: &[FrameEstimate],
    kin: &mut KinematicsWorkspace,
) -> Result<TrialKinematics, EstimateTrialError> {
    let TrialContext {
        input,
        set,
        model,
        stance,
        obs,
        weights,
        first_weights,
        mut warnings,
        ..
    } = ctx;
    let angles = joint_angle_curves(&model, out, kin)?;
    let outcomes = StanceOutcomes::from_frames(&angles);
    let frames: Vec<FrameKinematics> = out
        .iter()
        .zip(&stance.marker_frames)
        .map(|(r, &k)| frame_kinematics(&model, r, input.markers.times_s.get(k).copied()))
        .collect();
    let non_converged_frames: Vec<usize> = out
        .iter()
        .enumerate()
        .filter(|(_, r)| !r.converged)
        .map(|(i, _)| i)
        .collect();
    if !non_converged_frames.is_empty() {
        warnings.push(format!(
            "{} of {} frames did not converge (listed in non_converged_frames)",
            non_converged_frames.len(),
            out.len()
        ));
    }
    let ligaments = match crate::ligaments::elongation_over_stance(&model, out.iter().map(|r| r.q.as_slice()), kin) {
        Ok(l) => Some(l),
        Err(e) => {
            warnings.push(format!("ligament elongation not computed: {e}"));
            None
        }
    };
    let ellipsoids = ellipsoid_summaries(&sole);
    let rec = input.pressure;
    Ok(TrialKinematics {
        side: input.setup.side,
        marker_set: set,
        coordinate_names: model.coordinates().iter().map(|c| c.name.clone()).collect(),
        coordinate_is_rotation: model
            .coordinates()
            .iter()
            .map(|c| c.kind == AxisKind::Rotation)
            .collect(),
        frames,
        joint_angles_deg: angles,
        outcomes,
        weights,
        first_frame_weights: first_weights,
        marker_scale: sole.marker_scale,
        force_scale_n: obs.force_scale_n,
        stance: StanceInfo {
            t0_s: stance.t0_s,
            t1_s: stance.t1_s,
            frames: stance.marker_frames,
            pressure_frames: [stance.window.start_frame, stance.window.end_frame],
        },
        contact_model: ContactModelSummary {
            ellipsoids,
            missing_regions: sole.missing_regions,
            ground_height_m: sole.ground_m,
            placement: sole.placement,
            refinement: sole.refinement,
            force_source: if obs.has_grf { "grf" } else { "pressure" }.into(),
            stiffness_rms_force_error_n: sole.stiffness_rms_n,
        },
        non_converged_frames,
        warnings,
        contact_full: Some(FullContact {
            model: sole.contact,
            grid: rec.grid.clone(),
            plate_pose: input.setup.plate_pose,
            ground_height_m: sole.ground_m,
        }),
        calibration,
        ligaments,
    })
}
