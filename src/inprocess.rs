//! The in-process evaluator: the agent core flying the vehicle core over an in-memory
//! MAVLink link (real frames, no sockets, no processes), the policy batched over drones.
//! Step for step it is what `reforest sitl --lockstep` does, only faster.

use reforest_agent::core::{AgentConfig, AgentCore, Phase};
use reforest_agent::policy::{Policy, PolicyAction};
use reforest_bridge::dialect::MavMessage;
use reforest_bridge::frame;
use reforest_bridge::mavlink::MavHeader;
use reforest_bridge::medium::RadioPayload;
use reforest_sim::ConfigError;
use reforest_sim::fleet::Fleet;
use reforest_sim::vehicle::Outgoing;
use reforest_sim::world::config::ScenarioConfig;
use reforest_sim::world::env::{Env, Tracks};

/// Component id the agents send as (MAV_COMP_ID_ONBOARD_COMPUTER).
const AGENT_COMPONENT: u8 = 191;

/// Sends `msgs` through real MAVLink bytes, calling `f` on each decoded message.
fn wire(
    sysid: u8,
    component: u8,
    seq: &mut u8,
    msgs: impl IntoIterator<Item = MavMessage>,
    mut f: impl FnMut(&MavHeader, &MavMessage),
) {
    let mut bytes = Vec::new();
    for m in msgs {
        let header = MavHeader {
            system_id: u32::from(sysid),
            component_id: component,
            sequence: *seq,
        };
        *seq = seq.wrapping_add(1);
        frame::encode(header, &m, &mut bytes);
    }
    frame::decode_datagram(&bytes, &mut Default::default(), |h, m| f(&h, &m));
}

/// Who decides for the swarm.
#[derive(Debug)]
enum Policies {
    /// One policy, batched over every drone that decides this step (the fast path).
    Shared(Box<dyn Policy>),
    /// One policy per drone, each asked alone, exactly as one agent process per drone is.
    PerDrone(Vec<Box<dyn Policy>>),
}

/// A swarm of vehicles and agents over one env.
#[derive(Debug)]
pub struct Swarm {
    fleet: Fleet,
    agents: Vec<AgentCore>,
    policies: Policies,
    seq: Vec<[u8; 2]>,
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
        let env = Env::new(cfg)?;
        let n = env.drones().len();
        let mut swarm = Swarm {
            fleet: Fleet::powered_up(env, Default::default(), 0),
            agents: Vec::new(),
            policies,
            seq: vec![[0; 2]; n],
        };
        swarm.fresh_stacks();
        Ok(swarm)
    }

    /// Powered-up vehicles and agents for every drone, as at the start of a SITL run.
    fn fresh_stacks(&mut self) {
        let n = self.fleet.env().drones().len();
        self.fleet.replace_vehicles(
            (0..n)
                .map(|i| reforest_sim::vehicle::Vehicle::new(i, Default::default(), 0))
                .collect(),
        );
        self.agents = (0..n)
            .map(|i| AgentCore::new(AgentConfig::new(u8::try_from(i + 1).unwrap_or(u8::MAX))))
            .collect();
        self.seq = vec![[0; 2]; n];
    }

    /// Starts a new episode on the same world, as a fresh SITL run would: the env restarts
    /// and vehicles and agents power up again. The policies are kept (a sampling one keeps
    /// drawing from where it was); each forgets a drone's memory when that drone's agent is
    /// not flying, as on every step, so the fresh agents start with none.
    pub fn restart(&mut self) {
        self.fleet.env_mut().restart();
        self.fresh_stacks();
    }

    /// Records every drone's track from now on, sampled every `every` steps, until
    /// [`Swarm::take_tracks`].
    pub fn record_tracks(&mut self, every: u64) {
        self.fleet.record_tracks(every);
    }

    /// The tracks recorded since [`Swarm::record_tracks`]; recording stops.
    pub fn take_tracks(&mut self) -> Option<Tracks> {
        self.fleet.take_tracks()
    }

    /// The env (world, drones, counters, drops).
    pub fn env(&self) -> &Env {
        self.fleet.env()
    }

    /// The agents.
    pub fn agents(&self) -> &[AgentCore] {
        &self.agents
    }

    /// Telemetry to the agents, one batched decision, answers to the vehicles.
    fn exchange(&mut self) {
        let n = self.agents.len();
        for i in 0..n {
            let mut out: Vec<Outgoing> = Vec::new();
            self.fleet.report(i, &mut out);
            let sys = self.fleet.vehicles()[i].sysid();
            let agent = &mut self.agents[i];
            for o in out {
                wire(sys, o.component, &mut self.seq[i][0], [o.msg], |h, m| {
                    agent.on_message(h, m);
                });
            }
            let inbox: Vec<RadioPayload> = self.fleet.env().inboxes()[i]
                .iter()
                .map(|m| {
                    RadioPayload::Neighbour([
                        m.location_enu_m.x as f32,
                        m.location_enu_m.y as f32,
                        m.location_enu_m.z as f32,
                    ])
                })
                .collect();
            agent.set_inbox(&inbox);
        }
        let mut who = Vec::new();
        let mut batch = Vec::new();
        for (i, a) in self.agents.iter_mut().enumerate() {
            if a.phase() != Phase::Flying {
                // A new flight: the policy's memory (if any) starts afresh, as in `runtime`.
                match &mut self.policies {
                    Policies::Shared(p) => p.reset(i),
                    Policies::PerDrone(ps) => ps[i].reset(i),
                }
            }
            if let Some(Ok(o)) = a.observe() {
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
            let (mut out, mut radio) = (Vec::new(), Vec::new());
            self.agents[i].step(action.as_ref(), &mut out, &mut radio);
            for p in radio {
                if let RadioPayload::Memory(v) = p {
                    let loc =
                        nalgebra::Vector3::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2]));
                    self.fleet.set_memory(i, loc);
                }
            }
            let fleet = &mut self.fleet;
            let mut replies = Vec::new();
            wire(
                u8::try_from(i + 1).unwrap_or(u8::MAX),
                AGENT_COMPONENT,
                &mut self.seq[i][1],
                out,
                |h, m| {
                    fleet.handle(i, h, m, &mut replies);
                },
            );
            // Replies (ACKs) reach the agent before the next step, as on a fast link.
            let agent = &mut self.agents[i];
            let sys = fleet.vehicles()[i].sysid();
            for o in replies {
                wire(sys, o.component, &mut self.seq[i][0], [o.msg], |h, m| {
                    agent.on_message(h, m);
                });
            }
        }
    }

    /// Runs `steps` decision steps.
    pub fn run(&mut self, steps: u64) {
        let mut out = Vec::new();
        for _ in 0..steps {
            self.exchange();
            // The vehicles' events of the step (failsafe texts) reach their agents, as over
            // a link.
            let (agents, seq) = (&mut self.agents, &mut self.seq);
            self.fleet.step(&mut out, |i, sysid, _, msgs| {
                for o in msgs.drain(..) {
                    wire(sysid, o.component, &mut seq[i][0], [o.msg], |h, m| {
                        agents[i].on_message(h, m);
                    });
                }
            });
        }
    }
}
