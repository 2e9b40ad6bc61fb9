//! `podokin moments`: joint moments of a trial directory, with its file
//! I/O (the science is `crate::moments`).

use std::path::Path;

use crate::moments::{coordinates_from_mot, joint_moments, MomentOptions, PressureInput};

/// `podokin moments --trial DIR --body-mass KG --out FILE.json`: reads a
/// synth-like trial directory (`pressure.apd`, `grf.mot`, the coordinates
/// from `kinematics.mot` when present, else `truth.mot`, and
/// `metadata.json` for side, plate pose and pressure start when present,
/// else right foot, default pose, start 0), computes [`joint_moments`] with
/// the masks of [`crate::pressure::analyse`] and writes it as JSON to `out`.
/// Returns a one-paragraph summary.
pub fn run_moments_cli(trial_dir: &Path, body_mass_kg: f64, out: &Path) -> Result<String, String> {
    let read = |name: &str| -> Result<Vec<u8>, String> {
        let p = trial_dir.join(name);
        std::fs::read(&p).map_err(|e| format!("{}: {e}", p.display()))
    };
    let input = |file: &str, e: &dyn std::fmt::Display| format!("{file}: {e}");
    let meta = if trial_dir.join("metadata.json").exists() {
        Some(
            crate::upload_metadata::parse_metadata(&read("metadata.json")?)
                .map_err(|e| input("metadata.json", &e))?,
        )
    } else {
        None
    };
    let side = meta
        .as_ref()
        .map(|m| m.side)
        .unwrap_or(crate::recording::Side::R);
    let pressure = crate::formats::read_pressure(
        &read("pressure.apd")?,
        meta.as_ref()
            .and_then(|m| m.units.get("pressure").map(|s| s.as_str())),
    )
    .map_err(|e| input("pressure.apd", &e))?
    .recording;
    let analysis_opts = match &meta {
        Some(m) => crate::analysis::analysis_options(m),
        None => crate::pressure::AnalysisOptions::for_side(side),
    };
    let analysis = crate::pressure::analyse(&pressure, &analysis_opts)
        .map_err(|e| input("pressure.apd", &e))?;
    let forces = crate::formats::read_forces(&read("grf.mot")?, None)
        .map_err(|e| input("grf.mot", &e))?
        .forces;
    let motion_file = motion_file(trial_dir);
    let table =
        crate::formats::read_mot(&read(motion_file)?).map_err(|e| input(motion_file, &e))?;
    let model = crate::model::builtin_for_side(side);
    let q = coordinates_from_mot(&model, &table).map_err(|e| e.to_string())?;
    let p = PressureInput {
        recording: &pressure,
        masks: &analysis.masks,
        plate_pose: meta.as_ref().map(|m| m.plate_pose).unwrap_or_default(),
        pressure_start_s: meta.as_ref().map(|m| m.pressure_start_s).unwrap_or(0.0),
    };
    let result = joint_moments(
        &model,
        &q,
        &table.times_s,
        &forces,
        &p,
        body_mass_kg,
        &MomentOptions::default(),
    )
    .map_err(|e| e.to_string())?;
    let json = serde_json::to_vec_pretty(&result).map_err(|e| input("output", &e))?;
    std::fs::write(out, json).map_err(|e| format!("{}: {e}", out.display()))?;
    let peak = result
        .stance_extremes_nm_per_kg
        .get("ankle_plantarflexion")
        .map(|e| e[1])
        .unwrap_or(f64::NAN);
    Ok(format!(
        "{}: {} frames from {motion_file}, peak ankle plantarflexion moment {peak:.3} N m/kg over stance, written to {}\n",
        trial_dir.display(),
        result.times_s.len(),
        out.display()
    ))
}

/// The motion of a trial directory: `kinematics.mot` (as `podokin
/// estimate` writes it) when present, else `truth.mot` (`podokin synth`).
pub(crate) fn motion_file(dir: &Path) -> &'static str {
    if dir.join("kinematics.mot").exists() {
        "kinematics.mot"
    } else {
        "truth.mot"
    }
}
