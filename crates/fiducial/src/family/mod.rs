//! Tag families: their code words and the layout of their cells.

use serde::{Deserialize, Serialize};

use crate::FiducialError;

mod tag36h11_codes;

use tag36h11_codes::TAG36H11_CODES;

/// A fiducial family Sightline can detect and render.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
pub enum TagFamily {
    /// AprilTag 36h11: 587 ids, 6x6 data cells, minimum Hamming distance 11.
    #[default]
    #[serde(rename = "tag36h11")]
    Tag36h11,
}

impl TagFamily {
    pub fn name(self) -> &'static str {
        match self {
            TagFamily::Tag36h11 => "tag36h11",
        }
    }

    /// How many ids the family has.
    pub fn id_count(self) -> u32 {
        match self {
            TagFamily::Tag36h11 => TAG36H11_CODES.len() as u32,
        }
    }

    /// Data cells per side (6 for 36h11).
    pub fn data_cells(self) -> u32 {
        match self {
            TagFamily::Tag36h11 => 6,
        }
    }

    /// Cells across the black border's outer edge: the data plus a one-cell black border.
    /// A tag's size (`size_m` everywhere in this crate) is this edge, as in AprilTag.
    pub fn border_cells(self) -> u32 {
        self.data_cells() + 2
    }

    /// Cells across the printed tag: the black border plus a one-cell white quiet zone.
    pub fn total_cells(self) -> u32 {
        self.border_cells() + 2
    }

    /// The tag's code word, with [`Self::data_cells`]² bits: the most significant bit is the
    /// top-left data cell of the tag as the family publishes it, then row by row; a set bit
    /// is white.
    pub fn code(self, id: u32) -> Result<u64, FiducialError> {
        match self {
            TagFamily::Tag36h11 => {
                TAG36H11_CODES
                    .get(id as usize)
                    .copied()
                    .ok_or(FiducialError::UnknownTagId {
                        family: self.name(),
                        id,
                        count: self.id_count(),
                    })
            }
        }
    }

    /// The tag's cells, [`Self::total_cells`]² of them, row-major from the top-left of the
    /// upright tag (rows down, columns right): `true` is white. The outer ring is the white
    /// quiet zone, the next the black border.
    pub fn cells(self, id: u32) -> Result<TagCells, FiducialError> {
        let code = self.code(id)?;
        let n = self.total_cells() as usize;
        let d = self.data_cells() as usize;
        let mut white = vec![false; n * n];
        for row in 0..n {
            for col in 0..n {
                white[row * n + col] = if row == 0 || col == 0 || row == n - 1 || col == n - 1 {
                    true
                } else if row == 1 || col == 1 || row == n - 2 || col == n - 2 {
                    false
                } else {
                    let bit = (row - 2) * d + (col - 2);
                    (code >> (d * d - 1 - bit)) & 1 == 1
                };
            }
        }
        Ok(TagCells { side: n, white })
    }
}

impl std::fmt::Display for TagFamily {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The cells of one printed tag (quiet zone included), row-major from the top-left.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TagCells {
    side: usize,
    white: Vec<bool>,
}

impl TagCells {
    /// Cells per side.
    pub fn side(&self) -> usize {
        self.side
    }

    /// Whether the cell at `row`, `col` (from the top-left) is white; outside is `None`.
    pub fn is_white(&self, row: usize, col: usize) -> Option<bool> {
        (row < self.side && col < self.side).then(|| self.white[row * self.side + col])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tag36h11_codes_are_distinct_under_rotation_by_at_least_eleven_bits() {
        let family = TagFamily::Tag36h11;
        let rotate = |code: u64| {
            // Quarter turn clockwise of the 6x6 grid (row-major, MSB first).
            let mut out = 0u64;
            for r in 0..6 {
                for c in 0..6 {
                    let bit = (code >> (35 - (r * 6 + c))) & 1;
                    let (nr, nc) = (c, 5 - r);
                    out |= bit << (35 - (nr * 6 + nc));
                }
            }
            out
        };
        let codes: Vec<u64> = (0..family.id_count())
            .map(|i| family.code(i).unwrap())
            .collect();
        let mut min = u32::MAX;
        for (i, &a) in codes.iter().enumerate() {
            let mut r = a;
            for turn in 0..4 {
                for (j, &b) in codes.iter().enumerate() {
                    if i != j || turn != 0 {
                        min = min.min((r ^ b).count_ones());
                    }
                }
                r = rotate(r);
            }
        }
        assert!(min >= 11, "minimum distance {min}");
    }

    #[test]
    fn cells_have_a_quiet_zone_and_a_black_border() {
        let cells = TagFamily::Tag36h11.cells(0).unwrap();
        assert_eq!(cells.side(), 10);
        for k in 0..10 {
            assert_eq!(cells.is_white(0, k), Some(true));
            assert_eq!(cells.is_white(k, 9), Some(true));
        }
        for k in 1..9 {
            assert_eq!(cells.is_white(1, k), Some(false));
            assert_eq!(cells.is_white(k, 8), Some(false));
        }
        // The published tag36_11_00000.png starts its first data row white, white, black.
        assert_eq!(cells.is_white(2, 2), Some(true));
        assert_eq!(cells.is_white(2, 3), Some(true));
        assert_eq!(cells.is_white(2, 4), Some(false));
        assert!(TagFamily::Tag36h11.cells(587).is_err());
    }
}
