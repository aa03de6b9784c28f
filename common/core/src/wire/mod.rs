//! The wire protocol: an envelope around typed bodies, bincode 2, bounded decoding.

mod envelope;
mod messages;
mod observation;

pub use envelope::{
    CLAIM_FACTOR, DecodeError, Envelope, Header, MAGIC, Message, MessageKind, SCHEMA_VERSION,
    claim_limit, decode, decode_bounded, decode_header, encode,
};
pub use messages::*;
pub use observation::*;

#[cfg(test)]
mod tests;
