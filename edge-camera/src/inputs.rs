//! What a simulated camera hears: the simulator's `WorldState` and the arm's `JointState`,
//! decoded, checked and kept (the latest world state, a short joint history). Every bad
//! buffer is counted and dropped; nothing here panics on what arrives.

use std::sync::{Mutex, MutexGuard};

use sightline_perception::JointHistory;
use sightline_schemas::{JointState, WireError, WireMessage, WorldState};

use sightline_wire::{JointMismatch, joints_in_order};

use crate::skip::Skip;

/// Joint states kept for interpolation (about half a second at the bridge's 250 Hz).
const JOINT_HISTORY: usize = 128;

/// Why an input buffer was dropped.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    #[error("malformed: {0}")]
    Malformed(#[from] WireError),
    #[error(transparent)]
    Mismatch(#[from] JointMismatch),
    #[error("{what} stamped {stamp_ns} ns, not after the newest held ({newest_ns} ns)")]
    OutOfOrder {
        what: &'static str,
        stamp_ns: i64,
        newest_ns: i64,
    },
}

/// Counts of what arrived, by fate.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct InputCounters {
    pub world_ok: u64,
    pub world_malformed: u64,
    pub world_out_of_order: u64,
    pub joints_ok: u64,
    pub joints_malformed: u64,
    /// Joint states that lack one of the model's joints.
    pub joints_mismatched: u64,
    pub joints_out_of_order: u64,
}

impl InputCounters {
    /// Every buffer dropped, of either kind.
    pub fn dropped(&self) -> u64 {
        self.world_malformed
            + self.world_out_of_order
            + self.joints_malformed
            + self.joints_mismatched
            + self.joints_out_of_order
    }
}

impl std::fmt::Display for InputCounters {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "world {} ok / {} malformed / {} out of order; joints {} ok / {} malformed / {} \
             mismatched / {} out of order",
            self.world_ok,
            self.world_malformed,
            self.world_out_of_order,
            self.joints_ok,
            self.joints_malformed,
            self.joints_mismatched,
            self.joints_out_of_order
        )
    }
}

/// When inputs are too old to render from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Freshness {
    /// An input that arrived longer ago than this is stale.
    pub stale_after_ns: i64,
    /// A world stamp up to this far past the newest joint state takes the newest.
    pub joint_tolerance_ns: i64,
}

/// The scene to render: a world state and the arm's joints at its stamp.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneInput {
    pub world: WorldState,
    /// Joint positions in the model's order, interpolated at the world state's stamp.
    pub joints: Vec<f64>,
}

/// The latest inputs of a simulated camera.
#[derive(Debug)]
pub struct Inputs {
    joint_names: Vec<String>,
    world: Option<(WorldState, i64)>,
    joints: JointHistory,
    newest_joint_ns: Option<(i64, i64)>,
    counters: InputCounters,
    last_error: Option<String>,
}

impl Inputs {
    /// Inputs for a model whose joints are `joint_names`, in its order.
    pub fn new(joint_names: Vec<String>) -> Self {
        Inputs {
            joint_names,
            world: None,
            joints: JointHistory::new(JOINT_HISTORY),
            newest_joint_ns: None,
            counters: InputCounters::default(),
            last_error: None,
        }
    }

    pub fn counters(&self) -> InputCounters {
        self.counters
    }

    /// The last drop's reason, if any.
    pub fn last_error(&self) -> Option<&str> {
        self.last_error.as_deref()
    }

    fn note(&mut self, error: InputError) -> InputError {
        self.last_error = Some(error.to_string());
        error
    }

    /// Takes a `WorldState` buffer that arrived at `received_ns` (this process's clock).
    pub fn on_world_state(&mut self, buf: &[u8], received_ns: i64) -> Result<(), InputError> {
        let state = match WorldState::decode(buf) {
            Ok(state) => state,
            Err(e) => {
                self.counters.world_malformed += 1;
                return Err(self.note(e.into()));
            }
        };
        if let Some((held, _)) = &self.world
            && state.header.stamp_ns <= held.header.stamp_ns
        {
            self.counters.world_out_of_order += 1;
            let error = InputError::OutOfOrder {
                what: "WorldState",
                stamp_ns: state.header.stamp_ns,
                newest_ns: held.header.stamp_ns,
            };
            return Err(self.note(error));
        }
        self.counters.world_ok += 1;
        self.world = Some((state, received_ns));
        Ok(())
    }

    /// Takes a `JointState` buffer that arrived at `received_ns` (this process's clock).
    pub fn on_joint_state(&mut self, buf: &[u8], received_ns: i64) -> Result<(), InputError> {
        let state = match JointState::decode(buf) {
            Ok(state) => state,
            Err(e) => {
                self.counters.joints_malformed += 1;
                return Err(self.note(e.into()));
            }
        };
        let positions = match joints_in_order(&state, &self.joint_names).map(|j| j.positions) {
            Ok(p) => p,
            Err(e) => {
                self.counters.joints_mismatched += 1;
                return Err(self.note(e.into()));
            }
        };
        let stamp_ns = state.header.stamp_ns;
        if !self.joints.push(stamp_ns, &positions) {
            self.counters.joints_out_of_order += 1;
            let error = InputError::OutOfOrder {
                what: "JointState",
                stamp_ns,
                newest_ns: self.newest_joint_ns.map_or(0, |(s, _)| s),
            };
            return Err(self.note(error));
        }
        self.counters.joints_ok += 1;
        self.newest_joint_ns = Some((stamp_ns, received_ns));
        Ok(())
    }

    /// The scene at the newest world state, or why there is none to render now.
    pub fn scene(&self, now_ns: i64, freshness: Freshness) -> Result<SceneInput, Skip> {
        let ms = |ns: i64| ns as f64 * 1e-6;
        let Some((world, world_received_ns)) = &self.world else {
            return Err(Skip::NoWorldState);
        };
        let Some((newest_joint_ns, joints_received_ns)) = self.newest_joint_ns else {
            return Err(Skip::NoJointState);
        };
        let world_age = now_ns - world_received_ns;
        if world_age > freshness.stale_after_ns {
            return Err(Skip::WorldStale {
                age_ms: ms(world_age),
            });
        }
        let joints_age = now_ns - joints_received_ns;
        if joints_age > freshness.stale_after_ns {
            return Err(Skip::JointsStale {
                age_ms: ms(joints_age),
            });
        }
        let stamp_ns = world.header.stamp_ns;
        match self.joints.at(stamp_ns, freshness.joint_tolerance_ns) {
            Some(joints) => Ok(SceneInput {
                world: world.clone(),
                joints,
            }),
            None => Err(Skip::JointsDoNotCover {
                world_minus_newest_joint_ms: ms(stamp_ns - newest_joint_ns),
            }),
        }
    }
}

/// Inputs shared between the Zenoh callbacks that fill them and the capture loop.
#[derive(Debug)]
pub struct SharedInputs(Mutex<Inputs>);

impl SharedInputs {
    pub fn new(inputs: Inputs) -> Self {
        SharedInputs(Mutex::new(inputs))
    }

    /// The inputs, locked. A callback that panicked while holding the lock left them
    /// consistent (every update is a single assignment), so a poisoned lock is taken over.
    pub fn lock(&self) -> MutexGuard<'_, Inputs> {
        self.0
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::{Isometry3, Vector3};
    use sightline_schemas::Header;

    use super::*;

    fn world(stamp_ns: i64) -> Vec<u8> {
        WorldState {
            header: Header::new(stamp_ns, 0, "world"),
            scenario: "s1-0".into(),
            seed: 1,
            step: 0,
            world_from_target: Isometry3::translation(-1.0, 2.1, 1.5),
            target_velocity_m_per_s: Vector3::zeros(),
            target_size_m: 0.08,
            obstacles: Vec::new(),
        }
        .encode()
    }

    fn joints(stamp_ns: i64, q: f64) -> Vec<u8> {
        JointState::at_rest(
            Header::new(stamp_ns, 0, "base"),
            "iiwa",
            vec!["a".into(), "b".into()],
            vec![q, -q],
        )
        .encode()
    }

    const FRESH: Freshness = Freshness {
        stale_after_ns: 250_000_000,
        joint_tolerance_ns: 50_000_000,
    };

    fn inputs() -> Inputs {
        Inputs::new(vec!["a".into(), "b".into()])
    }

    #[test]
    fn the_arm_is_interpolated_at_the_world_state_stamp() {
        let mut i = inputs();
        assert_eq!(i.scene(0, FRESH), Err(Skip::NoWorldState));
        i.on_world_state(&world(1_010_000_000), 1_011_000_000)
            .unwrap();
        assert_eq!(i.scene(1_012_000_000, FRESH), Err(Skip::NoJointState));
        i.on_joint_state(&joints(1_000_000_000, 0.0), 1_000_000_000)
            .unwrap();
        i.on_joint_state(&joints(1_020_000_000, 1.0), 1_020_000_000)
            .unwrap();
        let scene = i.scene(1_021_000_000, FRESH).unwrap();
        assert_eq!(scene.world.header.stamp_ns, 1_010_000_000);
        assert!((scene.joints[0] - 0.5).abs() < 1e-12 && (scene.joints[1] + 0.5).abs() < 1e-12);
    }

    #[test]
    fn stale_inputs_and_joints_behind_the_world_are_refused() {
        let mut i = inputs();
        i.on_world_state(&world(1_000_000_000), 1_000_000_000)
            .unwrap();
        i.on_joint_state(&joints(900_000_000, 0.0), 900_000_000)
            .unwrap();
        // The world is 100 ms past the newest joint state: beyond the 50 ms tolerance.
        assert!(matches!(
            i.scene(1_000_000_000, FRESH),
            Err(Skip::JointsDoNotCover { world_minus_newest_joint_ms }) if (world_minus_newest_joint_ms - 100.0).abs() < 1e-9
        ));
        i.on_joint_state(&joints(960_000_000, 0.2), 960_000_000)
            .unwrap();
        assert!(i.scene(1_000_000_000, FRESH).is_ok());
        // No world state for 300 ms.
        assert!(matches!(
            i.scene(1_300_000_000, FRESH),
            Err(Skip::WorldStale { .. })
        ));
        i.on_world_state(&world(1_300_000_000), 1_300_000_000)
            .unwrap();
        assert!(matches!(
            i.scene(1_300_000_000, FRESH),
            Err(Skip::JointsStale { .. })
        ));
    }

    #[test]
    fn garbage_is_counted_and_dropped_and_the_held_state_survives() {
        let mut i = inputs();
        i.on_world_state(&world(10), 10).unwrap();
        i.on_joint_state(&joints(10, 0.1), 10).unwrap();
        for garbage in [&b""[..], &b"\x00\x01\x02"[..], &[0xff; 64][..]] {
            assert!(matches!(
                i.on_world_state(garbage, 11),
                Err(InputError::Malformed(_))
            ));
            assert!(matches!(
                i.on_joint_state(garbage, 11),
                Err(InputError::Malformed(_))
            ));
        }
        // The other message type on the wrong key is malformed too.
        assert!(i.on_world_state(&joints(20, 0.0), 12).is_err());
        assert!(i.on_joint_state(&world(20), 12).is_err());
        // Older and unknown-joint states.
        assert!(matches!(
            i.on_world_state(&world(5), 13),
            Err(InputError::OutOfOrder { .. })
        ));
        let mut other = Inputs::new(vec!["z".into()]);
        assert!(matches!(
            other.on_joint_state(&joints(10, 0.0), 10),
            Err(InputError::Mismatch(_))
        ));
        let c = i.counters();
        assert_eq!(
            (c.world_ok, c.world_malformed, c.world_out_of_order),
            (1, 4, 1)
        );
        assert_eq!((c.joints_ok, c.joints_malformed), (1, 4));
        assert_eq!(c.dropped(), 9);
        assert!(i.last_error().is_some());
        assert!(i.scene(12, FRESH).is_ok());
    }
}
