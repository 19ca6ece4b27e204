//! The 3-D level-of-detail pyramid: levels named by their power-of-two downsampling factors and
//! the NaN-ignoring block mean that defines them.

use ndarray::{Array3, ArrayView3, Zip};
use rayon::prelude::*;
use serde::Serialize;

use crate::bricks::BRICK_SIZE;
use crate::geometry::{div_ceil, Region, Shape3};

/// A level of the pyramid, named by its downsampling factors: `xy` voxels of the full cube are
/// averaged along x and along y, `z` along the spectral axis. `(1, 1)` is the full cube.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub struct Level {
    /// Factor along x and y (a power of two).
    pub xy: u32,
    /// Factor along z (a power of two).
    pub z: u32,
}

impl Level {
    /// The full-resolution cube.
    pub const FULL: Level = Level { xy: 1, z: 1 };

    /// A level from its factors; `None` unless both are powers of two.
    pub fn new(xy: u32, z: u32) -> Option<Level> {
        (xy.is_power_of_two() && z.is_power_of_two()).then_some(Level { xy, z })
    }

    /// The factors as `[x, y, z]`.
    pub fn factors(self) -> [usize; 3] {
        [self.xy as usize, self.xy as usize, self.z as usize]
    }

    /// The shape of this level for a cube of full-resolution shape `full`: `ceil(N / factor)`,
    /// so the last cell on an axis may average fewer voxels.
    pub fn shape(self, full: Shape3) -> Shape3 {
        let f = self.factors();
        Shape3::new(div_ceil(full.x, f[0]), div_ceil(full.y, f[1]), div_ceil(full.z, f[2]))
    }

    /// The level voxels touched by a box of full-resolution voxels (floor of the start, ceiling
    /// of the end), so a crop maps to every level cell it overlaps.
    pub fn region_from_full(self, full: &Region) -> Region {
        let f = self.factors();
        Region {
            start: std::array::from_fn(|axis| full.start[axis] / f[axis]),
            end: std::array::from_fn(|axis| div_ceil(full.end[axis], f[axis])),
        }
    }

    /// The full-resolution voxels that a box of this level's voxels averages, clipped to the
    /// cube of shape `full`.
    pub fn full_region_of(self, level_region: &Region, full: Shape3) -> Region {
        let f = self.factors();
        let extent = full.to_array();
        let mut out = *level_region;
        for axis in 0..3 {
            out.start[axis] = (level_region.start[axis] * f[axis]).min(extent[axis]);
            out.end[axis] = (level_region.end[axis] * f[axis]).min(extent[axis]);
        }
        out
    }

    /// The name of this level's dataset in a converted file's pyramid group.
    pub fn dataset_name(self) -> String {
        format!("XY_{}_Z_{}", self.xy, self.z)
    }
}

impl std::fmt::Display for Level {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "({}, {})", self.xy, self.z)
    }
}

/// The levels a cube has: independent ladders of XY and Z factors, each doubling until the level
/// fits in one brick along those axes, and every pairing of the two.
///
/// Cubes often have far more channels than pixels (or far fewer), so a single isotropic ladder
/// would either stop too early on one axis or shrink the other to nothing.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct LevelLadder {
    /// XY factors, finest first, starting at 1.
    pub xy: Vec<u32>,
    /// Z factors, finest first, starting at 1.
    pub z: Vec<u32>,
}

impl LevelLadder {
    /// The ladder for a cube of shape `full`.
    pub fn for_shape(full: Shape3) -> Self {
        fn ladder(extent: usize) -> Vec<u32> {
            let mut factors = vec![1u32];
            while div_ceil(extent, *factors.last().unwrap() as usize) > BRICK_SIZE {
                factors.push(factors.last().unwrap() * 2);
            }
            factors
        }
        Self { xy: ladder(full.x.max(full.y)), z: ladder(full.z) }
    }

    /// Every level, finest first (ordered by XY factor, then Z factor).
    pub fn levels(&self) -> Vec<Level> {
        self.xy.iter().flat_map(|&xy| self.z.iter().map(move |&z| Level { xy, z })).collect()
    }

    /// The coarsest level: the whole cube in one brick.
    pub fn coarsest(&self) -> Level {
        Level { xy: *self.xy.last().unwrap(), z: *self.z.last().unwrap() }
    }

    /// True when `level` belongs to this ladder.
    pub fn contains(&self, level: Level) -> bool {
        self.xy.contains(&level.xy) && self.z.contains(&level.z)
    }
}

/// Per-cell sums and counts of the values a block mean averages, kept in f64 so that the mean of
/// a coarse level can be built from a finer level's sums without losing exactness to rounding
/// of intermediate means (a mean of means is not the NaN-ignoring mean when counts differ).
#[derive(Clone, Debug)]
pub struct SumCount {
    /// Sum of the non-NaN values of each cell, `[z][y][x]`.
    pub sum: Array3<f64>,
    /// Number of non-NaN values in each cell.
    pub count: Array3<u32>,
}

/// Adds the non-NaN values of `row`, `factor` at a time, into `sums` and `counts` (one cell per
/// `factor` values; the last cell may take fewer). Written branch-free so it vectorises.
#[inline]
fn accumulate_row(row: &[f32], factor: usize, sums: &mut [f64], counts: &mut [u32]) {
    #[inline(always)]
    fn add(value: f32, sum: &mut f64, count: &mut u32) {
        let present = !value.is_nan();
        *sum += if present { value as f64 } else { 0.0 };
        *count += present as u32;
    }
    match factor {
        1 => {
            for ((&v, s), c) in row.iter().zip(sums.iter_mut()).zip(counts.iter_mut()) {
                add(v, s, c);
            }
        }
        2 => {
            let pairs = row.chunks_exact(2);
            let rest = pairs.remainder();
            let full = pairs.len();
            for ((pair, s), c) in pairs.zip(sums.iter_mut()).zip(counts.iter_mut()) {
                add(pair[0], s, c);
                add(pair[1], s, c);
            }
            for &v in rest {
                add(v, &mut sums[full], &mut counts[full]);
            }
        }
        _ => {
            for ((chunk, s), c) in row.chunks(factor).zip(sums.iter_mut()).zip(counts.iter_mut()) {
                for &v in chunk {
                    add(v, s, c);
                }
            }
        }
    }
}

fn reduced_dim(dim: (usize, usize, usize), factors: [usize; 3]) -> (usize, usize, usize) {
    (div_ceil(dim.0, factors[2]), div_ceil(dim.1, factors[1]), div_ceil(dim.2, factors[0]))
}

impl SumCount {
    /// Sums and counts of `values` over cells of `factors` = `[fx, fy, fz]` voxels. Cells at the
    /// far edge may be partial. NaN is skipped; ±Inf takes part as IEEE arithmetic says.
    pub fn of_values(values: ArrayView3<f32>, factors: [usize; 3]) -> Self {
        let values = values.as_standard_layout();
        let input = values.as_slice().expect("standard layout");
        let [fx, fy, fz] = factors;
        let (nz, ny, nx) = values.dim();
        let out_dim = reduced_dim((nz, ny, nx), factors);
        let plane = (out_dim.1 * out_dim.2).max(1);
        let mut sum = vec![0f64; out_dim.0 * out_dim.1 * out_dim.2];
        let mut count = vec![0u32; sum.len()];
        // Output planes are independent: each is built from its own `fz` input planes.
        sum.par_chunks_mut(plane).zip(count.par_chunks_mut(plane)).enumerate().for_each(
            |(out_z, (sum_plane, count_plane))| {
                for z in out_z * fz..((out_z + 1) * fz).min(nz) {
                    for y in 0..ny {
                        let row = &input[(z * ny + y) * nx..(z * ny + y + 1) * nx];
                        let out_row = (y / fy) * out_dim.2..(y / fy + 1) * out_dim.2;
                        accumulate_row(
                            row,
                            fx,
                            &mut sum_plane[out_row.clone()],
                            &mut count_plane[out_row],
                        );
                    }
                }
            },
        );
        Self::from_parts(out_dim, sum, count)
    }

    fn from_parts(dim: (usize, usize, usize), sum: Vec<f64>, count: Vec<u32>) -> Self {
        Self {
            sum: Array3::from_shape_vec(dim, sum).expect("sizes agree"),
            count: Array3::from_shape_vec(dim, count).expect("sizes agree"),
        }
    }

    /// Sums and counts over cells of `factors` cells of `self`.
    pub fn reduce(&self, factors: [usize; 3]) -> Self {
        let [fx, fy, fz] = factors;
        let (nz, ny, nx) = self.sum.dim();
        let input_sum = self.sum.as_slice().expect("standard layout");
        let input_count = self.count.as_slice().expect("standard layout");
        let out_dim = reduced_dim((nz, ny, nx), factors);
        let plane = (out_dim.1 * out_dim.2).max(1);
        let mut sum = vec![0f64; out_dim.0 * out_dim.1 * out_dim.2];
        let mut count = vec![0u32; sum.len()];
        sum.par_chunks_mut(plane).zip(count.par_chunks_mut(plane)).enumerate().for_each(
            |(out_z, (sum_plane, count_plane))| {
                for z in out_z * fz..((out_z + 1) * fz).min(nz) {
                    for y in 0..ny {
                        let start = (z * ny + y) * nx;
                        let row_sum = &input_sum[start..start + nx];
                        let row_count = &input_count[start..start + nx];
                        let out_row = (y / fy) * out_dim.2..(y / fy + 1) * out_dim.2;
                        let sums = &mut sum_plane[out_row.clone()];
                        let counts = &mut count_plane[out_row];
                        if fx == 1 {
                            for (s, v) in sums.iter_mut().zip(row_sum) {
                                *s += v;
                            }
                            for (c, v) in counts.iter_mut().zip(row_count) {
                                *c += v;
                            }
                            continue;
                        }
                        for (cell, (chunk_sum, chunk_count)) in
                            row_sum.chunks(fx).zip(row_count.chunks(fx)).enumerate()
                        {
                            sums[cell] += chunk_sum.iter().sum::<f64>();
                            counts[cell] += chunk_count.iter().sum::<u32>();
                        }
                    }
                }
            },
        );
        Self::from_parts(out_dim, sum, count)
    }

    /// The NaN-ignoring means; a cell with no non-NaN value is NaN.
    pub fn means(&self) -> Array3<f32> {
        let mut out = Array3::<f32>::zeros(self.sum.dim());
        self.means_into(out.view_mut());
        out
    }

    /// Writes the means into `out`, which must have this shape.
    pub fn means_into(&self, mut out: ndarray::ArrayViewMut3<f32>) {
        Zip::from(&mut out).and(&self.sum).and(&self.count).par_for_each(|o, &s, &c| {
            *o = if c == 0 { f32::NAN } else { (s / c as f64) as f32 };
        });
    }
}

/// The level `level` of a box of full-resolution values whose origin is a multiple of the
/// level's factors (so cells are not split between boxes).
pub fn downsample(values: ArrayView3<f32>, level: Level) -> Array3<f32> {
    if level == Level::FULL {
        return values.to_owned();
    }
    SumCount::of_values(values, level.factors()).means()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ladders_are_independent_and_stop_at_one_brick() {
        let ladder = LevelLadder::for_shape(Shape3::new(130, 129, 65));
        assert_eq!(ladder.xy, vec![1, 2, 4]);
        assert_eq!(ladder.z, vec![1, 2]);
        assert_eq!(ladder.coarsest(), Level { xy: 4, z: 2 });
        assert_eq!(ladder.levels().len(), 6);
        let small = LevelLadder::for_shape(Shape3::new(67, 45, 11));
        assert_eq!(small.xy, vec![1, 2]);
        assert_eq!(small.z, vec![1]);
        let deep = LevelLadder::for_shape(Shape3::new(20, 21, 1000));
        assert_eq!(deep.xy, vec![1]);
        assert_eq!(deep.z, vec![1, 2, 4, 8, 16]);
        assert_eq!(deep.coarsest().shape(Shape3::new(20, 21, 1000)), Shape3::new(20, 21, 63));
    }

    #[test]
    fn crop_maps_to_touched_level_cells() {
        let level = Level { xy: 4, z: 2 };
        let crop = Region { start: [5, 0, 3], end: [9, 4, 4] };
        assert_eq!(level.region_from_full(&crop), Region { start: [1, 0, 1], end: [3, 1, 2] });
    }

    #[test]
    fn block_mean_ignores_nan_and_keeps_all_nan_cells_nan() {
        let mut values = Array3::<f32>::zeros((1, 2, 4));
        values[(0, 0, 0)] = 1.0;
        values[(0, 0, 1)] = f32::NAN;
        values[(0, 1, 0)] = 3.0;
        values[(0, 1, 1)] = 5.0;
        values.slice_mut(ndarray::s![0, .., 2..4]).fill(f32::NAN);
        let mean = downsample(values.view(), Level { xy: 2, z: 1 });
        assert_eq!(mean.dim(), (1, 1, 2));
        assert_eq!(mean[(0, 0, 0)], 3.0);
        assert!(mean[(0, 0, 1)].is_nan());
    }
}
