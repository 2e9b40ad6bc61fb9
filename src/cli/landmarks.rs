//! `podokin model landmarks` and `podokin model build`: a model's landmarks
//! out, a patient's model in (the rules are `crate::model::landmarks`,
//! docs/model-building.md).

use std::path::Path;

use serde::Deserialize;

use crate::model::landmarks::{build_from_landmarks, landmarks_of, BuildOptions, LandmarkSet};
use crate::model::segments::{DensityOptions, SegmentProperties};

/// The part of `podokin model inertia`'s output the builder reads.
#[derive(Deserialize)]
struct MassesFile {
    segments: Vec<SegmentProperties>,
}

/// Runs `podokin model landmarks`: the model's landmarks as JSON (mm, lab frame).
pub fn run_landmarks(model: &str, out: &Path) -> Result<String, String> {
    let m = super::load_model(model)?;
    let set = landmarks_of(&m).map_err(|e| e.to_string())?;
    let json = serde_json::to_vec_pretty(&set).map_err(|e| e.to_string())?;
    std::fs::write(out, json).map_err(|e| format!("cannot write {}: {e}", out.display()))?;
    let count: usize = set.bodies.values().map(|b| b.len()).sum();
    Ok(format!("wrote {} ({count} landmarks on {} bones, {:?} foot)", out.display(), set.bodies.len(), set.side))
}

/// Reads a landmark file, naming the field that does not parse.
fn read_landmarks(path: &Path) -> Result<LandmarkSet, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    let de = &mut serde_json::Deserializer::from_str(&text);
    serde_path_to_error::deserialize(de).map_err(|e| format!("{}: {}: {}", path.display(), e.path(), e.inner()))
}

/// The mass properties for the builder: `--masses` (JSON of `model inertia`) or `--meshes`.
fn read_masses(masses: Option<&Path>, meshes: Option<&Path>, units: &str) -> Result<Option<Vec<SegmentProperties>>, String> {
    match (masses, meshes) {
        (Some(_), Some(_)) => Err("give --masses or --meshes, not both".into()),
        (Some(path), None) => {
            let text = std::fs::read_to_string(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
            let file: MassesFile = serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
            Ok(Some(file.segments))
        }
        (None, Some(dir)) => Ok(Some(super::segments::properties_of_meshes(dir, units, &DensityOptions::default())?.0)),
        (None, None) => Ok(None),
    }
}

/// What `podokin model build` reads.
pub struct BuildArgs<'a> {
    /// The landmark file.
    pub landmarks: &'a Path,
    /// `builtin` or an `.osim` reference model.
    pub model: &'a str,
    /// Degrees of freedom of the foot (8 or 15).
    pub dof: u32,
    /// `model inertia` JSON.
    pub masses: Option<&'a Path>,
    /// Folder of meshes for `model inertia`'s computation.
    pub meshes: Option<&'a Path>,
    /// The meshes' length unit.
    pub mesh_units: &'a str,
    /// Output `.osim`.
    pub out: &'a Path,
}

/// Runs `podokin model build`; returns a summary, one line per body.
pub fn run_build(args: BuildArgs) -> Result<String, String> {
    if args.dof != 8 && args.dof != 15 {
        return Err(format!("--dof {}: expected 8 (the thesis' Hicks axes) or 15 (three rotations per joint)", args.dof));
    }
    let set = read_landmarks(args.landmarks)?;
    let reference = super::load_model(args.model)?;
    let masses = read_masses(args.masses, args.meshes, args.mesh_units)?;
    let (model, report) = build_from_landmarks(&set, BuildOptions { reference: &reference, masses: masses.as_deref() })
        .map_err(|e| format!("{}: {e}", args.landmarks.display()))?;
    let model = if args.dof == 15 { crate::model::three_rotations_per_joint(&model).map_err(|e| e.to_string())? } else { model };
    std::fs::write(args.out, crate::model::export_osim(&model)).map_err(|e| format!("cannot write {}: {e}", args.out.display()))?;
    let mut summary = String::new();
    for b in &report.bodies {
        summary.push_str(&format!("{}: scale {:.4} of the reference, landmark fit RMS {:.2} mm, masses from the {}\n", b.body, b.scale, b.fit_rms_mm, b.masses_from));
    }
    summary.push_str(&format!("wrote {} ({} coordinates, {} markers, {} ligaments)", args.out.display(), model.coordinate_count(), model.markers().len(), model.ligaments().len()));
    Ok(summary)
}
