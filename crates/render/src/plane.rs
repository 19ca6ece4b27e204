//! A crop one plane thick along z — a two-dimensional image (a moment map, a continuum image) or
//! one channel of a cube — drawn as a plane in the 3-D view: its world box has no depth, so a
//! ray marched through it would take no sample and the still would be the background. Each ray
//! that meets the plane inside the crop's x–y box shows the value there (bilinear, the blank rule
//! of `volume.rs`) in the transfer function's colour at the transfer function's opacity, over the
//! background — as a single sample of a MIP ray is shown, in both modes. The depth image holds
//! the plane's depth where that opacity is at least one half.
//!
//! One rule for every ray caster: the CPU one draws planes here, the wgpu one hands them to it
//! (a plane costs one sample a pixel), the CPU reference writes it on its own, and the browser's
//! proxy draws the same (`proxy.js`).

use rayon::prelude::*;

use crate::frame::Frame;
use crate::geometry::{intersect, world_bounds};
use crate::labels::MaskShading;
use crate::request::Scene;
use crate::volume::LevelVolume;

/// True when the scene's crop is one voxel thick along z (and more along x or y).
pub fn is_plane(scene: &Scene) -> bool {
    let [x0, x1, y0, y1, z0, z1] = scene.crop;
    z1 - z0 == 1 && (x1 - x0 > 1 || y1 - y0 > 1)
}

/// Draws the plane of `scene` from `volume` (see the module documentation), through the mask's
/// shading when it shows sources.
pub(crate) fn draw(scene: &Scene, volume: &LevelVolume, mask: Option<&MaskShading>) -> Frame {
    let (low, high) = world_bounds(scene);
    let (width, height) = (scene.width as usize, scene.height as usize);
    let mut rgba = vec![0u8; width * height * 4];
    let mut depth = vec![f32::INFINITY; width * height];
    rgba.par_chunks_mut(width * 4).zip(depth.par_chunks_mut(width)).enumerate().for_each(
        |(row, (line, depth_line))| {
            for column in 0..width {
                let (origin, direction) =
                    scene.camera.ray(column as f64, row as f64, scene.width, scene.height);
                let mut color = scene.background;
                if let Some((enter, _)) = intersect(origin, direction, low, high) {
                    let at = origin + enter * direction;
                    let u = volume.local_index(at, scene.spacing);
                    let value = volume.sample(u);
                    if !value.is_nan() {
                        let mut a = scene.transfer.opacity(value);
                        let mut sample = scene.transfer.color(value);
                        if let Some(mask) = mask {
                            let c = sample.as_vec3();
                            let [r, g, b, shaded] =
                                mask.shade([c.x, c.y, c.z, a as f32], u.as_vec3().to_array());
                            sample = glam::DVec3::new(r as f64, g as f64, b as f64);
                            a = shaded as f64;
                        }
                        color = a * sample + (1.0 - a) * scene.background;
                        if a >= 0.5 {
                            depth_line[column] = scene.camera.depth_of(at) as f32;
                        }
                    }
                }
                let pixel = &mut line[column * 4..column * 4 + 4];
                for channel in 0..3 {
                    pixel[channel] = (color[channel].clamp(0.0, 1.0) * 255.0).round() as u8;
                }
                pixel[3] = 255;
            }
        },
    );
    Frame { width: scene.width, height: scene.height, rgba, depth: scene.depth.then_some(depth) }
}
