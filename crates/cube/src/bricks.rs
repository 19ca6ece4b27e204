//! Bricks: each level is cut into 64³ boxes (smaller at the far edges) named by a stable id.
//!
//! At a level of shape `(X, Y, Z)` there are `nx = ceil(X/64)`, `ny = ceil(Y/64)`,
//! `nz = ceil(Z/64)` bricks per axis. Brick `(bx, by, bz)` covers level voxels
//! `[64·bx, min(64·bx + 64, X))` and likewise on y and z, and its id is
//! `bx + nx·(by + ny·bz)`: zero-based, x fastest. An id means something only together with its
//! level; it never changes for a given cube shape.

use std::sync::Arc;

use ndarray::Array3;
use serde::Serialize;

use crate::geometry::{div_ceil, Region, Shape3};
use crate::level::Level;

/// Edge length of a brick, in level voxels.
pub const BRICK_SIZE: usize = 64;

/// A brick's id within its level (see the module documentation for the numbering).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub struct BrickId(pub u32);

/// The bricks of one level.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct BrickGrid {
    /// Shape of the level, in its own voxels.
    pub level_shape: Shape3,
    /// Bricks along x, y and z.
    pub counts: [usize; 3],
}

impl BrickGrid {
    /// The grid of a level of shape `level_shape`.
    pub fn new(level_shape: Shape3) -> Self {
        let counts = [
            div_ceil(level_shape.x, BRICK_SIZE),
            div_ceil(level_shape.y, BRICK_SIZE),
            div_ceil(level_shape.z, BRICK_SIZE),
        ];
        Self { level_shape, counts }
    }

    /// Number of bricks in the level.
    pub fn brick_count(&self) -> usize {
        self.counts.iter().product()
    }

    /// The id of the brick at grid coordinates `[bx, by, bz]`, if inside the grid.
    pub fn id_of(&self, coords: [usize; 3]) -> Option<BrickId> {
        if (0..3).any(|axis| coords[axis] >= self.counts[axis]) {
            return None;
        }
        let id = coords[0] + self.counts[0] * (coords[1] + self.counts[1] * coords[2]);
        Some(BrickId(id as u32))
    }

    /// The grid coordinates of brick `id`, or `None` for an id past the end.
    pub fn coords_of(&self, id: BrickId) -> Option<[usize; 3]> {
        let id = id.0 as usize;
        if id >= self.brick_count() {
            return None;
        }
        let [nx, ny, _] = self.counts;
        Some([id % nx, (id / nx) % ny, id / (nx * ny)])
    }

    /// The level voxels brick `id` covers, or `None` for an id past the end.
    pub fn region_of(&self, id: BrickId) -> Option<Region> {
        let coords = self.coords_of(id)?;
        let extent = self.level_shape.to_array();
        let mut region = Region { start: [0; 3], end: [0; 3] };
        for axis in 0..3 {
            region.start[axis] = coords[axis] * BRICK_SIZE;
            region.end[axis] = (region.start[axis] + BRICK_SIZE).min(extent[axis]);
        }
        Some(region)
    }

    /// Every brick that shares at least one voxel with `level_region` (level voxels), in id
    /// order. An empty or out-of-level box gives no brick.
    pub fn bricks_touching(&self, level_region: &Region) -> Vec<BrickId> {
        let clipped = level_region.intersect(&self.level_shape.full_region());
        if clipped.is_empty() {
            return Vec::new();
        }
        let first: Vec<usize> = (0..3).map(|axis| clipped.start[axis] / BRICK_SIZE).collect();
        let last: Vec<usize> = (0..3).map(|axis| (clipped.end[axis] - 1) / BRICK_SIZE).collect();
        let mut ids = Vec::new();
        for bz in first[2]..=last[2] {
            for by in first[1]..=last[1] {
                for bx in first[0]..=last[0] {
                    ids.push(self.id_of([bx, by, bz]).expect("inside the grid by construction"));
                }
            }
        }
        ids
    }
}

/// One brick's voxels, as read or computed for a level.
#[derive(Debug)]
pub struct Brick {
    /// The level the brick belongs to.
    pub level: Level,
    /// Its id within the level.
    pub id: BrickId,
    /// The level voxels it covers.
    pub region: Region,
    /// Its values, `[z][y][x]`, NaN for blanks.
    pub values: Array3<f32>,
}

impl Brick {
    /// Bytes of voxel data held, the unit of the cache budget.
    pub fn size_bytes(&self) -> usize {
        self.values.len() * std::mem::size_of::<f32>()
    }
}

/// A shared brick, as the cache hands it out.
pub type SharedBrick = Arc<Brick>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_round_trip_through_coordinates_and_regions() {
        let grid = BrickGrid::new(Shape3::new(130, 129, 65));
        assert_eq!(grid.counts, [3, 3, 2]);
        for raw in 0..grid.brick_count() as u32 {
            let id = BrickId(raw);
            let coords = grid.coords_of(id).unwrap();
            assert_eq!(grid.id_of(coords), Some(id));
            let region = grid.region_of(id).unwrap();
            assert_eq!(grid.bricks_touching(&region), vec![id]);
        }
        assert_eq!(grid.coords_of(BrickId(18)), None);
        assert_eq!(
            grid.region_of(BrickId(17)).unwrap(),
            Region { start: [128, 128, 64], end: [130, 129, 65] }
        );
    }
}
