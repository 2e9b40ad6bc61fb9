//! A trial's results as an HL7 FHIR R4 (4.0.1) Bundle of type `collection`
//! (issue 19 item 2; docs/fhir.md lists every code).
//!
//! What a bundle holds:
//! - one pseudonymous **Patient**: the clinic's external reference as its
//!   only identifier ([`PATIENT_REFERENCE_SYSTEM`]); no name, no birth
//!   date or year, no sex (docs/conventions.md, privacy);
//! - the patient's **body weight** (LOINC 29463-7, kg), the mass the
//!   patient record holds;
//! - per trial a **DiagnosticReport** (`gait-assessment`) whose `result`
//!   lists that trial's Observations, `effectiveDateTime` the upload time;
//! - **Observations** of the pressure analysis (peak vertical force, peak
//!   plantar pressure, contact time, arch index with the foot type, the
//!   regional peak pressures as components), the kinematics (per foot joint
//!   one Observation; per plane its range of motion over stance and its
//!   P1-P4 means as components) and, where they exist, the insole
//!   predictions (one Observation per insole: its stiffnesses and the
//!   insole - barefoot phase-mean differences per joint, plane and phase)
//!   and the patient's insole recommendation.
//!
//! Values are `Quantity` with UCUM units ([`UCUM`]: `N`, `kPa`, `s`, `deg`,
//! `1`, `kg`, `N.m/rad`); codes are LOINC where one exists (body weight),
//! otherwise the podokin code system [`CODE_SYSTEM`]. Its URL sits under
//! `.example`, a name reserved by RFC 6761: nobody can register it, so it
//! names the system without claiming a resolvable home (docs/fhir.md).
//!
//! Resource ids and `fullUrl`s (`urn:uuid:`) are derived from the podokin
//! ids by SHA-256 ([`resource_uuid`]), so the same trial gives the same
//! bundle entries on every request and a hospital can update in place.
//! Non-finite numbers are left out (FHIR decimals cannot carry them).
//! This module only formats: the API gathers the stored results.

use crate::insoles::SweepResult;
use crate::outcomes::StanceOutcomes;
use crate::pressure::PressureAnalysis;
use serde::Deserialize;
use serde_json::{json, Map, Value};
use sha2::{Digest, Sha256};

/// The FHIR version the bundles follow.
pub const FHIR_VERSION: &str = "4.0.1";
/// The podokin code system (docs/fhir.md lists its codes).
pub const CODE_SYSTEM: &str = "https://podokin.example/fhir/CodeSystem/podokin";
/// The system of the Patient identifier: the clinic's own pseudonym,
/// unique within that clinic.
pub const PATIENT_REFERENCE_SYSTEM: &str = "https://podokin.example/fhir/NamingSystem/patient-reference";
/// UCUM, the units' system.
pub const UCUM: &str = "http://unitsofmeasure.org";
/// LOINC.
pub const LOINC: &str = "http://loinc.org";
/// HL7's observation categories.
const CATEGORY_SYSTEM: &str = "http://terminology.hl7.org/CodeSystem/observation-category";

/// The patient as the bundle shows it.
#[derive(Debug, Clone)]
pub struct PatientFacts<'a> {
    /// podokin's patient id.
    pub id: &'a str,
    /// The clinic's pseudonym.
    pub external_ref: &'a str,
    /// Body mass on the patient record, kg.
    pub body_mass_kg: f64,
}

/// The kinematics result's fields a bundle uses (the stored result has many
/// more; they are skipped).
#[derive(Debug, Clone, Deserialize)]
pub struct KinematicsFacts {
    /// Marker set the estimate used.
    pub marker_set: Value,
    /// Curves and phase means per joint and plane.
    pub outcomes: StanceOutcomes,
    /// The static trial whose calibration the estimate used; None: uncalibrated.
    #[serde(default)]
    pub calibration_trial_id: Option<String>,
    /// The calibration as applied (for its presence only).
    #[serde(default)]
    pub calibration: Option<Value>,
}

/// One trial's stored results.
#[derive(Debug, Clone)]
pub struct TrialFacts<'a> {
    /// podokin's trial id.
    pub id: &'a str,
    /// `L` or `R`.
    pub side: &'a str,
    /// Condition label.
    pub condition: &'a str,
    /// Upload time, Unix ms.
    pub uploaded_ms: i64,
    /// The pressure analysis, when computed.
    pub pressure: Option<PressureAnalysis>,
    /// The kinematics, when estimated.
    pub kinematics: Option<KinematicsFacts>,
    /// The latest insole prediction, when one ran.
    pub predictions: Option<SweepResult>,
}

/// A deterministic UUID for a resource: the first 16 bytes of
/// SHA-256(`podokin-fhir:{kind}:{key}`) as a version-8 (custom) UUID.
pub fn resource_uuid(kind: &str, key: &str) -> String {
    let digest = Sha256::digest(format!("podokin-fhir:{kind}:{key}").as_bytes());
    let mut bytes = [0u8; 16];
    bytes.copy_from_slice(&digest[..16]);
    uuid::Builder::from_custom_bytes(bytes).into_uuid().to_string()
}

/// Unix ms as an RFC 3339 / FHIR `instant` in UTC, e.g.
/// `2026-12-24T09:30:00.000Z` (civil date by H. Hinnant's days-to-civil).
pub fn instant_of_unix_ms(ms: i64) -> String {
    let days = ms.div_euclid(86_400_000);
    let in_day = ms.rem_euclid(86_400_000);
    let [y, m, d] = civil_of_days(days);
    let (h, min, s, milli) = (in_day / 3_600_000, in_day / 60_000 % 60, in_day / 1000 % 60, in_day % 1000);
    format!("{y:04}-{m:02}-{d:02}T{h:02}:{min:02}:{s:02}.{milli:03}Z")
}

/// Days since 1970-01-01 to `[year, month, day]` (proleptic Gregorian),
/// H. Hinnant, "chrono-Compatible Low-Level Date Algorithms", civil_from_days.
fn civil_of_days(z: i64) -> [i64; 3] {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    [yoe + era * 400 + i64::from(m <= 2), m, d]
}

/// A bundle of one patient's trials (each with its report) and, if given,
/// the patient's insole recommendation (the stored `insole_recommendation`
/// result). `now_ms` stamps the bundle and the reports' `issued`.
pub fn patient_bundle(patient: &PatientFacts<'_>, trials: &[TrialFacts<'_>], recommendation: Option<&Value>, now_ms: i64) -> Value {
    let mut b = BundleBuilder::new(patient, now_ms);
    for t in trials {
        b.add_trial(t);
    }
    if let Some(r) = recommendation {
        b.add_recommendation(r);
    }
    b.finish(&format!("patient:{}", patient.id))
}

/// A bundle of one trial: the patient, the body weight, the trial's report
/// and its Observations.
pub fn trial_bundle(patient: &PatientFacts<'_>, trial: &TrialFacts<'_>, now_ms: i64) -> Value {
    let mut b = BundleBuilder::new(patient, now_ms);
    b.add_trial(trial);
    b.finish(&format!("trial:{}", trial.id))
}

/// Collects entries; each `add_*` appends resources.
struct BundleBuilder {
    entries: Vec<Value>,
    patient_url: String,
    now: String,
}

impl BundleBuilder {
    fn new(patient: &PatientFacts<'_>, now_ms: i64) -> BundleBuilder {
        let uuid = resource_uuid("Patient", patient.id);
        let mut b = BundleBuilder { entries: Vec::new(), patient_url: format!("urn:uuid:{uuid}"), now: instant_of_unix_ms(now_ms) };
        let resource = json!({
            "resourceType": "Patient",
            "id": uuid,
            "identifier": [{"use": "secondary", "system": PATIENT_REFERENCE_SYSTEM, "value": patient.external_ref}],
            "active": true,
        });
        b.push(resource);
        if let Some(q) = quantity(patient.body_mass_kg, "kg", "kg", 0.1) {
            let mut o = b.observation(&format!("body-weight:{}", patient.id), loinc("29463-7", "Body weight"), "vital-signs", None);
            o["valueQuantity"] = q;
            b.push(o);
        }
        b
    }

    fn push(&mut self, resource: Value) -> String {
        let url = format!("urn:uuid:{}", resource["id"].as_str().unwrap_or_default());
        self.entries.push(json!({"fullUrl": url, "resource": resource}));
        url
    }

    /// An Observation skeleton: status final, the category, the patient,
    /// `effective` when given.
    fn observation(&self, key: &str, code: Value, category: &str, effective: Option<&str>) -> Value {
        let mut o = json!({
            "resourceType": "Observation",
            "id": resource_uuid("Observation", key),
            "status": "final",
            "category": [{"coding": [{"system": CATEGORY_SYSTEM, "code": category}]}],
            "code": code,
            "subject": {"reference": self.patient_url},
            "issued": self.now,
        });
        if let Some(t) = effective {
            o["effectiveDateTime"] = json!(t);
        }
        o
    }

    fn add_trial(&mut self, t: &TrialFacts<'_>) {
        let effective = instant_of_unix_ms(t.uploaded_ms);
        let ctx = ObsContext { trial_id: t.id, effective: &effective, side: t.side };
        let mut results = Vec::new();
        let mut observations = Vec::new();
        if let Some(p) = &t.pressure {
            observations.extend(pressure_observations(self, &ctx, p));
        }
        if let Some(k) = &t.kinematics {
            observations.extend(kinematics_observations(self, &ctx, k));
        }
        if let Some(s) = &t.predictions {
            observations.extend(prediction_observations(self, &ctx, s));
        }
        for o in observations {
            results.push(json!({"reference": self.push(o)}));
        }
        let report = json!({
            "resourceType": "DiagnosticReport",
            "id": resource_uuid("DiagnosticReport", t.id),
            "identifier": [{"system": format!("{CODE_SYSTEM}/trial"), "value": t.id}],
            // registered: the trial exists, its analysis is not computed yet
            "status": if t.pressure.is_some() { "final" } else { "registered" },
            "code": podokin_code("gait-assessment", "Plantar pressure and foot kinematics assessment"),
            "subject": {"reference": self.patient_url},
            "effectiveDateTime": effective,
            "issued": self.now,
            "result": results,
            "conclusion": format!("Side {}, condition {}. {}", t.side, t.condition, crate::report::METHOD_LIMITS),
        });
        self.push(report);
    }

    fn add_recommendation(&mut self, r: &Value) {
        if let Some(o) = recommendation_observation(self, r) {
            self.push(o);
        }
    }

    fn finish(self, key: &str) -> Value {
        json!({
            "resourceType": "Bundle",
            "id": resource_uuid("Bundle", key),
            "meta": {"lastUpdated": self.now},
            "type": "collection",
            "timestamp": self.now,
            "entry": self.entries,
        })
    }
}

/// What every Observation of one trial shares.
struct ObsContext<'a> {
    trial_id: &'a str,
    effective: &'a str,
    side: &'a str,
}

impl ObsContext<'_> {
    fn key(&self, what: &str) -> String {
        format!("{}:{what}", self.trial_id)
    }
}

fn pressure_observations(b: &BundleBuilder, ctx: &ObsContext<'_>, p: &PressureAnalysis) -> Vec<Value> {
    let mut out = Vec::new();
    let mut simple = |code: &str, display: &str, q: Option<Value>| {
        if let Some(q) = q {
            let mut o = b.observation(&ctx.key(code), podokin_code(code, display), "exam", Some(ctx.effective));
            o["valueQuantity"] = q;
            out.push(o);
        }
    };
    if let Some(s) = &p.chosen_stance {
        simple("peak-vertical-force", "Peak vertical force in stance", quantity(s.peak_force_n, "N", "N", 0.1));
        simple("stance-contact-time", "Contact time of the stance", quantity(s.end_s - s.start_s, "s", "s", 0.001));
    }
    let peak_pa = p.zones.iter().map(|z| z.peak_pressure_pa).fold(f64::NAN, f64::max);
    simple("peak-plantar-pressure", "Peak plantar pressure", quantity(peak_pa / 1000.0, "kPa", "kPa", 0.1));
    if let Some(o) = arch_observation(b, ctx, p) {
        out.push(o);
    }
    let components: Vec<Value> = p
        .zones
        .iter()
        .filter_map(|z| {
            let name = serde_json::to_value(z.zone).ok()?.as_str()?.to_string();
            let q = quantity(z.peak_pressure_pa / 1000.0, "kPa", "kPa", 0.1)?;
            Some(json!({"code": podokin_code(&format!("zone-{name}"), &format!("Peak pressure, zone {name}")), "valueQuantity": q}))
        })
        .collect();
    if !components.is_empty() {
        let mut o = b.observation(&ctx.key("regional"), podokin_code("regional-peak-pressure", "Regional peak plantar pressure"), "exam", Some(ctx.effective));
        o["component"] = json!(components);
        out.push(o);
    }
    out
}

fn arch_observation(b: &BundleBuilder, ctx: &ObsContext<'_>, p: &PressureAnalysis) -> Option<Value> {
    let q = quantity(p.arch.arch_index?, "1", "1", 0.001)?;
    let mut o = b.observation(&ctx.key("arch-index"), podokin_code("arch-index", "Arch index (Cavanagh and Rodgers)"), "exam", Some(ctx.effective));
    o["valueQuantity"] = q;
    if let Some(t) = p.arch.foot_type {
        let name = serde_json::to_value(t).ok()?.as_str()?.replace('_', "-");
        o["component"] = json!([{
            "code": podokin_code("foot-type", "Foot type by arch index"),
            "valueCodeableConcept": podokin_code(&format!("foot-type-{name}"), &format!("Foot type {name}")),
        }]);
    }
    Some(o)
}

fn kinematics_observations(b: &BundleBuilder, ctx: &ObsContext<'_>, k: &KinematicsFacts) -> Vec<Value> {
    let calibration = match &k.calibration_trial_id {
        Some(id) => format!("calibrated from static trial {id}"),
        None if k.calibration.as_ref().is_some_and(|c| !c.is_null()) => "calibrated".to_string(),
        None => "uncalibrated".to_string(),
    };
    let method = format!(
        "podokin {} estimator, marker set {}, {calibration}; side {}",
        env!("CARGO_PKG_VERSION"),
        k.marker_set.as_str().unwrap_or("unknown"),
        ctx.side
    );
    let mut out = Vec::new();
    for (joint, planes) in &k.outcomes.joint_angles_deg {
        let mut components = Vec::new();
        for (plane, curve) in planes {
            let lo = curve.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = curve.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            if let Some(q) = quantity(hi - lo, "deg", "deg", 0.01) {
                components.push(json!({"code": podokin_code(&format!("{plane}-range-of-motion"), &format!("Range of motion over stance, {plane} plane")), "valueQuantity": q}));
            }
            let means = k.outcomes.phase_means_deg.get(joint).and_then(|p| p.get(plane));
            for (phase, v) in means.into_iter().flatten() {
                if let Some(q) = quantity(*v, "deg", "deg", 0.01) {
                    components.push(json!({"code": podokin_code(&format!("{plane}-mean-{phase}"), &format!("Mean angle in phase {phase}, {plane} plane")), "valueQuantity": q}));
                }
            }
        }
        let code = format!("joint-kinematics-{joint}");
        let mut o = b.observation(&ctx.key(&code), podokin_code(&code, &format!("Joint angles over stance, {joint}")), "exam", Some(ctx.effective));
        o["method"] = json!({"text": method});
        o["component"] = json!(components);
        out.push(o);
    }
    out
}

fn prediction_observations(b: &BundleBuilder, ctx: &ObsContext<'_>, s: &SweepResult) -> Vec<Value> {
    let controller = serde_json::to_value(s.controller).ok().and_then(|v| v.as_str().map(String::from)).unwrap_or_default();
    let mut out = Vec::new();
    for ins in &s.insoles {
        let mut components = stiffness_components(ins.bending, ins.torsion);
        for (joint, planes) in ins.differences.as_object().into_iter().flatten() {
            for (plane, phases) in planes.as_object().into_iter().flatten() {
                for (phase, v) in phases.as_object().into_iter().flatten() {
                    let Some(q) = v.as_f64().and_then(|v| quantity(v, "deg", "deg", 0.01)) else { continue };
                    let code = format!("difference-{joint}-{plane}-{phase}");
                    let display = format!("Predicted insole - barefoot, {joint}, {plane} plane, phase {phase}");
                    components.push(json!({"code": podokin_code(&code, &display), "valueQuantity": q}));
                }
            }
        }
        let key = ctx.key(&format!("insole:{}:{}", ins.bending, ins.torsion));
        let mut o = b.observation(&key, podokin_code("insole-prediction", "Predicted effect of an insole"), "exam", Some(ctx.effective));
        o["method"] = json!({"text": format!("podokin {} stance simulation, controller {controller}", env!("CARGO_PKG_VERSION"))});
        o["component"] = json!(components);
        out.push(o);
    }
    out
}

fn stiffness_components(bending: f64, torsion: f64) -> Vec<Value> {
    [("insole-bending-stiffness", "Insole bending stiffness k_B", bending), ("insole-torsional-stiffness", "Insole torsional stiffness k_T", torsion)]
        .iter()
        .filter_map(|(code, display, v)| Some(json!({"code": podokin_code(code, display), "valueQuantity": quantity(*v, "N.m/rad", "N.m/rad", 0.01)?})))
        .collect()
}

fn recommendation_observation(b: &BundleBuilder, r: &Value) -> Option<Value> {
    let stiffness = r.get("stiffness")?;
    let mut components = stiffness_components(stiffness.get("bending")?.as_f64()?, stiffness.get("torsion")?.as_f64()?);
    let verdict = r.get("verdict")?.as_str()?.replace('_', "-");
    components.push(json!({
        "code": podokin_code("recommendation-verdict", "Whether the stiffness meets the target"),
        "valueCodeableConcept": podokin_code(&format!("verdict-{verdict}"), &verdict),
    }));
    let key = format!("recommendation:{}", r.get("job_id").and_then(Value::as_str).unwrap_or("latest"));
    let mut o = b.observation(&key, podokin_code("insole-recommendation", "Recommended insole stiffness"), "exam", None);
    o["component"] = json!(components);
    if let Some(m) = r.get("message").and_then(Value::as_str) {
        o["valueString"] = json!(m);
    }
    Some(o)
}

/// `{coding: [{system: podokin, code, display}], text: display}`.
fn podokin_code(code: &str, display: &str) -> Value {
    json!({"coding": [{"system": CODE_SYSTEM, "code": code, "display": display}], "text": display})
}

fn loinc(code: &str, display: &str) -> Value {
    json!({"coding": [{"system": LOINC, "code": code, "display": display}], "text": display})
}

/// A UCUM Quantity rounded to `step`; None for a non-finite value.
fn quantity(value: f64, unit: &str, ucum: &str, step: f64) -> Option<Value> {
    if !value.is_finite() {
        return None;
    }
    let rounded = (value / step).round() * step;
    let decimals = (-step.log10()).ceil().max(0.0) as usize;
    let v: f64 = format!("{rounded:.decimals$}").parse().ok()?;
    let mut m = Map::new();
    m.insert("value".into(), json!(v));
    m.insert("unit".into(), json!(unit));
    m.insert("system".into(), json!(UCUM));
    m.insert("code".into(), json!(ucum));
    Some(Value::Object(m))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn instants_of_known_days() {
        assert_eq!(instant_of_unix_ms(0), "1970-01-01T00:00:00.000Z");
        // 2000-02-29 (a leap day of a century leap year) 12:34:56.789
        assert_eq!(instant_of_unix_ms(951_827_696_789), "2000-02-29T12:34:56.789Z");
        // 2026-12-24T09:00:00Z, and one ms before 1970
        assert_eq!(instant_of_unix_ms(1_798_102_800_000), "2026-12-24T09:00:00.000Z");
        assert_eq!(instant_of_unix_ms(-1), "1969-12-31T23:59:59.999Z");
    }

    #[test]
    fn uuids_are_stable_and_distinct() {
        let a = resource_uuid("Observation", "t1:arch-index");
        assert_eq!(a, resource_uuid("Observation", "t1:arch-index"));
        assert_ne!(a, resource_uuid("Observation", "t2:arch-index"));
        assert_eq!(a.len(), 36);
        assert_eq!(&a[14..15], "8", "version 8 (custom)");
    }

    #[test]
    fn quantities_round_and_skip_non_finite() {
        assert_eq!(quantity(735.2999, "N", "N", 0.1).unwrap()["value"], json!(735.3));
        assert!(quantity(f64::NAN, "N", "N", 0.1).is_none());
        assert!(quantity(f64::INFINITY, "N", "N", 0.1).is_none());
    }

    #[test]
    fn a_bare_patient_bundle_names_no_person() {
        let p = PatientFacts { id: "p1", external_ref: "REF-1", body_mass_kg: 71.25 };
        let b = patient_bundle(&p, &[], None, 0);
        assert_eq!(b["type"], "collection");
        let patient = &b["entry"][0]["resource"];
        assert_eq!(patient["identifier"][0]["value"], "REF-1");
        for absent in ["name", "birthDate", "gender"] {
            assert!(patient.get(absent).is_none());
        }
        let weight = &b["entry"][1]["resource"];
        assert_eq!(weight["code"]["coding"][0]["code"], "29463-7");
        assert_eq!(weight["valueQuantity"]["value"], json!(71.3));
    }
}
