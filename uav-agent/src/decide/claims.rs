//! CoordField's claims relay, for point tasks: who holds which task, as heard directly or
//! relayed hop by hop, so that a task held by a UAV out of radio range still shows as held.
//!
//! Each [`AgentState`] carries up to [`MAX_CLAIMS`] claims `(task, holder, tick, geodesic
//! dist, expected finish, serving, hops)`: the agent's own claim for its current point target
//! first (`hops` 0), then the freshest relayed claims for other tasks (each with one more
//! hop). A claim by the same holder replaces an older one, and between holders the better
//! claim wins ([`ClaimRule::beats`]).
//!
//! **Under delay** (issue 23; `[field] claim_timing`, the default), the rule follows the
//! asynchronous consensus auctions (Johnson, Ponda, Choi & How, "Asynchronous Decentralized
//! Task Allocation for Dynamic Environments", AIAA Infotech 2011, ACBBA): every piece of
//! information carries the time it was made, a receiver judges it by how much older it is
//! than the links it crossed explain, and conflicts are settled by a value every agent
//! computes alike from the claims themselves, whatever their age.
//! * A claim made at tick `t` and relayed `h` times has crossed `h + 1` links of `1 +
//!   latency_ticks` ticks each, so it is at least `(h + 1)(1 + L)` ticks old when it arrives.
//!   It is stale only once it is [`STALE_AFTER`] ticks older than that (its holder stopped
//!   renewing it): never dropped at a fixed count, so a late radio does not erase every claim.
//! * A contest goes to the **earliest expected finish** (`finish_t`, a sim time the holder
//!   computed: now + distance at top speed + the service it believes left), ties to the lower
//!   holder id. A finish time is absolute and changes little while a UAV flies at its task, so
//!   two agents that hold claims of different ages pick the same winner.
//!
//! Off (`claim_timing = false`), the rule of before: claims older than [`CLAIM_MAX_AGE`]
//! ticks are dropped, and serving beats approaching, then nearer, then the lower id.

use std::collections::BTreeMap;

use ipc_types::{AgentState, Claim, MAX_CLAIMS, NONE_ID, state_flags};

/// The fixed age of the old rule (`claim_timing = false`): relayed claims older than this
/// many ticks are forgotten.
pub const CLAIM_MAX_AGE: u64 = 10;

/// A claim is stale once it is this many ticks older than its relays explain.
pub const STALE_AFTER: u64 = 10;

/// How claims are judged: by the links' delay and the expected finish, or the old way.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClaimRule {
    /// Ticks one link takes: `1 + latency_ticks`.
    pub link_ticks: u64,
    /// `[field] claim_timing`.
    pub timing: bool,
    /// `[field] claim_finish`: under `timing`, contests go to the earliest expected finish
    /// instead of the shorter distance.
    pub finish_order: bool,
}

impl ClaimRule {
    /// Is claim `c` still worth keeping at tick `tick`?
    pub fn fresh(&self, c: &Claim, tick: u64) -> bool {
        let age = tick.saturating_sub(c.tick);
        if c.tick > tick {
            return false;
        }
        if self.timing {
            let explained = (u64::from(c.hops) + 1).saturating_mul(self.link_ticks);
            age <= explained.saturating_add(STALE_AFTER)
        } else {
            age <= CLAIM_MAX_AGE
        }
    }

    /// Does claim `a` beat claim `b` for the same task?
    pub fn beats(&self, a: &Claim, b: &Claim) -> bool {
        if self.timing {
            if a.serving != b.serving {
                return a.serving > b.serving;
            }
            if !self.finish_order {
                if a.dist != b.dist {
                    return a.dist < b.dist;
                }
                return a.holder < b.holder;
            }
            let (fa, fb) = (finish_key(a), finish_key(b));
            if fa != fb {
                return fa < fb;
            }
            return a.holder < b.holder;
        }
        if a.serving != b.serving {
            return a.serving > b.serving;
        }
        if a.dist != b.dist {
            return a.dist < b.dist;
        }
        a.holder < b.holder
    }
}

/// A claim's finish time for comparisons (a non-finite one loses to every finite one).
fn finish_key(c: &Claim) -> f64 {
    if c.finish_t.is_finite() { c.finish_t } else { f64::INFINITY }
}

/// The claims one agent has heard, by task.
#[derive(Debug)]
pub(super) struct ClaimTable {
    /// The agent keeping the table.
    me: u32,
    rule: ClaimRule,
    claims: BTreeMap<u32, Claim>,
    /// This agent's own published claims, newest last: (tick, task, finish_t), as far back as
    /// a claim it hears can be old ([`OWN_HISTORY`] ticks).
    own: std::collections::VecDeque<(u64, u32, f64)>,
}

/// How many ticks of its own claims an agent remembers, to compare a claim it hears with its
/// own of the same tick.
pub const OWN_HISTORY: usize = 512;

impl ClaimTable {
    pub(super) fn new(me: u32, rule: ClaimRule) -> Self {
        Self { me, rule, claims: BTreeMap::new(), own: std::collections::VecDeque::new() }
    }

    /// Fold the claims heard from neighbours into the table; forget stale ones.
    pub(super) fn merge(&mut self, tick: u64, neighbours: &[AgentState]) {
        let (me, rule) = (self.me, self.rule);
        self.claims.retain(|_, c| rule.fresh(c, tick) && c.holder != me);
        for k in neighbours {
            let n = (k.n_claims as usize).min(MAX_CLAIMS);
            for c in &k.claims[..n] {
                if c.holder == me || c.task == NONE_ID || !c.dist.is_finite() || !rule.fresh(c, tick) {
                    continue;
                }
                match self.claims.get(&c.task) {
                    None => {
                        self.claims.insert(c.task, *c);
                    }
                    Some(old) => {
                        let replace = if old.holder == c.holder { c.tick > old.tick } else { rule.beats(c, old) };
                        if replace {
                            self.claims.insert(c.task, *c);
                        }
                    }
                }
            }
        }
    }

    /// Is the task of `mine` held by someone else with a better claim?
    pub(super) fn beaten(&self, mine: &Claim) -> bool {
        self.claims.get(&mine.task).is_some_and(|c| {
            if c.holder == self.me {
                return false;
            }
            if !self.rule.timing || !self.rule.finish_order {
                return self.rule.beats(c, mine);
            }
            // Like with like: the heard claim against this agent's own claim for the task
            // made at the same tick, when it had one (both finish times then carry the same
            // drift); else against its claim now.
            let then = self
                .own
                .binary_search_by(|(t, _, _)| t.cmp(&c.tick))
                .ok()
                .map(|i| self.own[i])
                .filter(|(_, task, _)| *task == mine.task)
                .map_or(*mine, |(tick, _, finish_t)| Claim { tick, finish_t, ..*mine });
            self.rule.beats(c, &then)
        })
    }

    /// Write the claims to publish into `state`: own claim first (when the target is a
    /// point task, expected to be finished at `finish_t`), then the freshest relayed ones,
    /// each one hop further from its holder.
    pub(super) fn publish(&mut self, state: &mut AgentState, tick: u64, target_is_point: bool, finish_t: f64) {
        let mut n = 0;
        // Only the finish order compares against its own past claims.
        if self.rule.timing && self.rule.finish_order && target_is_point && state.target_task != NONE_ID {
            if self.own.back().is_some_and(|(t, _, _)| *t >= tick) {
                self.own.clear();
            }
            self.own.push_back((tick, state.target_task, finish_t));
            if self.own.len() > OWN_HISTORY {
                self.own.pop_front();
            }
        }
        if state.target_task != NONE_ID {
            let serving = u8::from(state.flags & state_flags::SERVING != 0);
            if target_is_point {
                state.claims[0] = Claim {
                    task: state.target_task,
                    holder: self.me,
                    tick,
                    dist: state.target_dist,
                    finish_t,
                    serving,
                    sector: ipc_types::sector::NONE,
                    hops: 0,
                    _pad: [0; 5],
                };
                n = 1;
            }
        }
        let mut rest: Vec<&Claim> = self.claims.values().filter(|c| c.task != state.target_task).collect();
        rest.sort_by(|a, b| b.tick.cmp(&a.tick).then(a.task.cmp(&b.task)));
        for c in rest.into_iter().take(MAX_CLAIMS - n) {
            state.claims[n] = Claim { hops: c.hops.saturating_add(1), ..*c };
            n += 1;
        }
        state.n_claims = n as u32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn claim(holder: u32, tick: u64, finish_t: f64, hops: u8) -> Claim {
        Claim { task: 7, holder, tick, dist: 100.0, finish_t, hops, ..Claim::EMPTY }
    }

    fn state_with(id: u32, claims: &[Claim]) -> AgentState {
        let mut s = AgentState::unwritten(id);
        s.claims[..claims.len()].copy_from_slice(claims);
        s.n_claims = claims.len() as u32;
        s
    }

    #[test]
    fn under_a_late_radio_a_claim_lives_as_long_as_its_relays_explain_and_no_longer_than_that() {
        let sut = ClaimRule { link_ticks: 21, timing: true, finish_order: false };
        assert!(sut.fresh(&claim(1, 100, 0.0, 0), 121), "one link of 21 ticks");
        assert!(sut.fresh(&claim(1, 100, 0.0, 1), 152), "two links and the slack");
        assert!(!sut.fresh(&claim(1, 100, 0.0, 1), 153), "stale: older than its relays explain");
        assert!(!sut.fresh(&claim(1, 200, 0.0, 0), 150), "from the future");
        let old = ClaimRule { link_ticks: 21, timing: false, finish_order: false };
        assert!(!old.fresh(&claim(1, 100, 0.0, 0), 121), "the old rule drops every claim at 21 ticks");
    }

    #[test]
    fn two_agents_holding_states_of_different_ages_pick_the_same_winner_for_a_contested_task() {
        // A flies at the task and will finish at 95 s; B, nearer now but slower to finish (it
        // must serve longer by its belief), at 101 s. Their claims are renewed every tick, and
        // each version's finish time barely moves as they fly.
        let a = |tick: u64| Claim { dist: 300.0 - tick as f64, ..claim(1, tick, 95.0 + 1e-4 * tick as f64, 0) };
        let b = |tick: u64| Claim { dist: 80.0 - 0.1 * tick as f64, ..claim(2, tick, 101.0, 0) };
        for (finish_order, winner) in [(true, 1), (false, 2)] {
            let rule = ClaimRule { link_ticks: 11, timing: true, finish_order };
            // Agent X heard A's claim of tick 200 and B's of tick 180 (B is two hops away);
            // agent Y heard A's of tick 180 and B's of tick 200.
            let mut x = ClaimTable::new(3, rule);
            x.merge(211, &[state_with(1, &[a(200)]), state_with(5, &[Claim { hops: 1, ..b(180) }])]);
            let mut y = ClaimTable::new(4, rule);
            y.merge(211, &[state_with(2, &[b(200)]), state_with(6, &[Claim { hops: 1, ..a(180) }])]);
            assert_eq!(x.claims.len(), 1, "both versions were fresh; one won");
            assert_eq!(x.claims[&7].holder, winner, "finish order {finish_order}");
            assert_eq!(y.claims[&7].holder, winner, "the same winner from claims of different ages");
            // The claimants themselves, each holding the other's claim of 11 ticks ago
            // against its own of now, agree too: exactly one of them defers.
            let mut at_a = ClaimTable::new(1, rule);
            at_a.merge(211, &[state_with(2, &[b(200)])]);
            let mut at_b = ClaimTable::new(2, rule);
            at_b.merge(211, &[state_with(1, &[a(200)])]);
            let (a_defers, b_defers) = (at_a.beaten(&a(211)), at_b.beaten(&b(211)));
            assert!(a_defers != b_defers, "finish order {finish_order}: A defers {a_defers}, B defers {b_defers}");
            assert_eq!(b_defers, winner == 1);
        }
        // Under the old rule both views are too old to count: nobody holds the task.
        let old = ClaimRule { link_ticks: 11, timing: false, finish_order: false };
        assert!(old.beats(&b(200), &a(200)), "nearer wins under the old rule");
        let mut z = ClaimTable::new(3, old);
        z.merge(211, &[state_with(1, &[a(200)])]);
        assert!(z.claims.is_empty(), "11 ticks old: dropped at once by the fixed age");
    }

    #[test]
    fn a_serving_claim_beats_an_approaching_one_whatever_the_order() {
        let serving = Claim { serving: 1, dist: 5.0, ..claim(2, 100, 200.0, 0) };
        let near = Claim { dist: 1.0, ..claim(1, 100, 10.0, 0) };
        for finish_order in [false, true] {
            let rule = ClaimRule { link_ticks: 1, timing: true, finish_order };
            assert!(rule.beats(&serving, &near) && !rule.beats(&near, &serving));
        }
    }

    #[test]
    fn a_relayed_claim_goes_out_one_hop_further_and_the_own_claim_leads() {
        let rule = ClaimRule { link_ticks: 1, timing: true, finish_order: true };
        let mut sut = ClaimTable::new(3, rule);
        sut.merge(10, &[state_with(1, &[Claim { task: 9, ..claim(1, 9, 50.0, 2) }])]);
        let mut st = AgentState::unwritten(3);
        st.target_task = 7;
        st.target_dist = 40.0;
        sut.publish(&mut st, 10, true, 77.0);
        assert_eq!(st.n_claims, 2);
        assert_eq!((st.claims[0].holder, st.claims[0].hops, st.claims[0].finish_t), (3, 0, 77.0));
        assert_eq!((st.claims[1].task, st.claims[1].hops), (9, 3));
        let nan = Claim { finish_t: f64::NAN, ..claim(1, 9, 0.0, 0) };
        assert!(rule.beats(&claim(2, 9, 1e9, 0), &nan), "a finish that is not a number never wins");
    }
}
