//! The volume textures kept between frames, within a byte budget by the workspace's one
//! eviction rule (`crates/cache`): consecutive frames of the same volume upload nothing.

use std::sync::Arc;

use super::skip::BlockRanges;

/// Identifies a volume texture for the cache: the caller's id of the data and which level and
/// box of it the texture holds. The same key must always mean the same voxels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct VolumeKey {
    /// The caller's id of the data (a cube opened once keeps its id).
    pub data: u64,
    /// The level's XY factor.
    pub xy: u32,
    /// The level's Z factor.
    pub z: u32,
    /// The box's first voxel in level coordinates, `[x, y, z]`.
    pub start: [usize; 3],
    /// The box's extent in level voxels, `[x, y, z]`.
    pub extent: [usize; 3],
}

pub(super) struct CachedVolume {
    /// Texels along x, y, z.
    pub(super) dims: [usize; 3],
    pub(super) texture: wgpu::Texture,
    pub(super) mask: wgpu::Texture,
    pub(super) ranges: Arc<BlockRanges>,
}

/// The textures kept, sized by the bytes they hold on the device.
pub(super) type TextureCache = cache::ByteLru<VolumeKey, CachedVolume>;
