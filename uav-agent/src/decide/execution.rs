//! Stage 7, execution: the safety filter's setpoint, and what the agent publishes.

use citymap::geom::Vec2;
use ipc_types::{AgentCommand, AgentState};

use super::{Agent, Decision, Observation};
use crate::execute::safe_setpoint;

impl Agent {
    /// **7. Execution.** [`safe_setpoint`] tries `v_new` scaled by 1, 0.75, 0.5, 0.3 and
    /// 0.15, then its x-only and y-only components, then 0, and keeps the first candidate
    /// that is safe under the world's own kinematics: the next step's segment is free *and*
    /// from there a straight full brake (`s²/2a + s·dt + 1 m`) is free, so the agent never
    /// commands a UAV into a building. Then the allocation's claims and the agent's belief
    /// summaries go into `state`, which is remembered for the next tick. Reads the city;
    /// returns the command and the state.
    pub(super) fn execute(
        &mut self,
        obs: &Observation<'_>,
        p: Vec2,
        v: Vec2,
        v_new: Vec2,
        mut state: AgentState,
        target_is_point: bool,
    ) -> Decision {
        let cmd = safe_setpoint(&self.city, &self.limits, p, v, v_new);
        let command = AgentCommand::new(self.id, obs.tick, [cmd.x, cmd.y]);
        let finish_t = self.finish_time(obs, &state);
        self.allocation.publish(&mut state, obs.tick, target_is_point, finish_t);
        let own = state.target_task;
        self.beliefs.publish(&mut state, obs.tick, own);
        self.last = Some(state);
        Decision { state, command }
    }

    /// When this UAV expects to be done with its target: now, plus its geodesic distance at
    /// top speed, plus the service it believes left (what its claim says).
    fn finish_time(&self, obs: &Observation<'_>, state: &AgentState) -> f64 {
        let left = obs.tasks.iter().find(|t| t.id == state.target_task).map_or(0.0, |t| self.beliefs.service_left(t));
        self.finish_at(obs.sim_time, state.target_dist, left)
    }

    /// The finish time a claim carries: `now`, plus `dist` at top speed, plus `left` seconds
    /// of service (the one formula of the published claim and of the one it is judged by).
    pub(super) fn finish_at(&self, now: f64, dist: f64, left: f64) -> f64 {
        now + dist / self.limits.max_speed.max(0.1) + left
    }
}
