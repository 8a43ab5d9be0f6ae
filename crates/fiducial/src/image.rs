//! 8-bit grayscale images, and reading and writing them as PNG.

use std::io::Cursor;
use std::path::Path;

use crate::FiducialError;

/// An 8-bit grayscale image, row-major, no padding.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GrayImage {
    width: u32,
    height: u32,
    pixels: Vec<u8>,
}

impl GrayImage {
    /// An image of one grey level.
    pub fn filled(width: u32, height: u32, level: u8) -> Result<Self, FiducialError> {
        check_size(width, height)?;
        Ok(Self {
            width,
            height,
            pixels: vec![level; width as usize * height as usize],
        })
    }

    /// Wraps a row-major pixel buffer; its length must be `width * height`.
    pub fn from_pixels(width: u32, height: u32, pixels: Vec<u8>) -> Result<Self, FiducialError> {
        check_size(width, height)?;
        if pixels.len() != width as usize * height as usize {
            return Err(FiducialError::BadImageSize {
                width,
                height,
                pixels: pixels.len(),
                reason: "pixel count is not width times height",
            });
        }
        Ok(Self {
            width,
            height,
            pixels,
        })
    }

    pub fn width(&self) -> u32 {
        self.width
    }

    pub fn height(&self) -> u32 {
        self.height
    }

    /// The pixels, row-major.
    pub fn pixels(&self) -> &[u8] {
        &self.pixels
    }

    pub fn pixels_mut(&mut self) -> &mut [u8] {
        &mut self.pixels
    }

    pub fn into_pixels(self) -> Vec<u8> {
        self.pixels
    }

    /// The pixel at column `x`, row `y`, or `None` outside the image.
    pub fn get(&self, x: u32, y: u32) -> Option<u8> {
        (x < self.width && y < self.height)
            .then(|| self.pixels[y as usize * self.width as usize + x as usize])
    }

    /// Reads a PNG file: 8-bit grayscale, or 8-bit RGB/RGBA (converted to luma, alpha
    /// composited on white), or palette and 1/2/4-bit grayscale (expanded). 16-bit
    /// images are refused with [`FiducialError::UnsupportedPixelFormat`].
    pub fn read_png(path: &Path) -> Result<Self, FiducialError> {
        let bytes = std::fs::read(path).map_err(|source| FiducialError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::decode_png(&bytes, &path.display().to_string())
    }

    /// Decodes PNG bytes; `context` names the source in errors.
    pub fn decode_png(bytes: &[u8], context: &str) -> Result<Self, FiducialError> {
        let png_error = |error: png::DecodingError| FiducialError::Png {
            context: context.to_owned(),
            message: error.to_string(),
        };
        let mut decoder = png::Decoder::new(Cursor::new(bytes));
        decoder.set_transformations(png::Transformations::EXPAND);
        let mut reader = decoder.read_info().map_err(png_error)?;
        let (color, depth) = reader.output_color_type();
        if depth != png::BitDepth::Eight {
            return Err(FiducialError::UnsupportedPixelFormat {
                color: format!("{color:?}"),
                bits_per_sample: depth as u8,
            });
        }
        let size = reader
            .output_buffer_size()
            .ok_or_else(|| FiducialError::Png {
                context: context.to_owned(),
                message: "image too large".to_owned(),
            })?;
        let mut buffer = vec![0; size];
        let frame = reader.next_frame(&mut buffer).map_err(png_error)?;
        let (width, height) = (frame.width, frame.height);
        check_size(width, height)?;
        let n = width as usize * height as usize;
        let channels = color.samples();
        let line = frame.line_size;
        if line < width as usize * channels || buffer.len() < line * height as usize {
            return Err(FiducialError::Png {
                context: context.to_owned(),
                message: "short pixel data".to_owned(),
            });
        }
        let mut pixels = Vec::with_capacity(n);
        for row in buffer.chunks_exact(line).take(height as usize) {
            let row = &row[..width as usize * channels];
            match color {
                png::ColorType::Grayscale => pixels.extend_from_slice(row),
                png::ColorType::GrayscaleAlpha => pixels.extend(
                    row.chunks_exact(2)
                        .map(|p| over_white(u32::from(p[0]), p[1])),
                ),
                png::ColorType::Rgb => pixels.extend(row.chunks_exact(3).map(|p| luma(p) as u8)),
                png::ColorType::Rgba => {
                    pixels.extend(row.chunks_exact(4).map(|p| over_white(luma(p), p[3])))
                }
                png::ColorType::Indexed => {
                    return Err(FiducialError::UnsupportedPixelFormat {
                        color: "Indexed".to_owned(),
                        bits_per_sample: 8,
                    });
                }
            }
        }
        Self::from_pixels(width, height, pixels)
    }

    /// Encodes the image as an 8-bit grayscale PNG.
    pub fn encode_png(&self) -> Result<Vec<u8>, FiducialError> {
        let png_error = |error: png::EncodingError| FiducialError::Png {
            context: "encoding".to_owned(),
            message: error.to_string(),
        };
        let mut out = Vec::new();
        let mut encoder = png::Encoder::new(&mut out, self.width, self.height);
        encoder.set_color(png::ColorType::Grayscale);
        encoder.set_depth(png::BitDepth::Eight);
        let mut writer = encoder.write_header().map_err(png_error)?;
        writer.write_image_data(&self.pixels).map_err(png_error)?;
        writer.finish().map_err(png_error)?;
        Ok(out)
    }

    /// Writes the image as an 8-bit grayscale PNG file.
    pub fn write_png(&self, path: &Path) -> Result<(), FiducialError> {
        let bytes = self.encode_png()?;
        std::fs::write(path, bytes).map_err(|source| FiducialError::Io {
            path: path.to_path_buf(),
            source,
        })
    }
}

fn check_size(width: u32, height: u32) -> Result<(), FiducialError> {
    let max = crate::camera::MAX_IMAGE_SIDE_PX;
    if width == 0 || height == 0 || width > max || height > max {
        return Err(FiducialError::BadImageSize {
            width,
            height,
            pixels: 0,
            reason: "each side must be 1 to 32768 px",
        });
    }
    Ok(())
}

/// Rec. 601 luma of an RGB sample, 0..=255.
fn luma(p: &[u8]) -> u32 {
    (299 * u32::from(p[0]) + 587 * u32::from(p[1]) + 114 * u32::from(p[2]) + 500) / 1000
}

/// A grey level with alpha, composited over white (the tags' printed background).
fn over_white(level: u32, alpha: u8) -> u8 {
    let a = u32::from(alpha);
    ((level * a + 255 * (255 - a) + 127) / 255) as u8
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_round_trip() {
        let image = GrayImage::from_pixels(3, 2, vec![0, 50, 100, 150, 200, 255]).unwrap();
        let bytes = image.encode_png().unwrap();
        assert_eq!(GrayImage::decode_png(&bytes, "test").unwrap(), image);
    }

    #[test]
    fn garbage_and_sixteen_bit_pngs_are_clear_errors() {
        let error = GrayImage::decode_png(b"not a png at all", "garbage").unwrap_err();
        assert!(matches!(error, FiducialError::Png { .. }), "{error}");

        let mut bytes = Vec::new();
        let mut encoder = png::Encoder::new(&mut bytes, 2, 2);
        encoder.set_color(png::ColorType::Grayscale);
        encoder.set_depth(png::BitDepth::Sixteen);
        let mut writer = encoder.write_header().unwrap();
        writer.write_image_data(&[0u8; 8]).unwrap();
        writer.finish().unwrap();
        let error = GrayImage::decode_png(&bytes, "deep").unwrap_err();
        assert!(
            matches!(
                error,
                FiducialError::UnsupportedPixelFormat {
                    bits_per_sample: 16,
                    ..
                }
            ),
            "{error}"
        );

        // A truncated file: the header survives, the data does not.
        let good = GrayImage::filled(64, 64, 9).unwrap().encode_png().unwrap();
        let error = GrayImage::decode_png(&good[..good.len() / 2], "cut").unwrap_err();
        assert!(matches!(error, FiducialError::Png { .. }), "{error}");
    }

    #[test]
    fn sizes_are_checked() {
        assert!(GrayImage::from_pixels(2, 2, vec![0; 3]).is_err());
        assert!(GrayImage::filled(0, 5, 0).is_err());
    }
}
