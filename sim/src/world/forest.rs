//! Ground cover and forest: a fertility mask, trees placed on it, and a nearest-tree index.
//!
//! Rules (all from the scenario seed):
//! - **Fertile ground** is ground that is not steep (slope under [`FERTILE_MAX_SLOPE_DEG`]),
//!   not among the highest tenth of the relief, and where a low-frequency "soil" noise map is
//!   favourable; lower ground is a little more fertile (water collects there). The rest is
//!   bare ground (rock, sand).
//! - **Trees** stand on a jittered 4 m grid, only on fertile ground, only inside a band of
//!   heights ([`TREE_BAND`], fractions of the relief), and are thinned by a second noise map:
//!   where it is high the forest is dense, where it is low there are no trees at all. This
//!   gives the paper's look of forest patches with edges, clearings and open fertile land,
//!   which is where the reforestation value lives.

use noise::{Fbm, MultiFractal, NoiseFn, Perlin};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::world::hash::sub_seed;
use crate::world::terrain::{HALF_MAP_M, Terrain};

/// Steeper ground than this is bare rock, degrees.
pub const FERTILE_MAX_SLOPE_DEG: f64 = 22.0;
/// Trees grow between these fractions of the relief (0 = lowest point, 1 = highest).
pub const TREE_BAND: (f64, f64) = (0.08, 0.75);
/// Spacing of the tree candidate grid, metres (each candidate is jittered inside its cell).
pub const TREE_GRID_M: f64 = 4.0;
/// Canopy radius used for the camera and the pictures, metres.
pub const CANOPY_RADIUS_M: f64 = 2.0;

const STREAM_SOIL: u64 = 2;
const STREAM_FOREST_NOISE: u64 = 3;
const STREAM_TREE_JITTER: u64 = 4;

/// What covers the ground at one terrain sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Ground {
    /// Rock or sand: nothing grows.
    Bare = 0,
    /// Grass: seeds can take.
    Fertile = 1,
    /// Under a tree's canopy.
    Canopy = 2,
}

/// Fertility per terrain sample (same grid as the [`Terrain`]).
pub fn fertility_mask(terrain: &Terrain, seed: u64) -> Vec<Ground> {
    let soil = Fbm::<Perlin>::new(sub_seed(seed, STREAM_SOIL) as u32)
        .set_octaves(3)
        .set_persistence(0.5)
        .set_frequency(1.0);
    let n = terrain.samples_per_side();
    let top = terrain.max_height_m().max(1e-9);
    let max_grad = libm::tan(FERTILE_MAX_SLOPE_DEG.to_radians());
    let mut mask = Vec::with_capacity(n * n);
    for iy in 0..n {
        for ix in 0..n {
            let (x, y) = terrain.vertex_pos_m(ix, iy);
            let h01 = terrain.sample(ix, iy) / top;
            let (gx, gy) = terrain.gradient_at_vertex(ix, iy);
            let steep = gx * gx + gy * gy > max_grad * max_grad;
            let score = soil.get([x / 220.0, y / 220.0]) + 0.35 * (0.5 - h01);
            let fertile = !steep && h01 < 0.9 && score > -0.12;
            mask.push(if fertile {
                Ground::Fertile
            } else {
                Ground::Bare
            });
        }
    }
    mask
}

/// Places the forest on fertile ground; returns tree positions (east, north), metres.
pub fn place_trees(terrain: &Terrain, mask: &[Ground], seed: u64) -> Vec<[f64; 2]> {
    let density = Fbm::<Perlin>::new(sub_seed(seed, STREAM_FOREST_NOISE) as u32)
        .set_octaves(4)
        .set_persistence(0.5)
        .set_frequency(1.0);
    let mut rng = ChaCha8Rng::seed_from_u64(sub_seed(seed, STREAM_TREE_JITTER));
    let n = terrain.samples_per_side();
    let cell = terrain.cell_m();
    let top = terrain.max_height_m().max(1e-9);
    let per_side = (2.0 * HALF_MAP_M / TREE_GRID_M) as usize;
    let mut trees = Vec::new();
    for gy in 0..per_side {
        for gx in 0..per_side {
            // Two jitter draws and one thinning draw per candidate, always, so the stream
            // stays aligned whatever the rules below decide.
            let jx: f64 = rng.random();
            let jy: f64 = rng.random();
            let keep: f64 = rng.random();
            let x = -HALF_MAP_M + (gx as f64 + jx) * TREE_GRID_M;
            let y = -HALF_MAP_M + (gy as f64 + jy) * TREE_GRID_M;
            let ix = (((x + HALF_MAP_M) / cell).round() as usize).min(n - 1);
            let iy = (((y + HALF_MAP_M) / cell).round() as usize).min(n - 1);
            if mask[iy * n + ix] != Ground::Fertile {
                continue;
            }
            let h01 = terrain.sample(ix, iy) / top;
            if h01 < TREE_BAND.0 || h01 > TREE_BAND.1 {
                continue;
            }
            // Density 0 below a noise of 0.05, rising to 0.85 at 0.35 and above.
            let d = density.get([x / 350.0, y / 350.0]);
            let p = ((d - 0.05) / 0.3).clamp(0.0, 1.0) * 0.85;
            if keep < p {
                trees.push([x, y]);
            }
        }
    }
    trees
}

/// Uniform-grid spatial index over tree positions for nearest-tree queries.
#[derive(Debug, Clone)]
pub struct TreeIndex {
    /// Bucket side, metres.
    bucket_m: f64,
    /// Buckets per side.
    per_side: usize,
    /// `starts[b]..starts[b + 1]` are bucket `b`'s trees in `trees`.
    starts: Vec<u32>,
    /// Tree positions sorted by bucket, metres.
    trees: Vec<[f64; 2]>,
}

impl TreeIndex {
    /// Bucket side: a 16 m bucket holds about a dozen trees inside a forest, so a query
    /// near trees scans a few dozen points.
    pub const BUCKET_M: f64 = 16.0;

    /// Builds the index.
    pub fn new(trees: &[[f64; 2]]) -> TreeIndex {
        let bucket_m = Self::BUCKET_M;
        let per_side = (2.0 * HALF_MAP_M / bucket_m).ceil() as usize;
        let bucket_of = |p: &[f64; 2]| {
            let bx = (((p[0] + HALF_MAP_M) / bucket_m) as usize).min(per_side - 1);
            let by = (((p[1] + HALF_MAP_M) / bucket_m) as usize).min(per_side - 1);
            by * per_side + bx
        };
        let mut counts = vec![0u32; per_side * per_side + 1];
        for p in trees {
            counts[bucket_of(p) + 1] += 1;
        }
        for b in 1..counts.len() {
            counts[b] += counts[b - 1];
        }
        let starts = counts.clone();
        let mut fill = counts;
        let mut sorted = vec![[0.0; 2]; trees.len()];
        for p in trees {
            let b = bucket_of(p);
            sorted[fill[b] as usize] = *p;
            fill[b] += 1;
        }
        TreeIndex {
            bucket_m,
            per_side,
            starts,
            trees: sorted,
        }
    }

    /// Number of trees.
    pub fn len(&self) -> usize {
        self.trees.len()
    }

    /// True when there are no trees.
    pub fn is_empty(&self) -> bool {
        self.trees.is_empty()
    }

    /// All trees (sorted by bucket), metres.
    pub fn trees(&self) -> &[[f64; 2]] {
        &self.trees
    }

    /// Horizontal distance from `(x, y)` to the nearest tree trunk, metres; infinite if the
    /// map has no trees. Exact: it searches rings of buckets outward until no closer tree
    /// can exist.
    pub fn nearest_distance_m(&self, x_m: f64, y_m: f64) -> f64 {
        self.nearest_within_m(x_m, y_m, f64::INFINITY)
    }

    /// As [`Self::nearest_distance_m`], but gives up (infinity) beyond `max_m`; the
    /// reward only needs 75 m, so most queries stop after a ring or two.
    pub fn nearest_within_m(&self, x_m: f64, y_m: f64, max_m: f64) -> f64 {
        if self.trees.is_empty() {
            return f64::INFINITY;
        }
        let ps = self.per_side as i64;
        let bx = (((x_m + HALF_MAP_M) / self.bucket_m).floor() as i64).clamp(0, ps - 1);
        let by = (((y_m + HALF_MAP_M) / self.bucket_m).floor() as i64).clamp(0, ps - 1);
        let mut best2 = f64::INFINITY;
        for ring in 0..=ps {
            // Every tree in ring `ring` is at least `(ring - 1)` buckets away.
            let reach = (ring - 1).max(0) as f64 * self.bucket_m;
            if reach * reach > best2 || reach > max_m {
                break;
            }
            let (x0, x1, y0, y1) = (bx - ring, bx + ring, by - ring, by + ring);
            if x0 < 0 && y0 < 0 && x1 >= ps && y1 >= ps {
                break; // The ring lies wholly outside the map.
            }
            let mut scan = |cx: i64, cy: i64| {
                let b = (cy * ps + cx) as usize;
                for p in &self.trees[self.starts[b] as usize..self.starts[b + 1] as usize] {
                    let (dx, dy) = (p[0] - x_m, p[1] - y_m);
                    best2 = best2.min(dx * dx + dy * dy);
                }
            };
            for cy in y0.max(0)..=y1.min(ps - 1) {
                if cy == y0 || cy == y1 {
                    (x0.max(0)..=x1.min(ps - 1)).for_each(|cx| scan(cx, cy));
                } else {
                    // Inside rows only the two end buckets belong to the ring.
                    if x0 >= 0 {
                        scan(x0, cy);
                    }
                    if x1 < ps {
                        scan(x1, cy);
                    }
                }
            }
        }
        let d = best2.sqrt();
        if d <= max_m { d } else { f64::INFINITY }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    fn brute(trees: &[[f64; 2]], x: f64, y: f64) -> f64 {
        trees
            .iter()
            .map(|p| ((p[0] - x).powi(2) + (p[1] - y).powi(2)).sqrt())
            .fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn nearest_matches_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        // A clumped forest plus a few isolated trees, like a generated map.
        let mut trees: Vec<[f64; 2]> = (0..400)
            .map(|_| {
                [
                    rng.random_range(-200.0..-50.0),
                    rng.random_range(100.0..300.0),
                ]
            })
            .collect();
        trees.push([590.0, -599.0]);
        trees.push([-600.0, 600.0]);
        let index = TreeIndex::new(&trees);
        assert_eq!(index.len(), trees.len());
        for _ in 0..2000 {
            let (x, y) = (
                rng.random_range(-650.0..650.0),
                rng.random_range(-650.0..650.0),
            );
            let want = brute(&trees, x, y);
            assert!(
                (index.nearest_distance_m(x, y) - want).abs() < 1e-9,
                "at ({x}, {y})"
            );
            let capped = index.nearest_within_m(x, y, 75.0);
            if want <= 75.0 {
                assert!((capped - want).abs() < 1e-9);
            } else {
                assert_eq!(capped, f64::INFINITY);
            }
        }
    }

    #[test]
    fn empty_forest_is_infinitely_far() {
        let index = TreeIndex::new(&[]);
        assert!(index.is_empty());
        assert_eq!(index.nearest_distance_m(0.0, 0.0), f64::INFINITY);
    }

    #[test]
    fn trees_grow_only_on_fertile_ground_in_the_band() {
        let t = Terrain::generate(23, 5, 2.0);
        let mask = fertility_mask(&t, 23);
        let trees = place_trees(&t, &mask, 23);
        assert!(
            trees.len() > 1000,
            "a forest, not a few trees: {}",
            trees.len()
        );
        let n = t.samples_per_side();
        for p in &trees {
            let ix = (((p[0] + HALF_MAP_M) / t.cell_m()).round() as usize).min(n - 1);
            let iy = (((p[1] + HALF_MAP_M) / t.cell_m()).round() as usize).min(n - 1);
            assert_eq!(mask[iy * n + ix], Ground::Fertile);
            let h01 = t.sample(ix, iy) / t.max_height_m();
            assert!((TREE_BAND.0..=TREE_BAND.1).contains(&h01));
        }
        let fertile =
            mask.iter().filter(|&&g| g == Ground::Fertile).count() as f64 / mask.len() as f64;
        assert!((0.2..0.95).contains(&fertile), "fertile share {fertile}");
    }
}
