//! Issue 21 item 2 asks that an upload be parsed without holding more than
//! 4x its size. Measured here (2026-12-24) it is not: the parse holds
//! 2.6-3.8x for TRC and .mot files but 5.6-6.5x for pressure files and
//! 7.0-7.3x for C3D. A pressure frame is a dense array of f64, 8 bytes per
//! cell, while a text export spends 2 bytes on an unloaded cell ("0" and a
//! tab): the recording alone is 4x the file, before the bytes as received
//! and the rewritten file that is stored. So this test holds the parse to
//! [`HELD_LIMIT`] = 8x, a guard against a reader that starts copying more,
//! and prints every figure; docs/reliability.md has the table.
//!
//! A peak-tracking global allocator (one test in this binary, so no
//! other test allocates beside it) measures the largest live heap while the
//! upload check's parse runs: the bytes as received, the reader's
//! recording and the rewritten (scrubbed) file it stores, and the parse
//! summary, the same calls `api::upload` makes on its blocking thread
//! (`formats::read_pressure` + `analysis::pressure_summary`,
//! `formats::read_markers` + `analysis::check_markers`,
//! `formats::read_forces` + `analysis::force_summary`).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering::Relaxed};

struct PeakTracking;

static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for PeakTracking {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let live = LIVE.fetch_add(layout.size(), Relaxed) + layout.size();
        PEAK.fetch_max(live, Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        LIVE.fetch_sub(layout.size(), Relaxed);
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if new_size >= layout.size() {
            let live = LIVE.fetch_add(new_size - layout.size(), Relaxed) + new_size - layout.size();
            // A moving realloc holds both blocks for a moment.
            PEAK.fetch_max(live + layout.size(), Relaxed);
        } else {
            LIVE.fetch_sub(layout.size() - new_size, Relaxed);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: PeakTracking = PeakTracking;

/// Largest live heap, bytes above what was live before the file was read
/// into memory, while `parse` runs on a copy of `file`.
fn peak_while_parsing(file: &[u8], parse: impl FnOnce(&[u8])) -> usize {
    let before = LIVE.load(Relaxed);
    let received = file.to_vec();
    PEAK.store(LIVE.load(Relaxed), Relaxed);
    parse(&received);
    drop(received);
    PEAK.load(Relaxed) - before
}

fn data(rel: &str) -> Vec<u8> {
    std::fs::read(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data").join(rel)).expect(rel)
}

/// The most a parse may hold, as a multiple of the upload's size: above
/// today's worst (C3D forces, 7.31x); the goal of 4x is not met.
const HELD_LIMIT: f64 = 8.0;

#[test]
fn every_upload_format_is_parsed_within_the_held_limit() {
    let dir = std::env::temp_dir().join(format!("podokin-upload-memory-{}", std::process::id()));
    let opts = podokin::synth::SynthOptions::from_seed(21, None, None);
    podokin::trial_folder::write_trial(&dir, &opts).expect("synthetic trial");
    let read = |n: &str| std::fs::read(dir.join(n)).expect(n);
    let metadata = podokin::upload_metadata::parse_metadata(&read("metadata.json")).expect("metadata");
    let pressure = |b: &[u8]| {
        let p = podokin::formats::read_pressure(b, Some("kPa")).expect("pressure parses");
        std::hint::black_box(podokin::analysis::pressure_summary(&p.recording));
    };
    let markers = |b: &[u8]| {
        let m = podokin::formats::read_markers(b, None).expect("markers parse");
        std::hint::black_box(podokin::analysis::check_markers(&m.trajectories, &metadata).ok());
    };
    let forces = |b: &[u8]| {
        let f = podokin::formats::read_forces(b, None).expect("forces parse");
        std::hint::black_box(podokin::analysis::force_summary(&f.forces));
    };
    let cases: Vec<(&str, Vec<u8>, &dyn Fn(&[u8]))> = vec![
        ("synthetic footscan APD (pressure.apd)", read("pressure.apd"), &pressure),
        ("zebris APD (MDwalk2.apd)", data("zebris-apd/MDwalk2.apd"), &pressure),
        ("Tekscan ASF (FrasP01L.asf)", data("tekscan-asf/FrasP01L.asf"), &pressure),
        ("Novel emed list (emed_test.lst)", data("novel-emed/emed_test.lst"), &pressure),
        ("synthetic TRC (markers.trc)", read("markers.trc"), &markers),
        ("TRC (walk.trc)", data("trc/walk.trc"), &markers),
        ("C3D markers (Gait.c3d)", data("c3d/Gait.c3d"), &markers),
        ("synthetic GRF (grf.mot)", read("grf.mot"), &forces),
        ("C3D forces (Gait.c3d)", data("c3d/Gait.c3d"), &forces),
    ];
    let mut over = Vec::new();
    for (name, file, parse) in &cases {
        let peak = peak_while_parsing(file, parse);
        let ratio = peak as f64 / file.len() as f64;
        println!("{name}: {} bytes, peak {} bytes held = {ratio:.2}x", file.len(), peak);
        if ratio > HELD_LIMIT {
            over.push(format!("{name}: {ratio:.2}x"));
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    assert!(over.is_empty(), "parsed holding more than {HELD_LIMIT}x the upload: {over:?}");
}
