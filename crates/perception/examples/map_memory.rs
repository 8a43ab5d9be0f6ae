//! Prints the map's memory for the scenario workspace at 5 cm and 2 cm after fusing a
//! sequence of synthetic two-camera frames (the observed space), next to the bound with
//! every block allocated, and a rough per-step timing (use the Criterion benches for
//! figures). Run: `cargo run --release -p sightline-perception --example map_memory`.

use std::time::Instant;

use sightline_perception::synthetic::{self, RenderOptions};
use sightline_perception::{
    CameraFrame, Exclusion, MapConfig, OccupancyMap, RangeLimits, SdfConfig, SignedDistanceField,
};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let intrinsics = synthetic::camera_intrinsics();
    let cameras = synthetic::scenario_cameras();
    let steps = 40;
    let mut frames = Vec::new();
    for step in 0..steps {
        let scene = synthetic::room(step as f64 * 0.05);
        let depths: Vec<_> = cameras
            .iter()
            .map(|pose| synthetic::render(&scene, &intrinsics, pose, &RenderOptions::default()))
            .collect();
        frames.push((scene, depths));
    }
    for resolution_m in [0.05, 0.02] {
        let config = MapConfig {
            resolution_m,
            ..MapConfig::default()
        };
        let mut map = OccupancyMap::new(config)?;
        let mut sdf = SignedDistanceField::new(&map, SdfConfig::default())?;
        let mut fuse_s = Vec::new();
        let mut sdf_s = Vec::new();
        for (scene, depths) in &frames {
            let views: Vec<_> = depths
                .iter()
                .zip(&cameras)
                .map(|(depth, pose)| CameraFrame {
                    depth,
                    intrinsics: &intrinsics,
                    world_from_camera: *pose,
                    range: RangeLimits::default(),
                })
                .collect();
            let exclusion = Exclusion {
                robot_capsules_in_world: &scene.robot,
                robot_margin_m: 0.05,
                target: None,
            };
            let t = Instant::now();
            map.integrate(&views, &exclusion)?;
            fuse_s.push(t.elapsed().as_secs_f64());
            let t = Instant::now();
            sdf.update(&map)?;
            sdf_s.push(t.elapsed().as_secs_f64());
        }
        let dims = map.dims();
        let all_blocks: usize = dims.iter().map(|&d| d.div_ceil(8) as usize).product();
        fuse_s.sort_by(f64::total_cmp);
        sdf_s.sort_by(f64::total_cmp);
        println!(
            "resolution {:.2} m: grid {}x{}x{}, {} of {} blocks allocated, map {:.2} MiB \
             (all blocks: {:.2} MiB; frame scratch {:.2} MiB), dense SDF {:.2} MiB, \
             occupied {} cells; rough median fuse {:.2} ms, sdf {:.2} ms",
            resolution_m,
            dims[0],
            dims[1],
            dims[2],
            map.allocated_blocks(),
            all_blocks,
            map.memory_bytes() as f64 / 1048576.0,
            (all_blocks * (OccupancyMap::bytes_per_block() + 4)) as f64 / 1048576.0,
            map.scratch_bytes() as f64 / 1048576.0,
            sdf.memory_bytes() as f64 / 1048576.0,
            sdf.occupied_cells(),
            fuse_s[fuse_s.len() / 2] * 1e3,
            sdf_s[sdf_s.len() / 2] * 1e3,
        );
    }
    Ok(())
}
