//! `sightline robot info` and `sightline robot fk`, run as the real binary.

#![allow(clippy::unwrap_used)] // test helpers: a failed fixture write is a failed test

mod common;

use common::{expect_success, iiwa, on_iiwa, scratch, sightline, stderr, stdout};

/// Parses `[a,b,c]` after `"key":` in a JSON line (the test avoids a JSON dependency).
fn numbers_after(json: &str, key: &str) -> Vec<f64> {
    let start = json.find(&format!("\"{key}\":[")).expect(key) + key.len() + 4;
    let end = start + json[start..].find(']').unwrap();
    json[start..end]
        .split(',')
        .map(|x| x.parse().unwrap())
        .collect()
}

#[test]
fn fk_json_is_exactly_position_and_quaternion_in_the_base_frame() {
    let out = on_iiwa(
        &["robot", "fk"],
        "iiwa_link_ee",
        &["--joints", "0,0,0,0,0,0,0", "--json"],
    );
    expect_success(&out);
    let text = stdout(&out);
    assert_exact_shape(text.trim());
    let p = numbers_after(&text, "position");
    let q = numbers_after(&text, "quaternion_xyzw");
    assert!(
        (p[0].abs() + p[1].abs() + (p[2] - 1.306).abs()) < 1e-12,
        "{p:?}"
    );
    assert_eq!(q, vec![0.0, 0.0, 0.0, 1.0]);
}

/// Exactly `{"position":[x,y,z],"quaternion_xyzw":[x,y,z,w]}` and nothing else.
fn assert_exact_shape(json: &str) {
    let rest = json.strip_prefix(r#"{"position":["#).expect(json);
    let (position, rest) = rest.split_once(r#"],"quaternion_xyzw":["#).expect(json);
    let quaternion = rest.strip_suffix("]}").expect(json);
    assert_eq!(
        position
            .split(',')
            .filter(|x| x.parse::<f64>().is_ok())
            .count(),
        3,
        "{json}"
    );
    assert_eq!(
        quaternion
            .split(',')
            .filter(|x| x.parse::<f64>().is_ok())
            .count(),
        4,
        "{json}"
    );
}

#[test]
fn fk_bends_the_arm_and_all_links_lists_every_link() {
    // Joint 2 at +90°: the arm lies along +x (the DH convention of the shipped URDF).
    let out = on_iiwa(
        &["robot", "fk"],
        "iiwa_link_ee",
        &[
            "--joints",
            "0,90,0,0,0,0,0",
            "--degrees",
            "--json",
            "--all-links",
        ],
    );
    expect_success(&out);
    let text = stdout(&out);
    let p = numbers_after(&text, "position");
    assert!(
        (p[0] - 0.946).abs() < 1e-9 && p[1].abs() < 1e-9 && (p[2] - 0.36).abs() < 1e-9,
        "{p:?}"
    );
    assert!(text.starts_with(r#"{"position":["#), "{text}");
    for link in [
        "iiwa_link_0",
        "iiwa_link_4",
        "iiwa_link_ee",
        "camera_link",
        "camera_optical_frame",
    ] {
        assert!(
            text.contains(&format!(r#""name":"{link}""#)),
            "{link} missing: {text}"
        );
    }
}

#[test]
fn info_prints_chain_joints_limits_and_capsules() {
    let out = sightline(&["robot", "info", "--urdf", &iiwa()]);
    expect_success(&out);
    let text = stdout(&out);
    assert!(
        text.contains(
            "chain: iiwa_link_0 -> camera_optical_frame (11 links, 7 degrees of freedom)"
        ),
        "{text}"
    );
    assert!(
        text.contains("iiwa_joint_4") && text.contains("120.0°"),
        "{text}"
    );
    assert!(
        text.contains("iiwa14.toml"),
        "the config beside the URDF is used: {text}"
    );
    assert!(
        text.contains("radius 0.0900") && text.contains("from capsule"),
        "{text}"
    );
    assert!(text.contains("self-collision:"), "{text}");
}

#[test]
fn bad_input_exits_with_status_2_and_names_the_problem() {
    let urdf = iiwa();
    let dir = scratch("robot_cli", "bad");
    let malformed = dir.join("malformed.urdf");
    std::fs::write(&malformed, "<robot name=\"x\"><link name=\"a\">").unwrap();
    let malformed = malformed.display().to_string();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["robot", "info", "--urdf", "/nonexistent/robot.urdf"],
            "/nonexistent/robot.urdf",
        ),
        (
            vec!["robot", "info", "--urdf", &malformed],
            "malformed URDF",
        ),
        (
            vec![
                "robot",
                "fk",
                "--urdf",
                &urdf,
                "--tip-link",
                "iiwa_link_9",
                "--joints",
                "0,0,0,0,0,0,0",
            ],
            "unknown link `iiwa_link_9`",
        ),
        (
            vec![
                "robot",
                "fk",
                "--urdf",
                &urdf,
                "--base-link",
                "iiwa_link_4",
                "--tip-link",
                "iiwa_link_2",
                "--joints",
                "0,0",
            ],
            "swap",
        ),
        (
            vec!["robot", "fk", "--urdf", &urdf, "--joints", "0,0,0"],
            "expected 7 joint values",
        ),
        (
            vec!["robot", "fk", "--urdf", &urdf, "--joints", "0,0,x,0,0,0,0"],
            "`x`",
        ),
        (
            vec![
                "robot",
                "fk",
                "--urdf",
                &urdf,
                "--joints",
                "0,0,0,2.5,0,0,0",
                "--strict",
            ],
            "iiwa_joint_4",
        ),
        (vec!["robot", "fk", "--urdf", &urdf], "--joints"),
    ];
    for (args, needle) in cases {
        let out = sightline(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", stderr(&out));
        assert!(
            stderr(&out).contains(needle),
            "{args:?}: stderr lacks `{needle}`: {}",
            stderr(&out)
        );
    }
}

#[test]
fn out_of_limit_values_warn_without_strict() {
    let out = sightline(&[
        "robot",
        "fk",
        "--urdf",
        &iiwa(),
        "--joints",
        "0,0,0,2.5,0,0,0",
        "--json",
    ]);
    expect_success(&out);
    assert!(
        stderr(&out).contains("warning: joint `iiwa_joint_4` value 2.5 is outside its limit"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn a_link_off_the_chain_is_bad_input() {
    let dir = scratch("robot_cli", "branch");
    let urdf = dir.join("branch.urdf");
    std::fs::write(
        &urdf,
        r#"<robot name="branch">
  <link name="base"/><link name="arm"/><link name="head"/>
  <joint name="arm_joint" type="continuous"><parent link="base"/><child link="arm"/><origin xyz="0 0 0.5"/><axis xyz="0 0 1"/></joint>
  <joint name="head_joint" type="continuous"><parent link="base"/><child link="head"/><origin xyz="0 0 1"/><axis xyz="0 1 0"/></joint>
</robot>"#,
    )
    .unwrap();
    let urdf = urdf.display().to_string();
    let out = sightline(&[
        "robot",
        "fk",
        "--urdf",
        &urdf,
        "--base-link",
        "arm",
        "--tip-link",
        "head",
        "--joints",
        "",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("no chain from `arm` to `head`"),
        "{}",
        stderr(&out)
    );
    // With a named tip the chain works; the other branch is listed as not modelled.
    let out = sightline(&["robot", "info", "--urdf", &urdf, "--tip-link", "arm"]);
    expect_success(&out);
    assert!(
        stdout(&out).contains("not modelled (off the chain): head"),
        "{}",
        stdout(&out)
    );
    // Without a tip, two equally deep branches are ambiguous.
    let out = sightline(&["robot", "info", "--urdf", &urdf]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("cannot choose the tip link"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn missing_meshes_are_a_warning_for_fk() {
    let dir = scratch("robot_cli", "mesh");
    let urdf = dir.join("meshy.urdf");
    std::fs::write(
        &urdf,
        r#"<robot name="meshy">
  <link name="base"><collision><geometry><mesh filename="package://meshy_description/meshes/base.stl"/></geometry></collision></link>
  <link name="tool"/>
  <joint name="j" type="prismatic"><parent link="base"/><child link="tool"/><axis xyz="0 0 1"/><limit lower="0" upper="1" velocity="0.2" effort="1"/></joint>
</robot>"#,
    )
    .unwrap();
    let urdf = urdf.display().to_string();
    let out = sightline(&["robot", "fk", "--urdf", &urdf, "--joints", "0.25", "--json"]);
    expect_success(&out);
    assert!(
        stderr(&out).contains("warning: base: no collision shape"),
        "{}",
        stderr(&out)
    );
    assert_exact_shape(stdout(&out).trim());
    assert_eq!(
        numbers_after(&stdout(&out), "position"),
        vec![0.0, 0.0, 0.25]
    );
}

#[test]
fn package_path_flag_finds_meshes_of_a_package_elsewhere() {
    let dir = scratch("robot_cli", "package_path");
    let pkg = dir.join("share/tool_description/meshes");
    std::fs::create_dir_all(&pkg).unwrap();
    // A 0.1 m cube as an OBJ mesh.
    let mut obj = String::new();
    for x in [-0.05, 0.05] {
        for y in [-0.05, 0.05] {
            for z in [-0.05, 0.05] {
                obj.push_str(&format!("v {x} {y} {z}\n"));
            }
        }
    }
    obj.push_str("f 1 2 3\nf 5 6 7\nf 2 4 8\n");
    std::fs::write(pkg.join("tool.obj"), obj).unwrap();
    let urdf = dir.join("urdf/tool.urdf");
    std::fs::create_dir_all(urdf.parent().unwrap()).unwrap();
    std::fs::write(
        &urdf,
        r#"<robot name="tool">
  <link name="base"/>
  <link name="tool"><collision><geometry><mesh filename="package://tool_description/meshes/tool.obj"/></geometry></collision></link>
  <joint name="j" type="continuous"><parent link="base"/><child link="tool"/><axis xyz="0 0 1"/><limit effort="1" velocity="2"/></joint>
</robot>"#,
    )
    .unwrap();
    let urdf = urdf.display().to_string();
    let share = dir.join("share").display().to_string();
    let out = sightline(&["robot", "info", "--urdf", &urdf]);
    expect_success(&out);
    assert!(
        stderr(&out).contains("package `tool_description`"),
        "{}",
        stderr(&out)
    );
    let out = sightline(&["robot", "info", "--urdf", &urdf, "--package-path", &share]);
    expect_success(&out);
    assert!(stderr(&out).is_empty(), "{}", stderr(&out));
    assert!(
        stdout(&out).contains("from bounding mesh"),
        "{}",
        stdout(&out)
    );
}
