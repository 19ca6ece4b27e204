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
//! Isosurfaces are always traced (a surface's sliver is opaque). `CVOL_CPU_FILL=off` traces
//! every pixel, to measure this and to compare.
//!
//! The rule is the frame's, not the tile's: a tile reads the grid points one step past its
//! edges too, and the frame's points are kept in one store that its tiles share, so each is
//! traced once and frames do not depend on the tiling. A progressive request's preview (the
//! frame's pixels of even column and row, [`Pixels::Preview`]) is the grid of spacing 2, drawn
//! by the same rule one level up; the frame finishing it ([`Pixels::Rest`]) reads that grid
//! from it, so preview and rest are the frame drawn whole.

use std::ops::Range;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use glam::DVec3;

use crate::frame::Frame;
use crate::geometry::world_bounds;
use crate::request::{Pixels, RenderMode, Scene};

use super::march::{Pixel, RayCaster};
use super::schedule::Piece;

/// The coarsest grid is at most `2^MAX_LEVELS` pixels.
const MAX_LEVELS: u32 = 3;

/// How a frame is filled: how many grids above its pixels, and where its grid points are.
pub(super) struct Plan {
    /// Grids above the frame's pixels (the coarsest `2^levels` pixels apart).
    levels: u32,
    /// A frame pixel is the scene's pixel `stride` times its column and row (2 in a preview).
    stride: u32,
    width: u32,
    height: u32,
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
/// asked to trace every pixel (`Scene::trace_all`), tiles of even edge, and a pixel (of the frame drawn: a preview's is two of the scene's) at most
/// half the smallest side of a voxel of the level (`factors`) at the far side of the box.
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
    Some(Plan { levels, stride, width, height, points })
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

    fn known(&self, x: u32, y: u32) -> Pixel {
        self.point(x, y).expect("a coarser grid's points are drawn first")
    }

    fn set(&self, x: u32, y: u32, pixel: Pixel) {
        if let Points::Shared(points) = &self.points {
            // Two tiles drawing a point at once store the same pixel.
            points[self.index(x, y)].store(pack(pixel), Ordering::Relaxed);
        }
    }

    /// True when the cell of edge `h` from `(x, y)` lies in the frame and its corners are equal.
    fn uniform(&self, x: i64, y: i64, h: u32) -> bool {
        let h = i64::from(h);
        if x < 0 || y < 0 || x + h >= i64::from(self.width) || y + h >= i64::from(self.height) {
            return false;
        }
        let (x, y, h) = (x as u32, y as u32, h as u32);
        let first = self.known(x, y);
        let same = |p: Pixel| p.0 == first.0 && p.1.to_bits() == first.1.to_bits();
        same(self.known(x + h, y)) && same(self.known(x, y + h)) && same(self.known(x + h, y + h))
    }

    /// The pixel that point `(x, y)` of the grid of spacing `h / 2` takes from the grid of
    /// spacing `h`, or `None` when it is traced.
    fn filled(&self, x: u32, y: u32, h: u32) -> Option<Pixel> {
        self.filled_by(x, y, h, |cx, cy| self.uniform(cx, cy, h))
    }

    /// [`Plan::filled`] with `uniform(x, y)` saying whether the cell from `(x, y)` is uniform.
    fn filled_by(
        &self,
        x: u32,
        y: u32,
        h: u32,
        uniform: impl Fn(i64, i64) -> bool,
    ) -> Option<Pixel> {
        let g = i64::from(h / 2);
        let (x, y) = (i64::from(x), i64::from(y));
        // Every corner of a uniform cell is its pixel: take the one above and to the left.
        let (filled, corner) = match (x % i64::from(h) != 0, y % i64::from(h) != 0) {
            (true, true) => (uniform(x - g, y - g), (x - g, y - g)),
            (true, false) => (uniform(x - g, y - 2 * g) && uniform(x - g, y), (x - g, y)),
            (false, true) => (uniform(x - 2 * g, y - g) && uniform(x, y - g), (x, y - g)),
            (false, false) => unreachable!("a point of the coarser grid"),
        };
        filled.then(|| self.known(corner.0 as u32, corner.1 as u32))
    }

    /// The grid's points of spacing `g` (at least 2) that a tile of `columns × rows` reads, where
    /// the frame has them: one grid step before the tile to one past its end (`g` = 2: to the
    /// first point past it, all the finer decisions need).
    fn span(&self, range: &Range<u32>, g: u32, size: u32) -> impl Iterator<Item = u32> {
        let first = range.start.saturating_sub(g);
        let last = if g == 2 { range.end } else { range.end + g }.min(size - 1);
        (first..=last).step_by(g as usize)
    }

    /// Draws the grid points of spacing `g` around a tile: traced at the coarsest spacing,
    /// filled from the grid above or traced below it.
    fn draw_grid(&self, caster: &RayCaster, columns: &Range<u32>, rows: &Range<u32>, g: u32) {
        let coarsest = g == 1 << self.levels;
        let mut traced = Vec::new();
        let mut hint = None;
        for y in self.span(rows, g, self.height) {
            traced.clear();
            for x in self.span(columns, g, self.width) {
                let coarser = x % (2 * g) == 0 && y % (2 * g) == 0;
                if (coarser && !coarsest) || self.point(x, y).is_some() {
                    continue;
                }
                match (!coarsest).then(|| self.filled(x, y, 2 * g)).flatten() {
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
        let width = columns.len();
        let mut piece = Piece {
            rgba: Vec::with_capacity(width * rows.len() * 4),
            depth: Vec::with_capacity(if caster.scene().depth { width * rows.len() } else { 0 }),
        };
        // A cell of the finest grid decides up to five pixels: each is looked at once. The
        // cells from one step before the tile to the last its pixels border.
        let cells_from = |range: &Range<u32>| {
            let first = i64::from(range.start) - 2;
            (first, ((i64::from((range.end - 1) & !1) - first) / 2 + 1) as usize)
        };
        let ((left, across), (top, down)) = (cells_from(&columns), cells_from(&rows));
        let uniform: Vec<bool> = (0..across * down)
            .map(|cell| {
                let (i, j) = ((cell % across) as i64, (cell / across) as i64);
                self.uniform(left + 2 * i, top + 2 * j, 2)
            })
            .collect();
        let uniform_at =
            |x: i64, y: i64| uniform[((y - top) / 2) as usize * across + ((x - left) / 2) as usize];
        let mut pixels = vec![([0u8; 4], f32::INFINITY); width];
        let mut traced = Vec::with_capacity(width);
        let mut hint = None;
        for y in rows {
            traced.clear();
            for (index, x) in columns.clone().enumerate() {
                let pixel = if x % 2 == 0 && y % 2 == 0 {
                    Some(self.known(x, y))
                } else {
                    self.filled_by(x, y, 2, uniform_at)
                };
                match pixel {
                    Some(pixel) => pixels[index] = pixel,
                    None => traced.push((index, x * self.stride)),
                }
            }
            caster.trace(y * self.stride, &traced, &mut hint, |index, pixel| pixels[index] = pixel);
            caster.append(&pixels, &mut piece.rgba, &mut piece.depth);
        }
        piece
    }
}
