//! Verification and validation shared by every decoder.
//!
//! Verification is FlatBuffers' own bounds check, run with options bounded per message
//! type. Validation is ours: finite numbers, consistent lengths, unit quaternions, known
//! enum values, sane identifiers. Both return a [`WireError`] naming the message type.

use flatbuffers::{Follow, Verifiable, VerifierOptions};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};

use crate::error::WireError;
use crate::fb;
use crate::id::check_id;

/// How far a quaternion's norm may be from 1 before it is refused (it is renormalised
/// when within this tolerance).
pub(crate) const UNIT_QUATERNION_TOLERANCE: f64 = 1e-3;

/// Longest free-text string (frame id, fault reason, scenario name) accepted.
pub(crate) const MAX_TEXT_LEN: usize = 1024;

/// Checks the identifier and runs the verifier; returns the root table.
pub(crate) fn root<'buf, T>(
    message: &'static str,
    identifier: &'static str,
    max_len: usize,
    buf: &'buf [u8],
) -> Result<<T as Follow<'buf>>::Inner, WireError>
where
    T: 'buf + Follow<'buf> + Verifiable,
{
    if buf.len() > max_len {
        return Err(WireError::TooLarge {
            message,
            len: buf.len(),
            limit: max_len,
        });
    }
    // `buffer_has_identifier` asserts on buffers shorter than a root offset plus an
    // identifier, so those are refused here first.
    if buf.len() < 8 || !flatbuffers::buffer_has_identifier(buf, identifier, false) {
        let found = buf
            .get(4..8)
            .map(|b| String::from_utf8_lossy(b).into_owned())
            .unwrap_or_default();
        return Err(WireError::WrongIdentifier {
            message,
            expected: identifier,
            found,
        });
    }
    let opts = VerifierOptions {
        max_depth: 16,
        max_tables: 10_000,
        max_apparent_size: max_len,
        ignore_missing_null_terminator: false,
    };
    flatbuffers::root_with_opts::<T>(&opts, buf)
        .map_err(|source| WireError::Verify { message, source })
}

/// Validation helpers bound to one message type, so every error names it.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Check {
    pub message: &'static str,
}

impl Check {
    pub fn invalid(&self, field: impl Into<String>, reason: impl Into<String>) -> WireError {
        WireError::Invalid {
            message: self.message,
            field: field.into(),
            reason: reason.into(),
        }
    }

    pub fn required<T>(&self, field: &str, value: Option<T>) -> Result<T, WireError> {
        value.ok_or_else(|| self.invalid(field, "is missing"))
    }

    pub fn finite(&self, field: &str, value: f64) -> Result<f64, WireError> {
        if value.is_finite() {
            Ok(value)
        } else {
            Err(self.invalid(field, format!("is not finite ({value})")))
        }
    }

    pub fn non_negative(&self, field: &str, value: f64) -> Result<f64, WireError> {
        let value = self.finite(field, value)?;
        if value >= 0.0 {
            Ok(value)
        } else {
            Err(self.invalid(field, format!("is negative ({value})")))
        }
    }

    pub fn positive(&self, field: &str, value: f64) -> Result<f64, WireError> {
        let value = self.finite(field, value)?;
        if value > 0.0 {
            Ok(value)
        } else {
            Err(self.invalid(field, format!("must be positive ({value})")))
        }
    }

    /// A finite f32 field, checked as f64 and handed back as f32.
    pub fn non_negative_f32(&self, field: &str, value: f32) -> Result<f32, WireError> {
        self.non_negative(field, f64::from(value)).map(|_| value)
    }

    /// An identifier: 1 to [`MAX_ID_LEN`](crate::id::MAX_ID_LEN) characters of
    /// `[A-Za-z0-9_.-]`, so that it is also a valid key-expression chunk.
    pub fn id(&self, field: &str, value: Option<&str>) -> Result<String, WireError> {
        let value = self.required(field, value)?;
        check_id(value).map_err(|reason| self.invalid(field, reason))?;
        Ok(value.to_owned())
    }

    /// Free text (may be empty or absent), at most [`MAX_TEXT_LEN`] bytes.
    pub fn text(&self, field: &str, value: Option<&str>) -> Result<String, WireError> {
        let value = value.unwrap_or_default();
        if value.len() > MAX_TEXT_LEN {
            return Err(self.invalid(
                field,
                format!("is {} bytes long, more than {MAX_TEXT_LEN}", value.len()),
            ));
        }
        Ok(value.to_owned())
    }

    pub fn max_len(&self, field: &str, len: usize, max: usize) -> Result<(), WireError> {
        if len > max {
            Err(self.invalid(field, format!("has {len} entries, more than {max}")))
        } else {
            Ok(())
        }
    }

    pub fn same_len(
        &self,
        field: &str,
        len: usize,
        expected: usize,
        of: &str,
    ) -> Result<(), WireError> {
        if len == expected {
            Ok(())
        } else {
            Err(self.invalid(
                field,
                format!("has {len} entries but `{of}` has {expected}"),
            ))
        }
    }

    pub fn vec3(&self, field: &str, v: &fb::Vec3) -> Result<Vector3<f64>, WireError> {
        Ok(Vector3::new(
            self.finite(&format!("{field}.x"), v.x())?,
            self.finite(&format!("{field}.y"), v.y())?,
            self.finite(&format!("{field}.z"), v.z())?,
        ))
    }

    /// A pose with finite numbers and a unit quaternion (renormalised within tolerance).
    pub fn pose(&self, field: &str, pose: &fb::Pose) -> Result<Isometry3<f64>, WireError> {
        let position = self.vec3(&format!("{field}.position"), pose.position())?;
        let q = pose.orientation();
        let quaternion = Quaternion::new(
            self.finite(&format!("{field}.orientation.w"), q.w())?,
            self.finite(&format!("{field}.orientation.x"), q.x())?,
            self.finite(&format!("{field}.orientation.y"), q.y())?,
            self.finite(&format!("{field}.orientation.z"), q.z())?,
        );
        let norm = quaternion.norm();
        if (norm - 1.0).abs() > UNIT_QUATERNION_TOLERANCE {
            return Err(self.invalid(
                format!("{field}.orientation"),
                format!("is not a unit quaternion (norm {norm})"),
            ));
        }
        // Renormalise only what needs it, so that a unit quaternion keeps its exact bits.
        let rotation = if (norm - 1.0).abs() > 1e-12 {
            UnitQuaternion::from_quaternion(quaternion)
        } else {
            UnitQuaternion::new_unchecked(quaternion)
        };
        Ok(Isometry3::from_parts(
            Translation3::from(position),
            rotation,
        ))
    }

    pub fn finite_slice(
        &self,
        field: &str,
        values: impl Iterator<Item = f64>,
    ) -> Result<Vec<f64>, WireError> {
        values
            .enumerate()
            .map(|(i, v)| self.finite(&format!("{field}[{i}]"), v))
            .collect()
    }
}

/// The wire form of a pose.
pub(crate) fn pose_to_fb(pose: &Isometry3<f64>) -> fb::Pose {
    let t = pose.translation.vector;
    let q = pose.rotation.quaternion();
    fb::Pose::new(
        &fb::Vec3::new(t.x, t.y, t.z),
        &fb::Quat::new(q.i, q.j, q.k, q.w),
    )
}

pub(crate) fn vec3_to_fb(v: &Vector3<f64>) -> fb::Vec3 {
    fb::Vec3::new(v.x, v.y, v.z)
}

/// Most joints accepted in one joint message.
pub(crate) const MAX_JOINTS: usize = 64;

impl Check {
    /// A list of 1 to [`MAX_JOINTS`] distinct joint names.
    pub fn joint_names(
        &self,
        field: &str,
        names: Option<flatbuffers::Vector<'_, flatbuffers::ForwardsUOffset<&str>>>,
    ) -> Result<Vec<String>, WireError> {
        let names = self.required(field, names)?;
        if names.is_empty() {
            return Err(self.invalid(field, "is empty"));
        }
        self.max_len(field, names.len(), MAX_JOINTS)?;
        let mut out: Vec<String> = Vec::with_capacity(names.len());
        for (i, name) in names.iter().enumerate() {
            let name = self.id(&format!("{field}[{i}]"), Some(name))?;
            if out.contains(&name) {
                return Err(
                    self.invalid(format!("{field}[{i}]"), format!("repeats joint `{name}`"))
                );
            }
            out.push(name);
        }
        Ok(out)
    }

    /// One finite value per joint.
    pub fn joint_values(
        &self,
        field: &str,
        values: Option<flatbuffers::Vector<'_, f64>>,
        joints: usize,
    ) -> Result<Vec<f64>, WireError> {
        let values = self.required(field, values)?;
        self.same_len(field, values.len(), joints, "joint_names")?;
        self.finite_slice(field, values.iter())
    }

    /// `joint_names`, `positions` and `velocities`: the names, then one finite value of each
    /// per joint.
    pub fn joints(
        &self,
        names: Option<flatbuffers::Vector<'_, flatbuffers::ForwardsUOffset<&str>>>,
        positions: Option<flatbuffers::Vector<'_, f64>>,
        velocities: Option<flatbuffers::Vector<'_, f64>>,
    ) -> Result<JointVectors, WireError> {
        let names = self.joint_names("joint_names", names)?;
        let n = names.len();
        let positions = self.joint_values("positions", positions, n)?;
        let velocities = self.joint_values("velocities", velocities, n)?;
        Ok((names, positions, velocities))
    }

    /// `min_range_m` and `max_range_m`: non-negative, the maximum above the minimum.
    pub fn range(&self, min_range_m: f32, max_range_m: f32) -> Result<(f32, f32), WireError> {
        let min_range_m = self.non_negative_f32("min_range_m", min_range_m)?;
        let max_range_m = self.non_negative_f32("max_range_m", max_range_m)?;
        if max_range_m <= min_range_m {
            return Err(self.invalid(
                "max_range_m",
                format!("({max_range_m}) is not above min_range_m ({min_range_m})"),
            ));
        }
        Ok((min_range_m, max_range_m))
    }
}

/// Joint names, positions and velocities, as read.
pub type JointVectors = (Vec<String>, Vec<f64>, Vec<f64>);

/// The offsets of joint names, positions and velocities written into `fbb`.
pub(crate) type JointOffsets<'b> = (
    flatbuffers::WIPOffset<flatbuffers::Vector<'b, flatbuffers::ForwardsUOffset<&'b str>>>,
    flatbuffers::WIPOffset<flatbuffers::Vector<'b, f64>>,
    flatbuffers::WIPOffset<flatbuffers::Vector<'b, f64>>,
);

/// Writes joint names, positions and velocities.
pub(crate) fn joints_to_fb<'b>(
    fbb: &mut flatbuffers::FlatBufferBuilder<'b>,
    names: &[String],
    positions: &[f64],
    velocities: &[f64],
) -> JointOffsets<'b> {
    let names: Vec<_> = names.iter().map(|n| fbb.create_string(n)).collect();
    let names = fbb.create_vector(&names);
    let positions = fbb.create_vector(positions);
    let velocities = fbb.create_vector(velocities);
    (names, positions, velocities)
}
