//! The world of one test: floor, pedestal, the target cube and the moving obstacles, each
//! with a scripted or seeded-random motion.
//!
//! Every random choice comes from the test's seed through [`rng_stream`]: the target and
//! each obstacle draw from their own ChaCha stream, so adding an obstacle never changes the
//! target's path.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector2, Vector3};
use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::scenario::{Case, Range, ScenarioFile};
use crate::shapes::{Body, Shape};

/// Purposes of the random streams drawn from one seed.
#[derive(Debug, Clone, Copy)]
pub enum Stream {
    Target,
    Obstacle(u32),
    /// Depth noise of camera `camera` at step `step`.
    DepthNoise {
        camera: u32,
        step: u32,
    },
    /// Detection pose noise at a step.
    DetectionNoise {
        step: u32,
    },
    /// Frame dropout at a step.
    Dropout {
        step: u32,
    },
}

/// The random stream for one purpose of one test.
pub fn rng_stream(seed: u64, stream: Stream) -> ChaCha8Rng {
    let id: u64 = match stream {
        Stream::Target => 1,
        Stream::Obstacle(i) => (2 << 48) | u64::from(i),
        Stream::DepthNoise { camera, step } => {
            (3 << 48) | (u64::from(camera) << 32) | u64::from(step)
        }
        Stream::DetectionNoise { step } => (4 << 48) | u64::from(step),
        Stream::Dropout { step } => (5 << 48) | u64::from(step),
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(id);
    rng
}

fn draw(rng: &mut ChaCha8Rng, range: Range) -> f64 {
    if range.max > range.min {
        rng.random_range(range.min..=range.max)
    } else {
        range.min
    }
}

fn draw_sign(rng: &mut ChaCha8Rng) -> f64 {
    if rng.random_bool(0.5) { 1.0 } else { -1.0 }
}

/// The target cube: its centre moves, its faces stay parallel to the world's axes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Target {
    pub position_in_world: Point3<f64>,
    pub velocity_m_per_s: Vector3<f64>,
    pub edge_m: f64,
}

impl Target {
    pub fn world_from_target(&self) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::from(self.position_in_world.coords),
            UnitQuaternion::identity(),
        )
    }

    pub fn body(&self) -> Body {
        Body {
            shape: Shape::Box {
                half_extents_m: Vector3::repeat(0.5 * self.edge_m),
            },
            world_from_body: self.world_from_target(),
        }
    }
}

/// One moving obstacle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Obstacle {
    pub id: u32,
    pub body: Body,
    pub velocity_m_per_s: Vector3<f64>,
    /// The speed its motion was drawn with (for the per-velocity histogram).
    pub nominal_speed_m_per_s: f64,
}

/// Random straight segments inside a box at constant speed; a new heading at each
/// segment's end and at the box's walls.
#[derive(Debug, Clone)]
struct TargetMotion {
    rng: ChaCha8Rng,
    lo: Vector3<f64>,
    hi: Vector3<f64>,
    speed: f64,
    segment: Range,
    heading: Vector3<f64>,
    segment_left_s: f64,
}

impl TargetMotion {
    fn new(file: &ScenarioFile, seed: u64, moving: bool) -> Self {
        let (lo, hi) = file.target_box();
        let mut motion = TargetMotion {
            rng: rng_stream(seed, Stream::Target),
            lo,
            hi,
            speed: if moving {
                file.target.speed_m_per_s
            } else {
                0.0
            },
            segment: file.target.segment_duration_s,
            heading: Vector3::zeros(),
            segment_left_s: 0.0,
        };
        motion.new_heading(None, &file.target_start().coords);
        motion
    }

    /// Draws a heading in the box's free directions (those with extent), pointing inwards at
    /// a wall, and a segment duration.
    fn new_heading(&mut self, _wall: Option<usize>, p: &Vector3<f64>) {
        let free: Vec<usize> = (0..3).filter(|&i| self.hi[i] - self.lo[i] > 1e-9).collect();
        let eps = 1e-9;
        // Uniform on the circle (or sphere) of free directions, retried until it points
        // into the box from the walls the target touches.
        for _ in 0..64 {
            let mut h = Vector3::zeros();
            if free.len() == 2 {
                let angle = self.rng.random_range(0.0..std::f64::consts::TAU);
                h[free[0]] = angle.cos();
                h[free[1]] = angle.sin();
            } else {
                for &i in &free {
                    h[i] = self.rng.random_range(-1.0..=1.0);
                }
                let n = h.norm();
                if !(0.1..=1.0).contains(&n) {
                    continue;
                }
                h /= n;
            }
            let inward = free.iter().all(|&i| {
                !((p[i] <= self.lo[i] + eps && h[i] < 0.0)
                    || (p[i] >= self.hi[i] - eps && h[i] > 0.0))
            });
            if inward {
                self.heading = h;
                self.segment_left_s = draw(&mut self.rng, self.segment);
                return;
            }
        }
        // Pointing at the box's centre is always inward.
        let centre = 0.5 * (self.lo + self.hi);
        let to_centre = centre - p;
        self.heading = to_centre
            .try_normalize(1e-12)
            .unwrap_or_else(Vector3::zeros);
        self.segment_left_s = draw(&mut self.rng, self.segment);
    }

    fn advance(&mut self, target: &mut Target, mut dt: f64) {
        if self.speed <= 0.0 {
            target.velocity_m_per_s = Vector3::zeros();
            return;
        }
        let mut p = target.position_in_world.coords;
        // Piecewise: until the segment ends or a wall is hit, whichever comes first.
        for _ in 0..64 {
            if dt <= 0.0 {
                break;
            }
            let v = self.heading * self.speed;
            let mut t_event = self.segment_left_s.min(dt);
            let mut wall = None;
            for i in 0..3 {
                if v[i] > 1e-12 {
                    let t = (self.hi[i] - p[i]) / v[i];
                    if t < t_event {
                        t_event = t.max(0.0);
                        wall = Some(i);
                    }
                } else if v[i] < -1e-12 {
                    let t = (self.lo[i] - p[i]) / v[i];
                    if t < t_event {
                        t_event = t.max(0.0);
                        wall = Some(i);
                    }
                }
            }
            p += v * t_event;
            p = p.sup(&self.lo).inf(&self.hi);
            dt -= t_event;
            self.segment_left_s -= t_event;
            if wall.is_some() || self.segment_left_s <= 1e-12 {
                self.new_heading(wall, &p);
            }
        }
        target.position_in_world = Point3::from(p);
        target.velocity_m_per_s = self.heading * self.speed;
    }
}

/// A person walking straight passes across the arm–target line, alternating direction.
#[derive(Debug, Clone)]
struct PassMotion {
    rng: ChaCha8Rng,
    speed: f64,
    crossing_x: f64,
    crossing_y: Range,
    heading_deg: Range,
    half_length: f64,
    /// The current pass: its start (floor plane), unit direction and distance walked.
    start: Vector2<f64>,
    direction: Vector2<f64>,
    walked: f64,
    /// +1 walking towards +x, −1 towards −x.
    sense: f64,
}

impl PassMotion {
    fn begin_pass(&mut self, distance_before_crossing: f64) {
        let y = draw(&mut self.rng, self.crossing_y);
        let angle = draw(&mut self.rng, self.heading_deg).to_radians();
        let crossing = Vector2::new(self.crossing_x, y);
        self.direction = Vector2::new(self.sense * angle.cos(), angle.sin());
        self.start = crossing - self.direction * self.half_length;
        self.walked = self.half_length - distance_before_crossing;
    }

    fn position(&self) -> Vector2<f64> {
        self.start + self.direction * self.walked
    }

    fn advance(&mut self, dt: f64) {
        self.walked += self.speed * dt;
        while self.walked >= 2.0 * self.half_length {
            let over = self.walked - 2.0 * self.half_length;
            self.sense = -self.sense;
            self.begin_pass(self.half_length);
            self.walked = over;
        }
    }
}

/// Walks in along a straight line and stops.
#[derive(Debug, Clone)]
struct StopMotion {
    speed: f64,
    start: Vector2<f64>,
    stop: Vector2<f64>,
    walked: f64,
}

impl StopMotion {
    fn length(&self) -> f64 {
        (self.stop - self.start).norm()
    }

    fn direction(&self) -> Vector2<f64> {
        (self.stop - self.start)
            .try_normalize(1e-12)
            .unwrap_or_else(Vector2::zeros)
    }

    fn position(&self) -> Vector2<f64> {
        self.start + self.direction() * self.walked.min(self.length())
    }

    fn moving(&self) -> bool {
        self.walked < self.length()
    }
}

#[derive(Debug, Clone)]
enum ObstacleMotion {
    Pass(Box<PassMotion>),
    Stop(StopMotion),
    /// Constant velocity, for hand-built tests.
    Linear {
        velocity: Vector3<f64>,
    },
    Still,
}

/// A person-sized obstacle: a vertical capsule of radius r standing on the floor, its top at
/// the person's height.
fn person_body(floor_z: f64, radius: f64, height: f64, xy: Vector2<f64>) -> Body {
    let half_length = (0.5 * height - radius).max(0.0);
    Body {
        shape: Shape::Capsule {
            radius_m: radius,
            half_length_m: half_length,
        },
        world_from_body: Isometry3::translation(xy.x, xy.y, floor_z + 0.5 * height),
    }
}

/// The whole world of one test at one instant.
#[derive(Debug, Clone)]
pub struct World {
    pub time_s: f64,
    pub floor_z_m: f64,
    /// Static solids other than the floor (the pedestal), never counted as obstacles.
    pub statics: Vec<Body>,
    pub target: Target,
    pub obstacles: Vec<Obstacle>,
    target_motion: TargetMotion,
    motions: Vec<ObstacleMotion>,
}

impl World {
    /// The world of `case` at t = 0 for `seed`. `camera_start` is the wrist camera's
    /// position at the initial joints (scenario 2 stops its obstacle on the line from there
    /// to the target).
    pub fn new(file: &ScenarioFile, case: Case, seed: u64, camera_start: &Point3<f64>) -> World {
        let floor_z = file.world.floor_z_m;
        let base = file.base_in_world();
        let half = file.world.pedestal_half_width_m;
        let pedestal_height = (base.z - floor_z).max(0.0);
        let pedestal = Body {
            shape: Shape::Box {
                half_extents_m: Vector3::new(half, half, 0.5 * pedestal_height),
            },
            world_from_body: Isometry3::translation(
                base.x,
                base.y,
                floor_z + 0.5 * pedestal_height,
            ),
        };
        let target = Target {
            position_in_world: file.target_start(),
            velocity_m_per_s: Vector3::zeros(),
            edge_m: file.target.edge_m,
        };
        let mut world = World {
            time_s: 0.0,
            floor_z_m: floor_z,
            statics: vec![pedestal],
            target,
            obstacles: Vec::new(),
            target_motion: TargetMotion::new(file, seed, case.target_moves()),
            motions: Vec::new(),
        };
        match case {
            Case::Scenario1 { obstacles } => {
                let s1 = &file.scenario1;
                for i in 0..obstacles {
                    let mut rng = rng_stream(seed, Stream::Obstacle(i));
                    let radius = draw(&mut rng, s1.radius_m);
                    let height = draw(&mut rng, s1.height_m);
                    let speed = draw(&mut rng, s1.speed_m_per_s);
                    let sense = draw_sign(&mut rng);
                    let first = draw(&mut rng, s1.first_crossing_distance_m);
                    let mut motion = PassMotion {
                        rng,
                        speed,
                        crossing_x: s1.crossing_x_m,
                        crossing_y: s1.crossing_y_m,
                        heading_deg: s1.heading_deg,
                        half_length: s1.pass_half_length_m,
                        start: Vector2::zeros(),
                        direction: Vector2::x(),
                        walked: 0.0,
                        sense,
                    };
                    motion.begin_pass(first.min(s1.pass_half_length_m));
                    let body = person_body(floor_z, radius, height, motion.position());
                    world.push_obstacle(i, body, speed, ObstacleMotion::Pass(Box::new(motion)));
                }
            }
            Case::Scenario2Stop | Case::Scenario2Move => {
                let s2 = &file.scenario2;
                let mut rng = rng_stream(seed, Stream::Obstacle(0));
                let radius = draw(&mut rng, s2.radius_m);
                let height = draw(&mut rng, s2.height_m);
                let speed = draw(&mut rng, s2.speed_m_per_s);
                let fraction = draw(&mut rng, s2.stop_fraction);
                let approach = draw(&mut rng, s2.approach_distance_m);
                let angle = draw(&mut rng, s2.heading_deg).to_radians();
                let sense = draw_sign(&mut rng);
                let from = camera_start.coords.xy();
                let to = file.target_start().coords.xy();
                let stop = from + (to - from) * fraction;
                let direction = Vector2::new(sense * angle.cos(), angle.sin());
                let motion = StopMotion {
                    speed,
                    start: stop - direction * approach,
                    stop,
                    walked: 0.0,
                };
                let body = person_body(floor_z, radius, height, motion.position());
                world.push_obstacle(0, body, speed, ObstacleMotion::Stop(motion));
            }
        }
        world.refresh_velocities();
        world
    }

    fn push_obstacle(&mut self, id: u32, body: Body, speed: f64, motion: ObstacleMotion) {
        self.obstacles.push(Obstacle {
            id,
            body,
            velocity_m_per_s: Vector3::zeros(),
            nominal_speed_m_per_s: speed,
        });
        self.motions.push(motion);
    }

    /// Adds an obstacle moving at a constant velocity (or still): hand-built situations.
    pub fn add_linear_obstacle(&mut self, body: Body, velocity_m_per_s: Vector3<f64>) -> u32 {
        let id = self.obstacles.len() as u32;
        let motion = if velocity_m_per_s.norm() > 0.0 {
            ObstacleMotion::Linear {
                velocity: velocity_m_per_s,
            }
        } else {
            ObstacleMotion::Still
        };
        self.push_obstacle(id, body, velocity_m_per_s.norm(), motion);
        self.refresh_velocities();
        id
    }

    /// Removes every moving obstacle (hand-built situations).
    pub fn clear_obstacles(&mut self) {
        self.obstacles.clear();
        self.motions.clear();
    }

    /// Advances the target and every obstacle by `dt_s`.
    pub fn advance(&mut self, dt_s: f64) {
        self.target_motion.advance(&mut self.target, dt_s);
        for (obstacle, motion) in self.obstacles.iter_mut().zip(self.motions.iter_mut()) {
            match motion {
                ObstacleMotion::Pass(pass) => {
                    pass.advance(dt_s);
                    let xy = pass.position();
                    let t = &mut obstacle.body.world_from_body.translation.vector;
                    t.x = xy.x;
                    t.y = xy.y;
                }
                ObstacleMotion::Stop(stop) => {
                    stop.walked += stop.speed * dt_s;
                    let xy = stop.position();
                    let t = &mut obstacle.body.world_from_body.translation.vector;
                    t.x = xy.x;
                    t.y = xy.y;
                }
                ObstacleMotion::Linear { velocity } => {
                    obstacle.body.world_from_body.translation.vector += *velocity * dt_s;
                }
                ObstacleMotion::Still => {}
            }
        }
        self.time_s += dt_s;
        self.refresh_velocities();
    }

    fn refresh_velocities(&mut self) {
        for (obstacle, motion) in self.obstacles.iter_mut().zip(self.motions.iter()) {
            obstacle.velocity_m_per_s = match motion {
                ObstacleMotion::Pass(pass) => {
                    let v = pass.direction * pass.speed;
                    Vector3::new(v.x, v.y, 0.0)
                }
                ObstacleMotion::Stop(stop) if stop.moving() => {
                    let v = stop.direction() * stop.speed;
                    Vector3::new(v.x, v.y, 0.0)
                }
                ObstacleMotion::Stop(_) | ObstacleMotion::Still => Vector3::zeros(),
                ObstacleMotion::Linear { velocity } => *velocity,
            };
        }
    }

    /// Every solid an image can see except the arm: statics, obstacles and the target.
    pub fn visible_bodies(&self) -> impl Iterator<Item = Body> + '_ {
        self.bodies_but_target()
            .chain(std::iter::once(self.target.body()))
    }

    /// Every body but the target: the static solids and the obstacles, what can hide the
    /// target's markers.
    pub fn bodies_but_target(&self) -> impl Iterator<Item = Body> + '_ {
        self.statics
            .iter()
            .copied()
            .chain(self.obstacles.iter().map(|o| o.body))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera_start() -> Point3<f64> {
        Point3::new(-1.0, 1.1, 1.5)
    }

    #[test]
    fn the_target_stays_in_its_box_at_its_speed() {
        let file = ScenarioFile::paper();
        let mut world = World::new(&file, Case::Scenario1 { obstacles: 0 }, 7, &camera_start());
        let (lo, hi) = file.target_box();
        let mut last = world.target.position_in_world;
        for _ in 0..2000 {
            world.advance(0.01);
            let p = world.target.position_in_world;
            for i in 0..3 {
                assert!(
                    p[i] >= lo[i] - 1e-9 && p[i] <= hi[i] + 1e-9,
                    "{p} left the box"
                );
            }
            // Never faster than its speed (slower only when a step straddles a turn).
            assert!((p - last).norm() <= 0.5 * 0.01 + 1e-9);
            last = p;
        }
        // It moved around the box, not stuck at a wall.
        assert!((world.target.velocity_m_per_s.norm() - 0.5).abs() < 1e-9);
    }

    #[test]
    fn the_stationary_target_does_not_move() {
        let file = ScenarioFile::paper();
        let mut world = World::new(&file, Case::Scenario2Stop, 3, &camera_start());
        let p0 = world.target.position_in_world;
        for _ in 0..100 {
            world.advance(0.05);
        }
        assert_eq!(world.target.position_in_world, p0);
    }

    #[test]
    fn the_same_seed_gives_the_same_world_and_another_seed_another() {
        let file = ScenarioFile::paper();
        let run = |seed| {
            let mut world = World::new(
                &file,
                Case::Scenario1 { obstacles: 2 },
                seed,
                &camera_start(),
            );
            for _ in 0..77 {
                world.advance(0.05);
            }
            (
                world.target.position_in_world,
                world.obstacles[1].body.world_from_body,
            )
        };
        assert_eq!(run(11), run(11));
        assert_ne!(run(11), run(12));
    }

    #[test]
    fn adding_an_obstacle_does_not_change_the_target_path() {
        let file = ScenarioFile::paper();
        let mut one = World::new(&file, Case::Scenario1 { obstacles: 1 }, 5, &camera_start());
        let mut two = World::new(&file, Case::Scenario1 { obstacles: 2 }, 5, &camera_start());
        for _ in 0..50 {
            one.advance(0.05);
            two.advance(0.05);
        }
        assert_eq!(one.target.position_in_world, two.target.position_in_world);
        assert_eq!(one.obstacles[0].body, two.obstacles[0].body);
    }

    #[test]
    fn scenario1_obstacles_cross_between_arm_and_target_at_their_speed() {
        let file = ScenarioFile::paper();
        for seed in 0..20 {
            let mut world = World::new(
                &file,
                Case::Scenario1 { obstacles: 1 },
                seed,
                &camera_start(),
            );
            let speed = world.obstacles[0].nominal_speed_m_per_s;
            assert!((0.8..=1.2).contains(&speed));
            let Shape::Capsule { radius_m, .. } = world.obstacles[0].body.shape else {
                panic!("a person is a capsule");
            };
            assert!((0.15..=0.25).contains(&radius_m));
            let mut crossed = false;
            let mut last_x = world.obstacles[0].body.world_from_body.translation.x;
            for _ in 0..100 {
                world.advance(0.05);
                let t = world.obstacles[0].body.world_from_body.translation.vector;
                if (last_x + 1.0).signum() != (t.x + 1.0).signum() && (t.x - last_x).abs() < 0.1 {
                    crossed = true;
                    assert!((1.15..=1.85).contains(&t.y), "crossing at y = {}", t.y);
                }
                last_x = t.x;
                // People stand on the floor.
                let body = world.obstacles[0].body.as_world_capsule().expect("capsule");
                assert!((body.a.z - body.radius_m - file.world.floor_z_m).abs() < 1e-9);
            }
            assert!(
                crossed,
                "seed {seed}: no pass between arm and target in 5 s"
            );
        }
    }

    #[test]
    fn scenario2_obstacle_stops_on_the_line_of_sight() {
        let file = ScenarioFile::paper();
        for seed in 0..10 {
            let mut world = World::new(&file, Case::Scenario2Move, seed, &camera_start());
            for _ in 0..100 {
                world.advance(0.05);
            }
            let o = &world.obstacles[0];
            assert_eq!(o.velocity_m_per_s, Vector3::zeros());
            let p = o.body.world_from_body.translation.vector;
            assert!((p.x + 1.0).abs() < 1e-9);
            assert!((1.1 + 0.45 - 1e-9..=1.1 + 0.65 + 1e-9).contains(&p.y));
        }
    }
}
