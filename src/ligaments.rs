//! Ligament elongation over stance (docs/method.md 7, thesis chapter 3 and
//! its figure 3.3C): each of the model's ligaments' path length in every
//! estimated frame, as a percentage change from its length in the
//! anatomical (neutral) pose,
//!
//! `elongation_pct(t) = 100 (L(q(t)) - L(q_neutral)) / L(q_neutral)`,
//!
//! `L` the polyline length origin -> via points -> insertion
//! ([`KinematicsWorkspace::ligament_length`]) and `q_neutral` every
//! coordinate at 0 (the model's anatomical position: every joint frame
//! aligned with its parent's; the shank's pose does not change a length).
//!
//! The reference is the neutral path length, as the thesis' figure 3.3C
//! compares it, not the force model's rest length of table 3.2 (in the
//! built-in model those differ from the neutral path lengths by -27 % to
//! +48 %: the KUL bone geometry is not the thesis' CT foot, so a strain
//! against them would be mostly geometry).
//!
//! Known limits: straight segments between fixed points (no wrapping over
//! bone), attachments placed by hand to about 5 mm (model/builtin_foot.json),
//! so a short ligament's percentage carries that uncertainty; the kinematics
//! are the estimator's, with its accuracy (docs/accuracy.md).

use serde::{Deserialize, Serialize};

use crate::model::{KinematicsWorkspace, Model};
use crate::outcomes::normalise;

/// Elongation above which the thesis treats a ligament as in the rupture
/// range, % of its neutral length (thesis chapter 3 discussion, "ligament
/// rupture occurs above 8%", its reference [178]).
pub const RUPTURE_THRESHOLD_PCT: f64 = 8.0;

/// The reference pose, said in every result.
pub const REFERENCE_POSE: &str = "anatomical (neutral) pose: every coordinate 0";

/// One ligament over stance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LigamentElongation {
    /// The model's ligament name.
    pub name: String,
    /// Path length in the neutral pose, m.
    pub neutral_length_m: f64,
    /// The force model's rest length (thesis table 3.2, scaled with the
    /// model), m, for comparison only.
    pub rest_length_m: f64,
    /// Elongation over 0-100 % stance (101 points), % of
    /// `neutral_length_m` (per frame: [`elongation_per_frame`]).
    pub curve_pct: Vec<f64>,
    /// Largest elongation over stance, %.
    pub peak_pct: f64,
    /// Index into the trial's frames of the peak.
    pub peak_frame: usize,
    /// Smallest (most shortened) over stance, %.
    pub min_pct: f64,
    /// `peak_pct` above [`RUPTURE_THRESHOLD_PCT`].
    pub above_rupture_threshold: bool,
}

/// Every ligament of a trial.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LigamentElongations {
    /// [`REFERENCE_POSE`].
    pub reference: String,
    /// [`RUPTURE_THRESHOLD_PCT`], %.
    pub rupture_threshold_pct: f64,
    /// Frames the curves have.
    pub frames: usize,
    /// One per model ligament, model order.
    pub ligaments: Vec<LigamentElongation>,
    /// Names of the ligaments above the threshold.
    pub flagged: Vec<String>,
}

/// Why elongations could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LigamentError {
    /// A frame's coordinate vector does not fit the model.
    #[error("frame {frame}: {got} coordinates, the model has {expected}")]
    CoordinateCount { frame: usize, expected: usize, got: usize },
    /// A frame's coordinates are not finite.
    #[error("frame {frame}: coordinate {coordinate} is not finite")]
    NotFinite { frame: usize, coordinate: String },
    /// A ligament's neutral path has no length (its points coincide).
    #[error("ligament {name}: zero length in the neutral pose")]
    ZeroNeutralLength { name: String },
    /// No frames.
    #[error("no frames")]
    NoFrames,
}

/// Per frame elongations: each ligament's neutral length (m, model order)
/// and, per ligament, its elongation in every frame (% of that length), the
/// frames' coordinates in rad / m, model order, `kin` a workspace of `model`.
pub fn elongation_per_frame<'a>(
    model: &Model,
    frames: impl ExactSizeIterator<Item = &'a [f64]>,
    kin: &mut KinematicsWorkspace,
) -> Result<(Vec<f64>, Vec<Vec<f64>>), LigamentError> {
    let n = model.coordinate_count();
    let frame_count = frames.len();
    if frame_count == 0 {
        return Err(LigamentError::NoFrames);
    }
    let count_err = |frame, got| LigamentError::CoordinateCount { frame, expected: n, got };
    kin.update(model, &vec![0.0; n]).map_err(|_| count_err(0, n))?;
    let neutral = neutral_lengths(model, kin)?;
    let mut pct: Vec<Vec<f64>> = (0..neutral.len()).map(|_| Vec::with_capacity(frame_count)).collect();
    for (frame, q) in frames.enumerate() {
        if let Some(c) = q.iter().position(|v| !v.is_finite()) {
            let coordinate = model.coordinates().get(c).map_or_else(|| c.to_string(), |c| c.name.clone());
            return Err(LigamentError::NotFinite { frame, coordinate });
        }
        kin.update(model, q).map_err(|_| count_err(frame, q.len()))?;
        for (i, (out, l0)) in pct.iter_mut().zip(&neutral).enumerate() {
            let l = kin.ligament_length(model, i).unwrap_or(f64::NAN);
            out.push(100.0 * (l - l0) / l0);
        }
    }
    Ok((neutral, pct))
}

/// The elongation of every ligament of `model` over the frames' coordinates
/// (rad / m, model order), `kin` a workspace of `model`: the 101-point
/// curves, peaks and flags of [`LigamentElongations`].
pub fn elongation_over_stance<'a>(
    model: &Model,
    frames: impl ExactSizeIterator<Item = &'a [f64]>,
    kin: &mut KinematicsWorkspace,
) -> Result<LigamentElongations, LigamentError> {
    let frame_count = frames.len();
    let (neutral, pct) = elongation_per_frame(model, frames, kin)?;
    let ligaments: Vec<LigamentElongation> = model
        .ligaments()
        .iter()
        .zip(neutral)
        .zip(&pct)
        .map(|((lig, l0), e)| summarise(&lig.name, l0, lig.rest_length, e))
        .collect();
    let flagged = ligaments.iter().filter(|l| l.above_rupture_threshold).map(|l| l.name.clone()).collect();
    Ok(LigamentElongations {
        reference: REFERENCE_POSE.into(),
        rupture_threshold_pct: RUPTURE_THRESHOLD_PCT,
        frames: frame_count,
        ligaments,
        flagged,
    })
}

/// Each ligament's length at the pose `kin` was last updated to, m.
fn neutral_lengths(model: &Model, kin: &KinematicsWorkspace) -> Result<Vec<f64>, LigamentError> {
    model
        .ligaments()
        .iter()
        .enumerate()
        .map(|(i, lig)| match kin.ligament_length(model, i) {
            Some(l) if l > 0.0 && l.is_finite() => Ok(l),
            _ => Err(LigamentError::ZeroNeutralLength { name: lig.name.clone() }),
        })
        .collect()
}

fn summarise(name: &str, neutral_length_m: f64, rest_length_m: f64, elongation_pct: &[f64]) -> LigamentElongation {
    let (peak_frame, peak_pct) = elongation_pct
        .iter()
        .copied()
        .enumerate()
        .fold((0, f64::NEG_INFINITY), |best, (i, v)| if v > best.1 { (i, v) } else { best });
    let min_pct = elongation_pct.iter().copied().fold(f64::INFINITY, f64::min);
    LigamentElongation {
        name: name.to_string(),
        neutral_length_m,
        rest_length_m,
        curve_pct: normalise(elongation_pct),
        peak_pct,
        peak_frame,
        min_pct,
        above_rupture_threshold: peak_pct > RUPTURE_THRESHOLD_PCT,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{builtin_for_side, FootCoord};
    use crate::recording::Side;

    /// At the neutral pose every elongation is exactly 0; a rigid move of
    /// the whole foot (the shank's six coordinates) changes none.
    #[test]
    fn neutral_and_rigid_moves_give_zero() {
        let model = builtin_for_side(Side::R);
        let mut kin = KinematicsWorkspace::new(&model);
        let n = model.coordinate_count();
        let mut moved = vec![0.0; n];
        for (c, v) in [(FootCoord::ShankTilt, 0.3), (FootCoord::ShankList, -0.2), (FootCoord::ShankRotation, 1.1), (FootCoord::ShankTx, 0.4), (FootCoord::ShankTz, -0.1)] {
            moved[c.index()] = v;
        }
        let frames = [vec![0.0; n], moved];
        let e = elongation_over_stance(&model, frames.iter().map(|q| q.as_slice()), &mut kin).unwrap();
        assert_eq!(e.ligaments.len(), model.ligaments().len());
        let (_, per_frame) = elongation_per_frame(&model, frames.iter().map(|q| q.as_slice()), &mut kin).unwrap();
        for (l, pct) in e.ligaments.iter().zip(&per_frame) {
            for v in pct.iter().chain(&l.curve_pct) {
                assert!(v.abs() < 1e-9, "{}: {v}", l.name);
            }
        }
        assert!(e.flagged.is_empty());
    }

    /// The percentage is its definition: 100 (L - L0) / L0 with both
    /// lengths from the workspace at the two poses.
    #[test]
    fn percentage_is_the_length_change_over_the_neutral_length() {
        let model = builtin_for_side(Side::R);
        let mut kin = KinematicsWorkspace::new(&model);
        let n = model.coordinate_count();
        let mut q = vec![0.0; n];
        q[FootCoord::AnkleAngle.index()] = 20f64.to_radians();
        q[FootCoord::MidtarsalAp.index()] = -8f64.to_radians();
        let e = elongation_over_stance(&model, std::iter::once(q.as_slice()), &mut kin).unwrap();
        let (_, per_frame) = elongation_per_frame(&model, std::iter::once(q.as_slice()), &mut kin).unwrap();
        for (i, l) in e.ligaments.iter().enumerate() {
            kin.update(&model, &vec![0.0; n]).unwrap();
            let l0 = kin.ligament_length(&model, i).unwrap();
            kin.update(&model, &q).unwrap();
            let l1 = kin.ligament_length(&model, i).unwrap();
            assert!((l.neutral_length_m - l0).abs() < 1e-15);
            assert!((per_frame[i][0] - 100.0 * (l1 - l0) / l0).abs() < 1e-12);
            assert!((l.peak_pct - per_frame[i][0]).abs() < 1e-12);
            assert_eq!(l.peak_frame, 0);
            assert_eq!(l.curve_pct.len(), crate::outcomes::STANCE_POINTS);
        }
        // 20 deg of ankle dorsiflexion stretches some ankle ligament
        assert!(e.ligaments.iter().take(7).any(|l| l.peak_pct.abs() > 1.0));
    }

    #[test]
    fn peak_and_threshold() {
        let l = summarise("x", 0.01, 0.012, &[1.0, 9.5, 3.0]);
        assert_eq!((l.peak_frame, l.peak_pct, l.min_pct), (1, 9.5, 1.0));
        assert!(l.above_rupture_threshold);
        assert!(!summarise("y", 0.01, 0.01, &[8.0, -20.0]).above_rupture_threshold);
    }

    #[test]
    fn bad_frames_name_the_frame() {
        let model = builtin_for_side(Side::R);
        let mut kin = KinematicsWorkspace::new(&model);
        let n = model.coordinate_count();
        let mut bad = vec![0.0; n];
        bad[FootCoord::TmtRay1.index()] = f64::NAN;
        let frames = [vec![0.0; n], bad];
        let err = elongation_over_stance(&model, frames.iter().map(|q| q.as_slice()), &mut kin).unwrap_err();
        assert_eq!(err, LigamentError::NotFinite { frame: 1, coordinate: "tmt_ray1".into() });
        let short = [vec![0.0; n - 1]];
        assert!(matches!(
            elongation_over_stance(&model, short.iter().map(|q| q.as_slice()), &mut kin),
            Err(LigamentError::CoordinateCount { frame: 0, .. })
        ));
        let none: [Vec<f64>; 0] = [];
        assert_eq!(elongation_over_stance(&model, none.iter().map(|q| q.as_slice()), &mut kin), Err(LigamentError::NoFrames));
    }
}
