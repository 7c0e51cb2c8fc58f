//! The information rule (DESIGN.md §2) and the paper's control, through the agent's public
//! API on hand-made observations: beliefs spread only over the radio graph, hop by hop; the
//! vortex is an offset that never accumulates; a UAV low on charge goes to a pad.

use std::sync::Arc;

use citymap::city::City;
use citymap::geom::{Vec2, v2};
use citymap::scenario::Scenario;
use ipc_types::{AgentState, NONE_ID, TaskWire, UavPose, command_flags, uav_kind, uav_status};
use uav_agent::beliefs::cells_within;
use uav_agent::decide::{Agent, Observation, heard_states};

use super::patrol_area;

/// The built-in scenario with three UAVs (ids 0 and 1 patrol, 2 tracking) and no battery.
fn three_uavs() -> Scenario {
    let mut sc = Scenario::builtin();
    sc.set_uavs(3);
    for f in &mut sc.fleet {
        f.battery_kj = 0.0;
    }
    sc
}

fn pose(id: u32, kind: u8, p: Vec2, v: Vec2) -> UavPose {
    UavPose {
        id,
        kind,
        status: uav_status::ALIVE,
        board: 0,
        flags: 0,
        _pad: 0,
        pos: [p.x, p.y],
        vel: [v.x, v.y],
        charge: 1.0,
    }
}

/// What agent `me` observes at `tick` of `sc`: the tasks, no sightings, `neighbours`.
fn observe<'a>(
    sc: &Scenario,
    tick: u64,
    me: UavPose,
    tasks: &'a [TaskWire],
    neighbours: &'a [AgentState],
) -> Observation<'a> {
    Observation {
        tick,
        sim_time: tick as f64 * sc.tick_s,
        dt: sc.tick_s,
        me,
        tasks,
        sightings: &[],
        neighbours,
        assignment: None,
    }
}

/// `ticks` ticks of the agents `ids` held at `at` (they hear each other through the radio of
/// `sc`: every state ever written is on offer; as the world's radio stage does, range is
/// judged from where the senders truly are, and the agent picks the heard tick), over the one
/// task `task`.
fn hold_and_gossip(sc: &Scenario, ids: &[u32], at: &[Vec2], task: TaskWire, ticks: u64) -> Vec<Agent> {
    let city = Arc::new(City::generate(&sc.city, sc.seed));
    let mut agents: Vec<Agent> = ids.iter().map(|&i| Agent::new(i, sc, Arc::clone(&city)).expect("agent")).collect();
    let kinds: Vec<u8> = ids.iter().map(|&i| sc.uav_types()[i as usize].kind.code()).collect();
    let mut written: Vec<AgentState> = Vec::new();
    for tick in 0..ticks {
        let mut next = Vec::new();
        for (k, agent) in agents.iter_mut().enumerate() {
            let me = pose(ids[k], kinds[k], at[k], Vec2::zeros());
            let in_range = |s: &&AgentState| {
                let j = ids.iter().position(|&i| i == s.id).expect("a known sender");
                (at[j] - at[k]).norm() <= sc.radio.comm_radius_m
            };
            let heard = heard_states(written.iter().filter(in_range), me.id, tick, &sc.radio);
            let tasks = [task];
            next.push(agent.decide(&observe(sc, tick, me, &tasks, &heard)).state);
        }
        written.extend(next);
    }
    agents
}

#[test]
fn a_sweep_reaches_a_uav_out_of_radio_range_only_through_a_relay_in_between() {
    let sc = three_uavs();
    assert_eq!(sc.radio.comm_radius_m, 400.0);
    // On Ash Street (y = 50): A–B and B–C are 350 m apart, A–C 700 m (out of range).
    let (a, b, c) = (v2(100.0, 50.0), v2(450.0, 50.0), v2(800.0, 50.0));
    let task = patrol_area(7, v2(100.0, 150.0));
    let swept_by_a = cells_within(&task, a, sc.fleet[0].sensing_radius);
    assert_ne!(swept_by_a, 0);
    assert_eq!(cells_within(&task, b, 60.0) | cells_within(&task, c, 60.0), 0, "only A can sweep");

    let sut = hold_and_gossip(&sc, &[0, 1, 2], &[a, b, c], task, 3);
    assert_eq!(sut[0].beliefs().get(7).swept, swept_by_a, "A swept them itself");
    assert_eq!(sut[1].beliefs().get(7).swept, swept_by_a, "B heard it from A");
    assert_eq!(sut[2].beliefs().get(7).swept, swept_by_a, "C heard it from B, two hops in two ticks");

    let sut = hold_and_gossip(&sc, &[0, 2], &[a, c], task, 50);
    assert_eq!(sut[1].beliefs().get(7).swept, 0, "without the relay C never learns of A's sweep");
}

/// Issue 24: with `[field] horizon_m`, a UAV keeps, judges and relays beliefs only of the
/// tasks within it, so its work per tick grows with the tasks near it, not with the city's.
#[test]
fn a_uav_keeps_no_belief_of_a_task_beyond_its_horizon() {
    let mut sc = three_uavs();
    let (a, b, c) = (v2(100.0, 50.0), v2(450.0, 50.0), v2(800.0, 50.0));
    let task = patrol_area(7, v2(100.0, 150.0));
    let swept_by_a = cells_within(&task, a, sc.fleet[0].sensing_radius);
    let edge = |p: Vec2| (p - v2(100.0, 150.0)).norm() - task.radius;
    sc.field.horizon_m = 400.0;
    assert!(edge(b) < sc.field.horizon_m && edge(c) > sc.field.horizon_m);
    let sut = hold_and_gossip(&sc, &[0, 1, 2], &[a, b, c], task, 3);
    assert_eq!(sut[1].beliefs().get(7).swept, swept_by_a, "B, within the horizon, heard it from A");
    assert_eq!(sut[2].beliefs().get(7).swept, 0, "C, beyond it, keeps nothing of the area");
}

#[test]
fn gossip_lags_by_the_radios_latency() {
    let mut sc = three_uavs();
    sc.radio.latency_ticks = 5;
    let (a, b) = (v2(100.0, 50.0), v2(450.0, 50.0));
    let task = patrol_area(7, v2(100.0, 150.0));
    let before = hold_and_gossip(&sc, &[0, 2], &[a, b], task, 6);
    assert_eq!(before[1].beliefs().get(7).swept, 0, "A's state of tick 0 arrives at tick 6");
    let after = hold_and_gossip(&sc, &[0, 2], &[a, b], task, 7);
    assert_ne!(after[1].beliefs().get(7).swept, 0);
}

#[test]
fn a_neighbours_vortex_is_an_offset_that_does_not_accumulate_from_tick_to_tick() {
    let mut sc = three_uavs();
    (sc.field.pressure, sc.field.viscosity, sc.field.separation_m) = (false, false, 0.0);
    let city = Arc::new(City::generate(&sc.city, sc.seed));
    let mut sut = Agent::new(0, &sc, Arc::clone(&city)).expect("agent");
    // A free corridor on Ash Street; a neighbour 20 m east with a strong circulation.
    let p = v2(400.0, 50.0);
    let neighbour = AgentState {
        tick: 0,
        flags: 1,
        pos: [420.0, 50.0],
        gamma: 200.0,
        capability_score: 0.6,
        ..AgentState::unwritten(1)
    };
    let theta = uav_agent::field::vortex_velocity(p, v2(420.0, 50.0), 200.0, sc.field.r0);
    assert!(theta.norm() > 0.3 && theta.norm() < 3.0, "{theta:?}");
    let mut v = Vec2::zeros();
    for tick in 1..200u64 {
        let states = [AgentState { tick: tick - 1, ..neighbour }];
        let d = sut.decide(&observe(&sc, tick, pose(0, uav_kind::PATROL, p, v), &[], &states));
        // The UAV follows its setpoint exactly, and is put back where it was.
        v = v2(d.command.vel[0], d.command.vel[1]);
    }
    // Fed back, the offset would grow to θ / (k·dt) = 5 θ; as the paper writes it, it stays θ.
    assert!((v - theta).norm() < 0.02 * theta.norm(), "command {v:?}, vortex velocity {theta:?}");
}

#[test]
fn a_uav_whose_charge_will_not_carry_it_to_its_task_and_back_heads_to_the_nearest_pad_with_capability_zero() {
    let mut sc = Scenario::builtin();
    sc.set_uavs(3);
    let city = Arc::new(City::generate(&sc.city, sc.seed));
    let pads = citymap::charging::pad_positions(&sc.charging, &city);
    let mut sut = Agent::new(0, &sc, Arc::clone(&city)).expect("agent");
    let near_pad = pads[0] + v2(0.0, 0.0);
    let far = patrol_area(3, v2(850.0, 850.0));
    let decide = |sut: &mut Agent, tick: u64, charge: f64| {
        let me = UavPose { charge, ..pose(0, uav_kind::PATROL, near_pad + v2(40.0, 0.0), Vec2::zeros()) };
        sut.decide(&observe(&sc, tick, me, &[far], &[]))
    };
    let first = decide(&mut sut, 0, 1.0);
    assert_eq!(first.state.target_task, 3, "a full battery goes for the task");
    assert_eq!(first.command.flags & command_flags::RETURNING, 0);
    let low = decide(&mut sut, 1, 0.12);
    assert_eq!(low.state.target_task, NONE_ID);
    assert_eq!(v2(low.state.target_pos[0], low.state.target_pos[1]), pads[0], "the nearest pad");
    assert_eq!(low.state.capability, [0.0; 3]);
    assert_eq!(low.state.capability_score, 0.0);
    assert_ne!(low.command.flags & command_flags::RETURNING, 0, "it tells the world (telemetry)");
    // It stays on its way even if its estimate of the trip improves, until swapped.
    assert_ne!(decide(&mut sut, 2, 0.11).command.flags & command_flags::RETURNING, 0);
    let swapped = decide(&mut sut, 3, 1.0);
    assert_eq!(swapped.command.flags & command_flags::RETURNING, 0);
    assert_eq!(swapped.state.target_task, 3);
}

/// One UAV on Ash Street (y = 50), half-way between the last two open cells of a patrol
/// area, 160 m apart on the same street, so that their pulls nearly cancel: the execution
/// layer must take it to one and then the other (issue 14, item 3), not leave it sitting
/// between them. It follows its setpoint exactly. (Before the commitment it oscillated
/// about the middle, ±16 m, for the whole minute.)
#[test]
fn a_single_uav_between_the_last_two_cells_of_an_area_finishes_both() {
    let mut sc = three_uavs();
    sc.field.separation_m = 0.0;
    // It must come within 25 m of a cell's centre to sweep it.
    sc.fleet[0].sensing_radius = 25.0;
    let city = Arc::new(City::generate(&sc.city, sc.seed));
    let mut sut = Agent::new(0, &sc, Arc::clone(&city)).expect("agent");
    // Cells of 40 m from (260, 30): bit 1 is centred on (320, 50), bit 5 on (480, 50).
    let cells = (1u64 << 1) | (1u64 << 5);
    let task = TaskWire {
        pos: [400.0, 50.0],
        radius: 100.0,
        sigma: 100.0,
        grid_origin: [260.0, 30.0],
        cell_size: 40.0,
        cells,
        ..patrol_area(9, v2(400.0, 50.0))
    };
    let sensing = sc.fleet[0].sensing_radius;
    let mut p = v2(401.0, 50.0);
    assert_eq!(cells_within(&task, p, sensing), 0, "it starts out of reach of both cells");
    let mut v = Vec2::zeros();
    let mut finished_at = None;
    for tick in 0..600u64 {
        let d = sut.decide(&observe(&sc, tick, pose(0, uav_kind::PATROL, p, v), &[task], &[]));
        v = v2(d.command.vel[0], d.command.vel[1]);
        p += v * sc.tick_s;
        if sut.beliefs().get(9).swept & cells == cells {
            finished_at = Some(tick);
            break;
        }
    }
    let swept = sut.beliefs().get(9).swept & cells;
    assert!(finished_at.is_some(), "after 60 s the UAV at {p:?} has swept {swept:#b} of {cells:#b}");
}

#[test]
fn an_agent_drops_a_task_the_moment_it_believes_it_complete_and_reports_it_though_the_broadcast_still_lists_it() {
    let sc = three_uavs();
    let city = Arc::new(City::generate(&sc.city, sc.seed));
    let mut sut = Agent::new(0, &sc, Arc::clone(&city)).expect("agent");
    let at = v2(400.0, 50.0);
    let inspection = TaskWire {
        id: 5,
        kind: ipc_types::task_kind::INSPECTION,
        pos: [at.x, at.y],
        radius: 30.0,
        sigma: 150.0,
        urgency: 0.8,
        service_s: 1.0,
        deadline: 600.0,
        ..TaskWire::EMPTY
    };
    let mut done_at = None;
    for tick in 0..30u64 {
        // Hovering on the anchor, the broadcast unchanged: only its own sensing tells it.
        let d = sut.decide(&observe(&sc, tick, pose(0, uav_kind::PATROL, at, Vec2::zeros()), &[inspection], &[]));
        let reported = d.state.reports[..d.state.n_reports as usize].contains(&5);
        match done_at {
            None if sut.beliefs().is_done(5) => {
                done_at = Some(tick);
                assert_ne!(d.state.target_task, 5, "tick {tick}: it still goes for a task it believes complete");
                assert!(reported, "tick {tick}: not reported");
            }
            None => {
                assert_eq!(d.state.target_task, 5, "tick {tick}: the only task, not yet done");
                assert!(!reported);
            }
            Some(_) => {
                assert_ne!(d.state.target_task, 5);
                assert!(reported, "it keeps reporting until the broadcast drops it");
            }
        }
    }
    // One second of dwell at 0.1 s per tick: complete on the tenth tick of hovering.
    assert_eq!(done_at, Some(9));
}

/// Issue 24: with `[field] horizon_m`, a task farther than that (its area's edge, in a straight
/// line) is not in the UAV's field, so a large city costs it only the work near it; without,
/// the same far task is its target.
#[test]
fn a_uav_looks_no_farther_than_its_horizon() {
    let mut sc = three_uavs();
    let city = Arc::new(City::generate(&sc.city, sc.seed));
    let at = v2(150.0, 150.0);
    let far = patrol_area(4, v2(800.0, 800.0));
    let edge = (v2(800.0, 800.0) - at).norm() - far.radius;
    let target = |sc: &Scenario| {
        let mut sut = Agent::new(0, sc, Arc::clone(&city)).expect("agent");
        sut.decide(&observe(sc, 0, pose(0, uav_kind::PATROL, at, Vec2::zeros()), &[far], &[])).state.target_task
    };
    assert_eq!(target(&sc), 4, "the whole city by default");
    sc.field.horizon_m = edge + 1.0;
    assert_eq!(target(&sc), 4, "an area whose edge is within the horizon");
    sc.field.horizon_m = edge - 1.0;
    assert_eq!(target(&sc), NONE_ID, "an area beyond the horizon");
}

/// Issue 24: pads beyond the horizon are not weighed while a nearer one is; with none within
/// it, every pad counts, so a short horizon never strands a UAV low on charge.
#[test]
fn a_uav_low_on_charge_with_no_pad_within_its_horizon_still_heads_to_the_nearest_pad() {
    let mut sc = Scenario::builtin();
    sc.set_uavs(3);
    sc.field.horizon_m = 60.0;
    let city = Arc::new(City::generate(&sc.city, sc.seed));
    let pads = citymap::charging::pad_positions(&sc.charging, &city);
    let mut sut = Agent::new(0, &sc, Arc::clone(&city)).expect("agent");
    // 80 m from the nearest pad, inside an area (so the area is within the horizon).
    let at = pads[0] + v2(80.0, 0.0);
    assert!(pads.iter().all(|q| (*q - at).norm() > sc.field.horizon_m), "no pad within the horizon");
    let task = patrol_area(3, at);
    let me = |charge| UavPose { charge, ..pose(0, uav_kind::PATROL, at, Vec2::zeros()) };
    let full = sut.decide(&observe(&sc, 0, me(1.0), &[task], &[]));
    assert_eq!(full.state.target_task, 3, "a full battery goes for the area");
    let low = sut.decide(&observe(&sc, 1, me(0.05), &[task], &[]));
    assert_ne!(low.command.flags & command_flags::RETURNING, 0, "it goes to charge");
    assert_eq!(v2(low.state.target_pos[0], low.state.target_pos[1]), pads[0], "the nearest pad");
}
