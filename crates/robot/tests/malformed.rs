//! Untrusted URDF text: loading is total. Mutated and truncated descriptions load or fail with
//! an error value, never a panic, and a model that loads gives finite kinematics.

#![allow(clippy::unwrap_used)]

mod common;

use common::Lcg;
use nalgebra::Isometry3;
use sightline_robot::{CollisionRequirement, LoadOptions, RobotModel, iiwa14};

const REPLACEMENTS: [&str; 12] = [
    "nan", "inf", "-inf", "-1", "0", "1e308", "\"", "<", "/>", "", "revolute", "floating",
];

fn mutate(text: &str, rng: &mut Lcg) -> String {
    let mut s = text.to_owned();
    for _ in 0..1 + (rng.next() * 4.0) as usize {
        let at = (rng.next() * s.len() as f64) as usize;
        let at = (0..=at).rev().find(|&i| s.is_char_boundary(i)).unwrap_or(0);
        match (rng.next() * 4.0) as usize {
            0 => s.truncate(at),
            1 => {
                let end = (at + 1 + (rng.next() * 20.0) as usize).min(s.len());
                let end = (end..=s.len())
                    .find(|&i| s.is_char_boundary(i))
                    .unwrap_or(s.len());
                s.replace_range(at..end, "");
            }
            _ => {
                let pick = REPLACEMENTS
                    [(rng.next() * REPLACEMENTS.len() as f64) as usize % REPLACEMENTS.len()];
                s.insert_str(at, pick);
            }
        }
    }
    s
}

#[test]
fn mutated_urdfs_load_or_fail_without_panicking_and_never_give_nan() {
    let options = LoadOptions {
        use_ros_package_path: false,
        collision: CollisionRequirement::Optional,
        ..LoadOptions::default()
    };
    let mut rng = Lcg(1234);
    let (mut loaded, mut failed) = (0, 0);
    for _ in 0..400 {
        let text = mutate(iiwa14::URDF, &mut rng);
        match RobotModel::from_urdf_str(&text, "mutated", None, &options) {
            Ok(model) => {
                loaded += 1;
                let q = vec![0.1; model.dof()];
                let mut poses = vec![Isometry3::identity(); model.num_links()];
                if model.fk_all(&q, &mut poses).is_ok() {
                    for pose in &poses {
                        assert!(
                            pose.translation.vector.iter().all(|v| v.is_finite()),
                            "{text}"
                        );
                        assert!(pose.rotation.coords.iter().all(|v| v.is_finite()), "{text}");
                    }
                }
                for lc in model.capsules() {
                    assert!(lc.capsule_in_link.radius_m.is_finite(), "{text}");
                }
            }
            Err(error) => {
                failed += 1;
                assert!(!error.to_string().is_empty());
            }
        }
    }
    // Both outcomes occur: the mutations reach past the XML parser.
    assert!(
        loaded > 10 && failed > 10,
        "loaded {loaded}, failed {failed}"
    );
}
