//! CBBA, the consensus-based bundle algorithm (Choi, Brunet & How, 2009), as a decentralized
//! baseline: each agent builds a bundle of up to `[cbba] bundle_len` plan items by marginal
//! score, and agents reach consensus on the winning bids over the same agent-state channel
//! CoordField uses (the relayed [`Claim`] table: `dist` carries the negated bid, so lower
//! still wins).
//!
//! Plan items are those of the centralized planners (`coordinator::planner`): a point task
//! is one item; a patrol area is one item per [`sector`] that the agent believes still has
//! open cells, worth `w / k` each for `k` such sectors, so that several agents win sectors of
//! one area. An item is named by (task id, sector) in the bundle, the beliefs and the claims
//! ([`Claim::sector`]).
//!
//! Scoring: a path's score is `Σ w_j c_j λ^{τ_j}` (urgency × capability, discounted by the
//! arrival time τ along the path, λ = `[cbba] discount_per_s` per second). The first leg uses
//! the agent's geodesic distance (to a sector's nearest open cell); item-to-item legs use the
//! straight distance × [`DETOUR`].
//!
//! Consensus, in the simplified max-bid form common in implementations: a neighbour's belief
//! (item, winner, bid, time) replaces ours when it bids more (ties to the lower id) or when it
//! is newer information about the same winner; when an item of our bundle is outbid, it and
//! every item after it are released. A belief expires (the winner completed or dropped the
//! item) once it is [`BELIEF_MAX_AGE`] ticks older than the links it crossed explain: each of
//! its relays (`Claim::hops`) took `1 + latency_ticks` ticks, as in the asynchronous CBBA of
//! Johnson et al. (2011); the same rule as CoordField's claims, so that a late radio does not
//! expire every belief on receipt. A state carries at most [`MAX_CLAIMS`]
//! claims: the own bundle first, then the others' winning bids in a window that rotates by
//! tick, so every belief is relayed in turn.

use std::collections::BTreeMap;

use citymap::scenario::CbbaParams;
use ipc_types::{Claim, MAX_CLAIMS, NONE_ID, sector};

/// Task-to-task legs: straight distance times this (streets are not straight lines).
pub const DETOUR: f64 = 1.3;
/// Beliefs this many ticks older than their relays explain are dropped.
pub const BELIEF_MAX_AGE: u64 = 15;

/// The name of a plan item: (task id, [`sector`]; [`sector::NONE`] for a whole task).
pub type Item = (u32, u8);

/// A plan item as CBBA scores it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CbbaTask {
    pub id: u32,
    /// The patrol sector ([`sector::NONE`] for a point task).
    pub sector: u8,
    /// Urgency (a sector's share of its area's) × this agent's capability (0 = cannot serve).
    pub value: f64,
    /// Where it is (a sector: its open cell nearest the agent).
    pub pos: [f64; 2],
    /// Seconds for this agent to reach it now (geodesic).
    pub reach_s: f64,
}

impl CbbaTask {
    /// A point task (the whole task).
    pub fn point(id: u32, value: f64, pos: [f64; 2], reach_s: f64) -> Self {
        Self { id, sector: sector::NONE, value, pos, reach_s }
    }

    /// Its name.
    pub fn item(&self) -> Item {
        (self.id, self.sector)
    }
}

/// One winning-bid belief.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Belief {
    pub winner: u32,
    pub bid: f64,
    pub tick: u64,
    /// Relays since the winner made it.
    pub hops: u8,
}

/// One agent's CBBA state.
#[derive(Clone, Debug, PartialEq)]
pub struct Cbba {
    pub params: CbbaParams,
    pub bundle: Vec<Item>,
    pub beliefs: BTreeMap<Item, Belief>,
    /// Ticks one link takes: `1 + latency_ticks`.
    pub link_ticks: u64,
}

impl Default for Cbba {
    fn default() -> Self {
        Self::new(CbbaParams::default(), 1)
    }
}

impl Belief {
    /// Still worth keeping at `tick`: at most [`BELIEF_MAX_AGE`] ticks older than its
    /// `hops + 1` links of `link_ticks` explain.
    fn fresh(&self, tick: u64, link_ticks: u64) -> bool {
        let explained = (u64::from(self.hops) + 1).saturating_mul(link_ticks);
        self.tick <= tick && tick - self.tick <= explained.saturating_add(BELIEF_MAX_AGE)
    }
}

fn beats(a: &Belief, b: &Belief) -> bool {
    a.bid > b.bid || (a.bid == b.bid && a.winner < b.winner)
}

impl Cbba {
    /// An agent with no bundle and no beliefs, bidding with `params` over links of
    /// `link_ticks` ticks (`1 + latency_ticks`).
    pub fn new(params: CbbaParams, link_ticks: u64) -> Self {
        Self { params, bundle: Vec::new(), beliefs: BTreeMap::new(), link_ticks: link_ticks.max(1) }
    }

    /// Path score of visiting `order` (indices into `tasks`) at `speed`.
    fn path_score(&self, tasks: &[CbbaTask], order: &[usize], speed: f64) -> f64 {
        let mut t = 0.0;
        let mut score = 0.0;
        let mut at: Option<[f64; 2]> = None;
        for &k in order {
            let task = &tasks[k];
            t += match at {
                None => task.reach_s,
                Some(p) => ((p[0] - task.pos[0]).hypot(p[1] - task.pos[1]) * DETOUR) / speed.max(0.1),
            };
            score += task.value * self.params.discount_per_s.powf(t);
            at = Some(task.pos);
        }
        score
    }

    /// One CBBA round at `tick` for agent `me`: consensus with the neighbours' claims, then
    /// bundle building over `tasks`. Returns the claims to publish (own bundle first).
    pub fn step(&mut self, me: u32, tick: u64, speed: f64, tasks: &[CbbaTask], heard: &[&[Claim]]) -> Vec<Claim> {
        let live: Vec<Item> = tasks.iter().map(CbbaTask::item).collect();
        self.bundle.retain(|j| live.contains(j));
        let link = self.link_ticks;
        self.beliefs.retain(|j, b| live.contains(j) && (b.winner == me || b.fresh(tick, link)));
        // Our own beliefs are refreshed for what is still in the bundle, dropped otherwise.
        let bundle = self.bundle.clone();
        self.beliefs.retain(|j, b| b.winner != me || bundle.contains(j));

        // Consensus.
        for claims in heard {
            for c in *claims {
                let theirs = Belief { winner: c.holder, bid: -c.dist, tick: c.tick, hops: c.hops };
                if c.task == NONE_ID || c.holder == me || !c.dist.is_finite() || !theirs.fresh(tick, link) {
                    continue;
                }
                let item = (c.task, c.sector);
                if !live.contains(&item) {
                    continue;
                }
                let adopt = match self.beliefs.get(&item) {
                    None => true,
                    Some(mine) if mine.winner == theirs.winner => theirs.tick > mine.tick,
                    Some(mine) => beats(&theirs, mine),
                };
                if adopt {
                    self.beliefs.insert(item, theirs);
                    if let Some(q) = self.bundle.iter().position(|j| *j == item) {
                        for released in self.bundle.split_off(q) {
                            if released != item {
                                self.beliefs.remove(&released);
                            }
                        }
                    }
                }
            }
        }

        // Bundle building: append the item with the best marginal score we can win.
        let index_of = |item: Item| tasks.iter().position(|t| t.item() == item);
        let mut order: Vec<usize> = self.bundle.iter().filter_map(|j| index_of(*j)).collect();
        while order.len() < self.params.bundle_len as usize {
            let base = self.path_score(tasks, &order, speed);
            let mut best: Option<(f64, usize, usize)> = None;
            for (k, task) in tasks.iter().enumerate() {
                if task.value <= 0.0 || order.contains(&k) || !task.reach_s.is_finite() {
                    continue;
                }
                for pos in 0..=order.len() {
                    let mut trial = order.clone();
                    trial.insert(pos, k);
                    let gain = self.path_score(tasks, &trial, speed) - base;
                    let mine = Belief { winner: me, bid: gain, tick, hops: 0 };
                    let can_win = self.beliefs.get(&task.item()).is_none_or(|b| b.winner == me || beats(&mine, b));
                    if gain > 0.0 && can_win && best.is_none_or(|(g, _, _)| gain > g) {
                        best = Some((gain, k, pos));
                    }
                }
            }
            let Some((gain, k, pos)) = best else { break };
            order.insert(pos, k);
            self.beliefs.insert(tasks[k].item(), Belief { winner: me, bid: gain, tick, hops: 0 });
        }
        self.bundle = order.iter().map(|&k| tasks[k].item()).collect();
        for j in &self.bundle {
            if let Some(b) = self.beliefs.get_mut(j) {
                b.tick = tick;
            }
        }
        self.claims(me, tick)
    }

    /// The claims to publish: own bundle first, then a window rotating by `tick` over what
    /// we believe of the others' bids (at most [`MAX_CLAIMS`] in all).
    fn claims(&self, me: u32, tick: u64) -> Vec<Claim> {
        let claim = |(task, sector): Item, b: &Belief| Claim {
            task,
            holder: b.winner,
            tick: b.tick,
            dist: -b.bid,
            sector,
            // Our own bids go out fresh; what we relay goes one hop further.
            hops: if b.winner == me { 0 } else { b.hops.saturating_add(1) },
            ..Claim::EMPTY
        };
        let mut out: Vec<Claim> =
            self.bundle.iter().filter_map(|j| self.beliefs.get(j).map(|b| claim(*j, b))).take(MAX_CLAIMS).collect();
        let others: Vec<(&Item, &Belief)> = self.beliefs.iter().filter(|(_, b)| b.winner != me).collect();
        let room = MAX_CLAIMS - out.len();
        let start = if others.len() > room { (tick as usize).wrapping_mul(room.max(1)) % others.len() } else { 0 };
        out.extend(others.iter().cycle().skip(start).take(room.min(others.len())).map(|(j, b)| claim(**j, b)));
        out
    }

    /// The item to fly to now (the first of the bundle).
    pub fn current(&self) -> Option<Item> {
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
        let tasks: Vec<CbbaTask> = (0..m)
            .map(|j| {
                CbbaTask::point(j as u32, rng.range(0.25, 1.0), [rng.range(0.0, 1000.0), rng.range(0.0, 1000.0)], 0.0)
            })
            .collect();
        auction(&agents, &tasks, rounds, |i, k| k + 1 == i || i + 1 == k)
    }

    /// Agents at `agents` bid on `tasks` (each one's `reach_s` the straight distance at
    /// 10 m/s) for `rounds` rounds, agent i hearing agent k when `hears(i, k)`.
    fn auction(
        agents: &[[f64; 2]],
        tasks: &[CbbaTask],
        rounds: u64,
        hears: impl Fn(usize, usize) -> bool,
    ) -> Vec<Cbba> {
        let n = agents.len();
        let mut sut: Vec<Cbba> = vec![Cbba::default(); n];
        let mut published: Vec<Vec<Claim>> = vec![Vec::new(); n];
        for tick in 1..=rounds {
            let mut next = Vec::with_capacity(n);
            for i in 0..n {
                let view: Vec<CbbaTask> = tasks
                    .iter()
                    .map(|t| CbbaTask {
                        reach_s: (agents[i][0] - t.pos[0]).hypot(agents[i][1] - t.pos[1]) / 10.0,
                        ..*t
                    })
                    .collect();
                let heard: Vec<&[Claim]> =
                    (0..n).filter(|&k| k != i && hears(i, k)).map(|k| published[k].as_slice()).collect();
                next.push(sut[i].step(i as u32, tick, 10.0, &view, &heard));
            }
            published = next;
        }
        sut
    }

    /// No item is in two bundles; returns how many items the bundles hold.
    fn assert_no_item_in_two_bundles(sut: &[Cbba], context: &str) -> usize {
        let mut held: Vec<Item> = sut.iter().flat_map(|a| a.bundle.clone()).collect();
        let total = held.len();
        held.sort_unstable();
        held.dedup();
        let bundles: Vec<&Vec<Item>> = sut.iter().map(|a| &a.bundle).collect();
        assert_eq!(held.len(), total, "{context}: an item is in two bundles: {bundles:?}");
        total
    }

    #[test]
    fn cbba_gives_the_sectors_of_one_area_to_different_agents() {
        // One patrol area (task 9) open in four sectors at its corners, worth 1/4 of its
        // urgency each, and four agents, one near each corner.
        let corners = [[100.0, 100.0], [400.0, 100.0], [100.0, 400.0], [400.0, 400.0]];
        let tasks: Vec<CbbaTask> = [0u8, 3, 12, 15]
            .iter()
            .zip(corners)
            .map(|(s, pos)| CbbaTask { sector: *s, ..CbbaTask::point(9, 0.25, pos, 0.0) })
            .collect();
        let agents = [[80.0, 420.0], [120.0, 90.0], [410.0, 380.0], [390.0, 120.0]];
        let sut = auction(&agents, &tasks, 40, |_, _| true);
        let first: Vec<Option<Item>> = sut.iter().map(Cbba::current).collect();
        assert_eq!(first, vec![Some((9, 12)), Some((9, 0)), Some((9, 15)), Some((9, 3))], "each agent its corner");
        assert_no_item_in_two_bundles(&sut, "sectors");
    }

    #[test]
    fn beyond_the_claims_capacity_every_winning_bid_is_relayed_in_turn() {
        let mut sut = Cbba::default();
        for j in 0..(2 * MAX_CLAIMS as u32) {
            sut.beliefs.insert((j, sector::NONE), Belief { winner: 1, bid: 1.0, tick: 5, hops: 0 });
        }
        let mut relayed = std::collections::BTreeSet::new();
        for tick in 5..9 {
            let out = sut.claims(0, tick);
            assert_eq!(out.len(), MAX_CLAIMS);
            relayed.extend(out.iter().map(|c| c.task));
        }
        assert_eq!(relayed.len(), 2 * MAX_CLAIMS);
    }

    #[test]
    fn cbba_reaches_a_conflict_free_assignment_on_random_instances() {
        for seed in 0..20 {
            let sut = simulate(seed, 6, 9, 60);
            let total = assert_no_item_in_two_bundles(&sut, &format!("seed {seed}"));
            assert!(total > 0);
        }
    }

    #[test]
    fn bundles_never_exceed_their_length_and_only_hold_live_tasks() {
        let sut = simulate(3, 4, 20, 30);
        for a in &sut {
            assert!(a.bundle.len() <= a.params.bundle_len as usize);
            assert!(a.bundle.iter().all(|j| j.0 < 20 && j.1 == sector::NONE));
        }
    }

    #[test]
    fn an_outbid_task_and_the_ones_after_it_are_released() {
        let mut sut = Cbba::default();
        let tasks: Vec<CbbaTask> =
            (0..3).map(|j| CbbaTask::point(j, 1.0, [j as f64 * 10.0, 0.0], 1.0 + j as f64)).collect();
        sut.step(5, 1, 10.0, &tasks, &[]);
        assert_eq!(sut.bundle.len(), 3);
        let first = sut.bundle[0];
        let strong = [Claim { task: first.0, holder: 1, tick: 1, dist: -100.0, ..Claim::EMPTY }];
        sut.step(5, 2, 10.0, &tasks, &[&strong]);
        assert!(!sut.bundle.contains(&first));
    }
}
