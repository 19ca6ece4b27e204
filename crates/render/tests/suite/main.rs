//! The renderer's tests, one binary: the CPU reference, the CPU ray caster, and with the `gpu`
//! feature the wgpu ray caster, its memory and the renderer probe.

mod common;
mod cpu;
#[cfg(feature = "gpu")]
mod gpu;
mod iso;
mod masks;
#[cfg(feature = "gpu")]
mod memory;
mod movie;
// Only the GPU tests need a process of their own.
#[cfg(feature = "gpu")]
#[path = "../../../../tests/support/own_process.rs"]
mod own_process;
#[cfg(feature = "gpu")]
mod probe;
mod reference;
