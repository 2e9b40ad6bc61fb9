//! Error-controlled explicit integration (Dormand & Prince 1980, RK5(4)7M,
//! coefficients from Hairer, Norsett & Wanner, *Solving ODEs I*, table 5.2).
//!
//! Step control: local error estimate `err = || (y5 - y4) / (atol + rtol |y|) ||_rms`,
//! accepted when `err <= 1`, next step `h * clamp(0.9 err^(-1/5), 0.2, 5)`.
//! Step-size limits (documented as docs/method.md section 8 asks): `max_step_s`
//! (default 1e-3 s) and a floor `min_step_s` (default 1e-8 s). The stiff
//! elastic-foundation contact typically drives steps to ~1e-5 s; if the
//! controller asks for a step below the floor, or the derivative is not
//! finite at the floor, integration stops with
//! [`DynamicsError::StepFailed`] carrying the time, never hangs. A budget
//! `max_steps` (default 2 000 000) bounds the work as well.

use super::DynamicsError;

/// Integrator tolerances and limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntegratorSettings {
    /// Relative tolerance (default 1e-6).
    pub rtol: f64,
    /// Absolute tolerance, state units (rad, m, rad/s, m/s; default 1e-8).
    pub atol: f64,
    /// Largest step, s (default 1e-3).
    pub max_step_s: f64,
    /// Step floor, s (default 1e-8): a smaller step fails loudly.
    pub min_step_s: f64,
    /// First step tried, s (default 1e-4).
    pub initial_step_s: f64,
    /// Largest number of attempted steps (default 2 000 000).
    pub max_steps: usize,
}

impl Default for IntegratorSettings {
    fn default() -> Self {
        IntegratorSettings {
            rtol: 1e-6,
            atol: 1e-8,
            max_step_s: 1e-3,
            min_step_s: 1e-8,
            initial_step_s: 1e-4,
            max_steps: 2_000_000,
        }
    }
}

/// Statistics of one integration.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct IntegratorStats {
    /// Accepted steps.
    pub accepted: usize,
    /// Rejected steps.
    pub rejected: usize,
    /// Derivative evaluations.
    pub evaluations: usize,
    /// Smallest accepted step, s.
    pub min_step_s: f64,
}

const C: [f64; 7] = [0.0, 1.0 / 5.0, 3.0 / 10.0, 4.0 / 5.0, 8.0 / 9.0, 1.0, 1.0];
const A: [[f64; 6]; 7] = [
    [0.0; 6],
    [1.0 / 5.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0, 0.0],
    [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0, 0.0],
    [
        19372.0 / 6561.0,
        -25360.0 / 2187.0,
        64448.0 / 6561.0,
        -212.0 / 729.0,
        0.0,
        0.0,
    ],
    [
        9017.0 / 3168.0,
        -355.0 / 33.0,
        46732.0 / 5247.0,
        49.0 / 176.0,
        -5103.0 / 18656.0,
        0.0,
    ],
    [
        35.0 / 384.0,
        0.0,
        500.0 / 1113.0,
        125.0 / 192.0,
        -2187.0 / 6784.0,
        11.0 / 84.0,
    ],
];
/// 5th-order weights (= last row of A: FSAL).
const B5: [f64; 7] = [
    35.0 / 384.0,
    0.0,
    500.0 / 1113.0,
    125.0 / 192.0,
    -2187.0 / 6784.0,
    11.0 / 84.0,
    0.0,
];
/// 4th-order weights.
const B4: [f64; 7] = [
    5179.0 / 57600.0,
    0.0,
    7571.0 / 16695.0,
    393.0 / 640.0,
    -92097.0 / 339200.0,
    187.0 / 2100.0,
    1.0 / 40.0,
];

/// Preallocated stages of the Dormand-Prince integrator for states of length `n`.
#[derive(Debug, Clone)]
pub struct Integrator {
    /// Settings in use.
    pub settings: IntegratorSettings,
    k: [Vec<f64>; 7],
    y_stage: Vec<f64>,
    y_new: Vec<f64>,
}

impl Integrator {
    /// Integrator for states of length `n`.
    pub fn new(n: usize, settings: IntegratorSettings) -> Integrator {
        Integrator {
            settings,
            k: std::array::from_fn(|_| vec![0.0; n]),
            y_stage: vec![0.0; n],
            y_new: vec![0.0; n],
        }
    }

    /// Integrates `dy/dt = f(t, y)` from `t0` to `t1` in place on `y`,
    /// calling `observe(t, y)` after every accepted step. `f` writes dy/dt
    /// into its third argument and may fail (its error ends the run).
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
        let n = y.len();
        if self.y_new.len() != n {
            return Err(DynamicsError::Length {
                what: "state",
                expected: self.y_new.len(),
                got: n,
            });
        }
        let s = self.settings;
        let mut stats = IntegratorStats {
            min_step_s: f64::INFINITY,
            ..Default::default()
        };
        let mut t = t0;
        let mut h = s.initial_step_s.min(s.max_step_s).max(s.min_step_s);
        f(t, y, &mut self.k[0])?;
        stats.evaluations += 1;
        let mut attempts = 0usize;
        while t < t1 {
            attempts += 1;
            if attempts > s.max_steps {
                return Err(DynamicsError::StepFailed {
                    time_s: t,
                    step_s: h,
                });
            }
            let last = t + h >= t1;
            let h_try = if last { t1 - t } else { h };
            let mut finite = true;
            for stage in 1..7 {
                for i in 0..n {
                    let mut acc = 0.0;
                    for j in 0..stage {
                        acc += A[stage][j] * self.k[j][i];
                    }
                    self.y_stage[i] = y[i] + h_try * acc;
                }
                let (done, rest) = self.k.split_at_mut(stage);
                let _ = done;
                match f(t + C[stage] * h_try, &self.y_stage, &mut rest[0]) {
                    Ok(()) => {}
                    Err(DynamicsError::StepFailed { .. })
                    | Err(DynamicsError::MassMatrixNotPositive { .. }) => {
                        finite = false;
                    }
                    Err(e) => return Err(e),
                }
                stats.evaluations += 1;
                if !finite || rest[0].iter().any(|v| !v.is_finite()) {
                    finite = false;
                    break;
                }
            }
            let mut err = 0.0;
            if finite {
                for i in 0..n {
                    let mut y5 = 0.0;
                    let mut y4 = 0.0;
                    for j in 0..7 {
                        y5 += B5[j] * self.k[j][i];
                        y4 += B4[j] * self.k[j][i];
                    }
                    self.y_new[i] = y[i] + h_try * y5;
                    let sc = s.atol + s.rtol * y[i].abs().max(self.y_new[i].abs());
                    let e = h_try * (y5 - y4) / sc;
                    err += e * e;
                }
                err = (err / n.max(1) as f64).sqrt();
            }
            if finite && err.is_finite() && err <= 1.0 {
                t = if last { t1 } else { t + h_try };
                y.copy_from_slice(&self.y_new);
                // FSAL: stage 7 was evaluated at the new state.
                let (first, rest) = self.k.split_at_mut(1);
                first[0].copy_from_slice(&rest[5]);
                stats.accepted += 1;
                stats.min_step_s = stats.min_step_s.min(h_try);
                observe(t, y);
                let factor = if err > 0.0 {
                    (0.9 * err.powf(-0.2)).clamp(0.2, 5.0)
                } else {
                    5.0
                };
                if !last {
                    h = (h_try * factor).min(s.max_step_s);
                }
            } else {
                stats.rejected += 1;
                let factor = if finite && err.is_finite() {
                    (0.9 * err.powf(-0.2)).clamp(0.1, 0.9)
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
                h = h_next;
            }
        }
        if stats.accepted == 0 {
            stats.min_step_s = 0.0;
        }
        Ok(stats)
    }
}
