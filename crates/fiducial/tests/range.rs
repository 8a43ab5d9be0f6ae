//! Detection range of the scenario's small target (a 0.08 m cube: 0.064 m tags), with the
//! wrist camera (640x480, 70°): found out of 8 poses per distance and angle.

#![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

use nalgebra::Vector3;
use sightline_fiducial::*;
#[test]
fn scenario_cube_tags_are_found_to_1_m_at_60_deg_with_decimation_1_and_30_deg_with_2() {
    let camera =
        CameraIntrinsics::from_fov(640, 480, 70f64.to_radians(), 55f64.to_radians()).unwrap();
    for dec in [2.0f32, 1.0] {
        let mut det = Detector::new(DetectorConfig {
            decimation: dec,
            ..DetectorConfig::default()
        })
        .unwrap();
        for d in [0.5f64, 1.0, 1.5, 2.0] {
            let mut row = String::new();
            for off in [0.0f64, 30.0, 45.0, 60.0] {
                let mut found = 0;
                for k in 0..8u32 {
                    let truth = facing_camera(
                        &Vector3::new(0.02 * k as f64 - 0.07, 0.01, d),
                        off.to_radians(),
                        0.8 * k as f64,
                        0.5 * k as f64,
                    );
                    let img = render_tag(
                        &camera,
                        TagFamily::Tag36h11,
                        k,
                        0.064,
                        &truth,
                        &RenderOptions {
                            seed: k as u64,
                            ..RenderOptions::default()
                        },
                    )
                    .unwrap();
                    if det.detect(&img).unwrap().iter().any(|x| x.id == k) {
                        found += 1;
                    }
                }
                row += &format!(" {off}°: {found}/8");
                if d <= 0.5 || (d <= 1.0 && (dec == 1.0 || off <= 30.0)) {
                    assert_eq!(found, 8, "decimation {dec}, {d} m, {off}°");
                }
            }
            println!("dec {dec} 0.064 m tag at {d} m:{row}");
        }
    }
}
