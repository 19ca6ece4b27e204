//! The volume textures kept between frames, least recently used evicted first, within a
//! byte budget: consecutive frames of the same volume upload nothing.

use std::collections::HashMap;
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
    pub(super) bytes: u64,
    pub(super) last_used: u64,
}

pub(super) struct TextureCache {
    volumes: HashMap<VolumeKey, CachedVolume>,
    /// Bytes held now.
    pub(super) bytes: u64,
    /// Most bytes kept once a frame is drawn (the volume just added always stays).
    pub(super) budget: u64,
    clock: u64,
}

impl TextureCache {
    pub(super) fn new(budget: u64) -> Self {
        Self { volumes: HashMap::new(), bytes: 0, budget, clock: 0 }
    }

    /// The entry under `key`, marked as just used.
    pub(super) fn get(&mut self, key: &VolumeKey) -> Option<&CachedVolume> {
        self.clock += 1;
        let now = self.clock;
        let found = self.volumes.get_mut(key)?;
        found.last_used = now;
        Some(found)
    }

    /// The extent of the entry under `key`, without marking it used.
    pub(super) fn dims_of(&self, key: &VolumeKey) -> Option<[usize; 3]> {
        self.volumes.get(key).map(|found| found.dims)
    }

    /// Adds `volume` under `key`, then evicts least recently used entries, never this one,
    /// until the cache is within its budget.
    pub(super) fn insert(&mut self, key: VolumeKey, mut volume: CachedVolume) {
        self.clock += 1;
        volume.last_used = self.clock;
        self.bytes += volume.bytes;
        if let Some(replaced) = self.volumes.insert(key, volume) {
            self.bytes -= replaced.bytes;
        }
        while self.bytes > self.budget && self.volumes.len() > 1 {
            let oldest = *self
                .volumes
                .iter()
                .filter(|(k, _)| **k != key)
                .min_by_key(|(_, v)| v.last_used)
                .map(|(k, _)| k)
                .expect("more than one entry");
            if let Some(evicted) = self.volumes.remove(&oldest) {
                self.bytes -= evicted.bytes;
            }
        }
    }
}
