//! A camera's background: what each pixel's ray hits among the fixed colliders (table,
//! trays), kept from one frame to the next. Cameras here do not move and fixed bodies
//! rarely do, so a frame only casts its rays against the moving pieces (blocks, arm,
//! gripper), each no farther than the background hit. The background is rebuilt
//! whenever its key changes: the camera, the rendered region or any fixed piece.

use super::ray_scene::RayScene;
use rapier3d::prelude::*;
use std::sync::{Arc, Mutex};

/// A ray's nearest hit: collider, time of impact, outward normal.
pub(crate) type Hit = (ColliderHandle, f32, Vector);

/// The fixed pieces' hits of one region of one camera.
pub(crate) struct Background {
    key: Vec<u32>,
    /// [u0, u1, v0, v1], clamped to the image.
    region: [usize; 4],
    hits: Vec<Option<Hit>>,
}

impl Background {
    /// The fixed pieces' hit at pixel (u, v) of the region.
    pub(crate) fn at(&self, u: usize, v: usize) -> Option<Hit> {
        let [u0, u1, v0, _] = self.region;
        self.hits[(v - v0) * (u1 - u0) + (u - u0)]
    }
}

/// The last background a camera rendered (empty until its first frame). A clone starts
/// from the same one; it never takes part in a camera's equality.
#[derive(Default)]
pub struct BackgroundCache(Mutex<Option<Arc<Background>>>);

impl BackgroundCache {
    /// The background of `key`, from the cache or built by `build` (which returns the
    /// hits of `region`, row by row) and kept.
    pub(crate) fn get_or_build(
        &self,
        key: Vec<u32>,
        region: [usize; 4],
        build: impl FnOnce() -> Vec<Option<Hit>>,
    ) -> Arc<Background> {
        if let Some(bg) = self.lock().as_ref()
            && bg.key == key
            && bg.region == region
        {
            return bg.clone();
        }
        let bg = Arc::new(Background {
            key,
            region,
            hits: build(),
        });
        *self.lock() = Some(bg.clone());
        bg
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Option<Arc<Background>>> {
        self.0.lock().unwrap_or_else(|p| p.into_inner())
    }
}

impl Clone for BackgroundCache {
    fn clone(&self) -> Self {
        Self(Mutex::new(self.lock().clone()))
    }
}

impl PartialEq for BackgroundCache {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

impl std::fmt::Debug for BackgroundCache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let held = self.lock().as_ref().map_or(0, |b| b.hits.len());
        write!(f, "BackgroundCache({held} pixels)")
    }
}

/// The key of a camera's background: its intrinsics, pose and the fixed pieces.
pub(crate) fn key(intrinsics: [f32; 4], size: [u32; 2], pose: &Pose, rays: &RayScene) -> Vec<u32> {
    let mut key: Vec<u32> = intrinsics.map(f32::to_bits).to_vec();
    key.extend(size);
    key.extend(pose.translation.to_array().map(f32::to_bits));
    key.extend(pose.rotation.to_array().map(f32::to_bits));
    key.extend(rays.fixed_key());
    key
}
