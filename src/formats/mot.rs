//! OpenSim motion / storage tables (`.mot`, `.sto`): reader, writer, and
//! the ground-reaction reading of a GRF table.
//!
//! Layout (OpenSim `Storage` / `STOFileAdapter`): header lines (the first
//! is the table's name; `key=value` lines such as `version=1`, `nRows=`,
//! `nColumns=`, `inDegrees=yes|no`), the line `endheader`, a line of column
//! labels (first `time`), then rows of numbers separated by tabs or spaces.
//!
//! Rules: `nRows` and `nColumns`, when present, must match the table; every
//! row has exactly one value per column; time must increase. `NaN` values
//! are accepted in a table (OpenSim writes them); a GRF reading rejects
//! non-finite forces.

use super::{ForceUpload, ParseError};
use crate::recording::{ForcePlateSeries, ForceRecording};

/// An OpenSim motion/storage table: named columns, time first.
#[derive(Debug, Clone, PartialEq)]
pub struct MotTable {
    /// The table's name (header line 1).
    pub name: String,
    /// Column labels, excluding `time`.
    pub column_names: Vec<String>,
    /// Time of each row, s.
    pub times_s: Vec<f64>,
    /// `times_s.len() * column_names.len()` values, row-major.
    pub rows: Vec<f64>,
    /// The header's `inDegrees` flag (angles in degrees when true).
    pub in_degrees: bool,
}

/// The most columns a table may have; guards allocation.
pub const MAX_COLUMNS: usize = 100_000;

/// Below this vertical force, N, a plate's centre of pressure is treated as
/// undefined (`None`) and its free moment as zero: COP = M / F_vertical, so
/// the COP error from a plate's noise grows as 1 / F_vertical, and the real
/// running files show COPs metres off the plate at ~1 N. Our choice, below
/// the 20 N stance threshold of the pressure analysis so stance COP is
/// always kept.
pub const COP_MIN_VERTICAL_FORCE_N: f64 = 10.0;

use super::numbered_lines as lines;

/// What a `.mot` header says (before `endheader`).
struct MotHeader {
    name: String,
    n_rows: Option<usize>,
    n_cols: Option<usize>,
    in_degrees: bool,
    /// Line of `endheader`.
    end_line: usize,
}

/// Reads a `.mot` / `.sto` table.
pub fn read_mot(bytes: &[u8]) -> Result<MotTable, ParseError> {
    let text = super::utf8_text(bytes)?;
    let mut it = lines(text);
    let header = read_header(&mut it)?;
    let (label_ln, labels) = read_labels(&mut it, &header)?;
    let n = labels.len();
    let column_names: Vec<String> = labels[1..].iter().map(|s| s.to_string()).collect();
    let cap = header.n_rows.unwrap_or(0).min(bytes.len() / (2 * n) + 1);
    let mut times_s = Vec::with_capacity(cap);
    let mut rows = Vec::with_capacity(cap.saturating_mul(n - 1));
    let mut last_ln = label_ln;
    for (ln, line) in it {
        last_ln = ln;
        if line.trim().is_empty() {
            continue;
        }
        read_row(ln, line, n, &mut times_s, &mut rows)?;
        if let Some(r) = header.n_rows {
            if times_s.len() > r {
                return Err(ParseError::at_line(
                    ln,
                    format!("expected nRows = {r} rows; found more"),
                ));
            }
        }
    }
    if let Some(r) = header.n_rows {
        if times_s.len() != r {
            return Err(ParseError::at_line(
                last_ln,
                format!(
                    "expected nRows = {r} rows; the file ends after {}",
                    times_s.len()
                ),
            ));
        }
    }
    Ok(MotTable {
        name: header.name,
        column_names,
        times_s,
        rows,
        in_degrees: header.in_degrees,
    })
}

/// The header lines up to and including `endheader`.
fn read_header<'a>(it: &mut impl Iterator<Item = (usize, &'a str)>) -> Result<MotHeader, ParseError> {
    let mut h = MotHeader { name: String::new(), n_rows: None, n_cols: None, in_degrees: false, end_line: 0 };
    let mut saw_end = false;
    for (ln, line) in it.by_ref() {
        h.end_line = ln;
        let t = line.trim();
        if t.eq_ignore_ascii_case("endheader") {
            saw_end = true;
            break;
        }
        if let Some((k, v)) = t.split_once('=') {
            let (k, v) = (k.trim(), v.trim());
            let count = |what: &str| -> Result<usize, ParseError> {
                v.parse::<usize>().map_err(|_| {
                    ParseError::at_line(ln, format!("expected {what} to be a non-negative integer"))
                })
            };
            match k {
                "nRows" | "datarows" => h.n_rows = Some(count(k)?),
                "nColumns" | "datacolumns" => {
                    let c = count(k)?;
                    if c == 0 || c > MAX_COLUMNS {
                        return Err(ParseError::at_line(
                            ln,
                            format!("expected {k} in 1..={MAX_COLUMNS}"),
                        ));
                    }
                    h.n_cols = Some(c)
                }
                "inDegrees" => {
                    h.in_degrees = match v.to_ascii_lowercase().as_str() {
                        "yes" | "true" => true,
                        "no" | "false" => false,
                        _ => {
                            return Err(ParseError::at_line(
                                ln,
                                "expected inDegrees=yes or inDegrees=no",
                            ))
                        }
                    }
                }
                _ if ln == 1 => h.name = t.to_string(),
                _ => {}
            }
        } else if ln == 1 {
            h.name = t.to_string();
        }
    }
    if !saw_end {
        return Err(ParseError::at_line(
            h.end_line.max(1),
            "expected a line endheader; file ends",
        ));
    }
    Ok(h)
}

/// The column-label line after `endheader`: its line and labels (the
/// first is `time`; as many as `nColumns` says, if it says).
fn read_labels<'a>(
    it: &mut impl Iterator<Item = (usize, &'a str)>,
    header: &MotHeader,
) -> Result<(usize, Vec<&'a str>), ParseError> {
    let (label_ln, label_line) = it.next().ok_or_else(|| {
        ParseError::at_line(
            header.end_line + 1,
            "expected the column labels after endheader; file ends",
        )
    })?;
    let labels: Vec<&str> = label_line
        .split(['\t', ' '])
        .filter(|s| !s.is_empty())
        .collect();
    if labels.len() > MAX_COLUMNS {
        return Err(ParseError::at_line(
            label_ln,
            format!("expected at most {MAX_COLUMNS} columns"),
        ));
    }
    if labels.first().map(|l| l.eq_ignore_ascii_case("time")) != Some(true) {
        return Err(ParseError::at_line(
            label_ln,
            "expected the first column label to be time",
        ));
    }
    if let Some(c) = header.n_cols {
        if c != labels.len() {
            return Err(ParseError::at_line(
                label_ln,
                format!(
                    "expected {c} column labels (nColumns); found {}",
                    labels.len()
                ),
            ));
        }
    }
    Ok((label_ln, labels))
}

/// One data row of `n` values (time first, increasing) onto `times_s` and
/// `rows`.
fn read_row(ln: usize, line: &str, n: usize, times_s: &mut Vec<f64>, rows: &mut Vec<f64>) -> Result<(), ParseError> {
    let mut count = 0;
    for (k, f) in line
        .split(['\t', ' '])
        .filter(|s| !s.is_empty())
        .enumerate()
    {
        if k >= n {
            return Err(ParseError::at_line(
                ln,
                format!("expected {n} values; found more"),
            ));
        }
        let v: f64 = f.parse().map_err(|_| {
            ParseError::at_line(ln, format!("expected a number in column {}", k + 1))
        })?;
        if k == 0 {
            if !v.is_finite() {
                return Err(ParseError::at_line(ln, "expected a finite time"));
            }
            if let Some(&prev) = times_s.last() {
                if v <= prev {
                    return Err(ParseError::at_line(
                        ln,
                        "expected time to increase from row to row",
                    ));
                }
            }
            times_s.push(v);
        } else {
            rows.push(v);
        }
        count += 1;
    }
    if count != n {
        return Err(ParseError::at_line(
            ln,
            format!("expected {n} values; found {count}"),
        ));
    }
    Ok(())
}

/// Writes `t` as an OpenSim `.mot`/`.sto` (version 1 header, tab separated,
/// shortest round-trip number formatting; `NaN` written as `NaN`).
pub fn write_mot(t: &MotTable, out: &mut Vec<u8>) {
    use std::fmt::Write as _;
    let mut s = String::new();
    let name = if t.name.trim().is_empty() {
        "podokin"
    } else {
        t.name.trim()
    };
    // A name holding '=' would be read back as a key.
    let name: String = name
        .chars()
        .map(|c| {
            if c == '=' || c == '\n' || c == '\r' {
                '_'
            } else {
                c
            }
        })
        .collect();
    let _ = writeln!(s, "{name}");
    let _ = writeln!(s, "version=1");
    let _ = writeln!(s, "nRows={}", t.times_s.len());
    let _ = writeln!(s, "nColumns={}", t.column_names.len() + 1);
    let _ = writeln!(s, "inDegrees={}", if t.in_degrees { "yes" } else { "no" });
    let _ = writeln!(s, "endheader");
    s.push_str("time");
    for c in &t.column_names {
        let _ = write!(s, "\t{c}");
    }
    s.push('\n');
    let n = t.column_names.len();
    for (k, time) in t.times_s.iter().enumerate() {
        let _ = write!(s, "{time}");
        for j in 0..n {
            let v = t.rows.get(k * n + j).copied().unwrap_or(f64::NAN);
            let _ = write!(s, "\t{v}");
        }
        s.push('\n');
    }
    out.extend_from_slice(s.as_bytes());
}

/// The columns of one plate in a GRF table, by index into `column_names`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GrfColumns {
    /// The shared prefix, e.g. `ground_`, `1_ground_`, `calcn_r_`.
    pub prefix: String,
    /// `force_vx`, `force_vy`, `force_vz`.
    pub force: [usize; 3],
    /// `force_px`, `force_py`, `force_pz`.
    pub point: [usize; 3],
    /// `torque_x`, `torque_y`, `torque_z` (absent in some exports).
    pub torque: Option<[usize; 3]>,
}

const FORCE_SUFFIXES: [&str; 3] = ["force_vx", "force_vy", "force_vz"];
const POINT_SUFFIXES: [&str; 3] = ["force_px", "force_py", "force_pz"];
const TORQUE_SUFFIXES: [&str; 3] = ["torque_x", "torque_y", "torque_z"];

/// Groups GRF columns by plate: a column whose name ends in one of
/// `force_v{x,y,z}`, `force_p{x,y,z}`, `torque_{x,y,z}` belongs to the plate
/// named by the rest of it (OpenSim's `ground_force_vx`, `1_ground_force_vx`,
/// `r_ground_force_vx`, `calcn_r_force_vx` all fit). Plates are ordered by
/// their first column. Each plate needs all three force and point columns;
/// torque columns are all present or all absent. `line` is the label line,
/// for errors.
pub fn grf_columns(column_names: &[String], line: usize) -> Result<Vec<GrfColumns>, ParseError> {
    struct Partial {
        prefix: String,
        slots: [Option<usize>; 9],
    }
    let mut plates: Vec<Partial> = Vec::new();
    for (i, name) in column_names.iter().enumerate() {
        let lower = name.to_ascii_lowercase();
        let found = FORCE_SUFFIXES
            .iter()
            .chain(POINT_SUFFIXES.iter())
            .chain(TORQUE_SUFFIXES.iter())
            .enumerate()
            .find(|(_, s)| lower.ends_with(*s));
        let Some((slot, suffix)) = found else {
            continue;
        };
        let prefix = &lower[..lower.len() - suffix.len()];
        let plate = match plates.iter_mut().position(|p| p.prefix == prefix) {
            Some(p) => &mut plates[p],
            None => {
                plates.push(Partial {
                    prefix: prefix.to_string(),
                    slots: [None; 9],
                });
                let last = plates.len() - 1;
                &mut plates[last]
            }
        };
        if plate.slots[slot].is_some() {
            return Err(ParseError::at_line(
                line,
                format!("expected one column {prefix}{suffix}; found two"),
            ));
        }
        plate.slots[slot] = Some(i);
    }
    if plates.is_empty() {
        return Err(ParseError::at_line(
            line,
            "expected ground reaction columns (e.g. ground_force_vx, ground_force_px, ground_torque_x)",
        ));
    }
    let mut out = Vec::with_capacity(plates.len());
    for p in plates {
        let need = |slots: &[Option<usize>], names: &[&str; 3]| -> Result<[usize; 3], ParseError> {
            let mut r = [0; 3];
            for k in 0..3 {
                r[k] = slots[k].ok_or_else(|| {
                    ParseError::at_line(line, format!("expected a column {}{}", p.prefix, names[k]))
                })?;
            }
            Ok(r)
        };
        let force = need(&p.slots[0..3], &FORCE_SUFFIXES)?;
        let point = need(&p.slots[3..6], &POINT_SUFFIXES)?;
        let torque = if p.slots[6..9].iter().all(Option::is_none) {
            None
        } else {
            Some(need(&p.slots[6..9], &TORQUE_SUFFIXES)?)
        };
        out.push(GrfColumns {
            prefix: p.prefix,
            force,
            point,
            torque,
        });
    }
    Ok(out)
}

/// Reads a GRF `.mot`/`.sto` into a force recording (OpenSim's lab frame,
/// y up). Forces in N; points in the declared units (`m` default, OpenSim's;
/// `mm` divides points and torques by 1000, torques then read as N mm).
/// The free moment is the torque about the vertical (y) axis, which OpenSim
/// GRF files give about the point of application. Where the vertical force
/// is below [`COP_MIN_VERTICAL_FORCE_N`] or the point is not finite, the COP
/// is `None` and the free moment 0.
pub fn read_forces(bytes: &[u8], declared_units: Option<&str>) -> Result<ForceUpload, ParseError> {
    let table = read_mot(bytes)?;
    let label_line = label_line_number(bytes);
    let scale = match declared_units.map(|u| u.trim()) {
        None | Some("m") => 1.0,
        Some("mm") => 1e-3,
        Some(_) => return Err(ParseError::file("expected declared units mm or m")),
    };
    let groups = grf_columns(&table.column_names, label_line)?;
    let n = table.column_names.len();
    let frames = table.times_s.len();
    if frames < 2 {
        return Err(ParseError::at_line(
            label_line,
            "expected at least two rows of ground reaction data",
        ));
    }
    let mut plates = Vec::with_capacity(groups.len());
    for g in &groups {
        let mut series = ForcePlateSeries {
            force_n: Vec::with_capacity(frames),
            cop_m: Vec::with_capacity(frames),
            free_moment_nm: Vec::with_capacity(frames),
        };
        for k in 0..frames {
            let row = &table.rows[k * n..(k + 1) * n];
            let f = g.force.map(|c| row[c]);
            if f.iter().any(|v| !v.is_finite()) {
                return Err(ParseError::at_line(
                    label_line + 1 + k,
                    format!("expected finite {}force_v* values", g.prefix),
                ));
            }
            let p = g.point.map(|c| row[c] * scale);
            let torque_y = g.torque.map(|t| row[t[1]] * scale).unwrap_or(0.0);
            let defined = f[1].abs() >= COP_MIN_VERTICAL_FORCE_N && p.iter().all(|v| v.is_finite());
            series.force_n.push(f);
            series.cop_m.push(if defined { Some(p) } else { None });
            series
                .free_moment_nm
                .push(if defined && torque_y.is_finite() {
                    torque_y
                } else {
                    0.0
                });
        }
        plates.push(series);
    }
    let duration = table.times_s[frames - 1] - table.times_s[0];
    let rate_hz = (frames - 1) as f64 / duration;
    Ok(ForceUpload {
        forces: ForceRecording {
            rate_hz,
            times_s: table.times_s,
            plates,
        },
        stored_bytes: scrub(bytes),
        warnings: Vec::new(),
    })
}

/// 1-based line of the column labels (the line after `endheader`).
fn label_line_number(bytes: &[u8]) -> usize {
    let text = String::from_utf8_lossy(bytes);
    for (ln, line) in lines(&text) {
        if line.trim().eq_ignore_ascii_case("endheader") {
            return ln + 1;
        }
    }
    1
}

/// The table with its name (header line 1, which exporters fill with the
/// source file name, possibly a patient's) replaced by `podokin`, unless
/// line 1 is a `key=value` line or `endheader`; other bytes unchanged.
pub fn scrub(bytes: &[u8]) -> Vec<u8> {
    let end = bytes
        .iter()
        .position(|&b| b == b'\n')
        .unwrap_or(bytes.len());
    let body_end = if end > 0 && bytes.get(end - 1) == Some(&b'\r') {
        end - 1
    } else {
        end
    };
    let first = &bytes[..body_end];
    if first.contains(&b'=') || first.trim_ascii().eq_ignore_ascii_case(b"endheader") {
        return bytes.to_vec();
    }
    let mut out = Vec::with_capacity(bytes.len());
    out.extend_from_slice(b"podokin");
    out.extend_from_slice(&bytes[body_end..]);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grf_columns_group_by_prefix() {
        let names: Vec<String> = [
            "ground_force_vx",
            "ground_force_vy",
            "ground_force_vz",
            "ground_force_px",
            "ground_force_py",
            "ground_force_pz",
            "1_ground_force_vx",
            "1_ground_force_vy",
            "1_ground_force_vz",
            "1_ground_force_px",
            "1_ground_force_py",
            "1_ground_force_pz",
            "ground_torque_x",
            "ground_torque_y",
            "ground_torque_z",
            "1_ground_torque_x",
            "1_ground_torque_y",
            "1_ground_torque_z",
            "pelvis_tilt",
        ]
        .map(String::from)
        .to_vec();
        let g = grf_columns(&names, 7).unwrap();
        assert_eq!(g.len(), 2);
        assert_eq!(g[0].prefix, "ground_");
        assert_eq!(g[0].force, [0, 1, 2]);
        assert_eq!(g[0].torque, Some([12, 13, 14]));
        assert_eq!(g[1].prefix, "1_ground_");
        assert_eq!(g[1].point, [9, 10, 11]);
        assert_eq!(g[1].torque, Some([15, 16, 17]));
    }

    #[test]
    fn grf_columns_missing_point_is_located() {
        let names: Vec<String> = ["ground_force_vx", "ground_force_vy", "ground_force_vz"]
            .map(String::from)
            .to_vec();
        let e = grf_columns(&names, 7).unwrap_err();
        assert_eq!(e.location, super::super::Location::Line(7));
        assert!(e.message.contains("ground_force_px"), "{e}");
    }
}
