//! The kinds of jobs and results, as the `kind` columns of tables `job` and
//! `result` store them (docs/conventions.md "Jobs"). The database keeps
//! the names (`as_str`); the code passes these enums, so a misspelt kind is
//! a compile error rather than a job no worker knows.
//!
//! A few SQL statements in `queue.rs` and `queries.rs` name kinds inside
//! their text (`kind = 'estimate'`); `sql_literals_name_known_kinds` below
//! checks those names against these enums.

use serde::{Deserialize, Serialize};

/// What a job does (one file per kind under `src/jobs/`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JobKind {
    /// Re-reads the stored files and analyses the pressure.
    Ingest,
    /// The kinematics estimator over a walking trial's stance.
    Estimate,
    /// The patient's sole from a static trial.
    Calibrate,
    /// Barefoot and insole simulations over a trial's estimated stance.
    Predict,
    /// The insole recommendation for a patient.
    Recommend,
    /// The insole study over a cohort.
    InsoleStudy,
    /// Queue exercise for benchmarks and fault tests.
    Diagnostic,
}

impl JobKind {
    /// Every kind.
    pub const ALL: [JobKind; 7] = [
        JobKind::Ingest,
        JobKind::Estimate,
        JobKind::Calibrate,
        JobKind::Predict,
        JobKind::Recommend,
        JobKind::InsoleStudy,
        JobKind::Diagnostic,
    ];

    /// The stored name.
    pub fn as_str(self) -> &'static str {
        match self {
            JobKind::Ingest => "ingest",
            JobKind::Estimate => "estimate",
            JobKind::Calibrate => "calibrate",
            JobKind::Predict => "predict",
            JobKind::Recommend => "recommend",
            JobKind::InsoleStudy => "insole_study",
            JobKind::Diagnostic => "diagnostic",
        }
    }

    /// The kind a stored name names; None for a name this build does not know.
    pub fn parse(name: &str) -> Option<JobKind> {
        JobKind::ALL.into_iter().find(|k| k.as_str() == name)
    }

    /// The result a successful job of this kind stores.
    pub fn result(self) -> ResultKind {
        match self {
            JobKind::Ingest => ResultKind::PressureAnalysis,
            JobKind::Estimate => ResultKind::Kinematics,
            JobKind::Calibrate => ResultKind::Calibration,
            JobKind::Predict => ResultKind::InsolePredictions,
            JobKind::Recommend => ResultKind::InsoleRecommendation,
            JobKind::InsoleStudy => ResultKind::InsoleStudy,
            JobKind::Diagnostic => ResultKind::Diagnostic,
        }
    }
}

impl std::fmt::Display for JobKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// What a result holds (table `result`, column `kind`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ResultKind {
    /// `crate::pressure::PressureAnalysis` of a trial.
    PressureAnalysis,
    /// A trial's estimated kinematics.
    Kinematics,
    /// A static trial's calibrated sole.
    Calibration,
    /// A trial's insole sweep.
    InsolePredictions,
    /// A patient's insole recommendation (no trial; found by its job).
    InsoleRecommendation,
    /// A cohort's insole study (no trial; found by its job).
    InsoleStudy,
    /// What a diagnostic job leaves.
    Diagnostic,
}

impl ResultKind {
    /// Every kind.
    pub const ALL: [ResultKind; 7] = [
        ResultKind::PressureAnalysis,
        ResultKind::Kinematics,
        ResultKind::Calibration,
        ResultKind::InsolePredictions,
        ResultKind::InsoleRecommendation,
        ResultKind::InsoleStudy,
        ResultKind::Diagnostic,
    ];

    /// The stored name.
    pub fn as_str(self) -> &'static str {
        match self {
            ResultKind::PressureAnalysis => "pressure_analysis",
            ResultKind::Kinematics => "kinematics",
            ResultKind::Calibration => "calibration",
            ResultKind::InsolePredictions => "insole_predictions",
            ResultKind::InsoleRecommendation => "insole_recommendation",
            ResultKind::InsoleStudy => "insole_study",
            ResultKind::Diagnostic => "diagnostic",
        }
    }
}

impl std::fmt::Display for ResultKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_match_serde() {
        for k in JobKind::ALL {
            assert_eq!(JobKind::parse(k.as_str()), Some(k));
            assert_eq!(serde_json::to_value(k).unwrap(), k.as_str());
        }
        for k in ResultKind::ALL {
            assert_eq!(serde_json::to_value(k).unwrap(), k.as_str());
        }
        assert_eq!(JobKind::parse("estimates"), None);
    }

    #[test]
    fn sql_literals_name_known_kinds() {
        let sources = [include_str!("queue.rs"), include_str!("queries.rs")];
        let known: Vec<&str> = JobKind::ALL.iter().map(|k| k.as_str()).chain(ResultKind::ALL.iter().map(|k| k.as_str())).collect();
        let quoted = quoted_kinds_in_sql(&sources);
        assert!(!quoted.is_empty());
        for name in quoted {
            assert!(known.contains(&name.as_str()), "SQL names an unknown kind '{name}'");
        }
    }

    /// The names quoted in `kind = '...'` and `kind IN ('...', ...)` of
    /// jobs and results.
    fn quoted_kinds_in_sql(sources: &[&str]) -> Vec<String> {
        let mut names = Vec::new();
        for src in sources {
            for (i, _) in src.match_indices("kind ") {
                // `t.kind` / `tc.kind`: a trial's kind (static, walking), not a job's.
                if src[..i].ends_with("t.") || src[..i].ends_with("tc.") {
                    continue;
                }
                let rest = &src[i + 5..];
                let list = if let Some(r) = rest.strip_prefix("= '") {
                    r.split('\'').next().map(|s| vec![s])
                } else if let Some(r) = rest.strip_prefix("IN (") {
                    r.split(')').next().map(|s| s.split(',').map(|x| x.trim().trim_matches('\'')).collect())
                } else {
                    None
                };
                names.extend(list.into_iter().flatten().map(str::to_string));
            }
        }
        names
    }
}
