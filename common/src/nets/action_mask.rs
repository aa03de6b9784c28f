//! Which heightmap pixels a push-grasp action may target: a prior on the action space
//! that the reference does not use (REFERENCE §8 takes the argmax over every pixel).
//!
//! - a **grasp** pixel lies on an object: its height is above `grasp_min_height_m`;
//! - a **push** pixel lies within `push_radius_cells` (Chebyshev distance) of such a
//!   pixel, so a 10 cm push from it can reach an object.
//!
//! Without the mask a network trained from scratch spends most of its early grasps on
//! the empty table, where the label is always 0 and nothing is learned about objects.
//! The same mask is used for acting (the actor's argmax) and for the target's
//! max Q(s′) (the learner), so the bootstrap never reads Q values of pixels the policy
//! cannot choose. A primitive with no valid pixel falls back to the whole map.

use super::QMaps;

/// Mask parameters in heightmap units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActionMaskParams {
    /// A grasp pixel is higher than this above the table (metres).
    pub grasp_min_height_m: f32,
    /// A push pixel is at most this many cells from a grasp pixel.
    pub push_radius_cells: usize,
}

/// Valid pixels of each primitive, `rows × cols`, the same for every rotation.
#[derive(Debug, Clone, PartialEq)]
pub struct ActionMask {
    rows: usize,
    cols: usize,
    grasp: Vec<bool>,
    push: Vec<bool>,
    any_grasp: bool,
    any_push: bool,
}

/// Sum of `values` over the `k × k` window centred on each cell (an integral image; the
/// window is clipped at the borders).
pub fn box_sum(values: &[f32], rows: usize, cols: usize, k: usize) -> Vec<f32> {
    let mut ii = vec![0f64; (rows + 1) * (cols + 1)];
    for r in 0..rows {
        let mut acc = 0f64;
        for c in 0..cols {
            acc += values[r * cols + c] as f64;
            ii[(r + 1) * (cols + 1) + c + 1] = ii[r * (cols + 1) + c + 1] + acc;
        }
    }
    let h = k / 2;
    let mut out = vec![0f32; rows * cols];
    for r in 0..rows {
        let (r0, r1) = (r.saturating_sub(h), (r + h + 1).min(rows));
        for c in 0..cols {
            let (c0, c1) = (c.saturating_sub(h), (c + h + 1).min(cols));
            let s = ii[r1 * (cols + 1) + c1] - ii[r0 * (cols + 1) + c1] - ii[r1 * (cols + 1) + c0]
                + ii[r0 * (cols + 1) + c0];
            out[r * cols + c] = s as f32;
        }
    }
    out
}

impl ActionMask {
    /// The mask of a depth heightmap (metres, `rows × cols`; non-finite = empty).
    pub fn new(depth: &[f32], rows: usize, cols: usize, p: &ActionMaskParams) -> Self {
        assert_eq!(depth.len(), rows * cols, "depth heightmap size");
        let grasp: Vec<bool> = depth
            .iter()
            .map(|&v| v.is_finite() && v > p.grasp_min_height_m)
            .collect();
        let occupied: Vec<f32> = grasp.iter().map(|&g| g as u8 as f32).collect();
        let near = box_sum(&occupied, rows, cols, 2 * p.push_radius_cells + 1);
        let push: Vec<bool> = near.iter().map(|&n| n > 0.5).collect();
        Self {
            rows,
            cols,
            any_grasp: grasp.iter().any(|&g| g),
            any_push: push.iter().any(|&g| g),
            grasp,
            push,
        }
    }

    /// Is (row, col) a valid pixel for the primitive (true = grasp)? Always true for a
    /// primitive without any valid pixel.
    pub fn allows(&self, grasp: bool, row: usize, col: usize) -> bool {
        let (valid, any) = self.of(grasp);
        !any || valid[row * self.cols + col]
    }

    fn of(&self, grasp: bool) -> (&[bool], bool) {
        if grasp {
            (&self.grasp, self.any_grasp)
        } else {
            (&self.push, self.any_push)
        }
    }

    /// Valid grasp pixels (for pictures and tests).
    pub fn grasp_cells(&self) -> usize {
        self.grasp.iter().filter(|&&g| g).count()
    }

    /// Valid push pixels (for pictures and tests).
    pub fn push_cells(&self) -> usize {
        self.push.iter().filter(|&&g| g).count()
    }
}

impl QMaps {
    /// (value, rotation, row, col) of the largest entry of one primitive's map (true =
    /// grasp) among the pixels `mask` allows (all pixels without a mask).
    pub fn best(&self, grasp: bool, mask: Option<&ActionMask>) -> (f32, usize, usize, usize) {
        let map = if grasp { &self.grasp } else { &self.push };
        let n = self.rows * self.cols;
        let valid = match mask.map(|m| m.of(grasp)) {
            Some((v, true)) if v.len() == n => Some(v),
            _ => None,
        };
        let Some(valid) = valid else {
            return Self::argmax(map, self.rows, self.cols);
        };
        let (mut bi, mut bv) = (0, f32::NEG_INFINITY);
        for (i, &v) in map.iter().enumerate() {
            if valid[i % n] && v > bv {
                (bi, bv) = (i, v);
            }
        }
        (bv, bi / n, (bi / self.cols) % self.rows, bi % self.cols)
    }

    /// max over both primitives of the allowed Q values: the max Q(s′) of the target.
    pub fn best_value(&self, mask: Option<&ActionMask>) -> f32 {
        self.best(false, mask).0.max(self.best(true, mask).0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: ActionMaskParams = ActionMaskParams {
        grasp_min_height_m: 0.01,
        push_radius_cells: 2,
    };

    /// A 2 × 2 block at rows 4–5, cols 6–7 of a 10 × 12 map.
    fn block() -> Vec<f32> {
        let mut d = vec![0f32; 10 * 12];
        for r in 4..6 {
            for c in 6..8 {
                d[r * 12 + c] = 0.03;
            }
        }
        d[0] = f32::NAN;
        d
    }

    #[test]
    fn grasps_on_objects_pushes_near_them() {
        let m = ActionMask::new(&block(), 10, 12, &P);
        assert_eq!(m.grasp_cells(), 4);
        // The block dilated by 2 cells each way: 6 × 6.
        assert_eq!(m.push_cells(), 36);
        assert!(m.allows(true, 4, 6) && !m.allows(true, 3, 6));
        assert!(m.allows(false, 2, 4) && m.allows(false, 7, 9));
        assert!(!m.allows(false, 1, 6) && !m.allows(false, 4, 10));
    }

    #[test]
    fn an_empty_map_allows_everything() {
        let m = ActionMask::new(&vec![0.0; 10 * 12], 10, 12, &P);
        assert!(m.allows(true, 0, 0) && m.allows(false, 9, 11));
    }

    #[test]
    fn box_sum_counts_the_clipped_window() {
        let s = box_sum(&[1.0; 9], 3, 3, 3);
        assert_eq!(s, vec![4.0, 6.0, 4.0, 6.0, 9.0, 6.0, 4.0, 6.0, 4.0]);
    }

    /// The masked argmax skips a larger Q on the empty table, at every rotation.
    #[test]
    fn best_honours_the_mask() {
        let (r, h, w) = (2, 10, 12);
        let mut grasp = vec![0.0; r * h * w];
        grasp[(h + 1) * w + 1] = 5.0; // rotation 1, empty table
        grasp[(h + 5) * w + 7] = 1.0; // rotation 1, on the block
        let maps = QMaps {
            rotations: r,
            rows: h,
            cols: w,
            push: vec![0.0; r * h * w],
            grasp,
        };
        let m = ActionMask::new(&block(), h, w, &P);
        assert_eq!(maps.best(true, None), (5.0, 1, 1, 1));
        assert_eq!(maps.best(true, Some(&m)), (1.0, 1, 5, 7));
        assert_eq!(maps.best_value(Some(&m)), 1.0);
        assert_eq!(maps.best_value(None), 5.0);
    }
}
