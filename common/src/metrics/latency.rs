//! Latency percentiles from HdrHistogram: never a mean alone.

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

use super::markdown_table;

/// A histogram of nanosecond latencies from 1 ns to 100 s at 3 significant digits: the range
/// and precision every stage of the pipeline records with.
#[expect(clippy::expect_used, reason = "constant bounds, valid for HdrHistogram")]
pub fn latency_histogram() -> Histogram<u64> {
    // Bounds are constants that hdrhistogram accepts (low >= 1, high >= 2 * low, sigfig <= 5).
    Histogram::new_with_bounds(1, 100_000_000_000, 3).expect("valid constant histogram bounds")
}

/// The percentiles SPEC 5 asks for, in microseconds (all 0 for no values).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct LatencySummary {
    pub p50: f64,
    pub p90: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
    pub count: u64,
}

impl LatencySummary {
    /// Summarises a histogram of nanoseconds.
    pub fn from_nanos(histogram: &Histogram<u64>) -> Self {
        let us = |ns: u64| ns as f64 / 1_000.0;
        Self {
            p50: us(histogram.value_at_quantile(0.50)),
            p90: us(histogram.value_at_quantile(0.90)),
            p99: us(histogram.value_at_quantile(0.99)),
            p999: us(histogram.value_at_quantile(0.999)),
            max: us(histogram.max()),
            count: histogram.len(),
        }
    }

    /// A Markdown table with one row per named summary.
    pub fn markdown(rows: &[(&str, LatencySummary)]) -> String {
        let body: Vec<Vec<String>> = rows
            .iter()
            .map(|(name, s)| {
                vec![
                    (*name).to_owned(),
                    format!("{:.1}", s.p50),
                    format!("{:.1}", s.p90),
                    format!("{:.1}", s.p99),
                    format!("{:.1}", s.p999),
                    format!("{:.1}", s.max),
                    s.count.to_string(),
                ]
            })
            .collect();
        markdown_table(
            &[
                "stage", "p50 us", "p90 us", "p99 us", "p99.9 us", "max us", "count",
            ],
            &body,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_a_known_distribution() {
        let mut h = latency_histogram();
        // 1..=1000 microseconds, once each.
        for us in 1..=1000u64 {
            h.record(us * 1000).unwrap();
        }
        let s = LatencySummary::from_nanos(&h);
        assert_eq!(s.count, 1000);
        // Three significant digits: within 0.1 % of the exact order statistics.
        for (got, want) in [
            (s.p50, 500.0),
            (s.p90, 900.0),
            (s.p99, 990.0),
            (s.p999, 999.0),
            (s.max, 1000.0),
        ] {
            assert!((got - want).abs() <= want * 1e-3, "{got} vs {want}");
        }
        let table = LatencySummary::markdown(&[("inference", s)]);
        assert!(
            table.contains("| inference | 500.") && table.contains("| 1000 |"),
            "{table}"
        );
    }
}
