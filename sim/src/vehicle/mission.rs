//! The mission protocol and AUTO: upload (MISSION_COUNT, then the vehicle asks for every
//! item with MISSION_REQUEST_INT and closes with MISSION_ACK), download (MISSION_REQUEST_LIST,
//! MISSION_COUNT, MISSION_REQUEST(_INT) answered item by item), clear and set-current, home as
//! item 0, as ArduPilot's `MissionItemProtocol` serves them; and AUTO flying the stored
//! mission with MISSION_CURRENT and MISSION_ITEM_REACHED.
//!
//! The two personalities number the same stored items differently on the wire. ArduPilot
//! puts home at sequence 0 (written by the vehicle, ignored on upload), so the first stored
//! item is 1; PX4 keeps home out of the mission (it is HOME_POSITION only), so the first
//! stored item is 0, and MISSION_COUNT, MISSION_CURRENT, MISSION_ITEM_REACHED and set-current
//! count from there ([`Vehicle::first_seq`]). Inside, [`AutoRun::current`] is 1-based either way.
//!
//! Only the mission type MISSION is stored. The `mavlink` crate's dialect drops MAVLink 2
//! extension fields, `mission_type` among them, so the server reads it off the frame and
//! hands a fence or rally message to [`Vehicle::other_mission_list`] instead: those lists are
//! empty here (the world has its own geofence, RTL goes home), clearing them succeeds, and an
//! upload is refused MAV_MISSION_UNSUPPORTED; the answer goes out with the same
//! `mission_type`, so the client's transfer of that list ends, and the mission is untouched.

// The vehicle's vocabulary (messages, modes, the world's types) is imported once, in
// `vehicle/mod.rs`.
use super::nav::goto;
use super::*;

/// Most items a mission may hold (ArduPilot SITL stores 700-odd).
pub(super) const MAX_ITEMS: u16 = 700;
/// The vehicle asks again for an item not received after this long.
const REQUEST_RETRY: SimDuration = SimDuration::from_micros(500_000);
/// An upload is abandoned after this many unanswered requests (about 8 s, as ArduPilot).
const REQUEST_TRIES: u8 = 16;

/// One stored mission item, in MISSION_ITEM_INT's terms: `x`, `y` are latitude and longitude
/// in degrees for the global frames, the raw fifth and sixth parameters otherwise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Item {
    pub command: MavCmd,
    pub frame: MavFrame,
    pub params: [f32; 4],
    pub x: f64,
    pub y: f64,
    pub z: f32,
    pub autocontinue: bool,
}

/// An upload in progress.
#[derive(Debug, Clone)]
struct Upload {
    from: (u32, u8),
    count: u16,
    items: Vec<Item>,
    /// Ask with MISSION_REQUEST_INT (false once the sender answers with MISSION_ITEM).
    int: bool,
    asked_at: SimTime,
    tries: u8,
}

/// Where AUTO is in the mission.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct AutoRun {
    /// The item being flown, 1-based (ArduPilot's sequence; see [`Vehicle::wire_seq`]).
    pub current: u16,
    /// The current item's target, resolved when it started.
    pub target: Option<Vector3<f64>>,
    /// When the current navigation item's target was reached.
    pub reached_at: Option<SimTime>,
    /// The target of the last item done that had one: where a finished mission holds.
    pub last_target: Option<Vector3<f64>>,
    /// Every item done.
    pub complete: bool,
    /// Whether MISSION_CURRENT must be sent for a change.
    pub announce: bool,
}

impl Default for AutoRun {
    fn default() -> Self {
        AutoRun {
            current: 1,
            target: None,
            reached_at: None,
            last_target: None,
            complete: false,
            announce: true,
        }
    }
}

/// The stored mission and the protocol's state.
#[derive(Debug, Clone, Default)]
pub(super) struct Missions {
    /// The stored items, home not among them (ArduPilot's item 0 is made on download).
    pub items: Vec<Item>,
    upload: Option<Upload>,
    pub run: AutoRun,
}

fn is_global(frame: MavFrame) -> bool {
    matches!(
        frame,
        MavFrame::MAV_FRAME_GLOBAL
            | MavFrame::MAV_FRAME_GLOBAL_INT
            | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
            | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
            | MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT
            | MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT_INT
    )
}

/// The commands AUTO flies (navigation, then the immediate ones).
fn flown(command: MavCmd) -> bool {
    use MavCmd::*;
    matches!(
        command,
        MAV_CMD_NAV_WAYPOINT
            | MAV_CMD_NAV_TAKEOFF
            | MAV_CMD_NAV_LOITER_TIME
            | MAV_CMD_NAV_LOITER_UNLIM
            | MAV_CMD_NAV_LAND
            | MAV_CMD_NAV_RETURN_TO_LAUNCH
            | MAV_CMD_DO_GRIPPER
            | MAV_CMD_DO_CHANGE_SPEED
            | MAV_CMD_CONDITION_YAW
            | MAV_CMD_CONDITION_DELAY
    )
}

fn is_nav(command: MavCmd) -> bool {
    (command as u32) < MavCmd::MAV_CMD_NAV_LAST as u32
}

impl Item {
    /// An item as MISSION_ITEM_INT carries it; `Err` with the MISSION_ACK type if AUTO could
    /// not fly it.
    pub(super) fn from_int(m: &MISSION_ITEM_INT_DATA) -> Result<Item, MavMissionResult> {
        let global = is_global(m.frame);
        let scale = |v: i32| {
            if global {
                f64::from(v) * 1e-7
            } else {
                f64::from(v)
            }
        };
        Item::checked(Item {
            command: m.command,
            frame: m.frame,
            params: [m.param1, m.param2, m.param3, m.param4],
            x: scale(m.x),
            y: scale(m.y),
            z: m.z,
            autocontinue: m.autocontinue != 0,
        })
    }

    /// An item as MISSION_ITEM (floats) carries it.
    pub(super) fn from_float(m: &MISSION_ITEM_DATA) -> Result<Item, MavMissionResult> {
        Item::checked(Item {
            command: m.command,
            frame: m.frame,
            params: [m.param1, m.param2, m.param3, m.param4],
            x: f64::from(m.x),
            y: f64::from(m.y),
            z: m.z,
            autocontinue: m.autocontinue != 0,
        })
    }

    fn checked(item: Item) -> Result<Item, MavMissionResult> {
        use MavMissionResult::*;
        let finite = item.params.iter().all(|p| p.is_finite() || p.is_nan())
            && item.x.is_finite()
            && item.y.is_finite()
            && item.z.is_finite();
        if !finite {
            return Err(MAV_MISSION_INVALID);
        }
        if !flown(item.command) {
            return Err(MAV_MISSION_UNSUPPORTED);
        }
        if is_nav(item.command)
            && !is_global(item.frame)
            && item.command != MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH
        {
            return Err(MAV_MISSION_UNSUPPORTED_FRAME);
        }
        if is_global(item.frame) && (item.x.abs() > 90.0 || item.y.abs() > 180.0) {
            return Err(if item.x.abs() > 90.0 {
                MAV_MISSION_INVALID_PARAM5_X
            } else {
                MAV_MISSION_INVALID_PARAM6_Y
            });
        }
        Ok(item)
    }

    fn to_int(self, seq: u16, to: (u8, u8), current: bool) -> MISSION_ITEM_INT_DATA {
        let global = is_global(self.frame);
        let scale = |v: f64| {
            if global {
                (v * 1e7).round() as i32
            } else {
                v.round() as i32
            }
        };
        MISSION_ITEM_INT_DATA {
            param1: self.params[0],
            param2: self.params[1],
            param3: self.params[2],
            param4: self.params[3],
            x: scale(self.x),
            y: scale(self.y),
            z: self.z,
            seq,
            command: self.command,
            target_system: to.0,
            target_component: to.1,
            frame: self.frame,
            current: u8::from(current),
            autocontinue: u8::from(self.autocontinue),
        }
    }

    fn to_float(self, seq: u16, to: (u8, u8), current: bool) -> MISSION_ITEM_DATA {
        MISSION_ITEM_DATA {
            param1: self.params[0],
            param2: self.params[1],
            param3: self.params[2],
            param4: self.params[3],
            x: self.x as f32,
            y: self.y as f32,
            z: self.z,
            seq,
            command: self.command,
            target_system: to.0,
            target_component: to.1,
            frame: self.frame,
            current: u8::from(current),
            autocontinue: u8::from(self.autocontinue),
        }
    }
}

fn to_of(from: &MavHeader) -> (u8, u8) {
    (from.system_id as u8, from.component_id)
}

impl Vehicle {
    /// The sequence number of the first stored item: 1 on ArduPilot (home is item 0), 0 on
    /// PX4 (home is not a mission item).
    pub(super) fn first_seq(&self) -> u16 {
        match self.autopilot {
            Autopilot::ArduPilot => 1,
            Autopilot::Px4 => 0,
        }
    }

    /// The wire's sequence number of the 1-based stored item `current`.
    pub(super) fn wire_seq(&self, current: u16) -> u16 {
        (current + self.first_seq()).saturating_sub(1)
    }

    /// The 1-based stored item a wire sequence number names; `None` for ArduPilot's home.
    fn stored_index(&self, seq: u16) -> Option<u16> {
        (seq.checked_add(1)?)
            .checked_sub(self.first_seq())
            .filter(|&i| i > 0)
    }

    /// Home as mission item 0: a waypoint at home, altitude above mean sea level.
    fn home_item(&self, view: &View<'_>) -> Item {
        let h = self.home(view);
        let (lat, lon, alt) = self.geo.to_global([h.x, h.y, h.z]);
        Item {
            command: MavCmd::MAV_CMD_NAV_WAYPOINT,
            frame: MavFrame::MAV_FRAME_GLOBAL,
            params: [0.0; 4],
            x: lat,
            y: lon,
            z: alt as f32,
            autocontinue: true,
        }
    }

    /// The mission protocol's messages; false for a message that is not one of them.
    pub(super) fn mission_service(
        &mut self,
        now: SimTime,
        from: &MavHeader,
        msg: &MavMessage,
        view: &View<'_>,
        out: &mut Vec<Outgoing>,
    ) -> bool {
        use MavMissionResult::*;
        match msg {
            MavMessage::MISSION_REQUEST_LIST(r) => {
                let _ = r;
                let count = self.missions.items.len() as u16 + self.first_seq();
                out.push(autopilot(MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                    count,
                    target_system: from.system_id as u8,
                    target_component: from.component_id,
                })));
            }
            MavMessage::MISSION_REQUEST_INT(r) => match self.download_item(r.seq, view) {
                Some(item) => out.push(autopilot(MavMessage::MISSION_ITEM_INT(item.to_int(
                    r.seq,
                    to_of(from),
                    r.seq == self.wire_seq(self.missions.run.current),
                )))),
                None => out.push(self.mission_ack(from, MAV_MISSION_INVALID_SEQUENCE)),
            },
            MavMessage::MISSION_REQUEST(r) => match self.download_item(r.seq, view) {
                Some(item) => out.push(autopilot(MavMessage::MISSION_ITEM(item.to_float(
                    r.seq,
                    to_of(from),
                    r.seq == self.wire_seq(self.missions.run.current),
                )))),
                None => out.push(self.mission_ack(from, MAV_MISSION_INVALID_SEQUENCE)),
            },
            MavMessage::MISSION_COUNT(c) => {
                if c.count > MAX_ITEMS {
                    out.push(self.mission_ack(from, MAV_MISSION_NO_SPACE));
                } else if c.count == 0 {
                    self.replace_mission(Vec::new());
                    out.push(self.mission_ack(from, MAV_MISSION_ACCEPTED));
                } else {
                    self.missions.upload = Some(Upload {
                        from: (from.system_id, from.component_id),
                        count: c.count,
                        items: Vec::with_capacity(usize::from(c.count)),
                        int: true,
                        asked_at: now,
                        tries: 1,
                    });
                    out.push(self.request_next(from.system_id, from.component_id));
                }
            }
            MavMessage::MISSION_ITEM_INT(m) if m.current < 2 => {
                let item = Item::from_int(m);
                self.upload_item(from, m.seq, item, true, out);
            }
            MavMessage::MISSION_ITEM(m) if m.current < 2 => {
                let item = Item::from_float(m);
                self.upload_item(from, m.seq, item, false, out);
            }
            MavMessage::MISSION_CLEAR_ALL(c) => {
                let _ = c;
                self.replace_mission(Vec::new());
                out.push(self.mission_ack(from, MAV_MISSION_ACCEPTED));
            }
            MavMessage::MISSION_SET_CURRENT(s) => {
                self.set_mission_current(s.seq);
                out.push(self.mission_current());
            }
            MavMessage::MISSION_ACK(_) => {} // A client closing its download.
            _ => {
                let _ = view;
                return false;
            }
        }
        true
    }

    /// A mission-protocol message for a list other than the mission (`mission_type` fence,
    /// rally or all, as the server read it off the frame): the reply, to be sent with the
    /// same `mission_type`; `None` for what needs none (an item nobody asked for, an ACK).
    pub fn other_mission_list(&mut self, from: &MavHeader, msg: &MavMessage) -> Option<MavMessage> {
        use MavMissionResult::*;
        self.stats.other_mission_lists += 1;
        let ack = |r| match self.mission_ack(from, r).msg {
            m @ MavMessage::MISSION_ACK(_) => Some(m),
            _ => None,
        };
        match msg {
            MavMessage::MISSION_REQUEST_LIST(_) => {
                Some(MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                    count: 0,
                    target_system: from.system_id as u8,
                    target_component: from.component_id,
                }))
            }
            MavMessage::MISSION_REQUEST_INT(_) | MavMessage::MISSION_REQUEST(_) => {
                ack(MAV_MISSION_INVALID_SEQUENCE)
            }
            MavMessage::MISSION_COUNT(c) if c.count == 0 => ack(MAV_MISSION_ACCEPTED),
            MavMessage::MISSION_COUNT(_) => ack(MAV_MISSION_UNSUPPORTED),
            MavMessage::MISSION_CLEAR_ALL(_) => ack(MAV_MISSION_ACCEPTED),
            _ => None,
        }
    }

    fn download_item(&self, seq: u16, view: &View<'_>) -> Option<Item> {
        match self.stored_index(seq) {
            None => Some(self.home_item(view)),
            Some(i) => self.missions.items.get(usize::from(i) - 1).copied(),
        }
    }

    fn request_next(&self, system: u32, component: u8) -> Outgoing {
        let u = self
            .missions
            .upload
            .as_ref()
            .expect("an upload in progress");
        let seq = u.items.len() as u16;
        let (target_system, target_component) = (system as u8, component);
        autopilot(if u.int {
            MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                seq,
                target_system,
                target_component,
            })
        } else {
            MavMessage::MISSION_REQUEST(MISSION_REQUEST_DATA {
                seq,
                target_system,
                target_component,
            })
        })
    }

    fn upload_item(
        &mut self,
        from: &MavHeader,
        seq: u16,
        item: Result<Item, MavMissionResult>,
        int: bool,
        out: &mut Vec<Outgoing>,
    ) {
        use MavMissionResult::*;
        let who = (from.system_id, from.component_id);
        let placeholder = self.home_placeholder();
        let home_first = self.first_seq() == 1;
        let Some(u) = self.missions.upload.as_mut() else {
            out.push(self.mission_ack(from, MAV_MISSION_DENIED));
            return;
        };
        if u.from != who {
            out.push(self.mission_ack(from, MAV_MISSION_DENIED));
            return;
        }
        if usize::from(seq) != u.items.len() {
            // A repeat or a skip: ask again for the one expected.
            out.push(self.request_next(who.0, who.1));
            return;
        }
        // ArduPilot's item 0 is home: its content is not stored (it keeps its own home).
        let item = match item {
            Ok(i) => i,
            Err(_) if seq == 0 && home_first => placeholder,
            Err(e) => {
                self.missions.upload = None;
                self.stats.mission_refused += 1;
                out.push(self.mission_ack(from, e));
                return;
            }
        };
        u.int = int;
        u.items.push(item);
        u.tries = 0;
        if u.items.len() == usize::from(u.count) {
            let mut items = self.missions.upload.take().expect("upload").items;
            if home_first {
                items.remove(0);
            }
            self.replace_mission(items);
            out.push(self.mission_ack(from, MAV_MISSION_ACCEPTED));
        } else {
            out.push(self.request_next(who.0, who.1));
        }
    }

    fn home_placeholder(&self) -> Item {
        Item {
            command: MavCmd::MAV_CMD_NAV_WAYPOINT,
            frame: MavFrame::MAV_FRAME_GLOBAL,
            params: [0.0; 4],
            x: 0.0,
            y: 0.0,
            z: 0.0,
            autocontinue: true,
        }
    }

    /// A new mission replaces the old whole; AUTO starts it over.
    fn replace_mission(&mut self, items: Vec<Item>) {
        self.missions.items = items;
        self.missions.run = AutoRun::default();
        self.stats.missions += 1;
    }

    /// Retries an upload's unanswered request, or gives the upload up (called every step).
    pub(super) fn mission_tick(&mut self, now: SimTime, out: &mut Vec<Outgoing>) {
        let Some(u) = self.missions.upload.as_mut() else {
            return;
        };
        if now.saturating_since(u.asked_at) < REQUEST_RETRY {
            return;
        }
        u.asked_at = now;
        u.tries += 1;
        let (system, component) = u.from;
        if u.tries > REQUEST_TRIES {
            self.missions.upload = None;
            out.push(status_text(
                MavSeverity::MAV_SEVERITY_WARNING,
                "Mission upload timeout",
            ));
            return;
        }
        out.push(self.request_next(system, component));
    }

    /// Makes the item of wire sequence `seq` the current one; false if there is none.
    pub(super) fn set_mission_current(&mut self, seq: u16) -> bool {
        let n = self.missions.items.len() as u16;
        let Some(current) = self.stored_index(seq).filter(|&i| i <= n) else {
            return false;
        };
        self.missions.run = AutoRun {
            current,
            ..AutoRun::default()
        };
        true
    }

    /// MISSION_CURRENT in the personality's numbering.
    pub(super) fn mission_current(&self) -> Outgoing {
        autopilot(self.mission_current_msg())
    }

    pub(super) fn mission_current_msg(&self) -> MavMessage {
        // The dialect carries `seq` only (the extensions `total` and `mission_state` are
        // dropped by the `mavlink` crate).
        let total = self.missions.items.len() as u16;
        MavMessage::MISSION_CURRENT(MISSION_CURRENT_DATA {
            seq: self.wire_seq(self.missions.run.current.min(total.max(1))),
        })
    }

    /// Whether AUTO may be entered now, else the STATUSTEXT of the refusal.
    pub(super) fn auto_refusal(&self, view: &View<'_>) -> Option<&'static str> {
        let f = &view.drone.flight;
        let next_nav = self
            .missions
            .items
            .iter()
            .skip(usize::from(self.missions.run.current.max(1)) - 1)
            .find(|i| is_nav(i.command));
        if self.missions.items.is_empty() {
            Some("Mission: no commands")
        } else if self.armed
            && f.landed
            && next_nav.is_none_or(|i| i.command != MavCmd::MAV_CMD_NAV_TAKEOFF)
        {
            Some("Auto: Missing Takeoff Cmd")
        } else {
            None
        }
    }

    /// Whether AUTO is landing (a LAND item, or an RTL item in its landing phase).
    pub(super) fn auto_landing(&self) -> bool {
        self.mode == CopterMode::Auto
            && self
                .missions
                .items
                .get(usize::from(self.missions.run.current).wrapping_sub(1))
                .is_some_and(|i| match i.command {
                    MavCmd::MAV_CMD_NAV_LAND => self.missions.run.target.is_some(),
                    MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => self.rtl == RtlPhase::Land,
                    _ => false,
                })
    }

    /// A mission item's position, ENU: latitude and longitude (0, 0 = here), altitude by
    /// its frame.
    fn item_point(&self, item: &Item, view: &View<'_>) -> Vector3<f64> {
        let f = &view.drone.flight;
        let here = item.x == 0.0 && item.y == 0.0;
        let [e, n, _] = if here {
            [f.pos_enu_m.x, f.pos_enu_m.y, 0.0]
        } else {
            self.geo.to_enu(item.x, item.y, 0.0)
        };
        let z = self.altitude_in_frame(item.frame, f64::from(item.z), e, n, view);
        Vector3::new(e, n, z)
    }

    /// The command of a step in AUTO: the current item flown, the immediate ones done on the
    /// way; MISSION_CURRENT and MISSION_ITEM_REACHED on progress.
    pub(super) fn auto_command(
        &mut self,
        now: SimTime,
        view: &View<'_>,
        out: &mut Vec<Outgoing>,
    ) -> Command {
        let f = &view.drone.flight;
        let lim = view.limits;
        let speeds = self.speeds();
        // At most every item once per step: immediate items chain, a navigation item stops.
        for _ in 0..=self.missions.items.len() {
            if std::mem::take(&mut self.missions.run.announce) {
                out.push(self.mission_current());
            }
            let run = self.missions.run;
            // A complete mission holds at its end (its current item stays the last, and is
            // not flown again).
            let next = (!run.complete)
                .then(|| self.missions.items.get(usize::from(run.current) - 1))
                .flatten();
            let Some(&item) = next else {
                if !run.complete {
                    self.missions.run.complete = true;
                    self.missions.run.current = self.missions.items.len() as u16;
                    out.push(self.mission_current());
                    let done = match self.autopilot {
                        Autopilot::ArduPilot => "Mission complete",
                        Autopilot::Px4 => "Mission finished, loitering",
                    };
                    out.push(status_text(MavSeverity::MAV_SEVERITY_INFO, done));
                    // At the last waypoint, as ArduCopter's and PX4's loiter there.
                    let at = run.last_target.unwrap_or_else(|| nav::stopping_point(f));
                    self.hold = Some((at, f.yaw_rad));
                }
                let (p, yaw) = *self.hold.get_or_insert((nav::stopping_point(f), f.yaw_rad));
                return goto(view.drone, p, Some(yaw), speeds, lim);
            };
            use MavCmd::*;
            let reach_m = (f64::from(self.params.get("WPNAV_RADIUS")) / 100.0).max(0.5);
            match item.command {
                MAV_CMD_DO_GRIPPER => {
                    if item.params[1] == 0.0 && view.drone.has_seed && !self.down {
                        self.drop_requested = true;
                    }
                }
                MAV_CMD_DO_CHANGE_SPEED => {
                    self.change_speed(item.params[0], item.params[1]);
                }
                MAV_CMD_CONDITION_YAW => {
                    self.condition_yaw(item.params, f.yaw_rad);
                }
                MAV_CMD_CONDITION_DELAY => {} // No pending condition to delay here.
                MAV_CMD_NAV_TAKEOFF => {
                    let ground = f.pos_enu_m.z - view.drone.agl_m;
                    let target = match run.target {
                        Some(t) => t,
                        None => {
                            let z = self
                                .altitude_in_frame(
                                    item.frame,
                                    f64::from(item.z),
                                    f.pos_enu_m.x,
                                    f.pos_enu_m.y,
                                    view,
                                )
                                .clamp(ground + 1.0, ground + lim.ceiling_agl_m);
                            let t = Vector3::new(f.pos_enu_m.x, f.pos_enu_m.y, z);
                            self.missions.run.target = Some(t);
                            t
                        }
                    };
                    if (target.z - f.pos_enu_m.z).abs() >= TAKEOFF_DONE_M {
                        // The ground logic must not disarm a vehicle about to climb.
                        self.takeoff_z = Some(target.z);
                        return goto(view.drone, target, Some(f.yaw_rad), speeds, lim);
                    }
                    self.takeoff_z = None;
                    out.push(self.item_reached(run.current));
                }
                MAV_CMD_NAV_WAYPOINT | MAV_CMD_NAV_LOITER_TIME | MAV_CMD_NAV_LOITER_UNLIM => {
                    let target = match run.target {
                        Some(t) => t,
                        None => {
                            let t = self.item_point(&item, view);
                            self.missions.run.target = Some(t);
                            t
                        }
                    };
                    let c = goto(view.drone, target, self.yaw_target, speeds, lim);
                    let reached_at = match run.reached_at {
                        Some(t) => t,
                        None if (target - f.pos_enu_m).norm() <= reach_m => {
                            self.missions.run.reached_at = Some(now);
                            out.push(self.item_reached(run.current));
                            now
                        }
                        None => return c,
                    };
                    let hold_s = match item.command {
                        MAV_CMD_NAV_LOITER_UNLIM => f64::INFINITY,
                        _ => f64::from(item.params[0]).max(0.0),
                    };
                    if now.saturating_since(reached_at).as_secs_f64() < hold_s {
                        return c;
                    }
                }
                MAV_CMD_NAV_LAND => {
                    let target = match run.target {
                        Some(t) => t,
                        None => {
                            let mut t = self.item_point(&item, view);
                            t.z = f.pos_enu_m.z;
                            // Land where it is unless a place is given.
                            if item.x == 0.0 && item.y == 0.0 {
                                t = f.pos_enu_m;
                            }
                            self.missions.run.target = Some(t);
                            t
                        }
                    };
                    let h = (f.pos_enu_m.xy() - target.xy()).norm();
                    let over = Vector3::new(target.x, target.y, f.pos_enu_m.z);
                    if h > reach_m && run.reached_at.is_none() {
                        return goto(view.drone, over, self.yaw_target, speeds.horizontal(), lim);
                    }
                    if run.reached_at.is_none() {
                        self.missions.run.reached_at = Some(now);
                    }
                    if !f.landed || self.armed {
                        let mut c =
                            goto(view.drone, over, Some(f.yaw_rad), speeds.horizontal(), lim);
                        c.climb_m_s = -nav::land_speed_m_s(
                            view.drone,
                            f64::from(self.params.get("LAND_SPEED")) / 100.0,
                            speeds.down_m_s,
                        );
                        return c;
                    }
                    out.push(self.item_reached(run.current));
                }
                MAV_CMD_NAV_RETURN_TO_LAUNCH => {
                    if self.missions.run.target.is_none() {
                        self.missions.run.target = Some(self.home(view));
                        self.rtl = RtlPhase::Climb;
                    }
                    if !(f.landed && self.rtl == RtlPhase::Land) {
                        return self.rtl_command(view);
                    }
                    out.push(self.item_reached(run.current));
                }
                _ => {
                    out.push(status_text(
                        MavSeverity::MAV_SEVERITY_WARNING,
                        &format!("Skipping invalid cmd #{}", run.current),
                    ));
                }
            }
            // The item is done: on to the next.
            self.missions.run = AutoRun {
                current: run.current + 1,
                announce: true,
                last_target: self.missions.run.target.or(run.last_target),
                ..AutoRun::default()
            };
        }
        Command::default()
    }

    /// MISSION_ITEM_REACHED for the 1-based stored item `current`.
    pub(super) fn item_reached(&self, current: u16) -> Outgoing {
        autopilot(MavMessage::MISSION_ITEM_REACHED(
            MISSION_ITEM_REACHED_DATA {
                seq: self.wire_seq(current),
            },
        ))
    }
}
