//! The FlatBuffers wire (`sightline-schemas`) and the domain types.

use nalgebra::{Isometry3, Point3, Vector3};
use sightline_ik::IkOutcomeKind;
use sightline_perception::{
    DepthCodec as Codec, DepthInput, OccupancyMap, PinholeIntrinsics, RangeLimits,
    SignedDistanceField, VoxelKey,
};
use sightline_robot::CameraMount;
use sightline_schemas::{
    CameraInfo, CameraMount as WireMount, DepthCodec, DepthFrame, Header, IkOutcome, Intrinsics,
    JointState, Marker, MarkerDetections, MountKind, OccupancyMap as WireOccupancyMap, Voxel,
};

/// The wire's name of the world frame.
pub const WORLD_FRAME: &str = "world";

/// A camera mount as the wire's.
pub fn mount_to_wire(mount: &CameraMount) -> WireMount {
    match mount {
        CameraMount::World { world_from_camera } => WireMount {
            kind: MountKind::World,
            parent_frame: WORLD_FRAME.to_owned(),
            parent_from_camera: *world_from_camera,
        },
        CameraMount::RobotLink {
            link,
            link_from_camera,
        } => WireMount {
            kind: MountKind::RobotLink,
            parent_frame: link.clone(),
            parent_from_camera: *link_from_camera,
        },
    }
}

/// The wire's mount as the domain's.
pub fn mount_from_wire(mount: &WireMount) -> CameraMount {
    match mount.kind {
        MountKind::World => CameraMount::World {
            world_from_camera: mount.parent_from_camera,
        },
        MountKind::RobotLink => CameraMount::RobotLink {
            link: mount.parent_frame.clone(),
            link_from_camera: mount.parent_from_camera,
        },
    }
}

pub fn codec_to_wire(codec: Codec) -> DepthCodec {
    match codec {
        Codec::Raw => DepthCodec::Raw,
        Codec::Rvl => DepthCodec::Rvl,
        Codec::Zstd => DepthCodec::Zstd,
        Codec::RvlZstd => DepthCodec::RvlZstd,
    }
}

pub fn codec_from_wire(codec: DepthCodec) -> Codec {
    match codec {
        DepthCodec::Raw => Codec::Raw,
        DepthCodec::Rvl => Codec::Rvl,
        DepthCodec::Zstd => Codec::Zstd,
        DepthCodec::RvlZstd => Codec::RvlZstd,
    }
}

pub fn intrinsics_to_wire(k: &PinholeIntrinsics) -> Intrinsics {
    Intrinsics {
        width: k.width,
        height: k.height,
        fx: k.fx,
        fy: k.fy,
        cx: k.cx,
        cy: k.cy,
    }
}

pub fn intrinsics_from_wire(k: &Intrinsics) -> PinholeIntrinsics {
    PinholeIntrinsics {
        width: k.width,
        height: k.height,
        fx: k.fx,
        fy: k.fy,
        cx: k.cx,
        cy: k.cy,
    }
}

/// A `DepthFrame` as the map takes it, stamped `stamp_ns` on the planner's clock (the
/// frame's own stamp, corrected for the camera's clock) and placed by `mount`.
pub fn depth_input<'a>(
    frame: &'a DepthFrame,
    stamp_ns: i64,
    mount: &'a CameraMount,
) -> DepthInput<'a> {
    DepthInput {
        camera_id: &frame.camera_id,
        stamp_ns,
        intrinsics: intrinsics_from_wire(&frame.intrinsics),
        depth_scale_m: frame.depth_scale_m,
        range: RangeLimits {
            min_m: f64::from(frame.min_range_m),
            max_m: f64::from(frame.max_range_m),
        },
        codec: codec_from_wire(frame.codec),
        payload: &frame.payload,
        mount,
    }
}

/// What a camera is: what its `CameraInfo` says, less the header.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraDescription {
    pub intrinsics: PinholeIntrinsics,
    pub depth_scale_m: f64,
    pub range: RangeLimits,
    pub mount: CameraMount,
    pub distortion_model: String,
    pub distortion: Vec<f64>,
    /// The rate the camera publishes at.
    pub rate_hz: f64,
}

impl CameraDescription {
    pub fn camera_info(&self, header: Header, camera_id: &str) -> CameraInfo {
        CameraInfo {
            header,
            camera_id: camera_id.to_owned(),
            intrinsics: intrinsics_to_wire(&self.intrinsics),
            distortion_model: self.distortion_model.clone(),
            distortion: self.distortion.clone(),
            depth_scale_m: self.depth_scale_m,
            min_range_m: self.range.min_m as f32,
            max_range_m: self.range.max_m as f32,
            rate_hz: self.rate_hz as f32,
            mount: mount_to_wire(&self.mount),
        }
    }
}

/// A step's IK verdict as the wire's.
pub fn ik_outcome_to_wire(kind: IkOutcomeKind) -> IkOutcome {
    match kind {
        IkOutcomeKind::Ok => IkOutcome::Ok,
        IkOutcomeKind::Unreachable => IkOutcome::Unreachable,
        IkOutcomeKind::Collision => IkOutcome::Collision,
        IkOutcomeKind::JointLimit => IkOutcome::JointLimit,
        IkOutcomeKind::DidNotConverge => IkOutcome::DidNotConverge,
        IkOutcomeKind::NotRun => IkOutcome::NotRun,
    }
}

/// The wire's IK verdict as the domain's.
pub fn ik_outcome_from_wire(outcome: IkOutcome) -> IkOutcomeKind {
    match outcome {
        IkOutcome::Ok => IkOutcomeKind::Ok,
        IkOutcome::Unreachable => IkOutcomeKind::Unreachable,
        IkOutcome::Collision => IkOutcomeKind::Collision,
        IkOutcome::JointLimit => IkOutcomeKind::JointLimit,
        IkOutcome::DidNotConverge => IkOutcomeKind::DidNotConverge,
        IkOutcome::NotRun => IkOutcomeKind::NotRun,
    }
}

/// Why a joint state does not fit the model.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum JointMismatch {
    #[error("joint state of robot {robot:?} has no joint {joint:?}")]
    MissingJoint { robot: String, joint: String },
}

/// A joint state's values in a model's joint order.
#[derive(Debug, Clone, PartialEq)]
pub struct JointsInOrder {
    pub positions: Vec<f64>,
    /// Zero for a joint whose velocity the state does not carry.
    pub velocities: Vec<f64>,
}

/// A joint state's positions and velocities in `names`' order (the model's), or which joint
/// is missing. Joints the model does not name are ignored.
pub fn joints_in_order(
    state: &JointState,
    names: &[String],
) -> Result<JointsInOrder, JointMismatch> {
    let mut joints = JointsInOrder {
        positions: Vec::with_capacity(names.len()),
        velocities: Vec::with_capacity(names.len()),
    };
    for name in names {
        let i = state
            .joint_names
            .iter()
            .position(|n| n == name)
            .ok_or_else(|| JointMismatch::MissingJoint {
                robot: state.robot_id.clone(),
                joint: name.clone(),
            })?;
        joints.positions.push(state.positions[i]);
        joints
            .velocities
            .push(state.velocities.get(i).copied().unwrap_or(0.0));
    }
    Ok(joints)
}

/// What a camera's detector found in one frame, ready for the wire: the markers it read and
/// the target's pose fused from them (`None`: the target was not found).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MarkerReport {
    pub markers: Vec<Marker>,
    pub camera_from_target: Option<Isometry3<f64>>,
}

impl MarkerReport {
    /// The report as a `MarkerDetections` message; `detect_us` is the detector's time (a
    /// non-finite or negative one is sent as 0).
    pub fn to_message(&self, header: Header, camera_id: &str, detect_us: f32) -> MarkerDetections {
        MarkerDetections {
            header,
            camera_id: camera_id.to_owned(),
            markers: self.markers.clone(),
            camera_from_target: self.camera_from_target,
            detect_us: if detect_us.is_finite() {
                detect_us.max(0.0)
            } else {
                0.0
            },
        }
    }
}

/// Why a map cannot be put on the wire.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MapToWireError {
    #[error(
        "the map's grid of {dims:?} voxels has a side of 0 or over the wire's {max} (a voxel index is a u16)"
    )]
    UnsupportedGrid { dims: [usize; 3], max: u32 },
    #[error("an occupancy snapshot of {dims:?} cells holds {len} bytes")]
    SizeMismatch { dims: [u32; 3], len: usize },
}

/// The grid a list of occupied voxels is in.
#[derive(Debug, Clone, Copy)]
struct Grid {
    dims: [u32; 3],
    voxel_size_m: f64,
    first_center_m: Vector3<f64>,
}

impl Grid {
    fn new(
        dims: [usize; 3],
        voxel_size_m: f64,
        first_center_m: Vector3<f64>,
    ) -> Result<Self, MapToWireError> {
        let side = |d: usize| {
            u32::try_from(d)
                .ok()
                .filter(|&d| (1..=WireOccupancyMap::MAX_DIM).contains(&d))
        };
        match (side(dims[0]), side(dims[1]), side(dims[2])) {
            (Some(x), Some(y), Some(z)) => Ok(Self {
                dims: [x, y, z],
                voxel_size_m,
                first_center_m,
            }),
            _ => Err(MapToWireError::UnsupportedGrid {
                dims,
                max: WireOccupancyMap::MAX_DIM,
            }),
        }
    }
}

/// A voxel packed as `z << 32 | y << 16 | x`: packed keys sort in grid order.
fn pack(x: u32, y: u32, z: u32) -> u64 {
    u64::from(z) << 32 | u64::from(y) << 16 | u64::from(x)
}

/// The message for the occupied voxels `keys` (packed, every one of the grid's), cut to
/// `max_voxels` as [`occupancy_map_to_wire`] says.
fn voxels_to_wire(
    mut keys: Vec<u64>,
    grid: Grid,
    header: Header,
    planner_id: &str,
    max_voxels: usize,
    keep_nearest_to: &Point3<f64>,
) -> WireOccupancyMap {
    let total = keys.len();
    let limit = max_voxels.min(WireOccupancyMap::MAX_VOXELS);
    if total > limit {
        // The voxel holding the reference point (possibly outside the grid); clamped so
        // that the squares below cannot overflow, and 0 for a point that is not a number.
        let g = (keep_nearest_to.coords - grid.first_center_m) / grid.voxel_size_m;
        let reference = [g.x, g.y, g.z].map(|v| (v + 0.5).floor().clamp(-1e9, 1e9) as i64);
        let distance = |key: u64| -> i64 {
            [key & 0xffff, (key >> 16) & 0xffff, key >> 32]
                .iter()
                .zip(&reference)
                .map(|(&k, &r)| (k as i64 - r).pow(2))
                .sum()
        };
        let mut ranked: Vec<(i64, u64)> = keys.iter().map(|&k| (distance(k), k)).collect();
        if limit == 0 {
            ranked.clear();
        } else {
            ranked.select_nth_unstable(limit - 1);
            ranked.truncate(limit);
        }
        keys = ranked.into_iter().map(|(_, k)| k).collect();
    }
    keys.sort_unstable();
    WireOccupancyMap {
        header,
        planner_id: planner_id.to_owned(),
        voxel_size_m: grid.voxel_size_m,
        origin: grid.first_center_m,
        dims: grid.dims,
        occupied: keys
            .into_iter()
            .map(|k| Voxel::new(k as u16, (k >> 16) as u16, (k >> 32) as u16))
            .collect(),
        occupied_total: u32::try_from(total).unwrap_or(u32::MAX),
    }
}

/// The occupied voxels of `map` as the wire's [`WireOccupancyMap`], for viewers.
///
/// At most `max_voxels` are listed (and never more than [`WireOccupancyMap::MAX_VOXELS`]);
/// `occupied_total` is the real count. When there are more, the ones kept are the
/// `max_voxels` nearest to `keep_nearest_to` (the arm's base: what matters to the arm is
/// near it), by the exact squared distance in voxels from the voxel that holds that point,
/// ties broken by grid index: the same map always gives the same subset. The list is in
/// grid order (z, then y, then x), whatever order the map stores its voxels in.
///
/// The header's frame should be the world's ([`WORLD_FRAME`]): the map is in the world.
/// This scans every allocated block of the map (about half a millisecond for the shipped
/// 5 cm box, ten times that at 2 cm: `cargo bench -p sightline-wire --bench
/// occupancy_map`); a caller on a control thread takes an [`OccupancySnapshot`] instead.
pub fn occupancy_map_to_wire(
    map: &OccupancyMap,
    header: Header,
    planner_id: &str,
    max_voxels: usize,
    keep_nearest_to: &Point3<f64>,
) -> Result<WireOccupancyMap, MapToWireError> {
    let d = map.dims();
    let r = map.resolution_m();
    let grid = Grid::new(
        [d[0] as usize, d[1] as usize, d[2] as usize],
        r,
        map.origin_m().coords + Vector3::repeat(0.5 * r),
    )?;
    let mut keys: Vec<u64> = Vec::new();
    map.for_each_occupied(|k: VoxelKey| keys.push(pack(k.x, k.y, k.z)));
    Ok(voxels_to_wire(
        keys,
        grid,
        header,
        planner_id,
        max_voxels,
        keep_nearest_to,
    ))
}

/// A dense copy of the planner's occupancy, as its distance field holds it
/// ([`SignedDistanceField::occupied_grid`]): taken on the control thread in one copy of a
/// byte a cell (a quarter of a megabyte for the shipped 5 cm box), turned into the message
/// elsewhere. [`to_wire`](Self::to_wire) gives what [`occupancy_map_to_wire`] gives for
/// the map the field was last updated from.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct OccupancySnapshot {
    pub dims: [u32; 3],
    pub voxel_size_m: f64,
    /// World position of cell (0, 0, 0)'s centre.
    pub first_center_m: Vector3<f64>,
    /// 1 for an occupied cell, 0 otherwise; x fastest.
    pub occupied: Vec<u8>,
}

impl OccupancySnapshot {
    /// Copies `sdf`'s occupancy, reusing this snapshot's allocation.
    pub fn copy_from(&mut self, sdf: &SignedDistanceField) -> Result<(), MapToWireError> {
        let grid = Grid::new(sdf.dims(), sdf.resolution_m(), sdf.first_center_m())?;
        self.dims = grid.dims;
        self.voxel_size_m = grid.voxel_size_m;
        self.first_center_m = grid.first_center_m;
        self.occupied.clear();
        self.occupied.extend_from_slice(sdf.occupied_grid());
        Ok(())
    }

    /// The snapshot's occupied voxels as the wire's map, cut to `max_voxels` as
    /// [`occupancy_map_to_wire`] says.
    pub fn to_wire(
        &self,
        header: Header,
        planner_id: &str,
        max_voxels: usize,
        keep_nearest_to: &Point3<f64>,
    ) -> Result<WireOccupancyMap, MapToWireError> {
        let [nx, ny, nz] = self.dims.map(|d| d as usize);
        let grid = Grid::new([nx, ny, nz], self.voxel_size_m, self.first_center_m)?;
        if nx.checked_mul(ny).and_then(|a| a.checked_mul(nz)) != Some(self.occupied.len()) {
            return Err(MapToWireError::SizeMismatch {
                dims: self.dims,
                len: self.occupied.len(),
            });
        }
        let mut keys = Vec::new();
        for (row, cells) in self.occupied.chunks_exact(nx).enumerate() {
            let (y, z) = ((row % ny) as u32, (row / ny) as u32);
            // Most cells are empty: skip them 32 at a time (an OR without an early exit,
            // which the compiler vectorises).
            for (chunk_index, chunk) in cells.chunks(32).enumerate() {
                if chunk.iter().fold(0u8, |any, &c| any | c) == 0 {
                    continue;
                }
                for (i, _) in chunk.iter().enumerate().filter(|(_, c)| **c != 0) {
                    keys.push(pack((chunk_index * 32 + i) as u32, y, z));
                }
            }
        }
        Ok(voxels_to_wire(
            keys,
            grid,
            header,
            planner_id,
            max_voxels,
            keep_nearest_to,
        ))
    }
}

#[cfg(test)]
mod tests {
    use sightline_schemas::BridgeMode;

    use super::*;

    #[test]
    fn joints_are_taken_by_name_in_the_model_order() {
        let state = JointState {
            header: Header::new(1, 1, "iiwa_link_0"),
            robot_id: "iiwa".into(),
            joint_names: vec!["b".into(), "a".into(), "extra".into()],
            positions: vec![2.0, 1.0, 9.0],
            velocities: vec![0.5],
            mode: BridgeMode::Running,
            fault_reason: String::new(),
            last_command_seq: 0,
            commands_accepted: 0,
            commands_dropped: 0,
        };
        let names = vec!["a".to_owned(), "b".to_owned()];
        assert_eq!(
            joints_in_order(&state, &names),
            Ok(JointsInOrder {
                positions: vec![1.0, 2.0],
                velocities: vec![0.0, 0.5],
            })
        );
        let missing = vec!["a".to_owned(), "c".to_owned()];
        assert!(matches!(
            joints_in_order(&state, &missing),
            Err(JointMismatch::MissingJoint { joint, .. }) if joint == "c"
        ));
    }

    #[test]
    fn mounts_codecs_intrinsics_and_ik_verdicts_round_trip() {
        for mount in [
            CameraMount::World {
                world_from_camera: Isometry3::translation(0.6, 1.3, 2.0),
            },
            CameraMount::RobotLink {
                link: "camera_optical_frame".into(),
                link_from_camera: Isometry3::translation(0.0, 0.0, 0.01),
            },
        ] {
            assert_eq!(mount_from_wire(&mount_to_wire(&mount)), mount);
        }
        for codec in [Codec::Raw, Codec::Rvl, Codec::Zstd, Codec::RvlZstd] {
            assert_eq!(codec_from_wire(codec_to_wire(codec)), codec);
        }
        let k = PinholeIntrinsics::from_horizontal_fov(640, 480, 70f64.to_radians());
        assert_eq!(intrinsics_from_wire(&intrinsics_to_wire(&k)), k);
        for kind in [
            IkOutcomeKind::Ok,
            IkOutcomeKind::Unreachable,
            IkOutcomeKind::Collision,
            IkOutcomeKind::JointLimit,
            IkOutcomeKind::DidNotConverge,
            IkOutcomeKind::NotRun,
        ] {
            assert_eq!(ik_outcome_from_wire(ik_outcome_to_wire(kind)), kind);
        }
    }
}
