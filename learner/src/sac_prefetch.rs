//! Batches for the SAC learner, sampled and turned into tensors on their own thread
//! one batch ahead of the updates (as Acme's prefetching dataset): the replay query,
//! decompression and image preparation then overlap the previous update instead of
//! delaying the next one. On 2 cores that was an eighth of the learner's time.

use crate::replay_client::ReplayClient;
use crate::sac::SacBatch;
use crate::sac_batch::to_batch;
use armada_core::wire::SampleStatus;
use armada_nets::SacSpec;
use candle_core::Device;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::time::Duration;

/// A batch ready for an update, with what the learner's metrics need of its items.
pub struct Prefetched {
    pub batch: SacBatch,
    /// Policy version that produced each item (policy lag).
    pub behaviour_versions: Vec<u64>,
}

/// What the prefetching thread sends: a batch, or why a sampled one was unusable.
pub enum Fetched {
    Batch(Prefetched),
    Skipped(String),
}

/// The prefetching thread; it stops when the learner drops this or sets `stop`.
pub struct Prefetcher {
    rx: Option<Receiver<Fetched>>,
    thread: Option<std::thread::JoinHandle<()>>,
    stop: Arc<AtomicBool>,
}

/// How the prefetcher samples.
pub struct PrefetchOptions {
    pub batch_size: u32,
    pub query_timeout: Duration,
    pub reward_scale: f32,
    /// Wait between sample requests the replay turned down (too few items, or the
    /// samples-per-insert limit).
    pub retry: Duration,
}

impl Prefetcher {
    pub fn spawn(
        client: ReplayClient,
        spec: SacSpec,
        device: Device,
        opts: PrefetchOptions,
        stop: Arc<AtomicBool>,
    ) -> std::io::Result<Self> {
        // One batch waits while the learner updates on the previous one.
        let (tx, rx) = sync_channel(1);
        let s = stop.clone();
        let thread = std::thread::Builder::new()
            .name("learner-prefetch".into())
            .spawn(move || fetch_loop(&client, &spec, &device, &opts, &s, &tx))?;
        Ok(Self {
            rx: Some(rx),
            thread: Some(thread),
            stop,
        })
    }

    /// The next batch, or `None` when none arrived within `timeout` (the caller checks
    /// its stop flag and asks again) or the thread has ended.
    pub fn next(&self, timeout: Duration) -> Option<Fetched> {
        self.rx.as_ref()?.recv_timeout(timeout).ok()
    }
}

impl Drop for Prefetcher {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        // Dropping the receiver fails a send that waits on the full channel.
        drop(self.rx.take());
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn fetch_loop(
    client: &ReplayClient,
    spec: &SacSpec,
    device: &Device,
    opts: &PrefetchOptions,
    stop: &AtomicBool,
    tx: &SyncSender<Fetched>,
) {
    while !stop.load(Ordering::Relaxed) {
        let reply = match client.try_sample(opts.batch_size, opts.query_timeout) {
            Ok(r) if r.status == SampleStatus::Ok => r,
            _ => {
                std::thread::sleep(opts.retry);
                continue;
            }
        };
        let fetched = match to_batch(&reply.items, spec, opts.reward_scale, device) {
            Ok(batch) => Fetched::Batch(Prefetched {
                batch,
                behaviour_versions: reply.items.iter().map(|i| i.behaviour_version).collect(),
            }),
            Err(e) => Fetched::Skipped(e),
        };
        // Blocks while the previous batch waits; fails once the learner is gone.
        if tx.send(fetched).is_err() {
            return;
        }
    }
}
