//! Empty-space skipping: what the shader needs per block of [`SKIP_BLOCK`]³ texels to jump
//! over samples that cannot show — the block's value range over it and its interpolation
//! apron, and from that, for composite frames, the Chebyshev distance to the nearest block
//! the transfer function can show (MIP frames take the block's maximum).

/// Edge of an empty-space-skipping block, in texels (the shader's `SKIP_BLOCK`). 4 makes the
/// benchmark's threshold frame 15–20 % faster than 8 and 16 a third slower; smaller blocks
/// cost memory (two floats per block) and time when the transfer function changes (the
/// distance field is recomputed).
pub const SKIP_BLOCK: usize = 4;

/// The value range of each [`SKIP_BLOCK`]³ block of a volume, over the block and a one-texel
/// apron (every texel a sample inside the block can interpolate from), NaN left out.
pub struct BlockRanges {
    /// Blocks along x, y, z.
    pub grid: [usize; 3],
    /// Smallest finite value per block (+Inf when none), x fastest.
    pub min: Vec<f32>,
    /// Largest finite value per block (-Inf when none).
    pub max: Vec<f32>,
}

impl BlockRanges {
    /// The ranges of `values` (`[z][y][x]`).
    pub fn of(values: ndarray::ArrayView3<f32>) -> Self {
        use rayon::prelude::*;
        let (nz, ny, nx) = values.dim();
        let grid = [nx.div_ceil(SKIP_BLOCK), ny.div_ceil(SKIP_BLOCK), nz.div_ceil(SKIP_BLOCK)];
        let standard = values.as_standard_layout();
        let data = standard.as_slice().expect("standard layout");
        // The texels a block's samples can read: the block and one texel either side.
        let span = |block: usize, extent: usize| {
            block * SKIP_BLOCK - (block > 0) as usize..((block + 1) * SKIP_BLOCK + 1).min(extent)
        };
        // `f32::min` and `max` return the other operand for NaN, so NaN is left out.
        let widen = |(low, high): (f32, f32), (a, b): (f32, f32)| (low.min(a), high.max(b));
        const EMPTY: (f32, f32) = (f32::INFINITY, f32::NEG_INFINITY);
        // One layer of blocks per task. Each plane it spans is reduced along x (contiguous
        // rows) into per-row block windows, those along y into the layer: with 4³ blocks every
        // voxel is read about (6/4)² times, row by row, instead of (6/4)³ times in short runs.
        let layers: Vec<Vec<(f32, f32)>> = (0..grid[2])
            .into_par_iter()
            .map(|bz| {
                let mut layer = vec![EMPTY; grid[0] * grid[1]];
                let mut rows = vec![EMPTY; ny * grid[0]];
                for z in span(bz, nz) {
                    for y in 0..ny {
                        let row = &data[(z * ny + y) * nx..][..nx];
                        for bx in 0..grid[0] {
                            rows[y * grid[0] + bx] =
                                row[span(bx, nx)].iter().fold(EMPTY, |r, &v| widen(r, (v, v)));
                        }
                    }
                    for by in 0..grid[1] {
                        let cells = &mut layer[by * grid[0]..][..grid[0]];
                        for y in span(by, ny) {
                            for (cell, &row) in cells.iter_mut().zip(&rows[y * grid[0]..]) {
                                *cell = widen(*cell, row);
                            }
                        }
                    }
                }
                layer
            })
            .collect();
        let ranges = layers.concat();
        Self {
            grid,
            min: ranges.iter().map(|r| r.0).collect(),
            max: ranges.iter().map(|r| r.1).collect(),
        }
    }

    /// 1 for each block where some sample can be visible under a transfer function whose
    /// opacity is zero outside the open interval `visible` (`None`: zero everywhere).
    pub fn occupancy(&self, visible: Option<(f64, f64)>) -> Vec<u32> {
        match visible {
            None => vec![0; self.min.len()],
            Some((low, high)) => self
                .min
                .iter()
                .zip(&self.max)
                .map(|(&min, &max)| u32::from((max as f64) > low && (min as f64) < high))
                .collect(),
        }
    }

    /// For each block, its Chebyshev distance in blocks to the nearest block [`occupancy`]
    /// flags (0 for a flagged block; [`FAR`] when none is flagged): every block closer than
    /// that is empty, so a ray can leave the whole cube of them in one jump instead of one
    /// block at a time. Two raster passes of a chamfer with unit weights over the 26
    /// neighbours give the exact L∞ distance.
    ///
    /// [`occupancy`]: BlockRanges::occupancy
    pub fn empty_distance(&self, visible: Option<(f64, f64)>) -> Vec<u32> {
        let [nx, ny, nz] = self.grid;
        // The grid with a border of FAR on every side, so that no neighbour needs a bounds
        // check: with the 128³ blocks of a 512³ volume this runs on every new transfer function.
        let (px, py) = (nx + 2, ny + 2);
        let padded = |x: usize, y: usize, z: usize| ((z + 1) * py + y + 1) * px + x + 1;
        let mut distance = vec![FAR; px * py * (nz + 2)];
        for (index, &occupied) in self.occupancy(visible).iter().enumerate() {
            if occupied == 1 {
                let (x, y, z) = (index % nx, (index / nx) % ny, index / (nx * ny));
                distance[padded(x, y, z)] = 0;
            }
        }
        // Every causal neighbour precedes a cell in raster order: a negative offset.
        let offsets: Vec<usize> = CAUSAL
            .iter()
            .map(|&(dx, dy, dz)| (-((dz * py as i64 + dy) * px as i64 + dx)) as usize)
            .collect();
        let relax = |distance: &mut Vec<u32>, cell: usize, forward: bool| {
            let mut best = distance[cell];
            for &offset in &offsets {
                let neighbour = if forward { cell - offset } else { cell + offset };
                best = best.min(distance[neighbour] + 1);
            }
            distance[cell] = best.min(FAR);
        };
        for z in 0..nz {
            for y in 0..ny {
                for x in 0..nx {
                    relax(&mut distance, padded(x, y, z), true);
                }
            }
        }
        for z in (0..nz).rev() {
            for y in (0..ny).rev() {
                for x in (0..nx).rev() {
                    relax(&mut distance, padded(x, y, z), false);
                }
            }
        }
        let mut unpadded = Vec::with_capacity(nx * ny * nz);
        for z in 0..nz {
            for y in 0..ny {
                unpadded.extend_from_slice(&distance[padded(0, y, z)..][..nx]);
            }
        }
        unpadded
    }
}

/// [`BlockRanges::empty_distance`] where no block is flagged; any ray leaves the grid first.
pub const FAR: u32 = 1 << 16;

/// Neighbour offsets that precede a block in x-fastest raster order (negate for the reverse).
const CAUSAL: [(i64, i64, i64); 13] = [
    (-1, 0, 0),
    (-1, -1, 0),
    (0, -1, 0),
    (1, -1, 0),
    (-1, -1, -1),
    (0, -1, -1),
    (1, -1, -1),
    (-1, 0, -1),
    (0, 0, -1),
    (1, 0, -1),
    (-1, 1, -1),
    (0, 1, -1),
    (1, 1, -1),
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn block_ranges_cover_each_block_and_its_apron_without_nan() {
        // Edges that are not multiples of the block, a NaN run, an all-NaN corner and ±Inf.
        let (nz, ny, nx) = (10, 13, 19);
        let mut values = ndarray::Array3::from_shape_fn((nz, ny, nx), |(z, y, x)| {
            ((x * 7 + y * 13 + z * 29) % 17) as f32 - 8.0
        });
        for x in 3..9 {
            values[(4, 5, x)] = f32::NAN;
        }
        for z in 8..10 {
            for y in 0..ny {
                for x in 16..19 {
                    values[(z, y, x)] = f32::NAN;
                }
            }
        }
        values[(0, 0, 0)] = f32::INFINITY;
        values[(9, 12, 0)] = f32::NEG_INFINITY;
        let ranges = BlockRanges::of(values.view());
        let grid = [nx.div_ceil(SKIP_BLOCK), ny.div_ceil(SKIP_BLOCK), nz.div_ceil(SKIP_BLOCK)];
        assert_eq!(ranges.grid, grid);
        let span = |block: usize, extent: usize| {
            (block * SKIP_BLOCK).saturating_sub(1)..((block + 1) * SKIP_BLOCK + 1).min(extent)
        };
        for bz in 0..grid[2] {
            for by in 0..grid[1] {
                for bx in 0..grid[0] {
                    let (mut low, mut high) = (f32::INFINITY, f32::NEG_INFINITY);
                    for z in span(bz, nz) {
                        for y in span(by, ny) {
                            for x in span(bx, nx) {
                                let v = values[(z, y, x)];
                                if !v.is_nan() {
                                    low = low.min(v);
                                    high = high.max(v);
                                }
                            }
                        }
                    }
                    let index = (bz * grid[1] + by) * grid[0] + bx;
                    assert_eq!(
                        (ranges.min[index], ranges.max[index]),
                        (low, high),
                        "block ({bx}, {by}, {bz})"
                    );
                }
            }
        }
        assert_eq!(ranges.max[0], f32::INFINITY);
    }

    #[test]
    fn empty_distance_is_the_chebyshev_distance_to_the_nearest_visible_block() {
        // A 9 × 7 × 6 grid of blocks with visible values inside two blocks.
        let b = SKIP_BLOCK;
        let mut values = ndarray::Array3::<f32>::zeros((6 * b, 7 * b, 9 * b));
        values[(b / 2, 2 * b + b / 2, 8 * b + b / 2)] = 10.0; // block (8, 2, 0)
        values[(5 * b + b / 2, b / 2, b / 2)] = 10.0; // block (0, 0, 5)
        let ranges = BlockRanges::of(values.view());
        assert_eq!(ranges.grid, [9, 7, 6]);
        let occupancy = ranges.occupancy(Some((5.0, 20.0)));
        let distance = ranges.empty_distance(Some((5.0, 20.0)));
        let [nx, ny, nz] = ranges.grid;
        let flagged: Vec<(i64, i64, i64)> = (0..occupancy.len())
            .filter(|&i| occupancy[i] == 1)
            .map(|i| ((i % nx) as i64, ((i / nx) % ny) as i64, (i / (nx * ny)) as i64))
            .collect();
        // The apron makes neighbours of the two blocks flagged too.
        assert!(flagged.len() >= 2);
        for z in 0..nz as i64 {
            for y in 0..ny as i64 {
                for x in 0..nx as i64 {
                    let expected = flagged
                        .iter()
                        .map(|&(a, b, c)| (x - a).abs().max((y - b).abs()).max((z - c).abs()))
                        .min()
                        .unwrap() as u32;
                    let index = (z as usize * ny + y as usize) * nx + x as usize;
                    assert_eq!(distance[index], expected, "block ({x}, {y}, {z})");
                }
            }
        }
        assert!(ranges.empty_distance(Some((50.0, 60.0))).iter().all(|&d| d == FAR));
    }
}
