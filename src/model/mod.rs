//! model: under construction (see issues).
