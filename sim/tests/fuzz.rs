//! Property-based fuzzing of the vehicle's message handler (proptest): hostile frames of every
//! kind (random bytes, truncated frames, real message ids with random payloads and correct
//! checksums, NaN setpoints, random commands, PARAM_SETs of any value) decoded and handed to
//! a three-vehicle fleet between steps. Whatever arrives: no panic, every parameter inside
//! its documented range, system ids unique, every drone's state finite.

use proptest::prelude::*;
use reforest_bridge::frame::{self, DecodeStats, hostile};
use reforest_sim::fleet::Fleet;
use reforest_sim::world::config::{ScenarioConfig, WorldConfig};
use reforest_sim::world::env::Env;

fn fleet() -> Fleet {
    let mut cfg = ScenarioConfig::of(WorldConfig::new(2, 3, 4.0), 3);
    cfg.episode.respawn = false;
    Fleet::powered_up(Env::new(cfg).expect("env"), Default::default(), 0)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn hostile_frames_never_break_a_vehicle(seed in any::<u64>(), frames in 50usize..400) {
        let mut fleet = fleet();
        let mut state = seed | 1;
        let (mut out, mut events) = (Vec::new(), Vec::new());
        let mut bytes = Vec::new();
        for k in 0..frames {
            bytes.clear();
            let target = (hostile::next(&mut state) % 4) as u8; // 0: every vehicle
            hostile::mixed_frame(&mut state, target, &mut bytes);
            let mut msgs = Vec::new();
            frame::decode_datagram(&bytes, &mut DecodeStats::default(), |h, m| msgs.push((h, m)));
            for (h, m) in &msgs {
                for i in 0..fleet.vehicles().len() {
                    if fleet.accepts(i, m) {
                        out.clear();
                        fleet.handle(i, h, m, &mut out);
                    }
                }
            }
            if k % 10 == 0 {
                fleet.step(&mut events, |_, _, _, e| e.clear());
            }
        }
        for v in fleet.vehicles() {
            for p in v.params().all() {
                prop_assert!(
                    p.value.is_finite() && p.value >= p.min && p.value <= p.max,
                    "{} = {} outside {}..={}", p.name, p.value, p.min, p.max
                );
            }
        }
        let mut ids: Vec<u8> = fleet.vehicles().iter().map(|v| v.sysid()).collect();
        ids.sort_unstable();
        ids.dedup();
        prop_assert_eq!(ids.len(), 3, "system ids unique");
        for d in fleet.env().drones() {
            prop_assert!(d.flight.pos_enu_m.iter().all(|x| x.is_finite()));
            prop_assert!(d.flight.vel_enu_m_s.iter().all(|x| x.is_finite()));
        }
    }
}
