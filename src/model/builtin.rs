//! The built-in right-foot model, read from `builtin_foot.json` (every number
//! there carries its `source`). Inertias are computed here from each body's
//! mass and bounding-box dimensions (solid cuboid, axes along the body frame):
//! `Ixx = m (h^2 + w^2) / 12`, `Iyy = m (l^2 + w^2) / 12`, `Izz = m (l^2 + h^2) / 12`
//! with `[l, h, w]` the box's x, y, z sizes in m. Known limit: the real bones'
//! principal axes are not the body axes, so products of inertia are neglected.

use super::{
    AxisKind, Body, BodyId, BodyPoint, ContactRegion, ContactSlot, CoordId, Coordinate, Joint,
    JointAxis, Ligament, Marker, Model, ModelError, ModelParts, Side,
};
use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, UnitVector3, Vector3};
use serde::Deserialize;

/// The data file, embedded.
pub const BUILTIN_JSON: &str = include_str!("builtin_foot.json");

#[derive(Deserialize)]
struct Cited<T> {
    value: T,
    #[allow(dead_code)]
    source: String,
}

#[derive(Deserialize)]
struct BodySpec {
    name: String,
    mass: Cited<f64>,
    com: Cited<[f64; 3]>,
    #[serde(rename = "box")]
    box_dims: Cited<[f64; 3]>,
}

#[derive(Deserialize)]
struct AxisSpec {
    coord: String,
    axis: Cited<[f64; 3]>,
}

#[derive(Deserialize)]
struct JointSpec {
    name: String,
    parent: Option<String>,
    child: String,
    location_in_parent: Cited<[f64; 3]>,
    rotations: Vec<AxisSpec>,
    translations: Vec<AxisSpec>,
}

#[derive(Deserialize)]
struct CoordSpec {
    name: String,
    kind: String,
    #[serde(default)]
    range_deg: Option<[f64; 2]>,
    #[serde(default)]
    range: Option<[f64; 2]>,
    source: String,
    /// Range of motion in walking, deg (rotations only): the prior's scale.
    #[serde(default)]
    gait_range_deg: Option<f64>,
    #[serde(default)]
    gait_range_source: Option<String>,
}

#[derive(Deserialize)]
struct MarkerSpec {
    name: String,
    body: String,
    position: Cited<[f64; 3]>,
}

#[derive(Deserialize)]
struct PointSpec {
    body: String,
    position: [f64; 3],
}

#[derive(Deserialize)]
struct LigamentSpec {
    name: String,
    path: Vec<PointSpec>,
    rest_length: Cited<f64>,
}

#[derive(Deserialize)]
struct SlotSpec {
    region: String,
    body: String,
    initial_centre: Cited<[f64; 3]>,
}

#[derive(Deserialize)]
struct ModelSpec {
    name: String,
    bodies: Vec<BodySpec>,
    joints: Vec<JointSpec>,
    coordinates: Vec<CoordSpec>,
    markers: Vec<MarkerSpec>,
    ligaments: Vec<LigamentSpec>,
    contact_slots: Vec<SlotSpec>,
}

/// Solid-cuboid inertia about the centre, `[l, h, w]` along body x, y, z (m).
pub(crate) fn box_inertia(mass: f64, dims: [f64; 3]) -> Matrix3<f64> {
    let [l, h, w] = dims;
    Matrix3::from_diagonal(&Vector3::new(
        mass * (h * h + w * w) / 12.0,
        mass * (l * l + w * w) / 12.0,
        mass * (l * l + h * h) / 12.0,
    ))
}

/// A coordinate of the JSON layout: rotations' ranges in degrees, a gait
/// range only with its source and only on a rotation.
fn coordinate_from_spec(c: &CoordSpec) -> Result<Coordinate, ModelError> {
    let (kind, range) = match (c.kind.as_str(), c.range_deg, c.range) {
        ("rotation", Some([a, b]), _) => {
            (AxisKind::Rotation, [a.to_radians(), b.to_radians()])
        }
        ("translation", _, Some(r)) => (AxisKind::Translation, r),
        _ => {
            return Err(ModelError::Data(format!(
                "coordinate '{}': kind/range",
                c.name
            )))
        }
    };
    if c.gait_range_deg.is_some() != c.gait_range_source.is_some() {
        return Err(ModelError::Data(format!(
            "coordinate '{}': gait_range_deg needs its gait_range_source",
            c.name
        )));
    }
    Ok(Coordinate {
        name: c.name.clone(),
        kind,
        range,
        default: 0.0,
        source: c.source.clone(),
        gait_range: match (kind, c.gait_range_deg) {
            (AxisKind::Rotation, Some(d)) => Some(d.to_radians()),
            (_, None) => None,
            (_, Some(_)) => {
                return Err(ModelError::Data(format!(
                    "coordinate '{}': gait_range_deg on a translation",
                    c.name
                )))
            }
        },
    })
}

/// A contact region by its name in the JSON layout.
fn contact_region(name: &str) -> Result<ContactRegion, ModelError> {
    match name {
        "calcaneus" => Ok(ContactRegion::Calcaneus),
        "midfoot" => Ok(ContactRegion::Midfoot),
        "forefoot" => Ok(ContactRegion::Forefoot),
        "toes" => Ok(ContactRegion::Toes),
        other => Err(ModelError::Data(format!("unknown contact region '{other}'"))),
    }
}

/// Builds a model from the JSON layout of `builtin_foot.json`.
pub(crate) fn model_from_json(text: &str) -> Result<Model, ModelError> {
    let spec: ModelSpec =
        serde_json::from_str(text).map_err(|e| ModelError::Data(e.to_string()))?;
    let body_index = |name: &str| -> Result<BodyId, ModelError> {
        spec.bodies
            .iter()
            .position(|b| b.name == name)
            .map(BodyId)
            .ok_or_else(|| ModelError::Data(format!("unknown body '{name}'")))
    };
    let coord_index = |name: &str| -> Result<CoordId, ModelError> {
        spec.coordinates
            .iter()
            .position(|c| c.name == name)
            .map(CoordId)
            .ok_or_else(|| ModelError::Data(format!("unknown coordinate '{name}'")))
    };
    let unit = |v: [f64; 3], what: &str| -> Result<UnitVector3<f64>, ModelError> {
        UnitVector3::try_new(Vector3::from(v), 1e-12).ok_or(ModelError::ZeroAxis {
            joint: what.to_string(),
        })
    };
    let bodies = spec
        .bodies
        .iter()
        .map(|b| Body {
            name: b.name.clone(),
            mass: b.mass.value,
            com_in_body: Vector3::from(b.com.value),
            inertia_about_com: box_inertia(b.mass.value, b.box_dims.value),
        })
        .collect();
    let mut joints = Vec::new();
    for j in &spec.joints {
        let axes = |list: &[AxisSpec], kind: AxisKind| -> Result<Vec<JointAxis>, ModelError> {
            list.iter()
                .map(|a| {
                    Ok(JointAxis {
                        kind,
                        axis: unit(a.axis.value, &j.name)?,
                        coord: Some(coord_index(&a.coord)?),
                        scale: 1.0,
                        offset: 0.0,
                    })
                })
                .collect()
        };
        joints.push(Joint {
            name: j.name.clone(),
            parent: j.parent.as_deref().map(body_index).transpose()?,
            child: body_index(&j.child)?,
            frame_in_parent: Isometry3::from_parts(
                Translation3::from(Vector3::from(j.location_in_parent.value)),
                UnitQuaternion::identity(),
            ),
            frame_in_child: Isometry3::identity(),
            rotations: axes(&j.rotations, AxisKind::Rotation)?,
            translations: axes(&j.translations, AxisKind::Translation)?,
        });
    }
    let coordinates = spec
        .coordinates
        .iter()
        .map(coordinate_from_spec)
        .collect::<Result<Vec<_>, _>>()?;
    let markers = spec
        .markers
        .iter()
        .map(|m| {
            Ok(Marker {
                name: m.name.clone(),
                body: body_index(&m.body)?,
                position_in_body: Point3::from(m.position.value),
            })
        })
        .collect::<Result<Vec<_>, ModelError>>()?;
    let ligaments = spec
        .ligaments
        .iter()
        .map(|l| {
            Ok(Ligament {
                name: l.name.clone(),
                path: l
                    .path
                    .iter()
                    .map(|p| {
                        Ok(BodyPoint {
                            body: body_index(&p.body)?,
                            position_in_body: Point3::from(p.position),
                        })
                    })
                    .collect::<Result<Vec<_>, ModelError>>()?,
                rest_length: l.rest_length.value,
            })
        })
        .collect::<Result<Vec<_>, ModelError>>()?;
    let contact_slots = spec
        .contact_slots
        .iter()
        .map(|s| {
            Ok(ContactSlot {
                region: contact_region(&s.region)?,
                body: body_index(&s.body)?,
                initial_centre_in_body: Point3::from(s.initial_centre.value),
                ellipsoid: None,
            })
        })
        .collect::<Result<Vec<_>, ModelError>>()?;
    // Joint k must move body k: sort joints by child.
    joints.sort_by_key(|j: &Joint| j.child.0);
    Model::new(ModelParts {
        name: spec.name,
        side: Some(Side::R),
        bodies,
        joints,
        coordinates,
        markers,
        ligaments,
        contact_slots,
    })
}

/// The built-in right-foot model (docs/method.md section 3).
///
/// The data file is embedded and checked by the tests, so this cannot fail
/// at run time; should the embedded file ever be broken, the error surfaces
/// through [`try_builtin`].
pub fn builtin() -> Model {
    match try_builtin() {
        Ok(m) => m,
        // The embedded file is a compile-time constant covered by tests.
        Err(e) => unreachable!("embedded builtin_foot.json is invalid: {e}"),
    }
}

/// The built-in model, or why the embedded data did not build.
pub fn try_builtin() -> Result<Model, ModelError> {
    model_from_json(BUILTIN_JSON)
}

/// The built-in model for a side: mirrored for the left foot.
pub fn builtin_for_side(side: Side) -> Model {
    match side {
        Side::R => builtin(),
        Side::L => builtin().mirrored(),
    }
}
