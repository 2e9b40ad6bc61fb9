//! `podokin study insoles`: the insole study over generated subjects
//! (issue 17 item 3), as a clinic's would run: per subject, `podokin synth`
//! writes a static trial and K walking trials (files: footscan APD, TRC,
//! GRF), the static trial calibrates the subject's sole, every walking
//! trial is estimated from its files (PiGe: 8 markers + pressure + GRF,
//! with the calibration; uncalibrated, and said so, when the static trial
//! cannot calibrate), simulated barefoot and with every insole
//! ([`crate::insoles::run_sweep`]), and the cohort is fitted by
//! [`crate::insoles::study::fit_insole_study`].
//!
//! Output in DIR: `subjects/subject_NN/` (the generated files, and per
//! walking trial `sweep.json`), `study.json` (the run's settings, the
//! subjects and trials with what calibrated them, the per-trial and total
//! run times, and the study), `study.csv` (one row per insole x joint x
//! plane x phase), `mechanism.csv` (per insole x phase: the barefoot
//! forefoot-to-calcaneus deflection and the bushing moment, mean and SD
//! over the trials) and `study.html` (heat maps per joint and plane, and
//! the mechanism table).
//!
//! Resumable: a walking trial whose `sweep.json` exists with the same
//! insoles and controller is not simulated again, so a killed run loses no
//! finished trial.
//!
//! Subject k (0-based) of seed S is `podokin synth --seed 100000 S + k`:
//! seeds no accuracy table of docs/accuracy.md uses.

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Args;
use serde::Serialize;

use super::family::{read_trial, WalkingTrial};
use super::predict::parse_controller;
use crate::estimator::{calibrate_sole, estimate_trial, CalibrateOptions, Calibration, EstimateOptions, MarkerSet};
use crate::insoles::study::{fit_insole_study, mechanism_csv, study_csv, InsoleStudy, StudyTrial, STUDY_MODEL_METHOD, STUDY_PHASES};
use crate::insoles::{parse_insoles, run_sweep, ControllerMode, Insole, Prediction, StanceTrial, SweepResult, JOINTS, PLANES};

/// `study insoles` flags.
#[derive(Debug, Clone, Args)]
pub struct StudyInsolesArgs {
    /// Generated subjects (1-100).
    #[arg(long, default_value_t = 8)]
    pub subjects: usize,
    /// Walking trials per subject (1-50).
    #[arg(long, default_value_t = 3)]
    pub trials: usize,
    /// Seed of the cohort (subject k is synth seed 100000 S + k).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// `thesis-69` or `B:T[,B:T...]` (N m/rad).
    #[arg(long, default_value = "thesis-69")]
    pub insoles: String,
    /// `passive` (k_p 0.01, k_v 0.2) or `adapting` (k_p 100, k_v 20).
    #[arg(long, default_value = "passive")]
    pub controller: String,
    /// Simulation threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
}

/// How one walking trial was done.
#[derive(Debug, Clone, Serialize)]
pub struct StudyTrialRecord {
    /// `subject_NN/trial_NNN`.
    pub trial: String,
    /// `L` or `R`.
    pub side: String,
    /// Whether the estimate used the subject's calibration.
    pub calibrated: bool,
    /// Estimate seconds (0 when resumed).
    pub estimate_s: f64,
    /// Sweep seconds (0 when resumed).
    pub sweep_s: f64,
    /// Taken from an earlier run's `sweep.json`.
    pub resumed: bool,
}

/// study.json.
#[derive(Debug, Clone, Serialize)]
pub struct StudyReport {
    /// The cohort's seed.
    pub seed: u64,
    /// The synth seeds of the subjects.
    pub subject_seeds: Vec<u64>,
    /// `passive` or `adapting`.
    pub controller: ControllerMode,
    /// How the trials were made and estimated.
    pub method: String,
    /// Per subject: calibration warnings or failure.
    pub calibration_notes: Vec<String>,
    /// Per walking trial.
    pub trials: Vec<StudyTrialRecord>,
    /// Whole run, s.
    pub run_time_s: f64,
    /// Simulation threads.
    pub threads: usize,
    /// The fitted study.
    pub study: InsoleStudy,
}

const TRIALS_METHOD: &str = "Subjects from `podokin synth` (src/synth: its walking pattern, sole and noise; not real-shaped \
stances yet, issue 17 item 1), each with a static trial; every walking trial estimated from its files with the PiGe \
marker set (8 markers + pressure + GRF) and the subject's calibration from its static trial, then";

/// A sweep.json from an earlier run, if it matches these insoles and controller.
fn resumed_sweep(path: &Path, insoles: &[Insole], controller: ControllerMode) -> Option<SweepResult> {
    let s: SweepResult = serde_json::from_slice(&std::fs::read(path).ok()?).ok()?;
    let same = s.controller == controller
        && s.insoles.len() == insoles.len()
        && s.insoles.iter().zip(insoles).all(|(o, i)| o.bending == i.bending && o.torsion == i.torsion);
    same.then_some(s)
}

fn calibrate(st: &WalkingTrial) -> Result<Calibration, String> {
    let opts = CalibrateOptions {
        estimate: EstimateOptions { marker_set: Some(MarkerSet::Mo), ..EstimateOptions::default() },
        body_mass_kg: None,
        from_walking: false,
        static_axis_sd: Some(crate::estimator::pipeline::calibrate::DEFAULT_STATIC_AXIS_SD),
    };
    calibrate_sole(&st.input(), &opts).map_err(|e| format!("{e} ({})", e.code()))
}

/// Estimates (PiGe, calibrated when `cal` is given) and simulates one trial.
fn simulate_trial(
    trial: &WalkingTrial,
    cal: Option<&Calibration>,
    insoles: &[Insole],
    controller: ControllerMode,
    threads: usize,
) -> Result<(SweepResult, f64, f64), String> {
    let t = Instant::now();
    let opts = EstimateOptions { marker_set: Some(MarkerSet::Pige), calibration: cal.cloned(), ..EstimateOptions::default() };
    let kin = estimate_trial(&trial.input(), &opts, &mut |_| true).map_err(|e| format!("estimate: {e} ({})", e.code()))?;
    let estimate_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let stance = StanceTrial::from_kinematics(&kin, crate::model::builtin_for_side(kin.side)).map_err(|e| e.to_string())?;
    let prediction = Prediction::new(&stance, crate::dynamics::LigamentParameters::default()).map_err(|e| e.to_string())?;
    let sweep = run_sweep(&prediction, insoles, controller, threads).map_err(|e| e.to_string())?;
    Ok((sweep, estimate_s, t.elapsed().as_secs_f64()))
}

fn write(path: &Path, bytes: &[u8]) -> Result<(), String> {
    std::fs::write(path, bytes).map_err(|e| format!("{}: {e}", path.display()))
}

/// Runs the study (module docs); `log` gets one line per step.
pub fn run_study(a: &StudyInsolesArgs, log: &mut dyn FnMut(&str)) -> Result<StudyReport, String> {
    if !(1..=100).contains(&a.subjects) || !(1..=50).contains(&a.trials) {
        return Err("--subjects must be 1-100 and --trials 1-50".into());
    }
    let insoles = parse_insoles(&a.insoles).map_err(|e| e.to_string())?;
    let controller = parse_controller(&a.controller)?;
    let threads = a.threads.unwrap_or_else(crate::insoles::default_threads).max(1);
    let started = Instant::now();
    let mut subject_seeds = Vec::new();
    let mut notes = Vec::new();
    let mut records = Vec::new();
    let mut study_trials = Vec::new();
    for k in 0..a.subjects {
        let seed = a.seed.checked_mul(100_000).and_then(|s| s.checked_add(k as u64)).ok_or("--seed too large")?;
        subject_seeds.push(seed);
        let sname = format!("subject_{k:02}");
        let sdir = a.out.join("subjects").join(&sname);
        if !sdir.join("static").join("metadata.json").exists() {
            crate::trial_folder::write_cohort_with(&sdir, seed, a.trials, None, None, None, true).map_err(|e| e.to_string())?;
        }
        let cal = match read_trial(&sdir.join("static")).and_then(|st| calibrate(&st)) {
            Ok(c) => {
                notes.extend(c.summary.warnings.iter().map(|w| format!("{sname}: {w}")));
                Some(c)
            }
            Err(e) => {
                notes.push(format!("{sname}: not calibrated, its trials estimated uncalibrated: {e}"));
                None
            }
        };
        for t in 0..a.trials {
            let tname = format!("{sname}/trial_{t:03}");
            let tdir = sdir.join(format!("trial_{t:03}"));
            let trial = read_trial(&tdir)?;
            let sweep_path = tdir.join("sweep.json");
            let (sweep, estimate_s, sweep_s, resumed) = match resumed_sweep(&sweep_path, &insoles, controller) {
                Some(s) => (s, 0.0, 0.0, true),
                None => {
                    let (s, e, w) = simulate_trial(&trial, cal.as_ref(), &insoles, controller, threads)
                        .map_err(|e| format!("{tname}: {e}"))?;
                    let bytes = serde_json::to_vec_pretty(&s).map_err(|e| e.to_string())?;
                    write(&sweep_path, &bytes)?;
                    // The study fits the sweep as stored (JSON parsing can
                    // differ from the computed value in the last bit), so a
                    // resumed run gives the same table as this one.
                    let stored: SweepResult = serde_json::from_slice(&bytes).map_err(|e| e.to_string())?;
                    (stored, e, w, false)
                }
            };
            log(&format!("{tname}: estimate {estimate_s:.2} s, {} simulations {sweep_s:.1} s{}", insoles.len() + 1, if resumed { " (resumed)" } else { "" }));
            records.push(StudyTrialRecord {
                trial: tname.clone(),
                side: format!("{:?}", trial.meta.side),
                calibrated: cal.is_some(),
                estimate_s,
                sweep_s,
                resumed,
            });
            study_trials.push(StudyTrial { subject: sname.clone(), side: trial.meta.side, trial: tname, sweep });
        }
    }
    let study = fit_insole_study(&study_trials).map_err(|e| e.to_string())?;
    let report = StudyReport {
        seed: a.seed,
        subject_seeds,
        controller,
        method: format!("{TRIALS_METHOD} {STUDY_MODEL_METHOD}"),
        calibration_notes: notes,
        trials: records,
        run_time_s: started.elapsed().as_secs_f64(),
        threads,
        study,
    };
    write(&a.out.join("study.json"), &serde_json::to_vec_pretty(&report).map_err(|e| e.to_string())?)?;
    write(&a.out.join("study.csv"), study_csv(&report.study).as_bytes())?;
    write(&a.out.join("mechanism.csv"), mechanism_csv(&report.study).as_bytes())?;
    write(&a.out.join("study.html"), study_page(&report).as_bytes())?;
    Ok(report)
}

/// Colour of `v` on a blue (negative) - white - red (positive) scale
/// saturating at `range`.
fn colour(v: f64, range: f64) -> String {
    let x = (v / range.max(1e-9)).clamp(-1.0, 1.0);
    let (r, g, b) = if x >= 0.0 {
        (255.0, 255.0 * (1.0 - x), 255.0 * (1.0 - x))
    } else {
        (255.0 * (1.0 + x), 255.0 * (1.0 + x), 255.0)
    };
    format!("rgb({:.0},{:.0},{:.0})", r, g, b)
}

/// study.html: per joint and plane, one heat map per phase over the
/// insoles' bending (columns) x torsion (rows) grid, each cell the
/// estimate in degrees, `*` where p_corrected < 0.05. Self-contained
/// (inline SVG, no script).
pub fn study_page(r: &StudyReport) -> String {
    use std::fmt::Write;
    let s = &r.study;
    let mut bendings: Vec<f64> = s.insoles.iter().map(|i| i.bending).collect();
    let mut torsions: Vec<f64> = s.insoles.iter().map(|i| i.torsion).collect();
    bendings.sort_by(f64::total_cmp);
    bendings.dedup();
    torsions.sort_by(f64::total_cmp);
    torsions.dedup();
    let mut h = String::new();
    let _ = write!(
        h,
        "<!doctype html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>podokin insole study</title>\
<style>body{{font-family:sans-serif;margin:1.5em}} svg text{{font-size:9px}} table{{border-collapse:collapse}} td{{padding:2px 6px}}</style></head><body>\
<h1>Insole study: insole - barefoot, degrees</h1><p>{} subjects, {} trials (sides {}); controller {:?}; {} insoles; run time {:.0} s on {} threads.</p>\
<p>{}</p><p>Cells: the fixed effect of the insole (estimate, deg); <b>*</b> = Bonferroni-corrected p &lt; 0.05 over the insoles. \
Simulations are deterministic, so p-values shrink with more trials: read the estimates and their 95 % intervals (study.csv) first. \
Signs (docs/method.md 7): sagittal plantarflexion +, coronal eversion +, transverse abduction +.</p>",
        s.n_subjects,
        s.n_trials,
        s.sides.join(", "),
        r.controller,
        s.insoles.len(),
        r.run_time_s,
        r.threads,
        html_escape(&r.method)
    );
    let cell = 34.0;
    for (_, joint) in JOINTS {
        for (_, plane) in PLANES {
            let rows: Vec<_> = s.rows.iter().filter(|x| x.joint == joint && x.plane == plane).collect();
            let range = rows.iter().map(|x| x.estimate.abs()).fold(0.0, f64::max);
            let _ = write!(h, "<h2>{joint}, {plane}</h2><p>colour scale +-{range:.2} deg</p><table><tr>");
            for phase in STUDY_PHASES {
                let w = 40.0 + cell * bendings.len() as f64;
                let hh = 30.0 + cell * torsions.len() as f64;
                let _ = write!(h, "<td><svg width=\"{w}\" height=\"{hh}\" role=\"img\" aria-label=\"{joint} {plane} {phase}\"><text x=\"40\" y=\"10\">{phase} (bending N m/rad across, torsion down)</text>");
                for (c, b) in bendings.iter().enumerate() {
                    let _ = write!(h, "<text x=\"{}\" y=\"26\">{b}</text>", 42.0 + cell * c as f64);
                }
                for (rr, t) in torsions.iter().enumerate() {
                    let y = 30.0 + cell * rr as f64;
                    let _ = write!(h, "<text x=\"2\" y=\"{}\">T {t}</text>", y + cell / 2.0);
                    for (c, b) in bendings.iter().enumerate() {
                        let x = 40.0 + cell * c as f64;
                        if let Some(v) = rows.iter().find(|v| v.phase == phase && v.bending == *b && v.torsion == *t) {
                            let star = if v.p_corrected < 0.05 { "*" } else { "" };
                            let _ = write!(
                                h,
                                "<rect x=\"{x}\" y=\"{y}\" width=\"{cell}\" height=\"{cell}\" fill=\"{}\" stroke=\"#999\"><title>B {b} T {t}: {:.2} deg [{:.2}, {:.2}], p_corr {:.3}</title></rect><text x=\"{}\" y=\"{}\">{:.1}{star}</text>",
                                colour(v.estimate, range),
                                v.estimate,
                                v.ci_low,
                                v.ci_high,
                                v.p_corrected,
                                x + 3.0,
                                y + cell / 2.0 + 3.0,
                                v.estimate
                            );
                        }
                    }
                }
                h.push_str("</svg></td>");
            }
            h.push_str("</tr></table>");
        }
    }
    mechanism_table(&mut h, s);
    if !s.failed_cells.is_empty() {
        h.push_str("<h2>Cells without a fit</h2><ul>");
        for f in &s.failed_cells {
            let _ = write!(h, "<li>{} {} {}: {}</li>", f.joint, f.plane, f.phase, html_escape(&f.error));
        }
        h.push_str("</ul>");
    }
    h.push_str("</body></html>\n");
    h
}

/// The mechanism beside the effects: per insole and phase, mean +- SD over
/// the trials of the barefoot deflection (deg) and of the bushing moment (N m).
fn mechanism_table(h: &mut String, s: &InsoleStudy) {
    use std::fmt::Write;
    h.push_str(
        "<h2>Mechanism</h2><p>Per insole and phase, mean &plusmn; SD over the trials: the barefoot rotation of the forefoot \
relative to the calcaneus from heel strike (what the insole resists; the same for every insole) and the insole's moment on the \
forefoot in its own simulation. Bending plantarflexion +, torsion eversion +.</p><table border=\"1\"><tr><th>B</th><th>T</th>\
<th>phase</th><th>deflection bending, deg</th><th>deflection torsion, deg</th><th>moment bending, N m</th><th>moment torsion, N m</th></tr>",
    );
    let f = |v: [f64; 2]| format!("{:+.2} &plusmn; {:.2}", v[0], v[1]);
    for r in &s.mechanism {
        let _ = write!(
            h,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            r.bending,
            r.torsion,
            r.phase,
            f(r.deflection_bending_deg),
            f(r.deflection_torsion_deg),
            f(r.moment_bending_nm),
            f(r.moment_torsion_nm)
        );
    }
    h.push_str("</table>");
}

fn html_escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

/// `podokin study insoles`.
pub fn run_study_cli(a: StudyInsolesArgs) -> Result<(), String> {
    std::fs::create_dir_all(&a.out).map_err(|e| format!("{}: {e}", a.out.display()))?;
    let r = run_study(&a, &mut |line| eprintln!("{line}"))?;
    println!(
        "wrote {} ({} subjects, {} trials, {} insoles, {} rows, {:.0} s)",
        a.out.join("study.json").display(),
        r.study.n_subjects,
        r.study.n_trials,
        r.study.insoles.len(),
        r.study.rows.len(),
        r.run_time_s
    );
    Ok(())
}
