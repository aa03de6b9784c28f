//! The learner's side of the replay: sample batches, send priorities back, read stats.

use armada_bus::{Bus, BusError, PendingReply};
use armada_core::Task;
use armada_core::wire::{
    KeyPriority, PriorityUpdate, SampleReply, SampleRequest, SampleStatus, StatsReply, StatsRequest,
};
use std::collections::VecDeque;
use std::time::{Duration, Instant};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum ClientError {
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error("no batch from the {task} table within {waited:?}: {reason}")]
    NotServed {
        task: Task,
        waited: Duration,
        reason: String,
    },
}

/// Typed access to one replay table over the bus.
#[derive(Clone)]
pub struct ReplayClient {
    bus: Bus,
    task: Task,
    sample_key: String,
    priorities_key: String,
    stats_key: String,
    seq: u64,
}

impl ReplayClient {
    pub fn new(bus: &Bus, task: Task) -> Self {
        let k = bus.keys();
        Self {
            bus: bus.clone(),
            task,
            sample_key: k.sample(task),
            priorities_key: k.priorities(task),
            stats_key: k.stats(task),
            seq: 0,
        }
    }

    /// One sample request; the reply may say `Retry`.
    pub fn try_sample(&self, batch_size: u32, timeout: Duration) -> Result<SampleReply, BusError> {
        let req = SampleRequest {
            task: self.task,
            batch_size,
        };
        Ok(self.bus.query(&self.sample_key, &req, timeout)?.body)
    }

    /// Sends one sample request without waiting for its reply.
    pub fn start_sample(
        &self,
        batch_size: u32,
        timeout: Duration,
    ) -> Result<PendingReply<SampleReply>, BusError> {
        let req = SampleRequest {
            task: self.task,
            batch_size,
        };
        self.bus.query_start(&self.sample_key, &req, timeout)
    }

    /// A sampler that keeps `in_flight` requests outstanding.
    pub fn pipelined(&self, batch_size: u32, in_flight: usize, timeout: Duration) -> Pipelined {
        Pipelined {
            client: self.clone(),
            batch_size,
            depth: in_flight.max(1),
            timeout,
            pending: VecDeque::new(),
        }
    }

    /// Samples a batch, asking again while the replay says `Retry` or does not answer,
    /// until `patience` has passed.
    pub fn sample(&self, batch_size: u32, patience: Duration) -> Result<SampleReply, ClientError> {
        let start = Instant::now();
        let mut reason;
        loop {
            let per_try = Duration::from_secs(10).min(patience.max(Duration::from_millis(100)));
            match self.try_sample(batch_size, per_try) {
                Ok(r) if r.status == SampleStatus::Ok => return Ok(r),
                Ok(r) => {
                    reason = match r.status {
                        SampleStatus::Retry { reason } => reason,
                        SampleStatus::Ok => unreachable!(),
                    }
                }
                Err(e) => {
                    reason = e.to_string();
                    std::thread::sleep(Duration::from_millis(50));
                }
            }
            if start.elapsed() >= patience {
                return Err(ClientError::NotServed {
                    task: self.task,
                    waited: start.elapsed(),
                    reason,
                });
            }
        }
    }

    /// Sends new priorities for sampled keys.
    pub fn update_priorities(&mut self, updates: Vec<KeyPriority>) -> Result<(), BusError> {
        self.seq += 1;
        self.bus.put(
            &self.priorities_key,
            self.seq,
            0,
            &PriorityUpdate {
                task: self.task,
                updates,
            },
        )
    }

    /// The table's counters.
    pub fn stats(&self, timeout: Duration) -> Result<StatsReply, BusError> {
        Ok(self
            .bus
            .query(&self.stats_key, &StatsRequest { task: self.task }, timeout)?
            .body)
    }
}

/// Sample replies with several requests in flight: while one reply is decoded and used,
/// the replay already draws the next batches (Reverb's samplers keep
/// `max_in_flight_samples_per_worker` items outstanding the same way). Requests still
/// in flight when it is dropped were drawn by the replay (and count towards its
/// samples-per-insert ratio) but are never used.
pub struct Pipelined {
    client: ReplayClient,
    batch_size: u32,
    depth: usize,
    timeout: Duration,
    pending: VecDeque<PendingReply<SampleReply>>,
}

impl Pipelined {
    /// The next reply in request order (it may say `Retry`); tops the pipeline up first.
    pub fn next_reply(&mut self) -> Result<SampleReply, BusError> {
        while self.pending.len() < self.depth {
            let p = self.client.start_sample(self.batch_size, self.timeout)?;
            self.pending.push_back(p);
        }
        let first = self
            .pending
            .pop_front()
            .expect("the pipeline was just filled");
        Ok(first.wait()?.body)
    }
}
