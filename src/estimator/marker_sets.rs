//! Marker sets and cost weights (docs/method.md 3 "Marker sets" table and 5;
//! thesis 5.3.5).

use serde::{Deserialize, Serialize};

/// The four tibia markers every set tracks (docs/method.md 3; thesis 5.3.5:
/// lateral knee epicondyle, upper posterior, lower anterior and lower
/// posterior tibia-cluster markers).
pub const TIBIA_MARKERS: [&str; 4] = ["EPILB", "CrDOB", "CaVOB", "CaDOB"];

/// The 12 foot markers of the full set (docs/method.md 3; LM sits on the shank).
pub const FULL_FOOT_MARKERS: [&str; 12] = [
    "LM", "CCrD", "CCaD", "Cu", "Na", "CM", "BMTII", "CMTII", "CMTI", "CMTV", "LDFI", "DFI",
];

/// Which markers are tracked, and the pressure / marker weight split.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MarkerSet {
    /// Markers only: all 12 foot markers, w_P / w_M = 0 / 100 %.
    Mo,
    /// All markers + pressure: all 12, 60 / 40 %.
    Amp,
    /// Plug-in Gait: LM, CCrD, CMTII, 80 / 20 %.
    Pig,
    /// PiG extended (the clinic default): PiG + DFI, 80 / 20 %.
    Pige,
    /// Two markers: CCrD, DFI, 70 / 30 %.
    #[serde(rename = "2m")]
    TwoM,
    /// One marker: CMTII, 80 / 20 %.
    #[serde(rename = "1m")]
    OneM,
}

impl MarkerSet {
    /// All sets, in the table's order.
    pub const ALL: [MarkerSet; 6] = [
        MarkerSet::Mo,
        MarkerSet::Amp,
        MarkerSet::Pig,
        MarkerSet::Pige,
        MarkerSet::TwoM,
        MarkerSet::OneM,
    ];

    /// From the CLI / metadata spelling: `mo|amp|pig|pige|2m|1m` (any case).
    pub fn parse(s: &str) -> Option<MarkerSet> {
        match s.to_ascii_lowercase().as_str() {
            "mo" => Some(MarkerSet::Mo),
            "amp" => Some(MarkerSet::Amp),
            "pig" => Some(MarkerSet::Pig),
            "pige" => Some(MarkerSet::Pige),
            "2m" => Some(MarkerSet::TwoM),
            "1m" => Some(MarkerSet::OneM),
            _ => None,
        }
    }

    /// The CLI spelling.
    pub fn name(self) -> &'static str {
        match self {
            MarkerSet::Mo => "mo",
            MarkerSet::Amp => "amp",
            MarkerSet::Pig => "pig",
            MarkerSet::Pige => "pige",
            MarkerSet::TwoM => "2m",
            MarkerSet::OneM => "1m",
        }
    }

    /// Foot markers tracked (the tibia markers come on top).
    pub fn foot_markers(self) -> &'static [&'static str] {
        match self {
            MarkerSet::Mo | MarkerSet::Amp => &FULL_FOOT_MARKERS,
            MarkerSet::Pig => &["LM", "CCrD", "CMTII"],
            MarkerSet::Pige => &["LM", "CCrD", "CMTII", "DFI"],
            MarkerSet::TwoM => &["CCrD", "DFI"],
            MarkerSet::OneM => &["CMTII"],
        }
    }

    /// All tracked markers: tibia markers then foot markers.
    pub fn tracked_markers(self) -> impl Iterator<Item = &'static str> {
        TIBIA_MARKERS
            .iter()
            .copied()
            .chain(self.foot_markers().iter().copied())
    }

    /// (w_P, w_M) of the table, fractions summing to 1.
    pub fn pressure_marker_split(self) -> (f64, f64) {
        match self {
            MarkerSet::Mo => (0.0, 1.0),
            MarkerSet::Amp => (0.6, 0.4),
            MarkerSet::Pig | MarkerSet::Pige | MarkerSet::OneM => (0.8, 0.2),
            MarkerSet::TwoM => (0.7, 0.3),
        }
    }
}

/// Weights of the four cost terms, fractions of 1 over the terms in use
/// (docs/method.md 5).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Weights {
    /// w_P: normalised pressure.
    pub pressure: f64,
    /// w_M: markers.
    pub markers: f64,
    /// w_F: vertical force.
    pub force: f64,
    /// w_K: range prior.
    pub prior: f64,
}

/// w_K of every frame but the first (docs/method.md 5: 1 %).
pub const DEFAULT_PRIOR_WEIGHT: f64 = 0.01;
/// w_K of the first frame: ten times the default. Our choice: docs/method.md
/// asks for a "stronger" prior at the first frame without a number; ten
/// times keeps it below the marker and pressure terms of every set.
pub const FIRST_FRAME_PRIOR_WEIGHT: f64 = 0.1;
/// w_F when a GRF is given (docs/method.md 5; chapter 6 used 5 %).
pub const FORCE_WEIGHT: f64 = 0.05;

impl Weights {
    /// The weights for `set`: w_K = `prior`, w_F = 5 % if a force is given,
    /// the rest split between pressure and markers in the table's ratio.
    pub fn for_set(set: MarkerSet, has_force: bool, prior: f64) -> Weights {
        let prior = prior.clamp(0.0, 1.0);
        let force = if has_force {
            FORCE_WEIGHT.min(1.0 - prior)
        } else {
            0.0
        };
        let rest = 1.0 - prior - force;
        let (p, m) = set.pressure_marker_split();
        Weights {
            pressure: rest * p,
            markers: rest * m,
            force,
            prior,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_sum_to_one_and_keep_the_table_ratio() {
        for set in MarkerSet::ALL {
            for has_force in [false, true] {
                let w = Weights::for_set(set, has_force, DEFAULT_PRIOR_WEIGHT);
                assert!((w.pressure + w.markers + w.force + w.prior - 1.0).abs() < 1e-15);
                let (p, m) = set.pressure_marker_split();
                assert!((w.pressure * m - w.markers * p).abs() < 1e-15);
                assert_eq!(w.force > 0.0, has_force);
            }
            assert_eq!(MarkerSet::parse(set.name()), Some(set));
        }
        let w = Weights::for_set(MarkerSet::Pige, false, 0.01);
        assert!((w.pressure - 0.792).abs() < 1e-15 && (w.markers - 0.198).abs() < 1e-15);
        assert_eq!(MarkerSet::Pige.tracked_markers().count(), 8);
        assert_eq!(MarkerSet::Mo.tracked_markers().count(), 16);
    }
}

/// A `marker_map` entry that names a marker the file does not have.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("marker_map names `{file_name}`, which is not in the marker file")]
pub struct UnknownMappedMarker {
    /// The file-side name.
    pub file_name: String,
}

/// The thesis' name of each of a marker file's markers (file order):
/// `marker_map` maps file names to thesis names, and a name it does not
/// map is the thesis' already. Every key of the map must be in the file.
pub fn thesis_names(
    file_names: &[String],
    marker_map: &std::collections::BTreeMap<String, String>,
) -> Result<Vec<String>, UnknownMappedMarker> {
    if let Some(unknown) = marker_map.keys().find(|k| !file_names.contains(k)) {
        return Err(UnknownMappedMarker { file_name: unknown.clone() });
    }
    Ok(file_names
        .iter()
        .map(|n| marker_map.get(n).cloned().unwrap_or_else(|| n.clone()))
        .collect())
}
