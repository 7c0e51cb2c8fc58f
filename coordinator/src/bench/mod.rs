//! The bench (`coordfield bench`, CONTRACT.md; the command is [`crate::commands::bench`]):
//! R rounds × a set of algorithms on seeded scenarios, the mean and 95% confidence interval
//! of every metric per algorithm, with CSV, JSON, pages and a grouped bar chart.
//!
//! Round r runs the scenario with seed `seed-base + r` (r = 0, 1, …) for every algorithm, so
//! the algorithms meet the same cities, traffic and events. Every (algorithm, round) is one
//! episode; the episodes run on `--jobs` worker threads that take them from a shared queue,
//! and their results are stored by index, so the output does not depend on the scheduling:
//! identical seeds give identical numbers, apart from the timing metrics
//! ([`crate::report::Kind::Timing`]).
//!
//! - [`variants`]: what runs — the algorithms, the ablation variants, `--algorithms`.
//! - [`stats`]: mean, Student-t confidence interval, min, max.
//! - [`queue`]: the episodes of the rounds, the checks of rounds, jobs and seeds, the workers.
//! - [`report`]: the JSON document, the CSVs, the terminal table, the results page, the chart.
//! - [`sweep`]: the scaling sweep's cells and page.
//! - [`shard`]: a bench spread over machines: the shares, the manifest, the merge's checks.

pub mod queue;
pub mod radio;
pub mod report;
pub mod shard;
pub mod stats;
pub mod sweep;
pub mod variants;

pub use stats::{Stats, paired, stats, t_975};
pub use variants::{
    Ablation, RADIO_ALGORITHMS, RadioCase, Selection, Variant, ablation_variants, radio_variants, select_variants,
};
