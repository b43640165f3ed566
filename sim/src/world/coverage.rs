//! Explored area: the ground the swarm's cameras have seen, on a fixed grid.
//!
//! The map is cut into square cells of [`COVERAGE_CELL_M`]. A cell counts as explored once
//! its centre has lain inside some drone's camera footprint (the square of ground the
//! downward camera sees, turned with the drone's yaw). The env samples the footprints every
//! [`crate::world::env::COVERAGE_EVERY_STEPS`] decision steps. Off-map ground is never counted.
//! The count only grows within an episode.

use nalgebra::Vector3;

use crate::world::camera::footprint_half_width_m;
use crate::world::terrain::{HALF_MAP_M, MAP_SIZE_M};

/// Side of one coverage cell, m.
pub const COVERAGE_CELL_M: f64 = 10.0;

/// Which cells of the map have been seen.
#[derive(Debug, Clone, PartialEq)]
pub struct Coverage {
    side: usize,
    bits: Vec<u64>,
    seen: u64,
}

impl Default for Coverage {
    fn default() -> Self {
        Coverage::new()
    }
}

impl Coverage {
    /// Nothing seen yet.
    pub fn new() -> Coverage {
        let side = (MAP_SIZE_M / COVERAGE_CELL_M).ceil() as usize;
        Coverage {
            side,
            bits: vec![0; (side * side).div_ceil(64)],
            seen: 0,
        }
    }

    /// Forgets everything seen.
    pub fn clear(&mut self) {
        self.bits.iter_mut().for_each(|b| *b = 0);
        self.seen = 0;
    }

    /// Marks the footprint of a camera at `pos_enu_m`, `agl_m` above the ground, facing
    /// `yaw_rad` (NED yaw: 0 north, clockwise).
    pub fn mark(&mut self, pos_enu_m: &Vector3<f64>, yaw_rad: f64, agl_m: f64) {
        if !(pos_enu_m.x.is_finite() && pos_enu_m.y.is_finite() && agl_m.is_finite()) {
            return;
        }
        let half = footprint_half_width_m(agl_m);
        // The turned square lies inside a circle of radius half * sqrt(2).
        let reach = half * std::f64::consts::SQRT_2;
        let cell = |v: f64| ((v + HALF_MAP_M) / COVERAGE_CELL_M).floor();
        let last = (self.side - 1) as f64;
        let (y0, y1) = (
            cell(pos_enu_m.y - reach).clamp(0.0, last) as usize,
            cell(pos_enu_m.y + reach).clamp(0.0, last) as usize,
        );
        let (sin_y, cos_y) = libm::sincos(yaw_rad);
        for iy in y0..=y1 {
            let cy = -HALF_MAP_M + (iy as f64 + 0.5) * COVERAGE_CELL_M - pos_enu_m.y;
            // In the camera frame a cell centre offset (cx, cy) is forward = cx sin + cy cos
            // and right = cx cos - cy sin (NED yaw); both must lie within +-half. Along this
            // row each is linear in cx, so the row's covered stretch is one interval.
            let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
            for (slope, offset) in [(sin_y, cy * cos_y), (cos_y, -cy * sin_y)] {
                if slope.abs() < 1e-12 {
                    if offset.abs() > half {
                        lo = f64::INFINITY;
                    }
                    continue;
                }
                let (a, b) = ((-half - offset) / slope, (half - offset) / slope);
                lo = lo.max(a.min(b));
                hi = hi.min(a.max(b));
            }
            if lo > hi {
                continue;
            }
            // Columns whose centre lies in [lo, hi] (relative to the drone).
            let col = |x: f64| (x + pos_enu_m.x + HALF_MAP_M) / COVERAGE_CELL_M - 0.5;
            let first = col(lo).ceil().max(0.0);
            let end = col(hi).floor().min(last);
            if first > end {
                continue;
            }
            let row = iy * self.side;
            self.set_range(row + first as usize, row + end as usize);
        }
    }

    /// Sets bits `a..=b`, counting the ones that were clear.
    fn set_range(&mut self, a: usize, b: usize) {
        let mut k = a;
        while k <= b {
            let (word, bit) = (k / 64, k % 64);
            let span = (64 - bit).min(b - k + 1);
            let mask = if span == 64 {
                u64::MAX
            } else {
                ((1u64 << span) - 1) << bit
            };
            let new = mask & !self.bits[word];
            self.bits[word] |= mask;
            self.seen += u64::from(new.count_ones());
            k += span;
        }
    }

    /// Cells seen.
    pub fn cells(&self) -> u64 {
        self.seen
    }

    /// Area seen, m^2.
    pub fn area_m2(&self) -> f64 {
        self.seen as f64 * COVERAGE_CELL_M * COVERAGE_CELL_M
    }

    /// Share of the map seen, 0..1.
    pub fn fraction(&self) -> f64 {
        self.seen as f64 / (self.side * self.side) as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_footprint_covers_its_square_and_counts_once() {
        let mut c = Coverage::new();
        // At 20 m a 120 degree camera sees a square of 2 * 20 * tan(60) = 69.3 m.
        // Off the grid's lines, so the 10 m cells cut it as they would anywhere.
        let p = Vector3::new(3.3, -7.1, 20.0);
        c.mark(&p, 0.3, 20.0);
        let side_m = 2.0 * footprint_half_width_m(20.0);
        let expected = side_m * side_m;
        let got = c.area_m2();
        assert!(
            (got - expected).abs() / expected < 0.15,
            "{got} m^2 seen, expected about {expected}"
        );
        let before = c.cells();
        c.mark(&p, 0.3, 20.0);
        assert_eq!(c.cells(), before, "the same ground is not counted twice");
        c.clear();
        assert_eq!(c.cells(), 0);
    }

    /// Every cell whose centre lies in the turned square, tested one by one.
    fn brute_force(p: &Vector3<f64>, yaw: f64, agl: f64) -> u64 {
        let half = footprint_half_width_m(agl);
        let side = (MAP_SIZE_M / COVERAGE_CELL_M).ceil() as usize;
        let (s, c) = libm::sincos(yaw);
        let mut n = 0;
        for iy in 0..side {
            for ix in 0..side {
                let cx = -HALF_MAP_M + (ix as f64 + 0.5) * COVERAGE_CELL_M - p.x;
                let cy = -HALF_MAP_M + (iy as f64 + 0.5) * COVERAGE_CELL_M - p.y;
                if (cx * s + cy * c).abs() <= half && (cx * c - cy * s).abs() <= half {
                    n += 1;
                }
            }
        }
        n
    }

    #[test]
    fn the_row_intervals_match_a_cell_by_cell_test() {
        let mut rng = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            (rng >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..200 {
            let p = Vector3::new((next() - 0.5) * 1400.0, (next() - 0.5) * 1400.0, 0.0);
            let yaw = (next() - 0.5) * 7.0;
            let agl = next() * 60.0;
            let mut c = Coverage::new();
            c.mark(&p, yaw, agl);
            assert_eq!(
                c.cells(),
                brute_force(&p, yaw, agl),
                "at {p:?}, yaw {yaw}, {agl} m"
            );
        }
        // Exactly square to the grid, where a slope is zero.
        for yaw in [0.0, std::f64::consts::FRAC_PI_2, std::f64::consts::PI] {
            let p = Vector3::new(12.5, -40.0, 0.0);
            let mut c = Coverage::new();
            c.mark(&p, yaw, 25.0);
            assert_eq!(c.cells(), brute_force(&p, yaw, 25.0), "yaw {yaw}");
        }
    }

    #[test]
    fn a_turned_footprint_is_as_large_and_the_map_edge_clips_it() {
        let mut a = Coverage::new();
        let mut b = Coverage::new();
        let p = Vector3::new(101.7, -53.2, 30.0);
        a.mark(&p, 0.1, 30.0);
        b.mark(&p, 0.1 + std::f64::consts::FRAC_PI_4, 30.0);
        let (na, nb) = (a.cells() as f64, b.cells() as f64);
        assert!((na - nb).abs() / na < 0.15, "{na} vs {nb} cells");
        let mut edge = Coverage::new();
        edge.mark(&Vector3::new(HALF_MAP_M, HALF_MAP_M, 30.0), 0.0, 30.0);
        let quarter = edge.cells() as f64;
        assert!(
            (quarter - na / 4.0).abs() / (na / 4.0) < 0.25,
            "{quarter} vs {na} / 4"
        );
        let mut off = Coverage::new();
        off.mark(&Vector3::new(f64::NAN, 0.0, 0.0), 0.0, 10.0);
        assert_eq!(off.cells(), 0);
        assert!(a.fraction() > 0.0 && a.fraction() < 0.01);
    }
}
