//! A scenario's instructions as timed tasks: the ones without a task list (and the command
//! line's `--instruction`s) go through the semantic parser over the scenario's city.

use anyhow::Result;
use citymap::scenario::{Scenario, ScenarioError};
use world::sim;

use crate::commands::parse::{BackendName, Parser};
use crate::output::{bad, quote};

/// Turn the scenario's instructions that carry no task list, and the command line's
/// `--instruction`s (released at t = 0), into tasks with the semantic parser; then expand the
/// timed releases. An instruction with no task, or naming a place outside the map, is bad
/// input that names it: a command-line one by its flag, a scenario one by its index.
pub fn resolve_instructions(sc: &mut Scenario, extra: &[String], backend: BackendName) -> Result<Vec<sim::Pending>> {
    let needs_parser = !extra.is_empty() || sc.instructions.iter().any(|i| i.tasks.is_empty());
    if needs_parser {
        let from_file = sc.instructions.len();
        let who = |i: usize, text: &str| match i.checked_sub(from_file) {
            Some(_) => format!("--instruction {}", quote(text)),
            None => format!("the scenario's instruction[{i}] {}", quote(text)),
        };
        let city = citymap::city::City::generate(&sc.city, sc.seed);
        let parser = Parser::new(backend, &city)?;
        for text in extra {
            sc.instructions.push(citymap::scenario::Instruction {
                at_s: 0.0,
                text: text.clone(),
                repeat_every_s: None,
                deadline_s: None,
                service_s: None,
                tasks: Vec::new(),
            });
        }
        for (i, ins) in sc.instructions.iter_mut().enumerate().filter(|(_, i)| i.tasks.is_empty()) {
            crate::interrupt::check()?;
            let parsed = parser.parse(&city, &ins.text).result.map_err(|e| match e {
                semantic::ParseError::Backend(m) => {
                    anyhow::anyhow!("{}: the parser failed: {m}", who(i, &ins.text))
                }
                e => bad(format!("{}: {e}", who(i, &ins.text))),
            })?;
            ins.tasks = parsed
                .iter()
                .map(|t| {
                    let mut spec = t.to_spec();
                    spec.deadline_s = ins.deadline_s;
                    spec.service_s = ins.service_s;
                    spec
                })
                .collect();
        }
        sc.validate(None).map_err(|e| match &e {
            ScenarioError::Invalid { key, reason, .. } => match key.instruction_index() {
                Some(i) => {
                    bad(format!("{}: key `{}`: {reason}", who(i, &sc.instructions[i].text), key.within_instruction()))
                }
                None if key.to_string() == "instruction" && !extra.is_empty() => {
                    bad(format!("--instruction: with the scenario's own instructions, {reason}"))
                }
                None => bad(format!("scenario: {e}")),
            },
            _ => bad(format!("scenario: {e}")),
        })?;
    }
    Ok(sim::scenario_specs(sc))
}
