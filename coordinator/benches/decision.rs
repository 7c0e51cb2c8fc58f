//! Per-tick decision cost of one agent and per-re-plan cost of each centralized baseline,
//! on the default scenario at t = 200 s (`cargo bench -p coordinator --bench decision`).

use std::sync::Arc;

use citymap::geom::{Vec2, v2};
use citymap::grid::DistanceField;
use citymap::scenario::{Algorithm, Scenario};
use coordinator::commands::parse::BackendName;
use coordinator::instructions::resolve_instructions;
use coordinator::planner::{Planner, allocator_for};
use ipc_types::{AgentState, MAX_TASKS, TickMsg};
use uav_agent::decide::{Agent, Observation, select_neighbours};
use world::sim::{self, Env};

/// The default scenario, its instructions parsed, run with CoordField agents to `until_s`.
/// The default episode run in process up to `until_s`: the scenario, the world, the tick then,
/// the agents' last states, the agents, and the ground station's view.
fn episode_at(until_s: f64) -> (Scenario, Env, Box<TickMsg>, Vec<AgentState>, Vec<Agent>, Box<ipc_types::StationMsg>) {
    let mut sc = Scenario::builtin();
    let specs = resolve_instructions(&mut sc, &[], BackendName::Embedded).expect("the built-in instructions parse");
    let env = Env::new(sc.clone());
    let mut state = sim::init(&env);
    sim::queue_specs(&mut state, specs);
    let n = state.uavs.len();
    let mut agents: Vec<Agent> =
        (0..n as u32).map(|i| Agent::new(i, &sc, Arc::clone(&env.city)).expect("agent")).collect();
    let mut msg = Box::new(TickMsg::EMPTY);
    let mut prev: Vec<AgentState> = Vec::new();
    let mut cmds: Vec<Option<Vec2>> = vec![None; n];
    while state.t < until_s {
        sim::fill_tick(&state, &env, false, &mut msg);
        let tasks = &msg.tasks[..(msg.n_tasks as usize).min(MAX_TASKS)];
        let mut next = Vec::with_capacity(n);
        for (i, a) in agents.iter_mut().enumerate() {
            let me = msg.uavs[i];
            let nb = select_neighbours(prev.iter(), &me, msg.tick, &sc.radio, sc.seed);
            let obs = Observation {
                tick: msg.tick,
                sim_time: msg.sim_time,
                dt: msg.dt,
                me,
                tasks,
                sightings: msg.sightings_of(me.id),
                neighbours: &nb,
                assignment: None,
            };
            let d = a.decide(&obs);
            next.push(d.state);
            cmds[i] = Some(v2(d.command.vel[0], d.command.vel[1]));
        }
        prev = next;
        sim::step(&mut state, &env, &cmds);
    }
    sim::fill_tick(&state, &env, false, &mut msg);
    let mut station = Box::new(ipc_types::StationMsg::EMPTY);
    sim::fill_station(&state, &mut station);
    (sc, env, msg, prev, agents, station)
}

fn main() {
    divan::main();
}

#[divan::bench(sample_count = 200)]
fn coordfield_agent_decision(bencher: divan::Bencher) {
    let (sc, _env, msg, prev, mut agents, _station) = episode_at(200.0);
    let tasks = msg.tasks[..(msg.n_tasks as usize).min(MAX_TASKS)].to_vec();
    let me = msg.uavs[0];
    let nb = select_neighbours(prev.iter(), &me, msg.tick, &sc.radio, sc.seed);
    let sightings = msg.sightings_of(me.id).to_vec();
    let agent = &mut agents[0];
    bencher.bench_local(|| {
        let obs = Observation {
            tick: msg.tick,
            sim_time: msg.sim_time,
            dt: msg.dt,
            me,
            tasks: &tasks,
            sightings: &sightings,
            neighbours: &nb,
            assignment: None,
        };
        divan::black_box(agent.decide(&obs))
    });
}

#[divan::bench(sample_count = 100)]
fn geodesic_distance_field(bencher: divan::Bencher) {
    let (_sc, env, msg, _prev, _agents, _station) = episode_at(1.0);
    let p = v2(msg.uavs[0].pos[0], msg.uavs[0].pos[1]);
    bencher.bench_local(|| divan::black_box(DistanceField::compute(&env.city.grid, p)));
}

#[divan::bench(args = ["astar", "hungarian", "aco", "gwo", "woa"], sample_count = 30)]
fn centralized_replan(bencher: divan::Bencher, name: &str) {
    let (sc, env, msg, _prev, _agents, station) = episode_at(200.0);
    let algorithm = Algorithm::from_name(name).expect("algorithm");
    let Some(mut alloc) = allocator_for(algorithm, &sc.planner) else { return };
    let mut planner = Planner::new(&sc, Arc::clone(&env.city), allocator_for(algorithm, &sc.planner).expect("alloc"));
    let problem = planner.problem(&msg, &station);
    bencher.bench_local(|| divan::black_box(alloc.assign(&problem)));
}
