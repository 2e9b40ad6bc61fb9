//! estimator: under construction (see issues).
