//! IDIA-schema HDF5 cubes (what fits2idia writes and CARTA reads), plus this project's 3-D
//! pyramid group when the file was written by `cvol convert`.
//!
//! Layout read here (HDF5 dimensions slowest first):
//! - `/0` carries the FITS header as attributes.
//! - `/0/DATA`: float, rank 2 `(y, x)`, 3 `(z, y, x)` or 4 `(stokes, z, y, x)`.
//! - `/0/Statistics/XYZ/{MIN,MAX,SUM,SUM_SQ,NAN_COUNT,HISTOGRAM}`: whole-cube statistics, a
//!   leading Stokes axis in 4-D files.
//! - `/0/MipMaps/DATA/DATA_XY_<m>`: XY-only NaN-ignoring means, i.e. levels `(m, 1)`.
//! - `/0/Pyramid3D/XY_<a>_Z_<b>`: every other level of the 3-D pyramid, `(z, y, x)` float32,
//!   chunked by 64³ bricks (see `docs/architecture.md`).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use hdf5::types::{FloatSize, IntSize, TypeDescriptor, VarLenAscii, VarLenUnicode};
use ndarray::{s, Array3, Axis, Ix2, Ix3};

use crate::datasource::Datasource;
use crate::error::{invalid, Hdf5Context, Result};
use crate::geometry::{Region, Shape3};
use crate::header::{AxesDescription, Header, HeaderValue};
use crate::level::Level;
use crate::stats::{Histogram, Statistics};

/// Name of the group holding the 3-D pyramid.
pub const PYRAMID_GROUP: &str = "Pyramid3D";
/// Version of the pyramid layout, stored as the group's `LAYOUT_VERSION` attribute.
pub const PYRAMID_LAYOUT_VERSION: i64 = 1;

/// An open IDIA HDF5 cube.
pub struct IdiaCube {
    path: PathBuf,
    data: hdf5::Dataset,
    rank: usize,
    /// The header from the attributes of `/0`.
    pub header: Header,
    /// The shape served.
    pub shape: Shape3,
    /// Axis description in FITS order.
    pub axes: AxesDescription,
    /// Levels the file stores (besides the full cube).
    stored_levels: HashMap<Level, hdf5::Dataset>,
    /// The cube transposed, z fastest (`SwizzledData/ZYX`, `ZYXW` for 4-D), when the file has
    /// it and its dimensions are the cube's: a spaxel's spectrum is one contiguous read.
    swizzled: Option<hdf5::Dataset>,
    /// Whole-cube statistics, when the file has them.
    pub statistics: Option<Statistics>,
    /// Things a user should know about how the file is served.
    pub notes: Vec<String>,
}

impl IdiaCube {
    /// Opens `path`, which must already be known to carry the HDF5 signature.
    pub fn open(path: &Path) -> Result<IdiaCube> {
        Self::open_reading(path, true)
    }

    /// What the crash probe opens (`probe.rs`): every HDF5 read of [`IdiaCube::open`], but not
    /// the WCS, which wcslib parses — the probe is a `fork()` of a threaded process, where only
    /// the code it was made for may run (wcslib's parser allocates, and an allocator lock held
    /// by another thread at the fork would hang the child).
    pub(crate) fn open_for_probe(path: &Path) -> Result<IdiaCube> {
        Self::open_reading(path, false)
    }

    fn open_reading(path: &Path, with_wcs: bool) -> Result<IdiaCube> {
        let file = hdf5::File::open(path).in_file(path)?;
        let root = file
            .group("0")
            .map_err(|_| invalid(path, "HDF5 file has no group /0 (not in the IDIA schema)"))?;
        let data = root.dataset("DATA").map_err(|_| {
            invalid(path, "HDF5 file has no dataset /0/DATA (not in the IDIA schema)")
        })?;
        match data.dtype().and_then(|dtype| dtype.to_descriptor()).in_file(path)? {
            TypeDescriptor::Float(_) => {}
            other => return Err(invalid(path, format!("/0/DATA holds {other:?}, not floats"))),
        }
        let dims = data.shape();
        let rank = dims.len();
        if !(2..=4).contains(&rank) || dims.contains(&0) {
            return Err(invalid(
                path,
                format!("/0/DATA has dimensions {dims:?}; expected rank 2 to 4"),
            ));
        }
        let mut notes = Vec::new();
        let shape = match rank {
            2 => Shape3::checked(dims[1], dims[0], 1),
            3 => Shape3::checked(dims[2], dims[1], dims[0]),
            _ => {
                if dims[0] > 1 {
                    notes.push(format!("{} Stokes planes; only the first is served", dims[0]));
                }
                Shape3::checked(dims[3], dims[2], dims[1])
            }
        }
        .map_err(|reason| invalid(path, format!("/0/DATA holds {reason}")))?;
        // A dataset never written reads as its fill value; a damaged file can declare a huge
        // one in a few bytes, whose statistics would take hours to compute from nothing. Real
        // data compresses at most ~1000:1 (deflate's limit), so a dataset declaring more than
        // 4096 times the bytes it stores is refused too (the fuzzer's 27 KB file declaring
        // 45 TB aborted an allocation on FileSelect).
        let stored = data.storage_size();
        let declared = dims
            .iter()
            .try_fold(data.dtype().in_file(path)?.size() as u64, |bytes, &n| {
                bytes.checked_mul(n as u64)
            })
            .unwrap_or(u64::MAX);
        if stored == 0 {
            return Err(invalid(
                path,
                format!("/0/DATA declares {shape} voxels but stores none (never written)"),
            ));
        }
        if declared / stored > 4096 {
            return Err(invalid(
                path,
                format!(
                    "/0/DATA declares {shape} voxels ({declared} bytes) but stores only {stored} \
                     bytes: damaged"
                ),
            ));
        }
        let header = read_header(path, &root)?;
        let beams = read_channel_beams(&root);
        let axes = if with_wcs {
            AxesDescription::from_header(&header, rank.max(3))
        } else {
            AxesDescription::from_header_without_wcs(&header, rank.max(3))
        }
        .with_channel_beams(beams);
        let stored_levels = find_stored_levels(&root, shape);
        let swizzled = find_swizzled(&root, shape);
        let statistics = read_statistics(&root);
        Ok(IdiaCube {
            path: path.to_path_buf(),
            data,
            rank,
            header,
            shape,
            axes,
            stored_levels,
            swizzled,
            statistics,
            notes,
        })
    }

    /// The reads a session makes first — the corner brick of the full cube and of every stored
    /// level — for the crash probe (`probe.rs`); their results do not matter.
    pub(crate) fn probe_reads(&self) {
        let corner = |shape: Shape3| Region {
            start: [0; 3],
            end: [shape.x.min(64), shape.y.min(64), shape.z.min(64)],
        };
        let _ = self.read_region(Level::FULL, &corner(self.shape));
        for level in self.stored_levels.keys() {
            let _ = self.read_region(*level, &corner(level.shape(self.shape)));
        }
    }

    /// The levels this file stores besides the full cube.
    pub fn stored_levels(&self) -> impl Iterator<Item = Level> + '_ {
        self.stored_levels.keys().copied()
    }

    /// True when `level` can be read from the file instead of computed.
    pub fn stores(&self, level: Level) -> bool {
        level == Level::FULL || self.stored_levels.contains_key(&level)
    }

    /// Reads a box of `level` (which must be stored) in that level's voxels, `[z][y][x]`.
    pub fn read_region(&self, level: Level, region: &Region) -> Result<Array3<f32>> {
        let [x0, y0, z0] = region.start;
        let [x1, y1, z1] = region.end;
        if region.is_empty() {
            return Ok(Array3::zeros(region.shape().array_dim()));
        }
        let read = if level == Level::FULL {
            match self.rank {
                2 => self
                    .data
                    .read_slice::<f32, _, Ix2>(s![y0..y1, x0..x1])
                    .map(|plane| plane.insert_axis(Axis(0))),
                3 => self.data.read_slice::<f32, _, Ix3>(s![z0..z1, y0..y1, x0..x1]),
                _ => self.data.read_slice::<f32, _, Ix3>(s![0, z0..z1, y0..y1, x0..x1]),
            }
        } else {
            let dataset = self.stored_levels.get(&level).expect("callers check `stores` first");
            if dataset.ndim() == 4 {
                dataset.read_slice::<f32, _, Ix3>(s![0, z0..z1, y0..y1, x0..x1])
            } else {
                dataset.read_slice::<f32, _, Ix3>(s![z0..z1, y0..y1, x0..x1])
            }
        };
        read.in_file(&self.path)
    }
}

impl IdiaCube {
    /// A full-resolution box in float64, `[z][y][x]`: a float64 `/0/DATA`'s mask labels read
    /// without float32's rounding above 2²⁴.
    pub(crate) fn read_full_f64(&self, region: &Region) -> Result<Array3<f64>> {
        let [x0, y0, z0] = region.start;
        let [x1, y1, z1] = region.end;
        if region.is_empty() {
            return Ok(Array3::zeros(region.shape().array_dim()));
        }
        let read = match self.rank {
            2 => self
                .data
                .read_slice::<f64, _, Ix2>(s![y0..y1, x0..x1])
                .map(|plane| plane.insert_axis(Axis(0))),
            3 => self.data.read_slice::<f64, _, Ix3>(s![z0..z1, y0..y1, x0..x1]),
            _ => self.data.read_slice::<f64, _, Ix3>(s![0, z0..z1, y0..y1, x0..x1]),
        };
        read.in_file(&self.path)
    }
}

/// `SwizzledData/ZYX` (or `ZYXW`) when it holds floats of dimensions `(x, y, z)` (after a
/// Stokes axis of 4-D files), the cube's.
fn find_swizzled(root: &hdf5::Group, shape: Shape3) -> Option<hdf5::Dataset> {
    let dataset = ["SwizzledData/ZYX", "SwizzledData/ZYXW"]
        .into_iter()
        .find_map(|name| root.dataset(name).ok())?;
    let dims = dataset.shape();
    let spatial = &dims[dims.len().saturating_sub(3)..];
    let matches = dims.len() >= 3
        && dims.len() <= 4
        && spatial == [shape.x, shape.y, shape.z]
        && holds_plain_numbers(&dataset);
    matches.then_some(dataset)
}

impl IdiaCube {
    /// A box of the full cube read from `SwizzledData`, `[z][y][x]`; `None` when the file has no
    /// usable copy.
    pub fn read_swizzled(&self, region: &Region) -> Option<Result<Array3<f32>>> {
        let dataset = self.swizzled.as_ref()?;
        let [x0, y0, z0] = region.start;
        let [x1, y1, z1] = region.end;
        let read = if dataset.ndim() == 4 {
            dataset.read_slice::<f32, _, Ix3>(s![0, x0..x1, y0..y1, z0..z1])
        } else {
            dataset.read_slice::<f32, _, Ix3>(s![x0..x1, y0..y1, z0..z1])
        };
        Some(
            read.map(|xyz| xyz.permuted_axes([2, 1, 0]).as_standard_layout().into_owned())
                .in_file(&self.path),
        )
    }
}

fn find_stored_levels(root: &hdf5::Group, shape: Shape3) -> HashMap<Level, hdf5::Dataset> {
    let mut levels = HashMap::new();
    let mut consider = |level: Option<Level>, dataset: hdf5::Dataset| {
        let Some(level) = level else { return };
        if !holds_plain_numbers(&dataset) {
            return;
        }
        let expected = level.shape(shape);
        let dims = dataset.shape();
        let served = match dims.len() {
            3 => Shape3::new(dims[2], dims[1], dims[0]),
            4 => Shape3::new(dims[3], dims[2], dims[1]),
            _ => return,
        };
        // A dataset whose shape disagrees with the level it claims to be is not trusted; the
        // level is then computed from the full cube instead.
        if served == expected {
            levels.insert(level, dataset);
        }
    };
    if let Ok(mipmaps) = root.group("MipMaps/DATA") {
        for name in mipmaps.member_names().unwrap_or_default() {
            let factor = name.strip_prefix("DATA_XY_").and_then(|m| m.parse::<u32>().ok());
            if let (Some(factor), Ok(dataset)) = (factor, mipmaps.dataset(&name)) {
                consider(Level::new(factor, 1), dataset);
            }
        }
    }
    if let Ok(pyramid) = root.group(PYRAMID_GROUP) {
        for name in pyramid.member_names().unwrap_or_default() {
            let parsed = name.strip_prefix("XY_").and_then(|rest| rest.split_once("_Z_"));
            let level = parsed.and_then(|(xy, z)| Level::new(xy.parse().ok()?, z.parse().ok()?));
            if let Ok(dataset) = pyramid.dataset(&name) {
                consider(level, dataset);
            }
        }
    }
    levels
}

/// Most elements a statistics dataset may declare: a histogram per Stokes plane is far below
/// it. A damaged file may declare billions of unwritten elements in a few bytes; those are
/// ignored instead of read into memory.
const MAX_STATISTICS_ELEMENTS: usize = 1 << 22;

/// A statistics dataset, when it is small enough to read and holds plain numbers.
fn statistics_dataset(group: &hdf5::Group, name: &str) -> Option<hdf5::Dataset> {
    let dataset = group.dataset(name).ok()?;
    let elements = dataset.shape().iter().try_fold(1usize, |count, &n| count.checked_mul(n))?;
    (elements <= MAX_STATISTICS_ELEMENTS && holds_plain_numbers(&dataset)).then_some(dataset)
}

/// True for integer and float datasets of at most 8 bytes per element. libhdf5 sizes its
/// conversion buffers from the stored type: a damaged type made it clear gigabytes for a
/// four-element read (found by the `idia` fuzz harness).
fn holds_plain_numbers(dataset: &hdf5::Dataset) -> bool {
    let Ok(dtype) = dataset.dtype() else { return false };
    dtype.size() <= 8
        && matches!(
            dtype.to_descriptor(),
            Ok(TypeDescriptor::Integer(_) | TypeDescriptor::Unsigned(_) | TypeDescriptor::Float(_))
        )
}

/// The first element of a statistics dataset (the first Stokes plane in 4-D files).
fn first_value<T: hdf5::H5Type + Copy>(group: &hdf5::Group, name: &str) -> Option<T> {
    statistics_dataset(group, name)?.read_dyn::<T>().ok()?.iter().next().copied()
}

/// Where `cvol convert` keeps per-channel beams: channels × (BMAJ, BMIN, BPA), degrees.
pub const CHANNEL_BEAMS: &str = "PerChannelBeams";

/// Per-channel beams, when the file has a well-formed table of them (anything else: none).
fn read_channel_beams(root: &hdf5::Group) -> Vec<crate::header::Beam> {
    let Ok(dataset) = root.dataset(CHANNEL_BEAMS) else { return Vec::new() };
    let shape = dataset.shape();
    // Bounded like the statistics datasets: a damaged file cannot make us read gigabytes.
    if shape.len() != 2 || shape[1] != 3 || shape[0] > 1 << 22 {
        return Vec::new();
    }
    let Ok(values) = dataset.read_raw::<f64>() else { return Vec::new() };
    values
        .chunks_exact(3)
        .map(|b| crate::header::Beam { major_deg: b[0], minor_deg: b[1], position_angle_deg: b[2] })
        .collect()
}

fn read_statistics(root: &hdf5::Group) -> Option<Statistics> {
    let group = root.group("Statistics/XYZ").ok()?;
    let min = first_value::<f64>(&group, "MIN")?;
    let max = first_value::<f64>(&group, "MAX")?;
    let sum = first_value::<f64>(&group, "SUM")?;
    let sum_sq = first_value::<f64>(&group, "SUM_SQ")?;
    let data = root.dataset("DATA").ok()?;
    let dims = data.shape();
    // The served shape passed `Shape3::checked`, so these products fit.
    let per_stokes: usize = match dims.len() {
        4 => dims[1..].iter().product(),
        _ => dims.iter().product(),
    };
    // A damaged count cannot claim more blanks than there are voxels.
    let non_finite =
        (first_value::<i64>(&group, "NAN_COUNT")?.max(0) as u64).min(per_stokes as u64);
    let histogram = statistics_dataset(&group, "HISTOGRAM").and_then(|dataset| {
        let counts = dataset.read_dyn::<i64>().ok()?;
        let bins = *counts.shape().last()?;
        let counts: Vec<u64> = counts.iter().take(bins).map(|&c| c.max(0) as u64).collect();
        Some(Histogram { min, max, counts })
    });
    Some(Statistics {
        min,
        max,
        sum,
        sum_sq,
        finite_count: (per_stokes as u64).saturating_sub(non_finite),
        // The schema does not tell NaN from ±Inf: NAN_COUNT counts every non-finite voxel.
        nan_count: non_finite,
        infinite_count: 0,
        histogram,
    })
}

fn read_header(path: &Path, root: &hdf5::Group) -> Result<Header> {
    let mut header = Header::default();
    for name in root.attr_names().in_file(path)? {
        let attribute = root.attr(&name).in_file(path)?;
        if attribute.ndim() != 0 {
            continue;
        }
        let descriptor = attribute.dtype().and_then(|dtype| dtype.to_descriptor()).in_file(path)?;
        let value = match descriptor {
            // fits2idia stores FITS logicals as uint8 (CARTA reads a 1-byte unsigned as bool).
            TypeDescriptor::Unsigned(IntSize::U1) | TypeDescriptor::Boolean => {
                attribute.read_scalar::<u8>().ok().map(|v| HeaderValue::Logical(v != 0))
            }
            TypeDescriptor::Integer(_) | TypeDescriptor::Unsigned(_) => {
                attribute.read_scalar::<i64>().ok().map(HeaderValue::Integer)
            }
            TypeDescriptor::Float(FloatSize::U4) | TypeDescriptor::Float(FloatSize::U8) => {
                attribute.read_scalar::<f64>().ok().map(HeaderValue::Float)
            }
            TypeDescriptor::FixedAscii(_) | TypeDescriptor::FixedUnicode(_) => {
                read_fixed_string(&attribute).map(HeaderValue::String)
            }
            // Other tools write variable-length strings; the stored kind must be read as such.
            TypeDescriptor::VarLenAscii => attribute
                .read_scalar::<VarLenAscii>()
                .ok()
                .map(|v| HeaderValue::String(v.as_str().trim_end().to_string())),
            TypeDescriptor::VarLenUnicode => attribute
                .read_scalar::<VarLenUnicode>()
                .ok()
                .map(|v| HeaderValue::String(v.as_str().trim_end().to_string())),
            _ => None,
        };
        if let Some(value) = value {
            header.insert(&name, value);
        }
    }
    Ok(header)
}

/// Reads a fixed-length string attribute of any size, as stored (NUL-terminated or padded).
fn read_fixed_string(attribute: &hdf5::Attribute) -> Option<String> {
    use hdf5_sys::h5a::H5Aread;
    let dtype = attribute.dtype().ok()?;
    let size = dtype.size();
    // FITS strings are at most 68 characters; a damaged file may declare any size.
    if size > 1 << 16 {
        return None;
    }
    let mut buffer = vec![0u8; size];
    // SAFETY: the buffer is exactly the attribute's stored size, read with its own file type.
    let status = hdf5::sync::sync(|| unsafe {
        H5Aread(attribute.id(), dtype.id(), buffer.as_mut_ptr().cast())
    });
    if status < 0 {
        return None;
    }
    let end = buffer.iter().position(|&b| b == 0).unwrap_or(buffer.len());
    Some(String::from_utf8_lossy(&buffer[..end]).trim_end().to_string())
}

impl IdiaCube {
    /// Opens the file after a child process has read it first: libhdf5 can loop or abort on a
    /// damaged file, which must not take the server with it (`probe.rs`).
    pub(crate) fn open_checked(path: &Path) -> Result<IdiaCube> {
        crate::probe::survives(path, || {
            if let Ok(idia) = IdiaCube::open_for_probe(path) {
                idia.probe_reads();
            }
        })?;
        IdiaCube::open(path)
    }
}

impl Datasource for IdiaCube {
    fn shape(&self) -> Shape3 {
        self.shape
    }
    fn header(&self) -> &Header {
        &self.header
    }
    fn axes(&self) -> &AxesDescription {
        &self.axes
    }
    /// The schema stores the cube `(z, y, x)` with z the third FITS axis.
    fn z_axis(&self) -> Option<usize> {
        Some(2)
    }
    fn notes(&self) -> &[String] {
        &self.notes
    }
    fn stores(&self, level: Level) -> bool {
        IdiaCube::stores(self, level)
    }
    fn read_stored(&self, level: Level, region: &Region) -> Result<Array3<f32>> {
        self.read_region(level, region)
    }
    fn stored_statistics(&self) -> Option<Statistics> {
        self.statistics.clone()
    }
    fn read_labels(&self, region: &Region) -> Result<Array3<f64>> {
        self.read_full_f64(region)
    }
    fn read_spectral(&self, region: &Region) -> Option<Result<Array3<f32>>> {
        self.read_swizzled(region)
    }
}

impl std::fmt::Debug for IdiaCube {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("IdiaCube").field("path", &self.path).field("shape", &self.shape).finish()
    }
}
