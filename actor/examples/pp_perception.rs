use armada_actor::tasks::pick_place::{ObjectEstimate, PickPlaceEnv};
use armada_common::config::PickPlaceSimConfig;
fn main() {
    let cfg = PickPlaceSimConfig {
        num_objects: 5,
        ..Default::default()
    };
    let mut env = PickPlaceEnv::new(&cfg, 0);
    env.render_image = false;
    let mut rng = rand::rng();
    let mut errs = vec![];
    for s in 0..10 {
        env.reset(s);
        let f = env.stereo.perceive(&env.scene, &mut rng);
        println!(
            "seed {s}: det {} {} matches {}",
            f.detections[0].len(),
            f.detections[1].len(),
            f.matches.len()
        );
        for o in &env.scene.objects {
            let t = ObjectEstimate::ground_truth(&env.scene, o.id).unwrap();
            let best = f.estimates.iter().min_by(|a, b| {
                (a.centre - t.centre)
                    .norm()
                    .total_cmp(&(b.centre - t.centre).norm())
            });
            if let Some(e) = best {
                let err = (e.centre - t.centre).norm();
                errs.push(err);
                println!(
                    "  {:?} err {:.4} dz {:.4} yaw t {:.2} e {:.2}",
                    o.shape,
                    err,
                    e.centre.z - t.centre.z,
                    t.jaw_yaw,
                    e.jaw_yaw
                );
            }
        }
    }
    errs.sort_by(f64::total_cmp);
    println!(
        "n {} median {:.4} mean {:.4} max {:.4}",
        errs.len(),
        errs[errs.len() / 2],
        errs.iter().sum::<f64>() / errs.len() as f64,
        errs.last().unwrap()
    );
}
