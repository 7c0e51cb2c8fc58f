//! A small log-linear latency histogram (HdrHistogram-like: 64 sub-buckets per power of two,
//! so every recorded value is known to within 1.6%), mergeable across processes.
//!
//! Pure: no clock, no I/O; the shells record durations they measured themselves.

use serde::{Deserialize, Serialize};

const SUB: u64 = 64;

/// Counts of nanosecond values in log-linear buckets.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Histogram {
    /// Sparse `(bucket, count)`, kept sorted by bucket.
    buckets: Vec<(u32, u64)>,
    count: u64,
    max_ns: u64,
}

/// p50, p99, p999 and max of a histogram, in microseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Quantiles {
    pub p50: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
    pub count: u64,
}

fn bucket_of(v: u64) -> u32 {
    if v < 2 * SUB {
        return v as u32;
    }
    let e = 63 - v.leading_zeros() - 6; // v in [2^(e+6), 2^(e+7))
    let m = v >> e; // 64..=127
    ((u64::from(e) + 1) * SUB + (m - SUB)) as u32
}

/// The highest value that falls in bucket `b`.
fn bucket_high(b: u32) -> u64 {
    let b = u64::from(b);
    if b < 2 * SUB {
        return b;
    }
    let e = b / SUB - 1;
    let m = b % SUB + SUB;
    ((m + 1) << e) - 1
}

impl Histogram {
    /// An empty histogram.
    pub fn new() -> Self {
        Self::default()
    }

    /// Record one value (ns).
    pub fn record(&mut self, ns: u64) {
        let b = bucket_of(ns);
        match self.buckets.binary_search_by_key(&b, |(k, _)| *k) {
            Ok(i) => self.buckets[i].1 += 1,
            Err(i) => self.buckets.insert(i, (b, 1)),
        }
        self.count += 1;
        self.max_ns = self.max_ns.max(ns);
    }

    /// Add every count of `other`.
    pub fn merge(&mut self, other: &Histogram) {
        for &(b, c) in &other.buckets {
            match self.buckets.binary_search_by_key(&b, |(k, _)| *k) {
                Ok(i) => self.buckets[i].1 += c,
                Err(i) => self.buckets.insert(i, (b, c)),
            }
        }
        self.count += other.count;
        self.max_ns = self.max_ns.max(other.max_ns);
    }

    /// Number of values recorded.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// The `q` quantile in ns (the upper edge of its bucket, at most the maximum seen).
    pub fn quantile_ns(&self, q: f64) -> u64 {
        if self.count == 0 {
            return 0;
        }
        let rank = ((q * self.count as f64).ceil() as u64).clamp(1, self.count);
        let mut seen = 0;
        for &(b, c) in &self.buckets {
            seen += c;
            if seen >= rank {
                return bucket_high(b).min(self.max_ns);
            }
        }
        self.max_ns
    }

    /// How many recorded values are certainly above `ns` (whole buckets above it).
    pub fn count_above(&self, ns: u64) -> u64 {
        let b0 = bucket_of(ns);
        self.buckets.iter().filter(|(b, _)| *b > b0).map(|(_, c)| c).sum()
    }

    /// p50, p99, p999 and max in µs.
    pub fn quantiles_us(&self) -> Quantiles {
        let us = |ns: u64| ns as f64 / 1000.0;
        Quantiles {
            p50: us(self.quantile_ns(0.5)),
            p99: us(self.quantile_ns(0.99)),
            p999: us(self.quantile_ns(0.999)),
            max: us(self.max_ns),
            count: self.count,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_are_contiguous_and_tight() {
        let mut prev = 0;
        for v in 0..200_000u64 {
            let b = bucket_of(v);
            assert!(b == prev || b == prev + 1, "gap at {v}");
            assert!(bucket_high(b) >= v);
            assert!((bucket_high(b) - v) as f64 <= v as f64 / 60.0 + 1.0, "bucket of {v} too wide");
            prev = b;
        }
        assert!(bucket_high(bucket_of(u64::MAX)) == u64::MAX);
    }

    #[test]
    fn quantiles_of_a_uniform_sample_are_within_two_percent() {
        let mut sut = Histogram::new();
        for v in 1..=10_000u64 {
            sut.record(v * 1000);
        }
        let q = sut.quantiles_us();
        assert!((q.p50 - 5000.0).abs() / 5000.0 < 0.02, "{q:?}");
        assert!((q.p99 - 9900.0).abs() / 9900.0 < 0.02, "{q:?}");
        assert_eq!(q.max, 10_000.0);
    }

    #[test]
    fn merged_histograms_equal_one_histogram_of_everything() {
        let (mut a, mut b, mut all) = (Histogram::new(), Histogram::new(), Histogram::new());
        for v in 0..5000u64 {
            let x = v * 37 % 9000 + 3;
            if v % 3 == 0 {
                a.record(x)
            } else {
                b.record(x)
            }
            all.record(x);
        }
        a.merge(&b);
        assert_eq!(a, all);
    }
}
