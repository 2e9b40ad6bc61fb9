//! dp/dq through the model's body Jacobians against central finite
//! differences in q, on the built-in foot model with four ellipsoids.

use nalgebra::{Rotation3, Vector3};
use podokin::contact::{
    evaluate, pressure_jacobian, ContactEllipsoid, ContactModel, ContactPlate, ContactWorkspace,
    PlatePose, PressureJacobianWorkspace,
};
use podokin::model::{builtin, KinematicsWorkspace, Model};
use podokin::recording::PressureGrid;

/// Four ellipsoids at the model's initial slot centres, each sunk 4-7 mm
/// into the plate at the pose `q0`.
fn setup() -> (Model, ContactModel, ContactPlate, Vec<f64>) {
    let model = builtin();
    let mut q0 = model.default_coordinates();
    // a little of every foot coordinate, so all axes are exercised
    for (i, v) in q0.iter_mut().enumerate().skip(6) {
        *v = 0.03 * ((i % 3) as f64 - 1.0) + 0.01;
    }
    q0[0] = 0.02;
    q0[2] = 0.1;
    q0[3] = 0.12; // shank forward onto the plate
    q0[5] = 0.16;
    let mut kin = KinematicsWorkspace::new(&model);
    kin.update(&model, &q0).unwrap();
    let semi = [
        Vector3::new(0.03, 0.02, 0.025),
        Vector3::new(0.035, 0.015, 0.02),
        Vector3::new(0.025, 0.015, 0.04),
        Vector3::new(0.015, 0.01, 0.02),
    ];
    let sink = [0.006, 0.004, 0.007, 0.005];
    let ellipsoids = model
        .contact_slots()
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let pose = kin.body_to_world(s.body).unwrap();
            let axes = Rotation3::from_euler_angles(0.1, 0.2 * i as f64, -0.1);
            // the lowest point `sink` below y = 0
            ContactEllipsoid {
                region: s.region.into(),
                body: s.body.into(),
                centre_in_body_m: s.initial_centre_in_body.coords,
                axes_in_body: axes,
                semi_axes_m: semi[i],
                stiffness_pa_per_m: 3e7,
            }
            .sunk_below(pose, 0.0, sink[i])
        })
        .collect();
    let grid = PressureGrid {
        rows: 64,
        cols: 64,
        row_pitch_m: 0.00762,
        col_pitch_m: 0.00508,
        first_cell: (0, 0),
        active: vec![true; 4096],
    };
    let plate = ContactPlate::new(&grid, PlatePose::default()).unwrap();
    (
        model,
        ContactModel {
            ellipsoids,
            damping_s_per_m: 0.0,
        },
        plate,
        q0,
    )
}

fn pressures(
    model: &Model,
    contact: &ContactModel,
    plate: &ContactPlate,
    q: &[f64],
    kin: &mut KinematicsWorkspace,
    ws: &mut ContactWorkspace,
) -> (Vec<f64>, f64) {
    kin.update(model, q).unwrap();
    let f = evaluate(contact, plate, kin.body_poses(), 0.0, None, ws)
        .unwrap()
        .force_n;
    (ws.pressure_pa().to_vec(), f)
}

/// Every contact cell's dp/dq_c and dF/dq_c against central differences
/// (step 1e-7 rad or m). Tolerance per entry 1e-7 k + 1e-5 |analytic|: FD
/// truncation eps^2 p''' is ~1e-14 k / R^2 (about 1e-4 Pa/rad here), far below;
/// the margin covers cells near the outline, where the thickness is only
/// piecewise smooth (cells within 1e-5 m of it are skipped).
#[test]
fn pressure_jacobian_in_q_matches_finite_differences() {
    let (model, contact, plate, q0) = setup();
    let nb = model.bodies().len();
    let mut kin = KinematicsWorkspace::new(&model);
    let mut ws = ContactWorkspace::new(&contact, &plate, nb);
    let mut jws = PressureJacobianWorkspace::new(&model, &contact, &plate);
    let (_, _f0) = pressures(&model, &contact, &plate, &q0, &mut kin, &mut ws);
    for e in 0..4 {
        assert!(
            ws.penetration_volume_m3()[e] > 0.0,
            "ellipsoid {e} must touch"
        );
    }
    pressure_jacobian(&model, &kin, &ws, &mut jws).unwrap();
    let rows = jws.rows().to_vec();
    let robust: Vec<bool> = rows
        .iter()
        .map(|c| {
            ws.samples()
                .iter()
                .filter(|s| s.cell == *c)
                .all(|s| s.penetration_m > 1e-5)
        })
        .collect();
    let df = jws.d_force_dq().to_vec();
    let eps = 1e-7;
    let k = 3e7;
    let mut ws2 = ContactWorkspace::new(&contact, &plate, nb);
    let mut checked = 0;
    for c in 0..model.coordinate_count() {
        let mut qp = q0.clone();
        qp[c] += eps;
        let mut qm = q0.clone();
        qm[c] -= eps;
        let (pp, fp) = pressures(&model, &contact, &plate, &qp, &mut kin, &mut ws2);
        let (pm, fm) = pressures(&model, &contact, &plate, &qm, &mut kin, &mut ws2);
        for (r, cell) in rows.iter().enumerate() {
            if !robust[r] {
                continue;
            }
            let fd = (pp[*cell] - pm[*cell]) / (2.0 * eps);
            let an = jws.row(r).unwrap()[c];
            assert!(
                (fd - an).abs() < 1e-7 * k + 1e-5 * an.abs(),
                "cell {cell} coord {c}: fd {fd} analytic {an}"
            );
            checked += 1;
        }
        let fd = (fp - fm) / (2.0 * eps);
        assert!(
            (fd - df[c]).abs() < 1e-5 * df.iter().map(|v| v.abs()).fold(1.0, f64::max),
            "force coord {c}: fd {fd} analytic {}",
            df[c]
        );
    }
    assert!(checked > 14 * 50, "checked {checked}");
    // every foot coordinate moves some pressure, so the test is not vacuous
    for c in 6..14 {
        assert!(
            (0..rows.len()).any(|r| jws.row(r).unwrap()[c].abs() > 1.0),
            "coordinate {c} has no pressure gradient"
        );
    }
}

/// The contact model round-trips through the model's contact slots.
#[test]
fn contact_model_round_trips_through_model_slots() {
    let (model, contact, _, _) = setup();
    let with = contact.into_model_slots(&model).unwrap();
    let back = ContactModel::from_model_slots(&with, 0.0);
    assert_eq!(back.ellipsoids.len(), 4);
    for (a, b) in back.ellipsoids.iter().zip(&contact.ellipsoids) {
        assert_eq!(a.region, b.region);
        assert_eq!(a.body, b.body);
        assert!((a.centre_in_body_m - b.centre_in_body_m).norm() < 1e-15);
        assert!((a.axes_in_body.matrix() - b.axes_in_body.matrix()).norm() < 1e-12);
        assert_eq!(a.semi_axes_m, b.semi_axes_m);
    }
}
