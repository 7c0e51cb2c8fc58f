//! The gate every backend's output goes through ([`validate`]); nothing reaches the world
//! without passing it.
//!
//! Rules, in order:
//! - between 1 and [`MAX_TASKS`] tasks ([`ParseError::NoTask`], [`ParseError::TooManyTasks`]);
//! - the type/target combination is allowed: patrol tasks have target `area`; tracking tasks
//!   follow something that moves (`pedestrian`, `crowd`, `vehicle`); inspection takes any
//!   target ([`ParseError::BadField`]);
//! - `x` and `y` are finite and inside `[0, size]` of the map, else the instruction named a
//!   place outside the map ([`ParseError::OutsideMap`], bad input);
//! - an anchor inside a building keeps `x, y` as given (the user's point, for reports) and gets
//!   a service point, [`City::nearest_free`] (the closest point just outside the building's
//!   nearest wall): the task is about the place, and UAVs serve it from beside, not inside, the
//!   building;
//! - `weight` is finite and in (0, 1];
//! - `radius` is finite and positive; one larger than the map's edge is clamped to it.

use citymap::city::City;
use citymap::geom::v2;
use citymap::scenario::{Target, TaskType};

use super::embedded::Embedded;
use super::{MAX_TASKS, ParseError, ParsedTask, ServicePoint};

/// True when a task of type `kind` may have target `target`.
pub fn allowed(kind: TaskType, target: Target) -> bool {
    match kind {
        TaskType::Patrol => target == Target::Area,
        TaskType::Tracking => {
            matches!(target, Target::Pedestrian | Target::Crowd | Target::Vehicle)
        }
        TaskType::Inspection => true,
    }
}

/// Check and normalise `tasks` against `city` (see the module documentation for the rules).
/// Returns the tasks, with service points for anchors inside buildings and radii clamped, or
/// the first reason the set is not acceptable.
pub fn validate(city: &City, tasks: Vec<ParsedTask>) -> Result<Vec<ParsedTask>, ParseError> {
    if tasks.is_empty() {
        return Err(ParseError::NoTask);
    }
    if tasks.len() > MAX_TASKS {
        return Err(ParseError::TooManyTasks { n: tasks.len(), max: MAX_TASKS });
    }
    let size = city.params.size_m;
    let mut out = Vec::with_capacity(tasks.len());
    for mut t in tasks {
        if !allowed(t.kind, t.target) {
            return Err(ParseError::BadField {
                field: "target",
                reason: format!("a {} task cannot have target {}", t.kind.name(), t.target.name()),
            });
        }
        let inside = |c: f64| c.is_finite() && (0.0..=size).contains(&c);
        if !inside(t.x) || !inside(t.y) {
            return Err(ParseError::OutsideMap { x: t.x, y: t.y });
        }
        if !(t.weight.is_finite() && t.weight > 0.0 && t.weight <= 1.0) {
            return Err(ParseError::BadField {
                field: "weight",
                reason: format!("must be in (0, 1], got {}", t.weight),
            });
        }
        if !(t.radius.is_finite() && t.radius > 0.0) {
            return Err(ParseError::BadField {
                field: "radius",
                reason: format!("must be a positive number of metres, got {}", t.radius),
            });
        }
        t.radius = t.radius.min(size);
        let p = v2(t.x, t.y);
        t.service = (!city.is_free(p)).then(|| {
            let q = city.nearest_free(p);
            ServicePoint { service_x: q.x, service_y: q.y }
        });
        out.push(t);
    }
    Ok(out)
}

/// Check a reply of a backend that reads the text its own way (the LLM) against what the
/// instruction says by the embedded parser's reading (`referee`, over the same city):
/// - a place the reply says the instruction names but the city lacks (`unknown_place`), or a
///   place the instruction names that the city lacks, is [`ParseError::UnknownPlace`] whatever
///   tasks the reply has;
/// - a task anchored on a named place (`places[i]`) must name a place of this city;
/// - a number the embedded parser does not read is [`ParseError::BadNumber`];
/// - more tasks than the instruction can ask for ([`super::embedded::Reading::max_tasks`]) is
///   [`ParseError::BadField`] on `tasks`.
pub fn against_instruction(
    referee: &Embedded,
    text: &str,
    tasks: &[ParsedTask],
    places: &[Option<String>],
    unknown_place: Option<&str>,
) -> Result<(), ParseError> {
    if let Some(name) = unknown_place.map(str::trim).filter(|n| !n.is_empty()) {
        return Err(ParseError::UnknownPlace { name: name.to_owned() });
    }
    let reading = referee.reading(text)?;
    if let Some(name) = reading.unknown_place {
        return Err(ParseError::UnknownPlace { name });
    }
    for name in places.iter().flatten().map(|n| n.trim()).filter(|n| !n.is_empty()) {
        if !referee.names_a_place(name) {
            return Err(ParseError::UnknownPlace { name: name.to_owned() });
        }
    }
    if tasks.len() > reading.max_tasks {
        return Err(ParseError::BadField {
            field: "tasks",
            reason: format!(
                "the reply has {} tasks, the instruction asks for at most {}",
                tasks.len(),
                reading.max_tasks
            ),
        });
    }
    Ok(())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may panic on purpose
mod tests {
    use super::*;
    use citymap::city::CityParams;

    fn city() -> City {
        City::generate(&CityParams::default(), 1)
    }

    fn task(kind: TaskType, target: Target, x: f64, y: f64) -> ParsedTask {
        ParsedTask { kind, target, x, y, radius: 30.0, weight: 0.5, service: None }
    }

    #[test]
    fn a_good_task_passes_unchanged() {
        let t = task(TaskType::Inspection, Target::Crowd, 50.0, 500.0);
        assert_eq!(validate(&city(), vec![t]).unwrap(), vec![t]);
    }

    #[test]
    fn no_tasks_and_too_many_tasks_are_rejected() {
        let sut = city();
        assert_eq!(validate(&sut, vec![]), Err(ParseError::NoTask));
        let t = task(TaskType::Patrol, Target::Area, 500.0, 500.0);
        assert_eq!(
            validate(&sut, vec![t; MAX_TASKS + 1]),
            Err(ParseError::TooManyTasks { n: MAX_TASKS + 1, max: MAX_TASKS })
        );
        assert!(validate(&sut, vec![t; MAX_TASKS]).is_ok());
    }

    #[test]
    fn patrol_must_have_target_area_and_tracking_a_moving_target() {
        let sut = city();
        for (k, t) in [
            (TaskType::Patrol, Target::Crowd),
            (TaskType::Patrol, Target::Point),
            (TaskType::Tracking, Target::Area),
            (TaskType::Tracking, Target::TrafficLight),
        ] {
            let r = validate(&sut, vec![task(k, t, 50.0, 50.0)]);
            assert!(matches!(r, Err(ParseError::BadField { field: "target", .. })), "{k:?} {t:?}");
        }
    }

    #[test]
    fn points_outside_the_map_or_not_finite_are_outside_map() {
        let sut = city();
        for (x, y) in [(5000.0, 5000.0), (-1.0, 10.0), (10.0, 1000.5), (f64::NAN, 1.0), (1.0, f64::INFINITY)] {
            let r = validate(&sut, vec![task(TaskType::Inspection, Target::Point, x, y)]);
            assert!(matches!(r, Err(ParseError::OutsideMap { .. })), "{x} {y}");
        }
        assert!(validate(&sut, vec![task(TaskType::Inspection, Target::Point, 0.0, 1000.0)]).is_ok());
    }

    #[test]
    fn bad_weights_and_radii_are_rejected_and_huge_radii_clamped() {
        let sut = city();
        for w in [0.0, -0.5, 1.01, f64::NAN] {
            let mut t = task(TaskType::Inspection, Target::Point, 50.0, 50.0);
            t.weight = w;
            assert!(matches!(validate(&sut, vec![t]), Err(ParseError::BadField { field: "weight", .. })));
        }
        for r in [0.0, -3.0, f64::INFINITY, f64::NAN] {
            let mut t = task(TaskType::Inspection, Target::Point, 50.0, 50.0);
            t.radius = r;
            assert!(matches!(validate(&sut, vec![t]), Err(ParseError::BadField { field: "radius", .. })));
        }
        let mut t = task(TaskType::Patrol, Target::Area, 500.0, 500.0);
        t.radius = 1e6;
        assert_eq!(validate(&sut, vec![t]).unwrap()[0].radius, 1000.0);
    }

    #[test]
    fn a_point_inside_a_building_keeps_its_coordinates_and_is_served_from_the_nearest_free_point() {
        let sut = city();
        let b = sut.buildings[0];
        let c = b.centre();
        let out = validate(&sut, vec![task(TaskType::Inspection, Target::Point, c.x, c.y)]).unwrap();
        assert_eq!((out[0].x, out[0].y), (c.x, c.y));
        let s = out[0].service.unwrap();
        let q = v2(s.service_x, s.service_y);
        assert!(sut.is_free(q));
        assert!((q - c).norm() <= 40.0);
        let json = serde_json::to_value(out[0]).unwrap();
        assert_eq!((json["x"].as_f64(), json["service_x"].as_f64()), (Some(c.x), Some(q.x)));
    }

    #[test]
    fn a_reply_is_checked_against_what_the_instruction_says() {
        let c = city();
        let referee = Embedded::new(&c);
        let patrol = task(TaskType::Patrol, Target::Area, 500.0, 500.0);
        let ok = |text: &str, tasks: &[ParsedTask]| against_instruction(&referee, text, tasks, &[], None);
        assert_eq!(ok("patrol downtown", &[patrol]), Ok(()));
        assert!(matches!(ok("patrol downtown", &[patrol; 3]), Err(ParseError::BadField { field: "tasks", .. })));
        assert_eq!(ok("track two cars downtown", &[patrol; 2]), Ok(()));
        assert_eq!(
            ok("track the van near the Opera House", &[patrol]),
            Err(ParseError::UnknownPlace { name: "Opera House".into() })
        );
        assert!(matches!(ok("inspect (0x1F4, 5)", &[patrol]), Err(ParseError::BadNumber { .. })));
        let named =
            |place: &str| against_instruction(&referee, "patrol downtown", &[patrol], &[Some(place.to_string())], None);
        assert_eq!(named("City Hall"), Ok(()));
        assert_eq!(named("5th Avenue & Oak Street"), Ok(()));
        assert_eq!(named("Opera House"), Err(ParseError::UnknownPlace { name: "Opera House".into() }));
        assert_eq!(
            against_instruction(&referee, "patrol downtown", &[], &[], Some("Town Library")),
            Err(ParseError::UnknownPlace { name: "Town Library".into() })
        );
    }

    #[test]
    fn a_point_in_free_space_has_no_service_point_and_no_service_keys() {
        let out = validate(&city(), vec![task(TaskType::Inspection, Target::Point, 50.0, 500.0)]).unwrap();
        assert_eq!(out[0].service, None);
        let json = serde_json::to_value(out[0]).unwrap();
        assert!(json.get("service_x").is_none() && json.get("service_y").is_none(), "{json}");
    }
}
