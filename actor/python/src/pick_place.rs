//! The pick-place environment for Python.

use crate::{config, lock};
use armada_core::config::{PickPlaceMode, PickPlaceSimConfig};
use armada_envs::sim::Camera;
use armada_envs::tasks::pick_place::env::stereo_cameras;
use armada_envs::tasks::pick_place::{ACTION_DIM, PickPlaceEnv, PpObservation, StepInfo};
use numpy::{IntoPyArray, PyArray1, PyArray3, PyArrayMethods, PyReadonlyArray1};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::sync::Mutex;

/// The policy image (side × side × 3, uint8) and the state (26, float32).
type Views<'py> = (Bound<'py, PyArray3<u8>>, Bound<'py, PyArray1<f32>>);

/// One pick-place scene (`armada.PickPlaceEnv` wraps it).
#[pyclass(module = "armada._native")]
pub struct PickPlaceCore {
    env: Mutex<PickPlaceEnv>,
    cfg: PickPlaceSimConfig,
    /// The first stereo camera, for `render`.
    view: Camera,
}

impl PickPlaceCore {
    fn views<'py>(&self, py: Python<'py>, obs: PpObservation) -> PyResult<Views<'py>> {
        let side = self.cfg.image_size as usize;
        let image = obs.image.into_pyarray(py).reshape([side, side, 3])?;
        let state = obs.state.to_vec().into_pyarray(py);
        Ok((image, state))
    }
}

#[pymethods]
impl PickPlaceCore {
    #[new]
    #[pyo3(signature = (overrides = vec![], config_file = None, seed = 0))]
    fn new(
        py: Python<'_>,
        overrides: Vec<String>,
        config_file: Option<&str>,
        seed: u64,
    ) -> PyResult<Self> {
        let cfg = config::load_pick_place(config_file, &overrides)?;
        let c = cfg.clone();
        let env = py.detach(move || config::pick_place_env(&c, seed))?;
        let [view, _] = stereo_cameras(&cfg);
        Ok(Self {
            env: Mutex::new(env),
            cfg,
            view,
        })
    }

    /// Side of the square policy image.
    #[getter]
    fn image_size(&self) -> usize {
        self.cfg.image_size as usize
    }

    /// "hybrid" or "pure".
    #[getter]
    fn mode(&self) -> &'static str {
        match self.cfg.mode {
            PickPlaceMode::Hybrid => "hybrid",
            PickPlaceMode::Pure => "pure",
        }
    }

    /// Objects per episode.
    #[getter]
    fn num_objects(&self) -> usize {
        self.cfg.num_objects
    }

    /// A new episode from `seed`; returns (image, state).
    fn reset<'py>(&mut self, py: Python<'py>, seed: u64) -> PyResult<Views<'py>> {
        let obs = {
            let mut guard = lock(&self.env)?;
            let env = &mut *guard;
            py.detach(|| env.reset(seed))
        };
        self.views(py, obs)
    }

    /// One environment step (7 numbers in [-1, 1]: hand motion, rotation, gripper).
    /// Returns (image, state), the reward, terminated, truncated and an info dict.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: PyReadonlyArray1<'py, f32>,
    ) -> PyResult<(Views<'py>, f64, bool, bool, Bound<'py, PyDict>)> {
        let a = action.as_slice()?;
        let a: [f32; ACTION_DIM] = a.try_into().map_err(|_| {
            PyValueError::new_err(format!(
                "an action is {ACTION_DIM} numbers, not {}",
                a.len()
            ))
        })?;
        if a.iter().any(|x| !x.is_finite()) {
            return Err(PyValueError::new_err("the action holds NaN or infinity"));
        }
        let a = a.map(|x| x.clamp(-1.0, 1.0));
        let step = {
            let mut guard = lock(&self.env)?;
            let env = &mut *guard;
            py.detach(|| env.step(&a))
        };
        let truncated = step.truncated();
        let terminated = step.done && !truncated;
        let info = info_dict(py, &step.info)?;
        let views = self.views(py, step.observation)?;
        Ok((views, step.reward, terminated, truncated, info))
    }

    /// The scripted expert's action now (the demonstrations of `armada train`).
    fn expert_action<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let a = {
            let mut guard = lock(&self.env)?;
            let env = &mut *guard;
            py.detach(|| env.expert_action())
        };
        Ok(a.to_vec().into_pyarray(py))
    }

    /// An RGB picture of the scene from the first stereo camera (height × width × 3).
    fn render<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<u8>>> {
        let frame = {
            let guard = lock(&self.env)?;
            let (scene, view) = (&guard.scene, &self.view);
            let mut rng = ChaCha8Rng::seed_from_u64(0);
            py.detach(|| view.render(scene, 0.0, &mut rng))
        };
        let (h, w) = (frame.height as usize, frame.width as usize);
        frame.colour.into_pyarray(py).reshape([h, w, 3])
    }
}

/// A step's info as a dict (`is_success`: Gymnasium's name for success).
pub fn info_dict<'py>(py: Python<'py>, i: &StepInfo) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (key, field) in INFO_FIELDS {
        match field {
            InfoField::Int(get) => d.set_item(key, get(i))?,
            InfoField::Float(get) => d.set_item(key, get(i))?,
            InfoField::Flag(get) => d.set_item(key, get(i))?,
        }
    }
    Ok(d)
}

/// How one key of a step's info dict is read from a [`StepInfo`].
#[derive(Clone, Copy)]
pub enum InfoField {
    Int(fn(&StepInfo) -> i64),
    Float(fn(&StepInfo) -> f64),
    Flag(fn(&StepInfo) -> bool),
}

/// The keys of a step's info, in order: the single env's dict and the vector env's
/// arrays both read them from here.
pub const INFO_FIELDS: [(&str, InfoField); 10] = [
    ("stage", InfoField::Int(|i| i.stage as i64)),
    ("max_stage", InfoField::Int(|i| i.max_stage as i64)),
    ("is_success", InfoField::Flag(|i| i.success)),
    ("grasps", InfoField::Int(|i| i.grasps as i64)),
    ("delivered", InfoField::Int(|i| i.delivered as i64)),
    ("lost", InfoField::Int(|i| i.lost as i64)),
    ("lift_height", InfoField::Float(|i| i.lift_height)),
    ("steps", InfoField::Int(|i| i.steps as i64)),
    (
        "scripted_steps",
        InfoField::Int(|i| i.scripted_steps as i64),
    ),
    ("unstable", InfoField::Flag(|i| i.unstable)),
];
