//! Shapes and half-open voxel boxes, always in (x, y, z) order with x fastest.
//!
//! Arrays handed out by this crate are `ndarray::Array3<f32>` indexed `[z][y][x]` (C order, so
//! x is the fastest-varying axis in memory), the same order as HDF5 `/0/DATA` and FITS.

use serde::Serialize;

/// The extent of a cube or a level, in voxels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
pub struct Shape3 {
    /// Voxels along x (FITS NAXIS1), the fastest axis.
    pub x: usize,
    /// Voxels along y (FITS NAXIS2).
    pub y: usize,
    /// Voxels along z, the spectral axis (FITS NAXIS3).
    pub z: usize,
}

impl Shape3 {
    /// A shape from its three extents.
    pub const fn new(x: usize, y: usize, z: usize) -> Self {
        Self { x, y, z }
    }

    /// The extents as an array `[x, y, z]`.
    pub const fn to_array(self) -> [usize; 3] {
        [self.x, self.y, self.z]
    }

    /// Total number of voxels. Every shape this crate hands out passed [`Shape3::checked`], so
    /// the product fits.
    pub const fn voxel_count(self) -> usize {
        self.x * self.y * self.z
    }

    /// A shape read from outside bytes (a header, a dataset's dimensions), refused unless it is
    /// one this crate can plan with: no empty axis, no axis longer than [`MAX_AXIS_LENGTH`], at
    /// most [`MAX_VOXELS`] voxels. Level shapes, brick counts and ids, byte counts and cfitsio's
    /// `long` coordinates are then all computed without overflow.
    pub fn checked(x: usize, y: usize, z: usize) -> Result<Shape3, String> {
        let shape = Shape3::new(x, y, z);
        if [x, y, z].contains(&0) {
            return Err(format!("{shape} voxels has an empty axis"));
        }
        if let Some(long) = [x, y, z].into_iter().find(|&n| n > MAX_AXIS_LENGTH) {
            return Err(format!(
                "{shape} voxels: an axis of {long} is longer than the {MAX_AXIS_LENGTH} served"
            ));
        }
        match x.checked_mul(y).and_then(|xy| xy.checked_mul(z)) {
            Some(count) if count <= MAX_VOXELS => {}
            _ => {
                return Err(format!(
                    "{shape} voxels is more than the {MAX_VOXELS} a cube may have ({} TiB as \
                     float32)",
                    (MAX_VOXELS as u64 * 4) >> 40
                ))
            }
        }
        // Thin cubes cut into many partial bricks: their ids must still fit a u32.
        let size = crate::bricks::BRICK_SIZE;
        let bricks = [x, y, z].iter().map(|&n| n.div_ceil(size) as u128).product::<u128>();
        if bricks > u32::MAX as u128 {
            return Err(format!("{shape} voxels makes {bricks} bricks, more than 2^32"));
        }
        Ok(shape)
    }

    /// The box covering the whole shape.
    pub const fn full_region(self) -> Region {
        Region { start: [0, 0, 0], end: [self.x, self.y, self.z] }
    }

    /// The ndarray shape `(z, y, x)` of an array holding this extent.
    pub const fn array_dim(self) -> (usize, usize, usize) {
        (self.z, self.y, self.x)
    }
}

impl std::fmt::Display for Shape3 {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}×{}×{}", self.x, self.y, self.z)
    }
}

/// The longest axis a cube may have: 2³¹ − 1 fits cfitsio's and HDF5's signed coordinates and
/// keeps every power-of-two level factor in a `u32`.
pub const MAX_AXIS_LENGTH: usize = (1 << 31) - 1;

/// The most voxels a cube may have: 2⁴⁶ (256 TiB of float32), far past any survey cube, small
/// enough that its byte count fits in 64 bits and its 64³ bricks are numbered by a `u32`.
pub const MAX_VOXELS: usize = 1 << 46;

/// A half-open box of voxels: `start[i] <= v < end[i]` on each axis, axes in (x, y, z) order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
pub struct Region {
    /// First voxel included, `[x, y, z]`.
    pub start: [usize; 3],
    /// First voxel past the end, `[x, y, z]`.
    pub end: [usize; 3],
}

impl Region {
    /// A box from the crop form used on the wire: `[x0, x1, y0, y1, z0, z1]`, half-open.
    pub const fn from_crop(crop: [usize; 6]) -> Self {
        Self { start: [crop[0], crop[2], crop[4]], end: [crop[1], crop[3], crop[5]] }
    }

    /// The box in the wire's crop form `[x0, x1, y0, y1, z0, z1]`.
    pub const fn to_crop(self) -> [usize; 6] {
        [self.start[0], self.end[0], self.start[1], self.end[1], self.start[2], self.end[2]]
    }

    /// True when the box holds no voxel.
    pub fn is_empty(&self) -> bool {
        (0..3).any(|axis| self.end[axis] <= self.start[axis])
    }

    /// The extent of the box (zero on an axis where it is empty).
    pub fn shape(&self) -> Shape3 {
        let len = |axis: usize| self.end[axis].saturating_sub(self.start[axis]);
        Shape3::new(len(0), len(1), len(2))
    }

    /// True when every voxel of `self` lies inside `shape`.
    pub fn fits_in(&self, shape: Shape3) -> bool {
        let extent = shape.to_array();
        (0..3).all(|axis| self.start[axis] <= self.end[axis] && self.end[axis] <= extent[axis])
    }

    /// The voxels common to both boxes (possibly empty).
    pub fn intersect(&self, other: &Region) -> Region {
        let mut out = *self;
        for axis in 0..3 {
            out.start[axis] = self.start[axis].max(other.start[axis]);
            out.end[axis] = self.end[axis].min(other.end[axis]).max(out.start[axis]);
        }
        out
    }
}

impl std::fmt::Display for Region {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "[{}..{}, {}..{}, {}..{}]",
            self.start[0], self.end[0], self.start[1], self.end[1], self.start[2], self.end[2]
        )
    }
}

/// `ceil(a / b)` for positive `b`.
pub(crate) const fn div_ceil(a: usize, b: usize) -> usize {
    a.div_ceil(b)
}
