//! `reforest bench sitl`: the SITL server's headline figures on this machine.

use std::net::{SocketAddr, UdpSocket as StdUdp};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use reforest_bridge::dialect::{ATTITUDE_DATA, LOCAL_POSITION_NED_DATA, MavMessage};
use reforest_bridge::frame::{self, DecodeStats};
use reforest_bridge::mavlink::{MavHeader, MessageData};
use reforest_bridge::signing::{Signer, SigningKey};
use reforest_bridge::vocab::{self, Setpoint};
use reforest_sim::server::{Clock, Server, ServerConfig};
use reforest_sim::world::config::ScenarioConfig;
use tokio::net::UdpSocket;

const ME: MavHeader = vocab::GROUND_STATION;

fn lo() -> SocketAddr {
    SocketAddr::from(([127, 0, 0, 1], 0))
}

fn scenario(n: usize) -> ScenarioConfig {
    ScenarioConfig::of(Default::default(), n)
}

/// A UDP sink drained by its own thread, so the server's sends never back up.
fn sink() -> Result<SocketAddr> {
    let s = StdUdp::bind(lo())?;
    let addr = s.local_addr()?;
    std::thread::spawn(move || {
        let mut buf = vec![0u8; 65_536];
        while s.recv_from(&mut buf).is_ok() {}
    });
    Ok(addr)
}

/// Server config with every link on loopback port 0 (agent links to `agents`).
fn config(
    n: usize,
    clock: Clock,
    agents: Vec<SocketAddr>,
    gcs: Option<SocketAddr>,
) -> ServerConfig {
    let mut cfg = ServerConfig::sitl(scenario(n), clock);
    cfg.agent_out = agents;
    cfg.tcp_listen = Vec::new();
    cfg.gcs_out = gcs;
    cfg.radio_listen = None;
    cfg
}

/// A server running on its own thread: its agent-link addresses, a stop switch, the result.
type Served = (
    Vec<SocketAddr>,
    std::sync::mpsc::Sender<()>,
    std::thread::JoinHandle<Result<reforest_sim::server::RunSummary>>,
);

/// Runs the server on its own single-threaded runtime (one core) until `stop` fires.
fn serve(cfg: ServerConfig) -> Result<Served> {
    let (addr_tx, addr_rx) = std::sync::mpsc::channel();
    let (stop_tx, stop_rx) = std::sync::mpsc::channel::<()>();
    let handle = std::thread::spawn(move || -> Result<reforest_sim::server::RunSummary> {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()?;
        rt.block_on(async move {
            let server = Server::bind(cfg).await?;
            let _ = addr_tx.send(server.addrs().agent.clone());
            let stop = async move {
                loop {
                    if stop_rx.try_recv().is_ok() {
                        return;
                    }
                    tokio::time::sleep(Duration::from_millis(20)).await;
                }
            };
            Ok(server.run(stop).await?)
        })
    });
    let addrs = addr_rx
        .recv_timeout(Duration::from_secs(30))
        .context("server did not start")?;
    Ok((addrs, stop_tx, handle))
}

/// Runs the three cases and prints one line each.
pub fn run(
    vehicles: usize,
    seconds: f64,
    lockstep_vehicles: usize,
    round_trips: usize,
) -> Result<()> {
    let seconds = seconds.max(1.0);

    // (a) Real time, default streams, camera on, one core.
    // One drained sink stands in for every agent and the GCS: a thread per link would
    // compete with the server for the two cores and measure the bench, not the server.
    let one_sink = sink()?;
    let agents = vec![one_sink; vehicles];
    let cfg = config(
        vehicles,
        Clock::RealTime { speedup: 1.0 },
        agents,
        Some(one_sink),
    );
    let (_, stop, handle) = serve(cfg)?;
    let t0 = Instant::now();
    std::thread::sleep(Duration::from_secs_f64(seconds));
    let _ = stop.send(());
    let s = handle
        .join()
        .map_err(|_| anyhow::anyhow!("server thread panicked"))??;
    let wall = t0.elapsed().as_secs_f64();
    say!(
        "sitl real time: {vehicles} vehicles, {} ticks in {wall:.1} s, late ticks {:.2}% (target < 1%), tick mean {:.1} ms max {:.1} ms, {:.0} frames/s sent",
        s.steps,
        100.0 * s.late_ticks as f64 / s.steps.max(1) as f64,
        s.tick_mean_us / 1e3,
        s.tick_max_us as f64 / 1e3,
        s.links.sent as f64 / wall
    );

    // (b) Lockstep against an in-process responder answering every frame.
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let n = lockstep_vehicles;
    let responders: Vec<StdUdp> = (0..n)
        .map(|_| StdUdp::bind(lo()))
        .collect::<std::io::Result<_>>()?;
    let agent_addrs = responders
        .iter()
        .map(|s| s.local_addr())
        .collect::<std::io::Result<Vec<_>>>()?;
    let cfg = config(
        n,
        Clock::Lockstep {
            timeout: Duration::from_secs(1),
            startup: Duration::from_secs(5),
        },
        agent_addrs,
        None,
    );
    let (server_addrs, stop, handle) = serve(cfg)?;
    let steps = rt.block_on(async {
        let socks: Vec<UdpSocket> = responders
            .into_iter()
            .map(|s| {
                s.set_nonblocking(true)?;
                UdpSocket::from_std(s)
            })
            .collect::<std::io::Result<_>>()?;
        for (i, s) in socks.iter().enumerate() {
            s.send_to(
                &frame::to_bytes(
                    ME,
                    &vocab::set_message_interval(
                        i as u8 + 1,
                        LOCAL_POSITION_NED_DATA::ID,
                        100_000.0,
                    ),
                ),
                server_addrs[i],
            )
            .await?;
        }
        let end = tokio::time::Instant::now() + Duration::from_secs_f64(seconds);
        let mut tasks = Vec::new();
        for (i, s) in socks.into_iter().enumerate() {
            let to = server_addrs[i];
            tasks.push(tokio::spawn(async move {
                let mut buf = vec![0u8; 65_536];
                let mut answered = 0u64;
                while tokio::time::Instant::now() < end {
                    let Ok(Ok((k, _))) =
                        tokio::time::timeout(Duration::from_millis(200), s.recv_from(&mut buf))
                            .await
                    else {
                        continue;
                    };
                    let mut frames = Vec::new();
                    frame::decode_datagram(&buf[..k], &mut DecodeStats::default(), |_, m| {
                        if let MavMessage::LOCAL_POSITION_NED(p) = m {
                            frames.push(p.time_boot_ms);
                        }
                    });
                    for ms in frames {
                        let _ = s
                            .send_to(
                                &frame::to_bytes(
                                    ME,
                                    &Setpoint::default().to_message(i as u8 + 1, ms),
                                ),
                                to,
                            )
                            .await;
                        answered += 1;
                    }
                }
                answered
            }));
        }
        let t0 = Instant::now();
        let mut answered = 0;
        for t in tasks {
            answered += t.await.unwrap_or(0);
        }
        Ok::<_, anyhow::Error>((answered, t0.elapsed()))
    })?;
    let _ = stop.send(());
    let s = handle
        .join()
        .map_err(|_| anyhow::anyhow!("server thread panicked"))??;
    say!(
        "sitl lockstep: {n} vehicles, {:.0} swarm-steps/s ({} steps in {:.1} s, {} answers)",
        s.steps as f64 / steps.1.as_secs_f64(),
        s.steps,
        steps.1.as_secs_f64(),
        steps.0
    );

    // (c) COMMAND_LONG -> COMMAND_ACK round trip on the agent link, real time; unsigned,
    // then both ways signed (MAVLink 2 signing, --signing-key).
    for key in [None, Some(SigningKey::from_passphrase("bench"))] {
        let signed = key.is_some();
        let (acked, p50, p99) = round_trip(round_trips, key)?;
        say!(
            "sitl command round trip{}: {acked} of {round_trips} acked, p50 {:.0} us, p99 {:.0} us (target p99 < 2000 us)",
            if signed { " (signed)" } else { "" },
            p50.as_secs_f64() * 1e6,
            p99.as_secs_f64() * 1e6
        );
    }
    Ok(())
}

/// `n` SET_MESSAGE_INTERVAL -> COMMAND_ACK round trips to one vehicle, signed with `key` if
/// given (the vehicle then signs too): how many were acked, p50 and p99.
fn round_trip(n: usize, key: Option<SigningKey>) -> Result<(usize, Duration, Duration)> {
    let client = StdUdp::bind(lo())?;
    client.set_read_timeout(Some(Duration::from_millis(500)))?;
    let mut cfg = config(
        1,
        Clock::RealTime { speedup: 1.0 },
        vec![client.local_addr()?],
        None,
    );
    cfg.signing = key.clone();
    let mut signer = key.map(|k| Signer::new(k, 7));
    let (server_addrs, stop, handle) = serve(cfg)?;
    let to = server_addrs[0];
    let msg = vocab::set_message_interval(1, ATTITUDE_DATA::ID, 250_000.0);
    let mut rtts = Vec::with_capacity(n);
    let mut buf = vec![0u8; 65_536];
    let epoch = Instant::now();
    for _ in 0..n {
        let t0 = Instant::now();
        // Signing is part of the round trip: the frame is signed here, at send time.
        let request = match signer.as_mut() {
            Some(s) => {
                let mut out = Vec::new();
                // The bench server's clock starts at the signing epoch: so does this one.
                let now = epoch.elapsed().as_micros() as u64 / 10;
                s.encode(ME, &msg, now, &mut out);
                out
            }
            None => frame::to_bytes(ME, &msg),
        };
        client.send_to(&request, to)?;
        let mut got = false;
        while !got && t0.elapsed() < Duration::from_secs(1) {
            let Ok((k, _)) = client.recv_from(&mut buf) else {
                break;
            };
            frame::decode_datagram(&buf[..k], &mut DecodeStats::default(), |_, m| {
                got |= matches!(m, MavMessage::COMMAND_ACK(_))
            });
        }
        if got {
            rtts.push(t0.elapsed());
        }
    }
    let _ = stop.send(());
    let _ = handle.join();
    rtts.sort();
    let pct = |p: f64| {
        rtts.get(((rtts.len() as f64 - 1.0) * p).round() as usize)
            .copied()
            .unwrap_or_default()
    };
    Ok((rtts.len(), pct(0.5), pct(0.99)))
}
