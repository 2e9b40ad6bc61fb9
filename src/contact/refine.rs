//! Refinement of the contact ellipsoids against the measured pressure of
//! several stance frames (our addition to SCIENCE.md 4.4-4.6, where it is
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
//! p_ref the largest measured pressure over the frames. Unlike the
//! normalised pressure, the pressure in Pa fixes each region's stiffness
//! against its penetration (p = k d) and so the split between regions.
//! Orientation and ground height stay as given. Parameters: centre (m),
//! ln semi-axes and ln stiffness (so they stay positive), bounded by
//! projection onto [`RefineOptions`]' box; Levenberg-Marquardt on a
//! forward-difference Jacobian (the penetration is piecewise smooth in
//! the shape; each column evaluates only the ellipsoid whose parameter it
//! perturbs, the springs being independent). Once per trial: buffers are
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
    /// Iteration limit; default 40.
    pub max_iterations: usize,
    /// Smallest semi-axis, m; default 0.005 (a plantar fat pad is ~10-20 mm
    /// thick under load: Cavanagh PR (1999) Foot Ankle Int 20(9):582-588;
    /// half of the thinnest, so the bound is not active on a real pad).
    pub min_semi_axis_m: f64,
    /// Largest semi-axis, m; default 0.15 (more than half a foot's length).
    pub max_semi_axis_m: f64,
    /// Stiffness box, Pa/m; default 1e6..1e9 (SCIENCE.md 4.6's 1e7-1e8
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
            max_iterations: 40,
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

/// Refines centres, semi-axes and stiffnesses of `model` against the
/// measured pressure of `frames` (poses given), ground at `ground_height_m`.
pub fn refine_contact(
    model: &mut ContactModel,
    plate: &ContactPlate,
    frames: &[RefineFrame<'_>],
    ground_height_m: f64,
    options: &RefineOptions,
) -> Result<RefineReport, ContactError> {
    model.validate()?;
    let n = plate.cell_count();
    let Some(first) = frames.first() else {
        return Err(ContactError::NoPressure);
    };
    let bodies = first.body_to_world.len();
    let mut p_ref: f64 = 0.0;
    for f in frames {
        super::check_pressure_frame(f.measured_pa, f.body_to_world, n, bodies, "body poses per refinement frame")?;
        for v in f.measured_pa {
            if v.is_finite() {
                p_ref = p_ref.max(*v);
            }
        }
    }
    if !(p_ref > 0.0) {
        return Err(ContactError::NoPressure);
    }
    let active: Vec<usize> = (0..n)
        .filter(|&c| plate.active.get(c).copied().unwrap_or(false))
        .collect();
    let rows = active.len() * frames.len();
    let np = PER * model.ellipsoids.len();
    let mut ws = ContactWorkspace::new(model, plate, bodies);
    let mut theta = params(model);
    project(&mut theta, options);
    let mut trial = model.clone();
    set(&mut trial, &theta);
    let mut r = DVector::<f64>::zeros(rows);
    let mut r_pert = DVector::<f64>::zeros(rows);
    residuals(
        &trial, plate, frames, ground_height_m, &active, p_ref, &mut ws, &mut r,
    )?;
    let mut cost = 0.5 * r.norm_squared();
    let initial_cost = cost;
    let mut jac = DMatrix::<f64>::zeros(rows, np);
    // Per ellipsoid, a one-ellipsoid model and workspace for the Jacobian;
    // per frame, the (cell, pressure) pairs of the ellipsoid at theta.
    let na = active.len();
    let mut active_index = vec![None; n];
    for (j, &c) in active.iter().enumerate() {
        active_index[c] = Some(j);
    }
    let mut singles: Vec<ContactModel> = model
        .ellipsoids
        .iter()
        .map(|e| ContactModel {
            ellipsoids: vec![e.clone()],
            damping_s_per_m: model.damping_s_per_m,
        })
        .collect();
    let mut single_ws: Vec<ContactWorkspace> = singles
        .iter()
        .map(|m| ContactWorkspace::new(m, plate, bodies))
        .collect();
    let mut base_pa: Vec<Vec<(usize, f64)>> = vec![Vec::with_capacity(na); frames.len()];
    // in_base[c] == stamp: cell c is in the base list of the current pass.
    let mut in_base = vec![0usize; n];
    let mut stamp = 0usize;
    let mut tp = theta.clone();
    let mut jtj = DMatrix::<f64>::zeros(np, np);
    let mut jtr = DVector::<f64>::zeros(np);
    let mut lambda = 1e-3;
    let mut iterations = 0;
    let mut converged = false;
    while iterations < options.max_iterations {
        iterations += 1;
        // Forward-difference Jacobian, one ellipsoid at a time: the
        // foundation's springs are independent, so a parameter of
        // ellipsoid e changes only e's pressures, p_sim = sum_e p_e, and
        // column i is (p_e(theta + h) - p_e(theta)) / (h p_ref) on the
        // cells e touches (zero elsewhere): one ellipsoid evaluated per
        // column instead of all of them.
        jac.fill(0.0);
        set(&mut trial, &theta);
        for e in 0..trial.ellipsoids.len() {
            let (single, single_ws) = (&mut singles[e], &mut single_ws[e]);
            single.ellipsoids[0] = trial.ellipsoids[e].clone();
            for (f, fr) in frames.iter().enumerate() {
                evaluate(single, plate, fr.body_to_world, ground_height_m, None, single_ws)?;
                let base = &mut base_pa[f];
                base.clear();
                base.extend(
                    single_ws
                        .contact_cells()
                        .iter()
                        .map(|&c| (c, single_ws.pressure_pa()[c])),
                );
            }
            for k in 0..PER {
                let i = PER * e + k;
                let h = if k < 3 { 1e-5 } else { 1e-4 };
                tp.copy_from(&theta);
                tp[i] += h;
                set_one(&mut single.ellipsoids[0], &tp.as_slice()[PER * e..PER * (e + 1)]);
                for (f, fr) in frames.iter().enumerate() {
                    evaluate(single, plate, fr.body_to_world, ground_height_m, None, single_ws)?;
                    let p = single_ws.pressure_pa();
                    let mut col = jac.column_mut(i);
                    stamp += 1;
                    for &(c, pb) in &base_pa[f] {
                        in_base[c] = stamp;
                        if let Some(j) = active_index[c] {
                            col[f * na + j] = (p[c] - pb) / (h * p_ref);
                        }
                    }
                    // Cells touched only when perturbed (zero at theta).
                    for &c in single_ws.contact_cells() {
                        if in_base[c] != stamp {
                            if let Some(j) = active_index[c] {
                                col[f * na + j] = p[c] / (h * p_ref);
                            }
                        }
                    }
                }
            }
        }
        // normal equations over the rows that are not all zero (cells
        // loaded in neither the measurement nor the simulation, most of
        // the plate): the same sums, a tenth of the work
        jtj.fill(0.0);
        jtr.fill(0.0);
        for k in 0..rows {
            if r[k] == 0.0 && (0..np).all(|i| jac[(k, i)] == 0.0) {
                continue;
            }
            for i in 0..np {
                let a = jac[(k, i)];
                if a == 0.0 {
                    continue;
                }
                jtr[i] += a * r[k];
                for j in i..np {
                    jtj[(i, j)] += a * jac[(k, j)];
                }
            }
        }
        for i in 0..np {
            for j in 0..i {
                jtj[(i, j)] = jtj[(j, i)];
            }
        }
        let max_diag = (0..np).map(|i| jtj[(i, i)]).fold(0.0, f64::max).max(1e-300);
        let mut accepted = false;
        let mut rel = f64::INFINITY;
        for _ in 0..20 {
            let mut a = jtj.clone();
            for i in 0..np {
                a[(i, i)] += lambda * (jtj[(i, i)] + 1e-9 * max_diag);
            }
            let Some(chol) = a.cholesky() else {
                lambda *= 10.0;
                continue;
            };
            let mut step = chol.solve(&(-&jtr));
            // per-kind step limits
            let mut scale: f64 = 1.0;
            for (i, s) in step.iter().enumerate() {
                let lim = if i % PER < 3 {
                    options.max_centre_step_m
                } else {
                    options.max_log_step
                };
                if s.abs() > lim {
                    scale = scale.min(lim / s.abs());
                }
            }
            step *= scale;
            let mut cand = &theta + &step;
            project(&mut cand, options);
            set(&mut trial, &cand);
            residuals(
                &trial, plate, frames, ground_height_m, &active, p_ref, &mut ws, &mut r_pert,
            )?;
            let c_new = 0.5 * r_pert.norm_squared();
            if c_new.is_finite() && c_new < cost {
                rel = (cost - c_new) / cost.max(1e-300);
                theta = cand;
                std::mem::swap(&mut r, &mut r_pert);
                cost = c_new;
                lambda = (lambda * 0.3).max(1e-9);
                accepted = true;
                break;
            }
            lambda *= 10.0;
        }
        if !accepted {
            break;
        }
        if rel < options.cost_tolerance {
            converged = true;
            break;
        }
    }
    set(model, &theta);
    // RMS over loaded cells, Pa
    set(&mut trial, &theta);
    residuals(
        &trial, plate, frames, ground_height_m, &active, p_ref, &mut ws, &mut r_pert,
    )?;
    let (mut ss, mut cnt) = (0.0, 0usize);
    for (f, fr) in frames.iter().enumerate() {
        for (j, &c) in active.iter().enumerate() {
            let d = r_pert[f * active.len() + j] * p_ref;
            let m = fr.measured_pa[c];
            if d != 0.0 || (m.is_finite() && m > 0.0) {
                ss += d * d;
                cnt += 1;
            }
        }
    }
    Ok(RefineReport {
        iterations,
        initial_cost,
        final_cost: cost,
        rms_error_pa: (ss / cnt.max(1) as f64).sqrt(),
        converged,
    })
}
