//! The one fleet stepper: the world plus one vehicle core per drone, stepped the same way by
//! every driver — the SITL server, the in-process evaluator, the training binding and the
//! tests. Pure: messages and actions in, messages and outcomes out; simulated time is the
//! world's own, and the lockstep rule ([`Lockstep`]) takes the wall time as a value.
//!
//! One decision step, as a driver calls it:
//! 1. [`Fleet::handle`] for every message a vehicle received (from its controller, a ground
//!    station);
//! 2. [`Fleet::step`]: every vehicle's control of the step (its mode, targets, failsafes),
//!    then the world step; the vehicles' events go to the driver's sink;
//! 3. [`Fleet::report`] per vehicle: the telemetry of the step's outcome.
//!
//! Training flies it too, with an agent core per vehicle (`reforest_train::stacks`): a
//! policy meets the autopilot in training as it does in SITL.

use std::time::Duration;

use mavlink::MavHeader;
use nalgebra::Vector3;
use reforest_bridge::dialect::{MavMessage, PARAM_REQUEST_READ_DATA};
use reforest_bridge::geo::GeoOrigin;
use reforest_bridge::{Autopilot, SimTime};

use crate::vehicle::{Outgoing, Vehicle, View};
use crate::world::env::{Control, DroneStep, Env, Tracks};

/// The world and its vehicles.
#[derive(Debug)]
pub struct Fleet {
    env: Env,
    vehicles: Vec<Vehicle>,
    /// Each drone's outcome of the last step (none before the first).
    outcomes: Vec<DroneStep>,
    controls: Vec<Control>,
    tracks: Option<Tracks>,
}

impl Fleet {
    /// `env` flown by `vehicles`, one per drone, in drone order.
    ///
    /// # Panics
    /// If there is not exactly one vehicle per drone.
    pub fn new(env: Env, vehicles: Vec<Vehicle>) -> Fleet {
        assert_eq!(
            vehicles.len(),
            env.drones().len(),
            "Fleet::new needs one vehicle per drone"
        );
        Fleet {
            outcomes: vec![DroneStep::default(); vehicles.len()],
            controls: Vec::with_capacity(vehicles.len()),
            env,
            vehicles,
            tracks: None,
        }
    }

    /// `env` with freshly powered-up vehicles (drone `i` is sysid `i + 1`), WGS84 positions
    /// from `geo`, SYSTEM_TIME counted from `unix_epoch_us`.
    pub fn powered_up(env: Env, geo: GeoOrigin, unix_epoch_us: u64) -> Fleet {
        Fleet::powered_up_as(Autopilot::ArduPilot, env, geo, unix_epoch_us)
    }

    /// [`Fleet::powered_up`] with vehicles that present themselves as `autopilot`.
    pub fn powered_up_as(
        autopilot: Autopilot,
        env: Env,
        geo: GeoOrigin,
        unix_epoch_us: u64,
    ) -> Fleet {
        let vehicles = (0..env.drones().len())
            .map(|i| Vehicle::new_as(autopilot, i, geo, unix_epoch_us))
            .collect();
        Fleet::new(env, vehicles)
    }

    /// Replaces every vehicle (a new flight: a fresh SITL run, a new training episode); the
    /// last step's outcomes are forgotten.
    ///
    /// # Panics
    /// If there is not exactly one vehicle per drone.
    pub fn replace_vehicles(&mut self, vehicles: Vec<Vehicle>) {
        assert_eq!(vehicles.len(), self.env.drones().len());
        self.vehicles = vehicles;
        self.outcomes
            .iter_mut()
            .for_each(|o| *o = DroneStep::default());
    }

    /// Replaces vehicle `i` (its drone respawned: a fresh vehicle powers up on the pad); its
    /// last step's outcome is kept, to be reported.
    pub fn replace_vehicle(&mut self, i: usize, vehicle: Vehicle) {
        self.vehicles[i] = vehicle;
    }

    /// The world.
    pub fn env(&self) -> &Env {
        &self.env
    }

    /// The world, to reset or restart it (the vehicles are the caller's to replace).
    pub fn env_mut(&mut self) -> &mut Env {
        &mut self.env
    }

    /// The vehicles, in drone order.
    pub fn vehicles(&self) -> &[Vehicle] {
        &self.vehicles
    }

    /// Simulated now.
    pub fn now(&self) -> SimTime {
        self.env.time()
    }

    /// Drone `i`'s memory slot, as its agent saved it over the radio (ENU, m).
    pub fn set_memory(&mut self, i: usize, location_enu_m: Vector3<f64>) {
        self.env.drone_mut(i).memory_enu_m = Some(location_enu_m);
    }

    /// Vehicle `i` refuses a command of an id the dialect lacks, if it is for it: the
    /// component that answers (autopilot or camera), `None` if it is not for it.
    pub fn refuse_unknown_command(
        &mut self,
        i: usize,
        u: &reforest_bridge::frame::UnknownCommand,
    ) -> Option<u8> {
        self.vehicles[i].refuse_unknown_command(u)
    }

    /// Vehicle `i`'s answer to a fence or rally list message, if it is for it (see
    /// [`Vehicle::other_mission_list`]); to be sent with the message's `mission_type`.
    pub fn other_mission_list(
        &mut self,
        i: usize,
        from: &MavHeader,
        msg: &MavMessage,
    ) -> Option<MavMessage> {
        if !self.vehicles[i].accepts(msg) {
            return None;
        }
        self.vehicles[i].other_mission_list(from, msg)
    }

    /// Whether vehicle `i`'s autopilot takes `msg` (addressed to its sysid or to all).
    pub fn accepts(&self, i: usize, msg: &MavMessage) -> bool {
        self.vehicles[i].accepts(msg)
    }

    /// Vehicle `i` handles `msg` from `from` now, if it is for it (false if not); replies go
    /// to `out`.
    pub fn handle(
        &mut self,
        i: usize,
        from: &MavHeader,
        msg: &MavMessage,
        out: &mut Vec<Outgoing>,
    ) -> bool {
        if !self.vehicles[i].accepts(msg) {
            return false;
        }
        let now = self.env.time();
        let view = view(&self.env, i);
        if self.takes_anothers_sysid(i, msg) {
            // Two vehicles answering one system id would split every link's routing: the
            // set is refused, answered with the unchanged value as ArduPilot answers a
            // refused set.
            let read = MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
                param_index: -1,
                target_system: self.vehicles[i].sysid(),
                target_component: 1,
                param_id: "SYSID_THISMAV".into(),
            });
            self.vehicles[i].handle(now, from, &read, &view, out);
            return true;
        }
        self.vehicles[i].handle(now, from, msg, &view, out);
        true
    }

    /// Whether `msg` is a PARAM_SET of vehicle `i`'s SYSID_THISMAV to another vehicle's id.
    fn takes_anothers_sysid(&self, i: usize, msg: &MavMessage) -> bool {
        let MavMessage::PARAM_SET(p) = msg else {
            return false;
        };
        if p.param_id.to_str().unwrap_or("").trim_end_matches('\0') != "SYSID_THISMAV" {
            return false;
        }
        let wanted = p.param_value.round();
        self.vehicles
            .iter()
            .enumerate()
            .any(|(k, v)| k != i && f32::from(v.sysid()) == wanted)
    }

    /// One decision step: every vehicle's control (its events go to
    /// `emit(i, sysid, now, out)`, which takes them out of `out`), then the world step.
    /// Returns each drone's outcome.
    pub fn step(
        &mut self,
        out: &mut Vec<Outgoing>,
        mut emit: impl FnMut(usize, u8, SimTime, &mut Vec<Outgoing>),
    ) -> &[DroneStep] {
        let now = self.env.time();
        self.controls.clear();
        for i in 0..self.vehicles.len() {
            let view = view(&self.env, i);
            self.controls
                .push(self.vehicles[i].control(now, &view, out));
            emit(i, self.vehicles[i].sysid(), now, out);
            out.clear();
        }
        let outcomes = self.env.step_controls(&self.controls).drones;
        self.outcomes.clone_from_slice(outcomes);
        self.after_step();
        &self.outcomes
    }

    fn after_step(&mut self) {
        if let Some(t) = &mut self.tracks {
            t.record(&self.env);
        }
    }

    /// Vehicle `i`'s telemetry and events of the last step's outcome (before the first step:
    /// the telemetry of the start).
    pub fn report(&mut self, i: usize, out: &mut Vec<Outgoing>) {
        let now = self.env.time();
        let view = view(&self.env, i);
        let frame = &self.env.frames()[i];
        self.vehicles[i].report(now, &view, &self.outcomes[i], frame, out);
    }

    /// Vehicle `i`'s frame clock again (HEARTBEAT and LOCAL_POSITION_NED as of now), for a
    /// lockstep server that re-sends the current frame.
    pub fn frame_messages(&self, i: usize, out: &mut Vec<Outgoing>) {
        let view = view(&self.env, i);
        self.vehicles[i].frame_messages(self.env.time(), &view, out);
    }

    /// Each vehicle's `time_boot_ms` of the last setpoint it received: its controller's
    /// lockstep answer.
    pub fn answers(&self) -> impl Iterator<Item = Option<u32>> + '_ {
        self.vehicles.iter().map(Vehicle::last_answer_ms)
    }

    /// Records every drone's track from now on, sampled every `every` steps.
    pub fn record_tracks(&mut self, every: u64) {
        let mut tracks = Tracks::new(self.env.drones().len(), every);
        tracks.record(&self.env);
        self.tracks = Some(tracks);
    }

    /// The tracks recorded since [`Fleet::record_tracks`]; recording stops.
    pub fn take_tracks(&mut self) -> Option<Tracks> {
        self.tracks.take()
    }
}

/// What vehicle `i` reads of the world: a borrow, no copy.
fn view(env: &Env, i: usize) -> View<'_> {
    View {
        drone: &env.drones()[i],
        world: env.world(),
        limits: env.limits(),
    }
}

/// The lockstep rule of [`reforest_bridge`]'s contract, as a plain state machine over
/// injected wall time: a driver polls it with each vehicle's latest answer and the time, and
/// it says whether to step now or how long to wait.
///
/// The world steps once every live controller has answered the latest step, or at the
/// step's deadline (`timeout` after the step began); a controller silent at a deadline is
/// no longer live, so later steps do not wait for it, until it answers again. Before the
/// first step every vehicle's controller is waited for, up to `startup`. While a controller
/// has not answered, the frame is to be re-sent to it every `resend_every`.
#[derive(Debug, Clone)]
pub struct Lockstep {
    timeout: Duration,
    startup: Duration,
    resend_every: Duration,
    live: Vec<bool>,
    /// The step being waited on: its frame (`time_boot_ms`) and its deadline.
    current: Option<(u32, Duration)>,
}

/// What a lockstep driver does next.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Step the world now.
    Step,
    /// Wait for input until `until` (wall time, as given to [`Lockstep::poll`]); if nothing
    /// arrives by then and `resend` is set, send the current frame again.
    Wait {
        /// Wake-up time.
        until: Duration,
        /// Whether to re-send the frame on waking.
        resend: bool,
    },
}

impl Lockstep {
    /// The rule for `vehicles` controllers, none of them live yet.
    pub fn new(
        vehicles: usize,
        timeout: Duration,
        startup: Duration,
        resend_every: Duration,
    ) -> Self {
        Lockstep {
            timeout,
            startup,
            resend_every,
            live: vec![false; vehicles],
            current: None,
        }
    }

    /// Which controllers are live (waited for).
    pub fn live(&self) -> &[bool] {
        &self.live
    }

    /// One look at step `frame_ms` at wall time `now`: `answers[i]` is vehicle `i`'s latest
    /// answer, `first` whether no step has been taken yet.
    pub fn poll(
        &mut self,
        frame_ms: u32,
        answers: &[Option<u32>],
        first: bool,
        now: Duration,
    ) -> Verdict {
        let deadline = match self.current {
            Some((f, d)) if f == frame_ms => d,
            _ => {
                let d = now + if first { self.startup } else { self.timeout };
                self.current = Some((frame_ms, d));
                d
            }
        };
        let answered = |i: usize| answers[i] == Some(frame_ms);
        for i in 0..self.live.len() {
            if answered(i) {
                self.live[i] = true;
            }
        }
        let waiting = (0..self.live.len()).any(|i| (self.live[i] || first) && !answered(i));
        let any_live = self.live.iter().any(|&l| l);
        if any_live && !waiting {
            self.current = None;
            return Verdict::Step;
        }
        if now >= deadline {
            for i in 0..self.live.len() {
                if !answered(i) {
                    self.live[i] = false;
                }
            }
            self.current = None;
            return Verdict::Step;
        }
        // Repeat the frame every so often to whoever has not answered: a controller still
        // starting, or one whose frame or answer a lossy link lost, answers this step then.
        Verdict::Wait {
            until: deadline.min(now + self.resend_every),
            resend: true,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: Duration = Duration::from_millis(1);

    /// Waiting until `until_ms`, re-sending the frame or not.
    fn wait(until_ms: u64, resend: bool) -> Verdict {
        Verdict::Wait {
            until: Duration::from_millis(until_ms),
            resend,
        }
    }

    fn rule(n: usize) -> Lockstep {
        Lockstep::new(n, 300 * MS, 1000 * MS, 100 * MS)
    }

    #[test]
    fn no_vehicle_takes_another_ones_system_id() {
        use crate::world::config::{ScenarioConfig, WorldConfig};
        let env = Env::new(ScenarioConfig::of(WorldConfig::new(2, 3, 4.0), 3)).expect("env");
        let mut fleet = Fleet::powered_up(env, GeoOrigin::default(), 0);
        let set = |value: f32| {
            MavMessage::PARAM_SET(reforest_bridge::dialect::PARAM_SET_DATA {
                param_value: value,
                target_system: 3,
                target_component: 1,
                param_id: "SYSID_THISMAV".into(),
                ..Default::default()
            })
        };
        let gcs = reforest_bridge::vocab::GROUND_STATION;
        let mut out = Vec::new();
        assert!(fleet.handle(2, &gcs, &set(1.0), &mut out));
        assert_eq!(fleet.vehicles()[2].sysid(), 3, "sysid 1 is vehicle 1's");
        let answered = out
            .iter()
            .any(|o| matches!(&o.msg, MavMessage::PARAM_VALUE(v) if v.param_value == 3.0));
        assert!(answered, "answered with the unchanged value: {out:?}");
        // A free id is taken.
        assert!(fleet.handle(2, &gcs, &set(7.0), &mut out));
        assert_eq!(fleet.vehicles()[2].sysid(), 7);
    }

    #[test]
    fn the_first_step_waits_for_every_controller_resending_the_frame() {
        let mut l = rule(2);
        // Nobody yet: wait, re-sending every 100 ms, up to the startup deadline.
        assert_eq!(
            l.poll(0, &[None, None], true, Duration::ZERO),
            wait(100, true)
        );
        // One answered: still waiting for the other, still re-sending (it may be starting).
        assert_eq!(l.poll(0, &[Some(0), None], true, 150 * MS), wait(250, true));
        assert_eq!(
            l.poll(0, &[Some(0), Some(0)], true, 400 * MS),
            Verdict::Step
        );
        assert_eq!(l.live(), [true, true]);
    }

    #[test]
    fn the_first_step_gives_up_on_a_controller_at_the_startup_deadline() {
        let mut l = rule(2);
        assert!(matches!(
            l.poll(0, &[Some(0), None], true, Duration::ZERO),
            Verdict::Wait { .. }
        ));
        assert!(matches!(
            l.poll(0, &[Some(0), None], true, 999 * MS),
            Verdict::Wait { .. }
        ));
        assert_eq!(l.poll(0, &[Some(0), None], true, 1000 * MS), Verdict::Step);
        assert_eq!(l.live(), [true, false], "the silent one is not waited for");
        // The next step goes as soon as the live one answers.
        assert_eq!(
            l.poll(100, &[Some(0), None], false, 1001 * MS),
            wait(1101, true)
        );
        assert_eq!(
            l.poll(100, &[Some(100), None], false, 1002 * MS),
            Verdict::Step
        );
    }

    #[test]
    fn without_controllers_the_world_steps_once_per_timeout_resending() {
        let mut l = rule(1);
        let first = l.poll(0, &[None], false, Duration::ZERO);
        assert_eq!(first, wait(100, true));
        assert_eq!(l.poll(0, &[None], false, 200 * MS), wait(300, true));
        assert_eq!(l.poll(0, &[None], false, 300 * MS), Verdict::Step);
        // The next step's deadline counts from when it is first polled.
        assert_eq!(l.poll(100, &[None], false, 310 * MS), wait(410, true));
        assert_eq!(l.poll(100, &[None], false, 610 * MS), Verdict::Step);
    }

    #[test]
    fn a_silent_controller_costs_one_timeout_then_rejoins_when_it_answers() {
        let mut l = rule(2);
        assert_eq!(
            l.poll(0, &[Some(0), Some(0)], true, Duration::ZERO),
            Verdict::Step
        );
        // Step 100: both answer at once, no wait at all.
        assert_eq!(
            l.poll(100, &[Some(100), Some(100)], false, 1 * MS),
            Verdict::Step
        );
        // Step 200: vehicle 1 is silent; the live one answered; wait for the deadline,
        // re-sending the frame (a lossy link may have lost it or the answer).
        assert_eq!(
            l.poll(200, &[Some(200), Some(100)], false, 2 * MS),
            wait(102, true)
        );
        assert_eq!(
            l.poll(200, &[Some(200), Some(100)], false, 302 * MS),
            Verdict::Step
        );
        assert_eq!(l.live(), [true, false]);
        // Step 300: no longer waited for.
        assert_eq!(
            l.poll(300, &[Some(300), Some(100)], false, 303 * MS),
            Verdict::Step
        );
        // Step 400: it answers again and is live again.
        assert_eq!(
            l.poll(400, &[Some(400), Some(400)], false, 304 * MS),
            Verdict::Step
        );
        assert_eq!(l.live(), [true, true]);
        // So step 500 waits for it.
        assert!(matches!(
            l.poll(500, &[Some(500), Some(400)], false, 305 * MS),
            Verdict::Wait { .. }
        ));
    }

    #[test]
    fn a_stale_answer_is_not_an_answer() {
        let mut l = rule(1);
        assert_eq!(l.poll(0, &[Some(0)], true, Duration::ZERO), Verdict::Step);
        // Frame 100 is waited for, and re-sent to its controller meanwhile.
        assert_eq!(
            l.poll(100, &[Some(0)], false, Duration::ZERO),
            wait(100, true)
        );
    }
}
