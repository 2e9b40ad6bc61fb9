//! Issue 17 item 1's load check on `podokin synth` walking trials: each foot
//! region carries at least 5 % of body weight in its phase, and the regions
//! take their peaks in the usual sequence (heel, then metatarsal heads,
//! then toes).
//!
//! Independent of the generator's sole: the regions are the clinical masks
//! that `pressure::analyse` draws from the footprint alone (heel, midfoot,
//! forefoot = metatarsal heads, toes; docs/method.md section 2), the force of
//! a region is its cells' pressure times the cell area, per frame.
//!
//! Seeds 1-8 (both sides, flat and normal feet occur among them); none was
//! chosen to pass, and every seed's figures are printed.
//!
//! Known limit, measured 2026-12-23: on seed 3 (left, flat) the automatic
//! mask finds a toe gap at 61 % of foot length, the generator's gap between
//! its midfoot band and its metatarsal pad, so the metatarsal heads fall in
//! "toes" (1.11 BW there, 0.17 BW in "forefoot", which is then mostly the
//! arch). Real flat feet print no such gap; the generator's sole is not yet
//! real-shaped (issue 17 item 1), and the mask's 60 % search start lets a
//! gap behind the metatarsophalangeal joints (70-75 % of foot length) pass.

use podokin::pressure::masks::Region;
use podokin::pressure::{analyse, AnalysisOptions};
use podokin::synth::{generate, SynthOptions};

/// Per region (heel, midfoot, forefoot, toes): peak force, N, and the percent
/// of stance at which it occurs.
fn region_peaks(seed: u64) -> ([f64; 4], [f64; 4], f64, String) {
    let opts = SynthOptions::from_seed(seed, None, None);
    let d = generate(&opts).unwrap();
    let side = d.truth.options.subject.side;
    let a = analyse(&d.pressure, &AnalysisOptions::for_side(side)).unwrap();
    let series = a.series.as_ref().expect("a walking trial has frames");
    let g = &d.pressure.grid;
    let cell_area_m2 = g.row_pitch_m * g.col_pitch_m;
    let n = g.rows * g.cols;
    let mut peak = [0.0f64; 4];
    let mut at = [0.0f64; 4];
    for (&k, &pct) in series.frames.iter().zip(&series.percent_stance) {
        let mut force = [0.0f64; 4];
        for (i, &p) in d.pressure.frames_pa[k * n..(k + 1) * n].iter().enumerate() {
            let Some(r) = a.masks.regions[i] else { continue };
            if !g.active.get(i).copied().unwrap_or(false) {
                continue;
            }
            if p.is_finite() && p > 0.0 {
                force[Region::ALL.iter().position(|x| *x == r).unwrap()] += p * cell_area_m2;
            }
        }
        for j in 0..4 {
            if force[j] > peak[j] {
                peak[j] = force[j];
                at[j] = pct;
            }
        }
    }
    let label = format!("seed {seed} {side:?} {:?}", d.truth.options.subject.foot);
    (peak, at, d.truth.body_weight_n, label)
}

#[test]
fn every_region_carries_5_percent_of_body_weight_in_sequence() {
    let mut failures = Vec::new();
    for seed in 1..=8 {
        let (peak, at, bw, label) = region_peaks(seed);
        let share: Vec<f64> = peak.iter().map(|f| f / bw).collect();
        eprintln!(
            "{label}: peak share of BW heel {:.3} @ {:.0} %, midfoot {:.3} @ {:.0} %, forefoot {:.3} @ {:.0} %, toes {:.3} @ {:.0} %",
            share[0], at[0], share[1], at[1], share[2], at[2], share[3], at[3]
        );
        for (j, name) in ["heel", "midfoot", "forefoot", "toes"].iter().enumerate() {
            if share[j] < 0.05 {
                failures.push(format!("{label}: {name} peaks at {:.3} BW", share[j]));
            }
        }
        if !(at[0] < at[2] && at[2] <= at[3]) {
            failures.push(format!("{label}: peaks out of sequence (heel {:.0} %, forefoot {:.0} %, toes {:.0} %)", at[0], at[2], at[3]));
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}
