//! The sockets: one UDP socket per vehicle for its agent link, a TCP listener per vehicle, the
//! GCS socket, the radio medium's socket; what comes in is decoded and handed to the server's
//! loop, what goes out is packed into datagrams ([`Outbox`], [`Links::flush`]).

use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::Arc;

use mavlink::MavHeader;
use reforest_bridge::dialect::MavMessage;
use reforest_bridge::frame::{self, DecodeStats, FrameDecoder};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, UdpSocket};
use tokio::sync::mpsc;

use super::tlog::Tlog;
use super::{LinkStats, MAX_DATAGRAM, ServerAddrs, ServerConfig};
use crate::vehicle::Outgoing;

/// Bytes queued for one TCP connection's writer task.
type TcpOut = mpsc::UnboundedSender<Arc<Vec<u8>>>;

/// Most GCS peers answered besides the configured destination.
const MAX_GCS_PEERS: usize = 16;

/// Where a message came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub(super) enum Link {
    /// Vehicle `i`'s agent link.
    Agent(usize),
    /// Vehicle `i`'s TCP connection number `conn`.
    Tcp(usize, u64),
    /// The GCS socket.
    Gcs,
    /// The radio medium.
    Radio,
}

/// What the socket tasks hand to the server's loop.
#[derive(Debug)]
pub(super) enum Inbound {
    Bytes {
        link: Link,
        from: SocketAddr,
        bytes: Vec<u8>,
    },
    TcpOpen {
        vehicle: usize,
        conn: u64,
        tx: TcpOut,
    },
    TcpClosed {
        vehicle: usize,
        conn: u64,
    },
}

/// Messages decoded from one datagram or TCP read, and where they came from.
#[derive(Debug)]
pub(super) struct Received {
    pub link: Link,
    pub from: SocketAddr,
    pub msgs: Vec<(MavHeader, MavMessage)>,
}

/// Every socket of the server.
#[derive(Debug)]
pub(super) struct Links {
    agent_out: Vec<SocketAddr>,
    gcs_out: Option<SocketAddr>,
    agent_socks: Vec<Arc<UdpSocket>>,
    agent_peer: Vec<Option<SocketAddr>>,
    gcs_sock: Option<Arc<UdpSocket>>,
    gcs_peers: Vec<SocketAddr>,
    pub radio_sock: Option<Arc<UdpSocket>>,
    /// The radio address of each agent, by sysid, learnt from what it sent.
    pub radio_peers: HashMap<u8, SocketAddr>,
    tcp_conns: Vec<Vec<(u64, TcpOut)>>,
    tcp_decoders: HashMap<(usize, u64), FrameDecoder>,
    pub rx: mpsc::UnboundedReceiver<Inbound>,
    /// Held so that `rx` stays open even with no socket tasks.
    _tx: mpsc::UnboundedSender<Inbound>,
    pub addrs: ServerAddrs,
    pub stats: LinkStats,
    buf: Vec<u8>,
}

/// Hands received bytes to the main loop; false once the server has stopped.
fn forward(
    tx: &mpsc::UnboundedSender<Inbound>,
    link: Link,
    from: SocketAddr,
    bytes: &[u8],
) -> bool {
    tx.send(Inbound::Bytes {
        link,
        from,
        bytes: bytes.to_vec(),
    })
    .is_ok()
}

fn spawn_udp_reader(sock: Arc<UdpSocket>, link: Link, tx: mpsc::UnboundedSender<Inbound>) {
    tokio::spawn(async move {
        let mut buf = vec![0u8; 65_536];
        loop {
            match sock.recv_from(&mut buf).await {
                Ok((n, from)) => {
                    if !forward(&tx, link, from, &buf[..n]) {
                        return;
                    }
                }
                // ICMP "port unreachable" from a peer that is not listening yet: keep going.
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionReset => continue,
                Err(_) => return,
            }
        }
    });
}

fn spawn_tcp_listener(listener: TcpListener, i: usize, tx: mpsc::UnboundedSender<Inbound>) {
    tokio::spawn(async move {
        let mut next_conn = 0u64;
        while let Ok((stream, _)) = listener.accept().await {
            let _ = stream.set_nodelay(true);
            let conn = next_conn;
            next_conn += 1;
            let from = stream
                .peer_addr()
                .unwrap_or_else(|_| SocketAddr::from(([0, 0, 0, 0], 0)));
            let (mut read, mut write) = stream.into_split();
            let (out_tx, mut out_rx) = mpsc::unbounded_channel::<Arc<Vec<u8>>>();
            if tx
                .send(Inbound::TcpOpen {
                    vehicle: i,
                    conn,
                    tx: out_tx,
                })
                .is_err()
            {
                return;
            }
            tokio::spawn(async move {
                while let Some(bytes) = out_rx.recv().await {
                    if write.write_all(&bytes).await.is_err() {
                        return;
                    }
                }
            });
            let tx = tx.clone();
            tokio::spawn(async move {
                let mut buf = vec![0u8; 16_384];
                loop {
                    match read.read(&mut buf).await {
                        Ok(0) | Err(_) => {
                            let _ = tx.send(Inbound::TcpClosed { vehicle: i, conn });
                            return;
                        }
                        Ok(k) => {
                            if !forward(&tx, Link::Tcp(i, conn), from, &buf[..k]) {
                                return;
                            }
                        }
                    }
                }
            });
        }
    });
}

impl Links {
    /// Binds every socket of `cfg` for `n` vehicles and starts their reader tasks.
    pub(super) async fn bind(cfg: &ServerConfig, n: usize) -> std::io::Result<Links> {
        let (tx, rx) = mpsc::unbounded_channel();
        let mut addrs = ServerAddrs::default();
        let mut agent_socks = Vec::new();
        if !cfg.agent_out.is_empty() {
            for i in 0..n {
                let sock = Arc::new(UdpSocket::bind(cfg.agent_bind).await?);
                addrs.agent.push(sock.local_addr()?);
                spawn_udp_reader(sock.clone(), Link::Agent(i), tx.clone());
                agent_socks.push(sock);
            }
        }
        for (i, addr) in cfg.tcp_listen.iter().enumerate().take(n) {
            let listener = TcpListener::bind(addr).await?;
            addrs.tcp.push(listener.local_addr()?);
            spawn_tcp_listener(listener, i, tx.clone());
        }
        let gcs_sock = match cfg.gcs_out {
            Some(_) => {
                let sock = Arc::new(UdpSocket::bind(cfg.gcs_bind).await?);
                addrs.gcs = Some(sock.local_addr()?);
                spawn_udp_reader(sock.clone(), Link::Gcs, tx.clone());
                Some(sock)
            }
            None => None,
        };
        let radio_sock = match cfg.radio_listen {
            Some(addr) => {
                let sock = Arc::new(UdpSocket::bind(addr).await?);
                addrs.radio = Some(sock.local_addr()?);
                spawn_udp_reader(sock.clone(), Link::Radio, tx.clone());
                Some(sock)
            }
            None => None,
        };
        Ok(Links {
            agent_out: cfg.agent_out.clone(),
            gcs_out: cfg.gcs_out,
            agent_peer: vec![None; agent_socks.len()],
            agent_socks,
            gcs_sock,
            gcs_peers: Vec::new(),
            radio_sock,
            radio_peers: HashMap::new(),
            tcp_conns: vec![Vec::new(); n],
            tcp_decoders: HashMap::new(),
            rx,
            _tx: tx,
            addrs,
            stats: LinkStats::default(),
            buf: Vec::with_capacity(512),
        })
    }

    /// Takes in what a socket task handed over: connections opened and closed are noted,
    /// bytes are decoded (and the sender remembered as a peer to answer, as ArduPilot's udpin
    /// does, in a bounded set).
    pub(super) fn receive(&mut self, inbound: Inbound) -> Option<Received> {
        match inbound {
            Inbound::TcpOpen { vehicle, conn, tx } => {
                self.tcp_conns[vehicle].push((conn, tx));
                self.tcp_decoders
                    .insert((vehicle, conn), FrameDecoder::new());
                None
            }
            Inbound::TcpClosed { vehicle, conn } => {
                self.tcp_conns[vehicle].retain(|(c, _)| *c != conn);
                if let Some(d) = self.tcp_decoders.remove(&(vehicle, conn)) {
                    self.stats.decode.add(&d.stats);
                }
                None
            }
            Inbound::Bytes { link, from, bytes } => {
                let mut msgs = Vec::new();
                match link {
                    Link::Tcp(v, c) => {
                        if let Some(d) = self.tcp_decoders.get_mut(&(v, c)) {
                            d.push(&bytes);
                            while let Some(r) = d.next_frame() {
                                if let Ok(m) = r {
                                    msgs.push(m);
                                }
                            }
                        }
                    }
                    _ => frame::decode_datagram(&bytes, &mut self.stats.decode, |h, m| {
                        msgs.push((h, m))
                    }),
                }
                match link {
                    Link::Agent(i) if Some(&from) != self.agent_out.get(i) => {
                        self.agent_peer[i] = Some(from)
                    }
                    Link::Gcs
                        if Some(from) != self.gcs_out
                            && !self.gcs_peers.contains(&from)
                            && self.gcs_peers.len() < MAX_GCS_PEERS =>
                    {
                        self.gcs_peers.push(from)
                    }
                    _ => {}
                }
                Some(Received { link, from, msgs })
            }
        }
    }

    /// Every datagram waiting on the radio socket now, as inbound bytes.
    pub(super) fn radio_now(&mut self) -> Vec<Inbound> {
        let mut got = Vec::new();
        if let Some(sock) = &self.radio_sock {
            let mut buf = std::mem::take(&mut self.buf);
            buf.resize(65_536, 0);
            while let Ok((n, from)) = sock.try_recv_from(&mut buf) {
                got.push(Inbound::Bytes {
                    link: Link::Radio,
                    from,
                    bytes: buf[..n].to_vec(),
                });
            }
            self.buf = buf;
        }
        got
    }

    /// Sends one encoded frame on the radio socket to `peer`.
    pub(super) fn send_radio(&mut self, header: MavHeader, msg: &MavMessage, peer: SocketAddr) {
        let Some(sock) = &self.radio_sock else {
            return;
        };
        self.buf.clear();
        frame::encode(header, msg, &mut self.buf);
        let _ = sock.try_send_to(&self.buf, peer);
        self.stats.radio_relayed += 1;
    }

    /// Sends vehicle `i`'s outbox on all of its links: UDP datagrams packed with whole
    /// frames up to [`MAX_DATAGRAM`] bytes (one syscall per datagram, not per message, which
    /// is what lets one core carry 100 vehicles), the whole buffer on TCP.
    pub(super) fn flush(&mut self, i: usize, outbox: &mut Outbox) {
        if outbox.bytes[i].is_empty() {
            return;
        }
        let bytes = std::mem::take(&mut outbox.bytes[i]);
        let ends = std::mem::take(&mut outbox.ends[i]);
        let mut start = 0;
        let mut k = 0;
        while k < ends.len() {
            // Take frames while they fit (a single frame always goes, whatever its size).
            let mut end = ends[k];
            k += 1;
            while k < ends.len() && ends[k] - start <= MAX_DATAGRAM {
                end = ends[k];
                k += 1;
            }
            let datagram = &bytes[start..end];
            if let Some(sock) = self.agent_socks.get(i) {
                if let Some(to) = self.agent_out.get(i) {
                    let _ = sock.try_send_to(datagram, *to);
                }
                if let Some(peer) = self.agent_peer[i] {
                    let _ = sock.try_send_to(datagram, peer);
                }
            }
            if let Some(sock) = &self.gcs_sock {
                if let Some(to) = self.gcs_out {
                    let _ = sock.try_send_to(datagram, to);
                }
                for peer in &self.gcs_peers {
                    let _ = sock.try_send_to(datagram, *peer);
                }
            }
            start = end;
        }
        if !self.tcp_conns[i].is_empty() {
            let shared = Arc::new(bytes.clone());
            self.tcp_conns[i].retain(|(_, tx)| tx.send(shared.clone()).is_ok());
        }
        let mut bytes = bytes;
        bytes.clear();
        outbox.bytes[i] = bytes;
        let mut ends = ends;
        ends.clear();
        outbox.ends[i] = ends;
    }
}

/// Encoded frames waiting to be sent, per vehicle, where each frame ends, and each
/// vehicle's per-component sequence numbers.
#[derive(Debug)]
pub(super) struct Outbox {
    bytes: Vec<Vec<u8>>,
    ends: Vec<Vec<usize>>,
    seq: Vec<[u8; 256]>,
    /// Frames encoded (counted once per message, whatever the number of links).
    pub sent: u64,
}

impl Outbox {
    pub(super) fn new(n: usize) -> Outbox {
        Outbox {
            bytes: vec![Vec::with_capacity(4096); n],
            ends: vec![Vec::with_capacity(64); n],
            seq: vec![[0u8; 256]; n],
            sent: 0,
        }
    }

    /// Encodes `msgs` (drained) from vehicle `i` with system id `sysid`, recording each
    /// frame in the tlog at `stamp_us`.
    pub(super) fn queue(
        &mut self,
        i: usize,
        sysid: u8,
        stamp_us: u64,
        msgs: &mut Vec<Outgoing>,
        tlog: &mut Tlog,
    ) {
        for o in msgs.drain(..) {
            let seq = &mut self.seq[i][usize::from(o.component)];
            let header = MavHeader {
                system_id: u32::from(sysid),
                component_id: o.component,
                sequence: *seq,
            };
            *seq = seq.wrapping_add(1);
            let start = self.bytes[i].len();
            frame::encode(header, &o.msg, &mut self.bytes[i]);
            self.ends[i].push(self.bytes[i].len());
            self.sent += 1;
            tlog.entry(stamp_us, &self.bytes[i][start..]);
        }
    }

    /// What is queued for every vehicle now (bytes, frame ends).
    pub(super) fn snapshot(&self) -> Vec<(Vec<u8>, Vec<usize>)> {
        self.bytes
            .iter()
            .cloned()
            .zip(self.ends.iter().cloned())
            .collect()
    }

    /// Queues for vehicle `i` exactly what a snapshot held (no new sequence numbers).
    pub(super) fn restore(&mut self, i: usize, (bytes, ends): &(Vec<u8>, Vec<usize>)) {
        self.bytes[i].clone_from(bytes);
        self.ends[i].clone_from(ends);
    }
}
