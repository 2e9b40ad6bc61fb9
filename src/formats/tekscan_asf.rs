//! Tekscan ASCII movie (`.asf`), as F-Scan research software exports it
//! (tests/data/tekscan-asf/, GallVp/footPress, MIT).
//!
//! Layout (CRLF in the real files; LF is accepted too):
//!
//! ```text
//! DATA_TYPE MOVIE                      header: KEY value, one per line
//! FILENAME C:\...\FrasP01L.fsx         removed before storage
//! SENSOR_TYPE FSCAN                    FSCAN (in-shoe) unless a mat / walkway
//! ROWS 60                              rows per frame (>= 1)
//! COLS 21                              values per row (>= 1)
//! ROW_SPACING 5.08 mm                  row pitch, with unit (mm, cm, m, inch)
//! COL_SPACING 5.08 mm                  column pitch
//! SECONDS_PER_FRAME 0.032              frame interval (> 0)
//! TIME Thursday, 16 February ...       removed before storage
//! CALIBRATION_INFO C:\...              removed before storage
//! COMMENTS:                            removed, with the free-text lines after it
//! overground walk p10
//! START_FRAME 1  END_FRAME 205         optional; if given, frames must match
//! UNITS KPa                            N/cm2 | kPa | MPa | Pa; else the upload's `units`
//! MIRROR_ROW 0  MIRROR_COL 0           must be 0 (mirrored exports are refused)
//! ASCII_DATA @@                        the data follow
//!
//! Frame 1                              frames numbered consecutively
//! B,B,0,12,...                         ROWS lines of COLS comma-separated values
//! ...
//! @@                                   the data end; nothing but blank lines after
//! ```
//!
//! `B` marks a cell outside the insole: inactive, and it must be `B` in
//! every frame (the sensor's outline does not change). Values are >= 0.
//! Frame `n` is at `(n - first frame number) * SECONDS_PER_FRAME` s.
//! Placement is [`SensorPlacement::InShoe`] unless `SENSOR_TYPE` names a
//! mat or walkway (contains `MAT` or `WALKWAY`). The comment block ends at
//! the first line that starts with a known header key.
//!
//! Identifying lines removed before storage: `FILENAME`, `CALIBRATION_INFO`,
//! `TIME`, `DATE`, `COMMENTS` (and the free-text lines that follow it), any
//! key naming a patient, subject, name, file or path, and any header line
//! whose value holds a file path (`\` or `:/`).

use super::pressure_common::{
    check_size, last_line_number, lines, metres_per_distance_unit, parse_cell, parse_number,
    reject_utf16, resolve_pressure_unit, shown, trim, utf8, without_ranges, CellValue, MAX_VALUES,
};
use super::{ParseError, PressureUpload};
use crate::recording::{PressureFormat, PressureGrid, PressureRecording, SensorPlacement};

/// Header keys Tekscan writes; a comment block ends at the first of these.
const KNOWN_KEYS: &[&str] = &[
    "DATA_TYPE",
    "VERSION",
    "HARDWARE",
    "MAP_VERSION",
    "HW_TYPE",
    "FILENAME",
    "SENSOR_TYPE",
    "ROWS",
    "COLS",
    "ROW_SPACING",
    "COL_SPACING",
    "SENSEL_AREA",
    "NOISE_THRESHOLD",
    "SECONDS_PER_FRAME",
    "MICRO_SECOND",
    "TIME",
    "DATE",
    "SATURATION_PRESSURE",
    "SENSITIVITY",
    "COMMENTS:",
    "COMMENTS",
    "START_FRAME",
    "END_FRAME",
    "UNITS",
    "MIRROR_ROW",
    "MIRROR_COL",
    "ASCII_DATA",
];

/// Header keys the reader uses: never removed as identifying.
const READ_KEYS: &[&str] = &[
    "DATA_TYPE",
    "SENSOR_TYPE",
    "ROWS",
    "COLS",
    "ROW_SPACING",
    "COL_SPACING",
    "SECONDS_PER_FRAME",
    "START_FRAME",
    "END_FRAME",
    "UNITS",
    "MIRROR_ROW",
    "MIRROR_COL",
    "ASCII_DATA",
];

/// True if the first non-blank line of a file starts a Tekscan ASF.
pub fn looks_like_asf(first_line: &[u8]) -> bool {
    let t = trim(first_line);
    t.starts_with(b"DATA_TYPE")
        || (t.starts_with(b"VERSION") && t.windows(7).any(|w| w == b"Tekscan"))
}

fn is_known_key(key: &str) -> bool {
    KNOWN_KEYS.contains(&key) || key.starts_with("CALIBRATION_")
}

/// Header keys whose line is removed before storage.
fn is_identifying(key: &str, value: &[u8]) -> bool {
    let k = key.trim_end_matches(':').to_ascii_uppercase();
    matches!(
        k.as_str(),
        "FILENAME" | "CALIBRATION_INFO" | "TIME" | "DATE" | "COMMENTS" | "COMMENT"
    ) || [
        "PATIENT", "SUBJECT", "NAME", "FILE", "PATH", "NOTE", "REMARK",
    ]
    .iter()
    .any(|w| k.contains(w))
        || (!READ_KEYS.contains(&k.as_str())
            && (value.contains(&b'\\') || value.windows(2).any(|w| w == b":/")))
}

struct Header {
    entries: Vec<(String, String, usize)>,
}

impl Header {
    fn get(&self, key: &str) -> Option<(&str, usize)> {
        self.entries
            .iter()
            .find(|e| e.0 == key)
            .map(|e| (e.1.as_str(), e.2))
    }

    fn whole(&self, key: &str, missing_line: usize) -> Result<(usize, usize), ParseError> {
        let (v, line) = self.get(key).ok_or_else(|| {
            ParseError::at_line(
                missing_line,
                format!("missing {key} before ASCII_DATA; expected `{key} <number>`"),
            )
        })?;
        let n = v.trim().parse::<usize>().map_err(|_| {
            ParseError::at_line(
                line,
                format!(
                    "{key}: expected a whole number >= 0, found {}",
                    shown(v.as_bytes())
                ),
            )
        })?;
        Ok((n, line))
    }

    fn spacing_m(&self, key: &str, missing_line: usize) -> Result<f64, ParseError> {
        let (v, line) = self.get(key).ok_or_else(|| {
            ParseError::at_line(
                missing_line,
                format!("missing {key} before ASCII_DATA; expected `{key} 5.08 mm`"),
            )
        })?;
        let mut parts = v.split_whitespace();
        let number = parts.next().unwrap_or("");
        let unit = parts.next().ok_or_else(|| {
            ParseError::at_line(
                line,
                format!("{key}: expected a number and a unit such as `5.08 mm`"),
            )
        })?;
        let x = parse_number(number.as_bytes(), line, key)?;
        if x <= 0.0 {
            return Err(ParseError::at_line(
                line,
                format!("{key}: expected a spacing > 0, found {x}"),
            ));
        }
        let per = metres_per_distance_unit(unit).ok_or_else(|| {
            ParseError::at_line(
                line,
                format!(
                    "{key}: unknown unit {}; expected mm, cm, m or inch",
                    shown(unit.as_bytes())
                ),
            )
        })?;
        // Divide by exact integers where the unit allows (mm, cm): no 1e-3 rounding.
        Ok(if per == 1.0e-3 {
            x / 1000.0
        } else if per == 1.0e-2 {
            x / 100.0
        } else {
            x * per
        })
    }
}

/// Reads a Tekscan ASF movie.
pub fn read_asf(bytes: &[u8], declared_units: Option<&str>) -> Result<PressureUpload, ParseError> {
    reject_utf16(bytes)?;
    let mut header = Header {
        entries: Vec::new(),
    };
    let mut removed_ranges: Vec<(usize, usize)> = Vec::new();
    let mut removed_fields: Vec<String> = Vec::new();
    let mut in_comment = false;
    let mut all = lines(bytes);
    let mut data_line = None;

    for line in all.by_ref() {
        let text = trim(line.text);
        let key_bytes = text
            .split(|b| b.is_ascii_whitespace())
            .next()
            .unwrap_or(&[]);
        let key = std::str::from_utf8(key_bytes).unwrap_or("");
        if in_comment {
            if !is_known_key(key) {
                removed_ranges.push((line.start, line.end));
                continue;
            }
            in_comment = false;
        }
        if text.is_empty() {
            continue;
        }
        let value = trim(text.get(key_bytes.len()..).unwrap_or(&[]));
        if is_identifying(key, value) {
            removed_ranges.push((line.start, line.end));
            let name = key.trim_end_matches(':');
            let name = if name.is_empty() { "header line" } else { name };
            if !removed_fields.iter().any(|n| n == name) {
                removed_fields.push(name.to_string());
            }
            if name.eq_ignore_ascii_case("COMMENTS") || name.eq_ignore_ascii_case("COMMENT") {
                in_comment = true;
            }
            continue;
        }
        if header.entries.is_empty() && !looks_like_asf(text) {
            return Err(ParseError::at_line(
                line.number,
                "expected a Tekscan ASF header starting with DATA_TYPE",
            ));
        }
        if !is_known_key(key) {
            continue; // Unknown header lines are kept as they are.
        }
        let value = utf8(&line).map(|_| std::str::from_utf8(value).unwrap_or(""))?;
        if let Some((_, first)) = header.get(key) {
            return Err(ParseError::at_line(
                line.number,
                format!("duplicate {key} (first on line {first}); expected it once"),
            ));
        }
        header
            .entries
            .push((key.to_string(), value.to_string(), line.number));
        if key == "ASCII_DATA" {
            if value != "@@" {
                return Err(ParseError::at_line(
                    line.number,
                    format!("ASCII_DATA: expected @@, found {}", shown(value.as_bytes())),
                ));
            }
            data_line = Some(line.number);
            break;
        }
    }
    let end_line = last_line_number(bytes);
    let Some(data_line) = data_line else {
        return Err(ParseError::at_line(
            end_line,
            "the file ends in the header; expected `ASCII_DATA @@` and the frames",
        ));
    };

    let (rows, rows_line) = header.whole("ROWS", data_line)?;
    let (cols, _) = header.whole("COLS", data_line)?;
    let declared_frames = match (header.get("START_FRAME"), header.get("END_FRAME")) {
        (Some(_), Some(_)) => {
            let (start, _) = header.whole("START_FRAME", data_line)?;
            let (end, end_l) = header.whole("END_FRAME", data_line)?;
            if end < start {
                return Err(ParseError::at_line(
                    end_l,
                    format!("END_FRAME {end} is before START_FRAME {start}"),
                ));
            }
            let count = (end - start)
                .checked_add(1)
                .ok_or_else(|| ParseError::at_line(end_l, "END_FRAME: frame range too large"))?;
            Some((start, count, end_l))
        }
        (Some((_, l)), None) => {
            return Err(ParseError::at_line(
                l,
                "START_FRAME without END_FRAME; expected both or neither",
            ))
        }
        (None, Some((_, l))) => {
            return Err(ParseError::at_line(
                l,
                "END_FRAME without START_FRAME; expected both or neither",
            ))
        }
        (None, None) => None,
    };
    let (_, cols_line) = header.whole("COLS", data_line)?;
    let cells = check_size(rows, cols, 0, rows_line.max(cols_line))?;
    if let Some((_, count, end_line)) = declared_frames {
        check_size(rows, cols, count, end_line)?;
    }
    let row_pitch_m = header.spacing_m("ROW_SPACING", data_line)?;
    let col_pitch_m = header.spacing_m("COL_SPACING", data_line)?;
    let (spf_text, spf_line) = header.get("SECONDS_PER_FRAME").ok_or_else(|| {
        ParseError::at_line(
            data_line,
            "missing SECONDS_PER_FRAME before ASCII_DATA; expected the frame interval in s",
        )
    })?;
    let spf = parse_number(spf_text.as_bytes(), spf_line, "SECONDS_PER_FRAME")?;
    if spf <= 0.0 {
        return Err(ParseError::at_line(
            spf_line,
            format!("SECONDS_PER_FRAME: expected > 0, found {spf}"),
        ));
    }
    for key in ["MIRROR_ROW", "MIRROR_COL"] {
        if let Some((v, l)) = header.get(key) {
            if v.trim() != "0" {
                return Err(ParseError::at_line(
                    l,
                    format!(
                        "{key} {}: mirrored exports are not read; expected 0 (export unmirrored)",
                        shown(v.as_bytes())
                    ),
                ));
            }
        }
    }
    let pa_per_unit =
        resolve_pressure_unit(header.get("UNITS"), declared_units, data_line, "UNITS")?;
    let placement = match header.get("SENSOR_TYPE") {
        Some((t, _))
            if t.to_ascii_uppercase().contains("MAT")
                || t.to_ascii_uppercase().contains("WALKWAY") =>
        {
            SensorPlacement::FloorPlate
        }
        _ => SensorPlacement::InShoe,
    };

    // Frames.
    let mut active: Vec<bool> = Vec::new();
    let mut frames_pa: Vec<f64> = Vec::with_capacity(
        declared_frames
            .map_or(cells, |d| d.1.saturating_mul(cells))
            .min(1 << 22),
    );
    let mut frame_numbers: Vec<usize> = Vec::new();
    let mut rows_done = rows; // no frame open
    let mut frame_line = data_line;
    let mut closed = false;
    for line in all {
        let text = trim(line.text);
        if text.is_empty() {
            continue;
        }
        if closed {
            return Err(ParseError::at_line(
                line.number,
                "content after the closing @@; expected the end of the file",
            ));
        }
        if text == b"@@" || text.starts_with(b"Frame") {
            if rows_done < rows {
                return Err(ParseError::at_line(
                    line.number,
                    format!(
                        "Frame {} ended after {rows_done} rows; expected ROWS = {rows}",
                        frame_numbers.last().copied().unwrap_or(0)
                    ),
                ));
            }
            if text == b"@@" {
                closed = true;
                continue;
            }
            let n_text = trim(text.get(5..).unwrap_or(&[]));
            let n = std::str::from_utf8(n_text)
                .ok()
                .and_then(|t| t.parse::<usize>().ok())
                .ok_or_else(|| {
                    ParseError::at_line(
                        line.number,
                        format!("expected `Frame <number>`, found {}", shown(text)),
                    )
                })?;
            let expected = match (frame_numbers.last(), declared_frames) {
                (Some(&prev), _) => prev.checked_add(1),
                (None, Some((start, _, _))) => Some(start),
                (None, None) => Some(n),
            };
            if Some(n) != expected {
                return Err(ParseError::at_line(
                    line.number,
                    format!(
                        "Frame {n}: expected Frame {} (frames numbered consecutively)",
                        expected.unwrap_or(0)
                    ),
                ));
            }
            if let Some((_, count, _)) = declared_frames {
                if frame_numbers.len() >= count {
                    return Err(ParseError::at_line(
                        line.number,
                        format!("Frame {n} is beyond END_FRAME; expected {count} frames"),
                    ));
                }
            }
            if (frame_numbers.len() + 2).saturating_mul(cells) > MAX_VALUES {
                return Err(ParseError::at_line(
                    line.number,
                    format!("too many frames; expected at most {MAX_VALUES} values in all"),
                ));
            }
            frame_numbers.push(n);
            frame_line = line.number;
            rows_done = 0;
            continue;
        }
        if rows_done >= rows {
            return Err(ParseError::at_line(
                line.number,
                if frame_numbers.is_empty() {
                    format!("expected `Frame <number>` or @@, found {}", shown(text))
                } else {
                    format!(
                        "Frame {} already has ROWS = {rows} rows; expected `Frame <number>` or @@",
                        frame_numbers.last().copied().unwrap_or(0)
                    )
                },
            ));
        }
        let first_frame = frame_numbers.len() == 1;
        let row_start = rows_done * cols;
        let mut n = 0usize;
        let text = if let [head @ .., b','] = text {
            trim(head)
        } else {
            text
        }; // one trailing comma
        for token in text.split(|&b| b == b',') {
            let col = n;
            n += 1;
            if n > cols {
                return Err(ParseError::at_line(
                    line.number,
                    format!(
                        "more than COLS = {cols} values ({} found)",
                        text.split(|&b| b == b',').count()
                    ),
                ));
            }
            let token = trim(token);
            let cell_inactive = token == b"B";
            if first_frame {
                active.push(!cell_inactive);
            } else if active.get(row_start + col).copied() == Some(cell_inactive) {
                return Err(ParseError::at_line(
                    line.number,
                    format!(
                        "value {n} is {} here but {} in Frame {}; expected the same B (outside the sensor) cells in every frame",
                        if cell_inactive { "B" } else { "a number" },
                        if cell_inactive { "a number" } else { "B" },
                        frame_numbers.first().copied().unwrap_or(0)
                    ),
                ));
            }
            if cell_inactive {
                frames_pa.push(0.0);
                continue;
            }
            match parse_cell(token, line.number, n, false)? {
                CellValue::Pressure(p) => frames_pa.push(p * pa_per_unit),
                CellValue::Inactive => {
                    return Err(ParseError::at_line(
                        line.number,
                        format!("value {n} is -1; expected a pressure >= 0 or B"),
                    ))
                }
            }
        }
        if n < cols {
            return Err(ParseError::at_line(
                line.number,
                format!("{n} values; expected COLS = {cols} comma-separated values"),
            ));
        }
        rows_done += 1;
    }
    if !closed {
        if rows_done < rows {
            return Err(ParseError::at_line(
                end_line,
                format!("the file ends inside Frame {} (line {frame_line}) after {rows_done} of {rows} rows (truncated file?)", frame_numbers.last().copied().unwrap_or(0)),
            ));
        }
        return Err(ParseError::at_line(
            end_line,
            "the file ends without the closing @@ (truncated file?)",
        ));
    }
    if frame_numbers.is_empty() {
        return Err(ParseError::at_line(
            end_line,
            "no frames between ASCII_DATA @@ and the closing @@; expected `Frame 1` ...",
        ));
    }
    if let Some((start, count, _)) = declared_frames {
        if frame_numbers.len() != count {
            return Err(ParseError::at_line(
                end_line,
                format!(
                    "{} frames found; START_FRAME {start} .. END_FRAME {} declares {count}",
                    frame_numbers.len(),
                    start.saturating_add(count - 1)
                ),
            ));
        }
    }
    let first = frame_numbers.first().copied().unwrap_or(0);
    let times_s = frame_numbers
        .iter()
        .map(|&n| (n - first) as f64 * spf)
        .collect();
    let grid = PressureGrid {
        rows,
        cols,
        row_pitch_m,
        col_pitch_m,
        first_cell: (0, 0),
        active,
    };
    let recording = PressureRecording {
        grid,
        times_s,
        frames_pa,
        peak_pa: None,
        placement,
        side: None,
        format: PressureFormat::TekscanAsf,
    };
    Ok(PressureUpload {
        recording,
        stored_bytes: without_ranges(bytes, &removed_ranges),
        removed_fields,
    })
}
