//! Standard normal samples from a seeded generator (Box–Muller), shared by the
//! simulator's depth noise, the actors' exploration noise and the learner's
//! reparameterised actions, so that every role repeats for a seed.

use rand::Rng;

/// Two independent standard normal samples.
pub fn standard_normal_pair(rng: &mut impl Rng) -> (f32, f32) {
    let u1: f32 = rng.random::<f32>().max(1e-12);
    let u2: f32 = rng.random();
    let r = (-2.0 * u1.ln()).sqrt();
    let a = std::f32::consts::TAU * u2;
    (r * a.cos(), r * a.sin())
}

/// One standard normal sample.
pub fn standard_normal(rng: &mut impl Rng) -> f32 {
    standard_normal_pair(rng).0
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn moments_of_many_samples() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let n = 200_000;
        let v: Vec<f64> = (0..n / 2)
            .flat_map(|_| {
                let (a, b) = standard_normal_pair(&mut rng);
                [a as f64, b as f64]
            })
            .collect();
        let mean = v.iter().sum::<f64>() / n as f64;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.01, "{mean}");
        assert!((var - 1.0).abs() < 0.02, "{var}");
        let mut r1 = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let mut r2 = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        assert_eq!(standard_normal(&mut r1), standard_normal(&mut r2));
    }
}
