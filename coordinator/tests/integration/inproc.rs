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
