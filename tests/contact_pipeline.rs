//! The contact pipeline on a synthetic trial: pressure frames from a
//! generator sole (its own ellipsoids and stiffnesses) on the built-in
//! model -> virtual points -> region fits -> ellipsoids attached to the
//! model's slot bodies -> placement at 50 % stance -> stiffnesses from the
//! force of ten frames. The fitted sole is not the generator's (the virtual
//! points are a pressure-shaped cloud, not its surface), so the checks are
//! on what each stage must achieve, not on recovering the generator.
//!
//! Seen here (printed with --nocapture): on these small footprints the
//! general quadric fit is rejected as a hyperboloid in every region (the
//! bell-shaped summed pressure has an inflection in its tails) and the
//! sphere fallbacks carry the model; the four stiffnesses are poorly
//! determined by ten frames whose regions load together (the fit matches
//! the force but the split between regions is not reliable).

use nalgebra::{Rotation3, Vector3};
use podokin::contact::stiffness::evenly_spaced_frames;
use podokin::contact::{
    attach_fits, build_virtual_points, evaluate, fit_regions, fit_stiffnesses, place_ellipsoids,
    ContactEllipsoid, ContactModel, ContactPlate, ContactWorkspace, FitOptions, InitialCentre,
    PlacementOptions, PlatePose, Region, RegionMasks, StiffnessFrame, VirtualPointOptions,
    DEFAULT_STIFFNESS_PA_PER_M,
};
use podokin::model::{builtin, KinematicsWorkspace, Model};
use podokin::recording::{PressureFormat, PressureGrid, PressureRecording, SensorPlacement};

fn stance_q(model: &Model, t: f64) -> Vec<f64> {
    let mut q = model.default_coordinates();
    q[3] = 0.12 + 0.01 * t;
    q[5] = 0.16;
    // the foot sinks into the plate mid-stance and rises at the ends
    q[4] = 0.004 - 0.008 * (std::f64::consts::PI * t).sin();
    q[6] = 0.05 * (t - 0.5);
    q
}

#[test]
fn pipeline_builds_a_sole_that_explains_the_trial() {
    let model = builtin();
    let grid = PressureGrid {
        rows: 64,
        cols: 64,
        row_pitch_m: 0.00762,
        col_pitch_m: 0.00508,
        first_cell: (0, 0),
        active: vec![true; 4096],
    };
    let pose = PlatePose::default();
    let plate = ContactPlate::new(&grid, pose).unwrap();
    let mut kin = KinematicsWorkspace::new(&model);
    // generator sole, placed at mid-stance
    kin.update(&model, &stance_q(&model, 0.5)).unwrap();
    let semi = [
        Vector3::new(0.032, 0.022, 0.027),
        Vector3::new(0.03, 0.012, 0.022),
        Vector3::new(0.028, 0.016, 0.042),
        Vector3::new(0.016, 0.011, 0.022),
    ];
    let sink = [0.003, 0.001, 0.003, 0.002];
    let k_gen = [4e7, 2e7, 5e7, 3e7];
    let generator = ContactModel {
        ellipsoids: model
            .contact_slots()
            .iter()
            .enumerate()
            .map(|(i, s)| {
                let p = kin.body_to_world(s.body).unwrap();
                ContactEllipsoid {
                    region: s.region.into(),
                    body: s.body.into(),
                    centre_in_body_m: s.initial_centre_in_body.coords,
                    axes_in_body: Rotation3::from_euler_angles(0.0, 0.15 * i as f64, 0.05),
                    semi_axes_m: semi[i],
                    stiffness_pa_per_m: k_gen[i],
                }
                .sunk_below(p, 0.0, sink[i])
            })
            .collect(),
        damping_s_per_m: 0.0,
    };
    // the trial: 41 frames at 200 Hz
    let nf = 41;
    let mut ws = ContactWorkspace::new(&generator, &plate, model.bodies().len());
    let mut frames_pa = Vec::new();
    let mut forces = Vec::new();
    let mut per_region = vec![[0.0f64; 4]; 4096];
    let mut poses = Vec::new();
    for f in 0..nf {
        kin.update(&model, &stance_q(&model, f as f64 / (nf - 1) as f64))
            .unwrap();
        poses.push(kin.body_poses().to_vec());
        forces.push(
            evaluate(&generator, &plate, kin.body_poses(), 0.0, None, &mut ws)
                .unwrap()
                .force_n,
        );
        frames_pa.extend_from_slice(ws.pressure_pa());
        for s in ws.samples() {
            per_region[s.cell][s.ellipsoid] += s.pressure_pa;
        }
    }
    let rec = PressureRecording {
        grid: grid.clone(),
        times_s: (0..nf).map(|f| f as f64 / 200.0).collect(),
        frames_pa,
        peak_pa: None,
        placement: SensorPlacement::FloorPlate,
        side: None,
        format: PressureFormat::PodokinJson,
    };
    // masks: the region loading each cell most (what the pressure stage's masks approximate)
    let masks = RegionMasks {
        region_of_cell: per_region
            .iter()
            .map(|r| {
                let (i, v) =
                    r.iter()
                        .enumerate()
                        .fold((0, 0.0), |b, (i, v)| if *v > b.1 { (i, *v) } else { b });
                (v > 0.0).then(|| Region::ALL[i])
            })
            .collect(),
    };
    let cloud =
        build_virtual_points(&rec, 0..nf, &masks, &pose, &VirtualPointOptions::default()).unwrap();
    let reports = fit_regions(&cloud, &pose, &FitOptions::default());
    for r in &reports {
        eprintln!(
            "{:?}: {} points, fit {:?}, rejected {:?}",
            r.region,
            r.points,
            r.fit.as_ref().map(|f| (f.kind, f.semi_axes_m)),
            r.rejected
        );
    }
    let mid = nf / 2;
    let (mut sole, missing) = attach_fits(
        &reports,
        &model,
        &poses[mid],
        &plate,
        DEFAULT_STIFFNESS_PA_PER_M,
        InitialCentre::FittedFootprint,
    );
    assert!(
        missing.is_empty(),
        "regions without an ellipsoid: {missing:?}"
    );
    let mut ground = 0.0;
    let placement = place_ellipsoids(
        &mut sole,
        &plate,
        &poses[mid],
        rec.frame(mid),
        &mut ground,
        &PlacementOptions::default(),
    )
    .unwrap();
    eprintln!("placement: {placement:?}");
    assert!(
        placement.final_cost < 0.2 * placement.initial_cost,
        "{placement:?}"
    );
    let frames: Vec<StiffnessFrame> = evenly_spaced_frames(0..nf, 10)
        .into_iter()
        .map(|f| StiffnessFrame {
            body_to_world: poses[f].clone(),
            measured_force_n: forces[f],
        })
        .collect();
    // every region got an ellipsoid (sparse ones through the fallbacks)
    assert!(reports.iter().all(|r| r.fit.is_some()));
    let stiff = fit_stiffnesses(&sole, &plate, &frames, ground).unwrap();
    let peak = forces.iter().cloned().fold(0.0, f64::max);
    eprintln!("stiffness: {stiff:?}, peak force {peak} N");
    assert!(
        stiff.rms_force_error_n < 0.1 * peak,
        "rms {} vs peak {peak}",
        stiff.rms_force_error_n
    );
    assert!(stiff.stiffness_pa_per_m.iter().all(|k| *k >= 0.0));
}
