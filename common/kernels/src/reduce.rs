//! f32 reductions the compiler can vectorise: eight independent partial sums instead
//! of one running sum (whose strict left-to-right order keeps it scalar). The
//! normalisation ops' per-channel statistics and gradients are built from these.

const LANES: usize = 8;

/// Σ f(a_i, b_i) over two equal-length slices, in eight lanes.
#[inline]
fn lanes2(a: &[f32], b: &[f32], f: impl Fn(f32, f32) -> f32) -> f32 {
    let mut acc = [0f32; LANES];
    let (ca, cb) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let tail: f32 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| f(*x, *y))
        .sum();
    for (x, y) in ca.zip(cb) {
        for i in 0..LANES {
            acc[i] += f(x[i], y[i]);
        }
    }
    acc.iter().sum::<f32>() + tail
}

/// Σ x_i.
pub fn sum(x: &[f32]) -> f32 {
    lanes2(x, x, |v, _| v)
}

/// Σ a_i·b_i (the slices must have the same length; a longer one is cut).
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len());
    lanes2(&a[..n], &b[..n], |x, y| x * y)
}

/// Σ (x_i − c)².
pub fn sum_sq_dev(x: &[f32], c: f32) -> f32 {
    lanes2(x, x, |v, _| (v - c) * (v - c))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reductions_match_plain_sums() {
        for n in [0usize, 1, 7, 8, 9, 100, 1003] {
            let a: Vec<f32> = (0..n).map(|i| (i as f32 * 0.31).sin()).collect();
            let b: Vec<f32> = (0..n).map(|i| (i as f32 * 0.17).cos()).collect();
            let close = |x: f32, y: f32| (x - y).abs() <= 1e-4 * (1.0 + y.abs());
            assert!(close(sum(&a), a.iter().sum()), "sum, n = {n}");
            let d: f32 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
            assert!(close(dot(&a, &b), d), "dot, n = {n}");
            let s: f32 = a.iter().map(|v| (v - 0.2) * (v - 0.2)).sum();
            assert!(close(sum_sq_dev(&a, 0.2), s), "sum_sq_dev, n = {n}");
        }
    }
}
