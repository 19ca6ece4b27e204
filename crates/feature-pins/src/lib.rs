//! No code. This crate's dependencies ask for the features that the whole workspace turns on in
//! dependencies it shares with the CPU-only plugin, so that both cargo selections of the test
//! suite resolve them alike and build them once (`Cargo.toml` says why; `scripts/check-feature-pins`
//! keeps the list complete). Nothing may use it.
