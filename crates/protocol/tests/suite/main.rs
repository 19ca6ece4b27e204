//! The protocol's tests, one binary: the handlers in process, host images, pacing, quick opening,
//! catalogues, slices and spectra, and the two that need a process of their own (exit, threads).

mod catalogue;
mod common;
#[cfg(feature = "deadlock-detection")]
mod deadlock;
mod docs;
mod exit;
mod handlers;
mod host_images;
mod iso;
mod movie;
#[path = "../../../../tests/support/own_process.rs"]
mod own_process;
mod pacing;
mod quick_open;
mod slices;
mod sources;
mod threads;
