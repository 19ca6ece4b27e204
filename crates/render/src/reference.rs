//! The CPU reference renderer: the renderer's semantics written plainly, in f64, with a step the
//! caller chooses (fine, to judge faster renderers against it). No skipping, no early exit
//! before the accumulated opacity is indistinguishable from 1. The depth image, when the scene
//! asks for one, is the sample's where the opacity first reaches one half (composite) or the
//! nearest sample holding the maximum — or, past the transfer function's last point, where
//! every value is drawn alike, the first sample there — when the maximum is at least half
//! opaque (MIP).

use glam::DVec3;
use rayon::prelude::*;

use crate::frame::Frame;
use crate::geometry::{intersect, jitter, world_bounds};
use crate::request::{RenderMode, Scene};
use crate::volume::LevelVolume;

/// Renders `scene` from `volume` with samples `step` world units apart.
pub fn render(scene: &Scene, volume: &LevelVolume, step: f64) -> Frame {
    let (low, high) = world_bounds(scene);
    let (width, height) = (scene.width, scene.height);
    let mut rgba = vec![0u8; width as usize * height as usize * 4];
    let mut depth = vec![f32::INFINITY; width as usize * height as usize];
    rgba.par_chunks_mut(width as usize * 4)
        .zip(depth.par_chunks_mut(width as usize))
        .enumerate()
        .for_each(|(row, (line, depth_line))| {
            for column in 0..width {
                let (color, at) = shade(scene, volume, step, low, high, column, row as u32);
                let pixel = &mut line[column as usize * 4..column as usize * 4 + 4];
                for channel in 0..3 {
                    pixel[channel] = (color[channel].clamp(0.0, 1.0) * 255.0).round() as u8;
                }
                pixel[3] = 255;
                depth_line[column as usize] = at as f32;
            }
        });
    Frame { width, height, rgba, depth: scene.depth.then_some(depth) }
}

fn shade(
    scene: &Scene,
    volume: &LevelVolume,
    step: f64,
    low: DVec3,
    high: DVec3,
    column: u32,
    row: u32,
) -> (DVec3, f64) {
    let (origin, direction) =
        scene.camera.ray(column as f64, row as f64, scene.width, scene.height);
    let Some((enter, leave)) = intersect(origin, direction, low, high) else {
        return (scene.background, f64::INFINITY);
    };
    let depth_at = |t: f64| scene.camera.depth_of(origin + t * direction);
    let transfer = &scene.transfer;
    let mut t = enter + jitter(column, row, scene.jitter_seed) * step;
    match scene.mode {
        RenderMode::Composite => {
            let mut color = DVec3::ZERO;
            let mut alpha = 0f64;
            let mut half_at = f64::INFINITY;
            while t <= leave && alpha < 1.0 - 1e-9 {
                let value =
                    volume.sample(volume.local_index(origin + t * direction, scene.spacing));
                if !value.is_nan() {
                    let a = transfer.opacity_over(value, step);
                    color += (1.0 - alpha) * a * transfer.color(value);
                    alpha += (1.0 - alpha) * a;
                    if alpha >= 0.5 && half_at.is_infinite() {
                        half_at = depth_at(t);
                    }
                }
                t += step;
            }
            (color + (1.0 - alpha) * scene.background, half_at)
        }
        RenderMode::Mip => {
            let mut maximum = f64::NEG_INFINITY;
            let mut found_at = f64::INFINITY;
            // Past the function's last point every value is drawn alike: the depth is then the
            // first sample there.
            let (_, last_point) = transfer.value_range();
            let mut saturated_at = f64::INFINITY;
            while t <= leave {
                let value =
                    volume.sample(volume.local_index(origin + t * direction, scene.spacing));
                if value > maximum {
                    maximum = value;
                    found_at = t;
                }
                if value >= last_point && saturated_at.is_infinite() {
                    saturated_at = t;
                }
                t += step;
            }
            if maximum == f64::NEG_INFINITY {
                return (scene.background, f64::INFINITY);
            }
            let a = transfer.opacity(maximum);
            let shown_at = found_at.min(saturated_at);
            let depth = if a >= 0.5 { depth_at(shown_at) } else { f64::INFINITY };
            (a * transfer.color(maximum) + (1.0 - a) * scene.background, depth)
        }
    }
}
