//! `reforest render`: generate a world and write its pictures.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use reforest_sim::World;
use reforest_sim::render;

/// Arguments of `reforest render`.
#[derive(Debug, Args)]
pub struct RenderArgs {
    /// Scenario seed.
    #[arg(long, default_value_t = 23)]
    seed: u64,
    /// Terrain difficulty, 1 (gentle) to 10 (100 m relief in a valley).
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u8).range(1..=10))]
    difficulty: u8,
    /// Output folder (created if missing; existing pictures are replaced).
    #[arg(long, default_value = "out/render")]
    out: PathBuf,
    /// Picture size in pixels (square).
    #[arg(long, default_value_t = 800, value_parser = clap::value_parser!(u32).range(64..=4096))]
    px: u32,
    /// Drones in the sample swarm of network.png.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u32).range(1..=1000))]
    drones: u32,
    /// Write matrix.png (a difficulty x seed grid of terrains) instead of the five pictures.
    #[arg(long)]
    matrix: bool,
    /// Seeds of the matrix columns.
    #[arg(long, value_delimiter = ',', default_value = "23,25,26,27,28,31")]
    seeds: Vec<u64>,
    /// Difficulties of the matrix rows.
    #[arg(long, value_delimiter = ',', default_value = "1,2,3,4,5,6,7,8,9,10")]
    difficulties: Vec<u8>,
    /// Scenario TOML file (world resolution, radio range and neighbours); flags override seed and difficulty.
    #[arg(long)]
    config: Option<PathBuf>,
}

fn write(dir: &Path, name: &str, img: &render::Image) -> Result<PathBuf> {
    let path = dir.join(name);
    std::fs::write(&path, img.encode_png())
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

/// Runs `reforest render`.
pub fn run(args: &RenderArgs) -> Result<()> {
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating output folder {}", args.out.display()))?;
    let px = args.px as usize;
    if args.matrix {
        if let Some(d) = args.difficulties.iter().find(|d| !(1..=10).contains(*d)) {
            bail!("--difficulties: {d} is out of range: expected integers from 1 to 10");
        }
        if args.seeds.is_empty() || args.difficulties.is_empty() {
            bail!("--matrix needs at least one seed and one difficulty");
        }
        let thumb = (px / args.seeds.len().max(args.difficulties.len())).max(48);
        let t0 = Instant::now();
        let img = render::matrix(&args.seeds, &args.difficulties, thumb);
        let path = write(&args.out, "matrix.png", &img)?;
        say!(
            "wrote {} ({} difficulties x {} seeds, {:.1} s)",
            path.display(),
            args.difficulties.len(),
            args.seeds.len(),
            t0.elapsed().as_secs_f64()
        );
        return Ok(());
    }

    let mut scenario = crate::load_scenario(args.config.as_ref())?;
    scenario.world.seed = args.seed;
    scenario.world.difficulty = args.difficulty;
    scenario.validate()?;
    let t0 = Instant::now();
    let world = World::generate(&scenario.world);
    let gen_s = t0.elapsed().as_secs_f64();
    let st = world.station.pos_enu_m;
    say!(
        "world seed {} difficulty {}: generated in {:.2} s, relief {:.1} m, {} trees, station at ({:.0} E, {:.0} N, {:.1} m up)",
        world.seed,
        world.difficulty,
        gen_s,
        world.terrain.max_height_m(),
        world.trees.len(),
        st.x,
        st.y,
        st.z
    );
    let positions = render::sample_positions(&world, args.drones as usize, args.seed);
    let pictures: [(&str, render::Image); 5] = [
        ("terrain.png", render::terrain(&world, px)),
        ("forest.png", render::forest(&world, px)),
        ("reforestation.png", render::reforestation(&world, px)),
        ("heightmap.png", render::heightmap(&world, px)),
        (
            "network.png",
            render::network(
                &world,
                &positions,
                scenario.radio.range_m,
                scenario.radio.neighbours,
                px,
            ),
        ),
    ];
    for (name, img) in &pictures {
        say!("wrote {}", write(&args.out, name, img)?.display());
    }
    Ok(())
}
