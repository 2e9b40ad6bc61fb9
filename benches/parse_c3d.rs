//! Parse throughput of C3D files (issue 3: "a benchmark reports parse
//! throughput (MB/s) ... for Gait.c3d").
//!
//! Run: `cargo bench --no-default-features --bench parse_c3d`
//! (optionally with file paths as arguments; default: tests/data/c3d/Gait.c3d).
//! For each file it times `read_markers` (parameter walk, header checks,
//! scrub, c3dio decode, frame rotation) and `read_forces` (the same plus
//! the plate wrench per analog sample) over repeated runs for at least one
//! second each, and prints MB/s of file bytes.

use std::hint::black_box;
use std::time::{Duration, Instant};

use podokin::formats::{read_forces, read_markers};

fn throughput(bytes: &[u8], mut f: impl FnMut(&[u8])) -> (f64, u32) {
    // Warm up once (page cache, allocator).
    f(bytes);
    let start = Instant::now();
    let mut runs = 0u32;
    while start.elapsed() < Duration::from_secs(1) || runs < 5 {
        f(black_box(bytes));
        runs += 1;
    }
    let secs = start.elapsed().as_secs_f64();
    (bytes.len() as f64 * runs as f64 / secs / 1e6, runs)
}

fn main() {
    let mut paths: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with('-'))
        .collect();
    if paths.is_empty() {
        paths.push(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/c3d/Gait.c3d").to_string());
    }
    for path in paths {
        let bytes = match std::fs::read(&path) {
            Ok(b) => b,
            Err(e) => {
                eprintln!("{path}: {e}");
                std::process::exit(1);
            }
        };
        let name = std::path::Path::new(&path)
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_default();
        let mb = bytes.len() as f64 / 1e6;
        let (m, mr) = throughput(&bytes, |b| {
            black_box(read_markers(b, None).expect("markers parse"));
        });
        let (f, fr) = throughput(&bytes, |b| {
            black_box(read_forces(b, None).expect("forces parse"));
        });
        let (both, br) = throughput(&bytes, |b| {
            black_box(read_markers(b, None).expect("markers parse"));
            black_box(read_forces(b, None).expect("forces parse"));
        });
        println!("{name} ({mb:.3} MB)");
        println!("  read_markers             {m:8.1} MB/s  ({mr} runs)");
        println!("  read_forces              {f:8.1} MB/s  ({fr} runs)");
        println!("  read_markers+read_forces {both:8.1} MB/s  ({br} runs)");
    }
}
