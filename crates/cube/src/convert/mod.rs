//! `cvol convert`: FITS in, an IDIA-schema HDF5 file that CARTA opens out, plus the 3-D pyramid.
//!
//! The input is read twice, never held whole, each time by a reader thread that stays one step
//! ahead, while a writer thread does every HDF5 write ([`output::WriteQueue`]):
//!
//! 1. **Channel slabs** (a few whole channels; a multiple of the largest Z factor so no pyramid
//!    cell straddles two slabs): `/0/DATA`, per-channel statistics and histograms
//!    (`Statistics/XY`), the cube's running totals, the XY mipmaps `MipMaps/DATA/DATA_XY_<m>`
//!    and every pyramid level with an XY factor of 2 or more. Slabs follow `/0/DATA`'s chunks
//!    (one channel plane each), so every chunk is written once, whole.
//! 2. **Row strips** (all channels of a few rows): `SwizzledData` (the transpose, z fastest),
//!    per-spaxel statistics (`Statistics/Z`), the cube histogram (its range is known after pass
//!    1) and the levels `(1, z)`.
//!
//! Levels are built from one another's f64 sums and counts ([`SumCount`]), so each is the exact
//! NaN-ignoring mean of the full-resolution voxels it covers, and each level is staged until a
//! whole slice of 64³ chunks is complete ([`output::StagedLevel`]).
//!
//! Peak memory, for a cube of `nx × ny × nz` with `Lz` Z factors and the budget `B` (default
//! 16 MiB), is the larger of the two passes plus at most four queued writes:
//! - pass 1: two slabs of `≈ B/2` each (at least the largest Z factor's worth of channels),
//!   their XY sums (`0.75×` a slab), and the staging of the XY ≥ 2 levels: 64 level channels
//!   of each level's plane, `≤ (4/3) · nx · ny · min(64 · Lz, 2 · nz)` bytes;
//! - pass 2: two strips of 4 MiB (or one row of all channels if larger), the transpose, and the
//!   staging of the levels `(1, z ≥ 2)`: 64 rows of each, `≤ 256 · nx · nz` bytes.
//!
//! For 512³ that is about 250 MiB (`docs/benchmarks.md` has the measurement). The staging grows
//! with the plane (`nx · ny`) and with `nx · nz`; for planes of several thousand pixels a side
//! it would need tiling in XY as well, which this converter does not do yet.
//!
//! The file is written under a temporary name beside the output and renamed on success; on any
//! error the temporary file is removed and nothing is left at the output path.

mod output;

use std::path::{Path, PathBuf};
use std::sync::mpsc::sync_channel;
use std::sync::Arc;
use std::time::{Duration, Instant};

use ndarray::{Array2, Array3, ArrayView3, Axis};
use rayon::prelude::*;

use crate::cube::{Cube, Format};
use crate::error::{invalid, Hdf5Context, Result};
use crate::fits::FitsCube;
use crate::geometry::{Region, Shape3};
use crate::header::HeaderValue;
use crate::idia::{PYRAMID_GROUP, PYRAMID_LAYOUT_VERSION};
use crate::level::{Level, LevelLadder, SumCount};
use crate::stats::{Histogram, StatsAccumulator};
use crate::BRICK_SIZE;
use output::{
    scalar_attribute, write_array, write_box, write_string_attribute, StagedLevel, TemporaryOutput,
    WriteQueue,
};

/// A progress callback: the fraction done and the phase's name.
pub type Progress = dyn Fn(f64, &str) + Send + Sync;

/// Converter settings.
pub struct ConvertOptions {
    /// Bytes of input the channel pass holds per step (default 16 MiB); see the module
    /// documentation for the whole bound.
    pub budget_bytes: usize,
    /// Called with the fraction done (0 to 1) and the phase's name, from the converting thread.
    pub progress: Option<Box<Progress>>,
}

impl Default for ConvertOptions {
    fn default() -> Self {
        Self { budget_bytes: 16 << 20, progress: None }
    }
}

/// What a conversion did.
#[derive(Debug, Clone)]
pub struct ConvertReport {
    /// Shape converted.
    pub shape: Shape3,
    /// Bytes of the input file.
    pub input_bytes: u64,
    /// Bytes of the output file.
    pub output_bytes: u64,
    /// Levels stored in the pyramid group.
    pub levels: Vec<Level>,
    /// XY mipmap factors written for CARTA.
    pub mipmaps: Vec<u32>,
    /// Notes to show the user (e.g. Stokes planes skipped).
    pub notes: Vec<String>,
    /// Wall time.
    pub elapsed: Duration,
}

/// How many jobs may wait for the writer thread.
const QUEUED_WRITES: usize = 4;
/// Target size of one row strip.
const STRIP_BYTES: usize = 4 << 20;

/// Converts FITS `input` to IDIA HDF5 `output` (see the module documentation).
pub fn convert(input: &Path, output: &Path, options: &ConvertOptions) -> Result<ConvertReport> {
    let started = Instant::now();
    let cube = Cube::open(input)?;
    let fits = match cube.format() {
        Format::Fits | Format::FitsGzip => cube.fits().expect("a FITS cube"),
        Format::Hdf5 => return Err(invalid(input, "is already HDF5; convert reads FITS")),
        Format::Host => unreachable!("Cube::open reads files, never a host's image"),
    };
    let temporary = TemporaryOutput::new(output)?;
    let layout = Layout::create(&temporary.path, fits)?;
    let progress = |fraction: f64, phase: &str| {
        if let Some(report) = &options.progress {
            report(fraction.clamp(0.0, 1.0), phase);
        }
    };
    let mut queue = WriteQueue::new(QUEUED_WRITES);

    let pass_started = Instant::now();
    let channels = channel_pass(fits, &layout, &mut queue, options.budget_bytes, &progress)?;
    tracing::info!(elapsed = ?pass_started.elapsed(), "channel pass");
    let pass_started = Instant::now();
    let cube_histogram = row_pass(fits, &layout, &mut queue, channels.totals.range(), &progress)?;
    queue.finish()?;
    tracing::info!(elapsed = ?pass_started.elapsed(), "row pass");

    layout.write_channel_statistics(&channels)?;
    layout.write_cube_statistics(&channels.totals, cube_histogram)?;
    let levels = layout.pyramid.iter().map(|(level, ..)| *level).collect();
    let mipmaps = layout.mipmaps.iter().map(|(factor, _)| *factor).collect();
    layout.file.flush().in_file(&temporary.path)?;
    drop(layout);
    let output_bytes = temporary.commit(output)?;
    Ok(ConvertReport {
        shape: cube.shape(),
        input_bytes: std::fs::metadata(input).map(|m| m.len()).unwrap_or(0),
        output_bytes,
        levels,
        mipmaps,
        notes: cube.notes().to_vec(),
        elapsed: started.elapsed(),
    })
}

/// The output file with every group and dataset created.
struct Layout {
    path: PathBuf,
    file: hdf5::File,
    root: hdf5::Group,
    shape: Shape3,
    ladder: LevelLadder,
    /// True when `/0/DATA` and the statistics carry a leading Stokes axis.
    four_d: bool,
    data: hdf5::Dataset,
    mipmaps: Vec<(u32, hdf5::Dataset)>,
    swizzled: Option<hdf5::Dataset>,
    pyramid: Vec<(Level, hdf5::Dataset, Shape3)>,
    spaxel_statistics: SpaxelDatasets,
}

struct SpaxelDatasets {
    min: hdf5::Dataset,
    max: hdf5::Dataset,
    sum: hdf5::Dataset,
    sum_sq: hdf5::Dataset,
    nan_count: hdf5::Dataset,
}

/// fits2idia chunks planes of images at least 512 × 512 and leaves smaller ones contiguous.
fn plane_dataset(
    group: &hdf5::Group,
    name: &str,
    dims: Vec<usize>,
    path: &Path,
) -> Result<hdf5::Dataset> {
    let rank = dims.len();
    let (x, y) = (dims[rank - 1], dims[rank - 2]);
    let mut builder = group.new_dataset::<f32>().shape(dims.clone());
    if x >= 512 && y >= 512 {
        let mut chunk = vec![1; rank];
        chunk[rank - 1] = 512;
        chunk[rank - 2] = 512;
        builder = builder.chunk(chunk);
    }
    builder.create(name).in_file(path)
}

impl Layout {
    fn create(path: &Path, fits: &FitsCube) -> Result<Self> {
        // Swizzled writes are runs of a few KiB; with HDF5's default 64 KiB sieve buffer each
        // run would first read back the file region it lands in. A small sieve writes them
        // directly.
        let file = hdf5::File::with_options()
            .with_fapl(|fapl| fapl.sieve_buf_size(4096))
            .create(path)
            .in_file(path)?;
        let root = file.create_group("0").in_file(path)?;
        let shape = fits.shape;
        let four_d = fits.header.number("NAXIS").is_some_and(|n| n >= 4.0);
        let stokes = |dims: Vec<usize>| with_stokes(four_d, dims);
        write_header(&root, fits, four_d, path)?;
        let data = plane_dataset(&root, "DATA", stokes(vec![shape.z, shape.y, shape.x]), path)?;

        // XY mipmaps as fits2idia makes them: halve while either side exceeds 128 pixels.
        let mut mipmaps = Vec::new();
        let (mut width, mut height, mut factor) = (shape.x, shape.y, 1u32);
        if width > 128 || height > 128 {
            let group =
                root.create_group("MipMaps").and_then(|g| g.create_group("DATA")).in_file(path)?;
            while width > 128 || height > 128 {
                factor *= 2;
                width = width.div_ceil(2);
                height = height.div_ceil(2);
                let name = format!("DATA_XY_{factor}");
                mipmaps.push((
                    factor,
                    plane_dataset(&group, &name, stokes(vec![shape.z, height, width]), path)?,
                ));
            }
        }

        let swizzled = if shape.z > 1 {
            let group = root.create_group("PermutedData").in_file(path)?;
            let name = if four_d { "ZYXW" } else { "ZYX" };
            let dims = stokes(vec![shape.x, shape.y, shape.z]);
            let dataset = group.new_dataset::<f32>().shape(dims).create(name).in_file(path)?;
            root.link_hard("PermutedData", "SwizzledData").in_file(path)?;
            Some(dataset)
        } else {
            None
        };

        let spaxel_group =
            root.create_group("Statistics").and_then(|g| g.create_group("Z")).in_file(path)?;
        let spaxel_dims = stokes(vec![shape.y, shape.x]);
        let spaxel = |name: &str| {
            spaxel_group.new_dataset::<f32>().shape(spaxel_dims.clone()).create(name).in_file(path)
        };
        let spaxel_statistics = SpaxelDatasets {
            min: spaxel("MIN")?,
            max: spaxel("MAX")?,
            sum: spaxel("SUM")?,
            sum_sq: spaxel("SUM_SQ")?,
            nan_count: spaxel_group
                .new_dataset::<i64>()
                .shape(spaxel_dims.clone())
                .create("NAN_COUNT")
                .in_file(path)?,
        };

        let ladder = LevelLadder::for_shape(shape);
        let pyramid_group = root.create_group(PYRAMID_GROUP).in_file(path)?;
        scalar_attribute(&pyramid_group, "LAYOUT_VERSION", PYRAMID_LAYOUT_VERSION, path)?;
        scalar_attribute(&pyramid_group, "BRICK_SIZE", BRICK_SIZE as i64, path)?;
        write_string_attribute(
            &pyramid_group,
            "MEAN",
            "NaN-ignoring mean over xy*xy*z full-resolution voxels",
            path,
        )?;
        let mut pyramid = Vec::new();
        for level in ladder.levels().into_iter().filter(|&level| level != Level::FULL) {
            let level_shape = level.shape(shape);
            let chunk = [
                level_shape.z.min(BRICK_SIZE),
                level_shape.y.min(BRICK_SIZE),
                level_shape.x.min(BRICK_SIZE),
            ];
            let dataset = pyramid_group
                .new_dataset::<f32>()
                .shape([level_shape.z, level_shape.y, level_shape.x])
                .chunk(chunk)
                .create(level.dataset_name().as_str())
                .in_file(path)?;
            scalar_attribute(&dataset, "XY_FACTOR", level.xy as i64, path)?;
            scalar_attribute(&dataset, "Z_FACTOR", level.z as i64, path)?;
            pyramid.push((level, dataset, level_shape));
        }
        Ok(Self {
            path: path.to_path_buf(),
            file,
            root,
            shape,
            ladder,
            four_d,
            data,
            mipmaps,
            swizzled,
            pyramid,
            spaxel_statistics,
        })
    }

    /// Staging for the pyramid levels `wanted` picks, gathering along `axis`.
    fn staged_levels(&self, axis: usize, wanted: impl Fn(Level) -> bool) -> Vec<StagedLevel> {
        self.pyramid
            .iter()
            .filter(|(level, ..)| wanted(*level))
            .map(|(level, dataset, shape)| StagedLevel::new(*level, dataset.clone(), *shape, axis))
            .collect()
    }

    fn stokes_dims(&self, dims: Vec<usize>) -> Vec<usize> {
        with_stokes(self.four_d, dims)
    }

    fn write_channel_statistics(&self, channels: &ChannelResults) -> Result<()> {
        let path = &self.path;
        let group =
            self.root.group("Statistics").and_then(|g| g.create_group("XY")).in_file(path)?;
        let dims = self.stokes_dims(vec![self.shape.z]);
        let field = |pick: fn(&StatsAccumulator) -> f32| -> Vec<f32> {
            channels.per_channel.iter().map(pick).collect()
        };
        write_array(
            &group,
            "MIN",
            &field(|a| if a.finite_count == 0 { f32::NAN } else { a.min }),
            &dims,
            path,
        )?;
        write_array(
            &group,
            "MAX",
            &field(|a| if a.finite_count == 0 { f32::NAN } else { a.max }),
            &dims,
            path,
        )?;
        write_array(&group, "SUM", &field(|a| a.sum as f32), &dims, path)?;
        write_array(&group, "SUM_SQ", &field(|a| a.sum_sq as f32), &dims, path)?;
        let non_finite: Vec<i64> =
            channels.per_channel.iter().map(|a| (a.nan_count + a.infinite_count) as i64).collect();
        write_array(&group, "NAN_COUNT", &non_finite, &dims, path)?;
        let bins = channels.histograms.dim().1;
        let histogram_dims = self.stokes_dims(vec![self.shape.z, bins]);
        write_array(
            &group,
            "HISTOGRAM",
            channels.histograms.as_slice().expect("contiguous"),
            &histogram_dims,
            path,
        )
    }

    fn write_cube_statistics(
        &self,
        totals: &StatsAccumulator,
        histogram: Option<Histogram>,
    ) -> Result<()> {
        let path = &self.path;
        let group =
            self.root.group("Statistics").and_then(|g| g.create_group("XYZ")).in_file(path)?;
        let (min, max) = totals.range().unwrap_or((f32::NAN, f32::NAN));
        // fits2idia writes scalars for a 3-D cube and one value per Stokes for a 4-D one.
        let dims = self.stokes_dims(vec![]);
        write_array(&group, "MIN", &[min], &dims, path)?;
        write_array(&group, "MAX", &[max], &dims, path)?;
        write_array(&group, "SUM", &[totals.sum as f32], &dims, path)?;
        write_array(&group, "SUM_SQ", &[totals.sum_sq as f32], &dims, path)?;
        write_array(
            &group,
            "NAN_COUNT",
            &[(totals.nan_count + totals.infinite_count) as i64],
            &dims,
            path,
        )?;
        let bins = Histogram::bin_count_for_plane(self.shape.x, self.shape.y);
        let counts: Vec<i64> = match histogram {
            Some(histogram) => histogram.counts.iter().map(|&c| c as i64).collect(),
            None => vec![0; bins],
        };
        write_array(&group, "HISTOGRAM", &counts, &self.stokes_dims(vec![counts.len()]), path)
    }
}

/// Dataset dimensions with the leading Stokes axis of length 1 that 4-D files carry.
fn with_stokes(four_d: bool, mut dims: Vec<usize>) -> Vec<usize> {
    if four_d {
        dims.insert(0, 1);
    }
    dims
}

/// The FITS header as typed scalar attributes on `/0`, as fits2idia writes them.
fn write_header(root: &hdf5::Group, fits: &FitsCube, four_d: bool, path: &Path) -> Result<()> {
    write_string_attribute(root, "SCHEMA_VERSION", "0.3", path)?;
    write_string_attribute(root, "HDF5_CONVERTER", "cvol convert (carta-volume)", path)?;
    write_string_attribute(root, "HDF5_CONVERTER_VERSION", env!("CARGO_PKG_VERSION"), path)?;
    // Integer input is stored as scaled float32: the scaling keywords no longer apply.
    let integer_input = fits.bitpix > 0;
    for (key, value) in &fits.header.cards {
        if root.attr(key).is_ok() {
            continue;
        }
        let value = match key.as_str() {
            "BITPIX" => HeaderValue::Integer(-32),
            "BSCALE" | "BZERO" | "BLANK" if integer_input => continue,
            // Only the first Stokes plane is converted.
            "NAXIS4" if four_d => HeaderValue::Integer(1),
            _ => value.clone(),
        };
        match &value {
            HeaderValue::String(text) => write_string_attribute(root, key, text, path)?,
            // CARTA reads a 1-byte unsigned attribute as a FITS logical.
            HeaderValue::Logical(flag) => scalar_attribute(root, key, u8::from(*flag), path)?,
            HeaderValue::Integer(number) => scalar_attribute(root, key, *number, path)?,
            HeaderValue::Float(number) => scalar_attribute(root, key, *number, path)?,
        }
    }
    // Per-channel beams (FITS: a BEAMS table) have no place in fits2idia's schema; they go to
    // `/0/PerChannelBeams`, channels × (BMAJ, BMIN, BPA) in degrees, where `cvol` reads them.
    if let Some(beams) = &fits.axes.channel_beams {
        let values: Vec<f64> = beams
            .channels
            .iter()
            .flat_map(|b| [b.major_deg, b.minor_deg, b.position_angle_deg])
            .collect();
        write_array(root, crate::idia::CHANNEL_BEAMS, &values, &[beams.channels.len(), 3], path)?;
    }
    Ok(())
}

/// What the channel pass learns about the cube.
struct ChannelResults {
    totals: StatsAccumulator,
    per_channel: Vec<StatsAccumulator>,
    histograms: Array2<i64>,
}

/// Reads `regions` in order on a thread of its own, one step ahead of `consume`.
fn read_ahead<T>(
    fits: &FitsCube,
    regions: Vec<Region>,
    mut consume: impl FnMut(Region, Array3<f32>) -> Result<T>,
) -> Result<Vec<T>> {
    std::thread::scope(|scope| {
        let (sender, receiver) = sync_channel(1);
        scope.spawn(move || {
            for region in regions {
                let read = fits.read_region(&region);
                let failed = read.is_err();
                if sender.send((region, read)).is_err() || failed {
                    break;
                }
            }
        });
        let mut results = Vec::new();
        for (region, read) in receiver {
            results.push(consume(region, read?)?);
        }
        Ok(results)
    })
}

fn channel_pass(
    fits: &FitsCube,
    layout: &Layout,
    queue: &mut WriteQueue,
    budget_bytes: usize,
    progress: &dyn Fn(f64, &str),
) -> Result<ChannelResults> {
    let shape = layout.shape;
    let path = layout.path.clone();
    let largest_z = *layout.ladder.z.last().unwrap() as usize;
    let plane_bytes = shape.x * shape.y * 4;
    // Two slabs are alive at once (one being read ahead).
    let planes = ((budget_bytes / 2) / plane_bytes.max(1) / largest_z).max(1) * largest_z;
    let regions: Vec<Region> = (0..shape.z)
        .step_by(planes)
        .map(|z| Region { start: [0, 0, z], end: [shape.x, shape.y, (z + planes).min(shape.z)] })
        .collect();
    let bins = Histogram::bin_count_for_plane(shape.x, shape.y);
    let mut results = ChannelResults {
        totals: StatsAccumulator::default(),
        per_channel: vec![StatsAccumulator::default(); shape.z],
        histograms: Array2::zeros((shape.z, bins)),
    };
    let mut levels = layout.staged_levels(0, |level| level.xy >= 2);
    read_ahead(fits, regions, |region, slab| {
        let z0 = region.start[2];
        let slab = Arc::new(slab);
        let (data, shared, job_path) = (layout.data.clone(), Arc::clone(&slab), path.clone());
        queue.submit(move || write_box(&data, shared.view(), [z0, 0, 0], &job_path))?;

        let per_channel: Vec<(StatsAccumulator, Vec<i64>)> = slab
            .axis_iter(Axis(0))
            .into_par_iter()
            .map(|channel| channel_statistics(channel.as_slice().expect("contiguous"), bins))
            .collect();
        for (offset, (stats, counts)) in per_channel.into_iter().enumerate() {
            results.totals.merge(&stats);
            results.per_channel[z0 + offset] = stats;
            results.histograms.row_mut(z0 + offset).assign(&ndarray::Array1::from(counts));
        }

        let mut xy_sums: Option<SumCount> = None;
        for &xy in layout.ladder.xy.iter().skip(1) {
            let sums = match &xy_sums {
                None => SumCount::of_values(slab.view(), [xy as usize, xy as usize, 1]),
                Some(finer) => finer.reduce([2, 2, 1]),
            };
            let means = sums.means();
            push_level(&mut levels, Level { xy, z: 1 }, means.view(), queue, &path)?;
            if let Some((_, mipmap)) = layout.mipmaps.iter().find(|(factor, _)| *factor == xy) {
                let (mipmap, job_path) = (mipmap.clone(), path.clone());
                queue.submit(move || write_box(&mipmap, means.view(), [z0, 0, 0], &job_path))?;
            }
            let mut z_sums: Option<SumCount> = None;
            for &z in layout.ladder.z.iter().skip(1) {
                let coarser = z_sums.as_ref().unwrap_or(&sums).reduce([1, 1, 2]);
                push_level(&mut levels, Level { xy, z }, coarser.means().view(), queue, &path)?;
                z_sums = Some(coarser);
            }
            xy_sums = Some(sums);
        }
        progress(0.5 * region.end[2] as f64 / shape.z as f64, "channels");
        Ok(())
    })?;
    debug_assert!(levels.iter().all(StagedLevel::is_complete));
    Ok(results)
}

fn push_level(
    levels: &mut [StagedLevel],
    level: Level,
    values: ArrayView3<f32>,
    queue: &mut WriteQueue,
    path: &Path,
) -> Result<()> {
    levels
        .iter_mut()
        .find(|staged| staged.level == level)
        .expect("every level has a dataset")
        .push(values, queue, path)
}

/// Statistics and histogram of one channel (the histogram over the channel's own range, with
/// fits2idia's bin count).
fn channel_statistics(values: &[f32], bins: usize) -> (StatsAccumulator, Vec<i64>) {
    let mut stats = StatsAccumulator::default();
    stats.add_slice(values);
    let counts = match stats.range() {
        Some((min, max)) => {
            let mut histogram = Histogram::new(min as f64, max as f64, bins);
            histogram.add_all(values.iter().copied());
            histogram.counts.iter().map(|&c| c as i64).collect()
        }
        None => vec![0; bins],
    };
    (stats, counts)
}

fn row_pass(
    fits: &FitsCube,
    layout: &Layout,
    queue: &mut WriteQueue,
    cube_range: Option<(f32, f32)>,
    progress: &dyn Fn(f64, &str),
) -> Result<Option<Histogram>> {
    let shape = layout.shape;
    let path = layout.path.clone();
    let row_bytes = shape.x * shape.z * 4;
    let rows = (STRIP_BYTES / row_bytes.max(1)).clamp(1, shape.y);
    let regions: Vec<Region> = (0..shape.y)
        .step_by(rows)
        .map(|y| Region { start: [0, y, 0], end: [shape.x, (y + rows).min(shape.y), shape.z] })
        .collect();
    let bins = Histogram::bin_count_for_plane(shape.x, shape.y);
    let mut histogram = cube_range.map(|(min, max)| Histogram::new(min as f64, max as f64, bins));
    let mut levels = layout.staged_levels(1, |level| level.xy == 1);
    read_ahead(fits, regions, |region, strip| {
        let y0 = region.start[1];
        write_spaxel_statistics(layout, strip.view(), y0, queue)?;
        if let Some(histogram) = histogram.as_mut() {
            let partial: Vec<Vec<u64>> = strip
                .axis_iter(Axis(0))
                .into_par_iter()
                .map(|channel| {
                    let mut local =
                        Histogram::new(histogram.min, histogram.max, histogram.counts.len());
                    local.add_all(channel.iter().copied());
                    local.counts
                })
                .collect();
            for counts in partial {
                histogram.counts.iter_mut().zip(counts).for_each(|(total, count)| *total += count);
            }
        }
        if let Some(swizzled) = &layout.swizzled {
            let transposed = transpose_zyx_to_xyz(strip.view());
            let (swizzled, job_path, four_d) = (swizzled.clone(), path.clone(), layout.four_d);
            let y1 = region.end[1];
            queue.submit(move || {
                let written = if four_d {
                    swizzled.write_slice(&transposed, ndarray::s![0, .., y0..y1, ..])
                } else {
                    swizzled.write_slice(&transposed, ndarray::s![.., y0..y1, ..])
                };
                written.in_file(&job_path)
            })?;
        }
        let mut z_sums: Option<SumCount> = None;
        for &z in layout.ladder.z.iter().skip(1) {
            let coarser = match &z_sums {
                None => SumCount::of_values(strip.view(), [1, 1, z as usize]),
                Some(finer) => finer.reduce([1, 1, 2]),
            };
            push_level(&mut levels, Level { xy: 1, z }, coarser.means().view(), queue, &path)?;
            z_sums = Some(coarser);
        }
        progress(0.5 + 0.5 * region.end[1] as f64 / shape.y as f64, "rows");
        Ok(())
    })?;
    debug_assert!(levels.iter().all(StagedLevel::is_complete));
    Ok(histogram)
}

/// Running statistics of a row of spaxels over channels, one entry per spaxel, updated without
/// branches so that adding a channel's row vectorises.
struct SpaxelRow {
    min: Vec<f32>,
    max: Vec<f32>,
    sum: Vec<f64>,
    sum_sq: Vec<f64>,
    finite: Vec<u32>,
}

impl SpaxelRow {
    fn new(width: usize) -> Self {
        Self {
            min: vec![f32::INFINITY; width],
            max: vec![f32::NEG_INFINITY; width],
            sum: vec![0.0; width],
            sum_sq: vec![0.0; width],
            finite: vec![0; width],
        }
    }

    fn add(&mut self, values: &[f32]) {
        for (x, &v) in values.iter().enumerate() {
            let is_finite = v.is_finite();
            let kept = if is_finite { v } else { 0.0 };
            self.min[x] = if is_finite { self.min[x].min(v) } else { self.min[x] };
            self.max[x] = if is_finite { self.max[x].max(v) } else { self.max[x] };
            self.sum[x] += kept as f64;
            self.sum_sq[x] += kept as f64 * kept as f64;
            self.finite[x] += is_finite as u32;
        }
    }
}

/// Per-spaxel statistics over all channels of a strip, one row per task.
fn write_spaxel_statistics(
    layout: &Layout,
    strip: ArrayView3<f32>,
    y0: usize,
    queue: &mut WriteQueue,
) -> Result<()> {
    let (channels, rows, width) = strip.dim();
    let per_row: Vec<SpaxelRow> = (0..rows)
        .into_par_iter()
        .map(|row| {
            let mut accumulated = SpaxelRow::new(width);
            for channel in strip.axis_iter(Axis(0)) {
                accumulated.add(channel.row(row).as_slice().expect("contiguous row"));
            }
            accumulated
        })
        .collect();
    let plane = |pick: &dyn Fn(&SpaxelRow, usize) -> f32| {
        let values = per_row.iter().flat_map(|row| (0..width).map(move |x| pick(row, x))).collect();
        Array2::from_shape_vec((rows, width), values).expect("sizes agree")
    };
    let or_nan = |row: &SpaxelRow, x: usize, v: f32| if row.finite[x] == 0 { f32::NAN } else { v };
    let targets = &layout.spaxel_statistics;
    let float_planes = [
        (targets.min.clone(), plane(&|row, x| or_nan(row, x, row.min[x]))),
        (targets.max.clone(), plane(&|row, x| or_nan(row, x, row.max[x]))),
        (targets.sum.clone(), plane(&|row, x| row.sum[x] as f32)),
        (targets.sum_sq.clone(), plane(&|row, x| row.sum_sq[x] as f32)),
    ];
    // NAN_COUNT counts every non-finite value, as the schema's readers expect.
    let counts = per_row
        .iter()
        .flat_map(|row| row.finite.iter().map(|&f| (channels - f as usize) as i64))
        .collect();
    let counts = Array2::from_shape_vec((rows, width), counts).expect("sizes agree");
    let (nan_dataset, path) = (targets.nan_count.clone(), layout.path.clone());
    queue.submit(move || {
        for (dataset, values) in float_planes {
            write_rows(&dataset, &values, y0, &path)?;
        }
        write_rows(&nan_dataset, &counts, y0, &path)
    })
}

fn write_rows<T: hdf5::H5Type>(
    dataset: &hdf5::Dataset,
    rows: &Array2<T>,
    y0: usize,
    path: &Path,
) -> Result<()> {
    let count = rows.dim().0;
    let written = if dataset.ndim() == 3 {
        dataset.write_slice(rows, ndarray::s![0, y0..y0 + count, ..])
    } else {
        dataset.write_slice(rows, ndarray::s![y0..y0 + count, ..])
    };
    written.in_file(path)
}

/// `[z][y][x]` to `[x][y][z]` (z fastest). Columns are taken 16 at a time so that every cache
/// line read from the input is used whole.
fn transpose_zyx_to_xyz(values: ArrayView3<f32>) -> Array3<f32> {
    const COLUMNS: usize = 16;
    let (nz, ny, nx) = values.dim();
    let input = values.as_standard_layout();
    let input = input.as_slice().expect("standard layout");
    let mut out = vec![0f32; nx * ny * nz];
    out.par_chunks_mut(COLUMNS * ny * nz).enumerate().for_each(|(block, columns)| {
        let x0 = block * COLUMNS;
        let width = columns.len() / (ny * nz);
        for y in 0..ny {
            for z in 0..nz {
                let source = &input[(z * ny + y) * nx + x0..][..width];
                for (offset, &value) in source.iter().enumerate() {
                    columns[(offset * ny + y) * nz + z] = value;
                }
            }
        }
    });
    Array3::from_shape_vec((nx, ny, nz), out).expect("sizes agree")
}
