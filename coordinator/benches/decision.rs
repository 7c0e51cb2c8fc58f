//! Per-tick decision cost of one agent and per-re-plan cost of each centralized baseline,
//! on the default scenario at t = 200 s (`cargo bench -p coordinator --bench decision`).

use std::sync::Arc;

use citymap::geom::{Vec2, v2};
use citymap::grid::DistanceField;
use citymap::scenario::{Algorithm, Scenario};
use coordinator::commands::parse::BackendName;
use coordinator::instructions::resolve_instructions;
use coordinator::planner::telemetry::Telemetry;
use coordinator::planner::{Planner, allocator_for};
use ipc_types::{AgentSlice, AgentState, TickMsg};
use uav_agent::decide::{Agent, Observation, heard_states};
use world::sim::{self, Env};

/// What UAV `i` is told at the current tick: its slice, and the states of `prev` delivered.
fn told(state: &sim::WorldState, env: &Env, prev: &[AgentState], tick: u64, i: usize) -> (AgentSlice, Vec<AgentState>) {
    let mut slice = AgentSlice::unwritten(i as u32);
    sim::fill_slice(state, env, i as u32, &[], &mut slice);
    let nb =
        heard_states(slice.heard().iter().filter_map(|h| prev.get(h.id as usize)), i as u32, tick, &env.scenario.radio);
    (slice, nb)
}

/// The default episode run in process up to `until_s`: the scenario, the world, the tick
/// then, the agents' last states, the agents, and the ground station's telemetry (every
/// state of the last tick heard, as if the station reached everyone).
fn episode_at(until_s: f64) -> (Scenario, Env, sim::WorldState, Box<TickMsg>, Vec<AgentState>, Vec<Agent>, Telemetry) {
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
        let mut next = Vec::with_capacity(n);
        for (i, a) in agents.iter_mut().enumerate() {
            let (slice, nb) = told(&state, &env, &prev, msg.tick, i);
            let obs = Observation {
                tick: msg.tick,
                sim_time: msg.sim_time,
                dt: msg.dt,
                me: slice.me,
                tasks: msg.live_tasks(),
                sightings: slice.sightings(),
                neighbours: &nb,
                assignment: None,
            };
            let d = a.decide(&obs);
            next.push(d.state);
            cmds[i] = Some(v2(d.command.vel[0], d.command.vel[1]));
        }
        let up: Vec<(u32, Vec<u32>)> =
            next.iter().map(|s| (s.id, s.reports[..s.n_reports as usize].to_vec())).collect();
        sim::send_uplink(&mut state, &env, up.iter().map(|(id, r)| (*id, r.as_slice())));
        prev = next;
        sim::step(&mut state, &env, &cmds);
    }
    sim::fill_tick(&state, &env, false, &mut msg);
    let mut telemetry = Telemetry::new(&sc);
    telemetry.hear(msg.live_tasks(), &prev);
    (sc, env, state, msg, prev, agents, telemetry)
}

fn main() {
    divan::main();
}

#[divan::bench(sample_count = 200)]
fn coordfield_agent_decision(bencher: divan::Bencher) {
    let (_sc, env, state, msg, prev, mut agents, _telemetry) = episode_at(200.0);
    let tasks = msg.live_tasks().to_vec();
    let (slice, nb) = told(&state, &env, &prev, msg.tick, 0);
    let (me, sightings) = (slice.me, slice.sightings().to_vec());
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
    let (_sc, env, state, _msg, _prev, _agents, _telemetry) = episode_at(1.0);
    let p = state.uavs[0].pos;
    bencher.bench_local(|| divan::black_box(DistanceField::compute(&env.city.grid, p)));
}

#[divan::bench(args = ["astar", "hungarian", "aco", "gwo", "woa"], sample_count = 30)]
fn centralized_replan(bencher: divan::Bencher, name: &str) {
    let (sc, env, _state, msg, _prev, _agents, telemetry) = episode_at(200.0);
    let algorithm = Algorithm::from_name(name).expect("algorithm");
    let Some(mut alloc) = allocator_for(algorithm, &sc.planner) else { return };
    let mut planner = Planner::new(&sc, Arc::clone(&env.city), allocator_for(algorithm, &sc.planner).expect("alloc"));
    let problem = planner.problem(&msg, &telemetry);
    bencher.bench_local(|| divan::black_box(alloc.assign(&problem)));
}
