//! Stereo perception error against ground truth: `cargo run --release -p armada-actor
//! --example pp_perception -- SEEDS` places 5 objects per seed and prints the 3-D error
//! of the estimate nearest each object (median, mean, 95th percentile, max) and how
//! many objects both cameras matched.
use armada_actor::tasks::pick_place::{ObjectEstimate, PickPlaceEnv};
use armada_core::config::PickPlaceSimConfig;
use rand::SeedableRng;

fn main() {
    let seeds: u64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(10);
    let cfg = PickPlaceSimConfig {
        num_objects: 5,
        ..Default::default()
    };
    let mut env = PickPlaceEnv::new(&cfg, 0);
    env.render_image = false;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let (mut errs, mut objects, mut matched) = (vec![], 0, 0);
    for s in 0..seeds {
        env.reset(s);
        let f = env.stereo.perceive(&env.scene, &mut rng);
        matched += f.matches.len();
        for o in &env.scene.objects {
            objects += 1;
            let Some(t) = ObjectEstimate::ground_truth(&env.scene, o.id) else {
                continue;
            };
            if let Some(e) = f
                .estimates
                .iter()
                .map(|e| (e.centre - t.centre).norm())
                .min_by(f64::total_cmp)
            {
                errs.push(e);
            }
        }
    }
    errs.sort_by(f64::total_cmp);
    let n = errs.len();
    println!(
        "{objects} objects, {matched} matched; 3-D error median {:.2} mm, mean {:.2} mm, p95 {:.2} mm, max {:.2} mm",
        errs[n / 2] * 1e3,
        errs.iter().sum::<f64>() / n as f64 * 1e3,
        errs[(n * 95) / 100] * 1e3,
        errs[n - 1] * 1e3
    );
}
