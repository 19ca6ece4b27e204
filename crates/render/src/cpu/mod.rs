//! The native CPU ray caster: what renders stills where there is no hardware GPU, which is where
//! most CARTA backends run. Mesa's software rasterisers run the wgpu shader eight lanes at a
//! time under a mask, paying for every sample a lane takes; here each ray pays only for its own
//! samples, and passes over those that cannot show one half-cell at a time (`cells.rs`), so a
//! threshold near the noise — where 4³ blocks find nothing to skip — costs a bit test per
//! invisible sample (eight in one gather) instead of a trilinear fetch. `setup.rs` sets rays and
//! samples up, `march.rs` marches them, `simd.rs` holds the vector instructions, `fill.rs` fills
//! a magnified view's uniform stretches from coarser grid points instead of tracing them (the
//! one part that is not exact), `schedule.rs` shares the threads between frames in tiles and
//! stops cancelled ones.
//!
//! The semantics are the shader's (and so the reference's): the same rays, jitter, NaN rule,
//! step-corrected lookup table and early termination. Volumes are kept between frames within a
//! byte budget (the workspace's one cache rule, `crates/cache`); there is no texture limit. A
//! progressive request's preview is its frame's own pixels of even column and row
//! ([`Pixels::Preview`]), which the frame then takes instead of drawing them again
//! ([`Pixels::Rest`]).

mod cells;
mod fill;
mod march;
mod schedule;
mod setup;
mod simd;

use std::sync::{Arc, OnceLock};

use cache::ByteLru;
use parking_lot::{Mutex, MutexGuard};
use std::time::Instant;

use crate::error::{RenderError, Result};
use crate::frame::{Frame, Timings, VolumeKey};
use crate::geometry::world_step;
use crate::lut::lookup_table;
use crate::request::{Pixels, RenderMode, Scene};
use crate::skip::BlockRanges;
use crate::volume::LevelVolume;

use cells::{CellBits, MipKeys};
use march::{MipTests, RayCaster, Skipping};
pub use schedule::{stop_all, Cancel};
use schedule::{Scheduler, Stopped};

/// Edge of a tile in pixels: the piece of a frame between two looks at its cancel flag and the
/// unit in which frames take turns. 32² tiles cost nothing measurable against 256² ones (see
/// docs/benchmarks.md) and keep a cancelled frame's last piece under a millisecond.
/// `CVOL_CPU_TILE` overrides it, to measure that.
pub const TILE: u32 = 32;

fn tile_edge() -> u32 {
    std::env::var("CVOL_CPU_TILE")
        .ok()
        .and_then(|v| v.parse().ok())
        .filter(|&t| t > 0)
        .unwrap_or(TILE)
}

/// One level's voxels over a box, with what skipping reads.
pub(crate) struct Prepared {
    /// Values `[z][y][x]`, x fastest; NaN for blanks.
    values: Vec<f32>,
    /// Voxels along x, y, z.
    dims: [usize; 3],
    /// The largest index along each axis, as f32 (where positions are clamped).
    last: [f32; 3],
    factors: [u32; 3],
    origin: [usize; 3],
    ranges: BlockRanges,
    /// For composite frames: the visible cells and the block distance field, for the last
    /// visible range asked (by its bits).
    composite: Mutex<Option<(CompositeKey, CompositeCells)>>,
    /// For MIP frames: the cells' and spans' maxima (made on the first MIP frame).
    mip: OnceLock<MipKeys>,
    /// For isosurface frames: each cell's band among the last levels asked (by their bits).
    iso: Mutex<Option<(IsoKey, Arc<Vec<u8>>)>>,
}

type CompositeKey = Option<(u64, u64)>;
/// The sorted levels' bits.
type IsoKey = Vec<u64>;
/// The half-cell bits and the block distance field of one visible range.
type CompositeCells = Arc<(CellBits, Vec<u32>)>;

impl Prepared {
    fn new(volume: &LevelVolume) -> Prepared {
        let (nz, ny, nx) = volume.values.dim();
        let standard = volume.values.as_standard_layout();
        let values = standard.as_slice().expect("standard layout").to_vec();
        Prepared {
            ranges: BlockRanges::of(volume.values),
            values,
            dims: [nx, ny, nz],
            last: [(nx - 1) as f32, (ny - 1) as f32, (nz - 1) as f32],
            factors: volume.factors,
            origin: volume.origin,
            composite: Mutex::new(None),
            mip: OnceLock::new(),
            iso: Mutex::new(None),
        }
    }

    /// Per cell (indexed as its first corner) the band its eight corners all lie in among
    /// `levels` — how many levels are at most their values — or [`cells::STRADDLES`] where
    /// they do not (a level crosses the cell, or a corner is blank): two samples in cells of
    /// one band are on the same side of every level, so no crossing lies between them.
    fn iso_bands(&self, levels: &[f64]) -> Arc<Vec<u8>> {
        let key: Vec<u64> = levels.iter().map(|l| l.to_bits()).collect();
        let mut kept = self.iso.lock();
        if let Some((kept_key, bands)) = kept.as_ref() {
            if *kept_key == key {
                return Arc::clone(bands);
            }
        }
        let bands = Arc::new(cells::iso_bands(&self.values, self.dims, levels));
        *kept = Some((key, Arc::clone(&bands)));
        bands
    }

    /// Bytes held: values, block ranges and the cells of both modes (counted before they are
    /// made, so that the cache never outgrows its budget when they are).
    fn bytes(&self) -> u64 {
        CpuRenderer::bytes_for(self.dims).unwrap_or(u64::MAX)
    }

    fn composite_cells(&self, visible: Option<(f64, f64)>) -> CompositeCells {
        let key = visible.map(|(low, high)| (low.to_bits(), high.to_bits()));
        let mut kept = self.composite.lock();
        if let Some((kept_key, cells)) = kept.as_ref() {
            if *kept_key == key {
                return Arc::clone(cells);
            }
        }
        let cells = Arc::new((
            cells::visible_cells(&self.values, self.dims, visible),
            self.ranges.empty_distance(visible),
        ));
        *kept = Some((key, Arc::clone(&cells)));
        cells
    }

    fn mip_cells(&self) -> &MipKeys {
        self.mip.get_or_init(|| cells::cell_maxima(&self.values, self.dims))
    }
}

/// Prepared volumes, by the key of the level and box they hold, sized by [`Prepared::bytes`].
type Cache = ByteLru<VolumeKey, Arc<Prepared>>;

/// The process's CPU renderer.
pub struct CpuRenderer {
    cache: Mutex<Cache>,
    scheduler: Arc<Scheduler>,
}

static SHARED: OnceLock<Arc<CpuRenderer>> = OnceLock::new();

impl CpuRenderer {
    /// The process's CPU renderer: one drawing thread per core, a 1 GiB volume budget.
    pub fn shared() -> Arc<CpuRenderer> {
        SHARED
            .get_or_init(|| {
                let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
                Arc::new(CpuRenderer::new(1 << 30, threads))
            })
            .clone()
    }

    /// A renderer with its own `threads` drawing threads, keeping at most `budget` bytes of
    /// prepared volumes (a volume larger than that is drawn but not kept).
    pub fn new(budget: u64, threads: usize) -> CpuRenderer {
        CpuRenderer { cache: Mutex::new(Cache::new(budget)), scheduler: Scheduler::start(threads) }
    }

    fn cache(&self) -> MutexGuard<'_, Cache> {
        self.cache.lock()
    }

    /// Keeps at most `bytes` of prepared volumes from now on.
    pub fn set_budget(&self, bytes: u64) {
        self.cache().set_budget(bytes);
    }

    /// Drops every prepared volume of the data `data` (its owner closed it); returns the bytes.
    pub fn forget(&self, data: u64) -> u64 {
        self.cache().remove_where(|key| key.data == data).1
    }

    /// Bytes of prepared volumes held of the data `data`.
    pub fn cached_bytes_of(&self, data: u64) -> u64 {
        self.cache().held_where(|key| key.data == data)
    }

    /// The process's CPU renderer, when something made it.
    pub(crate) fn shared_if_made() -> Option<Arc<CpuRenderer>> {
        SHARED.get().cloned()
    }

    /// Bytes a volume of `dims` voxels holds once prepared: per voxel its value (4), the
    /// composite half-cell bits (8 bits per cell: 1), a MIP cell entry and span key (4 + 2)
    /// and an iso band (1), and per 4³ block its range and distance (12).
    pub fn bytes_for(dims: [usize; 3]) -> Option<u64> {
        let voxels = dims.iter().try_fold(1u64, |n, &d| n.checked_mul(d as u64))?;
        // Values 4, composite bits and cell keys 2, MIP keys 6, iso bands 1 (per voxel).
        voxels.checked_mul(13)?.checked_add(voxels / 64 * 12 + 4096)
    }

    /// True when a volume of `dims` voxels fits the budget: there is no texture limit.
    pub fn can_hold(&self, dims: [usize; 3]) -> bool {
        let budget = self.cache().budget();
        Self::bytes_for(dims).is_some_and(|bytes| bytes <= budget)
    }

    /// Renders `scene` from the volume cached under `key`, or `None` when it is not cached.
    pub fn render_cached(
        &self,
        scene: &Scene,
        key: VolumeKey,
        cancel: &Cancel,
    ) -> Result<Option<(Frame, Timings)>> {
        let Some(prepared) = self.cache().get(&key).cloned() else {
            return Ok(None);
        };
        self.draw(scene, &prepared, Timings::default(), cancel).map(Some)
    }

    /// Renders `scene` from `volume`, kept under `key` when given.
    pub fn render(
        &self,
        scene: &Scene,
        volume: &LevelVolume,
        key: Option<VolumeKey>,
        cancel: &Cancel,
    ) -> Result<(Frame, Timings)> {
        let cached = key.and_then(|key| self.cache().get(&key).cloned());
        let mut timings = Timings::default();
        let prepared = match cached {
            Some(prepared) => prepared,
            None => {
                let started = Instant::now();
                let prepared = Arc::new(Prepared::new(volume));
                timings.upload = started.elapsed();
                if let Some(key) = key {
                    let bytes = prepared.bytes();
                    self.cache().insert(key, Arc::clone(&prepared), bytes);
                }
                prepared
            }
        };
        self.draw(scene, &prepared, timings, cancel)
    }

    fn draw(
        &self,
        scene: &Scene,
        prepared: &Arc<Prepared>,
        mut timings: Timings,
        cancel: &Cancel,
    ) -> Result<(Frame, Timings)> {
        let started = Instant::now();
        let volume = LevelVolume {
            values: ndarray::ArrayView3::from_shape(
                (prepared.dims[2], prepared.dims[1], prepared.dims[0]),
                &prepared.values,
            )
            .expect("the prepared values have their dims"),
            factors: prepared.factors,
            origin: prepared.origin,
        };
        let mask = crate::labels::MaskShading::of(scene, prepared.dims)?;
        if crate::plane::is_plane(scene) {
            let frame = crate::plane::draw(&scene.unshared(), &volume, mask.as_ref());
            timings.render = started.elapsed();
            return Ok((frame, timings));
        }
        let step = world_step(scene, &volume);
        let lut = Arc::new(lookup_table(scene, step));
        // What skipping reads, made (or found) before the tiles start.
        let composite = match scene.mode {
            RenderMode::Composite => Some(prepared.composite_cells(scene.transfer.visible_range())),
            RenderMode::Iso => Some(prepared.composite_cells(crate::iso::reaching(scene))),
            RenderMode::Mip => {
                prepared.mip_cells();
                None
            }
        };
        let transparent_up_to =
            scene.transfer.visible_range().map_or(f32::INFINITY, |(low, _)| low as f32);
        let (width, height) = scene.pixels.frame_size(scene.width, scene.height);
        if let Pixels::Rest(preview) = &scene.pixels {
            let wanted = Pixels::Preview.frame_size(scene.width, scene.height);
            if (preview.width, preview.height) != wanted || (scene.depth && preview.depth.is_none())
            {
                return Err(RenderError::Request(format!(
                    "the preview to finish is {}×{}{}: a {}×{} frame's is {}×{}{}",
                    preview.width,
                    preview.height,
                    if preview.depth.is_some() { " with depth" } else { "" },
                    scene.width,
                    scene.height,
                    wanted.0,
                    wanted.1,
                    if scene.depth { " with depth" } else { "" },
                )));
            }
        }
        let tile_edge = tile_edge();
        let simd = simd::simd_available();
        let mip_tests = MipTests::asked();
        let fill = fill::plan(scene, prepared.factors, tile_edge);
        let (columns, rows) = (width.div_ceil(tile_edge), height.div_ceil(tile_edge));
        let tiles = (columns * rows) as usize;
        let iso_bands = scene.iso.as_ref().map(|levels| {
            let mut values: Vec<f64> = levels.iter().map(|l| l.value).collect();
            values.sort_by(f64::total_cmp);
            prepared.iso_bands(&values)
        });
        let shared =
            (Arc::new(scene.clone()), Arc::clone(prepared), lut, composite, mask, iso_bands);
        let work = Box::new(move |tile: usize| {
            let (scene, prepared, lut, composite, mask, iso_bands) = &shared;
            let skipping = match (composite, scene.mode) {
                (Some(cells), RenderMode::Iso) => Skipping::Iso {
                    distance: &cells.1,
                    levels: scene.iso.as_deref().unwrap_or_default(),
                    bands: iso_bands.as_deref().expect("made for iso frames"),
                },
                (Some(cells), _) => Skipping::Composite { distance: &cells.1, cells: &cells.0 },
                (None, _) => Skipping::Mip {
                    cells: prepared.mip_cells(),
                    tests: mip_tests,
                    transparent_up_to,
                },
            };
            let caster = RayCaster::new(scene, prepared, skipping, lut, step, simd, mask.as_ref());
            let (x0, y0) =
                ((tile as u32 % columns) * tile_edge, (tile as u32 / columns) * tile_edge);
            let (x1, y1) = ((x0 + tile_edge).min(width), (y0 + tile_edge).min(height));
            if let Some(fill) = &fill {
                return fill.tile(&caster, x0..x1, y0..y1);
            }
            caster.tile(x0..x1, y0..y1)
        });
        let pieces = self.scheduler.run(tiles, work, cancel).map_err(|stopped| match stopped {
            Stopped::Cancelled => RenderError::Cancelled,
            Stopped::Panicked(text) => RenderError::Cpu(format!("a tile panicked: {text}")),
        })?;
        let (frame_width, frame_height) = (width, height);
        let width = width as usize;
        let mut rgba = vec![0u8; width * height as usize * 4];
        let mut depth = vec![f32::INFINITY; if scene.depth { width * height as usize } else { 0 }];
        for (tile, piece) in pieces.iter().enumerate() {
            let (x0, y0) =
                ((tile as u32 % columns) * tile_edge, (tile as u32 / columns) * tile_edge);
            let tile_width = ((x0 + tile_edge).min(frame_width) - x0) as usize;
            for (line, row) in piece.rgba.chunks_exact(tile_width * 4).zip(y0 as usize..) {
                rgba[(row * width + x0 as usize) * 4..][..tile_width * 4].copy_from_slice(line);
            }
            if scene.depth {
                for (line, row) in piece.depth.chunks_exact(tile_width).zip(y0 as usize..) {
                    depth[row * width + x0 as usize..][..tile_width].copy_from_slice(line);
                }
            }
        }
        timings.render = started.elapsed();
        let depth = scene.depth.then_some(depth);
        Ok((Frame { width: frame_width, height: frame_height, rgba, depth }, timings))
    }

    /// Drawing threads.
    pub fn threads(&self) -> usize {
        self.scheduler.threads
    }
}
