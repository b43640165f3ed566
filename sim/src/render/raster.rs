//! The software raster: an 8-bit RGB [`Image`] with clipped pixel writes, alpha blending,
//! filled rectangles, anti-aliased lines, circles and discs, and PNG encoding.

use std::ops::Range;

/// An 8-bit RGB raster, row 0 at the top (north up).
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Row-major RGB triplets, `width * height * 3` bytes.
    pub rgb: Vec<u8>,
}

impl Image {
    /// A `width` x `height` image filled with `background`.
    pub fn new(width: usize, height: usize, background: [u8; 3]) -> Image {
        let mut rgb = Vec::with_capacity(width * height * 3);
        for _ in 0..width * height {
            rgb.extend_from_slice(&background);
        }
        Image { width, height, rgb }
    }

    /// The pixel at column `x`, row `y`.
    ///
    /// # Panics
    /// If `(x, y)` lies outside the image.
    pub fn get(&self, x: usize, y: usize) -> [u8; 3] {
        assert!(
            x < self.width && y < self.height,
            "pixel ({x}, {y}) outside a {} x {} image",
            self.width,
            self.height
        );
        let i = (y * self.width + x) * 3;
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }

    /// Byte offset of pixel `(x, y)`, or `None` outside the image.
    fn index(&self, x: i64, y: i64) -> Option<usize> {
        if x < 0 || y < 0 || x as usize >= self.width || y as usize >= self.height {
            None
        } else {
            Some((y as usize * self.width + x as usize) * 3)
        }
    }

    /// Writes pixel `(x, y)` (inside the image by construction).
    #[inline]
    pub(super) fn put(&mut self, x: usize, y: usize, colour: [u8; 3]) {
        let i = (y * self.width + x) * 3;
        self.rgb[i..i + 3].copy_from_slice(&colour);
    }

    /// Sets pixel `(x, y)`; outside the image, nothing happens.
    pub fn set(&mut self, x: i64, y: i64, colour: [u8; 3]) {
        if let Some(i) = self.index(x, y) {
            self.rgb[i..i + 3].copy_from_slice(&colour);
        }
    }

    /// Mixes `colour` into pixel `(x, y)` with opacity `alpha` (0 = unchanged, 1 = replaced);
    /// outside the image, nothing happens.
    pub fn blend(&mut self, x: i64, y: i64, colour: [u8; 3], alpha: f64) {
        if alpha.is_nan() || alpha <= 0.0 {
            return;
        }
        if let Some(i) = self.index(x, y) {
            let a = alpha.min(1.0);
            for (k, &c) in colour.iter().enumerate() {
                let old = f64::from(self.rgb[i + k]);
                self.rgb[i + k] = (old + (f64::from(c) - old) * a).round() as u8;
            }
        }
    }

    /// Fills the rectangle with top-left corner `(x, y)` and size `w` x `h` pixels, with
    /// opacity `alpha`; clipped to the image.
    /// Fades the whole picture toward white: `white` (0..1) is white's share of each
    /// colour afterwards.
    pub fn fade(&mut self, white: f64) {
        for v in self.rgb.iter_mut() {
            *v = (f64::from(*v) * (1.0 - white) + 255.0 * white).round() as u8;
        }
    }

    pub fn fill_rect(&mut self, x: i64, y: i64, w: i64, h: i64, colour: [u8; 3], alpha: f64) {
        let x0 = x.max(0);
        let y0 = y.max(0);
        let x1 = x.saturating_add(w).min(self.width as i64);
        let y1 = y.saturating_add(h).min(self.height as i64);
        for yy in y0..y1 {
            for xx in x0..x1 {
                if alpha >= 1.0 {
                    self.put(xx as usize, yy as usize, colour);
                } else {
                    self.blend(xx, yy, colour, alpha);
                }
            }
        }
    }

    /// Draws an anti-aliased line `width_px` wide between two points in pixel coordinates
    /// (as [`map_to_px`](super::map_to_px) gives them: pixel `(c, r)` spans `c..c + 1`,
    /// `r..r + 1`).
    pub fn line(
        &mut self,
        from: (f64, f64),
        to: (f64, f64),
        width_px: f64,
        colour: [u8; 3],
        alpha: f64,
    ) {
        let half = width_px.max(0.0) / 2.0;
        let reach = half + 1.0;
        let ((ax, ay), (bx, by)) = (from, to);
        let (dx, dy) = (bx - ax, by - ay);
        let len2 = dx * dx + dy * dy;
        for y in clip_range(ay.min(by) - reach, ay.max(by) + reach, self.height) {
            let py = y as f64 + 0.5;
            for x in clip_range(ax.min(bx) - reach, ax.max(bx) + reach, self.width) {
                let px = x as f64 + 0.5;
                let t = if len2 > 0.0 {
                    (((px - ax) * dx + (py - ay) * dy) / len2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let (qx, qy) = (ax + t * dx - px, ay + t * dy - py);
                let cover = (half + 0.5 - (qx * qx + qy * qy).sqrt()).clamp(0.0, 1.0);
                if cover > 0.0 {
                    self.blend(x as i64, y as i64, colour, alpha * cover);
                }
            }
        }
    }

    /// Draws an anti-aliased circle outline of radius `radius_px`, `width_px` wide.
    pub fn circle(
        &mut self,
        centre: (f64, f64),
        radius_px: f64,
        width_px: f64,
        colour: [u8; 3],
        alpha: f64,
    ) {
        let r = radius_px.max(0.0);
        let half = width_px.max(0.0) / 2.0;
        let reach = r + half + 1.0;
        let (cx, cy) = centre;
        let inner2 = (r - half - 1.0).max(0.0).powi(2);
        for y in clip_range(cy - reach, cy + reach, self.height) {
            let dy = y as f64 + 0.5 - cy;
            for x in clip_range(cx - reach, cx + reach, self.width) {
                let dx = x as f64 + 0.5 - cx;
                let d2 = dx * dx + dy * dy;
                if d2 < inner2 {
                    continue;
                }
                let cover = (half + 0.5 - (d2.sqrt() - r).abs()).clamp(0.0, 1.0);
                if cover > 0.0 {
                    self.blend(x as i64, y as i64, colour, alpha * cover);
                }
            }
        }
    }

    /// Draws an anti-aliased filled disc of radius `radius_px`.
    pub fn disc(&mut self, centre: (f64, f64), radius_px: f64, colour: [u8; 3], alpha: f64) {
        let r = radius_px.max(0.0);
        let (cx, cy) = centre;
        for y in clip_range(cy - r - 1.0, cy + r + 1.0, self.height) {
            let dy = y as f64 + 0.5 - cy;
            for x in clip_range(cx - r - 1.0, cx + r + 1.0, self.width) {
                let dx = x as f64 + 0.5 - cx;
                let cover = (r + 0.5 - (dx * dx + dy * dy).sqrt()).clamp(0.0, 1.0);
                if cover > 0.0 {
                    self.blend(x as i64, y as i64, colour, alpha * cover);
                }
            }
        }
    }

    /// The image as PNG bytes (8-bit RGB).
    ///
    /// # Panics
    /// Only for an invalid image: zero width or height, or `rgb` not `width * height * 3`
    /// bytes long. Encoding a valid image into memory cannot fail.
    pub fn encode_png(&self) -> Vec<u8> {
        let mut out = Vec::new();
        {
            let w = u32::try_from(self.width).expect("image width fits a PNG's u32");
            let h = u32::try_from(self.height).expect("image height fits a PNG's u32");
            let mut encoder = png::Encoder::new(&mut out, w, h);
            encoder.set_color(png::ColorType::Rgb);
            encoder.set_depth(png::BitDepth::Eight);
            let mut writer = encoder
                .write_header()
                .expect("a non-empty image's PNG header writes into a Vec");
            writer
                .write_image_data(&self.rgb)
                .expect("an RGB buffer of width * height * 3 bytes encodes into a Vec");
            writer
                .finish()
                .expect("finishing a PNG in a Vec cannot fail");
        }
        out
    }
}

/// Pixel indices whose centres may lie within `lo..=hi` (continuous coordinates), clipped to
/// `0..n`.
pub(super) fn clip_range(lo: f64, hi: f64, n: usize) -> Range<usize> {
    let a = lo.floor().max(0.0);
    let b = (hi.ceil() + 1.0).min(n as f64);
    if a < b { a as usize..b as usize } else { 0..0 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::palette::WHITE;

    #[test]
    fn png_round_trips() {
        let mut img = Image::new(7, 5, [10, 20, 30]);
        img.set(3, 2, [200, 100, 50]);
        let bytes = img.encode_png();
        assert_eq!(
            &bytes[..8],
            &[0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A]
        );
        let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
        let mut reader = decoder.read_info().expect("header decodes");
        let mut buf = vec![0; reader.output_buffer_size().expect("size known")];
        let info = reader.next_frame(&mut buf).expect("frame decodes");
        assert_eq!((info.width, info.height), (7, 5));
        assert_eq!(info.color_type, png::ColorType::Rgb);
        assert_eq!(&buf[..info.buffer_size()], &img.rgb[..]);
    }

    #[test]
    fn pixels_set_blend_and_clip() {
        let mut img = Image::new(4, 3, [0, 0, 0]);
        assert_eq!(img.rgb.len(), 4 * 3 * 3);
        img.set(-1, 0, WHITE);
        img.set(4, 0, WHITE);
        img.blend(0, 3, WHITE, 1.0);
        assert!(
            img.rgb.iter().all(|&v| v == 0),
            "off-image writes are clipped"
        );
        img.set(1, 2, [9, 8, 7]);
        assert_eq!(img.get(1, 2), [9, 8, 7]);
        img.blend(0, 0, [200, 100, 0], 0.5);
        assert_eq!(img.get(0, 0), [100, 50, 0]);
        img.blend(0, 0, WHITE, f64::NAN);
        assert_eq!(img.get(0, 0), [100, 50, 0]);
        img.fill_rect(2, 1, 10, 10, [1, 2, 3], 1.0);
        assert_eq!(img.get(3, 2), [1, 2, 3]);
        assert_eq!(img.get(1, 1), [0, 0, 0]);
    }

    #[test]
    fn shapes_cover_what_they_should() {
        let mut img = Image::new(50, 50, [0, 0, 0]);
        img.line((5.0, 10.0), (45.0, 10.0), 2.0, WHITE, 1.0);
        assert_eq!(img.get(25, 9), WHITE);
        assert_eq!(img.get(25, 10), WHITE);
        assert_eq!(img.get(25, 14), [0, 0, 0]);
        img.disc((25.0, 30.0), 5.0, WHITE, 1.0);
        assert_eq!(img.get(25, 30), WHITE);
        assert_eq!(img.get(25, 37), [0, 0, 0]);
        let mut ring = Image::new(50, 50, [0, 0, 0]);
        ring.circle((25.0, 25.0), 15.0, 1.0, WHITE, 1.0);
        assert_eq!(ring.get(25, 25), [0, 0, 0], "outline only");
        assert!(ring.get(39, 24)[0] > 100 || ring.get(39, 25)[0] > 100);
    }
}
