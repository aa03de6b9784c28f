//! The weight broadcast both roles share: the learner publishes each new version on
//! `weights/<task>` and answers `WeightsRequest` queries with the latest; actors keep
//! the newest version they have accepted and swap it in between actions.
//!
//! # Which announcements an actor accepts
//!
//! Anyone who can reach the bus can publish on `weights/<task>`, so a receiver keeps an
//! announcement only if all of these hold (anything else is counted in
//! `armada_messages_rejected_total{reason}` and changes nothing):
//!
//! 1. its sender is the run's learner: the header's sender id is
//!    `<LEARNER_ID>.<incarnation>` (reason `weights_sender`);
//! 2. it names this task and the network the actor runs, and its bytes decode to
//!    exactly that network's tensors, all finite (reason `weights_invalid`);
//! 3. its version is above the newest accepted one and at most
//!    [`MAX_VERSION_LEAD`] above it (reason `weights_version`). A broadcast further
//!    ahead is not taken: it only makes the receiver ask the learner's queryable for
//!    its latest weights ([`WeightsReceiver::resync`]), whose reply passes rules 1–2
//!    and may jump any distance. So one forged `version = u64::MAX` cannot freeze an
//!    actor, and an actor that missed many broadcasts catches up through the query.
//!
//! What this cannot stop without transport security: a peer that copies genuine
//! weights and re-announces them under the learner's sender id with a version a little
//! ahead. `deploy/secure/` (mutual TLS + access control: only the learner may publish
//! weights) closes that.

use crate::{Bus, BusError, Subscription};
use armada_core::wire::{Envelope, WeightsAnnounce, WeightsRequest};
use armada_core::{Metrics, Task};
use serde_bytes::ByteBuf;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// The process id of the learner on the bus (`alive/learner/<LEARNER_ID>`); its
/// weights carry the sender id `<LEARNER_ID>.<incarnation>`.
pub const LEARNER_ID: &str = "learner";

/// Largest version step a broadcast may take over the newest accepted version
/// (1 000 broadcasts: 5 000 updates at the default `learner.broadcast_every = 5`).
pub const MAX_VERSION_LEAD: u64 = 1_000;

/// Seconds between two re-fetches prompted by broadcasts too far ahead.
const RESYNC_EVERY: Duration = Duration::from_secs(5);

/// Checks an announcement's weights against the network the receiver runs.
pub type WeightsCheck = Arc<dyn Fn(&WeightsAnnounce) -> Result<(), String> + Send + Sync>;

#[derive(Default)]
struct State {
    latest: Option<Arc<WeightsAnnounce>>,
    /// A broadcast too far ahead was seen: ask the learner.
    resync_wanted: bool,
    last_resync: Option<Instant>,
}

type Shared = Arc<Mutex<State>>;

fn lock(l: &Shared) -> MutexGuard<'_, State> {
    l.lock().unwrap_or_else(|p| p.into_inner())
}

/// Whether `sender` (a header's sender id) is the run's learner.
pub fn from_learner(sender: &str) -> bool {
    sender.rsplit_once('.').is_some_and(|(id, incarnation)| {
        id == LEARNER_ID
            && !incarnation.is_empty()
            && incarnation.bytes().all(|b| b.is_ascii_digit())
    })
}

/// Learner side.
pub struct WeightsPublisher {
    bus: Bus,
    task: Task,
    key: String,
    latest: Arc<Mutex<Option<Arc<WeightsAnnounce>>>>,
    _serve: Subscription,
}

impl WeightsPublisher {
    pub fn new(bus: &Bus, task: Task) -> Result<Self, BusError> {
        let latest: Arc<Mutex<Option<Arc<WeightsAnnounce>>>> = Arc::default();
        let l = latest.clone();
        let key = bus.keys().weights(task);
        let serve = bus.serve::<WeightsRequest, _>(&key, move |env, responder| {
            if env.body.task != task {
                responder.reply_err("request names another task");
                return;
            }
            let w = l.lock().unwrap_or_else(|p| p.into_inner()).clone();
            match w {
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
        *self.latest.lock().unwrap_or_else(|p| p.into_inner()) = Some(w.clone());
        self.bus.put(&self.key, version, version, &*w)
    }
}

/// Actor side: the newest accepted weights, from broadcasts or a query.
pub struct WeightsReceiver {
    bus: Bus,
    task: Task,
    key: String,
    network: String,
    check: WeightsCheck,
    state: Shared,
    _sub: Subscription,
}

/// Why an announcement was not kept (the `reason` label).
fn refusal(
    env: &Envelope<WeightsAnnounce>,
    task: Task,
    network: &str,
    check: &WeightsCheck,
) -> Option<&'static str> {
    if !from_learner(&env.header.sender) {
        return Some("weights_sender");
    }
    let w = &env.body;
    if w.task != task || w.network != network {
        return Some("weights_invalid");
    }
    if let Err(e) = check(w) {
        tracing::debug!("refused weights v{}: {e}", w.version);
        return Some("weights_invalid");
    }
    None
}

impl WeightsReceiver {
    /// A receiver for `network` on `task`; `check` tells whether an announcement's
    /// bytes are that network's weights.
    pub fn new(
        bus: &Bus,
        task: Task,
        network: &str,
        check: WeightsCheck,
    ) -> Result<Self, BusError> {
        let state: Shared = Arc::default();
        let key = bus.keys().weights(task);
        let (s, n, c, metrics) = (
            state.clone(),
            network.to_string(),
            check.clone(),
            bus.metrics().clone(),
        );
        let sub = bus.subscribe::<WeightsAnnounce, _>(&key, move |env| {
            if let Some(reason) = refusal(&env, task, &n, &c) {
                metrics.rejected(reason);
                return;
            }
            Self::offer(&s, env.body, false, &metrics);
        })?;
        Ok(Self {
            bus: bus.clone(),
            task,
            key,
            network: network.into(),
            check,
            state,
            _sub: sub,
        })
    }

    /// Keeps `w` if it is newer than the newest accepted version and, unless it is
    /// the learner's own reply (`jump`), at most `MAX_VERSION_LEAD` ahead.
    fn offer(s: &Shared, w: WeightsAnnounce, jump: bool, metrics: &Metrics) {
        let mut g = lock(s);
        let current = g.latest.as_ref().map_or(0, |old| old.version);
        if w.version <= current {
            return; // broadcasts and replies cross: an older one is no error
        }
        if !jump && w.version - current > MAX_VERSION_LEAD {
            g.resync_wanted = true;
            metrics.rejected("weights_version");
            return;
        }
        g.latest = Some(Arc::new(w));
    }

    /// Asks the learner for its latest weights (a new actor does this once).
    pub fn fetch(&self, timeout: Duration) -> Result<(), BusError> {
        let env = self.bus.query::<_, WeightsAnnounce>(
            &self.key,
            &WeightsRequest { task: self.task },
            timeout,
        )?;
        let metrics = self.bus.metrics();
        if let Some(reason) = refusal(&env, self.task, &self.network, &self.check) {
            metrics.rejected(reason);
            return Err(BusError::ErrorReply {
                key: self.key.clone(),
                message: format!("weights reply refused ({reason})"),
            });
        }
        Self::offer(&self.state, env.body, true, metrics);
        Ok(())
    }

    /// Re-fetches from the learner when a broadcast too far ahead was seen, at most
    /// once every few seconds. Call it between actions.
    pub fn resync(&self, timeout: Duration) {
        {
            let mut g = lock(&self.state);
            if !g.resync_wanted || g.last_resync.is_some_and(|t| t.elapsed() < RESYNC_EVERY) {
                return;
            }
            g.resync_wanted = false;
            g.last_resync = Some(Instant::now());
        }
        if let Err(e) = self.fetch(timeout) {
            tracing::debug!("weights resync: {e}");
        }
    }

    /// The newest accepted weights if their version is above `current`.
    pub fn newer_than(&self, current: u64) -> Option<Arc<WeightsAnnounce>> {
        lock(&self.state)
            .latest
            .as_ref()
            .filter(|w| w.version > current)
            .cloned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use armada_core::config::BusMode;
    use armada_core::wire;

    fn announce(version: u64, weights: &[u8]) -> WeightsAnnounce {
        WeightsAnnounce {
            task: Task::PushGrasp,
            version,
            updates: version.saturating_mul(5),
            network: "net".into(),
            weights: ByteBuf::from(weights.to_vec()),
        }
    }

    #[test]
    fn forged_announcements_change_nothing_and_genuine_ones_still_arrive() {
        let mut cfg = armada_core::Config::default();
        cfg.run.id = "weights-test".into();
        cfg.bus.mode = BusMode::InProcess;
        let metrics = Metrics::new();
        let learner = Bus::open(&cfg, "learner", LEARNER_ID, &metrics).unwrap();
        let actor = learner.attach(&cfg, "actor", "actor-0").unwrap();
        // "Weights of the network" are the bytes b"ok".
        let check: WeightsCheck = Arc::new(|w| {
            (w.weights.as_slice() == b"ok")
                .then_some(())
                .ok_or_else(|| "not this network".to_string())
        });
        let rx = WeightsReceiver::new(&actor, Task::PushGrasp, "net", check).unwrap();
        let key = learner.keys().weights(Task::PushGrasp);
        let send = |sender: &str, w: &WeightsAnnounce| {
            learner
                .put_raw(&key, wire::encode(sender, 0, w.version, w))
                .unwrap();
            std::thread::sleep(Duration::from_millis(50));
        };
        let learner_id = learner.sender_id().to_string();
        send(&learner_id, &announce(3, b"ok"));
        assert_eq!(rx.newer_than(0).unwrap().version, 3);
        // Not the learner; not the network; far ahead: all refused, all counted.
        send("mallory.1", &announce(4, b"ok"));
        send(&learner_id, &announce(u64::MAX, b"garbage"));
        send(&learner_id, &announce(3 + MAX_VERSION_LEAD + 1, b"ok"));
        let mut other_net = announce(5, b"ok");
        other_net.network = "other".into();
        send(&learner_id, &other_net);
        assert_eq!(
            rx.newer_than(0).unwrap().version,
            3,
            "a forged version was kept"
        );
        assert_eq!(metrics.rejected_count("weights_sender"), 1);
        assert_eq!(metrics.rejected_count("weights_invalid"), 2);
        assert_eq!(metrics.rejected_count("weights_version"), 1);
        // The next genuine broadcast is taken as if nothing had happened.
        send(&learner_id, &announce(4, b"ok"));
        assert_eq!(rx.newer_than(3).unwrap().version, 4);
        // Far ahead of it, only the learner's own reply may jump.
        let publisher = WeightsPublisher::new(&learner, Task::PushGrasp).unwrap();
        publisher
            .publish(5_000, 25_000, "net", b"ok".to_vec())
            .unwrap();
        std::thread::sleep(Duration::from_millis(50));
        assert_eq!(rx.newer_than(0).unwrap().version, 4);
        rx.resync(Duration::from_secs(2));
        assert_eq!(rx.newer_than(0).unwrap().version, 5_000);
    }

    #[test]
    fn only_the_learner_sends_weights() {
        assert!(from_learner("learner.1734370000123"));
        assert!(!from_learner("learner"));
        assert!(!from_learner("actor-0.1734370000123"));
        assert!(!from_learner("learner.x"));
        assert!(!from_learner("learner2.17"));
        assert!(!from_learner("learner."));
    }
}
