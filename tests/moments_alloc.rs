//! The per-frame loop of `joint_moments` does not allocate: the number of
//! allocations of a call is the same for 21 and 401 frames (only the
//! outputs, sized once, and the per-moment curves). Counting global
//! allocator, thread-local counter, one test in this file.


use podokin::model;
use podokin::moments::{joint_moments, MomentOptions, PressureInput};
use podokin::pressure::{MaskSource, Region, RegionMasks};
use podokin::recording::{
    ForcePlateSeries, ForceRecording, PressureFormat, PressureGrid, PressureRecording,
    SensorPlacement,
};
use podokin::upload_metadata::PlatePose;

#[path = "support/alloc.rs"]
mod counting_alloc;
use counting_alloc::allocations;

/// Allocations of one `joint_moments` call on a static trial of `frames`
/// frames: heel and forefoot loaded, 800 N vertical GRF.
fn count(frames: usize) -> usize {
    let (rows, cols) = (30, 10);
    let n = rows * cols;
    let grid = PressureGrid {
        rows,
        cols,
        row_pitch_m: 0.01,
        col_pitch_m: 0.01,
        first_cell: (0, 0),
        active: vec![true; n],
    };
    let mut frame = vec![0.0; n];
    frame[4 * cols + 4] = 1e5;
    frame[18 * cols + 5] = 2e5;
    let dt = 0.005;
    let times: Vec<f64> = (0..frames).map(|k| k as f64 * dt).collect();
    let rec = PressureRecording {
        grid,
        times_s: times.clone(),
        frames_pa: frame.iter().cycle().take(n * frames).copied().collect(),
        peak_pa: None,
        placement: SensorPlacement::FloorPlate,
        side: None,
        format: PressureFormat::PodokinJson,
    };
    let masks = RegionMasks {
        regions: (0..n)
            .map(|i| {
                Some(if i / cols < 10 {
                    Region::Calcaneus
                } else {
                    Region::Forefoot
                })
            })
            .collect(),
        zones: vec![None; n],
        regions_source: MaskSource::Uploaded,
        zones_source: MaskSource::Uploaded,
        boundaries: None,
    };
    let grf = ForceRecording {
        rate_hz: 1.0 / dt,
        times_s: times.clone(),
        plates: vec![ForcePlateSeries {
            force_n: vec![[0.0, 800.0, 0.0]; frames],
            cop_m: vec![Some([0.0; 3]); frames],
            free_moment_nm: vec![0.5; frames],
        }],
    };
    let model = model::builtin();
    let q = vec![model.default_coordinates(); frames];
    let pose = PlatePose {
        origin: [-0.1, 0.0, -0.05],
        ..PlatePose::default()
    };
    let p = PressureInput {
        recording: &rec,
        masks: &masks,
        plate_pose: pose,
        pressure_start_s: 0.0,
    };
    let opts = MomentOptions::default();
    let before = allocations();
    let m = joint_moments(&model, &q, &times, &grf, &p, 70.0, &opts).unwrap();
    let used = allocations() - before;
    assert!(m.stance.is_some());
    drop(m);
    used
}

#[test]
fn allocations_do_not_grow_with_the_frame_count() {
    let (short, long) = (count(21), count(401));
    println!("allocations: {short} for 21 frames, {long} for 401 frames");
    assert_eq!(short, long);
}
