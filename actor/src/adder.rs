//! The adder: how an actor hands transitions to the replay (Acme's "adder").
//!
//! * Per-sender sequence numbers from 1; each observation sent once per episode
//!   (s_0 with the first step, then only s_{t+1}).
//! * A bounded outbox of unacknowledged transitions; a full outbox makes `add` wait.
//! * Resend of everything unacknowledged that is older than `resend_after_ms`, and at
//!   once when a replay (re)appears on the bus. The replay stores each (sender, seq) once.
//!
//! The outbox lock is never held while publishing: in a single-process run the
//! replay's callback runs inside `put`, and its acknowledgement comes back through our
//! own ack callback.

use armada_bus::Publisher;
use armada_bus::{Bus, BusError, Subscription};
use armada_core::Task;
use armada_core::config::AdderConfig;
use armada_core::wire::{self as wire_codec, MessageKind};
use armada_core::wire::{Ack, Action, Observation, Transition};
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// Buckets of `armada_actor_ack_seconds`: 0.5 ms to 10 s.
pub const ACK_BUCKETS: [f64; 16] = [
    0.0005, 0.001, 0.002, 0.003, 0.005, 0.0075, 0.01, 0.015, 0.02, 0.03, 0.05, 0.1, 0.25, 1.0, 3.0,
    10.0,
];

/// One environment step after the observation it started from.
#[derive(Debug, Clone)]
pub struct Step {
    pub action: Action,
    pub reward: f32,
    pub next_obs: Observation,
    pub done: bool,
    pub truncated: bool,
    pub change: bool,
    pub success: bool,
    /// Ape-X style initial priority (> 0).
    pub priority: f32,
    /// Version of the policy that chose the action.
    pub policy_version: u64,
}

struct Pending {
    seq: u64,
    policy_version: u64,
    /// First sent (for the ack latency); `sent_at` is the last (re)send.
    first_sent: Instant,
    sent_at: Instant,
    transition: Transition,
}

#[derive(Default)]
struct Outbox {
    items: VecDeque<Pending>,
    acked: u64,
    sent: u64,
    resent: u64,
    resend_now: bool,
}

struct Shared {
    outbox: Mutex<Outbox>,
    changed: Condvar,
    stop: AtomicBool,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Outbox> {
        self.outbox.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// Counters of an adder.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AdderStats {
    pub sent: u64,
    pub acked: u64,
    pub resent: u64,
    pub unacked: usize,
}

/// Sends one actor's transitions to the replay table of its task.
pub struct Adder {
    bus: Bus,
    task: Task,
    key: String,
    publisher: Publisher,
    cfg: AdderConfig,
    shared: Arc<Shared>,
    next_seq: u64,
    episode: u64,
    step: u32,
    first_obs: Option<Observation>,
    resender: Option<std::thread::JoinHandle<()>>,
    _subs: Vec<Subscription>,
}

impl Adder {
    pub fn new(bus: &Bus, task: Task, cfg: &AdderConfig) -> Result<Self, BusError> {
        let shared = Arc::new(Shared {
            outbox: Mutex::new(Outbox::default()),
            changed: Condvar::new(),
            stop: AtomicBool::new(false),
        });
        let s = shared.clone();
        let ack_seconds = bus
            .metrics()
            .histogram_vec(
                "armada_actor_ack_seconds",
                "Seconds from a transition's first send to its acknowledgement.",
                &["task"],
                ACK_BUCKETS.to_vec(),
            )
            .with_label_values(&[task.as_str()]);
        let ack_sub = bus.subscribe::<Ack, _>(&bus.keys().acks(bus.sender_id()), move |env| {
            if env.body.task != task {
                return;
            }
            let now = Instant::now();
            let mut o = s.lock();
            o.acked = o.acked.max(env.body.highest_seq);
            let acked = o.acked;
            while o.items.front().is_some_and(|p| p.seq <= acked) {
                if let Some(p) = o.items.pop_front() {
                    ack_seconds.observe(now.duration_since(p.first_sent).as_secs_f64());
                }
            }
            drop(o);
            s.changed.notify_all();
        })?;
        let s = shared.clone();
        let alive_sub = bus.watch_alive(move |role, _, alive| {
            if role == "replay" && alive {
                s.lock().resend_now = true;
                s.changed.notify_all();
            }
        })?;
        let key = bus.keys().transitions(task);
        let mut adder = Self {
            bus: bus.clone(),
            task,
            publisher: bus.publisher(&key)?,
            key,
            cfg: cfg.clone(),
            shared,
            next_seq: 1,
            episode: 0,
            step: 0,
            first_obs: None,
            resender: None,
            _subs: vec![ack_sub, alive_sub],
        };
        adder.resender = Some(adder.spawn_resender());
        Ok(adder)
    }

    fn spawn_resender(&self) -> std::thread::JoinHandle<()> {
        let shared = self.shared.clone();
        let bus = self.bus.clone();
        let key = self.key.clone();
        let after = Duration::from_millis(self.cfg.resend_after_ms);
        std::thread::Builder::new()
            .name("adder-resend".into())
            .spawn(move || {
                while !shared.stop.load(Ordering::Relaxed) {
                    let batch = {
                        let o = shared.lock();
                        let (mut o, _) = shared
                            .changed
                            .wait_timeout(o, (after / 4).max(Duration::from_millis(10)))
                            .unwrap_or_else(|p| p.into_inner());
                        due(&mut o, after)
                    };
                    for (seq, version, t) in batch {
                        if let Err(e) = bus.put(&key, seq, version, &t) {
                            tracing::debug!("resend failed: {e}");
                        }
                    }
                }
            })
            .expect("spawn resender thread")
    }

    /// Starts an episode from its first observation (sent with the first step).
    pub fn begin_episode(&mut self, obs: Observation) {
        self.episode += 1;
        self.step = 0;
        self.first_obs = Some(obs);
    }

    /// Sends one step; waits while the outbox is full. Returns the sequence number.
    pub fn add(&mut self, s: Step) -> Result<u64, BusError> {
        let seq = self.next_seq;
        self.next_seq += 1;
        let obs = if self.step == 0 {
            self.first_obs.take()
        } else {
            None
        };
        let mut t = Transition {
            task: self.task,
            episode: self.episode,
            step: self.step,
            obs,
            action: s.action,
            reward: s.reward,
            next_obs: s.next_obs,
            done: s.done,
            truncated: s.truncated,
            change: s.change,
            success: s.success,
            initial_priority: s.priority,
            oldest_unacked: seq,
        };
        self.step += 1;
        {
            let mut o = self.shared.lock();
            while o.items.len() >= self.cfg.outbox_capacity {
                let (g, _) = self
                    .shared
                    .changed
                    .wait_timeout(o, Duration::from_millis(100))
                    .unwrap_or_else(|p| p.into_inner());
                o = g;
            }
            // Read under the lock; an ack arriving before the push below only makes this
            // older than the true oldest, which keeps the replay on the safe side.
            t.oldest_unacked = o.items.front().map_or(seq, |p| p.seq);
        }
        let bytes = wire_codec::encode(self.bus.sender_id(), seq, s.policy_version, &t);
        {
            let mut o = self.shared.lock();
            let now = Instant::now();
            o.items.push_back(Pending {
                seq,
                policy_version: s.policy_version,
                first_sent: now,
                sent_at: now,
                transition: t,
            });
            o.sent += 1;
        }
        self.publisher.put_encoded(MessageKind::Transition, bytes)?;
        Ok(seq)
    }

    /// Waits until every sent transition is acknowledged; false on timeout.
    pub fn flush(&self, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        let mut o = self.shared.lock();
        while !o.items.is_empty() {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return false;
            }
            let (g, _) = self
                .shared
                .changed
                .wait_timeout(o, left.min(Duration::from_millis(50)))
                .unwrap_or_else(|p| p.into_inner());
            o = g;
        }
        true
    }

    pub fn stats(&self) -> AdderStats {
        let o = self.shared.lock();
        AdderStats {
            sent: o.sent,
            acked: o.acked,
            resent: o.resent,
            unacked: o.items.len(),
        }
    }
}

impl Drop for Adder {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        self.shared.changed.notify_all();
        if let Some(h) = self.resender.take() {
            let _ = h.join();
        }
    }
}

/// Takes the unacknowledged transitions that are due for a resend (all of them, in
/// order, when one is due or a replay appeared), stamped with the current oldest.
fn due(o: &mut Outbox, after: Duration) -> Vec<(u64, u64, Transition)> {
    let now = Instant::now();
    let overdue = o
        .items
        .front()
        .is_some_and(|p| now.duration_since(p.sent_at) >= after);
    if !(overdue || (o.resend_now && !o.items.is_empty())) {
        o.resend_now = false;
        return vec![];
    }
    o.resend_now = false;
    let oldest = o.items.front().map_or(0, |p| p.seq);
    let mut out = Vec::with_capacity(o.items.len());
    for p in o.items.iter_mut() {
        p.sent_at = now;
        let mut t = p.transition.clone();
        t.oldest_unacked = oldest;
        out.push((p.seq, p.policy_version, t));
    }
    o.resent += out.len() as u64;
    out
}
