//! The 15-DOF variant of the built-in model (thesis chapter 3.3.4: "three
//! DOFs at each joint (Plantarflexion/Dorsiflexion, Abduction/Adduction,
//! and Eversion/Inversion)"; issue 20 item 3).
//!
//! The same bodies, joint centres, markers, ligaments and contact slots as
//! the 8-DOF model ([`super::builtin`]); each of the five foot joints
//! (ankle, subtalar, midtarsal, tarsometatarsal, MTP) turns about its
//! parent's anatomical axes in the Cardan order of the joint angles
//! (docs/method.md 7): body-fixed z, then x, then y, so each joint's three
//! coordinates are that joint's sagittal, coronal and transverse Cardan
//! angles. Signs, right foot (z lateral), mirrored on the left:
//! `<joint>_dorsiflexion` + about z (toes up), `<joint>_inversion` + about x
//! (sole turned medially), `<joint>_adduction` + about y (toes medial).
//! 21 coordinates: the 6 of the shank, then 3 per joint, proximal first.
//!
//! The talus carries no marker. Turning it about the line through the
//! ankle and subtalar centres while the subtalar joint turns back by the
//! same rotation moves no marker (the calcaneus keeps its pose, and the
//! subtalar centre lies on that line). Markers leave that one direction
//! unseen: the estimator's prior f_K = sum (q / ROM)^2 (thesis 6.8) picks
//! the split with the smallest weighted talocrural and subtalar angles. So
//! judge a 15-DOF estimate by the marked segments' poses and the joint
//! angles of docs/method.md 7 (tibia-calcaneus, calcaneus-midfoot,
//! midfoot-forefoot), not by the raw ankle and subtalar coordinates.
//!
//! Known limits: the bounds of the secondary rotations have no
//! measured source (see [`RANGES`]); the variant has no walking ranges of
//! its own, so the prior uses the 8-DOF model's where one joint motion
//! corresponds, and the bounds elsewhere.

use nalgebra::{UnitVector3, Vector3};

use super::{builtin, AxisKind, CoordId, Coordinate, JointAxis, Model, ModelError, Side};

/// Per foot joint, proximal first: (joint name, coordinate prefix,
/// [dorsiflexion, inversion, adduction] bounds in deg, walking range in deg
/// of each (None: the bounds' range), source).
pub const RANGES: [(&str, &str, [[f64; 2]; 3], [Option<f64>; 3], &str); 5] = [
    ("ankle", "ankle", [[-50.0, 20.0], [-20.0, 20.0], [-20.0, 20.0]], [None; 3],
        "dorsiflexion: Greene WB, Heckman JD (1994) The Clinical Measurement of Joint Motion, AAOS (plantarflexion 50, dorsiflexion 20 deg, as the 8-DOF ankle_angle); inversion and adduction of the talocrural joint: no measured bound in our sources, +-20 deg as the thesis' subtalar clamp (chapter 5)"),
    ("subtalar", "subtalar", [[-20.0, 20.0], [-20.0, 20.0], [-20.0, 20.0]], [None; 3],
        "thesis chapter 5: subtalar angle clamped to +-20 deg, applied to each of its three rotations"),
    ("midtarsal", "midtarsal", [[-20.0, 20.0], [-20.0, 20.0], [-20.0, 20.0]], [Some(12.0); 3],
        "as the 8-DOF midtarsal axes: bounds ~1.5x and walking range 12 deg from Lundgren P et al. (2008) Gait Posture 28:93-100 (talonavicular and calcaneocuboid ranges ~10-15 deg)"),
    ("tarsometatarsal", "tmt", [[-15.0, 15.0], [-15.0, 15.0], [-15.0, 15.0]], [Some(12.0); 3],
        "as the 8-DOF ray axes: thesis general discussion, tarsometatarsal range in walking ~[-6, 6] deg (12 deg the prior's ROM), bounds ~2.5x wider"),
    ("mtp", "mtp", [[-45.0, 70.0], [-20.0, 20.0], [-20.0, 20.0]], [None; 3],
        "dorsiflexion: Greene & Heckman (1994) AAOS, hallux MTP flexion 45, extension 70 deg (as mtp_flexion); adduction: as mtp_abduction (hallux valgus < 15 deg normal, Coughlin & Jones 2007, Foot Ankle Int 28:759-777, plus margin); inversion: no measured bound in our sources, the same +-20 deg"),
];

/// The three rotations of each joint: (suffix, axis in the parent's
/// anatomical frame), in Cardan order z, x, y.
const ROTATIONS: [(&str, [f64; 3]); 3] = [("dorsiflexion", [0.0, 0.0, 1.0]), ("inversion", [1.0, 0.0, 0.0]), ("adduction", [0.0, 1.0, 0.0])];

/// The built-in right foot with three rotations at each foot joint (module docs).
pub fn builtin_15dof() -> Model {
    match three_rotations_per_joint(&builtin()) {
        Ok(m) => m,
        // Built from the built-in model, which is covered by tests.
        Err(e) => unreachable!("the 15-DOF variant is invalid: {e}"),
    }
}

/// `model` (an 8-DOF foot model: [`super::landmarks`]' structure, the
/// built-in one or one built from landmarks) with each foot joint turned
/// into three rotations about its joint frame's axes z, x, y; the joint
/// frames must be the parent's anatomical axes at zero coordinates, as in
/// the built-in model and in models built from landmarks. Left feet are
/// converted as the mirror of their right foot, so the signs stay
/// anatomical.
pub fn three_rotations_per_joint(model: &Model) -> Result<Model, ModelError> {
    if model.side == Side::L {
        return Ok(three_rotations_per_joint(&model.mirrored())?.mirrored());
    }
    let fb = model.foot_bodies().ok_or_else(|| ModelError::Data("no shank, talus, calcaneus, midfoot, forefoot and toes bodies".into()))?;
    let mut parts = model.to_parts();
    parts.name = format!("{}_15dof", model.name);
    // The shank's coordinates (those of the ground joint) stay first; the foot's go.
    let shank = parts.joints[fb.shank.0].rotations.len() + parts.joints[fb.shank.0].translations.len();
    parts.coordinates.truncate(shank);
    let bodies = [fb.talus, fb.calcaneus, fb.midfoot, fb.forefoot, fb.toes];
    for (body, (_, prefix, bounds, walking, source)) in bodies.iter().zip(RANGES) {
        let joint = &mut parts.joints[body.0];
        joint.rotations.clear();
        for (k, (suffix, axis)) in ROTATIONS.iter().enumerate() {
            let coord = CoordId(parts.coordinates.len());
            parts.coordinates.push(Coordinate {
                name: format!("{prefix}_{suffix}"),
                kind: AxisKind::Rotation,
                range: bounds[k].map(f64::to_radians),
                default: 0.0,
                source: source.to_string(),
                gait_range: walking[k].map(f64::to_radians),
            });
            joint.rotations.push(JointAxis {
                kind: AxisKind::Rotation,
                axis: UnitVector3::new_normalize(Vector3::from(*axis)),
                coord: Some(coord),
                scale: 1.0,
                offset: 0.0,
            });
        }
    }
    Model::new(parts)
}

/// [`builtin_15dof`] for `side` (mirrored for the left foot).
pub fn builtin_15dof_for_side(side: Side) -> Model {
    match side {
        Side::R => builtin_15dof(),
        Side::L => builtin_15dof().mirrored(),
    }
}
