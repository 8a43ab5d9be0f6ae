//! `sightline detect`: find AprilTag 36h11 tags in a PNG and print their ids, corners and
//! poses, for users checking their camera and tags.
//!
//! A thin shell over `sightline-fiducial`. The image must be 8-bit (grayscale, RGB or RGBA;
//! colour is converted to luma); the intrinsics are those of the rectified image.
//! With `--layout` (a target layout TOML, see `TargetLayout`) the tags on the target are
//! also fused into one target pose, and each layout tag's own size is used.
//!
//! Bad input (an unreadable or 16-bit PNG, absurd or non-finite intrinsics or tag size,
//! a malformed layout) exits with status 2. Finding no tag is not an error.
//!
//! `--json` prints one object: `{"image":..,"width_px":..,"height_px":..,"tags":[..],
//! "target":..}`; each tag has `id`, `hamming`, `decision_margin`, `corners_px` (top-left,
//! top-right, bottom-right, bottom-left of the upright tag), `centre_px` and `pose` (or
//! null): `translation_m`, `quaternion_xyzw` (camera_from_tag, `w >= 0`), `distance_m`,
//! `reprojection_error_px`, `ambiguous` and `alternative` (the other planar solution).

use std::path::PathBuf;

use anyhow::{Context, anyhow};
use nalgebra::Isometry3;
use serde::Serialize;
use sightline_fiducial::{
    CameraIntrinsics, DetectorConfig, GrayImage, PoseConfig, TagPose, TargetDetector,
    TargetDetectorConfig, TargetLayout, TargetObservation, estimate_tag_pose,
};

use crate::exit::CliError;

/// `sightline detect --image F.png --fx .. --fy .. --cx .. --cy .. --tag-size S [--json]`
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The image: an 8-bit PNG.
    #[arg(long, value_name = "FILE")]
    pub image: PathBuf,
    /// Focal length along x, in pixels.
    #[arg(long, allow_negative_numbers = true)]
    pub fx: f64,
    /// Focal length along y, in pixels.
    #[arg(long, allow_negative_numbers = true)]
    pub fy: f64,
    /// Principal point x, in pixels (pixel centres at integers).
    #[arg(long, allow_negative_numbers = true)]
    pub cx: f64,
    /// Principal point y, in pixels.
    #[arg(long, allow_negative_numbers = true)]
    pub cy: f64,
    /// The tags' size: the edge of the black border, in metres.
    #[arg(long, value_name = "METRES", allow_negative_numbers = true)]
    pub tag_size: f64,
    /// A target layout (TOML): fuse its tags into one target pose.
    #[arg(long, value_name = "FILE")]
    pub layout: Option<PathBuf>,
    /// Quad search decimation (1 finds smaller tags, 2 is faster).
    #[arg(long, default_value_t = 2.0)]
    pub decimation: f32,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Serialize)]
struct Report {
    image: String,
    width_px: u32,
    height_px: u32,
    tags: Vec<TagReport>,
    target: Option<TargetReport>,
}

#[derive(Debug, Serialize)]
struct TagReport {
    id: u32,
    hamming: u32,
    decision_margin: f32,
    corners_px: [[f64; 2]; 4],
    centre_px: [f64; 2],
    size_m: f64,
    pose: Option<PoseReport>,
}

#[derive(Debug, Serialize)]
struct PoseReport {
    translation_m: [f64; 3],
    quaternion_xyzw: [f64; 4],
    distance_m: f64,
    reprojection_error_px: f64,
    ambiguous: bool,
    alternative: Option<Box<PoseReport>>,
}

#[derive(Debug, Serialize)]
struct TargetReport {
    translation_m: [f64; 3],
    quaternion_xyzw: [f64; 4],
    distance_m: f64,
    reprojection_error_px: f64,
    max_corner_error_px: f64,
    tag_ids: Vec<u32>,
    ambiguous: bool,
}

fn parts(pose: &Isometry3<f64>) -> ([f64; 3], [f64; 4], f64) {
    let t = pose.translation.vector;
    let q = pose.rotation.coords; // x, y, z, w
    let s = if q[3] < 0.0 { -1.0 } else { 1.0 };
    (
        [t.x, t.y, t.z],
        [s * q[0], s * q[1], s * q[2], s * q[3]],
        t.norm(),
    )
}

fn pose_report(pose: &TagPose) -> PoseReport {
    let (translation_m, quaternion_xyzw, distance_m) = parts(&pose.camera_from_tag);
    PoseReport {
        translation_m,
        quaternion_xyzw,
        distance_m,
        reprojection_error_px: pose.reprojection_error_px,
        ambiguous: pose.ambiguous,
        alternative: pose.alternative.map(|alt| {
            let (translation_m, quaternion_xyzw, distance_m) = parts(&alt.camera_from_tag);
            Box::new(PoseReport {
                translation_m,
                quaternion_xyzw,
                distance_m,
                reprojection_error_px: alt.reprojection_error_px,
                ambiguous: pose.ambiguous,
                alternative: None,
            })
        }),
    }
}

pub fn run(args: Args) -> Result<(), CliError> {
    let image = GrayImage::read_png(&args.image).map_err(CliError::usage)?;
    let camera = CameraIntrinsics::new(
        args.fx,
        args.fy,
        args.cx,
        args.cy,
        image.width(),
        image.height(),
    )
    .map_err(CliError::usage)?;
    if !(args.tag_size.is_finite() && args.tag_size > 0.0 && args.tag_size < 100.0) {
        return Err(CliError::usage(anyhow!(
            "--tag-size {} must be a positive size in metres",
            args.tag_size
        )));
    }
    let layout = match &args.layout {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read {}", path.display()))
                .map_err(CliError::usage)?;
            let layout: TargetLayout = toml::from_str(&text)
                .with_context(|| format!("bad layout {}", path.display()))
                .map_err(CliError::usage)?;
            layout.validate().map_err(CliError::usage)?;
            layout
        }
        // Without a layout, a one-tag stand-in: only per-tag poses are reported.
        None => {
            TargetLayout::single(Default::default(), 0, args.tag_size).map_err(CliError::usage)?
        }
    };
    let config = TargetDetectorConfig {
        camera,
        layout: layout.clone(),
        detector: DetectorConfig {
            decimation: args.decimation,
            ..DetectorConfig::default()
        },
        pose: PoseConfig::default(),
    };
    let mut detector = TargetDetector::new(config).map_err(CliError::usage)?;
    let observation = detector.detect(&image, None).map_err(CliError::failure)?;
    let report = build_report(&args, &image, &camera, &layout, &observation);
    if args.json {
        let text = serde_json::to_string(&report).map_err(|e| CliError::failure(anyhow!(e)))?;
        println!("{text}");
    } else {
        print_text(&report);
    }
    Ok(())
}

fn build_report(
    args: &Args,
    image: &GrayImage,
    camera: &CameraIntrinsics,
    layout: &TargetLayout,
    observation: &TargetObservation,
) -> Report {
    let tags = observation
        .tags
        .iter()
        .map(|tag| {
            let d = &tag.detection;
            // A layout tag has its own size; any other tag has --tag-size.
            let (size_m, pose) = match (&args.layout, layout.placement(d.id)) {
                (Some(_), Some(placement)) => (placement.size_m, tag.pose),
                _ => (
                    args.tag_size,
                    estimate_tag_pose(
                        camera,
                        &d.corners_px,
                        args.tag_size,
                        None,
                        &PoseConfig::default(),
                    )
                    .ok(),
                ),
            };
            TagReport {
                id: d.id,
                hamming: d.hamming,
                decision_margin: d.decision_margin,
                corners_px: d.corners_px,
                centre_px: d.centre_px,
                size_m,
                pose: pose.as_ref().map(pose_report),
            }
        })
        .collect();
    let target = match &args.layout {
        Some(_) => observation.target.as_ref().map(|t| {
            let (translation_m, quaternion_xyzw, distance_m) = parts(&t.camera_from_target);
            TargetReport {
                translation_m,
                quaternion_xyzw,
                distance_m,
                reprojection_error_px: t.reprojection_error_px,
                max_corner_error_px: t.max_corner_error_px,
                tag_ids: t.tag_ids.clone(),
                ambiguous: t.ambiguous,
            }
        }),
        None => None,
    };
    Report {
        image: args.image.display().to_string(),
        width_px: image.width(),
        height_px: image.height(),
        tags,
        target,
    }
}

fn print_text(report: &Report) {
    println!(
        "{}: {}x{} px, {} tag(s) of tag36h11",
        report.image,
        report.width_px,
        report.height_px,
        report.tags.len()
    );
    for tag in &report.tags {
        println!(
            "tag {:>3}  hamming {}  margin {:6.1}  centre ({:7.2}, {:7.2}) px",
            tag.id, tag.hamming, tag.decision_margin, tag.centre_px[0], tag.centre_px[1]
        );
        let corners: Vec<String> = tag
            .corners_px
            .iter()
            .map(|c| format!("({:.2}, {:.2})", c[0], c[1]))
            .collect();
        println!("         corners TL TR BR BL: {}", corners.join(" "));
        match &tag.pose {
            Some(p) => {
                println!(
                    "         camera_from_tag ({:.3} m): t = [{:.4}, {:.4}, {:.4}] m  q_xyzw = [{:.4}, {:.4}, {:.4}, {:.4}]",
                    tag.size_m,
                    p.translation_m[0],
                    p.translation_m[1],
                    p.translation_m[2],
                    p.quaternion_xyzw[0],
                    p.quaternion_xyzw[1],
                    p.quaternion_xyzw[2],
                    p.quaternion_xyzw[3]
                );
                let alt = p.alternative.as_ref().map_or(String::from("none"), |a| {
                    format!("{:.3} px", a.reprojection_error_px)
                });
                println!(
                    "         distance {:.3} m  reprojection {:.3} px  alternative {}{}",
                    p.distance_m,
                    p.reprojection_error_px,
                    alt,
                    if p.ambiguous { "  AMBIGUOUS" } else { "" }
                );
            }
            None => println!("         no pose fits"),
        }
    }
    if let Some(t) = &report.target {
        println!(
            "target: t = [{:.4}, {:.4}, {:.4}] m  q_xyzw = [{:.4}, {:.4}, {:.4}, {:.4}]  from tags {:?}  reprojection {:.3} px (max {:.3}){}",
            t.translation_m[0],
            t.translation_m[1],
            t.translation_m[2],
            t.quaternion_xyzw[0],
            t.quaternion_xyzw[1],
            t.quaternion_xyzw[2],
            t.quaternion_xyzw[3],
            t.tag_ids,
            t.reprojection_error_px,
            t.max_corner_error_px,
            if t.ambiguous { "  AMBIGUOUS" } else { "" }
        );
    }
}
