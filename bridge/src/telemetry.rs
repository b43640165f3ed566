//! What an agent knows about its vehicle: one snapshot, updated message by message.
//!
//! | snapshot field | message (component) | note |
//! |---|---|---|
//! | `armed`, `custom_mode`, `system_status` | HEARTBEAT (1) | base_mode SAFETY_ARMED |
//! | `pos_ned_m`, `vel_ned_m_s`, `time_boot_ms` | LOCAL_POSITION_NED (1) | f32, lossless; from the EKF origin |
//! | `ekf_origin` | GPS_GLOBAL_ORIGIN (1) | the local frame's zero on the globe |
//! | `yaw_rad` | ATTITUDE (1) | NED yaw, f32 |
//! | `home_ned_m` | HOME_POSITION (1) | the drone station |
//! | `agl_m` | TERRAIN_REPORT.current_height (1), else DISTANCE_SENSOR (cm) | |
//! | `battery_frac` | BATTERY_STATUS.battery_remaining (1) | percent, as every autopilot reports it |
//! | `has_seed` | NAMED_VALUE_INT `SEED` (1) | simulator extension; real grippers do not report |
//! | `landed` | EXTENDED_SYS_STATE (1) | |
//! | `image` | DATA_TRANSMISSION_HANDSHAKE + ENCAPSULATED_DATA (100) | see [`crate::image`] |

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{MavLandedState, MavMessage, MavModeFlag, MavState};

use crate::AUTOPILOT_COMPONENT_ID;
use crate::geo::GeoOrigin;
use crate::image::{CAMERA_COMPONENT_ID, IMAGE_BYTES, ImageAssembler};

/// NAMED_VALUE_INT name carrying "holding a seed" (0 or 1).
pub const NAME_SEED: &str = "SEED";

/// The latest known state of one vehicle.
#[derive(Debug, Clone, Default)]
pub struct Telemetry {
    /// The vehicle's system id; messages from others are ignored.
    pub sysid: u8,
    /// A HEARTBEAT has been seen.
    pub heartbeat_seen: bool,
    /// Motors armed.
    pub armed: bool,
    /// Flight mode number.
    pub custom_mode: u32,
    /// MAV_STATE of the last heartbeat.
    pub system_status: Option<MavState>,
    /// `time_boot_ms` of the last LOCAL_POSITION_NED: the telemetry frame's time.
    pub time_boot_ms: u32,
    /// Position, m, local NED from the EKF origin ([`Self::ekf_origin`]).
    pub pos_ned_m: Option<[f32; 3]>,
    /// Velocity, m/s, NED.
    pub vel_ned_m_s: [f32; 3],
    /// Yaw, rad, NED (0 = north, clockwise positive).
    pub yaw_rad: Option<f32>,
    /// Home (the station), m, local NED.
    pub home_ned_m: Option<[f32; 3]>,
    /// The EKF origin, the local frame's zero: latitude and longitude (1e-7 degrees) and
    /// altitude (mm above mean sea level), as GPS_GLOBAL_ORIGIN carries them.
    pub ekf_origin: Option<[i32; 3]>,
    /// Height above ground, m.
    pub agl_m: Option<f32>,
    agl_from_terrain: bool,
    /// Battery, 0..1.
    pub battery_frac: Option<f32>,
    /// Holding a seed.
    pub has_seed: Option<bool>,
    /// Landed state.
    pub landed: Option<MavLandedState>,
    /// Latest camera image, raw bytes.
    pub image: Option<[u8; IMAGE_BYTES]>,
    /// Count of images received.
    pub images: u64,
    assembler: ImageAssembler,
}

/// What a message changed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Changed {
    /// A heartbeat arrived.
    pub heartbeat: bool,
    /// A new telemetry frame (LOCAL_POSITION_NED).
    pub position: bool,
    /// A complete camera image.
    pub image: bool,
}

impl Telemetry {
    /// An empty snapshot for the vehicle `sysid`.
    pub fn new(sysid: u8) -> Self {
        Telemetry {
            sysid,
            ..Default::default()
        }
    }

    /// Applies one received message.
    pub fn apply(&mut self, header: &MavHeader, msg: &MavMessage) -> Changed {
        let mut changed = Changed::default();
        if header.system_id != u32::from(self.sysid) {
            return changed;
        }
        if header.component_id == CAMERA_COMPONENT_ID {
            if let Some(img) = self.assembler.apply(msg) {
                self.image = Some(img);
                self.images += 1;
                changed.image = true;
            }
            return changed;
        }
        if header.component_id != AUTOPILOT_COMPONENT_ID {
            // Another component of the vehicle's system (a companion computer, this very
            // agent's frames looped back by a router) is not the autopilot.
            return changed;
        }
        match msg {
            MavMessage::HEARTBEAT(h) => {
                self.heartbeat_seen = true;
                self.armed = h
                    .base_mode
                    .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                self.custom_mode = h.custom_mode;
                self.system_status = Some(h.system_status);
                changed.heartbeat = true;
            }
            MavMessage::LOCAL_POSITION_NED(p) => {
                self.pos_ned_m = Some([p.x, p.y, p.z]);
                self.vel_ned_m_s = [p.vx, p.vy, p.vz];
                self.time_boot_ms = p.time_boot_ms;
                changed.position = true;
            }
            MavMessage::ATTITUDE(a) => self.yaw_rad = Some(a.yaw),
            MavMessage::HOME_POSITION(h) => self.home_ned_m = Some([h.x, h.y, h.z]),
            MavMessage::GPS_GLOBAL_ORIGIN(o) => {
                self.ekf_origin = Some([o.latitude, o.longitude, o.altitude]);
            }
            MavMessage::TERRAIN_REPORT(t) => {
                self.agl_m = Some(t.current_height);
                self.agl_from_terrain = true;
            }
            MavMessage::DISTANCE_SENSOR(d) if !self.agl_from_terrain => {
                self.agl_m = Some(f32::from(d.current_distance) / 100.0);
            }
            MavMessage::BATTERY_STATUS(b) if b.battery_remaining >= 0 => {
                self.battery_frac = Some(f32::from(b.battery_remaining) / 100.0);
            }
            MavMessage::NAMED_VALUE_INT(v)
                if v.name.to_str().map(|s| s.trim_end_matches('\0')) == Ok(NAME_SEED) =>
            {
                self.has_seed = Some(v.value != 0);
            }
            MavMessage::EXTENDED_SYS_STATE(e) => self.landed = Some(e.landed_state),
            _ => {}
        }
        changed
    }

    /// The EKF origin in the local ENU frame of `area` (m): what is added to a local
    /// position to place it in that frame. Latitude and longitude come in 1e-7 degrees, so
    /// this is good to about a centimetre.
    pub fn ekf_origin_in(&self, area: &GeoOrigin) -> Option<[f64; 3]> {
        self.ekf_origin
            .map(|[lat, lon, alt_mm]| area.int_to_enu(lat, lon, f64::from(alt_mm) / 1000.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{
        HEARTBEAT_DATA, LOCAL_POSITION_NED_DATA, NAMED_VALUE_INT_DATA,
    };

    fn from(sys: u32, comp: u8) -> MavHeader {
        MavHeader {
            system_id: sys,
            component_id: comp,
            sequence: 0,
        }
    }

    #[test]
    fn applies_only_its_own_vehicle() {
        let mut t = Telemetry::new(2);
        let pos = MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: 500,
            x: 1.0,
            y: 2.0,
            z: -3.0,
            ..Default::default()
        });
        assert!(!t.apply(&from(3, 1), &pos).position);
        assert!(t.apply(&from(2, 1), &pos).position);
        assert_eq!((t.pos_ned_m, t.time_boot_ms), (Some([1.0, 2.0, -3.0]), 500));
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 4,
            base_mode: MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED
                | MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            ..Default::default()
        });
        t.apply(&from(2, 1), &hb);
        assert!(t.armed && t.custom_mode == 4);
        let seed = MavMessage::NAMED_VALUE_INT(NAMED_VALUE_INT_DATA {
            value: 1,
            name: NAME_SEED.into(),
            time_boot_ms: 0,
        });
        t.apply(&from(2, 1), &seed);
        assert_eq!(t.has_seed, Some(true));
    }

    #[test]
    fn images_come_from_the_camera_component() {
        let mut t = Telemetry::new(1);
        let img = [42u8; IMAGE_BYTES];
        let mut got = false;
        for m in crate::image::encode_image(&img) {
            got |= t.apply(&from(1, CAMERA_COMPONENT_ID), &m).image;
        }
        assert!(got);
        assert_eq!(t.image, Some(img));
    }
}
