//! The frame renderer of carta-volume: renders exactly the client's view of a cube — its
//! camera, transfer function, crop and frame size — at the level of detail the view needs.
//!
//! A JSON [`ImageRequest`] is validated into a [`Scene`] (a degenerate request is refused with
//! the field it concerns); [`choose_level`] picks the coarsest level whose voxels are no larger
//! than a pixel's footprint; a [`LevelVolume`] is that level's voxels over the crop box, placed
//! in VTK's world space (full-resolution voxel `(i, j, k)` at `(i·sx, j·sy, k·sz)`).
//! [`reference::render`] is the CPU reference: the semantics written plainly in f64 with a
//! chosen step, against which faster renderers are judged. The wgpu ray caster ([`gpu`])
//! renders the same scenes: `gpu/adapter.rs` picks the device, `gpu/cache.rs` keeps volume
//! textures, `gpu/skip.rs` builds what empty-space skipping reads, `gpu/layout.rs` packs the
//! uniforms `gpu/raycast.wgsl` reads, `gpu/mod.rs` draws and reads back. Where there is no
//! hardware GPU the native CPU ray caster ([`cpu`]) draws the same frames, in tiles that
//! sessions' frames share by drawing time and that a cancelled frame stops between; [`Renderer`] is
//! the one a process uses.
//!
//! The renderer knows levels and bricks as arrays; it must not know files or sockets.
#![deny(missing_docs)]

pub mod cpu;
pub mod encode;
mod error;
pub mod gpu;
mod lod;
pub mod reference;
mod renderer;
pub mod request;
pub mod transfer;
pub mod volume;

pub use cpu::{Cancel, CpuRenderer};
pub use error::{RenderError, Result};
pub use gpu::{GpuRenderer, Timings};
pub use lod::choose_level;
pub use reference::{psnr, Frame};
pub use renderer::{Renderer, RendererChoice};
pub use request::{Camera, ImageFormat, ImageRequest, RenderMode, Scene};
pub use transfer::TransferFunction;
pub use volume::LevelVolume;
