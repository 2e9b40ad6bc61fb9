//! podokin's own pressure layouts, CSV and JSON, for plates whose software
//! exports none of the formats above. Both carry the same content.
//!
//! # CSV
//!
//! Comma-separated, UTF-8, LF or CRLF. Line 1 is the magic line
//! `podokin-pressure-csv,1`. Then `key,value` lines in any order, each at
//! most once, then an optional `peak` line, then the line `frames` and one
//! line per frame. Blank lines are skipped; lines starting with `#` are
//! free-text comments and are removed before the file is stored.
//!
//! ```text
//! podokin-pressure-csv,1
//! units,kPa                 N/cm2 | kPa | MPa | Pa; if absent, the upload's `units`
//! rows,2                    grid rows (>= 1)
//! cols,3                    values per row (>= 1)
//! row_pitch_m,0.00762       distance between rows, m (> 0)
//! col_pitch_m,0.00508       distance between columns, m (> 0)
//! first_cell,0,0            optional: plate cell of grid cell (0, 0) (default 0,0)
//! placement,floor_plate     optional: floor_plate (default) | in_shoe
//! side,L                    optional: L | R
//! peak,1,2,-1,0,4,-1        optional: the peak image, rows*cols values row-major
//! frames                    the frames follow (zero or more)
//! 0,1,0,-1,0,4,-1           time_s, then rows*cols values row-major
//! 0.002,0,2,-1,0,0,-1
//! ```
//!
//! # JSON
//!
//! One object; unknown keys are refused (so nothing identifying can ride
//! along unnoticed):
//!
//! ```text
//! {"podokin_pressure": 1, "units": "kPa", "rows": 2, "cols": 3,
//!  "row_pitch_m": 0.00762, "col_pitch_m": 0.00508,
//!  "first_cell": [0, 0], "placement": "floor_plate", "side": "L",
//!  "peak": [1, 2, -1, 0, 4, -1],
//!  "times_s": [0, 0.002],
//!  "frames": [[1, 0, -1, 0, 4, -1], [0, 2, -1, 0, 0, -1]]}
//! ```
//! `units`, `first_cell`, `placement`, `side` and `peak` are optional;
//! `times_s` and `frames` may be empty if `peak` is given.
//!
//! # Rules (both)
//! - `-1` is a cell that never loads: a cell is inactive iff it is `-1` in
//!   the first data line (the peak image, else the first frame), and an
//!   inactive cell must be `-1` everywhere (an active one never `-1`).
//! - Values are finite and >= 0; times are finite and strictly increasing,
//!   on the file's own clock (not shifted to start at 0).
//! - At least a peak image or one frame.

use serde::Deserialize;
use serde_json::value::RawValue;

use super::pressure_common::{
    check_offset, check_size, last_line_number, lines, parse_cell, parse_number, pascals_per_unit,
    reject_utf16, resolve_pressure_unit, shown, trim, utf8, without_ranges, CellValue, MAX_VALUES,
    PRESSURE_UNITS,
};
use super::{ParseError, PressureUpload};
use crate::recording::{PressureFormat, PressureGrid, PressureRecording, SensorPlacement, Side};

/// Line 1 of a podokin pressure CSV.
pub const CSV_MAGIC: &str = "podokin-pressure-csv,1";

/// What the header of either layout says.
struct Meta {
    rows: usize,
    cols: usize,
    row_pitch_m: f64,
    col_pitch_m: f64,
    first_cell: (usize, usize),
    placement: SensorPlacement,
    side: Option<Side>,
    pa_per_unit: f64,
}

/// Collects data lines into a recording, enforcing the `-1` mask rule.
struct Builder {
    cells: usize,
    pa_per_unit: f64,
    active: Option<Vec<bool>>,
    mask_line: usize,
    peak: Option<Vec<f64>>,
    times_s: Vec<f64>,
    frames_pa: Vec<f64>,
}

impl Builder {
    fn new(cells: usize, pa_per_unit: f64) -> Self {
        Builder {
            cells,
            pa_per_unit,
            active: None,
            mask_line: 0,
            peak: None,
            times_s: Vec::new(),
            frames_pa: Vec::new(),
        }
    }

    /// Converts one data line's cells (file units) into `out`, Pa.
    fn cells_into(
        &mut self,
        values: &[CellValue],
        line: usize,
        first_column: usize,
        out: &mut Vec<f64>,
    ) -> Result<(), ParseError> {
        if values.len() != self.cells {
            return Err(ParseError::at_line(
                line,
                format!(
                    "{} values; expected rows * cols = {} values",
                    values.len(),
                    self.cells
                ),
            ));
        }
        let active = self
            .active
            .get_or_insert_with(|| values.iter().map(|v| *v != CellValue::Inactive).collect());
        if self.mask_line == 0 {
            self.mask_line = line;
        }
        for (i, (v, &a)) in values.iter().zip(active.iter()).enumerate() {
            match (v, a) {
                (CellValue::Pressure(p), true) => out.push(p * self.pa_per_unit),
                (CellValue::Inactive, false) => out.push(0.0),
                (CellValue::Inactive, true) => {
                    return Err(ParseError::at_line(
                        line,
                        format!(
                            "value {} is -1 but that cell is active on line {}; expected -1 only for cells that never load",
                            i + first_column,
                            self.mask_line
                        ),
                    ))
                }
                (CellValue::Pressure(_), false) => {
                    return Err(ParseError::at_line(
                        line,
                        format!("value {} is a pressure but that cell is -1 (never loads) on line {}; expected -1", i + first_column, self.mask_line),
                    ))
                }
            }
        }
        Ok(())
    }

    fn peak(
        &mut self,
        values: &[CellValue],
        line: usize,
        first_column: usize,
    ) -> Result<(), ParseError> {
        let mut out = Vec::with_capacity(self.cells);
        self.cells_into(values, line, first_column, &mut out)?;
        self.peak = Some(out);
        Ok(())
    }

    fn frame(
        &mut self,
        t: f64,
        values: &[CellValue],
        line: usize,
        first_column: usize,
    ) -> Result<(), ParseError> {
        if !t.is_finite() {
            return Err(ParseError::at_line(
                line,
                "time: expected a finite number of seconds",
            ));
        }
        if let Some(&prev) = self.times_s.last() {
            if t <= prev {
                return Err(ParseError::at_line(line, format!("time {t} s is not after the previous frame's {prev} s; expected increasing times")));
            }
        }
        if (self.times_s.len() + 2).saturating_mul(self.cells) > MAX_VALUES {
            return Err(ParseError::at_line(
                line,
                format!("too many frames; expected at most {MAX_VALUES} values in all"),
            ));
        }
        let mut frames = std::mem::take(&mut self.frames_pa);
        let r = self.cells_into(values, line, first_column, &mut frames);
        self.frames_pa = frames;
        r?;
        self.times_s.push(t);
        Ok(())
    }

    fn finish(
        self,
        meta: Meta,
        format: PressureFormat,
        end_line: usize,
    ) -> Result<PressureRecording, ParseError> {
        let Some(active) = self.active else {
            return Err(ParseError::at_line(
                end_line,
                "no data; expected a peak line or at least one frame",
            ));
        };
        Ok(PressureRecording {
            grid: PressureGrid {
                rows: meta.rows,
                cols: meta.cols,
                row_pitch_m: meta.row_pitch_m,
                col_pitch_m: meta.col_pitch_m,
                first_cell: meta.first_cell,
                active,
            },
            times_s: self.times_s,
            frames_pa: self.frames_pa,
            peak_pa: self.peak,
            placement: meta.placement,
            side: meta.side,
            format,
        })
    }
}

fn placement_of(text: &str, line: usize) -> Result<SensorPlacement, ParseError> {
    match text.trim() {
        "floor_plate" => Ok(SensorPlacement::FloorPlate),
        "in_shoe" => Ok(SensorPlacement::InShoe),
        other => Err(ParseError::at_line(
            line,
            format!(
                "placement: expected floor_plate or in_shoe, found {}",
                shown(other.as_bytes())
            ),
        )),
    }
}

fn side_of(text: &str, line: usize) -> Result<Side, ParseError> {
    match text.trim() {
        "L" => Ok(Side::L),
        "R" => Ok(Side::R),
        other => Err(ParseError::at_line(
            line,
            format!("side: expected L or R, found {}", shown(other.as_bytes())),
        )),
    }
}

fn positive_pitch(x: f64, line: usize, key: &str) -> Result<f64, ParseError> {
    if x > 0.0 && x.is_finite() {
        Ok(x)
    } else {
        Err(ParseError::at_line(
            line,
            format!("{key}: expected a pitch > 0 in metres, found {x}"),
        ))
    }
}

/// Reads the podokin pressure CSV layout (module doc).
pub fn read_csv(bytes: &[u8], declared_units: Option<&str>) -> Result<PressureUpload, ParseError> {
    reject_utf16(bytes)?;
    let mut removed_ranges = Vec::new();
    let mut removed_fields: Vec<String> = Vec::new();
    let mut keys: Vec<(String, String, usize)> = Vec::new();
    let mut builder: Option<(Builder, Meta)> = None;
    let mut in_frames = false;
    let mut magic_seen = false;
    let mut last_key_line = 1;
    let mut values: Vec<CellValue> = Vec::new();

    for line in lines(bytes) {
        let text = trim(line.text);
        if text.first() == Some(&b'#') {
            removed_ranges.push((line.start, line.end));
            if removed_fields.is_empty() {
                removed_fields.push("# comment".to_string());
            }
            continue;
        }
        if text.is_empty() {
            continue;
        }
        if !magic_seen {
            if text != CSV_MAGIC.as_bytes() {
                return Err(ParseError::at_line(
                    line.number,
                    format!("expected the first line {CSV_MAGIC}, found {}", shown(text)),
                ));
            }
            magic_seen = true;
            continue;
        }
        let s = utf8(&line)?.trim();
        let (head, rest) = s.split_once(',').unwrap_or((s, ""));
        let head = head.trim();
        let is_data = in_frames || head == "peak";
        if !is_data && head != "frames" {
            if keys.iter().any(|k| k.0 == head) {
                return Err(ParseError::at_line(
                    line.number,
                    format!(
                        "duplicate key {}; expected each key once",
                        shown(head.as_bytes())
                    ),
                ));
            }
            if builder.is_some() {
                return Err(ParseError::at_line(
                    line.number,
                    format!(
                        "key {} after the peak line; expected keys first",
                        shown(head.as_bytes())
                    ),
                ));
            }
            if ![
                "units",
                "rows",
                "cols",
                "row_pitch_m",
                "col_pitch_m",
                "first_cell",
                "placement",
                "side",
            ]
            .contains(&head)
            {
                return Err(ParseError::at_line(
                    line.number,
                    format!("unknown key {}; expected units, rows, cols, row_pitch_m, col_pitch_m, first_cell, placement, side, peak or frames", shown(head.as_bytes())),
                ));
            }
            keys.push((head.to_string(), rest.trim().to_string(), line.number));
            last_key_line = line.number;
            continue;
        }
        if builder.is_none() {
            let meta = csv_meta(&keys, declared_units, last_key_line, line.number)?;
            let cells = meta.rows * meta.cols;
            builder = Some((Builder::new(cells, meta.pa_per_unit), meta));
        }
        let Some((b, _)) = builder.as_mut() else {
            continue;
        };
        if head == "frames" && !in_frames {
            if !rest.trim().is_empty() {
                return Err(ParseError::at_line(
                    line.number,
                    "expected the line `frames` alone",
                ));
            }
            in_frames = true;
            continue;
        }
        if head == "peak" && !in_frames {
            if b.peak.is_some() {
                return Err(ParseError::at_line(
                    line.number,
                    "a second peak line; expected one",
                ));
            }
            split_cells(rest.as_bytes(), line.number, 2, b.cells, &mut values)?;
            b.peak(&values, line.number, 2)?;
            continue;
        }
        // A frame line: time, then the cells.
        let t = parse_number(head.as_bytes(), line.number, "time_s (value 1)")?;
        split_cells(rest.as_bytes(), line.number, 2, b.cells, &mut values)?;
        b.frame(t, &values, line.number, 2)?;
    }
    let end_line = last_line_number(bytes);
    if !magic_seen {
        return Err(ParseError::at_line(
            end_line,
            format!("empty file; expected the first line {CSV_MAGIC}"),
        ));
    }
    let Some((b, meta)) = builder else {
        return Err(ParseError::at_line(
            end_line,
            "the file ends in the header; expected a peak line or `frames` and frame lines",
        ));
    };
    let recording = b.finish(meta, PressureFormat::PodokinCsv, end_line)?;
    Ok(PressureUpload {
        recording,
        stored_bytes: without_ranges(bytes, &removed_ranges),
        removed_fields,
    })
}

fn split_cells(
    text: &[u8],
    line: usize,
    first_column: usize,
    cells: usize,
    out: &mut Vec<CellValue>,
) -> Result<(), ParseError> {
    out.clear();
    if trim(text).is_empty() {
        return Err(ParseError::at_line(
            line,
            format!("no values; expected rows * cols = {cells} values"),
        ));
    }
    for (i, token) in text.split(|&b| b == b',').enumerate() {
        if out.len() >= cells {
            return Err(ParseError::at_line(
                line,
                format!(
                    "more than rows * cols = {cells} values ({} found)",
                    text.split(|&b| b == b',').count()
                ),
            ));
        }
        out.push(parse_cell(token, line, i + first_column, false)?);
    }
    Ok(())
}

fn csv_meta(
    keys: &[(String, String, usize)],
    declared_units: Option<&str>,
    last_key_line: usize,
    data_line: usize,
) -> Result<Meta, ParseError> {
    let get = |k: &str| keys.iter().find(|e| e.0 == k).map(|e| (e.1.as_str(), e.2));
    let need = |k: &str| {
        get(k).ok_or_else(|| {
            ParseError::at_line(
                data_line,
                format!("missing key {k} before the data; expected `{k},<value>`"),
            )
        })
    };
    let whole = |k: &str, v: &str, l: usize| {
        v.trim().parse::<usize>().map_err(|_| {
            ParseError::at_line(
                l,
                format!(
                    "{k}: expected a whole number >= 0, found {}",
                    shown(v.as_bytes())
                ),
            )
        })
    };
    let (r, rl) = need("rows")?;
    let rows = whole("rows", r, rl)?;
    let (c, cl) = need("cols")?;
    let cols = whole("cols", c, cl)?;
    check_size(rows, cols, 0, rl.max(cl))?;
    let (rp, rpl) = need("row_pitch_m")?;
    let row_pitch_m = positive_pitch(
        parse_number(rp.as_bytes(), rpl, "row_pitch_m")?,
        rpl,
        "row_pitch_m",
    )?;
    let (cp, cpl) = need("col_pitch_m")?;
    let col_pitch_m = positive_pitch(
        parse_number(cp.as_bytes(), cpl, "col_pitch_m")?,
        cpl,
        "col_pitch_m",
    )?;
    let first_cell = match get("first_cell") {
        None => (0, 0),
        Some((v, l)) => match v.split_once(',') {
            Some((a, b)) => (
                check_offset(whole("first_cell", a, l)?, l, "first_cell")?,
                check_offset(whole("first_cell", b, l)?, l, "first_cell")?,
            ),
            None => {
                return Err(ParseError::at_line(
                    l,
                    "first_cell: expected two whole numbers `first_cell,row,col`",
                ))
            }
        },
    };
    let placement = match get("placement") {
        None => SensorPlacement::FloorPlate,
        Some((v, l)) => placement_of(v, l)?,
    };
    let side = match get("side") {
        None => None,
        Some((v, l)) => Some(side_of(v, l)?),
    };
    let pa_per_unit = resolve_pressure_unit(get("units"), declared_units, last_key_line, "units")?;
    Ok(Meta {
        rows,
        cols,
        row_pitch_m,
        col_pitch_m,
        first_cell,
        placement,
        side,
        pa_per_unit,
    })
}

/// The JSON object, each field kept raw so that errors can name its line.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct JsonLayout<'a> {
    #[serde(borrow)]
    podokin_pressure: Option<&'a RawValue>,
    #[serde(borrow)]
    units: Option<&'a RawValue>,
    #[serde(borrow)]
    rows: Option<&'a RawValue>,
    #[serde(borrow)]
    cols: Option<&'a RawValue>,
    #[serde(borrow)]
    row_pitch_m: Option<&'a RawValue>,
    #[serde(borrow)]
    col_pitch_m: Option<&'a RawValue>,
    #[serde(borrow)]
    first_cell: Option<&'a RawValue>,
    #[serde(borrow)]
    placement: Option<&'a RawValue>,
    #[serde(borrow)]
    side: Option<&'a RawValue>,
    #[serde(borrow)]
    peak: Option<&'a RawValue>,
    #[serde(borrow)]
    times_s: Option<&'a RawValue>,
    #[serde(borrow)]
    frames: Option<&'a RawValue>,
}

/// 1-based line of a raw value inside `text`.
fn line_of(text: &str, raw: &RawValue) -> usize {
    let offset = (raw.get().as_ptr() as usize).saturating_sub(text.as_ptr() as usize);
    1 + text
        .as_bytes()
        .get(..offset)
        .map_or(0, |b| b.iter().filter(|&&c| c == b'\n').count())
}

/// A serde_json error as a located [`ParseError`]; string contents are
/// blanked so that a value from the file is never echoed.
fn json_error(e: &serde_json::Error, base_line: usize, last_line: usize, what: &str) -> ParseError {
    let mut message = String::new();
    let mut in_quotes = false;
    let full = e.to_string();
    let core = full.split(" at line ").next().unwrap_or(&full);
    for ch in core.chars() {
        if ch == '"' {
            in_quotes = !in_quotes;
            message.push_str(if in_quotes { "\"..." } else { "\"" });
        } else if !in_quotes {
            message.push(ch);
        }
    }
    // serde_json places an end-of-file error after the final newline.
    let line = (base_line + e.line().saturating_sub(1)).min(last_line);
    ParseError::at_line(line.max(1), format!("{what}: {message}"))
}

fn json_field<'a, T: Deserialize<'a>>(
    text: &str,
    raw: &'a RawValue,
    what: &str,
) -> Result<T, ParseError> {
    serde_json::from_str(raw.get()).map_err(|e| {
        let base = line_of(text, raw);
        json_error(&e, base, base + raw.get().matches('\n').count(), what)
    })
}

/// A JSON number or -1 as a cell.
fn json_cells(
    text: &str,
    raw: &RawValue,
    what: &str,
    cells: usize,
    out: &mut Vec<CellValue>,
) -> Result<(), ParseError> {
    let line = line_of(text, raw);
    let numbers: Vec<f64> = json_field(text, raw, what)?;
    if numbers.len() != cells {
        return Err(ParseError::at_line(
            line,
            format!(
                "{what} has {} values; expected rows * cols = {cells}",
                numbers.len()
            ),
        ));
    }
    out.clear();
    for (i, &v) in numbers.iter().enumerate() {
        out.push(if v == -1.0 {
            CellValue::Inactive
        } else if v >= 0.0 && v.is_finite() {
            CellValue::Pressure(v)
        } else {
            return Err(ParseError::at_line(
                line,
                format!(
                    "{what} value {}: {v}; expected a finite pressure >= 0 or -1 (never loads)",
                    i + 1
                ),
            ));
        });
    }
    Ok(())
}

/// The text of a JSON upload: UTF-8 (an invalid byte is an error naming
/// its line), a leading byte-order mark dropped.
fn json_text(bytes: &[u8]) -> Result<&str, ParseError> {
    reject_utf16(bytes)?;
    let text = match std::str::from_utf8(bytes) {
        Ok(t) => t,
        Err(e) => {
            let line = 1 + bytes
                .get(..e.valid_up_to())
                .map_or(0, |b| b.iter().filter(|&&c| c == b'\n').count());
            return Err(ParseError::at_line(
                line,
                "expected UTF-8 JSON text, found an invalid byte",
            ));
        }
    };
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    Ok(text)
}

/// The version check and the grid, placement, side and units of a JSON
/// upload; the grid's cell count beside them.
fn json_meta(text: &str, layout: &JsonLayout<'_>, declared_units: Option<&str>) -> Result<(Meta, usize), ParseError> {
    let missing =
        |k: &str| ParseError::at_line(1, format!("missing key \"{k}\"; expected it in the object"));
    let version_raw = layout
        .podokin_pressure
        .ok_or_else(|| missing("podokin_pressure"))?;
    let version: u32 = json_field(text, version_raw, "podokin_pressure")?;
    if version != 1 {
        return Err(ParseError::at_line(
            line_of(text, version_raw),
            format!("podokin_pressure: version {version}; expected 1"),
        ));
    }
    let whole = |k: &str, raw: Option<&RawValue>| -> Result<(usize, usize), ParseError> {
        let raw = raw.ok_or_else(|| missing(k))?;
        Ok((json_field::<usize>(text, raw, k)?, line_of(text, raw)))
    };
    let (rows, rows_line) = whole("rows", layout.rows)?;
    let (cols, cols_line) = whole("cols", layout.cols)?;
    let cells = check_size(rows, cols, 0, rows_line.max(cols_line))?;
    let pitch = |k: &str, raw: Option<&RawValue>| -> Result<f64, ParseError> {
        let raw = raw.ok_or_else(|| missing(k))?;
        positive_pitch(json_field::<f64>(text, raw, k)?, line_of(text, raw), k)
    };
    let row_pitch_m = pitch("row_pitch_m", layout.row_pitch_m)?;
    let col_pitch_m = pitch("col_pitch_m", layout.col_pitch_m)?;
    let first_cell = match layout.first_cell {
        None => (0, 0),
        Some(raw) => {
            let [r, c]: [usize; 2] = json_field(text, raw, "first_cell")?;
            let l = line_of(text, raw);
            (
                check_offset(r, l, "first_cell")?,
                check_offset(c, l, "first_cell")?,
            )
        }
    };
    let placement = match layout.placement {
        None => SensorPlacement::FloorPlate,
        Some(raw) => placement_of(
            &json_field::<String>(text, raw, "placement")?,
            line_of(text, raw),
        )?,
    };
    let side = match layout.side {
        None => None,
        Some(raw) => Some(side_of(
            &json_field::<String>(text, raw, "side")?,
            line_of(text, raw),
        )?),
    };
    let units = match layout.units {
        None => None,
        Some(raw) => Some((
            json_field::<String>(text, raw, "units")?,
            line_of(text, raw),
        )),
    };
    if let Some((u, l)) = &units {
        if pascals_per_unit(u).is_none() {
            return Err(ParseError::at_line(
                *l,
                format!(
                    "units: unknown pressure unit {}; expected one of {PRESSURE_UNITS}",
                    shown(u.as_bytes())
                ),
            ));
        }
    }
    let pa_per_unit = resolve_pressure_unit(
        units.as_ref().map(|(u, l)| (u.as_str(), *l)),
        declared_units,
        1,
        "\"units\"",
    )?;
    let meta = Meta {
        rows,
        cols,
        row_pitch_m,
        col_pitch_m,
        first_cell,
        placement,
        side,
        pa_per_unit,
    };
    Ok((meta, cells))
}

/// Reads the podokin pressure JSON layout (module doc).
pub fn read_json(bytes: &[u8], declared_units: Option<&str>) -> Result<PressureUpload, ParseError> {
    let text = json_text(bytes)?;
    let end_line = last_line_number(bytes);
    let layout: JsonLayout<'_> =
        serde_json::from_str(text).map_err(|e| json_error(&e, 1, end_line, "JSON"))?;
    let (meta, cells) = json_meta(text, &layout, declared_units)?;
    let pa_per_unit = meta.pa_per_unit;
    let mut b = Builder::new(cells, pa_per_unit);
    let mut values = Vec::new();
    if let Some(raw) = layout.peak {
        json_cells(text, raw, "peak", cells, &mut values)?;
        b.peak(&values, line_of(text, raw), 1)?;
    }
    let times: Vec<f64> = match layout.times_s {
        None => Vec::new(),
        Some(raw) => json_field(text, raw, "times_s")?,
    };
    let frames: Vec<&RawValue> = match layout.frames {
        None => Vec::new(),
        Some(raw) => json_field(text, raw, "frames")?,
    };
    if frames.len() != times.len() {
        let line = layout
            .frames
            .or(layout.times_s)
            .map_or(1, |r| line_of(text, r));
        return Err(ParseError::at_line(
            line,
            format!(
                "{} frames but {} times_s; expected one time per frame",
                frames.len(),
                times.len()
            ),
        ));
    }
    if frames.len().saturating_add(1).saturating_mul(cells) > MAX_VALUES {
        let line = layout.frames.map_or(1, |r| line_of(text, r));
        return Err(ParseError::at_line(
            line,
            format!(
                "{} frames of {cells} cells; expected at most {MAX_VALUES} values in all",
                frames.len()
            ),
        ));
    }
    for (k, (&t, raw)) in times.iter().zip(frames.iter()).enumerate() {
        let what = format!("frame {k}");
        json_cells(text, raw, &what, cells, &mut values)?;
        b.frame(t, &values, line_of(text, raw), 1)?;
    }
    let recording = b.finish(meta, PressureFormat::PodokinJson, end_line)?;
    Ok(PressureUpload {
        recording,
        stored_bytes: bytes.to_vec(),
        removed_fields: Vec::new(),
    })
}
