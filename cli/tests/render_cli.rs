//! `sightline render` end to end: a small picture of a short test with the arm held still.

use std::path::Path;
use std::process::Command;

fn sightline() -> Command {
    Command::new(env!("CARGO_BIN_EXE_sightline"))
}

fn render(out: &Path, extra: &[&str]) -> std::process::Output {
    sightline()
        .args([
            "render",
            "--case",
            "s1-2",
            "--seed",
            "3",
            "--controller",
            "still",
            "--resolution",
            "80x60",
            "--size",
            "96x54",
            "--quiet",
        ])
        .args(extra)
        .arg("-o")
        .arg(out)
        .output()
        .expect("runs")
}

/// Width, height and RGB bytes of a PNG.
fn decode(path: &Path) -> (u32, u32, Vec<u8>) {
    let file = std::fs::File::open(path).expect("the picture exists");
    let mut reader = png::Decoder::new(std::io::BufReader::new(file))
        .read_info()
        .expect("a PNG");
    let mut buffer = vec![0; reader.output_buffer_size().expect("a size")];
    let info = reader.next_frame(&mut buffer).expect("a frame");
    assert_eq!(info.color_type, png::ColorType::Rgb);
    assert_eq!(info.bit_depth, png::BitDepth::Eight);
    buffer.truncate(info.buffer_size());
    (info.width, info.height, buffer)
}

#[test]
fn render_writes_the_same_colour_png_for_the_same_moment() {
    let dir = std::env::temp_dir().join(format!("sightline-render-cli-{}", std::process::id()));
    let a = dir.join("a.png");
    let b = dir.join("sub/b.png");
    for (path, step) in [(&a, "5"), (&b, "5")] {
        let output = render(path, &["--step", step]);
        assert!(
            output.status.success(),
            "{}",
            String::from_utf8_lossy(&output.stderr)
        );
    }
    let (width, height, pixels) = decode(&a);
    assert_eq!((width, height), (96, 54));
    assert_eq!(pixels.len(), 96 * 54 * 3);
    // Not one flat colour: floor, arm, people, target.
    let first = &pixels[..3];
    assert!(pixels.chunks(3).any(|p| p != first));
    assert_eq!(decode(&b), (width, height, pixels.clone()), "deterministic");
    // Another moment, another picture (the target and the people move).
    let c = dir.join("c.png");
    let output = render(&c, &["--step", "40", "--from", "external"]);
    assert!(output.status.success());
    assert_ne!(decode(&c).2, pixels);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn render_rejects_bad_arguments_with_status_2() {
    let out = std::env::temp_dir().join(format!("sightline-render-bad-{}.png", std::process::id()));
    for extra in [
        &["--from", "above"][..],
        &["--size", "10"][..],
        &["--step", "100000"][..],
        &["--supersampling", "9"][..],
        &["--eye", "1,2", "--look-at", "0,0,0"][..],
    ] {
        let output = render(&out, extra);
        assert_eq!(output.status.code(), Some(2), "{extra:?}");
        assert!(!output.stderr.is_empty());
    }
    assert!(!out.exists());
}
