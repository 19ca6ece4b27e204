//! The frame renderer of carta-volume: renders exactly the client's view of a cube — its
//! camera, transfer function, crop and frame size — at the level of detail the view needs.
//!
//! A JSON [`ImageRequest`] is validated into a [`Scene`] (a degenerate request is refused with
//! the field it concerns; `transfer.rs` holds the transfer function and its request);
//! [`choose_level`] picks the coarsest level whose voxels are no larger than a pixel's
//! footprint; a [`LevelVolume`] is that level's voxels over the crop box, placed in VTK's world
//! space (full-resolution voxel `(i, j, k)` at `(i·sx, j·sy, k·sz)`).
//!
//! What every ray caster shares is backend-neutral: the scene (`request.rs`, `transfer.rs`,
//! `lod.rs`), ray geometry ([`geometry`]), the transfer function's lookup table (`lut.rs`), the
//! skip blocks (`skip.rs`) and what a frame is ([`Frame`], [`Timings`], [`VolumeKey`],
//! [`psnr`]). The ray casters are leaves over it: [`reference::render`], the CPU reference (the
//! semantics written plainly in f64 with a chosen step, against which faster renderers are
//! judged); the native CPU ray caster ([`cpu`]), which draws where there is no hardware GPU, in
//! tiles that sessions' frames share by drawing time and that a cancelled frame stops between;
//! and with the `gpu` feature (on by default) the wgpu ray caster (`gpu`: `adapter.rs` picks
//! the device, `cache.rs` keeps volume textures, `layout.rs` packs the uniforms `raycast.wgsl`
//! reads). A crop one plane thick (a 2-D image, one channel) is drawn as a plane by one rule for
//! all of them ([`plane`]). A source finder's mask shows in every one by the same rule
//! ([`labels`]: a colour per source, the rest dimmed), and isosurfaces by one rule too
//! ([`iso`]: bisected crossings, gradient-lit). [`Renderer`] is the one a process uses.
//!
//! `movie.rs` encodes frames as an MP4 movie (H.264 by OpenH264, built from source).
//!
//! The renderer knows levels and bricks as arrays; it must not know files or sockets.
#![deny(missing_docs)]

pub mod cpu;
pub mod encode;
mod error;
mod frame;
pub mod geometry;
#[cfg(feature = "gpu")]
pub mod gpu;
pub mod iso;
pub mod labels;
mod lod;
mod lut;
pub mod movie;
pub mod plane;
pub mod reference;
mod renderer;
pub mod request;
mod skip;
pub mod transfer;
pub mod volume;

pub use cpu::{Cancel, CpuRenderer};
pub use error::{RenderError, Result};
pub use frame::{even_pixels, psnr, ssim, Frame, Timings, VolumeKey};
#[cfg(feature = "gpu")]
pub use gpu::GpuRenderer;
pub use labels::{LabelVolume, MaskRequest, MaskStyle, MaskView};
pub use lod::choose_level;
pub use renderer::{Renderer, RendererChoice};
pub use request::{Camera, ImageFormat, ImageRequest, Pixels, RenderMode, Scene};
pub use skip::{BlockRanges, FAR, SKIP_BLOCK};
pub use transfer::{TransferFunction, TransferRequest};
pub use volume::LevelVolume;
