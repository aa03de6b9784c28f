//! Generated training blocks: compounds of two to four cuboids joined face to face
//! (bars, L, T and U shapes, crosses, steps), drawn from a seed. They widen the
//! training set beyond the reference's eight meshes with parts narrower than the whole
//! block, arms and open corners, in the spirit of training on procedurally generated
//! objects (Tobin et al. 2018, "Domain randomization and generative models for robotic
//! grasping"); nothing here copies a test shape.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::*;

/// Largest horizontal extent of a generated block, metres (the reference meshes' largest).
pub const MAX_EXTENT: f32 = 0.10;
/// Half sizes of a part: along its length, across it and its height, metres.
const HALF_LONG: [f32; 2] = [0.012, 0.04];
const HALF_SHORT: [f32; 2] = [0.008, 0.02];
const HALF_HEIGHT: [f32; 2] = [0.01, 0.025];
/// How far a new part reaches into the face it joins, metres (a solid join).
const JOIN_OVERLAP: f32 = 0.002;

/// The cuboid parts of generated block `seed`: (centre, half sizes), every part
/// standing on one plane, the whole centred on its bounding box.
pub fn parts(seed: u32) -> Vec<(Vector, Vector)> {
    let mut rng = ChaCha8Rng::seed_from_u64(u64::from(seed));
    let half = |rng: &mut ChaCha8Rng, along_x: bool| {
        let long = rng.random_range(HALF_LONG[0]..HALF_LONG[1]);
        let short = rng.random_range(HALF_SHORT[0]..HALF_SHORT[1]);
        let z = rng.random_range(HALF_HEIGHT[0]..HALF_HEIGHT[1]);
        if along_x {
            Vector::new(long, short, z)
        } else {
            Vector::new(short, long, z)
        }
    };
    let first = half(&mut rng, true);
    let mut parts = vec![(Vector::new(0.0, 0.0, first.z), first)];
    let count = rng.random_range(2..=4);
    let mut tries = 0;
    while parts.len() < count && tries < 20 {
        tries += 1;
        let (c, h) = parts[rng.random_range(0..parts.len())];
        let normal_x = rng.random_bool(0.5);
        let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let along_x = rng.random_bool(0.5);
        let n = half(&mut rng, along_x);
        let mut centre = c;
        if normal_x {
            centre.x += sign * (h.x + n.x - JOIN_OVERLAP);
            centre.y += rng.random_range(-h.y..=h.y);
        } else {
            centre.y += sign * (h.y + n.y - JOIN_OVERLAP);
            centre.x += rng.random_range(-h.x..=h.x);
        }
        centre.z = n.z;
        parts.push((centre, n));
        let (lo, hi) = bounds(&parts);
        if hi.x - lo.x > MAX_EXTENT || hi.y - lo.y > MAX_EXTENT {
            parts.pop();
        }
    }
    let (lo, hi) = bounds(&parts);
    let mid = (lo + hi) / 2.0;
    parts.iter().map(|(c, h)| (*c - mid, *h)).collect()
}

/// The collision shape of generated block `seed`, centred on its bounding box.
pub fn shape(seed: u32) -> SharedShape {
    SharedShape::compound(
        parts(seed)
            .into_iter()
            .map(|(c, h)| {
                (
                    Pose::translation(c.x, c.y, c.z),
                    SharedShape::cuboid(h.x, h.y, h.z),
                )
            })
            .collect(),
    )
}

fn bounds(parts: &[(Vector, Vector)]) -> (Vector, Vector) {
    parts.iter().fold(
        (Vector::splat(f32::MAX), Vector::splat(f32::MIN)),
        |(lo, hi), (c, h)| (lo.min(*c - *h), hi.max(*c + *h)),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every generated block is two to four parts, at most 10 cm across, centred on its
    /// bounding box with its parts on one plane; one seed, one block; seeds differ.
    #[test]
    fn generated_blocks_are_bounded_centred_and_seeded() {
        let mut counts = [0usize; 5];
        for seed in 0..500 {
            let p = parts(seed);
            counts[p.len()] += 1;
            let (lo, hi) = bounds(&p);
            assert!(hi.x - lo.x <= MAX_EXTENT + 1e-6, "seed {seed}: {p:?}");
            assert!(hi.y - lo.y <= MAX_EXTENT + 1e-6, "seed {seed}: {p:?}");
            let mid = (lo + hi) / 2.0;
            assert!(mid.length() < 1e-5, "seed {seed}: centre {mid:?}");
            for (c, h) in &p {
                assert!(
                    (c.z - h.z - lo.z).abs() < 1e-5,
                    "seed {seed}: a part floats"
                );
            }
            assert_eq!(p, parts(seed));
        }
        assert!(counts[0] == 0 && counts[1] == 0, "{counts:?}");
        assert!(
            counts[2] > 50 && counts[3] > 50 && counts[4] > 50,
            "{counts:?}"
        );
        assert_ne!(parts(1), parts(2));
    }
}
