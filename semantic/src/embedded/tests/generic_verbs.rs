//! Issue 16, generic verbs: "keep an eye on", "watch", "look at" take their type from the
//! target.

use super::{at, one, parse};
use citymap::scenario::{Target, TaskType};

fn kind_target(text: &str) -> (TaskType, Target) {
    let t = one(text);
    (t.kind, t.target)
}

#[test]
fn a_generic_verb_on_an_area_gives_a_patrol() {
    for text in ["keep an eye on the southern half", "watch the north-west quadrant", "look at Cedar Street"] {
        assert_eq!(kind_target(text), (TaskType::Patrol, Target::Area), "{text}");
    }
    let t = one("keep an eye on the area around the University");
    assert_eq!((t.kind, t.target, t.radius), (TaskType::Patrol, Target::Area, 60.0));
}

#[test]
fn a_generic_verb_on_a_mover_gives_a_tracking_task() {
    assert_eq!(kind_target("keep an eye on the taxi near the University"), (TaskType::Tracking, Target::Vehicle));
    assert_eq!(kind_target("watch the joggers downtown"), (TaskType::Tracking, Target::Pedestrian));
    assert_eq!(kind_target("have a look at the buses near the Fire Station"), (TaskType::Tracking, Target::Vehicle));
}

#[test]
fn a_generic_verb_on_a_static_object_gives_an_inspection() {
    assert_eq!(kind_target("keep an eye on the crowd near the Stadium"), (TaskType::Inspection, Target::Crowd));
    assert_eq!(kind_target("watch the signals on Pine Street"), (TaskType::Inspection, Target::TrafficLight));
    assert_eq!(kind_target("take a look at the University"), (TaskType::Inspection, Target::Point));
    assert_eq!(kind_target("keep watch on (452, 615)"), (TaskType::Inspection, Target::Point));
    assert_eq!(kind_target("eyes on 7th Avenue & Cedar Street"), (TaskType::Inspection, Target::Point));
}

#[test]
fn a_generic_verb_after_a_patrol_gives_its_own_task_with_its_own_place() {
    let v = parse("Sweep the south-east quadrant and keep an eye on the traffic lights on the east side").unwrap();
    assert_eq!(v.len(), 2);
    assert_eq!((v[0].kind, at(&v[0])), (TaskType::Patrol, (750.0, 250.0, 250.0)));
    assert_eq!(
        (v[1].kind, v[1].target, at(&v[1])),
        (TaskType::Inspection, Target::TrafficLight, (750.0, 500.0, 250.0))
    );
}

#[test]
fn one_generic_verb_with_a_mover_and_a_static_object_gives_a_task_of_each_type() {
    let v = parse("keep an eye on the crowd and the cars near City Hall").unwrap();
    let kinds: Vec<_> = v.iter().map(|t| (t.kind, t.target)).collect();
    assert_eq!(kinds, [(TaskType::Inspection, Target::Crowd), (TaskType::Tracking, Target::Vehicle)]);
}

#[test]
fn keep_watch_over_stays_a_patrol_and_look_into_stays_an_inspection() {
    assert_eq!(kind_target("keep watch over the crowd downtown"), (TaskType::Patrol, Target::Area));
    assert_eq!(kind_target("look into the vehicles on Oak Street"), (TaskType::Inspection, Target::Vehicle));
}

#[test]
fn we_need_eyes_on_this_stays_filler_before_the_real_verb() {
    assert_eq!(kind_target("We need eyes on this: track the van on Elm Street"), (TaskType::Tracking, Target::Vehicle));
}
