//! The simulation core through its public API: determinism, walls, command quarantine,
//! kinematic limits, the task lifecycle of DESIGN.md §3 and the staleness policy.

use citymap::city::City;
use citymap::geom::{Vec2, clamp_norm, finite, v2};
use citymap::rng::Rng;
use citymap::scenario::{Scenario, Target, TaskSpec, TaskType};
use ipc_types::uav_status;
use world::sim::{self, Env, WorldState};
use world::task::{Entity, Origin, PatrolGrid, Status};

// ---- helpers ----------------------------------------------------------------------------

/// The tests' short scenario (a minute, six UAVs) on `seed`.
fn short_scenario(seed: u64) -> Scenario {
    Scenario { seed, ..test_support::short_scenario() }
}

/// The shared quiet scenario (only the tasks a test releases), tuned for the task
/// lifecycle and staleness tests: a wider inspection radius, a slower hover, a 90 % patrol
/// sweep, and short hold and lost times.
pub(crate) fn quiet_scenario(n_uavs: usize) -> Scenario {
    let mut sc = test_support::quiet_scenario(n_uavs);
    sc.tasks.inspection_radius = 30.0;
    sc.tasks.hover_speed = 5.0;
    sc.tasks.patrol_coverage = 0.9;
    sc.lockstep.hold_ticks = 5;
    sc.lockstep.lost_after_ticks = 20;
    sc
}

/// A fresh episode of `sc` with the scenario's own instructions queued.
pub(crate) fn start(sc: Scenario) -> (Env, WorldState) {
    let env = Env::new(sc);
    let mut state = sim::init(&env);
    sim::queue_specs(&mut state, sim::scenario_specs(&env.scenario));
    (env, state)
}

/// A simple deterministic controller: every UAV flies toward its nearest live task.
fn toward_nearest_task(state: &WorldState, speed: f64) -> Vec<Option<Vec2>> {
    state
        .uavs
        .iter()
        .map(|u| {
            let nearest = state
                .tasks
                .iter()
                .filter(|t| t.status == Status::Live)
                .map(|t| t.pos - u.pos)
                .min_by(|a, b| a.norm().total_cmp(&b.norm()));
            Some(match nearest {
                Some(d) if d.norm() > 1.0 => d.normalize() * speed,
                _ => Vec2::zeros(),
            })
        })
        .collect()
}

fn hover_all(state: &WorldState) -> Vec<Option<Vec2>> {
    vec![Some(Vec2::zeros()); state.uavs.len()]
}

/// One tick in which every agent commands a hover.
pub(crate) fn step_hovering(state: &mut WorldState, env: &Env) {
    let cmds = hover_all(state);
    sim::step(state, env, &cmds);
}

pub(crate) fn spec(kind: TaskType, target: Target, at: Vec2, radius: f64, deadline_s: f64, service_s: f64) -> TaskSpec {
    TaskSpec {
        kind,
        target,
        x: at.x,
        y: at.y,
        radius,
        weight: 0.5,
        deadline_s: Some(deadline_s),
        service_s: Some(service_s),
        service: None,
    }
}

/// Release `spec` now; the new task's index.
pub(crate) fn release(state: &mut WorldState, env: &Env, spec: &TaskSpec) -> usize {
    let before = state.tasks.len();
    sim::release_spec(state, env, spec, Origin::Instruction(0));
    assert_eq!(state.tasks.len(), before + 1, "the spec was not released");
    before
}

/// The intersection farthest from every UAV.
pub(crate) fn loneliest_intersection(state: &WorldState, city: &City) -> Vec2 {
    city.intersections
        .iter()
        .map(|x| x.pos)
        .max_by(|a, b| {
            let da = state.uavs.iter().map(|u| (u.pos - a).norm()).fold(f64::INFINITY, f64::min);
            let db = state.uavs.iter().map(|u| (u.pos - b).norm()).fold(f64::INFINITY, f64::min);
            da.total_cmp(&db)
        })
        .expect("the city has intersections")
}

/// Put UAV `id` at rest at `p`.
pub(crate) fn place(state: &mut WorldState, id: usize, p: Vec2) {
    state.uavs[id].pos = p;
    state.uavs[id].vel = Vec2::zeros();
    state.uavs[id].last_cmd = Vec2::zeros();
}

/// Run `ticks` ticks of `sc` under the nearest-task controller: the fingerprint of every
/// tick and the final summary.
fn run_episode(sc: Scenario, ticks: usize) -> (Vec<u64>, world::metrics::Summary) {
    let (env, mut state) = start(sc);
    let mut prints = Vec::with_capacity(ticks);
    for _ in 0..ticks {
        let cmds = toward_nearest_task(&state, 8.0);
        sim::step(&mut state, &env, &cmds);
        prints.push(sim::fingerprint(&state));
    }
    (prints, sim::summary(&state, &env))
}

// ---- determinism ------------------------------------------------------------------------

#[test]
fn the_same_seed_and_the_same_commands_give_the_same_episode() {
    let (prints_a, sut_a) = run_episode(short_scenario(7), 300);
    let (prints_b, sut_b) = run_episode(short_scenario(7), 300);
    // The episode is not trivial: tasks appeared and UAVs flew.
    assert!(sut_a.tasks_released > 0, "{sut_a:?}");
    assert!(sut_a.min_separation_m > 0.0, "{sut_a:?}");
    assert_eq!(prints_a, prints_b);
    assert_eq!(sut_a, sut_b);
}

#[test]
fn a_different_seed_gives_a_different_episode() {
    let (prints_a, sut_a) = run_episode(short_scenario(7), 300);
    let (prints_b, sut_b) = run_episode(short_scenario(8), 300);
    assert_ne!(prints_a.last(), prints_b.last());
    assert_ne!(sut_a, sut_b);
}

#[test]
fn a_cloned_state_continues_exactly_like_the_original() {
    let (env, mut sut) = start(short_scenario(3));
    for _ in 0..100 {
        let cmds = toward_nearest_task(&sut, 8.0);
        sim::step(&mut sut, &env, &cmds);
    }
    let mut twin = sut.clone();
    for _ in 0..100 {
        let cmds = toward_nearest_task(&sut, 8.0);
        sim::step(&mut sut, &env, &cmds);
        let cmds = toward_nearest_task(&twin, 8.0);
        sim::step(&mut twin, &env, &cmds);
        assert_eq!(sim::fingerprint(&sut), sim::fingerprint(&twin));
    }
    assert_eq!(sim::summary(&sut, &env), sim::summary(&twin, &env));
}

// ---- walls ------------------------------------------------------------------------------

#[test]
fn no_uav_ever_enters_a_building_even_when_commanded_into_walls_at_full_speed() {
    let (env, mut sut) = start(short_scenario(5));
    let city = env.city.clone();
    let diagonals = [v2(1.0, 1.0), v2(-1.0, 1.0), v2(-1.0, -1.0), v2(1.0, -1.0), v2(1.0, 0.2), v2(-0.2, 1.0)];
    for u in &sut.uavs {
        assert!(city.is_free(u.pos), "UAV {} starts inside a building", u.id);
    }
    for tick in 0..1500usize {
        let phase = (tick / 100) % (diagonals.len() + 1);
        let cmds: Vec<Option<Vec2>> = sut
            .uavs
            .iter()
            .map(|u| {
                let dir = if phase == 0 {
                    // Straight at the centre of the nearest building.
                    let c = city
                        .buildings
                        .iter()
                        .map(|b| b.centre())
                        .min_by(|a, b| (a - u.pos).norm().total_cmp(&(b - u.pos).norm()))
                        .expect("the city has buildings");
                    (c - u.pos).normalize()
                } else {
                    let d = diagonals[(phase - 1 + u.id as usize) % diagonals.len()];
                    d.normalize()
                };
                Some(dir * u.max_speed)
            })
            .collect();
        let before: Vec<Vec2> = sut.uavs.iter().map(|u| u.pos).collect();
        sim::step(&mut sut, &env, &cmds);
        for (u, p0) in sut.uavs.iter().zip(&before) {
            assert!(finite(u.pos), "tick {tick}: UAV {} at {:?}", u.id, u.pos);
            assert!(city.is_free(u.pos), "tick {tick}: UAV {} inside a building at {:?}", u.id, u.pos);
            assert!(
                city.segment_free(*p0, u.pos),
                "tick {tick}: UAV {} cut through a building {p0:?} -> {:?}",
                u.id,
                u.pos
            );
        }
    }
    let summary = sim::summary(&sut, &env);
    assert!(summary.building_incursions > 0, "{summary:?}");
    assert_eq!(summary.uavs_lost, 0);
}

// ---- command quarantine -----------------------------------------------------------------

#[test]
fn nan_infinite_and_absurd_commands_are_quarantined_counted_and_never_move_a_uav_to_a_non_finite_place() {
    let (env, mut sut) = start(short_scenario(2));
    let bad = [
        v2(f64::NAN, 0.0),
        v2(0.0, f64::NAN),
        v2(f64::INFINITY, 0.0),
        v2(f64::NEG_INFINITY, f64::NEG_INFINITY),
        v2(1e9, 0.0),
        v2(0.0, -1e9),
        v2(f64::MAX, f64::MAX),
        v2(f64::NAN, f64::INFINITY),
        v2(1e300, -1e300),
    ];
    let mut sent_bad = 0u64;
    for tick in 0..300usize {
        let cmds: Vec<Option<Vec2>> = if tick % 2 == 0 {
            sent_bad += sut.uavs.len() as u64;
            (0..sut.uavs.len()).map(|i| Some(bad[(tick / 2 + i) % bad.len()])).collect()
        } else {
            toward_nearest_task(&sut, 6.0)
        };
        sim::step(&mut sut, &env, &cmds);
        for u in &sut.uavs {
            assert!(finite(u.pos) && finite(u.vel), "tick {tick}: UAV {} at {:?} moving {:?}", u.id, u.pos, u.vel);
            assert!(env.city.is_free(u.pos), "tick {tick}: UAV {} inside a building", u.id);
            assert!(u.vel.norm() <= u.max_speed + 1e-9, "tick {tick}: UAV {} at {} m/s", u.id, u.vel.norm());
        }
    }
    let summary = sim::summary(&sut, &env);
    assert_eq!(summary.quarantined_commands, sent_bad, "{summary:?}");
    assert_eq!(summary.nonfinite_values, 0, "{summary:?}");
    // A bad command is one missing tick, not a dead agent.
    assert_eq!(summary.uavs_lost, 0, "{summary:?}");
}

#[test]
fn a_too_fast_but_sane_command_is_clamped_not_quarantined() {
    let (env, mut sut) = start(quiet_scenario(2));
    for _ in 0..50 {
        let cmds: Vec<Option<Vec2>> = sut.uavs.iter().map(|u| Some(v2(2.0 * u.max_speed, 0.0))).collect();
        sim::step(&mut sut, &env, &cmds);
        for u in &sut.uavs {
            assert!(u.vel.norm() <= u.max_speed + 1e-9);
        }
    }
    let summary = sim::summary(&sut, &env);
    assert_eq!(summary.quarantined_commands, 0, "{summary:?}");
    assert_eq!(summary.clamped_commands, 100, "{summary:?}");
}

// ---- kinematic limits -------------------------------------------------------------------

#[test]
fn speed_and_acceleration_limits_hold_every_tick() {
    let (env, mut sut) = start(short_scenario(4));
    let city = env.city.clone();
    let dt = env.scenario.tick_s;
    let mut rng = Rng::new(99);
    let mut wants: Vec<Vec2> = vec![Vec2::zeros(); sut.uavs.len()];
    let mut checked = 0usize;
    for tick in 0..600usize {
        if tick % 10 == 0 {
            for (w, u) in wants.iter_mut().zip(&sut.uavs) {
                let s = u.max_speed * 1.5;
                *w = v2(rng.range(-s, s), rng.range(-s, s));
            }
        }
        let before: Vec<(Vec2, Vec2)> = sut.uavs.iter().map(|u| (u.pos, u.vel)).collect();
        let cmds: Vec<Option<Vec2>> = wants.iter().map(|w| Some(*w)).collect();
        sim::step(&mut sut, &env, &cmds);
        for ((u, (p0, v0)), want) in sut.uavs.iter().zip(&before).zip(&wants) {
            assert!(u.vel.norm() <= u.max_speed + 1e-9, "tick {tick}: UAV {} at {} m/s", u.id, u.vel.norm());
            assert!(
                (u.pos - p0).norm() <= u.max_speed * dt + 1e-9,
                "tick {tick}: UAV {} jumped {} m",
                u.id,
                (u.pos - p0).norm()
            );
            // A motion stopped at a wall ends in a collision stop (the world's "stops at its
            // edge"); everywhere else the acceleration limit holds.
            let free_flight =
                clamp_norm(v0 + clamp_norm(clamp_norm(*want, u.max_speed) - v0, u.max_accel * dt), u.max_speed);
            if city.segment_free(*p0, p0 + free_flight * dt) {
                checked += 1;
                let dv = (u.vel - v0).norm();
                assert!(
                    dv <= u.max_accel * dt + 1e-9,
                    "tick {tick}: UAV {} changed speed by {dv} m/s in one tick",
                    u.id
                );
            }
        }
    }
    assert!(checked > 1000, "only {checked} free-flight ticks checked");
}

// ---- the task lifecycle -----------------------------------------------------------------

#[test]
fn an_inspection_task_with_no_uav_nearby_never_completes_and_expires_at_its_deadline() {
    let (env, mut state) = start(quiet_scenario(4));
    let far = loneliest_intersection(&state, &env.city);
    let sut = release(&mut state, &env, &spec(TaskType::Inspection, Target::Point, far, 20.0, 5.0, 1.0));
    let r = env.scenario.tasks.inspection_radius;
    assert!(state.uavs.iter().all(|u| (u.pos - state.tasks[sut].pos).norm() > 3.0 * r));
    let deadline = state.tasks[sut].deadline_t;
    while state.t + env.scenario.tick_s < deadline - 1e-9 {
        step_hovering(&mut state, &env);
        assert_eq!(state.tasks[sut].status, Status::Live, "ended early at t = {}", state.t);
    }
    for _ in 0..3 {
        step_hovering(&mut state, &env);
    }
    let task = &state.tasks[sut];
    assert_eq!(task.status, Status::Expired);
    assert!(
        (task.end_t - deadline).abs() <= env.scenario.tick_s + 1e-9,
        "ended at {} for a deadline at {deadline}",
        task.end_t
    );
    assert_eq!(task.first_service_t, None);
    let summary = sim::summary(&state, &env);
    assert_eq!((summary.tasks_completed, summary.tasks_expired), (0, 1), "{summary:?}");
}

#[test]
fn a_task_is_served_from_its_service_point_not_from_the_user_s_point_inside_a_building() {
    let (env, mut state) = start(quiet_scenario(4));
    let inside = env.city.buildings[0].centre();
    assert!(!env.city.is_free(inside));
    // A service point far from the user's point shows which one the world uses.
    let elsewhere = loneliest_intersection(&state, &env.city);
    let mut s = spec(TaskType::Inspection, Target::Point, inside, 20.0, 50.0, 1.0);
    s.service = Some([elsewhere.x, elsewhere.y]);
    let sut = release(&mut state, &env, &s);
    assert_eq!(state.tasks[sut].pos, elsewhere);
    s.service = None;
    let sut = release(&mut state, &env, &s);
    assert_eq!(state.tasks[sut].pos, env.city.nearest_free(inside));
}

#[test]
fn a_capable_uav_hovering_within_the_service_radius_completes_an_inspection_after_the_dwell_time_and_not_before() {
    let (env, mut state) = start(quiet_scenario(2));
    let dt = env.scenario.tick_s;
    let dwell_ticks = 30usize;
    let at = loneliest_intersection(&state, &env.city);
    let sut =
        release(&mut state, &env, &spec(TaskType::Inspection, Target::Point, at, 20.0, 60.0, dwell_ticks as f64 * dt));
    // UAV 0 (patrol type, inspection capability > 0) hovers 10 m from the task.
    let p = state.tasks[sut].pos + v2(10.0, 0.0);
    let p = if env.city.is_free(p) { p } else { state.tasks[sut].pos };
    place(&mut state, 0, p);
    assert!(state.uavs[0].capability[TaskType::Inspection.code() as usize] > 0.0);
    for k in 1..dwell_ticks {
        step_hovering(&mut state, &env);
        assert_eq!(state.tasks[sut].status, Status::Live, "completed after only {k} ticks");
        assert!(state.serving[0]);
    }
    for _ in 0..2 {
        step_hovering(&mut state, &env);
    }
    let task = &state.tasks[sut];
    assert_eq!(task.status, Status::Completed);
    assert!(task.end_t - task.release_t >= dwell_ticks as f64 * dt - 1e-9);
    assert_eq!(sim::summary(&state, &env).tasks_completed, 1);
}

#[test]
fn a_uav_passing_faster_than_hover_speed_neither_covers_nor_serves_an_inspection() {
    let (env, mut state) = start(quiet_scenario(2));
    // A street crossing: the street runs free along x through it.
    let at = loneliest_intersection(&state, &env.city);
    let sut = release(&mut state, &env, &spec(TaskType::Inspection, Target::Point, at, 20.0, 60.0, 0.5));
    let centre = state.tasks[sut].pos;
    let speed = 10.0;
    assert!(speed > env.scenario.tasks.hover_speed);
    state.uavs[0].pos = centre - v2(25.0, 0.0);
    state.uavs[0].vel = v2(speed, 0.0);
    let mut closest = f64::INFINITY;
    for _ in 0..40 {
        let mut cmds = hover_all(&state);
        cmds[0] = Some(v2(speed, 0.0));
        sim::step(&mut state, &env, &cmds);
        closest = closest.min((state.uavs[0].pos - centre).norm());
    }
    let task = &state.tasks[sut];
    assert!(closest < 5.0, "the UAV never passed over the task: {closest} m");
    assert_eq!(task.covered_s, 0.0, "passing by is not progress (DESIGN.md §5)");
    assert_eq!(task.service_done, 0.0);
    assert_eq!(task.status, Status::Live);
    assert_eq!(state.metrics.service_s[0], 0.0);
}

#[test]
fn a_uav_whose_type_cannot_serve_a_task_does_not_serve_it() {
    let mut sc = quiet_scenario(2);
    // UAV 1 is the tracking type: no inspection capability here, and no patrol capability.
    sc.fleet[1].capability.inspection = 0.0;
    let (env, mut state) = start(sc);
    assert_eq!(state.uavs[1].capability[TaskType::Inspection.code() as usize], 0.0);
    assert_eq!(state.uavs[0].capability[TaskType::Tracking.code() as usize], 0.0);
    let at = loneliest_intersection(&state, &env.city);
    let sut = release(&mut state, &env, &spec(TaskType::Inspection, Target::Point, at, 20.0, 4.0, 1.0));
    let centre = state.tasks[sut].pos;
    place(&mut state, 1, centre);
    // UAV 0 (patrol type) sits on a vehicle that a tracking task follows, far from there.
    let opposite = v2(env.city.params.size_m - at.x, env.city.params.size_m - at.y);
    let track = release(&mut state, &env, &spec(TaskType::Tracking, Target::Vehicle, opposite, 100.0, 4.0, 1.0));
    assert!((state.tasks[track].pos - centre).norm() > 200.0, "the vehicle is too close to the inspection");
    for _ in 0..60 {
        let on_vehicle = state.tasks[track].pos;
        place(&mut state, 0, on_vehicle);
        step_hovering(&mut state, &env);
        assert!(!state.serving[0] && !state.serving[1]);
    }
    for t in [sut, track] {
        let task = &state.tasks[t];
        assert_eq!(task.status, Status::Expired, "task {t}");
        assert_eq!(task.service_done, 0.0, "task {t}");
        assert_eq!(task.first_service_t, None, "task {t}");
    }
}

#[test]
fn a_tracking_task_bound_to_a_vehicle_follows_the_vehicle() {
    let (env, mut state) = start(quiet_scenario(2));
    let sut =
        release(&mut state, &env, &spec(TaskType::Tracking, Target::Vehicle, v2(500.0, 500.0), 250.0, 120.0, 100.0));
    let Entity::Vehicle(id) = state.tasks[sut].entity else {
        panic!("bound to {:?}", state.tasks[sut].entity);
    };
    let start_pos = state.tasks[sut].pos;
    let mut travelled: f64 = 0.0;
    for _ in 0..300 {
        step_hovering(&mut state, &env);
        let v = state.traffic.vehicle(id).expect("the vehicle exists").pos;
        assert_eq!(state.tasks[sut].pos, v);
        travelled = travelled.max((v - start_pos).norm());
    }
    assert!(travelled > 5.0, "the vehicle (and the task) moved only {travelled} m");
}

#[test]
fn a_tracking_task_completes_when_a_tracking_uav_keeps_its_target_in_range_for_the_track_time() {
    let (env, mut state) = start(quiet_scenario(2));
    let dt = env.scenario.tick_s;
    let track_ticks = 40usize;
    let sut = release(
        &mut state,
        &env,
        &spec(TaskType::Tracking, Target::Vehicle, v2(500.0, 500.0), 250.0, 120.0, track_ticks as f64 * dt),
    );
    for k in 0..track_ticks + 2 {
        if state.tasks[sut].status != Status::Live {
            assert!(k >= track_ticks, "completed after only {k} ticks");
            break;
        }
        let target = state.tasks[sut].pos;
        place(&mut state, 1, target);
        step_hovering(&mut state, &env);
    }
    assert_eq!(state.tasks[sut].status, Status::Completed);
}

#[test]
fn a_patrol_task_completes_only_after_enough_of_its_cells_have_been_swept() {
    let (env, mut state) = start(quiet_scenario(2));
    let coverage = env.scenario.tasks.patrol_coverage;
    let sut = release(&mut state, &env, &spec(TaskType::Patrol, Target::Area, v2(500.0, 500.0), 200.0, 600.0, 1.0));
    let grid = state.tasks[sut].patrol.expect("a patrol task has a grid");
    let n_cells = grid.cells.count_ones();
    assert!(n_cells >= 10, "{n_cells} cells");
    // Hovering at one spot sweeps only the cells around it.
    place(&mut state, 0, env.city.nearest_free(v2(500.0, 500.0)));
    for _ in 0..100 {
        step_hovering(&mut state, &env);
    }
    assert_eq!(state.tasks[sut].status, Status::Live);
    assert!(state.tasks[sut].progress() < coverage);
    // Parked among the cells it swept, it is not making progress: it does not cover the area
    // (before issue 14 any capable UAV inside the disc did).
    assert!(!state.tasks[sut].covered, "a parked UAV covered the area");
    assert!(state.metrics.service_s[0] <= env.scenario.tick_s + 1e-9, "{} s of service", state.metrics.service_s[0]);
    // The tracking UAV (no patrol capability) visiting every cell sweeps nothing.
    let points: Vec<Vec2> = (0..ipc_types::PATROL_CELLS)
        .filter(|c| grid.cells & (1u64 << c) != 0)
        .map(|c| {
            env.city.nearest_free(PatrolGrid::centre_of(
                grid.origin,
                grid.cell,
                c % ipc_types::PATROL_GRID,
                c / ipc_types::PATROL_GRID,
            ))
        })
        .collect();
    let swept_before = state.tasks[sut].patrol.expect("grid").swept;
    for p in &points {
        place(&mut state, 1, *p);
        step_hovering(&mut state, &env);
    }
    assert_eq!(state.tasks[sut].patrol.expect("grid").swept, swept_before);
    // The patrol UAV visiting the cells one by one: live while below the coverage, complete
    // from the tick it reaches it.
    for p in &points {
        place(&mut state, 0, *p);
        step_hovering(&mut state, &env);
        let task = &state.tasks[sut];
        if task.progress() < coverage - 1e-9 {
            assert_eq!(task.status, Status::Live, "completed at progress {}", task.progress());
        } else {
            assert_eq!(task.status, Status::Completed, "still {:?} at progress {}", task.status, task.progress());
            break;
        }
    }
    assert_eq!(state.tasks[sut].status, Status::Completed);
}

// ---- staleness --------------------------------------------------------------------------

#[test]
fn a_silent_agents_uav_keeps_its_last_command_for_the_hold_time_then_hovers() {
    let (env, mut state) = start(quiet_scenario(2));
    let hold = env.scenario.lockstep.hold_ticks as usize;
    let dt = env.scenario.tick_s;
    let cmd = v2(3.0, 0.0);
    for _ in 0..15 {
        sim::step(&mut state, &env, &[Some(cmd), Some(Vec2::zeros())]);
    }
    assert!((state.uavs[0].vel - cmd).norm() < 1e-9, "{:?}", state.uavs[0].vel);
    for k in 1..=hold {
        sim::step(&mut state, &env, &[None, Some(Vec2::zeros())]);
        let u = &state.uavs[0];
        assert_eq!(u.status, uav_status::ALIVE, "silent tick {k}");
        assert!((u.vel - cmd).norm() < 1e-9, "silent tick {k}: {:?}", u.vel);
    }
    let mut speed = state.uavs[0].vel.norm();
    for k in hold + 1..hold + 12 {
        sim::step(&mut state, &env, &[None, Some(Vec2::zeros())]);
        let u = &state.uavs[0];
        assert_eq!(u.status, uav_status::HOLDING, "silent tick {k}");
        assert!(u.vel.norm() < speed || u.vel.norm() == 0.0, "silent tick {k}: not braking");
        assert!(speed - u.vel.norm() <= u.max_accel * dt + 1e-9);
        speed = u.vel.norm();
    }
    assert_eq!(state.uavs[0].vel, Vec2::zeros());
}

#[test]
fn a_silent_agents_uav_is_marked_lost_after_lost_after_ticks_and_stops_counting_as_serving() {
    let (env, mut state) = start(quiet_scenario(2));
    let ls = env.scenario.lockstep;
    let at = state.uavs[0].pos;
    let task = release(&mut state, &env, &spec(TaskType::Inspection, Target::Point, at, 20.0, 500.0, 400.0));
    let on_task = state.tasks[task].pos;
    place(&mut state, 0, on_task);
    for _ in 0..10 {
        step_hovering(&mut state, &env);
    }
    assert!(state.serving[0], "UAV 0 does not serve the task it hovers on");
    for k in 1..=ls.lost_after_ticks {
        sim::step(&mut state, &env, &[None, Some(Vec2::zeros())]);
        let sut = &state.uavs[0];
        let expect = if k <= ls.hold_ticks { uav_status::ALIVE } else { uav_status::HOLDING };
        assert_eq!(sut.status, expect, "silent tick {k}");
        assert!(sut.in_service());
    }
    sim::step(&mut state, &env, &[None, Some(Vec2::zeros())]);
    assert_eq!(state.uavs[0].status, uav_status::LOST);
    assert!(!state.uavs[0].in_service());
    assert!(!state.serving[0]);
    let (service, alive, pos) = (state.metrics.service_s[0], state.metrics.alive_s[0], state.uavs[0].pos);
    // Lost for good: a late command neither revives nor moves it.
    for _ in 0..20 {
        sim::step(&mut state, &env, &[Some(v2(5.0, 0.0)), Some(Vec2::zeros())]);
        assert_eq!(state.uavs[0].status, uav_status::LOST);
        assert!(!state.serving[0]);
    }
    assert_eq!(state.metrics.service_s[0], service);
    assert_eq!(state.metrics.alive_s[0], alive);
    assert_eq!(state.uavs[0].pos, pos);
    let summary = sim::summary(&state, &env);
    assert_eq!(summary.uavs_lost, 1, "{summary:?}");
    assert_eq!(summary.missing_commands, u64::from(ls.lost_after_ticks) + 1, "{summary:?}");
    assert_eq!(state.tasks[task].status, Status::Live, "nobody serves it now, it waits");
}

#[test]
fn a_command_list_shorter_than_the_fleet_counts_the_rest_as_missing() {
    let (env, mut state) = start(quiet_scenario(4));
    sim::step(&mut state, &env, &[Some(Vec2::zeros())]);
    sim::step(&mut state, &env, &[]);
    let summary = sim::summary(&state, &env);
    assert_eq!(summary.missing_commands, 3 + 4, "{summary:?}");
    assert_eq!(summary.uavs_lost, 0);
}

// The information rule (what the tick, the slices and the station carry) is tested in
// `information.rs`.

// ---- batteries ----------------------------------------------------------------------------

/// The quiet scenario with a battery of `kj` on every UAV, full at the start.
fn battery_scenario(kj: f64) -> Scenario {
    let mut sc = quiet_scenario(2);
    for f in &mut sc.fleet {
        (f.battery_kj, f.drain_j_per_m, f.hover_w, f.start_charge_min) = (kj, 5.0, 150.0, 1.0);
    }
    sc
}

#[test]
fn a_uav_whose_battery_runs_out_lands_flat_for_good_and_is_counted() {
    // 1.5 kJ at 150 W: 10 s of hovering.
    let (env, mut state) = start(battery_scenario(1.5));
    for _ in 0..95 {
        step_hovering(&mut state, &env);
    }
    assert!(state.uavs.iter().all(|u| u.status == uav_status::ALIVE));
    for _ in 0..10 {
        step_hovering(&mut state, &env);
    }
    assert!(state.uavs.iter().all(|u| u.status == uav_status::FLAT));
    assert_eq!(state.metrics.uavs_ran_flat, 2);
    // Flat for good: commands no longer move it, and nothing revives it.
    let at = state.uavs[0].pos;
    for _ in 0..10 {
        sim::step(&mut state, &env, &[Some(v2(5.0, 0.0)), Some(v2(5.0, 0.0))]);
    }
    assert_eq!(state.uavs[0].pos, at);
    assert!(!sim::revive(&mut state, 0));
    assert_eq!(sim::summary(&state, &env).uavs_ran_flat, 2);
}

#[test]
fn a_uav_resting_on_a_pad_gets_a_full_battery_after_the_swap_time_only_if_it_asked_to_charge() {
    let (env, mut state) = start(battery_scenario(90.0));
    let pad = env.pads[0];
    for id in 0..2 {
        place(&mut state, id, pad + v2(2.0 * id as f64, 0.0));
        state.uavs[id].charge_j = 0.5 * state.uavs[id].battery_j;
    }
    sim::report_returning(&mut state, 0, true);
    let swap_ticks = (env.scenario.charging.swap_s / env.scenario.tick_s).round() as usize;
    for _ in 0..swap_ticks - 2 {
        step_hovering(&mut state, &env);
    }
    assert!(state.uavs[0].charge() < 0.6, "not before the swap time");
    for _ in 0..3 {
        step_hovering(&mut state, &env);
    }
    assert_eq!(state.uavs[0].charge(), 1.0, "UAV 0 asked and was swapped");
    assert!(state.uavs[1].charge() < 0.5, "UAV 1 did not ask: it hovered and drained");
    assert_eq!(state.metrics.battery_swaps, 1);
}

// ---- tasks.csv --------------------------------------------------------------------------

#[test]
fn a_task_row_whose_origin_holds_a_comma_and_a_quote_reads_back_from_tasks_csv() {
    let (env, mut state) = start(quiet_scenario(2));
    release(&mut state, &env, &spec(TaskType::Inspection, Target::Point, v2(300.0, 300.0), 20.0, 60.0, 5.0));
    let mut rows = sim::task_table(&state);
    rows[0].origin = "instruction 2, \"the \"urgent\" one\"".to_owned();
    let sut = sim::task_csv(&rows);
    let mut reader = csv::Reader::from_reader(sut.as_bytes());
    let header = reader.headers().expect("header").clone();
    let back: Vec<csv::StringRecord> = reader.records().collect::<Result<_, _>>().expect("records");
    assert_eq!(back.len(), 1, "{sut}");
    assert_eq!(header.len(), back[0].len(), "every row has the header's fields: {sut}");
    assert_eq!(&back[0][3], rows[0].origin, "{sut}");
    assert_eq!(&back[0][1], rows[0].kind);
}

#[test]
fn an_episode_in_which_nothing_completed_has_no_distance_per_completed_task() {
    let (env, mut state) = start(quiet_scenario(2));
    release(&mut state, &env, &spec(TaskType::Inspection, Target::Point, v2(500.0, 500.0), 20.0, 600.0, 30.0));
    for _ in 0..50 {
        let cmds = toward_nearest_task(&state, 8.0);
        sim::step(&mut state, &env, &cmds);
    }
    let sut = sim::summary(&state, &env);
    assert_eq!(sut.tasks_completed, 0);
    assert!(state.metrics.distance_m.iter().sum::<f64>() > 0.0, "the UAVs flew");
    assert_eq!(sut.distance_per_completed_task_m, None, "not the whole distance: there is no task to divide by");
    let json = serde_json::to_value(&sut).expect("json");
    assert!(json["distance_per_completed_task_m"].is_null());
    assert_eq!(sut.unfinished_inspection, 1);
    assert_eq!(sut.unfinished_patrol + sut.unfinished_tracking, 0);
}

#[test]
fn utilization_never_exceeds_its_ceiling_and_ce_weights_do_not_depend_on_service() {
    let (_, served) = run_episode(short_scenario(3), 600);
    assert!(served.utilization <= served.utilization_ceiling + 1e-12, "{served:?}");
    assert!(served.utilization_ceiling <= 1.0 && served.demand_share <= 1.0);
    // With nobody moving, the same tasks weigh the same in CE's denominator.
    let (env, mut idle) = start(short_scenario(3));
    let (env2, mut busy) = start(short_scenario(3));
    for _ in 0..300 {
        step_hovering(&mut idle, &env);
        let cmds = toward_nearest_task(&busy, 8.0);
        sim::step(&mut busy, &env2, &cmds);
    }
    assert_eq!(idle.metrics.ce_den.to_bits(), busy.metrics.ce_den.to_bits(), "CE weights moved with service");
}

/// Issue 24: the service stage asks a grid of `SERVICE_CELL_M` cells for the UAVs near each
/// task. A tracking UAV across a cell boundary from its target, within its sensing radius,
/// still covers it (the query reaches as far as the widest sensing radius).
#[test]
fn a_uav_across_a_grid_cell_boundary_from_its_target_still_tracks_it() {
    let (env, mut state) = start(quiet_scenario(2));
    let cell = sim::SERVICE_CELL_M;
    let sensing = state.uavs[1].sensing;
    assert!(state.uavs[1].capability[TaskType::Tracking.code() as usize] > 0.0);
    let sut =
        release(&mut state, &env, &spec(TaskType::Tracking, Target::Vehicle, v2(500.0, 500.0), 250.0, 120.0, 100.0));
    let mut checked = 0;
    for _ in 0..600 {
        let target = state.tasks[sut].pos;
        // The nearest boundary between grid columns, and a point beyond it within sensing.
        let boundary = (target.x / cell).round() * cell;
        let gap = (target.x - boundary).abs();
        if gap < 0.5 * sensing && gap > 0.5 {
            let side = if target.x < boundary { 1.0 } else { -1.0 };
            let p = v2(boundary + side * 0.3 * sensing, target.y);
            assert_ne!((p.x / cell).floor(), (target.x / cell).floor(), "across the boundary");
            assert!((p - target).norm() <= sensing);
            place(&mut state, 1, p);
            step_hovering(&mut state, &env);
            if state.tasks[sut].status != Status::Live {
                break;
            }
            assert!(state.serving[1], "the UAV at {p:?}, {} m from its target, did not serve", (p - target).norm());
            checked += 1;
        } else {
            place(&mut state, 1, v2(20.0, 20.0));
            step_hovering(&mut state, &env);
        }
    }
    assert!(checked >= 3, "the target came near a boundary only {checked} times");
}
