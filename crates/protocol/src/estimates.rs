//! Big cubes without waiting: FileSelect of a FITS file at least `estimate_above_bytes` large
//! answers with statistics estimated from a sample of planes, its coarsest level streams
//! approximated from one plane per slab, and one background pass per cube reads the whole file
//! for the exact ones, which the derived cache keeps for the next open. An image a host
//! registered (CARTA's OPEN_FILE) of that many bytes of values is treated the same, read through
//! the host, without the derived cache (it may have no file, and the host's image may change
//! under the same name). `FileStatus` says how far the pass is; the reply after it is done
//! carries the exact statistics.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use parking_lot::Mutex;

use cube::{Cube, DerivedCache, Level};

use crate::config::Config;
use crate::error::Result;
use crate::messages::{self, EstimateDescription, StatisticsDescription};

/// The service's settings and state for big cubes: when to estimate, the background passes,
/// the derived cache.
pub(crate) struct Estimates {
    above_bytes: u64,
    sample_bytes: usize,
    pub(crate) derived: Option<DerivedCache>,
    /// Passes under way, done or failed, by cube id.
    passes: Mutex<HashMap<u64, PassSlot>>,
}

/// A cube's pass, once its FileSelect has estimated (empty while it does).
type PassSlot = Arc<Mutex<Option<Arc<ExactPass>>>>;

/// One cube's background pass, and the estimates that stand until it is done.
pub(crate) struct ExactPass {
    pub(crate) statistics: cube::Statistics,
    pub(crate) estimate: cube::Estimate,
    /// Progress 0–1, as f64 bits.
    progress: AtomicU64,
    failed: Mutex<Option<String>>,
}

impl ExactPass {
    pub(crate) fn progress(&self) -> f64 {
        f64::from_bits(self.progress.load(Ordering::Relaxed))
    }

    pub(crate) fn failure(&self) -> Option<String> {
        self.failed.lock().clone()
    }
}

impl Estimates {
    pub(crate) fn new(config: &Config) -> Estimates {
        Estimates {
            above_bytes: config.estimate_above_bytes,
            sample_bytes: config.estimate_sample_bytes,
            derived: config
                .derived_cache_dir
                .as_ref()
                .map(|dir| DerivedCache::new(dir, config.derived_cache_bytes)),
            passes: Mutex::new(HashMap::new()),
        }
    }

    /// The statistics to describe `cube` with now: exact when known (stored, computed, in the
    /// cache) or cheap to compute (a small file); else estimates, with the background pass
    /// started (once per cube) and returned.
    pub(crate) fn statistics_for(
        &self,
        cube: &Arc<Cube>,
        path: &Path,
    ) -> Result<(cube::Statistics, Option<Arc<ExactPass>>)> {
        if let Some(known) = cube.statistics_if_known() {
            return Ok((known.clone(), None));
        }
        if let Some(derived) = self.derived.as_ref().and_then(|cache| cache.load(path)) {
            if derived.level == cube.ladder().coarsest() {
                tracing::info!(file = %path.display(), "statistics and coarsest level from the cache");
                cube.adopt(derived);
                return Ok((cube.statistics()?.clone(), None));
            }
        }
        let size = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
        if cube.format() != cube::Format::Fits || size < self.above_bytes {
            return Ok((cube.statistics()?.clone(), None));
        }
        self.estimate(cube, Some(path))
    }

    /// The same for an image a host registered: estimates when its values take at least
    /// `estimate_above_bytes`; else exact, from reads that make its coarsest level too (kept
    /// with the cube: a read through the host costs more than the plugin's own, and the
    /// coarsest level is what every viewer streams first and draws its first stills from).
    pub(crate) fn statistics_for_host(
        &self,
        cube: &Arc<Cube>,
    ) -> Result<(cube::Statistics, Option<Arc<ExactPass>>)> {
        if let Some(known) = cube.statistics_if_known() {
            return Ok((known.clone(), None));
        }
        let bytes = cube.shape().voxel_count() as u64 * std::mem::size_of::<f32>() as u64;
        if bytes < self.above_bytes {
            let level = cube.ladder().coarsest();
            let (values, statistics) = cube.exact_pass(level, &|_| {})?;
            cube.adopt(cube::Derived { statistics, level, values });
            return Ok((cube.statistics()?.clone(), None));
        }
        self.estimate(cube, None)
    }

    /// The host released the image `cube` read: its pass is forgotten (a pass under way ends at
    /// its next read, which the release refuses).
    pub(crate) fn forget(&self, cube: &Cube) {
        self.passes.lock().remove(&cube.id());
    }

    /// Estimates from a sample, and the background pass started once per cube; `path` names
    /// the file whose exact numbers the derived cache keeps.
    fn estimate(
        &self,
        cube: &Arc<Cube>,
        path: Option<&Path>,
    ) -> Result<(cube::Statistics, Option<Arc<ExactPass>>)> {
        // The map's lock only finds the cube's slot; the slot's lock is held while its sample
        // is read, so that FileSelects of other cubes do not wait for this one's disk.
        let slot = Arc::clone(self.passes.lock().entry(cube.id()).or_default());
        let pass = {
            let mut slot = slot.lock();
            match &*slot {
                Some(pass) => Arc::clone(pass),
                None => {
                    let (statistics, estimate) = cube.estimate_statistics(self.sample_bytes)?;
                    let pass = Arc::new(ExactPass {
                        statistics,
                        estimate,
                        progress: AtomicU64::new(0f64.to_bits()),
                        failed: Mutex::new(None),
                    });
                    *slot = Some(Arc::clone(&pass));
                    self.start(Arc::clone(cube), path.map(Path::to_path_buf), Arc::clone(&pass));
                    pass
                }
            }
        };
        Ok((pass.statistics.clone(), Some(pass)))
    }

    /// The pass under way for `cube`, if one is.
    pub(crate) fn pass_of(&self, cube: &Cube) -> Option<Arc<ExactPass>> {
        let slot = self.passes.lock().get(&cube.id()).cloned()?;
        let pass = slot.lock().clone();
        pass
    }

    fn start(&self, cube: Arc<Cube>, path: Option<PathBuf>, pass: Arc<ExactPass>) {
        let derived = path.as_ref().and(self.derived.clone());
        let name = cube.path().to_path_buf();
        let unstarted = Arc::clone(&pass);
        // Its own thread, not a worker: a pass takes as long as reading the file, and the
        // workers serve every session's requests meanwhile.
        let spawned = std::thread::Builder::new().name("cvol-exact-pass".into()).spawn(move || {
            crate::workers::block_stop_signals();
            let level = cube.ladder().coarsest();
            let started = std::time::Instant::now();
            let before = path.as_deref().and_then(DerivedCache::snapshot);
            let report = |fraction: f64| pass.progress.store(fraction.to_bits(), Ordering::Relaxed);
            match cube.exact_pass(level, &report) {
                Ok((values, statistics)) => {
                    let computed = cube::Derived { statistics, level, values };
                    if let (Some(cache), Some(path), Some(before)) = (&derived, &path, &before) {
                        if let Err(error) = cache.store(path, before, &computed) {
                            tracing::warn!(file = %path.display(), cache = %cache.dir().display(), %error, "could not keep the exact statistics");
                        }
                    }
                    cube.adopt(computed);
                    tracing::info!(file = %name.display(), seconds = started.elapsed().as_secs_f64(), "exact statistics and coarsest level computed");
                }
                Err(error) => {
                    tracing::warn!(file = %name.display(), %error, "the exact pass failed; estimates stay");
                    *pass.failed.lock() = Some(error.to_string());
                }
            }
        });
        if let Err(error) = spawned {
            tracing::warn!(%error, "could not start the exact pass");
            *unstarted.failed.lock() = Some(format!("could not start the exact pass: {error}"));
        }
    }
}

/// Whether `level` of `cube` is served approximate now.
pub(crate) fn is_approximate(cube: &Cube, pass: Option<&ExactPass>, level: Level) -> bool {
    pass.is_some() && level == cube.ladder().coarsest() && !cube.has_whole(level)
}

/// Statistics as the messages describe them.
pub(crate) fn describe(
    stats: &cube::Statistics,
    estimate: Option<&cube::Estimate>,
) -> StatisticsDescription {
    let finite = |v: f64| v.is_finite().then_some(v);
    let noise_sigma = stats.histogram.as_ref().and_then(crate::noise::histogram_noise_sigma);
    let estimated = estimate.map(|e| {
        // The histogram's bins blur the σ it gives: counts spread linearly across each bin
        // put a median within about (width/σ)²/8 of σ (the error of linear interpolation of
        // a smooth distribution), beside the planes' spread.
        let binning = match (&stats.histogram, noise_sigma) {
            (Some(h), Some(sigma)) if sigma > 0.0 && !h.counts.is_empty() => {
                Some(((h.max - h.min) / h.counts.len() as f64 / sigma).powi(2) / 8.0)
            }
            _ => None,
        };
        let noise_sigma_relative_error = match (e.plane_sigma_relative_error, binning) {
            (None, None) => None,
            (a, b) => Some(a.unwrap_or(0.0).hypot(b.unwrap_or(0.0))),
        };
        EstimateDescription {
            planes: e.planes,
            of_planes: e.of_planes,
            voxels: e.voxels,
            noise_sigma_relative_error,
        }
    });
    StatisticsDescription {
        min: finite(stats.min),
        max: finite(stats.max),
        mean: finite(stats.mean()),
        std_dev: finite(stats.std_dev()),
        noise_sigma,
        finite_count: stats.finite_count,
        nan_count: stats.nan_count,
        infinite_count: stats.infinite_count,
        histogram: stats.histogram.clone(),
        estimated,
    }
}

/// The levels as the messages describe them.
pub(crate) fn levels(cube: &Cube, pass: Option<&ExactPass>) -> Vec<messages::LevelDescription> {
    cube.levels()
        .into_iter()
        .map(|info| messages::LevelDescription {
            xy: info.level.xy,
            z: info.level.z,
            dimensions: info.dimensions,
            bricks: info.bricks,
            stored: info.stored,
            approximate: is_approximate(cube, pass, info.level),
        })
        .collect()
}
