//! What one agent believes of the tasks' service state (DESIGN.md §2, the information rule).
//!
//! The operator's broadcast says which tasks exist, where, how urgent by age, and until when;
//! it says nothing of their service. Each agent therefore keeps its own belief of every live
//! task, from two sources only:
//!
//! * **its own sensing**: the patrol cells within its sensing radius are swept (a
//!   patrol-capable UAV; the same predicate as the world's), an inspection it hovers over
//!   within the task radius gets its dwell seconds, a target it sees gets its tracking seconds
//!   and its position;
//! * **its neighbours' summaries** ([`SweepBelief`], [`ServiceBelief`] in their states):
//!   swept cells merge by OR, service seconds by maximum (service only grows), target
//!   positions by latest time. These merges are commutative, associative and idempotent, so
//!   beliefs converge across the radio graph hop by hop, whatever the order of hearing.
//!
//! **Completion is a report.** Once an agent believes a task complete (its believed sweep
//! reaches the scenario's `patrol_coverage`, or its believed service the task's `service_s`:
//! the world's own completion rule, applied to the belief), or hears a neighbour report it,
//! it drops the task from its view at once and reports it: the task's id goes into its
//! state's `reports`, which every receiver merges by union and relays in turn, until a UAV
//! within the ground station's range sends it to the operator, who then removes the task from
//! the broadcast. Reports are forgotten with the task.
//!
//! A state carries at most [`MAX_SWEEPS`], [`MAX_SERVICE`] and [`MAX_REPORTS`] summaries.
//! Past that, the agent's own target goes first and the rest take turns: a window rotating by
//! tick over the others, so every belief is relayed at least once every `⌈n / capacity⌉`
//! ticks (slower convergence, never a belief that can no longer spread).
//!
//! **Architecture invariant:** pure. Nothing here does I/O; the world never reads beliefs to
//! decide anything.

use std::collections::{BTreeMap, BTreeSet, HashMap};

use citymap::geom::{Vec2, finite, v2};
use ipc_types::{
    AgentState, MAX_REPORTS, MAX_SERVICE, MAX_SWEEPS, NONE_ID, PATROL_GRID, ServiceBelief, Sighting, SweepBelief,
    TaskWire, service_flags, task_kind,
};

/// Longest a believed target position is extrapolated along its velocity (s).
pub const MAX_EXTRAPOLATION_S: f64 = 5.0;

/// A believed position of a tracking target, and when it was seen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TargetFix {
    pub pos: Vec2,
    pub vel: Vec2,
    /// Sim time of the sighting (s).
    pub t: f64,
}

/// The belief of one task.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Belief {
    /// Patrol: cells known swept.
    pub swept: u64,
    /// Inspection, tracking: seconds of service known delivered.
    pub done_s: f64,
    /// Tracking: the freshest sighting known.
    pub target: Option<TargetFix>,
}

/// What this UAV is and where, for its own sensing.
#[derive(Clone, Copy, Debug)]
pub struct Senses {
    pub pos: Vec2,
    pub vel: Vec2,
    pub sensing: f64,
    /// Static capability per task type (what its sensors can do, whatever its charge).
    pub capability: [f64; task_kind::COUNT],
    /// Below this speed a UAV counts as hovering (the scenario's `hover_speed`).
    pub hover_speed: f64,
    /// The tick's length (s) and time (s).
    pub dt: f64,
    pub t: f64,
}

/// The broadcast's tasks by id (the first of each id, as a scan would find it), so that a
/// tick's lookups cost one hash each rather than a scan of the broadcast: with a thousand
/// live tasks, the scans were the agents' largest cost after their distance fields.
struct Live<'a> {
    tasks: &'a [TaskWire],
    index: HashMap<u32, usize>,
}

impl<'a> Live<'a> {
    fn new(tasks: &'a [TaskWire]) -> Self {
        let mut index = HashMap::with_capacity(tasks.len());
        for (i, t) in tasks.iter().enumerate() {
            index.entry(t.id).or_insert(i);
        }
        Self { tasks, index }
    }

    fn get(&self, id: u32) -> Option<&'a TaskWire> {
        self.index.get(&id).and_then(|&i| self.tasks.get(i))
    }
}

/// Every belief of one agent, by task id.
#[derive(Clone, Debug, PartialEq)]
pub struct Beliefs {
    tasks: BTreeMap<u32, Belief>,
    /// The tasks believed complete (own judgement or a heard report), reported onward.
    done: BTreeSet<u32>,
    /// The share of an area's cells that completes it (the scenario's `patrol_coverage`).
    coverage: f64,
}

impl Default for Beliefs {
    fn default() -> Self {
        Self::new(citymap::scenario::TaskParams::default().patrol_coverage)
    }
}

impl Beliefs {
    /// No belief yet; an area is complete once `patrol_coverage` of its cells are swept.
    pub fn new(patrol_coverage: f64) -> Self {
        Self { tasks: BTreeMap::new(), done: BTreeSet::new(), coverage: patrol_coverage }
    }

    /// Is task `id` believed complete (so dropped, and reported)?
    pub fn is_done(&self, id: u32) -> bool {
        self.done.contains(&id)
    }

    /// The tasks believed complete, by id.
    pub fn done(&self) -> impl Iterator<Item = u32> + '_ {
        self.done.iter().copied()
    }

    /// The belief of task `id` (empty if nothing is known).
    pub fn get(&self, id: u32) -> Belief {
        self.tasks.get(&id).copied().unwrap_or_default()
    }

    /// Number of tasks with a belief.
    pub fn len(&self) -> usize {
        self.tasks.len()
    }

    /// No belief at all.
    pub fn is_empty(&self) -> bool {
        self.tasks.is_empty()
    }

    /// One tick's update, in order: forget tasks the broadcast no longer lists (removed on a
    /// report, or expired), merge the neighbours' summaries and reports (their states of an
    /// earlier tick), add this UAV's own sensing at this tick, then judge which tasks are
    /// complete ([`Self::judge`]).
    pub fn update(&mut self, tasks: &[TaskWire], neighbours: &[AgentState], me: &Senses, sightings: &[Sighting]) {
        self.hear(tasks, neighbours);
        self.sense(tasks, me, sightings);
        self.judge(tasks);
    }

    /// Forget the tasks the broadcast no longer lists, then merge `states` (what the ground
    /// station's telemetry brings the planner, or what an agent hears).
    pub fn hear(&mut self, tasks: &[TaskWire], states: &[AgentState]) {
        let live = Live::new(tasks);
        self.tasks.retain(|id, _| live.get(*id).is_some());
        self.done.retain(|id| live.get(*id).is_some());
        for k in states {
            self.merge_live(&live, k);
        }
    }

    /// Mark complete every broadcast task whose belief meets the world's completion rule: an
    /// area with `patrol_coverage` of its cells swept, a service task with its `service_s`
    /// delivered (the same tolerance as the world's).
    pub fn judge(&mut self, tasks: &[TaskWire]) {
        for task in tasks {
            if self.done.contains(&task.id) {
                continue;
            }
            let complete = if task.kind == task_kind::PATROL {
                self.progress(task) >= self.coverage - 1e-9
            } else {
                self.get(task.id).done_s >= task.service_s - 1e-9
            };
            if complete {
                self.done.insert(task.id);
            }
        }
    }

    /// Merge one neighbour's summaries (only for tasks that are live in the broadcast, with
    /// their values checked: cells outside the area, negative or non-finite numbers are
    /// dropped).
    pub fn merge(&mut self, tasks: &[TaskWire], k: &AgentState) {
        self.merge_live(&Live::new(tasks), k);
    }

    /// [`Self::merge`] against an index of the broadcast.
    fn merge_live(&mut self, tasks: &Live<'_>, k: &AgentState) {
        let live = |id: u32| tasks.get(id);
        for &r in &k.reports[..(k.n_reports as usize).min(MAX_REPORTS)] {
            if live(r).is_some() {
                self.done.insert(r);
            }
        }
        for s in &k.sweeps[..(k.n_sweeps as usize).min(MAX_SWEEPS)] {
            if let Some(task) = live(s.task).filter(|t| t.kind == task_kind::PATROL) {
                self.tasks.entry(s.task).or_default().swept |= s.swept & task.cells;
            }
        }
        for s in &k.service[..(k.n_service as usize).min(MAX_SERVICE)] {
            let Some(task) = live(s.task).filter(|t| t.kind != task_kind::PATROL) else { continue };
            let b = self.tasks.entry(s.task).or_default();
            if s.done_s.is_finite() && s.done_s > b.done_s {
                b.done_s = s.done_s.min(task.service_s.max(0.0));
            }
            let fix = TargetFix {
                pos: v2(s.target_pos[0], s.target_pos[1]),
                vel: v2(s.target_vel[0], s.target_vel[1]),
                t: s.target_t,
            };
            let sane =
                s.flags & service_flags::HAS_TARGET != 0 && finite(fix.pos) && finite(fix.vel) && fix.t.is_finite();
            if sane && b.target.is_none_or(|old| fix.t > old.t) {
                b.target = Some(fix);
            }
        }
    }

    /// This UAV's own sensing at this tick.
    pub fn sense(&mut self, tasks: &[TaskWire], me: &Senses, sightings: &[Sighting]) {
        if !(finite(me.pos) && finite(me.vel)) {
            return;
        }
        for task in tasks {
            let able = me.capability.get(task.kind as usize).copied().unwrap_or(0.0) > 0.0;
            match task.kind {
                task_kind::PATROL if able => {
                    let seen = cells_within(task, me.pos, me.sensing);
                    if seen != 0 {
                        self.tasks.entry(task.id).or_default().swept |= seen;
                    }
                }
                task_kind::INSPECTION if able => {
                    let anchor = v2(task.pos[0], task.pos[1]);
                    if (me.pos - anchor).norm() <= task.radius && me.vel.norm() <= me.hover_speed {
                        let b = self.tasks.entry(task.id).or_default();
                        b.done_s = (b.done_s + me.dt).min(task.service_s.max(0.0));
                    }
                }
                task_kind::TRACKING => {
                    let Some(s) = sightings.iter().find(|s| s.task == task.id) else { continue };
                    let fix = TargetFix { pos: v2(s.pos[0], s.pos[1]), vel: v2(s.vel[0], s.vel[1]), t: me.t };
                    if !(finite(fix.pos) && finite(fix.vel)) {
                        continue;
                    }
                    let b = self.tasks.entry(task.id).or_default();
                    b.target = Some(fix);
                    if able {
                        b.done_s = (b.done_s + me.dt).min(task.service_s.max(0.0));
                    }
                }
                _ => {}
            }
        }
    }

    /// The service (s) this agent believes task `task` still needs, `≥ 0`.
    pub fn service_left(&self, task: &TaskWire) -> f64 {
        (task.service_s * (1.0 - self.progress(task))).max(0.0)
    }

    /// The share of task `task`'s service this agent believes delivered, in `[0, 1]`.
    pub fn progress(&self, task: &TaskWire) -> f64 {
        let b = self.get(task.id);
        if task.kind == task_kind::PATROL {
            let n = task.cells.count_ones();
            if n == 0 { 1.0 } else { (b.swept & task.cells).count_ones() as f64 / n as f64 }
        } else if task.service_s > 0.0 {
            (b.done_s / task.service_s).clamp(0.0, 1.0)
        } else {
            1.0
        }
    }

    /// Where this agent believes task `task`'s target is at time `t`, and its velocity: the
    /// freshest of its own or heard sightings and the broadcast's ground report, carried along
    /// its velocity for at most [`MAX_EXTRAPOLATION_S`].
    pub fn target_at(&self, task: &TaskWire, t: f64) -> (Vec2, Vec2) {
        let report =
            TargetFix { pos: v2(task.pos[0], task.pos[1]), vel: v2(task.vel[0], task.vel[1]), t: task.reported_at };
        let fix = match self.get(task.id).target {
            Some(f) if f.t > report.t => f,
            _ => report,
        };
        let age = (t - fix.t).clamp(0.0, MAX_EXTRAPOLATION_S);
        (fix.pos + fix.vel * age, fix.vel)
    }

    /// Write this agent's summaries into its state: the task `own` (its target) first, then a
    /// window rotating by `tick` over the others (see the module doc).
    pub fn publish(&self, state: &mut AgentState, tick: u64, own: u32) {
        let sweeps: Vec<u32> = self.tasks.iter().filter(|(_, b)| b.swept != 0).map(|(id, _)| *id).collect();
        let service: Vec<u32> =
            self.tasks.iter().filter(|(_, b)| b.done_s > 0.0 || b.target.is_some()).map(|(id, _)| *id).collect();
        let picked = rotate(&sweeps, own, tick, MAX_SWEEPS);
        for (slot, id) in state.sweeps.iter_mut().zip(&picked) {
            *slot = SweepBelief { task: *id, _pad: 0, swept: self.get(*id).swept };
        }
        state.n_sweeps = picked.len() as u32;
        let picked = rotate(&service, own, tick, MAX_SERVICE);
        for (slot, id) in state.service.iter_mut().zip(&picked) {
            let b = self.get(*id);
            let (flags, fix) = match b.target {
                Some(f) => (service_flags::HAS_TARGET, f),
                None => (0, TargetFix { pos: Vec2::zeros(), vel: Vec2::zeros(), t: 0.0 }),
            };
            *slot = ServiceBelief {
                task: *id,
                flags,
                done_s: b.done_s,
                target_pos: [fix.pos.x, fix.pos.y],
                target_vel: [fix.vel.x, fix.vel.y],
                target_t: fix.t,
            };
        }
        state.n_service = picked.len() as u32;
        let done: Vec<u32> = self.done.iter().copied().collect();
        let picked = rotate(&done, NONE_ID, tick, MAX_REPORTS);
        state.reports[..picked.len()].copy_from_slice(&picked);
        state.n_reports = picked.len() as u32;
    }
}

/// At most `cap` of the (sorted) `ids`: `own` first if present, then a window of the others
/// starting at `tick · (cap − 1)` (mod their number), wrapping.
fn rotate(ids: &[u32], own: u32, tick: u64, cap: usize) -> Vec<u32> {
    let mut out = Vec::with_capacity(cap.min(ids.len()));
    if ids.contains(&own) {
        out.push(own);
    }
    let others: Vec<u32> = ids.iter().copied().filter(|id| *id != own).collect();
    let room = cap - out.len();
    if others.len() <= room {
        out.extend(others);
    } else {
        let start = ((tick as u128 * room as u128) % others.len() as u128) as usize;
        out.extend(others.iter().cycle().skip(start).take(room));
    }
    out
}

/// The cells of patrol task `task` whose centre lies within `reach` of `p` (the world's sweep
/// predicate).
pub fn cells_within(task: &TaskWire, p: Vec2, reach: f64) -> u64 {
    let cell = task.cell_size;
    if !(cell.is_finite() && cell > 0.0 && reach.is_finite()) {
        return 0;
    }
    let origin = v2(task.grid_origin[0], task.grid_origin[1]);
    let n = PATROL_GRID as i64;
    let lo = |c: f64, o: f64| (((c - reach - o) / cell).floor() as i64).clamp(0, n);
    let hi = |c: f64, o: f64| (((c + reach - o) / cell).floor() as i64).clamp(-1, n - 1);
    let mut out = 0u64;
    for iy in lo(p.y, origin.y)..=hi(p.y, origin.y) {
        for ix in lo(p.x, origin.x)..=hi(p.x, origin.x) {
            let bit = 1u64 << (iy * n + ix);
            let centre = origin + v2((ix as f64 + 0.5) * cell, (iy as f64 + 0.5) * cell);
            if task.cells & bit != 0 && (centre - p).norm() <= reach {
                out |= bit;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_types::{AgentState, TaskWire};

    fn patrol(id: u32) -> TaskWire {
        TaskWire {
            id,
            kind: task_kind::PATROL,
            grid_origin: [0.0, 0.0],
            cell_size: 50.0,
            cells: u64::MAX,
            radius: 200.0,
            pos: [200.0, 200.0],
            ..TaskWire::EMPTY
        }
    }

    fn inspection(id: u32) -> TaskWire {
        TaskWire {
            id,
            kind: task_kind::INSPECTION,
            pos: [100.0, 100.0],
            radius: 30.0,
            service_s: 30.0,
            ..TaskWire::EMPTY
        }
    }

    fn senses(pos: Vec2) -> Senses {
        Senses {
            pos,
            vel: Vec2::zeros(),
            sensing: 60.0,
            capability: [1.0, 0.0, 0.8],
            hover_speed: 5.0,
            dt: 0.1,
            t: 10.0,
        }
    }

    #[test]
    fn own_sensing_sweeps_the_cells_within_reach_like_the_world() {
        let task = patrol(1);
        let sut = cells_within(&task, v2(25.0, 25.0), 60.0);
        // Centres (25,25), (75,25) and (25,75) are within 60 m of (25,25); (75,75) is 70.7 m away.
        assert_eq!(sut, 1 | 2 | (1 << 8));
        assert_eq!(cells_within(&task, v2(-500.0, -500.0), 60.0), 0);
        assert_eq!(cells_within(&TaskWire { cell_size: f64::NAN, ..task }, v2(25.0, 25.0), 60.0), 0);
    }

    #[test]
    fn summaries_merge_by_or_max_and_latest_time_in_any_order() {
        let tasks = [patrol(1), TaskWire { id: 2, kind: task_kind::TRACKING, service_s: 60.0, ..TaskWire::EMPTY }];
        let mut a = AgentState::unwritten(1);
        a.sweeps[0] = SweepBelief { task: 1, _pad: 0, swept: 0b0011 };
        a.n_sweeps = 1;
        a.service[0] = ServiceBelief {
            task: 2,
            flags: service_flags::HAS_TARGET,
            done_s: 12.0,
            target_pos: [1.0, 1.0],
            target_vel: [0.0, 0.0],
            target_t: 5.0,
        };
        a.n_service = 1;
        let mut b = AgentState::unwritten(2);
        b.sweeps[0] = SweepBelief { task: 1, _pad: 0, swept: 0b0110 };
        b.n_sweeps = 1;
        b.service[0] = ServiceBelief { done_s: 7.0, target_pos: [9.0, 9.0], target_t: 8.0, ..a.service[0] };
        b.n_service = 1;
        let (mut ab, mut ba) = (Beliefs::default(), Beliefs::default());
        ab.merge(&tasks, &a);
        ab.merge(&tasks, &b);
        ba.merge(&tasks, &b);
        ba.merge(&tasks, &a);
        ba.merge(&tasks, &a);
        assert_eq!(ab, ba);
        let sut = ab.get(1);
        assert_eq!(sut.swept, 0b0111);
        let sut = ab.get(2);
        assert_eq!(sut.done_s, 12.0);
        assert_eq!(sut.target.map(|f| f.pos), Some(v2(9.0, 9.0)));
    }

    #[test]
    fn heard_nonsense_is_dropped_and_dead_tasks_are_forgotten() {
        let tasks = [patrol(1), inspection(2)];
        let mut k = AgentState::unwritten(3);
        k.sweeps[0] = SweepBelief { task: 99, _pad: 0, swept: u64::MAX };
        k.n_sweeps = 1;
        k.service[0] = ServiceBelief { task: 2, flags: 0, done_s: f64::NAN, ..ServiceBelief::EMPTY };
        k.service[1] = ServiceBelief {
            task: 2,
            flags: service_flags::HAS_TARGET,
            done_s: 1e9,
            target_pos: [f64::INFINITY, 0.0],
            ..ServiceBelief::EMPTY
        };
        k.n_service = 2;
        let mut sut = Beliefs::default();
        sut.update(&tasks, &[k], &senses(v2(900.0, 900.0)), &[]);
        assert_eq!(sut.get(99), Belief::default(), "a task the broadcast does not list");
        assert_eq!(sut.get(2).done_s, 30.0, "capped at the task's service");
        assert_eq!(sut.get(2).target, None);
        sut.update(&tasks[..1], &[], &senses(v2(900.0, 900.0)), &[]);
        assert_eq!(sut.get(2), Belief::default(), "forgotten once the broadcast drops it");
    }

    #[test]
    fn hovering_over_an_inspection_counts_its_dwell_and_flying_past_does_not() {
        let tasks = [inspection(2)];
        let mut sut = Beliefs::default();
        sut.sense(&tasks, &senses(v2(110.0, 100.0)), &[]);
        assert!((sut.get(2).done_s - 0.1).abs() < 1e-12);
        let fast = Senses { vel: v2(10.0, 0.0), ..senses(v2(110.0, 100.0)) };
        sut.sense(&tasks, &fast, &[]);
        assert!((sut.get(2).done_s - 0.1).abs() < 1e-12);
        assert!((sut.progress(&tasks[0]) - 0.1 / 30.0).abs() < 1e-12);
    }

    #[test]
    fn a_target_is_believed_where_it_was_last_seen_carried_along_its_velocity_for_a_while() {
        let task = TaskWire {
            id: 4,
            kind: task_kind::TRACKING,
            pos: [0.0, 0.0],
            vel: [1.0, 0.0],
            reported_at: 0.0,
            service_s: 60.0,
            ..TaskWire::EMPTY
        };
        let sut = Beliefs::default();
        assert_eq!(sut.target_at(&task, 2.0).0, v2(2.0, 0.0), "from the ground report");
        assert_eq!(sut.target_at(&task, 100.0).0, v2(MAX_EXTRAPOLATION_S, 0.0), "extrapolated only so far");
        let mut sut = Beliefs::default();
        let seen = Sighting { uav: 0, task: 4, pos: [50.0, 50.0], vel: [0.0, 2.0] };
        sut.sense(&[task], &Senses { capability: [0.0, 1.0, 0.8], ..senses(v2(60.0, 50.0)) }, &[seen]);
        assert_eq!(sut.target_at(&task, 11.0).0, v2(50.0, 52.0), "own sighting at t = 10 beats the report");
        assert!(sut.get(4).done_s > 0.0, "a tracking UAV that sees the target serves it");
    }

    #[test]
    fn a_task_is_believed_complete_by_the_worlds_rule_and_a_heard_report_completes_it_too() {
        let tasks = [patrol(1), inspection(2), inspection(3)];
        let mut sut = Beliefs::new(0.5);
        let mut k = AgentState::unwritten(4);
        k.sweeps[0] = SweepBelief { task: 1, _pad: 0, swept: u64::MAX >> 32 };
        k.service[0] = ServiceBelief { task: 2, done_s: 29.9, ..ServiceBelief::EMPTY };
        k.reports[0] = 3;
        k.reports[1] = 99;
        (k.n_sweeps, k.n_service, k.n_reports) = (1, 1, 2);
        sut.update(&tasks, &[k], &senses(v2(900.0, 900.0)), &[]);
        assert!(sut.is_done(1), "half the cells swept, with coverage 0.5");
        assert!(!sut.is_done(2), "29.9 s of 30");
        assert!(sut.is_done(3), "a neighbour reported it");
        assert!(!sut.is_done(99), "a report of a task not in the broadcast is dropped");
        sut.update(&tasks, &[], &senses(v2(110.0, 100.0)), &[]);
        assert!(sut.is_done(2), "its own last 0.1 s of dwell finishes it");
        let mut st = AgentState::unwritten(0);
        sut.publish(&mut st, 0, NONE_ID);
        assert_eq!(&st.reports[..st.n_reports as usize], [1, 2, 3]);
        sut.update(&tasks[1..], &[], &senses(v2(900.0, 900.0)), &[]);
        assert_eq!(sut.done().collect::<Vec<_>>(), [2, 3], "forgotten once the broadcast drops it");
    }

    #[test]
    fn past_capacity_the_own_target_goes_first_and_the_rest_take_turns() {
        let ids: Vec<u32> = (0..40).collect();
        let first = rotate(&ids, 7, 0, 8);
        assert_eq!(first[0], 7);
        assert_eq!(first.len(), 8);
        let mut seen = std::collections::BTreeSet::new();
        for tick in 0..6 {
            let sut = rotate(&ids, 7, tick, 8);
            assert_eq!(sut[0], 7);
            seen.extend(sut);
        }
        assert_eq!(seen.len(), 40, "every belief relayed within ⌈39 / 7⌉ = 6 ticks");
        assert_eq!(rotate(&ids[..3], 99, 5, 8), vec![0, 1, 2]);
    }
}
