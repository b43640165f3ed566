//! Scenario configuration: serde structs with defaults, loaded from TOML, validated in one place.

use reforest_bridge::vocab::CommandScale;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// A configuration value a user gave that cannot be used.
#[derive(Debug, Error, PartialEq)]
pub enum ConfigError {
    /// A number outside its allowed range.
    #[error("{field} = {value} is out of range: expected {expected}")]
    OutOfRange {
        /// Dotted TOML path of the field, e.g. `drones.count`.
        field: &'static str,
        /// The value as given.
        value: String,
        /// The allowed range, in words.
        expected: &'static str,
    },
    /// The TOML text did not parse or named an unknown field.
    #[error("scenario config: {0}")]
    Parse(String),
}

/// Everything that defines a scenario. Every field has the paper's (or DESIGN.md's) default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct ScenarioConfig {
    /// The generated world.
    pub world: WorldConfig,
    /// The drones and their flight envelope.
    pub drones: DroneConfig,
    /// The dynamic communication network.
    pub radio: RadioConfig,
    /// Episode bookkeeping.
    pub episode: EpisodeConfig,
}

/// Which world to generate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WorldConfig {
    /// Scenario seed: every random draw of the world and the run comes from it.
    pub seed: u64,
    /// Terrain difficulty, 1 (gentle hills) to 10 (100 m relief in a deep valley).
    pub difficulty: u8,
    /// Terrain grid spacing in metres (the map is always 1200 m x 1200 m).
    pub cell_m: f64,
    /// The station stands at least this far from any tree, metres. The paper's world (and
    /// every evaluation) uses 100, farther than the 75 m where a drop stops paying; a
    /// training curriculum may start nearer, where a drop close to the pad already pays.
    pub station_clearance_m: f64,
}

impl WorldConfig {
    /// The world of `seed` at `difficulty` on a `cell_m` grid, the station where the paper
    /// puts it.
    pub fn new(seed: u64, difficulty: u8, cell_m: f64) -> Self {
        WorldConfig {
            seed,
            difficulty,
            cell_m,
            station_clearance_m: crate::world::STATION_TREE_CLEARANCE_M,
        }
    }
}

impl Default for WorldConfig {
    fn default() -> Self {
        WorldConfig::new(0, 5, 1.0)
    }
}

/// The swarm and each drone's flight envelope (the limits the PID layer tracks).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DroneConfig {
    /// Number of drones (the paper flies 10).
    pub count: usize,
    /// Decision step in seconds (the paper's "time-step").
    pub decision_dt_s: f64,
    /// Physics and PID rate inside each decision step.
    pub physics_hz: u32,
    /// Forward speed at command +1: 1 m per 0.1 s step, the paper's scale (ArduPilot's
    /// WPNAV_SPEED default is the same 10 m/s).
    pub max_forward_m_s: f64,
    /// Yaw rate at command +1: 5 degrees per 0.1 s step, the paper's scale.
    pub max_yaw_rate_deg_s: f64,
    /// Climb and descent rate at command +1. 5 m/s rather than the paper's 10 m/s: it is the
    /// top of ArduCopter's PILOT_SPEED_UP range (500 cm/s), and a multirotor descending much
    /// faster than that risks vortex-ring state. Relief is at most 100 m, so 5 m/s still crosses
    /// it in 20 s (a fifth of a battery-limited sortie's first minute).
    pub max_climb_m_s: f64,
    /// Flight ceiling above ground level: 120 m, the EU Open-category and US Part 107 limit.
    pub ceiling_agl_m: f64,
    /// A touchdown faster than this (closing speed with the ground) is a crash, not a landing.
    pub crash_speed_m_s: f64,
    /// Render each drone's downward camera every step (off only for benchmarks and tools that
    /// do not need pixels).
    pub camera: bool,
}

impl Default for DroneConfig {
    fn default() -> Self {
        DroneConfig {
            count: 10,
            decision_dt_s: 0.1,
            physics_hz: 100,
            max_forward_m_s: f64::from(CommandScale::PAPER.max_forward_m_s),
            max_yaw_rate_deg_s: f64::from(CommandScale::PAPER.max_yaw_rate_rad_s)
                .to_degrees()
                .round(),
            max_climb_m_s: f64::from(CommandScale::PAPER.max_climb_m_s),
            ceiling_agl_m: 120.0,
            crash_speed_m_s: 3.0,
            camera: true,
        }
    }
}

/// The radio medium: who hears whom, and how reliably.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RadioConfig {
    /// Communication on (the paper's MAC setup) or off (MA: the inbox is always empty).
    pub enabled: bool,
    /// Link range in metres (the paper: 200 m).
    pub range_m: f64,
    /// At most this many nearest neighbours are heard each step (the paper: 3).
    pub neighbours: usize,
    /// Probability that one message is lost, drawn per link per step from the scenario seed.
    pub loss_prob: f64,
    /// Delivery delay in decision steps (0 = heard in the step it was sent).
    pub latency_steps: u32,
}

impl Default for RadioConfig {
    fn default() -> Self {
        RadioConfig {
            enabled: true,
            range_m: reforest_bridge::medium::RANGE_M,
            neighbours: reforest_bridge::medium::NEIGHBOURS,
            loss_prob: 0.0,
            latency_steps: 0,
        }
    }
}

/// Episode bookkeeping.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EpisodeConfig {
    /// Decision steps in an episode.
    pub steps: u64,
    /// Training behaviour: a drone that runs out of energy or crashes ends its agent's
    /// episode and respawns at the station. Off (the SITL behaviour), a depleted drone is
    /// forced down and stays down, and a crashed one stays where it fell.
    pub respawn: bool,
    /// Without respawn: a depleted drone that is landed and disarmed within the station's
    /// service radius is recharged and loaded there, and flies again (`reforest sim`'s
    /// default, for clients that fly a drone flat; off in evaluation and `reforest sitl`,
    /// where flat is out for good).
    pub recharge_flat: bool,
    /// A seedless drone within the station's service radius is serviced at most this high
    /// above the pad, m (the paper's world: [`crate::world::STATION_SERVICE_MAX_AGL_M`], 3).
    /// A training curriculum (`train.py --curriculum-service`) may start it higher, so that a
    /// drone that has come home is serviced before it has learnt to descend onto the pad.
    pub service_max_agl_m: f64,
}

impl Default for EpisodeConfig {
    fn default() -> Self {
        EpisodeConfig {
            steps: 5000,
            respawn: true,
            recharge_flat: false,
            service_max_agl_m: crate::world::STATION_SERVICE_MAX_AGL_M,
        }
    }
}

fn check<T: PartialOrd + std::fmt::Display>(
    field: &'static str,
    value: T,
    lo: T,
    hi: T,
    expected: &'static str,
) -> Result<(), ConfigError> {
    // `!(a <= b)` rather than `a > b` so that NaN is rejected too.
    if !(lo <= value && value <= hi) {
        return Err(ConfigError::OutOfRange {
            field,
            value: value.to_string(),
            expected,
        });
    }
    Ok(())
}

impl ScenarioConfig {
    /// The default scenario over `world` with `drones` drones.
    pub fn of(world: WorldConfig, drones: usize) -> Self {
        let mut s = ScenarioConfig {
            world,
            ..ScenarioConfig::default()
        };
        s.drones.count = drones;
        s
    }

    /// Parses TOML text; unknown fields are errors, missing ones take their defaults.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let cfg: ScenarioConfig =
            toml::from_str(text).map_err(|e| ConfigError::Parse(e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks every value against its allowed range; the first bad one is the error.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let w = &self.world;
        check(
            "world.difficulty",
            w.difficulty,
            1,
            10,
            "an integer from 1 to 10",
        )?;
        check(
            "world.cell_m",
            w.cell_m,
            0.25,
            10.0,
            "a grid spacing from 0.25 to 10 m",
        )?;
        check(
            "world.station_clearance_m",
            w.station_clearance_m,
            0.0,
            300.0,
            "from 0 to 300 m",
        )?;
        let d = &self.drones;
        check("drones.count", d.count, 1, 1000, "from 1 to 1000 drones")?;
        check(
            "drones.decision_dt_s",
            d.decision_dt_s,
            0.01,
            1.0,
            "from 0.01 to 1 s",
        )?;
        check(
            "drones.physics_hz",
            d.physics_hz,
            100,
            2000,
            "from 100 to 2000 Hz",
        )?;
        let substeps = f64::from(d.physics_hz) * d.decision_dt_s;
        if (substeps - substeps.round()).abs() > 1e-9 {
            return Err(ConfigError::OutOfRange {
                field: "drones.physics_hz",
                value: d.physics_hz.to_string(),
                expected: "a whole number of physics steps per decision step",
            });
        }
        check(
            "drones.max_forward_m_s",
            d.max_forward_m_s,
            0.1,
            30.0,
            "from 0.1 to 30 m/s",
        )?;
        check(
            "drones.max_yaw_rate_deg_s",
            d.max_yaw_rate_deg_s,
            1.0,
            360.0,
            "from 1 to 360 deg/s",
        )?;
        check(
            "drones.max_climb_m_s",
            d.max_climb_m_s,
            0.1,
            10.0,
            "from 0.1 to 10 m/s",
        )?;
        check(
            "drones.ceiling_agl_m",
            d.ceiling_agl_m,
            5.0,
            500.0,
            "from 5 to 500 m",
        )?;
        check(
            "drones.crash_speed_m_s",
            d.crash_speed_m_s,
            0.5,
            20.0,
            "from 0.5 to 20 m/s",
        )?;
        let r = &self.radio;
        check("radio.range_m", r.range_m, 0.0, 2000.0, "from 0 to 2000 m")?;
        check(
            "radio.neighbours",
            r.neighbours,
            0,
            crate::world::radio::MAX_NEIGHBOURS,
            "from 0 to 16",
        )?;
        check(
            "radio.loss_prob",
            r.loss_prob,
            0.0,
            1.0,
            "a probability from 0 to 1",
        )?;
        check(
            "radio.latency_steps",
            r.latency_steps,
            0,
            100,
            "from 0 to 100 steps",
        )?;
        check(
            "episode.steps",
            self.episode.steps,
            1,
            100_000_000,
            "from 1 to 1e8 steps",
        )?;
        check(
            "episode.service_max_agl_m",
            self.episode.service_max_agl_m,
            0.0,
            100.0,
            "from 0 to 100 m",
        )?;
        Ok(())
    }

    /// Physics sub-steps per decision step.
    pub fn substeps(&self) -> u32 {
        (f64::from(self.drones.physics_hz) * self.drones.decision_dt_s).round() as u32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_paper_and_valid() {
        let c = ScenarioConfig::default();
        c.validate().expect("defaults valid");
        assert_eq!(c.drones.count, 10);
        assert_eq!(c.drones.decision_dt_s, 0.1);
        assert_eq!(c.substeps(), 10);
        assert_eq!(c.radio.range_m, 200.0);
        assert_eq!(c.radio.neighbours, 3);
        assert_eq!(c.episode.steps, 5000);
    }

    #[test]
    fn toml_fills_missing_fields_with_defaults() {
        let c = ScenarioConfig::from_toml("[world]\nseed = 23\n[drones]\ncount = 3\n").expect("ok");
        assert_eq!(c.world.seed, 23);
        assert_eq!(c.world.difficulty, 5);
        assert_eq!(c.drones.count, 3);
    }

    #[test]
    fn bad_values_name_field_value_and_range() {
        let cases = [
            (
                "[world]\ndifficulty = 11",
                "world.difficulty = 11 is out of range: expected an integer from 1 to 10",
            ),
            (
                "[drones]\ncount = 0",
                "drones.count = 0 is out of range: expected from 1 to 1000 drones",
            ),
            (
                "[drones]\nphysics_hz = 50",
                "drones.physics_hz = 50 is out of range: expected from 100 to 2000 Hz",
            ),
            (
                "[drones]\nphysics_hz = 125",
                "drones.physics_hz = 125 is out of range: expected a whole number of physics steps per decision step",
            ),
            (
                "[radio]\nloss_prob = 1.5",
                "radio.loss_prob = 1.5 is out of range: expected a probability from 0 to 1",
            ),
            (
                "[radio]\nrange_m = nan",
                "radio.range_m = NaN is out of range: expected from 0 to 2000 m",
            ),
        ];
        for (text, msg) in cases {
            let err = ScenarioConfig::from_toml(text).expect_err(text);
            assert_eq!(err.to_string(), msg, "for {text:?}");
        }
    }

    #[test]
    fn unknown_fields_are_rejected() {
        let err = ScenarioConfig::from_toml("[drones]\ncont = 3").expect_err("typo");
        assert!(err.to_string().contains("unknown field `cont`"), "{err}");
    }
}
