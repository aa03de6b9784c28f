//! The weight broadcast both roles share: the learner publishes each new version on
//! `weights/<task>` and answers `WeightsRequest` queries with the latest; actors keep
//! the newest version they have seen and swap it in between actions.

use crate::wire::{WeightsAnnounce, WeightsRequest};
use crate::{Bus, BusError, Subscription, Task};
use serde_bytes::ByteBuf;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

type Latest = Arc<Mutex<Option<Arc<WeightsAnnounce>>>>;

fn lock(l: &Latest) -> MutexGuard<'_, Option<Arc<WeightsAnnounce>>> {
    l.lock().unwrap_or_else(|p| p.into_inner())
}

/// Keeps `w` if it is newer than what `l` holds (broadcasts and replies may cross).
fn keep_newer(l: &Latest, w: WeightsAnnounce) {
    let mut g = lock(l);
    if g.as_ref().is_none_or(|old| old.version < w.version) {
        *g = Some(Arc::new(w));
    }
}

/// Learner side.
pub struct WeightsPublisher {
    bus: Bus,
    task: Task,
    key: String,
    latest: Latest,
    _serve: Subscription,
}

impl WeightsPublisher {
    pub fn new(bus: &Bus, task: Task) -> Result<Self, BusError> {
        let latest: Latest = Arc::default();
        let l = latest.clone();
        let key = bus.keys().weights(task);
        let serve = bus.serve::<WeightsRequest, _>(&key, move |env, responder| {
            if env.body.task != task {
                responder.reply_err("request names another task");
                return;
            }
            match lock(&l).clone() {
                Some(w) => responder.reply(&*w),
                None => responder.reply_err("no weights published yet"),
            }
        })?;
        Ok(Self {
            bus: bus.clone(),
            task,
            key,
            latest,
            _serve: serve,
        })
    }

    /// Publishes `weights` (safetensors bytes) as `version`.
    pub fn publish(
        &self,
        version: u64,
        updates: u64,
        network: &str,
        weights: Vec<u8>,
    ) -> Result<(), BusError> {
        let w = Arc::new(WeightsAnnounce {
            task: self.task,
            version,
            updates,
            network: network.into(),
            weights: ByteBuf::from(weights),
        });
        *lock(&self.latest) = Some(w.clone());
        self.bus.put(&self.key, version, version, &*w)
    }
}

/// Actor side: the newest weights seen, from broadcasts or a query.
pub struct WeightsReceiver {
    bus: Bus,
    task: Task,
    key: String,
    latest: Latest,
    _sub: Subscription,
}

impl WeightsReceiver {
    pub fn new(bus: &Bus, task: Task) -> Result<Self, BusError> {
        let latest: Latest = Arc::default();
        let l = latest.clone();
        let key = bus.keys().weights(task);
        let sub = bus.subscribe::<WeightsAnnounce, _>(&key, move |env| {
            if env.body.task == task {
                keep_newer(&l, env.body);
            }
        })?;
        Ok(Self {
            bus: bus.clone(),
            task,
            key,
            latest,
            _sub: sub,
        })
    }

    /// Asks the learner for its latest weights (a new actor does this once).
    pub fn fetch(&self, timeout: Duration) -> Result<(), BusError> {
        let env = self.bus.query::<_, WeightsAnnounce>(
            &self.key,
            &WeightsRequest { task: self.task },
            timeout,
        )?;
        keep_newer(&self.latest, env.body);
        Ok(())
    }

    /// The newest weights if their version is above `current`.
    pub fn newer_than(&self, current: u64) -> Option<Arc<WeightsAnnounce>> {
        lock(&self.latest)
            .as_ref()
            .filter(|w| w.version > current)
            .cloned()
    }
}
