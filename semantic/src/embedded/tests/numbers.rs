//! The number reader (issue 15 item 2): a number is read whole or the instruction is bad
//! input naming the token.

use super::{at, one, parse};
use crate::ParseError;

fn bad_number(text: &str) -> String {
    match parse(text) {
        Err(ParseError::BadNumber { token, .. }) => token,
        other => panic!("{text:?}: expected a bad number, got {other:?}"),
    }
}

#[test]
fn an_exponent_is_read_whole() {
    assert_eq!(at(&one("inspect (1e2, 5)")), (100.0, 5.0, 30.0));
    assert_eq!(at(&one("inspect (2.5E1, 5)")), (25.0, 5.0, 30.0));
    assert_eq!(at(&one("inspect (5, 1e+2)")), (5.0, 100.0, 30.0));
    assert_eq!(at(&one("inspect x=5e2 y=5")), (500.0, 5.0, 30.0));
}

#[test]
fn a_huge_exponent_is_read_whole_and_is_outside_the_map() {
    let r = parse("inspect (1e308, 5)");
    assert_eq!(r, Err(ParseError::OutsideMap { x: 1e308, y: 5.0 }));
    assert_eq!(r.unwrap_err().to_string(), "(1e308, 5) is outside the map");
}

#[test]
fn a_value_that_is_not_finite_is_a_bad_number() {
    assert_eq!(bad_number("inspect (1e309, 5)"), "1e309");
}

#[test]
fn a_leading_dot_decimal_is_read() {
    assert_eq!(at(&one("inspect (.5, 5)")), (0.5, 5.0, 30.0));
    assert_eq!(at(&one("inspect (5, -.0)")), (5.0, 0.0, 30.0));
    assert_eq!(at(&one("inspect (+100, 5)")), (100.0, 5.0, 30.0));
}

#[test]
fn a_comma_group_next_to_another_number_of_the_pair_is_a_thousands_separator() {
    assert_eq!(at(&one("inspect (1,000, 5)")), (1000.0, 5.0, 30.0));
    assert_eq!(at(&one("inspect (5, 1,000)")), (5.0, 1000.0, 30.0));
    assert_eq!(at(&one("inspect x=1,000 y=5")), (1000.0, 5.0, 30.0));
    assert_eq!(parse("inspect (1,500, 20)"), Err(ParseError::OutsideMap { x: 1500.0, y: 20.0 }));
    assert_eq!(parse("inspect (2,000,000, 5)"), Err(ParseError::OutsideMap { x: 2e6, y: 5.0 }));
    assert_eq!(parse("inspect (1,000.5, 5)"), Err(ParseError::OutsideMap { x: 1000.5, y: 5.0 }));
    assert!(matches!(parse("create 1,000 patrol tasks"), Err(ParseError::TooManyTasks { n: 1000, .. })));
}

#[test]
fn a_comma_group_alone_is_still_a_coordinate_pair() {
    assert_eq!(at(&one("inspect 730,148")), (730.0, 148.0, 30.0));
    assert_eq!(at(&one("inspect (452,615)")), (452.0, 615.0, 30.0));
    let v = parse("inspect 925,550, then patrol the north side").unwrap();
    assert_eq!(at(&v[0]), (925.0, 550.0, 30.0));
}

#[test]
fn hexadecimal_octal_and_binary_are_bad_numbers_named_as_written() {
    assert_eq!(bad_number("inspect (0x1F4, 0x1F4)"), "0x1F4");
    assert_eq!(bad_number("inspect (0o17, 5)"), "0o17");
    assert_eq!(bad_number("inspect (5, 0b101)"), "0b101");
    let msg = parse("inspect (0x1F4, 5)").unwrap_err().to_string();
    assert!(msg.contains("\"0x1F4\"") && msg.contains("hexadecimal"), "{msg}");
}

#[test]
fn nan_and_inf_where_a_number_stands_are_bad_numbers() {
    assert_eq!(bad_number("inspect (NaN, 5)"), "NaN");
    assert_eq!(bad_number("inspect (inf, 5)"), "inf");
    assert_eq!(bad_number("inspect (5, -inf)"), "-inf");
    assert_eq!(bad_number("inspect x=Infinity y=3"), "Infinity");
    // The same words in prose are words.
    assert!(parse("patrol the north side to infinity and beyond").is_ok());
}

#[test]
fn a_number_with_two_points_or_exponents_or_letters_inside_is_a_bad_number() {
    assert_eq!(bad_number("inspect (1.2.3, 5)"), "1.2.3");
    assert_eq!(bad_number("inspect (1e2e3, 5)"), "1e2e3");
    assert_eq!(bad_number("inspect (1f4, 5)"), "1f4");
}

#[test]
fn units_and_ordinals_after_digits_are_not_part_of_the_number() {
    assert_eq!(at(&one("check the signal at 5th avenue & oak street")), (450.0, 550.0, 20.0));
    assert_eq!(at(&one("inspect the crowd 2 m from (452, 615)")), (452.0, 615.0, 30.0));
}
