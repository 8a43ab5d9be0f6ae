//! Compares, on images rendered at known poses: the AprilTag C library's corners (as
//! `sightline-fiducial` calls it, refinement off), `sightline-fiducial`'s detector (the C
//! library plus its own corner refinement) and `kornia-apriltag` 0.2 (pure Rust).
//! Detection rate, corner error, pose error and time per 640x480 frame, interleaved in
//! one run on one thread.

use std::time::Instant;

use kornia_apriltag::{AprilTagDecoder, DecodeTagsConfig, family::TagFamilyKind};
use kornia_image::{Image, ImageSize};
use nalgebra::{Isometry3, Vector3};
use sightline_fiducial::{
    CameraIntrinsics, Detector, DetectorConfig, PoseConfig, RenderOptions, TagFamily,
    estimate_tag_pose, facing_camera, render_tag, tag_corners_in_tag,
};

#[derive(Default)]
struct Tally {
    name: &'static str,
    found: usize,
    wrong_id: usize,
    corner_sq: Vec<f64>,
    corner_d: Vec<[f64; 2]>,
    position_rel: Vec<f64>,
    orientation_deg: Vec<f64>,
    times_us: Vec<f64>,
}

fn percentile(values: &mut [f64], q: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    values.sort_by(f64::total_cmp);
    values[((values.len() - 1) as f64 * q).round() as usize]
}

/// The cyclic order (and direction) of `found` that best matches `truth`: detectors
/// differ in where they start; that is a convention, not an error.
fn align(found: [[f64; 2]; 4], truth: &[[f64; 2]; 4]) -> [[f64; 2]; 4] {
    let mut best = (f64::INFINITY, found);
    for reverse in [false, true] {
        for shift in 0..4 {
            let mut c = [[0.0; 2]; 4];
            for k in 0..4 {
                let j = if reverse { (4 + shift - k) % 4 } else { (shift + k) % 4 };
                c[k] = found[j];
            }
            let e: f64 = c
                .iter()
                .zip(truth)
                .map(|(a, b)| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2))
                .sum();
            if e < best.0 {
                best = (e, c);
            }
        }
    }
    best.1
}

fn score(
    tally: &mut Tally,
    id: u32,
    detections: &[(u32, [[f64; 2]; 4])],
    truth_corners: &[[f64; 2]; 4],
    truth: &Isometry3<f64>,
    camera: &CameraIntrinsics,
    micros: f64,
) {
    tally.times_us.push(micros);
    let Some((_, corners)) = detections.iter().find(|(i, _)| *i == id) else {
        tally.wrong_id += usize::from(!detections.is_empty());
        return;
    };
    tally.found += 1;
    let corners = align(*corners, truth_corners);
    for (a, b) in corners.iter().zip(truth_corners) {
        tally.corner_sq.push((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2));
        tally.corner_d.push([a[0] - b[0], a[1] - b[1]]);
    }
    if let Ok(pose) = estimate_tag_pose(camera, &corners, 0.16, None, &PoseConfig::default()) {
        let d = truth.translation.vector.norm();
        tally
            .position_rel
            .push((pose.camera_from_tag.translation.vector - truth.translation.vector).norm() / d);
        tally
            .orientation_deg
            .push(pose.camera_from_tag.rotation.angle_to(&truth.rotation).to_degrees());
    }
}

fn main() {
    let camera = CameraIntrinsics::from_fov(640, 480, 70f64.to_radians(), 55f64.to_radians())
        .expect("camera");
    let size = ImageSize {
        width: 640,
        height: 480,
    };
    let mut kornia = AprilTagDecoder::new(
        DecodeTagsConfig::new(vec![TagFamilyKind::Tag36H11]).expect("config"),
        size,
    )
    .expect("decoder");
    let mut library = Detector::new(DetectorConfig {
        corner_refinement_rounds: 0,
        ..DetectorConfig::default()
    })
    .expect("detector");
    let mut ours = Detector::new(DetectorConfig::default()).expect("detector");
    let mut tallies = [
        Tally { name: "AprilTag C library (apriltag 0.4)", ..Tally::default() },
        Tally { name: "sightline-fiducial (C + refinement)", ..Tally::default() },
        Tally { name: "kornia-apriltag 0.2", ..Tally::default() },
    ];
    let mut frames = 0;
    let mut seed = 0u64;
    for round in 0..3 {
        for &distance in &[0.3, 0.5, 0.8, 1.2, 1.6, 2.0] {
            for &off_axis_deg in &[0.0f64, 20.0, 40.0, 60.0] {
                for k in 0..3 {
                    seed += 1;
                    let spread = (distance / 0.8f64).min(1.0);
                    let dir = [[0.0, 0.0], [0.12, -0.08], [-0.15, 0.1]][k];
                    let ray = Vector3::new(dir[0] * spread, dir[1] * spread, 1.0).normalize();
                    let truth = facing_camera(
                        &(ray * distance),
                        off_axis_deg.to_radians(),
                        0.7 + 2.1 * k as f64 + round as f64,
                        0.4 * seed as f64,
                    );
                    let id = (seed * 37 % 587) as u32;
                    let options = RenderOptions { seed, ..RenderOptions::default() };
                    let image = render_tag(&camera, TagFamily::Tag36h11, id, 0.16, &truth, &options)
                        .expect("render");
                    let truth_corners = tag_corners_in_tag(0.16).map(|c| {
                        let p = camera.project(&(truth * c)).expect("in front");
                        [p.x, p.y]
                    });
                    frames += 1;
                    let kimage = Image::<u8, 1>::new(size, image.pixels().to_vec()).expect("image");
                    // Interleaved, so that machine load hits all three alike.
                    for (which, tally) in tallies.iter_mut().enumerate() {
                        let start = Instant::now();
                        let found: Vec<(u32, [[f64; 2]; 4])> = match which {
                            0 => library.detect(&image).expect("detect").into_iter().map(|d| (d.id, d.corners_px)).collect(),
                            1 => ours.detect(&image).expect("detect").into_iter().map(|d| (d.id, d.corners_px)).collect(),
                            _ => {
                                kornia.clear();
                                kornia
                                    .decode(&kimage)
                                    .expect("decode")
                                    .into_iter()
                                    .map(|d| {
                                        let c = d.quad.corners;
                                        (u32::from(d.id), c.map(|p| [f64::from(p.x), f64::from(p.y)]))
                                    })
                                    .collect()
                            }
                        };
                        let micros = start.elapsed().as_secs_f64() * 1e6;
                        score(tally, id, &found, &truth_corners, &truth, &camera, micros);
                    }
                }
            }
        }
    }
    println!("{frames} frames of one 0.16 m tag36h11 tag, 0.3-2 m, 0-60 deg off-axis, blur 0.6 px, noise 2 levels");
    println!("| detector | found | wrong id | corner RMS px | mean corner offset px | RMS about it px | pose pos. p95 % | orient. p95 deg | orient. max deg | time median us | time p99 us |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    for t in &mut tallies {
        let rms = (t.corner_sq.iter().sum::<f64>() / t.corner_sq.len().max(1) as f64).sqrt();
        let n = t.corner_d.len().max(1) as f64;
        let mean = [0, 1].map(|k| t.corner_d.iter().map(|d| d[k]).sum::<f64>() / n);
        let about = (t.corner_d.iter().map(|d| (d[0] - mean[0]).powi(2) + (d[1] - mean[1]).powi(2)).sum::<f64>() / n).sqrt();
        let mut times = t.times_us.clone();
        let mut pos = t.position_rel.clone();
        let mut ori = t.orientation_deg.clone();
        println!(
            "| {} | {}/{} | {} | {:.3} | ({:+.3}, {:+.3}) | {:.3} | {:.3} | {:.2} | {:.2} | {:.0} | {:.0} |",
            t.name,
            t.found,
            frames,
            t.wrong_id,
            rms,
            mean[0],
            mean[1],
            about,
            100.0 * percentile(&mut pos, 0.95),
            percentile(&mut ori, 0.95),
            percentile(&mut ori, 1.0),
            percentile(&mut times, 0.5),
            percentile(&mut times, 0.99),
        );
    }
}
