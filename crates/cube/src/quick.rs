//! Opening a big cube without reading it all first: statistics estimated from a bounded sample
//! of planes, the coarsest level approximated from one plane per slab (a band of rows per cell
//! when the planes are huge: at most [`APPROXIMATE_READ_BYTES`]), and the exact ones from
//! one background pass over the file ([`Cube::exact_pass`]), which a [`DerivedCache`] keeps
//! for the next open (see `derived.rs`).

use ndarray::{s, Array3};
use serde::Serialize;

use crate::cube::{planes_per_slab, Cube};
use crate::error::Result;
use crate::geometry::Region;
use crate::level::{Level, SumCount};
use crate::stats::{Histogram, Statistics, StatsAccumulator};

/// The most an approximate level reads, whole: a 100 GB cube's coarsest level in seconds.
pub const APPROXIMATE_READ_BYTES: usize = 256 << 20;

/// How statistics were estimated, and how far the noise σ may be off.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Estimate {
    /// Planes (channels) read, evenly spaced along z.
    pub planes: usize,
    /// Of how many.
    pub of_planes: usize,
    /// Voxels read.
    pub voxels: u64,
    /// The relative standard error of the mean of the sampled planes' robust σ (1.4826 × MAD
    /// each): the spread of σ from plane to plane over √planes. None with one plane.
    pub plane_sigma_relative_error: Option<f64>,
}

/// The plane indices a sample of at most `budget_bytes` reads: evenly spaced, the middle of
/// each of `count` equal runs of planes.
pub(crate) fn sample_planes(planes: usize, plane_bytes: usize, budget_bytes: usize) -> Vec<usize> {
    let count = (budget_bytes / plane_bytes.max(1)).clamp(1, planes.max(1));
    (0..count).map(|i| ((2 * i + 1) * planes / (2 * count)).min(planes - 1)).collect()
}

/// 1.4826 × the median absolute deviation of the finite values (None when there are none).
fn robust_sigma(values: &[f32]) -> Option<f64> {
    let mut finite: Vec<f32> = values.iter().copied().filter(|v| v.is_finite()).collect();
    if finite.is_empty() {
        return None;
    }
    let middle = finite.len() / 2;
    let median = *finite.select_nth_unstable_by(middle, f32::total_cmp).1;
    for v in &mut finite {
        *v = (*v - median).abs();
    }
    let mad = *finite.select_nth_unstable_by(middle, f32::total_cmp).1;
    Some(1.4826 * mad as f64)
}

impl Cube {
    /// Statistics estimated from at most `budget_bytes` of evenly spaced whole planes (one
    /// plane at least; rows of the middle plane when a plane alone exceeds the budget). Counts
    /// and sums are scaled to the whole cube, so that fractions and the mean are the sample's;
    /// min and max are the sample's, inside the cube's true range.
    pub fn estimate_statistics(&self, budget_bytes: usize) -> Result<(Statistics, Estimate)> {
        let shape = self.shape();
        let plane_bytes = shape.x * shape.y * std::mem::size_of::<f32>();
        let mut regions = Vec::new();
        let planes = if plane_bytes <= budget_bytes {
            let planes = sample_planes(shape.z, plane_bytes, budget_bytes);
            for &z in &planes {
                regions.push(Region { start: [0, 0, z], end: [shape.x, shape.y, z + 1] });
            }
            planes.len()
        } else {
            let row_bytes = shape.x * std::mem::size_of::<f32>();
            for y in sample_planes(shape.y, row_bytes, budget_bytes) {
                let z = shape.z / 2;
                regions.push(Region { start: [0, y, z], end: [shape.x, y + 1, z + 1] });
            }
            1
        };
        let mut sample = Vec::new();
        let mut totals = StatsAccumulator::default();
        let mut sigmas = Vec::new();
        for region in &regions {
            let values = self.read_region(Level::FULL, region)?;
            let values = values.as_slice().expect("contiguous");
            totals.add_slice(values);
            if planes > 1 {
                sigmas.extend(robust_sigma(values));
            }
            sample.extend_from_slice(values);
        }
        let histogram = totals.range().map(|(min, max)| {
            let bins = Histogram::bin_count_for_plane(shape.x, shape.y);
            let mut histogram = Histogram::new(min as f64, max as f64, bins);
            histogram.add_all(sample.iter().copied());
            histogram
        });
        let mut stats = totals.finish(histogram);
        let read = sample.len() as u64;
        let scale = shape.voxel_count() as f64 / read.max(1) as f64;
        let scaled = |count: u64| (count as f64 * scale).round() as u64;
        stats.finite_count = scaled(stats.finite_count);
        stats.nan_count = scaled(stats.nan_count);
        stats.infinite_count = scaled(stats.infinite_count);
        stats.sum *= scale;
        stats.sum_sq *= scale;
        if let Some(histogram) = &mut stats.histogram {
            for count in &mut histogram.counts {
                *count = scaled(*count);
            }
        }
        let plane_sigma_relative_error = (sigmas.len() > 1).then(|| {
            let n = sigmas.len() as f64;
            let mean = sigmas.iter().sum::<f64>() / n;
            let variance = sigmas.iter().map(|s| (s - mean).powi(2)).sum::<f64>() / (n - 1.0);
            if mean > 0.0 {
                variance.sqrt() / n.sqrt() / mean
            } else {
                0.0
            }
        });
        let estimate =
            Estimate { planes, of_planes: shape.z, voxels: read, plane_sigma_relative_error };
        Ok((stats, estimate))
    }

    /// A box of `level` approximated from one full-resolution plane per output plane (the
    /// middle one of the planes it averages), each averaged over its XY cells as the exact
    /// level is — or, when that would read more than [`APPROXIMATE_READ_BYTES`] for the whole
    /// level (planes of many thousand pixels a side), over a band of rows in the middle of
    /// each cell, as many as the budget allows (one at least). Exact when the level's z factor
    /// is 1 and the band is the whole cell.
    pub fn approximate_region(&self, level: Level, region: &Region) -> Result<Array3<f32>> {
        self.approximate_region_within(level, region, APPROXIMATE_READ_BYTES)
    }

    fn approximate_region_within(
        &self,
        level: Level,
        region: &Region,
        budget_bytes: usize,
    ) -> Result<Array3<f32>> {
        let shape = self.shape();
        let full = level.full_region_of(region, shape);
        let (factor_xy, factor_z) = (level.xy as usize, level.z as usize);
        let level_shape = level.shape(shape);
        let one_row_per_cell = level_shape.z * level_shape.y * shape.x * std::mem::size_of::<f32>();
        let band = (budget_bytes / one_row_per_cell.max(1)).clamp(1, factor_xy);
        let mut out = Array3::<f32>::zeros(region.shape().array_dim());
        for (index, out_z) in (region.start[2]..region.end[2]).enumerate() {
            let first = out_z * factor_z;
            let last = ((out_z + 1) * factor_z).min(shape.z);
            let plane = (first + last - 1) / 2;
            if band == factor_xy {
                let slab = Region {
                    start: [full.start[0], full.start[1], plane],
                    end: [full.end[0], full.end[1], plane + 1],
                };
                let values = self.read_region(Level::FULL, &slab)?;
                let means = SumCount::of_values(values.view(), [factor_xy, factor_xy, 1]).means();
                out.slice_mut(s![index..index + 1, .., ..]).assign(&means);
                continue;
            }
            for (row, out_y) in (region.start[1]..region.end[1]).enumerate() {
                let cell_first = out_y * factor_xy;
                let cell_last = ((out_y + 1) * factor_xy).min(shape.y);
                let rows = band.min(cell_last - cell_first);
                let start = cell_first + (cell_last - cell_first - rows) / 2;
                let strip = Region {
                    start: [full.start[0], start, plane],
                    end: [full.end[0], start + rows, plane + 1],
                };
                let values = self.read_region(Level::FULL, &strip)?;
                let means = SumCount::of_values(values.view(), [factor_xy, rows, 1]).means();
                out.slice_mut(s![index..index + 1, row..row + 1, ..]).assign(&means);
            }
        }
        Ok(out)
    }

    /// One pass over the whole file: the exact `level` (the whole of it) and the statistics'
    /// running totals, then a second for the histogram over the exact range. `progress` is
    /// told the fraction done (0 to 1) as it goes.
    pub fn exact_pass(
        &self,
        level: Level,
        progress: &dyn Fn(f64),
    ) -> Result<(Array3<f32>, Statistics)> {
        let shape = self.shape();
        let plane_bytes = shape.x * shape.y * std::mem::size_of::<f32>();
        let factor_z = level.z as usize;
        let planes_per_slab = planes_per_slab(plane_bytes, factor_z);
        let level_shape = level.shape(shape);
        let mut out = Array3::<f32>::zeros(level_shape.full_region().shape().array_dim());
        let mut totals = StatsAccumulator::default();
        let slabs: Vec<Region> = (0..shape.z)
            .step_by(planes_per_slab)
            .map(|z| Region {
                start: [0, 0, z],
                end: [shape.x, shape.y, (z + planes_per_slab).min(shape.z)],
            })
            .collect();
        let steps = 2.0 * slabs.len() as f64;
        for (done, slab) in slabs.iter().enumerate() {
            let values = self.read_region(Level::FULL, slab)?;
            totals.add_slice(values.as_slice().expect("contiguous"));
            let means = SumCount::of_values(values.view(), level.factors()).means();
            let out_z = slab.start[2] / factor_z;
            out.slice_mut(s![out_z..out_z + means.dim().0, .., ..]).assign(&means);
            progress((done + 1) as f64 / steps);
        }
        let histogram = self.histogram_pass(slabs.iter().copied(), totals.range(), |done| {
            progress(0.5 + done as f64 / steps)
        })?;
        progress(1.0);
        Ok((out, totals.finish(histogram)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampled_planes_are_spread_and_bounded() {
        assert_eq!(sample_planes(100, 10, 40), vec![12, 37, 62, 87]);
        assert_eq!(sample_planes(3, 10, 1000), vec![0, 1, 2]);
        assert_eq!(sample_planes(7, 1000, 10), vec![3], "one plane at least");
        assert_eq!(sample_planes(1, 10, 10), vec![0]);
    }

    #[test]
    fn an_approximate_level_reads_the_middle_plane_and_within_a_budget_the_middle_rows() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("cube.fits");
        let shape = crate::Shape3::new(70, 45, 30);
        crate::synthetic::CubeSpec::radio(shape, 4)
            .write_fits(&path, crate::fits_writer::FitsSpec::float32(vec![]))
            .unwrap();
        let cube = Cube::open(&path).unwrap();
        let level = Level::new(4, 8).unwrap();
        let whole = level.shape(shape).full_region();
        let full = cube.read_region(Level::FULL, &shape.full_region()).unwrap();
        // Output (z, y, x) from plane z·8 + 3 (the middle of its eight; the last of four left
        // holds planes 24–29, middle 26); rows: all four of the cell, or the middle one.
        for (budget, band) in [(usize::MAX, 4usize), (1, 1)] {
            let got = cube.approximate_region_within(level, &whole, budget).unwrap();
            for ((z, y, x), &value) in got.indexed_iter() {
                let plane = (z * 8 + ((z * 8 + 8).min(30) - 1)) / 2;
                let rows = (y * 4..((y + 1) * 4).min(45)).collect::<Vec<_>>();
                let start = rows[0] + (rows.len() - band.min(rows.len())) / 2;
                let (mut sum, mut count) = (0f64, 0);
                for row in start..start + band.min(rows.len()) {
                    for column in x * 4..((x + 1) * 4).min(70) {
                        let v = full[[plane, row, column]];
                        if !v.is_nan() {
                            sum += v as f64;
                            count += 1;
                        }
                    }
                }
                let expected = if count == 0 { f32::NAN } else { (sum / count as f64) as f32 };
                assert!(
                    (value.is_nan() && expected.is_nan())
                        || (value - expected).abs() <= 1e-6 * expected.abs().max(1.0),
                    "budget {budget}: ({z}, {y}, {x}) {value} vs {expected}"
                );
            }
        }
    }

    #[test]
    fn robust_sigma_ignores_blanks_and_outliers() {
        let mut values: Vec<f32> = (0..1001).map(|i| (i as f32 - 500.0) / 500.0).collect();
        values.extend([f32::NAN, f32::INFINITY, 1e30]);
        // Uniform on [-1, 1]: MAD 0.5.
        let sigma = robust_sigma(&values).unwrap();
        assert!((sigma - 1.4826 * 0.5).abs() < 0.01, "{sigma}");
        assert_eq!(robust_sigma(&[f32::NAN]), None);
    }
}
