//! The mechanism beside each insole effect (issue 17, item 2): per stance
//! phase, how far the barefoot forefoot rotates away from the calcaneus
//! (what the insole resists) and the moment the insole's bushing puts on
//! the forefoot in the insole's simulation.
//!
//! # Quantities (both from [`crate::dynamics::Bushing`], nothing recomputed)
//! - **Deflection** (`forefoot_to_calcaneus_deflection_deg`): the bushing's
//!   own deflection ([`Bushing::deflection_of`], OpenSim's
//!   `BushingForce::computeDeflection`): body-fixed X-Y-Z angles of frame 2
//!   (forefoot) relative to frame 1 (calcaneus), both frames aligned with
//!   the calcaneus' anatomical frame at heel strike (the first reference
//!   frame), evaluated on the **barefoot** simulation's frames. It does not
//!   depend on the insole's stiffness: it is what any insole would resist.
//! - **Moment** (`bushing_moment_nm`): the bushing's moment on the forefoot
//!   ([`Bushing::moment_on_forefoot_in_frame1`], OpenSim's `BushingForce`
//!   record `frame2.torque` expressed in frame 1), evaluated on **that
//!   insole's** simulation's frames (state q and qdot at the frame times;
//!   the sweep's bushings are undamped, so only q matters).
//!
//! # Components and signs ([`BendingTorsion::from_frame1`])
//! Components on frame 1's axes (the calcaneus-fixed bushing frame: X
//! antero-posterior, Y vertical, Z medio-lateral, the lab axes when the
//! calcaneus is in its neutral pose): **bending** about Z (the axis of k_B),
//! **torsion** about X (the axis of k_T); the vertical (Y) component is not
//! reported. Signs are anatomical and the same on both sides, as the joint
//! angles' (docs/conventions.md, `crate::model::joint_angles`): bending
//! **plantarflexion +** (forefoot tip down relative to the calcaneus;
//! `-Z` on both sides), torsion **eversion +** (`-X` on a right foot, whose
//! Z points laterally; `+X` on a left foot, the mirror image). A moment
//! component is positive when it plantarflexes (everts) the forefoot. In
//! these signs a pure bending deflection `theta` (rad) gives the moment
//! `-k_B theta`, a pure torsion `-k_T theta`.
//!
//! # Per phase
//! Each quantity per frame, resampled to 101 points over stance
//! ([`crate::outcomes::normalise`]) and averaged over the phases P1-P4 of
//! [`crate::outcomes::PHASES`] (the joint differences' phases).
//!
//! Known limit: the bushing is an Euler-angle bushing (as OpenSim's), so
//! for deflections in more than one axis its moment is not exactly
//! `-K theta` per component: a pure-bending insole (k_T = 0) gives a zero
//! torsion moment but a bending moment of `-k_B theta_Z cos(theta_X) /
//! cos(theta_Y)`, and a small vertical one.

use super::{Insole, PredictError, Prediction, StanceResult};
use crate::dynamics::{Bushing, DynamicsWorkspace};
use crate::model::{Model, Side};
use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Bending and torsion components on the bushing's axes, anatomical signs
/// (module docs): bending about the medio-lateral axis, plantarflexion +;
/// torsion about the antero-posterior axis, eversion +.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct BendingTorsion {
    /// About the medio-lateral axis (frame 1's Z), plantarflexion of the forefoot +.
    pub bending: f64,
    /// About the antero-posterior axis (frame 1's X), eversion of the forefoot +.
    pub torsion: f64,
}

impl BendingTorsion {
    /// The anatomical components of `v`, given on frame 1's axes, for a
    /// `side` foot: bending `-v_Z`; torsion `-v_X` (right) or `+v_X` (left).
    pub fn from_frame1(side: Side, v: &Vector3<f64>) -> BendingTorsion {
        BendingTorsion {
            bending: -v.z,
            torsion: match side {
                Side::R => -v.x,
                Side::L => v.x,
            },
        }
    }
}

/// What the bushing sees at one state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BushingReadout {
    /// Deflection of the forefoot relative to the calcaneus since heel strike, degrees.
    pub deflection_deg: BendingTorsion,
    /// Moment of the bushing on the forefoot, N m.
    pub moment_nm: BendingTorsion,
}

impl BushingReadout {
    /// The readout for a relative orientation `rel` of frame 2 in frame 1
    /// and relative angular velocity `w_rel_2` (frame-2 axes, rad/s) of
    /// `bushing` on a `side` foot; None at the Euler singularity.
    pub fn of_relative(
        side: Side,
        bushing: &Bushing,
        rel: &UnitQuaternion<f64>,
        w_rel_2: &Vector3<f64>,
    ) -> Option<BushingReadout> {
        let theta = Bushing::deflection_of(rel);
        let m1 = rel * bushing.moment_in_frame2(rel, w_rel_2)?;
        Some(BushingReadout {
            deflection_deg: BendingTorsion::from_frame1(side, &theta.map(f64::to_degrees)),
            moment_nm: BendingTorsion::from_frame1(side, &m1),
        })
    }

    /// The readout at `ws`'s state (after [`DynamicsWorkspace::update`]).
    pub fn at(model: &Model, bushing: &Bushing, ws: &DynamicsWorkspace) -> Option<BushingReadout> {
        let theta = bushing.deflection(ws)?;
        let m1 = bushing.moment_on_forefoot_in_frame1(ws)?;
        Some(BushingReadout {
            deflection_deg: BendingTorsion::from_frame1(model.side, &theta.map(f64::to_degrees)),
            moment_nm: BendingTorsion::from_frame1(model.side, &m1),
        })
    }
}

/// Means over the stance phases (`P1`..`P4`, [`crate::outcomes::PHASES`]).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PhaseMeans {
    /// 0-16 % stance.
    #[serde(rename = "P1")]
    pub p1: f64,
    /// 17-42 % stance.
    #[serde(rename = "P2")]
    pub p2: f64,
    /// 43-66 % stance.
    #[serde(rename = "P3")]
    pub p3: f64,
    /// 67-100 % stance.
    #[serde(rename = "P4")]
    pub p4: f64,
}

impl PhaseMeans {
    /// Phase means of a per-frame curve (>= 2 frames), resampled to 101
    /// points over stance as the joint angles are.
    pub fn of_frames(values: &[f64]) -> Result<PhaseMeans, PredictError> {
        if values.len() < 2 {
            return Err(PredictError::Trial("need >= 2 frames".into()));
        }
        let curve = crate::outcomes::normalise(values);
        let m = crate::outcomes::phase_means(&curve)
            .ok_or_else(|| PredictError::Trial("stance curve of the wrong length".into()))?;
        let get = |k: &str| m.get(k).copied().unwrap_or(f64::NAN);
        Ok(PhaseMeans {
            p1: get("P1"),
            p2: get("P2"),
            p3: get("P3"),
            p4: get("P4"),
        })
    }

    /// The four means in phase order.
    pub fn as_array(&self) -> [f64; 4] {
        [self.p1, self.p2, self.p3, self.p4]
    }
}

/// Bending and torsion, each per phase: `{bending: {P1..P4}, torsion: {P1..P4}}`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct BendingTorsionPhases {
    /// Bending component per phase (plantarflexion +).
    pub bending: PhaseMeans,
    /// Torsion component per phase (eversion +).
    pub torsion: PhaseMeans,
}

impl BendingTorsionPhases {
    /// Phase means of per-frame components.
    pub fn of_frames(values: &[BendingTorsion]) -> Result<BendingTorsionPhases, PredictError> {
        let b: Vec<f64> = values.iter().map(|v| v.bending).collect();
        let t: Vec<f64> = values.iter().map(|v| v.torsion).collect();
        Ok(BendingTorsionPhases {
            bending: PhaseMeans::of_frames(&b)?,
            torsion: PhaseMeans::of_frames(&t)?,
        })
    }
}

/// The bushing of `insole` (undamped) on `model`, its frames aligned at
/// the heel-strike coordinates `q_heel_strike`: the one alignment of the
/// stance simulations.
pub fn heel_strike_bushing(
    model: &Model,
    q_heel_strike: &[f64],
    insole: Insole,
) -> Result<Bushing, PredictError> {
    let mut ws = DynamicsWorkspace::new(model);
    ws.update(model, q_heel_strike, &vec![0.0; model.coordinate_count()])?;
    Ok(Bushing::aligned_at(model, &ws, &insole.bushing_parameters())?)
}

impl Prediction<'_> {
    /// The bushing of `insole` as the stance simulations use it (aligned
    /// at the reference's first frame, heel strike).
    pub fn bushing(&self, insole: Insole) -> Result<Bushing, PredictError> {
        heel_strike_bushing(&self.trial.model, &self.reference.reference.q[0], insole)
    }

    /// The bushing readout of `insole` at every frame of a simulation
    /// `result` (its q and qdot): the deflection of whatever ran, and the
    /// moment `insole`'s bushing has there.
    pub fn mechanism_frames(
        &self,
        insole: Insole,
        result: &StanceResult,
    ) -> Result<Vec<BushingReadout>, PredictError> {
        let model = &self.trial.model;
        let bushing = self.bushing(insole)?;
        let mut ws = DynamicsWorkspace::new(model);
        let mut out = Vec::with_capacity(result.q.len());
        for (q, qd) in result.q.iter().zip(&result.qdot) {
            ws.update(model, q, qd)?;
            out.push(BushingReadout::at(model, &bushing, &ws).ok_or_else(|| {
                PredictError::Model("the bushing's Euler angles are singular".into())
            })?);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{builtin_for_side, joint_angles, FootJoint, KinematicsWorkspace};

    fn bushing(side: Side, bending: f64, torsion: f64) -> (Model, Bushing) {
        let model = builtin_for_side(side);
        let q = model.default_coordinates();
        let b = heel_strike_bushing(&model, &q, Insole { bending, torsion }).unwrap();
        (model, b)
    }

    /// Closed form: a pure bending rotation `a` about frame 1's Z gives the
    /// bending moment `-k_B x` for the reported bending angle `x`, and no
    /// torsion; likewise pure torsion. Both sides.
    #[test]
    fn pure_rotations_give_minus_stiffness_times_angle() {
        let (kb, kt) = (60.0, 4.0);
        for side in [Side::R, Side::L] {
            let (_, b) = bushing(side, kb, kt);
            for a in [-0.2, -0.03, 0.05, 0.3] {
                let zero = Vector3::zeros();
                let bend = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), a);
                let r = BushingReadout::of_relative(side, &b, &bend, &zero).unwrap();
                let x = r.deflection_deg.bending.to_radians();
                assert!((x.abs() - a.abs()).abs() < 1e-14, "{side:?} {a}: {x}");
                assert_eq!(x.signum(), -a.signum(), "+Z is dorsiflexion on both sides");
                assert!(r.deflection_deg.torsion.abs() < 1e-12);
                assert!((r.moment_nm.bending - (-kb * x)).abs() < 1e-12, "{r:?}");
                assert!(r.moment_nm.torsion.abs() < 1e-12, "{r:?}");

                let twist = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), a);
                let r = BushingReadout::of_relative(side, &b, &twist, &zero).unwrap();
                let x = r.deflection_deg.torsion.to_radians();
                assert!((x.abs() - a.abs()).abs() < 1e-14);
                let want_sign = if side == Side::R {
                    -a.signum()
                } else {
                    a.signum()
                };
                assert_eq!(
                    x.signum(),
                    want_sign,
                    "{side:?}: +X everts a left foot only"
                );
                assert!(r.deflection_deg.bending.abs() < 1e-12);
                assert!((r.moment_nm.torsion - (-kt * x)).abs() < 1e-12, "{r:?}");
                assert!(r.moment_nm.bending.abs() < 1e-12, "{r:?}");
            }
        }
    }

    /// A pure-bending insole under a combined rotation: zero torsion moment,
    /// bending `-k_B theta_Z cos(theta_X) / cos(theta_Y)` (module docs).
    #[test]
    fn pure_bending_insole_under_a_combined_rotation() {
        let kb = 90.0;
        let (_, b) = bushing(Side::R, kb, 0.0);
        let (tx, ty, tz) = (0.12, -0.07, 0.2);
        let rel = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), tx)
            * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), ty)
            * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), tz);
        let r = BushingReadout::of_relative(Side::R, &b, &rel, &Vector3::zeros()).unwrap();
        assert!((r.deflection_deg.bending + tz.to_degrees()).abs() < 1e-12);
        assert!((r.deflection_deg.torsion + tx.to_degrees()).abs() < 1e-12);
        assert!(r.moment_nm.torsion.abs() < 1e-12, "{r:?}");
        let want = kb * tz * tx.cos() / ty.cos();
        assert!(
            (r.moment_nm.bending - want).abs() < 1e-12,
            "{} vs {want}",
            r.moment_nm.bending
        );
    }

    /// The anatomical signs agree with the joint angles: for small foot
    /// motions the forefoot's rotation relative to the calcaneus is, to
    /// first order, the sum of the calcaneus-midfoot and midfoot-forefoot
    /// angles (sagittal = bending, coronal = torsion), on both sides.
    #[test]
    fn signs_agree_with_the_joint_angles_on_both_sides() {
        for side in [Side::R, Side::L] {
            let model = builtin_for_side(side);
            let n = model.coordinate_count();
            let q0 = model.default_coordinates();
            let b = heel_strike_bushing(
                &model,
                &q0,
                Insole {
                    bending: 50.0,
                    torsion: 3.0,
                },
            )
            .unwrap();
            let mut ws = DynamicsWorkspace::new(&model);
            let mut kin = KinematicsWorkspace::new(&model);
            for s in 0..6 {
                let mut q = q0.clone();
                for (i, v) in q.iter_mut().enumerate().skip(6) {
                    *v += 0.01 * (1.7 * s as f64 + 0.9 * i as f64).sin();
                }
                ws.update(&model, &q, &vec![0.0; n]).unwrap();
                kin.update(&model, &q).unwrap();
                let r = BushingReadout::at(&model, &b, &ws).unwrap();
                let cm = joint_angles(&model, &kin, FootJoint::CalcaneusMidfoot).unwrap();
                let mf = joint_angles(&model, &kin, FootJoint::MidfootForefoot).unwrap();
                let sag = (cm.sagittal + mf.sagittal).to_degrees();
                let cor = (cm.coronal + mf.coronal).to_degrees();
                // Second-order terms of ~0.02 rad rotations: ~0.01 deg.
                assert!(
                    (r.deflection_deg.bending - sag).abs() < 0.05,
                    "{side:?} {s}: {r:?} vs {sag}"
                );
                assert!(
                    (r.deflection_deg.torsion - cor).abs() < 0.05,
                    "{side:?} {s}: {r:?} vs {cor}"
                );
                assert!(
                    sag.abs() > 0.2 || cor.abs() > 0.2,
                    "the motion is not negligible"
                );
            }
        }
    }
}
