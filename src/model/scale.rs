//! Scaling the model to a subject.
//!
//! Each body b gets a scale vector `S_b = (s_x, s_y, s_z)` along its own axes.
//! Everything fixed in body b (centre of mass, markers, ligament points,
//! contact centres and ellipsoid centres, the joint frame in the child) is
//! multiplied component-wise by `S_b`; a joint frame's position in its parent
//! by `S_parent` (the ground joint's by the shank's factor, so the standing
//! knee height scales too). Joint axes and frame orientations are kept (as in
//! OpenSim's scale tool). Known limit: with anisotropic factors an oblique
//! axis keeps its direction although the bone shape changes.
//!
//! Masses: with a body mass M, the shank gets 0.0465 M and the five foot
//! bodies share 0.0145 M in the model's proportions (Winter 2009, Table 4.1);
//! without M each mass scales with its volume `s_x s_y s_z`. Inertias follow
//! the scaled mass distribution: with the second moment
//! `C = tr(I)/2 * 1 - I`, `C' = (m'/m) S C S` and `I' = tr(C') * 1 - C'`.
//! Ligament rest lengths scale with their path length at the default pose
//! (as OpenSim scales ligament resting lengths).
//!
//! Foot scale factors: along x (length) `(L_subject - t) / (L_model - t)`
//! with `t` = [`HALLUX_TIP_BEYOND_DFI_M`] (the marker-based part of the
//! footprint scales, the tip allowance does not), along z (width)
//! `W_subject / W_model`, along y (height) the length factor (geometric
//! similarity; a footprint says nothing about height). The shank scales
//! uniformly with the length factor (foot length and shank length are both
//! proportional to stature: 0.152 H and 0.246 H, Winter 2009).

use super::{FootBodies, KinematicsWorkspace, Model, ModelParts};
use crate::recording::MarkerTrajectories;
use nalgebra::{Matrix3, Point3, Vector3};

/// The distal phalanx I beyond the DFI marker, m: half the ~25 mm length of
/// the hallux's distal phalanx (Kelikian 2011, Sarrafian's Anatomy of the
/// Foot and Ankle), the marker sitting on its middle.
pub const HALLUX_TIP_BEYOND_DFI_M: f64 = 0.0125;

/// Winter (2009) Table 4.1 mass fractions of body mass.
const FOOT_MASS_FRACTION: f64 = 0.0145;
const SHANK_MASS_FRACTION: f64 = 0.0465;

/// A subject's foot as measured from the pressure footprint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FootDimensions {
    /// Heel-to-toe footprint length, m.
    pub length_m: f64,
    /// Footprint width across the metatarsal heads, m.
    pub width_m: f64,
    /// Body mass, kg (None: masses scale with volume).
    pub body_mass_kg: Option<f64>,
}

/// Why a model could not be scaled.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScaleError {
    /// The model lacks the six foot bodies or the markers defining its footprint.
    #[error("the model has no {0}")]
    MissingPart(String),
    /// A measurement that is not a positive finite number.
    #[error("{what} must be positive and finite, got {value}")]
    BadMeasurement { what: &'static str, value: f64 },
    /// A scale factor outside 0.5-2 (a wrong unit or a wrong marker, not a foot).
    #[error("{what} scale factor {factor:.3} is outside 0.5..2: check units and markers")]
    Implausible { what: &'static str, factor: f64 },
    /// The static trial lacks the markers a measurement needs in every frame.
    #[error("static trial: marker {0} missing in every frame")]
    MarkerMissing(String),
    /// The scaled model is invalid (should not happen for a valid model).
    #[error("scaled model: {0}")]
    Model(String),
}

fn positive(what: &'static str, v: f64) -> Result<f64, ScaleError> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(ScaleError::BadMeasurement { what, value: v })
    }
}

fn plausible(what: &'static str, f: f64) -> Result<f64, ScaleError> {
    if (0.5..=2.0).contains(&f) {
        Ok(f)
    } else {
        Err(ScaleError::Implausible { what, factor: f })
    }
}

fn foot_bodies(model: &Model) -> Result<FootBodies, ScaleError> {
    model.foot_bodies().ok_or_else(|| {
        ScaleError::MissingPart("shank/talus/calcaneus/midfoot/forefoot/toes bodies".into())
    })
}

/// The model's own footprint `[length, width]`, m, at default coordinates:
/// length from the heel marker CCrD to the DFI marker plus
/// [`HALLUX_TIP_BEYOND_DFI_M`], width the z span of CMTI and CMTV (skin
/// markers on the widest part of the forefoot).
pub fn model_footprint(model: &Model) -> Result<[f64; 2], ScaleError> {
    let mut ws = KinematicsWorkspace::new(model);
    ws.update(model, &model.default_coordinates())
        .map_err(|e| ScaleError::Model(e.to_string()))?;
    let get = |n: &str| -> Result<Point3<f64>, ScaleError> {
        let id = model
            .marker_id(n)
            .ok_or_else(|| ScaleError::MissingPart(format!("marker {n}")))?;
        ws.marker_in_world(id)
            .map_err(|e| ScaleError::Model(e.to_string()))
    };
    let length = (get("DFI")?.x - get("CCrD")?.x) + HALLUX_TIP_BEYOND_DFI_M;
    let width = (get("CMTV")?.z - get("CMTI")?.z).abs();
    Ok([length, width])
}

/// Scales `model` with one scale vector per body and the mass rule of the module docs.
fn scale_bodies(
    model: &Model,
    factors: &[Vector3<f64>],
    body_mass_kg: Option<f64>,
) -> Result<Model, ScaleError> {
    let fb = foot_bodies(model)?;
    let mut parts: ModelParts = model.to_parts();
    let f = |b: usize| factors.get(b).copied().unwrap_or(Vector3::repeat(1.0));
    let foot_ids = [fb.talus, fb.calcaneus, fb.midfoot, fb.forefoot, fb.toes];
    let foot_mass: f64 = foot_ids
        .iter()
        .filter_map(|b| model.bodies().get(b.0))
        .map(|b| b.mass)
        .sum();
    for (k, b) in parts.bodies.iter_mut().enumerate() {
        let s = f(k);
        let new_mass = match body_mass_kg {
            Some(m) if k == fb.shank.0 => SHANK_MASS_FRACTION * m,
            Some(m) if foot_ids.iter().any(|x| x.0 == k) && foot_mass > 0.0 => {
                FOOT_MASS_FRACTION * m * b.mass / foot_mass
            }
            _ => b.mass * s.x * s.y * s.z,
        };
        let c = Matrix3::identity() * (b.inertia_about_com.trace() / 2.0) - b.inertia_about_com;
        let ratio = if b.mass > 0.0 { new_mass / b.mass } else { 0.0 };
        let sm = Matrix3::from_diagonal(&s);
        let c2 = sm * c * sm * ratio;
        b.inertia_about_com = Matrix3::identity() * c2.trace() - c2;
        b.mass = new_mass;
        b.com_in_body.component_mul_assign(&s);
    }
    for j in parts.joints.iter_mut() {
        let sp = match j.parent {
            Some(p) => f(p.0),
            None => f(fb.shank.0),
        };
        j.frame_in_parent
            .translation
            .vector
            .component_mul_assign(&sp);
        j.frame_in_child
            .translation
            .vector
            .component_mul_assign(&f(j.child.0));
    }
    for m in parts.markers.iter_mut() {
        m.position_in_body.coords.component_mul_assign(&f(m.body.0));
    }
    for l in parts.ligaments.iter_mut() {
        for p in l.path.iter_mut() {
            p.position_in_body.coords.component_mul_assign(&f(p.body.0));
        }
    }
    for s in parts.contact_slots.iter_mut() {
        s.initial_centre_in_body
            .coords
            .component_mul_assign(&f(s.body.0));
        if let Some(e) = &mut s.ellipsoid {
            e.centre_in_body.coords.component_mul_assign(&f(s.body.0));
        }
    }
    // Rest lengths scale with the path length at the default pose.
    let q0 = model.default_coordinates();
    let mut ws_old = KinematicsWorkspace::new(model);
    ws_old
        .update(model, &q0)
        .map_err(|e| ScaleError::Model(e.to_string()))?;
    let provisional = Model::new(parts.clone()).map_err(|e| ScaleError::Model(e.to_string()))?;
    let mut ws_new = KinematicsWorkspace::new(&provisional);
    ws_new
        .update(&provisional, &q0)
        .map_err(|e| ScaleError::Model(e.to_string()))?;
    for (k, l) in parts.ligaments.iter_mut().enumerate() {
        if let (Some(a), Some(b)) = (
            ws_old.ligament_length(model, k),
            ws_new.ligament_length(&provisional, k),
        ) {
            if a > 0.0 {
                l.rest_length *= b / a;
            }
        }
    }
    Model::new(parts).map_err(|e| ScaleError::Model(e.to_string()))
}

/// Scales the model to a footprint (and body mass); see the module docs.
pub fn scale_to_foot(model: &Model, dims: &FootDimensions) -> Result<Model, ScaleError> {
    let length = positive("foot length", dims.length_m)?;
    let width = positive("foot width", dims.width_m)?;
    if let Some(m) = dims.body_mass_kg {
        positive("body mass", m)?;
    }
    let fb = foot_bodies(model)?;
    let [l0, w0] = model_footprint(model)?;
    // The hallux tip allowance is soft tissue beyond the DFI marker: kept, not scaled.
    let tip = HALLUX_TIP_BEYOND_DFI_M;
    let sl = plausible("foot length", (length - tip) / (l0 - tip))?;
    let sw = plausible("foot width", width / w0)?;
    let mut factors = vec![Vector3::new(sl, sl, sw); model.bodies().len()];
    if let Some(f) = factors.get_mut(fb.shank.0) {
        *f = Vector3::repeat(sl);
    }
    scale_bodies(model, &factors, dims.body_mass_kg)
}

/// Mean position of a marker over the frames where it is present.
fn mean_marker(trial: &MarkerTrajectories, name: &str) -> Result<Vector3<f64>, ScaleError> {
    let m = trial
        .marker_index(name)
        .ok_or_else(|| ScaleError::MarkerMissing(name.into()))?;
    let n = trial.names.len();
    let mut sum = Vector3::zeros();
    let mut count = 0usize;
    for k in 0..trial.frame_count() {
        if let Some(Some(p)) = trial.positions_m.get(k * n + m) {
            if p.iter().all(|v| v.is_finite()) {
                sum += Vector3::from(*p);
                count += 1;
            }
        }
    }
    if count == 0 {
        return Err(ScaleError::MarkerMissing(name.into()));
    }
    Ok(sum / count as f64)
}

/// The scale factors a static trial gave, and which measurements they came from.
#[derive(Debug, Clone, PartialEq)]
pub struct StaticScaleReport {
    /// Foot length factor, from the CCrD-DFI distance.
    pub foot_length: f64,
    /// Foot width factor, from the CMTI-CMTV distance (the length factor when absent).
    pub foot_width: f64,
    /// Shank factor, from the EPILB-LM distance (the length factor when absent).
    pub shank: f64,
}

/// Scales the model from a static standing trial (marker names are the
/// thesis' names: apply `marker_map` first). Marker pair distances, averaged
/// over the frames, against the model's at default coordinates:
/// foot length CCrD-DFI (required), width CMTI-CMTV, shank EPILB-LM.
/// Markers are not re-placed onto the subject (OpenSim's marker-placement
/// step needs inverse kinematics: the estimator's job).
pub fn scale_to_static_trial(
    model: &Model,
    trial: &MarkerTrajectories,
    body_mass_kg: Option<f64>,
) -> Result<(Model, StaticScaleReport), ScaleError> {
    if let Some(m) = body_mass_kg {
        positive("body mass", m)?;
    }
    let fb = foot_bodies(model)?;
    let mut ws = KinematicsWorkspace::new(model);
    ws.update(model, &model.default_coordinates())
        .map_err(|e| ScaleError::Model(e.to_string()))?;
    let model_dist = |a: &str, b: &str| -> Result<f64, ScaleError> {
        let pa = model
            .marker_id(a)
            .and_then(|m| ws.marker_in_world(m).ok())
            .ok_or_else(|| ScaleError::MissingPart(format!("marker {a}")))?;
        let pb = model
            .marker_id(b)
            .and_then(|m| ws.marker_in_world(m).ok())
            .ok_or_else(|| ScaleError::MissingPart(format!("marker {b}")))?;
        Ok((pa - pb).norm())
    };
    let trial_dist = |a: &str, b: &str| -> Result<f64, ScaleError> {
        Ok((mean_marker(trial, a)? - mean_marker(trial, b)?).norm())
    };
    let factor = |what: &'static str, a: &str, b: &str| -> Result<f64, ScaleError> {
        plausible(
            what,
            positive(what, trial_dist(a, b)?)? / positive(what, model_dist(a, b)?)?,
        )
    };
    let sl = factor("foot length", "CCrD", "DFI")?;
    let sw = match factor("foot width", "CMTI", "CMTV") {
        Ok(f) => f,
        Err(ScaleError::MarkerMissing(_)) => sl,
        Err(e) => return Err(e),
    };
    let ss = match factor("shank", "EPILB", "LM") {
        Ok(f) => f,
        Err(ScaleError::MarkerMissing(_)) => sl,
        Err(e) => return Err(e),
    };
    let mut factors = vec![Vector3::new(sl, sl, sw); model.bodies().len()];
    if let Some(f) = factors.get_mut(fb.shank.0) {
        *f = Vector3::repeat(ss);
    }
    let scaled = scale_bodies(model, &factors, body_mass_kg)?;
    Ok((
        scaled,
        StaticScaleReport {
            foot_length: sl,
            foot_width: sw,
            shank: ss,
        },
    ))
}
