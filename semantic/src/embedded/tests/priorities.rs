//! Issue 16, priority phrases: more low phrases, "emergency" in punctuation, the highest level
//! of a clause wins, a priority word belongs to its own clause.

use super::{one, parse};

fn weights(text: &str) -> Vec<f64> {
    parse(text).unwrap_or_else(|e| panic!("{text:?}: {e}")).iter().map(|t| t.weight).collect()
}

#[test]
fn low_priority_phrases_give_a_low_weight() {
    for text in [
        "patrol the north side when you get a chance",
        "inspect the Museum whenever you can",
        "track the truck on Maple Street, no hurry",
        "patrol downtown, no rush",
        "When you get the chance, check the University",
        "inspect Oak Street, not urgent",
    ] {
        assert_eq!(one(text).weight, 0.25, "{text}");
    }
}

#[test]
fn emergency_with_punctuation_around_it_is_critical() {
    for text in [
        "EMERGENCY! track the van near the Stadium",
        "emergency: inspect City Hall",
        "(emergency) patrol the west side",
        "inspect the Stadium -- emergency!",
        "check the Museum (emergency!)",
    ] {
        assert_eq!(one(text).weight, 1.0, "{text}");
    }
}

#[test]
fn when_several_levels_appear_in_one_clause_the_highest_wins() {
    assert_eq!(one("inspect the signal at 2nd Avenue & Elm Street right away, it's critical").weight, 1.0);
    assert_eq!(one("urgent and top priority: patrol downtown").weight, 1.0);
    assert_eq!(one("inspect Oak Street, not urgent, when possible").weight, 0.25);
    assert_eq!(one("patrol downtown, normal priority, asap").weight, 0.75);
}

#[test]
fn a_priority_word_applies_only_to_its_own_clause() {
    assert_eq!(weights("patrol the east side, no hurry, and track the bus near the Museum immediately"), [0.25, 0.75]);
    assert_eq!(weights("survey the south side when possible, then check City Hall"), [0.25, 0.5]);
}

#[test]
fn a_priority_prefix_applies_to_every_task() {
    assert_eq!(weights("EMERGENCY! inspect City Hall and patrol the north side"), [1.0, 1.0]);
}
