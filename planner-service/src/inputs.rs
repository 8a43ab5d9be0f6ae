//! What the planner has heard: the newest frame and detection of every camera, every
//! camera's mount, the arm's joint states, and per-camera clock offsets. Zenoh callbacks
//! write here; the control loop reads. Plain data, tested without a network.

use std::collections::HashMap;

use nalgebra::Isometry3;
use sightline_planner::{CameraMount, ClockEstimate};
use sightline_schemas::{
    CameraInfo, DepthFrame, JointState, MarkerDetections, MarkerFamily, WireMessage,
};
use sightline_wire::{joints_in_order, mount_from_wire};

/// Counts of what was refused, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    pub malformed_depth: u64,
    pub malformed_markers: u64,
    pub malformed_state: u64,
    pub malformed_info: u64,
    pub state_joint_mismatch: u64,
    pub frames_without_info: u64,
    pub stale_frames: u64,
    pub clock_corrected_frames: u64,
    /// Frames replaced by their camera's next one before the control loop took them: the
    /// loop had no time to fuse them (it fuses what fits before the next step).
    pub superseded_frames: u64,
}

#[derive(Debug, Default)]
pub struct CameraInputs {
    pub mount: Option<CameraMount>,
    pub frame: Option<DepthFrame>,
    pub frame_fresh: bool,
    /// How many times the control loop has taken this camera's frames: the camera taken
    /// least often goes first when not every fresh frame fits before the next step.
    pub frames_taken: u64,
    pub detection: Option<MarkerDetections>,
    pub detection_fresh: bool,
    pub clock: ClockEstimate,
}

/// A joint state in the model's joint order.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmState {
    pub stamp_ns: i64,
    pub received_ns: i64,
    pub positions: Vec<f64>,
    /// Measured velocities in the same order (zeros when the state carries none).
    pub velocities: Vec<f64>,
}

/// A depth frame taken for fusion.
#[derive(Debug, Clone)]
pub struct TakenFrame {
    /// Its capture time on the planner's clock.
    pub stamp_ns: i64,
    /// Whether the stamp was moved back by the camera's estimated clock offset.
    pub corrected: bool,
    pub frame: DepthFrame,
    pub mount: CameraMount,
}

/// A detection of the target taken for the control step.
#[derive(Debug, Clone)]
pub struct TakenSighting {
    /// Its capture time on the planner's clock.
    pub stamp_ns: i64,
    pub camera_from_target: Isometry3<f64>,
    pub mount: CameraMount,
    /// The largest reprojection error of the markers read from an image (`None` when no
    /// marker came from an image: the simulator's geometric detection has none).
    pub reprojection_error_px: Option<f64>,
}

/// The largest reprojection error of an image-detected marker.
fn reprojection_error_px(d: &MarkerDetections) -> Option<f64> {
    d.markers
        .iter()
        .filter(|m| m.family != MarkerFamily::SimulatedGeometric)
        .map(|m| m.reprojection_error_px)
        .reduce(f64::max)
}

/// Everything heard so far.
#[derive(Debug)]
pub struct Inputs {
    joint_names: Vec<String>,
    pub cameras: HashMap<String, CameraInputs>,
    /// Joint states since the control loop last took them, oldest first.
    pub new_states: Vec<ArmState>,
    pub latest_state: Option<ArmState>,
    pub counters: Counters,
}

impl Inputs {
    /// Inputs for a robot whose joints (in model order) are `joint_names`.
    pub fn new(joint_names: Vec<String>) -> Self {
        Self {
            joint_names,
            cameras: HashMap::new(),
            new_states: Vec::new(),
            latest_state: None,
            counters: Counters::default(),
        }
    }

    pub fn on_depth(
        &mut self,
        bytes: &[u8],
        received_ns: i64,
    ) -> Result<(), sightline_schemas::WireError> {
        let frame =
            DepthFrame::decode(bytes).inspect_err(|_| self.counters.malformed_depth += 1)?;
        let camera = self.cameras.entry(frame.camera_id.clone()).or_default();
        camera.clock.observe(frame.header.stamp_ns, received_ns);
        if camera.frame_fresh {
            self.counters.superseded_frames += 1;
        }
        camera.frame = Some(frame);
        camera.frame_fresh = true;
        Ok(())
    }

    pub fn on_markers(
        &mut self,
        bytes: &[u8],
        received_ns: i64,
    ) -> Result<(), sightline_schemas::WireError> {
        let detections = MarkerDetections::decode(bytes)
            .inspect_err(|_| self.counters.malformed_markers += 1)?;
        let camera = self
            .cameras
            .entry(detections.camera_id.clone())
            .or_default();
        camera
            .clock
            .observe(detections.header.stamp_ns, received_ns);
        camera.detection = Some(detections);
        camera.detection_fresh = true;
        Ok(())
    }

    pub fn on_camera_info(&mut self, bytes: &[u8]) -> Result<String, sightline_schemas::WireError> {
        let info = CameraInfo::decode(bytes).inspect_err(|_| self.counters.malformed_info += 1)?;
        let camera = self.cameras.entry(info.camera_id.clone()).or_default();
        camera.mount = Some(mount_from_wire(&info.mount));
        Ok(info.camera_id)
    }

    /// Records a joint state, reordered to the model's joints. A state that does not name
    /// exactly the model's joints is counted and dropped.
    pub fn on_joint_state(&mut self, bytes: &[u8], received_ns: i64) -> Result<(), String> {
        let state = JointState::decode(bytes).map_err(|e| {
            self.counters.malformed_state += 1;
            e.to_string()
        })?;
        let joints = joints_in_order(&state, &self.joint_names).map_err(|e| {
            self.counters.state_joint_mismatch += 1;
            e.to_string()
        })?;
        if state.joint_names.len() != self.joint_names.len() {
            self.counters.state_joint_mismatch += 1;
            return Err(format!(
                "joint state from `{}` has {} joints, the model {}",
                state.robot_id,
                state.joint_names.len(),
                self.joint_names.len()
            ));
        }
        let arm = ArmState {
            stamp_ns: state.header.stamp_ns,
            received_ns,
            positions: joints.positions,
            velocities: joints.velocities,
        };
        self.new_states.push(arm.clone());
        self.latest_state = Some(arm);
        Ok(())
    }

    /// Whether any camera has a frame the control loop has not taken yet.
    pub fn any_frame_fresh(&self) -> bool {
        self.cameras.values().any(|c| c.frame_fresh)
    }

    /// Takes the fresh frames of at most `limit` cameras whose mount is known, the camera
    /// taken least often first, each with its stamp on our clock (and whether that needed a
    /// correction). A fresh frame from a camera without a mount is dropped, counted, and its
    /// camera named in the second list.
    pub fn take_frames(
        &mut self,
        max_ahead_ns: i64,
        limit: usize,
    ) -> (Vec<TakenFrame>, Vec<String>) {
        let mut frames = Vec::new();
        let mut without_info = Vec::new();
        let mut ids: Vec<(u64, String)> = self
            .cameras
            .iter()
            .filter(|(_, c)| c.frame_fresh && c.frame.is_some())
            .map(|(id, c)| (c.frames_taken, id.clone()))
            .collect();
        ids.sort();
        for (_, id) in ids {
            if frames.len() >= limit {
                break;
            }
            let stamp = self.cameras[&id].frame.as_ref().map(|f| f.header.stamp_ns);
            let Some(stamp) = stamp else { continue };
            let (stamp_ns, corrected) = self.corrected_stamp(&id, stamp, max_ahead_ns);
            let Some(camera) = self.cameras.get_mut(&id) else {
                continue;
            };
            camera.frame_fresh = false;
            camera.frames_taken += 1;
            match (camera.mount.clone(), camera.frame.clone()) {
                (Some(mount), Some(frame)) => {
                    if corrected {
                        self.counters.clock_corrected_frames += 1;
                    }
                    frames.push(TakenFrame {
                        stamp_ns,
                        corrected,
                        frame,
                        mount,
                    });
                }
                _ => {
                    self.counters.frames_without_info += 1;
                    without_info.push(id);
                }
            }
        }
        (frames, without_info)
    }

    /// Takes the newest fresh detection that found the target, of any camera whose mount
    /// is known, with its stamp on our clock. Every fresh detection is consumed.
    pub fn take_sighting(&mut self, max_ahead_ns: i64) -> Option<TakenSighting> {
        let mut newest: Option<TakenSighting> = None;
        let ids: Vec<String> = self
            .cameras
            .iter()
            .filter(|(_, c)| c.detection_fresh)
            .map(|(id, _)| id.clone())
            .collect();
        for id in ids {
            let found = self.cameras[&id].detection.as_ref().and_then(|d| {
                d.camera_from_target
                    .map(|pose| (d.header.stamp_ns, pose, reprojection_error_px(d)))
            });
            let corrected = found.map(|(stamp, pose, error)| {
                (
                    self.corrected_stamp(&id, stamp, max_ahead_ns).0,
                    pose,
                    error,
                )
            });
            let Some(camera) = self.cameras.get_mut(&id) else {
                continue;
            };
            camera.detection_fresh = false;
            let (Some((stamp_ns, camera_from_target, reprojection_error_px)), Some(mount)) =
                (corrected, camera.mount.clone())
            else {
                continue;
            };
            if newest.as_ref().is_none_or(|n| stamp_ns > n.stamp_ns) {
                newest = Some(TakenSighting {
                    stamp_ns,
                    camera_from_target,
                    mount,
                    reprojection_error_px,
                });
            }
        }
        newest
    }

    /// Cameras that have sent frames but whose mount is still unknown.
    pub fn cameras_without_mount(&self) -> Vec<String> {
        self.cameras
            .iter()
            .filter(|(_, c)| c.mount.is_none())
            .map(|(id, _)| id.clone())
            .collect()
    }

    /// A stamp from `camera`, moved back onto our clock if the camera runs ahead by more
    /// than `max_ahead_ns`. Returns the corrected stamp and whether it was corrected.
    pub fn corrected_stamp(
        &self,
        camera_id: &str,
        stamp_ns: i64,
        max_ahead_ns: i64,
    ) -> (i64, bool) {
        self.cameras.get(camera_id).map_or((stamp_ns, false), |c| {
            c.clock.correct(stamp_ns, max_ahead_ns)
        })
    }
}

#[cfg(test)]
mod tests {
    use sightline_schemas::golden;

    use super::*;

    fn names() -> Vec<String> {
        (1..=7).map(|i| format!("iiwa_joint_{i}")).collect()
    }

    #[test]
    fn a_camera_clock_ahead_is_estimated_and_corrected() {
        let mut inputs = Inputs::new(names());
        let mut frame = golden::depth_frame();
        // The camera's clock runs 200 ms ahead; latency is 1–3 ms.
        for (i, latency_ms) in [3, 1, 2, 2, 1].iter().enumerate() {
            let ours = 1_000_000_000 * (i as i64 + 1);
            frame.header.stamp_ns = ours + 200_000_000;
            inputs
                .on_depth(&frame.encode(), ours + latency_ms * 1_000_000)
                .unwrap();
        }
        let (stamp, corrected) = inputs.corrected_stamp("wrist", 5_200_000_000, 20_000_000);
        assert!(corrected);
        assert_eq!(stamp, 5_200_000_000 - 199_000_000);
    }

    #[test]
    fn a_camera_clock_in_step_is_left_alone() {
        let mut inputs = Inputs::new(names());
        let mut frame = golden::depth_frame();
        frame.header.stamp_ns = 1_000_000_000;
        inputs.on_depth(&frame.encode(), 1_004_000_000).unwrap();
        assert_eq!(inputs.corrected_stamp("wrist", 7, 20_000_000), (7, false));
    }

    #[test]
    fn joint_states_are_reordered_and_mismatches_counted() {
        let mut inputs = Inputs::new(names());
        let mut state = golden::joint_state();
        state.joint_names.reverse();
        state.positions.reverse();
        inputs.on_joint_state(&state.encode(), 5).unwrap();
        assert_eq!(
            inputs.latest_state.as_ref().unwrap().positions,
            golden::joint_state().positions
        );
        state.joint_names[0] = "elbow".into();
        assert!(inputs.on_joint_state(&state.encode(), 6).is_err());
        assert_eq!(inputs.counters.state_joint_mismatch, 1);
        assert!(inputs.on_joint_state(b"garbage", 7).is_err());
        assert_eq!(inputs.counters.malformed_state, 1);
    }

    #[test]
    fn frames_are_taken_once_and_only_with_a_known_mount() {
        let mut inputs = Inputs::new(names());
        let mut info = golden::camera_info();
        info.camera_id = "wrist".into();
        let frame = golden::depth_frame();
        inputs
            .on_depth(&frame.encode(), frame.header.stamp_ns)
            .unwrap();
        assert!(inputs.any_frame_fresh());
        // No mount yet: dropped, counted, named.
        let (taken, without) = inputs.take_frames(20_000_000, usize::MAX);
        assert!(taken.is_empty());
        assert_eq!(without, vec!["wrist".to_owned()]);
        assert_eq!(inputs.counters.frames_without_info, 1);
        assert!(!inputs.any_frame_fresh());
        inputs.on_camera_info(&info.encode()).unwrap();
        inputs
            .on_depth(&frame.encode(), frame.header.stamp_ns)
            .unwrap();
        let (taken, without) = inputs.take_frames(20_000_000, usize::MAX);
        assert_eq!(taken.len(), 1);
        assert!(without.is_empty());
        assert_eq!(taken[0].stamp_ns, frame.header.stamp_ns);
        assert!(!taken[0].corrected);
        // Taken: not taken again.
        assert!(inputs.take_frames(20_000_000, usize::MAX).0.is_empty());
    }

    #[test]
    fn a_limited_take_serves_the_camera_taken_least_and_a_frame_left_is_superseded() {
        let mut inputs = Inputs::new(names());
        let mut frame = golden::depth_frame();
        for id in ["wrist", "external"] {
            let mut info = golden::camera_info();
            info.camera_id = id.into();
            inputs.on_camera_info(&info.encode()).unwrap();
        }
        let send = |inputs: &mut Inputs, frame: &mut DepthFrame, id: &str| {
            frame.camera_id = id.into();
            frame.header.stamp_ns += 1_000_000;
            inputs
                .on_depth(&frame.encode(), frame.header.stamp_ns)
                .unwrap();
        };
        send(&mut inputs, &mut frame, "wrist");
        send(&mut inputs, &mut frame, "external");
        let first = inputs.take_frames(20_000_000, 1).0;
        assert_eq!(first.len(), 1);
        // The other camera's frame waits, and its next frame replaces it unfused.
        send(&mut inputs, &mut frame, "wrist");
        send(&mut inputs, &mut frame, "external");
        assert_eq!(inputs.counters.superseded_frames, 1);
        // Both are fresh now; the one not taken before goes first.
        let second = inputs.take_frames(20_000_000, 1).0;
        assert_eq!(second.len(), 1);
        assert_ne!(second[0].frame.camera_id, first[0].frame.camera_id);
        assert_eq!(inputs.take_frames(20_000_000, usize::MAX).0.len(), 1);
        assert!(!inputs.any_frame_fresh());
    }

    #[test]
    fn the_newest_sighting_of_any_camera_is_taken_and_every_fresh_one_consumed() {
        let mut inputs = Inputs::new(names());
        for id in ["wrist", "external"] {
            let mut info = golden::camera_info();
            info.camera_id = id.into();
            inputs.on_camera_info(&info.encode()).unwrap();
        }
        let mut older = golden::marker_detections();
        older.camera_id = "external".into();
        older.header.stamp_ns -= 30_000_000;
        let newer = golden::marker_detections();
        for d in [&older, &newer] {
            inputs.on_markers(&d.encode(), d.header.stamp_ns).unwrap();
        }
        let taken = inputs.take_sighting(20_000_000).unwrap();
        assert_eq!(taken.stamp_ns, newer.header.stamp_ns);
        assert_eq!(Some(taken.camera_from_target), newer.camera_from_target);
        // An AprilTag read from an image carries its reprojection error to the gate.
        assert_eq!(taken.reprojection_error_px, Some(0.35));
        assert!(inputs.take_sighting(20_000_000).is_none());
        // A detection that did not find the target is consumed and gives no sighting.
        let mut missed = golden::marker_detections();
        missed.camera_from_target = None;
        inputs
            .on_markers(&missed.encode(), missed.header.stamp_ns)
            .unwrap();
        assert!(inputs.take_sighting(20_000_000).is_none());
        assert!(!inputs.cameras["wrist"].detection_fresh);
    }

    #[test]
    fn malformed_buffers_are_counted() {
        let mut inputs = Inputs::new(names());
        assert!(inputs.on_depth(&[0u8; 3], 0).is_err());
        assert!(
            inputs
                .on_markers(&golden::joint_state().encode(), 0)
                .is_err()
        );
        assert_eq!(inputs.counters.malformed_depth, 1);
        assert_eq!(inputs.counters.malformed_markers, 1);
        assert!(inputs.cameras.is_empty());
    }
}
