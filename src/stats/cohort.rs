//! Cohort comparisons (docs/method.md section 7; thesis 4.1, 6.9): for every
//! joint, plane and phase, `y ~ 1 + C(Condition, Treatment('<reference>')) +
//! Side + (1 | Subject)` over the phase means of a clinic's trials, with
//! estimates, 95 % confidence intervals, p-values and Bonferroni-corrected
//! significance over all comparisons made.
//!
//! A cell whose data cannot support the model (one subject, one condition,
//! zero variance, ...) is reported with its [`LmmError`] text instead of
//! numbers, never as NaN; the other cells still answer.

use super::{fit_formula, read_csv, student_t_two_sided_p, LmmError, Method};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};

/// One observation: a trial's phase mean for one joint, plane and phase.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CohortRow {
    /// The subject (patient id).
    pub subject: String,
    /// Condition label (barefoot, shoe, an insole name).
    pub condition: String,
    /// "L" or "R".
    pub side: String,
    /// Joint (`tibia_calcaneus`, ...).
    pub joint: String,
    /// Plane (`sagittal`, ...).
    pub plane: String,
    /// Phase (`P1`..`P4`).
    pub phase: String,
    /// The phase mean, degrees.
    pub value_deg: f64,
}

/// One condition against the reference in one cell.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConditionEffect {
    /// The condition compared with the reference.
    pub condition: String,
    /// Condition - reference, degrees (fixed effect).
    pub estimate_deg: f64,
    /// Standard error, degrees.
    pub se_deg: f64,
    /// 95 % confidence interval, degrees (t quantile with `df`).
    pub ci95_deg: [f64; 2],
    /// Degrees of freedom (residual method, n - p).
    pub df: f64,
    /// Two-sided p-value.
    pub p: f64,
    /// p < alpha / number of comparisons.
    pub significant: bool,
}

/// One joint x plane x phase cell.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CohortCell {
    /// Joint.
    pub joint: String,
    /// Plane.
    pub plane: String,
    /// Phase.
    pub phase: String,
    /// Observations used.
    pub n_obs: usize,
    /// Subjects.
    pub n_subjects: usize,
    /// Effects of each non-reference condition.
    pub effects: Vec<ConditionEffect>,
    /// Why the model could not be fitted here, if it could not.
    pub error: Option<String>,
}

/// The whole comparison.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CohortComparison {
    /// Reference condition.
    pub reference: String,
    /// The formula fitted in each cell.
    pub formula: String,
    /// REML or ML.
    pub method: String,
    /// Family-wise alpha (0.05).
    pub alpha: f64,
    /// Comparisons counted for Bonferroni.
    pub comparisons: usize,
    /// The cells.
    pub cells: Vec<CohortCell>,
}

/// Two-sided 97.5 % Student t quantile by bisection on the p-value
/// (monotone in t), to 1e-10.
pub fn student_t_quantile_975(df: f64) -> f64 {
    let (mut lo, mut hi) = (0.0_f64, 1000.0_f64);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if student_t_two_sided_p(mid, df) > 0.05 {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo < 1e-10 {
            break;
        }
    }
    0.5 * (lo + hi)
}

fn csv_field(s: &str) -> String {
    format!("\"{}\"", s.replace('"', "\"\""))
}

/// Fit every cell and correct for the number of comparisons.
pub fn compare_conditions(rows: &[CohortRow], reference: &str, method: Method, alpha: f64) -> CohortComparison {
    let mut groups: BTreeMap<(String, String, String), Vec<&CohortRow>> = BTreeMap::new();
    for r in rows.iter().filter(|r| r.value_deg.is_finite()) {
        groups.entry((r.joint.clone(), r.plane.clone(), r.phase.clone())).or_default().push(r);
    }
    let formula_for = |with_side: bool| {
        let cond = format!("C(Condition, Treatment('{}'))", reference.replace('\'', ""));
        if with_side {
            format!("y ~ 1 + {cond} + Side + (1 | Subject)")
        } else {
            format!("y ~ 1 + {cond} + (1 | Subject)")
        }
    };
    let mut cells = Vec::new();
    for ((joint, plane, phase), rs) in groups {
        let subjects: BTreeSet<&str> = rs.iter().map(|r| r.subject.as_str()).collect();
        let sides: BTreeSet<&str> = rs.iter().map(|r| r.side.as_str()).collect();
        let mut cell = CohortCell { joint, plane, phase, n_obs: rs.len(), n_subjects: subjects.len(), effects: Vec::new(), error: None };
        if !rs.iter().any(|r| r.condition == reference) {
            cell.error = Some(format!("no observation of the reference condition `{reference}`"));
            cells.push(cell);
            continue;
        }
        let mut csv = String::from("Subject,Condition,Side,y\n");
        for r in &rs {
            csv.push_str(&format!("{},{},{},{}\n", csv_field(&r.subject), csv_field(&r.condition), csv_field(&r.side), r.value_deg));
        }
        // With one side only, Side is a single-level factor: leave it out.
        let formula = formula_for(sides.len() > 1);
        let fit = read_csv(&csv).and_then(|df| fit_formula(&df, &formula, method));
        match fit {
            Ok(f) => {
                for fe in f.fixed.iter().filter(|fe| fe.term.starts_with("C(Condition")) {
                    let condition = fe.term.rsplit("[T.").next().unwrap_or(&fe.term).trim_end_matches(']').to_string();
                    let q = student_t_quantile_975(fe.df);
                    cell.effects.push(ConditionEffect {
                        condition,
                        estimate_deg: fe.estimate,
                        se_deg: fe.se,
                        ci95_deg: [fe.estimate - q * fe.se, fe.estimate + q * fe.se],
                        df: fe.df,
                        p: fe.p,
                        significant: false,
                    });
                }
            }
            Err(e) => cell.error = Some(describe(&e)),
        }
        cells.push(cell);
    }
    let comparisons: usize = cells.iter().map(|c| c.effects.len()).sum();
    let threshold = if comparisons > 0 { alpha / comparisons as f64 } else { alpha };
    for c in &mut cells {
        for e in &mut c.effects {
            e.significant = e.p < threshold;
        }
    }
    CohortComparison {
        reference: reference.to_string(),
        formula: formula_for(true),
        method: match method {
            Method::Reml => "REML".into(),
            Method::Ml => "ML".into(),
        },
        alpha,
        comparisons,
        cells,
    }
}

fn describe(e: &LmmError) -> String {
    e.to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn t_quantile_matches_tables() {
        // Student t 97.5 % quantiles (any statistics table).
        for (df, q) in [(1.0, 12.706_204_736), (5.0, 2.570_581_836), (30.0, 2.042_272_456), (1e6, 1.959_966)] {
            assert!((student_t_quantile_975(df) - q).abs() < 2e-6, "df {df}");
        }
    }

    fn rows(effect: f64) -> Vec<CohortRow> {
        let mut out = Vec::new();
        for s in 0..8 {
            let subject_offset = (s as f64 * 1.7).sin() * 2.0;
            for (side, side_offset) in [("L", 0.0), ("R", 0.4)] {
                for (k, cond) in ["barefoot", "insole"].iter().enumerate() {
                    for t in 0..3 {
                        let noise = ((s * 31 + t * 7 + k * 3) as f64 * 0.77).sin() * 0.3;
                        out.push(CohortRow {
                            subject: format!("S{s}"),
                            condition: cond.to_string(),
                            side: side.into(),
                            joint: "midfoot_forefoot".into(),
                            plane: "transverse".into(),
                            phase: "P2".into(),
                            value_deg: -3.0 + subject_offset + side_offset + if k == 1 { effect } else { 0.0 } + noise,
                        });
                    }
                }
            }
        }
        out
    }

    #[test]
    fn recovers_a_condition_effect_with_a_ci() {
        let c = compare_conditions(&rows(-2.0), "barefoot", Method::Reml, 0.05);
        assert_eq!(c.cells.len(), 1);
        let e = &c.cells[0].effects[0];
        assert_eq!(e.condition, "insole");
        assert!((e.estimate_deg + 2.0).abs() < 0.2, "{e:?}");
        assert!(e.ci95_deg[0] < e.estimate_deg && e.estimate_deg < e.ci95_deg[1]);
        assert!(e.significant);
        let none = compare_conditions(&rows(0.0), "barefoot", Method::Reml, 0.05);
        assert!(!none.cells[0].effects[0].significant || none.cells[0].effects[0].estimate_deg.abs() < 0.2);
    }

    #[test]
    fn degenerate_cells_say_why() {
        let mut r = rows(1.0);
        r.retain(|x| x.subject == "S0");
        let c = compare_conditions(&r, "barefoot", Method::Reml, 0.05);
        assert!(c.cells[0].error.is_some());
        assert!(c.cells[0].effects.is_empty());
        let c = compare_conditions(&rows(1.0), "shoe", Method::Reml, 0.05);
        assert!(c.cells[0].error.as_deref().unwrap().contains("reference"));
    }
}
