//! Third-party-style URDFs: description packages with STL and OBJ meshes behind
//! `package://` URIs, mimic joints, floating bases, links off the chain, several roots, and
//! the ways such files go wrong. The fixtures are written by the tests, in the layouts real
//! ROS descriptions use (a `*_description` package with `urdf/` and `meshes/`).

#![allow(clippy::unwrap_used)] // test helpers: a failed fixture write is a failed test

mod common;

use common::Lcg;

use std::f64::consts::FRAC_PI_2;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Matrix4, Matrix6xX, Point3, Vector3, Vector6};
use sightline_robot::mesh::PackageSearch;
use sightline_robot::{
    CapsuleSpec, CollisionRequirement, LinkShapeOverride, LoadOptions, RobotConfig, RobotError,
    RobotModel, ShapeSource,
};

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("third_party_{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A closed cylinder mesh along z: `n` sides, centred, as vertices and triangles.
fn cylinder_mesh(radius: f64, length: f64, n: usize) -> (Vec<[f64; 3]>, Vec<[usize; 3]>) {
    let mut v = vec![[0.0, 0.0, -length / 2.0], [0.0, 0.0, length / 2.0]];
    for i in 0..n {
        let a = std::f64::consts::TAU * i as f64 / n as f64;
        v.push([radius * a.cos(), radius * a.sin(), -length / 2.0]);
        v.push([radius * a.cos(), radius * a.sin(), length / 2.0]);
    }
    let mut t = Vec::new();
    for i in 0..n {
        let (b0, t0) = (2 + 2 * i, 3 + 2 * i);
        let (b1, t1) = (2 + 2 * ((i + 1) % n), 3 + 2 * ((i + 1) % n));
        t.extend([[0, b1, b0], [1, t0, t1], [b0, b1, t1], [b0, t1, t0]]);
    }
    (v, t)
}

fn write_binary_stl(path: &Path, vertices: &[[f64; 3]], triangles: &[[usize; 3]]) {
    let mut bytes = vec![0u8; 80];
    bytes.extend((triangles.len() as u32).to_le_bytes());
    for tri in triangles {
        bytes.extend([0f32; 3].iter().flat_map(|x| x.to_le_bytes()));
        for &i in tri {
            bytes.extend(vertices[i].iter().flat_map(|&x| (x as f32).to_le_bytes()));
        }
        bytes.extend(0u16.to_le_bytes());
    }
    std::fs::write(path, bytes).unwrap();
}

fn write_ascii_stl(path: &Path, vertices: &[[f64; 3]], triangles: &[[usize; 3]]) {
    let mut text = String::from("solid part\n");
    for tri in triangles {
        text.push_str("facet normal 0 0 0\n outer loop\n");
        for &i in tri {
            let [x, y, z] = vertices[i];
            text.push_str(&format!("  vertex {x} {y} {z}\n"));
        }
        text.push_str(" endloop\nendfacet\n");
    }
    text.push_str("endsolid part\n");
    std::fs::write(path, text).unwrap();
}

fn write_obj(path: &Path, vertices: &[[f64; 3]], triangles: &[[usize; 3]]) {
    let mut text = String::from("# written by the test\no part\n");
    for [x, y, z] in vertices {
        text.push_str(&format!("v {x} {y} {z}\n"));
    }
    for [a, b, c] in triangles {
        text.push_str(&format!("f {} {} {}\n", a + 1, b + 1, c + 1));
    }
    std::fs::write(path, text).unwrap();
}

/// Standard DH rows (d, a, alpha) of the UR5, from Universal Robots' published table.
const UR5_DH: [(f64, f64, f64); 6] = [
    (0.089159, 0.0, FRAC_PI_2),
    (0.0, -0.425, 0.0),
    (0.0, -0.39225, 0.0),
    (0.10915, 0.0, FRAC_PI_2),
    (0.09465, 0.0, -FRAC_PI_2),
    (0.0823, 0.0, 0.0),
];

fn ur5_dh_flange(q: &[f64]) -> Matrix4<f64> {
    let mut t = Matrix4::identity();
    for (i, &(d, a, alpha)) in UR5_DH.iter().enumerate() {
        let (st, ct) = q[i].sin_cos();
        let (sa, ca) = alpha.sin_cos();
        #[rustfmt::skip]
        let row = Matrix4::new(
            ct, -st * ca,  st * sa, a * ct,
            st,  ct * ca, -ct * sa, a * st,
            0.0,      sa,       ca, d,
            0.0,     0.0,      0.0, 1.0,
        );
        t *= row;
    }
    t
}

/// A UR5-like description package: `world` → `base_link` (fixed), six revolute joints whose
/// origins are generated from the DH table (joint i's origin = Tx(a[i-1]) Rx(alpha[i-1])
/// Tz(d[i])), `flange` → `tool0` fixed, collision meshes in millimetres (scale 0.001) as
/// binary STL, ASCII STL and OBJ behind `package://` URIs, Collada visuals.
fn write_ur_package(root: &Path) -> PathBuf {
    let pkg = root.join("ur_test_description");
    for dir in ["urdf", "meshes/collision", "meshes/visual"] {
        std::fs::create_dir_all(pkg.join(dir)).unwrap();
    }
    std::fs::write(
        pkg.join("package.xml"),
        "<package format=\"3\"><name>ur_test_description</name></package>\n",
    )
    .unwrap();
    // Millimetre meshes: a cylinder of radius 60 mm, length 120 mm, in three formats.
    let (v, t) = cylinder_mesh(60.0, 120.0, 48);
    write_binary_stl(&pkg.join("meshes/collision/upperarm.stl"), &v, &t);
    write_ascii_stl(&pkg.join("meshes/collision/forearm.stl"), &v, &t);
    write_obj(&pkg.join("meshes/collision/wrist.obj"), &v, &t);
    let mut xml = String::from(
        "<?xml version=\"1.0\"?>\n<robot name=\"ur5_test\">\n  <link name=\"world\"/>\n",
    );
    xml.push_str("  <joint name=\"world_joint\" type=\"fixed\"><parent link=\"world\"/><child link=\"base_link\"/><origin xyz=\"0 0 0\" rpy=\"0 0 0\"/></joint>\n");
    let names = [
        "base_link",
        "shoulder_link",
        "upper_arm_link",
        "forearm_link",
        "wrist_1_link",
        "wrist_2_link",
        "wrist_3_link",
    ];
    let meshes = [
        None,
        Some("upperarm.stl"),
        Some("upperarm.stl"),
        Some("forearm.stl"),
        Some("wrist.obj"),
        Some("wrist.obj"),
        None,
    ];
    for (name, mesh) in names.iter().zip(meshes) {
        xml.push_str(&format!("  <link name=\"{name}\">\n    <visual><geometry><mesh filename=\"package://ur_test_description/meshes/visual/{name}.dae\"/></geometry></visual>\n"));
        match mesh {
            Some(file) => xml.push_str(&format!(
                "    <collision><origin xyz=\"0 0 0.01\" rpy=\"0 0.3 0\"/><geometry><mesh filename=\"package://ur_test_description/meshes/collision/{file}\" scale=\"0.001 0.001 0.001\"/></geometry></collision>\n"
            )),
            None => xml.push_str("    <collision><geometry><cylinder radius=\"0.075\" length=\"0.04\"/></geometry></collision>\n"),
        }
        xml.push_str("  </link>\n");
    }
    let joints = [
        "shoulder_pan_joint",
        "shoulder_lift_joint",
        "elbow_joint",
        "wrist_1_joint",
        "wrist_2_joint",
        "wrist_3_joint",
    ];
    for i in 0..6 {
        let (d, _, _) = UR5_DH[i];
        let (a_prev, alpha_prev) = if i == 0 {
            (0.0, 0.0)
        } else {
            (UR5_DH[i - 1].1, UR5_DH[i - 1].2)
        };
        let (y, z) = (-alpha_prev.sin() * d, alpha_prev.cos() * d);
        xml.push_str(&format!(
            "  <joint name=\"{}\" type=\"revolute\">\n    <parent link=\"{}\"/><child link=\"{}\"/>\n    <origin xyz=\"{a_prev} {y} {z}\" rpy=\"{alpha_prev} 0 0\"/>\n    <axis xyz=\"0 0 1\"/>\n    <limit lower=\"-6.283185307179586\" upper=\"6.283185307179586\" effort=\"150\" velocity=\"3.14\"/>\n  </joint>\n",
            joints[i], names[i], names[i + 1]
        ));
    }
    // The last DH row's a and alpha, then the tool frame.
    let (_, a6, alpha6) = UR5_DH[5];
    xml.push_str(&format!(
        "  <link name=\"flange\"/>\n  <joint name=\"wrist_3-flange\" type=\"fixed\"><parent link=\"wrist_3_link\"/><child link=\"flange\"/><origin xyz=\"{a6} 0 0\" rpy=\"{alpha6} 0 0\"/></joint>\n"
    ));
    xml.push_str("  <link name=\"tool0\"/>\n  <joint name=\"flange-tool0\" type=\"fixed\"><parent link=\"flange\"/><child link=\"tool0\"/><origin xyz=\"0 0 0\" rpy=\"0 0 0\"/></joint>\n");
    xml.push_str("</robot>\n");
    let urdf = pkg.join("urdf/ur5_test.urdf");
    std::fs::write(&urdf, xml).unwrap();
    urdf
}

fn no_ros_env(mut options: LoadOptions) -> LoadOptions {
    options.use_ros_package_path = false;
    options
}

#[test]
fn ur_package_with_stl_and_obj_meshes_loads_and_matches_its_dh_table() {
    let root = scratch("ur");
    let urdf = write_ur_package(&root);
    // The base is `base_link` under a fixed `world` link; name the chain explicitly.
    let model =
        RobotModel::load(&urdf, &no_ros_env(LoadOptions::chain("base_link", "tool0"))).unwrap();
    assert_eq!(model.dof(), 6);
    assert_eq!(model.off_chain_links(), &["world".to_owned()]);
    assert!(model.collision_complete());
    let mut rng = Lcg(5);
    for _ in 0..500 {
        let q = rng.q(&model);
        let tip = model.base_from_tip(&q).unwrap();
        let dh = ur5_dh_flange(&q);
        let err =
            (tip.translation.vector - Vector3::new(dh[(0, 3)], dh[(1, 3)], dh[(2, 3)])).norm();
        assert!(err < 1e-9, "tool0 differs from the DH flange by {err} m");
        let r = tip.rotation.to_rotation_matrix().into_inner();
        assert!((r - dh.fixed_view::<3, 3>(0, 0)).norm() < 1e-9);
    }
}

#[test]
fn mesh_capsules_bound_every_scaled_vertex_and_are_tight() {
    let root = scratch("ur_bounds");
    let urdf = write_ur_package(&root);
    let model =
        RobotModel::load(&urdf, &no_ros_env(LoadOptions::chain("base_link", "tool0"))).unwrap();
    let (v, _) = cylinder_mesh(60.0, 120.0, 48);
    let collision_origin =
        Isometry3::new(Vector3::new(0.0, 0.0, 0.01), Vector3::new(0.0, 0.3, 0.0));
    let mut mesh_links = 0;
    for lc in model.capsules() {
        let ShapeSource::Mesh { path } = &lc.source else {
            continue;
        };
        mesh_links += 1;
        assert!(path.starts_with(&root), "{}", path.display());
        for p in &v {
            let p_in_link = collision_origin * Point3::new(p[0] * 1e-3, p[1] * 1e-3, p[2] * 1e-3);
            let d = lc.capsule_in_link.distance_to_point(&p_in_link);
            assert!(d <= 1e-6, "vertex outside by {d} ({})", path.display());
        }
        // A 60 mm x 120 mm cylinder: the capsule keeps about the cylinder's radius (f32 STL).
        assert!(
            (lc.capsule_in_link.radius_m - 0.06).abs() < 2e-3,
            "{:?}",
            lc.capsule_in_link
        );
    }
    assert_eq!(mesh_links, 5);
}

#[test]
fn package_uris_resolve_through_package_paths_and_ros_package_path() {
    let root = scratch("ur_elsewhere");
    let urdf = write_ur_package(&root);
    // Move the URDF away from its package: the ancestors no longer find it.
    let elsewhere = scratch("ur_elsewhere_urdf");
    let moved = elsewhere.join("robot.urdf");
    std::fs::copy(&urdf, &moved).unwrap();
    let err = RobotModel::load(
        &moved,
        &no_ros_env(LoadOptions::chain("base_link", "tool0")),
    )
    .unwrap_err();
    match &err {
        RobotError::Mesh { uri, reason, .. } => {
            assert!(uri.starts_with("package://ur_test_description/"), "{uri}");
            assert!(reason.contains("--package-path"), "{reason}");
        }
        other => panic!("expected a mesh error, got {other}"),
    }
    // --package-path pointing at the folder that holds the package.
    let mut options = no_ros_env(LoadOptions::chain("base_link", "tool0"));
    options.package_paths = vec![root.clone()];
    assert!(
        RobotModel::load(&moved, &options)
            .unwrap()
            .collision_complete()
    );
    // ROS_PACKAGE_PATH entries are searched the same way (checked on the search itself, the
    // environment of a test process being shared).
    let search = PackageSearch {
        ros_package_path: vec![root.join("ur_test_description")],
        ..Default::default()
    };
    let found = search
        .resolve("package://ur_test_description/meshes/collision/wrist.obj")
        .unwrap();
    assert!(found.ends_with("meshes/collision/wrist.obj"));
}

#[test]
fn missing_meshes_warn_for_kinematics_and_fail_for_collision_unless_overridden() {
    let root = scratch("ur_missing");
    let urdf = write_ur_package(&root);
    std::fs::remove_file(root.join("ur_test_description/meshes/collision/forearm.stl")).unwrap();
    let required = no_ros_env(LoadOptions::chain("base_link", "tool0"));
    match RobotModel::load(&urdf, &required).unwrap_err() {
        RobotError::Mesh { link, uri, .. } => {
            assert_eq!(link, "forearm_link");
            assert!(uri.ends_with("forearm.stl"));
        }
        other => panic!("expected a mesh error, got {other}"),
    }
    let mut optional = required.clone();
    optional.collision = CollisionRequirement::Optional;
    let model = RobotModel::load(&urdf, &optional).unwrap();
    assert_eq!(model.links_without_shape(), &["forearm_link".to_owned()]);
    assert!(
        model
            .warnings()
            .iter()
            .any(|w| w.subject.as_deref() == Some("forearm_link"))
    );
    assert!(model.base_from_tip(&[0.1; 6]).is_ok());
    let mut overridden = required.clone();
    overridden.config = RobotConfig::default();
    overridden.config.collision.links.push(LinkShapeOverride {
        link: "forearm_link".to_owned(),
        capsules: vec![CapsuleSpec {
            a: [0.0, 0.0, 0.0],
            b: [-0.39, 0.0, 0.0],
            radius_m: 0.06,
        }],
    });
    let model = RobotModel::load(&urdf, &overridden).unwrap();
    assert!(model.collision_complete());
    let forearm = model.link_index("forearm_link").unwrap();
    let c = &model.capsules()[model.link_capsule_range(forearm).start];
    assert_eq!(c.source, ShapeSource::Override);
}

/// A Fetch-like mobile manipulator: `odom` → `base_link` floating, wheels (continuous, off
/// the chain), a prismatic torso, a pan/tilt head off the chain, a 7-joint arm with
/// continuous roll joints, a gripper with a mimic finger, uppercase `.STL` meshes, and a
/// calibration target that is a second root.
fn write_fetch_like(root: &Path) -> PathBuf {
    let pkg = root.join("fetch_test_description");
    std::fs::create_dir_all(pkg.join("robots")).unwrap();
    std::fs::create_dir_all(pkg.join("meshes")).unwrap();
    let (v, t) = cylinder_mesh(0.055, 0.2, 32);
    write_binary_stl(&pkg.join("meshes/upperarm_roll_link_collision.STL"), &v, &t);
    write_obj(&pkg.join("meshes/forearm_roll_link_collision.obj"), &v, &t);
    let revolute = |name: &str, parent: &str, child: &str, xyz: &str, axis: &str, lim: f64| {
        format!(
            "  <joint name=\"{name}\" type=\"revolute\"><parent link=\"{parent}\"/><child link=\"{child}\"/><origin xyz=\"{xyz}\" rpy=\"0 0 0\"/><axis xyz=\"{axis}\"/><limit lower=\"{}\" upper=\"{lim}\" effort=\"33.82\" velocity=\"1.256\"/></joint>\n",
            -lim
        )
    };
    let continuous = |name: &str, parent: &str, child: &str, xyz: &str, axis: &str| {
        format!(
            "  <joint name=\"{name}\" type=\"continuous\"><parent link=\"{parent}\"/><child link=\"{child}\"/><origin xyz=\"{xyz}\" rpy=\"0 0 0\"/><axis xyz=\"{axis}\"/><limit effort=\"33.82\" velocity=\"1.571\"/></joint>\n"
        )
    };
    let mut xml = String::from("<?xml version=\"1.0\"?>\n<robot name=\"fetch_test\">\n");
    for link in [
        "odom",
        "r_wheel_link",
        "l_wheel_link",
        "torso_lift_link",
        "head_pan_link",
        "head_tilt_link",
        "shoulder_pan_link",
        "shoulder_lift_link",
        "elbow_flex_link",
        "wrist_flex_link",
        "wrist_roll_link",
        "gripper_link",
        "l_gripper_finger_link",
        "r_gripper_finger_link",
        "calibration_target",
    ] {
        xml.push_str(&format!("  <link name=\"{link}\"/>\n"));
    }
    xml.push_str("  <link name=\"base_link\"><collision><origin xyz=\"-0.02 0 0.18\"/><geometry><box size=\"0.5 0.5 0.36\"/></geometry></collision></link>\n");
    xml.push_str("  <link name=\"upperarm_roll_link\"><collision><geometry><mesh filename=\"package://fetch_test_description/meshes/upperarm_roll_link_collision.STL\"/></geometry></collision></link>\n");
    xml.push_str("  <link name=\"forearm_roll_link\"><collision><geometry><mesh filename=\"package://fetch_test_description/meshes/forearm_roll_link_collision.obj\"/></geometry></collision></link>\n");
    xml.push_str("  <joint name=\"odom_joint\" type=\"floating\"><parent link=\"odom\"/><child link=\"base_link\"/></joint>\n");
    xml.push_str(&continuous(
        "r_wheel_joint",
        "base_link",
        "r_wheel_link",
        "0.0012 -0.187 0.055",
        "0 1 0",
    ));
    xml.push_str(&continuous(
        "l_wheel_joint",
        "base_link",
        "l_wheel_link",
        "0.0012 0.187 0.055",
        "0 1 0",
    ));
    xml.push_str("  <joint name=\"torso_lift_joint\" type=\"prismatic\"><parent link=\"base_link\"/><child link=\"torso_lift_link\"/><origin xyz=\"-0.086875 0 0.37743\" rpy=\"0 0 0\"/><axis xyz=\"0 0 1\"/><limit lower=\"0\" upper=\"0.38615\" effort=\"450\" velocity=\"0.1\"/></joint>\n");
    xml.push_str(&revolute(
        "head_pan_joint",
        "torso_lift_link",
        "head_pan_link",
        "0.053125 0 0.603001",
        "0 0 1",
        1.57,
    ));
    xml.push_str(&revolute(
        "head_tilt_joint",
        "head_pan_link",
        "head_tilt_link",
        "0.14253 0 0.057999",
        "0 1 0",
        0.76,
    ));
    xml.push_str(&revolute(
        "shoulder_pan_joint",
        "torso_lift_link",
        "shoulder_pan_link",
        "0.119525 0 0.34858",
        "0 0 1",
        1.6056,
    ));
    xml.push_str(&revolute(
        "shoulder_lift_joint",
        "shoulder_pan_link",
        "shoulder_lift_link",
        "0.117 0 0.06",
        "0 1 0",
        1.221,
    ));
    xml.push_str(&continuous(
        "upperarm_roll_joint",
        "shoulder_lift_link",
        "upperarm_roll_link",
        "0.219 0 0",
        "1 0 0",
    ));
    xml.push_str(&revolute(
        "elbow_flex_joint",
        "upperarm_roll_link",
        "elbow_flex_link",
        "0.133 0 0",
        "0 1 0",
        2.251,
    ));
    xml.push_str(&continuous(
        "forearm_roll_joint",
        "elbow_flex_link",
        "forearm_roll_link",
        "0.197 0 0",
        "1 0 0",
    ));
    xml.push_str(&revolute(
        "wrist_flex_joint",
        "forearm_roll_link",
        "wrist_flex_link",
        "0.1245 0 0",
        "0 1 0",
        2.16,
    ));
    xml.push_str(&continuous(
        "wrist_roll_joint",
        "wrist_flex_link",
        "wrist_roll_link",
        "0.1385 0 0",
        "1 0 0",
    ));
    xml.push_str("  <joint name=\"gripper_axis\" type=\"fixed\"><parent link=\"wrist_roll_link\"/><child link=\"gripper_link\"/><origin xyz=\"0.16645 0 0\" rpy=\"0 0 0\"/></joint>\n");
    xml.push_str("  <joint name=\"l_gripper_finger_joint\" type=\"prismatic\"><parent link=\"gripper_link\"/><child link=\"l_gripper_finger_link\"/><origin xyz=\"0 0.015425 0\"/><axis xyz=\"0 1 0\"/><limit lower=\"0\" upper=\"0.05\" effort=\"60\" velocity=\"0.05\"/></joint>\n");
    xml.push_str("  <joint name=\"r_gripper_finger_joint\" type=\"prismatic\"><parent link=\"gripper_link\"/><child link=\"r_gripper_finger_link\"/><origin xyz=\"0 -0.015425 0\"/><axis xyz=\"0 -1 0\"/><limit lower=\"0\" upper=\"0.05\" effort=\"60\" velocity=\"0.05\"/><mimic joint=\"l_gripper_finger_joint\" multiplier=\"1\" offset=\"0\"/></joint>\n");
    xml.push_str("</robot>\n");
    let urdf = pkg.join("robots/fetch_test.urdf");
    std::fs::write(&urdf, xml).unwrap();
    urdf
}

fn numeric_jacobian(model: &RobotModel, q: &[f64], link: usize) -> Matrix6xX<f64> {
    let h = 1e-6;
    let mut numeric = Matrix6xX::zeros(model.dof());
    for k in 0..model.dof() {
        let (mut qp, mut qm) = (q.to_vec(), q.to_vec());
        qp[k] += h;
        qm[k] -= h;
        let (a, b) = (model.fk(&qp, link).unwrap(), model.fk(&qm, link).unwrap());
        let lin = a.translation.vector - b.translation.vector;
        let ang = (a.rotation * b.rotation.inverse()).scaled_axis();
        numeric.set_column(
            k,
            &(Vector6::new(lin.x, lin.y, lin.z, ang.x, ang.y, ang.z) / (2.0 * h)),
        );
    }
    numeric
}

#[test]
fn fetch_like_arm_loads_below_its_floating_base_with_a_prismatic_torso() {
    let root = scratch("fetch");
    let urdf = write_fetch_like(&root);
    let model = RobotModel::load(
        &urdf,
        &no_ros_env(LoadOptions::chain("base_link", "gripper_link")),
    )
    .unwrap();
    // Torso + 7 arm joints; the head, wheels, fingers, odom and the target are off the chain.
    assert_eq!(model.dof(), 8);
    assert_eq!(model.dof_names()[0], "torso_lift_joint");
    for off in [
        "odom",
        "head_pan_link",
        "head_tilt_link",
        "r_wheel_link",
        "l_gripper_finger_link",
        "r_gripper_finger_link",
        "calibration_target",
    ] {
        assert!(
            model.off_chain_links().iter().any(|l| l == off),
            "{off} should be off the chain"
        );
        assert!(
            matches!(model.link_index(off), Err(RobotError::NotOnChain { .. })),
            "{off}"
        );
    }
    // Continuous joints have no position limit.
    let roll = &model.joint_limits()[3];
    assert_eq!(roll.joint, "upperarm_roll_joint");
    assert!(roll.lower.is_infinite() && roll.upper.is_infinite());
    assert!(
        model
            .check_limits(&[0.1, 0.0, 0.0, 40.0, 0.0, 0.0, 0.0, 0.0])
            .is_ok()
    );
    // Uppercase .STL and OBJ meshes were fitted; the base box became a capsule.
    assert!(model.collision_complete());
    assert_eq!(model.capsules().len(), 3);
    // Jacobians (prismatic and revolute columns) against finite differences.
    let mut rng = Lcg(9);
    for _ in 0..20 {
        let q = rng.q(&model);
        let jac = model.jacobian_vec(&q, model.tip_index()).unwrap();
        let err = (&jac - numeric_jacobian(&model, &q, model.tip_index()))
            .abs()
            .max();
        assert!(err < 1e-7, "{err}");
    }
    // The torso lifts the gripper straight up.
    let low = model.base_from_tip(&[0.0; 8]).unwrap();
    let high = model
        .base_from_tip(&[0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
        .unwrap();
    assert!(
        (high.translation.vector - low.translation.vector - Vector3::new(0.0, 0.0, 0.3)).norm()
            < 1e-12
    );
}

#[test]
fn floating_roots_and_ambiguous_choices_fail_clearly() {
    let root = scratch("fetch_errors");
    let urdf = write_fetch_like(&root);
    let options = |base: Option<&str>, tip: Option<&str>| {
        no_ros_env(LoadOptions {
            base_link: base.map(str::to_owned),
            tip_link: tip.map(str::to_owned),
            ..LoadOptions::default()
        })
    };
    // Through the floating joint: not a serial chain.
    match RobotModel::load(&urdf, &options(Some("odom"), Some("gripper_link"))).unwrap_err() {
        RobotError::UnsupportedJoint { joint, kind } => {
            assert_eq!(joint, "odom_joint");
            assert_eq!(kind, "floating");
        }
        other => panic!("{other}"),
    }
    // Two roots (odom and the calibration target): the base must be named.
    match RobotModel::load(&urdf, &options(None, Some("gripper_link"))).unwrap_err() {
        RobotError::AmbiguousLink {
            role, candidates, ..
        } => {
            assert_eq!(role, "base");
            assert!(
                candidates.contains(&"odom".to_owned())
                    && candidates.contains(&"calibration_target".to_owned())
            );
        }
        other => panic!("{other}"),
    }
    // Two fingers are equally far down: the tip must be named.
    let err = RobotModel::load(&urdf, &options(Some("base_link"), None)).unwrap_err();
    assert!(
        matches!(err, RobotError::AmbiguousLink { role: "tip", .. }),
        "{err}"
    );
    // The mimic finger as the tip: its leader is off the chain.
    match RobotModel::load(
        &urdf,
        &options(Some("base_link"), Some("r_gripper_finger_link")),
    )
    .unwrap_err()
    {
        RobotError::MimicLeaderNotOnChain { joint, leader } => {
            assert_eq!(joint, "r_gripper_finger_joint");
            assert_eq!(leader, "l_gripper_finger_joint");
        }
        other => panic!("{other}"),
    }
    // A tip on another branch, a base below the tip, an unknown link.
    let err =
        RobotModel::load(&urdf, &options(Some("head_pan_link"), Some("gripper_link"))).unwrap_err();
    assert!(matches!(err, RobotError::NoChain { .. }), "{err}");
    let err =
        RobotModel::load(&urdf, &options(Some("gripper_link"), Some("base_link"))).unwrap_err();
    assert!(err.to_string().contains("swap"), "{err}");
    match RobotModel::load(&urdf, &options(Some("base_link"), Some("grippr_link"))).unwrap_err() {
        RobotError::UnknownLink { name, available } => {
            assert_eq!(name, "grippr_link");
            assert!(available.contains(&"gripper_link".to_owned()));
        }
        other => panic!("{other}"),
    }
}

const MIMIC_ON_CHAIN: &str = r#"<?xml version="1.0"?>
<robot name="linkage">
  <link name="base"/>
  <link name="a"/>
  <link name="b"/>
  <link name="tip"/>
  <joint name="drive" type="revolute">
    <parent link="base"/><child link="a"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/>
  </joint>
  <joint name="follower" type="revolute">
    <parent link="a"/><child link="b"/>
    <origin xyz="0.3 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/>
    <mimic joint="drive" multiplier="-2" offset="0.1"/>
  </joint>
  <joint name="slide" type="prismatic">
    <parent link="b"/><child link="tip"/>
    <origin xyz="0.2 0 0" rpy="0 0 0.5"/><axis xyz="1 0 0"/>
    <limit lower="0" upper="0.1" effort="1" velocity="0"/>
  </joint>
</robot>
"#;

#[test]
fn mimic_joints_on_the_chain_follow_their_leader_in_fk_and_jacobian() {
    let options = no_ros_env(LoadOptions::default());
    let model = RobotModel::from_urdf_str(MIMIC_ON_CHAIN, "linkage", None, &options).unwrap();
    assert_eq!(
        model.dof_names(),
        vec!["drive".to_owned(), "slide".to_owned()]
    );
    assert_eq!(model.tip_link(), "tip");
    // velocity="0" falls back to the configured default, with a warning.
    assert_eq!(model.joint_limits()[1].velocity, 0.5);
    assert!(
        model
            .warnings()
            .iter()
            .any(|w| w.subject.as_deref() == Some("slide"))
    );
    let q = [0.4, 0.05];
    let b = model.fk_by_name(&q, "b").unwrap();
    // b's pitch is drive + follower = 0.4 + (-2 * 0.4 + 0.1) = -0.3.
    let (_, pitch, _) = b.rotation.euler_angles();
    assert!((pitch + 0.3).abs() < 1e-12, "{pitch}");
    let jac = model.jacobian_vec(&q, model.tip_index()).unwrap();
    let err = (&jac - numeric_jacobian(&model, &q, model.tip_index()))
        .abs()
        .max();
    assert!(err < 1e-7, "{err}");
    // Angular rate about y of the tip per unit drive: 1 + (-2) = -1.
    assert!((jac[(4, 0)] + 1.0).abs() < 1e-12);
}

#[test]
fn broken_files_fail_with_errors_that_name_the_problem() {
    let options = no_ros_env(LoadOptions::default());
    let err = RobotModel::load(Path::new("/nonexistent/robot.urdf"), &options).unwrap_err();
    assert!(matches!(err, RobotError::Io { .. }), "{err}");
    let err = RobotModel::from_urdf_str(
        "<robot name=\"x\"><link name=\"a\">",
        "bad.urdf",
        None,
        &options,
    )
    .unwrap_err();
    assert!(matches!(err, RobotError::MalformedUrdf { .. }), "{err}");
    let unknown_parent = r#"<robot name="x"><link name="a"/><joint name="j" type="fixed"><parent link="nope"/><child link="a"/></joint></robot>"#;
    let err = RobotModel::from_urdf_str(unknown_parent, "u.urdf", None, &options).unwrap_err();
    assert!(err.to_string().contains("nope"), "{err}");
    let no_limit = r#"<robot name="x"><link name="a"/><link name="b"/><joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/></joint></robot>"#;
    let err = RobotModel::from_urdf_str(no_limit, "l.urdf", None, &options).unwrap_err();
    assert!(err.to_string().contains("continuous"), "{err}");
    let zero_axis = r#"<robot name="x"><link name="a"/><link name="b"/><joint name="j" type="continuous"><parent link="a"/><child link="b"/><axis xyz="0 0 0"/></joint></robot>"#;
    let err = RobotModel::from_urdf_str(zero_axis, "z.urdf", None, &options).unwrap_err();
    assert!(err.to_string().contains("axis"), "{err}");
    let nan_origin = r#"<robot name="x"><link name="a"/><link name="b"/><joint name="j" type="fixed"><parent link="a"/><child link="b"/><origin xyz="0 nan 0"/></joint></robot>"#;
    let err = RobotModel::from_urdf_str(nan_origin, "n.urdf", None, &options).unwrap_err();
    assert!(matches!(err, RobotError::InvalidValue { .. }), "{err}");
    let dae = r#"<robot name="x"><link name="a"><collision><geometry><mesh filename="meshes/a.dae"/></geometry></collision></link></robot>"#;
    let dir = scratch("dae");
    std::fs::create_dir_all(dir.join("meshes")).unwrap();
    std::fs::write(dir.join("meshes/a.dae"), "<COLLADA/>").unwrap();
    let err = RobotModel::from_urdf_str(dae, "d.urdf", Some(&dir), &options).unwrap_err();
    assert!(err.to_string().contains(".dae"), "{err}");
}

#[test]
fn capsule_distances_agree_with_parry() {
    use parry3d_f64::query;
    use parry3d_f64::shape::Capsule as ParryCapsule;
    let model = sightline_robot::iiwa14::model().unwrap();
    let mut rng = Lcg(21);
    let mut checked = 0;
    for _ in 0..200 {
        let q = rng.q(&model);
        let posed = model.capsules_in_world(&q).unwrap();
        for &[i, j] in model.self_collision_pairs() {
            let (a, b) = (&posed[i], &posed[j]);
            let ours = a.distance_to_capsule(b);
            let pa = ParryCapsule::new(a.a, a.b, a.radius_m);
            let pb = ParryCapsule::new(b.a, b.b, b.radius_m);
            let theirs =
                query::distance(&Isometry3::identity(), &pa, &Isometry3::identity(), &pb).unwrap();
            // parry reports 0 for overlapping shapes; compare the separation. Its GJK stops
            // within its own tolerance (about 1e-5 m here) above the exact segment distance.
            assert!(
                (ours.max(0.0) - theirs).abs() < 2e-5,
                "ours {ours}, parry {theirs}"
            );
            assert!(
                ours.max(0.0) <= theirs + 1e-9,
                "ours {ours} above parry {theirs}"
            );
            checked += 1;
        }
    }
    assert!(checked > 1000);
}
