//! The upload metadata of a trial (docs/conventions.md "Upload metadata") and
//! the plate pose (docs/conventions.md "Plate"), with validation that names the
//! field at fault. Used by the API at upload and by the CLI's
//! `--plate-pose FILE.json`.

use crate::estimator::MarkerSet;
use crate::recording::Side;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::collections::BTreeMap;

/// The pressure plate's pose in the lab frame (one home: the contact model's).
pub use crate::contact::PlatePose;

/// The marker set an upload names (metadata `marker_set`): one of the
/// estimator's sets ([`MarkerSet`], where each set's markers and weights
/// live: docs/method.md section 3 table) or `none` (store the markers, do
/// not estimate). Spelt as the API and the CLI spell it: `mo`, `amp`,
/// `pig`, `pige`, `2m`, `1m`, `none`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MarkerSetName(Option<MarkerSet>);

/// What a `marker_set` must be, as its errors say.
const MARKER_SET_EXPECTED: &str = "expected one of mo, amp, pig, pige, 2m, 1m, none";

impl MarkerSetName {
    /// `none`: the markers are stored, nothing is estimated.
    pub const NONE: MarkerSetName = MarkerSetName(None);

    /// One of the estimator's sets.
    pub const fn set(set: MarkerSet) -> MarkerSetName {
        MarkerSetName(Some(set))
    }

    /// Parse the API / CLI spelling (exactly, lower case).
    pub fn parse(s: &str) -> Option<Self> {
        if s == "none" {
            return Some(Self::NONE);
        }
        MarkerSet::ALL.into_iter().find(|m| m.name() == s).map(Self::set)
    }

    /// The API / CLI spelling.
    pub fn name(self) -> &'static str {
        self.0.map_or("none", MarkerSet::name)
    }

    /// The estimator's marker set; None for `none`.
    pub fn estimator_set(self) -> Option<MarkerSet> {
        self.0
    }

    /// All markers the upload must carry for this set (foot + tibia).
    pub fn required_markers(self) -> Vec<&'static str> {
        match self.estimator_set() {
            None => Vec::new(),
            Some(set) => set.foot_markers().iter().copied().chain(crate::estimator::TIBIA_MARKERS).collect(),
        }
    }
}

impl Serialize for MarkerSetName {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(self.name())
    }
}

impl<'de> Deserialize<'de> for MarkerSetName {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let s = String::deserialize(deserializer)?;
        MarkerSetName::parse(&s).ok_or_else(|| serde::de::Error::custom(MARKER_SET_EXPECTED))
    }
}

/// Which stance to analyse when a recording holds several.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum StanceSelector {
    /// The k-th stance found (0-based).
    Index(usize),
    /// The stance overlapping this window on the marker clock, s.
    Window([f64; 2]),
}

/// What a trial is for (docs/conventions.md "Upload metadata", `kind`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrialKind {
    /// One stance of walking: estimated (the default).
    #[default]
    Walking,
    /// The patient standing still on the plate with every marker of the
    /// full set: calibrates the patient's sole
    /// ([`crate::estimator::calibrate_sole`]).
    Static,
}

impl TrialKind {
    /// The metadata spelling.
    pub fn as_str(self) -> &'static str {
        match self {
            TrialKind::Walking => "walking",
            TrialKind::Static => "static",
        }
    }
}

/// Validated upload metadata.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialMetadata {
    /// Which foot.
    pub side: Side,
    /// Free condition label ("barefoot", "shoe", an insole name).
    pub condition: String,
    /// Marker set to estimate with (default PiGe).
    pub marker_set: MarkerSetName,
    /// File marker name -> thesis marker name.
    pub marker_map: BTreeMap<String, String>,
    /// Plate pose in the lab.
    pub plate_pose: PlatePose,
    /// Time of the first pressure frame on the marker clock, s (default 0).
    pub pressure_start_s: f64,
    /// Units for formats that do not declare them, per part.
    pub units: BTreeMap<String, String>,
    /// Stance choice; None = the first complete stance.
    pub stance: Option<StanceSelector>,
    /// Walking (estimated) or static (calibrates the patient's sole);
    /// metadata stored before this field existed are walking trials.
    #[serde(default)]
    pub kind: TrialKind,
}

/// A metadata field that is wrong: which, and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct FieldError {
    /// JSON path of the field, e.g. `plate_pose.row_axis`.
    pub field: String,
    /// What is wrong and what is expected.
    pub message: String,
}

fn field_err(field: &str, message: impl Into<String>) -> FieldError {
    FieldError { field: field.to_string(), message: message.into() }
}

const KNOWN_FIELDS: [&str; 9] =
    ["side", "condition", "marker_set", "marker_map", "plate_pose", "pressure_start_s", "units", "stance", "kind"];

/// Units a file may be declared in, per part.
pub const PRESSURE_UNITS: [&str; 5] = ["N/cm2", "kPa", "MPa", "Pa", "N/mm2"];
/// Length units for marker files that do not declare them.
pub const LENGTH_UNITS: [&str; 3] = ["mm", "m", "cm"];

/// Validate the `metadata` part. Unknown fields are errors (docs/conventions.md).
pub fn parse_metadata(text: &[u8]) -> Result<TrialMetadata, FieldError> {
    let value: Value = serde_json::from_slice(text)
        .map_err(|e| field_err("metadata", format!("not valid JSON at line {} column {}", e.line(), e.column())))?;
    let obj = value.as_object().ok_or_else(|| field_err("metadata", "expected a JSON object"))?;
    if let Some(unknown) = obj.keys().find(|k| !KNOWN_FIELDS.contains(&k.as_str())) {
        return Err(field_err(unknown, format!("unknown field; expected one of {}", KNOWN_FIELDS.join(", "))));
    }
    let side = match obj.get("side") {
        Some(Value::String(s)) if s == "L" => Side::L,
        Some(Value::String(s)) if s == "R" => Side::R,
        Some(_) => return Err(field_err("side", "expected \"L\" or \"R\"")),
        None => return Err(field_err("side", "required: \"L\" or \"R\"")),
    };
    let condition = match obj.get("condition") {
        None => "unspecified".to_string(),
        Some(Value::String(s)) if !s.trim().is_empty() && s.len() <= 100 => s.trim().to_string(),
        Some(_) => return Err(field_err("condition", "expected a non-empty label of at most 100 characters")),
    };
    let kind = match obj.get("kind") {
        None => TrialKind::Walking,
        Some(Value::String(s)) if s == "walking" => TrialKind::Walking,
        Some(Value::String(s)) if s == "static" => TrialKind::Static,
        Some(_) => return Err(field_err("kind", "expected \"walking\" or \"static\"")),
    };
    let marker_set = match obj.get("marker_set") {
        // a static trial calibrates from every marker of the full set
        None if kind == TrialKind::Static => MarkerSetName::set(MarkerSet::Mo),
        None => MarkerSetName::set(MarkerSet::Pige),
        Some(Value::String(s)) => MarkerSetName::parse(s)
            .ok_or_else(|| field_err("marker_set", MARKER_SET_EXPECTED))?,
        Some(_) => return Err(field_err("marker_set", "expected a string")),
    };
    let marker_map = match obj.get("marker_map") {
        None => BTreeMap::new(),
        Some(Value::Object(m)) => {
            let mut out = BTreeMap::new();
            for (k, v) in m {
                let v = v
                    .as_str()
                    .ok_or_else(|| field_err(&format!("marker_map.{k}"), "expected a thesis marker name (string)"))?;
                out.insert(k.clone(), v.to_string());
            }
            out
        }
        Some(_) => return Err(field_err("marker_map", "expected an object: file name -> thesis name")),
    };
    let plate_pose = match obj.get("plate_pose") {
        None => PlatePose::default(),
        Some(v) => parse_plate_pose_value(v, "plate_pose")?,
    };
    let pressure_start_s = match obj.get("pressure_start_s") {
        None => 0.0,
        Some(Value::Number(n)) => n
            .as_f64()
            .filter(|x| x.is_finite() && x.abs() < 1e6)
            .ok_or_else(|| field_err("pressure_start_s", "expected a finite number of seconds"))?,
        Some(_) => return Err(field_err("pressure_start_s", "expected a number of seconds")),
    };
    let units = match obj.get("units") {
        None => BTreeMap::new(),
        Some(Value::Object(m)) => {
            let mut out = BTreeMap::new();
            for (part, v) in m {
                let field = format!("units.{part}");
                let u = v.as_str().ok_or_else(|| field_err(&field, "expected a unit string"))?;
                let allowed: &[&str] = match part.as_str() {
                    "pressure" => &PRESSURE_UNITS,
                    "markers" | "grf_position" => &LENGTH_UNITS,
                    _ => return Err(field_err(&field, "unknown part; expected pressure or markers")),
                };
                if !allowed.contains(&u) {
                    return Err(field_err(&field, format!("unknown unit; expected one of {}", allowed.join(", "))));
                }
                out.insert(part.clone(), u.to_string());
            }
            out
        }
        Some(_) => return Err(field_err("units", "expected an object such as {\"pressure\": \"kPa\"}")),
    };
    let stance = match obj.get("stance") {
        None | Some(Value::Null) => None,
        Some(Value::Number(n)) => Some(StanceSelector::Index(
            n.as_u64()
                .filter(|&k| k < 10_000)
                .ok_or_else(|| field_err("stance", "expected a stance index (0, 1, ...) or [t0, t1]"))? as usize,
        )),
        Some(Value::Array(a)) if a.len() == 2 => {
            let t0 = a[0].as_f64().filter(|x| x.is_finite());
            let t1 = a[1].as_f64().filter(|x| x.is_finite());
            match (t0, t1) {
                (Some(t0), Some(t1)) if t1 > t0 => Some(StanceSelector::Window([t0, t1])),
                _ => return Err(field_err("stance", "expected [t0, t1] in seconds with t1 > t0")),
            }
        }
        Some(_) => return Err(field_err("stance", "expected a stance index (0, 1, ...) or [t0, t1]")),
    };
    if kind == TrialKind::Static && marker_set == MarkerSetName::NONE {
        return Err(field_err("marker_set", "a static trial calibrates from its markers: expected mo (the default), amp or pige, not none"));
    }
    Ok(TrialMetadata { side, condition, marker_set, marker_map, plate_pose, pressure_start_s, units, stance, kind })
}

/// Parse and check a plate pose (`--plate-pose FILE.json` or the metadata field).
pub fn parse_plate_pose(text: &[u8]) -> Result<PlatePose, FieldError> {
    let value: Value = serde_json::from_slice(text)
        .map_err(|e| field_err("plate_pose", format!("not valid JSON at line {} column {}", e.line(), e.column())))?;
    parse_plate_pose_value(&value, "plate_pose")
}

fn vec3(v: Option<&Value>, field: &str) -> Result<[f64; 3], FieldError> {
    let a = v.and_then(Value::as_array).ok_or_else(|| field_err(field, "required: [x, y, z] in metres"))?;
    if a.len() != 3 {
        return Err(field_err(field, "expected exactly 3 numbers"));
    }
    let mut out = [0.0; 3];
    for (o, x) in out.iter_mut().zip(a) {
        *o = x.as_f64().filter(|x| x.is_finite()).ok_or_else(|| field_err(field, "expected finite numbers"))?;
    }
    Ok(out)
}

fn parse_plate_pose_value(v: &Value, prefix: &str) -> Result<PlatePose, FieldError> {
    let obj = v.as_object().ok_or_else(|| field_err(prefix, "expected {origin, row_axis, col_axis}"))?;
    if let Some(k) = obj.keys().find(|k| !["origin", "row_axis", "col_axis"].contains(&k.as_str())) {
        return Err(field_err(&format!("{prefix}.{k}"), "unknown field; expected origin, row_axis, col_axis"));
    }
    let origin = vec3(obj.get("origin"), &format!("{prefix}.origin"))?;
    if origin.iter().any(|x| x.abs() > 100.0) {
        return Err(field_err(&format!("{prefix}.origin"), "more than 100 m from the lab origin: metres expected"));
    }
    let row_axis = vec3(obj.get("row_axis"), &format!("{prefix}.row_axis"))?;
    let col_axis = vec3(obj.get("col_axis"), &format!("{prefix}.col_axis"))?;
    let norm = |a: &[f64; 3]| (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    // Axes must be unit vectors within 1e-3 (a rounding tolerance for hand-written files).
    for (a, name) in [(&row_axis, "row_axis"), (&col_axis, "col_axis")] {
        if (norm(a) - 1.0).abs() > 1e-3 {
            return Err(field_err(&format!("{prefix}.{name}"), "expected a unit vector"));
        }
    }
    let dot = row_axis[0] * col_axis[0] + row_axis[1] * col_axis[1] + row_axis[2] * col_axis[2];
    if dot.abs() > 1e-3 {
        return Err(field_err(&format!("{prefix}.col_axis"), "must be perpendicular to row_axis"));
    }
    // The plate's normal is lab up: both axes horizontal (y components ~0).
    if row_axis[1].abs() > 1e-3 || col_axis[1].abs() > 1e-3 {
        return Err(field_err(prefix, "the plate surface must be horizontal: row_axis and col_axis need y = 0"));
    }
    Ok(PlatePose { origin, row_axis, col_axis })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn marker_set_names_round_trip_through_serde() {
        let names = ["mo", "amp", "pig", "pige", "2m", "1m", "none"];
        for name in names {
            let m = MarkerSetName::parse(name).unwrap();
            assert_eq!(m.name(), name);
            assert_eq!(serde_json::to_value(m).unwrap(), name);
            assert_eq!(serde_json::from_value::<MarkerSetName>(name.into()).unwrap(), m);
        }
        assert_eq!(MarkerSetName::parse("none").unwrap().estimator_set(), None);
        assert_eq!(MarkerSetName::parse("2m").unwrap().estimator_set(), Some(MarkerSet::TwoM));
        assert!(MarkerSetName::parse("PiGe").is_none() && serde_json::from_value::<MarkerSetName>("x".into()).is_err());
    }

    #[test]
    fn defaults_and_fields() {
        let m = parse_metadata(br#"{"side": "L"}"#).unwrap();
        assert_eq!(m.side, Side::L);
        assert_eq!(m.marker_set, MarkerSetName::set(MarkerSet::Pige));
        assert_eq!(m.plate_pose, PlatePose::default());
        let e = parse_metadata(br#"{"side": "X"}"#).unwrap_err();
        assert_eq!(e.field, "side");
        let e = parse_metadata(br#"{"side": "R", "colour": 1}"#).unwrap_err();
        assert_eq!(e.field, "colour");
        let e = parse_metadata(br#"{"side": "R", "plate_pose": {"origin": [0,0,0], "row_axis": [1,0,0], "col_axis": [1,0,0]}}"#)
            .unwrap_err();
        assert_eq!(e.field, "plate_pose.col_axis");
        let e = parse_metadata(br#"{"side": "R", "units": {"pressure": "psi"}}"#).unwrap_err();
        assert_eq!(e.field, "units.pressure");
        let m = parse_metadata(br#"{"side": "R", "stance": [0.5, 1.25]}"#).unwrap();
        assert_eq!(m.stance, Some(StanceSelector::Window([0.5, 1.25])));
        assert!(parse_metadata(b"{").unwrap_err().message.contains("line 1"));
    }
}
