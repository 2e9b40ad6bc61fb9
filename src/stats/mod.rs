//! stats: under construction (see issues).
