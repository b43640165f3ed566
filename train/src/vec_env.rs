//! Many worlds of many drones, stepped together, with flat arrays in and out.
//!
//! Layout: agent `k = w * drones + i` is drone `i` of world `w`. Per agent the camera is 256
//! floats (`[1,16,16]`, row 0 forward), the vector 30 floats (`paper-v1`), the continuous
//! action 3 floats (forward, yaw, climb in -1..1), the discrete action 2 integers (drop seed,
//! save location; 1 = do it).
//!
//! The path is SITL's: each drone is a vehicle core flown by an agent core ([`Stacks`]), so
//! an action reaches the world as the agent's GUIDED setpoint, scaled by
//! `CommandScale::PAPER`, and the autopilot's bring-up, take-off to 20 m, GUIDED timeout and
//! battery RTL happen in training as they do in evaluation. The policy decides only while the
//! agent lets it fly: `active[k]` says whether agent `k`'s observation asks for a decision.
//! An inactive agent's observation is zeros and its action is ignored; its rewards still
//! count (the way home and the station service pay). An agent whose vehicle flies the
//! battery RTL is still asked, as in SITL: the vehicle ignores its setpoints in RTL, but a
//! drop or a save still goes out. Observations come from the agent's own
//! builder, fed the telemetry its vehicle reports.
//!
//! Episodes: every world runs `episode_steps` steps, then starts the next episode on the next
//! seed of the list (world `w`'s `k`-th episode uses `seeds[(k * worlds + w) % seeds.len()]`,
//! so a list of 100 seeds is visited in sequence), with freshly powered-up stacks. A drone
//! that runs out of energy or crashes ends its agent's episode (`terminated`): with
//! `respawn` (the default) a fresh drone takes its place on the pad and its agent brings it
//! up again; without, it stays down until the world's episode ends, as in SITL. The end of a
//! world's episode truncates all its drones (`truncated`). The observation returned with a
//! truncated flag is already the first of the next episode; the one the episode ended on is
//! in [`Buffers::final_camera`] and its siblings, so a trainer can bootstrap from it.

use std::sync::Arc;
use std::thread::JoinHandle;

use reforest_agent::observation::{Layout, Observation};
use reforest_agent::policy::{Policy, PolicyAction, ScriptedPolicy};
use reforest_bridge::image::IMAGE_BYTES;
use reforest_sim::ConfigError;
use reforest_sim::world::World;
use reforest_sim::world::config::{ScenarioConfig, WorldConfig};
use reforest_sim::world::env::Env;

use crate::stacks::{Link, Stacks};
use crate::worlds::{CACHED_WORLDS, CacheCounts, WorldCache};

/// What to train on.
#[derive(Debug, Clone, PartialEq)]
pub struct VecEnvConfig {
    /// Scenario seeds, visited in sequence.
    pub seeds: Vec<u64>,
    /// Worlds stepped side by side.
    pub worlds: usize,
    /// Drones per world.
    pub drones: usize,
    /// Terrain difficulty, 1..10.
    pub difficulty: u8,
    /// The radio on (the paper's MAC) or off (MA: inboxes always empty).
    pub communication: bool,
    /// Decision steps per episode.
    pub episode_steps: u64,
    /// The station's least distance to any tree, m (the paper's world: 100); a curriculum
    /// changes it between episodes with [`VecEnv::set_curriculum`].
    pub station_clearance_m: f64,
    /// How high above the pad a seedless drone is serviced, m (the paper's world: 3); a
    /// curriculum changes it between episodes with [`VecEnv::set_curriculum`].
    pub service_max_agl_m: f64,
    /// A drone that runs out of energy or crashes is replaced by a fresh one on the pad,
    /// which its agent brings up and takes off again (as a spare drone would be). Off, it
    /// stays down until the episode ends, as in SITL, and its agent sits the episode out.
    pub respawn: bool,
    /// The observation layout of the vectors returned.
    pub layout: Layout,
}

impl Default for VecEnvConfig {
    fn default() -> Self {
        VecEnvConfig {
            seeds: vec![0],
            worlds: 1,
            drones: 10,
            difficulty: 5,
            communication: true,
            episode_steps: 5000,
            station_clearance_m: reforest_sim::world::STATION_TREE_CLEARANCE_M,
            service_max_agl_m: reforest_sim::world::STATION_SERVICE_MAX_AGL_M,
            respawn: true,
            layout: Layout::PaperV1,
        }
    }
}

/// One world's flight stacks.
#[derive(Debug)]
struct Slot {
    /// Which world this is (`w`).
    index: usize,
    stacks: Stacks,
    episodes: u64,
    /// Seeds released in the episodes that ended.
    ended_drops: u64,
    /// Who was asked to decide by the last reset or step, per drone.
    asked: Vec<bool>,
    /// The next episode's world when it is on another seed, fetched on its own thread while
    /// this episode flies: a world not yet in the cache takes about half a second to
    /// generate, and with 16 worlds on 100 seeds it would otherwise stall the rollout for 7 s
    /// every episode of the first lap.
    next: Option<Prefetch>,
    /// Its share of the `final_*` buffers holds an ended episode's last observations.
    wrote_last: bool,
}

#[derive(Debug)]
struct Prefetch {
    cfg: WorldConfig,
    world: JoinHandle<Arc<World>>,
}

/// The batched training env.
#[derive(Debug)]
pub struct VecEnv {
    cfg: VecEnvConfig,
    slots: Vec<Slot>,
    /// Threads the worlds are stepped on.
    threads: usize,
    /// Every world generated, for the episodes that come back to its seed.
    worlds: Arc<WorldCache>,
}

/// What the env returns, for every agent: `camera` agents x 256, `vector` agents x the
/// layout's length (30 for `paper-v1`, 48 for `paper-v2`), and one value per agent
/// (`active`: whether it decides on these observations).
#[derive(Debug, Clone, PartialEq)]
pub struct Buffers {
    /// Camera frames, 0..1, row 0 forward.
    pub camera: Vec<f32>,
    /// Vectors in `layout`.
    pub vector: Vec<f32>,
    /// The layout of `vector`.
    pub layout: Layout,
    /// Whether the agent decides on its observation (zeros when not).
    pub active: Vec<bool>,
    /// The step's reward.
    pub reward: Vec<f32>,
    /// The drone ran out of energy or crashed on this step.
    pub terminated: Vec<bool>,
    /// The world's episode ended on this step (the observation is the next one's first;
    /// the episode's last is in the `final_*` buffers).
    pub truncated: Vec<bool>,
    /// The shaping potentials of the state the observation describes, agents x
    /// [`Potential::ALL`] (agent-major), for potential-based shaping; the reward never
    /// includes them.
    pub potentials: Vec<f32>,
    /// For the agents of a world whose episode the last step truncated: the episode's last
    /// camera frame, vector, decision flag and potentials, as `camera`, `vector`, `active`
    /// and `potentials` would have held them had the episode gone on (a trainer bootstraps
    /// the value of the state it did not reach the end of). Zeros and `false` for every other
    /// agent.
    pub final_camera: Vec<f32>,
    /// See [`Buffers::final_camera`].
    pub final_vector: Vec<f32>,
    /// See [`Buffers::final_camera`].
    pub final_active: Vec<bool>,
    /// See [`Buffers::final_camera`].
    pub final_potentials: Vec<f32>,
}

/// The shaping potentials the env reports for every agent, in the order of
/// [`Potential::ALL`] (`reforest_sim`'s `Env::*_potential`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Potential {
    /// `planting_potential`: 1 next to a tree, falling to 0 at 200 m.
    Planting,
    /// `homing_potential`: 0 with a seed, rising toward the station without one.
    Homing,
    /// `energy_potential`: the battery's charge.
    Energy,
    /// `homeward_potential`: 0 with a seed, from -1 far away to 0 on the station without one.
    Homeward,
    /// `pad_potential`: 1 in the service zone, falling to 0 away from and above the pad.
    Pad,
}

impl Potential {
    /// Every potential, in the order of [`Buffers::potentials`]'s columns.
    pub const ALL: [Potential; 5] = [
        Potential::Planting,
        Potential::Homing,
        Potential::Energy,
        Potential::Homeward,
        Potential::Pad,
    ];

    /// The column's name, as the Python binding lists it.
    pub const fn name(self) -> &'static str {
        match self {
            Potential::Planting => "planting",
            Potential::Homing => "homing",
            Potential::Energy => "energy",
            Potential::Homeward => "homeward",
            Potential::Pad => "pad",
        }
    }

    fn of(self, env: &Env, i: usize) -> f64 {
        match self {
            Potential::Planting => env.planting_potential(i),
            Potential::Homing => env.homing_potential(i),
            Potential::Energy => env.energy_potential(i),
            Potential::Homeward => env.homeward_potential(i),
            Potential::Pad => env.pad_potential(i),
        }
    }
}

impl Buffers {
    /// Zeroed buffers for `agents` agents, `paper-v1` vectors.
    pub fn new(agents: usize) -> Buffers {
        Buffers::with_layout(agents, Layout::PaperV1)
    }

    /// Zeroed buffers for `agents` agents, vectors in `layout`.
    pub fn with_layout(agents: usize, layout: Layout) -> Buffers {
        Buffers {
            camera: vec![0.0; agents * IMAGE_BYTES],
            vector: vec![0.0; agents * layout.vector_len()],
            layout,
            active: vec![false; agents],
            reward: vec![0.0; agents],
            terminated: vec![false; agents],
            truncated: vec![false; agents],
            potentials: vec![0.0; agents * Potential::ALL.len()],
            final_camera: vec![0.0; agents * IMAGE_BYTES],
            final_vector: vec![0.0; agents * layout.vector_len()],
            final_active: vec![false; agents],
            final_potentials: vec![0.0; agents * Potential::ALL.len()],
        }
    }

    /// One potential of every agent (a column of [`Buffers::potentials`]).
    pub fn potential(&self, kind: Potential) -> Vec<f32> {
        self.potentials
            .chunks(Potential::ALL.len())
            .map(|p| p[kind as usize])
            .collect()
    }

    /// The scripted baseline's actions for these observations, into `continuous` (agents x 3,
    /// -1..1) and `discrete` (agents x 2): a teacher, and the benchmark's pilot.
    ///
    /// # Panics
    /// If the action buffers do not hold one action per agent.
    pub fn scripted_actions(&self, continuous: &mut [f32], discrete: &mut [i64]) {
        let n = self.active.len();
        assert!(continuous.len() == 3 * n && discrete.len() == 2 * n);
        let len = self.layout.vector_len();
        let obs: Vec<Observation> = (0..n)
            .map(|k| {
                Observation::from_vector(
                    self.layout,
                    &self.vector[k * len..(k + 1) * len],
                    &self.camera[k * IMAGE_BYTES..(k + 1) * IMAGE_BYTES],
                )
            })
            .collect();
        let mut acts = Vec::with_capacity(n);
        ScriptedPolicy::default()
            .act(&obs, &mut acts)
            .expect("the scripted baseline always acts");
        for (k, a) in acts.iter().enumerate() {
            continuous[3 * k..3 * k + 3].copy_from_slice(&a.continuous);
            discrete[2 * k] = i64::from(a.drop_seed);
            discrete[2 * k + 1] = i64::from(a.save_location);
        }
    }

    /// Each world's share, `drones` agents each.
    fn per_world(&mut self, drones: usize) -> impl Iterator<Item = Out<'_>> {
        let layout = self.layout;
        let now = frames(
            [&mut self.camera, &mut self.vector, &mut self.potentials],
            &mut self.active,
            drones,
            layout,
        );
        let last = frames(
            [
                &mut self.final_camera,
                &mut self.final_vector,
                &mut self.final_potentials,
            ],
            &mut self.final_active,
            drones,
            layout,
        );
        now.zip(last)
            .zip(self.reward.chunks_mut(drones))
            .zip(self.terminated.chunks_mut(drones))
            .zip(self.truncated.chunks_mut(drones))
            .map(|((((now, last), reward), terminated), truncated)| Out {
                now,
                last,
                reward,
                terminated,
                truncated,
            })
    }
}

/// Each world's [`Frame`] of one set of observation buffers ([camera, vector, potentials]
/// and the decision flags), `drones` agents each.
fn frames<'a>(
    [camera, vector, potentials]: [&'a mut Vec<f32>; 3],
    active: &'a mut [bool],
    drones: usize,
    layout: Layout,
) -> impl Iterator<Item = Frame<'a>> {
    camera
        .chunks_mut(drones * IMAGE_BYTES)
        .zip(vector.chunks_mut(drones * layout.vector_len()))
        .zip(active.chunks_mut(drones))
        .zip(potentials.chunks_mut(drones * Potential::ALL.len()))
        .map(move |(((camera, vector), active), potentials)| Frame {
            camera,
            vector,
            active,
            potentials,
            layout,
        })
}

/// What one world's agents observe: drone `i`'s values at index `i` (times the per-agent
/// length).
struct Frame<'a> {
    camera: &'a mut [f32],
    vector: &'a mut [f32],
    active: &'a mut [bool],
    potentials: &'a mut [f32],
    layout: Layout,
}

impl Frame<'_> {
    /// Zeros, no one deciding.
    fn clear(&mut self) {
        self.camera.fill(0.0);
        self.vector.fill(0.0);
        self.active.fill(false);
        self.potentials.fill(0.0);
    }
}

/// One world's share of the caller's buffers: the observations the step returns (`now`),
/// the last of an episode it truncated (`last`), and the step's reward and flags.
struct Out<'a> {
    now: Frame<'a>,
    last: Frame<'a>,
    reward: &'a mut [f32],
    terminated: &'a mut [bool],
    truncated: &'a mut [bool],
}

impl Slot {
    /// The scenario of world `index`'s first episode.
    fn scenario(cfg: &VecEnvConfig, index: usize) -> Result<ScenarioConfig, ConfigError> {
        let mut sc = ScenarioConfig::default();
        sc.world.seed = seed_for(cfg, index, 0);
        sc.world.difficulty = cfg.difficulty;
        sc.world.station_clearance_m = cfg.station_clearance_m;
        sc.drones.count = cfg.drones;
        sc.radio.enabled = cfg.communication;
        sc.episode.steps = cfg.episode_steps;
        sc.episode.respawn = cfg.respawn;
        sc.episode.service_max_agl_m = cfg.service_max_agl_m;
        sc.validate()?;
        Ok(sc)
    }

    fn new(cfg: &VecEnvConfig, index: usize, worlds: &WorldCache) -> Result<Slot, ConfigError> {
        let sc = Slot::scenario(cfg, index)?;
        let world = worlds.get(&sc.world);
        let env = Env::with_world(sc, world)?;
        Ok(Slot {
            index,
            stacks: Stacks::new(env, Link::Values),
            episodes: 0,
            ended_drops: 0,
            asked: vec![false; cfg.drones],
            next: None,
            wrote_last: false,
        })
    }

    /// Starts the next episode on its seed: a fresh world state, freshly powered-up stacks;
    /// and starts generating the world of the episode after.
    fn restart(&mut self, cfg: &VecEnvConfig, worlds: &Arc<WorldCache>) -> Result<(), ConfigError> {
        let seed = seed_for(cfg, self.index, self.episodes);
        let next_seed = seed_for(cfg, self.index, self.episodes + 1);
        self.ended_drops += self.drops_now();
        let env = self.stacks.fleet_mut().env_mut();
        let world_of = |seed: u64| -> Result<WorldConfig, ConfigError> {
            let mut w = env.world_config_for(seed, cfg.difficulty)?;
            w.station_clearance_m = cfg.station_clearance_m;
            Ok(w)
        };
        let (wanted, after) = (world_of(seed)?, world_of(next_seed)?);
        match self.next.take() {
            Some(p) if p.cfg == wanted => {
                let world = p.world.join().expect("world generation panicked");
                env.reset_with(p.cfg, world);
            }
            _ if env.config().world == wanted => env.restart(),
            _ => env.reset_with(wanted.clone(), worlds.get(&wanted)),
        }
        if after != wanted {
            let (of, cache) = (after.clone(), worlds.clone());
            self.next = Some(Prefetch {
                cfg: after,
                world: std::thread::spawn(move || cache.get(&of)),
            });
        }
        env.set_service_max_agl_m(cfg.service_max_agl_m)?;
        self.stacks.power_up();
        self.episodes += 1;
        Ok(())
    }

    fn drops_now(&self) -> u64 {
        self.stacks.env().counters().iter().map(|c| c.drops).sum()
    }

    /// The vehicles report the last step to their agents; each agent that lets the policy fly
    /// writes its observation and is marked active, the others write zeros.
    fn observe(&mut self, out: &mut Frame<'_>) {
        self.stacks.sense();
        for i in 0..self.asked.len() {
            let o = match self.stacks.observe(i) {
                Some(Ok(o)) => Some(o),
                _ => None,
            };
            self.asked[i] = o.is_some();
            out.active[i] = o.is_some();
            let row = &mut out.potentials[i * Potential::ALL.len()..][..Potential::ALL.len()];
            for (p, kind) in row.iter_mut().zip(Potential::ALL) {
                *p = kind.of(self.stacks.env(), i) as f32;
            }
            write_obs(&o.unwrap_or_default(), i, out);
        }
    }

    /// One decision step: the agents the last call asked fly `continuous` / `discrete`
    /// (this world's share), the others their own bring-up; the fleet steps; the next
    /// observations, rewards and flags go to `out`, and when the episode ends, its last
    /// observations to `out.last` before the next episode's first go to `out.now`.
    fn step(
        &mut self,
        cfg: &VecEnvConfig,
        worlds: &Arc<WorldCache>,
        continuous: &[f32],
        discrete: &[i64],
        out: &mut Out<'_>,
    ) -> Result<(), ConfigError> {
        for i in 0..self.asked.len() {
            // Clamped and sanitised once, by the agent's setpoint scaling.
            let action = self.asked[i].then(|| PolicyAction {
                continuous: [
                    continuous[3 * i],
                    continuous[3 * i + 1],
                    continuous[3 * i + 2],
                ],
                drop_seed: discrete[2 * i] == 1,
                save_location: discrete[2 * i + 1] == 1,
            });
            self.stacks.answer(i, action.as_ref());
        }
        for (i, outcome) in self.stacks.step().iter().enumerate() {
            out.reward[i] = outcome.reward as f32;
            out.terminated[i] = outcome.terminal.is_some();
        }
        if cfg.respawn {
            for i in 0..self.asked.len() {
                if out.terminated[i] {
                    self.stacks.power_up_drone(i);
                }
            }
        }
        let episode_done = self.stacks.env().episode_done();
        out.truncated.fill(episode_done);
        if self.wrote_last {
            out.last.clear();
            self.wrote_last = false;
        }
        if episode_done {
            // The stacks are replaced by the restart, so sensing the last step once more
            // here changes nothing the next episode flies.
            self.observe(&mut out.last);
            self.wrote_last = true;
            self.restart(cfg, worlds)?;
        }
        self.observe(&mut out.now);
        Ok(())
    }
}

/// World `w`'s seed in its episode `episode`: the list visited in sequence by all worlds.
fn seed_for(cfg: &VecEnvConfig, w: usize, episode: u64) -> u64 {
    let k = (episode as usize).wrapping_mul(cfg.worlds).wrapping_add(w);
    cfg.seeds[k % cfg.seeds.len()]
}

impl VecEnv {
    /// Generates the first world of every slot; the worlds step on up to two threads (the
    /// machine's cores, at most two: the trainer's own work waits for the step).
    pub fn new(cfg: VecEnvConfig) -> Result<VecEnv, ConfigError> {
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get().min(2));
        Self::with_threads(cfg, threads)
    }

    /// As [`VecEnv::new`] on `threads` threads (at least one). The results do not depend on
    /// it: every world steps alone.
    pub fn with_threads(cfg: VecEnvConfig, threads: usize) -> Result<VecEnv, ConfigError> {
        if cfg.seeds.is_empty() || cfg.worlds == 0 || cfg.drones == 0 {
            return Err(ConfigError::OutOfRange {
                field: "seeds / worlds / drones",
                value: format!(
                    "{} seeds, {} worlds, {} drones",
                    cfg.seeds.len(),
                    cfg.worlds,
                    cfg.drones
                ),
                expected: "at least one of each",
            });
        }
        let threads = threads.max(1);
        let worlds = Arc::new(WorldCache::new(CACHED_WORLDS));
        // The first worlds, generated on the env's threads (64 worlds take half a minute on
        // one core).
        let firsts = (0..cfg.worlds)
            .map(|w| Slot::scenario(&cfg, w).map(|sc| sc.world))
            .collect::<Result<Vec<_>, _>>()?;
        let share = firsts.len().div_ceil(threads);
        std::thread::scope(|s| {
            for part in firsts.chunks(share) {
                let cache = &worlds;
                s.spawn(move || part.iter().for_each(|w| drop(cache.get(w))));
            }
        });
        let slots = (0..cfg.worlds)
            .map(|w| Slot::new(&cfg, w, &worlds))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(VecEnv {
            cfg,
            slots,
            threads,
            worlds,
        })
    }

    /// The settings.
    pub fn config(&self) -> &VecEnvConfig {
        &self.cfg
    }

    /// The world of every episode that starts from now on: terrain `difficulty` (1..10), the
    /// station's least distance to any tree (0..300 m; the paper's 100) and how high above
    /// the pad a seedless drone is serviced (0..100 m; the paper's world 3). A trainer's
    /// curriculum calls it as the run progresses; the episodes under way fly on.
    pub fn set_curriculum(
        &mut self,
        difficulty: u8,
        station_clearance_m: f64,
        service_max_agl_m: f64,
    ) -> Result<(), ConfigError> {
        let mut check = ScenarioConfig::default();
        check.world.difficulty = difficulty;
        check.world.station_clearance_m = station_clearance_m;
        check.episode.service_max_agl_m = service_max_agl_m;
        check.validate()?;
        self.cfg.difficulty = difficulty;
        self.cfg.station_clearance_m = station_clearance_m;
        self.cfg.service_max_agl_m = service_max_agl_m;
        Ok(())
    }

    /// What the world cache has done: worlds reused, stations moved, worlds generated.
    pub fn world_counts(&self) -> CacheCounts {
        self.worlds.counts()
    }

    /// Threads the worlds step on.
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Agents in all worlds.
    pub fn num_agents(&self) -> usize {
        self.cfg.worlds * self.cfg.drones
    }

    /// The seed world `w` currently flies.
    pub fn seed_of(&self, w: usize) -> u64 {
        self.slots[w].stacks.env().world().seed
    }

    /// Every world's counters (the paper's metrics), world by world.
    pub fn counters(&self) -> Vec<&[reforest_sim::world::env::DroneCounters]> {
        self.slots
            .iter()
            .map(|s| s.stacks.env().counters())
            .collect()
    }

    /// Seeds released in every world since this env was made, over all episodes.
    pub fn drops_total(&self) -> u64 {
        self.slots
            .iter()
            .map(|s| s.ended_drops + s.drops_now())
            .sum()
    }

    /// Restarts every world on its next seed and writes the first observations, and which
    /// agents are to decide on them (none right after power-up: the agents bring their
    /// vehicles up first).
    ///
    /// # Panics
    /// If `out` is not sized for this env's agents (a caller bug).
    pub fn reset(&mut self, out: &mut Buffers) -> Result<(), ConfigError> {
        self.check(out);
        for (slot, mut share) in self.slots.iter_mut().zip(out.per_world(self.cfg.drones)) {
            share.last.clear();
            slot.wrote_last = false;
            slot.restart(&self.cfg, &self.worlds)?;
            slot.observe(&mut share.now);
        }
        Ok(())
    }

    fn check(&self, out: &Buffers) {
        let n = self.num_agents();
        assert!(
            out.camera.len() == n * IMAGE_BYTES && out.final_camera.len() == n * IMAGE_BYTES,
            "camera buffers: agents x 256"
        );
        let len = self.cfg.layout.vector_len();
        assert!(
            out.layout == self.cfg.layout
                && out.vector.len() == n * len
                && out.final_vector.len() == n * len,
            "vector buffers: agents x the layout's length"
        );
        let pot = n * Potential::ALL.len();
        assert!(
            [
                &out.active,
                &out.final_active,
                &out.terminated,
                &out.truncated
            ]
            .iter()
            .all(|b| b.len() == n)
                && out.reward.len() == n
                && out.potentials.len() == pot
                && out.final_potentials.len() == pot,
            "one flag, reward and row of potentials per agent"
        );
    }

    /// One decision step of every world: `continuous` is agents x 3, `discrete` agents x 2,
    /// read for the agents the last call marked active; the results go to `out`.
    ///
    /// # Panics
    /// If a buffer has the wrong length (a caller bug).
    pub fn step(
        &mut self,
        continuous: &[f32],
        discrete: &[i64],
        out: &mut Buffers,
    ) -> Result<(), ConfigError> {
        let n = self.num_agents();
        assert_eq!(continuous.len(), n * 3, "continuous actions: agents x 3");
        assert_eq!(discrete.len(), n * 2, "discrete actions: agents x 2");
        self.check(out);
        let d = self.cfg.drones;
        let mut jobs: Vec<Job<'_>> = self
            .slots
            .iter_mut()
            .zip(continuous.chunks(3 * d).zip(discrete.chunks(2 * d)))
            .zip(out.per_world(d))
            .map(|((slot, (continuous, discrete)), out)| Job {
                slot,
                continuous,
                discrete,
                out,
            })
            .collect();
        let (cfg, worlds) = (&self.cfg, &self.worlds);
        let run = |jobs: &mut [Job<'_>]| {
            jobs.iter_mut().try_for_each(|j| {
                j.slot
                    .step(cfg, worlds, j.continuous, j.discrete, &mut j.out)
            })
        };
        if self.threads < 2 || jobs.len() < 2 {
            return run(&mut jobs);
        }
        let half = jobs.len() / 2;
        let (first, second) = jobs.split_at_mut(half);
        std::thread::scope(|s| {
            let other = s.spawn(|| run(second));
            let here = run(first);
            let there = other.join().expect("a world's step panicked");
            here.and(there)
        })
    }
}

/// One world's step: its slot, its actions and its share of the outputs.
struct Job<'a> {
    slot: &'a mut Slot,
    continuous: &'a [f32],
    discrete: &'a [i64],
    out: Out<'a>,
}

fn write_obs(o: &Observation, k: usize, out: &mut Frame<'_>) {
    out.camera[k * IMAGE_BYTES..(k + 1) * IMAGE_BYTES].copy_from_slice(&o.camera);
    let len = out.layout.vector_len();
    o.write_vector(out.layout, &mut out.vector[k * len..(k + 1) * len]);
}

#[cfg(test)]
mod tests {
    use super::*;
    use reforest_agent::observation::feature;
    use reforest_agent::observation::{CURRENT_FRAME, HEIGHT_SCALE_M, VECTOR_LEN};

    fn small() -> VecEnvConfig {
        VecEnvConfig {
            seeds: vec![3, 4, 5],
            worlds: 2,
            drones: 3,
            difficulty: 3,
            communication: true,
            episode_steps: 400,
            ..Default::default()
        }
    }

    /// Feature `f` of the current frame in agent `k`'s vector.
    fn now(b: &Bufs, k: usize, f: usize) -> f32 {
        b.vector[k * VECTOR_LEN + CURRENT_FRAME + f]
    }

    type Bufs = Buffers;

    /// Test conveniences over the env's own buffers.
    trait Drive {
        fn reset(&mut self, env: &mut VecEnv);
        fn step(&mut self, env: &mut VecEnv, cont: &[f32], disc: &[i64]);
        fn hash(&self) -> u64;
    }

    impl Drive for Buffers {
        fn reset(&mut self, env: &mut VecEnv) {
            env.reset(self).expect("reset");
        }

        fn step(&mut self, env: &mut VecEnv, cont: &[f32], disc: &[i64]) {
            env.step(cont, disc, self).expect("step");
        }

        /// A hash of everything the last step returned.
        fn hash(&self) -> u64 {
            let mut h = 0u64;
            for v in self.vector.iter().chain(&self.camera).chain(&self.reward) {
                h = h.rotate_left(5) ^ u64::from(v.to_bits());
            }
            self.active
                .iter()
                .fold(h, |h, &a| h.rotate_left(1) ^ u64::from(a))
        }
    }

    /// Every agent flies `action` for `steps` steps; the hashes of what each step returned.
    fn run(env: &mut VecEnv, b: &mut Bufs, steps: usize, action: [f32; 3]) -> Vec<u64> {
        let n = env.num_agents();
        let cont: Vec<f32> = (0..n).flat_map(|_| action).collect();
        let disc = vec![0i64; 2 * n];
        (0..steps)
            .map(|_| {
                b.step(env, &cont, &disc);
                b.hash()
            })
            .collect()
    }

    /// A one-world env of `small()`'s drones on `seeds`, `episode_steps` long, just reset.
    fn one_world(seeds: Vec<u64>, episode_steps: u64) -> (VecEnv, Bufs) {
        let cfg = VecEnvConfig {
            seeds,
            worlds: 1,
            episode_steps,
            ..small()
        };
        let mut env = VecEnv::new(cfg).expect("valid");
        let mut b = Bufs::new(env.num_agents());
        b.reset(&mut env);
        (env, b)
    }

    /// Steps with hovering actions until every agent decides; the steps it took.
    fn until_all_active(env: &mut VecEnv, b: &mut Bufs) -> usize {
        for s in 1..=400 {
            run(env, b, 1, [0.0; 3]);
            if b.active.iter().all(|&a| a) {
                return s;
            }
        }
        panic!("not every agent was flying after 40 s: {:?}", b.active);
    }

    #[test]
    fn the_policy_decides_once_the_agent_has_taken_off_as_in_sitl() {
        let mut env = VecEnv::new(small()).expect("valid");
        let mut b = Bufs::new(env.num_agents());
        b.reset(&mut env);
        assert!(
            b.active.iter().all(|&a| !a),
            "just powered up: the agents bring their vehicles up first"
        );
        assert!(b.vector.iter().chain(&b.camera).all(|&v| v == 0.0));
        let steps = until_all_active(&mut env, &mut b);
        // Bring-up (streams, GUIDED, arm) and the autopilot's take-off to 20 m at 2.5 m/s.
        assert!((50..300).contains(&steps), "flying after {steps} steps");
        for k in 0..env.num_agents() {
            let agl_m = now(&b, k, feature::AGL) * HEIGHT_SCALE_M;
            assert!((18.0..22.0).contains(&agl_m), "agent {k} at {agl_m} m");
            assert_eq!(now(&b, k, feature::HAS_SEED), 1.0, "holding a seed");
            let cam = &b.camera[k * IMAGE_BYTES..(k + 1) * IMAGE_BYTES];
            assert!(cam.iter().any(|&p| p > 0.0), "agent {k}: a camera frame");
        }
        // A climb action climbs: the setpoint reaches the vehicle.
        run(&mut env, &mut b, 30, [0.0, 0.0, 1.0]);
        for k in 0..env.num_agents() {
            let agl_m = now(&b, k, feature::AGL) * HEIGHT_SCALE_M;
            assert!(agl_m > 25.0, "agent {k} climbed for 3 s: {agl_m} m");
        }
    }

    #[test]
    fn actions_of_agents_not_asked_are_ignored() {
        let mut a = VecEnv::new(small()).expect("valid");
        let mut b = VecEnv::new(small()).expect("valid");
        let (mut ba, mut bb) = (Bufs::new(a.num_agents()), Bufs::new(b.num_agents()));
        ba.reset(&mut a);
        bb.reset(&mut b);
        // Before take-off one env is told to climb and drop, the other nothing.
        let n = a.num_agents();
        let wild: Vec<f32> = (0..n).flat_map(|_| [1.0, 1.0, 1.0]).collect();
        let drop = vec![1i64; 2 * n];
        for _ in 0..40 {
            ba.step(&mut a, &wild, &drop);
            run(&mut b, &mut bb, 1, [0.0; 3]);
            assert!(ba.active.iter().all(|&x| !x), "still in bring-up");
            assert_eq!(ba.hash(), bb.hash());
        }
    }

    #[test]
    fn the_same_config_gives_the_same_bits_and_seeds_go_in_sequence() {
        let cfg = VecEnvConfig {
            episode_steps: 40,
            ..small()
        };
        let mut a = VecEnv::new(cfg.clone()).expect("valid");
        let mut b = VecEnv::new(cfg).expect("valid");
        let (mut ba, mut bb) = (Bufs::new(a.num_agents()), Bufs::new(b.num_agents()));
        ba.reset(&mut a);
        bb.reset(&mut b);
        assert_eq!((a.seed_of(0), a.seed_of(1)), (3, 4));
        let ha = run(&mut a, &mut ba, 45, [0.5, 0.1, 1.0]);
        let hb = run(&mut b, &mut bb, 45, [0.5, 0.1, 1.0]);
        assert_eq!(ha, hb);
        // Episodes of 40 steps: step 40 truncated everyone; the worlds moved on in sequence.
        assert!(ba.truncated.iter().all(|&t| !t), "step 45 is mid-episode");
        assert_eq!(
            (a.seed_of(0), a.seed_of(1)),
            (5, 3),
            "episode 2 of world 0 takes the third seed, world 1 wraps to the first"
        );
    }

    /// A truncated episode's last observations are what the env would have returned had it
    /// gone on: the same world with longer episodes returns them on that step. They are there
    /// for that step only.
    #[test]
    fn a_truncation_hands_back_the_ended_episodes_last_observations() {
        let (mut short, mut bs) = one_world(vec![3, 4], 150);
        let (mut long, mut bl) = one_world(vec![3, 4], 400);
        let action = [0.6, 0.2, 0.3];
        let (hs, hl) = (
            run(&mut short, &mut bs, 149, action),
            run(&mut long, &mut bl, 149, action),
        );
        assert_eq!(hs, hl, "the same flight until the short episode ends");
        assert!(bs.final_active.iter().all(|&a| !a) && bs.final_camera.iter().all(|&v| v == 0.0));
        run(&mut short, &mut bs, 1, action);
        run(&mut long, &mut bl, 1, action);
        assert!(bs.truncated.iter().all(|&t| t) && bl.truncated.iter().all(|&t| !t));
        assert!(
            bl.active.iter().all(|&a| a),
            "every agent flying at step 150"
        );
        assert_eq!(
            (&bs.final_camera, &bs.final_vector),
            (&bl.camera, &bl.vector)
        );
        assert_eq!(
            (&bs.final_active, &bs.final_potentials),
            (&bl.active, &bl.potentials)
        );
        assert_ne!(
            bs.vector, bl.vector,
            "the returned observation is the next episode's"
        );
        assert!(
            bs.active.iter().all(|&a| !a),
            "its agents bring their vehicles up first"
        );
        run(&mut short, &mut bs, 1, action);
        assert!(
            bs.final_active.iter().all(|&a| !a)
                && bs
                    .final_camera
                    .iter()
                    .chain(&bs.final_vector)
                    .all(|&v| v == 0.0)
                && bs.final_potentials.iter().all(|&v| v == 0.0),
            "cleared on the step after"
        );
    }

    /// Flying into the ground at full speed: the drone crashes; with respawn a fresh one
    /// comes up on the pad and flies again, without it the agent sits the episode out.
    #[test]
    fn a_crashed_drone_is_replaced_by_a_fresh_one_or_stays_down() {
        for respawn in [true, false] {
            let cfg = VecEnvConfig {
                worlds: 1,
                drones: 2,
                episode_steps: 2000,
                respawn,
                ..small()
            };
            let mut env = VecEnv::new(cfg).expect("valid");
            let mut b = Bufs::new(env.num_agents());
            b.reset(&mut env);
            until_all_active(&mut env, &mut b);
            let mut crashed = false;
            for _ in 0..300 {
                run(&mut env, &mut b, 1, [1.0, 0.0, -1.0]);
                crashed |= b.terminated.iter().any(|&t| t);
                if crashed {
                    break;
                }
            }
            assert!(crashed, "a full-speed descent crashes");
            let flies_again = (0..300).any(|_| {
                run(&mut env, &mut b, 1, [0.0; 3]);
                b.active.iter().all(|&a| a)
            });
            assert_eq!(flies_again, respawn, "respawn {respawn}");
        }
    }

    /// The curriculum's world takes over at each world's next episode: a station nearer the
    /// trees, the same seed's terrain.
    #[test]
    fn the_curriculum_moves_the_station_nearer_the_forest_from_the_next_episode() {
        let (mut env, mut b) = one_world(vec![3], 20);
        let clearance = |e: &VecEnv| {
            let w = e.slots[0].stacks.env().world();
            let s = w.station.pos_enu_m;
            w.trees.nearest_within_m(s.x, s.y, 1000.0)
        };
        let far = clearance(&env);
        assert!(
            far >= 100.0,
            "the paper's station: {far} m from the nearest tree"
        );
        let paper = reforest_sim::world::STATION_SERVICE_MAX_AGL_M;
        assert!(env.set_curriculum(3, 301.0, paper).is_err(), "out of range");
        env.set_curriculum(3, 20.0, paper).expect("in range");
        run(&mut env, &mut b, 10, [0.0; 3]);
        assert_eq!(clearance(&env), far, "the episode under way flies on");
        run(&mut env, &mut b, 10, [0.0; 3]);
        let near = clearance(&env);
        assert!(
            (20.0..far).contains(&near),
            "next episode: {near} m (was {far})"
        );
        let counts = env.world_counts();
        assert_eq!(
            (counts.generated, counts.moved),
            (1, 1),
            "the land is generated once; the curriculum moves its station"
        );
    }

    /// A seedless drone hovering over the pad is serviced once the curriculum's ceiling is
    /// above it, from the next episode on; at the paper's 3 m it is not.
    #[test]
    fn the_curriculum_services_a_drone_hovering_above_the_pad_from_the_next_episode() {
        let (mut env, mut b) = one_world(vec![3], 200);
        assert!(env.set_curriculum(5, 100.0, 100.5).is_err(), "out of range");
        // One episode: bring-up (the take-off to 20 m), then each drone with a seed drops it
        // where it hovers, over the pad. Returns the seeds released.
        let episode = |env: &mut VecEnv, b: &mut Buffers| {
            let n = env.num_agents();
            let (c, mut d) = (vec![0.0f32; 3 * n], vec![0i64; 2 * n]);
            let before = env.drops_total();
            for _ in 0..200 {
                for i in 0..n {
                    d[2 * i] = i64::from(b.active[i] && now(b, i, feature::HAS_SEED) > 0.5);
                }
                env.step(&c, &d, b).expect("steps");
                if b.truncated[0] {
                    break;
                }
            }
            env.drops_total() - before
        };
        let n = env.num_agents() as u64;
        assert_eq!(
            episode(&mut env, &mut b),
            n,
            "one drop each: never serviced 20 m up"
        );
        env.set_curriculum(5, 100.0, 30.0).expect("in range");
        assert_eq!(
            episode(&mut env, &mut b),
            n,
            "the episode under way flies on"
        );
        let drops = episode(&mut env, &mut b);
        assert!(
            drops > 10 * n,
            "serviced 20 m up under a 30 m ceiling, so dropping again: {drops} drops"
        );
    }

    #[test]
    fn a_seed_flown_again_reuses_its_world() {
        let (mut env, mut b) = one_world(vec![3, 4], 20);
        let mut flown = vec![env.seed_of(0)];
        for _ in 0..3 {
            run(&mut env, &mut b, 20, [0.5, 0.1, 0.0]);
            flown.push(env.seed_of(0));
        }
        assert_eq!(flown, [3, 4, 3, 4]);
        let counts = env.world_counts();
        assert_eq!(counts.generated, 2, "one world per seed: {counts:?}");
        assert!(
            counts.hits >= 2,
            "the second lap is the cache's: {counts:?}"
        );
        // The world of the second lap is the one a fresh env generates for that seed.
        let (fresh, _) = one_world(vec![4], small().episode_steps);
        let world = |e: &VecEnv| e.slots[0].stacks.env().world().hash();
        assert_eq!(world(&env), world(&fresh));
    }

    #[test]
    fn one_thread_or_two_the_same_bits() {
        let cfg = VecEnvConfig {
            worlds: 3,
            ..small()
        };
        let mut one = VecEnv::with_threads(cfg.clone(), 1).expect("valid");
        let mut two = VecEnv::with_threads(cfg, 2).expect("valid");
        let (mut b1, mut b2) = (Bufs::new(one.num_agents()), Bufs::new(two.num_agents()));
        b1.reset(&mut one);
        b2.reset(&mut two);
        let h1 = run(&mut one, &mut b1, 200, [0.7, -0.2, 0.1]);
        let h2 = run(&mut two, &mut b2, 200, [0.7, -0.2, 0.1]);
        assert_eq!(h1, h2);
        assert!(b1.active.iter().any(|&a| a), "some flew");
    }

    #[test]
    fn a_world_generated_ahead_starts_its_episode_as_a_fresh_one_would() {
        // World 0 flies seed 3, then seed 5, whose world is generated while seed 3 flies.
        let mut env = VecEnv::new(small()).expect("valid");
        let mut b = Bufs::new(env.num_agents());
        b.reset(&mut env);
        run(&mut env, &mut b, 400, [0.5, 0.1, 0.0]);
        assert!(b.truncated.iter().all(|&t| t), "step 400 ends the episode");
        assert_eq!(env.seed_of(0), 5);
        // The same world generated at once, by a fresh env that starts on it.
        let cfg = VecEnvConfig {
            seeds: vec![5],
            worlds: 1,
            ..small()
        };
        let mut fresh = VecEnv::new(cfg).expect("valid");
        let mut f = Bufs::new(fresh.num_agents());
        f.reset(&mut fresh);
        let world_hash = |e: &VecEnv| e.slots[0].stacks.env().state_hash();
        assert_eq!(world_hash(&env), world_hash(&fresh));
        // And both fly on alike, into the policy's hands.
        let d = small().drones;
        until_all_active(&mut fresh, &mut f);
        for _ in 0..400 {
            run(&mut env, &mut b, 1, [0.0; 3]);
            if b.active[..d].iter().all(|&a| a) {
                break;
            }
        }
        assert_eq!(world_hash(&env), world_hash(&fresh));
        run(&mut env, &mut b, 5, [1.0, 0.2, 0.0]);
        run(&mut fresh, &mut f, 5, [1.0, 0.2, 0.0]);
        assert_eq!(b.vector[..d * VECTOR_LEN], f.vector[..]);
        assert_eq!(b.camera[..d * IMAGE_BYTES], f.camera[..]);
    }

    #[test]
    fn without_communication_the_inbox_stays_empty() {
        let inbox = |communication: bool| {
            let cfg = VecEnvConfig {
                communication,
                ..small()
            };
            let mut env = VecEnv::new(cfg).expect("valid");
            let mut b = Bufs::new(env.num_agents());
            b.reset(&mut env);
            until_all_active(&mut env, &mut b);
            let n = env.num_agents();
            let disc: Vec<i64> = (0..n).flat_map(|_| [0, 1]).collect(); // save every step
            let cont: Vec<f32> = (0..n).flat_map(|_| [0.0, 0.0, 0.5]).collect();
            for _ in 0..20 {
                b.step(&mut env, &cont, &disc);
            }
            (0..n)
                .map(|k| {
                    &b.vector[k * VECTOR_LEN + CURRENT_FRAME..]
                        [feature::INBOX_EAST..=feature::INBOX_UP]
                })
                .any(|v| v != [0.0; 3])
        };
        assert!(!inbox(false), "MA: nothing heard");
        assert!(inbox(true), "MAC: the saves reach the neighbours");
    }

    /// Seed 111's world, `drones` drones, one episode longer than any test, in `layout`:
    /// the env after its reset, its buffers, and zeroed action buffers.
    fn long_episode(drones: usize, layout: Layout) -> (VecEnv, Bufs, Vec<f32>, Vec<i64>) {
        let cfg = VecEnvConfig {
            seeds: vec![111],
            worlds: 1,
            drones,
            episode_steps: 100_000,
            layout,
            ..Default::default()
        };
        let mut env = VecEnv::new(cfg).expect("valid");
        let n = env.num_agents();
        let mut b = Bufs::with_layout(n, layout);
        b.reset(&mut env);
        (env, b, vec![0.0; 3 * n], vec![0; 2 * n])
    }

    #[test]
    fn paper_v2_carries_paper_v1_and_the_messages_apart() {
        use reforest_agent::observation::{CURRENT_FRAME, FRAME_FEATURES, feature, v2};
        let (mut one, mut b1, mut cont, mut disc) = long_episode(6, Layout::PaperV1);
        let (mut two, mut b2, _, _) = long_episode(6, Layout::PaperV2);
        let n = one.num_agents();
        let (mut heard, mut checked) = (0, 0);
        for _ in 0..3000 {
            b1.scripted_actions(&mut cont, &mut disc);
            // The pilot saves its location now and then, so that the radio has something.
            for k in 0..n {
                disc[2 * k + 1] = i64::from(k % 2 == 0);
            }
            let (c2, d2) = (cont.clone(), disc.clone());
            b1.step(&mut one, &cont, &disc);
            b2.step(&mut two, &c2, &d2);
            assert_eq!(b1.active, b2.active);
            assert_eq!(b1.reward, b2.reward, "the same flight");
            for k in (0..n).filter(|&k| b1.active[k]) {
                let v1 = &b1.vector[k * 30..(k + 1) * 30];
                let v = &b2.vector[k * 48..(k + 1) * 48];
                for f in 0..2 {
                    assert_eq!(
                        &v[f * v2::FRAME_FEATURES..f * v2::FRAME_FEATURES + v2::OWN_FEATURES],
                        &v1[f * FRAME_FEATURES..f * FRAME_FEATURES + v2::OWN_FEATURES]
                    );
                }
                let now = &v[v2::CURRENT_FRAME..];
                let present: f32 = (0..v2::MESSAGES)
                    .map(|j| now[v2::message(j) + v2::PRESENT])
                    .sum();
                let inbox =
                    &v1[CURRENT_FRAME + feature::INBOX_EAST..CURRENT_FRAME + feature::INBOX_UP + 1];
                assert_eq!(present > 0.0, inbox.iter().any(|&x| x != 0.0), "agent {k}");
                heard += usize::from(present > 0.0);
                checked += 1;
            }
        }
        assert!(
            checked > 1000 && heard > 100,
            "{heard} of {checked} decisions heard a neighbour"
        );
    }

    /// A long episode of 4 drones on world 111 (`paper-v1`), the scripted pilot flying it for
    /// 3000 steps: `check(k, buffers, env)` sees the state after `k` steps, from the reset
    /// state (`k = 0`) on. For the potentials' tests: each compares a column of the
    /// binding's buffers with the world's function of the drones it reads.
    fn fly_the_scripted_pilot(mut check: impl FnMut(usize, &Bufs, &Env)) {
        let (mut env, mut b, mut cont, mut disc) = long_episode(4, Layout::PaperV1);
        check(0, &b, env.slots[0].stacks.env());
        for k in 1..=3000 {
            b.scripted_actions(&mut cont, &mut disc);
            b.step(&mut env, &cont, &disc);
            check(k, &b, env.slots[0].stacks.env());
        }
    }

    #[test]
    fn the_planting_potential_rises_toward_the_forest() {
        use reforest_sim::world::reward::planting_potential;
        let (mut at_pad, mut best) = (0.0f32, 0.0f32);
        fly_the_scripted_pilot(|k, b, e| {
            let got = b.potential(Potential::Planting);
            let world = e.world();
            if k == 0 {
                // Every drone waits on the pad: the potential of the station's spot.
                let s = world.station.pos_enu_m;
                at_pad = planting_potential(world.trees.nearest_distance_m(s.x, s.y)) as f32;
                assert!(
                    at_pad > 0.0 && at_pad < 1.0,
                    "potential on the pad {at_pad}"
                );
                for phi in got {
                    assert!(
                        (phi - at_pad).abs() < 0.05,
                        "{phi} on the pad, expected {at_pad}"
                    );
                }
                return;
            }
            for (i, d) in e.drones().iter().enumerate() {
                let p = d.flight.pos_enu_m;
                let want = planting_potential(world.trees.nearest_distance_m(p.x, p.y)) as f32;
                assert_eq!(got[i], want, "drone {i}");
                best = best.max(got[i]);
            }
        });
        assert!(
            best > at_pad + 0.3,
            "the pilot never neared the forest: {best}"
        );
    }

    /// The homing potential (and the homeward one, never above 0: the homing one less 1).
    #[test]
    fn the_homing_potential_points_a_seedless_drone_home() {
        use reforest_sim::world::reward::{homeward_potential, homing_potential};
        let (mut seedless, mut near_home) = (0, 0);
        fly_the_scripted_pilot(|k, b, e| {
            let (homing, homeward_got) = (
                b.potential(Potential::Homing),
                b.potential(Potential::Homeward),
            );
            let s = e.world().station.pos_enu_m;
            for (i, d) in e.drones().iter().enumerate() {
                let far = (d.flight.pos_enu_m.xy() - s.xy()).norm();
                let (want, homeward) = if d.has_seed || d.depleted || d.wrecked {
                    (0.0, 0.0)
                } else {
                    seedless += 1;
                    (homing_potential(far) as f32, homeward_potential(far) as f32)
                };
                // Every drone starts with a seed: no homing potential.
                assert!(k > 0 || want == 0.0, "drone {i} starts seedless");
                assert_eq!(homing[i], want, "drone {i}");
                assert_eq!(homeward_got[i], homeward, "drone {i}");
                near_home += usize::from(want > 0.9);
            }
        });
        assert!(
            seedless > 100 && near_home > 0,
            "the pilot never flew home without a seed: {seedless} seedless, {near_home} near home"
        );
    }

    #[test]
    fn the_energy_potential_is_the_charge_falling_in_flight_and_restored_by_a_service() {
        let mut last = Vec::new();
        let (mut fell, mut restored) = (0, 0);
        fly_the_scripted_pilot(|k, b, e| {
            let energy = b.potential(Potential::Energy);
            if k == 0 {
                assert!(energy.iter().all(|&x| x == 1.0), "{energy:?}");
                last = energy;
                return;
            }
            for (i, d) in e.drones().iter().enumerate() {
                let want = if d.depleted || d.wrecked {
                    0.0
                } else {
                    d.battery_frac() as f32
                };
                assert_eq!(energy[i], want, "drone {i}");
                fell += usize::from(energy[i] < last[i]);
                restored += usize::from(energy[i] == 1.0 && last[i] < 0.9);
            }
            last = energy;
        });
        assert!(
            fell > 1000 && restored > 0,
            "{fell} steps of drain, {restored} services that refilled a battery"
        );
    }

    /// The pad potential: 1 in the service zone, with or without a seed, and 0 out at the
    /// forest; the scripted pilot leaves it with a seed and comes back into it without one.
    #[test]
    fn the_pad_potential_is_one_in_the_service_zone_and_falls_away_from_the_pad() {
        use reforest_sim::world::STATION_SERVICE_RADIUS_M;
        use reforest_sim::world::reward::pad_potential;
        let (mut away, mut home_seedless) = (0, 0);
        fly_the_scripted_pilot(|k, b, e| {
            let pad = b.potential(Potential::Pad);
            if k == 0 {
                // Every drone starts on the pad, with a seed.
                assert!(pad.iter().all(|&p| p == 1.0), "{pad:?}");
                return;
            }
            let s = e.world().station.pos_enu_m;
            for (i, d) in e.drones().iter().enumerate() {
                let want = if d.depleted || d.wrecked {
                    0.0
                } else {
                    let far = (d.flight.pos_enu_m.xy() - s.xy()).norm();
                    pad_potential(far, d.agl_m, STATION_SERVICE_RADIUS_M, 3.0) as f32
                };
                assert_eq!(pad[i], want, "drone {i}");
                away += usize::from(d.has_seed && want == 0.0);
                home_seedless += usize::from(!d.has_seed && want > 0.5);
            }
        });
        assert!(
            away > 100 && home_seedless > 0,
            "{away} seeded steps away from the pad, {home_seedless} seedless ones low over it"
        );
    }

    /// The training env pays for planting: the scripted baseline, reading the observations
    /// this env returns, earns drop rewards (so a policy can learn them). Difficulty 5 with
    /// the radio on, the defaults.
    #[test]
    fn the_scripted_baseline_earns_drop_rewards_here() {
        let (mut env, mut b, mut cont, mut disc) = long_episode(4, Layout::PaperV1);
        let mut best = 0.0f32;
        for _ in 0..3000 {
            b.scripted_actions(&mut cont, &mut disc);
            b.step(&mut env, &cont, &disc);
            best = b.reward.iter().copied().fold(best, f32::max);
        }
        let planted: f64 = env.counters()[0]
            .iter()
            .map(|c| c.drop_proximity_reward)
            .sum();
        assert!(best > 1.0, "no step paid more than {best}");
        assert!(planted > 10.0, "drop rewards {planted}");
    }
}
