//! Lossless depth codecs: raw, RVL, zstd over raw, zstd over RVL.
//!
//! The codec is named on the wire (`DepthFrame`); the frame's width and height travel
//! beside the payload, so a decoder always knows how many pixels to expect. Every decoder
//! here is total: it checks sizes, rejects a truncated or inflated payload with an error,
//! never reads out of bounds and writes only into the caller's frame-sized buffer.
//!
//! Hot path: keep one [`DepthEncoder`] / [`DepthDecoder`] per stream and call
//! [`DepthEncoder::encode_into`] / [`DepthDecoder::decode_into`] with buffers you reuse;
//! nothing is allocated per frame once the buffers have grown. [`encode`] and [`decode`]
//! are one-shot conveniences.
//!
//! Payload layouts (all little-endian):
//! - `Raw`: the pixels as `u16`, row-major, `2·w·h` bytes exactly.
//! - `Rvl`: the RVL stream (see [`rvl`]).
//! - `Zstd`: one zstd frame whose content is the `Raw` payload.
//! - `RvlZstd`: one zstd frame whose content is the `Rvl` payload.
//!
//! zstd frames are written with a window of at most 2^17 bytes (128 KiB) and the decoder
//! refuses larger windows, so a hostile frame cannot make it allocate more than that.

pub mod rvl;

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};
use zstd::stream::raw::{DParameter, Operation};
use zstd::zstd_safe::CParameter;

/// The window log that encoders write and decoders accept (128 KiB).
pub const ZSTD_WINDOW_LOG: u32 = 17;

/// The zstd level used unless the caller says otherwise: level 1 is the fast end, and
/// depth frames gain little from higher levels.
pub const DEFAULT_ZSTD_LEVEL: i32 = 1;

/// Which codec a depth payload is in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DepthCodec {
    /// Uncompressed little-endian `u16` pixels.
    Raw,
    /// RVL (Wilson 2017): run-length of invalid pixels, variable-length deltas of valid ones.
    Rvl,
    /// zstd over the raw pixels.
    Zstd,
    /// zstd over the RVL stream.
    RvlZstd,
}

impl DepthCodec {
    /// Every codec, in a fixed order (the order `sightline codec bench` reports them in).
    pub const ALL: [DepthCodec; 4] = [Self::Raw, Self::Rvl, Self::Zstd, Self::RvlZstd];

    /// The codec's name as written in configuration and reports.
    pub fn name(self) -> &'static str {
        match self {
            Self::Raw => "raw",
            Self::Rvl => "rvl",
            Self::Zstd => "zstd",
            Self::RvlZstd => "rvl_zstd",
        }
    }
}

impl fmt::Display for DepthCodec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for DepthCodec {
    type Err = CodecError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|codec| codec.name() == s)
            .ok_or_else(|| CodecError::UnknownCodec { name: s.to_owned() })
    }
}

/// Why a payload could not be encoded or decoded.
#[derive(Debug, thiserror::Error)]
pub enum CodecError {
    #[error("{codec} payload ends before the frame's last pixel")]
    Truncated { codec: &'static str },
    #[error("{codec} payload carries data past the frame's last pixel")]
    Inflated { codec: &'static str },
    #[error("{codec} payload is malformed: {reason}")]
    Malformed {
        codec: &'static str,
        reason: &'static str,
    },
    #[error("raw payload is {actual_bytes} bytes, the frame needs {expected_bytes}")]
    RawSize {
        actual_bytes: usize,
        expected_bytes: usize,
    },
    #[error("zstd failed ({codec}): {message}")]
    Zstd {
        codec: &'static str,
        message: String,
    },
    #[error("unknown depth codec {name:?} (known: raw, rvl, zstd, rvl_zstd)")]
    UnknownCodec { name: String },
}

fn zstd_error(codec: &'static str, error: std::io::Error) -> CodecError {
    CodecError::Zstd {
        codec,
        message: error.to_string(),
    }
}

/// Encodes depth frames; holds the zstd context and scratch space between frames.
pub struct DepthEncoder {
    compressor: zstd::bulk::Compressor<'static>,
    scratch: Vec<u8>,
}

impl fmt::Debug for DepthEncoder {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("DepthEncoder").finish_non_exhaustive()
    }
}

impl DepthEncoder {
    /// An encoder that writes zstd at `zstd_level` (1 is fast; see [`DEFAULT_ZSTD_LEVEL`]).
    pub fn new(zstd_level: i32) -> Result<Self, CodecError> {
        let mut compressor =
            zstd::bulk::Compressor::new(zstd_level).map_err(|e| zstd_error("zstd", e))?;
        compressor
            .set_parameter(CParameter::WindowLog(ZSTD_WINDOW_LOG))
            .map_err(|e| zstd_error("zstd", e))?;
        Ok(Self {
            compressor,
            scratch: Vec::new(),
        })
    }

    /// Replaces `out` with `pixels` encoded by `codec`.
    pub fn encode_into(
        &mut self,
        codec: DepthCodec,
        pixels: &[u16],
        out: &mut Vec<u8>,
    ) -> Result<(), CodecError> {
        out.clear();
        match codec {
            DepthCodec::Raw => {
                let bytes = raw_bytes(pixels, &mut self.scratch);
                out.extend_from_slice(bytes);
            }
            DepthCodec::Rvl => rvl::encode_into(pixels, out),
            DepthCodec::Zstd => {
                let bytes = raw_bytes(pixels, &mut self.scratch);
                compress(&mut self.compressor, "zstd", bytes, out)?;
            }
            DepthCodec::RvlZstd => {
                self.scratch.clear();
                rvl::encode_into(pixels, &mut self.scratch);
                compress(&mut self.compressor, "rvl_zstd", &self.scratch, out)?;
            }
        }
        Ok(())
    }
}

/// The pixels as little-endian bytes: a view on little-endian machines, a copy otherwise.
fn raw_bytes<'a>(pixels: &'a [u16], scratch: &'a mut Vec<u8>) -> &'a [u8] {
    if cfg!(target_endian = "little") {
        bytemuck::cast_slice(pixels)
    } else {
        scratch.clear();
        for pixel in pixels {
            scratch.extend_from_slice(&pixel.to_le_bytes());
        }
        scratch
    }
}

fn compress(
    compressor: &mut zstd::bulk::Compressor<'static>,
    codec: &'static str,
    input: &[u8],
    out: &mut Vec<u8>,
) -> Result<(), CodecError> {
    out.reserve(zstd::zstd_safe::compress_bound(input.len()));
    let written = compressor
        .compress_to_buffer(input, out)
        .map_err(|e| zstd_error(codec, e))?;
    debug_assert_eq!(written, out.len());
    Ok(())
}

/// Decodes depth frames; holds the zstd contexts and a fixed chunk buffer between frames.
pub struct DepthDecoder {
    bulk: zstd::bulk::Decompressor<'static>,
    stream: zstd::stream::raw::Decoder<'static>,
    chunk: Vec<u8>,
}

impl fmt::Debug for DepthDecoder {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("DepthDecoder").finish_non_exhaustive()
    }
}

/// Bytes of decompressed RVL handed to the RVL decoder at a time.
const CHUNK_BYTES: usize = 32 * 1024;

impl DepthDecoder {
    pub fn new() -> Result<Self, CodecError> {
        let mut bulk = zstd::bulk::Decompressor::new().map_err(|e| zstd_error("zstd", e))?;
        bulk.set_parameter(DParameter::WindowLogMax(ZSTD_WINDOW_LOG))
            .map_err(|e| zstd_error("zstd", e))?;
        let mut stream =
            zstd::stream::raw::Decoder::new().map_err(|e| zstd_error("rvl_zstd", e))?;
        stream
            .set_parameter(DParameter::WindowLogMax(ZSTD_WINDOW_LOG))
            .map_err(|e| zstd_error("rvl_zstd", e))?;
        Ok(Self {
            bulk,
            stream,
            chunk: vec![0; CHUNK_BYTES],
        })
    }

    /// Decodes `payload` (in `codec`) into `out`, whose length is the frame's pixel count
    /// (width × height). On error `out` holds garbage and must not be used.
    pub fn decode_into(
        &mut self,
        codec: DepthCodec,
        payload: &[u8],
        out: &mut [u16],
    ) -> Result<(), CodecError> {
        match codec {
            DepthCodec::Raw => {
                if payload.len() != out.len() * 2 {
                    return Err(CodecError::RawSize {
                        actual_bytes: payload.len(),
                        expected_bytes: out.len() * 2,
                    });
                }
                let bytes: &mut [u8] = bytemuck::cast_slice_mut(out);
                bytes.copy_from_slice(payload);
                if cfg!(target_endian = "big") {
                    for pixel in out.iter_mut() {
                        *pixel = u16::from_le(*pixel);
                    }
                }
                Ok(())
            }
            DepthCodec::Rvl => rvl::decode_into(payload, out),
            DepthCodec::Zstd => {
                let expected = out.len() * 2;
                let bytes: &mut [u8] = bytemuck::cast_slice_mut(out);
                let written = self
                    .bulk
                    .decompress_to_buffer(payload, bytes)
                    .map_err(|e| {
                        if e.to_string().contains("Destination buffer is too small") {
                            CodecError::Inflated { codec: "zstd" }
                        } else {
                            zstd_error("zstd", e)
                        }
                    })?;
                if written != expected {
                    return Err(CodecError::Truncated { codec: "zstd" });
                }
                if cfg!(target_endian = "big") {
                    for pixel in out.iter_mut() {
                        *pixel = u16::from_le(*pixel);
                    }
                }
                Ok(())
            }
            DepthCodec::RvlZstd => {
                self.stream
                    .reinit()
                    .map_err(|e| zstd_error("rvl_zstd", e))?;
                let mut source = ZstdWords {
                    decoder: &mut self.stream,
                    input: payload,
                    chunk: &mut self.chunk,
                    start: 0,
                    end: 0,
                    frame_done: false,
                };
                rvl::decode_from(&mut source, out)
            }
        }
    }
}

/// A stream of 32-bit words that the RVL decoder pulls from.
pub(crate) trait WordSource {
    /// The next word, or `None` at the end of the payload.
    fn next_word(&mut self) -> Result<Option<u32>, CodecError>;
    /// Succeeds when nothing is left after the last word taken.
    fn finish(&mut self) -> Result<(), CodecError>;
}

/// Words decompressed from a zstd frame, a chunk at a time.
struct ZstdWords<'a> {
    decoder: &'a mut zstd::stream::raw::Decoder<'static>,
    input: &'a [u8],
    chunk: &'a mut [u8],
    start: usize,
    end: usize,
    frame_done: bool,
}

impl ZstdWords<'_> {
    /// Moves the unread tail to the front and decompresses more after it.
    fn refill(&mut self) -> Result<(), CodecError> {
        self.chunk.copy_within(self.start..self.end, 0);
        self.end -= self.start;
        self.start = 0;
        while !self.frame_done && self.end < self.chunk.len() {
            let status = self
                .decoder
                .run_on_buffers(self.input, &mut self.chunk[self.end..])
                .map_err(|e| zstd_error("rvl_zstd", e))?;
            self.input = &self.input[status.bytes_read..];
            self.end += status.bytes_written;
            if status.remaining == 0 {
                self.frame_done = true;
            } else if status.bytes_read == 0 && status.bytes_written == 0 {
                if self.input.is_empty() {
                    // The frame wants more input than the payload holds.
                    return Err(CodecError::Truncated { codec: "rvl_zstd" });
                }
                return Err(CodecError::Malformed {
                    codec: "rvl_zstd",
                    reason: "zstd made no progress",
                });
            }
        }
        Ok(())
    }
}

impl WordSource for ZstdWords<'_> {
    #[inline]
    fn next_word(&mut self) -> Result<Option<u32>, CodecError> {
        if self.end - self.start < 4 {
            self.refill()?;
            if self.end - self.start < 4 {
                if self.end != self.start {
                    return Err(CodecError::Malformed {
                        codec: "rvl_zstd",
                        reason: "RVL stream is not a whole number of 32-bit words",
                    });
                }
                return Ok(None);
            }
        }
        let b = &self.chunk[self.start..self.start + 4];
        self.start += 4;
        Ok(Some(u32::from_le_bytes([b[0], b[1], b[2], b[3]])))
    }

    fn finish(&mut self) -> Result<(), CodecError> {
        if self.start != self.end {
            return Err(CodecError::Inflated { codec: "rvl_zstd" });
        }
        self.refill()?;
        if self.end != 0 || !self.input.is_empty() {
            return Err(CodecError::Inflated { codec: "rvl_zstd" });
        }
        if !self.frame_done {
            return Err(CodecError::Truncated { codec: "rvl_zstd" });
        }
        Ok(())
    }
}

/// One-shot: `pixels` encoded by `codec` at [`DEFAULT_ZSTD_LEVEL`].
pub fn encode(codec: DepthCodec, pixels: &[u16]) -> Result<Vec<u8>, CodecError> {
    let mut out = Vec::new();
    DepthEncoder::new(DEFAULT_ZSTD_LEVEL)?.encode_into(codec, pixels, &mut out)?;
    Ok(out)
}

/// One-shot: decodes a `pixel_count`-pixel frame. Allocates exactly `pixel_count` pixels.
pub fn decode(
    codec: DepthCodec,
    payload: &[u8],
    pixel_count: usize,
) -> Result<Vec<u16>, CodecError> {
    let mut out = vec![0u16; pixel_count];
    DepthDecoder::new()?.decode_into(codec, payload, &mut out)?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(n: usize) -> Vec<u16> {
        (0..n)
            .map(|i| {
                if i % 13 < 3 {
                    0
                } else {
                    1000 + (i % 97) as u16 * 3
                }
            })
            .collect()
    }

    #[test]
    fn every_codec_round_trips() {
        let pixels = sample(5000);
        for codec in DepthCodec::ALL {
            let payload = encode(codec, &pixels).unwrap();
            assert_eq!(
                decode(codec, &payload, pixels.len()).unwrap(),
                pixels,
                "{codec}"
            );
        }
    }

    #[test]
    fn zstd_frames_with_large_windows_are_refused() {
        // An RVL stream of noise, zstd-compressed with a 1 MiB window: a decoder that took
        // it would allocate that window. The frame's own size is what the window covers.
        let pixels: Vec<u16> = (0..200_000u32)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 16) as u16 | 1)
            .collect();
        let mut rvl_stream = Vec::new();
        rvl::encode_into(&pixels, &mut rvl_stream);
        assert!(rvl_stream.len() > 1 << ZSTD_WINDOW_LOG);
        let mut compressor = zstd::bulk::Compressor::new(1).unwrap();
        compressor.set_parameter(CParameter::WindowLog(20)).unwrap();
        let payload = compressor.compress(&rvl_stream).unwrap();
        let mut out = vec![0u16; pixels.len()];
        let result =
            DepthDecoder::new()
                .unwrap()
                .decode_into(DepthCodec::RvlZstd, &payload, &mut out);
        assert!(matches!(result, Err(CodecError::Zstd { .. })), "{result:?}");
        // The same stream from our encoder decodes.
        let ours = encode(DepthCodec::RvlZstd, &pixels).unwrap();
        assert_eq!(
            decode(DepthCodec::RvlZstd, &ours, pixels.len()).unwrap(),
            pixels
        );
    }

    #[test]
    fn names_parse_back() {
        for codec in DepthCodec::ALL {
            assert_eq!(codec.name().parse::<DepthCodec>().unwrap(), codec);
        }
        assert!("png".parse::<DepthCodec>().is_err());
    }

    #[test]
    fn every_codec_rejects_truncation_and_inflation() {
        let pixels = sample(20_000);
        for codec in DepthCodec::ALL {
            let payload = encode(codec, &pixels).unwrap();
            for cut in [1, 4, payload.len() / 2, payload.len() - 1] {
                assert!(
                    decode(codec, &payload[..payload.len() - cut], pixels.len()).is_err(),
                    "{codec} accepted a payload cut by {cut}"
                );
            }
            let mut inflated = payload.clone();
            inflated.extend_from_slice(&payload);
            assert!(
                decode(codec, &inflated, pixels.len()).is_err(),
                "{codec} accepted a doubled payload"
            );
            assert!(
                decode(codec, &payload, pixels.len() + 1).is_err(),
                "{codec} filled a larger frame"
            );
            assert!(
                decode(codec, &payload, pixels.len() - 1).is_err(),
                "{codec} filled a smaller frame"
            );
        }
    }
}
