//! C3D marker and force-plate files, through the `c3dio` crate, with a
//! parameter-section walker of our own in front of it.
//!
//! Why our own walker: `c3dio` 0.8 removes each parameter it consumes
//! (`POINT:RATE` is then gone from its map), loses `FORCE_PLATFORM:CAL_MATRIX` for type-4 plates
//! (it appends the matrices after `used` empty slots), computes a
//! type-2 COP from a corner's lab z, and can panic or allocate without bound
//! on a hostile file. The walker (C3D User Guide, "The parameter section")
//! gives located errors (`Location::C3dParameter`, `Location::C3dBlock`),
//! checks the header's dimensions against the file size before `c3dio`
//! allocates, finds the byte ranges to scrub, and reads the parameters
//! `c3dio` does not keep. `c3dio` decodes the data section (integer/float,
//! Intel/DEC/MIPS, analog offsets and scales); every call into it runs
//! under `std::panic::catch_unwind`, and a panic becomes a `ParseError` at
//! `Location::File` ("the C3D reader failed on this file"). The default panic
//! hook still prints the panic message to stderr.
//!
//! Frames. C3D has no fixed lab frame; `POINT:X_SCREEN` / `POINT:Y_SCREEN`
//! name the lab axes shown horizontal and vertical on screen (e.g. `+X`,
//! `+Z` for a z-up lab). When both are present, every position, force and
//! moment is rotated into OpenSim's lab frame (docs/conventions.md): the
//! `Y_SCREEN` axis becomes lab y (up), the `X_SCREEN` axis lab x (taken as
//! forward), and their cross product lab z (right). When either is missing
//! the data stay in the C3D's own frame and a warning says so.
//!
//! Markers. Positions are converted from `POINT:UNITS` (`mm` or `m`, NUL and
//! space padding ignored; the caller's declared units only when the file
//! has none) to metres. A sample with residual < 0 is a gap (`None`).
//! Duplicated labels become unique by suffixing `_2`, `_3`, ... in file
//! order ([`super::trc::unique_names`]) with a warning each. Times are
//! `(first_frame - 1 + k) / rate` from the header.
//!
//! Forces. Each plate of `FORCE_PLATFORM:USED` gives a [`ForcePlateSeries`]
//! at the analog rate. Types 2 and 4 (six channels Fx Fy Fz Mx My Mz about
//! the transducer origin, type 4 first multiplied by its 6x6 `CAL_MATRIX`,
//! stored column-major as the C3D spec's Fortran order), type 3 (eight
//! channels, Kistler) and type 1 (Fx Fy Fz COPx COPy Tz) are supported. See
//! [`plate_wrench`] for the equations and sign rules. Moment channels in
//! `N.mm`/`Nmm`/`ntmm` (from `ANALOG:UNITS`) are divided by 1000. Plate
//! geometry (`CORNERS`, `ORIGIN`) is in `POINT:UNITS`. Channel sign
//! conventions differ between manufacturers and exporters (both sample
//! files store the force on the subject in a z-down plate frame, the C3D
//! guide the force on the plate), so per plate the sign of the whole series
//! is chosen so that its largest vertical sample pushes the foot up, with a
//! warning when the channels were the force on the subject. COP is None
//! and the free moment 0 below [`super::mot::COP_MIN_VERTICAL_FORCE_N`].
//! Sample times are `(first_frame - 1) / point_rate + j / analog_rate`, the
//! markers' clock.
//!
//! Limits: only files whose parameter section starts at block 2 (header
//! byte 1) are accepted, since `c3dio` reads parameters from there whatever
//! the header says; "forward" is the `X_SCREEN` axis, which need not be the
//! walking direction.
//!
//! Stored bytes ([`scrub`]): the string bytes of `SUBJECTS:NAMES`,
//! `SUBJECTS:LABEL_PREFIXES`, `SUBJECTS:MARKER_SETS`, `EVENT:SUBJECTS`,
//! `ANALYSIS:SUBJECTS` and of every character parameter in a group named
//! `SUBJECT`, `SUBJECTS` or `PATIENT`, or named `NAME`, `NAMES`, `SUBJECT`,
//! `SUBJECTS`, `PATIENT`, `PATIENT_NAME`, `SUBJECT_NAME`, `DATE_OF_BIRTH`,
//! `BIRTH_DATE`, `BIRTHDATE` or `DOB` (Eb015pi.c3d holds `SUBJECT:NAME`
//! and `SUBJECT:DATE_OF_BIRTH`), are overwritten
//! with spaces in place, so the file layout, every offset and every other
//! byte are unchanged and the result parses identically (tested). Marker
//! labels are not scrubbed: a `Name:LASI` prefix would change the marker
//! names the trial refers to.

use std::collections::HashMap;
use std::panic::{catch_unwind, AssertUnwindSafe};

use super::trc::{unique_names, TrcUnits};
use super::{ForceUpload, Location, MarkerUpload, ParseError};
use crate::recording::{ForcePlateSeries, ForceRecording, MarkerTrajectories};

/// Whether the bytes look like a C3D file (second byte 0x50).
pub fn looks_like_c3d(bytes: &[u8]) -> bool {
    bytes.len() >= 2 && bytes[1] == 0x50
}

fn err_param(group: &str, name: &str, message: impl Into<String>) -> ParseError {
    ParseError {
        location: Location::C3dParameter(format!("{group}:{name}")),
        message: message.into(),
    }
}

fn err_block(block: usize, message: impl Into<String>) -> ParseError {
    ParseError {
        location: Location::C3dBlock(block),
        message: message.into(),
    }
}

/// Byte order and float format of a C3D file (parameter block byte 4).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Processor {
    /// 0x54: little-endian IEEE.
    Intel,
    /// 0x55: little-endian integers, VAX floats.
    Dec,
    /// 0x56: big-endian IEEE.
    Mips,
}

impl Processor {
    fn i16(self, b: [u8; 2]) -> i16 {
        match self {
            Processor::Intel | Processor::Dec => i16::from_le_bytes(b),
            Processor::Mips => i16::from_be_bytes(b),
        }
    }

    fn u16(self, b: [u8; 2]) -> u16 {
        self.i16(b) as u16
    }

    /// VAX F floats: words swapped, exponent biased by 2 more than IEEE
    /// (the same conversion as `c3dio`).
    fn f32(self, b: [u8; 4]) -> f32 {
        match self {
            Processor::Intel => f32::from_le_bytes(b),
            Processor::Mips => f32::from_be_bytes(b),
            Processor::Dec => {
                let hi = if b[1] == 0 { 0 } else { b[1] - 1 };
                f32::from_le_bytes([b[2], b[3], b[0], hi])
            }
        }
    }
}

/// One parameter as it sits in the file.
#[derive(Debug, Clone)]
pub struct RawParameter {
    /// Group name, upper case.
    pub group: String,
    /// Parameter name, upper case.
    pub name: String,
    /// -1 char, 1 byte, 2 int16, 4 float.
    pub kind: i8,
    /// Dimensions (empty for a scalar).
    pub dims: Vec<usize>,
    /// Absolute offset of the data in the file.
    pub data_offset: usize,
    /// Length of the data, bytes.
    pub data_len: usize,
}

impl RawParameter {
    fn data<'a>(&self, bytes: &'a [u8]) -> &'a [u8] {
        bytes
            .get(self.data_offset..self.data_offset + self.data_len)
            .unwrap_or(&[])
    }
}

/// The parameter section, walked.
#[derive(Debug, Clone)]
pub struct Parameters {
    /// Byte order and float format.
    pub processor: Processor,
    /// The parameters in file order.
    pub list: Vec<RawParameter>,
    /// 1-based block where the parameter section starts.
    pub first_block: usize,
}

/// Walks the parameter section (C3D User Guide: records of name length,
/// group id, name, offset to next, then a group description or a
/// parameter's type, dimensions, data and description).
///
/// The traversal is `c3dio`'s, so every record `c3dio` will read is checked
/// here first: the section is blocks 2 .. data start, the offset to the next
/// record is unsigned and counted from the offset field, a zero group id
/// ends the section, and a later parameter of the same `GROUP:NAME` wins.
pub fn walk_parameters(bytes: &[u8]) -> Result<Parameters, ParseError> {
    if bytes.len() < 512 {
        return Err(err_block(
            1,
            format!(
                "expected a 512-byte header block; the file has {} bytes",
                bytes.len()
            ),
        ));
    }
    if bytes[1] != 0x50 {
        return Err(err_block(1, "expected 0x50 in the header's second byte"));
    }
    let first_block = bytes[0] as usize;
    if first_block != 2 {
        return Err(err_block(
            1,
            "expected the parameter section to start at block 2 (header byte 1)",
        ));
    }
    let start = 512;
    if bytes.len() < start + 512 {
        return Err(err_block(2, "expected a parameter block; the file ends"));
    }
    let processor = match bytes[start + 3] {
        0x54 => Processor::Intel,
        0x55 => Processor::Dec,
        0x56 => Processor::Mips,
        _ => {
            return Err(err_block(
                2,
                "expected processor type 0x54, 0x55 or 0x56 in byte 4",
            ))
        }
    };
    let data_start = processor.u16([bytes[16], bytes[17]]) as usize;
    if data_start < 3 {
        return Err(err_block(
            1,
            "expected the data section (header word 9) to start at block 3 or later",
        ));
    }
    let end = (data_start - 1) * 512;
    if end > bytes.len() {
        return Err(err_block(
            data_start,
            "expected the data section; the file ends before it",
        ));
    }
    let block_of = |pos: usize| pos / 512 + 1;

    let mut groups: HashMap<i16, String> = HashMap::new();
    let mut pending: Vec<(i16, RawParameter)> = Vec::new();
    let mut pos = start + 4;
    while pos + 1 < end {
        let len = (bytes[pos] as i8).unsigned_abs() as usize;
        let id = bytes[pos + 1] as i8 as i16;
        if id == 0 {
            break;
        }
        let name_end = pos + 2 + len;
        if name_end + 2 > end {
            return Err(err_block(
                block_of(pos),
                "expected a parameter record; the section ends inside it",
            ));
        }
        // Latin-1, upper case, untrimmed: as c3dio keys it.
        let name: String = bytes[pos + 2..name_end]
            .iter()
            .map(|&b| b as char)
            .collect::<String>()
            .to_ascii_uppercase();
        let next = processor.u16([bytes[name_end], bytes[name_end + 1]]) as usize;
        let body = name_end + 2;
        if id < 0 {
            groups.insert(-id, name.clone());
        } else {
            if body + 2 > end {
                return Err(err_block(
                    block_of(pos),
                    format!("expected the type and dimensions of parameter {name}"),
                ));
            }
            let kind = bytes[body] as i8;
            if !matches!(kind, -1 | 1 | 2 | 4) {
                return Err(err_block(
                    block_of(pos),
                    format!("expected parameter {name} type -1, 1, 2 or 4"),
                ));
            }
            let ndims = bytes[body + 1] as usize;
            if body + 2 + ndims > end {
                return Err(err_block(
                    block_of(pos),
                    format!("expected {ndims} dimensions of parameter {name}"),
                ));
            }
            let dims: Vec<usize> = bytes[body + 2..body + 2 + ndims]
                .iter()
                .map(|&d| d as usize)
                .collect();
            let count = dims
                .iter()
                .try_fold(1usize, |a, &d| a.checked_mul(d))
                .unwrap_or(usize::MAX);
            let data_len = count.saturating_mul(kind.unsigned_abs() as usize);
            let data_offset = body + 2 + ndims;
            if data_offset.saturating_add(data_len) >= end {
                return Err(err_block(
                    block_of(pos),
                    format!(
                        "expected {data_len} data bytes of parameter {name}; the section ends first"
                    ),
                ));
            }
            pending.push((
                id,
                RawParameter {
                    group: String::new(),
                    name,
                    kind,
                    dims,
                    data_offset,
                    data_len,
                },
            ));
        }
        pos = name_end + next;
    }
    let mut list = Vec::with_capacity(pending.len());
    for (id, mut p) in pending {
        p.group = groups.get(&id).cloned().unwrap_or_else(|| id.to_string());
        list.push(p);
    }
    Ok(Parameters {
        processor,
        list,
        first_block,
    })
}

impl Parameters {
    /// The parameter `group:name`, if present.
    pub fn get(&self, group: &str, name: &str) -> Option<&RawParameter> {
        self.list
            .iter()
            .find(|p| p.group == group && p.name == name)
    }

    /// Strings of a character parameter (`dims[0]` = string length), trimmed
    /// of spaces and NULs.
    pub fn strings(&self, bytes: &[u8], group: &str, name: &str) -> Option<Vec<String>> {
        let p = self.get(group, name)?;
        if p.kind != -1 {
            return None;
        }
        let data = p.data(bytes);
        let width = p.dims.first().copied().unwrap_or(data.len()).max(1);
        Some(
            data.chunks(width)
                .map(|c| {
                    String::from_utf8_lossy(c)
                        .trim_matches(|ch: char| ch.is_whitespace() || ch == '\0')
                        .to_string()
                })
                .collect(),
        )
    }

    /// Numbers of an integer, byte or float parameter, as f64.
    pub fn numbers(&self, bytes: &[u8], group: &str, name: &str) -> Option<Vec<f64>> {
        let p = self.get(group, name)?;
        let data = p.data(bytes);
        let pr = self.processor;
        Some(match p.kind {
            1 => data.iter().map(|&b| b as f64).collect(),
            2 => data
                .chunks_exact(2)
                .map(|c| pr.i16([c[0], c[1]]) as f64)
                .collect(),
            4 => data
                .chunks_exact(4)
                .map(|c| pr.f32([c[0], c[1], c[2], c[3]]) as f64)
                .collect(),
            _ => return None,
        })
    }

    /// The first number of a parameter.
    pub fn number(&self, bytes: &[u8], group: &str, name: &str) -> Option<f64> {
        self.numbers(bytes, group, name)?.first().copied()
    }
}

/// Whether a character parameter can identify a person (see module doc).
fn is_identifying(p: &RawParameter) -> bool {
    if p.kind != -1 {
        return false;
    }
    matches!(
        (p.group.as_str(), p.name.as_str()),
        ("SUBJECTS", "NAMES")
            | ("SUBJECTS", "LABEL_PREFIXES")
            | ("SUBJECTS", "MARKER_SETS")
            | ("EVENT", "SUBJECTS")
            | ("ANALYSIS", "SUBJECTS")
    ) || matches!(p.group.as_str(), "SUBJECT" | "SUBJECTS" | "PATIENT")
        || matches!(
            p.name.as_str(),
            "NAME"
                | "NAMES"
                | "SUBJECT"
                | "SUBJECTS"
                | "PATIENT"
                | "PATIENT_NAME"
                | "SUBJECT_NAME"
                | "DATE_OF_BIRTH"
                | "BIRTH_DATE"
                | "BIRTHDATE"
                | "DOB"
        )
}

/// The file with identifying character parameters overwritten by spaces in
/// place (module doc); returns the bytes and the scrubbed `GROUP:NAME`s.
pub fn scrub(bytes: &[u8]) -> Result<(Vec<u8>, Vec<String>), ParseError> {
    let params = walk_parameters(bytes)?;
    let mut out = bytes.to_vec();
    let mut scrubbed = Vec::new();
    for p in params.list.iter().filter(|p| is_identifying(p)) {
        if let Some(d) = out.get_mut(p.data_offset..p.data_offset + p.data_len) {
            d.fill(b' ');
            scrubbed.push(format!("{}:{}", p.group, p.name));
        }
    }
    Ok((out, scrubbed))
}

/// What the header says, checked against the file size.
#[derive(Debug, Clone, Copy)]
struct Header {
    first_frame: usize,
    data_start: usize,
    rate_hz: f64,
}

/// Reads the header and rejects dimensions the file cannot hold, before
/// `c3dio` allocates from them.
fn check_header(bytes: &[u8], params: &Parameters) -> Result<Header, ParseError> {
    let pr = params.processor;
    let w = |i: usize| pr.u16([bytes[2 * i], bytes[2 * i + 1]]) as usize;
    let points = w(1);
    let analog_per_frame = w(2);
    let first_frame = w(3);
    let last_frame = w(4);
    let scale = pr.f32([bytes[12], bytes[13], bytes[14], bytes[15]]);
    let data_start = w(8);
    let analog_per_channel = w(9);
    let rate = pr.f32([bytes[20], bytes[21], bytes[22], bytes[23]]) as f64;
    if !scale.is_finite() {
        return Err(err_block(
            1,
            "expected a finite POINT scale factor in header word 7",
        ));
    }
    let integer = scale > 0.0;
    if !(rate.is_finite() && rate > 0.0) {
        return Err(err_block(
            1,
            "expected a positive frame rate in header words 11-12",
        ));
    }
    if last_frame < first_frame || first_frame == 0 {
        return Err(err_block(
            1,
            "expected 1 <= first frame <= last frame in header words 4-5",
        ));
    }
    if data_start <= params.first_block {
        return Err(err_block(
            1,
            "expected the data section (header word 9) to start after the parameter section",
        ));
    }
    let data_offset = (data_start - 1) * 512;
    if data_offset > bytes.len() {
        return Err(err_block(
            data_start,
            "expected the data section; the file ends before it",
        ));
    }
    let frames = last_frame - first_frame + 1;
    let word = if integer { 2 } else { 4 };
    let frame_bytes = points * 4 * word + analog_per_frame * word;
    let available = bytes.len() - data_offset;
    // c3dio allocates header frames x points before reading: require the
    // data to hold them (a truncated file is an error, not fewer frames).
    if frames.saturating_mul(frame_bytes) > available {
        return Err(err_block(
            data_start,
            format!(
                "expected {frames} frames of {frame_bytes} bytes in the data section; it holds {available} bytes"
            ),
        ));
    }
    if let Some(used) = params.number(bytes, "POINT", "USED") {
        if used as usize != points {
            return Err(err_param(
                "POINT",
                "USED",
                format!("expected {points} points as the header says"),
            ));
        }
    }
    let analog_used = params.number(bytes, "ANALOG", "USED").unwrap_or(0.0);
    if analog_used < 0.0 {
        return Err(err_param(
            "ANALOG",
            "USED",
            "expected a non-negative channel count",
        ));
    }
    // c3dio allocates frames x samples per channel x channels before it
    // checks them against the header: check first.
    if (analog_per_frame > 0 || analog_used > 0.0)
        && (analog_used as usize).saturating_mul(analog_per_channel) != analog_per_frame
    {
        return Err(err_param(
            "ANALOG",
            "USED",
            format!("expected channels x samples per frame = {analog_per_frame} (header word 3)"),
        ));
    }
    for (g, n) in [("POINT", "FRAMES"), ("POINT", "LONG_FRAMES")] {
        if let Some(v) = params.number(bytes, g, n) {
            if !(v.is_finite() && v >= 0.0) {
                return Err(err_param(g, n, "expected a non-negative frame count"));
            }
        }
    }
    if let Some(v) = params.number(bytes, "EVENT", "USED") {
        if !(0.0..=1000.0).contains(&v) {
            return Err(err_param("EVENT", "USED", "expected 0..=1000 events"));
        }
    }
    Ok(Header {
        first_frame,
        data_start,
        rate_hz: rate,
    })
}

/// Parses with `c3dio`, turning its errors and panics into located errors.
// c3dio's error type is large; it is converted at once.
#[allow(clippy::result_large_err)]
fn load(bytes: &[u8], header: &Header) -> Result<c3dio::C3d, ParseError> {
    let result = catch_unwind(AssertUnwindSafe(|| c3dio::C3d::from_bytes(bytes)));
    match result {
        Ok(Ok(c)) => Ok(c),
        Ok(Err(e)) => Err(c3dio_error(e, header)),
        Err(_) => Err(ParseError::file(
            "the C3D reader failed on this file (malformed parameters or data)",
        )),
    }
}

fn c3dio_error(e: c3dio::C3dParseError, header: &Header) -> ParseError {
    use c3dio::C3dParseError as E;
    match e {
        E::MissingParameter(p) | E::RequiredParameterNotFound(p) | E::InvalidParameterFormat(p) => {
            ParseError {
                location: Location::C3dParameter(p),
                message: "expected a valid parameter".into(),
            }
        }
        E::ParameterNotFound(g, n) => err_param(&g, &n, "expected this parameter"),
        E::InvalidData(p, what) => ParseError {
            location: Location::C3dParameter(what),
            message: format!(
                "expected valid values (type {:?}, dimensions {:?})",
                p.data.data_type_name(),
                p.dimensions
            ),
        },
        E::FrameRateMismatch(h, p) => err_param(
            "POINT",
            "RATE",
            format!("expected {h} Hz as the header says; found {p}"),
        ),
        E::ScaleFactorMismatch(h, p) => err_param(
            "POINT",
            "SCALE",
            format!("expected {h} as the header says; found {p}"),
        ),
        E::AnalogOffsetScaleMismatch | E::InsufficientAnalogOffsets => err_param(
            "ANALOG",
            "OFFSET",
            "expected one offset and one scale per analog channel",
        ),
        E::AnalogBytesPerFrameMismatch => err_param(
            "ANALOG",
            "USED",
            "expected channels x samples per frame to match the header",
        ),
        E::InsufficientBlocks(what) | E::GroupNotFound(what) => {
            ParseError::file(format!("expected the {what} section"))
        }
        E::NotEnoughData | E::NumFramesMismatch(..) => {
            err_block(header.data_start, "expected more frames of data")
        }
        other => ParseError::file(format!(
            "expected a valid C3D file ({})",
            short_name(&format!("{other:?}"))
        )),
    }
}

/// The variant name of a c3dio error, without its payload (which may hold
/// file text).
fn short_name(debug: &str) -> String {
    debug
        .split(['(', ' ', '{'])
        .next()
        .unwrap_or("error")
        .to_string()
}

trait TypeName {
    fn data_type_name(&self) -> &'static str;
}

impl TypeName for c3dio::ParameterData {
    fn data_type_name(&self) -> &'static str {
        match self {
            c3dio::ParameterData::Char(_) => "char",
            c3dio::ParameterData::Byte(_) => "byte",
            c3dio::ParameterData::Integer(_) => "integer",
            c3dio::ParameterData::Float(_) => "float",
        }
    }
}

/// Rotation from the C3D's frame to OpenSim's lab frame, rows = lab axes
/// in C3D coordinates; None when `X_SCREEN`/`Y_SCREEN` are absent or not
/// two distinct axes.
pub fn lab_rotation(x_screen: Option<&str>, y_screen: Option<&str>) -> Option<[[f64; 3]; 3]> {
    fn axis(s: &str) -> Option<[f64; 3]> {
        let s = s
            .trim_matches(|c: char| c.is_whitespace() || c == '\0')
            .to_ascii_uppercase();
        let (sign, letter) = match s.as_bytes() {
            [b'-', l] => (-1.0, *l),
            [b'+', l] | [l] => (1.0, *l),
            _ => return None,
        };
        let i = match letter {
            b'X' => 0,
            b'Y' => 1,
            b'Z' => 2,
            _ => return None,
        };
        let mut a = [0.0; 3];
        a[i] = sign;
        Some(a)
    }
    let fwd = axis(x_screen?)?;
    let up = axis(y_screen?)?;
    let right = cross(fwd, up);
    if dot(right, right) < 0.5 {
        return None;
    }
    Some([fwd, up, right])
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn apply(r: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    [dot(r[0], v), dot(r[1], v), dot(r[2], v)]
}

fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn scale(a: [f64; 3], s: f64) -> [f64; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}

fn normalise(a: [f64; 3]) -> Option<[f64; 3]> {
    let n = dot(a, a).sqrt();
    (n > 1e-12 && n.is_finite()).then(|| scale(a, 1.0 / n))
}

/// The frame decision shared by markers and forces.
struct Frame {
    /// C3D -> lab rotation (identity when the file does not say).
    rotation: [[f64; 3]; 3],
    /// The lab's up direction in C3D coordinates.
    up_in_c3d: Option<[f64; 3]>,
}

fn frame_of(bytes: &[u8], params: &Parameters, warnings: &mut Vec<String>) -> Frame {
    let xs = params
        .strings(bytes, "POINT", "X_SCREEN")
        .and_then(|v| v.into_iter().next());
    let ys = params
        .strings(bytes, "POINT", "Y_SCREEN")
        .and_then(|v| v.into_iter().next());
    match lab_rotation(xs.as_deref(), ys.as_deref()) {
        Some(r) => Frame {
            rotation: r,
            up_in_c3d: Some(r[1]),
        },
        None => {
            warnings.push(
                "POINT:X_SCREEN/Y_SCREEN do not name the lab axes; data kept in the C3D's own frame".to_string(),
            );
            Frame {
                rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
                up_in_c3d: None,
            }
        }
    }
}

fn point_units(
    bytes: &[u8],
    params: &Parameters,
    declared_units: Option<&str>,
) -> Result<TrcUnits, ParseError> {
    let declared = params
        .strings(bytes, "POINT", "UNITS")
        .map(|v| v.concat())
        .filter(|u| !u.is_empty());
    match declared {
        Some(u) => {
            TrcUnits::parse(&u).ok_or_else(|| err_param("POINT", "UNITS", "expected mm or m"))
        }
        None => match declared_units {
            Some(d) => TrcUnits::parse(d).ok_or_else(|| {
                err_param(
                    "POINT",
                    "UNITS",
                    "missing, and the declared units are not mm or m",
                )
            }),
            None => Err(err_param(
                "POINT",
                "UNITS",
                "expected mm or m (or declared units)",
            )),
        },
    }
}

/// Reads a C3D's marker trajectories.
pub fn read_markers(
    bytes: &[u8],
    declared_units: Option<&str>,
) -> Result<MarkerUpload, ParseError> {
    let params = walk_parameters(bytes)?;
    let header = check_header(bytes, &params)?;
    let mut warnings = Vec::new();
    let units = point_units(bytes, &params, declared_units)?;
    let frame = frame_of(bytes, &params, &mut warnings);
    let (stored_bytes, _) = scrub(bytes)?;
    let c3d = load(bytes, &header)?;
    let points = &c3d.points;
    let n = points.cols();
    let frames = points.rows();
    if n == 0 {
        return Err(err_param("POINT", "USED", "expected at least one marker"));
    }
    if frames == 0 {
        return Err(err_block(
            header.data_start,
            "expected at least one frame of marker data",
        ));
    }
    let mut raw: Vec<String> = points
        .labels
        .iter()
        .map(|l| {
            l.trim_matches(|c: char| c.is_whitespace() || c == '\0')
                .to_string()
        })
        .collect();
    if raw.len() < n {
        return Err(err_param(
            "POINT",
            "LABELS",
            format!("expected {n} labels; found {}", raw.len()),
        ));
    }
    raw.truncate(n);
    for (i, l) in raw.iter_mut().enumerate() {
        if l.is_empty() {
            *l = format!("point{}", i + 1);
            warnings.push(format!(
                "marker {} has an empty label; named point{}",
                i + 1,
                i + 1
            ));
        }
    }
    let (names, renames) = unique_names(raw);
    warnings.extend(renames);
    let rate_hz = points.frame_rate as f64;
    if !(rate_hz.is_finite() && rate_hz > 0.0) {
        return Err(err_param("POINT", "RATE", "expected a positive rate"));
    }
    let t0 = (header.first_frame as f64 - 1.0) / rate_hz;
    let times_s: Vec<f64> = (0..frames).map(|k| t0 + k as f64 / rate_hz).collect();
    let mut positions_m = Vec::with_capacity(frames * n);
    for k in 0..frames {
        let row = points.points.iter_row(k);
        for mp in row {
            let p = mp.point.map(|v| v as f64);
            if mp.residual < 0.0 || p.iter().any(|v| !v.is_finite()) {
                positions_m.push(None);
            } else {
                positions_m.push(Some(apply(&frame.rotation, p.map(|v| units.to_metres(v)))));
            }
        }
    }
    Ok(MarkerUpload {
        trajectories: MarkerTrajectories {
            names,
            rate_hz,
            times_s,
            positions_m,
        },
        stored_bytes,
        warnings,
    })
}

/// Force plate type (C3D User Guide, "Force platforms").
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlateType {
    /// Fx Fy Fz COPx COPy Tz.
    Type1,
    /// Fx Fy Fz Mx My Mz about the transducer origin.
    Type2,
    /// Kistler: Fx12 Fx34 Fy14 Fy23 Fz1 Fz2 Fz3 Fz4.
    Type3,
    /// Type 2 channels through a 6x6 calibration matrix.
    Type4,
}

/// One plate's geometry from `FORCE_PLATFORM`, in the C3D frame and point
/// units converted to metres.
#[derive(Debug, Clone, PartialEq)]
pub struct PlateGeometry {
    /// Plate type.
    pub kind: PlateType,
    /// Corners 1..4 in the lab, m (corner 1 in the plate's +x +y quadrant,
    /// 2 in -x +y, 3 in -x -y, 4 in +x -y).
    pub corners_m: [[f64; 3]; 4],
    /// `ORIGIN`, m, plate coordinates (type 3: a, b, az0).
    pub origin_m: [f64; 3],
    /// 1-based analog channels, 6 or 8 used.
    pub channels: [usize; 8],
    /// Type 4: row-major 6x6 calibration matrix.
    pub cal: Option<[[f64; 6]; 6]>,
}

/// The wrench a plate reports at one sample, in the C3D (lab) frame, for
/// the foot: force on the foot, N; COP on the surface, m, or None; free
/// moment about the plate normal, N m, signed about the lab up direction
/// when known (else about the plate's +z).
///
/// Equations (plate frame; F, M = force and moment the subject applies to
/// the plate about the transducer origin, Type 2 / 4, after CAL_MATRIX for
/// type 4): with `d` the vector from the transducer origin to the surface
/// centre and the COP `p = (px, py, dz)` on the surface plane,
/// `px = (dz Fx - My) / Fz`, `py = (dz Fy + Mx) / Fz`, the free moment
/// `Tz = Mz - (px Fy - py Fx)`. `d = -ORIGIN` in x and y (ORIGIN is the
/// transducer origin relative to the surface centre, C3D User Guide), and
/// `|dz| = |ORIGIN_z|` with the sign that puts the surface above the
/// transducer in the lab (files disagree on ORIGIN_z's sign; the surface
/// is always on top). Type 3 (Kistler): F from the channel sums,
/// `Mx = b (Fz1 + Fz2 - Fz3 - Fz4)`, `My = a (-Fz1 + Fz2 + Fz3 - Fz4)`,
/// `Mz = b (-Fx12 + Fx34) + a (Fy14 - Fy23)` about the sensor plane, origin
/// `(a, b, az0)`, then as type 2 with `dz = az0`. Type 1 gives COP and Tz
/// directly (COP channels in plate coordinates about the surface centre,
/// in the POINT length unit; no type-1 sample file exists here, so this is
/// checked by a unit test only). Plate axes: x along corner 2 -> 1 (and 3 -> 4), y along corner
/// 4 -> 1 (and 3 -> 2), z = x x y. The foot receives `-F` (the caller
/// flips the sign for files storing the force on the subject, see
/// [`read_forces`]); the COP is None
/// when |vertical force| < [`super::mot::COP_MIN_VERTICAL_FORCE_N`], where
/// the free moment is also set to 0.
pub fn plate_wrench(
    geometry: &PlateGeometry,
    channels: &[f64; 8],
    moment_scale: f64,
    up_in_c3d: Option<[f64; 3]>,
) -> Option<([f64; 3], Option<[f64; 3]>, f64)> {
    let c = &geometry.corners_m;
    let ex = normalise(sub(add(c[0], c[3]), add(c[1], c[2])))?;
    let ey0 = normalise(sub(add(c[0], c[1]), add(c[2], c[3])))?;
    let ez = normalise(cross(ex, ey0))?;
    let ey = cross(ez, ex);
    let to_lab = |v: [f64; 3]| add(add(scale(ex, v[0]), scale(ey, v[1])), scale(ez, v[2]));
    let centre = scale(add(add(c[0], c[1]), add(c[2], c[3])), 0.25);
    let up = up_in_c3d.unwrap_or(scale(ez, -1.0));
    // Sign of plate +z along lab up: the surface lies towards lab up.
    let z_up = if dot(ez, up) >= 0.0 { 1.0 } else { -1.0 };
    let o = geometry.origin_m;
    let ch = channels;
    let (f, cop_rel, tz) = match geometry.kind {
        PlateType::Type1 => {
            let f = [ch[0], ch[1], ch[2]];
            // COP given in plate coordinates about the surface centre.
            let cop = [
                ch[3] * moment_scale_to_len(moment_scale),
                ch[4] * moment_scale_to_len(moment_scale),
                0.0,
            ];
            (f, Some(cop), ch[5] * moment_scale)
        }
        PlateType::Type2 | PlateType::Type4 | PlateType::Type3 => {
            let (f, m, d) = match geometry.kind {
                PlateType::Type3 => {
                    let (a, b, az0) = (o[0], o[1], o[2]);
                    let f = [ch[0] + ch[1], ch[2] + ch[3], ch[4] + ch[5] + ch[6] + ch[7]];
                    let m = [
                        b * (ch[4] + ch[5] - ch[6] - ch[7]),
                        a * (-ch[4] + ch[5] + ch[6] - ch[7]),
                        b * (-ch[0] + ch[1]) + a * (ch[2] - ch[3]),
                    ];
                    (f, m, [0.0, 0.0, z_up * az0.abs()])
                }
                _ => {
                    let mut six = [ch[0], ch[1], ch[2], ch[3], ch[4], ch[5]];
                    if let Some(cal) = &geometry.cal {
                        let raw = six;
                        for (i, row) in cal.iter().enumerate() {
                            six[i] = row.iter().zip(raw.iter()).map(|(a, b)| a * b).sum();
                        }
                    }
                    let f = [six[0], six[1], six[2]];
                    let m = [
                        six[3] * moment_scale,
                        six[4] * moment_scale,
                        six[5] * moment_scale,
                    ];
                    (f, m, [-o[0], -o[1], z_up * o[2].abs()])
                }
            };
            if f[2].abs() < 1e-9 {
                (f, None, 0.0)
            } else {
                let dz = d[2];
                let px = (dz * f[0] - m[1]) / f[2];
                let py = (dz * f[1] + m[0]) / f[2];
                let tz = m[2] - (px * f[1] - py * f[0]);
                // COP relative to the surface centre.
                (f, Some([px - d[0], py - d[1], 0.0]), tz)
            }
        }
    };
    if f.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let grf = scale(to_lab(f), -1.0);
    let vertical = dot(grf, up).abs();
    let defined = vertical >= super::mot::COP_MIN_VERTICAL_FORCE_N;
    let cop = cop_rel
        .filter(|_| defined)
        .map(|r| add(centre, to_lab(r)))
        .filter(|p| p.iter().all(|v| v.is_finite()));
    let free = if cop.is_some() && tz.is_finite() {
        -tz * z_up
    } else {
        0.0
    };
    Some((grf, cop, free))
}

/// Lab up in C3D coordinates assumed from a plate whose `X_SCREEN`/
/// `Y_SCREEN` are missing: opposite the plate's +z (plates measure with z
/// into the plate).
fn plate_up(g: &PlateGeometry) -> [f64; 3] {
    let c = &g.corners_m;
    let ex = sub(add(c[0], c[3]), add(c[1], c[2]));
    let ey = sub(add(c[0], c[1]), add(c[2], c[3]));
    normalise(cross(ex, ey))
        .map(|z| scale(z, -1.0))
        .unwrap_or([0.0, 0.0, 1.0])
}

/// Type-1 COP channels are lengths in the moment's length unit.
fn moment_scale_to_len(moment_scale: f64) -> f64 {
    moment_scale
}

fn plate_geometries(
    bytes: &[u8],
    params: &Parameters,
    units: TrcUnits,
) -> Result<Vec<PlateGeometry>, ParseError> {
    let used = params
        .number(bytes, "FORCE_PLATFORM", "USED")
        .unwrap_or(0.0);
    if !(0.0..=64.0).contains(&used) || used.fract() != 0.0 {
        return Err(err_param(
            "FORCE_PLATFORM",
            "USED",
            "expected 0..=64 plates",
        ));
    }
    let used = used as usize;
    if used == 0 {
        return Ok(Vec::new());
    }
    let need = |name: &str, per: usize| -> Result<Vec<f64>, ParseError> {
        let v = params
            .numbers(bytes, "FORCE_PLATFORM", name)
            .ok_or_else(|| err_param("FORCE_PLATFORM", name, "expected this parameter"))?;
        if v.len() < per * used {
            return Err(err_param(
                "FORCE_PLATFORM",
                name,
                format!("expected {} values for {used} plates", per * used),
            ));
        }
        if v.iter().any(|x| !x.is_finite()) {
            return Err(err_param("FORCE_PLATFORM", name, "expected finite values"));
        }
        Ok(v)
    };
    let types = need("TYPE", 1)?;
    let corners = need("CORNERS", 12)?;
    let origin = need("ORIGIN", 3)?;
    let channel = params
        .get("FORCE_PLATFORM", "CHANNEL")
        .ok_or_else(|| err_param("FORCE_PLATFORM", "CHANNEL", "expected this parameter"))?;
    let per_plate = channel.dims.first().copied().unwrap_or(1).max(1);
    let channels = need("CHANNEL", per_plate)?;
    let cal = params.numbers(bytes, "FORCE_PLATFORM", "CAL_MATRIX");
    let mut cal_index = 0;
    let mut out = Vec::with_capacity(used);
    for i in 0..used {
        let kind = match types[i] as i64 {
            1 => PlateType::Type1,
            2 => PlateType::Type2,
            3 => PlateType::Type3,
            4 => PlateType::Type4,
            _ => {
                return Err(err_param(
                    "FORCE_PLATFORM",
                    "TYPE",
                    format!("expected plate {} type 1, 2, 3 or 4", i + 1),
                ))
            }
        };
        let n_ch = if kind == PlateType::Type3 { 8 } else { 6 };
        if per_plate < n_ch {
            return Err(err_param(
                "FORCE_PLATFORM",
                "CHANNEL",
                format!("expected {n_ch} channels for plate {}", i + 1),
            ));
        }
        let mut ch = [0usize; 8];
        for j in 0..n_ch {
            let v = channels[i * per_plate + j];
            if v < 1.0 || v.fract() != 0.0 {
                return Err(err_param(
                    "FORCE_PLATFORM",
                    "CHANNEL",
                    format!("expected 1-based channel numbers for plate {}", i + 1),
                ));
            }
            ch[j] = v as usize;
        }
        let mut c = [[0.0; 3]; 4];
        for (j, corner) in c.iter_mut().enumerate() {
            for k in 0..3 {
                corner[k] = units.to_metres(corners[i * 12 + j * 3 + k]);
            }
        }
        let o = [0, 1, 2].map(|k| units.to_metres(origin[i * 3 + k]));
        let cal_matrix = if kind == PlateType::Type4 {
            // CAL_MATRIX(6, 6, n): Fortran order, first index fastest, one
            // matrix per type-4 plate in plate order.
            let m = cal
                .as_ref()
                .filter(|m| m.len() >= 36 * (cal_index + 1))
                .ok_or_else(|| {
                    err_param(
                        "FORCE_PLATFORM",
                        "CAL_MATRIX",
                        format!("expected a 6x6 matrix for type-4 plate {}", i + 1),
                    )
                })?;
            let mut mat = [[0.0; 6]; 6];
            for (r, row) in mat.iter_mut().enumerate() {
                for (col, v) in row.iter_mut().enumerate() {
                    *v = m[cal_index * 36 + r + 6 * col];
                }
            }
            cal_index += 1;
            Some(mat)
        } else {
            None
        };
        out.push(PlateGeometry {
            kind,
            corners_m: c,
            origin_m: o,
            channels: ch,
            cal: cal_matrix,
        });
    }
    Ok(out)
}

/// Moment channel scale to N m from `ANALOG:UNITS` of a moment channel.
fn moment_unit_scale(unit: &str) -> Option<f64> {
    let u: String = unit
        .chars()
        .filter(|c| !c.is_whitespace() && *c != '.' && *c != '*' && *c != '\0')
        .collect();
    match u.to_ascii_lowercase().as_str() {
        // "ntmm" / "ntm": older AMASS/Vicon spellings (Eb015pi.c3d).
        "nmm" | "mmn" | "ntmm" => Some(1e-3),
        "nm" | "mn" | "ntm" => Some(1.0),
        _ => None,
    }
}

/// Reads a C3D's force plates into a force recording at the analog rate.
pub fn read_forces(bytes: &[u8]) -> Result<ForceUpload, ParseError> {
    let params = walk_parameters(bytes)?;
    let header = check_header(bytes, &params)?;
    let mut warnings = Vec::new();
    let units = point_units(bytes, &params, None)?;
    let frame = frame_of(bytes, &params, &mut warnings);
    let geometry = plate_geometries(bytes, &params, units)?;
    if geometry.is_empty() {
        return Err(err_param(
            "FORCE_PLATFORM",
            "USED",
            "expected at least one force plate",
        ));
    }
    let analog_units = params.strings(bytes, "ANALOG", "UNITS").unwrap_or_default();
    let (stored_bytes, _) = scrub(bytes)?;
    let c3d = load(bytes, &header)?;
    let analog = &c3d.analog;
    let n_channels = analog.cols();
    let samples = analog.rows();
    if samples < 2 {
        return Err(err_block(
            header.data_start,
            "expected at least two analog samples",
        ));
    }
    let rate_hz = analog.rate as f64;
    if !(rate_hz.is_finite() && rate_hz > 0.0) {
        return Err(err_param("ANALOG", "RATE", "expected a positive rate"));
    }
    let t0 = (header.first_frame as f64 - 1.0) / header.rate_hz;
    let times_s: Vec<f64> = (0..samples).map(|j| t0 + j as f64 / rate_hz).collect();
    let mut plates = Vec::with_capacity(geometry.len());
    for (i, g) in geometry.iter().enumerate() {
        let used = if g.kind == PlateType::Type3 { 8 } else { 6 };
        if let Some(&bad) = g.channels[..used].iter().find(|&&c| c > n_channels) {
            return Err(err_param(
                "FORCE_PLATFORM",
                "CHANNEL",
                format!(
                    "expected plate {} channel {bad} among the {n_channels} analog channels",
                    i + 1
                ),
            ));
        }
        // Moment channels: 4-6 for types 2/4; COP channels of type 1 share them.
        let moment_scale = match g.kind {
            PlateType::Type3 => 1.0,
            _ => {
                let unit = analog_units
                    .get(g.channels[3] - 1)
                    .map(String::as_str)
                    .unwrap_or("");
                match moment_unit_scale(unit) {
                    Some(s) => s,
                    None if g.kind == PlateType::Type1 => units.to_metres(1.0),
                    None => {
                        return Err(err_param(
                            "ANALOG",
                            "UNITS",
                            format!("expected N.mm or N.m for plate {} moment channels", i + 1),
                        ))
                    }
                }
            }
        };
        let mut series = ForcePlateSeries {
            force_n: Vec::with_capacity(samples),
            cop_m: Vec::with_capacity(samples),
            free_moment_nm: Vec::with_capacity(samples),
        };
        let mut ch = [0.0; 8];
        for j in 0..samples {
            let row = &analog.analog;
            for (c, &channel) in ch.iter_mut().zip(&g.channels[..used]) {
                *c = row.get(j, channel - 1).copied().unwrap_or(f64::NAN);
            }
            let Some((f, cop, free)) = plate_wrench(g, &ch, moment_scale, frame.up_in_c3d) else {
                return Err(err_block(
                    header.data_start,
                    format!("expected finite force samples for plate {}", i + 1),
                ));
            };
            series.force_n.push(apply(&frame.rotation, f));
            series.cop_m.push(cop.map(|p| apply(&frame.rotation, p)));
            series.free_moment_nm.push(free);
        }
        // Channel sign conventions differ between plates and exporters
        // (both sample files store the force on the subject in a z-down
        // plate frame, AMTI's manual the force on the plate): the foot's
        // force is the sign whose largest vertical sample points up.
        let up_lab = if frame.up_in_c3d.is_some() {
            [0.0, 1.0, 0.0]
        } else {
            plate_up(g)
        };
        let peak = series
            .force_n
            .iter()
            .map(|f| dot(*f, up_lab))
            .fold(0.0f64, |a, v| if v.abs() > a.abs() { v } else { a });
        if peak < 0.0 {
            series.force_n.iter_mut().for_each(|f| *f = scale(*f, -1.0));
            series.free_moment_nm.iter_mut().for_each(|m| *m = -*m);
            warnings.push(format!(
                "plate {} channels hold the force on the subject; used as such",
                i + 1
            ));
        }
        plates.push(series);
    }
    Ok(ForceUpload {
        forces: ForceRecording {
            rate_hz,
            times_s,
            plates,
        },
        stored_bytes,
        warnings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn z_up_lab_rotates_to_y_up() {
        let r = lab_rotation(Some("+X"), Some("+Z")).unwrap();
        assert_eq!(apply(&r, [0.0, 0.0, 1.0]), [0.0, 1.0, 0.0]);
        assert_eq!(apply(&r, [1.0, 0.0, 0.0]), [1.0, 0.0, 0.0]);
        assert_eq!(apply(&r, [0.0, 1.0, 0.0]), [0.0, 0.0, -1.0]);
        assert!(lab_rotation(Some("+X"), Some("-X")).is_none());
        assert!(lab_rotation(None, Some("+Z")).is_none());
    }

    fn flat_plate(kind: PlateType, cal: Option<[[f64; 6]; 6]>) -> PlateGeometry {
        // z-up lab; plate x = lab x, plate y = lab -y so plate z points down.
        PlateGeometry {
            kind,
            corners_m: [
                [0.2, -0.3, 0.0],
                [-0.2, -0.3, 0.0],
                [-0.2, 0.3, 0.0],
                [0.2, 0.3, 0.0],
            ],
            origin_m: [0.0, 0.0, 0.04],
            channels: [1, 2, 3, 4, 5, 6, 0, 0],
            cal,
        }
    }

    #[test]
    fn type2_cop_of_an_offset_vertical_load() {
        // A 500 N load pushing down on the plate at plate (0.1, 0.05) on the
        // surface, 0.04 m above the transducer (plate z down, so dz = -0.04).
        // Force on plate in plate coords: (0, 0, +500) (down = +z).
        // Moment about the origin: r x F with r = (0.1, 0.05, -0.04):
        // (0.05*500, -0.1*500, 0) = (25, -50, 0).
        let g = flat_plate(PlateType::Type2, None);
        let ch = [0.0, 0.0, 500.0, 25.0, -50.0, 0.0, 0.0, 0.0];
        let (f, cop, free) = plate_wrench(&g, &ch, 1.0, Some([0.0, 0.0, 1.0])).unwrap();
        // The foot is pushed up (lab +z here) by 500 N.
        assert!(
            f[0].abs() < 1e-12 && f[1].abs() < 1e-12 && (f[2] - 500.0).abs() < 1e-12,
            "{f:?}"
        );
        let cop = cop.unwrap();
        // Plate (0.1, 0.05) is lab (0.1, -0.05, 0).
        assert!(
            (cop[0] - 0.1).abs() < 1e-12 && (cop[1] + 0.05).abs() < 1e-12 && cop[2].abs() < 1e-12,
            "{cop:?}"
        );
        assert!(free.abs() < 1e-12);
    }

    #[test]
    fn type4_with_identity_equals_type2_and_permutation_is_applied() {
        let mut id = [[0.0; 6]; 6];
        for (i, r) in id.iter_mut().enumerate() {
            r[i] = 1.0;
        }
        let ch = [3.0, -2.0, 400.0, 10.0, -8.0, 1.5, 0.0, 0.0];
        let a = plate_wrench(
            &flat_plate(PlateType::Type2, None),
            &ch,
            1.0,
            Some([0.0, 0.0, 1.0]),
        );
        let b = plate_wrench(
            &flat_plate(PlateType::Type4, Some(id)),
            &ch,
            1.0,
            Some([0.0, 0.0, 1.0]),
        );
        assert_eq!(a, b);
        // Swap Fx and Fy via the matrix: output 0 = input 1.
        let mut p = id;
        p[0] = [0.0, 1.0, 0.0, 0.0, 0.0, 0.0];
        p[1] = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let swapped = [-2.0, 3.0, 400.0, 10.0, -8.0, 1.5, 0.0, 0.0];
        let c = plate_wrench(
            &flat_plate(PlateType::Type4, Some(p)),
            &ch,
            1.0,
            Some([0.0, 0.0, 1.0]),
        );
        let d = plate_wrench(
            &flat_plate(PlateType::Type2, None),
            &swapped,
            1.0,
            Some([0.0, 0.0, 1.0]),
        );
        assert_eq!(c, d);
    }

    #[test]
    fn type3_load_on_one_sensor_puts_the_cop_at_that_sensor() {
        // Kistler sensors at (+a,+b), (-a,+b), (-a,-b), (+a,-b) in plate
        // coordinates, numbered like the corners; all 400 N on sensor 1.
        let mut g = flat_plate(PlateType::Type3, None);
        g.origin_m = [0.12, 0.2, -0.05];
        g.channels = [1, 2, 3, 4, 5, 6, 7, 8];
        let ch = [0.0, 0.0, 0.0, 0.0, 400.0, 0.0, 0.0, 0.0];
        let (f, cop, free) = plate_wrench(&g, &ch, 1.0, Some([0.0, 0.0, 1.0])).unwrap();
        assert!((f[2] - 400.0).abs() < 1e-12, "{f:?}");
        let cop = cop.unwrap();
        // Plate (0.12, 0.2) is lab (0.12, -0.2, 0) (plate y = lab -y).
        assert!(
            (cop[0] - 0.12).abs() < 1e-12 && (cop[1] + 0.2).abs() < 1e-12 && cop[2].abs() < 1e-12,
            "{cop:?}"
        );
        assert!(free.abs() < 1e-12);
        // Symmetric load: COP at the centre.
        let ch = [0.0, 0.0, 0.0, 0.0, 100.0, 100.0, 100.0, 100.0];
        let (_, cop, _) = plate_wrench(&g, &ch, 1.0, Some([0.0, 0.0, 1.0])).unwrap();
        let cop = cop.unwrap();
        assert!(cop.iter().all(|v| v.abs() < 1e-12), "{cop:?}");
    }

    #[test]
    fn type1_cop_channels_are_plate_coordinates_about_the_centre() {
        let g = flat_plate(PlateType::Type1, None);
        let ch = [0.0, 0.0, 500.0, 0.1, 0.05, 2.0, 0.0, 0.0];
        let (_, cop, free) = plate_wrench(&g, &ch, 1.0, Some([0.0, 0.0, 1.0])).unwrap();
        let cop = cop.unwrap();
        assert!(
            (cop[0] - 0.1).abs() < 1e-12 && (cop[1] + 0.05).abs() < 1e-12,
            "{cop:?}"
        );
        assert!((free - 2.0).abs() < 1e-12);
    }

    #[test]
    fn free_moment_is_the_vertical_torque_for_the_foot() {
        // Pure vertical load at the centre plus a twist Mz on the plate
        // about plate +z (down): the foot gets -Mz about down = +Mz about up.
        let g = flat_plate(PlateType::Type2, None);
        let ch = [0.0, 0.0, 500.0, 0.0, 0.0, 2.0, 0.0, 0.0];
        let (_, cop, free) = plate_wrench(&g, &ch, 1.0, Some([0.0, 0.0, 1.0])).unwrap();
        assert!(cop.is_some());
        assert!((free - 2.0).abs() < 1e-12, "{free}");
        // Below the COP threshold: no COP, no free moment.
        let ch = [0.0, 0.0, 5.0, 0.0, 0.0, 2.0, 0.0, 0.0];
        let (_, cop, free) = plate_wrench(&g, &ch, 1.0, Some([0.0, 0.0, 1.0])).unwrap();
        assert!(cop.is_none());
        assert_eq!(free, 0.0);
    }
}
