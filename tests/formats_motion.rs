//! Marker and force formats (issue 3): TRC, C3D, OpenSim .mot/.sto.
//!
//! Real files from tests/data (credits in its README): `trc/walk.trc`
//! and `c3d/Gait.c3d` (BMClab/BMC, CC-BY-4.0), `c3d/Eb015pi.c3d` (c3d.org
//! Sample01 via kineticstoolkit, Apache-2.0), `multisegment-running/*`
//! (HannahRice/Multi-segment-foot, MIT). Expected values are read from the
//! files' own text (TRC, MOT) or decoded by hand from their bytes (C3D).

use podokin::formats::{
    self, c3d, mot, read_forces, read_markers, read_mot, write_mot, write_trc, Location, MotTable,
    ParseError, TrcUnits,
};
use podokin::recording::MarkerTrajectories;
use proptest::prelude::*;

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data");

fn read(rel: &str) -> Vec<u8> {
    std::fs::read(format!("{DATA}/{rel}")).unwrap()
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

fn assert_point(p: Option<[f64; 3]>, want: [f64; 3], tol: f64) {
    let p = p.expect("expected a position, found a gap");
    for k in 0..3 {
        assert!(close(p[k], want[k], tol), "{p:?} vs {want:?}");
    }
}

// ---------------------------------------------------------------- TRC

#[test]
fn walk_trc_trusts_the_label_row_and_keeps_gaps() {
    let up = read_markers(&read("trc/walk.trc"), None).unwrap();
    let m = &up.trajectories;
    // Header line 3: DataRate 150.00, NumFrames 184, NumMarkers 28, mm.
    assert_eq!(m.rate_hz, 150.0);
    assert_eq!(m.frame_count(), 184);
    // Label row: 55 names (the header says 28).
    assert_eq!(m.names.len(), 55);
    assert!(
        up.warnings.iter().any(|w| w.contains("NumMarkers is 28")),
        "{:?}",
        up.warnings
    );
    assert_eq!(&m.names[..3], ["R.ASIS", "L.ASIS", "R.PSIS"]);
    assert_eq!(m.names[27], "L.MT2");
    // "V_R.TT" is labelled twice (fields 101 and 122): the second is V_R.TT_2.
    assert_eq!(m.names[33], "V_R.TT");
    assert_eq!(m.names[40], "V_R.TT_2");
    // Line 7 (frame 1, time 0.000): R.ASIS 516.54236 966.88000 -306.10416 mm.
    assert_eq!(m.times_s[0], 0.0);
    assert_point(m.position(0, 0), [0.51654236, 0.966880, -0.30610416], 1e-12);
    // Line 190 (frame 184, time 1.220): R.ASIS 1916.91516 958.57813 -294.85443.
    assert_eq!(m.times_s[183], 1.22);
    assert_point(
        m.position(183, 0),
        [1.91691516, 0.95857813, -0.29485443],
        1e-12,
    );
    // Markers 29..55 have empty fields in every row: gaps, never zeros.
    let v = m.marker_index("V_Mid_ASIS").unwrap();
    assert_eq!(v, 28);
    assert!((0..184).all(|k| m.position(k, v).is_none()));
    assert!((0..184).all(|k| m.position(k, 27).is_some()));
    // Stored bytes: only the source path on line 1 changed.
    let original = read("trc/walk.trc");
    assert!(!String::from_utf8_lossy(&up.stored_bytes).contains("Cortex8"));
    assert!(String::from_utf8_lossy(&original).contains("Cortex8"));
    assert!(up
        .stored_bytes
        .ends_with(&original[original.len() - 2000..]));
    let again = read_markers(&up.stored_bytes, None).unwrap();
    assert_eq!(again.trajectories, up.trajectories);
}

#[test]
fn running_trcs_parse_with_facts_from_their_text() {
    // (file, frames, first PPTR row in mm from line 7)
    let cases = [
        (
            "multisegment-running/S46_trial02.trc",
            80,
            [1083.60950, -7.80449, -896.62378],
        ),
        (
            "multisegment-running/S46_trial05.trc",
            79,
            [1083.87061, -7.77941, -896.28992],
        ),
    ];
    for (file, frames, pptr) in cases {
        let up = read_markers(&read(file), None).unwrap();
        let m = &up.trajectories;
        assert_eq!(m.rate_hz, 185.0, "{file}");
        assert_eq!(m.frame_count(), frames, "{file}");
        assert_eq!(m.names.len(), 41, "{file}");
        assert!(up.warnings.is_empty(), "{file}: {:?}", up.warnings);
        for name in ["PPTR", "RLM", "RMH2", "RD1", "RPC", "RDC", "RS1", "RLKN"] {
            assert!(m.marker_index(name).is_some(), "{file}: {name}");
        }
        assert_eq!(m.marker_index("RLM"), Some(25));
        assert_point(m.position(0, 0), pptr.map(|v| v / 1000.0), 1e-12);
        assert!(
            m.positions_m.iter().all(Option::is_some),
            "{file}: no gaps in this export"
        );
    }
}

const RATE0_TRC: &str = "PathFileType\t4\t(X/Y/Z)\tC:\\data\\Jane Doe\\static.trc\r\n\
DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\r\n\
0\t0\t3\t2\tm\t200\t1\t3\r\n\
Frame#\tTime\tHEEL\t\t\tTOE\t\t\r\n\
\t\tX1\tY1\tZ1\tX2\tY2\tZ2\r\n\
\r\n\
1\t0.000\t0.1\t0.02\t-0.03\t0.3\t0.01\t0.0\r\n\
2\t0.005\t\t\t\t0.31\t0.01\t0.0\r\n\
3\t0.010\t0.12\t0.02\t-0.03\t0.32\t0.01\t0.0\r\n";

#[test]
fn datarate_zero_uses_origdatarate_and_metres_stay_metres() {
    let up = read_markers(RATE0_TRC.as_bytes(), None).unwrap();
    let m = &up.trajectories;
    assert_eq!(m.rate_hz, 200.0);
    assert!(up.warnings.iter().any(|w| w.contains("OrigDataRate")));
    assert_eq!(m.names, ["HEEL", "TOE"]);
    assert_eq!(m.times_s, [0.0, 0.005, 0.010]);
    assert_eq!(m.position(0, 0), Some([0.1, 0.02, -0.03]));
    assert_eq!(m.position(1, 0), None);
    assert_eq!(m.position(1, 1), Some([0.31, 0.01, 0.0]));
    assert!(!String::from_utf8_lossy(&up.stored_bytes).contains("Jane"));
    assert!(String::from_utf8_lossy(&up.stored_bytes)
        .starts_with("PathFileType\t4\t(X/Y/Z)\tpodokin.trc\r\n"));
}

#[test]
fn declared_units_apply_only_without_file_units() {
    let no_units = RATE0_TRC.replace("\t3\t2\tm\t200", "\t3\t2\t\t200");
    let mm = read_markers(no_units.as_bytes(), Some("mm")).unwrap();
    assert_eq!(
        mm.trajectories.position(0, 0),
        Some([0.1 / 1000.0, 0.02 / 1000.0, -0.03 / 1000.0])
    );
    let e = read_markers(no_units.as_bytes(), None).unwrap_err();
    assert_eq!(e.location, Location::Line(3));
    // The file's own units win over declared ones.
    let m = read_markers(RATE0_TRC.as_bytes(), Some("mm")).unwrap();
    assert_eq!(m.trajectories.position(0, 0), Some([0.1, 0.02, -0.03]));
}

fn sample_trajectories() -> MarkerTrajectories {
    let names = vec!["PiGe".to_string(), "CCrD".to_string(), "LM".to_string()];
    let frames = 5;
    let mut positions_m = Vec::new();
    let mut times_s = Vec::new();
    for k in 0..frames {
        times_s.push(k as f64 / 120.0);
        for j in 0..names.len() {
            if k == 2 && j == 1 {
                positions_m.push(None);
            } else {
                positions_m.push(Some([
                    0.1 * k as f64 + 0.0123456789,
                    -0.25 + j as f64 * 1e-3,
                    1.0 / 3.0,
                ]));
            }
        }
    }
    MarkerTrajectories {
        names,
        rate_hz: 120.0,
        times_s,
        positions_m,
    }
}

#[test]
fn trc_round_trip_in_metres_is_exact_and_in_mm_within_rounding() {
    let m = sample_trajectories();
    let mut out = Vec::new();
    write_trc(&m, TrcUnits::M, &mut out);
    let back = read_markers(&out, None).unwrap();
    assert_eq!(back.trajectories, m);
    assert!(back.warnings.is_empty());

    // mm: x 1000 then / 1000 can differ in the last bit (relative 2.2e-16).
    let mut out = Vec::new();
    write_trc(&m, TrcUnits::Mm, &mut out);
    let back = read_markers(&out, None).unwrap().trajectories;
    assert_eq!(back.names, m.names);
    assert_eq!(back.times_s, m.times_s);
    for (a, b) in back.positions_m.iter().zip(&m.positions_m) {
        match (a, b) {
            (Some(a), Some(b)) => (0..3).for_each(|k| assert!(close(a[k], b[k], 1e-15))),
            (None, None) => {}
            _ => panic!("gap moved: {a:?} vs {b:?}"),
        }
    }
}

#[test]
fn trc_round_trip_of_a_real_file() {
    let m = read_markers(&read("multisegment-running/S46_trial02.trc"), None)
        .unwrap()
        .trajectories;
    let mut out = Vec::new();
    write_trc(&m, TrcUnits::M, &mut out);
    assert_eq!(read_markers(&out, None).unwrap().trajectories, m);
}

/// Asserts the error is at a line within the file (or 1 past its end).
fn assert_line_error<T>(r: Result<T, ParseError>, text: &[u8], what: &str) {
    let e = r.map(|_| ()).expect_err(what);
    let lines = text.split(|&b| b == b'\n').count();
    match e.location {
        Location::Line(n) => assert!(n >= 1 && n <= lines + 1, "{what}: line {n} of {lines}"),
        ref other => panic!("{what}: expected a line, got {other:?} ({e})"),
    }
    assert!(
        e.message.starts_with("expected") || e.message.contains("expected"),
        "{what}: {e}"
    );
}

fn replace_line(text: &str, line: usize, new: &str) -> String {
    let mut v: Vec<&str> = text.split('\n').collect();
    v[line - 1] = new;
    v.join("\n")
}

fn delete_line(text: &str, line: usize) -> String {
    let mut v: Vec<&str> = text.split('\n').collect();
    v.remove(line - 1);
    v.join("\n")
}

#[test]
fn malformed_trc_variants_give_line_errors() {
    let base = String::from_utf8(read("multisegment-running/S46_trial02.trc")).unwrap();
    let row7 = base.split('\n').nth(6).unwrap().to_string();
    let variants: Vec<(&str, String)> = vec![
        ("only line 1", base.lines().next().unwrap().to_string()),
        ("truncated in the header", base[..150].to_string()),
        (
            "no DataRate key",
            base.replacen("DataRate\tCameraRate", "Rate\tCameraRate", 1),
        ),
        (
            "bad DataRate",
            base.replacen("185.00\t185.00\t80", "fast\t185.00\t80", 1),
        ),
        (
            "zero rates",
            base.replacen(
                "185.00\t185.00\t80\t41\tmm\t185.00",
                "0\t0\t80\t41\tmm\t0",
                1,
            ),
        ),
        (
            "negative NumFrames",
            base.replacen("185.00\t80\t41", "185.00\t-80\t41", 1),
        ),
        (
            "fractional NumFrames",
            base.replacen("185.00\t80\t41", "185.00\t80.5\t41", 1),
        ),
        (
            "huge NumFrames",
            base.replacen("185.00\t80\t41", "185.00\t4000000000\t41", 1),
        ),
        (
            "huge NumMarkers",
            base.replacen("\t80\t41\t", "\t80\t99999999\t", 1),
        ),
        ("unknown units", base.replacen("\tmm\t", "\tcm\t", 1)),
        (
            "label row without Frame#",
            base.replacen("Frame#", "Frame", 1),
        ),
        (
            "label in a coordinate column",
            base.replacen("PPTR\t\t\tPPBR", "PPTR\tPPBR\t\t", 1),
        ),
        ("no labels", replace_line(&base, 4, "Frame#\tTime")),
        ("label row deleted", delete_line(&base, 4)),
        ("truncated mid row", base[..base.len() - 700].to_string()),
        (
            "last rows deleted",
            base.split('\n').take(80).collect::<Vec<_>>().join("\n"),
        ),
        ("a row deleted", delete_line(&base, 40)),
        (
            "extra value",
            replace_line(&base, 7, &format!("{row7}\t1.0")),
        ),
        (
            "short row",
            replace_line(&base, 7, &row7[..row7.len() - 30]),
        ),
        ("bad number", base.replacen("1083.60950", "1083.6.0950", 1)),
        ("NaN coordinate", base.replacen("1083.60950", "NaN", 1)),
        (
            "partial triplet",
            base.replacen("\t1083.60950\t", "\t\t", 1),
        ),
        (
            "time goes back",
            replace_line(
                &base,
                8,
                &base
                    .split('\n')
                    .nth(7)
                    .unwrap()
                    .replacen("0.005405", "0.000000", 1),
            ),
        ),
        (
            "extra row",
            format!(
                "{base}81\t0.43\t{}\n",
                row7.split('\t').skip(2).collect::<Vec<_>>().join("\t")
            ),
        ),
        (
            "binary garbage after line 1",
            "PathFileType\t4\n\u{1}\u{2}\u{3}\u{0}".to_string(),
        ),
    ];
    assert!(variants.len() >= 20);
    for (what, text) in &variants {
        assert_line_error(read_markers(text.as_bytes(), None), text.as_bytes(), what);
    }
    // Invalid UTF-8 is an error about the file as a whole.
    let mut bad = base.clone().into_bytes();
    bad[500] = 0xFF;
    assert_eq!(
        read_markers(&bad, None).unwrap_err().location,
        Location::File
    );
    // Neither TRC nor C3D.
    assert_eq!(
        read_markers(b"hello", None).unwrap_err().location,
        Location::File
    );
    assert_eq!(
        read_markers(b"", None).unwrap_err().location,
        Location::File
    );
}

// ---------------------------------------------------------------- MOT

#[test]
fn running_grf_mot_tables_parse_with_facts_from_their_text() {
    // (file, rows, peak vy row (1-based line) values from the text)
    let cases = [
        (
            "multisegment-running/S46_trial02_grf.mot",
            800,
            0.431892,
            [
                0.162162,
                33.353317,
                1650.845156,
                -23.347408,
                0.854737,
                -0.020952,
                -0.595806,
                4.123544,
            ],
        ),
        (
            "multisegment-running/S46_trial05_grf.mot",
            790,
            0.426486,
            [
                0.160000,
                49.930710,
                1609.815113,
                -26.296146,
                0.851470,
                -0.021177,
                -0.518148,
                3.586542,
            ],
        ),
    ];
    for (file, rows, last_time, peak) in cases {
        let t = read_mot(&read(file)).unwrap();
        assert!(t.in_degrees);
        assert_eq!(t.times_s.len(), rows);
        assert_eq!(t.column_names.len(), 9);
        assert_eq!(t.column_names[0], "ground_force_vx");
        assert_eq!(t.column_names[8], "ground_torque_z");
        assert_eq!(*t.times_s.last().unwrap(), last_time);

        let up = read_forces(&read(file), None).unwrap();
        let f = &up.forces;
        assert_eq!(f.plates.len(), 1);
        assert_eq!(f.times_s.len(), rows);
        // 1850 Hz; times are printed to 1 us, so the mean step is exact to ~1e-6 s.
        assert!(close(f.rate_hz, 1850.0, 2.0), "{}", f.rate_hz);
        let p = &f.plates[0];
        let k = f.times_s.iter().position(|&x| x == peak[0]).unwrap();
        assert_eq!(p.force_n[k], [peak[1], peak[2], peak[3]]);
        assert_eq!(p.cop_m[k], Some([peak[4], peak[5], peak[6]]));
        assert_eq!(p.free_moment_nm[k], peak[7]);
        // The peak is the largest vertical force in the file.
        assert!(p.force_n.iter().all(|v| v[1] <= peak[2]));
        // Row 1 (0.000000): vy 1.570890 N is below the COP threshold.
        assert_eq!(
            p.force_n[0][1],
            if file.contains("02") {
                1.570890
            } else {
                0.703378
            }
        );
        assert_eq!(p.cop_m[0], None);
        assert_eq!(p.free_moment_nm[0], 0.0);
        // The name line (the source file name) is scrubbed.
        assert!(up.stored_bytes.starts_with(b"podokin\n"));
        assert_eq!(
            read_forces(&up.stored_bytes, None).unwrap().forces,
            up.forces
        );
    }
}

#[test]
fn mot_round_trip_is_exact() {
    let t = MotTable {
        name: "podokin angles".into(),
        column_names: vec![
            "tibia_calcaneus_sagittal".into(),
            "midfoot_forefoot_coronal".into(),
        ],
        times_s: vec![0.0, 0.01, 0.02, 1.0 / 3.0],
        rows: vec![
            1.5,
            -2.25,
            1e-300,
            f64::MAX,
            -0.0,
            12345.678901234567,
            7.0,
            1.0 / 7.0,
        ],
        in_degrees: true,
    };
    let mut out = Vec::new();
    write_mot(&t, &mut out);
    assert_eq!(read_mot(&out).unwrap(), t);
    let mut t2 = t.clone();
    t2.in_degrees = false;
    let mut out = Vec::new();
    write_mot(&t2, &mut out);
    assert_eq!(read_mot(&out).unwrap(), t2);
}

#[test]
fn mot_round_trip_of_a_real_file() {
    let t = read_mot(&read("multisegment-running/S46_trial05_grf.mot")).unwrap();
    let mut out = Vec::new();
    write_mot(&t, &mut out);
    assert_eq!(read_mot(&out).unwrap(), t);
}

#[test]
fn grf_with_two_plates_and_numbered_prefixes() {
    let text = "both feet\nversion=1\nnRows=3\nnColumns=19\ninDegrees=no\nendheader\n\
time\tground_force_vx\tground_force_vy\tground_force_vz\tground_force_px\tground_force_py\tground_force_pz\t\
1_ground_force_vx\t1_ground_force_vy\t1_ground_force_vz\t1_ground_force_px\t1_ground_force_py\t1_ground_force_pz\t\
ground_torque_x\tground_torque_y\tground_torque_z\t1_ground_torque_x\t1_ground_torque_y\t1_ground_torque_z\n\
0.0\t1\t700\t2\t0.1\t0\t0.2\t0\t0\t0\t0\t0\t0\t0\t1.5\t0\t0\t0\t0\n\
0.001\t1\t710\t2\t0.11\t0\t0.2\t3\t20\t1\t0.5\t0\t-0.2\t0\t1.6\t0\t0\t-0.7\t0\n\
0.002\t1\t720\t2\t0.12\t0\t0.2\t3\t40\t1\t0.6\t0\t-0.2\t0\t1.7\t0\t0\t-0.8\t0\n";
    let f = read_forces(text.as_bytes(), None).unwrap().forces;
    assert_eq!(f.plates.len(), 2);
    assert!(close(f.rate_hz, 1000.0, 1e-9));
    assert_eq!(f.plates[0].force_n[2], [1.0, 720.0, 2.0]);
    assert_eq!(f.plates[0].cop_m[1], Some([0.11, 0.0, 0.2]));
    assert_eq!(f.plates[0].free_moment_nm, [1.5, 1.6, 1.7]);
    assert_eq!(f.plates[1].cop_m[0], None);
    assert_eq!(f.plates[1].free_moment_nm, [0.0, -0.7, -0.8]);
    // Points declared in mm.
    let f = read_forces(text.as_bytes(), Some("mm")).unwrap().forces;
    assert_eq!(f.plates[0].cop_m[1], Some([0.11e-3, 0.0, 0.2e-3]));
}

#[test]
fn malformed_mot_variants_give_line_errors() {
    let base = String::from_utf8(read("multisegment-running/S46_trial02_grf.mot")).unwrap();
    let row8 = base.split('\n').nth(7).unwrap().to_string();
    let variants: Vec<(&str, String)> = vec![
        ("empty", String::new()),
        ("no endheader", base.replacen("endheader", "endhead", 1)),
        ("bad nRows", base.replacen("nRows=800", "nRows=many", 1)),
        (
            "zero nColumns",
            base.replacen("nColumns=10", "nColumns=0", 1),
        ),
        (
            "huge nColumns",
            base.replacen("nColumns=10", "nColumns=4000000000", 1),
        ),
        (
            "bad inDegrees",
            base.replacen("inDegrees=yes", "inDegrees=maybe", 1),
        ),
        (
            "nothing after endheader",
            base.split('\n').take(6).collect::<Vec<_>>().join("\n"),
        ),
        ("first column not time", base.replacen("time\t", "t\t", 1)),
        (
            "nColumns disagrees",
            base.replacen("nColumns=10", "nColumns=11", 1),
        ),
        (
            "short row",
            replace_line(&base, 8, &row8[..row8.len() - 12]),
        ),
        ("long row", replace_line(&base, 8, &format!("{row8}\t1.0"))),
        ("bad number", base.replacen("-0.861882", "-0.86l882", 1)),
        (
            "time goes back",
            replace_line(
                &base,
                9,
                &base
                    .split('\n')
                    .nth(8)
                    .unwrap()
                    .replacen("0.000541", "-0.1", 1),
            ),
        ),
        (
            "nRows more than rows",
            base.replacen("nRows=800", "nRows=801", 1),
        ),
        (
            "nRows fewer than rows",
            base.replacen("nRows=800", "nRows=799", 1),
        ),
        (
            "huge nRows",
            base.replacen("nRows=800", "nRows=18446744073709551615", 1),
        ),
        ("truncated mid row", base[..base.len() - 40].to_string()),
        ("a row deleted", delete_line(&base, 100)),
        (
            "NaN time",
            replace_line(&base, 8, &row8.replacen("0.000000", "NaN", 1)),
        ),
        ("labels deleted", delete_line(&base, 7)),
        ("binary garbage", "\u{0}\u{1}\u{2}\u{3}\n\u{7f}".to_string()),
    ];
    assert!(variants.len() >= 20);
    for (what, text) in &variants {
        assert_line_error(read_mot(text.as_bytes()), text.as_bytes(), what);
        assert_line_error(read_forces(text.as_bytes(), None), text.as_bytes(), what);
    }
    // Tables that are valid .mot but not GRF.
    let grf_variants: Vec<(&str, String)> = vec![
        (
            "missing px",
            base.replacen("ground_force_px", "ground_force_qx", 1),
        ),
        (
            "no force columns",
            base.replace("ground_force_", "pelvis_angle_")
                .replace("ground_torque_", "pelvis_twist_"),
        ),
        (
            "duplicated column",
            base.replacen("ground_force_vz", "ground_force_vy", 1),
        ),
        (
            "half the torques",
            base.replacen("ground_torque_z", "ground_twist_z", 1),
        ),
        (
            "NaN force",
            replace_line(
                &base,
                9,
                &base
                    .split('\n')
                    .nth(8)
                    .unwrap()
                    .replacen("-0.861424", "NaN", 1),
            ),
        ),
        (
            "one row",
            base.split('\n')
                .take(8)
                .collect::<Vec<_>>()
                .join("\n")
                .replacen("nRows=800", "nRows=1", 1),
        ),
    ];
    for (what, text) in &grf_variants {
        assert!(read_mot(text.as_bytes()).is_ok(), "{what}");
        assert_line_error(read_forces(text.as_bytes(), None), text.as_bytes(), what);
    }
    let mut bad = base.into_bytes();
    bad[300] = 0xC3;
    assert_eq!(read_mot(&bad).unwrap_err().location, Location::File);
}

// ---------------------------------------------------------------- C3D

/// VAX F float to f64, written out independently of the crate: swap the
/// 16-bit words, then value = IEEE value / 4 (exponent bias 128 vs 127 and
/// the hidden bit at 0.5 vs 1).
fn dec_f32(b: &[u8]) -> f64 {
    f32::from_le_bytes([b[2], b[3], b[0], b[1]]) as f64 / 4.0
}

#[test]
fn gait_c3d_markers_with_duplicated_labels_and_a_hand_decoded_point() {
    let bytes = read("c3d/Gait.c3d");
    let up = read_markers(&bytes, None).unwrap();
    let m = &up.trajectories;
    assert_eq!(m.rate_hz, 100.0);
    assert_eq!(m.frame_count(), 487); // POINT:FRAMES
    assert_eq!(m.names.len(), 33); // POINT:USED
    assert_eq!(&m.names[..3], ["RSHO", "ROFF", "RELB"]);
    // Labels 23-26, 28 and 30 repeat earlier ones.
    assert_eq!(m.names[22], "RKNE_2");
    assert_eq!(m.names[23], "RANK_2");
    assert_eq!(m.names[26], "RFOO");
    assert_eq!(m.names[27], "RFOO_2");
    assert_eq!(
        up.warnings.iter().filter(|w| w.contains("renamed")).count(),
        6
    );
    assert_eq!(m.names[32], "PX");
    // Decode marker RASI (index 7) in frame 100 by hand. The header's
    // scale (words 7-8, a DEC float) is positive, so the data are integers:
    // little-endian i16 x 0.0744 mm (POINT:SCALE), from block 11 (header
    // word 9), frames of 33 x 8 point bytes + 280 analog samples x 2 bytes.
    let scale = dec_f32(&bytes[12..16]);
    assert!(close(scale, 0.07440745830535889, 1e-9), "{scale}");
    let frame_bytes = 33 * 8 + 280 * 2;
    let i = |o: usize| i16::from_le_bytes([bytes[o], bytes[o + 1]]) as f64;
    let mut visible = 0;
    for k in 0..487 {
        let at = 10 * 512 + k * frame_bytes + 7 * 8;
        if i(at + 6) < 0.0 {
            assert_eq!(m.position(k, 7), None, "frame {k}");
            continue;
        }
        visible += 1;
        let raw = [i(at) * scale, i(at + 2) * scale, i(at + 4) * scale];
        // X_SCREEN +Y, Y_SCREEN +Z: lab (x, y, z) = (Y, Z, X), mm -> m.
        let want = [raw[1] / 1000.0, raw[2] / 1000.0, raw[0] / 1000.0];
        assert!(
            want[1] > 0.8 && want[1] < 1.1,
            "an ASIS marker about 0.9 m up: {want:?}"
        );
        assert_point(m.position(k, 7), want, 1e-6);
    }
    assert!(visible > 100, "RASI is visible in {visible} frames");
    // Gaps: a negative residual word is a gap (marker 1 in frame 0 is one).
    assert!(i(10 * 512 + 6) < 0.0);
    assert_eq!(m.position(0, 0), None);
    // Nothing identifying in this file: stored as received.
    assert_eq!(up.stored_bytes, bytes);
}

#[test]
fn eb015pi_integer_c3d_markers_hand_decoded_and_scrubbed() {
    let bytes = read("c3d/Eb015pi.c3d");
    let up = read_markers(&bytes, None).unwrap();
    let m = &up.trajectories;
    assert_eq!(m.rate_hz, 50.0);
    assert_eq!(m.frame_count(), 450);
    assert_eq!(m.names.len(), 26);
    assert_eq!(&m.names[..4], ["RFT1", "RFT2", "RFT3", "LFT1"]);
    assert_eq!(m.names[25], "pv4");
    // Integer Intel C3D: block 11 on, frames of 26 x 8 point bytes + 64
    // analog samples x 2 bytes; scale 0.0833333 mm per unit (POINT:SCALE).
    let scale = f32::from_le_bytes(bytes[12..16].try_into().unwrap()) as f64;
    assert!(close(scale, 0.0833333358168602, 1e-12));
    let at = 10 * 512;
    let i = |o: usize| i16::from_le_bytes([bytes[at + o], bytes[at + o + 1]]) as f64;
    let raw = [i(0) * scale, i(2) * scale, i(4) * scale];
    assert!(close(raw[0], 248.58334, 1e-4)); // RFT1 X in frame 1, mm
    assert_point(
        m.position(0, 0),
        [raw[1] / 1000.0, raw[2] / 1000.0, raw[0] / 1000.0],
        1e-7,
    );
    // SUBJECT:NAME and SUBJECT:DATE_OF_BIRTH are blanked in the stored copy,
    // same length, and it parses identically.
    let text = String::from_utf8_lossy(&bytes).to_string();
    let stored = String::from_utf8_lossy(&up.stored_bytes).to_string();
    assert!(text.contains("elizabeth baumgartner") && text.contains("6/14/35"));
    assert!(!stored.contains("elizabeth") && !stored.contains("6/14/35"));
    assert_eq!(up.stored_bytes.len(), bytes.len());
    let diff = bytes
        .iter()
        .zip(&up.stored_bytes)
        .filter(|(a, b)| a != b)
        .count();
    assert!(
        diff <= 25 + 8 + 30 + 1,
        "only the scrubbed strings change: {diff} bytes"
    );
    let (_, scrubbed) = c3d::scrub(&bytes).unwrap();
    assert!(scrubbed.contains(&"SUBJECT:NAME".to_string()));
    assert!(scrubbed.contains(&"SUBJECT:DATE_OF_BIRTH".to_string()));
    let again = read_markers(&up.stored_bytes, None).unwrap();
    assert_eq!(again.trajectories, up.trajectories);
    assert_eq!(
        read_forces(&up.stored_bytes, None).unwrap().forces,
        read_forces(&bytes, None).unwrap().forces
    );
}

fn corner_bounds_lab(bytes: &[u8], plate: usize) -> ([f64; 2], [f64; 2]) {
    // Lab x = C3D Y, lab z = C3D X for both files (X_SCREEN +Y, Y_SCREEN +Z).
    let p = c3d::walk_parameters(bytes).unwrap();
    let c = p.numbers(bytes, "FORCE_PLATFORM", "CORNERS").unwrap();
    let xs: Vec<f64> = (0..4).map(|j| c[plate * 12 + j * 3 + 1] / 1000.0).collect();
    let zs: Vec<f64> = (0..4).map(|j| c[plate * 12 + j * 3] / 1000.0).collect();
    let mm = |v: &[f64]| {
        [
            v.iter().cloned().fold(f64::MAX, f64::min),
            v.iter().cloned().fold(f64::MIN, f64::max),
        ]
    };
    (mm(&xs), mm(&zs))
}

#[test]
fn eb015pi_type2_plates_hand_decoded_force_and_cop_on_the_plate() {
    let bytes = read("c3d/Eb015pi.c3d");
    let up = read_forces(&bytes, None).unwrap();
    let f = &up.forces;
    assert_eq!(f.rate_hz, 200.0); // ANALOG:RATE, 4 samples per 50 Hz frame
    assert_eq!(f.times_s.len(), 1800);
    assert_eq!(f.plates.len(), 2);
    // Hand decode FZ1 (channel 3) at analog sample j: frame j / 4, sample
    // j % 4; value = (raw - 2048) x SCALE (-1.488) x GEN_SCALE (0.5), N.
    let fz1 = |j: usize| {
        let at = 10 * 512 + (j / 4) * (26 * 8 + 64 * 2) + 26 * 8 + (j % 4) * 32 + 2 * 2;
        let raw = i16::from_le_bytes([bytes[at], bytes[at + 1]]) as f64;
        (raw - 2048.0) * (-1.4880000352859497) * 0.5
    };
    let p = &f.plates[0];
    let (k, peak) =
        p.force_n
            .iter()
            .enumerate()
            .fold((0, 0.0), |a, (k, v)| if v[1] > a.1 { (k, v[1]) } else { a });
    // The plate is level to 3 mrad, so the vertical force is |FZ1| to 0.1 %.
    assert!(fz1(k) < -700.0, "{}", fz1(k));
    assert!(close(peak, -fz1(k), 1e-3 * peak), "{peak} vs {}", fz1(k));
    // COP inside the plate (from FORCE_PLATFORM:CORNERS) whenever loaded.
    for (plate, series) in f.plates.iter().enumerate() {
        let (xb, zb) = corner_bounds_lab(&bytes, plate);
        let mut loaded = 0;
        for (force, cop) in series.force_n.iter().zip(&series.cop_m) {
            if force[1] > 100.0 {
                loaded += 1;
                let c = cop.unwrap();
                assert!(
                    c[0] > xb[0] - 0.01 && c[0] < xb[1] + 0.01,
                    "plate {plate}: {c:?} {xb:?}"
                );
                assert!(
                    c[2] > zb[0] - 0.01 && c[2] < zb[1] + 0.01,
                    "plate {plate}: {c:?} {zb:?}"
                );
                assert!(c[1].abs() < 0.01, "on the surface: {c:?}");
            }
        }
        assert!(loaded > 50, "plate {plate} is stepped on");
        assert!(series.free_moment_nm.iter().all(|m| m.abs() < 30.0));
    }
}

#[test]
fn gait_c3d_type4_plates_calibrated_with_cop_on_the_plate() {
    let bytes = read("c3d/Gait.c3d");
    let up = read_forces(&bytes, None).unwrap();
    let f = &up.forces;
    assert_eq!(f.rate_hz, 1000.0);
    assert_eq!(f.times_s.len(), 4870);
    assert_eq!(f.plates.len(), 2);
    for (plate, series) in f.plates.iter().enumerate() {
        let peak = series.force_n.iter().map(|v| v[1]).fold(f64::MIN, f64::max);
        // Body weight range for an adult walking (raw channels peak ~70 V
        // units; CAL_MATRIX diagonal 11.5 N per unit for Fz).
        assert!(peak > 600.0 && peak < 1200.0, "plate {plate}: {peak}");
        let (xb, zb) = corner_bounds_lab(&bytes, plate);
        for (force, cop) in series.force_n.iter().zip(&series.cop_m) {
            if force[1] > 100.0 {
                let c = cop.unwrap();
                assert!(
                    c[0] > xb[0] - 0.02 && c[0] < xb[1] + 0.02,
                    "plate {plate}: {c:?} {xb:?}"
                );
                assert!(
                    c[2] > zb[0] - 0.02 && c[2] < zb[1] + 0.02,
                    "plate {plate}: {c:?} {zb:?}"
                );
            }
        }
    }
}

/// Overwrites `GROUP:NAME`'s data bytes at `offset` within the data.
fn patch_param(bytes: &[u8], group: &str, name: &str, offset: usize, new: &[u8]) -> Vec<u8> {
    let p = c3d::walk_parameters(bytes).unwrap();
    let q = p
        .get(group, name)
        .unwrap_or_else(|| panic!("{group}:{name}"));
    let mut out = bytes.to_vec();
    out[q.data_offset + offset..q.data_offset + offset + new.len()].copy_from_slice(new);
    out
}

fn patch(bytes: &[u8], at: usize, new: &[u8]) -> Vec<u8> {
    let mut out = bytes.to_vec();
    out[at..at + new.len()].copy_from_slice(new);
    out
}

#[test]
fn malformed_c3d_variants_give_located_errors() {
    let eb = read("c3d/Eb015pi.c3d");
    let gait = read("c3d/Gait.c3d");
    let params = c3d::walk_parameters(&eb).unwrap();
    let record_start = |group: &str, name: &str| {
        // The record starts before its name: len, id, name, next, type, ndims.
        let q = params.get(group, name).unwrap();
        q.data_offset - q.dims.len() - 2 - 2 - name.len() - 2
    };
    let used_rec = record_start("POINT", "UNITS");
    let variants: Vec<(&str, Vec<u8>, bool)> = vec![
        // (what, bytes, markers (true) or forces (false))
        ("only the header signature", vec![2, 0x50], true),
        ("header only", eb[..512].to_vec(), true),
        ("truncated in the parameters", eb[..512 * 3].to_vec(), true),
        ("truncated in the data", eb[..eb.len() / 2].to_vec(), true),
        (
            "truncated float data",
            gait[..gait.len() - 5000].to_vec(),
            true,
        ),
        ("parameter block 0", patch(&eb, 0, &[0]), true),
        (
            "parameter block beyond the file",
            patch(&eb, 0, &[200]),
            true,
        ),
        ("bad processor", patch(&eb, 512 + 3, &[0x99]), true),
        (
            "last frame before first",
            patch(&eb, 6, &500u16.to_le_bytes()),
            true,
        ),
        ("first frame 0", patch(&eb, 6, &0u16.to_le_bytes()), true),
        (
            "huge point count",
            patch(&eb, 2, &65535u16.to_le_bytes()),
            true,
        ),
        (
            "huge analog count",
            patch(&eb, 4, &65535u16.to_le_bytes()),
            true,
        ),
        (
            "huge frame count",
            patch(&eb, 8, &65535u16.to_le_bytes()),
            true,
        ),
        ("zero rate", patch(&eb, 20, &0f32.to_le_bytes()), true),
        ("NaN scale", patch(&eb, 12, &f32::NAN.to_le_bytes()), true),
        ("data start 1", patch(&eb, 16, &1u16.to_le_bytes()), true),
        (
            "data start beyond the file",
            patch(&eb, 16, &4000u16.to_le_bytes()),
            true,
        ),
        (
            "units cm",
            patch_param(&eb, "POINT", "UNITS", 0, b"cm"),
            true,
        ),
        (
            "POINT:USED disagrees",
            patch_param(&eb, "POINT", "USED", 0, &27i16.to_le_bytes()),
            true,
        ),
        (
            "ANALOG:USED disagrees",
            patch_param(&eb, "ANALOG", "USED", 0, &17i16.to_le_bytes()),
            true,
        ),
        (
            "ANALOG:USED negative",
            patch_param(&eb, "ANALOG", "USED", 0, &(-1i16).to_le_bytes()),
            true,
        ),
        (
            "bad parameter type",
            patch(&eb, used_rec + 2 + 5 + 2, &[3]),
            true,
        ),
        (
            "parameter dimensions beyond the section",
            patch(&eb, used_rec + 2 + 5 + 2 + 1, &[7, 255, 255, 255]),
            true,
        ),
        (
            "plate type 7",
            patch_param(&eb, "FORCE_PLATFORM", "TYPE", 0, &7i16.to_le_bytes()),
            false,
        ),
        (
            "plate channel 99",
            patch_param(&eb, "FORCE_PLATFORM", "CHANNEL", 0, &99i16.to_le_bytes()),
            false,
        ),
        (
            "plate channel 0",
            patch_param(&eb, "FORCE_PLATFORM", "CHANNEL", 2, &0i16.to_le_bytes()),
            false,
        ),
        (
            "moment units volts",
            patch_param(&eb, "ANALOG", "UNITS", 12, b"V   "),
            false,
        ),
        (
            "plates used 100",
            patch_param(&eb, "FORCE_PLATFORM", "USED", 0, &100i16.to_le_bytes()),
            false,
        ),
        (
            "no plates",
            patch_param(&eb, "FORCE_PLATFORM", "USED", 0, &0i16.to_le_bytes()),
            false,
        ),
        (
            "type-4 plate without its matrix",
            {
                let gp = c3d::walk_parameters(&gait).unwrap();
                let q = gp.get("FORCE_PLATFORM", "CAL_MATRIX").unwrap();
                let name_at = q.data_offset - q.dims.len() - 2 - 2 - "CAL_MATRIX".len();
                assert_eq!(&gait[name_at..name_at + 10], b"CAL_MATRIX");
                patch(&gait, name_at + 9, b"Y")
            },
            false,
        ),
    ];
    assert!(variants.len() >= 20);
    for (what, bytes, markers) in &variants {
        let e = if *markers {
            c3d::read_markers(bytes, None).map(|_| ()).expect_err(what)
        } else {
            c3d::read_forces(bytes).map(|_| ()).expect_err(what)
        };
        assert!(
            matches!(
                e.location,
                Location::C3dBlock(_) | Location::C3dParameter(_)
            ),
            "{what}: {e:?}"
        );
        assert!(e.message.contains("expected"), "{what}: {e}");
        // And through the public entry points, never a panic.
        let _ = formats::read_markers(bytes, None);
        let _ = formats::read_forces(bytes, None);
    }
}

#[test]
fn real_files_are_not_mistaken_for_each_other() {
    assert!(read_forces(&read("trc/walk.trc"), None).is_err());
    let e = read_markers(&read("multisegment-running/S46_trial02_grf.mot"), None).unwrap_err();
    assert_eq!(e.location, Location::File);
    assert!(mot::read_forces(&read("c3d/Gait.c3d"), None).is_err());
}

// ---------------------------------------------------------------- writers for OpenSim

/// Writes TRC and MOT files (with `.expect.json` sidecars) into
/// `$PODOKIN_WRITER_OUT` for `tests/python/check_writers.py`; without the
/// variable it writes to a temp dir and only checks the files exist.
#[test]
fn writers_emit_files_for_the_opensim_check() {
    let dir = std::env::var("PODOKIN_WRITER_OUT")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|_| {
            std::env::temp_dir().join(format!("podokin-writers-{}", std::process::id()))
        });
    std::fs::create_dir_all(&dir).unwrap();
    let walk = read_markers(&read("trc/walk.trc"), None)
        .unwrap()
        .trajectories;
    let running = read_markers(&read("multisegment-running/S46_trial02.trc"), None)
        .unwrap()
        .trajectories;
    for (m, units, name) in [
        (&walk, TrcUnits::Mm, "walk_mm.trc"),
        (&walk, TrcUnits::M, "walk_m.trc"),
        (&running, TrcUnits::Mm, "running_mm.trc"),
        (&sample_trajectories(), TrcUnits::M, "sample_m.trc"),
    ] {
        let mut out = Vec::new();
        write_trc(m, units, &mut out);
        std::fs::write(dir.join(name), &out).unwrap();
        let scale = if units == TrcUnits::Mm { 1000.0 } else { 1.0 };
        let first: Vec<Option<f64>> = m
            .frame(0)
            .iter()
            .flat_map(|p| match p {
                Some(p) => p.map(|v| Some(v * scale)).to_vec(),
                None => vec![None; 3],
            })
            .collect();
        let expect = serde_json::json!({
            "kind": "trc", "rows": m.frame_count(), "columns": m.names, "rate_hz": m.rate_hz,
            "first_time": m.times_s[0], "last_time": m.times_s[m.frame_count() - 1],
            "first_row": first, "units": units.as_str(),
        });
        std::fs::write(dir.join(format!("{name}.expect.json")), expect.to_string()).unwrap();
    }
    let t = read_mot(&read("multisegment-running/S46_trial02_grf.mot")).unwrap();
    for name in ["grf.mot", "grf.sto"] {
        let mut out = Vec::new();
        write_mot(&t, &mut out);
        std::fs::write(dir.join(name), &out).unwrap();
        let n = t.column_names.len();
        let expect = serde_json::json!({
            "kind": "mot", "rows": t.times_s.len(), "columns": t.column_names,
            "first_time": t.times_s[0], "last_time": t.times_s[t.times_s.len() - 1],
            "first_row": t.rows[..n].to_vec(), "in_degrees": t.in_degrees,
        });
        std::fs::write(dir.join(format!("{name}.expect.json")), expect.to_string()).unwrap();
    }
    for f in [
        "walk_mm.trc",
        "walk_m.trc",
        "running_mm.trc",
        "sample_m.trc",
        "grf.mot",
        "grf.sto",
    ] {
        let bytes = std::fs::read(dir.join(f)).unwrap();
        if f.ends_with(".trc") {
            assert!(read_markers(&bytes, None).is_ok(), "{f}");
        } else {
            assert_eq!(read_mot(&bytes).unwrap(), t, "{f}");
        }
    }
    if std::env::var("PODOKIN_WRITER_OUT").is_err() {
        let _ = std::fs::remove_dir_all(&dir);
    }
}

// ---------------------------------------------------------------- fuzz

fn fuzz_cases() -> u32 {
    std::env::var("PODOKIN_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(48)
}

fn all_readers(bytes: &[u8]) {
    for units in [None, Some("mm")] {
        if let Err(e) = read_markers(bytes, units) {
            assert!(!e.message.is_empty());
        }
        if let Err(e) = read_forces(bytes, units) {
            assert!(!e.message.is_empty());
        }
    }
    let _ = read_mot(bytes);
    let _ = c3d::read_markers(bytes, None);
    let _ = c3d::read_forces(bytes);
    let _ = c3d::scrub(bytes);
}

fn seeds() -> Vec<Vec<u8>> {
    vec![
        read("trc/walk.trc"),
        read("multisegment-running/S46_trial05.trc"),
        read("multisegment-running/S46_trial05_grf.mot"),
        RATE0_TRC.as_bytes().to_vec(),
        read("c3d/Eb015pi.c3d"),
        read("c3d/Gait.c3d"),
    ]
}

#[derive(Debug, Clone)]
enum Mutation {
    Truncate(f64),
    Flip(Vec<(f64, u8)>),
    /// Flips inside the first 8 blocks (C3D header and parameters).
    FlipHead(Vec<(f64, u8)>),
    DeleteLine(f64),
    DuplicateLine(f64),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (0.0..1.0f64).prop_map(Mutation::Truncate),
        prop::collection::vec((0.0..1.0f64, any::<u8>()), 1..8).prop_map(Mutation::Flip),
        prop::collection::vec((0.0..1.0f64, any::<u8>()), 1..8).prop_map(Mutation::FlipHead),
        (0.0..1.0f64).prop_map(Mutation::DeleteLine),
        (0.0..1.0f64).prop_map(Mutation::DuplicateLine),
    ]
}

fn apply_mutation(seed: &[u8], m: &Mutation) -> Vec<u8> {
    let mut b = seed.to_vec();
    let at = |f: f64, n: usize| ((f * n as f64) as usize).min(n.saturating_sub(1));
    match m {
        Mutation::Truncate(f) => b.truncate(at(*f, b.len())),
        Mutation::Flip(v) => {
            for &(f, x) in v {
                let i = at(f, b.len());
                b[i] ^= x | 1;
            }
        }
        Mutation::FlipHead(v) => {
            let n = b.len().min(8 * 512);
            for &(f, x) in v {
                let i = at(f, n);
                b[i] ^= x | 1;
            }
        }
        Mutation::DeleteLine(f) | Mutation::DuplicateLine(f) => {
            let mut lines: Vec<&[u8]> = seed.split(|&c| c == b'\n').collect();
            let i = at(*f, lines.len());
            if matches!(m, Mutation::DeleteLine(_)) {
                lines.remove(i);
            } else {
                let l = lines[i];
                lines.insert(i, l);
            }
            b = lines.join(&b'\n');
        }
    }
    b
}

proptest! {
    #![proptest_config(ProptestConfig { cases: fuzz_cases(), failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn fuzz_random_bytes_never_panic(mut bytes in prop::collection::vec(any::<u8>(), 0..4096), c3d_magic in any::<bool>()) {
        if c3d_magic && bytes.len() > 1 {
            bytes[1] = 0x50;
            bytes[0] = 2;
        }
        all_readers(&bytes);
        let mut text = b"PathFileType\t4\t(X/Y/Z)\tx\n".to_vec();
        text.extend_from_slice(&bytes);
        all_readers(&text);
    }

    #[test]
    fn fuzz_mutated_real_files_never_panic(seed in 0usize..6, m in mutation()) {
        let seeds = seeds();
        let bytes = apply_mutation(&seeds[seed], &m);
        all_readers(&bytes);
    }
}
