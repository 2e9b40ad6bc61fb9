//! Writes `podokin::insoles::opensim::case`'s files into a folder and runs
//! tests/python/opensim_stance.py on them (shared by
//! tests/insoles_opensim.rs and benches/dynamics.rs).

use std::path::Path;
use std::process::Command;

/// Writes the case of `pred`'s stance (`podokin::insoles::opensim::case`)
/// into `dir` (created if missing) and answers what it holds.
pub fn write_case(
    pred: &podokin::insoles::Prediction<'_>,
    insole: Option<podokin::insoles::Insole>,
    mode: podokin::insoles::ControllerMode,
    end_time_s: Option<f64>,
    dir: &Path,
) -> Result<podokin::insoles::opensim::CaseSummary, String> {
    let case = podokin::insoles::opensim::case(pred, insole, mode, end_time_s).map_err(|e| e.to_string())?;
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    for (name, text) in &case.files {
        std::fs::write(dir.join(name), text).map_err(|e| format!("{}: {e}", dir.join(name).display()))?;
    }
    Ok(case.summary)
}

/// What the script printed, and its trajectory.
pub struct OpensimStance {
    /// The script's JSON line.
    pub report: serde_json::Value,
    /// q per frame (podokin's coordinate order), from opensim_q.csv.
    pub q: Vec<Vec<f64>>,
}

#[allow(dead_code)] // used by benches/dynamics.rs, not by every test that includes this file
/// The reference python without panicking: `Err(reason)` when it cannot be
/// had (PODOKIN_SKIP_PYTHON=1, ensure_venv.sh failing).
pub fn find_python() -> Result<String, String> {
    if std::env::var("PODOKIN_SKIP_PYTHON").as_deref() == Ok("1") {
        return Err("PODOKIN_SKIP_PYTHON=1".into());
    }
    if let Ok(p) = std::env::var("PODOKIN_PYTHON") {
        return Ok(p);
    }
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/python/ensure_venv.sh");
    let out = Command::new("bash")
        .arg(script)
        .output()
        .map_err(|e| format!("cannot run ensure_venv.sh: {e}"))?;
    if !out.status.success() {
        return Err(format!(
            "ensure_venv.sh failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    let path = String::from_utf8_lossy(&out.stdout)
        .lines()
        .last()
        .unwrap_or("")
        .trim()
        .to_string();
    if path.is_empty() {
        return Err("ensure_venv.sh printed no python path".into());
    }
    Ok(path)
}

/// Runs tests/python/opensim_stance.py on `dir` with `extra` arguments
/// and returns its last JSON line (`what` names the mode in errors).
fn script_json(
    python: &str,
    dir: &Path,
    extra: &[String],
    what: &str,
) -> Result<serde_json::Value, String> {
    let out = Command::new(python)
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/python/opensim_stance.py"
        ))
        .arg(dir)
        .args(extra)
        .output()
        .map_err(|e| format!("cannot run {python}: {e}"))?;
    if !out.status.success() {
        return Err(format!(
            "{what} failed: {}\n{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        ));
    }
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout
        .lines()
        .rev()
        .find(|l| l.trim_start().starts_with('{'))
        .ok_or_else(|| format!("no JSON line in the output: {stdout}"))?;
    serde_json::from_str(line).map_err(|e| format!("bad JSON line {line}: {e}"))
}

/// Runs the script on `dir` (optionally only up to `end_time_s`).
pub fn run(python: &str, dir: &Path, end_time_s: Option<f64>) -> Result<OpensimStance, String> {
    let extra: Vec<String> = end_time_s.iter().map(|t| format!("{t}")).collect();
    let report = script_json(python, dir, &extra, "opensim_stance.py")?;
    let text = std::fs::read_to_string(dir.join("opensim_q.csv"))
        .map_err(|e| format!("opensim_q.csv: {e}"))?;
    let mut q = Vec::new();
    for l in text.lines().skip(1) {
        let row: Result<Vec<f64>, _> = l
            .split(',')
            .skip(1)
            .map(|x| x.trim().parse::<f64>())
            .collect();
        q.push(row.map_err(|e| format!("opensim_q.csv: {e}"))?);
    }
    Ok(OpensimStance { report, q })
}

/// The script's `check` mode on `dir`: its JSON line (generalised forces
/// at the reference states, OpenSim against podokin).
#[allow(dead_code)] // used by benches/dynamics.rs and tests/insoles_opensim.rs
pub fn check(python: &str, dir: &Path) -> Result<serde_json::Value, String> {
    script_json(
        python,
        dir,
        &["check".to_string()],
        "opensim_stance.py check",
    )
}
