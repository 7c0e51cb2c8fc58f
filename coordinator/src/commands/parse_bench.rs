//! `coordfield parse-bench` (CONTRACT.md): the semantic module's accuracy on a labeled
//! dataset (DESIGN.md §5, TPA), scored by [`semantic::scoring::bench`].

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use citymap::city::City;
use semantic::scoring::{self, Labeled, MAX_DATASET_BYTES};
use serde_json::json;

use super::parse::{BackendName, Parser};
use crate::args::CityArgs;
use crate::output::{BadInput, OutputArgs, bad};

/// `coordfield parse-bench`.
#[derive(Debug, clap::Args)]
pub struct ParseBenchArgs {
    /// Labeled dataset (JSONL, see semantic/data/README.md); its labels assume the city of
    /// the built-in scenario (seed 1).
    #[arg(long)]
    pub dataset: PathBuf,
    /// Only the lines of this split (`dev`, `test` or `adversarial`); all lines when absent.
    #[arg(long)]
    pub split: Option<String>,
    /// Parser backend.
    #[arg(long, value_enum, default_value_t = BackendName::Embedded)]
    pub backend: BackendName,
    #[command(flatten)]
    pub scenario: CityArgs,
    #[command(flatten)]
    pub output: OutputArgs,
    /// Also list every instruction that was scored wrong (on stderr).
    #[arg(long)]
    pub show_errors: bool,
}

/// Score the backend on the dataset's lines (of `--split`).
pub fn run(args: ParseBenchArgs) -> Result<()> {
    let sc = args.scenario.load("parse-bench")?;
    let city = City::generate(&sc.city, sc.seed);
    let mut lines = load_dataset(&args.dataset)?;
    if let Some(split) = &args.split {
        lines.retain(|l| &l.split == split);
        if lines.is_empty() {
            return Err(anyhow::Error::new(BadInput(format!(
                "no line of split {split:?} in {}",
                args.dataset.display()
            ))));
        }
    }
    let parser = Parser::new(args.backend, &city)?;
    let show = args.show_errors;
    let parse = |text: &str| parser.parse(&city, text);
    let figures = scoring::bench(&lines, parse, crate::interrupt::requested, |l, p| {
        if show {
            let got = match &p.result {
                Ok(t) => serde_json::to_string(t).unwrap_or_default(),
                Err(e) => format!("rejected: {e}"),
            };
            crate::output::note(format_args!("wrong {}: {}\n  got {got}", l.id, crate::output::quote(&l.text)));
        }
    });
    crate::interrupt::check()?;
    let mut doc = serde_json::to_value(&figures).context("figures")?;
    doc["backend"] = json!(parser.name());
    doc["split"] = json!(args.split);
    args.output.print(&doc, |out| {
        let split = args.split.as_deref().unwrap_or("all");
        out.line(format_args!(
            "parse-bench — {} backend, {} instructions ({split})",
            parser.name(),
            figures.instructions
        ))?;
        out.line(format_args!("  TPA (whole parse right)  {:.3}", figures.tpa))?;
        out.line(format_args!(
            "  per field: type {:.3}, target {:.3}, location {:.3}, weight {:.3}",
            figures.type_accuracy, figures.target_accuracy, figures.location_accuracy, figures.weight_accuracy
        ))?;
        out.line(format_args!("  rejections right {}/{}", figures.rejections_right, figures.rejections))?;
        if let Some(v) = figures.valid_json_rate {
            out.line(format_args!("  valid JSON replies {v:.3}"))?;
        }
        out.line(format_args!("  latency p50 {:.3} ms, p95 {:.3} ms", figures.latency_p50_ms, figures.latency_p95_ms))
    })
}

/// Read a dataset; errors (bad input) name the file and the line.
pub fn load_dataset(path: &Path) -> Result<Vec<Labeled>> {
    let text =
        ipc_types::files::read_text_capped(path, "dataset", MAX_DATASET_BYTES).map_err(|e| bad(e.to_string()))?;
    scoring::parse_dataset(&text, path).map_err(|e| bad(e.to_string()))
}
