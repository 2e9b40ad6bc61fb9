//! Pressure file readers and the footscan APD writer, against real files,
//! hand-made quirky files and malformed variants.
//!
//! Real files (credited as tests/data/README.md asks):
//! - zebris-apd/MDwalk2*.apd: BMClab/BMC, `data/`, CC-BY-4.0.
//! - tekscan-asf/FrasP01L.asf, FrasP01R.asf: GallVp/footPress,
//!   `Example Data/`, MIT.
//!
//! Every fact asserted about a real file was read off the file's text
//! (line numbers given), not from our own parser's output.

use podokin::formats::{read_pressure, write_footscan_apd, Location, ParseError};
use podokin::recording::{PressureFormat, PressureGrid, PressureRecording, SensorPlacement, Side};
use proptest::prelude::*;

fn data(path: &str) -> Vec<u8> {
    let full = format!("{}/tests/data/{path}", env!("CARGO_MANIFEST_DIR"));
    std::fs::read(&full).unwrap_or_else(|e| panic!("{full}: {e}"))
}

/// Compares two recordings field by field, naming the first difference
/// (a 64 x 64 recording is too long to print whole).
fn assert_same(got: &PressureRecording, want: &PressureRecording, what: &str) {
    assert_eq!(got.grid.rows, want.grid.rows, "{what}: rows");
    assert_eq!(got.grid.cols, want.grid.cols, "{what}: cols");
    assert_eq!(
        got.grid.row_pitch_m, want.grid.row_pitch_m,
        "{what}: row pitch"
    );
    assert_eq!(
        got.grid.col_pitch_m, want.grid.col_pitch_m,
        "{what}: col pitch"
    );
    assert_eq!(
        got.grid.first_cell, want.grid.first_cell,
        "{what}: first cell"
    );
    if let Some(i) =
        (0..want.grid.active.len()).find(|&i| got.grid.active.get(i) != want.grid.active.get(i))
    {
        panic!("{what}: active differs first at cell {i}");
    }
    assert_eq!(got.times_s.len(), want.times_s.len(), "{what}: frame count");
    if let Some(k) = (0..want.times_s.len()).find(|&k| got.times_s[k] != want.times_s[k]) {
        panic!(
            "{what}: time of frame {k}: {} vs {}",
            got.times_s[k], want.times_s[k]
        );
    }
    assert_eq!(
        got.frames_pa.len(),
        want.frames_pa.len(),
        "{what}: frames_pa length"
    );
    if let Some(i) = (0..want.frames_pa.len()).find(|&i| got.frames_pa[i] != want.frames_pa[i]) {
        panic!(
            "{what}: frames_pa[{i}]: {} vs {}",
            got.frames_pa[i], want.frames_pa[i]
        );
    }
    assert_eq!(
        got.peak_pa.is_some(),
        want.peak_pa.is_some(),
        "{what}: peak presence"
    );
    assert_eq!(
        (got.placement, got.side, got.format),
        (want.placement, want.side, want.format),
        "{what}"
    );
    assert!(got == want, "{what}: recordings differ");
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + b.abs())
}

// ---------------------------------------------------------------------------
// Real files: Zebris / pedcad APD.

/// Facts read from each file's text with `head`/`awk` (rows = lines after
/// `[Data]`, cols = values per line, `StartSensX/Y` from [Technical], and
/// the number of cells that are not -1).
/// (file, rows, cols, StartSensX/Y, cells not -1).
type ZebrisFacts = (&'static str, usize, usize, (usize, usize), usize);

const ZEBRIS: &[ZebrisFacts] = &[
    ("MDwalk2.apd", 32, 15, (233, 8), 244),
    ("MDwalk2_1.apd", 32, 13, (71, 6), 218),
    ("MDwalk2_2.apd", 31, 12, (308, 33), 202),
    ("MDwalk2_3.apd", 30, 13, (147, 27), 208),
    ("MDwalk2_4.apd", 32, 15, (2, 31), 221),
];

#[test]
fn every_zebris_apd_reads_with_its_grid_window_pitch_and_mask() {
    for &(name, rows, cols, first_cell, active) in ZEBRIS {
        let up = read_pressure(&data(&format!("zebris-apd/{name}")), None).unwrap();
        let r = &up.recording;
        assert_eq!(r.format, PressureFormat::PedcadApd, "{name}");
        assert_eq!((r.grid.rows, r.grid.cols), (rows, cols), "{name}");
        assert_eq!(r.grid.first_cell, first_cell, "{name}");
        // LDistX=8.46591 / LDistY=8.46591 with UnitDistance=mm.
        assert!(close(r.grid.row_pitch_m, 8.46591e-3, 1e-15), "{name}");
        assert!(close(r.grid.col_pitch_m, 8.46591e-3, 1e-15), "{name}");
        assert_eq!(
            r.grid.active.iter().filter(|&&a| a).count(),
            active,
            "{name}"
        );
        assert_eq!(r.frame_count(), 0, "{name}: peak image only");
        assert!(r.frames_pa.is_empty());
        assert_eq!(r.placement, SensorPlacement::FloorPlate);
        assert_eq!(r.side, None, "pedcad files do not state the foot");
        assert_eq!(r.peak_pa.as_ref().map(Vec::len), Some(rows * cols));
    }
}

#[test]
fn zebris_cells_match_the_file_text_in_pascals() {
    let up = read_pressure(&data("zebris-apd/MDwalk2.apd"), None).unwrap();
    let r = &up.recording;
    let peak = r.peak_pa.as_ref().unwrap();
    let g = &r.grid;
    // Line 25 (row 0): "-1 -1 1.0 3.0 2.5 0.5 -1 ...", UnitPressure=N/cm2 (1 N/cm2 = 1e4 Pa).
    assert!(!g.active[g.index(0, 0)]);
    assert_eq!(peak[g.index(0, 0)], 0.0, "inactive cells hold 0");
    assert_eq!(peak[g.index(0, 2)], 1.0e4);
    assert_eq!(peak[g.index(0, 3)], 3.0e4);
    // Line 28 (row 3): "0.5 9.5 24.0 30.5 ...".
    assert!(g.active[g.index(3, 0)]);
    assert_eq!(peak[g.index(3, 0)], 0.5e4);
    // Line 53 (row 28): "-1 -1 -1 1.0 14.0 36.5 ...", the file's maximum.
    assert_eq!(peak[g.index(28, 5)], 36.5e4);
    assert_eq!(peak.iter().cloned().fold(0.0, f64::max), 36.5e4);
    // Cell centre of the window's (0, 0) is plate cell (233, 8).
    let c = g.cell_centre_m(0, 0);
    assert!(close(c[0], 233.5 * 8.46591e-3, 1e-12) && close(c[1], 8.5 * 8.46591e-3, 1e-12));
}

#[test]
fn zebris_customer_and_dates_are_removed_and_the_stored_bytes_read_the_same() {
    for &(name, ..) in ZEBRIS {
        let original = data(&format!("zebris-apd/{name}"));
        let up = read_pressure(&original, None).unwrap();
        assert_eq!(
            up.removed_fields,
            vec!["Date", "Time", "[Customer]"],
            "{name}"
        );
        let stored = String::from_utf8(up.stored_bytes.clone()).unwrap();
        for gone in [
            "[Customer]",
            "FirstName",
            "LastName",
            "Sex=",
            "25/04/2017",
            "18.23.47",
        ] {
            assert!(!stored.contains(gone), "{name}: {gone} still stored");
        }
        for kept in ["Description=pedcad Importfile", "StartSensX=", "[Data]"] {
            assert!(stored.contains(kept), "{name}: {kept} lost");
        }
        let again = read_pressure(&up.stored_bytes, None).unwrap();
        assert_eq!(again.recording, up.recording, "{name}");
        assert!(again.removed_fields.is_empty());
        assert_eq!(again.stored_bytes, up.stored_bytes);
    }
}

// ---------------------------------------------------------------------------
// Real files: Tekscan ASF.

#[test]
fn tekscan_asf_reads_grid_rate_frames_and_mask_from_the_header() {
    for name in ["FrasP01L.asf", "FrasP01R.asf"] {
        let up = read_pressure(&data(&format!("tekscan-asf/{name}")), None).unwrap();
        let r = &up.recording;
        assert_eq!(r.format, PressureFormat::TekscanAsf);
        // ROWS 60, COLS 21, ROW_SPACING / COL_SPACING 5.08 mm.
        assert_eq!((r.grid.rows, r.grid.cols), (60, 21));
        assert_eq!(r.grid.row_pitch_m, 0.00508);
        assert_eq!(r.grid.col_pitch_m, 0.00508);
        // START_FRAME 1 .. END_FRAME 205, "Frame 1" .. "Frame 205".
        assert_eq!(r.frame_count(), 205);
        // SECONDS_PER_FRAME 0.032 -> 31.25 Hz.
        assert!(close(r.rate_hz().unwrap(), 31.25, 1e-12));
        assert!(close(r.times_s[204], 204.0 * 0.032, 1e-12));
        assert_eq!(r.times_s[0], 0.0);
        // 955 non-B cells in "Frame 1" (awk count), the same in every frame.
        assert_eq!(r.grid.active.iter().filter(|&&a| a).count(), 955);
        assert_eq!(
            r.placement,
            SensorPlacement::InShoe,
            "SENSOR_TYPE FSCAN is in-shoe"
        );
        assert_eq!(r.peak_pa, None);
        assert_eq!(
            r.side, None,
            "the side is only in FILENAME, which we never read"
        );
        // Line 32, frame 1 row 0: "B,B,B,B,B,B,B,B,B,0,0,..." (L) / "B,B,B,B,B,0,..." (R).
        let first_active = if name == "FrasP01L.asf" { 9 } else { 5 };
        assert!(!r.grid.active[first_active - 1] && r.grid.active[first_active]);
    }
}

#[test]
fn tekscan_cells_match_the_file_text_in_pascals() {
    let l = read_pressure(&data("tekscan-asf/FrasP01L.asf"), None)
        .unwrap()
        .recording;
    // Line 549 (Frame 9, row index 21): "0,0,53,107,101,160,196,244,303,327,380,...", UNITS KPa.
    let row21 = &l.frame(8)[21 * 21..22 * 21];
    assert_eq!(
        &row21[..11],
        &[0.0, 0.0, 53e3, 107e3, 101e3, 160e3, 196e3, 244e3, 303e3, 327e3, 380e3]
    );
    assert!(!l.grid.active[21 * 21 + 20], "last value on line 549 is B");
    let r = read_pressure(&data("tekscan-asf/FrasP01R.asf"), None)
        .unwrap()
        .recording;
    // Line 3960 (Frame 64, row index 22), 11th value: 289.
    assert_eq!(r.frame(63)[22 * 21 + 10], 289e3);
}

/// Total vertical force at the peak frame, by hand: an awk sum over the raw
/// file (`tr -d '\r' < FrasP01L.asf | awk -F, '/^Frame /{k=$2...} NF==21
/// {sum non-B values per frame}'`) finds Frame 9 with the largest sum,
/// 35819 kPa; with cells of 5.08 mm x 5.08 mm = 25.8064e-6 m^2 (the file's
/// SENSEL_AREA 25.8064 mm2) that is 35819e3 Pa * 25.8064e-6 m^2 =
/// 924.3594416 N. For FrasP01R.asf: Frame 64, 30362 kPa, 783.5339168 N.
#[test]
fn tekscan_total_force_at_the_peak_frame_matches_the_hand_sum() {
    for (name, peak_frame, expected_n) in [
        ("FrasP01L.asf", 9usize, 924.3594416),
        ("FrasP01R.asf", 64, 783.5339168),
    ] {
        let r = read_pressure(&data(&format!("tekscan-asf/{name}")), None)
            .unwrap()
            .recording;
        let area = r.grid.cell_area_m2();
        assert!(close(area, 25.8064e-6, 1e-12));
        let forces: Vec<f64> = (0..r.frame_count())
            .map(|k| r.frame(k).iter().sum::<f64>() * area)
            .collect();
        let (k_max, f_max) =
            forces.iter().enumerate().fold(
                (0, 0.0),
                |best, (k, &f)| if f > best.1 { (k, f) } else { best },
            );
        assert_eq!(k_max + 1, peak_frame, "{name}: peak frame number");
        assert!(
            close(f_max, expected_n, 1e-12),
            "{name}: {f_max} N vs {expected_n} N"
        );
    }
}

#[test]
fn tekscan_paths_time_and_comments_are_removed_and_the_stored_bytes_read_the_same() {
    for name in ["FrasP01L.asf", "FrasP01R.asf"] {
        let original = data(&format!("tekscan-asf/{name}"));
        let up = read_pressure(&original, None).unwrap();
        assert_eq!(
            up.removed_fields,
            vec!["FILENAME", "TIME", "CALIBRATION_INFO", "COMMENTS"]
        );
        let stored = String::from_utf8(up.stored_bytes.clone()).unwrap();
        for gone in [
            "FILENAME",
            "TEKSCAN",
            "FraserP10",
            "Thursday",
            "COMMENTS",
            "overground walk",
        ] {
            assert!(!stored.contains(gone), "{name}: {gone} still stored");
        }
        assert!(stored.contains("START_FRAME 1\r\n") && stored.ends_with("@@\r\n"));
        assert_eq!(original.len() - up.stored_bytes.len(), {
            // The removed lines, counted from the file's text (lines 6, 16, 20, 22, 23).
            let text = String::from_utf8(original.clone()).unwrap();
            text.split_inclusive('\n')
                .enumerate()
                .filter(|(i, _)| [5, 15, 19, 21, 22].contains(i))
                .map(|(_, l)| l.len())
                .sum::<usize>()
        });
        let again = read_pressure(&up.stored_bytes, None).unwrap();
        assert_eq!(again.recording, up.recording);
        assert!(again.removed_fields.is_empty());
    }
}

// ---------------------------------------------------------------------------
// Hand-made footscan files.

const FOOTSCAN: &str = "[General]
Description=footscan CadCam export
Date=01/02/2023
Time=10.11.12
UnitDistance=mm
UnitPressure=N/cm2
UnitTime=ms
MinIdx=1
MaxIdx=2
TimeDiff=2
FootSide=L

[Customer]
FirstName=Ann
LastName=Example

[Technical]
MaxSensorsX=64
MaxSensorsY=64
StartSensX=0
StartSensY=0
SensCountX=2
SensCountY=3
LDistX=7.62
LDistY=5.08

[Data]
1.5\t2\t-1
0\t4\t-1

[Data1]
1.5\t0\t-1
0\t4\t-1

[Data2]
0\t2\t-1
0\t-1\t0
";

/// What FOOTSCAN holds, written out by hand.
fn footscan_expected() -> PressureRecording {
    PressureRecording {
        grid: PressureGrid {
            rows: 2,
            cols: 3,
            row_pitch_m: 7.62 / 1000.0,
            col_pitch_m: 5.08 / 1000.0,
            first_cell: (0, 0),
            active: vec![true, true, false, true, true, false],
        },
        times_s: vec![0.0, 0.002],
        frames_pa: vec![
            1.5e4, 0.0, 0.0, 0.0, 4.0e4, 0.0, // [Data1]
            0.0, 2.0e4, 0.0, 0.0, 0.0, 0.0, // [Data2]: -1 at an active cell reads as 0
        ],
        peak_pa: Some(vec![1.5e4, 2.0e4, 0.0, 0.0, 4.0e4, 0.0]),
        placement: SensorPlacement::FloorPlate,
        side: Some(Side::L),
        format: PressureFormat::FootscanApd,
    }
}

#[test]
fn footscan_hand_made_file_reads_as_written_by_hand() {
    let up = read_pressure(FOOTSCAN.as_bytes(), None).unwrap();
    assert_eq!(up.recording, footscan_expected());
    assert_eq!(up.removed_fields, vec!["Date", "Time", "[Customer]"]);
    let stored = String::from_utf8(up.stored_bytes.clone()).unwrap();
    assert!(
        !stored.contains("Ann") && !stored.contains("Example") && !stored.contains("01/02/2023")
    );
    assert_eq!(
        read_pressure(&up.stored_bytes, None).unwrap().recording,
        up.recording
    );
}

#[test]
fn footscan_quirks_read_the_same_recording() {
    let expected = footscan_expected();
    let crlf = FOOTSCAN.replace('\n', "\r\n");
    let trailing_tabs = FOOTSCAN
        .lines()
        .map(|l| {
            if l.contains('\t') {
                format!("{l}\t\t \n")
            } else {
                format!("{l}  \n")
            }
        })
        .collect::<String>();
    let blank_lines = FOOTSCAN
        .replace("\n", "\n\n")
        .replace("[Data]\n\n", "[Data]\n\n\n");
    let bom = format!("\u{feff}{FOOTSCAN}");
    let no_final_newline = FOOTSCAN.trim_end().to_string();
    let decimal_comma = FOOTSCAN.replace("1.5\t", "1,5\t");
    let lower_keys = FOOTSCAN
        .replace("SensCountX", "senscountx")
        .replace("MinIdx", "MINIDX");
    let unknown_section = FOOTSCAN.replace("[Technical]", "[Extra]\nFoo=bar\n\n[Technical]");
    let all_at_once =
        format!("\u{feff}{}", trailing_tabs.replace('\n', "\r\n\r\n")).replace("1.5\t", "1,5\t");
    for (name, text) in [
        ("CRLF", crlf),
        ("trailing tabs and spaces", trailing_tabs),
        ("blank lines everywhere", blank_lines),
        ("UTF-8 BOM", bom),
        ("no final newline", no_final_newline),
        ("decimal comma", decimal_comma),
        ("key case", lower_keys),
        ("unknown section", unknown_section.clone()),
        ("all quirks", all_at_once),
    ] {
        let up = read_pressure(text.as_bytes(), None).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(up.recording, expected, "{name}");
        assert_eq!(
            read_pressure(&up.stored_bytes, None).unwrap().recording,
            expected,
            "{name}"
        );
    }
    let kept = read_pressure(unknown_section.as_bytes(), None)
        .unwrap()
        .stored_bytes;
    assert!(
        String::from_utf8(kept)
            .unwrap()
            .contains("[Extra]\nFoo=bar\n"),
        "unknown sections are stored"
    );
}

#[test]
fn footscan_missing_frame_section_is_an_error_naming_the_frame() {
    // [Data1] absent (MaxIdx=3 so that [Data2] is in range): we never invent frames.
    let text = FOOTSCAN
        .replace("MaxIdx=2", "MaxIdx=3")
        .replace("[Data1]", "[Data3]");
    let e = read_pressure(text.as_bytes(), None).unwrap_err();
    assert_eq!(e.location, Location::Line(31));
    assert!(e.message.contains("missing frame: expected [Data1]"), "{e}");
    // The last frame absent: the file ends early.
    let text = FOOTSCAN.replace("MaxIdx=2", "MaxIdx=3");
    let e = read_pressure(text.as_bytes(), None).unwrap_err();
    assert_eq!(e.location, Location::Line(37));
    assert!(
        e.message
            .contains("ends after 2 of 3 frames; expected [Data3]"),
        "{e}"
    );
}

#[test]
fn units_come_from_the_file_else_the_metadata_and_unknown_units_are_refused() {
    let no_unit = FOOTSCAN.replace("UnitPressure=N/cm2\n", "");
    let kpa = read_pressure(no_unit.as_bytes(), Some("kPa"))
        .unwrap()
        .recording;
    assert_eq!(kpa.frame(0)[0], 1.5e3, "1.5 kPa");
    let mpa = read_pressure(no_unit.as_bytes(), Some("MPa"))
        .unwrap()
        .recording;
    assert_eq!(mpa.frame(0)[0], 1.5e6);
    let pa = read_pressure(no_unit.as_bytes(), Some("Pa"))
        .unwrap()
        .recording;
    assert_eq!(pa.frame(0)[0], 1.5);
    let file_wins = read_pressure(FOOTSCAN.as_bytes(), Some("kPa"))
        .unwrap()
        .recording;
    assert_eq!(
        file_wins.frame(0)[0],
        1.5e4,
        "the file's N/cm2 wins over metadata kPa"
    );
    let e = read_pressure(no_unit.as_bytes(), None).unwrap_err();
    assert!(e.message.contains("no pressure unit"), "{e}");
    let e = read_pressure(no_unit.as_bytes(), Some("psi")).unwrap_err();
    assert_eq!(e.location, Location::File);
    assert!(
        e.message.contains("metadata units 'psi' are unknown"),
        "{e}"
    );
    let e = read_pressure(no_unit.as_bytes(), Some("mPa")).unwrap_err();
    assert!(
        e.message.contains("unknown"),
        "millipascal is not megapascal: {e}"
    );
    let tekscan = String::from_utf8(data("tekscan-asf/FrasP01L.asf"))
        .unwrap()
        .replace("UNITS KPa", "UNITS N/cm2");
    let r = read_pressure(tekscan.as_bytes(), None).unwrap().recording;
    assert_eq!(r.frame(8)[21 * 21 + 8], 303e4, "303 N/cm2");
    let cm = FOOTSCAN.replace("UnitDistance=mm", "UnitDistance=cm");
    assert_eq!(
        read_pressure(cm.as_bytes(), None)
            .unwrap()
            .recording
            .grid
            .row_pitch_m,
        0.0762
    );
}

// ---------------------------------------------------------------------------
// Writer -> reader round trips.

/// A recording the footscan writer can state exactly: values in 0.5 N/cm2
/// steps (as footscan rounds), uniform times from 0, a mask and a window.
fn synthetic(
    rows: usize,
    cols: usize,
    frames: usize,
    rate_hz: f64,
    seed: u64,
) -> PressureRecording {
    let cells = rows * cols;
    let active: Vec<bool> = (0..cells).map(|i| (i as u64 * 7 + seed) % 5 != 0).collect();
    let mut frames_pa = Vec::with_capacity(frames * cells);
    for k in 0..frames {
        for (i, &a) in active.iter().enumerate() {
            let steps = if a {
                (i as u64 * 31 + k as u64 * 17 + seed) % 80
            } else {
                0
            };
            frames_pa.push(steps as f64 * 5000.0);
        }
    }
    let mut rec = PressureRecording {
        grid: PressureGrid {
            rows,
            cols,
            row_pitch_m: 7.62 / 1000.0,
            col_pitch_m: 5.08 / 1000.0,
            first_cell: (3, 5),
            active,
        },
        times_s: (0..frames).map(|k| k as f64 * (1.0 / rate_hz)).collect(),
        frames_pa,
        peak_pa: None,
        placement: SensorPlacement::FloorPlate,
        side: Some(Side::R),
        format: PressureFormat::FootscanApd,
    };
    rec.peak_pa = Some(rec.peak_image_pa());
    rec
}

#[test]
fn footscan_writer_then_reader_gives_the_same_recording() {
    for (rows, cols, frames, rate) in [(2, 3, 2, 500.0), (64, 64, 25, 500.0), (10, 7, 40, 250.0)] {
        let rec = synthetic(rows, cols, frames, rate, 3);
        let mut out = Vec::new();
        write_footscan_apd(&rec, &mut out).unwrap();
        let up = read_pressure(&out, None).unwrap();
        assert_same(&up.recording, &rec, &format!("{rows} x {cols} x {frames}"));
        assert!(up.removed_fields.is_empty());
        assert_eq!(up.stored_bytes, out);
    }
}

#[test]
fn footscan_writer_refuses_what_the_format_cannot_state() {
    let rec = synthetic(2, 3, 3, 500.0, 1);
    let mut bad = rec.clone();
    bad.times_s[2] = 0.0041;
    assert!(
        write_footscan_apd(&bad, &mut Vec::new()).is_err(),
        "uneven times"
    );
    let mut bad = rec.clone();
    bad.times_s = vec![0.5, 0.502, 0.504];
    assert!(
        write_footscan_apd(&bad, &mut Vec::new()).is_err(),
        "first frame not at 0"
    );
    let mut bad = rec.clone();
    bad.frames_pa[1] = f64::NAN;
    assert!(write_footscan_apd(&bad, &mut Vec::new()).is_err(), "NaN");
    let mut bad = rec.clone();
    let inactive = bad.grid.active.iter().position(|a| !a).unwrap();
    bad.frames_pa[inactive] = 1.0e4;
    assert!(
        write_footscan_apd(&bad, &mut Vec::new()).is_err(),
        "load on an inactive cell"
    );
    let mut bad = rec.clone();
    bad.frames_pa.pop();
    assert!(
        write_footscan_apd(&bad, &mut Vec::new()).is_err(),
        "short frames"
    );
    let mut bad = rec;
    bad.times_s.truncate(1);
    bad.frames_pa.truncate(6);
    assert!(
        write_footscan_apd(&bad, &mut Vec::new()).is_err(),
        "one frame"
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// Any non-negative pressures round-trip through the N/cm2 text to
    /// within one rounding of the unit conversion (relative 1e-15).
    #[test]
    fn footscan_round_trip_of_arbitrary_pressures(
        rows in 1usize..6, cols in 1usize..6, frames in 2usize..5,
        values in proptest::collection::vec(0.0f64..2.0e6, 150),
        mask in proptest::collection::vec(any::<bool>(), 36),
        dt_ms in 1u32..20,
    ) {
        let cells = rows * cols;
        let active: Vec<bool> = mask[..cells].to_vec();
        let frames_pa: Vec<f64> = (0..frames * cells)
            .map(|i| if active[i % cells] { values[i % values.len()] } else { 0.0 })
            .collect();
        let dt = dt_ms as f64 / 1000.0;
        let mut rec = PressureRecording {
            grid: PressureGrid { rows, cols, row_pitch_m: 0.00762, col_pitch_m: 0.00508, first_cell: (0, 0), active },
            times_s: (0..frames).map(|k| k as f64 * dt).collect(),
            frames_pa,
            peak_pa: None,
            placement: SensorPlacement::FloorPlate,
            side: None,
            format: PressureFormat::FootscanApd,
        };
        rec.peak_pa = Some(rec.peak_image_pa());
        let mut out = Vec::new();
        write_footscan_apd(&rec, &mut out).unwrap();
        let back = read_pressure(&out, None).unwrap().recording;
        prop_assert_eq!(&back.grid, &rec.grid);
        prop_assert_eq!(back.frame_count(), frames);
        for (a, b) in back.frames_pa.iter().zip(&rec.frames_pa) {
            prop_assert!(close(*a, *b, 1e-15), "{} vs {}", a, b);
        }
        for (a, b) in back.times_s.iter().zip(&rec.times_s) {
            prop_assert!(close(*a, *b, 1e-15));
        }
    }
}

// ---------------------------------------------------------------------------
// Malformed variants: each a located error, none a panic.

/// `base` with line `n` (1-based) replaced by `with` (`None` deletes it).
fn replace_line(base: &str, n: usize, with: Option<&str>) -> Vec<u8> {
    let mut out = String::new();
    for (i, l) in base.split_inclusive('\n').enumerate() {
        if i + 1 == n {
            if let Some(w) = with {
                out.push_str(w);
                out.push('\n');
            }
        } else {
            out.push_str(l);
        }
    }
    out.into_bytes()
}

/// `base` with `text` inserted as a new line after line `n`.
fn insert_after(base: &str, n: usize, text: &str) -> Vec<u8> {
    let mut out = String::new();
    for (i, l) in base.split_inclusive('\n').enumerate() {
        out.push_str(l);
        if i + 1 == n {
            out.push_str(text);
            out.push('\n');
        }
    }
    out.into_bytes()
}

/// The first `n` lines of `base`.
fn first_lines(base: &str, n: usize) -> Vec<u8> {
    base.split_inclusive('\n')
        .take(n)
        .collect::<String>()
        .into_bytes()
}

fn with_bytes(base: &str, n: usize, bytes: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    for (i, l) in base.split_inclusive('\n').enumerate() {
        if i + 1 == n {
            out.extend_from_slice(bytes);
            out.push(b'\n');
        } else {
            out.extend_from_slice(l.as_bytes());
        }
    }
    out
}

/// Each case: a name, the bytes, the line the error must name, and a
/// fragment the message must contain.
type Case = (&'static str, Vec<u8>, usize, &'static str);

fn check_cases(format: &str, cases: Vec<Case>, units: Option<&str>) {
    assert!(
        cases.len() >= 20,
        "{format}: only {} malformed variants",
        cases.len()
    );
    for (name, bytes, line, fragment) in cases {
        let e: ParseError = match read_pressure(&bytes, units) {
            Ok(_) => panic!("{format} / {name}: accepted"),
            Err(e) => e,
        };
        assert_eq!(e.location, Location::Line(line), "{format} / {name}: {e}");
        assert!(
            e.message.contains(fragment),
            "{format} / {name}: {e:?} lacks {fragment:?}"
        );
    }
}

#[test]
fn footscan_malformed_variants_give_located_errors() {
    let b = FOOTSCAN;
    let cases: Vec<Case> = vec![
        (
            "truncated after a frame header",
            first_lines(b, 35),
            35,
            "[Data2] ended after 0 rows",
        ),
        (
            "truncated mid-row",
            replace_line(b, 37, Some("0\t-1")),
            37,
            "2 values; expected SensCountY = 3",
        ),
        (
            "truncated before the last frame",
            replace_line(b, 9, Some("MaxIdx=3")),
            37,
            "ends after 2 of 3 frames",
        ),
        (
            "missing frame",
            replace_line(
                &String::from_utf8(replace_line(b, 9, Some("MaxIdx=3"))).unwrap(),
                35,
                Some("[Data3]"),
            ),
            35,
            "missing frame: expected [Data2]",
        ),
        (
            "duplicate frame",
            replace_line(b, 35, Some("[Data1]")),
            35,
            "duplicate or out-of-order",
        ),
        (
            "frame outside the range",
            replace_line(b, 35, Some("[Data9]")),
            35,
            "outside MinIdx=1..MaxIdx=2",
        ),
        (
            "extra row",
            insert_after(b, 29, "0\t0\t-1"),
            30,
            "already has SensCountX = 2 rows",
        ),
        (
            "missing row",
            replace_line(b, 29, None),
            30,
            "[Data] ended after 1 rows",
        ),
        (
            "extra value",
            replace_line(b, 28, Some("1.5\t2\t-1\t7")),
            28,
            "more than SensCountY = 3 values (4 found)",
        ),
        (
            "bad number",
            replace_line(b, 32, Some("1.5\tx\t-1")),
            32,
            "value 2: expected a number",
        ),
        (
            "NaN",
            replace_line(b, 32, Some("NaN\t0\t-1")),
            32,
            "value 1: expected a finite number",
        ),
        (
            "infinity",
            replace_line(b, 32, Some("1.5\t0\tinf")),
            32,
            "value 3: expected a finite number",
        ),
        (
            "negative",
            replace_line(b, 32, Some("1.5\t-3\t-1")),
            32,
            "value 2: negative pressure",
        ),
        (
            "empty value",
            replace_line(b, 32, Some("1.5\t\t-1")),
            32,
            "value 2 is empty",
        ),
        (
            "huge grid",
            replace_line(
                &String::from_utf8(replace_line(b, 22, Some("SensCountX=100000"))).unwrap(),
                23,
                Some("SensCountY=100000"),
            ),
            23,
            "too large; expected at most 1000000 cells",
        ),
        (
            "huge frame count",
            replace_line(b, 9, Some("MaxIdx=100000000")),
            9,
            "too large; expected at most 50000000 values",
        ),
        (
            "MaxIdx below MinIdx",
            replace_line(b, 9, Some("MaxIdx=0")),
            9,
            "below MinIdx",
        ),
        (
            "zero TimeDiff",
            replace_line(b, 10, Some("TimeDiff=0")),
            10,
            "TimeDiff: expected a number > 0",
        ),
        (
            "bad TimeDiff",
            replace_line(b, 10, Some("TimeDiff=abc")),
            10,
            "TimeDiff: expected a number",
        ),
        (
            "unknown units",
            replace_line(b, 6, Some("UnitPressure=psi")),
            6,
            "unknown pressure unit 'psi'",
        ),
        (
            "unknown time unit",
            replace_line(b, 7, Some("UnitTime=h")),
            7,
            "UnitTime: expected ms, s or us",
        ),
        (
            "missing SensCountY",
            replace_line(b, 23, None),
            26,
            "missing SensCountY=",
        ),
        (
            "bad SensCountX",
            replace_line(b, 22, Some("SensCountX=two")),
            22,
            "SensCountX: expected a whole number",
        ),
        (
            "negative pitch",
            replace_line(b, 24, Some("LDistX=-7.62")),
            24,
            "LDistX: expected a number > 0",
        ),
        (
            "bad foot side",
            replace_line(b, 11, Some("FootSide=X")),
            11,
            "FootSide: expected L or R",
        ),
        (
            "load at a never-loaded cell",
            replace_line(b, 33, Some("0\t4\t3")),
            33,
            "never loaded",
        ),
        (
            "binary garbage in the header",
            with_bytes(b, 2, b"\x00\x01\xff\xfe=\x80"),
            2,
            "expected UTF-8 or ASCII text",
        ),
        (
            "window off the plate",
            replace_line(b, 20, Some("StartSensX=63")),
            18,
            "does not fit on the plate",
        ),
        (
            "duplicate key",
            replace_line(b, 12, Some("UnitPressure=kPa")),
            12,
            "duplicate key UnitPressure",
        ),
        (
            "second peak image",
            replace_line(b, 35, Some("[Data]")),
            35,
            "a second [Data] section",
        ),
        (
            "line without =",
            replace_line(b, 12, Some("just some words")),
            12,
            "expected key=value",
        ),
        (
            "bad section name",
            replace_line(b, 31, Some("[DataX]")),
            31,
            "expected [Data] or [Data<frame number>]",
        ),
        (
            "no data at all",
            first_lines(b, 26),
            26,
            "without a [Data] section",
        ),
    ];
    check_cases("footscan APD", cases, None);
}

#[test]
fn pedcad_malformed_variants_of_the_real_file_give_located_errors() {
    let real = String::from_utf8(data("zebris-apd/MDwalk2.apd")).unwrap();
    let b = real.as_str();
    // Lines 25..56 are the 32 rows of 15 values.
    let cases: Vec<Case> = vec![
        (
            "truncated mid-block",
            first_lines(b, 40),
            40,
            "[Data] ended after 16 rows; expected SensCountX = 32",
        ),
        (
            "truncated mid-row",
            replace_line(b, 56, Some("-1\t-1\t-1")),
            56,
            "3 values; expected SensCountY = 15",
        ),
        (
            "truncated in the header",
            first_lines(b, 18),
            18,
            "without a [Data] section",
        ),
        (
            "extra row",
            format!("{b}0\t0\t0\t0\t0\t0\t0\t0\t0\t0\t0\t0\t0\t0\t0\n").into_bytes(),
            57,
            "already has SensCountX = 32 rows",
        ),
        (
            "extra value",
            replace_line(
                b,
                30,
                Some("-1\t6.0\t22.5\t28.0\t28.0\t27.5\t21.5\t5.5\t-1\t-1\t-1\t-1\t-1\t-1\t-1\t-1"),
            ),
            30,
            "more than SensCountY = 15",
        ),
        (
            "bad number",
            replace_line(
                b,
                30,
                Some("-1\t6.0\t22.5\t28.0\t28.O\t27.5\t21.5\t5.5\t-1\t-1\t-1\t-1\t-1\t-1\t-1"),
            ),
            30,
            "value 5: expected a number, found '28.O'",
        ),
        (
            "negative",
            replace_line(
                b,
                30,
                Some("-1\t6.0\t-22.5\t28.0\t28.0\t27.5\t21.5\t5.5\t-1\t-1\t-1\t-1\t-1\t-1\t-1"),
            ),
            30,
            "value 3: negative pressure",
        ),
        (
            "NaN",
            replace_line(
                b,
                30,
                Some("-1\tnan\t22.5\t28.0\t28.0\t27.5\t21.5\t5.5\t-1\t-1\t-1\t-1\t-1\t-1\t-1"),
            ),
            30,
            "value 2: expected a finite number",
        ),
        (
            "rows declared too many",
            replace_line(b, 19, Some("SensCountX=33")),
            56,
            "ended after 32 rows; expected SensCountX = 33",
        ),
        (
            "cols declared too few",
            replace_line(b, 20, Some("SensCountY=14")),
            25,
            "more than SensCountY = 14 values (15 found)",
        ),
        (
            "cols declared zero",
            replace_line(b, 20, Some("SensCountY=0")),
            20,
            "expected at least 1 x 1",
        ),
        (
            "huge grid",
            replace_line(b, 19, Some("SensCountX=99999999999")),
            20,
            "too large",
        ),
        (
            "negative count",
            replace_line(b, 19, Some("SensCountX=-32")),
            19,
            "SensCountX: expected a whole number >= 0",
        ),
        (
            "missing LDistY",
            replace_line(b, 22, None),
            21,
            "missing LDistY=",
        ),
        (
            "pitch not a number",
            replace_line(b, 21, Some("LDistX=8,46591")),
            21,
            "LDistX: expected a number",
        ),
        (
            "pitch infinite",
            replace_line(b, 21, Some("LDistX=inf")),
            21,
            "LDistX: expected a finite number",
        ),
        (
            "unknown pressure unit",
            replace_line(b, 7, Some("UnitPressure=kg/cm2")),
            7,
            "unknown pressure unit",
        ),
        (
            "unknown distance unit",
            replace_line(b, 6, Some("UnitDistance=ft")),
            6,
            "UnitDistance: unknown unit",
        ),
        (
            "window off the plate",
            replace_line(b, 17, Some("StartSensX=330")),
            15,
            "does not fit on the plate",
        ),
        (
            "window offset overflows",
            replace_line(
                &String::from_utf8(replace_line(b, 15, None)).unwrap(),
                16,
                Some("StartSensX=18446744073709551615"),
            ),
            16,
            "StartSensX: offset 18446744073709551615 is too large",
        ),
        (
            "bad window offset",
            replace_line(b, 18, Some("StartSensY=eight")),
            18,
            "StartSensY: expected a whole number",
        ),
        (
            "frames without a range",
            format!("{b}\n[Data1]\n").into_bytes(),
            58,
            "no MinIdx/MaxIdx",
        ),
        (
            "MinIdx without MaxIdx",
            insert_after(b, 7, "MinIdx=1"),
            8,
            "MinIdx without MaxIdx",
        ),
        (
            "binary garbage row",
            with_bytes(b, 30, b"\x89PNG\r\n\x1a\n\x00\x00"),
            30,
            "value 1: expected a number",
        ),
        (
            "a second [Data]",
            format!("{b}[Data]\n").into_bytes(),
            57,
            "a second [Data] section",
        ),
        (
            "text before any section",
            format!("hello\n{b}").into_bytes(),
            1,
            "unrecognised pressure file",
        ),
    ];
    check_cases("pedcad APD", cases, None);
}

const ASF: &str = "DATA_TYPE MOVIE\r
VERSION Tekscan Pressure Measurement System 6.33\r
FILENAME C:\\TEKSCAN\\x.fsx\r
SENSOR_TYPE FSCAN\r
ROWS 3\r
COLS 4\r
ROW_SPACING 5.08 mm\r
COL_SPACING 7.62 mm\r
SECONDS_PER_FRAME 0.032\r
TIME Thursday, 16 February 2017 11:26:22 a.m.\r
COMMENTS:\r
overground walk p10\r
START_FRAME 1\r
END_FRAME 2\r
UNITS KPa\r
MIRROR_ROW 0\r
MIRROR_COL 0\r
ASCII_DATA @@\r
\r
Frame 1\r
B,0,12,B\r
0,30,40,B\r
B,5,0,B\r
\r
Frame 2\r
B,1,2,B\r
3,4,5,B\r
B,6,7,B\r
\r
@@\r
";

#[test]
fn tekscan_hand_made_file_reads_as_written_by_hand() {
    let up = read_pressure(ASF.as_bytes(), None).unwrap();
    let expected = PressureRecording {
        grid: PressureGrid {
            rows: 3,
            cols: 4,
            row_pitch_m: 0.00508,
            col_pitch_m: 0.00762,
            first_cell: (0, 0),
            active: vec![
                false, true, true, false, true, true, true, false, false, true, true, false,
            ],
        },
        times_s: vec![0.0, 0.032],
        frames_pa: [
            0., 0., 12., 0., 0., 30., 40., 0., 0., 5., 0., 0., 0., 1., 2., 0., 3., 4., 5., 0., 0.,
            6., 7., 0.,
        ]
        .iter()
        .map(|k| k * 1e3)
        .collect(),
        peak_pa: None,
        placement: SensorPlacement::InShoe,
        side: None,
        format: PressureFormat::TekscanAsf,
    };
    assert_eq!(up.recording, expected);
    assert_eq!(up.removed_fields, vec!["FILENAME", "TIME", "COMMENTS"]);
    // LF endings and a trailing comma per row are read the same.
    let lf = ASF.replace("\r\n", "\n").replace(",B\n", ",B,\n");
    assert_eq!(
        read_pressure(lf.as_bytes(), None).unwrap().recording,
        expected
    );
    // Without START_FRAME / END_FRAME the frames are counted.
    let undeclared = ASF
        .replace("START_FRAME 1\r\n", "")
        .replace("END_FRAME 2\r\n", "");
    assert_eq!(
        read_pressure(undeclared.as_bytes(), None)
            .unwrap()
            .recording,
        expected
    );
    // A mat sensor is a floor plate.
    let mat = ASF.replace("SENSOR_TYPE FSCAN", "SENSOR_TYPE HRMAT");
    assert_eq!(
        read_pressure(mat.as_bytes(), None)
            .unwrap()
            .recording
            .placement,
        SensorPlacement::FloorPlate
    );
}

#[test]
fn tekscan_malformed_variants_give_located_errors() {
    let b = &ASF.replace("\r\n", "\n");
    let cases: Vec<Case> = vec![
        (
            "closing @@ missing",
            replace_line(b, 30, None),
            29,
            "without the closing @@",
        ),
        (
            "truncated in a frame",
            first_lines(b, 27),
            27,
            "ends inside Frame 2",
        ),
        (
            "truncated in the header",
            first_lines(b, 12),
            12,
            "ends in the header",
        ),
        (
            "zero rows",
            replace_line(b, 5, Some("ROWS 0")),
            6,
            "expected at least 1 x 1",
        ),
        (
            "huge grid",
            replace_line(b, 5, Some("ROWS 1000000")),
            6,
            "too large; expected at most 1000000 cells",
        ),
        (
            "huge frame count",
            replace_line(b, 14, Some("END_FRAME 100000000")),
            14,
            "too large",
        ),
        (
            "fewer frames than declared",
            replace_line(b, 14, Some("END_FRAME 3")),
            30,
            "2 frames found",
        ),
        (
            "more frames than declared",
            replace_line(b, 14, Some("END_FRAME 1")),
            25,
            "beyond END_FRAME",
        ),
        (
            "frame range overflows",
            replace_line(
                &String::from_utf8(replace_line(b, 13, Some("START_FRAME 0"))).unwrap(),
                14,
                Some("END_FRAME 18446744073709551615"),
            ),
            14,
            "frame range too large",
        ),
        (
            "END before START",
            replace_line(b, 14, Some("END_FRAME 0")),
            14,
            "before START_FRAME",
        ),
        (
            "skipped frame",
            replace_line(b, 25, Some("Frame 3")),
            25,
            "expected Frame 2",
        ),
        (
            "wrong first frame",
            replace_line(b, 20, Some("Frame 0")),
            20,
            "expected Frame 1",
        ),
        (
            "bad frame line",
            replace_line(b, 20, Some("Frame one")),
            20,
            "expected `Frame <number>`",
        ),
        (
            "short row",
            replace_line(b, 22, Some("0,30,40")),
            22,
            "3 values; expected COLS = 4",
        ),
        (
            "long row",
            replace_line(b, 22, Some("0,30,40,B,9")),
            22,
            "more than COLS = 4 values (5 found)",
        ),
        (
            "bad number",
            replace_line(b, 27, Some("x,4,5,B")),
            27,
            "value 1: expected a number",
        ),
        (
            "negative",
            replace_line(b, 27, Some("-3,4,5,B")),
            27,
            "value 1: negative pressure",
        ),
        (
            "-1",
            replace_line(b, 27, Some("-1,4,5,B")),
            27,
            "value 1 is -1",
        ),
        (
            "NaN",
            replace_line(b, 27, Some("3,NaN,5,B")),
            27,
            "value 2: expected a finite number",
        ),
        (
            "mask changes",
            replace_line(b, 26, Some("0,1,2,B")),
            26,
            "value 1 is a number here but B in Frame 1",
        ),
        (
            "unknown units",
            replace_line(b, 15, Some("UNITS psi")),
            15,
            "unknown pressure unit 'psi'",
        ),
        (
            "raw units",
            replace_line(b, 15, Some("UNITS Raw")),
            15,
            "unknown pressure unit",
        ),
        (
            "zero frame interval",
            replace_line(b, 9, Some("SECONDS_PER_FRAME 0")),
            9,
            "expected > 0",
        ),
        (
            "spacing without unit",
            replace_line(b, 7, Some("ROW_SPACING 5.08")),
            7,
            "a number and a unit",
        ),
        (
            "spacing unknown unit",
            replace_line(b, 7, Some("ROW_SPACING 5.08 furlong")),
            7,
            "unknown unit 'furlong'",
        ),
        (
            "mirrored",
            replace_line(b, 16, Some("MIRROR_ROW 1")),
            16,
            "mirrored exports are not read",
        ),
        (
            "no ASCII_DATA",
            replace_line(b, 18, None),
            29,
            "ends in the header",
        ),
        ("missing ROWS", replace_line(b, 5, None), 17, "missing ROWS"),
        (
            "content after @@",
            format!("{b}Frame 3\n").into_bytes(),
            31,
            "content after the closing @@",
        ),
        (
            "row before any frame",
            replace_line(b, 20, None),
            20,
            "expected `Frame <number>` or @@",
        ),
        (
            "extra row",
            insert_after(b, 23, "B,1,1,B"),
            24,
            "already has ROWS = 3 rows",
        ),
        (
            "duplicate key",
            replace_line(b, 4, Some("ROWS 4")),
            5,
            "duplicate ROWS (first on line 4)",
        ),
        (
            "bad ASCII_DATA",
            replace_line(b, 18, Some("ASCII_DATA ##")),
            18,
            "ASCII_DATA: expected @@",
        ),
        (
            "binary garbage row",
            with_bytes(b, 22, b"\x00\xff\x13,\x01"),
            22,
            "value 1: expected a number",
        ),
        (
            "no frames",
            replace_line(
                &String::from_utf8(first_lines(b, 19)).unwrap(),
                19,
                Some("@@"),
            ),
            19,
            "no frames",
        ),
    ];
    check_cases("Tekscan ASF", cases, None);
    // Truncating the real file anywhere inside the frames is a located error.
    let real = String::from_utf8(data("tekscan-asf/FrasP01L.asf")).unwrap();
    for cut in [31, 32, 92, 93, 5000, 12739] {
        let e = read_pressure(&first_lines(&real, cut), None).unwrap_err();
        assert_eq!(e.location, Location::Line(cut), "cut at {cut}: {e}");
        assert!(e.message.contains("truncated file?"), "{e}");
    }
}

const CSV: &str = "podokin-pressure-csv,1
# trial note: free text
units,kPa
rows,2
cols,3
row_pitch_m,0.00762
col_pitch_m,0.00508
first_cell,1,2
placement,floor_plate
side,R
peak,10,20,-1,0,40,-1
frames
0,10,0,-1,0,40,-1
0.002,0,20,-1,0,0,-1
";

const JSON: &str = r#"{
  "podokin_pressure": 1,
  "units": "kPa",
  "rows": 2,
  "cols": 3,
  "row_pitch_m": 0.00762,
  "col_pitch_m": 0.00508,
  "first_cell": [1, 2],
  "placement": "floor_plate",
  "side": "R",
  "peak": [10, 20, -1, 0, 40, -1],
  "times_s": [0, 0.002],
  "frames": [
    [10, 0, -1, 0, 40, -1],
    [0, 20, -1, 0, 0, -1]
  ]
}
"#;

fn plain_expected(format: PressureFormat) -> PressureRecording {
    PressureRecording {
        grid: PressureGrid {
            rows: 2,
            cols: 3,
            row_pitch_m: 0.00762,
            col_pitch_m: 0.00508,
            first_cell: (1, 2),
            active: vec![true, true, false, true, true, false],
        },
        times_s: vec![0.0, 0.002],
        frames_pa: vec![
            10e3, 0.0, 0.0, 0.0, 40e3, 0.0, 0.0, 20e3, 0.0, 0.0, 0.0, 0.0,
        ],
        peak_pa: Some(vec![10e3, 20e3, 0.0, 0.0, 40e3, 0.0]),
        placement: SensorPlacement::FloorPlate,
        side: Some(Side::R),
        format,
    }
}

#[test]
fn podokin_csv_and_json_read_as_documented() {
    let csv = read_pressure(CSV.as_bytes(), None).unwrap();
    assert_eq!(csv.recording, plain_expected(PressureFormat::PodokinCsv));
    assert_eq!(csv.removed_fields, vec!["# comment"]);
    assert!(!String::from_utf8(csv.stored_bytes.clone())
        .unwrap()
        .contains("trial note"));
    assert_eq!(
        read_pressure(&csv.stored_bytes, None).unwrap().recording,
        csv.recording
    );
    let crlf = CSV.replace('\n', "\r\n");
    assert_eq!(
        read_pressure(crlf.as_bytes(), None).unwrap().recording,
        csv.recording
    );
    let json = read_pressure(JSON.as_bytes(), None).unwrap();
    assert_eq!(json.recording, plain_expected(PressureFormat::PodokinJson));
    assert_eq!(json.stored_bytes, JSON.as_bytes());
    // Units from the metadata when the file has none.
    let no_units = CSV.replace("units,kPa\n", "");
    let r = read_pressure(no_units.as_bytes(), Some("N/cm2"))
        .unwrap()
        .recording;
    assert_eq!(r.peak_pa.unwrap()[0], 10e4);
    let no_units = JSON.replace("  \"units\": \"kPa\",\n", "");
    let r = read_pressure(no_units.as_bytes(), Some("MPa"))
        .unwrap()
        .recording;
    assert_eq!(r.peak_pa.unwrap()[0], 10e6);
    // Peak only.
    let peak_only = CSV.split("frames\n").next().unwrap();
    let r = read_pressure(peak_only.as_bytes(), None).unwrap().recording;
    assert_eq!((r.frame_count(), r.peak_pa.is_some()), (0, true));
}

#[test]
fn podokin_csv_malformed_variants_give_located_errors() {
    let b = CSV;
    let cases: Vec<Case> = vec![
        (
            "wrong magic",
            replace_line(b, 1, Some("podokin-pressure-csv,2")),
            1,
            "expected the first line podokin-pressure-csv,1",
        ),
        (
            "not our CSV",
            replace_line(b, 1, Some("time,a,b")),
            1,
            "unrecognised pressure file",
        ),
        (
            "zero rows",
            replace_line(b, 4, Some("rows,0")),
            5,
            "expected at least 1 x 1",
        ),
        (
            "huge grid",
            replace_line(
                &String::from_utf8(replace_line(b, 4, Some("rows,100000"))).unwrap(),
                5,
                Some("cols,100000"),
            ),
            5,
            "too large",
        ),
        (
            "rows not a number",
            replace_line(b, 4, Some("rows,x")),
            4,
            "rows: expected a whole number",
        ),
        (
            "unknown key",
            replace_line(b, 9, Some("patient,Ann")),
            9,
            "unknown key 'patient'",
        ),
        (
            "duplicate key",
            replace_line(b, 9, Some("rows,2")),
            9,
            "duplicate key 'rows'",
        ),
        (
            "zero pitch",
            replace_line(b, 6, Some("row_pitch_m,0")),
            6,
            "row_pitch_m: expected a pitch > 0",
        ),
        (
            "pitch not a number",
            replace_line(b, 6, Some("row_pitch_m,abc")),
            6,
            "row_pitch_m: expected a number",
        ),
        (
            "unknown units",
            replace_line(b, 3, Some("units,psi")),
            3,
            "unknown pressure unit 'psi'",
        ),
        (
            "no units anywhere",
            replace_line(b, 3, None),
            9,
            "no pressure unit",
        ),
        (
            "missing cols",
            replace_line(b, 5, None),
            10,
            "missing key cols",
        ),
        (
            "peak too short",
            replace_line(b, 11, Some("peak,10,20,-1")),
            11,
            "3 values; expected rows * cols = 6",
        ),
        (
            "frame too long",
            replace_line(b, 13, Some("0,10,0,-1,0,40,-1,5")),
            13,
            "more than rows * cols = 6 values (7 found)",
        ),
        (
            "time not increasing",
            replace_line(b, 14, Some("0,0,20,-1,0,0,-1")),
            14,
            "not after the previous frame",
        ),
        (
            "time NaN",
            replace_line(b, 14, Some("NaN,0,20,-1,0,0,-1")),
            14,
            "time_s (value 1): expected a finite number",
        ),
        (
            "negative value",
            replace_line(b, 13, Some("0,10,-5,-1,0,40,-1")),
            13,
            "value 3: negative pressure",
        ),
        (
            "-1 at an active cell",
            replace_line(b, 14, Some("0.002,-1,20,-1,0,0,-1")),
            14,
            "value 2 is -1 but that cell is active on line 11",
        ),
        (
            "load at an inactive cell",
            replace_line(b, 14, Some("0.002,0,20,7,0,0,-1")),
            14,
            "value 4 is a pressure but that cell is -1",
        ),
        (
            "truncated in the header",
            first_lines(b, 10),
            10,
            "ends in the header",
        ),
        (
            "truncated mid-line",
            replace_line(b, 14, Some("0.002,0,20")),
            14,
            "2 values; expected rows * cols = 6",
        ),
        (
            "bad side",
            replace_line(b, 10, Some("side,left")),
            10,
            "side: expected L or R",
        ),
        (
            "bad placement",
            replace_line(b, 9, Some("placement,wall")),
            9,
            "placement: expected floor_plate or in_shoe",
        ),
        (
            "huge first_cell",
            replace_line(b, 8, Some("first_cell,1,99999999999")),
            8,
            "first_cell: offset 99999999999 is too large",
        ),
        (
            "bad first_cell",
            replace_line(b, 8, Some("first_cell,1")),
            8,
            "first_cell: expected two whole numbers",
        ),
        (
            "key after the peak",
            insert_after(
                &String::from_utf8(replace_line(b, 10, None)).unwrap(),
                10,
                "side,R",
            ),
            11,
            "after the peak line",
        ),
        (
            "bad number in a frame",
            replace_line(b, 13, Some("0,1x,0,-1,0,40,-1")),
            13,
            "value 2: expected a number",
        ),
        (
            "second peak line",
            insert_after(b, 11, "peak,10,20,-1,0,40,-1"),
            12,
            "a second peak line",
        ),
        (
            "frames line with values",
            replace_line(b, 12, Some("frames,1")),
            12,
            "expected the line `frames` alone",
        ),
        (
            "binary garbage",
            with_bytes(b, 13, b"\xff\xfe\x00,1"),
            13,
            "expected UTF-8 or ASCII text",
        ),
        (
            "empty frame line",
            replace_line(b, 14, Some("0.002,")),
            14,
            "no values; expected rows * cols = 6",
        ),
        (
            "empty value",
            replace_line(b, 14, Some("0.002,0,,-1,0,0,-1")),
            14,
            "value 3: expected a number, found ''",
        ),
    ];
    check_cases("podokin CSV", cases, None);
}

#[test]
fn podokin_json_malformed_variants_give_located_errors() {
    let b = JSON;
    let cases: Vec<Case> = vec![
        ("truncated", first_lines(b, 15), 15, "EOF while parsing"),
        (
            "syntax error",
            replace_line(b, 4, Some("  \"rows\": ,")),
            4,
            "expected value",
        ),
        (
            "zero rows",
            replace_line(b, 4, Some("  \"rows\": 0,")),
            5,
            "expected at least 1 x 1",
        ),
        (
            "huge grid",
            replace_line(
                &String::from_utf8(replace_line(b, 4, Some("  \"rows\": 100000,"))).unwrap(),
                5,
                Some("  \"cols\": 100000,"),
            ),
            5,
            "too large",
        ),
        (
            "negative rows",
            replace_line(b, 4, Some("  \"rows\": -2,")),
            4,
            "rows: invalid value",
        ),
        (
            "rows a string",
            replace_line(b, 4, Some("  \"rows\": \"Ann Example\",")),
            4,
            "rows: invalid type: string \"...\"",
        ),
        (
            "unknown field",
            insert_after(b, 1, "  \"patient\": \"Ann\","),
            2,
            "unknown field `patient`",
        ),
        (
            "wrong version",
            replace_line(b, 2, Some("  \"podokin_pressure\": 2,")),
            2,
            "version 2; expected 1",
        ),
        (
            "no version",
            replace_line(b, 2, None),
            1,
            "missing key \"podokin_pressure\"",
        ),
        (
            "missing rows",
            replace_line(b, 4, None),
            1,
            "missing key \"rows\"",
        ),
        (
            "unknown units",
            replace_line(b, 3, Some("  \"units\": \"psi\",")),
            3,
            "unknown pressure unit 'psi'",
        ),
        (
            "zero pitch",
            replace_line(b, 6, Some("  \"row_pitch_m\": 0,")),
            6,
            "row_pitch_m: expected a pitch > 0",
        ),
        (
            "huge first_cell",
            replace_line(b, 8, Some("  \"first_cell\": [1, 18446744073709551615],")),
            8,
            "first_cell: offset 18446744073709551615 is too large",
        ),
        (
            "short first_cell",
            replace_line(b, 8, Some("  \"first_cell\": [1],")),
            8,
            "first_cell: invalid length 1",
        ),
        (
            "bad placement",
            replace_line(b, 9, Some("  \"placement\": \"wall\",")),
            9,
            "placement: expected floor_plate or in_shoe",
        ),
        (
            "bad side",
            replace_line(b, 10, Some("  \"side\": \"X\",")),
            10,
            "side: expected L or R",
        ),
        (
            "peak too short",
            replace_line(b, 11, Some("  \"peak\": [10, 20],")),
            11,
            "peak has 2 values; expected rows * cols = 6",
        ),
        (
            "peak negative",
            replace_line(b, 11, Some("  \"peak\": [10, -20, -1, 0, 40, -1],")),
            11,
            "peak value 2: -20",
        ),
        (
            "frame too short",
            replace_line(b, 15, Some("    [0, 20, -1, 0, 0]")),
            15,
            "frame 1 has 5 values",
        ),
        (
            "times and frames disagree",
            replace_line(b, 12, Some("  \"times_s\": [0],")),
            13,
            "2 frames but 1 times_s",
        ),
        (
            "times not increasing",
            replace_line(b, 12, Some("  \"times_s\": [0, 0],")),
            15,
            "not after the previous frame",
        ),
        (
            "-1 at an active cell",
            replace_line(b, 15, Some("    [-1, 20, -1, 0, 0, -1]")),
            15,
            "value 1 is -1 but that cell is active on line 11",
        ),
        (
            "load at an inactive cell",
            replace_line(b, 15, Some("    [0, 20, 3, 0, 0, -1]")),
            15,
            "value 3 is a pressure but that cell is -1",
        ),
        (
            "binary garbage",
            with_bytes(b, 5, b"  \"cols\": \xff\xfe,"),
            5,
            "expected UTF-8 JSON text",
        ),
        (
            "number out of range",
            replace_line(b, 11, Some("  \"peak\": [1e999, 20, -1, 0, 40, -1],")),
            11,
            "peak: number out of range",
        ),
        (
            "frames not an array",
            replace_line(&String::from_utf8(first_lines(b, 12)).unwrap(), 13, None),
            12,
            "EOF while parsing",
        ),
        (
            "frames a number",
            format!(
                "{}  \"frames\": 3\n}}\n",
                String::from_utf8(first_lines(b, 12)).unwrap()
            )
            .into_bytes(),
            13,
            "frames: invalid type: integer `3`",
        ),
        (
            "NaN literal",
            replace_line(b, 6, Some("  \"row_pitch_m\": NaN,")),
            6,
            "expected value",
        ),
        (
            "duplicate key",
            insert_after(b, 4, "  \"rows\": 2,"),
            5,
            "duplicate field `rows`",
        ),
    ];
    check_cases("podokin JSON", cases, None);
}

#[test]
fn content_not_a_pressure_file_is_refused_at_line_1() {
    for (bytes, fragment) in [
        (&b""[..], "empty file"),
        (b"\n\n  \n", "empty file"),
        (
            b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR",
            "unrecognised pressure file",
        ),
        (b"\xff\xfe[\x00G\x00", "UTF-16"),
        (b"PK\x03\x04\x14\x00", "unrecognised pressure file"),
        (b"time,a,b\n0,1,2\n", "unrecognised pressure file"),
    ] {
        let e = read_pressure(bytes, None).unwrap_err();
        assert_eq!(e.location, Location::Line(1), "{bytes:?}: {e}");
        assert!(e.message.contains(fragment), "{e}");
    }
}

// ---------------------------------------------------------------------------
// Novel emed ASCII list (tests/data/novel-emed/emed_test.lst: Telfer/pressuRe,
// `inst/extdata/`, MIT). Facts read off the file's text: 106 pages of 67
// lines (page k starts on line 2 + 67 (k - 1)); each page's window is plate
// rows 30-83 (lines 13-66 of page 1) and columns 26-47 (line 12); sensor
// 0.500 x 0.500 cm, 0.25 cm², 10.0 ms per picture (lines 5, 7); picture 1,
// row 80 (line 63): columns 28-34 hold 15, 45, 50, 55, 50, 45, 35 kPa and
// the row force is 7.38 N; picture 62's total force is 818.63 N.

/// A recording's format, grid size (rows, cols), window offset and pitches (m).
fn assert_grid(r: &PressureRecording, format: PressureFormat, size: (usize, usize), first_cell: (usize, usize), pitch_m: (f64, f64)) {
    assert_eq!(r.format, format);
    assert_eq!((r.grid.rows, r.grid.cols), size, "{format:?} grid");
    assert_eq!(r.grid.first_cell, first_cell, "{format:?} window");
    assert_eq!((r.grid.row_pitch_m, r.grid.col_pitch_m), pitch_m, "{format:?} pitch");
}

fn emed() -> Vec<u8> {
    data("novel-emed/emed_test.lst")
}

/// The emed file's lines (byte strings; the file is Latin-1).
fn emed_lines() -> Vec<Vec<u8>> {
    emed().split(|&b| b == b'\n').map(|l| l.to_vec()).collect()
}

/// The emed file with line `n` (1-based) replaced (`None`: deleted).
fn emed_with(n: usize, with: Option<&[u8]>) -> Vec<u8> {
    let mut lines = emed_lines();
    match with {
        Some(w) => lines[n - 1] = w.to_vec(),
        None => {
            lines.remove(n - 1);
        }
    }
    lines.join(&b'\n')
}

/// The first `n` lines of the emed file.
fn emed_first(n: usize) -> Vec<u8> {
    let mut out = emed_lines()[..n].join(&b'\n');
    out.push(b'\n');
    out
}

/// Line `n` of the emed file with its `k`-th tab-separated token replaced.
fn emed_token(n: usize, k: usize, token: &[u8]) -> Vec<u8> {
    let line = &emed_lines()[n - 1];
    let mut tokens: Vec<&[u8]> = line.split(|&b| b == b'\t').collect();
    tokens[k] = token;
    emed_with(n, Some(&tokens.join(&b'\t')))
}

#[test]
fn emed_list_reads_its_window_sensor_size_and_pictures() {
    let up = read_pressure(&emed(), None).unwrap();
    let r = &up.recording;
    assert_grid(r, PressureFormat::NovelEmed, (54, 22), (30, 26), (0.005, 0.005));
    assert!(r.grid.active.iter().all(|a| *a));
    assert_eq!(r.placement, SensorPlacement::FloorPlate);
    assert_eq!(r.frame_count(), 106);
    assert_eq!(r.times_s[0], 0.0);
    assert!(close(r.times_s[105], 1.05, 1e-12) && close(r.rate_hz().unwrap(), 100.0, 1e-9));
    assert!(r.peak_pa.is_none() && r.side.is_none());
}

#[test]
fn emed_cells_match_the_file_text_in_pascals() {
    let r = read_pressure(&emed(), None).unwrap().recording;
    let cell = |frame: usize, row: usize, col: usize| r.frame(frame)[(row - 30) * 22 + (col - 26)];
    for (col, kpa) in [(27, 0.0), (28, 15.0), (29, 45.0), (30, 50.0), (31, 55.0), (34, 35.0), (35, 0.0)] {
        assert_eq!(cell(0, 80, col), kpa * 1e3, "picture 1, row 80, column {col}");
    }
    // picture 2, row 83 (line 135): column 30 holds 35.00
    assert_eq!(cell(1, 83, 30), 35_000.0);
    assert_eq!(cell(1, 83, 29), 0.0);
    // row 80 of picture 1: 295 kPa x 0.25 cm² = 7.375 N (the file: 7.38)
    let row: f64 = (26..=47).map(|c| cell(0, 80, c)).sum();
    assert!(close(row * 0.25e-4, 7.375, 1e-9));
}

#[test]
fn emed_total_force_at_picture_62_matches_the_file() {
    let r = read_pressure(&emed(), None).unwrap().recording;
    let force: Vec<f64> = (0..r.frame_count()).map(|k| r.frame(k).iter().sum::<f64>() * 0.25e-4).collect();
    let (k, peak) = force.iter().enumerate().fold((0, 0.0), |b, (k, f)| if *f > b.1 { (k, *f) } else { b });
    assert_eq!(k, 61, "the peak is picture 62");
    assert!((peak - 818.63).abs() < 0.05, "{peak}");
}

#[test]
fn emed_file_path_is_removed_and_the_stored_bytes_read_the_same() {
    let up = read_pressure(&emed(), None).unwrap();
    assert_eq!(up.removed_fields, vec!["File".to_string()]);
    let stored = &up.stored_bytes;
    for secret in [&b"novfile"[..], b"20150225", b"2.dat", b"File:"] {
        assert!(!stored.windows(secret.len()).any(|w| w == secret), "{:?} stored", String::from_utf8_lossy(secret));
    }
    assert!(stored.windows(13).any(|w| w == b"Matrix: 64x95"), "the matrix stays");
    let again = read_pressure(stored, None).unwrap();
    assert_same(&again.recording, &up.recording, "emed stored bytes");
    assert!(again.removed_fields.is_empty());
}

#[test]
fn emed_summary_pages_are_skipped() {
    // a summary page (MVP title instead of Pict-No.) appended after the pictures
    let lines = emed_lines();
    let mut page: Vec<Vec<u8>> = lines[1..67].to_vec();
    page[0] = b"\t\t\t\tPage 107".to_vec();
    page[8] = b"\tMVP  Force[N]=sum*sensor_area in row/column".to_vec();
    let mut all = lines.clone();
    all.push(b"\x0c".to_vec());
    all.extend(page);
    let with_summary = all.join(&b'\n');
    let a = read_pressure(&with_summary, None).unwrap().recording;
    let b = read_pressure(&emed(), None).unwrap().recording;
    assert_same(&a, &b, "emed with a summary page");
}

#[test]
fn emed_malformed_variants_give_located_errors() {
    let cases: Vec<Case> = vec![
        ("truncated in the rows", emed_first(40), 40, "truncated file?"),
        ("truncated after the column line", emed_first(12), 12, "before its `Force` row"),
        ("truncated in the header", emed_first(9), 9, "before its `Pict-No.:` line"),
        ("truncated in page 2", emed_first(100), 100, "truncated file?"),
        ("garbled value", emed_token(63, 3, b"1x5"), 63, "expected a number"),
        ("binary garbage in a row", emed_with(63, Some(b"80\t\x00\xff\x13")), 63, "expected a number"),
        ("negative value", emed_token(63, 3, b"-15.00"), 63, "negative pressure"),
        ("never-loaded marker", emed_token(63, 3, b"-1"), 63, "is -1"),
        ("row force off (values not in kPa)", emed_token(63, 23, b"73.75"), 63, "is not its values' sum"),
        ("a value missing", emed_with(63, Some(b"80\t0.00\t0.00")), 63, "has 2 values"),
        ("a value too many", emed_token(63, 23, b"7.38\t1.00"), 63, "more than 22 values"),
        ("row force missing", emed_with(13, Some(&[b"30".as_slice(), &[b'\t'], &b"0.00\t".repeat(21), b"0.00"].concat())), 13, "expected its force"),
        ("rows out of order", emed_token(14, 0, b"29"), 14, "increasing row indices"),
        ("row outside the matrix", emed_token(66, 0, b"96"), 66, "outside the 95-row matrix"),
        ("row index not a number", emed_token(14, 0, b"3l"), 14, "row index"),
        ("column line without Force", emed_token(12, 23, b"Farce"), 12, "ending in `Force`"),
        ("columns out of order", emed_token(12, 2, b"26"), 12, "increasing column indices"),
        ("column outside the matrix", emed_token(12, 22, b"65"), 12, "outside the 64-column matrix"),
        ("total force off", emed_token(67, 23, b"139.63"), 67, "total force 139.63 N"),
        ("pictures not consecutive", emed_token(77, 1, b"Pict-No.: 3  Force[N]=sum*sensor_area in row/column"), 77, "expected consecutive pictures"),
        ("picture number not a number", emed_token(10, 1, b"Pict-No.: one"), 10, "Pict-No.: expected a whole number"),
        ("time unit unknown", emed_token(5, 2, b"Time/picture:10.0 h"), 5, "expected ms or s"),
        ("zero time per picture", emed_token(5, 2, b"Time/picture:0.0 ms"), 5, "expected > 0"),
        ("sensor size garbled", emed_with(7, Some(b"\tSensor size: big")), 7, "Sensor size"),
        ("sensor area in other units", emed_token(5, 1, b"Sensor area: 25 mm2"), 5, "expected cm"),
        ("another plate on page 2", emed_token(71, 2, b"Matrix: 64x64 "), 71, "differs from the first page's"),
        ("another rate on page 2", emed_token(72, 2, b"Time/picture:20.0 ms"), 72, "differs from the first page's"),
        ("no sensor size at all", {
            let lines = emed_lines();
            lines.iter().filter(|l| !l.windows(12).any(|w| w == b"Sensor size:")).cloned().collect::<Vec<_>>().join(&b'\n')
        }, 9, "no `Sensor size:`"),
        ("contents before Page 1", emed_with(1, Some(b"hello")), 1, "unrecognised pressure file"),
        ("content after the Force row", emed_with(68, Some(b"30\t1.00")), 68, "content after the `Force` row"),
    ];
    check_cases("Novel emed", cases, None);
    // no pictures at all: only a header page
    let e = read_pressure(&emed_first(3), None).unwrap_err();
    assert!(e.message.contains("truncated file?") || e.message.contains("no picture"), "{e}");
}

// ---------------------------------------------------------------------------
// footscan "Dynamic Roll off" Excel export (tests/data/footscan-xls/
// footscan_test.xls: Telfer/pressuRe, `inst/extdata/`, MIT). Facts from
// tests/data/README.md (read off the workbook in the workshop): one sheet;
// scanning speed 500 Hz for the right foot; rectangle bottom 6, left 40,
// width 20, height 38 sensors; 329 frames; values in newtons per sensor,
// peak frame total 735.3 N at frame 70; at frame 0 the load sits in stored
// rows 1-5. Frame 0's second stored row (sheet row 20) holds 0.8, 1.6, 1.6,
// 1.6, 0.8 N in columns J-N (dumped with a separate calamine program).

fn footscan_xls() -> Vec<u8> {
    data("footscan-xls/footscan_test.xls")
}

const FOOTSCAN_CELL_M2: f64 = 0.00762 * 0.00508;

#[test]
fn footscan_xls_reads_its_rectangle_rate_and_frames_in_pascals() {
    let up = read_pressure(&footscan_xls(), None).unwrap();
    let r = &up.recording;
    assert_grid(r, PressureFormat::FootscanXls, (38, 20), (6, 40), (0.00762, 0.00508));
    assert_eq!(r.side, Some(Side::R));
    assert_eq!(r.placement, SensorPlacement::FloorPlate);
    assert_eq!(r.frame_count(), 329);
    assert!(close(r.rate_hz().unwrap(), 500.0, 1e-9) && close(r.times_s[328], 0.656, 1e-12));
    let row1: Vec<f64> = r.frame(0)[20..40].iter().map(|p| p * FOOTSCAN_CELL_M2).collect();
    for (c, n) in [(8, 0.0), (9, 0.8), (10, 1.6), (11, 1.6), (12, 1.6), (13, 0.8), (14, 0.0)] {
        assert!(close(row1[c], n, 1e-12), "frame 0, stored row 1, column {c}: {} N", row1[c]);
    }
    // at heel strike the load sits in stored rows 1-5
    let loaded: Vec<usize> = (0..38).filter(|row| r.frame(0)[row * 20..(row + 1) * 20].iter().any(|p| *p > 0.0)).collect();
    assert!(loaded.iter().all(|row| (1..=5).contains(row)), "{loaded:?}");
}

#[test]
fn footscan_xls_peak_force_is_the_workbooks() {
    let r = read_pressure(&footscan_xls(), None).unwrap().recording;
    let force: Vec<f64> = (0..r.frame_count()).map(|k| r.frame(k).iter().sum::<f64>() * FOOTSCAN_CELL_M2).collect();
    let (k, peak) = force.iter().enumerate().fold((0, 0.0), |b, (k, f)| if *f > b.1 { (k, *f) } else { b });
    assert_eq!(k, 70);
    assert!((peak - 735.3).abs() < 0.05, "{peak}");
}

#[test]
fn footscan_xls_names_and_dates_are_never_stored() {
    use calamine::Reader;
    let bytes = footscan_xls();
    let wb = calamine::Xls::new(std::io::Cursor::new(bytes.clone())).unwrap();
    let sheet = wb.sheet_names()[0].clone();
    let up = read_pressure(&bytes, None).unwrap();
    let stored = &up.stored_bytes;
    assert!(stored.starts_with(b"[General]"), "stored as a footscan APD");
    let mut secrets: Vec<Vec<u8>> = vec![b"Patient".to_vec(), b"07-07-2011".to_vec(), b"Barefoot".to_vec(), b"Roll off".to_vec()];
    secrets.push(sheet.as_bytes().to_vec());
    secrets.extend(sheet.split(|c: char| !c.is_alphanumeric()).filter(|w| w.len() >= 4).map(|w| w.as_bytes().to_vec()));
    for s in &secrets {
        assert!(!stored.windows(s.len()).any(|w| w == s.as_slice()), "a {}-byte identifying string is stored", s.len());
    }
    assert!(up.removed_fields.iter().any(|f| f == "sheet name") && up.removed_fields.iter().any(|f| f == "Patient name"));
    let again = read_pressure(stored, None).unwrap().recording;
    assert_eq!(again.format, PressureFormat::FootscanApd);
    let mut want = up.recording.clone();
    want.format = PressureFormat::FootscanApd;
    assert_same(&again, &want, "footscan xls stored as APD");
}

#[test]
fn footscan_xls_damaged_workbooks_are_errors_not_panics() {
    let real = footscan_xls();
    for cut in [8, 512, 4096, real.len() / 2, real.len() - 1000] {
        let e = read_pressure(&real[..cut], None).unwrap_err();
        assert_eq!(e.location, Location::File, "cut at {cut}: {e}");
        assert!(e.message.contains(".xls"), "{e}");
    }
    // bytes overwritten in the header, the directory and the sheet's stream
    for (at, with) in [(30usize, 0xFFu8), (48, 0x7F), (76, 0x00), (512, 0xAB), (1024, 0x13), (40_000, 0xFF), (1_000_000, 0x00)] {
        let mut bad = real.clone();
        for b in bad.iter_mut().skip(at).take(16) {
            *b = with;
        }
        match read_pressure(&bad, None) {
            Ok(up) => assert_eq!(up.recording.grid.cols, 20, "overwritten at {at}"),
            Err(e) => assert!(matches!(e.location, Location::File | Location::Cell(_)), "overwritten at {at}: {e}"),
        }
    }
    let e = read_pressure(b"\xD0\xCF\x11\xE0\xA1\xB1\x1A\xE1", None).unwrap_err();
    assert_eq!(e.location, Location::File);
}
