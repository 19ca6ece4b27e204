//! The service: what a host creates once and every session shares — the served root, the
//! worker pool, the brick cache, the open cubes (reopened when their file changes), the big-cube
//! estimates and the renderer. It knows nothing of sessions: `session/` holds a service, the
//! handlers (`handlers/`) read from one.

use cache::ByteLru;
use cube::{BrickCache, Cube};
use render::{Renderer, RendererChoice};
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, OnceLock};

use parking_lot::Mutex;

use crate::config::{Config, Limits};
use crate::error::{ErrorCode, ProtocolError, Result};
use crate::files::ServedRoot;
use crate::workers::Workers;

/// How long a host waits at exit for the jobs under way (see [`Service::shutdown`]): longer
/// than the slowest frame a software renderer draws within the limits, shorter than the 15 s
/// a supervisor (and the conformance suite) gives a host to exit after SIGTERM.
pub const SHUTDOWN_WAIT: std::time::Duration = std::time::Duration::from_secs(10);

/// What every session shares: the root, the pool, read-only caches and the renderer.
pub struct Service {
    pub(crate) root: ServedRoot,
    pub(crate) limits: Limits,
    pub(crate) pool: Workers,
    pub(crate) bricks: BrickCache,
    cubes: Mutex<OpenCubes>,
    renderer: OnceLock<std::result::Result<Renderer, String>>,
    renderer_choice: RendererChoice,
    next_session: AtomicU64,
    gpu_texture_bytes: u64,
    list_on_connect: bool,
    pub(crate) estimates: crate::estimates::Estimates,
    /// Test-only fault injection: the request type whose handler panics.
    #[cfg(test)]
    pub(crate) panic_in: Mutex<Option<&'static str>>,
}

/// The cubes open, by path, each counted as one against `Config::open_cubes`.
type OpenCubes = ByteLru<PathBuf, OpenCube>;

struct OpenCube {
    cube: Arc<Cube>,
    identity: Option<FileIdentity>,
}

/// What tells one file from another under the same name: a file replaced (renamed over),
/// rewritten or truncated since it was opened is opened again, not served from the old handle.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct FileIdentity {
    device: u64,
    inode: u64,
    length: u64,
    modified: Option<std::time::SystemTime>,
}

impl FileIdentity {
    fn of(path: &std::path::Path) -> Option<FileIdentity> {
        use std::os::unix::fs::MetadataExt;
        let metadata = std::fs::metadata(path).ok()?;
        Some(FileIdentity {
            device: metadata.dev(),
            inode: metadata.ino(),
            length: metadata.len(),
            modified: metadata.modified().ok(),
        })
    }
}

impl Service {
    /// A service for `config`.
    pub fn new(config: Config) -> Result<Arc<Service>> {
        config.validate()?;
        let root = ServedRoot::new(&config.root).map_err(|error| {
            ProtocolError::new(
                ErrorCode::UnknownFile,
                format!("served folder {}: {error}", config.root.display()),
            )
        })?;
        let threads = if config.worker_threads == 0 {
            // At least eight: a session's frame holds a worker while it waits for the
            // renderer's threads, and sessions' frames must be able to draw side by side
            // (the renderer interleaves them). A waiting worker costs its stack only, so
            // eight are cheap on a 2-core node too.
            std::thread::available_parallelism().map_or(2, |n| n.get()).max(8)
        } else {
            config.worker_threads
        };
        crate::guard::install_panic_log();
        // Rayon's global pool runs the jobs' parallel loops; its threads block the stop
        // signals like the workers (fails harmlessly when something built it already).
        // Named, so that a host's operator can tell them from the host's own threads.
        let _ = rayon::ThreadPoolBuilder::new()
            .thread_name(|index| format!("cvol-rayon-{index}"))
            .start_handler(|_| crate::workers::block_stop_signals())
            .build_global();
        #[cfg(feature = "deadlock-detection")]
        crate::deadlock::watch();
        let pool = Workers::new(threads)
            .map_err(|error| ProtocolError::new(ErrorCode::Internal, error.to_string()))?;
        tracing::info!(root = %root.path().display(), threads, "service ready");
        let estimates = crate::estimates::Estimates::new(&config);
        Ok(Arc::new(Service {
            root,
            limits: config.limits,
            pool,
            bricks: BrickCache::new(config.brick_cache_bytes),
            cubes: Mutex::new(OpenCubes::new(config.open_cubes.max(1) as u64)),
            renderer: OnceLock::new(),
            renderer_choice: config.renderer,
            next_session: AtomicU64::new(1),
            gpu_texture_bytes: config.gpu_texture_bytes,
            list_on_connect: config.list_on_connect,
            estimates,
            #[cfg(test)]
            panic_in: Mutex::new(None),
        }))
    }

    /// The served root.
    pub fn root(&self) -> &ServedRoot {
        &self.root
    }

    /// The limits in force.
    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// The brick cache shared by all sessions.
    pub fn brick_cache(&self) -> &BrickCache {
        &self.bricks
    }

    /// Stops taking work and waits up to `wait` for the jobs under way to end; true when they
    /// all did. Close the sessions first, so that their jobs return at once. A host calls this
    /// before it exits: the process's exit handlers (Mesa's and LLVM's among them) must not
    /// run while a worker is still inside the renderer.
    pub fn shutdown(&self, wait: std::time::Duration) -> bool {
        let ended = self.pool.shutdown(wait);
        if !ended {
            tracing::warn!(?wait, "worker jobs still running at shutdown");
        }
        ended
    }

    /// Whether a new session gets the root's FileList unasked.
    pub(crate) fn list_on_connect(&self) -> bool {
        self.list_on_connect
    }

    /// The id of the next session opened (unique within the service), for logs.
    pub(crate) fn next_session_id(&self) -> u64 {
        self.next_session.fetch_add(1, Ordering::Relaxed)
    }

    pub(crate) fn renderer(&self) -> Result<Renderer> {
        self.renderer
            .get_or_init(|| {
                let renderer = Renderer::shared(self.renderer_choice, self.gpu_texture_bytes)
                    .map_err(|e| e.to_string())?;
                tracing::info!(renderer = %renderer.name(), "renderer ready");
                Ok(renderer)
            })
            .clone()
            .map_err(|error| ProtocolError::new(ErrorCode::RenderFailed, error))
    }

    /// Drops the renderer's volumes of the cube with id `cube` (none when no still was ever
    /// asked for); returns the bytes that went.
    pub(crate) fn forget_rendered(&self, cube: u64) -> u64 {
        match self.renderer.get() {
            Some(Ok(renderer)) => renderer.forget(cube),
            _ => 0,
        }
    }

    /// Bytes kept of the cube with id `cube`: its bricks in the brick cache and the renderer's
    /// prepared volumes or textures (what a host's CLOSE_FILE must free).
    pub fn cached_bytes_of(&self, cube: &Cube) -> u64 {
        let rendered = match self.renderer.get() {
            Some(Ok(renderer)) => renderer.cached_bytes_of(cube.id()),
            _ => 0,
        };
        cube.cached_bytes(&self.bricks) as u64 + rendered
    }

    pub(crate) fn open_cube(&self, path: &std::path::Path) -> Result<Arc<Cube>> {
        let identity = FileIdentity::of(path);
        {
            let mut cubes = self.cubes.lock();
            match cubes.get(&path.to_path_buf()) {
                Some(entry) if entry.identity == identity => return Ok(Arc::clone(&entry.cube)),
                Some(_) => {
                    tracing::info!(file = %path.display(), "the file changed since it was opened; opening it again");
                    cubes.remove(&path.to_path_buf());
                }
                None => {}
            }
        }
        // Opened outside the lock: a slow open must not hold up other sessions.
        let cube = Arc::new(Cube::open(path)?);
        let mut cubes = self.cubes.lock();
        // Another session may have opened the same file meanwhile: one handle serves both.
        if let Some(entry) = cubes.get(&path.to_path_buf()) {
            if entry.identity == identity {
                return Ok(Arc::clone(&entry.cube));
            }
        }
        cubes.insert(path.to_path_buf(), OpenCube { cube: Arc::clone(&cube), identity }, 1);
        Ok(cube)
    }
}
