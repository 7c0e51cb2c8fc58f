//! The radio as the world simulates it (DESIGN.md §2): which agent hears which neighbour's
//! state, and which states reach the operator's ground station. Both are decided here from the
//! UAVs' *true* positions, never from what a sender says of itself, so a sender that lies about
//! its position reaches nobody beyond its true range; each receiver is then handed the list of
//! states delivered to it (its [`ipc_types::AgentSlice`]) and reads those alone, so the reads
//! grow as N · neighbours, not N².
//!
//! * **Neighbour states.** The state UAV j writes at tick s reaches UAV i at tick
//!   `s + 1 + latency_ticks` when both are in service at s, `|p_j(s) − p_i(s)| ≤
//!   comm_radius_m`, and the seeded loss spares it (`hash_unit(seed, s + 1 + latency, j, i)`,
//!   the draw the agents made themselves before protocol 7). At most [`MAX_HEARD`] senders per
//!   receiver, the nearest first; the rest are counted.
//! * **The uplink.** The state UAV j writes at tick s reaches the ground station at tick
//!   `s + 1 + uplink_latency_ticks` when j is within `station_range_m` of the station at s and
//!   the loss spares it (receiver [`STATION_RECEIVER`]). Its completion reports then remove
//!   their tasks from the broadcast ([`crate::sim`]), and the centralized planner reads it as
//!   telemetry.
//!
//! **Architecture invariant:** pure and seeded: the same episode gives the same deliveries in
//! the world process and in `run_inproc`. Neighbour search is a uniform grid with cells of the
//! radio's range, so a tick costs O(N · neighbours), not O(N²).

use std::collections::VecDeque;

use citymap::geom::Vec2;
use citymap::rng::hash_unit;
use citymap::scenario::{Fade, RadioParams};
use ipc_types::MAX_HEARD;

/// The receiver id the ground station uses in the loss hash of the uplink (no UAV has it).
pub const STATION_RECEIVER: u64 = u64::MAX - 1;

/// The deliveries of the states of one tick, per receiver (CSR: `senders[offsets[i] ..
/// offsets[i + 1]]` reach UAV i, sorted by id).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Deliveries {
    /// The tick the states were written.
    pub sent: u64,
    /// The tick they are heard.
    pub due: u64,
    offsets: Vec<u32>,
    senders: Vec<u32>,
    /// Per receiver: senders in range beyond [`MAX_HEARD`].
    dropped: Vec<u32>,
}

impl Deliveries {
    /// The senders whose states reach UAV `i`, by id.
    pub fn to(&self, i: usize) -> &[u32] {
        match (self.offsets.get(i), self.offsets.get(i + 1)) {
            (Some(&a), Some(&b)) => &self.senders[a as usize..b as usize],
            _ => &[],
        }
    }

    /// Senders in range of UAV `i` that did not fit.
    pub fn dropped_at(&self, i: usize) -> u32 {
        self.dropped.get(i).copied().unwrap_or(0)
    }
}

/// A state that reached the ground station: UAV `id`'s state of tick `sent`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Uplinked {
    pub id: u32,
    pub sent: u64,
}

/// A state on its way up, and the completion reports it carries.
#[derive(Clone, Debug, PartialEq)]
struct InFlight {
    due: u64,
    what: Uplinked,
    reports: Vec<u32>,
}

/// The radio's memory: neighbour deliveries not yet due, the uplink in flight, and what
/// reached the station at the current tick.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Radio {
    /// Each UAV's fade chain for the neighbour links (stepped to each delivery's due tick)
    /// and for the uplink (to each uplink's due tick).
    fades: Vec<Fade>,
    up_fades: Vec<Fade>,
    /// Scratch: which UAVs are faded at the delivery being decided.
    faded: Vec<bool>,
    pending: VecDeque<Deliveries>,
    in_flight: VecDeque<InFlight>,
    /// The states that reached the ground station at the current tick, by id.
    pub arrived: Vec<Uplinked>,
}

impl Radio {
    /// The deliveries heard at tick `tick` (none before the first is due).
    pub fn heard_at(&self, tick: u64) -> Option<&Deliveries> {
        self.pending.iter().find(|d| d.due == tick)
    }

    /// Decide who hears the states of tick `sent`: `pos[i]` is UAV i's true position and
    /// `on[i]` whether it is in service then.
    pub fn deliver(&mut self, radio: &RadioParams, seed: u64, sent: u64, pos: &[Vec2], on: &[bool]) {
        let due = sent + 1 + u64::from(radio.latency_ticks);
        // Deliveries heard at `sent` or before are used up; the oldest one's buffers are reused.
        let mut d = Deliveries::default();
        while self.pending.front().is_some_and(|d| d.due <= sent) {
            if let Some(old) = self.pending.pop_front() {
                d = old;
            }
        }
        d.sent = sent;
        d.due = due;
        self.faded.clear();
        if radio.burst_enter > 0.0 {
            self.fades.resize(pos.len(), Fade::default());
            self.faded.extend(self.fades.iter_mut().enumerate().map(|(i, f)| f.at(radio, seed, i as u64, due)));
        }
        neighbour_deliveries(radio, seed, due, pos, on, &self.faded, &mut d);
        self.pending.push_back(d);
    }

    /// UAV `id` at `pos` wrote its state of tick `sent`, with these completion `reports`: if
    /// the station hears it, it arrives at tick `sent + 1 + uplink_latency_ticks`.
    pub fn send_up(&mut self, radio: &RadioParams, seed: u64, sent: u64, id: u32, pos: Vec2, reports: &[u32]) {
        let due = sent + 1 + u64::from(radio.uplink_latency_ticks);
        let i = id as usize;
        if i >= self.up_fades.len() {
            self.up_fades.resize(i + 1, Fade::default());
        }
        let faded = self.up_fades[i].at(radio, seed, u64::from(id), due);
        if !uplink_heard(radio, seed, due, id, pos, faded) {
            return;
        }
        self.in_flight.push_back(InFlight { due, what: Uplinked { id, sent }, reports: reports.to_vec() });
    }

    /// Tick `tick` begins: the states due by then arrive (into [`Self::arrived`]); returns
    /// their completion reports in arrival order.
    pub fn arrive(&mut self, tick: u64) -> Vec<u32> {
        self.arrived.clear();
        let mut reports = Vec::new();
        // Sent in tick order with one latency, so due ticks never decrease along the queue.
        while self.in_flight.front().is_some_and(|f| f.due <= tick) {
            if let Some(f) = self.in_flight.pop_front() {
                self.arrived.push(f.what);
                reports.extend(f.reports);
            }
        }
        self.arrived.sort_by_key(|a| (a.id, a.sent));
        reports
    }
}

/// Does the ground station hear UAV `id` at `pos`, for an arrival at tick `due`?
/// `faded`: the UAV's radio is in the bad state of the bursty loss then.
pub fn uplink_heard(radio: &RadioParams, seed: u64, due: u64, id: u32, pos: Vec2, faded: bool) -> bool {
    let loss = radio.loss(faded);
    radio.station_reaches([pos.x, pos.y])
        && (loss <= 0.0 || hash_unit(&[seed, due, u64::from(id), STATION_RECEIVER]) >= loss)
}

/// Fill `out` with who hears whom: for every receiver in service, the senders in service
/// within range whose state the loss spares (hash of the arrival tick `due`), the nearest
/// [`MAX_HEARD`], listed by id.
fn neighbour_deliveries(
    radio: &RadioParams,
    seed: u64,
    due: u64,
    pos: &[Vec2],
    on: &[bool],
    faded: &[bool],
    out: &mut Deliveries,
) {
    let n = pos.len();
    let r = radio.comm_radius_m;
    out.offsets.clear();
    out.senders.clear();
    out.dropped.clear();
    out.offsets.push(0);
    let grid = crate::spatial::PointGrid::new(pos, r, |i| on.get(i).copied().unwrap_or(false));
    let mut near: Vec<(f64, u32)> = Vec::new();
    let mut candidates = Vec::new();
    for i in 0..n {
        near.clear();
        if on.get(i).copied().unwrap_or(false) {
            grid.near(pos[i], r, &mut candidates);
            for &j in candidates.iter().filter(|&&j| j != i) {
                let d2 = (pos[j] - pos[i]).norm_squared();
                let fade = faded.get(i).copied().unwrap_or(false) || faded.get(j).copied().unwrap_or(false);
                let loss = radio.loss(fade);
                let lost = loss > 0.0 && hash_unit(&[seed, due, j as u64, i as u64]) < loss;
                if d2 <= r * r && !lost {
                    near.push((d2, j as u32));
                }
            }
        }
        let dropped = near.len().saturating_sub(MAX_HEARD);
        if dropped > 0 {
            near.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            near.truncate(MAX_HEARD);
        }
        near.sort_by_key(|(_, j)| *j);
        out.senders.extend(near.iter().map(|(_, j)| *j));
        out.offsets.push(out.senders.len() as u32);
        out.dropped.push(dropped as u32);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use citymap::geom::v2;

    fn radio(range: f64, latency: u32, loss: f64) -> RadioParams {
        RadioParams { comm_radius_m: range, latency_ticks: latency, packet_loss: loss, ..RadioParams::default() }
    }

    #[test]
    fn a_state_reaches_the_uavs_within_range_after_the_latency_and_no_one_else() {
        let pos = [v2(0.0, 0.0), v2(350.0, 0.0), v2(700.0, 0.0), v2(10.0, 10.0)];
        let mut sut = Radio::default();
        sut.deliver(&radio(400.0, 2, 0.0), 1, 7, &pos, &[true, true, true, false]);
        assert!(sut.heard_at(9).is_none());
        let d = sut.heard_at(10).expect("due at 7 + 1 + 2");
        assert_eq!(d.to(0), [1], "UAV 3 is not in service");
        assert_eq!(d.to(1), [0, 2]);
        assert_eq!(d.to(2), [1]);
        assert!(d.to(3).is_empty(), "a UAV not in service hears nothing");
        assert!(d.to(9).is_empty());
    }

    #[test]
    fn the_grid_finds_exactly_the_pairs_a_full_scan_finds() {
        let mut rng = citymap::rng::Rng::new(5);
        let pos: Vec<Vec2> = (0..300).map(|_| v2(rng.range(-100.0, 2100.0), rng.range(0.0, 2000.0))).collect();
        let on: Vec<bool> = (0..300).map(|i| i % 7 != 0).collect();
        let r = radio(250.0, 0, 0.2);
        let mut sut = Deliveries::default();
        neighbour_deliveries(&r, 3, 11, &pos, &on, &[], &mut sut);
        for i in 0..pos.len() {
            let mut want: Vec<u32> = (0..pos.len())
                .filter(|&j| j != i && on[i] && on[j] && (pos[j] - pos[i]).norm() <= 250.0)
                .filter(|&j| hash_unit(&[3, 11, j as u64, i as u64]) >= 0.2)
                .map(|j| j as u32)
                .collect();
            want.sort_unstable();
            if want.len() > MAX_HEARD {
                want.sort_by(|a, b| {
                    (pos[*a as usize] - pos[i]).norm_squared().total_cmp(&(pos[*b as usize] - pos[i]).norm_squared())
                });
                want.truncate(MAX_HEARD);
                want.sort_unstable();
            }
            assert_eq!(sut.to(i), want.as_slice(), "receiver {i}");
        }
    }

    #[test]
    fn past_capacity_the_nearest_senders_are_heard_and_the_rest_counted() {
        let pos: Vec<Vec2> = (0..100).map(|i| v2(f64::from(i), 0.0)).collect();
        let mut sut = Deliveries::default();
        neighbour_deliveries(&radio(1000.0, 0, 0.0), 1, 1, &pos, &[true; 100], &[], &mut sut);
        assert_eq!(sut.to(0).len(), MAX_HEARD);
        assert_eq!(sut.to(0).last(), Some(&(MAX_HEARD as u32)), "UAVs 1 … 64, the nearest to UAV 0");
        assert_eq!(sut.dropped_at(0), 99 - MAX_HEARD as u32);
    }

    #[test]
    fn the_uplink_hears_only_uavs_within_the_stations_range_after_its_latency() {
        let r = RadioParams {
            station: [0.0, 0.0],
            station_range_m: 600.0,
            uplink_latency_ticks: 5,
            ..RadioParams::default()
        };
        let mut sut = Radio::default();
        sut.send_up(&r, 1, 10, 0, v2(100.0, 0.0), &[7]);
        sut.send_up(&r, 1, 10, 1, v2(900.0, 0.0), &[8]);
        assert!(sut.arrive(15).is_empty());
        assert!(sut.arrived.is_empty());
        assert_eq!(sut.arrive(16), [7]);
        assert_eq!(sut.arrived, [Uplinked { id: 0, sent: 10 }]);
        assert!(sut.arrive(17).is_empty() && sut.arrived.is_empty());
    }

    #[test]
    fn a_bursty_radio_loses_messages_in_runs_at_its_mean_loss_and_iid_loss_does_not() {
        // Two UAVs 100 m apart, one delivery decided per tick for 20 000 ticks: a
        // Gilbert–Elliott channel (enter 0.05, exit 0.1: bad a third of the time, bursts of
        // ten ticks, loss 0.9 when bad) against i.i.d. loss of the same mean.
        let bursty = RadioParams { burst_enter: 0.05, burst_exit: 0.1, burst_loss: 0.9, ..radio(400.0, 0, 0.0) };
        let iid = radio(400.0, 0, 0.3);
        let pos = [v2(0.0, 0.0), v2(100.0, 0.0)];
        let run = |r: &RadioParams| {
            let mut sut = Radio::default();
            (0..20_000u64)
                .map(|k| {
                    sut.deliver(r, 9, k, &pos, &[true, true]);
                    sut.heard_at(k + 1).is_some_and(|d| d.to(1).is_empty())
                })
                .collect::<Vec<bool>>()
        };
        let stats = |lost: &[bool]| {
            let mean = lost.iter().filter(|l| **l).count() as f64 / lost.len() as f64;
            let pairs = lost.windows(2).filter(|w| w[0]).count() as f64;
            let again = lost.windows(2).filter(|w| w[0] && w[1]).count() as f64 / pairs;
            (mean, again)
        };
        // The two ends fade independently: a link is bad when either is, 1 − (2/3)² = 5/9.
        let want = 0.9 * (1.0 - (2.0f64 / 3.0).powi(2));
        let (mean, again) = stats(&run(&bursty));
        assert!((mean - want).abs() < 0.05, "bursty mean loss {mean}, expected about {want}");
        assert!(again > mean + 0.25, "a loss is followed by another far more often than the mean: {again} vs {mean}");
        let (mean, again) = stats(&run(&iid));
        assert!((mean - 0.3).abs() < 0.02 && (again - 0.3).abs() < 0.03, "i.i.d.: {mean}, {again}");
        assert_eq!(run(&bursty), run(&bursty), "seeded");
    }

    #[test]
    fn a_fade_chain_is_the_same_whoever_steps_it_and_however_often() {
        let r = RadioParams { burst_enter: 0.05, burst_exit: 0.2, ..RadioParams::default() };
        let (mut every, mut sometimes) = (Fade::default(), Fade::default());
        let all: Vec<bool> = (0..3000).map(|t| every.at(&r, 4, 17, t)).collect();
        for t in (0..3000).step_by(37) {
            assert_eq!(sometimes.at(&r, 4, 17, t), all[t as usize], "tick {t}");
        }
        assert!(all.iter().any(|b| *b) && all.iter().any(|b| !*b));
        let off = RadioParams::default();
        assert!(!(0..100).any(|t| Fade::default().at(&off, 4, 17, t)), "no bursts without burst_enter");
    }
}
