//! Uniform stretches of a frame filled instead of traced. Where the view magnifies the volume
//! (two pixels to a voxel or more, everywhere in the box), the frame is drawn coarse to fine: a
//! grid point of spacing `g` (a pixel whose column and row are multiples of `g` but not both
//! of `2g`) amid equal points of the grid of spacing `2g` — the same bytes, the same depth —
//! takes their pixel instead of a ray: a cell's centre when the cell's four corners are equal,
//! a point on a cell's edge when both cells it borders are. Each halving of the spacing needs
//! twice the magnification (the coarsest grid is 2, 4 or 8 pixels at 2, 4 or 8 pixels a
//! voxel). That is much of a real cube's frame (blank or masked sky, emission below the
//! threshold, the map's saturated end) and where a ray costs most for what it shows: a ray
//! through nothing visible still crosses the whole cube.
//!
//! Not exact: a feature that shows between equal grid points is lost. At `g` pixels a voxel a
//! trilinear feature is at least `2g` pixels across wherever it is well above the transfer
//! function's start, so what can hide is what barely shows (where the opacity ramp starts at
//! zero); counted at 1024² on the bench's cubes, 350 to 3000 pixels of a million differ from
//! the traced frame (15 000 at a 2σ threshold in white noise), by up to 4–20 levels of 255, and
//! PSNR to the f64 reference is the traced frame's to within 0.4 dB (docs/benchmarks.md).
//! The magnification is the margin that keeps point sources: a single bright voxel spans twice
//! the gap between the coarsest grid's points. At half of it (which would fill a 512³ cube at
//! 1024² too) the bench's cubes kept their PSNR, but 2–44 % of single-voxel sources in sky or
//! quiet noise fell between grid points and were lost (docs/benchmarks.md).
//! Isosurfaces are always traced (a surface's sliver is opaque). A request's `trace_all` (a
//! figure's) traces every pixel; so does `CVOL_CPU_FILL=off`, to measure this and to compare.
//!
//! At one sample per voxel or fewer, where a voxel is four pixels across or more, the finest
//! grid's cells (two pixels across, so at most half a voxel) need not have equal corners:
//! corners of one depth within [`TOLERANCE`] levels of 255 of each other in every channel
//! ([`MIP_TOLERANCE`] in MIP) take their mean, rounded, for the points between them. Emission
//! seen that closely is smooth at a cell's scale, and what the corners differ by there is
//! mostly the jitter of one sample per voxel, which the mean halves; measured at 1024² on the
//! real cubes and a 128³ noise cube, this keeps their PSNR to the f64 reference (0.2 dB less to
//! 0.7 dB more) for 0.43–0.89× the time. Coarser cells, finest cells at two to four pixels a
//! voxel and finer steps keep the exact rule: there a peak one voxel across fits between nearly
//! equal corners, or the traced frame is more accurate than the mean's rounding, and
//! interpolating cost compact sources and 2σ noise 0.6–3.3 dB (docs/benchmarks.md).
//! `CVOL_CPU_FILL_TOLERANCE=N` sets the tolerance at any step (0: the exact rule everywhere),
//! to measure it and to compare.
//!
//! The rule is the frame's, not the tile's: a tile reads the grid points one step past its
//! edges too (copied once into a table of its own, `Cells`, before it decides a pixel), and the
//! frame's points are kept in one store that its tiles share, so each is traced once and
//! frames do not depend on the tiling. A progressive request's preview (the frame's pixels of
//! even column and row, [`Pixels::Preview`]) is the grid of spacing 2, drawn by the same rule
//! one level up; the frame finishing it ([`Pixels::Rest`]) reads that grid from it, so preview
//! and rest are the frame drawn whole.

use std::ops::{Range, RangeInclusive};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use glam::DVec3;

use crate::frame::Frame;
use crate::geometry::world_bounds;
use crate::request::{Pixels, RenderMode, Scene};

use super::march::{Pixel, RayCaster, Rows};
use super::schedule::Piece;

/// The coarsest grid is at most `2^MAX_LEVELS` pixels.
const MAX_LEVELS: u32 = 3;

/// How far (levels of 255, per colour channel) the corners of a composite frame's cell of the
/// finest grid may differ for the points between them to be interpolated at one sample per
/// voxel, where [`TOLERANT_MAGNIFICATION`] allows it: at 8 the real cubes kept their PSNR, at
/// 12 WEIN069's 3σ frame lost 0.4 dB and at 16 0.6 dB. A finer step takes none: at step 0.5 a
/// tolerance of 4 cost WEIN069's 2σ frame 2.7 dB (65.5 → 62.8: its traced frame is within a
/// seventh of a level).
const TOLERANCE: u8 = 8;

/// The same for MIP, whose frame at one sample per voxel is further from the reference (each
/// ray's maximum falls short of the peak between its samples by what its jitter leaves): at 16
/// the real cubes and a 128³ noise cube gained 0.4–0.7 dB over the exact rule (0.2–0.4 over
/// 8).
const MIP_TOLERANCE: u8 = 16;

/// Pixels a voxel (at the far side of the box) from which the finest cells take the tolerance.
const TOLERANT_MAGNIFICATION: f64 = 4.0;

/// How a frame is filled: how many grids above its pixels, and where its grid points are.
pub(super) struct Plan {
    /// Grids above the frame's pixels (the coarsest `2^levels` pixels apart).
    levels: u32,
    /// A frame pixel is the scene's pixel `stride` times its column and row (2 in a preview).
    stride: u32,
    width: u32,
    height: u32,
    /// How far (levels of 255, per colour channel) the corners of a cell of the scene's finest
    /// grid may differ for the points inside it to be interpolated from them instead of
    /// traced (0: they must be equal).
    tolerance: u8,
    points: Points,
}

/// The frame's pixels of even column and row.
enum Points {
    /// Traced or filled by whichever tile first needs them.
    Shared(Vec<AtomicU64>),
    /// The preview's pixels (every one known).
    Preview(Arc<Frame>),
}

/// What an unknown shared point holds: a drawn pixel's alpha is 255, so its packing is never 0.
const UNKNOWN: u64 = 0;

fn pack((rgba, depth): Pixel) -> u64 {
    u64::from(u32::from_le_bytes(rgba)) | (u64::from(depth.to_bits()) << 32)
}

fn unpack(packed: u64) -> Pixel {
    ((packed as u32).to_le_bytes(), f32::from_bits((packed >> 32) as u32))
}

/// How `scene`'s frame is filled, or `None` when every pixel is traced: composite or MIP not
/// asked to trace every pixel (`Scene::trace_all`), tiles of even edge, and a pixel (of the
/// frame drawn: a preview's is two of the scene's) at most half the smallest side of a voxel
/// of the level (`factors`) at the far side of the box.
pub(super) fn plan(scene: &Scene, factors: [u32; 3], tile_edge: u32) -> Option<Plan> {
    let asked = std::env::var("CVOL_CPU_FILL").map_or(true, |value| value != "off");
    if !asked || scene.trace_all || !matches!(scene.mode, RenderMode::Composite | RenderMode::Mip) {
        return None;
    }
    let voxel = (scene.spacing * DVec3::from_array(factors.map(f64::from))).min_element();
    let (low, high) = world_bounds(scene);
    let farthest = (0..8)
        .map(|corner| {
            let pick = |axis: usize| if corner >> axis & 1 == 0 { low[axis] } else { high[axis] };
            scene.camera.depth_of(DVec3::new(pick(0), pick(1), pick(2)))
        })
        .fold(f64::NEG_INFINITY, f64::max);
    let pixel = scene.camera.pixel_size_at(farthest, scene.height);
    // The scene's levels, as many as the tiles' edge allows (a tile starts on the coarsest
    // grid); the preview is its frame's first grid, one level fewer.
    let scene_levels = (1..=MAX_LEVELS)
        .take_while(|&k| f64::from(1u32 << k) * pixel <= voxel)
        .last()?
        .min(tile_edge.trailing_zeros());
    let (width, height) = scene.pixels.frame_size(scene.width, scene.height);
    let (levels, stride, points) = match &scene.pixels {
        Pixels::All => (scene_levels, 1, None),
        Pixels::Preview => (scene_levels - 1, 2, None),
        Pixels::Rest(preview) => (1, 1, Some(Points::Preview(Arc::clone(preview)))),
    };
    if levels == 0 {
        return None;
    }
    let points = points.unwrap_or_else(|| {
        let count = width.div_ceil(2) as usize * height.div_ceil(2) as usize;
        Points::Shared((0..count).map(|_| AtomicU64::new(UNKNOWN)).collect())
    });
    // Below one sample per voxel the traced frame's error (its jitter's) is a fraction of a
    // level, less than the mean's own rounding adds: the exact rule unless asked otherwise.
    let asked_tolerance =
        std::env::var("CVOL_CPU_FILL_TOLERANCE").ok().and_then(|value| value.parse().ok());
    let tolerance = match asked_tolerance {
        _ if TOLERANT_MAGNIFICATION * pixel > voxel => 0,
        Some(asked) => asked,
        None if scene.step >= 1.0 && scene.mode == RenderMode::Mip => MIP_TOLERANCE,
        None if scene.step >= 1.0 => TOLERANCE,
        None => 0,
    };
    Some(Plan { levels, stride, width, height, tolerance, points })
}

impl Plan {
    fn index(&self, x: u32, y: u32) -> usize {
        (y / 2) as usize * self.width.div_ceil(2) as usize + (x / 2) as usize
    }

    /// Grid point `(x, y)` (both even), when it is known.
    fn point(&self, x: u32, y: u32) -> Option<Pixel> {
        match &self.points {
            Points::Preview(preview) => Some(preview.pixel(x / 2, y / 2)),
            Points::Shared(points) => {
                let packed = points[self.index(x, y)].load(Ordering::Relaxed);
                (packed != UNKNOWN).then(|| unpack(packed))
            }
        }
    }

    fn set(&self, x: u32, y: u32, pixel: Pixel) {
        if let Points::Shared(points) = &self.points {
            // Two tiles drawing a point at once store the same pixel.
            points[self.index(x, y)].store(pack(pixel), Ordering::Relaxed);
        }
    }

    /// The grid's points of spacing `g` (at least 2) that a tile of `columns × rows` reads, where
    /// the frame has them: one grid step before the tile to one past its end (`g` = 2: to the
    /// first point past it, all the finer decisions need).
    fn span(&self, range: &Range<u32>, g: u32, size: u32) -> RangeInclusive<u32> {
        let first = range.start.saturating_sub(g);
        let last = if g == 2 { range.end } else { range.end + g }.min(size - 1);
        first..=last
    }

    /// Draws the grid points of spacing `g` around a tile: traced at the coarsest spacing,
    /// filled from the grid above or traced below it.
    fn draw_grid(&self, caster: &RayCaster, columns: &Range<u32>, rows: &Range<u32>, g: u32) {
        let coarsest = g == 1 << self.levels;
        let (xs, ys) = (self.span(columns, g, self.width), self.span(rows, g, self.height));
        let above = (!coarsest).then(|| Cells::around(self, &xs, &ys, 2 * g));
        let mut traced = Vec::new();
        let mut hint = None;
        for y in ys.clone().step_by(g as usize) {
            traced.clear();
            for x in xs.clone().step_by(g as usize) {
                let coarser = x % (2 * g) == 0 && y % (2 * g) == 0;
                if (coarser && !coarsest) || self.point(x, y).is_some() {
                    continue;
                }
                let filled = above.as_ref().and_then(|above| above.filled(x, y));
                match filled {
                    Some(pixel) => self.set(x, y, pixel),
                    None => traced.push((x as usize, x * self.stride)),
                }
            }
            caster.trace(y * self.stride, &traced, &mut hint, |x, pixel| {
                self.set(x as u32, y, pixel)
            });
        }
    }

    /// The frame's pixels `columns × rows` (starting on the coarsest grid), traced or filled.
    pub(super) fn tile(&self, caster: &RayCaster, columns: Range<u32>, rows: Range<u32>) -> Piece {
        if matches!(self.points, Points::Shared(_)) {
            for level in (1..=self.levels).rev() {
                self.draw_grid(caster, &columns, &rows, 1 << level);
            }
        }
        // A cell of the grid of spacing 2 decides up to five pixels: each is looked at once.
        let above = Cells::around(
            self,
            &(columns.start..=columns.end - 1),
            &(rows.start..=rows.end - 1),
            2,
        );
        let Cells { left, top, across, points, uniform, .. } = &above;
        let mut drawn = Rows::new(caster, columns.len(), rows.len());
        for y in rows {
            // The cells from a point of even column on this row or the row above: a pixel of
            // even column is their corner or on their left edge, one of odd column on their top
            // edge or at their centre (`Cells::filled`'s rule at spacing 2, written out for the
            // tile's every pixel).
            let row = ((i64::from(y) - top) >> 1) as usize * across;
            let odd_row = y % 2 == 1;
            drawn.row(caster, y, self.stride, columns.clone(), |_, x| {
                let cell = row + ((i64::from(x) - left) >> 1) as usize;
                match (x % 2 == 1, odd_row) {
                    (false, false) => Some(unpack(points[cell])),
                    (true, true) => uniform[cell].then(|| above.centre(cell)),
                    (true, false) => {
                        (uniform[cell] && uniform[cell - across]).then(|| above.along_x(cell))
                    }
                    (false, true) => {
                        (uniform[cell] && uniform[cell - 1]).then(|| above.along_y(cell))
                    }
                }
            });
        }
        drawn.piece
    }
}

/// The points of the grid of spacing `h` around a tile, copied out of the frame's store once,
/// and whether each of their cells is uniform (its corners in the frame and equal, or within
/// the plan's tolerance): what the tile's points of the grid below are decided by.
struct Cells {
    /// The first point's coordinates (multiples of `h`, perhaps before the frame's first).
    left: i64,
    top: i64,
    /// The spacing, a power of two, as its logarithm.
    shift: u32,
    across: usize,
    /// Packed points ([`UNKNOWN`] outside the frame), `across` to a row.
    points: Vec<u64>,
    /// Per cell (from the point at the same index): uniform — its corners equal, or within
    /// `tolerance` of each other.
    uniform: Vec<bool>,
    tolerance: u8,
}

impl Cells {
    /// The grid of spacing `h` under the points `xs × ys` of the grid below (their cells and
    /// the cells they border).
    fn around(plan: &Plan, xs: &RangeInclusive<u32>, ys: &RangeInclusive<u32>, h: u32) -> Cells {
        let h64 = i64::from(h);
        // From the cell the first point lies in (or, on this grid's line, the one before it
        // that it borders) to the one the last point borders.
        let first = |start: u32| (i64::from(start) - 1).div_euclid(h64) * h64;
        let (left, top) = (first(*xs.start()), first(*ys.start()));
        let count = |start: i64, end: u32| ((i64::from(end) - start).div_euclid(h64) + 2) as usize;
        let (across, down) = (count(left, *xs.end()), count(top, *ys.end()));
        let mut points = Vec::with_capacity(across * down);
        for j in 0..down as i64 {
            for i in 0..across as i64 {
                let (x, y) = (left + i * h64, top + j * h64);
                let inside =
                    x >= 0 && y >= 0 && x < i64::from(plan.width) && y < i64::from(plan.height);
                let point = if inside { plan.point(x as u32, y as u32) } else { None };
                debug_assert!(
                    !inside || point.is_some(),
                    "a coarser grid's points are drawn first"
                );
                points.push(point.map_or(UNKNOWN, pack));
            }
        }
        // Only the scene's finest cells, two of its pixels across, take the tolerance (a
        // preview's grid is the scene's of spacing 4 and up: exact, as in the whole frame).
        let tolerance = if h * plan.stride == 2 { plan.tolerance } else { 0 };
        // A cell of the last column or row has no far corner here, and is never asked about.
        let mut uniform = vec![false; across * down];
        for j in 0..down - 1 {
            let (row, below) =
                (&points[j * across..][..across], &points[(j + 1) * across..][..across]);
            let out = &mut uniform[j * across..][..across];
            for i in 0..across - 1 {
                out[i] = close(&[row[i], row[i + 1], below[i], below[i + 1]], tolerance);
            }
        }
        Cells { left, top, shift: h.trailing_zeros(), across, points, uniform, tolerance }
    }

    #[inline]
    fn index(&self, x: i64, y: i64) -> usize {
        ((y - self.top) >> self.shift) as usize * self.across
            + ((x - self.left) >> self.shift) as usize
    }

    /// The pixel that point `(x, y)` of the grid below takes from this one — the mean of the
    /// corners of the uniform cell it lies in, or of the ends of the edge it lies on between
    /// two uniform cells (their common pixel under the exact rule) — or `None` when it is
    /// traced.
    fn filled(&self, x: u32, y: u32) -> Option<Pixel> {
        let h = 1u32 << self.shift;
        let uniform =
            |x: i64, y: i64| x >= self.left && y >= self.top && self.uniform[self.index(x, y)];
        let off_line = |v: u32| v & (h - 1) != 0;
        let g = i64::from(h / 2);
        let (across, down) = (off_line(x), off_line(y));
        let (x, y) = (i64::from(x), i64::from(y));
        match (across, down) {
            (true, true) => uniform(x - g, y - g).then(|| self.centre(self.index(x - g, y - g))),
            (true, false) => (uniform(x - g, y - 2 * g) && uniform(x - g, y))
                .then(|| self.along_x(self.index(x - g, y))),
            (false, true) => (uniform(x - 2 * g, y - g) && uniform(x, y - g))
                .then(|| self.along_y(self.index(x, y - g))),
            (false, false) => unreachable!("a point of the coarser grid"),
        }
    }

    /// The mean of the corners of the cell from point `i`: what its centre takes.
    #[inline(always)]
    fn centre(&self, i: usize) -> Pixel {
        let (p, across) = (&self.points, self.across);
        blend(&[p[i], p[i + 1], p[i + across], p[i + across + 1]], self.tolerance)
    }

    /// The mean of point `i` and the next along x: what the point between them takes.
    #[inline(always)]
    fn along_x(&self, i: usize) -> Pixel {
        blend(&[self.points[i], self.points[i + 1]], self.tolerance)
    }

    /// The mean of point `i` and the next along y.
    #[inline(always)]
    fn along_y(&self, i: usize) -> Pixel {
        blend(&[self.points[i], self.points[i + self.across]], self.tolerance)
    }
}

/// True when the packed `corners` are all known, of one depth, and within `tolerance` of each
/// other in every channel (equal at 0).
#[inline]
fn close(corners: &[u64; 4], tolerance: u8) -> bool {
    let first = corners[0];
    if tolerance == 0 {
        return first != UNKNOWN && corners.iter().all(|&c| c == first);
    }
    if first == UNKNOWN || corners.iter().any(|&c| c == UNKNOWN || c >> 32 != first >> 32) {
        return false;
    }
    (0..3).all(|channel| {
        let bytes = corners.map(|c| (c >> (8 * channel)) as u8);
        let (low, high) = bytes.iter().fold((u8::MAX, 0), |(l, h), &b| (l.min(b), h.max(b)));
        high - low <= tolerance
    })
}

/// The mean of the packed `points` (two or four, of one depth), rounded per channel: the first
/// where they are equal (no tolerance).
#[inline]
fn blend(points: &[u64], tolerance: u8) -> Pixel {
    let (rgba, depth) = unpack(points[0]);
    if tolerance == 0 {
        return (rgba, depth);
    }
    let n = points.len() as u32;
    let mut mean = rgba;
    for (channel, out) in mean.iter_mut().enumerate() {
        let sum: u32 = points.iter().map(|&p| u32::from((p >> (8 * channel)) as u8)).sum();
        *out = ((sum + n / 2) / n) as u8;
    }
    (mean, depth)
}
