//! The agent's decision through its public API, in a real world episode (`world::sim`) and
//! on hand-made observations: limits, walls, far tasks, workload claims, neighbour
//! selection and purity.

use std::sync::Arc;

use citymap::city::City;
use citymap::geom::{Vec2, finite, v2};
use citymap::rng::Rng;
use citymap::scenario::{RadioParams, Scenario, Target, TaskSpec, TaskType};
use ipc_types::{
    AgentSlice, AgentState, MAX_REPORTS, NONE_ID, PROTOCOL_VERSION, TickMsg, UavPose, state_flags, task_kind,
    uav_status,
};
use test_support::{quiet_scenario, short_scenario};
use uav_agent::decide::{Agent, Decision, Observation, heard_states};
use uav_agent::execute::{Limits, predict, safe_setpoint};
use uav_agent::field;
use world::sim::{self, Env, WorldState};
use world::task::Origin;

// ---- helpers ----------------------------------------------------------------------------

/// A world episode with one agent per UAV, stepped in lockstep like `run --mode inproc`.
struct Harness {
    env: Env,
    state: WorldState,
    agents: Vec<Agent>,
    prev: Vec<AgentState>,
    msg: Box<TickMsg>,
}

impl Harness {
    fn new(sc: Scenario) -> Self {
        let env = Env::new(sc);
        let mut state = sim::init(&env);
        sim::queue_specs(&mut state, sim::scenario_specs(&env.scenario));
        let agents = (0..state.uavs.len() as u32)
            .map(|i| Agent::new(i, &env.scenario, Arc::clone(&env.city)).expect("fleet entry"))
            .collect();
        Self { env, state, agents, prev: Vec::new(), msg: Box::new(TickMsg::EMPTY) }
    }

    fn release(&mut self, spec: &TaskSpec) -> u32 {
        let before = self.state.tasks.len();
        sim::release_spec(&mut self.state, &self.env, spec, Origin::Instruction(0));
        assert_eq!(self.state.tasks.len(), before + 1, "the spec was not released");
        before as u32
    }

    /// One tick: every agent decides from its own slice (the radio's deliveries of the
    /// previous tick's states; the scenarios here have no radio latency), their states go up
    /// to the ground station, then the world steps on their commands. `each` sees every
    /// agent's observation and decision.
    fn tick(&mut self, mut each: impl FnMut(usize, &Observation<'_>, &Decision)) -> Vec<Decision> {
        sim::fill_tick(&self.state, &self.env, false, &mut self.msg);
        let msg = &*self.msg;
        let sc = &self.env.scenario;
        assert_eq!(sc.radio.latency_ticks, 0, "the harness keeps one tick of states");
        let mut decisions = Vec::with_capacity(self.agents.len());
        for (i, agent) in self.agents.iter_mut().enumerate() {
            let slice = slice_of(&self.state, &self.env, i);
            let neighbours = delivered(&slice, &self.prev, msg.tick, &sc.radio);
            let obs = observation(msg, &slice, &neighbours);
            let d = agent.decide(&obs);
            each(i, &obs, &d);
            decisions.push(d);
        }
        self.prev = decisions.iter().map(|d| d.state).collect();
        let up: Vec<(u32, Vec<u32>)> = self
            .prev
            .iter()
            .filter(|s| s.flags & state_flags::ACTIVE != 0)
            .map(|s| (s.id, s.reports[..(s.n_reports as usize).min(MAX_REPORTS)].to_vec()))
            .collect();
        sim::send_uplink(&mut self.state, &self.env, up.iter().map(|(id, r)| (*id, r.as_slice())));
        let cmds: Vec<Option<Vec2>> = decisions.iter().map(|d| Some(v2(d.command.vel[0], d.command.vel[1]))).collect();
        sim::step(&mut self.state, &self.env, &cmds);
        decisions
    }
}

/// UAV `i`'s own slice of the current tick of `state`.
fn slice_of(state: &WorldState, env: &Env, i: usize) -> AgentSlice {
    let mut slice = AgentSlice::unwritten(i as u32);
    assert!(sim::fill_slice(state, env, i as u32, &[], &mut slice));
    slice
}

/// The states of `prev` (every agent's, by id) that the radio delivered in `slice`.
fn delivered(slice: &AgentSlice, prev: &[AgentState], tick: u64, radio: &RadioParams) -> Vec<AgentState> {
    heard_states(slice.heard().iter().filter_map(|h| prev.get(h.id as usize)), slice.me.id, tick, radio)
}

/// What an agent observes at tick `msg` from its `slice` and the `neighbours` delivered.
fn observation<'a>(msg: &'a TickMsg, slice: &'a AgentSlice, neighbours: &'a [AgentState]) -> Observation<'a> {
    Observation {
        tick: msg.tick,
        sim_time: msg.sim_time,
        dt: msg.dt,
        me: slice.me,
        tasks: msg.live_tasks(),
        sightings: slice.sightings(),
        neighbours,
        assignment: None,
    }
}

fn limits_of(sc: &Scenario, id: usize) -> Limits {
    let f = sc.uav_types()[id];
    Limits { max_speed: f.max_speed, max_accel: f.max_accel, dt: sc.tick_s }
}

fn inspection_at(p: Vec2, deadline_s: f64, service_s: f64) -> TaskSpec {
    TaskSpec {
        kind: TaskType::Inspection,
        target: Target::Point,
        x: p.x,
        y: p.y,
        radius: 20.0,
        weight: 0.5,
        deadline_s: Some(deadline_s),
        service_s: Some(service_s),
        service: None,
    }
}

// ---- limits and walls -------------------------------------------------------------------

#[test]
fn the_command_never_exceeds_the_max_speed_and_never_leads_into_a_building() {
    let mut h = Harness::new(short_scenario());
    let limits: Vec<Limits> = (0..h.agents.len()).map(|i| limits_of(&h.env.scenario, i)).collect();
    let mut commands = 0usize;
    for _ in 0..400 {
        h.tick(|i, obs, d| {
            let c = v2(d.command.vel[0], d.command.vel[1]);
            assert!(finite(c), "tick {}: UAV {i} commands {c:?}", obs.tick);
            assert!(c.norm() <= limits[i].max_speed + 1e-9, "tick {}: UAV {i} commands {} m/s", obs.tick, c.norm());
            assert_eq!((d.command.id, d.command.tick, d.command.version), (i as u32, obs.tick, PROTOCOL_VERSION));
            commands += 1;
        });
        for u in &h.state.uavs {
            assert!(h.env.city.is_free(u.pos), "tick {}: UAV {} inside a building", h.state.tick, u.id);
        }
    }
    let summary = sim::summary(&h.state, &h.env);
    assert_eq!(commands, 400 * 6);
    assert_eq!(summary.building_incursions, 0, "{summary:?}");
    assert_eq!(summary.clamped_commands, 0, "{summary:?}");
    assert_eq!(summary.quarantined_commands, 0, "{summary:?}");
    // Not vacuous: the swarm flew.
    assert!(h.state.metrics.distance_m.iter().all(|d| *d > 20.0), "{:?}", h.state.metrics.distance_m);
}

/// From `(p, v)` a straight full brake stops short of every wall (the filter's invariant).
fn can_brake(city: &City, l: &Limits, p: Vec2, v: Vec2) -> bool {
    let s = v.norm();
    if s < 1e-9 {
        return city.is_free(p);
    }
    let brake = s * s / (2.0 * l.max_accel) + s * l.dt + 1.0;
    city.segment_free(p, p + v * (brake / s))
}

#[test]
fn safe_setpoint_never_returns_a_setpoint_whose_next_step_enters_a_building() {
    let sc = short_scenario();
    let city = City::generate(&sc.city, sc.seed);
    let l = limits_of(&sc, 0);
    let mut rng = Rng::new(2024);
    let mut tested = 0usize;
    let mut into_walls = 0usize;
    while tested < 20_000 {
        // A point just outside a random wall of a random building.
        let b = city.buildings[rng.below(city.buildings.len())];
        let gap = rng.range(0.02, 15.0);
        let (p, wall_normal) = match rng.below(4) {
            0 => (v2(b.x0 - gap, rng.range(b.y0 - 5.0, b.y1 + 5.0)), v2(-1.0, 0.0)),
            1 => (v2(b.x1 + gap, rng.range(b.y0 - 5.0, b.y1 + 5.0)), v2(1.0, 0.0)),
            2 => (v2(rng.range(b.x0 - 5.0, b.x1 + 5.0), b.y0 - gap), v2(0.0, -1.0)),
            _ => (v2(rng.range(b.x0 - 5.0, b.x1 + 5.0), b.y1 + gap), v2(0.0, 1.0)),
        };
        if !city.is_free(p) {
            continue;
        }
        let speed = rng.range(0.0, l.max_speed);
        let angle = rng.range(0.0, std::f64::consts::TAU);
        let v = v2(angle.cos(), angle.sin()) * speed;
        if !can_brake(&city, &l, p, v) {
            // No setpoint can save a state that cannot brake in time: outside the contract.
            continue;
        }
        // Mostly straight into the wall, sometimes anywhere, sometimes beyond the limit.
        let want = match rng.below(3) {
            0 => -wall_normal * rng.range(0.0, 3.0 * l.max_speed),
            1 => (-wall_normal + v2(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0))) * l.max_speed,
            _ => v2(rng.range(-20.0, 20.0), rng.range(-20.0, 20.0)),
        };
        let sut = safe_setpoint(&city, &l, p, v, want);
        assert!(finite(sut) && sut.norm() <= l.max_speed + 1e-9, "p={p:?} v={v:?} want={want:?} -> {sut:?}");
        let v1 = predict(&l, v, sut);
        let p1 = p + v1 * l.dt;
        assert!(city.segment_free(p, p1), "p={p:?} v={v:?} want={want:?} -> {sut:?} steps into a building at {p1:?}");
        // And the next state can still brake, so the guarantee carries over to the next tick.
        assert!(can_brake(&city, &l, p1, v1), "p={p:?} v={v:?} want={want:?} -> {sut:?} leaves no room to brake");
        if want.dot(&wall_normal) < 0.0 {
            into_walls += 1;
        }
        tested += 1;
    }
    assert!(into_walls > 10_000);
}

#[test]
fn a_uav_flown_only_through_safe_setpoint_never_hits_a_wall_whatever_is_wanted() {
    let sc = short_scenario();
    let env = Env::new(sc);
    let mut state = sim::init(&env);
    let limits: Vec<Limits> = (0..state.uavs.len()).map(|i| limits_of(&env.scenario, i)).collect();
    let mut rng = Rng::new(7);
    let mut wants = vec![Vec2::zeros(); state.uavs.len()];
    for tick in 0..1500usize {
        if tick % 15 == 0 {
            for w in wants.iter_mut() {
                *w = v2(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)) * 30.0;
            }
        }
        let cmds: Vec<Option<Vec2>> = state
            .uavs
            .iter()
            .zip(&wants)
            .zip(&limits)
            .map(|((u, w), l)| Some(safe_setpoint(&env.city, l, u.pos, u.vel, *w)))
            .collect();
        sim::step(&mut state, &env, &cmds);
    }
    let summary = sim::summary(&state, &env);
    assert_eq!(summary.building_incursions, 0, "{summary:?}");
    assert!(state.metrics.distance_m.iter().all(|d| *d > 50.0), "{:?}", state.metrics.distance_m);
}

// ---- the field --------------------------------------------------------------------------

#[test]
fn an_agent_far_from_every_task_still_moves_toward_the_task() {
    let mut sc = quiet_scenario(1);
    sc.field.sigma = 10.0;
    sc.field.sigma_diffusion = 0.0;
    let mut h = Harness::new(sc);
    assert_eq!(h.agents.len(), 1);
    let p0 = h.state.uavs[0].pos;
    let far = h
        .env
        .city
        .intersections
        .iter()
        .map(|x| x.pos)
        .min_by(|a, b| ((a - p0).norm() - 600.0).abs().total_cmp(&((b - p0).norm() - 600.0).abs()))
        .expect("intersections");
    let d0 = (far - p0).norm();
    assert!((550.0..=650.0).contains(&d0), "{d0}");
    let task = h.release(&inspection_at(far, 500.0, 100.0));
    let sigma = h.state.tasks[task as usize].sigma;
    // The trap is there: the plain Gaussian potential at the UAV underflows to zero.
    assert_eq!(field::phi_euclidean(p0, &[(far, 0.5, sigma)]), 0.0);
    for _ in 0..150 {
        h.tick(|_, obs, d| {
            if obs.tick > 0 {
                assert_eq!(d.state.target_task, task, "tick {}", obs.tick);
            }
        });
    }
    let d1 = (h.state.tasks[task as usize].pos - h.state.uavs[0].pos).norm();
    assert!(d1 < d0 - 80.0, "from {d0:.0} m to {d1:.0} m in 15 s");
}

fn claim_race(workload: bool) -> (u32, Vec<[u32; 2]>) {
    let mut sc = quiet_scenario(2);
    sc.radio.comm_radius_m = 5000.0;
    sc.field.workload = workload;
    let mut h = Harness::new(sc);
    assert_eq!(h.agents.len(), 2);
    let (a, b) = (h.state.uavs[0].pos, h.state.uavs[1].pos);
    // The intersection nearest the midpoint: both UAVs are a similar way off.
    let mid = (a + b) * 0.5;
    let at = h
        .env
        .city
        .intersections
        .iter()
        .map(|x| x.pos)
        .min_by(|p, q| (p - mid).norm().total_cmp(&(q - mid).norm()))
        .expect("intersections");
    let task = h.release(&inspection_at(at, 900.0, 800.0));
    let mut targets = Vec::new();
    for _ in 0..200 {
        let d = h.tick(|_, _, _| {});
        targets.push([d[0].state.target_task, d[1].state.target_task]);
    }
    (task, targets)
}

#[test]
fn with_workload_only_one_of_two_uavs_keeps_a_single_inspection_as_its_target() {
    let (task, targets) = claim_race(true);
    for (k, t) in targets.iter().enumerate().skip(20) {
        let holders = t.iter().filter(|x| **x == task).count();
        assert_eq!(holders, 1, "tick {k}: targets {t:?}");
        assert!(t.iter().all(|x| *x == task || *x == NONE_ID), "tick {k}: targets {t:?}");
    }
}

#[test]
fn without_workload_both_uavs_go_for_the_single_inspection() {
    let (task, targets) = claim_race(false);
    for (k, t) in targets.iter().enumerate().skip(20) {
        assert_eq!(*t, [task, task], "tick {k}");
    }
}

#[test]
fn an_agent_targets_only_tasks_its_type_can_serve() {
    let mut h = Harness::new(short_scenario());
    let caps: Vec<[f64; 3]> = h.env.scenario.uav_types().iter().map(|f| f.capability.as_array()).collect();
    let mut targeted = 0usize;
    for _ in 0..300 {
        h.tick(|i, obs, d| {
            let t = d.state.target_task;
            if t == NONE_ID {
                return;
            }
            let task = obs.tasks.iter().find(|w| w.id == t).expect("the target is a live task");
            assert!(caps[i][task.kind as usize] > 0.0, "UAV {i} targets a task of kind {}", task.kind);
            targeted += 1;
        });
    }
    assert!(targeted > 0);
}

#[test]
fn a_lost_or_non_finite_uav_gets_a_zero_command_and_an_inactive_state() {
    let sc = short_scenario();
    let env = Env::new(sc);
    let mut sut = Agent::new(0, &env.scenario, Arc::clone(&env.city)).expect("agent 0");
    let p = env.city.intersections[0].pos;
    let task = ipc_types::TaskWire {
        id: 0,
        kind: task_kind::INSPECTION,
        pos: [p.x + 100.0, p.y],
        radius: 30.0,
        sigma: 150.0,
        urgency: 0.5,
        service_s: 30.0,
        // A live task's deadline is ahead of it (one at 0 s would already be past, and an
        // agent under scarcity rules rightly leaves it).
        deadline: 600.0,
        ..ipc_types::TaskWire::EMPTY
    };
    let pose = |status: u8, pos: [f64; 2], vel: [f64; 2]| UavPose {
        id: 0,
        kind: 0,
        status,
        board: 0,
        flags: 0,
        _pad: 0,
        pos,
        vel,
        charge: 1.0,
    };
    let cases = [
        pose(uav_status::LOST, [p.x, p.y], [0.0, 0.0]),
        pose(uav_status::ALIVE, [f64::NAN, p.y], [0.0, 0.0]),
        pose(uav_status::ALIVE, [p.x, p.y], [f64::INFINITY, 0.0]),
    ];
    for (k, me) in cases.into_iter().enumerate() {
        let obs = Observation {
            tick: k as u64,
            sim_time: 0.0,
            dt: 0.1,
            me,
            tasks: &[task],
            sightings: &[],
            neighbours: &[],
            assignment: None,
        };
        let d = sut.decide(&obs);
        assert_eq!(d.command.vel, [0.0, 0.0], "case {k}");
        assert_eq!(d.state.flags & state_flags::ACTIVE, 0, "case {k}");
    }
    // The same agent, healthy again, does fly to the task.
    let obs = Observation {
        tick: 5,
        sim_time: 0.5,
        dt: 0.1,
        me: pose(uav_status::ALIVE, [p.x, p.y], [0.0, 0.0]),
        tasks: &[task],
        sightings: &[],
        neighbours: &[],
        assignment: None,
    };
    let d = sut.decide(&obs);
    assert!(d.command.vel[0] > 0.0, "{:?}", d.command.vel);
    assert_ne!(d.state.flags & state_flags::ACTIVE, 0);
}

// ---- neighbours -------------------------------------------------------------------------

fn neighbour(id: u32, tick: u64, pos: [f64; 2]) -> AgentState {
    AgentState {
        tick,
        flags: state_flags::ACTIVE,
        pos,
        target_pos: pos,
        capability: [1.0, 0.0, 0.8],
        capability_score: 0.6,
        ..AgentState::unwritten(id)
    }
}

/// The default radio with range 400 m and packet loss `loss`.
fn radio(loss: f64) -> RadioParams {
    RadioParams { comm_radius_m: 400.0, packet_loss: loss, ..RadioParams::default() }
}

fn ids(states: &[AgentState]) -> Vec<u32> {
    states.iter().map(|s| s.id).collect()
}

#[test]
fn an_agent_takes_the_delivered_states_of_the_heard_tick_that_are_active_and_not_its_own_whatever_their_position() {
    let me = 0;
    let tick = 10;
    let mut wrong_version = neighbour(6, 9, [510.0, 500.0]);
    wrong_version.version = PROTOCOL_VERSION + 1;
    let mut inactive = neighbour(7, 9, [520.0, 500.0]);
    inactive.flags = 0;
    let candidates = vec![
        neighbour(3, 9, [600.0, 500.0]),        // kept
        neighbour(2, 8, [500.0, 510.0]),        // a tick too old
        neighbour(4, 10, [500.0, 520.0]),       // this tick's: not yet heard
        neighbour(9, u64::MAX, [500.0, 530.0]), // from the far future (no overflow)
        neighbour(0, 9, [500.0, 500.0]),        // itself
        neighbour(5, 9, [500.0, 9000.5]),       // says it is 8.5 km away: the radio delivered it, kept
        wrong_version,
        inactive,
        neighbour(8, 9, [f64::NAN, 500.0]), // nowhere
        neighbour(1, 9, [500.0, 100.5]),    // kept
        neighbour(3, 9, [610.0, 500.0]),    // a duplicate of 3
    ];
    let sut = heard_states(candidates.iter(), me, tick, &radio(0.0));
    assert_eq!(ids(&sut), vec![1, 3, 5], "range is the radio's judgement, from true positions, not the agent's");
    // Nothing is heard at tick 0.
    assert!(heard_states(candidates.iter(), me, 0, &radio(0.0)).is_empty());
}

// ---- the information rule -----------------------------------------------------------------

#[test]
fn scrambling_everything_the_world_holds_about_the_other_uavs_leaves_an_agents_decisions_identical() {
    // On batteries that start between 30 % and full, so that charges differ and matter.
    let mut sc = short_scenario();
    for f in &mut sc.fleet {
        (f.battery_kj, f.drain_j_per_m, f.hover_w, f.start_charge_min) = (90.0, 5.0, 150.0, 0.3);
    }
    let mut h = Harness::new(sc);
    assert!(h.state.uavs.iter().any(|u| (u.charge() - h.state.uavs[0].charge()).abs() > 0.05));
    let n = h.agents.len();
    let mut twins: Vec<Agent> =
        (0..n as u32).map(|i| Agent::new(i, &h.env.scenario, Arc::clone(&h.env.city)).expect("fleet entry")).collect();
    let mut rng = Rng::new(77);
    let mut checked = 0usize;
    for _ in 0..300 {
        let me = (h.state.tick as usize) % n;
        // What agent `me` would be told by a world whose every other UAV is somewhere else,
        // at another speed, charge and status. The radio's deliveries were decided when the
        // states were sent, from where the UAVs truly were: they are the radio's, not the
        // UAVs', and stay.
        let mut scrambled = h.state.clone();
        for u in scrambled.uavs.iter_mut().filter(|u| u.id as usize != me) {
            u.pos = v2(rng.range(0.0, 1000.0), rng.range(0.0, 1000.0));
            u.vel = v2(rng.range(-12.0, 12.0), rng.range(-12.0, 12.0));
            u.charge_j = rng.range(0.0, 1.0) * u.battery_j;
            u.status = [uav_status::ALIVE, uav_status::HOLDING, uav_status::LOST][rng.below(3)];
            u.returning = rng.chance(0.5);
        }
        let mut msg = Box::new(TickMsg::EMPTY);
        sim::fill_tick(&scrambled, &h.env, false, &mut msg);
        let slice = slice_of(&scrambled, &h.env, me);
        let neighbours = delivered(&slice, &h.prev, msg.tick, &h.env.scenario.radio);
        let seen_by_twin = observation(&msg, &slice, &neighbours);
        let sut = twins[me].decide(&seen_by_twin);
        // Every other twin follows its own agent, so that each twin has the same memory.
        h.tick(|i, obs, d| {
            if i == me {
                assert_eq!(sut, *d, "tick {}: UAV {i} decided otherwise in the scrambled world", obs.tick);
                checked += 1;
            } else {
                assert_eq!(twins[i].decide(obs), *d);
            }
        });
    }
    assert_eq!(checked, 300);
}

// ---- purity -----------------------------------------------------------------------------

#[test]
fn the_decision_is_a_pure_function_two_fresh_agents_fed_the_same_observations_decide_alike() {
    let mut h = Harness::new(short_scenario());
    let mut twins: Vec<Agent> = (0..h.agents.len() as u32)
        .map(|i| Agent::new(i, &h.env.scenario, Arc::clone(&h.env.city)).expect("fleet entry"))
        .collect();
    let mut moving = 0usize;
    for _ in 0..250 {
        h.tick(|i, obs, d| {
            let sut = twins[i].decide(obs);
            assert_eq!(sut, *d, "tick {}: UAV {i}", obs.tick);
            if d.command.vel != [0.0, 0.0] {
                moving += 1;
            }
        });
    }
    assert!(moving > 250, "only {moving} non-zero decisions");
}
