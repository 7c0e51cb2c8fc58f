//! `coordfield chaos` (CONTRACT.md): one process-mode episode in which the supervisor
//! SIGKILLs K agents and SIGSTOPs H agents at given (or seeded random) sim times, optionally
//! restarting them; the same seed without faults as the baseline; the run's report plus how
//! the swarm degraded and recovered ([`ChaosFacts`]).

use std::path::PathBuf;

use anyhow::{Context, Result};
use serde::Serialize;

use citymap::scenario::{Algorithm, Num};

use crate::args::{AlgorithmArg, Mode, ScenarioArgs};
use crate::chaos::{ChaosFacts, plan};
use crate::commands::parse::BackendName;
use crate::episode::{self, ProcessOptions, SupervisionPlan};
use crate::outdir::OutDir;
use crate::output::{Out, OutputArgs, bad, note};
use crate::report::RunReport;
use crate::supervisor::{PolicyName, SupervisionArgs};

/// `coordfield chaos`.
#[derive(Debug, clap::Args)]
#[command(mut_arg("uavs", |a| a.default_value("20").help("Number of UAVs (agent processes)")))]
#[command(mut_arg("seed", |a| a.help("Seed of the city, the traffic, the events and the choice of victims")))]
pub struct ChaosArgs {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Allocation algorithm.
    #[arg(long, value_enum, default_value_t = AlgorithmArg(Algorithm::Coordfield))]
    pub algorithm: AlgorithmArg,
    /// Agents to SIGKILL.
    #[arg(long, default_value_t = 5)]
    pub kill: usize,
    /// Sim time (s) of every fault; seeded random times in [20%, 60%] of the episode if absent.
    #[arg(long, allow_negative_numbers = true)]
    pub at: Option<f64>,
    /// Agents to SIGSTOP (hangs).
    #[arg(long, default_value_t = 0)]
    pub hang: usize,
    /// Kill the centralized planner at this sim time (s): it stops planning without a word,
    /// and the UAVs keep their last assignment. Only for the centralized algorithms.
    #[arg(long, value_name = "SECONDS")]
    pub kill_planner_at: Option<f64>,
    /// Restart failed agents (policy on-failure, up to --max-restarts each).
    #[arg(long)]
    pub restart: bool,
    /// Most restarts per agent with --restart.
    #[arg(long, default_value_t = 3)]
    pub max_restarts: u32,
    /// Wait before a restart (ms).
    #[arg(long, default_value_t = 500)]
    pub restart_delay_ms: u64,
    /// How to run the no-fault baseline: `inproc` gives the same metrics as `process` (the
    /// e2e tests check it) in a fraction of the time.
    #[arg(long, value_enum, default_value_t = Mode::Inproc)]
    pub baseline_mode: Mode,
    /// Output folder (default `out/chaos-<timestamp>`; the baseline goes to `<out>/baseline`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Purpose-built misbehaving agents, `ID=FAULT` (see `run --agent-fault`). Repeatable.
    #[arg(long = "agent-fault", hide = true, value_name = "ID=FAULT", value_parser = crate::supervisor::parse_agent_fault)]
    pub agent_faults: Vec<(u32, String)>,
    #[command(flatten)]
    pub output: OutputArgs,
}

/// The `chaos --json` document: the run's report, then the chaos facts.
#[derive(Debug, Serialize)]
struct ChaosDoc {
    #[serde(flatten)]
    run: RunReport,
    #[serde(flatten)]
    chaos: Option<ChaosFacts>,
}

/// Run the baseline, then the faulty episode, and report.
pub fn run(args: ChaosArgs) -> Result<()> {
    let mut sc = args.scenario.load()?;
    sc.algorithm = args.algorithm.available()?;
    let n = sc.n_uavs();
    if args.kill + args.hang > n {
        return Err(bad(format!("--kill {} plus --hang {} exceed the {n} agents", args.kill, args.hang)));
    }
    if let Some(at) = args.at
        && !(at.is_finite() && at >= 0.0 && at < sc.duration_s)
    {
        return Err(bad(format!(
            "--at must be a sim time within the {} s episode, got {}",
            Num(sc.duration_s),
            Num(at)
        )));
    }
    if let Some(at) = args.kill_planner_at {
        if !sc.algorithm.is_centralized() {
            return Err(bad(format!(
                "--kill-planner-at needs a centralized algorithm (astar, aco, gwo, woa, hungarian); {} has no planner",
                sc.algorithm.name()
            )));
        }
        if !(at.is_finite() && at >= 0.0 && at < sc.duration_s) {
            return Err(bad(format!(
                "--kill-planner-at must be a sim time within the {} s episode, got {}",
                Num(sc.duration_s),
                Num(at)
            )));
        }
    }
    if let Some((id, _)) = args.agent_faults.iter().find(|(id, _)| *id as usize >= n) {
        return Err(bad(format!("--agent-fault names agent {id}, but the run has {n}")));
    }
    let specs = crate::instructions::resolve_instructions(&mut sc, &[], BackendName::Embedded)?;
    let out = OutDir::claim(args.out.as_deref(), "chaos")?;
    // An earlier chaos run's summary in this folder must not pass for this one's.
    out.discard("summary.json")?;
    let actions = plan(n, args.kill, args.hang, args.at, sc.duration_s, sc.seed);
    let quiet = args.output.json;
    if !quiet {
        note(format_args!(
            "coordfield chaos: {n} UAVs, {} s, seed {}; baseline first ({})",
            sc.duration_s,
            sc.seed,
            args.baseline_mode.name()
        ));
    }
    let base_dir = out.join("baseline");
    std::fs::create_dir_all(&base_dir).with_context(|| format!("cannot create {}", base_dir.display()))?;
    let baseline = match args.baseline_mode {
        Mode::Inproc => episode::run_inproc(&sc, specs.clone(), Some(&base_dir))?,
        Mode::Process => episode::run_process(&sc, specs.clone(), &base_dir, &ProcessOptions::default())?,
    };
    let supervision = SupervisionArgs {
        restart_policy: if args.restart { PolicyName::OnFailure } else { PolicyName::Never },
        max_restarts: args.max_restarts,
        restart_delay_ms: args.restart_delay_ms,
        agent_faults: args.agent_faults.clone(),
    };
    let plan = SupervisionPlan {
        policy: supervision.policy(),
        faults: args.agent_faults.clone(),
        chaos: actions.clone(),
        agent_stats: false,
    };
    if !quiet {
        for a in &actions {
            note(format_args!("coordfield chaos: {:?} agent {} at {:.1} s", a.kind, a.id, a.at_s));
        }
    }
    if let Some(at) = args.kill_planner_at {
        if !quiet {
            note(format_args!("coordfield chaos: the planner dies at {at:.1} s"));
        }
        sc.planner.kill_at_s = Some(at);
    }
    let faulty = episode::run_supervised(&sc, specs, &out, &ProcessOptions::default(), &plan)?;
    if faulty.chaos_fired.len() < actions.len() {
        return Err(bad(format!(
            "the {} s episode ended before {} of its {} faults could be injected; give it a longer --duration",
            Num(sc.duration_s),
            actions.len() - faulty.chaos_fired.len(),
            actions.len()
        )));
    }
    let doc = ChaosDoc {
        run: RunReport::new(&sc, Mode::Process, false, &faulty, &out),
        chaos: ChaosFacts::new(&faulty, &baseline),
    };
    let summary = out.join("summary.json");
    super::write_file(&summary, serde_json::to_string_pretty(&doc)?)?;
    args.output.print(&doc, |out| print_human(out, &doc)).inspect_err(|_| {
        let _ = std::fs::remove_file(&summary);
    })
}

/// `x` as JSON (`null` for an absent value), as the human report shows it.
fn shown<T: Serialize>(x: &T) -> String {
    serde_json::to_string(x).unwrap_or_default()
}

fn print_human(out: &mut Out<impl std::io::Write>, doc: &ChaosDoc) -> Result<()> {
    let r = &doc.run;
    let Some(c) = &doc.chaos else {
        return out.line(format_args!("CoordField chaos — {} UAVs, seed {}: no world result", r.uavs, r.seed));
    };
    out.line(format_args!(
        "CoordField chaos — {} UAVs, seed {}: {} killed, {} hung, {} restarted",
        r.uavs, r.seed, c.agents_killed, c.agents_hung, c.agents_restarted
    ))?;
    out.line(format_args!(
        "  completion rate {:.3} vs baseline {:.3} ({:.0}%)",
        r.metrics.completion_rate,
        c.baseline_completion_rate,
        100.0 * c.completion_vs_baseline
    ))?;
    out.line(format_args!(
        "  detection ≤ {} ticks (hangs: {}), {} tasks abandoned, {} recovered, recovery time {} s",
        shown(&c.detection_ticks_max),
        shown(&c.hang_detection_ticks_max),
        c.tasks_abandoned,
        c.tasks_recovered,
        shown(&c.recovery_time_s)
    ))?;
    out.line(format_args!(
        "  {} tasks completed after the first fault; orphans {}, shared-memory leftovers {}",
        c.tasks_completed_after_faults, r.orphan_processes, r.shm_leftovers
    ))?;
    out.line(format_args!("  supervision {}; rejected IPC {}", shown(&r.supervision), shown(&r.ipc)))?;
    out.line(format_args!("  results in {}", r.out_dir))
}
