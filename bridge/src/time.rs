//! Simulated time: a microsecond count since boot, injected everywhere instead of a wall clock.

use std::fmt;
use std::ops::{Add, AddAssign, Sub};

/// A point on the simulated clock, in whole microseconds since the simulation (or vehicle)
/// booted. Microseconds are MAVLink's own resolution (`time_usec`), and integer time keeps
/// lockstep runs bit-identical however many steps they take.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct SimTime(u64);

impl SimTime {
    /// The boot instant.
    pub const ZERO: SimTime = SimTime(0);

    /// From microseconds since boot.
    pub const fn from_micros(us: u64) -> Self {
        SimTime(us)
    }

    /// From milliseconds since boot.
    pub const fn from_millis(ms: u64) -> Self {
        SimTime(ms * 1_000)
    }

    /// From seconds, rounded to the nearest microsecond; negative or NaN becomes zero.
    pub fn from_secs_f64(s: f64) -> Self {
        if s.is_nan() || s <= 0.0 {
            SimTime(0)
        } else {
            SimTime((s * 1e6).round() as u64)
        }
    }

    /// Microseconds since boot (MAVLink `time_usec`).
    pub const fn as_micros(self) -> u64 {
        self.0
    }

    /// Milliseconds since boot, wrapping like MAVLink's `time_boot_ms` (u32).
    pub const fn as_boot_millis(self) -> u32 {
        (self.0 / 1_000) as u32
    }

    /// Seconds since boot.
    pub fn as_secs_f64(self) -> f64 {
        self.0 as f64 * 1e-6
    }

    /// Time elapsed since `earlier`, zero if `earlier` is later.
    pub const fn saturating_since(self, earlier: SimTime) -> SimDuration {
        SimDuration(self.0.saturating_sub(earlier.0))
    }
}

/// A span of simulated time in microseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct SimDuration(u64);

impl SimDuration {
    /// From microseconds.
    pub const fn from_micros(us: u64) -> Self {
        SimDuration(us)
    }

    /// From seconds, rounded to the nearest microsecond; negative or NaN becomes zero.
    pub fn from_secs_f64(s: f64) -> Self {
        SimDuration(SimTime::from_secs_f64(s).0)
    }

    /// Microseconds.
    pub const fn as_micros(self) -> u64 {
        self.0
    }

    /// Seconds.
    pub fn as_secs_f64(self) -> f64 {
        self.0 as f64 * 1e-6
    }
}

impl Add<SimDuration> for SimTime {
    type Output = SimTime;
    fn add(self, rhs: SimDuration) -> SimTime {
        SimTime(self.0 + rhs.0)
    }
}

impl AddAssign<SimDuration> for SimTime {
    fn add_assign(&mut self, rhs: SimDuration) {
        self.0 += rhs.0;
    }
}

impl Sub for SimTime {
    type Output = SimDuration;
    fn sub(self, rhs: SimTime) -> SimDuration {
        self.saturating_since(rhs)
    }
}

impl fmt::Display for SimTime {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:.3} s", self.as_secs_f64())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conversions_round_trip() {
        let t = SimTime::from_secs_f64(12.3456789);
        assert_eq!(t.as_micros(), 12_345_679);
        assert_eq!(t.as_boot_millis(), 12_345);
        assert_eq!(SimTime::from_millis(250).as_micros(), 250_000);
        assert_eq!(SimTime::from_secs_f64(-1.0), SimTime::ZERO);
        assert_eq!(SimTime::from_secs_f64(f64::NAN), SimTime::ZERO);
    }

    #[test]
    fn hundred_thousand_steps_of_a_tenth_do_not_drift() {
        let dt = SimDuration::from_secs_f64(0.1);
        let mut t = SimTime::ZERO;
        for _ in 0..100_000 {
            t += dt;
        }
        assert_eq!(t.as_micros(), 10_000_000_000);
        assert_eq!(
            t - SimTime::from_micros(1),
            SimDuration::from_micros(9_999_999_999)
        );
        assert_eq!(SimTime::ZERO - t, SimDuration::from_micros(0));
    }
}
