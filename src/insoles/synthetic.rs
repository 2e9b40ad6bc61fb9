//! A synthetic stance for tests and benchmarks: the built-in model rolling
//! over a 64 x 64 footscan-sized plate (7.62 x 5.08 mm cells, thesis 5.2),
//! heel strike to toe off, pressed into its own ellipsoid sole so that the
//! vertical force follows a double-hump walking profile.
//!
//! Every number here is ours (a plausible walking stance, not a
//! measurement): stance 0.6 s at 100 Hz; peak force 1.1 x `body_weight_n`;
//! foot pitch +0.2 rad (toes up) at heel strike, flat from 15 % to 55 %,
//! -0.6 rad (heel up) at toe off; shank lean from +0.25 rad to -0.55 rad;
//! small subtalar, midtarsal and ray motions (<= 0.05 rad). The foot does
//! not slide: the shank translation keeps the midfoot origin's x fixed.

use super::{PredictError, StanceTrial};
use crate::contact::{
    evaluate, BodyIndex, ContactEllipsoid, ContactModel, ContactPlate, ContactWorkspace, PlatePose,
    Region,
};
use crate::model::{ContactRegion, FootCoord, KinematicsWorkspace, Model};
use crate::recording::PressureGrid;
use nalgebra::Vector3;

/// Options of [`synthetic_trial`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SyntheticTrialOptions {
    /// Frames (>= 10; default 61: 0.6 s at 100 Hz).
    pub frames: usize,
    /// Stance duration, s (default 0.6).
    pub stance_s: f64,
    /// Body weight whose 1.1 multiple is the force peak, N (default 700).
    pub body_weight_n: f64,
    /// Hunt-Crossley damping of the contact, s/m (default 1.0; ours).
    pub contact_damping_s_per_m: f64,
}

impl Default for SyntheticTrialOptions {
    fn default() -> Self {
        SyntheticTrialOptions {
            frames: 61,
            stance_s: 0.6,
            body_weight_n: 700.0,
            contact_damping_s_per_m: 1.0,
        }
    }
}

fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// The synthetic stance (see module docs) on `model` (standard coordinates).
pub fn synthetic_trial(
    model: &Model,
    opts: &SyntheticTrialOptions,
) -> Result<StanceTrial, PredictError> {
    if !model.has_standard_coordinates() || model.foot_bodies().is_none() || opts.frames < 10 {
        return Err(PredictError::Model(
            "synthetic trial needs the standard model and >= 10 frames".into(),
        ));
    }
    let fb = model
        .foot_bodies()
        .ok_or_else(|| PredictError::Model("no foot bodies".into()))?;
    // Sole: one ellipsoid per contact slot, semi-axes along the body's anatomical axes.
    let mut ellipsoids = Vec::new();
    for slot in model.contact_slots() {
        let (region, semi) = match slot.region {
            ContactRegion::Calcaneus => (Region::Calcaneus, Vector3::new(0.035, 0.02, 0.03)),
            ContactRegion::Midfoot => (Region::Midfoot, Vector3::new(0.04, 0.012, 0.022)),
            ContactRegion::Forefoot => (Region::Forefoot, Vector3::new(0.03, 0.015, 0.05)),
            ContactRegion::Toes => (Region::Toes, Vector3::new(0.025, 0.01, 0.04)),
        };
        let anat = model
            .reference_rotation(slot.body)
            .copied()
            .unwrap_or_else(nalgebra::UnitQuaternion::identity);
        ellipsoids.push(ContactEllipsoid {
            region,
            body: BodyIndex(slot.body.0),
            centre_in_body_m: slot.initial_centre_in_body.coords,
            axes_in_body: anat.inverse().to_rotation_matrix(),
            semi_axes_m: semi,
            stiffness_pa_per_m: crate::contact::DEFAULT_STIFFNESS_PA_PER_M,
        });
    }
    let contact = ContactModel {
        ellipsoids,
        damping_s_per_m: opts.contact_damping_s_per_m,
    };
    let grid = PressureGrid {
        rows: 64,
        cols: 64,
        row_pitch_m: 7.62e-3,
        col_pitch_m: 5.08e-3,
        first_cell: (0, 0),
        active: vec![true; 64 * 64],
    };
    let mut kin = KinematicsWorkspace::new(model);
    let q0 = model.default_coordinates();
    kin.update(model, &q0)
        .map_err(|e| PredictError::Model(e.to_string()))?;
    let mid0 = kin
        .body_to_world(fb.midfoot)
        .map_err(|e| PredictError::Model(e.to_string()))?
        .translation
        .vector;
    let pose = PlatePose {
        origin: [mid0.x - 0.3, 0.0, mid0.z - 0.16],
        row_axis: [1.0, 0.0, 0.0],
        col_axis: [0.0, 0.0, 1.0],
    };
    let plate = ContactPlate::new(&grid, pose).map_err(|e| PredictError::Contact(e.to_string()))?;
    let mut cws = ContactWorkspace::new(&contact, &plate, model.bodies().len());
    let nf = opts.frames;
    let dt = opts.stance_s / (nf - 1) as f64;
    let mut frames = Vec::with_capacity(nf);
    for i in 0..nf {
        let s = i as f64 / (nf - 1) as f64;
        let pitch = 0.2 * (1.0 - smoothstep(s / 0.15)) - 0.6 * smoothstep((s - 0.55) / 0.45);
        let lean = 0.25 - 0.8 * s;
        let mut q = q0.clone();
        q[FootCoord::ShankTilt.index()] = pitch + lean;
        q[FootCoord::AnkleAngle.index()] = -lean;
        let w = 2.0 * std::f64::consts::PI * s;
        q[FootCoord::SubtalarAngle.index()] += 0.05 * w.sin();
        q[FootCoord::MidtarsalAp.index()] += 0.03 * (w + 0.5).sin();
        q[FootCoord::MidtarsalOblique.index()] += 0.02 * w.cos();
        q[FootCoord::TmtRay1.index()] += 0.02 * (w + 1.0).sin();
        q[FootCoord::TmtRay5.index()] += 0.015 * (w - 1.0).sin();
        q[FootCoord::MtpFlexion.index()] += (-pitch).max(0.0);
        // Target force: double hump, 5 % of body weight at the ends.
        let target = opts.body_weight_n
            * (0.05
                + 0.95
                    * (std::f64::consts::PI * s).sin()
                    * (0.85 + 0.25 * (3.0 * std::f64::consts::PI * s).sin().abs()));
        // No sliding: fix the midfoot origin's x.
        let tx = FootCoord::ShankTx.index();
        let ty = FootCoord::ShankTy.index();
        q[tx] = q0[tx];
        kin.update(model, &q)
            .map_err(|e| PredictError::Model(e.to_string()))?;
        let mx = kin
            .body_to_world(fb.midfoot)
            .map_err(|e| PredictError::Model(e.to_string()))?
            .translation
            .vector
            .x;
        q[tx] += mid0.x - mx;
        // Vertical: bisection on shank_ty for the target force.
        let (mut lo, mut hi) = (q0[ty] - 0.15, q0[ty] + 0.15);
        for _ in 0..50 {
            q[ty] = 0.5 * (lo + hi);
            kin.update(model, &q)
                .map_err(|e| PredictError::Model(e.to_string()))?;
            let f = evaluate(&contact, &plate, kin.body_poses(), 0.0, None, &mut cws)
                .map_err(|e| PredictError::Contact(e.to_string()))?
                .force_n;
            if f > target {
                lo = q[ty];
            } else {
                hi = q[ty];
            }
        }
        frames.push(q);
    }
    Ok(StanceTrial {
        model: model.clone(),
        dt_s: dt,
        q: frames,
        contact,
        plate,
        ground_height_m: 0.0,
    })
}
