//! `cvol convert`: FITS in, an IDIA-schema HDF5 file that CARTA opens out, plus the 3-D pyramid.
//!
//! The input is read twice, never held whole:
//!
//! 1. **By channel slabs** (as many whole channels as fit in the budget): `/0/DATA`, the XY
//!    mipmaps `MipMaps/DATA/DATA_XY_<m>`, per-channel statistics and histograms
//!    (`Statistics/XY`), and the cube's running totals. Channel order matches `/0/DATA`'s
//!    chunks (one channel plane each), so every chunk is written once, whole.
//! 2. **By row strips** (all channels of a few rows, the strip height a multiple of the largest
//!    XY factor so no pyramid cell straddles two strips): `SwizzledData` (the transpose, z
//!    fastest), per-spaxel statistics (`Statistics/Z`), the cube histogram (its range is known
//!    after pass 1) and every level of the 3-D pyramid except the full cube. Levels are built
//!    from one another's f64 sums and counts, so each is the exact NaN-ignoring mean of the
//!    full-resolution voxels it covers. A level's rows are staged until a whole row of 64³
//!    chunks is complete, so every chunk is written once.
//!
//! Peak memory (a bound, not a target; `docs/benchmarks.md` has the measurement):
//! `slab + 2.75·strip + staging`, where the slab is `max(budget, one channel)`, the strip is
//! `max(budget, A·nx·nz·4)` bytes for the largest XY factor `A`, and the staging holds at most 64
//! rows of each level: `≤ 64·nx·nz·4·(Σ 1/a)·(Σ 1/b) ≤ 1 KiB·nx·nz`, capped by the pyramid's
//! total size. For a 512³ cube that is about 64 + 90 + 150 MiB.
//!
//! The file is written under a temporary name beside the output and renamed on success; on any
//! error the temporary file is removed and nothing is left at the output path.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use ndarray::{s, Array1, Array2, Array3, ArrayView3, Axis};
use rayon::prelude::*;

use crate::cube::{Cube, Format};
use crate::error::{invalid, CubeError, Hdf5Context, Result};
use crate::fits::FitsCube;
use crate::geometry::{Region, Shape3};
use crate::header::HeaderValue;
use crate::idia::{PYRAMID_GROUP, PYRAMID_LAYOUT_VERSION};
use crate::level::{Level, LevelLadder, SumCount};
use crate::stats::{Histogram, StatsAccumulator};
use crate::BRICK_SIZE;

/// Converter settings.
pub struct ConvertOptions {
    /// Bytes of input one step may hold (default 64 MiB); see the module documentation.
    pub budget_bytes: usize,
    /// Called with the fraction done (0 to 1) and the phase's name, from the converting thread.
    pub progress: Option<Box<dyn Fn(f64, &str) + Send + Sync>>,
}

impl Default for ConvertOptions {
    fn default() -> Self {
        Self { budget_bytes: 64 << 20, progress: None }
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

/// Converts FITS `input` to IDIA HDF5 `output` (see the module documentation).
pub fn convert(input: &Path, output: &Path, options: &ConvertOptions) -> Result<ConvertReport> {
    let started = Instant::now();
    let cube = Cube::open(input)?;
    let fits = match cube.format() {
        Format::Fits | Format::FitsGzip => cube.fits().expect("a FITS cube"),
        Format::Hdf5 => return Err(invalid(input, "is already HDF5; convert reads FITS")),
    };
    let temporary = TemporaryOutput::new(output)?;
    let mut writer = Writer::create(&temporary.path, fits, options)?;
    writer.write_header(fits)?;
    writer.channel_pass(fits)?;
    writer.strip_pass(fits)?;
    let report_levels = writer.pyramid_levels.clone();
    let mipmaps = writer.mipmap_factors.clone();
    writer.finish()?;
    let output_bytes = temporary.commit(output)?;
    let input_bytes = std::fs::metadata(input).map(|m| m.len()).unwrap_or(0);
    Ok(ConvertReport {
        shape: cube.shape(),
        input_bytes,
        output_bytes,
        levels: report_levels,
        mipmaps,
        notes: cube.notes().to_vec(),
        elapsed: started.elapsed(),
    })
}

/// The temporary file beside the output, removed unless committed.
struct TemporaryOutput {
    path: PathBuf,
    committed: bool,
}

impl TemporaryOutput {
    fn new(output: &Path) -> Result<Self> {
        let name = output
            .file_name()
            .ok_or_else(|| invalid(output, "the output path names no file"))?
            .to_string_lossy();
        let path = output.with_file_name(format!(".{name}.partial-{}", std::process::id()));
        Ok(Self { path, committed: false })
    }

    fn commit(mut self, output: &Path) -> Result<u64> {
        std::fs::rename(&self.path, output)
            .map_err(|cause| CubeError::Io { path: output.to_path_buf(), cause })?;
        self.committed = true;
        Ok(std::fs::metadata(output).map(|m| m.len()).unwrap_or(0))
    }
}

impl Drop for TemporaryOutput {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

/// A level of the pyramid being written, with the rows not yet flushed.
struct PyramidLevel {
    level: Level,
    dataset: hdf5::Dataset,
    shape: Shape3,
    /// Staged rows `[z][row][x]`, holding level rows `staged_from..staged_from + staged_rows`.
    staging: Array3<f32>,
    staged_from: usize,
    staged_rows: usize,
}

impl PyramidLevel {
    fn push_rows(&mut self, rows: ArrayView3<f32>, path: &Path) -> Result<()> {
        let count = rows.dim().1;
        let capacity = self.staging.dim().1;
        let mut done = 0;
        while done < count {
            let take = (capacity - self.staged_rows).min(count - done);
            self.staging
                .slice_mut(s![.., self.staged_rows..self.staged_rows + take, ..])
                .assign(&rows.slice(s![.., done..done + take, ..]));
            self.staged_rows += take;
            done += take;
            if self.staged_rows == capacity || self.staged_from + self.staged_rows == self.shape.y {
                self.flush(path)?;
            }
        }
        Ok(())
    }

    fn flush(&mut self, path: &Path) -> Result<()> {
        if self.staged_rows == 0 {
            return Ok(());
        }
        let (from, rows) = (self.staged_from, self.staged_rows);
        self.dataset
            .write_slice(
                &self.staging.slice(s![.., ..rows, ..]).as_standard_layout(),
                s![.., from..from + rows, ..],
            )
            .in_file(path)?;
        self.staged_from += rows;
        self.staged_rows = 0;
        Ok(())
    }
}

struct Writer<'a> {
    path: PathBuf,
    options: &'a ConvertOptions,
    file: hdf5::File,
    root: hdf5::Group,
    shape: Shape3,
    /// True when `/0/DATA` and the statistics carry a leading Stokes axis.
    four_d: bool,
    data: hdf5::Dataset,
    mipmaps: Vec<(u32, hdf5::Dataset)>,
    mipmap_factors: Vec<u32>,
    ladder: LevelLadder,
    pyramid_levels: Vec<Level>,
    cube_totals: StatsAccumulator,
    channel_stats: Vec<StatsAccumulator>,
    channel_histograms: Array2<i64>,
}

fn chunked_like_fits2idia(
    builder: hdf5::DatasetBuilderEmptyShape,
    x: usize,
    y: usize,
    four_d: bool,
    z: usize,
) -> hdf5::DatasetBuilderEmptyShape {
    // fits2idia chunks planes of images at least 512 × 512 and leaves smaller ones contiguous.
    if x >= 512 && y >= 512 {
        if four_d {
            builder.chunk([1, 1.min(z), 512, 512])
        } else {
            builder.chunk([1.min(z), 512, 512])
        }
    } else {
        builder
    }
}

impl<'a> Writer<'a> {
    fn create(path: &Path, fits: &FitsCube, options: &'a ConvertOptions) -> Result<Self> {
        // Swizzled writes are runs of a few KiB; with HDF5's default 64 KiB sieve buffer each run
        // would first read back the file region it lands in. A small sieve writes them directly.
        let file = hdf5::File::with_options()
            .with_fapl(|fapl| fapl.sieve_buf_size(4096))
            .create(path)
            .in_file(path)?;
        let root = file.create_group("0").in_file(path)?;
        let shape = fits.shape;
        let four_d = fits.header.number("NAXIS").map_or(false, |n| n >= 4.0);
        let dims = |x: usize, y: usize| -> Vec<usize> {
            if four_d {
                vec![1, shape.z, y, x]
            } else {
                vec![shape.z, y, x]
            }
        };
        let data = chunked_like_fits2idia(
            root.new_dataset::<f32>().shape(dims(shape.x, shape.y)),
            shape.x,
            shape.y,
            four_d,
            shape.z,
        )
        .create("DATA")
        .in_file(path)?;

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
                let dataset = chunked_like_fits2idia(
                    group.new_dataset::<f32>().shape(dims(width, height)),
                    width,
                    height,
                    four_d,
                    shape.z,
                )
                .create(format!("DATA_XY_{factor}").as_str())
                .in_file(path)?;
                mipmaps.push((factor, dataset));
            }
        }
        let bins = Histogram::bin_count_for_plane(shape.x, shape.y);
        Ok(Self {
            path: path.to_path_buf(),
            options,
            file,
            root,
            shape,
            four_d,
            data,
            mipmap_factors: mipmaps.iter().map(|(m, _)| *m).collect(),
            mipmaps,
            ladder: LevelLadder::for_shape(shape),
            pyramid_levels: Vec::new(),
            cube_totals: StatsAccumulator::default(),
            channel_stats: vec![StatsAccumulator::default(); shape.z],
            channel_histograms: Array2::zeros((shape.z, bins)),
        })
    }

    fn progress(&self, fraction: f64, phase: &str) {
        if let Some(report) = &self.options.progress {
            report(fraction.clamp(0.0, 1.0), phase);
        }
    }

    /// The FITS header as typed scalar attributes on `/0`, as fits2idia writes them.
    fn write_header(&mut self, fits: &FitsCube) -> Result<()> {
        let path = self.path.clone();
        write_string_attribute(&self.root, "SCHEMA_VERSION", "0.3", &path)?;
        write_string_attribute(&self.root, "HDF5_CONVERTER", "cvol convert (carta-volume)", &path)?;
        write_string_attribute(
            &self.root,
            "HDF5_CONVERTER_VERSION",
            env!("CARGO_PKG_VERSION"),
            &path,
        )?;
        // Integer input is stored as scaled float32: the scaling keywords no longer apply.
        let integer_input = fits.bitpix > 0;
        for (key, value) in &fits.header.cards {
            if self.root.attr(key).is_ok() {
                continue;
            }
            let value = match key.as_str() {
                "BITPIX" => HeaderValue::Integer(-32),
                "BSCALE" | "BZERO" | "BLANK" if integer_input => continue,
                "NAXIS4" if self.four_d => HeaderValue::Integer(1),
                _ => value.clone(),
            };
            let written = match &value {
                HeaderValue::String(text) => write_string_attribute(&self.root, key, text, &path),
                HeaderValue::Logical(flag) => {
                    scalar_attribute(&self.root, key, u8::from(*flag), &path)
                }
                HeaderValue::Integer(number) => scalar_attribute(&self.root, key, *number, &path),
                HeaderValue::Float(number) => scalar_attribute(&self.root, key, *number, &path),
            };
            written?;
        }
        Ok(())
    }

    fn write_box(
        &self,
        dataset: &hdf5::Dataset,
        values: ArrayView3<f32>,
        start: [usize; 3],
    ) -> Result<()> {
        let (nz, ny, nx) = values.dim();
        let [z, y, x] = start;
        let written = if dataset.ndim() == 4 {
            dataset.write_slice(values, s![0, z..z + nz, y..y + ny, x..x + nx])
        } else {
            dataset.write_slice(values, s![z..z + nz, y..y + ny, x..x + nx])
        };
        written.in_file(&self.path)
    }

    fn channel_pass(&mut self, fits: &FitsCube) -> Result<()> {
        let shape = self.shape;
        let plane = shape.x * shape.y;
        let planes_per_slab = (self.options.budget_bytes / (plane * 4).max(1)).clamp(1, shape.z);
        let bins = self.channel_histograms.dim().1;
        let (mut read_time, mut write_time, mut statistics_time, mut mipmap_time) =
            (Duration::ZERO, Duration::ZERO, Duration::ZERO, Duration::ZERO);
        for z0 in (0..shape.z).step_by(planes_per_slab) {
            let z1 = (z0 + planes_per_slab).min(shape.z);
            let started = Instant::now();
            let slab =
                fits.read_region(&Region { start: [0, 0, z0], end: [shape.x, shape.y, z1] })?;
            read_time += started.elapsed();
            let started = Instant::now();
            self.write_box(&self.data, slab.view(), [z0, 0, 0])?;
            write_time += started.elapsed();
            let started = Instant::now();

            // Statistics and histograms, one channel per task.
            let per_channel: Vec<(StatsAccumulator, Vec<i64>)> = slab
                .axis_iter(Axis(0))
                .into_par_iter()
                .map(|channel| {
                    let values = channel.as_slice().expect("contiguous plane");
                    let mut stats = StatsAccumulator::default();
                    stats.add_slice(values);
                    let mut counts = vec![0i64; bins];
                    if let Some((min, max)) = stats.range() {
                        let mut histogram = Histogram::new(min as f64, max as f64, bins);
                        histogram.add_all(values.iter().copied());
                        counts = histogram.counts.iter().map(|&c| c as i64).collect();
                    }
                    (stats, counts)
                })
                .collect();
            for (offset, (stats, counts)) in per_channel.into_iter().enumerate() {
                self.cube_totals.merge(&stats);
                self.channel_stats[z0 + offset] = stats;
                self.channel_histograms.row_mut(z0 + offset).assign(&Array1::from(counts));
            }

            statistics_time += started.elapsed();
            let started = Instant::now();
            let mut sums: Option<SumCount> = None;
            for (factor, dataset) in &self.mipmaps {
                let next = match &sums {
                    None => {
                        SumCount::of_values(slab.view(), [*factor as usize, *factor as usize, 1])
                    }
                    Some(previous) => previous.reduce([2, 2, 1]),
                };
                self.write_box(dataset, next.means().view(), [z0, 0, 0])?;
                sums = Some(next);
            }
            mipmap_time += started.elapsed();
            self.progress(0.45 * z1 as f64 / shape.z as f64, "channels");
        }
        tracing::info!(?read_time, ?write_time, ?statistics_time, ?mipmap_time, "channel pass");
        self.write_plane_statistics()?;
        Ok(())
    }

    fn write_plane_statistics(&self) -> Result<()> {
        let path = &self.path;
        let group = self
            .root
            .create_group("Statistics")
            .and_then(|g| g.create_group("XY"))
            .in_file(path)?;
        let z = self.shape.z;
        let field = |pick: fn(&StatsAccumulator) -> f32| -> Vec<f32> {
            self.channel_stats.iter().map(pick).collect()
        };
        let dims = |extra: &[usize]| -> Vec<usize> {
            let mut dims = if self.four_d { vec![1, z] } else { vec![z] };
            dims.extend_from_slice(extra);
            dims
        };
        write_array(
            &group,
            "MIN",
            &field(|a| if a.finite_count == 0 { f32::NAN } else { a.min }),
            &dims(&[]),
            path,
        )?;
        write_array(
            &group,
            "MAX",
            &field(|a| if a.finite_count == 0 { f32::NAN } else { a.max }),
            &dims(&[]),
            path,
        )?;
        write_array(&group, "SUM", &field(|a| a.sum as f32), &dims(&[]), path)?;
        write_array(&group, "SUM_SQ", &field(|a| a.sum_sq as f32), &dims(&[]), path)?;
        let nan_counts: Vec<i64> =
            self.channel_stats.iter().map(|a| (a.nan_count + a.infinite_count) as i64).collect();
        write_array(&group, "NAN_COUNT", &nan_counts, &dims(&[]), path)?;
        let bins = self.channel_histograms.dim().1;
        write_array(
            &group,
            "HISTOGRAM",
            self.channel_histograms.as_slice().expect("contiguous"),
            &dims(&[bins]),
            path,
        )?;
        Ok(())
    }

    fn strip_pass(&mut self, fits: &FitsCube) -> Result<()> {
        let shape = self.shape;
        let path = self.path.clone();
        let largest_xy = *self.ladder.xy.last().unwrap() as usize;
        let row_bytes = shape.x * shape.z * 4;
        // Strips as thin as the pyramid allows (a multiple of the largest XY factor) while
        // each read stays a few MiB: the finer levels' f64 sums are 3× the strip's size, and a
        // taller strip buys nothing once reads are that large.
        let rows_for_a_few_mib = ((4 << 20) / row_bytes.max(1)).max(1);
        let strip_rows = rows_for_a_few_mib
            .next_multiple_of(largest_xy)
            .min(shape.y.next_multiple_of(largest_xy));
        let mut times = PhaseTimes::default();

        let swizzled = if shape.z > 1 {
            let group = self.root.create_group("PermutedData").in_file(&path)?;
            let (name, dims) = if self.four_d {
                ("ZYXW", vec![1, shape.x, shape.y, shape.z])
            } else {
                ("ZYX", vec![shape.x, shape.y, shape.z])
            };
            let dataset = group.new_dataset::<f32>().shape(dims).create(name).in_file(&path)?;
            self.root.link_hard("PermutedData", "SwizzledData").in_file(&path)?;
            Some(dataset)
        } else {
            None
        };

        let pyramid_group = self.root.create_group(PYRAMID_GROUP).in_file(&path)?;
        scalar_attribute(&pyramid_group, "LAYOUT_VERSION", PYRAMID_LAYOUT_VERSION, &path)?;
        scalar_attribute(&pyramid_group, "BRICK_SIZE", BRICK_SIZE as i64, &path)?;
        write_string_attribute(
            &pyramid_group,
            "MEAN",
            "NaN-ignoring mean over xy*xy*z full-resolution voxels",
            &path,
        )?;
        let mut levels: Vec<PyramidLevel> = Vec::new();
        for level in self.ladder.levels() {
            if level == Level::FULL {
                continue;
            }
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
                .in_file(&path)?;
            scalar_attribute(&dataset, "XY_FACTOR", level.xy as i64, &path)?;
            scalar_attribute(&dataset, "Z_FACTOR", level.z as i64, &path)?;
            let staging_rows = BRICK_SIZE.min(level_shape.y);
            levels.push(PyramidLevel {
                level,
                dataset,
                shape: level_shape,
                staging: Array3::zeros((level_shape.z, staging_rows, level_shape.x)),
                staged_from: 0,
                staged_rows: 0,
            });
            self.pyramid_levels.push(level);
        }

        let cube_range = self.cube_totals.range();
        let bins = Histogram::bin_count_for_plane(shape.x, shape.y);
        let mut cube_histogram =
            cube_range.map(|(min, max)| Histogram::new(min as f64, max as f64, bins));
        let plane_dims = |dims: &mut Vec<usize>| {
            if self.four_d {
                dims.insert(0, 1)
            }
        };
        let mut spaxel_dims = vec![shape.y, shape.x];
        plane_dims(&mut spaxel_dims);
        let spaxel_group =
            self.root.group("Statistics").and_then(|g| g.create_group("Z")).in_file(&path)?;
        let spaxel_min = spaxel_group
            .new_dataset::<f32>()
            .shape(spaxel_dims.clone())
            .create("MIN")
            .in_file(&path)?;
        let spaxel_max = spaxel_group
            .new_dataset::<f32>()
            .shape(spaxel_dims.clone())
            .create("MAX")
            .in_file(&path)?;
        let spaxel_sum = spaxel_group
            .new_dataset::<f32>()
            .shape(spaxel_dims.clone())
            .create("SUM")
            .in_file(&path)?;
        let spaxel_sum_sq = spaxel_group
            .new_dataset::<f32>()
            .shape(spaxel_dims.clone())
            .create("SUM_SQ")
            .in_file(&path)?;
        let spaxel_nan = spaxel_group
            .new_dataset::<i64>()
            .shape(spaxel_dims.clone())
            .create("NAN_COUNT")
            .in_file(&path)?;

        for y0 in (0..shape.y).step_by(strip_rows) {
            let y1 = (y0 + strip_rows).min(shape.y);
            let started = Instant::now();
            let strip =
                fits.read_region(&Region { start: [0, y0, 0], end: [shape.x, y1, shape.z] })?;
            times.read += started.elapsed();
            let started = Instant::now();
            let rows = y1 - y0;

            // Per-spaxel statistics over all channels, one row per task.
            let spaxels: Vec<StatsAccumulator> = (0..rows)
                .into_par_iter()
                .flat_map_iter(|row| {
                    let mut accs = vec![StatsAccumulator::default(); shape.x];
                    for channel in strip.axis_iter(Axis(0)) {
                        for (acc, &v) in accs.iter_mut().zip(channel.row(row).iter()) {
                            acc.add(v);
                        }
                    }
                    accs
                })
                .collect();
            let plane = |pick: &dyn Fn(&StatsAccumulator) -> f32| -> Array2<f32> {
                Array2::from_shape_vec((rows, shape.x), spaxels.iter().map(pick).collect())
                    .expect("sizes agree")
            };
            let empty_nan =
                |a: &StatsAccumulator, v: f32| if a.finite_count == 0 { f32::NAN } else { v };
            self.write_rows(&spaxel_min, plane(&|a| empty_nan(a, a.min)), y0)?;
            self.write_rows(&spaxel_max, plane(&|a| empty_nan(a, a.max)), y0)?;
            self.write_rows(&spaxel_sum, plane(&|a| a.sum as f32), y0)?;
            self.write_rows(&spaxel_sum_sq, plane(&|a| a.sum_sq as f32), y0)?;
            let nan_counts = Array2::from_shape_vec(
                (rows, shape.x),
                spaxels.iter().map(|a| (a.nan_count + a.infinite_count) as i64).collect(),
            )
            .expect("sizes agree");
            self.write_rows(&spaxel_nan, nan_counts, y0)?;

            times.spaxel_statistics += started.elapsed();
            let started = Instant::now();
            if let Some(histogram) = cube_histogram.as_mut() {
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
                    for (total, count) in histogram.counts.iter_mut().zip(counts) {
                        *total += count;
                    }
                }
            }

            times.histogram += started.elapsed();
            let started = Instant::now();
            if let Some(dataset) = &swizzled {
                let transposed = transpose_zyx_to_xyz(strip.view());
                let written = if self.four_d {
                    dataset.write_slice(&transposed, s![0, .., y0..y1, ..])
                } else {
                    dataset.write_slice(&transposed, s![.., y0..y1, ..])
                };
                written.in_file(&path)?;
            }

            times.swizzle += started.elapsed();
            let started = Instant::now();
            self.pyramid_rows(strip.view(), &mut levels)?;
            times.pyramid += started.elapsed();
            self.progress(0.45 + 0.55 * y1 as f64 / shape.y as f64, "rows");
        }
        for level in &mut levels {
            level.flush(&path)?;
        }
        tracing::info!(?times, strip_rows, "row pass");
        self.write_cube_statistics(cube_histogram)?;
        Ok(())
    }

    fn write_rows<T: hdf5::H5Type>(
        &self,
        dataset: &hdf5::Dataset,
        rows: Array2<T>,
        y0: usize,
    ) -> Result<()> {
        let count = rows.dim().0;
        let written = if dataset.ndim() == 3 {
            dataset.write_slice(&rows, s![0, y0..y0 + count, ..])
        } else {
            dataset.write_slice(&rows, s![y0..y0 + count, ..])
        };
        written.in_file(&self.path)
    }

    /// Every pyramid level's rows for one strip, each XY step built from the previous one's
    /// sums and each Z step from the same XY factor's previous Z step.
    fn pyramid_rows(&self, strip: ArrayView3<f32>, levels: &mut [PyramidLevel]) -> Result<()> {
        let mut xy_sums: Option<SumCount> = None;
        for &xy in &self.ladder.xy {
            let base = match (&xy_sums, xy) {
                (_, 1) => None,
                (None, _) => Some(SumCount::of_values(strip, [xy as usize, xy as usize, 1])),
                (Some(previous), _) => Some(previous.reduce([2, 2, 1])),
            };
            let mut z_sums: Option<SumCount> = None;
            for &z in &self.ladder.z {
                let level = Level { xy, z };
                let sums = match (&base, &z_sums, z) {
                    (_, _, 1) => base.clone(),
                    (None, None, _) => Some(SumCount::of_values(strip, [1, 1, z as usize])),
                    (_, Some(previous), _) => Some(previous.reduce([1, 1, 2])),
                    (Some(b), None, _) => Some(b.reduce([1, 1, z as usize])),
                };
                if let Some(sums) = &sums {
                    let target = levels
                        .iter_mut()
                        .find(|l| l.level == level)
                        .expect("every level has a dataset");
                    target.push_rows(sums.means().view(), &self.path)?;
                }
                z_sums = sums;
            }
            if base.is_some() {
                xy_sums = base;
            }
        }
        Ok(())
    }

    fn write_cube_statistics(&self, histogram: Option<Histogram>) -> Result<()> {
        let path = &self.path;
        let group =
            self.root.group("Statistics").and_then(|g| g.create_group("XYZ")).in_file(path)?;
        let totals = &self.cube_totals;
        let (min, max) = totals.range().unwrap_or((f32::NAN, f32::NAN));
        let dims: Vec<usize> = if self.four_d { vec![1] } else { vec![] };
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
        let mut histogram_dims = dims.clone();
        histogram_dims.push(counts.len());
        write_array(&group, "HISTOGRAM", &counts, &histogram_dims, path)?;
        Ok(())
    }

    fn finish(self) -> Result<()> {
        let path = self.path.clone();
        self.file.flush().in_file(&path)?;
        drop(self);
        Ok(())
    }
}

/// Where the row pass spends its time (logged at info level; `CVOL_LOG=info`).
#[derive(Debug, Default)]
struct PhaseTimes {
    read: Duration,
    spaxel_statistics: Duration,
    histogram: Duration,
    swizzle: Duration,
    pyramid: Duration,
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

fn scalar_attribute<T: hdf5::H5Type>(
    location: &hdf5::Location,
    name: &str,
    value: T,
    path: &Path,
) -> Result<()> {
    location.new_attr::<T>().create(name).and_then(|attr| attr.write_scalar(&value)).in_file(path)
}

/// A 256-byte NUL-terminated ASCII scalar attribute, byte for byte what fits2idia writes (a
/// padded FixedAscii would be NULLPAD, which some readers show with trailing garbage).
fn write_string_attribute(
    location: &hdf5::Location,
    name: &str,
    value: &str,
    path: &Path,
) -> Result<()> {
    use hdf5_sys::h5a::{H5Aclose, H5Acreate2, H5Awrite};
    use hdf5_sys::h5p::H5P_DEFAULT;
    use hdf5_sys::h5s::{H5S_class_t, H5Sclose, H5Screate};
    use hdf5_sys::h5t::{
        H5T_cset_t, H5T_str_t, H5Tclose, H5Tcopy, H5Tset_cset, H5Tset_size, H5Tset_strpad, H5T_C_S1,
    };
    const SIZE: usize = 256;
    let mut buffer = [0u8; SIZE];
    let ascii: Vec<u8> =
        value.bytes().map(|b| if b.is_ascii() { b } else { b'?' }).take(SIZE - 1).collect();
    buffer[..ascii.len()].copy_from_slice(&ascii);
    let name_c = std::ffi::CString::new(name)
        .map_err(|_| invalid(path, format!("attribute name {name:?} has a NUL byte")))?;
    let status = hdf5::sync::sync(|| unsafe {
        let string_type = H5Tcopy(*H5T_C_S1);
        H5Tset_size(string_type, SIZE);
        H5Tset_strpad(string_type, H5T_str_t::H5T_STR_NULLTERM);
        H5Tset_cset(string_type, H5T_cset_t::H5T_CSET_ASCII);
        let space = H5Screate(H5S_class_t::H5S_SCALAR);
        let attribute = H5Acreate2(
            location.id(),
            name_c.as_ptr(),
            string_type,
            space,
            H5P_DEFAULT,
            H5P_DEFAULT,
        );
        let status = if attribute < 0 {
            -1
        } else {
            H5Awrite(attribute, string_type, buffer.as_ptr().cast())
        };
        if attribute >= 0 {
            H5Aclose(attribute);
        }
        H5Sclose(space);
        H5Tclose(string_type);
        status
    });
    if status < 0 {
        return Err(invalid(path, format!("could not write attribute {name}")));
    }
    Ok(())
}

fn write_array<T: hdf5::H5Type>(
    group: &hdf5::Group,
    name: &str,
    values: &[T],
    dims: &[usize],
    path: &Path,
) -> Result<()> {
    let dataset = group.new_dataset::<T>().shape(dims.to_vec()).create(name).in_file(path)?;
    let array = ndarray::ArrayView::from_shape(ndarray::IxDyn(dims), values).map_err(|_| {
        invalid(path, format!("{name}: {} values do not fill {dims:?}", values.len()))
    })?;
    dataset.write(array).in_file(path)
}
