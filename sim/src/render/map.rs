//! What the map pictures share: the projection between world ENU metres and pixels (north
//! up, the whole map filling a square picture), hill shading, tree canopy coverage, and the
//! two coloured backgrounds the figures draw over (the shaded terrain and the reforestation
//! heat map).

use crate::world::World;
use crate::world::forest::{CANOPY_RADIUS_M, Ground};
use crate::world::reward::{self, VALUE_FAR_M};
use crate::world::terrain::{HALF_MAP_M, MAP_SIZE_M};

use super::palette::{
    CANOPY, GRASS_HIGH, GRASS_LOW, HEAT_TREE, INK, ROCK, SAND, heat_colour, lit, mix,
};
use super::raster::{Image, clip_range};

/// Vertical exaggeration of the hill shading: a 10 m relief over 1200 m would be invisible.
const SHADE_EXAGGERATION: f64 = 3.0;
/// Direction toward the light: azimuth 315 degrees (north-west), 45 degrees up.
const LIGHT: [f64; 3] = [-0.5, 0.5, std::f64::consts::FRAC_1_SQRT_2];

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
pub(super) fn pixel_centre_m(col: usize, row: usize, px: usize) -> (f64, f64) {
    px_to_map(col as f64 + 0.5, row as f64 + 0.5, px)
}

/// Pixels per metre of a `px`-wide map.
#[inline]
pub(super) fn px_per_m(px: usize) -> f64 {
    px as f64 / MAP_SIZE_M
}

/// Hill shading at `(x, y)` from central differences `step` metres apart: returns the light
/// factor (1 on flat ground, up to 1.25 facing the north-west light, down to 0.4 away from
/// it) and the true slope as a gradient magnitude.
pub(super) fn relief(world: &World, x: f64, y: f64, step: f64) -> (f64, f64) {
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
pub(super) fn shade_step(world: &World, px: usize) -> f64 {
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
pub(super) fn canopy_coverage(world: &World, px: usize) -> Vec<f32> {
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

/// The shaded relief coloured by cover, trees as canopy dots, without overlays.
pub(super) fn terrain_base(world: &World, px: usize) -> Image {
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

/// The reforestation heat map with the trees, no annotations: the background of
/// [`reforestation`](super::reforestation) and [`flight_paths`](super::flight_paths).
pub(super) fn reforestation_base(world: &World, px: usize) -> Image {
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
