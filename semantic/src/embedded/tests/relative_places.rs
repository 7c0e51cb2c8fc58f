//! Issue 16, relative places: "north of X" (100 m), "D m east of X", "between A and B".

use super::{city, one, parse};
use crate::ParseError;

fn anchor(text: &str) -> (f64, f64, f64) {
    let t = one(text);
    ((t.x * 100.0).round() / 100.0, (t.y * 100.0).round() / 100.0, t.radius)
}

#[test]
fn a_direction_of_a_landmark_moves_it_one_hundred_metres() {
    let h = city().place("city hall").unwrap().pos;
    assert_eq!(anchor("patrol north of City Hall"), (h.x, h.y + 100.0, 60.0));
    assert_eq!(anchor("inspect the crowd west of City Hall"), (h.x - 100.0, h.y, 60.0));
    assert_eq!(anchor("track the car just east of City Hall"), (h.x + 100.0, h.y, 60.0));
}

#[test]
fn a_diagonal_moves_one_hundred_metres_along_the_diagonal() {
    let h = city().place("city hall").unwrap().pos;
    let d = 100.0 / 2f64.sqrt();
    let (x, y, r) = anchor("follow the pedestrian north-east of City Hall");
    assert!((x - (h.x + d)).abs() < 0.01 && (y - (h.y + d)).abs() < 0.01 && r == 60.0, "{x} {y}");
    let (x, y, _) = anchor("follow the pedestrian southwest of City Hall");
    assert!((x - (h.x - d)).abs() < 0.01 && (y - (h.y - d)).abs() < 0.01, "{x} {y}");
}

#[test]
fn a_stated_distance_moves_the_anchor_that_far() {
    let s = city().place("central station").unwrap().pos;
    assert_eq!(anchor("inspect the crowd 200 m east of Central Station"), (s.x + 200.0, s.y, 60.0));
    assert_eq!(anchor("inspect the crowd 150m south of Central Station"), (s.x, s.y - 150.0, 60.0));
    assert_eq!(anchor("inspect the crowd 250 metres to the west of Central Station"), (s.x - 250.0, s.y, 60.0));
    assert_eq!(anchor("inspect the crowd 0.1 km north of Central Station"), (s.x, s.y + 100.0, 60.0));
}

#[test]
fn an_intersection_is_an_anchor_too_with_its_radius() {
    assert_eq!(anchor("check the signal 50 m north of 6th Avenue & Elm Street"), (550.0, 400.0, 20.0));
}

#[test]
fn between_two_places_is_their_midpoint() {
    let c = city();
    let (a, b) = (c.place("stadium").unwrap().pos, c.place("university").unwrap().pos);
    let (x, y, r) = anchor("patrol between the Stadium and the University");
    assert!((x - (a.x + b.x) / 2.0).abs() < 0.01 && (y - (a.y + b.y) / 2.0).abs() < 0.01 && r == 60.0);
    assert_eq!(
        anchor("inspect the point halfway between 2nd Avenue & Oak Street and 2nd Avenue & Maple Street"),
        (150.0, 500.0, 20.0)
    );
}

#[test]
fn a_relative_place_off_the_map_is_outside_the_map() {
    assert!(matches!(parse("inspect the crowd 400 m south of the Museum"), Err(ParseError::OutsideMap { .. })));
    assert!(matches!(
        parse("inspect the signal north of 4th Avenue & Willow Street"),
        Err(ParseError::OutsideMap { .. })
    ));
}

#[test]
fn relative_places_do_not_anchor_on_regions_or_roads() {
    assert_eq!(anchor("track the car north of Oak Street"), (500.0, 550.0, 500.0));
    assert_eq!(anchor("patrol the north side of the city"), (500.0, 750.0, 250.0));
}
