//! Development probe: runs one operation N times on the synthetic room so that an
//! instruction counter (e.g. `valgrind --tool=callgrind`) can compare variants on a loaded
//! machine. `probe OP N`, OP ∈ none, rvl_encode, rvl_decode, fuse, sdf.

use sightline_perception::synthetic::{self, RenderOptions};
use sightline_perception::*;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let op = args.get(1).map_or("none", String::as_str).to_owned();
    let n: usize = args.get(2).and_then(|v| v.parse().ok()).unwrap_or(1);
    let k = synthetic::camera_intrinsics();
    let cams = synthetic::scenario_cameras();
    let scene = synthetic::room(0.3);
    let depths: Vec<_> = cams
        .iter()
        .map(|p| synthetic::render(&scene, &k, p, &RenderOptions::default()))
        .collect();
    let mut map = OccupancyMap::new(MapConfig::default())?;
    let ex = Exclusion {
        robot_capsules_in_world: &scene.robot,
        robot_margin_m: 0.05,
        target: None,
    };
    let frames: Vec<_> = depths
        .iter()
        .zip(cams)
        .map(|(d, pose)| CameraFrame {
            depth: d,
            intrinsics: &k,
            world_from_camera: pose,
            range: RangeLimits::default(),
        })
        .collect();
    map.integrate(&frames, &ex)?;
    let mut sdf = SignedDistanceField::new(&map, SdfConfig::default())?;
    let mut enc = DepthEncoder::new(1)?;
    let mut dec = DepthDecoder::new()?;
    let mut payload = Vec::new();
    enc.encode_into(DepthCodec::Rvl, depths[1].pixels(), &mut payload)?;
    let mut out = vec![0u16; depths[1].pixels().len()];
    let mut best = f64::INFINITY;
    let mut times = Vec::new();
    for _ in 0..n {
        let t = std::time::Instant::now();
        match op.as_str() {
            "rvl_encode" => enc.encode_into(DepthCodec::Rvl, depths[1].pixels(), &mut payload)?,
            "rvl_decode" => dec.decode_into(DepthCodec::Rvl, &payload, &mut out)?,
            "fuse" => {
                map.integrate(&frames, &ex)?;
            }
            "sdf" => sdf.update(&map)?,
            _ => {}
        }
        let dt = t.elapsed().as_secs_f64() * 1e3;
        best = best.min(dt);
        times.push(dt);
    }
    times.sort_by(f64::total_cmp);
    if !times.is_empty() {
        println!("min {best:.3} ms, median {:.3} ms", times[times.len() / 2]);
    }
    println!(
        "{op} x{n}: payload {} bytes, occupied {}",
        payload.len(),
        sdf.occupied_cells()
    );
    Ok(())
}
