//! Property-based fuzzing of the pressure readers (a stable-toolchain
//! stand-in for `cargo fuzz`): random bytes, and mutations of valid files of
//! every format (truncation, byte flips, line deletion / duplication / swap,
//! inserted tokens). No input may panic; every error must be located at a
//! line of the file (or the file as a whole), and every accepted file must
//! be internally consistent and read back identically from its stored bytes.
//!
//! Bounded for CI: `PODOKIN_FUZZ_CASES` cases per property (default 512,
//! a few seconds in a debug build); raise it for a longer local run, e.g.
//! `PODOKIN_FUZZ_CASES=20000 cargo test --no-default-features --test formats_pressure_fuzz`.
//!
//! Seed files: zebris-apd/MDwalk2.apd (BMClab/BMC, CC-BY-4.0) and the first
//! three frames of tekscan-asf/FrasP01L.asf (GallVp/footPress, MIT), the
//! first three pages of novel-emed/emed_test.lst (Telfer/pressuRe, MIT), plus
//! footscan, CSV and JSON files written here.

use podokin::formats::{read_pressure, write_footscan_apd, Location};
use podokin::recording::{PressureFormat, PressureGrid, PressureRecording, SensorPlacement, Side};
use proptest::prelude::*;

fn cases() -> u32 {
    std::env::var("PODOKIN_FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(512)
}

fn data(path: &str) -> Vec<u8> {
    let full = format!("{}/tests/data/{path}", env!("CARGO_MANIFEST_DIR"));
    std::fs::read(&full).unwrap_or_else(|e| panic!("{full}: {e}"))
}

fn footscan_seed() -> Vec<u8> {
    let (rows, cols, frames) = (6, 5, 4);
    let cells = rows * cols;
    let active: Vec<bool> = (0..cells).map(|i| i % 7 != 3).collect();
    let frames_pa = (0..frames * cells)
        .map(|i| {
            if active[i % cells] {
                ((i * 13) % 50) as f64 * 2500.0
            } else {
                0.0
            }
        })
        .collect();
    let mut rec = PressureRecording {
        grid: PressureGrid {
            rows,
            cols,
            row_pitch_m: 0.00762,
            col_pitch_m: 0.00508,
            first_cell: (2, 1),
            active,
        },
        times_s: (0..frames).map(|k| k as f64 * 0.002).collect(),
        frames_pa,
        peak_pa: None,
        placement: SensorPlacement::FloorPlate,
        side: Some(Side::L),
        format: PressureFormat::FootscanApd,
    };
    rec.peak_pa = Some(rec.peak_image_pa());
    let mut out = Vec::new();
    write_footscan_apd(&rec, &mut out).unwrap();
    // Add what a real export carries and we remove.
    let text = String::from_utf8(out).unwrap();
    text.replace(
        "[Technical]",
        "[Customer]\r\nFirstName=Ann\r\nComment=left knee\r\n\r\n[Technical]",
    )
    .into_bytes()
}

fn asf_seed() -> Vec<u8> {
    // Header (30 lines) + Frames 1..3 (62 lines each), then the closing @@.
    let real = String::from_utf8(data("tekscan-asf/FrasP01L.asf")).unwrap();
    let mut text: String = real.split_inclusive('\n').take(30 + 3 * 62).collect();
    text = text.replace("END_FRAME 205", "END_FRAME 3");
    text.push_str("@@\r\n");
    text.into_bytes()
}

fn emed_seed() -> Vec<u8> {
    // The first three pages (67 lines each, after the leading blank line).
    let real = data("novel-emed/emed_test.lst");
    let lines: Vec<&[u8]> = real.split(|&b| b == b'\n').take(1 + 3 * 67).collect();
    lines.join(&b'\n')
}

const CSV: &str = "podokin-pressure-csv,1\n# note\nunits,kPa\nrows,2\ncols,3\nrow_pitch_m,0.00762\ncol_pitch_m,0.00508\nside,R\npeak,10,20,-1,0,40,-1\nframes\n0,10,0,-1,0,40,-1\n0.002,0,20,-1,0,0,-1\n";

const JSON: &str = "{\n \"podokin_pressure\": 1,\n \"units\": \"kPa\",\n \"rows\": 2,\n \"cols\": 3,\n \"row_pitch_m\": 0.00762,\n \"col_pitch_m\": 0.00508,\n \"peak\": [10, 20, -1, 0, 40, -1],\n \"times_s\": [0, 0.002],\n \"frames\": [[10, 0, -1, 0, 40, -1],\n  [0, 20, -1, 0, 0, -1]]\n}\n";

fn seeds() -> Vec<Vec<u8>> {
    let seeds = vec![
        footscan_seed(),
        data("zebris-apd/MDwalk2.apd"),
        asf_seed(),
        emed_seed(),
        CSV.into(),
        JSON.into(),
    ];
    for s in &seeds {
        assert!(read_pressure(s, None).is_ok(), "seed must be valid");
    }
    seeds
}

/// Tokens that sit on the readers' decision points.
const TOKENS: &[&str] = &[
    "-1",
    "-2",
    "NaN",
    "inf",
    "1e309",
    "99999999999999999999",
    "0",
    "\t",
    ",",
    "\t\t",
    "B",
    "[Data]",
    "[Data1]",
    "[Data0]",
    "[Customer]",
    "MaxIdx=999999999",
    "MinIdx=0",
    "SensCountX=0",
    "SensCountY=4000000",
    "TimeDiff=0",
    "@@",
    "Frame 2",
    "Frame 99",
    "ROWS 0",
    "COLS 99999999",
    "END_FRAME 0",
    "\r",
    "\r\n",
    "\n\n",
    "\u{feff}",
    "\u{ff}",
    "18446744073709551615",
    "9223372036854775807",
    "-9223372036854775808",
    "StartSensX=18446744073709551615",
    "START_FRAME 0",
    "{",
    "}",
    "[",
    "]",
    "\"",
    "frames",
    "peak,",
    "=",
    "1,5",
    "é",
];

#[derive(Debug, Clone)]
enum Mutation {
    Truncate(usize),
    FlipByte(usize, u8),
    DeleteLine(usize),
    DuplicateLine(usize),
    SwapLines(usize, usize),
    Insert(usize, usize),
    ReplaceByte(usize, u8),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        any::<usize>().prop_map(Mutation::Truncate),
        (any::<usize>(), 1u8..=255).prop_map(|(i, m)| Mutation::FlipByte(i, m)),
        any::<usize>().prop_map(Mutation::DeleteLine),
        any::<usize>().prop_map(Mutation::DuplicateLine),
        (any::<usize>(), any::<usize>()).prop_map(|(a, b)| Mutation::SwapLines(a, b)),
        (any::<usize>(), 0..TOKENS.len()).prop_map(|(i, t)| Mutation::Insert(i, t)),
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Mutation::ReplaceByte(i, b)),
    ]
}

fn apply(bytes: &mut Vec<u8>, m: &Mutation) {
    let n = bytes.len().max(1);
    let mut lines: Vec<Vec<u8>> = bytes
        .split_inclusive(|&b| b == b'\n')
        .map(<[u8]>::to_vec)
        .collect();
    let nl = lines.len().max(1);
    match *m {
        Mutation::Truncate(i) => bytes.truncate(i % n),
        Mutation::FlipByte(i, mask) => {
            if let Some(b) = bytes.get_mut(i % n) {
                *b ^= mask;
            }
        }
        Mutation::ReplaceByte(i, v) => {
            if let Some(b) = bytes.get_mut(i % n) {
                *b = v;
            }
        }
        Mutation::Insert(i, t) => {
            let at = i % (bytes.len() + 1);
            let token = TOKENS[t].as_bytes();
            bytes.splice(at..at, token.iter().copied());
        }
        Mutation::DeleteLine(i) | Mutation::DuplicateLine(i) | Mutation::SwapLines(i, _)
            if lines.is_empty() =>
        {
            let _ = i;
        }
        Mutation::DeleteLine(i) => {
            lines.remove(i % nl);
            *bytes = lines.concat();
        }
        Mutation::DuplicateLine(i) => {
            let l = lines[i % nl].clone();
            lines.insert(i % nl, l);
            *bytes = lines.concat();
        }
        Mutation::SwapLines(a, b) => {
            lines.swap(a % nl, b % nl);
            *bytes = lines.concat();
        }
    }
}

/// What must hold for any input: no panic (the call returns), a located
/// error, or a consistent recording whose stored bytes read back the same.
fn check(bytes: &[u8], units: Option<&str>) -> Result<(), TestCaseError> {
    let line_count = bytes.split(|&b| b == b'\n').count().max(1);
    match read_pressure(bytes, units) {
        Err(e) => {
            match e.location {
                Location::Line(l) => prop_assert!(
                    l >= 1 && l <= line_count,
                    "line {} of {}: {}",
                    l,
                    line_count,
                    e
                ),
                Location::File => {}
                ref other => prop_assert!(false, "pressure error located at {:?}", other),
            }
            prop_assert!(!e.message.is_empty());
            prop_assert!(
                e.message.len() < 400,
                "message too long: {}",
                e.message.len()
            );
        }
        Ok(up) => {
            let r = &up.recording;
            let cells = r.grid.rows * r.grid.cols;
            prop_assert!(cells >= 1);
            prop_assert_eq!(r.grid.active.len(), cells);
            prop_assert_eq!(r.frames_pa.len(), r.times_s.len() * cells);
            prop_assert!(r.frames_pa.iter().all(|v| v.is_finite() && *v >= 0.0));
            prop_assert!(r.times_s.iter().all(|t| t.is_finite()));
            prop_assert!(r.times_s.windows(2).all(|w| w[1] > w[0]));
            prop_assert!(r.grid.row_pitch_m > 0.0 && r.grid.col_pitch_m > 0.0);
            if let Some(p) = &r.peak_pa {
                prop_assert_eq!(p.len(), cells);
                prop_assert!(p.iter().all(|v| v.is_finite() && *v >= 0.0));
            }
            let again = read_pressure(&up.stored_bytes, units);
            prop_assert!(
                again.is_ok(),
                "stored bytes do not parse: {:?}",
                again.err()
            );
            if let Ok(again) = again {
                prop_assert!(
                    again.recording == up.recording,
                    "stored bytes read differently"
                );
            }
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: cases(), failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..2048)) {
        check(&bytes, None)?;
        check(&bytes, Some("kPa"))?;
    }

    #[test]
    fn random_bytes_after_a_format_header_never_panic(
        header in 0usize..5,
        body in proptest::collection::vec(any::<u8>(), 0..1024),
    ) {
        let head: &[u8] = [
            &b"[General]\nMinIdx=1\nMaxIdx=3\n[Technical]\nSensCountX=2\nSensCountY=2\nLDistX=1\nLDistY=1\n[Data]\n"[..],
            b"DATA_TYPE MOVIE\nROWS 2\nCOLS 2\nROW_SPACING 5 mm\nCOL_SPACING 5 mm\nSECONDS_PER_FRAME 0.01\nASCII_DATA @@\n",
            b"podokin-pressure-csv,1\nrows,2\ncols,2\nrow_pitch_m,0.005\ncol_pitch_m,0.005\nframes\n",
            b"{\"podokin_pressure\": 1, \"rows\": 2, \"cols\": 2, \"row_pitch_m\": 0.005, \"col_pitch_m\": 0.005, ",
            b"[General]\n",
        ][header];
        let mut bytes = head.to_vec();
        bytes.extend_from_slice(&body);
        check(&bytes, Some("N/cm2"))?;
    }

    #[test]
    fn mutated_valid_files_never_panic(
        seed in 0usize..5,
        mutations in proptest::collection::vec(mutation(), 1..5),
    ) {
        let seeds = SEEDS.with(|s| s.clone());
        let mut bytes = seeds[seed].clone();
        for m in &mutations {
            apply(&mut bytes, m);
        }
        check(&bytes, None)?;
    }
}

thread_local! {
    static SEEDS: Vec<Vec<u8>> = seeds();
}

#[test]
fn seeds_are_valid_and_lose_their_identifying_fields() {
    let up = read_pressure(&footscan_seed(), None).unwrap();
    assert_eq!(up.removed_fields, vec!["[Customer]"]);
    assert!(!String::from_utf8(up.stored_bytes).unwrap().contains("knee"));
    let up = read_pressure(&asf_seed(), None).unwrap();
    assert_eq!(up.recording.frame_count(), 3);
}
