//! Writes a 16-bit greyscale depth PNG of the synthetic room (millimetres), the fixture of
//! `sightline codec bench`'s test:
//! `cargo run -p sightline-perception --example write_depth_png -- OUT.png [WIDTH HEIGHT]`.

use std::io::BufWriter;

use sightline_perception::PinholeIntrinsics;
use sightline_perception::synthetic::{self, RenderOptions};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let out = args
        .get(1)
        .ok_or("usage: write_depth_png OUT.png [WIDTH HEIGHT]")?;
    let width: u32 = args.get(2).map_or(Ok(160), |v| v.parse())?;
    let height: u32 = args.get(3).map_or(Ok(120), |v| v.parse())?;
    let intrinsics = PinholeIntrinsics::from_horizontal_fov(width, height, 70f64.to_radians());
    let [_, external] = synthetic::scenario_cameras();
    let depth = synthetic::render(
        &synthetic::room(0.3),
        &intrinsics,
        &external,
        &RenderOptions::default(),
    );
    let bytes: Vec<u8> = depth
        .pixels()
        .iter()
        .flat_map(|p| p.to_be_bytes())
        .collect();
    let mut encoder = png::Encoder::new(BufWriter::new(std::fs::File::create(out)?), width, height);
    encoder.set_color(png::ColorType::Grayscale);
    encoder.set_depth(png::BitDepth::Sixteen);
    encoder.write_header()?.write_image_data(&bytes)?;
    Ok(())
}
