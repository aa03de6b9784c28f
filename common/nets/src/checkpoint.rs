//! Checkpoints: `checkpoints/<updates>/{model,optimizer}.safetensors` + `meta.json`,
//! written into a temporary folder and renamed into place, so a crash leaves either the
//! old or the new checkpoint and never half of one. `checkpoints/latest` names the
//! newest (also replaced by rename). Loading checks every tensor's name, shape and
//! finiteness and names the file and the tensor when something is wrong.

use candle_core::{Device, Tensor, Var};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum CheckpointError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{origin}: not a valid safetensors file: {reason}")]
    Corrupt { origin: String, reason: String },
    #[error("{origin}: tensor `{tensor}`: {reason}")]
    Mismatch {
        origin: String,
        tensor: String,
        reason: String,
    },
    #[error("{origin}: {reason}")]
    Meta { origin: String, reason: String },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io {
        path: path.to_owned(),
        source,
    }
}

/// What `meta.json` records.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointMeta {
    pub task: String,
    /// Network configuration name (`compact`, `reference`, ...).
    pub network: String,
    /// Learner updates done.
    pub updates: u64,
    /// Weights version last broadcast.
    pub version: u64,
    /// Role-specific counters (ε step, environment steps, ...).
    #[serde(default)]
    pub counters: BTreeMap<String, f64>,
}

/// A loaded or to-be-saved checkpoint.
#[derive(Debug, Clone)]
pub struct Checkpoint {
    pub meta: CheckpointMeta,
    pub model: BTreeMap<String, Tensor>,
    pub optimizer: BTreeMap<String, Tensor>,
}

/// Serialises named tensors as safetensors bytes (weights broadcast, checkpoints).
pub fn to_bytes(tensors: &BTreeMap<String, Tensor>) -> Result<Vec<u8>, CheckpointError> {
    let map: HashMap<&String, &Tensor> = tensors.iter().collect();
    safetensors::serialize(map, None).map_err(|e| CheckpointError::Corrupt {
        origin: "serialise".into(),
        reason: e.to_string(),
    })
}

/// Parses safetensors bytes; `origin` names the source in errors.
pub fn from_bytes(bytes: &[u8], origin: &str) -> Result<BTreeMap<String, Tensor>, CheckpointError> {
    let map = candle_core::safetensors::load_buffer(bytes, &Device::Cpu).map_err(|e| {
        CheckpointError::Corrupt {
            origin: origin.into(),
            reason: e.to_string(),
        }
    })?;
    Ok(map.into_iter().collect())
}

/// The names, shapes and dtypes of a network's variables: what a checkpoint or a
/// weight broadcast must hold. Plain data, so it can check bytes on any thread.
#[derive(Debug, Clone, PartialEq)]
pub struct Layout(Vec<(String, Vec<usize>, candle_core::DType)>);

impl Layout {
    pub fn of(vars: &[(String, Var)]) -> Self {
        Self(
            vars.iter()
                .map(|(n, v)| (n.clone(), v.dims().to_vec(), v.dtype()))
                .collect(),
        )
    }

    /// Checks that `tensors` name exactly these tensors, with these shapes and dtypes,
    /// and that every value is finite.
    pub fn check(
        &self,
        tensors: &BTreeMap<String, Tensor>,
        origin: &str,
    ) -> Result<(), CheckpointError> {
        let mismatch = |tensor: &str, reason: String| CheckpointError::Mismatch {
            origin: origin.into(),
            tensor: tensor.into(),
            reason,
        };
        for (name, dims, dtype) in &self.0 {
            let t = tensors
                .get(name)
                .ok_or_else(|| mismatch(name, "missing".into()))?;
            if t.dims() != dims.as_slice() {
                return Err(mismatch(
                    name,
                    format!("shape {:?}, the network expects {dims:?}", t.dims()),
                ));
            }
            if t.dtype() != *dtype {
                return Err(mismatch(
                    name,
                    format!("dtype {:?}, expected {dtype:?}", t.dtype()),
                ));
            }
            let finite = t
                .flatten_all()
                .and_then(|f| f.to_dtype(candle_core::DType::F32))
                .and_then(|f| f.to_vec1::<f32>())
                .map(|v| v.iter().all(|x| x.is_finite()))
                .unwrap_or(false);
            if !finite {
                return Err(mismatch(name, "holds a non-finite value".into()));
            }
        }
        if let Some(extra) = tensors
            .keys()
            .find(|k| !self.0.iter().any(|(n, ..)| n == *k))
        {
            return Err(mismatch(extra, "not a tensor of this network".into()));
        }
        Ok(())
    }

    /// Checks safetensors `bytes` against this layout.
    pub fn check_bytes(&self, bytes: &[u8], origin: &str) -> Result<(), CheckpointError> {
        self.check(&from_bytes(bytes, origin)?, origin)
    }
}

/// Copies `tensors` into `vars` after checking that both name the same tensors with the
/// same shapes and that every value is finite. Nothing is assigned unless all pass.
pub fn assign(
    vars: &[(String, Var)],
    tensors: &BTreeMap<String, Tensor>,
    origin: &str,
) -> Result<(), CheckpointError> {
    Layout::of(vars).check(tensors, origin)?;
    set(vars, tensors, origin)
}

/// Copies `tensors` into `vars` without the value checks: for tensors that already
/// passed [`Layout::check`] (weight broadcasts, checked when they arrive). A missing
/// tensor or a shape mismatch is still an error.
pub fn set(
    vars: &[(String, Var)],
    tensors: &BTreeMap<String, Tensor>,
    origin: &str,
) -> Result<(), CheckpointError> {
    let mismatch = |tensor: &str, reason: String| CheckpointError::Mismatch {
        origin: origin.into(),
        tensor: tensor.into(),
        reason,
    };
    for (name, var) in vars {
        let t = tensors
            .get(name)
            .ok_or_else(|| mismatch(name, "missing".into()))?
            .to_device(var.device())
            .map_err(|e| mismatch(name, e.to_string()))?;
        var.set(&t).map_err(|e| mismatch(name, e.to_string()))?;
    }
    Ok(())
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    use std::io::Write;
    let mut f = std::fs::File::create(path).map_err(io(path))?;
    f.write_all(bytes).map_err(io(path))?;
    f.sync_all().map_err(io(path))
}

/// Where each part of a pick-place SAC checkpoint lives, defined once for the learner
/// that writes and restores it and for `armada eval`, which loads the actor: model
/// tensors under `actor/`, `critic/`, `target/` and `temperature/`; the optimizers'
/// moments under `actor/`, `critic/` and `alpha/`.
pub struct SacLayout;

impl SacLayout {
    pub const ACTOR: &'static str = "actor/";
    pub const CRITIC: &'static str = "critic/";
    pub const TARGET: &'static str = "target/";
    pub const TEMPERATURE: &'static str = "temperature/";
    /// The temperature's optimizer (in the optimizer file).
    pub const ALPHA: &'static str = "alpha/";
}

/// Adds `tensors` to `out` under `prefix` (a [`SacLayout`] part).
pub fn insert_part(
    out: &mut BTreeMap<String, Tensor>,
    prefix: &str,
    tensors: impl IntoIterator<Item = (String, Tensor)>,
) {
    for (k, v) in tensors {
        out.insert(format!("{prefix}{k}"), v);
    }
}

/// The tensors of `all` under `prefix`, with the prefix taken off their names.
pub fn part(all: &BTreeMap<String, Tensor>, prefix: &str) -> BTreeMap<String, Tensor> {
    all.iter()
        .filter_map(|(k, v)| k.strip_prefix(prefix).map(|k| (k.to_string(), v.clone())))
        .collect()
}

impl Checkpoint {
    /// Writes `<root>/<updates>/` atomically and points `<root>/latest` at it; keeps the
    /// newest `keep` checkpoints.
    pub fn save(&self, root: &Path, keep: usize) -> Result<PathBuf, CheckpointError> {
        std::fs::create_dir_all(root).map_err(io(root))?;
        let name = format!("{:09}", self.meta.updates);
        let tmp = root.join(format!(".{name}.tmp"));
        let _ = std::fs::remove_dir_all(&tmp);
        std::fs::create_dir_all(&tmp).map_err(io(&tmp))?;
        write_file(&tmp.join("model.safetensors"), &to_bytes(&self.model)?)?;
        write_file(
            &tmp.join("optimizer.safetensors"),
            &to_bytes(&self.optimizer)?,
        )?;
        let meta = serde_json::to_vec_pretty(&self.meta).expect("meta serialises");
        write_file(&tmp.join("meta.json"), &meta)?;
        let dst = root.join(&name);
        let _ = std::fs::remove_dir_all(&dst);
        std::fs::rename(&tmp, &dst).map_err(io(&dst))?;
        let latest_tmp = root.join(".latest.tmp");
        write_file(&latest_tmp, name.as_bytes())?;
        let latest = root.join("latest");
        std::fs::rename(&latest_tmp, &latest).map_err(io(&latest))?;
        // Prune old ones (names are zero-padded, so they sort by update count).
        let mut all: Vec<_> = std::fs::read_dir(root)
            .map_err(io(root))?
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.len() == 9 && n.bytes().all(|b| b.is_ascii_digit()))
            .collect();
        all.sort();
        for old in all.iter().take(all.len().saturating_sub(keep.max(1))) {
            let _ = std::fs::remove_dir_all(root.join(old));
        }
        Ok(dst)
    }

    /// Loads one checkpoint folder.
    pub fn load(dir: &Path) -> Result<Self, CheckpointError> {
        let meta_path = dir.join("meta.json");
        let meta_bytes = std::fs::read(&meta_path).map_err(io(&meta_path))?;
        let meta: CheckpointMeta =
            serde_json::from_slice(&meta_bytes).map_err(|e| CheckpointError::Meta {
                origin: meta_path.display().to_string(),
                reason: e.to_string(),
            })?;
        let read = |file: &str| -> Result<BTreeMap<String, Tensor>, CheckpointError> {
            let p = dir.join(file);
            let bytes = std::fs::read(&p).map_err(io(&p))?;
            from_bytes(&bytes, &p.display().to_string())
        };
        Ok(Self {
            meta,
            model: read("model.safetensors")?,
            optimizer: read("optimizer.safetensors")?,
        })
    }

    /// The folder `<root>/latest` points to, if any. `root` may also be a checkpoint
    /// folder itself (it holds `meta.json`).
    pub fn find(root: &Path) -> Result<Option<PathBuf>, CheckpointError> {
        if root.join("meta.json").is_file() {
            return Ok(Some(root.to_owned()));
        }
        let latest = root.join("latest");
        match std::fs::read_to_string(&latest) {
            Ok(name) => Ok(Some(root.join(name.trim()))),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(CheckpointError::Io {
                path: latest,
                source: e,
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vars() -> Vec<(String, Var)> {
        vec![
            ("a".into(), Var::new(&[1.0f32, 2.0], &Device::Cpu).unwrap()),
            (
                "b.weight".into(),
                Var::new(&[[3.0f32]], &Device::Cpu).unwrap(),
            ),
        ]
    }

    fn snapshot(v: &[(String, Var)]) -> BTreeMap<String, Tensor> {
        v.iter()
            .map(|(n, v)| (n.clone(), v.as_tensor().copy().unwrap()))
            .collect()
    }

    #[test]
    fn save_load_round_trip_and_pruning() {
        let dir = tempfile::tempdir().unwrap();
        let v = vars();
        for u in [10u64, 20, 30] {
            Checkpoint {
                meta: CheckpointMeta {
                    task: "push-grasp".into(),
                    network: "tiny".into(),
                    updates: u,
                    version: u / 10,
                    counters: BTreeMap::new(),
                },
                model: snapshot(&v),
                optimizer: BTreeMap::new(),
            }
            .save(dir.path(), 2)
            .unwrap();
        }
        let found = Checkpoint::find(dir.path()).unwrap().unwrap();
        let c = Checkpoint::load(&found).unwrap();
        assert_eq!(c.meta.updates, 30);
        assert!(!dir.path().join("000000010").exists(), "pruned");
        assert!(dir.path().join("000000020").exists());
        let w = vars();
        w[0].1
            .set(&Tensor::new(&[0.0f32, 0.0], &Device::Cpu).unwrap())
            .unwrap();
        assign(&w, &c.model, "t").unwrap();
        assert_eq!(w[0].1.to_vec1::<f32>().unwrap(), vec![1.0, 2.0]);
    }

    #[test]
    fn corrupt_and_mismatched_checkpoints_are_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let v = vars();
        let path = Checkpoint {
            meta: CheckpointMeta {
                task: "push-grasp".into(),
                network: "tiny".into(),
                updates: 1,
                version: 1,
                counters: BTreeMap::new(),
            },
            model: snapshot(&v),
            optimizer: BTreeMap::new(),
        }
        .save(dir.path(), 3)
        .unwrap();
        // Truncated model file.
        let model = path.join("model.safetensors");
        let bytes = std::fs::read(&model).unwrap();
        std::fs::write(&model, &bytes[..bytes.len() / 2]).unwrap();
        let e = Checkpoint::load(&path).unwrap_err().to_string();
        assert!(e.contains("model.safetensors"), "{e}");
        // Wrong shape names the tensor; nothing is assigned.
        let mut t = snapshot(&v);
        t.insert(
            "b.weight".into(),
            Tensor::new(&[[1.0f32, 2.0]], &Device::Cpu).unwrap(),
        );
        t.insert(
            "a".into(),
            Tensor::new(&[9.0f32, 9.0], &Device::Cpu).unwrap(),
        );
        let e = assign(&v, &t, "file.safetensors").unwrap_err().to_string();
        assert!(
            e.contains("b.weight") && e.contains("file.safetensors"),
            "{e}"
        );
        assert_eq!(v[0].1.to_vec1::<f32>().unwrap(), vec![1.0, 2.0]);
        // A missing tensor and a NaN are refused too.
        let mut t = snapshot(&v);
        t.remove("a");
        assert!(assign(&v, &t, "f").unwrap_err().to_string().contains("`a`"));
        let mut t = snapshot(&v);
        t.insert(
            "a".into(),
            Tensor::new(&[f32::NAN, 0.0], &Device::Cpu).unwrap(),
        );
        assert!(
            assign(&v, &t, "f")
                .unwrap_err()
                .to_string()
                .contains("non-finite")
        );
    }
}
