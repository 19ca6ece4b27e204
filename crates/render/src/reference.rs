//! The CPU reference renderer: the renderer's semantics written plainly, in f64, with a step the
//! caller chooses (fine, to judge faster renderers against it). No skipping, no early exit
//! before the accumulated opacity is indistinguishable from 1.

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
