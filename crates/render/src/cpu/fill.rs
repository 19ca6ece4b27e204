//! Uniform stretches of a frame filled instead of traced. Where the view magnifies the volume
//! (two pixels to a voxel or more, everywhere in the box), a tile traces its pixels of even
//! column and row first; a pixel between them whose surrounding grid points are all the same
//! pixel — the same bytes, the same depth — takes that pixel instead of a ray: a centre pixel
//! when the four corners of its grid cell are, an edge pixel when both cells it borders are.
//! That is most of a real cube's frame (blank or masked sky, emission below the threshold,
//! the map's saturated end) and where a ray costs most for what it shows: a ray through
//! nothing visible still crosses the whole cube.
//!
//! Not exact: a feature that shows between nine equal grid points is lost. At two pixels a
//! voxel a trilinear feature is at least four pixels across wherever it is well above the
//! transfer function's start, so what can hide is what barely shows (where the opacity ramp
//! starts at zero); counted on the real cubes, fewer than one pixel in 2000 differs from the
//! traced frame (docs/benchmarks.md). Isosurfaces are always traced (a surface's sliver is
//! opaque). `CVOL_CPU_FILL=off` traces every pixel, to measure this and to compare.
//!
//! The rule is the frame's, not the tile's: a tile traces the grid points one step past its
//! edges too, so frames do not depend on the tiling, and a frame finishing a preview
//! ([`Pixels::Rest`]) reads the grid from it and fills the same pixels as the frame drawn whole.

use std::ops::Range;

use glam::DVec3;

use crate::geometry::world_bounds;
use crate::request::{Pixels, RenderMode, Scene};

use super::march::{Pixel, RayCaster};
use super::schedule::Piece;

/// True when `scene`'s frame is drawn by [`tile`]: composite or MIP, every pixel or the rest of
/// a preview, tiles of even edge, and a pixel at most half the smallest side of a voxel of the
/// level (`factors`) at the far side of the box.
pub(super) fn applies(scene: &Scene, factors: [u32; 3], tile_edge: u32) -> bool {
    let asked = std::env::var("CVOL_CPU_FILL").map_or(true, |value| value != "off");
    if !asked
        || !matches!(scene.mode, RenderMode::Composite | RenderMode::Mip)
        || matches!(scene.pixels, Pixels::Preview)
        || tile_edge % 2 == 1
    {
        return false;
    }
    let voxel = (scene.spacing * DVec3::from_array(factors.map(f64::from))).min_element();
    let (low, high) = world_bounds(scene);
    let farthest = (0..8)
        .map(|corner| {
            let pick = |axis: usize| if corner >> axis & 1 == 0 { low[axis] } else { high[axis] };
            scene.camera.depth_of(DVec3::new(pick(0), pick(1), pick(2)))
        })
        .fold(f64::NEG_INFINITY, f64::max);
    2.0 * scene.camera.pixel_size_at(farthest, scene.height) <= voxel
}

/// The pixels `columns × rows` of the frame (both starting even), traced or filled.
pub(super) fn tile(caster: &RayCaster, columns: Range<u32>, rows: Range<u32>) -> Piece {
    let scene = caster.scene();
    let grid = Grid::around(&columns, &rows, scene.width, scene.height);
    let mut hint = None;
    let mut points = vec![([0u8; 4], f32::INFINITY); grid.columns * grid.rows];
    match &scene.pixels {
        Pixels::Rest(preview) => {
            for (index, point) in points.iter_mut().enumerate() {
                let (x, y) = grid.pixel_of(index);
                *point = preview.pixel(x / 2, y / 2);
            }
        }
        _ => {
            for line in 0..grid.rows {
                let traced: Vec<(usize, u32)> = (0..grid.columns)
                    .map(|column| (line * grid.columns + column, grid.x0 + 2 * column as u32))
                    .collect();
                let row = grid.y0 + 2 * line as u32;
                caster.trace(row, &traced, &mut hint, |index, pixel| points[index] = pixel);
            }
        }
    }
    let same = |a: &Pixel, b: &Pixel| a.0 == b.0 && a.1.to_bits() == b.1.to_bits();
    // Cell (i, j) spans grid points i..=i+1 across and j..=j+1 down.
    let cells = grid.columns.saturating_sub(1);
    let uniform: Vec<bool> = (0..cells * grid.rows.saturating_sub(1))
        .map(|cell| {
            let corner = (cell / cells) * grid.columns + cell % cells;
            let first = &points[corner];
            [corner + 1, corner + grid.columns, corner + grid.columns + 1]
                .iter()
                .all(|&other| same(first, &points[other]))
        })
        .collect();
    let uniform_at = |i: Option<usize>, j: Option<usize>| match (i, j) {
        (Some(i), Some(j)) if i < cells && j + 1 < grid.rows => uniform[j * cells + i],
        _ => false,
    };
    let width = columns.len();
    let mut piece = Piece {
        rgba: Vec::with_capacity(width * rows.len() * 4),
        depth: Vec::with_capacity(if scene.depth { width * rows.len() } else { 0 }),
    };
    let mut pixels = vec![([0u8; 4], f32::INFINITY); width];
    let mut traced = Vec::with_capacity(width);
    for row in rows {
        traced.clear();
        let j = ((row - grid.y0) / 2) as usize;
        for (index, column) in columns.clone().enumerate() {
            let i = ((column - grid.x0) / 2) as usize;
            let filled = match (column % 2, row % 2) {
                (0, 0) => true,
                (1, 1) => uniform_at(Some(i), Some(j)),
                (1, _) => uniform_at(Some(i), j.checked_sub(1)) && uniform_at(Some(i), Some(j)),
                _ => uniform_at(i.checked_sub(1), Some(j)) && uniform_at(Some(i), Some(j)),
            };
            if filled {
                pixels[index] = points[j * grid.columns + i];
            } else {
                traced.push((index, column));
            }
        }
        caster.trace(row, &traced, &mut hint, |index, pixel| pixels[index] = pixel);
        caster.append(&pixels, &mut piece.rgba, &mut piece.depth);
    }
    piece
}

/// The grid points a tile reads: pixels of even column and row from one step before the tile
/// to its far edge (the first even pixel past it), within the frame.
struct Grid {
    x0: u32,
    y0: u32,
    columns: usize,
    rows: usize,
}

impl Grid {
    fn around(columns: &Range<u32>, rows: &Range<u32>, width: u32, height: u32) -> Grid {
        let span = |range: &Range<u32>, size: u32| {
            let first = range.start.saturating_sub(2);
            let last = range.end.min(size - 1) & !1;
            (first, ((last - first) / 2 + 1) as usize)
        };
        let ((x0, columns), (y0, rows)) = (span(columns, width), span(rows, height));
        Grid { x0, y0, columns, rows }
    }

    fn pixel_of(&self, index: usize) -> (u32, u32) {
        (self.x0 + 2 * (index % self.columns) as u32, self.y0 + 2 * (index / self.columns) as u32)
    }
}
