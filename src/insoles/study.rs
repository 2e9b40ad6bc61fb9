//! The insole study over a cohort (issue 17 item 3; thesis chapter 6,
//! docs/method.md section 7): every trial of every subject simulated barefoot
//! and with each insole ([`super::run_sweep`]), then, per joint x plane x
//! stance phase P1-P3, the linear mixed model
//!
//! ```text
//! y = 1 + C(Condition, Treatment('barefoot')) + Side + (1 | Subject)
//! ```
//!
//! over the trials' phase means y (degrees; `Side` only when both sides
//! occur), fitted by REML with [`crate::stats::cohort::compare_conditions`]
//! (checked against statsmodels MixedLM, tests/stats_lmm.rs). Each insole's
//! fixed effect is its difference from barefoot, with a 95 % confidence
//! interval (Student t, residual degrees of freedom) and a p-value
//! Bonferroni-corrected over the insoles of the study
//! (p_corrected = min(1, p x number of insoles)).
//!
//! P4 (toe-off) is left out as the thesis' analysis leaves it out (thesis
//! chapter 6). The simulations are deterministic: with more trials the
//! p-values shrink whatever the size of an effect, so a reader should lead
//! with the estimates and their intervals, and with the number of subjects
//! and trials ([`InsoleStudy::n_subjects`], [`InsoleStudy::n_trials`]).
//!
//! Known limits: residual degrees of freedom (n - p) ignore the grouping
//! and are liberal for effects that vary between subjects (MATLAB fitlme's
//! default; Satterthwaite is not implemented); one insole per condition
//! level, so 69 insoles make a 71-column design per cell.

use super::{Insole, SweepResult, JOINTS, PHASES, PLANES};
use crate::recording::Side;
use crate::stats::cohort::{compare_conditions, CohortRow};
use crate::stats::{mean_sd, Method};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The phases the study analyses (the thesis' P1-P3; P4 excluded).
pub const STUDY_PHASES: [&str; 3] = ["P1", "P2", "P3"];

/// The reference condition's label.
pub const BAREFOOT: &str = "barefoot";

/// Family-wise alpha of the corrected p-values' reading (0.05).
pub const STUDY_ALPHA: f64 = 0.05;

/// How every cell of a study is fitted, as its reports state it (the CLI
/// and the HTTP job prefix where their trials come from).
pub const STUDY_MODEL_METHOD: &str = "simulated barefoot and with each insole; per joint x plane x phase (P1-P3) \
y ~ 1 + C(Condition, Treatment('barefoot')) [+ Side] + (1 | Subject), REML, Bonferroni over the insoles.";

/// One simulated trial of the cohort.
#[derive(Debug, Clone)]
pub struct StudyTrial {
    /// Subject label (one random intercept per subject).
    pub subject: String,
    /// Foot side of the trial.
    pub side: Side,
    /// Trial label (for messages).
    pub trial: String,
    /// Barefoot and every insole on this trial.
    pub sweep: SweepResult,
}

/// Errors of [`fit_insole_study`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StudyError {
    /// No trials.
    #[error("the study has no trials")]
    NoTrials,
    /// A trial's sweep holds other insoles than the first trial's.
    #[error("trial {trial} was simulated with other insoles than the first trial")]
    InsolesDiffer {
        /// The trial.
        trial: String,
    },
    /// A sweep's curves are missing or malformed.
    #[error("trial {trial}: {what}")]
    Curves {
        /// The trial.
        trial: String,
        /// What is wrong.
        what: String,
    },
}

/// One insole x joint x plane x phase of the study (a row of study.csv).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StudyRow {
    /// k_B, N m/rad.
    pub bending: f64,
    /// k_T, N m/rad.
    pub torsion: f64,
    /// `tibia_calcaneus`, `calcaneus_midfoot` or `midfoot_forefoot`.
    pub joint: String,
    /// `sagittal`, `coronal` or `transverse`.
    pub plane: String,
    /// `P1`, `P2` or `P3`.
    pub phase: String,
    /// Insole - barefoot, degrees (the fixed effect; signs of docs/method.md 7).
    pub estimate: f64,
    /// 95 % confidence interval, degrees.
    pub ci_low: f64,
    /// 95 % confidence interval, degrees.
    pub ci_high: f64,
    /// Standard error, degrees.
    pub se: f64,
    /// Residual degrees of freedom.
    pub df: f64,
    /// Two-sided p-value, uncorrected.
    pub p: f64,
    /// Bonferroni over the insoles: min(1, p x number of insoles).
    pub p_corrected: f64,
}

/// A cell the model could not be fitted in (its rows are absent).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StudyCellFailure {
    /// Joint.
    pub joint: String,
    /// Plane.
    pub plane: String,
    /// Phase.
    pub phase: String,
    /// Why (the model's error).
    pub error: String,
}

/// The study's result (study.json's `study`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InsoleStudy {
    /// The formula fitted per cell.
    pub formula: String,
    /// `REML`.
    pub method: String,
    /// Subjects.
    pub n_subjects: usize,
    /// Trials (each simulated barefoot and with every insole).
    pub n_trials: usize,
    /// Sides present (`L`, `R`).
    pub sides: Vec<String>,
    /// The insoles, in the sweeps' order.
    pub insoles: Vec<Insole>,
    /// The phases analysed.
    pub phases: Vec<String>,
    /// One row per insole x joint x plane x phase.
    pub rows: Vec<StudyRow>,
    /// Cells without rows, and why.
    pub failed_cells: Vec<StudyCellFailure>,
    /// The mechanism beside the effects: one row per insole x phase.
    pub mechanism: Vec<StudyMechanismRow>,
}

/// The mechanism of one insole in one phase over the study's trials
/// (crate::insoles::mechanism): the barefoot forefoot-to-calcaneus
/// deflection from heel strike (what the insole resists, deg) and the
/// insole's bushing moment on the forefoot in its own simulation (N m),
/// bending plantarflexion +, torsion eversion +; mean and sample SD over
/// the trials (SD 0 for one trial). Descriptive: no test, they are not
/// differences from barefoot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StudyMechanismRow {
    /// k_B, N m/rad.
    pub bending: f64,
    /// k_T, N m/rad.
    pub torsion: f64,
    /// `P1`..`P3`.
    pub phase: String,
    /// Barefoot deflection, bending component: mean, SD (deg).
    pub deflection_bending_deg: [f64; 2],
    /// Barefoot deflection, torsion component: mean, SD (deg).
    pub deflection_torsion_deg: [f64; 2],
    /// Bushing moment, bending component: mean, SD (N m).
    pub moment_bending_nm: [f64; 2],
    /// Bushing moment, torsion component: mean, SD (N m).
    pub moment_torsion_nm: [f64; 2],
}

/// The mechanism rows: per insole (the sweeps' order) and phase P1-P3.
fn study_mechanism(trials: &[StudyTrial], insoles: &[Insole]) -> Vec<StudyMechanismRow> {
    let mut out = Vec::new();
    for (i, insole) in insoles.iter().enumerate() {
        for (k, phase) in STUDY_PHASES.iter().enumerate() {
            let pick = |f: &dyn Fn(&super::InsoleOutcome) -> [f64; 4]| -> [f64; 2] {
                let v: Vec<f64> = trials.iter().filter_map(|t| t.sweep.insoles.get(i)).map(|o| f(o)[k]).collect();
                mean_sd(&v)
            };
            out.push(StudyMechanismRow {
                bending: insole.bending,
                torsion: insole.torsion,
                phase: phase.to_string(),
                deflection_bending_deg: pick(&|o| o.forefoot_to_calcaneus_deflection_deg.bending.as_array()),
                deflection_torsion_deg: pick(&|o| o.forefoot_to_calcaneus_deflection_deg.torsion.as_array()),
                moment_bending_nm: pick(&|o| o.bushing_moment_nm.bending.as_array()),
                moment_torsion_nm: pick(&|o| o.bushing_moment_nm.torsion.as_array()),
            });
        }
    }
    out
}

/// mechanism.csv: a header and one line per [`StudyMechanismRow`].
pub fn mechanism_csv(study: &InsoleStudy) -> String {
    let mut s = String::from(
        "bending,torsion,phase,deflection_bending_deg,deflection_bending_sd,deflection_torsion_deg,deflection_torsion_sd,moment_bending_nm,moment_bending_sd,moment_torsion_nm,moment_torsion_sd\n",
    );
    for r in &study.mechanism {
        let [a, b, c, d] = [r.deflection_bending_deg, r.deflection_torsion_deg, r.moment_bending_nm, r.moment_torsion_nm];
        s.push_str(&format!(
            "{},{},{},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6}\n",
            r.bending, r.torsion, r.phase, a[0], a[1], b[0], b[1], c[0], c[1], d[0], d[1]
        ));
    }
    s
}

/// The label of an insole's condition level (`B30_T2`, N m/rad).
pub fn insole_label(i: &Insole) -> String {
    format!("B{}_T{}", i.bending, i.torsion)
}

fn side_label(s: Side) -> &'static str {
    match s {
        Side::L => "L",
        Side::R => "R",
    }
}

/// Mean of a 101-point curve `{JOINT: {PLANE: [..]}}` over phase `k`.
fn phase_mean(curves: &serde_json::Value, joint: &str, plane: &str, k: usize) -> Option<f64> {
    let c = curves.get(joint)?.get(plane)?.as_array()?;
    let (a, b) = PHASES[k];
    let v: Option<Vec<f64>> = c.get(a..=b)?.iter().map(|x| x.as_f64()).collect();
    let v = v?;
    Some(v.iter().sum::<f64>() / v.len() as f64)
}

/// The model's observations: per trial, per condition (barefoot and each
/// insole), per joint, plane and phase P1-P3, the phase mean in degrees
/// (an insole's = barefoot's + the sweep's insole - barefoot difference).
pub fn study_observations(trials: &[StudyTrial]) -> Result<Vec<CohortRow>, StudyError> {
    let first = trials.first().ok_or(StudyError::NoTrials)?;
    let insoles: Vec<(f64, f64)> = first.sweep.insoles.iter().map(|o| (o.bending, o.torsion)).collect();
    let mut rows = Vec::new();
    for t in trials {
        let these: Vec<(f64, f64)> = t.sweep.insoles.iter().map(|o| (o.bending, o.torsion)).collect();
        if these != insoles {
            return Err(StudyError::InsolesDiffer { trial: t.trial.clone() });
        }
        let curves_err = |what: String| StudyError::Curves { trial: t.trial.clone(), what };
        for (_, joint) in JOINTS {
            for (_, plane) in PLANES {
                for (k, phase) in STUDY_PHASES.iter().enumerate() {
                    let bare = phase_mean(&t.sweep.barefoot, joint, plane, k)
                        .ok_or_else(|| curves_err(format!("no barefoot {joint} {plane} curve")))?;
                    let mut push = |condition: String, value_deg: f64| {
                        rows.push(CohortRow {
                            subject: t.subject.clone(),
                            condition,
                            side: side_label(t.side).into(),
                            joint: joint.into(),
                            plane: plane.into(),
                            phase: phase.to_string(),
                            value_deg,
                        })
                    };
                    push(BAREFOOT.into(), bare);
                    for o in &t.sweep.insoles {
                        let d = o.differences.get(joint).and_then(|j| j.get(plane)).and_then(|p| p.get(*phase));
                        let d = d.and_then(|x| x.as_f64()).ok_or_else(|| {
                            curves_err(format!("no {joint} {plane} {phase} difference for B{} T{}", o.bending, o.torsion))
                        })?;
                        push(insole_label(&Insole { bending: o.bending, torsion: o.torsion }), bare + d);
                    }
                }
            }
        }
    }
    Ok(rows)
}

/// Fits the study (module docs).
pub fn fit_insole_study(trials: &[StudyTrial]) -> Result<InsoleStudy, StudyError> {
    let observations = study_observations(trials)?;
    let first = &trials[0];
    let insoles: Vec<Insole> =
        first.sweep.insoles.iter().map(|o| Insole { bending: o.bending, torsion: o.torsion }).collect();
    let by_label: BTreeMap<String, Insole> = insoles.iter().map(|i| (insole_label(i), *i)).collect();
    let comparison = compare_conditions(&observations, BAREFOOT, Method::Reml, STUDY_ALPHA);
    let n_insoles = insoles.len().max(1) as f64;
    let mut rows = Vec::new();
    let mut failed_cells = Vec::new();
    for cell in &comparison.cells {
        if let Some(e) = &cell.error {
            failed_cells.push(StudyCellFailure {
                joint: cell.joint.clone(),
                plane: cell.plane.clone(),
                phase: cell.phase.clone(),
                error: e.clone(),
            });
            continue;
        }
        for e in &cell.effects {
            let Some(insole) = by_label.get(&e.condition) else { continue };
            rows.push(StudyRow {
                bending: insole.bending,
                torsion: insole.torsion,
                joint: cell.joint.clone(),
                plane: cell.plane.clone(),
                phase: cell.phase.clone(),
                estimate: e.estimate_deg,
                ci_low: e.ci95_deg[0],
                ci_high: e.ci95_deg[1],
                se: e.se_deg,
                df: e.df,
                p: e.p,
                p_corrected: (e.p * n_insoles).min(1.0),
            });
        }
    }
    // Insole order, then joint, plane, phase in output order.
    let order = |r: &StudyRow| {
        let i = insoles.iter().position(|x| x.bending == r.bending && x.torsion == r.torsion).unwrap_or(usize::MAX);
        let j = JOINTS.iter().position(|(_, n)| *n == r.joint).unwrap_or(9);
        let p = PLANES.iter().position(|(_, n)| *n == r.plane).unwrap_or(9);
        let k = STUDY_PHASES.iter().position(|n| *n == r.phase).unwrap_or(9);
        (i, j, p, k)
    };
    rows.sort_by_key(order);
    let subjects: std::collections::BTreeSet<&str> = trials.iter().map(|t| t.subject.as_str()).collect();
    let sides: std::collections::BTreeSet<&str> = trials.iter().map(|t| side_label(t.side)).collect();
    let mechanism = study_mechanism(trials, &insoles);
    Ok(InsoleStudy {
        formula: comparison.formula,
        method: comparison.method,
        n_subjects: subjects.len(),
        n_trials: trials.len(),
        sides: sides.into_iter().map(String::from).collect(),
        insoles,
        phases: STUDY_PHASES.iter().map(|s| s.to_string()).collect(),
        rows,
        failed_cells,
        mechanism,
    })
}

/// study.csv: a header and one line per [`StudyRow`].
pub fn study_csv(study: &InsoleStudy) -> String {
    let mut s = String::from("bending,torsion,joint,plane,phase,estimate,ci_low,ci_high,se,df,p,p_corrected\n");
    for r in &study.rows {
        s.push_str(&format!(
            "{},{},{},{},{},{:.6},{:.6},{:.6},{:.6},{},{:.6e},{:.6e}\n",
            r.bending, r.torsion, r.joint, r.plane, r.phase, r.estimate, r.ci_low, r.ci_high, r.se, r.df, r.p, r.p_corrected
        ));
    }
    s
}

/// The observations of one cell as CSV (`Subject,Condition,Side,y`), the
/// table the study fits there: for checking it with another tool.
pub fn cell_csv(observations: &[CohortRow], joint: &str, plane: &str, phase: &str) -> String {
    let mut s = String::from("Subject,Condition,Side,y\n");
    for r in observations.iter().filter(|r| r.joint == joint && r.plane == plane && r.phase == phase) {
        s.push_str(&format!("{},{},{},{}\n", r.subject, r.condition, r.side, r.value_deg));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::insoles::mechanism::{BendingTorsionPhases, PhaseMeans};
    use crate::insoles::{ControllerMode, InsoleOutcome};
    use serde_json::json;

    /// A sweep whose barefoot curves are `base` everywhere and whose
    /// insoles differ from it by `effect(insole) + noise` in every cell.
    fn sweep(base: f64, effects: &[(f64, f64, f64)]) -> SweepResult {
        let mut curves = serde_json::Map::new();
        for (_, j) in JOINTS {
            let mut planes = serde_json::Map::new();
            for (_, p) in PLANES {
                planes.insert(p.into(), json!(vec![base; 101]));
            }
            curves.insert(j.into(), serde_json::Value::Object(planes));
        }
        let insoles = effects
            .iter()
            .map(|&(b, t, d)| {
                let mut diffs = serde_json::Map::new();
                for (_, j) in JOINTS {
                    let mut planes = serde_json::Map::new();
                    for (_, p) in PLANES {
                        planes.insert(p.into(), json!({"P1": d, "P2": d, "P3": d, "P4": 99.0}));
                    }
                    diffs.insert(j.into(), serde_json::Value::Object(planes));
                }
                let all = |v: f64| PhaseMeans { p1: v, p2: v, p3: v, p4: 99.0 };
                InsoleOutcome {
                    bending: b,
                    torsion: t,
                    differences: serde_json::Value::Object(diffs),
                    joint_angles_deg: json!({}),
                    forefoot_to_calcaneus_deflection_deg: BendingTorsionPhases { bending: all(base), torsion: all(-base) },
                    bushing_moment_nm: BendingTorsionPhases { bending: all(d), torsion: all(0.0) },
                }
            })
            .collect();
        SweepResult { controller: ControllerMode::Passive, barefoot: serde_json::Value::Object(curves), insoles, residual_rms: [0.0; 6] }
    }

    fn cohort() -> Vec<StudyTrial> {
        let mut out = Vec::new();
        for s in 0..4 {
            for t in 0..3 {
                let base = 5.0 + s as f64 * 1.5 + (t as f64 * 0.9).sin() * 0.2;
                let noise = ((s * 7 + t * 3) as f64).sin() * 0.1;
                out.push(StudyTrial {
                    subject: format!("S{s}"),
                    side: if s % 2 == 0 { Side::R } else { Side::L },
                    trial: format!("S{s}T{t}"),
                    sweep: sweep(base, &[(30.0, 2.0, -1.0 + noise), (90.0, 6.0, 2.0 - noise)]),
                });
            }
        }
        out
    }

    #[test]
    fn estimates_recover_the_mean_differences_and_p4_is_left_out() {
        let study = fit_insole_study(&cohort()).unwrap();
        assert_eq!(study.n_subjects, 4);
        assert_eq!(study.n_trials, 12);
        assert_eq!(study.sides, vec!["L", "R"]);
        assert!(study.failed_cells.is_empty(), "{:?}", study.failed_cells);
        // 2 insoles x 3 joints x 3 planes x 3 phases.
        assert_eq!(study.rows.len(), 54);
        assert!(study.rows.iter().all(|r| r.phase != "P4"));
        // Balanced design: the fixed effect is the mean difference (the
        // noise averages to the mean of its 12 draws).
        let trials = cohort();
        let mean_noise: f64 = trials
            .iter()
            .map(|t| t.sweep.insoles[0].differences["tibia_calcaneus"]["sagittal"]["P1"].as_f64().unwrap() + 1.0)
            .sum::<f64>()
            / 12.0;
        for r in &study.rows {
            let want = if r.bending == 30.0 { -1.0 + mean_noise } else { 2.0 - mean_noise };
            assert!((r.estimate - want).abs() < 1e-8, "{r:?} vs {want}");
            assert!(r.ci_low < r.estimate && r.estimate < r.ci_high);
            assert!((r.p_corrected - (2.0 * r.p).min(1.0)).abs() <= 1e-12 * r.p.max(1e-300));
        }
    }

    #[test]
    fn the_mechanism_is_pooled_per_insole_and_phase() {
        let trials = cohort();
        let study = fit_insole_study(&trials).unwrap();
        assert_eq!(study.mechanism.len(), 2 * 3);
        let bases: Vec<f64> = trials.iter().map(|t| t.sweep.barefoot["tibia_calcaneus"]["sagittal"][0].as_f64().unwrap()).collect();
        let [mean, sd] = mean_sd(&bases);
        for r in &study.mechanism {
            assert!(r.phase != "P4");
            assert!((r.deflection_bending_deg[0] - mean).abs() < 1e-12 && (r.deflection_bending_deg[1] - sd).abs() < 1e-12, "{r:?}");
            assert!((r.deflection_torsion_deg[0] + mean).abs() < 1e-12, "{r:?}");
            assert_eq!(r.moment_torsion_nm, [0.0, 0.0]);
        }
        assert_eq!(mean_sd(&[2.0]), [2.0, 0.0]);
        assert_eq!(mechanism_csv(&study).lines().count(), 1 + 6);
    }

    #[test]
    fn a_trial_with_other_insoles_is_refused() {
        let mut trials = cohort();
        trials[5].sweep.insoles.pop();
        assert_eq!(fit_insole_study(&trials), Err(StudyError::InsolesDiffer { trial: "S1T2".into() }));
        assert_eq!(fit_insole_study(&[]), Err(StudyError::NoTrials));
    }

    #[test]
    fn csv_has_one_line_per_row_and_the_issue_fields() {
        let study = fit_insole_study(&cohort()).unwrap();
        let csv = study_csv(&study);
        let mut lines = csv.lines();
        let header = lines.next().unwrap();
        for f in ["bending", "torsion", "joint", "plane", "phase", "estimate", "ci_low", "ci_high", "p_corrected"] {
            assert!(header.split(',').any(|h| h == f), "{f}");
        }
        assert_eq!(lines.count(), study.rows.len());
    }
}
