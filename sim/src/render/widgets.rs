//! The annotations drawn over the map pictures: the title bar, translucent panels, legends
//! with their swatches, the scale bar, the heat map's and height map's colour bars, and the
//! station and drone markers, each sized for the picture's width.

use crate::world::World;
use crate::world::reward::{VALUE_FAR_M, VALUE_NEAR_M};

use super::map::{map_to_px, px_per_m};
use super::palette::{
    DRONE, HEAT_STOPS, HEAT_TREE, HEIGHT_STOPS, INK, LINK, LINK_HALO, RANGE, STATION_CORE, WHITE,
    heat_colour, ramp,
};
use super::raster::Image;

/// Length of the scale bar, metres.
const SCALE_BAR_M: f64 = 200.0;

/// Text scale for a `px`-wide picture: 1 up to 799 pixels, 2 from 800, and so on.
pub(super) fn text_scale(px: usize) -> usize {
    (px / 400).max(1)
}

/// Padding around overlay text, pixels.
pub(super) fn pad(scale: usize) -> i64 {
    2 * scale as i64 + 1
}

/// A dark translucent band across the top with a title in white: the first of `candidates`
/// (longest first) that fits the width, else the last one, clipped.
pub(super) fn title_bar(img: &mut Image, candidates: &[String], scale: usize) {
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
pub(super) fn world_titles(world: &World, name: &str, short: &str, extra: &str) -> Vec<String> {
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
pub(super) fn panel(img: &mut Image, x: i64, y: i64, w: i64, h: i64) {
    img.fill_rect(x, y, w, h, WHITE, 0.84);
    img.fill_rect(x, y, w, 1, INK, 0.5);
    img.fill_rect(x, y + h - 1, w, 1, INK, 0.5);
    img.fill_rect(x, y, 1, h, INK, 0.5);
    img.fill_rect(x + w - 1, y, 1, h, INK, 0.5);
}

/// How a legend row shows its key.
#[derive(Debug, Clone, Copy)]
pub(super) enum Swatch {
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
pub(super) fn legend(img: &mut Image, rows: &[(Swatch, &str)], scale: usize) {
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
pub(super) fn scale_bar(img: &mut Image, px: usize, scale: usize) {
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
pub(super) fn station_radius(px: usize) -> f64 {
    (px as f64 / 100.0).max(3.5)
}

/// The station marker: dark outline, white ring, red core.
pub(super) fn draw_station_marker(img: &mut Image, centre: (f64, f64), r: f64) {
    img.disc(centre, r + 1.2, INK, 1.0);
    img.disc(centre, r, WHITE, 1.0);
    img.disc(centre, r * 0.5, STATION_CORE, 1.0);
}

/// Marks the station, labelled on pictures large enough for it.
pub(super) fn draw_station(img: &mut Image, world: &World, px: usize, label: bool) {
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
pub(super) fn link_width(px: usize) -> f64 {
    (px as f64 / 300.0).max(2.0)
}

/// Width of a range circle on a `px`-wide picture.
pub(super) fn range_width(px: usize) -> f64 {
    (px as f64 / 800.0).max(1.0)
}

/// Radius of a drone dot on a `px`-wide picture.
pub(super) fn drone_radius(px: usize) -> f64 {
    (px as f64 / 150.0).max(2.5)
}

/// A drone dot with a dark outline.
pub(super) fn draw_drone(img: &mut Image, centre: (f64, f64), r: f64) {
    img.disc(centre, r + 1.2, INK, 1.0);
    img.disc(centre, r, DRONE, 1.0);
}

/// Legend rows shared by the cover pictures.
pub(super) fn cover_legend(
    bare: [u8; 3],
    fertile: [u8; 3],
    tree: [u8; 3],
) -> [(Swatch, &'static str); 4] {
    [
        (Swatch::Fill(bare), "BARE"),
        (Swatch::Fill(fertile), "FERTILE"),
        (Swatch::Fill(tree), "FOREST"),
        (Swatch::Station, "STATION"),
    ]
}

/// The heat map's colour bar, bottom left: value 1 at 2.5 m (GOOD) to 0 at 75 m (BAD).
pub(super) fn heat_legend(img: &mut Image, scale: usize) {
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

/// The height map's vertical colour bar on the right, labelled in metres.
pub(super) fn height_legend(img: &mut Image, top_m: f64, scale: usize) {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::config::WorldConfig;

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
        let w = World::generate(&WorldConfig::new(1234567, 10, 4.0));
        let t = world_titles(&w, "REFORESTATION VALUE", "REFOREST", "X");
        assert_eq!(t[0], "REFORESTATION VALUE  SEED 1234567  DIFFICULTY 10  X");
        assert_eq!(t.last().map(String::as_str), Some("REFOREST"));
    }
}
