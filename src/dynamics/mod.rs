//! Rigid-body dynamics of the foot model and the forces of the insole
//! prediction (docs/method.md sections 6 and 8; thesis chapter 6).
//!
//! # API
//!
//! ```no_run
//! use podokin::dynamics::{DynamicsWorkspace, Ligaments, LigamentParameters};
//! let model = podokin::model::builtin();
//! let mut ws = DynamicsWorkspace::new(&model);          // preallocated, per thread
//! let n = model.coordinate_count();
//! let (q, qdot, tau) = (model.default_coordinates(), vec![0.0; n], vec![0.0; n]);
//! let mut qddot = vec![0.0; n];
//! ws.update(&model, &q, &qdot).unwrap();               // kinematics + velocities
//! ws.forward_dynamics(&model, &tau, &mut qddot).unwrap();
//! let mut tau_back = vec![0.0; n];
//! ws.inverse_dynamics(&model, &qddot, &mut tau_back).unwrap();
//! let ligaments = Ligaments::new(&model, &LigamentParameters::default()).unwrap();
//! let mut q_force = vec![0.0; n];
//! ligaments.add_generalized_forces(&ws, &model, &mut q_force);
//! ```
//!
//! - [`DynamicsWorkspace`]: mass matrix (composite rigid body), bias forces
//!   (recursive Newton-Euler), inverse and forward dynamics (also with
//!   prescribed coordinates), energies, and `J^T f` of point forces and body
//!   moments. Allocation-free after `new`.
//! - Ligament rest length L0: by default the path length at the model's
//!   default coordinates (thesis 6.3.4; [`RestLength`]); the model's table
//!   values put the built-in model's ligaments at up to 48 % strain there.
//!
//! Checked against OpenSim 4.6 (tests/dynamics_opensim.rs): inverse dynamics
//! with the 36 ligaments and the insole bushing agree to 5e-13 N m, a 0.5 s
//! forward simulation to 8e-6 rad.
//! - [`Ligaments`] (36 ligaments of the model, Blankevoort 1991 curve),
//!   [`Bushing`] (the insole), [`Controllers`] (k_p, k_v correction),
//!   [`CoordinateLimits`]: each adds its generalised forces into a `tau` slice.
//! - [`integrate`]: an error-controlled Dormand-Prince 5(4) integrator with a
//!   step floor that fails with [`DynamicsError::StepFailed`] (non-stiff runs,
//!   the OpenSim comparisons).
//! - [`rosenbrock`]: the linearly implicit ROS2 W-method for the stiff stance
//!   simulations with contact (same failure contract).

mod forces;
pub mod integrate;
mod rigid;
pub mod rosenbrock;

pub use forces::{
    blankevoort_force, Bushing, BushingParameters, Controllers, CoordinateLimits,
    LigamentParameters, Ligaments, RestLength, DEFAULT_CROSS_SECTION_M2, P1_MODULUS_PA,
    P2_STIFFNESS_N_PER_M, TOE_STRAIN, YIELD_STRAIN,
};
pub use rigid::{
    gravity_in_world, DynamicsWorkspace, STANDARD_GRAVITY,
};

/// Errors of the dynamics code.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DynamicsError {
    /// A vector has the wrong length.
    #[error("{what}: expected {expected} values, got {got}")]
    Length {
        /// Which argument.
        what: &'static str,
        /// Expected length (the model's coordinate count).
        expected: usize,
        /// Length given.
        got: usize,
    },
    /// A value is NaN or infinite.
    #[error("{what}[{index}] is not finite")]
    NonFinite {
        /// Which argument.
        what: &'static str,
        /// Index of the first bad value.
        index: usize,
    },
    /// The workspace was built for another model.
    #[error("the workspace does not match the model")]
    ModelMismatch,
    /// The mass matrix is not positive definite (a coordinate moves no mass).
    #[error("mass matrix not positive definite at coordinate {coordinate}")]
    MassMatrixNotPositive {
        /// Pivot that failed.
        coordinate: usize,
    },
    /// A body or ligament reference is out of range, or a parameter is invalid.
    #[error("invalid parameter: {what}")]
    BadParameter {
        /// What is wrong.
        what: String,
    },
    /// The integrator needed a step below its floor (stiff contact, blow-up).
    #[error("integration failed at t = {time_s} s: step {step_s} s below the floor")]
    StepFailed {
        /// Simulation time at which it failed, s.
        time_s: f64,
        /// Step size that was rejected, s.
        step_s: f64,
    },
}
