//! Marker detection from rendered intensity images: the real detector in the loop.
//!
//! Each frame, [`RenderedDetector`] makes the camera's 8-bit intensity image: every surface
//! the depth renderer sees other than the target (floor, pedestal, people, the arm) in one
//! grey, nothing-in-view in the background grey, and the target cube with its real
//! AprilTag 36h11 pattern on each face (`sightline_fiducial::draw_target`), hidden wherever
//! the depth of the rest of the scene is nearer, lit, blurred, smeared over the exposure by
//! the target's and the camera's motion, with sensor noise drawn from the test's seeded
//! stream. Then `sightline_fiducial::TargetDetector` reads it: AprilTag's quad search and
//! decoding, sub-pixel corners, per-tag pose with the planar ambiguity resolved, and the
//! fusion of every tag read into one target pose.
//!
//! Nothing is decided from geometry: the target is found exactly when the detector reads a
//! tag, so a miss is a real one (too far for the cells to resolve, too oblique, blurred by
//! motion, hidden, out of the image) and [`Miss::NotDetected`] does not say which.
//!
//! The AprilTag C detector may not move between threads, while simulations and cameras do;
//! so a detector is kept per thread (built on first use, for each configuration) and the
//! [`RenderedDetector`] itself holds only plain data.

use std::time::Instant;

use nalgebra::{Isometry3, Translation3, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use sightline_fiducial::{
    CameraIntrinsics, Exposure, FiducialError, GrayImage, Occluders, TargetDetector,
    TargetDetectorConfig, TargetLayout, TargetObservation, draw_target,
};

use crate::detect::{Detection, DetectorInput, FACE_NORMALS, MarkerDetector, Miss, SeenTag};
use crate::render::{DepthSensor, Intrinsics, Renderer, SceneView};
use crate::scenario::RenderedDetectionSpec;
use crate::shapes::Body;

/// Why a rendered detector cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum RenderedError {
    #[error("rendered detection: {0}")]
    Fiducial(#[from] FiducialError),
    #[error("rendered detection: {0}")]
    Invalid(String),
}

/// Wall-clock time of the last frame (µs): making the image, and reading it (AprilTag,
/// corner refinement, pose, fusion: what an edge camera runs on a real image).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RenderedTimings {
    pub image_us: f64,
    pub detector_us: f64,
}

/// A camera's rendered detector. One per camera; it remembers the last camera pose (for
/// motion blur) and the last pose found (the prior for the planar ambiguity).
#[derive(Debug)]
pub struct RenderedDetector {
    spec: RenderedDetectionSpec,
    layout: TargetLayout,
    /// The cube face (0–5, [`FACE_NORMALS`]' order) of each layout tag id, when it sits on
    /// one.
    tag_faces: Vec<(u32, Option<u8>)>,
    image: Option<GrayImage>,
    /// Renders the occluders' depth when the caller gives none.
    renderer: Option<Renderer>,
    bodies: Vec<Body>,
    last_camera: Option<(f64, Isometry3<f64>)>,
    last_found: Option<(f64, Isometry3<f64>)>,
    last_error: Option<String>,
    timings: RenderedTimings,
}

/// The fiducial crate's intrinsics for the renderer's.
pub fn fiducial_intrinsics(k: &Intrinsics) -> Result<CameraIntrinsics, FiducialError> {
    CameraIntrinsics::new(k.fx, k.fy, k.cx, k.cy, k.width, k.height)
}

fn finite_pose(pose: &Isometry3<f64>) -> bool {
    pose.translation
        .vector
        .iter()
        .chain(pose.rotation.coords.iter())
        .all(|v| v.is_finite())
}

impl RenderedDetector {
    /// A detector for a target cube of edge `edge_m` (the default layout's size), as the
    /// scenario file's `[detection.rendered]` says. Checks every setting and builds this
    /// thread's AprilTag detector once, so that a bad setting is an error here.
    pub fn new(spec: &RenderedDetectionSpec, edge_m: f64) -> Result<Self, RenderedError> {
        spec.validate(edge_m)
            .map_err(|e| RenderedError::Invalid(e.to_string()))?;
        let layout = spec.layout(edge_m)?;
        let mut tag_faces = Vec::with_capacity(layout.tags.len());
        for tag in &layout.tags {
            let normal = tag.target_from_tag()?.rotation * Vector3::z();
            let face = FACE_NORMALS
                .iter()
                .position(|n| normal.dot(&Vector3::from(*n)) > 0.99)
                .map(|i| i as u8);
            tag_faces.push((tag.id, face));
        }
        // Any camera will do to check the detector's configuration.
        let probe = TargetDetectorConfig {
            camera: CameraIntrinsics::new(100.0, 100.0, 31.5, 23.5, 64, 48)?,
            layout: layout.clone(),
            detector: spec.detector.clone(),
            pose: spec.pose.clone(),
        };
        TargetDetector::with_thread_local(&probe, |_| ())?;
        Ok(Self {
            spec: spec.clone(),
            layout,
            tag_faces,
            image: None,
            renderer: None,
            bodies: Vec::new(),
            last_camera: None,
            last_found: None,
            last_error: None,
            timings: RenderedTimings::default(),
        })
    }

    pub fn layout(&self) -> &TargetLayout {
        &self.layout
    }

    /// The last intensity image made (for tests and for looking at).
    pub fn image(&self) -> Option<&GrayImage> {
        self.image.as_ref()
    }

    /// Why the last frame was [`Miss::BadInput`], if it was.
    pub fn last_error(&self) -> Option<&str> {
        self.last_error.as_deref()
    }

    pub fn timings(&self) -> RenderedTimings {
        self.timings
    }

    /// Forgets the last camera pose and the last pose found (a new test).
    pub fn reset(&mut self) {
        self.last_camera = None;
        self.last_found = None;
        self.last_error = None;
    }

    /// The occluders' depth for this frame: the caller's, or rendered here with
    /// `renderer` (made for the camera when missing or of another size).
    fn occluder_depth<'s>(
        renderer: &'s mut Option<Renderer>,
        bodies: &'s mut Vec<Body>,
        input: &DetectorInput<'s>,
    ) -> &'s [f32] {
        if let Some(depth) = input.occluder_depth_m {
            return depth;
        }
        let k = input.camera.intrinsics;
        let fits = renderer
            .as_ref()
            .is_some_and(|r| r.sensor().intrinsics == k);
        if !fits {
            *renderer = Some(Renderer::new(DepthSensor {
                intrinsics: k,
                min_range_m: 0.0,
                max_range_m: input.camera.max_range_m.max(1.0),
                depth_scale_m: 0.001,
                noise_a_m: 0.0,
                noise_b_per_m: 0.0,
                min_incidence_cos: 0.0,
            }));
        }
        bodies.clear();
        bodies.extend(
            input
                .world
                .statics
                .iter()
                .copied()
                .chain(input.world.obstacles.iter().map(|o| o.body)),
        );
        let scene = SceneView {
            floor_z_m: Some(input.world.floor_z_m),
            bodies: &bodies[..],
            capsules: input.arm_capsules,
        };
        let Some(renderer) = renderer.as_mut() else {
            return &[];
        };
        renderer.render_with_overlay::<ChaCha8Rng>(
            &input.camera.world_from_camera,
            &scene,
            &[],
            None,
        );
        renderer.depth_under_overlay_m().unwrap_or(&[])
    }

    /// The target's pose at the exposure's start, in the camera then: the target moved by
    /// its velocity, the camera along the path from its last pose to this one.
    fn exposure(&self, input: &DetectorInput<'_>, time_s: f64) -> Exposure {
        let world_from_camera = input.camera.world_from_camera;
        let target = &input.world.target;
        let world_from_target = target.world_from_target();
        let now = world_from_camera.inverse() * world_from_target;
        let e = self.spec.exposure_s;
        if e <= 0.0 {
            return Exposure::still(now);
        }
        let velocity = target.velocity_m_per_s;
        let target_start = Isometry3::from_parts(
            Translation3::from(target.position_in_world.coords - velocity * e),
            world_from_target.rotation,
        );
        let camera_start = match self.last_camera {
            Some((t, last)) if time_s - t > e && time_s - t <= 0.25 => {
                last.lerp_slerp(&world_from_camera, 1.0 - e / (time_s - t))
            }
            _ => world_from_camera,
        };
        let start = camera_start.inverse() * target_start;
        let moved = (start.translation.vector - now.translation.vector).norm() > 1e-9
            || start.rotation.angle_to(&now.rotation) > 1e-9;
        if !(moved && finite_pose(&start)) {
            return Exposure::still(now);
        }
        Exposure {
            camera_from_target: start,
            camera_from_target_at_end: Some(now),
        }
    }

    fn fail(&mut self, reason: String) -> Detection {
        self.last_error = Some(reason);
        Detection::missed(Miss::BadInput)
    }

    fn detect_frame<R: Rng>(&mut self, input: &DetectorInput<'_>, noise: &mut R) -> Detection {
        let started = Instant::now();
        self.last_error = None;
        let time_s = input.world.time_s;
        let world_from_camera = input.camera.world_from_camera;
        let target_position = input.world.target.position_in_world;
        if !(finite_pose(&world_from_camera)
            && target_position.coords.iter().all(|v| v.is_finite())
            && input
                .world
                .target
                .velocity_m_per_s
                .iter()
                .all(|v| v.is_finite())
            && time_s.is_finite())
        {
            return self.fail("the camera or target pose is not finite".to_owned());
        }
        let camera = match fiducial_intrinsics(&input.camera.intrinsics) {
            Ok(camera) => camera,
            Err(e) => return self.fail(e.to_string()),
        };
        let exposure = self.exposure(input, time_s);
        let (width, height) = (camera.width_px, camera.height_px);
        let mut image = match self.image.take() {
            Some(image) if image.width() == width && image.height() == height => image,
            _ => match GrayImage::filled(width, height, 0) {
                Ok(image) => image,
                Err(e) => return self.fail(e.to_string()),
            },
        };
        let background = self.spec.image.background_level;
        let surface = self.spec.surface_level;
        let mut options = self.spec.image.clone();
        options.seed = noise.random();
        let drawn = {
            let depth = Self::occluder_depth(&mut self.renderer, &mut self.bodies, input);
            if depth.len() != image.pixels().len() {
                Err(format!(
                    "occluder depth has {} pixels, the image {}",
                    depth.len(),
                    image.pixels().len()
                ))
            } else {
                for (pixel, z) in image.pixels_mut().iter_mut().zip(depth) {
                    *pixel = if z.is_finite() && *z > 0.0 {
                        surface
                    } else {
                        background
                    };
                }
                draw_target(
                    &mut image,
                    &camera,
                    &self.layout,
                    &exposure,
                    &options,
                    Some(&Occluders { depth_m: depth }),
                )
                .map_err(|e| e.to_string())
            }
        };
        self.image = Some(image);
        if let Err(reason) = drawn {
            return self.fail(reason);
        }
        let drawn_at = Instant::now();
        let prior = match self.last_found {
            Some((t, world_from_target))
                if self.spec.prior_max_age_s > 0.0
                    && time_s >= t
                    && time_s - t <= self.spec.prior_max_age_s =>
            {
                Some(world_from_camera.inverse() * world_from_target)
            }
            _ => None,
        };
        let config = TargetDetectorConfig {
            camera,
            layout: self.layout.clone(),
            detector: self.spec.detector.clone(),
            pose: self.spec.pose.clone(),
        };
        let Some(image) = self.image.as_ref() else {
            return self.fail("no image".to_owned());
        };
        let observed =
            TargetDetector::with_thread_local(&config, |d| d.detect(image, prior.as_ref()));
        self.timings = RenderedTimings {
            image_us: (drawn_at - started).as_secs_f64() * 1e6,
            detector_us: drawn_at.elapsed().as_secs_f64() * 1e6,
        };
        self.last_camera = Some((time_s, world_from_camera));
        let observation = match observed {
            Ok(Ok(observation)) => observation,
            Ok(Err(e)) | Err(e) => return self.fail(e.to_string()),
        };
        let detection = self.detection(&observation);
        if detection.target_found {
            self.last_found = Some((time_s, world_from_camera * detection.camera_from_target));
        }
        detection
    }

    /// The simulator's detection from what the detector read.
    fn detection(&self, observation: &TargetObservation) -> Detection {
        let Some(target) = &observation.target else {
            return Detection::missed(Miss::NotDetected);
        };
        if !finite_pose(&target.camera_from_target) {
            return Detection::missed(Miss::NotDetected);
        }
        let mut faces_seen = 0u8;
        let mut tags = Vec::with_capacity(target.tag_ids.len());
        for id in &target.tag_ids {
            if let Some((_, Some(face))) = self.tag_faces.iter().find(|(tag, _)| tag == id) {
                faces_seen |= 1 << face;
            }
            if let Some(seen) = observation.tags.iter().find(|t| t.detection.id == *id) {
                tags.push(SeenTag {
                    id: *id,
                    corners_px: seen.detection.corners_px,
                    camera_from_tag: seen.pose.as_ref().map(|p| p.camera_from_tag),
                    reprojection_error_px: seen
                        .pose
                        .as_ref()
                        .map_or(target.reprojection_error_px, |p| p.reprojection_error_px),
                });
            }
        }
        Detection {
            target_found: true,
            camera_from_target: target.camera_from_target,
            faces_seen,
            miss: None,
            tags,
            reprojection_error_px: Some(target.reprojection_error_px),
        }
    }
}

impl MarkerDetector for RenderedDetector {
    fn detect<R: Rng>(&mut self, input: &DetectorInput<'_>, noise: &mut R) -> Detection {
        self.detect_frame(input, noise)
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::{Point3, Vector3};
    use rand::SeedableRng;

    use super::*;
    use crate::detect::CameraView;
    use crate::render::{intrinsics_from_fov, look_at};
    use crate::scenario::{Case, ScenarioFile};
    use crate::shapes::Shape;
    use crate::world::World;

    /// A still target at the paper's start, no obstacles, a camera at `eye`.
    fn scene(eye: Point3<f64>, width: u32, height: u32) -> (ScenarioFile, World, CameraView) {
        let file = ScenarioFile::paper();
        let mut world = World::new(&file, Case::Scenario2Stop, 0, &eye);
        world.clear_obstacles();
        let camera = CameraView {
            world_from_camera: look_at(&eye, &world.target.position_in_world),
            intrinsics: intrinsics_from_fov(width, height, 70.0, 55.0),
            min_range_m: 0.25,
            max_range_m: 6.0,
        };
        (file, world, camera)
    }

    fn detect(
        detector: &mut RenderedDetector,
        world: &World,
        camera: CameraView,
        seed: u64,
    ) -> Detection {
        let input = DetectorInput {
            camera,
            world,
            arm_capsules: &[],
            occluder_depth_m: None,
        };
        detector.detect(&input, &mut ChaCha8Rng::seed_from_u64(seed))
    }

    fn position_error_m(detection: &Detection, world: &World, camera: &CameraView) -> f64 {
        let truth = camera.world_from_camera.inverse() * world.target.position_in_world;
        (detection.camera_from_target.translation.vector - truth.coords).norm()
    }

    #[test]
    fn a_target_in_clear_view_is_found_within_one_percent_of_its_distance() {
        for (eye, width, height) in [
            (Point3::new(-1.0, 1.1, 1.5), 640, 480),
            (Point3::new(-1.0, 1.5, 1.5), 320, 240),
            // Oblique: 45° up and to the side, two faces in view.
            (Point3::new(-1.4, 1.7, 1.9), 640, 480),
        ] {
            let (file, world, camera) = scene(eye, width, height);
            let mut detector =
                RenderedDetector::new(&file.detection.rendered, world.target.edge_m).unwrap();
            let d = detect(&mut detector, &world, camera, 1);
            let distance = (world.target.position_in_world - eye).norm();
            assert!(d.target_found, "{eye} {width}x{height}: {:?}", d.miss);
            let error = position_error_m(&d, &world, &camera);
            assert!(error < 0.01 * distance, "{eye}: {error} m at {distance} m");
            assert!(d.reprojection_error_px.is_some_and(|e| e < 1.0), "{d:?}");
            assert!(!d.tags.is_empty() && d.faces_seen != 0);
            // Every tag read is on a face turned towards the camera.
            let camera_from_world = camera.world_from_camera.inverse();
            for face in d.face_ids() {
                let n = camera_from_world.rotation * Vector3::from(FACE_NORMALS[face as usize]);
                let to_face = camera_from_world
                    * (world.target.position_in_world
                        + Vector3::from(FACE_NORMALS[face as usize]) * 0.04);
                assert!(n.dot(&to_face.coords) < 0.0, "face {face} faces away");
            }
        }
    }

    #[test]
    fn the_straight_on_view_reads_the_face_towards_the_camera() {
        let (file, world, camera) = scene(Point3::new(-1.0, 1.1, 1.5), 640, 480);
        let mut detector =
            RenderedDetector::new(&file.detection.rendered, world.target.edge_m).unwrap();
        let d = detect(&mut detector, &world, camera, 2);
        // Looking along +y: the −y face (id 3).
        assert_eq!(d.faces_seen, 1 << 3, "{d:?}");
        assert_eq!(d.tags.len(), 1);
        assert_eq!(d.tags[0].id, 3);
    }

    #[test]
    fn an_obstacle_in_the_line_of_sight_hides_the_target() {
        let (file, mut world, camera) = scene(Point3::new(-1.0, 1.1, 1.5), 640, 480);
        world.add_linear_obstacle(
            Body {
                shape: Shape::Capsule {
                    radius_m: 0.15,
                    half_length_m: 0.7,
                },
                world_from_body: Isometry3::translation(-1.0, 1.6, 0.9),
            },
            Vector3::zeros(),
        );
        let mut detector =
            RenderedDetector::new(&file.detection.rendered, world.target.edge_m).unwrap();
        let d = detect(&mut detector, &world, camera, 3);
        assert!(!d.target_found);
        assert_eq!(d.miss, Some(Miss::NotDetected));
        // The person is in the image: their grey is drawn where the target would be.
        let image = detector.image().unwrap();
        let (u, v) = camera
            .intrinsics
            .project(&(camera.world_from_camera.inverse() * world.target.position_in_world))
            .unwrap();
        let level = image.get(u.round() as u32, v.round() as u32).unwrap();
        assert!(
            (i32::from(level) - 90).abs() < 12,
            "level {level} at the target"
        );
    }

    #[test]
    fn an_arm_link_across_the_view_hides_the_target() {
        let (file, world, camera) = scene(Point3::new(-1.0, 1.1, 1.5), 640, 480);
        let mut detector =
            RenderedDetector::new(&file.detection.rendered, world.target.edge_m).unwrap();
        let link = sightline_robot::Capsule {
            a: Point3::new(-1.5, 1.6, 1.5),
            b: Point3::new(-0.5, 1.6, 1.5),
            radius_m: 0.06,
        };
        let input = DetectorInput {
            camera,
            world: &world,
            arm_capsules: &[link],
            occluder_depth_m: None,
        };
        let d = detector.detect(&input, &mut ChaCha8Rng::seed_from_u64(4));
        assert_eq!(d.miss, Some(Miss::NotDetected));
    }

    #[test]
    fn too_far_or_too_oblique_is_not_found() {
        // 5 m away at 320x240: the 0.064 m tag spans under 3 px, a cell 0.4 px.
        let target = Point3::new(-1.0, 2.1, 1.5);
        let (file, world, camera) = scene(target - Vector3::y() * 5.0, 320, 240);
        let mut detector =
            RenderedDetector::new(&file.detection.rendered, world.target.edge_m).unwrap();
        let d = detect(&mut detector, &world, camera, 5);
        assert_eq!(d.miss, Some(Miss::NotDetected), "5 m: {d:?}");
        // A cube always turns some face within 55° to the camera, so for the angle: a
        // layout (from configuration) with the −y face's tag only, seen 1 m away at 30°
        // (found) and at 80° off its normal (not found).
        let mut spec = file.detection.rendered.clone();
        let cube = TargetLayout::cube(0.08, 0.064, [0, 1, 2, 3, 4, 5]).unwrap();
        spec.layout = Some(TargetLayout {
            family: cube.family,
            tags: vec![cube.tags[3].clone()],
        });
        let mut detector = RenderedDetector::new(&spec, 0.08).unwrap();
        for (angle_deg, found) in [(30.0f64, true), (80.0, false)] {
            let a = angle_deg.to_radians();
            let eye = target + Vector3::new(a.sin(), -a.cos(), 0.0);
            let (_, world, camera) = scene(eye, 640, 480);
            detector.reset();
            let d = detect(&mut detector, &world, camera, 6);
            assert_eq!(d.target_found, found, "{angle_deg}°: {d:?}");
            if found {
                assert_eq!(d.faces_seen, 1 << 3);
                assert!(position_error_m(&d, &world, &camera) < 0.01);
            }
        }
    }

    #[test]
    fn the_same_seed_gives_the_same_detection_and_bad_input_is_an_error_value() {
        let (file, world, camera) = scene(Point3::new(-1.2, 1.3, 1.7), 320, 240);
        let mut a = RenderedDetector::new(&file.detection.rendered, world.target.edge_m).unwrap();
        let mut b = RenderedDetector::new(&file.detection.rendered, world.target.edge_m).unwrap();
        let da = detect(&mut a, &world, camera, 11);
        let db = detect(&mut b, &world, camera, 11);
        assert_eq!(da, db);
        assert_eq!(a.image(), b.image());
        let dc = detect(&mut b, &world, camera, 12);
        assert_ne!(a.image(), b.image());
        assert_eq!(da.target_found, dc.target_found);
        let nan = CameraView {
            world_from_camera: Isometry3::translation(f64::NAN, 0.0, 0.0),
            ..camera
        };
        let d = detect(&mut a, &world, nan, 1);
        assert_eq!(d.miss, Some(Miss::BadInput));
        assert!(a.last_error().is_some());
        // Bad settings are errors when the detector is built.
        let mut spec = file.detection.rendered.clone();
        spec.image.blur_sigma_px = f64::NAN;
        assert!(RenderedDetector::new(&spec, 0.08).is_err());
        let mut spec = file.detection.rendered.clone();
        spec.exposure_s = -1.0;
        assert!(RenderedDetector::new(&spec, 0.08).is_err());
    }
}
