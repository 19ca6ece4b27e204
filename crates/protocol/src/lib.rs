//! The wire messages and the four shared handlers (issue #5, not yet built): FileList,
//! BigFileDimensions, Volume and Image, written once for both hosts.
//!
//! It must not know uWebSockets, C++ or any transport: hosts hand it frames and a sink.
