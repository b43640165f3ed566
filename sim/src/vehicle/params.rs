//! The vehicle's parameter tables: ArduPilot names, units and ranges (the ArduCopter
//! personality), and PX4 names for the PX4 one, each a value that takes effect.
//!
//! The flight stack reads its settings by their ArduPilot names. A PX4 parameter that is the
//! same setting in other units says so ([`Param::setting`]): `MPC_XY_CRUISE` (m/s) is read
//! as `WPNAV_SPEED` (cm/s), so one flight stack flies both tables.

/// One parameter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Param {
    /// ArduPilot name (at most 16 characters).
    pub name: &'static str,
    /// Current value.
    pub value: f32,
    /// Smallest value accepted.
    pub min: f32,
    /// Largest value accepted.
    pub max: f32,
    /// Integer-valued (sent as MAV_PARAM_TYPE_INT32 semantics, still as a float).
    pub integer: bool,
    /// What it does, for the docs.
    pub doc: &'static str,
    /// The flight stack's setting this parameter is, by its ArduPilot name, and the factor
    /// from this parameter's units to that setting's (PX4 names; `None` in the ArduCopter
    /// table, where the name is the setting).
    pub setting: Option<(&'static str, f32)>,
}

const fn p(
    name: &'static str,
    value: f32,
    min: f32,
    max: f32,
    integer: bool,
    doc: &'static str,
) -> Param {
    px(name, value, (min, max), integer, None, doc)
}

/// A PX4 parameter that is the flight stack's setting `setting` times `factor`.
const fn px(
    name: &'static str,
    value: f32,
    (min, max): (f32, f32),
    integer: bool,
    setting: Option<(&'static str, f32)>,
    doc: &'static str,
) -> Param {
    Param {
        name,
        value,
        min,
        max,
        integer,
        doc,
        setting,
    }
}

/// The table every vehicle boots with (SYSID_THISMAV is set per vehicle).
pub const DEFAULTS: &[Param] = &[
    p(
        "SYSID_THISMAV",
        1.0,
        1.0,
        255.0,
        true,
        "MAVLink system id of this vehicle; takes effect at once",
    ),
    p(
        "GUID_TIMEOUT",
        3.0,
        0.1,
        5.0,
        false,
        "s without a GUIDED setpoint before the vehicle brakes and holds",
    ),
    p(
        "FS_GCS_ENABLE",
        1.0,
        0.0,
        1.0,
        true,
        "1: RTL when controller heartbeats stop for FS_GCS_TIMEOUT",
    ),
    p(
        "FS_GCS_TIMEOUT",
        5.0,
        2.0,
        120.0,
        false,
        "s without a controller heartbeat before the GCS failsafe",
    ),
    p(
        "BATT_FS_LOW_ACT",
        2.0,
        0.0,
        2.0,
        true,
        "0: warn only, 1: land, 2: RTL when BATT_LOW_MAH remain",
    ),
    p(
        "BATT_LOW_MAH",
        800.0,
        0.0,
        4000.0,
        false,
        "remaining capacity that triggers the low-battery failsafe, mAh",
    ),
    p(
        "BATT_CAPACITY",
        4000.0,
        100.0,
        100000.0,
        false,
        "battery capacity, mAh (a full 1.0 of the world's battery)",
    ),
    p(
        "GRIPPER_ENABLE",
        1.0,
        0.0,
        1.0,
        true,
        "1: the seed gripper answers MAV_CMD_DO_GRIPPER",
    ),
    p(
        "WPNAV_SPEED",
        1000.0,
        20.0,
        2000.0,
        false,
        "horizontal speed of RTL, position targets and missions, cm/s",
    ),
    p(
        "WPNAV_RADIUS",
        200.0,
        5.0,
        1000.0,
        false,
        "a mission waypoint is reached within this distance, cm",
    ),
    p(
        "WPNAV_SPEED_UP",
        250.0,
        10.0,
        1000.0,
        false,
        "climb speed of take-off and RTL, cm/s",
    ),
    p(
        "WPNAV_SPEED_DN",
        150.0,
        10.0,
        500.0,
        false,
        "descent speed of LAND above 10 m, cm/s",
    ),
    p(
        "LAND_SPEED",
        50.0,
        30.0,
        200.0,
        false,
        "final descent speed of LAND below 10 m, cm/s",
    ),
    p(
        "RTL_ALT",
        1500.0,
        200.0,
        12000.0,
        false,
        "RTL climbs to at least this height above the station, cm",
    ),
    p(
        "DISARM_DELAY",
        10.0,
        0.0,
        127.0,
        false,
        "s armed on the ground before disarming; 0 disables",
    ),
    p(
        "ARMING_CHECK",
        1.0,
        0.0,
        1.0,
        true,
        "1: arming requires the vehicle to be landed, in an armable mode and charged",
    ),
    p(
        "ANGLE_MAX",
        3000.0,
        3000.0,
        3000.0,
        false,
        "lean-angle limit, cdeg (the flight model's, read only)",
    ),
    p(
        "SIM_SPEEDUP",
        1.0,
        0.0,
        1000.0,
        false,
        "simulator speed-up (0 = lockstep); informative, set on the command line",
    ),
    p(
        "SIM_CAM_ENABLE",
        1.0,
        0.0,
        1.0,
        true,
        "1: stream the 16x16 camera from component 100 every decision step",
    ),
];

/// The PX4 personality's table (MAV_SYS_ID is set per vehicle): PX4's names, units and
/// defaults (v1.14-1.15 multicopter), except those marked "swarm", which are configured as
/// the ArduCopter table's so both personalities fly the same mission (PX4's own default in
/// the text).
pub const PX4_DEFAULTS: &[Param] = &[
    px(
        "MAV_SYS_ID",
        1.0,
        (1.0, 250.0),
        true,
        Some(("SYSID_THISMAV", 1.0)),
        "MAVLink system id of this vehicle; takes effect at once",
    ),
    px(
        "SYS_AUTOSTART",
        10015.0,
        (10015.0, 10015.0),
        true,
        None,
        "airframe: 10015, the SITL quadrotor (read only)",
    ),
    px(
        "COM_OF_LOSS_T",
        1.0,
        (0.1, 60.0),
        false,
        Some(("GUID_TIMEOUT", 1.0)),
        "s without a setpoint before OFFBOARD is lost (the failsafe, COM_OBL_RC_ACT)",
    ),
    px(
        "COM_OBL_RC_ACT",
        0.0,
        (0.0, 5.0),
        true,
        None,
        "offboard loss: 0 Position, 1 Altitude, 2 Stabilized (without RC all three fall back to NAV_RCL_ACT), 3 Return, 4 Land, 5 Hold",
    ),
    px(
        "NAV_RCL_ACT",
        2.0,
        (0.0, 3.0),
        true,
        None,
        "with no RC (always here): 0 disabled (Hold), 1 Hold, 2 Return, 3 Land",
    ),
    px(
        "COM_DISARM_LAND",
        2.0,
        (-1.0, 20.0),
        false,
        None,
        "s landed after a take-off before auto-disarm; <= 0 disables",
    ),
    px(
        "COM_DISARM_PRFLT",
        10.0,
        (-1.0, 60.0),
        false,
        None,
        "s armed without taking off before auto-disarm; <= 0 disables",
    ),
    px(
        "COM_LOW_BAT_ACT",
        3.0,
        (0.0, 3.0),
        true,
        None,
        "swarm (PX4: 0): battery action, 0 warn, 1 Return at critical, 2 Land at critical, 3 Return at critical and Land at emergency",
    ),
    px(
        "BAT_LOW_THR",
        0.25,
        (0.12, 0.5),
        false,
        None,
        "swarm (PX4: 0.15): low-battery warning, fraction of capacity left",
    ),
    px(
        "BAT_CRIT_THR",
        0.2,
        (0.05, 0.25),
        false,
        None,
        "swarm (PX4: 0.07): critical battery (COM_LOW_BAT_ACT), fraction left; as BATT_LOW_MAH / BATT_CAPACITY",
    ),
    px(
        "BAT_EMERGEN_THR",
        0.05,
        (0.03, 0.1),
        false,
        None,
        "emergency battery (Land with COM_LOW_BAT_ACT 3), fraction left",
    ),
    px(
        "BAT1_CAPACITY",
        4000.0,
        (100.0, 100000.0),
        false,
        Some(("BATT_CAPACITY", 1.0)),
        "swarm (PX4: -1, unset): battery capacity, mAh (a full 1.0 of the world's battery)",
    ),
    px(
        "MIS_TAKEOFF_ALT",
        2.5,
        (0.0, 80.0),
        false,
        None,
        "take-off height above ground when NAV_TAKEOFF gives no altitude, m",
    ),
    px(
        "RTL_RETURN_ALT",
        15.0,
        (0.0, 150.0),
        false,
        Some(("RTL_ALT", 100.0)),
        "swarm (PX4: 30, as ArduCopter's RTL_ALT here): Return climbs to at least this height above home, m",
    ),
    px(
        "MPC_XY_CRUISE",
        10.0,
        (3.0, 20.0),
        false,
        Some(("WPNAV_SPEED", 100.0)),
        "swarm (PX4: 5): horizontal speed of Return, Hold's reposition and missions, m/s",
    ),
    px(
        "MPC_Z_V_AUTO_UP",
        3.0,
        (0.5, 8.0),
        false,
        Some(("WPNAV_SPEED_UP", 100.0)),
        "climb speed of take-off and Return, m/s",
    ),
    px(
        "MPC_Z_V_AUTO_DN",
        1.5,
        (0.5, 4.0),
        false,
        Some(("WPNAV_SPEED_DN", 100.0)),
        "descent speed of Land above 10 m, m/s",
    ),
    px(
        "MPC_LAND_SPEED",
        0.7,
        (0.6, 3.0),
        false,
        Some(("LAND_SPEED", 100.0)),
        "final descent speed of Land below 10 m, m/s",
    ),
    px(
        "NAV_ACC_RAD",
        2.0,
        (0.05, 200.0),
        false,
        Some(("WPNAV_RADIUS", 100.0)),
        "a mission waypoint is reached within this distance, m",
    ),
    px(
        "PD_GRIPPER_EN",
        1.0,
        (0.0, 1.0),
        true,
        Some(("GRIPPER_ENABLE", 1.0)),
        "swarm (PX4: 0): 1, the seed gripper answers MAV_CMD_DO_GRIPPER",
    ),
    px(
        "SIM_SPEEDUP",
        1.0,
        (0.0, 1000.0),
        false,
        None,
        "simulator speed-up (0 = lockstep); informative, set on the command line",
    ),
    px(
        "SIM_CAM_ENABLE",
        1.0,
        (0.0, 1.0),
        true,
        None,
        "1: stream the 16x16 camera from component 100 every decision step",
    ),
];

/// Why a parameter was not set.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SetError {
    /// No parameter of that name.
    Unknown,
    /// Outside its range, or not a number.
    OutOfRange,
}

/// A vehicle's parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    table: Vec<Param>,
}

impl Params {
    /// The ArduCopter defaults with `SYSID_THISMAV = sysid`.
    pub fn new(sysid: u8) -> Self {
        Params::of(DEFAULTS, sysid)
    }

    /// A table (its first parameter is the system id) with the system id `sysid`.
    pub fn of(defaults: &[Param], sysid: u8) -> Self {
        let mut table = defaults.to_vec();
        table[0].value = f32::from(sysid);
        Params { table }
    }

    /// Every parameter in order.
    pub fn all(&self) -> &[Param] {
        &self.table
    }

    /// Index and parameter by name.
    pub fn find(&self, name: &str) -> Option<(usize, &Param)> {
        self.table.iter().enumerate().find(|(_, p)| p.name == name)
    }

    /// Value by name, or of the parameter that is this setting ([`Param::setting`]) in the
    /// setting's units. The tables are fixed: a setting a table lacks reads as 0 (off), which
    /// the tests pin for every setting the flight stack reads.
    pub fn get(&self, name: &str) -> f32 {
        if let Some((_, p)) = self.find(name) {
            return p.value;
        }
        self.table
            .iter()
            .find_map(|p| match p.setting {
                Some((s, factor)) if s == name => Some(p.value * factor),
                _ => None,
            })
            .unwrap_or(0.0)
    }

    /// Sets a value, rounding integer parameters.
    pub fn set(&mut self, name: &str, value: f32) -> Result<(usize, Param), SetError> {
        let i = self
            .table
            .iter()
            .position(|p| p.name == name)
            .ok_or(SetError::Unknown)?;
        let p = &mut self.table[i];
        let v = if p.integer { value.round() } else { value };
        if !(p.min <= v && v <= p.max) {
            return Err(SetError::OutOfRange);
        }
        p.value = v;
        Ok((i, *p))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_fit_mavlink_and_defaults_are_in_range() {
        for p in DEFAULTS.iter().chain(PX4_DEFAULTS) {
            assert!(p.name.len() <= 16, "{}", p.name);
            assert!(p.min <= p.value && p.value <= p.max, "{}", p.name);
        }
        let params = Params::new(7);
        assert_eq!(params.get("SYSID_THISMAV"), 7.0);
        assert_eq!(params.get("GUID_TIMEOUT"), 3.0);
    }

    #[test]
    fn set_validates() {
        let mut params = Params::new(1);
        assert_eq!(
            params.set("GUID_TIMEOUT", 1.5).map(|(_, p)| p.value),
            Ok(1.5)
        );
        assert_eq!(params.set("GUID_TIMEOUT", 50.0), Err(SetError::OutOfRange));
        assert_eq!(
            params.set("GUID_TIMEOUT", f32::NAN),
            Err(SetError::OutOfRange)
        );
        assert_eq!(params.set("NOPE", 1.0), Err(SetError::Unknown));
        assert_eq!(
            params.set("FS_GCS_ENABLE", 0.6).map(|(_, p)| p.value),
            Ok(1.0),
            "integers round"
        );
    }

    #[test]
    fn px4_names_read_as_the_flight_stacks_settings_in_its_units() {
        let px4 = Params::of(PX4_DEFAULTS, 3);
        assert_eq!(px4.get("SYSID_THISMAV"), 3.0);
        assert_eq!(px4.get("MAV_SYS_ID"), 3.0);
        assert_eq!(
            px4.get("WPNAV_SPEED"),
            1000.0,
            "MPC_XY_CRUISE 10 m/s in cm/s"
        );
        assert_eq!(px4.get("RTL_ALT"), 1500.0, "RTL_RETURN_ALT 15 m in cm");
        assert_eq!(px4.get("GUID_TIMEOUT"), 1.0, "COM_OF_LOSS_T");
        assert_eq!(px4.get("GRIPPER_ENABLE"), 1.0);
        // ArduPilot-only failsafes are off on PX4 (NAV_DLL_ACT 0, its default).
        assert_eq!(px4.get("FS_GCS_ENABLE"), 0.0);
        // Every setting the flight stack reads has a PX4 parameter, except those the PX4
        // personality replaces with its own (failsafes, auto-disarm, arming checks).
        for s in [
            "SYSID_THISMAV",
            "GUID_TIMEOUT",
            "BATT_CAPACITY",
            "GRIPPER_ENABLE",
            "WPNAV_SPEED",
            "WPNAV_SPEED_UP",
            "WPNAV_SPEED_DN",
            "WPNAV_RADIUS",
            "LAND_SPEED",
            "RTL_ALT",
            "SIM_CAM_ENABLE",
        ] {
            assert!(px4.get(s) > 0.0, "{s}");
            assert!(Params::new(1).get(s) > 0.0, "{s}");
        }
    }
}
