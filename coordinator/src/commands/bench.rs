//! `coordfield bench` (CONTRACT.md): R rounds × a set of algorithms, the mean and 95%
//! confidence interval of every metric per algorithm ([`crate::bench`]); `--sweep` runs it at
//! every (fleet size, arrival scale); `--report-only` rebuilds the results page.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Result;
use citymap::scenario::{Num, Scenario};

use super::write_file;
use crate::args::{Mode, Override, ScenarioArgs, available_algorithms};
use crate::bench::queue::{Rounds, run_queue};
use crate::bench::report::{self, BenchDoc};
use crate::bench::sweep::{self, SweepPlan};
use crate::bench::{Selection, Variant, radio_variants, select_variants};
use crate::interrupt::Interrupted;
use crate::outdir::{OutDir, check_output_file};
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
    /// The radio table: CoordField and Hungarian under each radio and planner failure
    /// (link latency 5 and 20 ticks, packet loss 0.3, a ground station reaching 600 m from a
    /// corner, the planner killed at 200 s), and as the scenario is.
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
}

/// Run the bench, the sweep, or rebuild the page.
pub fn run(args: BenchArgs) -> Result<()> {
    args.scenario.refuse("bench", &[Override::Seed], "round r runs seed --seed-base + r")?;
    if args.sweep {
        return run_sweep(&args);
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

/// The bench: every episode, then the documents, the chart, the page and the table.
fn run_bench(args: &BenchArgs) -> Result<()> {
    let started = Instant::now();
    let rounds = args.rounds();
    rounds.check()?;
    let variants = args.variants()?;
    let base = args.scenario.load()?;
    let (bases, params_used) = args.bases(&base, &variants)?;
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
    write_file(&out.join("scenario.toml"), base.to_toml())?;
    let queue = rounds.queue(variants.len());
    let jobs = jobs.min(queue.len()).max(1);
    let names: Vec<&str> = variants.iter().map(|v| v.name.as_str()).collect();
    note(format_args!(
        "coordfield: bench of {} × {} rounds ({} episodes; seeds {}..={}), {} UAVs, {} s, mode {}, {} jobs -> {}",
        names.join(", "),
        args.rounds,
        queue.len(),
        args.seed_base,
        rounds.last_seed(),
        base.n_uavs(),
        base.duration_s,
        args.mode.name(),
        jobs,
        out.display()
    ));
    let progress = Progress::new(queue.len() as u64, "bench", !args.output.json);
    let ran = run_queue(&bases, &variants, &queue, jobs, args.mode, &out, &progress);
    progress.finish();
    let ran = ran?;
    if ran.interrupted {
        // Keep what finished: its rows, as a complete bench would write them.
        let (done, outcomes) = ran.finished(&queue);
        let (_, rounds_csv) = report::collect(&variants, &done, &outcomes);
        let path = out.join("rounds.csv");
        write_file(&path, rounds_csv)?;
        let kept = format!("{} of {} episodes finished, kept in {}", done.len(), queue.len(), path.display());
        return Err(anyhow::Error::new(Interrupted).context(kept));
    }
    let outcomes = ran.complete()?;
    let (values, rounds_csv) = report::collect(&variants, &queue, &outcomes);
    let table = report::summarise(&values);
    let doc = BenchDoc {
        rounds: args.rounds,
        algorithms: report::algorithms_of(&variants, &table, |_| true),
        seed_base: args.seed_base,
        uavs: base.n_uavs(),
        mode: args.mode.name(),
        jobs,
        scenario: &base.name,
        duration_s: base.duration_s,
        timing_metrics: report::timing_keys(),
        wall_time_s: started.elapsed().as_secs_f64(),
        params: args
            .params
            .is_some()
            .then(|| report::Ordered(variants.iter().map(|v| v.name.clone()).zip(params_used).collect())),
    };
    write_file(&out.join("bench.json"), serde_json::to_string_pretty(&doc)? + "\n")?;
    write_file(&out.join("rounds.csv"), rounds_csv)?;
    write_file(&out.join("summary.csv"), report::summary_csv(&variants, &table, args.rounds))?;
    report::chart(&out.join("bench"), &chart_title(args, &base), &variants, &table)?;
    match &args.markdown {
        Some(md) if args.radio => crate::bench::radio::write_radio_page(md, &variants, &values, &doc, &out)?,
        Some(md) => report::write_markdown(md, &serde_json::to_value(&doc)?, &out)?,
        None => {}
    }
    args.output.print(&doc, |o| report::print_table(o, &doc, &variants, &table, &out))
}

fn chart_title(args: &BenchArgs, base: &Scenario) -> String {
    format!(
        "CoordField bench — scenario {}, {} rounds, seed base {} ({} UAVs, {} s, {})",
        base.name,
        args.rounds,
        args.seed_base,
        base.n_uavs(),
        base.duration_s,
        args.mode.name()
    )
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
        "cells": cells,
    });
    write_file(&out.join("sweep.json"), serde_json::to_string_pretty(&doc)? + "\n")?;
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
    args.output.print(&doc, |o| {
        o.line(format_args!("sweep written to {} ({:.0} s wall)", out.display(), started.elapsed().as_secs_f64()))
    })
}
