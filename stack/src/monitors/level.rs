//! A robust noise level from a fixed histogram: the median absolute second difference of a
//! signal, without allocation and in one pass, so a sparse outlier (a ghost return, a speckle
//! pixel, an object's edge) moves it by one bin at most.

/// Bins of the histogram.
const BINS: usize = 256;

/// Median of |d| over the samples added, from a histogram of `BINS` bins of width `bin`; values
/// past the last bin count in it.
#[derive(Debug, Clone)]
pub struct MedianAbs {
    bin: f32,
    counts: [u32; BINS],
    n: u32,
}

impl MedianAbs {
    /// An empty histogram of bins `bin` wide (a positive width: the callers' constants).
    pub const fn new(bin: f32) -> Self {
        MedianAbs {
            bin,
            counts: [0; BINS],
            n: 0,
        }
    }

    /// Adds |d|; a non-finite value counts in the last bin (it is no evidence of a quiet signal).
    pub fn add(&mut self, d: f32) {
        let b = d.abs() / self.bin;
        // Truncation is the floor of a non-negative value; `as` saturates and maps NaN to 0, so
        // NaN is sent to the last bin explicitly.
        let i = if b.is_finite() {
            (b as usize).min(BINS - 1)
        } else {
            BINS - 1
        };
        self.counts[i] += 1;
        self.n += 1;
    }

    /// Samples added.
    pub fn len(&self) -> u32 {
        self.n
    }

    /// No sample added.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The median |d| (the centre of its bin); `None` without samples.
    pub fn median(&self) -> Option<f32> {
        if self.n == 0 {
            return None;
        }
        let half = self.n.div_ceil(2);
        let mut seen = 0u32;
        for (i, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= half {
                return Some((i as f32 + 0.5) * self.bin);
            }
        }
        Some((BINS as f32 - 0.5) * self.bin)
    }

    /// The robust σ of a Gaussian whose |d| has this median (median |N(0, σ)| = 0.6745 σ).
    pub fn sigma(&self) -> Option<f32> {
        self.median().map(|m| m / 0.674_49)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_ignores_sparse_outliers() {
        let mut h = MedianAbs::new(0.01);
        for i in 0..99 {
            h.add(if i % 2 == 0 { 0.1 } else { -0.1 });
        }
        h.add(f32::NAN);
        h.add(1e9);
        let m = h.median().unwrap_or(0.0);
        assert!((m - 0.105).abs() < 1e-6, "{m}");
        assert_eq!(MedianAbs::new(0.01).median(), None);
    }
}
