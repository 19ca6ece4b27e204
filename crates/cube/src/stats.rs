//! Statistics of a cube, a channel or a spaxel, as CARTA and fits2idia define them.
//!
//! Min, max, sum and sum of squares are over finite values only. `nan_count` counts NaN,
//! `infinite_count` counts ±Inf; the IDIA file's `NAN_COUNT` holds their total (every value that
//! is not finite), because CARTA derives the number of valid pixels from it and the sums exclude
//! both.

use serde::Serialize;

/// A histogram of finite values over `[min, max]` in equal bins; a value equal to `max` falls in
/// the last bin.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Histogram {
    /// Lower edge of the first bin.
    pub min: f64,
    /// Upper edge of the last bin.
    pub max: f64,
    /// Counts per bin.
    pub counts: Vec<u64>,
}

impl Histogram {
    /// An empty histogram of `bins` bins over `[min, max]`.
    pub fn new(min: f64, max: f64, bins: usize) -> Self {
        Self { min, max, counts: vec![0; bins.max(1)] }
    }

    /// The number of bins fits2idia and CARTA use for an `width × height` plane:
    /// `max(int(sqrt(width · height)), 2)`.
    pub fn bin_count_for_plane(width: usize, height: usize) -> usize {
        (((width * height) as f64).sqrt() as usize).max(2)
    }

    /// The bin `value` falls in, or `None` for a non-finite value or one outside the range.
    #[inline]
    pub fn bin_of(&self, value: f32) -> Option<usize> {
        self.binning().bin(value)
    }

    /// Counts every finite value of `values`.
    pub fn add_all(&mut self, values: impl IntoIterator<Item = f32>) {
        // The width is worked out once, not per value (this runs over every voxel twice in a
        // conversion).
        let binning = self.binning();
        for value in values {
            if let Some(bin) = binning.bin(value) {
                self.counts[bin] += 1;
            }
        }
    }

    fn binning(&self) -> Binning {
        let bins = self.counts.len();
        Binning {
            min: self.min,
            max: self.max,
            width: (self.max - self.min) / bins as f64,
            last: bins - 1,
        }
    }
}

/// fits2idia's binning rule: `(v - min) / width`, the maximum in the last bin.
struct Binning {
    min: f64,
    max: f64,
    width: f64,
    last: usize,
}

impl Binning {
    #[inline]
    fn bin(&self, value: f32) -> Option<usize> {
        let v = value as f64;
        // A range test, so NaN and ±Inf fall out without a separate check.
        if !(v >= self.min && v <= self.max) {
            return None;
        }
        Some(if self.width > 0.0 {
            (((v - self.min) / self.width) as usize).min(self.last)
        } else {
            0
        })
    }
}

/// Statistics of a set of voxels.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Statistics {
    /// Smallest finite value (NaN when there is none).
    pub min: f64,
    /// Largest finite value (NaN when there is none).
    pub max: f64,
    /// Sum of finite values, accumulated in f64.
    pub sum: f64,
    /// Sum of squares of finite values, accumulated in f64.
    pub sum_sq: f64,
    /// Number of finite values.
    pub finite_count: u64,
    /// Number of NaN values.
    pub nan_count: u64,
    /// Number of +Inf or -Inf values.
    pub infinite_count: u64,
    /// A histogram of the finite values, when one was computed or stored.
    pub histogram: Option<Histogram>,
}

impl Statistics {
    /// Mean of the finite values (NaN when there is none).
    pub fn mean(&self) -> f64 {
        if self.finite_count == 0 {
            f64::NAN
        } else {
            self.sum / self.finite_count as f64
        }
    }

    /// Population standard deviation of the finite values (NaN when there is none).
    pub fn std_dev(&self) -> f64 {
        if self.finite_count == 0 {
            return f64::NAN;
        }
        let mean = self.mean();
        (self.sum_sq / self.finite_count as f64 - mean * mean).max(0.0).sqrt()
    }

    /// Number of values that are not finite: what the IDIA schema stores as `NAN_COUNT`.
    pub fn non_finite_count(&self) -> u64 {
        self.nan_count + self.infinite_count
    }
}

/// Running statistics without a histogram; cheap to merge.
#[derive(Clone, Copy, Debug)]
pub struct StatsAccumulator {
    /// Smallest finite value so far (+Inf when none).
    pub min: f32,
    /// Largest finite value so far (-Inf when none).
    pub max: f32,
    /// Sum of finite values.
    pub sum: f64,
    /// Sum of squares of finite values.
    pub sum_sq: f64,
    /// Finite values seen.
    pub finite_count: u64,
    /// NaN values seen.
    pub nan_count: u64,
    /// ±Inf values seen.
    pub infinite_count: u64,
}

impl Default for StatsAccumulator {
    fn default() -> Self {
        Self {
            min: f32::INFINITY,
            max: f32::NEG_INFINITY,
            sum: 0.0,
            sum_sq: 0.0,
            finite_count: 0,
            nan_count: 0,
            infinite_count: 0,
        }
    }
}

impl StatsAccumulator {
    /// Adds one value.
    #[inline]
    pub fn add(&mut self, value: f32) {
        if value.is_finite() {
            self.min = self.min.min(value);
            self.max = self.max.max(value);
            let v = value as f64;
            self.sum += v;
            self.sum_sq += v * v;
            self.finite_count += 1;
        } else if value.is_nan() {
            self.nan_count += 1;
        } else {
            self.infinite_count += 1;
        }
    }

    /// Adds every value of a slice. Equivalent to [`StatsAccumulator::add`] on each, written
    /// without branches over eight lanes so that the compiler can vectorise it.
    pub fn add_slice(&mut self, values: &[f32]) {
        const LANES: usize = 8;
        let mut min = [f32::INFINITY; LANES];
        let mut max = [f32::NEG_INFINITY; LANES];
        let mut sum = [0f64; LANES];
        let mut sum_sq = [0f64; LANES];
        let mut finite = [0u64; LANES];
        let mut nan = [0u64; LANES];
        let chunks = values.chunks_exact(LANES);
        let rest = chunks.remainder();
        for chunk in chunks {
            for lane in 0..LANES {
                let v = chunk[lane];
                let is_finite = v.is_finite();
                let kept = if is_finite { v } else { 0.0 };
                min[lane] = if is_finite { min[lane].min(v) } else { min[lane] };
                max[lane] = if is_finite { max[lane].max(v) } else { max[lane] };
                sum[lane] += kept as f64;
                sum_sq[lane] += (kept as f64) * (kept as f64);
                finite[lane] += is_finite as u64;
                nan[lane] += v.is_nan() as u64;
            }
        }
        let mut lanes = StatsAccumulator::default();
        for lane in 0..LANES {
            lanes.min = lanes.min.min(min[lane]);
            lanes.max = lanes.max.max(max[lane]);
            lanes.sum += sum[lane];
            lanes.sum_sq += sum_sq[lane];
            lanes.finite_count += finite[lane];
            lanes.nan_count += nan[lane];
        }
        let non_finite = (values.len() - rest.len()) as u64 - lanes.finite_count;
        lanes.infinite_count = non_finite - lanes.nan_count;
        for &v in rest {
            lanes.add(v);
        }
        self.merge(&lanes);
    }

    /// Combines two accumulators over disjoint sets.
    pub fn merge(&mut self, other: &StatsAccumulator) {
        self.min = self.min.min(other.min);
        self.max = self.max.max(other.max);
        self.sum += other.sum;
        self.sum_sq += other.sum_sq;
        self.finite_count += other.finite_count;
        self.nan_count += other.nan_count;
        self.infinite_count += other.infinite_count;
    }

    /// The finite range, or `None` when no finite value was seen.
    pub fn range(&self) -> Option<(f32, f32)> {
        (self.finite_count > 0).then_some((self.min, self.max))
    }

    /// Final statistics, with an optional histogram.
    pub fn finish(&self, histogram: Option<Histogram>) -> Statistics {
        let (min, max) = match self.range() {
            Some((min, max)) => (min as f64, max as f64),
            None => (f64::NAN, f64::NAN),
        };
        Statistics {
            min,
            max,
            sum: self.sum,
            sum_sq: self.sum_sq,
            finite_count: self.finite_count,
            nan_count: self.nan_count,
            infinite_count: self.infinite_count,
            histogram,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn non_finite_values_are_counted_not_summed() {
        let mut acc = StatsAccumulator::default();
        acc.add_slice(&[1.0, f32::NAN, 3.0, f32::INFINITY, f32::NEG_INFINITY]);
        let stats = acc.finish(None);
        assert_eq!((stats.min, stats.max, stats.sum, stats.finite_count), (1.0, 3.0, 4.0, 2));
        assert_eq!((stats.nan_count, stats.infinite_count, stats.non_finite_count()), (1, 2, 3));
        assert_eq!(stats.mean(), 2.0);
        assert_eq!(stats.std_dev(), 1.0);
    }

    #[test]
    fn histogram_puts_the_maximum_in_the_last_bin() {
        let mut histogram = Histogram::new(0.0, 4.0, 4);
        histogram.add_all([0.0, 0.99, 1.0, 4.0, f32::NAN, 5.0]);
        assert_eq!(histogram.counts, vec![2, 1, 0, 1]);
    }
}
