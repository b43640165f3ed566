//! `reforest` as a library: what the binary's subcommands share and the tests drive.
//!
//! Layout:
//! - [`inprocess`] — the in-process evaluator: agent cores and vehicle cores over an
//!   in-memory MAVLink link;
//! - [`free_udp_base`] — free loopback ports, for runs that must not collide with another.

pub mod inprocess;

/// A base port with `n` consecutive UDP ports free on 127.0.0.1 now (they may be taken again
/// before they are bound: a probe, not a reservation).
pub fn free_udp_base(n: u16) -> std::io::Result<u16> {
    use std::net::UdpSocket;
    for _ in 0..50 {
        let base = UdpSocket::bind("127.0.0.1:0")?.local_addr()?.port();
        if base < 60_000 && (0..n).all(|i| UdpSocket::bind(("127.0.0.1", base + i)).is_ok()) {
            return Ok(base);
        }
    }
    Err(std::io::Error::new(
        std::io::ErrorKind::AddrInUse,
        format!("no {n} consecutive free UDP ports on 127.0.0.1"),
    ))
}
