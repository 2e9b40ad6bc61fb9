//! Outcomes per stance (docs/method.md section 7): the stance phases, time
//! normalisation to 101 points, phase means, and insole - barefoot
//! differences. One home, used by the estimator's trial results, the insole
//! sweeps and the statistics.

use crate::model::{FootJoint, Plane};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Points of a time-normalised stance curve (0, 1, ..., 100 % stance).
pub const STANCE_POINTS: usize = 101;

/// The stance phases of docs/method.md section 7 (thesis chapter 4/6), as
/// inclusive ranges of % stance on the 101-point curve: P1 0-16 (initial
/// contact to foot flat), P2 17-42 (to midstance), P3 43-66 (to heel off),
/// P4 67-100 (to toe off).
pub const PHASES: [(&str, usize, usize); 4] = [("P1", 0, 16), ("P2", 17, 42), ("P3", 43, 66), ("P4", 67, 100)];

/// A curve over stance resampled to [`STANCE_POINTS`] by linear
/// interpolation (one home: [`crate::pressure::normalise_to_stance`]).
pub fn normalise(values: &[f64]) -> Vec<f64> {
    crate::pressure::normalise_to_stance(values, STANCE_POINTS)
}

/// Mean of a 101-point curve over each phase; None for a curve of another length.
pub fn phase_means(curve: &[f64]) -> Option<BTreeMap<String, f64>> {
    if curve.len() != STANCE_POINTS {
        return None;
    }
    Some(
        PHASES
            .iter()
            .map(|(name, a, b)| {
                let slice = &curve[*a..=*b];
                (name.to_string(), slice.iter().sum::<f64>() / slice.len() as f64)
            })
            .collect(),
    )
}

/// Stable names of the joints and planes in results (docs/conventions.md).
pub fn joint_name(j: FootJoint) -> &'static str {
    match j {
        FootJoint::TibiaCalcaneus => "tibia_calcaneus",
        FootJoint::CalcaneusMidfoot => "calcaneus_midfoot",
        FootJoint::MidfootForefoot => "midfoot_forefoot",
    }
}

/// Stable plane names.
pub fn plane_name(p: Plane) -> &'static str {
    match p {
        Plane::Sagittal => "sagittal",
        Plane::Coronal => "coronal",
        Plane::Transverse => "transverse",
    }
}

/// Curves or numbers per joint and plane: `JOINT -> PLANE -> T`.
pub type PerJointPlane<T> = BTreeMap<String, BTreeMap<String, T>>;

/// Joint-angle curves over stance (deg, 101 points) and their phase means.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StanceOutcomes {
    /// JOINT -> PLANE -> 101 values, degrees.
    pub joint_angles_deg: PerJointPlane<Vec<f64>>,
    /// JOINT -> PLANE -> {P1..P4: mean, degrees}.
    pub phase_means_deg: PerJointPlane<BTreeMap<String, f64>>,
    /// The phase boundaries, % stance.
    pub phases: BTreeMap<String, [usize; 2]>,
}

impl StanceOutcomes {
    /// From per-frame joint angles (deg) over one stance: normalise, then phase means.
    pub fn from_frames(per_frame_deg: &PerJointPlane<Vec<f64>>) -> StanceOutcomes {
        let mut joint_angles_deg = PerJointPlane::new();
        let mut phase_means_deg = PerJointPlane::new();
        for (joint, planes) in per_frame_deg {
            for (plane, values) in planes {
                let curve = normalise(values);
                if let Some(means) = phase_means(&curve) {
                    phase_means_deg.entry(joint.clone()).or_default().insert(plane.clone(), means);
                }
                joint_angles_deg.entry(joint.clone()).or_default().insert(plane.clone(), curve);
            }
        }
        StanceOutcomes { joint_angles_deg, phase_means_deg, phases: phases_map() }
    }

    /// `self - reference`, per joint, plane and phase (insole - barefoot).
    pub fn phase_differences(&self, reference: &StanceOutcomes) -> PerJointPlane<BTreeMap<String, f64>> {
        let mut out = PerJointPlane::new();
        for (joint, planes) in &self.phase_means_deg {
            for (plane, means) in planes {
                let Some(base) = reference.phase_means_deg.get(joint).and_then(|p| p.get(plane)) else { continue };
                let diff: BTreeMap<String, f64> =
                    means.iter().filter_map(|(ph, v)| base.get(ph).map(|b| (ph.clone(), v - b))).collect();
                out.entry(joint.clone()).or_default().insert(plane.clone(), diff);
            }
        }
        out
    }
}

/// The phases as a map name -> [first, last] % stance.
pub fn phases_map() -> BTreeMap<String, [usize; 2]> {
    PHASES.iter().map(|(n, a, b)| (n.to_string(), [*a, *b])).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phases_cover_stance_once() {
        let mut covered = [0u8; STANCE_POINTS];
        for (_, a, b) in PHASES {
            for c in covered.iter_mut().take(b + 1).skip(a) {
                *c += 1;
            }
        }
        assert!(covered.iter().all(|&c| c == 1));
    }

    #[test]
    fn phase_means_of_a_ramp_by_hand() {
        let ramp: Vec<f64> = (0..STANCE_POINTS).map(|i| i as f64).collect();
        let m = phase_means(&ramp).unwrap();
        assert_eq!(m["P1"], 8.0); // mean of 0..=16
        assert_eq!(m["P2"], 29.5); // mean of 17..=42
        assert_eq!(m["P3"], 54.5);
        assert_eq!(m["P4"], 83.5);
        assert!(phase_means(&ramp[..100]).is_none());
    }

    #[test]
    fn differences_subtract_phase_means() {
        let mut a = PerJointPlane::new();
        a.entry("midfoot_forefoot".to_string()).or_default().insert("sagittal".to_string(), vec![2.0; 50]);
        let mut b = PerJointPlane::new();
        b.entry("midfoot_forefoot".to_string()).or_default().insert("sagittal".to_string(), vec![0.5; 70]);
        let (oa, ob) = (StanceOutcomes::from_frames(&a), StanceOutcomes::from_frames(&b));
        let d = oa.phase_differences(&ob);
        for ph in ["P1", "P2", "P3", "P4"] {
            assert!((d["midfoot_forefoot"]["sagittal"][ph] - 1.5).abs() < 1e-12);
        }
    }
}
