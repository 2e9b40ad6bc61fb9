//! Pressure analysis (issue 3, "Pressure analysis" and its "Done means"):
//! closed-form and hand checks first, then identities as properties, then
//! one real recording.
//!
//! Every recording here is built in code; the real-file check reads
//! `FrasP01L.asf` (GallVp/footPress, MIT; see tests/data/README.md) with a
//! tiny reader of its own so it does not depend on the format parsers.

use podokin::pressure::{
    analyse, contact_area_m2, cop_m, normalise_to_stance, stance_frames, total_force_n,
    AnalysisError, AnalysisOptions, AxisDirectionSource, FootType, MaskSource, MedialSource,
    PressureAnalysis, Region, StanceChoice, ToeLineSource, UploadedMask, Zone,
};
use podokin::recording::{PressureFormat, PressureGrid, PressureRecording, SensorPlacement, Side};
use proptest::prelude::*;

fn grid(rows: usize, cols: usize, row_pitch_m: f64, col_pitch_m: f64) -> PressureGrid {
    PressureGrid {
        rows,
        cols,
        row_pitch_m,
        col_pitch_m,
        first_cell: (0, 0),
        active: vec![true; rows * cols],
    }
}

fn peak_only(grid: PressureGrid, peak: Vec<f64>) -> PressureRecording {
    PressureRecording {
        grid,
        times_s: Vec::new(),
        frames_pa: Vec::new(),
        peak_pa: Some(peak),
        placement: SensorPlacement::FloorPlate,
        side: None,
        format: PressureFormat::PodokinJson,
    }
}

fn with_frames(grid: PressureGrid, rate_hz: f64, frames: Vec<Vec<f64>>) -> PressureRecording {
    PressureRecording {
        grid,
        times_s: (0..frames.len()).map(|k| k as f64 / rate_hz).collect(),
        frames_pa: frames.concat(),
        peak_pa: None,
        placement: SensorPlacement::FloorPlate,
        side: None,
        format: PressureFormat::PodokinJson,
    }
}

/// No NaN or infinity anywhere: the analysis reads back from JSON (serde_json
/// writes NaN and infinities as `null`, which no `f64` field accepts), and
/// its `Debug` text (which prints them as `NaN` / `inf`, reaching into
/// optional fields too) holds neither.
fn assert_finite_round_trip(a: &PressureAnalysis) {
    let json = serde_json::to_string(a).expect("serialise");
    if let Err(e) = serde_json::from_str::<PressureAnalysis>(&json) {
        let at = e.column().saturating_sub(200).min(json.len());
        panic!(
            "non-finite number ({e}) near: {}",
            json.get(at..(at + 260).min(json.len())).unwrap_or("")
        );
    }
    let text = format!("{a:?}");
    let bad = text
        .split(|c: char| !c.is_ascii_alphanumeric())
        .find(|t| *t == "NaN" || *t == "inf");
    assert!(bad.is_none(), "non-finite number in the analysis");
}

// ---------------------------------------------------------------- force, COP

/// Total force by hand: 3 x 4 grid, cells 5 mm x 8 mm (A = 4e-5 m^2).
/// Loaded: 100 kPa, 50 kPa, 250 kPa -> sum 400 kPa -> F = 400e3 * 4e-5 = 16 N.
/// An inactive cell holding 1 MPa and a negative value are not counted.
#[test]
fn total_force_is_sum_of_pressure_times_cell_area_by_hand() {
    let mut g = grid(3, 4, 0.005, 0.008);
    let inactive = g.index(0, 3);
    g.active[inactive] = false;
    let mut frame = vec![0.0; 12];
    frame[g.index(0, 0)] = 100e3;
    frame[g.index(1, 2)] = 50e3;
    frame[g.index(2, 3)] = 250e3;
    frame[g.index(0, 3)] = 1e6; // inactive: ignored
    frame[g.index(2, 0)] = -7e3; // negative: a sensor cannot pull, counted as 0
    let rec = with_frames(g, 100.0, vec![vec![0.0; 12], frame]);
    assert_eq!(total_force_n(&rec, 0), 0.0);
    assert!(
        (total_force_n(&rec, 1) - 16.0).abs() < 1e-12,
        "{}",
        total_force_n(&rec, 1)
    );
    // Contact area: 3 loaded active cells x 4e-5 m^2.
    assert!((contact_area_m2(&rec, 1) - 1.2e-4).abs() < 1e-18);
    // A frame past the end: 0 N, no panic.
    assert_eq!(total_force_n(&rec, 2), 0.0);
    assert_eq!(cop_m(&rec, 2), None);
}

/// A load symmetric about cell (2, 2) of a 5 x 5 grid has its COP at that
/// cell's centre: ((2 + 0.5) * 7.62 mm, (2 + 0.5) * 5.08 mm), shifted by the
/// window offset in whole cells.
#[test]
fn cop_of_a_symmetric_load_is_its_centre() {
    let (pr, pc) = (0.00762, 0.00508);
    for first_cell in [(0, 0), (3, 7)] {
        let mut g = grid(5, 5, pr, pc);
        g.first_cell = first_cell;
        let mut f = vec![0.0; 25];
        f[g.index(2, 2)] = 300e3;
        for (r, c) in [(1, 2), (3, 2), (2, 1), (2, 3)] {
            f[g.index(r, c)] = 100e3;
        }
        for (r, c) in [(1, 1), (1, 3), (3, 1), (3, 3)] {
            f[g.index(r, c)] = 50e3;
        }
        let rec = with_frames(g, 100.0, vec![f]);
        let cop = cop_m(&rec, 0).expect("loaded");
        let expected = [
            (first_cell.0 as f64 + 2.5) * pr,
            (first_cell.1 as f64 + 2.5) * pc,
        ];
        assert!(
            (cop[0] - expected[0]).abs() < 1e-15 && (cop[1] - expected[1]).abs() < 1e-15,
            "{cop:?} vs {expected:?}"
        );
    }
    // Symmetric about a cell corner: a 2 x 2 block of equal pressure in
    // rows 1-2, cols 3-4 -> COP at (2 * pr, 4 * pc).
    let g = grid(4, 6, pr, pc);
    let mut f = vec![0.0; 24];
    for (r, c) in [(1, 3), (1, 4), (2, 3), (2, 4)] {
        f[g.index(r, c)] = 80e3;
    }
    let rec = with_frames(g, 100.0, vec![f]);
    let cop = cop_m(&rec, 0).expect("loaded");
    assert!(
        (cop[0] - 2.0 * pr).abs() < 1e-15 && (cop[1] - 4.0 * pc).abs() < 1e-15,
        "{cop:?}"
    );
}

// ---------------------------------------------------------------- stance

/// A 10 x 10 plate (1 cm cells, A = 1e-4 m^2) at 100 Hz: four cells carry
/// `force` N in total.
fn blob_frame(force: f64) -> Vec<f64> {
    let g = grid(10, 10, 0.01, 0.01);
    let mut f = vec![0.0; 100];
    for (r, c) in [(4, 4), (4, 5), (5, 4), (5, 5)] {
        f[g.index(r, c)] = force / (4.0 * 1e-4);
    }
    f
}

/// Steps: frames 0-8 (cut by the start), 15-30, 40-55, 62-69 (cut by the
/// end of a 70-frame recording). Between steps the force is 10 N (below
/// the 20 N threshold), exactly 20 N at frame 35 (not above it).
fn multi_step_recording() -> PressureRecording {
    let force = |k: usize| -> f64 {
        let bump = |start: usize, end: usize| {
            let x = (k - start) as f64 / (end - start) as f64;
            100.0 + 600.0 * (std::f64::consts::PI * x).sin()
        };
        match k {
            0..=8 => 400.0,
            15..=30 => bump(15, 30),
            35 => 20.0,
            40..=55 => bump(40, 55),
            62..=69 => 300.0,
            _ => 10.0,
        }
    };
    with_frames(
        grid(10, 10, 0.01, 0.01),
        100.0,
        (0..70).map(|k| blob_frame(force(k))).collect(),
    )
}

#[test]
fn stance_detection_finds_each_step_and_default_picks_the_first_complete_one() {
    let rec = multi_step_recording();
    let stances = stance_frames(&rec, 20.0);
    let spans: Vec<(usize, usize, bool, bool, bool)> = stances
        .iter()
        .map(|s| {
            (
                s.start_frame,
                s.end_frame,
                s.cut_at_start,
                s.cut_at_end,
                s.complete,
            )
        })
        .collect();
    assert_eq!(
        spans,
        vec![
            (0, 8, true, false, false),
            (15, 30, false, false, true),
            (40, 55, false, false, true),
            (62, 69, false, true, false)
        ]
    );
    assert!((stances[1].start_s - 0.15).abs() < 1e-12 && (stances[1].end_s - 0.30).abs() < 1e-12);
    // Peak of bump(15, 30) at the frames nearest mid-stance, k = 22 and 23.
    let peak = 100.0 + 600.0 * (std::f64::consts::PI * 7.0 / 15.0).sin();
    assert!(
        (stances[1].peak_force_n - peak).abs() < 1e-9,
        "{}",
        stances[1].peak_force_n
    );

    let a = analyse(&rec, &AnalysisOptions::for_side(Side::R)).expect("analysis");
    assert_eq!(a.chosen_stance_index, Some(1));
    let series = a.series.as_ref().expect("frames");
    assert_eq!(series.frames.first(), Some(&15));
    assert_eq!(series.frames.last(), Some(&30));
    assert_eq!(series.percent_stance.first(), Some(&0.0));
    assert_eq!(series.percent_stance.last(), Some(&100.0));
    let n = a.normalised.as_ref().expect("frames");
    assert_eq!(n.force_n.len(), 101);
    assert_eq!(n.force_n[0], series.force_n[0]);
    assert_eq!(n.force_n[100], *series.force_n.last().unwrap());
    // COP of the blob: the centre of the 2 x 2 block, (5 cm, 5 cm).
    for c in n.cop_m.as_ref().expect("loaded throughout") {
        assert!((c[0] - 0.05).abs() < 1e-12 && (c[1] - 0.05).abs() < 1e-12);
    }
    assert_finite_round_trip(&a);

    // Choosing by index and by window; out-of-range index; empty window.
    let mut opts = AnalysisOptions::for_side(Side::R);
    opts.stance = StanceChoice::Index(3);
    let a3 = analyse(&rec, &opts).expect("stance 3");
    assert_eq!(a3.chosen_stance.as_ref().map(|s| s.complete), Some(false));
    assert!(!a3.warnings.is_empty());
    opts.stance = StanceChoice::Index(7);
    assert_eq!(
        analyse(&rec, &opts),
        Err(AnalysisError::StanceIndexOutOfRange { index: 7, found: 4 })
    );
    opts.stance = StanceChoice::Window {
        t0_s: 0.395,
        t1_s: 0.505,
    };
    let aw = analyse(&rec, &opts).expect("window");
    assert_eq!(
        aw.series
            .as_ref()
            .map(|s| (s.frames[0], *s.frames.last().unwrap())),
        Some((40, 50))
    );
    assert_eq!(aw.chosen_stance_index, None);
    opts.stance = StanceChoice::Window {
        t0_s: 5.0,
        t1_s: 6.0,
    };
    assert!(matches!(
        analyse(&rec, &opts),
        Err(AnalysisError::StanceWindowEmpty { .. })
    ));
}

#[test]
fn a_recording_that_never_exceeds_the_threshold_is_no_stance_with_its_peak() {
    let rec = with_frames(
        grid(10, 10, 0.01, 0.01),
        100.0,
        (0..5).map(|k| blob_frame(3.0 * k as f64)).collect(),
    );
    match analyse(&rec, &AnalysisOptions::for_side(Side::L)) {
        Err(AnalysisError::NoStance {
            peak_force_n,
            threshold_n,
        }) => {
            assert!((peak_force_n - 12.0).abs() < 1e-9);
            assert_eq!(threshold_n, 20.0);
        }
        other => panic!("expected NoStance, got {other:?}"),
    }
}

// ---------------------------------------------------------------- normalisation

proptest! {
    #[test]
    fn normalising_a_constant_gives_that_constant(c in -1e6f64..1e6, m in 1usize..300, n in 1usize..250) {
        let out = normalise_to_stance(&vec![c; m], n);
        prop_assert_eq!(out.len(), n);
        prop_assert!(out.iter().all(|&v| v == c));
    }

    #[test]
    fn normalising_keeps_the_endpoints(values in prop::collection::vec(-1e5f64..1e5, 2..200), n in 2usize..250) {
        let out = normalise_to_stance(&values, n);
        prop_assert_eq!(out[0], values[0]);
        prop_assert_eq!(out[n - 1], values[values.len() - 1]);
    }

    #[test]
    fn normalising_a_line_gives_the_line(a in -1e3f64..1e3, b in -1e3f64..1e3, m in 2usize..300, n in 2usize..250) {
        // v_k = a + b k / (m - 1) over stance fraction k / (m - 1): the output
        // at fraction i / (n - 1) must be a + b i / (n - 1).
        let values: Vec<f64> = (0..m).map(|k| a + b * k as f64 / (m - 1) as f64).collect();
        let out = normalise_to_stance(&values, n);
        for (i, v) in out.iter().enumerate() {
            let expected = a + b * i as f64 / (n - 1) as f64;
            prop_assert!((v - expected).abs() <= 1e-9 * (1.0 + a.abs() + b.abs()), "{} vs {}", v, expected);
        }
    }
}

#[test]
fn normalising_edge_cases() {
    assert!(normalise_to_stance(&[], 101).is_empty());
    assert!(normalise_to_stance(&[1.0, 2.0], 0).is_empty());
    assert_eq!(normalise_to_stance(&[4.0], 3), vec![4.0; 3]);
    assert_eq!(normalise_to_stance(&[0.0, 10.0], 3), vec![0.0, 5.0, 10.0]);
}

// ---------------------------------------------------------------- drawn footprint

/// A drawn right footprint on a 40 x 20 grid of 5 mm cells, heel at row 0,
/// symmetric about the line between columns 9 and 10 (so its long axis is
/// exactly along the rows):
///
/// | rows | columns | cells |
/// |---|---|---|
/// | 0-9 heel | 6-13 (8 wide) | 80 |
/// | 10-19 midfoot | `midfoot_cols` (6 wide: 7-12) | 60 |
/// | 20-29 forefoot | 4-15 (12 wide) | 120 |
/// | 30 | gap | 0 |
/// | 31-34 toes | 5-14 (10 wide) | 40 |
fn drawn_foot(midfoot_cols: std::ops::RangeInclusive<usize>) -> (PressureGrid, Vec<bool>) {
    let g = grid(40, 20, 0.005, 0.005);
    let mut loaded = vec![false; 800];
    let mut draw = |rows: std::ops::RangeInclusive<usize>,
                    cols: std::ops::RangeInclusive<usize>| {
        for r in rows {
            for c in cols.clone() {
                loaded[r * 20 + c] = true;
            }
        }
    };
    draw(0..=9, 6..=13);
    draw(10..=19, midfoot_cols);
    draw(20..=29, 4..=15);
    draw(31..=34, 5..=14);
    (g, loaded)
}

/// The toe line lies in front of the metatarsal heads (the widest slice),
/// not at the arch's narrowing behind them. Drawn, 5 mm cells:
/// heel rows 0-11 (cols 6-13), midfoot rows 12-23 (cols 7-12), a 2-wide
/// arch narrowing rows 24-26 (cols 9-10; 58-63 % of the 210 mm length),
/// forefoot rows 27-36 (cols 4-15, 12 wide), a 6-wide narrowing row 37
/// (cols 7-12) with the toes touching it, toes rows 38-41 (cols 5-14).
/// The narrowest slice in the 60-92 % search window is the arch (2 cells),
/// but it lies behind the heads: the toe line is row 37's centre, 0.1875 m.
#[test]
fn toe_line_is_in_front_of_the_metatarsal_heads() {
    let g = grid(50, 20, 0.005, 0.005);
    let mut loaded = vec![false; 1000];
    let mut draw = |rows: std::ops::RangeInclusive<usize>,
                    cols: std::ops::RangeInclusive<usize>| {
        for r in rows {
            for c in cols.clone() {
                loaded[r * 20 + c] = true;
            }
        }
    };
    draw(0..=11, 6..=13);
    draw(12..=23, 7..=12);
    draw(24..=26, 9..=10);
    draw(27..=36, 4..=15);
    draw(37..=37, 7..=12);
    draw(38..=41, 5..=14);
    let peak = loaded
        .iter()
        .map(|&l| if l { 150e3 } else { 0.0 })
        .collect();
    let a = analyse(&peak_only(g, peak), &AnalysisOptions::for_side(Side::R)).expect("analysis");
    assert!((a.footprint.axis.heel_to_toe[0] - 1.0).abs() < 1e-12);
    let b = a.masks.boundaries.as_ref().expect("automatic");
    assert_eq!(b.toe_line_source, ToeLineSource::Gap);
    assert!(
        (b.toe_line_m - 0.1875).abs() < 1e-9,
        "toe line {}",
        b.toe_line_m
    );
}

fn cells_of_zone(a: &PressureAnalysis, loaded: &[bool], zone: Zone) -> Vec<usize> {
    (0..loaded.len())
        .filter(|&i| loaded[i] && a.masks.zones[i] == Some(zone))
        .collect()
}

/// Arch index of the drawn foot, by hand: the toe line falls in the gap
/// row 30; the footprint without toes is rows 0-29 (150 mm), whose thirds
/// are exactly rows 0-9, 10-19, 20-29. AI = 60 / (80 + 60 + 120) = 0.2308
/// (normal). A 2-wide midfoot (cols 9-10) gives 20 / 220 = 0.0909 (high,
/// step 1 of our scale); a 10-wide one (cols 5-14) 100 / 300 = 0.3333
/// (flat, step 6).
#[test]
fn arch_index_of_a_drawn_footprint() {
    for (midfoot, expected, foot_type, step) in [
        (7..=12, 60.0 / 260.0, FootType::Normal, 4),
        (9..=10, 20.0 / 220.0, FootType::HighArch, 1),
        (5..=14, 100.0 / 300.0, FootType::Flat, 6),
    ] {
        let (g, loaded) = drawn_foot(midfoot.clone());
        let peak = loaded
            .iter()
            .map(|&l| if l { 150e3 } else { 0.0 })
            .collect();
        let a =
            analyse(&peak_only(g, peak), &AnalysisOptions::for_side(Side::R)).expect("analysis");
        let b = a.masks.boundaries.as_ref().expect("automatic");
        assert_eq!(b.toe_line_source, ToeLineSource::Gap);
        assert!(
            (b.toe_line_m - 0.1525).abs() < 1e-9,
            "toe line {}",
            b.toe_line_m
        );
        assert!((b.toeless_length_m - 0.150).abs() < 1e-9);
        assert_eq!(
            a.footprint.axis.direction_source,
            AxisDirectionSource::ForefootWiderThanHeel
        );
        assert!(
            (a.footprint.axis.heel_to_toe[0] - 1.0).abs() < 1e-12,
            "{:?}",
            a.footprint.axis.heel_to_toe
        );
        let ai = a.arch.arch_index.expect("arch index");
        assert!(
            (ai - expected).abs() < 1e-12,
            "midfoot {midfoot:?}: {ai} vs {expected}"
        );
        assert_eq!(a.arch.foot_type, Some(foot_type));
        assert_eq!(a.arch.seven_step, Some(step));
        assert!((a.arch.toes_area_m2 - 40.0 * 25e-6).abs() < 1e-15);
        // Foot length and width: 35 rows x 5 mm, 12 columns x 5 mm.
        assert!(
            (a.footprint.length_m - 0.175).abs() < 1e-9
                && (a.footprint.width_m - 0.060).abs() < 1e-9
        );
        // Peak-only: zones have peak pressure and area, no time measures.
        assert!(a.series.is_none() && a.normalised.is_none() && a.stances.is_empty());
        assert!(a
            .zones
            .iter()
            .all(|z| z.contact_time_s.is_none() && z.max_force_n.is_none()));
        assert_finite_round_trip(&a);
    }
}

/// Zones of the drawn right foot by hand (heel_to_toe = +rows, so medial is
/// towards column 0): forefoot columns 4-15, share from the medial border
/// (col - 4) / 11; M1 < 1/3 -> cols 4-7 (40 cells), M2 < 1/2 -> 8-9,
/// M3 < 2/3 -> 10-11, M4 < 5/6 -> 12-13, M5 14-15 (20 each). Heel split at
/// its mean: medial cols 6-9, lateral 10-13 (40 each). Toes 5-14: hallux
/// (col - 5) / 9 < 0.4 -> cols 5-8 (16 cells), toes 2-5 cols 9-14 (24).
/// A left foot mirrors all of it.
#[test]
fn clinical_zones_of_the_drawn_foot_and_the_left_foot_mirror() {
    let (g, loaded) = drawn_foot(7..=12);
    let peak: Vec<f64> = loaded
        .iter()
        .map(|&l| if l { 150e3 } else { 0.0 })
        .collect();
    let right = analyse(
        &peak_only(g.clone(), peak.clone()),
        &AnalysisOptions::for_side(Side::R),
    )
    .expect("R");
    let left = analyse(&peak_only(g, peak), &AnalysisOptions::for_side(Side::L)).expect("L");
    let cols = |a: &PressureAnalysis, z: Zone| {
        let mut c: Vec<usize> = cells_of_zone(a, &loaded, z)
            .iter()
            .map(|i| i % 20)
            .collect();
        c.sort();
        c.dedup();
        c
    };
    let count = |a: &PressureAnalysis, z: Zone| cells_of_zone(a, &loaded, z).len();
    for (zone, r_cols, n) in [
        (Zone::M1, vec![4, 5, 6, 7], 40),
        (Zone::M2, vec![8, 9], 20),
        (Zone::M3, vec![10, 11], 20),
        (Zone::M4, vec![12, 13], 20),
        (Zone::M5, vec![14, 15], 20),
        (Zone::MedialHeel, vec![6, 7, 8, 9], 40),
        (Zone::LateralHeel, vec![10, 11, 12, 13], 40),
        (Zone::Hallux, vec![5, 6, 7, 8], 16),
        (Zone::Toes2To5, vec![9, 10, 11, 12, 13, 14], 24),
        (Zone::Midfoot, vec![7, 8, 9, 10, 11, 12], 60),
    ] {
        assert_eq!(cols(&right, zone), r_cols, "right {zone:?}");
        assert_eq!(count(&right, zone), n, "right {zone:?}");
        let mirrored: Vec<usize> = r_cols.iter().rev().map(|c| 19 - c).collect();
        assert_eq!(cols(&left, zone), mirrored, "left {zone:?}");
        assert_eq!(count(&left, zone), n, "left {zone:?}");
    }
    let [mr, ml] = [
        right.footprint.axis.lateral_to_medial,
        left.footprint.axis.lateral_to_medial,
    ];
    assert!(
        (mr[0] + ml[0]).abs() < 1e-12
            && (mr[1] + ml[1]).abs() < 1e-12
            && (mr[1] + 1.0).abs() < 1e-12
    );
    for z in &right.zones {
        assert_eq!(z.peak_pressure_pa, 150e3);
    }
}

/// Zone measures by hand: the drawn foot loaded at a constant 200 kPa in
/// frames 1-10 of a 12-frame, 100 Hz recording (frames 0 and 11 empty).
/// Stance = frames 1-10. Per zone: peak 200 kPa; contact time 10 frames x
/// 0.01 s = 0.1 s; pressure-time integral 200 kPa x (0.10 - 0.01) s =
/// 18 kPa s; maximum force 200 kPa x 25 mm^2 x cells (M1: 40 cells -> 200 N).
/// Total force 200 kPa x 25e-6 m^2 x 300 cells = 1500 N in every stance frame.
#[test]
fn zone_measures_by_hand() {
    let (g, loaded) = drawn_foot(7..=12);
    let on: Vec<f64> = loaded
        .iter()
        .map(|&l| if l { 200e3 } else { 0.0 })
        .collect();
    let off = vec![0.0; on.len()];
    let mut frames = vec![off.clone()];
    frames.extend(std::iter::repeat_n(on, 10));
    frames.push(off);
    let rec = with_frames(g, 100.0, frames);
    let a = analyse(&rec, &AnalysisOptions::for_side(Side::R)).expect("analysis");
    let s = a.chosen_stance.as_ref().expect("stance");
    assert_eq!((s.start_frame, s.end_frame, s.complete), (1, 10, true));
    for f in &a.series.as_ref().unwrap().force_n {
        assert!((f - 1500.0).abs() < 1e-9);
    }
    for z in &a.zones {
        let cells = cells_of_zone(&a, &loaded, z.zone).len() as f64;
        assert_eq!(z.peak_pressure_pa, 200e3);
        assert!((z.contact_time_s.unwrap() - 0.1).abs() < 1e-12, "{z:?}");
        assert!(
            (z.pressure_time_integral_pa_s.unwrap() - 18e3).abs() < 1e-6,
            "{z:?}"
        );
        assert!(
            (z.max_force_n.unwrap() - 200e3 * 25e-6 * cells).abs() < 1e-9,
            "{z:?}"
        );
        assert!((z.contact_area_m2 - 25e-6 * cells).abs() < 1e-15);
    }
    let m1 = a.zones.iter().find(|z| z.zone == Zone::M1).unwrap();
    assert!((m1.max_force_n.unwrap() - 200.0).abs() < 1e-9);
    assert_finite_round_trip(&a);
}

/// The drawn foot with its midfoot band moved to columns 11-14. On a floor
/// plate (columns to the right of rows seen from above) that is the right
/// foot's lateral side: a right foot agrees, a "left" one is flagged and
/// keeps the data's medial side (towards column 0).
#[test]
fn medial_side_from_the_midfoot_contact() {
    let (g, loaded) = drawn_foot(11..=14);
    let peak: Vec<f64> = loaded
        .iter()
        .map(|&l| if l { 150e3 } else { 0.0 })
        .collect();
    for (side, agrees) in [(Side::R, true), (Side::L, false)] {
        let a = analyse(
            &peak_only(g.clone(), peak.clone()),
            &AnalysisOptions::for_side(side),
        )
        .expect("analysis");
        assert_eq!(a.footprint.axis.medial_source, MedialSource::MidfootContact);
        assert_eq!(a.footprint.axis.medial_agrees_with_side, Some(agrees));
        assert!(
            a.footprint.axis.lateral_to_medial[1] < -0.99,
            "{:?}",
            a.footprint.axis.lateral_to_medial
        );
        assert_eq!(
            a.warnings.iter().any(|w| w.contains("mirrored")),
            !agrees,
            "{:?}",
            a.warnings
        );
    }
}

#[test]
fn an_uploaded_mask_overrides_the_automatic_one() {
    let (g, loaded) = drawn_foot(7..=12);
    let peak: Vec<f64> = loaded
        .iter()
        .map(|&l| if l { 150e3 } else { 0.0 })
        .collect();
    let rec = peak_only(g, peak);
    // Everything loaded is "midfoot": arch index 1.
    let mut opts = AnalysisOptions::for_side(Side::R);
    opts.uploaded_mask = Some(UploadedMask {
        regions: Some(
            loaded
                .iter()
                .map(|&l| l.then_some(Region::Midfoot))
                .collect(),
        ),
        zones: None,
    });
    let a = analyse(&rec, &opts).expect("analysis");
    assert_eq!(a.masks.regions_source, MaskSource::Uploaded);
    assert_eq!(a.masks.zones_source, MaskSource::DerivedFromUploadedRegions);
    assert!(a.masks.boundaries.is_none());
    assert_eq!(a.arch.arch_index, Some(1.0));
    assert_eq!(cells_of_zone(&a, &loaded, Zone::Midfoot).len(), 300);
    // Uploaded zones too.
    opts.uploaded_mask = Some(UploadedMask {
        regions: None,
        zones: Some(loaded.iter().map(|&l| l.then_some(Zone::Hallux)).collect()),
    });
    let a = analyse(&rec, &opts).expect("analysis");
    assert_eq!(a.masks.zones_source, MaskSource::Uploaded);
    assert_eq!(a.masks.regions_source, MaskSource::Automatic);
    assert!((a.zones[Zone::Hallux.index()].contact_area_m2 - 300.0 * 25e-6).abs() < 1e-15);
    // Wrong size.
    opts.uploaded_mask = Some(UploadedMask {
        regions: Some(vec![None; 7]),
        zones: None,
    });
    assert_eq!(
        analyse(&rec, &opts),
        Err(AnalysisError::MaskSizeMismatch {
            what: "region".into(),
            expected: 800,
            found: 7
        })
    );
}

// ---------------------------------------------------------------- ellipses

/// Loaded cells: centres inside an ellipse (semi-axes `a` along `angle`,
/// `b` across) centred at `centre` (m, plate frame).
fn ellipse_peak(g: &PressureGrid, centre: [f64; 2], angle: f64, a: f64, b: f64) -> Vec<f64> {
    let (c, s) = (angle.cos(), angle.sin());
    (0..g.rows * g.cols)
        .map(|i| {
            let x = g.cell_centre_m(i / g.cols, i % g.cols);
            let (dx, dy) = (x[0] - centre[0], x[1] - centre[1]);
            let (u, v) = (dx * c + dy * s, -dx * s + dy * c);
            if (u / a).powi(2) + (v / b).powi(2) <= 1.0 {
                // Pressure varying along the foot, so the peak image is not flat.
                120e3 + 40e3 * u / a
            } else {
                0.0
            }
        })
        .collect()
}

fn ellipse_case() -> impl Strategy<Value = (f64, f64, f64, f64, f64, f64, f64, bool)> {
    (
        0.0045f64..0.0080,
        0.0045f64..0.0080,
        0.0f64..std::f64::consts::TAU,
        0.070f64..0.125,
        0.030f64..0.045,
        -0.02f64..0.02,
        -0.02f64..0.02,
        any::<bool>(),
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// Region masks partition the footprint: every loaded cell is in exactly
    /// one region and one zone, each zone inside its region; the regions
    /// follow each other heel -> midfoot -> forefoot -> toes along the axis;
    /// medial zones lie medial of lateral ones. Foot length and width are
    /// the ellipse's axes within one cell pitch.
    #[test]
    fn masks_partition_rotated_ellipse_footprints((pr, pc, angle, a, b, dx, dy, left) in ellipse_case()) {
        let rows = (0.30 / pr).ceil() as usize;
        let cols = (0.30 / pc).ceil() as usize;
        let g = grid(rows, cols, pr, pc);
        let centre = [0.5 * rows as f64 * pr + dx, 0.5 * cols as f64 * pc + dy];
        let peak = ellipse_peak(&g, centre, angle, a, b);
        let loaded: Vec<bool> = peak.iter().map(|&p| p > 0.0).collect();
        let side = if left { Side::L } else { Side::R };
        let analysis = analyse(&peak_only(g.clone(), peak), &AnalysisOptions::for_side(side)).expect("analysis");
        let fp = &analysis.footprint;
        prop_assert_eq!(fp.cells.len(), loaded.iter().filter(|&&l| l).count());

        let mut along_range = [(f64::INFINITY, f64::NEG_INFINITY); 4];
        for i in (0..loaded.len()).filter(|&i| loaded[i]) {
            let region = analysis.masks.regions[i];
            let zone = analysis.masks.zones[i];
            prop_assert!(region.is_some() && zone.is_some(), "cell {} unlabelled", i);
            let (region, zone) = (region.unwrap(), zone.unwrap());
            prop_assert_eq!(zone.region(), region);
            let u = fp.foot_coords(g.cell_centre_m(i / g.cols, i % g.cols))[0];
            let r = &mut along_range[region as usize];
            *r = (r.0.min(u), r.1.max(u));
        }
        for j in 0..4 {
            for k in j + 1..4 {
                if along_range[j].0.is_finite() && along_range[k].0.is_finite() {
                    prop_assert!(along_range[j].1 < along_range[k].0, "{:?} not behind {:?}: {:?}", Region::ALL[j], Region::ALL[k], along_range);
                }
            }
        }
        prop_assert!(along_range.iter().all(|r| r.0.is_finite()), "a region is empty: {:?}", along_range);

        let across = |z: Zone| -> Vec<f64> {
            (0..loaded.len())
                .filter(|&i| loaded[i] && analysis.masks.zones[i] == Some(z))
                .map(|i| fp.foot_coords(g.cell_centre_m(i / g.cols, i % g.cols))[1])
                .collect()
        };
        let (mh, lh) = (across(Zone::MedialHeel), across(Zone::LateralHeel));
        prop_assert!(mh.iter().cloned().fold(f64::INFINITY, f64::min) > lh.iter().cloned().fold(f64::NEG_INFINITY, f64::max));
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let (m1, m5) = (across(Zone::M1), across(Zone::M5));
        prop_assert!(!m1.is_empty() && !m5.is_empty() && mean(&m1) > mean(&m5));

        let pitch = pr.max(pc);
        prop_assert!((fp.length_m - 2.0 * a).abs() <= pitch, "length {} vs {}", fp.length_m, 2.0 * a);
        prop_assert!((fp.width_m - 2.0 * b).abs() <= pitch, "width {} vs {}", fp.width_m, 2.0 * b);
        // The long axis is the ellipse's (either sense).
        let d = fp.axis.heel_to_toe;
        prop_assert!((d[0] * angle.cos() + d[1] * angle.sin()).abs() > 0.995, "axis {:?} vs angle {}", d, angle);
        assert_finite_round_trip(&analysis);
    }
}

/// Foot length and width of an axis-aligned drawn rectangle are exact, with
/// unequal pitches (7.62 mm along rows, 5.08 mm along columns), both ways round.
#[test]
fn length_and_width_of_a_drawn_rectangle() {
    let (pr, pc) = (0.00762, 0.00508);
    for (rows, cols, long_along_rows) in [(30usize..40, 5usize..17, true), (3..9, 2..50, false)] {
        let g = grid(45, 55, pr, pc);
        let mut peak = vec![0.0; 45 * 55];
        for r in rows.clone() {
            for c in cols.clone() {
                peak[g.index(r, c)] = 90e3;
            }
        }
        let a =
            analyse(&peak_only(g, peak), &AnalysisOptions::for_side(Side::R)).expect("analysis");
        let (lr, lc) = (rows.len() as f64 * pr, cols.len() as f64 * pc);
        let (length, width) = if long_along_rows { (lr, lc) } else { (lc, lr) };
        assert!(
            (a.footprint.length_m - length).abs() < 1e-12,
            "{} vs {length}",
            a.footprint.length_m
        );
        assert!(
            (a.footprint.width_m - width).abs() < 1e-12,
            "{} vs {width}",
            a.footprint.width_m
        );
    }
}

/// An egg-shaped foot whose early stance loads its narrow end: the heel side
/// comes from the early centre of pressure, even against the width rule.
#[test]
fn heel_side_from_early_stance_cop() {
    let g = grid(60, 30, 0.005, 0.005);
    // Ellipse along the rows, centre (15 cm, 7.5 cm), a = 11 cm, b = 4 cm.
    let shape = ellipse_peak(&g, [0.15, 0.075], 0.0, 0.11, 0.04);
    let frames: Vec<Vec<f64>> = (0..30)
        .map(|k| {
            // Load moves from high rows (heel, here) to low rows over stance;
            // frames 0 and 29 empty.
            if k == 0 || k == 29 {
                return vec![0.0; 1800];
            }
            let centre_row = 50.0 - 40.0 * k as f64 / 29.0;
            (0..1800)
                .map(|i| {
                    let r = (i / 30) as f64;
                    if shape[i] > 0.0 && (r - centre_row).abs() < 8.0 {
                        100e3
                    } else {
                        0.0
                    }
                })
                .collect()
        })
        .collect();
    let a = analyse(
        &with_frames(g, 100.0, frames),
        &AnalysisOptions::for_side(Side::L),
    )
    .expect("analysis");
    assert_eq!(
        a.footprint.axis.direction_source,
        AxisDirectionSource::EarlyStanceCop
    );
    assert!(
        a.footprint.axis.heel_to_toe[0] < -0.999,
        "{:?}",
        a.footprint.axis.heel_to_toe
    );
    // The COP moves heel -> toe in foot coordinates.
    let cop = &a.series.as_ref().unwrap().cop_foot_m;
    assert!(cop.first().unwrap().unwrap()[0] < cop.last().unwrap().unwrap()[0]);
}

// ---------------------------------------------------------------- robustness

#[test]
fn in_shoe_recordings_are_analysed_but_flagged_for_the_contact_model() {
    let (g, loaded) = drawn_foot(7..=12);
    let mut rec = peak_only(
        g,
        loaded.iter().map(|&l| if l { 1e5 } else { 0.0 }).collect(),
    );
    rec.placement = SensorPlacement::InShoe;
    rec.side = Some(Side::L);
    let a = analyse(&rec, &AnalysisOptions::for_side(Side::R)).expect("analysis");
    assert!(!a.contact_model_applicable);
    assert!(
        a.warnings.iter().any(|w| w.contains("side")),
        "{:?}",
        a.warnings
    );
}

#[test]
fn degenerate_recordings_are_errors_not_panics() {
    let opts = AnalysisOptions::for_side(Side::R);
    // No frames and no peak image.
    let mut rec = peak_only(grid(4, 4, 0.005, 0.005), vec![0.0; 16]);
    rec.peak_pa = None;
    assert_eq!(analyse(&rec, &opts), Err(AnalysisError::EmptyFootprint));
    // All-zero peak image.
    let rec = peak_only(grid(4, 4, 0.005, 0.005), vec![0.0; 16]);
    assert_eq!(analyse(&rec, &opts), Err(AnalysisError::EmptyFootprint));
    // All-zero frames.
    let rec = with_frames(grid(4, 4, 0.005, 0.005), 100.0, vec![vec![0.0; 16]; 5]);
    assert!(
        matches!(analyse(&rec, &opts), Err(AnalysisError::NoStance { peak_force_n, .. }) if peak_force_n == 0.0)
    );
    // Empty grid, bad pitch.
    assert!(matches!(
        analyse(&peak_only(grid(0, 4, 0.005, 0.005), vec![]), &opts),
        Err(AnalysisError::InvalidGrid { .. })
    ));
    assert!(matches!(
        analyse(&peak_only(grid(2, 2, f64::NAN, 0.005), vec![1e5; 4]), &opts),
        Err(AnalysisError::InvalidGrid { .. })
    ));
    // Frame data of the wrong length.
    let mut rec = with_frames(grid(2, 2, 0.01, 0.01), 100.0, vec![vec![1e6; 4]; 3]);
    rec.frames_pa.pop();
    assert!(matches!(
        analyse(&rec, &opts),
        Err(AnalysisError::InconsistentRecording { .. })
    ));
    assert_eq!(total_force_n(&rec, 2), 0.0);
    // Time going backwards.
    let mut rec = with_frames(grid(2, 2, 0.01, 0.01), 100.0, vec![vec![1e6; 4]; 3]);
    rec.times_s[2] = 0.0;
    assert_eq!(
        analyse(&rec, &opts),
        Err(AnalysisError::InvalidTime { frame: 2 })
    );
    // Threshold NaN.
    let rec = with_frames(grid(2, 2, 0.01, 0.01), 100.0, vec![vec![1e6; 4]; 3]);
    let mut bad = opts.clone();
    bad.force_threshold_n = f64::NAN;
    assert!(matches!(
        analyse(&rec, &bad),
        Err(AnalysisError::InvalidThreshold { .. })
    ));
    // A NaN or absurd pressure is an error naming frame and cell.
    let mut rec = with_frames(grid(2, 2, 0.01, 0.01), 100.0, vec![vec![1e5; 4]; 3]);
    rec.frames_pa[9] = f64::NAN;
    assert!(matches!(
        analyse(&rec, &opts),
        Err(AnalysisError::InvalidPressure {
            frame: Some(2),
            cell: 1,
            ..
        })
    ));
    rec.frames_pa[9] = 1e12;
    assert!(matches!(
        analyse(&rec, &opts),
        Err(AnalysisError::InvalidPressure {
            frame: Some(2),
            cell: 1,
            ..
        })
    ));
    // ... while the helpers only skip it.
    assert!((total_force_n(&rec, 2) - 3.0 * 1e5 * 1e-4).abs() < 1e-9);
    // A window offset putting the plate light-years away.
    let mut g = grid(2, 2, 0.01, 0.01);
    g.first_cell = (usize::MAX, 0);
    assert!(matches!(
        analyse(&peak_only(g, vec![1e5; 4]), &opts),
        Err(AnalysisError::InvalidGrid { .. })
    ));
    // One cell, loaded in one frame: a complete stance of one frame.
    let rec = with_frames(
        grid(1, 1, 0.01, 0.01),
        100.0,
        vec![vec![0.0], vec![5e5], vec![0.0]],
    );
    let a = analyse(&rec, &opts).expect("one cell");
    assert!((a.series.as_ref().unwrap().force_n[0] - 50.0).abs() < 1e-9);
    assert_finite_round_trip(&a);
}

fn value() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(0.0),
        Just(2e5),
        Just(5e4),
        Just(-3.0),
        Just(f64::NAN),
        Just(f64::INFINITY),
        0.0f64..1e6
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    /// Any recording, however malformed: no panic, and a result is NaN-free.
    #[test]
    fn analyse_never_panics(
        rows in 0usize..5, cols in 0usize..5,
        pitch in prop_oneof![Just(0.005), Just(0.0), Just(-0.01), Just(f64::NAN), Just(1e300)],
        n_frames in 0usize..6, extra in -1isize..2,
        values in prop::collection::vec(value(), 0..200),
        active_len_off in 0usize..2, with_peak in any::<bool>(), t_bad in any::<bool>(),
        first_cell in prop_oneof![Just((0usize, 0usize)), Just((usize::MAX, usize::MAX))],
        threshold in prop_oneof![Just(20.0), Just(0.0), Just(-1.0)],
        choice in prop_oneof![Just(StanceChoice::First), Just(StanceChoice::Index(1)), Just(StanceChoice::Window { t0_s: 0.0, t1_s: 0.02 })],
    ) {
        let cells = rows * cols;
        let mut g = grid(rows, cols, pitch, 0.005);
        g.first_cell = first_cell;
        g.active.truncate(cells.saturating_sub(active_len_off));
        let len = ((n_frames * cells) as isize + extra).max(0) as usize;
        let frames_pa: Vec<f64> = (0..len).map(|i| values.get(i % values.len().max(1)).copied().unwrap_or(1e5)).collect();
        let mut times_s: Vec<f64> = (0..n_frames).map(|k| k as f64 * 0.01).collect();
        if t_bad && n_frames > 1 {
            times_s[1] = f64::NAN;
        }
        let rec = PressureRecording {
            grid: g,
            times_s,
            frames_pa,
            peak_pa: with_peak.then(|| (0..cells).map(|i| values.get(i).copied().unwrap_or(3e4)).collect()),
            placement: SensorPlacement::FloorPlate,
            side: Some(Side::L),
            format: PressureFormat::PodokinCsv,
        };
        let mut opts = AnalysisOptions::for_side(Side::R);
        opts.force_threshold_n = threshold;
        opts.stance = choice;
        let _ = stance_frames(&rec, threshold);
        for k in 0..n_frames + 2 {
            prop_assert!(total_force_n(&rec, k).is_finite());
            prop_assert!(contact_area_m2(&rec, k).is_finite());
            let _ = cop_m(&rec, k);
        }
        if let Ok(a) = analyse(&rec, &opts) {
            assert_finite_round_trip(&a);
        }
    }
}

// ---------------------------------------------------------------- real file

/// Tekscan ASCII movie, just enough of it: `ROWS`, `COLS`, `ROW_SPACING`,
/// `COL_SPACING` (mm), `SECONDS_PER_FRAME`, `UNITS KPa`, then `Frame k`
/// blocks of comma-separated rows; `B` is outside the insole; `@@` ends.
fn read_tekscan(text: &str) -> PressureRecording {
    let mut header = std::collections::HashMap::new();
    let mut frames: Vec<Vec<f64>> = Vec::new();
    let mut active: Vec<bool> = Vec::new();
    for line in text.lines().map(str::trim) {
        if line.starts_with("Frame ") {
            frames.push(Vec::new());
        } else if !frames.is_empty() {
            if line.is_empty() || line == "@@" {
                continue;
            }
            let first_frame = frames.len() == 1;
            let frame = frames.last_mut().expect("a frame");
            for v in line.split(',').map(str::trim) {
                let is_b = v == "B";
                frame.push(if is_b {
                    0.0
                } else {
                    v.parse::<f64>().expect("number") * 1e3
                });
                if first_frame {
                    active.push(!is_b);
                }
            }
        } else if let Some((k, v)) = line.split_once(' ') {
            header.insert(k.to_string(), v.trim().to_string());
        }
    }
    let num = |k: &str| {
        header[k]
            .split_whitespace()
            .next()
            .unwrap()
            .parse::<f64>()
            .unwrap()
    };
    assert_eq!(header["UNITS"], "KPa");
    let dt = num("SECONDS_PER_FRAME");
    PressureRecording {
        grid: PressureGrid {
            rows: num("ROWS") as usize,
            cols: num("COLS") as usize,
            row_pitch_m: num("ROW_SPACING") * 1e-3,
            col_pitch_m: num("COL_SPACING") * 1e-3,
            first_cell: (0, 0),
            active,
        },
        times_s: (0..frames.len()).map(|k| k as f64 * dt).collect(),
        frames_pa: frames.concat(),
        peak_pa: None,
        placement: SensorPlacement::InShoe,
        side: Some(Side::L),
        format: PressureFormat::TekscanAsf,
    }
}

/// FrasP01L.asf (60 x 21 cells of 5.08 mm, 205 frames, kPa). Its largest
/// total force is in frame 9 (index 8): the 333 loaded cells there sum to
/// 35 819 kPa (summed outside this code, with a separate Python script over
/// the file's text), so F = 35 819e3 Pa x (5.08e-3 m)^2 = 924.359 N.
/// The force trace (same script, > 20 N) has six stances: frames 0-14 (cut
/// by the start), 29-50, 64-86, 100-121, 136-156, 171-195.
#[test]
fn tekscan_file_total_force_at_its_peak_frame_by_hand() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/tekscan-asf/FrasP01L.asf"
    );
    let Ok(text) = std::fs::read_to_string(path) else {
        eprintln!("skipped: {path} not present");
        return;
    };
    let rec = read_tekscan(&text);
    assert_eq!(
        (rec.grid.rows, rec.grid.cols, rec.frame_count()),
        (60, 21, 205)
    );
    let forces: Vec<f64> = (0..rec.frame_count())
        .map(|k| total_force_n(&rec, k))
        .collect();
    let peak_frame = (0..forces.len())
        .max_by(|&a, &b| forces[a].total_cmp(&forces[b]))
        .unwrap();
    assert_eq!(peak_frame, 8);
    let by_hand = 35_819.0e3 * 0.00508 * 0.00508;
    assert!(
        (forces[8] - by_hand).abs() < 1e-9,
        "{} vs {by_hand}",
        forces[8]
    );

    let spans: Vec<(usize, usize)> = stance_frames(&rec, 20.0)
        .iter()
        .map(|s| (s.start_frame, s.end_frame))
        .collect();
    assert_eq!(
        spans,
        vec![
            (0, 14),
            (29, 50),
            (64, 86),
            (100, 121),
            (136, 156),
            (171, 195)
        ]
    );
    // The lateral zone M5 lies at lower columns than M1 for this left foot.
    let a = analyse(&rec, &AnalysisOptions::for_side(Side::L)).expect("analysis");
    let mean_col = |z: Zone| {
        let cells: Vec<usize> = (0..rec.grid.cell_count())
            .filter(|&i| a.masks.zones[i] == Some(z))
            .collect();
        cells
            .iter()
            .map(|i| (i % rec.grid.cols) as f64)
            .sum::<f64>()
            / cells.len() as f64
    };
    assert!(mean_col(Zone::M5) < mean_col(Zone::M1));
    assert_eq!(a.chosen_stance_index, Some(1));
    assert!(!a.contact_model_applicable);
    // Heel at the high rows (heel strike), the midfoot contact at low
    // columns: lateral there, so medial points to high columns, as the
    // in-shoe top-view convention expects for a left foot.
    assert_eq!(
        a.footprint.axis.direction_source,
        AxisDirectionSource::EarlyStanceCop
    );
    assert!(a.footprint.axis.heel_to_toe[0] < -0.99);
    assert_eq!(a.footprint.axis.medial_source, MedialSource::MidfootContact);
    assert_eq!(a.footprint.axis.medial_agrees_with_side, Some(true));
    assert!(a.footprint.axis.lateral_to_medial[1] > 0.99);
    // An insole footprint is about a foot long: 0.2-0.3 m, 0.07-0.11 m wide.
    assert!(
        (0.20..0.30).contains(&a.footprint.length_m),
        "{}",
        a.footprint.length_m
    );
    assert!(
        (0.06..0.11).contains(&a.footprint.width_m),
        "{}",
        a.footprint.width_m
    );
    eprintln!(
        "FrasP01L: length {:.3} m, width {:.3} m, axis {:?} ({:?}), AI {:?}, toe line {:?}",
        a.footprint.length_m,
        a.footprint.width_m,
        a.footprint.axis.heel_to_toe,
        a.footprint.axis.direction_source,
        a.arch.arch_index,
        a.masks
            .boundaries
            .as_ref()
            .map(|b| (b.toe_line_m, b.toe_line_source))
    );
    assert_finite_round_trip(&a);
}

/// The right insole of the same walk: the midfoot contact at high columns
/// (lateral for a right foot in the top-view layout) agrees with its side.
#[test]
fn tekscan_right_insole_medial_side() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/tekscan-asf/FrasP01R.asf"
    );
    let Ok(text) = std::fs::read_to_string(path) else {
        eprintln!("skipped: {path} not present");
        return;
    };
    let mut rec = read_tekscan(&text);
    rec.side = Some(Side::R);
    let a = analyse(&rec, &AnalysisOptions::for_side(Side::R)).expect("analysis");
    assert_eq!(a.footprint.axis.medial_source, MedialSource::MidfootContact);
    assert_eq!(a.footprint.axis.medial_agrees_with_side, Some(true));
    assert!(
        a.footprint.axis.lateral_to_medial[1] < -0.99,
        "{:?}",
        a.footprint.axis.lateral_to_medial
    );
    assert!(a.warnings.is_empty(), "{:?}", a.warnings);
    assert_finite_round_trip(&a);
}
