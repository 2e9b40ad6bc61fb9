//! Tetrahedral volume meshes of bones and soft tissue (issue 20 item 2): a
//! legacy VTK unstructured grid (`DATASET UNSTRUCTURED_GRID`, ASCII or
//! binary) of tetrahedra (`CELL_TYPES` 10), with an optional cell scalar of
//! the CT greyscale in Hounsfield units (named `HU`, or the file's only cell
//! scalar). Parsed with the `vtkio` crate (legacy reader only), under a size
//! cap and `catch_unwind`, so a malformed file is an error, never a panic.
//!
//! Coordinates are converted to metres from the unit the caller names (CT
//! software exports millimetres).

use nalgebra::Point3;

use super::ParseError;

/// Largest mesh file read, bytes (a bone's tetrahedral mesh from CT is a few
/// MB; 256 MB holds ~5 million tetrahedra in ASCII).
pub const MAX_MESH_BYTES: usize = 256 << 20;

/// A tetrahedral mesh, coordinates in metres.
#[derive(Debug, Clone, PartialEq)]
pub struct TetMesh {
    /// Vertex positions, m, in the scan's frame.
    pub points: Vec<Point3<f64>>,
    /// Each tetrahedron's four vertex indices into `points`.
    pub tets: Vec<[usize; 4]>,
    /// Per tetrahedron, the CT greyscale, HU; `None` when the file has no
    /// cell scalar.
    pub hu: Option<Vec<f64>>,
}

/// Reads a legacy VTK unstructured grid of tetrahedra; `metres_per_unit`
/// converts its coordinates (0.001 for a file in mm).
pub fn read_vtk_tet_mesh(bytes: &[u8], metres_per_unit: f64) -> Result<TetMesh, ParseError> {
    if bytes.is_empty() {
        return Err(ParseError::file("empty mesh file"));
    }
    if bytes.len() > MAX_MESH_BYTES {
        return Err(ParseError::file(format!("mesh file of {} bytes; at most {MAX_MESH_BYTES}", bytes.len())));
    }
    if !bytes.starts_with(b"# vtk DataFile") {
        return Err(ParseError::at_line(1, "expected a legacy VTK file ('# vtk DataFile Version ...')"));
    }
    check_declared_counts(bytes)?;
    let parsed = std::panic::catch_unwind(|| vtkio::Vtk::parse_legacy_be(bytes))
        .map_err(|_| ParseError::file("the VTK reader could not parse this file"))?
        .map_err(|e| ParseError::file(format!("not a readable legacy VTK file ({e})")))?;
    let vtkio::model::DataSet::UnstructuredGrid { pieces, .. } = parsed.data else {
        return Err(ParseError::file("expected DATASET UNSTRUCTURED_GRID"));
    };
    let mut pieces = pieces.into_iter();
    let (Some(vtkio::model::Piece::Inline(piece)), None) = (pieces.next(), pieces.next()) else {
        return Err(ParseError::file("expected one inline unstructured grid"));
    };
    let piece = *piece;
    let points = points_in_metres(piece.points, metres_per_unit)?;
    let tets = tetrahedra(piece.cells, points.len())?;
    let hu = greyscale(piece.data.cell, tets.len())?;
    Ok(TetMesh { points, tets, hu })
}

fn points_in_metres(buf: vtkio::model::IOBuffer, metres_per_unit: f64) -> Result<Vec<Point3<f64>>, ParseError> {
    let xyz: Vec<f64> = buf.cast_into().ok_or_else(|| ParseError::file("POINTS: not numbers"))?;
    if xyz.len() % 3 != 0 {
        return Err(ParseError::file("POINTS: not a multiple of 3 values"));
    }
    xyz.chunks_exact(3)
        .enumerate()
        .map(|(i, p)| {
            if p.iter().all(|v| v.is_finite()) {
                Ok(Point3::new(p[0], p[1], p[2]) * metres_per_unit)
            } else {
                Err(ParseError::file(format!("POINTS: point {i} is not finite")))
            }
        })
        .collect()
}

fn tetrahedra(cells: vtkio::model::Cells, point_count: usize) -> Result<Vec<[usize; 4]>, ParseError> {
    let (connectivity, offsets) = match cells.cell_verts {
        vtkio::model::VertexNumbers::XML { connectivity, offsets } => (connectivity, offsets),
        vtkio::model::VertexNumbers::Legacy { num_cells, vertices } => legacy_cells(num_cells as usize, &vertices)?,
    };
    if offsets.len() != cells.types.len() {
        return Err(ParseError::file(format!("{} cells but {} CELL_TYPES", offsets.len(), cells.types.len())));
    }
    let mut tets = Vec::with_capacity(offsets.len());
    let mut start = 0usize;
    for (cell, (&end, ty)) in offsets.iter().zip(&cells.types).enumerate() {
        if *ty != vtkio::model::CellType::Tetra {
            return Err(ParseError::file(format!("cell {cell} is a {ty:?}; a volume mesh of tetrahedra (cell type 10) is expected")));
        }
        let end = end as usize;
        let ids = connectivity.get(start..end).filter(|ids| ids.len() == 4).ok_or_else(|| ParseError::file(format!("cell {cell}: a tetrahedron needs 4 points")))?;
        let mut tet = [0usize; 4];
        for (slot, &id) in tet.iter_mut().zip(ids) {
            *slot = usize::try_from(id).ok().filter(|&i| i < point_count).ok_or_else(|| {
                ParseError::file(format!("cell {cell}: point {id} out of range (the file has {point_count} points)"))
            })?;
        }
        tets.push(tet);
        start = end;
    }
    if tets.is_empty() {
        return Err(ParseError::file("no cells: a volume mesh of tetrahedra is expected"));
    }
    Ok(tets)
}

/// The legacy `CELLS` list (`n i_1 .. i_n` per cell) as connectivity and
/// end offsets, checked (vtkio's own conversion asserts).
fn legacy_cells(num_cells: usize, vertices: &[u32]) -> Result<(Vec<u64>, Vec<u64>), ParseError> {
    let mut connectivity = Vec::with_capacity(vertices.len().saturating_sub(num_cells));
    let mut offsets = Vec::with_capacity(num_cells.min(vertices.len()));
    let mut rest = vertices;
    while let Some((&n, tail)) = rest.split_first() {
        let ids = tail.get(..n as usize).ok_or_else(|| ParseError::file(format!("CELLS: cell {} lists {n} points, the list ends first", offsets.len())))?;
        connectivity.extend(ids.iter().map(|&i| u64::from(i)));
        offsets.push(connectivity.len() as u64);
        rest = &tail[n as usize..];
    }
    if offsets.len() != num_cells {
        return Err(ParseError::file(format!("CELLS: {num_cells} cells declared, {} listed", offsets.len())));
    }
    Ok((connectivity, offsets))
}

/// Rejects a header whose declared count could not fit in the file (at
/// least 2 bytes per value), before the reader sizes buffers by it.
fn check_declared_counts(bytes: &[u8]) -> Result<(), ParseError> {
    for (i, line) in bytes.split(|&b| b == b'\n').enumerate() {
        let Ok(text) = std::str::from_utf8(line) else { continue };
        let mut words = text.split_whitespace();
        let (per_item, keyword) = match words.next() {
            Some(k @ "POINTS") => (3, k),
            Some(k @ ("CELLS" | "CELL_TYPES" | "CELL_DATA" | "POINT_DATA")) => (1, k),
            _ => continue,
        };
        let Some(count) = words.next().and_then(|w| w.parse::<u64>().ok()) else {
            return Err(ParseError::at_line(i + 1, format!("{keyword}: expected a count")));
        };
        if count.saturating_mul(per_item * 2) > bytes.len() as u64 {
            return Err(ParseError::at_line(i + 1, format!("{keyword} {count}: more values than the file can hold")));
        }
    }
    Ok(())
}

fn greyscale(cell_data: Vec<vtkio::model::Attribute>, cells: usize) -> Result<Option<Vec<f64>>, ParseError> {
    let scalars: Vec<vtkio::model::DataArray> = cell_data
        .into_iter()
        .filter_map(|a| match a {
            vtkio::model::Attribute::DataArray(d) if matches!(d.elem, vtkio::model::ElementType::Scalars { num_comp: 1, .. }) => Some(d),
            _ => None,
        })
        .collect();
    let chosen = match scalars.iter().position(|d| d.name.eq_ignore_ascii_case("hu")) {
        Some(i) => scalars.into_iter().nth(i),
        None if scalars.len() <= 1 => scalars.into_iter().next(),
        None => return Err(ParseError::file("several cell scalars and none named HU")),
    };
    let Some(d) = chosen else { return Ok(None) };
    let hu: Vec<f64> = d.data.cast_into().ok_or_else(|| ParseError::file(format!("CELL_DATA {}: not numbers", d.name)))?;
    if hu.len() != cells {
        return Err(ParseError::file(format!("CELL_DATA {}: {} values for {cells} cells", d.name, hu.len())));
    }
    if let Some(i) = hu.iter().position(|v| !v.is_finite()) {
        return Err(ParseError::file(format!("CELL_DATA {}: cell {i} is not finite", d.name)));
    }
    Ok(Some(hu))
}

/// Writes a mesh as a legacy ASCII VTK unstructured grid, coordinates
/// divided by `metres_per_unit` (for fixtures and round trips).
pub fn write_vtk_tet_mesh(mesh: &TetMesh, metres_per_unit: f64) -> String {
    use std::fmt::Write;
    let mut s = String::from("# vtk DataFile Version 2.0\npodokin tetrahedral mesh\nASCII\nDATASET UNSTRUCTURED_GRID\n");
    let _ = writeln!(s, "POINTS {} double", mesh.points.len());
    for p in &mesh.points {
        let _ = writeln!(s, "{:e} {:e} {:e}", p.x / metres_per_unit, p.y / metres_per_unit, p.z / metres_per_unit);
    }
    let _ = writeln!(s, "CELLS {} {}", mesh.tets.len(), 5 * mesh.tets.len());
    for t in &mesh.tets {
        let _ = writeln!(s, "4 {} {} {} {}", t[0], t[1], t[2], t[3]);
    }
    let _ = writeln!(s, "CELL_TYPES {}", mesh.tets.len());
    for _ in &mesh.tets {
        s.push_str("10\n");
    }
    if let Some(hu) = &mesh.hu {
        let _ = writeln!(s, "CELL_DATA {}\nSCALARS HU double 1\nLOOKUP_TABLE default", hu.len());
        for v in hu {
            let _ = writeln!(s, "{v:e}");
        }
    }
    s
}
