//! Streaming, mergeable statistics.
//!
//! Runs are grouped in fixed blocks; each block accumulates its runs in run order from an
//! empty state, and blocks are merged in block order. The arithmetic is therefore the same
//! whether the blocks ran on one thread, two, or on different machines (shards), so the
//! outputs are byte-identical. Quantiles are exact (every value kept, in block order) when a
//! case's values fit [`EXACT_QUANTILE_BUDGET`], else they come from sparse histograms with
//! integer counts, which merge exactly in any order.

use serde::{Deserialize, Serialize};

/// Mean and variance by Welford's update; blocks merge by Chan et al.'s formula.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Moments {
    /// Count.
    pub n: u64,
    /// Running mean.
    pub mean: f64,
    /// Sum of squared deviations from the mean.
    pub m2: f64,
}

impl Moments {
    /// Adds one value.
    #[inline]
    pub fn push(&mut self, x: f64) {
        self.n += 1;
        let d = x - self.mean;
        self.mean += d / self.n as f64;
        self.m2 += d * (x - self.mean);
    }

    /// Merges another accumulator (this one first).
    pub fn merge(&mut self, other: &Moments) {
        if other.n == 0 {
            return;
        }
        if self.n == 0 {
            *self = *other;
            return;
        }
        let n = self.n + other.n;
        let d = other.mean - self.mean;
        let (na, nb) = (self.n as f64, other.n as f64);
        self.mean += d * nb / n as f64;
        self.m2 += other.m2 + d * d * na * nb / n as f64;
        self.n = n;
    }

    /// The mean, if any value was pushed.
    pub fn mean(&self) -> Option<f64> {
        (self.n > 0).then_some(self.mean)
    }

    /// The unbiased variance, with at least two values.
    pub fn variance(&self) -> Option<f64> {
        (self.n > 1).then(|| self.m2 / (self.n - 1) as f64)
    }

    /// The root of the mean square, `sqrt(mean^2 + population variance)`.
    pub fn rms(&self) -> Option<f64> {
        (self.n > 0).then(|| (self.mean * self.mean + self.m2 / self.n as f64).max(0.0).sqrt())
    }
}

/// A sparse histogram with relative resolution: a value's bin is its IEEE-754 exponent and
/// the top [`MANTISSA_BITS`] bits of its mantissa (negative values mirrored), so bins are
/// `2^-9` (0.2 %) of the value wide at every magnitude. The bin index is an integer shift
/// of the bits, far cheaper than a logarithm, and counts are integers, so histograms merge
/// exactly and in any order.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Histogram {
    /// `(bin, count)`, sorted by bin.
    pub counts: Vec<(i64, u64)>,
}

/// Mantissa bits kept per bin.
pub const MANTISSA_BITS: u32 = 9;
const SHIFT: u32 = 52 - MANTISSA_BITS;

impl Histogram {
    /// An empty histogram.
    pub fn new() -> Self {
        Histogram { counts: Vec::new() }
    }

    #[inline]
    fn bin(x: f64) -> i64 {
        let b = (x.abs().to_bits() >> SHIFT) as i64;
        if x.is_sign_negative() {
            -b - 1
        } else {
            b
        }
    }

    fn center(b: i64) -> f64 {
        let (mag, sign) = if b < 0 { ((-b - 1) as u64, -1.0) } else { (b as u64, 1.0) };
        sign * f64::from_bits((mag << SHIFT) | (1u64 << (SHIFT - 1)))
    }

    fn add(&mut self, b: i64, c: u64) {
        match self.counts.binary_search_by_key(&b, |e| e.0) {
            Ok(i) => self.counts[i].1 += c,
            Err(i) => self.counts.insert(i, (b, c)),
        }
    }

    /// Adds a finite value (others are ignored; callers count them separately).
    #[inline]
    pub fn push(&mut self, x: f64) {
        if x.is_finite() {
            self.add(Self::bin(x), 1);
        }
    }

    /// Adds another histogram's counts, in one linear pass over both sorted bin lists.
    pub fn merge(&mut self, other: &Histogram) {
        if other.counts.is_empty() {
            return;
        }
        if self.counts.is_empty() {
            self.counts.clone_from(&other.counts);
            return;
        }
        let (a, b) = (&self.counts, &other.counts);
        let mut out = Vec::with_capacity(a.len() + b.len());
        let (mut i, mut j) = (0, 0);
        while i < a.len() && j < b.len() {
            match a[i].0.cmp(&b[j].0) {
                std::cmp::Ordering::Less => {
                    out.push(a[i]);
                    i += 1;
                }
                std::cmp::Ordering::Greater => {
                    out.push(b[j]);
                    j += 1;
                }
                std::cmp::Ordering::Equal => {
                    out.push((a[i].0, a[i].1.saturating_add(b[j].1)));
                    i += 1;
                    j += 1;
                }
            }
        }
        out.extend_from_slice(&a[i..]);
        out.extend_from_slice(&b[j..]);
        self.counts = out;
    }

    /// Adds finite values, binned (sorted once, then one linear merge).
    fn extend(&mut self, values: &[f64]) {
        let mut bins: Vec<i64> = values.iter().filter(|x| x.is_finite()).map(|x| Self::bin(*x)).collect();
        bins.sort_unstable();
        let mut counts: Vec<(i64, u64)> = Vec::new();
        for b in bins {
            match counts.last_mut() {
                Some(last) if last.0 == b => last.1 += 1,
                _ => counts.push((b, 1)),
            }
        }
        self.merge(&Histogram { counts });
    }

    /// Number of values.
    pub fn len(&self) -> u64 {
        self.counts.iter().map(|e| e.1).sum()
    }

    /// Whether it holds no value.
    pub fn is_empty(&self) -> bool {
        self.counts.is_empty()
    }

    /// The `q`-quantile (`0 <= q <= 1`), nearest rank `ceil(q n)`, as the centre of its bin.
    pub fn quantile(&self, q: f64) -> Option<f64> {
        let n = self.len();
        if n == 0 {
            return None;
        }
        let rank = ((q.clamp(0.0, 1.0) * n as f64).ceil() as u64).clamp(1, n);
        let mut seen = 0;
        for &(b, c) in &self.counts {
            seen += c;
            if seen >= rank {
                return Some(Self::center(b));
            }
        }
        None
    }
}

/// Most values (estimates and errors over every run, sample and point) a case may hold for
/// exact quantiles: 8e7 bytes. A larger case uses histograms.
pub const EXACT_QUANTILE_BUDGET: u64 = 10_000_000;

/// Whether a case of `runs` runs, `n_samples` samples and `n_points` points keeps exact
/// quantiles: its two quantile series (estimates, errors) hold at most
/// [`EXACT_QUANTILE_BUDGET`] values.
pub fn exact_quantiles(runs: u64, n_samples: usize, n_points: usize) -> bool {
    runs.saturating_mul(n_samples as u64).saturating_mul(n_points as u64).saturating_mul(2) <= EXACT_QUANTILE_BUDGET
}

/// How a quantile was computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QuantileMethod {
    /// From every value: the nearest-rank quantile itself.
    Exact,
    /// The centre of a [`Histogram`] bin: within 0.1 % (half a bin) of the exact one.
    Histogram,
}

impl QuantileMethod {
    /// Its name in the series CSV.
    pub fn name(self) -> &'static str {
        match self {
            QuantileMethod::Exact => "exact",
            QuantileMethod::Histogram => "histogram_rel_0.2pct",
        }
    }
}

/// The values of one quantity for quantiles: a block pushes every finite value; a case
/// accumulator keeps them all (exact quantiles) or, beyond the budget, bins them into
/// `counts`. Either way the result depends only on the values, in block order, so it is
/// the same for any thread count or shard split.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct QuantileSketch {
    /// Values not binned, in push order.
    pub values: Vec<f64>,
    /// Binned counts, `(bin, count)` sorted by bin (a [`Histogram`]'s).
    pub counts: Vec<(i64, u64)>,
}

/// Values a histogram-mode sketch buffers before binning them.
const SKETCH_BUFFER: usize = 4096;

impl QuantileSketch {
    /// Adds a finite value (others are ignored; callers count them separately).
    #[inline]
    pub fn push(&mut self, x: f64) {
        if x.is_finite() {
            self.values.push(x);
        }
    }

    /// Number of values.
    pub fn len(&self) -> u64 {
        self.values.len() as u64 + self.counts.iter().map(|e| e.1).sum::<u64>()
    }

    /// Whether it holds no value.
    pub fn is_empty(&self) -> bool {
        self.values.is_empty() && self.counts.is_empty()
    }

    /// Reserves room for `additional` more values.
    pub fn reserve(&mut self, additional: usize) {
        self.values.reserve_exact(additional);
    }

    /// Merges another sketch (this one first): its values are appended when `exact`,
    /// else binned.
    pub fn merge(&mut self, other: &QuantileSketch, exact: bool) {
        self.values.extend_from_slice(&other.values);
        if !other.counts.is_empty() {
            self.bin_all_with(&other.counts);
        }
        if !exact && self.values.len() >= SKETCH_BUFFER.max(self.counts.len()) {
            self.bin_all_with(&[]);
        }
    }

    fn bin_all_with(&mut self, more: &[(i64, u64)]) {
        let mut h = Histogram { counts: std::mem::take(&mut self.counts) };
        h.merge(&Histogram { counts: more.to_vec() });
        h.extend(&self.values);
        self.values.clear();
        self.counts = h.counts;
    }

    /// The method [`QuantileSketch::quartiles`] uses.
    pub fn method(&self) -> QuantileMethod {
        if self.counts.is_empty() {
            QuantileMethod::Exact
        } else {
            QuantileMethod::Histogram
        }
    }

    /// Median, first and third quartiles, nearest rank `ceil(q n)`: exact while no value
    /// is binned, else the centres of their histogram bins.
    pub fn quartiles(&self) -> [Option<f64>; 3] {
        const QS: [f64; 3] = [0.5, 0.25, 0.75];
        if self.counts.is_empty() {
            let n = self.values.len();
            if n == 0 {
                return [None; 3];
            }
            let [m, lo, hi] = QS.map(|q| ((q * n as f64).ceil() as usize).clamp(1, n) - 1);
            // Integer keys ordered as `f64::total_cmp` (cheaper to compare); one selection for
            // the median, the quartiles selected in its two halves.
            let key = |x: f64| {
                let b = x.to_bits() as i64;
                b ^ (((b >> 63) as u64) >> 1) as i64
            };
            let value = |k: i64| f64::from_bits((k ^ (((k >> 63) as u64) >> 1) as i64) as u64);
            let mut v: Vec<i64> = self.values.iter().map(|&x| key(x)).collect();
            let (left, &mut median, right) = v.select_nth_unstable(m);
            let q1 = if lo < m { *left.select_nth_unstable(lo).1 } else { median };
            let q3 = if hi > m { *right.select_nth_unstable(hi - m - 1).1 } else { median };
            [median, q1, q3].map(|k| Some(value(k)))
        } else {
            let mut h = Histogram { counts: self.counts.clone() };
            h.extend(&self.values);
            QS.map(|q| h.quantile(q))
        }
    }
}

/// Statistics over runs of one point at one sample.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct SampleStats {
    /// Runs that reached this sample.
    pub runs: u64,
    /// Runs with a valid estimate.
    pub valid: u64,
    /// Runs where the estimator's output was non-finite or non-positive.
    pub invalid: u64,
    /// True depth.
    pub true_depth: Moments,
    /// Valid estimates.
    pub estimate: Moments,
    /// Errors of valid estimates, `z_hat - z`.
    pub error: Moments,
    /// Valid estimates, for quantiles.
    pub estimate_hist: QuantileSketch,
    /// Errors of valid estimates, for quantiles.
    pub error_hist: QuantileSketch,
    /// Normalised estimation error squared, where a variance is given.
    pub nees: Moments,
    /// Depth held by Algorithm 1 (estimate or prediction), error.
    pub held_error: Moments,
    /// Reconstruction error of predicted features, px.
    pub reconstruction_px: Moments,
}

impl SampleStats {
    /// Merges another block's statistics; `exact` keeps every quantile value (see
    /// [`exact_quantiles`]).
    pub fn merge(&mut self, o: &SampleStats, exact: bool) {
        self.runs += o.runs;
        self.valid += o.valid;
        self.invalid += o.invalid;
        self.true_depth.merge(&o.true_depth);
        self.estimate.merge(&o.estimate);
        self.error.merge(&o.error);
        self.estimate_hist.merge(&o.estimate_hist, exact);
        self.error_hist.merge(&o.error_hist, exact);
        self.nees.merge(&o.nees);
        self.held_error.merge(&o.held_error);
        self.reconstruction_px.merge(&o.reconstruction_px);
    }
}

/// Percentile bootstrap 95 % interval of `stat` over `n` runs: `resamples` draws of `n`
/// run indices with replacement from a ChaCha8 stream seeded with `seed`, so the interval
/// is the same bytes on every machine. `None` if fewer than two runs or fewer than 95 % of
/// the resamples give a finite value.
pub fn bootstrap_interval(
    n: usize,
    resamples: usize,
    seed: u64,
    stat: impl Fn(&[usize]) -> Option<f64>,
) -> Option<(f64, f64)> {
    use rand::{Rng, SeedableRng};
    if n < 2 || resamples == 0 {
        return None;
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut idx = vec![0usize; n];
    let mut values = Vec::with_capacity(resamples);
    for _ in 0..resamples {
        idx.iter_mut().for_each(|i| *i = rng.random_range(0..n));
        if let Some(v) = stat(&idx).filter(|v| v.is_finite()) {
            values.push(v);
        }
    }
    if (values.len() as f64) < 0.95 * resamples as f64 {
        return None;
    }
    values.sort_by(f64::total_cmp);
    let at = |q: f64| values[((q * values.len() as f64).ceil() as usize).clamp(1, values.len()) - 1];
    Some((at(0.025), at(0.975)))
}

/// Two-sided p-value of the Wilcoxon signed-rank test that the paired differences `d` are
/// symmetric about zero. Zero differences are dropped (Wilcoxon's rule); ties get average
/// ranks. Exact null distribution for at most 25 non-zero differences without ties, else the
/// normal approximation with tie correction and continuity correction. `None` when every
/// difference is zero.
pub fn wilcoxon_signed_rank(d: &[f64]) -> Option<f64> {
    let mut v: Vec<f64> = d.iter().copied().filter(|x| x.is_finite() && *x != 0.0).collect();
    let n = v.len();
    if n == 0 {
        return None;
    }
    v.sort_by(|a, b| a.abs().total_cmp(&b.abs()));
    let mut ranks = vec![0.0; n];
    let mut tie_term = 0.0;
    let mut ties = false;
    let mut i = 0;
    while i < n {
        let mut j = i + 1;
        while j < n && v[j].abs() == v[i].abs() {
            j += 1;
        }
        let t = (j - i) as f64;
        if j - i > 1 {
            ties = true;
            tie_term += t * t * t - t;
        }
        let avg = 0.5 * ((i + 1) + j) as f64;
        ranks[i..j].iter_mut().for_each(|r| *r = avg);
        i = j;
    }
    let w_plus: f64 = v.iter().zip(&ranks).filter(|(x, _)| **x > 0.0).map(|(_, r)| r).sum();
    let nf = n as f64;
    if n <= 25 && !ties {
        // counts[s]: subsets of {1..n} with rank sum s.
        let max = n * (n + 1) / 2;
        let mut counts = vec![0f64; max + 1];
        counts[0] = 1.0;
        for r in 1..=n {
            for s in (r..=max).rev() {
                counts[s] += counts[s - r];
            }
        }
        let total = 2f64.powi(n as i32);
        let w = w_plus.round() as usize;
        let lower: f64 = counts[..=w].iter().sum::<f64>() / total;
        let upper: f64 = counts[w..].iter().sum::<f64>() / total;
        return Some((2.0 * lower.min(upper)).min(1.0));
    }
    let mean = nf * (nf + 1.0) / 4.0;
    let var = nf * (nf + 1.0) * (2.0 * nf + 1.0) / 24.0 - tie_term / 48.0;
    if var <= 0.0 {
        return None;
    }
    let z = ((w_plus - mean).abs() - 0.5).max(0.0) / var.sqrt();
    Some(erfc(z / std::f64::consts::SQRT_2).min(1.0))
}

/// The complementary error function, `x >= 0` (Numerical Recipes' Chebyshev fit,
/// fractional error below 1.2e-7).
fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.26551223
        + t * (1.00002368
            + t * (0.37409196
                + t * (0.09678418
                    + t * (-0.18628806
                        + t * (0.27886807
                            + t * (-1.13520398 + t * (1.48851587 + t * (-0.82215223 + t * 0.17087277))))))));
    let r = t * poly.exp();
    if x >= 0.0 {
        r
    } else {
        2.0 - r
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn two_pass(xs: &[f64]) -> (f64, f64) {
        let n = xs.len() as f64;
        let mean = xs.iter().sum::<f64>() / n;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
        (mean, var)
    }

    #[test]
    fn moments_match_two_pass_statistics_including_block_merges() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let xs: Vec<f64> = (0..1000).map(|_| 3.0 + 1e-3 * rng.random::<f64>() + rng.random::<f64>().powi(3)).collect();
        let (mean, var) = two_pass(&xs);
        let mut all = Moments::default();
        xs.iter().for_each(|x| all.push(*x));
        assert!((all.mean().unwrap() - mean).abs() < 1e-13);
        assert!((all.variance().unwrap() - var).abs() < 1e-12 * var.max(1.0));
        let mut merged = Moments::default();
        for chunk in xs.chunks(37) {
            let mut m = Moments::default();
            chunk.iter().for_each(|x| m.push(*x));
            merged.merge(&m);
        }
        assert!((merged.mean().unwrap() - mean).abs() < 1e-13);
        assert!((merged.variance().unwrap() - var).abs() < 1e-12 * var.max(1.0));
        let rms = (xs.iter().map(|x| x * x).sum::<f64>() / xs.len() as f64).sqrt();
        assert!((merged.rms().unwrap() - rms).abs() < 1e-12);
    }

    #[test]
    fn histogram_quantiles_match_sorted_data_to_the_bin_resolution() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut xs: Vec<f64> = (0..2001).map(|_| 2.0 + (rng.random::<f64>() - 0.5)).collect();
        let mut h = Histogram::new();
        xs.iter().for_each(|x| h.push(*x));
        xs.sort_by(f64::total_cmp);
        for q in [0.25, 0.5, 0.75] {
            let exact = xs[((q * xs.len() as f64).ceil() as usize).max(1) - 1];
            let approx = h.quantile(q).unwrap();
            assert!((approx - exact).abs() <= exact.abs() / 512.0 * 1.01, "q={q}: {approx} vs {exact}");
        }
        // Merging is exact and order-free.
        let (mut a, mut b) = (Histogram::new(), Histogram::new());
        xs[..700].iter().for_each(|x| a.push(*x));
        xs[700..].iter().for_each(|x| b.push(*x));
        let mut ab = a.clone();
        ab.merge(&b);
        let mut ba = b.clone();
        ba.merge(&a);
        assert_eq!(ab, h);
        assert_eq!(ba, h);
    }

    #[test]
    fn quantile_sketches_are_exact_within_the_budget_and_binned_beyond() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let xs: Vec<f64> = (0..5001).map(|_| 3.25 + (rng.random::<f64>() - 0.5) * 1e-2).collect();
        let blocks: Vec<QuantileSketch> = xs
            .chunks(10)
            .map(|c| {
                let mut b = QuantileSketch::default();
                c.iter().for_each(|x| b.push(*x));
                b
            })
            .collect();
        let fold = |exact: bool| {
            let mut acc = blocks[0].clone();
            blocks[1..].iter().for_each(|b| acc.merge(b, exact));
            acc
        };
        let mut sorted = xs.clone();
        sorted.sort_by(f64::total_cmp);
        let rank = |q: f64| sorted[((q * sorted.len() as f64).ceil() as usize).max(1) - 1];
        let exact = fold(true);
        assert_eq!((exact.method(), exact.len()), (QuantileMethod::Exact, 5001));
        assert_eq!(exact.quartiles(), [Some(rank(0.5)), Some(rank(0.25)), Some(rank(0.75))]);
        // Beyond the budget the values are binned as they arrive: within half a bin.
        let binned = fold(false);
        assert_eq!((binned.method(), binned.len()), (QuantileMethod::Histogram, 5001));
        assert!(binned.values.len() < SKETCH_BUFFER);
        for (got, q) in binned.quartiles().into_iter().zip([0.5, 0.25, 0.75]) {
            let (got, want) = (got.unwrap(), rank(q));
            assert!(got != want && (got - want).abs() <= want / 1024.0, "q={q}: {got} vs {want}");
        }
        // One value (a noise-free case): every quartile is the value itself.
        let mut one = QuantileSketch::default();
        one.push(3.2507);
        assert_eq!(one.quartiles(), [Some(3.2507); 3]);
        assert!(exact_quantiles(1000, 401, 4) && !exact_quantiles(10_000, 401, 4));
    }

    #[test]
    fn wilcoxon_matches_the_exact_and_normal_null_distributions() {
        // Five positive differences: W+ = 15, P(W+ >= 15) = 1/32, two-sided 1/16.
        assert!((wilcoxon_signed_rank(&[1.0, 2.0, 3.0, 4.0, 5.0]).unwrap() - 0.0625).abs() < 1e-12);
        // Ranks 1..4 positive and 5 negative: W+ = 10, P(W+ >= 10) = 10/32.
        assert!((wilcoxon_signed_rank(&[1.0, 2.0, 3.0, 4.0, -5.0]).unwrap() - 0.625).abs() < 1e-12);
        assert_eq!(wilcoxon_signed_rank(&[0.0, 0.0]), None);
        // A tie forces the normal approximation; it agrees with the exact test nearby.
        let exact = wilcoxon_signed_rank(
            &(1..=20).map(|i| if i % 4 == 0 { -(i as f64) } else { i as f64 }).collect::<Vec<_>>(),
        )
        .unwrap();
        let mut tied: Vec<f64> = (1..=20).map(|i| if i % 4 == 0 { -(i as f64) } else { i as f64 }).collect();
        tied[0] = 2.0;
        let approx = wilcoxon_signed_rank(&tied).unwrap();
        assert!((exact - approx).abs() < 0.02, "{exact} vs {approx}");
        // erfc(1) = 0.157299207...
        assert!((erfc(1.0) - 0.157_299_207_050_285).abs() < 2e-8);
    }

    #[test]
    fn bootstrap_interval_is_seeded_and_covers_the_mean() {
        let xs: Vec<f64> = (0..100).map(|i| (i as f64 * 0.37).sin() + 2.0).collect();
        let mean = |idx: &[usize]| Some(idx.iter().map(|&i| xs[i]).sum::<f64>() / idx.len() as f64);
        let a = bootstrap_interval(xs.len(), 1000, 3, mean).unwrap();
        assert_eq!(Some(a), bootstrap_interval(xs.len(), 1000, 3, mean));
        let m = mean(&(0..100).collect::<Vec<_>>()).unwrap();
        // The standard error of the mean is about 0.07: a 95 % interval is about 0.28 wide.
        assert!(a.0 < m && m < a.1 && a.1 - a.0 > 0.2 && a.1 - a.0 < 0.35, "{a:?} around {m}");
        assert_eq!(bootstrap_interval(1, 1000, 3, mean), None);
    }

    #[test]
    fn empty_accumulators_say_so() {
        let m = Moments::default();
        assert_eq!(m.mean(), None);
        assert_eq!(m.variance(), None);
        assert_eq!(Histogram::new().quantile(0.5), None);
        let mut h = Histogram::new();
        for x in [-3.0, -1e-9, 0.0, 2.5] {
            h.push(x);
        }
        // Signs and magnitudes keep their order.
        let q: Vec<f64> = [0.25, 0.5, 0.75, 1.0].iter().map(|q| h.quantile(*q).unwrap()).collect();
        assert!(
            (q[0] + 3.0).abs() < 3.0 / 512.0
                && q[1] < 0.0
                && q[1] > -2e-9
                && q[2].abs() < 1e-300
                && (q[3] - 2.5).abs() < 2.5 / 512.0,
            "{q:?}"
        );
    }
}
