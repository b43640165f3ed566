//! Telemetry: the events of a step, HEARTBEAT, the streamed messages and the camera frame,
//! encoded as ArduCopter sends them.

// The vehicle's vocabulary (messages, modes, the world's types) is imported once, in
// `vehicle/mod.rs`.
use super::*;

/// STATUSTEXT of a step whose drone released its seed.
pub const TEXT_SEED_RELEASED: &str = "Seed released";
/// STATUSTEXT of a step whose drone was serviced at the station.
pub const TEXT_SERVICED: &str = "Serviced at station: battery full, seed loaded";
/// STATUSTEXT of a step whose drone ran its battery flat.
pub const TEXT_BATTERY_DEPLETED: &str = "Battery depleted: forced landing";
/// STATUSTEXT of a step whose drone crashed.
pub const TEXT_CRASHED: &str = "Crash: vehicle down";

impl Vehicle {
    /// Telemetry and events after a step whose outcome for this drone was `step`, at the
    /// new time `now`; `frame` is the drone's camera frame.
    pub fn report(
        &mut self,
        now: SimTime,
        view: &View<'_>,
        step: &DroneStep,
        frame: &Frame,
        out: &mut Vec<Outgoing>,
    ) {
        if step.dropped {
            out.push(status_text(
                MavSeverity::MAV_SEVERITY_INFO,
                TEXT_SEED_RELEASED,
            ));
        }
        if step.serviced {
            out.push(status_text(MavSeverity::MAV_SEVERITY_INFO, TEXT_SERVICED));
        }
        match step.terminal {
            Some(Terminal::OutOfEnergy) => out.push(status_text(
                MavSeverity::MAV_SEVERITY_EMERGENCY,
                TEXT_BATTERY_DEPLETED,
            )),
            Some(Terminal::Crashed) => out.push(status_text(
                MavSeverity::MAV_SEVERITY_EMERGENCY,
                TEXT_CRASHED,
            )),
            None => {}
        }
        self.mission_tick(now, out);
        if now >= self.next_heartbeat {
            self.next_heartbeat = now + SimDuration::from_micros(1_000_000);
            out.push(autopilot(self.heartbeat()));
            out.push(Outgoing {
                component: CAMERA_COMPONENT_ID,
                msg: camera_heartbeat(),
            });
        }
        let once = std::mem::take(&mut self.once);
        for id in once {
            if let Some(m) = self.build(id, now, view) {
                out.push(autopilot(m));
            }
        }
        for i in 0..self.streams.len() {
            let s = self.streams[i];
            let Some(interval) = s.interval_us else {
                continue;
            };
            if now < s.next_due {
                continue;
            }
            let mut next = s.next_due + SimDuration::from_micros(interval);
            if next <= now {
                next = now + SimDuration::from_micros(interval); // Never burst to catch up.
            }
            self.streams[i].next_due = next;
            if let Some(m) = self.build(s.id, now, view) {
                out.push(autopilot(m));
            }
        }
        if self.params.get("SIM_CAM_ENABLE") != 0.0 {
            let mut px = [0u8; IMAGE_BYTES];
            for (p, v) in px.iter_mut().zip(frame.iter()) {
                *p = quantize(*v);
            }
            for msg in encode_image(&px) {
                out.push(Outgoing {
                    component: CAMERA_COMPONENT_ID,
                    msg,
                });
            }
        }
    }

    pub(super) fn heartbeat(&self) -> MavMessage {
        let mut base = match self.autopilot {
            Autopilot::ArduPilot => {
                let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                    | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED;
                if matches!(
                    self.mode,
                    CopterMode::Guided | CopterMode::Rtl | CopterMode::Land
                ) {
                    base |= MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED;
                }
                base
            }
            Autopilot::Px4 => self.px4_base_mode(),
        };
        if self.armed {
            base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        let status = if self.down {
            MavState::MAV_STATE_EMERGENCY
        } else if self.gcs_failsafe || self.battery_low {
            MavState::MAV_STATE_CRITICAL
        } else if self.armed {
            MavState::MAV_STATE_ACTIVE
        } else {
            MavState::MAV_STATE_STANDBY
        };
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: self.custom_mode(),
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: match self.autopilot {
                Autopilot::ArduPilot => MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
                Autopilot::Px4 => MavAutopilot::MAV_AUTOPILOT_PX4,
            },
            base_mode: base,
            system_status: status,
            mavlink_version: 3,
        })
    }

    /// The message `id` as of now, if this vehicle produces it.
    pub(super) fn build(&self, id: u32, now: SimTime, view: &View<'_>) -> Option<MavMessage> {
        let d = view.drone;
        let f = &d.flight;
        let ms = now.as_boot_millis();
        let p = f.pos_enu_m;
        let ned = self.to_local_ned(p, view);
        let v = enu_to_ned([f.vel_enu_m_s.x, f.vel_enu_m_s.y, f.vel_enu_m_s.z]);
        let home = self.home(view);
        let ground = p.z - d.agl_m;
        let frac = d.battery_frac();
        let capacity = f64::from(self.params.get("BATT_CAPACITY"));
        // A 4S pack: 16.8 V full, 13.2 V empty, linear between (good enough for a gauge).
        let millivolts = (13_200.0 + 3_600.0 * frac).round() as u16;
        let percent = (frac * 100.0).round() as i8;
        Some(match id {
            MSG_HEARTBEAT => self.heartbeat(),
            SYS_STATUS_DATA::ID => {
                // What ArduCopter reports for a healthy copter with GPS and a rangefinder:
                // sensors, the control loops, the AHRS and the passed pre-arm checks.
                let sensors = MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_GYRO
                    | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_ACCEL
                    | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_MAG
                    | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                    | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_GPS
                    | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_LASER_POSITION
                    | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
                    | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
                    | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_YAW_POSITION
                    | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
                    | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
                    | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
                    | MavSysStatusSensor::MAV_SYS_STATUS_AHRS
                    | MavSysStatusSensor::MAV_SYS_STATUS_TERRAIN
                    | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_BATTERY
                    | MavSysStatusSensor::MAV_SYS_STATUS_GEOFENCE
                    | MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK;
                MavMessage::SYS_STATUS(SYS_STATUS_DATA {
                    onboard_control_sensors_present: sensors,
                    onboard_control_sensors_enabled: sensors,
                    onboard_control_sensors_health: sensors,
                    load: 100,
                    voltage_battery: millivolts,
                    current_battery: if self.armed { 1500 } else { 50 },
                    battery_remaining: percent,
                    ..Default::default()
                })
            }
            SYSTEM_TIME_DATA::ID => MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
                time_unix_usec: self.unix_epoch_us + now.as_micros(),
                time_boot_ms: ms,
            }),
            ATTITUDE_DATA::ID => {
                let a = f.accel_enu_m_s2;
                let (a_fwd, a_right) = enu_to_body(f.yaw_rad, a.x, a.y);
                let lift = crate::world::flight::GRAVITY_M_S2 + a.z;
                MavMessage::ATTITUDE(ATTITUDE_DATA {
                    time_boot_ms: ms,
                    roll: libm::atan2(a_right, lift) as f32,
                    pitch: -libm::atan2(a_fwd, lift) as f32,
                    yaw: f.yaw_rad as f32,
                    yawspeed: f.yaw_rate_rad_s as f32,
                    ..Default::default()
                })
            }
            LOCAL_POSITION_NED_DATA::ID => {
                MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                    time_boot_ms: ms,
                    x: ned[0],
                    y: ned[1],
                    z: ned[2],
                    vx: v[0] as f32,
                    vy: v[1] as f32,
                    vz: v[2] as f32,
                })
            }
            GLOBAL_POSITION_INT_DATA::ID => {
                let (lat, lon, alt) = self.geo.to_global_int([p.x, p.y, p.z]);
                let hdg = (wrap_pi(f.yaw_rad).to_degrees().rem_euclid(360.0) * 100.0).round()
                    as u16
                    % 36000;
                MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                    time_boot_ms: ms,
                    lat,
                    lon,
                    alt,
                    relative_alt: ((p.z - home.z) * 1000.0).round() as i32,
                    vx: (v[0] * 100.0).round() as i16,
                    vy: (v[1] * 100.0).round() as i16,
                    vz: (v[2] * 100.0).round() as i16,
                    hdg,
                })
            }
            DISTANCE_SENSOR_DATA::ID => MavMessage::DISTANCE_SENSOR(DISTANCE_SENSOR_DATA {
                time_boot_ms: ms,
                min_distance: 20,
                max_distance: 12_000,
                current_distance: (d.agl_m * 100.0).round().clamp(0.0, 12_000.0) as u16,
                mavtype: MavDistanceSensor::MAV_DISTANCE_SENSOR_LASER,
                id: 0,
                orientation: MavSensorOrientation::MAV_SENSOR_ROTATION_PITCH_270,
                covariance: 0,
            }),
            TERRAIN_REPORT_DATA::ID => {
                let (lat, lon, _) = self.geo.to_global_int([p.x, p.y, ground]);
                MavMessage::TERRAIN_REPORT(TERRAIN_REPORT_DATA {
                    lat,
                    lon,
                    terrain_height: (self.geo.alt_m + ground) as f32,
                    current_height: d.agl_m as f32,
                    spacing: view.world.terrain.cell_m().round() as u16,
                    pending: 0,
                    loaded: 1,
                })
            }
            BATTERY_STATUS_DATA::ID => {
                let mut voltages = [u16::MAX; 10];
                voltages[0] = millivolts;
                MavMessage::BATTERY_STATUS(BATTERY_STATUS_DATA {
                    current_consumed: ((1.0 - frac) * capacity).round() as i32,
                    energy_consumed: -1,
                    temperature: i16::MAX,
                    voltages,
                    current_battery: if self.armed { 1500 } else { 50 },
                    id: 0,
                    battery_function: MavBatteryFunction::MAV_BATTERY_FUNCTION_ALL,
                    mavtype: MavBatteryType::MAV_BATTERY_TYPE_LIPO,
                    battery_remaining: percent,
                })
            }
            HOME_POSITION_DATA::ID => {
                let (lat, lon, alt) = self.geo.to_global_int([home.x, home.y, home.z]);
                let h = self.to_local_ned(home, view);
                MavMessage::HOME_POSITION(HOME_POSITION_DATA {
                    latitude: lat,
                    longitude: lon,
                    altitude: alt,
                    x: h[0],
                    y: h[1],
                    z: h[2],
                    q: [1.0, 0.0, 0.0, 0.0],
                    ..Default::default()
                })
            }
            EXTENDED_SYS_STATE_DATA::ID => {
                let landed_state = if f.landed {
                    MavLandedState::MAV_LANDED_STATE_ON_GROUND
                } else if self.takeoff_z.is_some() {
                    MavLandedState::MAV_LANDED_STATE_TAKEOFF
                } else if self.mode == CopterMode::Land
                    || (self.mode == CopterMode::Rtl && self.rtl == RtlPhase::Land)
                {
                    MavLandedState::MAV_LANDED_STATE_LANDING
                } else {
                    MavLandedState::MAV_LANDED_STATE_IN_AIR
                };
                MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                    vtol_state: MavVtolState::MAV_VTOL_STATE_MC,
                    landed_state,
                })
            }
            NAMED_VALUE_INT_DATA::ID => MavMessage::NAMED_VALUE_INT(NAMED_VALUE_INT_DATA {
                time_boot_ms: ms,
                value: i32::from(d.has_seed),
                name: NAME_SEED.into(),
            }),
            GPS_RAW_INT_DATA::ID => {
                let (lat, lon, alt) = self.geo.to_global_int([p.x, p.y, p.z]);
                let ground_speed = f.vel_enu_m_s.xy().norm();
                let cog = libm::atan2(f.vel_enu_m_s.x, f.vel_enu_m_s.y)
                    .to_degrees()
                    .rem_euclid(360.0);
                MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
                    time_usec: now.as_micros(),
                    lat,
                    lon,
                    alt,
                    eph: 70, // HDOP 0.7
                    epv: 120,
                    vel: (ground_speed * 100.0).round().min(65_534.0) as u16,
                    cog: if ground_speed > 0.2 {
                        ((cog * 100.0).round() as u16) % 36000
                    } else {
                        u16::MAX
                    },
                    fix_type: GpsFixType::GPS_FIX_TYPE_3D_FIX,
                    satellites_visible: 14,
                })
            }
            VFR_HUD_DATA::ID => {
                let (_, _, alt_mm) = self.geo.to_global_int([p.x, p.y, p.z]);
                let heading = wrap_pi(f.yaw_rad).to_degrees().rem_euclid(360.0);
                MavMessage::VFR_HUD(VFR_HUD_DATA {
                    airspeed: f.vel_enu_m_s.xy().norm() as f32,
                    groundspeed: f.vel_enu_m_s.xy().norm() as f32,
                    alt: alt_mm as f32 / 1000.0,
                    climb: f.vel_enu_m_s.z as f32,
                    heading: (heading.round() as i16) % 360,
                    throttle: if self.armed && !f.landed { 50 } else { 0 },
                })
            }
            EKF_STATUS_REPORT_DATA::ID => MavMessage::EKF_STATUS_REPORT(EKF_STATUS_REPORT_DATA {
                velocity_variance: 0.05,
                pos_horiz_variance: 0.05,
                pos_vert_variance: 0.05,
                compass_variance: 0.05,
                terrain_alt_variance: 0.05,
                // ArduCopter's healthy set: everything but constant-position mode, GPS glitch
                // and uninitialised.
                flags: EkfStatusFlags::EKF_ATTITUDE
                    | EkfStatusFlags::EKF_VELOCITY_HORIZ
                    | EkfStatusFlags::EKF_VELOCITY_VERT
                    | EkfStatusFlags::EKF_POS_HORIZ_REL
                    | EkfStatusFlags::EKF_POS_HORIZ_ABS
                    | EkfStatusFlags::EKF_POS_VERT_ABS
                    | EkfStatusFlags::EKF_POS_VERT_AGL
                    | EkfStatusFlags::EKF_PRED_POS_HORIZ_REL
                    | EkfStatusFlags::EKF_PRED_POS_HORIZ_ABS,
            }),
            GPS_GLOBAL_ORIGIN_DATA::ID => {
                // LOCAL_POSITION_NED's origin: where the vehicle powered up.
                let o = self.ekf_origin(view);
                let (lat, lon, alt) = self.geo.to_global_int([o.x, o.y, o.z]);
                MavMessage::GPS_GLOBAL_ORIGIN(GPS_GLOBAL_ORIGIN_DATA {
                    latitude: lat,
                    longitude: lon,
                    altitude: alt,
                })
            }
            MISSION_CURRENT_DATA::ID => self.mission_current_msg(),
            MSG_AUTOPILOT_VERSION => {
                use MavProtocolCapability as Cap;
                let shared = Cap::MAV_PROTOCOL_CAPABILITY_MAVLINK2
                    | Cap::MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                    | Cap::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                    | Cap::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                    | Cap::MAV_PROTOCOL_CAPABILITY_MISSION_INT;
                let (own, version) = match self.autopilot {
                    Autopilot::ArduPilot => {
                        (Cap::MAV_PROTOCOL_CAPABILITY_GRIPPER, FLIGHT_SW_VERSION)
                    }
                    Autopilot::Px4 => (
                        Cap::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
                        px4::PX4_FLIGHT_SW_VERSION,
                    ),
                };
                MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
                    capabilities: shared | own,
                    uid: u64::from(self.sysid()),
                    flight_sw_version: version,
                    ..Default::default()
                })
            }
            _ => return None,
        })
    }
}

pub(super) fn camera_heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_CAMERA,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}
