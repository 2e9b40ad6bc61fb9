//! A patient's own foot model from anatomical landmarks (thesis chapter 3.3.2;
//! issue 20 item 1; the rules are written up in docs/model-building.md).
//!
//! A [`LandmarkSet`] holds, per bone, named points picked on the CT's bone
//! meshes, in one frame (the scan's, or the lab's). [`build_from_landmarks`]
//! turns it into a [`Model`]:
//!
//! - **Joint centres** (the child bodies' origins): the knee is the midpoint
//!   of the tibial condyles, the ankle the midpoint of the malleolar tips
//!   (table 3.1 "centre of the ankle joint (medium point)"), the subtalar
//!   centre the centre of the sphere through the four calcaneal facet points
//!   (table 3.1), the midtarsal, tarsometatarsal and metatarsophalangeal
//!   centres the midpoints of their medial and lateral joint-line points.
//! - **Body axes**: one foot frame, shared by every foot bone at the scan
//!   pose, as ISB does for the ankle complex (Wu G et al. (2002) J Biomech
//!   35:543-548: the tibia/fibula, talus and calcaneus frames coincide in the
//!   neutral pose): `y` the normal of the plantar plane through the plantar
//!   calcaneus and the 1st and 5th metatarsal heads, towards the ankle; `x`
//!   the heel -> 2nd metatarsal head line projected onto that plane
//!   (forward); `z = x × y` (to the right on either foot). The shank's `y`
//!   runs from the ankle centre to the knee centre (ISB's long axis), its `x`
//!   is the foot's `x` made perpendicular to it, `z = x × y`.
//! - **Joint axes**: each from two landmarks, `side * (second - first)`
//!   normalised, `side` = +1 right, -1 left (an axis is a pseudovector: the
//!   sign keeps every coordinate's anatomical meaning on the mirrored foot,
//!   as [`Model::mirrored`] does). The MTP abduction axis is
//!   `side * (flexion axis × (hallux tip - MTP centre))`. Each axis passes
//!   through its joint centre.
//! - **Markers, ligament points, contact slots, masses**: carried over from
//!   the reference model (the built-in one unless given) by a per-body
//!   similarity (rotation, translation, uniform scale; Umeyama S (1991) IEEE
//!   TPAMI 13:376-380) fitted from the reference's landmarks of that body to
//!   the patient's. Coordinates and their ranges are the reference's.
//!   Ligament rest lengths scale with their neutral path lengths; masses
//!   with the similarity's scale cubed (inertias with its fifth power) unless
//!   CT mass properties are given ([`super::segments::SegmentProperties`]).
//!
//! [`landmarks_of`] writes a model's own landmarks, placed so that the rules
//! above give that model back (the round trip of docs/model-building.md).
//!
//! Known limits: the 8-DOF structure only (ankle 1, subtalar 1, midtarsal 2,
//! tarsometatarsal 2, MTP 2 rotations); the model's zero pose is the scan
//! pose; table 3.1 is partly illegible in our copy of the thesis, so the
//! point names for Manter's longitudinal and Hicks' 5th-ray axes are ours
//! (two points on each axis, as a CT operator reads it off the bones).

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::{BodyId, FootBodies, KinematicsWorkspace, Model, ModelError, Side};

/// The `schema` value of a landmark file.
pub const LANDMARKS_SCHEMA: &str = "podokin.landmarks/1";

/// A landmark farther than this from the frame's origin (m) is refused: a
/// foot scan spans well under a metre, so such a point is a unit mix-up
/// (mm sent as `m`) or a broken export.
pub const MAX_LANDMARK_DISTANCE_M: f64 = 100.0;

/// Two points closer than this (m) cannot define a direction.
pub const MIN_POINT_SEPARATION_M: f64 = 1e-3;

/// Three points whose triangle's smallest angle-like measure
/// `|(b - a) × (c - a)| / (|b - a| |c - a|)` is below this (sin 1 deg) are
/// treated as collinear: the plane through them is not defined well enough
/// for a body axis.
pub const COLLINEAR_SINE: f64 = 0.017_452_406;

/// Four points with `|det[b - a, c - a, d - a]| / (|b - a| |c - a| |d - a|)`
/// below this are treated as coplanar (no sphere through them).
pub const COPLANAR_MEASURE: f64 = 1e-3;

/// Every landmark the builder reads: (bone, name, what it is).
pub const LANDMARKS: &[(&str, &str, &str)] = &[
    ("shank", "knee_medial_condyle", "most medial point of the medial tibial condyle"),
    ("shank", "knee_lateral_condyle", "most lateral point of the lateral tibial condyle"),
    ("shank", "medial_malleolus_tip", "tip of the medial malleolus (table 3.1)"),
    ("shank", "lateral_malleolus_tip", "tip of the lateral malleolus (table 3.1)"),
    ("talus", "talar_neck_superomedial", "supero-medial aspect of the neck of the talus (table 3.1): subtalar axis, anterior end"),
    ("talus", "talar_head_superomedial", "supero-medial aspect of the head of the talus (table 3.1): midtarsal oblique axis, anterior end"),
    ("calcaneus", "posterior_facet_centre", "centre of the posterior articular surface (table 3.1): subtalar sphere"),
    ("calcaneus", "middle_facet_centre", "centre of the middle articular surface (table 3.1): subtalar sphere"),
    ("calcaneus", "anterior_facet_centre", "centre of the anterior articular surface (table 3.1): subtalar sphere"),
    ("calcaneus", "trochlear_process_tip", "tip of the trochlear process (table 3.1): subtalar sphere"),
    ("calcaneus", "calcaneus_posterolateral_corner", "postero-lateral 'corner' of the calcaneus (table 3.1): subtalar axis, posterior end"),
    ("calcaneus", "calcaneus_lateral_process_tip", "tip of the lateral process of the calcaneus (table 3.1): midtarsal oblique axis, posterior end"),
    ("calcaneus", "midtarsal_longitudinal_posterior", "a point on Manter's longitudinal midtarsal axis on the calcaneus"),
    ("calcaneus", "calcaneus_posterior", "most posterior point of the calcaneal tuberosity: foot x axis"),
    ("calcaneus", "calcaneus_plantar", "lowest point of the calcaneal tuberosity: plantar plane"),
    ("midfoot", "talonavicular_medial", "medial medium point of the talo-navicular joint (table 3.1)"),
    ("midfoot", "calcaneocuboid_lateral", "lateral medium point of the calcaneo-cuboid joint (table 3.1)"),
    ("midfoot", "midtarsal_longitudinal_anterior", "a point on Manter's longitudinal midtarsal axis on the midfoot"),
    ("midfoot", "navicular_tuberosity", "tuberosity of the navicular (table 3.1): 1st ray axis, posterior end"),
    ("midfoot", "ray5_axis_posterior", "a point on Hicks' 5th ray axis on the cuboid"),
    ("forefoot", "mt1_base_medial", "medial medium point of the cuneiform-1st metatarsal joint (table 3.1)"),
    ("forefoot", "mt5_base_lateral", "lateral tuberosity of the 5th metatarsal (table 3.1)"),
    ("forefoot", "mt3_base_dorsum", "mid-dorsum of the foot over the base of the 3rd metatarsal (table 3.1): 1st ray axis, anterior end"),
    ("forefoot", "ray5_axis_anterior", "a point on Hicks' 5th ray axis on the 5th metatarsal"),
    ("forefoot", "mt2_head", "centre of the 2nd metatarsal head: foot x axis"),
    ("forefoot", "mt1_head_plantar", "lowest point of the 1st metatarsal head: plantar plane"),
    ("forefoot", "mt5_head_plantar", "lowest point of the 5th metatarsal head: plantar plane"),
    ("forefoot", "mtp1_medial", "medial medium point of the 1st MTP joint (table 3.1)"),
    ("forefoot", "mtp5_lateral", "lateral medium point of the 5th MTP joint (table 3.1)"),
    ("toes", "hallux_tip", "tip of the 1st distal phalanx (table 3.1)"),
];

/// A frame change applied to the landmarks' frame to reach the lab frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameToLab {
    /// Rotation matrix, rows, unitless (must be proper and orthonormal).
    pub rotation: [[f64; 3]; 3],
    /// Translation, in the set's units.
    pub translation: [f64; 3],
}

/// Landmarks of one foot, as `podokin model landmarks` writes them and
/// `podokin model build` reads them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LandmarkSet {
    /// [`LANDMARKS_SCHEMA`].
    pub schema: String,
    /// Which foot.
    pub side: Side,
    /// `mm` (default of the writer) or `m`.
    pub units: String,
    /// Free text: the frame every point is in (for example the CT scanner's).
    pub frame: String,
    /// Optional: landmark frame -> lab frame (x forward, y up, z right); the
    /// built model stands in the lab at zero coordinates. Without it the
    /// landmark frame is taken as the lab frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame_to_lab: Option<FrameToLab>,
    /// Bone -> landmark name -> position, in `units`.
    pub bodies: BTreeMap<String, BTreeMap<String, [f64; 3]>>,
}

/// Why a landmark set does not give a model.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LandmarkError {
    /// A field of the file is wrong.
    #[error("{field}: {message}")]
    Field { field: String, message: String },
    /// A landmark the rules need is absent.
    #[error("bodies.{body}.{point}: missing (the builder needs every landmark of docs/model-building.md)")]
    Missing { body: String, point: String },
    /// A coordinate is not a finite number.
    #[error("bodies.{body}.{point}: not a finite number")]
    NotFinite { body: String, point: String },
    /// A point implausibly far from the origin (wrong units?).
    #[error("bodies.{body}.{point}: {metres:.0} m from the frame's origin (more than 100 m): check `units`")]
    TooFar { body: String, point: String, metres: f64 },
    /// Two points that must define a direction coincide.
    #[error("{first} and {second} are {distance_mm:.3} mm apart: too close to define a direction")]
    Coincident { first: String, second: String, distance_mm: f64 },
    /// Three points that must span a plane lie on a line.
    #[error("{a}, {b} and {c} are collinear: they do not define a plane")]
    Collinear { a: String, b: String, c: String },
    /// Four points that must span a sphere lie in a plane.
    #[error("{points:?} are coplanar: no sphere passes through them")]
    Coplanar { points: [String; 4] },
    /// A direction that must not be parallel to another is.
    #[error("{what}: {message}")]
    Degenerate { what: String, message: String },
    /// The landmarks form the other foot, or no foot.
    #[error("{point}: {message}")]
    Handedness { point: String, message: String },
    /// The reference model lacks the 8-DOF foot structure.
    #[error("reference model: {0}")]
    Reference(String),
    /// The mass properties do not fit the model.
    #[error("mass properties: {0}")]
    Masses(String),
    /// The assembled model is invalid.
    #[error("built model: {0}")]
    Model(#[from] ModelError),
}

/// Joint centres, axes (lab or landmark frame, unit) and body frames of a foot.
#[derive(Debug, Clone)]
struct FootGeometry {
    /// Body-to-frame poses in body order of [`FootBodies`]: shank, talus,
    /// calcaneus, midfoot, forefoot, toes.
    body_frames: [Isometry3<f64>; 6],
    /// Rotation axes in the frame: ankle, subtalar, midtarsal AP, midtarsal
    /// oblique, 1st ray, 5th ray, MTP flexion, MTP abduction.
    axes: [Vector3<f64>; 8],
}

fn side_sign(side: Side) -> f64 {
    match side {
        Side::R => 1.0,
        Side::L => -1.0,
    }
}

/// The landmark positions of one set, in m, with their owners for errors.
struct Points<'a> {
    set: &'a LandmarkSet,
    scale: f64,
}

impl Points<'_> {
    fn get(&self, name: &str) -> Result<Point3<f64>, LandmarkError> {
        let body = LANDMARKS.iter().find(|l| l.1 == name).map_or("?", |l| l.0);
        let missing = || LandmarkError::Missing { body: body.into(), point: name.into() };
        let p = self.set.bodies.get(body).and_then(|b| b.get(name)).ok_or_else(missing)?;
        if p.iter().any(|v| !v.is_finite()) {
            return Err(LandmarkError::NotFinite { body: body.into(), point: name.into() });
        }
        let p = Point3::new(p[0], p[1], p[2]) * self.scale;
        if p.coords.norm() > MAX_LANDMARK_DISTANCE_M {
            return Err(LandmarkError::TooFar { body: body.into(), point: name.into(), metres: p.coords.norm() });
        }
        Ok(p)
    }

    fn midpoint(&self, a: &str, b: &str) -> Result<Point3<f64>, LandmarkError> {
        Ok(nalgebra::center(&self.get(a)?, &self.get(b)?))
    }

    /// `unit(b - a)`, refusing points closer than [`MIN_POINT_SEPARATION_M`].
    fn direction(&self, a: &str, b: &str) -> Result<Vector3<f64>, LandmarkError> {
        let d = self.get(b)? - self.get(a)?;
        if d.norm() < MIN_POINT_SEPARATION_M {
            return Err(LandmarkError::Coincident { first: a.into(), second: b.into(), distance_mm: d.norm() * 1e3 });
        }
        Ok(d.normalize())
    }
}

/// Unit normal of the plane through `a, b, c`, refusing collinear points.
fn plane_normal(pts: &Points, a: &str, b: &str, c: &str) -> Result<Vector3<f64>, LandmarkError> {
    let (pa, pb, pc) = (pts.get(a)?, pts.get(b)?, pts.get(c)?);
    let (u, v) = (pb - pa, pc - pa);
    let n = u.cross(&v);
    if n.norm() < COLLINEAR_SINE * u.norm() * v.norm() || n.norm() == 0.0 {
        return Err(LandmarkError::Collinear { a: a.into(), b: b.into(), c: c.into() });
    }
    Ok(n.normalize())
}

/// Centre of the sphere through four points: `2 (p_i - p_0) . c = |p_i|^2 - |p_0|^2`, i = 1..3.
fn sphere_centre(pts: &Points, names: [&str; 4]) -> Result<Point3<f64>, LandmarkError> {
    let p = [pts.get(names[0])?, pts.get(names[1])?, pts.get(names[2])?, pts.get(names[3])?];
    let rows = [p[1] - p[0], p[2] - p[0], p[3] - p[0]];
    let m = Matrix3::from_rows(&[rows[0].transpose(), rows[1].transpose(), rows[2].transpose()]);
    let scale = rows.iter().map(|r| r.norm()).product::<f64>();
    let coplanar = || LandmarkError::Coplanar { points: names.map(String::from) };
    if !(m.determinant().abs() >= COPLANAR_MEASURE * scale) {
        return Err(coplanar());
    }
    let rhs = Vector3::from_fn(|i, _| (p[i + 1].coords.norm_squared() - p[0].coords.norm_squared()) / 2.0);
    m.lu().solve(&rhs).map(Point3::from).ok_or_else(coplanar)
}

/// `x` made perpendicular to unit `y`, normalised; `what` names it in errors.
fn perpendicular(x: Vector3<f64>, y: &Vector3<f64>, what: &str) -> Result<Vector3<f64>, LandmarkError> {
    let p = x - y * x.dot(y);
    if p.norm() < COLLINEAR_SINE * x.norm() {
        return Err(LandmarkError::Degenerate { what: what.into(), message: "parallel to the vertical axis it must be perpendicular to".into() });
    }
    Ok(p.normalize())
}

fn rotation_from_axes(x: Vector3<f64>, y: Vector3<f64>) -> UnitQuaternion<f64> {
    let z = x.cross(&y);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_basis_unchecked(&[x, y, z]))
}

/// The foot frame's axes (x forward, y up, z right) and the handedness checks.
fn foot_axes(pts: &Points, side: Side, ankle: &Point3<f64>) -> Result<(Vector3<f64>, Vector3<f64>), LandmarkError> {
    let mut y = plane_normal(pts, "calcaneus_plantar", "mt1_head_plantar", "mt5_head_plantar")?;
    if (ankle - pts.get("calcaneus_plantar")?).dot(&y) < 0.0 {
        y = -y;
    }
    let x = perpendicular(pts.direction("calcaneus_posterior", "mt2_head")?, &y, "calcaneus_posterior -> mt2_head")?;
    let lateral = x.cross(&y) * side_sign(side);
    let name = if side == Side::R { "right" } else { "left" };
    for (medial, lat) in [("mt1_head_plantar", "mt5_head_plantar"), ("medial_malleolus_tip", "lateral_malleolus_tip")] {
        if (pts.get(lat)? - pts.get(medial)?).dot(&lateral) <= 0.0 {
            return Err(LandmarkError::Handedness {
                point: lat.into(),
                message: format!("lies medial of {medial} for a {name} foot: the landmarks form the other foot (or no foot); check `side` and the axes of the frame"),
            });
        }
    }
    Ok((x, y))
}

/// Metres per unit of the set (`mm` or `m`).
fn unit_scale(set: &LandmarkSet) -> Result<f64, LandmarkError> {
    match set.units.as_str() {
        "mm" => Ok(1e-3),
        "m" => Ok(1.0),
        other => Err(LandmarkError::Field { field: "units".into(), message: format!("'{other}': expected mm or m") }),
    }
}

/// Joint centres, body frames and joint axes from a landmark set (module docs).
fn foot_geometry(set: &LandmarkSet) -> Result<FootGeometry, LandmarkError> {
    let pts = Points { set, scale: unit_scale(set)? };
    let s = side_sign(set.side);
    let knee = pts.midpoint("knee_medial_condyle", "knee_lateral_condyle")?;
    let ankle = pts.midpoint("medial_malleolus_tip", "lateral_malleolus_tip")?;
    let subtalar = sphere_centre(&pts, ["posterior_facet_centre", "middle_facet_centre", "anterior_facet_centre", "trochlear_process_tip"])?;
    let midtarsal = pts.midpoint("talonavicular_medial", "calcaneocuboid_lateral")?;
    let tmt = pts.midpoint("mt1_base_medial", "mt5_base_lateral")?;
    let mtp = pts.midpoint("mtp1_medial", "mtp5_lateral")?;
    let (x, y) = foot_axes(&pts, set.side, &ankle)?;
    if (knee - ankle).norm() < MIN_POINT_SEPARATION_M {
        return Err(LandmarkError::Coincident { first: "knee centre".into(), second: "ankle centre".into(), distance_mm: (knee - ankle).norm() * 1e3 });
    }
    let shank_y = (knee - ankle).normalize();
    let shank_x = perpendicular(x, &shank_y, "the shank's long axis (ankle -> knee) against the foot's x")?;
    let foot = rotation_from_axes(x, y);
    let pose = |p: &Point3<f64>, r: UnitQuaternion<f64>| Isometry3::from_parts(Translation3::from(p.coords), r);
    let body_frames = [
        pose(&knee, rotation_from_axes(shank_x, shank_y)),
        pose(&ankle, foot),
        pose(&subtalar, foot),
        pose(&midtarsal, foot),
        pose(&tmt, foot),
        pose(&mtp, foot),
    ];
    let flexion = pts.direction("mtp1_medial", "mtp5_lateral")? * s;
    let toe = pts.get("hallux_tip")? - mtp;
    let abduction = flexion.cross(&toe);
    if abduction.norm() < COLLINEAR_SINE * toe.norm() {
        return Err(LandmarkError::Collinear { a: "mtp1_medial".into(), b: "mtp5_lateral".into(), c: "hallux_tip".into() });
    }
    let axes = [
        pts.direction("medial_malleolus_tip", "lateral_malleolus_tip")? * s,
        pts.direction("talar_neck_superomedial", "calcaneus_posterolateral_corner")? * s,
        pts.direction("midtarsal_longitudinal_posterior", "midtarsal_longitudinal_anterior")? * s,
        pts.direction("calcaneus_lateral_process_tip", "talar_head_superomedial")? * s,
        pts.direction("mt3_base_dorsum", "navicular_tuberosity")? * s,
        pts.direction("ray5_axis_anterior", "ray5_axis_posterior")? * s,
        flexion,
        abduction.normalize() * s,
    ];
    Ok(FootGeometry { body_frames, axes })
}

/// The six foot bodies in [`FootGeometry`] order.
fn body_order(fb: &FootBodies) -> [BodyId; 6] {
    [fb.shank, fb.talus, fb.calcaneus, fb.midfoot, fb.forefoot, fb.toes]
}

/// Checks that `model` has the 8-DOF chain the rules build: each foot body's
/// joint has the foot body before it as parent and the rotation count of
/// [`FootGeometry::axes`] (1, 1, 2, 2, 2), without constant rotation offsets.
fn foot_structure(model: &Model) -> Result<[BodyId; 6], LandmarkError> {
    let fb = model.foot_bodies().ok_or_else(|| LandmarkError::Reference("no shank, talus, calcaneus, midfoot, forefoot and toes bodies".into()))?;
    let order = body_order(&fb);
    let counts = [1, 1, 2, 2, 2];
    for (k, pair) in order.windows(2).enumerate() {
        let joint = &model.joints()[pair[1].0];
        if joint.parent != Some(pair[0]) || joint.rotations.len() != counts[k] || !joint.translations.is_empty() {
            return Err(LandmarkError::Reference(format!(
                "joint '{}' is not the 8-DOF model's ({} rotation(s) from {}, no translations)",
                joint.name, counts[k], model.bodies()[pair[0].0].name
            )));
        }
        if joint.rotations.iter().any(|a| a.offset != 0.0 || a.coord.is_none() || a.scale <= 0.0) {
            return Err(LandmarkError::Reference(format!("joint '{}' has a constant rotation or a non-positive coordinate scale", joint.name)));
        }
    }
    Ok(order)
}

/// A model's foot geometry at zero coordinates, in the lab frame.
fn geometry_of(model: &Model) -> Result<FootGeometry, LandmarkError> {
    let order = foot_structure(model)?;
    let mut ws = KinematicsWorkspace::new(model);
    ws.update(model, &vec![0.0; model.coordinate_count()]).map_err(|e| LandmarkError::Reference(e.to_string()))?;
    let world = |b: BodyId| *ws.body_to_world(b).expect("body of the model");
    let mut axes = [Vector3::zeros(); 8];
    let mut k = 0;
    let mut body_frames = [Isometry3::identity(); 6];
    for (i, b) in order.iter().enumerate() {
        let joint = &model.joints()[b.0];
        let parent = joint.parent.map_or(Isometry3::identity(), world);
        let frame = parent * joint.frame_in_parent;
        body_frames[i] = world(*b);
        if i > 0 {
            for a in &joint.rotations {
                axes[k] = frame.rotation * a.axis.into_inner();
                k += 1;
            }
        }
    }
    Ok(FootGeometry { body_frames, axes })
}

/// Every ligament point, marker and contact centre of `bodies`, in the lab at zero coordinates.
fn model_points(model: &Model, world: &[Isometry3<f64>], bodies: &[BodyId]) -> Vec<Point3<f64>> {
    let on = |b: BodyId| bodies.contains(&b);
    let mut out: Vec<Point3<f64>> = model.markers().iter().filter(|m| on(m.body)).map(|m| world[m.body.0] * m.position_in_body).collect();
    for l in model.ligaments() {
        out.extend(l.path.iter().filter(|p| on(p.body)).map(|p| world[p.body.0] * p.position_in_body));
    }
    out.extend(model.contact_slots().iter().filter(|s| on(s.body)).map(|s| world[s.body.0] * s.initial_centre_in_body));
    out
}

/// Smallest and largest `(p - c) . d` over `points` (0 when empty).
fn extent(points: &[Point3<f64>], c: &Point3<f64>, d: &Vector3<f64>) -> (f64, f64) {
    points.iter().map(|p| (p - c).dot(d)).fold((0.0_f64, 0.0_f64), |(lo, hi), t| (lo.min(t), hi.max(t)))
}

/// The landmarks of `model` (a right or left 8-DOF foot model) in mm in the
/// lab frame at zero coordinates, placed so that [`build_from_landmarks`]
/// gives the model's frames, axes and points back. The model has no bone
/// surfaces, so the positions follow from its own geometry (docs/model-building.md
/// "Landmarks of a model"): two-point axes end where the projections of the
/// bodies' ligament points, markers and contact centres onto the axis do;
/// joint-line pairs straddle their centre by the points' lateral spread;
/// the four facet points lie on a sphere about the subtalar centre of radius
/// |ankle - subtalar centre|; the frame points at the foot points' extremes.
pub fn landmarks_of(model: &Model) -> Result<LandmarkSet, LandmarkError> {
    let order = foot_structure(model)?;
    let g = geometry_of(model)?;
    let mut ws = KinematicsWorkspace::new(model);
    ws.update(model, &vec![0.0; model.coordinate_count()]).map_err(|e| LandmarkError::Reference(e.to_string()))?;
    let world: Vec<Isometry3<f64>> = (0..model.bodies().len()).map(|b| *ws.body_to_world(BodyId(b)).expect("body")).collect();
    let s = side_sign(model.side);
    let pts = |bodies: &[BodyId]| model_points(model, &world, bodies);
    let centre = |i: usize| Point3::from(g.body_frames[i].translation.vector);
    let foot_rot = g.body_frames[2].rotation;
    let (ex, ey, ez) = (foot_rot * Vector3::x(), foot_rot * Vector3::y(), foot_rot * Vector3::z());
    let lateral = ez * s;
    let mut out: Vec<(&str, Point3<f64>)> = Vec::new();
    // Two-point axis between bodies `i - 1` and `i` (or `near` bodies), from `a` to `b`.
    let mut axis_points = |a: &'static str, b: &'static str, c: Point3<f64>, d: Vector3<f64>, near: &[BodyId], symmetric: bool| {
        let (lo, hi) = extent(&pts(near), &c, &d);
        let (lo, hi) = if symmetric { let h = lo.abs().max(hi.abs()); (-h, h) } else { (lo, hi) };
        let (lo, hi) = if hi - lo < 0.01 { (lo - 0.01, hi + 0.01) } else { (lo, hi) };
        out.push((a, c + d * lo));
        out.push((b, c + d * hi));
    };
    let [shank, talus, calc, mid, fore, toes] = order;
    axis_points("medial_malleolus_tip", "lateral_malleolus_tip", centre(1), g.axes[0] * s, &[shank, talus], true);
    axis_points("talar_neck_superomedial", "calcaneus_posterolateral_corner", centre(2), g.axes[1] * s, &[talus, calc], false);
    axis_points("midtarsal_longitudinal_posterior", "midtarsal_longitudinal_anterior", centre(3), g.axes[2] * s, &[calc, mid], false);
    axis_points("calcaneus_lateral_process_tip", "talar_head_superomedial", centre(3), g.axes[3] * s, &[calc, mid], false);
    axis_points("mt3_base_dorsum", "navicular_tuberosity", centre(4), g.axes[4] * s, &[mid, fore], false);
    axis_points("ray5_axis_anterior", "ray5_axis_posterior", centre(4), g.axes[5] * s, &[mid, fore], false);
    axis_points("mtp1_medial", "mtp5_lateral", centre(5), g.axes[6] * s, &[fore, toes], true);
    // Joint-line pairs: medial and lateral of the centre by the bodies' lateral spread.
    for (m, l, i, near) in [
        ("knee_medial_condyle", "knee_lateral_condyle", 0, vec![shank]),
        ("talonavicular_medial", "calcaneocuboid_lateral", 3, vec![calc, mid]),
        ("mt1_base_medial", "mt5_base_lateral", 4, vec![mid, fore]),
    ] {
        let (lo, hi) = extent(&pts(&near), &centre(i), &lateral);
        let h = lo.abs().max(hi.abs()).max(0.01);
        out.push((m, centre(i) - lateral * h));
        out.push((l, centre(i) + lateral * h));
    }
    // Subtalar sphere: four facet points on a sphere of radius |ankle - subtalar| about its centre.
    let r = (centre(1) - centre(2)).norm().max(0.01);
    for (name, d) in [
        ("posterior_facet_centre", Vector3::new(-0.6, 0.8, 0.0)),
        ("middle_facet_centre", Vector3::new(0.3, 0.8, -0.52).normalize()),
        ("anterior_facet_centre", Vector3::new(0.6, 0.8, 0.0)),
        ("trochlear_process_tip", Vector3::new(0.0, 0.0, 1.0)),
    ] {
        out.push((name, centre(2) + (ex * d.x + ey * d.y + lateral * d.z) * r));
    }
    // Toe: the hallux tip along the toes' long axis (abduction x flexion), as far as the toes' points reach.
    let toe_dir = (g.axes[7] * s).cross(&g.axes[6]);
    let (_, reach) = extent(&pts(&[toes]), &centre(5), &toe_dir);
    out.push(("hallux_tip", centre(5) + toe_dir * reach.max(0.02)));
    frame_points(&pts(&[calc, mid, fore, toes]), &pts(&[fore]), (ex, ey, lateral), centre(2), &mut out);
    Ok(to_set(model.side, out))
}

/// The foot-frame landmarks at the foot points' extremes: heel and 2nd head
/// at one lateral offset (so their line projects onto x), the three plantar
/// points at the lowest height (so their plane's normal is y); `axes` are the
/// foot's x, y and lateral directions.
fn frame_points(foot: &[Point3<f64>], fore: &[Point3<f64>], axes: (Vector3<f64>, Vector3<f64>, Vector3<f64>), calc: Point3<f64>, out: &mut Vec<(&'static str, Point3<f64>)>) {
    let (ex, ey, el) = axes;
    let coord = |p: &Point3<f64>, e: &Vector3<f64>| p.coords.dot(e);
    let min = |ps: &[Point3<f64>], e: &Vector3<f64>| ps.iter().map(|p| coord(p, e)).fold(coord(&calc, e), f64::min);
    let max = |ps: &[Point3<f64>], e: &Vector3<f64>| ps.iter().map(|p| coord(p, e)).fold(coord(&calc, e), f64::max);
    let (heel, toe, sole) = (min(foot, &ex), max(fore, &ex), min(foot, &ey));
    let (medial, lateral) = (min(fore, &el), max(fore, &el));
    let middle = (medial + lateral) / 2.0;
    let at = |x: f64, y: f64, l: f64| Point3::from(ex * x + ey * y + el * l);
    out.push(("calcaneus_posterior", at(heel, coord(&calc, &ey), middle)));
    out.push(("mt2_head", at(toe, sole, middle)));
    out.push(("calcaneus_plantar", at(heel + 0.2 * (toe - heel), sole, middle)));
    out.push(("mt1_head_plantar", at(toe - 0.1 * (toe - heel), sole, medial)));
    out.push(("mt5_head_plantar", at(toe - 0.25 * (toe - heel), sole, lateral)));
}

fn to_set(side: Side, points: Vec<(&str, Point3<f64>)>) -> LandmarkSet {
    let mut bodies: BTreeMap<String, BTreeMap<String, [f64; 3]>> = BTreeMap::new();
    for (name, p) in points {
        let body = LANDMARKS.iter().find(|l| l.1 == name).map_or("?", |l| l.0);
        bodies.entry(body.into()).or_default().insert(name.into(), [p.x * 1e3, p.y * 1e3, p.z * 1e3]);
    }
    LandmarkSet {
        schema: LANDMARKS_SCHEMA.into(),
        side,
        units: "mm".into(),
        frame: "lab at zero coordinates (x forward, y up, z right)".into(),
        frame_to_lab: None,
        bodies,
    }
}

mod build;
pub use build::{build_from_landmarks, BuildOptions, BuildReport};
