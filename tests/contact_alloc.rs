//! The contact evaluation (and the chain kinematics -> evaluate ->
//! pressure_jacobian) does not allocate: a counting global allocator
//! wraps the system one, and the number of allocations made by this thread
//! during repeated evaluations (after the workspace is built) must be zero.
//! One test per file, so no other test thread allocates concurrently
//! (the counter is thread-local anyway).


use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};
use podokin::contact::{
    evaluate, BodyIndex, ContactEllipsoid, ContactModel, ContactPlate, ContactWorkspace, PlatePose,
    Region,
};
use podokin::contact::{pressure_jacobian, PressureJacobianWorkspace};
use podokin::model::{builtin, KinematicsWorkspace};
use podokin::recording::PressureGrid;

#[path = "support/alloc.rs"]
mod counting_alloc;
use counting_alloc::allocations;

#[test]
fn evaluation_does_not_allocate() {
    let grid = PressureGrid {
        rows: 64,
        cols: 64,
        row_pitch_m: 0.00762,
        col_pitch_m: 0.00508,
        first_cell: (0, 0),
        active: vec![true; 4096],
    };
    let plate = ContactPlate::new(&grid, PlatePose::default()).unwrap();
    let regions = [
        Region::Calcaneus,
        Region::Midfoot,
        Region::Forefoot,
        Region::Toes,
    ];
    let model = ContactModel {
        ellipsoids: (0..4)
            .map(|i| ContactEllipsoid {
                region: regions[i],
                body: BodyIndex(i),
                centre_in_body_m: Vector3::new(0.0, -0.02, 0.0),
                axes_in_body: Rotation3::from_euler_angles(0.1 * i as f64, 0.3, 0.0),
                semi_axes_m: Vector3::new(0.035, 0.025, 0.03),
                stiffness_pa_per_m: 3e7,
            })
            .collect(),
        damping_s_per_m: 0.2,
    };
    let poses: Vec<Isometry3<f64>> = (0..4)
        .map(|i| {
            Isometry3::from_parts(
                Translation3::new(0.05 + 0.06 * i as f64, 0.03, 0.15),
                UnitQuaternion::from_euler_angles(0.0, 0.1, 0.05),
            )
        })
        .collect();
    let twists = vec![[0.1, 0.2, -0.3, 0.0, -0.1, 0.02]; 4];
    let mut ws = ContactWorkspace::new(&model, &plate, 4);
    let before = allocations();
    let mut cells = 0;
    for step in 0..200 {
        // a fixed-size copy on the stack, so the loop itself does not allocate
        let mut p = [poses[0], poses[1], poses[2], poses[3]];
        // sink the bodies progressively: contact patches grow and shrink
        for (i, pose) in p.iter_mut().enumerate() {
            pose.translation.vector.y -= 0.0001 * ((step + 17 * i) % 150) as f64;
        }
        let s = evaluate(
            &model,
            &plate,
            &p,
            0.0,
            if step % 2 == 0 { Some(&twists) } else { None },
            &mut ws,
        )
        .unwrap();
        cells += s.contact_cells;
    }
    let during = allocations() - before;
    // the counter sees allocations (so the zero above can fail)
    let probe = allocations();
    let v: Vec<u8> = Vec::with_capacity(std::hint::black_box(16));
    assert!(allocations() > probe && v.capacity() >= 16);
    assert!(cells > 1000, "the loop must exercise contact: {cells}");
    assert_eq!(during, 0, "evaluate allocated {during} times in 200 calls");

    // the model chain: kinematics update, contact evaluation, dp/dq
    let fm = builtin();
    let contact = ContactModel {
        ellipsoids: fm
            .contact_slots()
            .iter()
            .map(|s| ContactEllipsoid {
                region: s.region.into(),
                body: s.body.into(),
                centre_in_body_m: s.initial_centre_in_body.coords - Vector3::new(0.0, 0.02, 0.0),
                axes_in_body: Rotation3::identity(),
                semi_axes_m: Vector3::new(0.03, 0.02, 0.025),
                stiffness_pa_per_m: 3e7,
            })
            .collect(),
        damping_s_per_m: 0.0,
    };
    let mut kin = KinematicsWorkspace::new(&fm);
    let mut cws = ContactWorkspace::new(&contact, &plate, fm.bodies().len());
    let mut jws = PressureJacobianWorkspace::new(&fm, &contact, &plate);
    let mut q = fm.default_coordinates();
    q[3] = 0.15;
    q[5] = 0.15;
    let before = allocations();
    let mut rows = 0;
    for step in 0..100 {
        q[4] = -0.0001 * step as f64;
        kin.update(&fm, &q).unwrap();
        evaluate(&contact, &plate, kin.body_poses(), 0.0, None, &mut cws).unwrap();
        pressure_jacobian(&fm, &kin, &cws, &mut jws).unwrap();
        rows += jws.rows().len();
    }
    let during = allocations() - before;
    assert!(rows > 1000, "the loop must exercise contact: {rows}");
    assert_eq!(
        during, 0,
        "kinematics + evaluate + pressure_jacobian allocated {during} times in 100 calls"
    );
}
