//! Many worlds of many drones, stepped together, with flat arrays in and out.
//!
//! Layout: agent `k = w * drones + i` is drone `i` of world `w`. Per agent the camera is 256
//! floats (`[1,16,16]`, row 0 forward), the vector 30 floats (`paper-v1`), the continuous
//! action 3 floats (forward, yaw, climb in -1..1), the discrete action 2 integers (drop seed,
//! save location; 1 = do it).
//!
//! Episodes: every world runs `episode_steps` steps, then starts the next episode on the next
//! seed of the list (world `w`'s `k`-th episode uses `seeds[(k * worlds + w) % seeds.len()]`,
//! so a list of 100 seeds is visited in sequence). A drone that runs out of energy or crashes
//! ends its agent's episode (`terminated`) and respawns at the station; the end of a world's
//! episode truncates all its drones (`truncated`). The observation returned with a
//! terminated or truncated flag is already the first of the next episode.

use std::sync::Arc;
use std::thread::JoinHandle;

use reforest_agent::core::{DECISION_STREAMS, HOME_INTERVAL_US, MSG_HOME_POSITION};
use reforest_agent::observation::{Observation, ObservationBuilder, VECTOR_LEN};
use reforest_bridge::Telemetry;
use reforest_bridge::image::IMAGE_BYTES;
use reforest_bridge::mavlink::MavHeader;
use reforest_sim::ConfigError;
use reforest_sim::fleet::Fleet;
use reforest_sim::vehicle::{Outgoing, Vehicle};
use reforest_sim::world::World;
use reforest_sim::world::config::{ScenarioConfig, WorldConfig};
use reforest_sim::world::env::{Action, Env};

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
        }
    }
}

/// One world and, per drone, the vehicle that reports it and the agent's view of it.
#[derive(Debug)]
struct Slot {
    /// The world and its vehicles (actions go straight to the world; the vehicles report).
    fleet: Fleet,
    telemetry: Vec<Telemetry>,
    builders: Vec<ObservationBuilder>,
    episodes: u64,
    /// The next episode's world when it is on another seed, generated on its own thread while
    /// this episode flies: generation takes about half a second, and with 16 worlds on 100
    /// seeds it would otherwise stall the rollout for 7 s every episode.
    next: Option<Prefetch>,
}

#[derive(Debug)]
struct Prefetch {
    cfg: WorldConfig,
    world: JoinHandle<World>,
}

/// The batched training env.
#[derive(Debug)]
pub struct VecEnv {
    cfg: VecEnvConfig,
    slots: Vec<Slot>,
    actions: Vec<Action>,
    out: Vec<Outgoing>,
    inbox: Vec<[f32; 3]>,
}

fn vehicles(n: usize, decision_ms: u64) -> Vec<Vehicle> {
    (0..n)
        .map(|i| {
            let mut v = Vehicle::new(i, Default::default(), 0);
            // The streams a flying agent has asked for (see `agent::core`).
            for id in DECISION_STREAMS {
                v.set_stream_interval(*id, Some(decision_ms * 1000));
            }
            v.set_stream_interval(MSG_HOME_POSITION, Some(u64::from(HOME_INTERVAL_US)));
            v
        })
        .collect()
}

impl Slot {
    fn new(cfg: &VecEnvConfig, seed: u64) -> Result<Slot, ConfigError> {
        let mut sc = ScenarioConfig::default();
        sc.world.seed = seed;
        sc.world.difficulty = cfg.difficulty;
        sc.drones.count = cfg.drones;
        sc.radio.enabled = cfg.communication;
        sc.episode.steps = cfg.episode_steps;
        sc.episode.respawn = true;
        let env = Env::new(sc)?;
        let n = cfg.drones;
        let decision_ms = (env.config().drones.decision_dt_s * 1000.0).round() as u64;
        Ok(Slot {
            fleet: Fleet::new(env, vehicles(n, decision_ms)),
            telemetry: (0..n)
                .map(|i| Telemetry::new(u8::try_from(i + 1).unwrap_or(u8::MAX)))
                .collect(),
            builders: vec![ObservationBuilder::new(); n],
            episodes: 0,
            next: None,
        })
    }

    /// Starts the next episode on `seed`: a fresh world state, fresh vehicles and agents; and
    /// starts generating the world of the episode after, on `next_seed`.
    fn restart(&mut self, seed: u64, next_seed: u64, difficulty: u8) -> Result<(), ConfigError> {
        match self.next.take() {
            Some(p) if (p.cfg.seed, p.cfg.difficulty) == (seed, difficulty) => {
                let world = p.world.join().expect("world generation panicked");
                self.fleet.env_mut().reset_with(p.cfg, Arc::new(world));
            }
            _ => self.fleet.env_mut().reset(seed, difficulty)?,
        }
        if next_seed != seed {
            let cfg = self.fleet.env().world_config_for(next_seed, difficulty)?;
            let of = cfg.clone();
            self.next = Some(Prefetch {
                cfg,
                world: std::thread::spawn(move || World::generate(&of)),
            });
        }
        let n = self.fleet.vehicles().len();
        let decision_ms = (self.fleet.env().config().drones.decision_dt_s * 1000.0).round() as u64;
        self.fleet.replace_vehicles(vehicles(n, decision_ms));
        for (i, t) in self.telemetry.iter_mut().enumerate() {
            *t = Telemetry::new(u8::try_from(i + 1).unwrap_or(u8::MAX));
        }
        self.builders.iter_mut().for_each(ObservationBuilder::reset);
        self.episodes += 1;
        Ok(())
    }

    /// Drone `i`'s vehicle reports the last step; the agent's telemetry takes the messages;
    /// the agent's builder makes the observation.
    fn observe(
        &mut self,
        i: usize,
        out: &mut Vec<Outgoing>,
        inbox: &mut Vec<[f32; 3]>,
    ) -> Observation {
        out.clear();
        self.fleet.report(i, out);
        let sysid = u32::from(self.fleet.vehicles()[i].sysid());
        for o in out.drain(..) {
            let header = MavHeader {
                system_id: sysid,
                component_id: o.component,
                sequence: 0,
            };
            self.telemetry[i].apply(&header, &o.msg);
        }
        inbox.clear();
        inbox.extend(self.fleet.env().inboxes()[i].iter().map(|m| {
            let l = m.location_enu_m;
            [l.x as f32, l.y as f32, l.z as f32]
        }));
        // Every stream the builder needs is due every step, so it is always ready; a zero
        // observation stands in should a message ever be missing.
        self.builders[i]
            .build(&self.telemetry[i], inbox, true)
            .unwrap_or_default()
    }
}

impl VecEnv {
    /// Generates the first world of every slot.
    pub fn new(cfg: VecEnvConfig) -> Result<VecEnv, ConfigError> {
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
        let slots = (0..cfg.worlds)
            .map(|w| Slot::new(&cfg, cfg.seeds[w % cfg.seeds.len()]))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(VecEnv {
            actions: vec![Action::default(); cfg.drones],
            cfg,
            slots,
            out: Vec::new(),
            inbox: Vec::new(),
        })
    }

    /// The settings.
    pub fn config(&self) -> &VecEnvConfig {
        &self.cfg
    }

    /// Agents in all worlds.
    pub fn num_agents(&self) -> usize {
        self.cfg.worlds * self.cfg.drones
    }

    /// The seed world `w` currently flies.
    pub fn seed_of(&self, w: usize) -> u64 {
        self.slots[w].fleet.env().world().seed
    }

    /// Every world's counters (the paper's metrics), world by world.
    pub fn counters(&self) -> Vec<&[reforest_sim::world::env::DroneCounters]> {
        self.slots
            .iter()
            .map(|s| s.fleet.env().counters())
            .collect()
    }

    fn seed_for(&self, w: usize, episode: u64) -> u64 {
        let k = (episode as usize)
            .wrapping_mul(self.cfg.worlds)
            .wrapping_add(w);
        self.cfg.seeds[k % self.cfg.seeds.len()]
    }

    /// Starts world `w`'s next episode on its next seed.
    fn restart_slot(&mut self, w: usize) -> Result<(), ConfigError> {
        let episode = self.slots[w].episodes;
        let (seed, next) = (self.seed_for(w, episode), self.seed_for(w, episode + 1));
        self.slots[w].restart(seed, next, self.cfg.difficulty)
    }

    /// Restarts every world on its next seed and writes the first observations.
    pub fn reset(&mut self, camera: &mut [f32], vector: &mut [f32]) -> Result<(), ConfigError> {
        self.check_obs(camera, vector);
        for w in 0..self.slots.len() {
            self.restart_slot(w)?;
            for i in 0..self.cfg.drones {
                let k = w * self.cfg.drones + i;
                let o = self.slots[w].observe(i, &mut self.out, &mut self.inbox);
                write_obs(&o, k, camera, vector);
            }
        }
        Ok(())
    }

    fn check_obs(&self, camera: &[f32], vector: &[f32]) {
        let n = self.num_agents();
        assert_eq!(camera.len(), n * IMAGE_BYTES, "camera buffer: agents x 256");
        assert_eq!(vector.len(), n * VECTOR_LEN, "vector buffer: agents x 30");
    }

    /// One decision step of every world. `continuous` is agents x 3, `discrete` agents x 2;
    /// the outputs are agents x 256, agents x 30 and one value per agent.
    ///
    /// # Panics
    /// If a buffer has the wrong length (a caller bug).
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &mut self,
        continuous: &[f32],
        discrete: &[i64],
        camera: &mut [f32],
        vector: &mut [f32],
        reward: &mut [f32],
        terminated: &mut [bool],
        truncated: &mut [bool],
    ) -> Result<(), ConfigError> {
        let n = self.num_agents();
        assert_eq!(continuous.len(), n * 3, "continuous actions: agents x 3");
        assert_eq!(discrete.len(), n * 2, "discrete actions: agents x 2");
        assert!(reward.len() == n && terminated.len() == n && truncated.len() == n);
        self.check_obs(camera, vector);
        let d = self.cfg.drones;
        for w in 0..self.slots.len() {
            for i in 0..d {
                let k = w * d + i;
                self.actions[i] = Action {
                    // Clamped and sanitised once, by the world (`FlightLimits::command`).
                    forward: continuous[3 * k],
                    yaw: continuous[3 * k + 1],
                    climb: continuous[3 * k + 2],
                    drop_seed: discrete[2 * k] == 1,
                    save_location: discrete[2 * k + 1] == 1,
                };
            }
            let slot = &mut self.slots[w];
            let outcomes = slot.fleet.step_direct(&self.actions).to_vec();
            let episode_done = slot.fleet.env().episode_done();
            for (i, outcome) in outcomes.iter().enumerate() {
                let k = w * d + i;
                reward[k] = outcome.reward as f32;
                terminated[k] = outcome.terminal.is_some();
                truncated[k] = episode_done;
                if outcome.terminal.is_some() {
                    // Respawned: the agent's next episode starts with an empty stack.
                    slot.builders[i].reset();
                }
            }
            if episode_done {
                self.restart_slot(w)?;
                for i in 0..d {
                    let o = self.slots[w].observe(i, &mut self.out, &mut self.inbox);
                    write_obs(&o, w * d + i, camera, vector);
                }
            } else {
                for i in 0..d {
                    let o = self.slots[w].observe(i, &mut self.out, &mut self.inbox);
                    write_obs(&o, w * d + i, camera, vector);
                }
            }
        }
        Ok(())
    }
}

fn write_obs(o: &Observation, k: usize, camera: &mut [f32], vector: &mut [f32]) {
    camera[k * IMAGE_BYTES..(k + 1) * IMAGE_BYTES].copy_from_slice(&o.camera);
    vector[k * VECTOR_LEN..(k + 1) * VECTOR_LEN].copy_from_slice(&o.vector);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> VecEnvConfig {
        VecEnvConfig {
            seeds: vec![3, 4, 5],
            worlds: 2,
            drones: 3,
            difficulty: 3,
            communication: true,
            episode_steps: 40,
        }
    }

    struct Bufs {
        camera: Vec<f32>,
        vector: Vec<f32>,
        reward: Vec<f32>,
        term: Vec<bool>,
        trunc: Vec<bool>,
    }

    impl Bufs {
        /// One step of `env` into these buffers.
        fn step(&mut self, env: &mut VecEnv, cont: &[f32], disc: &[i64]) {
            env.step(
                cont,
                disc,
                &mut self.camera,
                &mut self.vector,
                &mut self.reward,
                &mut self.term,
                &mut self.trunc,
            )
            .expect("step");
        }
    }

    fn bufs(n: usize) -> Bufs {
        Bufs {
            camera: vec![0.0; n * IMAGE_BYTES],
            vector: vec![0.0; n * VECTOR_LEN],
            reward: vec![0.0; n],
            term: vec![false; n],
            trunc: vec![false; n],
        }
    }

    fn run(env: &mut VecEnv, b: &mut Bufs, steps: usize, climb: f32) -> Vec<u64> {
        let n = env.num_agents();
        let cont: Vec<f32> = (0..n).flat_map(|_| [0.5, 0.1, climb]).collect();
        let disc = vec![0i64; 2 * n];
        let mut hashes = Vec::new();
        for _ in 0..steps {
            b.step(env, &cont, &disc);
            let mut h = 0u64;
            for v in b.vector.iter().chain(&b.camera).chain(&b.reward) {
                h = h.rotate_left(5) ^ u64::from(v.to_bits());
            }
            hashes.push(h);
        }
        hashes
    }

    #[test]
    fn observations_are_paper_v1_from_the_first_step() {
        let mut env = VecEnv::new(small()).expect("valid");
        let mut b = bufs(env.num_agents());
        env.reset(&mut b.camera, &mut b.vector).expect("reset");
        for k in 0..env.num_agents() {
            let v = &b.vector[k * 30..(k + 1) * 30];
            assert_eq!(
                &v[..15],
                &[0.0; 15],
                "agent {k}: the older frame is zero after a reset"
            );
            assert!(
                v[26] > 0.99,
                "agent {k}: a full battery in the current frame: {v:?}"
            );
            assert_eq!(v[25], 1.0, "holding a seed");
            let cam = &b.camera[k * 256..(k + 1) * 256];
            assert!(cam.iter().any(|&p| p > 0.0), "agent {k}: a camera frame");
        }
        run(&mut env, &mut b, 30, 1.0);
        for k in 0..env.num_agents() {
            let agl = b.vector[k * 30 + 15];
            assert!(
                agl > 0.1,
                "agent {k} climbed 10 m in 3 s: {} m",
                agl * 100.0
            );
        }
    }

    #[test]
    fn the_same_config_gives_the_same_bits_and_seeds_go_in_sequence() {
        let mut a = VecEnv::new(small()).expect("valid");
        let mut b = VecEnv::new(small()).expect("valid");
        let (mut ba, mut bb) = (bufs(a.num_agents()), bufs(b.num_agents()));
        a.reset(&mut ba.camera, &mut ba.vector).expect("reset");
        b.reset(&mut bb.camera, &mut bb.vector).expect("reset");
        assert_eq!((a.seed_of(0), a.seed_of(1)), (3, 4));
        let ha = run(&mut a, &mut ba, 45, 1.0);
        let hb = run(&mut b, &mut bb, 45, 1.0);
        assert_eq!(ha, hb);
        // Episodes of 40 steps: step 40 truncated everyone; the worlds moved on in sequence.
        assert!(ba.trunc.iter().all(|&t| !t), "step 45 is mid-episode");
        assert_eq!(
            (a.seed_of(0), a.seed_of(1)),
            (5, 3),
            "episode 2 of world 0 takes the third seed, world 1 wraps to the first"
        );
    }

    #[test]
    fn a_world_generated_ahead_starts_its_episode_as_a_fresh_one_would() {
        // World 0 flies seed 3, then seed 5, whose world is generated while seed 3 flies.
        let mut env = VecEnv::new(small()).expect("valid");
        let mut b = bufs(env.num_agents());
        env.reset(&mut b.camera, &mut b.vector).expect("reset");
        run(&mut env, &mut b, 40, 1.0);
        assert!(b.trunc.iter().all(|&t| t), "step 40 ends the episode");
        assert_eq!(env.seed_of(0), 5);
        // The same world generated at once, by a fresh env that starts on it.
        let cfg = VecEnvConfig {
            seeds: vec![5],
            worlds: 1,
            ..small()
        };
        let mut fresh = VecEnv::new(cfg).expect("valid");
        let mut f = bufs(fresh.num_agents());
        fresh.reset(&mut f.camera, &mut f.vector).expect("reset");
        let d = small().drones;
        assert_eq!(b.vector[..d * VECTOR_LEN], f.vector[..]);
        assert_eq!(b.camera[..d * IMAGE_BYTES], f.camera[..]);
        assert!(f.camera.iter().any(|&p| p > 0.0));
        // And both fly on alike.
        run(&mut env, &mut b, 5, 1.0);
        run(&mut fresh, &mut f, 5, 1.0);
        assert_eq!(b.vector[..d * VECTOR_LEN], f.vector[..]);
    }

    #[test]
    fn without_communication_the_inbox_stays_empty() {
        let cfg = VecEnvConfig {
            communication: false,
            ..small()
        };
        let mut env = VecEnv::new(cfg).expect("valid");
        let mut b = bufs(env.num_agents());
        env.reset(&mut b.camera, &mut b.vector).expect("reset");
        let n = env.num_agents();
        let disc: Vec<i64> = (0..n).flat_map(|_| [0, 1]).collect(); // save every step
        let cont: Vec<f32> = (0..n).flat_map(|_| [0.0, 0.0, 1.0]).collect();
        for _ in 0..20 {
            b.step(&mut env, &cont, &disc);
        }
        for k in 0..n {
            assert_eq!(&b.vector[k * 30 + 27..k * 30 + 30], &[0.0; 3]);
        }
        // With communication the same saves reach the neighbours.
        let mut env = VecEnv::new(small()).expect("valid");
        env.reset(&mut b.camera, &mut b.vector).expect("reset");
        for _ in 0..20 {
            b.step(&mut env, &cont, &disc);
        }
        assert!((0..n).any(|k| b.vector[k * 30 + 27..k * 30 + 30] != [0.0; 3]));
    }

    /// The training env pays for planting: the scripted baseline, reading the observations
    /// this env returns, earns drop rewards (so a policy can learn them).
    #[test]
    fn the_scripted_baseline_earns_drop_rewards_here() {
        use reforest_agent::policy::{Policy, ScriptedPolicy};
        let cfg = VecEnvConfig {
            seeds: vec![111],
            worlds: 1,
            drones: 4,
            difficulty: 5,
            communication: true,
            episode_steps: 100_000,
        };
        let mut env = VecEnv::new(cfg).expect("valid");
        let n = env.num_agents();
        let mut b = bufs(n);
        env.reset(&mut b.camera, &mut b.vector).expect("reset");
        let mut policy = ScriptedPolicy::default();
        let (mut cont, mut disc) = (vec![0.0f32; 3 * n], vec![0i64; 2 * n]);
        let (mut obs, mut acts) = (Vec::new(), Vec::new());
        let mut best = 0.0f32;
        for _ in 0..3000 {
            obs.clear();
            for k in 0..n {
                let mut o = Observation::default();
                o.camera.copy_from_slice(&b.camera[k * 256..(k + 1) * 256]);
                o.vector.copy_from_slice(&b.vector[k * 30..(k + 1) * 30]);
                obs.push(o);
            }
            policy.act(&obs, &mut acts).expect("act");
            for (k, a) in acts.iter().enumerate() {
                cont[3 * k..3 * k + 3].copy_from_slice(&a.continuous);
                disc[2 * k] = i64::from(a.drop_seed);
                disc[2 * k + 1] = i64::from(a.save_location);
            }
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
