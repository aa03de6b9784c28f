//! A memory of the actions that changed nothing since the scene last changed, for greedy
//! test runs (`armada eval --avoid-repeats CELLS`).
//!
//! The simulation is deterministic: a greedy policy that sees the same heightmap after a
//! failed action takes the same action again, and fails again, until docs/reference.md §11's
//! ten-failure limit ends the run (most of one checkpoint's failed test runs; README,
//! "Results so far").
//! This memory takes every action that changed nothing, and its neighbours within a few
//! cells (and, for a grasp, the same jaw line turned by half a turn), out of the Q maps
//! until an action changes the scene. It departs from the reference's test protocol, so
//! it is off by default.

use crate::policy::Choice;
use armada_core::wire::Primitive;
use armada_nets::QMaps;

/// The failed actions since the last change.
pub struct FailedActions {
    radius: usize,
    failed: Vec<Choice>,
}

impl FailedActions {
    /// A memory that also excludes the cells within `radius` (Chebyshev) of a failure.
    pub fn new(radius: usize) -> Self {
        Self {
            radius,
            failed: vec![],
        }
    }

    /// Records an executed action: a change clears the memory, no change adds to it.
    pub fn record(&mut self, choice: &Choice, changed: bool) {
        if changed {
            self.failed.clear();
        } else {
            self.failed.push(*choice);
        }
    }

    /// Forgets every failed action (a new run).
    pub fn clear(&mut self) {
        self.failed.clear();
    }

    /// No failed action since the last change.
    pub fn is_empty(&self) -> bool {
        self.failed.is_empty()
    }

    /// Sets the Q values of the remembered actions and their neighbours to −∞.
    pub fn suppress(&self, maps: &mut QMaps) {
        let (rows, cols, n) = (maps.rows, maps.cols, maps.rows * maps.cols);
        for c in &self.failed {
            let grasp = c.primitive == Primitive::Grasp;
            let map = if grasp {
                &mut maps.grasp
            } else {
                &mut maps.push
            };
            let mut turns = vec![c.rotation % maps.rotations];
            if grasp && maps.rotations.is_multiple_of(2) {
                // A parallel-jaw grasp and the same grasp turned by 180°.
                turns.push((c.rotation + maps.rotations / 2) % maps.rotations);
            }
            let (r0, r1) = (
                c.row.saturating_sub(self.radius),
                (c.row + self.radius + 1).min(rows),
            );
            let (c0, c1) = (
                c.col.saturating_sub(self.radius),
                (c.col + self.radius + 1).min(cols),
            );
            for k in turns {
                for r in r0..r1 {
                    for col in c0..c1 {
                        if let Some(v) = map.get_mut(k * n + r * cols + col) {
                            *v = f32::NEG_INFINITY;
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn choice(primitive: Primitive, rotation: usize, row: usize, col: usize) -> Choice {
        Choice {
            primitive,
            rotation,
            row,
            col,
            q: 0.0,
            explored: false,
        }
    }

    #[test]
    fn a_failed_action_is_not_chosen_again_until_the_scene_changes() {
        let (r, h, w) = (4, 6, 7);
        let mut grasp = vec![0.0f32; r * h * w];
        grasp[(h + 3) * w + 3] = 1.0; // rotation 1, (3, 3): the best grasp
        grasp[(3 * h + 3) * w + 4] = 0.9; // rotation 3 = 1 + 2, a neighbour
        grasp[(2 * h) * w + 6] = 0.5; // rotation 2, far away
        let maps = QMaps {
            rotations: r,
            rows: h,
            cols: w,
            push: vec![-1.0; r * h * w],
            grasp,
        };
        let mut memory = FailedActions::new(1);
        let best = |m: &QMaps| m.best(true, None);
        assert_eq!(best(&maps), (1.0, 1, 3, 3));
        memory.record(&choice(Primitive::Grasp, 1, 3, 3), false);
        let mut m = maps.clone();
        memory.suppress(&mut m);
        // The failed grasp, its half-turn twin next to it and its neighbours are out.
        assert_eq!(best(&m), (0.5, 2, 0, 6));
        assert_eq!(m.push, maps.push, "pushes are untouched");
        memory.record(&choice(Primitive::Grasp, 2, 0, 6), true);
        assert!(memory.is_empty());
        let mut m = maps.clone();
        memory.suppress(&mut m);
        assert_eq!(best(&m), (1.0, 1, 3, 3));
    }
}
