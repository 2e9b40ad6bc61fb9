//! `podokin estimate` and `podokin calibrate`: the files of one trial read,
//! the pipeline ([`crate::estimator::estimate_trial`],
//! [`crate::estimator::calibrate_sole`]) run, its results written.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use clap::Args;

use crate::estimator::{
    calibrate_sole, estimate_trial, CalibrateOptions, Calibration, EstimateOptions,
    EstimateTrialError, MarkerSet, TrialInput,
};
use crate::recording::{ForceRecording, MarkerTrajectories, PressureRecording};
use crate::upload_metadata::{MarkerSetName, TrialMetadata};

/// `estimate` flags.
#[derive(Debug, Clone, Args)]
pub struct EstimateArgs {
    /// Pressure file (any accepted format).
    #[arg(long)]
    pub pressure: PathBuf,
    /// Markers (TRC or C3D).
    #[arg(long)]
    pub markers: PathBuf,
    /// Ground reaction force (.mot/.sto or C3D).
    #[arg(long)]
    pub grf: Option<PathBuf>,
    /// mo | amp | pig | pige | 2m | 1m (default pige).
    #[arg(long)]
    pub marker_set: Option<String>,
    /// `builtin` or an OpenSim `.osim` file.
    #[arg(long)]
    pub model: Option<String>,
    /// Plate pose JSON `{origin, row_axis, col_axis}` (default: docs/conventions.md).
    #[arg(long)]
    pub plate_pose: Option<PathBuf>,
    /// `L` or `R` (default: the pressure file's).
    #[arg(long)]
    pub side: Option<String>,
    /// The patient's calibrated sole (`sole.json` of `podokin calibrate`);
    /// without it the sole is fitted to this trial alone.
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// Output directory: kinematics.mot and summary.json.
    #[arg(long)]
    pub out: PathBuf,
}

/// `calibrate` flags.
#[derive(Debug, Clone, Args)]
pub struct CalibrateArgs {
    /// The static trial's pressure file (any accepted format).
    #[arg(long)]
    pub pressure: PathBuf,
    /// Its markers (TRC or C3D), every marker of the set.
    #[arg(long)]
    pub markers: PathBuf,
    /// mo | amp | pige ... (default mo: every marker of the full set).
    #[arg(long, default_value = "mo")]
    pub marker_set: String,
    /// `builtin` or an OpenSim `.osim` file.
    #[arg(long)]
    pub model: Option<String>,
    /// Plate pose JSON `{origin, row_axis, col_axis}` (default: docs/conventions.md).
    #[arg(long)]
    pub plate_pose: Option<PathBuf>,
    /// `L` or `R` (default: the pressure file's).
    #[arg(long)]
    pub side: Option<String>,
    /// The patient's body mass, kg (checks the load: about half the weight
    /// on the plate foot).
    #[arg(long)]
    pub body_mass: Option<f64>,
    /// The trial is a walking trial with the full marker set (the thesis'
    /// placement frame), not a static one.
    #[arg(long)]
    pub walking: bool,
    /// Output directory: sole.json and summary.json.
    #[arg(long)]
    pub out: PathBuf,
}

fn read(path: &Path) -> Result<Vec<u8>, String> {
    std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))
}

fn parse_err(path: &Path, e: impl std::fmt::Display) -> String {
    format!("{}: {e}", path.display())
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| parse_err(dir, e))?;
    let p = dir.join(name);
    std::fs::write(&p, bytes).map_err(|e| parse_err(&p, e))
}

fn estimate_err(e: EstimateTrialError) -> String {
    format!("{e} ({})", e.code())
}

/// One trial's files, read.
struct TrialFiles {
    pressure: PressureRecording,
    markers: MarkerTrajectories,
    forces: Option<ForceRecording>,
    setup: crate::estimator::RecordingSetup,
    model: Option<crate::model::Model>,
    model_xml: Option<String>,
}

impl TrialFiles {
    #[allow(clippy::too_many_arguments)]
    fn read(
        pressure: &Path,
        markers: &Path,
        grf: Option<&Path>,
        model: Option<&str>,
        plate_pose: Option<&Path>,
        side: Option<&str>,
        marker_set: MarkerSetName,
    ) -> Result<TrialFiles, String> {
        let prec = crate::formats::read_pressure(&read(pressure)?, None)
            .map_err(|e| parse_err(pressure, e))?
            .recording;
        let mrec = crate::formats::read_markers(&read(markers)?, None)
            .map_err(|e| parse_err(markers, e))?
            .trajectories;
        let frec = match grf {
            Some(p) => Some(
                crate::formats::read_forces(&read(p)?, None)
                    .map_err(|e| parse_err(p, e))?
                    .forces,
            ),
            None => None,
        };
        let (model, model_xml) = match model {
            None | Some("builtin") => (None, None),
            Some(path) => {
                let p = Path::new(path);
                let xml = String::from_utf8(read(p)?).map_err(|e| parse_err(p, e))?;
                let m = crate::model::import_osim(&xml).map_err(|e| parse_err(p, e))?.0;
                (Some(m), Some(xml))
            }
        };
        let pose = match plate_pose {
            None => crate::upload_metadata::PlatePose::default(),
            Some(p) => crate::upload_metadata::parse_plate_pose(&read(p)?).map_err(|e| parse_err(p, e))?,
        };
        let side = super::parse_side(side)?.or(prec.side).ok_or_else(|| {
            "--side L|R is needed: the pressure file does not state the foot".to_string()
        })?;
        let meta = TrialMetadata {
            side,
            condition: String::new(),
            marker_set,
            marker_map: BTreeMap::new(),
            plate_pose: pose,
            pressure_start_s: 0.0,
            units: BTreeMap::new(),
            stance: None,
            kind: crate::upload_metadata::TrialKind::Walking,
        };
        Ok(TrialFiles {
            pressure: prec,
            markers: mrec,
            forces: frec,
            setup: crate::analysis::recording_setup(&meta),
            model,
            model_xml,
        })
    }

    fn input(&self) -> TrialInput<'_> {
        TrialInput {
            pressure: &self.pressure,
            markers: &self.markers,
            forces: self.forces.as_ref(),
            setup: &self.setup,
        }
    }
}

fn marker_set(s: Option<&str>) -> Result<MarkerSet, String> {
    match s {
        None => Ok(MarkerSet::Pige),
        Some(s) => MarkerSet::parse(s)
            .ok_or_else(|| format!("--marker-set {s}: expected mo, amp, pig, pige, 2m or 1m")),
    }
}

/// `podokin estimate`: reads the files, runs the pipeline and writes
/// `out/kinematics.mot` (all coordinates, rotations in degrees, one row per
/// marker frame of stance), `out/summary.json` (the whole
/// [`crate::estimator::TrialKinematics`], with the full contact model
/// `podokin predict` needs) and, for an `.osim` model, a copy as
/// `out/model.osim`. Without `--plate-pose` the default pose applies
/// (docs/conventions.md: origin 0, rows along lab x, columns along lab z).
pub fn run_estimate(a: EstimateArgs) -> Result<(), String> {
    let set = marker_set(a.marker_set.as_deref())?;
    let files = TrialFiles::read(
        &a.pressure,
        &a.markers,
        a.grf.as_deref(),
        a.model.as_deref(),
        a.plate_pose.as_deref(),
        a.side.as_deref(),
        MarkerSetName::set(MarkerSet::Pige),
    )?;
    let calibration = match &a.calibration {
        Some(p) => Some(Calibration::from_json(&read(p)?).map_err(|e| parse_err(p, e))?),
        None => None,
    };
    let opts = EstimateOptions {
        model: files.model.clone(),
        marker_set: Some(set),
        calibration,
        ..EstimateOptions::default()
    };
    let k = estimate_trial(&files.input(), &opts, &mut |_| true).map_err(estimate_err)?;
    let mut mot = Vec::new();
    crate::formats::write_mot(&k.to_mot(), &mut mot);
    write(&a.out, "kinematics.mot", &mot)?;
    let json = serde_json::to_vec_pretty(&k).map_err(|e| e.to_string())?;
    write(&a.out, "summary.json", &json)?;
    // `podokin predict --trial out` simulates on the same model.
    if let Some(xml) = &files.model_xml {
        write(&a.out, "model.osim", xml.as_bytes())?;
    }
    println!(
        "estimated {} frames of stance ({:.3}-{:.3} s) with marker set {}{}; {} did not converge; wrote {} and {}",
        k.frames.len(),
        k.stance.t0_s,
        k.stance.t1_s,
        k.marker_set.name(),
        if k.calibration.is_some() { ", calibrated" } else { ", uncalibrated" },
        k.non_converged_frames.len(),
        a.out.join("kinematics.mot").display(),
        a.out.join("summary.json").display()
    );
    Ok(())
}

/// `podokin calibrate`: the patient's sole from a static trial
/// ([`crate::estimator::calibrate_sole`]), written as `out/sole.json` (the
/// versioned [`Calibration`]) and `out/summary.json` (its summary: pose,
/// fit residuals, warnings).
pub fn run_calibrate(a: CalibrateArgs) -> Result<(), String> {
    let set = marker_set(Some(&a.marker_set))?;
    let files = TrialFiles::read(
        &a.pressure,
        &a.markers,
        None,
        a.model.as_deref(),
        a.plate_pose.as_deref(),
        a.side.as_deref(),
        MarkerSetName::set(MarkerSet::Mo),
    )?;
    let opts = CalibrateOptions {
        estimate: EstimateOptions {
            model: files.model.clone(),
            marker_set: Some(set),
            ..EstimateOptions::default()
        },
        body_mass_kg: a.body_mass,
        from_walking: a.walking,
        ..CalibrateOptions::default()
    };
    let cal = calibrate_sole(&files.input(), &opts).map_err(estimate_err)?;
    let sole = serde_json::to_vec_pretty(&cal).map_err(|e| e.to_string())?;
    write(&a.out, "sole.json", &sole)?;
    let summary = serde_json::to_vec_pretty(&cal.summary).map_err(|e| e.to_string())?;
    write(&a.out, "summary.json", &summary)?;
    println!(
        "calibrated {} ellipsoids from {} frames (marker RMS {:.1} mm, mean force {:.0} N); wrote {}",
        cal.contact.ellipsoids.len(),
        cal.summary.fit_frames,
        cal.summary.marker_rms_m * 1e3,
        cal.summary.mean_force_n,
        a.out.join("sole.json").display()
    );
    for w in &cal.summary.warnings {
        println!("warning: {w}");
    }
    Ok(())
}
