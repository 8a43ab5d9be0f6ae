//! Types shared by several messages.

use flatbuffers::{FlatBufferBuilder, WIPOffset};

use crate::error::WireError;
use crate::fb;
use crate::validate::Check;

/// The header every message starts with.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Header {
    /// Sender's clock at capture or computation, ns since the Unix epoch.
    pub stamp_ns: i64,
    /// Per-sender, per-stream sequence number.
    pub seq: u64,
    /// The frame the message's geometry is expressed in.
    pub frame_id: String,
}

impl Header {
    pub fn new(stamp_ns: i64, seq: u64, frame_id: impl Into<String>) -> Self {
        Self {
            stamp_ns,
            seq,
            frame_id: frame_id.into(),
        }
    }

    pub(crate) fn write<'a>(&self, fbb: &mut FlatBufferBuilder<'a>) -> WIPOffset<fb::Header<'a>> {
        let frame_id = fbb.create_string(&self.frame_id);
        fb::Header::create(
            fbb,
            &fb::HeaderArgs {
                stamp_ns: self.stamp_ns,
                seq: self.seq,
                frame_id: Some(frame_id),
            },
        )
    }

    pub(crate) fn read(check: Check, header: fb::Header<'_>) -> Result<Self, WireError> {
        if header.stamp_ns() < 0 {
            return Err(check.invalid(
                "header.stamp_ns",
                format!("is negative ({})", header.stamp_ns()),
            ));
        }
        Ok(Self {
            stamp_ns: header.stamp_ns(),
            seq: header.seq(),
            frame_id: check.text("header.frame_id", header.frame_id())?,
        })
    }
}

/// Pinhole intrinsics of an image, in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Intrinsics {
    /// Largest image side accepted off the wire.
    pub const MAX_SIDE_PX: u32 = 8192;

    pub(crate) fn to_fb(self) -> fb::Intrinsics {
        fb::Intrinsics::new(self.width, self.height, self.fx, self.fy, self.cx, self.cy)
    }

    pub(crate) fn read(check: Check, field: &str, k: &fb::Intrinsics) -> Result<Self, WireError> {
        for (name, side) in [("width", k.width()), ("height", k.height())] {
            if side == 0 || side > Self::MAX_SIDE_PX {
                return Err(check.invalid(
                    format!("{field}.{name}"),
                    format!("is {side}, outside 1..={}", Self::MAX_SIDE_PX),
                ));
            }
        }
        Ok(Self {
            width: k.width(),
            height: k.height(),
            fx: check.positive(&format!("{field}.fx"), k.fx())?,
            fy: check.positive(&format!("{field}.fy"), k.fy())?,
            cx: check.finite(&format!("{field}.cx"), k.cx())?,
            cy: check.finite(&format!("{field}.cy"), k.cy())?,
        })
    }

    /// Pixels in one image.
    pub fn pixel_count(&self) -> usize {
        self.width as usize * self.height as usize
    }
}
