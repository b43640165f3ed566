//! The sockets: one UDP socket per vehicle for its agent link, a TCP listener per vehicle, the
//! GCS socket, the radio medium's socket; what comes in is decoded and handed to the server's
//! loop, what goes out is packed into datagrams ([`Outbox`], [`Links::flush`]).

use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use mavlink::MavHeader;
use reforest_bridge::dialect::MavMessage;
use reforest_bridge::frame::{self, FrameDecoder};
use reforest_bridge::signing::{self, Signer, SigningKey, Verifier};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, UdpSocket};
use tokio::sync::{OwnedSemaphorePermit, Semaphore, mpsc, oneshot};
use tokio::time::Instant;

use super::faults::FaultDraws;
use super::tlog::Tlog;
use super::{LinkStats, MAX_DATAGRAM, ServerAddrs, ServerConfig};
use crate::vehicle::Outgoing;

/// Most GCS peers answered besides the configured destination: when full, the one quiet the
/// longest makes room, so a new ground station is always answered.
const MAX_GCS_PEERS: usize = 16;

/// A GCS peer that has sent nothing for this long is no longer answered.
pub(super) const GCS_PEER_TIMEOUT: Duration = Duration::from_secs(10);

/// Most received bytes one socket (or TCP connection) may have waiting for the server's loop.
/// A UDP datagram beyond it is dropped and counted; a TCP reader waits (TCP's own flow
/// control then slows the sender).
pub(super) const INBOUND_BUDGET: usize = 256 * 1024;

/// On the GCS socket, each sender's own share: one ground station's flood cannot crowd out
/// another's commands. At most [`MAX_TRACKED_PEERS`] senders have their own share at a time
/// (those with nothing queued make room); beyond them the socket's budget is shared.
const PEER_BUDGET: usize = 64 * 1024;
const MAX_TRACKED_PEERS: usize = 256;

/// Kernel send buffer of a TCP connection (fixed, so the kernel does not grow it to
/// megabytes for a client that does not read).
const TCP_SEND_BUFFER: usize = 128 * 1024;

/// Most bytes queued for one TCP client by default (`ServerConfig::tcp_backlog_bytes`): one
/// that does not read is disconnected beyond it.
pub(super) const TCP_BACKLOG: usize = 1024 * 1024;

/// Bytes queued for one TCP connection's writer task, each batch holding its share of the
/// connection's backlog budget.
#[derive(Debug)]
pub(super) struct TcpOut {
    tx: mpsc::UnboundedSender<(Arc<Vec<u8>>, OwnedSemaphorePermit)>,
    backlog: Arc<Semaphore>,
}

/// What the socket tasks dropped or cut off, counted where it happens.
#[derive(Debug, Default)]
struct Dropped {
    datagrams: AtomicU64,
    bytes: AtomicU64,
}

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
        /// The bytes' share of their socket's inbound budget, returned when handled.
        permit: Option<OwnedSemaphorePermit>,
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
    /// Commands of ids the dialect lacks, to be refused UNSUPPORTED.
    pub unknown: Vec<frame::UnknownCommand>,
    /// Mission-protocol messages for the fence or rally list, with their `mission_type`.
    pub other_lists: Vec<(MavHeader, MavMessage, u8)>,
}

/// Every socket of the server.
#[derive(Debug)]
pub(super) struct Links {
    agent_out: Vec<SocketAddr>,
    gcs_out: Option<SocketAddr>,
    agent_socks: Vec<Arc<UdpSocket>>,
    agent_peer: Vec<Option<SocketAddr>>,
    /// Injected faults on each vehicle's agent link, vehicle to controller.
    agent_faults: Vec<Option<FaultDraws>>,
    gcs_sock: Option<Arc<UdpSocket>>,
    /// Ground stations that wrote to the GCS socket, and when each last did.
    gcs_peers: Vec<(SocketAddr, Instant)>,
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
    dropped: Arc<Dropped>,
    /// With signing: the judge of every frame on the vehicle links.
    verifier: Option<Verifier>,
    /// A key a signed SETUP_SIGNING brought, for the outbox to sign with.
    new_key: Option<SigningKey>,
    buf: Vec<u8>,
}

/// Hands received bytes to the main loop; false once the server has stopped.
fn forward(
    tx: &mpsc::UnboundedSender<Inbound>,
    link: Link,
    from: SocketAddr,
    bytes: &[u8],
    permit: OwnedSemaphorePermit,
) -> bool {
    tx.send(Inbound::Bytes {
        link,
        from,
        bytes: bytes.to_vec(),
        permit: Some(permit),
    })
    .is_ok()
}

/// `n` bytes' worth of permits (at least one, so that an empty datagram is counted too).
fn permits(n: usize) -> u32 {
    u32::try_from(n.max(1)).unwrap_or(u32::MAX)
}

fn spawn_udp_reader(
    sock: Arc<UdpSocket>,
    link: Link,
    tx: mpsc::UnboundedSender<Inbound>,
    dropped: Arc<Dropped>,
    mut faults: Option<FaultDraws>,
) {
    let budget = Arc::new(Semaphore::new(INBOUND_BUDGET));
    let per_peer = link == Link::Gcs;
    let mut peers: HashMap<SocketAddr, Arc<Semaphore>> = HashMap::new();
    tokio::spawn(async move {
        let mut buf = vec![0u8; 65_536];
        loop {
            match sock.recv_from(&mut buf).await {
                Ok((n, from)) => {
                    let share = if per_peer {
                        if !peers.contains_key(&from) && peers.len() >= MAX_TRACKED_PEERS {
                            peers.retain(|_, s| s.available_permits() < PEER_BUDGET);
                        }
                        if peers.len() < MAX_TRACKED_PEERS || peers.contains_key(&from) {
                            peers
                                .entry(from)
                                .or_insert_with(|| Arc::new(Semaphore::new(PEER_BUDGET)))
                                .clone()
                        } else {
                            budget.clone()
                        }
                    } else {
                        budget.clone()
                    };
                    // A flood fills this socket's (or this sender's) budget and is dropped
                    // here, counted; other sockets' datagrams are not queued behind it.
                    let Ok(permit) = share.try_acquire_many_owned(permits(n)) else {
                        dropped.datagrams.fetch_add(1, Ordering::Relaxed);
                        dropped.bytes.fetch_add(n as u64, Ordering::Relaxed);
                        continue;
                    };
                    let Some(f) = faults.as_mut() else {
                        if !forward(&tx, link, from, &buf[..n], permit) {
                            return;
                        }
                        continue;
                    };
                    // Injected faults: each copy (none if lost) arrives after its delay.
                    let mut permit = Some(permit);
                    for delay in f.copies() {
                        let (tx, bytes) = (tx.clone(), buf[..n].to_vec());
                        let p = match permit.take() {
                            Some(p) => p,
                            None => match budget.clone().try_acquire_many_owned(permits(n)) {
                                Ok(p) => p,
                                Err(_) => continue,
                            },
                        };
                        tokio::spawn(async move {
                            tokio::time::sleep(delay).await;
                            forward(&tx, link, from, &bytes, p);
                        });
                    }
                }
                // ICMP "port unreachable" from a peer that is not listening yet: keep going.
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionReset => continue,
                Err(_) => return,
            }
        }
    });
}

fn spawn_tcp_listener(
    listener: TcpListener,
    i: usize,
    backlog: usize,
    tx: mpsc::UnboundedSender<Inbound>,
) {
    tokio::spawn(async move {
        let mut next_conn = 0u64;
        while let Ok((stream, _)) = listener.accept().await {
            let _ = stream.set_nodelay(true);
            let _ = socket2::SockRef::from(&stream).set_send_buffer_size(TCP_SEND_BUFFER);
            let conn = next_conn;
            next_conn += 1;
            let from = stream
                .peer_addr()
                .unwrap_or_else(|_| SocketAddr::from(([0, 0, 0, 0], 0)));
            let (mut read, mut write) = stream.into_split();
            let (out_tx, mut out_rx) = mpsc::unbounded_channel::<(Arc<Vec<u8>>, _)>();
            let out = TcpOut {
                tx: out_tx,
                backlog: Arc::new(Semaphore::new(backlog)),
            };
            if tx
                .send(Inbound::TcpOpen {
                    vehicle: i,
                    conn,
                    tx: out,
                })
                .is_err()
            {
                return;
            }
            // The writer ends when the server drops the connection (a client over its
            // backlog, or shutdown) or a write fails; the reader then ends too, which closes
            // the socket and frees what it held.
            let (gone_tx, mut gone_rx) = oneshot::channel::<()>();
            tokio::spawn(async move {
                while let Some((bytes, _permit)) = out_rx.recv().await {
                    if write.write_all(&bytes).await.is_err() {
                        break;
                    }
                }
                drop(gone_tx);
            });
            let tx = tx.clone();
            tokio::spawn(async move {
                let budget = Arc::new(Semaphore::new(INBOUND_BUDGET));
                let mut buf = vec![0u8; 16_384];
                loop {
                    let k = tokio::select! {
                        r = read.read(&mut buf) => match r {
                            Ok(0) | Err(_) => break,
                            Ok(k) => k,
                        },
                        _ = &mut gone_rx => break,
                    };
                    // Waits while this connection's earlier bytes are unhandled: the kernel
                    // buffer fills and TCP slows the sender down.
                    let Ok(permit) = budget.clone().acquire_many_owned(permits(k)).await else {
                        break;
                    };
                    if !forward(&tx, Link::Tcp(i, conn), from, &buf[..k], permit) {
                        return;
                    }
                }
                let _ = tx.send(Inbound::TcpClosed { vehicle: i, conn });
            });
        }
    });
}

impl Links {
    /// Binds every socket of `cfg` for `n` vehicles and starts their reader tasks.
    pub(super) async fn bind(cfg: &ServerConfig, n: usize) -> std::io::Result<Links> {
        let (tx, rx) = mpsc::unbounded_channel();
        let dropped = Arc::new(Dropped::default());
        let seed = cfg.scenario.world.seed;
        let mut addrs = ServerAddrs::default();
        let mut agent_socks = Vec::new();
        if !cfg.agent_out.is_empty() {
            for i in 0..n {
                let sock = Arc::new(UdpSocket::bind(cfg.agent_bind).await?);
                addrs.agent.push(sock.local_addr()?);
                let faults = (!cfg.link_faults.is_none())
                    .then(|| FaultDraws::new(cfg.link_faults, seed, 2 * i as u64 + 1));
                spawn_udp_reader(
                    sock.clone(),
                    Link::Agent(i),
                    tx.clone(),
                    dropped.clone(),
                    faults,
                );
                agent_socks.push(sock);
            }
        }
        for (i, addr) in cfg.tcp_listen.iter().enumerate().take(n) {
            let listener = TcpListener::bind(addr).await?;
            addrs.tcp.push(listener.local_addr()?);
            spawn_tcp_listener(listener, i, cfg.tcp_backlog_bytes, tx.clone());
        }
        let gcs_sock = match cfg.gcs_out {
            Some(_) => {
                let sock = Arc::new(UdpSocket::bind(cfg.gcs_bind).await?);
                addrs.gcs = Some(sock.local_addr()?);
                spawn_udp_reader(sock.clone(), Link::Gcs, tx.clone(), dropped.clone(), None);
                Some(sock)
            }
            None => None,
        };
        let radio_sock = match cfg.radio_listen {
            Some(addr) => {
                let sock = Arc::new(UdpSocket::bind(addr).await?);
                addrs.radio = Some(sock.local_addr()?);
                spawn_udp_reader(sock.clone(), Link::Radio, tx.clone(), dropped.clone(), None);
                Some(sock)
            }
            None => None,
        };
        Ok(Links {
            agent_out: cfg.agent_out.clone(),
            gcs_out: cfg.gcs_out,
            agent_peer: vec![None; agent_socks.len()],
            agent_faults: (0..agent_socks.len())
                .map(|i| {
                    (!cfg.link_faults.is_none())
                        .then(|| FaultDraws::new(cfg.link_faults, seed, 2 * i as u64))
                })
                .collect(),
            agent_socks,
            gcs_sock,
            gcs_peers: Vec::new(),
            radio_sock,
            radio_peers: HashMap::new(),
            tcp_conns: (0..n).map(|_| Vec::new()).collect(),
            tcp_decoders: HashMap::new(),
            rx,
            _tx: tx,
            addrs,
            stats: LinkStats::default(),
            dropped,
            verifier: cfg.signing.clone().map(Verifier::new),
            new_key: None,
            buf: Vec::with_capacity(512),
        })
    }

    /// Takes in what a socket task handed over: connections opened and closed are noted,
    /// bytes are decoded (and the sender remembered as a peer to answer, as ArduPilot's udpin
    /// does, in a bounded set).
    pub(super) fn receive(&mut self, inbound: Inbound, now_us: u64) -> Option<Received> {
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
            Inbound::Bytes {
                link,
                from,
                bytes,
                permit: _permit,
            } => {
                let mut msgs = Vec::new();
                // The radio medium is not signed; every vehicle link is, with a key.
                let mut verifier = match link {
                    Link::Radio => None,
                    _ => self.verifier.as_mut(),
                };
                let now = signing::timestamp_of_unix_us(now_us);
                let mut new_key = None;
                let mut unknown = Vec::new();
                let mut other_lists = Vec::new();
                let mut take =
                    |h: MavHeader, m: Result<MavMessage, frame::UnknownCommand>, raw: &[u8]| {
                        if let Some(v) = verifier.as_deref_mut() {
                            if !v.check(raw, now).accepted() {
                                return;
                            }
                        }
                        let m = match m {
                            Ok(m) => m,
                            Err(u) => return unknown.push(u),
                        };
                        if let Some(v) = verifier.as_deref_mut() {
                            // A signed SETUP_SIGNING changes the key from the next frame on.
                            if let Some(k) = signing::setup_key(&m) {
                                v.set_key(k.clone());
                                new_key = Some(k);
                            }
                        }
                        // The fence or rally list: the dialect lost `mission_type`.
                        match frame::mission_type_of(raw) {
                            Some(t) if t != 0 => other_lists.push((h, m, t)),
                            _ => msgs.push((h, m)),
                        }
                    };
                match link {
                    Link::Tcp(v, c) => {
                        if let Some(d) = self.tcp_decoders.get_mut(&(v, c)) {
                            d.push(&bytes);
                            while let Some(r) = d.next_frame() {
                                match r {
                                    Ok((h, m)) => take(h, Ok(m), d.last_frame()),
                                    Err(frame::Rejected::UnknownCommand(u)) => {
                                        take(MavHeader::default(), Err(u), d.last_frame())
                                    }
                                    Err(_) => {}
                                }
                            }
                        }
                    }
                    _ => {
                        let take = std::cell::RefCell::new(take);
                        frame::decode_datagram_all(
                            &bytes,
                            &mut self.stats.decode,
                            |h, m, raw| (take.borrow_mut())(h, Ok(m), raw),
                            |u, raw| (take.borrow_mut())(MavHeader::default(), Err(u), raw),
                        )
                    }
                }
                if new_key.is_some() {
                    self.new_key = new_key;
                }
                match link {
                    Link::Agent(i) if Some(&from) != self.agent_out.get(i) => {
                        self.agent_peer[i] = Some(from)
                    }
                    Link::Gcs if Some(from) != self.gcs_out => self.note_gcs_peer(from),
                    _ => {}
                }
                Some(Received {
                    link,
                    from,
                    msgs,
                    unknown,
                    other_lists,
                })
            }
        }
    }

    /// Remembers `from` as a ground station to answer: known ones are refreshed; a new one
    /// takes the place of the one quiet the longest when the set is full.
    fn note_gcs_peer(&mut self, from: SocketAddr) {
        let now = Instant::now();
        if let Some(p) = self.gcs_peers.iter_mut().find(|(a, _)| *a == from) {
            p.1 = now;
            return;
        }
        if self.gcs_peers.len() >= MAX_GCS_PEERS {
            if let Some(k) = (0..self.gcs_peers.len()).min_by_key(|&k| self.gcs_peers[k].1) {
                self.gcs_peers.swap_remove(k);
                self.stats.gcs_peers_evicted += 1;
            }
        }
        self.gcs_peers.push((from, now));
    }

    /// The key a signed SETUP_SIGNING brought since the last call.
    pub(super) fn take_new_key(&mut self) -> Option<SigningKey> {
        self.new_key.take()
    }

    /// Forgets ground stations quiet for [`GCS_PEER_TIMEOUT`].
    pub(super) fn expire_gcs_peers(&mut self) {
        let now = Instant::now();
        let before = self.gcs_peers.len();
        self.gcs_peers
            .retain(|(_, seen)| now.duration_since(*seen) < GCS_PEER_TIMEOUT);
        self.stats.gcs_peers_evicted += (before - self.gcs_peers.len()) as u64;
    }

    /// The link statistics, with what the socket tasks dropped.
    pub(super) fn stats(&self) -> LinkStats {
        let mut s = self.stats;
        for d in self.tcp_decoders.values() {
            s.decode.add(&d.stats);
        }
        s.signing = self.verifier.as_ref().map(|v| v.stats).unwrap_or_default();
        s.dropped_datagrams = self.dropped.datagrams.load(Ordering::Relaxed);
        s.dropped_bytes = self.dropped.bytes.load(Ordering::Relaxed);
        s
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
                    permit: None,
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
                let to = self.agent_out.get(i).copied().into_iter();
                for to in to.chain(self.agent_peer[i]) {
                    match self.agent_faults[i].as_mut() {
                        None => {
                            let _ = sock.try_send_to(datagram, to);
                        }
                        Some(f) => {
                            for delay in f.copies() {
                                let (sock, bytes) = (sock.clone(), datagram.to_vec());
                                tokio::spawn(async move {
                                    tokio::time::sleep(delay).await;
                                    let _ = sock.try_send_to(&bytes, to);
                                });
                            }
                        }
                    }
                }
            }
            if let Some(sock) = &self.gcs_sock {
                if let Some(to) = self.gcs_out {
                    let _ = sock.try_send_to(datagram, to);
                }
                for (peer, _) in &self.gcs_peers {
                    let _ = sock.try_send_to(datagram, *peer);
                }
            }
            start = end;
        }
        if !self.tcp_conns[i].is_empty() {
            let shared = Arc::new(bytes.clone());
            // A client whose backlog is full is not reading: it is dropped, and its writer
            // and reader end with it.
            let mut slow = 0;
            self.tcp_conns[i].retain(|(_, out)| {
                let Ok(permit) = out
                    .backlog
                    .clone()
                    .try_acquire_many_owned(permits(shared.len()))
                else {
                    slow += 1;
                    return false;
                };
                out.tx.send((shared.clone(), permit)).is_ok()
            });
            self.stats.tcp_slow_disconnects += slow;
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
    /// With a key, every frame is signed.
    signer: Option<Signer>,
    /// Frames encoded (counted once per message, whatever the number of links).
    pub sent: u64,
}

impl Outbox {
    pub(super) fn new(n: usize, key: Option<SigningKey>) -> Outbox {
        Outbox {
            bytes: vec![Vec::with_capacity(4096); n],
            ends: vec![Vec::with_capacity(64); n],
            seq: vec![[0u8; 256]; n],
            signer: key.map(|k| Signer::new(k, 0)),
            sent: 0,
        }
    }

    /// Signs with `key` from now on.
    pub(super) fn set_key(&mut self, key: SigningKey) {
        match &mut self.signer {
            Some(s) => s.set_key(key),
            None => self.signer = Some(Signer::new(key, 0)),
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
            match &mut self.signer {
                Some(s) => {
                    let now = signing::timestamp_of_unix_us(stamp_us);
                    s.encode(header, &o.msg, now, &mut self.bytes[i]);
                }
                None => {
                    frame::encode(header, &o.msg, &mut self.bytes[i]);
                }
            }
            self.ends[i].push(self.bytes[i].len());
            self.sent += 1;
            tlog.entry(stamp_us, &self.bytes[i][start..]);
        }
    }

    /// Queues `msg` from vehicle `i`'s `component` with payload bytes patched in at an
    /// offset (a field the dialect lacks: an unknown command's id, a `mission_type`), signed
    /// when the link is.
    pub(super) fn queue_patched(
        &mut self,
        i: usize,
        (sysid, component): (u8, u8),
        msg: &MavMessage,
        (at, patch): (usize, &[u8]),
        stamp_us: u64,
        tlog: &mut Tlog,
    ) {
        let seq = &mut self.seq[i][usize::from(component)];
        let header = MavHeader {
            system_id: u32::from(sysid),
            component_id: component,
            sequence: *seq,
        };
        *seq = seq.wrapping_add(1);
        let now = signing::timestamp_of_unix_us(stamp_us);
        let mut plain = Vec::new();
        match &mut self.signer {
            Some(s) => {
                s.encode(header, msg, now, &mut plain);
            }
            None => {
                frame::encode(header, msg, &mut plain);
            }
        }
        let mut patched = frame::with_v2_payload_bytes(&plain, at, patch);
        if let Some(s) = &self.signer {
            s.resign(&mut patched);
        }
        let start = self.bytes[i].len();
        self.bytes[i].extend_from_slice(&patched);
        self.ends[i].push(self.bytes[i].len());
        self.sent += 1;
        tlog.entry(stamp_us, &self.bytes[i][start..]);
    }

    /// What is queued for every vehicle now (bytes, frame ends), copied into `into`, reusing
    /// its buffers (it is taken every lockstep step).
    pub(super) fn snapshot_into(&self, into: &mut Vec<(Vec<u8>, Vec<usize>)>) {
        into.resize_with(self.bytes.len(), Default::default);
        for ((bytes, ends), (b, e)) in into.iter_mut().zip(self.bytes.iter().zip(&self.ends)) {
            bytes.clone_from(b);
            ends.clone_from(e);
        }
    }

    /// Queues for vehicle `i` exactly what a snapshot held (no new sequence numbers).
    pub(super) fn restore(&mut self, i: usize, (bytes, ends): &(Vec<u8>, Vec<usize>)) {
        self.bytes[i].clone_from(bytes);
        self.ends[i].clone_from(ends);
    }
}
