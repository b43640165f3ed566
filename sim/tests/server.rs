//! The SITL server on loopback (port 0 everywhere): links, routing, lockstep, radio, bad
//! input, tlog. Every wait is bounded.

use std::net::SocketAddr;
use std::time::Duration;

use mavlink::{MavHeader, MessageData};
use reforest_bridge::dialect::{
    HEARTBEAT_DATA, LOCAL_POSITION_NED_DATA, MavMessage, MavResult, MavType,
};
use reforest_bridge::frame::{self, DecodeStats};
use reforest_bridge::medium::{self, RADIO_COMPONENT_ID, RadioPayload};
use reforest_bridge::vocab::{self, Setpoint};
use reforest_sim::server::{Clock, RunSummary, Server, ServerAddrs, ServerConfig};
use reforest_sim::world::config::{ScenarioConfig, WorldConfig};
use tokio::net::UdpSocket;
use tokio::sync::oneshot;
use tokio::time::timeout;

const ME: MavHeader = vocab::GROUND_STATION;

fn lo() -> SocketAddr {
    SocketAddr::from(([127, 0, 0, 1], 0))
}

struct Harness {
    agents: Vec<UdpSocket>,
    gcs: UdpSocket,
    server_agent: Vec<SocketAddr>,
    server_gcs: SocketAddr,
    server_radio: SocketAddr,
    running: Running,
}

/// A server running on the test's runtime until [`Running::finish`].
struct Running {
    stop: oneshot::Sender<()>,
    done: tokio::task::JoinHandle<std::io::Result<RunSummary>>,
}

/// Binds `cfg` and runs it: the bound addresses and the running server.
async fn serve(cfg: ServerConfig) -> (ServerAddrs, Running) {
    let server = Server::bind(cfg).await.expect("server binds");
    let addrs = server.addrs().clone();
    let (stop, stopped) = oneshot::channel::<()>();
    let done = tokio::spawn(server.run(async move {
        let _ = stopped.await;
    }));
    (addrs, Running { stop, done })
}

impl Running {
    /// Stops the server and returns what it did.
    async fn finish(self) -> RunSummary {
        let _ = self.stop.send(());
        timeout(Duration::from_secs(5), self.done)
            .await
            .expect("stops")
            .expect("joins")
            .expect("runs")
    }
}

/// A lockstep clock that waits `d` for the controllers, also at start-up.
fn lockstep(d: Duration) -> Clock {
    Clock::Lockstep {
        timeout: d,
        startup: d,
    }
}

/// A small, quick world (4 m grid) with `drones` drones.
fn scenario(drones: usize) -> ScenarioConfig {
    ScenarioConfig::of(WorldConfig::new(2, 3, 4.0), drones)
}

async fn start(drones: usize, clock: Clock, tlog: Option<std::path::PathBuf>) -> Harness {
    let scenario = scenario(drones);
    let mut agents = Vec::new();
    for _ in 0..drones {
        agents.push(UdpSocket::bind(lo()).await.expect("bind agent"));
    }
    let gcs = UdpSocket::bind(lo()).await.expect("bind gcs");
    let mut cfg = ServerConfig::sitl(scenario, clock);
    cfg.agent_out = agents
        .iter()
        .map(|s| s.local_addr().expect("addr"))
        .collect();
    cfg.tcp_listen = vec![lo(); drones];
    cfg.gcs_out = Some(gcs.local_addr().expect("addr"));
    cfg.radio_listen = Some(lo());
    cfg.tlog = tlog;
    let (a, running) = serve(cfg).await;
    Harness {
        agents,
        gcs,
        server_agent: a.agent,
        server_gcs: a.gcs.expect("gcs"),
        server_radio: a.radio.expect("radio"),
        running,
    }
}

impl Harness {
    async fn finish(self) -> RunSummary {
        self.running.finish().await
    }
}

async fn send(sock: &UdpSocket, to: SocketAddr, msg: &MavMessage) {
    sock.send_to(&frame::to_bytes(ME, msg), to)
        .await
        .expect("send");
}

/// Receives until `pred` matches a message (from system, component), or `limit` passes.
async fn recv_until(
    sock: &UdpSocket,
    limit: Duration,
    mut pred: impl FnMut(&MavHeader, &MavMessage) -> bool,
) -> Option<(MavHeader, MavMessage)> {
    let mut buf = vec![0u8; 65_536];
    let end = tokio::time::Instant::now() + limit;
    loop {
        let left = end.checked_duration_since(tokio::time::Instant::now())?;
        let Ok(Ok((n, _))) = timeout(left, sock.recv_from(&mut buf)).await else {
            return None;
        };
        let mut found = None;
        frame::decode_datagram(&buf[..n], &mut DecodeStats::default(), |h, m| {
            if found.is_none() && pred(&h, &m) {
                found = Some((h, m));
            }
        });
        if found.is_some() {
            return found;
        }
    }
}

/// Throws away everything already received.
/// Asks every vehicle of `h` for LOCAL_POSITION_NED every 100 ms (every step).
async fn position_every_step(h: &Harness) {
    for (i, a) in h.agents.iter().enumerate() {
        send(
            a,
            h.server_agent[i],
            &vocab::set_message_interval(i as u8 + 1, LOCAL_POSITION_NED_DATA::ID, 100_000.0),
        )
        .await;
    }
}

fn drain(sock: &UdpSocket) {
    let mut buf = vec![0u8; 65_536];
    while sock.try_recv_from(&mut buf).is_ok() {}
}

fn ack_of(m: &MavMessage) -> Option<MavResult> {
    match m {
        MavMessage::COMMAND_ACK(a) => Some(a.result),
        _ => None,
    }
}

#[tokio::test]
async fn every_link_carries_heartbeats_and_the_gcs_routes_by_target_system() {
    let h = start(3, Clock::RealTime { speedup: 5.0 }, None).await;
    // Agent links: each gets its own vehicle.
    for (i, a) in h.agents.iter().enumerate() {
        let sys = i as u32 + 1;
        let got = recv_until(a, Duration::from_secs(3), |hd, m| {
            matches!(m, MavMessage::HEARTBEAT(_)) && hd.component_id == 1
        })
        .await;
        assert_eq!(got.map(|(hd, _)| hd.system_id), Some(sys));
    }
    // GCS: all three.
    let mut seen = std::collections::BTreeSet::new();
    while seen.len() < 3 {
        let (hd, _) = recv_until(&h.gcs, Duration::from_secs(3), |hd, m| {
            matches!(m, MavMessage::HEARTBEAT(_)) && hd.component_id == 1
        })
        .await
        .expect("heartbeat");
        seen.insert(hd.system_id);
    }
    // A command for system 2 is answered by system 2 only.
    send(
        &h.gcs,
        h.server_gcs,
        &vocab::set_message_interval(2, LOCAL_POSITION_NED_DATA::ID, 100_000.0),
    )
    .await;
    let (hd, m) = recv_until(&h.gcs, Duration::from_secs(2), |_, m| ack_of(m).is_some())
        .await
        .expect("ack");
    assert_eq!(
        (hd.system_id, ack_of(&m)),
        (2, Some(MavResult::MAV_RESULT_ACCEPTED))
    );
    // Broadcast (system 0): every vehicle answers.
    send(
        &h.gcs,
        h.server_gcs,
        &vocab::set_message_interval(0, LOCAL_POSITION_NED_DATA::ID, 100_000.0),
    )
    .await;
    let mut acks = std::collections::BTreeSet::new();
    while acks.len() < 3 {
        let Some((hd, _)) =
            recv_until(&h.gcs, Duration::from_secs(2), |_, m| ack_of(m).is_some()).await
        else {
            break;
        };
        acks.insert(hd.system_id);
    }
    assert_eq!(acks.into_iter().collect::<Vec<_>>(), vec![1, 2, 3]);
    // A system no vehicle has is counted, not answered.
    send(&h.gcs, h.server_gcs, &vocab::arm(77, true)).await;
    tokio::time::sleep(Duration::from_millis(200)).await;
    let s = h.finish().await;
    assert!(s.links.misrouted >= 1);
    assert!(s.steps > 5);
}

#[tokio::test]
async fn tcp_link_speaks_mavlink_too() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let scenario = scenario(2);
    let mut cfg = ServerConfig::sitl(scenario, Clock::RealTime { speedup: 5.0 });
    cfg.agent_out = Vec::new();
    cfg.gcs_out = None;
    cfg.radio_listen = None;
    cfg.tcp_listen = vec![lo(); 2];
    let server = Server::bind(cfg).await.expect("binds");
    let tcp = server.addrs().tcp.clone();
    let (stop, stopped) = oneshot::channel::<()>();
    let run = tokio::spawn(server.run(async move {
        let _ = stopped.await;
    }));
    let mut stream = tokio::net::TcpStream::connect(tcp[1])
        .await
        .expect("connects");
    stream
        .write_all(&frame::to_bytes(
            ME,
            &vocab::set_message_interval(2, LOCAL_POSITION_NED_DATA::ID, 100_000.0),
        ))
        .await
        .expect("write");
    let mut dec = frame::FrameDecoder::new();
    let mut buf = [0u8; 4096];
    let mut ack = None;
    let mut systems = std::collections::BTreeSet::new();
    let end = tokio::time::Instant::now() + Duration::from_secs(3);
    while ack.is_none() && tokio::time::Instant::now() < end {
        let Ok(Ok(n)) = timeout(Duration::from_millis(500), stream.read(&mut buf)).await else {
            continue;
        };
        dec.push(&buf[..n]);
        while let Some(Ok((hd, m))) = dec.next_frame() {
            systems.insert(hd.system_id);
            if let Some(r) = ack_of(&m) {
                ack = Some(r);
            }
        }
    }
    assert_eq!(ack, Some(MavResult::MAV_RESULT_ACCEPTED));
    assert_eq!(
        systems.into_iter().collect::<Vec<_>>(),
        vec![2],
        "TCP 5760+10i carries vehicle i only"
    );
    let _ = stop.send(());
    let _ = timeout(Duration::from_secs(5), run).await;
}

/// The lockstep rule itself is unit-tested with injected time (`reforest_sim::fleet`); this
/// checks that the server applies it over real sockets: steps without controllers, steps
/// driven by answers, a silent controller dropped. No durations are asserted: a step that
/// waited for a 60 s timeout would simply never arrive within the bounded waits.
#[tokio::test]
async fn lockstep_steps_on_answers_and_without_a_silent_controller() {
    let pos_ms = |m: &MavMessage| match m {
        MavMessage::LOCAL_POSITION_NED(p) => Some(p.time_boot_ms),
        _ => None,
    };
    // Without controllers the world still steps, once per timeout.
    let short = Duration::from_millis(100);
    let h = start(2, lockstep(short), None).await;
    position_every_step(&h).await;
    let first = recv_until(&h.agents[0], Duration::from_secs(3), |_, m| {
        pos_ms(m).is_some()
    })
    .await
    .and_then(|(_, m)| pos_ms(&m))
    .expect("telemetry");
    recv_until(&h.agents[0], Duration::from_secs(3), |_, m| {
        pos_ms(m).is_some_and(|ms| ms >= first + 200)
    })
    .await
    .expect("steps without controllers");
    drop(h.finish().await);

    // With a timeout far longer than the test, only answers can move the world.
    let long = Duration::from_secs(60);
    let h = start(2, lockstep(long), None).await;
    position_every_step(&h).await;
    let mut last = [0u32; 2];
    // Both answer every frame: 20 steps, each within a bounded wait.
    let mut answered = 0;
    while answered < 20 {
        #[allow(clippy::needless_range_loop)] // i indexes three parallel arrays
        for i in 0..2 {
            let (_, m) = recv_until(&h.agents[i], Duration::from_secs(5), |_, m| {
                pos_ms(m).is_some_and(|ms| answered == 0 || ms > last[i])
            })
            .await
            .expect("the next frame comes as soon as both answered");
            last[i] = pos_ms(&m).expect("position");
            send(
                &h.agents[i],
                h.server_agent[i],
                &Setpoint::default().to_message(i as u8 + 1, last[i]),
            )
            .await;
        }
        answered += 1;
    }
    assert_eq!(last[0], last[1], "both vehicles see the same frame");
    // One answers, the other does not: with a 60 s timeout the world must wait.
    drain(&h.agents[0]);
    recv_until(&h.agents[0], Duration::from_secs(2), |_, m| {
        pos_ms(m).is_some_and(|ms| ms > last[0])
    })
    .await
    .expect("the frame both answered");
    let frame = last[0] + 100;
    send(
        &h.agents[0],
        h.server_agent[0],
        &Setpoint::default().to_message(1, frame),
    )
    .await;
    let moved = recv_until(&h.agents[0], Duration::from_millis(500), |_, m| {
        pos_ms(m).is_some_and(|ms| ms > frame)
    })
    .await;
    assert!(
        moved.is_none(),
        "a live controller that has not answered holds the step"
    );
    let s = h.finish().await;
    assert_eq!(s.steps, 20, "steps only on answers");
}

#[tokio::test]
async fn radio_medium_relays_saved_locations_to_neighbours() {
    let h = start(3, Clock::RealTime { speedup: 5.0 }, None).await;
    let mut radios = Vec::new();
    for sys in 1..=3u32 {
        let r = UdpSocket::bind(lo()).await.expect("bind");
        let header = MavHeader {
            system_id: sys,
            component_id: RADIO_COMPONENT_ID,
            sequence: 0,
        };
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
            ..Default::default()
        });
        r.send_to(&frame::to_bytes(header, &hb), h.server_radio)
            .await
            .expect("register");
        radios.push(r);
    }
    let header = MavHeader {
        system_id: 1,
        component_id: RADIO_COMPONENT_ID,
        sequence: 1,
    };
    let mem = medium::to_message(RadioPayload::Memory([10.0, 20.0, 30.0]), 0);
    radios[0]
        .send_to(&frame::to_bytes(header, &mem), h.server_radio)
        .await
        .expect("send");
    // Drones 2 and 3 sit on the pad next to drone 1: both hear its memory.
    for r in &radios[1..] {
        let got = recv_until(r, Duration::from_secs(3), |_, m| {
            matches!(medium::from_message(m), Some(RadioPayload::Neighbour(_)))
        })
        .await;
        let (hd, m) = got.expect("relayed");
        assert_eq!(hd.system_id, 1, "stamped with the sender's system id");
        assert_eq!(
            medium::from_message(&m),
            Some(RadioPayload::Neighbour([10.0, 20.0, 30.0]))
        );
    }
    let s = h.finish().await;
    assert!(s.links.radio_relayed >= 2);
}

#[tokio::test]
async fn garbage_bad_crc_unknown_messages_nan_and_floods_never_stall_the_swarm() {
    let h = start(2, Clock::RealTime { speedup: 5.0 }, None).await;
    let to = h.server_agent[0];
    let a0 = &h.agents[0];
    // Garbage, a corrupted frame, an unknown message id, a NaN setpoint, a flood.
    a0.send_to(&[0x00, 0xFD, 0x13, 0x37, 0xFE, 0xFF], to)
        .await
        .expect("send");
    let mut bad = frame::to_bytes(ME, &vocab::arm(1, true));
    let last = bad.len() - 1;
    bad[last] ^= 0x55;
    a0.send_to(&bad, to).await.expect("send");
    let mut unknown = frame::to_bytes(ME, &vocab::arm(1, true));
    unknown[7..10].copy_from_slice(&[0x10, 0x27, 0x00]); // msgid 10000
    a0.send_to(&unknown, to).await.expect("send");
    let nan = MavMessage::SET_POSITION_TARGET_LOCAL_NED(
        reforest_bridge::dialect::SET_POSITION_TARGET_LOCAL_NED_DATA {
            vx: f32::NAN,
            target_system: 1,
            target_component: 1,
            type_mask: reforest_bridge::dialect::PositionTargetTypemask::from_bits_truncate(0x05C7),
            coordinate_frame: reforest_bridge::dialect::MavFrame::MAV_FRAME_LOCAL_NED,
            ..Default::default()
        },
    );
    send(a0, to, &nan).await;
    for _ in 0..2000 {
        a0.send_to(&[0xFD; 300], to).await.expect("flood");
    }
    // Vehicle 2 keeps streaming, and vehicle 1 still answers commands.
    let hb2 = recv_until(&h.agents[1], Duration::from_secs(3), |hd, m| {
        hd.system_id == 2 && matches!(m, MavMessage::HEARTBEAT(_))
    })
    .await;
    assert!(hb2.is_some(), "vehicle 2 stalled");
    send(a0, to, &vocab::set_message_interval(1, 30, 200_000.0)).await;
    let ack = recv_until(a0, Duration::from_secs(3), |_, m| ack_of(m).is_some()).await;
    assert_eq!(
        ack.and_then(|(_, m)| ack_of(&m)),
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    let s = h.finish().await;
    assert!(s.links.decode.bad_frames >= 1, "{:?}", s.links.decode);
    assert!(s.links.decode.unknown_messages >= 1, "{:?}", s.links.decode);
    assert!(s.links.decode.garbage_bytes >= 4, "{:?}", s.links.decode);
    assert!(
        s.vehicles[0].setpoints_refused >= 1,
        "the NaN setpoint was refused"
    );
}

#[tokio::test]
async fn tlog_holds_every_frame_with_a_timestamp() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("run.tlog");
    let h = start(1, Clock::RealTime { speedup: 10.0 }, Some(path.clone())).await;
    send(
        &h.agents[0],
        h.server_agent[0],
        &vocab::set_message_interval(1, LOCAL_POSITION_NED_DATA::ID, 100_000.0),
    )
    .await;
    let _ = recv_until(&h.agents[0], Duration::from_secs(3), |_, m| {
        ack_of(m).is_some()
    })
    .await
    .expect("ack");
    tokio::time::sleep(Duration::from_millis(300)).await;
    let s = h.finish().await;
    let bytes = std::fs::read(&path).expect("tlog written");
    // Walk it: 8-byte big-endian microseconds, then one MAVLink 2 frame.
    let (mut at, mut frames, mut last_stamp, mut saw_ack_request) = (0usize, 0u64, 0u64, false);
    while at < bytes.len() {
        let stamp = u64::from_be_bytes(bytes[at..at + 8].try_into().expect("8 bytes"));
        assert!(stamp >= last_stamp, "timestamps never go back");
        last_stamp = stamp;
        at += 8;
        assert_eq!(bytes[at], 0xFD, "a MAVLink 2 frame at {at}");
        let len = 10 + usize::from(bytes[at + 1]) + 2;
        let mut got = Vec::new();
        frame::decode_datagram(&bytes[at..at + len], &mut DecodeStats::default(), |_, m| {
            got.push(m)
        });
        assert_eq!(got.len(), 1);
        saw_ack_request |= matches!(got[0], MavMessage::COMMAND_LONG(_));
        at += len;
        frames += 1;
    }
    assert!(saw_ack_request, "received frames are recorded too");
    assert!(
        frames >= s.links.sent,
        "every sent frame is in the log: {frames} vs {}",
        s.links.sent
    );
}

#[tokio::test]
async fn a_new_ground_station_is_always_answered_after_a_flood_of_senders() {
    let h = start(1, Clock::RealTime { speedup: 5.0 }, None).await;
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        mavtype: MavType::MAV_TYPE_GCS,
        ..Default::default()
    });
    // Forty senders, far more than the peers the sim answers, each once.
    let mut flood = Vec::new();
    for _ in 0..40 {
        let s = UdpSocket::bind(lo()).await.expect("bind");
        send(&s, h.server_gcs, &hb).await;
        flood.push(s);
    }
    let late = UdpSocket::bind(lo()).await.expect("bind");
    send(&late, h.server_gcs, &hb).await;
    let got = recv_until(&late, Duration::from_secs(3), |hd, m| {
        hd.system_id == 1 && matches!(m, MavMessage::HEARTBEAT(_))
    })
    .await;
    assert!(got.is_some(), "the newest ground station is answered");
    let s = h.finish().await;
    assert!(
        s.links.gcs_peers_evicted >= 40 + 1 - 16,
        "the quietest peers made room: {:?}",
        s.links
    );
}

#[tokio::test]
async fn a_tcp_client_that_never_reads_is_disconnected_and_a_reading_one_is_kept() {
    use tokio::io::AsyncReadExt;
    let mut cfg = ServerConfig::sitl(scenario(1), Clock::RealTime { speedup: 200.0 });
    cfg.agent_out = Vec::new();
    cfg.gcs_out = None;
    cfg.radio_listen = None;
    cfg.tcp_listen = vec![lo()];
    cfg.tcp_backlog_bytes = 16 * 1024;
    let (addrs, running) = serve(cfg).await;
    let tcp = addrs.tcp[0];
    // The silent client keeps its kernel buffer small, so the backlog fills quickly.
    let silent = tokio::net::TcpSocket::new_v4().expect("socket");
    silent.set_recv_buffer_size(4096).expect("rcvbuf");
    let mut silent = silent.connect(tcp).await.expect("connects");
    let mut reader = tokio::net::TcpStream::connect(tcp).await.expect("connects");
    // Ask for every stream at the step rate, so there is plenty to send.
    use tokio::io::AsyncWriteExt;
    for id in [
        LOCAL_POSITION_NED_DATA::ID,
        30,  // ATTITUDE
        33,  // GLOBAL_POSITION_INT
        1,   // SYS_STATUS
        147, // BATTERY_STATUS
    ] {
        reader
            .write_all(&frame::to_bytes(
                ME,
                &vocab::set_message_interval(1, id, 1_000.0),
            ))
            .await
            .expect("write");
    }
    // Read the reader's share until well over what the silent client's backlog and kernel
    // buffers can hold.
    let mut buf = vec![0u8; 65_536];
    let mut received = 0usize;
    let end = tokio::time::Instant::now() + Duration::from_secs(20);
    while received < 2 << 20 && tokio::time::Instant::now() < end {
        if let Ok(r) = timeout(Duration::from_millis(200), reader.read(&mut buf)).await {
            let n = r.expect("the reading client stays connected");
            assert!(n > 0, "the reading client stays connected");
            received += n;
        }
    }
    assert!(
        received >= 1 << 20,
        "the reader got its streams: {received} bytes"
    );
    // Now the silent client reads what its kernel buffer holds: a dropped connection ends
    // there; one still served would go on for ever.
    let mut ended = false;
    let end = tokio::time::Instant::now() + Duration::from_secs(5);
    while !ended && tokio::time::Instant::now() < end {
        match timeout(Duration::from_millis(200), silent.read(&mut buf)).await {
            Ok(Ok(0)) | Ok(Err(_)) => ended = true,
            _ => {}
        }
    }
    let s = running.finish().await;
    assert_eq!(s.links.tcp_slow_disconnects, 1, "{:?}", s.links);
    assert!(ended, "the silent client saw its connection end");
}

#[tokio::test]
async fn with_a_key_only_signed_frames_count_and_a_signed_setup_signing_changes_it() {
    use reforest_bridge::signing::{Signer, SigningKey, Verifier};
    let old = SigningKey::from_passphrase("old");
    let new = SigningKey::from_passphrase("new");
    let agent = UdpSocket::bind(lo()).await.expect("bind");
    let mut cfg = ServerConfig::sitl(scenario(1), Clock::RealTime { speedup: 5.0 });
    cfg.agent_out = vec![agent.local_addr().expect("addr")];
    cfg.tcp_listen = Vec::new();
    cfg.gcs_out = None;
    cfg.radio_listen = None;
    cfg.signing = Some(old.clone());
    let (addrs, running) = serve(cfg).await;
    let to = addrs.agent[0];
    let mut stamp = 1_000u64;
    let mut signed = |key: &SigningKey, msg: &MavMessage| {
        stamp += 10;
        let mut out = Vec::new();
        Signer::new(key.clone(), 3).encode(ME, msg, stamp, &mut out);
        out
    };
    let send_raw = async |bytes: Vec<u8>| agent.send_to(&bytes, to).await.expect("send");
    // Waits for an ACK that verifies with `key`.
    async fn acked(sock: &UdpSocket, key: &SigningKey) -> Option<MavResult> {
        let mut v = Verifier::new(key.clone());
        let mut buf = vec![0u8; 65_536];
        let end = tokio::time::Instant::now() + Duration::from_secs(2);
        while let Some(left) = end.checked_duration_since(tokio::time::Instant::now()) {
            let Ok(Ok((n, _))) = timeout(left, sock.recv_from(&mut buf)).await else {
                return None;
            };
            let mut found = None;
            frame::decode_datagram_raw(&buf[..n], &mut DecodeStats::default(), |_, m, raw| {
                if v.check(raw, 0).accepted() && found.is_none() {
                    found = ack_of(&m);
                }
            });
            if found.is_some() {
                return found;
            }
        }
        None
    }
    let cmd = vocab::set_message_interval(1, 30, 200_000.0);
    // Unsigned: no answer at all.
    send(&agent, to, &cmd).await;
    assert_eq!(
        acked(&agent, &old).await,
        None,
        "an unsigned command is dropped"
    );
    // Signed with the key: answered, signed.
    send_raw(signed(&old, &cmd)).await;
    assert_eq!(
        acked(&agent, &old).await,
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    // SETUP_SIGNING, signed with the old key, brings the new one.
    let setup = MavMessage::SETUP_SIGNING(reforest_bridge::dialect::SETUP_SIGNING_DATA {
        initial_timestamp: 0,
        target_system: 1,
        target_component: 1,
        secret_key: new.0,
    });
    send_raw(signed(&old, &setup)).await;
    tokio::time::sleep(Duration::from_millis(200)).await;
    drain(&agent);
    send_raw(signed(&old, &cmd)).await;
    assert_eq!(
        acked(&agent, &new).await,
        None,
        "the old key no longer counts"
    );
    send_raw(signed(&new, &cmd)).await;
    assert_eq!(
        acked(&agent, &new).await,
        Some(MavResult::MAV_RESULT_ACCEPTED),
        "the new key counts, and the vehicle signs with it"
    );
    let s = running.finish().await;
    assert!(s.links.signing.unsigned >= 1, "{:?}", s.links.signing);
    assert!(s.links.signing.bad_signature >= 1, "{:?}", s.links.signing);
}

/// LOCAL_POSITION_NED frames `sock` receives in `window`.
async fn position_rate(sock: &UdpSocket, window: Duration) -> usize {
    let mut n = 0;
    let mut buf = vec![0u8; 65_536];
    let end = tokio::time::Instant::now() + window;
    while let Some(left) = end.checked_duration_since(tokio::time::Instant::now()) {
        let Ok(Ok((k, _))) = timeout(left, sock.recv_from(&mut buf)).await else {
            break;
        };
        frame::decode_datagram(&buf[..k], &mut DecodeStats::default(), |_, m| {
            n += usize::from(matches!(m, MavMessage::LOCAL_POSITION_NED(_)));
        });
    }
    n
}

#[tokio::test]
async fn a_million_hostile_frames_at_one_vehicle_leave_the_other_flying() {
    use reforest_bridge::frame::hostile;
    let h = start(2, Clock::RealTime { speedup: 10.0 }, None).await;
    position_every_step(&h).await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    drain(&h.agents[1]);
    let window = Duration::from_secs(2);
    let before = position_rate(&h.agents[1], window).await;
    // A million mixed hostile frames at vehicle 1's agent link, from another thread, packed
    // into datagrams of up to 1400 bytes.
    let to = h.server_agent[0];
    let flood = std::thread::spawn(move || {
        let sock = std::net::UdpSocket::bind("127.0.0.1:0").expect("bind");
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        let (mut datagram, mut frames) = (Vec::with_capacity(2048), 0u64);
        let t0 = std::time::Instant::now();
        while frames < 1_000_000 {
            hostile::mixed_frame(&mut state, 1, &mut datagram);
            frames += 1;
            if datagram.len() >= 1100 {
                let _ = sock.send_to(&datagram, to);
                datagram.clear();
            }
        }
        let _ = sock.send_to(&datagram, to);
        (frames, t0.elapsed())
    });
    let mut during = Vec::new();
    while !flood.is_finished() {
        during.push(position_rate(&h.agents[1], window).await);
    }
    let (frames, took) = flood.join().expect("flood");
    let after = position_rate(&h.agents[1], window).await;
    // Vehicle 1 still answers, and its parameters are inside their documented ranges
    // (broadcast: the flood may have changed its system id to any free one).
    drain(&h.agents[0]);
    send(
        &h.agents[0],
        to,
        &MavMessage::PARAM_REQUEST_LIST(reforest_bridge::dialect::PARAM_REQUEST_LIST_DATA {
            target_system: 0,
            target_component: 0,
        }),
    )
    .await;
    let table = reforest_sim::vehicle::params::DEFAULTS;
    let mut seen = std::collections::BTreeMap::new();
    let mut sysid = None;
    let mut buf = vec![0u8; 65_536];
    let end = tokio::time::Instant::now() + Duration::from_secs(3);
    while seen.len() < table.len() && tokio::time::Instant::now() < end {
        let Ok(Ok((k, _))) =
            timeout(Duration::from_millis(300), h.agents[0].recv_from(&mut buf)).await
        else {
            continue;
        };
        frame::decode_datagram(&buf[..k], &mut DecodeStats::default(), |hd, m| {
            if let MavMessage::PARAM_VALUE(p) = m {
                sysid = Some(hd.system_id);
                let name = p
                    .param_id
                    .to_str()
                    .unwrap_or("")
                    .trim_end_matches('\0')
                    .to_string();
                seen.insert(name, p.param_value);
            }
        });
    }
    let s = h.finish().await;
    eprintln!(
        "{frames} hostile frames in {:.2} s ({:.0} frames/s offered): decoded {} good, {} bad, {} unknown; {} datagrams dropped at the full queue; vehicle 2's positions per 2 s: before {before}, during {during:?}, after {after}",
        took.as_secs_f64(),
        frames as f64 / took.as_secs_f64(),
        s.links.decode.frames,
        s.links.decode.bad_frames,
        s.links.decode.unknown_messages,
        s.links.dropped_datagrams,
    );
    assert_eq!(
        seen.len(),
        table.len(),
        "every parameter read back: {seen:?}"
    );
    for p in table {
        let v = seen[p.name];
        assert!(
            v.is_finite() && v >= p.min && v <= p.max,
            "{} = {v} outside {}..={}",
            p.name,
            p.min,
            p.max
        );
    }
    assert_ne!(sysid, Some(2), "vehicle 1 never took vehicle 2's system id");
    assert!(before > 100, "vehicle 2 streamed before: {before}");
    // The rate over the whole flood (its windows, the last one partly after it), and after.
    let mean_during = during.iter().sum::<usize>() as f64 / during.len().max(1) as f64;
    for (what, rate) in [("during", mean_during), ("after", after as f64)] {
        assert!(
            rate >= 0.9 * before as f64,
            "vehicle 2's telemetry fell from {before} to {rate} per {window:?} {what} the flood ({during:?})"
        );
    }
}

/// The sender's system id of a COMMAND_ACK frame (MAVLink 2) in `bytes` for command id
/// `command` with `result`: read raw, since the dialect cannot decode an id it lacks.
fn raw_ack_from(bytes: &[u8], command: u16, result: MavResult) -> Option<u8> {
    let [lo, hi] = command.to_le_bytes();
    bytes
        .windows(13)
        .find(|w| {
            w[0] == 0xFD
                && w[1] == 3
                && w[7..10] == [77, 0, 0]
                && w[10..13] == [lo, hi, result as u8]
        })
        .map(|w| w[5])
}

#[tokio::test]
async fn a_command_of_an_id_no_dialect_has_is_answered_unsupported_with_its_id() {
    let h = start(2, Clock::RealTime { speedup: 5.0 }, None).await;
    let mut cmd = frame::to_bytes(ME, &vocab::arm(2, true));
    frame::patch_v2_payload(&mut cmd, 28, &0xBEEFu16.to_le_bytes());
    // From the ground station, addressed to vehicle 2: only vehicle 2 answers.
    drain(&h.gcs);
    h.gcs.send_to(&cmd, h.server_gcs).await.expect("send");
    let mut buf = vec![0u8; 65_536];
    let end = tokio::time::Instant::now() + Duration::from_secs(3);
    let mut from = Vec::new();
    while tokio::time::Instant::now() < end && from.is_empty() {
        if let Ok(Ok((n, _))) = timeout(Duration::from_millis(200), h.gcs.recv_from(&mut buf)).await
        {
            from.extend(raw_ack_from(
                &buf[..n],
                0xBEEF,
                MavResult::MAV_RESULT_UNSUPPORTED,
            ));
        }
    }
    assert_eq!(
        from,
        vec![2],
        "vehicle 2 refused it, UNSUPPORTED with the id"
    );
    let s = h.finish().await;
    assert_eq!(s.links.decode.unknown_commands, 1, "{:?}", s.links.decode);
    assert_eq!(
        (
            s.vehicles[1].commands_refused,
            s.vehicles[0].commands_refused
        ),
        (1, 0)
    );
}

/// The mission-protocol replies (the frame's `mission_type`, the message) vehicle 1 sends
/// the ground station within `window`.
async fn mission_replies(gcs: &UdpSocket, window: Duration) -> Vec<(u8, MavMessage)> {
    let mut got = Vec::new();
    let mut buf = vec![0u8; 65_536];
    let end = tokio::time::Instant::now() + window;
    while tokio::time::Instant::now() < end {
        if let Ok(Ok((n, _))) = timeout(Duration::from_millis(100), gcs.recv_from(&mut buf)).await {
            frame::decode_datagram_raw(&buf[..n], &mut Default::default(), |h, m, raw| {
                if h.system_id == 1
                    && matches!(m, MavMessage::MISSION_COUNT(_) | MavMessage::MISSION_ACK(_))
                {
                    got.push((frame::mission_type_of(raw).unwrap_or(0), m));
                }
            });
        }
    }
    got
}

#[tokio::test]
async fn fence_and_rally_lists_are_empty_and_answered_in_their_own_mission_type() {
    use reforest_bridge::dialect::{
        MISSION_CLEAR_ALL_DATA, MISSION_COUNT_DATA, MISSION_REQUEST_LIST_DATA, MavMissionResult,
    };
    let h = start(1, Clock::RealTime { speedup: 5.0 }, None).await;
    // `mission_type` written into the frame, as pymavlink or MAVSDK send it.
    let send_typed = |msg: MavMessage, mission_type: u8| {
        let plain = frame::to_bytes(ME, &msg);
        let at = frame::mission_type_offset(mavlink::Message::message_id(&msg)).expect("typed");
        frame::with_v2_payload_bytes(&plain, at, &[mission_type])
    };
    let (ts, tc) = (1, 1);
    let list = MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA {
        target_system: ts,
        target_component: tc,
    });
    let upload = MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: 3,
        target_system: ts,
        target_component: tc,
    });
    let clear = MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA {
        target_system: ts,
        target_component: tc,
    });
    drain(&h.gcs);
    for (msg, t) in [(list.clone(), 1), (upload, 1), (clear, 2), (list, 0)] {
        h.gcs
            .send_to(&send_typed(msg, t), h.server_gcs)
            .await
            .expect("send");
    }
    let got = mission_replies(&h.gcs, Duration::from_secs(2)).await;
    let summary: Vec<String> = got
        .iter()
        .map(|(t, m)| match m {
            MavMessage::MISSION_COUNT(c) => format!("type {t}: COUNT {}", c.count),
            MavMessage::MISSION_ACK(a) => format!("type {t}: ACK {:?}", a.mavtype),
            _ => unreachable!(),
        })
        .collect();
    assert_eq!(
        summary,
        [
            "type 1: COUNT 0".to_string(),
            format!(
                "type 1: ACK {:?}",
                MavMissionResult::MAV_MISSION_UNSUPPORTED
            ),
            format!("type 2: ACK {:?}", MavMissionResult::MAV_MISSION_ACCEPTED),
            "type 0: COUNT 1".to_string(), // the mission: home only, untouched
        ]
    );
    let s = h.finish().await;
    assert_eq!(s.vehicles[0].other_mission_lists, 3);
    assert_eq!(
        s.vehicles[0].missions, 0,
        "the fence upload did not touch the mission"
    );
}
