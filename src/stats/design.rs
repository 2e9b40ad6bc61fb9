//! From a data frame and a formula to the model's matrices: response y,
//! fixed-effect design X with treatment coding, and the group of each row.
//!
//! Every degenerate input is refused here with a named error: unknown
//! column, missing or non-finite value, text in a numeric column, constant
//! response, fewer than two groups, a one-level factor, an unknown
//! reference level, n <= p, and collinear columns (rank check by modified
//! Gram-Schmidt on X itself, so the check has the conditioning of X, not
//! of X'X).

use nalgebra::DMatrix;

use super::csv::DataFrame;
use super::error::LmmError;
use super::formula::{FixedTerm, Formula, TermKind};

/// Relative residual norm below which a design column counts as a linear
/// combination of the columns before it. 1e-9 keeps well-conditioned
/// designs (treatment-coded factors, covariates in any unit) and refuses
/// columns equal to a combination up to rounding.
const COLLINEARITY_TOLERANCE: f64 = 1e-9;

/// The matrices of one model: y = X β + Z b + e, Z the group indicators.
#[derive(Debug, Clone)]
pub struct Design {
    /// Response column name.
    pub response_name: String,
    /// Grouping column name.
    pub grouping_name: String,
    /// Response, one per row.
    pub response: Vec<f64>,
    /// Fixed-effect design, n x p, first column the intercept.
    pub fixed: DMatrix<f64>,
    /// Name of each design column (`Intercept`, `A[T.level]`, `x`).
    pub term_names: Vec<String>,
    /// Group index (into `group_labels`) of each row.
    pub group_of_row: Vec<usize>,
    /// Group labels in sorted order.
    pub group_labels: Vec<String>,
}

impl Design {
    /// Number of observations n.
    pub fn n_obs(&self) -> usize {
        self.response.len()
    }

    /// Number of fixed effects p.
    pub fn n_fixed(&self) -> usize {
        self.fixed.ncols()
    }

    /// Number of groups.
    pub fn n_groups(&self) -> usize {
        self.group_labels.len()
    }

    /// Checks the invariants [`Design::build`] guarantees, for a design
    /// assembled by hand: matching sizes, group indices in range, finite
    /// values, n > p >= 1, at least two groups. (Rank is checked by `build`
    /// only; a singular X'V⁻¹X later fails as non-finite likelihood.)
    pub fn check_consistent(&self) -> Result<(), LmmError> {
        let n = self.response.len();
        let p = self.fixed.ncols();
        let invalid = |reason: String| Err(LmmError::InvalidDesign { reason });
        if self.fixed.nrows() != n || self.group_of_row.len() != n {
            return invalid(format!(
                "{n} responses, {} design rows, {} group indices",
                self.fixed.nrows(),
                self.group_of_row.len()
            ));
        }
        if self.term_names.len() != p || p == 0 {
            return invalid(format!(
                "{} term names for {p} design columns",
                self.term_names.len()
            ));
        }
        if let Some(g) = self
            .group_of_row
            .iter()
            .find(|g| **g >= self.group_labels.len())
        {
            return invalid(format!(
                "group index {g} with {} groups",
                self.group_labels.len()
            ));
        }
        if self
            .response
            .iter()
            .chain(self.fixed.iter())
            .any(|v| !v.is_finite())
        {
            return invalid("non-finite value in the response or the design".into());
        }
        if n <= p {
            return Err(LmmError::TooFewObservations {
                n_obs: n,
                n_fixed: p,
            });
        }
        if self.group_labels.len() < 2 {
            return Err(LmmError::TooFewGroups {
                grouping: self.grouping_name.clone(),
                n_groups: self.group_labels.len(),
            });
        }
        Ok(())
    }

    /// Builds the design of `formula` on `data`.
    pub fn build(data: &DataFrame, formula: &Formula) -> Result<Design, LmmError> {
        let response_text = data.require(&formula.response)?;
        let grouping_text = data.require(&formula.grouping)?;
        let term_columns: Vec<&[String]> = formula
            .fixed
            .iter()
            .map(|t| data.require(&t.column))
            .collect::<Result<_, _>>()?;
        for (name, column) in std::iter::once((&formula.response, response_text))
            .chain(std::iter::once((&formula.grouping, grouping_text)))
            .chain(
                formula
                    .fixed
                    .iter()
                    .map(|t| &t.column)
                    .zip(term_columns.iter().copied()),
            )
        {
            if let Some(row) = column.iter().position(|v| is_missing(v)) {
                return Err(LmmError::MissingValue {
                    column: name.clone(),
                    row: row + 1,
                });
            }
        }

        let response = numeric_column(&formula.response, response_text)?;
        let n = response.len();
        if n == 0 {
            return Err(LmmError::TooFewObservations {
                n_obs: 0,
                n_fixed: 1 + formula.fixed.len(),
            });
        }
        let first = response.first().copied().unwrap_or(0.0);
        if response.iter().all(|&v| v == first) {
            return Err(LmmError::ZeroVariance {
                column: formula.response.clone(),
                value: first,
            });
        }

        let group_labels = sorted_levels(grouping_text);
        if group_labels.len() < 2 {
            return Err(LmmError::TooFewGroups {
                grouping: formula.grouping.clone(),
                n_groups: group_labels.len(),
            });
        }
        let group_of_row = level_indices(grouping_text, &group_labels);

        let mut columns: Vec<Vec<f64>> = vec![vec![1.0; n]];
        let mut term_names = vec!["Intercept".to_string()];
        for (term, values) in formula.fixed.iter().zip(term_columns) {
            add_term(term, values, &mut columns, &mut term_names)?;
        }
        let p = columns.len();
        if n <= p {
            return Err(LmmError::TooFewObservations {
                n_obs: n,
                n_fixed: p,
            });
        }
        check_rank(&columns, &term_names)?;
        let fixed = DMatrix::from_fn(n, p, |i, j| {
            columns
                .get(j)
                .and_then(|c| c.get(i))
                .copied()
                .unwrap_or(0.0)
        });
        Ok(Design {
            response_name: formula.response.clone(),
            grouping_name: formula.grouping.clone(),
            response,
            fixed,
            term_names,
            group_of_row,
            group_labels,
        })
    }
}

/// Empty and `NA` fields are missing in every column (pandas' defaults
/// that are not numbers; `NaN` is read as a number and refused as
/// non-finite).
fn is_missing(value: &str) -> bool {
    value.is_empty() || value == "NA"
}

fn parse_number(value: &str) -> Option<f64> {
    value.parse::<f64>().ok()
}

fn numeric_column(name: &str, values: &[String]) -> Result<Vec<f64>, LmmError> {
    values
        .iter()
        .enumerate()
        .map(|(i, v)| match parse_number(v) {
            Some(x) if x.is_finite() => Ok(x),
            Some(_) => Err(LmmError::NonFinite {
                column: name.to_string(),
                row: i + 1,
                value: v.clone(),
            }),
            None => Err(LmmError::NotNumeric {
                column: name.to_string(),
                row: i + 1,
                value: v.clone(),
            }),
        })
        .collect()
}

/// Distinct values, sorted numerically if all are finite numbers (ties by
/// text), else by text (byte order, as Python sorts str).
fn sorted_levels(values: &[String]) -> Vec<String> {
    let mut levels: Vec<String> = values.to_vec();
    levels.sort();
    levels.dedup();
    let numbers: Option<Vec<f64>> = levels
        .iter()
        .map(|l| parse_number(l).filter(|x| x.is_finite()))
        .collect();
    if let Some(numbers) = numbers {
        let mut paired: Vec<(f64, String)> = numbers.into_iter().zip(levels).collect();
        paired.sort_by(|a, b| a.0.total_cmp(&b.0).then_with(|| a.1.cmp(&b.1)));
        levels = paired.into_iter().map(|(_, l)| l).collect();
    }
    levels
}

/// Index of each value in `levels` (a hash map: O(n), not O(n G)).
fn level_indices(values: &[String], levels: &[String]) -> Vec<usize> {
    let index: std::collections::HashMap<&str, usize> = levels
        .iter()
        .enumerate()
        .map(|(i, l)| (l.as_str(), i))
        .collect();
    values
        .iter()
        .map(|v| index.get(v.as_str()).copied().unwrap_or(0))
        .collect()
}

fn add_term(
    term: &FixedTerm,
    values: &[String],
    columns: &mut Vec<Vec<f64>>,
    names: &mut Vec<String>,
) -> Result<(), LmmError> {
    let all_numeric = values.iter().all(|v| parse_number(v).is_some());
    let reference = match &term.kind {
        TermKind::Auto if all_numeric => {
            columns.push(numeric_column(&term.column, values)?);
            names.push(term.label.clone());
            return Ok(());
        }
        TermKind::Auto => None,
        TermKind::Categorical { reference } => reference.clone(),
    };
    let levels = sorted_levels(values);
    if levels.len() < 2 {
        return Err(LmmError::SingleLevel {
            factor: term.column.clone(),
            level: levels.first().cloned().unwrap_or_default(),
        });
    }
    let reference = match reference {
        None => levels.first().cloned().unwrap_or_default(),
        Some(r) if levels.contains(&r) => r,
        Some(r) => {
            return Err(LmmError::UnknownLevel {
                factor: term.column.clone(),
                level: r,
                levels,
            })
        }
    };
    for level in levels.iter().filter(|l| **l != reference) {
        columns.push(
            values
                .iter()
                .map(|v| if v == level { 1.0 } else { 0.0 })
                .collect(),
        );
        names.push(format!("{}[T.{}]", term.label, level));
    }
    Ok(())
}

/// Modified Gram-Schmidt with reorthogonalisation: the first column whose
/// part orthogonal to the earlier ones is below the tolerance (relative to
/// its norm) is collinear.
fn check_rank(columns: &[Vec<f64>], names: &[String]) -> Result<(), LmmError> {
    let mut basis: Vec<Vec<f64>> = Vec::with_capacity(columns.len());
    for (j, column) in columns.iter().enumerate() {
        let norm0 = column.iter().map(|v| v * v).sum::<f64>().sqrt();
        let mut v = column.clone();
        for _pass in 0..2 {
            for q in &basis {
                let dot: f64 = q.iter().zip(&v).map(|(a, b)| a * b).sum();
                v.iter_mut().zip(q).for_each(|(vi, qi)| *vi -= dot * qi);
            }
        }
        let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        if norm.is_nan() || norm <= COLLINEARITY_TOLERANCE * norm0 || norm0 == 0.0 {
            return Err(LmmError::Collinear {
                term: names.get(j).cloned().unwrap_or_default(),
                rank: basis.len(),
                n_fixed: columns.len(),
            });
        }
        v.iter_mut().for_each(|x| *x /= norm);
        basis.push(v);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stats::csv::read_csv;

    fn design(csv: &str, formula: &str) -> Result<Design, LmmError> {
        Design::build(&read_csv(csv)?, &Formula::parse(formula)?)
    }

    #[test]
    fn treatment_coding_with_sorted_and_overridden_reference() {
        let csv = "y,C,S,G\n1,shoe,R,a\n2,bare,L,a\n3,insole,R,b\n4,shoe,L,b\n5,bare,R,c\n";
        let d = design(csv, "y ~ 1 + C + S + (1|G)").unwrap();
        assert_eq!(
            d.term_names,
            ["Intercept", "C[T.insole]", "C[T.shoe]", "S[T.R]"]
        );
        assert_eq!(d.fixed.column(1).as_slice(), &[0.0, 0.0, 1.0, 0.0, 0.0]);
        assert_eq!(d.fixed.column(3).as_slice(), &[1.0, 0.0, 1.0, 0.0, 1.0]);
        assert_eq!(d.group_of_row, [0, 0, 1, 1, 2]);
        let d = design(csv, "y ~ C(C, Treatment('shoe')) + (1|G)").unwrap();
        assert_eq!(
            d.term_names,
            [
                "Intercept",
                "C(C, Treatment('shoe'))[T.bare]",
                "C(C, Treatment('shoe'))[T.insole]"
            ]
        );
    }

    #[test]
    fn numeric_levels_sort_numerically() {
        let csv = "y,k,G\n1,10,a\n2,9,a\n3,100,b\n4,9,b\n";
        let d = design(csv, "y ~ C(k) + (1|G)").unwrap();
        assert_eq!(d.term_names, ["Intercept", "C(k)[T.10]", "C(k)[T.100]"]);
        // Bare numeric column: a covariate.
        let d = design(csv, "y ~ k + (1|G)").unwrap();
        assert_eq!(d.term_names, ["Intercept", "k"]);
        assert_eq!(d.fixed.column(1).as_slice(), &[10.0, 9.0, 100.0, 9.0]);
    }

    #[test]
    fn degenerate_data_is_refused_by_name() {
        let f = "y ~ 1 + C + (1|G)";
        assert!(matches!(
            design("y,C,G\n1,a,s1\n2,b,s1\n3,a,s1\n", f),
            Err(LmmError::TooFewGroups { n_groups: 1, .. })
        ));
        assert!(matches!(
            design("y,C,G\n1,a,s1\n2,a,s2\n3,a,s1\n", f),
            Err(LmmError::SingleLevel { ref level, .. }) if level == "a"
        ));
        assert!(matches!(
            design("y,C,G\n2,a,s1\n2,b,s2\n2,a,s1\n", f),
            Err(LmmError::ZeroVariance { value, .. }) if value == 2.0
        ));
        assert!(matches!(
            design("y,C,G\n1,a,s1\n,b,s2\n3,a,s1\n", f),
            Err(LmmError::MissingValue { row: 2, .. })
        ));
        assert!(matches!(
            design("y,C,G\n1,a,s1\nNaN,b,s2\n3,a,s1\n", f),
            Err(LmmError::NonFinite { row: 2, .. })
        ));
        assert!(matches!(
            design("y,C,G\n1,a,s1\nx,b,s2\n3,a,s1\n", f),
            Err(LmmError::NotNumeric { row: 2, .. })
        ));
        assert!(matches!(
            design("y,C,G\n1,a,s1\n2,b,s2\n3,a,s1\n", "y ~ D + (1|G)"),
            Err(LmmError::UnknownColumn { ref name, .. }) if name == "D"
        ));
        assert!(matches!(
            design(
                "y,C,G\n1,a,s1\n2,b,s2\n3,a,s1\n",
                "y ~ C(C, Treatment('z')) + (1|G)"
            ),
            Err(LmmError::UnknownLevel { .. })
        ));
        assert!(matches!(
            design("y,C,G\n1,a,s1\n2,b,s2\n", f),
            Err(LmmError::TooFewObservations {
                n_obs: 2,
                n_fixed: 2
            })
        ));
        // D duplicates C's contrast: collinear, named.
        let csv = "y,C,D,G\n1,a,u,s1\n2,b,v,s2\n3,a,u,s1\n5,b,v,s2\n";
        assert!(matches!(
            design(csv, "y ~ C + D + (1|G)"),
            Err(LmmError::Collinear { ref term, rank: 2, n_fixed: 3 }) if term == "D[T.v]"
        ));
        // A constant covariate is collinear with the intercept.
        let csv = "y,x,G\n1,3,s1\n2,3,s2\n3,3,s1\n";
        assert!(matches!(
            design(csv, "y ~ x + (1|G)"),
            Err(LmmError::Collinear { rank: 1, .. })
        ));
    }
}
