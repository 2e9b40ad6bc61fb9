//! One frame of the estimator: a bounded Levenberg-Marquardt solve of the
//! residual form of docs/method.md 8.
//!
//! Residuals (their squares sum to the cost f = w_P f_pp + w_M f_M + w_F
//! f_F + w_K f_K):
//! - per active plate cell, sqrt(w_P) (p^_i / max p^ - p_i / max p)
//!   (5.4); the derivative of max p is that of the cell attaining it. Frames
//!   without measured pressure skip the term. Where the measured pressure is
//!   not zero but the simulated is zero everywhere (0/0), each ellipsoid
//!   with a footprint over the plate gives instead the unnormalised
//!   deficit sqrt(w_P) (gap + margin) / gap_scale (the height of its sole
//!   above the nearest cell, [`crate::contact::foundation::nearest_gap`]),
//!   which pulls the foot into contact;
//! - per tracked marker present in the frame, sqrt(w_M s_M) (M^ - M(q)),
//!   three components (5.5); s_M in 1/m^2;
//! - sqrt(w_F) (F^ - F(q)) / F_scale for the vertical force (6.7), F_scale
//!   in N making it dimensionless like the pressure term;
//! - per foot coordinate (those that do not move the root body), sqrt(w_K)
//!   q_j / ROM_j (6.8), ROM_j the coordinate's range of motion in walking
//!   where the model gives one, else upper - lower bound
//!   ([`crate::model::Model::prior_ranges`]).
//!
//! Jacobians are exact: markers from the model's marker Jacobian, pressure
//! and force from [`crate::contact::pressure_jacobian`].
//!
//! Bounds: projected LM. Each step solves (J^T J + lambda diag(J^T J)) d =
//! -J^T r over the free coordinates (a coordinate at a bound whose descent
//! direction points out of the box is held for that step), then projects
//! q + d onto the box. Never clamped after the solve: the solve itself stays
//! inside.

use nalgebra::Vector3;

use super::marker_sets::{MarkerSet, Weights};
use super::EstimatorError;
use crate::linalg::Cholesky;
use crate::contact::foundation::nearest_gap;
use crate::contact::{
    evaluate, pressure_jacobian, ContactModel, ContactPlate, ContactWorkspace,
    PressureJacobianWorkspace,
};
use crate::model::{BodyId, CoordId, KinematicsWorkspace, MarkerId, Model};

/// Solver options.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SolverOptions {
    /// Iteration limit per frame; default 100.
    pub max_iterations: usize,
    /// Converged when an accepted step lowers the cost by less than this
    /// fraction; default 1e-12.
    pub cost_tolerance: f64,
    /// Converged when no coordinate moves by more than this (rad or m);
    /// default 1e-10.
    pub step_tolerance: f64,
    /// Converged when the cost is below this (absolute); default 1e-24.
    pub cost_floor: f64,
    /// Initial LM damping; default 1e-3.
    pub initial_damping: f64,
    /// Deficit residual: aim this far below touching, m; default 5e-4.
    pub contact_margin_m: f64,
    /// Deficit residual length scale, m; default 0.01.
    pub gap_scale_m: f64,
}

impl Default for SolverOptions {
    fn default() -> Self {
        SolverOptions {
            max_iterations: 100,
            cost_tolerance: 1e-12,
            step_tolerance: 1e-10,
            cost_floor: 1e-24,
            initial_damping: 1e-3,
            contact_margin_m: 5e-4,
            gap_scale_m: 0.01,
        }
    }
}

/// Default marker scale s_M, 1/m^2: a 1 cm marker error weighs like a
/// unit normalised-pressure error on one cell. docs/method.md 8 suggests the
/// ratio of the two terms at the first frame; [`auto_marker_scale`] gives
/// that, this is the fallback when either term is zero there.
pub const DEFAULT_MARKER_SCALE_PER_M2: f64 = 1e4;

/// The estimator for one trial: model, contact model, plate, weights.
#[derive(Debug, Clone)]
pub struct Estimator<'a> {
    /// The foot model.
    pub model: &'a Model,
    /// The trial's contact model.
    pub contact: &'a ContactModel,
    /// The plate cells in the lab.
    pub plate: &'a ContactPlate,
    /// Ground height above the plate surface, m (from placement).
    pub ground_height_m: f64,
    /// The marker set.
    pub marker_set: MarkerSet,
    /// Term weights.
    pub weights: Weights,
    /// s_M, 1/m^2.
    pub marker_scale_per_m2: f64,
    /// F_scale, N (e.g. the stance's peak measured force).
    pub force_scale_n: f64,
    /// Solver options.
    pub options: SolverOptions,
    tracked: Vec<MarkerId>,
    prior_coord: Vec<bool>,
    /// The prior's centre per coordinate (f_K = sum ((q - centre) / ROM)^2);
    /// None: the model's neutral (zero), thesis (6.8).
    prior_centre: Option<Vec<f64>>,
    rom: Vec<f64>,
    lower: Vec<f64>,
    upper: Vec<f64>,
}

/// One frame's measurements.
#[derive(Debug, Clone, Copy)]
pub struct FrameObservation<'o> {
    /// Measured pressure per plate cell, Pa (None: no pressure this frame).
    pub pressure_pa: Option<&'o [f64]>,
    /// Measured position per model marker (in `Model::markers` order), lab, m;
    /// None where the marker is missing.
    pub markers_m: &'o [Option<Vector3<f64>>],
    /// Measured vertical force, N (None: no force term).
    pub vertical_force_n: Option<f64>,
}

/// One frame's result.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FrameEstimate {
    /// Coordinates, rad / m, model order.
    pub q: Vec<f64>,
    /// Whether a tolerance was met (else the iteration limit or a failed
    /// damping search stopped it): a frame that does not converge is
    /// flagged, not hidden.
    pub converged: bool,
    /// Iterations run.
    pub iterations: usize,
    /// Total weighted cost f.
    pub cost: f64,
    /// f_pp: sum over cells of the squared normalised pressure difference.
    pub f_pp: f64,
    /// f_M: s_M times the sum of squared tracked-marker distances.
    pub f_m: f64,
    /// f_F: squared force error over F_scale^2.
    pub f_f: f64,
    /// f_K: sum of (q / ROM)^2 over the foot coordinates.
    pub f_k: f64,
    /// Distance of every measured marker (tracked or not) from the model's,
    /// m, model marker order; None where missing in the frame.
    pub marker_distance_m: Vec<Option<f64>>,
}

/// Preallocated buffers of [`Estimator::solve_frame`].
#[derive(Debug, Clone)]
pub struct EstimatorWorkspace {
    kin: KinematicsWorkspace,
    contact: ContactWorkspace,
    jac: PressureJacobianWorkspace,
    measured_norm: Vec<f64>,
    jtj: Vec<f64>,
    jtr: Vec<f64>,
    jtj_spare: Vec<f64>,
    jtr_spare: Vec<f64>,
    /// The damped normal equations' factorisation (crate::linalg).
    normal: Cholesky,
    step: Vec<f64>,
    q: Vec<f64>,
    trial: Vec<f64>,
    row: Vec<f64>,
    hold: Vec<bool>,
}

/// Cost parts at one q.
#[derive(Debug, Clone, Copy, Default)]
struct Parts {
    total: f64,
    f_pp: f64,
    f_m: f64,
    f_f: f64,
    f_k: f64,
}

impl<'a> Estimator<'a> {
    /// Sets up the estimator; fails if a tracked marker is not in the model.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        model: &'a Model,
        contact: &'a ContactModel,
        plate: &'a ContactPlate,
        ground_height_m: f64,
        marker_set: MarkerSet,
        weights: Weights,
        marker_scale_per_m2: f64,
        force_scale_n: f64,
    ) -> Result<Self, EstimatorError> {
        let mut tracked = Vec::new();
        for name in marker_set.tracked_markers() {
            let id = model
                .marker_id(name)
                .ok_or_else(|| EstimatorError::MarkerNotInModel {
                    name: name.to_string(),
                })?;
            tracked.push(id);
        }
        let n = model.coordinate_count();
        let lower = model.lower_bounds();
        let upper = model.upper_bounds();
        let rom = model
            .prior_ranges()
            .into_iter()
            .map(|r| r.max(1e-12))
            .collect();
        let root = BodyId(0);
        let prior_coord = (0..n)
            .map(|j| !model.coordinate_moves_body(CoordId(j), root))
            .collect();
        if !(marker_scale_per_m2.is_finite()
            && marker_scale_per_m2 > 0.0
            && force_scale_n.is_finite()
            && force_scale_n > 0.0)
        {
            return Err(EstimatorError::InvalidSetting {
                what: "marker scale and force scale must be positive",
            });
        }
        Ok(Estimator {
            model,
            contact,
            plate,
            ground_height_m,
            marker_set,
            weights,
            marker_scale_per_m2,
            force_scale_n,
            options: SolverOptions::default(),
            tracked,
            prior_coord,
            prior_centre: None,
            rom,
            lower,
            upper,
        })
    }

    /// Centres the prior on `q` (model order; e.g. a calibrated patient's
    /// standing pose: its joints' neutral is not the model's), instead of
    /// the model's neutral. A wrong length is refused.
    pub fn with_prior_centre(mut self, q: &[f64]) -> Result<Self, EstimatorError> {
        let n = self.model.coordinate_count();
        if q.len() != n || !q.iter().all(|v| v.is_finite()) {
            return Err(EstimatorError::LengthMismatch { what: "prior centre", expected: n, got: q.len() });
        }
        self.prior_centre = Some(q.to_vec());
        Ok(self)
    }

    /// The prior's centre, if not the model's neutral.
    pub fn prior_centre(&self) -> Option<&[f64]> {
        self.prior_centre.as_deref()
    }

    /// Model markers tracked by the set.
    pub fn tracked_markers(&self) -> &[MarkerId] {
        &self.tracked
    }

    /// Lower and upper coordinate bounds.
    pub fn bounds(&self) -> (&[f64], &[f64]) {
        (&self.lower, &self.upper)
    }

    /// Buffers for this estimator.
    pub fn workspace(&self) -> EstimatorWorkspace {
        let n = self.model.coordinate_count();
        EstimatorWorkspace {
            kin: KinematicsWorkspace::new(self.model),
            contact: ContactWorkspace::new(self.contact, self.plate, self.model.bodies().len()),
            jac: PressureJacobianWorkspace::new(self.model, self.contact, self.plate),
            measured_norm: vec![0.0; self.plate.cell_count()],
            jtj: vec![0.0; n * n],
            jtr: vec![0.0; n],
            jtj_spare: vec![0.0; n * n],
            jtr_spare: vec![0.0; n],
            normal: Cholesky::new(n),
            step: vec![0.0; n],
            q: vec![0.0; n],
            trial: vec![0.0; n],
            row: vec![0.0; n],
            hold: vec![false; n],
        }
    }

    /// Solves one frame from `q_start` (projected onto the bounds), with
    /// `weights` for this frame (e.g. a stronger prior at the first frame)
    /// and `fixed` coordinates held at their start value (empty: none).
    pub fn solve_frame(
        &self,
        obs: &FrameObservation<'_>,
        q_start: &[f64],
        weights: &Weights,
        fixed: &[bool],
        ws: &mut EstimatorWorkspace,
    ) -> Result<FrameEstimate, EstimatorError> {
        let n = self.model.coordinate_count();
        let has_pressure = self.check_and_normalise(obs, q_start, ws)?;
        let use_pressure = has_pressure && weights.pressure > 0.0;
        let force = obs
            .vertical_force_n
            .filter(|f| f.is_finite() && weights.force > 0.0);
        for (j, q) in ws.q.iter_mut().enumerate() {
            *q = q_start[j].clamp(self.lower[j], self.upper[j]);
        }
        let mut lambda = self.options.initial_damping;
        let mut parts = self.cost(obs, weights, use_pressure, force, true, ws)?;
        let mut converged = parts.total <= self.options.cost_floor;
        let mut iterations = 0;
        while !converged && iterations < self.options.max_iterations {
            iterations += 1;
            // hold fixed coordinates and those pushing out of the box
            for j in 0..n {
                let g = ws.jtr[j];
                let at_low = ws.q[j] <= self.lower[j] && g > 0.0;
                let at_high = ws.q[j] >= self.upper[j] && g < 0.0;
                ws.hold[j] = fixed.get(j).copied().unwrap_or(false) || at_low || at_high;
            }
            let mut accepted = false;
            let mut done = false;
            for _ in 0..40 {
                // J^T J is symmetric: its row-major array is the
                // column-major one the factorisation takes.
                let a = ws.normal.matrix_mut(n);
                for i in 0..n {
                    for j in 0..n {
                        a[i * n + j] = if ws.hold[i] || ws.hold[j] {
                            0.0
                        } else {
                            ws.jtj[i * n + j]
                        };
                    }
                    let d = ws.jtj[i * n + i];
                    a[i * n + i] = if ws.hold[i] {
                        1.0
                    } else {
                        d + lambda * d.max(1e-12)
                    };
                    ws.step[i] = if ws.hold[i] { 0.0 } else { -ws.jtr[i] };
                }
                if ws.normal.factor().is_err() {
                    lambda *= 10.0;
                    continue;
                }
                ws.normal.solve_in_place(&mut ws.step);
                let mut biggest: f64 = 0.0;
                for j in 0..n {
                    ws.trial[j] = (ws.q[j] + ws.step[j]).clamp(self.lower[j], self.upper[j]);
                    biggest = biggest.max((ws.trial[j] - ws.q[j]).abs());
                }
                if biggest < self.options.step_tolerance {
                    done = true;
                    break;
                }
                // the trial is evaluated with its normal equations into the
                // spare buffers (most LM steps are accepted, so this saves
                // a second evaluation); a rejected trial swaps them back
                std::mem::swap(&mut ws.q, &mut ws.trial);
                std::mem::swap(&mut ws.jtj, &mut ws.jtj_spare);
                std::mem::swap(&mut ws.jtr, &mut ws.jtr_spare);
                let new = self.cost(obs, weights, use_pressure, force, true, ws)?;
                if new.total < parts.total {
                    let rel = (parts.total - new.total) / parts.total.max(1e-300);
                    parts = new;
                    lambda = (lambda / 3.0).max(1e-12);
                    accepted = true;
                    done =
                        rel < self.options.cost_tolerance || parts.total <= self.options.cost_floor;
                    break;
                }
                std::mem::swap(&mut ws.q, &mut ws.trial);
                std::mem::swap(&mut ws.jtj, &mut ws.jtj_spare);
                std::mem::swap(&mut ws.jtr, &mut ws.jtr_spare);
                lambda *= 4.0;
            }
            if done {
                converged = true;
                break;
            }
            if !accepted {
                break;
            }
        }
        // state at the returned q (the last cost call may have been a trial)
        let parts = self.cost(obs, weights, use_pressure, force, false, ws)?;
        let marker_distance_m = obs
            .markers_m
            .iter()
            .zip(ws.kin.markers_in_world())
            .map(|(m, s)| m.map(|m| (m - s.coords).norm()))
            .collect();
        Ok(FrameEstimate {
            q: ws.q.clone(),
            converged,
            iterations,
            cost: parts.total,
            f_pp: parts.f_pp,
            f_m: parts.f_m,
            f_f: parts.f_f,
            f_k: parts.f_k,
            marker_distance_m,
        })
    }

    /// Checks a frame's inputs against the model and plate, and writes the
    /// measured pressure, normalised by its maximum, into the workspace.
    /// Returns whether the frame has any pressure.
    fn check_and_normalise(
        &self,
        obs: &FrameObservation<'_>,
        q_start: &[f64],
        ws: &mut EstimatorWorkspace,
    ) -> Result<bool, EstimatorError> {
        let n = self.model.coordinate_count();
        if q_start.len() != n {
            return Err(EstimatorError::LengthMismatch {
                what: "start coordinates",
                expected: n,
                got: q_start.len(),
            });
        }
        if obs.markers_m.len() != self.model.markers().len() {
            return Err(EstimatorError::LengthMismatch {
                what: "markers",
                expected: self.model.markers().len(),
                got: obs.markers_m.len(),
            });
        }
        if q_start.iter().any(|v| !v.is_finite()) {
            return Err(EstimatorError::NonFinite {
                what: "start coordinates",
            });
        }
        // measured pressure, normalised by its maximum
        let mut has_pressure = false;
        if let Some(p) = obs.pressure_pa {
            if p.len() != self.plate.cell_count() {
                return Err(EstimatorError::LengthMismatch {
                    what: "pressure cells",
                    expected: self.plate.cell_count(),
                    got: p.len(),
                });
            }
            let max = p
                .iter()
                .copied()
                .filter(|v| v.is_finite())
                .fold(0.0, f64::max);
            has_pressure = max > 0.0;
            for (m, v) in ws.measured_norm.iter_mut().zip(p) {
                *m = if has_pressure && v.is_finite() && *v > 0.0 {
                    v / max
                } else {
                    0.0
                };
            }
        }
        Ok(has_pressure)
    }

    /// f_pp (docs/method.md 5: the squared differences of measured and
    /// simulated pressure, each normalised by its maximum; a deficit term
    /// pulling the sole into contact when nothing touches) at ws's state;
    /// with `normal`, its rows into J^T J and J^T r, weighted by `w_pressure`.
    fn pressure_term(&self, w_pressure: f64, normal: bool, ws: &mut EstimatorWorkspace) -> f64 {
        let n = self.model.coordinate_count();
        let mut f_pp = 0.0;
        let sp = w_pressure.sqrt();
        let p = ws.contact.pressure_pa();
        let (mut pmax, mut imax) = (0.0, usize::MAX);
        for (r, &c) in ws.contact.contact_cells().iter().enumerate() {
            if p[c] > pmax {
                pmax = p[c];
                imax = r;
            }
        }
        if pmax > 0.0 {
            for (c, (&m, &active)) in
                ws.measured_norm.iter().zip(self.plate.active()).enumerate()
            {
                if active {
                    // p = 0 on most cells: m - 0 / pmax is m exactly
                    let pc = p[c];
                    let d = if pc == 0.0 { m } else { m - pc / pmax };
                    f_pp += d * d;
                }
            }
            if normal {
                let rows = ws.jac.rows().len();
                for r in 0..rows {
                    let (Some(cell), Some(jr), Some(jm)) = (
                        ws.jac.rows().get(r).copied(),
                        ws.jac.row(r),
                        ws.jac.row(imax),
                    ) else {
                        continue;
                    };
                    let pc = p[cell];
                    let resid = sp * (ws.measured_norm[cell] - pc / pmax);
                    for j in 0..n {
                        ws.row[j] = -sp * (jr[j] / pmax - pc * jm[j] / (pmax * pmax));
                    }
                    accumulate(&mut ws.jtj, &mut ws.jtr, &ws.row, resid, n);
                }
            }
        } else {
            // 0/0: the measured part is a constant, the deficit pulls into contact
            f_pp += ws.measured_norm.iter().map(|m| m * m).sum::<f64>();
            for e in 0..self.contact.ellipsoids.len() {
                let Some(we) = ws.contact.world_ellipsoids().get(e).copied() else {
                    continue;
                };
                let Some((gap, d_twist)) = nearest_gap(&we, self.plate, self.ground_height_m)
                else {
                    continue;
                };
                let g = (gap + self.options.contact_margin_m) / self.options.gap_scale_m;
                f_pp += g * g;
                if normal {
                    ws.row.iter_mut().for_each(|v| *v = 0.0);
                    let body = self.contact.ellipsoids[e].body;
                    let scaled = d_twist.map(|d| sp * d / self.options.gap_scale_m);
                    ws.jac.add_twist_gradient(body, &scaled, &mut ws.row);
                    accumulate(&mut ws.jtj, &mut ws.jtr, &ws.row, sp * g, n);
                }
            }
        }
        f_pp
    }

    /// f_m (s_M times the squared tracked-marker distances) at ws's state;
    /// with `normal`, its rows into J^T J and J^T r, weighted by `w_markers`.
    fn marker_term(&self, obs: &FrameObservation<'_>, w_markers: f64, normal: bool, ws: &mut EstimatorWorkspace) -> f64 {
        let n = self.model.coordinate_count();
        let model = self.model;
        let mut f_m = 0.0;
        let sm = (w_markers * self.marker_scale_per_m2).sqrt();
        if normal {
            ws.kin.update_marker_jacobian(model);
        }
        for &m in &self.tracked {
            let (Some(Some(meas)), Some(sim)) =
                (obs.markers_m.get(m.0), ws.kin.markers_in_world().get(m.0))
            else {
                continue;
            };
            let d = meas - sim.coords;
            f_m += self.marker_scale_per_m2 * d.norm_squared();
            if normal {
                let jac = ws.kin.marker_jacobian();
                for k in 0..3 {
                    for j in 0..n {
                        ws.row[j] = -sm * jac[(3 * m.0 + k, j)];
                    }
                    accumulate(&mut ws.jtj, &mut ws.jtr, &ws.row, sm * d[k], n);
                }
            }
        }
        f_m
    }

    /// Cost at ws.q; with `normal`, also J^T J and J^T r into ws.
    fn cost(
        &self,
        obs: &FrameObservation<'_>,
        w: &Weights,
        use_pressure: bool,
        force: Option<f64>,
        normal: bool,
        ws: &mut EstimatorWorkspace,
    ) -> Result<Parts, EstimatorError> {
        let n = self.model.coordinate_count();
        let model = self.model;
        ws.kin
            .update(model, &ws.q)
            .map_err(|e| EstimatorError::Kinematics {
                message: e.to_string(),
            })?;
        if normal {
            ws.jtj.iter_mut().for_each(|v| *v = 0.0);
            ws.jtr.iter_mut().for_each(|v| *v = 0.0);
        }
        let mut parts = Parts::default();
        let need_contact = use_pressure || force.is_some();
        if need_contact {
            evaluate(
                self.contact,
                self.plate,
                ws.kin.body_poses(),
                self.ground_height_m,
                None,
                &mut ws.contact,
            )?;
            if normal {
                pressure_jacobian(model, &ws.kin, &ws.contact, &mut ws.jac)?;
            }
        }
        if use_pressure {
            parts.f_pp = self.pressure_term(w.pressure, normal, ws);
        }
        if w.markers > 0.0 {
            parts.f_m = self.marker_term(obs, w.markers, normal, ws);
        }
        // force
        if let Some(f_meas) = force {
            let sf = w.force.sqrt() / self.force_scale_n;
            let f_sim: f64 =
                ws.contact.pressure_pa().iter().sum::<f64>() * self.plate.cell_area_m2();
            let d = f_meas - f_sim;
            parts.f_f = (d / self.force_scale_n).powi(2);
            if normal {
                for (j, v) in ws.row.iter_mut().enumerate() {
                    *v = -sf * ws.jac.d_force_dq().get(j).copied().unwrap_or(0.0);
                }
                accumulate(&mut ws.jtj, &mut ws.jtr, &ws.row, sf * d, n);
            }
        }
        // prior
        if w.prior > 0.0 {
            let sk = w.prior.sqrt();
            for j in 0..n {
                if !self.prior_coord[j] {
                    continue;
                }
                let centre = self.prior_centre.as_ref().map_or(0.0, |c| c[j]);
                let v = if self.prior_centre.is_some() { (ws.q[j] - centre) / self.rom[j] } else { ws.q[j] / self.rom[j] };
                parts.f_k += v * v;
                if normal {
                    ws.jtj[j * n + j] += sk * sk / (self.rom[j] * self.rom[j]);
                    ws.jtr[j] += sk / self.rom[j] * sk * v;
                }
            }
        }
        if normal {
            // [`accumulate`] fills the upper triangle only
            for i in 0..n {
                for j in 0..i {
                    ws.jtj[i * n + j] = ws.jtj[j * n + i];
                }
            }
        }
        parts.total = w.pressure * parts.f_pp
            + w.markers * parts.f_m
            + w.force * parts.f_f
            + w.prior * parts.f_k;
        Ok(parts)
    }
}

/// J^T J += j j^T (upper triangle, j >= i, only: [`Estimator::cost`]
/// mirrors it once per evaluation), J^T r += j r for one residual row.
/// The hottest loop of the estimator: slices without index checks, half
/// the products of the full square; each entry gets the same sums in the
/// same order as the full update.
fn accumulate(jtj: &mut [f64], jtr: &mut [f64], row: &[f64], resid: f64, n: usize) {
    let row = &row[..n];
    for (i, (&ri, ti)) in row.iter().zip(jtr.iter_mut()).enumerate() {
        if ri == 0.0 {
            continue;
        }
        *ti += ri * resid;
        let Some(dst) = jtj.get_mut(i * n + i..(i + 1) * n) else {
            continue;
        };
        for (d, &rj) in dst.iter_mut().zip(&row[i..]) {
            *d += ri * rj;
        }
    }
}

/// s_M as docs/method.md 8 suggests: f_pp / (sum of squared tracked-marker
/// distances) at a start pose, so both terms start equal; falls back to
/// [`DEFAULT_MARKER_SCALE_PER_M2`] where either is zero.
pub fn auto_marker_scale(
    estimator: &Estimator<'_>,
    obs: &FrameObservation<'_>,
    q: &[f64],
    ws: &mut EstimatorWorkspace,
) -> Result<f64, EstimatorError> {
    let mut probe = estimator.clone();
    probe.marker_scale_per_m2 = 1.0;
    let w = Weights {
        pressure: 1.0,
        markers: 1.0,
        force: 0.0,
        prior: 0.0,
    };
    let opts = SolverOptions {
        max_iterations: 0,
        ..estimator.options
    };
    probe.options = opts;
    let r = probe.solve_frame(obs, q, &w, &[], ws)?;
    Ok(if r.f_pp > 0.0 && r.f_m > 0.0 {
        r.f_pp / r.f_m
    } else {
        DEFAULT_MARKER_SCALE_PER_M2
    })
}
