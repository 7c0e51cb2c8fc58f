//! `coordfield tune` (CONTRACT.md, second round): the same search for every algorithm
//! ([`crate::tune`]) on the tuning seeds, with the bench's episode queue; writes
//! `<algorithm>.toml` (the best parameters, for `bench --params`), `<algorithm>-search.csv`
//! and `<algorithm>-search.json` (every trial) into the output folder.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Result;
use citymap::scenario::{Algorithm, Scenario};

use super::write_file;
use crate::args::{AlgorithmArg, Override, ScenarioArgs, available_algorithms};
use crate::bench::Variant;
use crate::bench::queue::{Job, MAX_JOBS, run_queue};
use crate::interrupt::Interrupted;
use crate::outdir::OutDir;
use crate::output::{OutputArgs, bad, note};
use crate::progress::Progress;
use crate::report::Metrics;
use crate::tune::record::{Search, Trial, seeds_text};
use crate::tune::space::{Dim, markdown_table, space_of};
use crate::tune::{best, defaults_of, objective, params_of, refined, seed_for, stages, trials};

/// Most trials of one search, and most tuning seeds.
pub const MAX_TRIALS: usize = 10_000;
pub const MAX_SEEDS: usize = 1_000;

/// The benchmark's seeds (DESIGN.md §6), which the tuning seeds must not overlap.
pub const BENCHMARK_SEEDS: std::ops::RangeInclusive<u64> = 101..=150;

/// `coordfield tune`.
#[derive(Debug, clap::Args)]
#[command(mut_arg("seed", |a| a.hide(true)))]
pub struct TuneArgs {
    /// The algorithm to tune, or `all` (every algorithm this build has, one after another in
    /// one queue).
    #[arg(long, required_unless_present = "list")]
    pub algorithm: Option<Which>,
    /// Trials per algorithm (K): ⌈K/2⌉ over the whole ranges (trial 0 is the defaults, then
    /// Latin-hypercube points), then the rest in a half-width box around the best of those.
    #[arg(long, required_unless_present = "list")]
    pub trials: Option<usize>,
    /// Tuning seeds: `A-B` or a comma-separated list (DESIGN.md §6: 1–8, disjoint from the
    /// benchmark's 101–150).
    #[arg(long, default_value = "1-8")]
    pub seeds: SeedList,
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Seed of the Latin hypercubes (mixed with each algorithm's name, so that no two
    /// algorithms share their points).
    #[arg(long, default_value_t = 1)]
    pub search_seed: u64,
    /// Search only these of the algorithm's declared keys (comma-separated); the others keep
    /// their defaults. For experiments: the tuned files of the benchmark use every key.
    #[arg(long, value_delimiter = ',')]
    pub keys: Vec<String>,
    /// Episodes run at once (default: the available cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Output folder (default `out/tune-<timestamp>`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the declared parameter ranges of every algorithm (Markdown) and run nothing.
    #[arg(long, conflicts_with_all = ["algorithm", "trials"])]
    pub list: bool,
    #[command(flatten)]
    pub output: OutputArgs,
}

/// `--algorithm NAME|all`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Which {
    All,
    One(Algorithm),
}

impl std::str::FromStr for Which {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        if s == "all" {
            return Ok(Which::All);
        }
        AlgorithmArg::from_name(s).map(|a| Which::One(a.0)).ok_or_else(|| {
            let names: Vec<&str> = Algorithm::ALL.iter().map(|a| a.name()).collect();
            format!("unknown algorithm {s:?}; the names are all, {}", names.join(", "))
        })
    }
}

/// `--seeds A-B|a,b,c`: the tuning seeds, in order, without repeats.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SeedList(pub Vec<u64>);

impl std::str::FromStr for SeedList {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let num = |t: &str| t.trim().parse::<u64>().map_err(|_| format!("{t:?} is not a seed (a whole number)"));
        let mut seeds = Vec::new();
        for part in s.split(',').filter(|p| !p.trim().is_empty()) {
            match part.split_once('-') {
                Some((a, b)) => {
                    let (a, b) = (num(a)?, num(b)?);
                    if a > b || b - a >= MAX_SEEDS as u64 {
                        return Err(format!("{part:?} is not a range of 1 to {MAX_SEEDS} seeds"));
                    }
                    seeds.extend(a..=b);
                }
                None => seeds.push(num(part)?),
            }
            if seeds.len() > MAX_SEEDS {
                return Err(format!("at most {MAX_SEEDS} tuning seeds"));
            }
        }
        let mut seen = std::collections::HashSet::new();
        seeds.retain(|s| seen.insert(*s));
        if seeds.is_empty() {
            return Err("no seed given".into());
        }
        Ok(SeedList(seeds))
    }
}

/// One algorithm's search as it is queued: its declared space (or `--keys` of it), the
/// trials' values, and the scenario of each trial.
struct Plan {
    algorithm: Algorithm,
    space: Vec<Dim>,
    values: Vec<Vec<f64>>,
    scenarios: Vec<Scenario>,
}

impl Plan {
    /// The same search with the trials `values` instead.
    fn with_values(&self, base: &Scenario, values: Vec<Vec<f64>>, first: usize) -> Result<Self> {
        let scenarios = scenarios_of(self.algorithm, &self.space, &values, base, first)?;
        Ok(Self { algorithm: self.algorithm, space: self.space.clone(), values, scenarios })
    }
}

/// The scenario of every trial (numbered from `first`), checked before any episode runs.
fn scenarios_of(
    algorithm: Algorithm,
    space: &[Dim],
    values: &[Vec<f64>],
    base: &Scenario,
    first: usize,
) -> Result<Vec<Scenario>> {
    values
        .iter()
        .enumerate()
        .map(|(t, v)| {
            params_of(space, v).apply(base).map_err(|e| bad(format!("{} trial {}: {e}", algorithm.name(), first + t)))
        })
        .collect()
}

/// Run the search of every algorithm asked for, and write the files.
pub fn run(args: TuneArgs) -> Result<()> {
    if args.list {
        return args
            .output
            .print(&serde_json::json!({"table": markdown_table()}), |o| o.line(markdown_table().trim_end()));
    }
    let started = Instant::now();
    args.scenario.refuse("tune", &[Override::Seed], "the tuning seeds are --seeds")?;
    let k = args.trials.unwrap_or(0);
    if k == 0 || k > MAX_TRIALS {
        return Err(bad(format!("--trials must be 1 to {MAX_TRIALS}, got {k}")));
    }
    if args.jobs.is_some_and(|j| j == 0 || j > MAX_JOBS) {
        return Err(bad(format!("--jobs must be 1 to {MAX_JOBS}, got {}", args.jobs.unwrap_or(0))));
    }
    let seeds = &args.seeds.0;
    if let Some(s) = seeds.iter().find(|s| BENCHMARK_SEEDS.contains(s)) {
        note(format_args!("coordfield: warning: tuning seed {s} is one of the benchmark seeds 101-150 (DESIGN.md §6)"));
    }
    let base = args.scenario.load()?;
    let algorithms = match args.algorithm {
        Some(Which::All) | None => available_algorithms(),
        Some(Which::One(a)) => vec![AlgorithmArg(a).available()?],
    };
    let (k1, k2) = stages(k);
    let plans = algorithms.iter().map(|a| plan_of(*a, &args, &base, k1)).collect::<Result<Vec<_>>>()?;
    let out = OutDir::claim(args.out.as_deref(), "tune")?;
    write_file(&out.join("scenario.toml"), base.to_toml())?;
    let jobs = args.jobs.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1));
    let names: Vec<&str> = algorithms.iter().map(|a| a.name()).collect();
    note(format_args!(
        "coordfield: tune {} with K = {k} trials ({k1} over the ranges, then {k2} around the best) on seeds {} \
         ({} episodes), {} UAVs, {} s -> {}",
        names.join(", "),
        seeds_text(seeds),
        k * seeds.len() * plans.len(),
        base.n_uavs(),
        base.duration_s,
        out.display()
    ));
    let progress = Progress::new((k * seeds.len() * plans.len()) as u64, "tune", !args.output.json);
    let first = run_stage(&plans, 0, seeds, jobs, &out, &progress)?;
    let mut trials_of = match first.trials(&plans) {
        Some(t) => t,
        None => return Err(keep_finished(&out, &[first])?),
    };
    // Stage 2: around each algorithm's best of stage 1.
    let refine = plans
        .iter()
        .zip(&trials_of)
        .map(|(p, done)| {
            let b = best(&done.iter().map(|t| t.objective).collect::<Vec<_>>()).unwrap_or(0);
            let seed = seed_for(args.search_seed, p.algorithm);
            p.with_values(&base, refined(&p.space, &p.values[b], k2, seed), k1)
        })
        .collect::<Result<Vec<_>>>()?;
    if k2 > 0 {
        let second = run_stage(&refine, k1, seeds, jobs, &out, &progress)?;
        match second.trials(&refine) {
            Some(more) => {
                for (all, extra) in trials_of.iter_mut().zip(more) {
                    all.extend(extra);
                }
            }
            None => return Err(keep_finished(&out, &[first, second])?),
        }
    }
    progress.finish();
    let command = crate::output::command_line();
    let mut summary = serde_json::Map::new();
    for (p, trials) in plans.into_iter().zip(trials_of) {
        let search = Search {
            algorithm: p.algorithm,
            subset: !args.keys.is_empty(),
            space: p.space,
            trials,
            seeds: seeds.clone(),
            search_seed: args.search_seed,
            scenario: base.name.clone(),
            uavs: base.n_uavs(),
            duration_s: base.duration_s,
            command: command.clone(),
        };
        let name = p.algorithm.name();
        let file = out.join(format!("{name}.toml"));
        write_file(&file, search.tuned_toml())?;
        write_file(&out.join(format!("{name}-search.csv")), search.csv())?;
        write_file(&out.join(format!("{name}-search.json")), serde_json::to_string_pretty(&search.json())? + "\n")?;
        let mut entry = search.summary();
        entry["file"] = file.display().to_string().into();
        summary.insert(name.to_owned(), entry);
    }
    let doc = serde_json::json!({
        "trials": k,
        "seeds": seeds,
        "search_seed": args.search_seed,
        "scenario": base.name,
        "objective": crate::tune::record::OBJECTIVE,
        "algorithms": summary,
        "episodes": k * seeds.len() * algorithms.len(),
        "jobs": jobs,
        "wall_time_s": started.elapsed().as_secs_f64(),
        "out_dir": out.display().to_string(),
    });
    args.output.print(&doc, |o| print_human(o, &doc))
}

/// The search of `algorithm`: its space (all declared keys, or those of `--keys`), trial 0
/// read from `base`, the other trials' points, and every trial's scenario, all checked
/// before any episode runs.
fn plan_of(algorithm: Algorithm, args: &TuneArgs, base: &Scenario, k: usize) -> Result<Plan> {
    let declared = space_of(algorithm);
    let space: Vec<Dim> = if args.keys.is_empty() {
        declared.clone()
    } else {
        if let Some(key) = args.keys.iter().find(|key| !declared.iter().any(|d| d.key == key.as_str())) {
            let names: Vec<&str> = declared.iter().map(|d| d.key).collect();
            return Err(bad(format!(
                "--keys {key} is not a declared parameter of {} (those are: {})",
                algorithm.name(),
                names.join(", ")
            )));
        }
        declared.iter().filter(|d| args.keys.iter().any(|key| key == d.key)).copied().collect()
    };
    let defaults = defaults_of(&space, base).map_err(|key| {
        bad(format!(
            "{}'s parameter {key} is not in this build's scenario schema; tune a subset with --keys",
            algorithm.name()
        ))
    })?;
    let values = trials(&space, &defaults, k, seed_for(args.search_seed, algorithm));
    let scenarios = scenarios_of(algorithm, &space, &values, base, 0)?;
    Ok(Plan { algorithm, space, values, scenarios })
}

/// One stage of a search as it ran: one variant per (algorithm, trial), one job per (seed,
/// variant), and what the queue brought back.
struct Stage {
    variants: Vec<Variant>,
    queue: Vec<Job>,
    outcomes: Vec<Option<crate::episode::Outcome>>,
    interrupted: bool,
}

impl Stage {
    /// Per plan, its trials with their episodes and objectives (`None` when interrupted).
    fn trials(&self, plans: &[Plan]) -> Option<Vec<Vec<Trial>>> {
        if self.interrupted || self.outcomes.iter().any(Option::is_none) {
            return None;
        }
        let mut first = 0;
        let mut all = Vec::with_capacity(plans.len());
        for p in plans {
            let trials: Vec<Trial> = (0..p.values.len())
                .map(|t| {
                    let episodes: Vec<(u64, f64, f64)> = self
                        .queue
                        .iter()
                        .zip(&self.outcomes)
                        .filter(|(j, _)| j.variant == first + t)
                        .filter_map(|(j, o)| {
                            let m = Metrics::of(o.as_ref()?);
                            Some((j.seed, m.completion_rate, m.coverage_efficiency))
                        })
                        .collect();
                    let scores: Vec<(f64, f64)> = episodes.iter().map(|(_, cr, ce)| (*cr, *ce)).collect();
                    Trial { values: p.values[t].clone(), episodes, objective: objective(&scores) }
                })
                .collect();
            first += p.values.len();
            all.push(trials);
        }
        Some(all)
    }
}

/// Run every trial of `plans` (numbered from `first_trial`) on every seed in one queue (the
/// bench's), counting on `progress`.
fn run_stage(
    plans: &[Plan],
    first_trial: usize,
    seeds: &[u64],
    jobs: usize,
    out: &std::path::Path,
    progress: &Progress,
) -> Result<Stage> {
    let mut variants = Vec::new();
    let mut bases = Vec::new();
    for p in plans {
        for (t, sc) in p.scenarios.iter().enumerate() {
            let mut v = Variant::from_name(p.algorithm.name()).ok_or_else(|| bad("no such algorithm"))?;
            v.name = format!("{} trial {}", p.algorithm.name(), first_trial + t);
            variants.push(v);
            bases.push(sc.clone());
        }
    }
    let queue: Vec<Job> = seeds
        .iter()
        .enumerate()
        .flat_map(|(round, &seed)| (0..variants.len()).map(move |variant| Job { variant, round, seed }))
        .collect();
    let jobs = jobs.min(queue.len()).max(1);
    let ran = run_queue(&bases, &variants, &queue, jobs, crate::args::Mode::Inproc, out, progress)?;
    Ok(Stage { variants, queue, outcomes: ran.outcomes, interrupted: ran.interrupted })
}

/// After a Ctrl-C: the episodes that finished, in every stage that ran, kept in
/// `episodes.csv` (one row per episode, as the bench does); the error to return.
fn keep_finished(out: &std::path::Path, stages: &[Stage]) -> Result<anyhow::Error> {
    let (mut variants, mut done, mut outcomes) = (Vec::new(), Vec::new(), Vec::new());
    let mut total = 0;
    for st in stages {
        let offset = variants.len();
        variants.extend(st.variants.iter().cloned());
        total += st.queue.len();
        for (j, o) in st.queue.iter().zip(&st.outcomes) {
            if let Some(o) = o {
                done.push(Job { variant: j.variant + offset, ..*j });
                outcomes.push(o.clone());
            }
        }
    }
    let (_, rows) = crate::bench::report::collect(&variants, &done, &outcomes);
    let path = out.join("episodes.csv");
    write_file(&path, rows)?;
    let kept = format!("{} of {} episodes finished, kept in {}", done.len(), total, path.display());
    Ok(anyhow::Error::new(Interrupted).context(kept))
}

/// The result for a reader: per algorithm the best trial, its objective and the defaults'.
fn print_human(o: &mut crate::output::Out<impl std::io::Write>, doc: &serde_json::Value) -> Result<()> {
    o.line(format_args!(
        "CoordField tune — K = {} trials, seeds {}, objective {}",
        doc["trials"], doc["seeds"], doc["objective"]
    ))?;
    if let Some(algs) = doc["algorithms"].as_object() {
        for (name, a) in algs {
            o.line(format_args!(
                "  {name:<11} {} dims  best trial {:>3}  objective {:.4}  (defaults {:.4})  -> {}",
                a["dimensions"],
                a["best_trial"],
                a["objective"].as_f64().unwrap_or(f64::NAN),
                a["default_objective"].as_f64().unwrap_or(f64::NAN),
                a["file"].as_str().unwrap_or("")
            ))?;
        }
    }
    o.line(format_args!(
        "{} episodes in {:.1} s wall; records in {}",
        doc["episodes"],
        doc["wall_time_s"].as_f64().unwrap_or(0.0),
        doc["out_dir"].as_str().unwrap_or("")
    ))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may panic on purpose
mod tests {
    use super::*;

    #[test]
    fn seed_lists_read_ranges_and_lists_and_refuse_nonsense() {
        assert_eq!("1-8".parse::<SeedList>().unwrap().0, (1..=8).collect::<Vec<_>>());
        assert_eq!("3,1,3, 9".parse::<SeedList>().unwrap().0, [3, 1, 9]);
        for wrong in ["", "8-1", "a", "1-x", "0-5000"] {
            assert!(wrong.parse::<SeedList>().is_err(), "{wrong:?}");
        }
    }

    #[test]
    fn the_algorithm_is_a_name_or_all() {
        assert_eq!("all".parse::<Which>().unwrap(), Which::All);
        assert_eq!("cbba".parse::<Which>().unwrap(), Which::One(Algorithm::Cbba));
        assert!("magic".parse::<Which>().unwrap_err().contains("magic"));
    }
}
