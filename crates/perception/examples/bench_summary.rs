//! Median and p99 per iteration from Criterion's raw samples, for docs/PERFORMANCE.md.
//! Run after the benches:
//! `cargo run -p sightline-perception --example bench_summary -- $CARGO_TARGET_DIR/criterion`.

use std::path::{Path, PathBuf};

/// `(benchmark, median ms, p99 ms, samples)` from one `new/sample.json`.
fn summarize(root: &Path, sample: &Path) -> Option<(String, f64, f64, usize)> {
    let text = std::fs::read_to_string(sample).ok()?;
    let json: serde_json::Value = serde_json::from_str(&text).ok()?;
    let iters = json["iters"].as_array()?;
    let times = json["times"].as_array()?;
    let mut per: Vec<f64> = iters
        .iter()
        .zip(times)
        .filter_map(|(i, t)| Some(t.as_f64()? / i.as_f64()?))
        .collect();
    if per.is_empty() {
        return None;
    }
    per.sort_by(f64::total_cmp);
    let median = per[per.len() / 2];
    let p99 = per[((per.len() as f64 * 0.99).ceil() as usize).clamp(1, per.len()) - 1];
    let name = sample
        .parent()?
        .parent()?
        .strip_prefix(root)
        .ok()?
        .display()
        .to_string();
    Some((name, median / 1e6, p99 / 1e6, per.len()))
}

fn samples(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for path in entries.flatten().map(|e| e.path()) {
        if path.ends_with("new") {
            out.push(path.join("sample.json"));
        } else if path.is_dir() {
            samples(&path, out);
        }
    }
}

fn main() {
    let root = PathBuf::from(
        std::env::args()
            .nth(1)
            .unwrap_or_else(|| "target/criterion".into()),
    );
    let mut files = Vec::new();
    samples(&root, &mut files);
    let mut rows: Vec<_> = files.iter().filter_map(|f| summarize(&root, f)).collect();
    rows.sort_by(|a, b| a.0.cmp(&b.0));
    println!("| benchmark | median of samples (ms) | p99 of samples (ms) | samples |");
    println!("|---|---|---|---|");
    for (name, median, p99, n) in rows {
        println!("| {name} | {median:.3} | {p99:.3} | {n} |");
    }
}
