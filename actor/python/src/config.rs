//! Configuration from Python: `--set`-style overrides on the defaults (or on a TOML file).

use armada_core::config::{Config, PickPlaceSimConfig};
use armada_envs::tasks::pick_place::PickPlaceEnv;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use std::path::Path;

/// The configuration of `path` (or the defaults) with `overrides` (`KEY=VALUE`, TOML
/// values) applied and validated; a bad key or value is a `ValueError` naming it.
pub fn load(path: Option<&str>, overrides: &[String]) -> PyResult<Config> {
    Config::load(path.map(Path::new), overrides).map_err(|e| PyValueError::new_err(e.to_string()))
}

/// The pick-place scene of [`load`]'s configuration.
pub fn load_pick_place(path: Option<&str>, overrides: &[String]) -> PyResult<PickPlaceSimConfig> {
    Ok(load(path, overrides)?.sim.pick_place)
}

/// A pick-place environment of `cfg` with its object source ready: with
/// `object_source = "detector"` the learned detector of `detector_weights` (loaded once
/// per file and shared); a missing or bad weights file is a `ValueError` naming it.
pub fn pick_place_env(cfg: &PickPlaceSimConfig, seed: u64) -> PyResult<PickPlaceEnv> {
    armada_detector::pick_place_env(cfg, seed).map_err(PyValueError::new_err)
}

/// The default configuration as TOML text (every key and its default).
#[pyfunction]
pub fn default_config() -> String {
    Config::default().to_toml()
}
