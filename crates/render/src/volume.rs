//! A box of one level's voxels placed in world space, and how it is sampled.
//!
//! World space is VTK's image-data space with origin 0: full-resolution voxel `(i, j, k)` sits at
//! `(i·sx, j·sy, k·sz)`. A voxel of level `(xy, z)` averages `f` full-resolution voxels per axis,
//! so its centre is at full-resolution coordinate `a·f + (f − 1)/2`. The volume shown is the
//! crop box between its first and last full-resolution voxel centres, as VTK bounds an image.
//!
//! Sampling is trilinear, clamped at the edges, with one rule for blanks: a sample whose nearest
//! voxel is NaN is NaN (so a blank region keeps its edge halfway between voxels, at any level);
//! otherwise the NaN corners are left out and the weights of the others renormalised.

use glam::DVec3;
use ndarray::ArrayView3;

/// One level's voxels over (at least) the crop box.
#[derive(Clone, Copy, Debug)]
pub struct LevelVolume<'a> {
    /// Values `[z][y][x]` in level voxels, NaN for blanks.
    pub values: ArrayView3<'a, f32>,
    /// Downsampling factors of the level along x, y, z.
    pub factors: [u32; 3],
    /// Level voxel index of `values[(0, 0, 0)]`, `[x, y, z]`.
    pub origin: [usize; 3],
}

impl LevelVolume<'_> {
    /// Continuous index into `values` (`[x, y, z]`, voxel centres at integers) of a world point.
    pub fn local_index(&self, world: DVec3, spacing: DVec3) -> DVec3 {
        let full = world / spacing;
        let f = DVec3::new(self.factors[0] as f64, self.factors[1] as f64, self.factors[2] as f64);
        let origin =
            DVec3::new(self.origin[0] as f64, self.origin[1] as f64, self.origin[2] as f64);
        (full - (f - 1.0) * 0.5) / f - origin
    }

    /// The sample at continuous index `u` (see the module documentation for NaN).
    pub fn sample(&self, u: DVec3) -> f64 {
        let (nz, ny, nx) = self.values.dim();
        let extent = [nx, ny, nz];
        let mut low = [0usize; 3];
        let mut high = [0usize; 3];
        let mut weight = [0f64; 3];
        let mut nearest = [0usize; 3];
        for axis in 0..3 {
            let last = (extent[axis] - 1) as f64;
            let position = u[axis].clamp(0.0, last);
            let floor = position.floor();
            low[axis] = floor as usize;
            high[axis] = (low[axis] + 1).min(extent[axis] - 1);
            weight[axis] = position - floor;
            nearest[axis] = if weight[axis] < 0.5 { low[axis] } else { high[axis] };
        }
        if self.values[(nearest[2], nearest[1], nearest[0])].is_nan() {
            return f64::NAN;
        }
        let mut sum = 0f64;
        let mut total = 0f64;
        for corner in 0..8 {
            let pick = |axis: usize| {
                if corner >> axis & 1 == 1 {
                    (high[axis], weight[axis])
                } else {
                    (low[axis], 1.0 - weight[axis])
                }
            };
            let ((x, wx), (y, wy), (z, wz)) = (pick(0), pick(1), pick(2));
            let w = wx * wy * wz;
            let v = self.values[(z, y, x)];
            if w > 0.0 && !v.is_nan() {
                sum += w * v as f64;
                total += w;
            }
        }
        if total > 0.0 {
            sum / total
        } else {
            f64::NAN
        }
    }
}
