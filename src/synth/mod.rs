//! Synthetic trials with known truth (issue 4, docs/method.md 5 and 8): what a
//! clinic would upload, generated from a known stance-phase motion.
//!
//! # What a trial directory holds
//!
//! | file | content |
//! |---|---|
//! | `pressure.apd` | footscan "CadCam" APD with frames, 64 x 64 cells of 7.62 mm (rows, lab x) x 5.08 mm (columns, lab z), 250 Hz, plate in its default pose (docs/conventions.md) |
//! | `markers.trc` | the 16 markers (12 foot + 4 tibia, thesis names) at 200 Hz, mm, with skin-marker artefact and jitter |
//! | `grf.mot` | GRF at 1000 Hz: the vertical force of the same sole plus the published walking shear ([`gait`] step 5) (OpenSim GRF columns `ground_force_*`, `ground_torque_*`) |
//! | `truth.mot` | the true q(t) at the marker frames (`inDegrees=yes`: rotations deg, translations m, the model's coordinate names) |
//! | `metadata.json` | upload metadata (docs/conventions.md "Upload metadata") |
//! | `truth.json` | every generator parameter ([`TrialTruth`]) |
//!
//! The `metadata.json`, `pressure.apd`, `markers.trc` and `grf.mot` parts
//! are what `POST /v1/trials` takes (`metadata`, `pressure`, `markers`,
//! `grf`), unchanged.
//!
//! # The truth and the noise
//!
//! - Motion: [`gait`] (cited curves, rockers, closed-chain shank, vertical
//!   placement into the sole under a target force).
//! - Pressure: the generator's **own** sole ([`sole`]: seven pads, eight for a flat foot, of its own
//!   sizes, places and stiffnesses, in parallel), never the estimator's
//!   fitted contact model (docs/method.md 8, inverse crime). Each cell is the
//!   mean of 2 x 2 point samples of `k * penetration`; then sensor noise
//!   ([`NoiseOptions`]): relative and additive Gaussian noise, the plate's
//!   threshold and its quantisation.
//! - Markers: the model's forward kinematics at q(t) ([`crate::model`],
//!   left feet through [`crate::model::Model::mirrored`]), plus per marker
//!   a smooth skin-marker artefact (a sum of three random-phase sinusoids of
//!   0.7-3 Hz per axis, scaled so that its largest excursion over the trial
//!   is the marker's amplitude, drawn uniformly in 2-5 mm, independent per
//!   marker) and white jitter (0.3 mm SD per axis).
//! - Trial-to-trial spread: a few degrees on every foot coordinate, timing
//!   and force ([`gait::GaitParams::draw`]); a cohort shares one subject
//!   ([`gait::SubjectParams`]).
//!
//! Reproducible: one seed gives identical bytes ([`rand::rngs::StdRng`],
//! ChaCha12, and shortest round-trip number formatting).
//!
//! Left feet: the whole trial is the mirror image (lab z -> -z) of the
//! right foot's canonical trial, placed on the plate at the same distance
//! from its column origin; the truth q uses the mirrored model's
//! coordinates (anatomical values, so `tz` changes sign).
//!
//! # The static standing trial
//!
//! [`generate_static`] / [`write_static_trial`]: the patient stands still
//! on the plate with every marker of the full set, for the patient
//! calibration (docs/method.md 4, "Calibration from a static trial"). The same
//! subject ([`SubjectParams`]: side, foot type, body mass, coordinate
//! offsets, foot progression), the same sole, plate, rates and noise model
//! as the walking trials, and the same machinery ([`gait`]'s closed-chain
//! shank and vertical placement into the sole, the shared rasteriser and
//! noise code). What it is:
//!
//! - the foot flat on the plate in the subject's standing pose (the foot
//!   coordinates are its offsets, no trial spread; heading its foot
//!   progression; the footprint's centre within 15 mm x 10 mm of the
//!   plate's centre, and checked to leave at least one free cell at every
//!   edge, else an `InvalidOption` "grid" error);
//! - loaded with about half the body weight (mean drawn in 0.45-0.55 BW per
//!   trial, swaying by at most 4 %), every frame loaded;
//! - postural sway: ankle (<= 0.5 deg), subtalar (<= 0.25 deg) and the
//!   foot's pitch about the fixed MTP centre (<= 0.2 deg), so the shank
//!   tilts under 1 deg while the foot rocks a fraction of a degree and
//!   never slides;
//! - 1.5 s; pressure at the options' plate rate, markers at the options'
//!   rate (200 Hz by default), all 16 markers, skin artefact of the same
//!   model at 1-2 mm (standing still) and the same 0.3 mm jitter;
//! - the files of a walking trial ([`FILES`]; `grf.mot` with zero shear),
//!   `metadata.json` with `"kind": "static"` and `"marker_set": "mo"`,
//!   `truth.json` with a `standing` key ([`StandingParams`]); its `gait`
//!   holds the standing motion in the walking form (one "stance" from
//!   0.05 s before the first frame to 0.05 s after the last).
//!
//! Its randomness comes from its own stream of the seed, so adding it
//! changes no byte of the walking trials of the same seed. In a cohort
//! ([`write_cohort_with`], CLI `podokin synth --static`) it is
//! `DIR/static/` beside `DIR/trial_000/`, `DIR/trial_001/`, ...
//!
//! Known limits ([`standing`] for the details): one foot on the plate, the
//! other not modelled; the sway is independent smooth noise per coordinate,
//! not a balance model, so the centre of pressure moves only a few mm; no
//! shear; the midfoot of a normal foot is loaded as the generator's sole
//! makes it (its lateral band carries ~15-20 % of the force standing, more
//! than the few % of many real normal feet).
//!
//! # Source files
//!
//! `mod.rs` (options, trial generation, rasteriser and noise, writers,
//! cohorts, CLI entry), [`gait`] (walking motion), [`standing`] (the static
//! trial's standing motion), [`sole`] (the generator's sole), [`blob`] (a
//! minimal pressure recording for service tests), `tests.rs` (unit tests of
//! the static trial and the cohort's `static/`).

pub mod blob;
pub mod gait;
pub mod sole;
pub mod standing;
#[cfg(test)]
mod tests;

pub use blob::blob_walk_apd;

use std::path::PathBuf;

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use serde::Serialize;

use crate::formats::{write_footscan_apd, write_mot, write_trc, ApdWriteError, MotTable, TrcUnits};
use crate::model::{FootCoord, KinematicsError};
use crate::recording::{
    MarkerTrajectories, PressureFormat, PressureGrid, PressureRecording, SensorPlacement, Side,
};

pub use gait::{GaitParams, SubjectParams};
pub use sole::{sole_pads, SolePad};
pub use standing::{StandingParams, StaticOptions};

/// Foot type of a synthetic subject.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FootType {
    /// Normal arch.
    Normal,
    /// Flat foot (pes planus): lower arch, more midfoot contact.
    Flat,
}

impl FootType {
    /// Parses `normal` / `flat` (the CLI spelling).
    pub fn parse(s: &str) -> Option<FootType> {
        match s {
            "normal" => Some(FootType::Normal),
            "flat" => Some(FootType::Flat),
            _ => None,
        }
    }
}

/// Why a synthetic trial could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SynthError {
    /// An option out of its range.
    #[error("invalid option {what}: {value}")]
    InvalidOption {
        /// Which option.
        what: String,
        /// The value given.
        value: String,
    },
    /// The built-in model is not what the generator expects.
    #[error("model: {0}")]
    Model(String),
    /// Forward kinematics refused the coordinates.
    #[error("kinematics: {0}")]
    Kinematics(#[from] KinematicsError),
    /// The sole cannot carry the target force (never with sane options).
    #[error("at t = {t_s} s the sole cannot carry {target_n} N")]
    ForceNotReached {
        /// Marker-clock time, s.
        t_s: f64,
        /// Target force, N.
        target_n: f64,
    },
    /// The pressure recording could not be written.
    #[error("pressure file: {0}")]
    Apd(#[from] ApdWriteError),
    /// A file's contents could not be encoded.
    #[error("cannot encode {what}: {message}")]
    Encode {
        /// Which file.
        what: &'static str,
        /// Why.
        message: String,
    },
    /// A file could not be written (`crate::trial_folder`).
    #[error("cannot write {path}: {message}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The OS error.
        message: String,
    },
}

/// Sensor and marker noise (module docs).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NoiseOptions {
    /// Skin-marker artefact amplitude range (largest excursion per marker), mm;
    /// default 2-5 mm (docs/method.md 8; soft-tissue artefact of foot markers,
    /// Leardini A et al. (2005) Gait Posture 21:212-225, review).
    pub artefact_mm: [f64; 2],
    /// Artefact frequency band, Hz; default 0.7-3 Hz (artefact follows the
    /// movement, below ~5 Hz; our choice within that).
    pub artefact_band_hz: [f64; 2],
    /// Marker jitter, SD per axis, mm; default 0.3 (docs/method.md 8).
    pub jitter_mm: f64,
    /// Relative pressure noise, SD; default 0.03 (our choice: a few percent,
    /// the order of a resistive plate's cell-to-cell scatter).
    pub pressure_relative: f64,
    /// Additive pressure noise, SD, Pa; default 500 Pa.
    pub pressure_additive_pa: f64,
    /// Plate threshold: cells below read 0, Pa; default 3 kPa (a few kPa,
    /// the order of a footscan plate's lowest reading, 0.27 N/cm^2).
    pub pressure_threshold_pa: f64,
    /// Pressure quantum, Pa; default 100 Pa (0.01 N/cm^2, the APD's two decimals).
    pub pressure_quantum_pa: f64,
}

impl Default for NoiseOptions {
    fn default() -> Self {
        NoiseOptions {
            artefact_mm: [2.0, 5.0],
            artefact_band_hz: [0.7, 3.0],
            jitter_mm: 0.3,
            pressure_relative: 0.03,
            pressure_additive_pa: 500.0,
            pressure_threshold_pa: 3000.0,
            pressure_quantum_pa: 100.0,
        }
    }
}

/// Options of one synthetic trial.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SynthOptions {
    /// The trial's seed (motion variation, placement, noise).
    pub seed: u64,
    /// The subject (side, foot type, body mass, offsets).
    pub subject: SubjectParams,
    /// Marker rate, Hz; default 200.
    pub marker_rate_hz: f64,
    /// Pressure rate, Hz; default 250 (docs/method.md 2: 250-500 Hz).
    pub pressure_rate_hz: f64,
    /// GRF rate, Hz; default 1000 (docs/method.md 2).
    pub grf_rate_hz: f64,
    /// Pressure grid rows (along lab x) and columns (along lab z); default 64 x 64.
    pub grid: [usize; 2],
    /// Pitch along rows and along columns, m; default 7.62 mm x 5.08 mm (docs/method.md 2).
    pub pitch_m: [f64; 2],
    /// Time of the first pressure frame on the marker clock, s (metadata); default 0.
    pub pressure_start_s: f64,
    /// Noise.
    pub noise: NoiseOptions,
}

impl SynthOptions {
    /// Defaults with the subject drawn from `seed` (side and foot type as given,
    /// else drawn: either side, normal 2 of 3 times).
    pub fn from_seed(seed: u64, side: Option<Side>, foot: Option<FootType>) -> SynthOptions {
        let mut rng = StdRng::seed_from_u64(subject_seed(seed));
        let subject = draw_subject(&mut rng, side, foot);
        SynthOptions::with_subject(seed, subject)
    }

    /// Defaults for a given subject.
    pub fn with_subject(seed: u64, subject: SubjectParams) -> SynthOptions {
        SynthOptions {
            seed,
            subject,
            marker_rate_hz: 200.0,
            pressure_rate_hz: 250.0,
            grf_rate_hz: 1000.0,
            grid: [64, 64],
            pitch_m: [0.00762, 0.00508],
            pressure_start_s: 0.0,
            noise: NoiseOptions::default(),
        }
    }

    fn validate(&self) -> Result<(), SynthError> {
        let bad = |what: &str, value: String| {
            Err(SynthError::InvalidOption {
                what: what.into(),
                value,
            })
        };
        for (what, v, lo, hi) in [
            ("marker_rate_hz", self.marker_rate_hz, 10.0, 2000.0),
            ("pressure_rate_hz", self.pressure_rate_hz, 10.0, 2000.0),
            ("grf_rate_hz", self.grf_rate_hz, 10.0, 10000.0),
            ("row pitch", self.pitch_m[0], 1e-3, 0.05),
            ("column pitch", self.pitch_m[1], 1e-3, 0.05),
            ("pressure_start_s", self.pressure_start_s, -10.0, 10.0),
            ("body_mass_kg", self.subject.body_mass_kg, 20.0, 200.0),
        ] {
            if !(v >= lo && v <= hi) {
                return bad(what, v.to_string());
            }
        }
        let [rows, cols] = self.grid;
        let extent = [rows as f64 * self.pitch_m[0], cols as f64 * self.pitch_m[1]];
        // The foot needs ~0.35 m along x and ~0.2 m across within the plate.
        if !(extent[0] >= 0.35 && extent[1] >= 0.22 && rows <= 512 && cols <= 512) {
            return bad(
                "grid",
                format!(
                    "{rows} x {cols} cells ({:.3} x {:.3} m)",
                    extent[0], extent[1]
                ),
            );
        }
        let n = &self.noise;
        if !(n.artefact_mm[0] >= 0.0
            && n.artefact_mm[1] >= n.artefact_mm[0]
            && n.artefact_mm[1] <= 50.0)
        {
            return bad("noise.artefact_mm", format!("{:?}", n.artefact_mm));
        }
        if !(n.artefact_band_hz[0] > 0.0
            && n.artefact_band_hz[1] >= n.artefact_band_hz[0]
            && n.artefact_band_hz[1] <= 50.0)
        {
            return bad(
                "noise.artefact_band_hz",
                format!("{:?}", n.artefact_band_hz),
            );
        }
        for (what, v) in [
            ("noise.jitter_mm", n.jitter_mm),
            ("noise.pressure_relative", n.pressure_relative),
            ("noise.pressure_additive_pa", n.pressure_additive_pa),
            ("noise.pressure_threshold_pa", n.pressure_threshold_pa),
            ("noise.pressure_quantum_pa", n.pressure_quantum_pa),
        ] {
            if !(0.0..=1e5).contains(&v) {
                return bad(what, v.to_string());
            }
        }
        Ok(())
    }
}

fn subject_seed(seed: u64) -> u64 {
    // Separate streams for the subject and the trials (SplitMix64 constant).
    seed ^ 0x9E37_79B9_7F4A_7C15
}

fn static_seed(seed: u64) -> u64 {
    // The static trial's own stream (another SplitMix64 constant), so that
    // it draws nothing from the walking trials' streams.
    seed ^ 0xD1B5_4A32_D192_ED03
}

fn trial_seed(cohort_seed: u64, index: usize) -> u64 {
    cohort_seed
        .wrapping_mul(1_000_003)
        .wrapping_add(index as u64)
}

fn draw_subject(rng: &mut StdRng, side: Option<Side>, foot: Option<FootType>) -> SubjectParams {
    let side_draw = rng.random::<f64>();
    let foot_draw = rng.random::<f64>();
    let side = side.unwrap_or(if side_draw < 0.5 { Side::L } else { Side::R });
    let foot = foot.unwrap_or(if foot_draw < 2.0 / 3.0 {
        FootType::Normal
    } else {
        FootType::Flat
    });
    SubjectParams::draw(rng, side, foot)
}

/// One marker's skin artefact: per axis three sinusoids.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MarkerArtefact {
    /// Marker name.
    pub marker: String,
    /// Largest excursion over the trial, m (drawn in `noise.artefact_mm`).
    pub amplitude_m: f64,
    /// Per axis (lab x, y, z) and sinusoid: `[amplitude (m), frequency (Hz), phase (rad)]`.
    pub components: [[[f64; 3]; 3]; 3],
}

impl MarkerArtefact {
    /// The artefact displacement at time `t` (s), m, lab axes.
    pub fn at(&self, t: f64) -> [f64; 3] {
        let mut out = [0.0; 3];
        for (o, axis) in out.iter_mut().zip(&self.components) {
            *o = axis
                .iter()
                .map(|[a, f, p]| a * (std::f64::consts::TAU * f * t + p).sin())
                .sum();
        }
        out
    }
}

/// The truth of a trial (`truth.json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrialTruth {
    /// Generator name and version.
    pub generator: String,
    /// The options (seed, subject, rates, grid, noise).
    pub options: SynthOptions,
    /// The motion parameters.
    pub gait: GaitParams,
    /// The generator's sole (right-foot definitions).
    pub sole: Vec<SolePad>,
    /// Heel strike on the marker clock, s (first sole contact).
    pub stance_start_s: f64,
    /// Toe off on the marker clock, s (last sole contact).
    pub stance_end_s: f64,
    /// Largest vertical force of the sole, N (noise free, GRF rate).
    pub peak_force_n: f64,
    /// Body weight, N.
    pub body_weight_n: f64,
    /// Skin-marker artefact per marker.
    pub artefacts: Vec<MarkerArtefact>,
    /// The files, relative to the trial directory.
    pub files: Vec<String>,
    /// Static standing trials only ([`generate_static`]): the standing pose
    /// and its sway. Absent from a walking trial's `truth.json`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub standing: Option<StandingParams>,
}

/// A generated trial in memory.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthData {
    /// Pressure (with sensor noise), pressure clock from 0.
    pub pressure: PressureRecording,
    /// Markers with artefact and jitter, m.
    pub markers: MarkerTrajectories,
    /// The true q at each marker frame, rad / m, 14 per frame.
    pub truth_q: Vec<[f64; 14]>,
    /// Noise-free markers (forward kinematics at the truth), m.
    pub clean_markers: MarkerTrajectories,
    /// GRF times (marker clock), s.
    pub grf_times_s: Vec<f64>,
    /// The GRF at each GRF time.
    pub grf: Vec<GrfSample>,
    /// Everything else.
    pub truth: TrialTruth,
}

/// One sample of the synthetic force plate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GrfSample {
    /// Force on the foot, lab (x, y, z), N: the sole's vertical force and
    /// the shear of [`gait`] (module docs there, step 5).
    pub force_n: [f64; 3],
    /// Centre of pressure on the plate surface, lab (x, z), m; None unloaded.
    pub cop_xz: Option<[f64; 2]>,
}

/// Generates a trial in memory.
pub fn generate(opts: &SynthOptions) -> Result<SynthData, SynthError> {
    opts.validate()?;
    let subject = &opts.subject;
    let mut rng = StdRng::seed_from_u64(opts.seed);
    let params = GaitParams::draw(&mut rng, subject)?;
    let pads = sole_pads(subject.foot);
    let model = side_model(subject.side)?;
    let mut motion = gait::Motion::new(&model, subject.side, &params, &pads)?;
    let duration = params.duration_s();
    let r = render(opts, &opts.noise, &mut rng, &model, &mut motion, duration)?;
    let truth = TrialTruth {
        generator: format!("podokin {} synth", env!("CARGO_PKG_VERSION")),
        options: opts.clone(),
        stance_start_s: params.contact_s,
        stance_end_s: params.toe_off_s(),
        peak_force_n: r.peak_force_n,
        body_weight_n: params.body_weight_n,
        gait: params,
        sole: pads,
        artefacts: r.artefacts,
        files: FILES.iter().map(|s| s.to_string()).collect(),
        standing: None,
    };
    Ok(SynthData {
        pressure: r.pressure,
        markers: r.markers,
        truth_q: r.truth_q,
        clean_markers: r.clean_markers,
        grf_times_s: r.grf_times_s,
        grf: r.grf,
        truth,
    })
}

/// Generates a static standing trial in memory with the default
/// [`StaticOptions`] (module docs, "The static standing trial").
pub fn generate_static(opts: &SynthOptions) -> Result<SynthData, SynthError> {
    generate_static_with(opts, &StaticOptions::default())
}

/// [`generate_static`] with given static options. The subject, sole,
/// plate, rates and noise are `opts`'s, except the skin-artefact amplitude
/// (`st.artefact_mm`, recorded in the truth's options); the randomness
/// comes from its own stream of `opts.seed`.
pub fn generate_static_with(
    opts: &SynthOptions,
    st: &StaticOptions,
) -> Result<SynthData, SynthError> {
    opts.validate()?;
    st.validate()?;
    let mut opts = opts.clone();
    opts.noise.artefact_mm = st.artefact_mm;
    let subject = &opts.subject;
    let mut rng = StdRng::seed_from_u64(static_seed(opts.seed));
    let [rows, cols] = opts.grid;
    let extent = [rows as f64 * opts.pitch_m[0], cols as f64 * opts.pitch_m[1]];
    let (params, standing) = standing::draw(&mut rng, subject, st, extent)?;
    let pads = sole_pads(subject.foot);
    let model = side_model(subject.side)?;
    let mut motion = gait::Motion::new(&model, subject.side, &params, &pads)?;
    let r = render(&opts, &opts.noise, &mut rng, &model, &mut motion, st.duration_s)?;
    // The whole footprint on the plate, one free cell at every edge.
    let inside = r
        .loaded_cells
        .is_some_and(|[r0, r1, c0, c1]| r0 >= 1 && c0 >= 1 && r1 + 2 <= rows && c1 + 2 <= cols);
    if !inside {
        return Err(SynthError::InvalidOption {
            what: "grid".into(),
            value: format!(
                "{rows} x {cols} cells: the standing footprint (loaded rows, columns {:?}) does not fit one cell inside the edge",
                r.loaded_cells
            ),
        });
    }
    let truth = TrialTruth {
        generator: format!("podokin {} synth", env!("CARGO_PKG_VERSION")),
        options: opts.clone(),
        stance_start_s: 0.0,
        stance_end_s: st.duration_s,
        peak_force_n: r.peak_force_n,
        body_weight_n: params.body_weight_n,
        gait: params,
        sole: pads,
        artefacts: r.artefacts,
        files: FILES.iter().map(|s| s.to_string()).collect(),
        standing: Some(standing),
    };
    Ok(SynthData {
        pressure: r.pressure,
        markers: r.markers,
        truth_q: r.truth_q,
        clean_markers: r.clean_markers,
        grf_times_s: r.grf_times_s,
        grf: r.grf,
        truth,
    })
}

/// The built-in model of a side (left: mirrored).
fn side_model(side: Side) -> Result<crate::model::Model, SynthError> {
    let model = crate::model::try_builtin().map_err(|e| SynthError::Model(e.to_string()))?;
    Ok(match side {
        Side::R => model,
        Side::L => model.mirrored(),
    })
}

/// What [`render`] makes of a motion.
struct Rendered {
    markers: MarkerTrajectories,
    clean_markers: MarkerTrajectories,
    truth_q: Vec<[f64; 14]>,
    artefacts: Vec<MarkerArtefact>,
    pressure: PressureRecording,
    /// Rows and columns of the noise-free loaded cells over every frame,
    /// `[row_min, row_max, col_min, col_max]`; None when nothing is loaded.
    loaded_cells: Option<[usize; 4]>,
    grf_times_s: Vec<f64>,
    grf: Vec<GrfSample>,
    peak_force_n: f64,
}

/// The recordings of a motion over `[0, duration]` s, shared by walking and
/// static trials: the truth and the markers at the marker frames (skin
/// artefact and jitter of `noise`), the pressure frames (rasterised sole,
/// sensor noise), the GRF. The random draws, in this order: the artefacts,
/// the jitter, the pressure noise (the GRF draws nothing).
fn render(
    opts: &SynthOptions,
    noise: &NoiseOptions,
    rng: &mut StdRng,
    model: &crate::model::Model,
    motion: &mut gait::Motion<'_>,
    duration: f64,
) -> Result<Rendered, SynthError> {
    let m = render_markers(opts, noise, rng, model, motion, duration)?;
    let (pressure, loaded_cells) = render_pressure(opts, noise, rng, motion, duration)?;
    let (grf_times_s, grf, peak_force_n) = render_grf(opts, motion, duration)?;
    Ok(Rendered {
        markers: m.noisy,
        clean_markers: m.clean,
        truth_q: m.truth_q,
        artefacts: m.artefacts,
        pressure,
        loaded_cells,
        grf_times_s,
        grf,
        peak_force_n,
    })
}

/// What [`render_markers`] gives.
struct RenderedMarkers {
    noisy: MarkerTrajectories,
    clean: MarkerTrajectories,
    truth_q: Vec<[f64; 14]>,
    artefacts: Vec<MarkerArtefact>,
}

/// The truth and the markers at the marker frames: each marker's skin
/// artefact drawn first (in marker order), then the jitter (frame by frame).
fn render_markers(
    opts: &SynthOptions,
    noise: &NoiseOptions,
    rng: &mut StdRng,
    model: &crate::model::Model,
    motion: &mut gait::Motion<'_>,
    duration: f64,
) -> Result<RenderedMarkers, SynthError> {
    let n_markers = model.markers().len();
    let names: Vec<String> = model.markers().iter().map(|m| m.name.clone()).collect();
    let mframes = (duration * opts.marker_rate_hz).floor() as usize + 1;
    let mtimes: Vec<f64> = (0..mframes)
        .map(|k| k as f64 / opts.marker_rate_hz)
        .collect();
    let mut truth_q = Vec::with_capacity(mframes);
    let mut clean = Vec::with_capacity(mframes * n_markers);
    for &t in &mtimes {
        let st = motion.state_at(t)?;
        truth_q.push(st.q);
        for p in motion.side_workspace().markers_in_world() {
            clean.push(Some([p.x, p.y, p.z]));
        }
    }
    let artefacts: Vec<MarkerArtefact> = names
        .iter()
        .map(|name| draw_artefact(name, noise, rng, &mtimes))
        .collect();
    let n01 = |rng: &mut StdRng| -> f64 { rng.sample(StandardNormal) };
    let zsign = if opts.subject.side == Side::L { -1.0 } else { 1.0 };
    let jitter = noise.jitter_mm * 1e-3;
    let mut noisy = Vec::with_capacity(clean.len());
    for (k, &t) in mtimes.iter().enumerate() {
        for (m, art) in artefacts.iter().enumerate() {
            let Some(p) = clean.get(k * n_markers + m).copied().flatten() else {
                noisy.push(None);
                continue;
            };
            let a = art.at(t);
            let j = [n01(rng), n01(rng), n01(rng)];
            noisy.push(Some([
                p[0] + a[0] + jitter * j[0],
                p[1] + a[1] + jitter * j[1],
                p[2] + zsign * (a[2] + jitter * j[2]),
            ]));
        }
    }
    Ok(RenderedMarkers {
        noisy: MarkerTrajectories {
            names: names.clone(),
            rate_hz: opts.marker_rate_hz,
            times_s: mtimes.clone(),
            positions_m: noisy,
        },
        clean: MarkerTrajectories {
            names,
            rate_hz: opts.marker_rate_hz,
            times_s: mtimes,
            positions_m: clean,
        },
        truth_q,
        artefacts,
    })
}

/// One marker's smooth skin artefact (module docs): an amplitude in
/// `noise.artefact_mm`, three sinusoids per axis in `noise.artefact_band_hz`,
/// scaled so that its largest excursion at the marker frames `times` is
/// that amplitude.
fn draw_artefact(name: &str, noise: &NoiseOptions, rng: &mut StdRng, times: &[f64]) -> MarkerArtefact {
    let amp = 1e-3
        * (noise.artefact_mm[0] + (noise.artefact_mm[1] - noise.artefact_mm[0]) * rng.random::<f64>());
    let mut comps = [[[0.0; 3]; 3]; 3];
    for axis in &mut comps {
        for c in axis.iter_mut() {
            let w = 0.5 + 0.5 * rng.random::<f64>();
            let f = noise.artefact_band_hz[0]
                + (noise.artefact_band_hz[1] - noise.artefact_band_hz[0]) * rng.random::<f64>();
            let ph = std::f64::consts::TAU * rng.random::<f64>();
            *c = [w, f, ph];
        }
    }
    let mut a = MarkerArtefact {
        marker: name.to_string(),
        amplitude_m: amp,
        components: comps,
    };
    let peak = times
        .iter()
        .map(|&t| {
            let v = a.at(t);
            (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
        })
        .fold(0.0, f64::max);
    let scale = if peak > 0.0 { amp / peak } else { 0.0 };
    for axis in &mut a.components {
        for c in axis.iter_mut() {
            c[0] *= scale;
        }
    }
    a
}

/// The pressure frames on the plate grid over the marker recording's span
/// (rasterised sole, then sensor noise, threshold and quantum), and the
/// noise-free loaded cells' bounds.
fn render_pressure(
    opts: &SynthOptions,
    noise: &NoiseOptions,
    rng: &mut StdRng,
    motion: &mut gait::Motion<'_>,
    duration: f64,
) -> Result<(PressureRecording, Option<[usize; 4]>), SynthError> {
    let n01 = |rng: &mut StdRng| -> f64 { rng.sample(StandardNormal) };
    let [rows, cols] = opts.grid;
    let grid = PressureGrid {
        rows,
        cols,
        row_pitch_m: opts.pitch_m[0],
        col_pitch_m: opts.pitch_m[1],
        first_cell: (0, 0),
        active: vec![true; rows * cols],
    };
    let p_end = duration - opts.pressure_start_s;
    let pframes = ((p_end * opts.pressure_rate_hz).floor() as usize + 1).max(2);
    let ptimes: Vec<f64> = (0..pframes)
        .map(|k| k as f64 / opts.pressure_rate_hz)
        .collect();
    let mut frames = vec![0.0; pframes * rows * cols];
    let mut clean_frame = vec![0.0; rows * cols];
    let mut loaded_cells: Option<[usize; 4]> = None;
    for (k, &tp) in ptimes.iter().enumerate() {
        motion.state_at(tp + opts.pressure_start_s)?;
        rasterise(motion.placed(), &grid, &mut clean_frame);
        for (i, _) in clean_frame.iter().enumerate().filter(|(_, &p)| p > 0.0) {
            let (r, c) = (i / cols, i % cols);
            let b = loaded_cells.get_or_insert([r, r, c, c]);
            *b = [b[0].min(r), b[1].max(r), b[2].min(c), b[3].max(c)];
        }
        let out = frames
            .get_mut(k * rows * cols..(k + 1) * rows * cols)
            .unwrap_or(&mut []);
        for (o, &p) in out.iter_mut().zip(&clean_frame) {
            let v = if p > 0.0 {
                p * (1.0 + noise.pressure_relative * n01(rng))
                    + noise.pressure_additive_pa * n01(rng)
            } else {
                0.0
            };
            *o = if v < noise.pressure_threshold_pa || !v.is_finite() {
                0.0
            } else if noise.pressure_quantum_pa > 0.0 {
                (v / noise.pressure_quantum_pa).round() * noise.pressure_quantum_pa
            } else {
                v
            };
        }
    }
    let pressure = PressureRecording {
        grid,
        times_s: ptimes,
        frames_pa: frames,
        peak_pa: None,
        placement: SensorPlacement::FloorPlate,
        side: Some(opts.subject.side),
        format: PressureFormat::FootscanApd,
    };
    Ok((pressure, loaded_cells))
}

/// The GRF of the same sole at `opts.grf_rate_hz`: times, samples, peak
/// vertical force (N).
fn render_grf(
    opts: &SynthOptions,
    motion: &mut gait::Motion<'_>,
    duration: f64,
) -> Result<(Vec<f64>, Vec<GrfSample>, f64), SynthError> {
    let gframes = (duration * opts.grf_rate_hz).floor() as usize + 1;
    let gtimes: Vec<f64> = (0..gframes).map(|k| k as f64 / opts.grf_rate_hz).collect();
    let mut grf = Vec::with_capacity(gframes);
    let mut peak_force_n: f64 = 0.0;
    for &t in &gtimes {
        let st = motion.state_at(t)?;
        peak_force_n = peak_force_n.max(st.force_n);
        grf.push(GrfSample {
            force_n: [st.shear_n[0], st.force_n, st.shear_n[1]],
            cop_xz: st.cop_xz,
        });
    }
    Ok((gtimes, grf, peak_force_n))
}

/// Cell pressures (Pa) of placed pads: each cell is the mean of 2 x 2 point
/// samples at its quarter points (plate in the default pose: row axis lab x,
/// column axis lab z, surface at y = 0, docs/conventions.md).
fn rasterise(pads: &[sole::PlacedPad], grid: &PressureGrid, out: &mut [f64]) {
    out.iter_mut().for_each(|v| *v = 0.0);
    let (rp, cp) = (grid.row_pitch_m, grid.col_pitch_m);
    for pad in pads {
        if pad.bottom(0.0) >= 0.0 {
            continue;
        }
        let [ex, ez] = pad.half_extent_xz();
        let r0 = ((pad.centre.x - ex) / rp).floor().max(0.0) as usize;
        let r1 = (((pad.centre.x + ex) / rp).ceil().max(0.0) as usize).min(grid.rows);
        let c0 = ((pad.centre.z - ez) / cp).floor().max(0.0) as usize;
        let c1 = (((pad.centre.z + ez) / cp).ceil().max(0.0) as usize).min(grid.cols);
        for r in r0..r1 {
            for c in c0..c1 {
                let mut sum = 0.0;
                for (fx, fz) in [(0.25, 0.25), (0.25, 0.75), (0.75, 0.25), (0.75, 0.75)] {
                    sum += pad.penetration((r as f64 + fx) * rp, (c as f64 + fz) * cp, 0.0);
                }
                if let Some(v) = out.get_mut(r * grid.cols + c) {
                    *v += pad.stiffness * sum / 4.0;
                }
            }
        }
    }
}

/// The `metadata.json` of a trial (docs/conventions.md "Upload metadata").
pub fn metadata_json(opts: &SynthOptions) -> serde_json::Value {
    serde_json::json!({
        "side": match opts.subject.side { Side::L => "L", Side::R => "R" },
        "condition": "barefoot",
        "marker_set": "pige",
        "plate_pose": {"origin": [0.0, 0.0, 0.0], "row_axis": [1.0, 0.0, 0.0], "col_axis": [0.0, 0.0, 1.0]},
        "pressure_start_s": opts.pressure_start_s,
    })
}

/// The `metadata.json` of a static trial: [`metadata_json`] with
/// `"kind": "static"` and `"marker_set": "mo"` (docs/conventions.md "Upload metadata").
pub fn static_metadata_json(opts: &SynthOptions) -> serde_json::Value {
    let mut m = metadata_json(opts);
    if let Some(o) = m.as_object_mut() {
        o.insert("kind".into(), "static".into());
        o.insert("marker_set".into(), "mo".into());
    }
    m
}

/// The true motion as an OpenSim table (degrees for rotations, metres for translations).
pub fn truth_mot(data: &SynthData) -> MotTable {
    let mut rows = Vec::with_capacity(data.truth_q.len() * 14);
    for q in &data.truth_q {
        for c in FootCoord::ALL {
            let v = q.get(c.index()).copied().unwrap_or(0.0);
            rows.push(match c.kind() {
                crate::model::AxisKind::Rotation => v.to_degrees(),
                crate::model::AxisKind::Translation => v,
            });
        }
    }
    MotTable {
        name: "synthetic_truth".into(),
        column_names: FootCoord::ALL
            .iter()
            .map(|c| c.name().to_string())
            .collect(),
        times_s: data.markers.times_s.clone(),
        rows,
        in_degrees: true,
    }
}

/// The GRF as an OpenSim table (`ground_force_v*`, `ground_force_p*`,
/// `ground_torque_*`): the sole's vertical force with the shear of
/// [`gait`] (step 5 there), COP on the plate surface, no free moment (our
/// choice: the twisting moment about the vertical is small in walking and
/// is left out).
pub fn grf_mot(data: &SynthData) -> MotTable {
    let cols = [
        "ground_force_vx",
        "ground_force_vy",
        "ground_force_vz",
        "ground_force_px",
        "ground_force_py",
        "ground_force_pz",
        "ground_torque_x",
        "ground_torque_y",
        "ground_torque_z",
    ];
    let mut rows = Vec::with_capacity(data.grf.len() * cols.len());
    for g in &data.grf {
        let [x, z] = g.cop_xz.unwrap_or([0.0, 0.0]);
        let [fx, fy, fz] = g.force_n;
        rows.extend_from_slice(&[fx, fy, fz, x, 0.0, z, 0.0, 0.0, 0.0]);
    }
    MotTable {
        name: "synthetic_grf".into(),
        column_names: cols.iter().map(|s| s.to_string()).collect(),
        times_s: data.grf_times_s.clone(),
        rows,
        in_degrees: false,
    }
}

/// The files of a trial (module docs; [`FILES`]), named, in memory: the
/// footscan APD, the TRC in mm, the GRF and truth `.mot` tables, the
/// metadata and the truth as JSON. `crate::trial_folder` writes them.
pub fn render_files(
    data: &SynthData,
    metadata: &serde_json::Value,
) -> Result<Vec<(&'static str, Vec<u8>)>, SynthError> {
    let mut pressure = Vec::new();
    write_footscan_apd(&data.pressure, &mut pressure)?;
    let mut markers = Vec::new();
    write_trc(&data.markers, TrcUnits::Mm, &mut markers);
    let mut grf = Vec::new();
    write_mot(&grf_mot(data), &mut grf);
    let mut truth_table = Vec::new();
    write_mot(&truth_mot(data), &mut truth_table);
    let meta = serde_json::to_vec_pretty(metadata).unwrap_or_default();
    let truth = serde_json::to_vec_pretty(&data.truth).map_err(|e| SynthError::Encode {
        what: "truth.json",
        message: e.to_string(),
    })?;
    Ok(vec![
        ("pressure.apd", pressure),
        ("markers.trc", markers),
        ("grf.mot", grf),
        ("truth.mot", truth_table),
        ("metadata.json", meta),
        ("truth.json", truth),
    ])
}

/// File names of a trial's [`render_files`], in their order.
pub const FILES: [&str; 6] = [
    "pressure.apd",
    "markers.trc",
    "grf.mot",
    "truth.mot",
    "metadata.json",
    "truth.json",
];

/// The options of a cohort's trials: `n_trials` walking trials of one
/// subject drawn from `seed` (side and foot type as given, else drawn),
/// markers at `marker_rate_hz` (None: the default 200 Hz of
/// [`SynthOptions::with_subject`]), and the same subject's static standing
/// trial (seed `seed`, drawn from its own stream, so the walking trials do
/// not depend on whether it is written).
pub fn cohort_options(
    seed: u64,
    n_trials: usize,
    side: Option<Side>,
    foot: Option<FootType>,
    marker_rate_hz: Option<f64>,
) -> Result<(Vec<SynthOptions>, SynthOptions), SynthError> {
    if n_trials == 0 || n_trials > 10_000 {
        return Err(SynthError::InvalidOption {
            what: "trials".into(),
            value: n_trials.to_string(),
        });
    }
    let mut rng = StdRng::seed_from_u64(subject_seed(seed));
    let subject = draw_subject(&mut rng, side, foot);
    let with_rate = |mut opts: SynthOptions| {
        if let Some(r) = marker_rate_hz {
            opts.marker_rate_hz = r;
        }
        opts
    };
    let walking = (0..n_trials)
        .map(|i| with_rate(SynthOptions::with_subject(trial_seed(seed, i), subject.clone())))
        .collect();
    Ok((walking, with_rate(SynthOptions::with_subject(seed, subject))))
}
