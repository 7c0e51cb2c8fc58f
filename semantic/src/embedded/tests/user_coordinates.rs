//! Issue 16, the user's coordinates are kept: `x, y` as written; the free point the UAVs
//! serve the task from is the service point.

use super::{city, one, parse};
use citymap::geom::v2;

#[test]
fn coordinates_inside_a_building_are_kept_as_written_with_a_free_service_point() {
    let c = city();
    for (text, x, y) in [
        ("inspect (100, 100)", 100.0, 100.0),
        ("check x=705 y=395 urgently", 705.0, 395.0),
        ("inspect the crowd at [605, 295]", 605.0, 295.0),
    ] {
        let t = one(text);
        assert!(!c.is_free(v2(x, y)), "{text}: the test point must lie inside a building");
        assert_eq!((t.x, t.y, t.radius), (x, y, 30.0), "{text}");
        let s = t.service.unwrap_or_else(|| panic!("{text}: no service point"));
        assert!(c.is_free(v2(s.service_x, s.service_y)), "{text}");
        assert!(v2(s.service_x - x, s.service_y - y).norm() <= 40.0, "{text}");
    }
}

#[test]
fn coordinates_in_free_space_have_no_service_point() {
    let t = one("inspect (452, 615)");
    assert_eq!((t.x, t.y, t.service), (452.0, 615.0, None));
}

#[test]
fn every_task_of_a_multi_task_instruction_keeps_its_own_coordinates() {
    let v = parse("check (395.5, 905) and (895, 310) when you get a chance").unwrap();
    assert_eq!((v[0].x, v[0].y, v[1].x, v[1].y), (395.5, 905.0, 895.0, 310.0));
}
