//! The offline, deterministic parser: a hand-written tokenizer, lexicons and a gazetteer
//! built from the [`City`].
//!
//! Pipeline:
//! 1. **Tokens**: lower-cased words, numbers, punctuation; explicit coordinate pairs in every
//!    common form (`(420, 615)`, `420,615`, `x=420 y=615`, `x 420 y 615`,
//!    `coordinates 420 615`, `420/615`) become one coordinate token. Every number is read
//!    whole by one reader (`number.rs`: signs, decimals, `.5`, exponents, thousands
//!    separators where unambiguous) or the instruction is bad input naming the token
//!    ([`ParseError::BadNumber`]: `0x1F4`, `NaN`, `inf`, `1.2.3`).
//! 2. **Symbols**: at each position the longest known phrase wins, tried in this order:
//!    coordinates, gazetteer landmarks (fuzzy: Damerau–Levenshtein ≤ 2 for names of 8 letters
//!    or more, ≤ 1 for 5–7, exact below), intersections and roads (`5th avenue & oak street`,
//!    `5th and oak`), DESIGN.md §4 regions (quadrants, sides, centre, whole city), then the
//!    lexicon (verbs, targets, priority words, negation, filler, clause breaks).
//! 3. **Clauses**: split on `, ; . ! ? :`, on `then`, `also`, `after that`…, on `and` before
//!    a verb, and on `instead of` / `rather than` / `except` (the part after those is negated).
//!    Negated clauses and questions give no task. A clause without a verb (`…, and the
//!    vehicles near the stadium`) belongs to the verb before it (or after it when first).
//! 4. **Tasks**: in a clause, targets and places are grouped in order (`inspect the crowd at
//!    city hall and vehicles at the stadium` pairs each target with its place; `inspect the
//!    crowd and vehicles at city hall` puts both at city hall). Priority words of a clause
//!    weigh its tasks; otherwise the first priority word of the instruction does; otherwise
//!    0.5.
//!
//! Rejections: out-of-map coordinates anywhere ([`ParseError::OutsideMap`]), attempts to
//! override the rules ([`ParseError::BadField`] on `text`), requests for more than
//! [`MAX_TASKS`] tasks ([`ParseError::TooManyTasks`]), nothing to do ([`ParseError::NoTask`]).

mod clauses;
mod guards;
mod lexicon;
mod number;
mod places;
#[cfg(test)]
mod tests;
mod tokenizer;

use citymap::city::City;
use citymap::scenario::{Target, TaskType};

use super::{Backend, MAX_INPUT_BYTES, MAX_TASKS, ParseError, ParsedTask};
use clauses::{Item, Sym, groups, merge};
use guards::{injection, requested_count};
use lexicon::Lexicon;
use places::Places;
use places::{Loc, LocKind, UNKNOWN_PLACES};
use tokenizer::{Tok, extract_coords, tokenize};

/// DESIGN.md §4 priority levels.
const W_LOW: f64 = 0.25;
const W_NORMAL: f64 = 0.5;
const W_HIGH: f64 = 0.75;
const W_CRITICAL: f64 = 1.0;
/// Extent of a task anchored at explicit coordinates (m).
const COORD_RADIUS: f64 = 30.0;

/// The embedded backend: lexicons plus a gazetteer of one city. Deterministic: the same text
/// always gives the same tasks.
#[derive(Clone, Debug)]
pub struct Embedded {
    size: f64,
    places: Places,
    lexicon: Lexicon,
}

impl Embedded {
    /// Build the parser for `city`: its landmarks, parks, roads and intersections form the
    /// gazetteer.
    pub fn new(city: &City) -> Self {
        Embedded { size: city.params.size_m, places: Places::new(city), lexicon: Lexicon::new() }
    }

    /// The whole parse, before validation.
    fn run(&self, text: &str) -> Result<Vec<ParsedTask>, ParseError> {
        if text.trim().is_empty() {
            return Err(ParseError::EmptyInput);
        }
        if text.len() > MAX_INPUT_BYTES {
            return Err(ParseError::BadField { field: "text", reason: format!("longer than {MAX_INPUT_BYTES} bytes") });
        }
        let toks = extract_coords(
            tokenize(text).map_err(|e| ParseError::BadNumber { token: e.token, reason: e.reason.to_owned() })?,
        );
        let s = self.size;
        for t in &toks {
            if let Tok::C(x, y) = t
                && !(x.is_finite() && y.is_finite() && (0.0..=s).contains(x) && (0.0..=s).contains(y))
            {
                return Err(ParseError::OutsideMap { x: *x, y: *y });
            }
        }
        if let Some(reason) = injection(&toks) {
            return Err(ParseError::BadField { field: "text", reason });
        }
        if let Some(n) = requested_count(&toks)
            && n > MAX_TASKS
        {
            return Err(ParseError::TooManyTasks { n, max: MAX_TASKS });
        }
        let syms = self.symbols(&toks);
        if let Some(w) = syms.iter().find_map(|s| match s {
            Sym::Word(w) if UNKNOWN_PLACES.contains(&w.as_str()) => Some(w),
            _ => None,
        }) {
            return Err(ParseError::BadField { field: "place", reason: format!("no {w} on this city's map") });
        }
        let (clauses, global_prio) = merge(self.clauses(&syms));
        let whole = Loc { x: s / 2.0, y: s / 2.0, r: s / 2.0, kind: LocKind::Region };
        let mut tasks: Vec<ParsedTask> = Vec::new();
        let mut last_loc: Option<Loc> = None;
        for c in &clauses {
            let Some(kind) = c.verb else { continue };
            let weight = c.prio.or(global_prio).unwrap_or(W_NORMAL);
            let mut items = c.items.clone();
            if c.suspect && !items.iter().any(|i| matches!(i, Item::Target(_))) {
                items.insert(0, Item::Target(Target::Pedestrian));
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
                    let targets: Vec<Option<Target>> = if kind == TaskType::Patrol || targets.is_empty() {
                        vec![None]
                    } else {
                        targets.iter().copied().map(Some).collect()
                    };
                    for t in targets {
                        let target = match (kind, t) {
                            (TaskType::Patrol, _) => Target::Area,
                            (_, Some(t)) => t,
                            (TaskType::Tracking, None) => Target::Vehicle,
                            (TaskType::Inspection, None) => {
                                if !area && matches!(l.kind, LocKind::Coord | LocKind::Landmark | LocKind::Intersection)
                                {
                                    Target::Point
                                } else {
                                    Target::Area
                                }
                            }
                        };
                        let task = ParsedTask { kind, target, x: l.x, y: l.y, radius: l.r, weight };
                        if c.another
                            || !tasks.iter().any(|o| {
                                o.kind == task.kind && o.target == task.target && o.x == task.x && o.y == task.y
                            })
                        {
                            tasks.push(task);
                        }
                    }
                    last_loc = Some(*l);
                }
            }
        }
        if tasks.is_empty() {
            return Err(ParseError::NoTask);
        }
        if tasks.len() > MAX_TASKS {
            return Err(ParseError::TooManyTasks { n: tasks.len(), max: MAX_TASKS });
        }
        Ok(tasks)
    }
}

impl Backend for Embedded {
    fn name(&self) -> &'static str {
        "embedded"
    }

    fn parse(&self, text: &str) -> Result<Vec<ParsedTask>, ParseError> {
        self.run(text)
    }
}
