//! ε-greedy over pixel-wise Q maps (docs/reference.md §8): the primitive is chosen at random
//! with probability ε, otherwise push if max Q_push > max Q_grasp, else grasp; the pixel
//! and rotation are always the argmax of the chosen primitive's map — among the pixels
//! the action mask allows, when there is one (`sim.push-grasp.action_mask`). With
//! [`Exploration::Masked`] an explored action also draws its pixel and rotation,
//! uniformly among those the mask allows. When the mask is push-only (no grasp leaves
//! room for the fingers, [`ActionMask::push_only`]) every action is a push.

use armada_core::config::Exploration;
use armada_core::wire::Primitive;
use armada_nets::{ActionMask, QMaps};
use rand::Rng;

/// One decision.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Choice {
    pub primitive: Primitive,
    pub rotation: usize,
    pub row: usize,
    pub col: usize,
    /// Q of the chosen pixel (the reference's "predicted value").
    pub q: f32,
    /// The primitive was drawn at random.
    pub explored: bool,
}

impl Choice {
    /// A decision made without Q maps (`q` 0: unknown), counted as explored.
    pub fn without_q(primitive: Primitive, rotation: usize, row: usize, col: usize) -> Self {
        Self {
            primitive,
            rotation,
            row,
            col,
            q: 0.0,
            explored: true,
        }
    }

    /// The environment action of this decision.
    pub fn action(&self) -> crate::tasks::push_grasp::PgAction {
        crate::tasks::push_grasp::PgAction {
            primitive: self.primitive,
            rotation: self.rotation as u32,
            row: self.row,
            col: self.col,
        }
    }

    /// This decision as the wire action stored with its transition.
    pub fn wire_action(&self) -> armada_core::wire::Action {
        armada_core::wire::Action::PushGrasp {
            primitive: self.primitive,
            rotation: self.rotation as u8,
            row: self.row as u16,
            col: self.col as u16,
        }
    }
}

/// The decision rule; ε is the caller's (it follows the action count).
pub struct QGreedy;

impl QGreedy {
    /// An explored action of [`Exploration::Masked`] without Q maps, so that the actor
    /// need not run the network for it: the primitive at random, then the pixel and
    /// rotation uniformly among those the mask allows (`q` is 0: unknown). None when
    /// the mask allows no action of the drawn primitive.
    pub fn explore_in_mask(mask: &ActionMask, rng: &mut impl Rng) -> Option<Choice> {
        let primitive = if rng.random::<bool>() || mask.push_only() {
            Primitive::Push
        } else {
            Primitive::Grasp
        };
        let (rotation, row, col) = mask.sample(primitive == Primitive::Grasp, rng)?;
        Some(Choice::without_q(primitive, rotation, row, col))
    }

    /// The greedy action (ε = 0), or with probability ε an explored one.
    pub fn choose(
        maps: &QMaps,
        mask: Option<&ActionMask>,
        epsilon: f64,
        explore: Exploration,
        rng: &mut impl Rng,
    ) -> Choice {
        let explored = rng.random::<f64>() < epsilon;
        if !explored {
            let (grasp, (q, rotation, row, col)) = maps.best_action(mask);
            return Choice {
                primitive: if grasp {
                    Primitive::Grasp
                } else {
                    Primitive::Push
                },
                rotation,
                row,
                col,
                q,
                explored,
            };
        }
        let grasp = !(rng.random::<bool>() || mask.is_some_and(ActionMask::push_only));
        let primitive = if grasp {
            Primitive::Grasp
        } else {
            Primitive::Push
        };
        let drawn = match (explore, mask) {
            (Exploration::Masked, Some(m)) => m.sample(grasp, rng),
            _ => None,
        };
        let (q, rotation, row, col) = match drawn {
            Some((k, r, c)) => {
                let i = (k * maps.rows + r) * maps.cols + c;
                let q = if grasp { maps.grasp[i] } else { maps.push[i] };
                (q, k, r, c)
            }
            None => maps.best(grasp, mask),
        };
        Choice {
            primitive,
            rotation,
            row,
            col,
            q,
            explored,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn maps() -> QMaps {
        let (r, h, w) = (4, 3, 5);
        let mut push = vec![0.0; r * h * w];
        let mut grasp = vec![0.0; r * h * w];
        push[(2 * h + 1) * w + 3] = 0.9;
        grasp[(3 * h + 2) * w] = 0.4;
        QMaps {
            rotations: r,
            rows: h,
            cols: w,
            push,
            grasp,
        }
    }

    #[test]
    fn greedy_takes_the_better_primitive_at_its_argmax() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let c = QGreedy::choose(&maps(), None, 0.0, Exploration::Masked, &mut rng);
        assert_eq!(
            (c.primitive, c.rotation, c.row, c.col),
            (Primitive::Push, 2, 1, 3)
        );
        assert!(!c.explored);
    }

    /// Exploring draws the primitive, never the pixel: a random grasp still goes to the
    /// grasp map's argmax.
    #[test]
    fn exploring_picks_the_primitive_only() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let mut grasps = 0;
        for _ in 0..200 {
            let c = QGreedy::choose(&maps(), None, 1.0, Exploration::Primitive, &mut rng);
            assert!(c.explored);
            if c.primitive == Primitive::Grasp {
                grasps += 1;
                assert_eq!((c.rotation, c.row, c.col), (3, 2, 0));
            }
        }
        assert!((60..140).contains(&grasps), "{grasps}");
    }

    /// Masked exploration draws pixels inside the mask only, and all over it.
    #[test]
    fn masked_exploration_draws_inside_the_mask() {
        use armada_nets::ActionMaskParams;
        let (rows, cols, rotations) = (24, 24, 4);
        let mut depth = vec![0.0f32; rows * cols];
        for r in 8..14 {
            for c in 10..16 {
                depth[r * cols + c] = 0.03;
            }
        }
        let p = ActionMaskParams {
            grasp_min_height_m: 0.01,
            grasp_inset_cells: 0,
            push_radius_cells: 2,
            rotations,
            fingers: None,
            blocked: armada_core::config::BlockedGrasps::Objects,
            push_edge: None,
            push_contact: None,
            enclosing: true,
            part_grasps: None,
            faces: None,
        };
        let mask = ActionMask::new(&depth, rows, cols, &p);
        let maps = QMaps {
            rotations,
            rows,
            cols,
            push: vec![0.0; rotations * rows * cols],
            grasp: vec![0.0; rotations * rows * cols],
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut seen = std::collections::BTreeSet::new();
        for _ in 0..400 {
            let c = QGreedy::choose(&maps, Some(&mask), 1.0, Exploration::Masked, &mut rng);
            let grasp = c.primitive == Primitive::Grasp;
            assert!(mask.allows(grasp, c.rotation, c.row, c.col), "{c:?}");
            if grasp {
                seen.insert((c.row, c.col));
            }
        }
        assert!(seen.len() > 20, "{} distinct grasp cells", seen.len());
    }

    /// Packed blocks with no room for a finger: greedy and explored actions push, even
    /// where the grasp map is larger.
    #[test]
    fn a_push_only_mask_makes_every_action_a_push() {
        use armada_core::config::{BlockedGrasps, FingerCheck};
        use armada_nets::ActionMaskParams;
        let (rows, cols, rotations) = (12, 12, 4);
        let p = ActionMaskParams {
            grasp_min_height_m: 0.01,
            grasp_inset_cells: 0,
            push_radius_cells: 2,
            rotations,
            fingers: Some(FingerCheck {
                along_cells: [4.0, 6.0],
                half_width_cells: 1.5,
                depth_m: 0.04,
                min_tip_m: 0.005,
                clearance_m: 0.01,
                margin_cells: 0.0,
                palm: None,
                steep_contact: None,
            }),
            blocked: BlockedGrasps::Push,
            push_edge: None,
            push_contact: None,
            enclosing: true,
            part_grasps: None,
            faces: None,
        };
        let mask = ActionMask::new(&vec![0.03f32; rows * cols], rows, cols, &p);
        assert!(mask.push_only());
        let n = rotations * rows * cols;
        let maps = QMaps {
            rotations,
            rows,
            cols,
            push: vec![0.1; n],
            grasp: vec![0.9; n],
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for epsilon in [0.0, 1.0] {
            for _ in 0..50 {
                let c = QGreedy::choose(&maps, Some(&mask), epsilon, Exploration::Masked, &mut rng);
                assert_eq!(c.primitive, Primitive::Push, "ε {epsilon}");
            }
        }
        for _ in 0..50 {
            let c = QGreedy::explore_in_mask(&mask, &mut rng).expect("a push");
            assert_eq!(c.primitive, Primitive::Push);
        }
    }
}
