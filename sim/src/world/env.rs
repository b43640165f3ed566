//! The multi-drone environment: one decision step of the whole swarm, as a pure function of
//! the state and the actions (no clock, no I/O; every random draw from the scenario seed).
//!
//! Per step, for each drone in index order: discrete actions (save location, drop seed,
//! decided on the last observation), flight (the PID layer and physics for `dt`), battery
//! drain, the return-progress reward, station service, and terminal events (out of energy,
//! crash). Then, for the swarm: the radio exchange and the camera frames.

use std::sync::Arc;

use nalgebra::Vector3;
use reforest_bridge::SimTime;
use reforest_bridge::geo::wrap_pi;
use reforest_bridge::time::SimDuration;

use crate::world::camera::{CAMERA_PX, Frame};
use crate::world::config::{ConfigError, ScenarioConfig, WorldConfig};
use crate::world::coverage::Coverage;
use crate::world::flight::{self, Command, FlightLimits, FlightOutcome, FlightState};
use crate::world::hash::{Fnv1a, sub_seed};
use crate::world::radio::{Message, RadioMedium};
use crate::world::reward::{self, DropReward, ReturnTracker, drop_reward};
use crate::world::{STATION_SERVICE_RADIUS_M, World};

/// Battery charge in integer units so that lifetimes are exact: full = 2000 units, a step
/// costs 2 units with a seed (0.001) and 1 without (0.0005).
pub const BATTERY_FULL_UNITS: u32 = 2000;
/// Drain per step carrying a seed, as a fraction of a full battery.
pub const DRAIN_WITH_SEED: f64 = 0.001;
/// Drain per step without a seed.
pub const DRAIN_WITHOUT_SEED: f64 = 0.0005;
/// Descent rate of a depleted drone being forced down (SITL behaviour), m/s.
pub const FORCED_DESCENT_M_S: f64 = 1.0;
/// Drones spawn on a ring of this radius around the pad centre, m.
pub const SPAWN_RING_M: f64 = 3.0;

const STREAM_RADIO: u64 = 16;

/// The explored area samples every camera footprint once in this many decision steps
/// (0.5 s: at most a few metres flown, under a coverage cell, and a fifth of the cost).
pub const COVERAGE_EVERY_STEPS: u64 = 5;

/// One drone's decision: the paper's three continuous and two discrete actions.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Action {
    /// Forward (+) / backward (-), -1..1 of the forward speed limit.
    pub forward: f32,
    /// Turn right (+) / left (-), -1..1 of the yaw-rate limit.
    pub yaw: f32,
    /// Climb (+) / descend (-), -1..1 of the climb limit.
    pub climb: f32,
    /// Release the seed (discrete action 0).
    pub drop_seed: bool,
    /// Store the current position in the memory slot (discrete action 1).
    pub save_location: bool,
}

/// One drone's input in physical units, as an autopilot gives it: the flight command and
/// whether to release the seed. [`Env::step`] builds these from normalised [`Action`]s;
/// the MAVLink vehicles build them from their modes and setpoints.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Control {
    /// Body-frame velocity and yaw-rate setpoint for the PID layer.
    pub command: Command,
    /// Release the seed this step.
    pub drop_seed: bool,
    /// Store the current position in the memory slot.
    pub save_location: bool,
    /// The motors are off (a disarmed autopilot): the battery does not drain (a disarmed
    /// copter's idle draw is negligible next to flight). The RL path always flies.
    pub disarmed: bool,
}

/// Why a drone's agent episode ended this step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Terminal {
    /// The battery reached zero.
    OutOfEnergy,
    /// It hit the ground faster than the crash speed.
    Crashed,
}

/// One drone's dynamic state.
#[derive(Debug, Clone, PartialEq)]
pub struct Drone {
    /// Position, attitude, rates.
    pub flight: FlightState,
    /// Height above the ground under the drone, m.
    pub agl_m: f64,
    /// Battery charge in units of 1/[`BATTERY_FULL_UNITS`].
    pub battery_units: u32,
    /// Carrying a seed.
    pub has_seed: bool,
    /// The memory slot: a saved location, m, ENU.
    pub memory_enu_m: Option<Vector3<f64>>,
    /// Return-reward bookkeeping.
    pub ret: ReturnTracker,
    /// Depleted and forced down (only without respawn).
    pub depleted: bool,
    /// Crashed and out of action (only without respawn).
    pub wrecked: bool,
}

impl Drone {
    /// Battery charge, 0..1.
    pub fn battery_frac(&self) -> f64 {
        f64::from(self.battery_units) / f64::from(BATTERY_FULL_UNITS)
    }
}

/// Counters of one drone since the last reset (the paper's metrics and ours).
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct DroneCounters {
    /// Sum of every reward term.
    pub cumulative_reward: f64,
    /// Seeds released.
    pub drops: u64,
    /// Sum of drop proximity rewards (`20 f(d)`).
    pub drop_proximity_reward: f64,
    /// Sum of distance bonuses (`10 f(d) min(s/600, 1)`): the paper's "distance reward".
    pub distance_bonus_reward: f64,
    /// Sum of return rewards.
    pub return_reward: f64,
    /// Sum of battery terms (negative).
    pub battery_reward: f64,
    /// Batteries run flat.
    pub out_of_energy: u64,
    /// Station services (recharge + new seed).
    pub recharges: u64,
    /// Crashes.
    pub crashes: u64,
    /// Steps that ended pressed against the map edge.
    pub fence_hits: u64,
    /// Path length flown, m.
    pub distance_flown_m: f64,
    /// Each drop's distance to the nearest tree, m (infinite on a treeless map).
    pub drop_tree_distances_m: Vec<f64>,
}

/// A seed released.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DropRecord {
    /// Decision step (0-based, within the episode).
    pub step: u64,
    /// Drone index.
    pub drone: usize,
    /// Where it landed: the ground under the drone, m, ENU.
    pub pos_enu_m: Vector3<f64>,
    /// Distance to the nearest tree, m.
    pub tree_distance_m: f64,
    /// Horizontal distance to the station, m.
    pub station_distance_m: f64,
    /// Reward earned.
    pub reward: DropReward,
}

impl DropRecord {
    /// A seed released by drone `drone` at decision step `step` from `from_enu_m`: where it
    /// lands (the ground below) and what it pays there.
    pub fn at(world: &World, step: u64, drone: usize, from_enu_m: Vector3<f64>) -> DropRecord {
        let p = from_enu_m;
        let ground = Vector3::new(p.x, p.y, world.terrain.height_at(p.x, p.y));
        let tree_m = world.trees.nearest_distance_m(p.x, p.y);
        let station_m = (ground.xy() - world.station.pos_enu_m.xy()).norm();
        DropRecord {
            step,
            drone,
            pos_enu_m: ground,
            tree_distance_m: tree_m,
            station_distance_m: station_m,
            reward: drop_reward(tree_m, station_m),
        }
    }
}

/// The flight-path pictures' sampling of a track: every 10 decision steps (a second at the
/// default `dt`).
pub const TRACK_EVERY_STEPS: u64 = 10;

/// Every drone's track (ENU m), sampled at the steps that are a multiple of `every`: what
/// the flight-path picture ([`crate::render::flight_paths`]) draws.
#[derive(Debug, Clone, PartialEq)]
pub struct Tracks {
    every: u64,
    paths: Vec<Vec<Vector3<f64>>>,
}

impl Tracks {
    /// Empty tracks for `drones` drones, sampled every `every` steps (at least 1).
    pub fn new(drones: usize, every: u64) -> Tracks {
        Tracks {
            every: every.max(1),
            paths: vec![Vec::new(); drones],
        }
    }

    /// Takes the drones' positions if the env's step count is on the sampling grid.
    pub fn record(&mut self, env: &Env) {
        if env.step_count() % self.every == 0 {
            for (path, d) in self.paths.iter_mut().zip(env.drones()) {
                path.push(d.flight.pos_enu_m);
            }
        }
    }

    /// Each drone's track so far.
    pub fn paths(&self) -> &[Vec<Vector3<f64>>] {
        &self.paths
    }

    /// The tracks, kept.
    pub fn into_paths(self) -> Vec<Vec<Vector3<f64>>> {
        self.paths
    }
}

/// What one step did to one drone.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DroneStep {
    /// Reward of this step.
    pub reward: f64,
    /// Set when the drone's agent episode ended; with respawn on, the drone is already back
    /// at the station (its state is the first of the next agent episode).
    pub terminal: Option<Terminal>,
    /// Released its seed.
    pub dropped: bool,
    /// Saved its location.
    pub saved: bool,
    /// Serviced at the station.
    pub serviced: bool,
    /// Touched down gently.
    pub touched_down: bool,
    /// Pressed against the map edge.
    pub fence_hit: bool,
}

impl DroneStep {
    /// The drone's agent episode ended this step (out of energy or crashed).
    pub fn done(&self) -> bool {
        self.terminal.is_some()
    }
}

/// The result of [`Env::step`], borrowed from the env.
#[derive(Debug)]
pub struct StepResult<'a> {
    /// Steps taken in this episode, this one included.
    pub step: u64,
    /// The episode's length has been reached (the env keeps stepping if asked).
    pub episode_done: bool,
    /// Per drone.
    pub drones: &'a [DroneStep],
    /// Per drone camera frames (all zeros when the camera is off).
    pub frames: &'a [Frame],
    /// Per drone radio inboxes of this step.
    pub inboxes: &'a [Vec<Message>],
    /// Per drone state after the step.
    pub states: &'a [Drone],
    /// Per drone counters since the last reset.
    pub counters: &'a [DroneCounters],
}

/// The environment of N drones over one world.
#[derive(Debug)]
pub struct Env {
    cfg: ScenarioConfig,
    world: Arc<World>,
    limits: FlightLimits,
    substeps: u32,
    dt_sub_s: f64,
    dt: SimDuration,
    drones: Vec<Drone>,
    counters: Vec<DroneCounters>,
    outputs: Vec<DroneStep>,
    frames: Vec<Frame>,
    inboxes: Vec<Vec<Message>>,
    radio: RadioMedium,
    drops: Vec<DropRecord>,
    coverage: Coverage,
    step: u64,
    time: SimTime,
    positions: Vec<Vector3<f64>>,
    memories: Vec<Option<Vector3<f64>>>,
    // Flight phase scratch, one per drone.
    flight_states: Vec<FlightState>,
    controls: Vec<Control>,
    commands: Vec<Command>,
    flying: Vec<bool>,
    flight_outcomes: Vec<FlightOutcome>,
}

impl Env {
    /// Validates `cfg`, generates its world and spawns the swarm.
    pub fn new(cfg: ScenarioConfig) -> Result<Env, ConfigError> {
        cfg.validate()?;
        let world = Arc::new(World::generate(&cfg.world));
        Env::with_world(cfg, world)
    }

    /// As [`Env::new`] over an already generated world (shared between envs); the world's
    /// seed and difficulty replace the config's.
    pub fn with_world(mut cfg: ScenarioConfig, world: Arc<World>) -> Result<Env, ConfigError> {
        cfg.world.seed = world.seed;
        cfg.world.difficulty = world.difficulty;
        cfg.validate()?;
        let n = cfg.drones.count;
        let substeps = cfg.substeps();
        let mut env = Env {
            limits: FlightLimits::from_config(&cfg.drones),
            substeps,
            dt_sub_s: cfg.drones.decision_dt_s / f64::from(substeps),
            dt: SimDuration::from_secs_f64(cfg.drones.decision_dt_s),
            drones: Vec::with_capacity(n),
            counters: vec![DroneCounters::default(); n],
            outputs: vec![DroneStep::default(); n],
            frames: vec![[0.0; CAMERA_PX * CAMERA_PX]; n],
            inboxes: vec![Vec::new(); n],
            radio: RadioMedium::new(cfg.radio.clone(), sub_seed(world.seed, STREAM_RADIO)),
            drops: Vec::new(),
            coverage: Coverage::new(),
            step: 0,
            time: SimTime::ZERO,
            positions: vec![Vector3::zeros(); n],
            memories: vec![None; n],
            flight_states: Vec::with_capacity(n),
            controls: Vec::with_capacity(n),
            commands: vec![Command::default(); n],
            flying: vec![false; n],
            flight_outcomes: vec![FlightOutcome::default(); n],
            world,
            cfg,
        };
        env.restart();
        Ok(env)
    }

    /// Starts a new episode on the same world: every drone at the station with a full
    /// battery and a seed, counters zeroed, the radio re-seeded.
    pub fn restart(&mut self) {
        let n = self.cfg.drones.count;
        self.drones = (0..n).map(|i| self.spawn(i)).collect();
        self.counters = vec![DroneCounters::default(); n];
        self.outputs = vec![DroneStep::default(); n];
        self.inboxes.iter_mut().for_each(Vec::clear);
        self.radio = RadioMedium::new(
            self.cfg.radio.clone(),
            sub_seed(self.world.seed, STREAM_RADIO),
        );
        self.drops.clear();
        self.coverage.clear();
        self.step = 0;
        self.time = SimTime::ZERO;
        self.render_frames();
    }

    /// How high above the pad a seedless drone is serviced from the next step on, m (the
    /// paper's world: [`crate::world::STATION_SERVICE_MAX_AGL_M`]); a training curriculum's
    /// between episodes. Checked as `episode.service_max_agl_m`.
    pub fn set_service_max_agl_m(&mut self, agl_m: f64) -> Result<(), ConfigError> {
        let mut check = self.cfg.clone();
        check.episode.service_max_agl_m = agl_m;
        check.validate()?;
        self.cfg = check;
        Ok(())
    }

    /// Starts a new episode on the world of `(seed, difficulty)`, generating it if it is not
    /// the current one.
    pub fn reset(&mut self, seed: u64, difficulty: u8) -> Result<(), ConfigError> {
        if seed != self.world.seed || difficulty != self.world.difficulty {
            let wc = self.world_config_for(seed, difficulty)?;
            let world = Arc::new(World::generate(&wc));
            self.reset_with(wc, world);
        } else {
            self.restart();
        }
        Ok(())
    }

    /// The world config that `reset(seed, difficulty)` generates from: this env's, with the
    /// seed and difficulty replaced and checked.
    pub fn world_config_for(&self, seed: u64, difficulty: u8) -> Result<WorldConfig, ConfigError> {
        let mut check = self.cfg.clone();
        check.world.seed = seed;
        check.world.difficulty = difficulty;
        check.validate()?;
        Ok(check.world)
    }

    /// `reset` on a world already generated from `cfg`, a [`Env::world_config_for`] result
    /// (so that a trainer can generate the next world while this one flies).
    pub fn reset_with(&mut self, cfg: WorldConfig, world: Arc<World>) {
        assert!(
            (world.seed, world.difficulty) == (cfg.seed, cfg.difficulty),
            "world {}/{} is not the one of its config {}/{}",
            world.seed,
            world.difficulty,
            cfg.seed,
            cfg.difficulty
        );
        self.cfg.world = cfg;
        self.world = world;
        self.restart();
    }

    /// Drone `i` as it spawns: landed on the pad ring, facing outward.
    fn spawn(&self, i: usize) -> Drone {
        let n = self.cfg.drones.count.max(1);
        let angle = wrap_pi(std::f64::consts::TAU * i as f64 / n as f64);
        let (s, c) = libm::sincos(angle);
        let st = self.world.station.pos_enu_m;
        let (x, y) = (st.x + SPAWN_RING_M * s, st.y + SPAWN_RING_M * c);
        let ground = self.world.terrain.height_at(x, y);
        Drone {
            flight: FlightState::landed_at(Vector3::new(x, y, ground), angle),
            agl_m: 0.0,
            battery_units: BATTERY_FULL_UNITS,
            has_seed: true,
            memory_enu_m: None,
            ret: ReturnTracker::default(),
            depleted: false,
            wrecked: false,
        }
    }

    /// Advances the swarm by one decision step. `actions[i]` is drone `i`'s action.
    ///
    /// # Panics
    /// If `actions.len()` is not the number of drones (a caller bug, not a user error).
    pub fn step(&mut self, actions: &[Action]) -> StepResult<'_> {
        assert_eq!(actions.len(), self.drones.len(), "one action per drone");
        let limits = self.limits;
        self.controls.clear();
        self.controls.extend(actions.iter().map(|a| Control {
            command: limits.command(a.forward, a.yaw, a.climb),
            drop_seed: a.drop_seed,
            save_location: a.save_location,
            disarmed: false,
        }));
        self.advance()
    }

    /// Advances the swarm by one decision step under physical controls (the autopilot path).
    ///
    /// # Panics
    /// If `controls.len()` is not the number of drones.
    pub fn step_controls(&mut self, controls: &[Control]) -> StepResult<'_> {
        assert_eq!(controls.len(), self.drones.len(), "one control per drone");
        self.controls.clear();
        self.controls.extend_from_slice(controls);
        self.advance()
    }

    /// The flight limits in force (what command +1 means).
    pub fn limits(&self) -> &FlightLimits {
        &self.limits
    }

    fn advance(&mut self) -> StepResult<'_> {
        // Three phases in drone-index order: decisions, flight (interleaved across drones,
        // bit-identical to one at a time), then what the flight led to.
        for i in 0..self.drones.len() {
            self.decide(i);
        }
        self.flight_states.clear();
        self.flight_states
            .extend(self.drones.iter().map(|d| d.flight));
        flight::fly_swarm(
            &mut self.flight_states,
            &self.commands,
            &self.flying,
            &self.limits,
            &self.world.terrain,
            self.substeps,
            self.dt_sub_s,
            &mut self.flight_outcomes,
        );
        for i in 0..self.drones.len() {
            self.drones[i].flight = self.flight_states[i];
            self.settle(i);
        }
        let sample_coverage = self.step % COVERAGE_EVERY_STEPS == 0;
        for (i, d) in self.drones.iter().enumerate() {
            self.positions[i] = d.flight.pos_enu_m;
            self.memories[i] = d.memory_enu_m;
            if sample_coverage && !d.wrecked {
                self.coverage
                    .mark(&d.flight.pos_enu_m, d.flight.yaw_rad, d.agl_m);
            }
        }
        self.radio.exchange(
            self.step,
            &self.positions,
            &self.memories,
            &mut self.inboxes,
            None,
        );
        self.render_frames();
        self.step += 1;
        self.time += self.dt;
        StepResult {
            step: self.step,
            episode_done: self.episode_done(),
            drones: &self.outputs,
            frames: &self.frames,
            inboxes: &self.inboxes,
            states: &self.drones,
            counters: &self.counters,
        }
    }

    /// Phase 1 for drone `i`: discrete actions (decided on the observation before this
    /// step) and the flight command.
    fn decide(&mut self, i: usize) {
        let control = self.controls[i];
        let world = &*self.world;
        let d = &mut self.drones[i];
        let c = &mut self.counters[i];
        let mut out = DroneStep::default();
        self.flying[i] = !d.wrecked;
        if d.wrecked {
            self.outputs[i] = out;
            return;
        }
        let active = !d.depleted;
        if active && control.save_location {
            d.memory_enu_m = Some(d.flight.pos_enu_m);
            out.saved = true;
        }
        if active && control.drop_seed && d.has_seed {
            let drop = DropRecord::at(world, self.step, i, d.flight.pos_enu_m);
            let r = drop.reward;
            d.has_seed = false;
            if r.total() > 0.0 {
                d.ret.arm(reward::return_distance_m(
                    d.flight.pos_enu_m,
                    world.station.pos_enu_m,
                ));
            }
            out.reward += r.total();
            out.dropped = true;
            c.drops += 1;
            c.drop_proximity_reward += r.proximity;
            c.distance_bonus_reward += r.distance_bonus;
            c.drop_tree_distances_m.push(drop.tree_distance_m);
            self.drops.push(drop);
        }
        self.commands[i] = if d.depleted {
            Command {
                climb_m_s: -FORCED_DESCENT_M_S,
                ..Command::default()
            }
        } else {
            control.command
        };
        self.outputs[i] = out;
    }

    /// Phase 3 for drone `i`: flight bookkeeping, battery, return reward, station service
    /// and terminal events.
    fn settle(&mut self, i: usize) {
        if !self.flying[i] {
            return;
        }
        let world = &*self.world;
        let station = world.station.pos_enu_m;
        let d = &mut self.drones[i];
        let c = &mut self.counters[i];
        let mut out = self.outputs[i];
        let f = self.flight_outcomes[i];
        let p = d.flight.pos_enu_m;
        d.agl_m = p.z - world.terrain.height_at(p.x, p.y);
        c.distance_flown_m += f.distance_m;
        out.touched_down = f.touched_down;
        out.fence_hit = f.fence_hit;
        c.fence_hits += u64::from(f.fence_hit);

        // Battery: drained while the motors run.
        let mut terminal = None;
        if !d.depleted && !self.controls[i].disarmed {
            let (units, drain) = if d.has_seed {
                (2, DRAIN_WITH_SEED)
            } else {
                (1, DRAIN_WITHOUT_SEED)
            };
            d.battery_units = d.battery_units.saturating_sub(units);
            out.reward -= drain;
            c.battery_reward -= drain;
            if d.battery_units == 0 {
                terminal = Some(Terminal::OutOfEnergy);
            }
        }
        if f.crash_speed_m_s.is_some() {
            terminal = Some(Terminal::Crashed);
        }

        // Return progress and station service.
        let station_m = (p.xy() - station.xy()).norm();
        let at_station =
            station_m <= STATION_SERVICE_RADIUS_M && d.agl_m <= self.cfg.episode.service_max_agl_m;
        if d.depleted
            && self.cfg.episode.recharge_flat
            && at_station
            && d.flight.landed
            && self.controls[i].disarmed
        {
            // A flat drone on the pad, motors off: recharged and loaded, back in service.
            d.depleted = false;
            d.battery_units = BATTERY_FULL_UNITS;
            d.has_seed = true;
            out.serviced = true;
            c.recharges += 1;
        }
        let mut ret = d.ret.progress(reward::return_distance_m(p, station));
        if terminal.is_none() && !d.has_seed && at_station {
            ret += d.ret.arrive();
            d.battery_units = BATTERY_FULL_UNITS;
            d.has_seed = true;
            out.serviced = true;
            c.recharges += 1;
        }
        out.reward += ret;
        c.return_reward += ret;

        // Terminal events.
        if let Some(t) = terminal {
            out.terminal = Some(t);
            d.ret.disarm();
            match t {
                Terminal::OutOfEnergy => c.out_of_energy += 1,
                Terminal::Crashed => c.crashes += 1,
            }
            if self.cfg.episode.respawn {
                let fresh = self.spawn(i);
                self.drones[i] = fresh;
            } else {
                match t {
                    Terminal::OutOfEnergy => self.drones[i].depleted = true,
                    Terminal::Crashed => self.drones[i].wrecked = true,
                }
            }
        }
        self.counters[i].cumulative_reward += out.reward;
        self.outputs[i] = out;
    }

    fn render_frames(&mut self) {
        if !self.cfg.drones.camera {
            return;
        }
        let world = &*self.world;
        for (d, frame) in self.drones.iter().zip(self.frames.iter_mut()) {
            let p = &d.flight.pos_enu_m;
            world
                .texture
                .render(p, d.flight.yaw_rad, p.z - d.agl_m, frame);
        }
    }

    /// The ground the swarm's cameras have seen this episode (the explored area).
    pub fn coverage(&self) -> &Coverage {
        &self.coverage
    }

    /// The scenario config in force.
    pub fn config(&self) -> &ScenarioConfig {
        &self.cfg
    }

    /// The world.
    pub fn world(&self) -> &Arc<World> {
        &self.world
    }

    /// Every drone's state.
    pub fn drones(&self) -> &[Drone] {
        &self.drones
    }

    /// Drone `i`'s planting potential ([`reward::planting_potential`]): training's
    /// potential-based shaping reads it after every step. A drone that is down for good is
    /// worth 0.
    pub fn planting_potential(&self, i: usize) -> f64 {
        let d = &self.drones[i];
        if d.depleted || d.wrecked {
            return 0.0;
        }
        let p = d.flight.pos_enu_m;
        reward::planting_potential(self.world.trees.nearest_within_m(
            p.x,
            p.y,
            reward::PLANTING_POTENTIAL_REACH_M,
        ))
    }

    /// Drone `i`'s homing potential ([`reward::homing_potential`]): 0 while it carries a seed
    /// or is down for good, else from its horizontal distance to the station.
    pub fn homing_potential(&self, i: usize) -> f64 {
        self.seedless_station_distance_m(i)
            .map_or(0.0, reward::homing_potential)
    }

    /// Drone `i`'s horizontal distance to the station while it flies without a seed (and is
    /// not down for good).
    fn seedless_station_distance_m(&self, i: usize) -> Option<f64> {
        let d = &self.drones[i];
        (!(d.depleted || d.wrecked || d.has_seed))
            .then(|| (d.flight.pos_enu_m.xy() - self.world.station.pos_enu_m.xy()).norm())
    }

    /// Drone `i`'s homeward potential ([`reward::homeward_potential`]): 0 while it carries a
    /// seed or is down for good, else from -1 far away to 0 on the station.
    pub fn homeward_potential(&self, i: usize) -> f64 {
        self.seedless_station_distance_m(i)
            .map_or(0.0, reward::homeward_potential)
    }

    /// Drone `i`'s pad potential ([`reward::pad_potential`] with this scenario's service
    /// zone): 1 in the zone where a seedless drone is serviced, falling to 0 away from and
    /// above the pad, with or without a seed; 0 when down for good.
    pub fn pad_potential(&self, i: usize) -> f64 {
        let d = &self.drones[i];
        if d.depleted || d.wrecked {
            return 0.0;
        }
        let station_m = (d.flight.pos_enu_m.xy() - self.world.station.pos_enu_m.xy()).norm();
        reward::pad_potential(
            station_m,
            d.agl_m,
            STATION_SERVICE_RADIUS_M,
            self.cfg.episode.service_max_agl_m,
        )
    }

    /// Drone `i`'s energy potential: its battery's charge, 0 to 1 (0 when down for good). As
    /// a shaping potential it charges every step of flight by its drain and pays a station
    /// service by the charge it restores; only flying and being serviced change it.
    pub fn energy_potential(&self, i: usize) -> f64 {
        let d = &self.drones[i];
        if d.depleted || d.wrecked {
            return 0.0;
        }
        d.battery_frac()
    }

    /// Drone `i`'s state, writable: for tools and tests that stage a scenario (put a drone
    /// somewhere, drain its battery). Camera frames catch up at the next step.
    pub fn drone_mut(&mut self, i: usize) -> &mut Drone {
        &mut self.drones[i]
    }

    /// Every drone's counters since the last reset.
    pub fn counters(&self) -> &[DroneCounters] {
        &self.counters
    }

    /// The latest camera frames.
    pub fn frames(&self) -> &[Frame] {
        &self.frames
    }

    /// The latest radio inboxes.
    pub fn inboxes(&self) -> &[Vec<Message>] {
        &self.inboxes
    }

    /// Every seed released since the last reset.
    pub fn drops(&self) -> &[DropRecord] {
        &self.drops
    }

    /// Whether the episode has run its length (the step just taken was its last).
    pub fn episode_done(&self) -> bool {
        self.step >= self.cfg.episode.steps
    }

    /// Decision steps taken since the last reset.
    pub fn step_count(&self) -> u64 {
        self.step
    }

    /// Simulated time since the last reset.
    pub fn time(&self) -> SimTime {
        self.time
    }

    /// Radio statistics: (delivered, lost).
    pub fn radio_stats(&self) -> (u64, u64) {
        (self.radio.delivered, self.radio.lost)
    }

    /// Fingerprint of the dynamic state: every drone's exact bits, counters, frames, inboxes.
    pub fn state_hash(&self) -> u64 {
        let mut h = Fnv1a::default();
        h.u64(self.step);
        for (d, c) in self.drones.iter().zip(&self.counters) {
            let f = &d.flight;
            for v in f
                .pos_enu_m
                .iter()
                .chain(f.vel_enu_m_s.iter())
                .chain(f.accel_enu_m_s2.iter())
            {
                h.f64(*v);
            }
            h.f64(f.yaw_rad);
            h.f64(f.yaw_rate_rad_s);
            h.u64(
                u64::from(d.battery_units)
                    | (u64::from(d.has_seed) << 32)
                    | (u64::from(f.landed) << 33),
            );
            if let Some(m) = d.memory_enu_m {
                m.iter().for_each(|v| h.f64(*v));
            }
            h.f64(c.cumulative_reward);
            h.u64(c.drops + (c.recharges << 16) + (c.out_of_energy << 32) + (c.crashes << 48));
        }
        for frame in &self.frames {
            frame.iter().for_each(|v| h.f32(*v));
        }
        for inbox in &self.inboxes {
            for m in inbox {
                h.u64(m.from as u64);
                m.location_enu_m.iter().for_each(|v| h.f64(*v));
            }
        }
        h.finish()
    }
}

/// Waypoint steering on the simulator's own state: turn toward `target_enu_m` (horizontal),
/// fly forward once roughly facing it, and hold `cruise_agl_m` above ground. A stand-in pilot
/// for benchmarks, tests and sample flights; agents fly from observations, not from this.
pub fn steer_towards(drone: &Drone, target_enu_m: Vector3<f64>, cruise_agl_m: f64) -> Action {
    let f = &drone.flight;
    let to = target_enu_m.xy() - f.pos_enu_m.xy();
    let dist = to.norm();
    // NED yaw of the bearing to the target: atan2(east, north).
    let bearing = libm::atan2(to.x, to.y);
    let err = wrap_pi(bearing - f.yaw_rad);
    let yaw = (err / 0.3).clamp(-1.0, 1.0);
    let facing = libm::cos(err).max(0.0);
    let forward = if drone.agl_m > 0.5 * cruise_agl_m {
        facing * (dist / 20.0).min(1.0)
    } else {
        0.0
    };
    let climb = ((cruise_agl_m - drone.agl_m) / 5.0).clamp(-1.0, 1.0);
    Action {
        forward: forward as f32,
        yaw: yaw as f32,
        climb: climb as f32,
        drop_seed: false,
        save_location: false,
    }
}
