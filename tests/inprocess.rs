//! The agent core flying the vehicle core over an in-memory MAVLink link (real frames,
//! no sockets, no processes): the scripted baseline bringing a swarm up, planting seeds and
//! coming home, step for step like SITL would.

use reforest_agent::core::{AgentConfig, AgentCore, Phase};
use reforest_agent::policy::{Policy, PolicyAction, ScriptedPolicy};
use reforest_bridge::frame;
use reforest_bridge::mavlink::MavHeader;
use reforest_bridge::medium::RadioPayload;
use reforest_sim::config::{ScenarioConfig, WorldConfig};
use reforest_sim::env::{Control, Env};
use reforest_sim::vehicle::{Outgoing, Vehicle, View};

const AGENT_COMPONENT: u8 = 191;

/// Sends `msgs` through real MAVLink bytes, calling `f` on each decoded message.
fn wire(
    sysid: u8,
    component: u8,
    seq: &mut u8,
    msgs: impl IntoIterator<Item = reforest_bridge::dialect::MavMessage>,
    mut f: impl FnMut(&MavHeader, &reforest_bridge::dialect::MavMessage),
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

struct Swarm {
    env: Env,
    vehicles: Vec<Vehicle>,
    agents: Vec<AgentCore>,
    policy: ScriptedPolicy,
    seq: Vec<[u8; 2]>,
}

impl Swarm {
    fn new(seed: u64, n: usize) -> Swarm {
        let mut cfg = ScenarioConfig {
            world: WorldConfig {
                seed,
                difficulty: 5,
                cell_m: 1.0,
            },
            ..Default::default()
        };
        cfg.drones.count = n;
        cfg.episode.respawn = false;
        cfg.episode.steps = 100_000_000;
        let env = Env::new(cfg).expect("env");
        Swarm {
            vehicles: (0..n)
                .map(|i| Vehicle::new(i, Default::default(), 0))
                .collect(),
            agents: (0..n)
                .map(|i| AgentCore::new(AgentConfig::new(i as u8 + 1)))
                .collect(),
            policy: ScriptedPolicy::default(),
            seq: vec![[0; 2]; n],
            env,
        }
    }

    fn view(env: &Env, i: usize) -> (reforest_sim::env::Drone, [f32; 256]) {
        (env.drones()[i].clone(), env.frames()[i])
    }

    fn step(&mut self, outcomes: &[reforest_sim::env::DroneStep]) {
        let n = self.vehicles.len();
        let now = self.env.time();
        // Vehicles -> agents: telemetry and events of the step just taken.
        for i in 0..n {
            let (d, frame_px) = Self::view(&self.env, i);
            let view = View {
                drone: &d,
                world: self.env.world(),
                limits: self.env.limits(),
            };
            let mut out: Vec<Outgoing> = Vec::new();
            self.vehicles[i].report(
                now,
                &view,
                &outcomes.get(i).copied().unwrap_or_default(),
                &frame_px,
                &mut out,
            );
            let agent = &mut self.agents[i];
            let sys = self.vehicles[i].sysid();
            for o in out {
                wire(sys, o.component, &mut self.seq[i][0], [o.msg], |h, m| {
                    agent.on_message(h, m);
                });
            }
            let inbox: Vec<RadioPayload> = self.env.inboxes()[i]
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
        // Agents decide in one batch.
        let mut who = Vec::new();
        let mut batch = Vec::new();
        for (i, a) in self.agents.iter_mut().enumerate() {
            if let Some(Ok(o)) = a.observe() {
                who.push(i);
                batch.push(o);
            }
        }
        let mut actions: Vec<PolicyAction> = Vec::new();
        self.policy.act(&batch, &mut actions).expect("acts");
        // Agents -> vehicles.
        for i in 0..n {
            let action = who.iter().position(|&w| w == i).map(|k| actions[k]);
            let (mut out, mut radio) = (Vec::new(), Vec::new());
            self.agents[i].step(action.as_ref(), &mut out, &mut radio);
            for p in radio {
                if let RadioPayload::Memory(v) = p {
                    self.env.drone_mut(i).memory_enu_m = Some(nalgebra_vec(v));
                }
            }
            let (d, _) = Self::view(&self.env, i);
            let view = View {
                drone: &d,
                world: self.env.world(),
                limits: self.env.limits(),
            };
            let vehicle = &mut self.vehicles[i];
            let mut replies = Vec::new();
            wire(
                i as u8 + 1,
                AGENT_COMPONENT,
                &mut self.seq[i][1],
                out,
                |h, m| {
                    if vehicle.accepts(m) {
                        vehicle.handle(now, h, m, &view, &mut replies);
                    }
                },
            );
            // Replies (ACKs) reach the agent before the next step, as on a fast link.
            let agent = &mut self.agents[i];
            let sys = vehicle.sysid();
            for o in replies {
                wire(sys, o.component, &mut self.seq[i][0], [o.msg], |h, m| {
                    agent.on_message(h, m);
                });
            }
        }
    }

    fn run(&mut self, steps: usize) {
        let mut outcomes = Vec::new();
        for _ in 0..steps {
            self.step(&outcomes);
            let now = self.env.time();
            let mut controls: Vec<Control> = Vec::new();
            for i in 0..self.vehicles.len() {
                let (d, _) = Self::view(&self.env, i);
                let view = View {
                    drone: &d,
                    world: self.env.world(),
                    limits: self.env.limits(),
                };
                let mut out = Vec::new();
                controls.push(self.vehicles[i].control(now, &view, &mut out));
            }
            outcomes = self.env.step_controls(&controls).drones.to_vec();
        }
    }
}

fn nalgebra_vec(v: [f32; 3]) -> nalgebra::Vector3<f64> {
    nalgebra::Vector3::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2]))
}

#[test]
fn scripted_swarm_comes_up_plants_and_returns_over_mavlink() {
    let mut swarm = Swarm::new(23, 4);
    swarm.run(4000);
    let c = swarm.env.counters();
    let drops: u64 = c.iter().map(|c| c.drops).sum();
    let planted: f64 = c.iter().map(|c| c.drop_proximity_reward).sum();
    let recharges: u64 = c.iter().map(|c| c.recharges).sum();
    let crashes: u64 = c.iter().map(|c| c.crashes).sum();
    eprintln!(
        "drops {drops}, proximity reward {planted:.1}, recharges {recharges}, crashes {crashes}"
    );
    for (i, a) in swarm.agents.iter().enumerate() {
        eprintln!("agent {i}: {:?} {:?}", a.phase(), a.stats);
    }
    assert!(
        swarm.agents.iter().all(|a| a.stats.takeoffs >= 1),
        "every drone took off"
    );
    assert!(drops >= 4, "the scripted baseline drops seeds: {drops}");
    assert!(planted > 0.0, "some drops are worth something");
    assert!(
        recharges >= 1,
        "and it comes home to be serviced: {recharges}"
    );
    assert_eq!(crashes, 0);
    assert!(swarm.agents.iter().any(|a| a.phase() == Phase::Flying));
}
