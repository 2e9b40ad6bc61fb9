//! Unit tests of the static standing trial ([`super::generate_static`]);
//! the cohort writer's `static/` directory is tested in `crate::trial_folder`.

use std::sync::OnceLock;

use nalgebra::UnitQuaternion;

use super::*;
use crate::model::KinematicsWorkspace;

/// The subjects the properties are checked on: both sides, both foot types.
const CASES: [(u64, Side, FootType); 4] = [
    (5, Side::R, FootType::Normal),
    (11, Side::L, FootType::Flat),
    (23, Side::R, FootType::Flat),
    (42, Side::L, FootType::Normal),
];

/// The static trials of [`CASES`], each with its sway-free twin (the same
/// draws with every sway amplitude 0: the standing pose itself).
fn cases() -> &'static Vec<(SynthData, SynthData)> {
    static C: OnceLock<Vec<(SynthData, SynthData)>> = OnceLock::new();
    C.get_or_init(|| {
        CASES
            .iter()
            .map(|&(seed, side, foot)| {
                let opts = SynthOptions::from_seed(seed, Some(side), Some(foot));
                let still = StaticOptions {
                    force_sway: 0.0,
                    ankle_sway_deg: 0.0,
                    subtalar_sway_deg: 0.0,
                    pitch_sway_deg: 0.0,
                    ..StaticOptions::default()
                };
                (
                    generate_static(&opts).unwrap(),
                    generate_static_with(&opts, &still).unwrap(),
                )
            })
            .collect()
    })
}

fn frame(d: &SynthData, k: usize) -> &[f64] {
    let n = d.pressure.grid.rows * d.pressure.grid.cols;
    &d.pressure.frames_pa[k * n..(k + 1) * n]
}

#[test]
fn static_trial_has_the_files_rates_and_length_asked_for() {
    for (d, _) in cases() {
        assert_eq!(d.markers.names.len(), 16);
        assert_eq!(d.markers.rate_hz, 200.0);
        assert_eq!(d.markers.times_s.len(), 301);
        assert_eq!(d.truth_q.len(), 301);
        assert!((d.markers.times_s.last().unwrap() - 1.5).abs() < 1e-12);
        assert_eq!(d.pressure.times_s.len(), 376, "250 Hz over 1.5 s");
        assert!(
            d.markers.positions_m.iter().all(|p| p.is_some()),
            "every marker in every frame"
        );
        let st = d.truth.standing.as_ref().unwrap();
        assert!((0.45..=0.55).contains(&st.load_bw), "{}", st.load_bw);
        assert_eq!(d.truth.options.noise.artefact_mm, [1.0, 2.0]);
        for a in &d.truth.artefacts {
            assert!(
                (0.001..=0.002).contains(&a.amplitude_m),
                "{}",
                a.amplitude_m
            );
        }
        assert!(
            d.grf
                .iter()
                .all(|g| g.force_n[0] == 0.0 && g.force_n[2] == 0.0),
            "no shear"
        );
    }
}

#[test]
fn vertical_force_is_0_4_to_0_6_body_weight_in_every_frame() {
    for (d, _) in cases() {
        let g = &d.pressure.grid;
        let area = g.row_pitch_m * g.col_pitch_m;
        let bw = d.truth.body_weight_n;
        let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
        for k in 0..d.pressure.times_s.len() {
            let f = frame(d, k).iter().sum::<f64>() * area / bw;
            lo = lo.min(f);
            hi = hi.max(f);
        }
        eprintln!(
            "{:?} {:?}: pressure force {lo:.3}-{hi:.3} BW, load {:.3} BW",
            d.truth.options.subject.side,
            d.truth.options.subject.foot,
            d.truth.standing.as_ref().unwrap().load_bw
        );
        assert!(lo >= 0.4 && hi <= 0.6, "{lo} - {hi} BW");
        // The sole's own force (GRF) sways a few percent, never more than asked.
        let load = d.truth.standing.as_ref().unwrap().load_bw;
        for s in &d.grf {
            let r = s.force_n[1] / bw / load - 1.0;
            assert!(r.abs() <= 0.04 + 1e-6, "{r}");
        }
        let (gl, gh) = d.grf.iter().fold((f64::INFINITY, 0.0f64), |(l, h), s| {
            (l.min(s.force_n[1]), h.max(s.force_n[1]))
        });
        assert!(gh - gl > 0.01 * gh, "the force sways ({gl} - {gh} N)");
    }
}

#[test]
fn foot_markers_move_less_than_5_mm() {
    let model = crate::model::try_builtin().unwrap();
    let shank = model.body_id("shank").unwrap();
    for (d, _) in cases() {
        let n = d.markers.names.len();
        let frames = d.markers.times_s.len();
        let mut worst = 0.0f64;
        for (m, mk) in model.markers().iter().enumerate() {
            if mk.body == shank {
                continue;
            }
            let pts: Vec<[f64; 3]> = (0..frames)
                .map(|k| d.markers.positions_m[k * n + m].unwrap())
                .collect();
            let mut mean = [0.0; 3];
            for p in &pts {
                for i in 0..3 {
                    mean[i] += p[i] / frames as f64;
                }
            }
            for p in &pts {
                let e = ((p[0] - mean[0]).powi(2)
                    + (p[1] - mean[1]).powi(2)
                    + (p[2] - mean[2]).powi(2))
                .sqrt();
                worst = worst.max(e);
            }
            // Noise free: the foot itself barely moves (pitch sway, sinking).
            let c: Vec<[f64; 3]> = (0..frames)
                .map(|k| d.clean_markers.positions_m[k * n + m].unwrap())
                .collect();
            for p in &c {
                let e = ((p[0] - c[0][0]).powi(2)
                    + (p[1] - c[0][1]).powi(2)
                    + (p[2] - c[0][2]).powi(2))
                .sqrt();
                assert!(e < 1.5e-3, "{} moves {e} m noise free", mk.name);
            }
        }
        eprintln!(
            "foot markers: largest distance from their mean {:.2} mm",
            worst * 1e3
        );
        assert!(worst < 5e-3, "{worst} m");
    }
}

#[test]
fn every_loaded_cell_lies_at_least_one_cell_inside_the_edge() {
    for (d, _) in cases() {
        let g = &d.pressure.grid;
        let mut bbox = [usize::MAX, 0, usize::MAX, 0];
        for k in 0..d.pressure.times_s.len() {
            for (i, &p) in frame(d, k).iter().enumerate() {
                if p > 0.0 {
                    let (r, c) = (i / g.cols, i % g.cols);
                    bbox = [
                        bbox[0].min(r),
                        bbox[1].max(r),
                        bbox[2].min(c),
                        bbox[3].max(c),
                    ];
                }
            }
        }
        eprintln!(
            "loaded rows {}-{}, columns {}-{} of {} x {}",
            bbox[0], bbox[1], bbox[2], bbox[3], g.rows, g.cols
        );
        assert!(
            bbox[0] >= 1 && bbox[1] + 2 <= g.rows && bbox[2] >= 1 && bbox[3] + 2 <= g.cols,
            "{bbox:?}"
        );
    }
}

#[test]
fn a_plate_too_small_for_the_footprint_is_an_error() {
    let mut opts = SynthOptions::from_seed(5, Some(Side::R), Some(FootType::Normal));
    opts.grid = [46, 44]; // 0.351 x 0.224 m: valid, but the plate's edge cuts the foot
    match generate_static(&opts) {
        Err(SynthError::InvalidOption { what, .. }) => assert_eq!(what, "grid"),
        Ok(_) => {} // it may fit; then the footprint was checked to lie inside
        Err(e) => panic!("{e}"),
    }
    opts.grid = [40, 44];
    assert!(generate_static(&opts).is_err());
    let bad = StaticOptions {
        load_bw: [0.6, 0.5],
        ..StaticOptions::default()
    };
    assert!(generate_static_with(&SynthOptions::from_seed(5, None, None), &bad).is_err());
}

#[test]
fn truth_q_is_the_standing_pose_within_1_deg() {
    let model = crate::model::try_builtin().unwrap();
    for (d, still) in cases() {
        let subject = &d.truth.options.subject;
        let side_model = if subject.side == Side::L {
            model.mirrored()
        } else {
            model.clone()
        };
        let shank = side_model.body_id("shank").unwrap();
        let mut ws = KinematicsWorkspace::new(&side_model);
        let reference = still.truth_q[0];
        // The still twin is the standing pose: constant, its foot coordinates
        // the subject's offsets (the MTP flexion only raised, to keep the toes down).
        for q in &still.truth_q {
            for i in 0..14 {
                assert!(
                    (q[i] - reference[i]).abs() < 1e-4,
                    "still twin moves on coordinate {i}"
                );
            }
        }
        for (i, &o) in subject.coordinate_offsets_deg.iter().enumerate() {
            let v = reference[6 + i].to_degrees();
            if i == 6 {
                assert!(v >= o - 1e-9, "MTP {v} below the offset {o}");
                eprintln!("MTP flexion {v:.2} deg for an offset {o:.2} deg");
            } else {
                assert!((v - o).abs() < 1e-9, "coordinate {i}: {v} vs {o}");
            }
        }
        // Upright-ish shank.
        assert!(
            reference[0].to_degrees().abs() < 10.0 && reference[1].to_degrees().abs() < 10.0,
            "{:?}",
            &reference[..3]
        );
        ws.update(&side_model, &reference).unwrap();
        let r0 = ws.body_to_world(shank).unwrap().rotation;
        let (mut worst_rot, mut worst_tilt, mut worst_tr) = (0.0f64, 0.0f64, 0.0f64);
        for q in &d.truth_q {
            for i in (0..3).chain(6..14) {
                worst_rot = worst_rot.max((q[i] - reference[i]).abs().to_degrees());
            }
            for i in 3..6 {
                worst_tr = worst_tr.max((q[i] - reference[i]).abs());
            }
            ws.update(&side_model, q).unwrap();
            let r: UnitQuaternion<f64> = ws.body_to_world(shank).unwrap().rotation;
            worst_tilt = worst_tilt.max(r0.angle_to(&r).to_degrees());
        }
        eprintln!("largest deviation from the standing pose: {worst_rot:.2} deg, shank {worst_tilt:.2} deg, {:.2} mm", worst_tr * 1e3);
        assert!(
            worst_rot < 1.0 && worst_tilt < 1.0,
            "{worst_rot} {worst_tilt}"
        );
        assert!(worst_tr < 5e-3, "{worst_tr}");
    }
}

#[test]
fn heel_midfoot_and_forefoot_are_loaded() {
    for (d, _) in cases() {
        let g = &d.pressure.grid;
        let p = &d.truth.gait;
        let prog = p.foot_progression_deg.to_radians();
        let lateral = if d.truth.options.subject.side == Side::L {
            -1.0
        } else {
            1.0
        };
        let (ax, az) = (prog.cos(), lateral * prog.sin());
        // Distance along the foot from the heel pad's centre, m: heel, midfoot, forefoot.
        let regions = [(-1.0, 0.04), (0.05, 0.10), (0.11, 0.17)];
        let mut worst = [f64::INFINITY; 3];
        for k in 0..d.pressure.times_s.len() {
            let mut cells = [0usize; 3];
            let mut sums = [0.0; 3];
            let fr = frame(d, k);
            let total: f64 = fr.iter().sum();
            for (i, &v) in fr.iter().enumerate() {
                if v <= 0.0 {
                    continue;
                }
                let x = ((i / g.cols) as f64 + 0.5) * g.row_pitch_m;
                let z = ((i % g.cols) as f64 + 0.5) * g.col_pitch_m;
                let along = (x - p.heel_x_m) * ax + (z - p.foot_z_m) * az;
                for (j, &(lo, hi)) in regions.iter().enumerate() {
                    if along >= lo && along < hi {
                        cells[j] += 1;
                        sums[j] += v;
                    }
                }
            }
            for j in 0..3 {
                let share = if cells[j] >= 2 { sums[j] / total } else { 0.0 };
                worst[j] = worst[j].min(share);
            }
        }
        let foot = d.truth.options.subject.foot;
        eprintln!("{foot:?}: smallest share of the force per frame: heel {:.3}, midfoot {:.3}, forefoot {:.3}", worst[0], worst[1], worst[2]);
        assert!(worst[0] > 0.2 && worst[2] > 0.1, "{worst:?}");
        if foot == FootType::Flat {
            assert!(worst[1] > 0.02, "{worst:?}");
        } else {
            assert!(worst[1] > 0.0, "{worst:?}");
        }
    }
}

