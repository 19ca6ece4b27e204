//! Source-finder masks: a cube of integer labels beside a data cube (SoFiA-2 writes one, 0 where
//! there is no source), read exactly, checked to lie on the data's grid, reduced for the coarse
//! levels a proxy shows, and measured per source against the data ([`measure_sources`]).
//!
//! Labels are read as float64 (`Datasource::read_labels`), which holds every 32-bit integer; a
//! blank (NaN, or an integer file's BLANK) is 0. A value that is not an integer from 0 to
//! [`MAX_LABEL`] is refused with the voxel it sits at: a mask is a labelling, and a float cube
//! passed as one by mistake must not be shown as a thousand sources.

use std::collections::{BTreeMap, HashMap};

use ndarray::Array3;

use crate::cube::{Cube, Format};
use crate::error::{invalid, Result};
use crate::geometry::Region;
use crate::level::Level;

/// The largest label a mask may hold: SoFiA-2 writes 32-bit signed labels.
pub const MAX_LABEL: u32 = i32::MAX as u32;

/// The most sources one mask may label: past it a reply of them would be hundreds of megabytes,
/// and the mask is more likely a cube of data than a source finder's labels.
pub const MAX_SOURCES: usize = 100_000;

/// A host's image reaches us as float32, exact for integers up to 2²⁴ only.
const FLOAT32_EXACT: f64 = 16_777_216.0;

impl Cube {
    /// The labels of a full-resolution box of this cube read as a mask, `[z][y][x]`.
    pub fn read_labels(&self, region: &Region) -> Result<Array3<u32>> {
        let values = self.read_label_values(region)?;
        let limit =
            if self.format() == Format::Host { FLOAT32_EXACT } else { f64::from(MAX_LABEL) };
        let dims = values.dim();
        let mut labels = Array3::<u32>::zeros(dims);
        for ((z, y, x), &value) in values.indexed_iter() {
            if value.is_nan() {
                continue;
            }
            if value.fract() != 0.0 || !(0.0..=limit).contains(&value) {
                let at = [x + region.start[0], y + region.start[1], z + region.start[2]];
                let why = if value.fract() != 0.0 || !value.is_finite() {
                    format!("holds {value}, not an integer label: a mask labels sources with integers, 0 for none")
                } else if value < 0.0 {
                    format!("holds {value}; labels are 0 (no source) or positive")
                } else if self.format() == Format::Host {
                    format!("holds {value}; a host's image is read as float32, exact only up to 16777216")
                } else {
                    format!("holds {value}, above the largest label {MAX_LABEL}")
                };
                return Err(invalid(self.path(), format!("mask voxel {at:?} {why}")));
            }
            labels[[z, y, x]] = value as u32;
        }
        Ok(labels)
    }

    /// The labels of a box of `level` (in its voxels): each voxel takes the label most of its
    /// full-resolution block carries, sources before background (so a source a proxy
    /// undersamples is still drawn), the smaller label on a tie.
    pub fn read_level_labels(&self, level: Level, region: &Region) -> Result<Array3<u32>> {
        self.check_level(level)?;
        if level == Level::FULL {
            return self.read_labels(region);
        }
        let factors = level.factors();
        let shape = self.shape().to_array();
        let full = Region {
            start: std::array::from_fn(|a| (region.start[a] * factors[a]).min(shape[a])),
            end: std::array::from_fn(|a| (region.end[a] * factors[a]).min(shape[a])),
        };
        let labels = self.read_labels(&full)?;
        let out_shape = region.shape();
        let mut out = Array3::<u32>::zeros(out_shape.array_dim());
        let mut counts: Vec<(u32, u32)> = Vec::new();
        let extent = full.shape().to_array();
        let span = |a: usize, i: usize| (i * factors[a])..((i + 1) * factors[a]).min(extent[a]);
        for ((z, y, x), cell) in out.indexed_iter_mut() {
            counts.clear();
            for fz in span(2, z) {
                for fy in span(1, y) {
                    for fx in span(0, x) {
                        let label = labels[[fz, fy, fx]];
                        if label == 0 {
                            continue;
                        }
                        match counts.iter_mut().find(|(l, _)| *l == label) {
                            Some((_, n)) => *n += 1,
                            None => counts.push((label, 1)),
                        }
                    }
                }
            }
            *cell = counts
                .iter()
                .max_by(|a, b| a.1.cmp(&b.1).then(b.0.cmp(&a.0)))
                .map_or(0, |&(label, _)| label);
        }
        Ok(out)
    }
}

/// Why `mask` cannot be the mask of `data`, when it cannot: another shape, or world axes that
/// differ (a mask without any world coordinates is taken on the data's grid).
pub fn mask_grid_mismatch(data: &Cube, mask: &Cube) -> Option<String> {
    if data.shape() != mask.shape() {
        return Some(format!(
            "the mask is {} voxels, the data {}: a mask must be on the data's grid",
            mask.shape(),
            data.shape()
        ));
    }
    let served = |cube: &Cube| -> Vec<Option<crate::header::Axis>> {
        let axes = &cube.axes().axes;
        [Some(0), Some(1), cube.z_axis()]
            .into_iter()
            .map(|axis| axis.and_then(|a| axes.get(a).cloned()))
            .collect()
    };
    let has_wcs = |cube: &Cube| cube.axes().axes.iter().any(|a| !a.ctype.trim().is_empty());
    if !has_wcs(mask) {
        return None;
    }
    let close = |a: f64, b: f64, scale: f64| (a - b).abs() <= 1e-6 * scale.abs().max(1e-300);
    for (index, (d, m)) in served(data).into_iter().zip(served(mask)).enumerate() {
        let (Some(d), Some(m)) = (d, m) else { continue };
        let axis = ["x", "y", "z"][index];
        if d.ctype.trim() != m.ctype.trim() {
            return Some(format!(
                "axis {axis}: the mask's CTYPE is {:?}, the data's {:?}",
                m.ctype.trim(),
                d.ctype.trim()
            ));
        }
        if !close(d.cdelt, m.cdelt, d.cdelt)
            || !close(d.crval, m.crval, d.cdelt)
            || (d.crpix - m.crpix).abs() > 1e-3
        {
            return Some(format!(
                "axis {axis} ({}): the mask has CRVAL {} CDELT {} CRPIX {}, the data CRVAL {} \
                 CDELT {} CRPIX {}: another grid",
                d.ctype.trim(),
                m.crval,
                m.cdelt,
                m.crpix,
                d.crval,
                d.cdelt,
                d.crpix
            ));
        }
    }
    None
}

/// One source of a mask, measured over the full resolution.
#[derive(Clone, Debug, PartialEq)]
pub struct MeasuredSource {
    /// Its label.
    pub id: u32,
    /// Voxels carrying the label.
    pub voxels: u64,
    /// Of those, the voxels whose data value is finite.
    pub finite: u64,
    /// The sum of the finite data values over its voxels.
    pub sum: f64,
    /// The largest finite data value; `None` when none is finite.
    pub peak: Option<f64>,
    /// The mean 0-based voxel position `[x, y, z]` weighted by the data value, over its voxels
    /// with positive finite values (SoFiA-2's x, y, z); `None` when there are none.
    pub centroid: Option<[f64; 3]>,
    /// The bounding box, half-open, `[x0, x1, y0, y1, z0, z1]`.
    pub bbox: [usize; 6],
    /// How many channels (z planes) hold at least one of its voxels.
    pub channels: u32,
}

/// Every source of a mask, by label.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MeasuredSources {
    /// Sorted by label.
    pub sources: Vec<MeasuredSource>,
    /// Voxels with a label (of any source).
    pub labelled_voxels: u64,
}

/// A compensated (Neumaier) sum: the totals of a million-voxel source stay exact to the last
/// digits, whatever order the bricks come in.
#[derive(Clone, Copy, Default)]
struct ExactSum {
    sum: f64,
    compensation: f64,
}

impl ExactSum {
    fn add(&mut self, value: f64) {
        let total = self.sum + value;
        self.compensation += if self.sum.abs() >= value.abs() {
            (self.sum - total) + value
        } else {
            (value - total) + self.sum
        };
        self.sum = total;
    }

    fn value(&self) -> f64 {
        self.sum + self.compensation
    }
}

struct Accumulator {
    voxels: u64,
    finite: u64,
    sum: ExactSum,
    peak: f64,
    weight: ExactSum,
    weighted: [ExactSum; 3],
    low: [usize; 3],
    high: [usize; 3],
    /// Per 64-channel slab (z / 64), the channels of it the source touches.
    channels: BTreeMap<usize, u64>,
}

impl Accumulator {
    fn new() -> Accumulator {
        Accumulator {
            voxels: 0,
            finite: 0,
            sum: ExactSum::default(),
            peak: f64::NEG_INFINITY,
            weight: ExactSum::default(),
            weighted: [ExactSum::default(); 3],
            low: [usize::MAX; 3],
            high: [0; 3],
            channels: BTreeMap::new(),
        }
    }

    fn finish(self, id: u32) -> MeasuredSource {
        let weight = self.weight.value();
        MeasuredSource {
            id,
            voxels: self.voxels,
            finite: self.finite,
            sum: self.sum.value(),
            peak: (self.finite > 0).then_some(self.peak),
            centroid: (weight > 0.0)
                .then(|| std::array::from_fn(|a| self.weighted[a].value() / weight)),
            bbox: [self.low[0], self.high[0], self.low[1], self.high[1], self.low[2], self.high[2]],
            channels: self.channels.values().map(|bits| bits.count_ones()).sum(),
        }
    }
}

/// Measures every source `mask` labels against `data` (on the same grid: see
/// [`mask_grid_mismatch`]) from the full resolution, reading each brick of both once. `stop` is
/// asked between bricks; `Ok(None)` when it said to stop.
pub fn measure_sources(
    data: &Cube,
    mask: &Cube,
    stop: &dyn Fn() -> bool,
) -> Result<Option<MeasuredSources>> {
    if let Some(why) = mask_grid_mismatch(data, mask) {
        return Err(invalid(mask.path(), why));
    }
    let grid = crate::BrickGrid::new(data.shape());
    let mut sources: HashMap<u32, Accumulator> = HashMap::new();
    let mut labelled = 0u64;
    for index in 0..grid.brick_count() {
        if stop() {
            return Ok(None);
        }
        let region =
            grid.region_of(crate::BrickId(index as u32)).expect("an id below the brick count");
        let labels = mask.read_labels(&region)?;
        if labels.iter().all(|&label| label == 0) {
            continue;
        }
        let values = data.read_region(Level::FULL, &region)?;
        for (((z, y, x), &label), &value) in labels.indexed_iter().zip(values.iter()) {
            if label == 0 {
                continue;
            }
            labelled += 1;
            if sources.len() == MAX_SOURCES && !sources.contains_key(&label) {
                return Err(invalid(
                    mask.path(),
                    format!("the mask labels more than {MAX_SOURCES} sources; is it a mask?"),
                ));
            }
            let source = sources.entry(label).or_insert_with(Accumulator::new);
            let at = [x + region.start[0], y + region.start[1], z + region.start[2]];
            source.voxels += 1;
            for (axis, &position) in at.iter().enumerate() {
                source.low[axis] = source.low[axis].min(position);
                source.high[axis] = source.high[axis].max(position + 1);
            }
            *source.channels.entry(at[2] / 64).or_default() |= 1 << (at[2] % 64);
            let value = f64::from(value);
            if value.is_finite() {
                source.finite += 1;
                source.sum.add(value);
                source.peak = source.peak.max(value);
                if value > 0.0 {
                    source.weight.add(value);
                    for (axis, sum) in source.weighted.iter_mut().enumerate() {
                        sum.add(value * at[axis] as f64);
                    }
                }
            }
        }
    }
    let mut measured: Vec<MeasuredSource> =
        sources.into_iter().map(|(id, source)| source.finish(id)).collect();
    measured.sort_by_key(|source| source.id);
    Ok(Some(MeasuredSources { sources: measured, labelled_voxels: labelled }))
}
