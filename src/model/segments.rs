//! Segment mass properties from a CT scan (thesis chapter 3, issue 20 item
//! 2): each foot segment's mass, centre of mass and inertia tensor from the
//! tetrahedral volume meshes of its bones (a greyscale per element) and of
//! its soft tissue.
//!
//! Density. Bone elements (thesis equations 3.1-3.2), per segment i:
//! `rho_n = b_i + a_i HU_n`, with `a_i` and `b_i` such that the segment's
//! lowest greyscale `HU_min` gets the trabecular density and its highest
//! `HU_max` the cortical one:
//! `a_i = (rho_cort - rho_trab) / (HU_max - HU_min)`, `b_i = rho_trab - a_i HU_min`.
//! Soft tissue is uniform. A segment whose bone greyscale is uniform makes
//! 3.2 singular (`HU_max = HU_min`): its bone then gets the mean of the two
//! densities, and the result says so ([`DensityLaw::uniform_greyscale`]).
//! The thesis' Mimics assigned ten densities per segment, one per equally
//! spaced HU value; [`DensityOptions::hu_levels`] does the same (each
//! element to the nearest of the levels), continuous by default.
//!
//! Integrals (exact for a tetrahedron, Tonon 2005, J. Math. Stat. 1(1)
//! 8-11, the thesis' ref. [241]). With vertices `p_0..p_3` relative to a
//! reference point, `V = |det(p_1 - p_0, p_2 - p_0, p_3 - p_0)| / 6`,
//! `S = sum_k p_k`: `int r dV = V S / 4` and
//! `int r_a r_b dV = V / 20 (sum_k p_ka p_kb + S_a S_b)`; the inertia about
//! the reference point is `J = tr(C) 1 - C` with `C` the sum of
//! `rho_e int r r^T dV`, shifted to the centre of mass by the parallel-axis
//! theorem.
//!
//! Principal floor. The thesis floored every principal moment at
//! 0.001 kg m^2 "to avoid problems during the dynamic simulation"; the
//! built-in model's foot segments' moments are 1.9e-5 to 2.7e-4 kg m^2, so
//! the floor multiplies them 4 to 52 times and slows every segment's angular
//! response to a moment by as much (its measured effect on the insole
//! predictions: docs/segments.md). Here it is an option
//! ([`DensityOptions::principal_floor_kg_m2`], off by default) and the
//! result reports when it acts ([`FloorReport`]). Raising principal moments
//! to a common floor keeps the triangle inequality (`I_3 <= I_1 + I_2`).
//!
//! Limits: the mesh must be closed and its elements not overlapping (not
//! checked); degenerate (zero-volume) elements are counted and contribute
//! nothing; the properties are in the scan's frame until a body frame is
//! given ([`SegmentProperties::in_body_frame`]).

use nalgebra::{Isometry3, Matrix3, Point3, SymmetricEigen, Vector3};
use serde::{Deserialize, Serialize};

use crate::formats::vtk_mesh::TetMesh;

/// Trabecular bone density, kg/m^3 (thesis chapter 3, femur values of its
/// ref. [26], "assumed to have similar densities to foot bones").
pub const TRABECULAR_KG_M3: f64 = 0.05e3;
/// Cortical bone density, kg/m^3 (same source).
pub const CORTICAL_KG_M3: f64 = 1.75e3;
/// Soft tissue density, kg/m^3 (thesis chapter 3: the mean of muscle and
/// fat densities, its refs. [253] and [81]).
pub const SOFT_TISSUE_KG_M3: f64 = 1.0158e3;
/// The thesis' floor on principal moments of inertia, kg m^2 (chapter 3).
pub const THESIS_PRINCIPAL_FLOOR_KG_M2: f64 = 0.001;

/// How densities are assigned.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DensityOptions {
    /// Density at the segment's lowest greyscale, kg/m^3 ([`TRABECULAR_KG_M3`]).
    pub trabecular_kg_m3: f64,
    /// Density at its highest, kg/m^3 ([`CORTICAL_KG_M3`]).
    pub cortical_kg_m3: f64,
    /// Soft tissue, kg/m^3 ([`SOFT_TISSUE_KG_M3`]).
    pub soft_tissue_kg_m3: f64,
    /// `Some(n)`: n equally spaced greyscale levels from `HU_min` to
    /// `HU_max` (the thesis: 10), each element at its nearest; `None`:
    /// continuous (default).
    pub hu_levels: Option<usize>,
    /// `Some(f)`: principal moments below `f` kg m^2 raised to it (the
    /// thesis: [`THESIS_PRINCIPAL_FLOOR_KG_M2`]); `None`: off (default).
    pub principal_floor_kg_m2: Option<f64>,
}

impl Default for DensityOptions {
    fn default() -> Self {
        DensityOptions {
            trabecular_kg_m3: TRABECULAR_KG_M3,
            cortical_kg_m3: CORTICAL_KG_M3,
            soft_tissue_kg_m3: SOFT_TISSUE_KG_M3,
            hu_levels: None,
            principal_floor_kg_m2: None,
        }
    }
}

/// Mass properties of a set of tetrahedra.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MassProperties {
    /// Volume, m^3.
    pub volume_m3: f64,
    /// Mass, kg.
    pub mass_kg: f64,
    /// Centre of mass, m, scan frame.
    pub com_m: [f64; 3],
    /// Inertia tensor about the centre of mass, scan-frame axes, kg m^2.
    pub inertia_about_com_kg_m2: [[f64; 3]; 3],
    /// Elements of zero volume (contribute nothing).
    pub degenerate_elements: usize,
}

/// The greyscale-to-density law of one segment (equations 3.1-3.2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DensityLaw {
    /// Lowest element greyscale, HU.
    pub hu_min: f64,
    /// Highest, HU.
    pub hu_max: f64,
    /// Slope `a`, kg/m^3 per HU (0 when uniform).
    pub slope_kg_m3_per_hu: f64,
    /// Intercept `b`, kg/m^3.
    pub intercept_kg_m3: f64,
    /// The bone greyscale was uniform: 3.2 is singular and every bone
    /// element got the mean of the trabecular and cortical densities.
    pub uniform_greyscale: bool,
    /// Greyscale levels used (`None`: continuous).
    pub hu_levels: Option<usize>,
}

/// When the principal floor acted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FloorReport {
    /// The floor, kg m^2.
    pub floor_kg_m2: f64,
    /// Principal moments before, ascending, kg m^2.
    pub principal_before_kg_m2: [f64; 3],
    /// How many were raised.
    pub raised: usize,
}

/// One segment's properties.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SegmentProperties {
    /// Body name.
    pub body: String,
    /// Bone and soft tissue together.
    pub total: MassProperties,
    /// Principal moments of `total` about its centre of mass, ascending, kg m^2
    /// (after the floor when it acted).
    pub principal_moments_kg_m2: [f64; 3],
    /// The bone alone.
    pub bone: MassProperties,
    /// The soft tissue alone, when meshed.
    pub soft_tissue: Option<MassProperties>,
    /// The bone's density law.
    pub density: DensityLaw,
    /// `Some` when the floor raised a principal moment.
    pub floor: Option<FloorReport>,
}

/// Why a segment's properties could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SegmentError {
    /// The bone mesh carries no greyscale.
    #[error("{body}: the bone mesh has no greyscale (HU) per element")]
    NoGreyscale { body: String },
    /// No volume.
    #[error("{body}: the {part} mesh has no volume")]
    NoVolume { body: String, part: &'static str },
    /// An option out of range.
    #[error("{field}: {message}")]
    Option { field: &'static str, message: String },
}

/// Running sums of `rho int dV`, `rho int r dV`, `rho int r r^T dV` about a
/// reference point.
#[derive(Debug, Clone, Copy)]
struct Moments {
    volume: f64,
    mass: f64,
    first: Vector3<f64>,
    second: Matrix3<f64>,
    degenerate: usize,
}

impl Moments {
    fn zero() -> Moments {
        Moments { volume: 0.0, mass: 0.0, first: Vector3::zeros(), second: Matrix3::zeros(), degenerate: 0 }
    }

    /// Adds one tetrahedron (vertices relative to the reference point) of
    /// density `rho` (the module's equations).
    fn add_tet(&mut self, p: [Vector3<f64>; 4], rho: f64) {
        let v = (p[1] - p[0]).cross(&(p[2] - p[0])).dot(&(p[3] - p[0])).abs() / 6.0;
        if v == 0.0 {
            self.degenerate += 1;
            return;
        }
        let s = p[0] + p[1] + p[2] + p[3];
        let sum_outer = p.iter().fold(Matrix3::zeros(), |acc, q| acc + q * q.transpose());
        self.volume += v;
        self.mass += rho * v;
        self.first += rho * v * s / 4.0;
        self.second += rho * v / 20.0 * (sum_outer + s * s.transpose());
    }

    fn add(&mut self, o: &Moments) {
        self.volume += o.volume;
        self.mass += o.mass;
        self.first += o.first;
        self.second += o.second;
        self.degenerate += o.degenerate;
    }

    /// Centre of mass (scan frame) and inertia about it.
    fn properties(&self, reference: &Point3<f64>) -> MassProperties {
        let c = self.first / self.mass;
        let about_ref = Matrix3::identity() * self.second.trace() - self.second;
        let shift = self.mass * (Matrix3::identity() * c.norm_squared() - c * c.transpose());
        let j = about_ref - shift;
        let j = (j + j.transpose()) / 2.0;
        MassProperties {
            volume_m3: self.volume,
            mass_kg: self.mass,
            com_m: (reference + c).coords.into(),
            inertia_about_com_kg_m2: j.into(),
            degenerate_elements: self.degenerate,
        }
    }
}

/// The mean of a mesh's vertices: the reference point that keeps the
/// second moments well conditioned.
fn reference_point(mesh: &TetMesh) -> Point3<f64> {
    let n = mesh.points.len().max(1) as f64;
    Point3::from(mesh.points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n)
}

fn moments_of(mesh: &TetMesh, reference: &Point3<f64>, density: impl Fn(usize) -> f64) -> Moments {
    let mut m = Moments::zero();
    for (e, t) in mesh.tets.iter().enumerate() {
        let p = t.map(|i| mesh.points[i] - reference);
        m.add_tet(p, density(e));
    }
    m
}

/// Mass properties of a mesh of one density, kg/m^3.
pub fn uniform_mass_properties(mesh: &TetMesh, rho_kg_m3: f64) -> MassProperties {
    let r = reference_point(mesh);
    moments_of(mesh, &r, |_| rho_kg_m3).properties(&r)
}

/// Equations 3.1-3.2 for a segment's element greyscales: the law and each
/// element's density, kg/m^3.
pub fn bone_densities(hu: &[f64], opts: &DensityOptions) -> (DensityLaw, Vec<f64>) {
    let hu_min = hu.iter().copied().fold(f64::INFINITY, f64::min);
    let hu_max = hu.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let (rt, rc) = (opts.trabecular_kg_m3, opts.cortical_kg_m3);
    let span = hu_max - hu_min;
    // A span below 1e-9 of the greyscale's magnitude (or of 1 HU) is
    // rounding, not contrast: 3.2 is then singular.
    if !(span > 1e-9 * hu_max.abs().max(1.0)) {
        let law = DensityLaw { hu_min, hu_max, slope_kg_m3_per_hu: 0.0, intercept_kg_m3: (rt + rc) / 2.0, uniform_greyscale: true, hu_levels: opts.hu_levels };
        return (law, vec![(rt + rc) / 2.0; hu.len()]);
    }
    let a = (rc - rt) / span;
    let b = rt - a * hu_min;
    let level = |h: f64| match opts.hu_levels {
        Some(n) if n >= 2 => {
            let step = span / (n - 1) as f64;
            hu_min + ((h - hu_min) / step).round() * step
        }
        _ => h,
    };
    let rho = hu.iter().map(|&h| b + a * level(h)).collect();
    (DensityLaw { hu_min, hu_max, slope_kg_m3_per_hu: a, intercept_kg_m3: b, uniform_greyscale: false, hu_levels: opts.hu_levels }, rho)
}

/// A segment's properties from its bone mesh (greyscale per element) and
/// its soft-tissue mesh when there is one (the talus has none in the thesis).
pub fn segment_properties(
    body: &str,
    bone: &TetMesh,
    soft_tissue: Option<&TetMesh>,
    opts: &DensityOptions,
) -> Result<SegmentProperties, SegmentError> {
    check_options(opts)?;
    let hu = bone.hu.as_deref().ok_or_else(|| SegmentError::NoGreyscale { body: body.into() })?;
    let (density, rho) = bone_densities(hu, opts);
    let reference = reference_point(bone);
    let bone_m = moments_of(bone, &reference, |e| rho[e]);
    if bone_m.volume <= 0.0 {
        return Err(SegmentError::NoVolume { body: body.into(), part: "bone" });
    }
    let mut total = bone_m;
    let soft = match soft_tissue {
        Some(mesh) => {
            let m = moments_of(mesh, &reference, |_| opts.soft_tissue_kg_m3);
            if m.volume <= 0.0 {
                return Err(SegmentError::NoVolume { body: body.into(), part: "soft tissue" });
            }
            total.add(&m);
            Some(m.properties(&reference))
        }
        None => None,
    };
    let mut total_props = total.properties(&reference);
    let (principal, floor) = apply_floor(&mut total_props, opts.principal_floor_kg_m2);
    Ok(SegmentProperties {
        body: body.into(),
        total: total_props,
        principal_moments_kg_m2: principal,
        bone: bone_m.properties(&reference),
        soft_tissue: soft,
        density,
        floor,
    })
}

fn check_options(o: &DensityOptions) -> Result<(), SegmentError> {
    let bad = |field, message: &str| Err(SegmentError::Option { field, message: message.into() });
    for (field, v) in [("trabecular_kg_m3", o.trabecular_kg_m3), ("cortical_kg_m3", o.cortical_kg_m3), ("soft_tissue_kg_m3", o.soft_tissue_kg_m3)] {
        if !(v.is_finite() && v > 0.0) {
            return bad(field, "a density must be finite and positive");
        }
    }
    if matches!(o.hu_levels, Some(n) if n < 2) {
        return bad("hu_levels", "at least 2 levels");
    }
    if matches!(o.principal_floor_kg_m2, Some(f) if !(f.is_finite() && f > 0.0)) {
        return bad("principal_floor_kg_m2", "a floor must be finite and positive");
    }
    Ok(())
}

/// Principal moments (ascending) of `p`'s inertia; with a floor, those
/// below it raised (the tensor rebuilt on the same principal axes).
fn apply_floor(p: &mut MassProperties, floor: Option<f64>) -> ([f64; 3], Option<FloorReport>) {
    let j = Matrix3::from(p.inertia_about_com_kg_m2);
    let eig = SymmetricEigen::new(j);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    let before = order.map(|i| eig.eigenvalues[i]);
    let Some(f) = floor else { return (before, None) };
    let raised = before.iter().filter(|&&l| l < f).count();
    if raised == 0 {
        return (before, None);
    }
    let lifted = eig.eigenvalues.map(|l| l.max(f));
    let rebuilt = eig.eigenvectors * Matrix3::from_diagonal(&lifted) * eig.eigenvectors.transpose();
    p.inertia_about_com_kg_m2 = ((rebuilt + rebuilt.transpose()) / 2.0).into();
    (before.map(|l| l.max(f)), Some(FloorReport { floor_kg_m2: f, principal_before_kg_m2: before, raised }))
}

impl SegmentProperties {
    /// Mass (kg), centre of mass (m, body frame) and inertia about it
    /// (body-frame axes, kg m^2), given the body frame's pose in the scan:
    /// `com_body = body_to_scan^-1 com`, `I_body = R^T I R`.
    pub fn in_body_frame(&self, body_to_scan: &Isometry3<f64>) -> (f64, Vector3<f64>, Matrix3<f64>) {
        let com = body_to_scan.inverse_transform_point(&Point3::from(self.total.com_m));
        let r = body_to_scan.rotation.to_rotation_matrix();
        let j = r.matrix().transpose() * Matrix3::from(self.total.inertia_about_com_kg_m2) * r.matrix();
        (self.total.mass_kg, com.coords, j)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_tet() -> TetMesh {
        TetMesh {
            points: vec![Point3::origin(), Point3::new(1.0, 0.0, 0.0), Point3::new(0.0, 1.0, 0.0), Point3::new(0.0, 0.0, 1.0)],
            tets: vec![[0, 1, 2, 3]],
            hu: Some(vec![100.0]),
        }
    }

    /// The canonical tetrahedron by hand: V = 1/6, centroid (1/4, 1/4, 1/4),
    /// int x^2 dV = 1/60 and int x y dV = 1/120 about the origin (Tonon
    /// 2005, eq. 2-3), so about the centroid
    /// I_xx = 2/60 - (1/6)(2/16) = 1/80, I_xy = -(1/120 - (1/6)/16) = 1/480.
    #[test]
    fn the_canonical_tetrahedron_by_hand() {
        let p = uniform_mass_properties(&unit_tet(), 1.0);
        assert!((p.volume_m3 - 1.0 / 6.0).abs() < 1e-15);
        assert!(p.com_m.iter().all(|c| (c - 0.25).abs() < 1e-15));
        let j = p.inertia_about_com_kg_m2;
        assert!((j[0][0] - 1.0 / 80.0).abs() < 1e-15, "{}", j[0][0]);
        assert!((j[0][1] - 1.0 / 480.0).abs() < 1e-15, "{}", j[0][1]);
    }

    #[test]
    fn densities_follow_3_1_and_3_2() {
        let o = DensityOptions::default();
        let (law, rho) = bone_densities(&[200.0, 700.0, 1200.0], &o);
        assert_eq!(rho[0], TRABECULAR_KG_M3);
        assert!((rho[2] - CORTICAL_KG_M3).abs() < 1e-9);
        assert!((rho[1] - (TRABECULAR_KG_M3 + CORTICAL_KG_M3) / 2.0).abs() < 1e-9);
        assert!(!law.uniform_greyscale);
        let (law, rho) = bone_densities(&[500.0, 500.0], &o);
        assert!(law.uniform_greyscale && rho.iter().all(|&r| r == (TRABECULAR_KG_M3 + CORTICAL_KG_M3) / 2.0));
        // Ten levels: 310 HU rounds to the level at 311.1 HU.
        let (_, rho) = bone_densities(&[200.0, 310.0, 1200.0], &DensityOptions { hu_levels: Some(10), ..o });
        let a = (CORTICAL_KG_M3 - TRABECULAR_KG_M3) / 1000.0;
        assert!((rho[1] - (TRABECULAR_KG_M3 + a * 1000.0 / 9.0)).abs() < 1e-9, "{}", rho[1]);
    }

    #[test]
    fn the_floor_acts_and_says_so() {
        let mut mesh = unit_tet();
        for p in &mut mesh.points {
            *p *= 0.01;
        }
        let o = DensityOptions { principal_floor_kg_m2: Some(1e-3), ..Default::default() };
        let s = segment_properties("toes", &mesh, None, &o).unwrap();
        let f = s.floor.expect("floored");
        assert_eq!(f.raised, 3);
        assert!(s.principal_moments_kg_m2.iter().all(|&l| (l - 1e-3).abs() < 1e-15));
        let j = Matrix3::from(s.total.inertia_about_com_kg_m2);
        assert!((j - Matrix3::identity() * 1e-3).norm() < 1e-15);
        let none = segment_properties("toes", &mesh, None, &DensityOptions::default()).unwrap();
        assert!(none.floor.is_none());
        assert!(matches!(segment_properties("toes", &TetMesh { hu: None, ..mesh.clone() }, None, &o), Err(SegmentError::NoGreyscale { .. })));
        assert!(matches!(segment_properties("toes", &mesh, None, &DensityOptions { hu_levels: Some(1), ..o }), Err(SegmentError::Option { field: "hu_levels", .. })));
    }
}
