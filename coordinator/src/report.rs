//! The report of one episode, defined once. [`RunReport`] is the `run --json` document (and
//! the run's `summary.json`); its [`Metrics`] are what `bench` summarises over rounds; and
//! [`METRICS`] describes every metric once — JSON key, labels, which way is better, whether
//! it measures the machine rather than the allocation — for every table, CSV, page and chart
//! that lists metrics. Metric keys are defined in DESIGN.md §5.

use std::path::Path;

use citymap::scenario::Scenario;
use serde::Serialize;

use crate::args::Mode;
use crate::episode::Outcome;
use crate::supervisor::SupervisionReport;

/// Which way a metric is better.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Better {
    Higher,
    Lower,
}

/// What a metric measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// A share in [0, 1] (drawn in the bench chart).
    Share,
    /// Any other measure of the allocation.
    Quantity,
    /// A measure of the machine (compute or wall time): it differs between two runs of the
    /// same seeds, and determinism checks leave it out.
    Timing,
}

/// One metric of an episode, described once.
#[derive(Debug, Clone, Copy)]
pub struct Metric {
    /// The key in `run --json`, `bench --json`, the CSVs.
    pub key: &'static str,
    /// Its row label on the results page.
    pub label: &'static str,
    /// Its heading on the scaling page and its group in the bench chart; `None`: not on
    /// the scaling page.
    pub short: Option<&'static str>,
    pub better: Better,
    pub kind: Kind,
    /// Decimals in the terminal table.
    pub decimals: usize,
    /// A row of the results page (the terminal table, the JSON and the CSVs have them all).
    pub results_page: bool,
    value: fn(&Metrics) -> f64,
}

impl Metric {
    /// Its value in `m`.
    pub fn value(&self, m: &Metrics) -> f64 {
        (self.value)(m)
    }

    /// Does it measure the machine rather than the allocation?
    pub fn is_timing(&self) -> bool {
        self.kind == Kind::Timing
    }

    /// The description of `key`.
    pub fn by_key(key: &str) -> Option<&'static Metric> {
        METRICS.iter().find(|m| m.key == key)
    }
}

/// A metric's value as a number for statistics (counts included).
trait ToF64 {
    fn to_f64(self) -> f64;
}

impl ToF64 for f64 {
    fn to_f64(self) -> f64 {
        self
    }
}

impl ToF64 for u64 {
    fn to_f64(self) -> f64 {
        self as f64
    }
}

/// Declares [`Metrics`] (one field per metric) and [`METRICS`] (one description per
/// metric, in the same order) from one list, so that the two cannot drift apart.
macro_rules! metrics {
    ($( $(#[doc = $doc:literal])* $key:ident: $ty:ty { $($field:ident: $val:expr),* $(,)? } )*) => {
        /// The numeric metrics of one episode, in report order.
        #[derive(Debug, Clone, Copy, PartialEq, Serialize)]
        pub struct Metrics {
            $( $(#[doc = $doc])* pub $key: $ty, )*
        }

        /// Every metric of [`Metrics`], in the same order.
        pub const METRICS: &[Metric] = &[
            $( Metric { key: stringify!($key), value: |m: &Metrics| m.$key.to_f64(), $($field: $val),* }, )*
        ];
    };
}

metrics! {
    /// Completed over released tasks (CR).
    completion_rate: f64 {
        label: "completion rate (CR)", short: Some("CR (completion)"),
        better: Better::Higher, kind: Kind::Share, decimals: 3, results_page: true,
    }
    /// Served share of the task area over time (CE).
    coverage_efficiency: f64 {
        label: "coverage efficiency (CE)", short: Some("CE (coverage)"),
        better: Better::Higher, kind: Kind::Share, decimals: 3, results_page: true,
    }
    /// Coefficient of variation of the UAVs' service time (TLB).
    load_balance_cv: f64 {
        label: "load balance CV (TLB, lower is better)", short: None,
        better: Better::Lower, kind: Kind::Quantity, decimals: 3, results_page: true,
    }
    /// Jain's fairness index of the UAVs' service time.
    jain_index: f64 {
        label: "Jain index", short: Some("Jain (load balance)"),
        better: Better::Higher, kind: Kind::Share, decimals: 3, results_page: true,
    }
    /// Share of UAV time spent making progress on a compatible task (UUR).
    utilization: f64 {
        label: "utilization (UUR)", short: Some("UUR (utilization)"),
        better: Better::Higher, kind: Kind::Share, decimals: 3, results_page: true,
    }
    /// The utilization ceiling: share of UAV time in which a task it could serve was live.
    utilization_ceiling: f64 {
        label: "utilization ceiling (work available)", short: None,
        better: Better::Higher, kind: Kind::Share, decimals: 3, results_page: true,
    }
    /// The least UAV time the tasks asked for over the fleet's time.
    demand_share: f64 {
        label: "service demand / fleet time", short: None,
        better: Better::Higher, kind: Kind::Share, decimals: 3, results_page: true,
    }
    /// Mean time from release to first service (s).
    response_time_mean_s: f64 {
        label: "response time mean (s)", short: Some("response (s)"),
        better: Better::Lower, kind: Kind::Quantity, decimals: 1, results_page: true,
    }
    /// 95th percentile of the response time (s).
    response_time_p95_s: f64 {
        label: "response time p95 (s)", short: None,
        better: Better::Lower, kind: Kind::Quantity, decimals: 1, results_page: true,
    }
    /// Tasks that no UAV ever served.
    tasks_never_served: u64 {
        label: "tasks never served", short: None,
        better: Better::Lower, kind: Kind::Quantity, decimals: 2, results_page: true,
    }
    /// Patrol areas not completed (expired or live at the end).
    unfinished_patrol: u64 {
        label: "unfinished patrol areas", short: None,
        better: Better::Lower, kind: Kind::Quantity, decimals: 2, results_page: true,
    }
    /// Inspections not completed.
    unfinished_inspection: u64 {
        label: "unfinished inspections", short: None,
        better: Better::Lower, kind: Kind::Quantity, decimals: 2, results_page: true,
    }
    /// Tracking tasks not completed.
    unfinished_tracking: u64 {
        label: "unfinished tracking tasks", short: None,
        better: Better::Lower, kind: Kind::Quantity, decimals: 2, results_page: true,
    }
    /// Distance flown per completed task (m; null when none completed, left out of the
    /// bench statistics).
    distance_per_completed_task_m: f64 {
        label: "distance per completed task (m)", short: None,
        better: Better::Lower, kind: Kind::Quantity, decimals: 0, results_page: true,
    }
    /// Closest approach of two UAVs (m).
    min_separation_m: f64 {
        label: "min separation (m)", short: None,
        better: Better::Higher, kind: Kind::Quantity, decimals: 2, results_page: true,
    }
    /// Ticks a UAV spent inside a building.
    building_incursions: u64 {
        label: "building incursions", short: None,
        better: Better::Lower, kind: Kind::Quantity, decimals: 2, results_page: true,
    }
    /// Batteries swapped on a charging pad.
    battery_swaps: u64 {
        label: "battery swaps", short: None,
        better: Better::Lower, kind: Kind::Quantity, decimals: 1, results_page: true,
    }
    /// UAVs whose battery ran flat (0 for a sane allocator).
    uavs_ran_flat: u64 {
        label: "UAVs run flat", short: None,
        better: Better::Lower, kind: Kind::Quantity, decimals: 2, results_page: true,
    }
    /// Mean time from a task's true completion to its removal from the broadcast (s): the
    /// completion report's way to the ground station.
    report_delay_s: f64 {
        label: "report delay (s)", short: None,
        better: Better::Lower, kind: Kind::Quantity, decimals: 2, results_page: true,
    }
    /// Tasks removed from the broadcast on a report while not complete (not completed).
    reported_unfinished: u64 {
        label: "reported while unfinished", short: None,
        better: Better::Lower, kind: Kind::Quantity, decimals: 2, results_page: true,
    }
    /// Completed tasks whose report never reached the ground station.
    reports_never_arrived: u64 {
        label: "completions never reported", short: None,
        better: Better::Lower, kind: Kind::Quantity, decimals: 2, results_page: true,
    }
    /// Wall time of the episode (s).
    wall_time_s: f64 {
        label: "episode wall time (s)", short: Some("episode wall (s)"),
        better: Better::Lower, kind: Kind::Timing, decimals: 2, results_page: false,
    }
    /// Mean compute time of a centralized re-plan (ms; 0 without a planner).
    plan_ms_mean: f64 {
        label: "re-plan compute (ms, centralized)", short: Some("re-plan (ms)"),
        better: Better::Lower, kind: Kind::Timing, decimals: 3, results_page: true,
    }
    /// Mean time of one agent's decision (µs).
    decision_us_mean: f64 {
        label: "decision (µs per agent and tick)", short: Some("decision (µs/agent/tick)"),
        better: Better::Lower, kind: Kind::Timing, decimals: 1, results_page: false,
    }
}

impl Metrics {
    /// The metrics of one episode.
    pub fn of(o: &Outcome) -> Self {
        let s = &o.summary;
        Self {
            completion_rate: s.completion_rate,
            coverage_efficiency: s.coverage_efficiency,
            load_balance_cv: s.load_balance_cv,
            jain_index: s.jain_index,
            utilization: s.utilization,
            response_time_mean_s: s.response_time_mean_s,
            response_time_p95_s: s.response_time_p95_s,
            tasks_never_served: s.tasks_never_served,
            distance_per_completed_task_m: s.distance_per_completed_task_m.unwrap_or(f64::NAN),
            utilization_ceiling: s.utilization_ceiling,
            demand_share: s.demand_share,
            unfinished_patrol: s.unfinished_patrol,
            unfinished_inspection: s.unfinished_inspection,
            unfinished_tracking: s.unfinished_tracking,
            min_separation_m: s.min_separation_m,
            building_incursions: s.building_incursions,
            battery_swaps: s.battery_swaps,
            uavs_ran_flat: s.uavs_ran_flat,
            report_delay_s: s.report_delay_s,
            reported_unfinished: s.reported_unfinished,
            reports_never_arrived: s.reports_never_arrived,
            wall_time_s: o.wall_time_s,
            plan_ms_mean: world::metrics::mean(&o.plan_ms),
            decision_us_mean: o.decision_us_mean,
        }
    }

    /// The values of [`METRICS`], in order.
    pub fn values(&self) -> Vec<f64> {
        METRICS.iter().map(|m| m.value(self)).collect()
    }
}

/// The `run --json` document: the keys of CONTRACT.md first, the extras after.
#[derive(Debug, Clone, Serialize)]
pub struct RunReport {
    pub algorithm: &'static str,
    pub mode: &'static str,
    pub uavs: usize,
    pub seed: u64,
    pub duration_s: f64,
    pub ticks: u64,
    pub tasks_released: u64,
    pub tasks_completed: u64,
    #[serde(flatten)]
    pub metrics: Metrics,
    pub out_dir: String,
    pub scenario: String,
    pub realtime: bool,
    pub tasks_expired: u64,
    pub tasks_live_at_end: u64,
    pub quarantined_commands: u64,
    pub missing_commands: u64,
    pub uavs_lost: u64,
    pub tick_wall_us_p50: f64,
    pub tick_wall_us_p99: f64,
    pub tick_wall_us_mean: f64,
    pub decision_us_p50: f64,
    pub decision_us_p99: f64,
    pub shm_leftovers: usize,
    /// Process mode: the namespace of the run's services and files.
    pub run_id: Option<String>,
    /// Centralized baselines: re-plans, and their compute time (ms).
    pub replans: usize,
    pub plan_ms_p50: f64,
    pub plan_ms_p99: f64,
    /// Supervision and IPC health (process mode).
    pub supervision: SupervisionReport,
    pub ipc: Option<world::wire::IpcCounters>,
    pub agents_detected_dead: Option<u64>,
    pub agents_rejoined: Option<u64>,
    pub orphan_processes: usize,
    /// `--mavlink` runs: the links' counters and what the world did with the poses.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mavlink: Option<serde_json::Value>,
    /// `--params`: the parameter file the run used.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub params: Option<String>,
}

impl RunReport {
    /// The report of episode `o` of `sc`, run in `mode` (`realtime`: on the wall clock),
    /// with its files in `out`.
    pub fn new(sc: &Scenario, mode: Mode, realtime: bool, o: &Outcome, out: &Path) -> Self {
        let s = &o.summary;
        Self {
            algorithm: sc.algorithm.name(),
            mode: mode.name(),
            uavs: sc.n_uavs(),
            seed: sc.seed,
            duration_s: sc.duration_s,
            ticks: s.ticks,
            tasks_released: s.tasks_released,
            tasks_completed: s.tasks_completed,
            metrics: Metrics::of(o),
            out_dir: out.display().to_string(),
            scenario: sc.name.clone(),
            realtime,
            tasks_expired: s.tasks_expired,
            tasks_live_at_end: s.tasks_live_at_end,
            quarantined_commands: s.quarantined_commands,
            missing_commands: s.missing_commands,
            uavs_lost: s.uavs_lost,
            tick_wall_us_p50: o.tick_wall_us_p50,
            tick_wall_us_p99: o.tick_wall_us_p99,
            tick_wall_us_mean: o.tick_wall_us_mean,
            decision_us_p50: o.decision_us_p50,
            decision_us_p99: o.decision_us_p99,
            shm_leftovers: o.shm_leftovers,
            run_id: o.run_id.clone(),
            replans: o.plan_ms.len(),
            plan_ms_p50: world::metrics::quantile(&o.plan_ms, 0.5),
            plan_ms_p99: world::metrics::quantile(&o.plan_ms, 0.99),
            supervision: o.supervision,
            ipc: o.world.as_ref().map(|w| w.ipc),
            agents_detected_dead: o.world.as_ref().map(|w| w.agents_detected_dead),
            agents_rejoined: o.world.as_ref().map(|w| w.agents_rejoined),
            orphan_processes: o.orphan_processes,
            mavlink: None,
            params: None,
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may panic on purpose
mod tests {
    use super::*;

    fn episode() -> (Scenario, Outcome) {
        let sc =
            crate::args::ScenarioArgs { uavs: Some(4), duration: Some(20.0), ..Default::default() }.load().unwrap();
        let o = crate::episode::run_inproc(&sc, Vec::new(), None).unwrap();
        (sc, o)
    }

    #[test]
    fn the_metric_descriptions_and_the_metrics_struct_have_the_same_keys_in_the_same_order() {
        let (_, o) = episode();
        let sut = Metrics::of(&o);
        let doc = serde_json::to_value(sut).unwrap();
        let keys: Vec<&str> = doc.as_object().unwrap().keys().map(String::as_str).collect();
        let mut described: Vec<&str> = METRICS.iter().map(|m| m.key).collect();
        described.sort_unstable(); // serde_json's map is sorted
        assert_eq!(keys, described);
        for (m, v) in METRICS.iter().zip(sut.values()) {
            let json = doc[m.key].as_f64().unwrap_or(f64::NAN);
            assert!(json == v || (json.is_nan() && v.is_nan()), "{}: {json} vs {v}", m.key);
        }
    }

    #[test]
    fn the_run_report_has_every_metric_at_the_top_level_with_the_facts_of_the_episode() {
        let (sc, o) = episode();
        let sut = RunReport::new(&sc, Mode::Inproc, false, &o, Path::new("/tmp/x"));
        let doc = serde_json::to_value(&sut).unwrap();
        for (m, v) in METRICS.iter().zip(Metrics::of(&o).values()) {
            let json = doc[m.key].as_f64().unwrap_or(f64::NAN);
            assert!(json == v || (json.is_nan() && v.is_nan()), "{}: {json} vs {v}", m.key);
        }
        assert_eq!(doc["algorithm"], "coordfield");
        assert_eq!(
            (doc["mode"].as_str(), doc["uavs"].as_u64(), doc["ticks"].as_u64()),
            (Some("inproc"), Some(4), Some(200))
        );
        assert_eq!(doc["tasks_never_served"].as_u64(), Some(o.summary.tasks_never_served), "counts stay integers");
        assert_eq!(doc["out_dir"], "/tmp/x");
        assert!(doc.get("mavlink").is_none(), "no mavlink object without --mavlink");
        assert!(doc["ipc"].is_null() && doc["run_id"].is_null(), "inproc has no IPC");
    }

    #[test]
    fn the_timing_metrics_are_the_wall_plan_and_decision_times() {
        let timing: Vec<&str> = METRICS.iter().filter(|m| m.is_timing()).map(|m| m.key).collect();
        assert_eq!(timing, ["wall_time_s", "plan_ms_mean", "decision_us_mean"]);
        assert_eq!(Metric::by_key("jain_index").map(|m| m.better), Some(Better::Higher));
        assert!(Metric::by_key("nope").is_none());
    }
}
