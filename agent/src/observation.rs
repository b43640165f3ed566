//! The observation `paper-v1`: one function from what the agent actually receives.
//!
//! | index | feature | source | normalisation |
//! |---|---|---|---|
//! | 0 | height above ground | `Telemetry::agl_m` | / 100 m |
//! | 1..3 | position east, north, up | LOCAL_POSITION_NED | / 600 m |
//! | 4..6 | heading unit vector east, north, up | ATTITUDE yaw | as is |
//! | 7..9 | vector drone -> station east, north, up | HOME_POSITION - position | / 600 m |
//! | 10 | holding a seed | NAMED_VALUE_INT `SEED` | 0 or 1 |
//! | 11 | battery | BATTERY_STATUS | 0..1 |
//! | 12..14 | mean of the neighbours' memory locations (east, north, up) | radio inbox | / 600 m, zeros when empty |
//!
//! Two frames are stacked oldest first (`[t-1 | t]`), the older zero-filled after a reset: 30
//! values. The camera is the 16 x 16 frame as received, `byte / 255`, row 0 = image top.
//! Training, evaluation and SITL all call [`ObservationBuilder::build`] on a
//! [`Telemetry`] snapshot, so a policy sees the same bits wherever it runs.

use reforest_bridge::Telemetry;
use reforest_bridge::geo::ned_to_enu;
use reforest_bridge::image::{IMAGE_BYTES, dequantize};
use thiserror::Error;

/// Name of this layout, as model cards and `reforest model inspect` print it.
pub const LAYOUT: &str = "paper-v1";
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

/// One observation: the stacked vector and the camera.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// `obs_1`: two stacked frames of 15 features, oldest first.
    pub vector: [f32; VECTOR_LEN],
    /// `obs_0`: the camera, row-major, 0..1.
    pub camera: [f32; IMAGE_BYTES],
}

impl Default for Observation {
    /// All zeros: what a freshly reset stack holds, and the test input of `model inspect`.
    fn default() -> Self {
        Observation {
            vector: [0.0; VECTOR_LEN],
            camera: [0.0; IMAGE_BYTES],
        }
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

/// The current frame's 15 features from a telemetry snapshot and the inbox locations
/// (ENU, m). `has_seed` falls back to `seed_fallback` when the vehicle does not report it.
pub fn frame_features(
    t: &Telemetry,
    inbox_enu_m: &[[f32; 3]],
    seed_fallback: bool,
) -> Result<[f32; FRAME_FEATURES], NotReady> {
    let ned = t.pos_ned_m.ok_or(NotReady::Position)?;
    let yaw = t.yaw_rad.ok_or(NotReady::Heading)?;
    let home_ned = t.home_ned_m.ok_or(NotReady::Home)?;
    let agl = t.agl_m.ok_or(NotReady::Height)?;
    let battery = t.battery_frac.ok_or(NotReady::Battery)?;
    let pos = ned_to_enu([f64::from(ned[0]), f64::from(ned[1]), f64::from(ned[2])]);
    let home = ned_to_enu([
        f64::from(home_ned[0]),
        f64::from(home_ned[1]),
        f64::from(home_ned[2]),
    ]);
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

/// Builds stacked observations, remembering the previous frame.
#[derive(Debug, Clone, Default)]
pub struct ObservationBuilder {
    previous: Option<[f32; FRAME_FEATURES]>,
}

impl ObservationBuilder {
    /// A builder whose first observation has a zero-filled older frame.
    pub fn new() -> Self {
        Self::default()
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
        let now = frame_features(t, inbox_enu_m, seed_fallback)?;
        let mut vector = [0.0f32; VECTOR_LEN];
        if let Some(prev) = self.previous {
            vector[..FRAME_FEATURES].copy_from_slice(&prev);
        }
        vector[CURRENT_FRAME..].copy_from_slice(&now);
        self.previous = Some(now);
        let mut camera = [0.0f32; IMAGE_BYTES];
        for (c, b) in camera.iter_mut().zip(image.iter()) {
            *c = dequantize(*b);
        }
        Ok(Observation { vector, camera })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn telemetry() -> Telemetry {
        let mut t = Telemetry::new(1);
        t.pos_ned_m = Some([120.0, -60.0, -30.0]); // 120 m north, 60 m west, 30 m up
        t.yaw_rad = Some(std::f32::consts::FRAC_PI_2); // facing east
        t.home_ned_m = Some([0.0, 0.0, -10.0]);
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
        let mut b = ObservationBuilder::new();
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
        let f = frame_features(&telemetry(), &[], false).expect("ready");
        assert_eq!(f[feature::AGL], 0.25);
        assert_eq!((f[feature::HAS_SEED], f[feature::BATTERY]), (1.0, 0.75));
        assert_eq!(f[feature::HEADING_EAST], 1.0, "facing east");
    }

    #[test]
    fn missing_telemetry_says_what() {
        let mut t = telemetry();
        t.home_ned_m = None;
        assert_eq!(frame_features(&t, &[], false), Err(NotReady::Home));
        t = telemetry();
        t.image = None;
        assert_eq!(
            ObservationBuilder::new().build(&t, &[], false),
            Err(NotReady::Camera)
        );
        t = telemetry();
        t.has_seed = None;
        assert_eq!(
            frame_features(&t, &[], true).expect("ready")[feature::HAS_SEED],
            1.0,
            "falls back to the agent's own belief"
        );
    }
}
