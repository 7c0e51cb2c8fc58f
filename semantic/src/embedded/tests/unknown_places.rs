//! Issue 16, unknown places: a named place that is not found is bad input quoting the name;
//! only an instruction naming no place takes the whole-city default.

use super::{at, city, one, parse};
use crate::ParseError;

fn unknown(text: &str) -> String {
    match parse(text) {
        Err(ParseError::UnknownPlace { name }) => name,
        other => panic!("{text:?}: expected an unknown place, got {other:?}"),
    }
}

#[test]
fn a_landmark_the_city_does_not_have_is_an_unknown_place_quoted_as_written() {
    assert_eq!(unknown("Track the vehicle near the Opera House"), "Opera House");
    assert_eq!(unknown("inspect the signals in front of the Grand Hotel"), "Grand Hotel");
    assert_eq!(unknown("patrol around the cathedral, urgent"), "cathedral");
    assert_eq!(unknown("check the crowd at Lincoln Memorial"), "Lincoln Memorial");
}

#[test]
fn the_error_names_the_place_and_points_to_the_gazetteer_in_one_line() {
    let msg = parse("Track the vehicle near the Opera House").unwrap_err().to_string();
    assert!(msg.contains("\"Opera House\"") && msg.contains("coordfield map --gazetteer"), "{msg}");
    assert_eq!(msg.lines().count(), 1);
}

#[test]
fn an_intersection_with_an_avenue_the_city_lacks_is_an_unknown_place() {
    assert_eq!(unknown("Inspect the traffic light at 14th Avenue & Ash Street"), "14th Avenue");
    assert_eq!(unknown("check the signal at the corner of 12th Avenue and Birch Street"), "12th Avenue");
    assert_eq!(unknown("inspect the crowd at Oak & 11th"), "Oak & 11th");
}

#[test]
fn a_street_the_city_lacks_is_an_unknown_place_even_next_to_a_real_one() {
    assert_eq!(unknown("inspect the crowd at Main St & 3rd Ave"), "Main St");
    assert_eq!(unknown("patrol Elm Street and Chestnut Street"), "Chestnut Street");
    assert_eq!(unknown("follow the truck down Elm Boulevard"), "Elm Boulevard");
    assert_eq!(unknown("survey Broadway"), "Broadway");
}

#[test]
fn a_name_sharing_only_a_word_with_a_real_place_is_another_place() {
    assert_eq!(unknown("inspect the Harbour Bridge"), "Harbour Bridge");
    assert_eq!(unknown("send a drone to the Science Museum"), "Science Museum");
    assert_eq!(unknown("patrol downtown, then inspect the crowd at the City Library"), "City Library");
}

#[test]
fn an_unknown_place_rejects_the_whole_instruction_even_when_another_clause_is_valid() {
    assert!(parse("patrol the north side and track the bus near the Opera House").is_err());
}

#[test]
fn a_misspelling_too_far_from_every_name_is_an_unknown_place() {
    assert_eq!(unknown("track the car near the polce hedquarters"), "polce hedquarters");
}

#[test]
fn near_miss_misspellings_of_real_places_still_resolve() {
    let c = city();
    let st = c.place("central station").unwrap().pos;
    for text in ["follow the runner near the central stashun", "inspect the cntral staton", "inspect the Centrl Statin"]
    {
        let t = one(text);
        assert_eq!((t.x, t.y), (st.x, st.y), "{text}");
    }
    let h = c.place("general hospital").unwrap().pos;
    assert_eq!((one("check the hospitl").x, one("check the hospitl").y), (h.x, h.y));
    assert_eq!(at(&one("check the signal at 3rd Avenu & Oak Stret")), (250.0, 550.0, 20.0));
}

#[test]
fn only_an_instruction_naming_no_place_takes_the_whole_city_default() {
    for text in ["Patrol the city", "patrol everywhere", "track the red van", "patrol the main road"] {
        assert_eq!(at(&one(text)), (500.0, 500.0, 500.0), "{text}");
    }
}

#[test]
fn descriptions_and_capitalised_words_that_are_not_places_are_not_unknown_places() {
    assert_eq!(at(&one("inspect the warehouse at (455, 548)")), (455.0, 548.0, 30.0));
    assert!(parse("follow the man in the Red Jacket near City Hall").is_ok());
    assert!(parse("track the car near City Hall on Monday").is_ok());
    assert!(parse("INSPECT THE CROWD AT CITY HALL").is_ok());
    assert!(parse("Patrol The North Side").is_ok());
}

#[test]
fn a_district_or_a_capitalised_name_the_city_lacks_is_an_unknown_place() {
    assert_eq!(unknown("patrol the Riverside district"), "Riverside district");
    assert_eq!(unknown("inspect the shopping district"), "shopping district");
    assert_eq!(unknown("Patrol Chinatown"), "Chinatown");
    assert_eq!(unknown("Patrol Riverside Park"), "Riverside Park");
    // DESIGN.md §4 regions are regions, and a tracking verb's object is not a place.
    assert_eq!(at(&one("patrol the central district")), (500.0, 500.0, 150.0));
    assert_eq!(at(&one("patrol the NW district")), (250.0, 750.0, 250.0));
    assert!(parse("follow Bob near City Hall").is_ok());
}
