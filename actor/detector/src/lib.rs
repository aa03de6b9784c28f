//! The learned pick-place detector in the environment: [`armada_nets::detector`]'s
//! network behind the environment's [`PointDetector`] trait, loaded once per weights
//! file and shared by every environment of the process. Its own crate so that the
//! actor and the Python package (which builds no transport) share it.

#![forbid(unsafe_code)]

use armada_core::config::{ObjectSource, PickPlaceSimConfig};
use armada_envs::sim::camera::RgbdFrame;
use armada_envs::tasks::pick_place::PickPlaceEnv;
use armada_envs::tasks::pick_place::perception::{ImagePoint, PointDetector};
use armada_nets::detector::{CentreNet, FrameRef};
use nalgebra::Vector2;
use std::collections::HashMap;
use std::path::Path;
use std::sync::{Arc, Mutex, OnceLock};

/// Detections below this score are dropped.
pub const SCORE_THRESHOLD: f32 = 0.3;

/// The centre-point network as a [`PointDetector`].
pub struct LearnedDetector {
    net: CentreNet,
}

impl LearnedDetector {
    /// Loads `detector.safetensors` as written by `armada detector train`.
    pub fn load(path: &Path) -> Result<Self, String> {
        let bytes = std::fs::read(path).map_err(|e| {
            format!(
                "cannot read the detector weights {} ({e}); train them with `armada detector train`",
                path.display()
            )
        })?;
        let net = armada_nets::detector::load(&bytes, &path.display().to_string())
            .map_err(|e| e.to_string())?;
        Ok(Self { net })
    }
}

/// A rendered frame as the network's input type.
pub fn frame_ref(frame: &RgbdFrame) -> FrameRef<'_> {
    FrameRef {
        width: frame.width as usize,
        height: frame.height as usize,
        colour: &frame.colour,
        depth: &frame.depth,
    }
}

impl PointDetector for LearnedDetector {
    fn points(&self, frame: &RgbdFrame) -> Vec<ImagePoint> {
        let found = self.net.detect(frame_ref(frame), SCORE_THRESHOLD);
        match found {
            Ok(dets) => dets
                .into_iter()
                .map(|d| ImagePoint {
                    point: Vector2::new(d.anchor[0] as f64, d.anchor[1] as f64),
                    bbox: d.bbox.map(|x| x as f64),
                    score: d.score as f64,
                })
                .collect(),
            Err(e) => {
                tracing::warn!("the detector failed on a frame: {e}");
                vec![]
            }
        }
    }
}

/// The detector of `path`, loaded on first use and shared afterwards.
pub fn shared(path: &str) -> Result<Arc<LearnedDetector>, String> {
    static LOADED: OnceLock<Mutex<HashMap<String, Arc<LearnedDetector>>>> = OnceLock::new();
    let mut map = LOADED
        .get_or_init(Default::default)
        .lock()
        .map_err(|_| "the detector cache is poisoned".to_string())?;
    if let Some(d) = map.get(path) {
        return Ok(d.clone());
    }
    let d = Arc::new(LearnedDetector::load(Path::new(path))?);
    map.insert(path.to_string(), d.clone());
    Ok(d)
}

/// A pick-place environment with its object source ready: with `object_source =
/// "detector"` the learned detector of `detector_weights` is loaded and set.
pub fn pick_place_env(cfg: &PickPlaceSimConfig, seed: u64) -> Result<PickPlaceEnv, String> {
    let mut env = PickPlaceEnv::new(cfg, seed);
    if cfg.object_source == ObjectSource::Detector {
        env.set_point_detector(shared(&cfg.detector_weights)?);
    }
    Ok(env)
}
