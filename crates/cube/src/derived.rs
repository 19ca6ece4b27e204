//! What was computed from a file that does not store it — its exact statistics and its
//! coarsest level — kept in a cache folder so that the next open (after a host restart, by
//! another host, by `cvol convert`) need not read the file again.
//!
//! One file per cube, named by a hash of the cube's canonical path, size and modification
//! time, and holding those three too (a changed file, or a hash collision, is a miss). Written
//! to a temporary name and renamed into place, so that a reader — another host sharing the
//! folder included — sees a whole entry or none; two hosts computing the same cube write the
//! same bytes, and the last rename wins. After each write the folder is trimmed to its byte
//! budget, least recently used (by modification time, which a hit refreshes) first.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use ndarray::Array3;
use serde::{Deserialize, Serialize};

use crate::level::Level;
use crate::stats::{Histogram, Statistics};

const MAGIC: &str = "carta-volume derived 1";
const SUFFIX: &str = ".cvol-derived";

/// A cache folder with a byte budget.
#[derive(Clone, Debug)]
pub struct DerivedCache {
    dir: PathBuf,
    limit_bytes: u64,
}

/// What the cache holds for one cube.
#[derive(Clone, Debug, PartialEq)]
pub struct Derived {
    /// Its exact statistics.
    pub statistics: Statistics,
    /// Its coarsest level, exactly (`[z][y][x]`).
    pub level: Level,
    /// The level's values.
    pub values: Array3<f32>,
}

/// Which file an entry is of: it must still be that file. Taken before a computation starts
/// ([`DerivedCache::snapshot`]), so that what was computed from a file that changed meanwhile
/// is never filed under its new identity.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Identity {
    path: String,
    size: u64,
    modified_ns: u128,
}

#[derive(Serialize, Deserialize)]
struct Header {
    identity: Identity,
    min: Option<f64>,
    max: Option<f64>,
    sum: f64,
    sum_sq: f64,
    finite_count: u64,
    nan_count: u64,
    infinite_count: u64,
    histogram: Option<(f64, f64, Vec<u64>)>,
    level: [u32; 2],
    /// `[z, y, x]`; the values follow the header line as little-endian float32.
    dimensions: [usize; 3],
}

fn identity(path: &Path) -> Option<Identity> {
    let canonical = path.canonicalize().ok()?;
    let metadata = std::fs::metadata(&canonical).ok()?;
    let modified = metadata.modified().ok()?.duration_since(UNIX_EPOCH).ok()?;
    Some(Identity {
        path: canonical.to_string_lossy().into_owned(),
        size: metadata.len(),
        modified_ns: modified.as_nanos(),
    })
}

/// FNV-1a, 64 bits: a file name, not a security boundary (the entry holds its identity).
fn fnv1a(text: &str) -> u64 {
    text.bytes()
        .fold(0xcbf29ce484222325, |hash, byte| (hash ^ byte as u64).wrapping_mul(0x100000001b3))
}

impl DerivedCache {
    /// A cache in `dir` (created when first written) holding at most `limit_bytes`.
    pub fn new(dir: impl Into<PathBuf>, limit_bytes: u64) -> DerivedCache {
        DerivedCache { dir: dir.into(), limit_bytes }
    }

    /// The folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    fn entry(&self, identity: &Identity) -> PathBuf {
        let key = format!("{}\0{}\0{}", identity.path, identity.size, identity.modified_ns);
        self.dir.join(format!("{:016x}{SUFFIX}", fnv1a(&key)))
    }

    /// What the cache holds for the file at `path` as it is now, if anything; a damaged or
    /// stale entry is a miss.
    pub fn load(&self, path: &Path) -> Option<Derived> {
        let identity = identity(path)?;
        let entry = self.entry(&identity);
        let bytes = std::fs::read(&entry).ok()?;
        let header_end = bytes.iter().position(|&b| b == b'\n')?;
        let (magic, json) = std::str::from_utf8(&bytes[..header_end]).ok()?.split_once('\t')?;
        if magic != MAGIC {
            return None;
        }
        let header: Header = serde_json::from_str(json).ok()?;
        if header.identity != identity {
            return None;
        }
        let [z, y, x] = header.dimensions;
        let data = &bytes[header_end + 1..];
        if data.len() != x.checked_mul(y)?.checked_mul(z)?.checked_mul(4)? {
            return None;
        }
        let values: Vec<f32> =
            data.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
        let values = Array3::from_shape_vec((z, y, x), values).ok()?;
        // A hit is a use: the entry's age for the budget restarts.
        if let Ok(file) = std::fs::File::options().append(true).open(&entry) {
            let _ = file.set_modified(SystemTime::now());
        }
        let nan = |v: Option<f64>| v.unwrap_or(f64::NAN);
        Some(Derived {
            statistics: Statistics {
                min: nan(header.min),
                max: nan(header.max),
                sum: header.sum,
                sum_sq: header.sum_sq,
                finite_count: header.finite_count,
                nan_count: header.nan_count,
                infinite_count: header.infinite_count,
                histogram: header.histogram.map(|(min, max, counts)| Histogram {
                    min,
                    max,
                    counts,
                }),
            },
            level: Level::new(header.level[0], header.level[1])?,
            values,
        })
    }

    /// The file at `path` as it is now (None when it cannot be read).
    pub fn snapshot(path: &Path) -> Option<Identity> {
        identity(path)
    }

    /// Keeps `derived`, computed from the file at `path` while it was `before`, then trims the
    /// folder to its budget. A file that changed since is refused. Failures (a read-only
    /// folder, a full disk) cost only the next open's time: they are returned for the caller
    /// to log, never fatal.
    pub fn store(&self, path: &Path, before: &Identity, derived: &Derived) -> std::io::Result<()> {
        let identity = identity(path).ok_or_else(|| {
            std::io::Error::new(std::io::ErrorKind::NotFound, format!("{}", path.display()))
        })?;
        if &identity != before {
            return Err(std::io::Error::other(format!(
                "{} changed while it was read; nothing kept",
                path.display()
            )));
        }
        std::fs::create_dir_all(&self.dir)?;
        let s = &derived.statistics;
        let finite = |v: f64| v.is_finite().then_some(v);
        let (z, y, x) = derived.values.dim();
        let header = Header {
            identity: identity.clone(),
            min: finite(s.min),
            max: finite(s.max),
            sum: s.sum,
            sum_sq: s.sum_sq,
            finite_count: s.finite_count,
            nan_count: s.nan_count,
            infinite_count: s.infinite_count,
            histogram: s.histogram.as_ref().map(|h| (h.min, h.max, h.counts.clone())),
            level: [derived.level.xy, derived.level.z],
            dimensions: [z, y, x],
        };
        let entry = self.entry(&identity);
        let temporary = entry.with_extension(format!(
            "tmp-{}-{:x}",
            std::process::id(),
            SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_nanos()).unwrap_or(0)
        ));
        let written = (|| {
            let mut file = std::io::BufWriter::new(std::fs::File::create(&temporary)?);
            let json = serde_json::to_string(&header).map_err(std::io::Error::other)?;
            writeln!(file, "{MAGIC}\t{json}")?;
            for value in derived.values.iter() {
                file.write_all(&value.to_le_bytes())?;
            }
            file.into_inner().map_err(|e| e.into_error())?.sync_all()?;
            std::fs::rename(&temporary, &entry)
        })();
        if written.is_err() {
            let _ = std::fs::remove_file(&temporary);
        }
        written?;
        self.trim(&entry);
        Ok(())
    }

    /// Removes the least recently used entries (never `keep`) until the folder fits.
    fn trim(&self, keep: &Path) {
        let Ok(listing) = std::fs::read_dir(&self.dir) else { return };
        let mut entries: Vec<(SystemTime, u64, PathBuf)> = listing
            .filter_map(|entry| {
                let entry = entry.ok()?;
                let name = entry.file_name();
                if !name.to_string_lossy().ends_with(SUFFIX) {
                    return None;
                }
                let metadata = entry.metadata().ok()?;
                Some((metadata.modified().ok()?, metadata.len(), entry.path()))
            })
            .collect();
        let mut total: u64 = entries.iter().map(|(_, size, _)| size).sum();
        entries.sort();
        for (_, size, path) in entries {
            if total <= self.limit_bytes {
                break;
            }
            if path != keep && std::fs::remove_file(&path).is_ok() {
                total -= size;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn derived(seed: f32) -> Derived {
        let values = Array3::from_shape_fn((2, 3, 4), |(z, y, x)| {
            if x == 1 {
                f32::NAN
            } else {
                seed + (x + 4 * y + 12 * z) as f32
            }
        });
        Derived {
            statistics: Statistics {
                min: f64::NAN, // an all-NaN cube's: kept as null, read back as NaN
                max: f64::NAN,
                sum: 1.5,
                sum_sq: 2.5,
                finite_count: 18,
                nan_count: 6,
                infinite_count: 0,
                histogram: Some(Histogram { min: -1.0, max: 1.0, counts: vec![1, 2, 3] }),
            },
            level: Level::new(4, 2).unwrap(),
            values,
        }
    }

    fn same(a: &Derived, b: &Derived) -> bool {
        let bits = |d: &Derived| d.values.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        a.level == b.level
            && bits(a) == bits(b)
            && a.statistics.finite_count == b.statistics.finite_count
            && a.statistics.histogram == b.statistics.histogram
            && a.statistics.min.is_nan() == b.statistics.min.is_nan()
    }

    #[test]
    fn an_entry_round_trips_and_a_changed_file_misses() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("cube.fits");
        std::fs::write(&file, b"the cube").unwrap();
        let cache = DerivedCache::new(dir.path().join("cache"), 1 << 20);
        assert!(cache.load(&file).is_none(), "empty");
        let before = DerivedCache::snapshot(&file).unwrap();
        cache.store(&file, &before, &derived(0.0)).unwrap();
        assert!(same(&cache.load(&file).unwrap(), &derived(0.0)));
        // Another size: another identity, a miss; and a pass that saw the old file keeps nothing.
        std::fs::write(&file, b"the cube, changed").unwrap();
        assert!(cache.load(&file).is_none(), "a changed file misses");
        let error = cache.store(&file, &before, &derived(1.0)).unwrap_err();
        assert!(error.to_string().contains("changed while it was read"), "{error}");
        // A damaged entry is a miss, not an error.
        let now = DerivedCache::snapshot(&file).unwrap();
        cache.store(&file, &now, &derived(2.0)).unwrap();
        let entry = std::fs::read_dir(cache.dir())
            .unwrap()
            .map(|e| e.unwrap().path())
            .find(|p| !std::fs::read(p).unwrap().is_empty() && cache.entry(&now) == *p)
            .unwrap();
        let bytes = std::fs::read(&entry).unwrap();
        std::fs::write(&entry, &bytes[..bytes.len() - 3]).unwrap();
        assert!(cache.load(&file).is_none(), "truncated");
    }

    #[test]
    fn the_folder_is_trimmed_to_its_budget_oldest_first() {
        let dir = tempfile::tempdir().unwrap();
        // Room for about two entries of this size.
        let one = {
            let probe = DerivedCache::new(dir.path().join("probe"), u64::MAX);
            let file = dir.path().join("probe.fits");
            std::fs::write(&file, b"x").unwrap();
            probe.store(&file, &DerivedCache::snapshot(&file).unwrap(), &derived(0.0)).unwrap();
            std::fs::read_dir(probe.dir())
                .unwrap()
                .next()
                .unwrap()
                .unwrap()
                .metadata()
                .unwrap()
                .len()
        };
        let cache = DerivedCache::new(dir.path().join("cache"), 2 * one + one / 2);
        let files: Vec<PathBuf> = (0..3).map(|i| dir.path().join(format!("{i}.fits"))).collect();
        for (i, file) in files.iter().enumerate() {
            std::fs::write(file, format!("cube {i}")).unwrap();
            cache.store(file, &DerivedCache::snapshot(file).unwrap(), &derived(i as f32)).unwrap();
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        assert!(cache.load(&files[0]).is_none(), "the oldest went");
        assert!(cache.load(&files[1]).is_some() && cache.load(&files[2]).is_some());
    }
}
