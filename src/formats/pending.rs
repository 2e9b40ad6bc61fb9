//! BOOTSTRAP ONLY: removed when the format branches merge.
use super::ParseError;
use crate::recording::*;
pub struct PressureUpload { pub recording: PressureRecording, pub stored_bytes: Vec<u8>, pub removed_fields: Vec<String> }
pub struct MarkerUpload { pub trajectories: MarkerTrajectories, pub stored_bytes: Vec<u8> }
pub struct ForceUpload { pub forces: ForceRecording, pub stored_bytes: Vec<u8> }
pub fn read_pressure(_b: &[u8], _u: Option<&str>) -> Result<PressureUpload, ParseError> { Err(ParseError::file("pending")) }
pub fn read_markers(_b: &[u8], _u: Option<&str>) -> Result<MarkerUpload, ParseError> { Err(ParseError::file("pending")) }
pub fn read_forces(_b: &[u8], _u: Option<&str>) -> Result<ForceUpload, ParseError> { Err(ParseError::file("pending")) }
