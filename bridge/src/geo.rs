//! The one frame module: the simulator's ENU, MAVLink's NED, the drone's body frame, and
//! WGS84 from a geodetic origin.
//!
//! Conventions, everywhere in the workspace:
//! - earth frame ENU: x east, y north, z up, metres;
//! - MAVLink's local frame NED: x north, y east, z down;
//! - yaw is NED: 0 = north, clockwise (seen from above) positive, radians; so a drone with yaw
//!   `y` faces ENU `(sin y, cos y)` and its right-hand side is `(cos y, -sin y)`;
//! - body frame: forward, right (and down, for MAVLink's FRD; the simulator carries up).
//!
//! Every function is generic over `f32` (the agent) and `f64` (the simulator) and evaluates
//! the same expression in the same order for both, with `libm`'s `sincos`, so a rotation
//! gives the same bits wherever it is done.

use core::ops::{Add, Mul, Neg, Sub};

/// A float the frame functions work in: `f32` or `f64`.
pub trait Real:
    Copy
    + PartialOrd
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Neg<Output = Self>
{
    /// pi.
    const PI: Self;
    /// 2 pi.
    const TAU: Self;
    /// `(sin a, cos a)`, from `libm`.
    fn sin_cos(self) -> (Self, Self);
    /// `atan2(self, x)`, from `libm`.
    fn atan2(self, x: Self) -> Self;
    /// Euclidean remainder (`f64::rem_euclid`).
    fn rem_euclid(self, m: Self) -> Self;
}

macro_rules! real {
    ($t:ident, $pi:expr, $tau:expr, $sincos:path, $atan2:path) => {
        impl Real for $t {
            const PI: $t = $pi;
            const TAU: $t = $tau;
            fn sin_cos(self) -> ($t, $t) {
                $sincos(self)
            }
            fn atan2(self, x: $t) -> $t {
                $atan2(self, x)
            }
            fn rem_euclid(self, m: $t) -> $t {
                $t::rem_euclid(self, m)
            }
        }
    };
}

real!(
    f64,
    std::f64::consts::PI,
    std::f64::consts::TAU,
    libm::sincos,
    libm::atan2
);
real!(
    f32,
    std::f32::consts::PI,
    std::f32::consts::TAU,
    libm::sincosf,
    libm::atan2f
);

/// ENU (east, north, up) to NED (north, east, down).
pub fn enu_to_ned<T: Real>(enu: [T; 3]) -> [T; 3] {
    [enu[1], enu[0], -enu[2]]
}

/// NED (north, east, down) to ENU (east, north, up).
pub fn ned_to_enu<T: Real>(ned: [T; 3]) -> [T; 3] {
    [ned[1], ned[0], -ned[2]]
}

/// The horizontal unit vector a drone with NED yaw `yaw_rad` faces, ENU `(east, north)`.
pub fn heading_enu<T: Real>(yaw_rad: T) -> (T, T) {
    yaw_rad.sin_cos()
}

/// The NED yaw of the horizontal ENU direction `(east, north)`: `atan2(east, north)`.
pub fn yaw_of_enu<T: Real>(east: T, north: T) -> T {
    east.atan2(north)
}

/// A body-frame horizontal vector `(forward, right)` of a drone with NED yaw `yaw_rad`, in
/// ENU `(east, north)`.
pub fn body_to_enu<T: Real>(yaw_rad: T, forward: T, right: T) -> (T, T) {
    let (s, c) = yaw_rad.sin_cos();
    (s * forward + c * right, c * forward - s * right)
}

/// An ENU horizontal vector `(east, north)` in the body frame `(forward, right)` of a drone
/// with NED yaw `yaw_rad`.
pub fn enu_to_body<T: Real>(yaw_rad: T, east: T, north: T) -> (T, T) {
    let (s, c) = yaw_rad.sin_cos();
    (east * s + north * c, east * c - north * s)
}

/// An angle wrapped to (-pi, pi]. Angles already there come back unchanged, to the bit; one
/// turn out is one addition; anything farther is reduced by a Euclidean remainder.
pub fn wrap_pi<T: Real>(a: T) -> T {
    let (pi, tau) = (T::PI, T::TAU);
    if a > pi {
        if a - tau <= pi { a - tau } else { wrap_far(a) }
    } else if a <= -pi {
        if a + tau > -pi { a + tau } else { wrap_far(a) }
    } else {
        a
    }
}

fn wrap_far<T: Real>(a: T) -> T {
    let r = a.rem_euclid(T::TAU);
    if r > T::PI { r - T::TAU } else { r }
}

/// Mean Earth radius, m (spherical approximation: under a millimetre of error over a
/// 1200 m map).
pub const EARTH_RADIUS_M: f64 = 6_371_000.0;

/// Where the local frame's origin (map centre, height 0) sits on the WGS84 globe.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeoOrigin {
    /// Latitude, degrees.
    pub lat_deg: f64,
    /// Longitude, degrees.
    pub lon_deg: f64,
    /// Altitude of local height 0 above mean sea level, m.
    pub alt_m: f64,
}

impl Default for GeoOrigin {
    /// ArduPilot SITL's default location (CMAC, Canberra), so tools that know it feel at home.
    fn default() -> Self {
        GeoOrigin {
            lat_deg: -35.363_261,
            lon_deg: 149.165_230,
            alt_m: 584.0,
        }
    }
}

impl GeoOrigin {
    /// Latitude and longitude (degrees) and altitude AMSL (m) of a local ENU point.
    pub fn to_global(&self, enu_m: [f64; 3]) -> (f64, f64, f64) {
        let lat = self.lat_deg + (enu_m[1] / EARTH_RADIUS_M).to_degrees();
        let lon = self.lon_deg
            + (enu_m[0] / (EARTH_RADIUS_M * libm::cos(self.lat_deg.to_radians()))).to_degrees();
        (lat, lon, self.alt_m + enu_m[2])
    }

    /// The local ENU point of a latitude and longitude (degrees) and an altitude AMSL (m):
    /// the inverse of [`GeoOrigin::to_global`].
    pub fn to_enu(&self, lat_deg: f64, lon_deg: f64, alt_m: f64) -> [f64; 3] {
        let north = (lat_deg - self.lat_deg).to_radians() * EARTH_RADIUS_M;
        let east = (lon_deg - self.lon_deg).to_radians()
            * (EARTH_RADIUS_M * libm::cos(self.lat_deg.to_radians()));
        [east, north, alt_m - self.alt_m]
    }

    /// The local ENU point of MAVLink's integer encoding (1e-7 degrees) and an altitude AMSL
    /// in metres.
    pub fn int_to_enu(&self, lat_e7: i32, lon_e7: i32, alt_m: f64) -> [f64; 3] {
        self.to_enu(f64::from(lat_e7) * 1e-7, f64::from(lon_e7) * 1e-7, alt_m)
    }

    /// MAVLink integer encoding: lat/lon in 1e-7 degrees, altitude in millimetres.
    pub fn to_global_int(&self, enu_m: [f64; 3]) -> (i32, i32, i32) {
        let (lat, lon, alt) = self.to_global(enu_m);
        (
            (lat * 1e7).round() as i32,
            (lon * 1e7).round() as i32,
            (alt * 1e3).round() as i32,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn global_and_local_round_trip() {
        let g = GeoOrigin::default();
        for p in [
            [0.0, 0.0, 0.0],
            [-600.0, 425.5, 31.25],
            [123.4, -987.6, -5.0],
        ] {
            let (lat, lon, alt) = g.to_global(p);
            let back = g.to_enu(lat, lon, alt);
            for k in 0..3 {
                assert!((back[k] - p[k]).abs() < 1e-6, "{p:?} -> {back:?}");
            }
            let (la, lo, _) = g.to_global_int(p);
            let back = g.int_to_enu(la, lo, alt);
            // 1e-7 degrees is about 1.1 cm.
            assert!((back[0] - p[0]).abs() < 0.02 && (back[1] - p[1]).abs() < 0.02);
        }
    }

    #[test]
    fn body_and_earth_frames_for_a_ned_yaw() {
        use std::f64::consts::FRAC_PI_2;
        // Facing east (yaw 90 degrees): forward is east, right is south.
        let (e, n) = body_to_enu(FRAC_PI_2, 1.0, 0.0);
        assert!((e - 1.0).abs() < 1e-12 && n.abs() < 1e-12);
        let (e, n) = body_to_enu(FRAC_PI_2, 0.0, 1.0);
        assert!(e.abs() < 1e-12 && (n + 1.0).abs() < 1e-12);
        // Facing north: identity with (forward, right) = (north, east).
        assert_eq!(body_to_enu(0.0, 2.0, 3.0), (3.0, 2.0));
        assert_eq!(enu_to_body(0.0, 3.0, 2.0), (2.0, 3.0));
        // A round trip, in f32 and in f64.
        let (f, r) = enu_to_body(0.7f32, 3.0, -4.0);
        let (e, n) = body_to_enu(0.7f32, f, r);
        assert!((e - 3.0).abs() < 1e-5 && (n + 4.0).abs() < 1e-5);
        assert_eq!(heading_enu(0.0), (0.0, 1.0));
        assert!((yaw_of_enu(1.0, 0.0) - FRAC_PI_2).abs() < 1e-15);
        assert!((yaw_of_enu(-1.0f32, 0.0) + std::f32::consts::FRAC_PI_2).abs() < 1e-7);
    }

    #[test]
    fn wrap_pi_keeps_angles_in_range_to_the_bit() {
        use std::f64::consts::{PI, TAU};
        for a in [0.0, 1.0, -1.0, PI, -PI + 1e-12, 3.0, -3.0] {
            assert_eq!(
                wrap_pi(a).to_bits(),
                if a == -PI { PI } else { a }.to_bits()
            );
        }
        assert_eq!(wrap_pi(-PI), PI, "(-pi, pi]: -pi wraps to pi");
        assert_eq!(wrap_pi(PI + 0.5), PI + 0.5 - TAU);
        assert_eq!(wrap_pi(-PI - 0.5), -PI - 0.5 + TAU);
        for a in [10.0, -10.0, 100.0, -1e4, 7.0 * TAU + 0.25] {
            let w = wrap_pi(a);
            assert!(w > -PI && w <= PI, "{a} -> {w}");
            assert!(
                ((a - w) / TAU - ((a - w) / TAU).round()).abs() < 1e-9,
                "{a} -> {w}"
            );
        }
        let w = wrap_pi(20.0f32);
        assert!(w > -std::f32::consts::PI && w <= std::f32::consts::PI);
    }

    #[test]
    fn enu_ned_round_trip() {
        let p = [1.5, -2.0, 30.0];
        assert_eq!(enu_to_ned(p), [-2.0, 1.5, -30.0]);
        assert_eq!(ned_to_enu(enu_to_ned(p)), p);
    }

    #[test]
    fn hundred_metres_north_is_about_0_0009_degrees() {
        let o = GeoOrigin::default();
        let (lat, lon, alt) = o.to_global([0.0, 100.0, 10.0]);
        assert!((lat - o.lat_deg - 0.000_899_3).abs() < 1e-6);
        assert_eq!(lon, o.lon_deg);
        assert_eq!(alt, 594.0);
        let (_, lon_e, _) = o.to_global([100.0, 0.0, 0.0]);
        assert!(lon_e > o.lon_deg, "east is larger longitude");
    }
}
