//! Scenarios: random clutter (docs/reference.md §3), the reference's preset test-case text files
//! (docs/reference.md §11) and Armada's own TOML arrangements.

use crate::sim::Scene;
use crate::sim::shapes::{BlockShape, PALETTE};
use armada_core::config::PushGraspSimConfig;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::*;
use serde::Deserialize;
use std::path::{Path, PathBuf};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum ScenarioError {
    #[error("cannot read scenario {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}:{line}: {message}")]
    Preset {
        path: PathBuf,
        line: usize,
        message: String,
    },
    #[error("invalid scenario {path}: {message}")]
    Toml { path: PathBuf, message: String },
}

/// A block placed by a scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct PlacedObject {
    pub shape: BlockShape,
    pub colour: [u8; 3],
    /// Position of the block's centre, metres (z: see `lower_to_table`).
    pub position: [f64; 3],
    /// Euler angles (a, b, c), rotation = Rx(a)·Ry(b)·Rz(c).
    pub euler: [f64; 3],
    /// A turn about the world's vertical applied after `euler`, radians (the
    /// evaluation's perturbation, and the turn of a generated group's tilted blocks;
    /// 0 in files).
    pub world_turn: f64,
    /// Lower the block until its lowest point is `position[2]` above the table
    /// (preset files and TOML arrangements) instead of placing its centre there.
    pub lower_to_table: bool,
}

impl PlacedObject {
    /// The block's orientation: Rz(world_turn)·Rx(a)·Ry(b)·Rz(c).
    pub fn rotation(&self) -> Rotation {
        Rotation::from_rotation_z(self.world_turn as f32)
            * Rotation::from_rotation_x(self.euler[0] as f32)
            * Rotation::from_rotation_y(self.euler[1] as f32)
            * Rotation::from_rotation_z(self.euler[2] as f32)
    }
}

/// How a scene is made.
#[derive(Debug, Clone, PartialEq)]
pub enum Scenario {
    /// `count` blocks dropped at random (docs/reference.md §3). `novel` uses the novel shapes.
    Random { count: usize, novel: bool },
    /// Training scenes: with probability `structured_fraction` a generated structured
    /// group ([`super::structured`]) with the other of the `count` blocks dropped at
    /// random (none, with probability `alone_fraction`: the group alone), otherwise
    /// `count` blocks dropped at random. Each dropped block is a
    /// generated compound ([`crate::sim::generated`]) with probability
    /// `generated_fraction`, otherwise a training mesh.
    Training {
        count: usize,
        structured_fraction: f64,
        alone_fraction: f64,
        generated_fraction: f64,
    },
    /// A fixed arrangement.
    Fixed {
        name: String,
        objects: Vec<PlacedObject>,
    },
}

/// Most objects a scenario file may place.
pub const MAX_OBJECTS: usize = 64;
/// Highest a scenario may stack an object above the table, metres.
pub const MAX_STACK_HEIGHT_M: f64 = 0.3;

/// A TOML arrangement file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ArrangementFile {
    name: String,
    /// For people reading the file; not used by the loader.
    #[serde(default, rename = "description")]
    _description: String,
    #[serde(rename = "object")]
    objects: Vec<ArrangedObject>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ArrangedObject {
    shape: BlockShape,
    /// x, y of the centre, metres.
    position: [f64; 2],
    /// Height of the lowest point above the table (stacking), metres.
    #[serde(default)]
    z: f64,
    /// Rotation about the vertical axis, degrees.
    #[serde(default)]
    yaw_deg: f64,
    /// Full rotation instead of yaw: Euler angles (a, b, c) in degrees, Rx·Ry·Rz.
    #[serde(default)]
    euler_deg: Option<[f64; 3]>,
    /// 0–255 RGB; defaults to the palette in order.
    #[serde(default)]
    colour: Option<[u8; 3]>,
}

impl Scenario {
    /// The training scenes of `cfg` with `count` blocks: its shares of structured
    /// groups, groups alone and generated blocks (what the actors train on).
    pub fn training(cfg: &PushGraspSimConfig, count: usize) -> Self {
        Scenario::Training {
            count,
            structured_fraction: cfg.structured_scene_fraction,
            alone_fraction: cfg.structured_alone_fraction,
            generated_fraction: cfg.generated_shape_fraction,
        }
    }

    /// Loads a preset text file (`.txt`) or a TOML arrangement (`.toml`).
    pub fn load(path: &Path, cfg: &PushGraspSimConfig) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
            path: path.to_owned(),
            source,
        })?;
        if path.extension().is_some_and(|e| e == "toml") {
            Self::from_toml(&text, path, cfg)
        } else {
            Self::from_preset(&text, path, cfg)
        }
    }

    /// The reference's preset format, one object per line:
    /// `<mesh>.obj R G B x y z a b c` (colour 0–1, metres, radians). Objects parked
    /// outside the workspace are absent.
    pub fn from_preset(
        text: &str,
        path: &Path,
        cfg: &PushGraspSimConfig,
    ) -> Result<Self, ScenarioError> {
        let err = |line: usize, message: String| ScenarioError::Preset {
            path: path.to_owned(),
            line,
            message,
        };
        let mut objects = vec![];
        for (i, line) in text.lines().enumerate() {
            let fields: Vec<&str> = line.split_whitespace().collect();
            if fields.is_empty() {
                continue;
            }
            if fields.len() != 10 {
                return Err(err(
                    i + 1,
                    format!("expected 10 fields, found {}", fields.len()),
                ));
            }
            let shape = BlockShape::from_mesh_name(fields[0])
                .ok_or_else(|| err(i + 1, format!("unknown mesh `{}`", fields[0])))?;
            let mut v = [0f64; 9];
            for (k, f) in fields[1..].iter().enumerate() {
                v[k] = f
                    .parse::<f64>()
                    .ok()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| err(i + 1, format!("`{f}` is not a number")))?;
            }
            let (x, y) = (v[3], v[4]);
            let inside = x >= cfg.workspace_x[0]
                && x <= cfg.workspace_x[1]
                && y >= cfg.workspace_y[0]
                && y <= cfg.workspace_y[1];
            if !inside {
                continue; // parked: not part of this case
            }
            objects.push(PlacedObject {
                shape,
                colour: [v[0], v[1], v[2]].map(|c| (c.clamp(0.0, 1.0) * 255.0).round() as u8),
                position: [x, y, 0.0],
                euler: [v[6], v[7], v[8]],
                world_turn: 0.0,
                lower_to_table: true,
            });
        }
        let name = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        Ok(Scenario::Fixed { name, objects })
    }

    /// Armada's TOML arrangement format (see `scenarios/push-grasp/`). Every number
    /// must be finite, every object's centre inside the workspace and at most
    /// [`MAX_STACK_HEIGHT_M`] above the table, and a file holds 1..=[`MAX_OBJECTS`]
    /// objects.
    pub fn from_toml(
        text: &str,
        path: &Path,
        cfg: &PushGraspSimConfig,
    ) -> Result<Self, ScenarioError> {
        let bad = |message: String| ScenarioError::Toml {
            path: path.to_owned(),
            message,
        };
        let f: ArrangementFile = toml::from_str(text).map_err(|e| bad(e.to_string()))?;
        if f.objects.is_empty() || f.objects.len() > MAX_OBJECTS {
            return Err(bad(format!(
                "{} objects (a scenario holds 1..={MAX_OBJECTS})",
                f.objects.len()
            )));
        }
        for (i, o) in f.objects.iter().enumerate() {
            let numbers = [o.position[0], o.position[1], o.z, o.yaw_deg]
                .into_iter()
                .chain(o.euler_deg.into_iter().flatten());
            if numbers.into_iter().any(|v| !v.is_finite()) {
                return Err(bad(format!("object {}: a number is not finite", i + 1)));
            }
            let [x, y] = o.position;
            let inside = (cfg.workspace_x[0]..=cfg.workspace_x[1]).contains(&x)
                && (cfg.workspace_y[0]..=cfg.workspace_y[1]).contains(&y);
            if !inside {
                return Err(bad(format!(
                    "object {}: position [{x}, {y}] is outside the workspace x {:?}, y {:?}",
                    i + 1,
                    cfg.workspace_x,
                    cfg.workspace_y
                )));
            }
            if !(0.0..=MAX_STACK_HEIGHT_M).contains(&o.z) {
                return Err(bad(format!(
                    "object {}: z = {} m (must be in 0..={MAX_STACK_HEIGHT_M})",
                    i + 1,
                    o.z
                )));
            }
        }
        let objects = f
            .objects
            .iter()
            .enumerate()
            .map(|(i, o)| PlacedObject {
                shape: o.shape,
                colour: o.colour.unwrap_or(PALETTE[i % PALETTE.len()]),
                position: [o.position[0], o.position[1], o.z],
                euler: o.euler_deg.map(|e| e.map(f64::to_radians)).unwrap_or([
                    0.0,
                    0.0,
                    o.yaw_deg.to_radians(),
                ]),
                world_turn: 0.0,
                lower_to_table: true,
            })
            .collect();
        Ok(Scenario::Fixed {
            name: f.name,
            objects,
        })
    }

    /// Builds the scene: drops or places the blocks and lets everything settle.
    pub fn build(&self, cfg: &PushGraspSimConfig, seed: u64) -> Scene {
        let mut scene = Scene::new(cfg);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        match self {
            Scenario::Random { count, novel } => {
                let set: &[BlockShape] = if *novel {
                    &BlockShape::NOVEL
                } else {
                    &BlockShape::TRAINING
                };
                // docs/reference.md §3: shapes drawn uniformly with replacement.
                let shapes: Vec<BlockShape> = (0..*count)
                    .map(|_| set[rng.random_range(0..set.len())])
                    .collect();
                scene.drop_objects(&shapes, &mut rng);
            }
            Scenario::Training {
                count,
                structured_fraction,
                alone_fraction,
                generated_fraction,
            } => {
                let set = &BlockShape::TRAINING;
                let mut placed = 0;
                if rng.random_bool(structured_fraction.clamp(0.0, 1.0)) {
                    let group = super::structured::generate(cfg, set, *count, &mut rng);
                    place_objects(&mut scene, &group);
                    // The rng is drawn only when the option is on, so that 0 keeps the
                    // scenes it gave before.
                    let alone = *alone_fraction > 0.0 && rng.random_bool(alone_fraction.min(1.0));
                    placed = if alone { *count } else { group.len() };
                }
                let generated = generated_fraction.clamp(0.0, 1.0);
                let shapes: Vec<BlockShape> = (placed..*count)
                    .map(|_| {
                        if generated > 0.0 && rng.random_bool(generated) {
                            BlockShape::Generated(rng.random())
                        } else {
                            set[rng.random_range(0..set.len())]
                        }
                    })
                    .collect();
                scene.drop_objects(&shapes, &mut rng);
            }
            Scenario::Fixed { objects, .. } => place_objects(&mut scene, objects),
        }
        scene.update_queries();
        scene
    }
}

/// Places `objects` as given and lets them settle.
fn place_objects(scene: &mut Scene, objects: &[PlacedObject]) {
    for o in objects {
        let rot = o.rotation();
        let mut pos = Vector::new(
            o.position[0] as f32,
            o.position[1] as f32,
            o.position[2] as f32,
        );
        if o.lower_to_table {
            // Put the lowest point of the rotated shape at the given height.
            let aabb = o.shape.shape().compute_aabb(&Pose::from_rotation(rot));
            pos.z = o.position[2] as f32 - aabb.mins.z + 1e-4;
        }
        scene.add_object(o.shape, o.colour, Pose::from_parts(pos, rot));
    }
    scene.settle();
}

#[cfg(test)]
mod tests {
    use super::*;

    const PRESET: &str = "4.obj 0.3 0.47 0.65 -0.5 0.0 0.025 0 0 0\n\
        6.obj 0.35 0.63 0.31 -0.45 0.0 0.025 1.5708 0 0\n\
        8.obj 1 0 0 -0.5 0.5 0.1 0 0 0\n";

    #[test]
    fn structured_groups_alone_have_no_drops_around_them() {
        let cfg = PushGraspSimConfig::default();
        let training = |alone_fraction| Scenario::Training {
            count: 10,
            structured_fraction: 1.0,
            alone_fraction,
            generated_fraction: 0.0,
        };
        for seed in 0..6 {
            // The same group either way (drawn before the choice); drops add to it.
            let with_drops = training(0.0).build(&cfg, seed).objects.len();
            let alone = training(1.0).build(&cfg, seed).objects.len();
            assert!(
                (1..with_drops).contains(&alone),
                "{alone} of {with_drops} blocks"
            );
        }
    }

    #[test]
    fn preset_files_load_and_parked_objects_are_absent() {
        let cfg = PushGraspSimConfig::default();
        let s = Scenario::from_preset(PRESET, Path::new("test-10-obj-99.txt"), &cfg).unwrap();
        let Scenario::Fixed { name, objects } = &s else {
            panic!()
        };
        assert_eq!(name, "test-10-obj-99");
        assert_eq!(objects.len(), 2, "the parked cylinder at y = 0.5 is absent");
        assert_eq!(objects[0].shape, BlockShape::Cube);
        assert_eq!(objects[0].colour, [77, 120, 166]);
        let scene = s.build(&cfg, 0);
        assert_eq!(scene.objects.len(), 2);
        for o in &scene.objects {
            let p = scene.world.bodies[o.body].translation();
            assert!(p.z > 0.0 && p.z < 0.1, "{p:?}");
        }
    }

    #[test]
    fn bad_preset_lines_name_the_line() {
        let cfg = PushGraspSimConfig::default();
        let e = Scenario::from_preset("4.obj 1 1\n", Path::new("x.txt"), &cfg).unwrap_err();
        assert!(e.to_string().contains("x.txt:1"), "{e}");
        let e = Scenario::from_preset("5.obj 0 0 0 0 0 0 0 0 0\n", Path::new("x.txt"), &cfg)
            .unwrap_err();
        assert!(e.to_string().contains("5.obj"), "{e}");
    }

    #[test]
    fn toml_arrangements_refuse_non_finite_and_outside_values() {
        let cfg = PushGraspSimConfig::default();
        let file = |body: &str| format!("name = \"t\"\n[[object]]\nshape = \"cube\"\n{body}\n");
        let load = |text: &str| Scenario::from_toml(text, Path::new("t.toml"), &cfg);
        assert!(load(&file("position = [-0.5, 0.0]")).is_ok());
        for (body, what) in [
            ("position = [nan, 0.0]", "finite"),
            ("position = [-0.5, inf]", "finite"),
            ("position = [-0.5, 0.0]\nyaw_deg = nan", "finite"),
            ("position = [3.0, 0.0]", "outside the workspace"),
            ("position = [-0.5, 0.0]\nz = 2.0", "z ="),
            ("position = [-0.5, 0.0]\nz = -0.1", "z ="),
        ] {
            let e = load(&file(body)).unwrap_err().to_string();
            assert!(e.contains(what) && e.contains("t.toml"), "{body}: {e}");
        }
        assert!(load("name = \"empty\"\nobject = []\n").is_err());
    }

    #[test]
    fn shipped_arrangements_load_and_stay_in_the_workspace() {
        let cfg = PushGraspSimConfig::default();
        // The test set, and the held-out set that no default is chosen on.
        for (set, at_least) in [("push-grasp", 10), ("push-grasp-holdout", 8)] {
            let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../../scenarios")
                .join(set);
            let mut n = 0;
            for entry in std::fs::read_dir(&dir).unwrap() {
                let path = entry.unwrap().path();
                if path.extension().is_none_or(|e| e != "toml") {
                    continue;
                }
                n += 1;
                let s = Scenario::load(&path, &cfg).unwrap();
                let Scenario::Fixed { objects, .. } = &s else {
                    panic!()
                };
                let scene = s.build(&cfg, 0);
                assert!(
                    scene.left.is_empty(),
                    "{}: blocks left the workspace",
                    path.display()
                );
                assert_eq!(scene.objects.len(), objects.len());
                assert!(!scene.unstable(), "{}", path.display());
            }
            assert!(n >= at_least, "only {n} arrangements in scenarios/{set}");
        }
    }
}
