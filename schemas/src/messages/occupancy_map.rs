use flatbuffers::FlatBufferBuilder;
use nalgebra::{Point3, Vector3};

use super::WireMessage;
use crate::error::WireError;
use crate::fb;
use crate::types::Header;
use crate::validate::{self, Check, vec3_to_fb};

/// One voxel's grid coordinates, each below [`OccupancyMap::dims`] on its axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, PartialOrd, Ord)]
pub struct Voxel {
    pub x: u16,
    pub y: u16,
    pub z: u16,
}

impl Voxel {
    pub fn new(x: u16, y: u16, z: u16) -> Self {
        Self { x, y, z }
    }
}

/// The occupied voxels of a planner's occupancy map, for people and tools to look at.
///
/// Voxel `(x, y, z)` is the cube of side [`voxel_size_m`](Self::voxel_size_m) centred on
/// `origin + voxel_size_m * (x, y, z)` ([`voxel_centre`](Self::voxel_centre)), in the
/// header's frame (the world). The list may be a subset of the map's occupied voxels (the
/// publisher bounds its size); [`occupied_total`](Self::occupied_total) says how many
/// there were. Decoding checks every index against `dims`; it does not look for repeats.
#[derive(Debug, Clone, PartialEq)]
pub struct OccupancyMap {
    pub header: Header,
    pub planner_id: String,
    /// Voxel edge length (m), finite and positive.
    pub voxel_size_m: f64,
    /// Position of voxel (0, 0, 0)'s centre.
    pub origin: Vector3<f64>,
    /// Voxels along x, y and z, each in `1..=`[`MAX_DIM`](Self::MAX_DIM).
    pub dims: [u32; 3],
    /// Occupied voxels, at most [`MAX_VOXELS`](Self::MAX_VOXELS).
    pub occupied: Vec<Voxel>,
    /// How many voxels the map held occupied before the list was cut; at least
    /// `occupied.len()`.
    pub occupied_total: u32,
}

impl OccupancyMap {
    /// Most voxels one message may list.
    pub const MAX_VOXELS: usize = 65_536;
    /// Largest grid side: a voxel index is a `u16`.
    pub const MAX_DIM: u32 = 1 << 16;

    /// The world position of `voxel`'s centre.
    pub fn voxel_centre(&self, voxel: Voxel) -> Point3<f64> {
        Point3::from(
            self.origin
                + Vector3::new(f64::from(voxel.x), f64::from(voxel.y), f64::from(voxel.z))
                    * self.voxel_size_m,
        )
    }

    /// The world positions of the listed voxels' centres, in list order.
    pub fn voxel_centres(&self) -> impl ExactSizeIterator<Item = Point3<f64>> + '_ {
        self.occupied.iter().map(|v| self.voxel_centre(*v))
    }

    /// Whether the list holds every occupied voxel of the map.
    pub fn is_complete(&self) -> bool {
        self.occupied.len() as u64 == u64::from(self.occupied_total)
    }
}

impl WireMessage for OccupancyMap {
    const NAME: &'static str = "OccupancyMap";
    const IDENTIFIER: &'static str = fb::OCCUPANCY_MAP_IDENTIFIER;
    /// [`MAX_VOXELS`](Self::MAX_VOXELS) voxels of 6 bytes, the header, ids and vtables.
    const MAX_BYTES: usize = 6 * Self::MAX_VOXELS + (16 << 10);

    fn write(&self, fbb: &mut FlatBufferBuilder<'_>) {
        let header = self.header.write(fbb);
        let planner_id = fbb.create_string(&self.planner_id);
        let dims = fbb.create_vector(&self.dims);
        let occupied = fbb
            .create_vector_from_iter(self.occupied.iter().map(|v| fb::Voxel::new(v.x, v.y, v.z)));
        let origin = vec3_to_fb(&self.origin);
        let root = fb::OccupancyMap::create(
            fbb,
            &fb::OccupancyMapArgs {
                header: Some(header),
                planner_id: Some(planner_id),
                voxel_size_m: self.voxel_size_m,
                origin: Some(&origin),
                dims: Some(dims),
                occupied: Some(occupied),
                occupied_total: self.occupied_total,
            },
        );
        fb::finish_occupancy_map_buffer(fbb, root);
    }

    fn decode(buf: &[u8]) -> Result<Self, WireError> {
        let check = Check {
            message: Self::NAME,
        };
        let m =
            validate::root::<fb::OccupancyMap>(Self::NAME, Self::IDENTIFIER, Self::MAX_BYTES, buf)?;
        let list = check.required("dims", m.dims())?;
        if list.len() != 3 {
            return Err(check.invalid("dims", format!("has {} entries, not 3", list.len())));
        }
        let mut dims = [0u32; 3];
        for (i, (dim, value)) in dims.iter_mut().zip(list.iter()).enumerate() {
            if value == 0 || value > Self::MAX_DIM {
                return Err(check.invalid(
                    format!("dims[{i}]"),
                    format!("is {value}, outside 1..={}", Self::MAX_DIM),
                ));
            }
            *dim = value;
        }
        let mut occupied = Vec::new();
        if let Some(list) = m.occupied() {
            check.max_len("occupied", list.len(), Self::MAX_VOXELS)?;
            occupied.reserve_exact(list.len());
            for (i, v) in list.iter().enumerate() {
                let voxel = Voxel::new(v.x(), v.y(), v.z());
                let axes = [
                    ("x", voxel.x, dims[0]),
                    ("y", voxel.y, dims[1]),
                    ("z", voxel.z, dims[2]),
                ];
                for (axis, index, dim) in axes {
                    if u32::from(index) >= dim {
                        return Err(check.invalid(
                            format!("occupied[{i}].{axis}"),
                            format!("is {index}, outside the grid's {dim} voxels"),
                        ));
                    }
                }
                occupied.push(voxel);
            }
        }
        let occupied_total = m.occupied_total();
        if (occupied_total as usize) < occupied.len() {
            return Err(check.invalid(
                "occupied_total",
                format!(
                    "is {occupied_total}, fewer than the {} voxels listed",
                    occupied.len()
                ),
            ));
        }
        let cells = dims.iter().map(|&d| u64::from(d)).product::<u64>();
        if u64::from(occupied_total) > cells {
            return Err(check.invalid(
                "occupied_total",
                format!("is {occupied_total}, more than the grid's {cells} voxels"),
            ));
        }
        Ok(Self {
            header: Header::read(check, m.header())?,
            planner_id: check.id("planner_id", m.planner_id())?,
            voxel_size_m: check.positive("voxel_size_m", m.voxel_size_m())?,
            origin: check.vec3("origin", check.required("origin", m.origin())?)?,
            dims,
            occupied,
            occupied_total,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A buffer the typed message cannot write: `dims` with `len` entries.
    fn with_dims(len: usize) -> Vec<u8> {
        let mut fbb = FlatBufferBuilder::new();
        let header = Header::new(1, 0, "world").write(&mut fbb);
        let planner_id = fbb.create_string("planner-1");
        let dims = fbb.create_vector(&vec![4u32; len]);
        let origin = fb::Vec3::new(0.0, 0.0, 0.0);
        let root = fb::OccupancyMap::create(
            &mut fbb,
            &fb::OccupancyMapArgs {
                header: Some(header),
                planner_id: Some(planner_id),
                voxel_size_m: 0.05,
                origin: Some(&origin),
                dims: Some(dims),
                occupied: None,
                occupied_total: 0,
            },
        );
        fb::finish_occupancy_map_buffer(&mut fbb, root);
        fbb.finished_data().to_vec()
    }

    #[test]
    fn dims_must_have_three_entries() {
        assert!(OccupancyMap::decode(&with_dims(3)).is_ok());
        for len in [0, 2, 4] {
            match OccupancyMap::decode(&with_dims(len)) {
                Err(WireError::Invalid { field, .. }) => assert_eq!(field, "dims"),
                other => panic!("dims of {len} entries: {other:?}"),
            }
        }
    }

    #[test]
    fn an_absent_voxel_list_is_an_empty_map() {
        let map = OccupancyMap::decode(&with_dims(3)).unwrap();
        assert!(map.occupied.is_empty());
        assert!(map.is_complete());
    }
}
