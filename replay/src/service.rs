//! The replay service on the bus: one worker thread per table, fed by subscriptions
//! (transitions, priority updates) and queryables (sample, stats).

use crate::ReplayError;
use crate::metrics::TableMetrics;
use crate::worker::{Command, Worker};
use armada_bus::{Bus, Subscription};
use armada_core::wire::{PriorityUpdate, SampleRequest, StatsRequest, Transition};
use armada_core::{Config, Task};
use std::sync::mpsc::{self, SyncSender};
use std::thread::JoinHandle;

/// Commands queued per table before senders wait (backpressure onto the bus).
const QUEUE: usize = 8192;

/// A running replay service. Dropping it without [`shutdown`](Self::shutdown) still
/// stops the workers, but `shutdown` waits for the final sync and snapshot.
pub struct ReplayService {
    subscriptions: Vec<Subscription>,
    workers: Vec<(Task, SyncSender<Command>, JoinHandle<()>)>,
}

impl ReplayService {
    /// Restores every table from its data folder and starts serving on `bus`.
    pub fn start(cfg: &Config, bus: &Bus) -> Result<Self, ReplayError> {
        let data_dir = cfg.replay_data_dir();
        std::fs::create_dir_all(&data_dir).map_err(|source| ReplayError::DataDir {
            path: data_dir.clone(),
            source,
        })?;
        let mut workers = vec![];
        let mut subscriptions = vec![];
        for (i, task) in Task::ALL.into_iter().enumerate() {
            let metrics = TableMetrics::new(bus.metrics(), task.as_str());
            let worker = Worker::open(
                task,
                &cfg.replay,
                &data_dir,
                cfg.run.seed.wrapping_add(1000 + i as u64),
                bus.clone(),
                metrics,
            )?;
            let (tx, rx) = mpsc::sync_channel::<Command>(QUEUE);
            let handle = std::thread::Builder::new()
                .name(format!("replay-{task}"))
                .spawn(move || worker.run(rx))
                .map_err(ReplayError::Thread)?;

            let keys = bus.keys();
            let t = tx.clone();
            subscriptions.push(bus.subscribe_with_bytes::<Transition, _>(
                &keys.transitions(task),
                move |env, bytes| {
                    let _ = t.send(Command::Insert { env, bytes });
                },
            )?);
            let t = tx.clone();
            subscriptions.push(bus.subscribe::<PriorityUpdate, _>(
                &keys.priorities(task),
                move |env| {
                    let _ = t.send(Command::Priorities(env));
                },
            )?);
            let t = tx.clone();
            subscriptions.push(bus.serve::<SampleRequest, _>(
                &keys.sample(task),
                move |env, responder| {
                    if env.body.task != task {
                        responder.reply_err("request names another table");
                        return;
                    }
                    let _ = t.send(Command::Sample { env, responder });
                },
            )?);
            let t = tx.clone();
            subscriptions.push(bus.serve::<StatsRequest, _>(
                &keys.stats(task),
                move |_, responder| {
                    let _ = t.send(Command::Stats(responder));
                },
            )?);
            workers.push((task, tx, handle));
        }
        tracing::info!(
            "replay serving {} under {}/",
            data_dir.display(),
            bus.keys().root()
        );
        Ok(Self {
            subscriptions,
            workers,
        })
    }

    /// Stops taking input, then lets every table sync its log and write a snapshot.
    pub fn shutdown(mut self) {
        self.subscriptions.clear();
        for (task, tx, handle) in self.workers.drain(..) {
            let (done_tx, done_rx) = mpsc::channel();
            if tx.send(Command::Shutdown(done_tx)).is_ok() {
                let _ = done_rx.recv();
            }
            if handle.join().is_err() {
                tracing::error!("replay worker for {task} panicked");
            }
        }
    }
}
