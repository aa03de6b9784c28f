//! Label-preserving transforms of a push-grasp transition, for data augmentation in the
//! learner (DrQ/RAD-style; not in REFERENCE): the scene mirrored across the workspace's
//! x axis (heightmap rows reversed) and shifted by a few cells, with the executed action
//! mapped along, should have the same outcome.
//!
//! - **Mirror.** Rows index y and rotation k means θ = k·360°/n with direction
//!   (cos θ, sin θ) in (column, row) coordinates (docs/reference.md §6). Reversing the rows maps
//!   (cos θ, sin θ) to (cos θ, −sin θ) = the direction of −θ, so rotation k becomes
//!   (n − k) mod n and row r becomes rows − 1 − r. The camera looks along +x from
//!   y = 0 (docs/reference.md §2), so occlusions mirror with the scene.
//! - **Shift.** Every cell moves by (dr, dc); cells shifted in from outside are empty
//!   table. A fully convolutional network sees a new input whenever the shift is not a
//!   multiple of its stride; the executed pixel moves along.

/// One transform: mirror first, then shift.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Augment {
    pub mirror: bool,
    pub dr: i64,
    pub dc: i64,
}

impl Augment {
    /// The action (rotation, row, col) in the transformed scene, None when the shifted
    /// pixel falls outside the `rows × cols` map.
    pub fn action(
        &self,
        rotations: usize,
        rows: usize,
        cols: usize,
        (k, r, c): (usize, usize, usize),
    ) -> Option<(usize, usize, usize)> {
        let (k, r) = if self.mirror {
            ((rotations - k % rotations) % rotations, rows - 1 - r)
        } else {
            (k, r)
        };
        let (r, c) = (r as i64 + self.dr, c as i64 + self.dc);
        (r >= 0 && c >= 0 && r < rows as i64 && c < cols as i64)
            .then_some((k, r as usize, c as usize))
    }

    /// A `channels × rows × cols` planar map, transformed; `pad[ch]` fills cells shifted in.
    pub fn map(
        &self,
        src: &[f32],
        channels: usize,
        rows: usize,
        cols: usize,
        pad: &[f32],
    ) -> Vec<f32> {
        assert_eq!(src.len(), channels * rows * cols, "map size");
        let mut out = Vec::with_capacity(src.len());
        for (ch, plane) in src.chunks_exact(rows * cols).enumerate() {
            for r in 0..rows as i64 {
                let sr = r - self.dr;
                let sr = if self.mirror {
                    rows as i64 - 1 - sr
                } else {
                    sr
                };
                for c in 0..cols as i64 {
                    let sc = c - self.dc;
                    let inside = sr >= 0 && sc >= 0 && sr < rows as i64 && sc < cols as i64;
                    out.push(if inside {
                        plane[sr as usize * cols + sc as usize]
                    } else {
                        pad[ch]
                    });
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A marked cell and the action on it move together.
    #[test]
    fn the_action_follows_the_map() {
        let (rows, cols) = (6, 7);
        let mut m = vec![0f32; rows * cols];
        m[2 * cols + 3] = 1.0;
        for a in [
            Augment {
                mirror: true,
                dr: 0,
                dc: 0,
            },
            Augment {
                mirror: false,
                dr: 2,
                dc: -1,
            },
            Augment {
                mirror: true,
                dr: -1,
                dc: 3,
            },
        ] {
            let t = a.map(&m, 1, rows, cols, &[0.0]);
            let (_, r, c) = a.action(16, rows, cols, (5, 2, 3)).unwrap();
            assert_eq!(t[r * cols + c], 1.0, "{a:?}");
            assert_eq!(t.iter().sum::<f32>(), 1.0);
        }
    }

    #[test]
    fn mirror_negates_the_angle_and_is_an_involution() {
        let a = Augment {
            mirror: true,
            dr: 0,
            dc: 0,
        };
        assert_eq!(a.action(16, 10, 10, (0, 1, 4)), Some((0, 8, 4)));
        assert_eq!(a.action(16, 10, 10, (4, 1, 4)), Some((12, 8, 4)));
        assert_eq!(a.action(16, 10, 10, (8, 1, 4)), Some((8, 8, 4)));
        let m: Vec<f32> = (0..2 * 12).map(|v| v as f32).collect();
        let twice = a.map(&a.map(&m, 2, 3, 4, &[0.0, 0.0]), 2, 3, 4, &[0.0, 0.0]);
        assert_eq!(twice, m);
    }

    #[test]
    fn shifted_out_actions_are_dropped_and_shifted_in_cells_padded() {
        let a = Augment {
            mirror: false,
            dr: 0,
            dc: 2,
        };
        assert_eq!(a.action(16, 4, 4, (0, 0, 2)), None);
        let t = a.map(&[1.0; 16], 1, 4, 4, &[-5.0]);
        assert_eq!(t[0], -5.0);
        assert_eq!(t[2], 1.0);
    }
}
