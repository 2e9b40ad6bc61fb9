//! insoles: under construction (see issues).
