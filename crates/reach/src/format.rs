//! The map file: a header that says what the map is for, the cell data, a checksum.
//!
//! All numbers little-endian. Strings are a `u16` byte length and UTF-8.
//!
//! | field | type |
//! |---|---|
//! | magic | 8 bytes `SLREACH` 0x1a |
//! | version | u32 ([`FORMAT_VERSION`]) |
//! | robot name, base link, tip link | 3 strings |
//! | chain hash ([`ChainId`]) | u64 |
//! | build-configuration hash | u64 |
//! | resolution, metres | f64 |
//! | grid minimum corner in the base frame, metres | 3 × f64 |
//! | cells along x, y, z | 3 × u32 |
//! | orientation-set kind (1 = super-Fibonacci) | u8 |
//! | orientation count `n` | u32 |
//! | the set's covering radius, radians | f64 |
//! | the set, quaternions `x, y, z, w` (`base_from_tip` rotations) | n × 4 × f64 |
//! | words per cell `w = ceil(n / 64)` | u32 |
//! | cell data: per cell in grid order (x fastest), `w` words, member `k` at bit `k % 64` of word `k / 64` | cells × w × u64 |
//! | FNV-1a 64 checksum of every byte before it | u64 |
//!
//! Reading is total: a file that is not a map, of another version, truncated, with
//! trailing bytes, a wrong checksum (any single changed byte is always caught) or
//! inconsistent contents is an error, never a panic, and nothing is allocated before the
//! sizes it implies have been checked against the file's length.

use std::io::Write;
use std::path::Path;

use nalgebra::{Point3, Quaternion, UnitQuaternion};

use crate::ReachError;
use crate::chain::{ChainId, Fnv64};
use crate::grid::Grid;
use crate::map::{OrientationSet, ReachabilityMap};
use crate::orientation;

pub const MAGIC: [u8; 8] = *b"SLREACH\x1a";
pub const FORMAT_VERSION: u32 = 1;
/// The orientation-set kind of the super-Fibonacci set.
pub const KIND_SUPER_FIBONACCI: u8 = 1;
/// Bounds that keep a corrupt header from asking for absurd sizes.
const MAX_ORIENTATIONS: usize = 1 << 16;
const MAX_CELLS_PER_AXIS: usize = 1 << 12;

impl ReachabilityMap {
    /// The file's bytes.
    pub fn to_bytes(&self) -> Vec<u8> {
        let n = self.orientations.len();
        let mut out =
            Vec::with_capacity(200 + n * 32 + self.bits.len() * 8 + self.chain.robot_name.len());
        out.extend_from_slice(&MAGIC);
        out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        for s in [
            &self.chain.robot_name,
            &self.chain.base_link,
            &self.chain.tip_link,
        ] {
            let bytes = s.as_bytes();
            let len = bytes.len().min(u16::MAX as usize);
            out.extend_from_slice(&(len as u16).to_le_bytes());
            out.extend_from_slice(&bytes[..len]);
        }
        out.extend_from_slice(&self.chain.hash.to_le_bytes());
        out.extend_from_slice(&self.build_hash.to_le_bytes());
        out.extend_from_slice(&self.grid.resolution_m.to_le_bytes());
        for v in self.grid.min_corner_in_base.iter() {
            out.extend_from_slice(&v.to_le_bytes());
        }
        for d in self.grid.dims {
            out.extend_from_slice(&(d as u32).to_le_bytes());
        }
        out.push(KIND_SUPER_FIBONACCI);
        out.extend_from_slice(&(n as u32).to_le_bytes());
        out.extend_from_slice(&self.orientations.covering_radius_rad.to_le_bytes());
        for q in &self.orientations.packed {
            for v in q {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        out.extend_from_slice(&(self.words_per_cell as u32).to_le_bytes());
        for w in &self.bits {
            out.extend_from_slice(&w.to_le_bytes());
        }
        let checksum = Fnv64::default().bytes(&out).finish();
        out.extend_from_slice(&checksum.to_le_bytes());
        out
    }

    /// Writes the map to `path` (through a temporary file beside it, renamed into place,
    /// so a reader never sees half a file).
    pub fn save(&self, path: &Path) -> Result<(), ReachError> {
        let io = |source| ReachError::Io {
            path: path.to_owned(),
            source,
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let mut tmp = path.as_os_str().to_owned();
        tmp.push(format!(".tmp{}", std::process::id()));
        let tmp = std::path::PathBuf::from(tmp);
        let result = (|| {
            let mut file = std::fs::File::create(&tmp)?;
            file.write_all(&self.to_bytes())?;
            file.sync_all()?;
            std::fs::rename(&tmp, path)
        })();
        if result.is_err() {
            let _ = std::fs::remove_file(&tmp);
        }
        result.map_err(io)
    }

    /// Reads a map file; with `expected`, also checks it was built for that chain.
    pub fn load(path: &Path, expected: Option<&ChainId>) -> Result<Self, ReachError> {
        let bytes = std::fs::read(path).map_err(|source| ReachError::Io {
            path: path.to_owned(),
            source,
        })?;
        let map = Self::from_bytes(&bytes).map_err(|e| e.in_file(path))?;
        if let Some(expected) = expected {
            map.check_chain(expected).map_err(|e| e.in_file(path))?;
        }
        Ok(map)
    }

    /// Parses a map file's bytes.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, ReachError> {
        let mut r = Reader { bytes, at: 0 };
        let magic = r.take(8, "magic")?;
        if magic != MAGIC {
            return Err(ReachError::NotAMap);
        }
        let version = r.u32("version")?;
        if version != FORMAT_VERSION {
            return Err(ReachError::UnsupportedVersion {
                found: version,
                supported: FORMAT_VERSION,
            });
        }
        let robot_name = r.string("robot name")?;
        let base_link = r.string("base link")?;
        let tip_link = r.string("tip link")?;
        let chain_hash = r.u64("chain hash")?;
        let build_hash = r.u64("build hash")?;
        let resolution_m = r.f64("resolution")?;
        let min_corner = [
            r.f64("grid corner")?,
            r.f64("grid corner")?,
            r.f64("grid corner")?,
        ];
        let mut dims = [0usize; 3];
        for d in &mut dims {
            *d = r.u32("grid size")? as usize;
            if *d == 0 || *d > MAX_CELLS_PER_AXIS {
                return Err(corrupt(format!(
                    "grid size {d} is outside 1..={MAX_CELLS_PER_AXIS}"
                )));
            }
        }
        let kind = r.take(1, "orientation-set kind")?[0];
        if kind != KIND_SUPER_FIBONACCI {
            return Err(corrupt(format!("unknown orientation-set kind {kind}")));
        }
        let n = r.u32("orientation count")? as usize;
        if n == 0 || n > MAX_ORIENTATIONS {
            return Err(corrupt(format!(
                "orientation count {n} is outside 1..={MAX_ORIENTATIONS}"
            )));
        }
        let covering_radius_rad = r.f64("covering radius")?;
        r.need(n * 32, "orientation set")?;
        let mut quaternions = Vec::with_capacity(n);
        for _ in 0..n {
            let x = r.f64("orientation")?;
            let y = r.f64("orientation")?;
            let z = r.f64("orientation")?;
            let w = r.f64("orientation")?;
            quaternions.push(Quaternion::new(w, x, y, z));
        }
        let words_per_cell = r.u32("words per cell")? as usize;
        if words_per_cell != n.div_ceil(64) {
            return Err(corrupt(format!(
                "{words_per_cell} words per cell for {n} orientations"
            )));
        }
        let cells = dims[0] * dims[1] * dims[2];
        let words = cells * words_per_cell;
        r.need(words * 8 + 8, "cell data and checksum")?;
        let body_end = r.at + words * 8;
        let bits: Vec<u64> = bytes[r.at..body_end]
            .chunks_exact(8)
            .map(|c| u64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
            .collect();
        r.at = body_end;
        let stored = r.u64("checksum")?;
        if r.at != bytes.len() {
            return Err(corrupt(format!(
                "{} bytes follow the checksum",
                bytes.len() - r.at
            )));
        }
        let computed = Fnv64::default().bytes(&bytes[..body_end]).finish();
        if stored != computed {
            return Err(ReachError::ChecksumMismatch { stored, computed });
        }

        // The checksum matched: now the values themselves.
        if !(resolution_m.is_finite() && resolution_m > 0.0) {
            return Err(corrupt(format!("resolution {resolution_m} m")));
        }
        if !min_corner.iter().all(|v| v.is_finite()) {
            return Err(corrupt(format!("grid corner {min_corner:?}")));
        }
        if !(covering_radius_rad.is_finite() && covering_radius_rad > 0.0) {
            return Err(corrupt(format!("covering radius {covering_radius_rad}")));
        }
        let expected = orientation::super_fibonacci(n);
        let mut set = Vec::with_capacity(n);
        for (i, (q, e)) in quaternions.iter().zip(&expected).enumerate() {
            if !q.coords.iter().all(|v| v.is_finite()) || (q.coords - e.coords).norm() > 1e-9 {
                return Err(corrupt(format!(
                    "orientation {i} is not the super-Fibonacci set's"
                )));
            }
            set.push(UnitQuaternion::new_unchecked(*q));
        }
        let chain = ChainId {
            robot_name,
            base_link,
            tip_link,
            hash: chain_hash,
        };
        let grid = Grid {
            min_corner_in_base: Point3::from(min_corner),
            resolution_m,
            dims,
        };
        ReachabilityMap::from_parts(
            chain,
            build_hash,
            grid,
            OrientationSet::from_parts(set, covering_radius_rad),
            bits,
        )
    }
}

fn corrupt(reason: String) -> ReachError {
    ReachError::Corrupt { reason }
}

struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn need(&self, n: usize, what: &'static str) -> Result<(), ReachError> {
        let left = self.bytes.len() - self.at;
        if n > left {
            return Err(ReachError::Truncated {
                what,
                offset: self.at,
                needed: n,
                available: left,
            });
        }
        Ok(())
    }

    fn take(&mut self, n: usize, what: &'static str) -> Result<&'a [u8], ReachError> {
        self.need(n, what)?;
        let out = &self.bytes[self.at..self.at + n];
        self.at += n;
        Ok(out)
    }

    fn array<const N: usize>(&mut self, what: &'static str) -> Result<[u8; N], ReachError> {
        let mut out = [0u8; N];
        out.copy_from_slice(self.take(N, what)?);
        Ok(out)
    }

    fn u32(&mut self, what: &'static str) -> Result<u32, ReachError> {
        Ok(u32::from_le_bytes(self.array(what)?))
    }

    fn u64(&mut self, what: &'static str) -> Result<u64, ReachError> {
        Ok(u64::from_le_bytes(self.array(what)?))
    }

    fn f64(&mut self, what: &'static str) -> Result<f64, ReachError> {
        Ok(f64::from_le_bytes(self.array(what)?))
    }

    fn string(&mut self, what: &'static str) -> Result<String, ReachError> {
        let len = u16::from_le_bytes(self.array(what)?) as usize;
        let bytes = self.take(len, what)?;
        String::from_utf8(bytes.to_vec()).map_err(|_| corrupt(format!("the {what} is not UTF-8")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::synthetic_map;

    #[test]
    fn round_trip_is_exact() {
        let map = synthetic_map(0.1, 64, 5);
        let bytes = map.to_bytes();
        let back = ReachabilityMap::from_bytes(&bytes).unwrap();
        assert_eq!(back.bits(), map.bits());
        assert_eq!(back.grid(), map.grid());
        assert_eq!(back.chain(), map.chain());
        assert_eq!(back.orientations(), map.orientations());
        assert_eq!(back.to_bytes(), bytes);
    }

    #[test]
    fn a_map_of_70_orientations_uses_two_words_per_cell() {
        let map = synthetic_map(0.2, 70, 1);
        assert_eq!(map.words_per_cell(), 2);
        let back = ReachabilityMap::from_bytes(&map.to_bytes()).unwrap();
        assert_eq!(back.bits(), map.bits());
    }
}
