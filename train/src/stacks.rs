//! The swarm's flight stacks in one process: per drone the vehicle core (in the
//! [`Fleet`]) and the agent core ([`AgentCore`]), joined by an in-memory MAVLink link.
//! The in-process evaluator (`reforest::inprocess`) and the training binding
//! ([`crate::VecEnv`]) both fly it, so a policy meets the same autopilot in training,
//! evaluation and SITL: the agent's bring-up (streams, GUIDED, arm, take-off to 20 m), its
//! setpoint scaling ([`reforest_bridge::vocab::CommandScale::PAPER`]), the vehicle's modes,
//! its GUIDED timeout and its battery RTL.
//!
//! One decision step, as a driver calls it:
//! 1. [`Stacks::sense`]: each vehicle's telemetry of the last step, and the radio's inbox, to
//!    its agent;
//! 2. [`Stacks::observe`] per drone: the observation of a drone whose agent lets the policy
//!    fly (the others are in bring-up, on the ground or returning under the autopilot);
//! 3. [`Stacks::answer`] per drone: the agent answers its frame (the policy's action, or its
//!    own bring-up commands), the vehicle handles the messages, the replies go back;
//! 4. [`Stacks::step`]: the fleet steps, the vehicles' events reach their agents.

use reforest_agent::core::{AgentConfig, AgentCore};
use reforest_agent::observation::{NotReady, Observation};
use reforest_agent::policy::PolicyAction;
use reforest_bridge::dialect::MavMessage;
use reforest_bridge::frame;
use reforest_bridge::mavlink::MavHeader;
use reforest_bridge::medium::RadioPayload;
use reforest_sim::fleet::Fleet;
use reforest_sim::vehicle::{Outgoing, Vehicle};
use reforest_sim::world::env::{DroneStep, Env};

/// Component id the agents send as (`MAV_COMP_ID_ONBOARD_COMPUTER`).
pub const AGENT_COMPONENT: u8 = 191;

/// How messages cross the in-memory link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Link {
    /// Every message as MAVLink 2 bytes, encoded and decoded as over a socket: what SITL's
    /// sockets carry, so the evaluator is bit-identical to SITL by construction.
    Bytes,
    /// Messages handed over as values with the headers the bytes would carry: the training
    /// binding's link, without the encoding cost. It flies exactly as [`Link::Bytes`] does
    /// (tested: same world state, step for step).
    Values,
}

/// Every drone's vehicle core and agent core, over one world.
#[derive(Debug)]
pub struct Stacks {
    fleet: Fleet,
    agents: Vec<AgentCore>,
    /// Per drone, the sequence numbers of the vehicle's and the agent's side of the link.
    seq: Vec<[u8; 2]>,
    link: Link,
    out: Vec<Outgoing>,
    replies: Vec<Outgoing>,
    msgs: Vec<MavMessage>,
    radio: Vec<RadioPayload>,
    inbox: Vec<RadioPayload>,
    bytes: Vec<u8>,
}

impl Stacks {
    /// Freshly powered-up vehicles and agents over `env` (drone `i` is sysid `i + 1`).
    pub fn new(env: Env, link: Link) -> Stacks {
        let mut s = Stacks {
            fleet: Fleet::powered_up(env, Default::default(), 0),
            agents: Vec::new(),
            seq: Vec::new(),
            link,
            out: Vec::new(),
            replies: Vec::new(),
            msgs: Vec::new(),
            radio: Vec::new(),
            inbox: Vec::new(),
            bytes: Vec::new(),
        };
        s.power_up();
        s
    }

    /// Every vehicle and agent powered up again, as at the start of a SITL run (the world is
    /// the caller's to reset or restart first).
    pub fn power_up(&mut self) {
        let n = self.fleet.env().drones().len();
        let (vehicles, agents) = (0..n).map(fresh_stack).unzip();
        self.fleet.replace_vehicles(vehicles);
        self.agents = agents;
        self.seq = vec![[0; 2]; n];
    }

    /// Drone `i`'s vehicle and agent powered up afresh, as a spare drone on the pad would be
    /// (its drone respawned in the world).
    pub fn power_up_drone(&mut self, i: usize) {
        let (vehicle, agent) = fresh_stack(i);
        self.fleet.replace_vehicle(i, vehicle);
        self.agents[i] = agent;
        self.seq[i] = [0; 2];
    }

    /// The world and the vehicles.
    pub fn fleet(&self) -> &Fleet {
        &self.fleet
    }

    /// The world and the vehicles, to reset the world or record tracks.
    pub fn fleet_mut(&mut self) -> &mut Fleet {
        &mut self.fleet
    }

    /// The world.
    pub fn env(&self) -> &Env {
        self.fleet.env()
    }

    /// The agents, in drone order.
    pub fn agents(&self) -> &[AgentCore] {
        &self.agents
    }

    /// Each vehicle's telemetry of the last step, and what the radio delivered, to its agent.
    pub fn sense(&mut self) {
        for i in 0..self.agents.len() {
            self.out.clear();
            self.fleet.report(i, &mut self.out);
            let sys = self.fleet.vehicles()[i].sysid();
            let agent = &mut self.agents[i];
            let seq = &mut self.seq[i][0];
            to_agent(self.link, sys, seq, &mut self.bytes, &self.out, agent);
            self.inbox.clear();
            self.inbox
                .extend(self.fleet.env().inboxes()[i].iter().map(|m| {
                    let l = m.location_enu_m;
                    RadioPayload::Neighbour([l.x as f32, l.y as f32, l.z as f32])
                }));
            agent.set_inbox(&self.inbox);
        }
    }

    /// Drone `i`'s observation when its agent lets the policy fly this frame (`None` in
    /// bring-up, on the ground, or once answered).
    pub fn observe(&mut self, i: usize) -> Option<Result<Observation, NotReady>> {
        self.agents[i].observe()
    }

    /// Drone `i`'s agent answers the current frame with `action` (the policy's, when it was
    /// asked) or its own bring-up commands; its vehicle handles them, and the replies reach
    /// the agent before the next step, as on a fast link. A saved location goes to the
    /// world's radio.
    pub fn answer(&mut self, i: usize, action: Option<&PolicyAction>) {
        self.msgs.clear();
        self.radio.clear();
        self.agents[i].step(action, &mut self.msgs, &mut self.radio);
        for p in &self.radio {
            if let RadioPayload::Memory(v) = p {
                let loc = nalgebra::Vector3::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2]));
                self.fleet.set_memory(i, loc);
            }
        }
        let (fleet, replies) = (&mut self.fleet, &mut self.replies);
        replies.clear();
        deliver(
            self.link,
            sysid(i),
            &mut self.seq[i][1],
            &mut self.bytes,
            self.msgs.iter().map(|m| (AGENT_COMPONENT, m)),
            |h, m| {
                fleet.handle(i, h, m, replies);
            },
        );
        let sys = self.fleet.vehicles()[i].sysid();
        let (agent, seq) = (&mut self.agents[i], &mut self.seq[i][0]);
        to_agent(self.link, sys, seq, &mut self.bytes, &self.replies, agent);
    }

    /// One decision step of the fleet; the vehicles' events of the step (failsafe texts)
    /// reach their agents. Returns each drone's outcome.
    pub fn step(&mut self) -> &[DroneStep] {
        let (agents, seq, link, bytes) =
            (&mut self.agents, &mut self.seq, self.link, &mut self.bytes);
        self.fleet.step(&mut self.out, |i, sysid, _, msgs| {
            to_agent(link, sysid, &mut seq[i][0], bytes, msgs, &mut agents[i]);
            msgs.clear();
        })
    }
}

/// Drone `i`'s vehicle and agent as they power up.
fn fresh_stack(i: usize) -> (Vehicle, AgentCore) {
    (
        Vehicle::new(i, Default::default(), 0),
        AgentCore::new(AgentConfig::new(sysid(i))),
    )
}

/// Drone `i`'s MAVLink system id.
fn sysid(i: usize) -> u8 {
    u8::try_from(i + 1).unwrap_or(u8::MAX)
}

/// Vehicle `sysid`'s messages `msgs` to its agent, over `link`.
fn to_agent(
    link: Link,
    sysid: u8,
    seq: &mut u8,
    bytes: &mut Vec<u8>,
    msgs: &[Outgoing],
    agent: &mut AgentCore,
) {
    let sent = msgs.iter().map(|o| (o.component, &o.msg));
    deliver(link, sysid, seq, bytes, sent, |h, m| {
        agent.on_message(h, m);
    });
}

/// Sends `msgs` (sending component, message) from `sysid` over `link`, calling `f` on each
/// message as it arrives.
fn deliver<'m>(
    link: Link,
    sysid: u8,
    seq: &mut u8,
    bytes: &mut Vec<u8>,
    msgs: impl IntoIterator<Item = (u8, &'m MavMessage)>,
    mut f: impl FnMut(&MavHeader, &MavMessage),
) {
    let mut header = |component: u8| {
        let h = MavHeader {
            system_id: u32::from(sysid),
            component_id: component,
            sequence: *seq,
        };
        *seq = seq.wrapping_add(1);
        h
    };
    match link {
        Link::Values => {
            for (component, msg) in msgs {
                f(&header(component), msg);
            }
        }
        Link::Bytes => {
            bytes.clear();
            for (component, msg) in msgs {
                frame::encode(header(component), msg, bytes);
            }
            frame::decode_datagram(bytes, &mut Default::default(), |h, m| f(&h, &m));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use reforest_agent::policy::{Policy, ScriptedPolicy};
    use reforest_sim::world::config::{ScenarioConfig, WorldConfig};

    /// Flies `stacks` with the scripted baseline for `steps` steps; the world's state hash
    /// after every step.
    fn fly(stacks: &mut Stacks, steps: usize) -> Vec<u64> {
        let mut policy = ScriptedPolicy::default();
        let (mut who, mut obs, mut acts) = (Vec::new(), Vec::new(), Vec::new());
        (0..steps)
            .map(|_| {
                stacks.sense();
                who.clear();
                obs.clear();
                for i in 0..stacks.agents().len() {
                    if let Some(Ok(o)) = stacks.observe(i) {
                        who.push(i);
                        obs.push(o);
                    }
                }
                policy.act(&obs, &mut acts).expect("scripted");
                for i in 0..stacks.agents().len() {
                    let a = who.iter().position(|&w| w == i).map(|k| acts[k]);
                    stacks.answer(i, a.as_ref());
                }
                stacks.step();
                stacks.env().state_hash()
            })
            .collect()
    }

    fn swarm(link: Link) -> Stacks {
        let mut cfg = ScenarioConfig::of(WorldConfig::new(7, 4, 2.0), 4);
        cfg.episode.respawn = false;
        Stacks::new(Env::new(cfg).expect("valid"), link)
    }

    /// Values instead of bytes change nothing: the same world, step for step, and the same
    /// agents, through bring-up, flight, drops and the radio.
    #[test]
    fn the_value_link_flies_exactly_as_the_byte_link() {
        let (mut bytes, mut values) = (swarm(Link::Bytes), swarm(Link::Values));
        assert_eq!(fly(&mut bytes, 1500), fly(&mut values, 1500));
        let stats = |s: &Stacks| s.agents().iter().map(|a| a.stats).collect::<Vec<_>>();
        assert_eq!(stats(&bytes), stats(&values));
        let s = stats(&values);
        assert!(
            s.iter().all(|a| a.takeoffs == 1 && a.decisions > 1000),
            "{s:?}"
        );
        assert!(s.iter().map(|a| a.drops).sum::<u64>() > 0, "{s:?}");
        assert!(s.iter().map(|a| a.radio_heard).sum::<u64>() > 0, "{s:?}");
    }
}
