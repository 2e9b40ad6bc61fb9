//! Elastic foundation: closed-form forces and centres of pressure, and
//! every analytic gradient against central finite differences.

use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};
use podokin::contact::{
    evaluate, BodyIndex, ContactEllipsoid, ContactModel, ContactPlate, ContactWorkspace, PlatePose,
    Region,
};
use podokin::recording::PressureGrid;
use proptest::prelude::*;

fn grid(rows: usize, cols: usize, pitch: f64) -> PressureGrid {
    PressureGrid {
        rows,
        cols,
        row_pitch_m: pitch,
        col_pitch_m: pitch,
        first_cell: (0, 0),
        active: vec![true; rows * cols],
    }
}

fn ellipsoid(
    body: usize,
    centre: Vector3<f64>,
    axes: Rotation3<f64>,
    semi: Vector3<f64>,
    k: f64,
) -> ContactEllipsoid {
    ContactEllipsoid {
        region: Region::Calcaneus,
        body: BodyIndex(body),
        centre_in_body_m: centre,
        axes_in_body: axes,
        semi_axes_m: semi,
        stiffness_pa_per_m: k,
    }
}

/// Volume of the part of an ellipsoid (semi-axes abc, half height h_s along
/// up) below a horizontal plane at height `centre_height` below its centre:
/// the affine map to the unit sphere keeps planes and volume ratios, so it
/// is abc times the unit-sphere cap pi H^2 (1 - H/3), H = 1 - t, t =
/// centre_height / h_s. Returns (volume, centroid offset along the
/// conjugate direction in unit-sphere units, 3 (2 - H)^2 / (4 (3 - H))).
fn cap(abc: f64, centre_height: f64, h_s: f64) -> (f64, f64) {
    let hh = 1.0 - centre_height / h_s;
    (
        abc * std::f64::consts::PI * hh * hh * (1.0 - hh / 3.0),
        3.0 * (2.0 - hh).powi(2) / (4.0 * (3.0 - hh)),
    )
}

fn press(
    model: &ContactModel,
    plate: &ContactPlate,
    poses: &[Isometry3<f64>],
) -> (podokin::contact::ContactSummary, ContactWorkspace) {
    let mut ws = ContactWorkspace::new(model, plate, poses.len());
    let s = evaluate(model, plate, poses, 0.0, None, &mut ws).unwrap();
    (s, ws)
}

/// Sphere of radius R pressed delta into the ground: the penetration
/// integrates to the volume below the plane, the cap pi delta^2 (R -
/// delta/3), so F = k pi delta^2 (R - delta/3). Checked for a shallow press
/// and one past the centre (delta > R, where the thickness formula
/// min(0, y_high) - y_low matters). Discretisation: midpoint rule on
/// 0.25 mm cells; the error is O(pitch^2) (measured: shrinks ~4x per
/// halving), below 2e-4 relative here.
#[test]
fn sphere_force_is_the_cap_volume_times_k() {
    let r = 0.03;
    let k = 2e7;
    let pitch = 0.25e-3;
    let n = (0.08 / pitch) as usize; // 8 cm square, sphere centred at 4 cm
    let plate = ContactPlate::new(&grid(n, n, pitch), PlatePose::default()).unwrap();
    for delta in [0.005, 0.045] {
        let model = ContactModel {
            ellipsoids: vec![ellipsoid(
                0,
                Vector3::new(0.04, r - delta, 0.04),
                Rotation3::identity(),
                Vector3::repeat(r),
                k,
            )],
            damping_s_per_m: 0.0,
        };
        let (s, _) = press(&model, &plate, &[Isometry3::identity()]);
        let exact = k * std::f64::consts::PI * delta * delta * (r - delta / 3.0);
        let rel = (s.force_n - exact).abs() / exact;
        eprintln!(
            "sphere delta {delta}: force {} N, closed form {exact} N, rel {rel:e}",
            s.force_n
        );
        assert!(
            rel < 2e-4,
            "delta {delta}: force {} vs {exact} (rel {rel:e})",
            s.force_n
        );
        // symmetric press: the COP is the sphere centre's ground projection
        let cop = s.cop_lab_m.unwrap();
        assert!(
            (cop.x - 0.04).abs() < 1e-12 && (cop.z - 0.04).abs() < 1e-12 && cop.y.abs() < 1e-15,
            "cop {cop:?}"
        );
    }
}

/// The discretisation error halves twice per halving of the pitch
/// (midpoint rule, O(h^2)), so the cell sum converges to the closed form.
#[test]
fn sphere_force_converges_with_the_grid() {
    let (r, delta, k) = (0.03, 0.006, 1e7);
    let exact = k * std::f64::consts::PI * delta * delta * (r - delta / 3.0);
    let mut errs = Vec::new();
    for pitch in [2e-3, 1e-3, 0.5e-3] {
        let n = (0.08 / pitch) as usize;
        let plate = ContactPlate::new(&grid(n, n, pitch), PlatePose::default()).unwrap();
        let model = ContactModel {
            ellipsoids: vec![ellipsoid(
                0,
                Vector3::new(0.04, r - delta, 0.04),
                Rotation3::identity(),
                Vector3::repeat(r),
                k,
            )],
            damping_s_per_m: 0.0,
        };
        let (s, _) = press(&model, &plate, &[Isometry3::identity()]);
        errs.push((s.force_n - exact).abs() / exact);
    }
    eprintln!("sphere force rel error at 2, 1, 0.5 mm pitch: {errs:?}");
    assert!(errs[2] < errs[0] / 4.0, "errors {errs:?}");
    assert!(errs[2] < 1e-3, "errors {errs:?}");
}

/// A general (tilted, unequal axes) ellipsoid on a moved body, on a plate
/// with a non-default pose: force k abc pi H^2 (1 - H/3), and the COP is
/// the horizontal position of the cap's centroid, c - zbar A^-1 u / h_s.
#[test]
fn general_ellipsoid_force_and_cop_match_the_closed_form() {
    let k = 5e7;
    let semi = Vector3::new(0.04, 0.025, 0.015);
    let axes = Rotation3::from_euler_angles(0.3, -0.5, 0.9);
    let body = Isometry3::from_parts(
        Translation3::new(0.3, 0.05, -0.1),
        UnitQuaternion::from_euler_angles(0.2, 0.4, -0.1),
    );
    let model = ContactModel {
        ellipsoids: vec![ellipsoid(0, Vector3::new(0.01, -0.02, 0.03), axes, semi, k)],
        damping_s_per_m: 0.0,
    };
    let we = model.ellipsoids[0].in_world(&body);
    let up = Vector3::y();
    let h_s = we.half_extent_along(&up);
    // plate rotated about up by 30 degrees, surface 5 mm below the lowest point + press
    let (sa, ca) = (0.5f64.sin(), 0.5f64.cos());
    let ground = we.lowest_height_m() + 0.008;
    let pose = PlatePose {
        origin: [we.centre_m.x - 0.1, ground, we.centre_m.z - 0.1],
        row_axis: [ca, 0.0, sa],
        col_axis: [-sa, 0.0, ca],
    };
    let pitch = 0.25e-3;
    let n = (0.2 / pitch) as usize;
    let plate = ContactPlate::new(&grid(n, n, pitch), pose).unwrap();
    let (s, ws) = press(&model, &plate, &[body]);
    let (vol, zbar) = cap(semi.x * semi.y * semi.z, we.centre_m.y - ground, h_s);
    let rel = (s.force_n - k * vol).abs() / (k * vol);
    eprintln!(
        "general ellipsoid: force {} N vs {} N (rel {rel:e})",
        s.force_n,
        k * vol
    );
    assert!(
        rel < 5e-4,
        "force {} vs {} (rel {rel:e})",
        s.force_n,
        k * vol
    );
    assert!((ws.penetration_volume_m3()[0] - vol).abs() / vol < 5e-4);
    let conj = we.extent * up / h_s;
    let cop_exact = we.centre_m - conj * zbar;
    let cop = s.cop_lab_m.unwrap();
    let err = ((cop.x - cop_exact.x).powi(2) + (cop.z - cop_exact.z).powi(2)).sqrt();
    eprintln!("general ellipsoid COP error {err:e} m");
    assert!(err < 2e-5, "cop {cop:?} vs {cop_exact:?} ({err:e} m)");
    assert!((cop.y - ground).abs() < 1e-12);
}

fn perturbed(pose: &Isometry3<f64>, twist: &[f64; 6], eps: f64) -> Isometry3<f64> {
    let w = Vector3::new(twist[0], twist[1], twist[2]) * eps;
    let v = Vector3::new(twist[3], twist[4], twist[5]) * eps;
    Isometry3::from_parts(
        Translation3::from(pose.translation.vector + v),
        UnitQuaternion::from_scaled_axis(w) * pose.rotation,
    )
}

fn unit(i: usize) -> [f64; 6] {
    let mut t = [0.0; 6];
    t[i] = 1.0;
    t
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// d(penetration)/d(twist) and d/d(ground) of single lines against
    /// central differences (step 1e-7 rad / m). Lines within 1e-5 m of a
    /// branch change (y_low or y_high at the ground) or thinner than 1 mm
    /// are skipped: the penetration has a kink or a sqrt there. Tolerance
    /// 1e-6 (m/m, m/rad): truncation ~ eps^2 d^3y ~ 1e-14 / R^2 ~ 1e-11,
    /// rounding ~ 1e-16 * 0.01 / 1e-7;
    /// relative to the gradient where that exceeds 1 (close to the outline
    /// of an ellipsoid sunk past its widest level the thickness behaves like
    /// sqrt(distance): the FD truncation error grows as eps^2 / (8 x^2)).
    #[test]
    fn line_penetration_gradient_matches_finite_differences(
        ax in 0.015f64..0.05, ay in 0.01f64..0.04, az in 0.01f64..0.04,
        r0 in -3.0f64..3.0, r1 in -1.5f64..1.5, r2 in -3.0f64..3.0,
        b0 in -1.0f64..1.0, b1 in -1.0f64..1.0, b2 in -1.0f64..1.0,
        sink in 0.05f64..1.8, offx in -0.8f64..0.8, offz in -0.8f64..0.8,
    ) {
        let e = ellipsoid(0, Vector3::new(0.05, -0.03, 0.02), Rotation3::from_euler_angles(r0, r1, r2), Vector3::new(ax, ay, az), 1.0);
        let body = Isometry3::from_parts(Translation3::new(0.1, 0.2, -0.05), UnitQuaternion::from_euler_angles(b0, b1, b2));
        let we = e.in_world(&body);
        let h_s = we.half_extent_along(&Vector3::y());
        let hx = we.half_extent_along(&Vector3::x());
        let hz = we.half_extent_along(&Vector3::z());
        // ground `sink` half-heights above the lowest point; cell under the ellipsoid
        let ground = we.lowest_height_m() + sink * h_s;
        let cell = Vector3::new(we.centre_m.x + offx * hx, ground, we.centre_m.z + offz * hz);
        let Some(p) = we.penetration(&cell) else { return Ok(()) };
        prop_assume!(p.y_low_m.abs() > 1e-5 && p.y_high_m.abs() > 1e-5 && p.y_high_m - p.y_low_m > 1e-3);
        let eps = 1e-7;
        let depth = |pose: &Isometry3<f64>, cell: &Vector3<f64>| e.in_world(pose).penetration(cell).map(|q| q.depth_m).unwrap_or(0.0);
        for i in 0..6 {
            let fd = (depth(&perturbed(&body, &unit(i), eps), &cell) - depth(&perturbed(&body, &unit(i), -eps), &cell)) / (2.0 * eps);
            // 1e-4 relative where the gradient exceeds 1: near the outline of a
            // deeply sunk ellipsoid the sqrt-like thickness makes the central
            // difference itself off by ~1e-5 relative (a CI case: 1.8e-5 at
            // sink 1.76); a wrong analytic gradient is off by O(1).
            prop_assert!((fd - p.d_depth_d_twist[i]).abs() < 1e-6_f64.max(1e-4 * p.d_depth_d_twist[i].abs()), "component {}: fd {} analytic {}", i, fd, p.d_depth_d_twist[i]);
        }
        let up = Vector3::new(0.0, eps, 0.0);
        let fd = (depth(&body, &(cell + up)) - depth(&body, &(cell - up))) / (2.0 * eps);
        prop_assert!((fd - p.d_depth_d_ground).abs() < 1e-6);
        // the lower surface's height (the deficit residual) and its twist gradient
        let (y, dy) = we.lower_surface_height(&cell).unwrap();
        prop_assert!((y - p.y_low_m).abs() < 1e-15);
        let low = |pose: &Isometry3<f64>| e.in_world(pose).lower_surface_height(&cell).map(|q| q.0).unwrap_or(f64::NAN);
        for i in 0..6 {
            let fd = (low(&perturbed(&body, &unit(i), eps)) - low(&perturbed(&body, &unit(i), -eps))) / (2.0 * eps);
            // Same sqrt-like behaviour of the lower surface near the outline: 1e-4 relative.
            prop_assert!((fd - dy[i]).abs() < 1e-6_f64.max(1e-4 * dy[i].abs()), "lower surface {}: fd {} analytic {}", i, fd, dy[i]);
        }
    }
}

/// Two bodies, three ellipsoids (two on one body, overlapping cells):
/// every cell's pressure gradient and the force gradient, per body twist
/// and ground height, against central differences of the full evaluation.
/// Cells within 1e-5 m of a branch change are skipped for the per-cell
/// check; the force check includes them (the force is continuous there,
/// the step 1e-7 makes the kink's contribution ~1e-7 relative). Per cell
/// the tolerance is 1e-7 k_max + 1e-5 |analytic|: the third ellipsoid is
/// sunk past its widest level, and near its outline the thickness behaves
/// like sqrt(distance), whose FD truncation error is eps^2 / (8 x^2)
/// relative (1.8e-6 for the worst cell, 26 um from the tangency).
#[test]
fn plate_pressure_and_force_gradients_match_finite_differences() {
    let k = [3e7, 5e7, 2e7];
    let model = ContactModel {
        ellipsoids: vec![
            ellipsoid(
                0,
                Vector3::new(0.02, -0.04, 0.0),
                Rotation3::from_euler_angles(0.1, 0.5, 0.2),
                Vector3::new(0.04, 0.025, 0.03),
                k[0],
            ),
            ellipsoid(
                0,
                Vector3::new(0.05, -0.045, 0.01),
                Rotation3::from_euler_angles(-0.3, 0.2, 0.0),
                Vector3::new(0.03, 0.02, 0.025),
                k[1],
            ),
            ellipsoid(
                1,
                Vector3::new(0.0, -0.03, 0.0),
                Rotation3::from_euler_angles(0.0, 0.0, 0.7),
                Vector3::new(0.02, 0.015, 0.02),
                k[2],
            ),
        ],
        damping_s_per_m: 0.0,
    };
    let poses = [
        Isometry3::from_parts(
            Translation3::new(0.10, 0.035, 0.10),
            UnitQuaternion::from_euler_angles(0.05, -0.1, 0.2),
        ),
        Isometry3::from_parts(
            Translation3::new(0.16, 0.022, 0.12),
            UnitQuaternion::from_euler_angles(-0.1, 0.3, 0.1),
        ),
    ];
    let plate = ContactPlate::new(&grid(60, 50, 5e-3), PlatePose::default()).unwrap();
    let mut ws = ContactWorkspace::new(&model, &plate, 2);
    let ground = 0.001;
    let s0 = evaluate(&model, &plate, &poses, ground, None, &mut ws).unwrap();
    assert!(
        s0.contact_cells > 20,
        "test needs contact: {}",
        s0.contact_cells
    );
    let samples = ws.samples().to_vec();
    let df = ws.d_force_d_twist().to_vec();
    let mut ws2 = ContactWorkspace::new(&model, &plate, 2);
    let eps = 1e-7;
    for b in 0..2 {
        for i in 0..6 {
            let mut plus = poses;
            plus[b] = perturbed(&poses[b], &unit(i), eps);
            let mut minus = poses;
            minus[b] = perturbed(&poses[b], &unit(i), -eps);
            let fp = evaluate(&model, &plate, &plus, ground, None, &mut ws2)
                .unwrap()
                .force_n;
            let pp = ws2.pressure_pa().to_vec();
            let fm = evaluate(&model, &plate, &minus, ground, None, &mut ws2)
                .unwrap()
                .force_n;
            let pm = ws2.pressure_pa().to_vec();
            let fd_force = (fp - fm) / (2.0 * eps);
            assert!(
                (fd_force - df[b][i]).abs()
                    < 1e-5 * df[b].iter().map(|v| v.abs()).fold(1.0, f64::max),
                "force body {b} comp {i}: fd {fd_force} analytic {}",
                df[b][i]
            );
            // per cell: sum the samples of that cell and body
            let mut checked = 0;
            for s in samples.iter().filter(|s| s.body.0 == b) {
                let robust = samples
                    .iter()
                    .filter(|t| t.cell == s.cell)
                    .all(|t| t.penetration_m > 1e-5);
                if !robust {
                    continue;
                }
                let analytic: f64 = samples
                    .iter()
                    .filter(|t| t.cell == s.cell && t.body.0 == b)
                    .map(|t| t.d_pressure_d_twist[i])
                    .sum();
                let fd = (pp[s.cell] - pm[s.cell]) / (2.0 * eps);
                let scale = k.iter().cloned().fold(0.0, f64::max);
                assert!(
                    (fd - analytic).abs() < 1e-7 * scale + 1e-5 * analytic.abs(),
                    "cell {} body {b} comp {i}: fd {fd} analytic {analytic}",
                    s.cell
                );
                checked += 1;
            }
            assert!(checked > 0);
        }
    }
    let fp = evaluate(&model, &plate, &poses, ground + eps, None, &mut ws2)
        .unwrap()
        .force_n;
    let fm = evaluate(&model, &plate, &poses, ground - eps, None, &mut ws2)
        .unwrap()
        .force_n;
    let fd = (fp - fm) / (2.0 * eps);
    assert!(
        (fd - s0.d_force_d_ground).abs() < 1e-5 * s0.d_force_d_ground.abs(),
        "ground: fd {fd} analytic {}",
        s0.d_force_d_ground
    );
}

/// Hunt-Crossley: the penetration rate from the twist is the directional
/// derivative of the penetration (checked by differences along the
/// motion), p = k d (1 + c d'), and dp/d(velocity) = k c d dd/dtwist.
#[test]
fn damping_uses_the_penetration_rate() {
    let k = 4e7;
    let c = 0.5;
    let e = ellipsoid(
        0,
        Vector3::new(0.0, -0.03, 0.0),
        Rotation3::from_euler_angles(0.2, 0.1, 0.3),
        Vector3::new(0.04, 0.035, 0.03),
        k,
    );
    let model = ContactModel {
        ellipsoids: vec![e],
        damping_s_per_m: c,
    };
    let elastic = ContactModel {
        damping_s_per_m: 0.0,
        ..model.clone()
    };
    let pose = [Isometry3::from_parts(
        Translation3::new(0.1, 0.032, 0.1),
        UnitQuaternion::from_euler_angles(0.1, 0.0, -0.1),
    )];
    let twist = [[0.3, -0.2, 0.5, 0.01, -0.2, 0.05]];
    let plate = ContactPlate::new(&grid(40, 40, 5e-3), PlatePose::default()).unwrap();
    let mut ws = ContactWorkspace::new(&model, &plate, 1);
    let mut we = ContactWorkspace::new(&model, &plate, 1);
    evaluate(&model, &plate, &pose, 0.0, Some(&twist), &mut ws).unwrap();
    evaluate(&elastic, &plate, &pose, 0.0, None, &mut we).unwrap();
    let dt = 1e-7;
    let mut wp = ContactWorkspace::new(&model, &plate, 1);
    let mut wm = ContactWorkspace::new(&model, &plate, 1);
    evaluate(
        &elastic,
        &plate,
        &[perturbed(&pose[0], &twist[0], dt)],
        0.0,
        None,
        &mut wp,
    )
    .unwrap();
    evaluate(
        &elastic,
        &plate,
        &[perturbed(&pose[0], &twist[0], -dt)],
        0.0,
        None,
        &mut wm,
    )
    .unwrap();
    let mut checked = 0;
    for s in ws.samples().iter().filter(|s| s.penetration_m > 1e-4) {
        let rate_fd = (wp.pressure_pa()[s.cell] - wm.pressure_pa()[s.cell]) / (2.0 * dt * k);
        assert!(
            (rate_fd - s.penetration_rate_m_per_s).abs() < 1e-6,
            "rate fd {rate_fd} vs {}",
            s.penetration_rate_m_per_s
        );
        let p_el = we.pressure_pa()[s.cell];
        let expected = (p_el * (1.0 + c * s.penetration_rate_m_per_s)).max(0.0);
        assert!((s.pressure_pa - expected).abs() < 1e-9 * expected.abs().max(1.0));
        for i in 0..6 {
            assert!(
                (s.d_pressure_d_velocity[i] - k * c * s.penetration_m * s.d_penetration_d_twist[i])
                    .abs()
                    < 1e-9 * k
            );
        }
        checked += 1;
    }
    assert!(checked > 10);
}

/// Cells far from every ellipsoid are not visited: an ellipsoid above the
/// ground touches no cell, and a pressed one only its footprint.
#[test]
fn only_footprint_cells_are_evaluated() {
    let plate = ContactPlate::new(&grid(64, 64, 5e-3), PlatePose::default()).unwrap();
    let model = ContactModel {
        ellipsoids: vec![ellipsoid(
            0,
            Vector3::new(0.1, 0.035, 0.1),
            Rotation3::identity(),
            Vector3::repeat(0.03),
            1e7,
        )],
        damping_s_per_m: 0.0,
    };
    let (s, ws) = press(&model, &plate, &[Isometry3::identity()]);
    assert_eq!(s.contact_cells, 0);
    assert!(s.cop_lab_m.is_none());
    assert!(ws.samples().is_empty());
    assert_eq!(s.lines_evaluated, 0);
    let (s, ws) = press(&model, &plate, &[Isometry3::translation(0.0, -0.015, 0.0)]);
    // delta = 10 mm: contact radius sqrt(2 R delta - delta^2) = 22.4 mm,
    // pi r^2 / pitch^2 = 63 cells
    assert!(
        s.contact_cells > 55 && s.contact_cells < 70,
        "{}",
        s.contact_cells
    );
    assert_eq!(ws.samples().len(), s.contact_cells);
    // visited: the bounding square of the contact disc (radius 22.4 mm
    // about 0.1 m: cell centres 82.5 ... 117.5 mm), 8 x 8 cells of 4096,
    // not the sphere's 2R x 2R footprint (12 x 12)
    assert_eq!(s.lines_evaluated, 64);
}

/// The damped pressure stays continuous when an ellipsoid sinks past its
/// widest level: where a line's upper surface crosses the ground the depth
/// becomes the chord, and the damping follows the sole surface's sinking
/// rate, not the chord's (whose rate jumps in there; that jump held the
/// stance simulations' integrator to 1e-8 s steps).
#[test]
fn damped_pressure_is_continuous_where_the_upper_surface_crosses_the_ground() {
    let (k, c) = (2e6, 1.0);
    let semi = Vector3::new(0.03, 0.01, 0.02);
    let model = ContactModel {
        ellipsoids: vec![ellipsoid(
            0,
            Vector3::zeros(),
            Rotation3::identity(),
            semi,
            k,
        )],
        damping_s_per_m: c,
    };
    let plate = ContactPlate::new(&grid(40, 40, 5e-3), PlatePose::default()).unwrap();
    // Sinking at 0.2 m/s, centre line's top crossing the ground at y = -b.
    let twist = [[0.0, 0.0, 0.0, 0.0, -0.2, 0.0]];
    let at = |y: f64| {
        let pose = [Isometry3::translation(0.1025, y, 0.1025)];
        let mut ws = ContactWorkspace::new(&model, &plate, 1);
        evaluate(&model, &plate, &pose, 0.0, Some(&twist), &mut ws).unwrap();
        ws
    };
    let eps = 1e-7;
    let (above, below) = (at(-semi.y + eps), at(-semi.y - eps));
    let mut worst: f64 = 0.0;
    for (a, b) in above.pressure_pa().iter().zip(below.pressure_pa()) {
        worst = worst.max((a - b).abs());
    }
    // Elastic change over 2 eps of sinking, with damping: ~k 2 eps (1 + c v).
    let bound = 2.0 * k * 2.0 * eps * (1.0 + c * 0.2);
    assert!(
        worst <= bound,
        "pressure jumps by {worst} Pa across the crossing (bound {bound} Pa; the chord's \
         rate would give ~{} Pa)",
        k * 2.0 * semi.y * c * 0.2
    );
    // On the wholly sunk lines the rate is the sole's sinking speed.
    let sunk: Vec<_> = below
        .samples()
        .iter()
        .filter(|s| s.penetration_m > 1.9 * semi.y)
        .collect();
    assert!(!sunk.is_empty(), "no line lies wholly below the ground");
    for s in sunk {
        assert!(
            (s.penetration_rate_m_per_s - 0.2).abs() < 1e-9,
            "rate {}",
            s.penetration_rate_m_per_s
        );
    }
}

/// The gradient-free visitor of the simulations reports the pressures,
/// sinking rates' damping and force of `evaluate`, cell by cell, also for
/// an ellipsoid sunk past its widest level and a damping that cuts a cell.
#[test]
fn visit_contact_reports_what_evaluate_computes() {
    use podokin::contact::visit_contact;
    let (k, c) = (3e6, 1.5);
    let model = ContactModel {
        ellipsoids: vec![
            ellipsoid(
                0,
                Vector3::new(0.01, 0.0, -0.005),
                Rotation3::from_euler_angles(0.2, 0.1, 0.3),
                Vector3::new(0.04, 0.012, 0.03),
                k,
            ),
            ellipsoid(
                1,
                Vector3::zeros(),
                Rotation3::from_euler_angles(-0.1, 0.3, 0.0),
                Vector3::new(0.03, 0.01, 0.02),
                2.0 * k,
            ),
        ],
        damping_s_per_m: c,
    };
    let poses = [
        Isometry3::from_parts(
            Translation3::new(0.1, 0.004, 0.1),
            UnitQuaternion::from_euler_angles(0.1, 0.0, -0.1),
        ),
        // Sunk past its widest level.
        Isometry3::translation(0.12, -0.012, 0.14),
    ];
    let twists = [
        [0.3, -0.2, 0.5, 0.01, -0.2, 0.05],
        [-2.0, 0.4, 1.0, 0.1, 0.9, -0.3],
    ];
    let plate = ContactPlate::new(&grid(50, 50, 5e-3), PlatePose::default()).unwrap();
    let mut ws = ContactWorkspace::new(&model, &plate, 2);
    let summary = evaluate(&model, &plate, &poses, 0.002, Some(&twists), &mut ws).unwrap();
    let mut visited = vec![0.0; plate.cell_count()];
    let mut count = 0;
    let force = visit_contact(&model, &plate, &poses, 0.002, &twists, |cc| {
        visited[cc.cell] += cc.pressure_pa;
        count += 1;
    })
    .unwrap();
    let positive = ws.samples().iter().filter(|s| s.pressure_pa > 0.0).count();
    assert!(positive > 20, "{positive} cells in contact");
    assert_eq!(count, positive);
    for (cell, (a, b)) in visited.iter().zip(ws.pressure_pa()).enumerate() {
        assert!(
            (a - b).abs() <= 1e-9 * b.abs().max(1.0),
            "cell {cell}: {a} vs {b}"
        );
    }
    assert!((force - summary.force_n).abs() <= 1e-9 * summary.force_n);
}
