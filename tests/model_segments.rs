//! Segment mass properties from tetrahedral meshes (issue 20 item 2) on
//! phantoms whose answers are known in closed form, every mesh going
//! through the VTK file reader: a box of uniform density (exact), an
//! ellipsoid (converging as the element size squared), a greyscale
//! gradient (equations 3.1-3.2; the mass exact), a uniform greyscale (3.2
//! singular), the principal floor, and malformed files.
//!
//! The meshes are built here, without podokin's code: a grid of cubes each
//! cut into the six Freudenthal tetrahedra, mapped to a ball by
//! `p |p|_inf / |p|_2` for the ellipsoid.

use nalgebra::{Matrix3, Point3};
use podokin::formats::vtk_mesh::{read_vtk_tet_mesh, write_vtk_tet_mesh, TetMesh};
use podokin::model::segments::{segment_properties, uniform_mass_properties, DensityOptions, CORTICAL_KG_M3, TRABECULAR_KG_M3};

/// `n^3` cubes over `[lo, hi]` (per axis), six tetrahedra each.
fn grid_mesh(lo: [f64; 3], hi: [f64; 3], n: usize) -> TetMesh {
    let idx = |i: usize, j: usize, k: usize| (i * (n + 1) + j) * (n + 1) + k;
    let mut points = Vec::with_capacity((n + 1).pow(3));
    for i in 0..=n {
        for j in 0..=n {
            for k in 0..=n {
                let f = |a: usize, t: usize| lo[a] + (hi[a] - lo[a]) * t as f64 / n as f64;
                points.push(Point3::new(f(0, i), f(1, j), f(2, k)));
            }
        }
    }
    let perms = [[0, 1, 2], [0, 2, 1], [1, 0, 2], [1, 2, 0], [2, 0, 1], [2, 1, 0]];
    let mut tets = Vec::with_capacity(6 * n.pow(3));
    for i in 0..n {
        for j in 0..n {
            for k in 0..n {
                for p in perms {
                    let mut c = [i, j, k];
                    let mut t = [idx(c[0], c[1], c[2]); 4];
                    for (s, axis) in p.iter().enumerate() {
                        c[*axis] += 1;
                        t[s + 1] = idx(c[0], c[1], c[2]);
                    }
                    tets.push(t);
                }
            }
        }
    }
    TetMesh { points, tets, hu: None }
}

/// Through the file: written as VTK ASCII in mm, read back in m.
fn via_file(mesh: &TetMesh) -> TetMesh {
    let mut in_mm = mesh.clone();
    in_mm.points.iter_mut().for_each(|p| *p *= 1000.0);
    let text = write_vtk_tet_mesh(&in_mm, 1.0);
    read_vtk_tet_mesh(text.as_bytes(), 1e-3).expect("the phantom reads back")
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

#[test]
fn a_uniform_box_is_exact() {
    let (a, b, c, rho) = (0.08, 0.045, 0.03, 1100.0);
    let mesh = via_file(&grid_mesh([-0.01, 0.02, 0.005], [a - 0.01, b + 0.02, c + 0.005], 3));
    let p = uniform_mass_properties(&mesh, rho);
    let m = rho * a * b * c;
    assert!(rel(p.mass_kg, m) < 1e-9, "mass {} vs {m}", p.mass_kg);
    let com = [a / 2.0 - 0.01, b / 2.0 + 0.02, c / 2.0 + 0.005];
    for k in 0..3 {
        assert!((p.com_m[k] - com[k]).abs() < 1e-9 * a, "com {k}");
    }
    let j = p.inertia_about_com_kg_m2;
    let expect = [m * (b * b + c * c) / 12.0, m * (a * a + c * c) / 12.0, m * (a * a + b * b) / 12.0];
    for k in 0..3 {
        assert!(rel(j[k][k], expect[k]) < 1e-9, "I_{k}{k} {} vs {}", j[k][k], expect[k]);
        for l in 0..3 {
            if l != k {
                assert!(j[k][l].abs() < 1e-9 * expect[0], "off-diagonal {k}{l}: {}", j[k][l]);
            }
        }
    }
}

/// The ball map of the grid over [-1, 1]^3, scaled to semi-axes `s`.
fn ellipsoid_mesh(s: [f64; 3], n_half: usize) -> TetMesh {
    let mut mesh = grid_mesh([-1.0; 3], [1.0; 3], 2 * n_half);
    for p in &mut mesh.points {
        let inf = p.x.abs().max(p.y.abs()).max(p.z.abs());
        let two = p.coords.norm();
        if two > 0.0 {
            *p = Point3::from(p.coords * (inf / two));
        }
        *p = Point3::new(p.x * s[0], p.y * s[1], p.z * s[2]);
    }
    mesh
}

#[test]
fn an_ellipsoid_converges_with_the_element_size_squared() {
    let (s, rho) = ([0.04, 0.025, 0.015], 1000.0);
    let m = rho * 4.0 / 3.0 * std::f64::consts::PI * s[0] * s[1] * s[2];
    let expect = [m * (s[1].powi(2) + s[2].powi(2)) / 5.0, m * (s[0].powi(2) + s[2].powi(2)) / 5.0, m * (s[0].powi(2) + s[1].powi(2)) / 5.0];
    let mut errors = Vec::new();
    for n in [3, 6, 12] {
        let p = uniform_mass_properties(&via_file(&ellipsoid_mesh(s, n)), rho);
        let j = p.inertia_about_com_kg_m2;
        let e_mass = rel(p.mass_kg, m);
        let e_inertia = (0..3).map(|k| rel(j[k][k], expect[k])).fold(0.0, f64::max);
        assert!(p.com_m.iter().all(|c| c.abs() < 1e-12), "symmetric: the centre at the origin");
        errors.push((n, e_mass, e_inertia));
    }
    println!("ellipsoid (n per half-axis, mass error, largest inertia error): {errors:?}");
    for w in errors.windows(2) {
        // Halving h divides a second-order error by ~4.
        let (r_mass, r_inertia) = (w[0].1 / w[1].1, w[0].2 / w[1].2);
        assert!((3.0..5.0).contains(&r_mass) && (3.0..5.0).contains(&r_inertia), "ratios {r_mass:.2} {r_inertia:.2}: {errors:?}");
    }
    assert!(errors[2].1 < 0.01 && errors[2].2 < 0.02, "{errors:?}");
}

#[test]
fn a_greyscale_gradient_follows_equations_3_1_and_3_2() {
    let (a, b, c) = (0.06, 0.03, 0.02);
    let mut mesh = grid_mesh([0.0; 3], [a, b, c], 6);
    // HU linear in x at each element's centroid: 100 HU at x = 0 to 1300 HU at x = a.
    let centroid_x = |t: &[usize; 4], m: &TetMesh| t.iter().map(|&i| m.points[i].x).sum::<f64>() / 4.0;
    let hu: Vec<f64> = mesh.tets.iter().map(|t| 100.0 + 1200.0 * centroid_x(t, &mesh) / a).collect();
    mesh.hu = Some(hu.clone());
    let mesh = via_file(&mesh);
    let s = segment_properties("calcaneus", &mesh, None, &DensityOptions::default()).unwrap();
    // The lowest and highest element get the trabecular and cortical density.
    let (lo, hi) = hu.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| (l.min(v), h.max(v)));
    assert!((s.density.hu_min - lo).abs() < 1e-9 && (s.density.hu_max - hi).abs() < 1e-9);
    let slope = (CORTICAL_KG_M3 - TRABECULAR_KG_M3) / (hi - lo);
    assert!(rel(s.density.slope_kg_m3_per_hu, slope) < 1e-12);
    assert!((s.density.intercept_kg_m3 + slope * lo - TRABECULAR_KG_M3).abs() < 1e-9);
    // Density linear in x: rho(x) = rho_t + slope * (HU(x) - lo); each element
    // carries the field at its centroid, and a linear field's integral over
    // a tetrahedron is its volume times the centroid value: the mass is exact.
    let rho = |x: f64| TRABECULAR_KG_M3 + slope * (100.0 + 1200.0 * x / a - lo);
    let mass = rho(a / 2.0) * a * b * c;
    assert!(rel(s.total.mass_kg, mass) < 1e-9, "{} vs {mass}", s.total.mass_kg);
    // The centre of mass of the linear field: int x rho dx / int rho dx over [0, a].
    let (r0, g) = (rho(0.0), (rho(a) - rho(0.0)) / a);
    let com_x = (r0 * a * a / 2.0 + g * a.powi(3) / 3.0) / (r0 * a + g * a * a / 2.0);
    assert!((s.total.com_m[0] - com_x).abs() < 0.01 * a, "com x {} vs {com_x}", s.total.com_m[0]);
    assert!(s.total.com_m[0] > a / 2.0, "the dense side pulls the centre");
    assert!(!s.density.uniform_greyscale && s.floor.is_none());
}

#[test]
fn a_uniform_greyscale_gets_one_density_and_says_so() {
    let mut mesh = grid_mesh([0.0; 3], [0.02, 0.02, 0.02], 2);
    mesh.hu = Some(vec![640.0; mesh.tets.len()]);
    let s = segment_properties("toes", &via_file(&mesh), None, &DensityOptions::default()).unwrap();
    assert!(s.density.uniform_greyscale);
    let rho = (TRABECULAR_KG_M3 + CORTICAL_KG_M3) / 2.0;
    assert!(rel(s.total.mass_kg, rho * 8e-6) < 1e-9);
}

#[test]
fn bone_and_soft_tissue_add_and_the_floor_reports() {
    let mut bone = grid_mesh([0.0; 3], [0.03, 0.01, 0.01], 2);
    bone.hu = Some((0..bone.tets.len()).map(|i| 200.0 + i as f64).collect());
    let soft = grid_mesh([0.0, -0.005, 0.0], [0.03, 0.0, 0.01], 2);
    let o = DensityOptions::default();
    let s = segment_properties("forefoot", &bone, Some(&soft), &o).unwrap();
    let st = s.soft_tissue.as_ref().unwrap();
    assert!(rel(st.mass_kg, podokin::model::segments::SOFT_TISSUE_KG_M3 * 0.03 * 0.005 * 0.01) < 1e-9);
    assert!(rel(s.total.mass_kg, s.bone.mass_kg + st.mass_kg) < 1e-12);
    // Parallel axes: the total about its centre equals the parts about theirs
    // plus each part's mass times its offset.
    let c = nalgebra::Vector3::from(s.total.com_m);
    let shifted = |p: &podokin::model::segments::MassProperties| {
        let d = nalgebra::Vector3::from(p.com_m) - c;
        Matrix3::from(p.inertia_about_com_kg_m2) + p.mass_kg * (Matrix3::identity() * d.norm_squared() - d * d.transpose())
    };
    let sum = shifted(&s.bone) + shifted(st);
    assert!((sum - Matrix3::from(s.total.inertia_about_com_kg_m2)).norm() < 1e-12 * sum.norm());
    // The thesis' floor lifts these small moments (about 1e-7 kg m^2) and says so.
    let f = segment_properties("forefoot", &bone, Some(&soft), &DensityOptions { principal_floor_kg_m2: Some(1e-3), ..o }).unwrap();
    let rep = f.floor.expect("the floor acted");
    assert_eq!(rep.raised, 3);
    assert_eq!(rep.principal_before_kg_m2, s.principal_moments_kg_m2);
}

#[test]
fn malformed_meshes_are_errors_naming_what() {
    let mut mesh = grid_mesh([0.0; 3], [1.0; 3], 1);
    mesh.hu = Some(vec![1.0; mesh.tets.len()]);
    let good = write_vtk_tet_mesh(&mesh, 1.0);
    assert!(read_vtk_tet_mesh(good.as_bytes(), 1.0).is_ok());
    let cases: Vec<(&str, String, &str)> = vec![
        ("empty", String::new(), "empty"),
        ("not VTK", "hello\n".into(), "legacy VTK"),
        ("truncated", good[..good.len() / 2].to_string(), ""),
        ("index out of range", good.replacen("4 0 ", "4 99 ", 1), "out of range"),
        ("a triangle cell", good.replacen("CELL_TYPES 6\n10\n", "CELL_TYPES 6\n5\n", 1), "tetrahedra"),
        ("a huge count", good.replacen("POINTS 8 double", "POINTS 900000000000 double", 1), "more values than the file can hold"),
        ("garbled numbers", good.replacen("POINTS 8 double\n0e0", "POINTS 8 double\nzz", 1), ""),
        ("short HU", good.replacen("CELL_DATA 6", "CELL_DATA 5", 1), ""),
    ];
    for (what, text, needle) in cases {
        let r = std::panic::catch_unwind(|| read_vtk_tet_mesh(text.as_bytes(), 1.0));
        let Ok(r) = r else { panic!("{what}: the reader panicked") };
        let e = r.expect_err(what);
        assert!(e.to_string().contains(needle), "{what}: {e}");
    }
}
