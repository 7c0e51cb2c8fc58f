//! What the centralized baselines' ground station knows: its telemetry, and nothing else
//! (DESIGN.md §2, *the centralized baselines obey the same radio*).
//!
//! Each UAV within the station's range sends its state up; what arrives (after the uplink
//! latency, minus the radio's loss; decided by the world from the UAVs' true positions,
//! `world::radio`) is all the planner learns. Per UAV it keeps the newest state heard: pose,
//! velocity, charge, returning, and when it was sent. Of the tasks it keeps what those states
//! believe, merged exactly as the agents merge their neighbours' (the same
//! [`uav_agent::beliefs::Beliefs`]: swept cells by OR, service by maximum, targets by latest
//! time, completion reports by union), and it judges completion by the same rule. A UAV it has
//! not heard for [`citymap::scenario::PlannerParams::telemetry_horizon_s`] is not assignable:
//! it may be out of range, lost or flat, and the planner cannot tell which.
//!
//! **Architecture invariant:** pure. The planner's picture is a function of the broadcast and
//! the states that arrived; the world's truth never enters it.

use citymap::geom::{Vec2, v2};
use citymap::scenario::Scenario;
use ipc_types::{AgentState, TaskWire, state_flags};
use uav_agent::beliefs::Beliefs;

/// One UAV as the ground station last heard it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HeardUav {
    pub pos: Vec2,
    pub vel: Vec2,
    /// Its battery gauge, `[0, 1]`.
    pub charge: f64,
    /// It said it is heading to a pad.
    pub returning: bool,
    /// The tick its state was written (sent).
    pub tick: u64,
}

/// The ground station's picture: the newest state heard of each UAV, and the tasks as the
/// heard states believe them.
#[derive(Clone, Debug)]
pub struct Telemetry {
    uavs: Vec<Option<HeardUav>>,
    beliefs: Beliefs,
    horizon_s: f64,
    dt: f64,
}

impl Telemetry {
    /// Nothing heard yet, for a run of `scenario`.
    pub fn new(scenario: &Scenario) -> Self {
        Self {
            uavs: vec![None; scenario.n_uavs()],
            beliefs: Beliefs::new(scenario.tasks.patrol_coverage),
            horizon_s: scenario.planner.telemetry_horizon_s,
            dt: scenario.tick_s,
        }
    }

    /// Take in the states that reached the station now (`arrived`), with the broadcast `tasks`
    /// of this tick: each UAV's newest state, the beliefs merged, completion judged. A state
    /// of a UAV id outside the run, or that is not active, says nothing of a UAV.
    pub fn hear(&mut self, tasks: &[TaskWire], arrived: &[AgentState]) {
        for s in arrived {
            let Some(slot) = self.uavs.get_mut(s.id as usize) else { continue };
            if s.flags & state_flags::ACTIVE == 0 || slot.is_some_and(|h| h.tick >= s.tick) {
                continue;
            }
            let charge = if s.charge.is_finite() { s.charge.clamp(0.0, 1.0) } else { 0.0 };
            *slot = Some(HeardUav {
                pos: v2(s.pos[0], s.pos[1]),
                vel: v2(s.vel[0], s.vel[1]),
                charge,
                returning: s.flags & state_flags::RETURNING != 0,
                tick: s.tick,
            });
        }
        self.beliefs.hear(tasks, arrived);
        self.beliefs.judge(tasks);
    }

    /// UAV `id` as last heard, if it was heard within the horizon of tick `now` (else it is not
    /// assignable).
    pub fn fresh(&self, id: usize, now: u64) -> Option<&HeardUav> {
        let h = self.uavs.get(id)?.as_ref()?;
        let age_s = now.saturating_sub(h.tick) as f64 * self.dt;
        (age_s <= self.horizon_s + 1e-9).then_some(h)
    }

    /// UAV `id` as last heard, however long ago.
    pub fn last_heard(&self, id: usize) -> Option<&HeardUav> {
        self.uavs.get(id)?.as_ref()
    }

    /// The tasks as the heard states believe them.
    pub fn beliefs(&self) -> &Beliefs {
        &self.beliefs
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_types::{SweepBelief, task_kind};

    fn state(id: u32, tick: u64, pos: [f64; 2]) -> AgentState {
        AgentState { tick, pos, flags: state_flags::ACTIVE, charge: 0.5, ..AgentState::unwritten(id) }
    }

    #[test]
    fn a_uav_is_assignable_only_while_its_newest_heard_state_is_within_the_horizon() {
        let sc = Scenario::builtin();
        let mut sut = Telemetry::new(&sc);
        assert!(sut.fresh(3, 0).is_none(), "never heard");
        sut.hear(&[], &[state(3, 10, [1.0, 2.0])]);
        let horizon_ticks = (sc.planner.telemetry_horizon_s / sc.tick_s).round() as u64;
        assert_eq!(sut.fresh(3, 10 + horizon_ticks).map(|h| h.pos), Some(v2(1.0, 2.0)));
        assert!(sut.fresh(3, 11 + horizon_ticks).is_none(), "heard too long ago");
        assert!(sut.last_heard(3).is_some(), "but remembered, with its age");
        sut.hear(&[], &[state(3, 8, [9.0, 9.0])]);
        assert_eq!(sut.last_heard(3).map(|h| h.pos), Some(v2(1.0, 2.0)), "an older state changes nothing");
        sut.hear(&[], &[state(999, 20, [0.0, 0.0])]);
    }

    #[test]
    fn the_tasks_are_what_the_heard_states_believe_merged_like_an_agents_beliefs() {
        let sc = Scenario::builtin();
        let mut sut = Telemetry::new(&sc);
        let area = TaskWire { id: 4, kind: task_kind::PATROL, cell_size: 50.0, cells: 0b1111, ..TaskWire::EMPTY };
        let mut a = state(1, 5, [0.0; 2]);
        a.sweeps[0] = SweepBelief { task: 4, _pad: 0, swept: 0b0011 };
        a.n_sweeps = 1;
        let mut b = state(2, 5, [0.0; 2]);
        b.sweeps[0] = SweepBelief { task: 4, _pad: 0, swept: 0b0100 };
        b.n_sweeps = 1;
        sut.hear(&[area], &[a, b]);
        assert_eq!(sut.beliefs().get(4).swept, 0b0111);
        assert!(!sut.beliefs().is_done(4), "3 of 4 cells is below the coverage of 0.9");
        let mut c = state(2, 6, [0.0; 2]);
        c.reports[0] = 4;
        c.n_reports = 1;
        sut.hear(&[area], &[c]);
        assert!(sut.beliefs().is_done(4), "a heard report");
    }
}
