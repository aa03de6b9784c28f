//! Box filters over row-major grids the size of a heightmap: the sum and the maximum
//! of each cell's square window, clipped at the borders, and the 3 × 3 median. The action mask
//! ([`crate::action_mask`]) and the face orientations ([`crate::face_orientation`])
//! count and bound heights with them.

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

/// Maximum of `values` over the `(2h + 1)²` window centred on each cell (clipped at the
/// borders), as two separable passes: across each row, then down each column.
pub fn box_max(values: &[f32], rows: usize, cols: usize, h: usize) -> Vec<f32> {
    let mut across = vec![0f32; rows * cols];
    for r in 0..rows {
        let row = &values[r * cols..(r + 1) * cols];
        for c in 0..cols {
            let (c0, c1) = (c.saturating_sub(h), (c + h + 1).min(cols));
            across[r * cols + c] = row[c0..c1]
                .iter()
                .fold(f32::NEG_INFINITY, |m, &v| if v > m { v } else { m });
        }
    }
    let mut out = vec![f32::NEG_INFINITY; rows * cols];
    for r in 0..rows {
        let (r0, r1) = (r.saturating_sub(h), (r + h + 1).min(rows));
        let dst = &mut out[r * cols..(r + 1) * cols];
        for rr in r0..r1 {
            for (d, &v) in dst.iter_mut().zip(&across[rr * cols..(rr + 1) * cols]) {
                if v > *d {
                    *d = v;
                }
            }
        }
    }
    out
}

/// The cell (r, c) of a row-major grid, the nearest edge cell beyond its borders.
pub fn clamped_at(values: &[f32], rows: usize, cols: usize, r: i64, c: i64) -> f32 {
    let r = r.clamp(0, rows as i64 - 1) as usize;
    let c = c.clamp(0, cols as i64 - 1) as usize;
    values[r * cols + c]
}

/// Median of `values` over the 3 × 3 window centred on each cell; beyond the borders
/// the nearest edge cell continues (as the action mask reads heights there).
pub fn median3(values: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    (0..rows * cols)
        .map(|i| {
            let (r, c) = ((i / cols) as i64, (i % cols) as i64);
            let mut window = [0f32; 9];
            for (j, w) in window.iter_mut().enumerate() {
                *w = clamped_at(
                    values,
                    rows,
                    cols,
                    r + j as i64 / 3 - 1,
                    c + j as i64 % 3 - 1,
                );
            }
            *window.select_nth_unstable_by(4, f32::total_cmp).1
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_sum_counts_the_clipped_window() {
        let s = box_sum(&[1.0; 9], 3, 3, 3);
        assert_eq!(s, vec![4.0, 6.0, 4.0, 6.0, 9.0, 6.0, 4.0, 6.0, 4.0]);
    }

    #[test]
    fn box_max_is_the_clipped_window_maximum() {
        let v = [1.0, 5.0, 2.0, 0.0, 3.0, 4.0];
        // 2 × 3; h = 1 covers the whole map from the middle column.
        assert_eq!(box_max(&v, 2, 3, 1), vec![5.0, 5.0, 5.0, 5.0, 5.0, 5.0]);
        assert_eq!(box_max(&v, 2, 3, 0), v.to_vec());
        assert_eq!(box_max(&v, 1, 6, 1), vec![5.0, 5.0, 5.0, 3.0, 4.0, 4.0]);
    }

    #[test]
    fn median3_removes_a_spike_and_keeps_a_step() {
        // 3 × 4: a spike at (1, 1) on zeros, and a step to 1 from column 2 on.
        let v = [0.0, 0.0, 1.0, 1.0, 0.0, 9.0, 1.0, 1.0, 0.0, 0.0, 1.0, 1.0];
        let m = median3(&v, 3, 4);
        assert_eq!(
            m,
            vec![0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0, 1.0]
        );
    }
}
