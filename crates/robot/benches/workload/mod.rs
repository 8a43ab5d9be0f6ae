//! The `robot fk` workload shared by the wall-time and CPU-time benches: the shipped iiwa,
//! `iiwa_link_0` → `camera_optical_frame`, at one fixed configuration.

use std::hint::black_box;

use nalgebra::{Isometry3, Matrix6xX};
use sightline_robot::{RobotModel, iiwa14};

pub struct IiwaFk {
    pub model: RobotModel,
    pub tip: usize,
    pub q: [f64; 7],
    pub poses: Vec<Isometry3<f64>>,
    pub jac: Matrix6xX<f64>,
}

impl IiwaFk {
    pub fn new() -> Self {
        let model = iiwa14::model().expect("shipped iiwa loads");
        Self {
            tip: model.tip_index(),
            q: [0.3, -0.5, 0.2, 1.1, -0.4, 0.7, 0.1],
            poses: vec![Isometry3::identity(); model.num_links()],
            jac: model.new_jacobian(),
            model,
        }
    }

    /// The target: every link's pose plus the tip Jacobian.
    #[inline]
    pub fn fk_all_and_tip_jacobian(&mut self) {
        self.model
            .fk_all(black_box(&self.q), &mut self.poses)
            .expect("fk");
        self.model
            .jacobian_from_poses(&self.poses, self.tip, &mut self.jac)
            .expect("jacobian");
        black_box((&self.poses, &self.jac));
    }

    /// Every link's pose only.
    #[inline]
    pub fn fk_all(&mut self) {
        self.model
            .fk_all(black_box(&self.q), &mut self.poses)
            .expect("fk");
        black_box(&self.poses);
    }
}
