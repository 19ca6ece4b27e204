//! The volume textures kept between frames, within a byte budget by the workspace's one
//! eviction rule (`crates/cache`): consecutive frames of the same volume upload nothing.

use std::sync::Arc;

use crate::frame::VolumeKey;
use crate::skip::BlockRanges;

pub(super) struct CachedVolume {
    /// Texels along x, y, z.
    pub(super) dims: [usize; 3],
    pub(super) texture: wgpu::Texture,
    pub(super) mask: wgpu::Texture,
    pub(super) ranges: Arc<BlockRanges>,
}

/// The textures kept, sized by the bytes they hold on the device.
pub(super) type TextureCache = cache::ByteLru<VolumeKey, CachedVolume>;
