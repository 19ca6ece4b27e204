//! The uniform block the ray-casting shader reads, laid out as `Params` in raycast.wgsl: what
//! each slot holds is said once, here and there alike.

use crate::geometry::{world_bounds, world_step};
use crate::request::Scene;
use crate::volume::LevelVolume;

use crate::lut::LUT_ENTRIES;

/// `Params` of raycast.wgsl: 16 rows of 16 bytes.
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub(super) struct Uniforms {
    eye: [f32; 4],
    forward: [f32; 4],
    right: [f32; 4],
    up: [f32; 4],
    /// World box drawn: first to last full-resolution voxel centre of the crop.
    low: [f32; 4],
    high: [f32; 4],
    spacing: [f32; 4],
    /// Level factors along x, y, z.
    factors: [f32; 4],
    /// Level voxel index of texel (0, 0, 0).
    origin: [f32; 4],
    background: [f32; 4],
    /// x: tan(view_angle / 2) or parallel_scale, y: aspect, z: world step, w: unit distance.
    projection: [f32; 4],
    /// x: value of the first LUT entry, y: of the last, z: 1 when the frame has a depth image
    /// (the mode is a pipeline constant), w: 1 for parallel projection.
    lut_range: [f32; 4],
    /// width, height, jitter seed, LUT entries.
    size: [u32; 4],
    /// Texture extent x, y, z; w: 1 when empty-space skipping is on.
    dims: [u32; 4],
    /// Block grid extent x, y, z; w: for MIP, the bits of the largest value the transfer
    /// function shows as fully transparent (+inf when it shows none).
    grid: [u32; 4],
    /// x: 1 when a mask's sources are shown (labels.rs), y: the opacity factor outside them.
    mask: [f32; 4],
}

const _: () = assert!(std::mem::size_of::<Uniforms>() == 16 * 16);

impl Uniforms {
    /// The scene's camera, box and transfer-function range for `volume`; skipping off.
    pub(super) fn new(scene: &Scene, volume: &LevelVolume) -> Uniforms {
        let (low, high) = world_bounds(scene);
        let v4 = |v: glam::DVec3, w: f64| [v.x as f32, v.y as f32, v.z as f32, w as f32];
        let camera = &scene.camera;
        let (nz, ny, nx) = volume.values.dim();
        let (lut_low, lut_high) = scene.transfer.value_range();
        let [fx, fy, fz] = volume.factors.map(|f| f as f32);
        let [ox, oy, oz] = volume.origin.map(|o| o as f32);
        Uniforms {
            eye: v4(camera.position, 0.0),
            forward: v4(camera.forward, 0.0),
            right: v4(camera.right, 0.0),
            up: v4(camera.up, 0.0),
            low: v4(low, 0.0),
            high: v4(high, 0.0),
            spacing: v4(scene.spacing, 0.0),
            factors: [fx, fy, fz, 0.0],
            origin: [ox, oy, oz, 0.0],
            background: v4(scene.background, 1.0),
            projection: [
                if camera.parallel {
                    camera.parallel_scale as f32
                } else {
                    (0.5 * camera.view_angle).tan() as f32
                },
                (scene.width as f64 / scene.height as f64) as f32,
                world_step(scene, volume) as f32,
                scene.transfer.unit_distance as f32,
            ],
            lut_range: [
                lut_low as f32,
                lut_high as f32,
                f32::from(u8::from(scene.depth)),
                f32::from(u8::from(camera.parallel)),
            ],
            size: [
                scene.width,
                scene.height,
                scene.jitter_seed,
                // Isosurfaces read their levels where the table would be.
                scene.iso.as_ref().map_or(LUT_ENTRIES, Vec::len) as u32,
            ],
            dims: [nx as u32, ny as u32, nz as u32, 0],
            grid: [0; 4],
            mask: [
                f32::from(u8::from(scene.mask.is_some())),
                scene.mask.as_ref().map_or(1.0, |mask| mask.dim),
                0.0,
                0.0,
            ],
        }
    }

    /// Turns empty-space skipping on or off.
    pub(super) fn skip_empty(&mut self, on: bool) {
        self.dims[3] = u32::from(on);
    }

    /// The skip-block grid and, for MIP, the largest value drawn fully transparent.
    pub(super) fn block_grid(&mut self, grid: [usize; 3], transparent_up_to: f32) {
        self.grid = [grid[0] as u32, grid[1] as u32, grid[2] as u32, transparent_up_to.to_bits()];
    }
}
