//! The CPU reference renderer: the renderer's semantics written plainly, in f64, with a step the
//! caller chooses (fine, to judge faster renderers against it). No skipping, no early exit
//! before the accumulated opacity is indistinguishable from 1.

use glam::DVec3;
use rayon::prelude::*;

use crate::request::{RenderMode, Scene};
use crate::volume::LevelVolume;

/// An RGBA frame, 8 bits per channel, rows top to bottom.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Frame {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width × height × 4` bytes.
    pub rgba: Vec<u8>,
}

/// The world box the scene shows: from the first to the last full-resolution voxel centre of
/// the crop.
pub fn world_bounds(scene: &Scene) -> (DVec3, DVec3) {
    let c = scene.crop;
    let low = DVec3::new(c[0] as f64, c[2] as f64, c[4] as f64) * scene.spacing;
    let high = DVec3::new((c[1] - 1) as f64, (c[3] - 1) as f64, (c[5] - 1) as f64) * scene.spacing;
    (low, high)
}

/// Where a ray enters and leaves a box (`None` when it misses or the box is behind it).
pub fn intersect(origin: DVec3, direction: DVec3, low: DVec3, high: DVec3) -> Option<(f64, f64)> {
    let mut enter = 0f64;
    let mut leave = f64::INFINITY;
    for axis in 0..3 {
        let d = direction[axis];
        if d.abs() < 1e-300 {
            if origin[axis] < low[axis] || origin[axis] > high[axis] {
                return None;
            }
            continue;
        }
        let (mut a, mut b) = ((low[axis] - origin[axis]) / d, (high[axis] - origin[axis]) / d);
        if a > b {
            std::mem::swap(&mut a, &mut b);
        }
        enter = enter.max(a);
        leave = leave.min(b);
    }
    (enter <= leave).then_some((enter, leave))
}

/// PCG's output function (Jarzynski & Olano, 2020): a 32-bit hash the ray caster's shader
/// computes identically, so both start their rays at the same offsets.
fn hash(x: u32) -> u32 {
    let state = x.wrapping_mul(747_796_405).wrapping_add(2_891_336_453);
    let word = ((state >> ((state >> 28) + 4)) ^ state).wrapping_mul(277_803_737);
    (word >> 22) ^ word
}

/// A repeatable offset in [0, 1) for a pixel's first sample.
pub fn jitter(column: u32, row: u32, seed: u32) -> f64 {
    let h = hash(hash(column ^ hash(row)) ^ seed);
    (h >> 8) as f64 / 16_777_216.0
}

/// The world step for a level: `scene.step` of its smallest voxel side.
pub fn world_step(scene: &Scene, volume: &LevelVolume) -> f64 {
    let side = |axis: usize| volume.factors[axis] as f64 * scene.spacing[axis];
    scene.step * side(0).min(side(1)).min(side(2))
}

/// Renders `scene` from `volume` with samples `step` world units apart.
pub fn render(scene: &Scene, volume: &LevelVolume, step: f64) -> Frame {
    let (low, high) = world_bounds(scene);
    let (width, height) = (scene.width, scene.height);
    let mut rgba = vec![0u8; width as usize * height as usize * 4];
    rgba.par_chunks_mut(width as usize * 4).enumerate().for_each(|(row, line)| {
        for column in 0..width {
            let color = shade(scene, volume, step, low, high, column, row as u32);
            let pixel = &mut line[column as usize * 4..column as usize * 4 + 4];
            for channel in 0..3 {
                pixel[channel] = (color[channel].clamp(0.0, 1.0) * 255.0).round() as u8;
            }
            pixel[3] = 255;
        }
    });
    Frame { width, height, rgba }
}

fn shade(
    scene: &Scene,
    volume: &LevelVolume,
    step: f64,
    low: DVec3,
    high: DVec3,
    column: u32,
    row: u32,
) -> DVec3 {
    let (origin, direction) =
        scene.camera.ray(column as f64, row as f64, scene.width, scene.height);
    let Some((enter, leave)) = intersect(origin, direction, low, high) else {
        return scene.background;
    };
    let transfer = &scene.transfer;
    let mut t = enter + jitter(column, row, scene.jitter_seed) * step;
    match scene.mode {
        RenderMode::Composite => {
            let mut color = DVec3::ZERO;
            let mut alpha = 0f64;
            while t <= leave && alpha < 1.0 - 1e-9 {
                let value =
                    volume.sample(volume.local_index(origin + t * direction, scene.spacing));
                if !value.is_nan() {
                    let a = transfer.opacity_over(value, step);
                    color += (1.0 - alpha) * a * transfer.color(value);
                    alpha += (1.0 - alpha) * a;
                }
                t += step;
            }
            color + (1.0 - alpha) * scene.background
        }
        RenderMode::Mip => {
            let mut maximum = f64::NEG_INFINITY;
            while t <= leave {
                let value =
                    volume.sample(volume.local_index(origin + t * direction, scene.spacing));
                if value > maximum {
                    maximum = value;
                }
                t += step;
            }
            if maximum == f64::NEG_INFINITY {
                return scene.background;
            }
            let a = transfer.opacity(maximum);
            a * transfer.color(maximum) + (1.0 - a) * scene.background
        }
    }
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
