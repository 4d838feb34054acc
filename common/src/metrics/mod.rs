//! How results are measured (SPEC 5): accuracy and its worst class, the confusion matrix, and
//! latency percentiles, each renderable as JSON and as a Markdown table.

mod classification;
mod latency;
mod markdown;

pub use classification::{ClassificationReport, ConfusionMatrix};
pub use latency::{LatencySummary, latency_histogram};
pub use markdown::markdown_table;
