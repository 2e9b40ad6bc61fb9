//! OpenSim TRC marker files: reader and writer.
//!
//! Layout (OpenSim's TRCFileAdapter, tab separated):
//! 1. `PathFileType  4  (X/Y/Z)  <source path>`
//! 2. header keys: `DataRate CameraRate NumFrames NumMarkers Units
//!    OrigDataRate OrigDataStartFrame OrigNumFrames`
//! 3. their values
//! 4. `Frame#  Time  name1 <tab><tab> name2 ...` (a name every third field)
//! 5. `<tab><tab> X1 Y1 Z1 X2 ...`
//! 6. optionally blank, then one row per frame: frame number, time, triplets.
//!
//! Rules, and why:
//! - The label row and the data are trusted over `NumMarkers` (real Cortex
//!   exports disagree; `walk.trc` says 28 but holds 55): a mismatch is a
//!   warning, not an error.
//! - `DataRate=0` with `OrigDataRate > 0` (other exporters write this): the
//!   rate is `OrigDataRate`.
//! - Units are `mm` or `m` from the file; others are rejected. Only a file
//!   with an empty `Units` field uses the caller's declared units.
//! - Empty fields are gaps (`None`); a triplet must be all present or all
//!   empty. Every row must have 2 + 3 x markers fields (extra trailing empty
//!   fields are allowed), so a truncated row is an error, not a gap.
//! - `NumFrames` must equal the number of rows, so a truncated file is an
//!   error.
//! - Duplicated labels are made unique by suffixing `_2`, `_3`, ... in file
//!   order (see [`unique_names`]); each renaming is a warning.
//! - Stored bytes: the source path on line 1 (it can hold a patient's name)
//!   is replaced by `podokin.trc`; every other byte is kept.

use super::{MarkerUpload, ParseError};
use crate::recording::MarkerTrajectories;

/// Length units of a TRC file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrcUnits {
    /// Millimetres.
    Mm,
    /// Metres.
    M,
}

impl TrcUnits {
    /// Parses a units string (`mm` or `m`, surrounding whitespace and NUL
    /// padding ignored).
    pub fn parse(s: &str) -> Option<TrcUnits> {
        match s.trim_matches(|c: char| c.is_whitespace() || c == '\0') {
            "mm" => Some(TrcUnits::Mm),
            "m" => Some(TrcUnits::M),
            _ => None,
        }
    }

    /// The units' spelling in a file.
    pub fn as_str(self) -> &'static str {
        match self {
            TrcUnits::Mm => "mm",
            TrcUnits::M => "m",
        }
    }

    /// Converts a value in these units to metres.
    pub fn to_metres(self, v: f64) -> f64 {
        match self {
            TrcUnits::Mm => v / 1000.0,
            TrcUnits::M => v,
        }
    }

    /// Converts metres to these units.
    pub fn from_metres(self, v: f64) -> f64 {
        match self {
            TrcUnits::Mm => v * 1000.0,
            TrcUnits::M => v,
        }
    }
}

/// The most markers a TRC may declare or label; guards allocation.
pub const MAX_MARKERS: usize = 10_000;

/// Whether the bytes look like a TRC file (line 1 starts `PathFileType`).
pub fn looks_like_trc(bytes: &[u8]) -> bool {
    let b = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    b.starts_with(b"PathFileType")
}

/// Makes marker names unique: the second occurrence of `X` becomes `X_2`,
/// the third `X_3`, and so on (skipping suffixes already taken), in file
/// order, so the result is deterministic. Returns the names and one
/// warning per renaming.
pub fn unique_names(raw: Vec<String>) -> (Vec<String>, Vec<String>) {
    use std::collections::HashSet;
    let mut taken: HashSet<String> = raw.iter().cloned().collect();
    let mut seen: HashSet<String> = HashSet::new();
    let mut out = Vec::with_capacity(raw.len());
    let mut warnings = Vec::new();
    for (i, name) in raw.into_iter().enumerate() {
        if seen.insert(name.clone()) {
            out.push(name);
            continue;
        }
        let mut k = 2usize;
        let renamed = loop {
            let candidate = format!("{name}_{k}");
            if !taken.contains(&candidate) {
                break candidate;
            }
            k += 1;
        };
        // The label itself is left out: labels may carry a subject prefix.
        warnings.push(format!(
            "marker {} repeats an earlier label; renamed with the suffix _{k}",
            i + 1
        ));
        taken.insert(renamed.clone());
        seen.insert(renamed.clone());
        out.push(renamed);
    }
    (out, warnings)
}

use super::numbered_lines as lines;

fn parse_f64(field: &str, line: usize, what: &str) -> Result<f64, ParseError> {
    let t = field.trim();
    match t.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(ParseError::at_line(
            line,
            format!("expected a finite number for {what}"),
        )),
    }
}

/// What lines 2 and 3 of a TRC file say.
struct TrcHeader {
    rate_hz: f64,
    num_frames: usize,
    header_markers: Option<usize>,
    units: TrcUnits,
}

/// Lines 2 and 3 (header keys and values, tab-separated): the rate
/// (`DataRate`, else `OrigDataRate` with a warning), `NumFrames`,
/// `NumMarkers` and the units (the file's, else the declared ones).
fn trc_header(
    keys_line: &str,
    values_line: &str,
    declared_units: Option<&str>,
    warnings: &mut Vec<String>,
) -> Result<TrcHeader, ParseError> {
    let keys: Vec<&str> = keys_line.split('\t').map(str::trim).collect();
    let values: Vec<&str> = values_line.split('\t').map(str::trim).collect();
    if !keys.contains(&"DataRate") {
        return Err(ParseError::at_line(
            2,
            "expected header keys including DataRate",
        ));
    }
    let value_of = |key: &str| -> Option<&str> {
        keys.iter()
            .position(|k| *k == key)
            .and_then(|i| values.get(i).copied())
            .filter(|v| !v.is_empty())
    };
    let number_of = |key: &str| -> Result<Option<f64>, ParseError> {
        match value_of(key) {
            None => Ok(None),
            Some(v) => parse_f64(v, 3, key).map(Some),
        }
    };
    let data_rate = number_of("DataRate")?.unwrap_or(0.0);
    let orig_rate = number_of("OrigDataRate")?.unwrap_or(0.0);
    let rate_hz = if data_rate > 0.0 {
        data_rate
    } else if orig_rate > 0.0 {
        warnings.push("DataRate is not positive; using OrigDataRate".to_string());
        orig_rate
    } else {
        return Err(ParseError::at_line(
            3,
            "expected DataRate > 0 (or OrigDataRate > 0)",
        ));
    };
    let num_frames = match number_of("NumFrames")? {
        Some(n) if n >= 0.0 && n.fract() == 0.0 && n <= u32::MAX as f64 => n as usize,
        Some(_) => {
            return Err(ParseError::at_line(
                3,
                "expected NumFrames to be a non-negative integer",
            ))
        }
        None => return Err(ParseError::at_line(3, "expected a NumFrames value")),
    };
    let header_markers = match number_of("NumMarkers")? {
        Some(n) if n >= 0.0 && n.fract() == 0.0 && n <= MAX_MARKERS as f64 => Some(n as usize),
        Some(_) => {
            return Err(ParseError::at_line(
                3,
                format!("expected NumMarkers to be an integer in 0..={MAX_MARKERS}"),
            ))
        }
        None => None,
    };
    let units = match value_of("Units") {
        Some(u) => TrcUnits::parse(u)
            .ok_or_else(|| ParseError::at_line(3, "expected Units to be mm or m"))?,
        None => match declared_units {
            Some(u) => TrcUnits::parse(u).ok_or_else(|| {
                ParseError::at_line(
                    3,
                    "the file declares no Units and the declared units are not mm or m",
                )
            })?,
            None => {
                return Err(ParseError::at_line(
                    3,
                    "expected a Units value (mm or m), or declared units",
                ))
            }
        },
    };
    Ok(TrcHeader { rate_hz, num_frames, header_markers, units })
}

/// Line 4's marker names: one every third field from field 3, at least one,
/// at most [`MAX_MARKERS`].
fn trc_labels(label_line: &str) -> Result<Vec<String>, ParseError> {
    let fields: Vec<&str> = label_line.split('\t').collect();
    if fields.first().map(|f| f.trim()) != Some("Frame#") {
        return Err(ParseError::at_line(
            4,
            "expected the label row to start with Frame#",
        ));
    }
    let mut raw_names = Vec::new();
    for (i, f) in fields.iter().enumerate().skip(2) {
        let f = f.trim();
        if f.is_empty() {
            continue;
        }
        if (i - 2) % 3 != 0 {
            return Err(ParseError::at_line(
                4,
                format!(
                    "expected a marker name only every third field; found one in field {}",
                    i + 1
                ),
            ));
        }
        if (i - 2) / 3 != raw_names.len() {
            return Err(ParseError::at_line(
                4,
                format!(
                    "expected marker {} name in field {}",
                    raw_names.len() + 1,
                    3 + 3 * raw_names.len()
                ),
            ));
        }
        raw_names.push(f.to_string());
        if raw_names.len() > MAX_MARKERS {
            return Err(ParseError::at_line(
                4,
                format!("expected at most {MAX_MARKERS} markers"),
            ));
        }
    }
    if raw_names.is_empty() {
        return Err(ParseError::at_line(4, "expected at least one marker name"));
    }
    Ok(raw_names)
}

/// One data row's markers (`fields`: X Y Z per marker) in metres, pushed
/// onto `out`: all three empty is a gap, some empty is an error.
fn trc_row_markers(
    fields: &[&str],
    units: TrcUnits,
    ln: usize,
    out: &mut Vec<Option<[f64; 3]>>,
) -> Result<(), ParseError> {
    for (m, trip) in fields.chunks_exact(3).enumerate() {
        let empty = trip.iter().filter(|f| f.trim().is_empty()).count();
        match empty {
            3 => out.push(None),
            0 => {
                let mut p = [0.0; 3];
                for (k, f) in trip.iter().enumerate() {
                    p[k] = units.to_metres(parse_f64(f, ln, "a marker coordinate")?);
                }
                out.push(Some(p));
            }
            _ => {
                return Err(ParseError::at_line(
                    ln,
                    format!(
                        "expected marker {} X Y Z all present or all empty (a gap)",
                        m + 1
                    ),
                ))
            }
        }
    }
    Ok(())
}

/// Reads a TRC file into marker trajectories (metres).
pub fn read_markers(
    bytes: &[u8],
    declared_units: Option<&str>,
) -> Result<MarkerUpload, ParseError> {
    let text = super::utf8_text(bytes)?;
    let mut warnings = Vec::new();
    let mut it = lines(text);

    // Line 1.
    let (_, l1) = it
        .next()
        .ok_or_else(|| ParseError::at_line(1, "expected PathFileType"))?;
    if !l1.starts_with("PathFileType") {
        return Err(ParseError::at_line(
            1,
            "expected the line to start with PathFileType",
        ));
    }
    // Lines 2 and 3: header keys and values.
    let (_, keys_line) = it.next().ok_or_else(|| {
        ParseError::at_line(2, "expected the header keys (DataRate ...); file ends")
    })?;
    let (_, values_line) = it
        .next()
        .ok_or_else(|| ParseError::at_line(3, "expected the header values; file ends"))?;
    let TrcHeader { rate_hz, num_frames, header_markers, units } =
        trc_header(keys_line, values_line, declared_units, &mut warnings)?;

    // Line 4: labels, one every third field from field 3.
    let (_, label_line) = it.next().ok_or_else(|| {
        ParseError::at_line(4, "expected the label row (Frame# Time names); file ends")
    })?;
    let raw_names = trc_labels(label_line)?;
    let n_markers = raw_names.len();
    if let Some(h) = header_markers {
        if h != n_markers {
            warnings.push(format!(
                "header NumMarkers is {h} but the label row names {n_markers} markers; using the label row"
            ));
        }
    }
    let (names, renames) = unique_names(raw_names);
    warnings.extend(renames);

    // Line 5: coordinate labels (X1 Y1 Z1 ...); checked loosely, content is
    // not needed.
    let (_, coord_line) = it.next().ok_or_else(|| {
        ParseError::at_line(5, "expected the coordinate row (X1 Y1 Z1 ...); file ends")
    })?;
    if !coord_line.trim().is_empty() && !coord_line.trim_start().starts_with(['X', 'x']) {
        return Err(ParseError::at_line(
            5,
            "expected the coordinate row (X1 Y1 Z1 ...)",
        ));
    }

    // Data rows. Capacity is bounded by what the text can hold.
    let expected_fields = 2 + 3 * n_markers;
    let cap_frames = num_frames.min(bytes.len() / (2 * expected_fields).max(1) + 1);
    let mut times_s = Vec::with_capacity(cap_frames);
    let mut positions_m = Vec::with_capacity(cap_frames.saturating_mul(n_markers));
    let mut last_line = 5;
    for (ln, line) in it {
        last_line = ln;
        if line.trim().is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split('\t').collect();
        if fields.len() < expected_fields {
            return Err(ParseError::at_line(
                ln,
                format!("expected {expected_fields} tab-separated fields (frame, time, {n_markers} x X Y Z); found {}", fields.len()),
            ));
        }
        if fields[expected_fields..]
            .iter()
            .any(|f| !f.trim().is_empty())
        {
            return Err(ParseError::at_line(
                ln,
                format!("expected {expected_fields} fields; found values beyond the last marker"),
            ));
        }
        if times_s.len() >= num_frames {
            return Err(ParseError::at_line(
                ln,
                format!("expected NumFrames = {num_frames} rows; found more"),
            ));
        }
        parse_f64(fields[0], ln, "the frame number")?;
        let t = parse_f64(fields[1], ln, "the time")?;
        if let Some(&prev) = times_s.last() {
            if t <= prev {
                return Err(ParseError::at_line(
                    ln,
                    "expected time to increase from row to row",
                ));
            }
        }
        times_s.push(t);
        trc_row_markers(&fields[2..expected_fields], units, ln, &mut positions_m)?;
    }
    if times_s.len() != num_frames {
        return Err(ParseError::at_line(
            last_line,
            format!(
                "expected NumFrames = {num_frames} rows; the file ends after {}",
                times_s.len()
            ),
        ));
    }

    Ok(MarkerUpload {
        trajectories: MarkerTrajectories {
            names,
            rate_hz,
            times_s,
            positions_m,
        },
        stored_bytes: scrub(bytes),
        warnings,
    })
}

/// The file with the source-path field of line 1 (fourth tab-separated
/// field onwards) replaced by `podokin.trc`; all other bytes unchanged.
pub fn scrub(bytes: &[u8]) -> Vec<u8> {
    let end = bytes
        .iter()
        .position(|&b| b == b'\n')
        .unwrap_or(bytes.len());
    let line = &bytes[..end];
    let body_end = if line.last() == Some(&b'\r') {
        end - 1
    } else {
        end
    };
    let mut tabs = 0;
    let mut path_start = None;
    for (i, &b) in line[..body_end].iter().enumerate() {
        if b == b'\t' {
            tabs += 1;
            if tabs == 3 {
                path_start = Some(i + 1);
                break;
            }
        }
    }
    match path_start {
        None => bytes.to_vec(),
        Some(s) => {
            let mut out = Vec::with_capacity(bytes.len());
            out.extend_from_slice(&bytes[..s]);
            out.extend_from_slice(b"podokin.trc");
            out.extend_from_slice(&bytes[body_end..]);
            out
        }
    }
}

/// Writes `m` as a TRC file in `units`: the layout above, `\n` line ends,
/// shortest round-trip number formatting, gaps as empty fields, each data
/// row ending in a tab (see below), frame numbers from 1, the source path
/// field `podokin.trc`. Checked loadable by OpenSim 4.6
/// (`tests/python/check_writers.py`).
pub fn write_trc(m: &MarkerTrajectories, units: TrcUnits, out: &mut Vec<u8>) {
    use std::fmt::Write as _;
    let n = m.names.len();
    let frames = m.times_s.len();
    let mut s = String::new();
    let _ = writeln!(s, "PathFileType\t4\t(X/Y/Z)\tpodokin.trc");
    let _ = writeln!(
        s,
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames"
    );
    let _ = writeln!(
        s,
        "{r}\t{r}\t{frames}\t{n}\t{u}\t{r}\t1\t{frames}",
        r = m.rate_hz,
        u = units.as_str()
    );
    s.push_str("Frame#\tTime");
    for name in &m.names {
        let _ = write!(s, "\t{name}\t\t");
    }
    s.push('\n');
    s.push('\t');
    for i in 1..=n {
        let _ = write!(s, "\tX{i}\tY{i}\tZ{i}");
    }
    s.push_str("\n\n");
    for k in 0..frames {
        let _ = write!(s, "{}\t{}", k + 1, m.times_s[k]);
        for j in 0..n {
            match m.positions_m.get(k * n + j).copied().flatten() {
                Some(p) => {
                    for v in p {
                        let _ = write!(s, "\t{}", units.from_metres(v));
                    }
                }
                None => s.push_str("\t\t\t"),
            }
        }
        // OpenSim's tokenizer drops a line's last empty field, so a row
        // ending in a gap would come up short: end every row with a tab
        // (as Cortex does), which it drops instead.
        s.push_str("\t\n");
    }
    out.extend_from_slice(s.as_bytes());
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unique_names_suffixes_in_order_and_skips_taken() {
        let raw = ["A", "B", "A", "A_2", "A"].map(String::from).to_vec();
        let (names, warnings) = unique_names(raw);
        assert_eq!(names, ["A", "B", "A_3", "A_2", "A_4"]);
        assert_eq!(warnings.len(), 2);
    }

    #[test]
    fn scrub_replaces_only_the_path() {
        let f = b"PathFileType\t4\t(X/Y/Z)\tC:\\Patients\\Jane Doe\\walk.trc\r\nDataRate\n";
        let s = scrub(f);
        assert_eq!(
            s,
            b"PathFileType\t4\t(X/Y/Z)\tpodokin.trc\r\nDataRate\n".to_vec()
        );
    }
}
