//! Frame conversions: the simulator's ENU, MAVLink's NED, and WGS84 from a geodetic origin.

/// ENU (east, north, up) to NED (north, east, down).
pub fn enu_to_ned(enu: [f64; 3]) -> [f64; 3] {
    [enu[1], enu[0], -enu[2]]
}

/// NED (north, east, down) to ENU (east, north, up).
pub fn ned_to_enu(ned: [f64; 3]) -> [f64; 3] {
    [ned[1], ned[0], -ned[2]]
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
