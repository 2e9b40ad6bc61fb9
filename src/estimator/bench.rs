//! Speed benchmark of the estimator (issue 5 "Speed"): one synthetic stance
//! on the built-in model and a 64 x 64 footscan-sized plate, timed with
//! `std::time::Instant` around [`super::estimate_stance`] only (data
//! generation excluded). The CLI's `bench` command prints its figures; the
//! target is under 0.5 s for 120 marker frames on one core, in a release
//! build.
//!
//! The trial is generated from the same contact model the estimator uses
//! (an inverse crime): fine for timing, not for accuracy, which the accuracy
//! benchmark measures on trials from the synthetic-trial generator.

use std::time::Instant;

use nalgebra::{Rotation3, Vector3};

use super::{
    estimate_stance, Estimator, EstimatorError, FrameObservation, MarkerSet, TrackingOptions,
    Weights,
};
use crate::contact::{
    evaluate, ContactEllipsoid, ContactModel, ContactPlate, ContactWorkspace, PlatePose,
    DEFAULT_STIFFNESS_PA_PER_M,
};
use crate::model::{builtin, KinematicsWorkspace, Model};
use crate::recording::{MarkerTrajectories, PressureGrid};

/// Figures of one benchmark run.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StanceBenchmark {
    /// Marker frames estimated.
    pub frames: usize,
    /// Plate cells.
    pub plate_cells: usize,
    /// Wall time of the estimation, s.
    pub seconds: f64,
    /// Per frame, s.
    pub seconds_per_frame: f64,
    /// Frames flagged converged.
    pub converged_frames: usize,
    /// Mean LM iterations per frame.
    pub mean_iterations: f64,
    /// Largest foot-coordinate error against the generating pose, rad
    /// (a sanity check that the timed run did real work).
    pub max_foot_error_rad: f64,
}

/// The synthetic stance: coordinates at stance fraction t in [0, 1].
fn stance_q(model: &Model, t: f64) -> Vec<f64> {
    let mut q = model.default_coordinates();
    let s = (std::f64::consts::PI * t).sin();
    q[3] = 0.12 + 0.03 * t;
    q[4] = 0.002 - 0.004 * s;
    q[5] = 0.16;
    q[6] = 0.12 * (t - 0.4); // ankle
    q[7] = 0.05 * s; // subtalar
    q[8] = 0.03 * s;
    q[9] = -0.02 * s;
    q[12] = -0.15 * t * t; // mtp
    q
}

/// Runs the benchmark: `frames` marker frames of PiGe markers + pressure.
pub fn synthetic_stance_benchmark(frames: usize) -> Result<StanceBenchmark, EstimatorError> {
    synthetic_stance_benchmark_with_data(frames).map(|r| r.0)
}

/// [`synthetic_stance_benchmark`], also returning the model and the
/// markers of the run (all model markers, model order), for timing
/// another tool on the same frames.
pub fn synthetic_stance_benchmark_with_data(
    frames: usize,
) -> Result<(StanceBenchmark, Model, MarkerTrajectories), EstimatorError> {
    let model = builtin();
    let grid = PressureGrid {
        rows: 64,
        cols: 64,
        row_pitch_m: 0.00762,
        col_pitch_m: 0.00508,
        first_cell: (0, 0),
        active: vec![true; 4096],
    };
    let plate = ContactPlate::new(&grid, PlatePose::default())?;
    let mut kin = KinematicsWorkspace::new(&model);
    let kin_err = |e: crate::model::KinematicsError| EstimatorError::Kinematics {
        message: e.to_string(),
    };
    kin.update(&model, &stance_q(&model, 0.5))
        .map_err(kin_err)?;
    let semi = [
        Vector3::new(0.03, 0.02, 0.025),
        Vector3::new(0.035, 0.015, 0.02),
        Vector3::new(0.025, 0.015, 0.04),
        Vector3::new(0.015, 0.01, 0.02),
    ];
    let mut ellipsoids = Vec::new();
    for (i, s) in model.contact_slots().iter().enumerate() {
        let pose = *kin.body_to_world(s.body).map_err(kin_err)?;
        let e = ContactEllipsoid {
            region: s.region.into(),
            body: s.body.into(),
            centre_in_body_m: s.initial_centre_in_body.coords,
            axes_in_body: Rotation3::identity(),
            semi_axes_m: semi.get(i).copied().unwrap_or(Vector3::repeat(0.02)),
            stiffness_pa_per_m: DEFAULT_STIFFNESS_PA_PER_M,
        };
        ellipsoids.push(e.sunk_below(&pose, 0.0, 0.004));
    }
    let contact = ContactModel {
        ellipsoids,
        damping_s_per_m: 0.0,
    };
    let mut cws = ContactWorkspace::new(&contact, &plate, model.bodies().len());
    let mut truth = Vec::with_capacity(frames);
    let mut markers = Vec::with_capacity(frames);
    let mut pressure = Vec::with_capacity(frames);
    for f in 0..frames {
        let q = stance_q(&model, f as f64 / (frames.max(2) - 1) as f64);
        kin.update(&model, &q).map_err(kin_err)?;
        markers.push(
            kin.markers_in_world()
                .iter()
                .map(|p| Some(p.coords))
                .collect::<Vec<_>>(),
        );
        evaluate(&contact, &plate, kin.body_poses(), 0.0, None, &mut cws)?;
        pressure.push(cws.pressure_pa().to_vec());
        truth.push(q);
    }
    let obs: Vec<FrameObservation> = (0..frames)
        .map(|f| FrameObservation {
            pressure_pa: Some(&pressure[f]),
            markers_m: &markers[f],
            vertical_force_n: None,
        })
        .collect();
    let w = Weights::for_set(MarkerSet::Pige, false, super::DEFAULT_PRIOR_WEIGHT);
    let est = Estimator::new(
        &model,
        &contact,
        &plate,
        0.0,
        MarkerSet::Pige,
        w,
        super::DEFAULT_MARKER_SCALE_PER_M2,
        800.0,
    )?;
    let start = Instant::now();
    let out = estimate_stance(&est, &obs, &w, &TrackingOptions::default())?;
    let seconds = start.elapsed().as_secs_f64();
    let max_err = out
        .iter()
        .zip(&truth)
        .map(|(r, q)| {
            r.q.iter()
                .zip(q)
                .skip(6)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max)
        })
        .fold(0.0, f64::max);
    let trajectories = MarkerTrajectories {
        names: model.markers().iter().map(|m| m.name.clone()).collect(),
        rate_hz: 200.0,
        times_s: (0..frames).map(|f| f as f64 / 200.0).collect(),
        positions_m: markers
            .iter()
            .flat_map(|fr| fr.iter().map(|p| p.map(|v| [v.x, v.y, v.z])))
            .collect(),
    };
    let bench = StanceBenchmark {
        frames,
        plate_cells: plate.cell_count(),
        seconds,
        seconds_per_frame: seconds / frames.max(1) as f64,
        converged_frames: out.iter().filter(|r| r.converged).count(),
        mean_iterations: out.iter().map(|r| r.iterations as f64).sum::<f64>()
            / frames.max(1) as f64,
        max_foot_error_rad: max_err,
    };
    Ok((bench, model, trajectories))
}
