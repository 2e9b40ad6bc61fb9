//! Refinement of the contact ellipsoids against the measured pressure of
//! several stance frames (our addition to docs/method.md 4.4-4.6, where it is
//! silent on refining the fitted shapes).
//!
//! The quadric fit of 4.4 sees only the summed pressure turned into a
//! depth map (4.2): a region whose summed load is small gets a cloud a few
//! millimetres deep and a flat quadric, and a bell-shaped cloud can give a
//! hyperboloid (then a sphere carries the region). The placement of 4.5
//! moves only the centres, and the stiffness fit of 4.6 sees only the total
//! force, so it cannot split it between regions that load together.
//!
//! Here, with the body poses of a few stance frames given, the centres (in
//! the body frames), the semi-axes and the stiffnesses of all ellipsoids
//! are fitted so that the elastic foundation p = k d (4, "Elastic
//! foundation") reproduces the measured pressure, cell by cell, in Pa:
//!
//! ```text
//! min sum_frames sum_cells ((p_sim - p_meas) / p_ref)^2
//! ```
//!
//! p_ref the largest measured pressure over the frames, plus, when a
//! [`SolePlane`] is given, one residual per ellipsoid holding its lowest
//! point at the model's neutral pose near the others' (the standing-sole
//! prior; why there). Unlike the
//! normalised pressure, the pressure in Pa fixes each region's stiffness
//! against its penetration (p = k d) and so the split between regions.
//! Orientation and ground height stay as given. Parameters: centre (m),
//! ln semi-axes and ln stiffness (so they stay positive), bounded by
//! projection onto [`RefineOptions`]' box; Levenberg-Marquardt on a
//! Jacobian that is exact for the centres (the foundation's gradient with
//! respect to a translation, turned into the body frame) and for ln k
//! (p = k d, so dp/d ln k = p), and forward differences for the semi-axes
//! (the penetration is piecewise smooth in the shape; each column
//! evaluates only the ellipsoid whose parameter it perturbs, the springs
//! being independent). Once per trial: buffers are
//! allocated once per call, the damped system's copy and its Cholesky
//! factor once per step.

use nalgebra::{DMatrix, DVector, Isometry3, Vector3};

use super::ellipsoid::ContactEllipsoid;
use super::foundation::{evaluate, ContactModel, ContactWorkspace};
use super::plate::ContactPlate;
use super::ContactError;

/// Options of [`refine_contact`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RefineOptions {
    /// Iteration limit; default 300. The refinement is stopped by its cost
    /// tolerance well before on most trials; at 40 it often was not
    /// converged, and the estimates then depended on rounding (which
    /// coordinates met the accuracy goal moved by up to 5 of 8 between two
    /// builds); at 150 and 300 the 40-trial figures agree (docs/accuracy.md).
    pub max_iterations: usize,
    /// Smallest semi-axis, m; default 0.005 (a plantar fat pad is ~10-20 mm
    /// thick under load: Cavanagh PR (1999) Foot Ankle Int 20(9):582-588;
    /// half of the thinnest, so the bound is not active on a real pad).
    pub min_semi_axis_m: f64,
    /// Largest semi-axis, m; default 0.15 (more than half a foot's length).
    pub max_semi_axis_m: f64,
    /// Stiffness box, Pa/m; default 1e6..1e9 (docs/method.md 4.6's 1e7-1e8
    /// widened tenfold each way: a bound, not a prior).
    pub stiffness_range_pa_per_m: [f64; 2],
    /// Largest change of a centre coordinate per step, m; default 0.003.
    pub max_centre_step_m: f64,
    /// Largest change of ln(semi-axis) or ln(stiffness) per step; default 0.2.
    pub max_log_step: f64,
    /// Converged when an accepted step lowers the cost by less than this
    /// fraction; default 1e-6.
    pub cost_tolerance: f64,
}

impl Default for RefineOptions {
    fn default() -> Self {
        RefineOptions {
            max_iterations: 300,
            min_semi_axis_m: 0.005,
            max_semi_axis_m: 0.15,
            stiffness_range_pa_per_m: [1e6, 1e9],
            max_centre_step_m: 0.003,
            max_log_step: 0.2,
            cost_tolerance: 1e-6,
        }
    }
}

/// One frame of the refinement.
#[derive(Debug, Clone, Copy)]
pub struct RefineFrame<'a> {
    /// Body poses, model body order.
    pub body_to_world: &'a [Isometry3<f64>],
    /// Measured pressure, Pa, row-major.
    pub measured_pa: &'a [f64],
}

/// Result of [`refine_contact`] (the model is updated in place).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RefineReport {
    /// Iterations run.
    pub iterations: usize,
    /// Cost at the start (half the sum of squared scaled residuals).
    pub initial_cost: f64,
    /// Cost at the end.
    pub final_cost: f64,
    /// RMS pressure error over the active cells of the frames that are
    /// loaded in the measurement or the simulation, at the end, Pa.
    pub rms_error_pa: f64,
    /// Whether the cost tolerance stopped it (else the limit or no descent).
    pub converged: bool,
    /// With a [`SolePlane`]: RMS distance of the ellipsoids' lowest points
    /// at the neutral pose from their common height, at the end, m (None
    /// without the prior). Well above the prior's spread means the sole
    /// the pressure asks for is not one a standing foot would rest on the
    /// floor with at the model's neutral.
    #[serde(default)]
    pub sole_plane_rms_m: Option<f64>,
}

const PER: usize = 7;

fn params(model: &ContactModel) -> DVector<f64> {
    let m = model.ellipsoids.len();
    DVector::from_fn(PER * m, |i, _| {
        let e = &model.ellipsoids[i / PER];
        match i % PER {
            k @ 0..=2 => e.centre_in_body_m[k],
            k @ 3..=5 => e.semi_axes_m[k - 3].ln(),
            _ => e.stiffness_pa_per_m.ln(),
        }
    })
}

fn set(model: &mut ContactModel, theta: &DVector<f64>) {
    for (i, e) in model.ellipsoids.iter_mut().enumerate() {
        set_one(e, &theta.as_slice()[PER * i..PER * (i + 1)]);
    }
}

/// One ellipsoid's parameters from its `PER` entries of theta.
fn set_one(e: &mut ContactEllipsoid, t: &[f64]) {
    e.centre_in_body_m = Vector3::new(t[0], t[1], t[2]);
    e.semi_axes_m = Vector3::new(t[3].exp(), t[4].exp(), t[5].exp());
    e.stiffness_pa_per_m = t[6].exp();
}

fn project(theta: &mut DVector<f64>, o: &RefineOptions) {
    let (a0, a1) = (o.min_semi_axis_m.ln(), o.max_semi_axis_m.ln());
    let (k0, k1) = (
        o.stiffness_range_pa_per_m[0].ln(),
        o.stiffness_range_pa_per_m[1].ln(),
    );
    for (i, v) in theta.iter_mut().enumerate() {
        match i % PER {
            3..=5 => *v = v.clamp(a0, a1),
            6 => *v = v.clamp(k0, k1),
            _ => {}
        }
    }
}

/// Residuals of all frames, active cells, into `out` (length frames x
/// active cells).
fn residuals(
    model: &ContactModel,
    plate: &ContactPlate,
    frames: &[RefineFrame<'_>],
    ground: f64,
    active: &[usize],
    p_ref: f64,
    ws: &mut ContactWorkspace,
    out: &mut DVector<f64>,
) -> Result<(), ContactError> {
    let na = active.len();
    for (f, fr) in frames.iter().enumerate() {
        evaluate(model, plate, fr.body_to_world, ground, None, ws)?;
        let p = ws.pressure_pa();
        for (j, &c) in active.iter().enumerate() {
            let m = fr.measured_pa[c];
            let m = if m.is_finite() && m > 0.0 { m } else { 0.0 };
            out[f * na + j] = (p[c] - m) / p_ref;
        }
    }
    Ok(())
}

/// The refinement's Jacobian d r / d theta (r the residuals of
/// [`residuals`], theta the parameters of [`params`]) and its buffers,
/// allocated once per [`refine_contact`] call.
///
/// One ellipsoid at a time: the foundation's springs are independent, so
/// a parameter of ellipsoid e changes only e's pressures (p_sim = sum_e
/// p_e) on the cells e touches, and each column evaluates e alone. Exact
/// columns for the centre in the body (moving it by dc moves the
/// ellipsoid by R dc in the lab: dp/dc = R^T dp/dx, the translation part
/// of the foundation's twist gradient) and for ln k (p_e = k d_e, so
/// dp_e / d ln k = p_e); forward differences, step 1e-4, for the ln
/// semi-axes (no closed form here; the penetration is only piecewise
/// smooth in the shape).
struct Jacobian {
    /// Row-major, rows x np, mostly zero.
    jac: Vec<f64>,
    np: usize,
    /// Rows column i wrote in the last fill (zeroed before the next).
    touched: Vec<Vec<usize>>,
    /// Rows any column wrote in the last fill, the only ones the normal
    /// equations need (a zero Jacobian row adds nothing to J^T J, J^T r).
    nz_rows: Vec<usize>,
    row_pass: Vec<usize>,
    pass: usize,
    /// Position of each plate cell among the active cells.
    active_index: Vec<Option<usize>>,
    na: usize,
    /// A one-ellipsoid model and workspace per ellipsoid.
    singles: Vec<ContactModel>,
    single_ws: Vec<ContactWorkspace>,
    /// Per frame, the (cell, pressure) pairs of the ellipsoid at theta.
    base_pa: Vec<Vec<(usize, f64)>>,
    /// in_base[c] == stamp: cell c is in the base list of this pass.
    in_base: Vec<usize>,
    stamp: usize,
    tp: DVector<f64>,
}

impl Jacobian {
    fn new(
        model: &ContactModel,
        plate: &ContactPlate,
        active: &[usize],
        frames: usize,
        bodies: usize,
    ) -> Jacobian {
        let n = plate.cell_count();
        let na = active.len();
        let np = PER * model.ellipsoids.len();
        let rows = na * frames;
        let mut active_index = vec![None; n];
        for (j, &c) in active.iter().enumerate() {
            active_index[c] = Some(j);
        }
        let singles: Vec<ContactModel> = model
            .ellipsoids
            .iter()
            .map(|e| ContactModel {
                ellipsoids: vec![e.clone()],
                damping_s_per_m: model.damping_s_per_m,
            })
            .collect();
        let single_ws = singles
            .iter()
            .map(|m| ContactWorkspace::new(m, plate, bodies))
            .collect();
        Jacobian {
            jac: vec![0.0; rows * np],
            np,
            touched: vec![Vec::new(); np],
            nz_rows: Vec::with_capacity(rows),
            row_pass: vec![0; rows],
            pass: 0,
            active_index,
            na,
            singles,
            single_ws,
            base_pa: vec![Vec::with_capacity(na); frames],
            in_base: vec![0; n],
            stamp: 0,
            tp: DVector::zeros(np),
        }
    }

    /// The Jacobian at `theta` (`trial` = the model set to `theta`).
    fn fill(
        &mut self,
        trial: &ContactModel,
        theta: &DVector<f64>,
        plate: &ContactPlate,
        frames: &[RefineFrame<'_>],
        ground_height_m: f64,
        p_ref: f64,
    ) -> Result<(), ContactError> {
        let Jacobian {
            jac,
            np,
            touched,
            nz_rows,
            row_pass,
            pass,
            active_index,
            na,
            singles,
            single_ws,
            base_pa,
            in_base,
            stamp,
            tp,
        } = self;
        let (np, na) = (*np, *na);
        for (i, t) in touched.iter_mut().enumerate() {
            for &k in t.iter() {
                jac[k * np + i] = 0.0;
            }
            t.clear();
        }
        *pass += 1;
        let pass = *pass;
        nz_rows.clear();
        let mut put = |k: usize, i: usize, v: f64, touched: &mut Vec<Vec<usize>>| {
            jac[k * np + i] = v;
            touched[i].push(k);
            if row_pass[k] != pass {
                row_pass[k] = pass;
                nz_rows.push(k);
            }
        };
        for e in 0..trial.ellipsoids.len() {
            let (single, single_ws) = (&mut singles[e], &mut single_ws[e]);
            single.ellipsoids[0] = trial.ellipsoids[e].clone();
            for (f, fr) in frames.iter().enumerate() {
                evaluate(
                    single,
                    plate,
                    fr.body_to_world,
                    ground_height_m,
                    None,
                    single_ws,
                )?;
                let base = &mut base_pa[f];
                base.clear();
                base.extend(
                    single_ws
                        .contact_cells()
                        .iter()
                        .map(|&c| (c, single_ws.pressure_pa()[c])),
                );
                let body = single.ellipsoids[0].body.0;
                let Some(pose) = fr.body_to_world.get(body) else {
                    continue;
                };
                let rot_t = pose.rotation.to_rotation_matrix().matrix().transpose();
                for smp in single_ws.samples() {
                    let Some(j) = active_index[smp.cell] else {
                        continue;
                    };
                    let g = &smp.d_pressure_d_twist;
                    let d_centre = rot_t * Vector3::new(g[3], g[4], g[5]);
                    for k in 0..3 {
                        put(f * na + j, PER * e + k, d_centre[k] / p_ref, touched);
                    }
                }
            }
            let i = PER * e + PER - 1;
            for (f, base) in base_pa.iter().enumerate() {
                for &(c, pb) in base {
                    if let Some(j) = active_index[c] {
                        put(f * na + j, i, pb / p_ref, touched);
                    }
                }
            }
            for k in 3..PER - 1 {
                let i = PER * e + k;
                let h = 1e-4;
                tp.copy_from(theta);
                tp[i] += h;
                set_one(
                    &mut single.ellipsoids[0],
                    &tp.as_slice()[PER * e..PER * (e + 1)],
                );
                for (f, fr) in frames.iter().enumerate() {
                    evaluate(
                        single,
                        plate,
                        fr.body_to_world,
                        ground_height_m,
                        None,
                        single_ws,
                    )?;
                    let p = single_ws.pressure_pa();
                    *stamp += 1;
                    for &(c, pb) in &base_pa[f] {
                        in_base[c] = *stamp;
                        if let Some(j) = active_index[c] {
                            put(f * na + j, i, (p[c] - pb) / (h * p_ref), touched);
                        }
                    }
                    // cells touched only when perturbed (zero at theta)
                    for &c in single_ws.contact_cells() {
                        if in_base[c] != *stamp {
                            if let Some(j) = active_index[c] {
                                put(f * na + j, i, p[c] / (h * p_ref), touched);
                            }
                        }
                    }
                }
            }
        }
        Ok(())
    }
}

/// The standing-sole prior of the refinement: with every coordinate at
/// zero (the model's neutral, standing pose) the lowest points of all
/// contact ellipsoids lie on one horizontal plane, within `sd_m`.
///
/// Why: the pressure sees each pad only where it touches, in the lab; a
/// pad's place in its body frame trades off against the pose of that body
/// (rotating the midfoot about the foot's long axis and moving its pad the
/// other way gives the same pressure), and markers on the calcaneus,
/// forefoot and hallux barely see that rotation. The thesis broke the
/// trade with a full-marker pose at its placement frame (docs/method.md 4.5);
/// an upload has only the PiGe markers. A standing foot's heel, lateral
/// midfoot, metatarsal heads and toes rest on one floor, and the model's
/// neutral is its anatomical standing pose (all body frames parallel to
/// the lab, `builtin_foot.json`), so their lowest points at neutral share
/// one height: that is the prior. Residual per ellipsoid e:
///
/// ```text
/// r_e = (y_e - mean_f y_f) / sd,  y_e = u . (T_e c_e) - sqrt(sum_k (v_k a_k)^2)
/// ```
///
/// u the lab's up, T_e its body's pose at neutral, c_e the centre in the
/// body, a_k the semi-axes and v_k = u . (R_e axis_k) (the ellipsoid's
/// half-height along u). Known limits: a foot whose standing pose is not
/// the model's neutral (a cavus or flat foot with its bones' frames
/// tilted) puts its pads off the plane by some millimetres, which `sd_m`
/// allows; the synthetic trials' generator builds its sole the same way
/// (pads resting on the floor at neutral within 1.5 mm), so the accuracy
/// table cannot tell how far a real foot departs from it.
#[derive(Debug, Clone, Copy)]
pub struct SolePlane<'a> {
    /// Body poses with all coordinates at zero, model body order.
    pub body_to_world_at_neutral: &'a [Isometry3<f64>],
    /// Allowed spread of the lowest points about their common height, m.
    pub sd_m: f64,
}

/// Buffers of [`plane_terms`], allocated once per refinement.
struct PlaneBuffers {
    /// Lowest point of each ellipsoid at neutral, m.
    y: Vec<f64>,
    /// d y_e / d theta_e, `PER` entries per ellipsoid.
    dy: Vec<f64>,
}

impl PlaneBuffers {
    fn new(ellipsoids: usize) -> PlaneBuffers {
        PlaneBuffers {
            y: vec![0.0; ellipsoids],
            dy: vec![0.0; PER * ellipsoids],
        }
    }
}

/// The standing-sole residuals of [`SolePlane`] (one per ellipsoid) into
/// `r`, and, when `jac` is given, their Jacobian with respect to theta
/// (row-major, ellipsoids x np; exact).
fn plane_terms(
    model: &ContactModel,
    plane: &SolePlane<'_>,
    buf: &mut PlaneBuffers,
    r: &mut [f64],
    jac: Option<&mut [f64]>,
) -> Result<(), ContactError> {
    let m = model.ellipsoids.len();
    let np = PER * m;
    let up = Vector3::y();
    let PlaneBuffers { y, dy } = buf;
    for (e, el) in model.ellipsoids.iter().enumerate() {
        let pose =
            plane
                .body_to_world_at_neutral
                .get(el.body.0)
                .ok_or(ContactError::MissingBodyPose {
                    ellipsoid: e,
                    body: el.body.0,
                    poses: plane.body_to_world_at_neutral.len(),
                })?;
        let rot = pose.rotation.to_rotation_matrix();
        let centre = pose * nalgebra::Point3::from(el.centre_in_body_m);
        let axes_world = rot * el.axes_in_body;
        let v = axes_world.matrix().transpose() * up;
        let mut h2 = 0.0;
        for k in 0..3 {
            h2 += (v[k] * el.semi_axes_m[k]).powi(2);
        }
        let h = h2.sqrt().max(1e-12);
        y[e] = centre.y - h;
        let d_centre = rot.matrix().transpose() * up;
        for k in 0..3 {
            dy[PER * e + k] = d_centre[k];
            dy[PER * e + 3 + k] = -(v[k] * el.semi_axes_m[k]).powi(2) / h;
        }
        // ln k does not move the lowest point
        dy[PER * e + PER - 1] = 0.0;
    }
    let mean = y.iter().sum::<f64>() / m.max(1) as f64;
    let inv = 1.0 / plane.sd_m;
    for e in 0..m {
        r[e] = (y[e] - mean) * inv;
    }
    if let Some(jac) = jac {
        for e in 0..m {
            for f in 0..m {
                let w = (if e == f { 1.0 } else { 0.0 } - 1.0 / m as f64) * inv;
                for k in 0..PER {
                    jac[e * np + PER * f + k] = w * dy[PER * f + k];
                }
            }
        }
    }
    Ok(())
}

/// Adds one residual row (Jacobian row `row`, residual `r`) to the normal
/// equations' upper triangle and J^T r: only products of its nonzero
/// entries, in column order (adding the zero ones would change nothing, so
/// the sums are those of a dense pass bit for bit). `nz_cols` is scratch.
fn add_row_to_normal_equations(
    jtj: &mut DMatrix<f64>,
    jtr: &mut DVector<f64>,
    row: &[f64],
    r: f64,
    nz_cols: &mut Vec<usize>,
) {
    nz_cols.clear();
    nz_cols.extend((0..row.len()).filter(|&i| row[i] != 0.0));
    for (n, &i) in nz_cols.iter().enumerate() {
        let a = row[i];
        jtr[i] += a * r;
        for &j in &nz_cols[n..] {
            jtj[(i, j)] += a * row[j];
        }
    }
}

/// Refines centres, semi-axes and stiffnesses of `model` against the
/// measured pressure of `frames` (poses given), ground at `ground_height_m`.
pub fn refine_contact(
    model: &mut ContactModel,
    plate: &ContactPlate,
    frames: &[RefineFrame<'_>],
    ground_height_m: f64,
    options: &RefineOptions,
) -> Result<RefineReport, ContactError> {
    refine_contact_on_plane(model, plate, frames, ground_height_m, options, None)
}

/// [`refine_contact`] with the standing-sole prior of [`SolePlane`] (its
/// residuals join the pressure's in the cost) when `plane` is given.
pub fn refine_contact_on_plane(
    model: &mut ContactModel,
    plate: &ContactPlate,
    frames: &[RefineFrame<'_>],
    ground_height_m: f64,
    options: &RefineOptions,
    plane: Option<&SolePlane<'_>>,
) -> Result<RefineReport, ContactError> {
    refine_contact_with_priors(model, plate, frames, ground_height_m, options, plane, None)
}

/// A Gaussian prior on each ellipsoid's parameters (a calibrated sole's,
/// [`crate::estimator::pipeline::calibrate`]): per ellipsoid, its centre in
/// the body (m), its ln semi-axes and its ln stiffness, each with a
/// standard deviation. Residual per parameter i: (theta_i - mean_i) / sd_i,
/// so its Jacobian row is 1 / sd_i at i (exact). A non-finite or
/// non-positive sd leaves that parameter free.
#[derive(Debug, Clone, PartialEq)]
pub struct ParameterPrior {
    /// Per ellipsoid: centre x, y, z in the body (m), ln semi-axes (3), ln k.
    pub mean: Vec<[f64; 7]>,
    /// Their standard deviations (m for the centre, ln units for the rest).
    pub sd: Vec<[f64; 7]>,
}

impl ParameterPrior {
    /// The prior centred on `model`'s parameters with the same
    /// `sd` per ellipsoid.
    pub fn around(model: &ContactModel, sd: Vec<[f64; 7]>) -> ParameterPrior {
        let t = params(model);
        let mean = (0..model.ellipsoids.len())
            .map(|e| std::array::from_fn(|k| t[PER * e + k]))
            .collect();
        ParameterPrior { mean, sd }
    }

    /// Its cost, 0.5 sum r^2, at `theta`.
    fn cost(&self, theta: &DVector<f64>) -> f64 {
        let mut c = 0.0;
        for (e, (m, s)) in self.mean.iter().zip(&self.sd).enumerate() {
            for k in 0..PER {
                if s[k].is_finite() && s[k] > 0.0 {
                    c += 0.5 * ((theta[PER * e + k] - m[k]) / s[k]).powi(2);
                }
            }
        }
        c
    }

    /// Adds its rows to the normal equations at `theta` (diagonal: one
    /// parameter a row).
    fn add(&self, theta: &DVector<f64>, jtj: &mut DMatrix<f64>, jtr: &mut DVector<f64>) {
        for (e, (m, s)) in self.mean.iter().zip(&self.sd).enumerate() {
            for k in 0..PER {
                if s[k].is_finite() && s[k] > 0.0 {
                    let i = PER * e + k;
                    let w = 1.0 / (s[k] * s[k]);
                    jtj[(i, i)] += w;
                    jtr[i] += w * (theta[i] - m[k]);
                }
            }
        }
    }
}

/// The largest finite measured pressure over the refinement frames, Pa,
/// after checking each frame's sizes, the prior's length and the plane's spread.
fn checked_reference_pressure(
    model: &ContactModel,
    plate: &ContactPlate,
    frames: &[RefineFrame<'_>],
    plane: Option<&SolePlane<'_>>,
    prior: Option<&ParameterPrior>,
) -> Result<f64, ContactError> {
    model.validate()?;
    if prior.is_some_and(|p| p.mean.len() != model.ellipsoids.len() || p.sd.len() != model.ellipsoids.len()) {
        return Err(ContactError::NonFinite { what: "parameter prior (one entry per ellipsoid expected)" });
    }
    if plane.is_some_and(|p| !(p.sd_m.is_finite() && p.sd_m > 0.0)) {
        return Err(ContactError::NonFinite { what: "sole plane spread (must be positive and finite)" });
    }
    let Some(first) = frames.first() else { return Err(ContactError::NoPressure) };
    let (n, bodies) = (plate.cell_count(), first.body_to_world.len());
    let mut p_ref: f64 = 0.0;
    for f in frames {
        super::check_pressure_frame(f.measured_pa, f.body_to_world, n, bodies, "body poses per refinement frame")?;
        p_ref = f.measured_pa.iter().filter(|v| v.is_finite()).fold(p_ref, |a, v| a.max(*v));
    }
    if !(p_ref > 0.0) {
        return Err(ContactError::NoPressure);
    }
    Ok(p_ref)
}

/// The refinement's fixed inputs: cost = 0.5 |r|^2 over the active cells of
/// every frame, + 0.5 |r_plane|^2 (the standing sole), + the parameter prior.
struct Problem<'a> {
    plate: &'a ContactPlate,
    frames: &'a [RefineFrame<'a>],
    ground_height_m: f64,
    active: Vec<usize>,
    p_ref: f64,
    plane: Option<&'a SolePlane<'a>>,
    prior: Option<&'a ParameterPrior>,
    options: &'a RefineOptions,
}

/// Residual buffers at one parameter vector.
struct Residuals {
    cells: DVector<f64>,
    plane: Vec<f64>,
}

impl Problem<'_> {
    /// The cost at `theta` (`trial` set to it), its residuals written to `out`.
    fn cost_at(&self, trial: &mut ContactModel, theta: &DVector<f64>, ws: &mut ContactWorkspace, pb: &mut PlaneBuffers, out: &mut Residuals) -> Result<f64, ContactError> {
        set(trial, theta);
        residuals(trial, self.plate, self.frames, self.ground_height_m, &self.active, self.p_ref, ws, &mut out.cells)?;
        if let Some(p) = self.plane {
            plane_terms(trial, p, pb, &mut out.plane, None)?;
        }
        let plane_cost = 0.5 * out.plane.iter().map(|v| v * v).sum::<f64>();
        Ok(0.5 * out.cells.norm_squared() + plane_cost + self.prior.map_or(0.0, |p| p.cost(theta)))
    }

    /// The Gauss-Newton normal equations J^T J, J^T r at `theta` (`trial`
    /// set to it, `at` its residuals), over the rows that are not all zero.
    #[allow(clippy::too_many_arguments)]
    fn normal_equations(
        &self,
        trial: &ContactModel,
        theta: &DVector<f64>,
        at: &mut Residuals,
        jacobian: &mut Jacobian,
        pb: &mut PlaneBuffers,
        jac_plane: &mut [f64],
        jtj: &mut DMatrix<f64>,
        jtr: &mut DVector<f64>,
        nz_cols: &mut Vec<usize>,
    ) -> Result<(), ContactError> {
        let np = theta.len();
        jacobian.fill(trial, theta, self.plate, self.frames, self.ground_height_m, self.p_ref)?;
        let (jac, nz_rows) = (&jacobian.jac, &mut jacobian.nz_rows);
        // normal equations over the rows that are not all zero (cells
        // loaded in neither the measurement nor the simulation, most of
        // the plate): the same sums, a tenth of the work
        jtj.fill(0.0);
        jtr.fill(0.0);
        // in row order, as a dense pass over all rows would add them
        nz_rows.sort_unstable();
        // a row holds the columns of the one or two ellipsoids over its cell
        for &k in nz_rows.iter() {
            add_row_to_normal_equations(jtj, jtr, &jac[k * np..(k + 1) * np], at.cells[k], nz_cols);
        }
        if let Some(p) = self.plane {
            // its Jacobian at theta (the residuals it writes again are those `at` holds)
            plane_terms(trial, p, pb, &mut at.plane, Some(jac_plane))?;
            for (e, &re) in at.plane.iter().enumerate() {
                add_row_to_normal_equations(jtj, jtr, &jac_plane[e * np..(e + 1) * np], re, nz_cols);
            }
        }
        for i in 0..np {
            for j in 0..i {
                jtj[(i, j)] = jtj[(j, i)];
            }
        }
        if let Some(p) = self.prior {
            p.add(theta, jtj, jtr);
        }
        Ok(())
    }

    /// The damped step from `theta`, limited per kind (centre, ln), projected.
    fn step(&self, theta: &DVector<f64>, jtj: &DMatrix<f64>, jtr: &DVector<f64>, lambda: f64) -> Option<DVector<f64>> {
        let np = theta.len();
        let max_diag = (0..np).map(|i| jtj[(i, i)]).fold(0.0, f64::max).max(1e-300);
        let mut a = jtj.clone();
        for i in 0..np {
            a[(i, i)] += lambda * (jtj[(i, i)] + 1e-9 * max_diag);
        }
        let mut step = a.cholesky()?.solve(&(-jtr));
        let mut scale: f64 = 1.0;
        for (i, s) in step.iter().enumerate() {
            let lim = if i % PER < 3 { self.options.max_centre_step_m } else { self.options.max_log_step };
            if s.abs() > lim {
                scale = scale.min(lim / s.abs());
            }
        }
        step *= scale;
        let mut cand = theta + &step;
        project(&mut cand, self.options);
        Some(cand)
    }

    /// RMS of the residuals over loaded cells (measured or simulated), Pa.
    fn rms_over_loaded_cells(&self, r: &DVector<f64>) -> f64 {
        let (mut ss, mut cnt) = (0.0, 0usize);
        for (f, fr) in self.frames.iter().enumerate() {
            for (j, &c) in self.active.iter().enumerate() {
                let d = r[f * self.active.len() + j] * self.p_ref;
                let m = fr.measured_pa[c];
                if d != 0.0 || (m.is_finite() && m > 0.0) {
                    ss += d * d;
                    cnt += 1;
                }
            }
        }
        (ss / cnt.max(1) as f64).sqrt()
    }
}

/// [`refine_contact_on_plane`] with a [`ParameterPrior`] too (its length
/// must match the model's ellipsoids). Levenberg-Marquardt: at most 20
/// damping increases per iteration, lambda x 0.3 after an accepted step.
pub fn refine_contact_with_priors(
    model: &mut ContactModel,
    plate: &ContactPlate,
    frames: &[RefineFrame<'_>],
    ground_height_m: f64,
    options: &RefineOptions,
    plane: Option<&SolePlane<'_>>,
    prior: Option<&ParameterPrior>,
) -> Result<RefineReport, ContactError> {
    let p_ref = checked_reference_pressure(model, plate, frames, plane, prior)?;
    let bodies = frames[0].body_to_world.len();
    let active: Vec<usize> = (0..plate.cell_count()).filter(|&c| plate.active.get(c).copied().unwrap_or(false)).collect();
    let problem = Problem { plate, frames, ground_height_m, active, p_ref, plane, prior, options };
    let (rows, m) = (problem.active.len() * frames.len(), model.ellipsoids.len());
    let np = PER * m;
    let mut ws = ContactWorkspace::new(model, plate, bodies);
    let mut theta = params(model);
    project(&mut theta, options);
    let mut trial = model.clone();
    let mut pb = PlaneBuffers::new(m);
    let mut at = Residuals { cells: DVector::zeros(rows), plane: vec![0.0; m] };
    let mut cand_r = Residuals { cells: DVector::zeros(rows), plane: vec![0.0; m] };
    let mut cost = problem.cost_at(&mut trial, &theta, &mut ws, &mut pb, &mut at)?;
    let initial_cost = cost;
    let mut jacobian = Jacobian::new(model, plate, &problem.active, frames.len(), bodies);
    let (mut jtj, mut jtr) = (DMatrix::<f64>::zeros(np, np), DVector::<f64>::zeros(np));
    let mut jac_plane = vec![0.0; m * np];
    let mut nz_cols: Vec<usize> = Vec::with_capacity(np);
    let (mut lambda, mut iterations, mut converged) = (1e-3, 0, false);
    while iterations < options.max_iterations {
        iterations += 1;
        set(&mut trial, &theta);
        problem.normal_equations(&trial, &theta, &mut at, &mut jacobian, &mut pb, &mut jac_plane, &mut jtj, &mut jtr, &mut nz_cols)?;
        let mut accepted = None;
        for _ in 0..20 {
            let Some(cand) = problem.step(&theta, &jtj, &jtr, lambda) else {
                lambda *= 10.0;
                continue;
            };
            let c_new = problem.cost_at(&mut trial, &cand, &mut ws, &mut pb, &mut cand_r)?;
            if c_new.is_finite() && c_new < cost {
                accepted = Some((cost - c_new) / cost.max(1e-300));
                theta = cand;
                std::mem::swap(&mut at, &mut cand_r);
                cost = c_new;
                lambda = (lambda * 0.3).max(1e-9);
                break;
            }
            lambda *= 10.0;
        }
        let Some(rel) = accepted else { break };
        if rel < options.cost_tolerance {
            converged = true;
            break;
        }
    }
    set(model, &theta);
    Ok(RefineReport {
        iterations,
        initial_cost,
        final_cost: cost,
        // `at` holds the residuals at theta (computed at the start and
        // swapped in with every accepted step)
        rms_error_pa: problem.rms_over_loaded_cells(&at.cells),
        converged,
        sole_plane_rms_m: plane.map(|p| p.sd_m * (at.plane.iter().map(|v| v * v).sum::<f64>() / m.max(1) as f64).sqrt()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::contact::{BodyIndex, PlatePose, Region};
    use crate::recording::PressureGrid;
    use nalgebra::{Rotation3, Translation3, UnitQuaternion};

    /// Two ellipsoids with axes tilted in their bodies, on bodies 0 and 1.
    fn two_tilted_ellipsoids() -> ContactModel {
        ContactModel {
            ellipsoids: vec![
                ContactEllipsoid {
                    region: Region::Calcaneus,
                    body: BodyIndex(0),
                    centre_in_body_m: Vector3::new(0.01, -0.03, 0.004),
                    axes_in_body: Rotation3::from_euler_angles(0.1, 0.2, -0.15),
                    semi_axes_m: Vector3::new(0.035, 0.028, 0.025),
                    stiffness_pa_per_m: 4e7,
                },
                ContactEllipsoid {
                    region: Region::Forefoot,
                    body: BodyIndex(1),
                    centre_in_body_m: Vector3::new(-0.005, -0.025, -0.006),
                    axes_in_body: Rotation3::from_euler_angles(-0.05, 0.3, 0.1),
                    semi_axes_m: Vector3::new(0.03, 0.022, 0.045),
                    stiffness_pa_per_m: 2.5e7,
                },
            ],
            damping_s_per_m: 0.0,
        }
    }

    /// The standing-sole residuals in closed form: axis-aligned
    /// ellipsoids, lowest points at 5 and 2 mm (one turned a quarter about
    /// x, so its half-height is its z semi-axis): +-1.5 mm about their
    /// mean, over sd.
    #[test]
    fn sole_plane_residuals_are_the_spread_of_the_lowest_points() {
        let mut model = two_tilted_ellipsoids();
        model.ellipsoids[0].axes_in_body = Rotation3::identity();
        model.ellipsoids[0].centre_in_body_m = Vector3::new(0.03, 0.02, -0.01);
        model.ellipsoids[0].semi_axes_m = Vector3::new(0.04, 0.015, 0.03);
        model.ellipsoids[1].axes_in_body =
            Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2);
        model.ellipsoids[1].centre_in_body_m = Vector3::new(0.1, 0.0, 0.02);
        model.ellipsoids[1].semi_axes_m = Vector3::new(0.02, 0.03, 0.008);
        let poses = [
            Isometry3::identity(),
            Isometry3::translation(0.0, 0.01, 0.0),
        ];
        let plane = SolePlane {
            body_to_world_at_neutral: &poses,
            sd_m: 0.003,
        };
        let mut r = [0.0; 2];
        let mut buf = PlaneBuffers::new(2);
        plane_terms(&model, &plane, &mut buf, &mut r, None).unwrap();
        assert!(
            (r[0] - 0.5).abs() < 1e-12 && (r[1] + 0.5).abs() < 1e-12,
            "{r:?}"
        );
        // a non-positive spread is refused
        let frames: [RefineFrame; 0] = [];
        let bad = SolePlane { sd_m: 0.0, ..plane };
        let grid = PressureGrid {
            rows: 4,
            cols: 4,
            row_pitch_m: 0.005,
            col_pitch_m: 0.005,
            first_cell: (0, 0),
            active: vec![true; 16],
        };
        let plate = ContactPlate::new(&grid, PlatePose::default()).unwrap();
        assert!(matches!(
            refine_contact_on_plane(
                &mut model,
                &plate,
                &frames,
                0.0,
                &RefineOptions::default(),
                Some(&bad)
            ),
            Err(ContactError::NonFinite { .. })
        ));
    }

    /// The standing-sole Jacobian (exact) against central differences,
    /// tilted axes on rotated bodies.
    #[test]
    fn sole_plane_jacobian_matches_finite_differences() {
        let model = two_tilted_ellipsoids();
        let poses = [
            Isometry3::from_parts(
                Translation3::new(0.02, 0.05, 0.01),
                UnitQuaternion::from_euler_angles(0.1, -0.2, 0.05),
            ),
            Isometry3::from_parts(
                Translation3::new(0.15, 0.03, -0.02),
                UnitQuaternion::from_euler_angles(-0.15, 0.1, 0.2),
            ),
        ];
        let plane = SolePlane {
            body_to_world_at_neutral: &poses,
            sd_m: 0.002,
        };
        let np = 2 * PER;
        let theta = params(&model);
        let mut trial = model.clone();
        let (mut r, mut rp, mut rm) = ([0.0; 2], [0.0; 2], [0.0; 2]);
        let mut jac = vec![0.0; 2 * np];
        let mut buf = PlaneBuffers::new(2);
        plane_terms(&trial, &plane, &mut buf, &mut r, Some(&mut jac)).unwrap();
        for i in 0..np {
            let h = 1e-6;
            let mut tp = theta.clone();
            tp[i] += h;
            set(&mut trial, &tp);
            plane_terms(&trial, &plane, &mut buf, &mut rp, None).unwrap();
            tp[i] -= 2.0 * h;
            set(&mut trial, &tp);
            plane_terms(&trial, &plane, &mut buf, &mut rm, None).unwrap();
            for e in 0..2 {
                let fd = (rp[e] - rm[e]) / (2.0 * h);
                let an = jac[e * np + i];
                assert!(
                    (an - fd).abs() <= 1e-6 * (1.0 + fd.abs()),
                    "row {e} column {i}: analytic {an} vs {fd}"
                );
            }
            // ln k does not move a lowest point; the others do
            assert_eq!(jac[i] == 0.0, i % PER == PER - 1, "column {i}");
        }
    }

    /// The refinement's Jacobian against central differences of the
    /// residuals: exact columns (centres, ln k) to 1e-6 of the column's
    /// largest entry, forward-difference columns (ln semi-axes) to 2 %.
    /// Two tilted ellipsoids on two rotated bodies, three frames.
    #[test]
    fn jacobian_matches_finite_differences() {
        let grid = PressureGrid {
            rows: 48,
            cols: 40,
            row_pitch_m: 0.005,
            col_pitch_m: 0.005,
            first_cell: (0, 0),
            active: vec![true; 48 * 40],
        };
        let plate = ContactPlate::new(&grid, PlatePose::default()).unwrap();
        let model = two_tilted_ellipsoids();
        let poses: Vec<Vec<Isometry3<f64>>> = (0..3)
            .map(|f| {
                let t = f as f64;
                vec![
                    Isometry3::from_parts(
                        Translation3::new(0.07, 0.049 - 0.002 * t, 0.1),
                        UnitQuaternion::from_euler_angles(0.05, 0.3 + 0.1 * t, -0.1),
                    ),
                    Isometry3::from_parts(
                        Translation3::new(0.16, 0.046 + 0.001 * t, 0.11),
                        UnitQuaternion::from_euler_angles(-0.1, -0.2, 0.15 * t),
                    ),
                ]
            })
            .collect();
        let measured: Vec<Vec<f64>> = (0..3)
            .map(|f| {
                (0..grid.cell_count())
                    .map(|c| 1e4 * ((c + 7 * f) % 13) as f64)
                    .collect()
            })
            .collect();
        let frames: Vec<RefineFrame> = poses
            .iter()
            .zip(&measured)
            .map(|(p, m)| RefineFrame {
                body_to_world: p,
                measured_pa: m,
            })
            .collect();
        let active: Vec<usize> = (0..plate.cell_count()).collect();
        let p_ref = 1.2e5;
        let theta = params(&model);
        let mut trial = model.clone();
        set(&mut trial, &theta);
        let mut jac = Jacobian::new(&model, &plate, &active, frames.len(), 2);
        jac.fill(&trial, &theta, &plate, &frames, 0.0, p_ref)
            .unwrap();
        // loaded somewhere in every frame
        let mut ws = ContactWorkspace::new(&model, &plate, 2);
        for p in &poses {
            evaluate(&model, &plate, p, 0.0, None, &mut ws).unwrap();
            assert!(
                ws.contact_cells().len() > 20,
                "{} cells",
                ws.contact_cells().len()
            );
        }
        let rows = active.len() * frames.len();
        let np = theta.len();
        let (mut rp, mut rm) = (DVector::zeros(rows), DVector::zeros(rows));
        for i in 0..np {
            let h = if i % PER < 3 { 1e-7 } else { 1e-6 };
            let mut tp = theta.clone();
            tp[i] += h;
            set(&mut trial, &tp);
            residuals(
                &trial, &plate, &frames, 0.0, &active, p_ref, &mut ws, &mut rp,
            )
            .unwrap();
            tp[i] -= 2.0 * h;
            set(&mut trial, &tp);
            residuals(
                &trial, &plate, &frames, 0.0, &active, p_ref, &mut ws, &mut rm,
            )
            .unwrap();
            let fd: Vec<f64> = (0..rows).map(|k| (rp[k] - rm[k]) / (2.0 * h)).collect();
            let scale = fd.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            assert!(scale > 0.0, "column {i} is zero");
            let err = (0..rows)
                .map(|k| (jac.jac[k * np + i] - fd[k]).abs())
                .fold(0.0f64, f64::max);
            let (what, tol) = match i % PER {
                0..=2 => ("centre", 1e-6),
                6 => ("ln k", 1e-6),
                _ => ("ln semi-axis", 2e-2),
            };
            assert!(
                err <= tol * scale,
                "column {i} ({what}): error {err:e} of {scale:e}"
            );
        }
    }

    /// The prior's gradient and Gauss-Newton matrix in closed form: r_i =
    /// (theta_i - mean_i) / sd_i gives J^T J = diag(1 / sd^2) and J^T r =
    /// (theta - mean) / sd^2; an infinite sd leaves the parameter free; the
    /// cost is 0.5 sum r^2 (checked against central differences of it).
    #[test]
    fn parameter_prior_terms_in_closed_form() {
        let model = two_tilted_ellipsoids();
        let mut sd = vec![[0.002, 0.002, 0.002, 0.1, 0.1, 0.1, 1.0]; 2];
        sd[1] = [f64::INFINITY; 7];
        let prior = ParameterPrior::around(&model, sd.clone());
        let mut theta = params(&model);
        theta[0] += 0.001;
        theta[4] -= 0.05;
        theta[PER] += 0.01; // ellipsoid 1 is free: no cost
        let c = prior.cost(&theta);
        let want = 0.5 * ((0.001 / 0.002f64).powi(2) + (0.05 / 0.1f64).powi(2));
        assert!((c - want).abs() < 1e-12, "{c} vs {want}");
        let np = theta.len();
        let (mut jtj, mut jtr) = (DMatrix::zeros(np, np), DVector::zeros(np));
        prior.add(&theta, &mut jtj, &mut jtr);
        for i in 0..np {
            let h = 1e-6;
            let (mut tp, mut tm) = (theta.clone(), theta.clone());
            tp[i] += h;
            tm[i] -= h;
            let grad = (prior.cost(&tp) - prior.cost(&tm)) / (2.0 * h);
            assert!((jtr[i] - grad).abs() < 1e-6 * (1.0 + grad.abs()), "gradient {i}: {} vs {grad}", jtr[i]);
            let s = sd[i / PER][i % PER];
            let want = if s.is_finite() { 1.0 / (s * s) } else { 0.0 };
            assert!((jtj[(i, i)] - want).abs() < 1e-9 * want.max(1.0), "diag {i}");
        }
        assert_eq!(jtj.iter().filter(|v| **v != 0.0).count(), PER, "only ellipsoid 0's diagonal");
    }

    /// A prior far tighter than the data holds the refinement at its mean;
    /// a wrong prior length is refused.
    #[test]
    fn a_tight_prior_holds_the_sole() {
        let grid = PressureGrid {
            rows: 48,
            cols: 40,
            row_pitch_m: 0.005,
            col_pitch_m: 0.005,
            first_cell: (0, 0),
            active: vec![true; 48 * 40],
        };
        let plate = ContactPlate::new(&grid, PlatePose::default()).unwrap();
        let model = two_tilted_ellipsoids();
        let poses = vec![
            Isometry3::from_parts(Translation3::new(0.07, 0.047, 0.1), UnitQuaternion::from_euler_angles(0.05, 0.3, -0.1)),
            Isometry3::from_parts(Translation3::new(0.16, 0.046, 0.11), UnitQuaternion::from_euler_angles(-0.1, -0.2, 0.0)),
        ];
        // a measured pressure of another sole: the data pull the model away
        let measured: Vec<f64> = (0..grid.cell_count()).map(|c| 2e4 * ((c % 7) as f64)).collect();
        let frames = [RefineFrame { body_to_world: &poses, measured_pa: &measured }];
        let prior = ParameterPrior::around(&model, vec![[1e-9; 7]; 2]);
        let mut held = model.clone();
        refine_contact_with_priors(&mut held, &plate, &frames, 0.0, &RefineOptions::default(), None, Some(&prior)).unwrap();
        let (a, b) = (params(&model), params(&held));
        let moved = (0..a.len()).map(|i| (a[i] - b[i]).abs()).fold(0.0, f64::max);
        assert!(moved < 1e-6, "moved {moved}");
        let mut free = model.clone();
        refine_contact_on_plane(&mut free, &plate, &frames, 0.0, &RefineOptions::default(), None).unwrap();
        let c = params(&free);
        let moved_free = (0..a.len()).map(|i| (a[i] - c[i]).abs()).fold(0.0, f64::max);
        assert!(moved_free > 1e-3, "without the prior the data move it ({moved_free})");
        let short = ParameterPrior::around(&model, vec![[1.0; 7]; 1]);
        let short = ParameterPrior { mean: short.mean[..1].to_vec(), sd: short.sd };
        assert!(refine_contact_with_priors(&mut model.clone(), &plate, &frames, 0.0, &RefineOptions::default(), None, Some(&short)).is_err());
    }
}
