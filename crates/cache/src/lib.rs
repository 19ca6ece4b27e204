//! The one cache type of carta-volume: [`ByteLru`], a least-recently-used map that keeps the
//! sizes its owner gives it within a budget. The brick cache, the renderers' prepared volumes
//! and textures and the service's open cubes are each one of these behind a lock, so they all
//! evict by the same rule:
//!
//! - an entry larger than the whole budget is not kept (the caller still holds what it made);
//! - otherwise the least recently used entries go until the sizes held fit the budget, which
//!   never takes the entry just inserted, since it is the most recently used.
//!
//! Sizes are whatever unit the owner budgets in (bytes for data, 1 per entry for a count). The
//! map is not synchronised: owners lock it, and do their slow work (reading, uploading) outside
//! that lock. Eviction is O(1) per entry evicted (the `lru` crate's list), never a scan.
//!
//! This crate must not know what it holds: no cubes, textures or files.

#![deny(missing_docs)]

use std::hash::Hash;

use lru::LruCache;

/// A least-recently-used map within a budget (see the crate documentation for the rule).
pub struct ByteLru<K: Hash + Eq, V> {
    entries: LruCache<K, (V, u64)>,
    held: u64,
    budget: u64,
}

/// What [`ByteLru::insert`] did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Inserted {
    /// Kept, after evicting this many other entries.
    Kept {
        /// Entries evicted to make room.
        evicted: usize,
    },
    /// Not kept: larger than the whole budget.
    TooLarge,
}

impl<K: Hash + Eq, V> ByteLru<K, V> {
    /// An empty cache holding at most `budget` (in the owner's unit).
    pub fn new(budget: u64) -> Self {
        Self { entries: LruCache::unbounded(), held: 0, budget }
    }

    /// The budget in force.
    pub fn budget(&self) -> u64 {
        self.budget
    }

    /// The sizes held now, summed.
    pub fn held(&self) -> u64 {
        self.held
    }

    /// Entries held now.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// True when nothing is held.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// The entry under `key`, marked as the most recently used.
    pub fn get(&mut self, key: &K) -> Option<&V> {
        self.entries.get(key).map(|(value, _)| value)
    }

    /// The entry under `key`, leaving the order of use as it is.
    pub fn peek(&self, key: &K) -> Option<&V> {
        self.entries.peek(key).map(|(value, _)| value)
    }

    /// Removes the entry under `key`.
    pub fn remove(&mut self, key: &K) -> Option<V> {
        let (value, size) = self.entries.pop(key)?;
        self.held -= size;
        Some(value)
    }

    /// The sizes held under the keys `picked` picks, summed.
    pub fn held_where(&self, mut picked: impl FnMut(&K) -> bool) -> u64 {
        self.entries.iter().filter(|(key, _)| picked(key)).map(|(_, (_, size))| size).sum()
    }

    /// Removes every entry whose key `gone` picks (a scan: for releasing what one owner's data
    /// left, not for the hot path); returns the entries and the sizes removed.
    pub fn remove_where(&mut self, mut gone: impl FnMut(&K) -> bool) -> (usize, u64)
    where
        K: Clone,
    {
        let keys: Vec<K> =
            self.entries.iter().map(|(key, _)| key).filter(|key| gone(key)).cloned().collect();
        let mut size = 0;
        for key in &keys {
            if let Some((_, bytes)) = self.entries.pop(key) {
                size += bytes;
            }
        }
        self.held -= size;
        (keys.len(), size)
    }

    /// Puts `value` of `size` under `key` (replacing what was there), then evicts by the rule.
    pub fn insert(&mut self, key: K, value: V, size: u64) -> Inserted {
        if size > self.budget {
            // What the key held before is stale now; keeping it would serve old data.
            self.remove(&key);
            return Inserted::TooLarge;
        }
        if let Some((_, replaced)) = self.entries.put(key, (value, size)) {
            self.held -= replaced;
        }
        self.held += size;
        Inserted::Kept { evicted: self.evict_to_budget() }
    }

    /// Changes the budget, evicting by the rule; returns how many entries went.
    pub fn set_budget(&mut self, budget: u64) -> usize {
        self.budget = budget;
        self.evict_to_budget()
    }

    fn evict_to_budget(&mut self) -> usize {
        let mut evicted = 0;
        while self.held > self.budget {
            let Some((_, (_, size))) = self.entries.pop_lru() else { break };
            self.held -= size;
            evicted += 1;
        }
        evicted
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn least_recently_used_entries_go_first_and_the_new_one_stays() {
        let mut cache = ByteLru::new(10);
        assert_eq!(cache.insert("a", 1, 4), Inserted::Kept { evicted: 0 });
        assert_eq!(cache.insert("b", 2, 4), Inserted::Kept { evicted: 0 });
        assert_eq!(cache.get(&"a"), Some(&1));
        // "b" is now the least recently used: it goes, "a" and the new "c" stay.
        assert_eq!(cache.insert("c", 3, 5), Inserted::Kept { evicted: 1 });
        assert_eq!(cache.peek(&"b"), None);
        assert_eq!((cache.peek(&"a"), cache.peek(&"c")), (Some(&1), Some(&3)));
        assert_eq!((cache.held(), cache.len()), (9, 2));
        // An entry as large as the budget pushes every other one out.
        assert_eq!(cache.insert("d", 4, 10), Inserted::Kept { evicted: 2 });
        assert_eq!((cache.held(), cache.len()), (10, 1));
    }

    #[test]
    fn an_entry_larger_than_the_budget_is_refused_and_drops_the_stale_one() {
        let mut cache = ByteLru::new(10);
        cache.insert("a", 1, 3);
        cache.insert("b", 2, 3);
        assert_eq!(cache.insert("a", 9, 11), Inserted::TooLarge);
        assert_eq!(cache.peek(&"a"), None);
        assert_eq!((cache.held(), cache.len()), (3, 1));
    }

    #[test]
    fn replacing_an_entry_counts_its_new_size_once() {
        let mut cache = ByteLru::new(10);
        cache.insert("a", 1, 6);
        cache.insert("a", 2, 3);
        assert_eq!((cache.held(), cache.len(), cache.peek(&"a")), (3, 1, Some(&2)));
        assert_eq!(cache.remove(&"a"), Some(2));
        assert_eq!((cache.held(), cache.is_empty()), (0, true));
    }

    #[test]
    fn removing_by_key_takes_only_the_picked_entries_and_their_sizes() {
        let mut cache = ByteLru::new(100);
        for (key, size) in [((1, 'a'), 5), ((2, 'a'), 7), ((1, 'b'), 11), ((3, 'c'), 13)] {
            cache.insert(key, (), size);
        }
        assert_eq!(cache.held_where(|&(owner, _)| owner == 1), 16);
        assert_eq!(cache.remove_where(|&(owner, _)| owner == 1), (2, 16));
        assert_eq!(cache.held_where(|&(owner, _)| owner == 1), 0);
        assert_eq!((cache.held(), cache.len()), (20, 2));
        assert_eq!((cache.peek(&(2, 'a')), cache.peek(&(1, 'a'))), (Some(&()), None));
        assert_eq!(cache.remove_where(|_| false), (0, 0));
        assert_eq!(cache.held(), 20);
    }

    #[test]
    fn a_smaller_budget_evicts_at_once_oldest_first() {
        let mut cache = ByteLru::new(10);
        for (key, size) in [("a", 3), ("b", 3), ("c", 3)] {
            cache.insert(key, (), size);
        }
        cache.get(&"a");
        assert_eq!(cache.set_budget(4), 2);
        assert_eq!((cache.peek(&"a"), cache.len(), cache.budget()), (Some(&()), 1, 4));
    }
}
