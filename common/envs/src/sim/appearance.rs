//! How a scene looks in renders: each object's colour and optional stripes, the
//! colour of everything that is not an object (table, trays, robot) and the light.
//!
//! [`draw`] draws an episode's look for a [`ObjectAppearance`]: the palette colours
//! that make every object its own colour (what the colour blob detector relies on), or
//! looks where colour does not tell objects apart — one colour for all, random colours,
//! stripes — with, optionally, the backdrop and the light drawn too, within the ranges
//! of the constants below.

use armada_core::config::ObjectAppearance;
use rand::Rng;
use rapier3d::prelude::*;

/// Default backdrop (table, trays, robot) colour.
pub const DEFAULT_BACKDROP: [u8; 3] = [90, 90, 90];
/// Light direction (towards the light) for Lambert shading, unit length:
/// (0.3, 0.2, 1.0) normalised.
pub const DEFAULT_LIGHT: Vector = Vector::new(0.282_216_3, 0.188_144_2, 0.940_720_9);
/// Ambient share of the shading.
pub const DEFAULT_AMBIENT: f32 = 0.35;

/// Randomised backdrop: grey level range, and the largest tint per channel.
pub const BACKDROP_GREY: [u8; 2] = [60, 140];
pub const BACKDROP_TINT: i32 = 12;
/// Randomised light: largest angle from [`DEFAULT_LIGHT`], degrees, and ambient range.
pub const LIGHT_MAX_TILT_DEG: f32 = 25.0;
pub const AMBIENT_RANGE: [f32; 2] = [0.25, 0.45];
/// Stripes: period range (one light and one dark band), metres.
pub const STRIPE_PERIOD_M: [f32; 2] = [0.008, 0.02];
/// Random object colours: each channel in this range, and at least this chroma (max −
/// min channel), so that an object stands out from the grey backdrop in colour as well
/// as in depth.
pub const OBJECT_CHANNEL: [u8; 2] = [30, 240];
pub const OBJECT_MIN_CHROMA: u8 = 40;

/// Stripes across an object: bands of `period / 2` alternate between the object's
/// colour and `colour`, along `normal` in the object's own frame (they move with it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stripes {
    pub colour: [u8; 3],
    /// Unit vector in the object's frame.
    pub normal: Vector,
    pub period: f32,
}

impl Stripes {
    /// The colour at `local`, a point in the object's frame.
    pub fn colour_at(&self, base: [u8; 3], local: Vector) -> [u8; 3] {
        let band = (2.0 * local.dot(self.normal) / self.period).floor() as i64;
        if band.rem_euclid(2) == 0 {
            base
        } else {
            self.colour
        }
    }
}

/// What the renderer needs besides the objects' colours.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Look {
    /// Colour of the table, the trays and the robot.
    pub backdrop: [u8; 3],
    /// Unit vector towards the light.
    pub light: Vector,
    pub ambient: f32,
}

impl Default for Look {
    fn default() -> Self {
        Self {
            backdrop: DEFAULT_BACKDROP,
            light: DEFAULT_LIGHT,
            ambient: DEFAULT_AMBIENT,
        }
    }
}

impl Look {
    /// Lambert shading of a base colour by a surface normal.
    pub fn shade(&self, base: [u8; 3], normal: Vector) -> [u8; 3] {
        let n = normal.normalize_or_zero();
        let k = self.ambient + (1.0 - self.ambient) * n.dot(self.light).max(0.0);
        // k ≤ 1, so c·k + 0.5 stays in [0, 255.5]: truncation rounds it.
        base.map(|c| (c as f32 * k + 0.5) as u8)
    }
}

fn random_colour(rng: &mut impl Rng) -> [u8; 3] {
    loop {
        let c: [u8; 3] =
            std::array::from_fn(|_| rng.random_range(OBJECT_CHANNEL[0]..=OBJECT_CHANNEL[1]));
        let (hi, lo) = (c.iter().max(), c.iter().min());
        if let (Some(&hi), Some(&lo)) = (hi, lo)
            && hi - lo >= OBJECT_MIN_CHROMA
        {
            return c;
        }
    }
}

fn random_stripes(rng: &mut impl Rng) -> Stripes {
    let z: f32 = rng.random_range(-1.0..1.0);
    let a: f32 = rng.random_range(0.0..std::f32::consts::TAU);
    let r = (1.0 - z * z).max(0.0).sqrt();
    Stripes {
        colour: random_colour(rng),
        normal: Vector::new(r * a.cos(), r * a.sin(), z),
        period: rng.random_range(STRIPE_PERIOD_M[0]..STRIPE_PERIOD_M[1]),
    }
}

fn random_look(rng: &mut impl Rng) -> Look {
    let grey = rng.random_range(BACKDROP_GREY[0]..=BACKDROP_GREY[1]) as i32;
    let backdrop = std::array::from_fn(|_| {
        (grey + rng.random_range(-BACKDROP_TINT..=BACKDROP_TINT)).clamp(0, 255) as u8
    });
    // A tilt of up to LIGHT_MAX_TILT_DEG about a random horizontal axis.
    let tilt = rng.random_range(0.0..LIGHT_MAX_TILT_DEG).to_radians();
    let a: f32 = rng.random_range(0.0..std::f32::consts::TAU);
    let axis = Vector::new(a.cos(), a.sin(), 0.0);
    let light = (Rotation::from_scaled_axis(axis * tilt) * DEFAULT_LIGHT).normalize();
    Look {
        backdrop,
        light,
        ambient: rng.random_range(AMBIENT_RANGE[0]..AMBIENT_RANGE[1]),
    }
}

/// One episode's look as [`draw`] chose it: each object's colour and stripes, in the
/// scene's object order, and the backdrop and light when they were drawn too
/// (`Scene::paint` applies it).
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeLook {
    pub objects: Vec<([u8; 3], Option<Stripes>)>,
    pub look: Option<Look>,
}

/// Draws the episode's look for `appearance` and `objects` objects; `None` for
/// [`ObjectAppearance::Distinct`], which keeps the palette colours the scene was built
/// with (no draw, so its episodes stay as they were).
pub fn draw(
    objects: usize,
    appearance: ObjectAppearance,
    randomise_backdrop: bool,
    rng: &mut impl Rng,
) -> Option<EpisodeLook> {
    let appearance = match appearance {
        ObjectAppearance::Distinct => return None,
        ObjectAppearance::Mixed => [
            ObjectAppearance::SameColour,
            ObjectAppearance::Random,
            ObjectAppearance::Textured,
        ][rng.random_range(0..3)],
        a => a,
    };
    let shared = random_colour(rng);
    let objects = (0..objects)
        .map(|_| {
            let colour = match appearance {
                ObjectAppearance::SameColour => shared,
                _ => random_colour(rng),
            };
            let stripes = (appearance == ObjectAppearance::Textured).then(|| random_stripes(rng));
            (colour, stripes)
        })
        .collect();
    Some(EpisodeLook {
        objects,
        look: randomise_backdrop.then(|| random_look(rng)),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn stripes_alternate_every_half_period() {
        let s = Stripes {
            colour: [0, 0, 0],
            normal: Vector::X,
            period: 0.02,
        };
        let base = [200, 10, 10];
        assert_eq!(s.colour_at(base, Vector::new(0.004, 0.5, 0.5)), base);
        assert_eq!(s.colour_at(base, Vector::new(0.014, 0.0, 0.0)), [0, 0, 0]);
        assert_eq!(s.colour_at(base, Vector::new(-0.004, 0.0, 0.0)), [0, 0, 0]);
        assert_eq!(s.colour_at(base, Vector::new(0.024, 0.0, 0.0)), base);
    }

    #[test]
    fn the_default_look_shades_as_before() {
        let l = Look::default();
        assert_eq!(l.shade([200, 100, 0], DEFAULT_LIGHT), [200, 100, 0]);
        assert_eq!(l.shade([200, 100, 0], -DEFAULT_LIGHT), [70, 35, 0]);
    }

    #[test]
    fn random_looks_stay_in_their_ranges() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        for _ in 0..500 {
            let l = random_look(&mut rng);
            let tilt = l
                .light
                .dot(DEFAULT_LIGHT)
                .clamp(-1.0, 1.0)
                .acos()
                .to_degrees();
            assert!(tilt <= LIGHT_MAX_TILT_DEG + 1e-3, "{tilt}");
            assert!((l.light.length() - 1.0).abs() < 1e-4);
            assert!((AMBIENT_RANGE[0]..AMBIENT_RANGE[1]).contains(&l.ambient));
            let lo = BACKDROP_GREY[0] as i32 - BACKDROP_TINT;
            let hi = BACKDROP_GREY[1] as i32 + BACKDROP_TINT;
            assert!(l.backdrop.iter().all(|&c| (lo..=hi).contains(&(c as i32))));
            let c = random_colour(&mut rng);
            assert!(c.iter().max().unwrap() - c.iter().min().unwrap() >= OBJECT_MIN_CHROMA);
        }
    }
}
