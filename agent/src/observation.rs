//! The observation layouts `paper-v1` and `paper-v2`: one function from what the agent
//! actually receives.
//!
//! `paper-v1` (the paper's, and ML-Agents exports'):
//!
//! | index | feature | source | normalisation |
//! |---|---|---|---|
//! | 0 | height above ground | `Telemetry::agl_m` | / 100 m |
//! | 1..3 | position east, north, up | LOCAL_POSITION_NED + GPS_GLOBAL_ORIGIN, in the area's frame | / 600 m |
//! | 4..6 | heading unit vector east, north, up | ATTITUDE yaw | as is |
//! | 7..9 | vector drone -> station east, north, up | HOME_POSITION - position | / 600 m |
//! | 10 | holding a seed | NAMED_VALUE_INT `SEED` | 0 or 1 |
//! | 11 | battery | BATTERY_STATUS | 0..1 |
//! | 12..14 | mean of the neighbours' memory locations (east, north, up) | radio inbox | / 600 m, zeros when empty |
//!
//! Positions are in the operating area's frame (ENU from the area's centre, the map frame of
//! the simulator): the vehicle reports them from its EKF origin (where it powered up), and
//! the agent adds where that origin lies in the area (GPS_GLOBAL_ORIGIN against the area's
//! centre, which the agent is configured with, as a real deployment would be).
//!
//! Two frames are stacked oldest first (`[t-1 | t]`), the older zero-filled after a reset: 30
//! values. The camera is the 16 x 16 frame as received, `byte / 255`, row 0 = image top.
//! Training, evaluation and SITL all call [`ObservationBuilder::build`] on a
//! [`Telemetry`] snapshot, so a policy sees the same bits wherever it runs.
//!
//! `paper-v2` (our own models; [`v2`]): the mean of the inbox hides who sent what, so each
//! of up to [`v2::MESSAGES`] neighbour memories is kept apart, relative to the drone in its
//! body frame: per frame the first 12 features of `paper-v1` (everything but the inbox
//! mean), then per message slot `[present, forward, right, up]` (0 or 1, then the memory
//! location minus the drone's position, / 600 m; zeros when the slot is empty), the messages
//! nearest first. Two frames stacked oldest first: 48 values. A policy's layout is read from
//! its vector input's width ([`Layout::of_vector_len`]).

use reforest_bridge::Telemetry;
use reforest_bridge::geo::{GeoOrigin, ned_to_enu};
use reforest_bridge::image::{IMAGE_BYTES, dequantize};
use thiserror::Error;

/// Name of the default layout, as model cards and `reforest model inspect` print it.
pub const LAYOUT: &str = "paper-v1";

/// The observation layouts a policy can read, told apart by its vector input's width.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Layout {
    /// The paper's: 15 features a frame, the inbox as one mean location.
    #[default]
    PaperV1,
    /// Each neighbour message kept apart, in the body frame: 24 features a frame.
    PaperV2,
}

impl Layout {
    /// Every layout.
    pub const ALL: [Layout; 2] = [Layout::PaperV1, Layout::PaperV2];

    /// Its name, as model cards and `reforest model inspect` print it.
    pub fn name(self) -> &'static str {
        match self {
            Layout::PaperV1 => LAYOUT,
            Layout::PaperV2 => v2::LAYOUT,
        }
    }

    /// The layout called `name`.
    pub fn parse(name: &str) -> Option<Layout> {
        Layout::ALL.into_iter().find(|l| l.name() == name)
    }

    /// Length of its vector observation.
    pub fn vector_len(self) -> usize {
        match self {
            Layout::PaperV1 => VECTOR_LEN,
            Layout::PaperV2 => v2::VECTOR_LEN,
        }
    }

    /// The layout whose vector is `len` long.
    pub fn of_vector_len(len: usize) -> Option<Layout> {
        Layout::ALL.into_iter().find(|l| l.vector_len() == len)
    }
}

impl std::fmt::Display for Layout {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The `paper-v2` layout's sizes and indices.
pub mod v2 {
    use super::STACK;

    /// Its name.
    pub const LAYOUT: &str = "paper-v2";
    /// A frame's own features: `paper-v1`'s frame up to and including the battery
    /// (indices as [`super::feature`]).
    pub const OWN_FEATURES: usize = super::feature::BATTERY + 1;
    /// Neighbour message slots a frame: the radio's neighbours.
    pub const MESSAGES: usize = reforest_bridge::medium::NEIGHBOURS;
    /// Features of one message slot.
    pub const MESSAGE_FEATURES: usize = 4;
    /// Features of one frame.
    pub const FRAME_FEATURES: usize = OWN_FEATURES + MESSAGES * MESSAGE_FEATURES;
    /// Length of the vector observation.
    pub const VECTOR_LEN: usize = FRAME_FEATURES * STACK;
    /// Where the current frame starts.
    pub const CURRENT_FRAME: usize = VECTOR_LEN - FRAME_FEATURES;
    /// Where message slot `j` starts within a frame.
    pub const fn message(j: usize) -> usize {
        OWN_FEATURES + j * MESSAGE_FEATURES
    }
    /// Within a message slot: 1 when a message is there, else 0 (and the slot is zeros).
    pub const PRESENT: usize = 0;
    /// Within a message slot: the memory location ahead of the drone, / 600 m.
    pub const FORWARD: usize = 1;
    /// Within a message slot: to the drone's right, / 600 m.
    pub const RIGHT: usize = 2;
    /// Within a message slot: above the drone, / 600 m.
    pub const UP: usize = 3;
    /// Names of a message slot's features, in order.
    pub const MESSAGE_NAMES: [&str; MESSAGE_FEATURES] = ["present", "forward", "right", "up"];
}

/// A frame's `paper-v2` message block: every slot's `[present, forward, right, up]`.
pub type Messages = [f32; v2::MESSAGES * v2::MESSAGE_FEATURES];
/// Features of one frame.
pub const FRAME_FEATURES: usize = 15;
/// Stacked frames.
pub const STACK: usize = 2;
/// Length of the vector observation (`obs_1`).
pub const VECTOR_LEN: usize = FRAME_FEATURES * STACK;
/// Where the current (newest) frame starts in the stacked vector: frames are oldest first, so
/// feature `i` of now is `vector[CURRENT_FRAME + i]` and of the step before `vector[i]`.
pub const CURRENT_FRAME: usize = VECTOR_LEN - FRAME_FEATURES;
const _: () = assert!(STACK == 2, "the builder keeps one previous frame");
/// Height normalisation, m.
pub const HEIGHT_SCALE_M: f32 = 100.0;
/// Position normalisation, m: half the map.
pub const POSITION_SCALE_M: f32 = 600.0;

/// Index of each feature within one frame (the table above). Everything that reads or writes
/// a frame goes through these names, the Python trainer included (it gets [`feature::ALL`]
/// from the binding), so the layout is typed once.
pub mod feature {
    use super::FRAME_FEATURES;

    /// Height above ground, / [`super::HEIGHT_SCALE_M`].
    pub const AGL: usize = 0;
    /// Position east, / [`super::POSITION_SCALE_M`].
    pub const POSITION_EAST: usize = 1;
    /// Position north, / [`super::POSITION_SCALE_M`].
    pub const POSITION_NORTH: usize = 2;
    /// Position up, / [`super::POSITION_SCALE_M`].
    pub const POSITION_UP: usize = 3;
    /// Heading unit vector, east component (sin yaw).
    pub const HEADING_EAST: usize = 4;
    /// Heading unit vector, north component (cos yaw).
    pub const HEADING_NORTH: usize = 5;
    /// Heading unit vector, up component (always 0: the heading is level).
    pub const HEADING_UP: usize = 6;
    /// Vector drone -> station, east, / [`super::POSITION_SCALE_M`].
    pub const STATION_EAST: usize = 7;
    /// Vector drone -> station, north, / [`super::POSITION_SCALE_M`].
    pub const STATION_NORTH: usize = 8;
    /// Vector drone -> station, up, / [`super::POSITION_SCALE_M`].
    pub const STATION_UP: usize = 9;
    /// Holding a seed: 0 or 1.
    pub const HAS_SEED: usize = 10;
    /// Battery, 0..1.
    pub const BATTERY: usize = 11;
    /// Mean of the neighbours' memory locations, east, / [`super::POSITION_SCALE_M`].
    pub const INBOX_EAST: usize = 12;
    /// Mean of the neighbours' memory locations, north, / [`super::POSITION_SCALE_M`].
    pub const INBOX_NORTH: usize = 13;
    /// Mean of the neighbours' memory locations, up, / [`super::POSITION_SCALE_M`].
    pub const INBOX_UP: usize = 14;

    /// The three-vectors, east, north, up.
    pub const POSITION: [usize; 3] = [POSITION_EAST, POSITION_NORTH, POSITION_UP];
    /// See [`POSITION`].
    pub const HEADING: [usize; 3] = [HEADING_EAST, HEADING_NORTH, HEADING_UP];
    /// See [`POSITION`].
    pub const STATION: [usize; 3] = [STATION_EAST, STATION_NORTH, STATION_UP];
    /// See [`POSITION`].
    pub const INBOX: [usize; 3] = [INBOX_EAST, INBOX_NORTH, INBOX_UP];

    /// Every feature by name, in index order: what the Python binding exports as
    /// `OBSERVATION_FEATURES`.
    pub const ALL: [(&str, usize); FRAME_FEATURES] = [
        ("agl", AGL),
        ("position_east", POSITION_EAST),
        ("position_north", POSITION_NORTH),
        ("position_up", POSITION_UP),
        ("heading_east", HEADING_EAST),
        ("heading_north", HEADING_NORTH),
        ("heading_up", HEADING_UP),
        ("station_east", STATION_EAST),
        ("station_north", STATION_NORTH),
        ("station_up", STATION_UP),
        ("has_seed", HAS_SEED),
        ("battery", BATTERY),
        ("inbox_east", INBOX_EAST),
        ("inbox_north", INBOX_NORTH),
        ("inbox_up", INBOX_UP),
    ];
}

/// One observation: the stacked vector and the camera, and the message blocks `paper-v2`
/// reads in place of the inbox mean.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// `obs_1` of `paper-v1`: two stacked frames of 15 features, oldest first.
    pub vector: [f32; VECTOR_LEN],
    /// `obs_0`: the camera, row-major, 0..1.
    pub camera: [f32; IMAGE_BYTES],
    /// The two frames' `paper-v2` message blocks, oldest first (zeros after a reset).
    pub messages: [Messages; STACK],
}

impl Default for Observation {
    /// All zeros: what a freshly reset stack holds, and the test input of `model inspect`.
    fn default() -> Self {
        Observation {
            vector: [0.0; VECTOR_LEN],
            camera: [0.0; IMAGE_BYTES],
            messages: [[0.0; v2::MESSAGES * v2::MESSAGE_FEATURES]; STACK],
        }
    }
}

impl Observation {
    /// The vector observation in `layout`, appended to `out` (`layout.vector_len()` values).
    pub fn extend_vector(&self, layout: Layout, out: &mut Vec<f32>) {
        let start = out.len();
        out.resize(start + layout.vector_len(), 0.0);
        self.write_vector(layout, &mut out[start..]);
    }

    /// The vector observation in `layout`, written to `out`.
    ///
    /// # Panics
    /// If `out` is not `layout.vector_len()` long.
    pub fn write_vector(&self, layout: Layout, out: &mut [f32]) {
        assert_eq!(out.len(), layout.vector_len(), "a {layout} vector");
        match layout {
            Layout::PaperV1 => out.copy_from_slice(&self.vector),
            Layout::PaperV2 => {
                let frames = self.vector.chunks_exact(FRAME_FEATURES).zip(&self.messages);
                for (dst, (frame, messages)) in out.chunks_exact_mut(v2::FRAME_FEATURES).zip(frames)
                {
                    dst[..v2::OWN_FEATURES].copy_from_slice(&frame[..v2::OWN_FEATURES]);
                    dst[v2::OWN_FEATURES..].copy_from_slice(messages);
                }
            }
        }
    }

    /// The observation a `layout` vector describes, as far as it can: a `paper-v2` vector
    /// gives every `paper-v1` feature but the inbox mean (zeros), and the message blocks.
    /// For the scripted pilot, which reads neither.
    ///
    /// # Panics
    /// If `vector` is not `layout.vector_len()` long or `camera` not 256.
    pub fn from_vector(layout: Layout, vector: &[f32], camera: &[f32]) -> Observation {
        assert_eq!(vector.len(), layout.vector_len(), "a {layout} vector");
        let mut o = Observation::default();
        o.camera.copy_from_slice(camera);
        match layout {
            Layout::PaperV1 => o.vector.copy_from_slice(vector),
            Layout::PaperV2 => {
                let frames = o
                    .vector
                    .chunks_exact_mut(FRAME_FEATURES)
                    .zip(&mut o.messages);
                for (src, (frame, messages)) in vector.chunks_exact(v2::FRAME_FEATURES).zip(frames)
                {
                    frame[..v2::OWN_FEATURES].copy_from_slice(&src[..v2::OWN_FEATURES]);
                    messages.copy_from_slice(&src[v2::OWN_FEATURES..]);
                }
            }
        }
        o
    }

    /// The vector observation in `layout`, as a new vector.
    pub fn vector_in(&self, layout: Layout) -> Vec<f32> {
        let mut v = Vec::with_capacity(layout.vector_len());
        self.extend_vector(layout, &mut v);
        v
    }
}

/// What is still missing before an observation can be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum NotReady {
    /// No LOCAL_POSITION_NED yet.
    #[error("no position yet (LOCAL_POSITION_NED)")]
    Position,
    /// No ATTITUDE yet.
    #[error("no heading yet (ATTITUDE)")]
    Heading,
    /// No HOME_POSITION yet.
    #[error("no home position yet (HOME_POSITION)")]
    Home,
    /// No EKF origin yet: local positions cannot be placed in the area.
    #[error("no EKF origin yet (GPS_GLOBAL_ORIGIN)")]
    Origin,
    /// No height above ground yet.
    #[error("no height above ground yet (TERRAIN_REPORT or DISTANCE_SENSOR)")]
    Height,
    /// No battery state yet.
    #[error("no battery state yet (BATTERY_STATUS)")]
    Battery,
    /// No camera frame yet.
    #[error("no camera frame yet (component 100)")]
    Camera,
}

/// A reported local NED position (f32, m) in the area's ENU frame, in f64, given where the
/// EKF origin lies in the area (`origin_enu_m`).
pub fn area_enu_of(ned: [f32; 3], origin_enu_m: [f64; 3]) -> [f64; 3] {
    let e = ned_to_enu(ned.map(f64::from));
    [
        e[0] + origin_enu_m[0],
        e[1] + origin_enu_m[1],
        e[2] + origin_enu_m[2],
    ]
}

/// The vehicle's position in the area's ENU frame (`area`: its centre), m.
pub fn position_in_area(t: &Telemetry, area: &GeoOrigin) -> Result<[f64; 3], NotReady> {
    let ned = t.pos_ned_m.ok_or(NotReady::Position)?;
    let origin = t.ekf_origin_in(area).ok_or(NotReady::Origin)?;
    Ok(area_enu_of(ned, origin))
}

/// The current frame's 15 features from a telemetry snapshot and the inbox locations (ENU
/// in the area whose centre is `area`, m). `has_seed` falls back to `seed_fallback` when the
/// vehicle does not report it.
pub fn frame_features(
    t: &Telemetry,
    area: &GeoOrigin,
    inbox_enu_m: &[[f32; 3]],
    seed_fallback: bool,
) -> Result<[f32; FRAME_FEATURES], NotReady> {
    let ned = t.pos_ned_m.ok_or(NotReady::Position)?;
    let origin = t.ekf_origin_in(area).ok_or(NotReady::Origin)?;
    let yaw = t.yaw_rad.ok_or(NotReady::Heading)?;
    let home_ned = t.home_ned_m.ok_or(NotReady::Home)?;
    let agl = t.agl_m.ok_or(NotReady::Height)?;
    let battery = t.battery_frac.ok_or(NotReady::Battery)?;
    let (pos, home) = (area_enu_of(ned, origin), area_enu_of(home_ned, origin));
    let (s, c) = reforest_bridge::geo::heading_enu(yaw);
    let p = POSITION_SCALE_M;
    let mut f = [0.0f32; FRAME_FEATURES];
    f[feature::AGL] = agl / HEIGHT_SCALE_M;
    for k in 0..3 {
        f[feature::POSITION[k]] = pos[k] as f32 / p;
        f[feature::STATION[k]] = (home[k] - pos[k]) as f32 / p;
    }
    f[feature::HEADING_EAST] = s;
    f[feature::HEADING_NORTH] = c;
    f[feature::HEADING_UP] = 0.0;
    f[feature::HAS_SEED] = if t.has_seed.unwrap_or(seed_fallback) {
        1.0
    } else {
        0.0
    };
    f[feature::BATTERY] = battery;
    if !inbox_enu_m.is_empty() {
        let n = inbox_enu_m.len() as f32;
        for k in 0..3 {
            f[feature::INBOX[k]] = inbox_enu_m.iter().map(|m| m[k]).sum::<f32>() / n / p;
        }
    }
    Ok(f)
}

/// The current frame's `paper-v2` message block from a telemetry snapshot and the inbox
/// locations (ENU in the area whose centre is `area`, m): each location relative to the
/// drone, in its body frame (forward, right, up), / 600 m, with a presence flag, nearest
/// first (ties in inbox order); at most [`v2::MESSAGES`], the rest zeros.
pub fn message_features(
    t: &Telemetry,
    area: &GeoOrigin,
    inbox_enu_m: &[[f32; 3]],
) -> Result<Messages, NotReady> {
    let pos = position_in_area(t, area)?;
    let yaw = t.yaw_rad.ok_or(NotReady::Heading)?;
    let mut rel: Vec<[f64; 3]> = inbox_enu_m
        .iter()
        .map(|m| {
            let d = [
                f64::from(m[0]) - pos[0],
                f64::from(m[1]) - pos[1],
                f64::from(m[2]) - pos[2],
            ];
            let (forward, right) = reforest_bridge::geo::enu_to_body(f64::from(yaw), d[0], d[1]);
            [forward, right, d[2]]
        })
        .filter(|r| r.iter().all(|v| v.is_finite()))
        .collect();
    let norm2 = |r: &[f64; 3]| r[0] * r[0] + r[1] * r[1] + r[2] * r[2];
    rel.sort_by(|a, b| norm2(a).total_cmp(&norm2(b)));
    let mut out = [0.0f32; v2::MESSAGES * v2::MESSAGE_FEATURES];
    let p = f64::from(POSITION_SCALE_M);
    for (slot, r) in out.chunks_exact_mut(v2::MESSAGE_FEATURES).zip(&rel) {
        slot[v2::PRESENT] = 1.0;
        slot[v2::FORWARD] = (r[0] / p) as f32;
        slot[v2::RIGHT] = (r[1] / p) as f32;
        slot[v2::UP] = (r[2] / p) as f32;
    }
    Ok(out)
}

/// Builds stacked observations, remembering the previous frame.
#[derive(Debug, Clone, Default)]
pub struct ObservationBuilder {
    area: GeoOrigin,
    previous: Option<([f32; FRAME_FEATURES], Messages)>,
}

impl ObservationBuilder {
    /// A builder for positions in the area whose centre is `area`; its first observation has
    /// a zero-filled older frame.
    pub fn new(area: GeoOrigin) -> Self {
        ObservationBuilder {
            area,
            previous: None,
        }
    }

    /// Forgets the previous frame (a new episode: respawn, new take-off).
    pub fn reset(&mut self) {
        self.previous = None;
    }

    /// The observation of now; the current frame becomes the next one's older frame.
    pub fn build(
        &mut self,
        t: &Telemetry,
        inbox_enu_m: &[[f32; 3]],
        seed_fallback: bool,
    ) -> Result<Observation, NotReady> {
        let image = t.image.ok_or(NotReady::Camera)?;
        let now = frame_features(t, &self.area, inbox_enu_m, seed_fallback)?;
        let heard = message_features(t, &self.area, inbox_enu_m)?;
        let mut o = Observation::default();
        if let Some((prev, prev_heard)) = self.previous {
            o.vector[..FRAME_FEATURES].copy_from_slice(&prev);
            o.messages[0] = prev_heard;
        }
        o.vector[CURRENT_FRAME..].copy_from_slice(&now);
        o.messages[STACK - 1] = heard;
        self.previous = Some((now, heard));
        for (c, b) in o.camera.iter_mut().zip(image.iter()) {
            *c = dequantize(*b);
        }
        Ok(o)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The area's centre.
    const AREA: GeoOrigin = GeoOrigin {
        lat_deg: -35.363_261,
        lon_deg: 149.165_230,
        alt_m: 584.0,
    };

    /// The drone 120 m north, 60 m west and 30 m up from the area's centre, home 10 m up
    /// over the centre, as reported from an EKF origin 20 m north, 30 m east and 10 m up.
    fn telemetry() -> Telemetry {
        let mut t = Telemetry::new(1);
        let (lat, lon, alt_mm) = AREA.to_global_int([30.0, 20.0, 10.0]);
        t.ekf_origin = Some([lat, lon, alt_mm]);
        let o = t.ekf_origin_in(&AREA).expect("origin");
        let local =
            |e: f64, n: f64, u: f64| [(n - o[1]) as f32, (e - o[0]) as f32, (o[2] - u) as f32];
        t.pos_ned_m = Some(local(-60.0, 120.0, 30.0));
        t.yaw_rad = Some(std::f32::consts::FRAC_PI_2); // facing east
        t.home_ned_m = Some(local(0.0, 0.0, 10.0));
        t.agl_m = Some(25.0);
        t.battery_frac = Some(0.75);
        t.has_seed = Some(true);
        let mut img = [0u8; IMAGE_BYTES];
        img[0] = 255;
        img[255] = 51;
        t.image = Some(img);
        t
    }

    #[test]
    fn hand_computed_frame() {
        let f = frame_features(
            &telemetry(),
            &AREA,
            &[[60.0, 0.0, 30.0], [0.0, 120.0, 30.0]],
            false,
        )
        .expect("ready");
        let want = [
            0.25, // 25 m / 100
            -0.1,
            0.2,
            0.05, // east -60, north 120, up 30, over 600
            1.0,
            f32::EPSILON,
            0.0, // facing east (cos(pi/2) is not quite 0 in f32)
            0.1,
            -0.2,
            -20.0 / 600.0, // to home: +60 east, -120 north, -20 up
            1.0,
            0.75, // seed, battery
            0.05,
            0.1,
            0.05, // mean of (60,0,30) and (0,120,30) over 600
        ];
        for (i, (a, b)) in f.iter().zip(want.iter()).enumerate() {
            assert!((a - b).abs() < 1e-6, "feature {i}: {a} vs {b}");
        }
    }

    #[test]
    fn stacking_is_oldest_first_and_zero_after_reset() {
        let mut b = ObservationBuilder::new(AREA);
        let mut t = telemetry();
        let o1 = b.build(&t, &[], false).expect("ready");
        assert!(
            o1.vector[..FRAME_FEATURES].iter().all(|&v| v == 0.0),
            "older frame zero-filled"
        );
        assert_eq!(o1.vector[CURRENT_FRAME + feature::AGL], 0.25);
        t.agl_m = Some(50.0);
        let o2 = b.build(&t, &[], false).expect("ready");
        assert_eq!(
            (
                o2.vector[feature::AGL],
                o2.vector[CURRENT_FRAME + feature::AGL]
            ),
            (0.25, 0.5),
            "[t-1 | t]"
        );
        b.reset();
        let o3 = b.build(&t, &[], false).expect("ready");
        assert!(o3.vector[..FRAME_FEATURES].iter().all(|&v| v == 0.0));
        assert_eq!(o3.camera[0], 1.0);
        assert_eq!(o3.camera[255], 0.2, "row 0 first, bytes over 255");
        assert!(
            feature::INBOX
                .iter()
                .all(|&i| o3.vector[CURRENT_FRAME + i] == 0.0),
            "empty inbox: zeros"
        );
    }

    #[test]
    fn feature_names_cover_the_frame_once_in_order() {
        for (i, (name, index)) in feature::ALL.iter().enumerate() {
            assert_eq!(*index, i, "{name}");
            assert_eq!(
                feature::ALL.iter().filter(|(n, _)| n == name).count(),
                1,
                "{name} named twice"
            );
        }
        assert_eq!(CURRENT_FRAME + FRAME_FEATURES, VECTOR_LEN);
        let f = frame_features(&telemetry(), &AREA, &[], false).expect("ready");
        assert_eq!(f[feature::AGL], 0.25);
        assert_eq!((f[feature::HAS_SEED], f[feature::BATTERY]), (1.0, 0.75));
        assert_eq!(f[feature::HEADING_EAST], 1.0, "facing east");
    }

    #[test]
    fn messages_are_kept_apart_in_the_body_frame_nearest_first() {
        // The drone at east -60, north 120, up 30, facing east; memories at (60, 0, 30)
        // (120 m ahead, 120 m to the right: south) and (0, 120, 30) (60 m ahead).
        let m = message_features(
            &telemetry(),
            &AREA,
            &[[60.0, 0.0, 30.0], [0.0, 120.0, 30.0]],
        )
        .expect("ready");
        let want = [
            1.0, 0.1, 0.0, 0.0, // the nearer first: 60 m ahead
            1.0, 0.2, 0.2, 0.0, // then 120 ahead, 120 right
            0.0, 0.0, 0.0, 0.0, // an empty slot
        ];
        for (i, (a, b)) in m.iter().zip(want.iter()).enumerate() {
            assert!((a - b).abs() < 1e-6, "message feature {i}: {a} vs {b}");
        }
        // More memories than slots: the nearest three.
        let four = [
            [0.0, 300.0, 30.0],
            [0.0, 120.0, 30.0],
            [-60.0, 121.0, 30.0],
            [60.0, 0.0, 30.0],
        ];
        let m = message_features(&telemetry(), &AREA, &four).expect("ready");
        let present: Vec<f32> = m
            .chunks(v2::MESSAGE_FEATURES)
            .map(|s| s[v2::PRESENT])
            .collect();
        assert_eq!(present, [1.0, 1.0, 1.0]);
        assert!(
            (m[v2::FORWARD] - 0.0).abs() < 1e-6 && (m[v2::RIGHT] + 1.0 / 600.0).abs() < 1e-6,
            "1 m to the left (north) of the drone first: {:?}",
            &m[..4]
        );
        assert!(
            m.chunks(4).all(|s| (s[v2::FORWARD] - 0.5).abs() > 1e-3),
            "the farthest left out"
        );
        // An empty inbox, or a non-finite memory: nothing present.
        assert_eq!(
            message_features(&telemetry(), &AREA, &[]).expect("ready"),
            [0.0; 12]
        );
        assert_eq!(
            message_features(&telemetry(), &AREA, &[[f32::NAN, 0.0, 0.0]]).expect("ready"),
            [0.0; 12]
        );
    }

    #[test]
    fn paper_v2_stacks_own_features_and_messages_oldest_first() {
        assert_eq!(
            (v2::OWN_FEATURES, v2::FRAME_FEATURES, v2::VECTOR_LEN),
            (12, 24, 48)
        );
        for layout in Layout::ALL {
            assert_eq!(Layout::of_vector_len(layout.vector_len()), Some(layout));
            assert_eq!(Layout::parse(layout.name()), Some(layout));
        }
        assert_eq!(Layout::of_vector_len(31), None);
        let mut b = ObservationBuilder::new(AREA);
        let t = telemetry();
        let o1 = b.build(&t, &[[0.0, 120.0, 30.0]], false).expect("ready");
        let o2 = b.build(&t, &[], false).expect("ready");
        for (o, heard_before, heard_now) in [(&o1, false, true), (&o2, true, false)] {
            let v = o.vector_in(Layout::PaperV2);
            assert_eq!(v.len(), 48);
            let (old, now) = v.split_at(v2::FRAME_FEATURES);
            assert_eq!(
                &now[..v2::OWN_FEATURES],
                &o.vector[CURRENT_FRAME..CURRENT_FRAME + 12]
            );
            assert_eq!(&old[..v2::OWN_FEATURES], &o.vector[..12]);
            assert_eq!(
                old[v2::message(0) + v2::PRESENT],
                f32::from(u8::from(heard_before))
            );
            assert_eq!(
                now[v2::message(0) + v2::PRESENT],
                f32::from(u8::from(heard_now))
            );
            assert_eq!(o.vector_in(Layout::PaperV1), o.vector.to_vec());
            let back = Observation::from_vector(Layout::PaperV2, &v, &o.camera);
            assert_eq!(back.vector_in(Layout::PaperV2), v, "round trip");
            assert_eq!(&back.vector[..12], &o.vector[..12]);
        }
        assert!(
            (o1.vector_in(Layout::PaperV2)[24 + v2::message(0) + v2::FORWARD] - 0.1).abs() < 1e-6
        );
    }

    #[test]
    fn missing_telemetry_says_what() {
        let mut t = telemetry();
        t.home_ned_m = None;
        assert_eq!(frame_features(&t, &AREA, &[], false), Err(NotReady::Home));
        t = telemetry();
        t.ekf_origin = None;
        assert_eq!(
            frame_features(&t, &AREA, &[], false),
            Err(NotReady::Origin),
            "a local position means nothing without its origin"
        );
        t = telemetry();
        t.image = None;
        assert_eq!(
            ObservationBuilder::new(AREA).build(&t, &[], false),
            Err(NotReady::Camera)
        );
        t = telemetry();
        t.has_seed = None;
        assert_eq!(
            frame_features(&t, &AREA, &[], true).expect("ready")[feature::HAS_SEED],
            1.0,
            "falls back to the agent's own belief"
        );
    }
}
