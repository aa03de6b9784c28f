//! The push-grasp environment for Python.

use crate::{config, lock, runtime};
use armada_core::config::PushGraspSimConfig;
use armada_core::wire::Primitive;
use armada_envs::tasks::push_grasp::{Outcome, PgAction, PushGraspEnv, Scenario};
use numpy::{IntoPyArray, PyArray2, PyArray3, PyArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::Path;
use std::sync::Mutex;

/// The colour (rows × cols × 3, uint8) and depth (rows × cols, float32, metres above the
/// table; 0 where the camera saw nothing) heightmaps.
type Views<'py> = (Bound<'py, PyArray3<u8>>, Bound<'py, PyArray2<f32>>);

/// One push-grasp scene (`armada.PushGraspEnv` wraps it). `scenario`: a preset file
/// (`.txt` or `.toml`), else `objects` blocks dropped at random (`novel`: the novel
/// shapes; `training`: with the training scenes' structured arrangements).
#[pyclass(module = "armada._native")]
pub struct PushGraspCore {
    env: Mutex<PushGraspEnv>,
    cfg: PushGraspSimConfig,
}

impl PushGraspCore {
    fn views<'py>(&self, py: Python<'py>) -> PyResult<Views<'py>> {
        let (colour, depth, rows, cols) = {
            let env = lock(&self.env)?;
            let h = env.observe();
            // Cells the camera did not see are 0, as in the heightmaps actors send.
            (h.colour.clone(), h.valid_heights(), h.rows, h.cols)
        };
        let colour = colour.into_pyarray(py).reshape([rows, cols, 3])?;
        let depth = depth.into_pyarray(py).reshape([rows, cols])?;
        Ok((colour, depth))
    }
}

#[pymethods]
impl PushGraspCore {
    // The arguments are the Python constructor's keywords.
    #[allow(clippy::too_many_arguments)]
    #[new]
    #[pyo3(signature = (overrides = vec![], config_file = None, scenario = None, objects = None, novel = false, training = false, seed = 0))]
    fn new(
        py: Python<'_>,
        overrides: Vec<String>,
        config_file: Option<&str>,
        scenario: Option<&str>,
        objects: Option<usize>,
        novel: bool,
        training: bool,
        seed: u64,
    ) -> PyResult<Self> {
        let cfg = config::load(config_file, &overrides)?.sim.push_grasp;
        let count = objects.unwrap_or(cfg.num_objects);
        if count == 0 || count > armada_envs::tasks::push_grasp::scenario::MAX_OBJECTS {
            return Err(PyValueError::new_err(format!(
                "objects must be 1..={}, not {count}",
                armada_envs::tasks::push_grasp::scenario::MAX_OBJECTS
            )));
        }
        let scenario = match scenario {
            Some(path) => Scenario::load(Path::new(path), &cfg)
                .map_err(|e| PyValueError::new_err(e.to_string()))?,
            None if training => Scenario::training(&cfg, count),
            None => Scenario::Random { count, novel },
        };
        let c = cfg.clone();
        let env = py
            .detach(move || PushGraspEnv::new(&c, scenario, seed))
            .map_err(runtime)?;
        Ok(Self {
            env: Mutex::new(env),
            cfg,
        })
    }

    /// (rows, cols) of the heightmaps.
    #[getter]
    fn shape(&self) -> (usize, usize) {
        self.cfg.heightmap_shape()
    }

    /// Rotations of the action space (θ = k · 360° / n).
    #[getter]
    fn rotations(&self) -> usize {
        self.cfg.num_rotations as usize
    }

    /// A new scene from the scenario with `seed`; returns the heightmaps.
    fn reset<'py>(&mut self, py: Python<'py>, seed: u64) -> PyResult<Views<'py>> {
        {
            let mut guard = lock(&self.env)?;
            let env = &mut *guard;
            py.detach(|| env.reset(seed)).map_err(runtime)?;
        }
        self.views(py)
    }

    /// The heightmaps now.
    fn observe<'py>(&self, py: Python<'py>) -> PyResult<Views<'py>> {
        self.views(py)
    }

    /// Executes one primitive (0 push, 1 grasp) at `rotation`, `row`, `col`. Returns the
    /// heightmaps, the reward, terminated (no block left), truncated (too many actions
    /// without change: docs/reference.md §10) and an info dict.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        primitive: u8,
        rotation: u32,
        row: usize,
        col: usize,
    ) -> PyResult<(Views<'py>, f32, bool, bool, Bound<'py, PyDict>)> {
        let primitive = match primitive {
            0 => Primitive::Push,
            1 => Primitive::Grasp,
            p => {
                return Err(PyValueError::new_err(format!(
                    "primitive must be 0 (push) or 1 (grasp), not {p}"
                )));
            }
        };
        let action = PgAction {
            primitive,
            rotation,
            row,
            col,
        };
        let outcome: Outcome = {
            let mut guard = lock(&self.env)?;
            let env = &mut *guard;
            py.detach(|| env.step(&action))
                .map_err(|e| PyValueError::new_err(e.to_string()))?
        };
        let info = PyDict::new(py);
        info.set_item("grasp_success", outcome.grasp_success)?;
        info.set_item("change", outcome.change)?;
        info.set_item("objects_left", outcome.objects_left)?;
        info.set_item("left_workspace", outcome.left_workspace.len())?;
        info.set_item("restarted", outcome.restarted)?;
        info.set_item("note", outcome.note)?;
        let views = self.views(py)?;
        let (terminated, truncated) = (outcome.terminal(), outcome.truncated());
        Ok((views, outcome.reward, terminated, truncated, info))
    }
}
