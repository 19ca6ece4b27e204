//! Helpers shared by the renderer tests.

use ndarray::Array3;

/// Level (2, 2) of `values`: the mean over 2 × 2 × 2 voxels, edge cells over what they have.
/// (The test volumes hold no NaN, so a plain mean is the NaN-ignoring one.)
pub fn halve(values: &Array3<f32>) -> Array3<f32> {
    let (nz, ny, nx) = values.dim();
    Array3::from_shape_fn((nz.div_ceil(2), ny.div_ceil(2), nx.div_ceil(2)), |(z, y, x)| {
        let (mut sum, mut count) = (0f32, 0);
        for dz in 0..2 {
            for dy in 0..2 {
                for dx in 0..2 {
                    if let Some(v) = values.get((2 * z + dz, 2 * y + dy, 2 * x + dx)) {
                        sum += v;
                        count += 1;
                    }
                }
            }
        }
        sum / count as f32
    })
}
