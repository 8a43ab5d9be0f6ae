//! `sightline eval` end to end on a tiny plan.

use std::process::Command;

fn sightline() -> Command {
    Command::new(env!("CARGO_BIN_EXE_sightline"))
}

/// The run's stdout, once it is known to have succeeded.
fn succeeded(output: &std::process::Output) -> String {
    let stdout = String::from_utf8_lossy(&output.stdout).into_owned();
    assert!(
        output.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    stdout
}

/// `sightline eval` of the held arm on `case`, every configuration.
fn eval_hold(case: &str) -> Command {
    let mut command = sightline();
    command.args([
        "eval",
        "--controller",
        "hold",
        "--case",
        case,
        "--config",
        "all",
    ]);
    command
}

#[test]
fn eval_prints_the_table_and_writes_json_and_plots() {
    let dir = std::env::temp_dir().join(format!("sightline-eval-cli-{}", std::process::id()));
    let json = dir.join("out/summary.json");
    let output = eval_hold("s1-1")
        .args([
            "--seeds",
            "0-1",
            "--resolution",
            "80x60",
            "--quiet",
            "--threads",
            "2",
        ])
        .arg("--json")
        .arg(&json)
        .arg("--report")
        .arg(dir.join("plots"))
        .output()
        .expect("runs");
    let stdout = succeeded(&output);
    assert!(stdout.contains("Table I"), "{stdout}");
    assert!(stdout.contains("F_track + F_occl + F_col + F_reach"));
    assert!(
        stdout.contains("(   9)"),
        "the paper's 9 failures beside ours: {stdout}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("json written"))
            .expect("valid json");
    assert_eq!(summary["rows"][0]["tests"], 2);
    for plot in ["tracking_rate.svg", "ik_failure_rate.svg", "trace.svg"] {
        let text = std::fs::read_to_string(dir.join("plots").join(plot)).expect("plot written");
        assert!(text.starts_with("<svg"));
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn eval_rejects_bad_input_with_status_2() {
    for args in [
        vec!["eval", "--case", "s9", "--controller", "hold"],
        vec!["eval", "--seeds", "5-1", "--controller", "hold"],
        vec!["eval", "--resolution", "big", "--controller", "hold"],
        vec!["eval", "--config", "everything", "--controller", "hold"],
        vec!["eval", "--camera-dropout", "2", "--controller", "hold"],
        vec!["eval", "--detection", "magic", "--controller", "hold"],
    ] {
        let output = sightline().args(&args).output().expect("runs");
        assert_eq!(
            output.status.code(),
            Some(2),
            "{args:?}: {}",
            String::from_utf8_lossy(&output.stderr)
        );
    }
}

#[test]
fn eval_with_rendered_detection_reports_what_the_detector_found() {
    let dir = std::env::temp_dir().join(format!("sightline-eval-rendered-{}", std::process::id()));
    let json = dir.join("summary.json");
    let output = eval_hold("s1-0")
        .args(["--seeds", "0", "--resolution", "320x240", "--quiet"])
        .args(["--detection", "rendered", "--json"])
        .arg(&json)
        .output()
        .expect("runs");
    let stdout = succeeded(&output);
    assert!(stdout.contains("Detection: rendered"), "{stdout}");
    assert!(stdout.contains("Rendered detection per row"), "{stdout}");
    assert!(stdout.contains("of which AprilTag+pose"), "{stdout}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("json written"))
            .expect("valid json");
    assert_eq!(summary["detection"], "rendered");
    // Holding still at the start pose, 1 m from the still-visible target: mostly found.
    let found = summary["rows"][0]["detection"]["found_rate"]
        .as_f64()
        .expect("a found rate");
    assert!(found > 0.3, "found {found}");
    let _ = std::fs::remove_dir_all(&dir);
}
