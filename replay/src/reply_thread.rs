//! Sample replies encoded and sent on a thread of their own, so that a table's worker
//! does not spend its time (a batch of 256 push-grasp items is about 14 MB) serialising
//! while inserts and their acknowledgements wait. The items share the table's
//! observations (`Arc`), so a queued reply holds no copy.

use armada_bus::Responder;
use armada_core::Task;
use armada_core::wire::SampleReply;
use std::sync::mpsc::{SyncSender, sync_channel};
use std::thread::JoinHandle;

/// Replies queued before the worker waits for the reply thread.
const QUEUE: usize = 64;

/// A reply to send, and whom to.
type Job = (Responder, SampleReply);

/// The reply thread of one table; replies inline when it could not be started.
pub struct ReplyThread {
    thread: Option<(SyncSender<Job>, JoinHandle<()>)>,
}

impl ReplyThread {
    pub fn start(task: Task) -> Self {
        let (tx, rx) = sync_channel::<Job>(QUEUE);
        let spawned = std::thread::Builder::new()
            .name(format!("replay-{task}-replies"))
            .spawn(move || {
                for (responder, reply) in rx {
                    responder.reply(&reply);
                }
            });
        match spawned {
            Ok(handle) => Self {
                thread: Some((tx, handle)),
            },
            Err(e) => {
                tracing::warn!(table = %task, "no reply thread ({e}); replies are sent inline");
                Self { thread: None }
            }
        }
    }

    /// Queues `reply` for `responder` (inline if the thread is gone).
    pub fn send(&self, responder: Responder, reply: SampleReply) {
        let Some((tx, _)) = &self.thread else {
            return responder.reply(&reply);
        };
        if let Err(e) = tx.send((responder, reply)) {
            let (responder, reply) = e.0;
            responder.reply(&reply);
        }
    }
}

/// Sends every queued reply before returning.
impl Drop for ReplyThread {
    fn drop(&mut self) {
        if let Some((tx, handle)) = self.thread.take() {
            drop(tx);
            let _ = handle.join();
        }
    }
}
