//! The paper's pictures as RGB rasters and PNG bytes: terrain, forest cover, the optimal
//! reforestation heat map, the height map, the communication network and a seed x difficulty
//! matrix of terrains (DESIGN.md section 7).
//!
//! Everything is drawn by a small software raster ([`Image`]) with anti-aliased lines,
//! circles and discs and a built-in 5 x 7 bitmap font, so no image crate is needed beyond
//! `png` for the encoding. Images are square, north up, and the map fills them: world point
//! `(x, y)` lands at [`map_to_px`], and every map pixel samples the world at its centre.

use std::ops::Range;

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::config::WorldConfig;
use crate::forest::{CANOPY_RADIUS_M, Ground};
use crate::radio;
use crate::reward::{self, VALUE_FAR_M, VALUE_NEAR_M};
use crate::terrain::{HALF_MAP_M, MAP_SIZE_M};
use crate::world::World;

// ---------------------------------------------------------------------------------------------
// Palette.

/// Sandy bare ground.
const SAND: [u8; 3] = [222, 203, 160];
/// Rocky bare ground (steep or high).
const ROCK: [u8; 3] = [166, 156, 145];
/// Grass on low fertile ground.
const GRASS_LOW: [u8; 3] = [112, 168, 74];
/// Grass on high fertile ground.
const GRASS_HIGH: [u8; 3] = [150, 182, 92];
/// Tree canopy on the terrain picture.
const CANOPY: [u8; 3] = [30, 86, 42];
/// Bare ground on the plain cover map.
const PLAIN_BARE: [u8; 3] = [233, 221, 192];
/// Fertile ground on the plain cover map.
const PLAIN_FERTILE: [u8; 3] = [172, 212, 130];
/// Trees on the plain cover map.
const PLAIN_TREE: [u8; 3] = [30, 100, 48];
/// Trees drawn over the heat map.
const HEAT_TREE: [u8; 3] = [22, 58, 32];
/// Heat map stops from value 0 (bad) to value 1 (good).
const HEAT_STOPS: [[u8; 3]; 3] = [[214, 47, 39], [254, 222, 84], [26, 150, 65]];
/// Height map stops from the lowest to the highest point.
const HEIGHT_STOPS: [[u8; 3]; 6] = [
    [40, 70, 180],
    [55, 160, 215],
    [95, 190, 110],
    [240, 225, 75],
    [242, 140, 50],
    [196, 36, 38],
];
/// Contour lines.
const CONTOUR: [u8; 3] = [35, 28, 28];
/// Network links (the paper's cyan).
const LINK: [u8; 3] = [0, 224, 248];
/// Dark halo under the links, for contrast on light ground.
const LINK_HALO: [u8; 3] = [10, 40, 70];
/// Radio range circles.
const RANGE: [u8; 3] = [30, 50, 120];
/// Drone fill.
const DRONE: [u8; 3] = [255, 112, 28];
/// Outlines and dark text.
const INK: [u8; 3] = [22, 24, 30];
/// White.
const WHITE: [u8; 3] = [255, 255, 255];
/// Centre of the station marker.
const STATION_CORE: [u8; 3] = [226, 38, 46];
/// Background of the matrix sheet.
const SHEET: [u8; 3] = [244, 243, 238];

/// Vertical exaggeration of the hill shading: a 10 m relief over 1200 m would be invisible.
const SHADE_EXAGGERATION: f64 = 3.0;
/// Direction toward the light: azimuth 315 degrees (north-west), 45 degrees up.
const LIGHT: [f64; 3] = [-0.5, 0.5, std::f64::consts::FRAC_1_SQRT_2];
/// Sample swarms scatter within this distance of the station, metres.
const SAMPLE_SPREAD_M: f64 = 450.0;
/// Sample drones fly this high above the ground, metres.
const SAMPLE_AGL_M: f64 = 30.0;
/// Contour interval of the height map, metres.
const CONTOUR_STEP_M: f64 = 10.0;
/// Every this many minor contours one is drawn bolder.
const MAJOR_CONTOUR_EVERY: i64 = 5;
/// Length of the scale bar, metres.
const SCALE_BAR_M: f64 = 200.0;

// ---------------------------------------------------------------------------------------------
// The raster.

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
    fn put(&mut self, x: usize, y: usize, colour: [u8; 3]) {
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
    /// (as [`map_to_px`] gives them: pixel `(c, r)` spans `c..c + 1`, `r..r + 1`).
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

    /// Writes `text` with the built-in 5 x 7 font, each font pixel `scale` x `scale` image
    /// pixels, top-left corner at `(x, y)`; returns the width drawn, as [`Image::text_width`].
    /// Covers digits, A-Z (lower case is drawn as upper case), space and `. - : / , ( ) % + =`;
    /// any other character leaves a blank.
    pub fn text(&mut self, x: i64, y: i64, text: &str, scale: usize, colour: [u8; 3]) -> usize {
        let s = scale.max(1) as i64;
        let mut cx = x;
        for ch in text.chars() {
            if let Some(rows) = glyph(ch) {
                for (ry, bits) in rows.iter().enumerate() {
                    for rx in 0..5i64 {
                        if (bits >> (4 - rx)) & 1 == 1 {
                            self.fill_rect(cx + rx * s, y + ry as i64 * s, s, s, colour, 1.0);
                        }
                    }
                }
            }
            cx += 6 * s;
        }
        Image::text_width(text, scale)
    }

    /// Width in pixels of `text` drawn at `scale` (glyphs are 5 wide with a 1-pixel gap).
    pub fn text_width(text: &str, scale: usize) -> usize {
        let n = text.chars().count();
        if n == 0 {
            0
        } else {
            (6 * n - 1) * scale.max(1)
        }
    }

    /// Height in pixels of a line of text at `scale`.
    pub fn text_height(scale: usize) -> usize {
        7 * scale.max(1)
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
fn clip_range(lo: f64, hi: f64, n: usize) -> Range<usize> {
    let a = lo.floor().max(0.0);
    let b = (hi.ceil() + 1.0).min(n as f64);
    if a < b { a as usize..b as usize } else { 0..0 }
}

/// The 5 x 7 glyph of `ch`: seven rows, bit 4 the leftmost column.
fn glyph(ch: char) -> Option<[u8; 7]> {
    Some(match ch.to_ascii_uppercase() {
        '0' => [0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E],
        '1' => [0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E],
        '2' => [0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F],
        '3' => [0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E],
        '4' => [0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02],
        '5' => [0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E],
        '6' => [0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E],
        '7' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08],
        '8' => [0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E],
        '9' => [0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C],
        'A' => [0x0E, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'B' => [0x1E, 0x11, 0x11, 0x1E, 0x11, 0x11, 0x1E],
        'C' => [0x0E, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0E],
        'D' => [0x1C, 0x12, 0x11, 0x11, 0x11, 0x12, 0x1C],
        'E' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x1F],
        'F' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x10],
        'G' => [0x0E, 0x11, 0x10, 0x17, 0x11, 0x11, 0x0F],
        'H' => [0x11, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'I' => [0x0E, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0E],
        'J' => [0x07, 0x02, 0x02, 0x02, 0x02, 0x12, 0x0C],
        'K' => [0x11, 0x12, 0x14, 0x18, 0x14, 0x12, 0x11],
        'L' => [0x10, 0x10, 0x10, 0x10, 0x10, 0x10, 0x1F],
        'M' => [0x11, 0x1B, 0x15, 0x15, 0x11, 0x11, 0x11],
        'N' => [0x11, 0x11, 0x19, 0x15, 0x13, 0x11, 0x11],
        'O' => [0x0E, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'P' => [0x1E, 0x11, 0x11, 0x1E, 0x10, 0x10, 0x10],
        'Q' => [0x0E, 0x11, 0x11, 0x11, 0x15, 0x12, 0x0D],
        'R' => [0x1E, 0x11, 0x11, 0x1E, 0x14, 0x12, 0x11],
        'S' => [0x0F, 0x10, 0x10, 0x0E, 0x01, 0x01, 0x1E],
        'T' => [0x1F, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04],
        'U' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'V' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x0A, 0x04],
        'W' => [0x11, 0x11, 0x11, 0x15, 0x15, 0x15, 0x0A],
        'X' => [0x11, 0x11, 0x0A, 0x04, 0x0A, 0x11, 0x11],
        'Y' => [0x11, 0x11, 0x11, 0x0A, 0x04, 0x04, 0x04],
        'Z' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x10, 0x1F],
        ' ' => [0; 7],
        '.' => [0, 0, 0, 0, 0, 0x0C, 0x0C],
        '-' => [0, 0, 0, 0x1F, 0, 0, 0],
        ':' => [0, 0x0C, 0x0C, 0, 0x0C, 0x0C, 0],
        '/' => [0x01, 0x01, 0x02, 0x04, 0x08, 0x10, 0x10],
        ',' => [0, 0, 0, 0, 0x0C, 0x04, 0x08],
        '(' => [0x02, 0x04, 0x08, 0x08, 0x08, 0x04, 0x02],
        ')' => [0x08, 0x04, 0x02, 0x02, 0x02, 0x04, 0x08],
        '%' => [0x18, 0x19, 0x02, 0x04, 0x08, 0x13, 0x03],
        '+' => [0, 0x04, 0x04, 0x1F, 0x04, 0x04, 0],
        '=' => [0, 0, 0x1F, 0, 0x1F, 0, 0],
        _ => return None,
    })
}

// ---------------------------------------------------------------------------------------------
// Geometry and colour helpers.

/// World ENU metres to image pixel coordinates `(column, row)` of a `px` x `px` picture of the
/// whole map, north up: the north-west corner `(-600, 600)` is `(0, 0)`, the south-east corner
/// `(600, -600)` is `(px, px)`, the map centre is `(px / 2, px / 2)`. Pixel `(c, r)` spans
/// `c..c + 1` and `r..r + 1`, so its centre is `(c + 0.5, r + 0.5)`.
pub fn map_to_px(x_m: f64, y_m: f64, px: usize) -> (f64, f64) {
    let s = px as f64 / MAP_SIZE_M;
    ((x_m + HALF_MAP_M) * s, (HALF_MAP_M - y_m) * s)
}

/// The inverse of [`map_to_px`]: image pixel coordinates to world ENU metres `(x, y)`.
pub fn px_to_map(col: f64, row: f64, px: usize) -> (f64, f64) {
    let m = MAP_SIZE_M / px.max(1) as f64;
    (col * m - HALF_MAP_M, HALF_MAP_M - row * m)
}

/// World position of the centre of pixel `(col, row)`.
#[inline]
fn pixel_centre_m(col: usize, row: usize, px: usize) -> (f64, f64) {
    px_to_map(col as f64 + 0.5, row as f64 + 0.5, px)
}

/// Pixels per metre of a `px`-wide map.
#[inline]
fn px_per_m(px: usize) -> f64 {
    px as f64 / MAP_SIZE_M
}

/// Linear mix of two colours, `t` = 0 gives `a`, 1 gives `b`.
fn mix(a: [u8; 3], b: [u8; 3], t: f64) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0);
    let mut out = [0u8; 3];
    for k in 0..3 {
        out[k] = (f64::from(a[k]) + (f64::from(b[k]) - f64::from(a[k])) * t).round() as u8;
    }
    out
}

/// A colour scaled by a light factor, saturating.
fn lit(c: [u8; 3], factor: f64) -> [u8; 3] {
    c.map(|v| (f64::from(v) * factor).round().clamp(0.0, 255.0) as u8)
}

/// Piecewise-linear colour ramp through evenly spaced `stops`, `t` in 0..1.
fn ramp(stops: &[[u8; 3]], t: f64) -> [u8; 3] {
    match stops.len() {
        0 => INK,
        1 => stops[0],
        n => {
            let f = t.clamp(0.0, 1.0) * (n - 1) as f64;
            let i = (f.floor() as usize).min(n - 2);
            mix(stops[i], stops[i + 1], f - i as f64)
        }
    }
}

/// Heat map colour of a reforestation value (0 red, 0.5 yellow, 1 green).
fn heat_colour(value: f64) -> [u8; 3] {
    ramp(&HEAT_STOPS, value)
}

/// Hill shading at `(x, y)` from central differences `step` metres apart: returns the light
/// factor (1 on flat ground, up to 1.25 facing the north-west light, down to 0.4 away from
/// it) and the true slope as a gradient magnitude.
fn relief(world: &World, x: f64, y: f64, step: f64) -> (f64, f64) {
    let t = &world.terrain;
    let gx = (t.height_at(x + step, y) - t.height_at(x - step, y)) / (2.0 * step);
    let gy = (t.height_at(x, y + step) - t.height_at(x, y - step)) / (2.0 * step);
    let (ex, ey) = (gx * SHADE_EXAGGERATION, gy * SHADE_EXAGGERATION);
    let lambert = (-ex * LIGHT[0] - ey * LIGHT[1] + LIGHT[2]) / (ex * ex + ey * ey + 1.0).sqrt();
    (
        0.4 + 0.6 * lambert.max(0.0) / LIGHT[2],
        (gx * gx + gy * gy).sqrt(),
    )
}

/// Difference step for the hill shading of a `px`-wide picture: a pixel, or a terrain cell
/// if that is coarser.
fn shade_step(world: &World, px: usize) -> f64 {
    (MAP_SIZE_M / px as f64).max(world.terrain.cell_m())
}

/// Per-pixel light factors of a `px`-wide picture (see [`relief`]).
fn shade_map(world: &World, px: usize) -> Vec<f64> {
    let step = shade_step(world, px);
    let mut out = Vec::with_capacity(px * px);
    for row in 0..px {
        for col in 0..px {
            let (x, y) = pixel_centre_m(col, row, px);
            out.push(relief(world, x, y, step).0);
        }
    }
    out
}

/// Fraction of each pixel covered by tree canopy (2 m radius), 0..1. Canopies wider than a
/// pixel are rasterised as anti-aliased discs; narrower ones add their area (at least a
/// quarter pixel, so single trees stay visible on small pictures) to the pixel they stand in.
fn canopy_coverage(world: &World, px: usize) -> Vec<f32> {
    let mut cover = vec![0.0f32; px * px];
    let r = CANOPY_RADIUS_M * px_per_m(px);
    let mut add = |col: usize, row: usize, a: f64| {
        let c = &mut cover[row * px + col];
        *c = 1.0 - (1.0 - *c) * (1.0 - a.clamp(0.0, 1.0) as f32);
    };
    for p in world.trees.trees() {
        let (cx, cy) = map_to_px(p[0], p[1], px);
        if r >= 0.75 {
            for row in clip_range(cy - r - 1.0, cy + r + 1.0, px) {
                let dy = row as f64 + 0.5 - cy;
                for col in clip_range(cx - r - 1.0, cx + r + 1.0, px) {
                    let dx = col as f64 + 0.5 - cx;
                    let a = r + 0.5 - (dx * dx + dy * dy).sqrt();
                    if a > 0.0 {
                        add(col, row, a);
                    }
                }
            }
        } else if cx >= 0.0 && cy >= 0.0 && cx < px as f64 && cy < px as f64 {
            let area = std::f64::consts::PI * r.max(0.28).powi(2);
            add(cx as usize, cy as usize, area);
        }
    }
    cover
}

/// Text scale for a `px`-wide picture: 1 up to 799 pixels, 2 from 800, and so on.
fn text_scale(px: usize) -> usize {
    (px / 400).max(1)
}

/// Padding around overlay text, pixels.
fn pad(scale: usize) -> i64 {
    2 * scale as i64 + 1
}

// ---------------------------------------------------------------------------------------------
// Overlays: title, panels, legends, scale bar, station.

/// A dark translucent band across the top with a title in white: the first of `candidates`
/// (longest first) that fits the width, else the last one, clipped.
fn title_bar(img: &mut Image, candidates: &[String], scale: usize) {
    let p = pad(scale);
    let room = (img.width as i64 - 2 * (p + scale as i64)).max(0) as usize;
    let title = candidates
        .iter()
        .find(|t| Image::text_width(t, scale) <= room)
        .or(candidates.last())
        .map_or("", String::as_str);
    let h = Image::text_height(scale) as i64 + 2 * p;
    img.fill_rect(0, 0, img.width as i64, h, INK, 0.62);
    img.text(p + scale as i64, p, title, scale, WHITE);
}

/// Title candidates of a picture of `world`, longest first: `name` with seed, difficulty
/// and `extra`, down to `short` alone.
fn world_titles(world: &World, name: &str, short: &str, extra: &str) -> Vec<String> {
    let (seed, d) = (world.seed, world.difficulty);
    let mut out = Vec::new();
    if !extra.is_empty() {
        out.push(format!("{name}  SEED {seed}  DIFFICULTY {d}  {extra}"));
    }
    out.push(format!("{name}  SEED {seed}  DIFFICULTY {d}"));
    out.push(format!("{short}  SEED {seed}  D{d}"));
    out.push(format!("{short} S{seed} D{d}"));
    out.push(short.to_string());
    out
}

/// A light translucent panel with a thin dark border.
fn panel(img: &mut Image, x: i64, y: i64, w: i64, h: i64) {
    img.fill_rect(x, y, w, h, WHITE, 0.84);
    img.fill_rect(x, y, w, 1, INK, 0.5);
    img.fill_rect(x, y + h - 1, w, 1, INK, 0.5);
    img.fill_rect(x, y, 1, h, INK, 0.5);
    img.fill_rect(x + w - 1, y, 1, h, INK, 0.5);
}

/// How a legend row shows its key.
#[derive(Debug, Clone, Copy)]
enum Swatch {
    /// A filled square.
    Fill([u8; 3]),
    /// A link: a haloed line.
    Link,
    /// A ring: the radio range.
    Ring,
    /// A drone dot.
    Drone,
    /// The station marker.
    Station,
}

/// A legend of `rows` in a panel in the bottom-left corner.
fn legend(img: &mut Image, rows: &[(Swatch, &str)], scale: usize) {
    let s = scale as i64;
    let p = pad(scale);
    let line_h = Image::text_height(scale) as i64 + 3 * s;
    let sw = Image::text_height(scale) as i64 + 2 * s;
    let text_w = rows
        .iter()
        .map(|(_, t)| Image::text_width(t, scale))
        .max()
        .unwrap_or(0) as i64;
    let w = p + sw + 2 * s + text_w + p;
    let h = p + rows.len() as i64 * line_h - 3 * s + p;
    let x0 = p + s;
    let y0 = img.height as i64 - h - p - s;
    panel(img, x0, y0, w, h);
    for (i, (swatch, label)) in rows.iter().enumerate() {
        let ty = y0 + p + i as i64 * line_h;
        let (sx, sy) = (x0 + p, ty - s);
        let centre = ((sx + sw / 2) as f64 + 0.5, (sy + sw / 2) as f64 + 0.5);
        let half = sw as f64 / 2.0;
        match *swatch {
            Swatch::Fill(c) => {
                img.fill_rect(sx, sy, sw, sw, c, 1.0);
                img.fill_rect(sx, sy, sw, 1, INK, 0.4);
                img.fill_rect(sx, sy + sw - 1, sw, 1, INK, 0.4);
                img.fill_rect(sx, sy, 1, sw, INK, 0.4);
                img.fill_rect(sx + sw - 1, sy, 1, sw, INK, 0.4);
            }
            Swatch::Link => {
                let (a, b) = ((sx as f64, centre.1), ((sx + sw) as f64, centre.1));
                let lw = link_width(img.width);
                img.line(a, b, lw + 2.0, LINK_HALO, 0.55);
                img.line(a, b, lw, LINK, 1.0);
            }
            Swatch::Ring => img.circle(centre, half - 1.0, range_width(img.width), RANGE, 0.8),
            Swatch::Drone => draw_drone(img, centre, drone_radius(img.width)),
            Swatch::Station => {
                draw_station_marker(img, centre, half.min(station_radius(img.width)))
            }
        }
        img.text(sx + sw + 2 * s, ty, label, scale, INK);
    }
}

/// A 200 m scale bar in the bottom-right corner.
fn scale_bar(img: &mut Image, px: usize, scale: usize) {
    let s = scale as i64;
    let p = pad(scale);
    let len = (SCALE_BAR_M * px_per_m(px)).round() as i64;
    let label = format!("{} M", SCALE_BAR_M as i64);
    let lw = Image::text_width(&label, scale) as i64;
    let w = p + len.max(lw) + p;
    let h = p + Image::text_height(scale) as i64 + 2 * s + 3 * s + p;
    let x0 = img.width as i64 - w - p - s;
    let y0 = img.height as i64 - h - p - s;
    panel(img, x0, y0, w, h);
    let bx = x0 + (w - len) / 2;
    img.text(x0 + (w - lw) / 2, y0 + p, &label, scale, INK);
    let by = y0 + p + Image::text_height(scale) as i64 + 2 * s;
    img.fill_rect(bx, by, len, 2 * s, INK, 1.0);
    img.fill_rect(bx, by - s, s, 3 * s, INK, 1.0);
    img.fill_rect(bx + len - s, by - s, s, 3 * s, INK, 1.0);
}

/// Radius of the station marker on a `px`-wide picture.
fn station_radius(px: usize) -> f64 {
    (px as f64 / 100.0).max(3.5)
}

/// The station marker: dark outline, white ring, red core.
fn draw_station_marker(img: &mut Image, centre: (f64, f64), r: f64) {
    img.disc(centre, r + 1.2, INK, 1.0);
    img.disc(centre, r, WHITE, 1.0);
    img.disc(centre, r * 0.5, STATION_CORE, 1.0);
}

/// Marks the station, labelled on pictures large enough for it.
fn draw_station(img: &mut Image, world: &World, px: usize, label: bool) {
    let s = world.station.pos_enu_m;
    let c = map_to_px(s.x, s.y, px);
    let r = station_radius(px);
    draw_station_marker(img, c, r);
    if label && px >= 300 {
        let scale = text_scale(px);
        let text = "STATION";
        let tw = Image::text_width(text, scale) as i64;
        let th = Image::text_height(scale) as i64;
        let p = scale as i64 + 1;
        let gap = r + 3.0 + 2.0 * scale as f64;
        let mut tx = (c.0 + gap) as i64;
        if tx + tw + p > px as i64 {
            tx = (c.0 - gap) as i64 - tw;
        }
        let ty = c.1 as i64 - th / 2;
        img.fill_rect(tx - p, ty - p, tw + 2 * p, th + 2 * p, WHITE, 0.75);
        img.text(tx, ty, text, scale, INK);
    }
}

/// Width of a network link on a `px`-wide picture.
fn link_width(px: usize) -> f64 {
    (px as f64 / 300.0).max(2.0)
}

/// Width of a range circle on a `px`-wide picture.
fn range_width(px: usize) -> f64 {
    (px as f64 / 800.0).max(1.0)
}

/// Radius of a drone dot on a `px`-wide picture.
fn drone_radius(px: usize) -> f64 {
    (px as f64 / 150.0).max(2.5)
}

/// A drone dot with a dark outline.
fn draw_drone(img: &mut Image, centre: (f64, f64), r: f64) {
    img.disc(centre, r + 1.2, INK, 1.0);
    img.disc(centre, r, DRONE, 1.0);
}

/// Legend rows shared by the cover pictures.
fn cover_legend(bare: [u8; 3], fertile: [u8; 3], tree: [u8; 3]) -> [(Swatch, &'static str); 4] {
    [
        (Swatch::Fill(bare), "BARE"),
        (Swatch::Fill(fertile), "FERTILE"),
        (Swatch::Fill(tree), "FOREST"),
        (Swatch::Station, "STATION"),
    ]
}

// ---------------------------------------------------------------------------------------------
// The pictures.

/// The shaded relief coloured by cover, trees as canopy dots, without overlays.
fn terrain_base(world: &World, px: usize) -> Image {
    let mut img = Image::new(px, px, INK);
    let step = shade_step(world, px);
    let top = world.terrain.max_height_m().max(1e-9);
    let mut light = Vec::with_capacity(px * px);
    for row in 0..px {
        for col in 0..px {
            let (x, y) = pixel_centre_m(col, row, px);
            let (f, slope) = relief(world, x, y, step);
            let h01 = world.terrain.height_at(x, y) / top;
            let base = match world.ground_at(x, y) {
                Ground::Bare => {
                    let rocky = ((slope - 0.2) / 0.3).max((h01 - 0.8) / 0.15);
                    mix(SAND, ROCK, rocky)
                }
                Ground::Fertile | Ground::Canopy => mix(GRASS_LOW, GRASS_HIGH, h01),
            };
            img.put(col, row, lit(base, f));
            light.push(f);
        }
    }
    let cover = canopy_coverage(world, px);
    for row in 0..px {
        for col in 0..px {
            let i = row * px + col;
            if cover[i] > 0.0 {
                let tree = lit(CANOPY, 0.55 + 0.45 * light[i]);
                img.blend(col as i64, row as i64, tree, f64::from(cover[i]));
            }
        }
    }
    img
}

/// Shaded relief (hill shading from the north-west) coloured by cover: bare ground sand,
/// turning to rock where steep or high; fertile ground grass green; trees as dark-green
/// canopy dots; the station marked; a cover legend and a 200 m scale bar.
pub fn terrain(world: &World, px: usize) -> Image {
    let px = px.max(1);
    let scale = text_scale(px);
    let mut img = terrain_base(world, px);
    draw_station(&mut img, world, px, true);
    legend(&mut img, &cover_legend(SAND, GRASS_LOW, CANOPY), scale);
    scale_bar(&mut img, px, scale);
    title_bar(
        &mut img,
        &world_titles(world, "TERRAIN", "TERRAIN", ""),
        scale,
    );
    img
}

/// Plain cover map: bare ground beige, fertile ground light green, trees dark green; the
/// station marked; legend and scale bar.
pub fn forest(world: &World, px: usize) -> Image {
    let px = px.max(1);
    let scale = text_scale(px);
    let mut img = Image::new(px, px, PLAIN_BARE);
    for row in 0..px {
        for col in 0..px {
            let (x, y) = pixel_centre_m(col, row, px);
            let c = match world.ground_at(x, y) {
                Ground::Bare => PLAIN_BARE,
                Ground::Fertile | Ground::Canopy => PLAIN_FERTILE,
            };
            img.put(col, row, c);
        }
    }
    let cover = canopy_coverage(world, px);
    for (i, &a) in cover.iter().enumerate() {
        if a > 0.0 {
            img.blend((i % px) as i64, (i / px) as i64, PLAIN_TREE, f64::from(a));
        }
    }
    draw_station(&mut img, world, px, true);
    legend(
        &mut img,
        &cover_legend(PLAIN_BARE, PLAIN_FERTILE, PLAIN_TREE),
        scale,
    );
    scale_bar(&mut img, px, scale);
    let trees = format!("{} TREES", world.trees.len());
    title_bar(
        &mut img,
        &world_titles(world, "FOREST COVER", "FOREST", &trees),
        scale,
    );
    img
}

/// Heat map of the reforestation value `f(d)` of dropping a seed at each point: green where
/// it is 1 (2.5 m from the nearest tree) through yellow to red where it is 0 (at or beyond
/// 75 m, or closer than 2.5 m), lightly hill-shaded; trees dark on top; the station marked; a
/// colour bar from "2.5 M" (GOOD) to "75 M" (BAD).
pub fn reforestation(world: &World, px: usize) -> Image {
    let px = px.max(1);
    let scale = text_scale(px);
    let mut img = reforestation_base(world, px);
    draw_station(&mut img, world, px, true);
    heat_legend(&mut img, scale);
    scale_bar(&mut img, px, scale);
    title_bar(
        &mut img,
        &world_titles(world, "REFORESTATION VALUE", "REFOREST", ""),
        scale,
    );
    img
}

/// The reforestation heat map with the trees, no annotations: the background of
/// [`reforestation`] and [`flight_paths`].
fn reforestation_base(world: &World, px: usize) -> Image {
    let light = shade_map(world, px);
    // Trees stand about 4 m apart and the value changes within metres of them, so pixels
    // coarser than 3 m average several samples rather than alias.
    let ss = ((MAP_SIZE_M / px as f64) / 3.0).ceil().clamp(1.0, 4.0) as usize;
    let mut img = Image::new(px, px, INK);
    for row in 0..px {
        for col in 0..px {
            let mut v = 0.0;
            for sy in 0..ss {
                for sx in 0..ss {
                    let (x, y) = px_to_map(
                        col as f64 + (sx as f64 + 0.5) / ss as f64,
                        row as f64 + (sy as f64 + 0.5) / ss as f64,
                        px,
                    );
                    v += reward::reforestation_value(world.trees.nearest_within_m(
                        x,
                        y,
                        VALUE_FAR_M,
                    ));
                }
            }
            v /= (ss * ss) as f64;
            let f = 1.0 + 0.3 * (light[row * px + col] - 1.0);
            img.put(col, row, lit(heat_colour(v), f));
        }
    }
    let cover = canopy_coverage(world, px);
    for (i, &a) in cover.iter().enumerate() {
        if a > 0.0 {
            img.blend((i % px) as i64, (i / px) as i64, HEAT_TREE, f64::from(a));
        }
    }
    img
}

/// Colours of the drones' paths (cycled past ten drones).
const PATH_COLOURS: [[u8; 3]; 10] = [
    [31, 119, 180],
    [148, 103, 189],
    [23, 190, 207],
    [227, 119, 194],
    [44, 60, 160],
    [140, 86, 75],
    [255, 127, 14],
    [90, 90, 90],
    [188, 189, 34],
    [214, 39, 40],
];

/// Flight paths over the reforestation map: each drone's track (`paths[i]`, ENU m) in its
/// own colour, every seed released as a white dot ringed dark (bigger for a drop worth
/// more), the station; a legend and the counts in the title.
pub fn flight_paths(
    world: &World,
    paths: &[Vec<Vector3<f64>>],
    drops: &[crate::env::DropRecord],
    px: usize,
) -> Image {
    let px = px.max(1);
    let scale = text_scale(px);
    let mut img = reforestation_base(world, px);
    // Fade the heat map so the tracks stand out.
    for v in img.rgb.iter_mut() {
        *v = (f64::from(*v) * 0.55 + 255.0 * 0.45).round() as u8;
    }
    let lw = link_width(px).max(1.5);
    for (i, path) in paths.iter().enumerate() {
        let colour = PATH_COLOURS[i % PATH_COLOURS.len()];
        for w in path.windows(2) {
            img.line(
                map_to_px(w[0].x, w[0].y, px),
                map_to_px(w[1].x, w[1].y, px),
                lw,
                colour,
                0.9,
            );
        }
    }
    let dr = drone_radius(px);
    for d in drops {
        let c = map_to_px(d.pos_enu_m.x, d.pos_enu_m.y, px);
        let r = dr * (0.6 + 0.6 * (d.reward.total() / 30.0).clamp(0.0, 1.0));
        img.disc(c, r + 1.5, INK, 1.0);
        img.disc(c, r, WHITE, 1.0);
    }
    draw_station(&mut img, world, px, true);
    let labels: Vec<String> = (0..paths.len().min(PATH_COLOURS.len()))
        .map(|i| format!("DRONE {}", i + 1))
        .collect();
    let mut rows: Vec<(Swatch, &str)> = labels
        .iter()
        .enumerate()
        .map(|(i, l)| (Swatch::Fill(PATH_COLOURS[i]), l.as_str()))
        .collect();
    rows.push((Swatch::Fill(WHITE), "SEED DROP"));
    rows.push((Swatch::Station, "STATION"));
    legend(&mut img, &rows, scale);
    scale_bar(&mut img, px, scale);
    let counts = format!("{} DRONES  {} DROPS", paths.len(), drops.len());
    let titles = vec![
        format!(
            "FLIGHT PATHS  {counts}  SEED {}  DIFFICULTY {}",
            world.seed, world.difficulty
        ),
        format!("FLIGHT PATHS  {counts}"),
        "FLIGHT PATHS".to_string(),
    ];
    title_bar(&mut img, &titles, scale);
    img
}

/// The heat map's colour bar, bottom left: value 1 at 2.5 m (GOOD) to 0 at 75 m (BAD).
fn heat_legend(img: &mut Image, scale: usize) {
    let s = scale as i64;
    let p = pad(scale);
    let th = Image::text_height(scale) as i64;
    let header = if img.width >= 400 {
        "DISTANCE TO NEAREST TREE"
    } else {
        "TREE DISTANCE"
    };
    let near = format!("{VALUE_NEAR_M} M");
    let far = format!("{VALUE_FAR_M} M");
    let bar_w = (Image::text_width(header, scale) as i64).max(img.width as i64 / 4);
    let bar_h = 3 * s + 2;
    let w = p + bar_w + p;
    let h = p + th + 2 * s + th + s + bar_h + s + th + 2 * s + th + p;
    let x0 = p + s;
    let y0 = img.height as i64 - h - p - s;
    panel(img, x0, y0, w, h);
    let bx = x0 + p;
    let mut y = y0 + p;
    img.text(bx, y, header, scale, INK);
    y += th + 2 * s;
    img.text(bx, y, "GOOD", scale, HEAT_STOPS[2]);
    let bad_w = Image::text_width("BAD", scale) as i64;
    img.text(bx + bar_w - bad_w, y, "BAD", scale, HEAT_STOPS[0]);
    y += th + s;
    for i in 0..bar_w {
        let v = 1.0 - i as f64 / (bar_w - 1).max(1) as f64;
        img.fill_rect(bx + i, y, 1, bar_h, heat_colour(v), 1.0);
    }
    img.fill_rect(bx, y + bar_h, bar_w, 1, INK, 0.5);
    y += bar_h + s;
    img.text(bx, y, &near, scale, INK);
    let far_w = Image::text_width(&far, scale) as i64;
    img.text(bx + bar_w - far_w, y, &far, scale, INK);
    y += th + 2 * s;
    let tree_sw = th;
    img.fill_rect(bx, y, tree_sw, tree_sw, HEAT_TREE, 1.0);
    img.text(bx + tree_sw + 2 * s, y, "TREE", scale, INK);
}

/// Height heat map (blue low to red high, spanning this world's relief), lightly
/// hill-shaded, with contour lines every 10 m (every 50 m bolder); the station marked; a
/// colour bar labelled in metres.
pub fn heightmap(world: &World, px: usize) -> Image {
    let px = px.max(1);
    let scale = text_scale(px);
    let top = world.terrain.max_height_m().max(1e-9);
    let step = shade_step(world, px);
    let mut heights = Vec::with_capacity(px * px);
    let mut img = Image::new(px, px, INK);
    for row in 0..px {
        for col in 0..px {
            let (x, y) = pixel_centre_m(col, row, px);
            let h = world.terrain.height_at(x, y);
            let f = 1.0 + 0.25 * (relief(world, x, y, step).0 - 1.0);
            img.put(col, row, lit(ramp(&HEIGHT_STOPS, h / top), f));
            heights.push(h);
        }
    }
    // A pixel is on a contour when a neighbour lies in a lower 10 m band: one pixel wide,
    // on the high side; large pictures also mark the low side (two pixels).
    let band = |h: f64| (h / CONTOUR_STEP_M).floor() as i64;
    let both_sides = px >= 600;
    for row in 0..px {
        for col in 0..px {
            let b = band(heights[row * px + col]);
            let mut crossed: Option<i64> = None;
            let mut look = |c: usize, r: usize| {
                let nb = band(heights[r * px + c]);
                if nb < b || (both_sides && nb > b) {
                    let line = b.max(nb);
                    crossed = Some(crossed.map_or(line, |l: i64| l.max(line)));
                }
            };
            if col > 0 {
                look(col - 1, row);
            }
            if col + 1 < px {
                look(col + 1, row);
            }
            if row > 0 {
                look(col, row - 1);
            }
            if row + 1 < px {
                look(col, row + 1);
            }
            if let Some(line) = crossed {
                let alpha = if line % MAJOR_CONTOUR_EVERY == 0 {
                    0.85
                } else {
                    0.45
                };
                img.blend(col as i64, row as i64, CONTOUR, alpha);
            }
        }
    }
    draw_station(&mut img, world, px, true);
    height_legend(&mut img, top, scale);
    scale_bar(&mut img, px, scale);
    let contours = format!("CONTOURS {} M", CONTOUR_STEP_M as i64);
    title_bar(
        &mut img,
        &world_titles(world, "HEIGHT MAP", "HEIGHT", &contours),
        scale,
    );
    img
}

/// The height map's vertical colour bar on the right, labelled in metres.
fn height_legend(img: &mut Image, top_m: f64, scale: usize) {
    let s = scale as i64;
    let p = pad(scale);
    let th = Image::text_height(scale) as i64;
    let bar_h = (img.height as i64 * 2 / 5).max(4 * th);
    let bar_w = 3 * th / 2;
    // Label step: the finest of these whose labels do not crowd.
    let label_step = [10.0, 20.0, 25.0, 50.0, 100.0, 200.0, 500.0]
        .into_iter()
        .find(|&st| bar_h as f64 * st / top_m >= 1.6 * th as f64)
        .unwrap_or(top_m.max(1.0));
    let labels: Vec<(f64, String)> = (0..)
        .map(|i| f64::from(i) * label_step)
        .take_while(|&m| m <= top_m + 1e-6)
        .map(|m| (m, format!("{} M", m.round() as i64)))
        .collect();
    let label_w = labels
        .iter()
        .map(|(_, t)| Image::text_width(t, scale))
        .max()
        .unwrap_or(0) as i64;
    let header = "HEIGHT";
    let header_w = Image::text_width(header, scale) as i64;
    let w = p + (bar_w + 2 * s + s + label_w).max(header_w) + p;
    let h = p + th + 2 * s + th / 2 + bar_h + th / 2 + p;
    let x0 = img.width as i64 - w - p - s;
    let y0 = (img.height as i64 - h) / 2;
    panel(img, x0, y0, w, h);
    img.text(x0 + p, y0 + p, header, scale, INK);
    let (bx, by) = (x0 + p, y0 + p + th + 2 * s + th / 2);
    for i in 0..bar_h {
        let t = 1.0 - i as f64 / (bar_h - 1).max(1) as f64;
        img.fill_rect(bx, by + i, bar_w, 1, ramp(&HEIGHT_STOPS, t), 1.0);
    }
    for (m, text) in &labels {
        let ty = by + ((1.0 - m / top_m) * (bar_h - 1) as f64).round() as i64;
        img.fill_rect(bx, ty, bar_w + s, 1.max(s / 2), INK, 0.8);
        img.text(bx + bar_w + 2 * s, ty - th / 2, text, scale, INK);
    }
}

/// The communication network over faded terrain: each drone a dot, its radio range
/// (`range_m`) a thin circle, and cyan links to its `k` nearest neighbours within range
/// ([`radio::nearest_neighbours`], the links the simulator uses); the station marked.
pub fn network(
    world: &World,
    positions: &[Vector3<f64>],
    range_m: f64,
    k: usize,
    px: usize,
) -> Image {
    let px = px.max(1);
    let scale = text_scale(px);
    let mut img = terrain_base(world, px);
    for v in img.rgb.iter_mut() {
        *v = (f64::from(*v) * 0.45 + 255.0 * 0.55).round() as u8;
    }
    if range_m.is_finite() && range_m > 0.0 {
        let r = range_m * px_per_m(px);
        for p in positions {
            img.circle(map_to_px(p.x, p.y, px), r, range_width(px), RANGE, 0.55);
        }
    }
    draw_station(&mut img, world, px, true);

    let mut links: Vec<(usize, usize)> = Vec::new();
    let mut neighbours = Vec::new();
    for i in 0..positions.len() {
        radio::nearest_neighbours(positions, i, range_m, k, &mut neighbours);
        links.extend(neighbours.iter().map(|&j| (i.min(j), i.max(j))));
    }
    links.sort_unstable();
    links.dedup();
    let lw = link_width(px);
    let ends = |&(i, j): &(usize, usize)| {
        let (a, b) = (positions[i], positions[j]);
        (map_to_px(a.x, a.y, px), map_to_px(b.x, b.y, px))
    };
    for l in &links {
        let (a, b) = ends(l);
        img.line(a, b, lw + 2.0, LINK_HALO, 0.55);
    }
    for l in &links {
        let (a, b) = ends(l);
        img.line(a, b, lw, LINK, 1.0);
    }
    let dr = drone_radius(px);
    for p in positions {
        draw_drone(&mut img, map_to_px(p.x, p.y, px), dr);
    }

    let link_label = format!("LINK TO {k} NEAREST");
    let range_label = format!("RANGE {} M", range_m.round() as i64);
    legend(
        &mut img,
        &[
            (Swatch::Drone, "DRONE"),
            (Swatch::Link, &link_label),
            (Swatch::Ring, &range_label),
            (Swatch::Station, "STATION"),
        ],
        scale,
    );
    scale_bar(&mut img, px, scale);
    let swarm = format!("{} DRONES  {} LINKS", positions.len(), links.len());
    let mut titles = vec![format!(
        "NETWORK  {swarm}  SEED {}  DIFFICULTY {}",
        world.seed, world.difficulty
    )];
    titles.push(format!("NETWORK  {swarm}"));
    titles.push(format!("NETWORK  {} DRONES", positions.len()));
    titles.push("NETWORK".to_string());
    title_bar(&mut img, &titles, scale);
    img
}

/// A deterministic sample swarm of `n` drones for [`network`]: uniformly scattered over a
/// disc of 450 m around the station (ChaCha8 seeded by `seed`), clamped 10 m inside the
/// map, each 30 m above the ground.
pub fn sample_positions(world: &World, n: usize, seed: u64) -> Vec<Vector3<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let s = world.station.pos_enu_m;
    let lim = HALF_MAP_M - 10.0;
    (0..n)
        .map(|_| {
            let r = SAMPLE_SPREAD_M * rng.random_range(0.0f64..1.0).sqrt();
            let a = rng.random_range(0.0..std::f64::consts::TAU);
            let x = (s.x + r * libm::cos(a)).clamp(-lim, lim);
            let y = (s.y + r * libm::sin(a)).clamp(-lim, lim);
            Vector3::new(x, y, world.terrain.height_at(x, y) + SAMPLE_AGL_M)
        })
        .collect()
}

/// One matrix cell: the terrain of `(seed, difficulty)` on a coarse 4 m grid, with the
/// station, no overlays.
fn matrix_thumb(seed: u64, difficulty: u8, px: usize) -> Image {
    let world = World::generate(&WorldConfig {
        seed,
        difficulty,
        cell_m: 4.0,
    });
    let mut img = terrain_base(&world, px);
    let s = world.station.pos_enu_m;
    draw_station_marker(
        &mut img,
        map_to_px(s.x, s.y, px),
        (px as f64 / 60.0).max(2.0),
    );
    img
}

/// A sheet of terrains: one row per difficulty (labelled "D1".."D10"), one column per seed
/// (labelled "SEED 23"), each cell a `thumb_px` terrain thumbnail of that world generated on
/// a 4 m grid, under a title. Thumbnails are generated in parallel.
pub fn matrix(seeds: &[u64], difficulties: &[u8], thumb_px: usize) -> Image {
    let t = thumb_px.max(1);
    let scale = (t / 80).max(1);
    let title_scale = scale + 1;
    let gap = (t / 16).max(4);
    let th = Image::text_height(scale);
    let row_label_w = difficulties
        .iter()
        .map(|d| Image::text_width(&format!("D{d}"), scale))
        .max()
        .unwrap_or(0);
    let title = "TERRAIN  ROWS: DIFFICULTY  COLUMNS: SEED";
    let title_h = Image::text_height(title_scale) + 2 * gap;
    let col_label_h = th + gap;
    let left = gap + row_label_w + gap;
    let (cols, rows) = (seeds.len(), difficulties.len());
    let width = (left + cols * (t + gap)).max(gap + Image::text_width(title, title_scale) + gap);
    let height = title_h + col_label_h + rows * (t + gap);
    let mut img = Image::new(width, height, SHEET);
    img.text(gap as i64, gap as i64, title, title_scale, INK);

    let cells: Vec<(usize, usize)> = (0..rows)
        .flat_map(|r| (0..cols).map(move |c| (r, c)))
        .collect();
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .clamp(1, cells.len().max(1));
    let chunk = cells.len().div_ceil(threads).max(1);
    let thumbs: Vec<Image> = std::thread::scope(|scope| {
        let handles: Vec<_> = cells
            .chunks(chunk)
            .map(|part| {
                scope.spawn(move || {
                    part.iter()
                        .map(|&(r, c)| matrix_thumb(seeds[c], difficulties[r], t))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
            .collect()
    });

    for (c, seed) in seeds.iter().enumerate() {
        let mut label = format!("SEED {seed}");
        if Image::text_width(&label, scale) > t {
            label = seed.to_string();
        }
        let lw = Image::text_width(&label, scale);
        let x = left + c * (t + gap) + t.saturating_sub(lw) / 2;
        img.text(x as i64, title_h as i64, &label, scale, INK);
    }
    for (r, d) in difficulties.iter().enumerate() {
        let label = format!("D{d}");
        let lw = Image::text_width(&label, scale);
        let y = title_h + col_label_h + r * (t + gap) + (t.saturating_sub(th)) / 2;
        let x = gap + row_label_w - lw;
        img.text(x as i64, y as i64, &label, scale, INK);
    }
    for (&(r, c), thumb) in cells.iter().zip(&thumbs) {
        let x0 = left + c * (t + gap);
        let y0 = title_h + col_label_h + r * (t + gap);
        for y in 0..t {
            let src = y * t * 3;
            let dst = ((y0 + y) * width + x0) * 3;
            img.rgb[dst..dst + t * 3].copy_from_slice(&thumb.rgb[src..src + t * 3]);
        }
        let (x0, y0, ti) = (x0 as i64, y0 as i64, t as i64);
        img.fill_rect(x0 - 1, y0 - 1, ti + 2, 1, INK, 0.6);
        img.fill_rect(x0 - 1, y0 + ti, ti + 2, 1, INK, 0.6);
        img.fill_rect(x0 - 1, y0, 1, ti, INK, 0.6);
        img.fill_rect(x0 + ti, y0, 1, ti, INK, 0.6);
    }
    img
}

#[cfg(test)]
mod tests {
    use super::*;

    fn world(seed: u64, difficulty: u8) -> World {
        World::generate(&WorldConfig {
            seed,
            difficulty,
            cell_m: 4.0,
        })
    }

    fn is_linkish(c: [u8; 3]) -> bool {
        c[0] < 80 && c[1] > 150 && c[2] > 180
    }

    #[test]
    fn map_to_px_maps_corners_and_centre() {
        assert_eq!(map_to_px(-HALF_MAP_M, HALF_MAP_M, 200), (0.0, 0.0));
        assert_eq!(map_to_px(HALF_MAP_M, -HALF_MAP_M, 200), (200.0, 200.0));
        assert_eq!(map_to_px(0.0, 0.0, 200), (100.0, 100.0));
        // North is up: a point north of the centre has a smaller row.
        let (c, r) = map_to_px(0.0, 300.0, 800);
        assert_eq!((c, r), (400.0, 200.0));
        // East is right.
        assert_eq!(map_to_px(300.0, 0.0, 800), (600.0, 400.0));
        // Round trip through the inverse.
        let (x, y) = px_to_map(123.5, 45.25, 200);
        let (c, r) = map_to_px(x, y, 200);
        assert!((c - 123.5).abs() < 1e-9 && (r - 45.25).abs() < 1e-9);
        assert_eq!(pixel_centre_m(0, 0, 1200), (-599.5, 599.5));
    }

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

    #[test]
    fn text_draws_pixels_inside_its_box() {
        let mut img = Image::new(80, 20, [0, 0, 0]);
        let w = img.text(2, 3, "D10 seed 23/5.", 1, WHITE);
        assert_eq!(w, Image::text_width("D10 seed 23/5.", 1));
        assert_eq!(w, 14 * 6 - 1);
        let lit_px: Vec<(usize, usize)> = (0..20)
            .flat_map(|y| (0..80).map(move |x| (x, y)))
            .filter(|&(x, y)| img.get(x, y) == WHITE)
            .collect();
        assert!(lit_px.len() > 50, "{} pixels", lit_px.len());
        assert!(
            lit_px
                .iter()
                .all(|&(x, y)| (2..2 + w).contains(&x) && (3..10).contains(&y))
        );
        // Scale 2 doubles the box; a blank or unknown character draws nothing.
        let mut big = Image::new(40, 20, [0, 0, 0]);
        assert_eq!(big.text(0, 0, "8", 2, WHITE), 10);
        // '8' starts one font pixel in (columns 2..4 at scale 2), its left stroke one row down.
        assert_eq!(big.get(2, 0), WHITE);
        assert_eq!(big.get(1, 0), [0, 0, 0]);
        assert_eq!(big.get(0, 2), WHITE);
        let mut blank = Image::new(40, 20, [0, 0, 0]);
        blank.text(0, 0, " ~", 2, WHITE);
        assert!(blank.rgb.iter().all(|&v| v == 0));
        // Every character the titles use has a glyph.
        for ch in "0123456789ABCDEFGHIJKLMNOPQRSTUVWXYZ.-:/,()%+=".chars() {
            assert!(glyph(ch).is_some_and(|g| g.iter().any(|&r| r != 0)), "{ch}");
        }
    }

    #[test]
    fn title_falls_back_to_a_shorter_candidate_that_fits() {
        let mut img = Image::new(100, 30, [0, 0, 0]);
        let titles = [
            "A TITLE FAR TOO LONG FOR IT".to_string(),
            "SHORT".to_string(),
        ];
        title_bar(&mut img, &titles, 1);
        let right_most = (0..30)
            .flat_map(|y| (0..100).map(move |x| (x, y)))
            .filter(|&(x, y)| img.get(x, y) == WHITE)
            .map(|(x, _)| x)
            .max();
        let p = pad(1) as usize + 1;
        assert_eq!(right_most, Some(p + Image::text_width("SHORT", 1) - 1));
        let w = World::generate(&WorldConfig {
            seed: 1234567,
            difficulty: 10,
            cell_m: 4.0,
        });
        let t = world_titles(&w, "REFORESTATION VALUE", "REFOREST", "X");
        assert_eq!(t[0], "REFORESTATION VALUE  SEED 1234567  DIFFICULTY 10  X");
        assert_eq!(t.last().map(String::as_str), Some("REFOREST"));
    }

    #[test]
    fn ramps_run_between_their_ends() {
        assert_eq!(heat_colour(0.0), HEAT_STOPS[0]);
        assert_eq!(heat_colour(0.5), HEAT_STOPS[1]);
        assert_eq!(heat_colour(1.0), HEAT_STOPS[2]);
        assert_eq!(ramp(&HEIGHT_STOPS, 0.0), HEIGHT_STOPS[0]);
        assert_eq!(ramp(&HEIGHT_STOPS, 1.0), HEIGHT_STOPS[5]);
        assert_eq!(ramp(&HEIGHT_STOPS, 7.0), HEIGHT_STOPS[5]);
    }

    #[test]
    fn reforestation_is_greener_near_trees_than_far_from_them() {
        let w = world(23, 5);
        let px = 200;
        let img = reforestation(&w, px);
        assert_eq!((img.width, img.height), (px, px));
        // Only the middle of the picture: the title and legends sit at the edges.
        let rows = px * 20 / 100..px * 70 / 100;
        let cols = px * 5 / 100..px * 95 / 100;
        let mut near = None;
        let mut far = None;
        let s = w.station.pos_enu_m;
        for row in rows {
            for col in cols.clone() {
                let (x, y) = pixel_centre_m(col, row, px);
                let d = w.trees.nearest_distance_m(x, y);
                let off_station = (x - s.x).hypot(y - s.y) > 40.0;
                if near.is_none() && (9.0..=11.0).contains(&d) {
                    near = Some((col, row));
                }
                if far.is_none() && d > 90.0 && off_station {
                    far = Some((col, row));
                }
            }
        }
        let (near, far) = (
            near.expect("a pixel 10 m from a tree"),
            far.expect("a far pixel"),
        );
        let greenness = |(c, r): (usize, usize)| {
            let p = img.get(c, r);
            i32::from(p[1]) - i32::from(p[0])
        };
        assert!(
            greenness(near) > greenness(far) + 60,
            "near {:?} far {:?}",
            img.get(near.0, near.1),
            img.get(far.0, far.1)
        );
        assert!(img.get(far.0, far.1)[0] > 150, "far from trees is red");
    }

    #[test]
    fn network_links_drones_in_range_only() {
        let w = world(23, 5);
        let px = 200;
        let z = 40.0;
        let close = [Vector3::new(0.0, 60.0, z), Vector3::new(100.0, 60.0, z)];
        let img = network(&w, &close, 200.0, 3, px);
        let (mc, mr) = map_to_px(50.0, 60.0, px);
        let near_mid = |img: &Image| {
            (mr as usize - 1..=mr as usize + 1)
                .flat_map(|r| (mc as usize - 1..=mc as usize + 1).map(move |c| (c, r)))
                .any(|(c, r)| is_linkish(img.get(c, r)))
        };
        assert!(near_mid(&img), "a link between drones 100 m apart");

        let apart = [Vector3::new(-150.0, 60.0, z), Vector3::new(150.0, 60.0, z)];
        let img = network(&w, &apart, 200.0, 3, px);
        let (mc, mr) = map_to_px(0.0, 60.0, px);
        let any_link = (mr as usize - 1..=mr as usize + 1)
            .flat_map(|r| (mc as usize - 1..=mc as usize + 1).map(move |c| (c, r)))
            .any(|(c, r)| is_linkish(img.get(c, r)));
        assert!(!any_link, "no link between drones 300 m apart");
        // ...but the drones themselves are drawn.
        let (dc, dr) = map_to_px(150.0, 60.0, px);
        assert_eq!(img.get(dc as usize, dr as usize), DRONE);
        // With k = 0 nobody links, even close by.
        let img = network(&w, &close, 200.0, 0, px);
        let (mc, mr) = map_to_px(50.0, 60.0, px);
        assert!(!is_linkish(img.get(mc as usize, mr as usize)));
    }

    #[test]
    fn sample_positions_are_deterministic_and_near_the_station() {
        let w = world(23, 5);
        let a = sample_positions(&w, 10, 7);
        assert_eq!(a.len(), 10);
        assert_eq!(a, sample_positions(&w, 10, 7));
        assert_ne!(a, sample_positions(&w, 10, 8));
        let s = w.station.pos_enu_m;
        for p in &a {
            assert!((p.x - s.x).hypot(p.y - s.y) <= SAMPLE_SPREAD_M + 1e-9);
            assert!(p.x.abs() < HALF_MAP_M && p.y.abs() < HALF_MAP_M);
            assert!((p.z - w.terrain.height_at(p.x, p.y) - SAMPLE_AGL_M).abs() < 1e-9);
        }
        assert!(sample_positions(&w, 0, 1).is_empty());
    }

    #[test]
    fn pictures_have_the_asked_size_and_show_the_cover() {
        let w = world(23, 5);
        let px = 200;
        let s = w.station.pos_enu_m;
        let (sc, sr) = map_to_px(s.x, s.y, px);
        for img in [terrain(&w, px), forest(&w, px), heightmap(&w, px)] {
            assert_eq!(
                (img.width, img.height, img.rgb.len()),
                (px, px, px * px * 3)
            );
            // The station marker's core is drawn where the station is.
            assert_eq!(img.get(sc as usize, sr as usize), STATION_CORE);
            // A title band: dark-tinted pixels at the top, with white text somewhere in it.
            assert!((0..px).any(|c| img.get(c, 4) == WHITE));
        }
        // On the plain cover map a pixel over the middle of a dense stand is dark green and
        // a bare pixel far from trees is beige.
        let img = forest(&w, 600);
        let mut found_tree = false;
        let mut found_bare = false;
        for row in 100..450 {
            for col in 50..550 {
                let (x, y) = pixel_centre_m(col, row, 600);
                if (x - s.x).hypot(y - s.y) < 60.0 {
                    continue;
                }
                if !found_tree && w.trees.nearest_distance_m(x, y) < 0.3 {
                    let p = img.get(col, row);
                    assert!(p[1] < 140 && p[1] > p[0] && p[1] > p[2], "tree pixel {p:?}");
                    found_tree = true;
                }
                if !found_bare
                    && w.ground_at(x, y) == Ground::Bare
                    && w.trees.nearest_distance_m(x, y) > 10.0
                {
                    assert_eq!(img.get(col, row), PLAIN_BARE);
                    found_bare = true;
                }
            }
        }
        assert!(found_tree && found_bare);
    }

    #[test]
    fn heightmap_draws_contours_and_colours_by_height() {
        let w = world(5, 10);
        let px = 200;
        let img = heightmap(&w, px);
        let dark = img
            .rgb
            .chunks(3)
            .filter(|p| p.iter().all(|&v| v < 120) && p[2] < 150)
            .count();
        assert!(dark > 200, "contour pixels: {dark}");
        // The valley floor is bluer than the rim at difficulty 10.
        let (cc, cr) = map_to_px(0.0, -150.0, px);
        let (ec, er) = map_to_px(-560.0, -150.0, px);
        let centre = img.get(cc as usize, cr as usize);
        let edge = img.get(ec as usize, er as usize);
        assert!(
            w.terrain.height_at(0.0, -150.0) + 20.0 < w.terrain.height_at(-560.0, -150.0),
            "valley"
        );
        assert!(
            i32::from(centre[2]) - i32::from(centre[0]) > i32::from(edge[2]) - i32::from(edge[0]),
            "centre {centre:?} edge {edge:?}"
        );
    }

    #[test]
    fn matrix_lays_out_one_thumbnail_per_world() {
        let t = 40;
        let img = matrix(&[1, 2, 3], &[1, 9], t);
        let one = matrix(&[1], &[1], t);
        assert!(img.width >= one.width && img.height > one.height);
        // Each extra column/row adds a thumbnail and a gap.
        let gap = (t / 16).max(4);
        assert_eq!(img.height - one.height, t + gap);
        // The cell of row 1 (D9), column 2 (seed 3) holds that world's thumbnail.
        let label_w = Image::text_width("D9", 1);
        let left = gap + label_w + gap;
        let top = Image::text_height(2) + 2 * gap + Image::text_height(1) + gap;
        let thumb = matrix_thumb(3, 9, t);
        let (x0, y0) = (left + 2 * (t + gap), top + (t + gap));
        for (x, y) in [(0, 0), (t / 2, t / 3), (t - 1, t - 1)] {
            assert_eq!(img.get(x0 + x, y0 + y), thumb.get(x, y));
        }
        // The cells differ: different worlds, different pictures.
        let base = matrix_thumb(2, 9, t);
        assert_ne!(base, matrix_thumb(3, 9, t));
        assert_ne!(base, matrix_thumb(2, 1, t));
        // Empty inputs still give a titled sheet.
        let empty = matrix(&[], &[], t);
        assert!(empty.width > 0 && empty.height > 0);
    }
}
