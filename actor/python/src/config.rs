//! Configuration from Python: `--set`-style overrides on the defaults (or on a TOML file).

use armada_core::config::Config;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use std::path::Path;

/// The configuration of `path` (or the defaults) with `overrides` (`KEY=VALUE`, TOML
/// values) applied and validated; a bad key or value is a `ValueError` naming it.
pub fn load(path: Option<&str>, overrides: &[String]) -> PyResult<Config> {
    Config::load(path.map(Path::new), overrides).map_err(|e| PyValueError::new_err(e.to_string()))
}

/// The default configuration as TOML text (every key and its default).
#[pyfunction]
pub fn default_config() -> String {
    Config::default().to_toml()
}
