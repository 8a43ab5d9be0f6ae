//! CDR as ROS 2 puts it on the wire: a 4-byte encapsulation header (`00 01 00 00`,
//! little-endian plain CDR, as Fast-CDR writes on every little-endian host) and the message in
//! classic CDR (XCDR1), aligned from the byte after the header. The encoding itself is the
//! `cdr-encoding` crate's serde implementation (the one RustDDS and `ros2-client` use); this
//! module adds the header, both byte orders on decode, and a bound on what trails.

use byteorder::{BigEndian, LittleEndian};
use serde::{Deserialize, Serialize};

/// The encapsulation identifiers of plain CDR (REP-2007 / DDS-XTypes 7.6.3.1.2).
const CDR_BE: [u8; 2] = [0x00, 0x00];
const CDR_LE: [u8; 2] = [0x00, 0x01];

/// At most this many bytes may trail the message: writers that pad the payload to a multiple
/// of four (some DDS implementations do) are accepted; anything longer is not the message.
const MAX_TRAILING: usize = 3;

/// Why a payload is not the message.
#[derive(Debug, thiserror::Error)]
pub enum CdrError {
    #[error("payload of {0} bytes is shorter than the 4-byte CDR encapsulation header")]
    NoHeader(usize),
    #[error(
        "encapsulation {0:02x}{1:02x} is not plain CDR (0000 big-endian or 0001 little-endian)"
    )]
    Encapsulation(u8, u8),
    #[error("CDR: {0}")]
    Decode(#[from] cdr_encoding::Error),
    #[error("{trailing} bytes trail the message (of {total}): not this type")]
    Trailing { trailing: usize, total: usize },
}

/// The message as a CDR payload with its encapsulation header.
pub fn encode<T: Serialize>(message: &T) -> Vec<u8> {
    let mut out = Vec::with_capacity(64);
    encode_into(message, &mut out);
    out
}

/// [`encode`] into a reused buffer (cleared first).
pub fn encode_into<T: Serialize>(message: &T, out: &mut Vec<u8>) {
    out.clear();
    out.extend_from_slice(&CDR_LE);
    out.extend_from_slice(&[0, 0]);
    // Writing to a Vec cannot fail, and our messages have no map or unsized sequence.
    if let Err(e) = cdr_encoding::to_writer::<T, LittleEndian, _>(&mut *out, message) {
        unreachable!("CDR encoding of a ROS message into memory failed: {e}");
    }
}

/// The message in `payload`, which must start with the encapsulation header.
pub fn decode<'de, T: Deserialize<'de>>(payload: &'de [u8]) -> Result<T, CdrError> {
    let Some((header, body)) = payload.split_first_chunk::<4>() else {
        return Err(CdrError::NoHeader(payload.len()));
    };
    let (message, used) = match [header[0], header[1]] {
        CDR_LE => cdr_encoding::from_bytes::<T, LittleEndian>(body)?,
        CDR_BE => cdr_encoding::from_bytes::<T, BigEndian>(body)?,
        _ => return Err(CdrError::Encapsulation(header[0], header[1])),
    };
    let trailing = body.len() - used;
    if trailing > MAX_TRAILING {
        return Err(CdrError::Trailing {
            trailing,
            total: payload.len(),
        });
    }
    Ok(message)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros2::msg::{Header, Time};

    #[test]
    fn a_header_has_the_layout_fast_cdr_writes() {
        let header = Header {
            stamp: Time { sec: 1, nanosec: 2 },
            frame_id: "ab".into(),
        };
        let bytes = encode(&header);
        // header, sec, nanosec, string length 3 (with its NUL), "ab\0"
        assert_eq!(
            bytes,
            [
                0, 1, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0, 3, 0, 0, 0, b'a', b'b', 0
            ]
        );
        assert_eq!(decode::<Header>(&bytes).unwrap(), header);
    }

    #[test]
    fn big_endian_payloads_decode_too() {
        let bytes = [0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0, 1, 0];
        let header: Header = decode(&bytes).unwrap();
        assert_eq!(header.stamp, Time { sec: 1, nanosec: 2 });
        assert_eq!(header.frame_id, "");
    }

    #[test]
    fn bad_payloads_are_errors_not_panics() {
        assert!(matches!(
            decode::<Header>(&[0, 1]),
            Err(CdrError::NoHeader(2))
        ));
        assert!(matches!(
            decode::<Header>(&[0, 7, 0, 0, 1, 0, 0, 0]),
            Err(CdrError::Encapsulation(0, 7))
        ));
        let good = encode(&Header::default());
        for cut in 4..good.len() {
            assert!(decode::<Header>(&good[..cut]).is_err(), "cut at {cut}");
        }
        let mut long = good.clone();
        long.extend_from_slice(&[0; 8]);
        assert!(matches!(
            decode::<Header>(&long),
            Err(CdrError::Trailing { trailing: 8, .. })
        ));
        // A string length far past the end.
        let mut huge = good;
        huge[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(decode::<Header>(&huge).is_err());
    }
}
