//! Sampled batches for the learner driver: either made before each update
//! ([`BatchSource::Inline`]) or on their own thread one batch ahead of the updates
//! (as Acme's prefetching dataset), so the replay query, decompression and tensor
//! preparation overlap the previous update. On 2 cores that was an eighth of the SAC
//! learner's time.

use crate::algorithm::Batcher;
use crate::replay_client::ReplayClient;
use armada_core::wire::SampleStatus;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::time::Duration;

/// A batch ready for an update, with what the driver needs of its items.
pub struct Sampled<B> {
    pub batch: B,
    /// Replay key of each item (priority updates).
    pub keys: Vec<u64>,
    /// Policy version that produced each item (policy lag).
    pub behaviour_versions: Vec<u64>,
}

/// What a batch request gives: a batch, why the sampled items were unusable, or
/// nothing yet (the replay had no batch to give in time).
pub enum Fetched<B> {
    Batch(Sampled<B>),
    Skipped(String),
    NotYet,
}

/// How batches are sampled.
#[derive(Debug, Clone)]
pub struct SampleOptions {
    pub batch_size: u32,
    pub query_timeout: Duration,
    /// Wait between sample requests the replay turned down (too few items, or the
    /// samples-per-insert limit).
    pub retry: Duration,
}

fn fetch<B>(client: &ReplayClient, batcher: &Batcher<B>, opts: &SampleOptions) -> Fetched<B> {
    let reply = match client.try_sample(opts.batch_size, opts.query_timeout) {
        Ok(r) if r.status == SampleStatus::Ok => r,
        _ => return Fetched::NotYet,
    };
    match batcher(&reply.items) {
        Ok(batch) => Fetched::Batch(Sampled {
            batch,
            keys: reply.items.iter().map(|i| i.key).collect(),
            behaviour_versions: reply.items.iter().map(|i| i.behaviour_version).collect(),
        }),
        Err(e) => Fetched::Skipped(e),
    }
}

/// Where the driver's batches come from.
pub enum BatchSource<B: Send + 'static> {
    Inline {
        client: ReplayClient,
        batcher: Batcher<B>,
        opts: SampleOptions,
    },
    Prefetched(Prefetcher<B>),
}

impl<B: Send + 'static> BatchSource<B> {
    /// Batches from `client`, prefetched on a thread when `prefetch`.
    pub fn new(
        client: ReplayClient,
        batcher: Batcher<B>,
        opts: SampleOptions,
        prefetch: bool,
    ) -> std::io::Result<Self> {
        Ok(if prefetch {
            BatchSource::Prefetched(Prefetcher::spawn(client, batcher, opts)?)
        } else {
            BatchSource::Inline {
                client,
                batcher,
                opts,
            }
        })
    }

    /// The next batch; `NotYet` after at most about `patience` without one (the caller
    /// checks its stop flag and asks again).
    pub fn next(&self, patience: Duration) -> Fetched<B> {
        match self {
            BatchSource::Inline {
                client,
                batcher,
                opts,
            } => match fetch(client, batcher, opts) {
                Fetched::NotYet => {
                    std::thread::sleep(opts.retry);
                    Fetched::NotYet
                }
                other => other,
            },
            BatchSource::Prefetched(p) => p.next(patience),
        }
    }
}

/// The prefetching thread; it stops when the driver drops this.
pub struct Prefetcher<B> {
    rx: Option<Receiver<Fetched<B>>>,
    thread: Option<std::thread::JoinHandle<()>>,
    stop: Arc<AtomicBool>,
}

impl<B: Send + 'static> Prefetcher<B> {
    pub fn spawn(
        client: ReplayClient,
        batcher: Batcher<B>,
        opts: SampleOptions,
    ) -> std::io::Result<Self> {
        // One batch waits while the learner updates on the previous one.
        let (tx, rx) = sync_channel(1);
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let thread = std::thread::Builder::new()
            .name("learner-prefetch".into())
            .spawn(move || fetch_loop(&client, &batcher, &opts, &s, &tx))?;
        Ok(Self {
            rx: Some(rx),
            thread: Some(thread),
            stop,
        })
    }

    fn next(&self, timeout: Duration) -> Fetched<B> {
        match self.rx.as_ref().map(|rx| rx.recv_timeout(timeout)) {
            Some(Ok(f)) => f,
            _ => Fetched::NotYet,
        }
    }
}

impl<B> Drop for Prefetcher<B> {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        // Dropping the receiver fails a send that waits on the full channel.
        drop(self.rx.take());
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn fetch_loop<B>(
    client: &ReplayClient,
    batcher: &Batcher<B>,
    opts: &SampleOptions,
    stop: &AtomicBool,
    tx: &SyncSender<Fetched<B>>,
) {
    while !stop.load(Ordering::Relaxed) {
        let fetched = match fetch(client, batcher, opts) {
            Fetched::NotYet => {
                std::thread::sleep(opts.retry);
                continue;
            }
            other => other,
        };
        // Blocks while the previous batch waits; fails once the driver is gone.
        if tx.send(fetched).is_err() {
            return;
        }
    }
}
