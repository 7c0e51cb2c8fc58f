//! How a UAV flies an assignment that names a patrol sector (centralized baselines; CBBA's
//! bundle goes the same way): the open cells of its sector are its targets first; once it
//! believes the sector swept, the rest of its area.

use std::sync::Arc;

use citymap::city::City;
use citymap::geom::{Vec2, v2};
use citymap::scenario::{Algorithm, Scenario};
use ipc_types::{AgentState, PATROL_CELLS, PATROL_GRID, SweepBelief, TaskWire, UavPose, sector, state_flags};
use ipc_types::{uav_kind, uav_status};
use uav_agent::decide::{Agent, Assigned, Observation};

use super::patrol_area;

/// The free points the agent aims at for the cells of `cells` of `task`.
fn cell_points(city: &City, task: &TaskWire, cells: u64) -> Vec<[f64; 2]> {
    (0..PATROL_CELLS)
        .filter(|c| cells & (1u64 << c) != 0)
        .map(|c| {
            let centre = v2(task.grid_origin[0], task.grid_origin[1])
                + v2(
                    ((c % PATROL_GRID) as f64 + 0.5) * task.cell_size,
                    ((c / PATROL_GRID) as f64 + 0.5) * task.cell_size,
                );
            let q = city.grid.nearest_free(centre).unwrap_or_else(|| city.nearest_free(centre));
            [q.x, q.y]
        })
        .collect()
}

/// The state agent `sut` publishes at `tick`, at `p`, with `assignment` and `neighbours`.
fn decide(
    sut: &mut Agent,
    sc: &Scenario,
    tick: u64,
    p: Vec2,
    task: &TaskWire,
    assignment: Assigned,
    neighbours: &[AgentState],
) -> AgentState {
    let me = UavPose {
        id: 0,
        kind: uav_kind::PATROL,
        status: uav_status::ALIVE,
        pos: [p.x, p.y],
        charge: 1.0,
        ..UavPose::EMPTY
    };
    let tasks = [*task];
    let obs = Observation {
        tick,
        sim_time: tick as f64 * sc.tick_s,
        dt: sc.tick_s,
        me,
        tasks: &tasks,
        sightings: &[],
        neighbours,
        assignment: Some(assignment),
    };
    sut.decide(&obs).state
}

#[test]
fn a_uav_assigned_a_sector_targets_its_open_cells_first_then_the_rest_of_the_area() {
    let mut sc = Scenario::builtin();
    sc.set_uavs(3);
    sc.algorithm = Algorithm::Hungarian;
    for f in &mut sc.fleet {
        f.battery_kj = 0.0;
    }
    let city = Arc::new(City::generate(&sc.city, sc.seed));
    let task = patrol_area(7, v2(500.0, 500.0));
    // UAV 0 (patrol) near the area's south-west corner; its sector is the north-east one.
    let p = city.nearest_free(v2(380.0, 380.0));
    let ne = 15;
    let in_sector = cell_points(&city, &task, sector::cells(ne));

    let mut whole = Agent::new(0, &sc, Arc::clone(&city)).expect("agent");
    let s = decide(&mut whole, &sc, 0, p, &task, Assigned::whole(7), &[]);
    assert_eq!(s.target_task, 7);
    assert!(!in_sector.contains(&s.target_pos), "without a sector the nearest cell wins: {:?}", s.target_pos);

    let mut sut = Agent::new(0, &sc, Arc::clone(&city)).expect("agent");
    let s = decide(&mut sut, &sc, 0, p, &task, Assigned { task: 7, sector: ne }, &[]);
    assert_eq!(s.target_task, 7);
    assert!(in_sector.contains(&s.target_pos), "target {:?} is not a cell of sector {ne}", s.target_pos);

    // A neighbour reports the sector swept: the UAV goes on with the rest of the area.
    let neighbour = AgentState {
        tick: 0,
        flags: state_flags::ACTIVE,
        pos: [p.x + 20.0, p.y],
        n_sweeps: 1,
        sweeps: {
            let mut sw = [SweepBelief::EMPTY; ipc_types::MAX_SWEEPS];
            sw[0] = SweepBelief { task: 7, _pad: 0, swept: sector::cells(ne) };
            sw
        },
        ..AgentState::unwritten(1)
    };
    let s = decide(&mut sut, &sc, 1, p, &task, Assigned { task: 7, sector: ne }, &[neighbour]);
    assert_eq!(sut.beliefs().get(7).swept & sector::cells(ne), sector::cells(ne));
    assert_eq!(s.target_task, 7);
    let rest = cell_points(&city, &task, task.cells & !sector::cells(ne));
    assert!(rest.contains(&s.target_pos) && !in_sector.contains(&s.target_pos), "target {:?}", s.target_pos);
}

/// Issue 23: finishing areas (`[field] finish_areas`) is CoordField's own stage, like
/// `scarcity`. The baselines share an area's urgency over its open sectors in their plan
/// items already, so a UAV of theirs flies the same with it on or off; CoordField's does not.
#[test]
fn finishing_areas_changes_what_coordfield_does_and_nothing_a_baseline_does() {
    let city_of = |sc: &Scenario| Arc::new(City::generate(&sc.city, sc.seed));
    let task = patrol_area(7, v2(500.0, 500.0));
    let ne = 15;
    // A neighbour has swept every sector but the three of the north-east corner (81 % of the
    // cells: the area is not complete yet).
    let neighbour = AgentState {
        tick: 0,
        flags: state_flags::ACTIVE,
        pos: [380.0, 360.0],
        n_sweeps: 1,
        sweeps: {
            let mut sw = [SweepBelief::EMPTY; ipc_types::MAX_SWEEPS];
            sw[0] = SweepBelief {
                task: 7,
                _pad: 0,
                swept: task.cells & !(sector::cells(ne) | sector::cells(14) | sector::cells(11)),
            };
            sw
        },
        ..AgentState::unwritten(1)
    };
    for alg in [Algorithm::Coordfield, Algorithm::Hungarian, Algorithm::Cbba, Algorithm::Lloyd] {
        let phi = |finish: bool| {
            let mut sc = Scenario::builtin();
            sc.set_uavs(3);
            sc.algorithm = alg;
            sc.field.finish_areas = finish;
            for f in &mut sc.fleet {
                f.battery_kj = 0.0;
            }
            let city = city_of(&sc);
            let p = city.nearest_free(v2(380.0, 380.0));
            let mut sut = Agent::new(0, &sc, Arc::clone(&city)).expect("agent");
            decide(&mut sut, &sc, 0, p, &task, Assigned { task: 7, sector: ne }, &[neighbour]).phi
        };
        if alg == Algorithm::Coordfield {
            assert_ne!(phi(true), phi(false), "CoordField's last open sector pulls harder");
        } else {
            assert_eq!(phi(true), phi(false), "{alg:?} flies the same");
        }
    }
}
