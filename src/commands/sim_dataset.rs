//! `armada sim dataset`: auto-labelled renders of the pick-place stereo cameras for
//! training an object detector, in the YOLO pose layout (Ultralytics):
//!
//! ```text
//! DIR/dataset.yaml                      train/val folders, one class, one keypoint
//! DIR/images/{train,val}/SSSSSS_C.png   colour of camera C (0 left, 1 right) in scene S
//! DIR/depth/{train,val}/SSSSSS_C.png    z-depth, 16-bit, 1e-4 m units (0: no hit)
//! DIR/labels/{train,val}/SSSSSS_C.txt   `0 cx cy w h kx ky v` per object
//! DIR/preview.png                       the first scene's two images, labels drawn
//! ```
//!
//! Each scene is a fresh pick-place episode (its own seed, 1 to `--max-objects`
//! objects, the appearance of `--appearance`), advanced by 0 to `--max-expert-steps`
//! control steps of the scripted expert (acting on the true poses), so that the arm
//! and held or moved objects appear too.

use crate::cli::{CommonArgs, DatasetArgs};
use crate::png::{save_gray16, save_rgb};
use anyhow::{Context, bail};
use armada_actor::tasks::pick_place::PickPlaceEnv;
use armada_actor::tasks::pick_place::labels::{KeypointVisibility, ObjectLabel, labels, yolo_line};
use armada_core::Task;
use armada_core::config::ObjectSource;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;
use std::time::Instant;

pub fn run(common: &CommonArgs, args: &DatasetArgs) -> anyhow::Result<()> {
    if common.task == Some(Task::PushGrasp) {
        bail!("sim dataset renders the pick-place stereo cameras (drop --task push-grasp)");
    }
    if args.images == 0 {
        bail!("--images must be at least 1");
    }
    if !(1..=5).contains(&args.max_objects) {
        bail!("--max-objects must be in 1..=5 (the source tray holds five)");
    }
    if !(0.0..1.0).contains(&args.val_fraction) {
        bail!("--val-fraction must be in [0, 1)");
    }
    let cfg = common.load_config()?;
    let mut sim = cfg.sim.pick_place.clone();
    sim.appearance = args.appearance;
    // The expert acts on the true poses: perception is what the dataset is for.
    sim.object_source = ObjectSource::GroundTruth;
    let scenes = args.images.div_ceil(2);
    let val = ((scenes as f64 * args.val_fraction).round() as usize).min(scenes - 1);
    let out = &args.out;
    for kind in ["images", "depth", "labels"] {
        for split in ["train", "val"] {
            let d = out.join(kind).join(split);
            std::fs::create_dir_all(&d)
                .with_context(|| format!("cannot create {}", d.display()))?;
        }
    }
    std::fs::write(
        out.join("dataset.yaml"),
        "# armada sim dataset: pick-place stereo renders, YOLO pose labels\n\
         path: .\ntrain: images/train\nval: images/val\nkpt_shape: [1, 3]\nnames:\n  0: object\n",
    )
    .with_context(|| format!("cannot write {}", out.join("dataset.yaml").display()))?;
    // One environment per object count, each reset per scene.
    let mut envs: Vec<PickPlaceEnv> = (1..=args.max_objects)
        .map(|n| {
            let c = armada_core::config::PickPlaceSimConfig {
                num_objects: n,
                ..sim.clone()
            };
            PickPlaceEnv::new(&c, cfg.run.seed)
        })
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.run.seed ^ 0x0da7_a5e7);
    let started = Instant::now();
    let (mut written, mut objects) = (0usize, 0usize);
    let mut preview = vec![];
    eprintln!(
        "writing {} images ({scenes} scenes, {val} for validation) to {}",
        scenes * 2,
        out.display()
    );
    for scene in 0..scenes {
        if crate::smoke::expired() {
            eprintln!("stopping at the {} bound", crate::smoke::VAR);
            break;
        }
        let split = if scene >= scenes - val {
            "val"
        } else {
            "train"
        };
        let env = &mut envs[rng.random_range(0..args.max_objects)];
        env.reset(rng.random());
        for _ in 0..rng.random_range(0..=args.max_expert_steps) {
            let a = env.expert_action();
            if env.step(&a).done {
                break;
            }
        }
        for (c, cam) in env.stereo.cameras.iter().enumerate() {
            let frame = cam.render(&env.scene, sim.depth_noise_std as f32, &mut rng);
            let name = format!("{scene:06}_{c}");
            write_frame(out, split, &name, &frame)?;
            let ls = labels(&frame, cam, &env.scene);
            if scene == 0 {
                preview.push(drawn(&frame, &ls));
            }
            let lines: Vec<String> = ls
                .iter()
                .map(|l| yolo_line(l, frame.width, frame.height))
                .collect();
            objects += lines.len();
            let p = out.join("labels").join(split).join(format!("{name}.txt"));
            let text = if lines.is_empty() {
                String::new()
            } else {
                lines.join("\n") + "\n"
            };
            std::fs::write(&p, text).with_context(|| format!("cannot write {}", p.display()))?;
            written += 1;
        }
        if scene == 0 {
            save_preview(&out.join("preview.png"), &preview)?;
        }
        if (scene + 1) % (scenes / 10).max(1) == 0 || scene + 1 == scenes {
            eprintln!(
                "[{written}/{}] {objects} labelled objects  {:.1} images/s",
                scenes * 2,
                written as f64 / started.elapsed().as_secs_f64().max(1e-9)
            );
        }
    }
    println!(
        "wrote {written} images with {objects} labelled objects to {}",
        out.display()
    );
    Ok(())
}

/// The frame with each label's box (yellow) and top-face centre (red when visible,
/// blue when hidden) drawn on it.
fn drawn(frame: &armada_actor::sim::RgbdFrame, ls: &[ObjectLabel]) -> image::RgbImage {
    let mut img = image::RgbImage::from_fn(frame.width, frame.height, |u, v| {
        let i = ((v * frame.width + u) * 3) as usize;
        image::Rgb([frame.colour[i], frame.colour[i + 1], frame.colour[i + 2]])
    });
    let mut put = |u: i64, v: i64, c: [u8; 3]| {
        if (0..frame.width as i64).contains(&u) && (0..frame.height as i64).contains(&v) {
            img.put_pixel(u as u32, v as u32, image::Rgb(c));
        }
    };
    for l in ls {
        let [u0, v0, u1, v1] = l.bbox.map(|x| x as i64);
        for u in u0..u1 {
            put(u, v0, [255, 255, 0]);
            put(u, v1 - 1, [255, 255, 0]);
        }
        for v in v0..v1 {
            put(u0, v, [255, 255, 0]);
            put(u1 - 1, v, [255, 255, 0]);
        }
        let c = match l.visibility {
            KeypointVisibility::Visible => [255, 0, 0],
            _ => [0, 80, 255],
        };
        let (ku, kv) = (l.keypoint[0] as i64, l.keypoint[1] as i64);
        for d in -2..=2 {
            put(ku + d, kv, c);
            put(ku, kv + d, c);
        }
    }
    img
}

fn save_preview(path: &Path, images: &[image::RgbImage]) -> anyhow::Result<()> {
    let (w, h) = images.first().map_or((1, 1), |i| i.dimensions());
    let mut out = image::RgbImage::from_pixel(w * images.len() as u32 + 8, h, image::Rgb([255; 3]));
    for (k, img) in images.iter().enumerate() {
        image::imageops::replace(&mut out, img, (k as u32 * (w + 8)) as i64, 0);
    }
    out.save(path)
        .with_context(|| format!("cannot write {}", path.display()))
}

fn write_frame(
    out: &Path,
    split: &str,
    name: &str,
    frame: &armada_actor::sim::RgbdFrame,
) -> anyhow::Result<()> {
    save_rgb(
        &out.join("images").join(split),
        &format!("{name}.png"),
        frame.width,
        frame.height,
        &frame.colour,
    )?;
    let depth: Vec<u16> = frame
        .depth
        .iter()
        .map(|d| (d * 1e4).round().clamp(0.0, 65535.0) as u16)
        .collect();
    save_gray16(
        &out.join("depth").join(split),
        &format!("{name}.png"),
        frame.width,
        frame.height,
        &depth,
    )
}
