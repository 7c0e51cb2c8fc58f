//! Scenario errors name the path of the value that failed and its own line (issue 15, item
//! 7), and the values that used to be clamped or misused without a word are refused (item 8).

use citymap::scenario::{DEFAULT_SCENARIO, MAX_SCENARIO_BYTES, Scenario, ScenarioError};

/// The error of `text`, which must not parse.
fn error_of(text: &str) -> ScenarioError {
    match Scenario::parse(text) {
        Ok(_) => panic!("the scenario was accepted"),
        Err(e) => e,
    }
}

/// The 1-based line of the last line of `text` that contains `needle`.
fn last_line_with(text: &str, needle: &str) -> usize {
    text.lines().enumerate().filter(|(_, l)| l.contains(needle)).map(|(i, _)| i + 1).last().unwrap_or(0)
}

#[test]
fn a_pinned_tasks_weight_is_reported_at_its_own_line_with_its_path() {
    let text = format!(
        "{DEFAULT_SCENARIO}\n[[instruction]]\nat_s = 2.0\ntext = \"look\"\ntasks = [\n  {{ type = \"inspection\", target = \"point\", x = 1.0, y = 1.0, radius = 5.0, weight = 0.5 }},\n  {{ type = \"inspection\", target = \"point\", x = 2.0, y = 2.0, radius = 5.0,\n    weight = 0.0 }},\n]\n"
    );
    let sut = error_of(&text);
    let n = DEFAULT_SCENARIO.matches("[[instruction]]").count();
    match &sut {
        ScenarioError::Invalid { key, line, .. } => {
            assert_eq!(key.to_string(), format!("instruction[{n}].tasks[1].weight"));
            assert_eq!(*line, Some(last_line_with(&text, "weight = 0.0")));
            assert_eq!(key.instruction_index(), Some(n));
            assert_eq!(key.within_instruction().to_string(), "tasks[1].weight");
        }
        other => panic!("{other}"),
    }
}

#[test]
fn a_syntax_error_is_one_line_with_the_line_column_and_the_start_of_the_line() {
    let text = DEFAULT_SCENARIO.replacen("seed = 1", "seed = \"one\"", 1);
    let sut = error_of(&text).to_string();
    let line = last_line_with(&text, "seed = \"one\"");
    assert_eq!(sut.lines().count(), 1, "{sut}");
    assert!(sut.starts_with(&format!("line {line}, column 8: ")), "{sut}");
    assert!(sut.ends_with("(at `seed = \"one\"`)"), "{sut}");
}

#[test]
fn non_finite_and_out_of_range_city_and_traffic_values_are_refused() {
    for (from, to, key) in [
        ("green_s = 25.0", "green_s = nan", "traffic.green_s"),
        ("vehicle_speed = 10.0", "vehicle_speed = inf", "traffic.vehicle_speed"),
        ("park_fraction = 0.15", "park_fraction = nan", "city.park_fraction"),
        ("size_m = 1000.0", "size_m = 15000.0", "city.size_m"),
    ] {
        assert!(DEFAULT_SCENARIO.contains(from), "{from}");
        let sut = error_of(&DEFAULT_SCENARIO.replacen(from, to, 1)).to_string();
        assert!(sut.starts_with(&format!("key `{key}` (line ")), "{to}: {sut}");
    }
}

#[test]
fn a_patrol_of_a_point_an_episode_without_a_tick_and_an_oversized_text_are_refused() {
    let patrol = format!(
        "{DEFAULT_SCENARIO}\n[[instruction]]\nat_s = 2.0\ntext = \"p\"\ntasks = [{{ type = \"patrol\", target = \"point\", x = 1.0, y = 1.0, radius = 5.0, weight = 0.5 }}]\n"
    );
    assert!(error_of(&patrol).to_string().contains("target"), "{}", error_of(&patrol));
    let tiny = DEFAULT_SCENARIO.replacen("duration_s = 600.0", "duration_s = 0.01", 1);
    assert!(error_of(&tiny).to_string().contains("not one tick"), "{}", error_of(&tiny));
    let huge = format!("{DEFAULT_SCENARIO}\n#{}\n", "x".repeat(MAX_SCENARIO_BYTES));
    assert!(matches!(error_of(&huge), ScenarioError::TooLarge(_)));
}
