//! Semantic understanding: natural-language instructions to task tuples
//! `(x, y, weight, type)` with a target class and an extent (DESIGN.md §4–§5, CONTRACT.md
//! `parse`).
//!
//! One interface ([`Backend`]), several backends ([`embedded::Embedded`] is the offline,
//! deterministic default; [`openai::OpenAi`] asks any OpenAI-compatible endpoint), and one
//! gate that no backend can bypass: [`parse_with`] always runs [`validate::validate`] on what
//! a backend produced. A backend's reply is data; it is checked and never executed.
//! [`scoring`] reads the labeled datasets of `data/` and scores a parser on them (TPA).
//!
//! **Architecture invariant:** this crate knows nothing of the simulator beyond the city map:
//! it depends on `citymap` (the [`City`] and its gazetteer, the task schema) and on no other
//! crate of the workspace. What it gives the rest of the system is [`ParsedTask`], which
//! becomes a scenario [`TaskSpec`].

pub mod embedded;
pub mod openai;
pub mod scoring;
pub mod validate;

use citymap::city::City;
use citymap::scenario::{Target, TaskSpec, TaskType};
use serde::Serialize;

pub use embedded::Embedded;
pub use scoring::Parsed;

/// Most tasks one instruction may produce.
pub const MAX_TASKS: usize = 16;

/// Longest instruction accepted, in bytes (longer input is bad input, not work).
pub const MAX_INPUT_BYTES: usize = 4096;

/// One task read from an instruction, serialised with the CONTRACT.md keys
/// `type, target, x, y, radius, weight`, and `service_x, service_y` when the UAVs serve it
/// from another point than `x, y`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ParsedTask {
    /// Patrol, tracking or inspection.
    #[serde(rename = "type")]
    pub kind: TaskType,
    /// What the task is about (patrol tasks always have [`Target::Area`]).
    pub target: Target,
    /// Anchor as the user gave it, map metres east of the south-west corner.
    pub x: f64,
    /// Anchor as the user gave it, map metres north of the south-west corner.
    pub y: f64,
    /// Extent around the anchor (m).
    pub radius: f64,
    /// Priority weight in (0, 1] (DESIGN.md §4 levels: 0.25, 0.5, 0.75, 1.0).
    pub weight: f64,
    /// The free point the UAVs serve the task from, when `(x, y)` lies inside a building
    /// (set by [`validate::validate`]; `None`: served from `(x, y)`).
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub service: Option<ServicePoint>,
}

/// The point a task is served from, serialised as the keys `service_x`, `service_y`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ServicePoint {
    /// Map metres east of the south-west corner.
    pub service_x: f64,
    /// Map metres north of the south-west corner.
    pub service_y: f64,
}

impl ParsedTask {
    /// The task as the world's [`TaskSpec`] (scenario defaults for deadline and service
    /// time); the world serves it from the service point.
    pub fn to_spec(&self) -> TaskSpec {
        TaskSpec {
            kind: self.kind,
            target: self.target,
            x: self.x,
            y: self.y,
            radius: self.radius,
            weight: self.weight,
            deadline_s: None,
            service_s: None,
            service: self.service.map(|s| [s.service_x, s.service_y]),
        }
    }
}

/// Why an instruction produced no tasks. Every variant is bad input (exit 2) except
/// [`ParseError::Backend`], which is a failure of the backend itself.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ParseError {
    /// The instruction is empty or only whitespace.
    #[error("the instruction is empty")]
    EmptyInput,
    /// The instruction asks for nothing the swarm can do (a greeting, a question, gibberish,
    /// only negated orders, an attempt to override the rules).
    #[error("no task in the instruction")]
    NoTask,
    /// The instruction names a point outside the map.
    #[error("({}, {}) is outside the map", show_coord(*.x), show_coord(*.y))]
    OutsideMap {
        /// East coordinate as written (m).
        x: f64,
        /// North coordinate as written (m).
        y: f64,
    },
    /// A token looks like a number but is not one the parser reads (hexadecimal, `NaN`,
    /// `inf`, a value that is not finite, two decimal points): never read in part.
    #[error("{token:?} is not a number the parser reads ({reason})")]
    BadNumber {
        /// The token as written.
        token: String,
        /// Why it is not read.
        reason: String,
    },
    /// The instruction names a place this city does not have (a landmark, road or
    /// intersection missing from the gazetteer, or a misspelling too far from every name).
    #[error("no place called {name:?} on this city's map (`coordfield map --gazetteer` lists its places)")]
    UnknownPlace {
        /// The name as written.
        name: String,
    },
    /// More tasks than one instruction may produce.
    #[error("{n} tasks in one instruction, at most {max} are allowed")]
    TooManyTasks {
        /// Tasks asked for (saturated at `usize::MAX`).
        n: usize,
        /// The limit, [`MAX_TASKS`].
        max: usize,
    },
    /// One field of a task (or the text itself) is not acceptable.
    #[error("bad {field}: {reason}")]
    BadField {
        /// The field's name (`type`, `target`, `x`, `y`, `radius`, `weight`, `text`).
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// The backend failed (network, protocol, a reply that is not data).
    #[error("backend failure: {0}")]
    Backend(String),
}

/// A coordinate for a message: as written, in scientific notation when huge (`1e308`).
fn show_coord(v: f64) -> String {
    if v.is_finite() && v.abs() >= 1e9 { format!("{v:e}") } else { format!("{v}") }
}

/// A way to turn text into tasks. Implementations need not validate: [`parse_with`] does.
pub trait Backend {
    /// The name used on the command line (`embedded`, `openai`).
    fn name(&self) -> &'static str;
    /// The tasks the text asks for, before validation.
    fn parse(&self, text: &str) -> Result<Vec<ParsedTask>, ParseError>;
}

/// Parse `text` with `backend`, then validate the result against `city`
/// ([`validate::validate`]); the only way tasks should leave this module.
pub fn parse_with(backend: &dyn Backend, city: &City, text: &str) -> Result<Vec<ParsedTask>, ParseError> {
    if text.trim().is_empty() {
        return Err(ParseError::EmptyInput);
    }
    if text.len() > MAX_INPUT_BYTES {
        return Err(ParseError::BadField { field: "text", reason: format!("longer than {MAX_INPUT_BYTES} bytes") });
    }
    let tasks = backend.parse(text)?;
    validate::validate(city, tasks)
}
