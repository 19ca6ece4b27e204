//! The robust noise σ of a cube, from its histogram: what `accuracy_sigma` scales by and what
//! FileSelect reports. A leaf: the select and status handlers and the fuzzing entry use it.

/// Robust noise σ from a histogram: 1.4826 × the median absolute deviation, with the counts
/// of each bin taken as spread evenly across it (a piecewise-linear distribution). Taken at bin
/// centres instead, both medians snap to the bin grid, and with CARTA's √(w·h) bins over a
/// range that reaches the sources that grid is coarse: a 90 × 70 plane's 79 bins over
/// [−5 σ, 30 σ] put a σ = 1 cube at 1.35.
pub(crate) fn histogram_noise_sigma(histogram: &cube::Histogram) -> Option<f64> {
    let total = histogram.counts.iter().sum::<u64>() as f64;
    let width = (histogram.max - histogram.min) / histogram.counts.len() as f64;
    if total == 0.0 || !(width.is_finite() && width > 0.0) {
        return None;
    }
    // How many values lie below `x`.
    let below = |x: f64| -> f64 {
        histogram
            .counts
            .iter()
            .enumerate()
            .map(|(i, &count)| {
                let start = histogram.min + i as f64 * width;
                count as f64 * ((x - start) / width).clamp(0.0, 1.0)
            })
            .sum()
    };
    let median = solve_increasing(below, total / 2.0, histogram.min, histogram.max);
    let within = |d: f64| below(median + d) - below(median - d);
    let mad = solve_increasing(within, total / 2.0, 0.0, histogram.max - histogram.min);
    let sigma = 1.4826 * mad;
    (sigma.is_finite() && sigma > 0.0).then_some(sigma)
}

/// The smallest `x` in `[low, high]` where the non-decreasing `f` reaches `target`, by
/// bisection to the limit of f64.
fn solve_increasing(f: impl Fn(f64) -> f64, target: f64, mut low: f64, mut high: f64) -> f64 {
    for _ in 0..100 {
        let middle = 0.5 * (low + high);
        if f(middle) >= target {
            high = middle;
        } else {
            low = middle;
        }
    }
    high
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A unit Gaussian of `n` values binned as FileSelect bins it, plus a tail of sources.
    fn gaussian_histogram(bins: usize, low: f64, high: f64, sources: usize) -> cube::Histogram {
        let mut histogram = cube::Histogram::new(low, high, bins);
        let mut state = 0x9e37_79b9_7f4a_7c15_u64;
        let mut uniform = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..200_000 {
            // Box–Muller.
            let (a, b) = (uniform().max(1e-300), uniform());
            let value = (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos();
            histogram.add_all([value.clamp(low, high) as f32]);
        }
        for index in 0..sources {
            histogram.add_all([(5.0 + 25.0 * index as f64 / sources as f64) as f32]);
        }
        histogram
    }

    #[test]
    fn the_estimate_does_not_snap_to_coarse_bins() {
        // Noise alone: σ itself. 79 bins: a 90 × 70 plane's; fewer than that over 35 σ leave σ
        // inside one or two bins, where no spread within a bin can be recovered.
        for bins in [79, 256, 4096] {
            let sigma = histogram_noise_sigma(&gaussian_histogram(bins, -5.0, 30.0, 0)).unwrap();
            assert!((0.98..1.02).contains(&sigma), "{bins} bins, noise only: σ = {sigma}");
        }
        // With 4 % of the values in sources the MAD itself grows (about 5 %); coarse bins
        // must not add to that.
        let fine = histogram_noise_sigma(&gaussian_histogram(4096, -5.0, 30.0, 8000)).unwrap();
        for bins in [79, 256] {
            let sigma = histogram_noise_sigma(&gaussian_histogram(bins, -5.0, 30.0, 8000)).unwrap();
            assert!((sigma / fine - 1.0).abs() < 0.02, "{bins} bins: σ = {sigma}, {fine} finely");
        }
    }

    #[test]
    fn empty_or_flat_histograms_have_no_estimate() {
        assert_eq!(histogram_noise_sigma(&cube::Histogram::new(0.0, 1.0, 10)), None);
        let mut flat = cube::Histogram::new(2.0, 2.0, 10);
        flat.add_all([2.0]);
        assert_eq!(histogram_noise_sigma(&flat), None);
    }
}
