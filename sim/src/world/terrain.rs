//! Procedural terrain: a seeded fractal-noise height field over the 1200 m x 1200 m map.
//!
//! Heights are sampled on a square grid (1 m by default) whose corners are the map corners;
//! queries in between are bilinear. Frame: x east, y north, origin at the map centre, heights
//! in metres above the map's lowest point.

use noise::{Fbm, MultiFractal, NoiseFn, Perlin};

use crate::world::hash::sub_seed;

/// Side of the square map, metres.
pub const MAP_SIZE_M: f64 = 1200.0;
/// Half the map side: the map spans `-HALF_MAP_M..=HALF_MAP_M` east and north.
pub const HALF_MAP_M: f64 = MAP_SIZE_M / 2.0;
/// Relief at difficulty 10, metres: the paper's "maximum mountain altitude of 100 meters".
pub const MAX_RELIEF_M: f64 = 100.0;

/// Fractal-noise octaves: six take features from the ~500 m hills down to ~16 m bumps.
const OCTAVES: usize = 6;
/// Amplitude ratio between successive octaves.
const PERSISTENCE: f64 = 0.5;
/// Frequency ratio between successive octaves.
const LACUNARITY: f64 = 2.0;
/// Wavelength of the lowest octave, metres: about two hills across the map.
const BASE_WAVELENGTH_M: f64 = 600.0;
/// Weight of the bowl (valley) filter at difficulty 10; zero at difficulty 1.
const MAX_BOWL_WEIGHT: f64 = 0.6;

/// Random stream id of the terrain noise (see [`sub_seed`]).
pub(crate) const STREAM_TERRAIN: u64 = 1;

/// A height field with bilinear queries.
#[derive(Debug, Clone)]
pub struct Terrain {
    /// Samples per side (grid vertices), `MAP_SIZE_M / cell_m + 1`.
    n: usize,
    /// Grid spacing, metres.
    cell_m: f64,
    /// `1 / cell_m`: queries multiply instead of divide.
    inv_cell: f64,
    /// Row-major heights, metres; row `iy` is north coordinate `-HALF_MAP_M + iy * cell_m`.
    heights_m: Vec<f32>,
    /// Highest sample, metres (the lowest is 0).
    max_height_m: f64,
    /// Steepest height change between neighbouring samples, m/m: bounds how fast the
    /// ground can rise under a moving drone.
    max_gradient: f64,
}

/// Relief (highest minus lowest point) at a difficulty, metres: 10 m per level.
pub fn relief_m(difficulty: u8) -> f64 {
    MAX_RELIEF_M * f64::from(difficulty.clamp(1, 10)) / 10.0
}

/// Bowl filter in 0..1: 0 at the map centre rising with the squared distance to 1 at the map
/// corners, so that blending it in turns the terrain into a valley. It is smooth everywhere
/// inside the map (a cap at the edge would leave a visible circular crease).
fn bowl(x_m: f64, y_m: f64) -> f64 {
    (x_m * x_m + y_m * y_m) / (2.0 * HALF_MAP_M * HALF_MAP_M)
}

impl Terrain {
    /// Generates the terrain of `(seed, difficulty)`; the same inputs give the same bits.
    pub fn generate(seed: u64, difficulty: u8, cell_m: f64) -> Terrain {
        let n = (MAP_SIZE_M / cell_m).round() as usize + 1;
        let cell_m = MAP_SIZE_M / (n - 1) as f64;
        let fbm = Fbm::<Perlin>::new(sub_seed(seed, STREAM_TERRAIN) as u32)
            .set_octaves(OCTAVES)
            .set_persistence(PERSISTENCE)
            .set_lacunarity(LACUNARITY)
            .set_frequency(1.0);
        let bowl_weight = MAX_BOWL_WEIGHT * f64::from(difficulty.clamp(1, 10) - 1) / 9.0;

        let mut raw = vec![0.0f64; n * n];
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for iy in 0..n {
            let y = -HALF_MAP_M + iy as f64 * cell_m;
            for ix in 0..n {
                let x = -HALF_MAP_M + ix as f64 * cell_m;
                let v = fbm.get([x / BASE_WAVELENGTH_M, y / BASE_WAVELENGTH_M]);
                raw[iy * n + ix] = v;
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
        // Normalise the noise to 0..1, blend in the bowl, and normalise again so the relief is
        // exactly the difficulty's.
        let span = (hi - lo).max(1e-12);
        let (mut lo2, mut hi2) = (f64::INFINITY, f64::NEG_INFINITY);
        for iy in 0..n {
            let y = -HALF_MAP_M + iy as f64 * cell_m;
            for ix in 0..n {
                let x = -HALF_MAP_M + ix as f64 * cell_m;
                let i = iy * n + ix;
                let v = (1.0 - bowl_weight) * (raw[i] - lo) / span + bowl_weight * bowl(x, y);
                raw[i] = v;
                lo2 = lo2.min(v);
                hi2 = hi2.max(v);
            }
        }
        let relief = relief_m(difficulty);
        let span2 = (hi2 - lo2).max(1e-12);
        let heights_m: Vec<f32> = raw
            .iter()
            .map(|&v| ((v - lo2) / span2 * relief) as f32)
            .collect();
        let max_height_m = heights_m.iter().fold(0.0f32, |a, &b| a.max(b)) as f64;
        let mut max_gradient = 0.0f64;
        for iy in 0..n {
            for ix in 0..n {
                let h = heights_m[iy * n + ix];
                let east = if ix + 1 < n {
                    (heights_m[iy * n + ix + 1] - h).abs()
                } else {
                    0.0
                };
                let north = if iy + 1 < n {
                    (heights_m[(iy + 1) * n + ix] - h).abs()
                } else {
                    0.0
                };
                max_gradient = max_gradient.max(f64::from(east.max(north)) / cell_m);
            }
        }
        Terrain {
            n,
            cell_m,
            inv_cell: 1.0 / cell_m,
            heights_m,
            max_height_m,
            max_gradient,
        }
    }

    /// Steepest ground between neighbouring samples, m/m. Along any straight path the ground
    /// rises at most `sqrt(2)` times this per metre (bilinear cells).
    pub fn max_gradient(&self) -> f64 {
        self.max_gradient
    }

    /// Samples per side.
    pub fn samples_per_side(&self) -> usize {
        self.n
    }

    /// Grid spacing, metres.
    pub fn cell_m(&self) -> f64 {
        self.cell_m
    }

    /// Highest point, metres above the lowest.
    pub fn max_height_m(&self) -> f64 {
        self.max_height_m
    }

    /// All samples, row-major from the south-west corner.
    pub fn samples(&self) -> &[f32] {
        &self.heights_m
    }

    /// Height of grid vertex `(ix, iy)`, metres.
    #[inline]
    pub fn sample(&self, ix: usize, iy: usize) -> f64 {
        f64::from(self.heights_m[iy * self.n + ix])
    }

    /// East/north position of grid vertex `(ix, iy)`, metres.
    #[inline]
    pub fn vertex_pos_m(&self, ix: usize, iy: usize) -> (f64, f64) {
        (
            -HALF_MAP_M + ix as f64 * self.cell_m,
            -HALF_MAP_M + iy as f64 * self.cell_m,
        )
    }

    /// Grid cell containing `(x, y)` (clamped to the map) and the fractions inside it.
    #[inline]
    fn locate(&self, x_m: f64, y_m: f64) -> (usize, usize, f64, f64) {
        let last = (self.n - 2) as f64;
        let fx = ((x_m + HALF_MAP_M) * self.inv_cell).clamp(0.0, last + 1.0);
        let fy = ((y_m + HALF_MAP_M) * self.inv_cell).clamp(0.0, last + 1.0);
        // Non-negative after the clamp, so truncation is floor (and needs no libm call on
        // baseline x86-64, which has no rounding instruction).
        let ix = (fx as i32 as usize).min(self.n - 2);
        let iy = (fy as i32 as usize).min(self.n - 2);
        (ix, iy, fx - ix as f64, fy - iy as f64)
    }

    /// Ground height under `(x, y)`, metres, bilinear; outside the map, the edge's height.
    #[inline]
    pub fn height_at(&self, x_m: f64, y_m: f64) -> f64 {
        let (ix, iy, tx, ty) = self.locate(x_m, y_m);
        let i = iy * self.n + ix;
        let h00 = f64::from(self.heights_m[i]);
        let h10 = f64::from(self.heights_m[i + 1]);
        let h01 = f64::from(self.heights_m[i + self.n]);
        let h11 = f64::from(self.heights_m[i + self.n + 1]);
        let south = h00 + (h10 - h00) * tx;
        let north = h01 + (h11 - h01) * tx;
        south + (north - south) * ty
    }

    /// Ground slope at grid vertex `(ix, iy)` as a gradient (dh/dx, dh/dy), central differences.
    pub fn gradient_at_vertex(&self, ix: usize, iy: usize) -> (f64, f64) {
        let x0 = ix.saturating_sub(1);
        let x1 = (ix + 1).min(self.n - 1);
        let y0 = iy.saturating_sub(1);
        let y1 = (iy + 1).min(self.n - 1);
        let gx = (self.sample(x1, iy) - self.sample(x0, iy)) / ((x1 - x0) as f64 * self.cell_m);
        let gy = (self.sample(ix, y1) - self.sample(ix, y0)) / ((y1 - y0) as f64 * self.cell_m);
        (gx, gy)
    }

    /// Ground slope at `(x, y)` in degrees, from the nearest grid vertex.
    pub fn slope_deg_at(&self, x_m: f64, y_m: f64) -> f64 {
        let (ix, iy, tx, ty) = self.locate(x_m, y_m);
        let (gx, gy) =
            self.gradient_at_vertex(ix + usize::from(tx >= 0.5), iy + usize::from(ty >= 0.5));
        libm::atan(libm::sqrt(gx * gx + gy * gy)).to_degrees()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relief_follows_difficulty() {
        for d in [1u8, 5, 10] {
            let t = Terrain::generate(3, d, 4.0);
            let lo = t.samples().iter().fold(f32::INFINITY, |a, &b| a.min(b));
            assert_eq!(lo, 0.0);
            assert!(
                (t.max_height_m() - relief_m(d)).abs() < 1e-3,
                "d={d}: {}",
                t.max_height_m()
            );
        }
        assert_eq!(relief_m(10), MAX_RELIEF_M);
    }

    #[test]
    fn bilinear_hits_vertices_and_interpolates_between() {
        let t = Terrain::generate(1, 5, 2.0);
        let (x, y) = t.vertex_pos_m(100, 200);
        assert_eq!(t.height_at(x, y), t.sample(100, 200));
        let mid = t.height_at(x + 1.0, y);
        let expect = 0.5 * (t.sample(100, 200) + t.sample(101, 200));
        assert!((mid - expect).abs() < 1e-9);
        // Outside the map: clamped to the edge, never a panic.
        assert_eq!(t.height_at(-1e6, -1e6), t.sample(0, 0));
        assert_eq!(
            t.height_at(1e6, 1e6),
            t.sample(t.samples_per_side() - 1, t.samples_per_side() - 1)
        );
    }

    #[test]
    fn high_difficulty_is_a_valley() {
        let t = Terrain::generate(5, 10, 4.0);
        let centre = t.height_at(0.0, 0.0);
        let edges = [
            t.height_at(-590.0, 0.0),
            t.height_at(590.0, 0.0),
            t.height_at(0.0, 590.0),
            t.height_at(0.0, -590.0),
        ];
        let mean_edge = edges.iter().sum::<f64>() / 4.0;
        assert!(
            mean_edge > centre + 20.0,
            "centre {centre}, edges {edges:?}"
        );
    }
}
