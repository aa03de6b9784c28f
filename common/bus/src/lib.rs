//! The Zenoh bus every networked role uses, and the weight broadcast over it.
//!
//! - [`session`]: one wrapper over a Zenoh session, typed by the wire protocol of
//!   `armada-core` (publish with chunking, subscribe with reassembly and validation,
//!   request–reply, liveliness);
//! - [`weights`]: the learner's weight broadcast and the actors' receiver.
//!
//! The environments and the networks build without it.

#![forbid(unsafe_code)]

pub mod session;
pub mod weights;

pub use session::{
    Bus, BusError, Limits, PendingReply, Publisher, Reassembler, Responder, Subscription,
    zenoh_config,
};
