//! Plots as hand-written SVG: grouped bars (ours beside the paper's) and a step trace.
//!
//! Written by hand rather than with `plotters` because two chart kinds need no more than a
//! few SVG elements, and this keeps the evaluation free of a plotting stack.

use std::fmt::Write as _;

use sightline_sim::metrics::StepRecord;

use crate::report::{Row, Summary};

const W: f64 = 960.0;
const H: f64 = 420.0;
const LEFT: f64 = 60.0;
const RIGHT: f64 = 20.0;
const TOP: f64 = 40.0;
const BOTTOM: f64 = 90.0;
const COLOURS: [&str; 4] = ["#4e79a7", "#f28e2b", "#59a14f", "#e15759"];

fn escape(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

fn header(out: &mut String, title: &str) {
    let _ = writeln!(
        out,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" viewBox="0 0 {W} {H}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(out, r#"<rect width="{W}" height="{H}" fill="white"/>"#);
    let _ = writeln!(
        out,
        r#"<text x="{}" y="22" text-anchor="middle" font-size="15">{}</text>"#,
        W / 2.0,
        escape(title)
    );
}

fn y_axis(out: &mut String, y_max: f64, ticks: usize, label: &str) {
    let plot_h = H - TOP - BOTTOM;
    for i in 0..=ticks {
        let v = y_max * i as f64 / ticks as f64;
        let y = TOP + plot_h * (1.0 - v / y_max);
        let _ = writeln!(
            out,
            r##"<line x1="{LEFT}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="#ddd"/><text x="{:.1}" y="{:.1}" text-anchor="end">{v:.2}</text>"##,
            W - RIGHT,
            LEFT - 6.0,
            y + 4.0
        );
    }
    let _ = writeln!(
        out,
        r#"<text x="16" y="{:.1}" transform="rotate(-90 16 {:.1})" text-anchor="middle">{}</text>"#,
        TOP + plot_h / 2.0,
        TOP + plot_h / 2.0,
        escape(label)
    );
}

/// Grouped bars per case: one bar per configuration, ours solid and the paper's as an
/// outlined bar beside it. `value` picks the number from a row (given its test count; the
/// paper ran 50 per row).
pub fn rows_bar_chart(
    title: &str,
    y_label: &str,
    summary: &Summary,
    value: fn(&crate::report::RowNumbers, u32) -> f64,
) -> String {
    let mut cases: Vec<String> = Vec::new();
    for r in &summary.rows {
        if !cases.contains(&r.case) {
            cases.push(r.case.clone());
        }
    }
    let mut out = String::new();
    header(&mut out, title);
    y_axis(&mut out, 1.0, 5, y_label);
    let plot_w = W - LEFT - RIGHT;
    let plot_h = H - TOP - BOTTOM;
    let group_w = plot_w / cases.len().max(1) as f64;
    for (ci, case) in cases.iter().enumerate() {
        let rows: Vec<&Row> = summary.rows.iter().filter(|r| &r.case == case).collect();
        let bar_w = group_w * 0.8 / (rows.len().max(1) as f64 * 2.0);
        let x0 = LEFT + ci as f64 * group_w + group_w * 0.1;
        for (ri, row) in rows.iter().enumerate() {
            let colour = COLOURS[ri % COLOURS.len()];
            let ours = value(&row.ours, row.tests).clamp(0.0, 1.0);
            let x = x0 + ri as f64 * 2.0 * bar_w;
            let h = plot_h * ours;
            let _ = writeln!(
                out,
                r#"<rect x="{x:.1}" y="{:.1}" width="{:.1}" height="{h:.1}" fill="{colour}"><title>{} {}: {ours:.3}</title></rect>"#,
                TOP + plot_h - h,
                bar_w * 0.95,
                escape(case),
                escape(&row.label)
            );
            if let Some(paper) = row.paper.as_ref().map(|p| value(p, 50)) {
                let h = plot_h * paper.clamp(0.0, 1.0);
                let _ = writeln!(
                    out,
                    r#"<rect x="{:.1}" y="{:.1}" width="{:.1}" height="{h:.1}" fill="none" stroke="{colour}" stroke-width="1.5" stroke-dasharray="3 2"><title>paper {} {}: {paper:.3}</title></rect>"#,
                    x + bar_w,
                    TOP + plot_h - h,
                    bar_w * 0.95,
                    escape(case),
                    escape(&row.label)
                );
            }
        }
        let _ = writeln!(
            out,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{}</text>"#,
            LEFT + (ci as f64 + 0.5) * group_w,
            TOP + plot_h + 18.0,
            escape(case)
        );
    }
    // Legend: configurations, then ours/paper.
    let labels: Vec<String> =
        summary
            .rows
            .iter()
            .map(|r| r.label.clone())
            .fold(Vec::new(), |mut acc, l| {
                if !acc.contains(&l) {
                    acc.push(l);
                }
                acc
            });
    for (i, label) in labels.iter().enumerate() {
        let x = LEFT + (i % 2) as f64 * 330.0;
        let y = H - BOTTOM + 40.0 + (i / 2) as f64 * 16.0;
        let _ = writeln!(
            out,
            r#"<rect x="{x:.1}" y="{:.1}" width="12" height="10" fill="{}"/><text x="{:.1}" y="{y:.1}">{}</text>"#,
            y - 9.0,
            COLOURS[i % COLOURS.len()],
            x + 16.0,
            escape(label)
        );
    }
    let _ = writeln!(
        out,
        r##"<text x="{:.1}" y="{:.1}">solid: Sightline; dashed outline: the paper</text>"##,
        LEFT + 680.0,
        H - BOTTOM + 40.0
    );
    out.push_str("</svg>\n");
    out
}

/// A test's trace over time: nearest obstacle distance, camera–target distance and θ, with
/// the steps where the target was not detected, the IK failed, or the arm collided.
pub fn trace_plot(title: &str, records: &[StepRecord], duration_s: f64) -> String {
    let mut out = String::new();
    header(&mut out, title);
    let y_max = 2.0;
    y_axis(&mut out, y_max, 4, "metres (θ in rad)");
    let plot_w = W - LEFT - RIGHT;
    let plot_h = H - TOP - BOTTOM;
    let x_of = |t: f64| LEFT + plot_w * (t / duration_s.max(1e-9));
    let y_of = |v: f64| TOP + plot_h * (1.0 - v.clamp(0.0, y_max) / y_max);
    for i in 0..=5 {
        let t = duration_s * f64::from(i) / 5.0;
        let _ = writeln!(
            out,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{t:.1} s</text>"#,
            x_of(t),
            TOP + plot_h + 16.0
        );
    }
    // Event bands.
    let step_w = plot_w / (duration_s / 0.05).max(1.0);
    for r in records {
        let x = x_of(r.time_s);
        if !r.detected {
            let _ = writeln!(
                out,
                r##"<rect x="{x:.1}" y="{:.1}" width="{step_w:.1}" height="6" fill="#bbb"/>"##,
                TOP + plot_h + 22.0
            );
        }
        if r.ik.is_failure() {
            let _ = writeln!(
                out,
                r##"<rect x="{x:.1}" y="{:.1}" width="{step_w:.1}" height="6" fill="#f28e2b"/>"##,
                TOP + plot_h + 30.0
            );
        }
        if r.collided {
            let _ = writeln!(
                out,
                r##"<line x1="{x:.1}" y1="{TOP}" x2="{x:.1}" y2="{:.1}" stroke="#e15759" stroke-width="2"/>"##,
                TOP + plot_h
            );
        }
    }
    type Series = (&'static str, &'static str, fn(&StepRecord) -> Option<f64>);
    let series: [Series; 3] = [
        ("nearest obstacle (m)", "#e15759", |r| r.nearest_obstacle_m),
        ("camera–target distance (m)", "#4e79a7", |r| {
            Some(r.target_distance_m)
        }),
        ("θ off the optical axis (rad)", "#59a14f", |r| {
            Some(r.target_angle_rad)
        }),
    ];
    for (i, (name, colour, value)) in series.iter().enumerate() {
        let points: Vec<String> = records
            .iter()
            .filter_map(|r| value(r).map(|v| format!("{:.1},{:.1}", x_of(r.time_s), y_of(v))))
            .collect();
        if !points.is_empty() {
            let _ = writeln!(
                out,
                r#"<polyline points="{}" fill="none" stroke="{colour}" stroke-width="1.8"/>"#,
                points.join(" ")
            );
        }
        let x = LEFT + i as f64 * 250.0;
        let y = H - BOTTOM + 58.0;
        let _ = writeln!(
            out,
            r#"<rect x="{x:.1}" y="{:.1}" width="12" height="3" fill="{colour}"/><text x="{:.1}" y="{y:.1}">{}</text>"#,
            y - 5.0,
            x + 16.0,
            escape(name)
        );
    }
    let _ = writeln!(
        out,
        r##"<text x="{LEFT}" y="{:.1}">grey: target not detected; orange: IK failed; red line: collision</text>"##,
        H - BOTTOM + 76.0
    );
    out.push_str("</svg>\n");
    out
}
