//! From analysed clauses to tasks: the type and target of each task, its place, its weight,
//! counts and generic verbs.

use citymap::scenario::{Target, TaskType};

use super::clauses::{Clause, Item, groups, highest};
use super::places::{Loc, LocKind};
use super::{MAX_TASKS, ParseError, ParsedTask, W_NORMAL};

/// The type and target of a task asked for with a generic verb ("keep an eye on", "watch",
/// "look at"), from what it is about: a mover (vehicle, pedestrian) is tracked; a static
/// object (crowd, traffic light) is inspected; with no class named, an area (a region, a
/// road, the whole city, "the area around …") is patrolled and a point (a landmark, an
/// intersection, coordinates) is inspected.
fn generic(target: Option<Target>, l: &Loc, area: bool) -> (TaskType, Target) {
    match target {
        Some(t @ (Target::Vehicle | Target::Pedestrian)) => (TaskType::Tracking, t),
        Some(t) => (TaskType::Inspection, t),
        None if area || matches!(l.kind, LocKind::Region | LocKind::Road) => (TaskType::Patrol, Target::Area),
        None => (TaskType::Inspection, Target::Point),
    }
}

/// The target of a task of type `kind` (a verb that fixes the type).
fn fixed(kind: TaskType, target: Option<Target>, l: &Loc, area: bool) -> Target {
    match (kind, target) {
        (TaskType::Patrol, _) => Target::Area,
        (_, Some(t)) => t,
        (TaskType::Tracking, None) => Target::Vehicle,
        (TaskType::Inspection, None) => {
            if !area && matches!(l.kind, LocKind::Coord | LocKind::Landmark | LocKind::Intersection) {
                Target::Point
            } else {
                Target::Area
            }
        }
    }
}

/// The tasks of the verb clauses, in order. The weight of a clause is the highest of its own
/// level and the opening's (`global`, "Urgent: …"), else normal. A counted target ("two
/// pedestrians") gives that many identical tasks; otherwise a task identical to an earlier
/// one is dropped unless the clause asks for "another".
pub(super) fn tasks(clauses: &[Clause], global: Option<f64>, size: f64) -> Result<Vec<ParsedTask>, ParseError> {
    let whole = Loc { x: size / 2.0, y: size / 2.0, r: size / 2.0, kind: LocKind::Region };
    let mut out: Vec<ParsedTask> = Vec::new();
    let mut last_loc: Option<Loc> = None;
    for c in clauses {
        let Some(kind) = c.verb else { continue };
        let weight = highest(c.prio, global).unwrap_or(W_NORMAL);
        let mut items = c.items.clone();
        if c.suspect && !items.iter().any(|i| matches!(i, Item::Target(..))) {
            items.insert(0, Item::Target(Target::Pedestrian, None));
        }
        for it in items.iter_mut() {
            if *it == Item::There
                && let Some(l) = last_loc
            {
                *it = Item::Loc(l);
            }
        }
        for (targets, locs, area) in groups(&items) {
            let locs = if locs.is_empty() { vec![whole] } else { locs };
            for l in &locs {
                let targets: Vec<(Option<Target>, Option<usize>)> =
                    if (kind == TaskType::Patrol && !c.generic) || targets.is_empty() {
                        vec![(None, None)]
                    } else {
                        targets.iter().map(|&(t, n)| (Some(t), n)).collect()
                    };
                for (t, n) in targets {
                    let (kind, target) = if c.generic { generic(t, l, area) } else { (kind, fixed(kind, t, l, area)) };
                    let task = ParsedTask { kind, target, x: l.x, y: l.y, radius: l.r, weight, service: None };
                    match n {
                        Some(n) if n > 1 => {
                            let total = out.len().saturating_add(n);
                            if total > MAX_TASKS {
                                return Err(ParseError::TooManyTasks { n: total, max: MAX_TASKS });
                            }
                            out.extend(std::iter::repeat_n(task, n));
                        }
                        _ => {
                            let seen = out.iter().any(|o| {
                                o.kind == task.kind && o.target == task.target && o.x == task.x && o.y == task.y
                            });
                            if c.another || !seen {
                                out.push(task);
                            }
                        }
                    }
                }
                last_loc = Some(*l);
            }
        }
    }
    if out.is_empty() {
        return Err(ParseError::NoTask);
    }
    if out.len() > MAX_TASKS {
        return Err(ParseError::TooManyTasks { n: out.len(), max: MAX_TASKS });
    }
    Ok(out)
}
