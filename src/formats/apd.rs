//! APD pressure files, both flavours:
//!
//! - **footscan "CadCam" export with frames** (RSscan / Materialise): the
//!   pedcad layout below plus `MinIdx=`, `MaxIdx=` (frame range),
//!   `TimeDiff=` with `UnitTime=` (frame interval) and `FootSide=L|R`, and
//!   one section `[Data<k>]` per frame, k = MinIdx..=MaxIdx. No public
//!   sample exists: the layout is tests/data/README.md's, and
//!   [`write_footscan_apd`] writes it.
//! - **pedcad / Zebris "pedcad Importfile"**: a peak-pressure image only
//!   (tests/data/zebris-apd/, BMClab/BMC, CC-BY-4.0).
//!
//! Accepted layout (docs/formats.md has the long version):
//!
//! ```text
//! [General]                 key=value lines; keys are case-insensitive
//! UnitDistance=mm           mm | cm | m | inch; default mm
//! UnitPressure=N/cm2        N/cm2 | kPa | MPa | Pa; else the upload's `units`
//! MinIdx=1  MaxIdx=500      footscan only: frame range, inclusive
//! TimeDiff=2  UnitTime=ms   footscan only: frame interval (> 0); ms | s | us; default ms
//! FootSide=L                L | R | Left | Right (optional)
//! [Customer]                removed before storage, never read
//! [Technical]
//! SensCountX=64             rows of each data block (>= 1)
//! SensCountY=64             values per row (>= 1)
//! LDistX=7.62  LDistY=5.08  row pitch, column pitch (> 0), in UnitDistance
//! StartSensX=0 StartSensY=0 window offset on the plate (optional, default 0)
//! MaxSensorsX / MaxSensorsY plate size (optional; the window must fit)
//! [Data]                    the peak image: SensCountX rows of SensCountY values
//! [Data1] ... [Data500]     footscan frames, in order, none missing
//! ```
//!
//! Values are tab-separated; `-1` is a cell that never loaded. Tolerated:
//! CRLF or LF, a UTF-8 byte-order mark, trailing tabs and spaces, blank
//! lines anywhere, a decimal comma (`2,5`), a last line without newline,
//! unknown keys and sections (kept). Rules:
//! - A cell is inactive (`grid.active` false) iff it is `-1` in the `[Data]`
//!   peak image; it holds 0 Pa in every frame. In a frame, `-1` at an
//!   active cell means "not loaded in this frame" and reads as 0 Pa; a
//!   loaded value at an inactive cell is an error (the peak image is the
//!   maximum over frames).
//! - `[Data]` comes before the frames; frames come in order
//!   `[Data<MinIdx>]`, `[Data<MinIdx+1>]`, ...: a missing frame section is
//!   an error naming the frame expected (we do not invent or interpolate
//!   frames), so is a file that ends before `[Data<MaxIdx>]`.
//! - Frame k is at `(k - MinIdx) * TimeDiff` s on the file's clock.
//!
//! Identifying content removed before storage (names only, never values, go
//! to `removed_fields`): the `[Customer]` section, and in any other header
//! section keys holding free text, names, paths or dates (`Comment`,
//! `Remark`, `Note`, `Name`, `FileName`, `Path`, `Patient...`, `Date`,
//! `Time`, `Birth...`, ...; see [`is_identifying_key`]).

use std::fmt::Write as _;

use super::pressure_common::{
    check_offset, check_size, last_line_number, lines, metres_per_distance_unit, parse_cell,
    parse_number, resolve_pressure_unit, shown, trim, utf8, without_ranges, CellValue, RawLine,
};
use super::{ParseError, PressureUpload};
use crate::recording::{PressureFormat, PressureGrid, PressureRecording, SensorPlacement, Side};

/// Why a recording cannot be written as a footscan APD.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ApdWriteError {
    /// `frames_pa`, `peak_pa` or `active` do not match the grid.
    #[error("{what} holds {found} values; the grid and frame count need {expected}")]
    SizeMismatch {
        /// Which array.
        what: &'static str,
        /// Length the grid implies.
        expected: usize,
        /// Length found.
        found: usize,
    },
    /// Fewer than two frames: `TimeDiff` cannot be stated.
    #[error("a footscan export needs at least 2 frames to state TimeDiff; found {frames}")]
    TooFewFrames {
        /// Frames in the recording.
        frames: usize,
    },
    /// The first frame is not at 0 s (the APD clock starts at its first frame).
    #[error("the first frame is at {t0_s} s; a footscan export starts at 0 s")]
    FirstFrameNotAtZero {
        /// Time of frame 0, s.
        t0_s: f64,
    },
    /// Frame times are not evenly spaced (APD has one `TimeDiff`).
    #[error("frame {frame} is at {t_s} s, not a multiple of the interval {dt_s} s")]
    UnevenTimes {
        /// 0-based frame.
        frame: usize,
        /// Its time, s.
        t_s: f64,
        /// Interval from the first two frames, s.
        dt_s: f64,
    },
    /// A pressure or pitch that is NaN, infinite or negative, or a load on
    /// an inactive cell (which the file can only state as -1).
    #[error("{what} is {value}; expected a finite value >= 0 (pitches > 0, inactive cells 0)")]
    BadValue {
        /// Which quantity (`frame 3 cell 17`, `row pitch`).
        what: String,
        /// The value.
        value: f64,
    },
}

/// True for header keys that can identify a patient or a visit: free text,
/// names, file paths and dates. Compared lower-case.
pub fn is_identifying_key(key: &str) -> bool {
    let k = key.trim().to_ascii_lowercase();
    matches!(
        k.as_str(),
        "comment"
            | "comments"
            | "remark"
            | "remarks"
            | "note"
            | "notes"
            | "memo"
            | "text"
            | "name"
            | "firstname"
            | "lastname"
            | "surname"
            | "filename"
            | "file"
            | "path"
            | "filepath"
            | "sourcefile"
            | "date"
            | "time"
            | "dob"
            | "sex"
            | "gender"
    ) || k.starts_with("patient")
        || k.starts_with("customer")
        || k.starts_with("birth")
        || k.starts_with("dateofbirth")
}

/// Which kind of section a header line opens.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
enum Section {
    /// Before the first section header.
    #[default]
    Preamble,
    /// `[Customer]`: skipped, removed.
    Customer,
    /// Any other key=value section.
    Header,
    /// `[Data]`, the peak image.
    Peak,
    /// `[Data<k>]`, a frame.
    Frame(i64),
}

/// A key=value pair with the line it is on.
struct Entry {
    key: String,
    value: String,
    line: usize,
}

/// The header keys read so far (all non-customer sections together).
#[derive(Default)]
struct Keys {
    entries: Vec<Entry>,
}

impl Keys {
    fn get(&self, key: &str) -> Option<(&str, usize)> {
        self.entries
            .iter()
            .find(|e| e.key.eq_ignore_ascii_case(key))
            .map(|e| (e.value.as_str(), e.line))
    }

    fn insert(&mut self, key: &str, value: &str, line: usize) -> Result<(), ParseError> {
        if let Some((_, first)) = self.get(key) {
            return Err(ParseError::at_line(
                line,
                format!("duplicate key {key} (first on line {first}); expected each key once"),
            ));
        }
        self.entries.push(Entry {
            key: key.to_string(),
            value: value.to_string(),
            line,
        });
        Ok(())
    }

    fn whole(&self, key: &str, missing_line: usize) -> Result<(usize, usize), ParseError> {
        let (v, line) = self.get(key).ok_or_else(|| {
            ParseError::at_line(
                missing_line,
                format!("missing {key}= before the data; expected it in [Technical]"),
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

    fn optional_whole(&self, key: &str) -> Result<Option<(usize, usize)>, ParseError> {
        match self.get(key) {
            None => Ok(None),
            Some(_) => self.whole(key, 0).map(Some),
        }
    }

    fn integer(&self, key: &str) -> Result<Option<(i64, usize)>, ParseError> {
        match self.get(key) {
            None => Ok(None),
            Some((v, line)) => v
                .trim()
                .parse::<i64>()
                .map(|n| Some((n, line)))
                .map_err(|_| {
                    ParseError::at_line(
                        line,
                        format!(
                            "{key}: expected a whole number, found {}",
                            shown(v.as_bytes())
                        ),
                    )
                }),
        }
    }

    fn positive(&self, key: &str, missing_line: usize) -> Result<(f64, usize), ParseError> {
        let (v, line) = self.get(key).ok_or_else(|| {
            ParseError::at_line(
                missing_line,
                format!("missing {key}= before the data; expected it in the header"),
            )
        })?;
        let x = parse_number(v.as_bytes(), line, key)?;
        if x <= 0.0 {
            return Err(ParseError::at_line(
                line,
                format!("{key}: expected a number > 0, found {x}"),
            ));
        }
        Ok((x, line))
    }
}

/// The grid and frame range, fixed when the first data section starts.
struct Layout {
    rows: usize,
    cols: usize,
    cells: usize,
    /// `(MinIdx, MaxIdx)` for a footscan export.
    frame_range: Option<(i64, i64)>,
    frame_count: usize,
}

fn layout(keys: &Keys, line: usize) -> Result<Layout, ParseError> {
    let (rows, rows_line) = keys.whole("SensCountX", line)?;
    let (cols, cols_line) = keys.whole("SensCountY", line)?;
    let min = keys.integer("MinIdx")?;
    let max = keys.integer("MaxIdx")?;
    let (frame_range, frame_count) = match (min, max) {
        (None, None) => (None, 0),
        (Some((_, l)), None) => {
            return Err(ParseError::at_line(
                l,
                "MinIdx without MaxIdx; expected both (the frame range)",
            ))
        }
        (None, Some((_, l))) => {
            return Err(ParseError::at_line(
                l,
                "MaxIdx without MinIdx; expected both (the frame range)",
            ))
        }
        (Some((lo, _)), Some((hi, l))) => {
            if hi < lo {
                return Err(ParseError::at_line(
                    l,
                    format!("MaxIdx={hi} is below MinIdx={lo}; expected MaxIdx >= MinIdx"),
                ));
            }
            let count = hi
                .checked_sub(lo)
                .and_then(|d| d.checked_add(1))
                .and_then(|d| usize::try_from(d).ok())
                .ok_or_else(|| {
                    ParseError::at_line(
                        l,
                        format!("frame range MinIdx={lo}..MaxIdx={hi} is too large"),
                    )
                })?;
            (Some((lo, hi)), count)
        }
    };
    // The grid first (its own lines), then the frames (the MaxIdx line).
    let cells = check_size(rows, cols, 0, rows_line.max(cols_line))?;
    if let Some((_, max_line)) = keys.get("MaxIdx") {
        check_size(rows, cols, frame_count, max_line)?;
    }
    Ok(Layout {
        rows,
        cols,
        cells,
        frame_range,
        frame_count,
    })
}

/// The state of a pass over an APD file's lines.
#[derive(Default)]
struct ApdReader {
    section: Section,
    keys: Keys,
    removed_ranges: Vec<(usize, usize)>,
    removed_fields: Vec<String>,
    layout: Option<Layout>,
    /// The peak image: values in file units, and which cells are active.
    peak_raw: Option<(Vec<f64>, Vec<bool>)>,
    frames_raw: Vec<f64>,
    frames_read: usize,
    /// The data block being read: its section, the line of its header, rows so far.
    block: Option<(Section, usize, usize)>,
    saw_data_section: bool,
}

impl ApdReader {
    /// One line of the file.
    fn line(&mut self, line: &RawLine<'_>) -> Result<(), ParseError> {
        let text = trim(line.text);
        if text.is_empty() {
            return Ok(());
        }
        if let [b'[', name @ .., b']'] = text {
            return self.section_header(line, name);
        }
        match self.section {
            Section::Customer => self.removed_ranges.push((line.start, line.end)),
            Section::Preamble | Section::Header => self.key_line(line, text)?,
            Section::Peak | Section::Frame(_) => self.data_row(line)?,
        }
        Ok(())
    }

    /// A `[section]` line: ends the block being read, starts the next.
    fn section_header(&mut self, line: &RawLine<'_>, name: &[u8]) -> Result<(), ParseError> {
        finish_block(&self.block, self.layout.as_ref(), line.number)?;
        self.block = None;
        let name = std::str::from_utf8(name)
            .map_err(|_| ParseError::at_line(line.number, "section name: expected ASCII text such as [General] or [Data]"))?;
        self.section = section_of(name.trim(), line.number)?;
        match self.section {
            Section::Customer => {
                self.removed_ranges.push((line.start, line.end));
                push_unique(&mut self.removed_fields, "[Customer]");
            }
            Section::Peak | Section::Frame(_) => {
                if self.layout.is_none() {
                    self.layout = Some(layout(&self.keys, line.number)?);
                }
                let lay = self.layout.as_ref().ok_or_else(|| ParseError::at_line(line.number, "no layout"))?;
                start_block(self.section, line, lay, self.peak_raw.is_some(), self.frames_read, &mut self.frames_raw)?;
                if self.section == Section::Peak {
                    self.peak_raw = Some((Vec::with_capacity(lay.cells), Vec::with_capacity(lay.cells)));
                } else {
                    self.frames_read += 1;
                }
                self.saw_data_section = true;
                self.block = Some((self.section, line.number, 0));
            }
            Section::Header | Section::Preamble => {}
        }
        Ok(())
    }

    /// A `key=value` line of a header section; identifying keys are removed.
    fn key_line(&mut self, line: &RawLine<'_>, text: &[u8]) -> Result<(), ParseError> {
        let s = utf8(line)?;
        let Some((key, value)) = s.split_once('=') else {
            return Err(ParseError::at_line(
                line.number,
                if self.section == Section::Preamble {
                    format!("expected a section header such as [General], found {}", shown(text))
                } else {
                    format!("expected key=value or a [section], found {}", shown(text))
                },
            ));
        };
        let key = key.trim();
        if is_identifying_key(key) {
            self.removed_ranges.push((line.start, line.end));
            push_unique(&mut self.removed_fields, key);
            return Ok(());
        }
        if self.layout.is_some() && is_layout_key(key) {
            return Err(ParseError::at_line(line.number, format!("{key}= after the data started; expected it before [Data]")));
        }
        self.keys.insert(key, value.trim(), line.number)
    }

    /// A row of the peak image or of a frame.
    fn data_row(&mut self, line: &RawLine<'_>) -> Result<(), ParseError> {
        let (sec, header_line, rows_done) = self.block.ok_or_else(|| ParseError::at_line(line.number, "data outside a block"))?;
        let lay = self.layout.as_ref().ok_or_else(|| ParseError::at_line(line.number, "no layout"))?;
        if rows_done >= lay.rows {
            return Err(ParseError::at_line(
                line.number,
                format!("{} already has SensCountX = {} rows; expected a [section] or the end of the file", section_name(sec), lay.rows),
            ));
        }
        match (sec, self.peak_raw.as_mut()) {
            (Section::Peak, Some((values, active))) => read_row(line.text, line.number, lay.cols, |v| {
                let (value, on) = match v {
                    CellValue::Pressure(p) => (p, true),
                    CellValue::Inactive => (0.0, false),
                };
                values.push(value);
                active.push(on);
                Ok(())
            })?,
            (Section::Frame(_), Some((_, active))) => {
                let row_start = rows_done * lay.cols;
                let mut col = 0usize;
                let frames_raw = &mut self.frames_raw;
                read_row(line.text, line.number, lay.cols, |v| {
                    let cell_active = active.get(row_start + col).copied().unwrap_or(false);
                    col += 1;
                    match v {
                        CellValue::Inactive => frames_raw.push(0.0),
                        CellValue::Pressure(p) if cell_active || p == 0.0 => frames_raw.push(p),
                        CellValue::Pressure(p) => {
                            return Err(ParseError::at_line(
                                line.number,
                                format!("value {col} is {p}, but that cell is -1 (never loaded) in the [Data] peak image; expected -1 or 0"),
                            ))
                        }
                    }
                    Ok(())
                })?
            }
            _ => return Err(ParseError::at_line(header_line, "frame before the [Data] peak image")),
        }
        self.block = Some((sec, header_line, rows_done + 1));
        Ok(())
    }

    /// The end of the file: the last block complete, a peak image, every frame.
    fn finish(&self, end_line: usize) -> Result<(), ParseError> {
        finish_block(&self.block, self.layout.as_ref(), end_line)?;
        let lay = match &self.layout {
            Some(l) if self.saw_data_section => l,
            _ => {
                return Err(ParseError::at_line(
                    end_line,
                    if self.keys.entries.is_empty() {
                        "expected an APD file: [General], [Technical] and [Data] sections".to_string()
                    } else {
                        "the file ends without a [Data] section; expected the peak image".to_string()
                    },
                ))
            }
        };
        if self.peak_raw.is_none() {
            return Err(ParseError::at_line(end_line, "no [Data] section; expected the peak image before the frames"));
        }
        if self.frames_read < lay.frame_count {
            let next = lay.frame_range.map_or(0, |(lo, _)| lo + self.frames_read as i64);
            return Err(ParseError::at_line(
                end_line,
                format!("the file ends after {} of {} frames; expected [Data{next}] (truncated file?)", self.frames_read, lay.frame_count),
            ));
        }
        Ok(())
    }
}

/// The sensor window on the plate: StartSensX/Y (each checked), and that
/// the window fits MaxSensorsX/Y where given; (first row, first column).
fn sensor_window(keys: &Keys, lay: &Layout) -> Result<(usize, usize), ParseError> {
    let start_x = keys.optional_whole("StartSensX")?;
    let start_y = keys.optional_whole("StartSensY")?;
    for (start, key) in [(start_x, "StartSensX"), (start_y, "StartSensY")] {
        if let Some((s, l)) = start {
            check_offset(s, l, key)?;
        }
    }
    for (start, count, max_key) in [(start_x, lay.rows, "MaxSensorsX"), (start_y, lay.cols, "MaxSensorsY")] {
        if let Some((max, max_line)) = keys.optional_whole(max_key)? {
            let s = start.map_or(0, |(s, _)| s);
            if s.checked_add(count).is_none_or(|e| e > max) {
                return Err(ParseError::at_line(
                    max_line,
                    format!("the window ({s} + {count} sensors) does not fit on the plate; expected {max_key} >= {}", s.saturating_add(count)),
                ));
            }
        }
    }
    Ok((start_x.map_or(0, |(s, _)| s), start_y.map_or(0, |(s, _)| s)))
}

/// `FootSide` (L / R / left / right), if given.
fn foot_side(keys: &Keys) -> Result<Option<Side>, ParseError> {
    let Some((s, l)) = keys.get("FootSide") else { return Ok(None) };
    match s.trim().to_ascii_lowercase().as_str() {
        "l" | "left" => Ok(Some(Side::L)),
        "r" | "right" => Ok(Some(Side::R)),
        _ => Err(ParseError::at_line(l, format!("FootSide: expected L or R, found {}", shown(s.as_bytes())))),
    }
}

/// The flavour and the frame times: pedcad (peak only) without a frame
/// range; footscan with one, at TimeDiff in UnitTime (ms by default).
fn format_and_times(keys: &Keys, lay: &Layout, header_end: usize) -> Result<(PressureFormat, Vec<f64>), ParseError> {
    if lay.frame_range.is_none() {
        return Ok((PressureFormat::PedcadApd, Vec::new()));
    }
    let (dt, dt_line) = keys.positive("TimeDiff", header_end)?;
    let s_per_unit = match keys.get("UnitTime") {
        None => 1.0e-3,
        Some((u, l)) => match u.trim() {
            "ms" => 1.0e-3,
            "s" => 1.0,
            "us" | "µs" => 1.0e-6,
            _ => return Err(ParseError::at_line(l, format!("UnitTime: expected ms, s or us, found {}", shown(u.as_bytes())))),
        },
    };
    // Divide by the exact integer 1000 rather than multiply by an inexact 1e-3.
    let dt_s = if s_per_unit == 1.0e-3 {
        dt / 1000.0
    } else if s_per_unit == 1.0e-6 {
        dt / 1.0e6
    } else {
        dt
    };
    if !dt_s.is_finite() || dt_s <= 0.0 {
        return Err(ParseError::at_line(dt_line, "TimeDiff: expected a frame interval > 0"));
    }
    Ok((PressureFormat::FootscanApd, (0..lay.frame_count).map(|k| k as f64 * dt_s).collect()))
}

/// Metres per `UnitDistance` (mm by default).
fn metres_per_unit(keys: &Keys) -> Result<f64, ParseError> {
    match keys.get("UnitDistance") {
        None => Ok(1.0e-3),
        Some((u, l)) => metres_per_distance_unit(u)
            .ok_or_else(|| ParseError::at_line(l, format!("UnitDistance: unknown unit {}; expected mm, cm, m or inch", shown(u.as_bytes())))),
    }
}

/// Reads either APD flavour. `declared_units` (the upload metadata's
/// `units`) is used only when the file has no `UnitPressure`.
pub fn read_apd(bytes: &[u8], declared_units: Option<&str>) -> Result<PressureUpload, ParseError> {
    super::pressure_common::reject_utf16(bytes)?;
    let mut reader = ApdReader::default();
    for line in lines(bytes) {
        reader.line(&line)?;
    }
    reader.finish(last_line_number(bytes))?;
    let ApdReader { keys, removed_ranges, removed_fields, layout, peak_raw, mut frames_raw, .. } = reader;
    let (Some(lay), Some((peak_values, active))) = (layout, peak_raw) else {
        return Err(ParseError::at_line(last_line_number(bytes), "no [Data] section; expected the peak image"));
    };
    let header_end = keys.entries.last().map_or(1, |e| e.line);
    let pa_per_unit = resolve_pressure_unit(keys.get("UnitPressure"), declared_units, header_end, "UnitPressure")?;
    let m_per_unit = metres_per_unit(&keys)?;
    let (row_pitch, _) = keys.positive("LDistX", header_end)?;
    let (col_pitch, _) = keys.positive("LDistY", header_end)?;
    let first_cell = sensor_window(&keys, &lay)?;
    let side = foot_side(&keys)?;
    let (format, times_s) = format_and_times(&keys, &lay, header_end)?;
    let peak_pa: Vec<f64> = peak_values.iter().map(|&v| v * pa_per_unit).collect();
    for v in frames_raw.iter_mut() {
        *v *= pa_per_unit;
    }
    // Divide by exact integers where the unit allows (mm, cm): no 1e-3 rounding.
    let metres = |v: f64| {
        if m_per_unit == 1.0e-3 {
            v / 1000.0
        } else if m_per_unit == 1.0e-2 {
            v / 100.0
        } else {
            v * m_per_unit
        }
    };
    let grid = PressureGrid { rows: lay.rows, cols: lay.cols, row_pitch_m: metres(row_pitch), col_pitch_m: metres(col_pitch), first_cell, active };
    let recording = PressureRecording {
        grid,
        times_s,
        frames_pa: frames_raw,
        peak_pa: Some(peak_pa),
        placement: SensorPlacement::FloorPlate,
        side,
        format,
    };
    Ok(PressureUpload { recording, stored_bytes: without_ranges(bytes, &removed_ranges), removed_fields })
}

fn push_unique(list: &mut Vec<String>, name: &str) {
    if !list.iter().any(|n| n == name) {
        list.push(name.to_string());
    }
}

fn is_layout_key(key: &str) -> bool {
    ["SensCountX", "SensCountY", "MinIdx", "MaxIdx"]
        .iter()
        .any(|k| k.eq_ignore_ascii_case(key))
}

fn section_of(name: &str, line: usize) -> Result<Section, ParseError> {
    if name.eq_ignore_ascii_case("customer") {
        return Ok(Section::Customer);
    }
    if name.eq_ignore_ascii_case("data") {
        return Ok(Section::Peak);
    }
    match name.get(..4) {
        Some(prefix) if prefix.eq_ignore_ascii_case("data") => {
            let digits = name.get(4..).unwrap_or("");
            let k = digits.trim().parse::<i64>().map_err(|_| {
                ParseError::at_line(
                    line,
                    format!("section [{name}]: expected [Data] or [Data<frame number>]"),
                )
            })?;
            Ok(Section::Frame(k))
        }
        _ => Ok(Section::Header),
    }
}

fn section_name(s: Section) -> String {
    match s {
        Section::Peak => "[Data]".to_string(),
        Section::Frame(k) => format!("[Data{k}]"),
        Section::Customer => "[Customer]".to_string(),
        Section::Header | Section::Preamble => "the header".to_string(),
    }
}

/// Checks that a new data block is the one expected next.
fn start_block(
    section: Section,
    line: &RawLine<'_>,
    lay: &Layout,
    peak_seen: bool,
    frames_read: usize,
    frames_raw: &mut Vec<f64>,
) -> Result<(), ParseError> {
    match section {
        Section::Peak if peak_seen => Err(ParseError::at_line(
            line.number,
            "a second [Data] section; expected one peak image",
        )),
        Section::Peak => Ok(()),
        Section::Frame(k) => {
            let Some((lo, hi)) = lay.frame_range else {
                return Err(ParseError::at_line(
                    line.number,
                    format!("frame section [Data{k}] but no MinIdx/MaxIdx; expected the frame range in [General]"),
                ));
            };
            if !peak_seen {
                return Err(ParseError::at_line(
                    line.number,
                    format!("[Data{k}] before the [Data] peak image; expected [Data] first"),
                ));
            }
            let expected = lo.saturating_add(frames_read as i64);
            if k < lo || k > hi {
                return Err(ParseError::at_line(
                    line.number,
                    format!("frame [Data{k}] is outside MinIdx={lo}..MaxIdx={hi}"),
                ));
            }
            if k != expected {
                let why = if k < expected {
                    "duplicate or out-of-order frame"
                } else {
                    "missing frame"
                };
                return Err(ParseError::at_line(
                    line.number,
                    format!("{why}: expected [Data{expected}] (frames MinIdx..MaxIdx in order), found [Data{k}]"),
                ));
            }
            if frames_raw.capacity() == 0 {
                // Reserve what the file can hold at most, never what the header claims.
                frames_raw.reserve(lay.frame_count.saturating_mul(lay.cells).min(1 << 22));
            }
            Ok(())
        }
        _ => Ok(()),
    }
}

/// Checks that the block being read has all its rows; `line` is where it ended.
fn finish_block(
    block: &Option<(Section, usize, usize)>,
    lay: Option<&Layout>,
    line: usize,
) -> Result<(), ParseError> {
    if let (Some((sec, _, rows_done)), Some(lay)) = (block, lay) {
        if *rows_done != lay.rows {
            return Err(ParseError::at_line(
                line,
                format!(
                    "{} ended after {rows_done} rows; expected SensCountX = {} rows",
                    section_name(*sec),
                    lay.rows
                ),
            ));
        }
    }
    Ok(())
}

/// Reads one tab-separated row of exactly `cols` cells, calling `sink` per cell.
#[inline]
fn read_row(
    text: &[u8],
    line: usize,
    cols: usize,
    mut sink: impl FnMut(CellValue) -> Result<(), ParseError>,
) -> Result<(), ParseError> {
    let text = text.trim_ascii_end();
    let mut n = 0usize;
    for token in text.split(|&b| b == b'\t') {
        n += 1;
        if n > cols {
            return Err(ParseError::at_line(
                line,
                format!(
                    "more than SensCountY = {cols} values ({} found)",
                    text.split(|&b| b == b'\t').count()
                ),
            ));
        }
        if trim(token).is_empty() {
            return Err(ParseError::at_line(
                line,
                format!("value {n} is empty; expected a number or -1"),
            ));
        }
        sink(parse_cell(token, line, n, true)?)?;
    }
    if n < cols {
        return Err(ParseError::at_line(
            line,
            format!("{n} values; expected SensCountY = {cols} tab-separated values"),
        ));
    }
    Ok(())
}

/// Writes `rec` as a footscan "CadCam" APD with frames: CRLF lines,
/// `UnitPressure=N/cm2`, `UnitDistance=mm`, `UnitTime=ms`, `MinIdx=1`,
/// `[Data]` = the recording's peak image (its own, else the maximum over
/// frames), `-1` at inactive cells. Values are written with the shortest
/// text that reads back to the same `f64` in N/cm2.
pub fn write_footscan_apd(rec: &PressureRecording, out: &mut Vec<u8>) -> Result<(), ApdWriteError> {
    let g = &rec.grid;
    let cells = g.rows.saturating_mul(g.cols);
    let frames = rec.times_s.len();
    if g.active.len() != cells {
        return Err(ApdWriteError::SizeMismatch {
            what: "grid.active",
            expected: cells,
            found: g.active.len(),
        });
    }
    if rec.frames_pa.len() != frames.saturating_mul(cells) {
        return Err(ApdWriteError::SizeMismatch {
            what: "frames_pa",
            expected: frames.saturating_mul(cells),
            found: rec.frames_pa.len(),
        });
    }
    if let Some(p) = &rec.peak_pa {
        if p.len() != cells {
            return Err(ApdWriteError::SizeMismatch {
                what: "peak_pa",
                expected: cells,
                found: p.len(),
            });
        }
    }
    if frames < 2 {
        return Err(ApdWriteError::TooFewFrames { frames });
    }
    let t0 = rec.times_s.first().copied().unwrap_or(0.0);
    if t0 != 0.0 {
        return Err(ApdWriteError::FirstFrameNotAtZero { t0_s: t0 });
    }
    let dt = rec.times_s.get(1).copied().unwrap_or(0.0);
    if !dt.is_finite() || dt <= 0.0 {
        return Err(ApdWriteError::UnevenTimes {
            frame: 1,
            t_s: dt,
            dt_s: dt,
        });
    }
    for (k, &t) in rec.times_s.iter().enumerate() {
        if !t.is_finite() || (t - k as f64 * dt).abs() > 1e-9 + 1e-6 * dt {
            return Err(ApdWriteError::UnevenTimes {
                frame: k,
                t_s: t,
                dt_s: dt,
            });
        }
    }
    for (what, v) in [
        ("row pitch", g.row_pitch_m),
        ("column pitch", g.col_pitch_m),
    ] {
        if !v.is_finite() || v <= 0.0 {
            return Err(ApdWriteError::BadValue {
                what: what.to_string(),
                value: v,
            });
        }
    }
    for (i, &v) in rec.frames_pa.iter().enumerate() {
        let cell = i % cells.max(1);
        let inactive = !g.active.get(cell).copied().unwrap_or(false);
        if !v.is_finite() || v < 0.0 {
            return Err(ApdWriteError::BadValue {
                what: format!("frame {} cell {cell}", i / cells.max(1)),
                value: v,
            });
        }
        if inactive && v != 0.0 {
            // It would be written as -1 and the load lost.
            return Err(ApdWriteError::BadValue {
                what: format!("frame {} cell {cell}, an inactive cell,", i / cells.max(1)),
                value: v,
            });
        }
    }
    let peak = rec.peak_image_pa();
    for (i, &v) in peak.iter().enumerate() {
        if !v.is_finite() || v < 0.0 {
            return Err(ApdWriteError::BadValue {
                what: format!("peak cell {i}"),
                value: v,
            });
        }
    }

    let mut s = String::with_capacity(64 + (frames + 1) * cells * 4);
    // Writing into a String cannot fail; `let _` keeps the code free of unwraps.
    let _ = write!(
        s,
        "[General]\r\nDescription=footscan CadCam export (podokin writer)\r\nUnitDistance=mm\r\nUnitPressure=N/cm2\r\nUnitTime=ms\r\nMinIdx=1\r\nMaxIdx={frames}\r\nTimeDiff={}\r\n",
        dt * 1000.0
    );
    match rec.side {
        Some(Side::L) => s.push_str("FootSide=L\r\n"),
        Some(Side::R) => s.push_str("FootSide=R\r\n"),
        None => {}
    }
    let _ = write!(
        s,
        "\r\n[Technical]\r\nMaxSensorsX={}\r\nMaxSensorsY={}\r\nStartSensX={}\r\nStartSensY={}\r\nSensCountX={}\r\nSensCountY={}\r\nLDistX={}\r\nLDistY={}\r\n",
        g.first_cell.0.saturating_add(g.rows),
        g.first_cell.1.saturating_add(g.cols),
        g.first_cell.0,
        g.first_cell.1,
        g.rows,
        g.cols,
        g.row_pitch_m * 1000.0,
        g.col_pitch_m * 1000.0
    );
    let block = |s: &mut String, header: &str, values: &[f64]| {
        let _ = write!(s, "\r\n[{header}]\r\n");
        for (r, row) in values.chunks(g.cols.max(1)).enumerate() {
            for (c, &v) in row.iter().enumerate() {
                if c > 0 {
                    s.push('\t');
                }
                if g.active.get(r * g.cols + c).copied().unwrap_or(false) {
                    let _ = write!(s, "{}", v / 1.0e4);
                } else {
                    s.push_str("-1");
                }
            }
            s.push_str("\r\n");
        }
    };
    block(&mut s, "Data", &peak);
    for k in 0..frames {
        let frame = rec.frames_pa.get(k * cells..(k + 1) * cells).unwrap_or(&[]);
        block(&mut s, &format!("Data{}", k + 1), frame);
    }
    out.extend_from_slice(s.as_bytes());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const SMALL: &str = "[General]\nUnitPressure=N/cm2\nMinIdx=3\nMaxIdx=4\nTimeDiff=2\nUnitTime=ms\nFootSide=R\n\n[Customer]\nLastName=X\n\n[Technical]\nSensCountX=2\nSensCountY=3\nLDistX=7.62\nLDistY=5.08\n\n[Data]\n1\t2\t-1\n0\t4\t-1\n\n[Data3]\n1\t0\t-1\n0\t4\t-1\n\n[Data4]\n0\t2\t-1\n0\t-1\t0\n";

    #[test]
    fn small_footscan_file_reads_with_times_mask_and_units() {
        let up = read_apd(SMALL.as_bytes(), None).unwrap();
        let r = &up.recording;
        assert_eq!(r.format, PressureFormat::FootscanApd);
        assert_eq!((r.grid.rows, r.grid.cols), (2, 3));
        assert_eq!(r.grid.row_pitch_m, 0.00762);
        assert_eq!(r.grid.col_pitch_m, 0.00508);
        assert_eq!(r.grid.active, vec![true, true, false, true, true, false]);
        assert_eq!(r.times_s, vec![0.0, 0.002]);
        assert_eq!(r.frame(1), &[0.0, 2.0e4, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!(r.side, Some(Side::R));
        assert_eq!(up.removed_fields, vec!["[Customer]".to_string()]);
        assert!(!String::from_utf8_lossy(&up.stored_bytes).contains("LastName"));
    }

    #[test]
    fn missing_frame_is_an_error_naming_the_frame_expected() {
        let text = SMALL.replace("[Data3]", "[Data5]");
        let e = read_apd(text.as_bytes(), None).unwrap_err();
        assert_eq!(e.location, super::super::Location::Line(22));
        assert!(e.message.contains("outside MinIdx=3..MaxIdx=4"), "{e}");
        let text = SMALL.replace("[Data3]", "[Data4]");
        let e = read_apd(text.as_bytes(), None).unwrap_err();
        assert!(e.message.contains("missing frame: expected [Data3]"), "{e}");
        let text = SMALL.replace("[Data4]", "[Data3]");
        let e = read_apd(text.as_bytes(), None).unwrap_err();
        assert_eq!(e.location, super::super::Location::Line(26));
        assert!(e.message.contains("duplicate or out-of-order"), "{e}");
    }
}
