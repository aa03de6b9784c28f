//! N pick-place scenes stepped together, one Rust thread per core, the GIL released.

use crate::pick_place::{INFO_FIELDS, InfoField};
use crate::{config, lock};
use armada_core::config::PickPlaceSimConfig;
use armada_envs::tasks::pick_place::{
    ACTION_DIM, PickPlaceEnv, PpObservation, PpStep, STATE_DIM, StepInfo,
};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArray4, PyArrayMethods, PyReadonlyArray2,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rayon::prelude::*;
use std::panic::AssertUnwindSafe;
use std::sync::Mutex;

/// Images (n, side, side, 3) and states (n, 26).
type Observations<'py> = (Bound<'py, PyArray4<u8>>, Bound<'py, PyArray2<f32>>);

/// Images (n, side, side, 3), states (n, 26), rewards, terminated, truncated, and the
/// infos as one array per key.
type Batch<'py> = (
    Bound<'py, PyArray4<u8>>,
    Bound<'py, PyArray2<f32>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyDict>,
);

/// The scenes' step infos as one array per key of [`INFO_FIELDS`], in scene order
/// (Gymnasium's vector convention): integers as int64 and flags as bool, as `np.array`
/// would make them of the scenes' dicts.
fn info_arrays<'py>(py: Python<'py>, infos: &[&StepInfo]) -> PyResult<Bound<'py, PyDict>> {
    fn column<'py, T: numpy::Element>(
        py: Python<'py>,
        infos: &[&StepInfo],
        get: fn(&StepInfo) -> T,
    ) -> Bound<'py, PyArray1<T>> {
        infos
            .iter()
            .map(|i| get(i))
            .collect::<Vec<T>>()
            .into_pyarray(py)
    }
    let d = PyDict::new(py);
    for (key, field) in INFO_FIELDS {
        match field {
            InfoField::Int(get) => d.set_item(key, column(py, infos, get))?,
            InfoField::Float(get) => d.set_item(key, column(py, infos, get))?,
            InfoField::Flag(get) => d.set_item(key, column(py, infos, get))?,
        }
    }
    Ok(d)
}

/// `n` pick-place scenes (`armada.vector.PickPlaceVectorEnv` wraps it). A scene whose
/// episode ended is reset by the next `step`, which returns its first observation
/// (reward 0, neither terminated nor truncated): Gymnasium's next-step autoreset.
#[pyclass(module = "armada._native")]
pub struct PickPlaceVecCore {
    envs: Vec<Mutex<PickPlaceEnv>>,
    cfg: PickPlaceSimConfig,
    /// Scenes whose last step ended their episode.
    ended: Vec<bool>,
    /// Seed of each scene's next reset.
    next_seed: Vec<u64>,
    /// The threads that step the scenes.
    pool: rayon::ThreadPool,
}

impl PickPlaceVecCore {
    /// `f(i, scene i)` for every scene, the GIL released, on the scenes' own thread pool
    /// (one thread per core, at most one per scene, kept for the life of the vector
    /// env). Threads that live across steps keep their allocator caches (a thread
    /// spawned for every step starts each one with empty ones), and the camera's rows
    /// run on the same pool, so a scene that resets or meets many contacts holds up
    /// no thread while the others idle.
    fn on_threads<R: Send>(
        &self,
        py: Python<'_>,
        f: impl Fn(usize, &mut PickPlaceEnv) -> R + Sync,
    ) -> PyResult<Vec<R>> {
        let mut guards = self.envs.iter().map(lock).collect::<PyResult<Vec<_>>>()?;
        let mut envs: Vec<&mut PickPlaceEnv> = guards.iter_mut().map(|g| &mut **g).collect();
        let stepped: Vec<Option<R>> = py.detach(|| {
            self.pool.install(|| {
                envs.par_iter_mut()
                    .enumerate()
                    .map(|(i, env)| std::panic::catch_unwind(AssertUnwindSafe(|| f(i, env))).ok())
                    .collect()
            })
        });
        stepped
            .into_iter()
            .map(|r| r.ok_or_else(|| PyRuntimeError::new_err("an environment panicked")))
            .collect()
    }

    /// The scenes' observations as one image array and one state array.
    fn stack<'a, 'py>(
        &self,
        py: Python<'py>,
        obs: impl ExactSizeIterator<Item = &'a PpObservation>,
    ) -> PyResult<Observations<'py>> {
        let (n, side) = (obs.len(), self.cfg.image_size as usize);
        let mut images = Vec::with_capacity(n * side * side * 3);
        let mut states = Vec::with_capacity(n * STATE_DIM);
        for o in obs {
            images.extend_from_slice(&o.image);
            states.extend_from_slice(&o.state);
        }
        Ok((
            images.into_pyarray(py).reshape([n, side, side, 3])?,
            states.into_pyarray(py).reshape([n, STATE_DIM])?,
        ))
    }
}

#[pymethods]
impl PickPlaceVecCore {
    #[new]
    #[pyo3(signature = (n, overrides = vec![], config_file = None))]
    fn new(n: usize, overrides: Vec<String>, config_file: Option<&str>) -> PyResult<Self> {
        if !(1..=1024).contains(&n) {
            return Err(PyValueError::new_err(format!(
                "n must be 1..=1024, not {n}"
            )));
        }
        let cfg = config::load_pick_place(config_file, &overrides)?;
        let envs = (0..n)
            .map(|i| config::pick_place_env(&cfg, i as u64).map(Mutex::new))
            .collect::<PyResult<_>>()?;
        let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(cores.min(n))
            .thread_name(|i| format!("armada-vector-{i}"))
            .build()
            .map_err(|e| PyRuntimeError::new_err(format!("cannot start the scene threads: {e}")))?;
        Ok(Self {
            envs,
            cfg,
            ended: vec![false; n],
            next_seed: vec![0; n],
            pool,
        })
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.envs.len()
    }

    #[getter]
    fn image_size(&self) -> usize {
        self.cfg.image_size as usize
    }

    /// Resets every scene, scene i with `seeds[i]`; returns (images, states).
    fn reset<'py>(&mut self, py: Python<'py>, seeds: Vec<u64>) -> PyResult<Observations<'py>> {
        if seeds.len() != self.envs.len() {
            return Err(PyValueError::new_err(format!(
                "{} seeds for {} environments",
                seeds.len(),
                self.envs.len()
            )));
        }
        let obs = self.on_threads(py, |i, env| env.reset(seeds[i]))?;
        self.ended.iter_mut().for_each(|e| *e = false);
        // Later autoresets continue each scene's own seed sequence.
        self.next_seed = seeds.iter().map(|s| s.wrapping_add(1_000_003)).collect();
        self.stack(py, obs.iter())
    }

    /// One step of every scene with `actions` (n × 7).
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray2<'py, f32>,
    ) -> PyResult<Batch<'py>> {
        let n = self.envs.len();
        let shape = actions.shape();
        if shape != [n, ACTION_DIM] {
            return Err(PyValueError::new_err(format!(
                "actions must be {n} x {ACTION_DIM}, not {shape:?}"
            )));
        }
        let flat = actions.as_slice()?;
        if flat.iter().any(|x| !x.is_finite()) {
            return Err(PyValueError::new_err("the actions hold NaN or infinity"));
        }
        let acts: Vec<[f32; ACTION_DIM]> = flat
            .chunks_exact(ACTION_DIM)
            .map(|c| std::array::from_fn(|j| c[j].clamp(-1.0, 1.0)))
            .collect();
        let resets: Vec<Option<u64>> = self
            .ended
            .iter()
            .zip(&self.next_seed)
            .map(|(&e, &s)| e.then_some(s))
            .collect();
        let steps = self.on_threads(py, |i, env| match resets[i] {
            Some(seed) => PpStep {
                observation: env.reset(seed),
                reward: 0.0,
                done: false,
                info: env.info(),
            },
            None => env.step(&acts[i]),
        })?;
        let (mut rewards, mut terminated, mut truncated) = (vec![], vec![], vec![]);
        for (i, st) in steps.iter().enumerate() {
            rewards.push(st.reward);
            terminated.push(st.done && !st.truncated());
            truncated.push(st.truncated());
            if resets[i].is_some() {
                self.next_seed[i] = self.next_seed[i].wrapping_add(1);
            }
            self.ended[i] = st.done;
        }
        let infos = info_arrays(py, &steps.iter().map(|s| &s.info).collect::<Vec<_>>())?;
        let (images, states) = self.stack(py, steps.iter().map(|s| &s.observation))?;
        Ok((
            images,
            states,
            rewards.into_pyarray(py),
            terminated.into_pyarray(py),
            truncated.into_pyarray(py),
            infos,
        ))
    }
}
