//! The `podokin` binary: see [`podokin::cli`].
fn main() {}
