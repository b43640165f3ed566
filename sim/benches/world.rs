//! Hot paths of the world core: generation, one camera frame, one swarm step, nearest tree.

use std::hint::black_box;
use std::sync::Arc;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;
use reforest_sim::World;
use reforest_sim::world::camera::{CAMERA_PX, Frame};
use reforest_sim::world::config::{ScenarioConfig, WorldConfig};
use reforest_sim::world::env::{Action, Env};

fn world_generation(c: &mut Criterion) {
    let mut g = c.benchmark_group("world");
    g.sample_size(10);
    g.bench_function("generate_1m_grid", |b| {
        b.iter(|| World::generate(black_box(&WorldConfig::new(7, 5, 1.0))))
    });
    g.finish();
}

fn hot_paths(c: &mut Criterion) {
    let world = Arc::new(World::generate(&WorldConfig::new(7, 5, 1.0)));
    let mut frame: Frame = [0.0; CAMERA_PX * CAMERA_PX];
    let pos = Vector3::new(120.0, -80.0, 40.0);
    let ground = world.terrain.height_at(pos.x, pos.y);
    c.bench_function("camera_frame_16x16", |b| {
        b.iter(|| {
            world
                .texture
                .render(black_box(&pos), black_box(0.7), ground, &mut frame)
        })
    });
    c.bench_function("nearest_tree_query", |b| {
        let mut k = 0u32;
        b.iter(|| {
            k = k.wrapping_add(1);
            let x = f64::from(k % 1000) * 1.1 - 550.0;
            world
                .trees
                .nearest_within_m(black_box(x), black_box(-x * 0.7), 75.0)
        })
    });
    for camera in [true, false] {
        let mut cfg = ScenarioConfig::default();
        cfg.drones.camera = camera;
        cfg.episode.steps = 100_000_000;
        let mut env = Env::with_world(cfg, world.clone()).expect("valid default config");
        let actions: Vec<Action> = (0..10)
            .map(|i| Action {
                forward: 0.8,
                yaw: 0.1 * (i as f32 - 4.5),
                climb: 0.2,
                ..Action::default()
            })
            .collect();
        let name = if camera {
            "env_step_10_drones_camera"
        } else {
            "env_step_10_drones_no_camera"
        };
        c.bench_function(name, |b| {
            b.iter(|| black_box(env.step(black_box(&actions)).step))
        });
    }
}

criterion_group!(benches, world_generation, hot_paths);
criterion_main!(benches);
