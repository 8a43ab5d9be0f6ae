use flatbuffers::FlatBufferBuilder;

use super::{WireMessage, wire_enum};
use crate::error::WireError;
use crate::fb;
use crate::types::Header;
use crate::validate::{self, Check};

wire_enum! {
    /// What the robot bridge is doing.
    BridgeMode => fb::BridgeMode {
        /// Not moving; waiting for fresh commands that start from the measured state.
        Stopped,
        /// Following valid commands.
        Running,
        /// Decelerating to a stop within the limits.
        Stopping,
        /// A fault that needs an operator.
        Fault,
    }
}

/// The measured joint state of one arm, published by its bridge.
#[derive(Debug, Clone, PartialEq)]
pub struct JointState {
    pub header: Header,
    pub robot_id: String,
    pub joint_names: Vec<String>,
    pub positions: Vec<f64>,
    pub velocities: Vec<f64>,
    pub mode: BridgeMode,
    /// Why the bridge is stopped, stopping or faulted; empty when running.
    pub fault_reason: String,
    pub last_command_seq: u64,
    pub commands_accepted: u64,
    pub commands_dropped: u64,
}

impl JointState {
    /// A running bridge's state at `positions`, at rest, before any command (what a
    /// simulated arm or a test sends).
    pub fn at_rest(
        header: Header,
        robot_id: &str,
        joint_names: Vec<String>,
        positions: Vec<f64>,
    ) -> Self {
        Self {
            header,
            robot_id: robot_id.to_owned(),
            velocities: vec![0.0; positions.len()],
            joint_names,
            positions,
            mode: BridgeMode::Running,
            fault_reason: String::new(),
            last_command_seq: 0,
            commands_accepted: 0,
            commands_dropped: 0,
        }
    }
}

impl WireMessage for JointState {
    const NAME: &'static str = "JointState";
    const IDENTIFIER: &'static str = fb::JOINT_STATE_IDENTIFIER;
    const MAX_BYTES: usize = 64 << 10;

    fn write(&self, fbb: &mut FlatBufferBuilder<'_>) {
        let header = self.header.write(fbb);
        let robot_id = fbb.create_string(&self.robot_id);
        let (names, positions, velocities) =
            validate::joints_to_fb(fbb, &self.joint_names, &self.positions, &self.velocities);
        let reason = fbb.create_string(&self.fault_reason);
        let root = fb::JointState::create(
            fbb,
            &fb::JointStateArgs {
                header: Some(header),
                robot_id: Some(robot_id),
                joint_names: Some(names),
                positions: Some(positions),
                velocities: Some(velocities),
                mode: self.mode.to_fb(),
                fault_reason: Some(reason),
                last_command_seq: self.last_command_seq,
                commands_accepted: self.commands_accepted,
                commands_dropped: self.commands_dropped,
            },
        );
        fb::finish_joint_state_buffer(fbb, root);
    }

    fn decode(buf: &[u8]) -> Result<Self, WireError> {
        let check = Check {
            message: Self::NAME,
        };
        let m =
            validate::root::<fb::JointState>(Self::NAME, Self::IDENTIFIER, Self::MAX_BYTES, buf)?;
        let (joint_names, positions, velocities) =
            check.joints(m.joint_names(), m.positions(), m.velocities())?;
        Ok(Self {
            header: Header::read(check, m.header())?,
            robot_id: check.id("robot_id", m.robot_id())?,
            positions,
            velocities,
            joint_names,
            mode: BridgeMode::from_fb(check, "mode", m.mode())?,
            fault_reason: check.text("fault_reason", m.fault_reason())?,
            last_command_seq: m.last_command_seq(),
            commands_accepted: m.commands_accepted(),
            commands_dropped: m.commands_dropped(),
        })
    }
}
