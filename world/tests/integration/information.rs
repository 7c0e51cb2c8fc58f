//! The information rule (DESIGN.md §2) as the world keeps it: what the tick (the operator's
//! broadcast), each agent's slice and the ground station's telemetry carry, and what they
//! must not. Each test fails when the rule is broken (the mutations that were tried are named
//! in the CHANGELOG's protocol 7 entry).

use citymap::geom::{Vec2, v2};
use citymap::scenario::{Target, TaskType};
use ipc_types::{AgentSlice, StationMsg, TickMsg};
use world::sim::{self, Env, WorldState};
use world::task::Status;

use crate::sim::{loneliest_intersection, place, quiet_scenario, release, spec, start, step_hovering};

/// Every UAV's slice of the current tick.
fn slices(state: &WorldState, env: &Env) -> Vec<AgentSlice> {
    (0..state.uavs.len() as u32)
        .map(|id| {
            let mut s = AgentSlice::unwritten(id);
            assert!(sim::fill_slice(state, env, id, &[], &mut s));
            s
        })
        .collect()
}

fn tick_of(state: &WorldState, env: &Env) -> Box<TickMsg> {
    let mut msg = Box::new(TickMsg::EMPTY);
    sim::fill_tick(state, env, false, &mut msg);
    msg
}

#[test]
fn two_worlds_that_differ_only_in_service_and_in_where_a_target_truly_is_publish_the_same_tick_and_slices() {
    let (env, mut state) = start(quiet_scenario(4));
    let far = loneliest_intersection(&state, &env.city);
    let patrol = release(&mut state, &env, &spec(TaskType::Patrol, Target::Area, far, 200.0, 300.0, 0.0));
    let inspect = release(&mut state, &env, &spec(TaskType::Inspection, Target::Point, far, 30.0, 300.0, 30.0));
    let vehicle = state.traffic.vehicles.iter().map(|v| v.pos).max_by(|a, b| {
        let d = |p: &Vec2| state.uavs.iter().map(|u| (u.pos - p).norm()).fold(f64::INFINITY, f64::min);
        d(a).total_cmp(&d(b))
    });
    let track = release(
        &mut state,
        &env,
        &spec(TaskType::Tracking, Target::Vehicle, vehicle.expect("a vehicle"), 50.0, 300.0, 60.0),
    );
    for _ in 0..20 {
        step_hovering(&mut state, &env);
    }
    let mut served = state.clone();
    // The same world, except that somebody swept half the area, inspected for 20 s, served
    // everything from the start (so the world's service-dependent urgency and σ differ), and
    // the tracked vehicle is truly somewhere else than the ground sensor last reported.
    for (i, t) in served.tasks.iter_mut().enumerate() {
        if let Some(g) = t.patrol.as_mut() {
            g.swept = g.cells & 0x5555_5555_5555_5555;
        }
        if i == inspect {
            t.service_done = 20.0;
        }
        if i == track {
            t.pos += v2(37.0, -21.0);
            t.vel = v2(3.0, 4.0);
            t.service_done = 9.0;
        }
        t.unserved_s = 0.0;
        t.covered = true;
        t.covered_s = 5.0;
        t.first_service_t = Some(1.0);
        t.urgency = t.compute_urgency(&env.scenario.tasks);
        t.sigma *= 3.0;
    }
    assert_ne!(served.tasks[patrol].progress(), state.tasks[patrol].progress());
    assert_ne!(served.tasks[track].pos, state.tasks[track].pos);
    let (sut, other) = (tick_of(&state, &env), tick_of(&served, &env));
    assert_eq!(sut.n_tasks, 3);
    assert_eq!(sut.tasks[..3], other.tasks[..3], "the broadcast tells service or the true target apart");
    let (a, b) = (slices(&state, &env), slices(&served, &env));
    assert!(a.iter().all(|s| s.n_sightings == 0), "no UAV sees the target: sightings may not differ");
    assert_eq!(a, b, "a slice tells service apart");
}

#[test]
fn a_tracking_targets_broadcast_position_changes_only_at_report_ticks_and_is_where_the_target_was_then() {
    let mut sc = quiet_scenario(4);
    sc.tasks.target_report_s = 5.0;
    let (env, mut state) = start(sc);
    let vehicle = state.traffic.vehicles.first().map(|v| v.pos).expect("a vehicle");
    let track = release(&mut state, &env, &spec(TaskType::Tracking, Target::Vehicle, vehicle, 50.0, 300.0, 60.0));
    let tracker = state.uavs.iter().position(|u| u.kind == citymap::scenario::UavType::Tracking).expect("a tracker");
    // The target's true position at each sim time (by tick), and what the broadcast said.
    let mut truth: Vec<(f64, Vec2)> = Vec::new();
    let mut said: Vec<(f64, [f64; 2], f64)> = Vec::new();
    let mut moved = false;
    for _ in 0..300 {
        // The tracker sits on the target every tick (it may serve it, never move it).
        let p = state.tasks[track].pos;
        place(&mut state, tracker, p);
        truth.push((state.t, p));
        moved |= truth.first().is_some_and(|(_, q)| (q - p).norm() > 1.0);
        let msg = tick_of(&state, &env);
        let wire = msg.tasks[..msg.n_tasks as usize].iter().find(|t| t.id == track as u32).expect("broadcast");
        said.push((state.t, wire.pos, wire.reported_at));
        let mine = &slices(&state, &env)[tracker];
        assert_eq!(mine.n_sightings, 1, "at t = {}", state.t);
        assert_eq!(mine.sightings[0].pos, [p.x, p.y], "the tracker sees where the target is now");
        step_hovering(&mut state, &env);
    }
    assert!(moved, "the target must move for the test to mean anything");
    let mut reports = 0;
    for w in said.windows(2) {
        let (prev, now) = (w[0], w[1]);
        if now.2 != prev.2 {
            reports += 1;
        } else {
            assert_eq!(now.1, prev.1, "t = {}: the broadcast position changed without a report", now.0);
        }
    }
    for (t, pos, reported_at) in &said {
        let (_, then) = truth.iter().find(|(tt, _)| (tt - reported_at).abs() < 1e-9).expect("a report time");
        assert_eq!(*pos, [then.x, then.y], "t = {t}: the broadcast is not where the target was at {reported_at}");
    }
    // Ticks at t = 0 … 29.9 s: the release's report, then those of 5, 10, 15, 20 and 25 s.
    assert_eq!(reports, 5, "{reports} reports after the release's");
}

/// The quiet scenario with a ground station in the south-west corner reaching 300 m and an
/// uplink latency of 5 ticks.
fn corner_station_scenario() -> citymap::scenario::Scenario {
    let mut sc = quiet_scenario(3);
    sc.radio.station = [0.0, 0.0];
    sc.radio.station_range_m = 300.0;
    sc.radio.uplink_latency_ticks = 5;
    sc
}

fn broadcast_ids(state: &WorldState, env: &Env) -> Vec<u32> {
    let msg = tick_of(state, env);
    msg.live_tasks().iter().map(|t| t.id).collect()
}

#[test]
fn a_task_completed_out_of_the_stations_reach_stays_broadcast_until_a_report_reaches_the_station() {
    let (env, mut state) = start(corner_station_scenario());
    let far = env.city.nearest_free(v2(800.0, 800.0));
    let near = env.city.nearest_free(v2(100.0, 100.0));
    let task = release(&mut state, &env, &spec(TaskType::Inspection, Target::Point, far, 30.0, 500.0, 3.0)) as u32;
    let inspector = state.uavs.iter().position(|u| u.capability[2] > 0.0).expect("an inspector");
    let relay = (0..state.uavs.len()).find(|&i| i != inspector).expect("another UAV");
    place(&mut state, inspector, far);
    place(&mut state, relay, env.city.nearest_free(far - v2(0.0, 200.0)));
    let mut completed_at = None;
    for _ in 0..200 {
        // The inspector reports the task it believes complete, every tick, from out of range.
        let done = state.tasks[task as usize].status == Status::Completed;
        let reports: &[u32] = if done { &[task] } else { &[] };
        sim::send_uplink(&mut state, &env, [(inspector as u32, reports)]);
        step_hovering(&mut state, &env);
        if done {
            completed_at.get_or_insert(state.tick);
        }
    }
    assert!(completed_at.is_some(), "the inspection was served to completion");
    assert_eq!(state.tasks[task as usize].status, Status::Completed, "the world's truth: done");
    assert!(broadcast_ids(&state, &env).contains(&task), "no report reached the station: still broadcast");
    // A relay flies into the station's range and sends the report it heard.
    place(&mut state, relay, near);
    let sent = state.tick;
    sim::send_uplink(&mut state, &env, [(relay as u32, [task].as_slice())]);
    for _ in 0..5 {
        step_hovering(&mut state, &env);
        assert!(broadcast_ids(&state, &env).contains(&task), "tick {}: before the uplink latency", state.tick);
    }
    step_hovering(&mut state, &env);
    assert_eq!(state.tick, sent + 6);
    assert!(!broadcast_ids(&state, &env).contains(&task), "the report arrived at sent + 1 + 5");
    let summary = sim::summary(&state, &env);
    assert_eq!((summary.tasks_completed, summary.reported_unfinished, summary.reports_never_arrived), (1, 0, 0));
    assert!(summary.report_delay_s > 15.0, "{summary:?}");
}

#[test]
fn a_wrong_report_removes_the_task_all_the_same_and_the_world_counts_it_not_completed() {
    let (env, mut state) = start(corner_station_scenario());
    let far = env.city.nearest_free(v2(800.0, 800.0));
    let task = release(&mut state, &env, &spec(TaskType::Inspection, Target::Point, far, 30.0, 500.0, 30.0)) as u32;
    place(&mut state, 0, env.city.nearest_free(v2(50.0, 50.0)));
    sim::send_uplink(&mut state, &env, [(0, [task].as_slice())]);
    for _ in 0..6 {
        step_hovering(&mut state, &env);
    }
    assert!(!broadcast_ids(&state, &env).contains(&task));
    assert_eq!(state.tasks[task as usize].status, Status::Withdrawn);
    let summary = sim::summary(&state, &env);
    assert_eq!((summary.tasks_completed, summary.reported_unfinished, summary.unfinished_inspection), (0, 1, 1));
}

#[test]
fn the_ground_station_hears_only_uavs_within_its_range_and_only_after_the_uplink_latency() {
    let (env, mut state) = start(corner_station_scenario());
    let mut seen_at: Vec<Vec<Vec2>> = Vec::new();
    let mut heard = std::collections::BTreeSet::new();
    let mut station = Box::new(StationMsg::EMPTY);
    for k in 0..400u64 {
        // Three UAVs fly back and forth across the station's edge, each on its own phase.
        for i in 0..3 {
            let r = 300.0 + 150.0 * ((k as f64) * 0.05 + i as f64 * 2.0).sin();
            let a = 0.3 + 0.4 * i as f64;
            let p = env.city.nearest_free(v2(r * a.cos(), r * a.sin()));
            place(&mut state, i, p);
        }
        seen_at.push(state.uavs.iter().map(|u| u.pos).collect());
        sim::fill_station(&state, &[], &mut station);
        for a in station.arrivals() {
            assert_eq!(a.tick + 1 + 5, state.tick, "arrived after the uplink latency");
            let p = seen_at[a.tick as usize][a.id as usize];
            assert!(env.scenario.radio.station_reaches([p.x, p.y]), "UAV {} was out of range at {}", a.id, a.tick);
            heard.insert(a.id);
        }
        let in_range_due = k.checked_sub(6).map(|s| {
            let seen = &seen_at[s as usize];
            (0..3).filter(|&i| env.scenario.radio.station_reaches([seen[i].x, seen[i].y])).count()
        });
        if let Some(n) = in_range_due {
            assert_eq!(station.arrivals().len(), n, "tick {k}: every state sent in range arrives (no loss)");
        }
        let ids: Vec<u32> = (0..3).collect();
        sim::send_uplink(&mut state, &env, ids.iter().map(|i| (*i, [].as_slice())));
        step_hovering(&mut state, &env);
    }
    assert_eq!(heard.len(), 3, "every UAV crossed into range some time");
}

#[test]
fn each_agents_slice_names_the_neighbours_within_radio_range_of_its_true_position_after_the_latency() {
    let mut sc = quiet_scenario(4);
    sc.radio.comm_radius_m = 400.0;
    sc.radio.latency_ticks = 3;
    let (env, mut state) = start(sc);
    let at = [v2(100.0, 100.0), v2(400.0, 100.0), v2(700.0, 100.0), v2(100.0, 900.0)];
    for (i, p) in at.iter().enumerate() {
        place(&mut state, i, env.city.nearest_free(*p));
    }
    let truth: Vec<Vec2> = state.uavs.iter().map(|u| u.pos).collect();
    let sent = state.tick;
    for _ in 0..4 {
        step_hovering(&mut state, &env);
        // Everybody moves far away after the send: the radio judged where they were then.
        for i in 0..4 {
            place(&mut state, i, env.city.nearest_free(v2(500.0, 500.0 + 10.0 * i as f64)));
        }
    }
    assert_eq!(state.tick, sent + 4);
    let s = slices(&state, &env);
    for (i, slice) in s.iter().enumerate() {
        assert_eq!(slice.me.id, i as u32);
        assert_eq!(slice.heard_tick, sent);
        let want: Vec<u32> =
            (0..4u32).filter(|&j| j as usize != i && (truth[j as usize] - truth[i]).norm() <= 400.0).collect();
        let got: Vec<u32> = slice.heard().iter().map(|h| h.id).collect();
        assert_eq!(got, want, "UAV {i}");
    }
}
