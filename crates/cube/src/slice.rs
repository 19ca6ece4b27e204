//! Planes and spectra through the full-resolution cube, answered exactly from what the server
//! holds: [`Cube::sample_plane`] samples any plane (trilinear, the renderer's rule for blanks)
//! from the bricks it crosses, read through the brick cache; [`Cube::spectrum`] reads the voxel
//! columns of a sky region, from IDIA's `SwizzledData` (z fastest) where the file has it.
//!
//! Positions are 0-based full-resolution voxel coordinates, a voxel's centre integral, as
//! everywhere in the protocol. A position is inside the cube when it lies within a voxel's
//! extent (−½ to n − ½ on each axis); outside, a sample is NaN.

use std::sync::atomic::{AtomicBool, Ordering};

use ndarray::Array3;
use rayon::prelude::*;

use crate::bricks::{BrickGrid, BrickId, SharedBrick, BRICK_SIZE};
use crate::cache::BrickCache;
use crate::cube::Cube;
use crate::error::Result;
use crate::geometry::Region;
use crate::level::Level;

/// A plane's sampling grid: output pixel `(i, j)` (row `j` from the top) samples voxel position
/// `origin + i·u + j·v`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plane {
    /// The position of pixel (0, 0).
    pub origin: [f64; 3],
    /// The step from one column to the next.
    pub u: [f64; 3],
    /// The step from one row to the next.
    pub v: [f64; 3],
    /// Pixels per row.
    pub width: usize,
    /// Rows.
    pub height: usize,
}

impl Plane {
    /// The plane of a cube of `dimensions` through the voxel centres at index `position` along
    /// `normal` (0: a YZ plane, 1: XZ, 2: XY, a channel), a pixel a voxel: columns along the
    /// lower of the other two axes, rows along the higher (the slice panel's XY, XZ and YZ).
    pub fn through_voxels(normal: usize, position: usize, dimensions: [usize; 3]) -> Plane {
        let [column, row] = match normal {
            0 => [1, 2],
            1 => [0, 2],
            _ => [0, 1],
        };
        let unit = |axis: usize| {
            let mut step = [0.0; 3];
            step[axis] = 1.0;
            step
        };
        let mut origin = [0.0; 3];
        origin[normal.min(2)] = position as f64;
        Plane {
            origin,
            u: unit(column),
            v: unit(row),
            width: dimensions[column],
            height: dimensions[row],
        }
    }

    /// The position pixel `(i, j)` samples.
    pub fn position(&self, i: usize, j: usize) -> [f64; 3] {
        let (i, j) = (i as f64, j as f64);
        [0, 1, 2].map(|axis| self.origin[axis] + i * self.u[axis] + j * self.v[axis])
    }
}

/// A sampled plane.
#[derive(Clone, Debug)]
pub struct SampledPlane {
    /// `width · height` values, row-major from the top row, NaN for blanks and outside.
    pub values: Vec<f32>,
    /// How many values are finite.
    pub finite: usize,
    /// How many bricks the plane needed.
    pub bricks: usize,
    /// Where the voxels came from: `"bricks"` (through the brick cache) or `"swizzled"` (an
    /// axis-aligned plane containing the spectral axis, read from IDIA's z-fastest copy).
    pub read_from: &'static str,
}

/// Where a position falls for trilinear sampling along one axis of `n` voxels: the two voxels
/// it lies between (clamped at the edges), the weight of the second and the nearest one; `None`
/// outside the cube.
fn along(position: f64, n: usize) -> Option<(usize, usize, f64, usize)> {
    if !(position >= -0.5 && position <= n as f64 - 0.5) {
        return None;
    }
    let clamped = position.clamp(0.0, (n - 1) as f64);
    let low = clamped.floor() as usize;
    let high = (low + 1).min(n - 1);
    let weight = clamped - low as f64;
    Some((low, high, weight, if weight < 0.5 { low } else { high }))
}

/// The bricks of the full resolution, indexed by grid position (x fastest), those a plane needs
/// read.
struct Bricks {
    grid: BrickGrid,
    bricks: Vec<Option<SharedBrick>>,
}

impl Bricks {
    fn index(&self, x: usize, y: usize, z: usize) -> usize {
        let [nx, ny, _] = self.grid.counts;
        x / BRICK_SIZE + nx * (y / BRICK_SIZE + ny * (z / BRICK_SIZE))
    }

    fn voxel(&self, x: usize, y: usize, z: usize) -> f32 {
        let brick = self.bricks[self.index(x, y, z)].as_ref().expect("every needed brick is read");
        brick.values[(z % BRICK_SIZE, y % BRICK_SIZE, x % BRICK_SIZE)]
    }
}

impl Cube {
    /// The full-resolution bricks `plane`'s samples touch (their trilinear corners), in id
    /// order: what [`Cube::sample_plane`] reads.
    pub fn plane_bricks(&self, plane: &Plane) -> Vec<BrickId> {
        self.rows_bricks(plane, 0..plane.height)
    }

    /// The bricks the samples of rows `rows` of `plane` touch, in id order.
    fn rows_bricks(&self, plane: &Plane, rows: std::ops::Range<usize>) -> Vec<BrickId> {
        let shape = self.shape().to_array();
        let probe = Bricks { grid: BrickGrid::new(self.shape()), bricks: Vec::new() };
        let needed: Vec<AtomicBool> =
            (0..probe.grid.brick_count()).map(|_| AtomicBool::new(false)).collect();
        rows.into_par_iter().for_each(|j| {
            let mut last = usize::MAX;
            for i in 0..plane.width {
                let p = plane.position(i, j);
                let (Some(x), Some(y), Some(z)) =
                    (along(p[0], shape[0]), along(p[1], shape[1]), along(p[2], shape[2]))
                else {
                    continue;
                };
                for corner in 0..8usize {
                    let pick = |(low, high, _, _): (usize, usize, f64, usize), bit: usize| {
                        if corner >> bit & 1 == 1 {
                            high
                        } else {
                            low
                        }
                    };
                    let index = probe.index(pick(x, 0), pick(y, 1), pick(z, 2));
                    if index != last {
                        needed[index].store(true, Ordering::Relaxed);
                        last = index;
                    }
                }
            }
        });
        needed
            .iter()
            .enumerate()
            .filter(|(_, needed)| needed.load(Ordering::Relaxed))
            .map(|(index, _)| BrickId(index as u32))
            .collect()
    }

    /// Samples `plane` through the full-resolution cube (see the module documentation): exact
    /// copies of the data where a position is integral, trilinear between voxels otherwise; a
    /// sample whose nearest voxel is NaN is NaN, else the NaN corners are left out and the
    /// others' weights renormalised. Reads only the bricks the plane's samples touch, through
    /// `cache`.
    pub fn sample_plane(&self, plane: &Plane, cache: &BrickCache) -> Result<SampledPlane> {
        if let Some(sampled) = self.spectral_plane(plane) {
            return sampled;
        }
        self.sample_plane_holding(plane, cache, SLICE_BAND_BRICKS)
    }

    /// As [`Cube::sample_plane`] through the bricks (never `SwizzledData`), holding at most
    /// `most_bricks` bricks at once (a band of a single row may hold more: all it needs). For
    /// tests of the banding.
    #[doc(hidden)]
    pub fn sample_plane_holding(
        &self,
        plane: &Plane,
        cache: &BrickCache,
        most_bricks: usize,
    ) -> Result<SampledPlane> {
        let shape = self.shape().to_array();
        let grid = BrickGrid::new(self.shape());
        let corners = |i: usize, j: usize| -> Option<[(usize, usize, f64, usize); 3]> {
            let p = plane.position(i, j);
            Some([along(p[0], shape[0])?, along(p[1], shape[1])?, along(p[2], shape[2])?])
        };
        // Band by band of rows, each band's bricks read (through the cache) and let go before
        // the next: a huge oblique plane through a huge cube holds at most
        // SLICE_BAND_BRICKS bricks at once, not every brick it crosses.
        let mut values = vec![f32::NAN; plane.width * plane.height];
        let mut touched = vec![false; grid.brick_count()];
        let mut start = 0;
        while start < plane.height {
            let mut rows = SLICE_BAND_ROWS.min(plane.height - start);
            let mut needed = self.rows_bricks(plane, start..start + rows);
            while needed.len() > most_bricks && rows > 1 {
                rows /= 2;
                needed = self.rows_bricks(plane, start..start + rows);
            }
            let mut slots: Vec<Option<BrickId>> = vec![None; grid.brick_count()];
            for &id in &needed {
                slots[id.0 as usize] = Some(id);
                touched[id.0 as usize] = true;
            }
            let read: Vec<Result<Option<SharedBrick>>> = slots
                .into_par_iter()
                .map(|id| id.map(|id| self.brick(Level::FULL, id, cache)).transpose())
                .collect();
            let bricks = Bricks { grid, bricks: read.into_iter().collect::<Result<Vec<_>>>()? };
            let band = &mut values[start * plane.width..(start + rows) * plane.width];
            band.par_chunks_mut(plane.width.max(1)).enumerate().for_each(|(row, line)| {
                let j = start + row;
                for (i, out) in line.iter_mut().enumerate() {
                    let Some([x, y, z]) = corners(i, j) else { continue };
                    if bricks.voxel(x.3, y.3, z.3).is_nan() {
                        continue;
                    }
                    let (mut sum, mut total) = (0f64, 0f64);
                    for corner in 0..8usize {
                        let pick = |(low, high, weight, _): (usize, usize, f64, usize),
                                    bit: usize| {
                            if corner >> bit & 1 == 1 {
                                (high, weight)
                            } else {
                                (low, 1.0 - weight)
                            }
                        };
                        let ((xi, wx), (yi, wy), (zi, wz)) = (pick(x, 0), pick(y, 1), pick(z, 2));
                        let w = wx * wy * wz;
                        if w > 0.0 {
                            let v = bricks.voxel(xi, yi, zi);
                            if !v.is_nan() {
                                sum += w * v as f64;
                                total += w;
                            }
                        }
                    }
                    if total > 0.0 {
                        *out = (sum / total) as f32;
                    }
                }
            });
            start += rows;
        }
        let count = touched.iter().filter(|&&t| t).count();
        let finite = values.iter().filter(|v| v.is_finite()).count();
        Ok(SampledPlane { values, finite, bricks: count, read_from: "bricks" })
    }

    /// An XZ or YZ plane through voxel centres (unit steps along x or y and z from an integral
    /// origin) of a source with a z-fastest copy (IDIA's `SwizzledData`): its voxels are the
    /// plane's values, read from that copy in a few contiguous runs instead of a layer of
    /// bricks each. `None` for any other plane or source.
    fn spectral_plane(&self, plane: &Plane) -> Option<Result<SampledPlane>> {
        let along_x = plane.u == [1.0, 0.0, 0.0];
        if plane.v != [0.0, 0.0, 1.0] || !(along_x || plane.u == [0.0, 1.0, 0.0]) {
            return None;
        }
        if plane.origin.iter().any(|c| c.fract() != 0.0 || c.abs() > 1e9) {
            return None;
        }
        let shape = self.shape().to_array().map(|n| n as i64);
        let origin = plane.origin.map(|c| c as i64);
        let (across, fixed) = if along_x { (0, 1) } else { (1, 0) };
        let within = |start: i64, count: usize, n: i64| -> (i64, i64) {
            (start.max(0).min(n), (start + count as i64).max(0).min(n))
        };
        let (a0, a1) = within(origin[across], plane.width, shape[across]);
        let (z0, z1) = within(origin[2], plane.height, shape[2]);
        let mut values = vec![f32::NAN; plane.width * plane.height];
        let inside = (0..shape[fixed]).contains(&origin[fixed]) && a1 > a0 && z1 > z0;
        if inside {
            let mut region = Region { start: [0; 3], end: [0; 3] };
            region.start[across] = a0 as usize;
            region.end[across] = a1 as usize;
            region.start[fixed] = origin[fixed] as usize;
            region.end[fixed] = origin[fixed] as usize + 1;
            region.start[2] = z0 as usize;
            region.end[2] = z1 as usize;
            let read = match self.read_spectral(&region)? {
                Ok(read) => read,
                Err(error) => return Some(Err(error)),
            };
            for z in z0..z1 {
                let j = (z - origin[2]) as usize;
                for a in a0..a1 {
                    let i = (a - origin[across]) as usize;
                    let (zi, ai) = ((z - z0) as usize, (a - a0) as usize);
                    values[j * plane.width + i] =
                        if along_x { read[(zi, 0, ai)] } else { read[(zi, ai, 0)] };
                }
            }
        } else if self.read_spectral(&Region { start: [0; 3], end: [1, 1, 1] }).is_none() {
            return None;
        }
        let finite = values.iter().filter(|v| v.is_finite()).count();
        Some(Ok(SampledPlane { values, finite, bricks: 0, read_from: "swizzled" }))
    }
}

/// A sky region whose spectrum is asked for: a voxel column, or the spaxels whose centres lie
/// inside a box, an ellipse or a polygon.
#[derive(Clone, Debug, PartialEq)]
pub enum SkyRegion {
    /// The column at spaxel `(x, y)`.
    Column {
        /// x.
        x: usize,
        /// y.
        y: usize,
    },
    /// The spaxels `x0 ≤ x < x1`, `y0 ≤ y < y1` (half-open, as a crop).
    Box {
        /// `[x0, x1, y0, y1]`.
        bounds: [usize; 4],
    },
    /// The spaxels inside the ellipse centred at `(cx, cy)` with semi-axes `a` (along the
    /// direction `angle_deg` from +x towards +y) and `b`.
    Ellipse {
        /// `[cx, cy, a, b, angle_deg]`.
        parameters: [f64; 5],
    },
    /// The spaxels inside the polygon by the even–odd rule (a self-intersecting polygon's
    /// overlaps alternate in and out).
    Polygon {
        /// Its vertices `[x, y]`, at least three.
        vertices: Vec<[f64; 2]>,
    },
}

impl SkyRegion {
    /// The spaxels of the region within a cube of `nx × ny` spaxels: their bounding box
    /// `[x0, x1, y0, y1]` (half-open) and, row by row over it, whether each is inside.
    pub fn spaxels(&self, nx: usize, ny: usize) -> ([usize; 4], Vec<bool>) {
        let clip = |lo: f64, hi: f64, n: usize| -> (usize, usize) {
            let lo = lo.floor().max(0.0).min(n as f64) as usize;
            let hi = (hi.ceil() + 1.0).max(0.0).min(n as f64) as usize;
            (lo, hi.max(lo))
        };
        let (x0, x1, y0, y1) = match self {
            SkyRegion::Column { x, y } => {
                let (x, y) = ((*x).min(nx), (*y).min(ny));
                (x, (x + 1).min(nx), y, (y + 1).min(ny))
            }
            SkyRegion::Box { bounds: [x0, x1, y0, y1] } => {
                ((*x0).min(nx), (*x1).min(nx), (*y0).min(ny), (*y1).min(ny))
            }
            SkyRegion::Ellipse { parameters: [cx, cy, a, b, _] } => {
                let r = a.abs().max(b.abs());
                let (x0, x1) = clip(cx - r, cx + r, nx);
                let (y0, y1) = clip(cy - r, cy + r, ny);
                (x0, x1, y0, y1)
            }
            SkyRegion::Polygon { vertices } => {
                let xs = vertices.iter().map(|p| p[0]);
                let ys = vertices.iter().map(|p| p[1]);
                let (x0, x1) = clip(
                    xs.clone().fold(f64::INFINITY, f64::min),
                    xs.fold(f64::NEG_INFINITY, f64::max),
                    nx,
                );
                let (y0, y1) = clip(
                    ys.clone().fold(f64::INFINITY, f64::min),
                    ys.fold(f64::NEG_INFINITY, f64::max),
                    ny,
                );
                (x0, x1, y0, y1)
            }
        };
        let (x1, y1) = (x1.max(x0), y1.max(y0));
        let mut inside = Vec::with_capacity((x1 - x0) * (y1 - y0));
        for y in y0..y1 {
            for x in x0..x1 {
                inside.push(self.contains(x as f64, y as f64));
            }
        }
        ([x0, x1, y0, y1], inside)
    }

    /// Whether the spaxel centred at `(x, y)` is inside.
    pub fn contains(&self, x: f64, y: f64) -> bool {
        match self {
            SkyRegion::Column { x: cx, y: cy } => x == *cx as f64 && y == *cy as f64,
            SkyRegion::Box { bounds: [x0, x1, y0, y1] } => {
                x >= *x0 as f64 && x < *x1 as f64 && y >= *y0 as f64 && y < *y1 as f64
            }
            SkyRegion::Ellipse { parameters: [cx, cy, a, b, angle] } => {
                let (sin, cos) = angle.to_radians().sin_cos();
                let (dx, dy) = (x - cx, y - cy);
                let along = (dx * cos + dy * sin) / a;
                let across = (-dx * sin + dy * cos) / b;
                along * along + across * across <= 1.0
            }
            SkyRegion::Polygon { vertices } => {
                let mut inside = false;
                let n = vertices.len();
                for k in 0..n {
                    let ([xa, ya], [xb, yb]) = (vertices[k], vertices[(k + n - 1) % n]);
                    if (ya > y) != (yb > y) && x < (xb - xa) * (y - ya) / (yb - ya) + xa {
                        inside = !inside;
                    }
                }
                inside
            }
        }
    }
}

/// True when two edges of the closed polygon that share no vertex cross.
pub fn self_intersecting(vertices: &[[f64; 2]]) -> bool {
    let n = vertices.len();
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let crosses = |p1: [f64; 2], p2: [f64; 2], q1: [f64; 2], q2: [f64; 2]| {
        let (d1, d2) = (cross(q1, q2, p1), cross(q1, q2, p2));
        let (d3, d4) = (cross(p1, p2, q1), cross(p1, p2, q2));
        (d1 > 0.0) != (d2 > 0.0) && (d3 > 0.0) != (d4 > 0.0) && d1 != 0.0 && d2 != 0.0
    };
    for i in 0..n {
        for j in i + 1..n {
            let adjacent = j == i + 1 || (i == 0 && j == n - 1);
            if !adjacent
                && crosses(vertices[i], vertices[(i + 1) % n], vertices[j], vertices[(j + 1) % n])
            {
                return true;
            }
        }
    }
    false
}

/// What a spectrum's channels are computed as, over a region's finite voxels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Statistic {
    /// Their mean.
    Mean,
    /// Their sum.
    Sum,
    /// Their maximum.
    Max,
}

/// A region's spectrum.
#[derive(Clone, Debug, PartialEq)]
pub struct Spectrum {
    /// One value per channel asked for; `None` where the channel has no finite voxel inside.
    pub values: Vec<Option<f64>>,
    /// Spaxels inside the region.
    pub spaxels: usize,
    /// Where the voxels came from: `"swizzled"` (IDIA's z-fastest copy) or `"cube"`.
    pub read_from: &'static str,
}

/// Rows of a slice sampled at a time (fewer where their bricks would pass the next limit).
const SLICE_BAND_ROWS: usize = 64;

/// The most bricks a slice holds at once (a brick is 1 MiB of float32 at most): 256 MiB.
const SLICE_BAND_BRICKS: usize = 256;

/// Voxels read per slab of channels: bounds a big region's memory.
const SPECTRUM_SLAB_VOXELS: usize = 1 << 24;

impl Cube {
    /// The spectrum of `region` over channels `channels` (half-open), `statistic` over the
    /// finite voxels of each channel whose spaxel centres are inside. A column's values are the
    /// data's, exactly. Reads the region's bounding box, slab by slab of channels, from IDIA's
    /// `SwizzledData` where the file has it (one contiguous run per spaxel), else through the
    /// cube's reads (the brick cache's bricks when it holds them all).
    pub fn spectrum(
        &self,
        region: &SkyRegion,
        statistic: Statistic,
        channels: std::ops::Range<usize>,
        cache: &BrickCache,
    ) -> Result<Spectrum> {
        let shape = self.shape();
        let ([x0, x1, y0, y1], inside) = region.spaxels(shape.x, shape.y);
        let spaxels = inside.iter().filter(|&&i| i).count();
        let (z0, z1) = (channels.start.min(shape.z), channels.end.min(shape.z));
        let area = ((x1 - x0) * (y1 - y0)).max(1);
        let slab = (SPECTRUM_SLAB_VOXELS / area).max(1);
        let mut values = Vec::with_capacity(z1.saturating_sub(z0));
        let mut read_from = "cube";
        let mut z = z0;
        while z < z1 && spaxels > 0 {
            let end = (z + slab).min(z1);
            let box_ = Region { start: [x0, y0, z], end: [x1, y1, end] };
            let voxels: Array3<f32> = match self.read_spectral(&box_) {
                Some(read) => {
                    read_from = "swizzled";
                    read?
                }
                None => self.read_region_cached(Level::FULL, &box_, cache)?,
            };
            for plane in voxels.outer_iter() {
                let (mut sum, mut count, mut max) = (0f64, 0usize, f64::NEG_INFINITY);
                for (value, &is_inside) in plane.iter().zip(&inside) {
                    if is_inside && value.is_finite() {
                        let value = *value as f64;
                        sum += value;
                        count += 1;
                        max = max.max(value);
                    }
                }
                values.push((count > 0).then(|| match statistic {
                    Statistic::Mean => sum / count as f64,
                    Statistic::Sum => sum,
                    Statistic::Max => max,
                }));
            }
            z = end;
        }
        if spaxels == 0 {
            values = vec![None; z1.saturating_sub(z0)];
        }
        Ok(Spectrum { values, spaxels, read_from })
    }
}
