//! Fault injection: the seeded plan of which agents get which fault when ([`plan`]), and
//! the report of how the swarm degraded and recovered ([`ChaosFacts`]) that
//! `coordfield chaos` ([`crate::commands::chaos`]) adds to the run's report (README, "Fault
//! injection", defines every key).

use citymap::rng::Rng;
use serde::Serialize;
use world::shell::UavEvent;

use crate::episode::{ChaosAction, ChaosFired, ChaosKind, Outcome};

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

/// The chaos keys of CONTRACT.md, and a few more, from the faulty run and its baseline
/// (`orphan_processes` and `shm_leftovers` are the run report's).
#[derive(Debug, Clone, Serialize)]
pub struct ChaosFacts {
    pub agents_killed: usize,
    pub agents_hung: usize,
    pub agents_restarted: u64,
    /// Ticks from the last tick a killed agent answered to the tick at which the world gave
    /// its UAV up (1 = at the first tick it failed to answer); the worst kill.
    pub detection_ticks_max: Option<u64>,
    pub tasks_abandoned: usize,
    pub tasks_recovered: usize,
    /// The longest time from losing a task's UAV to another UAV serving it.
    pub recovery_time_s: Option<f64>,
    pub baseline_completion_rate: f64,
    pub completion_vs_baseline: f64,
    pub kills_undetected: usize,
    pub detection_ticks_from_signal_max: Option<u64>,
    pub hang_detection_ticks_max: Option<u64>,
    pub tasks_recovered_covered: usize,
    pub recovery_time_mean_s: f64,
    pub tasks_completed_after_faults: usize,
    pub rejoined_service_s: f64,
    pub baseline_tasks_completed: u64,
    /// `--kill-planner-at`: the tick at which the world found the planner gone.
    pub planner_died_tick: Option<u64>,
    pub faults: Vec<ChaosFired>,
    pub killed: Vec<u32>,
    pub hung: Vec<u32>,
    pub uav_events: Vec<UavEvent>,
}

impl ChaosFacts {
    /// The facts of the faulty run `o` against its `baseline` (`None` without the world's
    /// result, which only a process-mode run has).
    pub fn new(o: &Outcome, baseline: &Outcome) -> Option<Self> {
        let w = o.world.as_deref()?;
        let fired = &o.chaos_fired;
        let of_kind = |k: ChaosKind| fired.iter().filter(|f| f.kind == k).map(|f| f.id).collect::<Vec<u32>>();
        let (killed, stopped) = (of_kind(ChaosKind::Kill), of_kind(ChaosKind::Stop));
        let (detection, from_signal) = kill_detection(fired, &w.uav_events);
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
        let recovery: Vec<f64> = abandoned.iter().filter_map(|a| a.recovered_t.map(|t| t - a.lost_t)).collect();
        let first_fault_t = fired.iter().map(|f| f.t).reduce(f64::min);
        let (cr, base_cr) = (o.summary.completion_rate, baseline.summary.completion_rate);
        Some(Self {
            agents_killed: killed.len(),
            agents_hung: stopped.len(),
            agents_restarted: o.supervision.restarts,
            detection_ticks_max: detection.iter().flatten().max().copied(),
            tasks_abandoned: abandoned.len(),
            tasks_recovered: abandoned.iter().filter(|a| a.completed).count(),
            recovery_time_s: if abandoned.is_empty() { Some(0.0) } else { recovery.iter().copied().reduce(f64::max) },
            baseline_completion_rate: base_cr,
            completion_vs_baseline: if base_cr > 0.0 { cr / base_cr } else { f64::NAN },
            kills_undetected: detection.iter().filter(|d| d.is_none()).count(),
            detection_ticks_from_signal_max: from_signal.iter().max().copied(),
            hang_detection_ticks_max: hang_detection,
            tasks_recovered_covered: recovery.len(),
            recovery_time_mean_s: world::metrics::mean(&recovery),
            tasks_completed_after_faults: first_fault_t
                .map_or(0, |t0| w.completed_at_s.iter().filter(|t| **t > t0).count()),
            rejoined_service_s: w.uav_events.iter().filter(|e| e.kind == "rejoined").map(|e| e.service_s_after).sum(),
            baseline_tasks_completed: baseline.summary.tasks_completed,
            planner_died_tick: w.planner_died_tick,
            faults: fired.clone(),
            killed,
            hung: stopped,
            uav_events: w.uav_events.clone(),
        })
    }
}

/// For every kill: the ticks from the agent's last answer to the world giving its UAV up
/// (`None`: never detected), and the ticks from the signal to that moment.
fn kill_detection(fired: &[ChaosFired], events: &[UavEvent]) -> (Vec<Option<u64>>, Vec<u64>) {
    let mut detection = Vec::new();
    let mut from_signal = Vec::new();
    for f in fired.iter().filter(|f| f.kind == ChaosKind::Kill) {
        let lost =
            events.iter().find(|e| e.id == f.id && (e.kind == "dead" || e.kind == "stale") && e.tick + 2 >= f.tick);
        detection.push(lost.map(|e| e.tick - e.last_answer_tick.map_or(e.tick, |a| a.min(e.tick))));
        if let Some(e) = lost {
            from_signal.push(e.tick.saturating_sub(f.tick));
        }
    }
    (detection, from_signal)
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
