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
    reject_utf16, resolve_pressure_unit, shown, trim, utf8, without_ranges, CellValue, RawLine, MAX_VALUES,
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

/// What the header pass found: the known keys, the `ASCII_DATA` line, and
/// the identifying lines removed from the stored copy.
struct HeaderPass {
    header: Header,
    data_line: usize,
    removed_ranges: Vec<(usize, usize)>,
    removed_fields: Vec<String>,
}

/// Reads header lines up to `ASCII_DATA @@` (kept in `all` for the frames).
/// Identifying lines (and the comment blocks they open) are removed.
fn read_header<'b>(all: &mut impl Iterator<Item = RawLine<'b>>, bytes: &[u8]) -> Result<HeaderPass, ParseError> {
    let mut pass = HeaderPass { header: Header { entries: Vec::new() }, data_line: 0, removed_ranges: Vec::new(), removed_fields: Vec::new() };
    let mut in_comment = false;
    for line in all.by_ref() {
        let text = trim(line.text);
        let key_bytes = text.split(|b| b.is_ascii_whitespace()).next().unwrap_or(&[]);
        let key = std::str::from_utf8(key_bytes).unwrap_or("");
        if in_comment {
            if !is_known_key(key) {
                pass.removed_ranges.push((line.start, line.end));
                continue;
            }
            in_comment = false;
        }
        if text.is_empty() {
            continue;
        }
        let value = trim(text.get(key_bytes.len()..).unwrap_or(&[]));
        if is_identifying(key, value) {
            pass.removed_ranges.push((line.start, line.end));
            let name = key.trim_end_matches(':');
            let name = if name.is_empty() { "header line" } else { name };
            if !pass.removed_fields.iter().any(|n| n == name) {
                pass.removed_fields.push(name.to_string());
            }
            in_comment |= name.eq_ignore_ascii_case("COMMENTS") || name.eq_ignore_ascii_case("COMMENT");
            continue;
        }
        if pass.header.entries.is_empty() && !looks_like_asf(text) {
            return Err(ParseError::at_line(line.number, "expected a Tekscan ASF header starting with DATA_TYPE"));
        }
        if !is_known_key(key) {
            continue; // Unknown header lines are kept as they are.
        }
        let value = utf8(&line).map(|_| std::str::from_utf8(value).unwrap_or(""))?;
        if let Some((_, first)) = pass.header.get(key) {
            return Err(ParseError::at_line(line.number, format!("duplicate {key} (first on line {first}); expected it once")));
        }
        pass.header.entries.push((key.to_string(), value.to_string(), line.number));
        if key == "ASCII_DATA" {
            if value != "@@" {
                return Err(ParseError::at_line(line.number, format!("ASCII_DATA: expected @@, found {}", shown(value.as_bytes()))));
            }
            pass.data_line = line.number;
            return Ok(pass);
        }
    }
    Err(ParseError::at_line(last_line_number(bytes), "the file ends in the header; expected `ASCII_DATA @@` and the frames"))
}

/// `START_FRAME` .. `END_FRAME` as (start, count, line of END_FRAME): both or neither.
fn declared_frames(header: &Header, data_line: usize) -> Result<Option<(usize, usize, usize)>, ParseError> {
    match (header.get("START_FRAME"), header.get("END_FRAME")) {
        (Some(_), Some(_)) => {
            let (start, _) = header.whole("START_FRAME", data_line)?;
            let (end, end_l) = header.whole("END_FRAME", data_line)?;
            if end < start {
                return Err(ParseError::at_line(end_l, format!("END_FRAME {end} is before START_FRAME {start}")));
            }
            let count = (end - start).checked_add(1).ok_or_else(|| ParseError::at_line(end_l, "END_FRAME: frame range too large"))?;
            Ok(Some((start, count, end_l)))
        }
        (Some((_, l)), None) => Err(ParseError::at_line(l, "START_FRAME without END_FRAME; expected both or neither")),
        (None, Some((_, l))) => Err(ParseError::at_line(l, "END_FRAME without START_FRAME; expected both or neither")),
        (None, None) => Ok(None),
    }
}

/// The movie's layout from its header.
struct Layout {
    rows: usize,
    cols: usize,
    cells: usize,
    /// (first frame number, frame count, line of END_FRAME).
    declared: Option<(usize, usize, usize)>,
    row_pitch_m: f64,
    col_pitch_m: f64,
    seconds_per_frame: f64,
    pa_per_unit: f64,
    placement: SensorPlacement,
}

/// The layout: size, frame range, pitches, frame interval, unmirrored, units, sensor kind.
fn layout(header: &Header, data_line: usize, declared_units: Option<&str>) -> Result<Layout, ParseError> {
    let (rows, rows_line) = header.whole("ROWS", data_line)?;
    let (cols, cols_line) = header.whole("COLS", data_line)?;
    let declared = declared_frames(header, data_line)?;
    let cells = check_size(rows, cols, 0, rows_line.max(cols_line))?;
    if let Some((_, count, end_line)) = declared {
        check_size(rows, cols, count, end_line)?;
    }
    let row_pitch_m = header.spacing_m("ROW_SPACING", data_line)?;
    let col_pitch_m = header.spacing_m("COL_SPACING", data_line)?;
    let (spf_text, spf_line) = header.get("SECONDS_PER_FRAME").ok_or_else(|| {
        ParseError::at_line(data_line, "missing SECONDS_PER_FRAME before ASCII_DATA; expected the frame interval in s")
    })?;
    let seconds_per_frame = parse_number(spf_text.as_bytes(), spf_line, "SECONDS_PER_FRAME")?;
    if seconds_per_frame <= 0.0 {
        return Err(ParseError::at_line(spf_line, format!("SECONDS_PER_FRAME: expected > 0, found {seconds_per_frame}")));
    }
    for key in ["MIRROR_ROW", "MIRROR_COL"] {
        if let Some((v, l)) = header.get(key) {
            if v.trim() != "0" {
                return Err(ParseError::at_line(
                    l,
                    format!("{key} {}: mirrored exports are not read; expected 0 (export unmirrored)", shown(v.as_bytes())),
                ));
            }
        }
    }
    let pa_per_unit = resolve_pressure_unit(header.get("UNITS"), declared_units, data_line, "UNITS")?;
    let placement = match header.get("SENSOR_TYPE") {
        Some((t, _)) if t.to_ascii_uppercase().contains("MAT") || t.to_ascii_uppercase().contains("WALKWAY") => SensorPlacement::FloorPlate,
        _ => SensorPlacement::InShoe,
    };
    Ok(Layout { rows, cols, cells, declared, row_pitch_m, col_pitch_m, seconds_per_frame, pa_per_unit, placement })
}

/// The frames as they are read, line by line.
struct Frames<'l> {
    layout: &'l Layout,
    active: Vec<bool>,
    frames_pa: Vec<f64>,
    frame_numbers: Vec<usize>,
    /// Rows of the open frame read so far (`rows`: no frame open).
    rows_done: usize,
    frame_line: usize,
    closed: bool,
}

impl<'l> Frames<'l> {
    fn new(layout: &'l Layout, data_line: usize) -> Self {
        let capacity = layout.declared.map_or(layout.cells, |d| d.1.saturating_mul(layout.cells)).min(1 << 22);
        Frames {
            layout,
            active: Vec::new(),
            frames_pa: Vec::with_capacity(capacity),
            frame_numbers: Vec::new(),
            rows_done: layout.rows,
            frame_line: data_line,
            closed: false,
        }
    }

    fn last_frame(&self) -> usize {
        self.frame_numbers.last().copied().unwrap_or(0)
    }

    /// One line after `ASCII_DATA @@`.
    fn line(&mut self, number: usize, text: &[u8]) -> Result<(), ParseError> {
        let text = trim(text);
        if text.is_empty() {
            return Ok(());
        }
        if self.closed {
            return Err(ParseError::at_line(number, "content after the closing @@; expected the end of the file"));
        }
        if text == b"@@" || text.starts_with(b"Frame") {
            if self.rows_done < self.layout.rows {
                return Err(ParseError::at_line(
                    number,
                    format!("Frame {} ended after {} rows; expected ROWS = {}", self.last_frame(), self.rows_done, self.layout.rows),
                ));
            }
            if text == b"@@" {
                self.closed = true;
                return Ok(());
            }
            return self.frame_start(number, text);
        }
        self.row(number, text)
    }

    /// A `Frame <n>` line: consecutive numbers, within the declared range and the size cap.
    fn frame_start(&mut self, number: usize, text: &[u8]) -> Result<(), ParseError> {
        let n = std::str::from_utf8(trim(text.get(5..).unwrap_or(&[])))
            .ok()
            .and_then(|t| t.parse::<usize>().ok())
            .ok_or_else(|| ParseError::at_line(number, format!("expected `Frame <number>`, found {}", shown(text))))?;
        let expected = match (self.frame_numbers.last(), self.layout.declared) {
            (Some(&prev), _) => prev.checked_add(1),
            (None, Some((start, _, _))) => Some(start),
            (None, None) => Some(n),
        };
        if Some(n) != expected {
            return Err(ParseError::at_line(number, format!("Frame {n}: expected Frame {} (frames numbered consecutively)", expected.unwrap_or(0))));
        }
        if let Some((_, count, _)) = self.layout.declared {
            if self.frame_numbers.len() >= count {
                return Err(ParseError::at_line(number, format!("Frame {n} is beyond END_FRAME; expected {count} frames")));
            }
        }
        if (self.frame_numbers.len() + 2).saturating_mul(self.layout.cells) > MAX_VALUES {
            return Err(ParseError::at_line(number, format!("too many frames; expected at most {MAX_VALUES} values in all")));
        }
        self.frame_numbers.push(n);
        self.frame_line = number;
        self.rows_done = 0;
        Ok(())
    }

    /// A row of COLS comma-separated cells (numbers, or B outside the sensor).
    fn row(&mut self, number: usize, text: &[u8]) -> Result<(), ParseError> {
        let (rows, cols) = (self.layout.rows, self.layout.cols);
        if self.rows_done >= rows {
            return Err(ParseError::at_line(
                number,
                if self.frame_numbers.is_empty() {
                    format!("expected `Frame <number>` or @@, found {}", shown(text))
                } else {
                    format!("Frame {} already has ROWS = {rows} rows; expected `Frame <number>` or @@", self.last_frame())
                },
            ));
        }
        let row_start = self.rows_done * cols;
        let text = if let [head @ .., b','] = text { trim(head) } else { text }; // one trailing comma
        let mut n = 0usize;
        for token in text.split(|&b| b == b',') {
            n += 1;
            if n > cols {
                return Err(ParseError::at_line(number, format!("more than COLS = {cols} values ({} found)", text.split(|&b| b == b',').count())));
            }
            self.cell(number, n, row_start + n - 1, trim(token))?;
        }
        if n < cols {
            return Err(ParseError::at_line(number, format!("{n} values; expected COLS = {cols} comma-separated values")));
        }
        self.rows_done += 1;
        Ok(())
    }

    /// Cell `n` (1-based on its line) at flat index `at`: B cells must be
    /// the same in every frame.
    fn cell(&mut self, number: usize, n: usize, at: usize, token: &[u8]) -> Result<(), ParseError> {
        let cell_inactive = token == b"B";
        if self.frame_numbers.len() == 1 {
            self.active.push(!cell_inactive);
        } else if self.active.get(at).copied() == Some(cell_inactive) {
            return Err(ParseError::at_line(
                number,
                format!(
                    "value {n} is {} here but {} in Frame {}; expected the same B (outside the sensor) cells in every frame",
                    if cell_inactive { "B" } else { "a number" },
                    if cell_inactive { "a number" } else { "B" },
                    self.frame_numbers.first().copied().unwrap_or(0)
                ),
            ));
        }
        if cell_inactive {
            self.frames_pa.push(0.0);
            return Ok(());
        }
        match parse_cell(token, number, n, false)? {
            CellValue::Pressure(p) => self.frames_pa.push(p * self.layout.pa_per_unit),
            CellValue::Inactive => return Err(ParseError::at_line(number, format!("value {n} is -1; expected a pressure >= 0 or B"))),
        }
        Ok(())
    }

    /// The end of the file: closed, complete, as many frames as declared.
    fn finish(self, end_line: usize) -> Result<(Vec<bool>, Vec<f64>, Vec<f64>), ParseError> {
        if !self.closed {
            if self.rows_done < self.layout.rows {
                return Err(ParseError::at_line(
                    end_line,
                    format!(
                        "the file ends inside Frame {} (line {}) after {} of {} rows (truncated file?)",
                        self.last_frame(),
                        self.frame_line,
                        self.rows_done,
                        self.layout.rows
                    ),
                ));
            }
            return Err(ParseError::at_line(end_line, "the file ends without the closing @@ (truncated file?)"));
        }
        if self.frame_numbers.is_empty() {
            return Err(ParseError::at_line(end_line, "no frames between ASCII_DATA @@ and the closing @@; expected `Frame 1` ..."));
        }
        if let Some((start, count, _)) = self.layout.declared {
            if self.frame_numbers.len() != count {
                return Err(ParseError::at_line(
                    end_line,
                    format!("{} frames found; START_FRAME {start} .. END_FRAME {} declares {count}", self.frame_numbers.len(), start.saturating_add(count - 1)),
                ));
            }
        }
        let first = self.frame_numbers.first().copied().unwrap_or(0);
        let times_s = self.frame_numbers.iter().map(|&n| (n - first) as f64 * self.layout.seconds_per_frame).collect();
        Ok((self.active, self.frames_pa, times_s))
    }
}

/// Reads a Tekscan ASF movie.
pub fn read_asf(bytes: &[u8], declared_units: Option<&str>) -> Result<PressureUpload, ParseError> {
    reject_utf16(bytes)?;
    let mut all = lines(bytes);
    let pass = read_header(&mut all, bytes)?;
    let layout = layout(&pass.header, pass.data_line, declared_units)?;
    let mut frames = Frames::new(&layout, pass.data_line);
    for line in all {
        frames.line(line.number, line.text)?;
    }
    let (active, frames_pa, times_s) = frames.finish(last_line_number(bytes))?;
    let grid = PressureGrid {
        rows: layout.rows,
        cols: layout.cols,
        row_pitch_m: layout.row_pitch_m,
        col_pitch_m: layout.col_pitch_m,
        first_cell: (0, 0),
        active,
    };
    let recording = PressureRecording {
        grid,
        times_s,
        frames_pa,
        peak_pa: None,
        placement: layout.placement,
        side: None,
        format: PressureFormat::TekscanAsf,
    };
    Ok(PressureUpload {
        recording,
        stored_bytes: without_ranges(bytes, &pass.removed_ranges),
        removed_fields: pass.removed_fields,
    })
}
