//! The in-process evaluator: the agent core flying the vehicle core over an in-memory
//! MAVLink link (real frames, no sockets, no processes), the policy batched over drones.
//! Step for step it is what `reforest sitl --lockstep` does, only faster.

use reforest_agent::core::{AgentCore, Phase};
use reforest_agent::policy::{Policy, PolicyAction};
use reforest_sim::ConfigError;
use reforest_sim::world::config::ScenarioConfig;
use reforest_sim::world::env::{Env, Tracks};
use reforest_train::stacks::{Link, Stacks};

/// Who decides for the swarm.
#[derive(Debug)]
enum Policies {
    /// One policy, batched over every drone that decides this step (the fast path).
    Shared(Box<dyn Policy>),
    /// One policy per drone, each asked alone, exactly as one agent process per drone is.
    PerDrone(Vec<Box<dyn Policy>>),
}

/// A swarm of vehicles and agents over one env, flown by its policies.
#[derive(Debug)]
pub struct Swarm {
    stacks: Stacks,
    policies: Policies,
}

impl Swarm {
    /// The swarm of `cfg` with one policy batched over the drones (respawn is turned off:
    /// vehicles land when flat, as in SITL).
    pub fn new(cfg: ScenarioConfig, policy: Box<dyn Policy>) -> Result<Swarm, ConfigError> {
        Self::build(cfg, Policies::Shared(policy))
    }

    /// The swarm of `cfg` with one policy per drone, each called with a batch of one, as in
    /// SITL's one process per drone (an ONNX backend may round a batch of ten differently
    /// from ten batches of one).
    ///
    /// # Panics
    /// If `policies` does not hold exactly one policy per drone.
    pub fn per_drone(
        cfg: ScenarioConfig,
        policies: Vec<Box<dyn Policy>>,
    ) -> Result<Swarm, ConfigError> {
        assert_eq!(
            policies.len(),
            cfg.drones.count,
            "Swarm::per_drone needs one policy per drone"
        );
        Self::build(cfg, Policies::PerDrone(policies))
    }

    fn build(mut cfg: ScenarioConfig, policies: Policies) -> Result<Swarm, ConfigError> {
        cfg.episode.respawn = false;
        cfg.episode.steps = cfg.episode.steps.max(1);
        Ok(Swarm {
            // Real MAVLink bytes between the cores: what SITL's sockets carry.
            stacks: Stacks::new(Env::new(cfg)?, Link::Bytes),
            policies,
        })
    }

    /// Starts a new episode on the same world, as a fresh SITL run would: the env restarts
    /// and vehicles and agents power up again. The policies are kept (a sampling one keeps
    /// drawing from where it was); each forgets a drone's memory when that drone's agent is
    /// not flying, as on every step, so the fresh agents start with none.
    pub fn restart(&mut self) {
        self.stacks.fleet_mut().env_mut().restart();
        self.stacks.power_up();
    }

    /// Records every drone's track from now on, sampled every `every` steps, until
    /// [`Swarm::take_tracks`].
    pub fn record_tracks(&mut self, every: u64) {
        self.stacks.fleet_mut().record_tracks(every);
    }

    /// The tracks recorded since [`Swarm::record_tracks`]; recording stops.
    pub fn take_tracks(&mut self) -> Option<Tracks> {
        self.stacks.fleet_mut().take_tracks()
    }

    /// The env (world, drones, counters, drops).
    pub fn env(&self) -> &Env {
        self.stacks.env()
    }

    /// The agents.
    pub fn agents(&self) -> &[AgentCore] {
        self.stacks.agents()
    }

    /// Telemetry to the agents, one batched decision, answers to the vehicles.
    fn exchange(&mut self) {
        self.stacks.sense();
        let n = self.stacks.agents().len();
        let mut who = Vec::new();
        let mut batch = Vec::new();
        for i in 0..n {
            if self.stacks.agents()[i].phase() != Phase::Flying {
                // A new flight: the policy's memory (if any) starts afresh, as in `runtime`.
                match &mut self.policies {
                    Policies::Shared(p) => p.reset(i),
                    Policies::PerDrone(ps) => ps[i].reset(i),
                }
            }
            if let Some(Ok(o)) = self.stacks.observe(i) {
                who.push(i);
                batch.push(o);
            }
        }
        let mut actions: Vec<PolicyAction> = Vec::new();
        match &mut self.policies {
            Policies::Shared(p) => {
                if let Err(e) = p.act_for(&who, &batch, &mut actions) {
                    tracing::warn!(error = %e, "policy failed: every drone hovers this step");
                    actions = vec![PolicyAction::default(); batch.len()];
                }
            }
            Policies::PerDrone(ps) => {
                let mut one = Vec::new();
                for (k, &i) in who.iter().enumerate() {
                    let ok = match ps[i].act_for(&[i], &batch[k..=k], &mut one) {
                        Ok(()) => true,
                        Err(e) => {
                            tracing::warn!(drone = i + 1, error = %e, "policy failed: hovering this step");
                            false
                        }
                    };
                    actions.push(if ok { one[0] } else { PolicyAction::default() });
                }
            }
        }
        for i in 0..n {
            let action = who
                .iter()
                .position(|&w| w == i)
                .and_then(|k| actions.get(k).copied());
            self.stacks.answer(i, action.as_ref());
        }
    }

    /// Runs `steps` decision steps.
    pub fn run(&mut self, steps: u64) {
        for _ in 0..steps {
            self.exchange();
            self.stacks.step();
        }
    }
}
