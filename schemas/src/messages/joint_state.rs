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

impl WireMessage for JointState {
    const NAME: &'static str = "JointState";
    const IDENTIFIER: &'static str = fb::JOINT_STATE_IDENTIFIER;
    const MAX_BYTES: usize = 64 << 10;

    fn write(&self, fbb: &mut FlatBufferBuilder<'_>) {
        let header = self.header.write(fbb);
        let robot_id = fbb.create_string(&self.robot_id);
        let names: Vec<_> = self
            .joint_names
            .iter()
            .map(|n| fbb.create_string(n))
            .collect();
        let names = fbb.create_vector(&names);
        let positions = fbb.create_vector(&self.positions);
        let velocities = fbb.create_vector(&self.velocities);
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
        let joint_names = check.joint_names("joint_names", m.joint_names())?;
        let n = joint_names.len();
        Ok(Self {
            header: Header::read(check, m.header())?,
            robot_id: check.id("robot_id", m.robot_id())?,
            positions: check.joint_values("positions", m.positions(), n)?,
            velocities: check.joint_values("velocities", m.velocities(), n)?,
            joint_names,
            mode: BridgeMode::from_fb(check, "mode", m.mode())?,
            fault_reason: check.text("fault_reason", m.fault_reason())?,
            last_command_seq: m.last_command_seq(),
            commands_accepted: m.commands_accepted(),
            commands_dropped: m.commands_dropped(),
        })
    }
}
