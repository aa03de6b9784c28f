//! Configuration from Python: `--set`-style overrides on the defaults (or on a TOML file).

use armada_core::config::{Config, ObjectSource, PickPlaceSimConfig};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use std::path::Path;

/// The configuration of `path` (or the defaults) with `overrides` (`KEY=VALUE`, TOML
/// values) applied and validated; a bad key or value is a `ValueError` naming it.
pub fn load(path: Option<&str>, overrides: &[String]) -> PyResult<Config> {
    Config::load(path.map(Path::new), overrides).map_err(|e| PyValueError::new_err(e.to_string()))
}

/// The pick-place scene of [`load`]'s configuration. The learned detector is refused:
/// this module builds no network code, and an environment without the detector would
/// find no objects.
pub fn load_pick_place(path: Option<&str>, overrides: &[String]) -> PyResult<PickPlaceSimConfig> {
    let cfg = load(path, overrides)?.sim.pick_place;
    if cfg.object_source == ObjectSource::Detector {
        return Err(PyValueError::new_err(
            "sim.pick-place.object_source = \"detector\" is not available from Python (the \
             module builds no network code); use \"stereo\" or \"ground-truth\"",
        ));
    }
    Ok(cfg)
}

/// The default configuration as TOML text (every key and its default).
#[pyfunction]
pub fn default_config() -> String {
    Config::default().to_toml()
}
