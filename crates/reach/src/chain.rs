//! Which robot and chain a map belongs to, and where the chain's reach ends.

use nalgebra::{Point3, Vector3};
use sightline_robot::RobotModel;

/// FNV-1a, 64 bits. Used for the chain hash, the build-configuration hash and the file
/// checksum: each step `h ↦ (h ⊕ b)·p` is a bijection of `h`, so changing any single byte
/// of the input always changes the result (a flipped bit is always caught).
#[derive(Debug, Clone, Copy)]
pub struct Fnv64(u64);

impl Default for Fnv64 {
    fn default() -> Self {
        Self(0xcbf2_9ce4_8422_2325)
    }
}

impl Fnv64 {
    pub fn bytes(&mut self, bytes: &[u8]) -> &mut Self {
        for &b in bytes {
            self.0 ^= u64::from(b);
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
        self
    }

    /// A length-prefixed byte string (so that concatenations cannot collide).
    pub fn field(&mut self, bytes: &[u8]) -> &mut Self {
        self.bytes(&(bytes.len() as u64).to_le_bytes()).bytes(bytes)
    }

    pub fn f64(&mut self, v: f64) -> &mut Self {
        self.bytes(&v.to_bits().to_le_bytes())
    }

    pub fn u64(&mut self, v: u64) -> &mut Self {
        self.bytes(&v.to_le_bytes())
    }

    pub fn finish(&self) -> u64 {
        self.0
    }
}

/// The identity a map is built for: the robot's name, the chain's base and tip, and a hash
/// of the URDF text, the base and tip names, and the model data the map depends on (joint
/// limits, collision capsules and the self-collision pairs, which a robot configuration
/// file can change without touching the URDF).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChainId {
    pub robot_name: String,
    pub base_link: String,
    pub tip_link: String,
    pub hash: u64,
}

impl ChainId {
    /// The identity of `model`, loaded from `urdf_text`.
    pub fn new(urdf_text: &str, model: &RobotModel) -> Self {
        let mut h = Fnv64::default();
        h.field(b"sightline-reach chain v1")
            .field(urdf_text.as_bytes())
            .field(model.base_link().as_bytes())
            .field(model.tip_link().as_bytes())
            .u64(model.dof() as u64);
        for limit in model.joint_limits() {
            h.field(limit.joint.as_bytes())
                .f64(limit.lower)
                .f64(limit.upper);
        }
        h.u64(model.capsules().len() as u64);
        for c in model.capsules() {
            let k = &c.capsule_in_link;
            h.u64(c.link as u64);
            for v in [k.a.x, k.a.y, k.a.z, k.b.x, k.b.y, k.b.z, k.radius_m] {
                h.f64(v);
            }
        }
        h.u64(model.self_collision_pairs().len() as u64);
        for [i, j] in model.self_collision_pairs() {
            h.u64(*i as u64).u64(*j as u64);
        }
        Self {
            robot_name: model.robot_name().to_owned(),
            base_link: model.base_link().to_owned(),
            tip_link: model.tip_link().to_owned(),
            hash: h.finish(),
        }
    }

    /// The shipped iiwa (`sightline_robot::iiwa14::model()`).
    pub fn iiwa14(model: &RobotModel) -> Self {
        Self::new(sightline_robot::iiwa14::URDF, model)
    }
}

/// The chain's "shoulder" and an upper bound on the tip's distance from it.
///
/// The shoulder `c` is the point of the first movable joint's axis nearest to the second
/// joint's origin (the iiwa's shoulder, 0.36 m above its base). Rotating the first joint
/// keeps every point of its axis fixed, and each link keeps its joint origin and the next
/// joint's origin a fixed distance apart, so by the triangle inequality the tip stays
/// within `|o₂ − c| + Σ |o_{k+1} − o_k| + |tip − o_n|` of `c`, whatever the joints. A cell
/// centre farther than that is out of reach: the builder skips it and it scores 0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReachBound {
    pub shoulder_in_base: Point3<f64>,
    /// `f64::INFINITY` for a chain with a prismatic joint (no bound from this argument).
    pub reach_m: f64,
}

impl ReachBound {
    pub fn of(model: &RobotModel) -> Self {
        let zeros = vec![0.0; model.dof()];
        let poses = match model.fk_all_vec(&zeros) {
            Ok(p) => p,
            Err(_) => {
                return Self {
                    shoulder_in_base: Point3::origin(),
                    reach_m: f64::INFINITY,
                };
            }
        };
        let links = model.links();
        let tip = model.tip_index();
        let movable = model.driven_links_to_tip();
        let tip_point = Point3::from(poses[tip].translation.vector);
        let Some(&first) = movable.first() else {
            return Self {
                shoulder_in_base: tip_point,
                reach_m: 0.0,
            };
        };
        let prismatic = movable.iter().any(|&i| {
            links[i]
                .joint
                .as_ref()
                .is_some_and(|j| !j.kind.is_rotational())
        });
        let origin = |i: usize| Point3::from(poses[i].translation.vector);
        if prismatic {
            return Self {
                shoulder_in_base: origin(first),
                reach_m: f64::INFINITY,
            };
        }
        let mut points: Vec<Point3<f64>> = movable.iter().map(|&i| origin(i)).collect();
        points.push(tip_point);
        // The first axis in the base frame.
        let axis: Vector3<f64> = links[first]
            .joint
            .as_ref()
            .map(|j| poses[first].rotation * j.axis.into_inner())
            .unwrap_or_else(Vector3::z);
        let o1 = points[0];
        let next = points[1];
        let shoulder = o1 + axis * (next - o1).dot(&axis);
        let reach_m = (next - shoulder).norm()
            + points[1..]
                .windows(2)
                .map(|w| (w[1] - w[0]).norm())
                .sum::<f64>();
        Self {
            shoulder_in_base: shoulder,
            reach_m,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Isometry3;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use sightline_robot::iiwa14;

    #[test]
    fn iiwa_shoulder_and_reach() {
        let model = iiwa14::model().unwrap();
        let bound = ReachBound::of(&model);
        assert!((bound.shoulder_in_base - Point3::new(0.0, 0.0, 0.36)).norm() < 1e-9);
        // 0.42 + 0.40 + 0.126 m to the flange, plus the camera's offset from it.
        assert!(
            bound.reach_m > 0.946 && bound.reach_m < 1.0,
            "{}",
            bound.reach_m
        );
    }

    #[test]
    fn no_configuration_exceeds_the_reach_bound() {
        let model = iiwa14::model().unwrap();
        let bound = ReachBound::of(&model);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut farthest: f64 = 0.0;
        for _ in 0..20_000 {
            let q: Vec<f64> = model
                .joint_limits()
                .iter()
                .map(|l| rng.random_range(l.lower..=l.upper))
                .collect();
            let tip: Isometry3<f64> = model.base_from_tip(&q).unwrap();
            let d = (Point3::from(tip.translation.vector) - bound.shoulder_in_base).norm();
            farthest = farthest.max(d);
        }
        assert!(farthest <= bound.reach_m + 1e-9);
        // ... and the bound is nearly attained (the arm stretched out).
        assert!(
            farthest > bound.reach_m - 0.05,
            "{farthest} vs {}",
            bound.reach_m
        );
    }

    #[test]
    fn chain_hash_depends_on_text_and_chain() {
        let model = iiwa14::model().unwrap();
        let id = ChainId::iiwa14(&model);
        assert_eq!(id, ChainId::iiwa14(&model));
        let edited = format!("{} ", iiwa14::URDF);
        assert_ne!(id.hash, ChainId::new(&edited, &model).hash);
        let flange = sightline_robot::RobotModel::from_urdf_str(
            iiwa14::URDF,
            "iiwa",
            None,
            &sightline_robot::LoadOptions {
                config: iiwa14::config().unwrap(),
                ..sightline_robot::LoadOptions::chain(iiwa14::BASE_LINK, iiwa14::FLANGE_LINK)
            },
        )
        .unwrap();
        let other = ChainId::iiwa14(&flange);
        assert_ne!(id.hash, other.hash);
        assert_eq!(other.tip_link, iiwa14::FLANGE_LINK);
    }

    #[test]
    fn fnv_catches_every_single_byte_change() {
        let data: Vec<u8> = (0..64u8).collect();
        let reference = Fnv64::default().bytes(&data).finish();
        for i in 0..data.len() {
            for bit in 0..8 {
                let mut d = data.clone();
                d[i] ^= 1 << bit;
                assert_ne!(Fnv64::default().bytes(&d).finish(), reference);
            }
        }
    }
}
