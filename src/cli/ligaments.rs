//! `podokin ligaments`: each ligament's elongation over a trial directory's
//! stance, with its file I/O (the science is `crate::ligaments`).

use std::path::PathBuf;

use clap::Args;

use crate::ligaments::elongation_over_stance;
use crate::model::KinematicsWorkspace;
use crate::moments::coordinates_from_mot;

/// `ligaments` flags.
#[derive(Debug, Clone, Args)]
pub struct LigamentsArgs {
    /// Trial directory: `kinematics.mot` (as `podokin estimate` writes it)
    /// or else `truth.mot` (as `podokin synth` writes it), and
    /// `metadata.json` for the side when present (else the right foot).
    #[arg(long)]
    pub trial: PathBuf,
    /// `builtin` (the trial's side) or an OpenSim `.osim` file.
    #[arg(long, default_value = "builtin")]
    pub model: String,
    /// Output JSON ([`crate::ligaments::LigamentElongations`]).
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs `podokin ligaments`; returns a one-paragraph summary.
pub fn run_ligaments(a: &LigamentsArgs) -> Result<String, String> {
    let dir = &a.trial;
    let read = |name: &str| -> Result<Vec<u8>, String> {
        let p = dir.join(name);
        std::fs::read(&p).map_err(|e| format!("{}: {e}", p.display()))
    };
    let side = if dir.join("metadata.json").exists() {
        crate::upload_metadata::parse_metadata(&read("metadata.json")?)
            .map_err(|e| format!("metadata.json: {e}"))?
            .side
    } else {
        crate::recording::Side::R
    };
    let model = match a.model.as_str() {
        "builtin" => crate::model::builtin_for_side(side),
        path => super::load_model(path)?,
    };
    let motion_file = super::moments::motion_file(dir);
    let table = crate::formats::read_mot(&read(motion_file)?).map_err(|e| format!("{motion_file}: {e}"))?;
    let q = coordinates_from_mot(&model, &table).map_err(|e| format!("{motion_file}: {e}"))?;
    let mut kin = KinematicsWorkspace::new(&model);
    let result = elongation_over_stance(&model, q.iter().map(|f| f.as_slice()), &mut kin)
        .map_err(|e| format!("{motion_file}: {e}"))?;
    let json = serde_json::to_vec_pretty(&result).map_err(|e| e.to_string())?;
    std::fs::write(&a.out, json).map_err(|e| format!("{}: {e}", a.out.display()))?;
    let top = result
        .ligaments
        .iter()
        .max_by(|x, y| x.peak_pct.total_cmp(&y.peak_pct))
        .map(|l| format!("largest {} {:+.1} %", l.name, l.peak_pct))
        .unwrap_or_default();
    Ok(format!(
        "{}: {} ligaments over {} frames from {motion_file}; {top}; {} above {} %; written to {}",
        dir.display(),
        result.ligaments.len(),
        result.frames,
        result.flagged.len(),
        result.rupture_threshold_pct,
        a.out.display()
    ))
}
