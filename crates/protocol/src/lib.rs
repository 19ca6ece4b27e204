//! The wire messages and the four shared handlers of carta-volume — FileList,
//! BigFileDimensions (the reply to FileSelect, with FileStatus after it for a big cube), Volume
//! and Image — written once for every host.
//!
//! A host creates one [`Service`] (served root, worker pool, read-only caches, the GPU
//! renderer) and one [`Session`] per connection, gives each inbound frame to
//! [`Session::on_message`] and implements a [`Sink`] through which replies leave, from any
//! thread. Work never runs on the host's thread; sends are paced by what the host reports
//! written and buffered ([`Session::on_sent`], [`Session::on_drain`]). `docs/protocol.md` is the
//! wire specification.
//!
//! Where things are: `service.rs` (what sessions share), `session.rs` (what a host calls),
//! `lanes.rs` (the serial lane and the frame lane), `pacing.rs` (the send window), `config.rs`
//! (settings and their one rule), `workers.rs` (the pool and the exit path), `guard.rs`
//! (panics to Errors), and one module per handler: `list.rs`, `select.rs`, `volume.rs`,
//! `image.rs`; `quick.rs` is the big-cube path (estimates, the background pass, FileStatus).
//!
//! This crate must not know uWebSockets, C++ or any transport: hosts hand it bytes and take
//! bytes back.

#![deny(missing_docs)]

mod config;
mod error;
#[cfg(test)]
mod fault_tests;
mod files;
#[doc(hidden)]
pub mod fuzzing;
mod guard;
mod image;
mod lanes;
mod list;
pub mod messages;
mod pacing;
mod quick;
mod select;
mod service;
mod session;
mod volume;
mod workers;

pub use config::{Config, Limits, MAX_WORKER_THREADS};
pub use error::{ErrorCode, ProtocolError, Result};
pub use files::ServedRoot;
pub use guard::panic_message;
pub use messages::{split_binary_frame, Request};
pub use service::{Outbound, Service, Sink, SHUTDOWN_WAIT};
pub use session::Session;
pub use workers::prepare_for_exit;
