//! dynamics: under construction (see issues).
