//! Where the non-finite voxels of a brick are, carried exactly beside the lossy stream.
//!
//! - **NaN** positions use CARTA's run-length form: int32 run lengths over the voxels in x-fastest
//!   order, alternating "not NaN" and "NaN" and starting with a "not NaN" run (possibly 0). An
//!   empty list means the brick has no NaN.
//! - **±Inf** positions use the same form over "infinite or not", followed by one sign bit per
//!   infinite voxel in order (bit set = −Inf, least significant bit first). Infinities are rare in
//!   real cubes (a divide by zero in a pipeline, a saturated sensor) but must not silently become
//!   finite, and runs keep a saturated region as cheap as a single voxel.

use crate::error::{CodecError, Result};

/// The positions of NaN, +Inf and -Inf in one brick.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct NonFiniteMask {
    /// NaN runs in CARTA's form (empty: no NaN).
    pub nan_runs: Vec<i32>,
    /// Infinity runs in the same form (empty: no infinity).
    pub infinity_runs: Vec<i32>,
    /// One bit per infinite voxel, set for −Inf, least significant bit first.
    pub infinity_signs: Vec<u8>,
}

/// Appends alternating runs of `false` and `true` for a flag per voxel, starting with `false`.
struct RunBuilder {
    runs: Vec<i32>,
    current: bool,
    length: i32,
    any: bool,
}

impl RunBuilder {
    fn new() -> Self {
        Self { runs: Vec::new(), current: false, length: 0, any: false }
    }

    #[inline]
    fn push(&mut self, flag: bool) {
        self.extend(flag, 1);
    }

    #[inline]
    fn extend(&mut self, flag: bool, count: i32) {
        if flag != self.current {
            self.runs.push(self.length);
            self.current = flag;
            self.length = 0;
            self.any = true;
        }
        self.length += count;
    }

    fn finish(mut self) -> Vec<i32> {
        if !self.any {
            return Vec::new();
        }
        self.runs.push(self.length);
        self.runs
    }
}

/// What one pass over a brick finds: its mask, and which 4³ ZFP blocks hold a non-finite voxel
/// (so that only those need filling).
pub(crate) struct Scan {
    pub(crate) mask: NonFiniteMask,
    /// One flag per 4³ block, x fastest; empty when every voxel is finite.
    pub(crate) dirty_blocks: Vec<bool>,
}

/// True when every value is finite, tested by exponent bits without branching so that it
/// vectorises (a short-circuiting `all(is_finite)` does not).
#[inline]
fn all_finite(values: &[f32]) -> bool {
    values.iter().fold(0u32, |any, v| any | u32::from(v.to_bits() & 0x7fff_ffff >= 0x7f80_0000))
        == 0
}

/// Scans a brick row by row. A row with only finite values (the common case) costs one
/// vectorisable check and extends the current runs by its length at once.
pub(crate) fn scan(values: &[f32], shape: crate::BrickShape) -> Scan {
    let crate::BrickShape { nx, ny, nz } = shape;
    let blocks = [nx.div_ceil(4), ny.div_ceil(4), nz.div_ceil(4)];
    let mut dirty_blocks = vec![false; blocks.iter().product()];
    let mut nan = RunBuilder::new();
    let mut infinite = RunBuilder::new();
    let mut signs = Vec::new();
    let mut sign_count = 0usize;
    for (row_index, row) in values.chunks_exact(nx).enumerate() {
        if all_finite(row) {
            nan.extend(false, nx as i32);
            infinite.extend(false, nx as i32);
            continue;
        }
        let (y, z) = (row_index % ny, row_index / ny);
        let block_row = ((z / 4) * blocks[1] + y / 4) * blocks[0];
        let mut mark_dirty = |start: usize, length: usize| {
            dirty_blocks[block_row + start / 4..=block_row + (start + length - 1) / 4].fill(true);
        };
        // NaN runs of the row, found segment by segment with tight scans.
        let mut start = 0;
        while start < nx {
            let flag = row[start].is_nan();
            let length = row[start..].iter().position(|v| v.is_nan() != flag).unwrap_or(nx - start);
            nan.extend(flag, length as i32);
            if flag {
                mark_dirty(start, length);
            }
            start += length;
        }
        if !row.iter().any(|v| v.is_infinite()) {
            infinite.extend(false, nx as i32);
            continue;
        }
        for (x, &v) in row.iter().enumerate() {
            let is_infinite = v.is_infinite();
            infinite.push(is_infinite);
            if is_infinite {
                mark_dirty(x, 1);
                if sign_count % 8 == 0 {
                    signs.push(0u8);
                }
                if v < 0.0 {
                    *signs.last_mut().expect("pushed above") |= 1 << (sign_count % 8);
                }
                sign_count += 1;
            }
        }
    }
    if !nan.any && !infinite.any {
        return Scan { mask: NonFiniteMask::default(), dirty_blocks: Vec::new() };
    }
    let mask = NonFiniteMask {
        nan_runs: nan.finish(),
        infinity_runs: infinite.finish(),
        infinity_signs: signs,
    };
    Scan { mask, dirty_blocks }
}

impl NonFiniteMask {
    /// The mask of `values` (any shape: positions are in storage order), and whether any
    /// value is non-finite.
    pub fn of(values: &[f32]) -> (NonFiniteMask, bool) {
        let scan = scan(values, crate::BrickShape::new(values.len().max(1), 1, 1));
        let any = !scan.dirty_blocks.is_empty();
        (scan.mask, any)
    }

    /// True when the brick has neither NaN nor infinity.
    pub fn is_empty(&self) -> bool {
        self.nan_runs.is_empty() && self.infinity_runs.is_empty()
    }

    /// Checks the mask describes exactly `voxels` voxels, with a sign for every infinity and no
    /// voxel both NaN and infinite.
    pub fn validate(&self, voxels: usize) -> Result<()> {
        let covered = |runs: &[i32], what: &str| -> Result<usize> {
            if runs.is_empty() {
                return Ok(0);
            }
            let mut total = 0usize;
            let mut flagged = 0usize;
            for (index, &run) in runs.iter().enumerate() {
                if run < 0 {
                    return Err(CodecError::Malformed(format!(
                        "{what} run {index} is negative ({run})"
                    )));
                }
                total += run as usize;
                if index % 2 == 1 {
                    flagged += run as usize;
                }
                if total > voxels {
                    return Err(CodecError::Malformed(format!(
                        "{what} runs cover more than the brick's {voxels} voxels"
                    )));
                }
            }
            if total != voxels {
                return Err(CodecError::Malformed(format!(
                    "{what} runs cover {total} voxels, the brick has {voxels}"
                )));
            }
            Ok(flagged)
        };
        covered(&self.nan_runs, "NaN")?;
        let infinities = covered(&self.infinity_runs, "infinity")?;
        if self.infinity_signs.len() != infinities.div_ceil(8) {
            return Err(CodecError::Malformed(format!(
                "{} infinity sign bytes for {infinities} infinities",
                self.infinity_signs.len()
            )));
        }
        if !self.nan_runs.is_empty() && infinities > 0 {
            let nan = expand(&self.nan_runs, voxels);
            let infinite = expand(&self.infinity_runs, voxels);
            if nan.iter().zip(&infinite).any(|(a, b)| *a && *b) {
                return Err(CodecError::Malformed(
                    "a voxel is marked both NaN and infinite".into(),
                ));
            }
        }
        Ok(())
    }

    /// Writes NaN and ±Inf back at their positions. The mask must be valid for `values.len()`.
    pub fn apply(&self, values: &mut [f32]) {
        for_each_flagged_run(&self.nan_runs, |range| values[range].fill(f32::NAN));
        let mut sign_index = 0usize;
        for_each_flagged_run(&self.infinity_runs, |range| {
            for value in &mut values[range] {
                let negative = self.infinity_signs[sign_index / 8] >> (sign_index % 8) & 1 == 1;
                *value = if negative { f32::NEG_INFINITY } else { f32::INFINITY };
                sign_index += 1;
            }
        });
    }

    /// Bytes the mask takes in a payload.
    pub fn size_bytes(&self) -> usize {
        4 * (self.nan_runs.len() + self.infinity_runs.len()) + self.infinity_signs.len()
    }
}

fn for_each_flagged_run(runs: &[i32], mut action: impl FnMut(std::ops::Range<usize>)) {
    let mut position = 0usize;
    for (index, &run) in runs.iter().enumerate() {
        let end = position + run as usize;
        if index % 2 == 1 {
            action(position..end);
        }
        position = end;
    }
}

fn expand(runs: &[i32], voxels: usize) -> Vec<bool> {
    let mut flags = vec![false; voxels];
    for_each_flagged_run(runs, |range| flags[range].fill(true));
    flags
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_follow_carta_form() {
        let values = [f32::NAN, 1.0, 2.0, f32::NAN, f32::NAN, 3.0];
        let (mask, any) = NonFiniteMask::of(&values);
        assert!(any);
        assert_eq!(mask.nan_runs, vec![0, 1, 2, 2, 1]);
        assert!(mask.infinity_runs.is_empty());
        mask.validate(6).unwrap();
        let mut restored = [0.0; 6];
        mask.apply(&mut restored);
        assert!(restored[0].is_nan() && restored[3].is_nan() && restored[4].is_nan());
        assert_eq!(restored[1], 0.0);
    }

    #[test]
    fn infinities_keep_their_sign() {
        let mut values = vec![0.0f32; 20];
        values[3] = f32::INFINITY;
        values[4] = f32::NEG_INFINITY;
        values[19] = f32::NEG_INFINITY;
        let (mask, _) = NonFiniteMask::of(&values);
        assert_eq!(mask.infinity_runs, vec![3, 2, 14, 1]);
        assert_eq!(mask.infinity_signs, vec![0b110]);
        let mut restored = vec![0.0f32; 20];
        mask.apply(&mut restored);
        assert_eq!(restored, values);
    }

    #[test]
    fn lying_masks_are_rejected() {
        let mask = NonFiniteMask { nan_runs: vec![3, 4], ..Default::default() };
        assert!(mask.validate(6).is_err());
        assert!(mask.validate(8).is_err());
        mask.validate(7).unwrap();
        let negative = NonFiniteMask { nan_runs: vec![-1, 8], ..Default::default() };
        assert!(negative.validate(7).is_err());
        let unsigned = NonFiniteMask { infinity_runs: vec![1, 1], ..Default::default() };
        assert!(unsigned.validate(2).is_err());
        let both = NonFiniteMask {
            nan_runs: vec![0, 1],
            infinity_runs: vec![0, 1],
            infinity_signs: vec![0],
        };
        assert!(both.validate(1).is_err());
    }
}
