//! The agent over real sockets: the thin tokio layer around [`crate::core::AgentCore`].
//!
//! One UDP link to the vehicle (`udpin:IP:PORT` listens and answers whoever speaks as the
//! vehicle, `udpout:IP:PORT` sends there), and optionally the simulator's radio medium. Once
//! bring-up has succeeded the agent locks onto the vehicle's address: datagrams from anyone
//! else are dropped unread, so a forged telemetry frame cannot redirect its setpoints and a
//! flood cannot take its decisions. The lock is released when the vehicle falls silent. Every message
//! is decoded by the bridge's sans-IO decoder and handed to the core; each new telemetry frame
//! gets one policy decision and one stamped answer.

use std::net::SocketAddr;
use std::time::Duration;

use mavlink::MavHeader;
use reforest_bridge::dialect::MavMessage;
use reforest_bridge::frame::{self, DecodeStats};
use reforest_bridge::medium::RadioPayload;
use reforest_bridge::signing::{Signer, Verifier};
use reforest_bridge::{AUTOPILOT_COMPONENT_ID, vocab};
use thiserror::Error;
use tokio::net::UdpSocket;
use tracing::{debug, info, warn};

use crate::core::{AgentConfig, AgentCore, AgentStats, Phase};
use crate::policy::{Policy, PolicyAction};
use crate::radio::RadioUrl;

/// Component id the agent sends as (MAV_COMP_ID_ONBOARD_COMPUTER).
pub const AGENT_COMPONENT_ID: u8 = 191;
/// Without any message from the vehicle for this long, the link is reported lost.
pub const LINK_LOST_AFTER: Duration = Duration::from_secs(3);

/// How to reach the vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Link {
    /// Listen on this address; answer whoever sends.
    UdpIn(SocketAddr),
    /// Send to this address from an ephemeral port.
    UdpOut(SocketAddr),
}

/// A connection URL that could not be used.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error(
    "--connect {given:?}: expected udpin:IP:PORT or udpout:IP:PORT (for example udpin:127.0.0.1:14540)"
)]
pub struct BadUrl {
    given: String,
}

impl std::str::FromStr for Link {
    type Err = BadUrl;
    fn from_str(s: &str) -> Result<Self, BadUrl> {
        let bad = || BadUrl {
            given: s.to_string(),
        };
        let (scheme, addr) = s.split_once(':').ok_or_else(bad)?;
        let addr: SocketAddr = addr.parse().map_err(|_| bad())?;
        match scheme {
            "udpin" | "udp" => Ok(Link::UdpIn(addr)),
            "udpout" => Ok(Link::UdpOut(addr)),
            _ => Err(bad()),
        }
    }
}

/// Everything one agent process needs.
#[derive(Debug, Clone)]
pub struct RuntimeConfig {
    /// The vehicle link.
    pub link: Link,
    /// The radio: the simulator's medium or a UDP mesh (None: no radio).
    pub radio: Option<RadioUrl>,
    /// The core's settings.
    pub core: AgentConfig,
    /// MAVLink 2 signing of the vehicle link: sign everything sent, accept only frames signed
    /// with this key (None: no signing).
    pub signing: Option<reforest_bridge::signing::SigningKey>,
}

/// The signing timestamp of the wall clock now (the agent's only use of the wall clock; the
/// core never sees it).
fn signing_now() -> u64 {
    let unix_us = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as u64);
    reforest_bridge::signing::timestamp_of_unix_us(unix_us)
}

/// Runs one agent until `shutdown` completes; returns what it did.
///
/// Per telemetry frame: what the radio heard goes into the inbox, the policy decides, the
/// radio message goes out first and the MAVLink answer second (so a lockstep simulator has
/// the radio message before it sees the answer and steps). Silence from the vehicle for
/// [`LINK_LOST_AFTER`] resets the core to `Connecting`; when the vehicle talks again it is
/// brought up afresh (streams, mode, arming; a vehicle still flying is taken over in the air).
pub async fn run(
    cfg: RuntimeConfig,
    mut policy: Box<dyn Policy>,
    shutdown: impl std::future::Future<Output = ()>,
) -> std::io::Result<AgentStats> {
    tokio::pin!(shutdown);
    let sysid = cfg.core.sysid;
    // The policy knows this drone by its index in the swarm (sysid 1 is drone 0), as the
    // in-process swarm does: per-drone state and sampling streams are keyed by it.
    let drone = usize::from(sysid.saturating_sub(1));
    let sock = match cfg.link {
        Link::UdpIn(a) => UdpSocket::bind(a).await?,
        Link::UdpOut(a) => {
            let ip: std::net::IpAddr = if a.ip().is_loopback() {
                [127, 0, 0, 1].into()
            } else {
                [0, 0, 0, 0].into()
            };
            UdpSocket::bind(SocketAddr::new(ip, 0)).await?
        }
    };
    let mut peer = match cfg.link {
        Link::UdpIn(_) => None,
        Link::UdpOut(a) => Some(a),
    };
    let mut radio = match cfg.radio {
        Some(url) => Some(url.open(sysid)?),
        None => None,
    };
    let mut core = AgentCore::new(cfg.core);
    let mut signer = cfg.signing.clone().map(|k| Signer::new(k, 0));
    let mut verifier = cfg.signing.clone().map(Verifier::new);
    let mut seq = 0u8;
    let mut buf = vec![0u8; 65_536];
    let mut stats = DecodeStats::default();
    let mut out = Vec::new();
    let mut radio_out = Vec::new();
    let mut actions: Vec<PolicyAction> = Vec::new();
    let mut heard: Vec<RadioPayload> = Vec::new();
    // The last answer sent (its frame's time_boot_ms, its bytes), to repeat for a repeated frame.
    let mut last_answer: Option<(u32, Vec<u8>)> = None;
    let mut link_up = false;
    // The vehicle's address, once bring-up has succeeded: from then on nothing else is read.
    let mut locked: Option<SocketAddr> = None;
    let mut ignored = 0u64;
    let mut last_heard = tokio::time::Instant::now();
    info!(drone = sysid, link = ?cfg.link, radio = ?cfg.radio, policy = %policy.name(), "agent starting");
    loop {
        // A udpout link says hello until the vehicle answers, so it learns where we are.
        if let (false, Some(p), Link::UdpOut(_)) = (link_up, peer, cfg.link) {
            let _ = sock
                .send_to(
                    &encode(sysid, &mut seq, &mut signer, &vocab::companion_heartbeat()),
                    p,
                )
                .await;
        }
        // Silence is measured from the vehicle's last message, not from any datagram: a
        // flood from elsewhere must not hide a lost vehicle.
        let wait = LINK_LOST_AFTER.saturating_sub(last_heard.elapsed());
        let recv = tokio::select! {
            biased;
            _ = &mut shutdown => break,
            r = tokio::time::timeout(wait, sock.recv_from(&mut buf)) => r,
        };
        let lost = |link_up: &mut bool, locked: &mut Option<SocketAddr>, core: &mut AgentCore| {
            if *link_up {
                warn!(
                    drone = sysid,
                    "no message from the vehicle for {:?}: link lost; will bring it up again when it talks",
                    LINK_LOST_AFTER
                );
                core.link_lost();
                *link_up = false;
                *locked = None;
            }
        };
        let (n, from) = match recv {
            Ok(Ok(v)) => v,
            Ok(Err(e)) if e.kind() == std::io::ErrorKind::ConnectionReset => continue,
            Ok(Err(e)) => return Err(e),
            Err(_) => {
                lost(&mut link_up, &mut locked, &mut core);
                last_heard = tokio::time::Instant::now();
                continue;
            }
        };
        if locked.is_some_and(|v| v != from) {
            // Not our vehicle: dropped unread, whatever it claims to be.
            ignored += 1;
            if ignored.is_power_of_two() {
                warn!(drone = sysid, %from, ignored, "datagrams from an address other than the vehicle's ignored");
            }
            if last_heard.elapsed() >= LINK_LOST_AFTER {
                lost(&mut link_up, &mut locked, &mut core);
                last_heard = tokio::time::Instant::now();
            }
            continue;
        }
        let mut new_frame = false;
        let mut from_vehicle = false;
        let now = signing_now();
        frame::decode_datagram_raw(&buf[..n], &mut stats, |h, m, raw| {
            if let Some(v) = verifier.as_mut() {
                if !v.check(raw, now).accepted() {
                    return; // Unsigned, forged or replayed: not the vehicle.
                }
            }
            from_vehicle |=
                h.system_id == u32::from(sysid) && h.component_id == AUTOPILOT_COMPONENT_ID;
            new_frame |= core.on_message(&h, &m)
        });
        if !from_vehicle {
            continue;
        }
        last_heard = tokio::time::Instant::now();
        if !link_up {
            info!(drone = sysid, %from, "vehicle link up");
            link_up = true;
        }
        if matches!(cfg.link, Link::UdpIn(_)) && locked.is_none() {
            // Until locked, answer whoever last spoke as the vehicle (its sysid, autopilot).
            peer = Some(from);
        }
        if locked.is_none() && core.phase() == Phase::Flying {
            info!(drone = sysid, %from, "vehicle locked: only its datagrams are read from now on");
            locked = Some(from);
        }
        if !new_frame {
            continue;
        }
        let own_pos = core.position_enu();
        if let Some(r) = radio.as_mut() {
            heard.clear();
            r.receive(own_pos, &mut heard);
            core.set_inbox(&heard);
        }
        let action = match core.observe() {
            Some(Ok(obs)) => {
                match policy.act_for(&[drone], std::slice::from_ref(&obs), &mut actions) {
                    Ok(()) => actions.first().copied(),
                    Err(e) => {
                        warn!(drone = sysid, error = %e, "policy failed: hovering this step");
                        Some(PolicyAction::default())
                    }
                }
            }
            Some(Err(missing)) => {
                debug!(drone = sysid, %missing, "observation not ready");
                None
            }
            None => None,
        };
        if core.phase() != Phase::Flying {
            // A new flight: the policy's memory (if any) starts afresh.
            policy.reset(drone);
        }
        out.clear();
        radio_out.clear();
        let frame_ms = core.telemetry.time_boot_ms;
        core.step(action.as_ref(), &mut out, &mut radio_out);
        if let Some(r) = radio.as_mut() {
            r.send(own_pos, &radio_out, u64::from(frame_ms) * 1000);
        }
        if let Some(p) = peer {
            if out.is_empty() {
                // The frame already answered, again: the lockstep simulator re-sends it when
                // our answer was lost. The same answer goes again (no new decision).
                if let Some((ms, bytes)) = &last_answer {
                    if *ms == frame_ms {
                        let _ = sock.send_to(bytes, p).await;
                    }
                }
                continue;
            }
            let mut bytes = Vec::new();
            for m in &out {
                bytes.extend(encode(sysid, &mut seq, &mut signer, m));
            }
            let _ = sock.send_to(&bytes, p).await;
            last_answer = Some((frame_ms, bytes));
        }
    }
    info!(drone = sysid, stats = ?core.stats, ignored, refused_by_signing = ?verifier.map(|v| v.stats), radio_errors = radio.as_ref().map_or(0, |r| r.errors()), "agent stopped");
    Ok(core.stats)
}

/// One frame from the agent's component, signed when there is a signer.
fn encode(sysid: u8, seq: &mut u8, signer: &mut Option<Signer>, msg: &MavMessage) -> Vec<u8> {
    let header = MavHeader {
        system_id: u32::from(sysid),
        component_id: AGENT_COMPONENT_ID,
        sequence: *seq,
    };
    *seq = seq.wrapping_add(1);
    match signer {
        Some(s) => {
            let mut out = Vec::with_capacity(64);
            s.encode(header, msg, signing_now(), &mut out);
            out
        }
        None => frame::to_bytes(header, msg),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn link_urls() {
        assert_eq!(
            "udpin:127.0.0.1:14540".parse(),
            Ok(Link::UdpIn(SocketAddr::from(([127, 0, 0, 1], 14540))))
        );
        assert_eq!(
            "udpout:127.0.0.1:14580".parse(),
            Ok(Link::UdpOut(SocketAddr::from(([127, 0, 0, 1], 14580))))
        );
        let err = "serial:/dev/ttyACM0"
            .parse::<Link>()
            .expect_err("unsupported");
        assert!(err.to_string().contains("expected udpin:IP:PORT"), "{err}");
        assert!("udpin:localhost".parse::<Link>().is_err());
    }
}
