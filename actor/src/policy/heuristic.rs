//! The reference's hand-made push and grasp heuristics (docs/reference.md §8, heuristic
//! bootstrap), computed on the depth heightmap alone. At each rotation θ, with
//! d = (cos θ, sin θ) in (column, row) = (x, y) coordinates:
//!
//! - grasp: the cell is more than `height_m` higher than both cells `reach` pixels
//!   away along ±d (the jaws close along d, docs/reference.md §4);
//! - push: the cell `reach` pixels ahead along d is more than `height_m` higher than
//!   the cell (a push from there runs into an object).
//!
//! The mask is blurred with a `blur × blur` box and the best (rotation, pixel) taken.

use super::q_greedy::Choice;
use armada_core::wire::Primitive;
use armada_nets::box_filter::box_sum;

/// docs/reference.md §8: 25 px (5 cm at 2 mm), 2 cm, a 25 × 25 box.
pub struct Heuristic {
    pub reach: usize,
    pub height_m: f32,
    pub blur: usize,
}

impl Default for Heuristic {
    fn default() -> Self {
        Self {
            reach: 25,
            height_m: 0.02,
            blur: 25,
        }
    }
}

impl Heuristic {
    /// The heuristic action for `primitive` on a depth heightmap (metres, rows × cols,
    /// non-finite = empty) with `rotations` rotations; None when no cell qualifies.
    pub fn choose(
        &self,
        primitive: Primitive,
        depth: &[f32],
        rows: usize,
        cols: usize,
        rotations: usize,
    ) -> Option<Choice> {
        let h = |r: i64, c: i64| -> f32 {
            if r < 0 || c < 0 || r >= rows as i64 || c >= cols as i64 {
                return 0.0;
            }
            let v = depth[r as usize * cols + c as usize];
            if v.is_finite() { v } else { 0.0 }
        };
        let mut best: Option<(f32, usize, usize, usize)> = None;
        for k in 0..rotations {
            let th = k as f64 * std::f64::consts::TAU / rotations as f64;
            let (dr, dc) = (
                (self.reach as f64 * th.sin()).round() as i64,
                (self.reach as f64 * th.cos()).round() as i64,
            );
            let mut mask = vec![0f32; rows * cols];
            for r in 0..rows as i64 {
                for c in 0..cols as i64 {
                    let here = h(r, c);
                    let ok = match primitive {
                        Primitive::Grasp => {
                            here - h(r + dr, c + dc) > self.height_m
                                && here - h(r - dr, c - dc) > self.height_m
                        }
                        Primitive::Push => h(r + dr, c + dc) - here > self.height_m,
                    };
                    if ok {
                        mask[r as usize * cols + c as usize] = 1.0;
                    }
                }
            }
            let score = box_sum(&mask, rows, cols, self.blur);
            for (i, &s) in score.iter().enumerate() {
                // Only cells that qualify themselves (the blur ranks them).
                if mask[i] > 0.0 && best.is_none_or(|b| s > b.0) {
                    best = Some((s, k, i / cols, i % cols));
                }
            }
        }
        best.map(|(s, rotation, row, col)| Choice {
            primitive,
            rotation,
            row,
            col,
            q: s / (self.blur * self.blur) as f32,
            explored: false,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 3 cm tall bar along the rows: grasps close across it (θ = 0 or π, jaws along
    /// the columns) at its middle; pushes start beside it and run into it.
    #[test]
    fn grasps_across_a_bar_and_pushes_into_it() {
        let (rows, cols) = (80, 80);
        let mut d = vec![0f32; rows * cols];
        for r in 20..60 {
            for c in 36..44 {
                d[r * cols + c] = 0.03;
            }
        }
        let g = Heuristic::default()
            .choose(Primitive::Grasp, &d, rows, cols, 16)
            .unwrap();
        assert!(g.rotation == 0 || g.rotation == 8, "{g:?}");
        assert!(
            (36..44).contains(&g.col) && (30..50).contains(&g.row),
            "{g:?}"
        );
        let p = Heuristic::default()
            .choose(Primitive::Push, &d, rows, cols, 16)
            .unwrap();
        let th = p.rotation as f64 * std::f64::consts::TAU / 16.0;
        let ahead = (
            (p.row as f64 + 25.0 * th.sin()).round() as usize,
            (p.col as f64 + 25.0 * th.cos()).round() as usize,
        );
        assert!(
            d[p.row * cols + p.col] == 0.0 && d[ahead.0 * cols + ahead.1] > 0.02,
            "{p:?}"
        );
        assert!(
            Heuristic::default()
                .choose(Primitive::Grasp, &vec![0.0; 100], 10, 10, 4)
                .is_none()
        );
    }
}
