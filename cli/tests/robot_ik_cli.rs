//! `sightline robot ik`, run as the real binary.

mod common;

use common::{expect_success, iiwa, on_iiwa, sightline};

/// The number after `"key":` in a one-line JSON object.
fn number_after(json: &str, key: &str) -> f64 {
    let start = json.find(&format!("\"{key}\":")).expect(key) + key.len() + 3;
    let rest = &json[start..];
    let end = rest.find([',', '}']).expect("a number ends");
    rest[..end].parse().expect("a number")
}

#[test]
fn robot_ik_runs_the_trac_ik_protocol_and_prints_json() {
    let out = on_iiwa(
        &["robot", "ik"],
        "camera_optical_frame",
        &[
            "--random",
            "40",
            "--seed",
            "3",
            "--budget-ms",
            "1000",
            "--json",
        ],
    );
    expect_success(&out);
    let json = String::from_utf8_lossy(&out.stdout);
    assert_eq!(number_after(&json, "samples"), 40.0);
    assert_eq!(number_after(&json, "seed"), 3.0);
    assert_eq!(number_after(&json, "dof"), 7.0);
    assert!(number_after(&json, "solved") >= 39.0, "{json}");
    let (median, p99) = (
        number_after(&json, "median_ms"),
        number_after(&json, "p99_ms"),
    );
    assert!(median > 0.0 && median <= p99, "{json}");
    assert!(json.contains("\"tip_link\":\"camera_optical_frame\""));
}

#[test]
fn robot_ik_text_report_names_the_chain_and_the_rate() {
    let urdf = iiwa();
    let out = sightline(&[
        "robot",
        "ik",
        "--urdf",
        &urdf,
        "--tip-link",
        "iiwa_link_ee",
        "--random",
        "10",
        "--budget-ms",
        "1000",
    ]);
    expect_success(&out);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("iiwa_link_0 -> iiwa_link_ee (7 joints)"),
        "{text}"
    );
    assert!(text.contains("solved 10 of 10"), "{text}");
}

#[test]
fn robot_ik_bad_input_exits_2() {
    let urdf = iiwa();
    for (urdf, rest) in [
        (urdf.as_str(), vec!["--random", "0"]),
        (
            urdf.as_str(),
            vec!["--random", "5", "--tip-link", "no_such_link"],
        ),
        (urdf.as_str(), vec!["--random", "5", "--tolerance-m", "-1"]),
        ("/no/such/file.urdf", vec!["--random", "5"]),
    ] {
        let mut args = vec!["robot", "ik", "--urdf", urdf];
        args.extend(rest);
        let out = sightline(&args);
        assert_eq!(
            out.status.code(),
            Some(2),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}
