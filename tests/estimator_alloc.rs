//! The estimator's iterations do not allocate: a frame solve allocates only
//! its result (the coordinate and marker-distance vectors), however many
//! iterations it runs. Counting global allocator, thread-local counter, one
//! test in this file.


use nalgebra::{Rotation3, Vector3};
use podokin::contact::{
    evaluate, ContactEllipsoid, ContactModel, ContactPlate, ContactWorkspace, PlatePose,
};
use podokin::estimator::{Estimator, FrameObservation, MarkerSet, Weights};
use podokin::model::{builtin, KinematicsWorkspace};
use podokin::recording::PressureGrid;

#[path = "support/alloc.rs"]
mod counting_alloc;
use counting_alloc::allocations;

#[test]
fn frame_solve_allocates_only_its_result() {
    let model = builtin();
    let mut q = model.default_coordinates();
    q[3] = 0.12;
    q[5] = 0.16;
    let mut kin = KinematicsWorkspace::new(&model);
    kin.update(&model, &q).unwrap();
    let ellipsoids = model
        .contact_slots()
        .iter()
        .map(|s| {
            let pose = kin.body_to_world(s.body).unwrap();
            ContactEllipsoid {
                region: s.region.into(),
                body: s.body.into(),
                centre_in_body_m: s.initial_centre_in_body.coords,
                axes_in_body: Rotation3::identity(),
                semi_axes_m: Vector3::new(0.03, 0.015, 0.025),
                stiffness_pa_per_m: 3e7,
            }
            .sunk_below(pose, 0.0, 0.005)
        })
        .collect();
    let contact = ContactModel {
        ellipsoids,
        damping_s_per_m: 0.0,
    };
    let grid = PressureGrid {
        rows: 64,
        cols: 64,
        row_pitch_m: 0.00762,
        col_pitch_m: 0.00508,
        first_cell: (0, 0),
        active: vec![true; 4096],
    };
    let plate = ContactPlate::new(&grid, PlatePose::default()).unwrap();
    q[6] += 0.05;
    q[12] -= 0.05;
    kin.update(&model, &q).unwrap();
    let markers: Vec<Option<Vector3<f64>>> = kin
        .markers_in_world()
        .iter()
        .map(|p| Some(p.coords))
        .collect();
    let mut cws = ContactWorkspace::new(&contact, &plate, model.bodies().len());
    let force = evaluate(&contact, &plate, kin.body_poses(), 0.0, None, &mut cws)
        .unwrap()
        .force_n;
    let pressure = cws.pressure_pa().to_vec();
    let w = Weights::for_set(MarkerSet::Pige, true, 0.01);
    let est = Estimator::new(
        &model,
        &contact,
        &plate,
        0.0,
        MarkerSet::Pige,
        w,
        1e4,
        800.0,
    )
    .unwrap();
    let mut ws = est.workspace();
    let obs = FrameObservation {
        pressure_pa: Some(&pressure),
        markers_m: &markers,
        vertical_force_n: Some(force),
    };
    let start: Vec<f64> = q.iter().map(|v| v - 0.03).collect();
    let before = allocations();
    let r = est.solve_frame(&obs, &start, &w, &[], &mut ws).unwrap();
    let during = allocations() - before;
    assert!(
        r.iterations >= 3,
        "the solve must iterate: {}",
        r.iterations
    );
    // the result's two vectors
    assert!(
        during <= 2,
        "solve_frame allocated {during} times over {} iterations",
        r.iterations
    );
}
