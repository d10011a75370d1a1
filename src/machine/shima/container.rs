//! The DAT container: header, palette and per-row run-length pixel data (all little-endian).
//!
//! | offset | content |
//! |---|---|
//! | 0x000, 0x002 | x-min, y-min (u16), 0 |
//! | 0x004, 0x006 | width − 1, height − 1 (u16) |
//! | 0x008, 0x010 | 1000 (u16), magic |
//! | 0x200–0x4FF | palette: 256 red, 256 green, 256 blue bytes; index i stored at i^1 |
//! | 0x600 → end | (colour, run length 1..=255) pairs, rows bottom-first, no run crosses a row |

use super::DatError;

const MAGIC: u16 = 1000;
const PALETTE_AT: usize = 0x200;
const PIXELS_AT: usize = 0x600;

/// A DAT picture: colour indices, rows bottom-first (row 0 is knitted first), left to right.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DatImage {
    pub width: u16,
    pub height: u16,
    pub palette: Vec<[u8; 3]>,
    /// `width * height` colour indices, row by row from the bottom.
    pub pixels: Vec<u8>,
}

impl DatImage {
    /// A blank (all 0) picture with knitd's palette.
    pub fn blank(width: u16, height: u16) -> DatImage {
        DatImage {
            width,
            height,
            palette: super::palette::standard().to_vec(),
            pixels: vec![0; usize::from(width) * usize::from(height)],
        }
    }

    pub fn get(&self, x: usize, row: usize) -> u8 {
        self.pixels[row * usize::from(self.width) + x]
    }

    pub fn set(&mut self, x: usize, row: usize, value: u8) {
        let w = usize::from(self.width);
        self.pixels[row * w + x] = value;
    }

    pub fn row(&self, row: usize) -> &[u8] {
        let w = usize::from(self.width);
        &self.pixels[row * w..(row + 1) * w]
    }

    /// The file bytes.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = vec![0u8; PIXELS_AT];
        let put = |out: &mut Vec<u8>, at: usize, v: u16| {
            out[at..at + 2].copy_from_slice(&v.to_le_bytes());
        };
        put(&mut out, 0x004, self.width.saturating_sub(1));
        put(&mut out, 0x006, self.height.saturating_sub(1));
        put(&mut out, 0x008, MAGIC);
        put(&mut out, 0x010, MAGIC);
        for (i, rgb) in self.palette.iter().enumerate().take(256) {
            for (channel, &value) in rgb.iter().enumerate() {
                out[PALETTE_AT + channel * 256 + (i ^ 1)] = value;
            }
        }
        if self.width > 0 {
            for row in self.pixels.chunks(usize::from(self.width)) {
                encode_row(row, &mut out);
            }
        }
        out
    }

    /// Reads a DAT file, checking the header, every run and the pixel count.
    pub fn from_bytes(bytes: &[u8]) -> Result<DatImage, DatError> {
        if bytes.len() < PIXELS_AT {
            return Err(DatError::TooShort {
                len: bytes.len(),
                need: PIXELS_AT,
            });
        }
        let get = |at: usize| u16::from_le_bytes([bytes[at], bytes[at + 1]]);
        for (offset, expected) in [(0x000, 0), (0x002, 0), (0x008, MAGIC), (0x010, MAGIC)] {
            let found = get(offset);
            if found != expected {
                return Err(DatError::BadHeader {
                    offset,
                    found,
                    expected,
                });
            }
        }
        let width = get(0x004).checked_add(1).ok_or(DatError::BadHeader {
            offset: 0x004,
            found: u16::MAX,
            expected: u16::MAX - 1,
        })?;
        let height = get(0x006).checked_add(1).ok_or(DatError::BadHeader {
            offset: 0x006,
            found: u16::MAX,
            expected: u16::MAX - 1,
        })?;
        let palette = (0..256)
            .map(|i| {
                let at = |channel: usize| bytes[PALETTE_AT + channel * 256 + (i ^ 1)];
                [at(0), at(1), at(2)]
            })
            .collect();
        let w = usize::from(width);
        let total = w * usize::from(height);
        let mut pixels = Vec::with_capacity(total);
        let data = &bytes[PIXELS_AT..];
        if data.len() % 2 != 0 {
            return Err(DatError::BadRuns {
                offset: bytes.len() - 1,
                reason: "odd number of bytes: a run is cut off".to_string(),
            });
        }
        for (k, pair) in data.chunks_exact(2).enumerate() {
            let offset = PIXELS_AT + 2 * k;
            let (colour, run) = (pair[0], usize::from(pair[1]));
            if run == 0 {
                return Err(DatError::BadRuns {
                    offset,
                    reason: "a run of length 0".to_string(),
                });
            }
            let in_row = pixels.len() % w;
            if pixels.len() + run > total {
                return Err(DatError::BadRuns {
                    offset,
                    reason: format!("runs exceed the {width}×{height} picture"),
                });
            }
            if in_row + run > w {
                return Err(DatError::BadRuns {
                    offset,
                    reason: format!(
                        "a run of {run} from x = {in_row} crosses the end of row {}",
                        pixels.len() / w
                    ),
                });
            }
            pixels.extend(std::iter::repeat_n(colour, run));
        }
        if pixels.len() != total {
            return Err(DatError::BadRuns {
                offset: bytes.len(),
                reason: format!(
                    "runs cover {} pixels, the picture has {total}",
                    pixels.len()
                ),
            });
        }
        Ok(DatImage {
            width,
            height,
            palette,
            pixels,
        })
    }
}

/// Appends one row's runs: every pixel, the last included, in runs of 1..=255.
pub fn encode_row(row: &[u8], out: &mut Vec<u8>) {
    let mut i = 0;
    while i < row.len() {
        let colour = row[i];
        let mut run = 1;
        while i + run < row.len() && row[i + run] == colour && run < 255 {
            run += 1;
        }
        out.push(colour);
        // run <= 255 by the loop condition.
        out.push(run as u8);
        i += run;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn round_trip(img: &DatImage) {
        let back = DatImage::from_bytes(&img.to_bytes()).unwrap();
        assert_eq!(&back, img);
    }

    #[test]
    fn runs_of_exactly_255_and_a_last_pixel_that_differs() {
        let mut img = DatImage::blank(511, 3);
        for x in 0..255 {
            img.set(x, 0, 7);
        }
        for x in 255..511 {
            img.set(x, 0, 9);
        }
        img.set(510, 1, 51); // last pixel differs from the one before
        for x in 0..510 {
            img.set(x, 2, 216);
        }
        round_trip(&img);
        let bytes = img.to_bytes();
        // Row 0: (7,255) (9,255) (9,1): no zero-length pair after the 255 run.
        assert_eq!(&bytes[0x600..0x606], &[7, 255, 9, 255, 9, 1]);
        assert!(bytes[0x600..].chunks(2).all(|p| p[1] != 0));
    }

    #[test]
    fn header_palette_layout() {
        let img = DatImage::blank(300, 20);
        let b = img.to_bytes();
        assert_eq!(u16::from_le_bytes([b[4], b[5]]), 299);
        assert_eq!(u16::from_le_bytes([b[6], b[7]]), 19);
        assert_eq!(u16::from_le_bytes([b[8], b[9]]), 1000);
        assert_eq!(u16::from_le_bytes([b[0x10], b[0x11]]), 1000);
        // Index 1 (red) is stored at 0x200 + 0 for red, swapped in pairs.
        assert_eq!(b[0x200], 255);
        assert_eq!(b[0x201], 0);
        assert!(b[0x500..0x600].iter().all(|&x| x == 0));
    }

    #[test]
    fn damaged_files_are_refused() {
        let img = DatImage::blank(10, 2);
        let mut b = img.to_bytes();
        assert!(matches!(
            DatImage::from_bytes(&b[..100]),
            Err(DatError::TooShort { .. })
        ));
        b[8] = 0;
        assert!(matches!(
            DatImage::from_bytes(&b),
            Err(DatError::BadHeader { offset: 8, .. })
        ));
        let mut b = img.to_bytes();
        b.truncate(0x600);
        b.extend([0, 15]); // crosses the end of row 0
        assert!(matches!(
            DatImage::from_bytes(&b),
            Err(DatError::BadRuns { .. })
        ));
        let mut b = img.to_bytes();
        b.truncate(0x600);
        b.extend([0, 10, 0, 0]);
        assert!(matches!(
            DatImage::from_bytes(&b),
            Err(DatError::BadRuns { .. })
        ));
        let mut b = img.to_bytes();
        b.truncate(0x600);
        b.extend([0, 10]);
        assert!(matches!(
            DatImage::from_bytes(&b),
            Err(DatError::BadRuns { .. })
        ));
    }

    proptest! {
        #[test]
        fn every_pixel_round_trips(
            width in 1u16..600,
            rows in proptest::collection::vec((0u8..4, 0u8..=255, 1usize..400), 1..6),
        ) {
            // Rows made of long runs of few colours, so runs near and over 255 occur often.
            let mut img = DatImage::blank(width, rows.len() as u16);
            for (r, &(palette_shift, colour, run)) in rows.iter().enumerate() {
                for x in 0..usize::from(width) {
                    let v = if (x / run) % 2 == 0 { colour } else { colour.wrapping_add(palette_shift + 1) };
                    img.set(x, r, v);
                }
            }
            let back = DatImage::from_bytes(&img.to_bytes()).unwrap();
            prop_assert_eq!(back, img);
        }
    }
}
