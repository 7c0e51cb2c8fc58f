//! Whole episodes with every agent in this process (`run --mode inproc`): reproducible.

use coordinator::args::ScenarioArgs;
use coordinator::commands::parse::BackendName;
use coordinator::episode::run_inproc;
use coordinator::instructions::resolve_instructions;
use world::metrics::Summary;

/// The built-in scenario, six UAVs, 30 s, in process.
fn episode(seed: u64) -> Summary {
    let args = ScenarioArgs { scenario: None, uavs: Some(6), seed: Some(seed), duration: Some(30.0) };
    let mut sc = args.load().expect("built-in scenario");
    let specs = resolve_instructions(&mut sc, &[], BackendName::Embedded).expect("the built-in instructions parse");
    assert!(!specs.is_empty());
    run_inproc(&sc, specs, None).expect("episode").summary
}

#[test]
fn the_same_short_scenario_run_twice_in_process_gives_identical_summaries() {
    let sut = episode(3);
    let again = episode(3);
    assert_eq!(sut.ticks, 300);
    assert!(sut.tasks_released > 0, "{sut:?}");
    assert!(sut.coverage_efficiency > 0.0, "{sut:?}");
    assert_eq!(sut, again);
}

#[test]
fn a_different_seed_gives_a_different_in_process_episode() {
    let sut = episode(3);
    let other = episode(4);
    assert_ne!(sut, other);
}

#[test]
fn the_shipped_large_fleet_runs_every_uav_in_process_and_serves_tasks_without_a_planner() {
    // The scenario of issue 23 (64 UAVs, an 1800 m city), cut to 90 s: every agent decides
    // every tick, the claims work at that size (tasks complete, none entered a building), and
    // nothing is quarantined or missing.
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/large-fleet.toml");
    let args = ScenarioArgs { scenario: Some(path.into()), uavs: None, seed: Some(101), duration: Some(90.0) };
    let mut sc = args.load().expect("the shipped large-fleet scenario loads");
    assert!(sc.n_uavs() >= 60, "a large fleet: {} UAVs", sc.n_uavs());
    let specs = resolve_instructions(&mut sc, &[], BackendName::Embedded).expect("its instructions parse");
    let sut = run_inproc(&sc, specs, None).expect("episode").summary;
    assert_eq!(sut.ticks, 900);
    assert!(sut.tasks_released > 0 && sut.tasks_completed > 0, "{sut:?}");
    assert_eq!((sut.building_incursions, sut.missing_commands, sut.quarantined_commands), (0, 0, 0), "{sut:?}");
    assert_eq!(sut.nonfinite_values, 0);
}
