//! contact: the ellipsoid contact model and its elastic-foundation pressure
//! (docs/method.md sections 4 and 8; thesis 5.3.3 and appendix A).
//!
//! The stages, each in its own file:
//! - [`virtual_points`]: summed, normalised stance pressure (5.1) -> one
//!   virtual point per loaded sensor, `s * pp_norm` below the plate
//!   (docs/method.md 4.1-4.2), grouped by [`RegionMasks`].
//! - [`fit`]: one ellipsoid per region by linear least squares on the
//!   quadric (5.2), on centred and scaled coordinates, with fallbacks to an
//!   axis-aligned ellipsoid and a sphere (docs/method.md 4.4).
//! - [`pads`]: several ellipsoids per region, one per pad the summed
//!   pressure shows (our addition; the estimator's default).
//! - [`refine`]: centres, semi-axes and stiffnesses against the pressure in
//!   Pa of several frames (our addition).
//! - [`plate`]: the plate pose (docs/conventions.md) and the plate cells as
//!   points on the ground plane.
//! - [`ellipsoid`]: a contact ellipsoid attached to a body, and the
//!   penetration of an ellipsoid along a vertical line with its exact
//!   derivatives (docs/method.md 8).
//! - [`foundation`]: the elastic foundation p = k d (optionally
//!   Hunt-Crossley p = k d (1 + c d')) on every plate cell, vertical force,
//!   centre of pressure, and the gradients with respect to each body's
//!   world-frame twist; preallocated [`foundation::ContactWorkspace`].
//! - [`kinematic`]: dp/dq and dF/dq through the model's body Jacobians,
//!   and conversions to and from the model's contact slots.
//! - [`stiffness`]: the four stiffnesses from the vertical force
//!   (appendix A.2-A.6, docs/method.md 4.6), non-negative linear least squares.
//! - [`placement`]: ellipsoid centres (in body frames) and ground height
//!   against the measured normalised pressure at 50 % stance (appendix A.1,
//!   docs/method.md 4.5), for given body poses.
//!
//! Frames: everything is in the lab frame of docs/conventions.md (x forward,
//! y up, z right, metres). The plate's cells are registered to the lab
//! through the trial's [`plate::PlatePose`]; the ground plane is the plate
//! surface shifted along lab up by a ground height (m) that placement fits.
//!
//! Known limits:
//! - cells are points (midpoint rule): forces carry an O(pitch^2)
//!   discretisation error (2e-4 relative for a 6 mm press of a 3 cm sphere
//!   on 2 mm cells, 1.5e-5 on 0.5 mm cells; `tests/contact_foundation.rs`);
//! - the penetration is continuous but only piecewise smooth: kinks where
//!   a cell enters contact, and a sqrt-like thickness near the outline of an
//!   ellipsoid sunk past its widest level;
//! - overlapping ellipsoids add their pressures (independent springs);
//! - on bell-shaped summed pressure the general quadric fit is often a
//!   hyperboloid (rejected and reported); the sphere fallbacks then carry
//!   the region (`tests/contact_pipeline.rs`);
//! - ground height and a common vertical shift of all ellipsoid centres are
//!   one gauge degree of freedom ([`placement`]);
//! - with damping, the position gradient holds the penetration rate fixed.
//!
//! Twists: a body's world-frame twist is `[omega_x, omega_y, omega_z, v_x,
//! v_y, v_z]`: angular velocity (rad/s) in the lab frame, then the linear
//! velocity (m/s) of the body frame's origin in the lab frame. A material
//! point p of the body then moves with `v + omega x (p - o)`, o the body
//! origin. Gradients "with respect to the twist" are derivatives along that
//! motion, so the estimator gets d/dq by multiplying with the body Jacobian
//! that maps qdot to this twist.

// `!(x > 0.0)` is deliberate throughout: it is also true for NaN, which
// must be rejected like a non-positive value.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod ellipsoid;
pub mod fit;
pub mod foundation;
pub mod kinematic;
pub mod pads;
pub mod placement;
pub mod plate;
pub mod refine;
pub mod stiffness;
pub mod virtual_points;

use serde::{Deserialize, Serialize};

pub use ellipsoid::{ContactEllipsoid, LinePenetration, StandingAnchor, VerticalTerms};
pub use fit::{fit_ellipsoid, FitKind, FitOptions, FitRejection, FittedEllipsoid};
pub use foundation::{
    evaluate, visit_contact, CellContact, ContactModel, ContactSample, ContactSummary,
    ContactWorkspace,
};
pub use kinematic::{attach_fits, pressure_jacobian, InitialCentre, PressureJacobianWorkspace};
pub use pads::{fit_region_pads, PadOptions};
pub use placement::{
    place_ellipsoids, place_ellipsoids_on_frames, PlacementFrame, PlacementOptions, PlacementReport,
};
pub use plate::{ContactPlate, PlatePose};
pub use refine::{
    refine_contact, refine_contact_on_plane, refine_contact_with_priors, ParameterPrior,
    RefineFrame, RefineOptions, RefineReport, SolePlane,
};
pub use stiffness::{
    fit_stiffnesses, fit_stiffnesses_ridge, StiffnessFit, StiffnessFrame,
    DEFAULT_STIFFNESS_PA_PER_M,
};
pub use virtual_points::{
    build_virtual_points, fit_regions, RegionFitReport, VirtualPoint, VirtualPointCloud,
    VirtualPointOptions,
};

/// The four contact regions of the sole (thesis 5.3.3: calcaneus, midfoot,
/// forefoot, toes), one ellipsoid each: the pressure analysis' regions (one home).
pub use crate::pressure::Region;

impl Region {
    /// Position in [`Region::ALL`].
    pub fn index(self) -> usize {
        match self {
            Region::Calcaneus => 0,
            Region::Midfoot => 1,
            Region::Forefoot => 2,
            Region::Toes => 3,
        }
    }
}

/// Which region each plate cell belongs to (docs/method.md 4.3).
///
/// `region_of_cell` has one entry per cell of the recording's
/// [`crate::recording::PressureGrid`], row-major like the pressure frames;
/// `None` for cells outside the footprint or outside every region. The
/// pressure-analysis stage produces the automatic masks; an uploaded mask
/// is converted to this form by the caller.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RegionMasks {
    /// Region per cell, row-major, `rows * cols` entries.
    pub region_of_cell: Vec<Option<Region>>,
}

/// Index of a body in the `body_to_world` slice passed to the contact
/// evaluation. The model's body numbering maps to it one to one (the
/// estimator passes the model's body poses in body order).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct BodyIndex(pub usize);

/// One frame of measured pressure with its body poses, as placement and
/// refinement take them: `n` cells, `bodies` poses (`what` names the poses
/// in the error).
pub(crate) fn check_pressure_frame(
    measured_pa: &[f64],
    body_to_world: &[nalgebra::Isometry3<f64>],
    n: usize,
    bodies: usize,
    what: &'static str,
) -> Result<(), ContactError> {
    if measured_pa.len() != n {
        return Err(ContactError::CellCountMismatch {
            what: "measured pressure",
            got: measured_pa.len(),
            expected: n,
        });
    }
    if body_to_world.len() != bodies {
        return Err(ContactError::LengthMismatch {
            what,
            expected: bodies,
            got: body_to_world.len(),
        });
    }
    Ok(())
}

/// What can go wrong in the contact stage. Every variant carries the data
/// needed to say what was wrong with which input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ContactError {
    /// The plate pose is not an orthonormal horizontal frame.
    #[error("plate pose is invalid: {reason}")]
    InvalidPlatePose {
        /// What is wrong (axis not unit, not orthogonal, not horizontal, not finite).
        reason: String,
    },
    /// A per-cell input does not match the grid's cell count.
    #[error("{what} has {got} entries, the grid has {expected} cells")]
    CellCountMismatch {
        /// Which input.
        what: &'static str,
        /// Entries given.
        got: usize,
        /// Cells in the grid.
        expected: usize,
    },
    /// A stance frame range outside the recording, or empty.
    #[error("stance frames {start}..{end} invalid for a recording of {frames} frames")]
    InvalidStance {
        /// First frame.
        start: usize,
        /// One past the last frame.
        end: usize,
        /// Frames in the recording.
        frames: usize,
    },
    /// The recording has no pressure at all over the stance.
    #[error("no pressure over the stance frames")]
    NoPressure,
    /// An ellipsoid references a body without a pose.
    #[error("ellipsoid {ellipsoid} is on body {body}, but only {poses} body poses were given")]
    MissingBodyPose {
        /// Ellipsoid index in the model.
        ellipsoid: usize,
        /// Its body.
        body: usize,
        /// Poses given.
        poses: usize,
    },
    /// An ellipsoid with a non-positive or non-finite semi-axis or stiffness.
    #[error("ellipsoid {ellipsoid} is invalid: {reason}")]
    InvalidEllipsoid {
        /// Ellipsoid index in the model.
        ellipsoid: usize,
        /// What is wrong.
        reason: String,
    },
    /// A negative or non-finite Hunt-Crossley damping.
    #[error("damping must be non-negative and finite, got {value} s/m")]
    InvalidDamping {
        /// The damping given, s/m.
        value: f64,
    },
    /// A non-finite body pose, twist or ground height.
    #[error("non-finite input: {what}")]
    NonFinite {
        /// Which input.
        what: &'static str,
    },
    /// The workspace was built for another model or plate.
    #[error("workspace built for {ws_cells} cells / {ws_ellipsoids} ellipsoids / {ws_bodies} bodies, used with {cells} / {ellipsoids} / {bodies}")]
    WorkspaceMismatch {
        /// Cells the workspace was built for.
        ws_cells: usize,
        /// Ellipsoids the workspace was built for.
        ws_ellipsoids: usize,
        /// Bodies the workspace was built for.
        ws_bodies: usize,
        /// Cells of the plate used.
        cells: usize,
        /// Ellipsoids of the model used.
        ellipsoids: usize,
        /// Bodies given.
        bodies: usize,
    },
    /// Inputs of inconsistent lengths (frames, forces, poses).
    #[error("{what}: expected {expected}, got {got}")]
    LengthMismatch {
        /// Which input.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Given length.
        got: usize,
    },
    /// An iterative solve stopped without meeting its tolerance.
    #[error("{what} did not converge after {iterations} iterations (cost {cost})")]
    DidNotConverge {
        /// Which solve.
        what: &'static str,
        /// Iterations run.
        iterations: usize,
        /// Final cost.
        cost: f64,
    },
}
