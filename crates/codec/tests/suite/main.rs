//! The codec's tests, one binary: round trips, malformed payloads, SZ3 and the interoperability
//! with zfpy and pysz.

mod common;
mod malformed;
mod roundtrip;
mod sz3;
mod zfpy_interop;
