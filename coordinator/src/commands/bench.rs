//! `coordfield bench` (CONTRACT.md): R rounds × a set of algorithms, the mean and 95%
//! confidence interval of every metric per algorithm ([`crate::bench`]); `--sweep` runs it at
//! every (fleet size, arrival scale); `--report-only` rebuilds the results page; `--shard K/N`
//! runs a share of the episodes and `--merge` joins the shards ([`crate::bench::shard`]) into
//! what the whole run writes ([`write_results`], the same for both).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use citymap::scenario::{Num, Scenario};

use super::write_file;
use crate::args::{Mode, Override, ScenarioArgs, available_algorithms};
use crate::bench::queue::{Rounds, run_queue};
use crate::bench::report::{self, BenchDoc};
use crate::bench::shard::{self, Manifest, Part, Setup, Shard, VariantSetup};
use crate::bench::sweep::{self, SweepPlan};
use crate::bench::{Selection, Variant, radio_variants, select_variants};
use crate::interrupt::Interrupted;
use crate::outdir::{OutDir, check_output_file, same_file};
use crate::output::{OutputArgs, bad, note};
use crate::params::ParamsArg;
use crate::progress::Progress;

/// `coordfield bench`.
#[derive(Debug, clap::Args)]
#[command(mut_arg("seed", |a| a.hide(true)))]
pub struct BenchArgs {
    /// Rounds per algorithm; round r runs seed `seed-base + r` for every algorithm.
    #[arg(long, default_value_t = 50)]
    pub rounds: usize,
    /// `all` (every algorithm this build has, the default) or a comma-separated list; the
    /// CoordField ablation variants (`coordfield-no-vortex`, …) may be named too.
    #[arg(long)]
    pub algorithms: Option<Selection>,
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Seed of round 0.
    #[arg(long, default_value_t = 1)]
    pub seed_base: u64,
    /// Process layout of every episode (`process` runs one episode at a time).
    #[arg(long, value_enum, default_value_t = Mode::Inproc)]
    pub mode: Mode,
    /// Episodes run at once (inproc; default: the available cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Run the CoordField ablation variants (with --algorithms: in addition to those).
    #[arg(long)]
    pub ablation: bool,
    /// The radio table: CoordField, Hungarian and CBBA over link latency 0/5/10/15/20/40 ticks
    /// × loss 0/0.1/0.3, a bursty (Gilbert–Elliott) radio at latency 0/10/20, a ground station
    /// reaching 600 m from a corner and the planner killed at 200 s.
    #[arg(long, conflicts_with_all = ["algorithms", "ablation", "report_only", "sweep"])]
    pub radio: bool,
    /// Parameters laid over the scenario (a file written by `coordfield tune`): one file for
    /// every algorithm, or a folder with `<algorithm>.toml` for those it has.
    #[arg(long, value_name = "FILE|DIR")]
    pub params: Option<PathBuf>,
    /// Output folder (default `out/bench-<timestamp>`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub output: OutputArgs,
    /// Also write a results page (Markdown) here, with the chart copied beside it and the
    /// commentary of `results-commentary.md` from the same folder appended.
    #[arg(long)]
    pub markdown: Option<PathBuf>,
    /// Run nothing: rebuild the `--markdown` page from the `bench.json` already in `--out`.
    #[arg(long, requires_all = ["markdown", "out"])]
    pub report_only: bool,
    /// Scaling sweep: every algorithm at each fleet size of `--sweep-uavs` and each arrival
    /// scale of `--sweep-arrivals` (`--rounds` rounds per cell); writes `sweep.json`,
    /// `sweep.csv` and, with `--markdown`, a scaling page.
    #[arg(long, conflicts_with_all = ["report_only", "uavs"])]
    pub sweep: bool,
    /// Fleet sizes of the sweep.
    #[arg(long, value_delimiter = ',', default_value = "10,20,50,100")]
    pub sweep_uavs: Vec<usize>,
    /// Arrival scales of the sweep: factors on the scenario's emergent-event rates.
    #[arg(long, value_delimiter = ',', default_value = "1,3")]
    pub sweep_arrivals: Vec<f64>,
    /// Run only shard K of N: the K-th contiguous block of the episodes (round-major, each on
    /// its round's seed); writes its `rounds.csv` and `shard.json` to `--out` for `--merge`.
    #[arg(long, value_name = "K/N", conflicts_with_all = ["markdown", "report_only", "sweep"])]
    pub shard: Option<Shard>,
    /// Run nothing: join the `--out` folders of shards 1/N … N/N of one bench into the
    /// documents, chart and pages of the whole run (in `--out`, `--markdown`).
    #[arg(long, value_name = "DIR", num_args = 1.., conflicts_with_all = [
        "shard", "rounds", "algorithms", "scenario", "uavs", "duration", "seed_base", "mode", "jobs",
        "ablation", "radio", "params", "report_only", "sweep", "sweep_uavs", "sweep_arrivals",
    ])]
    pub merge: Option<Vec<PathBuf>>,
}

impl BenchArgs {
    fn rounds(&self) -> Rounds {
        Rounds { rounds: self.rounds, seed_base: self.seed_base, jobs: self.jobs }
    }

    fn variants(&self) -> Result<Vec<Variant>> {
        if self.radio {
            return Ok(radio_variants());
        }
        select_variants(self.algorithms.as_ref(), self.ablation, &available_algorithms())
    }

    /// The scenario of each variant: `base` with its algorithm's `--params`, and the file
    /// each one used (for the document).
    fn bases(&self, base: &Scenario, variants: &[Variant]) -> Result<(Vec<Scenario>, Vec<Option<String>>)> {
        let Some(path) = &self.params else {
            return Ok((vec![base.clone(); variants.len()], vec![None; variants.len()]));
        };
        let params = ParamsArg::open(path)?;
        let mut bases = Vec::with_capacity(variants.len());
        let mut used = Vec::with_capacity(variants.len());
        for v in variants {
            match params.for_algorithm(v.algorithm)? {
                Some(applied) => {
                    bases.push(applied.apply(base)?);
                    used.push(Some(applied.path.display().to_string()));
                }
                None => {
                    bases.push(base.clone());
                    used.push(None);
                }
            }
        }
        Ok((bases, used))
    }

    /// What the documents say about this bench, and what its shards must agree on.
    fn setup(
        &self,
        base: &Scenario,
        bases: &[Scenario],
        variants: &[Variant],
        params_used: Vec<Option<String>>,
    ) -> Setup {
        Setup {
            shards: self.shard.map_or(1, |s| s.n),
            coordfield: env!("CARGO_PKG_VERSION").to_owned(),
            protocol: ipc_types::PROTOCOL_VERSION,
            scenario: base.name.clone(),
            scenario_fingerprint: shard::fingerprint(&base.to_toml()),
            uavs: base.n_uavs(),
            duration_s: base.duration_s,
            rounds: self.rounds,
            seed_base: self.seed_base,
            mode: self.mode.name().to_owned(),
            radio: self.radio,
            variants: variants
                .iter()
                .zip(bases)
                .map(|(v, b)| VariantSetup {
                    name: v.name.clone(),
                    scenario_fingerprint: shard::fingerprint(&b.to_toml()),
                })
                .collect(),
            params: self.params.is_some().then_some(params_used),
            metrics: shard::metric_keys(),
        }
    }
}

/// Run the bench, the sweep, or rebuild the page.
pub fn run(args: BenchArgs) -> Result<()> {
    args.scenario.refuse("bench", &[Override::Seed], "round r runs seed --seed-base + r")?;
    if args.sweep {
        return run_sweep(&args);
    }
    if let Some(dirs) = &args.merge {
        return run_merge(&args, dirs);
    }
    if args.report_only {
        let (Some(out), Some(md)) = (&args.out, &args.markdown) else {
            return Err(bad("--report-only needs --out DIR and --markdown FILE"));
        };
        let path = out.join("bench.json");
        let text = ipc_types::files::read_text_capped(&path, "bench document", super::MAX_DOCUMENT_BYTES)
            .map_err(|e| bad(format!("--report-only: {e}")))?;
        let doc: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| bad(format!("{} is not a bench document: {e}", path.display())))?;
        check_output_file(md, "--markdown", &[&path])?;
        // The document is the user's input: one that lacks what the page needs is bad input.
        return report::write_markdown(md, &doc, out)
            .map_err(|e| bad(format!("--report-only {}: {e:#}", path.display())));
    }
    run_bench(&args)
}

/// The bench (or its `--shard`): every episode, then the documents, the chart, the page and
/// the table (or the shard's rows and manifest).
fn run_bench(args: &BenchArgs) -> Result<()> {
    let started = Instant::now();
    let rounds = args.rounds();
    rounds.check()?;
    let variants = args.variants()?;
    let base = args.scenario.load()?;
    let (bases, params_used) = args.bases(&base, &variants)?;
    let setup = args.setup(&base, &bases, &variants, params_used);
    let whole = rounds.queue(variants.len());
    let share = match args.shard {
        None => 0..whole.len(),
        Some(s) => s.share(whole.len()).ok_or_else(|| {
            bad(format!("--shard {s}: the bench has {} episodes, fewer than {} shards", whole.len(), s.n))
        })?,
    };
    let queue = &whole[share.clone()];
    let jobs = match args.mode {
        Mode::Process => {
            if args.jobs.is_some_and(|j| j > 1) {
                note("coordfield: --mode process runs one episode at a time; --jobs ignored");
            }
            1
        }
        Mode::Inproc => rounds.inproc_jobs(),
    };
    let out = OutDir::claim(args.out.as_deref(), "bench")?;
    if let Some(md) = &args.markdown {
        check_output_file(md, "--markdown", &[])?;
    }
    out.discard("bench.json")?;
    write_file(&out.join("scenario.toml"), base.to_toml())?;
    // A manifest left by an earlier shard in this folder would no longer match its rows.
    let stale = out.join(shard::MANIFEST);
    if stale.exists() {
        std::fs::remove_file(&stale).with_context(|| format!("cannot remove {}", stale.display()))?;
    }
    let jobs = jobs.min(queue.len()).max(1);
    let names: Vec<&str> = variants.iter().map(|v| v.name.as_str()).collect();
    let which = match args.shard {
        Some(s) => format!("shard {s}: episodes {}..={} of {}", share.start + 1, share.end, whole.len()),
        None => format!("{} episodes", queue.len()),
    };
    note(format_args!(
        "coordfield: bench of {} × {} rounds ({which}; seeds {}..={}), {} UAVs, {} s, mode {}, {} jobs -> {}",
        names.join(", "),
        args.rounds,
        args.seed_base,
        rounds.last_seed(),
        base.n_uavs(),
        base.duration_s,
        args.mode.name(),
        jobs,
        out.display()
    ));
    let progress = Progress::new(queue.len() as u64, "bench", !args.output.json);
    let ran = run_queue(&bases, &variants, queue, jobs, args.mode, &out, &progress);
    progress.finish();
    let ran = ran?;
    if ran.interrupted {
        // Keep what finished: its rows, as a complete bench would write them.
        let (done, outcomes) = ran.finished(queue);
        let (_, rounds_csv) = report::collect(&variants, &done, &outcomes);
        let path = out.join("rounds.csv");
        write_file(&path, rounds_csv)?;
        let kept = format!("{} of {} episodes finished, kept in {}", done.len(), queue.len(), path.display());
        return Err(anyhow::Error::new(Interrupted).context(kept));
    }
    let values = report::episode_values(&ran.complete()?);
    let wall_time_s = started.elapsed().as_secs_f64();
    let Some(shard) = args.shard else {
        let done = Finished { setup: &setup, variants: &variants, values: &values, jobs, wall_time_s };
        return write_results(&out, &done, args.markdown.as_deref(), &args.output);
    };
    // A shard: its rows, as the whole run writes them, and the manifest.
    let (_, rounds_csv) = report::collect_values(&variants, queue, &values);
    write_file(&out.join("rounds.csv"), rounds_csv)?;
    let manifest = Manifest {
        format: shard::FORMAT.to_owned(),
        shard: shard.k,
        episodes: [share.start, share.end],
        jobs,
        wall_time_s,
        bench: setup,
    };
    write_file(&out.join(shard::MANIFEST), serde_json::to_string_pretty(&manifest)? + "\n")?;
    args.output.print(&manifest, |o| {
        o.line(format_args!(
            "shard {shard} of the bench: {} of {} episodes in {} (rounds.csv, {}, {wall_time_s:.1} s wall); \
             join the shards with coordfield bench --merge DIR...",
            queue.len(),
            whole.len(),
            out.display(),
            shard::MANIFEST
        ))
    })
}

/// A bench whose every episode has run, here or in shards: what its documents are made of.
struct Finished<'a> {
    setup: &'a Setup,
    variants: &'a [Variant],
    /// Per episode of the whole queue, in queue order: the values of the metrics.
    values: &'a [Vec<f64>],
    jobs: usize,
    wall_time_s: f64,
}

/// The documents of a bench, the same whether it ran whole or in shards: `bench.json`,
/// `rounds.csv`, `summary.csv`, the chart, the `--markdown` page (the radio page for
/// `--radio`) and the table or the document on stdout.
fn write_results(out: &Path, done: &Finished<'_>, markdown: Option<&Path>, output: &OutputArgs) -> Result<()> {
    let (setup, variants) = (done.setup, done.variants);
    let queue = Rounds { rounds: setup.rounds, seed_base: setup.seed_base, jobs: None }.queue(variants.len());
    let (values, rounds_csv) = report::collect_values(variants, &queue, done.values);
    let table = report::summarise(&values);
    let mode = <Mode as clap::ValueEnum>::from_str(&setup.mode, false).map_err(|e| bad(format!("mode {e}")))?;
    let doc = BenchDoc {
        rounds: setup.rounds,
        algorithms: report::algorithms_of(variants, &table, |_| true),
        seed_base: setup.seed_base,
        uavs: setup.uavs,
        mode: mode.name(),
        jobs: done.jobs,
        scenario: &setup.scenario,
        duration_s: setup.duration_s,
        timing_metrics: report::timing_keys(),
        wall_time_s: done.wall_time_s,
        params: setup
            .params
            .clone()
            .map(|used| report::Ordered(variants.iter().map(|v| v.name.clone()).zip(used).collect())),
        command: crate::output::command_line(),
    };
    write_file(&out.join("rounds.csv"), rounds_csv)?;
    write_file(&out.join("summary.csv"), report::summary_csv(variants, &table, setup.rounds))?;
    report::chart(&out.join("bench"), &chart_title(setup), variants, &table)?;
    match markdown {
        Some(md) if setup.radio => crate::bench::radio::write_radio_page(md, variants, &values, &doc)?,
        Some(md) => report::write_markdown(md, &serde_json::to_value(&doc)?, out)?,
        None => {}
    }
    // Last, once everything else is written: a bench that failed leaves no bench.json.
    let written = out.join("bench.json");
    write_file(&written, serde_json::to_string_pretty(&doc)? + "\n")?;
    output.print(&doc, |o| report::print_table(o, &doc, variants, &table, out)).inspect_err(|_| {
        let _ = std::fs::remove_file(&written);
    })
}

fn chart_title(setup: &Setup) -> String {
    format!(
        "CoordField bench — scenario {}, {} rounds, seed base {} ({} UAVs, {} s, {})",
        setup.scenario, setup.rounds, setup.seed_base, setup.uavs, setup.duration_s, setup.mode
    )
}

/// Most bytes of a shard's `rounds.csv` read by `--merge` (100 000 rounds of a dozen variants).
const MAX_SHARD_ROWS_BYTES: u64 = 1 << 30;

/// `bench --merge DIR...`: the shards' rows, checked to be one bench's every episode once,
/// into the documents of the whole run.
fn run_merge(args: &BenchArgs, dirs: &[PathBuf]) -> Result<()> {
    if let Some(out) = &args.out
        && let Some(dir) = dirs.iter().find(|d| same_file(out, d))
    {
        return Err(bad(format!(
            "--out {} is the shard {}: its rows would be overwritten",
            out.display(),
            dir.display()
        )));
    }
    let mut parts: Vec<Part> = Vec::with_capacity(dirs.len());
    for dir in dirs {
        let manifest = read_manifest(dir)?;
        if let Some(first) = parts.first()
            && let Some(diff) = shard::difference(&first.manifest.bench, &manifest.bench)
        {
            return Err(bad(format!(
                "--merge {}: a shard of another bench than {} ({diff})",
                dir.display(),
                first.dir
            )));
        }
        let path = dir.join("rounds.csv");
        let text = ipc_types::files::read_text_capped(&path, "shard rows", MAX_SHARD_ROWS_BYTES)
            .map_err(|e| bad(format!("--merge {}: {e}", dir.display())))?;
        let rows =
            shard::parse_rows(&text, &manifest.bench).map_err(|e| bad(format!("--merge {}: {e}", path.display())))?;
        parts.push(Part { dir: dir.display().to_string(), manifest, rows });
    }
    let Some((first, setup)) = parts.first().map(|p| (p.dir.clone(), p.manifest.bench.clone())) else {
        return Err(bad("--merge needs the output folders of the shards"));
    };
    let variants = shard::variants_of(&setup)
        .ok_or_else(|| bad(format!("--merge {first}: the manifest names a variant this build does not have")))?;
    let scenario_path = Path::new(&first).join("scenario.toml");
    let scenario = ipc_types::files::read_text_capped(&scenario_path, "scenario", super::MAX_DOCUMENT_BYTES)
        .map_err(|e| bad(format!("--merge {first}: {e}")))?;
    if shard::fingerprint(&scenario) != setup.scenario_fingerprint {
        return Err(bad(format!("--merge {first}: its scenario.toml is not the scenario its shard ran")));
    }
    let jobs = parts.iter().map(|p| p.manifest.jobs).max().unwrap_or(1);
    let wall_time_s = parts.iter().map(|p| p.manifest.wall_time_s).sum();
    let values = shard::assemble(parts, setup.rounds * variants.len()).map_err(|e| bad(format!("--merge: {e}")))?;
    let out = OutDir::claim(args.out.as_deref(), "bench")?;
    if let Some(md) = &args.markdown {
        check_output_file(md, "--markdown", &[])?;
    }
    note(format_args!(
        "coordfield: merging {} shards of a bench of {} episodes -> {}",
        dirs.len(),
        values.len(),
        out.display()
    ));
    out.discard("bench.json")?;
    write_file(&out.join("scenario.toml"), scenario)?;
    let done = Finished { setup: &setup, variants: &variants, values: &values, jobs, wall_time_s };
    write_results(&out, &done, args.markdown.as_deref(), &args.output)
}

/// The manifest of the shard output folder `dir`; a folder that has none, or one that is not
/// a shard's, is bad input naming the folder.
fn read_manifest(dir: &Path) -> Result<Manifest> {
    if !dir.is_dir() {
        return Err(bad(format!("--merge {}: no such folder", dir.display())));
    }
    let path = dir.join(shard::MANIFEST);
    if !path.is_file() {
        return Err(bad(format!(
            "--merge {}: not a shard output (no {}; write one with coordfield bench --shard K/N --out DIR)",
            dir.display(),
            shard::MANIFEST
        )));
    }
    let text = ipc_types::files::read_text_capped(&path, "shard manifest", super::MAX_DOCUMENT_BYTES)
        .map_err(|e| bad(format!("--merge {}: {e}", dir.display())))?;
    let manifest: Manifest = serde_json::from_str(&text).map_err(|e| {
        bad(format!("--merge {}: {} is not a bench shard manifest: {e}", dir.display(), shard::MANIFEST))
    })?;
    let (k, n) = (manifest.shard, manifest.bench.shards);
    if manifest.format != shard::FORMAT || n == 0 || k == 0 || k > n {
        return Err(bad(format!(
            "--merge {}: {} is not a bench shard manifest (format {:?}, shard {k}/{n})",
            dir.display(),
            shard::MANIFEST,
            manifest.format
        )));
    }
    if manifest.bench.metrics != shard::metric_keys() {
        return Err(bad(format!(
            "--merge {}: written by coordfield {} with other metrics than this build's",
            dir.display(),
            manifest.bench.coordfield
        )));
    }
    Ok(manifest)
}

/// `bench --sweep`: the bench at every (fleet size, arrival scale).
fn run_sweep(args: &BenchArgs) -> Result<()> {
    let started = Instant::now();
    let rounds = args.rounds();
    rounds.check()?;
    if args.mode != Mode::Inproc {
        return Err(bad("--sweep runs in --mode inproc only"));
    }
    if args.sweep_uavs.is_empty() || args.sweep_uavs.contains(&0) {
        return Err(bad("--sweep-uavs needs fleet sizes of at least 1"));
    }
    if args.sweep_arrivals.is_empty() || args.sweep_arrivals.iter().any(|f| !(f.is_finite() && *f >= 0.0)) {
        return Err(bad("--sweep-arrivals needs finite, non-negative factors"));
    }
    let variants = args.variants()?;
    let jobs = rounds.inproc_jobs();
    // Every cell's scenario first: a bad one is bad input before anything is written.
    let mut grid = Vec::new();
    for &n in &args.sweep_uavs {
        for &scale in &args.sweep_arrivals {
            let mut base = ScenarioArgs { uavs: Some(n), ..args.scenario.clone() }.load()?;
            base.events = base.events.scaled(scale);
            base.validate(None).map_err(|e| bad(format!("--sweep-arrivals {}: {e}", Num(scale))))?;
            let (bases, _) = args.bases(&base, &variants)?;
            grid.push((n, scale, base, bases));
        }
    }
    let out = OutDir::claim(args.out.as_deref(), "sweep")?;
    if let Some(md) = &args.markdown {
        check_output_file(md, "--markdown", &[])?;
    }
    out.discard("sweep.json")?;
    let mut cells = Vec::new();
    let mut csv = String::from(sweep::CSV_HEADER);
    let mut scenario_name = String::new();
    let mut duration = 0.0;
    let episodes = grid.len() * rounds.queue(variants.len()).len();
    let progress = Progress::new(episodes as u64, "sweep", !args.output.json);
    for (n, scale, base, bases) in grid {
        scenario_name.clone_from(&base.name);
        duration = base.duration_s;
        let queue = rounds.queue(variants.len());
        progress.note(&format!("coordfield: sweep cell {n} UAVs, arrivals ×{}: {} episodes", Num(scale), queue.len()));
        let ran = run_queue(&bases, &variants, &queue, jobs.min(queue.len()), Mode::Inproc, &out, &progress);
        let ran = ran.inspect_err(|_| progress.finish())?;
        if ran.interrupted {
            progress.finish();
            let path = out.join("sweep.csv");
            write_file(&path, &csv)?;
            let kept = format!("{} finished sweep cells kept in {}", cells.len(), path.display());
            return Err(anyhow::Error::new(Interrupted).context(kept));
        }
        let outcomes = ran.complete()?;
        let (cell, rows) = sweep::cell(n, scale, &variants, &queue, &outcomes, args.rounds);
        cells.push(cell);
        csv.push_str(&rows);
    }
    progress.finish();
    let doc = serde_json::json!({
        "rounds": args.rounds,
        "seed_base": args.seed_base,
        "scenario": scenario_name,
        "duration_s": duration,
        "jobs": jobs,
        "wall_time_s": started.elapsed().as_secs_f64(),
        "command": crate::output::command_line(),
        "cells": cells,
    });
    write_file(&out.join("sweep.csv"), csv)?;
    if let Some(md) = &args.markdown {
        let plan = SweepPlan {
            uavs: args.sweep_uavs.clone(),
            arrivals: args.sweep_arrivals.clone(),
            rounds: args.rounds,
            seed_base: args.seed_base,
            duration: args.scenario.duration,
        };
        sweep::write_markdown(md, &doc, &plan, &out)?;
    }
    // Last: a sweep that failed leaves no sweep.json.
    let written = out.join("sweep.json");
    write_file(&written, serde_json::to_string_pretty(&doc)? + "\n")?;
    args.output
        .print(&doc, |o| {
            o.line(format_args!("sweep written to {} ({:.0} s wall)", out.display(), started.elapsed().as_secs_f64()))
        })
        .inspect_err(|_| {
            let _ = std::fs::remove_file(&written);
        })
}
