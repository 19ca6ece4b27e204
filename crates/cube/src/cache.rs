//! A brick cache with a byte budget, shared by every session of a process.
//!
//! It holds decoded bricks (`Arc<Brick>`) keyed by (cube, level, brick id) and evicts the least
//! recently used ones once the voxel bytes it holds exceed the budget. A brick larger than the
//! whole budget is handed out but not kept. Loading happens outside the lock, so a slow read
//! never blocks hits on other bricks; two threads that miss the same brick at the same moment
//! both load it and the second insert wins (wasted work, never a wrong answer).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use lru::LruCache;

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

struct Entries {
    bricks: LruCache<BrickKey, SharedBrick>,
    bytes: usize,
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
    entries: Mutex<Entries>,
    hits: AtomicU64,
    misses: AtomicU64,
    evictions: AtomicU64,
}

impl BrickCache {
    /// A cache that keeps at most `budget_bytes` of voxel data.
    pub fn new(budget_bytes: usize) -> Self {
        Self {
            budget_bytes,
            entries: Mutex::new(Entries { bricks: LruCache::unbounded(), bytes: 0 }),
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
        self.lock().bytes
    }

    /// Bricks held now.
    pub fn len(&self) -> usize {
        self.lock().bricks.len()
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

    /// The brick for `key`, from the cache or from `load`.
    pub fn get_or_load(
        &self,
        key: BrickKey,
        load: impl FnOnce() -> Result<SharedBrick>,
    ) -> Result<SharedBrick> {
        if let Some(brick) = self.lock().bricks.get(&key) {
            self.hits.fetch_add(1, Ordering::Relaxed);
            return Ok(Arc::clone(brick));
        }
        self.misses.fetch_add(1, Ordering::Relaxed);
        let brick = load()?;
        self.insert(key, Arc::clone(&brick));
        Ok(brick)
    }

    fn insert(&self, key: BrickKey, brick: SharedBrick) {
        let size = brick.size_bytes();
        if size > self.budget_bytes {
            return;
        }
        let mut entries = self.lock();
        if let Some(previous) = entries.bricks.put(key, brick) {
            entries.bytes -= previous.size_bytes();
        }
        entries.bytes += size;
        while entries.bytes > self.budget_bytes {
            match entries.bricks.pop_lru() {
                Some((_, evicted)) => {
                    entries.bytes -= evicted.size_bytes();
                    self.evictions.fetch_add(1, Ordering::Relaxed);
                }
                None => break,
            }
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Entries> {
        // A panic while holding the lock cannot leave the map inconsistent with `bytes` in a
        // way that matters more than losing the cache, so keep serving.
        self.entries.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}
