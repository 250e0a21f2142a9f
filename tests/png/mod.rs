//! A minimal PNG reader for the tests (8-bit RGB/RGBA, non-interlaced, the
//! five scanline filters), independent of the encoder: checks the signature,
//! the chunk CRCs and IHDR, and inflates the pixels with flate2.
#![allow(dead_code)] // each test binary uses a different subset

use std::io::Read;

pub const SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a];

/// A decoded image, RGBA8 row-major.
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub rgba: Vec<u8>,
}

impl Image {
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 4] {
        let i = 4 * (y as usize * self.width as usize + x as usize);
        [
            self.rgba[i],
            self.rgba[i + 1],
            self.rgba[i + 2],
            self.rgba[i + 3],
        ]
    }

    /// Pixels in the rectangle (clipped to the image) that satisfy `f`.
    pub fn count(&self, x0: f64, y0: f64, x1: f64, y1: f64, f: impl Fn([u8; 4]) -> bool) -> usize {
        let cx = |v: f64| (v.max(0.0) as u32).min(self.width);
        let cy = |v: f64| (v.max(0.0) as u32).min(self.height);
        let mut n = 0;
        for y in cy(y0)..cy(y1) {
            for x in cx(x0)..cx(x1) {
                if f(self.pixel(x, y)) {
                    n += 1;
                }
            }
        }
        n
    }
}

pub fn is_dark(p: [u8; 4]) -> bool {
    (p[0] as u32 + p[1] as u32 + p[2] as u32) < 3 * 90
}

pub fn is_white(p: [u8; 4]) -> bool {
    p[0] > 245 && p[1] > 245 && p[2] > 245
}

fn crc32(data: &[u8]) -> u32 {
    let mut c = 0xffff_ffffu32;
    for &b in data {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xedb8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
    }
    !c
}

/// Width and height from IHDR (after checking the signature).
pub fn dimensions(png: &[u8]) -> (u32, u32) {
    assert_eq!(&png[..8], &SIGNATURE, "PNG signature");
    assert_eq!(&png[12..16], b"IHDR", "first chunk is IHDR");
    let be = |i: usize| u32::from_be_bytes(png[i..i + 4].try_into().unwrap());
    (be(16), be(20))
}

pub fn decode(png: &[u8]) -> Image {
    let (width, height) = dimensions(png);
    let mut pos = 8;
    let mut idat = Vec::new();
    let (mut depth, mut colour, mut interlace) = (0, 0, 0);
    let mut ended = false;
    while pos + 12 <= png.len() {
        let len = u32::from_be_bytes(png[pos..pos + 4].try_into().unwrap()) as usize;
        let kind = &png[pos + 4..pos + 8];
        let data = &png[pos + 8..pos + 8 + len];
        let crc = u32::from_be_bytes(png[pos + 8 + len..pos + 12 + len].try_into().unwrap());
        assert_eq!(crc, crc32(&png[pos + 4..pos + 8 + len]), "CRC of a chunk");
        match kind {
            b"IHDR" => {
                depth = data[8];
                colour = data[9];
                interlace = data[12];
            }
            b"IDAT" => idat.extend_from_slice(data),
            b"IEND" => {
                ended = true;
                break;
            }
            _ => {}
        }
        pos += 12 + len;
    }
    assert!(ended, "IEND chunk");
    assert_eq!(depth, 8, "bit depth");
    assert_eq!(interlace, 0, "not interlaced");
    let channels = match colour {
        6 => 4,
        2 => 3,
        c => panic!("colour type {c}"),
    };
    let mut raw = Vec::new();
    flate2::read::ZlibDecoder::new(&idat[..])
        .read_to_end(&mut raw)
        .expect("IDAT inflates");
    let stride = channels * width as usize;
    assert_eq!(raw.len(), height as usize * (stride + 1), "scanline bytes");
    let mut out = vec![0u8; height as usize * stride];
    for y in 0..height as usize {
        let filter = raw[y * (stride + 1)];
        let line = &raw[y * (stride + 1) + 1..(y + 1) * (stride + 1)];
        for x in 0..stride {
            let a = if x >= channels {
                out[y * stride + x - channels]
            } else {
                0
            } as i32;
            let b = if y > 0 { out[(y - 1) * stride + x] } else { 0 } as i32;
            let c = if x >= channels && y > 0 {
                out[(y - 1) * stride + x - channels]
            } else {
                0
            } as i32;
            let pred = match filter {
                0 => 0,
                1 => a,
                2 => b,
                3 => (a + b) / 2,
                4 => {
                    let p = a + b - c;
                    let (pa, pb, pc) = ((p - a).abs(), (p - b).abs(), (p - c).abs());
                    if pa <= pb && pa <= pc {
                        a
                    } else if pb <= pc {
                        b
                    } else {
                        c
                    }
                }
                f => panic!("filter {f}"),
            };
            out[y * stride + x] = (line[x] as i32 + pred) as u8;
        }
    }
    let rgba = if channels == 4 {
        out
    } else {
        out.chunks(3)
            .flat_map(|p| [p[0], p[1], p[2], 255])
            .collect()
    };
    Image {
        width,
        height,
        rgba,
    }
}
