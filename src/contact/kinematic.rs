//! Pressure gradients in the model's coordinates: the twist gradients of
//! [`super::foundation::evaluate`] chained with the model's body Jacobians,
//! and conversions between the model's contact slots and a
//! [`ContactModel`].
//!
//! Chain rule: a body b's lab twist is `[omega; v] = J_b(q) qdot`, J_b the
//! 6 x n spatial Jacobian at the body origin ([`KinematicsWorkspace::body_jacobian`]
//! with the point at the body-frame origin: angular rows, then the linear
//! velocity of that point). So for cell i,
//! dp_i/dq = sum over samples s of cell i: (dp_s/dtwist_{b(s)}) J_{b(s)},
//! and dF/dq = sum_b (dF/dtwist_b) J_b.

use nalgebra::{Matrix3xX, Point3, UnitQuaternion};

use super::ellipsoid::ContactEllipsoid;
use super::foundation::{ContactModel, ContactWorkspace};
use super::plate::ContactPlate;
use super::{BodyIndex, ContactError, Region};
use crate::model::{self, BodyId, ContactRegion, KinematicsWorkspace, Model};

impl From<BodyId> for BodyIndex {
    fn from(b: BodyId) -> Self {
        BodyIndex(b.0)
    }
}

impl From<ContactRegion> for Region {
    fn from(r: ContactRegion) -> Self {
        match r {
            ContactRegion::Calcaneus => Region::Calcaneus,
            ContactRegion::Midfoot => Region::Midfoot,
            ContactRegion::Forefoot => Region::Forefoot,
            ContactRegion::Toes => Region::Toes,
        }
    }
}

impl From<Region> for ContactRegion {
    fn from(r: Region) -> Self {
        match r {
            Region::Calcaneus => ContactRegion::Calcaneus,
            Region::Midfoot => ContactRegion::Midfoot,
            Region::Forefoot => ContactRegion::Forefoot,
            Region::Toes => ContactRegion::Toes,
        }
    }
}

impl ContactEllipsoid {
    /// The model's form of this ellipsoid (for [`Model::with_contact_ellipsoid`]).
    pub fn to_model(&self) -> model::ContactEllipsoid {
        model::ContactEllipsoid {
            centre_in_body: Point3::from(self.centre_in_body_m),
            axes_in_body: UnitQuaternion::from_rotation_matrix(&self.axes_in_body),
            semi_axes: self.semi_axes_m,
            stiffness: self.stiffness_pa_per_m,
        }
    }
}

impl ContactModel {
    /// The contact model held in `model`'s contact slots (slots without a
    /// fitted ellipsoid are skipped), with damping `damping_s_per_m`.
    pub fn from_model_slots(model: &Model, damping_s_per_m: f64) -> ContactModel {
        let ellipsoids = model
            .contact_slots()
            .iter()
            .filter_map(|s| {
                s.ellipsoid.as_ref().map(|e| ContactEllipsoid {
                    region: s.region.into(),
                    body: s.body.into(),
                    centre_in_body_m: e.centre_in_body.coords,
                    axes_in_body: e.axes_in_body.to_rotation_matrix(),
                    semi_axes_m: e.semi_axes,
                    stiffness_pa_per_m: e.stiffness,
                })
            })
            .collect();
        ContactModel {
            ellipsoids,
            damping_s_per_m,
        }
    }

    /// A copy of `model` with these ellipsoids in its slots; None if the
    /// model has no slot for one of the regions.
    pub fn into_model_slots(&self, model: &Model) -> Option<Model> {
        let mut m = model.clone();
        for e in &self.ellipsoids {
            m = m.with_contact_ellipsoid(e.region.into(), e.to_model())?;
        }
        Some(m)
    }
}

/// Preallocated buffers of [`pressure_jacobian`].
#[derive(Debug, Clone)]
pub struct PressureJacobianWorkspace {
    coords: usize,
    carries: Vec<bool>,
    angular: Vec<Matrix3xX<f64>>,
    linear: Vec<Matrix3xX<f64>>,
    row_of_cell: Vec<usize>,
    rows: Vec<usize>,
    jacobian: Vec<f64>,
    d_force_dq: Vec<f64>,
}

impl PressureJacobianWorkspace {
    /// Buffers for `model` (coordinates, bodies), `contact` and `plate`.
    pub fn new(model: &Model, contact: &ContactModel, plate: &ContactPlate) -> Self {
        let n = model.coordinate_count();
        let bodies = model.bodies().len();
        let mut carries = vec![false; bodies];
        for e in &contact.ellipsoids {
            if let Some(c) = carries.get_mut(e.body.0) {
                *c = true;
            }
        }
        let active = plate.active.iter().filter(|a| **a).count();
        PressureJacobianWorkspace {
            coords: n,
            carries,
            angular: vec![Matrix3xX::zeros(n); bodies],
            linear: vec![Matrix3xX::zeros(n); bodies],
            row_of_cell: vec![usize::MAX; plate.cell_count()],
            rows: Vec::with_capacity(active),
            jacobian: vec![0.0; active * n],
            d_force_dq: vec![0.0; n],
        }
    }

    /// The cells of the Jacobian's rows (the contact cells of the last
    /// contact evaluation, in its order).
    pub fn rows(&self) -> &[usize] {
        &self.rows
    }

    /// dp/dq of row r (cell `rows()[r]`), Pa per rad or per m, one entry
    /// per coordinate; None past the last row.
    pub fn row(&self, r: usize) -> Option<&[f64]> {
        if r >= self.rows.len() {
            return None;
        }
        self.jacobian.get(r * self.coords..(r + 1) * self.coords)
    }

    /// dF/dq of the vertical force, N per rad or per m.
    pub fn d_force_dq(&self) -> &[f64] {
        &self.d_force_dq
    }

    /// Adds `d_twist . J_body` (a gradient with respect to `body`'s twist,
    /// chained to the coordinates) into `out` (one entry per coordinate),
    /// using the body Jacobians of the last [`pressure_jacobian`] call
    /// (only bodies carrying an ellipsoid have one; others add nothing).
    pub fn add_twist_gradient(&self, body: BodyIndex, d_twist: &[f64; 6], out: &mut [f64]) {
        let b = body.0;
        if !self.carries.get(b).copied().unwrap_or(false) {
            return;
        }
        let (Some(ang), Some(lin)) = (self.angular.get(b), self.linear.get(b)) else {
            return;
        };
        let d = d_twist;
        for (q, o) in out.iter_mut().enumerate().take(self.coords) {
            let a = ang.column(q);
            let l = lin.column(q);
            *o += d[0] * a[0] + d[1] * a[1] + d[2] * a[2] + d[3] * l[0] + d[4] * l[1] + d[5] * l[2];
        }
    }
}

/// dp/dq for every contact cell and dF/dq, from the last
/// [`super::foundation::evaluate`] (in `contact_ws`) at the poses of `kin`
/// (which must be updated to the same q). Does not allocate.
pub fn pressure_jacobian(
    model: &Model,
    kin: &KinematicsWorkspace,
    contact_ws: &ContactWorkspace,
    ws: &mut PressureJacobianWorkspace,
) -> Result<(), ContactError> {
    let n = ws.coords;
    if model.coordinate_count() != n || ws.carries.len() != model.bodies().len() {
        return Err(ContactError::LengthMismatch {
            what: "coordinates of the Jacobian workspace",
            expected: n,
            got: model.coordinate_count(),
        });
    }
    for (b, carries) in ws.carries.iter().enumerate() {
        if !carries {
            continue;
        }
        let (Some(ang), Some(lin)) = (ws.angular.get_mut(b), ws.linear.get_mut(b)) else {
            continue;
        };
        kin.body_jacobian(model, BodyId(b), &Point3::origin(), ang, lin)
            .map_err(|_| ContactError::MissingBodyPose {
                ellipsoid: 0,
                body: b,
                poses: kin.body_poses().len(),
            })?;
    }
    for &c in &ws.rows {
        if let Some(r) = ws.row_of_cell.get_mut(c) {
            *r = usize::MAX;
        }
    }
    ws.rows.clear();
    let cells = contact_ws.contact_cells();
    if cells.len() * n > ws.jacobian.len() || contact_ws.pressure_pa().len() != ws.row_of_cell.len()
    {
        return Err(ContactError::WorkspaceMismatch {
            ws_cells: ws.row_of_cell.len(),
            ws_ellipsoids: 0,
            ws_bodies: ws.carries.len(),
            cells: contact_ws.pressure_pa().len(),
            ellipsoids: 0,
            bodies: model.bodies().len(),
        });
    }
    for (r, &c) in cells.iter().enumerate() {
        ws.row_of_cell[c] = r;
        ws.rows.push(c);
    }
    for v in ws.jacobian[..cells.len() * n].iter_mut() {
        *v = 0.0;
    }
    for s in contact_ws.samples() {
        let b = s.body.0;
        let (Some(ang), Some(lin), Some(&r)) = (
            ws.angular.get(b),
            ws.linear.get(b),
            ws.row_of_cell.get(s.cell),
        ) else {
            continue;
        };
        let d = &s.d_pressure_d_twist;
        let Some(row) = ws.jacobian.get_mut(r * n..(r + 1) * n) else {
            continue;
        };
        // columns of the 3 x n Jacobians, contiguous (column-major)
        let cols = ang
            .as_slice()
            .chunks_exact(3)
            .zip(lin.as_slice().chunks_exact(3));
        for (out, (a, l)) in row.iter_mut().zip(cols) {
            *out +=
                d[0] * a[0] + d[1] * a[1] + d[2] * a[2] + d[3] * l[0] + d[4] * l[1] + d[5] * l[2];
        }
    }
    for v in ws.d_force_dq.iter_mut() {
        *v = 0.0;
    }
    for (b, df) in contact_ws.d_force_d_twist().iter().enumerate() {
        let (Some(ang), Some(lin)) = (ws.angular.get(b), ws.linear.get(b)) else {
            continue;
        };
        if !ws.carries.get(b).copied().unwrap_or(false) {
            continue;
        }
        for (q, out) in ws.d_force_dq.iter_mut().enumerate() {
            let a = ang.column(q);
            let l = lin.column(q);
            *out += df[0] * a[0]
                + df[1] * a[1]
                + df[2] * a[2]
                + df[3] * l[0]
                + df[4] * l[1]
                + df[5] * l[2];
        }
    }
    Ok(())
}

/// Where an attached ellipsoid's centre starts, before placement.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InitialCentre {
    /// The model slot's anatomical guess (thesis A.1 / docs/method.md 4.5:
    /// centre of calcaneus, centre of midfoot, 3rd metatarsal head, hallux).
    Anatomical,
    /// Over the fitted footprint: the fit's horizontal position, lowered so
    /// its lowest point is 1 mm below the plate surface (the virtual points
    /// lie up to s below the plate; only the shape is kept). A start closer
    /// to the measured pressure than the anatomical guess when the poses
    /// are right.
    FittedFootprint,
}

/// Contact ellipsoids from the region fits, attached to the model's slot
/// bodies at the poses `body_to_world` (model body order; the frame the
/// placement will use). Orientation in the body: R_body^T R_fit (the fit's
/// lab axes held at that pose). Returns the model and the regions left
/// out (no fit, or no slot in the model).
pub fn attach_fits(
    reports: &[super::RegionFitReport],
    model: &Model,
    body_to_world: &[nalgebra::Isometry3<f64>],
    plate: &ContactPlate,
    stiffness_pa_per_m: f64,
    initial: InitialCentre,
) -> (ContactModel, Vec<Region>) {
    let mut ellipsoids = Vec::new();
    let mut missing = Vec::new();
    for r in reports {
        let slot = model
            .contact_slots()
            .iter()
            .find(|s| Region::from(s.region) == r.region);
        let (Some(fit), Some(slot)) = (r.fit.as_ref(), slot) else {
            missing.push(r.region);
            continue;
        };
        let Some(pose) = body_to_world.get(slot.body.0) else {
            missing.push(r.region);
            continue;
        };
        let axes_in_body = pose.rotation.to_rotation_matrix().inverse() * fit.axes;
        let mut e = ContactEllipsoid {
            region: r.region,
            body: slot.body.into(),
            centre_in_body_m: slot.initial_centre_in_body.coords,
            axes_in_body,
            semi_axes_m: fit.semi_axes_m,
            stiffness_pa_per_m,
        };
        if initial == InitialCentre::FittedFootprint {
            e.centre_in_body_m = pose
                .inverse_transform_point(&Point3::from(fit.centre_m))
                .coords;
            let w = e.in_world(pose);
            let drop = plate.surface_height_m() - 1e-3 - w.lowest_height_m();
            let target = w.centre_m + super::plate::LAB_UP * drop;
            e.centre_in_body_m = pose.inverse_transform_point(&Point3::from(target)).coords;
        }
        ellipsoids.push(e);
    }
    (
        ContactModel {
            ellipsoids,
            damping_s_per_m: 0.0,
        },
        missing,
    )
}
