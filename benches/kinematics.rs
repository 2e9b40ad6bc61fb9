//! Forward kinematics + full marker Jacobian of the built-in model: time per
//! call and heap allocations in the hot loop (a counting global allocator).
//!
//! Run: `cargo bench --no-default-features --bench kinematics`.
//! Target (issue 4): < 2 us per call, zero allocations.

use podokin::model::{self, KinematicsWorkspace};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use std::alloc::{GlobalAlloc, Layout, System};
use std::hint::black_box;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

/// Counts every allocation and reallocation made through the global allocator.
struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// CPU time of this process (user + system), s, from /proc/self/stat
/// (fields 14 and 15, in USER_HZ = 100 ticks/s, fixed by the Linux ABI).
/// The machine is shared: CPU time excludes the time spent waiting for a
/// core, which wall time includes. None off Linux.
fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let after = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = after.split_whitespace().collect();
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    Some((utime + stime) / 100.0)
}

fn main() {
    let model = model::builtin();
    let mut ws = KinematicsWorkspace::new(&model);
    let mut rng = StdRng::seed_from_u64(1);
    let poses: Vec<Vec<f64>> = (0..1024)
        .map(|_| {
            model
                .coordinates()
                .iter()
                .map(|c| rng.random_range(c.range[0].max(-1.0)..=c.range[1].min(1.0)))
                .collect()
        })
        .collect();
    // PODOKIN_BENCH_ITERATIONS overrides (e.g. small under valgrind).
    let iterations: usize = std::env::var("PODOKIN_BENCH_ITERATIONS")
        .ok()
        .and_then(|v| v.parse().ok())
        .filter(|n| *n > 0)
        .unwrap_or(1_000_000);
    // Warm-up (also sizes everything once).
    for q in &poses {
        ws.update(&model, q).unwrap();
        black_box(ws.update_marker_jacobian(&model));
    }

    let cpu0 = cpu_seconds();
    let before_fk = ALLOCATIONS.load(Ordering::Relaxed);
    let start = Instant::now();
    for i in 0..iterations {
        let q = &poses[i % poses.len()];
        if ws.update(black_box(&model), black_box(q)).is_err() {
            std::process::exit(2);
        }
        black_box(ws.markers_in_world());
    }
    let fk = start.elapsed();
    let allocations_fk = ALLOCATIONS.load(Ordering::Relaxed) - before_fk;
    let cpu1 = cpu_seconds();
    let before_both = ALLOCATIONS.load(Ordering::Relaxed);
    let start = Instant::now();
    for i in 0..iterations {
        let q = &poses[i % poses.len()];
        if ws.update(black_box(&model), black_box(q)).is_err() {
            std::process::exit(2);
        }
        black_box(ws.update_marker_jacobian(&model));
    }
    let both = start.elapsed();
    // Counted before anything else allocates (reading /proc does).
    let allocations = ALLOCATIONS.load(Ordering::Relaxed) - before_both + allocations_fk;
    let cpu2 = cpu_seconds();
    // The Jacobian alone, at one pose.
    ws.update(&model, &poses[0]).unwrap_or_default();
    let before_jac = ALLOCATIONS.load(Ordering::Relaxed);
    let start = Instant::now();
    for _ in 0..iterations {
        black_box(ws.update_marker_jacobian(black_box(&model)));
    }
    let jac_only = start.elapsed();
    let allocations = allocations + ALLOCATIONS.load(Ordering::Relaxed) - before_jac;
    let cpu3 = cpu_seconds();

    let per = |d: std::time::Duration| d.as_secs_f64() * 1e9 / iterations as f64;
    println!(
        "model: {} bodies, {} coordinates, {} markers (Jacobian {}x{})",
        model.bodies().len(),
        model.coordinate_count(),
        model.markers().len(),
        3 * model.markers().len(),
        model.coordinate_count()
    );
    let cpu_per = |a: Option<f64>, b: Option<f64>| match (a, b) {
        (Some(a), Some(b)) => format!("{:8.1} ns/call CPU", (b - a) * 1e9 / iterations as f64),
        _ => "n/a".to_string(),
    };
    println!(
        "forward kinematics (poses + markers):      {:8.1} ns/call wall, {}",
        per(fk),
        cpu_per(cpu0, cpu1)
    );
    println!(
        "forward kinematics + full marker Jacobian: {:8.1} ns/call wall, {} (target < 2000 ns)",
        per(both),
        cpu_per(cpu1, cpu2)
    );
    println!(
        "marker Jacobian alone:                     {:8.1} ns/call wall, {}",
        per(jac_only),
        cpu_per(cpu2, cpu3)
    );
    println!(
        "heap allocations in {} hot-loop iterations: {allocations}",
        3 * iterations
    );
    if let Ok(load) = std::fs::read_to_string("/proc/loadavg") {
        println!(
            "load average while measuring (shared machine): {}",
            load.trim()
        );
    }
    if allocations != 0 {
        eprintln!("FAIL: the hot path allocates");
        std::process::exit(1);
    }
}
