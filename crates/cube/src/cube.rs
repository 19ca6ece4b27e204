//! [`Cube`]: one open file (or an image a host reads for it), whatever its format, seen as a
//! pyramid of bricked levels.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, OnceLock};

use ndarray::{s, Array3};
use serde::Serialize;

use crate::bricks::{Brick, BrickGrid, BrickId, SharedBrick};
use crate::cache::{BrickCache, BrickKey};
use crate::datasource::Datasource;
use crate::error::{CubeError, Result};
use crate::fits::FitsCube;
use crate::geometry::{Region, Shape3};
use crate::header::{AxesDescription, Header};
use crate::host::{HostCube, HostImage, Release};
use crate::level::{Level, LevelLadder, SumCount};
use crate::stats::{Histogram, Statistics, StatsAccumulator};

/// How much full-resolution data one step of a streaming computation (a level computed from
/// the full cube, statistics) holds at once.
pub const STREAMING_SLAB_BYTES: usize = 64 << 20;

static NEXT_CUBE_ID: AtomicU64 = AtomicU64::new(1);

/// The file formats a cube can come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Format {
    /// FITS.
    Fits,
    /// gzip-compressed FITS.
    FitsGzip,
    /// IDIA-schema HDF5.
    Hdf5,
    /// An image a host opened and reads for the plugin ([`HostImage`]).
    Host,
}

impl Format {
    /// A short name for listings.
    pub fn name(self) -> &'static str {
        match self {
            Format::Fits => "fits",
            Format::FitsGzip => "fits.gz",
            Format::Hdf5 => "hdf5",
            Format::Host => "host",
        }
    }
}

/// A level as a client sees it: its factors, its shape and its bricks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct LevelInfo {
    /// The level.
    #[serde(flatten)]
    pub level: Level,
    /// Its shape in its own voxels `[x, y, z]`.
    pub dimensions: [usize; 3],
    /// Bricks along x, y and z.
    pub bricks: [usize; 3],
    /// True when the file stores the level (otherwise it is computed on demand and cached).
    pub stored: bool,
}

/// An open cube. Cheap to share behind an `Arc`; every method takes `&self` and is safe to call
/// from several threads (file access is serialised inside the format readers).
pub struct Cube {
    id: u64,
    path: PathBuf,
    format: Format,
    source: Box<dyn Datasource>,
    shape: Shape3,
    ladder: LevelLadder,
    statistics: OnceLock<Statistics>,
    /// A level computed whole from the file ([`Cube::exact_pass`], or a cache), served from
    /// memory.
    computed_level: OnceLock<(Level, Array3<f32>)>,
    /// The brick cache's name for this cube's approximate bricks (never mixed with the exact).
    approximate_id: u64,
}

/// Which format a file is in, by its first bytes (never by its name).
pub fn detect_format(path: &Path) -> Result<Format> {
    let io_error = |cause| CubeError::Io { path: path.to_path_buf(), cause };
    if path.is_dir() {
        return Err(CubeError::UnknownFormat {
            path: path.to_path_buf(),
            reason: match folder_image_kind(path) {
                Some(kind) => format!(
                    "{kind}, which CARTA reads through casacore: open it in CARTA (the plugin gets \
                     it from CARTA's loaders by its file id), or export it as FITS for this host"
                ),
                None => "a folder, not a file".into(),
            },
        });
    }
    let mut file = std::fs::File::open(path).map_err(io_error)?;
    let mut start = [0u8; 80];
    let read = read_up_to(&mut file, &mut start).map_err(io_error)?;
    const HDF5_SIGNATURE: &[u8; 8] = b"\x89HDF\r\n\x1a\n";
    if read >= 8 && &start[..8] == HDF5_SIGNATURE {
        return Ok(Format::Hdf5);
    }
    if read >= 2 && start[..2] == [0x1f, 0x8b] {
        return Ok(Format::FitsGzip);
    }
    if read >= 9 && &start[..9] == b"SIMPLE  =" {
        return Ok(Format::Fits);
    }
    // HDF5 allows a user block before the superblock, at a power of two from 512 on.
    use std::io::{Seek, SeekFrom};
    let length = file.metadata().map_err(io_error)?.len();
    let mut offset = 512u64;
    while offset + 8 <= length {
        let mut signature = [0u8; 8];
        file.seek(SeekFrom::Start(offset)).map_err(io_error)?;
        if file.read_exact(&mut signature).is_ok() && &signature == HDF5_SIGNATURE {
            return Ok(Format::Hdf5);
        }
        offset *= 2;
    }
    let reason = if read == 0 {
        "the file is empty".to_string()
    } else if start[..read].iter().all(|b| b.is_ascii_graphic() || b.is_ascii_whitespace()) {
        let text = String::from_utf8_lossy(&start[..read.min(24)]);
        format!("it starts with the text {:?}, not a FITS header or the HDF5 signature", text)
    } else {
        format!("it starts with bytes {:02x?}, neither FITS nor HDF5", &start[..read.min(8)])
    };
    Err(CubeError::UnknownFormat { path: path.to_path_buf(), reason })
}

/// The image kinds that are folders, by the files casacore's openers look for: a CASA image
/// (a casacore table: `table.dat`, with `table.f0` data) and a MIRIAD image (`header` and
/// `image` items).
fn folder_image_kind(path: &Path) -> Option<&'static str> {
    let has = |name: &str| path.join(name).is_file();
    if has("table.dat") {
        Some("a CASA image (a casacore table folder)")
    } else if has("header") && has("image") {
        Some("a MIRIAD image folder")
    } else {
        None
    }
}

fn read_up_to(file: &mut std::fs::File, buffer: &mut [u8]) -> std::io::Result<usize> {
    let mut filled = 0;
    while filled < buffer.len() {
        match file.read(&mut buffer[filled..])? {
            0 => break,
            n => filled += n,
        }
    }
    Ok(filled)
}

impl Cube {
    /// Opens a FITS, gzip-compressed FITS or IDIA HDF5 file. Reads only headers and metadata.
    pub fn open(path: impl AsRef<Path>) -> Result<Cube> {
        let path = path.as_ref();
        let format = detect_format(path)?;
        let source = crate::datasource::open_file(path, format)?;
        let statistics = OnceLock::new();
        if let Some(stored) = source.stored_statistics() {
            let _ = statistics.set(stored);
        }
        Ok(Cube::with_source(path.to_path_buf(), format, source, statistics))
    }

    /// A cube on an image a host opened and reads ([`HostImage`]); with what ends its reads
    /// when the host closes the image. Nothing is read until levels, bricks or statistics are
    /// asked for; the derived cache never holds it (there may be no file to key it by).
    pub fn from_host(image: Arc<dyn HostImage>) -> Result<(Cube, Release)> {
        let (host, release) = HostCube::new(image)?;
        let path = PathBuf::from(&host.name);
        Ok((Cube::with_source(path, Format::Host, Box::new(host), OnceLock::new()), release))
    }

    fn with_source(
        path: PathBuf,
        format: Format,
        source: Box<dyn Datasource>,
        statistics: OnceLock<Statistics>,
    ) -> Cube {
        let shape = source.shape();
        Cube {
            id: NEXT_CUBE_ID.fetch_add(1, Ordering::Relaxed),
            path,
            format,
            source,
            shape,
            ladder: LevelLadder::for_shape(shape),
            statistics,
            computed_level: OnceLock::new(),
            approximate_id: NEXT_CUBE_ID.fetch_add(1, Ordering::Relaxed),
        }
    }

    /// Process-unique id of this open cube (the cache key).
    pub fn id(&self) -> u64 {
        self.id
    }

    /// A full-resolution box from the source's z-fastest copy (IDIA's `SwizzledData`), when it
    /// has one; `None` otherwise.
    pub(crate) fn read_spectral(&self, region: &Region) -> Option<Result<Array3<f32>>> {
        if region.is_empty() || !region.fits_in(self.shape) {
            return None;
        }
        self.source.read_spectral(region)
    }

    /// A full-resolution box as float64 (what mask labels are read as, `mask.rs`).
    pub(crate) fn read_label_values(&self, region: &Region) -> Result<Array3<f64>> {
        if !region.fits_in(self.shape) {
            return Err(CubeError::RegionOutside {
                path: self.path.clone(),
                region: *region,
                level: Level::FULL,
                shape: self.shape,
            });
        }
        self.source.read_labels(region)
    }

    /// True once the host closed the image this cube reads ([`crate::Release::release`]); a file's
    /// cube is never released.
    pub fn is_released(&self) -> bool {
        self.source.is_released()
    }

    /// The file it was opened from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Its format.
    pub fn format(&self) -> Format {
        self.format
    }

    /// Full-resolution shape.
    pub fn shape(&self) -> Shape3 {
        self.shape
    }

    /// The levels it has.
    pub fn ladder(&self) -> &LevelLadder {
        &self.ladder
    }

    /// The header cards.
    pub fn header(&self) -> &Header {
        self.source.header()
    }

    /// The axis description.
    pub fn axes(&self) -> &AxesDescription {
        self.source.axes()
    }

    /// The axis of the file (0-based, FITS order) along which the voxel grid's z runs; `None`
    /// for a 2-D image. x and y are always its first two axes.
    pub fn z_axis(&self) -> Option<usize> {
        self.source.z_axis()
    }

    /// Whether the header names its axes (a CTYPEi): without, the FITS standard's default WCS
    /// (world = pixel) would say nothing a client can show, so there is none to convert.
    fn has_world_coordinates(&self) -> bool {
        self.axes().axes.iter().any(|axis| !axis.ctype.trim().is_empty())
    }

    /// World coordinates of 0-based full-resolution voxel positions `[x, y, z]` (fractions
    /// allowed; a voxel's centre is integral), every WCS axis of the file in FITS order, the
    /// axes the grid does not serve (a Stokes axis) at the plane served. `Ok(None)`: the header
    /// has no WCS.
    pub fn voxels_to_world(&self, voxels: &[[f64; 3]]) -> Result<Option<crate::wcs::Converted>> {
        let rank = self.axes().axes.len();
        if !self.has_world_coordinates() {
            return Ok(None);
        }
        let z_axis = self.z_axis();
        let pixels: Vec<Vec<f64>> = voxels
            .iter()
            .map(|voxel| {
                // FITS counts pixels from 1; the planes not served are the first.
                let mut pixel = vec![1.0; rank];
                pixel[0] = voxel[0] + 1.0;
                pixel[1] = voxel[1] + 1.0;
                match z_axis {
                    Some(axis) => pixel[axis] = voxel[2] + 1.0,
                    // A 2-D image has one plane: z other than 0 is outside it.
                    None if voxel[2] != 0.0 => pixel[0] = f64::NAN,
                    None => {}
                }
                pixel
            })
            .collect();
        crate::wcs::convert(self.header(), rank, crate::wcs::Direction::PixelToWorld, &pixels)
            .map_err(|reason| crate::error::invalid(self.path(), format!("WCS: {reason}")))
    }

    /// The reverse of [`Cube::voxels_to_world`]: 0-based voxel positions `[x, y, z]` of world
    /// points, each with every WCS axis of the file, or with only the served ones (x, y and
    /// z's axes, in that order; the others then take their value at the plane served).
    /// `Ok(None)`: the header has no WCS.
    #[allow(clippy::type_complexity)]
    pub fn world_to_voxels(
        &self,
        world: &[Vec<f64>],
    ) -> Result<Option<(crate::wcs::Converted, Vec<std::result::Result<[f64; 3], String>>)>> {
        let rank = self.axes().axes.len();
        if !self.has_world_coordinates() {
            return Ok(None);
        }
        let z_axis = self.z_axis();
        let served: Vec<usize> = [Some(0), Some(1), z_axis].into_iter().flatten().collect();
        let invalid = |reason: String| crate::error::invalid(self.path(), format!("WCS: {reason}"));
        let needs_fill = world.iter().any(|point| point.len() != rank);
        let fill = if needs_fill && served.len() < rank {
            match self.voxels_to_world(&[[0.0; 3]])? {
                Some(origin) => origin.points.into_iter().next().and_then(|p| p.ok()),
                None => return Ok(None),
            }
        } else {
            None
        };
        let mut full = Vec::with_capacity(world.len());
        for point in world {
            if point.len() == rank {
                full.push(point.clone());
            } else if point.len() == served.len() {
                let Some(fill) = &fill else {
                    return Err(invalid("the plane served has no world coordinates".into()));
                };
                let mut whole = fill.clone();
                for (&axis, &value) in served.iter().zip(point) {
                    whole[axis] = value;
                }
                full.push(whole);
            } else {
                return Err(invalid(format!(
                    "a world point has {} values; this image has {rank} WCS axes ({} served)",
                    point.len(),
                    served.len()
                )));
            }
        }
        let Some(converted) =
            crate::wcs::convert(self.header(), rank, crate::wcs::Direction::WorldToPixel, &full)
                .map_err(invalid)?
        else {
            return Ok(None);
        };
        let voxels = converted
            .points
            .iter()
            .map(|point| {
                let pixel = point.as_ref().map_err(Clone::clone)?;
                let z = z_axis.map_or(0.0, |axis| pixel[axis] - 1.0);
                Ok([pixel[0] - 1.0, pixel[1] - 1.0, z])
            })
            .collect();
        Ok(Some((converted, voxels)))
    }

    /// Things a user should be told about how this file is served.
    pub fn notes(&self) -> &[String] {
        self.source.notes()
    }

    /// The FITS source, when the cube is one (the converter needs its BITPIX and header).
    pub fn fits(&self) -> Option<&FitsCube> {
        self.source.as_fits()
    }

    /// True when the file stores `level` (the full cube always is).
    pub fn stores(&self, level: Level) -> bool {
        self.source.stores(level)
    }

    /// Every level with its shape and brick counts, finest first.
    pub fn levels(&self) -> Vec<LevelInfo> {
        self.ladder
            .levels()
            .into_iter()
            .map(|level| {
                let grid = BrickGrid::new(level.shape(self.shape));
                LevelInfo {
                    level,
                    dimensions: grid.level_shape.to_array(),
                    bricks: grid.counts,
                    stored: self.stores(level),
                }
            })
            .collect()
    }

    /// Fails unless `level` is on this cube's ladder.
    pub fn check_level(&self, level: Level) -> Result<()> {
        if self.ladder.contains(level) {
            Ok(())
        } else {
            Err(CubeError::UnknownLevel {
                path: self.path.clone(),
                level,
                xy: self.ladder.xy.clone(),
                z: self.ladder.z.clone(),
            })
        }
    }

    /// The brick grid of `level`.
    pub fn grid(&self, level: Level) -> Result<BrickGrid> {
        self.check_level(level)?;
        Ok(BrickGrid::new(level.shape(self.shape)))
    }

    /// Bricks of `level` that a crop box in full-resolution voxels touches, in id order.
    pub fn bricks_for_crop(&self, level: Level, crop: &Region) -> Result<Vec<BrickId>> {
        let grid = self.grid(level)?;
        if !crop.fits_in(self.shape) || crop.is_empty() {
            return Err(CubeError::RegionOutside {
                path: self.path.clone(),
                region: *crop,
                level: Level::FULL,
                shape: self.shape,
            });
        }
        Ok(grid.bricks_touching(&level.region_from_full(crop)))
    }

    /// A box of `level` in that level's voxels, `[z][y][x]`. Read from the file when it stores
    /// the level; otherwise averaged from the full cube slab by slab, holding at most
    /// [`STREAMING_SLAB_BYTES`] of full-resolution data at a time.
    pub fn read_region(&self, level: Level, region: &Region) -> Result<Array3<f32>> {
        self.check_level(level)?;
        let level_shape = level.shape(self.shape);
        if !region.fits_in(level_shape) {
            return Err(CubeError::RegionOutside {
                path: self.path.clone(),
                region: *region,
                level,
                shape: level_shape,
            });
        }
        if let Some((computed, values)) = self.computed_level.get() {
            if *computed == level {
                let [x0, y0, z0] = region.start;
                let [x1, y1, z1] = region.end;
                return Ok(values.slice(s![z0..z1, y0..y1, x0..x1]).to_owned());
            }
        }
        if self.source.stores(level) {
            self.source.read_stored(level, region)
        } else {
            self.compute_region(level, region)
        }
    }

    /// As [`Cube::read_region`], from the bricks of `cache` when it holds every brick the
    /// region touches (a still drawn after its level was streamed reads nothing again, which
    /// matters most for a host's image, whose reads cost the most); otherwise read as there.
    pub fn read_region_cached(
        &self,
        level: Level,
        region: &Region,
        cache: &BrickCache,
    ) -> Result<Array3<f32>> {
        let grid = self.grid(level)?;
        let in_memory = self.computed_level.get().is_some_and(|(computed, _)| *computed == level);
        if !in_memory && region.fits_in(level.shape(self.shape)) && !region.is_empty() {
            let mut bricks = Vec::new();
            for id in grid.bricks_touching(region) {
                match cache.get(&BrickKey { cube: self.id, level, brick: id }) {
                    Some(brick) => bricks.push(brick),
                    None => return self.read_region(level, region),
                }
            }
            let mut out = Array3::<f32>::zeros(region.shape().array_dim());
            for brick in bricks {
                let part = brick.region.intersect(region);
                let within = |r: &Region, origin: &Region| {
                    s![
                        r.start[2] - origin.start[2]..r.end[2] - origin.start[2],
                        r.start[1] - origin.start[1]..r.end[1] - origin.start[1],
                        r.start[0] - origin.start[0]..r.end[0] - origin.start[0]
                    ]
                };
                out.slice_mut(within(&part, region))
                    .assign(&brick.values.slice(within(&part, &brick.region)));
            }
            return Ok(out);
        }
        self.read_region(level, region)
    }

    fn read_full(&self, region: &Region) -> Result<Array3<f32>> {
        self.source.read_stored(Level::FULL, region)
    }

    fn compute_region(&self, level: Level, region: &Region) -> Result<Array3<f32>> {
        let full = level.full_region_of(region, self.shape);
        let plane_bytes = full.shape().x * full.shape().y * std::mem::size_of::<f32>();
        let factor_z = level.z as usize;
        let planes_per_slab = planes_per_slab(plane_bytes, factor_z);
        let mut out = Array3::<f32>::zeros(region.shape().array_dim());
        let mut z = full.start[2];
        while z < full.end[2] {
            let slab_end = (z + planes_per_slab).min(full.end[2]);
            let slab = Region {
                start: [full.start[0], full.start[1], z],
                end: [full.end[0], full.end[1], slab_end],
            };
            let values = self.read_full(&slab)?;
            let means = SumCount::of_values(values.view(), level.factors()).means();
            let out_z = (z - full.start[2]) / factor_z;
            out.slice_mut(s![out_z..out_z + means.dim().0, .., ..]).assign(&means);
            z = slab_end;
        }
        Ok(out)
    }

    /// The box brick `id` of `level` covers, in the level's voxels.
    fn brick_region(&self, level: Level, id: BrickId) -> Result<Region> {
        let grid = self.grid(level)?;
        grid.region_of(id).ok_or_else(|| CubeError::UnknownBrick {
            path: self.path.clone(),
            level,
            id: id.0,
            count: grid.brick_count(),
        })
    }

    /// Reads (or computes) one brick without the cache.
    pub fn read_brick(&self, level: Level, id: BrickId) -> Result<Brick> {
        let region = self.brick_region(level, id)?;
        let values = self.read_region(level, &region)?;
        Ok(Brick { level, id, region, values })
    }

    /// One brick through `cache`.
    pub fn brick(&self, level: Level, id: BrickId, cache: &BrickCache) -> Result<SharedBrick> {
        let key = BrickKey { cube: self.id, level, brick: id };
        let brick = cache.get_or_load(key, || self.read_brick(level, id).map(Arc::new));
        self.forget_bricks_if_released(cache);
        brick
    }

    /// Drops every brick `cache` holds of this cube, approximate ones included (the host
    /// closed its image: nothing can ask for them again); returns the voxel bytes that went.
    pub fn forget_bricks(&self, cache: &BrickCache) -> usize {
        cache.forget_cube(self.id) + cache.forget_cube(self.approximate_id)
    }

    /// Voxel bytes `cache` holds of this cube, approximate bricks included.
    pub fn cached_bytes(&self, cache: &BrickCache) -> usize {
        cache.held_bytes_of(self.id) + cache.held_bytes_of(self.approximate_id)
    }

    /// A load that started before the image was released inserts its brick after the release
    /// forgot the cube's: forgotten here in turn. (Released first, then forgotten, so one of
    /// the two always sees the other.)
    fn forget_bricks_if_released(&self, cache: &BrickCache) {
        if self.is_released() {
            self.forget_bricks(cache);
        }
    }

    /// One brick of `level` approximated from one plane per output plane
    /// ([`Cube::approximate_region`]), through `cache` under a name of its own.
    pub fn approximate_brick(
        &self,
        level: Level,
        id: BrickId,
        cache: &BrickCache,
    ) -> Result<SharedBrick> {
        let key = BrickKey { cube: self.approximate_id, level, brick: id };
        let brick = cache.get_or_load(key, || {
            let region = self.brick_region(level, id)?;
            let values = self.approximate_region(level, &region)?;
            Ok(Arc::new(Brick { level, id, region, values }))
        });
        self.forget_bricks_if_released(cache);
        brick
    }

    /// The statistics when they are known without reading the whole file now: stored in it,
    /// computed before, or given by [`Cube::adopt`].
    pub fn statistics_if_known(&self) -> Option<&Statistics> {
        self.statistics.get()
    }

    /// Whether `level` comes from the file or from memory as it is (stored, or computed whole),
    /// rather than averaged brick by brick on demand.
    pub fn has_whole(&self, level: Level) -> bool {
        self.stores(level) || self.computed_level.get().is_some_and(|(l, _)| *l == level)
    }

    /// Takes statistics and a whole level computed elsewhere (a cache, a background pass).
    /// The first of each wins; later ones are the same numbers.
    pub fn adopt(&self, derived: crate::derived::Derived) {
        // The level first: once the statistics are known, the cube counts as exact.
        let _ = self.computed_level.set((derived.level, derived.values));
        let _ = self.statistics.set(derived.statistics);
    }

    /// Whole-cube statistics with a histogram: read from the file when it has them, otherwise
    /// computed once (two streaming passes over the full cube) and kept.
    pub fn statistics(&self) -> Result<&Statistics> {
        if let Some(stats) = self.statistics.get() {
            return Ok(stats);
        }
        let computed = self.compute_statistics()?;
        Ok(self.statistics.get_or_init(|| computed))
    }

    /// Boxes covering the cube, each at most [`STREAMING_SLAB_BYTES`] of float32: whole planes
    /// when a plane fits, else rows of one plane, else pieces of one row (a plane larger than
    /// the budget must not be read whole: 2-D images of 32k² exist, and a damaged header may
    /// declare far more).
    fn channel_slabs(&self) -> impl Iterator<Item = Region> {
        let shape = self.shape;
        let budget = (STREAMING_SLAB_BYTES / std::mem::size_of::<f32>()).max(1);
        let (x_step, y_step, z_step) = if shape.x * shape.y <= budget {
            (shape.x, shape.y, (budget / (shape.x * shape.y).max(1)).max(1))
        } else if shape.x <= budget {
            (shape.x, (budget / shape.x).max(1), 1)
        } else {
            (budget, 1, 1)
        };
        (0..shape.z).step_by(z_step).flat_map(move |z| {
            (0..shape.y).step_by(y_step).flat_map(move |y| {
                (0..shape.x).step_by(x_step).map(move |x| Region {
                    start: [x, y, z],
                    end: [
                        (x + x_step).min(shape.x),
                        (y + y_step).min(shape.y),
                        (z + z_step).min(shape.z),
                    ],
                })
            })
        })
    }

    fn compute_statistics(&self) -> Result<Statistics> {
        let mut totals = StatsAccumulator::default();
        for slab in self.channel_slabs() {
            let values = self.read_full(&slab)?;
            totals.add_slice(values.as_slice().expect("contiguous"));
        }
        let histogram = self.histogram_pass(self.channel_slabs(), totals.range(), |_| {})?;
        Ok(totals.finish(histogram))
    }

    /// The cube histogram over `range` (the finite values' exact range; None: there are none),
    /// from a second read of `slabs`, which cover the cube; `after_slab` is told how many are done.
    pub(crate) fn histogram_pass(
        &self,
        slabs: impl IntoIterator<Item = Region>,
        range: Option<(f32, f32)>,
        mut after_slab: impl FnMut(usize),
    ) -> Result<Option<Histogram>> {
        let Some((min, max)) = range else { return Ok(None) };
        let bins = Histogram::bin_count_for_plane(self.shape.x, self.shape.y);
        let mut histogram = Histogram::new(min as f64, max as f64, bins);
        for (done, slab) in slabs.into_iter().enumerate() {
            histogram.add_all(self.read_full(&slab)?.iter().copied());
            after_slab(done + 1);
        }
        Ok(Some(histogram))
    }
}

/// Planes per step of a streaming read that averages whole cells of `factor_z` planes (so each
/// step completes its own output planes), within [`STREAMING_SLAB_BYTES`]; one cell at least.
pub(crate) fn planes_per_slab(plane_bytes: usize, factor_z: usize) -> usize {
    ((STREAMING_SLAB_BYTES / plane_bytes.max(1)) / factor_z).max(1) * factor_z
}

impl std::fmt::Debug for Cube {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Cube")
            .field("path", &self.path)
            .field("format", &self.format)
            .field("shape", &self.shape)
            .finish()
    }
}
