//! `coordfield parse` (CONTRACT.md): the semantic module alone; the parser backends every
//! command uses ([`Parser`]); and the scoring of parses against a labeled dataset (DESIGN.md
//! §5, TPA) that `coordfield parse-bench` ([`super::parse_bench`]) reports.

use std::time::Instant;

use anyhow::Result;
use citymap::city::City;
use clap::ValueEnum;
use serde::Deserialize;
use serde_json::json;

use crate::args::CityArgs;
use crate::output::{BadInput, OutputArgs};
use crate::semantic::openai::OpenAi;
use crate::semantic::{Backend, Embedded, ParseError, ParsedTask, parse_with};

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

/// What one parse gave, with the LLM's reply statistics where there is one.
#[derive(Debug)]
pub struct Parsed {
    pub result: Result<Vec<ParsedTask>, ParseError>,
    /// `Some(valid JSON?)` for LLM backends, `None` for the embedded parser.
    pub valid_json: Option<bool>,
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
                    (raw, _) => raw.and_then(|tasks| crate::semantic::validate::validate(city, tasks)),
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

/// One labeled instruction.
#[derive(Debug, Clone, Deserialize)]
pub struct Labeled {
    pub id: String,
    pub split: String,
    pub text: String,
    pub expect: Expect,
}

/// What the parse must give.
#[derive(Debug, Clone, Deserialize)]
pub struct Expect {
    #[serde(default)]
    pub tasks: Vec<ExpectTask>,
    #[serde(default)]
    pub reject: bool,
}

/// One expected task.
#[derive(Debug, Clone, Deserialize)]
pub struct ExpectTask {
    #[serde(rename = "type")]
    pub kind: String,
    pub target: String,
    pub x: f64,
    pub y: f64,
    pub weight: f64,
}

/// Largest dataset read (bytes); the shipped one is about 115 KB.
pub const MAX_DATASET_BYTES: u64 = 64 << 20;

/// Longest `id` or `split` of a dataset line (characters): they are echoed in reports.
pub const MAX_LABEL_CHARS: usize = 200;

/// Read a dataset; errors name the file and the line.
pub fn load_dataset(path: &std::path::Path) -> Result<Vec<Labeled>> {
    let text = ipc_types::files::read_text_capped(path, "dataset", MAX_DATASET_BYTES)
        .map_err(|e| anyhow::Error::new(BadInput(e.to_string())))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let at = || format!("dataset {} line {}", path.display(), i + 1);
        let l: Labeled =
            serde_json::from_str(line).map_err(|e| anyhow::Error::new(BadInput(format!("{}: {e}", at()))))?;
        for (field, v) in [("id", &l.id), ("split", &l.split)] {
            if v.chars().count() > MAX_LABEL_CHARS {
                return Err(anyhow::Error::new(BadInput(format!(
                    "{}: `{field}` is longer than the limit of {MAX_LABEL_CHARS} characters",
                    at()
                ))));
            }
        }
        out.push(l);
    }
    if out.is_empty() {
        return Err(anyhow::Error::new(BadInput(format!("dataset {} has no labeled instruction", path.display()))));
    }
    Ok(out)
}

/// Per-field verdict of one instruction.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Verdict {
    pub whole: bool,
    pub kind: bool,
    pub target: bool,
    pub location: bool,
    pub weight: bool,
}

/// Score one parse against its label (DESIGN.md §5): the whole parse is right when the task
/// count matches and, under the best pairing, every task has the right type and target, its
/// location within 25 m and the right priority level. A wrong count or a wrong rejection is
/// wrong on every field.
pub fn score(expect: &Expect, got: &Result<Vec<ParsedTask>, ParseError>) -> Verdict {
    let all = |b: bool| Verdict { whole: b, kind: b, target: b, location: b, weight: b };
    match got {
        Err(_) => all(expect.reject),
        Ok(tasks) => {
            if expect.reject || tasks.len() != expect.tasks.len() {
                return all(false);
            }
            // Best pairing: the permutation with the most fully right tasks (n is small;
            // beyond 7 tasks keep the written order).
            let n = tasks.len();
            let field = |e: &ExpectTask, t: &ParsedTask| {
                let k = e.kind == t.kind.name();
                let g = e.target == t.target.name();
                let l = (e.x - t.x).hypot(e.y - t.y) <= 25.0;
                let w = (e.weight - t.weight).abs() < 1e-6;
                [k, g, l, w]
            };
            let mut best: Option<(usize, [bool; 4])> = None;
            let mut perm: Vec<usize> = (0..n).collect();
            let mut consider = |perm: &[usize]| {
                let mut fields = [true; 4];
                let mut right = 0;
                for (i, &j) in perm.iter().enumerate() {
                    let f = field(&expect.tasks[i], &tasks[j]);
                    for (a, b) in fields.iter_mut().zip(f) {
                        *a &= b;
                    }
                    right += usize::from(f.iter().all(|x| *x));
                }
                if best.is_none_or(|(r, _)| right > r) {
                    best = Some((right, fields));
                }
            };
            if n <= 7 {
                permutations(&mut perm, 0, &mut consider);
            } else {
                consider(&perm);
            }
            let (right, f) = best.unwrap_or((0, [false; 4]));
            Verdict { whole: right == n, kind: f[0], target: f[1], location: f[2], weight: f[3] }
        }
    }
}

fn permutations(v: &mut Vec<usize>, k: usize, f: &mut impl FnMut(&[usize])) {
    if k == v.len() {
        f(v);
        return;
    }
    for i in k..v.len() {
        v.swap(k, i);
        permutations(v, k + 1, f);
        v.swap(k, i);
    }
}

/// The `parse-bench` figures.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BenchFigures {
    pub instructions: usize,
    pub tpa: f64,
    pub type_accuracy: f64,
    pub target_accuracy: f64,
    pub location_accuracy: f64,
    pub weight_accuracy: f64,
    pub valid_json_rate: Option<f64>,
    pub latency_p50_ms: f64,
    pub latency_p95_ms: f64,
    pub rejections: usize,
    pub rejections_right: usize,
}

/// Score `parser` on `lines`; `on_wrong` sees every instruction scored wrong.
pub fn bench(
    parser: &Parser,
    city: &City,
    lines: &[Labeled],
    mut on_wrong: impl FnMut(&Labeled, &Parsed),
) -> BenchFigures {
    let mut sums = [0usize; 5];
    let mut latencies = Vec::with_capacity(lines.len());
    let mut json_ok = (0usize, 0usize);
    let (mut rejections, mut rejections_right) = (0, 0);
    for l in lines {
        if crate::interrupt::requested() {
            break; // the caller reports the interrupt, not these partial figures
        }
        let t0 = Instant::now();
        let parsed = parser.parse(city, &l.text);
        latencies.push(t0.elapsed().as_secs_f64() * 1e3);
        if let Some(v) = parsed.valid_json {
            json_ok.0 += usize::from(v);
            json_ok.1 += 1;
        }
        let v = score(&l.expect, &parsed.result);
        if l.expect.reject {
            rejections += 1;
            rejections_right += usize::from(v.whole);
        }
        for (s, b) in sums.iter_mut().zip([v.whole, v.kind, v.target, v.location, v.weight]) {
            *s += usize::from(b);
        }
        if !v.whole {
            on_wrong(l, &parsed);
        }
    }
    let n = lines.len().max(1) as f64;
    BenchFigures {
        instructions: lines.len(),
        tpa: sums[0] as f64 / n,
        type_accuracy: sums[1] as f64 / n,
        target_accuracy: sums[2] as f64 / n,
        location_accuracy: sums[3] as f64 / n,
        weight_accuracy: sums[4] as f64 / n,
        valid_json_rate: (json_ok.1 > 0).then(|| json_ok.0 as f64 / json_ok.1 as f64),
        latency_p50_ms: world::metrics::quantile(&latencies, 0.5),
        latency_p95_ms: world::metrics::quantile(&latencies, 0.95),
        rejections,
        rejections_right,
    }
}
