//! The envelope every message travels in, and the decoder for untrusted bytes.
//!
//! Layout: `bincode(Header) ++ bincode(body)`, bincode 2 standard configuration.
//! The header is decoded first, so a message of the wrong kind or schema is refused
//! before its body is looked at. Decoding never panics; every failure maps to one of a
//! small, fixed set of reasons used as the `reason` label of
//! `armada_messages_rejected_total`.

use bincode::enc::write::{SizeWriter, Writer};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// First four bytes of every Armada message.
pub const MAGIC: [u8; 4] = *b"ARMD";
/// Bumped on any incompatible change of a message layout.
pub const SCHEMA_VERSION: u16 = 1;
/// Hard ceiling on what bincode may claim while decoding one message (1 GiB); the
/// limit of one decode is far lower, see [`claim_limit`].
const BINCODE_LIMIT: usize = 1 << 30;
/// What decoding a header may claim: a sender id is one short key chunk.
const HEADER_LIMIT: usize = 4096;
/// Decoded structures may take more memory than their bytes (a varint `u64` is one
/// byte on the wire and eight in memory); bincode may claim this many times the
/// message's length, and never more than this many times the key's `max_len`.
pub const CLAIM_FACTOR: usize = 16;

/// What a message is; the receiver checks it against what the key carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[repr(u8)]
pub enum MessageKind {
    Transition = 1,
    Ack = 2,
    SampleRequest = 3,
    SampleReply = 4,
    PriorityUpdate = 5,
    Weights = 6,
    Chunk = 7,
    StatsRequest = 8,
    StatsReply = 9,
    WeightsRequest = 10,
}

impl MessageKind {
    pub fn as_str(self) -> &'static str {
        match self {
            MessageKind::Transition => "transition",
            MessageKind::Ack => "ack",
            MessageKind::SampleRequest => "sample_request",
            MessageKind::SampleReply => "sample_reply",
            MessageKind::PriorityUpdate => "priority_update",
            MessageKind::Weights => "weights",
            MessageKind::Chunk => "chunk",
            MessageKind::StatsRequest => "stats_request",
            MessageKind::StatsReply => "stats_reply",
            MessageKind::WeightsRequest => "weights_request",
        }
    }
}

/// The fixed part in front of every message.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Header {
    pub magic: [u8; 4],
    pub schema: u16,
    pub kind: MessageKind,
    /// Who sent it (one key chunk, e.g. `actor-0`).
    pub sender: String,
    /// Per-sender sequence number (transitions: the dedup key; others: informative).
    pub seq: u64,
    /// Transitions: the behaviour policy's version; weights: the version they carry.
    pub policy_version: u64,
}

/// A typed body that knows its kind and how to check itself after decoding.
pub trait Message: Serialize + DeserializeOwned {
    const KIND: MessageKind;
    /// Semantic checks bincode cannot make (sizes agree, numbers finite, ...).
    fn validate(&self) -> Result<(), String> {
        Ok(())
    }
}

/// A decoded message: header plus typed body.
#[derive(Debug, Clone, PartialEq)]
pub struct Envelope<T> {
    pub header: Header,
    pub body: T,
}

/// Why bytes were refused. `reason()` is the metric label.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum DecodeError {
    #[error("message of {len} bytes exceeds the limit of {max}")]
    Oversized { len: usize, max: usize },
    #[error("malformed header: {0}")]
    MalformedHeader(String),
    #[error("bad magic {0:?}")]
    BadMagic([u8; 4]),
    #[error("schema version {got}, this build speaks {SCHEMA_VERSION}")]
    BadVersion { got: u16 },
    #[error("expected a {expected} message, got {got}")]
    WrongKind {
        expected: &'static str,
        got: &'static str,
    },
    #[error("malformed {kind} body: {message}")]
    MalformedBody { kind: &'static str, message: String },
    #[error("{0} trailing bytes after the message")]
    TrailingBytes(usize),
    #[error("invalid {kind} message: {message}")]
    Invalid { kind: &'static str, message: String },
    #[error("partial messages hold {held} bytes, the budget is {budget}")]
    OverBudget { held: usize, budget: usize },
}

impl DecodeError {
    /// Bounded label for `armada_messages_rejected_total{reason}`.
    pub fn reason(&self) -> &'static str {
        match self {
            DecodeError::Oversized { .. } => "oversized",
            DecodeError::MalformedHeader(_) => "malformed",
            DecodeError::BadMagic(_) => "bad_magic",
            DecodeError::BadVersion { .. } => "bad_version",
            DecodeError::WrongKind { .. } => "wrong_kind",
            DecodeError::MalformedBody { .. } => "malformed",
            DecodeError::TrailingBytes(_) => "trailing_bytes",
            DecodeError::Invalid { .. } => "invalid",
            DecodeError::OverBudget { .. } => "over_budget",
        }
    }
}

type Bincode<const N: usize> = bincode::config::Configuration<
    bincode::config::LittleEndian,
    bincode::config::Varint,
    bincode::config::Limit<N>,
>;

fn config() -> Bincode<BINCODE_LIMIT> {
    bincode::config::standard().with_limit::<BINCODE_LIMIT>()
}

/// The allocation bound of one decode of `len` bytes under a key's `max_len`:
/// `CLAIM_FACTOR` × the smaller, at least 4 KiB, at most [`BINCODE_LIMIT`]. A field that
/// claims more (a 30-byte message announcing a 1 GiB string) is refused before any
/// allocation.
pub fn claim_limit(len: usize, max_len: usize) -> usize {
    len.min(max_len)
        .saturating_mul(CLAIM_FACTOR)
        .clamp(HEADER_LIMIT, BINCODE_LIMIT)
}

/// Decodes a bincode `T` (standard config) from untrusted bytes — a log record, a
/// snapshot — with the allocation bound of [`claim_limit`] for their length.
pub fn decode_bounded<T: DeserializeOwned>(bytes: &[u8]) -> Result<(T, usize), String> {
    decode_limited(bytes, claim_limit(bytes.len(), usize::MAX)).map_err(|e| e.to_string())
}

/// Decodes a `T` with bincode's limit set to the smallest power of four at or above
/// `limit` (bincode takes its limit as a constant).
fn decode_limited<T: DeserializeOwned>(
    bytes: &[u8],
    limit: usize,
) -> Result<(T, usize), bincode::error::DecodeError> {
    macro_rules! tiers {
        ($($bits:literal),*) => {
            $(if limit <= 1usize << $bits {
                return bincode::serde::decode_from_slice(
                    bytes,
                    bincode::config::standard().with_limit::<{ 1usize << $bits }>(),
                );
            })*
        };
    }
    tiers!(12, 14, 16, 18, 20, 22, 24, 26, 28);
    bincode::serde::decode_from_slice(bytes, config())
}

/// Encodes `body` behind a header. Encoding our own types cannot fail.
pub fn encode<T: Message>(sender: &str, seq: u64, policy_version: u64, body: &T) -> Vec<u8> {
    let header = Header {
        magic: MAGIC,
        schema: SCHEMA_VERSION,
        kind: T::KIND,
        sender: sender.to_owned(),
        seq,
        policy_version,
    };
    // One buffer of the exact size: a counting pass first (blobs only add their
    // lengths), so large messages are written once, not regrown and copied.
    let mut size = SizeWriter::default();
    bincode::serde::encode_into_writer(&header, &mut size, config()).expect("header encodes");
    bincode::serde::encode_into_writer(body, &mut size, config()).expect("message body encodes");
    let mut out = Vec::with_capacity(size.bytes_written);
    bincode::serde::encode_into_writer(&header, Append(&mut out), config())
        .expect("header encodes");
    bincode::serde::encode_into_writer(body, Append(&mut out), config())
        .expect("message body encodes");
    out
}

/// A bincode writer that appends to a `Vec`.
struct Append<'a>(&'a mut Vec<u8>);

impl Writer for Append<'_> {
    fn write(&mut self, bytes: &[u8]) -> Result<(), bincode::error::EncodeError> {
        self.0.extend_from_slice(bytes);
        Ok(())
    }
}

/// Decodes and checks only the header; returns it and the offset of the body.
pub fn decode_header(bytes: &[u8], max_len: usize) -> Result<(Header, usize), DecodeError> {
    if bytes.len() > max_len {
        return Err(DecodeError::Oversized {
            len: bytes.len(),
            max: max_len,
        });
    }
    let (header, used): (Header, usize) = decode_limited(bytes, HEADER_LIMIT)
        .map_err(|e| DecodeError::MalformedHeader(e.to_string()))?;
    if header.magic != MAGIC {
        return Err(DecodeError::BadMagic(header.magic));
    }
    if header.schema != SCHEMA_VERSION {
        return Err(DecodeError::BadVersion { got: header.schema });
    }
    crate::keys::validate_chunk(&header.sender, "sender id").map_err(|m| DecodeError::Invalid {
        kind: header.kind.as_str(),
        message: m,
    })?;
    Ok((header, used))
}

/// Decodes untrusted bytes as a `T` message: size limit, header, kind, body, no trailing
/// bytes, then `T::validate`. Never panics.
pub fn decode<T: Message>(bytes: &[u8], max_len: usize) -> Result<Envelope<T>, DecodeError> {
    let (header, used) = decode_header(bytes, max_len)?;
    if header.kind != T::KIND {
        return Err(DecodeError::WrongKind {
            expected: T::KIND.as_str(),
            got: header.kind.as_str(),
        });
    }
    let rest = &bytes[used..];
    let (body, body_used): (T, usize) = decode_limited(rest, claim_limit(rest.len(), max_len))
        .map_err(|e| DecodeError::MalformedBody {
            kind: T::KIND.as_str(),
            message: e.to_string(),
        })?;
    if body_used != rest.len() {
        return Err(DecodeError::TrailingBytes(rest.len() - body_used));
    }
    body.validate().map_err(|message| DecodeError::Invalid {
        kind: T::KIND.as_str(),
        message,
    })?;
    Ok(Envelope { header, body })
}
