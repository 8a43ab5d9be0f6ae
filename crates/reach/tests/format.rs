//! The map file: every truncation and every flipped bit is an error, never a panic, and
//! the header's fields are what the format documents.

#![allow(clippy::unwrap_used)] // test helpers: a failure is a failed test

use sightline_reach::format::{FORMAT_VERSION, MAGIC};
use sightline_reach::test_support::synthetic_map;
use sightline_reach::{ReachError, ReachabilityMap};

fn bytes() -> Vec<u8> {
    synthetic_map(0.2, 64, 9).to_bytes()
}

#[test]
fn every_truncation_is_an_error() {
    let full = bytes();
    assert!(ReachabilityMap::from_bytes(&full).is_ok());
    for len in 0..full.len() {
        let err = ReachabilityMap::from_bytes(&full[..len]).unwrap_err();
        assert!(
            matches!(err, ReachError::Truncated { .. } | ReachError::NotAMap),
            "length {len}: {err}"
        );
    }
}

#[test]
fn every_flipped_bit_is_an_error() {
    let full = bytes();
    // Every bit of the header and the orientation set, then every 61st bit of the rest.
    let header = 8 + 4 + 64 + 8 + 8 + 8 + 24 + 12 + 1 + 4 + 8 + 64 * 32 + 4;
    let bits = (0..header * 8).chain((header * 8..full.len() * 8).step_by(61));
    let mut tried = 0;
    for bit in bits {
        let mut b = full.clone();
        b[bit / 8] ^= 1 << (bit % 8);
        assert!(
            ReachabilityMap::from_bytes(&b).is_err(),
            "bit {bit} flipped went unnoticed"
        );
        tried += 1;
    }
    assert!(tried > 15_000, "{tried}");
}

#[test]
fn trailing_bytes_and_foreign_files_are_errors() {
    let mut b = bytes();
    b.push(0);
    assert!(matches!(
        ReachabilityMap::from_bytes(&b),
        Err(ReachError::Corrupt { .. })
    ));
    let png = b"\x89PNG\r\n\x1a\n plus some more bytes";
    assert!(matches!(
        ReachabilityMap::from_bytes(png),
        Err(ReachError::NotAMap)
    ));
    let mut newer = bytes();
    newer[8..12].copy_from_slice(&(FORMAT_VERSION + 1).to_le_bytes());
    let err = ReachabilityMap::from_bytes(&newer).unwrap_err();
    assert!(matches!(err, ReachError::UnsupportedVersion { .. }));
    assert!(err.to_string().contains("version 2"), "{err}");
}

#[test]
fn the_header_holds_what_the_format_says() {
    let map = synthetic_map(0.2, 64, 9);
    let b = map.to_bytes();
    assert_eq!(&b[..8], &MAGIC);
    assert_eq!(
        u32::from_le_bytes(b[8..12].try_into().unwrap()),
        FORMAT_VERSION
    );
    let name_len = u16::from_le_bytes(b[12..14].try_into().unwrap()) as usize;
    assert_eq!(&b[14..14 + name_len], map.chain().robot_name.as_bytes());
    // The checksum is the last 8 bytes.
    assert_eq!(b.len(), {
        let strings: usize = [
            &map.chain().robot_name,
            &map.chain().base_link,
            &map.chain().tip_link,
        ]
        .iter()
        .map(|s| 2 + s.len())
        .sum();
        8 + 4 + strings + 8 + 8 + 8 + 24 + 12 + 1 + 4 + 8 + 64 * 32 + 4 + map.bits().len() * 8 + 8
    });
}

#[test]
fn files_that_are_not_there_or_not_maps_are_errors_naming_the_file() {
    let dir = std::env::temp_dir().join(format!("sightline-reach-format-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let missing = dir.join("missing.slreach");
    let err = ReachabilityMap::load(&missing, None).unwrap_err();
    assert!(matches!(err, ReachError::Io { .. }));
    let junk = dir.join("junk.slreach");
    std::fs::write(&junk, b"SLREACH\x1a\x01\x00\x00\x00").unwrap();
    let err = ReachabilityMap::load(&junk, None).unwrap_err();
    assert!(err.to_string().contains("junk.slreach"), "{err}");
    assert!(matches!(err.root(), ReachError::Truncated { .. }));
    std::fs::remove_dir_all(&dir).ok();
}
