//! Metrics of DESIGN.md §5, accounted tick by tick, defined once for every algorithm.

use serde::Serialize;

/// Running totals of an episode.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MetricsAccum {
    pub ticks: u64,
    pub tasks_released: u64,
    pub tasks_completed: u64,
    pub tasks_expired: u64,
    /// Σ_t Σ_j w_j(t)·covered_j(t).
    pub ce_num: f64,
    /// Σ_t Σ_j w_j(t).
    pub ce_den: f64,
    /// Release → first service (s) of every task that got served.
    pub response_times: Vec<f64>,
    /// Per UAV: seconds spent serving a compatible live task.
    pub service_s: Vec<f64>,
    /// Per UAV: seconds alive.
    pub alive_s: Vec<f64>,
    /// Per UAV: seconds alive while some live task it is able to serve existed.
    pub work_s: Vec<f64>,
    /// Per UAV: metres flown.
    pub distance_m: Vec<f64>,
    pub min_separation_m: f64,
    /// Commanded motions stopped at a building edge.
    pub building_incursions: u64,
    /// Commands rejected as non-finite or absurd.
    pub quarantined_commands: u64,
    /// Commands clamped to the UAV's speed limit.
    pub clamped_commands: u64,
    /// Ticks at which a live agent sent no command.
    pub missing_commands: u64,
    pub uavs_lost: u64,
    /// Non-finite values met in the simulation state (and replaced).
    pub nonfinite_values: u64,
    /// Batteries swapped on a pad.
    pub battery_swaps: u64,
    /// UAVs whose battery ran flat (must be 0 for a sane allocator).
    pub uavs_ran_flat: u64,
    /// The least UAV time the released tasks ask for (s): the utilization ceiling's numerator.
    pub demand_s: f64,
}

impl MetricsAccum {
    /// Totals for `n` UAVs.
    pub fn new(n: usize) -> Self {
        Self {
            service_s: vec![0.0; n],
            alive_s: vec![0.0; n],
            work_s: vec![0.0; n],
            distance_m: vec![0.0; n],
            min_separation_m: f64::INFINITY,
            ..Default::default()
        }
    }
}

/// The summary of one episode: the `run --json` metric keys of CONTRACT.md.
#[derive(Clone, Debug, PartialEq, Serialize, serde::Deserialize)]
pub struct Summary {
    pub ticks: u64,
    pub duration_s: f64,
    pub tasks_released: u64,
    pub tasks_completed: u64,
    pub completion_rate: f64,
    pub coverage_efficiency: f64,
    pub load_balance_cv: f64,
    pub jain_index: f64,
    pub utilization: f64,
    pub response_time_mean_s: f64,
    pub response_time_p95_s: f64,
    pub tasks_never_served: u64,
    /// Metres flown per completed task; `null` when no task completed (a distance per
    /// nothing is not a number).
    pub distance_per_completed_task_m: Option<f64>,
    pub min_separation_m: f64,
    pub building_incursions: u64,
    pub tasks_expired: u64,
    pub tasks_live_at_end: u64,
    pub quarantined_commands: u64,
    pub clamped_commands: u64,
    pub missing_commands: u64,
    pub uavs_lost: u64,
    pub nonfinite_values: u64,
    /// Batteries swapped on a pad.
    #[serde(default)]
    pub battery_swaps: u64,
    /// UAVs whose battery ran flat.
    #[serde(default)]
    pub uavs_ran_flat: u64,
    /// The utilization ceiling: mean over UAVs of the share of their alive time in which some
    /// live task they are able to serve existed. UUR cannot exceed it, whatever the allocator.
    pub utilization_ceiling: f64,
    /// The least UAV time the released tasks asked for over the fleet's alive time, at most 1
    /// (DESIGN.md §5's "total service demand / fleet time"). UUR far above it means UAVs
    /// served redundantly; far below it, work was left undone.
    pub demand_share: f64,
    /// Tasks not completed (expired or live at the end), per type: patrol, inspection, tracking.
    pub unfinished_patrol: u64,
    pub unfinished_inspection: u64,
    pub unfinished_tracking: u64,
    /// Mean time (s) from a task's true completion to its removal from the broadcast: a
    /// completion report reaching the ground station, or (no report came) its deadline, or
    /// the episode's end for one still broadcast then. 0 when nothing completed.
    #[serde(default)]
    pub report_delay_s: f64,
    /// Tasks removed from the broadcast on a completion report while they were not complete
    /// (counted as not completed).
    #[serde(default)]
    pub reported_unfinished: u64,
    /// Completed tasks whose report never reached the ground station (they left the
    /// broadcast at their deadline, or were still broadcast at the end).
    #[serde(default)]
    pub reports_never_arrived: u64,
}

/// What the completion reports came to, from every task's (status, end time, removal time,
/// removed by a report).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ReportBook {
    pub report_delay_s: f64,
    pub reported_unfinished: u64,
    pub reports_never_arrived: u64,
}

impl ReportBook {
    /// The book of `tasks` (status, end time, removal time, removed by a report) at time
    /// `now` (the episode's end so far). A completed task removed at its deadline, or not
    /// removed by `now`, had no report; its delay runs to that time.
    pub fn of(tasks: impl IntoIterator<Item = (crate::task::Status, f64, Option<f64>, bool)>, now: f64) -> Self {
        use crate::task::Status;
        let mut delays = Vec::new();
        let mut book = Self::default();
        for (status, end_t, removed, reported) in tasks {
            match status {
                Status::Completed => {
                    let until = removed.unwrap_or(now);
                    delays.push((until - end_t).max(0.0));
                    if !reported {
                        book.reports_never_arrived += 1;
                    }
                }
                Status::Withdrawn => book.reported_unfinished += 1,
                Status::Live | Status::Expired => {}
            }
        }
        book.report_delay_s = mean(&delays);
        book
    }
}

/// Mean of `xs` (0 when empty).
pub fn mean(xs: &[f64]) -> f64 {
    if xs.is_empty() { 0.0 } else { xs.iter().sum::<f64>() / xs.len() as f64 }
}

/// The `q` quantile (nearest rank) of `xs` (0 when empty).
pub fn quantile(xs: &[f64], q: f64) -> f64 {
    if xs.is_empty() {
        return 0.0;
    }
    let mut v: Vec<f64> = xs.to_vec();
    v.sort_by(f64::total_cmp);
    let rank = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len());
    v[rank - 1]
}

/// Coefficient of variation σ/μ (population σ); 0 when the mean is 0.
pub fn cv(xs: &[f64]) -> f64 {
    let m = mean(xs);
    if xs.is_empty() || m <= 0.0 {
        return 0.0;
    }
    let var = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / xs.len() as f64;
    var.sqrt() / m
}

/// Jain's fairness index `(Σx)² / (n Σx²)`; 1 when all are zero.
pub fn jain(xs: &[f64]) -> f64 {
    let s: f64 = xs.iter().sum();
    let s2: f64 = xs.iter().map(|x| x * x).sum();
    if xs.is_empty() || s2 <= 0.0 { 1.0 } else { s * s / (xs.len() as f64 * s2) }
}

impl MetricsAccum {
    /// Close the books: `never_served` tasks got no service at all; they are counted at the
    /// episode's end time for the response statistics (`end_waits` holds their waits).
    /// `unfinished` counts the tasks not completed per type (patrol, inspection, tracking).
    pub fn summary(
        &self,
        duration_s: f64,
        never_served_waits: &[f64],
        live_at_end: u64,
        unfinished: [u64; 3],
        reports: ReportBook,
    ) -> Summary {
        let released = self.tasks_released;
        let mut responses = self.response_times.clone();
        responses.extend_from_slice(never_served_waits);
        let utilization = {
            let shares: Vec<f64> =
                self.service_s.iter().zip(&self.alive_s).filter(|(_, a)| **a > 0.0).map(|(s, a)| s / a).collect();
            mean(&shares)
        };
        let total_distance: f64 = self.distance_m.iter().sum();
        Summary {
            ticks: self.ticks,
            duration_s,
            tasks_released: released,
            tasks_completed: self.tasks_completed,
            completion_rate: if released == 0 { 0.0 } else { self.tasks_completed as f64 / released as f64 },
            coverage_efficiency: if self.ce_den > 0.0 { self.ce_num / self.ce_den } else { 0.0 },
            load_balance_cv: cv(&self.service_s),
            jain_index: jain(&self.service_s),
            utilization,
            response_time_mean_s: mean(&responses),
            response_time_p95_s: quantile(&responses, 0.95),
            tasks_never_served: never_served_waits.len() as u64,
            distance_per_completed_task_m: (self.tasks_completed > 0)
                .then(|| total_distance / self.tasks_completed as f64),
            min_separation_m: if self.min_separation_m.is_finite() { self.min_separation_m } else { 0.0 },
            building_incursions: self.building_incursions,
            tasks_expired: self.tasks_expired,
            tasks_live_at_end: live_at_end,
            quarantined_commands: self.quarantined_commands,
            clamped_commands: self.clamped_commands,
            missing_commands: self.missing_commands,
            uavs_lost: self.uavs_lost,
            nonfinite_values: self.nonfinite_values,
            battery_swaps: self.battery_swaps,
            uavs_ran_flat: self.uavs_ran_flat,
            utilization_ceiling: {
                let shares: Vec<f64> =
                    self.work_s.iter().zip(&self.alive_s).filter(|(_, a)| **a > 0.0).map(|(w, a)| w / a).collect();
                mean(&shares)
            },
            demand_share: {
                let fleet_s: f64 = self.alive_s.iter().sum();
                if fleet_s > 0.0 { (self.demand_s / fleet_s).min(1.0) } else { 0.0 }
            },
            unfinished_patrol: unfinished[0],
            unfinished_inspection: unfinished[1],
            unfinished_tracking: unfinished[2],
            report_delay_s: reports.report_delay_s,
            reported_unfinished: reports.reported_unfinished,
            reports_never_arrived: reports.reports_never_arrived,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jain_index_is_one_for_equal_loads_and_one_over_n_for_a_single_worker() {
        assert!((jain(&[3.0, 3.0, 3.0]) - 1.0).abs() < 1e-12);
        assert!((jain(&[5.0, 0.0, 0.0, 0.0]) - 0.25).abs() < 1e-12);
    }

    #[test]
    fn cv_is_zero_for_equal_loads_and_grows_with_spread() {
        assert_eq!(cv(&[2.0, 2.0]), 0.0);
        assert!(cv(&[1.0, 3.0]) > cv(&[1.5, 2.5]));
    }

    #[test]
    fn quantile_uses_the_nearest_rank() {
        let xs: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(quantile(&xs, 0.95), 95.0);
        assert_eq!(quantile(&xs, 0.5), 50.0);
        assert_eq!(quantile(&[], 0.5), 0.0);
    }
}
