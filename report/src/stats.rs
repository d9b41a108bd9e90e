//! 95% confidence intervals of the results tables: Wilson score intervals for rates, percentile
//! bootstrap intervals for means (a fixed seed, so the report is reproducible).

use models::rng::SplitMix64;

/// z of a two-sided 95% interval.
pub const Z95: f64 = 1.959_963_984_540_054;
/// Bootstrap resamples.
pub const BOOTSTRAP_RESAMPLES: usize = 2000;
/// The bootstrap's seed (fixed: the same data give the same interval).
pub const BOOTSTRAP_SEED: u64 = 0x7a_5050_2024;

/// An estimate with its 95% interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interval {
    /// Point estimate.
    pub value: f64,
    /// Lower bound.
    pub lo: f64,
    /// Upper bound.
    pub hi: f64,
}

/// Wilson score interval of `successes` out of `n` (as fractions); `None` for `n = 0`.
pub fn wilson(successes: usize, n: usize) -> Option<Interval> {
    if n == 0 || successes > n {
        return None;
    }
    let (k, n) = (successes as f64, n as f64);
    let p = k / n;
    let z2 = Z95 * Z95;
    let denom = 1.0 + z2 / n;
    let centre = (p + z2 / (2.0 * n)) / denom;
    let half = Z95 / denom * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    Some(Interval {
        value: p,
        lo: (centre - half).max(0.0),
        hi: (centre + half).min(1.0),
    })
}

/// Nearest-rank quantile of sorted values.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let rank = (q * sorted.len() as f64).ceil().max(1.0) as usize;
    sorted[rank.min(sorted.len()) - 1]
}

/// Percentile bootstrap interval of the mean of `xs` with `resamples` resamples from `seed`;
/// `None` for no data.
pub fn bootstrap_mean_with(xs: &[f64], resamples: usize, seed: u64) -> Option<Interval> {
    if xs.is_empty() || resamples == 0 {
        return None;
    }
    let n = xs.len();
    let mean = xs.iter().sum::<f64>() / n as f64;
    let mut rng = SplitMix64::new(seed);
    let mut means: Vec<f64> = (0..resamples)
        .map(|_| (0..n).map(|_| xs[rng.index(n)]).sum::<f64>() / n as f64)
        .collect();
    means.sort_by(f64::total_cmp);
    Some(Interval {
        value: mean,
        lo: quantile(&means, 0.025),
        hi: quantile(&means, 0.975),
    })
}

/// [`bootstrap_mean_with`] with the report's resamples and seed.
pub fn bootstrap_mean(xs: &[f64]) -> Option<Interval> {
    bootstrap_mean_with(xs, BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED)
}
