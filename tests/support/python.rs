//! The reference python (OpenSim 4.6, statsmodels) for tests that compare
//! against them: `$PODOKIN_PYTHON`, else the venv that
//! `tests/python/ensure_venv.sh` creates (it prints the python path last).
//! `PODOKIN_SKIP_PYTHON=1` skips, printing that it did; anything else that
//! fails to give a python is a test failure, not a silent skip.

use std::process::Command;

/// The python path, or None (with a printed SKIPPED line) when skipping.
pub fn reference_python(what: &str) -> Option<String> {
    if std::env::var("PODOKIN_SKIP_PYTHON").as_deref() == Ok("1") {
        println!("SKIPPED: PODOKIN_SKIP_PYTHON=1, {what} not checked");
        return None;
    }
    if let Ok(p) = std::env::var("PODOKIN_PYTHON") {
        return Some(p);
    }
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/python/ensure_venv.sh");
    let out = Command::new("bash").arg(script).output().expect("run tests/python/ensure_venv.sh");
    assert!(out.status.success(), "ensure_venv.sh failed: {}", String::from_utf8_lossy(&out.stderr));
    let path = String::from_utf8_lossy(&out.stdout).lines().last().unwrap_or("").trim().to_string();
    assert!(!path.is_empty(), "ensure_venv.sh printed no python path");
    Some(path)
}
