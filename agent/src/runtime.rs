//! The agent over real sockets: the thin tokio layer around [`crate::core::AgentCore`].
//!
//! One UDP link to the vehicle (`udpin:IP:PORT` listens and answers whoever talks,
//! `udpout:IP:PORT` sends there), and optionally the simulator's radio medium. Every message
//! is decoded by the bridge's sans-IO decoder and handed to the core; each new telemetry frame
//! gets one policy decision and one stamped answer.

use std::net::SocketAddr;
use std::time::Duration;

use mavlink::MavHeader;
use reforest_bridge::dialect::{
    HEARTBEAT_DATA, MavAutopilot, MavMessage, MavModeFlag, MavState, MavType,
};
use reforest_bridge::frame::{self, DecodeStats};
use reforest_bridge::medium::{self, RADIO_COMPONENT_ID, RadioPayload};
use thiserror::Error;
use tokio::net::UdpSocket;
use tracing::{debug, info, warn};

use crate::core::{AgentConfig, AgentCore, AgentStats};
use crate::policy::{Policy, PolicyAction};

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
    /// The radio medium to register with (None: no radio).
    pub radio: Option<SocketAddr>,
    /// The core's settings.
    pub core: AgentConfig,
}

/// Runs one agent until `shutdown` completes; returns what it did.
pub async fn run(
    cfg: RuntimeConfig,
    mut policy: Box<dyn Policy>,
    shutdown: impl std::future::Future<Output = ()>,
) -> std::io::Result<AgentStats> {
    tokio::pin!(shutdown);
    let sysid = cfg.core.sysid;
    let sock = match cfg.link {
        Link::UdpIn(a) => UdpSocket::bind(a).await?,
        Link::UdpOut(_) => UdpSocket::bind(SocketAddr::from(([127, 0, 0, 1], 0))).await?,
    };
    let mut peer = match cfg.link {
        Link::UdpIn(_) => None,
        Link::UdpOut(a) => Some(a),
    };
    let radio = match cfg.radio {
        Some(medium_addr) => {
            let r = UdpSocket::bind(SocketAddr::from(([127, 0, 0, 1], 0))).await?;
            Some((r, medium_addr))
        }
        None => None,
    };
    let mut core = AgentCore::new(cfg.core);
    let mut seq = 0u8;
    let mut radio_seq = 0u8;
    let mut buf = vec![0u8; 65_536];
    let mut rbuf = vec![0u8; 65_536];
    let mut stats = DecodeStats::default();
    let mut out = Vec::new();
    let mut radio_out = Vec::new();
    let mut actions: Vec<PolicyAction> = Vec::new();
    let mut heard: Vec<RadioPayload> = Vec::new();
    let mut frames_since_heartbeat = u32::MAX;
    let mut link_up = false;
    info!(drone = sysid, link = ?cfg.link, policy = %policy.name(), "agent starting");
    // Register with the medium, and say hello so a udpout link learns its peer.
    if let Some((r, to)) = &radio {
        let _ = r
            .send_to(
                &encode(sysid, RADIO_COMPONENT_ID, &mut radio_seq, &heartbeat()),
                *to,
            )
            .await;
    }
    if let Some(p) = peer {
        let _ = sock
            .send_to(
                &encode(sysid, AGENT_COMPONENT_ID, &mut seq, &heartbeat()),
                p,
            )
            .await;
    }
    loop {
        let recv = tokio::select! {
            biased;
            _ = &mut shutdown => break,
            r = tokio::time::timeout(LINK_LOST_AFTER, sock.recv_from(&mut buf)) => r,
        };
        let (n, from) = match recv {
            Ok(Ok(v)) => v,
            Ok(Err(e)) if e.kind() == std::io::ErrorKind::ConnectionReset => continue,
            Ok(Err(e)) => return Err(e),
            Err(_) => {
                if link_up {
                    warn!(
                        drone = sysid,
                        "no message from the vehicle for {:?}: link lost, waiting", LINK_LOST_AFTER
                    );
                    link_up = false;
                }
                continue;
            }
        };
        if !link_up {
            info!(drone = sysid, %from, "vehicle link up");
            link_up = true;
        }
        if matches!(cfg.link, Link::UdpIn(_)) {
            peer = Some(from);
        }
        let mut new_frame = false;
        frame::decode_datagram(&buf[..n], &mut stats, |h, m| {
            new_frame |= core.on_message(&h, &m)
        });
        if !new_frame {
            continue;
        }
        // What the radio heard since the last frame.
        if let Some((r, _)) = &radio {
            heard.clear();
            while let Ok((k, _)) = r.try_recv_from(&mut rbuf) {
                frame::decode_datagram(&rbuf[..k], &mut stats, |_, m| {
                    if let Some(p @ RadioPayload::Neighbour(_)) = medium::from_message(&m) {
                        heard.push(p);
                    }
                });
            }
            core.set_inbox(&heard);
        }
        let action = match core.observe() {
            Some(Ok(obs)) => match policy.act(std::slice::from_ref(&obs), &mut actions) {
                Ok(()) => actions.first().copied(),
                Err(e) => {
                    warn!(drone = sysid, error = %e, "policy failed: hovering this step");
                    Some(PolicyAction::default())
                }
            },
            Some(Err(missing)) => {
                debug!(drone = sysid, %missing, "observation not ready");
                None
            }
            None => None,
        };
        out.clear();
        radio_out.clear();
        core.step(action.as_ref(), &mut out, &mut radio_out);
        frames_since_heartbeat = frames_since_heartbeat.saturating_add(1);
        if frames_since_heartbeat >= 10 {
            frames_since_heartbeat = 0;
            out.insert(0, heartbeat());
        }
        if let Some(p) = peer {
            let mut bytes = Vec::new();
            for m in &out {
                bytes.extend(encode(sysid, AGENT_COMPONENT_ID, &mut seq, m));
            }
            let _ = sock.send_to(&bytes, p).await;
        }
        if let Some((r, to)) = &radio {
            for p in &radio_out {
                let msg = medium::to_message(*p, u64::from(core.telemetry.time_boot_ms) * 1000);
                let _ = r
                    .send_to(
                        &encode(sysid, RADIO_COMPONENT_ID, &mut radio_seq, &msg),
                        *to,
                    )
                    .await;
            }
        }
    }
    info!(drone = sysid, stats = ?core.stats, "agent stopped");
    Ok(core.stats)
}

fn heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

fn encode(sysid: u8, component: u8, seq: &mut u8, msg: &MavMessage) -> Vec<u8> {
    let header = MavHeader {
        system_id: u32::from(sysid),
        component_id: component,
        sequence: *seq,
    };
    *seq = seq.wrapping_add(1);
    frame::to_bytes(header, msg)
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
