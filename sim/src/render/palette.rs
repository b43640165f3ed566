//! The pictures' named colours and the colour arithmetic over them: linear mixes, light
//! factors and piecewise-linear ramps (the reforestation heat map, the height map).

/// Sandy bare ground.
pub(super) const SAND: [u8; 3] = [222, 203, 160];
/// Rocky bare ground (steep or high).
pub(super) const ROCK: [u8; 3] = [166, 156, 145];
/// Grass on low fertile ground.
pub(super) const GRASS_LOW: [u8; 3] = [112, 168, 74];
/// Grass on high fertile ground.
pub(super) const GRASS_HIGH: [u8; 3] = [150, 182, 92];
/// Tree canopy on the terrain picture.
pub(super) const CANOPY: [u8; 3] = [30, 86, 42];
/// Bare ground on the plain cover map.
pub(super) const PLAIN_BARE: [u8; 3] = [233, 221, 192];
/// Fertile ground on the plain cover map.
pub(super) const PLAIN_FERTILE: [u8; 3] = [172, 212, 130];
/// Trees on the plain cover map.
pub(super) const PLAIN_TREE: [u8; 3] = [30, 100, 48];
/// Trees drawn over the heat map.
pub(super) const HEAT_TREE: [u8; 3] = [22, 58, 32];
/// Heat map stops from value 0 (bad) to value 1 (good).
pub(super) const HEAT_STOPS: [[u8; 3]; 3] = [[214, 47, 39], [254, 222, 84], [26, 150, 65]];
/// Height map stops from the lowest to the highest point.
pub(super) const HEIGHT_STOPS: [[u8; 3]; 6] = [
    [40, 70, 180],
    [55, 160, 215],
    [95, 190, 110],
    [240, 225, 75],
    [242, 140, 50],
    [196, 36, 38],
];
/// Contour lines.
pub(super) const CONTOUR: [u8; 3] = [35, 28, 28];
/// Network links (the paper's cyan).
pub(super) const LINK: [u8; 3] = [0, 224, 248];
/// Dark halo under the links, for contrast on light ground.
pub(super) const LINK_HALO: [u8; 3] = [10, 40, 70];
/// Radio range circles.
pub(super) const RANGE: [u8; 3] = [30, 50, 120];
/// Drone fill.
pub(super) const DRONE: [u8; 3] = [255, 112, 28];
/// Outlines and dark text.
pub(super) const INK: [u8; 3] = [22, 24, 30];
/// White.
pub(super) const WHITE: [u8; 3] = [255, 255, 255];
/// Centre of the station marker.
pub(super) const STATION_CORE: [u8; 3] = [226, 38, 46];
/// Background of the matrix sheet.
pub(super) const SHEET: [u8; 3] = [244, 243, 238];

/// Colours of the drones' paths (cycled past ten drones).
pub(super) const PATH_COLOURS: [[u8; 3]; 10] = [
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

/// Linear mix of two colours, `t` = 0 gives `a`, 1 gives `b`.
pub(super) fn mix(a: [u8; 3], b: [u8; 3], t: f64) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0);
    let mut out = [0u8; 3];
    for k in 0..3 {
        out[k] = (f64::from(a[k]) + (f64::from(b[k]) - f64::from(a[k])) * t).round() as u8;
    }
    out
}

/// A colour scaled by a light factor, saturating.
pub(super) fn lit(c: [u8; 3], factor: f64) -> [u8; 3] {
    c.map(|v| (f64::from(v) * factor).round().clamp(0.0, 255.0) as u8)
}

/// Piecewise-linear colour ramp through evenly spaced `stops`, `t` in 0..1.
pub(super) fn ramp(stops: &[[u8; 3]], t: f64) -> [u8; 3] {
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
pub(super) fn heat_colour(value: f64) -> [u8; 3] {
    ramp(&HEAT_STOPS, value)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ramps_run_between_their_ends() {
        assert_eq!(heat_colour(0.0), HEAT_STOPS[0]);
        assert_eq!(heat_colour(0.5), HEAT_STOPS[1]);
        assert_eq!(heat_colour(1.0), HEAT_STOPS[2]);
        assert_eq!(ramp(&HEIGHT_STOPS, 0.0), HEIGHT_STOPS[0]);
        assert_eq!(ramp(&HEIGHT_STOPS, 1.0), HEIGHT_STOPS[5]);
        assert_eq!(ramp(&HEIGHT_STOPS, 7.0), HEIGHT_STOPS[5]);
    }
}
