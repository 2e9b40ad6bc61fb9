//! Accuracy benchmark on synthetic truth (issue 5 "Done means"; docs/method.md
//! 5): trials from [`crate::synth`] (the generator's own sole and its
//! realistic noise, fixed seeds) estimated with every marker set, compared
//! per foot coordinate against the truth and against the AMP estimate, and
//! OpenSim 4.6 inverse kinematics with all 16 markers (the MO approach) on
//! the same trials as a column beside them ([`opensim_ik`]).
//!
//! Metrics, per coordinate, on curves time-normalised to 101 points of
//! stance ([`crate::outcomes::normalise`]), between the mean curve over
//! trials of an estimate (`a`) and of the reference (`b`, SD over the
//! reference's trials):
//! - withinstd: share of the 101 points where mean a lies in mean b +- 1 SD, %;
//! - mean: mean over stance of |mean a - mean b|, deg;
//! - peak: |max mean a - max mean b| (the thesis' table 5.1), deg;
//! - peak_max: max over stance of |mean a - mean b|, deg;
//! - rms: mean over trials of each trial's RMS of a - b over stance, deg.
//!
//! The model: the truth comes from the built-in model (mirrored for left
//! feet); the estimates and OpenSim use the pipeline's default model, the
//! same built-in model (no scaling error is measured here).

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::estimator::{estimate_trial, EstimateOptions, RecordingSetup, TrialInput, TrialKinematics};
use crate::estimator::MarkerSet;
use crate::model::{FootCoord, Model};
use crate::outcomes::normalise;
use crate::recording::{ForcePlateSeries, ForceRecording};
use crate::synth::{generate, metadata_json, SynthData, SynthOptions};
use crate::upload_metadata::parse_metadata;

/// Goal of issue 5 for PiGe: mean difference, deg.
pub const GOAL_MEAN_DEG: f64 = 3.0;
/// Goal: peak difference, deg.
pub const GOAL_PEAK_DEG: f64 = 5.0;
/// Goal: withinstd, %.
pub const GOAL_WITHINSTD_PCT: f64 = 75.0;

/// A synthetic trial ready for [`estimate_trial`].
#[derive(Debug, Clone)]
pub struct SynthInput {
    /// The generated trial (with its truth).
    pub data: SynthData,
    /// Its recording setup, from its metadata parsed as an upload's would be
    /// ([`metadata_json`]).
    pub setup: RecordingSetup,
    /// Its GRF as a force recording (vertical force, COP, no free moment).
    pub forces: ForceRecording,
}

impl SynthInput {
    /// The pipeline's input.
    pub fn input(&self) -> TrialInput<'_> {
        TrialInput {
            pressure: &self.data.pressure,
            markers: &self.data.markers,
            forces: Some(&self.forces),
            setup: &self.setup,
        }
    }
}

/// Generates the trial of `seed` (defaults of [`SynthOptions::from_seed`]).
pub fn synth_input(seed: u64) -> Result<SynthInput, String> {
    let opts = SynthOptions::from_seed(seed, None, None);
    let data = generate(&opts).map_err(|e| e.to_string())?;
    let meta_bytes = serde_json::to_vec(&metadata_json(&opts)).map_err(|e| e.to_string())?;
    let meta = parse_metadata(&meta_bytes).map_err(|e| e.to_string())?;
    let forces = ForceRecording {
        rate_hz: opts.grf_rate_hz,
        times_s: data.grf_times_s.clone(),
        plates: vec![ForcePlateSeries {
            force_n: data.grf.iter().map(|g| g.force_n).collect(),
            cop_m: data
                .grf
                .iter()
                .map(|g| g.cop_xz.map(|[x, z]| [x, 0.0, z]))
                .collect(),
            free_moment_nm: vec![0.0; data.grf.len()],
        }],
    };
    Ok(SynthInput { data, setup: crate::analysis::recording_setup(&meta), forces })
}

/// Per foot coordinate ([`FootCoord::FOOT`] order), the estimate's and the
/// truth's values over the stance frames, degrees.
pub fn foot_curves(k: &TrialKinematics, data: &SynthData) -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
    let mut est = vec![Vec::new(); 8];
    let mut truth = vec![Vec::new(); 8];
    for (f, &mk) in k.frames.iter().zip(&k.stance.frames) {
        for (c, coord) in FootCoord::FOOT.iter().enumerate() {
            let j = coord.index();
            est[c].push(f.q.get(j).copied().unwrap_or(f64::NAN).to_degrees());
            truth[c].push(data.truth_q.get(mk).map_or(f64::NAN, |q| q[j]).to_degrees());
        }
    }
    (est, truth)
}

/// The metrics of one estimate against one reference, one coordinate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// withinstd, %.
    pub withinstd_pct: f64,
    /// Mean |mean a - mean b|, deg.
    pub mean_deg: f64,
    /// |max mean a - max mean b|, deg.
    pub peak_deg: f64,
    /// max |mean a - mean b|, deg.
    pub peak_max_deg: f64,
    /// Mean per-trial RMS of a - b, deg.
    pub rms_deg: f64,
}

impl Metrics {
    /// Meets the goal (mean, peak, withinstd).
    pub fn meets_goal(&self) -> bool {
        self.mean_deg <= GOAL_MEAN_DEG
            && self.peak_deg <= GOAL_PEAK_DEG
            && self.withinstd_pct >= GOAL_WITHINSTD_PCT
    }
}

/// Metrics of 101-point curves `a[trial]` against `b[trial]` (same trials).
pub fn metrics(a: &[Vec<f64>], b: &[Vec<f64>]) -> Metrics {
    let n = a.len().min(b.len());
    let pts = crate::outcomes::STANCE_POINTS;
    let mean = |c: &[Vec<f64>], i: usize| c.iter().take(n).map(|v| v[i]).sum::<f64>() / n as f64;
    let mut within = 0usize;
    let (mut sum_abs, mut peak_max) = (0.0, 0.0f64);
    let (mut max_a, mut max_b) = (f64::NEG_INFINITY, f64::NEG_INFINITY);
    for i in 0..pts {
        let (ma, mb) = (mean(a, i), mean(b, i));
        let var =
            b.iter().take(n).map(|v| (v[i] - mb).powi(2)).sum::<f64>() / (n.max(2) - 1) as f64;
        if (ma - mb).abs() <= var.sqrt() {
            within += 1;
        }
        sum_abs += (ma - mb).abs();
        peak_max = peak_max.max((ma - mb).abs());
        max_a = max_a.max(ma);
        max_b = max_b.max(mb);
    }
    let rms = a
        .iter()
        .zip(b)
        .take(n)
        .map(|(x, y)| {
            (x.iter().zip(y).map(|(p, q)| (p - q).powi(2)).sum::<f64>() / pts as f64).sqrt()
        })
        .sum::<f64>()
        / n.max(1) as f64;
    Metrics {
        withinstd_pct: 100.0 * within as f64 / pts as f64,
        mean_deg: sum_abs / pts as f64,
        peak_deg: (max_a - max_b).abs(),
        peak_max_deg: peak_max,
        rms_deg: rms,
    }
}

/// One row of the table: a method (marker set or OpenSim) and a reference.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AccuracyRow {
    /// `mo`, `amp`, `pig`, `pige`, `2m`, `1m` or `opensim_ik_mo`.
    pub method: String,
    /// `truth` or `amp`.
    pub reference: String,
    /// Per foot coordinate name.
    pub per_coordinate: BTreeMap<String, Metrics>,
    /// Trials the method succeeded on.
    pub trials: usize,
}

/// The benchmark's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AccuracyReport {
    /// Seeds of the trials.
    pub seeds: Vec<u64>,
    /// The rows.
    pub rows: Vec<AccuracyRow>,
    /// Failed estimates: (method, seed, error code, message).
    pub failures: Vec<(String, u64, String, String)>,
    /// Non-converged frames / all frames, per marker set.
    pub non_converged: BTreeMap<String, [usize; 2]>,
    /// Mean estimation time per stance, s, per marker set (whole pipeline
    /// of [`estimate_trial`], contact model included).
    pub seconds_per_trial: BTreeMap<String, f64>,
    /// Why OpenSim is absent, if it is.
    pub opensim_note: Option<String>,
}

/// Per foot coordinate, the estimate's and the reference's 101-point curves.
type TrialCurves = (Vec<Vec<f64>>, Vec<Vec<f64>>);

/// Runs the benchmark over `n_trials` synthetic trials with seeds
/// `seed, seed + 1, ...`; `python`: the interpreter with opensim 4.6
/// (None: no OpenSim column).
pub fn accuracy_table(n_trials: usize, seed: u64, python: Option<&Path>) -> AccuracyReport {
    accuracy_table_with_progress(n_trials, seed, python, &AccuracyStudyOptions::default(), &mut |_| {})
}

/// What an accuracy study may vary (`podokin bench accuracy`'s flags, see
/// `cli::accuracy`); the default is the product's estimator on every marker
/// set.
#[derive(Debug, Clone, Default)]
pub struct AccuracyStudyOptions {
    /// Estimate only these marker sets (None: all of [`MarkerSet::ALL`]).
    pub sets: Option<Vec<MarkerSet>>,
    /// Progress lines also give each trial's virtual point clouds, fitted
    /// contact model and per-trial RMS.
    pub verbose: bool,
    /// Give the estimator the generator's own sole: an inverse crime, only
    /// to tell the contact model's share of the error from the rest.
    pub oracle: bool,
    /// The contact build (default: the product's [`crate::estimator::ContactBuildOptions`]).
    pub contact: crate::estimator::ContactBuildOptions,
    /// s_M: balanced per trial (default) or fixed.
    pub marker_scale: crate::estimator::MarkerScale,
}

/// [`accuracy_table`] with `options`, telling `progress` one line per
/// estimate done.
pub fn accuracy_table_with_progress(
    n_trials: usize,
    seed: u64,
    python: Option<&Path>,
    options: &AccuracyStudyOptions,
    progress: &mut dyn FnMut(&str),
) -> AccuracyReport {
    let seeds: Vec<u64> = (0..n_trials as u64).map(|i| seed + i).collect();
    let AccuracyStudyOptions { sets: sets_filter, verbose, oracle, contact: contact_options, marker_scale } = options;
    let (verbose, oracle, marker_scale) = (*verbose, *oracle, *marker_scale);
    let mut failures = Vec::new();
    // curves[method][trial] = (est 8 x 101, truth 8 x 101)
    let mut curves: BTreeMap<String, BTreeMap<u64, TrialCurves>> = BTreeMap::new();
    let mut non_converged = BTreeMap::new();
    let mut seconds: BTreeMap<String, (f64, usize)> = BTreeMap::new();
    let mut opensim_note = python
        .is_none()
        .then(|| "no python with opensim given".to_string());
    for &s in &seeds {
        let trial = match synth_input(s) {
            Ok(t) => t,
            Err(e) => {
                failures.push(("synth".into(), s, "synth".into(), e));
                continue;
            }
        };
        if verbose {
            match crate::estimator::fit_diagnosis(
                &trial.input(),
                &contact_options.virtual_points,
                &[0.0, 0.2, 0.4, 0.6],
            ) {
                Ok(d) => progress(&format!("seed {s} virtual points and fits:\n{d}")),
                Err(e) => progress(&format!("seed {s} fit diagnosis failed: {e}")),
            }
        }
        let mut used_model: Option<(Model, Vec<usize>)> = None;
        for set in MarkerSet::ALL {
            if !sets_filter.as_ref().is_none_or(|f| f.contains(&set)) {
                continue;
            }
            let opts = EstimateOptions {
                model: None,
                marker_set: Some(set),
                contact: contact_options.clone(),
                contact_model: if oracle {
                    generator_sole(&trial).map(|m| (m, 0.0))
                } else {
                    None
                },
                marker_scale,
                calibration: None,
                calibration_prior: Default::default(),
            };
            let t = Instant::now();
            match estimate_trial(&trial.input(), &opts, &mut |_| true) {
                Ok(k) => {
                    let e = seconds.entry(set.name().into()).or_insert((0.0, 0));
                    e.0 += t.elapsed().as_secs_f64();
                    e.1 += 1;
                    let nc = non_converged
                        .entry(set.name().to_string())
                        .or_insert([0, 0]);
                    nc[0] += k.non_converged_frames.len();
                    nc[1] += k.frames.len();
                    let (est, truth) = foot_curves(&k, &trial.data);
                    if verbose {
                        progress(&contact_diagnosis(&k, &est, &truth));
                    }
                    curves.entry(set.name().into()).or_default().insert(
                        s,
                        (
                            est.iter().map(|c| normalise(c)).collect(),
                            truth.iter().map(|c| normalise(c)).collect(),
                        ),
                    );
                    if used_model.is_none() {
                        used_model = Some((
                            crate::estimator::default_model(&trial.input()),
                            k.stance.frames.clone(),
                        ));
                    }
                }
                Err(e) => failures.push((set.name().into(), s, e.code().into(), e.to_string())),
            }
            progress(&format!(
                "seed {s} {}: {:.2} s",
                set.name(),
                t.elapsed().as_secs_f64()
            ));
        }
        if let (Some(py), Some((model, frames))) = (python, used_model.as_ref()) {
            match opensim_ik(py, model, &trial.data.markers, frames) {
                Ok((q, secs)) => {
                    let e = seconds.entry("opensim_ik_mo".into()).or_insert((0.0, 0));
                    e.0 += secs;
                    e.1 += 1;
                    let mut est = vec![Vec::new(); 8];
                    let mut truth = vec![Vec::new(); 8];
                    for (row, &mk) in q.iter().zip(frames) {
                        for (c, coord) in FootCoord::FOOT.iter().enumerate() {
                            let j = coord.index();
                            est[c].push(row.get(j).copied().unwrap_or(f64::NAN).to_degrees());
                            truth[c].push(
                                trial
                                    .data
                                    .truth_q
                                    .get(mk)
                                    .map_or(f64::NAN, |q| q[j])
                                    .to_degrees(),
                            );
                        }
                    }
                    curves.entry("opensim_ik_mo".into()).or_default().insert(
                        s,
                        (
                            est.iter().map(|c| normalise(c)).collect(),
                            truth.iter().map(|c| normalise(c)).collect(),
                        ),
                    );
                }
                Err(e) => {
                    failures.push(("opensim_ik_mo".into(), s, "opensim".into(), e.clone()));
                    opensim_note.get_or_insert(e);
                }
            }
        }
    }
    let rows = accuracy_rows(&curves);
    AccuracyReport {
        seeds,
        rows,
        failures,
        non_converged,
        seconds_per_trial: seconds
            .into_iter()
            .map(|(k, (s, n))| (k, s / n.max(1) as f64))
            .collect(),
        opensim_note,
    }
}

/// The table's rows from each method's curves per trial: every method
/// against the truth, then every other method against AMP (on the trials
/// both have).
fn accuracy_rows(curves: &BTreeMap<String, BTreeMap<u64, TrialCurves>>) -> Vec<AccuracyRow> {
    let mut rows = Vec::new();
    let methods: Vec<String> = MarkerSet::ALL
        .iter()
        .map(|m| m.name().to_string())
        .chain(std::iter::once("opensim_ik_mo".to_string()))
        .collect();
    let amp = curves.get("amp").cloned().unwrap_or_default();
    for reference in ["truth", "amp"] {
        for m in &methods {
            let Some(c) = curves.get(m) else { continue };
            if reference == "amp" && m == "amp" {
                continue;
            }
            // trials where both the method and the reference exist
            let trials: Vec<u64> = c
                .keys()
                .filter(|s| reference == "truth" || amp.contains_key(s))
                .copied()
                .collect();
            if trials.is_empty() {
                continue;
            }
            let mut per_coordinate = BTreeMap::new();
            for (ci, coord) in FootCoord::FOOT.iter().enumerate() {
                let a: Vec<Vec<f64>> = trials.iter().map(|s| c[s].0[ci].clone()).collect();
                let b: Vec<Vec<f64>> = trials
                    .iter()
                    .map(|s| {
                        if reference == "truth" {
                            c[s].1[ci].clone()
                        } else {
                            amp[s].0[ci].clone()
                        }
                    })
                    .collect();
                per_coordinate.insert(coord.name().to_string(), metrics(&a, &b));
            }
            rows.push(AccuracyRow {
                method: m.clone(),
                reference: reference.into(),
                per_coordinate,
                trials: trials.len(),
            });
        }
    }
    rows
}

/// The generator's own sole as a contact model of the trial's side
/// (each pad on its body, axes along the body's, its own stiffness; ground
/// at the plate surface). Diagnosis only: estimating with it is the
/// inverse crime docs/method.md 8 warns of.
pub fn generator_sole(trial: &SynthInput) -> Option<crate::contact::ContactModel> {
    let model = crate::estimator::default_model(&trial.input());
    let pads = trial.data.truth.sole.iter().map(|p| GeneratorPad {
        body: p.body,
        centre_at_neutral_m: p.centre_at_neutral_m,
        semi_axes_m: p.semi_axes_m,
        stiffness_pa_per_m: p.stiffness_pa_per_m,
    });
    sole_of_pads(&model, trial.setup.side, pads)
}

/// One pad of a generator's sole as `truth.json` lists it: its body, its
/// centre in the world at the model's neutral pose (right foot, m), its
/// semi-axes along the body's axes (m) and its stiffness (Pa/m).
#[derive(Debug, Clone, Copy)]
pub struct GeneratorPad<'a> {
    /// Body name.
    pub body: &'a str,
    /// Centre at neutral, world, right foot, m.
    pub centre_at_neutral_m: [f64; 3],
    /// Semi-axes, m.
    pub semi_axes_m: [f64; 3],
    /// Stiffness, Pa/m.
    pub stiffness_pa_per_m: f64,
}

/// [`generator_sole`] from pads (for a generator's sole read back from a
/// trial folder's `truth.json`); `None` when a pad names a body the model
/// lacks. Diagnosis only.
pub fn sole_of_pads<'a>(
    model: &Model,
    side: crate::recording::Side,
    pads: impl Iterator<Item = GeneratorPad<'a>>,
) -> Option<crate::contact::ContactModel> {
    use crate::contact::{BodyIndex, ContactEllipsoid, ContactModel, Region};
    let mut kin = crate::model::KinematicsWorkspace::new(model);
    kin.update(model, &vec![0.0; model.coordinate_count()]).ok()?;
    let mirror = side == crate::recording::Side::L;
    let mut ellipsoids = Vec::new();
    for p in pads {
        let b = model.body_id(p.body)?;
        let mut c = nalgebra::Point3::from(p.centre_at_neutral_m);
        if mirror {
            c.z = -c.z;
        }
        let pose = kin.body_to_world(b).ok()?;
        let region = match p.body {
            "calcaneus" => Region::Calcaneus,
            "toes" => Region::Toes,
            "forefoot" => Region::Forefoot,
            _ => Region::Midfoot,
        };
        ellipsoids.push(ContactEllipsoid {
            region,
            body: BodyIndex(b.0),
            centre_in_body_m: pose.inverse_transform_point(&c).coords,
            axes_in_body: nalgebra::Rotation3::identity(),
            semi_axes_m: nalgebra::Vector3::from(p.semi_axes_m),
            stiffness_pa_per_m: p.stiffness_pa_per_m,
        });
    }
    Some(ContactModel {
        ellipsoids,
        damping_s_per_m: 0.0,
    })
}

/// One estimate's contact model (fit kind, semi-axes, centre, stiffness of
/// each ellipsoid; placement and stiffness-fit figures) and its per-trial
/// RMS error per foot coordinate, deg: the verbose lines of
/// [`accuracy_table_with_progress`].
pub fn contact_diagnosis(k: &TrialKinematics, est: &[Vec<f64>], truth: &[Vec<f64>]) -> String {
    use std::fmt::Write;
    let c = &k.contact_model;
    let mut s = String::new();
    for e in &c.ellipsoids {
        let _ = writeln!(
            s,
            "  {:?}: {:?} on {} points, semi-axes {:.1} {:.1} {:.1} mm, centre in body {:.1} {:.1} {:.1} mm, k {:.2e}{}{}",
            e.region,
            e.fit_kind,
            e.points,
            e.semi_axes_m[0] * 1e3,
            e.semi_axes_m[1] * 1e3,
            e.semi_axes_m[2] * 1e3,
            e.centre_in_body_m[0] * 1e3,
            e.centre_in_body_m[1] * 1e3,
            e.centre_in_body_m[2] * 1e3,
            e.stiffness_pa_per_m,
            if e.stiffness_fitted { "" } else { " (not fitted)" },
            if e.rejected.is_empty() {
                String::new()
            } else {
                format!("; rejected {}", e.rejected.join(", "))
            }
        );
    }
    let _ = write!(
        s,
        "{}  placement cost {:.4} -> {:.4} ({} iterations), ground {:.2} mm, stiffness RMS force error {:.0} N, {} of {} frames not converged\n  per-trial RMS deg:",
        c.refinement.as_ref().map_or(String::new(), |r| format!(
            "  refinement cost {:.4} -> {:.4} ({} iterations), RMS {:.0} Pa, sole plane RMS {:.1} mm\n",
            r.initial_cost,
            r.final_cost,
            r.iterations,
            r.rms_error_pa,
            r.sole_plane_rms_m.map_or(f64::NAN, |v| v * 1e3)
        )),
        c.placement.initial_cost,
        c.placement.final_cost,
        c.placement.iterations,
        c.ground_height_m * 1e3,
        c.stiffness_rms_force_error_n,
        k.non_converged_frames.len(),
        k.frames.len()
    );
    for (ci, coord) in FootCoord::FOOT.iter().enumerate() {
        let (mut ss, mut n) = (0.0, 0usize);
        for (a, b) in est[ci].iter().zip(&truth[ci]) {
            if a.is_finite() && b.is_finite() {
                ss += (a - b).powi(2);
                n += 1;
            }
        }
        let _ = write!(s, " {} {:.1}", coord.name(), (ss / n.max(1) as f64).sqrt());
    }
    s
}

impl std::fmt::Display for AccuracyReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "Accuracy on {} synthetic trials (seeds {}..={}); per foot coordinate: withinstd %, mean |diff| deg, peak |max a - max b| deg, max over stance |a - b| deg, per-trial RMS deg. Goal (PiGe vs truth): mean <= {GOAL_MEAN_DEG}, peak <= {GOAL_PEAK_DEG}, withinstd >= {GOAL_WITHINSTD_PCT}; * = goal not met.",
            self.seeds.len(),
            self.seeds.first().copied().unwrap_or(0),
            self.seeds.last().copied().unwrap_or(0)
        )?;
        for reference in ["truth", "amp"] {
            writeln!(f)?;
            writeln!(f, "### Against {reference}")?;
            writeln!(f)?;
            write!(f, "| method | trials |")?;
            for c in FootCoord::FOOT {
                write!(f, " {} |", c.name())?;
            }
            writeln!(f)?;
            write!(f, "|---|---|")?;
            for _ in FootCoord::FOOT {
                write!(f, "---|")?;
            }
            writeln!(f)?;
            for r in self.rows.iter().filter(|r| r.reference == reference) {
                write!(f, "| {} | {} |", r.method, r.trials)?;
                for c in FootCoord::FOOT {
                    match r.per_coordinate.get(c.name()) {
                        Some(m) => write!(
                            f,
                            " {:.0}/{:.1}/{:.1}/{:.1}/{:.1}{} |",
                            m.withinstd_pct,
                            m.mean_deg,
                            m.peak_deg,
                            m.peak_max_deg,
                            m.rms_deg,
                            if m.meets_goal() { "" } else { "*" }
                        )?,
                        None => write!(f, " - |")?,
                    }
                }
                writeln!(f)?;
            }
        }
        writeln!(f)?;
        writeln!(f, "Cells: withinstd/mean/peak/peak_max/rms.")?;
        writeln!(f)?;
        for (m, s) in &self.seconds_per_trial {
            let nc = self.non_converged.get(m);
            writeln!(
                f,
                "- {m}: {s:.3} s per trial{}",
                nc.map(|[a, b]| format!(", {a} of {b} frames not converged"))
                    .unwrap_or_default()
            )?;
        }
        if let Some(n) = &self.opensim_note {
            writeln!(f, "- OpenSim: {n}")?;
        }
        for (m, s, code, msg) in &self.failures {
            writeln!(f, "- failed: {m} seed {s}: {code}: {msg}")?;
        }
        Ok(())
    }
}

/// OpenSim 4.6 InverseKinematicsTool with all markers of `model` present
/// in `markers` (weight 1 each, the MO approach) over the marker frames
/// `frames`, through `tests/python/opensim_ik.py` run by `python`. Returns
/// q per frame (model order, rad / m) and OpenSim's IK wall time, s.
pub fn opensim_ik(
    python: &Path,
    model: &Model,
    markers: &crate::recording::MarkerTrajectories,
    frames: &[usize],
) -> Result<(Vec<Vec<f64>>, f64), String> {
    let dir = std::env::temp_dir().join(format!(
        "podokin-ik-{}-{}",
        std::process::id(),
        NEXT_DIR.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
    ));
    std::fs::create_dir_all(&dir).map_err(|e| e.to_string())?;
    let result = (|| {
        std::fs::write(dir.join("model.osim"), crate::model::export_osim(model))
            .map_err(|e| e.to_string())?;
        let n = markers.names.len();
        let sub = crate::recording::MarkerTrajectories {
            names: markers.names.clone(),
            rate_hz: markers.rate_hz,
            times_s: frames
                .iter()
                .filter_map(|&k| markers.times_s.get(k).copied())
                .collect(),
            positions_m: frames
                .iter()
                .flat_map(|&k| {
                    markers
                        .positions_m
                        .get(k * n..(k + 1) * n)
                        .unwrap_or(&[])
                        .iter()
                        .copied()
                })
                .collect(),
        };
        let mut trc = Vec::new();
        crate::formats::write_trc(&sub, crate::formats::TrcUnits::Mm, &mut trc);
        std::fs::write(dir.join("markers.trc"), trc).map_err(|e| e.to_string())?;
        let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/python/opensim_ik.py");
        let out = std::process::Command::new(python)
            .arg(script)
            .arg(&dir)
            .current_dir(&dir) // OpenSim writes opensim.log into the working directory
            .output()
            .map_err(|e| format!("cannot run {}: {e}", python.display()))?;
        if !out.status.success() {
            return Err(format!(
                "opensim_ik.py failed: {}",
                String::from_utf8_lossy(&out.stderr)
                    .lines()
                    .last()
                    .unwrap_or("")
            ));
        }
        // OpenSim may log to stdout: the result is the last JSON line
        let stdout = String::from_utf8_lossy(&out.stdout);
        let line = stdout
            .lines()
            .rev()
            .find(|l| l.starts_with('{'))
            .ok_or("opensim_ik.py printed no JSON")?;
        let v: serde_json::Value =
            serde_json::from_str(line).map_err(|e| format!("opensim_ik.py output: {e}"))?;
        let names: Vec<String> =
            serde_json::from_value(v["coordinates"].clone()).map_err(|e| e.to_string())?;
        let rows: Vec<Vec<f64>> =
            serde_json::from_value(v["q"].clone()).map_err(|e| e.to_string())?;
        let secs = v["seconds"].as_f64().unwrap_or(f64::NAN);
        // reorder to the model's coordinates
        let idx: Vec<Option<usize>> = model
            .coordinates()
            .iter()
            .map(|c| names.iter().position(|n| *n == c.name))
            .collect();
        let q = rows
            .iter()
            .map(|r| {
                idx.iter()
                    .map(|i| i.and_then(|i| r.get(i).copied()).unwrap_or(f64::NAN))
                    .collect()
            })
            .collect();
        Ok((q, secs))
    })();
    let _ = std::fs::remove_dir_all(&dir);
    result
}

static NEXT_DIR: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

/// Speed figures: [`crate::estimator::bench::synthetic_stance_benchmark`] (120 frames,
/// 64 x 64 plate) and OpenSim IK on the same frames, markers and model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpeedReport {
    /// The estimator's figures.
    pub estimator: crate::estimator::bench::StanceBenchmark,
    /// OpenSim IK time on the same frames, s (None: not run, see note).
    pub opensim_seconds: Option<f64>,
    /// OpenSim time / estimator time.
    pub ratio: Option<f64>,
    /// Why OpenSim is absent.
    pub note: Option<String>,
    /// The whole pipeline on a synthetic trial, per stage.
    pub pipeline: PipelineBenchmark,
}

/// Seed of the synthetic trial the whole-pipeline benchmark times (the
/// first seed of the accuracy table).
pub const PIPELINE_BENCH_SEED: u64 = 1000;
/// Marker set of the whole-pipeline benchmark.
pub const PIPELINE_BENCH_SET: MarkerSet = MarkerSet::Pige;

/// Whole-pipeline figures: [`estimate_trial`] on one synthetic trial (64 x
/// 64 plate, 200 Hz markers), stage by stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PipelineBenchmark {
    /// Seed of the trial ([`synth_input`]).
    pub seed: u64,
    /// Marker set.
    pub marker_set: MarkerSet,
    /// Marker frames of stance estimated.
    pub frames: usize,
    /// Plate cells.
    pub plate_cells: usize,
    /// Wall time per stage, s.
    pub stages: crate::estimator::StageTimes,
    /// Wall time of the whole call, s.
    pub seconds: f64,
    /// On-CPU time of the calling thread over the call, s (Linux
    /// `/proc/thread-self/schedstat`; None elsewhere). On a loaded machine
    /// this, not the wall time, is the figure to compare.
    pub cpu_seconds: Option<f64>,
    /// Frames that did not converge.
    pub non_converged_frames: usize,
    /// Mean solver iterations per stance frame.
    pub mean_iterations: f64,
    /// Largest solver iterations of a stance frame.
    pub max_iterations: usize,
}

/// On-CPU time of the calling thread, s (Linux only).
fn thread_cpu_seconds() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: f64 = s.split_whitespace().next()?.parse().ok()?;
    Some(ns * 1e-9)
}

/// Times [`estimate_trial`] on the synthetic trial of `seed` with `set`
/// (best of `repeats` runs by CPU time, else by wall time; data
/// generation excluded).
pub fn pipeline_benchmark(
    seed: u64,
    set: MarkerSet,
    repeats: usize,
) -> Result<PipelineBenchmark, String> {
    let trial = synth_input(seed)?;
    let opts = EstimateOptions {
        model: None,
        marker_set: Some(set),
        ..EstimateOptions::default()
    };
    let mut best: Option<PipelineBenchmark> = None;
    for _ in 0..repeats.max(1) {
        let mut stages = crate::estimator::StageTimes::default();
        let cpu0 = thread_cpu_seconds();
        let t = Instant::now();
        let k =
            crate::estimator::estimate_trial_timed(&trial.input(), &opts, &mut |_| true, &mut stages)
                .map_err(|e| e.to_string())?;
        let seconds = t.elapsed().as_secs_f64();
        let cpu_seconds = cpu0.and_then(|c0| thread_cpu_seconds().map(|c1| c1 - c0));
        let run = PipelineBenchmark {
            seed,
            marker_set: set,
            frames: k.frames.len(),
            plate_cells: trial.data.pressure.grid.cell_count(),
            stages,
            seconds,
            cpu_seconds,
            non_converged_frames: k.non_converged_frames.len(),
            mean_iterations: k.frames.iter().map(|f| f.iterations as f64).sum::<f64>()
                / k.frames.len().max(1) as f64,
            max_iterations: k.frames.iter().map(|f| f.iterations).max().unwrap_or(0),
        };
        let key = |b: &PipelineBenchmark| b.cpu_seconds.unwrap_or(b.seconds);
        if best.as_ref().is_none_or(|b| key(&run) < key(b)) {
            best = Some(run);
        }
    }
    best.ok_or_else(|| "no run".to_string())
}

impl std::fmt::Display for PipelineBenchmark {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let s = &self.stages;
        writeln!(
            f,
            "whole pipeline (estimate_trial, synthetic seed {}, {}, {} frames, {} cells): {:.3} s wall{}; target < 0.5 s",
            self.seed,
            self.marker_set.name(),
            self.frames,
            self.plate_cells,
            self.seconds,
            self.cpu_seconds
                .map(|c| format!(", {c:.3} s on-CPU"))
                .unwrap_or_default(),
        )?;
        writeln!(
            f,
            "  stages (wall, s): analysis {:.3}, observations {:.3}, virtual points {:.3}, quadric fits {:.3}, placement {:.3}, stiffness {:.3}, stance {:.3} ({:.2} ms per frame), outcomes {:.3}; {:.1} iterations per frame (max {}), {} frames not converged",
            s.analysis_s,
            s.observations_s,
            s.virtual_points_s,
            s.quadric_fits_s,
            s.placement_s,
            s.stiffness_s,
            s.stance_s,
            1e3 * s.stance_s / self.frames.max(1) as f64,
            s.outcomes_s,
            self.mean_iterations,
            self.max_iterations,
            self.non_converged_frames
        )
    }
}

/// Runs the speed benchmark (`frames` marker frames).
pub fn speed_benchmark(frames: usize, python: Option<&Path>) -> Result<SpeedReport, String> {
    let pipeline = pipeline_benchmark(PIPELINE_BENCH_SEED, PIPELINE_BENCH_SET, 3)?;
    let (b, model, markers) =
        crate::estimator::bench::synthetic_stance_benchmark_with_data(frames).map_err(|e| e.to_string())?;
    let (opensim_seconds, note) = match python {
        None => (None, Some("no python with opensim given".to_string())),
        Some(py) => {
            let all: Vec<usize> = (0..markers.frame_count()).collect();
            match opensim_ik(py, &model, &markers, &all) {
                Ok((_, s)) => (Some(s), None),
                Err(e) => (None, Some(e)),
            }
        }
    };
    Ok(SpeedReport {
        pipeline,
        ratio: opensim_seconds.map(|s| s / b.seconds),
        estimator: b,
        opensim_seconds,
        note,
    })
}

impl std::fmt::Display for SpeedReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let b = &self.estimator;
        writeln!(
            f,
            "estimator: {} frames, {} cells: {:.3} s per stance ({:.2} ms per frame, {:.1} iterations per frame, {} converged; target < 0.5 s)",
            b.frames,
            b.plate_cells,
            b.seconds,
            1e3 * b.seconds_per_frame,
            b.mean_iterations,
            b.converged_frames
        )?;
        write!(f, "{}", self.pipeline)?;
        match (self.opensim_seconds, self.ratio) {
            (Some(s), Some(r)) => writeln!(
                f,
                "OpenSim 4.6 InverseKinematicsTool (16 markers, same frames and model): {s:.3} s; OpenSim / podokin = {r:.2}"
            ),
            _ => writeln!(
                f,
                "OpenSim: not run ({})",
                self.note.as_deref().unwrap_or("unknown")
            ),
        }
    }
}
