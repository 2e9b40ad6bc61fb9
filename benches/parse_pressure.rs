//! Parse throughput of the pressure readers, MB/s.
//!
//! The workload of issue 3: a 1-second footscan "CadCam" APD export of a
//! 64 x 64 plate (7.62 mm x 5.08 mm cells, the footscan class of
//! docs/method.md section 2) at 500 Hz, written by our own writer (no public
//! footscan sample exists). The load is a synthetic heel-to-toe roll: two
//! elliptical pressure blobs moving along the plate, 0.5 N/cm2 steps as
//! footscan rounds, cells that never load written as -1.
//!
//! Run: `cargo bench --no-default-features --bench parse_pressure`.

use std::time::{Duration, Instant};

use podokin::formats::{read_pressure, write_footscan_apd};
use podokin::recording::{PressureFormat, PressureGrid, PressureRecording, SensorPlacement, Side};

fn synthetic_footscan(rows: usize, cols: usize, rate_hz: f64, seconds: f64) -> PressureRecording {
    let frames = (rate_hz * seconds).round() as usize;
    let cells = rows * cols;
    let mut frames_pa = vec![0.0; frames * cells];
    for k in 0..frames {
        let s = k as f64 / frames.max(1) as f64; // 0..1 of stance
                                                 // Heel blob fades out, forefoot blob fades in, both roll forward.
        let blobs = [
            (
                8.0 + 20.0 * s,
                cols as f64 * 0.45,
                5.0,
                4.0,
                40.0 * (1.0 - s),
            ),
            (30.0 + 20.0 * s, cols as f64 * 0.5, 7.0, 6.0, 35.0 * s),
        ];
        for r in 0..rows {
            for c in 0..cols {
                let mut n_cm2 = 0.0;
                for &(r0, c0, sr, sc, peak) in &blobs {
                    let d2 = ((r as f64 - r0) / sr).powi(2) + ((c as f64 - c0) / sc).powi(2);
                    if d2 < 1.0 {
                        n_cm2 += peak * (1.0 - d2);
                    }
                }
                // 0.5 N/cm2 steps.
                frames_pa[k * cells + r * cols + c] = (n_cm2 * 2.0).round() * 0.5 * 1.0e4;
            }
        }
    }
    let mut active = vec![false; cells];
    for k in 0..frames {
        for (a, &v) in active
            .iter_mut()
            .zip(&frames_pa[k * cells..(k + 1) * cells])
        {
            *a |= v > 0.0;
        }
    }
    let mut rec = PressureRecording {
        grid: PressureGrid {
            rows,
            cols,
            row_pitch_m: 7.62e-3,
            col_pitch_m: 5.08e-3,
            first_cell: (0, 0),
            active,
        },
        times_s: (0..frames).map(|k| k as f64 * (1.0 / rate_hz)).collect(),
        frames_pa,
        peak_pa: None,
        placement: SensorPlacement::FloorPlate,
        side: Some(Side::L),
        format: PressureFormat::FootscanApd,
    };
    rec.peak_pa = Some(rec.peak_image_pa());
    rec
}

fn main() {
    let rec = synthetic_footscan(64, 64, 500.0, 1.0);
    let mut file = Vec::new();
    write_footscan_apd(&rec, &mut file).expect("the synthetic recording is writable");
    let mb = file.len() as f64 / 1.0e6;

    // Check once that it reads back, then time.
    let back = read_pressure(&file, None).expect("our own export parses");
    assert_eq!(back.recording, rec, "round trip");

    let mut times: Vec<Duration> = Vec::new();
    let cpu_start = thread_cpu_seconds();
    let start = Instant::now();
    while times.len() < 5 || (start.elapsed() < Duration::from_secs(3) && times.len() < 200) {
        let t0 = Instant::now();
        let up = read_pressure(std::hint::black_box(&file), None).expect("parses");
        std::hint::black_box(&up);
        times.push(t0.elapsed());
    }
    let cpu = cpu_start.and_then(|c0| thread_cpu_seconds().map(|c1| c1 - c0));
    times.sort();
    let best = times[0].as_secs_f64();
    let median = times[times.len() / 2].as_secs_f64();
    println!(
        "parse_pressure/footscan_apd_64x64_500Hz_1s: {} frames, {:.2} MB, {} runs: wall-clock median {:.1} ms = {:.1} MB/s (best {:.1} ms = {:.1} MB/s)",
        rec.frame_count(),
        mb,
        times.len(),
        median * 1e3,
        mb / median,
        best * 1e3,
        mb / best
    );
    // On a shared machine the wall clock includes time the thread waited
    // for a core; the thread's own CPU time does not.
    if let Some(cpu) = cpu.filter(|&c| c > 0.0) {
        let per_run = cpu / times.len() as f64;
        println!(
            "parse_pressure/footscan_apd_64x64_500Hz_1s: CPU time {:.1} ms per parse = {:.1} MB/s (thread CPU time, 10 ms tick resolution over {:.2} s)",
            per_run * 1e3,
            mb / per_run,
            cpu
        );
    }
}

/// This thread's user + system CPU time, s, from /proc (Linux; None elsewhere).
/// Fields 14 and 15 of `stat` are in clock ticks of 1/100 s (USER_HZ, fixed
/// at 100 on Linux for this interface).
fn thread_cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/thread-self/stat").ok()?;
    // The command name (field 2) is in parentheses and may hold spaces.
    let after = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = after.split_whitespace().collect();
    // `after` starts at field 3, so fields 14 and 15 are at 11 and 12.
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    Some((utime + stime) / 100.0)
}
