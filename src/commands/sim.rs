//! `armada sim snapshot` (pictures of a scene) and `armada bench sim`.

use crate::cli::{CommonArgs, SimArgs, SimCommand, SnapshotArgs};
use crate::png::{save_gray16, save_rgb};
use anyhow::{Context, bail};
use armada_actor::sim::{Camera, Heightmap};
use armada_actor::tasks::push_grasp::{PgAction, PushGraspEnv, Scenario};
use armada_core::Task;
use armada_core::config::PushGraspSimConfig;
use armada_core::wire::Primitive;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

pub fn run(common: &CommonArgs, args: &SimArgs) -> anyhow::Result<()> {
    match &args.command {
        SimCommand::Snapshot(a) => snapshot(common, a),
        SimCommand::Dataset(a) => crate::commands::sim_dataset::run(common, a),
    }
}

fn snapshot(common: &CommonArgs, args: &SnapshotArgs) -> anyhow::Result<()> {
    let cfg = common.load_config()?;
    let task = common.task.unwrap_or(Task::PushGrasp);
    if task == Task::PickPlace {
        if args.scenario.is_some() || args.novel || args.training {
            bail!("--scenario, --novel and --training are push-grasp options");
        }
        return crate::commands::sim_pick_place::snapshot(
            &cfg.sim.pick_place,
            cfg.run.seed,
            &args.out,
        );
    }
    let sim = &cfg.sim.push_grasp;
    let scenario = match &args.scenario {
        Some(p) => Scenario::load(p, sim)?,
        None if args.training => Scenario::training(sim, sim.num_objects),
        None => Scenario::Random {
            count: sim.num_objects,
            novel: args.novel,
        },
    };
    let seed = cfg.run.seed;
    let scene = scenario.build(sim, seed);
    let cam = Camera::from_config(sim);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
    let frame = cam.render(&scene, sim.depth_noise_std as f32, &mut rng);
    let hm = Heightmap::from_camera(&frame, &cam, sim);
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let out = &args.out;
    save_rgb(
        out,
        "camera_colour.png",
        frame.width,
        frame.height,
        &frame.colour,
    )?;
    // Raw depth as the reference stores it: 16-bit PNG in units of 1e-4 m.
    let depth16: Vec<u16> = frame
        .depth
        .iter()
        .map(|d| (d * 1e4).round().clamp(0.0, 65535.0) as u16)
        .collect();
    save_gray16(out, "camera_depth.png", frame.width, frame.height, &depth16)?;
    save_rgb(
        out,
        "heightmap_colour.png",
        hm.cols as u32,
        hm.rows as u32,
        &hm.colour,
    )?;
    // Heightmap depth as the reference: 16-bit PNG in units of 1e-5 m.
    let h16: Vec<u16> = hm
        .valid_heights()
        .iter()
        .map(|h| (h * 1e5).round().clamp(0.0, 65535.0) as u16)
        .collect();
    save_gray16(
        out,
        "heightmap_depth.png",
        hm.cols as u32,
        hm.rows as u32,
        &h16,
    )?;
    // For people: heights 0–15 cm as 0–255, empty cells dark red.
    let mut vis = Vec::with_capacity(hm.rows * hm.cols * 3);
    for h in &hm.height {
        if h.is_nan() {
            vis.extend_from_slice(&[60, 0, 0]);
        } else {
            let g = (h / 0.15 * 255.0).clamp(0.0, 255.0) as u8;
            vis.extend_from_slice(&[g, g, g]);
        }
    }
    save_rgb(
        out,
        "heightmap_depth_view.png",
        hm.cols as u32,
        hm.rows as u32,
        &vis,
    )?;
    println!(
        "{} blocks ({} left the workspace while settling); wrote camera_colour.png, camera_depth.png, heightmap_colour.png, heightmap_depth.png, heightmap_depth_view.png to {}",
        scene.objects.len(),
        scene.left.len(),
        out.display()
    );
    Ok(())
}

/// `armada bench sim`: camera render and heightmap times on a 10-block scene (or, with
/// `--task pick-place`, the pick-place steps/s).
pub fn bench(
    common: &CommonArgs,
    scale: f64,
    emit: &dyn Fn(&str, f64, &str),
) -> anyhow::Result<()> {
    let cfg = common.load_config()?;
    if common.task == Some(Task::PickPlace) {
        return crate::commands::sim_pick_place::bench(
            &cfg.sim.pick_place,
            cfg.run.seed,
            scale,
            emit,
        );
    }
    let sim = &cfg.sim.push_grasp;
    let t0 = Instant::now();
    let scene = Scenario::Random {
        count: sim.num_objects,
        novel: false,
    }
    .build(sim, cfg.run.seed);
    emit("pg_scene_reset_ms", t0.elapsed().as_secs_f64() * 1e3, "ms");
    let cam = Camera::from_config(sim);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let reps = ((20.0 * scale).round() as usize).max(1);
    let mut frame = cam.render(&scene, 0.0, &mut rng);
    let t0 = Instant::now();
    for _ in 0..reps {
        frame = cam.render(&scene, 0.0, &mut rng);
    }
    emit(
        "pg_camera_render_ms",
        t0.elapsed().as_secs_f64() * 1e3 / reps as f64,
        "ms",
    );
    let t0 = Instant::now();
    let mut cells = 0;
    for _ in 0..reps {
        cells += Heightmap::from_camera(&frame, &cam, sim).cells_above(0.02);
    }
    std::hint::black_box(cells);
    emit(
        "pg_heightmap_ms",
        t0.elapsed().as_secs_f64() * 1e3 / reps as f64,
        "ms",
    );
    // The action mask of that heightmap with the configured checks (the actor computes
    // one per action, the learner one per sampled next state).
    if let Some(p) = sim.action_mask_params() {
        let h = Heightmap::from_camera(&frame, &cam, sim);
        let t0 = Instant::now();
        let mut allowed = 0;
        for _ in 0..reps {
            allowed += armada_nets::ActionMask::new(&h.height, h.rows, h.cols, &p).grasp_cells();
        }
        std::hint::black_box(allowed);
        emit(
            "pg_action_mask_ms",
            t0.elapsed().as_secs_f64() * 1e3 / reps as f64,
            "ms",
        );
    }

    // Whole actions (motion, settling, render, heightmap, change detection) on a
    // 10-block scene, aimed at the highest cells, on one core: the renderer's rayon
    // work runs on a one-thread pool (the figure is per core).
    let one_core = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .map_err(|e| anyhow::anyhow!("one-thread pool: {e}"))?;
    let (push_s, grasp_s, pushes, grasps, total, actions) =
        one_core.install(|| whole_actions(sim, cfg.run.seed, scale))?;
    emit("pg_push_ms", push_s * 1e3 / pushes.max(1) as f64, "ms");
    emit("pg_grasp_ms", grasp_s * 1e3 / grasps.max(1) as f64, "ms");
    emit("pg_actions_per_s", actions as f64 / total, "actions/s");
    Ok(())
}

/// `20 × scale` alternating pushes and grasps at the highest cell of a 10-block scene
/// (reset when the scene asks): (push seconds, grasp seconds, pushes, grasps, total
/// seconds, actions).
fn whole_actions(
    sim: &PushGraspSimConfig,
    seed: u64,
    scale: f64,
) -> anyhow::Result<(f64, f64, u32, u32, f64, usize)> {
    let mut env = PushGraspEnv::new(
        sim,
        Scenario::Random {
            count: sim.num_objects,
            novel: false,
        },
        seed,
    )?;
    let actions = ((20.0 * scale).round() as usize).max(2);
    let (mut push_s, mut grasp_s, mut pushes, mut grasps) = (0.0, 0.0, 0, 0);
    let t_all = Instant::now();
    for i in 0..actions {
        let (row, col) = env.observe().highest_cell();
        let primitive = if i % 2 == 0 {
            Primitive::Push
        } else {
            Primitive::Grasp
        };
        let a = PgAction {
            primitive,
            rotation: (i % sim.num_rotations as usize) as u32,
            row,
            col,
        };
        let t0 = Instant::now();
        let out = env.step(&a)?;
        let dt = t0.elapsed().as_secs_f64();
        match primitive {
            Primitive::Push => {
                push_s += dt;
                pushes += 1;
            }
            Primitive::Grasp => {
                grasp_s += dt;
                grasps += 1;
            }
        }
        if out.needs_reset {
            env.reset(seed + i as u64 + 1)?;
        }
    }
    Ok((
        push_s,
        grasp_s,
        pushes,
        grasps,
        t_all.elapsed().as_secs_f64(),
        actions,
    ))
}
