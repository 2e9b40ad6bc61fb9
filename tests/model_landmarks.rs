//! A model from anatomical landmarks (issue 20 item 1): the built-in model
//! round trip (model -> landmarks -> build, both feet, through the JSON
//! file), a rigidly moved set (the same model in the moved frame, or the
//! original with the move declared), a mirrored set (the other foot), a
//! scaled set, one small case worked by hand, and bad sets (each error names
//! its point). The x1.1 set against OpenSim is in `model_opensim.rs`.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use podokin::model::landmarks::{build_from_landmarks, landmarks_of, BuildOptions, FrameToLab, LandmarkError, LandmarkSet};
use podokin::model::{self, Model, Side};

const TOL_M: f64 = 1e-9;
const TOL_RAD: f64 = 1e-9;

fn build(set: &LandmarkSet) -> Result<Model, LandmarkError> {
    let reference = model::builtin();
    build_from_landmarks(set, BuildOptions { reference: &reference, masses: None }).map(|(m, _)| m)
}

/// Angle between two orientations, rad, accurate near zero (acos is not).
fn angle(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    let d = a.inverse() * b;
    2.0 * d.imag().norm().atan2(d.w.abs())
}

/// Angle between two directions, rad, accurate near zero.
fn axis_angle(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    a.cross(b).norm().atan2(a.dot(b))
}

/// Largest differences between two models' frames (m, rad), axes (rad),
/// points (m), rest lengths and masses (relative), skipping the ground
/// joint's frame when `skip_ground`.
fn assert_same_model(got: &Model, want: &Model, skip_ground: bool, what: &str) {
    assert_eq!(got.side, want.side, "{what}: side");
    assert_eq!(got.coordinates(), want.coordinates(), "{what}: coordinates");
    for (g, w) in got.joints().iter().zip(want.joints()) {
        let frames = [(&g.frame_in_parent, &w.frame_in_parent), (&g.frame_in_child, &w.frame_in_child)];
        for (k, (a, b)) in frames.iter().enumerate() {
            if skip_ground && k == 0 && g.parent.is_none() {
                continue;
            }
            let dt = (a.translation.vector - b.translation.vector).norm();
            assert!(dt < TOL_M, "{what}: joint {} frame {k} moved {dt:e} m", g.name);
            let dr = angle(&a.rotation, &b.rotation);
            assert!(dr < TOL_RAD, "{what}: joint {} frame {k} turned {dr:e} rad", g.name);
        }
        for (a, b) in g.rotations.iter().zip(&w.rotations).chain(g.translations.iter().zip(&w.translations)) {
            let d = axis_angle(&a.axis, &b.axis);
            assert!(d < TOL_RAD, "{what}: joint {} axis {:?} vs {:?} ({d:e} rad)", g.name, a.axis, b.axis);
            assert_eq!((a.coord, a.scale, a.offset, a.kind), (b.coord, b.scale, b.offset, b.kind), "{what}: joint {}", g.name);
        }
    }
    for (a, b) in got.markers().iter().zip(want.markers()) {
        let d = (a.position_in_body - b.position_in_body).norm();
        assert!(d < TOL_M && a.body == b.body, "{what}: marker {} off by {d:e} m", a.name);
    }
    for (a, b) in got.ligaments().iter().zip(want.ligaments()) {
        for (p, q) in a.path.iter().zip(&b.path) {
            assert!((p.position_in_body - q.position_in_body).norm() < TOL_M, "{what}: ligament {}", a.name);
        }
        assert!((a.rest_length / b.rest_length - 1.0).abs() < 1e-9, "{what}: rest length of {}", a.name);
    }
    for (a, b) in got.contact_slots().iter().zip(want.contact_slots()) {
        assert!((a.initial_centre_in_body - b.initial_centre_in_body).norm() < TOL_M, "{what}: contact slot {:?}", a.region);
    }
    for (a, b) in got.bodies().iter().zip(want.bodies()) {
        assert!((a.mass / b.mass - 1.0).abs() < 1e-9, "{what}: mass of {}", a.name);
        assert!((a.com_in_body - b.com_in_body).norm() < TOL_M, "{what}: centre of mass of {}", a.name);
        let di = (a.inertia_about_com - b.inertia_about_com).norm() / b.inertia_about_com.norm();
        assert!(di < 1e-9, "{what}: inertia of {} ({di:e} relative)", a.name);
    }
}

fn through_json(set: &LandmarkSet) -> LandmarkSet {
    serde_json::from_str(&serde_json::to_string(set).unwrap()).unwrap()
}

/// Every point of `set` mapped by `f` (mm in, mm out).
fn map_points(set: &LandmarkSet, f: impl Fn(Point3<f64>) -> Point3<f64>) -> LandmarkSet {
    let mut out = set.clone();
    for body in out.bodies.values_mut() {
        for p in body.values_mut() {
            let q = f(Point3::from(*p));
            *p = [q.x, q.y, q.z];
        }
    }
    out
}

#[test]
fn the_builtin_model_comes_back_on_both_feet() {
    for reference in [model::builtin(), model::builtin().mirrored()] {
        let set = through_json(&landmarks_of(&reference).unwrap());
        assert_eq!(set.side, reference.side);
        let (got, report) = build_from_landmarks(&set, BuildOptions { reference: &reference, masses: None }).unwrap();
        assert_same_model(&got, &reference, false, &format!("{:?} round trip", reference.side));
        for b in &report.bodies {
            assert!((b.scale - 1.0).abs() < 1e-12 && b.fit_rms_mm < 1e-9, "{b:?}");
        }
    }
}

#[test]
fn a_mirrored_set_gives_the_other_foot() {
    let right = landmarks_of(&model::builtin()).unwrap();
    let mut left = map_points(&right, |p| Point3::new(p.x, p.y, -p.z));
    left.side = Side::L;
    // Built with the right foot as reference: the builder mirrors it.
    assert_same_model(&build(&left).unwrap(), &model::builtin().mirrored(), false, "mirrored set");
}

#[test]
fn a_rigidly_moved_set_gives_the_same_model_in_the_moved_frame() {
    let builtin = model::builtin();
    let set = landmarks_of(&builtin).unwrap();
    let rotation = UnitQuaternion::from_scaled_axis(Vector3::new(0.4, -1.1, 0.7));
    let moved_by = Isometry3::from_parts(Translation3::new(120.0, -35.0, 880.0), rotation);
    let moved = map_points(&set, |p| moved_by * p);
    let got = build(&moved).unwrap();
    assert_same_model(&got, &builtin, true, "moved set");
    // The ground joint carries the move: the model stands where the landmarks are.
    let ground = &got.joints()[0];
    let want = Isometry3::from_parts(Translation3::from(moved_by.translation.vector * 1e-3), rotation) * builtin.joints()[0].frame_in_parent;
    assert!((ground.frame_in_parent.translation.vector - want.translation.vector).norm() < TOL_M);
    assert!(angle(&ground.frame_in_parent.rotation, &want.rotation) < TOL_RAD);
    // Declaring the move as the frame change gives the built-in model itself.
    let back = moved_by.inverse();
    let mut declared = moved;
    declared.frame_to_lab = Some(FrameToLab { rotation: back.rotation.to_rotation_matrix().matrix().transpose().data.0, translation: back.translation.vector.into() });
    assert_same_model(&build(&declared).unwrap(), &builtin, false, "moved set with frame_to_lab");
}

#[test]
fn a_scaled_set_scales_the_model() {
    let builtin = model::builtin();
    let set = landmarks_of(&builtin).unwrap();
    let scaled = map_points(&set, |p| Point3::from(p.coords * 1.1));
    let (got, report) = build_from_landmarks(&scaled, BuildOptions { reference: &builtin, masses: None }).unwrap();
    for b in &report.bodies {
        assert!((b.scale - 1.1).abs() < 1e-12 && b.fit_rms_mm < 1e-9, "{b:?}");
    }
    for (g, w) in got.joints().iter().zip(builtin.joints()) {
        assert!((g.frame_in_parent.translation.vector - w.frame_in_parent.translation.vector * 1.1).norm() < TOL_M, "{}", g.name);
    }
    for (g, w) in got.markers().iter().zip(builtin.markers()) {
        assert!((g.position_in_body.coords - w.position_in_body.coords * 1.1).norm() < TOL_M, "{}", g.name);
    }
    for (g, w) in got.bodies().iter().zip(builtin.bodies()) {
        assert!((g.mass / w.mass - 1.1f64.powi(3)).abs() < 1e-9, "{}", g.name);
    }
    for (g, w) in got.ligaments().iter().zip(builtin.ligaments()) {
        assert!((g.rest_length / w.rest_length - 1.1).abs() < 1e-9, "{}", g.name);
    }
}

/// A right foot written by hand in round millimetres (lab frame).
fn hand_set() -> LandmarkSet {
    let points: &[(&str, &str, [f64; 3])] = &[
        ("shank", "knee_medial_condyle", [0.0, 500.0, -40.0]),
        ("shank", "knee_lateral_condyle", [0.0, 500.0, 40.0]),
        ("shank", "medial_malleolus_tip", [0.0, 80.0, -35.0]),
        ("shank", "lateral_malleolus_tip", [0.0, 80.0, 35.0]),
        ("talus", "talar_neck_superomedial", [30.0, 60.0, -20.0]),
        ("talus", "talar_head_superomedial", [70.0, 60.0, -20.0]),
        ("calcaneus", "posterior_facet_centre", [-10.0, 50.0, 0.0]),
        ("calcaneus", "middle_facet_centre", [10.0, 70.0, 0.0]),
        ("calcaneus", "anterior_facet_centre", [30.0, 50.0, 0.0]),
        ("calcaneus", "trochlear_process_tip", [10.0, 50.0, 20.0]),
        ("calcaneus", "calcaneus_posterolateral_corner", [-30.0, 20.0, 20.0]),
        ("calcaneus", "calcaneus_lateral_process_tip", [20.0, 10.0, 20.0]),
        ("calcaneus", "midtarsal_longitudinal_posterior", [20.0, 20.0, 10.0]),
        ("calcaneus", "calcaneus_posterior", [-60.0, 30.0, 0.0]),
        ("calcaneus", "calcaneus_plantar", [-40.0, 0.0, 0.0]),
        ("midfoot", "talonavicular_medial", [60.0, 40.0, -30.0]),
        ("midfoot", "calcaneocuboid_lateral", [60.0, 30.0, 30.0]),
        ("midfoot", "midtarsal_longitudinal_anterior", [120.0, 40.0, -10.0]),
        ("midfoot", "navicular_tuberosity", [70.0, 35.0, -30.0]),
        ("midfoot", "ray5_axis_posterior", [80.0, 10.0, 50.0]),
        ("forefoot", "mt1_base_medial", [100.0, 30.0, -25.0]),
        ("forefoot", "mt5_base_lateral", [90.0, 20.0, 35.0]),
        ("forefoot", "mt3_base_dorsum", [100.0, 45.0, 5.0]),
        ("forefoot", "ray5_axis_anterior", [110.0, 20.0, 40.0]),
        ("forefoot", "mt2_head", [140.0, 10.0, 20.0]),
        ("forefoot", "mt1_head_plantar", [150.0, 0.0, -30.0]),
        ("forefoot", "mt5_head_plantar", [130.0, 0.0, 30.0]),
        ("forefoot", "mtp1_medial", [160.0, 15.0, -25.0]),
        ("forefoot", "mtp5_lateral", [150.0, 15.0, 35.0]),
        ("toes", "hallux_tip", [210.0, 10.0, -15.0]),
    ];
    let mut set = LandmarkSet {
        schema: "podokin.landmarks/1".into(),
        side: Side::R,
        units: "mm".into(),
        frame: "lab".into(),
        frame_to_lab: None,
        bodies: Default::default(),
    };
    for (body, name, p) in points {
        set.bodies.entry(body.to_string()).or_default().insert(name.to_string(), *p);
    }
    set
}

/// The hand-worked case. Plantar plane y = 0, so y = (0, 1, 0); heel ->
/// 2nd head (200, -20, 20) projects to (200, 0, 20), so x = (10, 0, 1)/sqrt(101)
/// and z = x × y = (-1, 0, 10)/sqrt(101): every foot frame is the lab turned
/// by phi = atan(1/10) about -y, R^T v = (v_x cos phi + v_z sin phi, v_y,
/// -v_x sin phi + v_z cos phi). The shank (knee straight above the ankle)
/// shares it.
#[test]
fn a_small_case_worked_by_hand() {
    let m = build(&hand_set()).unwrap();
    let (c, s) = (10.0 / 101f64.sqrt(), 1.0 / 101f64.sqrt());
    let rt = |v: Vector3<f64>| Vector3::new(v.x * c + v.z * s, v.y, -v.x * s + v.z * c);
    let joint = |name: &str| m.joints().iter().find(|j| j.name == name).unwrap();
    // Knee = condyle midpoint (0, 500, 0) mm; the shank frame is the foot's.
    let ground = &joint("ground_shank").frame_in_parent;
    assert!((ground.translation.vector - Vector3::new(0.0, 0.5, 0.0)).norm() < 1e-12);
    assert!((ground.rotation * Vector3::x() - Vector3::new(c, 0.0, s)).norm() < 1e-12);
    // Ankle: centre (0, 80, 0), 420 mm below the knee along the shank's y;
    // axis medial -> lateral tip = lab z, in the talus frame R^T z = (s, 0, c).
    let ankle = joint("ankle");
    assert!((ankle.frame_in_parent.translation.vector - Vector3::new(0.0, -0.42, 0.0)).norm() < 1e-12);
    assert!((ankle.rotations[0].axis.into_inner() - Vector3::new(s, 0.0, c)).norm() < 1e-12);
    // Subtalar centre: the four facet points lie 20 mm from (10, 50, 0), so
    // that is it; in the talus frame R^T (10, -30, 0) mm.
    let subtalar = joint("subtalar");
    let want = rt(Vector3::new(0.010, -0.030, 0.0));
    assert!((subtalar.frame_in_parent.translation.vector - want).norm() < 1e-12, "{:?}", subtalar.frame_in_parent.translation);
    // Subtalar axis: talar neck -> posterolateral corner (-60, -40, 40)/sqrt(6800).
    let axis = rt(Vector3::new(-60.0, -40.0, 40.0) / 6800f64.sqrt());
    assert!((subtalar.rotations[0].axis.into_inner() - axis).norm() < 1e-12);
    // MTP: centre (155, 15, 5), 60 mm forward and 10 mm below the TMT
    // centre (95, 25, 5); abduction = flexion (-10, 0, 60) × toe (55, -5, -20)
    // = (300, 3100, 50) up to length.
    let mtp = joint("mtp");
    assert!((mtp.frame_in_parent.translation.vector - rt(Vector3::new(0.060, -0.010, 0.0))).norm() < 1e-12);
    let abd = rt(Vector3::new(300.0, 3100.0, 50.0).normalize());
    assert!((mtp.rotations[1].axis.into_inner() - abd).norm() < 1e-12);
}

fn expect_error(set: &LandmarkSet, needle: &str) {
    match build(set) {
        Ok(_) => panic!("expected an error naming {needle}"),
        Err(e) => assert!(e.to_string().contains(needle), "error '{e}' does not name {needle}"),
    }
}

#[test]
fn bad_sets_are_errors_naming_the_point() {
    let good = hand_set();
    let mut missing = good.clone();
    missing.bodies.get_mut("toes").unwrap().remove("hallux_tip");
    expect_error(&missing, "bodies.toes.hallux_tip");

    let mut collinear = good.clone();
    // mt5 head on the line calcaneus_plantar -> mt1 head.
    collinear.bodies.get_mut("forefoot").unwrap().insert("mt5_head_plantar".into(), [55.0, 0.0, -15.0]);
    expect_error(&collinear, "calcaneus_plantar, mt1_head_plantar and mt5_head_plantar are collinear");

    let mut coplanar = good.clone();
    coplanar.bodies.get_mut("calcaneus").unwrap().insert("trochlear_process_tip".into(), [10.0, 30.0, 0.0]);
    expect_error(&coplanar, "coplanar");

    let mut coincident = good.clone();
    coincident.bodies.get_mut("forefoot").unwrap().insert("mtp5_lateral".into(), [160.0, 15.0, -25.0]);
    expect_error(&coincident, "mtp1_medial and mtp5_lateral are 0.000 mm apart");

    // A left foot declared right (and the converse) is not a right foot.
    let mut wrong_side = map_points(&good, |p| Point3::new(p.x, p.y, -p.z));
    expect_error(&wrong_side, "mt5_head_plantar: lies medial of mt1_head_plantar for a right foot");
    wrong_side.side = Side::L;
    assert!(build(&wrong_side).is_ok());
    let mut left_declared = good.clone();
    left_declared.side = Side::L;
    expect_error(&left_declared, "for a left foot");

    // Malleoli swapped on an otherwise right foot: no foot at all.
    let mut swapped = good.clone();
    let shank = swapped.bodies.get_mut("shank").unwrap();
    let (m, l) = (shank["medial_malleolus_tip"], shank["lateral_malleolus_tip"]);
    shank.insert("medial_malleolus_tip".into(), l);
    shank.insert("lateral_malleolus_tip".into(), m);
    expect_error(&swapped, "lateral_malleolus_tip: lies medial of medial_malleolus_tip");

    let mut units = good.clone();
    units.units = "inch".into();
    expect_error(&units, "units: 'inch'");
    // Millimetres sent as metres: the knee is 500 m up.
    let mut metres = good.clone();
    metres.units = "m".into();
    expect_error(&metres, "bodies.shank.knee_medial_condyle: 502 m from the frame's origin");
    let mut schema = good.clone();
    schema.schema = "other".into();
    expect_error(&schema, "schema");
    let mut frame = good;
    frame.frame_to_lab = Some(FrameToLab { rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]], translation: [0.0; 3] });
    expect_error(&frame, "frame_to_lab.rotation");
}

#[test]
fn a_reference_without_the_foot_structure_is_refused() {
    let fixture = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/osim/unusual_axes.osim")).unwrap();
    let (other, _) = model::import_osim(&fixture).unwrap();
    let err = build_from_landmarks(&hand_set(), BuildOptions { reference: &other, masses: None }).unwrap_err();
    assert!(matches!(err, LandmarkError::Reference(_)), "{err}");
}
