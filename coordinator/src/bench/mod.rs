//! `coordfield bench` (CONTRACT.md): R rounds × a set of algorithms on seeded scenarios, the
//! mean and 95% confidence interval of every metric per algorithm, with CSV, JSON and a
//! grouped bar chart written to `--out`.
//!
//! Round r runs the scenario with seed `seed-base + r` (r = 0, 1, …) for every algorithm, so
//! the algorithms meet the same cities, traffic and events. Every (algorithm, round) is one
//! episode; the episodes run on `--jobs` worker threads that take them from a shared queue,
//! and their results are stored by index, so the output does not depend on the scheduling:
//! identical seeds give identical numbers, apart from the timing metrics ([`TIMING_METRICS`]).

use std::io::{IsTerminal, Write as _};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::{Context, Result, anyhow};
use citymap::scenario::{Algorithm, Scenario};
use serde::Serialize;
use serde::ser::SerializeMap;

use crate::charts::{self, Bar, GroupedBars};
use crate::cli::{BadInput, Mode, available_algorithms, load_scenario, resolve_instructions, timestamp};
use crate::episode::{self, Outcome, ProcessOptions};
use crate::parse_cmd::BackendName;

/// Print a line on stdout; a closed pipe ends the output quietly (as `cli.rs` does).
macro_rules! outln {
    ($($arg:tt)*) => {{
        let mut out = std::io::stdout().lock();
        match writeln!(out, $($arg)*) {
            Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => std::process::exit(0),
            _ => {}
        }
    }};
}

fn bad(msg: impl Into<String>) -> anyhow::Error {
    anyhow::Error::new(BadInput(msg.into()))
}

#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Rounds per algorithm; round r runs seed `seed-base + r` for every algorithm.
    #[arg(long, default_value_t = 50)]
    pub rounds: usize,
    /// `all` (every algorithm this build has, the default) or a comma-separated list; the
    /// CoordField ablation variants (`coordfield-no-vortex`, …) may be named too.
    #[arg(long)]
    pub algorithms: Option<String>,
    /// Number of UAVs (the fleet's type shares are kept).
    #[arg(long)]
    pub uavs: Option<usize>,
    /// Seed of round 0.
    #[arg(long, default_value_t = 1)]
    pub seed_base: u64,
    /// Process layout of every episode (`process` runs one episode at a time).
    #[arg(long, value_enum, default_value_t = Mode::Inproc)]
    pub mode: Mode,
    /// Episodes run at once (inproc; default: the available cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Scenario file (TOML); the built-in default when absent.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Episode length in seconds of simulated time.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Run the CoordField ablation variants (with --algorithms: in addition to those).
    #[arg(long)]
    pub ablation: bool,
    /// Output folder (default `out/bench-<timestamp>`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print exactly one JSON document on stdout.
    #[arg(long)]
    pub json: bool,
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

/// A term of the coordination field that the ablation switches off.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ablation {
    Vortex,
    Pressure,
    Viscosity,
    TypeMatching,
    Workload,
}

impl Ablation {
    /// Every ablation, in report order.
    pub const ALL: [Ablation; 5] =
        [Ablation::Vortex, Ablation::Pressure, Ablation::Viscosity, Ablation::TypeMatching, Ablation::Workload];

    /// The variant's name: `coordfield-no-<term>`.
    pub fn variant_name(self) -> &'static str {
        match self {
            Ablation::Vortex => "coordfield-no-vortex",
            Ablation::Pressure => "coordfield-no-pressure",
            Ablation::Viscosity => "coordfield-no-viscosity",
            Ablation::TypeMatching => "coordfield-no-type-matching",
            Ablation::Workload => "coordfield-no-workload",
        }
    }
}

/// One contestant of a bench: an algorithm, for CoordField possibly with a term switched off.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Variant {
    pub name: String,
    pub algorithm: Algorithm,
    pub ablation: Option<Ablation>,
}

impl Variant {
    fn plain(a: Algorithm) -> Self {
        Self { name: a.name().to_owned(), algorithm: a, ablation: None }
    }

    fn ablated(ab: Ablation) -> Self {
        Self { name: ab.variant_name().to_owned(), algorithm: Algorithm::Coordfield, ablation: Some(ab) }
    }

    /// The variant by its name (`hungarian`, `coordfield-no-vortex`, …).
    pub fn from_name(name: &str) -> Option<Self> {
        Algorithm::from_name(name)
            .map(Self::plain)
            .or_else(|| Ablation::ALL.into_iter().find(|a| a.variant_name() == name).map(Self::ablated))
    }

    /// Set `sc` up for this variant.
    pub fn apply(&self, sc: &mut Scenario) {
        sc.algorithm = self.algorithm;
        let f = &mut sc.field;
        match self.ablation {
            None => {}
            Some(Ablation::Vortex) => f.vortex = false,
            Some(Ablation::Pressure) => f.pressure = false,
            Some(Ablation::Viscosity) => f.viscosity = false,
            Some(Ablation::TypeMatching) => f.type_matching = false,
            Some(Ablation::Workload) => f.workload = false,
        }
    }
}

/// The ablation set: CoordField as configured, then one variant per switched-off term.
pub fn ablation_variants() -> Vec<Variant> {
    std::iter::once(Variant::plain(Algorithm::Coordfield))
        .chain(Ablation::ALL.into_iter().map(Variant::ablated))
        .collect()
}

/// The variants a bench runs, from `--algorithms` and `--ablation`, in order, without
/// repeats. An unknown or unavailable name is bad input that names it.
pub fn select_variants(algorithms: Option<&str>, ablation: bool, available: &[Algorithm]) -> Result<Vec<Variant>> {
    let mut list: Vec<Variant> = Vec::new();
    let all = || available.iter().copied().map(Variant::plain).collect::<Vec<_>>();
    match algorithms {
        None if !ablation => list.extend(all()),
        None => {}
        Some(text) => {
            for name in text.split(',').map(str::trim) {
                if name.is_empty() {
                    continue;
                }
                if name == "all" {
                    list.extend(all());
                    continue;
                }
                match Variant::from_name(name) {
                    Some(v) if available.contains(&v.algorithm) => list.push(v),
                    _ => {
                        let names: Vec<&str> = available.iter().map(|a| a.name()).collect();
                        return Err(bad(format!(
                            "unknown or unavailable algorithm {name:?}; this build has: {} (and the ablation variants {})",
                            names.join(", "),
                            Ablation::ALL.map(Ablation::variant_name).join(", ")
                        )));
                    }
                }
            }
        }
    }
    if ablation {
        list.extend(ablation_variants());
    }
    let mut seen = std::collections::HashSet::new();
    list.retain(|v| seen.insert(v.name.clone()));
    if list.is_empty() {
        return Err(bad("--algorithms names no algorithm"));
    }
    Ok(list)
}

/// Every numeric metric of `run --json`, in report order.
pub const METRICS: [&str; 14] = [
    "completion_rate",
    "coverage_efficiency",
    "load_balance_cv",
    "jain_index",
    "utilization",
    "response_time_mean_s",
    "response_time_p95_s",
    "tasks_never_served",
    "distance_per_completed_task_m",
    "min_separation_m",
    "building_incursions",
    "wall_time_s",
    "plan_ms_mean",
    "decision_us_mean",
];

/// The metrics that measure the machine, not the allocation: they differ between two runs
/// of the same seeds, and determinism checks leave them out.
pub const TIMING_METRICS: [&str; 3] = ["wall_time_s", "plan_ms_mean", "decision_us_mean"];

/// The values of [`METRICS`] for one episode.
pub fn metric_values(o: &Outcome) -> [f64; 14] {
    let s = &o.summary;
    [
        s.completion_rate,
        s.coverage_efficiency,
        s.load_balance_cv,
        s.jain_index,
        s.utilization,
        s.response_time_mean_s,
        s.response_time_p95_s,
        s.tasks_never_served as f64,
        s.distance_per_completed_task_m,
        s.min_separation_m,
        s.building_incursions as f64,
        o.wall_time_s,
        world::metrics::mean(&o.plan_ms),
        o.decision_us_mean,
    ]
}

/// Two-sided 95% critical values of Student's t for 1 to 30 degrees of freedom.
const T_975: [f64; 30] = [
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145, 2.131, 2.120,
    2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
];

/// The 0.975 quantile of Student's t with `df` degrees of freedom: the table up to 30, then
/// the Cornish–Fisher expansion around the normal 1.959964 (within 1e-4 of the exact value
/// there, e.g. 2.0096 for 49, the df of 50 rounds; it tends to 1.96).
pub fn t_975(df: usize) -> f64 {
    match df {
        0 => f64::NAN,
        1..=30 => T_975[df - 1],
        _ => {
            let z: f64 = 1.959_963_984_540_054;
            let v = df as f64;
            let (z3, z5, z7) = (z.powi(3), z.powi(5), z.powi(7));
            z + (z3 + z) / (4.0 * v)
                + (5.0 * z5 + 16.0 * z3 + 3.0 * z) / (96.0 * v * v)
                + (3.0 * z7 + 19.0 * z5 + 17.0 * z3 - 15.0 * z) / (384.0 * v * v * v)
        }
    }
}

/// Mean, 95% confidence half-width (Student t, sample standard deviation), min and max.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stats {
    pub mean: f64,
    pub ci95: f64,
    pub min: f64,
    pub max: f64,
}

/// The [`Stats`] of `xs` (one round: a CI of 0; none: NaN).
pub fn stats(xs: &[f64]) -> Stats {
    let n = xs.len();
    if n == 0 {
        return Stats { mean: f64::NAN, ci95: f64::NAN, min: f64::NAN, max: f64::NAN };
    }
    let mean = xs.iter().sum::<f64>() / n as f64;
    let min = xs.iter().copied().fold(f64::INFINITY, f64::min);
    let max = xs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let ci95 = if n < 2 {
        0.0
    } else {
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        t_975(n - 1) * (var / n as f64).sqrt()
    };
    Stats { mean, ci95, min, max }
}

/// A JSON object whose keys keep their order.
#[derive(Debug, Clone)]
struct Ordered<V>(Vec<(String, V)>);

impl<V: Serialize> Serialize for Ordered<V> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(Some(self.0.len()))?;
        for (k, v) in &self.0 {
            m.serialize_entry(k, v)?;
        }
        m.end()
    }
}

/// The `bench --json` document: CONTRACT.md keys first, extras after.
#[derive(Debug, Serialize)]
struct BenchDoc<'a> {
    rounds: usize,
    algorithms: Ordered<Ordered<Stats>>,
    seed_base: u64,
    uavs: usize,
    mode: &'static str,
    jobs: usize,
    scenario: &'a str,
    duration_s: f64,
    timing_metrics: [&'static str; 3],
    wall_time_s: f64,
}

/// One episode of the bench.
#[derive(Debug, Clone, Copy)]
struct Job {
    variant: usize,
    round: usize,
    seed: u64,
}

/// Run the bench command.
pub fn cmd_bench(args: BenchArgs) -> Result<()> {
    if args.sweep {
        return cmd_sweep(&args);
    }
    if args.report_only {
        let (Some(out), Some(md)) = (&args.out, &args.markdown) else {
            return Err(bad("--report-only needs --out DIR and --markdown FILE"));
        };
        let path = out.join("bench.json");
        let text = std::fs::read_to_string(&path).map_err(|e| bad(format!("cannot read {}: {e}", path.display())))?;
        let doc: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| bad(format!("{} is not a bench document: {e}", path.display())))?;
        return write_markdown(md, &doc, out);
    }
    let started = Instant::now();
    check_rounds(&args)?;
    let variants = select_variants(args.algorithms.as_deref(), args.ablation, &available_algorithms())?;
    let base = load_scenario(args.scenario.as_ref(), args.uavs, None, args.duration)?;
    let jobs = match args.mode {
        Mode::Process => {
            if args.jobs.is_some_and(|j| j > 1) {
                eprintln!("coordfield: --mode process runs one episode at a time; --jobs ignored");
            }
            1
        }
        Mode::Inproc => inproc_jobs(&args),
    };
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from("out").join(format!("bench-{}", timestamp())));
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create output folder {}", out.display()))?;
    std::fs::write(out.join("scenario.toml"), base.to_toml())
        .with_context(|| format!("cannot write {}", out.join("scenario.toml").display()))?;

    let queue = job_queue(&args, variants.len());
    let jobs = jobs.min(queue.len()).max(1);
    let names: Vec<&str> = variants.iter().map(|v| v.name.as_str()).collect();
    eprintln!(
        "coordfield: bench of {} × {} rounds ({} episodes; seeds {}..={}), {} UAVs, {} s, mode {}, {} jobs -> {}",
        names.join(", "),
        args.rounds,
        queue.len(),
        args.seed_base,
        args.seed_base + args.rounds as u64 - 1,
        base.n_uavs(),
        base.duration_s,
        args.mode.name(),
        jobs,
        out.display()
    );

    let outcomes = run_queue(&base, &variants, &queue, jobs, args.mode, &out)?;

    // values[variant][metric] = one value per round, in round order.
    let mut values: Vec<Vec<Vec<f64>>> = vec![vec![Vec::with_capacity(args.rounds); METRICS.len()]; variants.len()];
    let mut rounds_csv = format!("algorithm,round,seed,{}\n", METRICS.join(","));
    let mut order: Vec<usize> = (0..queue.len()).collect();
    order.sort_by_key(|&i| (queue[i].variant, queue[i].round));
    for i in order {
        let job = queue[i];
        let vals = metric_values(&outcomes[i]);
        for (m, v) in vals.iter().enumerate() {
            values[job.variant][m].push(*v);
        }
        let cells: Vec<String> = vals.iter().map(|v| v.to_string()).collect();
        rounds_csv.push_str(&format!(
            "{},{},{},{}\n",
            variants[job.variant].name,
            job.round,
            job.seed,
            cells.join(",")
        ));
    }
    let table: Vec<Vec<Stats>> =
        values.iter().map(|per_metric| per_metric.iter().map(|xs| stats(xs)).collect()).collect();

    let mut summary_csv = String::from("algorithm,metric,rounds,mean,ci95,min,max\n");
    for (v, row) in variants.iter().zip(&table) {
        for (key, s) in METRICS.iter().zip(row) {
            summary_csv
                .push_str(&format!("{},{},{},{},{},{},{}\n", v.name, key, args.rounds, s.mean, s.ci95, s.min, s.max));
        }
    }
    let doc = BenchDoc {
        rounds: args.rounds,
        algorithms: Ordered(
            variants
                .iter()
                .zip(&table)
                .map(|(v, row)| {
                    (
                        v.name.clone(),
                        Ordered(METRICS.iter().map(|k| (*k).to_owned()).zip(row.iter().copied()).collect()),
                    )
                })
                .collect(),
        ),
        seed_base: args.seed_base,
        uavs: base.n_uavs(),
        mode: args.mode.name(),
        jobs,
        scenario: &base.name,
        duration_s: base.duration_s,
        timing_metrics: TIMING_METRICS,
        wall_time_s: started.elapsed().as_secs_f64(),
    };
    let json = serde_json::to_string(&doc)?;
    let write = |name: &str, text: &str| -> Result<()> {
        let p = out.join(name);
        std::fs::write(&p, text).with_context(|| format!("cannot write {}", p.display()))
    };
    write("bench.json", &(serde_json::to_string_pretty(&doc)? + "\n"))?;
    write("rounds.csv", &rounds_csv)?;
    write("summary.csv", &summary_csv)?;
    let title = format!(
        "CoordField bench — scenario {}, {} rounds, seed base {} ({} UAVs, {} s, {})",
        base.name,
        args.rounds,
        args.seed_base,
        base.n_uavs(),
        base.duration_s,
        args.mode.name()
    );
    chart(&out.join("bench"), &title, &variants, &table)?;
    if let Some(md) = &args.markdown {
        write_markdown(md, &serde_json::to_value(&doc)?, &out)?;
    }

    if args.json {
        outln!("{json}");
    } else {
        print_table(&doc, &variants, &table, &out);
    }
    Ok(())
}

/// The checks of `--rounds`, `--jobs` and `--seed-base` shared by the bench and the sweep.
fn check_rounds(args: &BenchArgs) -> Result<()> {
    if args.rounds == 0 {
        return Err(bad("--rounds must be at least 1"));
    }
    if args.jobs == Some(0) {
        return Err(bad("--jobs must be at least 1"));
    }
    if args.seed_base.checked_add(args.rounds as u64 - 1).is_none() {
        return Err(bad(format!("--seed-base {} + {} rounds overflows the seed range", args.seed_base, args.rounds)));
    }
    Ok(())
}

/// In-process worker threads: `--jobs`, or the available cores.
fn inproc_jobs(args: &BenchArgs) -> usize {
    args.jobs.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1))
}

/// Every (round, variant) episode, round-major, with round r on seed `seed-base + r`.
fn job_queue(args: &BenchArgs, variants: usize) -> Vec<Job> {
    (0..args.rounds)
        .flat_map(|round| (0..variants).map(move |variant| (round, variant)))
        .map(|(round, variant)| Job { variant, round, seed: args.seed_base + round as u64 })
        .collect()
}

/// Run every job of `queue` on `jobs` threads; the outcomes come back in queue order.
fn run_queue(
    base: &Scenario,
    variants: &[Variant],
    queue: &[Job],
    jobs: usize,
    mode: Mode,
    out: &Path,
) -> Result<Vec<Outcome>> {
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let slots: Vec<Mutex<Option<Outcome>>> = queue.iter().map(|_| Mutex::new(None)).collect();
    let first_error: Mutex<Option<anyhow::Error>> = Mutex::new(None);
    let progress = Progress::new(queue.len());
    let worker = || {
        while !failed.load(Ordering::SeqCst) {
            let i = next.fetch_add(1, Ordering::SeqCst);
            let Some(job) = queue.get(i).copied() else { break };
            let variant = &variants[job.variant];
            let result =
                std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run_one(base, variant, job, mode, out)))
                    .unwrap_or_else(|p| {
                        let msg = p
                            .downcast_ref::<&str>()
                            .map(|s| (*s).to_owned())
                            .or_else(|| p.downcast_ref::<String>().cloned())
                            .unwrap_or_else(|| "panic".to_owned());
                        Err(anyhow!("panicked: {msg}"))
                    });
            match result {
                Ok(o) => {
                    *slots[i].lock().unwrap_or_else(|e| e.into_inner()) = Some(o);
                    let d = done.fetch_add(1, Ordering::SeqCst) + 1;
                    progress.report(d, &variant.name, job.round);
                }
                Err(e) => {
                    let e = e.context(format!("{} round {} (seed {})", variant.name, job.round, job.seed));
                    first_error.lock().unwrap_or_else(|e| e.into_inner()).get_or_insert(e);
                    failed.store(true, Ordering::SeqCst);
                }
            }
        }
    };
    std::thread::scope(|s| -> Result<()> {
        let handles = (0..jobs)
            .map(|k| {
                std::thread::Builder::new()
                    .name(format!("bench-{k}"))
                    .stack_size(32 << 20)
                    .spawn_scoped(s, worker)
                    .context("cannot start a bench worker thread")
            })
            .collect::<Result<Vec<_>>>()?;
        for h in handles {
            let _ = h.join();
        }
        Ok(())
    })?;
    progress.finish();
    if let Some(e) = first_error.into_inner().unwrap_or_else(|e| e.into_inner()) {
        return Err(e);
    }
    slots
        .into_iter()
        .enumerate()
        .map(|(i, m)| {
            m.into_inner()
                .unwrap_or_else(|e| e.into_inner())
                .ok_or_else(|| anyhow!("episode {i} of the bench produced nothing"))
        })
        .collect()
}

/// One episode: the base scenario with this round's seed and this variant's algorithm.
fn run_one(base: &Scenario, variant: &Variant, job: Job, mode: Mode, out: &Path) -> Result<Outcome> {
    let mut sc = base.clone();
    sc.seed = job.seed;
    variant.apply(&mut sc);
    // Instructions without pinned tasks go through the semantic parser, as in `run`: the
    // embedded backend (offline, deterministic), over this round's city.
    let specs = resolve_instructions(&mut sc, &[], BackendName::Embedded)?;
    match mode {
        Mode::Inproc => episode::run_inproc(&sc, specs, None),
        Mode::Process => {
            let dir = out.join("runs").join(format!("{}-r{:03}", variant.name, job.round));
            std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
            episode::run_process(&sc, specs, &dir, &ProcessOptions::default())
        }
    }
}

/// The progress line on stderr: rewritten in place on a terminal, one line per tenth of the
/// work otherwise (logs stay short).
#[derive(Debug)]
struct Progress {
    total: usize,
    tty: bool,
    lock: Mutex<usize>,
}

impl Progress {
    fn new(total: usize) -> Self {
        Self { total, tty: std::io::stderr().is_terminal(), lock: Mutex::new(0) }
    }

    fn report(&self, done: usize, name: &str, round: usize) {
        let mut shown = self.lock.lock().unwrap_or_else(|e| e.into_inner());
        if done <= *shown {
            return;
        }
        let line = format!("[{done}/{}] {name} round {round}", self.total);
        let mut err = std::io::stderr().lock();
        if self.tty {
            let _ = write!(err, "\r{line:<60}");
            let _ = err.flush();
        } else if done * 10 / self.total != *shown * 10 / self.total || done == self.total {
            let _ = writeln!(err, "{line}");
        } else {
            return;
        }
        *shown = done;
    }

    fn finish(&self) {
        if self.tty && *self.lock.lock().unwrap_or_else(|e| e.into_inner()) > 0 {
            eprintln!();
        }
    }
}

/// The grouped bar chart: CR, CE, UUR and Jain (all in [0, 1]) per algorithm, with CIs, as
/// `<stem>.png` and `<stem>.svg`.
fn chart(stem: &Path, title: &str, variants: &[Variant], table: &[Vec<Stats>]) -> Result<()> {
    const SHOWN: [(&str, &str); 4] = [
        ("completion_rate", "CR (completion)"),
        ("coverage_efficiency", "CE (coverage)"),
        ("utilization", "UUR (utilization)"),
        ("jain_index", "Jain (load balance)"),
    ];
    let idx = |key: &str| METRICS.iter().position(|k| *k == key).unwrap_or(0);
    let groups: Vec<String> = SHOWN.iter().map(|(_, label)| (*label).to_owned()).collect();
    let series: Vec<String> = variants.iter().map(|v| v.name.clone()).collect();
    let values: Vec<Vec<Bar>> = table
        .iter()
        .map(|row| SHOWN.iter().map(|(key, _)| row[idx(key)]).map(|s| Bar { value: s.mean, err: s.ci95 }).collect())
        .collect();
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

/// Decimals shown for a metric in the human table.
fn decimals(key: &str) -> usize {
    match key {
        "response_time_mean_s" | "response_time_p95_s" | "decision_us_mean" => 1,
        "distance_per_completed_task_m" => 0,
        "tasks_never_served" | "building_incursions" | "min_separation_m" | "wall_time_s" => 2,
        _ => 3,
    }
}

fn print_table(doc: &BenchDoc<'_>, variants: &[Variant], table: &[Vec<Stats>], out: &Path) {
    outln!(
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
    );
    outln!("mean ± 95% CI over the rounds");
    const PER_BLOCK: usize = 4;
    for (block, chunk) in variants.chunks(PER_BLOCK).enumerate() {
        let cell = chunk.iter().map(|v| v.name.len()).max().unwrap_or(0).max(20);
        outln!();
        let mut head = format!("{:<31}", "metric");
        for v in chunk {
            head.push_str(&format!(" {:>cell$}", v.name));
        }
        outln!("{head}");
        for (m, key) in METRICS.iter().enumerate() {
            let d = decimals(key);
            let mut line = format!("{key:<31}");
            for (j, _) in chunk.iter().enumerate() {
                let s = table[block * PER_BLOCK + j][m];
                line.push_str(&format!(" {:>cell$}", format!("{:.d$} ± {:.d$}", s.mean, s.ci95)));
            }
            outln!("{line}");
        }
    }
    outln!();
    outln!("results in {} (bench.json, rounds.csv, summary.csv, bench.png, bench.svg)", out.display());
}

/// Metrics shown on the results page: (key, label, higher is better).
const PAGE_METRICS: [(&str, &str, bool); 12] = [
    ("completion_rate", "completion rate (CR)", true),
    ("coverage_efficiency", "coverage efficiency (CE)", true),
    ("load_balance_cv", "load balance CV (TLB, lower is better)", false),
    ("jain_index", "Jain index", true),
    ("utilization", "utilization (UUR)", true),
    ("response_time_mean_s", "response time mean (s)", false),
    ("response_time_p95_s", "response time p95 (s)", false),
    ("tasks_never_served", "tasks never served", false),
    ("distance_per_completed_task_m", "distance per completed task (m)", false),
    ("min_separation_m", "min separation (m)", true),
    ("building_incursions", "building incursions", false),
    ("plan_ms_mean", "re-plan compute (ms, centralized)", false),
];

/// The metrics of the scaling page, with their labels.
const SWEEP_METRICS: [(&str, &str); 8] = [
    ("completion_rate", "CR"),
    ("coverage_efficiency", "CE"),
    ("utilization", "UUR"),
    ("jain_index", "Jain"),
    ("response_time_mean_s", "response (s)"),
    ("decision_us_mean", "decision (µs/agent/tick)"),
    ("plan_ms_mean", "re-plan (ms)"),
    ("wall_time_s", "episode wall (s)"),
];

/// One cell of the sweep: a fleet size and an arrival scale, with each variant's stats.
#[derive(Debug, Serialize)]
struct SweepCell {
    uavs: usize,
    arrival_scale: f64,
    tasks_released_mean: f64,
    algorithms: Ordered<Ordered<Stats>>,
}

/// `bench --sweep`: the bench at every (fleet size, arrival scale).
fn cmd_sweep(args: &BenchArgs) -> Result<()> {
    let started = Instant::now();
    check_rounds(args)?;
    if args.mode != Mode::Inproc {
        return Err(bad("--sweep runs in --mode inproc only"));
    }
    if args.sweep_uavs.is_empty() || args.sweep_uavs.contains(&0) {
        return Err(bad("--sweep-uavs needs fleet sizes of at least 1"));
    }
    if args.sweep_arrivals.is_empty() || args.sweep_arrivals.iter().any(|f| !(f.is_finite() && *f >= 0.0)) {
        return Err(bad("--sweep-arrivals needs finite, non-negative factors"));
    }
    let variants = select_variants(args.algorithms.as_deref(), args.ablation, &available_algorithms())?;
    let jobs = inproc_jobs(args);
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from("out").join(format!("sweep-{}", timestamp())));
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create output folder {}", out.display()))?;
    let mut cells = Vec::new();
    let mut csv = String::from("uavs,arrival_scale,algorithm,metric,rounds,mean,ci95,min,max\n");
    let mut scenario_name = String::new();
    let mut duration = 0.0;
    for &n in &args.sweep_uavs {
        for &scale in &args.sweep_arrivals {
            let mut base = load_scenario(args.scenario.as_ref(), Some(n), None, args.duration)?;
            base.events = base.events.scaled(scale);
            scenario_name.clone_from(&base.name);
            duration = base.duration_s;
            let queue = job_queue(args, variants.len());
            eprintln!("coordfield: sweep cell {n} UAVs, arrivals ×{scale}: {} episodes", queue.len());
            let outcomes = run_queue(&base, &variants, &queue, jobs.min(queue.len()), Mode::Inproc, &out)?;
            let mut values: Vec<Vec<Vec<f64>>> = vec![vec![Vec::new(); METRICS.len()]; variants.len()];
            let mut released = Vec::new();
            for (job, o) in queue.iter().zip(&outcomes) {
                for (m, v) in metric_values(o).iter().enumerate() {
                    values[job.variant][m].push(*v);
                }
                released.push(o.summary.tasks_released as f64);
            }
            let algorithms = Ordered(
                variants
                    .iter()
                    .zip(&values)
                    .map(|(v, per_metric)| {
                        let row: Vec<(String, Stats)> = SWEEP_METRICS
                            .iter()
                            .filter_map(|(key, _)| {
                                let m = METRICS.iter().position(|k| k == key)?;
                                Some(((*key).to_owned(), stats(&per_metric[m])))
                            })
                            .collect();
                        for (key, st) in &row {
                            csv.push_str(&format!(
                                "{n},{scale},{},{key},{},{},{},{},{}\n",
                                v.name, args.rounds, st.mean, st.ci95, st.min, st.max
                            ));
                        }
                        (v.name.clone(), Ordered(row))
                    })
                    .collect(),
            );
            cells.push(SweepCell {
                uavs: n,
                arrival_scale: scale,
                tasks_released_mean: stats(&released).mean,
                algorithms,
            });
        }
    }
    let doc = serde_json::json!({
        "rounds": args.rounds,
        "seed_base": args.seed_base,
        "scenario": scenario_name,
        "duration_s": duration,
        "jobs": jobs,
        "wall_time_s": started.elapsed().as_secs_f64(),
        "cells": cells,
    });
    let write = |name: &str, text: &str| -> Result<()> {
        let p = out.join(name);
        std::fs::write(&p, text).with_context(|| format!("cannot write {}", p.display()))
    };
    write("sweep.json", &(serde_json::to_string_pretty(&doc)? + "\n"))?;
    write("sweep.csv", &csv)?;
    if let Some(md) = &args.markdown {
        write_sweep_markdown(md, &doc, args, &out)?;
    }
    if args.json {
        outln!("{}", serde_json::to_string(&doc)?);
    } else {
        outln!("sweep written to {} ({:.0} s wall)", out.display(), started.elapsed().as_secs_f64());
    }
    Ok(())
}

/// The scaling page: one table per metric, rows = (fleet size, arrival scale), columns = variants.
fn write_sweep_markdown(path: &Path, doc: &serde_json::Value, args: &BenchArgs, out: &Path) -> Result<()> {
    let cells = doc["cells"].as_array().context("sweep document without cells")?;
    let names: Vec<String> = cells
        .first()
        .and_then(|c| c["algorithms"].as_object())
        .map(|m| m.keys().cloned().collect())
        .unwrap_or_default();
    let mut md = String::from("# Scaling: fleet size and task arrival rate\n\n");
    md.push_str(&format!(
        "Generated by `coordfield bench --sweep --sweep-uavs {} --sweep-arrivals {} --rounds {} --algorithms {}{} --seed-base {} --out {} --markdown {}`.\n\n",
        args.sweep_uavs.iter().map(|n| n.to_string()).collect::<Vec<_>>().join(","),
        args.sweep_arrivals.iter().map(|n| n.to_string()).collect::<Vec<_>>().join(","),
        args.rounds,
        names.join(","),
        args.duration.map(|d| format!(" --duration {d}")).unwrap_or_default(),
        args.seed_base,
        out.display(),
        path.display()
    ));
    md.push_str(&format!(
        "Machine: {}. Scenario `{}`, {} s per episode, {} rounds per cell (mean ± 95% CI), {} parallel jobs; {:.0} s wall in all. \
         The fleet keeps the scenario's type shares; the arrival scale multiplies the rates of the emergent events \
         (crowds, incidents, signal faults, suspects); the timed instructions stay as they are.\n\n",
        machine_line(),
        doc["scenario"].as_str().unwrap_or("?"),
        doc["duration_s"],
        doc["rounds"],
        doc["jobs"],
        doc["wall_time_s"].as_f64().unwrap_or(0.0)
    ));
    for (key, label) in SWEEP_METRICS {
        md.push_str(&format!("## {label}\n\n| UAVs | arrivals | tasks |"));
        for n in &names {
            md.push_str(&format!(" {n} |"));
        }
        md.push_str("\n|---|---|---|");
        for _ in &names {
            md.push_str("---|");
        }
        md.push('\n');
        for c in cells {
            md.push_str(&format!(
                "| {} | ×{} | {:.0} |",
                c["uavs"],
                c["arrival_scale"].as_f64().unwrap_or(f64::NAN),
                c["tasks_released_mean"].as_f64().unwrap_or(f64::NAN)
            ));
            for n in &names {
                let st = &c["algorithms"][n.as_str()][key];
                let (m, ci) = (st["mean"].as_f64().unwrap_or(f64::NAN), st["ci95"].as_f64().unwrap_or(0.0));
                match mean_ci_cell(key, m, ci) {
                    Some(cell) => md.push_str(&format!(" {cell} |")),
                    None => md.push_str(" — |"),
                }
            }
            md.push('\n');
        }
        md.push('\n');
    }
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let stem = path.file_stem().map(|s| s.to_string_lossy().to_lowercase()).unwrap_or_else(|| "scaling".into());
    let commentary_name = format!("{stem}-commentary.md");
    match std::fs::read_to_string(dir.join(&commentary_name)) {
        Ok(text) => md.push_str(&text),
        Err(_) => md.push_str(&format!("(No commentary: write it in {commentary_name} beside this page.)\n")),
    }
    std::fs::write(path, md).with_context(|| format!("cannot write {}", path.display()))
}

/// `mean ± ci` with digits by magnitude; `None` for a re-plan time of 0 (no planner).
fn mean_ci_cell(key: &str, m: f64, ci: f64) -> Option<String> {
    if key == "plan_ms_mean" && m == 0.0 {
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

fn machine_line() -> String {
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

/// The results page of a bench document: the command, the machine, the table with the best
/// value of each row in bold, the chart, and the hand-written commentary kept in
/// `results-commentary.md` beside the page.
pub fn write_markdown(path: &std::path::Path, doc: &serde_json::Value, out: &std::path::Path) -> Result<()> {
    let algos = doc["algorithms"].as_object().context("bench document without algorithms")?;
    let names: Vec<&String> = algos.keys().collect();
    let rounds = doc["rounds"].as_u64().unwrap_or(0);
    let seed_base = doc["seed_base"].as_u64().unwrap_or(1);
    let stem = path.file_stem().map(|s| s.to_string_lossy().to_lowercase()).unwrap_or_else(|| "results".into());
    let ablation = names.iter().all(|n| n.starts_with("coordfield"));
    let mut md = String::new();
    if ablation {
        md.push_str("# Ablation: CoordField with one term of the field switched off\n\n");
    } else {
        md.push_str("# Results: CoordField against the baselines\n\n");
    }
    md.push_str(&format!(
        "Generated by `coordfield bench --rounds {rounds} --algorithms {} --seed-base {seed_base} --out {} --markdown {}` \
         (this page only: the same command with `--report-only`).\n\n",
        names.iter().map(|s| s.as_str()).collect::<Vec<_>>().join(","),
        out.display(),
        path.display()
    ));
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
    md.push_str(&format!("## Mean ± 95% confidence interval over {rounds} rounds\n\n"));
    md.push_str("| metric |");
    for n in &names {
        md.push_str(&format!(" {n} |"));
    }
    md.push_str("\n|---|");
    for _ in &names {
        md.push_str("---|");
    }
    md.push('\n');
    for (key, label, higher) in PAGE_METRICS {
        let cells: Vec<(f64, f64)> = names
            .iter()
            .map(|n| {
                (
                    algos[n.as_str()][key]["mean"].as_f64().unwrap_or(f64::NAN),
                    algos[n.as_str()][key]["ci95"].as_f64().unwrap_or(0.0),
                )
            })
            .collect();
        let best = cells
            .iter()
            .map(|c| c.0)
            .filter(|v| v.is_finite())
            .fold(None, |b: Option<f64>, v| Some(b.map_or(v, |b| if higher { b.max(v) } else { b.min(v) })));
        md.push_str(&format!("| {label} |"));
        for (m, ci) in cells {
            let Some(cell) = mean_ci_cell(key, m, ci) else {
                md.push_str(" — |");
                continue;
            };
            if key != "plan_ms_mean" && best.is_some_and(|b| (b - m).abs() < 1e-12) && names.len() > 1 {
                md.push_str(&format!(" **{cell}** |"));
            } else {
                md.push_str(&format!(" {cell} |"));
            }
        }
        md.push('\n');
    }
    md.push_str("\nBold: the best mean of the row (not a significance test; compare the intervals).\n\n");
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(std::path::Path::new("."));
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let png = out.join("bench.png");
    if png.is_file() {
        let name = format!("{stem}.png");
        std::fs::copy(&png, dir.join(&name)).with_context(|| format!("cannot copy {}", png.display()))?;
        md.push_str(&format!("![CR, CE, UUR and Jain per algorithm with 95% CIs]({name})\n\n"));
    }
    let commentary_name = format!("{stem}-commentary.md");
    match std::fs::read_to_string(dir.join(&commentary_name)) {
        Ok(text) => md.push_str(&text),
        Err(_) => md.push_str(&format!("(No commentary: write it in {commentary_name} beside this page.)\n")),
    }
    std::fs::write(path, md).with_context(|| format!("cannot write {}", path.display()))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may panic on purpose
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn t_quantiles_match_the_table_and_the_exact_values_beyond_it() {
        assert_eq!(t_975(1), 12.706);
        assert_eq!(t_975(2), 4.303);
        assert_eq!(t_975(9), 2.262);
        assert_eq!(t_975(30), 2.042);
        // Exact values: t(0.975; 40) = 2.0211, 49 = 2.0096, 60 = 2.0003, 120 = 1.9799.
        assert!(close(t_975(40), 2.0211, 2e-4), "{}", t_975(40));
        assert!(close(t_975(49), 2.0096, 2e-4), "{}", t_975(49));
        assert!(close(t_975(60), 2.0003, 2e-4), "{}", t_975(60));
        assert!(close(t_975(120), 1.9799, 2e-4), "{}", t_975(120));
        assert!(close(t_975(1_000_000), 1.96, 1e-3));
        assert!(t_975(31) < t_975(30) && t_975(31) > t_975(32));
        assert!(t_975(0).is_nan());
    }

    #[test]
    fn stats_give_mean_min_max_and_the_t_interval() {
        let s = stats(&[1.0, 2.0, 3.0, 4.0, 5.0]);
        assert_eq!(s.mean, 3.0);
        assert_eq!((s.min, s.max), (1.0, 5.0));
        // s = sqrt(2.5), n = 5, t(4) = 2.776: 2.776 · 1.5811 / 2.2361 = 1.9629.
        assert!(close(s.ci95, 2.776 * 2.5f64.sqrt() / 5f64.sqrt(), 1e-12));
        assert!(close(s.ci95, 1.9629, 1e-4));
        let two = stats(&[0.4, 0.6]);
        // s = 0.1414, n = 2, t(1) = 12.706: half-width 12.706 · 0.1 = 1.2706.
        assert!(close(two.mean, 0.5, 1e-12) && close(two.ci95, 1.2706, 1e-9));
        let one = stats(&[7.5]);
        assert_eq!(one, Stats { mean: 7.5, ci95: 0.0, min: 7.5, max: 7.5 });
        let flat = stats(&[2.0; 50]);
        assert_eq!((flat.mean, flat.ci95), (2.0, 0.0));
        assert!(stats(&[]).mean.is_nan());
    }

    #[test]
    fn variants_are_selected_in_order_without_repeats_and_bad_names_are_bad_input() {
        let avail = [Algorithm::Coordfield, Algorithm::Astar, Algorithm::Hungarian];
        let names = |v: Vec<Variant>| v.into_iter().map(|v| v.name).collect::<Vec<_>>();
        assert_eq!(names(select_variants(None, false, &avail).unwrap()), ["coordfield", "astar", "hungarian"]);
        assert_eq!(
            names(select_variants(Some("hungarian, coordfield,hungarian"), false, &avail).unwrap()),
            ["hungarian", "coordfield"]
        );
        let abl = names(select_variants(None, true, &avail).unwrap());
        assert_eq!(abl.len(), 6);
        assert_eq!(abl[0], "coordfield");
        assert!(abl.contains(&"coordfield-no-type-matching".to_owned()));
        let both = names(select_variants(Some("hungarian,coordfield"), true, &avail).unwrap());
        assert_eq!(both.len(), 7);
        assert_eq!(&both[..2], ["hungarian", "coordfield"]);
        assert_eq!(
            names(select_variants(Some("coordfield-no-vortex"), false, &avail).unwrap()),
            ["coordfield-no-vortex"]
        );
        for wrong in ["nope", "cbba", ""] {
            let e = select_variants(Some(wrong), false, &avail).unwrap_err();
            assert!(e.downcast_ref::<BadInput>().is_some(), "{wrong}: {e}");
            if !wrong.is_empty() {
                assert!(e.to_string().contains(wrong), "{e}");
            }
        }
    }

    #[test]
    fn ablation_variants_switch_exactly_their_term_off() {
        let base = Scenario::builtin();
        for v in ablation_variants() {
            let mut sc = base.clone();
            v.apply(&mut sc);
            assert_eq!(sc.algorithm, Algorithm::Coordfield);
            let f = sc.field;
            let off = [!f.vortex, !f.pressure, !f.viscosity, !f.type_matching, !f.workload];
            let expected = Ablation::ALL.map(|a| v.ablation == Some(a));
            assert_eq!(off, expected, "{}", v.name);
        }
    }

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
            timing_metrics: TIMING_METRICS,
            wall_time_s: 0.0,
        };
        let text = serde_json::to_string(&doc).unwrap();
        assert!(
            text.starts_with(
                r#"{"rounds":2,"algorithms":{"zeta":{"b":{"mean":1.0,"ci95":0.0,"min":1.0,"max":1.0}},"alpha":"#
            ),
            "{text}"
        );
    }

    #[test]
    fn timing_metrics_are_metrics() {
        for t in TIMING_METRICS {
            assert!(METRICS.contains(&t));
        }
    }
}
