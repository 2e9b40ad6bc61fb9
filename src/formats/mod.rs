//! Readers and writers for what clinics record: pressure (footscan APD,
//! pedcad/Zebris APD, Tekscan ASF, podokin CSV/JSON), markers (TRC, C3D) and
//! forces (OpenSim `.mot`/`.sto`, C3D force plates).
//!
//! Pure parsers: bytes in, [`crate::recording`] types out, no I/O framework
//! types. Every error says where (line, C3D parameter or block) and what was
//! expected; the caller adds which upload part it was (`pressure`,
//! `markers`, `grf`), never the client's file name.

use std::fmt;

/// Where in a file a problem was found.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case", tag = "kind", content = "at")]
pub enum Location {
    /// 1-based line number of a text file.
    Line(usize),
    /// A C3D parameter, `GROUP:NAME`.
    C3dParameter(String),
    /// A 1-based 512-byte C3D block.
    C3dBlock(usize),
    /// The file as a whole (empty, wrong encoding, ...).
    File,
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Location::Line(n) => write!(f, "line {n}"),
            Location::C3dParameter(p) => write!(f, "parameter {p}"),
            Location::C3dBlock(b) => write!(f, "block {b}"),
            Location::File => write!(f, "file"),
        }
    }
}

/// A file that could not be read: where, and what was expected there.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error, serde::Serialize)]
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
