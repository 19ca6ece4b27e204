//! uSockets and uWebSockets' C API (v20.58.0, plain TCP, epoll), compiled by this crate's build
//! script from the source inside the `libuwebsockets-sys` package, with that package's
//! bindgen declarations of the C API. Raw FFI only: the safe wrapper is in `crates/server`.
//!
//! It knows nothing of carta-volume.

pub use libuwebsockets_sys::*;

/// Where the uWebSockets source this crate compiled lives (with `uSockets/` and `capi/`).
pub const SOURCE_DIR: &str = env!("UWEBSOCKETS_SOURCE_DIR");
