//! `reforest` as a library: what the binary's subcommands share and the tests drive.
//!
//! Layout:
//! - [`inprocess`] — the in-process evaluator: agent cores and vehicle cores over an
//!   in-memory MAVLink link.

pub mod inprocess;
