//! Periodic snapshots of what the log alone does not hold: current priorities,
//! rate-limiter counters and per-sender sequence state. Written atomically
//! (temporary file, fsync, rename).

use armada_core::wire::KeyPriority;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

const MAGIC: &[u8; 4] = b"ARSN";

/// Sequence bookkeeping for one sender.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SenderState {
    pub first_seq: u64,
    pub last_seq: u64,
    pub stored: u64,
    pub duplicates: u64,
}

/// The CRC-32 a snapshot and a log record carry over their bytes.
pub fn checksum(bytes: &[u8]) -> u32 {
    crc32fast::hash(bytes)
}

/// The snapshot file's content.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Snapshot {
    /// Keys below this were inserted when the snapshot was taken.
    pub next_key: u64,
    pub inserts: u64,
    pub samples: u64,
    pub sampled_items: u64,
    pub priorities: Vec<KeyPriority>,
    pub senders: BTreeMap<String, SenderState>,
}

fn config() -> impl bincode::config::Config {
    bincode::config::standard().with_limit::<{ 1 << 31 }>()
}

impl Snapshot {
    /// Writes atomically to `path`.
    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        let body = bincode::serde::encode_to_vec(self, config()).map_err(std::io::Error::other)?;
        let tmp = path.with_extension("tmp");
        {
            let mut f = std::fs::File::create(&tmp)?;
            f.write_all(MAGIC)?;
            f.write_all(&crc32fast::hash(&body).to_le_bytes())?;
            f.write_all(&body)?;
            f.sync_all()?;
        }
        std::fs::rename(&tmp, path)?;
        if let Some(dir) = path.parent()
            && let Ok(d) = std::fs::File::open(dir)
        {
            let _ = d.sync_all();
        }
        Ok(())
    }

    /// Reads `path`: `Ok(None)` if absent, an error naming the file if damaged.
    pub fn read(path: &Path) -> Result<Option<Self>, String> {
        let bytes = match std::fs::read(path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(format!("{}: {e}", path.display())),
        };
        Self::from_bytes(&bytes)
            .map(Some)
            .map_err(|e| format!("{}: {e}", path.display()))
    }

    /// Decodes a snapshot file's bytes (magic, checksum, body).
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, String> {
        if bytes.len() < 8 || &bytes[..4] != MAGIC {
            return Err("not an Armada replay snapshot".into());
        }
        let crc = u32::from_le_bytes(bytes[4..8].try_into().expect("4 bytes"));
        if crc32fast::hash(&bytes[8..]) != crc {
            return Err("checksum mismatch".into());
        }
        let (s, _): (Snapshot, usize) = armada_core::wire::decode_bounded(&bytes[8..])?;
        Ok(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_damage_detection() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("snapshot.bin");
        assert_eq!(Snapshot::read(&p).unwrap(), None);
        let s = Snapshot {
            next_key: 5,
            inserts: 5,
            samples: 9,
            sampled_items: 9,
            priorities: vec![KeyPriority {
                key: 4,
                priority: 0.5,
            }],
            senders: [("a".to_string(), SenderState::default())].into(),
        };
        s.write(&p).unwrap();
        assert_eq!(Snapshot::read(&p).unwrap(), Some(s));
        let mut b = std::fs::read(&p).unwrap();
        let n = b.len();
        b[n - 1] ^= 1;
        std::fs::write(&p, b).unwrap();
        let err = Snapshot::read(&p).unwrap_err();
        assert!(
            err.contains("snapshot.bin") && err.contains("checksum"),
            "{err}"
        );
    }
}
