//! What one log record holds.

use armada_core::wire::Observation;
use serde::{Deserialize, Serialize};
use serde_bytes::ByteBuf;

/// A record of the segment log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum LogRecord {
    /// An accepted transition under item `key`: its message bytes exactly as they arrived.
    Insert { key: u64, message: ByteBuf },
    /// A sequence number consumed without storing an item (its previous observation
    /// was unknown), so that resends of it are still recognised after a restart.
    Skip { sender: String, seq: u64 },
    /// Written at the head of each segment: the last observation of an open episode, so
    /// a segment never needs an older one (older segments can be deleted).
    Anchor {
        sender: String,
        episode: u64,
        next_step: u32,
        obs: Observation,
    },
}

fn config() -> impl bincode::config::Config {
    bincode::config::standard().with_limit::<{ 1 << 30 }>()
}

impl LogRecord {
    pub fn encode(&self) -> Vec<u8> {
        bincode::serde::encode_to_vec(self, config()).expect("log record encodes")
    }

    pub fn decode(bytes: &[u8]) -> Result<Self, String> {
        // Bounded by the record's length: a damaged length field cannot allocate.
        let (r, used): (LogRecord, usize) = armada_core::wire::decode_bounded(bytes)?;
        if used != bytes.len() {
            return Err(format!("{} trailing bytes", bytes.len() - used));
        }
        Ok(r)
    }
}
