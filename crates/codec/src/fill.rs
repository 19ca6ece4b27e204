//! What ZFP sees in place of non-finite voxels.
//!
//! ZFP cannot represent NaN or ±Inf: one in a 4³ block turns the whole block to finite garbage.
//! The mask restores those voxels exactly, so ZFP only needs *some* finite value there, and the
//! best one is the one that costs the block's finite voxels the least: the mean of the block's
//! finite values. A value far from its neighbours would add high-frequency energy that ZFP must
//! spend bits on (fixed accuracy, reversible) or that steals precision from the real voxels
//! (fixed precision, fixed rate); the mean adds none to the block's average and keeps its
//! largest magnitude (and so its common exponent) unchanged. A block with no finite value
//! decodes to anything, since the mask overrides every voxel in it: it is filled with 0, which
//! costs the fewest bits. This mirrors CARTA's 2-D tiles, for 4³ blocks instead of 4².

use crate::BrickShape;

/// Copies `values` into `out`, replacing the non-finite voxels of every 4³ ZFP block that
/// `dirty_blocks` flags (x fastest) as the module documentation says.
pub(crate) fn fill_non_finite(
    values: &[f32],
    shape: BrickShape,
    dirty_blocks: &[bool],
    out: &mut Vec<f32>,
) {
    out.clear();
    out.extend_from_slice(values);
    let BrickShape { nx, ny, nz } = shape;
    let (blocks_x, blocks_y) = (nx.div_ceil(4), ny.div_ceil(4));
    let index = |x: usize, y: usize, z: usize| (z * ny + y) * nx + x;
    for (block, _) in dirty_blocks.iter().enumerate().filter(|(_, dirty)| **dirty) {
        let (x0, y0, z0) = (
            4 * (block % blocks_x),
            4 * ((block / blocks_x) % blocks_y),
            4 * (block / (blocks_x * blocks_y)),
        );
        let (x1, y1, z1) = ((x0 + 4).min(nx), (y0 + 4).min(ny), (z0 + 4).min(nz));
        let mut sum = 0f64;
        let mut finite = 0u32;
        for z in z0..z1 {
            for y in y0..y1 {
                for &v in &values[index(x0, y, z)..index(x1, y, z)] {
                    if v.is_finite() {
                        sum += v as f64;
                        finite += 1;
                    }
                }
            }
        }
        let replacement = if finite == 0 { 0.0 } else { (sum / finite as f64) as f32 };
        for z in z0..z1 {
            for y in y0..y1 {
                for v in &mut out[index(x0, y, z)..index(x1, y, z)] {
                    if !v.is_finite() {
                        *v = replacement;
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mixed_blocks_get_their_finite_mean_and_empty_blocks_zero() {
        let shape = BrickShape { nx: 5, ny: 1, nz: 1 };
        let values = [1.0, f32::NAN, 3.0, f32::INFINITY, f32::NAN];
        let mut out = Vec::new();
        let scan = crate::mask::scan(&values, shape);
        fill_non_finite(&values, shape, &scan.dirty_blocks, &mut out);
        assert_eq!(out, vec![1.0, 2.0, 3.0, 2.0, 0.0]);
    }
}
