//! contact: under construction (see issues).
