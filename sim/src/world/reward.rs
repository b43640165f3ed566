//! The paper's reward terms as pure functions (DESIGN.md section 3).
//!
//! | term | when | amount |
//! |---|---|---|
//! | battery | every step | minus that step's drain (0.001 with a seed, 0.0005 without) |
//! | drop | seed released | `f(d) * (20 + 10 * min(s / 600 m, 1))`: proximity part + distance bonus |
//! | return | after a planting, per step | progress toward the station (the straight line to its pad, [`return_distance_m`]); exactly +20 in all on arrival |
//!
//! One deliberate refinement where DESIGN.md and the paper are silent: the return term is
//! armed only by a drop with `f(d) > 0` (a real planting). Otherwise dropping the seed on the
//! station pad would be serviced at once and earn +20 every couple of steps, and the policy
//! would learn that instead of reforesting.
//!
//! A second, for the same reason: a drop within [`NO_PLANTING_NEAR_STATION_M`] (25 m) of the
//! station is no planting (`f = 0`). In the paper's world it changes nothing: the station is
//! at least 100 m from every tree, so within 25 m of it every point is at least 75 m from a
//! tree, where `f` is 0 already. It keeps the first refinement closed in a training
//! curriculum's nearer worlds, where the forest may come within 75 m of the pad: there a
//! drone serviced on the pad could otherwise drop its new seed where it stands, be serviced
//! again and earn the drop and the +20 every few steps.

use nalgebra::Vector3;

/// Value is 1 at this distance from the nearest tree, metres (closer is too crowded: 0).
pub const VALUE_NEAR_M: f64 = 2.5;
/// Value falls linearly to 0 at this distance, metres (farther is too exposed: 0).
pub const VALUE_FAR_M: f64 = 75.0;
/// Drop reward at value 1, before the distance bonus.
pub const DROP_BASE_REWARD: f64 = 20.0;
/// Distance bonus at value 1 for a drop at least [`BONUS_FULL_DISTANCE_M`] from the station.
pub const DROP_DISTANCE_BONUS: f64 = 10.0;
/// Drop distance from the station that earns the full bonus, metres.
pub const BONUS_FULL_DISTANCE_M: f64 = 600.0;
/// Total return reward of one task, paid in increments on the way back.
pub const RETURN_REWARD_TOTAL: f64 = 20.0;

/// Reforestation value `f(d)` of a point whose nearest tree is `d` metres away.
pub fn reforestation_value(tree_distance_m: f64) -> f64 {
    if (VALUE_NEAR_M..=VALUE_FAR_M).contains(&tree_distance_m) {
        1.0 - (tree_distance_m - VALUE_NEAR_M) / (VALUE_FAR_M - VALUE_NEAR_M)
    } else {
        0.0
    }
}

/// How far from the nearest tree the planting potential reaches, metres: beyond it the
/// potential is 0, and it rises linearly to 1 at [`VALUE_NEAR_M`]. Wider than
/// [`VALUE_FAR_M`], so a drone carrying its seed from the station (at least 100 m from any
/// tree in the paper's world) already feels which way the forest lies.
pub const PLANTING_POTENTIAL_REACH_M: f64 = 200.0;

/// The planting potential `phi(s)` for training's potential-based shaping (Ng, Harada and
/// Russell, 1999): a drone `tree_distance_m` from the nearest tree is worth
/// `1 - (d - 2.5) / (200 - 2.5)`, clamped to 0..1. A trainer adds
/// `k * (gamma * phi(s') - phi(s))` to a step's reward (`phi` of a terminal state is 0), which
/// leaves the optimal policy of the paper's reward unchanged: over any episode the shaping
/// telescopes to `-k * phi(s0)`. Flying toward the forest earns it and flying home gives it
/// back. It does not depend on the seed, so releasing one costs nothing: a drop is judged by
/// what the paper pays for it alone. (A potential held only while carrying a seed was tried
/// first: it charged every drop the potential it gave up, and a policy from scratch, whose
/// first drops are near the pad where they pay nothing, learned never to drop.) Evaluation
/// never sees it.
pub fn planting_potential(tree_distance_m: f64) -> f64 {
    if tree_distance_m.is_nan() {
        return 0.0;
    }
    let reach = PLANTING_POTENTIAL_REACH_M - VALUE_NEAR_M;
    (1.0 - (tree_distance_m - VALUE_NEAR_M).max(0.0) / reach).clamp(0.0, 1.0)
}

/// How far from the station the homing potential reaches, metres: it is 1 on the station
/// and falls linearly to 0 here.
pub const HOMING_POTENTIAL_REACH_M: f64 = 300.0;

/// The homing potential of a drone without a seed `station_distance_m` from the station
/// (horizontally): `1 - s / 300`, clamped to 0..1, for training's potential-based shaping
/// beside [`planting_potential`]. Held only while the drone carries no seed, so a drop gains
/// it and the service that loads the next seed gives it back: over a whole cycle it
/// telescopes, and in between it points a seedless drone home, where the next seed is.
/// Evaluation never sees it. Tried once (`train.py --homing 1`, 2026-12-22,
/// `train/runs/README.md`) and harmful: with truncated training episodes the gain at a drop
/// next to the pad is never given back, and the policy learned to drop at once and hover.
pub fn homing_potential(station_distance_m: f64) -> f64 {
    if station_distance_m.is_nan() {
        return 0.0;
    }
    (1.0 - station_distance_m / HOMING_POTENTIAL_REACH_M).clamp(0.0, 1.0)
}

/// The homeward potential of a drone without a seed `station_distance_m` (horizontal) from
/// the station: 0 on the station, falling to -1 at [`HOMING_POTENTIAL_REACH_M`] and beyond;
/// 0 for a drone with a seed (the caller's rule). Unlike [`homing_potential`] it is never
/// above a seeded drone's 0, so releasing a seed can only lower it (by the distance from home)
/// and nothing gains by a drop near the pad; flying home gives the charge back.
pub fn homeward_potential(station_distance_m: f64) -> f64 {
    homing_potential(station_distance_m) - 1.0
}

/// How far the pad potential reaches from the station horizontally, metres: 1 within the
/// service radius, falling linearly to 0 here.
pub const PAD_POTENTIAL_REACH_M: f64 = 30.0;
/// How high the pad potential reaches above the ground, metres: 1 at the service ceiling,
/// falling linearly to 0 here (the autopilot's take-off height).
pub const PAD_POTENTIAL_CEILING_M: f64 = 20.0;

/// The pad potential of a drone `station_distance_m` (horizontal) from the station and
/// `agl_m` above the ground, for training's potential-based shaping: 1 in the station's
/// service zone (within `service_radius_m`, at most `service_max_agl_m` up), falling
/// linearly to 0 at [`PAD_POTENTIAL_REACH_M`] out or [`PAD_POTENTIAL_CEILING_M`] up. It
/// pays the descent onto the pad, which the return reward (horizontal progress) does not.
/// It does not depend on the seed, so neither a drop nor the service that loads the next
/// seed changes it (the homing and homeward potentials, held only without a seed, taught
/// the policy to drop at once); a seeded drone gives it back as it climbs away. Evaluation
/// never sees it.
pub fn pad_potential(
    station_distance_m: f64,
    agl_m: f64,
    service_radius_m: f64,
    service_max_agl_m: f64,
) -> f64 {
    // 1 up to `full`, 0 from `zero` on, linear between.
    let ramp = |x: f64, full: f64, zero: f64| ((zero - x) / (zero - full)).clamp(0.0, 1.0);
    if station_distance_m.is_nan() || agl_m.is_nan() {
        return 0.0;
    }
    ramp(station_distance_m, service_radius_m, PAD_POTENTIAL_REACH_M)
        * ramp(agl_m, service_max_agl_m, PAD_POTENTIAL_CEILING_M)
}

/// A drop closer than this to the station (horizontally) plants nothing, metres: the paper's
/// clearance between the station and the forest less the reach of `f`, so that in the
/// paper's world the rule changes no reward.
pub const NO_PLANTING_NEAR_STATION_M: f64 = crate::world::STATION_TREE_CLEARANCE_M - VALUE_FAR_M;

/// The two parts of a drop's reward.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DropReward {
    /// `20 * f(d)`.
    pub proximity: f64,
    /// `10 * f(d) * min(s / 600, 1)`: the paper's "distance reward".
    pub distance_bonus: f64,
}

impl DropReward {
    /// Proximity plus bonus.
    pub fn total(&self) -> f64 {
        self.proximity + self.distance_bonus
    }
}

/// Reward for dropping a seed `tree_distance_m` from the nearest tree and
/// `station_distance_m` (horizontal) from the station: nothing within
/// [`NO_PLANTING_NEAR_STATION_M`] of the station.
pub fn drop_reward(tree_distance_m: f64, station_distance_m: f64) -> DropReward {
    let f = if station_distance_m < NO_PLANTING_NEAR_STATION_M {
        0.0
    } else {
        reforestation_value(tree_distance_m)
    };
    let far = (station_distance_m / BONUS_FULL_DISTANCE_M).clamp(0.0, 1.0);
    DropReward {
        proximity: DROP_BASE_REWARD * f,
        distance_bonus: DROP_DISTANCE_BONUS * f * far,
    }
}

/// The distance the return term measures, metres: the straight line from the drone to the
/// centre of the station's pad on the ground (the paper's "getting closer to the drone
/// station"). The descent onto the pad is progress as much as the flight home, so a drone
/// hovering high over the pad has neither arrived nor been paid as if it had: only the last
/// increment is left for the service itself. (A horizontal distance paid all but the last
/// few metres of a return to a drone that never came down; policies trained on it learnt to
/// hover at the 120 m ceiling until flat.)
pub fn return_distance_m(drone_enu_m: Vector3<f64>, station_enu_m: Vector3<f64>) -> f64 {
    (drone_enu_m - station_enu_m).norm()
}

/// Pays the return term: armed by a planting, it pays the progress toward the station as
/// increments of one telescoping sum, and the remainder on arrival, so the total is +20
/// whatever the distance and however the drone wanders.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ReturnTracker {
    /// [`return_distance_m`] at the drop; `None` when not armed.
    start_m: Option<f64>,
    /// Closest [`return_distance_m`] reached since the drop.
    best_m: f64,
    /// Reward paid so far for this return.
    paid: f64,
}

impl ReturnTracker {
    /// Arms the tracker at a planting `distance_m` ([`return_distance_m`]) from the station.
    pub fn arm(&mut self, distance_m: f64) {
        *self = ReturnTracker {
            start_m: Some(distance_m.max(1e-6)),
            best_m: distance_m,
            paid: 0.0,
        };
    }

    /// True while a return is being paid.
    pub fn is_armed(&self) -> bool {
        self.start_m.is_some()
    }

    /// Progress reward of one step at `distance_m` ([`return_distance_m`]); zero unless
    /// closer than ever.
    pub fn progress(&mut self, distance_m: f64) -> f64 {
        let Some(start) = self.start_m else {
            return 0.0;
        };
        if distance_m >= self.best_m {
            return 0.0;
        }
        self.best_m = distance_m;
        let target = RETURN_REWARD_TOTAL * (1.0 - self.best_m / start).clamp(0.0, 1.0);
        let inc = (target - self.paid).max(0.0);
        self.paid += inc;
        inc
    }

    /// The rest of the +20 on arrival at the station; disarms.
    pub fn arrive(&mut self) -> f64 {
        if self.start_m.take().is_none() {
            return 0.0;
        }
        RETURN_REWARD_TOTAL - self.paid
    }

    /// Forgets an unfinished return (the drone ran out of energy or crashed).
    pub fn disarm(&mut self) {
        self.start_m = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn value_table() {
        // (distance m, f(d))
        let table = [
            (0.0, 0.0),
            (2.4999, 0.0),
            (2.5, 1.0),
            (10.0, 1.0 - 7.5 / 72.5),
            (38.75, 0.5),
            (75.0, 0.0),
            (75.01, 0.0),
            (f64::INFINITY, 0.0),
            (f64::NAN, 0.0),
        ];
        for (d, want) in table {
            assert!(
                (reforestation_value(d) - want).abs() < 1e-12,
                "f({d}) = {}",
                reforestation_value(d)
            );
        }
    }

    #[test]
    fn planting_potential_table() {
        // (tree distance m, phi)
        let table = [
            (0.0, 1.0),
            (2.5, 1.0),
            (100.0, 1.0 - 97.5 / 197.5),
            (200.0, 0.0),
            (500.0, 0.0),
            (f64::INFINITY, 0.0),
            (f64::NAN, 0.0),
        ];
        for (d, want) in table {
            let got = planting_potential(d);
            assert!((got - want).abs() < 1e-12, "phi({d}) = {got}, want {want}");
        }
        // Closer is never worth less: the potential points at the forest.
        let mut last = 0.0;
        for d in (0..=250).rev() {
            let phi = planting_potential(f64::from(d));
            assert!(phi >= last, "phi falls toward the forest at {d} m");
            last = phi;
        }
    }

    #[test]
    fn pad_potential_table() {
        // (horizontal distance m, height above ground m, phi), the paper's service zone
        let table = [
            (0.0, 0.0, 1.0),
            (10.0, 3.0, 1.0),
            (20.0, 0.0, 0.5),
            (0.0, 11.5, 0.5),
            (20.0, 11.5, 0.25),
            (30.0, 0.0, 0.0),
            (0.0, 20.0, 0.0),
            (500.0, 50.0, 0.0),
            (f64::NAN, 0.0, 0.0),
            (0.0, f64::NAN, 0.0),
        ];
        for (d, agl, want) in table {
            let got = pad_potential(d, agl, 10.0, 3.0);
            assert!(
                (got - want).abs() < 1e-12,
                "phi({d}, {agl}) = {got}, want {want}"
            );
        }
        // A higher service ceiling is still 1 up to it.
        assert_eq!(pad_potential(0.0, 10.0, 10.0, 10.0), 1.0);
        // Lower and nearer is never worth less: it points down onto the pad.
        for d in 0..40 {
            for h in 0..25 {
                let (x, z) = (f64::from(d), f64::from(h));
                let here = pad_potential(x, z, 10.0, 3.0);
                assert!(
                    pad_potential(x, z + 1.0, 10.0, 3.0) <= here,
                    "at {d} m, {h} m up"
                );
                assert!(
                    pad_potential(x + 1.0, z, 10.0, 3.0) <= here,
                    "at {d} m, {h} m up"
                );
            }
        }
    }

    #[test]
    fn drop_rewards_match_the_design() {
        // 2.5 m from a tree, 600 m from the station: the best drop, 20 + 10.
        let r = drop_reward(2.5, 600.0);
        assert_eq!(
            (r.proximity, r.distance_bonus, r.total()),
            (20.0, 10.0, 30.0)
        );
        // Farther than 600 m earns no more bonus.
        assert_eq!(drop_reward(2.5, 900.0).total(), 30.0);
        // 10 m from a tree, 600 m out: 30 * (1 - 7.5 / 72.5) = 26.897 (the paper rounds to 26.8).
        assert!((drop_reward(10.0, 600.0).total() - 26.896_551_724_137_93).abs() < 1e-9);
        // 10 m from a tree, 300 m out: half the bonus.
        let r = drop_reward(10.0, 300.0);
        assert!((r.distance_bonus - 5.0 * (1.0 - 7.5 / 72.5)).abs() < 1e-12);
        // Out of band: nothing, however far out.
        assert_eq!(drop_reward(1.0, 600.0).total(), 0.0);
        assert_eq!(drop_reward(80.0, 600.0).total(), 0.0);
        // Near the station: a small bonus, and nothing at all on the station's own ground.
        assert!((drop_reward(2.5, 30.0).total() - 20.5).abs() < 1e-12);
        assert_eq!(drop_reward(2.5, 25.0).total(), 20.0 + 10.0 * 25.0 / 600.0);
        assert_eq!(drop_reward(2.5, 24.99).total(), 0.0);
        assert_eq!(drop_reward(2.5, 0.0).total(), 0.0);
        // In the paper's world the rule is idle: 25 m from a station 100 m clear of every
        // tree is at least 75 m from one, where f is 0 already.
        assert_eq!(NO_PLANTING_NEAR_STATION_M, 25.0);
        assert_eq!(
            reforestation_value(
                crate::world::STATION_TREE_CLEARANCE_M - NO_PLANTING_NEAR_STATION_M
            ),
            0.0
        );
    }

    #[test]
    fn return_term_sums_to_exactly_twenty() {
        for start in [15.0, 120.0, 599.0, 1500.0] {
            let mut t = ReturnTracker::default();
            t.arm(start);
            let mut sum = 0.0;
            // Wander: away, back, stall, then home in uneven steps.
            let mut d = start;
            for step in 0..400 {
                d = match step % 7 {
                    0 => d + 3.0,
                    3 => d,
                    _ => (d - start / 97.0).max(8.0),
                };
                let r = t.progress(d);
                assert!(r >= 0.0);
                sum += r;
            }
            sum += t.arrive();
            assert!(
                (sum - RETURN_REWARD_TOTAL).abs() < 1e-9,
                "start {start}: {sum}"
            );
            assert!(!t.is_armed());
            assert_eq!(t.arrive(), 0.0, "paid once");
        }
    }

    #[test]
    fn unarmed_or_disarmed_tracker_pays_nothing() {
        let mut t = ReturnTracker::default();
        assert_eq!(t.progress(10.0), 0.0);
        assert_eq!(t.arrive(), 0.0);
        t.arm(100.0);
        assert!(t.progress(50.0) > 0.0);
        t.disarm();
        assert_eq!(t.progress(10.0), 0.0);
        assert_eq!(t.arrive(), 0.0);
    }
}
