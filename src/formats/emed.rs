//! Novel emed ASCII list export (`.lst`), as the Novel software writes it
//! for an emed platform (tests/data/novel-emed/, Telfer/pressuRe, MIT).
//!
//! Layout (Latin-1 text, LF; one page per picture, pages separated by a
//! form feed):
//!
//! ```text
//!                 Page 1                          a page starts
//! File: C:\...\20150225\2.dat  Matrix: 64x95      File: removed before storage (a path with a date)
//! Sensor area: 0.25 cm²  Time/picture:10.0 ms     cell area; picture interval (ms or s)
//! Sensor size: 0.500x0.500 cm                     cell size (cm or mm)
//! Pict-No.: 1  Force[N]=sum*sensor_area ...       the picture's number (MVP / MPP: a summary page)
//!         26  27 ... 47  Force                    the plate columns of this page's window
//! 30  0.00 ... 0.00  0.00                         plate row, one value (kPa) per column, row force (N)
//! ...
//! Force  0.00 ... 2.88  818.63                    column forces (N), the picture's total force
//! ```
//!
//! Each page holds a window of the plate (64 columns x 95 rows on an emed-x),
//! placed by its row and column indices, which may differ from page to
//! page. The recording's grid is the smallest window holding every page's
//! (`first_cell` = its first plate row and column); cells outside a page's
//! window are 0 in that picture. Picture `n` is at `(n - first picture) *
//! Time/picture`; pictures are numbered consecutively. Summary pages (the
//! `Pict-No.` line replaced by an `MVP` or `MPP` title, as other exports
//! append) are skipped.
//!
//! Units: the values are kPa. The file does not name that unit, but its row
//! forces do: each row's force is `sum of its values x sensor area`, which
//! holds only for kPa and N (checked on every row, to the file's two
//! decimals), so a file whose forces disagree is refused rather than read
//! in a wrong unit. The upload's `units` is not used.
//!
//! Sizes: `Sensor size: a x b` gives the cell's size along the columns,
//! then along the rows (the order of `Matrix: columns x rows`; the emed's
//! cells are square, 0.5 x 0.5 cm, so the order only matters for other
//! plates). Indices are taken as written: the sample counts neither from 0
//! nor from 1 visibly (its window is rows 30-83, columns 26-47), so a plate
//! pose registered to the plate's corner may be one cell (5 mm) off if
//! Novel counts from 1; an index beyond `Matrix` is an error.

use super::pressure_common::{
    check_offset, check_size, last_line_number, lines, parse_cell, parse_number, reject_utf16,
    shown, trim, without_ranges, CellValue, RawLine, MAX_VALUES,
};
use super::{ParseError, PressureUpload};
use crate::recording::{PressureFormat, PressureGrid, PressureRecording, SensorPlacement};

/// Cell area when a file states none, cm^2: the emed's 0.5 x 0.5 cm
/// sensors (tests/data/README.md; the sample's `Sensor area: 0.25 cm²`).
const EMED_CELL_AREA_CM2: f64 = 0.25;
/// Force per kPa on one cm^2, N (1 kPa x 1e-4 m^2).
const NEWTONS_PER_KPA_CM2: f64 = 0.1;
/// A row force may differ from its values' sum x area by this much, N:
/// the file rounds forces to 0.01 N (half of it) and values to 0.01 kPa.
const FORCE_TOLERANCE_N: f64 = 0.006;
/// ... plus this share of the force (the values' rounding summed over a
/// row).
const FORCE_TOLERANCE_RELATIVE: f64 = 2e-3;

/// True if the first non-blank line starts a Novel list export (`Page 1`).
pub fn looks_like_emed(first_line: &[u8]) -> bool {
    page_number(first_line).is_some()
}

/// The number of a `Page N` line.
fn page_number(text: &[u8]) -> Option<usize> {
    let t = trim(text);
    let rest = t.strip_prefix(b"Page")?;
    let n = trim(rest);
    if n.is_empty() || rest.first().is_some_and(|b| !b.is_ascii_whitespace()) {
        return None;
    }
    std::str::from_utf8(n).ok()?.parse().ok()
}

/// The header values the reader needs, with the line each came from.
#[derive(Default)]
struct Header {
    matrix: Option<(usize, usize, usize)>,
    cell_m: Option<(f64, f64, usize)>,
    area_cm2: Option<(f64, usize)>,
    interval_s: Option<(f64, usize)>,
}

/// One picture page as read.
struct Picture {
    number: usize,
    /// Its `Pict-No.` line.
    line: usize,
    cols: Vec<usize>,
    rows: Vec<usize>,
    /// `rows.len() * cols.len()` values, kPa, row-major.
    values: Vec<f64>,
}

/// Where the reader is within a page.
enum PageState {
    /// Before the `Pict-No.` (or summary title) line.
    Header,
    /// A picture (its number and `Pict-No.` line): before the column line.
    Columns(usize, usize),
    /// A picture's rows.
    Rows,
    /// The `Force` row was read: the page is complete.
    Done,
    /// A summary page: skipped to the next page.
    Summary,
}

/// Reads a Novel emed ASCII list export (module docs).
pub fn read_emed(bytes: &[u8]) -> Result<PressureUpload, ParseError> {
    reject_utf16(bytes)?;
    let mut header = Header::default();
    let mut removed: Vec<(usize, usize)> = Vec::new();
    let mut pictures: Vec<Picture> = Vec::new();
    let mut state = PageState::Done;
    let mut page_line = 0usize;
    let mut values_held = 0usize;
    for line in lines(bytes) {
        let text = trim(line.text);
        if text.is_empty() {
            continue;
        }
        if page_number(text).is_some() {
            close_page(&state, page_line, line.number)?;
            state = PageState::Header;
            page_line = line.number;
            continue;
        }
        if page_line == 0 {
            return Err(ParseError::at_line(line.number, "expected `Page 1` before the page's contents"));
        }
        if let Some(range) = file_field(&line) {
            removed.push(range);
        }
        match state {
            PageState::Header => {
                read_header_fields(&line, &mut header)?;
                if let Some(n) = field_after(text, b"Pict-No.:") {
                    let n = whole(n, line.number, "Pict-No.")?;
                    state = PageState::Columns(n, line.number);
                } else if is_summary_title(text) {
                    state = PageState::Summary;
                }
            }
            PageState::Columns(number, pict_line) => {
                let cols = column_line(text, line.number, &header)?;
                pictures.push(Picture { number, line: pict_line, cols, rows: Vec::new(), values: Vec::new() });
                state = PageState::Rows;
            }
            PageState::Rows => {
                let Some(p) = pictures.last_mut() else { continue };
                if text.starts_with(b"Force") {
                    total_force(text, line.number, p, &header)?;
                    state = PageState::Done;
                    continue;
                }
                data_row(text, line.number, p, &header)?;
                values_held = values_held.saturating_add(p.cols.len());
                if values_held > MAX_VALUES {
                    return Err(ParseError::at_line(
                        line.number,
                        format!("too many values; expected at most {MAX_VALUES} in all"),
                    ));
                }
            }
            PageState::Done => {
                return Err(ParseError::at_line(
                    line.number,
                    format!("content after the `Force` row of the page on line {page_line}; expected `Page <number>`"),
                ))
            }
            PageState::Summary => {}
        }
    }
    let end = last_line_number(bytes);
    close_page(&state, page_line, end)?;
    let recording = assemble(&pictures, &header, end)?;
    removed.sort_unstable();
    Ok(PressureUpload {
        recording,
        stored_bytes: without_ranges(bytes, &removed),
        removed_fields: if removed.is_empty() { Vec::new() } else { vec!["File".to_string()] },
    })
}

/// Errors for a page that ended before its `Force` row.
fn close_page(state: &PageState, page_line: usize, at: usize) -> Result<(), ParseError> {
    let what = match state {
        PageState::Done | PageState::Summary => return Ok(()),
        PageState::Header => "before its `Pict-No.:` line",
        PageState::Columns(..) => "before its column line",
        PageState::Rows => "before its `Force` row",
    };
    Err(ParseError::at_line(
        at,
        format!("the page starting on line {page_line} ends {what} (truncated file?)"),
    ))
}

/// The byte range of a `File:` field (to the next tab or the line's end):
/// the path names the measurement's date and folder.
fn file_field(line: &RawLine) -> Option<(usize, usize)> {
    let at = line.text.windows(5).position(|w| w == b"File:")?;
    let len = line.text[at..].iter().position(|&b| b == b'\t').unwrap_or(line.text.len() - at);
    let start = line.start + at;
    Some((start, start + len))
}

/// The text after `key` in `text`, to the next tab.
fn field_after<'a>(text: &'a [u8], key: &[u8]) -> Option<&'a [u8]> {
    let at = text.windows(key.len()).position(|w| w == key)?;
    let rest = &text[at + key.len()..];
    let end = rest.iter().position(|&b| b == b'\t').unwrap_or(rest.len());
    Some(trim(&rest[..end]))
}

/// A summary page's title line (instead of `Pict-No.`).
fn is_summary_title(text: &[u8]) -> bool {
    text.windows(3).any(|w| w == b"MVP" || w == b"MPP")
}

fn whole(token: &[u8], line: usize, what: &str) -> Result<usize, ParseError> {
    let t = trim(token);
    let digits = t.iter().take_while(|b| b.is_ascii_digit()).count();
    std::str::from_utf8(&t[..digits])
        .ok()
        .and_then(|s| s.parse().ok())
        .ok_or_else(|| ParseError::at_line(line, format!("{what}: expected a whole number, found {}", shown(t))))
}

/// A plate index: digits only (`whole` alone would take `3l` as 3).
fn index(t: &[u8], line: usize, what: &str) -> Result<usize, ParseError> {
    let i = whole(t, line, what)?;
    if trim(t).len() != i.to_string().len() {
        return Err(ParseError::at_line(line, format!("{what}: expected a whole number, found {}", shown(t))));
    }
    Ok(i)
}

/// Reads `Matrix:`, `Sensor size:`, `Sensor area:` and `Time/picture:`
/// where a header line has them; a later page must agree with the first.
fn read_header_fields(line: &RawLine, h: &mut Header) -> Result<(), ParseError> {
    let text = trim(line.text);
    let n = line.number;
    if let Some(v) = field_after(text, b"Matrix:") {
        let (c, r) = split_pair(v).ok_or_else(|| {
            ParseError::at_line(n, format!("Matrix: expected `<columns>x<rows>`, found {}", shown(v)))
        })?;
        let m = (whole(c, n, "Matrix columns")?, whole(r, n, "Matrix rows")?, n);
        agree(&mut h.matrix, m, |a, b| a.0 == b.0 && a.1 == b.1, n, "Matrix")?;
    }
    if let Some(v) = field_after(text, b"Sensor size:") {
        let cell = sensor_size(v, n)?;
        agree(&mut h.cell_m, cell, |a, b| a.0 == b.0 && a.1 == b.1, n, "Sensor size")?;
    }
    if let Some(v) = field_after(text, b"Sensor area:") {
        let number = v.split(|b| b.is_ascii_whitespace()).next().unwrap_or(v);
        let unit = trim(&v[number.len()..]);
        if !unit.starts_with(b"cm") {
            return Err(ParseError::at_line(n, format!("Sensor area: expected cm², found {}", shown(unit))));
        }
        let a = parse_number(number, n, "Sensor area")?;
        if a <= 0.0 {
            return Err(ParseError::at_line(n, format!("Sensor area: expected > 0, found {}", compact(a))));
        }
        agree(&mut h.area_cm2, (a, n), |x, y| x.0 == y.0, n, "Sensor area")?;
    }
    if let Some(v) = field_after(text, b"Time/picture:") {
        let number = v.iter().take_while(|b| b.is_ascii_digit() || **b == b'.').count();
        let t = parse_number(&v[..number], n, "Time/picture")?;
        let per = match trim(&v[number..]) {
            b"ms" => 1e-3,
            b"s" => 1.0,
            u => return Err(ParseError::at_line(n, format!("Time/picture: expected ms or s, found {}", shown(u)))),
        };
        if t <= 0.0 {
            return Err(ParseError::at_line(n, format!("Time/picture: expected > 0, found {}", compact(t))));
        }
        agree(&mut h.interval_s, (t * per, n), |x, y| x.0 == y.0, n, "Time/picture")?;
    }
    Ok(())
}

/// `a x b` (or `axb`) split at the `x`.
fn split_pair(v: &[u8]) -> Option<(&[u8], &[u8])> {
    let x = v.iter().position(|&b| b == b'x' || b == b'X')?;
    Some((trim(&v[..x]), trim(&v[x + 1..])))
}

/// `0.500x0.500 cm` -> (along columns, along rows) in m.
fn sensor_size(v: &[u8], n: usize) -> Result<(f64, f64, usize), ParseError> {
    let bad = || ParseError::at_line(n, format!("Sensor size: expected `<a>x<b> cm` (or mm), found {}", shown(v)));
    let unit_at = v.iter().rposition(|b| b.is_ascii_digit()).ok_or_else(bad)? + 1;
    let per = match trim(&v[unit_at..]) {
        b"cm" => 1e-2,
        b"mm" => 1e-3,
        _ => return Err(bad()),
    };
    let (a, b) = split_pair(&v[..unit_at]).ok_or_else(bad)?;
    let (a, b) = (parse_number(a, n, "Sensor size")?, parse_number(b, n, "Sensor size")?);
    if a <= 0.0 || b <= 0.0 {
        return Err(ParseError::at_line(n, format!("Sensor size: expected sizes > 0, found {} x {}", compact(a), compact(b))));
    }
    Ok((a * per, b * per, n))
}

/// Keeps the first value of a header field; a different later one is an error.
fn agree<T: Copy>(
    slot: &mut Option<T>,
    value: T,
    same: impl Fn(&T, &T) -> bool,
    line: usize,
    what: &str,
) -> Result<(), ParseError> {
    match slot {
        None => *slot = Some(value),
        Some(first) if !same(first, &value) => {
            return Err(ParseError::at_line(
                line,
                format!("{what} differs from the first page's; expected one plate and one rate per file"),
            ))
        }
        Some(_) => {}
    }
    Ok(())
}

/// The column line: plate column indices, strictly increasing, then `Force`.
fn column_line(text: &[u8], n: usize, h: &Header) -> Result<Vec<usize>, ParseError> {
    let tokens: Vec<&[u8]> = text.split(|&b| b == b'\t').map(trim).filter(|t| !t.is_empty()).collect();
    let Some((last, cols)) = tokens.split_last() else {
        return Err(ParseError::at_line(n, "expected the column indices and `Force`"));
    };
    if *last != b"Force" || cols.is_empty() {
        return Err(ParseError::at_line(n, "expected the page's column indices ending in `Force`"));
    }
    let mut out = Vec::with_capacity(cols.len());
    for t in cols {
        let c = index(t, n, "column index")?;
        if out.last().is_some_and(|&p| c <= p) {
            return Err(ParseError::at_line(n, format!("column {c}: expected increasing column indices")));
        }
        if let Some((mc, _, _)) = h.matrix {
            if c > mc {
                return Err(ParseError::at_line(n, format!("column {c} is outside the {mc}-column matrix")));
            }
        }
        out.push(check_offset(c, n, "column index")?);
    }
    Ok(out)
}

/// A data row: its plate row, one kPa value per column, its force (checked
/// against the values: the unit check of the module docs).
fn data_row(text: &[u8], n: usize, p: &mut Picture, h: &Header) -> Result<(), ParseError> {
    let mut tokens = text.split(|&b| b == b'\t').map(trim).filter(|t| !t.is_empty());
    let row_token = tokens.next().unwrap_or(&[]);
    let row = index(row_token, n, "row index")?;
    if p.rows.last().is_some_and(|&r| row <= r) {
        return Err(ParseError::at_line(n, format!("row {row}: expected increasing row indices")));
    }
    if let Some((_, mr, _)) = h.matrix {
        if row > mr {
            return Err(ParseError::at_line(n, format!("row {row} is outside the {mr}-row matrix")));
        }
    }
    let ncols = p.cols.len();
    let mut sum = 0.0;
    for col in 1..=ncols {
        let t = tokens.next().ok_or_else(|| {
            ParseError::at_line(n, format!("row {row} has {} values; expected {ncols} and the row force", col - 1))
        })?;
        match parse_cell(t, n, col + 1, false)? {
            CellValue::Pressure(v) => {
                sum += v;
                p.values.push(v);
            }
            CellValue::Inactive => {
                return Err(ParseError::at_line(n, format!("value {col} is -1; expected a pressure >= 0 (kPa)")))
            }
        }
    }
    let force_token = tokens.next().ok_or_else(|| ParseError::at_line(n, format!("row {row}: expected its force after the {ncols} values")))?;
    if tokens.next().is_some() {
        return Err(ParseError::at_line(n, format!("row {row}: more than {ncols} values and the row force")));
    }
    let force = parse_number(force_token, n, "row force")?;
    let area = h.area_cm2.map_or(EMED_CELL_AREA_CM2, |a| a.0);
    let want = sum * area * NEWTONS_PER_KPA_CM2;
    if (force - want).abs() > FORCE_TOLERANCE_N + FORCE_TOLERANCE_RELATIVE * force.abs() {
        return Err(ParseError::at_line(
            n,
            format!(
                "row {row}: force {} N is not its values' sum x sensor area ({} N in kPa); expected an emed list export in kPa",
                compact(force),
                compact(want)
            ),
        ));
    }
    p.rows.push(check_offset(row, n, "row index")?);
    Ok(())
}

/// The `Force` row's last value, the picture's total force, against its
/// values (a garbled or cut page shows here).
fn total_force(text: &[u8], n: usize, p: &Picture, h: &Header) -> Result<(), ParseError> {
    let last = text.split(|&b| b == b'\t').map(trim).rfind(|t| !t.is_empty()).unwrap_or(&[]);
    let total = parse_number(last, n, "total force")?;
    let area = h.area_cm2.map_or(EMED_CELL_AREA_CM2, |a| a.0);
    let want = p.values.iter().sum::<f64>() * area * NEWTONS_PER_KPA_CM2;
    let tol = FORCE_TOLERANCE_N * (p.rows.len() as f64 + 1.0) + FORCE_TOLERANCE_RELATIVE * total.abs();
    if (total - want).abs() > tol {
        return Err(ParseError::at_line(
            n,
            format!(
                "picture {}: total force {} N is not its values' sum x sensor area ({} N)",
                p.number,
                compact(total),
                compact(want)
            ),
        ));
    }
    Ok(())
}

/// A number for a message: short whatever its size (a garbled file can
/// hold 1e300).
fn compact(x: f64) -> String {
    if x.abs() < 1e6 {
        format!("{:.3}", x).trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        format!("{x:.3e}")
    }
}

/// The recording: the union window of every picture, in picture order.
fn assemble(pictures: &[Picture], h: &Header, end: usize) -> Result<PressureRecording, ParseError> {
    let Some(first) = pictures.first() else {
        return Err(ParseError::at_line(end, "no picture pages (`Pict-No.:`); expected an emed list export with pictures"));
    };
    for w in pictures.windows(2) {
        if w[1].number != w[0].number + 1 {
            return Err(ParseError::at_line(
                w[1].line,
                format!("picture {} follows picture {}; expected consecutive pictures", w[1].number, w[0].number),
            ));
        }
    }
    if let Some(p) = pictures.iter().find(|p| p.rows.is_empty()) {
        return Err(ParseError::at_line(p.line, format!("picture {} has no rows", p.number)));
    }
    let (dt, _) = h.interval_s.ok_or_else(|| ParseError::at_line(first.line, "no `Time/picture:` before the first picture"))?;
    let (col_pitch_m, row_pitch_m, _) =
        h.cell_m.ok_or_else(|| ParseError::at_line(first.line, "no `Sensor size:` before the first picture"))?;
    let r0 = pictures.iter().filter_map(|p| p.rows.first()).min().copied().unwrap_or(0);
    let r1 = pictures.iter().filter_map(|p| p.rows.last()).max().copied().unwrap_or(0);
    let c0 = pictures.iter().filter_map(|p| p.cols.first()).min().copied().unwrap_or(0);
    let c1 = pictures.iter().filter_map(|p| p.cols.last()).max().copied().unwrap_or(0);
    let (rows, cols) = (r1 - r0 + 1, c1 - c0 + 1);
    let cells = check_size(rows, cols, pictures.len(), first.line)?;
    let mut frames_pa = vec![0.0; cells * pictures.len()];
    for (k, p) in pictures.iter().enumerate() {
        let frame = &mut frames_pa[k * cells..(k + 1) * cells];
        for (i, r) in p.rows.iter().enumerate() {
            for (j, c) in p.cols.iter().enumerate() {
                frame[(r - r0) * cols + (c - c0)] = p.values[i * p.cols.len() + j] * 1e3;
            }
        }
    }
    Ok(PressureRecording {
        grid: PressureGrid {
            rows,
            cols,
            row_pitch_m,
            col_pitch_m,
            first_cell: (r0, c0),
            active: vec![true; cells],
        },
        times_s: pictures.iter().map(|p| (p.number - first.number) as f64 * dt).collect(),
        frames_pa,
        peak_pa: None,
        placement: SensorPlacement::FloorPlate,
        side: None,
        format: PressureFormat::NovelEmed,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn page_lines_are_recognised() {
        assert_eq!(page_number(b"\t\t\t\tPage 12"), Some(12));
        assert_eq!(page_number(b"Pages 1"), None);
        assert_eq!(page_number(b"Page"), None);
        assert_eq!(page_number(b"Page x"), None);
    }
}
