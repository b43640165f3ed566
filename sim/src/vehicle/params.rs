//! The vehicle's parameter table: ArduPilot names, units and ranges, values that take effect.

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
}

const fn p(
    name: &'static str,
    value: f32,
    min: f32,
    max: f32,
    integer: bool,
    doc: &'static str,
) -> Param {
    Param {
        name,
        value,
        min,
        max,
        integer,
        doc,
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
    /// The defaults with `SYSID_THISMAV = sysid`.
    pub fn new(sysid: u8) -> Self {
        let mut table = DEFAULTS.to_vec();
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

    /// Value by name; the table is fixed, so a missing name is a programming error caught by
    /// the tests, and reads as 0.
    pub fn get(&self, name: &str) -> f32 {
        self.find(name).map(|(_, p)| p.value).unwrap_or(0.0)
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
        for p in DEFAULTS {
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
}
