//! Automatic masks: the four regions of the contact model (docs/method.md 4
//! step 3: calcaneus, midfoot, forefoot, toes) and the clinical ten zones.
//!
//! Which cells are labelled: every loaded cell, and every cell whose centre
//! lies inside the convex hull of the loaded cells (so the unloaded arch of a
//! high-arched foot is midfoot, and the contact model's simulated pressure
//! there falls in a region). Cells outside are unlabelled (`None`).
//!
//! Regions, along the foot axis (`along` from the heel end, see
//! [`Footprint::foot_coords`]):
//! - **Toe line.** The toes print in front of the metatarsal heads, often
//!   separated by a gap or a narrowing. The loaded-cell count per slice
//!   (one cell pitch thick, across the axis) is searched between 60 % and
//!   92 % of the foot length for its smallest value that is at most half the
//!   largest count behind it (from 40 % on) and is followed further forward
//!   by at least two more cells (and a fifth of that largest count): the toe
//!   line is that slice's centre. Only slices in front of the metatarsal
//!   heads count: the widest slice from 40 % on (the heads are the widest
//!   part of the forefoot's imprint); without that, the arch's narrowing
//!   just behind the heads passed for the toe gap (4 of 6 synthetic trials
//!   put the heads in the toes region). When no such gap exists the toe line is at
//!   80 % of the foot length: our choice, from the metatarsophalangeal joints
//!   lying at about 70-75 % of foot length from the heel plus the metatarsal
//!   heads' imprint in front of them.
//! - **Heel, midfoot, forefoot** split the footprint without toes (heel end
//!   to the front of the loaded cells behind the toe line) into equal thirds
//!   along the axis, perpendicular to it: Cavanagh & Rodgers 1987 (J Biomech
//!   20(5):547-551), the split their arch index uses.
//!
//! Zones (within the regions, across the axis, `across` positive medially):
//! - medial / lateral heel: the heel region split along the axis line
//!   through its loaded cells' mean `across`;
//! - midfoot: the midfoot region;
//! - M1..M5: the forefoot region split across, medial to lateral, between
//!   its outermost loaded cells' centres in widths 2:1:1:1:1 (M1 counts
//!   double: the first metatarsal head with its sesamoids is about twice as
//!   wide as a lesser head). Our choice, not a published mask;
//! - hallux / toes 2-5: the toes region's medial 40 % / the rest (the
//!   hallux is about as wide as the two next toes together). Our choice.
//!
//! Medial and lateral follow the trial's side ([`super::footprint`] docs):
//! a left foot's medial side is the mirror image of a right foot's.

use serde::{Deserialize, Serialize};

use crate::recording::PressureRecording;

use super::footprint::{half_extent_m, Footprint};
use super::stance::{centre_m, is_active};

/// The four regions of the contact model (docs/method.md 4 step 3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Region {
    /// Under the calcaneus (heel).
    Calcaneus,
    /// Under the midfoot (navicular, cuboid, cuneiforms: the arch).
    Midfoot,
    /// Under the metatarsals (ball of the foot).
    Forefoot,
    /// Under the phalanges.
    Toes,
}

impl Region {
    /// All regions, heel to toes.
    pub const ALL: [Region; 4] = [
        Region::Calcaneus,
        Region::Midfoot,
        Region::Forefoot,
        Region::Toes,
    ];
}

/// The clinical ten zones.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Zone {
    /// Medial half of the heel.
    MedialHeel,
    /// Lateral half of the heel.
    LateralHeel,
    /// The midfoot.
    Midfoot,
    /// First metatarsal head.
    M1,
    /// Second metatarsal head.
    M2,
    /// Third metatarsal head.
    M3,
    /// Fourth metatarsal head.
    M4,
    /// Fifth metatarsal head.
    M5,
    /// The big toe.
    Hallux,
    /// The lesser toes.
    Toes2To5,
}

impl Zone {
    /// All zones, heel to toes, medial before lateral.
    pub const ALL: [Zone; 10] = [
        Zone::MedialHeel,
        Zone::LateralHeel,
        Zone::Midfoot,
        Zone::M1,
        Zone::M2,
        Zone::M3,
        Zone::M4,
        Zone::M5,
        Zone::Hallux,
        Zone::Toes2To5,
    ];

    /// Position in [`Zone::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// The region this zone lies in.
    pub fn region(self) -> Region {
        match self {
            Zone::MedialHeel | Zone::LateralHeel => Region::Calcaneus,
            Zone::Midfoot => Region::Midfoot,
            Zone::M1 | Zone::M2 | Zone::M3 | Zone::M4 | Zone::M5 => Region::Forefoot,
            Zone::Hallux | Zone::Toes2To5 => Region::Toes,
        }
    }
}

/// Where a mask came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MaskSource {
    /// Computed here from the footprint.
    Automatic,
    /// Uploaded with the trial.
    Uploaded,
    /// Zones derived here from uploaded regions.
    DerivedFromUploadedRegions,
}

/// How the toe line was placed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ToeLineSource {
    /// At a gap or narrowing of the footprint in front of the forefoot.
    Gap,
    /// At the fixed fraction (80 %) of foot length.
    FixedFraction,
}

/// The automatic masks' boundaries along the foot axis, m from the heel end.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MaskBoundaries {
    /// Cells whose centre is in front of this line are toes.
    pub toe_line_m: f64,
    /// How the toe line was found.
    pub toe_line_source: ToeLineSource,
    /// Length of the footprint without toes, m.
    pub toeless_length_m: f64,
    /// Heel / midfoot boundary (one third of `toeless_length_m`).
    pub calcaneus_midfoot_m: f64,
    /// Midfoot / forefoot boundary (two thirds of `toeless_length_m`).
    pub midfoot_forefoot_m: f64,
}

/// Per-cell labels over the whole grid (row-major, `rows * cols`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RegionMasks {
    /// Region of each cell, `None` outside the foot.
    pub regions: Vec<Option<Region>>,
    /// Zone of each cell, `None` outside the foot.
    pub zones: Vec<Option<Zone>>,
    /// Where `regions` came from.
    pub regions_source: MaskSource,
    /// Where `zones` came from.
    pub zones_source: MaskSource,
    /// The automatic split's boundaries; `None` when the regions were uploaded.
    pub boundaries: Option<MaskBoundaries>,
}

/// A mask uploaded with a trial: either part overrides the automatic one.
/// Uploaded regions without zones get their zones derived from them (the
/// across-axis splits above).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct UploadedMask {
    /// Region per grid cell, row-major, `rows * cols` entries.
    pub regions: Option<Vec<Option<Region>>>,
    /// Zone per grid cell, row-major, `rows * cols` entries.
    pub zones: Option<Vec<Option<Zone>>>,
}

/// Fraction of foot length searched for the toe gap, and the fallback.
const TOE_SEARCH_FROM: f64 = 0.60;
const TOE_SEARCH_TO: f64 = 0.92;
const TOE_SEARCH_REFERENCE_FROM: f64 = 0.40;
const TOE_LINE_FALLBACK: f64 = 0.80;
/// Forefoot width shares, medial to lateral (M1 double), cumulative.
const METATARSAL_CUMULATIVE: [f64; 4] = [2.0 / 6.0, 3.0 / 6.0, 4.0 / 6.0, 5.0 / 6.0];
/// Hallux share of the toes' width, from the medial border.
const HALLUX_SHARE: f64 = 0.40;

/// Automatic regions for every labelled cell (module docs), and their boundaries.
pub(crate) fn automatic_regions(
    rec: &PressureRecording,
    fp: &Footprint,
    loaded: &[bool],
) -> (Vec<Option<Region>>, MaskBoundaries) {
    let cols = rec.grid.cols.max(1);
    let n = loaded.len();
    let length = fp.length_m.max(0.0);
    let slice = (2.0 * half_extent_m(rec, fp.axis.heel_to_toe)).max(f64::MIN_POSITIVE);
    // Bounded: the footprint spans at most the grid's diagonal.
    let slices = ((length / slice).ceil() as usize).clamp(1, rec.grid.rows + rec.grid.cols + 2);
    let along = |i: usize| fp.foot_coords(centre_m(rec, i / cols, i % cols))[0];
    let slice_of = |u: f64| ((u / slice).floor().max(0.0) as usize).min(slices - 1);

    let mut counts = vec![0usize; slices];
    for i in (0..n).filter(|&i| loaded[i]) {
        counts[slice_of(along(i))] += 1;
    }
    let frac = |k: usize| (k as f64 + 0.5) * slice / length.max(f64::MIN_POSITIVE);
    // the metatarsal heads: the widest slice of the front part (from the
    // reference start on); the toe gap lies in front of them, not in the
    // arch's narrowing behind them
    let heads = (0..slices)
        .filter(|&k| (TOE_SEARCH_REFERENCE_FROM..=TOE_SEARCH_TO).contains(&frac(k)))
        .max_by_key(|&k| (counts[k], std::cmp::Reverse(k)))
        .unwrap_or(0);
    let mut gap: Option<usize> = None;
    for k in (0..slices)
        .filter(|&k| (TOE_SEARCH_FROM..=TOE_SEARCH_TO).contains(&frac(k)) && k > heads)
    {
        let behind = (0..k)
            .filter(|&j| frac(j) >= TOE_SEARCH_REFERENCE_FROM)
            .map(|j| counts[j])
            .max()
            .unwrap_or(0);
        let ahead = counts[k + 1..].iter().copied().max().unwrap_or(0);
        let c = counts[k];
        let deep = (c as f64) <= 0.5 * behind as f64;
        let toes_ahead = ahead >= c + 2 && ahead as f64 >= 0.2 * behind as f64;
        if deep && toes_ahead && gap.is_none_or(|g| c < counts[g]) {
            gap = Some(k);
        }
    }
    let (toe_line_m, toe_line_source) = match gap {
        Some(k) => ((k as f64 + 0.5) * slice, ToeLineSource::Gap),
        None => (TOE_LINE_FALLBACK * length, ToeLineSource::FixedFraction),
    };
    let h = half_extent_m(rec, fp.axis.heel_to_toe);
    let toeless_length_m = (0..n)
        .filter(|&i| loaded[i])
        .map(along)
        .filter(|&u| u <= toe_line_m)
        .map(|u| u + h)
        .fold(f64::NEG_INFINITY, f64::max);
    let toeless_length_m = if toeless_length_m.is_finite() {
        toeless_length_m
    } else {
        toe_line_m
    };
    let calcaneus_midfoot_m = toeless_length_m / 3.0;
    let midfoot_forefoot_m = 2.0 * toeless_length_m / 3.0;

    let regions = (0..n)
        .map(|i| {
            let (r, c) = (i / cols, i % cols);
            let inside = loaded[i] || (is_active(rec, i) && fp.hull_contains(centre_m(rec, r, c)));
            inside.then(|| {
                let u = along(i);
                if u > toe_line_m {
                    Region::Toes
                } else if u >= midfoot_forefoot_m {
                    Region::Forefoot
                } else if u >= calcaneus_midfoot_m {
                    Region::Midfoot
                } else {
                    Region::Calcaneus
                }
            })
        })
        .collect();
    let boundaries = MaskBoundaries {
        toe_line_m,
        toe_line_source,
        toeless_length_m,
        calcaneus_midfoot_m,
        midfoot_forefoot_m,
    };
    (regions, boundaries)
}

/// Zones from region labels by the across-axis splits of the module docs.
pub(crate) fn zones_from_regions(
    rec: &PressureRecording,
    fp: &Footprint,
    regions: &[Option<Region>],
    loaded: &[bool],
) -> Vec<Option<Zone>> {
    let cols = rec.grid.cols.max(1);
    let across = |i: usize| fp.foot_coords(centre_m(rec, i / cols, i % cols))[1];
    // Across-axis statistics of a region: its loaded cells, else all its cells.
    let cells_of = |region: Region, only_loaded: bool| {
        (0..regions.len()).filter(move |&i| {
            regions[i] == Some(region) && (!only_loaded || loaded.get(i).copied().unwrap_or(false))
        })
    };
    let extent = |region: Region| {
        let mut ext = (f64::INFINITY, f64::NEG_INFINITY, 0.0, 0usize);
        for only_loaded in [true, false] {
            ext = (f64::INFINITY, f64::NEG_INFINITY, 0.0, 0usize);
            for i in cells_of(region, only_loaded) {
                let v = across(i);
                ext = (ext.0.min(v), ext.1.max(v), ext.2 + v, ext.3 + 1);
            }
            if ext.3 > 0 {
                break;
            }
        }
        let mean = if ext.3 > 0 { ext.2 / ext.3 as f64 } else { 0.0 };
        (ext.0, ext.1, mean)
    };
    let (_, _, heel_split) = extent(Region::Calcaneus);
    let (fore_lateral, fore_medial, _) = extent(Region::Forefoot);
    let (toes_lateral, toes_medial, _) = extent(Region::Toes);
    // Share of the width from the medial border, 0..1.
    let share = |v: f64, lateral: f64, medial: f64| {
        let w = medial - lateral;
        if w > 0.0 && w.is_finite() {
            ((medial - v) / w).clamp(0.0, 1.0)
        } else {
            0.0
        }
    };
    (0..regions.len())
        .map(|i| {
            let region = regions[i]?;
            let v = across(i);
            Some(match region {
                Region::Calcaneus => {
                    if v > heel_split {
                        Zone::MedialHeel
                    } else {
                        Zone::LateralHeel
                    }
                }
                Region::Midfoot => Zone::Midfoot,
                Region::Forefoot => {
                    let s = share(v, fore_lateral, fore_medial);
                    match METATARSAL_CUMULATIVE.iter().position(|&b| s < b) {
                        Some(0) => Zone::M1,
                        Some(1) => Zone::M2,
                        Some(2) => Zone::M3,
                        Some(3) => Zone::M4,
                        _ => Zone::M5,
                    }
                }
                Region::Toes => {
                    if share(v, toes_lateral, toes_medial) < HALLUX_SHARE {
                        Zone::Hallux
                    } else {
                        Zone::Toes2To5
                    }
                }
            })
        })
        .collect()
}
