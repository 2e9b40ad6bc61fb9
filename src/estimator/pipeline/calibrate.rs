//! Patient calibration (docs/method.md 4, "Calibration from a static trial";
//! the thesis' placement frame had a full-marker pose, 5.2 / appendix A.1):
//! the patient stands still on the plate, about half the body weight on the
//! plate foot, with every marker of the full set. Each frame's pose comes
//! from the markers alone (MO), so the poses are known, and the sole
//! (ellipsoids in their bodies' frames, their stiffnesses and the ground
//! height) is fitted to that trial's pressure at those poses. Later walking
//! trials of the patient reuse the sole ([`EstimateOptions::calibration`]):
//! the estimator then solves only the pose, and the stiffnesses are scaled
//! by one common factor to each walking trial's vertical force (a standing
//! foot sinks its pads differently than a loaded, rolling one) while the
//! geometry stays, except for one thing a still pose cannot tell: each
//! pad's self-similar scale (k, R, d) -> (s k, s R, d / s), fitted per
//! walking trial from how the pads roll ([`super::pad_scale`];
//! [`Calibration::anchors`] keeps where each pad stood).
//!
//! Why: fitted from a walking trial at poses that are themselves unknown, a
//! pad's place in its body trades off against that body's roll, which the
//! PiGe markers cannot settle (docs/accuracy.md); known poses remove the
//! trade.
//!
//! Steps of [`calibrate_sole`]: stages 1-2 of the pipeline on the static
//! trial (its loaded window is the "stance"); the checks that make it a
//! static trial ([`check_static_trial`]); the marker-only poses of ten
//! evenly spaced frames; the contact model of stage 3 attached and placed
//! at those poses (not re-solved with the pressure); the refinement of
//! stage 4 at the same poses, without the standing-sole prior (the poses
//! are measured, not assumed) unless the marker set leaves the foot's
//! joints to the prior; the stiffnesses scaled to the measured force.
//!
//! With a reduced marker set (`pige`) on the static trial, the foot's
//! unmarked joints (midtarsal, TMT) are taken at the model's neutral by
//! the strong prior of the marker-only poses, and the standing-sole prior
//! of the walking pipeline applies: the calibration then assumes that the
//! patient stands in the model's neutral pose, which is what the
//! uncalibrated pipeline assumes too; docs/accuracy.md measures the cost.
//!
//! Fallback for regions the standing foot does not load (toes lifted,
//! a high arch): they get no pad. A walking trial whose pressure loads such
//! a region gets that region's ellipsoid from its own quadric fit, attached
//! at its marker-only 50 % pose and placed alone against that frame's
//! pressure ([`fill_missing_regions`]), and a warning names it.
//!
//! Known limits: the static trial sees the sole only where it touches the
//! floor standing; the heel's back edge at heel strike and the toes' tips at
//! push-off are extrapolated by the ellipsoids' shapes.

use serde::{Deserialize, Serialize};

use super::contact_build::{quadric_fits, stance_cloud};
use super::stiffness::{
    balance_marker_scale, scale_stiffnesses_to_force, sole_plane_warning, FittedSole,
};
use super::{
    contact_err, kin_err, EstimateOptions, EstimateTrialError, Lap, StageTimes, TrialContext,
    TrialInput, MARKER_ONLY_WEIGHTS,
};
use crate::contact::{
    attach_fits, place_ellipsoids_on_frames, ContactModel,
    InitialCentre, PlacementFrame, PlacementOptions, PlacementReport, RefineFrame, RefineReport,
    Region, StandingAnchor, StiffnessFrame, DEFAULT_STIFFNESS_PA_PER_M,
};
use crate::estimator::{
    Estimator, EstimatorWorkspace, FrameObservation, MarkerSet, Weights,
    DEFAULT_MARKER_SCALE_PER_M2, DEFAULT_PRIOR_WEIGHT,
};
use crate::model::{KinematicsWorkspace, Model};
use crate::recording::Side;

/// Version of [`Calibration`]'s serialised form (`sole.json`); a reader
/// refuses other versions.
pub const CALIBRATION_SCHEMA_VERSION: u32 = 1;

/// Largest excursion, m, of any tracked foot marker from its mean position
/// over a static trial (our choice: postural sway moves the foot markers
/// by 1-3 mm when standing still; 10 mm means the person moved).
pub const STATIC_MAX_MARKER_EXCURSION_M: f64 = 0.010;
/// Smallest mean plate force of a static trial, as a fraction of body
/// weight when the body mass is known (our choice: one foot of two carries
/// about half the weight standing; a fifth means the foot barely rests on
/// the plate).
pub const STATIC_MIN_LOAD_FRACTION: f64 = 0.2;
/// Smallest mean plate force of a static trial, N, when the body mass is
/// not known (our choice: a fifth of a 25 kg child's weight).
pub const STATIC_MIN_FORCE_N: f64 = 50.0;
/// Share of a walking trial's summed pressure, above which a region the
/// calibration has no pad for is filled from the walking trial's own fit
/// (our choice: below 3 % the region barely carries load).
pub const FILL_REGION_MIN_SHARE: f64 = 0.03;
/// Smallest share of the static trial's force a calibrated pad must carry
/// to be kept (our choice: below half a percent the static trial did not
/// see the pad at all; the placement and refinement can push such a pad
/// out of contact to an arbitrary place and size, which a walking trial's
/// pitched foot would then meet).
pub const MIN_PAD_LOAD_SHARE: f64 = 0.005;
/// Standard gravity, m/s^2 (CGPM 1901).
const G_M_PER_S2: f64 = 9.80665;

/// A patient's sole from a static trial (module docs), as stored per
/// patient and written as `sole.json` by `podokin calibrate`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// [`CALIBRATION_SCHEMA_VERSION`].
    pub schema_version: u32,
    /// Which foot.
    pub side: Side,
    /// The bodies of the model the sole is attached to, model order (the
    /// ellipsoids' `body` indices point into it); a walking trial's model
    /// must have the same.
    pub model_bodies: Vec<String>,
    /// The ellipsoids in their bodies' frames, with their stiffnesses at
    /// the static trial's load (Pa/m).
    pub contact: ContactModel,
    /// Ground height above the plate surface, m.
    pub ground_height_m: f64,
    /// The placement at the static trial's poses.
    pub placement: PlacementReport,
    /// The refinement at those poses.
    pub refinement: Option<RefineReport>,
    /// Per ellipsoid, its share of the static trial's force over the fit
    /// frames: how well the static trial saw that pad (a pad the standing
    /// foot barely loads is barely seen). Empty in calibrations written
    /// before it was kept: every pad counts as well seen.
    #[serde(default)]
    pub load_share: Vec<f64>,
    /// Per ellipsoid, where it stood on the ground in the static trial
    /// (at the mean pose): the anchor of the per-trial scale fit
    /// ([`CalibrationPrior::fit_scale`]). Empty in calibrations written
    /// before it was kept: no scale is fitted.
    #[serde(default)]
    pub anchors: Vec<StandingAnchor>,
    /// Where the calibration came from: an opaque label (the service's
    /// trial id; the CLI leaves it empty).
    #[serde(default)]
    pub source: Option<String>,
    /// How well it fits.
    pub summary: CalibrationSummary,
}

/// What a calibration measured on its static trial.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CalibrationSummary {
    /// Marker set of the poses.
    pub marker_set: MarkerSet,
    /// Marker frames of the loaded window.
    pub frames: usize,
    /// Frames the poses and the sole were fitted on.
    pub fit_frames: usize,
    /// The model's coordinate names.
    pub coordinate_names: Vec<String>,
    /// The mean pose over the fit frames, model order (rad / m).
    pub mean_pose: Vec<f64>,
    /// RMS distance of the tracked markers from the model's over the fit
    /// frames, m.
    pub marker_rms_m: f64,
    /// Largest excursion of a tracked foot marker from its mean position, m.
    pub max_marker_excursion_m: f64,
    /// Mean plate force over the loaded window, N.
    pub mean_force_n: f64,
    /// That force over body weight, when the body mass was given.
    pub load_fraction_of_body_weight: Option<f64>,
    /// RMS pressure error of the refined sole over the fit frames, Pa.
    pub pressure_rms_pa: Option<f64>,
    /// RMS force error of the stiffness scale, N.
    pub force_rms_n: f64,
    /// Regions that got no pad (the standing foot did not load them).
    pub missing_regions: Vec<Region>,
    /// Things the user should know.
    pub warnings: Vec<String>,
}

/// Options of [`calibrate_sole`].
#[derive(Debug, Clone)]
pub struct CalibrateOptions {
    /// The model, the marker set, the contact options (as for estimates;
    /// the marker set defaults to the metadata's, `mo` for static trials).
    pub estimate: EstimateOptions,
    /// The patient's body mass, kg, for the load check.
    pub body_mass_kg: Option<f64>,
    /// Calibrate from a walking trial with the full marker set (the
    /// thesis' placement frame, docs/method.md 4.5) instead of a static one:
    /// no stillness or load check; the ten fit frames span the stance, so
    /// the sole is seen over the whole roll-over.
    pub from_walking: bool,
    /// Spread of the ln semi-axes about the quadric fits' in the static
    /// refinement (None: free). One standing pose shows each pad only
    /// near its lowest point, which fixes the pad's place and its
    /// curvature there but not its semi-axes one by one: free, they run
    /// to their bounds (a heel pad 0.3 m tall) and extrapolate badly to
    /// heel strike and push-off. Default [`DEFAULT_STATIC_AXIS_SD`].
    pub static_axis_sd: Option<f64>,
}

/// Default [`CalibrateOptions::static_axis_sd`]: a fifth either way of the
/// quadric fit's semi-axes (our choice, measured in docs/accuracy.md).
pub const DEFAULT_STATIC_AXIS_SD: f64 = 0.2;

impl Default for CalibrateOptions {
    fn default() -> Self {
        CalibrateOptions {
            estimate: EstimateOptions::default(),
            body_mass_kg: None,
            from_walking: false,
            static_axis_sd: Some(DEFAULT_STATIC_AXIS_SD),
        }
    }
}

/// How a calibrated estimate adapts the calibrated sole to the walking
/// trial (issue 16): the sole is refined against the stiffness frames'
/// pressure at poses solved with it, each parameter held near its
/// calibrated value by a Gaussian prior whose spread grows as the static
/// trial saw the pad less: sd = base sd x sqrt(`well_seen_share` / share),
/// capped, for a pad carrying `share` of the static force. A pad the
/// standing foot loads well (heel, metatarsal heads) keeps its calibrated
/// place; one it barely touched (toes, a high arch's midfoot) is fitted
/// mostly by the walking trial.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationPrior {
    /// Refine at all (false: the calibrated sole as is, stiffnesses scaled).
    pub refine: bool,
    /// Centre the estimator's prior (f_K, thesis 6.8) on the patient's
    /// standing pose from the static trial (its foot coordinates) instead
    /// of the model's neutral: the coordinates the PiGe markers barely see
    /// (midtarsal, TMT) are pulled towards where this patient's joints
    /// stand, not where the model's do (subjects stand a few degrees off
    /// the model's neutral).
    pub standing_prior: bool,
    /// Refine at the poses from the markers alone (as the uncalibrated
    /// pipeline's first round), not at poses solved with the calibrated
    /// sole (which carry its errors into the refinement).
    pub marker_poses: bool,
    /// Spread of a well-seen pad's centre, m; default 0.002.
    pub centre_sd_m: f64,
    /// Spread of its ln semi-axes; default 0.1.
    pub log_axis_sd: f64,
    /// Spread of its ln stiffness; default 1.0 (tissue stiffens with load:
    /// a standing foot's stiffness is not a walking one's).
    pub log_stiffness_sd: f64,
    /// The share of the static force above which a pad counts as well
    /// seen; default 0.15.
    pub well_seen_share: f64,
    /// Largest centre spread, m; default 0.03.
    pub max_centre_sd_m: f64,
    /// Largest ln semi-axis spread; default 1.0.
    pub max_log_axis_sd: f64,
    /// Fit each calibrated pad's self-similar scale on the walking trial
    /// (the one thing the static trial cannot tell; [`super::pad_scale`])
    /// before the refinement.
    pub fit_scale: bool,
}

impl Default for CalibrationPrior {
    fn default() -> Self {
        CalibrationPrior {
            refine: true,
            standing_prior: true,
            marker_poses: true,
            centre_sd_m: 0.002,
            log_axis_sd: 0.1,
            log_stiffness_sd: 1.0,
            well_seen_share: 0.15,
            max_centre_sd_m: 0.03,
            max_log_axis_sd: 1.0,
            fit_scale: true,
        }
    }
}

impl CalibrationPrior {
    /// Per ellipsoid, the spreads of its 7 parameters; `shares` per
    /// calibrated ellipsoid (missing: well seen); ellipsoids beyond them
    /// (filled from the walking trial) are free.
    fn spreads(&self, n: usize, calibrated: usize, shares: &[f64]) -> Vec<[f64; 7]> {
        (0..n)
            .map(|e| {
                if e >= calibrated {
                    return [f64::INFINITY; 7];
                }
                let share = shares.get(e).copied().unwrap_or(1.0).max(1e-4);
                let f = (self.well_seen_share / share).sqrt().max(1.0);
                let c = (self.centre_sd_m * f).min(self.max_centre_sd_m);
                let a = (self.log_axis_sd * f).min(self.max_log_axis_sd);
                [c, c, c, a, a, a, self.log_stiffness_sd]
            })
            .collect()
    }
}

/// How a walking trial used a calibration (in its result).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AppliedCalibration {
    /// [`Calibration::source`].
    pub source: Option<String>,
    /// The common factor the walking trial's force put on the calibrated
    /// stiffnesses.
    pub stiffness_scale: f64,
    /// Regions filled from the walking trial's own fit.
    pub filled_regions: Vec<Region>,
    /// The refinement of the calibrated sole against this trial's pressure
    /// ([`CalibrationPrior`]), if it ran.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub refinement: Option<RefineReport>,
    /// Per calibrated pad, the self-similar scale fitted on this trial
    /// ([`CalibrationPrior::fit_scale`]); empty when none was fitted.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub pad_scales: Vec<f64>,
}

impl Calibration {
    /// Reads `sole.json`, refusing another schema version.
    pub fn from_json(bytes: &[u8]) -> Result<Calibration, String> {
        let v: serde_json::Value =
            serde_json::from_slice(bytes).map_err(|e| format!("not a calibration: {e}"))?;
        match v.get("schema_version").and_then(|s| s.as_u64()) {
            Some(n) if n == u64::from(CALIBRATION_SCHEMA_VERSION) => {}
            Some(n) => {
                return Err(format!(
                    "calibration schema version {n}; this podokin reads {CALIBRATION_SCHEMA_VERSION}"
                ))
            }
            None => return Err("not a calibration: no schema_version".into()),
        }
        let c: Calibration =
            serde_json::from_value(v).map_err(|e| format!("not a calibration: {e}"))?;
        c.contact
            .validate()
            .map_err(|e| format!("calibration contact model: {e}"))?;
        Ok(c)
    }

    /// The calibration fits this model and foot.
    fn check_fits(&self, model: &Model, side: Side) -> Result<(), EstimateTrialError> {
        let bodies: Vec<&str> = model.bodies().iter().map(|b| b.name.as_str()).collect();
        let mismatch = |reason: String| EstimateTrialError::CalibrationMismatch { reason };
        if self.side != side {
            return Err(mismatch(format!(
                "the calibration is of the {:?} foot, the trial of the {side:?} foot",
                self.side
            )));
        }
        if bodies != self.model_bodies.iter().map(String::as_str).collect::<Vec<_>>() {
            return Err(mismatch(format!(
                "the calibration's model has bodies {:?}, the trial's {bodies:?}",
                self.model_bodies
            )));
        }
        Ok(())
    }
}

/// A static trial: the foot inside the plate, loaded, and still.
fn check_static_trial(
    ctx: &TrialContext,
    body_mass_kg: Option<f64>,
) -> Result<(f64, Option<f64>, f64), EstimateTrialError> {
    let grid = &ctx.input.pressure.grid;
    let (rows, cols) = (grid.rows, grid.cols);
    let mut edge = 0usize;
    for p in &ctx.obs.pressure_pa {
        for (c, v) in p.iter().enumerate() {
            let (r, k) = (c / cols.max(1), c % cols.max(1));
            if *v > 0.0 && (r == 0 || k == 0 || r + 1 == rows || k + 1 == cols) {
                edge += 1;
            }
        }
    }
    if edge > 0 {
        return Err(EstimateTrialError::FootOffPlate {
            loaded_edge_cells: edge,
        });
    }
    let n = ctx.obs.force_n.len().max(1) as f64;
    let mean_force_n = ctx.obs.force_n.iter().sum::<f64>() / n;
    let fraction = body_mass_kg
        .filter(|m| m.is_finite() && *m > 0.0)
        .map(|m| mean_force_n / (m * G_M_PER_S2));
    let too_light = match fraction {
        Some(f) => f < STATIC_MIN_LOAD_FRACTION,
        None => mean_force_n < STATIC_MIN_FORCE_N,
    };
    if too_light || !mean_force_n.is_finite() {
        return Err(EstimateTrialError::NoLoad {
            mean_force_n,
            fraction_of_body_weight: fraction,
        });
    }
    let mut worst = (0.0f64, String::new());
    for name in ctx.set.foot_markers() {
        let Some(id) = ctx.model.marker_id(name) else { continue };
        let samples: Vec<_> = ctx
            .obs
            .markers_m
            .iter()
            .filter_map(|f| f.get(id.0).copied().flatten())
            .collect();
        if samples.is_empty() {
            continue;
        }
        let mean = samples.iter().sum::<nalgebra::Vector3<f64>>() / samples.len() as f64;
        let far = samples.iter().map(|p| (p - mean).norm()).fold(0.0, f64::max);
        if far > worst.0 {
            worst = (far, name.to_string());
        }
    }
    if worst.0 > STATIC_MAX_MARKER_EXCURSION_M {
        return Err(EstimateTrialError::NotStill {
            marker: worst.1,
            excursion_m: worst.0,
        });
    }
    Ok((mean_force_n, fraction, worst.0))
}

/// The weights of the static poses: every marker of the full sets with the
/// default prior; a reduced set leans on the strong prior (module docs).
fn static_pose_weights(set: MarkerSet) -> Weights {
    if set.foot_markers().len() >= MarkerSet::Mo.foot_markers().len() {
        Weights {
            pressure: 0.0,
            markers: 1.0 - DEFAULT_PRIOR_WEIGHT,
            force: 0.0,
            prior: DEFAULT_PRIOR_WEIGHT,
        }
    } else {
        MARKER_ONLY_WEIGHTS
    }
}

/// The marker-only poses of the fit frames, with their RMS marker error.
fn static_poses(
    ctx: &TrialContext,
    weights: &Weights,
) -> Result<(Vec<Vec<f64>>, f64), EstimateTrialError> {
    let no_contact = ContactModel {
        ellipsoids: Vec::new(),
        damping_s_per_m: 0.0,
    };
    let est = Estimator::new(
        &ctx.model,
        &no_contact,
        &ctx.plate,
        0.0,
        ctx.set,
        *weights,
        DEFAULT_MARKER_SCALE_PER_M2,
        ctx.obs.force_scale_n,
    )
    .map_err(EstimateTrialError::Estimator)?;
    let mut ws: EstimatorWorkspace = est.workspace();
    let (mut qs, mut ss, mut count) = (Vec::with_capacity(ctx.picks.len()), 0.0, 0usize);
    for &i in &ctx.picks {
        let obs = FrameObservation {
            pressure_pa: None,
            markers_m: &ctx.obs.markers_m[i],
            vertical_force_n: None,
        };
        let start = crate::estimator::first_frame_start(&est, &obs, &mut ws)
            .map_err(super::map_est)?;
        let r = est
            .solve_frame(&obs, &start, weights, &[], &mut ws)
            .map_err(super::map_est)?;
        for m in est.tracked_markers() {
            if let Some(Some(d)) = r.marker_distance_m.get(m.0) {
                ss += d * d;
                count += 1;
            }
        }
        qs.push(r.q);
    }
    Ok((qs, (ss / count.max(1) as f64).sqrt()))
}

/// Calibrates the patient's sole from a static trial (module docs).
pub fn calibrate_sole(
    input: &TrialInput,
    opts: &CalibrateOptions,
) -> Result<Calibration, EstimateTrialError> {
    let mut times = StageTimes::default();
    let mut lap = Lap::start();
    let mut ctx = TrialContext::open(input, &opts.estimate, &mut |_| true, &mut lap, &mut times)?;
    let (mean_force_n, load_fraction, excursion) = if opts.from_walking {
        let n = ctx.obs.force_n.len().max(1) as f64;
        (ctx.obs.force_n.iter().sum::<f64>() / n, None, f64::NAN)
    } else {
        ctx.warnings.retain(|w| !w.starts_with("no complete stance"));
        check_static_trial(&ctx, opts.body_mass_kg)?
    };
    let copts = &opts.estimate.contact;
    let weights = static_pose_weights(ctx.set);
    let (pose_q, marker_rms_m) = static_poses(&ctx, &weights)?;
    let mut kin = KinematicsWorkspace::new(&ctx.model);
    let poses = ctx.poses_of(&pose_q, &mut kin)?;
    let plate_pose = input.setup.plate_pose;
    let cloud = stance_cloud(input.pressure, &ctx.stance, &plate_pose, &copts.virtual_points)?;
    let reports = quadric_fits(&cloud, &plate_pose, copts);
    let mid = pose_q.len() / 2;
    let (mut contact, missing_regions) = attach_fits(
        &reports,
        &ctx.model,
        &poses[mid],
        &ctx.plate,
        DEFAULT_STIFFNESS_PA_PER_M,
        InitialCentre::FittedFootprint,
    );
    if contact.ellipsoids.is_empty() {
        return Err(EstimateTrialError::ContactModel {
            message: "no region of the static trial's footprint gave an ellipsoid".into(),
        });
    }
    let frames: Vec<PlacementFrame> = poses
        .iter()
        .zip(&ctx.picks)
        .filter(|(_, &i)| ctx.obs.loaded(i))
        .map(|(p, &i)| PlacementFrame {
            body_to_world: p,
            measured_pa: &ctx.obs.pressure_pa[i],
        })
        .collect();
    let mut ground_m = 0.0;
    let placement = place_ellipsoids_on_frames(
        &mut contact,
        &ctx.plate,
        &frames,
        &mut ground_m,
        &PlacementOptions::default(),
    )
    .map_err(contact_err)?;
    if copts.refine_body_axes {
        super::stiffness::align_with_body_axes(&mut contact);
    }
    let refinement = refine_static(&mut ctx, copts, opts.static_axis_sd, &mut contact, ground_m, &poses, &mut kin)?;
    let sframes: Vec<StiffnessFrame> = poses
        .iter()
        .zip(&ctx.picks)
        .map(|(p, &i)| StiffnessFrame {
            body_to_world: p.clone(),
            measured_force_n: ctx.obs.force_n[i],
        })
        .collect();
    let force_rms_n = scale_stiffnesses_to_force(&mut ctx, &mut contact, &sframes, ground_m);
    let mut load_share = load_shares(&contact, &ctx.plate, &poses, ground_m)?;
    let mut missing_regions = missing_regions;
    drop_unseen_pads(&mut contact, &mut load_share, &mut missing_regions);
    if contact.ellipsoids.is_empty() {
        return Err(EstimateTrialError::ContactModel {
            message: "no pad of the static trial carries load".into(),
        });
    }
    if !missing_regions.is_empty() {
        ctx.warnings.push(format!(
            "the static trial loads no {missing_regions:?}: walking trials fill those regions from their own pressure"
        ));
    }
    let n = pose_q.len().max(1) as f64;
    let nq = ctx.model.coordinate_count();
    let mean_pose: Vec<f64> = (0..nq)
        .map(|j| pose_q.iter().map(|q| q[j]).sum::<f64>() / n)
        .collect();
    kin.update(&ctx.model, &mean_pose).map_err(kin_err)?;
    let level = ctx.plate.surface_height_m() + ground_m;
    let anchors = contact
        .ellipsoids
        .iter()
        .map(|e| e.standing_anchor(&kin.body_poses()[e.body.0], level))
        .collect();
    Ok(Calibration {
        schema_version: CALIBRATION_SCHEMA_VERSION,
        side: input.setup.side,
        model_bodies: ctx.model.bodies().iter().map(|b| b.name.clone()).collect(),
        contact,
        ground_height_m: ground_m,
        placement,
        load_share,
        anchors,
        source: None,
        summary: CalibrationSummary {
            marker_set: ctx.set,
            frames: ctx.frame_count(),
            fit_frames: pose_q.len(),
            coordinate_names: ctx.model.coordinates().iter().map(|c| c.name.clone()).collect(),
            mean_pose,
            marker_rms_m,
            max_marker_excursion_m: excursion,
            mean_force_n,
            load_fraction_of_body_weight: load_fraction,
            pressure_rms_pa: refinement.as_ref().map(|r| r.rms_error_pa),
            force_rms_n,
            missing_regions,
            warnings: ctx.warnings,
        },
        refinement,
    })
}

/// Drops the pads carrying less than [`MIN_PAD_LOAD_SHARE`] of the static
/// force; a region left without a pad joins `missing`.
fn drop_unseen_pads(contact: &mut ContactModel, share: &mut Vec<f64>, missing: &mut Vec<Region>) {
    let keep: Vec<bool> = share.iter().map(|s| *s >= MIN_PAD_LOAD_SHARE).collect();
    let mut k = keep.iter();
    contact.ellipsoids.retain(|_| *k.next().unwrap_or(&true));
    let mut k = keep.iter();
    share.retain(|_| *k.next().unwrap_or(&true));
    let total: f64 = share.iter().sum();
    if total > 0.0 {
        share.iter_mut().for_each(|s| *s /= total);
    }
    for r in Region::ALL {
        if !contact.ellipsoids.iter().any(|e| e.region == r) && !missing.contains(&r) {
            missing.push(r);
        }
    }
}

/// Each ellipsoid's share of the force summed over `poses`.
fn load_shares(
    contact: &ContactModel,
    plate: &crate::contact::ContactPlate,
    poses: &[Vec<nalgebra::Isometry3<f64>>],
    ground_m: f64,
) -> Result<Vec<f64>, EstimateTrialError> {
    let bodies = poses.first().map_or(0, |p| p.len());
    let mut force = vec![0.0; contact.ellipsoids.len()];
    for (e, f) in contact.ellipsoids.iter().zip(force.iter_mut()) {
        let single = ContactModel { ellipsoids: vec![e.clone()], damping_s_per_m: 0.0 };
        let mut ws = crate::contact::ContactWorkspace::new(&single, plate, bodies);
        for p in poses {
            *f += crate::contact::evaluate(&single, plate, p, ground_m, None, &mut ws)
                .map_err(contact_err)?
                .force_n;
        }
    }
    let total: f64 = force.iter().sum();
    Ok(force.iter().map(|f| if total > 0.0 { f / total } else { 0.0 }).collect())
}

/// The refinement of stage 4 at the static poses; the standing-sole prior
/// only for a reduced marker set (module docs).
#[allow(clippy::too_many_arguments)]
fn refine_static(
    ctx: &mut TrialContext,
    copts: &super::ContactBuildOptions,
    axis_sd: Option<f64>,
    contact: &mut ContactModel,
    ground_m: f64,
    poses: &[Vec<nalgebra::Isometry3<f64>>],
    kin: &mut KinematicsWorkspace,
) -> Result<Option<RefineReport>, EstimateTrialError> {
    if copts.refine_rounds == 0 {
        return Ok(None);
    }
    kin.update(&ctx.model, &vec![0.0; ctx.model.coordinate_count()])
        .map_err(kin_err)?;
    let neutral_poses = kin.body_poses().to_vec();
    let full_set = static_pose_weights(ctx.set).prior == DEFAULT_PRIOR_WEIGHT;
    let plane = copts
        .sole_plane_sd_m
        .filter(|_| !full_set)
        .map(|sd_m| crate::contact::SolePlane {
            body_to_world_at_neutral: &neutral_poses,
            sd_m,
        });
    let frames: Vec<RefineFrame> = poses
        .iter()
        .zip(&ctx.picks)
        .filter(|(_, &i)| ctx.obs.loaded(i))
        .map(|(p, &i)| RefineFrame {
            body_to_world: p,
            measured_pa: &ctx.obs.pressure_pa[i],
        })
        .collect();
    let prior = axis_sd.map(|s| {
        let free = f64::INFINITY;
        crate::contact::ParameterPrior::around(contact, vec![[free, free, free, s, s, s, free]; contact.ellipsoids.len()])
    });
    let mut trial = contact.clone();
    match crate::contact::refine_contact_with_priors(
        &mut trial,
        &ctx.plate,
        &frames,
        ground_m,
        &copts.refine,
        plane.as_ref(),
        prior.as_ref(),
    ) {
        Ok(r) => {
            *contact = trial;
            if let Some(w) = sole_plane_warning(plane.as_ref().map(|p| p.sd_m), r.sole_plane_rms_m) {
                ctx.warnings.push(w);
            }
            Ok(Some(r))
        }
        Err(e) => {
            ctx.warnings.push(format!(
                "contact refinement failed ({e}); the placed model is kept"
            ));
            Ok(None)
        }
    }
}

/// The prior centre of a calibrated estimate: the static trial's mean
/// pose on the foot coordinates (zero on the shank's, which the prior does
/// not hold). A model whose coordinates differ from the calibration's
/// gets the model's neutral.
pub(crate) fn standing_prior_centre(ctx: &TrialContext, cal: &Calibration) -> Vec<f64> {
    let names: Vec<&str> = ctx.model.coordinates().iter().map(|c| c.name.as_str()).collect();
    let same = names.len() == cal.summary.mean_pose.len()
        && names.iter().zip(&cal.summary.coordinate_names).all(|(a, b)| *a == b);
    let root = crate::model::BodyId(0);
    (0..names.len())
        .map(|j| {
            let foot = !ctx.model.coordinate_moves_body(crate::model::CoordId(j), root);
            if same && foot { cal.summary.mean_pose[j] } else { 0.0 }
        })
        .collect()
}

/// The walking trial's sole from a calibration (stages 3-4 of a calibrated
/// estimate): the calibrated ellipsoids and ground, regions the walking
/// trial loads but the calibration lacks filled from its own fit, the
/// stiffness frames' poses solved with that sole (both starts), s_M
/// balanced, and the stiffnesses scaled by one factor to the trial's force.
pub(crate) fn calibrated_sole(
    ctx: &mut TrialContext,
    opts: &EstimateOptions,
    cal: &Calibration,
    kin: &mut KinematicsWorkspace,
) -> Result<(FittedSole, AppliedCalibration), EstimateTrialError> {
    cal.check_fits(&ctx.model, ctx.input.setup.side)?;
    let mut contact = cal.contact.clone();
    let ground_m = cal.ground_height_m;
    let no_contact = ContactModel {
        ellipsoids: Vec::new(),
        damping_s_per_m: 0.0,
    };
    let marker_est = ctx.marker_only_estimator(&no_contact)?;
    let mut ws = marker_est.workspace();
    let mut marker_q = Vec::with_capacity(ctx.picks.len());
    for &i in &ctx.picks.clone() {
        marker_q.push(ctx.marker_pose(&marker_est, i, &mut ws)?);
    }
    let (filled, notes) =
        fill_missing_regions(ctx, opts, &mut contact, ground_m, kin, &marker_est, &mut ws)?;
    drop(ws);
    ctx.warnings.extend(notes);
    let calibrated = cal.contact.ellipsoids.len();
    let pad_scales = if opts.calibration_prior.fit_scale && cal.anchors.len() == calibrated {
        super::pad_scale::fit_pad_scales(ctx, &mut contact, &cal.anchors, ground_m, kin, &marker_q)?
    } else {
        Vec::new()
    };
    let refinement = if opts.calibration_prior.refine && opts.contact.refine_rounds > 0 {
        refine_on_trial(ctx, opts, cal, calibrated, &mut contact, ground_m, kin, &marker_q)?
    } else {
        None
    };
    let stiffness_before: Vec<f64> = contact.ellipsoids.iter().map(|e| e.stiffness_pa_per_m).collect();
    let init = super::stiffness::initial_marker_scale(opts.marker_scale)?;
    let (marker_scale, sframes) =
        balance_marker_scale(ctx, opts.marker_scale, &contact, ground_m, kin, &marker_q, init)?;
    let stiffness_rms_n = scale_stiffnesses_to_force(ctx, &mut contact, &sframes, ground_m);
    let stiffness_scale = contact
        .ellipsoids
        .first()
        .zip(stiffness_before.first())
        .map(|(e, k0)| e.stiffness_pa_per_m / k0)
        .unwrap_or(1.0);
    let n = contact.ellipsoids.len();
    Ok((
        FittedSole {
            reports: Vec::new(),
            contact,
            missing_regions: cal
                .summary
                .missing_regions
                .iter()
                .copied()
                .filter(|r| !filled.contains(r))
                .collect(),
            ground_m,
            placement: cal.placement.clone(),
            refinement: refinement.clone().or_else(|| cal.refinement.clone()),
            fitted: vec![true; n],
            stiffness_rms_n,
            marker_scale,
        },
        AppliedCalibration {
            source: cal.source.clone(),
            stiffness_scale,
            filled_regions: filled,
            refinement,
            pad_scales,
        },
    ))
}

/// The calibrated sole refined against the walking trial's stiffness
/// frames at poses solved with it ([`CalibrationPrior`]). A failed
/// refinement keeps the calibrated sole (and warns).
#[allow(clippy::too_many_arguments)]
fn refine_on_trial(
    ctx: &mut TrialContext,
    opts: &EstimateOptions,
    cal: &Calibration,
    calibrated: usize,
    contact: &mut ContactModel,
    ground_m: f64,
    kin: &mut KinematicsWorkspace,
    marker_q: &[Vec<f64>],
) -> Result<Option<RefineReport>, EstimateTrialError> {
    let s = if opts.calibration_prior.marker_poses {
        let mut frames = Vec::with_capacity(marker_q.len());
        for (q, &i) in marker_q.iter().zip(&ctx.picks) {
            kin.update(&ctx.model, q).map_err(kin_err)?;
            frames.push(StiffnessFrame { body_to_world: kin.body_poses().to_vec(), measured_force_n: ctx.obs.force_n[i] });
        }
        super::PickSolves { frames, ratios: Vec::new(), q: marker_q.to_vec() }
    } else {
        ctx.solve_picks(contact, ground_m, kin, DEFAULT_MARKER_SCALE_PER_M2, Some(marker_q), true)?
    };
    let frames: Vec<RefineFrame> = s
        .frames
        .iter()
        .zip(&ctx.picks)
        .filter(|(_, &i)| ctx.obs.loaded(i))
        .map(|(f, &i)| RefineFrame { body_to_world: &f.body_to_world, measured_pa: &ctx.obs.pressure_pa[i] })
        .collect();
    let sd = opts.calibration_prior.spreads(contact.ellipsoids.len(), calibrated, &cal.load_share);
    let prior = crate::contact::ParameterPrior::around(contact, sd);
    let mut trial = contact.clone();
    match crate::contact::refine_contact_with_priors(
        &mut trial,
        &ctx.plate,
        &frames,
        ground_m,
        &opts.contact.refine,
        None,
        Some(&prior),
    ) {
        Ok(r) => {
            *contact = trial;
            Ok(Some(r))
        }
        Err(e) => {
            ctx.warnings.push(format!("refining the calibrated sole on this trial failed ({e}); it is used as calibrated"));
            Ok(None)
        }
    }
}

/// The fallback of the module docs: each region the calibration has no pad
/// for, but which carries more than [`FILL_REGION_MIN_SHARE`] of the
/// walking trial's summed pressure, gets the walking trial's own quadric
/// fit, attached at the marker-only 50 % pose, placed alone against that
/// frame's pressure (the calibrated pads held), with the mean calibrated
/// stiffness. Returns the regions filled and the warnings.
fn fill_missing_regions(
    ctx: &TrialContext,
    opts: &EstimateOptions,
    contact: &mut ContactModel,
    ground_m: f64,
    kin: &mut KinematicsWorkspace,
    marker_est: &Estimator,
    ws: &mut EstimatorWorkspace,
) -> Result<(Vec<Region>, Vec<String>), EstimateTrialError> {
    let masks = &ctx.stance.analysis.masks.regions;
    let mut share = [0.0f64; 4];
    for p in &ctx.obs.pressure_pa {
        for (v, r) in p.iter().zip(masks) {
            if let Some(r) = r {
                share[r.index()] += v.max(0.0);
            }
        }
    }
    let total: f64 = share.iter().sum();
    let missing: Vec<Region> = Region::ALL
        .into_iter()
        .filter(|r| !contact.ellipsoids.iter().any(|e| e.region == *r))
        .filter(|r| total > 0.0 && share[r.index()] / total > FILL_REGION_MIN_SHARE)
        .collect();
    if missing.is_empty() {
        return Ok((missing, Vec::new()));
    }
    let plate_pose = ctx.input.setup.plate_pose;
    let cloud = stance_cloud(ctx.input.pressure, &ctx.stance, &plate_pose, &opts.contact.virtual_points)?;
    let reports: Vec<_> = quadric_fits(&cloud, &plate_pose, &opts.contact)
        .into_iter()
        .filter(|r| missing.contains(&r.region))
        .collect();
    let mid = ctx.frame_count() / 2;
    let q_mid = ctx.marker_pose(marker_est, mid, ws)?;
    kin.update(&ctx.model, &q_mid).map_err(kin_err)?;
    let k_mean = contact.ellipsoids.iter().map(|e| e.stiffness_pa_per_m).sum::<f64>()
        / contact.ellipsoids.len().max(1) as f64;
    let (mut extra, _) = attach_fits(
        &reports,
        &ctx.model,
        kin.body_poses(),
        &ctx.plate,
        k_mean,
        InitialCentre::FittedFootprint,
    );
    let filled: Vec<Region> = extra.ellipsoids.iter().map(|e| e.region).collect();
    if filled.is_empty() {
        return Ok((filled, Vec::new()));
    }
    let mut notes = Vec::new();
    let frames = [PlacementFrame {
        body_to_world: kin.body_poses(),
        measured_pa: &ctx.obs.pressure_pa[mid],
    }];
    let mut ground = ground_m;
    // placed alone: the calibrated pads and the ground stay as calibrated
    if let Err(e) = place_ellipsoids_on_frames(
        &mut extra,
        &ctx.plate,
        &frames,
        &mut ground,
        &PlacementOptions::default(),
    ) {
        notes.push(format!("placing the filled regions failed ({e}); they stay where fitted"));
    }
    contact.ellipsoids.extend(extra.ellipsoids);
    notes.push(format!(
        "the calibration has no pad under {filled:?} (the standing foot did not load it); this trial's own fit fills it"
    ));
    Ok((filled, notes))
}
