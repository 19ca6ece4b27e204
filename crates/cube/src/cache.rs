//! A brick cache with a byte budget, shared by every session of a process.
//!
//! It holds decoded bricks (`Arc<Brick>`) keyed by (cube, level, brick id) and evicts the least
//! recently used ones once the voxel bytes it holds exceed the budget. A brick larger than the
//! whole budget is handed out but not kept. Loading happens outside the lock, so a slow read
//! never blocks hits on other bricks; two threads that miss the same brick at the same moment
//! both load it and the second insert wins (wasted work, never a wrong answer).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

// The workspace's cache crate, not this module.
use ::cache::{ByteLru, Inserted};
use parking_lot::Mutex;

use crate::bricks::{BrickId, SharedBrick};
use crate::error::Result;
use crate::level::Level;

/// What identifies a cached brick: the cube (by the id [`crate::Cube`] was given at open), the
/// level and the brick.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct BrickKey {
    /// Process-unique id of the open cube.
    pub cube: u64,
    /// The level.
    pub level: Level,
    /// The brick within the level.
    pub brick: BrickId,
}

/// Counters a test or an operator can read.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CacheCounters {
    /// Lookups answered from the cache.
    pub hits: u64,
    /// Lookups that had to load.
    pub misses: u64,
    /// Bricks dropped to stay within budget.
    pub evictions: u64,
}

/// The cache (see the module documentation).
pub struct BrickCache {
    budget_bytes: usize,
    bricks: Mutex<ByteLru<BrickKey, SharedBrick>>,
    hits: AtomicU64,
    misses: AtomicU64,
    evictions: AtomicU64,
}

impl BrickCache {
    /// A cache that keeps at most `budget_bytes` of voxel data.
    pub fn new(budget_bytes: usize) -> Self {
        Self {
            budget_bytes,
            bricks: Mutex::new(ByteLru::new(budget_bytes as u64)),
            hits: AtomicU64::new(0),
            misses: AtomicU64::new(0),
            evictions: AtomicU64::new(0),
        }
    }

    /// The budget this cache was made with.
    pub fn budget_bytes(&self) -> usize {
        self.budget_bytes
    }

    /// Voxel bytes held now.
    pub fn held_bytes(&self) -> usize {
        self.bricks.lock().held() as usize
    }

    /// Bricks held now.
    pub fn len(&self) -> usize {
        self.bricks.lock().len()
    }

    /// True when nothing is held.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Hit, miss and eviction counts so far.
    pub fn counters(&self) -> CacheCounters {
        CacheCounters {
            hits: self.hits.load(Ordering::Relaxed),
            misses: self.misses.load(Ordering::Relaxed),
            evictions: self.evictions.load(Ordering::Relaxed),
        }
    }

    /// Drops every brick of the cube with id `cube` (a host closed its image: nothing can ask
    /// for them again); returns the voxel bytes that went.
    pub fn forget_cube(&self, cube: u64) -> usize {
        self.bricks.lock().remove_where(|key| key.cube == cube).1 as usize
    }

    /// Voxel bytes held of the cube with id `cube`.
    pub fn held_bytes_of(&self, cube: u64) -> usize {
        self.bricks.lock().held_where(|key| key.cube == cube) as usize
    }

    /// The brick for `key` if the cache holds it (a hit), else `None` (not counted as a miss:
    /// nothing is loaded).
    pub fn get(&self, key: &BrickKey) -> Option<SharedBrick> {
        let brick = self.bricks.lock().get(key).map(Arc::clone);
        if brick.is_some() {
            self.hits.fetch_add(1, Ordering::Relaxed);
        }
        brick
    }

    /// The brick for `key`, from the cache or from `load`.
    pub fn get_or_load(
        &self,
        key: BrickKey,
        load: impl FnOnce() -> Result<SharedBrick>,
    ) -> Result<SharedBrick> {
        if let Some(brick) = self.bricks.lock().get(&key) {
            self.hits.fetch_add(1, Ordering::Relaxed);
            return Ok(Arc::clone(brick));
        }
        self.misses.fetch_add(1, Ordering::Relaxed);
        let brick = load()?;
        let size = brick.size_bytes() as u64;
        if let Inserted::Kept { evicted } = self.bricks.lock().insert(key, Arc::clone(&brick), size)
        {
            self.evictions.fetch_add(evicted as u64, Ordering::Relaxed);
        }
        Ok(brick)
    }
}
