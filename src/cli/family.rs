//! `podokin bench family`: the accuracy table of a family of trial
//! directories written by a generator (the independent one in
//! `tests/python/indep/`, or `podokin synth --static`), calibrated and
//! uncalibrated, every marker set asked for, with OpenSim IK on all markers
//! (`ik_all.mot` beside each trial) as a column.
//!
//! A family directory holds `subject_<id>/` folders (or one subject's
//! folder itself), each with `static/` (the static trial) and walking
//! trials (`walk_*` or `trial_*`), each holding `pressure.apd`,
//! `markers.trc`, `metadata.json`, `truth.mot` and optionally `grf.mot` and
//! `ik_all.mot`. Per walking trial and method, the estimate's foot
//! coordinates are compared with `truth.mot` at the estimate's marker
//! frames (matched by time); the metrics are those of
//! [`crate::accuracy::metrics`] (docs/method.md 5), plus the RMS
//! error pooled over every frame of every trial (the figure the goal
//! compares with OpenSim IK's) and the share of loaded frames covered.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Args;
use serde::Serialize;

use crate::accuracy::{metrics, Metrics};
use crate::estimator::{
    calibrate_sole, estimate_trial, CalibrateOptions, Calibration, EstimateOptions, MarkerSet,
    TrialInput, TrialKinematics,
};
use crate::formats::MotTable;
use crate::model::FootCoord;
use crate::outcomes::normalise;
use crate::recording::{ForceRecording, MarkerTrajectories, PressureRecording};
use crate::upload_metadata::TrialMetadata;

/// `bench family` flags.
#[derive(Debug, Clone, Args)]
pub struct FamilyArgs {
    /// The family's directory (subject_* folders) or one subject's folder.
    #[arg(long)]
    pub dir: PathBuf,
    /// Only these subjects (the numbers after `subject_`), comma-separated.
    #[arg(long)]
    pub subjects: Option<String>,
    /// Marker sets, comma-separated (default pige,amp,mo).
    #[arg(long, default_value = "pige,amp,mo")]
    pub sets: String,
    /// Skip the uncalibrated estimates.
    #[arg(long)]
    pub calibrated_only: bool,
    /// Write the report as JSON here too.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Calibrated estimates: refine the calibrated sole on each walking
    /// trial under its prior ([`crate::estimator::CalibrationPrior`]).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pub cal_refine: bool,
    /// Refine the calibrated sole at marker-only poses.
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pub cal_marker_poses: bool,
    /// Centre the prior on the static trial's standing pose.
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pub cal_standing_prior: bool,
    /// Fit each calibrated pad's self-similar scale on the walking trial.
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pub cal_fit_scale: bool,
    /// The prior's centre spread of a well-seen pad, mm.
    #[arg(long)]
    pub cal_centre_sd_mm: Option<f64>,
    /// The prior's ln semi-axis spread.
    #[arg(long)]
    pub cal_axis_sd: Option<f64>,
    /// The prior's ln stiffness spread.
    #[arg(long)]
    pub cal_k_sd: Option<f64>,
    /// The static-force share above which a pad counts as well seen.
    #[arg(long)]
    pub cal_well_seen: Option<f64>,
    /// The static refinement's ln semi-axis spread (0: free).
    #[arg(long, default_value_t = crate::estimator::pipeline::calibrate::DEFAULT_STATIC_AXIS_SD)]
    pub static_axis_sd: f64,
    /// A python with OpenSim 4.6: trials without `ik_all.mot` get OpenSim
    /// IK on all markers computed here (default: none, column only where
    /// the files hold it).
    #[arg(long)]
    pub python: Option<PathBuf>,
    /// Calibrate from the subject's first walking trial (all its markers)
    /// instead of the static trial.
    #[arg(long)]
    pub cal_walking: bool,
    /// Diagnosis only (an inverse crime): replace each calibration's sole
    /// with the generator's own, read from the static trial's `truth.json`
    /// (`podokin synth` folders), ground at the plate surface.
    #[arg(long)]
    pub cal_oracle: bool,
    /// Study: scale every calibrated pad self-similarly by this factor at
    /// the static pose ([`crate::contact::ContactEllipsoid::scaled_self_similar`]).
    #[arg(long)]
    pub cal_scale: Option<f64>,
}

impl FamilyArgs {
    /// The flags' defaults for `dir` (as `bench family --dir DIR` parses
    /// them), for callers that set a few fields after.
    pub fn defaults_for(dir: &Path) -> FamilyArgs {
        use clap::{Args, FromArgMatches};
        let cmd = FamilyArgs::augment_args(clap::Command::new("family"));
        let dir = dir.as_os_str().to_owned();
        let m = cmd
            .try_get_matches_from([std::ffi::OsString::from("family"), "--dir".into(), dir])
            .expect("the family flags parse with --dir alone");
        FamilyArgs::from_arg_matches(&m).expect("the family flags parse with --dir alone")
    }

    fn calibration_prior(&self) -> crate::estimator::CalibrationPrior {
        let d = crate::estimator::CalibrationPrior::default();
        crate::estimator::CalibrationPrior {
            refine: self.cal_refine,
            marker_poses: self.cal_marker_poses,
            fit_scale: self.cal_fit_scale,
            standing_prior: self.cal_standing_prior,
            centre_sd_m: self.cal_centre_sd_mm.map_or(d.centre_sd_m, |v| v * 1e-3),
            log_axis_sd: self.cal_axis_sd.unwrap_or(d.log_axis_sd),
            log_stiffness_sd: self.cal_k_sd.unwrap_or(d.log_stiffness_sd),
            well_seen_share: self.cal_well_seen.unwrap_or(d.well_seen_share),
            ..d
        }
    }
}

/// One trial read from its directory.
pub(crate) struct WalkingTrial {
    pub(crate) name: String,
    pub(crate) pressure: PressureRecording,
    pub(crate) markers: MarkerTrajectories,
    pub(crate) forces: Option<ForceRecording>,
    pub(crate) meta: TrialMetadata,
    pub(crate) setup: crate::estimator::RecordingSetup,
    pub(crate) truth: MotTable,
    pub(crate) ik_all: Option<MotTable>,
}

impl WalkingTrial {
    pub(crate) fn input(&self) -> TrialInput<'_> {
        TrialInput {
            pressure: &self.pressure,
            markers: &self.markers,
            forces: self.forces.as_ref(),
            setup: &self.setup,
        }
    }
}

fn read(p: &Path) -> Result<Vec<u8>, String> {
    std::fs::read(p).map_err(|e| format!("{}: {e}", p.display()))
}

/// Reads a trial directory (`grf.mot` and `ik_all.mot` optional).
pub(crate) fn read_trial(dir: &Path) -> Result<WalkingTrial, String> {
    let err = |f: &str, e: &dyn std::fmt::Display| format!("{}/{f}: {e}", dir.display());
    let meta = crate::upload_metadata::parse_metadata(&read(&dir.join("metadata.json"))?)
        .map_err(|e| err("metadata.json", &e))?;
    let pressure = crate::formats::read_pressure(&read(&dir.join("pressure.apd"))?, None)
        .map_err(|e| err("pressure.apd", &e))?
        .recording;
    let markers = crate::formats::read_markers(&read(&dir.join("markers.trc"))?, None)
        .map_err(|e| err("markers.trc", &e))?
        .trajectories;
    let forces = match std::fs::read(dir.join("grf.mot")) {
        Ok(b) => Some(crate::formats::read_forces(&b, None).map_err(|e| err("grf.mot", &e))?.forces),
        Err(_) => None,
    };
    let truth = crate::formats::read_mot(&read(&dir.join("truth.mot"))?)
        .map_err(|e| err("truth.mot", &e))?;
    let ik_all = match std::fs::read(dir.join("ik_all.mot")) {
        Ok(b) => Some(crate::formats::read_mot(&b).map_err(|e| err("ik_all.mot", &e))?),
        Err(_) => None,
    };
    Ok(WalkingTrial {
        name: dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
        pressure,
        markers,
        forces,
        setup: crate::analysis::recording_setup(&meta),
        meta,
        truth,
        ik_all,
    })
}

/// One line per ellipsoid: region, body, centre in the body (mm), semi-axes
/// (mm), its axes' rotation from the body's (deg), stiffness (MPa/m).
fn sole_lines(c: &crate::contact::ContactModel) -> String {
    c.ellipsoids
        .iter()
        .map(|e| {
            let (r, p, y) = e.axes_in_body.euler_angles();
            format!(
                "  {:?} body {} centre [{:.1} {:.1} {:.1}] axes [{:.1} {:.1} {:.1}] rot [{:.0} {:.0} {:.0}] k {:.1}",
                e.region,
                e.body.0,
                e.centre_in_body_m.x * 1e3,
                e.centre_in_body_m.y * 1e3,
                e.centre_in_body_m.z * 1e3,
                e.semi_axes_m.x * 1e3,
                e.semi_axes_m.y * 1e3,
                e.semi_axes_m.z * 1e3,
                r.to_degrees(),
                p.to_degrees(),
                y.to_degrees(),
                e.stiffness_pa_per_m * 1e-6
            )
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// `--cal-scale`: every pad of `c` scaled by `f` at the static mean pose.
fn scale_calibration(mut c: Calibration, st: &WalkingTrial, f: f64) -> Result<Calibration, String> {
    let model = crate::estimator::default_model(&st.input());
    let mut kin = crate::model::KinematicsWorkspace::new(&model);
    kin.update(&model, &c.summary.mean_pose).map_err(|e| e.to_string())?;
    let level = nalgebra::Vector3::from(st.setup.plate_pose.origin).dot(&crate::contact::plate::LAB_UP)
        + c.ground_height_m;
    for e in &mut c.contact.ellipsoids {
        let anchor = e.standing_anchor(&kin.body_poses()[e.body.0], level);
        *e = e.scaled_self_similar(&anchor, f);
    }
    Ok(c)
}

/// `--cal-oracle`: the calibration with the generator's own sole from
/// `dir/truth.json` (every pad counted well seen, ground at the plate).
fn with_generator_sole(mut c: Calibration, dir: &Path, st: &WalkingTrial) -> Result<Calibration, String> {
    let truth: serde_json::Value = serde_json::from_slice(&read(&dir.join("truth.json"))?)
        .map_err(|e| format!("{}/truth.json: {e}", dir.display()))?;
    let pads = truth["sole"].as_array().ok_or("truth.json: no sole")?;
    let arr3 = |v: &serde_json::Value| -> Option<[f64; 3]> {
        let a = v.as_array()?;
        Some([a.first()?.as_f64()?, a.get(1)?.as_f64()?, a.get(2)?.as_f64()?])
    };
    let parsed: Option<Vec<_>> = pads
        .iter()
        .map(|p| {
            Some(crate::accuracy::GeneratorPad {
                body: p["body"].as_str()?,
                centre_at_neutral_m: arr3(&p["centre_at_neutral_m"])?,
                semi_axes_m: arr3(&p["semi_axes_m"])?,
                stiffness_pa_per_m: p["stiffness_pa_per_m"].as_f64()?,
            })
        })
        .collect();
    let parsed = parsed.ok_or("truth.json: a sole pad lacks a field")?;
    let model = crate::estimator::default_model(&st.input());
    c.contact = crate::accuracy::sole_of_pads(&model, st.setup.side, parsed.into_iter())
        .ok_or("truth.json: a pad's body is not in the model")?;
    c.ground_height_m = 0.0;
    c.load_share = Vec::new();
    c.summary.missing_regions.clear();
    Ok(c)
}

/// The foot coordinates of `table` at the row nearest each time, deg
/// (`FootCoord::FOOT` order).
fn foot_rows_at(table: &MotTable, times: &[f64]) -> Result<Vec<Vec<f64>>, String> {
    let cols: Vec<usize> = FootCoord::FOOT
        .iter()
        .map(|c| {
            table
                .column_names
                .iter()
                .position(|n| n == c.name())
                .ok_or_else(|| format!("{}: no column {}", table.name, c.name()))
        })
        .collect::<Result<_, _>>()?;
    let w = table.column_names.len();
    let to_deg = if table.in_degrees { 1.0 } else { 180.0 / std::f64::consts::PI };
    let mut out = vec![Vec::with_capacity(times.len()); 8];
    for &t in times {
        let k = table
            .times_s
            .iter()
            .enumerate()
            .min_by(|a, b| (a.1 - t).abs().total_cmp(&(b.1 - t).abs()))
            .map(|(k, _)| k)
            .ok_or("an empty motion table")?;
        for (c, &j) in cols.iter().enumerate() {
            out[c].push(table.rows[k * w + j] * to_deg);
        }
    }
    Ok(out)
}

/// The estimate's foot coordinates, deg, per coordinate, and their times.
fn estimate_rows(k: &TrialKinematics) -> (Vec<Vec<f64>>, Vec<f64>) {
    let mut out = vec![Vec::with_capacity(k.frames.len()); 8];
    for f in &k.frames {
        for (c, coord) in FootCoord::FOOT.iter().enumerate() {
            out[c].push(f.q.get(coord.index()).copied().unwrap_or(f64::NAN).to_degrees());
        }
    }
    (out, k.frames.iter().map(|f| f.time_s).collect())
}

/// OpenSim IK with all markers on the estimate's frames (the trial's
/// side's built-in model), deg per foot coordinate.
fn opensim_ik_rows(py: &Path, trial: &WalkingTrial, k: &TrialKinematics) -> Result<Vec<Vec<f64>>, String> {
    let model = crate::model::builtin_for_side(trial.meta.side);
    let (q, _) = crate::accuracy::opensim_ik(py, &model, &trial.markers, &k.stance.frames)?;
    let mut out = vec![Vec::with_capacity(q.len()); 8];
    for row in &q {
        for (c, coord) in FootCoord::FOOT.iter().enumerate() {
            out[c].push(row.get(coord.index()).copied().unwrap_or(f64::NAN).to_degrees());
        }
    }
    Ok(out)
}

/// Share of the loaded marker frames (between the first and the last
/// pressure frame above 20 N) that the estimate covers.
fn coverage(trial: &WalkingTrial, k: &TrialKinematics) -> f64 {
    let rec = &trial.pressure;
    let n = rec.grid.cell_count();
    let area = rec.grid.cell_area_m2();
    let loaded: Vec<f64> = (0..rec.frame_count())
        .filter(|&f| rec.frames_pa[f * n..(f + 1) * n].iter().map(|p| p.max(0.0)).sum::<f64>() * area > 20.0)
        .map(|f| rec.times_s[f] + trial.meta.pressure_start_s)
        .collect();
    let (Some(t0), Some(t1)) = (loaded.first(), loaded.last()) else { return 0.0 };
    let inside = trial.markers.times_s.iter().filter(|t| **t >= *t0 && **t <= *t1).count();
    let covered = k.frames.iter().filter(|f| f.time_s >= *t0 && f.time_s <= *t1).count();
    covered as f64 / inside.max(1) as f64
}

/// Per method: per trial, (estimate, truth) per coordinate at the estimate's frames.
type MethodCurves = BTreeMap<String, Vec<(Vec<Vec<f64>>, Vec<Vec<f64>>)>>;

/// One method's row of the report.
#[derive(Debug, Clone, Serialize)]
pub struct FamilyRow {
    /// `pige`, `pige+cal`, ... or `opensim_ik_all`.
    pub method: String,
    /// Trials estimated.
    pub trials: usize,
    /// Per foot coordinate: the metrics of docs/method.md 5 against the truth.
    pub per_coordinate: BTreeMap<String, Metrics>,
    /// Per foot coordinate: RMS error pooled over every frame, deg.
    pub pooled_rms_deg: BTreeMap<String, f64>,
}

/// The report.
#[derive(Debug, Clone, Serialize)]
pub struct FamilyReport {
    /// Subjects (folder names).
    pub subjects: Vec<String>,
    /// The rows.
    pub rows: Vec<FamilyRow>,
    /// Failures: (method, trial, message).
    pub failures: Vec<(String, String, String)>,
    /// Per method, the smallest share of loaded frames covered.
    pub min_coverage: BTreeMap<String, f64>,
    /// Per method, the per-trial pipeline time, s: (median, max).
    pub seconds: BTreeMap<String, (f64, f64)>,
    /// Calibration time per subject, s: (median, max).
    pub calibration_seconds: (f64, f64),
}

fn median_max(mut v: Vec<f64>) -> (f64, f64) {
    match crate::stats::median(&mut v) {
        Some(med) => (med, v[v.len() - 1]),
        None => (f64::NAN, f64::NAN),
    }
}

fn subject_dirs(dir: &Path, only: Option<&str>) -> Result<Vec<PathBuf>, String> {
    if dir.join("static").is_dir() {
        return Ok(vec![dir.to_path_buf()]);
    }
    let wanted: Option<Vec<String>> =
        only.map(|s| s.split(',').map(|x| format!("subject_{}", x.trim())).collect());
    let mut out: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| format!("{}: {e}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir() && p.join("static").is_dir())
        .filter(|p| {
            let name = p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            wanted.as_ref().is_none_or(|w| w.contains(&name))
        })
        .collect();
    out.sort();
    Ok(out)
}

fn walking_dirs(subject: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(subject)
        .into_iter()
        .flatten()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            let n = p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            p.is_dir() && (n.starts_with("walk_") || n.starts_with("trial_"))
        })
        .collect();
    v.sort();
    v
}

/// Runs the table (module docs).
pub fn family_report(a: &FamilyArgs, log: &mut dyn FnMut(&str)) -> Result<FamilyReport, String> {
    let sets: Vec<MarkerSet> = a
        .sets
        .split(',')
        .map(|s| MarkerSet::parse(s.trim()).ok_or_else(|| format!("--sets: unknown set {s}")))
        .collect::<Result<_, _>>()?;
    let mut curves: MethodCurves = BTreeMap::new();
    let mut failures = Vec::new();
    let mut cover: BTreeMap<String, f64> = BTreeMap::new();
    let mut secs: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let mut cal_secs = Vec::new();
    let subjects = subject_dirs(&a.dir, a.subjects.as_deref())?;
    for subject in &subjects {
        let sname = subject.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let walks = walking_dirs(subject);
        let cal_dir = if a.cal_walking { walks.first().cloned().unwrap_or_default() } else { subject.join("static") };
        let calibration: Option<Calibration> = match read_trial(&cal_dir) {
            Ok(st) => {
                let t = Instant::now();
                let opts = CalibrateOptions {
                    estimate: EstimateOptions { marker_set: Some(MarkerSet::Mo), ..EstimateOptions::default() },
                    body_mass_kg: None,
                    from_walking: a.cal_walking,
                    static_axis_sd: Some(a.static_axis_sd).filter(|s| *s > 0.0),
                };
                let r = calibrate_sole(&st.input(), &opts);
                cal_secs.push(t.elapsed().as_secs_f64());
                match r.map_err(|e| format!("{e} ({})", e.code())).and_then(|c| {
                    if a.cal_oracle {
                        log(&format!("{sname} calibrated sole:\n{}", sole_lines(&c.contact)));
                        let o = with_generator_sole(c, &cal_dir, &st)?;
                        log(&format!("{sname} generator sole:\n{}", sole_lines(&o.contact)));
                        Ok(o)
                    } else if let Some(f) = a.cal_scale {
                        scale_calibration(c, &st, f)
                    } else {
                        Ok(c)
                    }
                }) {
                    Ok(c) => {
                        log(&format!(
                            "{sname} calibrated: {} ellipsoids, marker RMS {:.1} mm, pressure RMS {:.0} Pa, force RMS {:.1} N, {:.2} s",
                            c.contact.ellipsoids.len(),
                            c.summary.marker_rms_m * 1e3,
                            c.summary.pressure_rms_pa.unwrap_or(f64::NAN),
                            c.summary.force_rms_n,
                            t.elapsed().as_secs_f64()
                        ));
                        Some(c)
                    }
                    Err(e) => {
                        failures.push(("calibrate".into(), sname.clone(), e));
                        None
                    }
                }
            }
            Err(e) => {
                failures.push(("calibrate".into(), sname.clone(), e));
                None
            }
        };
        for wdir in walks.iter().skip(usize::from(a.cal_walking)).cloned() {
            let trial = match read_trial(&wdir) {
                Ok(t) => t,
                Err(e) => {
                    failures.push(("read".into(), format!("{sname}/{}", wdir.display()), e));
                    continue;
                }
            };
            let tname = format!("{sname}/{}", trial.name);
            for &set in &sets {
                let cals: Vec<Option<&Calibration>> = if a.calibrated_only {
                    vec![calibration.as_ref()]
                } else {
                    vec![None, calibration.as_ref()]
                };
                for (k, cal) in cals.into_iter().enumerate() {
                    if k == 1 && cal.is_none() || a.calibrated_only && cal.is_none() {
                        continue;
                    }
                    let method = format!("{}{}", set.name(), if cal.is_some() { "+cal" } else { "" });
                    let opts = EstimateOptions {
                        marker_set: Some(set),
                        calibration: cal.cloned(),
                        calibration_prior: a.calibration_prior(),
                        ..EstimateOptions::default()
                    };
                    let t = Instant::now();
                    match estimate_trial(&trial.input(), &opts, &mut |_| true) {
                        Ok(kin) => {
                            secs.entry(method.clone()).or_default().push(t.elapsed().as_secs_f64());
                            let c = coverage(&trial, &kin);
                            let e = cover.entry(method.clone()).or_insert(1.0);
                            *e = e.min(c);
                            let (est, times) = estimate_rows(&kin);
                            match foot_rows_at(&trial.truth, &times) {
                                Ok(truth) => curves.entry(method.clone()).or_default().push((est, truth)),
                                Err(e) => failures.push((method.clone(), tname.clone(), e)),
                            }
                            if set == MarkerSet::Mo && cal.is_none() {
                                let ik = match (&trial.ik_all, &a.python) {
                                    (Some(t), _) => foot_rows_at(t, &times),
                                    (None, Some(py)) => opensim_ik_rows(py, &trial, &kin),
                                    (None, None) => Err("no ik_all.mot and no --python".into()),
                                };
                                match (ik, foot_rows_at(&trial.truth, &times)) {
                                    (Ok(i), Ok(tr)) => curves.entry("opensim_ik_all".into()).or_default().push((i, tr)),
                                    (Err(e), _) | (_, Err(e)) => failures.push(("opensim_ik_all".into(), tname.clone(), e)),
                                }
                            }
                        }
                        Err(e) => failures.push((method.clone(), tname.clone(), format!("{e} ({})", e.code()))),
                    }
                }
            }
            log(&format!("{tname} done"));
        }
    }
    let rows = curves
        .iter()
        .map(|(method, trials)| family_row(method, trials))
        .collect();
    Ok(FamilyReport {
        subjects: subjects
            .iter()
            .map(|s| s.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default())
            .collect(),
        rows,
        failures,
        min_coverage: cover,
        seconds: secs.into_iter().map(|(k, v)| (k, median_max(v))).collect(),
        calibration_seconds: median_max(cal_secs),
    })
}

fn family_row(method: &str, trials: &[(Vec<Vec<f64>>, Vec<Vec<f64>>)]) -> FamilyRow {
    let mut per_coordinate = BTreeMap::new();
    let mut pooled_rms_deg = BTreeMap::new();
    for (c, coord) in FootCoord::FOOT.iter().enumerate() {
        let a: Vec<Vec<f64>> = trials.iter().map(|t| normalise(&t.0[c])).collect();
        let b: Vec<Vec<f64>> = trials.iter().map(|t| normalise(&t.1[c])).collect();
        per_coordinate.insert(coord.name().to_string(), metrics(&a, &b));
        let (mut ss, mut n) = (0.0, 0usize);
        for t in trials {
            for (x, y) in t.0[c].iter().zip(&t.1[c]) {
                ss += (x - y).powi(2);
                n += 1;
            }
        }
        pooled_rms_deg.insert(coord.name().to_string(), (ss / n.max(1) as f64).sqrt());
    }
    FamilyRow {
        method: method.to_string(),
        trials: trials.len(),
        per_coordinate,
        pooled_rms_deg,
    }
}

/// The report as Markdown: one table of withinstd / mean / peak / pooled
/// RMS per method and coordinate, the goal cells marked.
pub fn family_markdown(r: &FamilyReport) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let names: Vec<&str> = FootCoord::FOOT.iter().map(|c| c.name()).collect();
    let _ = writeln!(s, "Subjects: {}\n", r.subjects.join(", "));
    let _ = writeln!(s, "withinstd % / mean deg / peak deg / pooled RMS deg (goal: >= 75 / <= 3 / <= 5; * = goal not met)\n");
    let _ = writeln!(s, "| method | trials | {} |", names.join(" | "));
    let _ = writeln!(s, "|---|---|{}", "---|".repeat(names.len()));
    let ik = r.rows.iter().find(|x| x.method == "opensim_ik_all");
    for row in &r.rows {
        let cells: Vec<String> = names
            .iter()
            .map(|n| {
                let m = &row.per_coordinate[*n];
                let rms = row.pooled_rms_deg[*n];
                let ratio = ik.map(|i| rms / i.pooled_rms_deg[*n]);
                format!(
                    "{:.0}/{:.1}/{:.1}/{:.1}{}{}",
                    m.withinstd_pct,
                    m.mean_deg,
                    m.peak_deg,
                    rms,
                    ratio.map(|x| format!(" ({x:.1}x)")).unwrap_or_default(),
                    if m.meets_goal() { "" } else { "*" }
                )
            })
            .collect();
        let _ = writeln!(s, "| {} | {} | {} |", row.method, row.trials, cells.join(" | "));
    }
    let _ = writeln!(s, "\n(x): pooled RMS over OpenSim IK's with all 16 markers on the same trials (goal for pige+cal: <= 1.5x).");
    let _ = writeln!(s, "\nSmallest share of loaded frames covered: {}", r.min_coverage.iter().map(|(k, v)| format!("{k} {:.1} %", v * 100.0)).collect::<Vec<_>>().join(", "));
    let _ = writeln!(s, "Per-trial pipeline time, s (median / max): {}", r.seconds.iter().map(|(k, (m, x))| format!("{k} {m:.2} / {x:.2}")).collect::<Vec<_>>().join(", "));
    let _ = writeln!(s, "Calibration time, s (median / max): {:.2} / {:.2}", r.calibration_seconds.0, r.calibration_seconds.1);
    for (m, t, e) in &r.failures {
        let _ = writeln!(s, "- failed: {m} {t}: {e}");
    }
    s
}

/// `podokin bench family`.
pub fn run_family(a: FamilyArgs) -> Result<(), String> {
    let r = family_report(&a, &mut |line| eprintln!("{line}"))?;
    println!("{}", family_markdown(&r));
    if let Some(p) = &a.json {
        let j = serde_json::to_vec_pretty(&r).map_err(|e| e.to_string())?;
        std::fs::write(p, j).map_err(|e| format!("{}: {e}", p.display()))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_flags_defaults() {
        let a = FamilyArgs::defaults_for(Path::new("/tmp/x"));
        assert_eq!(a.dir, PathBuf::from("/tmp/x"));
        assert_eq!(a.sets, "pige,amp,mo");
        assert!(a.cal_refine && a.cal_marker_poses && a.cal_standing_prior && a.cal_fit_scale);
        assert!(!a.cal_oracle && a.cal_scale.is_none() && !a.cal_walking && !a.calibrated_only);
        assert_eq!(a.static_axis_sd, crate::estimator::pipeline::calibrate::DEFAULT_STATIC_AXIS_SD);
        let p = a.calibration_prior();
        assert_eq!(p, crate::estimator::CalibrationPrior::default());
    }
}
