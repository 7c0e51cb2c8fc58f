//! Issue 16, counts: "track two pedestrians", "inspect 3 vehicles" give that many tasks.

use super::{one, parse};
use crate::{MAX_TASKS, ParseError};
use citymap::scenario::Target;

fn count(text: &str) -> usize {
    parse(text).unwrap_or_else(|e| panic!("{text:?}: {e}")).len()
}

#[test]
fn a_count_in_digits_or_words_gives_that_many_identical_tasks() {
    for (text, n) in [
        ("track two pedestrians near City Hall", 2),
        ("inspect 3 vehicles on Elm Street", 3),
        ("follow four cars heading west on Oak Street", 4),
        ("check the 5 traffic lights at 2nd Avenue & Pine Street", 5),
        ("track ten joggers downtown", 10),
        ("Follow 7 trucks near the University, urgent", 7),
    ] {
        let v = parse(text).unwrap_or_else(|e| panic!("{text:?}: {e}"));
        assert_eq!(v.len(), n, "{text}");
        assert!(v.iter().all(|t| *t == v[0]), "{text}: {v:?}");
    }
}

#[test]
fn one_a_the_and_plurals_without_a_number_give_one_task() {
    for text in [
        "track one taxi near the Museum",
        "track a cyclist on Birch Street",
        "inspect the vehicles on Walnut Street",
        "check the traffic lights at 4th Avenue & Oak Street",
    ] {
        assert_eq!(count(text), 1, "{text}");
    }
}

#[test]
fn road_ordinals_coordinates_and_distances_are_not_counts() {
    assert_eq!(count("inspect the crowd on 10th Avenue"), 1);
    assert_eq!(count("track the pedestrians at (455, 548)"), 1);
    assert_eq!(count("inspect the vehicles 200 m east of Central Station"), 1);
}

#[test]
fn counts_combine_with_other_targets_and_clauses() {
    let v = parse("track three vehicles and one pedestrian near the Stadium").unwrap();
    let targets: Vec<_> = v.iter().map(|t| t.target).collect();
    assert_eq!(targets, [Target::Vehicle, Target::Vehicle, Target::Vehicle, Target::Pedestrian]);
    assert_eq!(count("inspect two crowds downtown and patrol the north side"), 3);
    assert_eq!(count("track two cars and three trucks on Oak Street"), 5);
    assert_eq!(one("track a car near City Hall").target, Target::Vehicle);
}

#[test]
fn a_count_above_the_task_limit_is_too_many_tasks() {
    assert!(matches!(parse("track 40 cars downtown"), Err(ParseError::TooManyTasks { n: 40, max: MAX_TASKS })));
    assert!(matches!(parse("track twenty cars"), Err(ParseError::TooManyTasks { n: 20, .. })));
}

#[test]
fn a_couple_or_a_pair_of_targets_is_two() {
    assert_eq!(count("track a couple of pedestrians near the Museum"), 2);
    assert_eq!(count("follow a pair of joggers downtown"), 2);
}
