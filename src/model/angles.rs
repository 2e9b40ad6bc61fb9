//! Joint angles of docs/method.md section 7 (docs/conventions.md "Joint angles").
//!
//! For a proximal body P and a distal body D, each body's anatomical frame is
//! its body frame rotated back by its orientation at zero
//! coordinates: `A_b(q) = R_b(q) R_b(0)^T`, so both anatomical frames equal
//! the lab axes (x forward, y up, z right) in the neutral standing pose. The
//! relative rotation `R = A_P^T A_D` is decomposed as the Cardan sequence
//! sagittal -> coronal -> transverse, i.e. `R = Rz(a) Rx(b) Ry(c)` (body-fixed
//! z, then x, then y):
//! `b = asin(R21)`, `a = atan2(-R01, R11)`, `c = atan2(-R20, R22)`.
//! Gimbal lock at `|b| = 90 deg` (far outside foot motion).
//!
//! Signs are anatomical on both sides: for a right foot (z lateral)
//! plantarflexion + = `-a`, eversion + = `-b`, abduction + = `-c`; a left foot
//! is the mirror image (z medial), where conjugating by the mirror keeps `a`
//! and flips `b` and `c`, so eversion + = `+b`, abduction + = `+c`.

use super::{KinematicsWorkspace, Model, Side};
use nalgebra::{Matrix3, Rotation3};

/// The three joints of the outcome angles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FootJoint {
    /// Shank (tibia) to calcaneus.
    TibiaCalcaneus,
    /// Calcaneus to midfoot.
    CalcaneusMidfoot,
    /// Midfoot to forefoot.
    MidfootForefoot,
}

impl FootJoint {
    /// All three, proximal first.
    pub const ALL: [FootJoint; 3] = [
        FootJoint::TibiaCalcaneus,
        FootJoint::CalcaneusMidfoot,
        FootJoint::MidfootForefoot,
    ];
    /// Name used in outputs (`tibia_calcaneus`, ...).
    pub fn name(self) -> &'static str {
        match self {
            FootJoint::TibiaCalcaneus => "tibia_calcaneus",
            FootJoint::CalcaneusMidfoot => "calcaneus_midfoot",
            FootJoint::MidfootForefoot => "midfoot_forefoot",
        }
    }
}

/// The three anatomical planes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Plane {
    /// Plantarflexion + / dorsiflexion -.
    Sagittal,
    /// Eversion + / inversion -.
    Coronal,
    /// Abduction + / adduction -.
    Transverse,
}

/// Angles of one joint, rad, anatomical signs (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JointAngles {
    /// Plantarflexion +, rad.
    pub sagittal: f64,
    /// Eversion +, rad.
    pub coronal: f64,
    /// Abduction +, rad.
    pub transverse: f64,
}

impl JointAngles {
    /// The angle of one plane, rad.
    pub fn get(&self, plane: Plane) -> f64 {
        match plane {
            Plane::Sagittal => self.sagittal,
            Plane::Coronal => self.coronal,
            Plane::Transverse => self.transverse,
        }
    }
}

/// `(a, b, c)` with `R = Rz(a) Rx(b) Ry(c)`, rad; `b` in [-pi/2, pi/2].
pub fn cardan_zxy_from_rotation(r: &Matrix3<f64>) -> (f64, f64, f64) {
    let b = r[(2, 1)].clamp(-1.0, 1.0).asin();
    let a = (-r[(0, 1)]).atan2(r[(1, 1)]);
    let c = (-r[(2, 0)]).atan2(r[(2, 2)]);
    (a, b, c)
}

/// `Rz(a) Rx(b) Ry(c)`.
pub fn rotation_from_cardan_zxy(a: f64, b: f64, c: f64) -> Matrix3<f64> {
    let rz = Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), a);
    let rx = Rotation3::from_axis_angle(&nalgebra::Vector3::x_axis(), b);
    let ry = Rotation3::from_axis_angle(&nalgebra::Vector3::y_axis(), c);
    (rz * rx * ry).into_inner()
}

/// Joint angles after [`KinematicsWorkspace::update`]; None when the model
/// lacks the six foot bodies (an imported model without them).
pub fn joint_angles(
    model: &Model,
    ws: &KinematicsWorkspace,
    joint: FootJoint,
) -> Option<JointAngles> {
    let fb = model.foot_bodies()?;
    let (p, d) = match joint {
        FootJoint::TibiaCalcaneus => (fb.shank, fb.calcaneus),
        FootJoint::CalcaneusMidfoot => (fb.calcaneus, fb.midfoot),
        FootJoint::MidfootForefoot => (fb.midfoot, fb.forefoot),
    };
    let anat = |b| -> Option<nalgebra::UnitQuaternion<f64>> {
        Some(ws.body_to_world(b).ok()?.rotation * model.reference_rotation(b)?.inverse())
    };
    let rel = anat(p)?.inverse() * anat(d)?;
    let (a, b, c) = cardan_zxy_from_rotation(rel.to_rotation_matrix().matrix());
    Some(match model.side {
        Side::R => JointAngles {
            sagittal: -a,
            coronal: -b,
            transverse: -c,
        },
        Side::L => JointAngles {
            sagittal: -a,
            coronal: b,
            transverse: c,
        },
    })
}
