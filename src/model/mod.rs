//! The multibody shank-and-foot model (docs/method.md section 3): data, forward
//! kinematics with exact Jacobians, joint angles, OpenSim interchange,
//! scaling and mirroring.
//!
//! # Core API (what the estimator, contact and dynamics code call)
//!
//! ```no_run
//! use podokin::model::{self, KinematicsWorkspace, Coords, FootCoord};
//! use nalgebra::{Matrix3xX, Point3};
//! let model = model::builtin();                       // right foot, immutable
//! let mut ws = KinematicsWorkspace::new(&model);      // preallocated, per thread
//! let mut q = Coords::neutral();                      // 14 coordinates, rad / m
//! q[FootCoord::AnkleAngle] = 0.1;
//! ws.update(&model, q.as_slice()).unwrap();           // forward kinematics
//! let calc = model.body_id("calcaneus").unwrap();
//! let pose = ws.body_to_world(calc).unwrap();         // Isometry3<f64>, lab frame
//! let lm = ws.marker_in_world(model.marker_id("LM").unwrap()).unwrap();
//! let jac = ws.update_marker_jacobian(&model);        // (3 * markers) x 14, m/rad, m/m
//! let mut j = Matrix3xX::zeros(model.coordinate_count());
//! ws.point_jacobian(&model, calc, &Point3::new(0.0, -0.03, 0.0), &mut j).unwrap();
//! ```
//!
//! - [`Model`]: bodies (parents before children, [`BodyId`]), one inboard
//!   [`Joint`] per body, [`Coordinate`]s ([`CoordId`], SI ranges used as box
//!   constraints), [`Marker`]s ([`MarkerId`]), [`Ligament`] paths and
//!   [`ContactSlot`]s (one per contact body; the contact engineer fills
//!   them with [`Model::with_contact_ellipsoid`]). Immutable once built.
//! - [`KinematicsWorkspace`]: all scratch of forward kinematics; `update`
//!   and the Jacobian calls never allocate when given correctly sized outputs.
//! - [`builtin()`]: the built-in right-foot model from `builtin_foot.json`
//!   (every number cited there); [`Model::mirrored`] gives the left foot.
//!   [`builtin_15dof`]: its 15-DOF variant (three rotations per foot joint).
//! - Ligaments: [`KinematicsWorkspace::ligament_length`] and
//!   [`KinematicsWorkspace::ligament_length_gradient`] (dL/dq, exact).
//! - [`joint_angles`]: tibia-calcaneus, calcaneus-midfoot, midfoot-forefoot
//!   Cardan angles (docs/conventions.md "Joint angles").
//! - [`export_osim`], [`import_osim`]: OpenSim 4.x `.osim` interchange.
//! - [`scale_to_foot`] (footprint length/width from pressure, body mass),
//!   [`scale_to_static_trial`], [`model_footprint`]: subject scaling.
//! - [`Model::summary`] / `Display`: the CLI's `model show`.
//! - [`markers_for_motion`]: TRC of model markers for every row of a `.mot`.
//!
//! # Coordinates of the built-in model (order is fixed, see [`FootCoord`])
//!
//! | # | name | meaning (right foot; left foot anatomically identical) | unit |
//! |---|---|---|---|
//! | 0 | `shank_tilt` | shank rotation about lab z (first, body-fixed) | rad |
//! | 1 | `shank_list` | then about the shank's x | rad |
//! | 2 | `shank_rotation` | then about the shank's y (long axis) | rad |
//! | 3-5 | `shank_tx`, `shank_ty`, `shank_tz` | shank origin translation along lab x, y, z | m |
//! | 6 | `ankle_angle` | talus about the malleolar axis, + dorsiflexion | rad |
//! | 7 | `subtalar_angle` | calcaneus about the oblique subtalar axis, + eversion-abduction-dorsiflexion | rad |
//! | 8 | `midtarsal_ap` | midfoot about Manter's longitudinal axis (anterior-superior-medial), + supination (inversion-adduction-plantarflexion) | rad |
//! | 9 | `midtarsal_oblique` | midfoot about Manter's oblique axis (anterior-superior-medial), + supination | rad |
//! | 10 | `tmt_ray1` | forefoot about the 1st ray axis (posterior-medial), + plantarflexion-eversion | rad |
//! | 11 | `tmt_ray5` | forefoot about the 5th ray axis (posterior-inferior-lateral), + dorsiflexion-eversion-abduction | rad |
//! | 12 | `mtp_flexion` | toes about the MTP axis, + dorsiflexion (toes up) | rad |
//! | 13 | `mtp_abduction` | toes about the near-vertical axis, + adduction (toes medial) | rad |
//!
//! The shank joint is an OpenSim-style CustomJoint between the ground and the
//! shank: rotations first (body-fixed z, x, y), then translations in the lab
//! frame. At all-zero coordinates the model stands in the lab frame (x
//! forward, y up, z right), shank vertical, foot flat, sole near y = 0.
//!
//! # Joint semantics (identical to OpenSim's CustomJoint, checked against OpenSim 4.6)
//!
//! For a joint with parent body P and child body C:
//! `body_to_world(C) = body_to_world(P) * frame_in_parent * X_FM(q) * frame_in_child^-1`,
//! where `X_FM(q) = [R | p]`, `R = R(a1, v1) R(a2, v2) R(a3, v3)` (each axis
//! in the frame left by the previous rotations, i.e. body-fixed), and
//! `p = sum_i v_i t_i` with translation axes `t_i` in the joint's parent frame F.
//! Each axis value is `v = scale * q + offset` (OpenSim's LinearFunction;
//! Constant when no coordinate drives it).

use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, UnitVector3, Vector3};
use std::fmt;

mod angles;
mod builtin;
mod fifteen_dof;
mod kinematics;
mod motion;
mod osim;
mod scale;
pub mod landmarks;
pub mod segments;

pub use angles::{
    cardan_zxy_from_rotation, joint_angles, rotation_from_cardan_zxy, FootJoint, JointAngles, Plane,
};
pub use builtin::{builtin, builtin_for_side, try_builtin, BUILTIN_JSON};
pub use fifteen_dof::{builtin_15dof, builtin_15dof_for_side, three_rotations_per_joint, RANGES as FIFTEEN_DOF_RANGES};
pub use kinematics::KinematicsWorkspace;
pub use motion::{markers_for_motion, MotionError};
pub use osim::{export_osim, import_osim, OsimError, Warning};
pub use scale::{
    model_footprint, scale_to_foot, scale_to_static_trial, FootDimensions, ScaleError,
    StaticScaleReport, HALLUX_TIP_BEYOND_DFI_M,
};

/// Index of a body in [`Model::bodies`] (parents before children).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct BodyId(pub usize);
/// Index of a marker in [`Model::markers`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct MarkerId(pub usize);
/// Index of a coordinate in [`Model::coordinates`] (and in every `q` slice).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct CoordId(pub usize);

/// A rigid body. Inertial data are used by dynamics, not by kinematics.
#[derive(Debug, Clone, PartialEq)]
pub struct Body {
    /// Unique name (`shank`, `talus`, `calcaneus`, `midfoot`, `forefoot`, `toes` in the built-in model).
    pub name: String,
    /// Mass, kg.
    pub mass: f64,
    /// Centre of mass in the body frame, m.
    pub com_in_body: Vector3<f64>,
    /// Inertia tensor about the centre of mass, in body-frame axes, kg m^2.
    pub inertia_about_com: Matrix3<f64>,
}

/// Whether an axis rotates or translates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AxisKind {
    /// Rotation about the axis, rad.
    Rotation,
    /// Translation along the axis, m.
    Translation,
}

/// One transform axis of a joint: value `v = scale * q[coord] + offset`
/// (or `offset` alone when `coord` is None).
#[derive(Debug, Clone, PartialEq)]
pub struct JointAxis {
    /// Rotation or translation.
    pub kind: AxisKind,
    /// Unit direction. Rotations: in the frame left by the joint's previous
    /// rotations (body-fixed sequence); translations: in the joint's parent frame F.
    pub axis: UnitVector3<f64>,
    /// The coordinate that drives the axis, if any.
    pub coord: Option<CoordId>,
    /// dv/dq (1 for a plain coordinate); unitless, or m/rad etc. when coupled.
    pub scale: f64,
    /// Constant part of the value, rad or m.
    pub offset: f64,
}

impl JointAxis {
    /// Value of the axis at coordinates `q` (rad or m).
    #[inline]
    pub fn value(&self, q: &[f64]) -> f64 {
        match self.coord {
            Some(c) => self.scale * q.get(c.0).copied().unwrap_or(0.0) + self.offset,
            None => self.offset,
        }
    }
}

/// The joint between a body and its parent (one inboard joint per body).
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    /// Unique name.
    pub name: String,
    /// Parent body; None is the ground (lab frame).
    pub parent: Option<BodyId>,
    /// The child body (the body this joint moves).
    pub child: BodyId,
    /// Joint frame F expressed in the parent body's frame (or the lab frame).
    pub frame_in_parent: Isometry3<f64>,
    /// Joint frame M expressed in the child body's frame.
    pub frame_in_child: Isometry3<f64>,
    /// Rotation axes, applied in order (body-fixed), then translation axes.
    pub rotations: Vec<JointAxis>,
    /// Translation axes, in frame F.
    pub translations: Vec<JointAxis>,
}

/// A generalised coordinate.
#[derive(Debug, Clone, PartialEq)]
pub struct Coordinate {
    /// Unique name (the `.mot` column name).
    pub name: String,
    /// Rotation (rad) or translation (m).
    pub kind: AxisKind,
    /// Lower and upper bound, rad or m: box constraints of the estimator.
    pub range: [f64; 2],
    /// Default value, rad or m.
    pub default: f64,
    /// Where the range comes from.
    pub source: String,
    /// The coordinate's range of motion in walking, rad or m, where the
    /// model knows one narrower than its bounds: the scale of the
    /// estimator's prior f_K = sum (q / ROM)^2 (thesis 6.8: "the range of
    /// motion of the corresponding DOF", "as seen physiologically"). None:
    /// the bounds' range is used ([`Model::prior_ranges`]).
    pub gait_range: Option<f64>,
}

/// A marker fixed on a body.
#[derive(Debug, Clone, PartialEq)]
pub struct Marker {
    /// The thesis' name (`LM`, `CCrD`, ...).
    pub name: String,
    /// The body it is attached to.
    pub body: BodyId,
    /// Position in the body frame, m.
    pub position_in_body: Point3<f64>,
}

/// A point fixed on a body (ligament origin, via point, insertion).
#[derive(Debug, Clone, PartialEq)]
pub struct BodyPoint {
    /// The body.
    pub body: BodyId,
    /// Position in the body frame, m.
    pub position_in_body: Point3<f64>,
}

/// A ligament as a polyline origin -> via points -> insertion.
#[derive(Debug, Clone, PartialEq)]
pub struct Ligament {
    /// Name (thesis table 3.2 name plus a distinguishing suffix).
    pub name: String,
    /// Origin, via points, insertion in path order (at least 2 points).
    pub path: Vec<BodyPoint>,
    /// Rest (zero-load) length, m (thesis table 3.2, generic model; scaled with the model).
    pub rest_length: f64,
}

/// The four contact regions of docs/method.md section 4.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ContactRegion {
    /// Heel: calcaneus.
    Calcaneus,
    /// Midfoot.
    Midfoot,
    /// Forefoot (metatarsal heads).
    Forefoot,
    /// Toes.
    Toes,
}

impl ContactRegion {
    /// All regions, heel to toe.
    pub const ALL: [ContactRegion; 4] = [
        ContactRegion::Calcaneus,
        ContactRegion::Midfoot,
        ContactRegion::Forefoot,
        ContactRegion::Toes,
    ];
}

/// A contact ellipsoid fixed on a body: surface `(x - c)^T A (x - c) = 1`,
/// `A = R diag(1/a^2) R^T`, everything in the body frame.
#[derive(Debug, Clone, PartialEq)]
pub struct ContactEllipsoid {
    /// Centre in the body frame, m.
    pub centre_in_body: Point3<f64>,
    /// Orientation of the principal axes in the body frame.
    pub axes_in_body: UnitQuaternion<f64>,
    /// Semi-axes along the principal axes, m.
    pub semi_axes: Vector3<f64>,
    /// Elastic-foundation stiffness, Pa/m.
    pub stiffness: f64,
}

/// One contact geometry slot per contact body.
#[derive(Debug, Clone, PartialEq)]
pub struct ContactSlot {
    /// Which region of the footprint.
    pub region: ContactRegion,
    /// The body carrying the geometry.
    pub body: BodyId,
    /// Initial guess of the ellipsoid centre in the body frame, m (docs/method.md 4.5).
    pub initial_centre_in_body: Point3<f64>,
    /// The fitted ellipsoid, once the contact model has been built.
    pub ellipsoid: Option<ContactEllipsoid>,
}

/// The six bodies of a foot model in their anatomical roles (joint angles and
/// contact slots need them).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FootBodies {
    /// Tibia + fibula.
    pub shank: BodyId,
    /// Talus.
    pub talus: BodyId,
    /// Calcaneus.
    pub calcaneus: BodyId,
    /// Navicular, cuboid, cuneiforms.
    pub midfoot: BodyId,
    /// Metatarsals.
    pub forefoot: BodyId,
    /// Phalanges.
    pub toes: BodyId,
}

/// Which foot a model represents.
pub use crate::recording::Side;

/// A model that does not hang together.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    /// Joint `joint` must be the inboard joint of body `joint` (one per body, same order).
    #[error("joint {joint} ('{name}') must move body {joint}")]
    JointOrder { joint: usize, name: String },
    /// A parent must come before its child.
    #[error("joint '{name}': parent body {parent} does not come before child {child}")]
    ParentAfterChild {
        name: String,
        parent: usize,
        child: usize,
    },
    /// A reference to a body, coordinate or marker that does not exist.
    #[error("{what} '{name}' refers to a missing {kind} {index}")]
    BadReference {
        what: &'static str,
        name: String,
        kind: &'static str,
        index: usize,
    },
    /// Two items share a name.
    #[error("duplicate {kind} name '{name}'")]
    DuplicateName { kind: &'static str, name: String },
    /// A number that must be finite (and positive where physical) is not.
    #[error("{what}: invalid value {value}")]
    BadValue { what: String, value: f64 },
    /// An axis of zero length.
    #[error("joint '{joint}': zero-length axis")]
    ZeroAxis { joint: String },
    /// More than 3 rotation or 3 translation axes in one joint.
    #[error("joint '{joint}': at most 3 rotation and 3 translation axes")]
    TooManyAxes { joint: String },
    /// A ligament path needs at least two points.
    #[error("ligament '{name}' has fewer than two points")]
    ShortLigament { name: String },
    /// The embedded data file could not be read.
    #[error("model data: {0}")]
    Data(String),
}

/// The multibody model. Immutable once built; see the module docs.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    /// Model name.
    pub name: String,
    /// Which foot.
    pub side: Side,
    bodies: Vec<Body>,
    joints: Vec<Joint>,
    coordinates: Vec<Coordinate>,
    markers: Vec<Marker>,
    ligaments: Vec<Ligament>,
    contact_slots: Vec<ContactSlot>,
    foot_bodies: Option<FootBodies>,
    /// Body rotations (body-to-world) at all-zero coordinates: the
    /// anatomical reference frames of the joint angles.
    reference_rotations: Vec<UnitQuaternion<f64>>,
    /// For each body, whether each coordinate moves it (row-major bodies x coords).
    moves_body: Vec<bool>,
}

/// The parts of a [`Model`], for building one (checked by [`Model::new`]).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ModelParts {
    /// Model name.
    pub name: String,
    /// Which foot (Right unless mirrored).
    pub side: Option<Side>,
    /// Bodies, parents before children.
    pub bodies: Vec<Body>,
    /// Joint k moves body k.
    pub joints: Vec<Joint>,
    /// Coordinates.
    pub coordinates: Vec<Coordinate>,
    /// Markers.
    pub markers: Vec<Marker>,
    /// Ligament paths.
    pub ligaments: Vec<Ligament>,
    /// Contact slots.
    pub contact_slots: Vec<ContactSlot>,
}

fn finite(what: impl Fn() -> String, v: f64) -> Result<(), ModelError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ModelError::BadValue {
            what: what(),
            value: v,
        })
    }
}

/// The first repeated name among `names` as a [`ModelError::DuplicateName`]
/// of `kind` (`body`, `coordinate`, `joint`, `marker`).
fn unique_names<'a>(kind: &'static str, names: impl Iterator<Item = &'a str>) -> Result<(), ModelError> {
    let mut seen = std::collections::HashSet::new();
    for name in names {
        if !seen.insert(name) {
            return Err(ModelError::DuplicateName { kind, name: name.to_string() });
        }
    }
    Ok(())
}

/// Unique body names; finite, non-negative masses and finite inertial data.
fn check_bodies(bodies: &[Body]) -> Result<(), ModelError> {
    unique_names("body", bodies.iter().map(|x| x.name.as_str()))?;
    for b in bodies {
        if !(b.mass.is_finite() && b.mass >= 0.0) {
            return Err(ModelError::BadValue {
                what: format!("mass of {}", b.name),
                value: b.mass,
            });
        }
        for v in b.com_in_body.iter().chain(b.inertia_about_com.iter()) {
            finite(|| format!("inertial data of {}", b.name), *v)?;
        }
    }
    Ok(())
}

/// Unique coordinate names; finite ranges and defaults, ranges in order.
fn check_coordinates(coordinates: &[Coordinate]) -> Result<(), ModelError> {
    unique_names("coordinate", coordinates.iter().map(|x| x.name.as_str()))?;
    for c in coordinates {
        for v in [c.range[0], c.range[1], c.default] {
            finite(|| format!("coordinate {}", c.name), v)?;
        }
        if c.range[0] > c.range[1] {
            return Err(ModelError::BadValue {
                what: format!("range of {}", c.name),
                value: c.range[0],
            });
        }
    }
    Ok(())
}

/// Unique joint names; joint k moves body k, parents before children; at
/// most 3 rotations and 3 translations (OpenSim's CustomJoint); finite
/// frames and axes; coordinates that exist.
fn check_joints(joints: &[Joint], nc: usize) -> Result<(), ModelError> {
    unique_names("joint", joints.iter().map(|x| x.name.as_str()))?;
    for (k, j) in joints.iter().enumerate() {
        if j.rotations.len() > 3 || j.translations.len() > 3 {
            // OpenSim's CustomJoint limit; keeps every model exportable.
            return Err(ModelError::TooManyAxes {
                joint: j.name.clone(),
            });
        }
        if j.child.0 != k {
            return Err(ModelError::JointOrder {
                joint: k,
                name: j.name.clone(),
            });
        }
        if let Some(p) = j.parent {
            if p.0 >= k {
                return Err(ModelError::ParentAfterChild {
                    name: j.name.clone(),
                    parent: p.0,
                    child: k,
                });
            }
        }
        for fr in [&j.frame_in_parent, &j.frame_in_child] {
            for v in fr
                .translation
                .vector
                .iter()
                .chain(fr.rotation.coords.iter())
            {
                finite(|| format!("frame of joint {}", j.name), *v)?;
            }
        }
        for ax in j.rotations.iter().chain(j.translations.iter()) {
            for v in ax.axis.iter().chain([ax.scale, ax.offset].iter()) {
                finite(|| format!("axis of joint {}", j.name), *v)?;
            }
            if let Some(c) = ax.coord {
                if c.0 >= nc {
                    return Err(ModelError::BadReference {
                        what: "joint",
                        name: j.name.clone(),
                        kind: "coordinate",
                        index: c.0,
                    });
                }
            }
        }
    }
    Ok(())
}

/// Markers (unique names), ligament paths (two points or more) and contact
/// slots on bodies that exist, at finite positions.
fn check_attachments(markers: &[Marker], ligaments: &[Ligament], contact_slots: &[ContactSlot], nb: usize) -> Result<(), ModelError> {
    // an attachment's body must be one of the model's nb bodies
    let check_body = |what: &'static str, name: &dyn Fn() -> String, body: BodyId| {
        if body.0 >= nb {
            return Err(ModelError::BadReference { what, name: name(), kind: "body", index: body.0 });
        }
        Ok(())
    };
    unique_names("marker", markers.iter().map(|x| x.name.as_str()))?;
    for m in markers {
        check_body("marker", &|| m.name.clone(), m.body)?;
        for v in m.position_in_body.iter() {
            finite(|| format!("marker {}", m.name), *v)?;
        }
    }
    for l in ligaments {
        if l.path.len() < 2 {
            return Err(ModelError::ShortLigament {
                name: l.name.clone(),
            });
        }
        for p in &l.path {
            check_body("ligament", &|| l.name.clone(), p.body)?;
            for v in p.position_in_body.iter() {
                finite(|| format!("ligament {}", l.name), *v)?;
            }
        }
        finite(|| format!("rest length of {}", l.name), l.rest_length)?;
    }
    for s in contact_slots {
        check_body("contact slot", &|| format!("{:?}", s.region), s.body)?;
    }
    Ok(())
}

impl Model {
    /// Checks the parts and builds the model.
    pub fn new(parts: ModelParts) -> Result<Model, ModelError> {
        let ModelParts {
            name,
            side,
            bodies,
            joints,
            coordinates,
            markers,
            ligaments,
            contact_slots,
        } = parts;
        let nb = bodies.len();
        let nc = coordinates.len();
        if joints.len() != nb {
            return Err(ModelError::JointOrder {
                joint: joints.len().min(nb),
                name: "(count)".into(),
            });
        }
        check_bodies(&bodies)?;
        check_coordinates(&coordinates)?;
        check_joints(&joints, nc)?;
        check_attachments(&markers, &ligaments, &contact_slots, nb)?;
        // Which coordinates move which body: walk each body's chain to the ground.
        let mut moves_body = vec![false; nb * nc];
        for b in 0..nb {
            let mut cur = Some(BodyId(b));
            while let Some(c) = cur {
                let j = &joints[c.0];
                for ax in j.rotations.iter().chain(j.translations.iter()) {
                    if let Some(q) = ax.coord {
                        moves_body[b * nc + q.0] = true;
                    }
                }
                cur = j.parent;
            }
        }
        let mut model = Model {
            name,
            side: side.unwrap_or(Side::R),
            bodies,
            joints,
            coordinates,
            markers,
            ligaments,
            contact_slots,
            foot_bodies: None,
            reference_rotations: Vec::new(),
            moves_body,
        };
        model.foot_bodies = model.find_foot_bodies();
        // Anatomical frames are the body frames at zero coordinates (docs/conventions.md).
        let q0 = vec![0.0; nc];
        let mut ws = KinematicsWorkspace::new(&model);
        ws.update(&model, &q0)
            .map_err(|e| ModelError::Data(e.to_string()))?;
        model.reference_rotations = (0..nb)
            .map(|b| {
                ws.body_to_world(BodyId(b))
                    .map(|x| x.rotation)
                    .unwrap_or_default()
            })
            .collect();
        Ok(model)
    }

    /// The parts, for building a changed copy (scaling, mirroring, import).
    pub fn to_parts(&self) -> ModelParts {
        ModelParts {
            name: self.name.clone(),
            side: Some(self.side),
            bodies: self.bodies.clone(),
            joints: self.joints.clone(),
            coordinates: self.coordinates.clone(),
            markers: self.markers.clone(),
            ligaments: self.ligaments.clone(),
            contact_slots: self.contact_slots.clone(),
        }
    }

    fn find_foot_bodies(&self) -> Option<FootBodies> {
        let find = |keys: &[&str]| -> Option<BodyId> {
            self.bodies
                .iter()
                .position(|b| {
                    let n = b.name.to_ascii_lowercase();
                    keys.iter()
                        .any(|k| n == *k || n.starts_with(&format!("{k}_")))
                })
                .map(BodyId)
        };
        Some(FootBodies {
            shank: find(&["shank", "tibia"])?,
            talus: find(&["talus"])?,
            calcaneus: find(&["calcaneus", "calcn"])?,
            midfoot: find(&["midfoot"])?,
            forefoot: find(&["forefoot"])?,
            toes: find(&["toes"])?,
        })
    }

    /// Bodies, parents before children.
    pub fn bodies(&self) -> &[Body] {
        &self.bodies
    }
    /// Joints; joint k moves body k.
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }
    /// Coordinates, in `q` order.
    pub fn coordinates(&self) -> &[Coordinate] {
        &self.coordinates
    }
    /// Markers.
    pub fn markers(&self) -> &[Marker] {
        &self.markers
    }
    /// Ligament paths.
    pub fn ligaments(&self) -> &[Ligament] {
        &self.ligaments
    }
    /// Contact slots.
    pub fn contact_slots(&self) -> &[ContactSlot] {
        &self.contact_slots
    }
    /// The anatomical roles of the bodies, when the model has all six.
    pub fn foot_bodies(&self) -> Option<FootBodies> {
        self.foot_bodies
    }
    /// Number of coordinates (length of every `q`).
    pub fn coordinate_count(&self) -> usize {
        self.coordinates.len()
    }
    /// Body by name.
    pub fn body_id(&self, name: &str) -> Option<BodyId> {
        self.bodies.iter().position(|b| b.name == name).map(BodyId)
    }
    /// Marker by name.
    pub fn marker_id(&self, name: &str) -> Option<MarkerId> {
        self.markers
            .iter()
            .position(|m| m.name == name)
            .map(MarkerId)
    }
    /// Coordinate by name.
    pub fn coord_id(&self, name: &str) -> Option<CoordId> {
        self.coordinates
            .iter()
            .position(|c| c.name == name)
            .map(CoordId)
    }
    /// Default value of every coordinate, rad / m.
    pub fn default_coordinates(&self) -> Vec<f64> {
        self.coordinates.iter().map(|c| c.default).collect()
    }
    /// Lower bounds of all coordinates (box constraints), rad / m.
    pub fn lower_bounds(&self) -> Vec<f64> {
        self.coordinates.iter().map(|c| c.range[0]).collect()
    }
    /// Upper bounds of all coordinates (box constraints), rad / m.
    pub fn upper_bounds(&self) -> Vec<f64> {
        self.coordinates.iter().map(|c| c.range[1]).collect()
    }
    /// The ROM of each coordinate in the estimator's prior f_K (thesis
    /// 6.8), rad / m: its range of motion in walking where the model gives
    /// one ([`Coordinate::gait_range`]), else the range of its bounds.
    pub fn prior_ranges(&self) -> Vec<f64> {
        self.coordinates
            .iter()
            .map(|c| {
                c.gait_range
                    .filter(|r| r.is_finite() && *r > 0.0)
                    .unwrap_or((c.range[1] - c.range[0]).abs())
            })
            .collect()
    }
    /// Whether coordinate `c` moves body `b` (is on its chain to the ground).
    #[inline]
    pub fn coordinate_moves_body(&self, c: CoordId, b: BodyId) -> bool {
        self.moves_body
            .get(b.0 * self.coordinates.len() + c.0)
            .copied()
            .unwrap_or(false)
    }
    /// Body-to-world rotation at zero coordinates (the body's anatomical frame).
    pub fn reference_rotation(&self, b: BodyId) -> Option<&UnitQuaternion<f64>> {
        self.reference_rotations.get(b.0)
    }
    /// Whether the coordinates are exactly the 14 of [`FootCoord`], in order.
    pub fn has_standard_coordinates(&self) -> bool {
        self.coordinates.len() == 14
            && self
                .coordinates
                .iter()
                .zip(FootCoord::ALL.iter())
                .all(|(c, f)| c.name == f.name())
    }
    /// Total mass, kg.
    pub fn total_mass(&self) -> f64 {
        self.bodies.iter().map(|b| b.mass).sum()
    }

    /// A copy with the contact ellipsoid of `region` set (the contact
    /// model's fit). None when the model has no slot for that region.
    pub fn with_contact_ellipsoid(
        &self,
        region: ContactRegion,
        ellipsoid: ContactEllipsoid,
    ) -> Option<Model> {
        let mut m = self.clone();
        let slot = m.contact_slots.iter_mut().find(|s| s.region == region)?;
        slot.ellipsoid = Some(ellipsoid);
        Some(m)
    }

    /// The mirror image (z -> -z, docs/conventions.md "Left feet"): a left foot
    /// from a right one and back. Rotation axes become `-M a` (M = diag(1, 1, -1)),
    /// so each coordinate value keeps its anatomical meaning; translation axes
    /// become `M t`, except the ground joint's, which stay lab axes so the
    /// shank translations stay lab coordinates. Joint angles stay anatomical
    /// ([`joint_angles`] flips the coronal and transverse signs for the left side).
    pub fn mirrored(&self) -> Model {
        let m = |v: Vector3<f64>| Vector3::new(v.x, v.y, -v.z);
        let mq = |q: &UnitQuaternion<f64>| {
            // M R M for a proper rotation R = R(a, t) is R(-M a, t); for the
            // quaternion (w, v) that is (w, -M v).
            let c = q.quaternion().coords; // (i, j, k, w)
            UnitQuaternion::new_normalize(nalgebra::Quaternion::new(c[3], -c[0], -c[1], c[2]))
        };
        let mi = |x: &Isometry3<f64>| {
            Isometry3::from_parts(Translation3::from(m(x.translation.vector)), mq(&x.rotation))
        };
        let mut parts = self.to_parts();
        parts.name = match self.side {
            Side::R => parts.name.replace("right", "left"),
            Side::L => parts.name.replace("left", "right"),
        };
        parts.side = Some(match self.side {
            Side::R => Side::L,
            Side::L => Side::R,
        });
        for b in &mut parts.bodies {
            b.com_in_body = m(b.com_in_body);
            let mm = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -1.0));
            b.inertia_about_com = mm * b.inertia_about_com * mm;
        }
        for j in &mut parts.joints {
            j.frame_in_parent = mi(&j.frame_in_parent);
            j.frame_in_child = mi(&j.frame_in_child);
            for ax in &mut j.rotations {
                ax.axis = UnitVector3::new_unchecked(-m(ax.axis.into_inner()));
            }
            if j.parent.is_some() {
                for ax in &mut j.translations {
                    ax.axis = UnitVector3::new_unchecked(m(ax.axis.into_inner()));
                }
            }
        }
        for mk in &mut parts.markers {
            mk.position_in_body.coords = m(mk.position_in_body.coords);
        }
        for l in &mut parts.ligaments {
            for p in &mut l.path {
                p.position_in_body.coords = m(p.position_in_body.coords);
            }
        }
        for s in &mut parts.contact_slots {
            s.initial_centre_in_body.coords = m(s.initial_centre_in_body.coords);
            if let Some(e) = &mut s.ellipsoid {
                e.centre_in_body.coords = m(e.centre_in_body.coords);
                e.axes_in_body = mq(&e.axes_in_body);
            }
        }
        // Mirroring a valid model yields a valid model; fall back to self never happens
        // but keeps this infallible without a panic.
        Model::new(parts).unwrap_or_else(|_| self.clone())
    }

    /// This model with the walking ranges (the prior's scale,
    /// [`Coordinate::gait_range`]) of `reference`'s coordinates of the same
    /// name where it has none: an `.osim` file does not carry them, so a
    /// model that went through one (a patient's stored model) gets the
    /// built-in model's back and its estimates use the same prior.
    pub fn with_walking_ranges_of(&self, reference: &Model) -> Model {
        let mut parts = self.to_parts();
        for c in &mut parts.coordinates {
            if c.gait_range.is_none() {
                c.gait_range = reference.coordinates().iter().find(|r| r.name == c.name).and_then(|r| r.gait_range);
            }
        }
        // Only walking ranges changed, each one a valid reference's.
        Model::new(parts).unwrap_or_else(|_| self.clone())
    }

    /// Whether this model can stand in for `reference` in the estimator and
    /// the simulations: the same coordinates (names, order), every marker
    /// of `reference` by name, and the six foot bodies. The error says what
    /// differs.
    pub fn check_same_coordinates_and_markers(&self, reference: &Model) -> Result<(), String> {
        let names = |m: &Model| m.coordinates().iter().map(|c| c.name.clone()).collect::<Vec<_>>();
        if names(self) != names(reference) {
            return Err(format!("its coordinates are not the built-in model's {:?} in that order", names(reference)));
        }
        if let Some(missing) = reference.markers().iter().find(|m| self.marker_id(&m.name).is_none()) {
            return Err(format!("it has no marker {}", missing.name));
        }
        if self.foot_bodies().is_none() {
            return Err("it lacks the shank, talus, calcaneus, midfoot, forefoot and toes bodies".into());
        }
        Ok(())
    }

    /// A short human-readable summary (the CLI's `model show`).
    pub fn summary(&self) -> String {
        self.to_string()
    }
}

impl fmt::Display for Model {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "model '{}' ({} foot), total mass {:.3} kg",
            self.name,
            match self.side {
                Side::R => "right",
                Side::L => "left",
            },
            self.total_mass()
        )?;
        writeln!(f, "bodies ({}):", self.bodies.len())?;
        for (k, b) in self.bodies.iter().enumerate() {
            let j = &self.joints[k];
            let parent = j
                .parent
                .and_then(|p| self.bodies.get(p.0))
                .map(|p| p.name.as_str())
                .unwrap_or("ground");
            writeln!(
                f,
                "  {:<10} mass {:.4} kg, joint '{}' to {}",
                b.name, b.mass, j.name, parent
            )?;
        }
        writeln!(f, "coordinates ({}):", self.coordinates.len())?;
        for c in &self.coordinates {
            let (lo, hi, u) = match c.kind {
                AxisKind::Rotation => (c.range[0].to_degrees(), c.range[1].to_degrees(), "deg"),
                AxisKind::Translation => (c.range[0], c.range[1], "m"),
            };
            writeln!(f, "  {:<18} [{:>8.2}, {:>8.2}] {}", c.name, lo, hi, u)?;
        }
        write!(f, "markers ({}):", self.markers.len())?;
        for m in &self.markers {
            write!(f, " {}", m.name)?;
        }
        writeln!(f)?;
        writeln!(f, "ligaments: {}", self.ligaments.len())?;
        write!(f, "contact slots:")?;
        for s in &self.contact_slots {
            let b = self
                .bodies
                .get(s.body.0)
                .map(|b| b.name.as_str())
                .unwrap_or("?");
            write!(
                f,
                " {:?}@{}{}",
                s.region,
                b,
                if s.ellipsoid.is_some() {
                    "(fitted)"
                } else {
                    ""
                }
            )?;
        }
        writeln!(f)
    }
}

/// The 14 coordinates of the standard foot model, in `q` order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FootCoord {
    /// Shank rotation about lab z, rad.
    ShankTilt = 0,
    /// Shank rotation about its x, rad.
    ShankList,
    /// Shank rotation about its long axis y, rad.
    ShankRotation,
    /// Shank translation along lab x, m.
    ShankTx,
    /// Shank translation along lab y, m.
    ShankTy,
    /// Shank translation along lab z, m.
    ShankTz,
    /// Ankle, rad.
    AnkleAngle,
    /// Subtalar, rad.
    SubtalarAngle,
    /// Midtarsal longitudinal axis, rad.
    MidtarsalAp,
    /// Midtarsal oblique axis, rad.
    MidtarsalOblique,
    /// First ray, rad.
    TmtRay1,
    /// Fifth ray, rad.
    TmtRay5,
    /// MTP flexion, rad.
    MtpFlexion,
    /// MTP abduction, rad.
    MtpAbduction,
}

impl FootCoord {
    /// All 14, in order.
    pub const ALL: [FootCoord; 14] = [
        FootCoord::ShankTilt,
        FootCoord::ShankList,
        FootCoord::ShankRotation,
        FootCoord::ShankTx,
        FootCoord::ShankTy,
        FootCoord::ShankTz,
        FootCoord::AnkleAngle,
        FootCoord::SubtalarAngle,
        FootCoord::MidtarsalAp,
        FootCoord::MidtarsalOblique,
        FootCoord::TmtRay1,
        FootCoord::TmtRay5,
        FootCoord::MtpFlexion,
        FootCoord::MtpAbduction,
    ];
    /// The 8 foot coordinates (without the shank's 6).
    pub const FOOT: [FootCoord; 8] = [
        FootCoord::AnkleAngle,
        FootCoord::SubtalarAngle,
        FootCoord::MidtarsalAp,
        FootCoord::MidtarsalOblique,
        FootCoord::TmtRay1,
        FootCoord::TmtRay5,
        FootCoord::MtpFlexion,
        FootCoord::MtpAbduction,
    ];
    /// Index in `q`.
    pub fn index(self) -> usize {
        self as usize
    }
    /// The coordinate's name (`.mot` column).
    pub fn name(self) -> &'static str {
        match self {
            FootCoord::ShankTilt => "shank_tilt",
            FootCoord::ShankList => "shank_list",
            FootCoord::ShankRotation => "shank_rotation",
            FootCoord::ShankTx => "shank_tx",
            FootCoord::ShankTy => "shank_ty",
            FootCoord::ShankTz => "shank_tz",
            FootCoord::AnkleAngle => "ankle_angle",
            FootCoord::SubtalarAngle => "subtalar_angle",
            FootCoord::MidtarsalAp => "midtarsal_ap",
            FootCoord::MidtarsalOblique => "midtarsal_oblique",
            FootCoord::TmtRay1 => "tmt_ray1",
            FootCoord::TmtRay5 => "tmt_ray5",
            FootCoord::MtpFlexion => "mtp_flexion",
            FootCoord::MtpAbduction => "mtp_abduction",
        }
    }
    /// Rotation or translation.
    pub fn kind(self) -> AxisKind {
        match self {
            FootCoord::ShankTx | FootCoord::ShankTy | FootCoord::ShankTz => AxisKind::Translation,
            _ => AxisKind::Rotation,
        }
    }
}

/// A typed coordinate vector of the standard 14-coordinate model, rad / m.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Coords(pub [f64; 14]);

impl Coords {
    /// All zeros: the neutral standing pose of the built-in model.
    pub fn neutral() -> Coords {
        Coords([0.0; 14])
    }
    /// As a slice, for [`KinematicsWorkspace::update`].
    pub fn as_slice(&self) -> &[f64] {
        &self.0
    }
    /// From a slice of exactly 14 values.
    pub fn from_slice(q: &[f64]) -> Option<Coords> {
        <[f64; 14]>::try_from(q).ok().map(Coords)
    }
}

impl std::ops::Index<FootCoord> for Coords {
    type Output = f64;
    fn index(&self, c: FootCoord) -> &f64 {
        &self.0[c as usize]
    }
}
impl std::ops::IndexMut<FootCoord> for Coords {
    fn index_mut(&mut self, c: FootCoord) -> &mut f64 {
        &mut self.0[c as usize]
    }
}

/// Errors of the kinematics calls (wrong sizes or ids from another model).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum KinematicsError {
    /// `q` has the wrong length.
    #[error("expected {expected} coordinates, got {got}")]
    CoordinateCount { expected: usize, got: usize },
    /// A coordinate is NaN or infinite.
    #[error("coordinate {index} is not finite")]
    NonFinite { index: usize },
    /// A body id out of range.
    #[error("no body {0}")]
    NoBody(usize),
    /// A marker id out of range.
    #[error("no marker {0}")]
    NoMarker(usize),
}
