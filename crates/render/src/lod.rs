//! Which level of detail a frame needs: the coarsest whose voxels are no larger than what one
//! pixel covers where the volume is, so that nothing finer than the frame can show is read.

use crate::geometry::world_bounds;
use crate::request::Scene;

/// The XY and Z factors to render `scene` with, from the cube's ladders (finest first). A voxel
/// may span up to `scene.lod_factor` pixels; the pixel size is taken at the crop box's nearest
/// point to the camera along the view direction (its centre for parallel projection), so the
/// nearest part of the volume is never undersampled.
pub fn choose_level(scene: &Scene, xy_factors: &[u32], z_factors: &[u32]) -> (u32, u32) {
    let (low, high) = world_bounds(scene);
    let camera = &scene.camera;
    // Nearest depth of the box's corners along the view direction (at least a tiny positive
    // distance, for a camera inside the volume).
    let mut nearest = f64::INFINITY;
    for corner in 0..8 {
        let pick = |axis: usize| if corner >> axis & 1 == 1 { high[axis] } else { low[axis] };
        let point = glam::DVec3::new(pick(0), pick(1), pick(2));
        nearest = nearest.min((point - camera.position).dot(camera.forward));
    }
    let scale = (high - low).length().max(scene.spacing.min_element());
    let depth = nearest.max(1e-3 * scale);
    let pixel = camera.pixel_size_at(depth, scene.height) * scene.lod_factor;
    let fits = |factor: u32, voxel: f64| factor as f64 * voxel <= pixel;
    let xy_voxel = scene.spacing.x.min(scene.spacing.y);
    let xy = xy_factors.iter().copied().filter(|&f| fits(f, xy_voxel)).max().unwrap_or(1);
    let z = z_factors.iter().copied().filter(|&f| fits(f, scene.spacing.z)).max().unwrap_or(1);
    (xy, z)
}
