//! Forward kinematics and geometric Jacobians.
//!
//! The hot-path functions write into caller buffers and allocate nothing:
//! [`RobotModel::fk_all`], [`RobotModel::fk`], [`RobotModel::jacobian`] and
//! [`RobotModel::jacobian_from_poses`]. The Jacobian is geometric: column `k` maps `q̇[k]` to
//! the link origin's linear velocity (rows 0–2) and the link's angular velocity (rows 3–5),
//! both in the base frame (or in the world, with world-frame poses).

use nalgebra::{Isometry3, Matrix6xX, Translation3, UnitQuaternion, Vector3};

use crate::error::RobotError;
use crate::model::{Motion, RobotModel, Step};

/// The link frame relative to its parent for the joint value `q`.
#[inline]
fn parent_from_link(step: &Step, q: &[f64]) -> Isometry3<f64> {
    match step.motion {
        Motion::Fixed => step.parent_from_joint,
        Motion::Revolute { axis, drive } => {
            let turn = UnitQuaternion::from_axis_angle(&axis, drive.value(q));
            let rotation = if step.origin_rotation_is_identity {
                turn
            } else {
                step.parent_from_joint.rotation * turn
            };
            Isometry3::from_parts(step.parent_from_joint.translation, rotation)
        }
        Motion::Prismatic {
            axis_in_parent,
            drive,
            ..
        } => {
            let d = drive.value(q);
            Isometry3::from_parts(
                Translation3::from(step.parent_from_joint.translation.vector + axis_in_parent * d),
                step.parent_from_joint.rotation,
            )
        }
    }
}

/// Adds one joint's contribution to its DOF's Jacobian column: for a revolute joint with
/// axis `z` through `p`, `[z × (p_ref − p); z]`; for a prismatic one, `[z; 0]` (times the mimic
/// gain). `frame_from_joint` is the joint's child-link pose.
#[inline]
fn add_joint_column(
    out: &mut Matrix6xX<f64>,
    motion: &Motion,
    frame_from_joint: &Isometry3<f64>,
    p_ref: &Vector3<f64>,
) {
    let (dof, linear, angular) = match *motion {
        Motion::Fixed => return,
        Motion::Revolute { axis, drive } => {
            let (dof, gain) = drive.dof_and_gain();
            let z = frame_from_joint.rotation * axis.into_inner() * gain;
            (
                dof,
                z.cross(&(p_ref - frame_from_joint.translation.vector)),
                z,
            )
        }
        Motion::Prismatic { axis, drive, .. } => {
            let (dof, gain) = drive.dof_and_gain();
            let z = frame_from_joint.rotation * axis.into_inner() * gain;
            (dof, z, Vector3::zeros())
        }
    };
    let mut column = out.column_mut(dof);
    column[0] += linear.x;
    column[1] += linear.y;
    column[2] += linear.z;
    column[3] += angular.x;
    column[4] += angular.y;
    column[5] += angular.z;
}

impl RobotModel {
    /// The pose of every model link in the base frame, written into `base_from_links`
    /// (length [`RobotModel::num_links`]). Allocation-free.
    pub fn fk_all(
        &self,
        q: &[f64],
        base_from_links: &mut [Isometry3<f64>],
    ) -> Result<(), RobotError> {
        self.fk_all_from(q, &Isometry3::identity(), base_from_links)
    }

    /// The pose of every model link in the world frame (see
    /// [`RobotModel::world_from_base`]). Allocation-free.
    pub fn fk_all_in_world(
        &self,
        q: &[f64],
        world_from_links: &mut [Isometry3<f64>],
    ) -> Result<(), RobotError> {
        self.fk_all_from(q, &self.world_from_base, world_from_links)
    }

    /// Every link's pose in a frame `frame_from_base` places the base in.
    pub fn fk_all_from(
        &self,
        q: &[f64],
        frame_from_base: &Isometry3<f64>,
        frame_from_links: &mut [Isometry3<f64>],
    ) -> Result<(), RobotError> {
        self.check_joint_count(q)?;
        self.check_pose_buffer(frame_from_links)?;
        frame_from_links[0] = *frame_from_base;
        for i in 1..self.steps.len() {
            let step = &self.steps[i];
            frame_from_links[i] = frame_from_links[step.parent] * parent_from_link(step, q);
        }
        Ok(())
    }

    /// Allocating convenience: every link's pose in the base frame.
    pub fn fk_all_vec(&self, q: &[f64]) -> Result<Vec<Isometry3<f64>>, RobotError> {
        let mut poses = vec![Isometry3::identity(); self.links.len()];
        self.fk_all(q, &mut poses)?;
        Ok(poses)
    }

    /// The pose of one link (by model index) in the base frame. Allocation-free.
    pub fn fk(&self, q: &[f64], link: usize) -> Result<Isometry3<f64>, RobotError> {
        self.check_joint_count(q)?;
        let path = self.path(link)?;
        let mut base_from_link = Isometry3::identity();
        for &i in path {
            base_from_link *= parent_from_link(&self.steps[i], q);
        }
        Ok(base_from_link)
    }

    /// The tip's pose in the base frame.
    pub fn base_from_tip(&self, q: &[f64]) -> Result<Isometry3<f64>, RobotError> {
        self.fk(q, self.tip)
    }

    /// The pose of a link by name, in the base frame.
    pub fn fk_by_name(&self, q: &[f64], link: &str) -> Result<Isometry3<f64>, RobotError> {
        self.fk(q, self.link_index(link)?)
    }

    fn path(&self, link: usize) -> Result<&[usize], RobotError> {
        self.paths
            .get(link)
            .map(Vec::as_slice)
            .ok_or(RobotError::BufferSize {
                what: "link index",
                expected: self.links.len(),
                got: link,
            })
    }

    fn check_jacobian_buffer(&self, out: &Matrix6xX<f64>) -> Result<(), RobotError> {
        if out.ncols() != self.dof() {
            return Err(RobotError::BufferSize {
                what: "Jacobian column",
                expected: self.dof(),
                got: out.ncols(),
            });
        }
        Ok(())
    }

    /// A zeroed Jacobian buffer of the right size.
    pub fn new_jacobian(&self) -> Matrix6xX<f64> {
        Matrix6xX::zeros(self.dof())
    }

    /// The geometric Jacobian of a link's origin, in the base frame, for `q`.
    /// `out` has [`RobotModel::dof`] columns. Allocation-free: one pass down the link's path.
    pub fn jacobian(
        &self,
        q: &[f64],
        link: usize,
        out: &mut Matrix6xX<f64>,
    ) -> Result<(), RobotError> {
        self.check_joint_count(q)?;
        self.check_jacobian_buffer(out)?;
        let path = self.path(link)?;
        out.fill(0.0);
        // Linear column of a revolute joint: z × (p_link − p_joint) = z × p_link − z × p_joint.
        // Accumulate Σ g z (angular rows) and −Σ g z × p_joint (linear rows) on the way down,
        // then add (Σ g z) × p_link once the link's position is known.
        let mut base_from_frame = Isometry3::identity();
        let origin = Vector3::zeros();
        for &i in path {
            let step = &self.steps[i];
            base_from_frame *= parent_from_link(step, q);
            add_joint_column(out, &step.motion, &base_from_frame, &origin);
        }
        let p_link = base_from_frame.translation.vector;
        for mut column in out.column_iter_mut() {
            let angular = Vector3::new(column[3], column[4], column[5]);
            let extra = angular.cross(&p_link);
            column[0] += extra.x;
            column[1] += extra.y;
            column[2] += extra.z;
        }
        Ok(())
    }

    /// The geometric Jacobian of a link from link poses already computed by
    /// [`RobotModel::fk_all`] (base frame) or [`RobotModel::fk_all_in_world`] (world frame);
    /// the Jacobian is in the same frame as the poses. Allocation-free, no trigonometry.
    pub fn jacobian_from_poses(
        &self,
        frame_from_links: &[Isometry3<f64>],
        link: usize,
        out: &mut Matrix6xX<f64>,
    ) -> Result<(), RobotError> {
        self.check_jacobian_buffer(out)?;
        self.check_pose_buffer(frame_from_links)?;
        let path = self.path(link)?;
        out.fill(0.0);
        let p_link = frame_from_links[link].translation.vector;
        for &i in path {
            add_joint_column(out, &self.steps[i].motion, &frame_from_links[i], &p_link);
        }
        Ok(())
    }

    /// Allocating convenience: the geometric Jacobian of a link in the base frame.
    pub fn jacobian_vec(&self, q: &[f64], link: usize) -> Result<Matrix6xX<f64>, RobotError> {
        let mut out = self.new_jacobian();
        self.jacobian(q, link, &mut out)?;
        Ok(out)
    }

    /// The geometric Jacobian of a link in the world frame (rows rotated by
    /// `world_from_base`).
    pub fn jacobian_in_world(
        &self,
        q: &[f64],
        link: usize,
        out: &mut Matrix6xX<f64>,
    ) -> Result<(), RobotError> {
        self.jacobian(q, link, out)?;
        let rotation = self.world_from_base.rotation;
        for mut column in out.column_iter_mut() {
            let linear = rotation * Vector3::new(column[0], column[1], column[2]);
            let angular = rotation * Vector3::new(column[3], column[4], column[5]);
            column[0] = linear.x;
            column[1] = linear.y;
            column[2] = linear.z;
            column[3] = angular.x;
            column[4] = angular.y;
            column[5] = angular.z;
        }
        Ok(())
    }
}
