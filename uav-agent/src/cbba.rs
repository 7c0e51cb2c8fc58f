//! CBBA, the consensus-based bundle algorithm (Choi, Brunet & How, 2009), as a decentralized
//! baseline: each agent builds a bundle of up to [`BUNDLE_LEN`] tasks by marginal score, and
//! agents reach consensus on the winning bids over the same agent-state channel CoordField
//! uses (the relayed [`Claim`] table: `dist` carries the negated bid, so lower still wins).
//!
//! Scoring: a path's score is `Σ w_j c_j λ^{τ_j}` (urgency × capability, discounted by the
//! arrival time τ along the path, λ = [`DISCOUNT_PER_S`] per second). The first leg uses the
//! agent's geodesic distance; task-to-task legs use the straight distance × [`DETOUR`].
//!
//! Consensus, in the simplified max-bid form common in implementations: a neighbour's belief
//! (task, winner, bid, time) replaces ours when it bids more (ties to the lower id) or when it
//! is newer information about the same winner; when a task of our bundle is outbid, it and
//! every task after it are released. Beliefs not refreshed for [`BELIEF_MAX_AGE`] ticks
//! expire (the winner completed or dropped the task).

use std::collections::BTreeMap;

use ipc_types::{Claim, NONE_ID};

/// Most tasks in one bundle.
pub const BUNDLE_LEN: usize = 3;
/// Score discount per second of arrival time.
pub const DISCOUNT_PER_S: f64 = 0.98;
/// Task-to-task legs: straight distance times this (streets are not straight lines).
pub const DETOUR: f64 = 1.3;
/// Beliefs older than this many ticks are dropped.
pub const BELIEF_MAX_AGE: u64 = 15;

/// A task as CBBA scores it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CbbaTask {
    pub id: u32,
    /// Urgency × this agent's capability for the task (0 = cannot serve it).
    pub value: f64,
    /// Where it is.
    pub pos: [f64; 2],
    /// Seconds for this agent to reach it now (geodesic).
    pub reach_s: f64,
}

/// One winning-bid belief.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Belief {
    pub winner: u32,
    pub bid: f64,
    pub tick: u64,
}

/// One agent's CBBA state.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Cbba {
    pub bundle: Vec<u32>,
    pub beliefs: BTreeMap<u32, Belief>,
}

fn beats(a: &Belief, b: &Belief) -> bool {
    a.bid > b.bid || (a.bid == b.bid && a.winner < b.winner)
}

impl Cbba {
    /// Path score of visiting `order` (indices into `tasks`) at `speed`.
    fn path_score(tasks: &[CbbaTask], order: &[usize], speed: f64) -> f64 {
        let mut t = 0.0;
        let mut score = 0.0;
        let mut at: Option<[f64; 2]> = None;
        for &k in order {
            let task = &tasks[k];
            t += match at {
                None => task.reach_s,
                Some(p) => ((p[0] - task.pos[0]).hypot(p[1] - task.pos[1]) * DETOUR) / speed.max(0.1),
            };
            score += task.value * DISCOUNT_PER_S.powf(t);
            at = Some(task.pos);
        }
        score
    }

    /// One CBBA round at `tick` for agent `me`: consensus with the neighbours' claims, then
    /// bundle building over `tasks`. Returns the claims to publish (own bundle first).
    pub fn step(&mut self, me: u32, tick: u64, speed: f64, tasks: &[CbbaTask], heard: &[&[Claim]]) -> Vec<Claim> {
        let live: Vec<u32> = tasks.iter().map(|t| t.id).collect();
        self.bundle.retain(|j| live.contains(j));
        self.beliefs.retain(|j, b| live.contains(j) && (b.winner == me || b.tick + BELIEF_MAX_AGE >= tick));
        // Our own beliefs are refreshed for what is still in the bundle, dropped otherwise.
        let bundle = self.bundle.clone();
        self.beliefs.retain(|j, b| b.winner != me || bundle.contains(j));

        // Consensus.
        for claims in heard {
            for c in *claims {
                if c.task == NONE_ID || c.holder == me || !c.dist.is_finite() || c.tick + BELIEF_MAX_AGE < tick {
                    continue;
                }
                if !live.contains(&c.task) {
                    continue;
                }
                let theirs = Belief { winner: c.holder, bid: -c.dist, tick: c.tick };
                let adopt = match self.beliefs.get(&c.task) {
                    None => true,
                    Some(mine) if mine.winner == theirs.winner => theirs.tick > mine.tick,
                    Some(mine) => beats(&theirs, mine),
                };
                if adopt {
                    self.beliefs.insert(c.task, theirs);
                    if let Some(q) = self.bundle.iter().position(|j| *j == c.task) {
                        for released in self.bundle.split_off(q) {
                            if released != c.task {
                                self.beliefs.remove(&released);
                            }
                        }
                    }
                }
            }
        }

        // Bundle building: append the task with the best marginal score we can win.
        let index_of = |id: u32| tasks.iter().position(|t| t.id == id);
        let mut order: Vec<usize> = self.bundle.iter().filter_map(|j| index_of(*j)).collect();
        while order.len() < BUNDLE_LEN {
            let base = Self::path_score(tasks, &order, speed);
            let mut best: Option<(f64, usize, usize)> = None;
            for (k, task) in tasks.iter().enumerate() {
                if task.value <= 0.0 || order.contains(&k) || !task.reach_s.is_finite() {
                    continue;
                }
                for pos in 0..=order.len() {
                    let mut trial = order.clone();
                    trial.insert(pos, k);
                    let gain = Self::path_score(tasks, &trial, speed) - base;
                    let mine = Belief { winner: me, bid: gain, tick };
                    let can_win = self.beliefs.get(&task.id).is_none_or(|b| b.winner == me || beats(&mine, b));
                    if gain > 0.0 && can_win && best.is_none_or(|(g, _, _)| gain > g) {
                        best = Some((gain, k, pos));
                    }
                }
            }
            let Some((gain, k, pos)) = best else { break };
            order.insert(pos, k);
            self.beliefs.insert(tasks[k].id, Belief { winner: me, bid: gain, tick });
        }
        self.bundle = order.iter().map(|&k| tasks[k].id).collect();
        for j in &self.bundle {
            if let Some(b) = self.beliefs.get_mut(j) {
                b.tick = tick;
            }
        }

        // Publish: own bundle first, then what we believe of others.
        let mut out: Vec<Claim> = Vec::new();
        let mut push = |task: u32, b: &Belief| {
            out.push(Claim { task, holder: b.winner, tick: b.tick, dist: -b.bid, serving: 0, _pad: [0; 7] });
        };
        for j in &self.bundle {
            if let Some(b) = self.beliefs.get(j) {
                push(*j, b);
            }
        }
        for (j, b) in &self.beliefs {
            if b.winner != me {
                push(*j, b);
            }
        }
        out
    }

    /// The task to fly to now (the first of the bundle).
    pub fn current(&self) -> Option<u32> {
        self.bundle.first().copied()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use citymap::rng::Rng;

    /// `n` agents on a line graph (each hears its neighbours), random tasks; rounds until
    /// quiet. Returns the bundles.
    fn simulate(seed: u64, n: usize, m: usize, rounds: u64) -> Vec<Cbba> {
        let mut rng = Rng::new(seed);
        let agents: Vec<[f64; 2]> = (0..n).map(|_| [rng.range(0.0, 1000.0), rng.range(0.0, 1000.0)]).collect();
        let tasks: Vec<(u32, [f64; 2], f64)> = (0..m)
            .map(|j| (j as u32, [rng.range(0.0, 1000.0), rng.range(0.0, 1000.0)], rng.range(0.25, 1.0)))
            .collect();
        let mut sut: Vec<Cbba> = vec![Cbba::default(); n];
        let mut published: Vec<Vec<Claim>> = vec![Vec::new(); n];
        for tick in 1..=rounds {
            let mut next = Vec::with_capacity(n);
            for i in 0..n {
                let view: Vec<CbbaTask> = tasks
                    .iter()
                    .map(|(id, p, w)| CbbaTask {
                        id: *id,
                        value: *w,
                        pos: *p,
                        reach_s: (agents[i][0] - p[0]).hypot(agents[i][1] - p[1]) / 10.0,
                    })
                    .collect();
                let heard: Vec<&[Claim]> =
                    (0..n).filter(|&k| k + 1 == i || i + 1 == k).map(|k| published[k].as_slice()).collect();
                next.push(sut[i].step(i as u32, tick, 10.0, &view, &heard));
            }
            published = next;
        }
        sut
    }

    #[test]
    fn cbba_reaches_a_conflict_free_assignment_on_random_instances() {
        for seed in 0..20 {
            let sut = simulate(seed, 6, 9, 60);
            let mut held: Vec<u32> = sut.iter().flat_map(|a| a.bundle.clone()).collect();
            let total = held.len();
            held.sort_unstable();
            held.dedup();
            assert_eq!(
                held.len(),
                total,
                "seed {seed}: a task is in two bundles: {:?}",
                sut.iter().map(|a| &a.bundle).collect::<Vec<_>>()
            );
            assert!(total > 0);
        }
    }

    #[test]
    fn bundles_never_exceed_their_length_and_only_hold_live_tasks() {
        let sut = simulate(3, 4, 20, 30);
        for a in &sut {
            assert!(a.bundle.len() <= BUNDLE_LEN);
            assert!(a.bundle.iter().all(|j| *j < 20));
        }
    }

    #[test]
    fn an_outbid_task_and_the_ones_after_it_are_released() {
        let mut sut = Cbba::default();
        let tasks: Vec<CbbaTask> = (0..3)
            .map(|j| CbbaTask { id: j, value: 1.0, pos: [j as f64 * 10.0, 0.0], reach_s: 1.0 + j as f64 })
            .collect();
        sut.step(5, 1, 10.0, &tasks, &[]);
        assert_eq!(sut.bundle.len(), 3);
        let first = sut.bundle[0];
        let strong = [Claim { task: first, holder: 1, tick: 1, dist: -100.0, serving: 0, _pad: [0; 7] }];
        sut.step(5, 2, 10.0, &tasks, &[&strong]);
        assert!(!sut.bundle.contains(&first));
    }
}
