//! Placement of the ellipsoids on their bodies (thesis appendix A.1,
//! docs/method.md 4.5): for given body poses, the ellipsoid centres (body
//! frames) and the ground height that make the simulated normalised
//! pressure match the measured one at one frame (50 % stance).
//!
//! Cost (half the sum of squares):
//! - one residual per active cell, p^_i / max p^ - p_i / max p (5.4); the
//!   derivative of max p is that of the cell attaining it (docs/method.md 8,
//!   "The max normaliser");
//! - one residual per ellipsoid that does not touch the ground,
//!   (lowest point height - ground height) / `gap_scale_m`, which pulls it
//!   into contact (the pressure residual has no gradient there: docs/method.md
//!   5, "use the unnormalised penetration deficit"). It is zero once the
//!   ellipsoid touches, so it does not bias the optimum.
//!
//! Solver: Levenberg-Marquardt (Gauss-Newton with Marquardt's diagonal
//! damping) on the exact gradients of [`super::foundation::evaluate`], each
//! step limited to `max_step_m` per parameter because the penetration is
//! only piecewise smooth. The damping is lambda max(diag J^T J) I, not
//! Marquardt's diag(J^T J): all parameters are lengths (m), and a
//! parameter that only a gap residual sees (a lifted ellipsoid's
//! horizontal position) would otherwise get a huge, meaningless step.
//! Orientation and shape stay as fitted; only the
//! centres move. The joint pose + placement solve is the estimator's.

use nalgebra::{DMatrix, DVector, Isometry3, Vector3};

use super::foundation::{evaluate, nearest_gap, ContactModel, ContactWorkspace};
use super::plate::ContactPlate;
use super::ContactError;

/// Options of the placement solve.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PlacementOptions {
    /// Iteration limit; default 200.
    pub max_iterations: usize,
    /// Largest change of any parameter per step, m; default 0.002 (below a
    /// sensor pitch, so a step cannot jump over the contact patch).
    pub max_step_m: f64,
    /// Converged when no parameter changes by more than this, m; default 1e-8.
    pub step_tolerance_m: f64,
    /// Converged when an accepted step lowers the cost by less than this
    /// fraction; default 1e-12.
    pub cost_tolerance: f64,
    /// Length that makes a gap residual comparable to a cell residual, m;
    /// default 0.01.
    pub gap_scale_m: f64,
    /// Depth the gap residual aims below touching, m; default 5e-4 (a
    /// tenth of the thinnest plate pitch: deep enough to press a cell).
    pub contact_margin_m: f64,
    /// Also move the ground height (see the gauge note); default false.
    pub fit_ground_height: bool,
}

impl Default for PlacementOptions {
    fn default() -> Self {
        PlacementOptions {
            max_iterations: 200,
            max_step_m: 0.002,
            step_tolerance_m: 1e-8,
            cost_tolerance: 1e-12,
            gap_scale_m: 0.01,
            contact_margin_m: 5e-4,
            fit_ground_height: false,
        }
    }
}

/// Result of the placement solve (the model's centres are updated in place).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PlacementReport {
    /// Iterations run.
    pub iterations: usize,
    /// Cost at the start.
    pub initial_cost: f64,
    /// Cost at the end.
    pub final_cost: f64,
    /// Whether a tolerance was met (else the iteration limit stopped it).
    pub converged: bool,
    /// Fitted ground height, m (along lab up, from the plate surface).
    pub ground_height_m: f64,
}

struct Problem<'a> {
    plate: &'a ContactPlate,
    /// Per frame: body poses and the measured pressure over its maximum.
    frames: Vec<(&'a [Isometry3<f64>], Vec<f64>)>,
    gap_scale: f64,
    margin: f64,
    fit_ground: bool,
}

impl Problem<'_> {
    fn params(model: &ContactModel, h: f64) -> DVector<f64> {
        let m = model.ellipsoids.len();
        DVector::from_fn(3 * m + 1, |i, _| {
            if i == 3 * m {
                h
            } else {
                model.ellipsoids[i / 3].centre_in_body_m[i % 3]
            }
        })
    }

    fn set(model: &mut ContactModel, theta: &DVector<f64>) -> f64 {
        let m = model.ellipsoids.len();
        for (e, el) in model.ellipsoids.iter_mut().enumerate() {
            el.centre_in_body_m = Vector3::new(theta[3 * e], theta[3 * e + 1], theta[3 * e + 2]);
        }
        theta[3 * m]
    }

    /// Cost, and with `normal` the normal equations J^T J, J^T r, summed
    /// over the frames. An ellipsoid that touches the ground in none of the
    /// frames gets one gap residual, at the frame where it is closest.
    fn eval(
        &self,
        model: &ContactModel,
        h: f64,
        ws: &mut ContactWorkspace,
        mut normal: Option<(&mut DMatrix<f64>, &mut DVector<f64>)>,
    ) -> Result<f64, ContactError> {
        let np = 3 * model.ellipsoids.len() + 1;
        let m = model.ellipsoids.len();
        if let Some((jtj, jtr)) = normal.as_mut() {
            jtj.fill(0.0);
            jtr.fill(0.0);
        }
        let mut cost = 0.0;
        let mut touches = vec![false; m];
        // per ellipsoid: the smallest gap over the frames (height, d/dc, frame)
        let mut gaps: Vec<Option<(f64, [f64; 6], usize)>> = vec![None; m];
        for (fi, (poses, measured_norm)) in self.frames.iter().enumerate() {
            evaluate(model, self.plate, poses, h, None, ws)?;
            let p = ws.pressure_pa();
            let (mut imax, mut pmax) = (usize::MAX, 0.0);
            for &c in ws.contact_cells() {
                if p[c] > pmax {
                    pmax = p[c];
                    imax = c;
                }
            }
            for (c, &mv) in measured_norm.iter().enumerate() {
                if !self.plate.active.get(c).copied().unwrap_or(false) {
                    continue;
                }
                let s = if pmax > 0.0 { p[c] / pmax } else { 0.0 };
                cost += 0.5 * (mv - s).powi(2);
            }
            for (e, we) in ws.world_ellipsoids().iter().enumerate() {
                if ws.penetration_volume_m3()[e] != 0.0 {
                    touches[e] = true;
                    continue;
                }
                if let Some((height, dy_dc)) = nearest_gap(we, self.plate, h) {
                    if gaps[e].is_none_or(|(g, _, _)| height < g) {
                        gaps[e] = Some((height, dy_dc, fi));
                    }
                }
            }
            let Some((jtj, jtr)) = normal.as_mut() else {
                continue;
            };
            // gradient rows of each contact cell's pressure wrt the parameters
            let cells = ws.contact_cells();
            let mut row_of = vec![usize::MAX; p.len()];
            for (r, &c) in cells.iter().enumerate() {
                row_of[c] = r;
            }
            let mut grad = DMatrix::<f64>::zeros(cells.len(), np);
            for smp in ws.samples() {
                let r = row_of[smp.cell];
                let rot = poses[smp.body.0].rotation;
                // a centre shift in the body frame moves the ellipsoid like
                // the body's linear velocity: dp/dc_body = R^T dp/dv
                let dv = Vector3::new(
                    smp.d_pressure_d_twist[3],
                    smp.d_pressure_d_twist[4],
                    smp.d_pressure_d_twist[5],
                );
                let dc = rot.inverse_transform_vector(&dv);
                for i in 0..3 {
                    grad[(r, 3 * smp.ellipsoid + i)] += dc[i];
                }
                grad[(r, np - 1)] += smp.d_pressure_d_ground;
            }
            if pmax > 0.0 && imax != usize::MAX {
                let gm = grad.row(row_of[imax]).clone_owned();
                let mut j = DVector::<f64>::zeros(np);
                for (r, &c) in cells.iter().enumerate() {
                    let resid = measured_norm[c] - p[c] / pmax;
                    for i in 0..np {
                        j[i] = -(grad[(r, i)] / pmax - p[c] * gm[i] / (pmax * pmax));
                    }
                    **jtj += &j * j.transpose();
                    **jtr += &j * resid;
                }
            }
        }
        for (e, g) in gaps.iter().enumerate() {
            let Some((height, dy_dc, fi)) = *g else {
                continue;
            };
            if touches[e] {
                continue;
            }
            let gap = height + self.margin;
            cost += 0.5 * (gap / self.gap_scale).powi(2);
            let Some((jtj, jtr)) = normal.as_mut() else {
                continue;
            };
            let mut j = DVector::<f64>::zeros(np);
            let e_body = model.ellipsoids[e].body.0;
            let dy_dc = Vector3::new(dy_dc[3], dy_dc[4], dy_dc[5]);
            let d_body = self.frames[fi].0[e_body]
                .rotation
                .inverse_transform_vector(&dy_dc);
            for i in 0..3 {
                j[3 * e + i] = d_body[i] / self.gap_scale;
            }
            j[np - 1] = -1.0 / self.gap_scale;
            **jtj += &j * j.transpose();
            **jtr += &j * (gap / self.gap_scale);
        }
        if let Some((jtj, jtr)) = normal {
            if !self.fit_ground {
                // hold the ground: its row and column of the normal
                // equations become the identity, so the step leaves it
                // unchanged
                for i in 0..np {
                    jtj[(np - 1, i)] = 0.0;
                    jtj[(i, np - 1)] = 0.0;
                }
                jtj[(np - 1, np - 1)] = 1.0;
                jtr[np - 1] = 0.0;
            }
        }
        Ok(cost)
    }
}

/// Optimises the centres (in body frames) of `model`'s ellipsoids and the
/// ground height so the simulated pressure, normalised by its maximum,
/// matches `measured_pa` (one frame, Pa, row-major) normalised by its
/// maximum. `body_to_world` are the body poses of that frame;
/// `ground_height_m` is the start and receives the result.
pub fn place_ellipsoids(
    model: &mut ContactModel,
    plate: &ContactPlate,
    body_to_world: &[Isometry3<f64>],
    measured_pa: &[f64],
    ground_height_m: &mut f64,
    options: &PlacementOptions,
) -> Result<PlacementReport, ContactError> {
    place_ellipsoids_on_frames(
        model,
        plate,
        &[PlacementFrame {
            body_to_world,
            measured_pa,
        }],
        ground_height_m,
        options,
    )
}

/// One frame of [`place_ellipsoids_on_frames`].
#[derive(Debug, Clone, Copy)]
pub struct PlacementFrame<'a> {
    /// Body poses of the frame, model body order.
    pub body_to_world: &'a [Isometry3<f64>],
    /// Measured pressure, Pa, row-major.
    pub measured_pa: &'a [f64],
}

/// [`place_ellipsoids`] on several frames at once: the cost is the sum of
/// the frames' costs (each frame's pressure normalised by its own
/// maximum), so a region that carries load in only part of the stance
/// (the heel early, the forefoot late) is placed where it does. Our
/// extension of appendix A.1 (one frame, 50 % stance), where docs/method.md
/// 4.5 is silent on the number of frames: at 50 % stance the heel carries
/// little load and its place is poorly determined.
pub fn place_ellipsoids_on_frames(
    model: &mut ContactModel,
    plate: &ContactPlate,
    frames: &[PlacementFrame<'_>],
    ground_height_m: &mut f64,
    options: &PlacementOptions,
) -> Result<PlacementReport, ContactError> {
    model.validate()?;
    let n = plate.cell_count();
    let Some(first) = frames.first() else {
        return Err(ContactError::NoPressure);
    };
    let bodies = first.body_to_world.len();
    let mut normed = Vec::with_capacity(frames.len());
    for f in frames {
        super::check_pressure_frame(
            f.measured_pa,
            f.body_to_world,
            n,
            bodies,
            "body poses per placement frame",
        )?;
        let mmax = f
            .measured_pa
            .iter()
            .cloned()
            .filter(|v| v.is_finite())
            .fold(0.0, f64::max);
        if !(mmax > 0.0) {
            return Err(ContactError::NoPressure);
        }
        let measured_norm: Vec<f64> = f
            .measured_pa
            .iter()
            .map(|v| {
                if v.is_finite() && *v > 0.0 {
                    v / mmax
                } else {
                    0.0
                }
            })
            .collect();
        normed.push((f.body_to_world, measured_norm));
    }
    let problem = Problem {
        plate,
        frames: normed,
        gap_scale: options.gap_scale_m,
        margin: options.contact_margin_m,
        fit_ground: options.fit_ground_height,
    };
    let mut ws = ContactWorkspace::new(model, plate, bodies);
    let np = 3 * model.ellipsoids.len() + 1;
    let mut theta = Problem::params(model, *ground_height_m);
    let mut jtj = DMatrix::<f64>::zeros(np, np);
    let mut jtr = DVector::<f64>::zeros(np);
    let mut h = Problem::set(model, &theta);
    let mut cost = problem.eval(model, h, &mut ws, Some((&mut jtj, &mut jtr)))?;
    let initial_cost = cost;
    let mut lambda = 1e-3;
    let mut converged = false;
    let mut iterations = 0;
    let mut trial = model.clone();
    while iterations < options.max_iterations {
        iterations += 1;
        let max_diag = (0..np).map(|i| jtj[(i, i)]).fold(0.0, f64::max).max(1e-300);
        let mut accepted = false;
        let mut small_step = false;
        for _ in 0..30 {
            let mut a = jtj.clone();
            for i in 0..np {
                a[(i, i)] += lambda * max_diag;
            }
            let Some(chol) = a.cholesky() else {
                lambda *= 10.0;
                continue;
            };
            let mut step = chol.solve(&(-&jtr));
            let big = step.amax();
            if big > options.max_step_m {
                step *= options.max_step_m / big;
            }
            if step.amax() < options.step_tolerance_m {
                small_step = true;
                break;
            }
            let cand = &theta + &step;
            let h_c = Problem::set(&mut trial, &cand);
            let c_new = problem.eval(&trial, h_c, &mut ws, None)?;
            if c_new < cost {
                let rel = (cost - c_new) / cost.max(1e-300);
                theta = cand;
                h = Problem::set(model, &theta);
                cost = problem.eval(model, h, &mut ws, Some((&mut jtj, &mut jtr)))?;
                lambda = (lambda * 0.3).max(1e-12);
                accepted = true;
                if rel < options.cost_tolerance {
                    small_step = true;
                }
                break;
            }
            lambda *= 10.0;
        }
        if small_step || !accepted {
            converged = small_step || cost == 0.0;
            break;
        }
    }
    *ground_height_m = h;
    Ok(PlacementReport {
        iterations,
        initial_cost,
        final_cost: cost,
        converged,
        ground_height_m: h,
    })
}
