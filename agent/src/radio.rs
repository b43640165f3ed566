//! The mesh radio: one transport trait, the simulator's medium, and a UDP mesh for real radios.
//!
//! The paper's network: each decision, a drone hears the memory slots of at most 3 nearest
//! drones within 200 m. In SITL the simulator *is* the medium ([`SimMedium`]): agents send
//! `RF_MEM` when they save a location, and the medium applies range, the 3 nearest, loss and
//! latency, then relays `RF_NBR`. Over a real mesh radio nobody sits in the middle, so
//! [`UdpMesh`] broadcasts (or multicasts) the drone's position (`RF_POS`) every decision, with
//! its memory (`RF_MEM`) once it has one, and each receiver gates what it heard by the sender
//! positions carried in the messages ([`gate`]): the same rule, decided at the receiving end.
//! As in the simulator, a near drone with an empty memory slot still takes one of the three
//! places; it just delivers nothing.
//!
//! Both transports use non-blocking sockets and never wait: a lost or late datagram is simply
//! not heard this decision, and garbage is counted and dropped.
//!
//! Positions and memories are in the vehicles' shared local ENU frame (m). On real vehicles
//! that needs one EKF origin for the swarm (ArduPilot's `SET_GPS_GLOBAL_ORIGIN`).

use std::collections::BTreeMap;
use std::io;
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4, UdpSocket};

use mavlink::MavHeader;
use reforest_bridge::frame::{self, DecodeStats};
use reforest_bridge::medium::{self, RADIO_COMPONENT_ID, RadioPayload};

/// The paper's radio range, m ([`medium::RANGE_M`]).
pub const RANGE_M: f32 = medium::RANGE_M as f32;
/// The paper's neighbour count ([`medium::NEIGHBOURS`]).
pub use reforest_bridge::medium::NEIGHBOURS;

/// A way to talk to the neighbours.
pub trait RadioTransport: std::fmt::Debug + Send {
    /// What was heard since the last call, as neighbour memory locations (ENU, m), already
    /// limited to the nearest neighbours in range; `own_pos` is this drone's position.
    fn receive(&mut self, own_pos: Option<[f32; 3]>, heard: &mut Vec<RadioPayload>);

    /// Puts this decision's messages on the air: `outgoing` is what the agent core asked for
    /// (a new memory), `own_pos` the drone's position, `time_us` the vehicle's clock.
    fn send(&mut self, own_pos: Option<[f32; 3]>, outgoing: &[RadioPayload], time_us: u64);

    /// Datagrams that could not be decoded, and send errors, so far.
    fn errors(&self) -> u64;
}

/// What one neighbour said.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Heard {
    /// The sender's system id.
    pub from: u8,
    /// Where it was, ENU m.
    pub position: [f32; 3],
    /// Its memory slot, ENU m (None while empty).
    pub memory: Option<[f32; 3]>,
}

/// The receiver-side network rule: of the up-to-`k` nearest senders within `range_m` of `own`
/// (3-D distance, ties broken by the lower system id), the memories of those that have one,
/// nearest first. A sender heard twice counts once, with its latest message. Pure: values
/// in, values out.
pub fn gate(own: [f32; 3], heard: &[Heard], range_m: f32, k: usize) -> Vec<[f32; 3]> {
    let mut latest: BTreeMap<u8, Heard> = BTreeMap::new();
    for h in heard {
        latest.insert(h.from, *h);
    }
    let finite = latest.values().filter(|h| {
        h.position
            .iter()
            .chain(h.memory.iter().flatten())
            .all(|v| v.is_finite())
    });
    let mut near = Vec::new();
    medium::nearest(
        own,
        finite.map(|h| (h.from, h.position)),
        range_m,
        k,
        &mut near,
    );
    near.iter().filter_map(|from| latest[from].memory).collect()
}

fn encode_into(buf: &mut Vec<u8>, sysid: u8, seq: &mut u8, payload: RadioPayload, time_us: u64) {
    let header = MavHeader {
        system_id: u32::from(sysid),
        component_id: RADIO_COMPONENT_ID,
        sequence: *seq,
    };
    *seq = seq.wrapping_add(1);
    frame::encode(header, &medium::to_message(payload, time_us), buf);
}

/// The simulator's radio medium (`reforest sim` serves it on UDP 127.0.0.1:14600).
#[derive(Debug)]
pub struct SimMedium {
    sock: UdpSocket,
    medium: SocketAddr,
    sysid: u8,
    seq: u8,
    buf: Vec<u8>,
    stats: DecodeStats,
    send_errors: u64,
}

impl SimMedium {
    /// Binds an ephemeral loopback port and registers drone `sysid` with the medium.
    pub fn connect(medium: SocketAddr, sysid: u8) -> io::Result<Self> {
        let bind_ip = if medium.ip().is_loopback() {
            Ipv4Addr::LOCALHOST
        } else {
            Ipv4Addr::UNSPECIFIED
        };
        let sock = UdpSocket::bind(SocketAddrV4::new(bind_ip, 0))?;
        sock.set_nonblocking(true)?;
        let mut me = SimMedium {
            sock,
            medium,
            sysid,
            seq: 0,
            buf: vec![0; 65_536],
            stats: DecodeStats::default(),
            send_errors: 0,
        };
        // A heartbeat from the radio component registers this drone's address.
        let mut bytes = Vec::new();
        let header = MavHeader {
            system_id: u32::from(sysid),
            component_id: RADIO_COMPONENT_ID,
            sequence: 0,
        };
        frame::encode(
            header,
            &reforest_bridge::vocab::companion_heartbeat(),
            &mut bytes,
        );
        me.seq = 1;
        if me.sock.send_to(&bytes, medium).is_err() {
            me.send_errors += 1;
        }
        Ok(me)
    }
}

impl RadioTransport for SimMedium {
    fn receive(&mut self, _own_pos: Option<[f32; 3]>, heard: &mut Vec<RadioPayload>) {
        // The medium already applied range, the nearest three, loss and latency.
        while let Ok((n, _)) = self.sock.recv_from(&mut self.buf) {
            frame::decode_datagram(&self.buf[..n], &mut self.stats, |_, m| {
                if let Some(p @ RadioPayload::Neighbour(_)) = medium::from_message(&m) {
                    heard.push(p);
                }
            });
        }
    }

    fn send(&mut self, _own_pos: Option<[f32; 3]>, outgoing: &[RadioPayload], time_us: u64) {
        let mut bytes = Vec::new();
        for p in outgoing {
            encode_into(&mut bytes, self.sysid, &mut self.seq, *p, time_us);
        }
        if !bytes.is_empty() && self.sock.send_to(&bytes, self.medium).is_err() {
            self.send_errors += 1;
        }
    }

    fn errors(&self) -> u64 {
        self.stats.bad_frames + self.send_errors
    }
}

/// Settings of a [`UdpMesh`].
#[derive(Debug, Clone, PartialEq)]
pub struct MeshConfig {
    /// Where every drone sends: a multicast group, or a broadcast address, and the port.
    pub group: SocketAddrV4,
    /// The interface address to use (the mesh radio's IP); `0.0.0.0` lets the kernel pick.
    pub interface: Ipv4Addr,
    /// Range gate, m.
    pub range_m: f32,
    /// Neighbours kept.
    pub neighbours: usize,
}

impl MeshConfig {
    /// The paper's gate (200 m, 3 nearest) on `group` via `interface`.
    pub fn new(group: SocketAddrV4, interface: Ipv4Addr) -> Self {
        MeshConfig {
            group,
            interface,
            range_m: RANGE_M,
            neighbours: NEIGHBOURS,
        }
    }
}

/// The real-radio stand-in: every drone multicasts (or broadcasts) its position and memory;
/// receivers gate by range and keep the nearest.
#[derive(Debug)]
pub struct UdpMesh {
    sock: UdpSocket,
    cfg: MeshConfig,
    sysid: u8,
    seq: u8,
    memory: Option<[f32; 3]>,
    buf: Vec<u8>,
    heard: Vec<Heard>,
    stats: DecodeStats,
    send_errors: u64,
}

impl UdpMesh {
    /// Joins the mesh as drone `sysid`. Several processes on one machine may join the same
    /// group and port (the socket reuses the address).
    pub fn join(cfg: MeshConfig, sysid: u8) -> io::Result<Self> {
        use socket2::{Domain, Protocol, Socket, Type};
        let group = *cfg.group.ip();
        let s = Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP))?;
        s.set_reuse_address(true)?;
        s.set_reuse_port(true)?;
        if group.is_multicast() {
            s.set_multicast_if_v4(&cfg.interface)?;
            s.set_multicast_loop_v4(true)?;
            s.set_multicast_ttl_v4(1)?;
        } else {
            s.set_broadcast(true)?;
        }
        // Bound to the group (or broadcast) address itself, the socket hears only the mesh.
        s.bind(&SocketAddr::V4(cfg.group).into())?;
        if group.is_multicast() {
            s.join_multicast_v4(&group, &cfg.interface)?;
        }
        s.set_nonblocking(true)?;
        Ok(UdpMesh {
            sock: s.into(),
            cfg,
            sysid,
            seq: 0,
            memory: None,
            buf: vec![0; 65_536],
            heard: Vec::new(),
            stats: DecodeStats::default(),
            send_errors: 0,
        })
    }
}

impl RadioTransport for UdpMesh {
    fn receive(&mut self, own_pos: Option<[f32; 3]>, heard: &mut Vec<RadioPayload>) {
        self.heard.clear();
        while let Ok((n, _)) = self.sock.recv_from(&mut self.buf) {
            // One datagram = one sender's RF_POS and, once it has one, its RF_MEM.
            let (mut from, mut pos, mut mem) = (None, None, None);
            frame::decode_datagram(&self.buf[..n], &mut self.stats, |h, m| {
                match medium::from_message(&m) {
                    Some(RadioPayload::Position(p)) => pos = Some(p),
                    Some(RadioPayload::Memory(v)) => mem = Some(v),
                    _ => return,
                }
                from = u8::try_from(h.system_id).ok();
            });
            if let (Some(from), Some(position)) = (from, pos) {
                if from != self.sysid {
                    self.heard.push(Heard {
                        from,
                        position,
                        memory: mem,
                    });
                }
            }
        }
        if let Some(own) = own_pos {
            heard.extend(
                gate(own, &self.heard, self.cfg.range_m, self.cfg.neighbours)
                    .into_iter()
                    .map(RadioPayload::Neighbour),
            );
        }
    }

    fn send(&mut self, own_pos: Option<[f32; 3]>, outgoing: &[RadioPayload], time_us: u64) {
        for p in outgoing {
            if let RadioPayload::Memory(v) = p {
                self.memory = Some(*v);
            }
        }
        // The position always goes out, so that a near drone with an empty slot still takes
        // its place among a receiver's three, as in the simulator's medium.
        let Some(pos) = own_pos else {
            return;
        };
        let (id, seq) = (self.sysid, &mut self.seq);
        let mut bytes = Vec::new();
        encode_into(&mut bytes, id, seq, RadioPayload::Position(pos), time_us);
        if let Some(mem) = self.memory {
            encode_into(&mut bytes, id, seq, RadioPayload::Memory(mem), time_us);
        }
        if self.sock.send_to(&bytes, self.cfg.group).is_err() {
            self.send_errors += 1;
        }
    }

    fn errors(&self) -> u64 {
        self.stats.bad_frames + self.send_errors
    }
}

/// Where the radio is, as `--radio` spells it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RadioUrl {
    /// The simulator's medium: `sim:IP:PORT`, or a bare `IP:PORT`.
    Sim(SocketAddr),
    /// A UDP mesh: `mesh:GROUP:PORT` or `mesh:GROUP:PORT@IFACE` (multicast group or
    /// broadcast address; the interface defaults to 0.0.0.0).
    Mesh(SocketAddrV4, Ipv4Addr),
}

impl std::str::FromStr for RadioUrl {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || {
            format!(
                "--radio {s:?}: expected sim:IP:PORT (the simulator's medium, e.g. sim:127.0.0.1:14600) or mesh:GROUP:PORT[@IFACE] (e.g. mesh:239.255.76.67:14700@127.0.0.1)"
            )
        };
        if let Some(rest) = s.strip_prefix("mesh:") {
            let (addr, iface) = match rest.split_once('@') {
                Some((a, i)) => (a, i.parse::<Ipv4Addr>().map_err(|_| bad())?),
                None => (rest, Ipv4Addr::UNSPECIFIED),
            };
            let addr: SocketAddrV4 = addr.parse().map_err(|_| bad())?;
            return Ok(RadioUrl::Mesh(addr, iface));
        }
        let addr = s.strip_prefix("sim:").unwrap_or(s);
        addr.parse().map(RadioUrl::Sim).map_err(|_| bad())
    }
}

impl RadioUrl {
    /// Opens the transport for drone `sysid`.
    pub fn open(self, sysid: u8) -> io::Result<Box<dyn RadioTransport>> {
        Ok(match self {
            RadioUrl::Sim(a) => Box::new(SimMedium::connect(a, sysid)?),
            RadioUrl::Mesh(group, iface) => {
                Box::new(UdpMesh::join(MeshConfig::new(group, iface), sysid)?)
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn h(from: u8, position: [f32; 3], memory: [f32; 3]) -> Heard {
        Heard {
            from,
            position,
            memory: Some(memory),
        }
    }

    #[test]
    fn the_gate_keeps_the_three_nearest_in_range() {
        let own = [0.0, 0.0, 50.0];
        let heard = [
            h(2, [150.0, 0.0, 50.0], [2.0; 3]),
            h(3, [10.0, 0.0, 50.0], [3.0; 3]),
            h(4, [0.0, 199.0, 50.0], [4.0; 3]),
            h(5, [0.0, 0.0, 251.0], [5.0; 3]), // 201 m away, above
            h(6, [-50.0, 0.0, 50.0], [6.0; 3]),
        ];
        assert_eq!(
            gate(own, &heard, 200.0, 3),
            vec![[3.0; 3], [6.0; 3], [2.0; 3]]
        );
        assert_eq!(
            gate(own, &heard, 200.0, 10).len(),
            4,
            "201 m is out of range"
        );
        assert!(gate(own, &heard, 5.0, 3).is_empty());
    }

    #[test]
    fn the_gate_breaks_ties_by_sysid_and_counts_a_sender_once() {
        let own = [0.0; 3];
        let heard = [
            h(9, [10.0, 0.0, 0.0], [9.0; 3]),
            h(4, [0.0, 10.0, 0.0], [4.0; 3]),
            h(4, [0.0, 0.0, 10.0], [44.0; 3]), // the latest from 4 wins
            h(7, [f32::NAN, 0.0, 0.0], [7.0; 3]),
        ];
        assert_eq!(gate(own, &heard, 200.0, 3), vec![[44.0; 3], [9.0; 3]]);
    }

    #[test]
    fn a_near_drone_without_a_memory_still_takes_its_place() {
        let own = [0.0; 3];
        let silent = |from, x| Heard {
            from,
            position: [x, 0.0, 0.0],
            memory: None,
        };
        let heard = [
            silent(2, 5.0),
            silent(3, 6.0),
            h(4, [7.0, 0.0, 0.0], [4.0; 3]),
            h(5, [8.0, 0.0, 0.0], [5.0; 3]),
        ];
        assert_eq!(
            gate(own, &heard, 200.0, 3),
            vec![[4.0; 3]],
            "5 is the fourth nearest"
        );
    }

    #[test]
    fn radio_urls() {
        assert_eq!(
            "127.0.0.1:14600".parse(),
            Ok(RadioUrl::Sim("127.0.0.1:14600".parse().expect("addr")))
        );
        assert_eq!(
            "sim:127.0.0.1:14600".parse(),
            Ok(RadioUrl::Sim("127.0.0.1:14600".parse().expect("addr")))
        );
        assert_eq!(
            "mesh:239.255.76.67:14700@127.0.0.1".parse(),
            Ok(RadioUrl::Mesh(
                "239.255.76.67:14700".parse().expect("addr"),
                Ipv4Addr::LOCALHOST
            ))
        );
        let err = "mesh:nowhere".parse::<RadioUrl>().expect_err("no address");
        assert!(err.contains("expected sim:IP:PORT"), "{err}");
    }

    /// Three drones on one loopback multicast group: each hears the others' memories, gated.
    #[test]
    fn udp_mesh_over_loopback_multicast() {
        // A port per test run avoids cross-talk with a parallel run.
        let port = 20_000 + (std::process::id() % 20_000) as u16;
        let group = SocketAddrV4::new(Ipv4Addr::new(239, 255, 76, 67), port);
        let mut cfg = MeshConfig::new(group, Ipv4Addr::LOCALHOST);
        cfg.range_m = 100.0;
        let mut a = UdpMesh::join(cfg.clone(), 1).expect("join the loopback multicast group");
        let mut b = UdpMesh::join(cfg.clone(), 2).expect("join");
        let mut c = UdpMesh::join(cfg, 3).expect("join");
        let (pa, pb, pc) = ([0.0, 0.0, 20.0], [50.0, 0.0, 20.0], [500.0, 0.0, 20.0]);
        // a has no memory yet: it sends its position only.
        a.send(Some(pa), &[], 0);
        b.send(Some(pb), &[RadioPayload::Memory([1.0, 2.0, 3.0])], 0);
        c.send(Some(pc), &[RadioPayload::Memory([7.0, 8.0, 9.0])], 0);
        let mut heard_a = Vec::new();
        let mut heard_c = Vec::new();
        for _ in 0..200 {
            a.receive(Some(pa), &mut heard_a);
            c.receive(Some(pc), &mut heard_c);
            if !heard_a.is_empty() {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        assert_eq!(
            heard_a,
            vec![RadioPayload::Neighbour([1.0, 2.0, 3.0])],
            "c is 500 m away"
        );
        assert!(
            heard_c.is_empty(),
            "c is out of everyone's range: {heard_c:?}"
        );
        // Its memory keeps going out every decision once set.
        b.send(Some(pb), &[], 1000);
        let mut again = Vec::new();
        for _ in 0..200 {
            a.receive(Some(pa), &mut again);
            if !again.is_empty() {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        assert_eq!(again, vec![RadioPayload::Neighbour([1.0, 2.0, 3.0])]);
        assert_eq!(a.errors() + b.errors() + c.errors(), 0);
    }
}
