//! Elastic foundation pressure on the plate cells (docs/method.md 4 "Elastic
//! foundation" and 8).
//!
//! Each ellipsoid e is a bed of independent springs of stiffness k_e (Pa/m)
//! on the ground: under a cell, its penetration d_e (see
//! [`super::ellipsoid::WorldEllipsoid::penetration`]) gives the pressure
//! p = k_e d_e, or with Hunt-Crossley damping p = k_e d_e (1 + c s'),
//! clamped at 0 (the ground only pushes), s' the rate at which the sole
//! surface (the lower root) sinks below the ground. s' = d_e' while the
//! ellipsoid's upper surface is above the ground; on a line wholly below
//! the ground (an ellipsoid sunk past its widest level, d_e the chord)
//! d_e' would also carry the upper root's rate, which switches on when the
//! upper surface crosses the ground: a jump in the damped pressure that
//! held error-controlled integrators to 1e-8 s steps. The bed is
//! compressed by the sole moving into it, so its damping follows s'.
//! Where ellipsoids overlap on a cell their pressures add (independent
//! springs). The vertical force is F = sum_cells p A_cell, the centre of
//! pressure the p-weighted mean of the cell centres.
//!
//! Cost: only cells inside the bounding rectangle (along the plate axes)
//! of the shadow of each ellipsoid's part below the ground are visited
//! ([`WorldEllipsoid::cap_range_along`]: exact, so an ellipsoid sunk a few
//! millimetres visits a few cells, not its whole footprint), and an
//! ellipsoid whose lowest point is above the ground is skipped. All
//! buffers live in a [`ContactWorkspace`] sized once; [`evaluate`] does not
//! allocate (checked by `tests/contact_alloc.rs` with a counting allocator).

use nalgebra::{Isometry3, Vector3};

use super::ellipsoid::{ContactEllipsoid, WorldEllipsoid};
use super::plate::{ContactPlate, LAB_UP};
use super::{BodyIndex, ContactError};

/// Largest penetration rate the Hunt-Crossley damping uses, m/s (the rate is
/// clamped to +-this): sole speeds in walking stay below it (heel strike
/// ~0.5 m/s vertically), while the chord of an ellipsoid sunk past its widest
/// level changes without bound at its outline. Ours; only damped runs use it.
pub const MAX_DAMPED_RATE_M_PER_S: f64 = 1.0;

/// Widening of [`evaluate`]'s window around the shadow of an ellipsoid's
/// part below the ground, m (our choice: far above rounding, far below a
/// cell pitch, so no penetrating line is ever left out).
pub const CAP_WINDOW_MARGIN_M: f64 = 1e-6;

/// The contact model of a trial: ellipsoids on bodies, plus damping.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ContactModel {
    /// The ellipsoids (one per region as built by the pipeline).
    pub ellipsoids: Vec<ContactEllipsoid>,
    /// Hunt-Crossley damping c, s/m (p = k d (1 + c d')); 0 = purely
    /// elastic, the default for the estimator (static, docs/method.md 4).
    pub damping_s_per_m: f64,
}

impl ContactModel {
    /// Checks every ellipsoid and the damping.
    pub fn validate(&self) -> Result<(), ContactError> {
        for (i, e) in self.ellipsoids.iter().enumerate() {
            e.validate(i)?;
        }
        if !(self.damping_s_per_m.is_finite() && self.damping_s_per_m >= 0.0) {
            return Err(ContactError::InvalidDamping {
                value: self.damping_s_per_m,
            });
        }
        Ok(())
    }
}

/// One ellipsoid's contribution to one cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactSample {
    /// Cell index, row-major.
    pub cell: usize,
    /// Ellipsoid index in the model.
    pub ellipsoid: usize,
    /// The ellipsoid's body.
    pub body: BodyIndex,
    /// Penetration d, m.
    pub penetration_m: f64,
    /// Sinking rate s' of the sole surface, m/s, the rate the damping uses
    /// (module docs; = d' unless the line lies wholly below the ground;
    /// 0 without body twists).
    pub penetration_rate_m_per_s: f64,
    /// Pressure from this ellipsoid, Pa.
    pub pressure_pa: f64,
    /// dp / d(pose twist of `body`) `[omega; v]`, Pa/rad and Pa/m. Exact
    /// for the elastic model; with damping the rate d' is held fixed.
    pub d_pressure_d_twist: [f64; 6],
    /// dp / d(ground height), Pa/m.
    pub d_pressure_d_ground: f64,
    /// dp / d(body velocity twist) `[omega; v]`, Pa s/rad and Pa s/m
    /// (k c d ds/dtwist; zero without damping).
    pub d_pressure_d_velocity: [f64; 6],
    /// dd / d(pose twist of `body`), m/rad and m/m.
    pub d_penetration_d_twist: [f64; 6],
}

/// Totals of one evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactSummary {
    /// Vertical force on the foot, N (along lab up).
    pub force_n: f64,
    /// Centre of pressure on the ground plane, lab, m; None without contact.
    pub cop_lab_m: Option<Vector3<f64>>,
    /// dF / d(ground height), N/m.
    pub d_force_d_ground: f64,
    /// Cells with pressure.
    pub contact_cells: usize,
    /// Vertical lines evaluated (cells inside footprint rectangles): the
    /// evaluation's cost, for checking that far cells cost nothing.
    pub lines_evaluated: usize,
}

/// Preallocated buffers of [`evaluate`], for one model and plate.
#[derive(Debug, Clone)]
pub struct ContactWorkspace {
    cells: usize,
    ellipsoids: usize,
    bodies: usize,
    pressure_pa: Vec<f64>,
    touched_flag: Vec<bool>,
    touched: Vec<usize>,
    samples: Vec<ContactSample>,
    world: Vec<WorldEllipsoid>,
    d_force_d_twist: Vec<[f64; 6]>,
    penetration_volume_m3: Vec<f64>,
}

impl ContactWorkspace {
    /// Buffers for `model` on `plate` with `bodies` body poses per call.
    /// Capacity is the worst case (every active cell under every
    /// ellipsoid), so no evaluation reallocates.
    pub fn new(model: &ContactModel, plate: &ContactPlate, bodies: usize) -> Self {
        let n = plate.cell_count();
        let m = model.ellipsoids.len();
        let active = plate.active.iter().filter(|a| **a).count();
        ContactWorkspace {
            cells: n,
            ellipsoids: m,
            bodies,
            pressure_pa: vec![0.0; n],
            touched_flag: vec![false; n],
            touched: Vec::with_capacity(active),
            samples: Vec::with_capacity(active * m),
            world: Vec::with_capacity(m),
            d_force_d_twist: vec![[0.0; 6]; bodies],
            penetration_volume_m3: vec![0.0; m],
        }
    }

    /// Pressure per cell, Pa, row-major (the last evaluation).
    pub fn pressure_pa(&self) -> &[f64] {
        &self.pressure_pa
    }

    /// Cells with a contribution in the last evaluation (each once).
    pub fn contact_cells(&self) -> &[usize] {
        &self.touched
    }

    /// Every (cell, ellipsoid) contribution of the last evaluation; the
    /// gradient of cell i's pressure with respect to body b's twist is the
    /// sum of `d_pressure_d_twist` over the samples with that cell and body.
    pub fn samples(&self) -> &[ContactSample] {
        &self.samples
    }

    /// dF / d(twist) per body `[omega; v]`, N/rad and N/m.
    pub fn d_force_d_twist(&self) -> &[[f64; 6]] {
        &self.d_force_d_twist
    }

    /// Per ellipsoid, the penetration volume sum_cells d A_cell, m^3: its
    /// force is k times this (used by the stiffness fit).
    pub fn penetration_volume_m3(&self) -> &[f64] {
        &self.penetration_volume_m3
    }

    /// The ellipsoids in the lab at the last evaluation's poses.
    pub fn world_ellipsoids(&self) -> &[WorldEllipsoid] {
        &self.world
    }
}

/// Pressure on every plate cell for the given body poses.
///
/// `body_to_world[b]` is body b's pose in the lab; `ground_height_m` shifts
/// the ground plane along lab up from the plate surface (m);
/// `body_twists` (optional, `[omega; v]` per body, lab frame, about the body
/// origin) give penetration rates for the damped model. Results are in the
/// workspace ([`ContactWorkspace::pressure_pa`], samples with gradients,
/// force gradient) and the returned summary.
pub fn evaluate(
    model: &ContactModel,
    plate: &ContactPlate,
    body_to_world: &[Isometry3<f64>],
    ground_height_m: f64,
    body_twists: Option<&[[f64; 6]]>,
    ws: &mut ContactWorkspace,
) -> Result<ContactSummary, ContactError> {
    let n = plate.cell_count();
    if ws.cells != n || ws.ellipsoids != model.ellipsoids.len() || ws.bodies != body_to_world.len()
    {
        return Err(ContactError::WorkspaceMismatch {
            ws_cells: ws.cells,
            ws_ellipsoids: ws.ellipsoids,
            ws_bodies: ws.bodies,
            cells: n,
            ellipsoids: model.ellipsoids.len(),
            bodies: body_to_world.len(),
        });
    }
    check_inputs(body_to_world, ground_height_m, body_twists)?;
    // reset only what the last evaluation touched
    for &c in &ws.touched {
        ws.pressure_pa[c] = 0.0;
        ws.touched_flag[c] = false;
    }
    ws.touched.clear();
    ws.samples.clear();
    ws.world.clear();
    for d in ws.d_force_d_twist.iter_mut() {
        *d = [0.0; 6];
    }
    for v in ws.penetration_volume_m3.iter_mut() {
        *v = 0.0;
    }

    let damping = model.damping_s_per_m;
    let area = plate.cell_area_m2;
    let ground_shift = LAB_UP * ground_height_m;
    let ground_level = plate.surface_height_m() + ground_height_m;
    let mut force = 0.0;
    let mut d_force_d_ground = 0.0;
    let mut cop_sum = Vector3::zeros();
    let mut lines = 0;

    for (ei, e) in model.ellipsoids.iter().enumerate() {
        let b = e.body.0;
        let we = posed(e, ei, body_to_world)?;
        ws.world.push(we);
        let Some((rows, cols)) = cap_window(&we, plate, ground_level) else {
            continue;
        };
        let twist = body_twists.and_then(|t| t.get(b));
        let vertical = we.vertical_terms();
        for (cell, x) in window_cells(plate, rows, cols, ground_shift) {
            lines += 1;
            let Some(pen) = we.penetration_with(&vertical, &x) else {
                continue;
            };
            let k = e.stiffness_pa_per_m;
            let rate = match twist {
                Some(t) => (0..6)
                    .map(|i| pen.d_sole_depth_d_twist[i] * t[i])
                    .sum::<f64>(),
                None => 0.0,
            };
            // The damped rate is clamped: at the outline of an ellipsoid
            // sunk past its widest level the chord's rate grows like
            // 1/sqrt, so d * d' would stay finite there and the damped
            // pressure would jump to 0 across the outline.
            let damped_rate = rate.clamp(-MAX_DAMPED_RATE_M_PER_S, MAX_DAMPED_RATE_M_PER_S);
            let rate_free = damped_rate == rate;
            let factor = 1.0 + damping * damped_rate;
            let (p, dp_pose, dp_ground, dp_vel) = if factor > 0.0 {
                let s = k * factor;
                (
                    s * pen.depth_m,
                    pen.d_depth_d_twist.map(|d| s * d),
                    s * pen.d_depth_d_ground,
                    pen.d_sole_depth_d_twist.map(|d| {
                        if rate_free {
                            k * damping * pen.depth_m * d
                        } else {
                            0.0
                        }
                    }),
                )
            } else {
                (0.0, [0.0; 6], 0.0, [0.0; 6])
            };
            ws.pressure_pa[cell] += p;
            if !ws.touched_flag[cell] {
                ws.touched_flag[cell] = true;
                ws.touched.push(cell);
            }
            ws.penetration_volume_m3[ei] += pen.depth_m * area;
            force += p * area;
            d_force_d_ground += dp_ground * area;
            cop_sum += x * p;
            if let Some(df) = ws.d_force_d_twist.get_mut(b) {
                for i in 0..6 {
                    df[i] += dp_pose[i] * area;
                }
            }
            ws.samples.push(ContactSample {
                cell,
                ellipsoid: ei,
                body: e.body,
                penetration_m: pen.depth_m,
                penetration_rate_m_per_s: rate,
                pressure_pa: p,
                d_pressure_d_twist: dp_pose,
                d_pressure_d_ground: dp_ground,
                d_pressure_d_velocity: dp_vel,
                d_penetration_d_twist: pen.d_depth_d_twist,
            });
        }
    }
    let cop_lab_m = if force > 0.0 {
        Some(cop_sum * (area / force))
    } else {
        None
    };
    Ok(ContactSummary {
        force_n: force,
        cop_lab_m,
        d_force_d_ground,
        contact_cells: ws.touched.len(),
        lines_evaluated: lines,
    })
}

/// Checks poses, ground height and twists shared by [`evaluate`] and [`visit_contact`].
fn check_inputs(
    body_to_world: &[Isometry3<f64>],
    ground_height_m: f64,
    body_twists: Option<&[[f64; 6]]>,
) -> Result<(), ContactError> {
    if !ground_height_m.is_finite() {
        return Err(ContactError::NonFinite {
            what: "ground height",
        });
    }
    if let Some(t) = body_twists {
        if t.len() != body_to_world.len() {
            return Err(ContactError::LengthMismatch {
                what: "body twists",
                expected: body_to_world.len(),
                got: t.len(),
            });
        }
        if t.iter().flatten().any(|v| !v.is_finite()) {
            return Err(ContactError::NonFinite { what: "body twist" });
        }
    }
    Ok(())
}

/// The plate rows and columns under the part of `we` below `ground_level`:
/// the bounding rectangle (along the plate axes) of its shadow, widened by
/// [`CAP_WINDOW_MARGIN_M`] against rounding; lines outside it cannot
/// penetrate. `None` when the ellipsoid's lowest point is above the ground.
fn cap_window(
    we: &WorldEllipsoid,
    plate: &ContactPlate,
    ground_level: f64,
) -> Option<(std::ops::Range<usize>, std::ops::Range<usize>)> {
    if we.lowest_height_m() >= ground_level {
        return None;
    }
    let origin = Vector3::from(plate.pose.origin);
    let row_axis = Vector3::from(plate.pose.row_axis);
    let col_axis = Vector3::from(plate.pose.col_axis);
    let rel = we.centre_m - origin;
    let (u_c, v_c) = (rel.dot(&row_axis), rel.dot(&col_axis));
    let (u_lo, u_hi) = we.cap_range_along(&row_axis, ground_level)?;
    let (v_lo, v_hi) = we.cap_range_along(&col_axis, ground_level)?;
    let margin = CAP_WINDOW_MARGIN_M;
    let rows = ContactPlate::index_range(
        u_c + u_lo - margin,
        u_c + u_hi + margin,
        plate.row_pitch_m,
        plate.first_cell.0,
        plate.rows,
    );
    let cols = ContactPlate::index_range(
        v_c + v_lo - margin,
        v_c + v_hi + margin,
        plate.col_pitch_m,
        plate.first_cell.1,
        plate.cols,
    );
    Some((rows, cols))
}

/// Ellipsoid `ei` checked and posed in the lab by its body's pose.
fn posed(
    e: &ContactEllipsoid,
    ei: usize,
    body_to_world: &[Isometry3<f64>],
) -> Result<WorldEllipsoid, ContactError> {
    e.validate(ei)?;
    let b = e.body.0;
    let pose = body_to_world.get(b).ok_or(ContactError::MissingBodyPose {
        ellipsoid: ei,
        body: b,
        poses: body_to_world.len(),
    })?;
    if pose.translation.vector.iter().any(|v| !v.is_finite())
        || pose.rotation.coords.iter().any(|v| !v.is_finite())
    {
        return Err(ContactError::NonFinite { what: "body pose" });
    }
    Ok(e.in_world(pose))
}

/// The active cells of a [`cap_window`] with their points on the ground
/// (the plate cell shifted by `ground_shift`), lab, m.
fn window_cells<'p>(
    plate: &'p ContactPlate,
    rows: std::ops::Range<usize>,
    cols: std::ops::Range<usize>,
    ground_shift: Vector3<f64>,
) -> impl Iterator<Item = (usize, Vector3<f64>)> + 'p {
    rows.flat_map(move |row| cols.clone().map(move |col| row * plate.cols + col))
        .filter(|&cell| plate.active.get(cell).copied().unwrap_or(false))
        .filter_map(move |cell| {
            plate
                .cell_lab_m
                .get(cell)
                .map(|x0| (cell, x0 + ground_shift))
        })
}

/// One cell's pressure from one ellipsoid, as [`visit_contact`] reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CellContact {
    /// Ellipsoid index in the model.
    pub ellipsoid: usize,
    /// The ellipsoid's body.
    pub body: BodyIndex,
    /// Cell index, row-major.
    pub cell: usize,
    /// The cell's point on the ground, lab, m.
    pub point_lab_m: Vector3<f64>,
    /// Pressure from this ellipsoid, Pa (> 0).
    pub pressure_pa: f64,
}

/// The pressures of [`evaluate`] without its gradients, samples or
/// workspace, for the forward simulations: calls `visit` once per
/// (cell, ellipsoid) with a positive pressure and returns the vertical
/// force, N. Same pressures as [`evaluate`] (same depth, same damped
/// sinking rate, same clamps; checked by `tests/contact_foundation.rs`);
/// allocation-free.
pub fn visit_contact<F>(
    model: &ContactModel,
    plate: &ContactPlate,
    body_to_world: &[Isometry3<f64>],
    ground_height_m: f64,
    body_twists: &[[f64; 6]],
    mut visit: F,
) -> Result<f64, ContactError>
where
    F: FnMut(&CellContact),
{
    check_inputs(body_to_world, ground_height_m, Some(body_twists))?;
    let damping = model.damping_s_per_m;
    let area = plate.cell_area_m2;
    let ground_shift = LAB_UP * ground_height_m;
    let ground_level = plate.surface_height_m() + ground_height_m;
    let mut force = 0.0;
    for (ei, e) in model.ellipsoids.iter().enumerate() {
        let we = posed(e, ei, body_to_world)?;
        // check_inputs: as many twists as poses, so the pose's body has one.
        let Some(twist) = body_twists.get(e.body.0) else {
            continue;
        };
        let Some((rows, cols)) = cap_window(&we, plate, ground_level) else {
            continue;
        };
        let vertical = we.vertical_terms();
        let k = e.stiffness_pa_per_m;
        for (cell, x) in window_cells(plate, rows, cols, ground_shift) {
            let Some((depth, rate)) = we.depth_and_sinking_rate(&vertical, &x, twist) else {
                continue;
            };
            let damped_rate = rate.clamp(-MAX_DAMPED_RATE_M_PER_S, MAX_DAMPED_RATE_M_PER_S);
            let factor = 1.0 + damping * damped_rate;
            if !(factor > 0.0) {
                continue;
            }
            let p = k * factor * depth;
            force += p * area;
            visit(&CellContact {
                ellipsoid: ei,
                body: e.body,
                cell,
                point_lab_m: x,
                pressure_pa: p,
            });
        }
    }
    Ok(force)
}

/// The unnormalised penetration deficit of an ellipsoid that presses no
/// cell (docs/method.md 5: pulls a solver into contact): the smallest height of
/// its lower surface above a cell centre of its footprint (> 0), with
/// d/d(body twist) `[omega; v]`; `None` if no cell lies under it or it
/// already reaches below a cell. Ground at `ground_height_m` above the
/// plate surface.
pub fn nearest_gap(
    we: &WorldEllipsoid,
    plate: &ContactPlate,
    ground_height_m: f64,
) -> Option<(f64, [f64; 6])> {
    let origin = Vector3::from(plate.pose.origin);
    let (row_axis, col_axis) = (
        Vector3::from(plate.pose.row_axis),
        Vector3::from(plate.pose.col_axis),
    );
    let rel = we.centre_m - origin;
    let (u_c, v_c) = (rel.dot(&row_axis), rel.dot(&col_axis));
    let (hu, hv) = (
        we.half_extent_along(&row_axis),
        we.half_extent_along(&col_axis),
    );
    let rows = ContactPlate::index_range(
        u_c - hu,
        u_c + hu,
        plate.row_pitch_m,
        plate.first_cell.0,
        plate.rows,
    );
    let cols = ContactPlate::index_range(
        v_c - hv,
        v_c + hv,
        plate.col_pitch_m,
        plate.first_cell.1,
        plate.cols,
    );
    let mut best: Option<(f64, [f64; 6])> = None;
    for row in rows {
        for col in cols.clone() {
            let cell = row * plate.cols + col;
            if !plate.active.get(cell).copied().unwrap_or(false) {
                continue;
            }
            let Some(x0) = plate.cell_lab_m.get(cell) else {
                continue;
            };
            let x = x0 + LAB_UP * ground_height_m;
            if let Some((y, d)) = we.lower_surface_height(&x) {
                if y <= 0.0 {
                    return None;
                }
                if best.is_none_or(|(b, _)| y < b) {
                    best = Some((y, d));
                }
            }
        }
    }
    best
}
