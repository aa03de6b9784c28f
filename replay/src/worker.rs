//! The table worker: one thread per table owns the table, its log and its sender
//! bookkeeping, and processes commands in groups (group commit): write every insert of
//! the group to the log, commit once, acknowledge, then serve waiting sample requests.

use crate::ReplayError;
use crate::log::{Damage, SegmentLog};
use crate::metrics::TableMetrics;
use crate::record::LogRecord;
use crate::reply_thread::ReplyThread;
use crate::snapshot::{SenderState, Snapshot};
use crate::table::Table;
use armada_bus::{Bus, Responder};
use armada_core::Task;
use armada_core::config::{FsyncPolicy, ReplayConfig};
use armada_core::wire::{
    self, Ack, Envelope, Observation, PriorityUpdate, SampleReply, SampleRequest, SampleStatus,
    SenderStats, StatsReply, StoredTransition, Transition,
};
use serde_bytes::ByteBuf;
use std::collections::{BTreeSet, HashMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender};
use std::time::{Duration, Instant};

/// Work for a table worker.
pub enum Command {
    Insert {
        env: Envelope<Transition>,
        bytes: Vec<u8>,
    },
    Sample {
        env: Envelope<SampleRequest>,
        responder: Responder,
    },
    Priorities(Envelope<PriorityUpdate>),
    Stats(Responder),
    Shutdown(Sender<()>),
}

struct Pending {
    batch: usize,
    responder: Responder,
    arrived: Instant,
}

struct OpenEpisode {
    next_step: u32,
    obs: Arc<Observation>,
    touched: u64,
}

/// Whether an arriving sequence number is taken.
enum Admit {
    Accept { lost: u64 },
    Duplicate,
    OutOfOrder,
}

/// Most commands handled in one group.
const GROUP: usize = 4096;

pub struct Worker {
    task: Task,
    cfg: ReplayConfig,
    dir: PathBuf,
    table: Table,
    log: SegmentLog,
    senders: HashMap<String, SenderState>,
    /// When each sender was last heard from (a counter), to forget the idlest.
    sender_touch: HashMap<String, u64>,
    episodes: HashMap<(String, u64), OpenEpisode>,
    touch: u64,
    pending: VecDeque<Pending>,
    to_ack: BTreeSet<String>,
    bus: Bus,
    metrics: TableMetrics,
    last_sync: Instant,
    last_snapshot: Instant,
    unsynced: bool,
    /// Inserts handled since the last commit, and when the first of them came.
    uncommitted: usize,
    uncommitted_since: Option<Instant>,
    replies: ReplyThread,
}

impl Worker {
    /// Opens the table's folder and restores everything the log and snapshot hold.
    pub fn open(
        task: Task,
        cfg: &ReplayConfig,
        data_dir: &Path,
        seed: u64,
        bus: Bus,
        metrics: TableMetrics,
    ) -> Result<Self, ReplayError> {
        let dir = data_dir.join(task.as_str());
        let (log, recovered) = SegmentLog::open(&dir, cfg.segment_bytes)?;
        let table_cfg = cfg.table(task).clone();
        metrics.spi_target.set(table_cfg.samples_per_insert);
        let mut w = Self {
            task,
            cfg: cfg.clone(),
            dir: dir.clone(),
            table: Table::new(table_cfg, seed),
            log,
            senders: HashMap::new(),
            sender_touch: HashMap::new(),
            episodes: HashMap::new(),
            touch: 0,
            pending: VecDeque::new(),
            to_ack: BTreeSet::new(),
            bus,
            metrics,
            last_sync: Instant::now(),
            last_snapshot: Instant::now(),
            unsynced: false,
            uncommitted: 0,
            uncommitted_since: None,
            replies: ReplyThread::start(task),
        };
        // One segment in memory at a time; each record goes straight into the table.
        let mut n = 0usize;
        let damage = recovered.read_each(|segment, bytes| {
            n += 1;
            w.metrics.recovered.inc();
            if let Err(e) = w.replay_record(segment, bytes) {
                tracing::error!(table = %task, "skipped an unreadable log record in {}: {e}", dir.display());
            }
        })?;
        for d in &damage {
            match d {
                Damage::TornTail { .. } => {
                    w.metrics.damage_torn.inc();
                    tracing::warn!(table = %task, "{d}");
                }
                Damage::Corrupt { .. } => {
                    w.metrics.damage_corrupt.inc();
                    tracing::error!(table = %task, "{d}");
                }
            }
        }
        match Snapshot::read(&dir.join("snapshot.bin")) {
            Ok(Some(s)) => w.apply_snapshot(s),
            Ok(None) => {}
            Err(e) => tracing::error!(table = %task, "ignored a damaged snapshot: {e}"),
        }
        w.refresh_metrics();
        tracing::info!(
            table = %task,
            records = n,
            items = w.table.len(),
            senders = w.senders.len(),
            config = ?w.table.config(),
            "replay table ready in {}",
            dir.display()
        );
        Ok(w)
    }

    fn replay_record(&mut self, segment: usize, bytes: &[u8]) -> Result<(), String> {
        match LogRecord::decode(bytes)? {
            LogRecord::Insert { key, message } => {
                if key < self.table.next_key() {
                    return Err(format!("item key {key} out of order"));
                }
                let env =
                    wire::decode::<Transition>(&message, usize::MAX).map_err(|e| e.to_string())?;
                let sender = env.header.sender.clone();
                let obs = self
                    .resolve_obs(&sender, &env.body)
                    .ok_or("previous observation missing")?;
                self.store(key, env, obs);
                self.log.set_last_key(segment, key);
            }
            LogRecord::Skip { sender, seq } => {
                self.sender_state(&sender).last_seq = seq;
            }
            LogRecord::Anchor {
                sender,
                episode,
                next_step,
                obs,
            } => {
                self.touch += 1;
                self.episodes.insert(
                    (sender, episode),
                    OpenEpisode {
                        next_step,
                        obs: Arc::new(obs),
                        touched: self.touch,
                    },
                );
            }
        }
        Ok(())
    }

    fn apply_snapshot(&mut self, s: Snapshot) {
        self.table.update_priorities(&s.priorities);
        for (sender, snap) in s.senders {
            let st = self.sender_state(&sender);
            if snap.last_seq >= st.last_seq {
                *st = SenderState {
                    stored: st.stored.max(snap.stored),
                    first_seq: if st.stored == 0 {
                        snap.first_seq
                    } else {
                        st.first_seq.min(snap.first_seq)
                    },
                    ..snap
                };
            }
        }
        let inserts = self.table.next_key();
        self.table
            .restore_counters(inserts, s.samples, s.sampled_items);
    }

    /// The worker loop; returns after a shutdown command or when every sender is gone.
    pub fn run(mut self, rx: Receiver<Command>) {
        let mut batch = Vec::with_capacity(GROUP);
        let commit_every = Duration::from_micros(self.cfg.commit_interval_us);
        loop {
            let wait = self.next_timer();
            match rx.recv_timeout(wait) {
                Ok(cmd) => batch.push(cmd),
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => {
                    self.finish();
                    return;
                }
            }
            while batch.len() < GROUP {
                match rx.try_recv() {
                    Ok(cmd) => batch.push(cmd),
                    Err(_) => break,
                }
            }
            let mut shutdown = None;
            for cmd in batch.drain(..) {
                match cmd {
                    Command::Insert { env, bytes } => {
                        let wrote = self.insert(env, bytes);
                        if wrote || !self.to_ack.is_empty() {
                            self.uncommitted += 1;
                            self.uncommitted_since.get_or_insert_with(Instant::now);
                        }
                    }
                    Command::Sample { env, responder } => self.pending.push_back(Pending {
                        batch: env.body.batch_size as usize,
                        responder,
                        arrived: Instant::now(),
                    }),
                    Command::Priorities(env) => {
                        let out = self.table.update_priorities(&env.body.updates);
                        self.metrics.priority_updates.inc_by(out.applied as u64);
                        self.metrics.stale_priority_updates.inc_by(out.stale as u64);
                    }
                    Command::Stats(responder) => responder.reply(&self.stats()),
                    Command::Shutdown(done) => shutdown = Some(done),
                }
            }
            // Group commit: write, sync (per policy) and acknowledge once a group is
            // large or old enough, so acks and syscalls are not paid per item.
            let due = self
                .uncommitted_since
                .is_some_and(|t| t.elapsed() >= commit_every)
                || self.uncommitted >= GROUP
                || shutdown.is_some();
            if due && self.uncommitted > 0 {
                if let Err(e) = self.commit(true) {
                    tracing::error!(table = %self.task, "replay log write failed: {e}");
                }
                self.uncommitted = 0;
                self.uncommitted_since = None;
            }
            self.serve_pending();
            self.timers();
            self.refresh_metrics();
            if let Some(done) = shutdown {
                self.finish();
                let _ = done.send(());
                return;
            }
        }
    }

    fn next_timer(&self) -> Duration {
        let mut wait = Duration::from_millis(50);
        if let Some(t) = self.uncommitted_since {
            let deadline = t + Duration::from_micros(self.cfg.commit_interval_us);
            wait = wait.min(deadline.saturating_duration_since(Instant::now()));
        }
        if let Some(p) = self.pending.front() {
            let deadline = p.arrived + Duration::from_millis(self.cfg.sample_timeout_ms);
            wait = wait.min(deadline.saturating_duration_since(Instant::now()));
        }
        wait.max(Duration::from_micros(50))
    }

    fn admit(&self, sender: &str, seq: u64, oldest_unacked: u64) -> Admit {
        match self.senders.get(sender) {
            Some(st) if seq <= st.last_seq => Admit::Duplicate,
            Some(st) if seq == st.last_seq + 1 => Admit::Accept { lost: 0 },
            Some(st) if oldest_unacked == seq => Admit::Accept {
                lost: seq - st.last_seq - 1,
            },
            None if oldest_unacked == seq => Admit::Accept { lost: 0 },
            _ => Admit::OutOfOrder,
        }
    }

    /// s_t of a transition: carried, or the previous step's s_{t+1}.
    fn resolve_obs(&self, sender: &str, t: &Transition) -> Option<Arc<Observation>> {
        if let Some(o) = &t.obs {
            return Some(Arc::new(o.clone()));
        }
        let ep = self.episodes.get(&(sender.to_string(), t.episode))?;
        (ep.next_step == t.step).then(|| ep.obs.clone())
    }

    /// Handles one arriving transition; true if it wrote to the log.
    fn insert(&mut self, env: Envelope<Transition>, bytes: Vec<u8>) -> bool {
        let sender = env.header.sender.clone();
        let seq = env.header.seq;
        if env.body.task != self.task || env.body.oldest_unacked > seq {
            self.bus.metrics().rejected("invalid");
            return false;
        }
        match self.admit(&sender, seq, env.body.oldest_unacked) {
            Admit::Duplicate => {
                self.metrics.duplicates.inc();
                if let Some(st) = self.senders.get_mut(&sender) {
                    st.duplicates += 1;
                }
                self.to_ack.insert(sender);
                false
            }
            Admit::OutOfOrder => {
                self.metrics.out_of_order.inc();
                if self.senders.contains_key(&sender) {
                    self.to_ack.insert(sender);
                }
                false
            }
            Admit::Accept { lost } => {
                self.metrics.lost.inc_by(lost);
                let Some(obs) = self.resolve_obs(&sender, &env.body) else {
                    self.metrics.orphans.inc();
                    let rec = LogRecord::Skip {
                        sender: sender.clone(),
                        seq,
                    };
                    // Not in the log, not acknowledged: the sender will resend it.
                    let Some(full) = self.append(&rec.encode(), None) else {
                        return false;
                    };
                    self.sender_state(&sender).last_seq = seq;
                    self.to_ack.insert(sender);
                    if full {
                        self.rotate();
                    }
                    return true;
                };
                let key = self.table.next_key();
                let rec = LogRecord::Insert {
                    key,
                    message: ByteBuf::from(bytes),
                };
                let Some(full) = self.append(&rec.encode(), Some(key)) else {
                    return false;
                };
                self.store(key, env, obs);
                self.to_ack.insert(sender);
                // Rotate only now, so the new segment's anchors include this step.
                if full {
                    self.rotate();
                }
                true
            }
        }
    }

    /// Appends a record; `Some(true)` when the segment is full, `None` if the write
    /// failed (then nothing is stored or acknowledged).
    fn append(&mut self, record: &[u8], key: Option<u64>) -> Option<bool> {
        match self.log.append(record, key) {
            Ok(full) => {
                self.metrics.log_bytes.inc_by(record.len() as u64 + 8);
                Some(full)
            }
            Err(e) => {
                tracing::error!(table = %self.task, "replay log append failed: {e}");
                None
            }
        }
    }

    fn rotate(&mut self) {
        if let Err(e) = self.try_rotate() {
            tracing::error!(table = %self.task, "log rotation failed: {e}");
        }
    }

    /// Starts a new segment, anchored with the open episodes' last observations.
    fn try_rotate(&mut self) -> Result<(), ReplayError> {
        self.log.rotate()?;
        let anchors: Vec<Vec<u8>> = self
            .episodes
            .iter()
            .map(|((sender, episode), ep)| {
                LogRecord::Anchor {
                    sender: sender.clone(),
                    episode: *episode,
                    next_step: ep.next_step,
                    obs: (*ep.obs).clone(),
                }
                .encode()
            })
            .collect();
        for a in anchors {
            self.log.append(&a, None)?;
        }
        Ok(())
    }

    /// Puts an accepted transition into the table and the bookkeeping.
    fn store(&mut self, key: u64, env: Envelope<Transition>, obs: Arc<Observation>) {
        let Envelope { header, body: t } = env;
        let next_obs = Arc::new(t.next_obs);
        let bytes = next_obs.stored_len() + t.obs.as_ref().map_or(0, |o| o.stored_len());
        let stored = StoredTransition {
            obs,
            action: t.action,
            reward: t.reward,
            next_obs: next_obs.clone(),
            done: t.done,
            truncated: t.truncated,
            change: t.change,
            success: t.success,
        };
        let (_, evicted) = self.table.insert_at(
            key,
            stored,
            t.initial_priority as f64,
            header.policy_version,
            bytes,
        );
        if evicted.is_some() {
            self.metrics.evictions.inc();
        }
        self.metrics.inserts.inc();
        let ep_key = (header.sender.clone(), t.episode);
        if t.done || t.truncated {
            self.episodes.remove(&ep_key);
        } else {
            self.touch += 1;
            self.episodes.insert(
                ep_key,
                OpenEpisode {
                    next_step: t.step.saturating_add(1),
                    obs: next_obs,
                    touched: self.touch,
                },
            );
            if self.episodes.len() > self.cfg.max_open_episodes {
                // Forget the least recently extended episode (an actor that went away).
                if let Some(oldest) = self
                    .episodes
                    .iter()
                    .min_by_key(|(_, e)| e.touched)
                    .map(|(k, _)| k.clone())
                {
                    self.episodes.remove(&oldest);
                }
            }
        }
        let st = self.sender_state(&header.sender);
        if st.stored == 0 {
            st.first_seq = header.seq;
        }
        st.stored += 1;
        st.last_seq = header.seq;
    }

    /// The state of `sender`, created if new; the map holds at most
    /// `replay.max_senders`, forgetting the sender idle the longest.
    fn sender_state(&mut self, sender: &str) -> &mut SenderState {
        self.touch += 1;
        if !self.senders.contains_key(sender)
            && self.senders.len() >= self.cfg.max_senders
            && let Some(idlest) = self
                .sender_touch
                .iter()
                .min_by_key(|(_, t)| **t)
                .map(|(k, _)| k.clone())
        {
            self.senders.remove(&idlest);
            self.sender_touch.remove(&idlest);
            self.metrics.senders_forgotten.inc();
        }
        self.sender_touch.insert(sender.to_string(), self.touch);
        self.senders.entry(sender.to_string()).or_default()
    }

    fn commit(&mut self, wrote: bool) -> Result<(), ReplayError> {
        {
            let t0 = Instant::now();
            let sync = self.cfg.fsync == FsyncPolicy::Always;
            self.log.commit(sync)?;
            self.unsynced |= wrote && !sync;
            if wrote {
                self.metrics
                    .commit_seconds
                    .observe(t0.elapsed().as_secs_f64());
            }
        }
        for sender in std::mem::take(&mut self.to_ack) {
            let Some(st) = self.senders.get(&sender) else {
                continue;
            };
            let ack = Ack {
                task: self.task,
                highest_seq: st.last_seq,
            };
            if let Err(e) = self.bus.put_urgent(&self.bus.keys().acks(&sender), &ack) {
                tracing::warn!("ack to {sender} failed: {e}");
            }
        }
        Ok(())
    }

    fn serve_pending(&mut self) {
        let timeout = Duration::from_millis(self.cfg.sample_timeout_ms);
        while let Some(front) = self.pending.front() {
            let waited = front.arrived.elapsed();
            match self.table.sample(front.batch) {
                Ok(items) => {
                    let p = self.pending.pop_front().expect("front exists");
                    self.metrics.samples.inc_by(items.len() as u64);
                    self.metrics.sample_requests_ok.inc();
                    self.metrics.wait_seconds.inc_by(waited.as_secs_f64());
                    self.replies.send(
                        p.responder,
                        SampleReply {
                            status: SampleStatus::Ok,
                            table_size: self.table.len() as u64,
                            beta: self.table.beta() as f32,
                            items,
                        },
                    );
                }
                Err(why) if waited >= timeout => {
                    let p = self.pending.pop_front().expect("front exists");
                    self.metrics.sample_requests_retry.inc();
                    self.metrics.wait_seconds.inc_by(waited.as_secs_f64());
                    p.responder.reply(&SampleReply {
                        status: SampleStatus::Retry {
                            reason: why.to_string(),
                        },
                        table_size: self.table.len() as u64,
                        beta: self.table.beta() as f32,
                        items: vec![],
                    });
                }
                Err(_) => break,
            }
        }
    }

    fn timers(&mut self) {
        if self.unsynced
            && self.last_sync.elapsed() >= Duration::from_millis(self.cfg.fsync_interval_ms)
        {
            match self.log.sync_in_background() {
                Ok(()) => self.unsynced = false,
                Err(e) => tracing::error!(table = %self.task, "log sync failed: {e}"),
            }
            self.last_sync = Instant::now();
        }
        if self.last_snapshot.elapsed().as_secs_f64() >= self.cfg.snapshot_interval_s {
            self.snapshot();
            match self.log.drop_evicted(self.table.evicted_below()) {
                Ok(0) => {}
                Ok(n) => tracing::debug!(table = %self.task, "deleted {n} evicted log segments"),
                Err(e) => tracing::warn!(table = %self.task, "segment cleanup failed: {e}"),
            }
        }
    }

    fn snapshot(&mut self) {
        self.last_snapshot = Instant::now();
        let s = Snapshot {
            next_key: self.table.next_key(),
            inserts: self.table.limiter().inserts(),
            samples: self.table.limiter().samples(),
            sampled_items: self.table.sampled_items(),
            priorities: self.table.priorities(),
            senders: self
                .senders
                .iter()
                .map(|(k, v)| (k.clone(), v.clone()))
                .collect(),
        };
        if let Err(e) = s.write(&self.dir.join("snapshot.bin")) {
            tracing::error!(table = %self.task, "snapshot failed: {e}");
        }
    }

    /// Flushes and syncs the log, writes a snapshot, answers waiting samplers.
    fn finish(&mut self) {
        if let Err(e) = self.log.sync() {
            tracing::error!(table = %self.task, "final log sync failed: {e}");
        }
        self.snapshot();
        for p in self.pending.drain(..) {
            p.responder.reply(&SampleReply {
                status: SampleStatus::Retry {
                    reason: "replay shutting down".into(),
                },
                table_size: self.table.len() as u64,
                beta: self.table.beta() as f32,
                items: vec![],
            });
        }
        tracing::info!(table = %self.task, items = self.table.len(), "replay table closed");
    }

    fn refresh_metrics(&self) {
        self.metrics.items.set(self.table.len() as i64);
        self.metrics.bytes.set(self.table.bytes() as i64);
        self.metrics
            .spi_actual
            .set(self.table.limiter().actual_ratio());
    }

    fn stats(&self) -> StatsReply {
        let (priority_updates, stale_priority_updates) = self.table.priority_update_counts();
        StatsReply {
            priority_updates,
            stale_priority_updates,
            task: self.task,
            items: self.table.len() as u64,
            inserts: self.table.next_key(),
            samples: self.table.sampled_items(),
            evictions: self.table.evictions(),
            bytes: self.table.bytes() as u64,
            senders: self
                .senders
                .iter()
                .map(|(k, s)| {
                    (
                        k.clone(),
                        SenderStats {
                            stored: s.stored,
                            first_seq: s.first_seq,
                            last_seq: s.last_seq,
                            duplicates: s.duplicates,
                        },
                    )
                })
                .collect(),
        }
    }
}
