use flatbuffers::FlatBufferBuilder;
use nalgebra::{Isometry3, Vector3};

use super::{WireMessage, wire_enum};
use crate::error::WireError;
use crate::fb;
use crate::types::Header;
use crate::validate::{self, Check, pose_to_fb, vec3_to_fb};

wire_enum! {
    /// An obstacle's shape; see [`Obstacle::size`] for what the size means.
    ShapeKind => fb::ShapeKind {
        /// size.x = radius.
        Sphere,
        /// size.x = radius, size.y = half the segment length along local z.
        Capsule,
        /// size = half extents.
        Box,
        /// size.x = radius, size.y = half height along local z.
        Cylinder,
    }
}

/// One obstacle of the simulator's ground truth.
#[derive(Debug, Clone, PartialEq)]
pub struct Obstacle {
    pub id: u32,
    pub shape: ShapeKind,
    /// Shape parameters in metres, as [`ShapeKind`] documents.
    pub size: Vector3<f64>,
    pub world_from_obstacle: Isometry3<f64>,
    pub linear_velocity_m_per_s: Vector3<f64>,
}

/// The simulator's ground truth for one instant.
#[derive(Debug, Clone, PartialEq)]
pub struct WorldState {
    pub header: Header,
    pub scenario: String,
    pub seed: u64,
    pub step: u64,
    pub world_from_target: Isometry3<f64>,
    pub target_velocity_m_per_s: Vector3<f64>,
    /// Edge length of the target cube (m).
    pub target_size_m: f64,
    pub obstacles: Vec<Obstacle>,
}

impl WorldState {
    /// Most obstacles accepted in one message.
    pub const MAX_OBSTACLES: usize = 256;
}

impl WireMessage for WorldState {
    const NAME: &'static str = "WorldState";
    const IDENTIFIER: &'static str = fb::WORLD_STATE_IDENTIFIER;
    const MAX_BYTES: usize = 256 << 10;

    fn write(&self, fbb: &mut FlatBufferBuilder<'_>) {
        let header = self.header.write(fbb);
        let scenario = fbb.create_string(&self.scenario);
        let obstacles: Vec<_> = self
            .obstacles
            .iter()
            .map(|o| {
                let size = vec3_to_fb(&o.size);
                let pose = pose_to_fb(&o.world_from_obstacle);
                let velocity = vec3_to_fb(&o.linear_velocity_m_per_s);
                fb::Obstacle::create(
                    fbb,
                    &fb::ObstacleArgs {
                        id: o.id,
                        shape: o.shape.to_fb(),
                        size: Some(&size),
                        world_from_obstacle: Some(&pose),
                        linear_velocity_m_per_s: Some(&velocity),
                    },
                )
            })
            .collect();
        let obstacles = fbb.create_vector(&obstacles);
        let target = pose_to_fb(&self.world_from_target);
        let velocity = vec3_to_fb(&self.target_velocity_m_per_s);
        let root = fb::WorldState::create(
            fbb,
            &fb::WorldStateArgs {
                header: Some(header),
                scenario: Some(scenario),
                seed: self.seed,
                step: self.step,
                world_from_target: Some(&target),
                target_velocity_m_per_s: Some(&velocity),
                target_size_m: self.target_size_m,
                obstacles: Some(obstacles),
            },
        );
        fb::finish_world_state_buffer(fbb, root);
    }

    fn decode(buf: &[u8]) -> Result<Self, WireError> {
        let check = Check {
            message: Self::NAME,
        };
        let m =
            validate::root::<fb::WorldState>(Self::NAME, Self::IDENTIFIER, Self::MAX_BYTES, buf)?;
        let mut obstacles = Vec::new();
        if let Some(list) = m.obstacles() {
            check.max_len("obstacles", list.len(), Self::MAX_OBSTACLES)?;
            for (i, o) in list.iter().enumerate() {
                let field = |name: &str| format!("obstacles[{i}].{name}");
                let size = check.vec3(&field("size"), check.required(&field("size"), o.size())?)?;
                if size.iter().any(|s| *s < 0.0) {
                    return Err(check.invalid(field("size"), "has a negative component"));
                }
                obstacles.push(Obstacle {
                    id: o.id(),
                    shape: ShapeKind::from_fb(check, &field("shape"), o.shape())?,
                    size,
                    world_from_obstacle: check.pose(
                        &field("world_from_obstacle"),
                        check.required(&field("world_from_obstacle"), o.world_from_obstacle())?,
                    )?,
                    linear_velocity_m_per_s: check.vec3(
                        &field("linear_velocity_m_per_s"),
                        check.required(
                            &field("linear_velocity_m_per_s"),
                            o.linear_velocity_m_per_s(),
                        )?,
                    )?,
                });
            }
        }
        Ok(Self {
            header: Header::read(check, m.header())?,
            scenario: check.text("scenario", m.scenario())?,
            seed: m.seed(),
            step: m.step(),
            world_from_target: check.pose(
                "world_from_target",
                check.required("world_from_target", m.world_from_target())?,
            )?,
            target_velocity_m_per_s: check.vec3(
                "target_velocity_m_per_s",
                check.required("target_velocity_m_per_s", m.target_velocity_m_per_s())?,
            )?,
            target_size_m: check.positive("target_size_m", m.target_size_m())?,
            obstacles,
        })
    }
}
