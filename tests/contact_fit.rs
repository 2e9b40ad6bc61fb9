//! Quadric fit: recovery of known ellipsoids, the fallbacks and the
//! rejections; the virtual point cloud of a synthetic recording.

use nalgebra::{Matrix3, Rotation3, Vector3};
use podokin::contact::fit::fit_kind;
use podokin::contact::{
    build_virtual_points, fit_ellipsoid, fit_regions, FitKind, FitOptions, FitRejection,
    FittedEllipsoid, PlatePose, Region, RegionMasks, VirtualPointOptions,
};
use podokin::recording::{PressureFormat, PressureGrid, PressureRecording, SensorPlacement};
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

/// Lower surface of an ellipsoid sampled on a horizontal grid, as the sole
/// caps are: every grid point (pitch 4 mm) whose vertical line meets the
/// ellipsoid below `cut` (height above the lowest point) gives the
/// lower root.
fn lower_cap(
    centre: Vector3<f64>,
    axes: Rotation3<f64>,
    semi: Vector3<f64>,
    cut: f64,
) -> Vec<Vector3<f64>> {
    let r = axes.matrix();
    let a = r * Matrix3::from_diagonal(&semi.map(|s| 1.0 / (s * s))) * r.transpose();
    let m = r * Matrix3::from_diagonal(&semi.map(|s| s * s)) * r.transpose();
    let h_s = m[(1, 1)].sqrt();
    let lowest = centre.y - h_s;
    let mut pts = Vec::new();
    let step = 0.004;
    for i in -30..=30 {
        for j in -30..=30 {
            let x = Vector3::new(centre.x + i as f64 * step, 0.0, centre.z + j as f64 * step);
            let d = x - centre;
            let u = Vector3::y();
            let a2 = u.dot(&(a * u));
            let b = 2.0 * u.dot(&(a * d));
            let c0 = d.dot(&(a * d)) - 1.0;
            let disc = b * b - 4.0 * a2 * c0;
            if disc <= 0.0 {
                continue;
            }
            let y = (-b - disc.sqrt()) / (2.0 * a2);
            if y - lowest < cut {
                pts.push(Vector3::new(x.x, y, x.z));
            }
        }
    }
    pts
}

/// Same ellipsoid up to the symmetric ambiguity (axis order and sign): the
/// shape matrices agree.
fn shape(f: &FittedEllipsoid) -> Matrix3<f64> {
    let r = f.axes.matrix();
    r * Matrix3::from_diagonal(&f.semi_axes_m.map(|s| 1.0 / (s * s))) * r.transpose()
}

fn shape_of(axes: &Rotation3<f64>, semi: &Vector3<f64>) -> Matrix3<f64> {
    let r = axes.matrix();
    r * Matrix3::from_diagonal(&semi.map(|s| 1.0 / (s * s))) * r.transpose()
}

fn sorted(v: &Vector3<f64>) -> [f64; 3] {
    let mut a = [v.x, v.y, v.z];
    a.sort_by(|x, y| x.total_cmp(y));
    a
}

/// Noise-free points on the lower 1.5 cm cap of a tilted ellipsoid give it
/// back to rounding (the rhs-1 normalisation is exact: the centroid of a
/// cap is inside the ellipsoid).
#[test]
fn noise_free_cap_recovers_the_ellipsoid_exactly() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    for _ in 0..20 {
        let semi = Vector3::new(
            rng.random_range(0.02..0.05),
            rng.random_range(0.015..0.03),
            rng.random_range(0.015..0.04),
        );
        let axes = Rotation3::from_euler_angles(
            rng.random_range(-0.4..0.4),
            rng.random_range(-3.0..3.0),
            rng.random_range(-0.4..0.4),
        );
        let centre = Vector3::new(
            rng.random_range(0.0..0.4),
            rng.random_range(0.0..0.05),
            rng.random_range(0.0..0.3),
        );
        let pts = lower_cap(centre, axes, semi, 0.015);
        assert!(pts.len() > 30);
        let (fit, rejected) =
            fit_ellipsoid(&pts, &Matrix3::identity(), &FitOptions::default()).unwrap();
        assert!(rejected.is_empty(), "{rejected:?}");
        assert_eq!(fit.kind, FitKind::General);
        assert!(
            (fit.centre_m - centre).norm() < 1e-9,
            "centre {:?} vs {centre:?}",
            fit.centre_m
        );
        let (s, t) = (sorted(&fit.semi_axes_m), sorted(&semi));
        for i in 0..3 {
            assert!((s[i] - t[i]).abs() < 1e-9, "semi-axes {s:?} vs {t:?}");
        }
        let ds = (shape(&fit) - shape_of(&axes, &semi)).norm() / shape_of(&axes, &semi).norm();
        assert!(ds < 1e-9, "shape error {ds:e}");
        assert!(fit.rms_radial_error_m < 1e-10);
        assert!((fit.axes.matrix().determinant() - 1.0).abs() < 1e-12);
    }
}

/// With Gaussian noise of 0.1 mm (a tenth of what the 2 cm depth scale
/// quantises a 1 % pressure step to) on points over the lower half of the
/// ellipsoid, the fit is close: centre within 1 mm, semi-axes within 1 mm,
/// radial RMS error near the noise. Seeds fixed; over the 20 seeds the
/// worst errors were 0.59 mm (centre) and 0.59 mm (semi-axis): the bound
/// of 1 mm is the sensor-pitch scale that matters for the contact model.
#[test]
fn noisy_points_give_a_close_ellipsoid() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(11);
    let noise = Normal::new(0.0, 1e-4).unwrap();
    let mut worst = (0.0f64, 0.0f64);
    for _ in 0..20 {
        let semi = Vector3::new(
            rng.random_range(0.025..0.05),
            rng.random_range(0.02..0.03),
            rng.random_range(0.02..0.04),
        );
        let axes = Rotation3::from_euler_angles(
            rng.random_range(-0.3..0.3),
            rng.random_range(-3.0..3.0),
            rng.random_range(-0.3..0.3),
        );
        let centre = Vector3::new(0.1, 0.02, 0.1);
        let mut pts = lower_cap(centre, axes, semi, semi.y.min(semi.x).min(semi.z));
        for p in pts.iter_mut() {
            *p += Vector3::new(
                noise.sample(&mut rng),
                noise.sample(&mut rng),
                noise.sample(&mut rng),
            );
        }
        let (fit, _) = fit_ellipsoid(&pts, &Matrix3::identity(), &FitOptions::default()).unwrap();
        assert_eq!(fit.kind, FitKind::General);
        let ce = (fit.centre_m - centre).norm();
        let (s, t) = (sorted(&fit.semi_axes_m), sorted(&semi));
        let se = (0..3).map(|i| (s[i] - t[i]).abs()).fold(0.0, f64::max);
        worst = (worst.0.max(ce), worst.1.max(se));
        assert!(ce < 1e-3, "centre error {ce:e}");
        assert!(se < 1e-3, "semi-axis error {se:e}");
        assert!(
            fit.rms_radial_error_m < 3e-4,
            "radial rms {}",
            fit.rms_radial_error_m
        );
    }
    eprintln!(
        "noisy fit, worst over 20 seeds: centre {:.2e} m, semi-axis {:.2e} m",
        worst.0, worst.1
    );
}

/// Points on a hyperboloid of one sheet: the general fit is rejected as
/// not an ellipsoid, and the rejection is reported.
#[test]
fn a_hyperboloid_is_rejected() {
    let mut pts = Vec::new();
    for i in 0..20 {
        for j in 0..6 {
            let t = i as f64 / 20.0 * std::f64::consts::TAU;
            let z = -0.02 + j as f64 * 0.008;
            let r = (0.02f64.powi(2) + z * z).sqrt(); // x^2 + y^2 - z^2 = a^2
            pts.push(Vector3::new(r * t.cos(), r * t.sin(), z));
        }
    }
    let r = fit_kind(
        &pts,
        &Matrix3::identity(),
        FitKind::General,
        &FitOptions::default(),
    );
    assert!(
        matches!(r, Err(FitRejection::NotAnEllipsoid { .. })),
        "{r:?}"
    );
    let r = fit_ellipsoid(&pts, &Matrix3::identity(), &FitOptions::default());
    let rejected = match &r {
        Ok((_, rej)) => rej.clone(),
        Err(rej) => rej.clone(),
    };
    assert!(matches!(
        rejected.first(),
        Some((FitKind::General, FitRejection::NotAnEllipsoid { .. }))
    ));
}

/// A sparse region (8 points on a sphere cap) is too small for the general
/// and the axis-aligned fit; the sphere fit gives the sphere exactly.
#[test]
fn sparse_regions_fall_back_to_a_sphere() {
    let c = Vector3::new(0.2, 0.01, 0.05);
    let r = 0.012;
    let pts: Vec<Vector3<f64>> = (0..8)
        .map(|i| {
            let t = i as f64 / 8.0 * std::f64::consts::TAU;
            let polar = 2.4 + 0.3 * (i % 3) as f64; // below the equator
            c + Vector3::new(polar.sin() * t.cos(), polar.cos(), polar.sin() * t.sin()) * r
        })
        .collect();
    let (fit, rejected) =
        fit_ellipsoid(&pts, &Matrix3::identity(), &FitOptions::default()).unwrap();
    assert_eq!(fit.kind, FitKind::Sphere);
    assert_eq!(rejected.len(), 2);
    assert!(matches!(
        rejected[0],
        (
            FitKind::General,
            FitRejection::TooFewPoints { needed: 15, got: 8 }
        )
    ));
    assert!(matches!(
        rejected[1],
        (
            FitKind::AxisAligned,
            FitRejection::TooFewPoints { needed: 10, got: 8 }
        )
    ));
    assert!((fit.centre_m - c).norm() < 1e-12);
    assert!(fit.semi_axes_m.iter().all(|a| (a - r).abs() < 1e-12));
}

/// The cap-sphere fallback: a lowest point and a ring of points at cap
/// height h and radius rho on a sphere of radius R give R back exactly
/// (R = (rho^2 + h^2) / (2 h)); two points are too few, a flat set is Flat.
#[test]
fn cap_sphere_fallback_recovers_a_symmetric_cap() {
    let (c, r): (Vector3<f64>, f64) = (Vector3::new(0.1, 0.02, 0.3), 0.04);
    let h: f64 = 0.006;
    let rho = (r * r - (r - h) * (r - h)).sqrt();
    let mut pts = vec![c - Vector3::y() * r];
    for i in 0..4 {
        let t = i as f64 / 4.0 * std::f64::consts::TAU;
        pts.push(c + Vector3::new(rho * t.cos(), -(r - h), rho * t.sin()));
    }
    let (fit, rejected) =
        fit_ellipsoid(&pts, &Matrix3::identity(), &FitOptions::default()).unwrap();
    assert_eq!(fit.kind, FitKind::CapSphere);
    assert_eq!(rejected.len(), 3);
    assert!(
        (fit.semi_axes_m.x - r).abs() < 1e-12 && (fit.centre_m - c).norm() < 1e-12,
        "{fit:?}"
    );
    assert!(fit.rms_radial_error_m < 1e-12);
    let few = fit_kind(
        &pts[..2],
        &Matrix3::identity(),
        FitKind::CapSphere,
        &FitOptions::default(),
    );
    assert!(matches!(few, Err(FitRejection::TooFewPoints { .. })));
    let flat: Vec<Vector3<f64>> = pts.iter().map(|p| Vector3::new(p.x, 0.0, p.z)).collect();
    assert_eq!(
        fit_kind(
            &flat,
            &Matrix3::identity(),
            FitKind::CapSphere,
            &FitOptions::default()
        ),
        Err(FitRejection::Flat)
    );
}

/// An axis-aligned ellipsoid in a rotated (and left-handed) plate frame is
/// recovered by the 6-parameter fit with a proper rotation.
#[test]
fn axis_aligned_fit_uses_the_given_frame() {
    let (s, c) = (0.6f64.sin(), 0.6f64.cos());
    // columns: row axis, up, col axis (row x up = -col: left-handed)
    let frame = Matrix3::from_columns(&[
        Vector3::new(c, 0.0, s),
        Vector3::y(),
        Vector3::new(s, 0.0, -c),
    ]);
    assert!(frame.determinant() < 0.0);
    let semi = Vector3::new(0.04, 0.02, 0.03);
    let axes = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[
        frame.column(0).into(),
        frame.column(1).into(),
        -frame.column(2),
    ]));
    let centre = Vector3::new(0.1, 0.015, 0.2);
    let pts = lower_cap(centre, axes, semi, 0.012);
    let f = fit_kind(&pts, &frame, FitKind::AxisAligned, &FitOptions::default()).unwrap();
    assert!((f.centre_m - centre).norm() < 1e-10);
    assert!((shape(&f) - shape_of(&axes, &semi)).norm() / shape_of(&axes, &semi).norm() < 1e-10);
    assert!((f.axes.matrix().determinant() - 1.0).abs() < 1e-12);
}

/// Coplanar points: every fit is rank deficient (the cap sphere: flat),
/// all rejections reported.
#[test]
fn flat_points_are_rank_deficient() {
    let pts: Vec<Vector3<f64>> = (0..40)
        .map(|i| Vector3::new((i % 7) as f64 * 0.005, 0.0, (i / 7) as f64 * 0.005))
        .collect();
    let rej = fit_ellipsoid(&pts, &Matrix3::identity(), &FitOptions::default()).unwrap_err();
    assert_eq!(rej.len(), 4);
    assert!(
        rej.iter().all(|(_, r)| matches!(
            r,
            FitRejection::RankDeficient { .. }
                | FitRejection::NotAnEllipsoid { .. }
                | FitRejection::Flat
        )),
        "{rej:?}"
    );
}

fn recording(
    rows: usize,
    cols: usize,
    pitch: f64,
    frames: usize,
    rate: f64,
    pressure: impl Fn(usize, usize, usize) -> f64,
) -> PressureRecording {
    let grid = PressureGrid {
        rows,
        cols,
        row_pitch_m: pitch,
        col_pitch_m: pitch * 0.75,
        first_cell: (0, 0),
        active: vec![true; rows * cols],
    };
    let mut frames_pa = Vec::with_capacity(frames * rows * cols);
    for k in 0..frames {
        for r in 0..rows {
            for c in 0..cols {
                frames_pa.push(pressure(k, r, c));
            }
        }
    }
    PressureRecording {
        grid,
        times_s: (0..frames).map(|k| k as f64 / rate).collect(),
        frames_pa,
        peak_pa: None,
        placement: SensorPlacement::FloorPlate,
        side: None,
        format: PressureFormat::PodokinJson,
    }
}

/// pp_norm is the stance sum over its maximum; the most loaded sensor's
/// point lies s = 2 cm below the plate; the force-time cut is 0.01 N s
/// (at 500 Hz that is a summed force of 5 N, the thesis' rule).
#[test]
fn virtual_points_follow_the_summed_pressure() {
    let rate = 500.0;
    let pitch = 0.00762;
    let area = pitch * pitch * 0.75;
    // cell (2, 3) is loaded the most; cell (0, 0) sums to 4 N (cut), cell (0, 1) to 6 N (kept)
    let rec = recording(5, 6, pitch, 10, rate, |k, r, c| match (r, c) {
        (2, 3) => 2e5,
        (0, 0) => 0.4 / area,
        (0, 1) => 0.6 / area,
        (4, _) => 1e5 * (k as f64 + 1.0) / 10.0,
        _ => 0.0,
    });
    let mut masks = RegionMasks {
        region_of_cell: vec![Some(Region::Forefoot); 30],
    };
    masks.region_of_cell[5 * 6 - 1] = None;
    let pose = PlatePose::default();
    let cloud =
        build_virtual_points(&rec, 0..10, &masks, &pose, &VirtualPointOptions::default()).unwrap();
    let top = rec.grid.index(2, 3);
    assert_eq!(cloud.pp_norm[top], 1.0);
    let p = cloud.points.iter().find(|p| p.cell == top).unwrap();
    assert!((p.lab_m.y + 0.02).abs() < 1e-15);
    let [rx, cz] = rec.grid.cell_centre_m(2, 3);
    assert!((p.lab_m.x - rx).abs() < 1e-15 && (p.lab_m.z - cz).abs() < 1e-15);
    assert!((cloud.impulse_n_s[0] - 4.0 / rate).abs() < 1e-12);
    assert!(!cloud.points.iter().any(|p| p.cell == 0));
    assert!(cloud.points.iter().any(|p| p.cell == 1));
    // row 4: 6 loaded cells, the last outside the masks
    assert_eq!(cloud.unassigned_loaded_cells, 1);
    assert_eq!(cloud.points.len(), 1 + 1 + 5);
    // row 4 sums to 5.5e5 of the top's 2e6
    let q = cloud
        .points
        .iter()
        .find(|p| p.cell == rec.grid.index(4, 0))
        .unwrap();
    assert!((q.pp_norm - 0.275).abs() < 1e-12);
    assert!((q.lab_m.y + 0.02 * 0.275).abs() < 1e-15);
    assert!(
        build_virtual_points(&rec, 3..3, &masks, &pose, &VirtualPointOptions::default()).is_err()
    );
    assert!(
        build_virtual_points(&rec, 0..11, &masks, &pose, &VirtualPointOptions::default()).is_err()
    );
}

/// End to end on a synthetic heel: pressure proportional to an ellipsoid's
/// penetration depth (so the virtual points are a scaled copy of its cap);
/// the region fit reports a general ellipsoid whose lowest point is the
/// cloud's lowest point, s below the plate, and regions without points are
/// reported as not fitted with the reason.
#[test]
fn region_fit_reports_per_region() {
    let (rows, cols, pitch) = (40, 30, 0.005);
    let c = (0.1, 0.06);
    let rec = recording(rows, cols, pitch, 5, 200.0, |_, r, col| {
        let x = (r as f64 + 0.5) * pitch - c.0;
        let z = (col as f64 + 0.5) * pitch * 0.75 - c.1;
        let d = 1.0 - (x / 0.03).powi(2) - (z / 0.02).powi(2);
        if d > 0.0 {
            3e5 * d
        } else {
            0.0
        }
    });
    let masks = RegionMasks {
        region_of_cell: vec![Some(Region::Calcaneus); rows * cols],
    };
    let pose = PlatePose::default();
    let cloud =
        build_virtual_points(&rec, 0..5, &masks, &pose, &VirtualPointOptions::default()).unwrap();
    let reports = fit_regions(&cloud, &pose, &FitOptions::default());
    assert_eq!(reports.len(), 4);
    let heel = &reports[0];
    assert_eq!(heel.region, Region::Calcaneus);
    let fit = heel.fit.as_ref().unwrap();
    // depth = s (1 - x^2/a^2 - z^2/b^2) is a paraboloid, not an ellipsoid,
    // but its cap is well approximated by one whose bottom is at -s
    let a = shape(fit);
    let m = a.try_inverse().unwrap();
    let lowest = fit.centre_m.y - m[(1, 1)].sqrt();
    assert!((lowest + 0.02).abs() < 1e-3, "lowest {lowest}");
    assert!(
        (fit.centre_m.x - c.0).abs() < 2e-3 && (fit.centre_m.z - c.1).abs() < 2e-3,
        "{:?}",
        fit.centre_m
    );
    for r in &reports[1..] {
        assert!(r.fit.is_none());
        assert_eq!(r.points, 0);
        assert_eq!(r.rejected.len(), 4);
    }
}

/// Cap-only fit (`FitOptions::min_region_pp_fraction`): the lower cap of a
/// known ellipsoid, given as virtual points with pp_norm = 1 - depth above
/// the lowest point / s, plus a bell-shaped tail of low-pp_norm points that
/// lie off the ellipsoid (they bend the cloud outwards as the summed
/// pressure's tails do). With all points the quadric is not the ellipsoid;
/// trimmed to pp_norm >= 0.5 of the region's top it is recovered exactly.
#[test]
fn cap_only_fit_ignores_the_low_tail() {
    use podokin::contact::{VirtualPoint, VirtualPointCloud};
    let semi = Vector3::new(0.03, 0.02, 0.025);
    let axes = Rotation3::from_euler_angles(0.1, 0.3, -0.05);
    let centre = Vector3::new(0.12, 0.005, 0.15);
    let s = 0.02;
    let cap = lower_cap(centre, axes, semi, 0.008);
    let lowest = cap.iter().map(|p| p.y).fold(f64::INFINITY, f64::min);
    assert!(cap.len() > 40);
    let mut points: Vec<VirtualPoint> = cap
        .iter()
        .enumerate()
        .map(|(i, p)| VirtualPoint {
            cell: i,
            region: Region::Calcaneus,
            // 0.008 m cap over s = 0.02: pp_norm 0.6..1
            pp_norm: 1.0 - (p.y - lowest) / s,
            lab_m: *p,
        })
        .collect();
    // the tail: a ring outside the cap, flatter than the ellipsoid
    for k in 0..36 {
        let t = k as f64 * std::f64::consts::TAU / 36.0;
        for (r, depth) in [(0.04, 0.003), (0.048, 0.001)] {
            let p = Vector3::new(centre.x + r * t.cos(), lowest + s - depth, centre.z + r * t.sin());
            points.push(VirtualPoint {
                cell: 1000 + points.len(),
                region: Region::Calcaneus,
                pp_norm: depth / s,
                lab_m: p,
            });
        }
    }
    let cloud = VirtualPointCloud {
        points,
        pp_norm: Vec::new(),
        impulse_n_s: Vec::new(),
        unassigned_loaded_cells: 0,
    };
    let pose = PlatePose::default();
    let all = fit_regions(&cloud, &pose, &FitOptions::default());
    let trimmed = fit_regions(
        &cloud,
        &pose,
        &FitOptions {
            min_region_pp_fraction: 0.5,
            ..FitOptions::default()
        },
    );
    assert_eq!(trimmed[0].points, cap.len());
    let fit = trimmed[0].fit.as_ref().unwrap();
    assert_eq!(fit.kind, FitKind::General);
    assert!((fit.centre_m - centre).norm() < 1e-9, "{:?}", fit.centre_m);
    let (s_fit, s_true) = (sorted(&fit.semi_axes_m), sorted(&semi));
    for i in 0..3 {
        assert!((s_fit[i] - s_true[i]).abs() < 1e-9, "{s_fit:?} vs {s_true:?}");
    }
    // with the tail the fit is something else
    let worse = all[0].fit.as_ref().map_or(f64::INFINITY, |f| (f.centre_m - centre).norm());
    assert!(worse > 1e-3, "the tail should spoil the untrimmed fit ({worse})");
}

/// `per_region_depth`: each region's most loaded sensor lies s below the
/// plate, whatever the other regions carry.
#[test]
fn per_region_depth_normalises_each_region() {
    let (rows, cols, pitch) = (20, 10, 0.005);
    // rows 0..10 heel (peak 3e5), rows 10..20 forefoot (peak 1e5)
    let rec = recording(rows, cols, pitch, 4, 200.0, |_, r, c| {
        let peak = if r < 10 { 3e5 } else { 1e5 };
        let x = (r % 10) as f64 - 4.5;
        let z = c as f64 - 4.5;
        (peak * (1.0 - (x * x + z * z) / 60.0)).max(0.0)
    });
    let masks = RegionMasks {
        region_of_cell: (0..rows * cols)
            .map(|i| Some(if i / cols < 10 { Region::Calcaneus } else { Region::Forefoot }))
            .collect(),
    };
    let pose = PlatePose::default();
    let deepest = |opts: &VirtualPointOptions, region: Region| {
        build_virtual_points(&rec, 0..4, &masks, &pose, opts)
            .unwrap()
            .points
            .iter()
            .filter(|p| p.region == region)
            .map(|p| -p.lab_m.y)
            .fold(0.0, f64::max)
    };
    let global = VirtualPointOptions::default();
    let local = VirtualPointOptions {
        per_region_depth: true,
        ..global
    };
    assert!((deepest(&global, Region::Calcaneus) - 0.02).abs() < 1e-12);
    assert!((deepest(&global, Region::Forefoot) - 0.02 / 3.0).abs() < 1e-9);
    assert!((deepest(&local, Region::Calcaneus) - 0.02).abs() < 1e-12);
    assert!((deepest(&local, Region::Forefoot) - 0.02).abs() < 1e-12);
}
