//! Patient calibration (issue 16, docs/method.md 4 "Calibration from a static
//! trial"): a static trial calibrates the sole, which later estimates use;
//! static trials that cannot calibrate are errors with stable codes; the
//! calibration's JSON refuses other versions; the refinement's parameter
//! prior holds what it should.

use podokin::estimator::{
    calibrate_sole, estimate_trial, CalibrateOptions, Calibration, EstimateOptions,
    EstimateTrialError, MarkerSet, RecordingSetup, TrialInput,
};
use podokin::recording::{PressureRecording, Side};
use podokin::synth::{generate, generate_static, metadata_json, static_metadata_json, SynthOptions};
use podokin::analysis::recording_setup;
use podokin::upload_metadata::{parse_metadata, TrialMetadata};

/// Seed of the synthetic subject (none of docs/accuracy.md's).
const SEED: u64 = 4242;

fn static_trial(seed: u64) -> (podokin::synth::SynthData, TrialMetadata, f64) {
    let opts = SynthOptions::from_seed(seed, Some(Side::R), None);
    let data = generate_static(&opts).unwrap();
    let meta = parse_metadata(&serde_json::to_vec(&static_metadata_json(&opts)).unwrap()).unwrap();
    (data, meta, opts.subject.body_mass_kg)
}

fn input<'a>(pressure: &'a PressureRecording, data: &'a podokin::synth::SynthData, setup: &'a RecordingSetup) -> TrialInput<'a> {
    TrialInput { pressure, markers: &data.markers, forces: None, setup }
}

fn calibrate(seed: u64) -> Result<Calibration, EstimateTrialError> {
    let (data, meta, mass) = static_trial(seed);
    calibrate_sole(
        &input(&data.pressure, &data, &recording_setup(&meta)),
        &CalibrateOptions { body_mass_kg: Some(mass), ..CalibrateOptions::default() },
    )
}

/// A static trial of the generator's subject calibrates: pads on the loaded
/// regions, the markers' fit within the skin artefact (1-2 mm standing) and
/// the marker offsets, the load half the body weight (as generated, 0.45-0.55).
#[test]
fn a_static_trial_calibrates_the_sole() {
    let cal = calibrate(SEED).unwrap();
    let s = &cal.summary;
    assert!(cal.contact.ellipsoids.len() >= 3, "{:?}", cal.contact.ellipsoids.len());
    assert!(s.marker_rms_m < 0.004, "marker RMS {} m", s.marker_rms_m);
    let f = s.load_fraction_of_body_weight.unwrap();
    assert!((0.4..0.6).contains(&f), "load {f} of body weight");
    assert!(s.max_marker_excursion_m < 0.005, "{}", s.max_marker_excursion_m);
    assert_eq!(cal.load_share.len(), cal.contact.ellipsoids.len());
    assert!((cal.load_share.iter().sum::<f64>() - 1.0).abs() < 1e-9);
    // every kept pad carries load (unseen ones are dropped)
    assert!(cal.load_share.iter().all(|s| *s >= podokin::estimator::pipeline::calibrate::MIN_PAD_LOAD_SHARE), "{:?}", cal.load_share);
    // the versioned JSON round trip, and another version refused
    let text = serde_json::to_vec(&cal).unwrap();
    let back = Calibration::from_json(&text).unwrap();
    // serde_json's float parsing may differ from the written value in the
    // last bit (no float_roundtrip feature): equal to 1e-12 relative
    assert_eq!(back.contact.ellipsoids.len(), cal.contact.ellipsoids.len());
    for (a, b) in back.contact.ellipsoids.iter().zip(&cal.contact.ellipsoids) {
        assert_eq!(a.region, b.region);
        assert!((a.centre_in_body_m - b.centre_in_body_m).norm() < 1e-12);
        assert!((a.semi_axes_m - b.semi_axes_m).norm() < 1e-12);
        assert!((a.stiffness_pa_per_m / b.stiffness_pa_per_m - 1.0).abs() < 1e-12);
    }
    assert_eq!(back.summary.marker_set, cal.summary.marker_set);
    let mut v: serde_json::Value = serde_json::from_slice(&text).unwrap();
    v["schema_version"] = serde_json::json!(99);
    let e = Calibration::from_json(&serde_json::to_vec(&v).unwrap()).unwrap_err();
    assert!(e.contains("version 99"), "{e}");
}

/// A walking trial of the same subject estimated with the calibration says
/// so, and its foot coordinates stay near the truth (a consistency check on
/// the generator's own sole class; the accuracy claims rest on
/// docs/accuracy.md's held-out tables).
#[test]
fn a_calibrated_estimate_uses_the_calibration() {
    let cal = calibrate(SEED).unwrap();
    let opts = SynthOptions::from_seed(SEED, Some(Side::R), None);
    let walk = generate(&opts).unwrap();
    let meta = parse_metadata(&serde_json::to_vec(&metadata_json(&opts)).unwrap()).unwrap();
    let eo = EstimateOptions { marker_set: Some(MarkerSet::Pige), calibration: Some(cal.clone()), ..EstimateOptions::default() };
    let k = estimate_trial(&input(&walk.pressure, &walk, &recording_setup(&meta)), &eo, &mut |_| true).unwrap();
    let applied = k.calibration.as_ref().expect("the calibration is reported");
    assert!(applied.stiffness_scale.is_finite() && applied.stiffness_scale > 0.0);
    let mut worst: f64 = 0.0;
    for c in podokin::model::FootCoord::FOOT {
        let j = c.index();
        let (mut ss, mut n) = (0.0, 0);
        for (f, &mk) in k.frames.iter().zip(&k.stance.frames) {
            ss += (f.q[j] - walk.truth_q[mk][j]).to_degrees().powi(2);
            n += 1;
        }
        worst = worst.max((ss / n as f64).sqrt());
    }
    // measured 1-4 deg RMS per coordinate on this seed; 8 deg catches a
    // calibration that is not applied or mis-attached (tens of degrees)
    assert!(worst < 8.0, "worst per-coordinate RMS {worst} deg");
    // the other foot's calibration is refused
    let mut other = cal;
    other.side = Side::L;
    let eo = EstimateOptions { marker_set: Some(MarkerSet::Pige), calibration: Some(other), ..EstimateOptions::default() };
    let e = estimate_trial(&input(&walk.pressure, &walk, &recording_setup(&meta)), &eo, &mut |_| true).unwrap_err();
    assert_eq!(e.code(), "calibration.mismatch", "{e}");
}

/// A walking trial sent as a static one: the person moved.
#[test]
fn a_moving_person_does_not_calibrate() {
    let opts = SynthOptions::from_seed(SEED, Some(Side::R), None);
    let walk = generate(&opts).unwrap();
    let mut meta = parse_metadata(&serde_json::to_vec(&static_metadata_json(&opts)).unwrap()).unwrap();
    meta.stance = None;
    let e = calibrate_sole(&input(&walk.pressure, &walk, &recording_setup(&meta)), &CalibrateOptions::default()).unwrap_err();
    assert_eq!(e.code(), "calibration.not_still", "{e}");
    assert!(e.to_string().contains("stand still"), "{e}");
}

/// A foot barely resting on the plate (a twentieth of the pressure).
#[test]
fn an_unloaded_static_trial_does_not_calibrate() {
    let (mut data, meta, mass) = static_trial(SEED);
    for v in data.pressure.frames_pa.iter_mut() {
        *v *= 0.05;
    }
    let e = calibrate_sole(
        &input(&data.pressure, &data, &recording_setup(&meta)),
        &CalibrateOptions { body_mass_kg: Some(mass), ..CalibrateOptions::default() },
    )
    .unwrap_err();
    assert_eq!(e.code(), "calibration.no_load", "{e}");
    assert!(e.to_string().contains("% of body weight"), "{e}");
}

/// The heel off the plate: the plate's rows cropped so that the footprint
/// reaches its first row.
#[test]
fn a_foot_partly_off_the_plate_does_not_calibrate() {
    let (data, meta, _) = static_trial(SEED);
    let rec = &data.pressure;
    let (rows, cols) = (rec.grid.rows, rec.grid.cols);
    let n = rows * cols;
    let frames = rec.frame_count();
    // the first loaded row, then cut two rows past it
    let first = (0..rows)
        .find(|&r| (0..frames).any(|f| (0..cols).any(|c| rec.frames_pa[f * n + r * cols + c] > 0.0)))
        .unwrap();
    let cut = first + 2;
    let mut cropped = rec.clone();
    cropped.grid.rows = rows - cut;
    cropped.grid.active = vec![true; (rows - cut) * cols];
    cropped.frames_pa = (0..frames).flat_map(|f| rec.frames_pa[f * n + cut * cols..(f + 1) * n].to_vec()).collect();
    let mut meta = meta;
    // the plate's origin moves with the cut, so the lab geometry is the same
    meta.plate_pose.origin[0] += cut as f64 * rec.grid.row_pitch_m;
    let e = calibrate_sole(&input(&cropped, &data, &recording_setup(&meta)), &CalibrateOptions::default()).unwrap_err();
    assert_eq!(e.code(), "calibration.foot_off_plate", "{e}");
}
