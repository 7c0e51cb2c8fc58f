//! `coordfield parse` (CONTRACT.md): the semantic module alone, and the parser backends every
//! command uses ([`Parser`]).

use anyhow::Result;
use citymap::city::City;
use clap::ValueEnum;
use semantic::openai::OpenAi;
use semantic::{Backend, Embedded, ParseError, Parsed, parse_with};
use serde_json::json;

use crate::args::CityArgs;
use crate::output::{BadInput, OutputArgs};

/// Which parser backend.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum BackendName {
    /// Offline, deterministic (default).
    Embedded,
    /// Any OpenAI-compatible chat-completions endpoint (DeepSeek by default); reads
    /// `COORDFIELD_LLM_BASE_URL`, `COORDFIELD_LLM_MODEL`, `COORDFIELD_LLM_API_KEY`.
    Openai,
}

/// A backend ready to parse, over the city of the chosen scenario.
pub enum Parser {
    Embedded(Box<Embedded>),
    /// The LLM, and the embedded parser to fall back on when the LLM itself fails and
    /// `COORDFIELD_LLM_FALLBACK=embedded` is set.
    OpenAi(Box<OpenAi>, Option<Box<Embedded>>),
}

impl std::fmt::Debug for Parser {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Parser::Embedded(_) => "Parser::Embedded",
            Parser::OpenAi(..) => "Parser::OpenAi",
        })
    }
}

impl Parser {
    /// The backend `name` over `city`; the LLM backend needs its key in the environment.
    pub fn new(name: BackendName, city: &City) -> Result<Self> {
        Ok(match name {
            BackendName::Embedded => Parser::Embedded(Box::new(Embedded::new(city))),
            BackendName::Openai => {
                let b = OpenAi::from_env().map_err(|e| anyhow::Error::new(BadInput(e.to_string())))?;
                let fallback = match std::env::var("COORDFIELD_LLM_FALLBACK").ok().as_deref() {
                    None | Some("") | Some("none") => None,
                    Some("embedded") => Some(Box::new(Embedded::new(city))),
                    Some(other) => {
                        return Err(anyhow::Error::new(BadInput(format!(
                            "COORDFIELD_LLM_FALLBACK must be `embedded` or `none`, got {other:?}"
                        ))));
                    }
                };
                Parser::OpenAi(Box::new(b.with_city(city)), fallback)
            }
        })
    }

    /// Parse and validate one instruction.
    pub fn parse(&self, city: &City, text: &str) -> Parsed {
        match self {
            Parser::Embedded(b) => Parsed { result: parse_with(b.as_ref(), city, text), valid_json: None },
            Parser::OpenAi(b, fallback) => {
                if text.trim().is_empty() {
                    return Parsed { result: Err(ParseError::EmptyInput), valid_json: None };
                }
                let (raw, stats) = b.parse_detailed(text);
                let result = match (raw, fallback) {
                    (Err(ParseError::Backend(why)), Some(e)) => {
                        crate::output::note(format_args!(
                            "coordfield: the LLM failed ({why}); falling back to the embedded parser"
                        ));
                        return Parsed {
                            result: parse_with(e.as_ref(), city, text),
                            valid_json: Some(stats.valid_json),
                        };
                    }
                    (raw, _) => raw.and_then(|tasks| semantic::validate::validate(city, tasks)),
                };
                Parsed { result, valid_json: Some(stats.valid_json) }
            }
        }
    }

    /// The backend's name.
    pub fn name(&self) -> &'static str {
        match self {
            Parser::Embedded(b) => b.name(),
            Parser::OpenAi(b, _) => b.name(),
        }
    }
}

/// `coordfield parse`.
#[derive(Debug, clap::Args)]
pub struct ParseArgs {
    /// Parser backend.
    #[arg(long, value_enum, default_value_t = BackendName::Embedded)]
    pub backend: BackendName,
    #[command(flatten)]
    pub scenario: CityArgs,
    #[command(flatten)]
    pub output: OutputArgs,
    /// The instruction.
    #[arg(required = true, num_args = 1.., trailing_var_arg = true)]
    pub text: Vec<String>,
}

/// The instruction's tasks, or bad input (exit 2) naming why there are none.
pub fn run(args: ParseArgs) -> Result<()> {
    let sc = args.scenario.load("parse")?;
    let city = City::generate(&sc.city, sc.seed);
    let parser = Parser::new(args.backend, &city)?;
    let text = args.text.join(" ");
    let parsed = parser.parse(&city, &text);
    match parsed.result {
        Ok(tasks) => args.output.print(&json!({ "tasks": tasks }), |out| {
            out.line(format_args!(
                "{} task(s) from {} ({}):",
                tasks.len(),
                crate::output::quote(&text),
                parser.name()
            ))?;
            for t in &tasks {
                out.line(format_args!(
                    "  {:<10} {:<13} at ({:>6.1}, {:>6.1}) radius {:>5.0} m, weight {}",
                    t.kind.name(),
                    t.target.name(),
                    t.x,
                    t.y,
                    t.radius,
                    t.weight
                ))?;
                if let Some(s) = t.service {
                    crate::output::note(format_args!(
                        "coordfield: note: ({}, {}) lies inside a building; the UAVs serve it from the nearest free \
                         point ({:.1}, {:.1})",
                        t.x, t.y, s.service_x, s.service_y
                    ));
                }
            }
            Ok(())
        }),
        Err(ParseError::Backend(e)) => Err(anyhow::anyhow!("the {} backend failed: {e}", parser.name())),
        Err(e) => Err(anyhow::Error::new(BadInput(format!("{e}: {}", crate::output::quote(&text))))),
    }
}
