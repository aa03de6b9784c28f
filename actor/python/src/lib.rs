//! `armada._native`: Armada's two environments for Python, wrapped by the pure-Python
//! Gymnasium classes of the `armada` package (`python/armada/`).
//!
//! - [`PushGraspCore`]: the push-grasp scene; observations are the colour and depth
//!   heightmaps, actions (primitive, rotation, row, column);
//! - [`PickPlaceCore`]: the pick-place scene; observations are the policy image and the
//!   26-d state, actions 7 numbers in [-1, 1];
//! - [`PickPlaceVecCore`]: N pick-place scenes stepped together, one thread per core.
//!
//! Observations leave Rust as NumPy arrays that own their buffers (copied once out of
//! the environment, never again on the Python side), and every physics step runs with
//! the GIL released. Configuration arrives as the
//! `--set` overrides of the command line (`"sim.pick-place.num_objects=3"`), checked by
//! the same validation as `armada --set`.

#![forbid(unsafe_code)]

mod config;
mod pick_place;
mod pick_place_vector;
mod push_grasp;

use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use std::sync::{Mutex, MutexGuard};

/// A failure inside the environment, as Python's `RuntimeError`.
fn runtime(e: impl std::fmt::Display) -> PyErr {
    PyRuntimeError::new_err(e.to_string())
}

/// The environment behind a core's lock; poisoned only if an earlier call panicked.
fn lock<T>(env: &Mutex<T>) -> PyResult<MutexGuard<'_, T>> {
    env.lock()
        .map_err(|_| runtime("the environment panicked in an earlier call"))
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<push_grasp::PushGraspCore>()?;
    m.add_class::<pick_place::PickPlaceCore>()?;
    m.add_class::<pick_place_vector::PickPlaceVecCore>()?;
    m.add_function(wrap_pyfunction!(config::default_config, m)?)?;
    m.add(
        "STATE_DIM",
        armada_envs::tasks::pick_place::state::STATE_DIM,
    )?;
    m.add(
        "ACTION_DIM",
        armada_envs::tasks::pick_place::state::ACTION_DIM,
    )?;
    Ok(())
}
