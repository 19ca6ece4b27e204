//! What every ray caster hands back, and how frames are compared: the RGBA [`Frame`], where its
//! time went ([`Timings`]), the [`VolumeKey`] a renderer keeps a volume under between frames,
//! and [`psnr`].

use std::time::Duration;

/// An RGBA frame, 8 bits per channel, rows top to bottom.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width × height × 4` bytes.
    pub rgba: Vec<u8>,
    /// When the scene asked for it, per pixel (rows top to bottom) the depth of the emission
    /// the pixel shows, in world units along the view direction from the eye
    /// ([`Camera::depth_of`]): in composite frames where the accumulated opacity first reaches
    /// one half; in MIP frames, when the maximum's opacity is at least one half, the nearest
    /// sample holding it (on a plateau of equal values rounding may pick another point of it;
    /// past the transfer function's last point, where every value is drawn alike, the first
    /// sample there); `+∞` where there is no such point (a client's geometry there is in front).
    ///
    /// [`Camera::depth_of`]: crate::Camera::depth_of
    pub depth: Option<Vec<f32>>,
}

impl Frame {
    /// A frame of `rgba` pixels without a depth image.
    pub fn new(width: u32, height: u32, rgba: Vec<u8>) -> Frame {
        Frame { width, height, rgba, depth: None }
    }
}

/// Where a frame's time went.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Timings {
    /// Creating and filling the volume texture (zero when it was cached).
    pub upload: Duration,
    /// The ray-casting dispatch, until the GPU finished it.
    pub render: Duration,
    /// Copying the pixels back to the CPU.
    pub readback: Duration,
}

/// Identifies a volume a renderer keeps between frames (a texture, a prepared CPU volume): the
/// caller's id of the data and which level and box of it the volume holds. The same key must
/// always mean the same voxels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct VolumeKey {
    /// The caller's id of the data (a cube opened once keeps its id).
    pub data: u64,
    /// The level's XY factor.
    pub xy: u32,
    /// The level's Z factor.
    pub z: u32,
    /// The box's first voxel in level coordinates, `[x, y, z]`.
    pub start: [usize; 3],
    /// The box's extent in level voxels, `[x, y, z]`.
    pub extent: [usize; 3],
}

/// Peak signal-to-noise ratio of `a` against `b` over the RGB channels, in dB (infinite when
/// identical).
pub fn psnr(a: &Frame, b: &Frame) -> f64 {
    assert_eq!((a.width, a.height), (b.width, b.height), "frames of different sizes");
    let mut squares = 0f64;
    let mut count = 0usize;
    for (pa, pb) in a.rgba.chunks_exact(4).zip(b.rgba.chunks_exact(4)) {
        for channel in 0..3 {
            let d = pa[channel] as f64 - pb[channel] as f64;
            squares += d * d;
            count += 1;
        }
    }
    let mse = squares / count as f64;
    if mse == 0.0 {
        f64::INFINITY
    } else {
        10.0 * (255.0 * 255.0 / mse).log10()
    }
}
