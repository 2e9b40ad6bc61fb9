//! Readers and writers for what clinics record: pressure (footscan APD,
//! pedcad/Zebris APD, Tekscan ASF, Novel emed list, footscan Excel export,
//! podokin CSV/JSON), markers (TRC, C3D) and
//! forces (OpenSim `.mot`/`.sto`, C3D force plates).
//!
//! Pure parsers: bytes in, [`crate::recording`] types out, no I/O framework
//! types. Every error says where (line, C3D parameter or block) and what was
//! expected; the caller adds which upload part it was (`pressure`,
//! `markers`, `grf`), never the client's file name.

use std::fmt;

/// Where in a file a problem was found.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind", content = "at")]
pub enum Location {
    /// 1-based line number of a text file.
    Line(usize),
    /// A C3D parameter, `GROUP:NAME`.
    C3dParameter(String),
    /// A 1-based 512-byte C3D block.
    C3dBlock(usize),
    /// A spreadsheet cell, `A18` (Excel workbooks).
    Cell(String),
    /// The file as a whole (empty, wrong encoding, ...).
    File,
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Location::Line(n) => write!(f, "line {n}"),
            Location::C3dParameter(p) => write!(f, "parameter {p}"),
            Location::C3dBlock(b) => write!(f, "block {b}"),
            Location::Cell(c) => write!(f, "cell {c}"),
            Location::File => write!(f, "file"),
        }
    }
}

/// A file that could not be read: where, and what was expected there.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error, serde::Serialize, serde::Deserialize)]
#[error("{location}: {message}")]
pub struct ParseError {
    /// Where the problem is.
    pub location: Location,
    /// What was found and what was expected, without file contents that
    /// could identify a patient.
    pub message: String,
}

impl ParseError {
    /// An error at a 1-based line.
    pub fn at_line(line: usize, message: impl Into<String>) -> Self {
        ParseError { location: Location::Line(line), message: message.into() }
    }

    /// An error about the file as a whole.
    pub fn file(message: impl Into<String>) -> Self {
        ParseError { location: Location::File, message: message.into() }
    }
}

// ---------------------------------------------------------------------------
// Pressure files (footscan / pedcad APD, Tekscan ASF, podokin CSV / JSON).

pub mod apd;
pub mod emed;
pub mod footscan_xls;
pub mod plain;
pub mod pressure_common;
pub mod tekscan_asf;

pub use apd::{write_footscan_apd, ApdWriteError};

/// A parsed pressure upload, plus the bytes to store (identifying fields removed).
#[derive(Debug, Clone, PartialEq)]
pub struct PressureUpload {
    /// The recording, SI units.
    pub recording: crate::recording::PressureRecording,
    /// The file as received minus its identifying lines; reading these
    /// bytes again gives the same `recording`.
    pub stored_bytes: Vec<u8>,
    /// Names of the removed fields or sections (`"[Customer]"`,
    /// `"FILENAME"`, ...), never their values.
    pub removed_fields: Vec<String>,
}

/// Which pressure format some bytes hold, decided from content only.
fn detect_pressure_format(bytes: &[u8]) -> Result<crate::recording::PressureFormat, ParseError> {
    use crate::recording::PressureFormat as F;
    if footscan_xls::looks_like_xls(bytes) {
        return Ok(F::FootscanXls);
    }
    pressure_common::reject_utf16(bytes)?;
    let first = pressure_common::lines(bytes).find(|l| !pressure_common::trim(l.text).is_empty());
    let Some(first) = first else {
        return Err(ParseError::at_line(
            1,
            "empty file; expected a pressure recording",
        ));
    };
    let text = pressure_common::trim(first.text);
    let apd_flavour = || {
        // footscan exports carry the frame range; pedcad import files do not.
        let has_frames = pressure_common::lines(bytes).any(|l| {
            let t = pressure_common::trim(l.text);
            t.len() >= 7
                && t.get(..7)
                    .is_some_and(|k| k.eq_ignore_ascii_case(b"MinIdx="))
        });
        if has_frames {
            F::FootscanApd
        } else {
            F::PedcadApd
        }
    };
    if text.first() == Some(&b'[') {
        Ok(apd_flavour())
    } else if text.first() == Some(&b'{') {
        Ok(F::PodokinJson)
    } else if text.starts_with(b"podokin-pressure-csv") {
        Ok(F::PodokinCsv)
    } else if tekscan_asf::looks_like_asf(text) {
        Ok(F::TekscanAsf)
    } else if emed::looks_like_emed(text) {
        Ok(F::NovelEmed)
    } else {
        Err(ParseError::at_line(
            first.number,
            format!(
                "unrecognised pressure file, found {}; expected an APD ([General] ...), a Tekscan ASF (DATA_TYPE ...), a Novel emed list (Page 1 ...), a podokin CSV ({}) or JSON ({{...}})",
                pressure_common::shown(text),
                plain::CSV_MAGIC
            ),
        ))
    }
}

/// Detect the format from content (never from a file name) and parse.
///
/// `declared_units`: the upload metadata's `units` for formats that do not
/// declare them ("N/cm2", "kPa", "MPa", "Pa"); a file that declares its
/// units wins; unknown units are an error.
pub fn read_pressure(
    bytes: &[u8],
    declared_units: Option<&str>,
) -> Result<PressureUpload, ParseError> {
    use crate::recording::PressureFormat as F;
    match detect_pressure_format(bytes)? {
        F::FootscanApd | F::PedcadApd => apd::read_apd(bytes, declared_units),
        F::TekscanAsf => tekscan_asf::read_asf(bytes, declared_units),
        F::NovelEmed => emed::read_emed(bytes),
        F::FootscanXls => footscan_xls::read_footscan_xls(bytes),
        F::PodokinCsv => plain::read_csv(bytes, declared_units),
        F::PodokinJson => plain::read_json(bytes, declared_units),
    }
}

// ---------------------------------------------------------------------------
// Marker and force files (TRC, C3D, OpenSim .mot / .sto).
pub mod c3d;
pub mod mot;
pub mod trc;
pub mod vtk_mesh;

/// The text of a TRC or `.mot` file: UTF-8 (else an error naming the
/// offset of the first invalid byte), a leading byte-order mark dropped.
pub(crate) fn utf8_text(bytes: &[u8]) -> Result<&str, ParseError> {
    let text = std::str::from_utf8(bytes).map_err(|e| {
        ParseError::file(format!(
            "expected UTF-8 text (invalid byte at offset {})",
            e.valid_up_to()
        ))
    })?;
    Ok(text.strip_prefix('\u{feff}').unwrap_or(text))
}

/// Text split into numbered lines (from 1), a trailing `\r` dropped (CRLF files).
pub(crate) fn numbered_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.split('\n')
        .enumerate()
        .map(|(i, l)| (i + 1, l.strip_suffix('\r').unwrap_or(l)))
}

use crate::recording::{ForceRecording, MarkerTrajectories};

pub use mot::MotTable;
pub use trc::TrcUnits;

/// Marker trajectories read from an upload, and the bytes to store.
#[derive(Debug, Clone, PartialEq)]
pub struct MarkerUpload {
    /// Positions in metres, in the lab frame the file states (see
    /// [`c3d`] for the C3D frame rule), gaps as `None`.
    pub trajectories: MarkerTrajectories,
    /// The file as received with its identifying fields scrubbed (TRC: the
    /// source path on line 1; C3D: see [`c3d::scrub`]).
    pub stored_bytes: Vec<u8>,
    /// Tolerated inconsistencies (e.g. a TRC header marker count that
    /// disagrees with its label row), worded without file contents.
    pub warnings: Vec<String>,
}

/// TRC or C3D, detected from content (C3D: byte 2 == 0x50; TRC:
/// `PathFileType` on line 1). Positions are converted to metres from the
/// file's units; `declared_units` (`"mm"` | `"m"`) is used only for files that
/// do not declare units.
pub fn read_markers(
    bytes: &[u8],
    declared_units: Option<&str>,
) -> Result<MarkerUpload, ParseError> {
    if c3d::looks_like_c3d(bytes) {
        c3d::read_markers(bytes, declared_units)
    } else if trc::looks_like_trc(bytes) {
        trc::read_markers(bytes, declared_units)
    } else {
        Err(ParseError::file(
            "expected a TRC file (line 1 starting with PathFileType) or a C3D file (second byte 0x50)",
        ))
    }
}

/// Ground reaction forces read from an upload, and the bytes to store.
#[derive(Debug, Clone, PartialEq)]
pub struct ForceUpload {
    /// Forces on the foot, N; COP, m; free moment, N m; lab frame.
    pub forces: ForceRecording,
    /// The file as received with its identifying fields scrubbed (C3D: see
    /// [`c3d::scrub`]; `.mot`/`.sto`: the header's first line, the table
    /// name, which exporters fill with the source file name).
    pub stored_bytes: Vec<u8>,
    /// Tolerated inconsistencies, worded without file contents.
    pub warnings: Vec<String>,
}

/// OpenSim `.mot`/`.sto` GRF table or C3D force plates (types 2, 3 and 4,
/// with COP and free moment), detected from content.
pub fn read_forces(
    bytes: &[u8],
    declared_units: Option<&str>,
) -> Result<ForceUpload, ParseError> {
    if c3d::looks_like_c3d(bytes) {
        c3d::read_forces(bytes)
    } else {
        mot::read_forces(bytes, declared_units)
    }
}

/// Writes marker trajectories as an OpenSim TRC file (tab separated, gaps
/// as empty fields) in `units`.
pub fn write_trc(m: &MarkerTrajectories, units: TrcUnits, out: &mut Vec<u8>) {
    trc::write_trc(m, units, out)
}

/// Reads an OpenSim motion/storage table (`.mot`, `.sto`).
pub fn read_mot(bytes: &[u8]) -> Result<MotTable, ParseError> {
    mot::read_mot(bytes)
}

/// Writes an OpenSim motion/storage table (`.mot`, `.sto`).
pub fn write_mot(t: &MotTable, out: &mut Vec<u8>) {
    mot::write_mot(t, out)
}
