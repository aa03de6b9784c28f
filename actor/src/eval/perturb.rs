//! The per-run perturbation of preset arrangements (`eval.push-grasp`): one rigid
//! motion of the whole arrangement, then a small shift and turn of every object, all
//! drawn from the run's seed. Random clutter is already drawn anew for every run and is
//! left as it is.

use crate::tasks::push_grasp::Scenario;
use armada_core::config::{PushGraspEvalConfig, PushGraspSimConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Object centres stay this far inside the workspace, metres.
const EDGE_MARGIN_M: f64 = 0.01;

/// A standard normal draw cut at ±2 (Box–Muller).
fn normal_cut(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random_range(f64::EPSILON..1.0);
    let u2: f64 = rng.random();
    ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()).clamp(-2.0, 2.0)
}

/// The scenario of one test run: `scenario` itself for random clutter or when `cfg`
/// does not perturb, else the arrangement moved as `cfg` says, seeded by `seed`.
pub fn perturbed(
    scenario: &Scenario,
    cfg: &PushGraspEvalConfig,
    sim: &PushGraspSimConfig,
    seed: u64,
) -> Scenario {
    let Scenario::Fixed { name, objects } = scenario else {
        return scenario.clone();
    };
    if !cfg.perturb || objects.is_empty() {
        return scenario.clone();
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x9e27_b0b5);
    let n = objects.len() as f64;
    let cx = objects.iter().map(|o| o.position[0]).sum::<f64>() / n;
    let cy = objects.iter().map(|o| o.position[1]).sum::<f64>() / n;
    let turn = cfg.arrangement_turn_std_deg.to_radians() * normal_cut(&mut rng);
    let shift = [
        cfg.arrangement_shift_std_m * normal_cut(&mut rng),
        cfg.arrangement_shift_std_m * normal_cut(&mut rng),
    ];
    let (sin, cos) = turn.sin_cos();
    let inside = |v: f64, lim: [f64; 2]| v.clamp(lim[0] + EDGE_MARGIN_M, lim[1] - EDGE_MARGIN_M);
    let objects = objects
        .iter()
        .map(|o| {
            let (dx, dy) = (o.position[0] - cx, o.position[1] - cy);
            let x =
                cx + cos * dx - sin * dy + shift[0] + cfg.object_shift_std_m * normal_cut(&mut rng);
            let y =
                cy + sin * dx + cos * dy + shift[1] + cfg.object_shift_std_m * normal_cut(&mut rng);
            let own = cfg.object_turn_std_deg.to_radians() * normal_cut(&mut rng);
            let mut o = o.clone();
            o.position[0] = inside(x, sim.workspace_x);
            o.position[1] = inside(y, sim.workspace_y);
            o.world_turn += turn + own;
            o
        })
        .collect();
    Scenario::Fixed {
        name: name.clone(),
        objects,
    }
}

/// The simulation settings of a test run: depth noise on when perturbing.
pub fn test_sim(
    sim: &PushGraspSimConfig,
    cfg: &PushGraspEvalConfig,
    scenario: &Scenario,
) -> PushGraspSimConfig {
    let mut sim = sim.clone();
    if cfg.perturb && matches!(scenario, Scenario::Fixed { .. }) {
        sim.depth_noise_std = cfg.depth_noise_std_m;
    }
    sim
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::shapes::BlockShape;
    use crate::tasks::push_grasp::PlacedObject;

    fn two() -> Scenario {
        let o = |x: f64, y: f64| PlacedObject {
            shape: BlockShape::Cube,
            colour: [200, 0, 0],
            position: [x, y, 0.0],
            euler: [0.0; 3],
            world_turn: 0.0,
            lower_to_table: true,
        };
        Scenario::Fixed {
            name: "two".into(),
            objects: vec![o(-0.52, 0.0), o(-0.48, 0.02)],
        }
    }

    fn positions(s: &Scenario) -> Vec<[f64; 3]> {
        let Scenario::Fixed { objects, .. } = s else {
            panic!("fixed")
        };
        objects.iter().map(|o| o.position).collect()
    }

    #[test]
    fn runs_differ_the_same_seed_repeats_and_moves_stay_small() {
        let (cfg, sim) = (
            PushGraspEvalConfig::default(),
            PushGraspSimConfig::default(),
        );
        let a = perturbed(&two(), &cfg, &sim, 1);
        assert_eq!(a, perturbed(&two(), &cfg, &sim, 1));
        assert_ne!(positions(&a), positions(&perturbed(&two(), &cfg, &sim, 2)));
        // Per axis ≤ 2σ of the arrangement's and of the object's shift (√2 · (10 + 2)
        // mm diagonally), and the turn of ≤ 2σ = 6° about the centre 22.4 mm away
        // (2.3 mm): at most 19.3 mm.
        for seed in 0..200 {
            let p = perturbed(&two(), &cfg, &sim, seed);
            for (moved, orig) in positions(&p).iter().zip(positions(&two())) {
                let d = ((moved[0] - orig[0]).powi(2) + (moved[1] - orig[1]).powi(2)).sqrt();
                assert!(d < 0.0193, "seed {seed}: moved {d} m");
                assert_eq!(moved[2], orig[2]);
            }
        }
    }

    #[test]
    fn off_and_random_clutter_are_left_alone() {
        let sim = PushGraspSimConfig::default();
        let off = PushGraspEvalConfig {
            perturb: false,
            ..Default::default()
        };
        assert_eq!(perturbed(&two(), &off, &sim, 3), two());
        assert_eq!(test_sim(&sim, &off, &two()).depth_noise_std, 0.0);
        let random = Scenario::Random {
            count: 10,
            novel: false,
        };
        let on = PushGraspEvalConfig::default();
        assert_eq!(perturbed(&random, &on, &sim, 3), random);
        assert_eq!(test_sim(&sim, &on, &random).depth_noise_std, 0.0);
        assert_eq!(test_sim(&sim, &on, &two()).depth_noise_std, 0.001);
    }

    #[test]
    fn objects_stay_inside_the_workspace() {
        let sim = PushGraspSimConfig::default();
        let cfg = PushGraspEvalConfig {
            arrangement_shift_std_m: 0.05,
            ..Default::default()
        };
        let edge = Scenario::Fixed {
            name: "edge".into(),
            objects: vec![PlacedObject {
                shape: BlockShape::Cube,
                colour: [0, 0, 200],
                position: [sim.workspace_x[1] - 0.011, 0.0, 0.0],
                euler: [0.0; 3],
                world_turn: 0.0,
                lower_to_table: true,
            }],
        };
        for seed in 0..50 {
            let p = positions(&perturbed(&edge, &cfg, &sim, seed))[0];
            assert!(p[0] <= sim.workspace_x[1] - EDGE_MARGIN_M + 1e-12);
            assert!(p[1] >= sim.workspace_y[0] + EDGE_MARGIN_M - 1e-12);
        }
    }
}
