//! OpenSim `.osim` interchange (OpenSim 4.x XML, document version >= 40000).
//!
//! **Import** reads bodies (mass, mass centre, inertia), PhysicalOffsetFrames
//! (translation + body-fixed X-Y-Z orientation), joints (CustomJoint with its
//! SpatialTransform of LinearFunction / Constant / MultiplierFunction axes,
//! PinJoint, SliderJoint, UniversalJoint, BallJoint, WeldJoint, FreeJoint),
//! coordinates (range, default; a locked coordinate becomes a zero-width
//! range), markers on bodies or offset frames, and ligament paths
//! (`Ligament` with fixed PathPoints). Anything whose kinematics podokin
//! cannot reproduce (spline or polynomial transform functions, unknown joint
//! types, 3.x documents, kinematic loops) is an [`OsimError`]; things that do
//! not change marker kinematics but are dropped (constraints, muscles and
//! other forces, wrap objects, contact geometry, markers on the ground)
//! come back as [`Warning`]s.
//!
//! **Export** writes every joint as a CustomJoint (a WeldJoint when it has
//! no axis; exactly OpenSim's
//! semantics, see [`crate::model`]): the joint's rotations as rotation1..k,
//! unused rotation slots as Constant 0 about axes completing an independent
//! set (OpenSim requires three independent rotation axes), likewise for
//! translations; ligaments as `Ligament` with their path points (podokin's
//! ligament forces live in dynamics: the exported `pcsa_force` is 0, so the
//! exported model carries the ligament geometry but exerts no ligament force).

use super::{
    AxisKind, Body, BodyId, BodyPoint, ContactRegion, ContactSlot, CoordId, Coordinate, Joint,
    JointAxis, Ligament, Marker, Model, ModelError, ModelParts, Side,
};
use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, UnitVector3, Vector3};
use std::collections::HashMap;
use std::fmt::Write as _;

/// Something dropped on import that does not change the marker kinematics.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct Warning {
    /// The element (`ConstraintSet/CoordinateCouplerConstraint 'knee_coupling'`).
    pub element: String,
    /// What was done with it.
    pub message: String,
}

/// An `.osim` file podokin cannot represent faithfully.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OsimError {
    /// Not well-formed XML.
    #[error("XML: {0}")]
    Xml(String),
    /// No `<OpenSimDocument><Model>`.
    #[error("not an OpenSim model document (no OpenSimDocument/Model)")]
    NotOpenSim,
    /// An OpenSim 3.x document (joints inside bodies).
    #[error(
        "OpenSim document version {0} is not supported: open and save it with OpenSim 4 first"
    )]
    UnsupportedVersion(u32),
    /// A required element is missing.
    #[error("{context}: missing <{element}>")]
    Missing { context: String, element: String },
    /// A number that does not parse (or the wrong count of them).
    #[error("{context}: cannot read <{element}> '{text}'")]
    BadNumber {
        context: String,
        element: String,
        text: String,
    },
    /// A joint type podokin does not implement.
    #[error("joint '{name}': type {kind} is not supported")]
    UnsupportedJoint { name: String, kind: String },
    /// A transform-axis function other than linear or constant.
    #[error("joint '{joint}', {axis}: function {kind} is not supported (only LinearFunction, Constant, MultiplierFunction of them)")]
    UnsupportedFunction {
        joint: String,
        axis: String,
        kind: String,
    },
    /// A transform axis driven by more than one coordinate.
    #[error("joint '{joint}', {axis}: driven by {count} coordinates; only one is supported")]
    MultiCoordinateAxis {
        joint: String,
        axis: String,
        count: usize,
    },
    /// A frame path that does not resolve.
    #[error("{context}: unknown frame '{path}'")]
    UnknownFrame { context: String, path: String },
    /// A transform axis names a coordinate its joint does not have.
    #[error("joint '{joint}': unknown coordinate '{name}'")]
    UnknownCoordinate { joint: String, name: String },
    /// Bodies that are not a tree rooted at the ground.
    #[error("topology: {0}")]
    Topology(String),
    /// The imported parts do not make a valid model.
    #[error("model: {0}")]
    Model(#[from] ModelError),
}

fn fmt3(v: &Vector3<f64>) -> String {
    format!("{} {} {}", v.x, v.y, v.z)
}

/// Body-fixed X-Y-Z angles `(a, b, c)` with `R = Rx(a) Ry(b) Rz(c)` (OpenSim's frame orientation).
fn xyz_body_fixed(r: &UnitQuaternion<f64>) -> Vector3<f64> {
    let m = r.to_rotation_matrix();
    let m = m.matrix();
    let b = m[(0, 2)].clamp(-1.0, 1.0).asin();
    let a = (-m[(1, 2)]).atan2(m[(2, 2)]);
    let c = (-m[(0, 1)]).atan2(m[(0, 0)]);
    Vector3::new(a, b, c)
}

fn from_xyz_body_fixed(v: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), v.x)
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), v.y)
        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), v.z)
}

/// Completes `used` (1 or 2 independent unit vectors) to three independent axes.
fn complete_axes(used: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
    let mut out: Vec<Vector3<f64>> = used.to_vec();
    while out.len() < 3 {
        let next = match out.len() {
            0 => Vector3::x(),
            1 => {
                let a = out[0];
                // Any vector not parallel to a, orthogonalised.
                let trial = if a.x.abs() < 0.9 {
                    Vector3::x()
                } else {
                    Vector3::y()
                };
                (trial - a * a.dot(&trial)).normalize()
            }
            _ => out[0].cross(&out[1]).normalize(),
        };
        out.push(next);
    }
    out
}

/// OpenSim component names may not contain `\ * + space tab newline /`
/// (Component.cpp); those become `_`, then XML-escaped.
fn xml_escape(s: &str) -> String {
    let s: String = s
        .chars()
        .map(|c| if "\\*+ \t\n/".contains(c) { '_' } else { c })
        .collect();
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// The model as an OpenSim 4 `.osim` document.
pub fn export_osim(model: &Model) -> String {
    let mut s = String::new();
    let _ = writeln!(s, r#"<?xml version="1.0" encoding="UTF-8" ?>"#);
    let _ = writeln!(s, r#"<OpenSimDocument Version="40000">"#);
    let _ = writeln!(s, r#"  <Model name="{}">"#, xml_escape(&model.name));
    let _ = writeln!(s, "    <credits>exported by podokin; sources of every number: podokin src/model/builtin_foot.json</credits>");
    let _ = writeln!(
        s,
        "    <length_units>meters</length_units>\n    <force_units>N</force_units>"
    );
    let _ = writeln!(
        s,
        "    <ground_acceleration_gravity>0 -9.80665 0</ground_acceleration_gravity>"
    );
    let _ = writeln!(s, r#"    <BodySet name="bodyset"><objects>"#);
    for b in model.bodies() {
        let i = &b.inertia_about_com;
        let _ = writeln!(
            s,
            r#"      <Body name="{}"><mass>{}</mass><mass_center>{}</mass_center><inertia>{} {} {} {} {} {}</inertia></Body>"#,
            xml_escape(&b.name),
            b.mass,
            fmt3(&b.com_in_body),
            i[(0, 0)],
            i[(1, 1)],
            i[(2, 2)],
            i[(0, 1)],
            i[(0, 2)],
            i[(1, 2)]
        );
    }
    let _ = writeln!(s, "    </objects></BodySet>");
    let _ = writeln!(s, r#"    <JointSet name="jointset"><objects>"#);
    // Each coordinate is declared by the first joint that uses it.
    let mut declared = vec![false; model.coordinate_count()];
    for j in model.joints() {
        write_joint(&mut s, model, j, &mut declared);
    }
    let _ = writeln!(s, "    </objects></JointSet>");
    let _ = writeln!(s, r#"    <MarkerSet name="markerset"><objects>"#);
    for m in model.markers() {
        let body = model
            .bodies()
            .get(m.body.0)
            .map(|b| xml_escape(&b.name))
            .unwrap_or_default();
        let _ = writeln!(
            s,
            r#"      <Marker name="{}"><socket_parent_frame>/bodyset/{body}</socket_parent_frame><location>{}</location><fixed>false</fixed></Marker>"#,
            xml_escape(&m.name),
            fmt3(&m.position_in_body.coords)
        );
    }
    let _ = writeln!(s, "    </objects></MarkerSet>");
    write_ligaments(&mut s, model);
    let _ = writeln!(s, "  </Model>\n</OpenSimDocument>");
    s
}

/// One joint of [`export_osim`]: a WeldJoint without axes, else a
/// CustomJoint with its coordinates (each declared by the first joint that
/// uses it: `declared`), offset frames and SpatialTransform.
fn write_joint(s: &mut String, model: &Model, j: &super::Joint, declared: &mut [bool]) {
    let jn = xml_escape(&j.name);
    let parent_path = match j.parent.and_then(|p| model.bodies().get(p.0)) {
        Some(p) => format!("/bodyset/{}", xml_escape(&p.name)),
        None => "/ground".to_string(),
    };
    let child_path = model
        .bodies()
        .get(j.child.0)
        .map(|c| format!("/bodyset/{}", xml_escape(&c.name)))
        .unwrap_or_default();
    // A joint without any axis is a WeldJoint (OpenSim 4.6 crashes on a
    // CustomJoint without coordinates).
    let weld = j.rotations.is_empty() && j.translations.is_empty();
    let joint_type = if weld { "WeldJoint" } else { "CustomJoint" };
    let _ = writeln!(s, r#"      <{joint_type} name="{jn}">"#);
    let _ = writeln!(
        s,
        "        <socket_parent_frame>{jn}_parent_offset</socket_parent_frame>"
    );
    let _ = writeln!(
        s,
        "        <socket_child_frame>{jn}_child_offset</socket_child_frame>"
    );
    let _ = writeln!(s, "        <coordinates>");
    for ax in j.rotations.iter().chain(j.translations.iter()) {
        if let Some(c) = ax.coord {
            if let (Some(false), Some(coord)) =
                (declared.get(c.0).copied(), model.coordinates().get(c.0))
            {
                declared[c.0] = true;
                let _ = writeln!(
                    s,
                    r#"          <Coordinate name="{}"><default_value>{}</default_value><default_speed_value>0</default_speed_value><range>{} {}</range><clamped>false</clamped><locked>false</locked></Coordinate>"#,
                    xml_escape(&coord.name),
                    coord.default,
                    coord.range[0],
                    coord.range[1]
                );
            }
        }
    }
    let _ = writeln!(s, "        </coordinates>");
    let _ = writeln!(s, "        <frames>");
    for (suffix, path, x) in [
        ("parent", &parent_path, &j.frame_in_parent),
        ("child", &child_path, &j.frame_in_child),
    ] {
        let _ = writeln!(
            s,
            r#"          <PhysicalOffsetFrame name="{jn}_{suffix}_offset"><socket_parent>{path}</socket_parent><translation>{}</translation><orientation>{}</orientation></PhysicalOffsetFrame>"#,
            fmt3(&x.translation.vector),
            fmt3(&xyz_body_fixed(&x.rotation))
        );
    }
    let _ = writeln!(s, "        </frames>");
    if weld {
        let _ = writeln!(s, "      </WeldJoint>");
        return;
    }
    let _ = writeln!(s, "        <SpatialTransform>");
    for (kind, list) in [("rotation", &j.rotations), ("translation", &j.translations)] {
        let used: Vec<Vector3<f64>> = list.iter().map(|a| a.axis.into_inner()).collect();
        let axes = complete_axes(&used);
        for (k, dir) in axes.iter().enumerate() {
            let ax = list.get(k);
            let coord_name = ax
                .and_then(|a| a.coord)
                .and_then(|c| model.coordinates().get(c.0))
                .map(|c| xml_escape(&c.name))
                .unwrap_or_default();
            let func = match ax {
                Some(a) if a.coord.is_some() => format!(
                    r#"<LinearFunction name="function"><coefficients>{} {}</coefficients></LinearFunction>"#,
                    a.scale, a.offset
                ),
                Some(a) => format!(
                    r#"<Constant name="function"><value>{}</value></Constant>"#,
                    a.offset
                ),
                None => r#"<Constant name="function"><value>0</value></Constant>"#.to_string(),
            };
            let _ = writeln!(
                s,
                r#"          <TransformAxis name="{kind}{}"><coordinates>{coord_name}</coordinates><axis>{}</axis>{func}</TransformAxis>"#,
                k + 1,
                fmt3(dir)
            );
        }
    }
    let _ = writeln!(s, "        </SpatialTransform>");
    let _ = writeln!(s, "      </CustomJoint>");
}

/// The ligaments of [`export_osim`] as OpenSim `Ligament`s (paths only:
/// their force scale is 0, podokin's dynamics computes the forces).
fn write_ligaments(s: &mut String, model: &Model) {
    if !model.ligaments().is_empty() {
        let _ = writeln!(s, r#"    <ForceSet name="forceset"><objects>"#);
        for l in model.ligaments() {
            let _ = writeln!(
                s,
                r#"      <Ligament name="{}"><appliesForce>false</appliesForce>"#,
                xml_escape(&l.name)
            );
            let _ = writeln!(
                s,
                r#"        <GeometryPath name="geometrypath"><PathPointSet><objects>"#
            );
            for (k, p) in l.path.iter().enumerate() {
                let body = model
                    .bodies()
                    .get(p.body.0)
                    .map(|b| xml_escape(&b.name))
                    .unwrap_or_default();
                let _ = writeln!(
                    s,
                    r#"          <PathPoint name="{}-P{}"><socket_parent_frame>/bodyset/{body}</socket_parent_frame><location>{}</location></PathPoint>"#,
                    xml_escape(&l.name),
                    k + 1,
                    fmt3(&p.position_in_body.coords)
                );
            }
            let _ = writeln!(s, "        </objects></PathPointSet></GeometryPath>");
            // Normalised Blankevoort curve (docs/method.md 6.1, e_l = 0.03) sampled in
            // strain; the force scale is 0 (forces are podokin's dynamics).
            let xs = [0.9, 1.0, 1.015, 1.03, 1.045, 1.06, 1.1, 1.16, 1.3];
            let ys: Vec<f64> = xs
                .iter()
                .map(|x: &f64| {
                    let e = x - 1.0;
                    if e <= 0.0 {
                        0.0
                    } else if e <= 0.06 {
                        e * e / (4.0 * 0.03)
                    } else {
                        e - 0.03
                    }
                })
                .collect();
            let join = |v: &[f64]| {
                v.iter()
                    .map(|x| x.to_string())
                    .collect::<Vec<_>>()
                    .join(" ")
            };
            let _ = writeln!(
                s,
                r#"        <resting_length>{}</resting_length><pcsa_force>0</pcsa_force><SimmSpline name="force_length_curve"><x>{}</x><y>{}</y></SimmSpline>"#,
                l.rest_length,
                join(&xs),
                join(&ys)
            );
            let _ = writeln!(s, "      </Ligament>");
        }
        let _ = writeln!(s, "    </objects></ForceSet>");
    }
}

// ---------------------------------------------------------------- import

type Node<'a, 'i> = roxmltree::Node<'a, 'i>;

fn child<'a, 'i>(n: Node<'a, 'i>, name: &str) -> Option<Node<'a, 'i>> {
    n.children()
        .find(|c| c.is_element() && c.tag_name().name() == name)
}

fn text_of(n: Node, name: &str) -> Option<String> {
    child(n, name).map(|c| c.text().unwrap_or("").trim().to_string())
}

fn numbers(n: Node, name: &str, context: &str) -> Result<Option<Vec<f64>>, OsimError> {
    let Some(t) = text_of(n, name) else {
        return Ok(None);
    };
    let v: Result<Vec<f64>, _> = t.split_whitespace().map(|x| x.parse::<f64>()).collect();
    match v {
        Ok(v) if v.iter().all(|x| x.is_finite()) => Ok(Some(v)),
        _ => Err(OsimError::BadNumber {
            context: context.into(),
            element: name.into(),
            text: t,
        }),
    }
}

fn vec3(
    n: Node,
    name: &str,
    context: &str,
    default: Option<Vector3<f64>>,
) -> Result<Vector3<f64>, OsimError> {
    match numbers(n, name, context)? {
        Some(v) if v.len() == 3 => Ok(Vector3::new(v[0], v[1], v[2])),
        Some(v) => Err(OsimError::BadNumber {
            context: context.into(),
            element: name.into(),
            text: format!("{} values", v.len()),
        }),
        None => default.ok_or_else(|| OsimError::Missing {
            context: context.into(),
            element: name.into(),
        }),
    }
}

fn number(n: Node, name: &str, context: &str, default: Option<f64>) -> Result<f64, OsimError> {
    match numbers(n, name, context)? {
        Some(v) if v.len() == 1 => Ok(v[0]),
        Some(v) => Err(OsimError::BadNumber {
            context: context.into(),
            element: name.into(),
            text: format!("{} values", v.len()),
        }),
        None => default.ok_or_else(|| OsimError::Missing {
            context: context.into(),
            element: name.into(),
        }),
    }
}

fn objects<'a, 'i>(model: Node<'a, 'i>, set: &str) -> Vec<Node<'a, 'i>> {
    child(model, set)
        .and_then(|s| child(s, "objects"))
        .map(|o| o.children().filter(|c| c.is_element()).collect())
        .unwrap_or_default()
}

/// Where a frame sits: on a body (Some) or the ground (None), and its pose there.
#[derive(Clone, Copy)]
struct FrameRef {
    body: Option<usize>,
    in_base: Isometry3<f64>,
}

struct FrameTable<'a, 'i> {
    body_index: HashMap<String, usize>,
    /// Offset frames by absolute path: node and the path scope for relative sockets.
    offsets: HashMap<String, Node<'a, 'i>>,
}

impl FrameTable<'_, '_> {
    /// Resolves a socket path seen from `scope` (the owning component's path).
    fn resolve(
        &self,
        path: &str,
        scope: &str,
        context: &str,
        depth: usize,
    ) -> Result<FrameRef, OsimError> {
        let unknown = || OsimError::UnknownFrame {
            context: context.into(),
            path: path.into(),
        };
        if depth > 32 {
            return Err(unknown());
        }
        let abs = if path.starts_with('/') {
            path.to_string()
        } else {
            // Relative: resolve "..", "." against the scope.
            let mut parts: Vec<&str> = scope.split('/').filter(|p| !p.is_empty()).collect();
            for p in path.split('/') {
                match p {
                    "" | "." => {}
                    ".." => {
                        parts.pop();
                    }
                    other => parts.push(other),
                }
            }
            format!("/{}", parts.join("/"))
        };
        if abs == "/ground" {
            return Ok(FrameRef {
                body: None,
                in_base: Isometry3::identity(),
            });
        }
        if let Some(name) = abs.strip_prefix("/bodyset/") {
            if let Some(&b) = self.body_index.get(name) {
                return Ok(FrameRef {
                    body: Some(b),
                    in_base: Isometry3::identity(),
                });
            }
        }
        if let Some(node) = self.offsets.get(&abs) {
            let parent = text_of(*node, "socket_parent").ok_or_else(unknown)?;
            let owner = abs.rsplit_once('/').map(|(a, _)| a).unwrap_or("");
            let base = self.resolve(&parent, owner, context, depth + 1)?;
            let t = vec3(*node, "translation", context, Some(Vector3::zeros()))?;
            let o = vec3(*node, "orientation", context, Some(Vector3::zeros()))?;
            let local = Isometry3::from_parts(Translation3::from(t), from_xyz_body_fixed(&o));
            return Ok(FrameRef {
                body: base.body,
                in_base: base.in_base * local,
            });
        }
        // A bare name relative to the joint that does not resolve: also try
        // the common "name only" reference to a body.
        if !path.contains('/') {
            if let Some(&b) = self.body_index.get(path) {
                return Ok(FrameRef {
                    body: Some(b),
                    in_base: Isometry3::identity(),
                });
            }
        }
        Err(unknown())
    }
}

fn unit(v: Vector3<f64>, joint: &str) -> Result<UnitVector3<f64>, OsimError> {
    UnitVector3::try_new(v, 1e-12).ok_or(OsimError::Model(ModelError::ZeroAxis {
        joint: joint.into(),
    }))
}

/// (scale, offset) of a transform-axis function.
fn linear_function(f: Node, joint: &str, axis: &str) -> Result<(f64, f64), OsimError> {
    let ctx = format!("joint '{joint}', {axis}");
    match f.tag_name().name() {
        "LinearFunction" => {
            let c = numbers(f, "coefficients", &ctx)?.ok_or_else(|| OsimError::Missing {
                context: ctx.clone(),
                element: "coefficients".into(),
            })?;
            match c.as_slice() {
                [a, b] => Ok((*a, *b)),
                _ => Err(OsimError::BadNumber {
                    context: ctx,
                    element: "coefficients".into(),
                    text: format!("{} values", c.len()),
                }),
            }
        }
        "Constant" => Ok((0.0, number(f, "value", &ctx, Some(0.0))?)),
        "MultiplierFunction" => {
            let scale = number(f, "scale", &ctx, Some(1.0))?;
            let inner = child(f, "function")
                .and_then(|w| w.children().find(|c| c.is_element()))
                .or_else(|| {
                    f.children()
                        .find(|c| c.is_element() && c.tag_name().name() != "scale")
                })
                .ok_or_else(|| OsimError::Missing {
                    context: ctx.clone(),
                    element: "function".into(),
                })?;
            let (a, b) = linear_function(inner, joint, axis)?;
            Ok((scale * a, scale * b))
        }
        other => Err(OsimError::UnsupportedFunction {
            joint: joint.into(),
            axis: axis.into(),
            kind: other.into(),
        }),
    }
}

/// One transform axis as read: direction, coordinate name, scale, offset.
type RawAxis = (Vector3<f64>, Option<String>, f64, f64);
/// One coordinate as read: name, range, default, locked.
type RawCoordinate = (String, Option<[f64; 2]>, f64, bool);

struct RawJoint {
    name: String,
    parent: FrameRef,
    child: FrameRef,
    rotations: Vec<RawAxis>,
    translations: Vec<RawAxis>,
    coords: Vec<RawCoordinate>,
}

/// Reads an OpenSim 4 `.osim` document (see the module docs for what is supported).
pub fn import_osim(xml: &str) -> Result<(Model, Vec<Warning>), OsimError> {
    let doc = roxmltree::Document::parse(xml).map_err(|e| OsimError::Xml(e.to_string()))?;
    let root = doc.root_element();
    if root.tag_name().name() != "OpenSimDocument" {
        return Err(OsimError::NotOpenSim);
    }
    let version: u32 = root
        .attribute("Version")
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(0);
    if version < 40000 {
        return Err(OsimError::UnsupportedVersion(version));
    }
    let model = child(root, "Model").ok_or(OsimError::NotOpenSim)?;
    let name = model.attribute("name").unwrap_or("imported").to_string();
    let mut warnings = Vec::new();
    let (bodies, body_index) = read_bodies(model, &mut warnings)?;
    let frames = FrameTable { body_index, offsets: offset_frames(model) };
    let raw_joints = objects(model, "JointSet")
        .into_iter()
        .map(|j| read_joint(j, &frames))
        .collect::<Result<Vec<_>, _>>()?;
    let tree = tree_order(&raw_joints, &bodies)?;
    let (coordinates, joints) = assemble_joints(&raw_joints, &tree, &mut warnings)?;
    let new_bodies: Vec<Body> = tree.order.iter().map(|&o| bodies[o].clone()).collect();
    let markers = read_markers(model, &frames, &tree.new_index, &mut warnings)?;
    let ligaments = read_ligaments(model, &frames, &tree.new_index, &mut warnings)?;
    warn_ignored_sets(model, &mut warnings);
    // Side: OpenSim's naming (`calcn_l`) or a model name saying "left".
    let is_left = name.to_ascii_lowercase().contains("left")
        || new_bodies
            .iter()
            .any(|b| b.name.ends_with("_l") && b.name.starts_with("calcn"));
    let model = Model::new(ModelParts {
        name,
        side: Some(if is_left { Side::L } else { Side::R }),
        bodies: new_bodies,
        joints,
        coordinates,
        markers,
        ligaments,
        contact_slots: Vec::new(),
    })?;
    Ok((with_contact_slots(model)?, warnings))
}

/// The `Body` elements of the BodySet, and their indices by name; wrap
/// objects are warnings.
fn read_bodies(model: Node, warnings: &mut Vec<Warning>) -> Result<(Vec<Body>, HashMap<String, usize>), OsimError> {
    let mut bodies = Vec::new();
    let mut body_index = HashMap::new();
    for b in objects(model, "BodySet") {
        if b.tag_name().name() != "Body" {
            continue;
        }
        let bname = b.attribute("name").unwrap_or("").to_string();
        let ctx = format!("body '{bname}'");
        let mass = number(b, "mass", &ctx, Some(0.0))?;
        let com = vec3(b, "mass_center", &ctx, Some(Vector3::zeros()))?;
        let inertia = match numbers(b, "inertia", &ctx)? {
            Some(v) if v.len() == 6 => {
                Matrix3::new(v[0], v[3], v[4], v[3], v[1], v[5], v[4], v[5], v[2])
            }
            Some(v) if v.len() == 3 => Matrix3::from_diagonal(&Vector3::new(v[0], v[1], v[2])),
            None => Matrix3::zeros(),
            Some(v) => {
                return Err(OsimError::BadNumber {
                    context: ctx,
                    element: "inertia".into(),
                    text: format!("{} values", v.len()),
                })
            }
        };
        if child(b, "WrapObjectSet")
            .and_then(|w| child(w, "objects"))
            .is_some_and(|o| o.children().any(|c| c.is_element()))
        {
            warnings.push(Warning {
                element: format!("Body '{bname}'/WrapObjectSet"),
                message: "wrap objects ignored (ligament paths are straight lines)".into(),
            });
        }
        body_index.insert(bname.clone(), bodies.len());
        bodies.push(Body {
            name: bname,
            mass,
            com_in_body: com,
            inertia_about_com: inertia,
        });
    }
    Ok((bodies, body_index))
}

/// The `PhysicalOffsetFrame`s (and joints' frames) of `holder`'s child
/// element `list`, inserted by `prefix/name`.
fn insert_offsets<'a, 'i>(holder: Node<'a, 'i>, list: &str, prefix: &str, any_kind: bool, offsets: &mut HashMap<String, Node<'a, 'i>>) {
    let Some(c) = child(holder, list) else { return };
    for f in c
        .children()
        .filter(|c| c.is_element() && (any_kind || c.tag_name().name() == "PhysicalOffsetFrame"))
    {
        if let Some(fname) = f.attribute("name") {
            offsets.insert(format!("{prefix}/{fname}"), f);
        }
    }
}

/// Offset frames by absolute path: inside joints, bodies' components and
/// the model's and the ground's components.
fn offset_frames<'a, 'i>(model: Node<'a, 'i>) -> HashMap<String, Node<'a, 'i>> {
    let mut offsets = HashMap::new();
    for j in objects(model, "JointSet") {
        let jname = j.attribute("name").unwrap_or("");
        insert_offsets(j, "frames", &format!("/jointset/{jname}"), true, &mut offsets);
    }
    for b in objects(model, "BodySet") {
        let bname = b.attribute("name").unwrap_or("");
        for holder in ["components", "frames"] {
            insert_offsets(b, holder, &format!("/bodyset/{bname}"), false, &mut offsets);
        }
    }
    insert_offsets(model, "components", "", false, &mut offsets);
    if let Some(g) = child(model, "Ground") {
        let list = if child(g, "components").is_some() { "components" } else { "frames" };
        insert_offsets(g, list, "/ground", false, &mut offsets);
    }
    offsets
}

/// A joint's `Coordinate` elements.
fn joint_coordinates(j: Node) -> Result<Vec<RawCoordinate>, OsimError> {
    let mut coords = Vec::new();
    let Some(cs) = child(j, "coordinates") else { return Ok(coords) };
    for c in cs
        .children()
        .filter(|c| c.is_element() && c.tag_name().name() == "Coordinate")
    {
        let cname = c.attribute("name").unwrap_or("").to_string();
        let cctx = format!("coordinate '{cname}'");
        let range = match numbers(c, "range", &cctx)? {
            Some(v) if v.len() == 2 => Some([v[0].min(v[1]), v[0].max(v[1])]),
            None => None,
            Some(v) => {
                return Err(OsimError::BadNumber {
                    context: cctx,
                    element: "range".into(),
                    text: format!("{} values", v.len()),
                })
            }
        };
        let default = number(c, "default_value", &cctx, Some(0.0))?;
        let locked = text_of(c, "locked").is_some_and(|t| t == "true");
        coords.push((cname, range, default, locked));
    }
    Ok(coords)
}

/// One `TransformAxis` of a CustomJoint: its name and axis, or None for an
/// identity axis (no coordinate and no offset).
fn transform_axis(ta: Node, ctx: &str, jname: &str) -> Result<Option<(String, RawAxis)>, OsimError> {
    let aname = ta.attribute("name").unwrap_or("").to_string();
    let actx = format!("{ctx}, {aname}");
    let axis = vec3(ta, "axis", &actx, None)?;
    let names: Vec<String> = text_of(ta, "coordinates")
        .unwrap_or_default()
        .split_whitespace()
        .map(String::from)
        .collect();
    if names.len() > 1 {
        return Err(OsimError::MultiCoordinateAxis { joint: jname.into(), axis: aname, count: names.len() });
    }
    let func = ta
        .children()
        .find(|c| c.is_element() && !matches!(c.tag_name().name(), "coordinates" | "axis"));
    let func = match func {
        Some(f) if f.tag_name().name() == "function" => f.children().find(|c| c.is_element()),
        other => other,
    };
    let (scale, offset) = match func {
        Some(f) => linear_function(f, jname, &aname)?,
        // No function: OpenSim treats the axis as unused (value 0).
        None => (0.0, 0.0),
    };
    let coord = names.first().cloned();
    let (scale, coord) = if coord.is_some() && scale != 0.0 { (scale, coord) } else { (0.0, None) };
    if offset == 0.0 && coord.is_none() {
        return Ok(None);
    }
    if !(aname.starts_with("rotation") || aname.starts_with("translation")) {
        return Err(OsimError::Missing { context: actx, element: "TransformAxis name rotation1..3 / translation1..3".into() });
    }
    Ok(Some((aname, (axis, coord, scale, offset))))
}

/// A CustomJoint's rotation and translation axes, each in name order.
fn custom_joint_axes(j: Node, ctx: &str, jname: &str) -> Result<(Vec<RawAxis>, Vec<RawAxis>), OsimError> {
    let st = child(j, "SpatialTransform").ok_or_else(|| OsimError::Missing {
        context: ctx.into(),
        element: "SpatialTransform".into(),
    })?;
    let mut rot = Vec::new();
    let mut tra = Vec::new();
    for ta in st
        .children()
        .filter(|c| c.is_element() && c.tag_name().name() == "TransformAxis")
    {
        let Some((aname, axis)) = transform_axis(ta, ctx, jname)? else { continue };
        if aname.starts_with("rotation") {
            rot.push((aname, axis));
        } else {
            tra.push((aname, axis));
        }
    }
    rot.sort_by(|a, b| a.0.cmp(&b.0));
    tra.sort_by(|a, b| a.0.cmp(&b.0));
    Ok((rot.into_iter().map(|x| x.1).collect(), tra.into_iter().map(|x| x.1).collect()))
}

/// The axes of OpenSim's fixed-axis joints (Pin, Slider, Universal, Ball,
/// Free, Weld) and how many coordinates each needs; None for other kinds.
fn standard_joint_axes(kind: &str, coords: &[RawCoordinate]) -> Option<(Vec<RawAxis>, Vec<RawAxis>, usize)> {
    let axis = |v: [f64; 3], k: usize| (Vector3::from(v), coords.get(k).map(|c| c.0.clone()), 1.0, 0.0);
    let (x, y, z) = ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]);
    Some(match kind {
        "PinJoint" => (vec![axis(z, 0)], vec![], 1),
        "SliderJoint" => (vec![], vec![axis(x, 0)], 1),
        "UniversalJoint" => (vec![axis(x, 0), axis(y, 1)], vec![], 2),
        "BallJoint" => (vec![axis(x, 0), axis(y, 1), axis(z, 2)], vec![], 3),
        "FreeJoint" => (vec![axis(x, 0), axis(y, 1), axis(z, 2)], vec![axis(x, 3), axis(y, 4), axis(z, 5)], 6),
        "WeldJoint" => (vec![], vec![], 0),
        _ => return None,
    })
}

/// One joint of the JointSet: its frames, coordinates and axes.
fn read_joint(j: Node, frames: &FrameTable) -> Result<RawJoint, OsimError> {
    let kind = j.tag_name().name().to_string();
    let jname = j.attribute("name").unwrap_or("").to_string();
    let scope = format!("/jointset/{jname}");
    let ctx = format!("joint '{jname}'");
    let socket = |name: &str| text_of(j, name).ok_or_else(|| OsimError::Missing { context: ctx.clone(), element: name.into() });
    let parent = frames.resolve(&socket("socket_parent_frame")?, &scope, &ctx, 0)?;
    let child_frame = frames.resolve(&socket("socket_child_frame")?, &scope, &ctx, 0)?;
    let coords = joint_coordinates(j)?;
    let (rotations, translations, needed) = if kind == "CustomJoint" {
        let (r, t) = custom_joint_axes(j, &ctx, &jname)?;
        (r, t, 0)
    } else {
        standard_joint_axes(&kind, &coords).ok_or_else(|| OsimError::UnsupportedJoint { name: jname.clone(), kind: kind.clone() })?
    };
    if coords.len() < needed {
        return Err(OsimError::Missing { context: ctx, element: format!("{needed} coordinates") });
    }
    if rotations.len() > 3 || translations.len() > 3 {
        return Err(OsimError::Topology(format!("joint '{jname}': more than 3 rotation or translation axes")));
    }
    Ok(RawJoint { name: jname, parent, child: child_frame, rotations, translations, coords })
}

/// The body tree: each body's inboard joint, the bodies parents first
/// (old indices in new order) and each old index's new one.
struct Tree {
    inboard: Vec<Option<usize>>,
    order: Vec<usize>,
    new_index: Vec<usize>,
}

/// One inboard joint per body, parents before children; loops and bodies
/// without a joint are errors.
fn tree_order(raw_joints: &[RawJoint], bodies: &[Body]) -> Result<Tree, OsimError> {
    let nb = bodies.len();
    let mut inboard: Vec<Option<usize>> = vec![None; nb];
    for (k, j) in raw_joints.iter().enumerate() {
        let c = j
            .child
            .body
            .ok_or_else(|| OsimError::Topology(format!("joint '{}' has the ground as its child", j.name)))?;
        if inboard[c].replace(k).is_some() {
            return Err(OsimError::Topology(format!("body '{}' has more than one inboard joint (kinematic loop)", bodies[c].name)));
        }
    }
    let mut order: Vec<usize> = Vec::with_capacity(nb);
    let mut placed = vec![false; nb];
    while order.len() < nb {
        let before = order.len();
        for b in 0..nb {
            if placed[b] {
                continue;
            }
            let j = inboard[b].ok_or_else(|| OsimError::Topology(format!("body '{}' has no joint", bodies[b].name)))?;
            if raw_joints[j].parent.body.is_none_or(|p| placed[p]) {
                placed[b] = true;
                order.push(b);
            }
        }
        if order.len() == before {
            return Err(OsimError::Topology("bodies form a loop".into()));
        }
    }
    let mut new_index = vec![0usize; nb];
    for (n, &o) in order.iter().enumerate() {
        new_index[o] = n;
    }
    Ok(Tree { inboard, order, new_index })
}

/// A joint's coordinate as podokin's: None (with a warning) when it drives
/// no axis; locked coordinates get the range [default, default].
fn imported_coordinate(rj: &RawJoint, c: &RawCoordinate, warnings: &mut Vec<Warning>) -> Option<Coordinate> {
    let (cname, range, default, locked) = c;
    let drives = |axes: &[RawAxis]| axes.iter().any(|a| a.1.as_deref() == Some(cname.as_str()));
    let kind = if drives(&rj.rotations) {
        AxisKind::Rotation
    } else if drives(&rj.translations) {
        AxisKind::Translation
    } else {
        warnings.push(Warning {
            element: format!("joint '{}' coordinate '{cname}'", rj.name),
            message: "drives no transform axis; dropped".into(),
        });
        return None;
    };
    let default_range = match kind {
        AxisKind::Rotation => [-std::f64::consts::PI, std::f64::consts::PI],
        AxisKind::Translation => [-10.0, 10.0],
    };
    let mut range = range.unwrap_or(default_range);
    if *locked {
        warnings.push(Warning {
            element: format!("coordinate '{cname}'"),
            message: "locked in OpenSim: imported with range [default, default]".into(),
        });
        range = [*default, *default];
    }
    Some(Coordinate {
        name: cname.clone(),
        kind,
        range,
        default: *default,
        source: "imported from .osim".into(),
        // .osim has no walking range: the prior uses the bounds
        gait_range: None,
    })
}

/// Read axes with their coordinates resolved to ids.
fn joint_axes(rj: &RawJoint, list: &[RawAxis], kind: AxisKind, coord_index: &HashMap<String, usize>) -> Result<Vec<JointAxis>, OsimError> {
    list.iter()
        .map(|(a, c, s, off)| {
            let coord = match c {
                Some(n) => Some(CoordId(
                    *coord_index
                        .get(n)
                        .ok_or_else(|| OsimError::UnknownCoordinate { joint: rj.name.clone(), name: n.clone() })?,
                )),
                None => None,
            };
            Ok(JointAxis { kind, axis: unit(*a, &rj.name)?, coord, scale: *s, offset: *off })
        })
        .collect()
}

/// Coordinates in joint (tree) order with unique names, and the joints.
fn assemble_joints(raw_joints: &[RawJoint], tree: &Tree, warnings: &mut Vec<Warning>) -> Result<(Vec<Coordinate>, Vec<Joint>), OsimError> {
    let mut coordinates: Vec<Coordinate> = Vec::new();
    let mut coord_index: HashMap<String, usize> = HashMap::new();
    let mut joints = Vec::new();
    for &o in &tree.order {
        let Some(jk) = tree.inboard[o] else { continue };
        let rj = &raw_joints[jk];
        for c in &rj.coords {
            let Some(coordinate) = imported_coordinate(rj, c, warnings) else { continue };
            if coord_index.insert(coordinate.name.clone(), coordinates.len()).is_some() {
                return Err(OsimError::Model(ModelError::DuplicateName { kind: "coordinate", name: coordinate.name }));
            }
            coordinates.push(coordinate);
        }
        joints.push(Joint {
            name: rj.name.clone(),
            parent: rj.parent.body.map(|p| BodyId(tree.new_index[p])),
            child: BodyId(tree.new_index[o]),
            frame_in_parent: rj.parent.in_base,
            frame_in_child: rj.child.in_base,
            rotations: joint_axes(rj, &rj.rotations, AxisKind::Rotation, &coord_index)?,
            translations: joint_axes(rj, &rj.translations, AxisKind::Translation, &coord_index)?,
        });
    }
    Ok((coordinates, joints))
}

/// The MarkerSet; markers on the ground are warnings.
fn read_markers(model: Node, frames: &FrameTable, new_index: &[usize], warnings: &mut Vec<Warning>) -> Result<Vec<Marker>, OsimError> {
    let mut markers = Vec::new();
    for m in objects(model, "MarkerSet") {
        let mname = m.attribute("name").unwrap_or("").to_string();
        let ctx = format!("marker '{mname}'");
        let pf = text_of(m, "socket_parent_frame").ok_or_else(|| OsimError::Missing {
            context: ctx.clone(),
            element: "socket_parent_frame".into(),
        })?;
        let f = frames.resolve(&pf, "/markerset", &ctx, 0)?;
        let loc = vec3(m, "location", &ctx, Some(Vector3::zeros()))?;
        match f.body {
            Some(b) => markers.push(Marker {
                name: mname,
                body: BodyId(new_index[b]),
                position_in_body: f.in_base * Point3::from(loc),
            }),
            None => warnings.push(Warning { element: ctx, message: "fixed on the ground; dropped".into() }),
        }
    }
    Ok(markers)
}

/// A ligament's path points; None when a point is conditional, moving or
/// on the ground.
fn ligament_path(f: Node, fname: &str, ctx: &str, frames: &FrameTable, new_index: &[usize]) -> Result<Option<Vec<BodyPoint>>, OsimError> {
    let points = child(f, "GeometryPath")
        .and_then(|g| child(g, "PathPointSet"))
        .and_then(|p| child(p, "objects"));
    let mut path = Vec::new();
    let Some(points) = points else { return Ok(Some(path)) };
    for p in points.children().filter(|c| c.is_element()) {
        if p.tag_name().name() != "PathPoint" {
            return Ok(None);
        }
        let pf = text_of(p, "socket_parent_frame").ok_or_else(|| OsimError::Missing {
            context: ctx.into(),
            element: "socket_parent_frame".into(),
        })?;
        let fr = frames.resolve(&pf, &format!("/forceset/{fname}/geometrypath"), ctx, 0)?;
        let loc = vec3(p, "location", ctx, Some(Vector3::zeros()))?;
        let Some(b) = fr.body else { return Ok(None) };
        path.push(BodyPoint { body: BodyId(new_index[b]), position_in_body: fr.in_base * Point3::from(loc) });
    }
    Ok(Some(path))
}

/// The ForceSet's ligaments; other forces, and ligaments podokin cannot
/// represent, are warnings.
fn read_ligaments(model: Node, frames: &FrameTable, new_index: &[usize], warnings: &mut Vec<Warning>) -> Result<Vec<Ligament>, OsimError> {
    let mut ligaments = Vec::new();
    for f in objects(model, "ForceSet") {
        let fname = f.attribute("name").unwrap_or("").to_string();
        if f.tag_name().name() != "Ligament" {
            warnings.push(Warning {
                element: format!("ForceSet/{} '{fname}'", f.tag_name().name()),
                message: "ignored (podokin models ligaments, contact and the insole bushing itself)".into(),
            });
            continue;
        }
        let ctx = format!("ligament '{fname}'");
        let path = match ligament_path(f, &fname, &ctx, frames, new_index)? {
            Some(path) if path.len() >= 2 => path,
            _ => {
                warnings.push(Warning { element: ctx, message: "conditional/moving or ground path points, or fewer than 2 points: ligament dropped".into() });
                continue;
            }
        };
        let rest_length = number(f, "resting_length", &ctx, None)?;
        ligaments.push(Ligament { name: fname, path, rest_length });
    }
    Ok(ligaments)
}

/// Constraints, contact geometry, controllers and probes: listed as ignored.
fn warn_ignored_sets(model: Node, warnings: &mut Vec<Warning>) {
    for set in ["ConstraintSet", "ContactGeometrySet", "ControllerSet", "ProbeSet"] {
        for c in objects(model, set) {
            warnings.push(Warning {
                element: format!("{set}/{} '{}'", c.tag_name().name(), c.attribute("name").unwrap_or("")),
                message: "ignored".into(),
            });
        }
    }
}

/// Contact slots at the contact bodies' centres of mass when the model has the foot bodies.
fn with_contact_slots(model: Model) -> Result<Model, OsimError> {
    let Some(fb) = model.foot_bodies() else { return Ok(model) };
    let mut parts = model.to_parts();
    for (region, b) in [
        (ContactRegion::Calcaneus, fb.calcaneus),
        (ContactRegion::Midfoot, fb.midfoot),
        (ContactRegion::Forefoot, fb.forefoot),
        (ContactRegion::Toes, fb.toes),
    ] {
        let com = model.bodies().get(b.0).map(|x| x.com_in_body).unwrap_or_default();
        parts.contact_slots.push(ContactSlot {
            region,
            body: b,
            initial_centre_in_body: Point3::from(com),
            ellipsoid: None,
        });
    }
    Ok(Model::new(parts)?)
}
