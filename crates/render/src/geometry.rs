//! Ray geometry every ray caster shares, so that all draw the same rays: the world box of the
//! crop, where a ray enters and leaves it, the per-pixel jitter of the first sample (the same
//! hash as the shader's) and the world step of a level.

use glam::DVec3;

use crate::request::Scene;
use crate::volume::LevelVolume;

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
    jitter_with(column, hash_of_row(row), seed)
}

/// The part of [`jitter`] a row's pixels share.
#[inline]
pub fn hash_of_row(row: u32) -> u32 {
    hash(row)
}

/// [`jitter`] of `column` in the row whose [`hash_of_row`] is `row_hash`.
#[inline]
pub fn jitter_with(column: u32, row_hash: u32, seed: u32) -> f64 {
    let h = hash(hash(column ^ row_hash) ^ seed);
    (h >> 8) as f64 / 16_777_216.0
}

/// The world step for a level: `scene.step` of its smallest voxel side.
pub fn world_step(scene: &Scene, volume: &LevelVolume) -> f64 {
    let side = |axis: usize| volume.factors[axis] as f64 * scene.spacing[axis];
    scene.step * side(0).min(side(1)).min(side(2))
}
