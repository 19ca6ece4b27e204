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

    /// Pixel `(x, y)`'s RGBA bytes and its depth (+∞ without a depth image).
    pub(crate) fn pixel(&self, x: u32, y: u32) -> ([u8; 4], f32) {
        let index = (y * self.width + x) as usize;
        let rgba = self.rgba[index * 4..][..4].try_into().expect("four bytes a pixel");
        (rgba, self.depth.as_ref().map_or(f32::INFINITY, |depth| depth[index]))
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

/// Mean SSIM of the luminance (BT.601 weights) of two images of `width × height` pixels over
/// 8×8 windows at a stride of 4: `a` of `a_channels` bytes a pixel, `b` of `b_channels` (RGB or
/// RGBA) — what the tests and benchmarks compare a decoded movie frame or a proxy with a still
/// by.
pub fn ssim(
    a: &[u8],
    a_channels: usize,
    b: &[u8],
    b_channels: usize,
    width: usize,
    height: usize,
) -> f64 {
    let luma = |p: &[u8], c: usize, i: usize| {
        0.299 * p[c * i] as f64 + 0.587 * p[c * i + 1] as f64 + 0.114 * p[c * i + 2] as f64
    };
    let (c1, c2) = ((0.01f64 * 255.0).powi(2), (0.03f64 * 255.0).powi(2));
    let (mut total, mut windows) = (0.0, 0usize);
    for y0 in (0..height.saturating_sub(7)).step_by(4) {
        for x0 in (0..width.saturating_sub(7)).step_by(4) {
            let (mut sa, mut sb, mut saa, mut sbb, mut sab) = (0.0, 0.0, 0.0, 0.0, 0.0);
            for y in y0..y0 + 8 {
                for x in x0..x0 + 8 {
                    let (va, vb) =
                        (luma(a, a_channels, y * width + x), luma(b, b_channels, y * width + x));
                    sa += va;
                    sb += vb;
                    saa += va * va;
                    sbb += vb * vb;
                    sab += va * vb;
                }
            }
            let (ma, mb) = (sa / 64.0, sb / 64.0);
            let (va, vb, cov) = (saa / 64.0 - ma * ma, sbb / 64.0 - mb * mb, sab / 64.0 - ma * mb);
            total += ((2.0 * ma * mb + c1) * (2.0 * cov + c2))
                / ((ma * ma + mb * mb + c1) * (va + vb + c2));
            windows += 1;
        }
    }
    total / windows.max(1) as f64
}

/// The pixels of even column and row of `frame` (and their depths): what a progressive
/// request's preview holds ([`crate::Pixels::Preview`]).
pub fn even_pixels(frame: &Frame) -> Frame {
    let (width, height) = (frame.width.div_ceil(2), frame.height.div_ceil(2));
    let source = |x: u32, y: u32| (2 * y * frame.width + 2 * x) as usize;
    let mut rgba = Vec::with_capacity(width as usize * height as usize * 4);
    for y in 0..height {
        for x in 0..width {
            rgba.extend_from_slice(&frame.rgba[source(x, y) * 4..][..4]);
        }
    }
    let depth = frame.depth.as_ref().map(|depth| {
        (0..height)
            .flat_map(|y| (0..width).map(move |x| (x, y)))
            .map(|(x, y)| depth[source(x, y)])
            .collect()
    });
    Frame { width, height, rgba, depth }
}
