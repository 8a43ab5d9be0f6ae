use flatbuffers::FlatBufferBuilder;

use super::WireMessage;
use crate::error::WireError;
use crate::fb;
use crate::types::Header;
use crate::validate::{self, Check};

/// A joint-space set point from the planner to one robot bridge.
#[derive(Debug, Clone, PartialEq)]
pub struct JointCommand {
    pub header: Header,
    pub planner_id: String,
    pub joint_names: Vec<String>,
    /// Target positions, one per joint (rad or m).
    pub positions: Vec<f64>,
    /// Target velocities at the set point, one per joint (rad/s or m/s).
    pub velocities: Vec<f64>,
    /// The bridge discards the command after this instant (sender's clock, ns).
    pub valid_until_ns: i64,
    /// The planner's control step that produced it.
    pub step: u64,
    /// Capture stamp of the newest depth frame the step used (ns); 0 if none.
    pub newest_frame_stamp_ns: i64,
}

impl WireMessage for JointCommand {
    const NAME: &'static str = "JointCommand";
    const IDENTIFIER: &'static str = fb::JOINT_COMMAND_IDENTIFIER;
    const MAX_BYTES: usize = 64 << 10;

    fn write(&self, fbb: &mut FlatBufferBuilder<'_>) {
        let header = self.header.write(fbb);
        let planner_id = fbb.create_string(&self.planner_id);
        let (names, positions, velocities) =
            validate::joints_to_fb(fbb, &self.joint_names, &self.positions, &self.velocities);
        let root = fb::JointCommand::create(
            fbb,
            &fb::JointCommandArgs {
                header: Some(header),
                planner_id: Some(planner_id),
                joint_names: Some(names),
                positions: Some(positions),
                velocities: Some(velocities),
                valid_until_ns: self.valid_until_ns,
                step: self.step,
                newest_frame_stamp_ns: self.newest_frame_stamp_ns,
            },
        );
        fb::finish_joint_command_buffer(fbb, root);
    }

    fn decode(buf: &[u8]) -> Result<Self, WireError> {
        let check = Check {
            message: Self::NAME,
        };
        let m =
            validate::root::<fb::JointCommand>(Self::NAME, Self::IDENTIFIER, Self::MAX_BYTES, buf)?;
        let (joint_names, positions, velocities) =
            check.joints(m.joint_names(), m.positions(), m.velocities())?;
        if m.valid_until_ns() <= 0 {
            return Err(check.invalid(
                "valid_until_ns",
                format!("is not a deadline ({})", m.valid_until_ns()),
            ));
        }
        if m.newest_frame_stamp_ns() < 0 {
            return Err(check.invalid(
                "newest_frame_stamp_ns",
                format!("is negative ({})", m.newest_frame_stamp_ns()),
            ));
        }
        Ok(Self {
            header: Header::read(check, m.header())?,
            planner_id: check.id("planner_id", m.planner_id())?,
            positions,
            velocities,
            joint_names,
            valid_until_ns: m.valid_until_ns(),
            step: m.step(),
            newest_frame_stamp_ns: m.newest_frame_stamp_ns(),
        })
    }
}
