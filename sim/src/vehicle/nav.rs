//! Navigation: the position controller the modes fly with, and GUIDED targets.

// The vehicle's vocabulary (messages, modes, the world's types) is imported once, in
// `vehicle/mod.rs`.
use super::*;

/// A guided target resolved into the earth frame at receipt (a body-frame velocity stays in
/// the body frame: ArduPilot rotates it by the yaw at each step).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Guided {
    /// Body-frame velocity and yaw rate.
    Velocity {
        forward_m_s: f64,
        right_m_s: f64,
        up_m_s: f64,
        yaw_rate_rad_s: f64,
    },
    /// Earth-frame velocity, ENU, and yaw rate.
    VelocityEnu {
        enu_m_s: Vector3<f64>,
        yaw_rate_rad_s: f64,
    },
    /// A point to fly to, ENU, and a heading to hold.
    Position {
        enu_m: Vector3<f64>,
        yaw_rad: Option<f64>,
    },
}

/// How fast the position controller may fly toward a point (further capped by the flight
/// limits), m/s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Speeds {
    /// Horizontal (WPNAV_SPEED).
    pub horizontal_m_s: f64,
    /// Up (WPNAV_SPEED_UP).
    pub up_m_s: f64,
    /// Down (WPNAV_SPEED_DN).
    pub down_m_s: f64,
}

impl Speeds {
    /// Horizontal only: height is someone else's business (landing, RTL's climb).
    pub(super) fn horizontal(self) -> Speeds {
        Speeds {
            up_m_s: 0.0,
            down_m_s: 0.0,
            ..self
        }
    }

    /// Up only (RTL's climb).
    pub(super) fn up(self) -> Speeds {
        Speeds {
            horizontal_m_s: 0.0,
            down_m_s: 0.0,
            ..self
        }
    }
}

/// Where a drone braking now comes to rest under the position controller: its position plus
/// velocity over the loop gain (ArduPilot's "stopping point"), so a hold taken while moving
/// starts by asking for exactly the current velocity and slows down smoothly.
pub(super) fn stopping_point(f: &FlightState) -> Vector3<f64> {
    let v = f.vel_enu_m_s;
    f.pos_enu_m + Vector3::new(v.x / POS_P_PER_S, v.y / POS_P_PER_S, v.z / POS_Z_P_PER_S)
}

/// Descent speed of a landing, m/s: slow near the ground.
pub(super) fn land_speed_m_s(d: &Drone, land_speed_m_s: f64, speed_dn_m_s: f64) -> f64 {
    if d.agl_m > LAND_SLOW_BELOW_M {
        speed_dn_m_s
    } else {
        land_speed_m_s
    }
}

/// Position controller toward `target_enu_m`: P on the error, capped at `speeds` and the
/// flight limits, an earth-frame velocity; yaw toward `yaw_rad` if given, else toward the
/// direction of travel when far.
pub(super) fn goto(
    d: &Drone,
    target_enu_m: Vector3<f64>,
    yaw_rad: Option<f64>,
    speeds: Speeds,
    lim: &FlightLimits,
) -> Command {
    let f = &d.flight;
    let e = target_enu_m - f.pos_enu_m;
    let mut vh = e.xy() * POS_P_PER_S;
    let cap = speeds.horizontal_m_s.min(lim.max_forward_m_s);
    if vh.norm() > cap {
        vh *= cap / vh.norm();
    }
    let up = (e.z * POS_Z_P_PER_S).clamp(
        -speeds.down_m_s.min(lim.max_climb_m_s),
        speeds.up_m_s.min(lim.max_climb_m_s),
    );
    let want_yaw = match yaw_rad {
        Some(y) => Some(y),
        None if e.xy().norm() > 5.0 => Some(yaw_of_enu(e.x, e.y)),
        None => None,
    };
    let yaw_rate = want_yaw.map_or(0.0, |y| {
        (wrap_pi(y - f.yaw_rad) * YAW_P_PER_S)
            .clamp(-lim.max_yaw_rate_rad_s, lim.max_yaw_rate_rad_s)
    });
    Command {
        horizontal: Horizontal::Earth {
            east_m_s: vh.x,
            north_m_s: vh.y,
        },
        climb_m_s: up,
        yaw_rate_rad_s: yaw_rate,
    }
}

/// The command for a GUIDED target, clamped to the flight limits.
pub(super) fn guided_command(d: &Drone, g: Guided, speeds: Speeds, lim: &FlightLimits) -> Command {
    // The horizontal speed is capped as a vector, in whichever frame it came.
    let clamp_h = |a: f64, b: f64| {
        let n = a.hypot(b);
        let s = if n > lim.max_forward_m_s {
            lim.max_forward_m_s / n
        } else {
            1.0
        };
        (a * s, b * s)
    };
    let yaw_lim = lim.max_yaw_rate_rad_s;
    match g {
        Guided::Velocity {
            forward_m_s,
            right_m_s,
            up_m_s,
            yaw_rate_rad_s,
        } => {
            let (forward_m_s, right_m_s) = clamp_h(forward_m_s, right_m_s);
            Command {
                horizontal: Horizontal::Body {
                    forward_m_s,
                    right_m_s,
                },
                climb_m_s: up_m_s.clamp(-lim.max_climb_m_s, lim.max_climb_m_s),
                yaw_rate_rad_s: yaw_rate_rad_s.clamp(-yaw_lim, yaw_lim),
            }
        }
        Guided::VelocityEnu {
            enu_m_s,
            yaw_rate_rad_s,
        } => {
            let (east_m_s, north_m_s) = clamp_h(enu_m_s.x, enu_m_s.y);
            Command {
                horizontal: Horizontal::Earth {
                    east_m_s,
                    north_m_s,
                },
                climb_m_s: enu_m_s.z.clamp(-lim.max_climb_m_s, lim.max_climb_m_s),
                yaw_rate_rad_s: yaw_rate_rad_s.clamp(-yaw_lim, yaw_lim),
            }
        }
        Guided::Position { enu_m, yaw_rad } => goto(d, enu_m, yaw_rad, speeds, lim),
    }
}
