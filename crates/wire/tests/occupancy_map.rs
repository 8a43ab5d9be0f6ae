//! The planner's occupancy map on the wire: every occupied voxel while they fit, the
//! nearest to the arm's base when they do not, the real count either way, and voxel
//! centres that are the map's own; a dense snapshot of the distance field's occupancy gives
//! the same message as the map.

#![allow(clippy::unwrap_used)] // test helpers: a failure is a failed test

use std::collections::BTreeSet;

use nalgebra::Point3;
use sightline_perception::{MapConfig, OccupancyMap, SdfConfig, SignedDistanceField, VoxelKey};
use sightline_schemas::{Header, OccupancyMap as WireOccupancyMap, WireMessage};
use sightline_wire::{MapToWireError, OccupancySnapshot, WORLD_FRAME, occupancy_map_to_wire};

fn map_with(keys: &[VoxelKey]) -> OccupancyMap {
    let mut map = OccupancyMap::new(MapConfig::default()).unwrap();
    for &key in keys {
        map.apply_observation(key, true);
    }
    map
}

fn key(x: u32, y: u32, z: u32) -> VoxelKey {
    VoxelKey { x, y, z }
}

fn header() -> Header {
    Header::new(1_000, 3, WORLD_FRAME)
}

/// A 20 × 20 × 5 slab of occupied voxels and a few free ones observed around it.
fn slab() -> Vec<VoxelKey> {
    let mut keys = Vec::new();
    for z in 10..15 {
        for y in 20..40 {
            for x in 5..25 {
                keys.push(key(x, y, z));
            }
        }
    }
    keys
}

#[test]
fn every_occupied_voxel_is_sent_while_they_fit_with_the_maps_centres() {
    let keys = slab();
    let mut map = map_with(&keys);
    // Observed free voxels are not occupied and not sent.
    map.apply_observation(key(0, 0, 0), false);
    let wire =
        occupancy_map_to_wire(&map, header(), "planner-1", 20_000, &Point3::origin()).unwrap();
    assert_eq!(wire.occupied.len(), keys.len());
    assert_eq!(wire.occupied_total as usize, keys.len());
    assert!(wire.is_complete());
    assert_eq!(wire.dims, map.dims());
    assert_eq!(wire.voxel_size_m, map.resolution_m());
    // The message decodes, and its centres are the map's.
    let back = WireOccupancyMap::decode(&wire.encode()).unwrap();
    assert_eq!(back, wire);
    let sent: BTreeSet<(u32, u32, u32)> = back
        .occupied
        .iter()
        .map(|v| (u32::from(v.x), u32::from(v.y), u32::from(v.z)))
        .collect();
    let expected: BTreeSet<(u32, u32, u32)> = keys.iter().map(|k| (k.x, k.y, k.z)).collect();
    assert_eq!(sent, expected);
    for (voxel, centre) in back.occupied.iter().zip(back.voxel_centres()) {
        let k = key(u32::from(voxel.x), u32::from(voxel.y), u32::from(voxel.z));
        assert!((centre - map.center_of(k)).norm() < 1e-9, "{k:?}");
    }
    // In grid order: z, then y, then x.
    let order: Vec<_> = back.occupied.iter().map(|v| (v.z, v.y, v.x)).collect();
    assert!(order.windows(2).all(|w| w[0] < w[1]));
}

#[test]
fn past_the_limit_the_nearest_to_the_reference_are_kept_and_the_total_is_real() {
    let keys = slab();
    let map = map_with(&keys);
    // Nearest to the slab's (x = 5, y = 20, z = 10) corner.
    let corner = map.center_of(key(5, 20, 10));
    let limit = 100;
    let wire = occupancy_map_to_wire(&map, header(), "planner-1", limit, &corner).unwrap();
    assert_eq!(wire.occupied.len(), limit);
    assert_eq!(wire.occupied_total as usize, keys.len());
    assert!(!wire.is_complete());
    let d2 = |x: u16, y: u16, z: u16| {
        (i64::from(x) - 5).pow(2) + (i64::from(y) - 20).pow(2) + (i64::from(z) - 10).pow(2)
    };
    let farthest_kept = wire
        .occupied
        .iter()
        .map(|v| d2(v.x, v.y, v.z))
        .max()
        .unwrap();
    let kept: BTreeSet<_> = wire.occupied.iter().map(|v| (v.x, v.y, v.z)).collect();
    for k in &keys {
        let (x, y, z) = (k.x as u16, k.y as u16, k.z as u16);
        if !kept.contains(&(x, y, z)) {
            assert!(d2(x, y, z) >= farthest_kept, "{k:?} dropped but nearer");
        }
    }
    assert!(kept.contains(&(5, 20, 10)));
    // Deterministic: the same map gives the same message.
    let again = occupancy_map_to_wire(&map, header(), "planner-1", limit, &corner).unwrap();
    assert_eq!(again, wire);
    // And a rebuilt map with the voxels stored in another order gives it too.
    let mut reversed = keys.clone();
    reversed.reverse();
    let other = map_with(&reversed);
    let from_other = occupancy_map_to_wire(&other, header(), "planner-1", limit, &corner).unwrap();
    assert_eq!(from_other, wire);
    WireOccupancyMap::decode(&wire.encode()).unwrap();
}

#[test]
fn limits_of_zero_and_beyond_the_wire_are_bounded() {
    let keys = slab();
    let map = map_with(&keys);
    let none = occupancy_map_to_wire(&map, header(), "p", 0, &Point3::origin()).unwrap();
    assert!(none.occupied.is_empty());
    assert_eq!(none.occupied_total as usize, keys.len());
    WireOccupancyMap::decode(&none.encode()).unwrap();
    let all = occupancy_map_to_wire(&map, header(), "p", usize::MAX, &Point3::origin()).unwrap();
    assert_eq!(all.occupied.len(), keys.len());
    // A reference far outside the box, or not a number, still gives a bounded, valid map.
    for far in [
        Point3::new(1e300, -1e300, 0.0),
        Point3::new(f64::NAN, 0.0, f64::INFINITY),
    ] {
        let wire = occupancy_map_to_wire(&map, header(), "p", 10, &far).unwrap();
        assert_eq!(wire.occupied.len(), 10);
        WireOccupancyMap::decode(&wire.encode()).unwrap();
    }
}

#[test]
fn an_empty_map_is_an_empty_complete_message() {
    let map = map_with(&[]);
    let wire = occupancy_map_to_wire(&map, header(), "p", 10, &Point3::origin()).unwrap();
    assert!(wire.occupied.is_empty());
    assert!(wire.is_complete());
    let origin = map.center_of(key(0, 0, 0));
    assert!((Point3::from(wire.origin) - origin).norm() < 1e-12);
}

fn snapshot_of(map: &OccupancyMap) -> OccupancySnapshot {
    let mut sdf = SignedDistanceField::new(map, SdfConfig::default()).unwrap();
    sdf.update(map).unwrap();
    let mut snapshot = OccupancySnapshot::default();
    snapshot.copy_from(&sdf).unwrap();
    snapshot
}

#[test]
fn a_snapshot_of_the_distance_field_gives_the_maps_message() {
    let mut keys = slab();
    // Voxels on the grid's last row, column and layer too.
    let [dx, dy, dz] = map_with(&[]).dims();
    keys.extend([
        key(dx - 1, dy - 1, dz - 1),
        key(dx - 1, 0, 0),
        key(0, dy - 1, 3),
    ]);
    let map = map_with(&keys);
    let snapshot = snapshot_of(&map);
    assert_eq!(snapshot.dims, map.dims());
    for (limit, reference) in [
        (20_000, Point3::origin()),
        (100, map.center_of(key(5, 20, 10))),
        (0, Point3::origin()),
    ] {
        let from_map =
            occupancy_map_to_wire(&map, header(), "planner-1", limit, &reference).unwrap();
        let from_snapshot = snapshot
            .to_wire(header(), "planner-1", limit, &reference)
            .unwrap();
        assert_eq!(from_snapshot, from_map, "limit {limit}");
    }
    // Copying again reuses the allocation and follows the map.
    let mut snapshot = snapshot;
    let capacity = snapshot.occupied.capacity();
    let smaller = map_with(&keys[..10]);
    let mut sdf = SignedDistanceField::new(&smaller, SdfConfig::default()).unwrap();
    sdf.update(&smaller).unwrap();
    snapshot.copy_from(&sdf).unwrap();
    assert_eq!(snapshot.occupied.capacity(), capacity);
    let wire = snapshot
        .to_wire(header(), "p", 20_000, &Point3::origin())
        .unwrap();
    assert_eq!(wire.occupied_total, 10);
}

#[test]
fn a_snapshot_that_does_not_fit_its_grid_is_an_error() {
    let empty = OccupancySnapshot::default();
    assert!(matches!(
        empty.to_wire(header(), "p", 10, &Point3::origin()),
        Err(MapToWireError::UnsupportedGrid { .. })
    ));
    let mut snapshot = snapshot_of(&map_with(&slab()));
    snapshot.occupied.pop();
    assert!(matches!(
        snapshot.to_wire(header(), "p", 10, &Point3::origin()),
        Err(MapToWireError::SizeMismatch { .. })
    ));
}
