//! Latency histograms: HdrHistogram (the `hdrhistogram` crate) at two significant digits,
//! so every recorded value is known to within 1 %, mergeable across processes (the agents
//! write theirs as JSON, the coordinator adds them up).
//!
//! Pure: no clock, no I/O; the shells record durations they measured themselves.

use hdrhistogram::Histogram as Hdr;
use serde::{Deserialize, Serialize};

/// Significant decimal digits of every value recorded.
const SIGFIG: u8 = 2;

/// The largest value a histogram grows to (about 146 years in ns); larger ones count as it.
const MAX_TRACKABLE: u64 = i64::MAX as u64 / 2;

/// Counts of nanosecond values, to [`SIGFIG`] significant digits.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(from = "Sparse", into = "Sparse")]
pub struct Histogram(Hdr<u64>);

/// The JSON form of a [`Histogram`]: per non-empty bucket, its highest value and its count,
/// in value order.
#[derive(Serialize, Deserialize)]
struct Sparse {
    #[serde(default)]
    counts: Vec<(u64, u64)>,
}

impl From<Sparse> for Histogram {
    fn from(s: Sparse) -> Self {
        let mut h = Histogram::new();
        for (v, n) in s.counts {
            h.record_n(v, n);
        }
        h
    }
}

impl From<Histogram> for Sparse {
    fn from(h: Histogram) -> Self {
        Sparse { counts: h.0.iter_recorded().map(|v| (v.value_iterated_to(), v.count_at_value())).collect() }
    }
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

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

impl Histogram {
    /// An empty histogram that grows to whatever value it is given.
    pub fn new() -> Self {
        // `new` fails only for more than 5 significant digits.
        Self(Hdr::new(SIGFIG).expect("2 significant digits is a valid precision"))
    }

    /// Record one value (ns).
    pub fn record(&mut self, ns: u64) {
        self.record_n(ns, 1);
    }

    /// Record `n` times the value `ns`, growing the histogram to it.
    fn record_n(&mut self, ns: u64, n: u64) {
        // Growing fails only past MAX_TRACKABLE: a larger value counts as that one.
        if self.0.record_n(ns.min(MAX_TRACKABLE), n).is_err() {
            self.0.saturating_record_n(ns, n);
        }
    }

    /// Add every count of `other`.
    pub fn merge(&mut self, other: &Histogram) {
        // A histogram that grows takes any addend; should it not, add value by value.
        if self.0.add(&other.0).is_err() {
            for v in other.0.iter_recorded() {
                self.record_n(v.value_iterated_to(), v.count_at_value());
            }
        }
    }

    /// Number of values recorded.
    pub fn count(&self) -> u64 {
        self.0.len()
    }

    /// The `q` quantile in ns (the highest value of its bucket).
    pub fn quantile_ns(&self, q: f64) -> u64 {
        if self.0.is_empty() { 0 } else { self.0.value_at_quantile(q) }
    }

    /// How many recorded values are certainly above `ns` (whole buckets above it).
    pub fn count_above(&self, ns: u64) -> u64 {
        self.0.len().saturating_sub(self.0.count_between(0, ns))
    }

    /// p50, p99, p999 and max in µs.
    pub fn quantiles_us(&self) -> Quantiles {
        let us = |ns: u64| ns as f64 / 1000.0;
        Quantiles {
            p50: us(self.quantile_ns(0.5)),
            p99: us(self.quantile_ns(0.99)),
            p999: us(self.quantile_ns(0.999)),
            max: if self.0.is_empty() { 0.0 } else { us(self.0.max()) },
            count: self.count(),
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may panic on purpose
mod tests {
    use super::*;

    #[test]
    fn quantiles_of_a_uniform_sample_are_within_one_percent() {
        let mut sut = Histogram::new();
        for v in 1..=10_000u64 {
            sut.record(v * 1000);
        }
        let q = sut.quantiles_us();
        assert!((q.p50 - 5000.0).abs() / 5000.0 < 0.01, "{q:?}");
        assert!((q.p99 - 9900.0).abs() / 9900.0 < 0.01, "{q:?}");
        assert!((q.p999 - 9990.0).abs() / 9990.0 < 0.01, "{q:?}");
        assert!((q.max - 10_000.0).abs() / 10_000.0 < 0.01, "{q:?}");
        assert_eq!(q.count, 10_000);
    }

    #[test]
    fn an_empty_histogram_reports_zeros() {
        let sut = Histogram::default();
        assert_eq!(sut.quantiles_us(), Quantiles::default());
        assert_eq!(sut.count_above(0), 0);
    }

    #[test]
    fn merged_histograms_equal_one_histogram_of_everything() {
        let (mut a, mut b, mut all) = (Histogram::new(), Histogram::new(), Histogram::new());
        for v in 0..5000u64 {
            let x = v * 37 % 9000 + 3 + (v % 7) * 1_000_000;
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

    #[test]
    fn a_histogram_round_trips_through_its_json() {
        let mut sut = Histogram::new();
        for v in [0, 1, 999, 1000, 123_456, 50_000_000, u64::MAX] {
            sut.record(v);
        }
        let text = serde_json::to_string(&sut).unwrap();
        let back: Histogram = serde_json::from_str(&text).unwrap();
        assert_eq!(back, sut, "{text}");
        assert_eq!(serde_json::from_str::<Histogram>("{}").unwrap(), Histogram::new());
    }

    #[test]
    fn count_above_counts_only_the_buckets_wholly_above() {
        let mut sut = Histogram::new();
        for v in [10_000u64, 20_000, 30_000, 30_050, 40_000] {
            sut.record(v);
        }
        assert_eq!(sut.count_above(25_000), 3);
        assert_eq!(sut.count_above(30_000), 1, "30 050 shares the bucket of 30 000 at 2 digits");
        assert_eq!(sut.count_above(50_000), 0);
        assert_eq!(sut.count_above(0), 5);
    }
}
