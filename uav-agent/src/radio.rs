//! The radio as one UAV experiences it (DESIGN.md §2): which neighbour states it hears, and
//! which of a centralized ground station's assignments reach it.
//!
//! Neighbour states: at tick k an agent hears the states its neighbours wrote at tick
//! `k − 1 − latency_ticks` ([`heard_tick`]); which neighbours, the world's radio stage
//! decides from their true positions (range, seeded loss) and names in the agent's slice
//! (`world::radio`), so an agent never judges range from what others say of themselves.
//! Assignments: the plan made from tick
//! `j` reaches the UAV at tick `j + 1 + assignment_latency_ticks`, but only if the UAV is
//! within `station_range_m` of the station at that tick and the message is not lost; a UAV
//! that hears nothing keeps its last assignment, as a real one would, and so it does when the
//! planner is dead.
//!
//! **Architecture invariant:** pure, and seeded: the same ticks give the same receptions in
//! the agent process and in `--mode inproc`.

use std::collections::VecDeque;

use citymap::rng::hash_unit;
use citymap::scenario::{Fade, RadioParams};
use ipc_types::{NONE_ID, sector};

/// The sender id the ground station uses in the packet-loss hash (no UAV has it).
pub const STATION_SENDER: u64 = u64::MAX;

/// The ticks whose neighbour states an agent hears at tick `tick`, or `None` before any.
pub fn heard_tick(tick: u64, radio: &RadioParams) -> Option<u64> {
    tick.checked_sub(1 + u64::from(radio.latency_ticks))
}

/// One UAV's assignment: a task and, for a patrol area, the sector of it to sweep first.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Assigned {
    /// The task's id ([`NONE_ID`]: none).
    pub task: u32,
    /// Its [`sector`] ([`sector::NONE`]: the whole task).
    pub sector: u8,
}

impl Assigned {
    /// No assignment.
    pub const NONE: Self = Self { task: NONE_ID, sector: sector::NONE };

    /// The whole of task `task`.
    pub const fn whole(task: u32) -> Self {
        Self { task, sector: sector::NONE }
    }
}

/// One UAV's receiver of the ground station's assignments.
#[derive(Clone, Debug, PartialEq)]
pub struct Downlink {
    /// Plans offered but not yet due: (plan tick, this UAV's assignment), oldest first.
    pending: VecDeque<(u64, Assigned)>,
    /// The assignment in force.
    current: Assigned,
    /// This UAV's fade chain (bursty loss), the same the world steps for it.
    fade: Fade,
}

impl Default for Downlink {
    fn default() -> Self {
        Self { pending: VecDeque::new(), current: Assigned::NONE, fade: Fade::default() }
    }
}

impl Downlink {
    /// The plan made from tick `plan_tick` gives this UAV `task` (plans come in tick order;
    /// one older than the newest offered is ignored).
    pub fn offer(&mut self, plan_tick: u64, task: Assigned) {
        if self.pending.back().is_none_or(|(t, _)| plan_tick > *t) {
            self.pending.push_back((plan_tick, task));
        }
    }

    /// The assignment in force at `tick` for UAV `id` at `pos`: the newest plan that is due
    /// (`plan tick + 1 + assignment_latency_ticks ≤ tick`), if the station reaches the UAV and
    /// the message is not lost this tick; else the last one received.
    pub fn receive(&mut self, tick: u64, id: u32, pos: [f64; 2], radio: &RadioParams, seed: u64) -> Assigned {
        let lag = 1 + u64::from(radio.assignment_latency_ticks);
        let mut due = None;
        while let Some(&(t, task)) = self.pending.front() {
            if t + lag > tick {
                break;
            }
            due = Some(task);
            // Keep the newest due plan queued until it is received or superseded.
            if self.pending.len() > 1 && self.pending[1].0 + lag <= tick {
                self.pending.pop_front();
            } else {
                break;
            }
        }
        let Some(task) = due else { return self.current };
        let loss = radio.loss(self.fade.at(radio, seed, u64::from(id), tick));
        let heard = radio.station_reaches(pos)
            && (loss <= 0.0 || hash_unit(&[seed, tick, STATION_SENDER, u64::from(id)]) >= loss);
        if heard {
            self.current = task;
            self.pending.pop_front();
        }
        self.current
    }

    /// The assignment in force.
    pub fn current(&self) -> Assigned {
        self.current
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn radio(latency: u32, range: f64, loss: f64) -> RadioParams {
        RadioParams {
            assignment_latency_ticks: latency,
            station_range_m: range,
            packet_loss: loss,
            ..RadioParams::default()
        }
    }

    #[test]
    fn with_no_latency_the_plan_of_the_previous_tick_is_in_force() {
        let mut sut = Downlink::default();
        let r = radio(0, 1000.0, 0.0);
        for k in 0..5 {
            sut.offer(k, Assigned { task: 10 + k as u32, sector: k as u8 });
            let want = if k == 0 { Assigned::NONE } else { Assigned { task: 10 + k as u32 - 1, sector: k as u8 - 1 } };
            assert_eq!(sut.receive(k, 0, [500.0, 500.0], &r, 1), want);
        }
    }

    #[test]
    fn a_latency_of_five_ticks_delays_every_assignment_by_five_ticks() {
        let mut sut = Downlink::default();
        let r = radio(5, 1000.0, 0.0);
        for k in 0..20u64 {
            sut.offer(k, Assigned::whole(100 + k as u32));
            let got = sut.receive(k, 0, [500.0, 500.0], &r, 1).task;
            let want = k.checked_sub(6).map_or(NONE_ID, |j| 100 + j as u32);
            assert_eq!(got, want, "tick {k}");
        }
    }

    #[test]
    fn out_of_the_stations_range_a_uav_keeps_its_last_assignment() {
        let mut sut = Downlink::default();
        let r = radio(0, 600.0, 0.0);
        sut.offer(0, Assigned::whole(7));
        assert_eq!(sut.receive(1, 0, [100.0, 100.0], &r, 1).task, 7);
        sut.offer(1, Assigned::whole(8));
        sut.offer(2, Assigned::whole(9));
        assert_eq!(sut.receive(3, 0, [1000.0, 1000.0], &r, 1).task, 7, "707 m from the station: unheard");
        assert_eq!(sut.receive(4, 0, [500.0, 500.0], &r, 1).task, 9, "back in range: the newest due plan");
    }

    #[test]
    fn under_packet_loss_about_that_share_of_assignments_is_missed_and_the_draw_is_seeded() {
        let r = radio(0, 1000.0, 0.3);
        let run = |seed: u64| {
            let mut sut = Downlink::default();
            let mut missed = 0;
            for k in 1..=2000u64 {
                sut.offer(k - 1, Assigned::whole(k as u32));
                if sut.receive(k, 3, [500.0, 500.0], &r, seed).task != k as u32 {
                    missed += 1;
                }
            }
            missed
        };
        let missed = run(7);
        assert_eq!(missed, run(7));
        assert!((450..=750).contains(&missed), "{missed} of 2000 missed at 30 % loss");
    }

    #[test]
    fn the_states_heard_are_those_of_one_tick_plus_the_latency_ago() {
        assert_eq!(heard_tick(10, &RadioParams { latency_ticks: 0, ..RadioParams::default() }), Some(9));
        assert_eq!(heard_tick(10, &RadioParams { latency_ticks: 5, ..RadioParams::default() }), Some(4));
        assert_eq!(heard_tick(3, &RadioParams { latency_ticks: 5, ..RadioParams::default() }), None);
    }
}
