//! The wire messages and the shared handlers of carta-volume — eleven requests: FileList,
//! FileSelect (answered by BigFileDimensions; a source finder's mask beside the cube), FileStatus
//! (a big cube's exact pass), Coordinates (voxel ↔ world), Catalogue (a source list placed in the
//! cube), Slice (a plane through the cube), Spectrum (a spaxel's or a region's), Sources (the
//! mask's sources measured), Volume, Image and Movie (stills along an orbit or a path, as MP4)
//! — written once for every host.
//!
//! A host creates one [`Service`] (served root, worker pool, read-only caches, the GPU
//! renderer) and one [`Session`] per connection ([`Session::open`]), gives each inbound frame to
//! [`Session::on_message`] and implements a [`Sink`] through which replies leave, from any
//! thread. Work never runs on the host's thread; sends are paced by what the host reports
//! written and buffered ([`Session::on_sent`], [`Session::on_drain`]). `docs/protocol.md` is the
//! wire specification.
//!
//! Where things are, leaves first (no module uses one above it): `outbound.rs` (the message
//! and the sink), `error.rs`, `messages.rs` (the wire types and parsing), `config.rs` (settings
//! and their one rule), `files.rs` (the served root), `guard.rs` (panics to Errors),
//! `workers.rs` (the pool and the exit path), `noise.rs` (the robust σ); then `service.rs`
//! (what sessions share) and `estimates.rs` (big cubes: estimates, the background pass); then
//! `handlers/` (each request to its reply, from the service and the selected cube); and on
//! top `session/` (what a host calls: its two lanes in `lanes.rs`, the send window in
//! `pacing.rs`).
//!
//! This crate must not know uWebSockets, C++ or any transport: hosts hand it bytes and take
//! bytes back.

#![deny(missing_docs)]

mod catalogue;
mod config;
#[cfg(feature = "deadlock-detection")]
mod deadlock;
mod error;
mod estimates;
#[cfg(test)]
mod fault_tests;
mod files;
#[doc(hidden)]
pub mod fuzzing;
mod guard;
mod handlers;
pub mod messages;
mod noise;
mod outbound;
mod service;
mod session;
mod workers;

pub use config::{Config, Limits, MAX_WORKER_THREADS};
pub use error::{ErrorCode, ProtocolError, Result};
pub use files::ServedRoot;
pub use guard::panic_message;
pub use handlers::movie::{movie_file, MAX_MOVIE_PIXELS};
pub use messages::{split_binary_frame, Framing, Request};
pub use outbound::{Outbound, Sink};
pub use service::{Service, SHUTDOWN_WAIT};
pub use session::Session;
pub use workers::prepare_for_exit;
