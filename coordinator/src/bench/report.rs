//! What a bench writes: the `bench --json` document, `rounds.csv` and `summary.csv`, the
//! terminal table, the results page (Markdown) and the grouped bar chart. Every per-metric
//! row comes from [`METRICS`].

use std::path::Path;

use anyhow::{Context, Result};
use serde::Serialize;
use serde::ser::SerializeMap;

use super::queue::Job;
use super::{Stats, Variant, stats};
use crate::charts::{self, Bar, GroupedBars};
use crate::episode::Outcome;
use crate::output::Out;
use crate::report::{Better, Kind, METRICS, Metric, Metrics};
use world::table::csv_text;

/// A JSON object whose keys keep their order.
#[derive(Debug, Clone)]
pub struct Ordered<V>(pub Vec<(String, V)>);

impl<V: Serialize> Serialize for Ordered<V> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(Some(self.0.len()))?;
        for (k, v) in &self.0 {
            m.serialize_entry(k, v)?;
        }
        m.end()
    }
}

/// Per variant, per metric of [`METRICS`]: one value per round, in round order.
pub type RoundValues = Vec<Vec<Vec<f64>>>;

/// Per variant, per metric of [`METRICS`]: the statistics over the rounds.
pub type Table = Vec<Vec<Stats>>;

/// The `bench --json` document: CONTRACT.md keys first, extras after.
#[derive(Debug, Serialize)]
pub struct BenchDoc<'a> {
    pub rounds: usize,
    pub algorithms: Ordered<Ordered<Stats>>,
    pub seed_base: u64,
    pub uavs: usize,
    pub mode: &'static str,
    pub jobs: usize,
    pub scenario: &'a str,
    pub duration_s: f64,
    pub timing_metrics: Vec<&'static str>,
    pub wall_time_s: f64,
    /// With `--params`: per variant, the parameter file it ran with (`null`: the scenario's
    /// own values).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub params: Option<Ordered<Option<String>>>,
    /// The command that produced this document, every flag included, as it was typed.
    pub command: String,
}

/// The keys of the timing metrics (the `timing_metrics` of the document).
pub fn timing_keys() -> Vec<&'static str> {
    METRICS.iter().filter(|m| m.is_timing()).map(|m| m.key).collect()
}

/// The values of every round per variant and metric, and `rounds.csv` (one row per variant
/// and round, in that order), from the outcomes of `queue`.
pub fn collect(variants: &[Variant], queue: &[Job], outcomes: &[Outcome]) -> (RoundValues, String) {
    collect_values(variants, queue, &episode_values(outcomes))
}

/// Per outcome, the values of [`METRICS`] (what `rounds.csv` and every statistic are made of).
pub fn episode_values(outcomes: &[Outcome]) -> Vec<Vec<f64>> {
    outcomes.iter().map(|o| Metrics::of(o).values()).collect()
}

/// [`collect`] from each job's metric values ([`episode_values`], or the rows of the shards
/// of a merge).
pub fn collect_values(variants: &[Variant], queue: &[Job], episodes: &[Vec<f64>]) -> (RoundValues, String) {
    let mut values: RoundValues = vec![vec![Vec::new(); METRICS.len()]; variants.len()];
    let header: Vec<&str> = ["algorithm", "round", "seed"].into_iter().chain(METRICS.iter().map(|m| m.key)).collect();
    let mut rows = Vec::with_capacity(queue.len());
    let mut order: Vec<usize> = (0..queue.len()).collect();
    order.sort_by_key(|&i| (queue[i].variant, queue[i].round));
    for i in order {
        let job = queue[i];
        let vals = &episodes[i];
        for (m, v) in vals.iter().enumerate() {
            values[job.variant][m].push(*v);
        }
        let head = [variants[job.variant].name.clone(), job.round.to_string(), job.seed.to_string()];
        rows.push(head.into_iter().chain(vals.iter().map(f64::to_string)).collect::<Vec<_>>());
    }
    (values, csv_text(&header, rows))
}

/// The statistics of every variant and metric.
pub fn summarise(values: &RoundValues) -> Table {
    values.iter().map(|per_metric| per_metric.iter().map(|xs| stats(xs)).collect()).collect()
}

/// `summary.csv`: one row per variant and metric.
pub fn summary_csv(variants: &[Variant], table: &Table, rounds: usize) -> String {
    let rows = variants.iter().zip(table).flat_map(|(v, row)| {
        METRICS.iter().zip(row).map(move |(m, s)| {
            let stats = [s.mean, s.ci95, s.min, s.max].map(|x| x.to_string());
            [v.name.clone(), m.key.to_owned(), rounds.to_string()].into_iter().chain(stats).collect::<Vec<_>>()
        })
    });
    csv_text(&["algorithm", "metric", "rounds", "mean", "ci95", "min", "max"], rows)
}

/// The `algorithms` object: per variant, in run order, the statistics of the metrics picked
/// by `shown`, keyed by metric.
pub fn algorithms_of(variants: &[Variant], table: &Table, shown: impl Fn(&Metric) -> bool) -> Ordered<Ordered<Stats>> {
    Ordered(
        variants
            .iter()
            .zip(table)
            .map(|(v, row)| {
                let stats = METRICS.iter().zip(row).filter(|(m, _)| shown(m)).map(|(m, s)| (m.key.to_owned(), *s));
                (v.name.clone(), Ordered(stats.collect()))
            })
            .collect(),
    )
}

/// The grouped bar chart: the share metrics (all in [0, 1], higher is better) per variant,
/// with CIs, as `<stem>.png` and `<stem>.svg`.
pub fn chart(stem: &Path, title: &str, variants: &[Variant], table: &Table) -> Result<()> {
    let shown: Vec<usize> = (0..METRICS.len()).filter(|&i| METRICS[i].kind == Kind::Share).collect();
    let groups: Vec<String> = shown.iter().map(|&i| METRICS[i].short.unwrap_or(METRICS[i].label).to_owned()).collect();
    let series: Vec<String> = variants.iter().map(|v| v.name.clone()).collect();
    let values: Vec<Vec<Bar>> =
        table.iter().map(|row| shown.iter().map(|&i| Bar { value: row[i].mean, err: row[i].ci95 }).collect()).collect();
    charts::grouped_bars(
        stem,
        charts::BENCH_CHART_SIZE,
        &GroupedBars {
            title,
            x_desc: "metric (higher is better)",
            y_desc: "mean over rounds, 95% CI",
            groups: &groups,
            series: &series,
            values: &values,
            bound: Some(1.0),
        },
    )
    .map(|_| ())
}

/// The terminal table: every metric, four variants per block.
pub fn print_table(
    out: &mut Out<impl std::io::Write>,
    doc: &BenchDoc<'_>,
    variants: &[Variant],
    table: &Table,
    dir: &Path,
) -> Result<()> {
    out.line(format_args!(
        "CoordField bench — scenario {}, {} rounds (seeds {}..={}), {} UAVs, {} s, mode {}, {} jobs, {:.1} s wall",
        doc.scenario,
        doc.rounds,
        doc.seed_base,
        doc.seed_base + doc.rounds as u64 - 1,
        doc.uavs,
        doc.duration_s,
        doc.mode,
        doc.jobs,
        doc.wall_time_s
    ))?;
    out.line("mean ± 95% CI over the rounds")?;
    const PER_BLOCK: usize = 4;
    for (block, chunk) in variants.chunks(PER_BLOCK).enumerate() {
        let cell = chunk.iter().map(|v| v.name.len()).max().unwrap_or(0).max(20);
        out.blank()?;
        let mut head = format!("{:<31}", "metric");
        for v in chunk {
            head.push_str(&format!(" {:>cell$}", v.name));
        }
        out.line(head)?;
        for (i, m) in METRICS.iter().enumerate() {
            let d = m.decimals;
            let mut line = format!("{:<31}", m.key);
            for (j, _) in chunk.iter().enumerate() {
                let s = table[block * PER_BLOCK + j][i];
                line.push_str(&format!(" {:>cell$}", format!("{:.d$} ± {:.d$}", s.mean, s.ci95)));
            }
            out.line(line)?;
        }
    }
    out.blank()?;
    out.line(format_args!("results in {} (bench.json, rounds.csv, summary.csv, bench.png, bench.svg)", dir.display()))
}

/// `mean ± ci` with digits by magnitude; `None` for a timing metric of 0 (not measured: no
/// planner to time).
pub fn mean_ci_cell(metric: &Metric, m: f64, ci: f64) -> Option<String> {
    if metric.is_timing() && m == 0.0 {
        return None;
    }
    let digits = if m.abs() >= 100.0 {
        0
    } else if m.abs() >= 10.0 {
        1
    } else {
        3
    };
    Some(format!("{m:.digits$} ± {ci:.digits$}"))
}

/// CPU model, cores and memory of this machine, for the pages.
pub fn machine_line() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines().find(|l| l.starts_with("model name")).map(|l| l.split(':').nth(1).unwrap_or("").trim().to_owned())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let mem = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|t| t.lines().next().and_then(|l| l.split_whitespace().nth(1)).and_then(|k| k.parse::<f64>().ok()))
        .map(|kb| format!("{:.0} GiB", kb / 1024.0 / 1024.0))
        .unwrap_or_default();
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    format!("{cpu}, {cores} cores, {mem}")
}

/// The folder of page `path` (created) and the page's stem in lower case (`default` when it
/// has none).
pub fn page_dir<'a>(path: &'a Path, default: &str) -> Result<(&'a Path, String)> {
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let stem = path.file_stem().map(|s| s.to_string_lossy().to_lowercase()).unwrap_or_else(|| default.into());
    Ok((dir, stem))
}

/// Append the hand-written commentary `<stem>-commentary.md` beside the page (or a note
/// saying where to write it) and write the page.
pub fn finish_page(mut md: String, path: &Path, dir: &Path, stem: &str) -> Result<()> {
    let commentary_name = format!("{stem}-commentary.md");
    match ipc_types::files::read_text_capped(&dir.join(&commentary_name), "commentary", 1 << 20) {
        Ok(text) => md.push_str(&text),
        Err(_) => md.push_str(&format!("(No commentary: write it in {commentary_name} beside this page.)\n")),
    }
    crate::commands::write_file(path, md)
}

/// The results page of a bench document: the command, the machine, the table with the best
/// value of each row in bold, the chart, and the hand-written commentary kept in
/// `results-commentary.md` beside the page.
pub fn write_markdown(path: &Path, doc: &serde_json::Value, out: &Path) -> Result<()> {
    let algos = doc["algorithms"].as_object().context("bench document without algorithms")?;
    let names: Vec<&String> = algos.keys().collect();
    let rounds = doc["rounds"].as_u64().unwrap_or(0);
    let seed_base = doc["seed_base"].as_u64().unwrap_or(1);
    let ablation = names.iter().all(|n| n.starts_with("coordfield"));
    let mut md = String::new();
    if ablation {
        md.push_str("# Ablation: CoordField with one term of the field switched off\n\n");
    } else {
        md.push_str("# Results: CoordField against the baselines\n\n");
    }
    let command = doc["command"].as_str().map_or_else(
        || {
            format!(
                "coordfield bench --rounds {rounds} --algorithms {} --seed-base {seed_base} --out {} --markdown {}",
                names.iter().map(|s| s.as_str()).collect::<Vec<_>>().join(","),
                out.display(),
                path.display()
            )
        },
        str::to_owned,
    );
    md.push_str(&format!("Generated by `{command}` (this page only: the same command with `--report-only`).\n\n"));
    md.push_str(&format!(
        "Machine: {}. Scenario `{}`, {} UAVs, {} s per episode, seeds {}..={}, mode {}, {} parallel jobs; the whole run took {:.0} s wall.\n\n",
        machine_line(),
        doc["scenario"].as_str().unwrap_or("?"),
        doc["uavs"],
        doc["duration_s"],
        seed_base,
        seed_base + rounds.saturating_sub(1),
        doc["mode"].as_str().unwrap_or("?"),
        doc["jobs"],
        doc["wall_time_s"].as_f64().unwrap_or(0.0)
    ));
    if let Some(params) = doc["params"].as_object() {
        let used: Vec<String> = params
            .iter()
            .map(|(v, p)| {
                format!("{v}: {}", p.as_str().map_or_else(|| "the scenario's values".to_owned(), |p| format!("`{p}`")))
            })
            .collect();
        md.push_str(&format!("Parameters (`--params`): {}.\n\n", used.join("; ")));
    }
    md.push_str(&format!("## Mean ± 95% confidence interval over {rounds} rounds\n\n"));
    md.push_str(&results_table(algos, &names));
    md.push_str("\nBold: the best mean of the row (not a significance test; compare the intervals).\n\n");
    if !ablation && let Some(paired) = paired_section(out, &names) {
        md.push_str(&paired);
    }
    let (dir, stem) = page_dir(path, "results")?;
    let png = out.join("bench.png");
    if png.is_file() {
        let name = format!("{stem}.png");
        let to = dir.join(&name);
        let chart = ipc_types::files::read_capped(&png, "chart", 64 << 20)?;
        crate::commands::write_file(&to, chart)?;
        md.push_str(&format!("![CR, CE, UUR and Jain per algorithm with 95% CIs]({name})\n\n"));
    }
    finish_page(md, path, dir, &stem)
}

/// The metrics of the headline: CoordField minus each baseline, paired by seed.
pub const PAIRED_KEYS: [&str; 5] =
    ["completion_rate", "coverage_efficiency", "load_balance_cv", "utilization", "response_time_mean_s"];

/// The paired differences CoordField − each other variant (the same seeds) with their 95%
/// CIs, from the `rounds.csv` of `out`; `None` without CoordField or without the file.
pub fn paired_section(out: &Path, names: &[&String]) -> Option<String> {
    let text = ipc_types::files::read_text_capped(&out.join("rounds.csv"), "rounds", 1 << 30).ok()?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next()?.split(',').collect();
    let col = |k: &str| header.iter().position(|h| *h == k);
    let (algo, seed) = (col("algorithm")?, col("seed")?);
    // Per variant: seed → the row's values.
    let mut rows: std::collections::BTreeMap<&str, std::collections::BTreeMap<u64, Vec<&str>>> = Default::default();
    for line in lines {
        let cells: Vec<&str> = line.split(',').collect();
        let (Some(a), Some(s)) = (cells.get(algo), cells.get(seed).and_then(|s| s.parse::<u64>().ok())) else {
            continue;
        };
        rows.entry(a).or_default().insert(s, cells.clone());
    }
    let reference = rows.get("coordfield")?;
    let others: Vec<&String> = names.iter().copied().filter(|n| n.as_str() != "coordfield").collect();
    if others.is_empty() {
        return None;
    }
    let mut md = String::from(
        "## Paired differences: CoordField minus each baseline\n\n\
         Mean of the per-seed difference (the same seeds for both) ± its 95% confidence interval. \
         **Bold**: the interval excludes 0. The last word says who is better on that metric.\n\n",
    );
    md.push_str("| baseline |");
    for k in PAIRED_KEYS {
        let label = if k == "load_balance_cv" { Some("TLB (CV)") } else { Metric::by_key(k).and_then(|m| m.short) };
        md.push_str(&format!(" Δ {} |", label.unwrap_or(k)));
    }
    md.push_str("\n|---|");
    md.push_str(&"---|".repeat(PAIRED_KEYS.len()));
    md.push('\n');
    for b in others {
        let Some(theirs) = rows.get(b.as_str()) else { continue };
        md.push_str(&format!("| {b} |"));
        for k in PAIRED_KEYS {
            let (Some(c), Some(metric)) = (col(k), Metric::by_key(k)) else { continue };
            let value = |r: &Vec<&str>| r.get(c).and_then(|v| v.parse::<f64>().ok()).unwrap_or(f64::NAN);
            let (a, o): (Vec<f64>, Vec<f64>) =
                reference.iter().filter_map(|(s, r)| theirs.get(s).map(|t| (value(r), value(t)))).unzip();
            let d = super::stats::paired(&a, &o);
            let significant = d.ci95.is_finite() && d.mean.abs() > d.ci95;
            let better = match (d.mean > 0.0, metric.better) {
                _ if !significant => "tie",
                (true, Better::Higher) | (false, Better::Lower) => "CoordField",
                _ => b.as_str(),
            };
            let cell = format!("{:+.3} ± {:.3}", d.mean, d.ci95);
            if significant {
                md.push_str(&format!(" **{cell}** {better} |"));
            } else {
                md.push_str(&format!(" {cell} {better} |"));
            }
        }
        md.push('\n');
    }
    md.push('\n');
    Some(md)
}

/// The head of a Markdown table: the `first` columns, then one per variant of `names`.
pub fn table_head(first: &[&str], names: &[impl std::fmt::Display]) -> String {
    let mut md = String::from("|");
    for c in first {
        md.push_str(&format!(" {c} |"));
    }
    for n in names {
        md.push_str(&format!(" {n} |"));
    }
    md.push_str("\n|");
    md.push_str(&"---|".repeat(first.len() + names.len()));
    md.push('\n');
    md
}

/// The table of the results page: a row per metric of the page, a column per variant, the
/// best mean of an allocation metric in bold.
fn results_table(algos: &serde_json::Map<String, serde_json::Value>, names: &[&String]) -> String {
    let mut md = table_head(&["metric"], names);
    for metric in METRICS.iter().filter(|m| m.results_page) {
        let key = metric.key;
        let cells: Vec<(f64, f64)> = names
            .iter()
            .map(|n| {
                (
                    algos[n.as_str()][key]["mean"].as_f64().unwrap_or(f64::NAN),
                    algos[n.as_str()][key]["ci95"].as_f64().unwrap_or(0.0),
                )
            })
            .collect();
        let higher = metric.better == Better::Higher;
        let best = cells
            .iter()
            .map(|c| c.0)
            .filter(|v| v.is_finite())
            .fold(None, |b: Option<f64>, v| Some(b.map_or(v, |b| if higher { b.max(v) } else { b.min(v) })));
        md.push_str(&format!("| {} |", metric.label));
        for (m, ci) in cells {
            let Some(cell) = mean_ci_cell(metric, m, ci) else {
                md.push_str(" — |");
                continue;
            };
            if !metric.is_timing() && best.is_some_and(|b| (b - m).abs() < 1e-12) && names.len() > 1 {
                md.push_str(&format!(" **{cell}** |"));
            } else {
                md.push_str(&format!(" {cell} |"));
            }
        }
        md.push('\n');
    }
    md
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may panic on purpose
mod tests {
    use super::*;

    #[test]
    fn the_json_document_starts_with_rounds_then_algorithms_in_run_order() {
        let doc = BenchDoc {
            rounds: 2,
            algorithms: Ordered(vec![
                ("zeta".to_owned(), Ordered(vec![("b".to_owned(), stats(&[1.0]))])),
                ("alpha".to_owned(), Ordered(vec![("a".to_owned(), stats(&[1.0, 3.0]))])),
            ]),
            seed_base: 1,
            uavs: 6,
            mode: "inproc",
            jobs: 2,
            scenario: "default",
            duration_s: 40.0,
            timing_metrics: timing_keys(),
            wall_time_s: 0.0,
            params: None,
            command: "coordfield bench --rounds 2".to_owned(),
        };
        let text = serde_json::to_string(&doc).unwrap();
        assert!(!text.contains("params"), "no params key without --params: {text}");
        assert!(
            text.starts_with(
                r#"{"rounds":2,"algorithms":{"zeta":{"b":{"mean":1.0,"ci95":0.0,"min":1.0,"max":1.0}},"alpha":"#
            ),
            "{text}"
        );
        assert!(text.contains(r#""timing_metrics":["wall_time_s","plan_ms_mean","decision_us_mean"]"#), "{text}");
    }

    #[test]
    fn an_unmeasured_timing_is_a_dash_and_digits_follow_the_magnitude() {
        let plan = Metric::by_key("plan_ms_mean").unwrap();
        let cr = Metric::by_key("completion_rate").unwrap();
        assert_eq!(mean_ci_cell(plan, 0.0, 0.0), None);
        assert_eq!(mean_ci_cell(cr, 0.0, 0.0).as_deref(), Some("0.000 ± 0.000"));
        assert_eq!(mean_ci_cell(plan, 12.345, 1.0).as_deref(), Some("12.3 ± 1.0"));
        assert_eq!(mean_ci_cell(cr, 123.4, 5.6).as_deref(), Some("123 ± 6"));
    }
}
