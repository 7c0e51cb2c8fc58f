//! `coordfield chaos`: fault injection. One process-mode episode in which the supervisor
//! SIGKILLs K agents and SIGSTOPs H agents at given (or seeded random) sim times, optionally
//! restarting them; the same seed without faults as the baseline; the report of how the swarm
//! degraded and recovered (README, "Fault injection", defines every key).

use std::path::PathBuf;

use anyhow::{Context, Result};
use citymap::rng::Rng;
use serde_json::json;

use crate::cli::{BadInput, Mode, RunArgs, load_scenario, print_line, resolve_instructions, run_json, timestamp};
use crate::episode::{self, ChaosAction, ChaosKind, Outcome, ProcessOptions, SupervisionPlan};
use crate::supervisor::{PolicyName, SupervisionArgs};

/// Options of `coordfield chaos`.
#[derive(Debug, clap::Args)]
pub struct ChaosArgs {
    /// Scenario file (TOML); the built-in default when absent.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Number of UAVs (agent processes).
    #[arg(long, default_value_t = 20)]
    pub uavs: usize,
    /// Agents to SIGKILL.
    #[arg(long, default_value_t = 5)]
    pub kill: usize,
    /// Sim time (s) of every fault; seeded random times in [20%, 60%] of the episode if absent.
    #[arg(long)]
    pub at: Option<f64>,
    /// Agents to SIGSTOP (hangs).
    #[arg(long, default_value_t = 0)]
    pub hang: usize,
    /// Restart failed agents (policy on-failure, up to --max-restarts each).
    #[arg(long)]
    pub restart: bool,
    /// Most restarts per agent with --restart.
    #[arg(long, default_value_t = 3)]
    pub max_restarts: u32,
    /// Wait before a restart (ms).
    #[arg(long, default_value_t = 500)]
    pub restart_delay_ms: u64,
    /// Seed of the city, the traffic, the events and the choice of victims.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Episode length in seconds of simulated time.
    #[arg(long)]
    pub duration: Option<f64>,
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
    /// Print exactly one JSON document on stdout.
    #[arg(long)]
    pub json: bool,
}

/// The seeded plan: which agents get which fault when.
pub fn plan(n: usize, kill: usize, hang: usize, at: Option<f64>, duration_s: f64, seed: u64) -> Vec<ChaosAction> {
    let mut rng = Rng::stream(seed, 0xC4A0_5EED);
    let mut ids: Vec<u32> = (0..n as u32).collect();
    for i in 0..(kill + hang).min(n) {
        let j = i + rng.below(n - i);
        ids.swap(i, j);
    }
    ids.iter()
        .take(kill + hang)
        .enumerate()
        .map(|(k, &id)| ChaosAction {
            at_s: at.unwrap_or_else(|| rng.range(0.2 * duration_s, 0.6 * duration_s)),
            id,
            kind: if k < kill { ChaosKind::Kill } else { ChaosKind::Stop },
        })
        .collect()
}

/// Run `coordfield chaos`.
pub fn cmd_chaos(args: ChaosArgs) -> Result<()> {
    let bad = |m: String| anyhow::Error::new(BadInput(m));
    let mut sc = load_scenario(args.scenario.as_ref(), Some(args.uavs), args.seed, args.duration)?;
    let n = sc.n_uavs();
    if args.kill + args.hang > n {
        return Err(bad(format!("--kill {} plus --hang {} exceed the {n} agents", args.kill, args.hang)));
    }
    if let Some(at) = args.at
        && !(at.is_finite() && at >= 0.0 && at < sc.duration_s)
    {
        return Err(bad(format!("--at must be a sim time within the {} s episode, got {at}", sc.duration_s)));
    }
    if let Some((id, _)) = args.agent_faults.iter().find(|(id, _)| *id as usize >= n) {
        return Err(bad(format!("--agent-fault names agent {id}, but the run has {n}")));
    }
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from("out").join(format!("chaos-{}", timestamp())));
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create output folder {}", out.display()))?;
    let specs = resolve_instructions(&mut sc, &[], crate::parse_cmd::BackendName::Embedded)?;
    let actions = plan(n, args.kill, args.hang, args.at, sc.duration_s, sc.seed);
    if !args.json {
        eprintln!(
            "coordfield chaos: {n} UAVs, {} s, seed {}; baseline first ({})",
            sc.duration_s,
            sc.seed,
            args.baseline_mode.name()
        );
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
    if !args.json {
        for a in &actions {
            eprintln!("coordfield chaos: {:?} agent {} at {:.1} s", a.kind, a.id, a.at_s);
        }
    }
    let faulty = episode::run_supervised(&sc, specs, &out, &ProcessOptions::default(), &plan)?;
    let run_args = RunArgs {
        scenario: args.scenario.clone(),
        uavs: Some(n),
        seed: Some(sc.seed),
        duration: Some(sc.duration_s),
        algorithm: sc.algorithm.name().to_owned(),
        mode: Mode::Process,
        realtime: false,
        out: Some(out.clone()),
        instructions: Vec::new(),
        backend: crate::parse_cmd::BackendName::Embedded,
        json: args.json,
        mavlink: Default::default(),
        replay: false,
        no_figures: true,
        supervision,
    };
    let mut doc = run_json(&run_args, &sc, &faulty, &out);
    let report = chaos_report(&faulty, &baseline);
    if let (Some(d), Some(r)) = (doc.as_object_mut(), report.as_object()) {
        d.extend(r.clone());
    }
    let path = out.join("summary.json");
    std::fs::write(&path, serde_json::to_string_pretty(&doc)?)
        .with_context(|| format!("cannot write {}", path.display()))?;
    if args.json {
        print_line(&serde_json::to_string(&doc)?);
    } else {
        print_human(&doc);
    }
    Ok(())
}

/// The chaos keys of CONTRACT.md (and a few more) from the faulty run and its baseline.
pub fn chaos_report(o: &Outcome, baseline: &Outcome) -> serde_json::Value {
    let Some(w) = o.world.as_deref() else { return json!({}) };
    let fired = &o.chaos_fired;
    let killed: Vec<u32> = fired.iter().filter(|f| f.kind == ChaosKind::Kill).map(|f| f.id).collect();
    let stopped: Vec<u32> = fired.iter().filter(|f| f.kind == ChaosKind::Stop).map(|f| f.id).collect();
    // Detection: ticks from the last tick the agent answered to the tick at which the world
    // gave its UAV up (1 = at the first tick it failed to answer).
    let mut detection: Vec<Option<u64>> = Vec::new();
    let mut from_signal: Vec<u64> = Vec::new();
    for f in fired.iter().filter(|f| f.kind == ChaosKind::Kill) {
        let lost = w
            .uav_events
            .iter()
            .find(|e| e.id == f.id && (e.kind == "dead" || e.kind == "stale") && e.tick + 2 >= f.tick);
        detection.push(lost.map(|e| e.tick - e.last_answer_tick.map_or(e.tick, |a| a.min(e.tick))));
        if let Some(e) = lost {
            from_signal.push(e.tick.saturating_sub(f.tick));
        }
    }
    let undetected = detection.iter().filter(|d| d.is_none()).count();
    let detection_max = detection.iter().flatten().max().copied();
    let hang_detection: Option<u64> = fired
        .iter()
        .filter(|f| f.kind == ChaosKind::Stop)
        .filter_map(|f| {
            w.uav_events
                .iter()
                .find(|e| e.id == f.id && e.kind == "holding" && e.tick + 2 >= f.tick)
                .map(|e| e.tick - e.last_answer_tick.map_or(e.tick, |a| a.min(e.tick)))
        })
        .max();
    let abandoned = &w.abandoned;
    let recovered = abandoned.iter().filter(|a| a.completed).count();
    let recovery: Vec<f64> = abandoned.iter().filter_map(|a| a.recovered_t.map(|t| t - a.lost_t)).collect();
    let recovery_max = if abandoned.is_empty() { Some(0.0) } else { recovery.iter().copied().reduce(f64::max) };
    let first_fault_t = fired.iter().map(|f| f.t).reduce(f64::min);
    let completed_after = first_fault_t.map_or(0, |t0| w.completed_at_s.iter().filter(|t| **t > t0).count());
    let rejoined_service: f64 = w.uav_events.iter().filter(|e| e.kind == "rejoined").map(|e| e.service_s_after).sum();
    let cr = o.summary.completion_rate;
    let base_cr = baseline.summary.completion_rate;
    json!({
        "agents_killed": killed.len(),
        "agents_hung": stopped.len(),
        "agents_restarted": o.supervision.restarts,
        "detection_ticks_max": detection_max,
        "tasks_abandoned": abandoned.len(),
        "tasks_recovered": recovered,
        "recovery_time_s": recovery_max,
        "baseline_completion_rate": base_cr,
        "orphan_processes": o.supervision.orphan_processes,
        "shm_leftovers": o.shm_leftovers,
        "completion_vs_baseline": if base_cr > 0.0 { cr / base_cr } else { f64::NAN },
        "kills_undetected": undetected,
        "detection_ticks_from_signal_max": from_signal.iter().max(),
        "hang_detection_ticks_max": hang_detection,
        "tasks_recovered_covered": recovery.len(),
        "recovery_time_mean_s": world::metrics::mean(&recovery),
        "tasks_completed_after_faults": completed_after,
        "agents_rejoined": w.agents_rejoined,
        "rejoined_service_s": rejoined_service,
        "baseline_tasks_completed": baseline.summary.tasks_completed,
        "faults": fired,
        "killed": killed,
        "hung": stopped,
        "uav_events": w.uav_events,
    })
}

fn print_human(doc: &serde_json::Value) {
    let g = |k: &str| doc.get(k).cloned().unwrap_or(serde_json::Value::Null);
    let f = |k: &str| g(k).as_f64().unwrap_or(f64::NAN);
    print_line(&format!(
        "CoordField chaos — {} UAVs, seed {}: {} killed, {} hung, {} restarted",
        g("uavs"),
        g("seed"),
        g("agents_killed"),
        g("agents_hung"),
        g("agents_restarted")
    ));
    print_line(&format!(
        "  completion rate {:.3} vs baseline {:.3} ({:.0}%)",
        f("completion_rate"),
        f("baseline_completion_rate"),
        100.0 * f("completion_vs_baseline")
    ));
    print_line(&format!(
        "  detection ≤ {} ticks (hangs: {}), {} tasks abandoned, {} recovered, recovery time {} s",
        g("detection_ticks_max"),
        g("hang_detection_ticks_max"),
        g("tasks_abandoned"),
        g("tasks_recovered"),
        g("recovery_time_s")
    ));
    print_line(&format!(
        "  {} tasks completed after the first fault; orphans {}, shared-memory leftovers {}",
        g("tasks_completed_after_faults"),
        g("orphan_processes"),
        g("shm_leftovers")
    ));
    print_line(&format!("  supervision {}; rejected IPC {}", g("supervision"), g("ipc")));
    print_line(&format!("  results in {}", g("out_dir").as_str().unwrap_or("")));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_plan_is_seeded_and_picks_distinct_victims() {
        let sut = plan(20, 5, 2, None, 600.0, 7);
        assert_eq!(sut, plan(20, 5, 2, None, 600.0, 7));
        assert_ne!(sut, plan(20, 5, 2, None, 600.0, 8));
        let mut ids: Vec<u32> = sut.iter().map(|a| a.id).collect();
        ids.sort_unstable();
        ids.dedup();
        assert_eq!(ids.len(), 7);
        assert_eq!(sut.iter().filter(|a| a.kind == ChaosKind::Kill).count(), 5);
        assert!(sut.iter().all(|a| (120.0..=360.0).contains(&a.at_s)));
        assert!(plan(4, 1, 0, Some(50.0), 600.0, 1).iter().all(|a| a.at_s == 50.0));
    }
}
