//! Marker detection for the lock-step loop: the [`MarkerDetector`] seam, and detection
//! decided from geometry ([`GeometricDetector`]).
//!
//! The geometric detector finds the target when its centre is in the field of view and
//! within range, some face's marker faces the camera within a set angle, and the line of
//! sight to that face is not blocked by the arm, an obstacle or a static solid. The reported
//! pose carries configurable noise. The detector that reads rendered intensity images is
//! [`crate::rendered::RenderedDetector`]; [`DetectionMode`] chooses between them.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use sightline_robot::Capsule;

use crate::render::{DepthSensor, Intrinsics};
use crate::scenario::DetectionSpec;
use crate::shapes::LocalPrimitive;
use crate::world::World;

/// Why the target was not detected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Miss {
    /// Behind the camera or outside the image.
    OutOfView,
    /// Nearer than the minimum or farther than the maximum range.
    OutOfRange,
    /// No face's marker is turned towards the camera within the set angle.
    NotFacing,
    /// Every readable face is hidden behind the arm, an obstacle or a static solid.
    Occluded,
    /// The camera's frame was lost (dropout).
    NoFrame,
    /// The image-based detector read no tag of the target in the image (whatever the
    /// reason: too far, too oblique, blurred, hidden, out of view).
    NotDetected,
    /// The image-based detector could not run on this frame's input (a pose that is not
    /// finite); [`crate::rendered::RenderedDetector::last_error`] says what.
    BadInput,
}

/// Which detector the lock-step loop and the simulated edge camera use.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DetectionMode {
    /// Decided from geometry, with pose noise ([`GeometricDetector`]): fast.
    #[default]
    Geometric,
    /// The real AprilTag detector on a rendered intensity image
    /// ([`crate::rendered::RenderedDetector`]).
    Rendered,
}

impl DetectionMode {
    pub fn name(self) -> &'static str {
        match self {
            DetectionMode::Geometric => "geometric",
            DetectionMode::Rendered => "rendered",
        }
    }
}

impl std::fmt::Display for DetectionMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for DetectionMode {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        match text.trim().to_ascii_lowercase().as_str() {
            "geometric" => Ok(DetectionMode::Geometric),
            "rendered" => Ok(DetectionMode::Rendered),
            other => Err(format!(
                "unknown detection mode {other:?} (expected geometric or rendered)"
            )),
        }
    }
}

/// One tag an image-based detector read.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SeenTag {
    pub id: u32,
    /// The black border's corners in pixels: top-left, top-right, bottom-right, bottom-left
    /// of the upright tag (`sightline_fiducial::TagDetection::corners_px`).
    pub corners_px: [[f64; 2]; 4],
    /// The tag's own pose (x right, y up as printed, z out of the face), when it fits.
    pub camera_from_tag: Option<Isometry3<f64>>,
    /// RMS corner reprojection error of the tag's own pose, or of the fused target pose
    /// when the tag's own does not fit (pixels).
    pub reprojection_error_px: f64,
}

/// One camera's detection result, as the wire's `MarkerDetections` carries it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    pub target_found: bool,
    /// The measured pose (noise included); meaningful only when `target_found`.
    pub camera_from_target: Isometry3<f64>,
    /// Bit i set when face i's marker was read (faces +x, −x, +y, −y, +z, −z).
    pub faces_seen: u8,
    pub miss: Option<Miss>,
    /// The tags an image-based detector read (empty for the geometric detector).
    #[serde(default)]
    pub tags: Vec<SeenTag>,
    /// RMS reprojection error of the fused target pose over every corner used (pixels);
    /// `None` for the geometric detector.
    #[serde(default)]
    pub reprojection_error_px: Option<f64>,
}

impl Detection {
    pub fn missed(miss: Miss) -> Self {
        Detection {
            target_found: false,
            camera_from_target: Isometry3::identity(),
            faces_seen: 0,
            miss: Some(miss),
            tags: Vec::new(),
            reprojection_error_px: None,
        }
    }

    /// The detected face ids (the marker ids), in face order.
    pub fn face_ids(&self) -> impl Iterator<Item = u32> + '_ {
        (0..6u32).filter(move |i| self.faces_seen & (1 << i) != 0)
    }
}

/// A camera's view for detection: where it is and what it can resolve.
#[derive(Debug, Clone, Copy)]
pub struct CameraView {
    pub world_from_camera: Isometry3<f64>,
    pub intrinsics: Intrinsics,
    pub min_range_m: f64,
    pub max_range_m: f64,
}

impl CameraView {
    /// The view of a camera with `sensor`'s intrinsics and range at `world_from_camera`.
    pub fn of(sensor: &DepthSensor, world_from_camera: Isometry3<f64>) -> Self {
        CameraView {
            world_from_camera,
            intrinsics: sensor.intrinsics,
            min_range_m: sensor.min_range_m,
            max_range_m: sensor.max_range_m,
        }
    }
}

/// Everything a detector may look at.
#[derive(Debug, Clone, Copy)]
pub struct DetectorInput<'a> {
    pub camera: CameraView,
    pub world: &'a World,
    /// The arm's collision capsules in the world frame.
    pub arm_capsules: &'a [Capsule],
    /// The depth renderer's z-buffer of everything but the target, for this camera and
    /// pose (`Renderer::depth_under_overlay_m`): what can hide the target. `None`: an
    /// image-based detector renders it itself.
    pub occluder_depth_m: Option<&'a [f32]>,
}

/// The seam for marker detection in the lock-step loop.
pub trait MarkerDetector {
    fn detect<R: Rng>(&mut self, input: &DetectorInput<'_>, noise: &mut R) -> Detection;
}

/// Outward unit normals of the target's faces, in face-id order.
pub const FACE_NORMALS: [[f64; 3]; 6] = [
    [1.0, 0.0, 0.0],
    [-1.0, 0.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, 0.0, 1.0],
    [0.0, 0.0, -1.0],
];

/// Ground-truth visibility: the faces whose markers can be read, or why none can.
pub fn target_visibility(spec: &DetectionSpec, input: &DetectorInput<'_>) -> Result<u8, Miss> {
    let camera = &input.camera;
    let camera_from_world = camera.world_from_camera.inverse();
    let target = &input.world.target;
    let centre_in_camera = camera_from_world * target.position_in_world;
    if centre_in_camera.z <= 0.0 {
        return Err(Miss::OutOfView);
    }
    let k = camera.intrinsics;
    let Some((u, v)) = k.project(&centre_in_camera) else {
        return Err(Miss::OutOfView);
    };
    let m = spec.image_margin_px;
    if !(u >= m
        && u <= f64::from(k.width) - 1.0 - m
        && v >= m
        && v <= f64::from(k.height) - 1.0 - m)
    {
        return Err(Miss::OutOfView);
    }
    let distance = centre_in_camera.coords.norm();
    if distance < camera.min_range_m || distance > camera.max_range_m {
        return Err(Miss::OutOfRange);
    }
    let eye = Point3::from(camera.world_from_camera.translation.vector);
    let world_from_target = target.world_from_target();
    let cos_max = spec.max_face_angle_deg.to_radians().cos();
    let half = 0.5 * target.edge_m;
    let mut facing = 0u8;
    let mut face_centres = [Vector3::zeros(); 6];
    for (i, n) in FACE_NORMALS.iter().enumerate() {
        let normal = world_from_target.rotation * Vector3::from(*n);
        let centre = target.position_in_world + normal * half;
        let to_eye = eye - centre;
        let norm = to_eye.norm();
        if norm > 0.0 && normal.dot(&to_eye) / norm >= cos_max {
            facing |= 1 << i;
            face_centres[i] = (camera_from_world * centre).coords;
        }
    }
    if facing == 0 {
        return Err(Miss::NotFacing);
    }
    let mut occluders: Vec<LocalPrimitive> = Vec::with_capacity(
        input.world.statics.len() + input.world.obstacles.len() + input.arm_capsules.len() + 1,
    );
    occluders.push(LocalPrimitive::floor(
        input.world.floor_z_m,
        &camera_from_world,
    ));
    occluders.extend(
        input
            .world
            .statics
            .iter()
            .chain(input.world.obstacles.iter().map(|o| &o.body))
            .map(|b| LocalPrimitive::from_body(b, &camera_from_world)),
    );
    occluders.extend(
        input
            .arm_capsules
            .iter()
            .map(|c| LocalPrimitive::from_capsule(c, &camera_from_world)),
    );
    let mut seen = 0u8;
    for (i, d) in face_centres.iter().enumerate() {
        if facing & (1 << i) == 0 {
            continue;
        }
        // The face centre is at t = 1 along d; a hit before it (less a hair) blocks.
        let blocked = occluders
            .iter()
            .any(|p| p.intersect(d).is_some_and(|hit| hit.t < 1.0 - 1e-6));
        if !blocked {
            seen |= 1 << i;
        }
    }
    if seen == 0 {
        Err(Miss::Occluded)
    } else {
        Ok(seen)
    }
}

/// Detection from geometry with Gaussian pose noise.
#[derive(Debug, Clone)]
pub struct GeometricDetector {
    pub spec: DetectionSpec,
}

impl GeometricDetector {
    pub fn new(spec: DetectionSpec) -> Self {
        GeometricDetector { spec }
    }
}

impl MarkerDetector for GeometricDetector {
    fn detect<R: Rng>(&mut self, input: &DetectorInput<'_>, noise: &mut R) -> Detection {
        match target_visibility(&self.spec, input) {
            Err(miss) => Detection::missed(miss),
            Ok(faces_seen) => {
                let truth = input.camera.world_from_camera.inverse()
                    * input.world.target.world_from_target();
                let mut gaussian3 = |sigma: f64| {
                    let x: f64 = noise.sample(StandardNormal);
                    let y: f64 = noise.sample(StandardNormal);
                    let z: f64 = noise.sample(StandardNormal);
                    Vector3::new(x, y, z) * sigma
                };
                let dp = gaussian3(self.spec.position_noise_m);
                let dr = gaussian3(self.spec.rotation_noise_rad);
                // Position noise on the centre, rotation noise about the centre.
                let camera_from_target = Isometry3::from_parts(
                    Translation3::from(truth.translation.vector + dp),
                    truth.rotation * UnitQuaternion::from_scaled_axis(dr),
                );
                Detection {
                    target_found: true,
                    camera_from_target,
                    faces_seen,
                    miss: None,
                    tags: Vec::new(),
                    reprojection_error_px: None,
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::Point3;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::render::look_at;
    use crate::scenario::{Case, ScenarioFile};
    use crate::shapes::{Body, Shape};

    fn setup() -> (ScenarioFile, World, CameraView) {
        let file = ScenarioFile::paper();
        let mut world = World::new(&file, Case::Scenario2Stop, 0, &Point3::new(-1.0, 1.1, 1.5));
        world.clear_obstacles();
        let camera = CameraView {
            world_from_camera: look_at(
                &Point3::new(-1.0, 1.1, 1.5),
                &world.target.position_in_world,
            ),
            intrinsics: crate::render::intrinsics_from_fov(640, 480, 70.0, 55.0),
            min_range_m: 0.25,
            max_range_m: 6.0,
        };
        (file, world, camera)
    }

    fn visibility(
        file: &ScenarioFile,
        world: &World,
        camera: CameraView,
        arm: &[Capsule],
    ) -> Result<u8, Miss> {
        target_visibility(
            &file.detection,
            &DetectorInput {
                camera,
                world,
                arm_capsules: arm,
                occluder_depth_m: None,
            },
        )
    }

    #[test]
    fn a_clear_view_sees_the_facing_face_only() {
        let (file, world, camera) = setup();
        // Looking along +y: only the −y face (id 3) faces the camera within 60°.
        assert_eq!(visibility(&file, &world, camera, &[]), Ok(1 << 3));
    }

    #[test]
    fn fov_range_and_occlusion_each_hide_the_target() {
        let (file, mut world, camera) = setup();
        // Looking away.
        let away = CameraView {
            world_from_camera: look_at(&Point3::new(-1.0, 1.1, 1.5), &Point3::new(-1.0, 0.0, 1.5)),
            ..camera
        };
        assert_eq!(visibility(&file, &world, away, &[]), Err(Miss::OutOfView));
        // Too close.
        let close = CameraView {
            world_from_camera: look_at(
                &Point3::new(-1.0, 1.9, 1.5),
                &world.target.position_in_world,
            ),
            ..camera
        };
        assert_eq!(visibility(&file, &world, close, &[]), Err(Miss::OutOfRange));
        // An arm link across the line of sight.
        let link = Capsule {
            a: Point3::new(-1.5, 1.6, 1.5),
            b: Point3::new(-0.5, 1.6, 1.5),
            radius_m: 0.06,
        };
        assert_eq!(
            visibility(&file, &world, camera, &[link]),
            Err(Miss::Occluded)
        );
        // An obstacle in the way.
        world.add_linear_obstacle(
            Body {
                shape: Shape::Sphere { radius_m: 0.1 },
                world_from_body: Isometry3::translation(-1.0, 1.5, 1.5),
            },
            Vector3::zeros(),
        );
        assert_eq!(visibility(&file, &world, camera, &[]), Err(Miss::Occluded));
        // A capsule around the camera itself does not hide anything.
        world.clear_obstacles();
        let housing = Capsule {
            a: Point3::new(-1.0, 1.05, 1.5),
            b: Point3::new(-1.0, 1.1, 1.5),
            radius_m: 0.04,
        };
        assert_eq!(visibility(&file, &world, camera, &[housing]), Ok(1 << 3));
    }

    #[test]
    fn an_oblique_view_reads_two_faces_and_a_far_side_view_none_past_the_limit() {
        let (mut file, world, camera) = setup();
        // From 45° up and to the side, the −y and +z faces both face within 60°.
        let eye = world.target.position_in_world
            + Vector3::new(0.0, -1.0, 1.0) * std::f64::consts::FRAC_1_SQRT_2;
        let oblique = CameraView {
            world_from_camera: look_at(&eye, &world.target.position_in_world),
            ..camera
        };
        assert_eq!(
            visibility(&file, &world, oblique, &[]),
            Ok((1 << 3) | (1 << 4))
        );
        // With a 30° limit, that view reads none.
        file.detection.max_face_angle_deg = 30.0;
        assert_eq!(
            visibility(&file, &world, oblique, &[]),
            Err(Miss::NotFacing)
        );
    }

    #[test]
    fn pose_noise_has_the_configured_spread() {
        let (mut file, world, camera) = setup();
        file.detection.position_noise_m = 0.01;
        let mut detector = GeometricDetector::new(file.detection.clone());
        let truth = camera.world_from_camera.inverse() * world.target.world_from_target();
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut sum2 = 0.0;
        let n = 2000;
        for _ in 0..n {
            let d = detector.detect(
                &DetectorInput {
                    camera,
                    world: &world,
                    arm_capsules: &[],
                    occluder_depth_m: None,
                },
                &mut rng,
            );
            assert!(d.target_found);
            sum2 +=
                (d.camera_from_target.translation.vector - truth.translation.vector).norm_squared();
        }
        let sd_per_axis = (sum2 / (3.0 * f64::from(n))).sqrt();
        assert!((sd_per_axis - 0.01).abs() < 0.001, "{sd_per_axis}");
    }
}
