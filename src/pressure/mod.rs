//! pressure: under construction (see issues).
