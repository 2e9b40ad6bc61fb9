//! footscan's "Dynamic Roll off" Excel export (`.xls`, a BIFF workbook), as
//! RSscan footscan writes it (tests/data/footscan-xls/, Telfer/pressuRe,
//! MIT). The workbook is read with the `calamine` crate, never by hand.
//!
//! Layout of its one sheet (column A unless said):
//!
//! ```text
//! Dynamic Roll offfor measurement: <name>      identifying: never stored
//! Patient name: <name>                         identifying: never stored
//! Measurement done on <date>                   identifying: never stored
//! Scanning speed;  for the left foot: 0.00 Hertz, for the right foot: 500.00 Hertz
//! Right foot data                              (or Left foot data): the foot
//! Rectangle bottom / 6                         the foot's window on the plate, in
//! Rectangle left / 40                          sensors: each label, its value on
//! Rectangle width / 20                         the next row
//! Rectangle height / 38
//! Frame 0 (0.00 ms)                            a frame: its number and time,
//! 0  0  0.8 ...                                then `height` rows of `width`
//! ...                                          values (A...), newtons per sensor
//! ```
//!
//! **Values are newtons per sensor, not pressure** (a frame's sum is its
//! vertical force); the pressure is the value over the sensor's area. The
//! workbook does not state the sensor size: footscan's documented 7.62 mm
//! (along the rows, the foot's length: 38 rows x 7.62 mm = 29 cm) by
//! 5.08 mm (across) is used, [`FOOTSCAN_ROW_PITCH_M`] and
//! [`FOOTSCAN_COL_PITCH_M`], and the result says so. The grid is the foot's
//! rectangle, placed at plate cell (bottom, left); its first stored row is
//! the heel's end (the sample loads rows 1-5 at heel strike). Frame `k` is
//! at `k / scanning speed` (the header's rate for that foot), which the
//! frame's own `(t ms)` must match to 0.01 ms.
//!
//! **Privacy.** The sheet's name, the title, the `Patient name` line, the
//! measurement date and the workbook's document summary can hold a
//! person's name and the visit's date. None of it is read into the
//! recording, and the bytes to store are not the workbook's: they are a
//! footscan APD written from the parsed recording
//! ([`super::write_footscan_apd`]), which reads back to the same recording
//! (as `footscan_apd`). Error messages name cells (`A18`), never their text.
//!
//! **Hostile workbooks.** calamine has open reports of panics and of huge
//! allocations on malformed `.xls` files. A panic is caught here
//! ([`std::panic::catch_unwind`]) and reported as a parse error; an
//! allocation cannot be caught in-process, so the service parses uploads in
//! a child process with a memory limit (`crate::isolate`), and this reader
//! refuses workbooks above [`MAX_WORKBOOK_BYTES`].

use std::io::Cursor;

use calamine::{Data, Reader, Xls};

use super::pressure_common::{MAX_CELLS, MAX_VALUES};
use super::{Location, ParseError, PressureUpload};
use crate::recording::{PressureFormat, PressureGrid, PressureRecording, SensorPlacement, Side};

/// footscan sensor pitch along the rows (the foot's length), m: 7.62 mm
/// (RSscan footscan plates: 5.08 x 7.62 mm sensors; tests/data/README.md).
pub const FOOTSCAN_ROW_PITCH_M: f64 = 0.00762;
/// footscan sensor pitch across the rows, m: 5.08 mm (same source).
pub const FOOTSCAN_COL_PITCH_M: f64 = 0.00508;
/// Largest workbook read, bytes (our choice: the sample's 329 frames are
/// 2 MB; a 10 s recording at 500 Hz of a 40 x 20 window is ~40 MB).
pub const MAX_WORKBOOK_BYTES: usize = 64 * 1024 * 1024;
/// Largest sheet copied out of calamine, cells (our choice: [`MAX_VALUES`] sensor values
/// plus a header row per frame fit; the sample is 13 176 x 20).
const MAX_SHEET_CELLS: usize = MAX_VALUES;
/// A frame's stated time may differ from `k / rate` by this much, s (the
/// sheet gives ms to two decimals).
const TIME_TOLERANCE_S: f64 = 1e-5 + 1e-9;

/// What is never stored of a workbook (names of fields, not their values).
pub const REMOVED_FIELDS: [&str; 5] =
    ["workbook", "sheet name", "Dynamic Roll off title", "Patient name", "Measurement done on"];

/// The compound-file (OLE2) signature every `.xls` workbook starts with.
const CFB_MAGIC: [u8; 8] = [0xD0, 0xCF, 0x11, 0xE0, 0xA1, 0xB1, 0x1A, 0xE1];

/// True if the bytes are an OLE2 compound file (an Excel 97-2003 workbook).
pub fn looks_like_xls(bytes: &[u8]) -> bool {
    bytes.starts_with(&CFB_MAGIC)
}

/// The sheet's cells as calamine read them, and where they start.
struct Sheet {
    rows: Vec<Vec<Data>>,
    start: (u32, u32),
}

impl Sheet {
    fn cell(&self, r: usize, c: usize) -> &Data {
        self.rows.get(r).and_then(|row| row.get(c)).unwrap_or(&Data::Empty)
    }

    /// A spreadsheet reference (`A18`) for row `r`, column `c` of the range.
    fn at(&self, r: usize, c: usize) -> Location {
        let mut col = self.start.1 as usize + c;
        let mut letters = Vec::new();
        loop {
            letters.push(b'A' + (col % 26) as u8);
            if col < 26 {
                break;
            }
            col = col / 26 - 1;
        }
        letters.reverse();
        Location::Cell(format!("{}{}", String::from_utf8_lossy(&letters), self.start.0 as usize + r + 1))
    }

    fn error(&self, r: usize, c: usize, message: impl Into<String>) -> ParseError {
        ParseError { location: self.at(r, c), message: message.into() }
    }

    fn text(&self, r: usize) -> Option<&str> {
        match self.cell(r, 0) {
            Data::String(s) => Some(s.trim()),
            _ => None,
        }
    }

    fn number(&self, r: usize, c: usize) -> Option<f64> {
        match self.cell(r, c) {
            Data::Float(f) => Some(*f),
            Data::Int(i) => Some(*i as f64),
            _ => None,
        }
    }
}

/// Opens the workbook's first sheet; a calamine panic is an error.
fn open_sheet(bytes: &[u8]) -> Result<Sheet, ParseError> {
    if bytes.len() > MAX_WORKBOOK_BYTES {
        return Err(ParseError::file(format!(
            "workbook of {} bytes; expected at most {MAX_WORKBOOK_BYTES}",
            bytes.len()
        )));
    }
    let read = std::panic::catch_unwind(|| -> Result<Sheet, String> {
        let mut wb = Xls::new(Cursor::new(bytes)).map_err(|e| e.to_string())?;
        let names = wb.sheet_names();
        let first = names.first().cloned().ok_or("no worksheet")?;
        if names.len() > 1 {
            return Err(format!("{} worksheets; expected the one footscan writes", names.len()));
        }
        let range = wb.worksheet_range(&first).map_err(|e| e.to_string())?;
        let (h, w) = range.get_size();
        if h.saturating_mul(w) > MAX_SHEET_CELLS {
            return Err(format!("a sheet of {h} x {w} cells; expected at most {MAX_SHEET_CELLS} cells"));
        }
        let start = range.start().unwrap_or((0, 0));
        Ok(Sheet { rows: range.rows().map(|r| r.to_vec()).collect(), start })
    });
    match read {
        Ok(Ok(sheet)) => Ok(sheet),
        // calamine's messages can quote the sheet's name: not passed on.
        Ok(Err(_)) => Err(ParseError::file(
            "not a readable Excel 97-2003 (.xls) workbook with one sheet; expected footscan's Dynamic Roll off export",
        )),
        Err(_) => Err(ParseError::file(
            "the Excel reader stopped on this workbook (a malformed .xls); expected footscan's Dynamic Roll off export",
        )),
    }
}

/// What the sheet's header says.
#[derive(Default)]
struct Header {
    side: Option<(Side, usize)>,
    rate_hz: [Option<f64>; 2],
    rectangle: [Option<usize>; 4],
}

/// Reads a footscan Dynamic Roll off workbook (module docs).
pub fn read_footscan_xls(bytes: &[u8]) -> Result<PressureUpload, ParseError> {
    let sheet = open_sheet(bytes)?;
    let mut h = Header::default();
    let mut frames: Vec<(usize, usize)> = Vec::new(); // (frame number, header row)
    for r in 0..sheet.rows.len() {
        let Some(t) = sheet.text(r) else { continue };
        if let Some(k) = t.strip_prefix("Frame") {
            frames.push((frame_number(&sheet, r, k)?, r));
        } else if t.starts_with("Scanning speed") {
            h.rate_hz = scanning_speeds(&sheet, r, t)?;
        } else if t == "Left foot data" || t == "Right foot data" {
            let side = if t.starts_with("Left") { Side::L } else { Side::R };
            if let Some((_, first)) = h.side {
                return Err(sheet.error(r, 0, format!("a second foot section (the first is at {}); expected one foot per workbook", sheet.at(first, 0))));
            }
            h.side = Some((side, r));
        } else if let Some(i) = ["Rectangle bottom", "Rectangle left", "Rectangle width", "Rectangle height"]
            .iter()
            .position(|k| t == *k)
        {
            let v = sheet.number(r + 1, 0).filter(|v| v.fract() == 0.0 && *v >= 0.0 && *v <= 100_000.0);
            let v = v.ok_or_else(|| sheet.error(r + 1, 0, "expected a whole number of sensors under the rectangle's label"))?;
            h.rectangle[i] = Some(v as usize);
        }
    }
    let (side, side_row) = h.side.ok_or_else(|| ParseError::file("no `Left foot data` or `Right foot data` section; expected footscan's Dynamic Roll off export"))?;
    let need = |i: usize, what: &str| {
        h.rectangle[i].ok_or_else(|| sheet.error(side_row, 0, format!("no `Rectangle {what}` after the foot section")))
    };
    let (bottom, left, width, height) = (need(0, "bottom")?, need(1, "left")?, need(2, "width")?, need(3, "height")?);
    if width == 0 || height == 0 || width.saturating_mul(height) > MAX_CELLS {
        return Err(sheet.error(side_row, 0, format!("a rectangle of {width} x {height} sensors; expected at least 1 x 1 and at most {MAX_CELLS}")));
    }
    let rate = h.rate_hz[usize::from(side == Side::R)];
    let recording = read_frames(&sheet, &frames, (bottom, left, width, height), side, rate)?;
    let mut stored = Vec::new();
    super::write_footscan_apd(&recording, &mut stored).map_err(|e| ParseError::file(format!("the recording cannot be stored as an APD: {e}")))?;
    // The recording is the stored APD's, read back: later jobs read the
    // stored bytes, and N/cm2 text rounds the pascals by an ulp.
    let mut recording = super::apd::read_apd(&stored, None)
        .map_err(|e| ParseError::file(format!("the stored APD does not read back: {e}")))?
        .recording;
    recording.format = PressureFormat::FootscanXls;
    Ok(PressureUpload {
        recording,
        stored_bytes: stored,
        removed_fields: REMOVED_FIELDS.map(String::from).to_vec(),
    })
}

/// `Frame k (t ms)`: k, checked against its time later.
fn frame_number(sheet: &Sheet, r: usize, rest: &str) -> Result<usize, ParseError> {
    let k = rest.split_whitespace().next().and_then(|k| k.parse::<usize>().ok());
    k.ok_or_else(|| sheet.error(r, 0, "expected `Frame <number> (<time> ms)`"))
}

/// The frame's stated time, s.
fn frame_time_s(sheet: &Sheet, r: usize) -> Result<f64, ParseError> {
    let t = sheet.text(r).unwrap_or("");
    let inner = t.split('(').nth(1).and_then(|x| x.split(')').next()).unwrap_or("");
    let ms = inner.trim().strip_suffix("ms").and_then(|n| n.trim().parse::<f64>().ok());
    ms.filter(|v| v.is_finite())
        .map(|v| v * 1e-3)
        .ok_or_else(|| sheet.error(r, 0, "expected `Frame <number> (<time> ms)`"))
}

/// The scanning speed of each foot, Hz (`[left, right]`; 0 = not recorded).
fn scanning_speeds(sheet: &Sheet, r: usize, t: &str) -> Result<[Option<f64>; 2], ParseError> {
    let mut out = [None, None];
    for (i, key) in ["left foot:", "right foot:"].iter().enumerate() {
        if let Some(rest) = t.split(key).nth(1) {
            let v = rest.split_whitespace().next().and_then(|v| v.parse::<f64>().ok());
            let v = v.filter(|v| v.is_finite() && *v >= 0.0).ok_or_else(|| sheet.error(r, 0, format!("the {key} scanning speed is not a number of Hertz")))?;
            out[i] = (v > 0.0).then_some(v);
        }
    }
    Ok(out)
}

/// The frames: `height` rows of `width` newtons each under each header.
fn read_frames(
    sheet: &Sheet,
    frames: &[(usize, usize)],
    (bottom, left, width, height): (usize, usize, usize, usize),
    side: Side,
    rate_hz: Option<f64>,
) -> Result<PressureRecording, ParseError> {
    let Some(&(_, first_row)) = frames.first() else {
        return Err(ParseError::file("no `Frame <number> (<time> ms)` rows; expected the frames after the rectangle"));
    };
    let cells = width * height;
    if frames.len().saturating_mul(cells) > MAX_VALUES {
        return Err(sheet.error(first_row, 0, format!("{} frames of {cells} sensors; expected at most {MAX_VALUES} values", frames.len())));
    }
    let t0 = frame_time_s(sheet, first_row)?;
    let t1 = frames.get(1).map(|f| frame_time_s(sheet, f.1)).transpose()?;
    let dt = match (rate_hz, t1) {
        (Some(hz), _) => 1.0 / hz,
        (None, Some(t1)) if t1 > t0 => t1 - t0,
        _ => return Err(sheet.error(first_row, 0, "no scanning speed for this foot and no second frame to tell the interval")),
    };
    let area_m2 = FOOTSCAN_ROW_PITCH_M * FOOTSCAN_COL_PITCH_M;
    let mut frames_pa = Vec::with_capacity(frames.len() * cells);
    let mut times_s = Vec::with_capacity(frames.len());
    for (i, &(k, r)) in frames.iter().enumerate() {
        if k != i {
            return Err(sheet.error(r, 0, format!("frame {k} where frame {i} was expected (frames numbered from 0, consecutively)")));
        }
        let t = frame_time_s(sheet, r)?;
        if (t - t0 - k as f64 * dt).abs() > TIME_TOLERANCE_S {
            return Err(sheet.error(r, 0, format!("frame {k} is at {:.2} ms; expected {:.2} ms at the scanning speed", t * 1e3, (t0 + k as f64 * dt) * 1e3)));
        }
        times_s.push(k as f64 * dt);
        for row in 1..=height {
            for c in 0..width {
                let v = sheet.number(r + row, c).ok_or_else(|| sheet.error(r + row, c, format!("expected a force in N (frame {k} has {height} rows of {width} sensors)")))?;
                if !(v.is_finite() && v >= 0.0) {
                    return Err(sheet.error(r + row, c, "expected a force >= 0 N"));
                }
                frames_pa.push(v / area_m2 + 0.0);
            }
            if sheet.number(r + row, width).is_some() {
                return Err(sheet.error(r + row, width, format!("a value beyond the rectangle's {width} sensors")));
            }
        }
        if let Some(&(_, next)) = frames.get(i + 1) {
            if next <= r + height {
                return Err(sheet.error(next, 0, format!("frame {} starts inside frame {k}'s {height} rows", k + 1)));
            }
        }
    }
    let mut rec = PressureRecording {
        grid: PressureGrid {
            rows: height,
            cols: width,
            row_pitch_m: FOOTSCAN_ROW_PITCH_M,
            col_pitch_m: FOOTSCAN_COL_PITCH_M,
            first_cell: (bottom, left),
            active: vec![true; cells],
        },
        times_s,
        frames_pa,
        peak_pa: None,
        placement: SensorPlacement::FloorPlate,
        side: Some(side),
        format: PressureFormat::FootscanXls,
    };
    rec.peak_pa = Some(rec.peak_image_pa());
    Ok(rec)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cell_references_are_spreadsheet_style() {
        let s = Sheet { rows: Vec::new(), start: (0, 0) };
        assert_eq!(s.at(17, 0), Location::Cell("A18".into()));
        assert_eq!(s.at(0, 25), Location::Cell("Z1".into()));
        assert_eq!(s.at(0, 26), Location::Cell("AA1".into()));
        let s = Sheet { rows: Vec::new(), start: (4, 27) };
        assert_eq!(s.at(0, 0), Location::Cell("AB5".into()));
    }

    #[test]
    fn not_a_workbook_is_an_error_not_a_panic() {
        let mut bytes = CFB_MAGIC.to_vec();
        bytes.extend_from_slice(&[0xFF; 600]);
        assert!(looks_like_xls(&bytes));
        assert!(read_footscan_xls(&bytes).is_err());
    }
}
