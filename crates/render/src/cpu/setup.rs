//! Sampling set-up for the CPU ray caster: a pixel's ray in the prepared volume's index space
//! ([`Ray`]), the cell a point falls in, the trilinear sample with the NaN rule, and the jump
//! past empty blocks — what the scalar march and the vector code (`simd.rs`) share.

use super::Prepared;
use crate::skip::SKIP_BLOCK;

/// The half-cell of a clamped position: the doubled position's integer part per axis.
#[inline(always)]
pub(super) fn half_cell(position: [f32; 3]) -> [usize; 3] {
    // SAFETY: as in `locate`, the doubled clamped coordinate is finite, non-negative and small.
    position.map(|p| unsafe { (p + p).to_int_unchecked::<u32>() } as usize)
}

/// A ray in index space: samples at `start + k · step` up to `leave`.
#[derive(Clone, Copy)]
pub(super) struct Ray {
    pub(super) origin: [f32; 3],
    pub(super) direction: [f32; 3],
    /// `1 / direction` per axis, and `1 / step`: what a jump multiplies by instead of four
    /// divisions in a row.
    pub(super) inverse: [f32; 3],
    pub(super) inverse_step: f32,
    pub(super) start: f32,
    pub(super) leave: f32,
    pub(super) step: f32,
}

impl Ray {
    /// Every field's bits, to compare rays exactly.
    #[cfg(test)]
    pub(super) fn bits(&self) -> Vec<u32> {
        let fields = [self.start, self.leave, self.step, self.inverse_step];
        let vectors = self.origin.iter().chain(&self.direction).chain(&self.inverse);
        vectors.chain(&fields).map(|v| v.to_bits()).collect()
    }

    #[inline]
    pub(super) fn at(&self, t: f32) -> [f32; 3] {
        [
            self.origin[0] + t * self.direction[0],
            self.origin[1] + t * self.direction[1],
            self.origin[2] + t * self.direction[2],
        ]
    }
}

/// The cell a sample falls in.
pub(super) struct Cell {
    /// Its first corner, `[x, y, z]`.
    pub(super) voxel: [usize; 3],
    /// Index of that corner (and of the cell) in the volume's arrays.
    pub(super) index: usize,
}

impl Prepared {
    /// The clamped position of an index-space point and its cell.
    #[inline(always)]
    pub(super) fn locate(&self, point: [f32; 3]) -> ([f32; 3], Cell) {
        let [nx, ny, _] = self.dims;
        // `max` before `min`: a NaN coordinate becomes 0, so every position is in range.
        let position = [
            point[0].max(0.0).min(self.last[0]),
            point[1].max(0.0).min(self.last[1]),
            point[2].max(0.0).min(self.last[2]),
        ];
        // SAFETY: each coordinate is finite and in [0, last], last < 2³²: the truncation
        // (which is the floor here) is representable. The checked `as` conversion costs a
        // sixth of the invisible sample's time.
        let voxel = position.map(|p| unsafe { p.to_int_unchecked::<u32>() } as usize);
        let index = (voxel[2] * ny + voxel[1]) * nx + voxel[0];
        (position, Cell { voxel, index })
    }

    #[inline(always)]
    pub(super) fn block_index(&self, voxel: [usize; 3]) -> usize {
        let [gx, gy, _] = self.ranges.grid;
        ((voxel[2] / SKIP_BLOCK) * gy + voxel[1] / SKIP_BLOCK) * gx + voxel[0] / SKIP_BLOCK
    }

    /// The ray parameter of the first sample (on the ray's grid) past the cube of blocks
    /// `reach` blocks around the block of `voxel` (as `skip_past` in the shader).
    #[inline]
    pub(super) fn skip_past(&self, voxel: [usize; 3], reach: u32, t: f32, ray: &Ray) -> f32 {
        let block = SKIP_BLOCK as f32;
        let extent = reach as f32 * block;
        let mut exit = f32::MAX;
        let axes = ray.direction.iter().zip(&ray.inverse).zip(&ray.origin).zip(&voxel);
        for (((&d, &inverse), &origin), &voxel) in axes {
            let start = (voxel / SKIP_BLOCK) as f32 * block;
            if d > 1e-30 {
                exit = exit.min((start + extent - origin) * inverse);
            } else if d < -1e-30 {
                exit = exit.min((start + block - extent - origin) * inverse);
            }
        }
        // `ceil` without SSE4.1 is a libm call, which the jump would spend most of its time in.
        let steps = (exit - t) * ray.inverse_step;
        let whole = steps as i32 as f32;
        let ceiling = if whole < steps { whole + 1.0 } else { whole };
        t + ceiling.max(1.0) * ray.step
    }

    /// The trilinear sample at a clamped `position` of `cell`, with the NaN rule of
    /// `LevelVolume::sample`. Where all eight corners are finite that is one interpolation;
    /// any other corner makes it NaN (0 · ∞ included) and the rule is applied corner by corner.
    #[inline(always)]
    pub(super) fn sample(&self, position: [f32; 3], cell: &Cell) -> f32 {
        let [nx, ny, _] = self.dims;
        let [x, y, z] = cell.voxel;
        let dx = usize::from(x + 1 < self.dims[0]);
        let dy = usize::from(y + 1 < self.dims[1]) * nx;
        let dz = usize::from(z + 1 < self.dims[2]) * nx * ny;
        let w = [position[0] - x as f32, position[1] - y as f32, position[2] - z as f32];
        let at = |offset: usize| self.values[cell.index + offset];
        let lerp = |a: f32, b: f32, t: f32| a + t * (b - a);
        let c00 = lerp(at(0), at(dx), w[0]);
        let c10 = lerp(at(dy), at(dy + dx), w[0]);
        let c01 = lerp(at(dz), at(dz + dx), w[0]);
        let c11 = lerp(at(dz + dy), at(dz + dy + dx), w[0]);
        let value = lerp(lerp(c00, c10, w[1]), lerp(c01, c11, w[1]), w[2]);
        if !value.is_nan() {
            return value;
        }
        let offsets = [0, dx, dy, dy + dx, dz, dz + dx, dz + dy, dz + dy + dx];
        // The corner picked at weight 0.5 is the upper one, as in the reference.
        let nearest = usize::from(w[0] >= 0.5)
            | usize::from(w[1] >= 0.5) << 1
            | usize::from(w[2] >= 0.5) << 2;
        if at(offsets[nearest]).is_nan() {
            return f32::NAN;
        }
        let (mut sum, mut total) = (0f32, 0f32);
        for (corner, &offset) in offsets.iter().enumerate() {
            let pick = |axis: usize| if corner >> axis & 1 == 1 { w[axis] } else { 1.0 - w[axis] };
            let weight = pick(0) * pick(1) * pick(2);
            let value = at(offset);
            if weight > 0.0 && !value.is_nan() {
                sum += weight * value;
                total += weight;
            }
        }
        if total > 0.0 {
            sum / total
        } else {
            f32::NAN
        }
    }
}
