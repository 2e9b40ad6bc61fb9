//! Joint moments in static cases with answers by hand: foot flat (all
//! coordinates zero, no motion), the body weight on one region at a known
//! centre of pressure.
//!
//! Built-in right-foot model at zero coordinates (printed from
//! `builtin_foot.json` through forward kinematics): the ankle (talocrural)
//! axis passes through o = (0, 0.064, 0) m with unit direction
//! w = (-0.193935, -0.207695, 0.958776) (+ dorsiflexion).

use nalgebra::{Isometry3, Point3, Vector3};
use podokin::model::{self, FootCoord, KinematicsWorkspace, Model};
use podokin::moments::{joint_moments, MomentOptions, MomentsError, PressureInput, FOOT_MOMENTS};
use podokin::pressure::{MaskSource, Region, RegionMasks};
use podokin::recording::{
    ForcePlateSeries, ForceRecording, PressureFormat, PressureGrid, PressureRecording,
    SensorPlacement,
};
use podokin::upload_metadata::PlatePose;

const MASS_KG: f64 = 70.0;
const G: f64 = 9.80665;
const FRAMES: usize = 11;
const DT: f64 = 0.01;
/// 30 rows x 10 columns of 1 cm: covers lab x -0.1..0.2 m, z -0.05..0.05 m
/// in the pose `default_pose()`.
const ROWS: usize = 30;
const COLS: usize = 10;

fn default_pose() -> PlatePose {
    PlatePose {
        origin: [-0.1, 0.0, -0.05],
        row_axis: [1.0, 0.0, 0.0],
        col_axis: [0.0, 0.0, 1.0],
    }
}

/// Region of a cell by the lab x of its centre (the mask is ours to choose).
fn region_at_x(x: f64) -> Region {
    if x < 0.0 {
        Region::Calcaneus
    } else if x < 0.05 {
        Region::Midfoot
    } else if x < 0.12 {
        Region::Forefoot
    } else {
        Region::Toes
    }
}

/// Lab (x, z) of cell (r, c)'s centre under `pose`.
fn cell_lab(pose: &PlatePose, r: usize, c: usize) -> [f64; 2] {
    let p = pose.to_lab((r as f64 + 0.5) * 0.01, (c as f64 + 0.5) * 0.01, 0.0);
    [p.x, p.z]
}

/// A static trial: pressure `pa` on the cells listed (same every frame), the
/// masks labelled by lab x, and a constant GRF `force` at `cop`.
struct Static {
    rec: PressureRecording,
    masks: RegionMasks,
    pose: PlatePose,
    grf: ForceRecording,
}

fn static_trial(
    pose: PlatePose,
    loaded: &[((usize, usize), f64)],
    force: [f64; 3],
    cop: [f64; 3],
) -> Static {
    let n = ROWS * COLS;
    let grid = PressureGrid {
        rows: ROWS,
        cols: COLS,
        row_pitch_m: 0.01,
        col_pitch_m: 0.01,
        first_cell: (0, 0),
        active: vec![true; n],
    };
    let mut frame = vec![0.0; n];
    for &((r, c), pa) in loaded {
        frame[r * COLS + c] = pa;
    }
    let times: Vec<f64> = (0..FRAMES).map(|k| k as f64 * DT).collect();
    let rec = PressureRecording {
        grid,
        times_s: times.clone(),
        frames_pa: frame.iter().cycle().take(n * FRAMES).copied().collect(),
        peak_pa: None,
        placement: SensorPlacement::FloorPlate,
        side: None,
        format: PressureFormat::PodokinJson,
    };
    let regions = (0..n)
        .map(|i| Some(region_at_x(cell_lab(&pose, i / COLS, i % COLS)[0])))
        .collect();
    let masks = RegionMasks {
        regions,
        zones: vec![None; n],
        regions_source: MaskSource::Uploaded,
        zones_source: MaskSource::Uploaded,
        boundaries: None,
    };
    let grf = ForceRecording {
        rate_hz: 1.0 / DT,
        times_s: times,
        plates: vec![ForcePlateSeries {
            force_n: vec![force; FRAMES],
            cop_m: vec![Some(cop); FRAMES],
            free_moment_nm: vec![0.0; FRAMES],
        }],
    };
    Static {
        rec,
        masks,
        pose,
        grf,
    }
}

fn run(
    model: &Model,
    s: &Static,
    gravity: bool,
) -> Result<podokin::moments::JointMoments, MomentsError> {
    let q = vec![model.default_coordinates(); FRAMES];
    let times: Vec<f64> = (0..FRAMES).map(|k| k as f64 * DT).collect();
    let p = PressureInput {
        recording: &s.rec,
        masks: &s.masks,
        plate_pose: s.pose,
        pressure_start_s: 0.0,
    };
    let mut opts = MomentOptions::default();
    if !gravity {
        opts.gravity_in_world = [0.0; 3];
    }
    joint_moments(model, &q, &times, &s.grf, &p, MASS_KG, &opts)
}

/// Forefoot block: rows 18-19 (x 0.085, 0.095), columns 5-6 (z 0.005, 0.015)
/// in the default pose: COP (0.09, 0, 0.01) m.
fn forefoot_block(pa: f64) -> Vec<((usize, usize), f64)> {
    vec![((18, 5), pa), ((18, 6), pa), ((19, 5), pa), ((19, 6), pa)]
}

#[test]
fn body_weight_under_the_forefoot_by_hand() {
    let model = model::builtin();
    let w = MASS_KG * G; // 686.4655 N, lab up
    let s = static_trial(
        default_pose(),
        &forefoot_block(2e5),
        [0.0, w, 0.0],
        [0.09, 0.0, 0.01],
    );
    let m = run(&model, &s, false).unwrap();
    // By hand: r = p - o = (0.09, -0.064, 0.01) m, F = (0, W, 0):
    // r x F = (-r_z W, 0, r_x W); w . (r x F) = W (-w_x r_z + w_z r_x)
    //       = W (0.193935 * 0.01 + 0.958776 * 0.09) = W * 0.0882293 m
    //       = 60.566 N m of dorsiflexing external moment on the foot, so the
    // ankle's internal plantarflexor moment is +60.566 N m = 0.865237 N m/kg.
    let expected = w * (0.193935152102268 * 0.01 + 0.958776195602993 * 0.09) / MASS_KG;
    assert!((expected - 0.865237).abs() < 1e-5, "{expected}");
    for (k, v) in m.moments_nm_per_kg["ankle_plantarflexion"]
        .iter()
        .enumerate()
    {
        assert!((v - expected).abs() < 1e-9, "frame {k}: {v} vs {expected}");
    }
    // All of it on the forefoot body; the toes carry nothing, so the MTP
    // moments are zero; the phase means of a constant are the constant.
    assert!(m.region_share["forefoot"]
        .iter()
        .all(|s| (s - 1.0).abs() < 1e-15));
    for key in ["mtp_flexion", "mtp_abduction"] {
        assert!(
            m.moments_nm_per_kg[key].iter().all(|v| v.abs() < 1e-12),
            "{key}"
        );
    }
    for mean in m.phase_means_nm_per_kg["ankle_plantarflexion"].values() {
        assert!((mean - expected).abs() < 1e-9);
    }
    // The shank carries the whole load: its vertical generalised force
    // (shank_ty) balances W (the foot is weightless here).
    assert!((m.shank_peak_magnitude["shank_ty"] - w).abs() < 1e-6);
}

/// Lab joint axes at zero coordinates: (origin, unit axis) per coordinate,
/// from the joint frames (independent of the dynamics code).
fn axes(model: &Model) -> Vec<(FootCoord, Vector3<f64>, Vector3<f64>)> {
    let mut ws = KinematicsWorkspace::new(model);
    ws.update(model, &model.default_coordinates()).unwrap();
    let mut out = Vec::new();
    for j in model.joints() {
        let parent = j
            .parent
            .map(|p| *ws.body_to_world(p).unwrap())
            .unwrap_or(Isometry3::identity());
        let f = parent * j.frame_in_parent;
        for ax in &j.rotations {
            let Some(c) = ax.coord else { continue };
            let Some(fc) = FootCoord::ALL.iter().find(|fc| fc.index() == c.0) else {
                continue;
            };
            out.push((*fc, f.translation.vector, f.rotation * ax.axis.into_inner()));
        }
    }
    out
}

#[test]
fn every_foot_joint_moment_is_the_lever_arm_of_the_load_about_its_axis() {
    // Load split 2:1 over heel and forefoot: each part acts at its own COP
    // on its own body; a joint sees the parts distal to it.
    let model = model::builtin();
    let w = MASS_KG * G;
    let mut loaded = forefoot_block(1e5);
    // Heel block: rows 4-5 (x -0.055, -0.045), columns 4-5 (z -0.005, 0.005): COP (-0.05, 0, 0).
    loaded.extend([((4, 4), 2e5), ((4, 5), 2e5), ((5, 4), 2e5), ((5, 5), 2e5)]);
    let s = static_trial(default_pose(), &loaded, [0.0, w, 0.0], [0.0, 0.0, 0.0]);
    let m = run(&model, &s, false).unwrap();
    let parts = [
        (Vector3::new(-0.05, 0.0, 0.0), 2.0 / 3.0, "calcaneus"),
        (Vector3::new(0.09, 0.0, 0.01), 1.0 / 3.0, "forefoot"),
    ];
    assert!((m.region_share["calcaneus"][0] - 2.0 / 3.0).abs() < 1e-12);
    let fb = model.foot_bodies().unwrap();
    for (c, o, axis) in axes(&model) {
        let Some((key, _, sign)) = FOOT_MOMENTS.iter().find(|(_, fc, _)| *fc == c) else {
            continue;
        };
        // Bodies moved by this coordinate that carry a part.
        let mut expected = 0.0;
        for (p, share, body) in parts {
            let b = if body == "calcaneus" {
                fb.calcaneus
            } else {
                fb.forefoot
            };
            if model.coordinate_moves_body(podokin::model::CoordId(c.index()), b) {
                expected += axis.dot(&(p - o).cross(&Vector3::new(0.0, share * w, 0.0)));
            }
        }
        // Static, weightless: internal moment = -(external generalised force);
        // reported = sign * internal.
        let expected = -sign * expected / MASS_KG;
        let got = m.moments_nm_per_kg[*key][5];
        assert!((got - expected).abs() < 1e-9, "{key}: {got} vs {expected}");
    }
}

#[test]
fn gravity_of_the_foot_bodies_adds_their_own_lever_arms() {
    // With gravity on, the ankle also holds the weight of the distal bodies:
    // plantarflexion moment = W lever + sum_b w . ((c_b - o) x m_b g).
    let model = model::builtin();
    let w = MASS_KG * G;
    let s = static_trial(
        default_pose(),
        &forefoot_block(2e5),
        [0.0, w, 0.0],
        [0.09, 0.0, 0.01],
    );
    let m = run(&model, &s, true).unwrap();
    let mut ws = KinematicsWorkspace::new(&model);
    ws.update(&model, &model.default_coordinates()).unwrap();
    let (_, o, axis) = axes(&model)
        .into_iter()
        .find(|(c, _, _)| *c == FootCoord::AnkleAngle)
        .unwrap();
    let mut gravity = 0.0;
    for name in ["talus", "calcaneus", "midfoot", "forefoot", "toes"] {
        let b = model.body_id(name).unwrap();
        let body = &model.bodies()[b.0];
        let c = ws.body_to_world(b).unwrap() * Point3::from(body.com_in_body);
        gravity += axis.dot(&(c.coords - o).cross(&Vector3::new(0.0, -G * body.mass, 0.0)));
    }
    let expected = (w * (0.193935152102268 * 0.01 + 0.958776195602993 * 0.09) + gravity) / MASS_KG;
    let got = m.moments_nm_per_kg["ankle_plantarflexion"][3];
    assert!((got - expected).abs() < 1e-9, "{got} vs {expected}");
    assert!(
        gravity < 0.0 && gravity.abs() < 1.0,
        "foot weight {gravity} N m"
    );
}

#[test]
fn the_plate_pose_registers_the_pressure_to_the_lab() {
    // The same lab load seen by a plate turned by 180 degrees about lab up:
    // row index grows along -x, columns along -z. Cells 10-11 x 3-4 have
    // centres at x 0.095, 0.085 and z 0.015, 0.005: COP (0.09, 0.01) again.
    let model = model::builtin();
    let w = MASS_KG * G;
    let pose = PlatePose {
        origin: [0.2, 0.0, 0.05],
        row_axis: [-1.0, 0.0, 0.0],
        col_axis: [0.0, 0.0, -1.0],
    };
    let block = vec![
        ((10, 3), 2e5),
        ((10, 4), 2e5),
        ((11, 3), 2e5),
        ((11, 4), 2e5),
    ];
    let s = static_trial(pose, &block, [0.0, w, 0.0], [0.09, 0.0, 0.01]);
    let turned = run(&model, &s, false).unwrap();
    let s0 = static_trial(
        default_pose(),
        &forefoot_block(2e5),
        [0.0, w, 0.0],
        [0.09, 0.0, 0.01],
    );
    let straight = run(&model, &s0, false).unwrap();
    for (key, _, _) in FOOT_MOMENTS {
        let (a, b) = (
            turned.moments_nm_per_kg[key][0],
            straight.moments_nm_per_kg[key][0],
        );
        assert!((a - b).abs() < 1e-9, "{key}: {a} vs {b}");
    }
}

#[test]
fn bad_inputs_are_errors() {
    let model = model::builtin();
    let s = static_trial(
        default_pose(),
        &forefoot_block(2e5),
        [0.0, 100.0, 0.0],
        [0.09, 0.0, 0.01],
    );
    let p = PressureInput {
        recording: &s.rec,
        masks: &s.masks,
        plate_pose: s.pose,
        pressure_start_s: 0.0,
    };
    let times: Vec<f64> = (0..FRAMES).map(|k| k as f64 * DT).collect();
    let q = vec![model.default_coordinates(); FRAMES];
    let o = MomentOptions::default();
    assert!(matches!(
        joint_moments(&model, &q, &times, &s.grf, &p, 0.0, &o),
        Err(MomentsError::InvalidBodyMass(_))
    ));
    assert!(matches!(
        joint_moments(&model, &q[..4], &times[..4], &s.grf, &p, 70.0, &o),
        Err(MomentsError::TooFewFrames { .. })
    ));
    let mut bad_q = q.clone();
    bad_q[3][7] = f64::NAN;
    assert!(matches!(
        joint_moments(&model, &bad_q, &times, &s.grf, &p, 70.0, &o),
        Err(MomentsError::NotFinite { .. })
    ));
    let mut uneven = times.clone();
    uneven[5] += 0.004;
    assert!(matches!(
        joint_moments(&model, &q, &uneven, &s.grf, &p, 70.0, &o),
        Err(MomentsError::NonUniformTimes { .. })
    ));
    let short_mask = RegionMasks {
        regions: vec![None; 3],
        ..s.masks.clone()
    };
    let p2 = PressureInput {
        masks: &short_mask,
        ..p
    };
    assert!(matches!(
        joint_moments(&model, &q, &times, &s.grf, &p2, 70.0, &o),
        Err(MomentsError::Length { .. })
    ));
    let mut huge = q.clone();
    huge[2][FootCoord::ShankTilt.index()] = 1e200;
    assert!(joint_moments(&model, &huge, &times, &s.grf, &p, 70.0, &o).is_err());
    let no_plate = ForceRecording {
        plates: vec![],
        ..s.grf.clone()
    };
    assert!(matches!(
        joint_moments(&model, &q, &times, &no_plate, &p, 70.0, &o),
        Err(MomentsError::NoForcePlate)
    ));
    let bad_pose = PressureInput {
        plate_pose: PlatePose {
            row_axis: [0.0, 1.0, 0.0],
            ..s.pose
        },
        ..p
    };
    assert!(matches!(
        joint_moments(&model, &q, &times, &s.grf, &bad_pose, 70.0, &o),
        Err(MomentsError::InvalidPlatePose(_))
    ));
}

#[test]
fn a_cubic_motion_equals_inverse_dynamics_at_its_exact_derivatives() {
    // Savitzky-Golay with a cubic is exact on a cubic in time, so with no
    // load the moments are M(q) qddot + b(q, qdot) at the analytic state.
    use podokin::dynamics::DynamicsWorkspace;
    let model = model::builtin();
    let nc = model.coordinate_count();
    let coef: Vec<[f64; 4]> = (0..nc)
        .map(|c| {
            let a = 0.05 * (c as f64 + 1.0).sin();
            [a, 0.4 * a, -2.0 * a, 3.0 * a]
        })
        .collect();
    let at = |t: f64| -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let q = coef
            .iter()
            .map(|k| k[0] + k[1] * t + k[2] * t * t + k[3] * t * t * t)
            .collect();
        let qd = coef
            .iter()
            .map(|k| k[1] + 2.0 * k[2] * t + 3.0 * k[3] * t * t)
            .collect();
        let qdd = coef.iter().map(|k| 2.0 * k[2] + 6.0 * k[3] * t).collect();
        (q, qd, qdd)
    };
    let s = static_trial(default_pose(), &[], [0.0; 3], [0.0; 3]);
    let times: Vec<f64> = (0..FRAMES).map(|k| k as f64 * DT).collect();
    let q: Vec<Vec<f64>> = times.iter().map(|&t| at(t).0).collect();
    let p = PressureInput {
        recording: &s.rec,
        masks: &s.masks,
        plate_pose: s.pose,
        pressure_start_s: 0.0,
    };
    let m = joint_moments(
        &model,
        &q,
        &times,
        &s.grf,
        &p,
        MASS_KG,
        &MomentOptions::default(),
    )
    .unwrap();
    let mut ws = DynamicsWorkspace::new(&model);
    let mut tau = vec![0.0; nc];
    for (k, &t) in times.iter().enumerate() {
        let (q, qd, qdd) = at(t);
        ws.update(&model, &q, &qd).unwrap();
        ws.inverse_dynamics(&model, &qdd, &mut tau).unwrap();
        for (key, c, sign) in FOOT_MOMENTS {
            let want = sign * tau[c.index()] / MASS_KG;
            let got = m.moments_nm_per_kg[key][k];
            // Round-off of the least-squares weights (~1e-12) times 1/dt^2.
            assert!(
                (got - want).abs() < 1e-6 * (1.0 + want.abs()),
                "frame {k} {key}: {got} vs {want}"
            );
        }
        let ty = m.shank_generalized_forces["shank_ty"][k];
        assert!((ty - tau[FootCoord::ShankTy.index()]).abs() < 1e-6 * (1.0 + ty.abs()));
    }
}
