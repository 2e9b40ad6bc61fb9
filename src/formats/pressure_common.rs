//! Pieces shared by the pressure readers: byte lines with their numbers,
//! pressure and distance units, size caps, and the rebuilding of a file
//! without its identifying lines.
//!
//! The readers work on bytes, not on a decoded string, so a file whose
//! `[Customer]` section holds a Latin-1 name (common in Windows exports) is
//! still read: only the lines a reader needs must be ASCII/UTF-8.

use super::ParseError;

/// Largest grid accepted, `rows * cols`. A 64 x 64 plate is 4096 cells,
/// the largest commercial walkways are about 100 000; the cap stops a
/// header declaring billions of cells before anything is allocated.
pub const MAX_CELLS: usize = 1_000_000;

/// Largest number of pressure values accepted in one file (frames x cells,
/// peak image included): 400 MB of `f64`. A 10 s, 500 Hz, 64 x 64 footscan
/// recording is 20 million values.
pub const MAX_VALUES: usize = 50_000_000;

/// One line of a text file: its 1-based number, its text without the line
/// terminator (`\n` or `\r\n`; a UTF-8 byte-order mark is dropped from line
/// 1), and the byte range of the whole line, terminator included.
#[derive(Debug, Clone, Copy)]
pub(crate) struct RawLine<'a> {
    pub number: usize,
    pub text: &'a [u8],
    pub start: usize,
    pub end: usize,
}

/// The lines of `bytes`. A last line without terminator is included; an
/// empty input has no lines.
pub(crate) fn lines(bytes: &[u8]) -> impl Iterator<Item = RawLine<'_>> {
    let mut start = 0usize;
    let mut number = 0usize;
    std::iter::from_fn(move || {
        if start >= bytes.len() {
            return None;
        }
        let rest = bytes.get(start..)?;
        let (content_len, end) = match rest.iter().position(|&b| b == b'\n') {
            Some(i) => (i, start + i + 1),
            None => (rest.len(), bytes.len()),
        };
        let mut text = rest.get(..content_len)?;
        if let [head @ .., b'\r'] = text {
            text = head;
        }
        if number == 0 {
            if let [0xEF, 0xBB, 0xBF, tail @ ..] = text {
                text = tail;
            }
        }
        number += 1;
        let line = RawLine {
            number,
            text,
            start,
            end,
        };
        start = end;
        Some(line)
    })
}

/// Number of the last line of `bytes` (1 for an empty file), for errors
/// about a file that ends too early.
pub(crate) fn last_line_number(bytes: &[u8]) -> usize {
    lines(bytes).last().map_or(1, |l| l.number)
}

/// Trims ASCII whitespace (space, tab, CR, ...) from both ends.
pub(crate) fn trim(bytes: &[u8]) -> &[u8] {
    bytes.trim_ascii()
}

/// The line as UTF-8 text, or an error naming the line.
pub(crate) fn utf8<'a>(line: &RawLine<'a>) -> Result<&'a str, ParseError> {
    std::str::from_utf8(line.text).map_err(|e| {
        ParseError::at_line(
            line.number,
            format!(
                "expected UTF-8 or ASCII text, found an invalid byte at column {}",
                e.valid_up_to() + 1
            ),
        )
    })
}

/// Rejects encodings the readers cannot read (UTF-16 exports start with a
/// byte-order mark), with a message saying what is expected.
pub(crate) fn reject_utf16(bytes: &[u8]) -> Result<(), ParseError> {
    if bytes.starts_with(&[0xFF, 0xFE]) || bytes.starts_with(&[0xFE, 0xFF]) {
        return Err(ParseError::at_line(
            1,
            "file is UTF-16 encoded; expected UTF-8 or ASCII text (re-export or save as UTF-8)",
        ));
    }
    Ok(())
}

/// A pressure cell as written in a file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum CellValue {
    /// A pressure in the file's units, finite and >= 0.
    Pressure(f64),
    /// The never-loaded / outside-the-sensor marker (APD `-1`, Tekscan `B`).
    Inactive,
}

/// Parses a finite number; `what` names the field in the error.
pub(crate) fn parse_number(token: &[u8], line: usize, what: &str) -> Result<f64, ParseError> {
    let token = trim(token);
    let text = std::str::from_utf8(token).unwrap_or("");
    // Rust's parser accepts "inf", "NaN", "infinity": reject them after.
    let value: f64 = text.parse().map_err(|_| {
        ParseError::at_line(
            line,
            format!("{what}: expected a number, found {}", shown(token)),
        )
    })?;
    if !value.is_finite() {
        return Err(ParseError::at_line(
            line,
            format!("{what}: expected a finite number, found {}", shown(token)),
        ));
    }
    Ok(value)
}

/// Parses a pressure cell: a finite number >= 0, or exactly `-1` (never
/// loaded). A decimal comma (`1,5`, from a German or French locale) is read
/// as a decimal point when `allow_decimal_comma` (tab-separated files only).
/// `column` (1-based) only goes into error messages; nothing is allocated
/// unless there is an error (this runs once per cell).
#[inline]
pub(crate) fn parse_cell(
    token: &[u8],
    line: usize,
    column: usize,
    allow_decimal_comma: bool,
) -> Result<CellValue, ParseError> {
    let token = trim(token);
    let mut buffer = [0u8; 32];
    let text = if allow_decimal_comma && token.contains(&b',') {
        if token.contains(&b'.') || token.len() > buffer.len() {
            return Err(cell_error(token, line, column, "expected a number"));
        }
        let n = token.len();
        for (dst, &src) in buffer.iter_mut().zip(token.iter()) {
            *dst = if src == b',' { b'.' } else { src };
        }
        buffer.get(..n).unwrap_or(token)
    } else {
        token
    };
    let parsed = fast_decimal(text).or_else(|| {
        std::str::from_utf8(text)
            .ok()
            .and_then(|t| t.parse::<f64>().ok())
    });
    match parsed {
        None => Err(cell_error(token, line, column, "expected a number")),
        Some(v) if !v.is_finite() => {
            Err(cell_error(token, line, column, "expected a finite number"))
        }
        Some(-1.0) => Ok(CellValue::Inactive),
        Some(v) if v < 0.0 => Err(cell_error(
            token,
            line,
            column,
            "negative pressure; expected >= 0 or -1 (never loaded)",
        )),
        // `+ 0.0` turns -0 into +0.
        Some(v) => Ok(CellValue::Pressure(v + 0.0)),
    }
}

/// Exact fast path for the plain decimals pressure files are made of
/// (`0`, `-1`, `12.5`): at most 15 digits, so the digits form an integer
/// below 2^53 and dividing it by an exact power of ten is one correctly
/// rounded operation, the same `f64` `str::parse` gives (Clinger 1990,
/// "How to read floating point numbers accurately", the fast path).
/// Anything else (exponents, `inf`, long numbers) returns None and takes
/// the general parser.
#[inline]
fn fast_decimal(text: &[u8]) -> Option<f64> {
    const POW10: [f64; 16] = [
        1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15,
    ];
    let (negative, body) = match text {
        [b'-', rest @ ..] => (true, rest),
        _ => (false, text),
    };
    if body.is_empty() || body.len() > 16 {
        return None;
    }
    let (mut mantissa, mut digits, mut fraction_digits, mut seen_point) =
        (0u64, 0usize, 0usize, false);
    for &b in body {
        match b {
            b'0'..=b'9' => {
                mantissa = mantissa * 10 + u64::from(b - b'0');
                digits += 1;
                if seen_point {
                    fraction_digits += 1;
                }
            }
            b'.' if !seen_point => seen_point = true,
            _ => return None,
        }
    }
    if digits == 0 || digits > 15 {
        return None;
    }
    let value = mantissa as f64 / POW10.get(fraction_digits)?;
    Some(if negative { -value } else { value })
}

#[cold]
fn cell_error(token: &[u8], line: usize, column: usize, expected: &str) -> ParseError {
    ParseError::at_line(
        line,
        format!("value {column}: {expected}, found {}", shown(token)),
    )
}

/// A token for an error message: at most 20 characters, non-printing bytes
/// escaped, so that messages never carry long file contents.
pub(crate) fn shown(token: &[u8]) -> String {
    let mut s = String::from("'");
    for &b in token.iter().take(20) {
        if b.is_ascii_graphic() || b == b' ' {
            s.push(char::from(b));
        } else {
            s.push_str(&format!("\\x{b:02x}"));
        }
    }
    if token.len() > 20 {
        s.push_str("...");
    }
    s.push('\'');
    s
}

/// Pascals per unit for the accepted pressure units (N/cm2, kPa, MPa, Pa).
/// Case variants that cannot be confused are accepted (`KPa`, `KPA`, `N/cm^2`);
/// `mPa` (millipascal) is refused rather than read as megapascal.
pub fn pascals_per_unit(unit: &str) -> Option<f64> {
    match unit.trim() {
        "N/cm2" | "N/cm^2" | "N/cm²" | "N/CM2" | "n/cm2" | "N/qcm" => Some(1.0e4),
        "kPa" | "KPa" | "KPA" | "kpa" => Some(1.0e3),
        "MPa" | "MPA" => Some(1.0e6),
        "Pa" | "PA" | "pa" => Some(1.0),
        _ => None,
    }
}

/// The accepted pressure units, for error messages.
pub const PRESSURE_UNITS: &str = "N/cm2, kPa, MPa, Pa";

/// Metres per unit for distance units (mm, cm, m, inch).
pub(crate) fn metres_per_distance_unit(unit: &str) -> Option<f64> {
    match unit.trim() {
        "mm" | "MM" => Some(1.0e-3),
        "cm" | "CM" => Some(1.0e-2),
        "m" | "M" => Some(1.0),
        "in" | "inch" | "inches" | "IN" => Some(0.0254),
        _ => None,
    }
}

/// Resolves the pressure unit: the file's own declaration wins (with the
/// line it is on), else the upload metadata's `units`; unknown units and
/// no units at all are errors.
pub(crate) fn resolve_pressure_unit(
    in_file: Option<(&str, usize)>,
    declared: Option<&str>,
    missing_line: usize,
    key: &str,
) -> Result<f64, ParseError> {
    match (in_file, declared) {
        (Some((unit, line)), _) => pascals_per_unit(unit).ok_or_else(|| {
            ParseError::at_line(
                line,
                format!("{key}: unknown pressure unit {}; expected one of {PRESSURE_UNITS}", shown(unit.as_bytes())),
            )
        }),
        (None, Some(unit)) => pascals_per_unit(unit).ok_or_else(|| {
            ParseError::file(format!(
                "the upload's metadata units {} are unknown; expected one of {PRESSURE_UNITS}",
                shown(unit.as_bytes())
            ))
        }),
        (None, None) => Err(ParseError::at_line(
            missing_line,
            format!(
                "no pressure unit: expected {key} in the file or `units` in the upload metadata ({PRESSURE_UNITS})"
            ),
        )),
    }
}

/// Checks a declared grid and frame count against [`MAX_CELLS`] and
/// [`MAX_VALUES`] before anything is allocated; returns `rows * cols`.
pub(crate) fn check_size(
    rows: usize,
    cols: usize,
    frames: usize,
    line: usize,
) -> Result<usize, ParseError> {
    if rows == 0 || cols == 0 {
        return Err(ParseError::at_line(
            line,
            format!("grid of {rows} x {cols} cells; expected at least 1 x 1"),
        ));
    }
    let cells = rows
        .checked_mul(cols)
        .filter(|&c| c <= MAX_CELLS)
        .ok_or_else(|| {
            ParseError::at_line(
                line,
                format!("grid of {rows} x {cols} cells is too large; expected at most {MAX_CELLS} cells"),
            )
        })?;
    let values = frames.checked_add(1).and_then(|f| f.checked_mul(cells));
    if values.is_none_or(|v| v > MAX_VALUES) {
        return Err(ParseError::at_line(
            line,
            format!(
                "{frames} frames of {cells} cells is too large; expected at most {MAX_VALUES} values in all"
            ),
        ));
    }
    Ok(cells)
}

/// Largest window offset (`first_cell`) accepted: keeps every later cell
/// index arithmetic far from overflow.
pub const MAX_OFFSET: usize = 1_000_000;

/// Checks a window offset against [`MAX_OFFSET`].
pub(crate) fn check_offset(value: usize, line: usize, key: &str) -> Result<usize, ParseError> {
    if value > MAX_OFFSET {
        return Err(ParseError::at_line(
            line,
            format!("{key}: offset {value} is too large; expected at most {MAX_OFFSET}"),
        ));
    }
    Ok(value)
}

/// `bytes` without the lines whose byte ranges are listed (sorted, disjoint).
pub(crate) fn without_ranges(bytes: &[u8], removed: &[(usize, usize)]) -> Vec<u8> {
    let mut out = Vec::with_capacity(bytes.len());
    let mut at = 0usize;
    for &(start, end) in removed {
        if start >= at {
            out.extend_from_slice(bytes.get(at..start).unwrap_or(&[]));
            at = end;
        }
    }
    out.extend_from_slice(bytes.get(at..).unwrap_or(&[]));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_handle_crlf_lf_bom_and_a_last_line_without_terminator() {
        let bytes = b"\xEF\xBB\xBFa\r\nb\n\nc";
        let got: Vec<(usize, &[u8])> = lines(bytes).map(|l| (l.number, l.text)).collect();
        assert_eq!(got, vec![(1, &b"a"[..]), (2, b"b"), (3, b""), (4, b"c")]);
        let ends: Vec<usize> = lines(bytes).map(|l| l.end).collect();
        assert_eq!(ends, vec![6, 8, 9, 10]);
        assert_eq!(lines(b"").count(), 0);
    }

    #[test]
    fn cells_accept_minus_one_and_decimal_comma_and_refuse_the_rest() {
        assert_eq!(parse_cell(b"-1", 1, 1, false), Ok(CellValue::Inactive));
        assert_eq!(parse_cell(b"-1.0 ", 1, 1, false), Ok(CellValue::Inactive));
        assert_eq!(parse_cell(b"2,5", 1, 1, true), Ok(CellValue::Pressure(2.5)));
        assert!(parse_cell(b"2,5", 1, 1, false).is_err());
        for bad in [
            &b"-0.5"[..],
            b"NaN",
            b"inf",
            b"-inf",
            b"1e999",
            b"",
            b"x",
            b"\xff",
        ] {
            let e = parse_cell(bad, 7, 3, true).unwrap_err();
            assert_eq!(e.location, super::super::Location::Line(7), "{bad:?}");
            assert!(e.message.starts_with("value 3"), "{}", e.message);
        }
    }

    #[test]
    fn fast_decimals_equal_the_standard_parser() {
        for t in [
            "0",
            "-0",
            "1",
            "-1",
            "0.5",
            "12.5",
            "1.",
            ".5",
            "36.5",
            "8.46591",
            "0.1",
            "0.3",
            "123456789012345",
            "0.00000000000001",
            "9.99999999999999",
            "7.62",
            "5.08",
            "1000000",
        ] {
            let fast = fast_decimal(t.as_bytes()).unwrap();
            assert_eq!(fast.to_bits(), t.parse::<f64>().unwrap().to_bits(), "{t}");
        }
        for t in [
            "",
            "-",
            ".",
            "1e5",
            "1.2.3",
            "1234567890123456",
            "inf",
            "+1",
            "1,5",
            "--1",
        ] {
            assert_eq!(fast_decimal(t.as_bytes()), None, "{t}");
        }
    }

    #[test]
    fn units_convert_to_pascals_and_mpa_is_not_millipascal() {
        assert_eq!(pascals_per_unit("N/cm2"), Some(1.0e4));
        assert_eq!(pascals_per_unit("KPa"), Some(1.0e3));
        assert_eq!(pascals_per_unit("MPa"), Some(1.0e6));
        assert_eq!(pascals_per_unit("Pa"), Some(1.0));
        assert_eq!(pascals_per_unit("mPa"), None);
        assert_eq!(pascals_per_unit("psi"), None);
    }

    #[test]
    fn size_caps_refuse_huge_grids_and_frame_counts() {
        assert_eq!(check_size(64, 64, 500, 1), Ok(4096));
        assert!(check_size(1001, 1000, 0, 1).is_err());
        assert!(check_size(usize::MAX, 2, 0, 1).is_err());
        assert!(check_size(64, 64, 20_000, 1).is_err());
        assert!(check_size(1, 1, usize::MAX, 1).is_err());
        assert!(check_size(0, 5, 0, 1).is_err());
    }
}
