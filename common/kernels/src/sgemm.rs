//! A bounds-checked call into the `gemm` crate (the kernels behind candle's CPU
//! matmul), for fused ops that multiply slices of their own buffers without building
//! candle tensors for every piece.

use candle_core::{Result, bail};

/// A row-major-or-strided view of an `rows × cols` matrix in a slice: element (i, j)
/// is `data[i·row_stride + j·col_stride]`.
#[derive(Clone, Copy)]
pub struct MatRef<'a> {
    pub data: &'a [f32],
    pub rows: usize,
    pub cols: usize,
    pub row_stride: usize,
    pub col_stride: usize,
}

impl<'a> MatRef<'a> {
    /// A contiguous row-major matrix.
    pub fn rows(data: &'a [f32], rows: usize, cols: usize) -> Self {
        Self {
            data,
            rows,
            cols,
            row_stride: cols,
            col_stride: 1,
        }
    }

    /// The transpose (no copy).
    pub fn t(self) -> Self {
        Self {
            rows: self.cols,
            cols: self.rows,
            row_stride: self.col_stride,
            col_stride: self.row_stride,
            ..self
        }
    }

    fn check(&self, what: &str) -> Result<()> {
        if self.rows == 0 || self.cols == 0 {
            return Ok(());
        }
        let last = (self.rows - 1) * self.row_stride + (self.cols - 1) * self.col_stride;
        if last >= self.data.len() {
            bail!(
                "sgemm: {what} of {}×{} needs {} elements, has {}",
                self.rows,
                self.cols,
                last + 1,
                self.data.len()
            )
        }
        Ok(())
    }
}

/// `dst ← a·b` (or `dst ← dst + a·b` with `accumulate`), `dst` row-major
/// `a.rows × b.cols`. Runs on candle's compute threads (`run.compute_threads`).
pub fn sgemm(dst: &mut [f32], accumulate: bool, a: MatRef, b: MatRef) -> Result<()> {
    sgemm_rows(dst, b.cols, accumulate, a, b)
}

/// [`sgemm`] into a destination whose rows lie `dst_row_stride` apart (a block of
/// columns of a wider matrix).
pub fn sgemm_rows(
    dst: &mut [f32],
    dst_row_stride: usize,
    accumulate: bool,
    a: MatRef,
    b: MatRef,
) -> Result<()> {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    if b.rows != k {
        bail!("sgemm: {}×{} times {}×{}", a.rows, a.cols, b.rows, b.cols)
    }
    if dst_row_stride < n || (m > 0 && dst.len() < (m - 1) * dst_row_stride + n) {
        bail!(
            "sgemm: a {m}×{n} result with row stride {dst_row_stride} in {} elements",
            dst.len()
        )
    }
    a.check("left operand")?;
    b.check("right operand")?;
    if m == 0 || n == 0 {
        return Ok(());
    }
    if k == 0 {
        if !accumulate {
            for row in dst.chunks_mut(dst_row_stride).take(m) {
                row[..n].fill(0.0);
            }
        }
        return Ok(());
    }
    let threads = candle_core::utils::get_num_threads();
    let parallelism = if threads > 1 {
        gemm::Parallelism::Rayon(threads)
    } else {
        gemm::Parallelism::None
    };
    // SAFETY: every index the kernel reads or writes was bounds-checked above
    // (operands through `check`, the destination's last row against its length).
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            dst_row_stride as isize,
            accumulate,
            a.data.as_ptr(),
            a.col_stride as isize,
            a.row_stride as isize,
            b.data.as_ptr(),
            b.col_stride as isize,
            b.row_stride as isize,
            if accumulate { 1.0 } else { 0.0 },
            1.0,
            false,
            false,
            false,
            parallelism,
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(a: MatRef, b: MatRef) -> Vec<f32> {
        let mut out = vec![0f32; a.rows * b.cols];
        for i in 0..a.rows {
            for j in 0..b.cols {
                for p in 0..a.cols {
                    out[i * b.cols + j] += a.data[i * a.row_stride + p * a.col_stride]
                        * b.data[p * b.row_stride + j * b.col_stride];
                }
            }
        }
        out
    }

    #[test]
    fn products_and_transposes_match_a_naive_loop() {
        let a: Vec<f32> = (0..35).map(|i| (i as f32 * 0.37).sin()).collect();
        let b: Vec<f32> = (0..35).map(|i| (i as f32 * 0.11).cos()).collect();
        // (5×7)·(7×5), then (7×5)ᵀ... as (5×7)ᵀ·(5×7) = 7×7.
        for (x, y) in [
            (MatRef::rows(&a, 5, 7), MatRef::rows(&b, 7, 5)),
            (MatRef::rows(&a, 5, 7).t(), MatRef::rows(&b, 5, 7)),
            (MatRef::rows(&a, 5, 7), MatRef::rows(&b, 5, 7).t()),
        ] {
            let want = naive(x, y);
            let mut got = vec![9.0; want.len()];
            sgemm(&mut got, false, x, y).unwrap();
            for (g, w) in got.iter().zip(&want) {
                assert!((g - w).abs() < 1e-5, "{g} vs {w}");
            }
            sgemm(&mut got, true, x, y).unwrap();
            for (g, w) in got.iter().zip(&want) {
                assert!((g - 2.0 * w).abs() < 1e-5, "accumulated {g} vs 2·{w}");
            }
        }
    }

    #[test]
    fn a_column_block_of_a_wider_destination() {
        let a: Vec<f32> = (0..6).map(|i| i as f32).collect();
        let b: Vec<f32> = (0..6).map(|i| 1.0 - i as f32).collect();
        let (x, y) = (MatRef::rows(&a, 2, 3), MatRef::rows(&b, 3, 2));
        let want = naive(x, y);
        // Columns 1..3 of a 2×4 matrix.
        let mut wide = [7.0f32; 8];
        sgemm_rows(&mut wide[1..], 4, false, x, y).unwrap();
        assert_eq!(wide[0], 7.0);
        assert_eq!(wide[3], 7.0);
        assert_eq!(
            [wide[1], wide[2], wide[5], wide[6]],
            [want[0], want[1], want[2], want[3]]
        );
        assert!(sgemm_rows(&mut wide[3..], 4, false, x, y).is_err());
    }

    #[test]
    fn short_buffers_are_refused() {
        let a = vec![0f32; 6];
        let mut dst = vec![0f32; 3];
        assert!(
            sgemm(
                &mut dst,
                false,
                MatRef::rows(&a, 2, 3),
                MatRef::rows(&a, 3, 2)
            )
            .is_err()
        );
        let mut dst = vec![0f32; 4];
        assert!(
            sgemm(
                &mut dst,
                false,
                MatRef::rows(&a, 2, 3),
                MatRef::rows(&a, 3, 3)
            )
            .is_err()
        );
    }
}
