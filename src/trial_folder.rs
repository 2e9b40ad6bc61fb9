//! Synthetic trials as folders on disk ([`crate::synth`] makes them in
//! memory): one folder per trial with the files of [`FILES`], cohorts as
//! `trial_000`, `trial_001`, ... with the subject's static trial in
//! `static/`, and the `podokin synth` command's summary. Glue between the
//! generator and the file system, so that `synth` itself touches no files.
//! The files and what they hold: [`crate::synth`]'s module docs.

use std::path::{Path, PathBuf};

use crate::recording::Side;
use crate::synth::{
    cohort_options, generate, generate_static_with, metadata_json, render_files,
    static_metadata_json, FootType, StaticOptions, SynthData, SynthError, SynthOptions, TrialTruth,
    FILES,
};

/// What [`write_trial`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthTrial {
    /// The trial directory.
    pub dir: PathBuf,
    /// Files written (absolute or as `dir` was given).
    pub files: Vec<PathBuf>,
    /// Side, foot type, stance, body mass and peak force.
    pub truth: TrialTruth,
}



/// Writes one trial into `dir` (created if needed): the files of the module docs.
pub fn write_trial(dir: &Path, opts: &SynthOptions) -> Result<SynthTrial, SynthError> {
    let data = generate(opts)?;
    write_data(dir, &data, &metadata_json(opts))
}

/// Writes a static standing trial into `dir` (created if needed): the same
/// files as [`write_trial`] ([`FILES`]), `metadata.json` from
/// [`static_metadata_json`] (`"kind": "static"`, `"marker_set": "mo"`).
pub fn write_static_trial(dir: &Path, opts: &SynthOptions) -> Result<SynthTrial, SynthError> {
    write_static_trial_with(dir, opts, &StaticOptions::default())
}

/// [`write_static_trial`] with given static options.
pub fn write_static_trial_with(
    dir: &Path,
    opts: &SynthOptions,
    st: &StaticOptions,
) -> Result<SynthTrial, SynthError> {
    let data = generate_static_with(opts, st)?;
    write_data(dir, &data, &static_metadata_json(opts))
}

fn write_data(
    dir: &Path,
    data: &SynthData,
    metadata: &serde_json::Value,
) -> Result<SynthTrial, SynthError> {
    std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
    let mut files = Vec::with_capacity(FILES.len());
    for (name, bytes) in render_files(data, metadata)? {
        let p = dir.join(name);
        std::fs::write(&p, bytes).map_err(|e| io_err(&p, e))?;
        files.push(p);
    }
    Ok(SynthTrial {
        dir: dir.to_path_buf(),
        files,
        truth: data.truth.clone(),
    })
}

fn io_err(path: &Path, e: std::io::Error) -> SynthError {
    SynthError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// Writes `n_trials` trials of one synthetic subject (drawn from `seed`;
/// side and foot type as given, else drawn) into `dir/trial_000`, `dir/trial_001`, ...
pub fn write_cohort(
    dir: &Path,
    seed: u64,
    n_trials: usize,
    side: Option<Side>,
    foot: Option<FootType>,
) -> Result<Vec<SynthTrial>, SynthError> {
    write_cohort_at(dir, seed, n_trials, side, foot, None)
}

/// [`write_cohort`] with the markers at `marker_rate_hz` (None: the default
/// 200 Hz of [`SynthOptions::with_subject`]).
pub fn write_cohort_at(
    dir: &Path,
    seed: u64,
    n_trials: usize,
    side: Option<Side>,
    foot: Option<FootType>,
    marker_rate_hz: Option<f64>,
) -> Result<Vec<SynthTrial>, SynthError> {
    Ok(write_cohort_with(dir, seed, n_trials, side, foot, marker_rate_hz, false)?.trials)
}

/// What [`write_cohort_with`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthCohort {
    /// The walking trials, `dir/trial_000`, `dir/trial_001`, ...
    pub trials: Vec<SynthTrial>,
    /// The static standing trial, `dir/static`, when asked for.
    pub static_trial: Option<SynthTrial>,
}

/// [`write_cohort_at`], and with `with_static` the subject's static standing
/// trial too ([`write_static_trial`], seed `seed`, the same marker rate):
///
/// ```text
/// dir/static/      pressure.apd markers.trc grf.mot truth.mot metadata.json truth.json
/// dir/trial_000/   the same files (walking)
/// dir/trial_001/   ...
/// ```
///
/// The walking trials are byte for byte those written without `with_static`
/// (the static trial draws from its own stream).
pub fn write_cohort_with(
    dir: &Path,
    seed: u64,
    n_trials: usize,
    side: Option<Side>,
    foot: Option<FootType>,
    marker_rate_hz: Option<f64>,
    with_static: bool,
) -> Result<SynthCohort, SynthError> {
    let (walking, standing) = cohort_options(seed, n_trials, side, foot, marker_rate_hz)?;
    let mut trials = Vec::with_capacity(n_trials);
    for (i, opts) in walking.iter().enumerate() {
        trials.push(write_trial(&dir.join(format!("trial_{i:03}")), opts)?);
    }
    let static_trial = if with_static {
        Some(write_static_trial(&dir.join(STATIC_DIR), &standing)?)
    } else {
        None
    };
    Ok(SynthCohort {
        trials,
        static_trial,
    })
}

/// The static trial's directory inside a cohort directory.
pub const STATIC_DIR: &str = "static";

/// The CLI's `podokin synth --out DIR --seed N [--trials K] [--side L|R]
/// [--foot normal|flat]`: one trial straight into `out` when `trials <= 1`,
/// else a cohort (`out/trial_000`, ...). Returns a human-readable summary.
pub fn run_cli(
    out: &Path,
    seed: u64,
    trials: usize,
    side: Option<Side>,
    foot: Option<FootType>,
) -> Result<String, SynthError> {
    run_cli_at(out, seed, trials, side, foot, None)
}

/// [`run_cli`] with `--marker-rate-hz` (None: 200 Hz). A lower rate gives
/// fewer marker frames over the same stance, so a quicker estimate (docs/method.md
/// 2: markers at 100-200 Hz). The rate is checked like every option
/// (10-2000 Hz).
pub fn run_cli_at(
    out: &Path,
    seed: u64,
    trials: usize,
    side: Option<Side>,
    foot: Option<FootType>,
    marker_rate_hz: Option<f64>,
) -> Result<String, SynthError> {
    run_cli_with(out, seed, trials, side, foot, marker_rate_hz, false)
}

/// [`run_cli_at`] with `--static`: the subject's static standing trial
/// too, always in the cohort layout of [`write_cohort_with`]:
///
/// - `--trials 1 --static`: `out/static/` and `out/trial_000/`, the latter
///   byte for byte what `--trials 1` without `--static` writes straight into
///   `out` (seed N's single trial);
/// - `--trials K --static` (K >= 2): `out/static/` and `out/trial_000/` ..
///   `out/trial_{K-1}/`, the walking trials as without `--static`.
///
/// The static trial is the same bytes in both cases (same subject, seed N).
pub fn run_cli_with(
    out: &Path,
    seed: u64,
    trials: usize,
    side: Option<Side>,
    foot: Option<FootType>,
    marker_rate_hz: Option<f64>,
    with_static: bool,
) -> Result<String, SynthError> {
    let (written, static_trial) = if trials <= 1 {
        let mut opts = SynthOptions::from_seed(seed, side, foot);
        if let Some(r) = marker_rate_hz {
            opts.marker_rate_hz = r;
        }
        if with_static {
            let walking = write_trial(&out.join("trial_000"), &opts)?;
            let st = write_static_trial(&out.join(STATIC_DIR), &opts)?;
            (vec![walking], Some(st))
        } else {
            (vec![write_trial(out, &opts)?], None)
        }
    } else {
        let c = write_cohort_with(out, seed, trials, side, foot, marker_rate_hz, with_static)?;
        (c.trials, c.static_trial)
    };
    let mut s = String::new();
    for t in &written {
        let tr = &t.truth;
        s.push_str(&format!(
            "{}: side {:?}, {:?} foot, body mass {:.1} kg, stance {:.3}-{:.3} s, peak force {:.0} N ({:.2} BW)\n",
            t.dir.display(),
            tr.options.subject.side,
            tr.options.subject.foot,
            tr.options.subject.body_mass_kg,
            tr.stance_start_s,
            tr.stance_end_s,
            tr.peak_force_n,
            tr.peak_force_n / tr.body_weight_n.max(f64::MIN_POSITIVE),
        ));
    }
    if let Some(t) = &static_trial {
        let tr = &t.truth;
        let load = tr.standing.as_ref().map_or(0.0, |st| st.load_bw);
        s.push_str(&format!(
            "{}: static standing, side {:?}, {:?} foot, body mass {:.1} kg, {:.2} s, load {:.2} BW (peak {:.0} N)\n",
            t.dir.display(),
            tr.options.subject.side,
            tr.options.subject.foot,
            tr.options.subject.body_mass_kg,
            tr.stance_end_s - tr.stance_start_s,
            load,
            tr.peak_force_n,
        ));
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp_dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!(
            "podokin-trial-folder-{}-{name}",
            std::process::id()
        ));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    fn assert_same_files(a: &Path, b: &Path) {
        for name in FILES {
            let (x, y) = (
                std::fs::read(a.join(name)).unwrap(),
                std::fs::read(b.join(name)).unwrap(),
            );
            assert!(
                x == y,
                "{name} differs between {} and {}",
                a.display(),
                b.display()
            );
        }
    }

    #[test]
    fn same_seed_same_bytes_and_walking_trials_unchanged_by_the_static_flag() {
        // Same seed, same static bytes; the metadata says static / mo.
        let (a, b) = (tmp_dir("a"), tmp_dir("b"));
        let opts = SynthOptions::from_seed(9, None, None);
        write_static_trial(&a, &opts).unwrap();
        write_static_trial(&b, &opts).unwrap();
        assert_same_files(&a, &b);
        let meta: serde_json::Value =
            serde_json::from_slice(&std::fs::read(a.join("metadata.json")).unwrap()).unwrap();
        assert_eq!(meta["kind"], "static");
        assert_eq!(meta["marker_set"], "mo");
        let truth: serde_json::Value =
            serde_json::from_slice(&std::fs::read(a.join("truth.json")).unwrap()).unwrap();
        assert!(truth["standing"]["load_bw"].is_number());
        // The files parse as a walking trial's do.
        let read = |n: &str| std::fs::read(a.join(n)).unwrap();
        let p = crate::formats::read_pressure(&read("pressure.apd"), None).unwrap();
        assert_eq!(p.recording.frame_count(), 376);
        let m = crate::formats::read_markers(&read("markers.trc"), None).unwrap();
        assert!(m.warnings.is_empty(), "{:?}", m.warnings);
        assert_eq!(
            (m.trajectories.names.len(), m.trajectories.rate_hz),
            (16, 200.0)
        );
        let q = crate::formats::read_mot(&read("truth.mot")).unwrap();
        assert_eq!(q.times_s, m.trajectories.times_s);
        let g = crate::formats::read_forces(&read("grf.mot"), None).unwrap();
        assert_eq!(g.forces.plates.len(), 1);

        // The CLI with one trial: out/trial_000 is what the plain CLI writes into out.
        let (plain, flagged) = (tmp_dir("plain"), tmp_dir("flagged"));
        run_cli(&plain, 9, 1, None, None).unwrap();
        let summary = run_cli_with(&flagged, 9, 1, None, None, None, true).unwrap();
        assert!(summary.contains("static standing"), "{summary}");
        assert_same_files(&plain, &flagged.join("trial_000"));
        assert_same_files(&a, &flagged.join(STATIC_DIR));
        let walking: serde_json::Value =
            serde_json::from_slice(&std::fs::read(plain.join("metadata.json")).unwrap()).unwrap();
        assert!(walking.get("kind").is_none() && walking["marker_set"] == "pige");
        let wt: serde_json::Value =
            serde_json::from_slice(&std::fs::read(plain.join("truth.json")).unwrap()).unwrap();
        assert!(wt.get("standing").is_none());

        // A cohort of two: the walking trials as without the flag, the same static trial.
        let (c0, c1) = (tmp_dir("c0"), tmp_dir("c1"));
        write_cohort(&c0, 9, 2, None, None).unwrap();
        let c = write_cohort_with(&c1, 9, 2, None, None, None, true).unwrap();
        assert_eq!(c.trials.len(), 2);
        assert_eq!(c.static_trial.as_ref().unwrap().dir, c1.join("static"));
        for t in ["trial_000", "trial_001"] {
            assert_same_files(&c0.join(t), &c1.join(t));
        }
        assert!(!c0.join("static").exists());
        assert_same_files(&a, &c1.join(STATIC_DIR));
        for d in [a, b, plain, flagged, c0, c1] {
            let _ = std::fs::remove_dir_all(d);
        }
    }
}
