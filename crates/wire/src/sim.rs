//! The simulator's types on the FlatBuffers wire: its world's ground truth as a
//! `WorldState` and back, and its detections as markers.
//!
//! The sim node publishes with [`world_state_from_world`]; a simulated camera rebuilds the
//! scene with [`apply_world_state`]. A `WorldState` carries the target and the moving
//! obstacles only: the floor and the static solids (the pedestal) come from the scenario
//! file both sides load.

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use sightline_perception::PinholeIntrinsics;
use sightline_schemas::{
    Header, Marker, MarkerFamily, Obstacle as WireObstacle, ShapeKind, WorldState,
};
use sightline_sim::detect::FACE_NORMALS;
use sightline_sim::{Body, Detection, Obstacle, Shape, World};

use crate::fb::MarkerReport;

/// A shape in the wire's convention: size.x radius (sphere, capsule), size.y half the
/// segment length (capsule); a box's half extents.
pub fn shape_to_wire(shape: &Shape) -> (ShapeKind, Vector3<f64>) {
    match *shape {
        Shape::Sphere { radius_m } => (ShapeKind::Sphere, Vector3::new(radius_m, 0.0, 0.0)),
        Shape::Capsule {
            radius_m,
            half_length_m,
        } => (
            ShapeKind::Capsule,
            Vector3::new(radius_m, half_length_m, 0.0),
        ),
        Shape::Box { half_extents_m } => (ShapeKind::Box, half_extents_m),
    }
}

/// The wire's shape as the simulator's. The simulator has no cylinder: a cylinder of
/// radius r and half height h becomes the capsule of radius r over the segment ±h, which
/// encloses it (it renders and collides a little larger at its ends).
pub fn shape_from_wire(kind: ShapeKind, size: &Vector3<f64>) -> Shape {
    match kind {
        ShapeKind::Sphere => Shape::Sphere { radius_m: size.x },
        ShapeKind::Capsule | ShapeKind::Cylinder => Shape::Capsule {
            radius_m: size.x,
            half_length_m: size.y,
        },
        ShapeKind::Box => Shape::Box {
            half_extents_m: *size,
        },
    }
}

/// The world's ground truth as the wire's `WorldState`.
pub fn world_state_from_world(
    world: &World,
    header: Header,
    scenario: &str,
    seed: u64,
    step: u64,
) -> WorldState {
    WorldState {
        header,
        scenario: scenario.to_owned(),
        seed,
        step,
        world_from_target: world.target.world_from_target(),
        target_velocity_m_per_s: world.target.velocity_m_per_s,
        target_size_m: world.target.edge_m,
        obstacles: world
            .obstacles
            .iter()
            .map(|o| {
                let (shape, size) = shape_to_wire(&o.body.shape);
                WireObstacle {
                    id: o.id,
                    shape,
                    size,
                    world_from_obstacle: o.body.world_from_body,
                    linear_velocity_m_per_s: o.velocity_m_per_s,
                }
            })
            .collect(),
    }
}

/// Puts a `WorldState`'s target and obstacles into `world` (whose floor and statics come
/// from the scenario file). The target's faces stay parallel to the world's axes, as the
/// simulator defines it; only its position is taken.
pub fn apply_world_state(world: &mut World, state: &WorldState) {
    world.time_s = state.header.stamp_ns as f64 * 1e-9;
    world.target.position_in_world = Point3::from(state.world_from_target.translation.vector);
    world.target.velocity_m_per_s = state.target_velocity_m_per_s;
    world.target.edge_m = state.target_size_m;
    world.obstacles.clear();
    world
        .obstacles
        .extend(state.obstacles.iter().map(|o| Obstacle {
            id: o.id,
            body: Body {
                shape: shape_from_wire(o.shape, &o.size),
                world_from_body: o.world_from_obstacle,
            },
            velocity_m_per_s: o.linear_velocity_m_per_s,
            nominal_speed_m_per_s: o.linear_velocity_m_per_s.norm(),
        }));
}

/// `target_from_marker` for face `face` of a cube of edge `edge_m`: the marker's z axis is
/// the face's outward normal, at the face's centre.
pub fn target_from_face(face: u32, edge_m: f64) -> Isometry3<f64> {
    let n = Vector3::from(FACE_NORMALS[face as usize % 6]);
    let rotation = UnitQuaternion::rotation_between(&Vector3::z(), &n).unwrap_or_else(|| {
        // Antiparallel to z: a half turn about x.
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    });
    Isometry3::from_parts((n * 0.5 * edge_m).into(), rotation)
}

/// A simulated detection as the wire's markers, with the fused target pose. An image
/// detector's (the rendered detection's) markers are the tags it read: family
/// `AprilTag36h11`, their image corners (top-left, top-right, bottom-right, bottom-left of
/// the upright tag), their own poses (the target's pose times the tag's placement when
/// the tag's own does not fit) and reprojection errors. A geometric detection has one
/// marker per face read (family `SimulatedGeometric`, its corners projected from the
/// measured pose, reprojection error 0).
pub fn marker_report(
    detection: &Detection,
    intrinsics: &PinholeIntrinsics,
    edge_m: f64,
) -> MarkerReport {
    let mut markers = Vec::new();
    if detection.target_found && !detection.tags.is_empty() {
        for tag in &detection.tags {
            let camera_from_marker = tag.camera_from_tag.unwrap_or_else(|| {
                // The tag's face on the cube, oriented as the wire's faces are.
                detection.camera_from_target * target_from_face(tag.id, edge_m)
            });
            let finite = tag.corners_px.iter().flatten().all(|v| v.is_finite())
                && tag.reprojection_error_px.is_finite();
            if finite {
                markers.push(Marker {
                    id: tag.id,
                    family: MarkerFamily::AprilTag36h11,
                    corners_px: tag.corners_px,
                    camera_from_marker,
                    reprojection_error_px: tag.reprojection_error_px,
                });
            }
        }
    } else if detection.target_found {
        for face in detection.face_ids() {
            let camera_from_marker = detection.camera_from_target * target_from_face(face, edge_m);
            let h = 0.5 * edge_m;
            let mut corners_px = [[0.0; 2]; 4];
            let mut projected = true;
            // Counter-clockwise seen from the front, starting at the marker's (−x, +y).
            for (corner, (x, y)) in corners_px
                .iter_mut()
                .zip([(-h, h), (h, h), (h, -h), (-h, -h)])
            {
                let p = camera_from_marker * Point3::new(x, y, 0.0);
                match intrinsics.project(&p) {
                    Some((u, v)) if u.is_finite() && v.is_finite() => *corner = [u, v],
                    _ => projected = false,
                }
            }
            if projected {
                markers.push(Marker {
                    id: face,
                    family: MarkerFamily::SimulatedGeometric,
                    corners_px,
                    camera_from_marker,
                    reprojection_error_px: 0.0,
                });
            }
        }
    }
    MarkerReport {
        markers,
        camera_from_target: detection
            .target_found
            .then_some(detection.camera_from_target),
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::{Isometry3, Point3};
    use sightline_schemas::{MarkerDetections, WireMessage};
    use sightline_sim::{Case, ScenarioFile};

    use super::*;
    use crate::fb::WORLD_FRAME;

    #[test]
    fn a_world_round_trips_through_world_state() {
        let file = ScenarioFile::paper();
        let mut world = World::new(
            &file,
            Case::Scenario1 { obstacles: 2 },
            4,
            &Point3::new(-1.0, 1.1, 1.5),
        );
        for _ in 0..17 {
            world.advance(0.05);
        }
        let state = world_state_from_world(&world, Header::new(123, 7, WORLD_FRAME), "s1-2", 4, 7);
        let decoded = WorldState::decode(&state.encode()).unwrap();
        let mut copy = World::new(
            &file,
            Case::Scenario1 { obstacles: 0 },
            0,
            &Point3::new(-1.0, 1.1, 1.5),
        );
        apply_world_state(&mut copy, &decoded);
        assert_eq!(copy.target, world.target);
        assert_eq!(copy.obstacles.len(), 2);
        for (a, b) in copy.obstacles.iter().zip(&world.obstacles) {
            assert_eq!(a.id, b.id);
            assert_eq!(a.body, b.body);
            assert_eq!(a.velocity_m_per_s, b.velocity_m_per_s);
        }
        assert_eq!(copy.statics, world.statics);
    }

    #[test]
    fn every_shape_round_trips_and_a_cylinder_becomes_its_enclosing_capsule() {
        for shape in [
            Shape::Sphere { radius_m: 0.2 },
            Shape::Capsule {
                radius_m: 0.2,
                half_length_m: 0.6,
            },
            Shape::Box {
                half_extents_m: Vector3::new(0.1, 0.2, 0.3),
            },
        ] {
            let (kind, size) = shape_to_wire(&shape);
            assert_eq!(shape_from_wire(kind, &size), shape);
        }
        assert_eq!(
            shape_from_wire(ShapeKind::Cylinder, &Vector3::new(0.2, 0.5, 0.0)),
            Shape::Capsule {
                radius_m: 0.2,
                half_length_m: 0.5
            }
        );
    }

    #[test]
    fn a_detection_becomes_markers_whose_corners_surround_the_projected_face_centre() {
        let k = PinholeIntrinsics::from_horizontal_fov(640, 480, 70f64.to_radians());
        // The target 1 m ahead, its −y face (id 3) towards a camera looking along +y: in
        // the optical frame that face's normal is −z.
        let camera_from_target = Isometry3::from_parts(
            Vector3::new(0.0, 0.0, 1.0).into(),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2),
        );
        let detection = Detection {
            target_found: true,
            camera_from_target,
            faces_seen: 1 << 3,
            miss: None,
            tags: Vec::new(),
            reprojection_error_px: None,
        };
        let m = marker_report(&detection, &k, 0.08).to_message(
            Header::new(5, 0, "wrist"),
            "wrist",
            3.0,
        );
        let decoded = MarkerDetections::decode(&m.encode()).unwrap();
        assert_eq!(decoded.markers.len(), 1);
        assert_eq!(decoded.markers[0].id, 3);
        let marker = &decoded.markers[0];
        // The face's centre is 4 cm nearer than the target's, on the axis.
        let centre = marker.camera_from_marker.translation.vector;
        assert!(
            (centre - Vector3::new(0.0, 0.0, 0.96)).norm() < 1e-9,
            "{centre}"
        );
        // Facing the camera: the marker's z axis points back at it.
        let z = marker.camera_from_marker.rotation * Vector3::z();
        assert!((z + Vector3::z()).norm() < 1e-9, "{z}");
        let (u0, v0) = k.project(&Point3::from(centre)).unwrap();
        let mean_u: f64 = marker.corners_px.iter().map(|c| c[0]).sum::<f64>() / 4.0;
        let mean_v: f64 = marker.corners_px.iter().map(|c| c[1]).sum::<f64>() / 4.0;
        assert!((mean_u - u0).abs() < 1e-6 && (mean_v - v0).abs() < 1e-6);
        let side = (marker.corners_px[0][0] - marker.corners_px[1][0]).abs();
        assert!((side - k.fx * 0.08 / 0.96).abs() < 1e-6, "{side}");
        assert_eq!(decoded.camera_from_target, Some(camera_from_target));
        // A miss carries no markers and no pose.
        let missed = marker_report(&Detection::missed(sightline_sim::Miss::Occluded), &k, 0.08);
        assert!(missed.markers.is_empty() && missed.camera_from_target.is_none());
    }
}
