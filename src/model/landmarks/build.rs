//! Assembling the model from the landmark geometry: joints from the body
//! frames and axes, everything else carried over from the reference model by
//! per-body similarities (the parent module's docs give the rules).

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, UnitQuaternion, UnitVector3, Vector3};
use serde::Serialize;

use super::{foot_geometry, foot_structure, landmarks_of, unit_scale, FootGeometry, LandmarkError, LandmarkSet, Points, COLLINEAR_SINE, LANDMARKS_SCHEMA};
use crate::model::segments::SegmentProperties;
use crate::model::{BodyId, KinematicsWorkspace, Model};

/// What the builder needs besides the landmarks.
#[derive(Debug, Clone, Copy)]
pub struct BuildOptions<'a> {
    /// The model whose coordinates, markers, ligaments and contact slots are
    /// carried over (the built-in model by default in the CLI). Mirrored
    /// first when the landmarks are of the other foot.
    pub reference: &'a Model,
    /// CT mass properties per body ([`SegmentProperties`], scan frame = the
    /// landmarks' frame, m); bodies absent here keep the reference's, scaled.
    pub masses: Option<&'a [SegmentProperties]>,
}

/// How each body was built.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BodyReport {
    /// Body name.
    pub body: String,
    /// Scale of the reference -> patient similarity (1 = same size).
    pub scale: f64,
    /// RMS residual of that similarity over the body's landmarks, mm: how far
    /// the patient's bone differs from a scaled copy of the reference.
    pub fit_rms_mm: f64,
    /// `scan` when the mass properties came from [`BuildOptions::masses`],
    /// `reference` when carried over.
    pub masses_from: &'static str,
}

/// What [`build_from_landmarks`] did, body by body.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BuildReport {
    /// Per body, in model order.
    pub bodies: Vec<BodyReport>,
}

/// The landmarks each body's similarity is fitted on: its own and those of
/// the joints it takes part in (at least three non-collinear points each).
const BODY_POINTS: [&[&str]; 6] = [
    &["knee_medial_condyle", "knee_lateral_condyle", "medial_malleolus_tip", "lateral_malleolus_tip"],
    &["medial_malleolus_tip", "lateral_malleolus_tip", "talar_neck_superomedial", "talar_head_superomedial", "posterior_facet_centre", "middle_facet_centre", "anterior_facet_centre", "trochlear_process_tip"],
    &["posterior_facet_centre", "middle_facet_centre", "anterior_facet_centre", "trochlear_process_tip", "calcaneus_posterolateral_corner", "calcaneus_lateral_process_tip", "midtarsal_longitudinal_posterior", "calcaneus_posterior", "calcaneus_plantar", "talonavicular_medial", "calcaneocuboid_lateral"],
    &["talonavicular_medial", "calcaneocuboid_lateral", "midtarsal_longitudinal_anterior", "navicular_tuberosity", "ray5_axis_posterior", "talar_head_superomedial", "mt1_base_medial", "mt5_base_lateral"],
    &["mt1_base_medial", "mt5_base_lateral", "mt3_base_dorsum", "ray5_axis_anterior", "mt2_head", "mt1_head_plantar", "mt5_head_plantar", "mtp1_medial", "mtp5_lateral"],
    &["mtp1_medial", "mtp5_lateral", "hallux_tip"],
];

/// `y = scale * rotation * x + translation`.
#[derive(Debug, Clone, Copy)]
struct Similarity {
    rotation: UnitQuaternion<f64>,
    scale: f64,
    translation: Vector3<f64>,
    rms: f64,
}

impl Similarity {
    fn apply(&self, x: &Point3<f64>) -> Point3<f64> {
        Point3::from(self.rotation * x.coords * self.scale + self.translation)
    }
}

/// Umeyama (1991) least-squares similarity from `src` to `dst` (same order):
/// `Sigma = (1/n) sum (y - ybar)(x - xbar)^T = U D V^T`,
/// `R = U S V^T` with `S = diag(1, 1, sign det(U V^T))`,
/// `s = tr(D S) / var(x)`, `t = ybar - s R xbar`. Refuses collinear points.
fn fit_similarity(src: &[Point3<f64>], dst: &[Point3<f64>], body: &str, names: &[&str]) -> Result<Similarity, LandmarkError> {
    let n = src.len() as f64;
    let mean = |ps: &[Point3<f64>]| ps.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n;
    let (xbar, ybar) = (mean(src), mean(dst));
    let mut sigma = Matrix3::zeros();
    let mut var_x = 0.0;
    for (x, y) in src.iter().zip(dst) {
        sigma += (y.coords - ybar) * (x.coords - xbar).transpose() / n;
        var_x += (x.coords - xbar).norm_squared() / n;
    }
    // Bounded iterations: a degenerate matrix must not spin.
    let svd = sigma.try_svd(true, true, f64::EPSILON, 1000);
    let (Some(u), Some(v_t), Some(d)) = (svd.as_ref().and_then(|s| s.u), svd.as_ref().and_then(|s| s.v_t), svd.as_ref().map(|s| s.singular_values)) else {
        return Err(LandmarkError::Degenerate { what: format!("{body}'s landmarks"), message: "no similarity fits them".into() });
    };
    let mut d = d;
    let order_ok = d[0] > 0.0 && d.iter().filter(|&&x| x > COLLINEAR_SINE * d.max()).count() >= 2;
    if !order_ok || var_x <= 0.0 {
        return Err(LandmarkError::Collinear { a: names[0].into(), b: names[1].into(), c: format!("the rest of {body}'s landmarks {:?}", &names[2..]) });
    }
    let flip = if (u * v_t).determinant() < 0.0 { -1.0 } else { 1.0 };
    let s = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, flip));
    let r = u * s * v_t;
    // The smallest singular value pairs with the flipped axis (nalgebra sorts them descending).
    d[2] *= flip;
    let scale = d.sum() / var_x;
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let translation = ybar - rotation * xbar * scale;
    let sim = Similarity { rotation, scale, translation, rms: 0.0 };
    let rms = (src.iter().zip(dst).map(|(x, y)| (sim.apply(x) - y).norm_squared()).sum::<f64>() / n).sqrt();
    Ok(Similarity { rms, ..sim })
}

/// The frame change landmark frame -> lab, checked proper and orthonormal.
fn frame_to_lab(set: &LandmarkSet, scale: f64) -> Result<Isometry3<f64>, LandmarkError> {
    let Some(f) = &set.frame_to_lab else { return Ok(Isometry3::identity()) };
    let r = Matrix3::from_fn(|i, j| f.rotation[i][j]);
    let err = (r.transpose() * r - Matrix3::identity()).abs().max();
    if !(err < 1e-6 && r.determinant() > 0.0) {
        return Err(LandmarkError::Field { field: "frame_to_lab.rotation".into(), message: "not a proper rotation matrix (orthonormal rows, determinant +1)".into() });
    }
    let t = Vector3::from(f.translation) * scale;
    if t.iter().any(|v| !v.is_finite()) {
        return Err(LandmarkError::Field { field: "frame_to_lab.translation".into(), message: "not finite".into() });
    }
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Ok(Isometry3::from_parts(t.into(), rotation))
}

/// The per-body similarities reference -> patient.
fn similarities(reference: &LandmarkSet, patient: &LandmarkSet) -> Result<Vec<Similarity>, LandmarkError> {
    let (r, p) = (Points { set: reference, scale: 1e-3 }, Points { set: patient, scale: unit_scale(patient)? });
    let bodies = ["shank", "talus", "calcaneus", "midfoot", "forefoot", "toes"];
    BODY_POINTS
        .iter()
        .zip(bodies)
        .map(|(names, body)| {
            let src = names.iter().map(|n| r.get(n)).collect::<Result<Vec<_>, _>>()?;
            let dst = names.iter().map(|n| p.get(n)).collect::<Result<Vec<_>, _>>()?;
            fit_similarity(&src, &dst, body, names)
        })
        .collect()
}

/// Builds the patient's model from `set` (module docs of the parent).
pub fn build_from_landmarks(set: &LandmarkSet, opts: BuildOptions) -> Result<(Model, BuildReport), LandmarkError> {
    if set.schema != LANDMARKS_SCHEMA {
        return Err(LandmarkError::Field { field: "schema".into(), message: format!("'{}': expected {LANDMARKS_SCHEMA}", set.schema) });
    }
    let reference = if set.side == opts.reference.side { opts.reference.clone() } else { opts.reference.mirrored() };
    let order = foot_structure(&reference)?;
    if reference.bodies().len() != order.len() {
        return Err(LandmarkError::Reference(format!("{} bodies: the builder makes the six-body foot model", reference.bodies().len())));
    }
    let geometry = foot_geometry(set)?;
    let sims = similarities(&landmarks_of(&reference)?, set)?;
    let to_lab = frame_to_lab(set, unit_scale(set)?)?;
    let mut ws = KinematicsWorkspace::new(&reference);
    ws.update(&reference, &vec![0.0; reference.coordinate_count()]).map_err(|e| LandmarkError::Reference(e.to_string()))?;
    let ref_world: Vec<Isometry3<f64>> = (0..order.len()).map(|b| *ws.body_to_world(BodyId(b)).expect("body")).collect();
    let slot = |b: BodyId| order.iter().position(|o| *o == b).expect("foot body");
    let carry = Carry { ref_world: &ref_world, new_frames: &geometry.body_frames, sims: &sims, slot: &slot };
    let mut parts = reference.to_parts();
    parts.name = format!("{} built from landmarks", reference.name);
    set_joints(&mut parts, &geometry, &order, &to_lab);
    for m in &mut parts.markers {
        m.position_in_body = carry.point(m.body, &m.position_in_body);
    }
    for (l, i) in parts.ligaments.iter_mut().zip(0..) {
        let old = ws.ligament_length(&reference, i).unwrap_or(l.rest_length);
        let world: Vec<Point3<f64>> = l.path.iter().map(|p| carry.to_patient(p.body, &p.position_in_body)).collect();
        let new: f64 = world.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
        for p in &mut l.path {
            p.position_in_body = carry.point(p.body, &p.position_in_body);
        }
        l.rest_length *= if old > 0.0 { new / old } else { 1.0 };
    }
    for s in &mut parts.contact_slots {
        s.initial_centre_in_body = carry.point(s.body, &s.initial_centre_in_body);
        if let Some(e) = &mut s.ellipsoid {
            e.centre_in_body = carry.point(s.body, &e.centre_in_body);
            e.axes_in_body = carry.relative_rotation(s.body) * e.axes_in_body;
            e.semi_axes *= sims[slot(s.body)].scale;
        }
    }
    let report = set_masses(&mut parts, &carry, &order, opts.masses)?;
    Ok((Model::new(parts)?, report))
}

/// Ground joint at the shank frame (then to the lab); each foot joint's
/// frame in its parent from the two body frames; axes in the joint frame.
fn set_joints(parts: &mut crate::model::ModelParts, g: &FootGeometry, order: &[BodyId; 6], to_lab: &Isometry3<f64>) {
    let mut k = 0;
    for (i, b) in order.iter().enumerate() {
        let joint = &mut parts.joints[b.0];
        joint.frame_in_child = Isometry3::identity();
        if i == 0 {
            joint.frame_in_parent = to_lab * g.body_frames[0];
            continue;
        }
        joint.frame_in_parent = g.body_frames[i - 1].inverse() * g.body_frames[i];
        for axis in &mut joint.rotations {
            axis.axis = UnitVector3::new_normalize(g.body_frames[i].rotation.inverse() * g.axes[k]);
            k += 1;
        }
    }
}

/// Carries points and frames from the reference's bodies to the patient's.
struct Carry<'a> {
    ref_world: &'a [Isometry3<f64>],
    new_frames: &'a [Isometry3<f64>; 6],
    sims: &'a [Similarity],
    slot: &'a dyn Fn(BodyId) -> usize,
}

impl Carry<'_> {
    /// A reference body point in the patient's landmark frame.
    fn to_patient(&self, body: BodyId, p: &Point3<f64>) -> Point3<f64> {
        self.sims[(self.slot)(body)].apply(&(self.ref_world[body.0] * p))
    }
    /// A reference body point in the patient's body frame.
    fn point(&self, body: BodyId, p: &Point3<f64>) -> Point3<f64> {
        self.new_frames[(self.slot)(body)].inverse_transform_point(&self.to_patient(body, p))
    }
    /// Reference body axes -> patient body axes.
    fn relative_rotation(&self, body: BodyId) -> UnitQuaternion<f64> {
        let i = (self.slot)(body);
        self.new_frames[i].rotation.inverse() * self.sims[i].rotation * self.ref_world[body.0].rotation
    }
}

/// Mass properties: from the scan where given, else the reference's carried
/// (mass x s^3, inertia x s^5 rotated into the new body axes).
fn set_masses(parts: &mut crate::model::ModelParts, carry: &Carry, order: &[BodyId; 6], scan: Option<&[SegmentProperties]>) -> Result<BuildReport, LandmarkError> {
    if let Some(scan) = scan {
        if let Some(unknown) = scan.iter().find(|s| !parts.bodies.iter().any(|b| b.name == s.body)) {
            return Err(LandmarkError::Masses(format!("segment '{}' is not a body of the model", unknown.body)));
        }
    }
    let mut report = Vec::new();
    for b in order {
        let i = (carry.slot)(*b);
        let sim = carry.sims[i];
        let body = &mut parts.bodies[b.0];
        let from_scan = scan.and_then(|s| s.iter().find(|s| s.body == body.name));
        if let Some(seg) = from_scan {
            let (mass, com, inertia) = seg.in_body_frame(&carry.new_frames[i]);
            (body.mass, body.com_in_body, body.inertia_about_com) = (mass, com, inertia);
        } else {
            let r = carry.relative_rotation(*b).to_rotation_matrix();
            body.com_in_body = carry.point(*b, &Point3::from(body.com_in_body)).coords;
            body.inertia_about_com = r.matrix() * body.inertia_about_com * r.matrix().transpose() * sim.scale.powi(5);
            body.mass *= sim.scale.powi(3);
        }
        report.push(BodyReport { body: body.name.clone(), scale: sim.scale, fit_rms_mm: sim.rms * 1e3, masses_from: if from_scan.is_some() { "scan" } else { "reference" } });
    }
    Ok(BuildReport { bodies: report })
}
