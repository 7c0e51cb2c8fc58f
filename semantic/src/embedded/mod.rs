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
//! 2. **Symbols** (`clauses.rs`, `places.rs`, `lexicon.rs`): at each position the longest
//!    known phrase wins, tried in this order: coordinates, relative places (`north of City
//!    Hall`: 100 m, a diagonal 100 m along it; `200 m east of …`; `between A and B`: the
//!    midpoint; anchored only on landmarks and intersections), gazetteer landmarks (fuzzy:
//!    Damerau–Levenshtein ≤ 2 for names of 8 letters or more, ≤ 1 for 5–7, exact below, as
//!    written or as it sounds, `stashun` = `station`), intersections and roads
//!    (`5th avenue & oak street`, `5th and oak`), DESIGN.md §4 regions (quadrants, sides,
//!    centre, whole city), then the lexicon (verbs, generic verbs, targets, priority words,
//!    negation, filler, clause breaks).
//! 3. **Unknown places** (`unknown.rs`): a place named but not found (a landmark, road or
//!    intersection the city lacks, a misspelling too far) rejects the instruction with its name
//!    ([`ParseError::UnknownPlace`]); only an instruction naming no place gets the whole city.
//! 4. **Clauses**: split on `, ; . ! ? :`, on `then`, `also`, `after that`…, on `and` before
//!    a verb, and on `instead of` / `rather than` / `except` (the part after those is negated).
//!    Negated clauses and questions give no task. A clause without a verb (`…, and the
//!    vehicles near the stadium`) belongs to the verb before it (or after it when first). A
//!    count before a target (`two pedestrians`, `the 4 traffic lights`) is kept with it.
//! 5. **Tasks** (`tasks.rs`): in a clause, targets and places are grouped in order (`inspect
//!    the crowd at city hall and vehicles at the stadium` pairs each target with its place;
//!    `inspect the crowd and vehicles at city hall` puts both at city hall). A generic verb
//!    (`keep an eye on`, `watch`, `look at`) takes each task's type from its target: an area
//!    is patrolled, a mover tracked, a static object inspected. A counted target gives that
//!    many tasks. The weight is the highest priority level of the clause and of the
//!    instruction's opening (`Urgent: …`), else 0.5.
//!
//! Rejections: out-of-map coordinates anywhere ([`ParseError::OutsideMap`]), numbers that are
//! not read ([`ParseError::BadNumber`]), unknown places ([`ParseError::UnknownPlace`]),
//! attempts to override the rules ([`ParseError::BadField`] on `text`), requests for more than
//! [`MAX_TASKS`] tasks ([`ParseError::TooManyTasks`]), nothing to do ([`ParseError::NoTask`]).

mod clauses;
mod guards;
mod lexicon;
mod number;
mod places;
mod tasks;
#[cfg(test)]
mod tests;
mod tokenizer;
mod unknown;

use citymap::city::City;

use super::{Backend, MAX_INPUT_BYTES, MAX_TASKS, ParseError, ParsedTask};
use clauses::{Sym, merge};
use guards::{injection, requested_count};
use lexicon::Lex;
use lexicon::Lexicon;
use places::Places;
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
        for t in &toks.toks {
            if let Tok::C(x, y) = t
                && !(x.is_finite() && y.is_finite() && (0.0..=s).contains(x) && (0.0..=s).contains(y))
            {
                return Err(ParseError::OutsideMap { x: *x, y: *y });
            }
        }
        if let Some(reason) = injection(&toks.toks) {
            return Err(ParseError::BadField { field: "text", reason });
        }
        if let Some(n) = requested_count(&toks.toks)
            && n > MAX_TASKS
        {
            return Err(ParseError::TooManyTasks { n, max: MAX_TASKS });
        }
        let (syms, starts) = self.symbols(&toks.toks);
        if let Some(name) = self.unknown_place(&toks, &syms, &starts) {
            return Err(ParseError::UnknownPlace { name });
        }
        let (clauses, global_prio) = merge(self.clauses(&syms));
        tasks::tasks(&clauses, global_prio, self.size)
    }
}

/// What an instruction says by the embedded parser's reading, for checking another
/// backend's reply ([`super::validate::against_instruction`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Reading {
    /// A place it names that the city does not have.
    pub unknown_place: Option<String>,
    /// Most tasks it can ask for: (targets, counted) × (places), each at least 1.
    pub max_tasks: usize,
}

impl Embedded {
    /// The instruction's unknown place and task bound, or bad input for a number that is not
    /// read (the same number reader for every backend).
    pub fn reading(&self, text: &str) -> Result<Reading, ParseError> {
        let toks = extract_coords(
            tokenize(text).map_err(|e| ParseError::BadNumber { token: e.token, reason: e.reason.to_owned() })?,
        );
        let (syms, starts) = self.symbols(&toks.toks);
        let unknown_place = self.unknown_place(&toks, &syms, &starts);
        let mut targets = 0usize;
        let mut places = 0usize;
        for (k, s) in syms.iter().enumerate() {
            match s {
                Sym::Lex(Lex::Target(_)) => {
                    targets = targets.saturating_add(clauses::count_before(&syms, k).unwrap_or(1))
                }
                Sym::Loc(_) => places += 1,
                _ => {}
            }
        }
        Ok(Reading { unknown_place, max_tasks: targets.max(1).saturating_mul(places.max(1)) })
    }

    /// `name` names a place of this city (a landmark, park, road, intersection, region or a
    /// place relative to one) and nothing the city lacks.
    pub fn names_a_place(&self, name: &str) -> bool {
        let Ok(toks) = tokenize(name).map(extract_coords) else {
            return false;
        };
        let (syms, starts) = self.symbols(&toks.toks);
        self.unknown_place(&toks, &syms, &starts).is_none() && syms.iter().any(|s| matches!(s, Sym::Loc(_)))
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
