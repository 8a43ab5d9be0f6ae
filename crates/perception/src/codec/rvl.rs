//! RVL: run-length and variable-length coding of depth (A. D. Wilson, "Fast Lossless Depth
//! Image Compression", ISS 2017).
//!
//! The image is scanned in row-major order as alternating runs: a run of zeros (invalid
//! pixels), then a run of valid pixels. Each run length is written as a variable-length
//! integer; each valid pixel is written as the zig-zag mapped difference from the previous
//! valid pixel. Variable-length integers are written three bits at a time, lowest first,
//! in 4-bit nibbles whose top bit says "more follow". Nibbles are packed eight to a 32-bit
//! word, the first nibble in the word's top bits, and words are stored little-endian.
//! That is the layout of the paper's reference code on a little-endian machine.
//!
//! This module is written from the paper's description; it adds nothing to the stream (no
//! header): the caller knows the pixel count from the frame's metadata.
//!
//! The decoder is total. It reads words through bounds-checked slices, checks that every
//! run fits in the remaining pixels and that each value fits in 16 bits, and rejects a
//! payload that ends early ([`CodecError::Truncated`]) or carries data past the last
//! pixel ([`CodecError::Inflated`]).

use super::{CodecError, WordSource};

/// The largest RVL stream, in bytes, that `pixel_count` pixels can produce: just over 4
/// bytes a pixel.
///
/// Per pixel a value takes at most 6 nibbles (a 17-bit zig-zag delta). Every pair of runs
/// but the first starts with at least one zero pixel, so a pair of runs costs at most 2
/// nibbles a pixel it covers (runs of one pixel each); the first pair may add 2 more.
pub fn max_encoded_len(pixel_count: usize) -> usize {
    let nibbles = pixel_count.saturating_mul(8).saturating_add(2 * 11);
    nibbles.div_ceil(8).saturating_mul(4)
}

/// Packs nibbles into 32-bit words, first nibble in the top bits. Bits gather in a 64-bit
/// accumulator and leave a word at a time.
struct NibbleWriter<'a> {
    out: &'a mut Vec<u8>,
    acc: u64,
    /// Valid low bits in `acc` (always < 32 between calls).
    bits: u32,
}

impl<'a> NibbleWriter<'a> {
    fn new(out: &'a mut Vec<u8>) -> Self {
        Self {
            out,
            acc: 0,
            bits: 0,
        }
    }

    /// Appends the `count` low bits of `code` (at most 32), first bit highest.
    #[inline(always)]
    fn put_bits(&mut self, code: u64, count: u32) {
        self.acc = (self.acc << count) | code;
        self.bits += count;
        if self.bits >= 32 {
            self.bits -= 32;
            let word = (self.acc >> self.bits) as u32;
            self.out.extend_from_slice(&word.to_le_bytes());
        }
    }

    /// The variable-length code of `value`: 3 bits a nibble, lowest first, top bit set on
    /// every nibble but the last.
    #[inline(always)]
    fn put_vle(&mut self, value: u32) {
        // Up to three nibbles from the table: no data-dependent branch for the common
        // small deltas of noisy depth.
        if let Some(&entry) = VLE_ENCODE.get(value as usize) {
            self.put_bits(u64::from(entry & 0xFFFF), entry >> 16);
            return;
        }
        let (code, count) = vle_code(value);
        // At most 11 nibbles (44 bits): split so that each put is at most 32 bits.
        if count > 32 {
            self.put_bits(code >> 32, count - 32);
            self.put_bits(code & 0xFFFF_FFFF, 32);
        } else {
            self.put_bits(code, count);
        }
    }

    fn finish(self) {
        if self.bits > 0 {
            let word = (self.acc << (32 - self.bits)) as u32;
            self.out.extend_from_slice(&word.to_le_bytes());
        }
    }
}

/// The codes of the values below 512 (at most three nibbles): `code | bit_count << 16`,
/// the first nibble highest in `code`.
static VLE_ENCODE: [u32; 512] = build_vle_encode();

const fn build_vle_encode() -> [u32; 512] {
    let mut table = [0u32; 512];
    let mut value = 0;
    while value < 512 {
        let (code, count) = vle_code(value as u32);
        // Three nibbles at most: the code fits in 12 bits.
        table[value] = code as u32 | (count << 16);
        value += 1;
    }
    table
}

/// The variable-length code of `value` and its length in bits: 3 bits a nibble, lowest
/// first (the first nibble highest in the code), top bit set on every nibble but the last.
const fn vle_code(value: u32) -> (u64, u32) {
    let mut rest = value;
    let mut code: u64 = 0;
    let mut count = 0u32;
    loop {
        let mut nibble = (rest & 0x7) as u64;
        rest >>= 3;
        if rest != 0 {
            nibble |= 0x8;
        }
        code = (code << 4) | nibble;
        count += 4;
        if rest == 0 {
            break;
        }
    }
    (code, count)
}

/// The values of every 12-bit prefix (three nibbles) that holds a whole code:
/// `value | nibbles_used << 12`; 0 where the code runs past three nibbles.
static VLE_DECODE: [u16; 4096] = build_vle_decode();

const fn build_vle_decode() -> [u16; 4096] {
    let mut table = [0u16; 4096];
    let mut prefix = 0;
    while prefix < 4096 {
        let n0 = (prefix >> 8) as u16;
        let n1 = ((prefix >> 4) & 0xF) as u16;
        let n2 = (prefix & 0xF) as u16;
        table[prefix] = if n0 & 0x8 == 0 {
            n0 | (1 << 12)
        } else if n1 & 0x8 == 0 {
            (n0 & 0x7) | (n1 << 3) | (2 << 12)
        } else if n2 & 0x8 == 0 {
            (n0 & 0x7) | ((n1 & 0x7) << 3) | (n2 << 6) | (3 << 12)
        } else {
            0
        };
        prefix += 1;
    }
    table
}

/// Zig-zag maps a signed delta to an unsigned value (0, -1, 1, -2, ... → 0, 1, 2, 3, ...).
#[inline(always)]
fn zigzag(delta: i32) -> u32 {
    ((delta << 1) ^ (delta >> 31)) as u32
}

#[inline(always)]
fn unzigzag(value: u32) -> i32 {
    ((value >> 1) as i32) ^ -((value & 1) as i32)
}

/// Appends the RVL encoding of `pixels` to `out` (which is not cleared).
pub fn encode_into(pixels: &[u16], out: &mut Vec<u8>) {
    // Typical depth compresses 3–5:1; reserve for 2:1 so that most frames never regrow.
    out.reserve(pixels.len());
    let mut writer = NibbleWriter::new(out);
    let mut previous: i32 = 0;
    let mut i = 0;
    let n = pixels.len();
    while i < n {
        let zeros_start = i;
        while i < n && pixels[i] == 0 {
            i += 1;
        }
        writer.put_vle((i - zeros_start) as u32);
        let valid_start = i;
        while i < n && pixels[i] != 0 {
            i += 1;
        }
        writer.put_vle((i - valid_start) as u32);
        for &pixel in &pixels[valid_start..i] {
            let current = i32::from(pixel);
            writer.put_vle(zigzag(current - previous));
            previous = current;
        }
    }
    writer.finish();
}

/// Words of an in-memory RVL payload, bounds-checked.
struct SliceWords<'a> {
    words: std::slice::ChunksExact<'a, u8>,
}

impl WordSource for SliceWords<'_> {
    #[inline(always)]
    fn next_word(&mut self) -> Result<Option<u32>, CodecError> {
        Ok(self
            .words
            .next()
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]])))
    }

    fn finish(&mut self) -> Result<(), CodecError> {
        if self.words.next().is_some() {
            return Err(CodecError::Inflated { codec: "rvl" });
        }
        Ok(())
    }
}

/// Reads nibbles from a word source, first nibble in a word's top bits. Words are pulled
/// into a 64-bit accumulator (valid bits at the top), so most nibbles cost a shift.
struct NibbleReader<'a, S: WordSource> {
    source: &'a mut S,
    acc: u64,
    /// Valid bits at the top of `acc`.
    bits: u32,
}

const VLE_TOO_LONG: CodecError = CodecError::Malformed {
    codec: "rvl",
    reason: "variable-length integer longer than 32 bits",
};

const VALUE_TOO_LONG: CodecError = CodecError::Malformed {
    codec: "rvl",
    reason: "pixel delta longer than 17 bits",
};

impl<S: WordSource> NibbleReader<'_, S> {
    /// Tops the accumulator up to more than 32 bits while the source has words.
    #[inline(always)]
    fn refill(&mut self) -> Result<(), CodecError> {
        while self.bits <= 32 {
            match self.source.next_word()? {
                Some(word) => {
                    self.acc |= u64::from(word) << (32 - self.bits);
                    self.bits += 32;
                }
                None => break,
            }
        }
        Ok(())
    }

    #[inline(always)]
    fn next_nibble(&mut self) -> Result<u32, CodecError> {
        if self.bits < 4 {
            self.refill()?;
            if self.bits < 4 {
                return Err(CodecError::Truncated { codec: "rvl" });
            }
        }
        let nibble = (self.acc >> 60) as u32;
        self.acc <<= 4;
        self.bits -= 4;
        Ok(nibble)
    }

    /// A variable-length integer of at most 32 bits (11 nibbles), every nibble checked.
    fn next_vle(&mut self) -> Result<u32, CodecError> {
        let mut value: u64 = 0;
        let mut shift = 0u32;
        loop {
            let nibble = self.next_nibble()?;
            value |= u64::from(nibble & 0x7) << shift;
            if nibble & 0x8 == 0 {
                break;
            }
            shift += 3;
            if shift > 30 {
                return Err(VLE_TOO_LONG);
            }
        }
        u32::try_from(value).map_err(|_| VLE_TOO_LONG)
    }

    /// A pixel's zig-zag delta: at most 6 nibbles (18 bits hold the 17-bit zig-zag range).
    #[inline(always)]
    fn next_value(&mut self) -> Result<u32, CodecError> {
        if self.bits <= 32 {
            self.refill()?;
        }
        if self.bits < 24 {
            // Near the end of the stream: the checked path.
            let value = self.next_vle()?;
            return if value >= 1 << 18 {
                Err(VALUE_TOO_LONG)
            } else {
                Ok(value)
            };
        }
        // A code of up to three nibbles, from the table.
        let entry = VLE_DECODE[(self.acc >> 52) as usize];
        if entry != 0 {
            let used = u32::from(entry >> 12) * 4;
            self.acc <<= used;
            self.bits -= used;
            return Ok(u32::from(entry & 0xFFF));
        }
        let mut value = 0u32;
        for i in 0..6 {
            let nibble = (self.acc >> 60) as u32;
            self.acc <<= 4;
            self.bits -= 4;
            value |= (nibble & 0x7) << (3 * i);
            if nibble & 0x8 == 0 {
                return Ok(value);
            }
        }
        Err(VALUE_TOO_LONG)
    }

    /// Succeeds when nothing but the zero padding of the last word is left.
    fn finish(self) -> Result<(), CodecError> {
        if self.bits >= 32 || self.acc != 0 {
            return Err(CodecError::Inflated { codec: "rvl" });
        }
        self.source.finish()
    }
}

/// Decodes an RVL stream into `out`, whose length is the frame's pixel count.
pub fn decode_into(payload: &[u8], out: &mut [u16]) -> Result<(), CodecError> {
    if !payload.len().is_multiple_of(4) {
        return Err(CodecError::Malformed {
            codec: "rvl",
            reason: "payload length is not a whole number of 32-bit words",
        });
    }
    let mut source = SliceWords {
        words: payload.chunks_exact(4),
    };
    decode_from(&mut source, out)
}

/// Decodes an RVL stream pulled from `source` into `out`.
pub(crate) fn decode_from<S: WordSource>(
    source: &mut S,
    out: &mut [u16],
) -> Result<(), CodecError> {
    let mut reader = NibbleReader {
        source,
        acc: 0,
        bits: 0,
    };
    let n = out.len();
    let mut previous: i32 = 0;
    let mut i = 0;
    while i < n {
        let zeros = reader.next_vle()? as usize;
        if zeros > n - i {
            return Err(CodecError::Malformed {
                codec: "rvl",
                reason: "run of zeros past the end of the frame",
            });
        }
        out[i..i + zeros].fill(0);
        i += zeros;
        let valid = reader.next_vle()? as usize;
        if valid > n - i {
            return Err(CodecError::Malformed {
                codec: "rvl",
                reason: "run of values past the end of the frame",
            });
        }
        if zeros == 0 && valid == 0 && i < n {
            return Err(CodecError::Malformed {
                codec: "rvl",
                reason: "empty run pair before the end of the frame",
            });
        }
        for slot in &mut out[i..i + valid] {
            let current = previous + unzigzag(reader.next_value()?);
            if !(1..=i32::from(u16::MAX)).contains(&current) {
                return Err(CodecError::Malformed {
                    codec: "rvl",
                    reason: "value outside 1..=65535 in a run of valid pixels",
                });
            }
            *slot = current as u16;
            previous = current;
        }
        i += valid;
    }
    reader.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zigzag_round_trips_the_full_delta_range() {
        for delta in [-65535, -2, -1, 0, 1, 2, 65535] {
            assert_eq!(unzigzag(zigzag(delta)), delta);
        }
        assert_eq!(zigzag(0), 0);
        assert_eq!(zigzag(-1), 1);
        assert_eq!(zigzag(1), 2);
    }

    #[test]
    fn known_small_stream() {
        // zeros=1, valid=2, deltas +5 (zigzag 10 = 0b1010 → nibbles 0xA, 0x1), -1 (zigzag 1).
        let mut out = Vec::new();
        encode_into(&[0, 5, 4], &mut out);
        // Nibbles: 1, 2, A, 1, 1 then three zero padding nibbles.
        assert_eq!(out, 0x12A1_1000u32.to_le_bytes());
        let mut back = [9u16; 3];
        decode_into(&out, &mut back).unwrap();
        assert_eq!(back, [0, 5, 4]);
    }

    #[test]
    fn rejects_truncation_inflation_and_overlong_runs() {
        let pixels: Vec<u16> = (0..1000).map(|i| (i % 7) * 300).collect();
        let mut payload = Vec::new();
        encode_into(&pixels, &mut payload);
        let mut out = vec![0u16; pixels.len()];
        assert!(matches!(
            decode_into(&payload[..payload.len() - 4], &mut out),
            Err(CodecError::Truncated { .. })
        ));
        let mut inflated = payload.clone();
        inflated.extend_from_slice(&[0, 0, 0, 0]);
        assert!(matches!(
            decode_into(&inflated, &mut out),
            Err(CodecError::Inflated { .. })
        ));
        // The same stream into a smaller frame: a run goes past the end.
        let mut small = vec![0u16; 10];
        assert!(decode_into(&payload, &mut small).is_err());
        assert!(decode_into(&payload[..3], &mut out).is_err());
    }

    #[test]
    fn adversarial_patterns_fit_the_bound() {
        let patterns: [&dyn Fn(usize) -> u16; 4] = [
            &|i| if i % 2 == 0 { 0 } else { 65535 },
            &|i| if i % 2 == 0 { 1 } else { 65535 },
            &|i| [0, 65535, 1][i % 3],
            &|i| {
                if i % 4 == 0 {
                    0
                } else {
                    (i as u16).wrapping_mul(40503) | 1
                }
            },
        ];
        for pattern in patterns {
            for n in [1usize, 2, 3, 7, 100, 4097] {
                let pixels: Vec<u16> = (0..n).map(pattern).collect();
                let mut payload = Vec::new();
                encode_into(&pixels, &mut payload);
                assert!(
                    payload.len() <= max_encoded_len(n),
                    "{} > {}",
                    payload.len(),
                    max_encoded_len(n)
                );
            }
        }
    }

    #[test]
    fn worst_case_fits_the_bound() {
        // Alternating zero / maximal jumps: every pixel opens runs and carries a large delta.
        let pixels: Vec<u16> = (0..4096)
            .map(|i| match i % 3 {
                0 => 0,
                1 => 65535,
                _ => 1,
            })
            .collect();
        let mut payload = Vec::new();
        encode_into(&pixels, &mut payload);
        assert!(payload.len() <= max_encoded_len(pixels.len()));
    }
}
