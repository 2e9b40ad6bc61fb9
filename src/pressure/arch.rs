//! Arch index and foot type (docs/method.md 7).
//!
//! Arch index (Cavanagh & Rodgers 1987, J Biomech 20(5):547-551):
//! `AI = B / (A + B + C)`, the loaded area of the middle third (B) of the
//! footprint without toes over the loaded area of all three thirds
//! (A forefoot, B midfoot, C heel): the midfoot, forefoot and calcaneus
//! regions of [`super::masks`].
//! Foot type by their thresholds: high arch `AI <= 0.21`, normal
//! `0.21 < AI < 0.26`, flat `AI >= 0.26`.
//!
//! **Seven-step scale: ours.** footscan's seven categories are not
//! published, so this scale is podokin's own: it keeps Cavanagh & Rodgers'
//! two thresholds as the edges of the middle step and extends outwards in
//! steps of 0.05, the width of their normal band:
//!
//! | step | arch index |
//! |---|---|
//! | 1 very high arch | AI <= 0.11 |
//! | 2 high arch | 0.11 < AI <= 0.16 |
//! | 3 moderately high arch | 0.16 < AI <= 0.21 |
//! | 4 normal | 0.21 < AI < 0.26 |
//! | 5 moderately flat | 0.26 <= AI < 0.31 |
//! | 6 flat | 0.31 <= AI < 0.36 |
//! | 7 very flat | AI >= 0.36 |
//!
//! So steps 1-3 are C&R's "high", 4 their "normal", 5-7 their "flat".

use serde::{Deserialize, Serialize};

use super::masks::Region;

/// Upper bound of a high arch (Cavanagh & Rodgers 1987).
pub const HIGH_ARCH_MAX: f64 = 0.21;
/// Lower bound of a flat foot (Cavanagh & Rodgers 1987).
pub const FLAT_FOOT_MIN: f64 = 0.26;
/// Edges of our seven-step scale: C&R's two thresholds and steps of 0.05
/// (the width of their normal band) beyond them, written out so that no
/// rounding moves an edge. Steps 1-3 end at an edge (`<=`), 5-7 start at one.
pub const SEVEN_STEP_EDGES: [f64; 6] = [0.11, 0.16, HIGH_ARCH_MAX, FLAT_FOOT_MIN, 0.31, 0.36];

/// Foot type by Cavanagh & Rodgers' thresholds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FootType {
    /// `AI <= 0.21`.
    HighArch,
    /// `0.21 < AI < 0.26`.
    Normal,
    /// `AI >= 0.26`.
    Flat,
}

impl FootType {
    /// Classify an arch index.
    pub fn from_arch_index(ai: f64) -> FootType {
        if ai <= HIGH_ARCH_MAX {
            FootType::HighArch
        } else if ai < FLAT_FOOT_MIN {
            FootType::Normal
        } else {
            FootType::Flat
        }
    }
}

/// Step of podokin's own seven-step scale (module docs), 1 (very high arch)
/// to 7 (very flat).
pub fn seven_step(ai: f64) -> u8 {
    let [e1, e2, e3, e4, e5, e6] = SEVEN_STEP_EDGES;
    if ai <= e1 {
        1
    } else if ai <= e2 {
        2
    } else if ai <= e3 {
        3
    } else if ai < e4 {
        4
    } else if ai < e5 {
        5
    } else if ai < e6 {
        6
    } else {
        7
    }
}

/// Arch index and its inputs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ArchIndex {
    /// Loaded area of the heel third, m^2.
    pub calcaneus_area_m2: f64,
    /// Loaded area of the midfoot third, m^2.
    pub midfoot_area_m2: f64,
    /// Loaded area of the forefoot third, m^2.
    pub forefoot_area_m2: f64,
    /// Loaded area of the toes, m^2 (not in the index).
    pub toes_area_m2: f64,
    /// `midfoot / (calcaneus + midfoot + forefoot)`; None when that sum is 0.
    pub arch_index: Option<f64>,
    /// Cavanagh & Rodgers' class.
    pub foot_type: Option<FootType>,
    /// Our seven-step scale, 1..=7.
    pub seven_step: Option<u8>,
}

/// Arch index from per-cell regions and the loaded cells.
pub(crate) fn arch_index(
    regions: &[Option<Region>],
    loaded: &[bool],
    cell_area_m2: f64,
) -> ArchIndex {
    let mut count = [0usize; 4];
    for (region, &is_loaded) in regions.iter().zip(loaded) {
        if let (Some(r), true) = (region, is_loaded) {
            count[*r as usize] += 1;
        }
    }
    let toeless = count[0] + count[1] + count[2];
    let ai = (toeless > 0).then(|| count[1] as f64 / toeless as f64);
    ArchIndex {
        calcaneus_area_m2: count[0] as f64 * cell_area_m2,
        midfoot_area_m2: count[1] as f64 * cell_area_m2,
        forefoot_area_m2: count[2] as f64 * cell_area_m2,
        toes_area_m2: count[3] as f64 * cell_area_m2,
        arch_index: ai,
        foot_type: ai.map(FootType::from_arch_index),
        seven_step: ai.map(seven_step),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Cavanagh & Rodgers' boundaries belong where their paper puts them:
    /// 0.21 is high, 0.26 is flat; our scale's edges sit 0.05 apart.
    #[test]
    fn thresholds_and_seven_steps() {
        assert_eq!(FootType::from_arch_index(0.21), FootType::HighArch);
        assert_eq!(FootType::from_arch_index(0.2100001), FootType::Normal);
        assert_eq!(FootType::from_arch_index(0.26), FootType::Flat);
        let steps: Vec<u8> = [
            0.0, 0.11, 0.12, 0.16, 0.2, 0.21, 0.23, 0.26, 0.30, 0.31, 0.35, 0.36, 1.0,
        ]
        .iter()
        .map(|&ai| seven_step(ai))
        .collect();
        assert_eq!(steps, vec![1, 1, 2, 2, 3, 3, 4, 5, 5, 6, 6, 7, 7]);
        // Steps 1-3 are C&R's high, 4 normal, 5-7 flat, at every index.
        for i in 0..=1000 {
            let ai = i as f64 / 1000.0;
            let expected = match FootType::from_arch_index(ai) {
                FootType::HighArch => 1..=3,
                FootType::Normal => 4..=4,
                FootType::Flat => 5..=7,
            };
            assert!(expected.contains(&seven_step(ai)), "{ai}");
        }
    }
}
