//! The pressure-plate analysis a clinician expects before any modelling
//! (issue 3, docs/method.md 2, 4 step 3 and 7): stance detection, total force,
//! centre of pressure, contact area, time normalisation, footprint and foot
//! axis, foot length and width, the four contact-model regions and the
//! clinical ten zones with their measures, arch index and foot type.
//!
//! Pure functions on a [`PressureRecording`]; [`analyse`] runs them all.
//!
//! - [`stance`]: total force, stance windows, time normalisation.
//! - [`cop`]: centre of pressure and contact area of a frame.
//! - [`footprint`]: footprint, axis, length and width (and how the heel-to-toe
//!   sense and the medial side are decided).
//! - [`masks`]: regions and zones (split fractions and their sources).
//! - [`zones`]: per-zone measures.
//! - [`arch`]: arch index, foot type, our seven-step scale.
//!
//! All positions are in the plate's 2-D frame (m): first axis along rows
//! (`row_pitch_m`), second along columns, origin at the outer corner of plate
//! cell (0, 0) (`PressureGrid::cell_centre_m`).
//!
//! Which foot: the medial side comes from the data where the midfoot
//! contact shows it, else from [`AnalysisOptions::side`] (the trial's
//! metadata, required) and the grid's orientation convention
//! ([`footprint`] docs); a disagreement between the two, and a recording
//! whose own `side` differs from the trial's, add warnings. Medial and
//! lateral zones therefore swap between a left and a right foot.
//!
//! No output is NaN and no input panics: malformed recordings are errors.

pub mod arch;
pub mod cop;
pub mod footprint;
pub mod masks;
pub mod stance;
pub mod zones;

use serde::{Deserialize, Serialize};

use crate::recording::{PressureRecording, SensorPlacement, Side};

pub use arch::{ArchIndex, FootType};
pub use cop::{contact_area_m2, cop_m};
pub use footprint::{AxisDirectionSource, FootAxis, Footprint, MedialSource};
pub use masks::{
    MaskBoundaries, MaskSource, Region, RegionMasks, ToeLineSource, UploadedMask, Zone,
};
pub use stance::{
    normalise_to_stance, stance_frames, total_force_n, StanceWindow, DEFAULT_FORCE_THRESHOLD_N,
    MAX_PRESSURE_PA,
};
pub use zones::ZoneMetrics;

use stance::{cell_area_m2, cell_count, clean_pa, frame_slice, is_active};

/// Number of points of the time-normalised curves: every whole percent of
/// stance, 0..=100 (the thesis' 101-point curves, docs/method.md 5).
pub const NORMALISED_POINTS: usize = 101;

/// Largest plate extent accepted, m (see [`AnalysisError::InvalidGrid`]).
const MAX_PLATE_EXTENT_M: f64 = 1e3;

/// Share of stance whose centre of pressure decides the heel side
/// ([`footprint`] docs): the first 20 %.
const EARLY_STANCE_SHARE: f64 = 0.20;

/// Which stance of a multi-step recording to analyse (metadata `stance`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StanceChoice {
    /// The first complete stance (neither cut by the recording's start nor
    /// end); when every stance is cut, the first one, with a warning.
    #[default]
    First,
    /// The stance with this index (0-based) among all stances found.
    Index(usize),
    /// The frames with time stamps in `[t0_s, t1_s]`, s, pressure clock,
    /// whatever their force.
    Window {
        /// Start, s.
        t0_s: f64,
        /// End, s.
        t1_s: f64,
    },
}

/// Options of [`analyse`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AnalysisOptions {
    /// Stance threshold on total force, N; default 20 N (docs/method.md 2).
    pub force_threshold_n: f64,
    /// Which stance; default the first complete one.
    pub stance: StanceChoice,
    /// The trial's foot: decides the medial side.
    pub side: Side,
    /// A mask uploaded with the trial, overriding the automatic ones.
    pub uploaded_mask: Option<UploadedMask>,
}

impl AnalysisOptions {
    /// Defaults (20 N, first complete stance, automatic masks) for a foot.
    pub fn for_side(side: Side) -> Self {
        AnalysisOptions {
            force_threshold_n: DEFAULT_FORCE_THRESHOLD_N,
            stance: StanceChoice::First,
            side,
            uploaded_mask: None,
        }
    }
}

/// Why a recording could not be analysed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AnalysisError {
    /// Empty grid, a pitch that is not in (0, 1] m, or a plate reaching
    /// further than 1 km from its origin (window offset included): no
    /// pressure plate is that large, and the bound keeps every coordinate
    /// and second moment finite.
    #[error("invalid grid: {rows} x {cols} cells, pitch {row_pitch_m} m x {col_pitch_m} m")]
    InvalidGrid {
        rows: usize,
        cols: usize,
        row_pitch_m: f64,
        col_pitch_m: f64,
    },
    /// A data array whose length disagrees with the grid.
    #[error("{what}: {found} values where the grid needs {expected}")]
    InconsistentRecording {
        what: String,
        expected: usize,
        found: usize,
    },
    /// A pressure that is not finite or above [`MAX_PRESSURE_PA`]
    /// (`frame` None: the peak image). Negative values are read as 0.
    #[error("pressure {value} Pa at cell {cell} of {} is not a finite value <= 1 GPa", frame.map_or("the peak image".to_string(), |k| format!("frame {k}")))]
    InvalidPressure {
        frame: Option<usize>,
        cell: usize,
        value: f64,
    },
    /// A time stamp that is not finite or goes backwards.
    #[error("time stamp of frame {frame} is not finite or goes backwards")]
    InvalidTime { frame: usize },
    /// The force threshold is not a finite number >= 0.
    #[error("force threshold {threshold_n} N is not a finite number >= 0")]
    InvalidThreshold { threshold_n: f64 },
    /// The total force never exceeds the threshold.
    #[error(
        "no stance: the total force never exceeds {threshold_n} N (its peak is {peak_force_n} N)"
    )]
    NoStance { peak_force_n: f64, threshold_n: f64 },
    /// The metadata asks for a stance that does not exist.
    #[error("stance {index} requested but {found} stance(s) found")]
    StanceIndexOutOfRange { index: usize, found: usize },
    /// A stance window holding no frame.
    #[error("stance window [{t0_s}, {t1_s}] s holds no frame")]
    StanceWindowEmpty { t0_s: f64, t1_s: f64 },
    /// No active cell is ever loaded.
    #[error("the footprint is empty: no active cell is loaded")]
    EmptyFootprint,
    /// An uploaded mask whose size is not the grid's.
    #[error("uploaded {what} mask has {found} cells, the grid {expected}")]
    MaskSizeMismatch {
        what: String,
        expected: usize,
        found: usize,
    },
}

/// Per-frame values over the chosen stance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StanceSeries {
    /// Recording frame index of each value.
    pub frames: Vec<usize>,
    /// Time, s, pressure clock.
    pub times_s: Vec<f64>,
    /// Percent of stance, 0..=100, from the time stamps.
    pub percent_stance: Vec<f64>,
    /// Total vertical force, N ([`total_force_n`]).
    pub force_n: Vec<f64>,
    /// Centre of pressure, m, plate frame; None in unloaded frames.
    pub cop_m: Vec<Option<[f64; 2]>>,
    /// Centre of pressure in foot coordinates, m: `[along from the heel
    /// end, across positive medial]` ([`Footprint::foot_coords`]).
    pub cop_foot_m: Vec<Option<[f64; 2]>>,
    /// Contact area, m^2 ([`contact_area_m2`]).
    pub contact_area_m2: Vec<f64>,
}

/// The stance series resampled onto 0..=100 % ([`normalise_to_stance`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NormalisedSeries {
    /// Percent of stance of each point (0, 1, ..., 100).
    pub percent_stance: Vec<f64>,
    /// Total vertical force, N.
    pub force_n: Vec<f64>,
    /// Centre of pressure, m, plate frame; None when some stance frame has none.
    pub cop_m: Option<Vec<[f64; 2]>>,
    /// Contact area, m^2.
    pub contact_area_m2: Vec<f64>,
}

/// Everything [`analyse`] computes (stored as JSON, served by
/// `GET /v1/trials/{id}/pressure-analysis`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PressureAnalysis {
    /// The foot analysed (from the options).
    pub side: Side,
    /// Floor plate or in-shoe.
    pub placement: SensorPlacement,
    /// Whether the floor-plate contact model can use this recording (false
    /// for in-shoe sensors, docs/conventions.md).
    pub contact_model_applicable: bool,
    /// Stance threshold used, N.
    pub force_threshold_n: f64,
    /// Cell area, m^2.
    pub cell_area_m2: f64,
    /// Grid size, `[rows, cols]`, for the per-cell masks.
    pub grid_size: [usize; 2],
    /// Every stance found, in time order (empty for peak-only recordings).
    pub stances: Vec<StanceWindow>,
    /// Index of the chosen stance in `stances`; None for a time window or
    /// a peak-only recording.
    pub chosen_stance_index: Option<usize>,
    /// The analysed stance (for a time window: its frames); None for peak-only.
    pub chosen_stance: Option<StanceWindow>,
    /// Per-frame values over the chosen stance; None for peak-only.
    pub series: Option<StanceSeries>,
    /// The same resampled onto 101 points; None for peak-only.
    pub normalised: Option<NormalisedSeries>,
    /// Footprint, axis, foot length and width.
    pub footprint: Footprint,
    /// Regions and zones per cell.
    pub masks: RegionMasks,
    /// The ten zones' measures, in [`Zone::ALL`] order.
    pub zones: Vec<ZoneMetrics>,
    /// Arch index and foot type (from the regions in force).
    pub arch: ArchIndex,
    /// Things a clinician should know (stance cut, side disagreement, ...).
    pub warnings: Vec<String>,
}

fn validate(rec: &PressureRecording, opts: &AnalysisOptions) -> Result<usize, AnalysisError> {
    let g = &rec.grid;
    let cells = cell_count(rec).filter(|&n| n > 0);
    let pitch_ok = |p: f64| p.is_finite() && p > 0.0 && p <= 1.0;
    let (Some(cells), true, true) = (cells, pitch_ok(g.row_pitch_m), pitch_ok(g.col_pitch_m))
    else {
        return Err(AnalysisError::InvalidGrid {
            rows: g.rows,
            cols: g.cols,
            row_pitch_m: g.row_pitch_m,
            col_pitch_m: g.col_pitch_m,
        });
    };
    let extent_rows = (g.first_cell.0 as f64 + g.rows as f64) * g.row_pitch_m;
    let extent_cols = (g.first_cell.1 as f64 + g.cols as f64) * g.col_pitch_m;
    // NaN-free here: the pitches are finite and the counts are integers.
    let fits = extent_rows <= MAX_PLATE_EXTENT_M && extent_cols <= MAX_PLATE_EXTENT_M;
    if !fits {
        return Err(AnalysisError::InvalidGrid {
            rows: g.rows,
            cols: g.cols,
            row_pitch_m: g.row_pitch_m,
            col_pitch_m: g.col_pitch_m,
        });
    }
    let inconsistent =
        |what: &str, expected: usize, found: usize| AnalysisError::InconsistentRecording {
            what: what.to_string(),
            expected,
            found,
        };
    if g.active.len() != cells {
        return Err(inconsistent("active-cell mask", cells, g.active.len()));
    }
    let expected_frames = rec.times_s.len().saturating_mul(cells);
    if rec.frames_pa.len() != expected_frames {
        return Err(inconsistent("frames", expected_frames, rec.frames_pa.len()));
    }
    if let Some(peak) = &rec.peak_pa {
        if peak.len() != cells {
            return Err(inconsistent("peak image", cells, peak.len()));
        }
    }
    let pressure_ok = |v: f64| v.is_finite() && v <= MAX_PRESSURE_PA;
    if let Some(i) = rec.frames_pa.iter().position(|&v| !pressure_ok(v)) {
        return Err(AnalysisError::InvalidPressure {
            frame: Some(i / cells),
            cell: i % cells,
            value: rec.frames_pa[i],
        });
    }
    if let Some(peak) = &rec.peak_pa {
        if let Some(cell) = peak.iter().position(|&v| !pressure_ok(v)) {
            return Err(AnalysisError::InvalidPressure {
                frame: None,
                cell,
                value: peak[cell],
            });
        }
    }
    let mut previous = f64::NEG_INFINITY;
    for (frame, &t) in rec.times_s.iter().enumerate() {
        if !t.is_finite() || t < previous {
            return Err(AnalysisError::InvalidTime { frame });
        }
        previous = t;
    }
    let thr = opts.force_threshold_n;
    if !(thr.is_finite() && thr >= 0.0) {
        return Err(AnalysisError::InvalidThreshold { threshold_n: thr });
    }
    if let Some(mask) = &opts.uploaded_mask {
        if let Some(r) = &mask.regions {
            if r.len() != cells {
                return Err(AnalysisError::MaskSizeMismatch {
                    what: "region".into(),
                    expected: cells,
                    found: r.len(),
                });
            }
        }
        if let Some(z) = &mask.zones {
            if z.len() != cells {
                return Err(AnalysisError::MaskSizeMismatch {
                    what: "zone".into(),
                    expected: cells,
                    found: z.len(),
                });
            }
        }
    }
    Ok(cells)
}

/// Choose the stance (see [`StanceChoice`]); returns the window, its index
/// among `stances` when it is one of them, and warnings.
fn choose_stance(
    rec: &PressureRecording,
    stances: &[StanceWindow],
    opts: &AnalysisOptions,
    warnings: &mut Vec<String>,
) -> Result<(StanceWindow, Option<usize>), AnalysisError> {
    let n_frames = rec.frame_count();
    match opts.stance {
        StanceChoice::First => {
            if stances.is_empty() {
                let peak_force_n = (0..n_frames)
                    .map(|k| total_force_n(rec, k))
                    .fold(0.0, f64::max);
                return Err(AnalysisError::NoStance {
                    peak_force_n,
                    threshold_n: opts.force_threshold_n,
                });
            }
            match stances.iter().position(|s| s.complete) {
                Some(i) => Ok((stances[i].clone(), Some(i))),
                None => {
                    warnings.push("no complete stance in the recording: the first stance, cut by the recording, is analysed".into());
                    Ok((stances[0].clone(), Some(0)))
                }
            }
        }
        StanceChoice::Index(index) => match stances.get(index) {
            Some(s) => {
                if !s.complete {
                    warnings.push(format!(
                        "stance {index} is cut by the recording's start or end"
                    ));
                }
                Ok((s.clone(), Some(index)))
            }
            None => Err(AnalysisError::StanceIndexOutOfRange {
                index,
                found: stances.len(),
            }),
        },
        StanceChoice::Window { t0_s, t1_s } => {
            let inside = |t: f64| t >= t0_s && t <= t1_s;
            let first = rec.times_s.iter().position(|&t| inside(t));
            let last = rec.times_s.iter().rposition(|&t| inside(t));
            let (Some(start), Some(end)) = (first, last) else {
                return Err(AnalysisError::StanceWindowEmpty { t0_s, t1_s });
            };
            let peak = (start..=end)
                .map(|k| total_force_n(rec, k))
                .fold(0.0, f64::max);
            Ok((stance::window(rec, start, end, peak, n_frames), None))
        }
    }
}

/// The peak image of the chosen stance `window` (the file's own for
/// peak-only files), Pa per cell, and the force-weighted mean COP over the
/// first 20 % of that stance (m, plate).
fn stance_peak(rec: &PressureRecording, window: Option<&StanceWindow>, cells: usize) -> (Vec<f64>, Option<[f64; 2]>) {
    let mut peak = vec![0.0f64; cells];
    let mut early_cop: Option<[f64; 2]> = None;
    match window {
        Some(w) => {
            for k in w.start_frame..=w.end_frame {
                if let Some(frame) = frame_slice(rec, k) {
                    for (p, &v) in peak.iter_mut().zip(frame) {
                        *p = (*p).max(clean_pa(v));
                    }
                }
            }
            // Force-weighted mean COP over the first 20 % of stance.
            let early_frames =
                ((w.frame_count() as f64 * EARLY_STANCE_SHARE).ceil() as usize).max(1);
            let (mut sum_f, mut sum_x) = (0.0, [0.0, 0.0]);
            for k in w.start_frame..(w.start_frame + early_frames).min(w.end_frame + 1) {
                if let Some(c) = cop_m(rec, k) {
                    let f = total_force_n(rec, k);
                    sum_f += f;
                    sum_x = [sum_x[0] + f * c[0], sum_x[1] + f * c[1]];
                }
            }
            if sum_f > 0.0 {
                early_cop = Some([sum_x[0] / sum_f, sum_x[1] / sum_f]);
            }
        }
        None => {
            if let Some(file_peak) = &rec.peak_pa {
                for (p, &v) in peak.iter_mut().zip(file_peak) {
                    *p = clean_pa(v);
                }
            }
        }
    }
    (peak, early_cop)
}

/// The region and zone masks: uploaded parts override automatic ones (zones
/// derived from uploaded regions say so).
fn region_masks(
    rec: &PressureRecording,
    fp: &Footprint,
    loaded: &[bool],
    uploaded: Option<&UploadedMask>,
) -> RegionMasks {
    let (regions, regions_source, boundaries) = match uploaded.and_then(|m| m.regions.clone()) {
        Some(r) => (r, MaskSource::Uploaded, None),
        None => {
            let (r, b) = masks::automatic_regions(rec, fp, loaded);
            (r, MaskSource::Automatic, Some(b))
        }
    };
    let (zones, zones_source) = match uploaded.and_then(|m| m.zones.clone()) {
        Some(z) => (z, MaskSource::Uploaded),
        None => {
            let source = if regions_source == MaskSource::Uploaded {
                MaskSource::DerivedFromUploadedRegions
            } else {
                MaskSource::Automatic
            };
            (
                masks::zones_from_regions(rec, fp, &regions, loaded),
                source,
            )
        }
    };
    RegionMasks {
        regions,
        zones,
        regions_source,
        zones_source,
        boundaries,
    }
}

/// The stance's time series (force, COP in plate and foot coordinates,
/// contact area per frame) and the same resampled to 0-100 % of stance.
fn stance_series(rec: &PressureRecording, w: &StanceWindow, fp: &Footprint) -> (StanceSeries, NormalisedSeries) {
    let frames: Vec<usize> = (w.start_frame..=w.end_frame).collect();
    let times_s: Vec<f64> = frames
        .iter()
        .map(|&k| rec.times_s.get(k).copied().unwrap_or(0.0))
        .collect();
    let duration = w.end_s - w.start_s;
    let percent_stance: Vec<f64> = times_s
        .iter()
        .map(|&t| {
            if duration > 0.0 {
                (100.0 * (t - w.start_s) / duration).clamp(0.0, 100.0)
            } else {
                0.0
            }
        })
        .collect();
    let force_n: Vec<f64> = frames.iter().map(|&k| total_force_n(rec, k)).collect();
    let cop: Vec<Option<[f64; 2]>> = frames.iter().map(|&k| cop_m(rec, k)).collect();
    let cop_foot_m = cop.iter().map(|c| c.map(|c| fp.foot_coords(c))).collect();
    let contact_area: Vec<f64> = frames.iter().map(|&k| contact_area_m2(rec, k)).collect();
    let cop_all: Option<Vec<[f64; 2]>> = cop.iter().copied().collect();
    let cop_normalised = cop_all.map(|c| {
        let a = normalise_to_stance(
            &c.iter().map(|x| x[0]).collect::<Vec<_>>(),
            NORMALISED_POINTS,
        );
        let b = normalise_to_stance(
            &c.iter().map(|x| x[1]).collect::<Vec<_>>(),
            NORMALISED_POINTS,
        );
        a.into_iter().zip(b).map(|(a, b)| [a, b]).collect()
    });
    let normalised = NormalisedSeries {
        percent_stance: (0..NORMALISED_POINTS)
            .map(|i| 100.0 * i as f64 / (NORMALISED_POINTS - 1) as f64)
            .collect(),
        force_n: normalise_to_stance(&force_n, NORMALISED_POINTS),
        cop_m: cop_normalised,
        contact_area_m2: normalise_to_stance(&contact_area, NORMALISED_POINTS),
    };
    let series = StanceSeries {
        frames,
        times_s,
        percent_stance,
        force_n,
        cop_m: cop,
        cop_foot_m,
        contact_area_m2: contact_area,
    };
    (series, normalised)
}

/// Run the whole pressure analysis on one recording (module docs).
///
/// With frames: stances are found, one is chosen, and the footprint comes
/// from the peak image over that stance's frames (not the file's peak image,
/// which may cover other steps). Peak-only recordings give footprint,
/// masks, zones (peak pressure and area only) and arch index; the stance
/// choice is ignored for them.
pub fn analyse(
    rec: &PressureRecording,
    opts: &AnalysisOptions,
) -> Result<PressureAnalysis, AnalysisError> {
    let cells = validate(rec, opts)?;
    let mut warnings = Vec::new();
    if let Some(file_side) = rec.side {
        if file_side != opts.side {
            warnings.push(format!(
                "the file states side {file_side:?} but the trial is {:?}: the trial's side is used",
                opts.side
            ));
        }
    }
    let n_frames = rec.frame_count();
    let area = cell_area_m2(rec);

    let stances = stance_frames(rec, opts.force_threshold_n);
    let chosen = if n_frames > 0 {
        Some(choose_stance(rec, &stances, opts, &mut warnings)?)
    } else {
        if opts.stance != StanceChoice::First {
            warnings.push("peak-only recording: the stance choice does not apply".into());
        }
        None
    };

    let (peak, early_cop) = stance_peak(rec, chosen.as_ref().map(|(w, _)| w), cells);
    let loaded: Vec<bool> = peak
        .iter()
        .enumerate()
        .map(|(i, &p)| p > 0.0 && is_active(rec, i))
        .collect();
    let fp = footprint::footprint(rec, &peak, early_cop, opts.side)
        .ok_or(AnalysisError::EmptyFootprint)?;
    if fp.axis.medial_agrees_with_side == Some(false) {
        warnings.push(format!(
            "the midfoot contact puts the medial side opposite to where a {:?} foot on this grid has it: \
             the grid may be mirrored or the trial's side wrong; the data's medial side is used",
            opts.side
        ));
    }
    if fp.axis.direction_source == AxisDirectionSource::Undetermined {
        warnings.push("the heel-to-toe direction could not be decided from the data".into());
    }

    let masks = region_masks(rec, &fp, &loaded, opts.uploaded_mask.as_ref());

    // Time series over the chosen stance.
    let mean_dt = match rec.times_s.as_slice() {
        [first, .., last] if n_frames > 1 => ((last - first) / (n_frames - 1) as f64).max(0.0),
        _ => 0.0,
    };
    let (series, normalised) = match &chosen {
        Some((w, _)) => {
            let (series, normalised) = stance_series(rec, w, &fp);
            (Some(series), Some(normalised))
        }
        None => (None, None),
    };

    let zone_frames = chosen.as_ref().map(|(w, _)| (w.start_frame, w.end_frame));
    let zones = zones::zone_metrics(rec, &masks.zones, &peak, zone_frames, mean_dt);
    let arch = arch::arch_index(&masks.regions, &loaded, area);
    if arch.arch_index.is_none() {
        warnings
            .push("no loaded cell in the heel, midfoot or forefoot regions: no arch index".into());
    }
    let (chosen_stance, chosen_stance_index) = match chosen {
        Some((w, i)) => (Some(w), i),
        None => (None, None),
    };
    Ok(PressureAnalysis {
        side: opts.side,
        placement: rec.placement,
        contact_model_applicable: rec.placement == SensorPlacement::FloorPlate,
        force_threshold_n: opts.force_threshold_n,
        cell_area_m2: area,
        grid_size: [rec.grid.rows, rec.grid.cols],
        stances,
        chosen_stance_index,
        chosen_stance,
        series,
        normalised,
        footprint: fp,
        masks,
        zones,
        arch,
        warnings,
    })
}
