//! The seven figures, each a function of the world (or of the seeds and difficulties, for
//! the matrix) and the picture size: [`terrain`], [`forest`], [`reforestation`],
//! [`flight_paths`], [`heightmap`], [`network`] (with its [`sample_positions`]) and
//! [`matrix`]. Each paints a background from [`super::map`] and annotates it with
//! [`super::widgets`].

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::world::World;
use crate::world::config::WorldConfig;
use crate::world::forest::Ground;
use crate::world::radio;
use crate::world::terrain::HALF_MAP_M;

use super::map::{
    canopy_coverage, map_to_px, pixel_centre_m, px_per_m, reforestation_base, relief, shade_step,
    terrain_base,
};
use super::palette::{
    CANOPY, CONTOUR, GRASS_LOW, HEIGHT_STOPS, INK, LINK, LINK_HALO, PATH_COLOURS, PLAIN_BARE,
    PLAIN_FERTILE, PLAIN_TREE, RANGE, SAND, SHEET, WHITE, lit, ramp,
};
use super::raster::Image;
use super::widgets::{
    Swatch, cover_legend, draw_drone, draw_station, draw_station_marker, drone_radius, heat_legend,
    height_legend, legend, link_width, range_width, scale_bar, text_scale, title_bar, world_titles,
};

/// Sample swarms scatter within this distance of the station, metres.
const SAMPLE_SPREAD_M: f64 = 450.0;
/// Sample drones fly this high above the ground, metres.
const SAMPLE_AGL_M: f64 = 30.0;
/// Contour interval of the height map, metres.
const CONTOUR_STEP_M: f64 = 10.0;
/// Every this many minor contours one is drawn bolder.
const MAJOR_CONTOUR_EVERY: i64 = 5;

/// Shaded relief (hill shading from the north-west) coloured by cover: bare ground sand,
/// turning to rock where steep or high; fertile ground grass green; trees as dark-green
/// canopy dots; the station marked; a cover legend and a 200 m scale bar.
pub fn terrain(world: &World, px: usize) -> Image {
    let px = px.max(1);
    let scale = text_scale(px);
    let mut img = terrain_base(world, px);
    draw_station(&mut img, world, px, true);
    legend(&mut img, &cover_legend(SAND, GRASS_LOW, CANOPY), scale);
    finished(
        img,
        px,
        scale,
        &world_titles(world, "TERRAIN", "TERRAIN", ""),
    )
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
    let trees = format!("{} TREES", world.trees.len());
    finished(
        img,
        px,
        scale,
        &world_titles(world, "FOREST COVER", "FOREST", &trees),
    )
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
    finished(
        img,
        px,
        scale,
        &world_titles(world, "REFORESTATION VALUE", "REFOREST", ""),
    )
}

/// Flight paths over the reforestation map: each drone's track (`paths[i]`, ENU m) in its
/// own colour, every seed released as a white dot ringed dark (bigger for a drop worth
/// more), the station; a legend and the counts in the title.
pub fn flight_paths(
    world: &World,
    paths: &[Vec<Vector3<f64>>],
    drops: &[crate::world::env::DropRecord],
    px: usize,
) -> Image {
    let px = px.max(1);
    let scale = text_scale(px);
    let mut img = reforestation_base(world, px);
    // Fade the heat map so the tracks stand out.
    img.fade(0.45);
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
    let counts = format!("{} DRONES  {} DROPS", paths.len(), drops.len());
    let titles = vec![
        format!(
            "FLIGHT PATHS  {counts}  SEED {}  DIFFICULTY {}",
            world.seed, world.difficulty
        ),
        format!("FLIGHT PATHS  {counts}"),
        "FLIGHT PATHS".to_string(),
    ];
    finished(img, px, scale, &titles)
}

/// Height heat map (blue low to red high, spanning this world's relief), lightly
/// hill-shaded, with contour lines every 10 m (every 50 m bolder); the station marked; a
/// colour bar labelled in metres.
pub fn heightmap(world: &World, px: usize) -> Image {
    let px = px.max(1);
    let scale = text_scale(px);
    let top = world.terrain.max_height_m().max(1e-9);
    let mut img = height_layer(world, px);
    draw_station(&mut img, world, px, true);
    height_legend(&mut img, top, scale);
    let contours = format!("CONTOURS {} M", CONTOUR_STEP_M as i64);
    finished(
        img,
        px,
        scale,
        &world_titles(world, "HEIGHT MAP", "HEIGHT", &contours),
    )
}

/// The map layers of a live view, bare (no station, legend or title), `px` square, north up,
/// the whole map: hill-shaded terrain with the forest, the reforestation heat map, the height
/// map with contours.
pub fn view_layers(world: &World, px: usize) -> [Image; 3] {
    let px = px.max(1);
    [
        terrain_base(world, px),
        reforestation_base(world, px),
        height_layer(world, px),
    ]
}

/// The height map's picture without its annotations.
fn height_layer(world: &World, px: usize) -> Image {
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
    img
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
    img.fade(0.55);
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
    let swarm = format!("{} DRONES  {} LINKS", positions.len(), links.len());
    let mut titles = vec![format!(
        "NETWORK  {swarm}  SEED {}  DIFFICULTY {}",
        world.seed, world.difficulty
    )];
    titles.push(format!("NETWORK  {swarm}"));
    titles.push(format!("NETWORK  {} DRONES", positions.len()));
    titles.push("NETWORK".to_string());
    finished(img, px, scale, &titles)
}

/// What every map figure ends with: the 200 m scale bar and the title (the longest of
/// `titles` that fits).
fn finished(mut img: Image, px: usize, scale: usize, titles: &[String]) -> Image {
    scale_bar(&mut img, px, scale);
    title_bar(&mut img, titles, scale);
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
    let world = World::generate(&WorldConfig::new(seed, difficulty, 4.0));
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
    use crate::render::palette::{DRONE, STATION_CORE};

    fn world(seed: u64, difficulty: u8) -> World {
        World::generate(&WorldConfig::new(seed, difficulty, 4.0))
    }

    fn is_linkish(c: [u8; 3]) -> bool {
        c[0] < 80 && c[1] > 150 && c[2] > 180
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
