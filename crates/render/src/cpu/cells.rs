//! What lets the CPU ray caster pass over single samples that cannot show. A *cell* is the box
//! between neighbouring voxel centres: cell `(x, y, z)` has the corners `x..=x+1`, `y..=y+1`,
//! `z..=z+1` (clamped at the far faces, so there are as many cells as voxels), and every sample
//! whose position floors to `(x, y, z)` interpolates from those eight corners only. A trilinear
//! sample — also one renormalised over the non-NaN corners — lies between the smallest and
//! largest non-NaN corner, so a cell whose corners cannot reach the opacity ramp holds no
//! visible sample, and a cell whose largest corner is below a ray's maximum cannot raise it.
//! Both tests are exact: skipping by them changes no pixel. For MIP a cell's octants other
//! than its largest corner's have a tighter bound of their own, and a ray that moves less than
//! a cell per sample first tests four or eight samples at a time by a span key ([`MipKeys`]):
//! the largest cell bound of the 4³ cells those samples lie in.
//!
//! Empty-space skipping by 4³ blocks (`gpu::skip`) finds nothing once the threshold is near the
//! noise: every block then holds a noise peak above it. Cells still do: at a 3σ threshold 2.7 %
//! of the cells of the benchmark cube can show, at 2σ 16 %; and of those, half-cells (octants,
//! see [`CellBits`]) a quarter or less.

use rayon::prelude::*;

/// One bit per half-cell (1: a sample there can show), in bricks of 8³ half-cells: a brick is
/// one cache line (eight words, one per z layer of 8 × 8), so a ray's consecutive samples mostly
/// read the line the sample before read (linear bytes, one cell per byte, made the 3σ frame wait
/// on memory: a ray along z touches a new line at every sample). A half-cell is an octant of a
/// cell: a trilinear function on it is trilinear again, with the cell's interpolant at the
/// octant's corners (corners, edge midpoints, face centres, centre) as its corner values, so it
/// too lies between them; in a cell with one noise peak above a 2σ ramp usually one or two
/// octants of eight can show (measured: 4.5× fewer samples to interpolate than by whole cells).
pub(super) struct CellBits {
    words: Vec<u64>,
    /// Bricks along x, y, z.
    grid: [usize; 3],
}

impl CellBits {
    /// One bit per half-cell of a volume of `dims` cells, from each cell's octant byte (x
    /// fastest; bit `x | y << 1 | z << 2` for the upper half along each axis).
    fn pack_halves(octants: &[u8], dims: [usize; 3]) -> CellBits {
        let [nx, ny, nz] = dims;
        let halves = [2 * nx, 2 * ny, 2 * nz];
        let grid = halves.map(|n| n.div_ceil(8));
        let mut words = vec![0u64; grid[0] * grid[1] * grid[2] * 8];
        words.par_chunks_mut(8).enumerate().for_each(|(brick, layers)| {
            let (bx, by, bz) =
                (brick % grid[0], brick / grid[0] % grid[1], brick / (grid[0] * grid[1]));
            for (dz, word) in layers.iter_mut().enumerate() {
                let z = bz * 8 + dz;
                if z >= halves[2] {
                    break;
                }
                for y in by * 8..(by * 8 + 8).min(halves[1]) {
                    for x in bx * 8..(bx * 8 + 8).min(halves[0]) {
                        let cell = ((z >> 1) * ny + (y >> 1)) * nx + (x >> 1);
                        let octant = (x & 1) | (y & 1) << 1 | (z & 1) << 2;
                        if octants[cell] >> octant & 1 == 1 {
                            *word |= 1 << ((y & 7) << 3 | (x & 7));
                        }
                    }
                }
            }
        });
        CellBits { words, grid }
    }

    /// The bit of the half-cell `half` (`[x, y, z]`, twice the position's integer part).
    #[inline(always)]
    pub(super) fn get(&self, half: [usize; 3]) -> bool {
        let [x, y, z] = half;
        let brick = ((z >> 3) * self.grid[1] + (y >> 3)) * self.grid[0] + (x >> 3);
        self.words[brick * 8 + (z & 7)] >> ((y & 7) << 3 | (x & 7)) & 1 == 1
    }

    /// The words and the brick grid, for the vector lookup in `march.rs`. Word indices of
    /// cells inside the volume are below `words.len()`; as 32-bit halves, below 2³¹ for any
    /// volume of fewer than 2³⁶ cells.
    pub(super) fn raw(&self) -> (&[u64], [usize; 3]) {
        (&self.words, self.grid)
    }
}

/// A key per cell in bricks of 4³ (for 16-bit keys two cache lines), for the same reason as
/// [`CellBits`].
pub(super) struct CellKeys<T = u16> {
    keys: Vec<T>,
    grid: [usize; 3],
}

impl<T: Copy + Default + Send + Sync> CellKeys<T> {
    fn pack(linear: &[T], dims: [usize; 3]) -> CellKeys<T> {
        let [nx, ny, nz] = dims;
        let grid = [nx.div_ceil(4), ny.div_ceil(4), nz.div_ceil(4)];
        // One key of padding: the vector lookup reads 32 bits at a key.
        let mut keys = vec![T::default(); grid[0] * grid[1] * grid[2] * 64 + 1];
        keys.par_chunks_mut(64).enumerate().for_each(|(brick, out)| {
            let (bx, by, bz) =
                (brick % grid[0], brick / grid[0] % grid[1], brick / (grid[0] * grid[1]));
            for z in bz * 4..(bz * 4 + 4).min(nz) {
                for y in by * 4..(by * 4 + 4).min(ny) {
                    for x in bx * 4..(bx * 4 + 4).min(nx) {
                        out[(z & 3) << 4 | (y & 3) << 2 | (x & 3)] = linear[(z * ny + y) * nx + x];
                    }
                }
            }
        });
        CellKeys { keys, grid }
    }

    /// The keys (with one of padding) and the brick grid, for the vector lookup in `march.rs`.
    pub(super) fn raw(&self) -> (&[T], [usize; 3]) {
        (&self.keys, self.grid)
    }

    /// The key of the cell whose first corner is `voxel` (`[x, y, z]`).
    #[inline(always)]
    pub(super) fn get(&self, voxel: [usize; 3]) -> T {
        let [x, y, z] = voxel;
        let brick = ((z >> 2) * self.grid[1] + (y >> 2)) * self.grid[0] + (x >> 2);
        self.keys[brick * 64 + ((z & 3) << 4 | (y & 3) << 2 | (x & 3))]
    }
}

/// The eight corners of every cell combined with `join` (bitwise or, or max), from a value per
/// voxel; separable, one plane per task.
fn combine_corners<T, F>(per_voxel: &[T], dims: [usize; 3], join: F) -> Vec<T>
where
    T: Copy + Send + Sync,
    F: Fn(T, T) -> T + Sync,
{
    let [nx, ny, nz] = dims;
    let plane = nx * ny;
    // Along x and y within each plane.
    let mut planes: Vec<T> = per_voxel.to_vec();
    planes.par_chunks_mut(plane).enumerate().for_each(|(z, out)| {
        let source = &per_voxel[z * plane..][..plane];
        for y in 0..ny {
            let row = &source[y * nx..][..nx];
            let next_row = &source[(y + 1).min(ny - 1) * nx..][..nx];
            for x in 0..nx {
                let x1 = (x + 1).min(nx - 1);
                out[y * nx + x] = join(join(row[x], row[x1]), join(next_row[x], next_row[x1]));
            }
        }
    });
    // Along z.
    let mut cells: Vec<T> = planes.clone();
    cells.par_chunks_mut(plane).enumerate().for_each(|(z, out)| {
        let next = &planes[(z + 1).min(nz - 1) * plane..][..plane];
        for (cell, &above) in out.iter_mut().zip(next) {
            *cell = join(*cell, above);
        }
    });
    cells
}

/// The cells where a sample can have a non-zero opacity under a transfer function whose
/// opacity is zero outside the open interval `visible` (`None`: nothing is visible).
pub(super) fn visible_cells(
    values: &[f32],
    dims: [usize; 3],
    visible: Option<(f64, f64)>,
) -> CellBits {
    let flags = visible_flags(values, dims, visible);
    let octants = match visible {
        Some(range) => visible_octants(values, dims, &flags, range),
        None => vec![0; flags.len()],
    };
    CellBits::pack_halves(&octants, dims)
}

/// The octant bits (see [`CellBits`]) of every cell `flags` marks.
fn visible_octants(
    values: &[f32],
    dims: [usize; 3],
    flags: &[u8],
    (low, high): (f64, f64),
) -> Vec<u8> {
    per_cell(values, dims, |cell, corners| {
        if flags[cell] == 0 {
            0
        } else {
            cell_octants(&corners.values(), low, high)
        }
    })
}

/// The eight corners of one cell, clamped at the far faces, read when asked for.
#[derive(Clone, Copy)]
struct Corners<'a> {
    values: &'a [f32],
    /// The index of the first corner, and the steps to the next along x, y, z (0 at a far
    /// face).
    first: usize,
    steps: [usize; 3],
}

impl Corners<'_> {
    /// The corner values, bit `x | y << 1 | z << 2` for the upper corner along each axis.
    #[inline(always)]
    fn values(&self) -> [f32; 8] {
        let [dx, dy, dz] = self.steps;
        std::array::from_fn(|corner| {
            let offset = if corner & 1 == 1 { dx } else { 0 }
                + if corner & 2 == 2 { dy } else { 0 }
                + if corner & 4 == 4 { dz } else { 0 };
            self.values[self.first + offset]
        })
    }
}

/// `cell(index, corners)` for every cell (x fastest, as many as voxels), one z plane per task.
fn per_cell<T, F>(values: &[f32], dims: [usize; 3], cell: F) -> Vec<T>
where
    T: Copy + Default + Send,
    F: Fn(usize, Corners<'_>) -> T + Sync,
{
    let [nx, ny, nz] = dims;
    let plane = nx * ny;
    let mut out = vec![T::default(); values.len()];
    out.par_chunks_mut(plane).enumerate().for_each(|(z, layer)| {
        let dz = if z + 1 < nz { plane } else { 0 };
        for y in 0..ny {
            let dy = if y + 1 < ny { nx } else { 0 };
            for x in 0..nx {
                let dx = usize::from(x + 1 < nx);
                let first = z * plane + y * nx + x;
                let corners = Corners { values, first, steps: [dx, dy, dz] };
                layer[y * nx + x] = cell(first, corners);
            }
        }
    });
    out
}

/// The octant bits of one cell from its corners (bit `x | y << 1 | z << 2` for the upper
/// corner along each axis); all set where a corner is not finite (the bound then does not hold
/// as simply, and the cell's own bit decides).
fn cell_octants(corners: &[f32; 8], low: f64, high: f64) -> u8 {
    if corners.iter().any(|v| !v.is_finite()) {
        return 0xff;
    }
    // The interpolant at the 3³ half-voxel points of the cell, f64 (no rounding across the
    // ramp's ends).
    let mut points = [[[0f64; 3]; 3]; 3];
    let along = |a: f64, b: f64| [a, 0.5 * (a + b), b];
    let mut edges = [[[0f64; 3]; 2]; 2];
    for (z, row) in edges.iter_mut().enumerate() {
        for (y, edge) in row.iter_mut().enumerate() {
            let first = z << 2 | y << 1;
            *edge = along(corners[first] as f64, corners[first | 1] as f64);
        }
    }
    for x in 0..3 {
        for z in 0..2 {
            let [a, m, b] = along(edges[z][0][x], edges[z][1][x]);
            points[2 * z][0][x] = a;
            points[2 * z][1][x] = m;
            points[2 * z][2][x] = b;
        }
    }
    points[1] =
        std::array::from_fn(|y| std::array::from_fn(|x| 0.5 * (points[0][y][x] + points[2][y][x])));
    let class = |v: f64| -> u8 {
        if low.is_finite() && v <= low {
            1
        } else if high.is_finite() && v >= high {
            4
        } else {
            2
        }
    };
    let mut octants = 0u8;
    for octant in 0..8 {
        let (ox, oy, oz) = (octant & 1, octant >> 1 & 1, octant >> 2 & 1);
        let mut bits = 0u8;
        for corner in 0..8 {
            let (cx, cy, cz) = (corner & 1, corner >> 1 & 1, corner >> 2 & 1);
            bits |= class(points[oz + cz][oy + cy][ox + cx]);
        }
        if bits & 2 != 0 || bits & 5 == 5 {
            octants |= 1 << octant;
        }
    }
    octants
}

/// [`visible_cells`] as one byte per cell, x fastest.
fn visible_flags(values: &[f32], dims: [usize; 3], visible: Option<(f64, f64)>) -> Vec<u8> {
    let Some((low, high)) = visible else {
        return vec![0; values.len()];
    };
    // A voxel's bit: 1 at or below the ramp's start, 2 inside the ramp, 4 at or past its end,
    // none for NaN. An infinite bound is never reached: ±Inf then takes the end opacity.
    const BELOW: u8 = 1;
    const INSIDE: u8 = 2;
    const ABOVE: u8 = 4;
    let class: Vec<u8> = values
        .par_iter()
        .map(|&v| {
            let v = v as f64;
            if v.is_nan() {
                0
            } else if low.is_finite() && v <= low {
                BELOW
            } else if high.is_finite() && v >= high {
                ABOVE
            } else {
                INSIDE
            }
        })
        .collect();
    let mut cells = combine_corners(&class, dims, |a, b| a | b);
    cells.par_iter_mut().for_each(|bits| {
        // Corners on both sides of the ramp interpolate through it.
        *bits = u8::from(*bits & INSIDE != 0 || *bits & (BELOW | ABOVE) == BELOW | ABOVE);
    });
    cells
}

/// An order-preserving 32-bit key of a float (NaN below everything).
fn key(value: f32) -> u32 {
    if value.is_nan() {
        return 0;
    }
    let bits = value.to_bits();
    if bits >> 31 == 1 {
        !bits
    } else {
        bits | 0x8000_0000
    }
}

/// The largest non-NaN corner of each cell as a 16-bit upper bound of its [`key`] (0 for a cell
/// of NaN corners only): a sample in a cell whose bound is at most [`floor_key`]`(m)` is at most
/// `m`. Half the memory of a float per cell, at a relative precision of 2⁻⁷.
/// What [`iso_bands`] gives a cell that a level crosses or a blank corner touches.
pub(super) const STRADDLES: u8 = u8::MAX;

/// Per cell (indexed as its first corner; the last layer's cells are its voxels, clamped as
/// samples are) the number of the sorted `levels` at most all its corners' values when that
/// number is the same for all eight, else [`STRADDLES`].
pub(super) fn iso_bands(values: &[f32], dims: [usize; 3], levels: &[f64]) -> Vec<u8> {
    let [nx, ny, nz] = dims;
    let band = |v: f32| -> u8 {
        if v.is_nan() {
            STRADDLES
        } else {
            levels.iter().take_while(|&&level| f64::from(v) >= level).count() as u8
        }
    };
    let mut bands = vec![0u8; values.len()];
    bands.par_chunks_mut(nx * ny).enumerate().for_each(|(z, plane)| {
        for y in 0..ny {
            for x in 0..nx {
                let mut first = None;
                let mut same = true;
                'corners: for dz in 0..2 {
                    for dy in 0..2 {
                        for dx in 0..2 {
                            let (cx, cy, cz) =
                                ((x + dx).min(nx - 1), (y + dy).min(ny - 1), (z + dz).min(nz - 1));
                            let b = band(values[(cz * ny + cy) * nx + cx]);
                            match first {
                                None => first = Some(b),
                                Some(f) if f != b || b == STRADDLES => {
                                    same = false;
                                    break 'corners;
                                }
                                _ => {}
                            }
                            if b == STRADDLES {
                                same = false;
                                break 'corners;
                            }
                        }
                    }
                }
                plane[y * nx + x] = if same { first.unwrap_or(STRADDLES) } else { STRADDLES };
            }
        }
    });
    bands
}

pub(super) fn cell_maxima(values: &[f32], dims: [usize; 3]) -> MipKeys {
    let entries = per_cell(values, dims, |_, corners| cell_entry(corners.values()));
    let bounds: Vec<u16> = entries.par_iter().map(|&entry| entry as u16).collect();
    let spans = span_maxima(&bounds, dims);
    MipKeys { cells: CellKeys::pack(&entries, dims), spans: CellKeys::pack(&spans, dims) }
}

/// A cell's [`MipKeys::cells`] entry from its corners (bit `x | y << 1 | z << 2` for the upper
/// corner along each axis).
///
/// Its largest corner `a` bounds every sample in the cell; a sample in any other octant is
/// bounded more tightly. An octant's samples lie between its eight corners (the cell's
/// interpolant at a corner, edge midpoints, face centres and the centre, see [`CellBits`]), and
/// of the 27 such points of a cell only the corner `a` belongs to octant `a` alone; every other
/// point is a corner other than `a`, or a midpoint of an edge (at most the larger of its two
/// corners, or half of `a` and its largest neighbour), or an average of such midpoints. So
/// outside octant `a` no sample exceeds the larger of the other corners and the midpoint of `a`
/// and its largest neighbour: in white noise about half a peak, where a ray's maximum is
/// nearly a whole one. Cells with a blank or infinite corner, whose samples follow the NaN
/// rule instead, keep the one bound.
fn cell_entry(corners: [f32; 8]) -> u32 {
    let largest = corners.iter().map(|&v| key(v)).max().unwrap_or(0);
    let bound = if largest == 0 { 0 } else { ((largest as u64 + 0xffff) >> 16).min(0xffff) as u32 };
    if !corners.iter().all(|v| v.is_finite()) {
        return bound | 0x1fff << 19;
    }
    let mut peak = 0;
    for (corner, &value) in corners.iter().enumerate() {
        if value > corners[peak] {
            peak = corner;
        }
    }
    let others =
        (0..8).filter(|&c| c != peak).map(|c| f64::from(corners[c])).fold(f64::MIN, f64::max);
    let neighbour =
        [1, 2, 4].map(|axis| f64::from(corners[peak ^ axis])).into_iter().fold(f64::MIN, f64::max);
    let elsewhere = others.max(0.5 * (f64::from(corners[peak]) + neighbour));
    // One 13-bit step above the float's key: room for the rounding to f32, here and in the
    // march's interpolation.
    let coarse = ((key(elsewhere as f32) >> 19) + 1).min(0x1fff);
    bound | (peak as u32) << 16 | coarse << 19
}

/// The bound of a cell's samples in `octant` (`x | y << 1 | z << 2`, as its corners) from its
/// [`MipKeys::cells`] entry, as a 16-bit key.
#[inline(always)]
pub(super) fn octant_bound(entry: u32, octant: usize) -> u16 {
    let bound = entry as u16;
    if octant == (entry >> 16 & 7) as usize {
        bound
    } else {
        bound.min(((entry >> 19) << 3) as u16)
    }
}

/// Cells along each axis that a [`MipKeys::spans`] key covers from its cell on.
pub(super) const SPAN: usize = 4;

/// What a MIP ray passes over samples by: bounds per cell, and one per [`SPAN`]³ cells.
///
/// The span keys let one test pass over [`SPAN`] consecutive samples where a ray moves at most
/// one cell per sample along every axis (a step of at most a voxel): their cells then lie in
/// the `SPAN`³ cells from the first one's towards the ray's direction. In white noise a cell
/// bound passes a ray's running maximum for about one sample in a hundred and a span key for
/// one in ten (counted on the benchmark cube), so most groups of eight samples are passed
/// over by two span keys instead of eight cell keys.
pub(super) struct MipKeys {
    /// Per cell its bound (bits 0–15, a 16-bit key), its largest corner (bits 16–18) and a
    /// 13-bit key (bits 19–31) bounding its samples in the other octants ([`octant_bound`]).
    pub(super) cells: CellKeys<u32>,
    /// Per cell the largest cell bound of the cells `x..x+SPAN`, `y..y+SPAN`, `z..z+SPAN`
    /// (clamped).
    pub(super) spans: CellKeys,
}

/// Per cell the largest of `bounds` over the [`SPAN`]³ cells from it on (clamped at the far
/// faces), separable: one axis at a time.
fn span_maxima(bounds: &[u16], dims: [usize; 3]) -> Vec<u16> {
    let [nx, ny, nz] = dims;
    let plane = nx * ny;
    let mut along_xy = vec![0u16; bounds.len()];
    along_xy.par_chunks_mut(plane).zip(bounds.par_chunks(plane)).for_each(|(out, source)| {
        let mut along_x = vec![0u16; plane];
        for y in 0..ny {
            let row = &source[y * nx..][..nx];
            for x in 0..nx {
                along_x[y * nx + x] = row[x..(x + SPAN).min(nx)].iter().copied().max().unwrap_or(0);
            }
        }
        for y in 0..ny {
            for x in 0..nx {
                out[y * nx + x] =
                    (y..(y + SPAN).min(ny)).map(|j| along_x[j * nx + x]).max().unwrap_or(0);
            }
        }
    });
    let mut spans = vec![0u16; bounds.len()];
    spans.par_chunks_mut(plane).enumerate().for_each(|(z, out)| {
        for layer in z..(z + SPAN).min(nz) {
            for (cell, &bound) in out.iter_mut().zip(&along_xy[layer * plane..][..plane]) {
                *cell = (*cell).max(bound);
            }
        }
    });
    spans
}

/// The 16-bit lower bound of `value`'s [`key`], to compare with [`cell_maxima`].
pub(super) fn floor_key(value: f32) -> u16 {
    (key(value) >> 16) as u16
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_keep_the_order_of_floats() {
        let values =
            [f32::NEG_INFINITY, -3.5, -1e-30, -0.0, 0.0, 1e-30, 2.0, 7.5e12, f32::INFINITY];
        for pair in values.windows(2) {
            assert!(key(pair[0]) <= key(pair[1]), "{pair:?}");
        }
        assert!(key(f32::NAN) < key(f32::NEG_INFINITY));
    }

    #[test]
    fn a_cell_bound_is_never_below_its_largest_corner() {
        let dims = [5, 4, 3];
        let values: Vec<f32> = (0..60)
            .map(|i| if i % 11 == 3 { f32::NAN } else { (i as f32 * 0.37).sin() * 9.0 })
            .collect();
        let bounds = cell_maxima(&values, dims);
        for z in 0..3 {
            for y in 0..4 {
                for x in 0..5 {
                    let mut largest = f32::NEG_INFINITY;
                    for (dx, dy, dz) in (0..8).map(|c| (c & 1, c >> 1 & 1, c >> 2 & 1)) {
                        let index = ((z + dz).min(2) * 4 + (y + dy).min(3)) * 5 + (x + dx).min(4);
                        if !values[index].is_nan() {
                            largest = largest.max(values[index]);
                        }
                    }
                    let bound = bounds.cells.get([x, y, z]) as u16;
                    // The bound admits the corner and is no looser than one 16-bit step.
                    assert!(bound >= floor_key(largest), "cell {x} {y} {z}");
                    assert!(bound <= floor_key(largest) + 1, "cell {x} {y} {z}");
                }
            }
        }
    }

    /// Every sample of a cell, interpolated in f32 as the march does, is within its octant's
    /// bound, and a cell with one noise peak bounds its other octants at about half the peak.
    #[test]
    fn an_octant_bound_holds_every_sample_of_its_octant() {
        let lerp = |a: f32, b: f32, t: f32| a + t * (b - a);
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut random = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 40) as f32 / (1u64 << 24) as f32
        };
        let weights = [0.0, 0.25, 0.4999, 0.5, 0.75, 1.0];
        for cell in 0..2000 {
            let mut corners = [0f32; 8];
            for corner in &mut corners {
                *corner = (random() - 0.5) * 4.0;
            }
            if cell % 3 == 0 {
                corners[cell % 8] = 3.0 + random() * 4.0;
            }
            if cell % 7 == 1 {
                corners[(cell + 3) % 8] = corners[cell % 8];
            }
            let entry = cell_entry(corners);
            for &wx in &weights {
                for &wy in &weights {
                    for &wz in &weights {
                        let c = |i: usize| corners[i];
                        let value = lerp(
                            lerp(lerp(c(0), c(1), wx), lerp(c(2), c(3), wx), wy),
                            lerp(lerp(c(4), c(5), wx), lerp(c(6), c(7), wx), wy),
                            wz,
                        );
                        // The octant as the march finds it: the doubled position's parity.
                        let octant = usize::from(wx >= 0.5)
                            | usize::from(wy >= 0.5) << 1
                            | usize::from(wz >= 0.5) << 2;
                        let bound = octant_bound(entry, octant);
                        assert!(bound >= floor_key(value), "cell {corners:?} at {wx} {wy} {wz}");
                    }
                }
            }
            if cell % 3 == 0 && cell % 7 != 1 {
                let peak = cell % 8;
                let elsewhere = octant_bound(entry, peak ^ 7);
                assert!(elsewhere < floor_key(corners[peak]), "cell {corners:?}");
                assert_eq!(octant_bound(entry, peak), entry as u16);
            }
        }
        // A blank or infinite corner: one bound for the whole cell.
        for odd in [f32::NAN, f32::INFINITY] {
            let entry = cell_entry([0.0, 1.0, odd, 0.5, 0.0, 0.0, 2.0, 0.0]);
            assert!((0..8).all(|octant| octant_bound(entry, octant) == entry as u16));
        }
    }

    #[test]
    fn a_span_key_is_the_largest_bound_of_its_cells() {
        let dims = [7, 5, 6];
        let values: Vec<f32> = (0..210)
            .map(|i| if i % 13 == 5 { f32::NAN } else { (i as f32 * 0.731).sin() * 4.0 })
            .collect();
        let keys = cell_maxima(&values, dims);
        for (z, y, x) in
            (0..6).flat_map(|z| (0..5).flat_map(move |y| (0..7).map(move |x| (z, y, x))))
        {
            let mut largest = 0;
            for dz in 0..SPAN {
                for dy in 0..SPAN {
                    for dx in 0..SPAN {
                        let cell = [(x + dx).min(6), (y + dy).min(4), (z + dz).min(5)];
                        largest = largest.max(keys.cells.get(cell) as u16);
                    }
                }
            }
            assert_eq!(keys.spans.get([x, y, z]), largest, "cell {x} {y} {z}");
        }
    }

    #[test]
    fn cells_straddling_the_ramp_or_inside_it_are_visible() {
        // One row of voxels: a cell is visible when its corners reach into (1, 3).
        let values = [0.0f32, 0.5, 2.0, 0.0, 5.0, 6.0, f32::NAN, 0.0];
        let cells = visible_flags(&values, [8, 1, 1], Some((1.0, 3.0)));
        assert_eq!(cells, [0, 1, 1, 1, 0, 0, 0, 0]);
        // Half-cells: of cell 2 (2 → 0) only the half nearer the 2 reaches the ramp.
        let bits = visible_cells(&values, [8, 1, 1], Some((1.0, 3.0)));
        let halves: Vec<u8> = (0..16).map(|x| u8::from(bits.get([x, 0, 0]))).collect();
        assert_eq!(halves, [0, 0, 1, 1, 1, 0, 1, 1, 0, 0, 0, 0, 0, 0, 0, 0]);
        // An open-ended ramp shows +Inf.
        let cells = visible_flags(&[0.0, f32::INFINITY], [2, 1, 1], Some((1.0, f64::INFINITY)));
        assert_eq!(cells, [1, 1]);
        assert_eq!(visible_flags(&values, [8, 1, 1], None), [0; 8]);
    }
}
