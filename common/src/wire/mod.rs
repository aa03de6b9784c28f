//! The wire protocol: an envelope around typed bodies, bincode 2, bounded decoding.

mod envelope;
mod messages;
mod observation;

pub use envelope::{
    decode, decode_header, encode, DecodeError, Envelope, Header, Message, MessageKind, MAGIC,
    SCHEMA_VERSION,
};
pub use messages::*;
pub use observation::*;

#[cfg(test)]
mod tests;
