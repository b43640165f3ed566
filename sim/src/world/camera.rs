//! The downward camera: 16 x 16 grey pixels, 120 degree field of view, values 0..1.
//!
//! What the ground looks like is precomputed once per world as a mip pyramid
//! ([`GroundTexture`]): a grey level per terrain sample (canopy dark, grass mid, bare ground
//! light, the station pad white, off-map black) with hill shading, then averaged 2 x 2 per
//! level. A frame is then 256 look-ups in the level whose cell matches the pixel's footprint,
//! so a high drone sees a blurred forest instead of aliasing noise, and a frame costs well
//! under a microsecond.
//!
//! Model: a gimbal-held pinhole camera looking straight down (roll and pitch do not tilt it),
//! projected onto a flat plane at the ground height under the drone. Row 0 is the image top,
//! which is the drone's forward direction; column 0 is its left.

use nalgebra::Vector3;

use crate::world::Station;
use crate::world::forest::Ground;
use crate::world::terrain::{HALF_MAP_M, Terrain};

/// `tan(CAMERA_FOV_DEG / 2)` = tan(60 degrees) = sqrt(3).
const TAN_HALF_FOV: f64 = 1.732_050_807_568_877_2;

/// Half the side of the square of ground the camera sees from `agl_m` above it, m.
pub fn footprint_half_width_m(agl_m: f64) -> f64 {
    agl_m.max(CAMERA_MIN_HEIGHT_M) * TAN_HALF_FOV
}

/// Pixels per image side.
pub const CAMERA_PX: usize = 16;
/// Full field of view across the image side, degrees.
pub const CAMERA_FOV_DEG: f64 = 120.0;
/// The lens is never treated as lower than this above ground, metres (a landed drone sees
/// the few square metres under it).
pub const CAMERA_MIN_HEIGHT_M: f64 = 0.5;

/// One camera frame, row-major, row 0 = image top.
pub type Frame = [f32; CAMERA_PX * CAMERA_PX];

/// Grey level of each cover class before shading.
pub const GREY_CANOPY: f32 = 0.18;
/// Grass.
pub const GREY_FERTILE: f32 = 0.50;
/// Rock and sand.
pub const GREY_BARE: f32 = 0.80;
/// The station pad.
pub const GREY_PAD: f32 = 1.0;
/// Beyond the map edge.
pub const GREY_OFF_MAP: f32 = 0.0;
/// Radius of the white pad marking, metres.
pub const PAD_MARK_RADIUS_M: f64 = 6.0;

/// The world as the camera sees it, at every power-of-two resolution.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundTexture {
    /// Level 0 cell, metres (the terrain's).
    cell_m: f64,
    /// `levels[k]` has side `sides[k]`, cell `cell_m * 2^k`.
    levels: Vec<Vec<f32>>,
    sides: Vec<usize>,
}

impl GroundTexture {
    /// Builds the pyramid from the ground cover, with hill shading from the terrain.
    pub fn new(terrain: &Terrain, ground: &[Ground], station: &Station) -> GroundTexture {
        let n = terrain.samples_per_side();
        // Sun from the north-west, 45 degrees up (cartography's convention).
        let sun = Vector3::new(-0.5, 0.5, std::f64::consts::FRAC_1_SQRT_2);
        let flat = sun.z;
        let mut base = Vec::with_capacity(n * n);
        for iy in 0..n {
            for ix in 0..n {
                let (gx, gy) = terrain.gradient_at_vertex(ix, iy);
                let normal = Vector3::new(-gx, -gy, 1.0).normalize();
                let shade = ((normal.dot(&sun) - flat) * 0.6) as f32;
                let (x, y) = terrain.vertex_pos_m(ix, iy);
                let on_pad = (x - station.pos_enu_m.x).powi(2) + (y - station.pos_enu_m.y).powi(2)
                    <= PAD_MARK_RADIUS_M * PAD_MARK_RADIUS_M;
                let grey = if on_pad {
                    GREY_PAD
                } else {
                    match ground[iy * n + ix] {
                        Ground::Canopy => GREY_CANOPY + 0.5 * shade,
                        Ground::Fertile => GREY_FERTILE + shade,
                        Ground::Bare => GREY_BARE + shade,
                    }
                };
                base.push(grey.clamp(0.02, 1.0));
            }
        }
        let mut levels = vec![base];
        let mut sides = vec![n];
        while *sides.last().unwrap_or(&1) > 4 {
            let (prev, ps) = (
                levels.last().map(Vec::as_slice).unwrap_or(&[]),
                sides[sides.len() - 1],
            );
            let s = ps.div_ceil(2);
            let mut next = Vec::with_capacity(s * s);
            for j in 0..s {
                for i in 0..s {
                    let (i0, j0) = (2 * i, 2 * j);
                    let (i1, j1) = ((2 * i + 1).min(ps - 1), (2 * j + 1).min(ps - 1));
                    let sum = prev[j0 * ps + i0]
                        + prev[j0 * ps + i1]
                        + prev[j1 * ps + i0]
                        + prev[j1 * ps + i1];
                    next.push(sum * 0.25);
                }
            }
            levels.push(next);
            sides.push(s);
        }
        GroundTexture {
            cell_m: terrain.cell_m(),
            levels,
            sides,
        }
    }

    /// Number of pyramid levels.
    pub fn levels(&self) -> usize {
        self.levels.len()
    }

    /// Grey level at `(x, y)` in pyramid level `level`, nearest sample; black off the map.
    #[inline]
    pub fn sample(&self, level: usize, x_m: f64, y_m: f64) -> f32 {
        let inv_cell = 1.0 / (self.cell_m * f64::from(1u32 << level));
        sample_level(&self.levels[level], self.sides[level], inv_cell, x_m, y_m)
    }

    /// Renders the frame of a drone at `pos_enu_m` with NED yaw `yaw_rad` (0 = north,
    /// clockwise positive) above ground at height `ground_m`.
    pub fn render(&self, pos_enu_m: &Vector3<f64>, yaw_rad: f64, ground_m: f64, out: &mut Frame) {
        let half_width_m = footprint_half_width_m(pos_enu_m.z - ground_m);
        let pixel_m = 2.0 * half_width_m / CAMERA_PX as f64;
        let mut level = 0;
        while level + 1 < self.levels.len() && self.cell_m * f64::from(2u32 << level) <= pixel_m {
            level += 1;
        }
        let (sin_y, cos_y) = libm::sincos(yaw_rad);
        // Forward and right unit vectors in ENU for a NED yaw.
        let (fwd_e, fwd_n) = (sin_y, cos_y);
        let (right_e, right_n) = (cos_y, -sin_y);
        let (texels, side) = (&self.levels[level][..], self.sides[level]);
        let inv_cell = 1.0 / (self.cell_m * f64::from(1u32 << level));
        // Texel coordinates are affine in the pixel indices, so walk them in 32.32 fixed
        // point: two integer adds per pixel instead of two float-to-int conversions.
        // Truncation, not rounding: `round` is a libm call on baseline x86-64, and a bias of
        // 2^-32 texel is invisible.
        let fixed = |t: f64| (t * FIXED_ONE) as i64;
        let max_t = fixed(2.0 * HALF_MAP_M * inv_cell);
        let last = side as i64 - 1;
        let step_x = fixed(right_e * pixel_m * inv_cell);
        let step_y = fixed(right_n * pixel_m * inv_cell);
        let u0 = -half_width_m + 0.5 * pixel_m;
        for row in 0..CAMERA_PX {
            // Pixel centres: row 0 is the forward edge, column 0 the left edge.
            let v = half_width_m - (row as f64 + 0.5) * pixel_m;
            let x = pos_enu_m.x + fwd_e * v + right_e * u0;
            let y = pos_enu_m.y + fwd_n * v + right_n * u0;
            let mut tx = fixed((x + HALF_MAP_M) * inv_cell);
            let mut ty = fixed((y + HALF_MAP_M) * inv_cell);
            for px in &mut out[row * CAMERA_PX..(row + 1) * CAMERA_PX] {
                *px = if tx < 0 || ty < 0 || tx > max_t || ty > max_t {
                    GREY_OFF_MAP
                } else {
                    let ix = ((tx + FIXED_HALF) >> FIXED_BITS).min(last) as usize;
                    let iy = ((ty + FIXED_HALF) >> FIXED_BITS).min(last) as usize;
                    texels[iy * side + ix]
                };
                tx += step_x;
                ty += step_y;
            }
        }
    }
}

const FIXED_BITS: u32 = 32;
const FIXED_ONE: f64 = (1u64 << FIXED_BITS) as f64;
const FIXED_HALF: i64 = 1 << (FIXED_BITS - 1);

/// Nearest texel of one pyramid level at `(x, y)`; black off the map.
#[inline]
fn sample_level(texels: &[f32], side: usize, inv_cell: f64, x_m: f64, y_m: f64) -> f32 {
    if !(x_m.abs() <= HALF_MAP_M && y_m.abs() <= HALF_MAP_M) {
        return GREY_OFF_MAP;
    }
    // In range by the test above, so the casts cannot wrap; `min` guards the last texel.
    let ix = (((x_m + HALF_MAP_M) * inv_cell + 0.5) as usize).min(side - 1);
    let iy = (((y_m + HALF_MAP_M) * inv_cell + 0.5) as usize).min(side - 1);
    texels[iy * side + ix]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::World;
    use crate::world::config::WorldConfig;

    fn frame(world: &World, x: f64, y: f64, agl: f64, yaw: f64) -> Frame {
        let g = world.terrain.height_at(x, y);
        let mut f = [0.0; CAMERA_PX * CAMERA_PX];
        world
            .texture
            .render(&Vector3::new(x, y, g + agl), yaw, g, &mut f);
        f
    }

    fn mean(f: &Frame) -> f32 {
        f.iter().sum::<f32>() / f.len() as f32
    }

    /// Share of the 13 m x 13 m square around `(x, y)` that is of cover `want`.
    fn share(world: &World, x: f64, y: f64, want: Ground) -> f64 {
        let hits = (-6..=6).flat_map(|dy| (-6..=6).map(move |dx| (dx, dy)));
        hits.filter(|&(dx, dy)| world.ground_at(x + f64::from(dx), y + f64::from(dy)) == want)
            .count() as f64
            / 169.0
    }

    /// The spot (on a 5 m grid, away from the pad) with the most of cover `want` around it.
    fn find(world: &World, want: Ground) -> (f64, f64, f64) {
        let s = world.station.pos_enu_m;
        let mut best = (0.0, 0.0, -1.0);
        for iy in (-580..580).step_by(5) {
            for ix in (-580..580).step_by(5) {
                let (x, y) = (f64::from(ix), f64::from(iy));
                if (x - s.x).hypot(y - s.y) > 20.0 {
                    let sh = share(world, x, y, want);
                    if sh > best.2 {
                        best = (x, y, sh);
                    }
                }
            }
        }
        best
    }

    #[test]
    fn forest_looks_darker_than_grass_which_is_darker_than_bare_ground() {
        let world = World::generate(&WorldConfig::new(23, 5, 1.0));
        // 3 m up, the frame covers 10 m x 10 m: inside each patch.
        let mut means = Vec::new();
        for want in [Ground::Canopy, Ground::Fertile, Ground::Bare] {
            let (x, y, sh) = find(&world, want);
            assert!(sh > 0.6, "{want:?}: only {sh} of it anywhere");
            means.push(mean(&frame(&world, x, y, 3.0, 0.3)));
        }
        let (canopy, grass, bare) = (means[0], means[1], means[2]);
        assert!(
            canopy + 0.1 < grass && grass + 0.15 < bare,
            "canopy {canopy}, grass {grass}, bare {bare}"
        );
        let s = world.station.pos_enu_m;
        assert!(
            mean(&frame(&world, s.x, s.y, 2.0, 0.0)) > 0.95,
            "the pad is white"
        );
    }

    #[test]
    fn values_in_range_and_off_map_is_black() {
        let world = World::generate(&WorldConfig::new(1, 3, 2.0));
        let f = frame(&world, 0.0, 0.0, 60.0, 1.0);
        assert!(f.iter().all(|v| (0.0..=1.0).contains(v)));
        // At the east edge looking north: the right half of the image is off the map.
        let f = frame(&world, 600.0, 0.0, 30.0, 0.0);
        for row in 0..CAMERA_PX {
            assert_eq!(f[row * CAMERA_PX + CAMERA_PX - 1], GREY_OFF_MAP);
            assert!(f[row * CAMERA_PX] > GREY_OFF_MAP);
        }
    }

    #[test]
    fn image_top_is_forward() {
        // Facing east at the north edge: the image's left (north) is off the map.
        let world = World::generate(&WorldConfig::new(1, 3, 2.0));
        let f = frame(&world, 0.0, 600.0, 30.0, std::f64::consts::FRAC_PI_2);
        for row in 0..CAMERA_PX {
            assert_eq!(
                f[row * CAMERA_PX],
                GREY_OFF_MAP,
                "left column is north of the edge"
            );
            assert!(f[row * CAMERA_PX + CAMERA_PX - 1] > GREY_OFF_MAP);
        }
        // Facing north at the north edge: the top rows are off the map, the bottom rows not.
        let f = frame(&world, 0.0, 600.0, 30.0, 0.0);
        assert!(f[..CAMERA_PX].iter().all(|&v| v == GREY_OFF_MAP));
        assert!(
            f[(CAMERA_PX - 1) * CAMERA_PX..]
                .iter()
                .all(|&v| v > GREY_OFF_MAP)
        );
    }
}
