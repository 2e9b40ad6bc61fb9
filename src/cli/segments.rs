//! `podokin model inertia`: segment mass properties from a folder of
//! tetrahedral meshes, with its file I/O (the science is
//! `crate::model::segments`, the reader `crate::formats::vtk_mesh`).

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::formats::vtk_mesh::{read_vtk_tet_mesh, TetMesh};
use crate::model::segments::{segment_properties, DensityOptions, SegmentProperties};

/// What `podokin model inertia` writes.
#[derive(Debug, Serialize)]
pub struct SegmentsFile {
    /// The frame the centres of mass and tensors are in.
    pub frame: &'static str,
    /// The options used.
    pub options: DensityOptions,
    /// One per segment, by body name.
    pub segments: Vec<SegmentProperties>,
}

/// The meshes of a folder: per body `BODY.vtk` (bone, greyscale per
/// element) and optionally `BODY_soft.vtk` (soft tissue), sorted by body.
fn mesh_files(dir: &Path) -> Result<Vec<(String, PathBuf, Option<PathBuf>)>, String> {
    let entries = std::fs::read_dir(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let mut bodies = Vec::new();
    for entry in entries {
        let path = entry.map_err(|e| format!("{}: {e}", dir.display()))?.path();
        let Some(name) = path.file_name().and_then(|n| n.to_str()) else { continue };
        let Some(body) = name.strip_suffix(".vtk") else { continue };
        if body.ends_with("_soft") {
            continue;
        }
        let soft = dir.join(format!("{body}_soft.vtk"));
        bodies.push((body.to_string(), path.clone(), soft.exists().then_some(soft)));
    }
    bodies.sort();
    if bodies.is_empty() {
        return Err(format!("{}: no BODY.vtk bone meshes", dir.display()));
    }
    Ok(bodies)
}

fn read_mesh(path: &Path, metres_per_unit: f64) -> Result<TetMesh, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    read_vtk_tet_mesh(&bytes, metres_per_unit).map_err(|e| format!("{}: {e}", path.display()))
}

/// The segment properties of every mesh in `meshes`, with a summary line
/// per segment (`podokin model inertia`, and `model build --meshes`).
pub fn properties_of_meshes(meshes: &Path, units: &str, opts: &DensityOptions) -> Result<(Vec<SegmentProperties>, String), String> {
    let metres_per_unit = match units {
        "mm" => 1e-3,
        "m" => 1.0,
        other => return Err(format!("--units {other}: expected mm or m")),
    };
    let mut segments = Vec::new();
    let mut summary = String::new();
    for (body, bone_path, soft_path) in mesh_files(meshes)? {
        let bone = read_mesh(&bone_path, metres_per_unit)?;
        let soft = soft_path.as_deref().map(|p| read_mesh(p, metres_per_unit)).transpose()?;
        let s = segment_properties(&body, &bone, soft.as_ref(), opts).map_err(|e| e.to_string())?;
        let p = s.principal_moments_kg_m2;
        summary.push_str(&format!(
            "{body}: {:.4} kg ({} bone, {} soft-tissue elements), principal moments {:.3e} {:.3e} {:.3e} kg m^2{}{}\n",
            s.total.mass_kg,
            bone.tets.len(),
            soft.as_ref().map_or(0, |m| m.tets.len()),
            p[0],
            p[1],
            p[2],
            s.floor.as_ref().map_or(String::new(), |f| format!("; the floor {} kg m^2 raised {} of them", f.floor_kg_m2, f.raised)),
            if s.density.uniform_greyscale { "; uniform greyscale: one bone density (eq. 3.2 singular)" } else { "" },
        ));
        segments.push(s);
    }
    Ok((segments, summary))
}

/// Runs `podokin model inertia`; returns a summary, one line per segment.
pub fn run_inertia(meshes: &Path, units: &str, opts: DensityOptions, out: &Path) -> Result<String, String> {
    let (segments, mut summary) = properties_of_meshes(meshes, units, &opts)?;
    let file = SegmentsFile { frame: "scan (the meshes' own coordinates, in m)", options: opts, segments };
    let json = serde_json::to_vec_pretty(&file).map_err(|e| e.to_string())?;
    std::fs::write(out, json).map_err(|e| format!("{}: {e}", out.display()))?;
    summary.push_str(&format!("written to {}", out.display()));
    Ok(summary)
}
