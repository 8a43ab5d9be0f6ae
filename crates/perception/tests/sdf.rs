//! The signed distance field against brute force over the occupied cells.

#![allow(clippy::unwrap_used)] // test helpers: a panic is a failed test

use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sightline_perception::{
    MapConfig, OccupancyMap, SdfConfig, SignedDistanceField, ViewCone, VoxelKey,
};
use sightline_robot::DistanceField;

const R: f64 = 0.05;

fn small_map() -> OccupancyMap {
    OccupancyMap::new(MapConfig {
        workspace_min_m: [0.0, 0.0, 0.0],
        workspace_max_m: [1.2, 1.0, 0.8],
        resolution_m: R,
        ..MapConfig::default()
    })
    .unwrap()
}

/// Random occupied cells: single ones and a few solid blobs, plus some seen-free cells.
fn random_obstacles(map: &mut OccupancyMap, seed: u64) -> Vec<VoxelKey> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let dims = map.dims();
    let mut occupied = Vec::new();
    for _ in 0..25 {
        occupied.push(VoxelKey {
            x: rng.random_range(0..dims[0]),
            y: rng.random_range(0..dims[1]),
            z: rng.random_range(0..dims[2]),
        });
    }
    for _ in 0..3 {
        let (cx, cy, cz) = (
            rng.random_range(2..dims[0] - 6),
            rng.random_range(2..dims[1] - 6),
            rng.random_range(2..dims[2] - 6),
        );
        for dz in 0..5 {
            for dy in 0..4 {
                for dx in 0..6 {
                    occupied.push(VoxelKey {
                        x: cx + dx,
                        y: cy + dy,
                        z: cz + dz,
                    });
                }
            }
        }
    }
    for key in &occupied {
        map.apply_observation(*key, true);
    }
    for _ in 0..200 {
        let key = VoxelKey {
            x: rng.random_range(0..dims[0]),
            y: rng.random_range(0..dims[1]),
            z: rng.random_range(0..dims[2]),
        };
        if !occupied.contains(&key) {
            map.apply_observation(key, false);
        }
    }
    occupied.sort();
    occupied.dedup();
    occupied
}

fn brute_distance(map: &OccupancyMap, occupied: &[VoxelKey], p: &Point3<f64>) -> f64 {
    occupied
        .iter()
        .map(|k| (map.center_of(*k) - p).norm())
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn cell_values_equal_brute_force_nearest_occupied_cell_distance() {
    for seed in 0..4 {
        let mut map = small_map();
        let occupied = random_obstacles(&mut map, seed);
        let mut sdf = SignedDistanceField::new(&map, SdfConfig::default()).unwrap();
        sdf.update(&map).unwrap();
        assert_eq!(sdf.occupied_cells(), occupied.len());
        let dims = map.dims();
        for z in 0..dims[2] {
            for y in 0..dims[1] {
                for x in 0..dims[0] {
                    let key = VoxelKey { x, y, z };
                    let value = sdf
                        .cell_value_m(x as usize, y as usize, z as usize)
                        .unwrap();
                    if occupied.binary_search(&key).is_ok() {
                        assert!(value <= -R / 2.0 + 1e-6, "occupied {key:?} has {value}");
                        continue;
                    }
                    let expected = brute_distance(&map, &occupied, &map.center_of(key)) - R / 2.0;
                    assert!(
                        (value - expected.min(2.0)).abs() < 1e-4,
                        "{key:?}: field {value}, brute force {expected}"
                    );
                }
            }
        }
    }
}

/// Between cell centres the field is the trilinear interpolant of exact values. Against the
/// brute-force distance from the query point to the nearest occupied cell centre (minus
/// half a voxel, the field's surface offset), it is within half a voxel at 99.5 % of points
/// or more; it is never farther than the truth by more than a quarter voxel (the unsafe
/// side: the distance is a minimum of cones, whose interpolant overshoots by at most
/// 0.254 of a voxel), and never nearer by more than 0.6 voxel (where the true distance
/// peaks between two samples, as in a gap two cells wide).
#[test]
fn interpolated_queries_agree_with_brute_force_within_half_a_voxel() {
    let mut worst_over: f64 = 0.0;
    let mut worst_under: f64 = 0.0;
    let mut beyond_half = 0usize;
    let mut total = 0usize;
    for seed in 10..40 {
        let mut map = small_map();
        let occupied = random_obstacles(&mut map, seed);
        let mut sdf = SignedDistanceField::new(&map, SdfConfig::default()).unwrap();
        sdf.update(&map).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut compared = 0;
        while compared < 2000 {
            let p = Point3::new(
                rng.random_range(R / 2.0..1.2 - R / 2.0),
                rng.random_range(R / 2.0..1.0 - R / 2.0),
                rng.random_range(R / 2.0..0.8 - R / 2.0),
            );
            let key = map.key_of(&p).unwrap();
            let expected = brute_distance(&map, &occupied, &p) - R / 2.0;
            if occupied.binary_search(&key).is_ok() {
                // Inside an obstacle the field may be deeper than the centre distance says
                // (penetration), never shallower by more than half a voxel.
                let d = sdf.distance_m(&p);
                assert!(
                    d <= expected + R / 2.0,
                    "{p:?}: {d} inside an occupied cell"
                );
                continue;
            }
            let error = sdf.distance_m(&p) - expected;
            worst_over = worst_over.max(error);
            worst_under = worst_under.max(-error);
            assert!(error <= 0.26 * R, "{p:?}: {error} m farther than the truth");
            assert!(error >= -0.6 * R, "{p:?}: {error} m nearer than the truth");
            beyond_half += usize::from(error.abs() > R / 2.0);
            compared += 1;
            total += 1;
        }
    }
    eprintln!(
        "worst overestimate {worst_over:.4} m, underestimate {worst_under:.4} m, \
         {beyond_half} of {total} beyond half a voxel ({} m)",
        R / 2.0
    );
    assert!(
        beyond_half * 200 <= total,
        "{beyond_half} of {total} beyond half a voxel"
    );
}

#[test]
fn gradients_are_the_derivative_and_point_away_from_obstacles() {
    let mut map = small_map();
    let occupied = random_obstacles(&mut map, 7);
    let mut sdf = SignedDistanceField::new(&map, SdfConfig::default()).unwrap();
    sdf.update(&map).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let h = 1e-6;
    let mut checked = 0;
    let mut near_unit = 0;
    for _ in 0..3000 {
        // Stay inside cells (the interpolant has kinks on cell-centre planes).
        let cell = |n: f64, rng: &mut ChaCha8Rng| {
            (rng.random_range(0..(n / R) as usize - 1) as f64 + 0.5 + rng.random_range(0.05..0.95))
                * R
        };
        let p = Point3::new(
            cell(1.2, &mut rng),
            cell(1.0, &mut rng),
            cell(0.8, &mut rng),
        );
        let (d, g) = sdf.distance_and_gradient(&p);
        let numeric = Vector3::new(
            sdf.distance_m(&(p + Vector3::x() * h)) - sdf.distance_m(&(p - Vector3::x() * h)),
            sdf.distance_m(&(p + Vector3::y() * h)) - sdf.distance_m(&(p - Vector3::y() * h)),
            sdf.distance_m(&(p + Vector3::z() * h)) - sdf.distance_m(&(p - Vector3::z() * h)),
        ) / (2.0 * h);
        assert!(
            (numeric - g).norm() < 1e-4,
            "{p:?}: analytic {g:?}, numeric {numeric:?}"
        );
        let brute = brute_distance(&map, &occupied, &p);
        if brute > 3.0 * R && d < 1.5 {
            checked += 1;
            if (g.norm() - 1.0).abs() < 0.25 {
                near_unit += 1;
            }
            // Pointing away from the nearest obstacle: stepping along it increases distance.
            assert!(sdf.distance_m(&(p + g * 0.01)) > d, "{p:?}: uphill");
        }
    }
    // A distance field has unit slope except near the medial axis between obstacles.
    assert!(checked > 100);
    assert!(
        near_unit * 10 >= checked * 8,
        "{near_unit} of {checked} near unit length"
    );
}

#[test]
fn empty_and_outside_are_far_and_finite() {
    let map = small_map();
    let mut sdf = SignedDistanceField::new(&map, SdfConfig::default()).unwrap();
    sdf.update(&map).unwrap();
    let (d, g) = sdf.distance_and_gradient(&Point3::new(0.5, 0.5, 0.5));
    assert_eq!((d, g), (2.0, Vector3::zeros()));
    assert_eq!(sdf.max_range_m(), 2.0);
    let mut map = small_map();
    map.apply_observation(VoxelKey { x: 0, y: 0, z: 0 }, true);
    sdf.update(&map).unwrap();
    for p in [
        Point3::new(-0.3, -0.2, -0.1),
        Point3::new(50.0, 0.0, 0.0),
        Point3::new(f64::NAN, 0.0, 0.0),
        Point3::new(f64::INFINITY, 0.0, 0.0),
    ] {
        let (d, g) = sdf.distance_and_gradient(&p);
        assert!(
            d.is_finite() && g.iter().all(|v| v.is_finite()),
            "{p:?}: {d} {g:?}"
        );
    }
    let (d, _) = sdf.distance_and_gradient(&Point3::new(-0.3, 0.025, 0.025));
    assert!(
        (d - (0.325 - R / 2.0)).abs() < 1e-6,
        "outside the box along x: {d}"
    );
}

#[test]
fn view_cone_clearance_sees_obstacles_in_the_line_of_sight() {
    let mut map = small_map();
    // A blob in the middle of the box.
    for z in 7..10 {
        for y in 9..12 {
            for x in 11..14 {
                map.apply_observation(VoxelKey { x, y, z }, true);
            }
        }
    }
    let mut sdf = SignedDistanceField::new(&map, SdfConfig::default()).unwrap();
    sdf.update(&map).unwrap();
    let blob_center = Point3::new(0.625, 0.525, 0.425);
    let through = ViewCone {
        apex_in_world: Point3::new(0.1, 0.525, 0.425),
        base_center_in_world: Point3::new(1.15, 0.525, 0.425),
        base_radius_m: 0.05,
    };
    let blocked = sdf.cone_clearance(&through);
    assert!(
        blocked.distance_m < 0.0,
        "the blob cuts the cone: {blocked:?}"
    );
    assert!((blocked.closest_axis_point_in_world - blob_center).norm() < 0.1);

    let beside = ViewCone {
        apex_in_world: Point3::new(0.1, 0.1, 0.1),
        base_center_in_world: Point3::new(1.1, 0.1, 0.1),
        base_radius_m: 0.05,
    };
    let clear = sdf.cone_clearance(&beside);
    assert!(clear.distance_m > 0.2, "{clear:?}");
    // Moving the camera along the gradient increases the clearance.
    let nudged = ViewCone {
        apex_in_world: beside.apex_in_world + clear.gradient_wrt_apex.normalize() * 0.02,
        ..beside
    };
    assert!(sdf.cone_clearance(&nudged).distance_m > clear.distance_m);
    // A wider base never has more clearance.
    let wide = ViewCone {
        base_radius_m: 0.2,
        ..beside
    };
    assert!(sdf.cone_clearance(&wide).distance_m < clear.distance_m);
}
