//! How a service is set up: the settings every host exposes, and the one rule that checks
//! them. `Service::new` applies [`Config::validate`], so `cvol serve`, the C++ hosts (through
//! the bridge's `PluginConfig`) and any other host accept and refuse exactly the same settings.

use std::path::PathBuf;

use crate::error::{ErrorCode, ProtocolError, Result};

/// Documented limits (see `docs/protocol.md`).
#[derive(Clone, Debug)]
pub struct Limits {
    /// Largest inbound frame, bytes.
    pub max_inbound_bytes: usize,
    /// Most bricks one Volume request may produce.
    pub max_bricks_per_request: usize,
    /// Most FileList, FileSelect and Volume requests queued or running per session.
    pub max_requests_in_flight: usize,
    /// Bytes in transit or buffered by the host above which brick streams wait.
    pub send_window_bytes: usize,
    /// Most entries a FileList reply lists.
    pub max_list_entries: usize,
    /// Most samples one Image may take (pixels × samples along the longest ray, at the level
    /// drawn): a frame estimated above it is refused with `limit_exceeded`.
    pub max_frame_samples: u64,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_inbound_bytes: 1 << 20,
            max_bricks_per_request: 4096,
            max_requests_in_flight: 16,
            send_window_bytes: 8 << 20,
            max_list_entries: 10_000,
            // A 1920×1080 still of a 1024³ cube at the default step takes 7·10⁹; a 4096² one
            // of a 256³ cube at step 0.05 (minutes on a CPU), 1.5·10¹¹.
            max_frame_samples: 20_000_000_000,
        }
    }
}

/// How a service is set up.
#[derive(Clone, Debug)]
pub struct Config {
    /// The folder served.
    pub root: PathBuf,
    /// Worker threads (0: one per core, at least 8 — see `Service::new`).
    pub worker_threads: usize,
    /// Bytes of decoded bricks kept for all sessions.
    pub brick_cache_bytes: usize,
    /// Bytes of volume textures the renderer keeps on the GPU.
    pub gpu_texture_bytes: u64,
    /// Most cubes kept open for all sessions.
    pub open_cubes: usize,
    /// Whether a new session sends the root's FileList unasked (a dev server's clients rely on
    /// it; inside CARTA the stock frontend would log every frame it did not ask for).
    pub list_on_connect: bool,
    /// Which ray caster draws stills.
    pub renderer: render::RendererChoice,
    /// FITS files at least this large are opened without a full read: FileSelect answers with
    /// statistics estimated from a sample, the coarsest level is approximate, and the exact
    /// ones follow from a background pass (`FileStatus`).
    pub estimate_above_bytes: u64,
    /// The sample FileSelect reads for estimated statistics, bytes.
    pub estimate_sample_bytes: usize,
    /// Where exact statistics and coarsest levels computed from files are kept between runs
    /// (none: not kept). Never inside the served folder.
    pub derived_cache_dir: Option<PathBuf>,
    /// The most bytes that folder may hold.
    pub derived_cache_bytes: u64,
    /// The limits.
    pub limits: Limits,
}

impl Config {
    /// Defaults for serving `root`.
    pub fn new(root: impl Into<PathBuf>) -> Self {
        Self {
            root: root.into(),
            worker_threads: 0,
            brick_cache_bytes: 512 << 20,
            gpu_texture_bytes: 1 << 30,
            open_cubes: 32,
            list_on_connect: true,
            renderer: render::RendererChoice::Auto,
            estimate_above_bytes: 256 << 20,
            estimate_sample_bytes: 32 << 20,
            derived_cache_dir: None,
            derived_cache_bytes: 2 << 30,
            limits: Limits::default(),
        }
    }

    /// Sizes the caches for a host that may use `bytes` of memory in all: an eighth for the
    /// brick cache, an eighth for volume textures (on a software renderer they are host
    /// memory, and a frame holds the level it reads and its upload copy beside the texture),
    /// never more than the defaults. The rest is for frames, streams and the renderer itself.
    pub fn fit_memory(&mut self, bytes: u64) {
        let share = usize::try_from(bytes / 8).unwrap_or(usize::MAX);
        self.brick_cache_bytes = self.brick_cache_bytes.min(share);
        self.gpu_texture_bytes = self.gpu_texture_bytes.min(bytes / 8);
    }
}

/// Most worker threads a service starts: far beyond any machine's useful count, low enough that
/// a mistyped setting does not exhaust the process's threads.
pub const MAX_WORKER_THREADS: usize = 1024;

impl Config {
    /// Checks every setting: sizes and counts positive (a zero would stall every stream or
    /// refuse every request), worker threads at most [`MAX_WORKER_THREADS`] (0: one per core, at least 8).
    /// The error names the setting.
    pub fn validate(&self) -> Result<()> {
        let positive = [
            ("brick_cache_bytes", self.brick_cache_bytes as u64),
            ("gpu_texture_bytes", self.gpu_texture_bytes),
            ("open_cubes", self.open_cubes as u64),
            ("max_inbound_bytes", self.limits.max_inbound_bytes as u64),
            ("max_bricks_per_request", self.limits.max_bricks_per_request as u64),
            ("max_requests_in_flight", self.limits.max_requests_in_flight as u64),
            ("send_window_bytes", self.limits.send_window_bytes as u64),
            ("max_list_entries", self.limits.max_list_entries as u64),
            ("max_frame_samples", self.limits.max_frame_samples),
            ("estimate_sample_bytes", self.estimate_sample_bytes as u64),
            ("derived_cache_bytes", self.derived_cache_bytes),
        ];
        if let Some((name, _)) = positive.iter().find(|(_, value)| *value == 0) {
            return Err(setting(name, "must be positive"));
        }
        if let Some(dir) = &self.derived_cache_dir {
            // What the service computes is not the user's: nothing of it lands among their
            // files (where it would also be listed and served).
            let inside = |dir: &std::path::Path| {
                let root = self.root.canonicalize().unwrap_or_else(|_| self.root.clone());
                let mut probe = dir.to_path_buf();
                // The folder may not exist yet: its nearest existing ancestor decides.
                while !probe.exists() && probe.pop() {}
                probe.canonicalize().is_ok_and(|p| p.starts_with(&root))
            };
            if inside(dir) {
                return Err(setting(
                    "derived_cache_dir",
                    &format!("{} is inside the served folder", dir.display()),
                ));
            }
        }
        if self.worker_threads > MAX_WORKER_THREADS {
            return Err(setting(
                "worker_threads",
                &format!(
                    "is {}; at most {MAX_WORKER_THREADS} (0: one per core, at least 8)",
                    self.worker_threads
                ),
            ));
        }
        Ok(())
    }
}

fn setting(name: &str, problem: &str) -> ProtocolError {
    ProtocolError::new(ErrorCode::BadField, format!("setting {name} {problem}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_pass_and_each_zero_is_named() {
        let defaults = Config::new("/srv");
        defaults.validate().unwrap();
        let mut config = defaults.clone();
        config.limits.send_window_bytes = 0;
        assert_eq!(
            config.validate().unwrap_err().message,
            "setting send_window_bytes must be positive"
        );
        let mut config = defaults.clone();
        config.open_cubes = 0;
        assert!(config.validate().unwrap_err().message.contains("open_cubes"));
        let mut config = defaults;
        config.worker_threads = MAX_WORKER_THREADS + 1;
        assert!(config.validate().unwrap_err().message.contains("worker_threads is 1025"));
    }
}
