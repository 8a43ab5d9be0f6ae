use flatbuffers::FlatBufferBuilder;

use super::{WireMessage, wire_enum};
use crate::error::WireError;
use crate::fb;
use crate::types::{Header, Intrinsics};
use crate::validate::{self, Check};

wire_enum! {
    /// How a depth payload is compressed.
    DepthCodec => fb::DepthCodec {
        /// Little-endian u16 per pixel, row-major.
        Raw,
        /// Run-length variable-length coding (Wilson 2017).
        Rvl,
        /// zstd over the raw image.
        Zstd,
        /// zstd over the RVL stream.
        RvlZstd,
    }
}

/// One compressed depth image from one camera.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthFrame {
    pub header: Header,
    pub camera_id: String,
    pub intrinsics: Intrinsics,
    /// Metres per depth unit.
    pub depth_scale_m: f64,
    pub codec: DepthCodec,
    pub payload: Vec<u8>,
    pub min_range_m: f32,
    pub max_range_m: f32,
}

impl DepthFrame {
    /// The most bytes a compressed payload may take for `pixels` pixels: RVL's worst case
    /// is under 4 bytes a pixel, and zstd adds a bounded frame overhead.
    pub fn max_payload_len(pixels: usize) -> usize {
        4 * pixels + 1024
    }
}

impl WireMessage for DepthFrame {
    const NAME: &'static str = "DepthFrame";
    const IDENTIFIER: &'static str = fb::DEPTH_FRAME_IDENTIFIER;
    const MAX_BYTES: usize = 64 << 20;

    fn write(&self, fbb: &mut FlatBufferBuilder<'_>) {
        let header = self.header.write(fbb);
        let camera_id = fbb.create_string(&self.camera_id);
        let payload = fbb.create_vector(&self.payload);
        let intrinsics = self.intrinsics.to_fb();
        let root = fb::DepthFrame::create(
            fbb,
            &fb::DepthFrameArgs {
                header: Some(header),
                camera_id: Some(camera_id),
                intrinsics: Some(&intrinsics),
                depth_scale_m: self.depth_scale_m,
                codec: self.codec.to_fb(),
                payload: Some(payload),
                min_range_m: self.min_range_m,
                max_range_m: self.max_range_m,
            },
        );
        fb::finish_depth_frame_buffer(fbb, root);
    }

    fn decode(buf: &[u8]) -> Result<Self, WireError> {
        let check = Check {
            message: Self::NAME,
        };
        let m =
            validate::root::<fb::DepthFrame>(Self::NAME, Self::IDENTIFIER, Self::MAX_BYTES, buf)?;
        let intrinsics = Intrinsics::read(
            check,
            "intrinsics",
            check.required("intrinsics", m.intrinsics())?,
        )?;
        let codec = DepthCodec::from_fb(check, "codec", m.codec())?;
        let payload = check.required("payload", m.payload())?.bytes();
        let pixels = intrinsics.pixel_count();
        match codec {
            DepthCodec::Raw if payload.len() != 2 * pixels => {
                return Err(check.invalid(
                    "payload",
                    format!(
                        "holds {} bytes, a raw {}x{} image needs {}",
                        payload.len(),
                        intrinsics.width,
                        intrinsics.height,
                        2 * pixels
                    ),
                ));
            }
            _ if payload.len() > Self::max_payload_len(pixels) => {
                return Err(check.invalid(
                    "payload",
                    format!(
                        "holds {} bytes, more than {} for {pixels} pixels",
                        payload.len(),
                        Self::max_payload_len(pixels)
                    ),
                ));
            }
            _ => {}
        }
        let (min_range_m, max_range_m) = check.range(m.min_range_m(), m.max_range_m())?;
        Ok(Self {
            header: Header::read(check, m.header())?,
            camera_id: check.id("camera_id", m.camera_id())?,
            intrinsics,
            depth_scale_m: check.positive("depth_scale_m", m.depth_scale_m())?,
            codec,
            payload: payload.to_vec(),
            min_range_m,
            max_range_m,
        })
    }
}
