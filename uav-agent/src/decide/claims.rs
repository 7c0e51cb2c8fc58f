//! CoordField's claims relay, for point tasks: who holds which task, as heard directly or
//! relayed hop by hop, so that a task held by a UAV out of radio range still shows as held.
//!
//! Each [`AgentState`] carries up to [`MAX_CLAIMS`] claims `(task, holder, tick, geodesic
//! dist, serving)`: the agent's own claim for its current point target first, then the
//! freshest relayed claims for other tasks. On receipt, claims older than
//! [`CLAIM_MAX_AGE`] ticks and claims about oneself are dropped; a claim by the same holder
//! replaces an older one, and between holders the better claim wins ([`claim_beats`]).

use std::collections::BTreeMap;

use ipc_types::{AgentState, Claim, MAX_CLAIMS, NONE_ID, state_flags};

/// Relayed claims older than this many ticks are forgotten.
const CLAIM_MAX_AGE: u64 = 10;

/// Does claim `a` beat claim `b` for the same task? Serving first, then nearer, then lower id.
fn claim_beats(a: &Claim, b: &Claim) -> bool {
    if a.serving != b.serving {
        return a.serving > b.serving;
    }
    if a.dist != b.dist {
        return a.dist < b.dist;
    }
    a.holder < b.holder
}

/// The claims one agent has heard, by task.
#[derive(Debug)]
pub(super) struct ClaimTable {
    /// The agent keeping the table.
    me: u32,
    claims: BTreeMap<u32, Claim>,
}

impl ClaimTable {
    pub(super) fn new(me: u32) -> Self {
        Self { me, claims: BTreeMap::new() }
    }

    /// Fold the claims heard from neighbours into the table; forget stale ones.
    pub(super) fn merge(&mut self, tick: u64, neighbours: &[AgentState]) {
        let me = self.me;
        self.claims.retain(|_, c| c.tick + CLAIM_MAX_AGE >= tick && c.holder != me);
        for k in neighbours {
            let n = (k.n_claims as usize).min(MAX_CLAIMS);
            for c in &k.claims[..n] {
                if c.holder == me || c.task == NONE_ID || c.tick + CLAIM_MAX_AGE < tick || !c.dist.is_finite() {
                    continue;
                }
                match self.claims.get(&c.task) {
                    None => {
                        self.claims.insert(c.task, *c);
                    }
                    Some(old) => {
                        let replace = if old.holder == c.holder { c.tick > old.tick } else { claim_beats(c, old) };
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
        self.claims.get(&mine.task).is_some_and(|c| c.holder != self.me && claim_beats(c, mine))
    }

    /// Write the claims to publish into `state`: own claim first (when the target is a
    /// point task), then the freshest relayed ones.
    pub(super) fn publish(&self, state: &mut AgentState, tick: u64, target_is_point: bool) {
        let mut n = 0;
        if state.target_task != NONE_ID {
            let serving = u8::from(state.flags & state_flags::SERVING != 0);
            if target_is_point {
                state.claims[0] = Claim {
                    task: state.target_task,
                    holder: self.me,
                    tick,
                    dist: state.target_dist,
                    serving,
                    sector: ipc_types::sector::NONE,
                    _pad: [0; 6],
                };
                n = 1;
            }
        }
        let mut rest: Vec<&Claim> = self.claims.values().filter(|c| c.task != state.target_task).collect();
        rest.sort_by(|a, b| b.tick.cmp(&a.tick).then(a.task.cmp(&b.task)));
        for c in rest.into_iter().take(MAX_CLAIMS - n) {
            state.claims[n] = *c;
            n += 1;
        }
        state.n_claims = n as u32;
    }
}
