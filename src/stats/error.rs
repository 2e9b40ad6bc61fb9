//! Errors of the linear mixed model: every degenerate input is named, with
//! the data that shows why, instead of a NaN in the output.

/// Why a data set, formula or fit was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error, serde::Serialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum LmmError {
    /// The CSV text is malformed at a 1-based line.
    #[error("CSV line {line}: {reason}")]
    Csv { line: usize, reason: String },

    /// The formula is outside the supported family
    /// `y ~ 1 + A + B + ... + (1 | G)`.
    #[error("formula {formula:?}: {reason}")]
    Formula { formula: String, reason: String },

    /// A column named in the formula is not in the data.
    #[error("unknown column {name:?} (columns: {available:?})")]
    UnknownColumn {
        name: String,
        available: Vec<String>,
    },

    /// An empty or NA field in a column the model uses (1-based data row,
    /// header excluded).
    #[error("missing value in column {column:?} at data row {row}")]
    MissingValue { column: String, row: usize },

    /// A NaN or infinite number in a column the model uses.
    #[error("non-finite value {value:?} in column {column:?} at data row {row}")]
    NonFinite {
        column: String,
        row: usize,
        value: String,
    },

    /// The response (or a numeric covariate) holds text.
    #[error("column {column:?} must be numeric; data row {row} holds {value:?}")]
    NotNumeric {
        column: String,
        row: usize,
        value: String,
    },

    /// The response does not vary: no variance to split.
    #[error("response {column:?} has zero variance (all values {value})")]
    ZeroVariance { column: String, value: f64 },

    /// Fewer than two groups: a random-intercept variance is not estimable.
    #[error("grouping {grouping:?} has {n_groups} group(s); at least 2 are needed")]
    TooFewGroups { grouping: String, n_groups: usize },

    /// A categorical fixed effect with one level has no contrast to estimate.
    #[error("factor {factor:?} has a single level {level:?}")]
    SingleLevel { factor: String, level: String },

    /// The requested reference level does not occur in the data.
    #[error("reference level {level:?} of factor {factor:?} not among its levels {levels:?}")]
    UnknownLevel {
        factor: String,
        level: String,
        levels: Vec<String>,
    },

    /// No more observations than fixed effects: no residual degrees of freedom.
    #[error("{n_obs} observations for {n_fixed} fixed effects; need more observations")]
    TooFewObservations { n_obs: usize, n_fixed: usize },

    /// A fixed-effect column is (numerically) a linear combination of the
    /// columns before it: the design matrix is rank deficient.
    #[error(
        "fixed effect {term:?} is collinear with the terms before it \
         (design rank {rank} < {n_fixed} columns)"
    )]
    Collinear {
        term: String,
        rank: usize,
        n_fixed: usize,
    },

    /// The fixed effects and the grouping explain the response exactly
    /// (zero residual variance): the variance ratio has no finite optimum.
    #[error(
        "residual variance vanishes: the response is fully explained by the fixed effects \
         and {grouping:?} (best variance ratio above {variance_ratio:e})"
    )]
    ZeroResidualVariance {
        grouping: String,
        variance_ratio: f64,
    },

    /// A hand-assembled [`super::Design`] whose parts do not fit together.
    #[error("inconsistent design: {reason}")]
    InvalidDesign { reason: String },

    /// The profiled likelihood was not finite at a variance ratio.
    #[error("profiled log-likelihood not finite at variance ratio {variance_ratio:e}")]
    NonFiniteLikelihood { variance_ratio: f64 },
}
