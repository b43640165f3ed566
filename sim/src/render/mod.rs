//! The paper's pictures as RGB rasters and PNG bytes: terrain, forest cover, the optimal
//! reforestation heat map, the height map, the communication network and a seed x difficulty
//! matrix of terrains (DESIGN.md section 7).
//!
//! Everything is drawn by a small software raster ([`Image`]) with anti-aliased lines,
//! circles and discs and a built-in 5 x 7 bitmap font, so no image crate is needed beyond
//! `png` for the encoding. Images are square, north up, and the map fills them: world point
//! `(x, y)` lands at [`map_to_px`], and every map pixel samples the world at its centre.
//!
//! Submodules, primitives apart from the figures:
//! - `raster` — the [`Image`] type: pixel writes, blending, rectangles, anti-aliased lines,
//!   circles and discs, PNG encoding.
//! - `font` — the 5 x 7 bitmap font and [`Image::text`].
//! - `palette` — the named colours, colour mixing and ramps.
//! - `map` — the world <-> pixel projection ([`map_to_px`], [`px_to_map`]), hill shading,
//!   canopy coverage and the terrain and reforestation backgrounds shared by the figures.
//! - `widgets` — title bar, panels, legends, scale bar, colour bars, station and drone
//!   markers.
//! - `figures` — the seven figures: [`terrain`], [`forest`], [`reforestation`],
//!   [`flight_paths`], [`heightmap`], [`network`] (and [`sample_positions`]), [`matrix`].

mod figures;
mod font;
mod map;
mod palette;
mod raster;
mod widgets;

pub use figures::{
    flight_paths, forest, heightmap, matrix, network, reforestation, sample_positions, terrain,
    view_layers,
};
pub use map::{map_to_px, px_to_map};
pub use raster::Image;
