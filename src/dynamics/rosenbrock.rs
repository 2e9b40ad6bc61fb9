//! Linearly implicit integration for the stiff stance simulations: the
//! two-stage Rosenbrock W-method ROS2 (Verwer, Spee, Blom & Hundsdorfer 1999,
//! *SIAM J. Sci. Comput.* 20(4), 1456-1480, eq. 2.4), with the embedded
//! first-order solution for step control.
//!
//! # Equations
//! With `W = I - gamma h J`, `gamma = 1 + 1/sqrt(2)` and `J` an
//! approximation of `df/dy`:
//!
//! ```text
//! W k1 = f(t, y) + gamma h f_t
//! W k2 = f(t + h, y + h k1) - 2 k1 - gamma h f_t
//! y_new = y + 3/2 h k1 + 1/2 h k2          (order 2, L-stable)
//! y_low = y + h k1                          (order 1)
//! ```
//!
//! (ROS2 on the autonomous system `(y, t)`, `f_t = df/dt`.) ROS2 is a
//! W-method: it keeps order 2 for *any* `J`, so the Jacobian may be stale
//! (reused over several steps); only stability needs `J` close to the true
//! one. The `f_t` terms matter for the step control: the reference torques
//! change fast and cancel the stiff contact force on the slow solution, and
//! without `f_t` the embedded first-order solution is off by `h^2 f_t / 2`
//! (measured on the test problem below: 70 000 steps instead of 2 400).
//! `J` (reused over `jacobian_reuse` steps) and `f_t` (every step) come
//! from forward differences, column `j` with
//! `delta_j = sqrt(eps) max(|y_j|, 1)`, time with `sqrt(eps) max(|t|, 1e-3)`;
//! the columns of `J` all see the same `t` (so `f` may cache what depends
//! on `t` only).
//!
//! Step control: `err = || W^-1 (y_new - y_low) / (atol + rtol max(|y|, |y_new|)) ||_rms`
//! (the embedded solution is not L-stable, `R_low(inf) = 1 - 1/gamma`, so
//! the raw difference stays O(|y|) on stiff components at any step; the
//! `W^-1` filter of Shampine (1982, *ACM TOMS* 8(2)) and Hairer & Wanner
//! (*Solving ODEs II*, IV.8) removes that without changing it on the smooth ones),
//! accepted when `err <= 1`, next step `h clamp(0.9 err^(-1/2), 0.2, max_growth)`;
//! a rejected step shrinks by `clamp(0.9 err^(-1/2), 0.1, 0.5)` and refreshes
//! a stale Jacobian. Limits: `max_step_s`, a floor `min_step_s` below which
//! the run stops with [`DynamicsError::StepFailed`] (time and step), and a
//! budget of `max_steps` attempted steps: it never hangs.
//!
//! Why not the explicit Dormand-Prince of [`super::integrate`] here: the
//! elastic-foundation contact under the light toe and forefoot bodies has
//! eigenvalues near `-1e4 1/s`, which holds an explicit method to ~1e-5 s
//! steps (stability, not accuracy); ROS2 takes the accuracy-limited step.
//!
//! Allocation-free after [`Rosenbrock::new`].

use super::integrate::IntegratorStats;
use super::DynamicsError;
use crate::linalg::Lu;

/// `gamma = 1 + 1/sqrt(2)` of ROS2 (Verwer et al. 1999): L-stable.
pub const ROS2_GAMMA: f64 = 1.0 + std::f64::consts::FRAC_1_SQRT_2;

/// Settings of [`Rosenbrock`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RosenbrockSettings {
    /// Relative tolerance (default 1e-4).
    pub rtol: f64,
    /// Absolute tolerance, state units (rad, rad/s; default 1e-5).
    pub atol: f64,
    /// For a second-order system stored as `(q, qdot)`: the absolute
    /// tolerance of the second half (the speeds), rad/s; `None` = `atol`
    /// (default `None`).
    pub atol_speeds: Option<f64>,
    /// Largest step, s (default 2e-3).
    pub max_step_s: f64,
    /// Step floor, s (default 1e-8): a smaller step fails loudly.
    pub min_step_s: f64,
    /// First step tried, s (default 1e-4); later calls start from the last step.
    pub initial_step_s: f64,
    /// Largest number of attempted steps per call (default 200 000).
    pub max_steps: usize,
    /// Accepted steps one finite-difference Jacobian serves (default 4; 1 = every step).
    pub jacobian_reuse: usize,
    /// Largest growth factor of the step after an accepted step (default 4).
    pub max_growth: f64,
}

impl Default for RosenbrockSettings {
    fn default() -> Self {
        RosenbrockSettings {
            rtol: 1e-4,
            atol: 1e-5,
            atol_speeds: None,
            max_step_s: 2e-3,
            min_step_s: 1e-8,
            initial_step_s: 1e-4,
            max_steps: 200_000,
            jacobian_reuse: 4,
            max_growth: 4.0,
        }
    }
}

/// Preallocated ROS2 integrator for states of length `n` (module docs).
#[derive(Debug, Clone)]
pub struct Rosenbrock {
    /// Settings in use.
    pub settings: RosenbrockSettings,
    n: usize,
    /// df/dy, row-major n x n.
    jacobian: Vec<f64>,
    /// df/dt at the Jacobian's point.
    f_t: Vec<f64>,
    /// The LU factorisation of W (crate::linalg).
    lu: Lu,
    f0: Vec<f64>,
    f1: Vec<f64>,
    k1: Vec<f64>,
    k2: Vec<f64>,
    y_stage: Vec<f64>,
    y_new: Vec<f64>,
    /// Step carried from the previous call, s.
    carried_step_s: Option<f64>,
    /// Accepted steps since the Jacobian was formed (None: no Jacobian yet).
    jacobian_age: Option<usize>,
}

impl Rosenbrock {
    /// Integrator for states of length `n`.
    pub fn new(n: usize, settings: RosenbrockSettings) -> Rosenbrock {
        Rosenbrock {
            settings,
            n,
            jacobian: vec![0.0; n * n],
            f_t: vec![0.0; n],
            lu: Lu::new(n),
            f0: vec![0.0; n],
            f1: vec![0.0; n],
            k1: vec![0.0; n],
            k2: vec![0.0; n],
            y_stage: vec![0.0; n],
            y_new: vec![0.0; n],
            carried_step_s: None,
            jacobian_age: None,
        }
    }

    /// Forgets the carried step and Jacobian (a new, unrelated run).
    pub fn reset(&mut self) {
        self.carried_step_s = None;
        self.jacobian_age = None;
    }

    /// Integrates `dy/dt = f(t, y)` from `t0` to `t1` in place on `y`,
    /// calling `observe(t, y)` after every accepted step. `f` writes dy/dt
    /// into its third argument; a [`DynamicsError::StepFailed`] or
    /// [`DynamicsError::MassMatrixNotPositive`] from `f`, or a non-finite
    /// derivative, rejects the step; any other error ends the run.
    pub fn integrate<F, O>(
        &mut self,
        t0: f64,
        t1: f64,
        y: &mut [f64],
        mut f: F,
        mut observe: O,
    ) -> Result<IntegratorStats, DynamicsError>
    where
        F: FnMut(f64, &[f64], &mut [f64]) -> Result<(), DynamicsError>,
        O: FnMut(f64, &[f64]),
    {
        let n = self.n;
        if y.len() != n {
            return Err(DynamicsError::Length {
                what: "state",
                expected: n,
                got: y.len(),
            });
        }
        let s = self.settings;
        let mut stats = IntegratorStats {
            min_step_s: f64::INFINITY,
            ..Default::default()
        };
        let mut t = t0;
        let mut h = self
            .carried_step_s
            .unwrap_or(s.initial_step_s)
            .min(s.max_step_s)
            .max(s.min_step_s);
        let mut attempts = 0usize;
        // f(t, y) at the current state is valid when true.
        let mut have_f0 = false;
        while t < t1 {
            attempts += 1;
            if attempts > s.max_steps {
                return Err(DynamicsError::StepFailed {
                    time_s: t,
                    step_s: h,
                });
            }
            if !have_f0 {
                if !eval(&mut f, t, y, &mut self.f0, &mut stats)? {
                    return Err(DynamicsError::StepFailed {
                        time_s: t,
                        step_s: h,
                    });
                }
                have_f0 = true;
                // f_t changes with the reference at every step: always fresh.
                self.form_time_derivative(&mut f, t, y, &mut stats)?;
            }
            let stale = match self.jacobian_age {
                None => true,
                Some(age) => age >= s.jacobian_reuse.max(1),
            };
            if stale {
                self.form_jacobian(&mut f, t, y, &mut stats)?;
            }
            let last = t + h >= t1;
            let h_try = if last { t1 - t } else { h };
            let mut ok = self.factor_w(h_try);
            if ok {
                // Stage 1.
                for i in 0..n {
                    self.k1[i] = self.f0[i] + ROS2_GAMMA * h_try * self.f_t[i];
                }
                self.lu.solve_in_place(&mut self.k1);
                for i in 0..n {
                    self.y_stage[i] = y[i] + h_try * self.k1[i];
                }
                // Stage 2.
                ok = eval(&mut f, t + h_try, &self.y_stage, &mut self.f1, &mut stats)?;
                if ok {
                    for i in 0..n {
                        self.k2[i] =
                            self.f1[i] - 2.0 * self.k1[i] - ROS2_GAMMA * h_try * self.f_t[i];
                    }
                    self.lu.solve_in_place(&mut self.k2);
                }
            }
            let mut err = f64::INFINITY;
            if ok {
                for i in 0..n {
                    self.y_new[i] = y[i] + h_try * (1.5 * self.k1[i] + 0.5 * self.k2[i]);
                    // y_new - y_low, filtered by W^-1 (below) into f1 as scratch.
                    self.f1[i] = 0.5 * h_try * (self.k1[i] + self.k2[i]);
                }
                self.lu.solve_in_place(&mut self.f1);
                let mut acc = 0.0;
                for i in 0..n {
                    let atol = match s.atol_speeds {
                        Some(a) if 2 * i >= n => a,
                        _ => s.atol,
                    };
                    let sc = atol + s.rtol * y[i].abs().max(self.y_new[i].abs());
                    acc += (self.f1[i] / sc) * (self.f1[i] / sc);
                }
                err = (acc / n.max(1) as f64).sqrt();
            }
            if ok && err.is_finite() && err <= 1.0 {
                t = if last { t1 } else { t + h_try };
                y.copy_from_slice(&self.y_new);
                have_f0 = false;
                stats.accepted += 1;
                stats.min_step_s = stats.min_step_s.min(h_try);
                if let Some(age) = self.jacobian_age.as_mut() {
                    *age = age.saturating_add(1);
                }
                observe(t, y);
                let factor = if err > 0.0 {
                    (0.9 / err.sqrt()).clamp(0.2, s.max_growth)
                } else {
                    s.max_growth
                };
                // The last, shortened step says little about the next one.
                let grown = (h_try * factor).min(s.max_step_s);
                h = if last { h.max(grown) } else { grown };
            } else {
                stats.rejected += 1;
                let factor = if ok && err.is_finite() {
                    (0.9 / err.sqrt()).clamp(0.1, 0.5)
                } else {
                    0.1
                };
                let h_next = h_try * factor;
                if h_next < s.min_step_s {
                    return Err(DynamicsError::StepFailed {
                        time_s: t,
                        step_s: h_next,
                    });
                }
                // A stale Jacobian may be why: refresh it at this state.
                if self.jacobian_age.map_or(true, |a| a > 0) {
                    self.jacobian_age = Some(usize::MAX);
                }
                h = h_next;
            }
        }
        self.carried_step_s = Some(h);
        if stats.accepted == 0 {
            stats.min_step_s = 0.0;
        }
        Ok(stats)
    }

    /// Forward-difference Jacobian at `(t, y)`, `f0 = f(t, y)` given.
    fn form_jacobian<F>(
        &mut self,
        f: &mut F,
        t: f64,
        y: &[f64],
        stats: &mut IntegratorStats,
    ) -> Result<(), DynamicsError>
    where
        F: FnMut(f64, &[f64], &mut [f64]) -> Result<(), DynamicsError>,
    {
        let n = self.n;
        let root_eps = f64::EPSILON.sqrt();
        self.y_stage.copy_from_slice(y);
        for j in 0..n {
            let delta = root_eps * y[j].abs().max(1.0);
            self.y_stage[j] = y[j] + delta;
            let ok = eval(f, t, &self.y_stage, &mut self.f1, stats)?;
            self.y_stage[j] = y[j];
            for i in 0..n {
                self.jacobian[i * n + j] = if ok {
                    (self.f1[i] - self.f0[i]) / delta
                } else {
                    0.0
                };
            }
        }
        self.jacobian_age = Some(0);
        Ok(())
    }

    /// Forward-difference `df/dt` at `(t, y)`, `f0 = f(t, y)` given; forward
    /// in time because the caller's piecewise reference is defined on
    /// `[t, t1]` of this call.
    fn form_time_derivative<F>(
        &mut self,
        f: &mut F,
        t: f64,
        y: &[f64],
        stats: &mut IntegratorStats,
    ) -> Result<(), DynamicsError>
    where
        F: FnMut(f64, &[f64], &mut [f64]) -> Result<(), DynamicsError>,
    {
        let delta_t = f64::EPSILON.sqrt() * t.abs().max(1e-3);
        let ok = eval(f, t + delta_t, y, &mut self.f1, stats)?;
        for i in 0..self.n {
            self.f_t[i] = if ok {
                (self.f1[i] - self.f0[i]) / delta_t
            } else {
                0.0
            };
        }
        Ok(())
    }

    /// LU of `W = I - gamma h J`; false when singular.
    fn factor_w(&mut self, h: f64) -> bool {
        let n = self.n;
        // the factorisation takes column-major storage: (i, j) at i + n j
        let w = self.lu.matrix_mut(n);
        for i in 0..n {
            for j in 0..n {
                let id = if i == j { 1.0 } else { 0.0 };
                w[i + n * j] = id - ROS2_GAMMA * h * self.jacobian[i * n + j];
            }
        }
        self.lu.factor().is_ok()
    }
}

/// Calls `f`; Ok(false) for a rejectable failure or a non-finite derivative.
fn eval<F>(
    f: &mut F,
    t: f64,
    y: &[f64],
    out: &mut [f64],
    stats: &mut IntegratorStats,
) -> Result<bool, DynamicsError>
where
    F: FnMut(f64, &[f64], &mut [f64]) -> Result<(), DynamicsError>,
{
    stats.evaluations += 1;
    match f(t, y, out) {
        Ok(()) => Ok(out.iter().all(|v| v.is_finite())),
        Err(DynamicsError::StepFailed { .. })
        | Err(DynamicsError::MassMatrixNotPositive { .. }) => Ok(false),
        Err(e) => Err(e),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stiff_tracking_spring_matches_the_closed_form() {
        let (k, c, w) = (1e8_f64, 2.5e4_f64, 2.0 * std::f64::consts::PI * 2.0);
        let d2 = (k - w * w).powi(2) + (c * w).powi(2);
        let (re, im) = (k * (k - w * w) / d2, -k * c * w / d2);
        let exact = |t: f64| {
            (
                re * (w * t).sin() + im * (w * t).cos(),
                w * (re * (w * t).cos() - im * (w * t).sin()),
            )
        };
        let mut ros = Rosenbrock::new(
            2,
            RosenbrockSettings {
                rtol: 1e-3,
                atol: 1e-5,
                max_step_s: 0.05,
                ..Default::default()
            },
        );
        let (y0, v0) = exact(0.0);
        let mut y = [y0, v0];
        let stats = ros
            .integrate(
                0.0,
                1.0,
                &mut y,
                |t, y, dy| {
                    dy[0] = y[1];
                    dy[1] = k * (w * t).sin() - k * y[0] - c * y[1];
                    Ok(())
                },
                |_, _| {},
            )
            .unwrap();
        let (ye, _) = exact(1.0);
        // Amplitude ~1: 1e-3 relative, as asked.
        assert!((y[0] - ye).abs() < 1e-3, "{} vs {}", y[0], ye);
        assert!(stats.accepted < 4000, "{stats:?}");
    }

    /// Second order: halving the (fixed, by tolerance) step on a smooth
    /// problem divides the global error by about four.
    #[test]
    fn converges_with_order_two() {
        let run = |h: f64| {
            let mut ros = Rosenbrock::new(
                1,
                RosenbrockSettings {
                    rtol: 1e3,
                    atol: 1e3,
                    max_step_s: h,
                    initial_step_s: h,
                    jacobian_reuse: 1,
                    ..Default::default()
                },
            );
            let mut y = [1.0];
            // y' = -y + sin t (non-autonomous; J = -1 omits df/dt).
            ros.integrate(
                0.0,
                1.0,
                &mut y,
                |t, y, dy| {
                    dy[0] = -y[0] + t.sin();
                    Ok(())
                },
                |_, _| {},
            )
            .unwrap();
            // y(t) = 1.5 e^-t + (sin t - cos t) / 2.
            let exact = 1.5 * (-1.0f64).exp() + (1.0f64.sin() - 1.0f64.cos()) / 2.0;
            (y[0] - exact).abs()
        };
        let (e1, e2) = (run(0.02), run(0.01));
        let ratio = e1 / e2;
        assert!(
            (3.5..4.5).contains(&ratio),
            "errors {e1:e} {e2:e} ratio {ratio}"
        );
    }

    #[test]
    fn a_blow_up_fails_loudly_with_its_time() {
        let mut ros = Rosenbrock::new(1, RosenbrockSettings::default());
        let mut y = [1.0];
        let err = ros
            .integrate(
                0.0,
                1.0,
                &mut y,
                |t, _y, dy| {
                    if t > 0.3 {
                        dy[0] = f64::NAN;
                    } else {
                        dy[0] = 0.0;
                    }
                    Ok(())
                },
                |_, _| {},
            )
            .unwrap_err();
        match err {
            DynamicsError::StepFailed { time_s, .. } => {
                assert!((0.29..=0.3).contains(&time_s), "{time_s}")
            }
            e => panic!("{e:?}"),
        }
    }
}
